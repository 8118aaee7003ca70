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
// computed by Householder QR (never by the ill-conditioned normal equations),
// and, once the plain iteration stops, refined to full relative precision
// (the settle phase, see min_norm_point below): near the boundary of W the
// gap certificate needs x accurate relative to |x|, not to S.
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
  bool converged = false;  // the gap is within its rounding floor (see the end)
  bool stalled = false;  // rounding stopped progress before the gap closed
  bool settled = false;  // x is a refined affine minimizer (see min_norm_point)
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

// Refinement steps of refined_affine_minimizer: each one shrinks the error by
// about eps * cond(E); a corral of rim points scattered 1e-8 S off their
// common 2-flat (float32 rounding) has cond ~1e8, so 2-3 steps are needed
// there and the cap is only reached by a numerically singular corral.
constexpr int kSettleSteps = 8;

// The affine minimizer of the corral to full relative precision: x (not just
// to eps * S, as a sum of points of norm S is) and its weights mu.
//
// Iterative refinement of the system  x = sum mu_i s_i,  sum mu_i = 1,
// (s_j - s_0).x = 0,  whose residuals are evaluated in twice the working
// precision on the original coordinates (so neither the edges nor the
// cancelling sum are rounded), with corrections solved by the QR of the
// rounded edges E = Q1 R:
//   c = -F1 + F3 s_0,  R^T z = F2,  w = Q^T c,
//   dx = Q [-z; w_K..],  R da = -z - w_0..K-1,  dmu_0 = F3 - sum da.
// Returns false if the corral is affinely dependent at rank_tol or the
// corrections do not shrink to rounding within kSettleSteps.
template <int D>
inline bool refined_affine_minimizer(const double* pts, const int* S, int k, double rank_tol,
                                     double* mu, double* x) {
  constexpr double kEps = std::numeric_limits<double>::epsilon();
  const double* s0 = pts + static_cast<long>(S[0]) * D;
  if (k == 1) {
    mu[0] = 1.0;
    for (int i = 0; i < D; ++i) x[i] = s0[i];
    return true;
  }
  constexpr int KM = D;
  const int K = k - 1;
  std::array<Vec<D>, KM> cols;
  std::array<Vec<D>, KM> u;
  double rdiag[KM];
  double R[KM * KM];
  double smax = 0.0;
  for (int i = 0; i < D; ++i) smax = std::fmax(smax, std::fabs(s0[i]));
  for (int j = 0; j < K; ++j) {
    const double* sj = pts + static_cast<long>(S[j + 1]) * D;
    for (int i = 0; i < D; ++i) {
      cols[j][i] = sj[i] - s0[i];
      smax = std::fmax(smax, std::fabs(sj[i]));
    }
  }
  if (!householder_qr<D, KM>(cols, K, u, rdiag, R, rank_tol)) return false;
  auto solve_r = [&](double* v) {  // v <- R^{-1} v
    for (int r = K - 1; r >= 0; --r) {
      double t = v[r];
      for (int c = r + 1; c < K; ++c) t -= R[r * K + c] * v[c];
      v[r] = t / R[r * K + r];
    }
  };
  // Starting point: the ordinary least-squares solution, x its residual.
  double w[D];
  for (int i = 0; i < D; ++i) w[i] = s0[i];
  apply_qt<D, KM>(u, K, w);
  double a[KM];
  for (int r = 0; r < K; ++r) a[r] = -w[r];
  solve_r(a);
  for (int i = 0; i < K; ++i) w[i] = 0.0;
  apply_q<D, KM>(u, K, w);
  double sum = 0.0;
  for (int j = 0; j < K; ++j) {
    mu[j + 1] = a[j];
    sum += a[j];
  }
  mu[0] = 1.0 - sum;
  for (int i = 0; i < D; ++i) x[i] = w[i];
  for (int step = 0; step < kSettleSteps; ++step) {
    // F1 = x - sum mu_i s_i, F3 = 1 - sum mu_i (double-double sums).
    double c[D];
    for (int i = 0; i < D; ++i) {
      double hi = x[i], lo = 0.0;
      for (int j = 0; j < k; ++j) {
        double p, pe, t, te;
        two_prod(-mu[j], pts[static_cast<long>(S[j]) * D + i], &p, &pe);
        two_sum(hi, p, &t, &te);
        hi = t;
        lo += te + pe;
      }
      c[i] = -(hi + lo);
    }
    double f3 = 1.0, f3lo = 0.0;
    for (int j = 0; j < k; ++j) {
      double t, te;
      two_sum(f3, -mu[j], &t, &te);
      f3 = t;
      f3lo += te;
    }
    f3 += f3lo;
    for (int i = 0; i < D; ++i) c[i] += f3 * s0[i];
    // F2_j = s_j.x - s_0.x; the difference of the two Dot2 values is exact
    // (Sterbenz) once x is nearly orthogonal to the edges.
    double h0, l0;
    dot2<D>(s0, x, &h0, &l0);
    double z[KM];
    for (int j = 0; j < K; ++j) {
      double hj, lj;
      dot2<D>(pts + static_cast<long>(S[j + 1]) * D, x, &hj, &lj);
      double t = (hj - h0) + (lj - l0);
      for (int i = 0; i < j; ++i) t -= R[i * K + j] * z[i];  // R^T z = F2
      z[j] = t / R[j * K + j];
    }
    apply_qt<D, KM>(u, K, c);
    double da[KM];
    for (int r = 0; r < K; ++r) da[r] = -z[r] - c[r];
    solve_r(da);
    for (int r = 0; r < K; ++r) c[r] = -z[r];
    apply_q<D, KM>(u, K, c);  // c is now dx
    double dsum = 0.0, dxmax = 0.0, xmax = 0.0, damax = 0.0;
    for (int r = 0; r < K; ++r) {
      mu[r + 1] += da[r];
      dsum += da[r];
      damax = std::fmax(damax, std::fabs(da[r]));
    }
    mu[0] += f3 - dsum;
    for (int i = 0; i < D; ++i) {
      x[i] += c[i];
      dxmax = std::fmax(dxmax, std::fabs(c[i]));
      xmax = std::fmax(xmax, std::fabs(x[i]));
    }
    // Converged: the corrections are at the rounding level of x and mu (an
    // x at the origin, when aff(S) passes through it, only to eps^2 * S).
    double mumax = 1.0;
    for (int j = 0; j < k; ++j) mumax = std::fmax(mumax, std::fabs(mu[j]));
    if (dxmax <= 4.0 * kEps * (xmax + kEps * smax) && damax <= 4.0 * kEps * mumax) return true;
  }
  return false;
}

// Wolfe's minor cycle on the corral S[0..k-1] with weights lam (a point of its
// hull): step toward the affine minimizer, dropping the points whose weight
// reaches zero, until the minimizer has positive weights; then lam holds them
// (renormalized) and x the point (refined, or the plain sum of the points).
// Returns false if an affine minimizer cannot be computed.
template <int D>
inline bool minor_cycle(const double* pts, int* S, double* lam, int* kk, double rank_tol,
                        bool refine, double* x) {
  double mu[D + 1];
  int k = *kk;
  for (int guard = 0; guard <= D + 1; ++guard) {
    const bool ok = refine ? refined_affine_minimizer<D>(pts, S, k, rank_tol, mu, x)
                           : affine_minimizer<D>(pts, S, k, rank_tol, mu);
    if (!ok) return false;
    bool all_pos = true;
    for (int c = 0; c < k; ++c) all_pos &= (mu[c] > 0.0);
    if (all_pos) {
      double s = 0.0;
      for (int c = 0; c < k; ++c) s += mu[c];
      for (int c = 0; c < k; ++c) lam[c] = mu[c] / s;
      *kk = k;
      // The refined x is the exact minimizer of aff(S); its weights sum to 1
      // to rounding, so the renormalization above does not move it.
      if (!refine) combine<D>(pts, S, lam, k, x);
      return true;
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
    if (k == 0) return false;  // cannot happen in exact arithmetic
  }
  return false;
}

}  // namespace detail

// Minimum-norm point of conv{pts[0..n-1]} (row-major n x D).
//
// gap_tol: stop when |x| - min_i p_i.x/|x| <= gap_tol (absolute distance gap).
// zero_tol: stop with inside=true when |x| <= zero_tol.
// max_iter: major-iteration cap (Wolfe is finite; the cap only guards against
//   rounding-induced cycling, reported as stalled).
//
// Two phases.  The plain phase forms x as the weighted sum of the corral,
// which is off by ~eps * S in every component however small |x| is; within
// ~1e-8 S of the origin that turns x's direction by ~1e-8 rad, enough to pick
// the wrong improving point or none among points that lie 1e-9..1e-7 S
// beyond the current face (float32-rounded rims), so it can stop on the wrong
// face with a duality gap of 1e-7 S.  Wherever the plain phase stops, the
// settle phase takes over: every affine minimizer is refined to full
// relative precision (refined_affine_minimizer), the current corral first,
// and Wolfe's steps continue from there until the gap, now accurate to a few
// d * eps * S, is below gap_tol.
template <int D>
MinNorm<D> min_norm_point(const double* pts, int n, double gap_tol, double zero_tol,
                          int max_iter) {
  MinNorm<D> res;
  int S[D + 1];
  double lam[D + 1];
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
  bool refine = false;    // in the settle phase
  bool settled = false;   // x is a refined affine minimizer
  double gap = std::numeric_limits<double>::infinity();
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
    gap = nx - m / nx;
    bool in_corral = false;
    for (int c = 0; c < k; ++c) in_corral |= (S[c] == j);
    bool step = !(gap <= gap_tol) && !in_corral && k < D + 1;
    int S_old[D + 1];
    double lam_old[D + 1], xn[D];
    const int k_old = k;
    for (int c = 0; c < k; ++c) {
      S_old[c] = S[c];
      lam_old[c] = lam[c];
    }
    if (step) {
      S[k] = j;
      lam[k] = 0.0;
      ++k;
      const bool ok = detail::minor_cycle<D>(pts, S, lam, &k, rank_tol, refine, xn);
      // Wolfe strictly decreases |x|; otherwise roll back.
      const double xxn = ok ? dot<D>(xn, xn) : xx;
      step = ok && xxn < xx;
      if (step) {
        for (int i = 0; i < D; ++i) x[i] = xn[i];
        xx = xxn;
        settled = refine;
        continue;
      }
      k = k_old;
      for (int c = 0; c < k; ++c) {
        S[c] = S_old[c];
        lam[c] = lam_old[c];
      }
    }
    if (refine) {  // optimal to tolerance, or stalled at the rounding floor
      res.stalled = !(gap <= gap_tol);
      break;
    }
    // The plain phase stopped: settle the current corral, then go on.
    refine = true;
    if (detail::minor_cycle<D>(pts, S, lam, &k, rank_tol, true, xn)) {
      for (int i = 0; i < D; ++i) x[i] = xn[i];
      xx = dot<D>(x, x);
      settled = true;
    } else {  // a numerically singular corral: keep the plain point
      k = k_old;
      for (int c = 0; c < k; ++c) {
        S[c] = S_old[c];
        lam[c] = lam_old[c];
      }
      res.stalled = true;
      break;
    }
  }
  res.iterations = it;
  res.settled = settled;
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
    // A settled x is accurate to ~eps |x|, so its gap is accurate to a few
    // d * eps * S and the tolerance itself is the floor.  An unsettled one
    // (plain sum, abs error ~eps * S) has a gap (|x|^2 - p.x)/|x| that
    // amplifies that error by S/|x|: its floor is gap_tol * max(1, S/|x|).
    double amplification = 1.0;
    if (!settled) {
      double s2 = 0.0;
      for (int i = 0; i < n; ++i) {
        const double* p = pts + static_cast<long>(i) * D;
        s2 = std::fmax(s2, dot<D>(p, p));
      }
      amplification = std::fmax(1.0, std::sqrt(s2) / res.norm);
    }
    res.converged = (res.norm - res.lower) <= 4.0 * gap_tol * amplification;
  }
  return res;
}

}  // namespace gqref
