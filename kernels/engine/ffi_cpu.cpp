// XLA FFI CPU handlers of the engine's solver (gqjax.engine, backend "ffi").
// Each handler reads a flattened batch, spreads it over threads, and runs
// the per-grasp solver of solver.hpp on a per-thread workspace.
#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

#include "handler.hpp"
#include "xla/ffi/api/ffi.h"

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

// Runs solve(g, ws) for g in [0, B) on a pool of threads, each with its own
// workspace; grasps are handed out in small blocks (long grasps do not hold
// short ones).
template <class Fn>
void parallel_rows(int64_t B, int threads, const Sizes& sz, Fn solve) {
  const int64_t bytes = Workspace::bytes(sz);
  std::atomic<int64_t> next(0);
  const int64_t block = 8;
  auto worker = [&]() {
    std::vector<int64_t> buf((bytes + 7) / 8);
    Workspace ws;
    ws.bind(reinterpret_cast<char*>(buf.data()), sz, 1, 0);
    for (;;) {
      int64_t g0 = next.fetch_add(block);
      if (g0 >= B) break;
      int64_t g1 = std::min(B, g0 + block);
      for (int64_t g = g0; g < g1; ++g) solve(g, ws);
    }
  };
  if (threads <= 1) { worker(); return; }
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
}

template <class T>
Outputs<T> outputs(ffi::Result<ffi::AnyBuffer>& lo, ffi::Result<ffi::AnyBuffer>& hi,
                   ffi::Result<ffi::AnyBuffer>& dir, ffi::Result<ffi::AnyBuffer>& wts,
                   ffi::Result<ffi::AnyBuffer>& ts, ffi::Result<ffi::Buffer<ffi::S32>>& st,
                   ffi::Result<ffi::Buffer<ffi::S32>>& it, ffi::Result<ffi::Buffer<ffi::S32>>& dg) {
  Outputs<T> o;
  o.lower = static_cast<T*>(lo->untyped_data());
  o.upper = static_cast<T*>(hi->untyped_data());
  o.direction = static_cast<T*>(dir->untyped_data());
  o.weights = static_cast<T*>(wts->untyped_data());
  o.task_scale = static_cast<T*>(ts->untyped_data());
  o.status = st->typed_data();
  o.iterations = it->typed_data();
  o.diag = dg->typed_data();
  return o;
}

ffi::Error check_params(const ffi::Buffer<ffi::F32>& fp, const ffi::Buffer<ffi::S32>& ip) {
  if (fp.element_count() < kNumF || ip.element_count() < kNumI)
    return ffi::Error::InvalidArgument("gqjax engine: parameter buffers too short");
  return ffi::Error::Success();
}

template <class T>
Task<T> make_task(const ffi::AnyBuffer& task, int kind) {
  Task<T> t;
  t.kind = kind;
  t.data = static_cast<const T*>(task.untyped_data());
  auto d = task.dimensions();
  t.rows = d.size() >= 2 ? (int)d[d.size() - 2] : 0;
  return t;
}

template <class T>
ffi::Error contacts_typed(ffi::AnyBuffer basis, ffi::AnyBuffer rim, ffi::Buffer<ffi::PRED> mask,
                          ffi::AnyBuffer task, ffi::Buffer<ffi::F32> fp, ffi::Buffer<ffi::S32> ip,
                          Outputs<T> out, T* labels) {
  auto d = basis.dimensions();
  if (d.size() < 3 || d[d.size() - 1] != 6 || d[d.size() - 2] != 4)
    return ffi::Error::InvalidArgument("gqjax engine: basis must be (..., m, 4, 6)");
  const int m = (int)d[d.size() - 3];
  if (m > kMaxContacts) return ffi::Error::InvalidArgument("gqjax engine: more than 16 contacts");
  const int64_t B = (int64_t)basis.element_count() / ((int64_t)m * 24);
  auto rd = rim.dimensions();
  const int k = rd.size() >= 2 ? (int)rd[rd.size() - 2] : 0;
  const float* f = fp.typed_data();
  const int32_t* i = ip.typed_data();
  const Settings s = read_settings<T>(f, i);
  const Sizes sz = sizes_of(s);
  const int norm = i[kNormParam];
  const Task<T> tk = make_task<T>(task, i[kTaskKind]);
  const T* bp = static_cast<const T*>(basis.untyped_data());
  const T* rp = static_cast<const T*>(rim.untyped_data());
  const bool* mp = mask.typed_data();
  parallel_rows(B, thread_count(B, i[kThreads]), sz, [&](int64_t g, Workspace& ws) {
    ContactOracle<T> o{bp + g * m * 24, rp, mp + g * m, m, k, norm};
    Solver<ContactOracle<T>, Task<T>> solver(o, tk, s, ws, sz);
    Result r;
    solver.run(&r);
    write_result(r, out, g);
    write_labels(o, r, labels + g * kCorral * m * 4);
  });
  return ffi::Error::Success();
}

}  // namespace

// Contacts: basis (B, m, 4, 6), rim (k, 4) (k = 0 rows or an empty buffer:
// exact cone), mask (B, m), task (R, 6); outputs lower, upper (B), direction
// (B, 6), weights (B, 7), task_scale (B), status, iterations (B), diag (B, 4),
// labels (B, 7, m, 4).
static ffi::Error ContactsImpl(ffi::AnyBuffer basis, ffi::AnyBuffer rim, ffi::Buffer<ffi::PRED> mask,
                               ffi::AnyBuffer task, ffi::Buffer<ffi::F32> fp,
                               ffi::Buffer<ffi::S32> ip, ffi::Result<ffi::AnyBuffer> lo,
                               ffi::Result<ffi::AnyBuffer> hi, ffi::Result<ffi::AnyBuffer> dir,
                               ffi::Result<ffi::AnyBuffer> wts, ffi::Result<ffi::AnyBuffer> ts,
                               ffi::Result<ffi::Buffer<ffi::S32>> st,
                               ffi::Result<ffi::Buffer<ffi::S32>> it,
                               ffi::Result<ffi::Buffer<ffi::S32>> dg,
                               ffi::Result<ffi::AnyBuffer> labels) {
  if (auto e = check_params(fp, ip); e.failure()) return e;
  if (basis.element_type() == ffi::DataType::F32)
    return contacts_typed<float>(basis, rim, mask, task, fp, ip,
                                 outputs<float>(lo, hi, dir, wts, ts, st, it, dg),
                                 static_cast<float*>(labels->untyped_data()));
  if (basis.element_type() == ffi::DataType::F64)
    return contacts_typed<double>(basis, rim, mask, task, fp, ip,
                                  outputs<double>(lo, hi, dir, wts, ts, st, it, dg),
                                  static_cast<double*>(labels->untyped_data()));
  return ffi::Error::InvalidArgument("gqjax engine: basis must be float32 or float64");
}

namespace {
template <class T, bool kMinkowski>
ffi::Error sets_typed(ffi::AnyBuffer pts, ffi::Buffer<ffi::PRED> mask, ffi::AnyBuffer task,
                      ffi::Buffer<ffi::F32> fp, ffi::Buffer<ffi::S32> ip, Outputs<T> out,
                      int32_t* labels) {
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
  const float* f = fp.typed_data();
  const int32_t* i = ip.typed_data();
  const Settings s = read_settings<T>(f, i);
  const Sizes sz = sizes_of(s);
  const Task<T> tk = make_task<T>(task, i[kTaskKind]);
  const T* pp = static_cast<const T*>(pts.untyped_data());
  const bool* mp = mask.typed_data();
  parallel_rows(B, thread_count(B, i[kThreads]), sz, [&](int64_t g, Workspace& ws) {
    Result r;
    if constexpr (kMinkowski) {
      MinkowskiOracle<T> o{pp + g * per * 6, mp + g * per, m, k};
      Solver<MinkowskiOracle<T>, Task<T>> solver(o, tk, s, ws, sz);
      solver.run(&r);
      write_result(r, out, g);
      write_labels(o, r, labels + g * kCorral * m);
    } else {
      PointOracle<T> o{pp + g * per * 6, mp + g * per, k};
      Solver<PointOracle<T>, Task<T>> solver(o, tk, s, ws, sz);
      solver.run(&r);
      write_result(r, out, g);
      write_labels(o, r, labels + g * kCorral);
    }
  });
  return ffi::Error::Success();
}

template <bool kMinkowski>
ffi::Error SetsImpl(ffi::AnyBuffer pts, ffi::Buffer<ffi::PRED> mask, ffi::AnyBuffer task,
                    ffi::Buffer<ffi::F32> fp, ffi::Buffer<ffi::S32> ip,
                    ffi::Result<ffi::AnyBuffer> lo, ffi::Result<ffi::AnyBuffer> hi,
                    ffi::Result<ffi::AnyBuffer> dir, ffi::Result<ffi::AnyBuffer> wts,
                    ffi::Result<ffi::AnyBuffer> ts, ffi::Result<ffi::Buffer<ffi::S32>> st,
                    ffi::Result<ffi::Buffer<ffi::S32>> it, ffi::Result<ffi::Buffer<ffi::S32>> dg,
                    ffi::Result<ffi::Buffer<ffi::S32>> labels) {
  if (auto e = check_params(fp, ip); e.failure()) return e;
  if (pts.element_type() == ffi::DataType::F32)
    return sets_typed<float, kMinkowski>(pts, mask, task, fp, ip,
                                         outputs<float>(lo, hi, dir, wts, ts, st, it, dg),
                                         labels->typed_data());
  if (pts.element_type() == ffi::DataType::F64)
    return sets_typed<double, kMinkowski>(pts, mask, task, fp, ip,
                                          outputs<double>(lo, hi, dir, wts, ts, st, it, dg),
                                          labels->typed_data());
  return ffi::Error::InvalidArgument("gqjax engine: wrenches must be float32 or float64");
}
}  // namespace

#define GQ_COMMON_RETS                                                                  \
  .Ret<ffi::AnyBuffer>().Ret<ffi::AnyBuffer>().Ret<ffi::AnyBuffer>().Ret<ffi::AnyBuffer>() \
      .Ret<ffi::AnyBuffer>().Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<ffi::S32>>()      \
      .Ret<ffi::Buffer<ffi::S32>>()

XLA_FFI_DEFINE_HANDLER_SYMBOL(GqContactsCpu, ContactsImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::AnyBuffer>()
                                  .Arg<ffi::AnyBuffer>()
                                  .Arg<ffi::Buffer<ffi::PRED>>()
                                  .Arg<ffi::AnyBuffer>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>() GQ_COMMON_RETS
                                  .Ret<ffi::AnyBuffer>());

XLA_FFI_DEFINE_HANDLER_SYMBOL(GqPointsCpu, SetsImpl<false>,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::AnyBuffer>()
                                  .Arg<ffi::Buffer<ffi::PRED>>()
                                  .Arg<ffi::AnyBuffer>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>() GQ_COMMON_RETS
                                  .Ret<ffi::Buffer<ffi::S32>>());

XLA_FFI_DEFINE_HANDLER_SYMBOL(GqMinkowskiCpu, SetsImpl<true>,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::AnyBuffer>()
                                  .Arg<ffi::Buffer<ffi::PRED>>()
                                  .Arg<ffi::AnyBuffer>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>() GQ_COMMON_RETS
                                  .Ret<ffi::Buffer<ffi::S32>>());
