// Support oracles of grasp wrench spaces and task sets, for one grasp, in
// float64 whatever the input dtype T (the same closed forms as
// gqjax/support.py, which documents them):
//
//   exact cone, contact i:  h_i(u) = beta_0 + |(beta_1, beta_2, beta_3)|,
//                           beta = E_i u  (E_i: the (4, 6) contact basis)
//   k-edge pyramid:         h_i(u) = max_j rim_j . beta
//   "l1":    h_W = max_i h_i     "linf":  h_W = sum_i h_i
//   "linf0": h_W = sum_i max(0, h_i)
//   point set:  h_W = max_j u . w_j      Minkowski sum: sum_i max_j u . w_ij
//
// Labels (what the gradients re-evaluate, gqjax.engine) are not stored: a
// support vertex keeps the direction u that produced it, and the oracle
// recomputes the label from u at the end (the argmax is deterministic, ties
// going to the first index as in jnp.argmax).
#pragma once

#include <cmath>
#include <cstdint>
#include <type_traits>

#ifdef __CUDACC__
#define GQ_HD __host__ __device__
#else
#define GQ_HD
#endif

namespace gqeng {

#ifndef __CUDACC__
using std::isfinite;
#endif

constexpr int kDim = 6;
constexpr int kCorral = 7;
// Largest contact count of the compiled oracles: per-contact coefficients
// live in a fixed local array (no allocation in the hot path).
constexpr int kMaxContacts = 16;

template <class E>
struct Strided {
  E* p = nullptr;
  int64_t s = 1;
  GQ_HD E& operator[](int64_t j) const { return p[j * s]; }
};

enum Norm : int { kL1 = 0, kLinf = 1, kLinf0 = 2 };

template <class T>
GQ_HD inline double dot6t(const T* w, const double* u) {
  double s = 0.0;
  for (int k = 0; k < kDim; ++k) s += (double)w[k] * u[k];
  return s;
}

// Contact wrench space: basis (m, 4, 6), rim (k, 4) (k = 0: exact cone),
// mask (m).
template <class T>
struct ContactOracle {
  const T* basis;
  const T* rim;
  const bool* mask;
  int m, k, norm;

  GQ_HD bool finite() const {
    for (int i = 0; i < m * 4 * kDim; ++i)
      if (!isfinite((double)basis[i])) return false;
    return true;
  }

  // gqjax.wrench.wrench_scale: the largest axis-wrench norm, at least 1.
  GQ_HD double scale() const {
    double s = 1.0;
    for (int i = 0; i < m; ++i) {
      if (!mask[i]) continue;
      const T* e = basis + (int64_t)i * 4 * kDim;
      double q = 0.0;
      for (int r = 0; r < kDim; ++r) q += (double)e[r] * e[r];
      s = fmax(s, sqrt(q));
    }
    return s;
  }

  // Per-contact coefficients c (m, 4) of the support point at u; returns h_W.
  GQ_HD double coefficients(const double* u, double* c) const {
    double best = -INFINITY, total = 0.0;
    int arg = -1;
    double h[kMaxContacts];
    for (int i = 0; i < m; ++i) {
      const T* e = basis + (int64_t)i * 4 * kDim;
      double beta[4];
      for (int r = 0; r < 4; ++r) beta[r] = dot6t(e + r * kDim, u);
      double* ci = c + 4 * i;
      if (k == 0) {
        double nb = sqrt(beta[1] * beta[1] + beta[2] * beta[2] + beta[3] * beta[3]);
        h[i] = beta[0] + nb;
        ci[0] = 1.0;
        for (int r = 1; r < 4; ++r) ci[r] = nb > 0 ? beta[r] / nb : 0.0;
      } else {
        int jb = 0;
        double sb = -INFINITY;
        for (int j = 0; j < k; ++j) {
          const T* rj = rim + 4 * j;
          double s = (double)rj[0] * beta[0] + (double)rj[1] * beta[1] +
                     (double)rj[2] * beta[2] + (double)rj[3] * beta[3];
          if (s > sb) { sb = s; jb = j; }
        }
        h[i] = sb;
        for (int r = 0; r < 4; ++r) ci[r] = (double)rim[4 * jb + r];
      }
    }
    for (int i = 0; i < m; ++i) {
      bool keep = mask[i];
      if (norm == kL1) {
        if (keep && h[i] > best) { best = h[i]; arg = i; }
      } else if (norm == kLinf) {
        if (keep) total += h[i];
      } else {
        keep = keep && h[i] > 0;
        if (keep) total += h[i];
      }
      if (norm != kL1 && !keep)
        for (int r = 0; r < 4; ++r) c[4 * i + r] = 0.0;
    }
    if (norm == kL1) {
      for (int i = 0; i < m; ++i)
        if (i != arg) for (int r = 0; r < 4; ++r) c[4 * i + r] = 0.0;
      return best;
    }
    return total;
  }

  GQ_HD double support(const double* u, double* p) const {
    double c[4 * kMaxContacts];
    double h = coefficients(u, c);
    for (int k2 = 0; k2 < kDim; ++k2) p[k2] = 0.0;
    for (int i = 0; i < m; ++i)
      for (int r = 0; r < 4; ++r) {
        double cr = c[4 * i + r];
        if (cr == 0.0) continue;
        const T* e = basis + ((int64_t)i * 4 + r) * kDim;
        for (int k2 = 0; k2 < kDim; ++k2) p[k2] += cr * (double)e[k2];
      }
    return h;
  }
};

// conv(points): points (n, 6), mask (n).
template <class T>
struct PointOracle {
  const T* pts;
  const bool* mask;
  int n;

  GQ_HD bool finite() const {
    bool any = false;
    for (int j = 0; j < n; ++j) {
      if (!mask[j]) continue;
      any = true;
      for (int k = 0; k < kDim; ++k)
        if (!isfinite((double)pts[(int64_t)j * kDim + k])) return false;
    }
    return any;
  }
  GQ_HD double scale() const {
    double s = 0.0;
    for (int j = 0; j < n; ++j) {
      if (!mask[j]) continue;
      double q = 0.0;
      for (int k = 0; k < kDim; ++k) q += (double)pts[(int64_t)j * kDim + k] * pts[(int64_t)j * kDim + k];
      s = fmax(s, sqrt(q));
    }
    return fmax(s, 1e-300);
  }
  GQ_HD int argmax(const double* u, double* h) const {
    int jb = -1;
    double sb = -INFINITY;
    for (int j = 0; j < n; ++j) {
      if (!mask[j]) continue;
      double s = dot6t(pts + (int64_t)j * kDim, u);
      if (s > sb) { sb = s; jb = j; }
    }
    *h = sb;
    return jb;
  }
  GQ_HD double support(const double* u, double* p) const {
    double h;
    int j = argmax(u, &h);
    for (int k = 0; k < kDim; ++k) p[k] = (double)pts[(int64_t)j * kDim + k];
    return h;
  }
};

// sum_i conv(sets[i]): sets (m, k, 6), mask (m, k); a set with no generator
// in use is {0}.
template <class T>
struct MinkowskiOracle {
  const T* sets;
  const bool* mask;
  int m, k;

  GQ_HD bool finite() const {
    bool any = false;
    for (int j = 0; j < m * k; ++j) {
      if (!mask[j]) continue;
      any = true;
      for (int q = 0; q < kDim; ++q)
        if (!isfinite((double)sets[(int64_t)j * kDim + q])) return false;
    }
    return any;
  }
  GQ_HD double scale() const {
    double s = 0.0;
    for (int i = 0; i < m; ++i) {
      double b = 0.0;
      for (int j = 0; j < k; ++j) {
        if (!mask[i * k + j]) continue;
        const T* w = sets + ((int64_t)i * k + j) * kDim;
        double q = 0.0;
        for (int r = 0; r < kDim; ++r) q += (double)w[r] * w[r];
        b = fmax(b, sqrt(q));
      }
      s += b;
    }
    return fmax(s, 1e-300);
  }
  // Index of each set's maximiser (-1 for an unused set); returns h_W.
  GQ_HD double argmax(const double* u, int* idx) const {
    double h = 0.0;
    for (int i = 0; i < m; ++i) {
      int jb = -1;
      double sb = -INFINITY;
      for (int j = 0; j < k; ++j) {
        if (!mask[i * k + j]) continue;
        double s = dot6t(sets + ((int64_t)i * k + j) * kDim, u);
        if (s > sb) { sb = s; jb = j; }
      }
      idx[i] = jb;
      if (jb >= 0) h += sb;
    }
    return h;
  }
  GQ_HD double support(const double* u, double* p) const {
    int idx[kMaxContacts * 4];
    for (int q = 0; q < kDim; ++q) p[q] = 0.0;
    double h = argmax(u, idx);
    for (int i = 0; i < m; ++i) {
      if (idx[i] < 0) continue;
      const T* w = sets + ((int64_t)i * k + idx[i]) * kDim;
      for (int q = 0; q < kDim; ++q) p[q] += (double)w[q];
    }
    return h;
  }
};

// Task wrench set K (shared by a batch): kind 0 none (h_K = 1), 1 a polytope
// conv(rows of data (R, 6)), 2 an ellipsoid with h_K(u) = sqrt(u^T A u),
// A = data (6, 6).
template <class T>
struct Task {
  int kind = 0;
  const T* data = nullptr;
  int rows = 0;

  GQ_HD bool active() const { return kind != 0; }
  GQ_HD double value(const double* u) const {
    if (kind == 1) {
      double best = -INFINITY;
      for (int j = 0; j < rows; ++j) best = fmax(best, dot6t(data + (int64_t)j * kDim, u));
      return best;
    }
    if (kind == 2) {
      double q = 0.0;
      for (int r = 0; r < kDim; ++r) q += u[r] * dot6t(data + r * kDim, u);
      return q > 0 ? sqrt(q) : 0.0;
    }
    return 1.0;
  }
  // Maximiser y_K(u) of u.y over K (for h_K(u) > 0).
  GQ_HD void point(const double* u, double* y) const {
    for (int k = 0; k < kDim; ++k) y[k] = 0.0;
    if (kind == 1) {
      int jb = 0;
      double best = -INFINITY;
      for (int j = 0; j < rows; ++j) {
        double v = dot6t(data + (int64_t)j * kDim, u);
        if (v > best) { best = v; jb = j; }
      }
      for (int k = 0; k < kDim; ++k) y[k] = (double)data[(int64_t)jb * kDim + k];
    } else if (kind == 2) {
      double h = value(u);
      if (h > 0)
        for (int r = 0; r < kDim; ++r) y[r] = dot6t(data + r * kDim, u) / h;
    }
  }
};

}  // namespace gqeng
