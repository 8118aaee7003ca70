// Small dense geometry kernels in a compile-time dimension D (2 <= D <= 8).
//
// Everything here works on a handful of D-vectors, so the loops are fixed
// length and fully unrollable; no heap allocation happens.  Householder
// reflections are used instead of normal equations or cofactor determinants
// because they are backward stable: the computed hyperplane is the exact
// hyperplane of points perturbed by O(eps * |points|), which is what the
// tolerances of quickhull.hpp are calibrated against.
#pragma once

#include <array>
#include <cmath>

#include "engine/twice_double.hpp"

namespace gqref {

template <int D>
using Vec = std::array<double, D>;

template <int D>
inline double dot(const double* a, const double* b) {
  double s = 0.0;
  for (int i = 0; i < D; ++i) s += a[i] * b[i];
  return s;
}

using gqtwice::dot2;
using gqtwice::two_prod;
using gqtwice::two_sum;

// Householder QR of the K columns cols[0..K-1] (each a D-vector, K <= D).
//
// On return u[k] holds the k-th unit Householder vector (entries below k are
// zero) and rdiag[k] = |R_kk|, the distance of column k from the span of the
// previous columns.  Returns false as soon as some |R_kk| <= rank_tol: the
// columns are then linearly dependent at the tolerance and the factorization
// is not completed.  `cols` is overwritten with R (upper triangle) and the
// transformed trailing entries.
template <int D, int KMAX>
inline bool householder_qr(std::array<Vec<D>, KMAX>& cols, int K,
                           std::array<Vec<D>, KMAX>& u, double* rdiag,
                           double* rfull /* K*K row-major R, may be null */,
                           double rank_tol) {
  for (int k = 0; k < K; ++k) {
    Vec<D>& a = cols[k];
    double norm2 = 0.0;
    for (int i = k; i < D; ++i) norm2 += a[i] * a[i];
    const double norm = std::sqrt(norm2);
    rdiag[k] = norm;
    if (!(norm > rank_tol)) return false;  // also catches NaN
    // Reflect a[k:] onto -sign(a_k) |a| e_k; the sign choice avoids
    // cancellation in u_0 = a_k - alpha (|u_0| >= |a|).
    const double alpha = a[k] >= 0.0 ? -norm : norm;
    Vec<D>& uk = u[k];
    for (int i = 0; i < k; ++i) uk[i] = 0.0;
    for (int i = k; i < D; ++i) uk[i] = a[i];
    uk[k] -= alpha;
    // |u|^2 = 2 |a| (|a| + |a_k|) in closed form; normalize u once so that
    // the reflection is c <- c - 2 (u.c) u.
    const double inv = 1.0 / std::sqrt(2.0 * norm * (norm + std::fabs(a[k])));
    for (int i = k; i < D; ++i) uk[i] *= inv;
    a[k] = alpha;
    for (int i = k + 1; i < D; ++i) a[i] = 0.0;
    for (int j = k + 1; j < K; ++j) {
      Vec<D>& c = cols[j];
      double t = 0.0;
      for (int i = k; i < D; ++i) t += uk[i] * c[i];
      t *= 2.0;
      for (int i = k; i < D; ++i) c[i] -= t * uk[i];
    }
  }
  if (rfull != nullptr) {
    for (int r = 0; r < K; ++r)
      for (int c = 0; c < K; ++c) rfull[r * K + c] = (c >= r) ? cols[c][r] : 0.0;
  }
  return true;
}

// y <- H_0 H_1 ... H_{K-1} y  (apply Q of householder_qr).
template <int D, int KMAX>
inline void apply_q(const std::array<Vec<D>, KMAX>& u, int K, double* y) {
  for (int k = K - 1; k >= 0; --k) {
    double t = 0.0;
    for (int i = k; i < D; ++i) t += u[k][i] * y[i];
    t *= 2.0;
    for (int i = k; i < D; ++i) y[i] -= t * u[k][i];
  }
}

// y <- H_{K-1} ... H_1 H_0 y  (apply Q^T).
template <int D, int KMAX>
inline void apply_qt(const std::array<Vec<D>, KMAX>& u, int K, double* y) {
  for (int k = 0; k < K; ++k) {
    double t = 0.0;
    for (int i = k; i < D; ++i) t += u[k][i] * y[i];
    t *= 2.0;
    for (int i = k; i < D; ++i) y[i] -= t * u[k][i];
  }
}

// The hyperplane through the D points v[0..D-1]: unit normal (orientation
// arbitrary; the caller orients it) and offset b = n.x on the plane.
//
// The normal is the last column of Q in the QR factorization of the D-1 edge
// vectors v[j] - v[0]; it is orthogonal to every edge to rounding.  A normal
// computed this way is backward stable but not forward accurate: for a thin
// simplex (some vertex at height h above the affine hull of the others) it is
// off by an angle of about eps * S / h, so the signed distances of points at
// distance ~S along the simplex are off by eps * S^2 / h, far above the
// distance tolerance once h << S.  Float32-rounded grasp wrenches make such
// facets common (structurally coplanar wrenches are scattered by ~1e-8 S, so
// heights of 1e-9..1e-6 S are normal), and the resulting misclassifications
// fold the surface.  So the normal is refined (iterative refinement of the
// null vector): the residuals r_j = n.(v[j] - v[0]) are evaluated with Dot2
// (twice the working precision, on the original coordinates, so the edges
// are never rounded), the correction d in span(edges) with
// (v[j] - v[0]).d = r_j is solved with the same QR (R^T y = r, d = Q [y; 0]),
// and n <- (n - d)/|n - d|.  Each step shrinks the error by ~eps * S / h; it
// stops when the correction is at the rounding level of a unit vector (at
// most kRefineSteps steps).  Only simplices whose heights are not all above
// 1/kRefineCond of their longest edge are refined (the others' normals are
// accurate to ~kRefineCond ulps already, distances to ~tol/6).  The result
// is the normal of the exact points to a few ulps whatever the simplex's
// shape (unless it is numerically degenerate: code 3 below), so a signed
// distance n.p - b is accurate to a few d * eps * S for every facet.
//
// The offset is the mean of n.v[j] over the D vertices (in Dot2 when
// refined), so that no vertex is privileged.
//
// Degeneracy: |R_jj| is the distance of v[j+1] from the affine hull of
// v[0..j].  Returns 1 if some |R_jj| <= rank_tol for j < D-2 (the first D-1
// points are dependent), 2 if the last point v[D-1] lies within last_tol of
// the affine hull of the others, 3 if the refinement did not converge in
// kRefineSteps steps (the simplex is numerically degenerate, condition
// number >~ 1/eps: its normal is not determined in double precision; the
// partly refined one is returned), 0 on success.  A thin ridge (height h)
// makes the apex's computed |R_KK| inaccurate by ~eps * S^2 / h, so a
// simplex whose vertices lie within ~1e-17..1e-20 S of a (D-2)-flat can pass
// the code-2 test (observed: |R_KK| ~ 1e-8 S); code 3 catches it.  Callers
// put the point whose position is in doubt (a new apex) last.
constexpr int kRefineSteps = 6;
constexpr double kRefineCond = 32.0;

template <int D>
inline int hyperplane_through(const double* const* v, double* normal, double* offset,
                              double rank_tol, double last_tol) {
  constexpr int K = D - 1;
  constexpr int KM = (K > 0 ? K : 1);
  std::array<Vec<D>, KM> cols;
  std::array<Vec<D>, KM> u;
  double rdiag[KM];
  double edge2 = 0.0;  // the longest edge's squared length
  for (int j = 0; j < K; ++j) {
    for (int i = 0; i < D; ++i) cols[j][i] = v[j + 1][i] - v[0][i];
    const double e2 = dot<D>(cols[j].data(), cols[j].data());
    if (e2 > edge2) edge2 = e2;
  }
  // Factor without a tolerance (only exact dependence stops it), then judge
  // each column against its own tolerance.
  if (!householder_qr<D, KM>(cols, K, u, rdiag, nullptr, 0.0)) {
    for (int j = 0; j < K - 1; ++j)
      if (!(rdiag[j] > 0.0)) return 1;
    return 2;
  }
  for (int j = 0; j < K - 1; ++j)
    if (!(rdiag[j] > rank_tol)) return 1;
  if (K > 0 && !(rdiag[K - 1] > last_tol)) return 2;
  double y[D];
  for (int i = 0; i < D; ++i) y[i] = 0.0;
  y[D - 1] = 1.0;
  apply_q<D, KM>(u, K, y);
  double nn = 0.0;
  for (int i = 0; i < D; ++i) nn += y[i] * y[i];
  double inv = 1.0 / std::sqrt(nn);
  for (int i = 0; i < D; ++i) normal[i] = y[i] * inv;
  // A well-shaped simplex needs no refinement: its normal is already accurate
  // to ~kRefineCond ulps (see above).
  double hmin = rdiag[0];
  for (int j = 1; j < K; ++j)
    if (rdiag[j] < hmin) hmin = rdiag[j];
  if (K == 0 || hmin * hmin * (kRefineCond * kRefineCond) >= edge2) {
    double b = 0.0;
    for (int j = 0; j < D; ++j) b += dot<D>(normal, v[j]);
    *offset = b / D;
    return 0;
  }
  double hi[D], lo[D];
  for (int step = 0;; ++step) {
    for (int j = 0; j < D; ++j) dot2<D>(normal, v[j], &hi[j], &lo[j]);
    if (step == kRefineSteps) {  // did not converge: no usable normal
      double b = 0.0;
      for (int j = 0; j < D; ++j) b += hi[j] + lo[j];
      *offset = b / D;
      return 3;
    }
    // r_j = n.(v[j+1] - v[0]); hi[j+1] - hi[0] is exact (Sterbenz) whenever
    // the residual is small, the only case that matters.
    double z[D];
    for (int j = 0; j < K; ++j) {
      const double r = (hi[j + 1] - hi[0]) + (lo[j + 1] - lo[0]);
      // Forward substitution with R^T; R_ij = cols[j][i] (householder_qr
      // leaves R in the upper triangle of cols).
      double t = r;
      for (int i = 0; i < j; ++i) t -= cols[j][i] * z[i];
      z[j] = t / cols[j][j];
    }
    for (int i = K; i < D; ++i) z[i] = 0.0;
    apply_q<D, KM>(u, K, z);
    double dmax = 0.0;
    for (int i = 0; i < D; ++i)
      if (std::fabs(z[i]) > dmax) dmax = std::fabs(z[i]);
    // Converged: the correction is at the rounding level of a unit vector
    // (not applied, so the offsets below belong to this normal exactly).
    if (!(dmax > 4.0 * 2.220446049250313e-16)) break;
    for (int i = 0; i < D; ++i) normal[i] -= z[i];
    nn = 0.0;
    for (int i = 0; i < D; ++i) nn += normal[i] * normal[i];
    inv = 1.0 / std::sqrt(nn);
    for (int i = 0; i < D; ++i) normal[i] *= inv;
  }
  double b = 0.0;
  for (int j = 0; j < D; ++j) b += hi[j] + lo[j];
  *offset = b / D;
  return 0;
}

}  // namespace gqref
