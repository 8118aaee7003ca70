// XLA FFI CPU handlers of the engine's solver (gqjax.engine, backend "ffi").
// Each handler spreads its batch over a pool of threads, each solving whole
// grasps (handler.hpp's row functors) on its own contiguous workspace.
#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

#include "ffi_common.hpp"

namespace ffi = xla::ffi;
using namespace gqeng;

namespace {

int thread_count(int64_t B, int requested) {
  int hw = (int)std::thread::hardware_concurrency();
  int n = requested > 0 ? requested : (hw > 0 ? hw : 1);
  // Below ~16 grasps a thread, starting it costs more than it saves.
  int64_t cap = std::max<int64_t>(1, B / 16);
  return (int)std::max<int64_t>(1, std::min<int64_t>(n, cap));
}

// Solves rows [0, B) on `threads` threads; grasps are handed out in small
// blocks from an atomic counter, so long grasps do not hold short ones.
struct CpuRunner {
  int threads;

  template <class Rows>
  ffi::Error operator()(int64_t B, const Rows& rows) const {
    const int64_t bytes = Workspace::bytes(rows.sz);
    const int n = thread_count(B, threads);
    std::atomic<int64_t> next(0);
    const int64_t block = 8;
    auto worker = [&]() {
      std::vector<int64_t> buf((bytes + 7) / 8);
      Workspace ws;
      ws.bind(reinterpret_cast<char*>(buf.data()), rows.sz, 1, 0);
      for (;;) {
        int64_t g0 = next.fetch_add(block);
        if (g0 >= B) break;
        for (int64_t g = g0, g1 = std::min(B, g0 + block); g < g1; ++g) rows(g, ws);
      }
    };
    if (n <= 1) {
      worker();
    } else {
      std::vector<std::thread> pool;
      for (int t = 0; t < n; ++t) pool.emplace_back(worker);
      for (auto& t : pool) t.join();
    }
    return ffi::Error::Success();
  }
};

ffi::Error ContactsImpl(ffi::AnyBuffer basis, ffi::AnyBuffer rim, Mask mask, ffi::AnyBuffer task,
                        FBuf fp, IBuf ip, Out lo, Out hi, Out dir, Out wts, Out ts, IOut st,
                        IOut it, IOut dg, Out labels) {
  if (auto e = check_params(fp, ip); e.failure()) return e;
  CpuRunner run{ip.typed_data()[kThreads]};
  Rets r{lo, hi, dir, wts, ts, st, it, dg};
  return contacts_call(run, fp.typed_data(), ip.typed_data(), basis, rim, mask, task, r, labels);
}

template <bool kMinkowski>
ffi::Error SetsImpl(ffi::AnyBuffer pts, Mask mask, ffi::AnyBuffer task, FBuf fp, IBuf ip, Out lo,
                    Out hi, Out dir, Out wts, Out ts, IOut st, IOut it, IOut dg, IOut labels) {
  if (auto e = check_params(fp, ip); e.failure()) return e;
  CpuRunner run{ip.typed_data()[kThreads]};
  Rets r{lo, hi, dir, wts, ts, st, it, dg};
  return sets_call<kMinkowski>(run, fp.typed_data(), ip.typed_data(), pts, mask, task, r,
                               labels);
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(GqContactsCpu, ContactsImpl, GQ_CONTACTS_BINDING());
XLA_FFI_DEFINE_HANDLER_SYMBOL(GqPointsCpu, SetsImpl<false>, GQ_SETS_BINDING());
XLA_FFI_DEFINE_HANDLER_SYMBOL(GqMinkowskiCpu, SetsImpl<true>, GQ_SETS_BINDING());
