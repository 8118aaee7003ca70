// The engine's per-grasp solver, written once for the host and for CUDA.
//
// Q = min_{|u|=1} h_W(u) of one grasp's wrench space W, given only its
// support oracle (support.hpp), in two phases:
//
//  1. Distance phase (Wolfe 1976, driven by support queries as in GJK): a
//     corral of at most 7 affinely independent support points whose hull's
//     minimum-norm point x approaches dist(0, W).  Q in [-|x|, min h_W(u)]
//     when the origin is outside W.  Near W's boundary x is settled to full
//     relative precision (twice-double residuals), so that the bounds close
//     to the tolerance there too.
//  2. Hull growth (seed 000's PQHGWS on a support oracle, i.e. EPA in 6-D):
//     grow an inner polytope P of support points around the origin; P's
//     nearest facet bounds Q from below (P is inside W), every queried facet
//     normal bounds it from above.  Beneath-beyond insertion of each new
//     support point.
//
// Arithmetic is float64 whatever the input dtype.
//
// Robustness on cocircular input (issue 19, item 4): one contact's rim is a
// circle in a 2-flat, so many facets are exactly coplanar in exact arithmetic.
// The solver does not need an exactly convex hull: the lower bound min_F b_F
// holds for any closed, consistently oriented simplicial surface around the
// origin whose vertices lie in W (the surface is star-shaped about the origin
// when every b_F > 0, so the ball of radius min b_F is inside it, and it is
// inside conv(vertices) <= W).  So insertion uses a visibility margin (a point
// must clear a facet plane by `vis` to see it) and checks its own result:
// every new facet must be well-shaped (no sliver), locally convex across its
// horizon ridge to the margin, and the horizon must close (each 4-face in two
// new facets).  A failed check retries with other margins (x8, x64, 0, -vis:
// the last ones replace near-coplanar facets too, as Qhull's facet merging
// would); if every margin fails, the point is dropped and the grasp stops
// with its (valid) bounds.  The same rule runs in the C++ reference.
//
// Storage: every array of a grasp's workspace is addressed through a stride,
// so one code serves a contiguous per-thread workspace (CPU, stride 1) and a
// structure-of-arrays workspace shared by a whole GPU launch (stride = grasps
// per launch), where a warp's loads of the same element coalesce.
#pragma once

#include <cmath>
#include <cstdint>

#include "support.hpp"
#include "twice_double.hpp"

#ifdef GQENG_DEBUG
#include <cstdio>
#define GQ_FAIL(why) std::fprintf(stderr, "insert fail: %s (margin %g)\n", why, t)
#else
#define GQ_FAIL(why) ((void)0)
#endif

namespace gqeng {

// Status bits (gqjax.engine.Status).
enum : int32_t {
  kConverged = 1,
  kNotForceClosure = 2,
  kDegenerate = 4,
  kMaxIterations = 8,
  kCapacity = 16,
  kInvalidInput = 32,
  kBoundary = 64,
};

// Runtime settings of a call (gqjax.engine.config turns gqjax.defaults into
// these; none is a compile key).
struct Settings {
  double tol_rel;        // relative stopping tolerance
  double q_floor;        // |Q| below q_floor * S is "near zero" for tol_rel
  double gap_ulps;       // rounding floor of a gap, in float64 ulps of S
  double zero_ulps;      // |x| under this (ulps of S) means the origin is in W
  double vis_ulps;       // visibility margin (float64 ulps of S)
  double dup_ulps;       // duplicate support point (float64 ulps of S)
  double flat_ulps_in;   // flat W (ulps of the INPUT dtype times S)
  double boundary_ulps_in;  // |Q| within this (input ulps of S): BOUNDARY
  double eps_in;         // epsilon of the input dtype
  // The same floors in input ulps: float32 input perturbs the cocircular
  // structure by a few float32 ulps, so near-coplanar facets sit that far
  // apart and the float64 margins alone would let insertions fail.
  double gap_ulps_in, vis_ulps_in, dup_ulps_in;
  // Rounding floor of a plain distance-phase gap, in float64 ulps of
  // S * S / |x|: the separating direction u = -x / |x| of an x summed from
  // points of norm S is known to eps S / |x| in angle, so h_W(u) (the upper
  // bound) is uncertain by about eps S^2 / |x|.  Where the gap reaches it,
  // distance() settles x instead; the floor judges only unsettled ends.
  double dir_ulps;
  int max_iters;         // hull-growth insertions
  int distance_iters;    // distance-phase major iterations
  int facets;            // facet capacity
  int vertices;          // vertex capacity
  int horizon;           // most new facets per insertion
  int visible;           // most facets one insertion deletes
};

constexpr double kEps64 = 2.220446049250313e-16;
constexpr int kWalkMargins = 5;

struct Result {
  double lower, upper, task_scale;
  int32_t status, iterations;
  double direction[kDim];
  double weights[kCorral];
  double label_dirs[kCorral][kDim];  // query direction of each support vertex
  int nlabels;
  int32_t peak_facets, peak_horizon, peak_visible, distance_iterations;
  // Distance-phase solves on settled points (the settle and the major
  // steps after it; 0 when the plain mode closed the gap or found the
  // origin), and 1 where CONVERGED rests on the direction floor alone
  // (Settings::dir_ulps) because settling failed.
  int32_t refined_iterations, direction_floor;
};

// Workspace layout: arrays with a per-grasp length; bind() points them at one
// grasp's slice of a buffer holding `G` grasps.
struct Sizes {
  int F, V, H, X;  // facets, vertices, horizon, visible
  GQ_HD int table() const {  // hash slots for horizon 4-faces (power of two >= 10 H)
    int t = 16;
    while (t < 10 * H) t <<= 1;
    return t;
  }
};

struct Workspace {
  Strided<double> vp, vu;               // vertices: point, query direction (V*6)
  Strided<int32_t> fv, fnb;             // facets: vertex ids, neighbours (F*6)
  Strided<double> fn, fb, fs;           // facets: normal (F*6), offset, score (F)
  Strided<int32_t> fvisit, freel;       // visit epoch (F), free list (F)
  Strided<int32_t> vis, stack;          // visible facets, BFS stack (X)
  Strided<int32_t> hg, hj, hs;          // horizon: visible facet, its ridge slot, the
                                        // outside neighbour's slot back to it (H)
  Strided<int32_t> tv;                  // tentative facets' vertices (H*6)
  Strided<int32_t> tnb;                 // tentative facets' neighbours (H*6)
  Strided<double> tn, tb;               // tentative normals (H*6), offsets (H)
  Strided<int64_t> hkey;                // hash keys (table)
  Strided<int32_t> hval;                // hash values (table)

  // Bytes per grasp, so that G grasps take G * bytes(s).
  GQ_HD static int64_t bytes(const Sizes& s) {
    int64_t d = 8, i = 4, l = 8;
    int64_t T = s.table();
    int64_t b = 0;
    b += 2 * (int64_t)s.V * 6 * d;
    b += 2 * (int64_t)s.F * 6 * i + (int64_t)s.F * 6 * d + 2 * (int64_t)s.F * d;
    b += 2 * (int64_t)s.F * i + 2 * (int64_t)s.X * i + 3 * (int64_t)s.H * i;
    b += 2 * (int64_t)s.H * 6 * i + (int64_t)s.H * 6 * d + (int64_t)s.H * d;
    b += T * l + T * i;
    return b + 64;  // alignment slack
  }

  // Binds the workspace of grasp g of G in `base` (SoA when G > 1).
  GQ_HD void bind(char* base, const Sizes& s, int64_t G, int64_t g) {
    int64_t off = 0;
    auto take = [&](auto& arr, int64_t len) {
      using E = typename std::remove_reference<decltype(arr.p[0])>::type;
      off = (off + 7) & ~int64_t(7);
      arr.p = reinterpret_cast<E*>(base + off) + g;
      arr.s = G;
      off += len * G * (int64_t)sizeof(E);
    };
    int64_t T = s.table();
    take(vp, (int64_t)s.V * 6); take(vu, (int64_t)s.V * 6);
    take(fv, (int64_t)s.F * 6); take(fnb, (int64_t)s.F * 6);
    take(fn, (int64_t)s.F * 6); take(fb, s.F); take(fs, s.F);
    take(fvisit, s.F); take(freel, s.F);
    take(vis, s.X); take(stack, s.X);
    take(hg, s.H); take(hj, s.H); take(hs, s.H);
    take(tv, (int64_t)s.H * 6); take(tnb, (int64_t)s.H * 6);
    take(tn, (int64_t)s.H * 6); take(tb, s.H);
    take(hkey, T); take(hval, T);
  }
};

// ---------------------------------------------------------------------------
// Small dense algebra (6-D)
// ---------------------------------------------------------------------------

GQ_HD inline double dot6(const double* a, const double* b) {
  double s = 0.0;
  for (int k = 0; k < kDim; ++k) s += a[k] * b[k];
  return s;
}

// Unit normal of the hyperplane through 6 points (rows of v), by Householder
// QR of the 5 edge vectors: the last column of Q is orthogonal to all of them.
// Returns the smallest |R_kk| relative to the longest edge (a sliver measure:
// 0 for affinely dependent points).
GQ_HD inline double hyperplane6(const double v[kDim][kDim], double* n) {
  double A[kDim][kDim - 1];  // columns: edges v_k - v_0
  double longest = 0.0;
  for (int c = 0; c < kDim - 1; ++c) {
    double s = 0.0;
    for (int r = 0; r < kDim; ++r) {
      A[r][c] = v[c + 1][r] - v[0][r];
      s += A[r][c] * A[r][c];
    }
    longest = fmax(longest, s);
  }
  longest = sqrt(longest);
  double hv[kDim - 1][kDim];  // Householder vectors
  double rmin = INFINITY;
  for (int c = 0; c < kDim - 1; ++c) {
    double norm = 0.0;
    for (int r = c; r < kDim; ++r) norm += A[r][c] * A[r][c];
    norm = sqrt(norm);
    double alpha = A[c][c] > 0 ? -norm : norm;
    for (int r = 0; r < kDim; ++r) hv[c][r] = r < c ? 0.0 : A[r][c];
    hv[c][c] -= alpha;
    double vv = 0.0;
    for (int r = c; r < kDim; ++r) vv += hv[c][r] * hv[c][r];
    rmin = fmin(rmin, fabs(alpha));
    if (vv > 0) {
      for (int cc = c; cc < kDim - 1; ++cc) {
        double s = 0.0;
        for (int r = c; r < kDim; ++r) s += hv[c][r] * A[r][cc];
        s = 2.0 * s / vv;
        for (int r = c; r < kDim; ++r) A[r][cc] -= s * hv[c][r];
      }
      for (int r = 0; r < kDim; ++r) hv[c][r] /= sqrt(vv);
    }
  }
  // n = Q e_6 = H_0 H_1 ... H_4 e_6.
  for (int r = 0; r < kDim; ++r) n[r] = r == kDim - 1 ? 1.0 : 0.0;
  for (int c = kDim - 2; c >= 0; --c) {
    double s = 0.0;
    for (int r = 0; r < kDim; ++r) s += hv[c][r] * n[r];
    for (int r = 0; r < kDim; ++r) n[r] -= 2.0 * s * hv[c][r];
  }
  double nn = sqrt(dot6(n, n));
  for (int r = 0; r < kDim; ++r) n[r] /= nn;
  return longest > 0 ? rmin / longest : 0.0;
}

// Solves the k x k system M z = rhs in place (partial pivoting).  Returns
// false when a pivot is below `tiny` times the largest diagonal entry.
GQ_HD inline bool solve_small(double M[kCorral][kCorral], double* rhs, int k, double tiny) {
  double scale = 0.0;
  for (int i = 0; i < k; ++i) scale = fmax(scale, fabs(M[i][i]));
  if (!(scale > 0)) return false;
  for (int c = 0; c < k; ++c) {
    int p = c;
    for (int r = c + 1; r < k; ++r)
      if (fabs(M[r][c]) > fabs(M[p][c])) p = r;
    if (!(fabs(M[p][c]) > tiny * scale)) return false;
    if (p != c) {
      for (int j = 0; j < k; ++j) { double t = M[c][j]; M[c][j] = M[p][j]; M[p][j] = t; }
      double t = rhs[c]; rhs[c] = rhs[p]; rhs[p] = t;
    }
    for (int r = c + 1; r < k; ++r) {
      double f = M[r][c] / M[c][c];
      for (int j = c; j < k; ++j) M[r][j] -= f * M[c][j];
      rhs[r] -= f * rhs[c];
    }
  }
  for (int c = k - 1; c >= 0; --c) {
    double s = rhs[c];
    for (int j = c + 1; j < k; ++j) s -= M[c][j] * rhs[j];
    rhs[c] = s / M[c][c];
  }
  return true;
}

// The refinement below works with error-free transformations (twice_double.hpp).
using gqtwice::dot2;
using gqtwice::two_prod;
using gqtwice::two_sum;

// Refinement steps of affine_min_norm's settled solution: each one shrinks
// the error by about eps * cond(E), so a corral of float32-rounded rim points
// (cond ~1e8) needs 2-3; the cap is reached only by a numerically singular
// corral, and then the distance phase keeps its last point and lets the
// direction floor judge its gap.
constexpr int kRefineSteps = 8;

// Minimum-norm point of the affine hull of pts[0..k): weights alpha (sum 1),
// by Householder QR of the edge vectors e_i = p_i - p_0 (least squares
// min |p_0 + E a|): unlike the normal equations this does not square the
// conditioning, which matters near the optimum of a smooth set, where the
// corral's points cluster.  False when an edge is dependent on the others to
// `tiny` (relative to the longest edge).
//
// With `x` given, the solution is also settled to full relative precision
// and x receives the point itself.  The plain point sum alpha_i p_i is only
// accurate to ~eps * S (S = max |p_i|) however small it is, and near the
// boundary of W, at |x| ~ 1e-8 S, that turns its direction by ~1e-8 rad:
// enough to stop Wolfe on a wrong face whose gap certificate is swamped by
// the noise (~eps S^2 / |x|).  The settled x and alpha solve
//   x = sum alpha_i p_i,  sum alpha_i = 1,  (p_j - p_0).x = 0
// by iterative refinement: residuals in twice the working precision on the
// original points (neither the edges nor the cancelling sum rounded),
// corrections from the QR of the rounded edges E = Q1 R:
//   c = -r_x + r_1 p_0,  R^T z = r_e,  w = Q^T c,
//   dx = Q [-z; w_c..],  R da = -z - w_0..c-1,  dalpha_0 = r_1 - sum da.
// False also when the corrections do not reach rounding in kRefineSteps.
GQ_HD inline bool affine_min_norm(const double pts[kCorral][kDim], int k, double tiny,
                                  double* alpha, double* x = nullptr) {
  if (k == 1) {
    alpha[0] = 1.0;
    if (x) for (int r = 0; r < kDim; ++r) x[r] = pts[0][r];
    return true;
  }
  const int c = k - 1;
  double A[kDim][kCorral], V[kCorral][kDim], vvs[kCorral];
  double longest = 0.0;
  for (int j = 0; j < c; ++j) {
    double q = 0.0;
    for (int r = 0; r < kDim; ++r) { A[r][j] = pts[j + 1][r] - pts[0][r]; q += A[r][j] * A[r][j]; }
    longest = fmax(longest, q);
  }
  longest = sqrt(longest);
  if (!(longest > 0)) return false;
  for (int j = 0; j < c; ++j) {
    double norm = 0.0;
    for (int r = j; r < kDim; ++r) norm += A[r][j] * A[r][j];
    norm = sqrt(norm);
    if (!(norm > tiny * longest)) return false;
    double alpha_j = A[j][j] > 0 ? -norm : norm;
    for (int r = 0; r < kDim; ++r) V[j][r] = r < j ? 0.0 : A[r][j];
    V[j][j] -= alpha_j;
    double vv = 0.0;
    for (int r = j; r < kDim; ++r) vv += V[j][r] * V[j][r];
    vvs[j] = vv;
    if (vv > 0)
      for (int cc = j; cc < c; ++cc) {
        double s2 = 0.0;
        for (int r = j; r < kDim; ++r) s2 += V[j][r] * A[r][cc];
        s2 = 2.0 * s2 / vv;
        for (int r = j; r < kDim; ++r) A[r][cc] -= s2 * V[j][r];
      }
  }
  // y <- Q^T y, or Q y.
  auto reflect = [&](double* y, bool transpose) {
    for (int t = 0; t < c; ++t) {
      const int j = transpose ? t : c - 1 - t;
      if (!(vvs[j] > 0)) continue;
      double s2 = 0.0;
      for (int r = j; r < kDim; ++r) s2 += V[j][r] * y[r];
      s2 = 2.0 * s2 / vvs[j];
      for (int r = j; r < kDim; ++r) y[r] -= s2 * V[j][r];
    }
  };
  // Least squares min |y + E d| for y = p_0, then once more for the
  // residual point (one step of iterative refinement: a polytope's corral
  // then meets the rounding floor, so a repeated support point means x is
  // final, not that the solve drifted).
  double d[kCorral];
  for (int j = 1; j < k; ++j) alpha[j] = 0.0;
  for (int pass = 0; pass < 2; ++pass) {
    double y[kDim];
    for (int r = 0; r < kDim; ++r) {
      double xr = pts[0][r];
      for (int j = 1; j < k; ++j) xr += alpha[j] * (pts[j][r] - pts[0][r]);
      y[r] = -xr;
    }
    reflect(y, true);
    for (int j = c - 1; j >= 0; --j) {
      double t = y[j];
      for (int cc = j + 1; cc < c; ++cc) t -= A[j][cc] * d[cc];
      d[j] = t / A[j][j];
    }
    for (int j = 0; j < c; ++j) alpha[j + 1] += d[j];
  }
  double s = 0.0;
  for (int j = 1; j < k; ++j) s += alpha[j];
  alpha[0] = 1.0 - s;
  if (!x) return true;

  double smax = 0.0;
  for (int i = 0; i < k; ++i)
    for (int r = 0; r < kDim; ++r) smax = fmax(smax, fabs(pts[i][r]));
  for (int r = 0; r < kDim; ++r) {
    double xr = pts[0][r];
    for (int j = 1; j < k; ++j) xr += alpha[j] * (pts[j][r] - pts[0][r]);
    x[r] = xr;
  }
  for (int step = 0; step < kRefineSteps; ++step) {
    // r_x = x - sum alpha_i p_i and r_1 = 1 - sum alpha_i, twice-double sums.
    double cv[kDim];
    for (int r = 0; r < kDim; ++r) {
      double hi = x[r], lo = 0.0;
      for (int i = 0; i < k; ++i) {
        double pr, pe, t, te;
        two_prod(-alpha[i], pts[i][r], &pr, &pe);
        two_sum(hi, pr, &t, &te);
        hi = t;
        lo += te + pe;
      }
      cv[r] = -(hi + lo);
    }
    double r1 = 1.0, r1lo = 0.0;
    for (int i = 0; i < k; ++i) {
      double t, te;
      two_sum(r1, -alpha[i], &t, &te);
      r1 = t;
      r1lo += te;
    }
    r1 += r1lo;
    for (int r = 0; r < kDim; ++r) cv[r] += r1 * pts[0][r];
    // r_e,j = p_j.x - p_0.x: once x is nearly orthogonal to the edges the
    // two Dot2 values are close and their difference is exact (Sterbenz).
    double h0, l0, z[kCorral];
    dot2<kDim>(pts[0], x, &h0, &l0);
    for (int j = 0; j < c; ++j) {
      double hj, lj;
      dot2<kDim>(pts[j + 1], x, &hj, &lj);
      double t = (hj - h0) + (lj - l0);
      for (int i = 0; i < j; ++i) t -= A[i][j] * z[i];  // R^T z = r_e
      z[j] = t / A[j][j];
    }
    reflect(cv, true);
    for (int j = 0; j < c; ++j) d[j] = -z[j] - cv[j];
    for (int j = c - 1; j >= 0; --j) {
      double t = d[j];
      for (int cc = j + 1; cc < c; ++cc) t -= A[j][cc] * d[cc];
      d[j] = t / A[j][j];
    }
    for (int j = 0; j < c; ++j) cv[j] = -z[j];
    reflect(cv, false);  // cv is now dx
    double dsum = 0.0, damax = 0.0, dxmax = 0.0, xmax = 0.0, amax = 1.0;
    for (int j = 0; j < c; ++j) {
      alpha[j + 1] += d[j];
      dsum += d[j];
      damax = fmax(damax, fabs(d[j]));
    }
    alpha[0] += r1 - dsum;
    for (int i = 0; i < k; ++i) amax = fmax(amax, fabs(alpha[i]));
    for (int r = 0; r < kDim; ++r) {
      x[r] += cv[r];
      dxmax = fmax(dxmax, fabs(cv[r]));
      xmax = fmax(xmax, fabs(x[r]));
    }
    // Settled once the corrections are at the rounding of x and alpha (x at
    // the origin, when aff(P) holds it, only to the residuals' eps^2 level).
    if (dxmax <= 4.0 * kEps64 * (xmax + kEps64 * amax * smax) && damax <= 4.0 * kEps64 * amax)
      return true;
  }
  return false;
}

// ---------------------------------------------------------------------------
// The solver
// ---------------------------------------------------------------------------

template <class Oracle, class Task>
class Solver {
 public:
  GQ_HD Solver(const Oracle& o, const Task& t, const Settings& cfg, Workspace& ws,
               const Sizes& sz)
      : o_(o), t_(t), c_(cfg), w_(ws), sz_(sz) {}

  GQ_HD void run(Result* res) {
    init(res);
    if (!o_.finite()) {  // defence in depth: callers sanitise rows first
      res->status = kInvalidInput | kNotForceClosure;
      res->lower = -INFINITY; res->upper = INFINITY;
      return;
    }
    S_ = o_.scale();
    gap_floor_ = fmax(c_.gap_ulps * kEps64, c_.gap_ulps_in * c_.eps_in) * S_;
    // The origin is in W to the precision of the input (float32 input rounds
    // a boundary grasp's W by a few input ulps of S).
    zero_tol_ = fmax(c_.zero_ulps * kEps64, c_.boundary_ulps_in * c_.eps_in) * S_;
    vis_ = fmax(c_.vis_ulps * kEps64, c_.vis_ulps_in * c_.eps_in) * S_;
    dup_ = fmax(c_.dup_ulps * kEps64, c_.dup_ulps_in * c_.eps_in) * S_;
    flat_ = fmax(c_.flat_ulps_in * c_.eps_in, 1e3 * kEps64) * S_;
    zero_band_ = fmax(c_.boundary_ulps_in * c_.eps_in * S_, gap_floor_ + zero_tol_);
    distance(res);
    if (inside_) hull(res);
    finish(res);
  }

 private:
  const Oracle& o_;
  const Task& t_;
  const Settings& c_;
  Workspace& w_;
  Sizes sz_;
  double S_ = 1, gap_floor_ = 0, zero_tol_ = 0, vis_ = 0, dup_ = 0, flat_ = 0, zero_band_ = 0;
  // Distance phase state.
  double cp_[kCorral][kDim], cu_[kCorral][kDim], cw_[kCorral];
  int nc_ = 0;
  double x_[kDim];
  double upper_ = INFINITY, upper_dir_[kDim];
  bool inside_ = false, dist_converged_ = false, dist_stalled_ = false;
  bool dist_floor_ = false;  // the distance gap is judged by the direction floor
  // Hull state.
  int nv_ = 0, nf_ = 0, live_ = 0, nfree_ = 0, epoch_ = 0;
  double interior_[kDim];
  bool hull_done_ = false, hull_converged_ = false, capacity_ = false, degenerate_ = false,
       flat_set_ = false, origin_in_p_ = false;
  int best_ = -1, hull_iters_ = 0;
  double hull_lower_ = -INFINITY;

  GQ_HD double tol_abs(double q) const {
    return fmax(c_.tol_rel * fmax(fabs(q), c_.q_floor * S_), gap_floor_);
  }
  // The same for a distance-phase gap at |x| = nx (Settings::dir_ulps).
  GQ_HD double tol_dist(double nx) const {
    return fmax(tol_abs(-nx), nx > 0 ? c_.dir_ulps * kEps64 * S_ * (S_ / nx) : 0.0);
  }

  GQ_HD void init(Result* r) {
    r->lower = -INFINITY; r->upper = INFINITY; r->task_scale = 1.0;
    r->status = 0; r->iterations = 0; r->nlabels = 0;
    for (int k = 0; k < kDim; ++k) r->direction[k] = 0.0;
    for (int k = 0; k < kCorral; ++k) {
      r->weights[k] = 0.0;
      for (int j = 0; j < kDim; ++j) r->label_dirs[k][j] = 0.0;
    }
    r->peak_facets = r->peak_horizon = r->peak_visible = r->distance_iterations = 0;
    r->refined_iterations = r->direction_floor = 0;
  }

  // Support value (task-scaled when a task set is given) and point at u.
  GQ_HD double query(const double* u, double* p, double* hk_out) {
    double h = o_.support(u, p);
    double hk = t_.value(u);
    if (hk_out) *hk_out = hk;
    return h;
  }

  // ---- distance phase ----------------------------------------------------
  // Wolfe's iteration in two modes.  The plain mode forms x as the weighted
  // sum of the corral, accurate only to ~eps S however small |x| is, so its
  // gap means nothing below the direction floor (tol_dist, ~eps S^2 / |x|),
  // which near the boundary of W is far above the tolerance: there the
  // plain mode can stop on a wrong face with its bounds 1e-8 S apart.
  // Wherever the plain mode stops short of tol_abs (gap under the floor, or
  // rounding stalls it), the corral is settled to full relative precision
  // (affine_min_norm with x) and Wolfe goes on with settled minimizers,
  // whose gaps are accurate to a few eps S, until the gap is within
  // tol_abs.  Only where settling fails (a numerically singular corral, a
  // step whose decrease rounding hides, the iteration limit) does the floor
  // still decide CONVERGED, and Result::direction_floor records it.
  GQ_HD void distance(Result* res) {
    double u0[kDim] = {1, 0, 0, 0, 0, 0};
    o_.support(u0, cp_[0]);
    for (int k = 0; k < kDim; ++k) { cu_[0][k] = u0[k]; x_[k] = cp_[0][k]; upper_dir_[k] = u0[k]; }
    cw_[0] = 1.0;
    nc_ = 1;
    int it = 0;
    const double tiny = 1e-12;
    bool settled = false;  // x_ is the settled minimizer of the corral's hull
    bool settle = false;   // the plain mode stopped: settle the corral next
    while (it < c_.distance_iters) {
      double nx = sqrt(dot6(x_, x_));
      if (nx <= zero_tol_) { inside_ = true; break; }
      double u[kDim], p[kDim];
      for (int k = 0; k < kDim; ++k) u[k] = -x_[k] / nx;
      double h = o_.support(u, p);
      if (h < upper_) { upper_ = h; for (int k = 0; k < kDim; ++k) upper_dir_[k] = u[k]; }
      double lower = -nx;
      if (upper_ - lower <= tol_abs(lower)) { dist_converged_ = true; break; }
      double tabs = settled ? tol_abs(lower) : tol_dist(nx);
      if (upper_ - lower <= tabs) settle = true;
      if (!settle) {
        bool dup = false;
        for (int i = 0; i < nc_; ++i) {
          double d2 = 0.0;
          for (int k = 0; k < kDim; ++k) { double t = cp_[i][k] - p[k]; d2 += t * t; }
          if (sqrt(d2) <= dup_) dup = true;
        }
        // No point improves on x: for a polytope x is the nearest point.
        if (dup || dot6(p, x_) >= dot6(x_, x_) - 0.5 * tabs * nx || nc_ == kCorral) {
#ifdef GQENG_DEBUG
          std::fprintf(stderr, "dist stop: settled=%d dup=%d k=%d gap=%g\n", (int)settled,
                       (int)dup, nc_, upper_ - lower);
#endif
          settle = true;
        }
      }
      if (settle && settled) { dist_stalled_ = true; dist_floor_ = true; break; }
      // Major step: add p with weight 0, then Wolfe's minor cycles (a settle
      // runs them on the corral alone, from its current weights).
      double P[kCorral][kDim], U[kCorral][kDim], w[kCorral];
      int k = nc_;
      for (int i = 0; i < k; ++i) {
        w[i] = cw_[i];
        for (int j = 0; j < kDim; ++j) { P[i][j] = cp_[i][j]; U[i][j] = cu_[i][j]; }
      }
      if (!settle) {
        for (int j = 0; j < kDim; ++j) { P[k][j] = p[j]; U[k][j] = u[j]; }
        w[k] = 0.0;
        ++k;
      }
      const bool settling = settle, exact = settled || settle;
      double xn[kDim] = {0, 0, 0, 0, 0, 0};
      bool ok = false;
      for (int minor = 0; minor <= 2 * kCorral + 2; ++minor) {
        double a[kCorral];
        if (!affine_min_norm(P, k, tiny, a, exact ? xn : nullptr)) break;
        bool interior = true;
        for (int i = 0; i < k; ++i) if (!(a[i] > 0)) interior = false;
        if (interior) { for (int i = 0; i < k; ++i) w[i] = a[i]; ok = true; break; }
        double theta = 1.0;
        int drop = -1;
        for (int i = 0; i < k; ++i) {
          if (a[i] <= 0) {
            double den = w[i] - a[i];
            double r = den > 0 ? w[i] / den : 0.0;
            if (drop < 0 || r < theta) { theta = r; drop = i; }
          }
        }
        theta = fmin(fmax(theta, 0.0), 1.0);
        int kk = 0;
        double tot = 0.0;
        for (int i = 0; i < k; ++i) {
          double wi = w[i] + theta * (a[i] - w[i]);
          if (i == drop || !(wi > 0)) continue;
          w[kk] = wi; tot += wi;
          for (int j = 0; j < kDim; ++j) { P[kk][j] = P[i][j]; U[kk][j] = U[i][j]; }
          ++kk;
        }
        k = kk;
        if (k == 0 || !(tot > 0)) break;
        for (int i = 0; i < k; ++i) w[i] /= tot;
      }
      // A settled x is the minimizer itself; its weights sum to 1 to rounding.
      if (ok && !exact)
        for (int i = 0; i < k; ++i) for (int j = 0; j < kDim; ++j) xn[j] += w[i] * P[i][j];
      if (settling) {
        if (!ok) { dist_stalled_ = true; dist_floor_ = true; break; }
        settle = false;
        settled = true;
      } else if (!ok || sqrt(dot6(xn, xn)) >= nx) {
        // Settled steps stop here: their |x| is accurate to eps |x|, so a
        // step that does not decrease it is a rounding stall.
        if (settled) { dist_stalled_ = true; dist_floor_ = true; break; }
        // Wolfe's |x| decreases strictly in exact arithmetic.  Near the
        // optimum of a smooth set the corral's points cluster and the affine
        // solve becomes singular to rounding; then take a Frank-Wolfe step
        // instead (line search from x toward p, which strictly decreases |x|
        // since p passed the progress test) over the corral plus p, if it
        // has room; if not, the plain mode has stopped.
        double d[kDim];
        for (int j = 0; j < kDim; ++j) d[j] = p[j] - x_[j];
        double dd = dot6(d, d);
        double theta = dd > 0 ? fmin(fmax(-dot6(x_, d) / dd, 0.0), 1.0) : 0.0;
        if (!(theta > 0) || nc_ >= kCorral) {
#ifdef GQENG_DEBUG
          std::fprintf(stderr, "dist stop: ok=%d k=%d gap=%g\n", (int)ok, k, upper_ - lower);
#endif
          settle = true;
          continue;
        }
        k = nc_ + 1;
        for (int i = 0; i < nc_; ++i) {
          w[i] = (1.0 - theta) * cw_[i];
          for (int j = 0; j < kDim; ++j) { P[i][j] = cp_[i][j]; U[i][j] = cu_[i][j]; }
        }
        w[nc_] = theta;
        for (int j = 0; j < kDim; ++j) {
          P[nc_][j] = p[j]; U[nc_][j] = u[j];
          xn[j] = x_[j] + theta * d[j];
        }
      }
      nc_ = k;
      for (int i = 0; i < k; ++i) {
        cw_[i] = w[i];
        for (int j = 0; j < kDim; ++j) { cp_[i][j] = P[i][j]; cu_[i][j] = U[i][j]; }
      }
      for (int j = 0; j < kDim; ++j) x_[j] = xn[j];
      if (exact) ++res->refined_iterations;
      // A settle adds no point (and happens once): not a major iteration.
      if (!settling) ++it;
    }
    if (!inside_ && !dist_converged_ && !dist_stalled_) {
      // Iteration limit: one last check of the origin; otherwise the floor
      // decides (settling did not get to finish).
      if (sqrt(dot6(x_, x_)) <= zero_tol_) inside_ = true;
      else dist_floor_ = true;
    }
    res->distance_iterations = it;
    res->iterations = it;
  }

  // ---- hull growth ---------------------------------------------------------
  GQ_HD int alloc_facet() {
    if (nfree_ > 0) return w_.freel[--nfree_];
    if (nf_ >= sz_.F) return -1;
    return nf_++;
  }

  GQ_HD void vertex(int i, double* p) const {
    for (int k = 0; k < kDim; ++k) p[k] = w_.vp[(int64_t)i * kDim + k];
  }

  // Normal (away from interior_) and offset of the facet on vertex ids v.
  // Returns the sliver measure.
  GQ_HD double facet_plane(const int32_t* v, double* n, double* b) const {
    double pts[kDim][kDim];
    for (int i = 0; i < kDim; ++i) vertex(v[i], pts[i]);
    double q = hyperplane6(pts, n);
    double s = 0.0, sc = 0.0;
    for (int i = 0; i < kDim; ++i) { s += dot6(n, pts[i]); }
    s /= kDim;
    sc = dot6(n, interior_);
    if (sc > s) { for (int k = 0; k < kDim; ++k) n[k] = -n[k]; s = -s; }
    *b = s;
    return q;
  }

  GQ_HD double score_of(const double* n, double b) {
    if (!t_.active()) return b;
    double hk = t_.value(n);
    return hk > 0 ? b / hk : INFINITY;
  }

  GQ_HD bool add_vertex(const double* p, const double* u) {
    if (nv_ >= sz_.V) return false;
    for (int k = 0; k < kDim; ++k) {
      w_.vp[(int64_t)nv_ * kDim + k] = p[k];
      w_.vu[(int64_t)nv_ * kDim + k] = u[k];
    }
    ++nv_;
    return true;
  }

  // Completes the corral to a full-dimensional simplex; false if W is flat.
  GQ_HD bool initial_simplex() {
    // Orthonormal basis of the corral's edge directions (modified Gram-Schmidt).
    double Q[kDim][kDim];
    int rank = 0;
    double base[kDim];
    for (int k = 0; k < kDim; ++k) base[k] = cp_[0][k];
    if (!add_vertex(cp_[0], cu_[0])) return false;
    auto try_add = [&](const double* p, const double* u) -> bool {
      double e[kDim];
      for (int k = 0; k < kDim; ++k) e[k] = p[k] - base[k];
      for (int pass = 0; pass < 2; ++pass)
        for (int r = 0; r < rank; ++r) {
          double s = dot6(e, Q[r]);
          for (int k = 0; k < kDim; ++k) e[k] -= s * Q[r][k];
        }
      double ne = sqrt(dot6(e, e));
      if (!(ne > flat_)) return false;
      for (int k = 0; k < kDim; ++k) Q[rank][k] = e[k] / ne;
      ++rank;
      return add_vertex(p, u);
    };
    for (int i = 1; i < nc_ && rank < kDim; ++i) try_add(cp_[i], cu_[i]);
    // Directions the corral lacks: the coordinate axis least in span(Q),
    // made orthogonal to it, queried both ways; the farther point is taken.
    while (rank < kDim) {
      double d[kDim];
      double best = -1.0;
      for (int a = 0; a < kDim; ++a) {
        double e[kDim] = {0, 0, 0, 0, 0, 0};
        e[a] = 1.0;
        for (int pass = 0; pass < 2; ++pass)
          for (int r = 0; r < rank; ++r) {
            double s = dot6(e, Q[r]);
            for (int k = 0; k < kDim; ++k) e[k] -= s * Q[r][k];
          }
        double ne = dot6(e, e);
        if (ne > best) { best = ne; for (int k = 0; k < kDim; ++k) d[k] = e[k]; }
      }
      double nd = sqrt(dot6(d, d));
      for (int k = 0; k < kDim; ++k) d[k] /= nd;
      double pp[kDim], pm[kDim], dm[kDim];
      for (int k = 0; k < kDim; ++k) dm[k] = -d[k];
      double hp = o_.support(d, pp);
      double hm = o_.support(dm, pm);
      double b0 = dot6(d, base);
      // Both queries bound Q from above (they are unit directions; with a
      // task set only after scaling, which hull() starts afresh).
      if (hp < upper_) { upper_ = hp; for (int k = 0; k < kDim; ++k) upper_dir_[k] = d[k]; }
      if (hm < upper_) { upper_ = hm; for (int k = 0; k < kDim; ++k) upper_dir_[k] = dm[k]; }
      double ep = hp - b0, em = hm + b0;
      if (fmax(ep, em) <= flat_) return false;  // W has no extent along d
      bool ok = ep >= em ? try_add(pp, d) : try_add(pm, dm);
      if (!ok && !(ep >= em ? try_add(pm, dm) : try_add(pp, d))) return false;
    }
    return true;
  }

  GQ_HD void build_simplex_facets() {
    for (int k = 0; k < kDim; ++k) {
      double s = 0.0;
      for (int i = 0; i < kCorral; ++i) s += w_.vp[(int64_t)i * kDim + k];
      interior_[k] = s / kCorral;
    }
    for (int f = 0; f < kCorral; ++f) {
      int32_t v[kDim];
      int c = 0;
      for (int i = 0; i < kCorral; ++i) if (i != f) v[c++] = i;
      int slot = alloc_facet();
      double n[kDim], b;
      facet_plane(v, n, &b);
      for (int j = 0; j < kDim; ++j) {
        w_.fv[(int64_t)slot * kDim + j] = v[j];
        // The ridge opposite v[j] is shared with the facet omitting v[j].
        w_.fnb[(int64_t)slot * kDim + j] = v[j];
        w_.fn[(int64_t)slot * kDim + j] = n[j];
      }
      w_.fb[slot] = b;
      w_.fs[slot] = score_of(n, b);
      w_.fvisit[slot] = 0;
    }
    live_ = kCorral;
  }

  GQ_HD bool alive(int f) const { return w_.fvisit[f] >= 0; }

  // One beneath-beyond insertion attempt of vertex `a` (already stored) seen
  // from facet f0 with margin t.  Returns 1 on success, 0 on a failed check
  // (nothing changed), -1 on a capacity overflow.
  GQ_HD int insert(int a, int f0, double t, Result* res) {
    double p[kDim];
    vertex(a, p);
    ++epoch_;
    const int ep = epoch_;
    // BFS over facets that see p.
    int nvis = 0, nst = 0, nh = 0;
    w_.stack[nst++] = f0;
    w_.fvisit[f0] = ep;
    while (nst > 0) {
      int g = w_.stack[--nst];
      if (nvis >= sz_.X) { restore(nvis, ep); return -1; }
      w_.vis[nvis++] = g;
      for (int j = 0; j < kDim; ++j) {
        int h = w_.fnb[(int64_t)g * kDim + j];
        if (w_.fvisit[h] == ep || w_.fvisit[h] == -ep) continue;
        double nh_[kDim];
        for (int k = 0; k < kDim; ++k) nh_[k] = w_.fn[(int64_t)h * kDim + k];
        if (dot6(nh_, p) - w_.fb[h] > t) {
          w_.fvisit[h] = ep;
          if (nst >= sz_.X) { restore(nvis, ep); return -1; }
          w_.stack[nst++] = h;
        } else {
          w_.fvisit[h] = -ep;  // seen, not visible (stays alive: restore below)
        }
      }
    }
    // Horizon ridges and tentative facets.
    for (int i = 0; i < nvis; ++i) {
      int g = w_.vis[i];
      for (int j = 0; j < kDim; ++j) {
        int h = w_.fnb[(int64_t)g * kDim + j];
        if (w_.fvisit[h] == ep) continue;
        if (nh >= sz_.H) { restore(nvis, ep); return -1; }
        w_.hg[nh] = g; w_.hj[nh] = j;
        int32_t v[kDim];
        for (int k = 0; k < kDim; ++k) v[k] = w_.fv[(int64_t)g * kDim + k];
        v[j] = a;
        double n[kDim], b;
        double q = facet_plane(v, n, &b);
        // A sliver (apex in the ridge's affine hull to rounding) has a
        // meaningless normal; local convexity across the horizon ridge: h's
        // vertex opposite the ridge must not lie beyond the new facet.
        // Only a facet whose apex is in the ridge's affine hull to rounding is
        // refused: a thin facet's normal is inaccurate (about eps / q), but
        // its offset, a mean over its own vertices, is not (the vertices lie
        // within eps * S of the computed plane), so the lower bound min b
        // stays valid.  Deep tolerances on smooth sets make such facets.
        bool bad = !(q > 1e-13);
        int back = -1;
        for (int k = 0; k < kDim; ++k)
          if (w_.fnb[(int64_t)h * kDim + k] == g) back = k;
        if (back < 0) bad = true;
        if (!bad) {
          double vo[kDim];
          vertex(w_.fv[(int64_t)h * kDim + back], vo);
          // The normal of a thin facet (sliver measure q) is accurate to
          // about eps / q, so the convexity test allows that much.
          if (dot6(n, vo) - b > fmax(vis_, fabs(t)) + 16.0 * kEps64 * S_ / q) {
            bad = true;
#ifdef GQENG_DEBUG
            double nh2[kDim];
            for (int k = 0; k < kDim; ++k) nh2[k] = w_.fn[(int64_t)h * kDim + k];
            std::fprintf(stderr, "reflex %g, p vs h %g, sliver %g, vis %d\n", dot6(n, vo) - b,
                         dot6(nh2, p) - w_.fb[h], q, nvis);
#endif
          }
        }
        w_.hs[nh] = back;
        if (bad) { GQ_FAIL(back < 0 ? "no back link" : (q > 1e-9 ? "reflex" : "sliver")); restore(nvis, ep); return 0; }
        for (int k = 0; k < kDim; ++k) {
          w_.tv[(int64_t)nh * kDim + k] = v[k];
          w_.tn[(int64_t)nh * kDim + k] = n[k];
          w_.tnb[(int64_t)nh * kDim + k] = -1;
        }
        w_.tnb[(int64_t)nh * kDim + j] = h;
        w_.tb[nh] = b;
        ++nh;
      }
    }
    // Link the new facets around each horizon 4-face (key: its 4 vertex ids).
    const int T = sz_.table();
    for (int i = 0; i < T; ++i) w_.hkey[i] = -1;
    for (int i = 0; i < nh; ++i) {
      int j = w_.hj[i];
      for (int r = 0; r < kDim; ++r) {
        if (r == j) continue;
        int32_t q4[4];
        int c = 0;
        for (int k = 0; k < kDim; ++k)
          if (k != r && k != j) q4[c++] = w_.tv[(int64_t)i * kDim + k];
        // Sort the 4 ids (insertion sort).
        for (int x = 1; x < 4; ++x)
          for (int y = x; y > 0 && q4[y - 1] > q4[y]; --y) {
            int32_t tt = q4[y]; q4[y] = q4[y - 1]; q4[y - 1] = tt;
          }
        int64_t key = ((int64_t)q4[0] << 48) | ((int64_t)q4[1] << 32) | ((int64_t)q4[2] << 16) |
                      (int64_t)q4[3];
        uint64_t hsh = (uint64_t)key * 0x9E3779B97F4A7C15ull;
        int slot = (int)(hsh >> 40) & (T - 1);
        for (;;) {
          int64_t kk = w_.hkey[slot];
          if (kk == -1) {
            w_.hkey[slot] = key;
            w_.hval[slot] = i * kDim + r;
            break;
          }
          if (kk == key) {
            int other = w_.hval[slot];
            if (other < 0) { GQ_FAIL("third"); restore(nvis, ep); return 0; }  // a third facet: not a manifold
            int oi = other / kDim, orr = other % kDim;
            w_.tnb[(int64_t)i * kDim + r] = -2 - oi;  // tentative index, encoded
            w_.tnb[(int64_t)oi * kDim + orr] = -2 - i;
            w_.hval[slot] = -1;
            break;
          }
          slot = (slot + 1) & (T - 1);
        }
      }
    }
    for (int i = 0; i < nh; ++i)
      for (int r = 0; r < kDim; ++r)
        if (w_.tnb[(int64_t)i * kDim + r] == -1) { GQ_FAIL("unmatched"); restore(nvis, ep); return 0; }
    // Commit: slots for the new facets (visible slots are reused first).
    if (live_ - nvis + nh > sz_.F) { restore(nvis, ep); return -1; }
    for (int i = 0; i < nvis; ++i) { w_.freel[nfree_++] = w_.vis[i]; }
    for (int i = 0; i < nvis; ++i) w_.fvisit[w_.vis[i]] = -0x7fffffff;  // dead
    // hg[i] becomes the slot of tentative facet i (its horizon facet g is
    // no longer needed once the outside neighbour's link is known, hs[i]).
    for (int i = 0; i < nh; ++i) w_.hg[i] = alloc_facet();
    for (int i = 0; i < nh; ++i) {
      int s = w_.hg[i];
      double n[kDim];
      for (int k = 0; k < kDim; ++k) {
        w_.fv[(int64_t)s * kDim + k] = w_.tv[(int64_t)i * kDim + k];
        n[k] = w_.tn[(int64_t)i * kDim + k];
        w_.fn[(int64_t)s * kDim + k] = n[k];
      }
      w_.fb[s] = w_.tb[i];
      w_.fs[s] = score_of(n, w_.tb[i]);
    }
    for (int i = 0; i < nh; ++i) {
      int s = w_.hg[i], j = w_.hj[i];
      for (int r = 0; r < kDim; ++r) {
        int32_t e = w_.tnb[(int64_t)i * kDim + r];
        w_.fnb[(int64_t)s * kDim + r] = r == j ? e : w_.hg[-2 - e];
      }
      int h = w_.tnb[(int64_t)i * kDim + j];
      w_.fnb[(int64_t)h * kDim + w_.hs[i]] = s;
    }
    restore_seen(ep);
    for (int i = 0; i < nh; ++i) w_.fvisit[w_.hg[i]] = 0;
    live_ += nh - nvis;
    if (live_ > res->peak_facets) res->peak_facets = live_;
    if (nh > res->peak_horizon) res->peak_horizon = nh;
    if (nvis > res->peak_visible) res->peak_visible = nvis;
    return 1;
  }

  // Undo the marks of a failed attempt: visible facets and seen facets alive again.
  GQ_HD void restore(int nvis, int ep) {
    for (int i = 0; i < nvis; ++i) w_.fvisit[w_.vis[i]] = 0;
    restore_seen(ep);
  }
  GQ_HD void restore_seen(int ep) {
    // Seen-not-visible marks (-ep) are cleared lazily: alive() only tests
    // >= 0, so reset them here over the used slots.
    for (int f = 0; f < nf_; ++f) {
      int v = w_.fvisit[f];
      if (v == -ep || v == ep) w_.fvisit[f] = 0;
    }
  }

  GQ_HD int argmin_facet(bool* all_positive) const {
    int best = -1;
    double bs = INFINITY;
    bool pos = true;
    for (int f = 0; f < nf_; ++f) {
      if (w_.fvisit[f] < 0) continue;
      double b = w_.fb[f];
      if (!(b > 0)) pos = false;
      // While the origin is not inside P, grow toward it: the facet with
      // the most negative offset first.
      double s = w_.fs[f];
      if (best < 0 || s < bs) { bs = s; best = f; }
    }
    if (!pos) {
      double bb = INFINITY;
      for (int f = 0; f < nf_; ++f) {
        if (w_.fvisit[f] < 0) continue;
        if (w_.fb[f] < bb) { bb = w_.fb[f]; best = f; }
      }
    }
    *all_positive = pos;
    return best;
  }

  GQ_HD void hull(Result* res) {
    if (!initial_simplex()) { flat_set_ = true; return; }
    // With a task set K the bound is min h_W(u) / h_K(u): the distance
    // phase's unscaled support values bound the Ferrari-Canny Q, not this.
    if (t_.active()) {
      upper_ = INFINITY;
      for (int k = 0; k < kDim; ++k) upper_dir_[k] = 0.0;
    }
    build_simplex_facets();
    res->peak_facets = live_;
    const double dist_lower = -sqrt(dot6(x_, x_));
    double hk_best = 1.0;
    for (;;) {
      bool pos = false;
      int f = argmin_facet(&pos);
      best_ = f;
      origin_in_p_ = pos;
      hull_lower_ = pos ? w_.fs[f] : dist_lower;
      if (pos && !(hull_lower_ < INFINITY)) {  // no facet faces the task set
        hull_lower_ = dist_lower; origin_in_p_ = false;
      }
      double u[kDim], p[kDim];
      for (int k = 0; k < kDim; ++k) u[k] = w_.fn[(int64_t)f * kDim + k];
      double hk = 1.0;
      double h = query(u, p, &hk);
      if (t_.active()) {
        double val = hk > 0 ? h / hk : INFINITY;
        if (val < upper_) { upper_ = val; hk_best = hk; for (int k = 0; k < kDim; ++k) upper_dir_[k] = u[k]; }
      } else if (h < upper_) {
        upper_ = h; for (int k = 0; k < kDim; ++k) upper_dir_[k] = u[k];
      }
      (void)hk_best;
      if (upper_ - hull_lower_ <= tol_abs(hull_lower_)) { hull_converged_ = true; break; }
      if (hull_iters_ >= c_.max_iters) break;
      double d = dot6(u, p) - w_.fb[f];
      if (!(d > vis_)) {  // nothing beyond the facet: it is final to rounding
        hull_converged_ = true; break;
      }
      bool dup = false;
      for (int i = 0; i < nv_ && !dup; ++i) {
        double d2 = 0.0;
        for (int k = 0; k < kDim; ++k) { double tt = w_.vp[(int64_t)i * kDim + k] - p[k]; d2 += tt * tt; }
        if (sqrt(d2) <= dup_) dup = true;
      }
      if (dup) { degenerate_ = true; break; }
      if (!add_vertex(p, u)) { capacity_ = true; break; }
      const double margins[kWalkMargins] = {vis_, 8 * vis_, 64 * vis_, 0.0, -vis_};
      int rc = 0;
      for (int m = 0; m < kWalkMargins && rc == 0; ++m) {
        if (!(d > margins[m])) continue;
        rc = insert(nv_ - 1, f, margins[m], res);
      }
      if (rc < 0) { capacity_ = true; --nv_; break; }
      if (rc == 0) { degenerate_ = true; --nv_; break; }
      ++hull_iters_;
    }
    hull_done_ = true;
  }

  // Barycentric weights on facet f's vertices of the optimal wrench x*: the
  // foot point b n (Ferrari-Canny), or Q y_K(n) with a task set, where Q K
  // touches the facet (the saddle point of Q = min_u h_W(u) / h_K(u)).
  GQ_HD void facet_weights(int f, double* wts) const {
    double pts[kDim][kDim];
    for (int i = 0; i < kDim; ++i) vertex(w_.fv[(int64_t)f * kDim + i], pts[i]);
    double y[kDim], n[kDim];
    double b = w_.fb[f];
    for (int k = 0; k < kDim; ++k) n[k] = w_.fn[(int64_t)f * kDim + k];
    if (t_.active()) {
      double yk[kDim];
      t_.point(n, yk);
      double q = w_.fs[f];
      for (int k = 0; k < kDim; ++k) y[k] = q * yk[k] - pts[0][k];
    } else {
      for (int k = 0; k < kDim; ++k) y[k] = b * n[k] - pts[0][k];
    }
    double M[kCorral][kCorral], rhs[kCorral];
    double e[kDim][kDim];
    for (int i = 1; i < kDim; ++i)
      for (int k = 0; k < kDim; ++k) e[i][k] = pts[i][k] - pts[0][k];
    for (int i = 1; i < kDim; ++i) {
      for (int j = 1; j < kDim; ++j) M[i - 1][j - 1] = dot6(e[i], e[j]);
      rhs[i - 1] = dot6(e[i], y);
    }
    for (int i = 0; i < kCorral; ++i) wts[i] = 0.0;
    if (!solve_small(M, rhs, kDim - 1, 1e-15)) { wts[0] = 1.0; return; }
    double s = 0.0;
    for (int i = 1; i < kDim; ++i) { wts[i] = rhs[i - 1]; s += rhs[i - 1]; }
    wts[0] = 1.0 - s;
  }

  // ---- statuses ------------------------------------------------------------
  GQ_HD void finish(Result* res) {
    double lower, upper;
    bool converged, degenerate = false, cap = false, fc_path = inside_ && hull_done_ && origin_in_p_;
    const double nx = sqrt(dot6(x_, x_));
    if (!inside_) {
      lower = -nx;
      upper = t_.active() ? fmin(upper_, 0.0) : upper_;
      // The direction floor counts only where settling failed: a settled
      // gap is exact to a few eps S, and an open one is a real gap.
      const bool closed = dist_converged_ || upper - lower <= tol_abs(lower);
      converged = closed || (dist_floor_ && upper - lower <= tol_dist(nx));
      res->direction_floor = converged && !closed;
      // A stalled distance phase is optimal to rounding; an open gap above
      // the floor then means the oracle's rounding stopped Wolfe.
      if (!converged && dist_stalled_) degenerate = true;
    } else if (flat_set_) {
      lower = -nx;
      upper = fmax(upper_, lower);
      converged = upper - lower <= tol_abs(lower);
      degenerate = true;  // W is flat: Q = 0 exactly when the origin is in W
    } else {
      lower = hull_lower_;
      upper = t_.active() && !origin_in_p_ ? fmin(upper_, 0.0) : upper_;
      converged = hull_converged_ || upper - lower <= tol_abs(lower);
      cap = capacity_ && !converged;
      degenerate = degenerate_ && !converged;
    }
    if (upper < lower) upper = lower;  // rounding of a converged polytope
    res->lower = lower;
    res->upper = upper;
    int32_t st = 0;
    // BOUNDARY: converged with |Q| within the rounding band, so neither
    // force closure nor its absence is certain.  NOT_FORCE_CLOSURE is
    // certified: a converged row with lower <= 0 outside the band has upper
    // below it; an open row only when upper <= 0.  An open row with
    // lower <= 0 < upper is left undecided (no flag), never called either.
    const bool boundary = converged && !flat_set_ && lower <= zero_band_ && upper >= -zero_band_;
    const bool nfc = flat_set_ || (!boundary && (converged ? !(lower > 0) : upper <= 0));
    if (converged) st |= kConverged;
    if (boundary) st |= kBoundary;
    if (nfc) st |= kNotForceClosure;
    if (degenerate) st |= kDegenerate;
    if (cap) st |= kCapacity;
    if (!converged && !degenerate && !cap) st |= kMaxIterations;
    res->status = st;
    res->iterations += hull_iters_;
    // Direction and support set.
    if (fc_path) {
      int f = best_;
      for (int k = 0; k < kDim; ++k) res->direction[k] = w_.fn[(int64_t)f * kDim + k];
      facet_weights(f, res->weights);
      for (int i = 0; i < kDim; ++i) {
        int v = w_.fv[(int64_t)f * kDim + i];
        for (int k = 0; k < kDim; ++k) res->label_dirs[i][k] = w_.vu[(int64_t)v * kDim + k];
      }
      res->nlabels = kDim;
      if (t_.active()) {
        double hk = t_.value(res->direction);
        res->task_scale = hk > 0 ? hk : 1.0;
      }
    } else {
      if (nx > 0) for (int k = 0; k < kDim; ++k) res->direction[k] = -x_[k] / nx;
      else for (int k = 0; k < kDim; ++k) res->direction[k] = upper_dir_[k];
      for (int i = 0; i < nc_; ++i) {
        res->weights[i] = cw_[i];
        for (int k = 0; k < kDim; ++k) res->label_dirs[i][k] = cu_[i][k];
      }
      res->nlabels = nc_;
    }
  }
};

}  // namespace gqeng
