// nanobind module gqjax._engine_ext: hands the FFI handler symbols to
// Python as capsules (gqjax/engine/ffi.py registers them).  No logic here.
#include <nanobind/nanobind.h>

#include "xla/ffi/api/c_api.h"

namespace nb = nanobind;

extern "C" {
XLA_FFI_Error* GqContactsCpu(XLA_FFI_CallFrame* call_frame);
XLA_FFI_Error* GqPointsCpu(XLA_FFI_CallFrame* call_frame);
XLA_FFI_Error* GqMinkowskiCpu(XLA_FFI_CallFrame* call_frame);
}

template <class Fn>
static nb::capsule capsule(Fn* fn) {
  return nb::capsule(reinterpret_cast<void*>(fn));
}

NB_MODULE(_engine_ext, m) {
  m.doc() = "XLA FFI handlers of gqjax's compiled engine; use gqjax.engine.";
  nb::dict cpu;
  cpu["contacts"] = capsule(GqContactsCpu);
  cpu["points"] = capsule(GqPointsCpu);
  cpu["minkowski"] = capsule(GqMinkowskiCpu);
  m.attr("cpu_handlers") = cpu;
}
