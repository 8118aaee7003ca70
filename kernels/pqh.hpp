// Exact CPU reference for grasp-quality metrics on finite wrench sets:
// seed 000 (Liu & Carpin 2016), "Partial convex hull algorithms for efficient
// grasp quality evaluation".
//
//  * gws_quality(partial=true):  PQHGWS (Algorithm 1), the signed
//    Ferrari-Canny quality Q of W = conv(points): Q > 0 is the radius of the
//    largest origin-centred ball in W (Eqs. 3 and 5), Q < 0 is minus the exact
//    Euclidean distance from the origin to W, Q = 0 on the boundary.
//  * gws_quality(partial=false): the same value from the complete QuickHull
//    (the baseline whose cost PQHGWS saves; Fig. 6).
//  * ows_quality(brute_force=false): PQHOWS (Algorithm 2),
//    Q_OWS = max{r : r CH(OWS) in W} (Eq. 7, Theorem 1);
//    ows_quality(brute_force=true): Eqs. 8-9 over the complete hull.
//
// Inputs are row-major (n, d) float64 arrays, 1 <= d <= kMaxDim (wrenches are
// 6-D; the code is dimension-generic and tested for d = 2..6).  Inputs must be
// finite (the Python layer checks).  Every call returns a defined value and a
// status; nothing here throws on degenerate geometry.
#pragma once

#include <cstdint>
#include <vector>

namespace gqref {

// Status bits.  These are the values of gqjax.Status (gqjax/quality.py); a
// test pins the correspondence.
constexpr int kConverged = 1;
constexpr int kNotForceClosure = 2;
constexpr int kDegenerate = 4;
constexpr int kMaxIterations = 8;
constexpr int kCapacity = 16;

constexpr int kMaxDim = 8;

// ---------------------------------------------------------------------------
// Tolerances.  All are absolute distances  tol = kDistUlpsPerDim * d * eps * S
// with S = max_i |p_i| (the data's magnitude) and eps = 2^-52:
//   * a point is "beyond" a facet only if it clears its hyperplane by > tol;
//   * the input is flat (lower-dimensional) if every point lies within tol of
//     the affine hull of a simplex grown greedily from it;
//   * a quality with |Q| <= tol is reported as exactly 0 (origin on the
//     boundary), and Wolfe's distance phase stops at a duality gap of tol.
// Rationale: a signed distance n.p - b in d dimensions carries a rounding
// error of a few d * eps * S (dot product plus the normal's own error; the
// normals of thin facets are refined so that this holds for every facet, see
// geometry.hpp).  64 d ulps (~8.5e-14 S in 6-D) is well above that and far
// below the 1e-9 * max(|Q|, 1e-3 S) accuracy the tests demand, so dropping
// points within tol of a facet changes Q invisibly at that accuracy.
// Structured inputs (exactly coplanar facets and points, see quickhull.hpp)
// put points within rounding of facets; insertion detects the resulting
// inconsistencies and raises the threshold locally, up to kApexRel * S, or
// merges a cone facet into its coplanar horizon neighbour.
constexpr double kDistUlpsPerDim = 64.0;

// A new facet is the cone from the inserted point q over a horizon ridge R.
// If q lies within kApexRel * S of aff(R) the facet is refused as a sliver
// (see quickhull.hpp): it only arises when rounding marked a facet through R
// visible although q is within kApexRel * S of its plane, and that facet is
// then treated as coplanar with q.  Facet normals are refined to the exact
// vertices' normal (geometry.hpp), which converges in a few steps for any
// height above ~1e3 eps S; 2^-40 ~ 9.1e-13 (~11 tol in 6-D) leaves a wide
// margin and keeps genuinely thin facets, which float32-rounded wrenches
// produce at heights of 1e-9..1e-6 S.  It is also the cap of a raised
// visibility threshold, so a certified Q is exact to kApexRel * S (the tests
// demand 1e-9 * max(|Q|, 1e-3 S) >= 1e-12 S).  (It was 2^-30 with unrefined
// normals: there it refused real facets, and the raised thresholds folded
// the surface on float32-rounded input.)
constexpr double kApexRel = 9.094947017729282e-13;  // 2^-40

// Hard cap on live facets (memory guard, about 0.6 GB in 6-D).  Exceeding it
// sets kCapacity and returns certified bounds instead of looping on.
constexpr std::int64_t kMaxFacets = 4000000;

struct Result {
  double value = 0.0;         // signed Q (GWS) or Q_OWS (see the functions)
  bool force_closure = false; // origin strictly inside W (|Q| > tol)
  int status = 0;             // kConverged | kNotForceClosure | ...
  std::int64_t points_processed = 0;  // points added to the hull (incl. simplex)
  std::int64_t hyperplanes = 0;       // facets (hyperplanes) created
  std::int64_t iterations = 0;        // expansions after the initial simplex
  std::int64_t facets = 0;            // live facets at exit
  std::int64_t distance_iterations = 0;  // Wolfe major iterations (0 if unused)
  std::int64_t repairs = 0;   // insertions that needed a looser visibility pass
  std::int64_t skipped = 0;   // points dropped by failed insertions
  std::int64_t hidden = 0;    // facets treated as coplanar: sliver retries and
                              // cone facets merged into a horizon neighbour
  int rank = 0;               // affine dimension of the input (at tol)
  double scale = 0.0;         // S
  double tolerance = 0.0;     // tol
  double seconds = 0.0;       // wall time of the computation (steady clock)
  std::vector<double> direction;  // weakest unit direction u (argmin h_W(u))
};

struct HullExport {
  int d = 0;
  std::vector<double> normals;  // (F, d) outward unit normals
  std::vector<double> offsets;  // (F,)  n.x <= b inside
  std::vector<int> vertices;    // (F, d) vertex indices
  Result result;                // the full-hull GWS result
};

struct MinNormOut {
  std::vector<double> x;        // minimum-norm point of conv(points)
  double norm = 0.0;            // |x| (upper bound on the distance)
  double lower = 0.0;           // certified lower bound on the distance
  std::int64_t iterations = 0;
  bool inside = false, converged = false, stalled = false;
  std::vector<int> corral;      // support points of x
  std::vector<double> weights;  // their convex weights
};

// Signed Ferrari-Canny quality of conv(pts).  partial=true runs PQHGWS,
// partial=false the complete QuickHull; both return the same value.
//   value: Q (> 0: force closure; < 0: -dist(0, W); 0: boundary/flat).
//   direction: the final nearest facet's normal (Q >= 0) or -x/|x| with x the
//   minimum-norm point (Q < 0); for a flat set containing the origin, a normal
//   of its affine hull.
Result gws_quality(const double* pts, int n, int d, bool partial);

// Q_OWS = max{r : r conv(ows) in conv(pts)} (Eq. 7).  Defined only when the
// origin is strictly inside conv(pts); otherwise force_closure = false,
// kNotForceClosure is set and value is the signed GWS quality (<= 0), as the
// JAX engine does for task sets.  +infinity if every OWS point is 0.
// ows is row-major (m, ows_d); ows_d must equal d.
Result ows_quality(const double* pts, int n, int d, const double* ows, int m, int ows_d,
                   bool brute_force);

// The complete hull's facets (for tests and the brute force).
HullExport full_hull(const double* pts, int n, int d);

// Wolfe's minimum-norm point of conv(pts), with the reference's tolerances.
MinNormOut min_norm_point(const double* pts, int n, int d);

// The absolute distance tolerance used for this input (see above).
double distance_tolerance(const double* pts, int n, int d);

}  // namespace gqref
