// Wolfe's minimum-norm-point algorithm over a finite point set.
//
// P. Wolfe, "Finding the nearest point in a polytope", Math. Programming 11
// (1976).  Given points p_1..p_n in R^D it returns x in conv{p_i} of least
// norm, i.e. the exact Euclidean distance |x| = dist(0, conv P).
//
// Why this and not Algorithm 1's NFC branch: seed 000's PQHGWS returns, for a
// grasp that is not force closure, the offset o(F, 0) of one facet.  The point
// of the hull nearest the origin may lie on a lower-dimensional face (an edge,
// a vertex), and then the facet offset o(H(F), 0) *underestimates* the
// distance (and Definition 8's o(F, 0) needs exactly this min-norm problem
// restricted to F anyway).  Wolfe's method solves the problem exactly in a
// finite number of steps and certifies it with a duality gap:
//   dist(0, conv P) <= |x|                   (x is a convex combination), and
//   dist(0, conv P) >= min_i p_i . x / |x|   (the plane orthogonal to x
//                                             through that point separates).
//
// The corral (active set) holds at most D+1 affinely independent points; each
// major step adds the point most opposed to x, minor steps drop points until x
// lies in the relative interior of the corral's hull.  Affine minimizers are
// computed by Householder QR (never by the ill-conditioned normal equations).
#pragma once

#include <array>
#include <cmath>
#include <limits>

#include "geometry.hpp"

namespace gqref {

template <int D>
struct MinNorm {
  Vec<D> x{};            // the minimum-norm point (a convex combination of p_i)
  double norm = 0.0;     // |x|: an upper bound on dist(0, conv P)
  double lower = 0.0;    // max(0, min_i p_i.x/|x|): a lower bound on the distance
  int iterations = 0;    // major iterations
  bool inside = false;   // |x| <= zero_tol: the origin is in conv P (to tolerance)
  bool converged = false;
  bool stalled = false;  // rounding stopped progress before the gap closed
  int corral_size = 0;
  std::array<int, D + 1> corral{};
  std::array<double, D + 1> weights{};
};

namespace detail {

// Affine minimizer of the corral {s_0..s_{k-1}}: weights mu (sum 1) of the
// point of least norm on their affine hull.  With x = s_0 + E a, E = [s_i -
// s_0], the least-squares problem min |s_0 + E a| is solved through E = QR.
// Returns false if the corral is affinely dependent at rank_tol.
template <int D>
inline bool affine_minimizer(const double* pts, const int* S, int k, double rank_tol,
                             double* mu) {
  if (k == 1) {
    mu[0] = 1.0;
    return true;
  }
  constexpr int KM = D;  // at most D edge columns (corral of D+1 points)
  const int K = k - 1;
  std::array<Vec<D>, KM> cols;
  std::array<Vec<D>, KM> u;
  double rdiag[KM];
  double R[KM * KM];
  const double* s0 = pts + static_cast<long>(S[0]) * D;
  for (int j = 0; j < K; ++j) {
    const double* sj = pts + static_cast<long>(S[j + 1]) * D;
    for (int i = 0; i < D; ++i) cols[j][i] = sj[i] - s0[i];
  }
  if (!householder_qr<D, KM>(cols, K, u, rdiag, R, rank_tol)) return false;
  double rhs[D];
  for (int i = 0; i < D; ++i) rhs[i] = s0[i];
  apply_qt<D, KM>(u, K, rhs);
  double a[KM];
  for (int r = K - 1; r >= 0; --r) {  // R a = -(Q^T s_0)[0:K]
    double s = -rhs[r];
    for (int c = r + 1; c < K; ++c) s -= R[r * K + c] * a[c];
    a[r] = s / R[r * K + r];
  }
  double sum = 0.0;
  for (int j = 0; j < K; ++j) {
    mu[j + 1] = a[j];
    sum += a[j];
  }
  mu[0] = 1.0 - sum;
  return true;
}

template <int D>
inline void combine(const double* pts, const int* S, const double* w, int k, double* x) {
  for (int i = 0; i < D; ++i) x[i] = 0.0;
  for (int j = 0; j < k; ++j) {
    const double* p = pts + static_cast<long>(S[j]) * D;
    for (int i = 0; i < D; ++i) x[i] += w[j] * p[i];
  }
}

}  // namespace detail

// Minimum-norm point of conv{pts[0..n-1]} (row-major n x D).
//
// gap_tol: stop when |x| - min_i p_i.x/|x| <= gap_tol (absolute distance gap).
// zero_tol: stop with inside=true when |x| <= zero_tol.
// max_iter: major-iteration cap (Wolfe is finite; the cap only guards against
//   rounding-induced cycling, reported as stalled).
template <int D>
MinNorm<D> min_norm_point(const double* pts, int n, double gap_tol, double zero_tol,
                          int max_iter) {
  MinNorm<D> res;
  int S[D + 1];
  double lam[D + 1], mu[D + 1];
  // Start from the input point of least norm.
  int i0 = 0;
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i < n; ++i) {
    const double* p = pts + static_cast<long>(i) * D;
    const double nn = dot<D>(p, p);
    if (nn < best) {
      best = nn;
      i0 = i;
    }
  }
  int k = 1;
  S[0] = i0;
  lam[0] = 1.0;
  double x[D];
  detail::combine<D>(pts, S, lam, k, x);
  // A corral point must clear the affine hull of the others by more than this;
  // a new point always clears it by the current gap (> gap_tol), so half of it
  // never rejects a legitimate step.
  const double rank_tol = 0.5 * gap_tol;
  double xx = dot<D>(x, x);
  int it = 0;
  for (; it < max_iter; ++it) {
    const double nx = std::sqrt(xx);
    if (nx <= zero_tol) {
      res.inside = true;
      break;
    }
    // Major step: the point most opposed to x.
    int j = -1;
    double m = std::numeric_limits<double>::infinity();
    for (int i = 0; i < n; ++i) {
      const double v = dot<D>(pts + static_cast<long>(i) * D, x);
      if (v < m) {
        m = v;
        j = i;
      }
    }
    if (nx - m / nx <= gap_tol) break;  // optimal to tolerance
    bool in_corral = false;
    for (int c = 0; c < k; ++c) in_corral |= (S[c] == j);
    if (in_corral || k == D + 1) {  // no admissible improving point: rounding floor
      res.stalled = true;
      break;
    }
    int S_old[D + 1];
    double lam_old[D + 1];
    const int k_old = k;
    for (int c = 0; c < k; ++c) {
      S_old[c] = S[c];
      lam_old[c] = lam[c];
    }
    S[k] = j;
    lam[k] = 0.0;
    ++k;
    bool ok = true;
    // Minor cycle: at most k removals.
    for (int guard = 0; guard <= D + 1; ++guard) {
      if (!detail::affine_minimizer<D>(pts, S, k, rank_tol, mu)) {
        ok = false;
        break;
      }
      bool all_pos = true;
      for (int c = 0; c < k; ++c) all_pos &= (mu[c] > 0.0);
      if (all_pos) {
        for (int c = 0; c < k; ++c) lam[c] = mu[c];
        break;
      }
      // Move from lam toward mu until the first weight hits zero.
      double theta = 1.0;
      int arg = -1;
      for (int c = 0; c < k; ++c) {
        if (mu[c] <= 0.0) {
          const double t = lam[c] / (lam[c] - mu[c]);
          if (t < theta || arg < 0) {
            theta = t;
            arg = c;
          }
        }
      }
      for (int c = 0; c < k; ++c) lam[c] = (1.0 - theta) * lam[c] + theta * mu[c];
      lam[arg] = 0.0;
      int w = 0;
      for (int c = 0; c < k; ++c) {
        if (lam[c] > 0.0) {
          S[w] = S[c];
          lam[w] = lam[c];
          ++w;
        }
      }
      k = w;
      if (k == 0) {  // cannot happen in exact arithmetic
        ok = false;
        break;
      }
    }
    double xn[D];
    if (ok) {
      // Renormalize the weights against drift, then recompute x.
      double s = 0.0;
      for (int c = 0; c < k; ++c) s += lam[c];
      for (int c = 0; c < k; ++c) lam[c] /= s;
      detail::combine<D>(pts, S, lam, k, xn);
    }
    const double xxn = ok ? dot<D>(xn, xn) : xx;
    if (!ok || !(xxn < xx)) {  // Wolfe strictly decreases |x|; otherwise roll back
      k = k_old;
      for (int c = 0; c < k; ++c) {
        S[c] = S_old[c];
        lam[c] = lam_old[c];
      }
      res.stalled = true;
      break;
    }
    for (int i = 0; i < D; ++i) x[i] = xn[i];
    xx = xxn;
  }
  res.iterations = it;
  for (int i = 0; i < D; ++i) res.x[i] = x[i];
  res.norm = std::sqrt(xx);
  res.corral_size = k;
  for (int c = 0; c < k; ++c) {
    res.corral[c] = S[c];
    res.weights[c] = lam[c];
  }
  if (res.norm <= zero_tol) res.inside = true;
  if (res.inside) {
    res.lower = 0.0;
    res.converged = true;
  } else {
    double m = std::numeric_limits<double>::infinity();
    for (int i = 0; i < n; ++i) m = std::fmin(m, dot<D>(pts + static_cast<long>(i) * D, x));
    res.lower = std::fmin(res.norm, std::fmax(0.0, m / res.norm));
    // A stalled run still counts as converged when the duality gap is at its
    // rounding floor.  x = sum lam_i s_i carries an absolute error ~eps*S
    // (S = max |p_i|) however small |x| is, and the gap (|x|^2 - p.x)/|x|
    // amplifies it by S/|x|; |x| itself stays accurate to ~eps*S.  So the
    // floor is a few gap_tol * max(1, S/|x|).
    double s2 = 0.0;
    for (int i = 0; i < n; ++i) {
      const double* p = pts + static_cast<long>(i) * D;
      s2 = std::fmax(s2, dot<D>(p, p));
    }
    const double amplification = std::fmax(1.0, std::sqrt(s2) / res.norm);
    res.converged = (res.norm - res.lower) <= 4.0 * gap_tol * amplification;
  }
  return res;
}

}  // namespace gqref
