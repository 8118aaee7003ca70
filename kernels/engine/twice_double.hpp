// Error-free transformations and the twice-precision dot product, shared by
// the reference (kernels/geometry.hpp, min_norm_point.hpp) and the engine's
// solver on both handlers (kernels/engine/solver.hpp, host and CUDA).
//
// a + b = s + e and a * b = p + e exactly: Knuth's TwoSum, Dekker's TwoProd
// with Veltkamp's split, so no FMA is needed.  Every target builds without
// contraction (-ffp-contract=off on the host, -fmad=false on CUDA), which
// keeps the error terms exact and the CPU and CUDA results identical.
// It lives under engine/ because the CUDA build and the wheel's csrc copy
// take only that folder.
#pragma once

#ifndef GQ_HD
#ifdef __CUDACC__
#define GQ_HD __host__ __device__
#else
#define GQ_HD
#endif
#endif

namespace gqtwice {

GQ_HD inline void two_sum(double a, double b, double* s, double* e) {
  *s = a + b;
  const double z = *s - a;
  *e = (a - (*s - z)) + (b - z);
}

GQ_HD inline void two_prod(double a, double b, double* p, double* e) {
  const double split = 134217729.0;  // 2^27 + 1
  *p = a * b;
  const double ca = split * a, cb = split * b;
  const double ah = ca - (ca - a), al = a - ah;
  const double bh = cb - (cb - b), bl = b - bh;
  *e = ((ah * bh - *p) + ah * bl + al * bh) + al * bl;
}

// a.b as an unevaluated sum hi + lo, as accurate as if computed in twice the
// working precision (Ogita, Rump & Oishi 2005, Dot2):
// |hi + lo - a.b| <= eps^2-level * sum |a_i b_i| + eps |a.b|-level in lo.
template <int D>
GQ_HD inline void dot2(const double* a, const double* b, double* hi, double* lo) {
  double p, s;
  two_prod(a[0], b[0], &p, &s);
  for (int i = 1; i < D; ++i) {
    double h, r, q;
    two_prod(a[i], b[i], &h, &r);
    two_sum(p, h, &p, &q);
    s += q + r;
  }
  *hi = p;
  *lo = s;
}

}  // namespace gqtwice
