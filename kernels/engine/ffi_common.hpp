// The XLA FFI side that the CPU and the CUDA handlers share: checking a
// call's buffers and turning them into the row functors of handler.hpp.  A
// handler supplies the parameters as host arrays and a runner
// `run(B, rows) -> ffi::Error` that solves rows [0, B) on its platform.
#pragma once

#include <cstdint>

#include "handler.hpp"
#include "xla/ffi/api/ffi.h"

namespace gqeng {
namespace ffi = xla::ffi;

using FBuf = ffi::Buffer<ffi::F32>;
using IBuf = ffi::Buffer<ffi::S32>;
using Mask = ffi::Buffer<ffi::PRED>;
using Out = ffi::Result<ffi::AnyBuffer>;
using IOut = ffi::Result<ffi::Buffer<ffi::S32>>;

// The eight outputs every solve writes (gqjax/engine/ffi.py: _out_types).
struct Rets {
  Out lo, hi, dir, wts, ts;
  IOut st, it, dg;
};

template <class T>
inline Outputs<T> outputs(Rets& r) {
  Outputs<T> o;
  o.lower = static_cast<T*>(r.lo->untyped_data());
  o.upper = static_cast<T*>(r.hi->untyped_data());
  o.direction = static_cast<T*>(r.dir->untyped_data());
  o.weights = static_cast<T*>(r.wts->untyped_data());
  o.task_scale = static_cast<T*>(r.ts->untyped_data());
  o.status = r.st->typed_data();
  o.iterations = r.it->typed_data();
  o.diag = r.dg->typed_data();
  return o;
}

inline ffi::Error check_params(const FBuf& fp, const IBuf& ip) {
  if (fp.element_count() < kNumF || ip.element_count() < kNumI)
    return ffi::Error::InvalidArgument("gqjax engine: parameter buffers too short");
  return ffi::Error::Success();
}

template <class T>
inline Task<T> make_task(const ffi::AnyBuffer& task, int kind) {
  Task<T> t;
  t.kind = kind;
  t.data = static_cast<const T*>(task.untyped_data());
  auto d = task.dimensions();
  t.rows = d.size() >= 2 ? (int)d[d.size() - 2] : 0;
  return t;
}

template <class T, class Run>
ffi::Error contacts_typed(Run& run, const float* f, const int32_t* i, ffi::AnyBuffer basis,
                          ffi::AnyBuffer rim, Mask mask, ffi::AnyBuffer task, Rets& r,
                          Out& labels) {
  auto d = basis.dimensions();
  if (d.size() < 3 || d[d.size() - 1] != 6 || d[d.size() - 2] != 4)
    return ffi::Error::InvalidArgument("gqjax engine: basis must be (..., m, 4, 6)");
  const int m = (int)d[d.size() - 3];
  if (m < 1 || m > kMaxContacts)
    return ffi::Error::InvalidArgument("gqjax engine: 1 to 16 contacts per grasp");
  auto rd = rim.dimensions();
  const Settings s = read_settings<T>(f, i);
  ContactRows<T> rows{static_cast<const T*>(basis.untyped_data()),
                      static_cast<const T*>(rim.untyped_data()),
                      mask.typed_data(),
                      m,
                      rd.size() >= 2 ? (int)rd[rd.size() - 2] : 0,
                      i[kNormParam],
                      make_task<T>(task, i[kTaskKind]),
                      s,
                      sizes_of(s),
                      outputs<T>(r),
                      static_cast<T*>(labels->untyped_data())};
  return run((int64_t)basis.element_count() / ((int64_t)m * 24), rows);
}

// Contacts: basis (B, m, 4, 6), rim (k, 4) (k = 0 rows: exact cone), mask
// (B, m), task (R, 6); labels (B, 7, m, 4).
template <class Run>
ffi::Error contacts_call(Run& run, const float* f, const int32_t* i, ffi::AnyBuffer basis,
                         ffi::AnyBuffer rim, Mask mask, ffi::AnyBuffer task, Rets& r,
                         Out& labels) {
  if (basis.element_type() == ffi::DataType::F32)
    return contacts_typed<float>(run, f, i, basis, rim, mask, task, r, labels);
  if (basis.element_type() == ffi::DataType::F64)
    return contacts_typed<double>(run, f, i, basis, rim, mask, task, r, labels);
  return ffi::Error::InvalidArgument("gqjax engine: basis must be float32 or float64");
}

template <class T, bool kMinkowski, class Run>
ffi::Error sets_typed(Run& run, const float* f, const int32_t* i, ffi::AnyBuffer pts, Mask mask,
                      ffi::AnyBuffer task, Rets& r, IOut& labels) {
  auto d = pts.dimensions();
  const int inner = kMinkowski ? 3 : 2;
  if ((int)d.size() < inner || d[d.size() - 1] != 6)
    return ffi::Error::InvalidArgument("gqjax engine: wrench sets must end in 6");
  const int k = (int)d[d.size() - 2];
  const int m = kMinkowski ? (int)d[d.size() - 3] : 1;
  if (kMinkowski && m > 4 * kMaxContacts)
    return ffi::Error::InvalidArgument("gqjax engine: more than 64 Minkowski summands");
  const int64_t per = (int64_t)m * k;
  const int64_t B = per > 0 ? (int64_t)pts.element_count() / (per * 6) : 0;
  const Settings s = read_settings<T>(f, i);
  const T* pp = static_cast<const T*>(pts.untyped_data());
  if constexpr (kMinkowski) {
    MinkowskiRows<T> rows{pp, mask.typed_data(), m, k, make_task<T>(task, i[kTaskKind]),
                          s, sizes_of(s), outputs<T>(r), labels->typed_data()};
    return run(B, rows);
  } else {
    PointRows<T> rows{pp, mask.typed_data(), k, make_task<T>(task, i[kTaskKind]),
                      s, sizes_of(s), outputs<T>(r), labels->typed_data()};
    return run(B, rows);
  }
}

// Point sets: points (B, n, 6), mask (B, n); labels (B, 7).  Minkowski sums:
// sets (B, m, k, 6), mask (B, m, k); labels (B, 7, m).
template <bool kMinkowski, class Run>
ffi::Error sets_call(Run& run, const float* f, const int32_t* i, ffi::AnyBuffer pts, Mask mask,
                     ffi::AnyBuffer task, Rets& r, IOut& labels) {
  if (pts.element_type() == ffi::DataType::F32)
    return sets_typed<float, kMinkowski>(run, f, i, pts, mask, task, r, labels);
  if (pts.element_type() == ffi::DataType::F64)
    return sets_typed<double, kMinkowski>(run, f, i, pts, mask, task, r, labels);
  return ffi::Error::InvalidArgument("gqjax engine: wrenches must be float32 or float64");
}

}  // namespace gqeng

// The handlers' signatures: inputs, then the two parameter arrays, then the
// eight common outputs and the labels.  PREFIX binds the platform's context.
#define GQ_COMMON_RETS                                                                  \
  .Ret<ffi::AnyBuffer>().Ret<ffi::AnyBuffer>().Ret<ffi::AnyBuffer>().Ret<ffi::AnyBuffer>() \
      .Ret<ffi::AnyBuffer>().Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<ffi::S32>>()      \
      .Ret<ffi::Buffer<ffi::S32>>()
#define GQ_CONTACTS_BINDING(PREFIX)                                                        \
  ffi::Ffi::Bind() PREFIX.Arg<ffi::AnyBuffer>().Arg<ffi::AnyBuffer>().Arg<gqeng::Mask>()   \
      .Arg<ffi::AnyBuffer>().Arg<gqeng::FBuf>().Arg<gqeng::IBuf>() GQ_COMMON_RETS           \
      .Ret<ffi::AnyBuffer>()
#define GQ_SETS_BINDING(PREFIX)                                                          \
  ffi::Ffi::Bind() PREFIX.Arg<ffi::AnyBuffer>().Arg<gqeng::Mask>().Arg<ffi::AnyBuffer>() \
      .Arg<gqeng::FBuf>().Arg<gqeng::IBuf>() GQ_COMMON_RETS.Ret<gqeng::IBuf>()
