// What the CPU and CUDA FFI handlers share: the call's settings, one grasp's
// solve, and writing its result (float32 bounds rounded outward).
#pragma once

#include <cmath>
#include <cstdint>

#include "solver.hpp"

namespace gqeng {

// Layout of the call's runtime parameters (gqjax/engine/ffi.py writes them).
enum FParam { kTolRel, kQFloor, kGapUlps, kZeroUlps, kVisUlps, kDupUlps, kFlatUlps,
              kBoundaryUlps, kGapUlpsIn, kVisUlpsIn, kDupUlpsIn, kDirUlps, kNumF };
// kThreads: CPU worker threads (0: all cores).  kScratchMiB: the CUDA
// handler's workspace budget (resident grasps x Workspace::bytes).
// kGpuLayout: the CUDA workspace layout, 0 structure-of-arrays across the
// resident grasps, 1 one contiguous block per grasp.
enum IParam { kMaxIters, kDistIters, kFacets, kVertices, kHorizon, kVisible, kNormParam,
              kTaskKind, kThreads, kScratchMiB, kGpuLayout, kNumI };

template <class T>
GQ_HD inline double eps_of() { return sizeof(T) == 4 ? 1.1920928955078125e-07 : kEps64; }

template <class T>
inline Settings read_settings(const float* f, const int32_t* i) {
  Settings s;
  s.tol_rel = f[kTolRel]; s.q_floor = f[kQFloor]; s.gap_ulps = f[kGapUlps];
  s.zero_ulps = f[kZeroUlps]; s.vis_ulps = f[kVisUlps]; s.dup_ulps = f[kDupUlps];
  s.flat_ulps_in = f[kFlatUlps]; s.boundary_ulps_in = f[kBoundaryUlps];
  s.gap_ulps_in = f[kGapUlpsIn]; s.vis_ulps_in = f[kVisUlpsIn]; s.dup_ulps_in = f[kDupUlpsIn];
  s.dir_ulps = f[kDirUlps];
  s.eps_in = eps_of<T>();
  s.max_iters = i[kMaxIters]; s.distance_iters = i[kDistIters]; s.facets = i[kFacets];
  s.vertices = i[kVertices]; s.horizon = i[kHorizon]; s.visible = i[kVisible];
  return s;
}

inline Sizes sizes_of(const Settings& s) {
  Sizes z;
  z.F = s.facets < 16 ? 16 : s.facets;
  z.V = s.vertices < 16 ? 16 : s.vertices;
  z.H = s.horizon < 8 ? 8 : s.horizon;
  z.X = s.visible < 8 ? 8 : s.visible;
  return z;
}

// Bounds to the input dtype, rounded outward so that float32 bounds stay
// certified.
template <class T> GQ_HD inline T down(double x) { return (T)x; }
template <class T> GQ_HD inline T up(double x) { return (T)x; }
template <> GQ_HD inline float down<float>(double x) {
  float f = (float)x;
  return (double)f > x ? nextafterf(f, -INFINITY) : f;
}
template <> GQ_HD inline float up<float>(double x) {
  float f = (float)x;
  return (double)f < x ? nextafterf(f, INFINITY) : f;
}

// Diagnostics per grasp (gqjax/engine/ffi.py names them).
constexpr int kNumDiag = 6;

template <class T>
struct Outputs {
  T *lower, *upper, *direction, *weights, *task_scale;
  int32_t *status, *iterations, *diag;
};

template <class T>
GQ_HD inline void write_result(const Result& r, const Outputs<T>& o, int64_t g) {
  o.lower[g] = down<T>(r.lower);
  o.upper[g] = up<T>(r.upper);
  o.task_scale[g] = (T)r.task_scale;
  o.status[g] = r.status;
  o.iterations[g] = r.iterations;
  for (int k = 0; k < kDim; ++k) o.direction[g * kDim + k] = (T)r.direction[k];
  for (int k = 0; k < kCorral; ++k) o.weights[g * kCorral + k] = (T)r.weights[k];
  int32_t* d = o.diag + g * kNumDiag;
  d[0] = r.peak_facets;
  d[1] = r.peak_horizon;
  d[2] = r.peak_visible;
  d[3] = r.distance_iterations;
  d[4] = r.refined_iterations;
  d[5] = r.direction_floor;
}

// Labels of the support set, as gqjax.support's oracles define them.
template <class T>
GQ_HD inline void write_labels(const ContactOracle<T>& o, const Result& r, T* out) {
  double c[4 * kMaxContacts];
  const int L = o.m * 4;
  for (int i = 0; i < kCorral; ++i) {
    if (i < r.nlabels) {
      o.coefficients(r.label_dirs[i], c);
      for (int q = 0; q < L; ++q) out[i * L + q] = (T)c[q];
    } else {
      for (int q = 0; q < L; ++q) out[i * L + q] = (T)0;
    }
  }
}

template <class T>
GQ_HD inline void write_labels(const PointOracle<T>& o, const Result& r, int32_t* out) {
  for (int i = 0; i < kCorral; ++i) {
    double h;
    out[i] = i < r.nlabels ? o.argmax(r.label_dirs[i], &h) : 0;
    if (out[i] < 0) out[i] = 0;
  }
}

template <class T>
GQ_HD inline void write_labels(const MinkowskiOracle<T>& o, const Result& r, int32_t* out) {
  int idx[kMaxContacts * 4];
  for (int i = 0; i < kCorral; ++i) {
    if (i < r.nlabels) o.argmax(r.label_dirs[i], idx);
    for (int j = 0; j < o.m; ++j) out[i * o.m + j] = i < r.nlabels && idx[j] >= 0 ? idx[j] : 0;
  }
}

// One grasp of a batch, solved on a workspace: the row functors that both
// handlers run (the CPU on a thread pool, CUDA one thread per grasp).
template <class T>
struct ContactRows {
  const T* basis;   // (B, m, 4, 6)
  const T* rim;     // (k, 4), k = 0: exact cone
  const bool* mask; // (B, m)
  int m, k, norm;
  Task<T> task;
  Settings s;
  Sizes sz;
  Outputs<T> out;
  T* labels;        // (B, 7, m, 4)

  GQ_HD void operator()(int64_t g, Workspace& ws) const {
    ContactOracle<T> o{basis + g * m * 24, rim, mask + g * m, m, k, norm};
    Solver<ContactOracle<T>, Task<T>> solver(o, task, s, ws, sz);
    Result r;
    solver.run(&r);
    write_result(r, out, g);
    write_labels(o, r, labels + g * kCorral * m * 4);
  }
};

template <class T>
struct PointRows {
  const T* pts;     // (B, n, 6)
  const bool* mask; // (B, n)
  int n;
  Task<T> task;
  Settings s;
  Sizes sz;
  Outputs<T> out;
  int32_t* labels;  // (B, 7)

  GQ_HD void operator()(int64_t g, Workspace& ws) const {
    PointOracle<T> o{pts + g * n * kDim, mask + g * n, n};
    Solver<PointOracle<T>, Task<T>> solver(o, task, s, ws, sz);
    Result r;
    solver.run(&r);
    write_result(r, out, g);
    write_labels(o, r, labels + g * kCorral);
  }
};

template <class T>
struct MinkowskiRows {
  const T* sets;    // (B, m, k, 6)
  const bool* mask; // (B, m, k)
  int m, k;
  Task<T> task;
  Settings s;
  Sizes sz;
  Outputs<T> out;
  int32_t* labels;  // (B, 7, m)

  GQ_HD void operator()(int64_t g, Workspace& ws) const {
    const int64_t per = (int64_t)m * k;
    MinkowskiOracle<T> o{sets + g * per * kDim, mask + g * per, m, k};
    Solver<MinkowskiOracle<T>, Task<T>> solver(o, task, s, ws, sz);
    Result r;
    solver.run(&r);
    write_result(r, out, g);
    write_labels(o, r, labels + g * kCorral * m);
  }
};

}  // namespace gqeng
