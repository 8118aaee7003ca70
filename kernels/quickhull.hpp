// An incremental QuickHull (Barber, Dobkin & Huhdanpaa 1996) in dimension D,
// built so that it can be stopped early: seed 000's "partial quick hull".
//
// Geometry and conventions (seed 000, Sections 3 and 5):
//  * The hull is a simplicial complex: every facet F has D vertices (indices
//    into the input), a unit normal n pointing to its outside set O(H(F)) and
//    an offset b with n.x = b on H(F) and n.x <= b inside.  The offset of the
//    origin o(H(F), 0) of Definition 6 is exactly b (positive when the origin
//    is on the inside).  Non-simplicial facets of the true hull are carried as
//    several coplanar simplices; every quantity used here (min offset, ratios
//    of Eq. 8) is a property of the hyperplanes only, so that is harmless.
//  * nb[i] is the facet across the ridge opposite vertex v[i].
//  * Outside sets (Qhull-style conflict lists): every point not yet known to
//    be inside the current hull is assigned to exactly ONE facet it lies
//    beyond (the one it is furthest beyond among the facets it was tested
//    against).  A facet's list is therefore a subset of the paper's O(F),
//    which is *all* points beyond H(F); PQH's stopping test needs the latter,
//    so furthest_above() scans every pending point (n*D flops, cheap).
//  * Orientation: normals are oriented away from an interior point c, the
//    centroid of the initial simplex.  c stays strictly inside every later
//    hull (hulls only grow), at least min-height/(D+1) from every facet, so
//    the orientation test is never close to zero.
//
// Robustness (issue 19, item 4).  Every tolerance is an absolute distance
// derived from the data scale S = max_i |p_i|; see pqh.hpp for the constants.
// The rule is "checked insertion on accurate hyperplanes, with coplanar cone
// facets merged into their horizon neighbour":
//  * Accurate hyperplanes.  Every facet's normal is refined to the normal of
//    the exact vertices (hyperplane_through in geometry.hpp), so a signed
//    distance n.p - b is accurate to a few d * eps * S whatever the facet's
//    shape.  Without this, a thin facet (height h) has a normal off by
//    ~eps * S / h and distances off by ~eps * S^2 / h.  Float32-rounded grasp
//    wrenches make thin facets the normal case: exactly coplanar wrenches
//    (one contact's rim is a circle in a 2-flat; contacts on one planar patch
//    share force directions) are scattered by ~1e-8 S, so heights of
//    1e-9..1e-6 S are common.  Misjudged visibility then folded the surface,
//    and PQH certified final facets with vertices ~1e-2 S beyond them (values
//    up to 40% low); the complete hull was wrong on 8% of such grasps.
//  * A point is beyond a facet only if it clears the hyperplane by more than
//    tol.  Points within tol are treated as on/inside (as Qhull does with its
//    coplanar points), which changes Q by at most tol.  In float64 data the
//    exact coplanarities above survive to rounding, so many points lie within
//    rounding of many facets.
//  * Insertion checks its own result, at its visibility threshold t (tol
//    first):
//     - no sliver: the apex of a cone facet over a horizon ridge R must be
//       more than apex_tol (2^-40 S, where the refinement still converges in
//       a few steps) from aff(R).  Otherwise q is within apex_tol of the
//       visible facet F through R, i.e. F is visible by rounding noise: the
//       insertion is retried with t raised above F's distance (or x2), which
//       treats F as coplanar;
//     - a closed horizon: every (D-3)-face of the horizon lies in exactly two
//       horizon ridges (else retried with t x8);
//     - local convexity across every horizon ridge R: the vertex of the
//       surviving neighbour g opposite R must not lie beyond the new facet by
//       more than max(t, tol).  This fails only when q is beyond g (by at
//       most t, or g would be visible) and close to aff(R): the cone facet
//       then tilts by dist(q, H(g)) / dist(q, aff R) and would fold over g by
//       far more than t.  Every vertex of that facet is within t of H(g), so
//       it is coplanar with g at the threshold and takes g's hyperplane (a
//       merge, as Qhull merges coplanar facets; merged() counts them).  If q
//       is below g by more than t the attempt is refused instead;
//     - a cone facet whose normal is not determined in double precision (its
//       refinement does not converge: a thin ridge, e.g. four rounded
//       cocircular rim points, with q aligned to it, so its vertices lie in
//       a (D-2)-flat to ~1e-20 S) is merged the same way when q is within t
//       of H(g); otherwise it keeps its unrefined normal and faces the
//       convexity check like any other.
//    A refused attempt is retried with stricter thresholds (up to apex_tol),
//    then looser ones (0, -tol: coplanar facets are replaced too).  If every
//    attempt fails the point is dropped (kDropped, skipped(); the driver
//    flags DEGENERATE).  The structure is never left inconsistent, and every
//    call terminates: each point is inserted or dropped at most once.
//  * What an accepted threshold costs: with t, a vertex may lie up to t
//    beyond a facet (q beyond a facet treated as coplanar, or off its merged
//    facet's plane); accepted_threshold() is the largest t used (tol if no
//    insertion needed a stricter one), at most apex_tol ~ 1e-12 S.
//  * Certification (the drivers, pqh.cpp): a final facet f is certified when
//    EVERY input point, vertices of the surface and dropped points included,
//    lies within accepted_threshold() of H(f) (excess()).  Then h_W(n_f) <=
//    b_f + accepted_threshold(), and b_f, the least offset of a closed
//    surface around the origin whose vertices lie in W, is <= Q: so Q is
//    exact to accepted_threshold().  A final facet that fails it (a surface
//    folded by rounding, or a dropped point beyond it) makes the result
//    DEGENERATE, never CONVERGED.
//  * Observed on float32-rounded grasp wrenches (L1, k = 4..16; 5 meshes x
//    1024 grasps and 3000 grasps on trimesh primitives): PQH matches Qhull to
//    1e-9 on every grasp but those within ~1e-8 S of the boundary, whose
//    non-force-closure value is Wolfe's (min_norm_point.hpp), not the hull's;
//    it merges a facet in < 1% of grasps and no final facet failed its
//    certificate.  The complete hull does as well except on ~0.1% of the
//    primitive grasps, whose rounded wrenches keep exact degeneracies (flat
//    faces: identical force directions): it drops points there, flagged
//    DEGENERATE.
//  * Facet slots are recycled through a free list; a uid per slot lets the
//    drivers' lazy priority queues detect stale entries.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "geometry.hpp"

#ifdef GQREF_DEBUG
#include <cstdio>
#define GQ_DBG(...) std::fprintf(stderr, __VA_ARGS__)
#else
#define GQ_DBG(...) ((void)0)
#endif

namespace gqref {

// kDropped: a point no insertion could place (skipped()); never retried.
enum class PointState : std::uint8_t { kPending, kInside, kVertex, kDropped };

template <int D>
class Quickhull {
 public:
  struct Facet {
    std::array<int, D> v;   // vertex indices
    std::array<int, D> nb;  // nb[i]: neighbour across the ridge opposite v[i]
    Vec<D> n;               // outward unit normal
    double b = 0.0;         // offset: n.x = b on the hyperplane
    int out_head = -1;      // conflict list (linked through next_)
    int out_count = 0;
    int furthest = -1;      // furthest point of the conflict list
    double furthest_dist = 0.0;
    std::uint32_t uid = 0;      // creation number (for lazy heaps)
    std::uint32_t tested = 0;   // BFS stamp: visibility was evaluated
    std::uint32_t visible = 0;  // BFS stamp: facet is visible
    bool alive = false;
  };

  // pts: row-major n x D; tol: the distance tolerance described above;
  // apex_tol: least distance of a new apex from the affine hull of its
  // horizon ridge, and the cap of a raised visibility threshold (see the
  // header).
  Quickhull(const double* pts, int n, double tol, double apex_tol, std::int64_t max_facets)
      : pts_(pts), n_(n), tol_(tol), apex_tol_(apex_tol), max_facets_(max_facets),
        state_(n, PointState::kPending), next_(n, -1), owner_(n, -1), accepted_thr_(tol) {}

  const double* point(int i) const { return pts_ + static_cast<long>(i) * D; }
  double distance(const Facet& f, const double* p) const { return dot<D>(f.n.data(), p) - f.b; }
  double distance(const Vec<D>& n, double b, const double* p) const { return dot<D>(n.data(), p) - b; }
  double distance(int f, int p) const { return distance(facets_[f], point(p)); }

  // Greedy maximal-volume initial simplex.  Returns the affine rank r of the
  // input at tolerance tol (0 <= r <= D).  When r == D the simplex's D+1
  // facets are created and every other point is assigned to a conflict list;
  // otherwise nothing is built and flat_normal() holds a unit vector
  // orthogonal to the input's affine hull.
  int build_simplex();

  // Inserts point q (which must be beyond facet `seed` by more than tol): the
  // visible region is grown from `seed`, replaced by the cone from q over its
  // horizon, and the conflict lists of the removed facets are redistributed
  // over the new facets.  Returns false if q had to be dropped (see header).
  bool insert(int q, int seed);

  // The pending point furthest beyond facet f (by more than tol), or -1.
  // This scans every pending point: it is the paper's outside set O(F).
  int furthest_above(int f, double* dist);

  // Certification of a final facet f: max over EVERY input point (pending,
  // inside, dropped and vertices alike) of its distance beyond H(f).  Then
  // h_W(n_f) = b_f + max(excess, 0) exactly (to rounding), whatever state the
  // surface is in.
  double excess(int f) const;

  // Accessors.
  std::vector<Facet>& facets() { return facets_; }
  const std::vector<Facet>& facets() const { return facets_; }
  const std::vector<int>& last_created() const { return created_; }  // new slots
  const std::vector<int>& last_removed() const { return removed_; }  // dead slots
  const std::vector<int>& simplex() const { return simplex_; }
  const Vec<D>& flat_normal() const { return flat_normal_; }
  double interior_margin() const { return margin_; }
  std::int64_t facets_created() const { return created_total_; }
  std::int64_t points_inserted() const { return inserted_total_; }
  std::int64_t repairs() const { return repairs_; }
  std::int64_t skipped() const { return skipped_; }
  std::int64_t hidden() const { return hidden_total_; }
  std::int64_t merged() const { return merged_total_; }
  std::int64_t alive_facets() const { return alive_count_; }
  bool capacity_exceeded() const { return capacity_exceeded_; }
  int num_slots() const { return static_cast<int>(facets_.size()); }
  // Conflict-list assignment rule for redistributed points (see try_insert).
  void set_first_found(bool v) { first_found_ = v; }
  double tol() const { return tol_; }
  // The largest visibility threshold of an accepted insertion (tol at least):
  // how far a vertex may lie beyond a facet of a consistent surface.
  double accepted_threshold() const { return accepted_thr_; }

 private:
  struct NewFacet {
    std::array<int, D> v;
    std::array<int, D> nb;  // neighbours: old slot for the horizon ridge, else
                            // index into tentative_ (resolved at commit)
    Vec<D> n;
    double b;
    int apex_slot;          // position of q in v
    int old_facet;          // the visible facet it replaces across the ridge
  };

  int alloc_facet();
  // 0: ok; 1: the vertices (other than the apex) are dependent, or the plane
  // passes through the interior point; 2: the apex v[apex_slot] lies within
  // apex_tol of the affine hull of the other vertices; 3: the simplex is
  // numerically degenerate (no usable normal, see hyperplane_through).
  int orient_and_check(const std::array<int, D>& v, int apex_slot, Vec<D>* n, double* b) const;
  void add_to_conflict(int f, int p, double dist);
  void remove_from_conflict(int f, int p);
  enum class InsertCode { kOk, kSliver, kTopology, kReflex, kDegenerate, kCapacity };
  // One insertion attempt at a visibility threshold; on kSliver, *raise_to
  // is the distance of the offending visible facet.
  InsertCode try_insert(int q, int seed, double threshold, double* raise_to);

  const double* pts_;
  int n_;
  double tol_;
  double apex_tol_;
  std::int64_t max_facets_;
  std::vector<PointState> state_;
  std::vector<int> next_;   // conflict-list links
  std::vector<int> owner_;  // facet whose conflict list holds the point
  std::vector<int> pending_;  // points that may still be outside (lazy compaction)

  std::vector<Facet> facets_;
  std::vector<int> free_;
  std::vector<int> created_, removed_;
  std::vector<int> simplex_;
  Vec<D> center_{};
  Vec<D> flat_normal_{};
  double margin_ = 0.0;
  std::uint32_t stamp_ = 0;
  std::uint32_t uid_counter_ = 0;
  std::int64_t created_total_ = 0, inserted_total_ = 0, repairs_ = 0, skipped_ = 0;
  std::int64_t hidden_total_ = 0;  // sliver retries
  std::int64_t merged_total_ = 0;  // cone facets given a horizon neighbour's plane
  double accepted_thr_ = 0.0;
  // Most stricter-threshold retries of one insertion.
  static constexpr int kMaxStrict = 24;
  std::int64_t alive_count_ = 0;
  bool capacity_exceeded_ = false;
  bool first_found_ = false;

  // Scratch reused across insertions.
  std::vector<int> stack_, visible_list_;
  std::vector<NewFacet> tentative_;
  struct RidgeKey { std::array<int, (D > 2 ? D - 2 : 1)> k; int facet, slot; bool matched; };
  std::vector<RidgeKey> keys_;
  std::vector<int> table_;
};

// ---------------------------------------------------------------------------
// Implementation
// ---------------------------------------------------------------------------

template <int D>
int Quickhull<D>::alloc_facet() {
  if (!free_.empty()) {
    const int f = free_.back();
    free_.pop_back();
    return f;
  }
  facets_.emplace_back();
  return static_cast<int>(facets_.size()) - 1;
}

template <int D>
int Quickhull<D>::orient_and_check(const std::array<int, D>& v, int apex_slot, Vec<D>* n,
                                   double* b) const {
  // The apex goes last so that the last |R_jj| of the QR is its distance from
  // the affine hull of the ridge.
  const double* vp[D];
  int w = 0;
  for (int i = 0; i < D; ++i)
    if (i != apex_slot) vp[w++] = point(v[i]);
  if (apex_slot >= 0) vp[w++] = point(v[apex_slot]);
  // Ridge vertices come from a valid facet; rank_tol = tol only rejects
  // configurations that are dependent at the distance tolerance.
  const int code = hyperplane_through<D>(vp, n->data(), b, tol_, apex_slot >= 0 ? apex_tol_ : tol_);
  if (code != 0 && code != 3) {
    GQ_DBG("  degenerate facet (code %d)\n", code);
    return code;
  }
  const double s = dot<D>(n->data(), center_.data()) - *b;
  if (!(std::fabs(s) > tol_)) {  // plane through the interior point
    GQ_DBG("  plane through the interior point (%g, margin %g)\n", s, margin_);
    return 1;
  }
  if (s > 0.0) {
    for (int i = 0; i < D; ++i) (*n)[i] = -(*n)[i];
    *b = -*b;
  }
  return code;
}

template <int D>
void Quickhull<D>::add_to_conflict(int f, int p, double dist) {
  Facet& F = facets_[f];
  next_[p] = F.out_head;
  F.out_head = p;
  ++F.out_count;
  owner_[p] = f;
  if (F.furthest < 0 || dist > F.furthest_dist) {
    F.furthest = p;
    F.furthest_dist = dist;
  }
}

template <int D>
void Quickhull<D>::remove_from_conflict(int f, int p) {
  Facet& F = facets_[f];
  int prev = -1;
  for (int c = F.out_head; c >= 0; prev = c, c = next_[c]) {
    if (c == p) {
      if (prev < 0) F.out_head = next_[c];
      else next_[prev] = next_[c];
      --F.out_count;
      break;
    }
  }
  if (F.furthest == p) {  // recompute the furthest point
    F.furthest = -1;
    F.furthest_dist = 0.0;
    for (int c = F.out_head; c >= 0; c = next_[c]) {
      const double d = distance(F, point(c));
      if (F.furthest < 0 || d > F.furthest_dist) {
        F.furthest = c;
        F.furthest_dist = d;
      }
    }
  }
  owner_[p] = -1;
}

template <int D>
int Quickhull<D>::build_simplex() {
  simplex_.clear();
  flat_normal_.fill(0.0);
  if (n_ == 0) return 0;
  // First point: an extreme point along the coordinate axis of largest
  // spread (Qhull's choice; any start is correct).  Then the simplex grows
  // by the point furthest from its current affine hull.  The residuals
  // r_i = (p_i - p_0) minus their projection on the simplex's directions are
  // kept for all points and updated by one modified Gram-Schmidt projection
  // per step (O(n D) per step); the chosen direction is re-orthogonalized
  // against the whole basis so that the basis stays orthonormal to
  // working precision.
  int a = 0;
  double spread = -1.0;
  for (int ax = 0; ax < D; ++ax) {
    int lo = 0, hi = 0;
    for (int i = 1; i < n_; ++i) {
      if (point(i)[ax] < point(lo)[ax]) lo = i;
      if (point(i)[ax] > point(hi)[ax]) hi = i;
    }
    const double s = point(hi)[ax] - point(lo)[ax];
    if (s > spread) {
      spread = s;
      a = lo;
    }
  }
  simplex_.push_back(a);
  std::vector<Vec<D>> basis;
  const double* p0 = point(a);
  std::vector<Vec<D>> res(n_);
  for (int i = 0; i < n_; ++i)
    for (int c = 0; c < D; ++c) res[i][c] = point(i)[c] - p0[c];
  for (int dim = 0; dim < D; ++dim) {
    int best = -1;
    double bestd2 = 0.0;
    for (int i = 0; i < n_; ++i) {
      const double d2 = dot<D>(res[i].data(), res[i].data());
      if (d2 > bestd2) {
        bestd2 = d2;
        best = i;
      }
    }
    if (best < 0) break;
    // Exact residual of the candidate: two Gram-Schmidt passes from scratch.
    Vec<D> r;
    for (int c = 0; c < D; ++c) r[c] = point(best)[c] - p0[c];
    for (int pass = 0; pass < 2; ++pass)
      for (const Vec<D>& e : basis) {
        const double t = dot<D>(r.data(), e.data());
        for (int c = 0; c < D; ++c) r[c] -= t * e[c];
      }
    const double bestd = std::sqrt(dot<D>(r.data(), r.data()));
    // Flat at the tolerance: every point is within tol of the current affine
    // hull, which is then the input's affine hull.
    if (!(bestd > tol_)) break;
    for (int c = 0; c < D; ++c) r[c] /= bestd;
    basis.push_back(r);
    simplex_.push_back(best);
    for (int i = 0; i < n_; ++i) {
      const double t = dot<D>(res[i].data(), r.data());
      for (int c = 0; c < D; ++c) res[i][c] -= t * r[c];
    }
  }
  const int rank = static_cast<int>(basis.size());
  if (rank < D) {
    // A unit vector orthogonal to the affine hull: complete the basis with the
    // coordinate axis that keeps the largest residual.
    double bestn = -1.0;
    for (int ax = 0; ax < D; ++ax) {
      Vec<D> e{};
      e[ax] = 1.0;
      for (int pass = 0; pass < 2; ++pass)
        for (const Vec<D>& bvec : basis) {
          const double t = dot<D>(e.data(), bvec.data());
          for (int c = 0; c < D; ++c) e[c] -= t * bvec[c];
        }
      const double nn = std::sqrt(dot<D>(e.data(), e.data()));
      if (nn > bestn) {
        bestn = nn;
        for (int c = 0; c < D; ++c) flat_normal_[c] = e[c] / nn;
      }
    }
    return rank;
  }
  // Interior point: the simplex centroid.
  center_.fill(0.0);
  for (int v : simplex_)
    for (int c = 0; c < D; ++c) center_[c] += point(v)[c] / (D + 1);
  for (int v : simplex_) state_[v] = PointState::kVertex;
  // Facet i omits simplex vertex i; its neighbour across the ridge opposite
  // simplex vertex j is facet j.
  std::array<int, D + 1> slot;
  for (int i = 0; i <= D; ++i) slot[i] = alloc_facet();
  margin_ = std::numeric_limits<double>::infinity();
  for (int i = 0; i <= D; ++i) {
    Facet& F = facets_[slot[i]];
    int w = 0;
    for (int j = 0; j <= D; ++j) {
      if (j == i) continue;
      F.v[w] = simplex_[j];
      F.nb[w] = slot[j];
      ++w;
    }
    if (orient_and_check(F.v, -1, &F.n, &F.b) != 0) {
      // Cannot happen for a simplex whose heights all exceed tol; treat the
      // input as flat rather than build on a broken simplex.
      facets_.clear();
      free_.clear();
      for (int v : simplex_) state_[v] = PointState::kPending;
      flat_normal_ = basis.back();
      return D - 1;
    }
    F.alive = true;
    F.uid = ++uid_counter_;
    margin_ = std::fmin(margin_, -distance(F, center_.data()));
  }
  alive_count_ = D + 1;
  created_total_ = D + 1;
  inserted_total_ = D + 1;
  created_.assign(slot.begin(), slot.end());
  removed_.clear();
  // Initial partition: each point goes to the facet it is furthest beyond.
  for (int p = 0; p < n_; ++p) {
    if (state_[p] != PointState::kPending) continue;
    int bestf = -1;
    double bestd = tol_;
    for (int i = 0; i <= D; ++i) {
      const double d = distance(slot[i], p);
      if (d > bestd) {
        bestd = d;
        bestf = slot[i];
      }
    }
    if (bestf >= 0) {
      add_to_conflict(bestf, p, bestd);
      pending_.push_back(p);
    } else {
      state_[p] = PointState::kInside;
    }
  }
  return D;
}

template <int D>
int Quickhull<D>::furthest_above(int f, double* dist) {
  const Facet& F = facets_[f];
  int best = -1;
  double bestd = tol_;
  std::size_t w = 0;
  for (std::size_t r = 0; r < pending_.size(); ++r) {
    const int p = pending_[r];
    if (state_[p] != PointState::kPending) continue;
    pending_[w++] = p;
    const double d = distance(F, point(p));
    if (d > bestd) {
      bestd = d;
      best = p;
    }
  }
  pending_.resize(w);
  if (best < 0) {
    // Before f is final, the points marked inside are checked too: step 5
    // of insert() only tests a point against the new facets, so after an
    // insertion at a threshold above tol (or a merge) it can mark inside a
    // point that lies beyond a surviving facet by up to that threshold.
    // Such a point is pending again.  (Vertices and dropped points cannot be
    // expanded to; the drivers' certificate, excess(), covers them.)
    for (int p = 0; p < n_; ++p) {
      if (state_[p] != PointState::kInside) continue;
      const double d = distance(F, point(p));
      if (d > bestd) {
        bestd = d;
        best = p;
      }
    }
    if (best >= 0) {
      state_[best] = PointState::kPending;
      owner_[best] = -1;
      pending_.push_back(best);
    }
  }
  *dist = bestd;
  return best;
}

template <int D>
double Quickhull<D>::excess(int f) const {
  const Facet& F = facets_[f];
  double e = -std::numeric_limits<double>::infinity();
  for (int p = 0; p < n_; ++p) e = std::fmax(e, distance(F, point(p)));
  return e;
}

template <int D>
bool Quickhull<D>::insert(int q, int seed) {
  // Visibility threshold schedule (see the header).  Rounding makes facets
  // that are exactly coplanar with q look visible or not at random; the
  // structure they form is then either a sliver cone facet or an
  // inconsistent horizon.  Exact arithmetic would put them at distance 0, so
  // the first remedy is a stricter threshold (raised past the offending
  // facet's distance, or x8), up to apex_tol; the second a looser one
  // (0, -tol: coplanar facets are replaced too).  Each accepted threshold t
  // moves the surface by at most |t|.
  const double seed_dist = distance(seed, q);
  double thr = tol_;
  for (int attempt = 0; attempt < kMaxStrict; ++attempt) {
    double raise_to = 0.0;
    const InsertCode code = try_insert(q, seed, thr, &raise_to);
    if (code == InsertCode::kOk) {
      if (attempt > 0) ++repairs_;
      accepted_thr_ = std::fmax(accepted_thr_, thr);
      return true;
    }
    if (capacity_exceeded_ || code == InsertCode::kDegenerate) break;
    // A fold over a facet q is beyond: a stricter threshold cannot make that
    // facet visible, a looser one (below) can.
    if (code == InsertCode::kReflex) break;
    thr = (code == InsertCode::kSliver) ? std::fmax(2.0 * thr, raise_to * (1.0 + 1e-6))
                                        : 8.0 * thr;
    if (thr > apex_tol_ || thr >= seed_dist) break;
  }
  if (!capacity_exceeded_) {
    for (double loose : {0.0, -tol_}) {
      double raise_to = 0.0;
      if (try_insert(q, seed, loose, &raise_to) == InsertCode::kOk) {
        ++repairs_;
        return true;
      }
      if (capacity_exceeded_) break;
    }
  }
  // Drop q: it stays outside the hull by more than tol (flagged upstream).
  ++skipped_;
  if (owner_[q] >= 0) remove_from_conflict(owner_[q], q);
  state_[q] = PointState::kDropped;
  created_.clear();
  removed_.clear();
  return false;
}

template <int D>
typename Quickhull<D>::InsertCode Quickhull<D>::try_insert(int q, int seed, double threshold,
                                                           double* raise_to) {
  const double* p = point(q);
  // 1. Visible region: BFS over neighbours from the seed facet.
  ++stamp_;
  stack_.clear();
  visible_list_.clear();
  facets_[seed].tested = stamp_;
  facets_[seed].visible = stamp_;
  stack_.push_back(seed);
  while (!stack_.empty()) {
    const int f = stack_.back();
    stack_.pop_back();
    visible_list_.push_back(f);
    for (int i = 0; i < D; ++i) {
      const int g = facets_[f].nb[i];
      Facet& G = facets_[g];
      if (G.tested == stamp_) continue;
      G.tested = stamp_;
      if (distance(G, p) > threshold) {
        G.visible = stamp_;
        stack_.push_back(g);
      }
    }
  }
  // 2. Horizon ridges and tentative new facets (cone from q over them).
  // If q lies within apex_tol of the affine hull of a horizon ridge R of a
  // visible facet F, it is also within apex_tol of F's hyperplane: F was
  // marked visible by rounding noise (typically q is exactly coplanar with F:
  // the wrenches of contacts on one planar patch share directions, so such
  // coplanarities are structural).  The cone facet would be a sliver with a
  // meaningless normal; the caller retries with a threshold above F's
  // distance, which treats F (and everything as close) as coplanar.
  tentative_.clear();
  for (int f : visible_list_) {
    const Facet& F = facets_[f];
    for (int i = 0; i < D; ++i) {
      const int g = F.nb[i];
      if (facets_[g].visible == stamp_) continue;
      NewFacet nf;
      nf.v = F.v;
      nf.v[i] = q;
      nf.apex_slot = i;
      nf.old_facet = f;
      nf.nb.fill(-1);
      nf.nb[i] = g;
      int code = orient_and_check(nf.v, i, &nf.n, &nf.b);
      const Facet& G = facets_[g];
      const double allow = std::fmax(threshold, tol_);
      if (code == 3) {
        // No usable normal: the cone facet's vertices lie in a (D-2)-flat to
        // far below rounding (a thin ridge, typically four rounded
        // cocircular rim points, with q aligned to it).  If q is within the
        // threshold of H(g) the facet is coplanar with g and takes g's
        // hyperplane (a merge, as below); otherwise it keeps its unrefined
        // normal and faces the convexity check below like any other.
        if (distance(G, p) >= -allow) {
          nf.n = G.n;
          nf.b = G.b;
          ++merged_total_;
          GQ_DBG("insert %d thr %g: degenerate cone facet merged\n", q, threshold);
          code = 0;
        } else {
          GQ_DBG("insert %d thr %g: degenerate cone facet kept\n", q, threshold);
          code = 0;
        }
      }
      if (code == 2) {
        ++hidden_total_;
        *raise_to = distance(F, p);
        GQ_DBG("insert %d thr %g: sliver over facet at %g\n", q, threshold, *raise_to);
        return InsertCode::kSliver;
      }
      if (code != 0) {
        GQ_DBG("insert %d thr %g: degenerate new facet\n", q, threshold);
        return InsertCode::kDegenerate;
      }
      // Local convexity across the horizon ridge: the vertex of g opposite
      // the ridge must not lie beyond the new facet by more than the
      // threshold (tol at least).  In exact arithmetic this only fails when
      // q is beyond g (by at most the threshold) and close to aff(R): the new
      // facet then tilts by ~dist(q, H(g)) / dist(q, aff R) and folds the
      // surface over g, by far more than the threshold (see the header).
      int opp = -1;
      for (int s = 0; s < D; ++s)
        if (G.nb[s] == f) opp = G.v[s];
      if (opp < 0) return InsertCode::kTopology;
      const double reflex = distance(nf.n, nf.b, point(opp));
      if (reflex > allow) {
        const double dq = distance(G, p);
        GQ_DBG("insert %d thr %g: reflex %g over facet at %g\n", q, threshold, reflex, dq);
        if (!(dq >= -allow)) return InsertCode::kReflex;
        // Every vertex of the new facet is within the threshold of H(g) (the
        // ridge's are g's own, q is within it): the two are coplanar at the
        // threshold, so the new facet takes g's hyperplane (a merge).
        nf.n = G.n;
        nf.b = G.b;
        ++merged_total_;
      }
      tentative_.push_back(nf);
    }
  }
  const int H = static_cast<int>(tentative_.size());
  if (H < D) {  // a closed horizon has at least D ridges
    GQ_DBG("insert %d thr %g: horizon of %d ridges\n", q, threshold, H);
    return InsertCode::kTopology;
  }
  // 3. Link the new facets to each other.  The ridge of a new facet opposite
  // its vertex v[j] (j != apex) contains q and the (D-2)-set K = v \ {v[j],
  // q}; the other new facet through K U {q} is its neighbour.  Each K must
  // occur exactly twice (horizon is a closed pseudomanifold), checked here
  // with an open-addressing hash table on the sorted K.
  constexpr int KL = (D > 2 ? D - 2 : 1);
  keys_.clear();
  std::size_t tsize = 16;
  while (tsize < static_cast<std::size_t>(4 * H * (D - 1))) tsize <<= 1;
  table_.assign(tsize, -1);
  int matched = 0;
  for (int t = 0; t < H; ++t) {
    const NewFacet& nf = tentative_[t];
    // The D-1 ridge vertices sorted once; each K is this list minus one.
    int sv[D], ss[D];
    int w = 0;
    for (int c = 0; c < D; ++c) {
      if (c == nf.apex_slot) continue;
      int e = w++;
      for (; e > 0 && sv[e - 1] > nf.v[c]; --e) {
        sv[e] = sv[e - 1];
        ss[e] = ss[e - 1];
      }
      sv[e] = nf.v[c];
      ss[e] = c;
    }
    for (int r = 0; r < D - 1; ++r) {
      const int j = ss[r];
      RidgeKey rk;
      rk.k.fill(-1);
      int kw = 0;
      for (int c = 0; c < D - 1; ++c)
        if (c != r) rk.k[kw++] = sv[c];
      rk.facet = t;
      rk.slot = j;
      rk.matched = false;
      std::uint64_t h = 1469598103934665603ull;  // FNV-1a over the indices
      for (int c = 0; c < KL; ++c) {
        h ^= static_cast<std::uint64_t>(static_cast<std::uint32_t>(rk.k[c]));
        h *= 1099511628211ull;
      }
      std::size_t pos = static_cast<std::size_t>(h ^ (h >> 29)) & (tsize - 1);
      while (true) {
        const int e = table_[pos];
        if (e < 0) {
          table_[pos] = static_cast<int>(keys_.size());
          keys_.push_back(rk);
          break;
        }
        RidgeKey& other = keys_[e];
        if (other.k == rk.k) {
          if (other.matched) {  // K on more than two ridges
            GQ_DBG("insert %d thr %g: (d-3)-face on > 2 ridges\n", q, threshold);
            return InsertCode::kTopology;
          }
          other.matched = true;
          tentative_[t].nb[j] = other.facet;
          tentative_[other.facet].nb[other.slot] = t;
          ++matched;
          break;
        }
        pos = (pos + 1) & (tsize - 1);
      }
    }
  }
  if (2 * matched != H * (D - 1)) {  // some K on a single ridge
    GQ_DBG("insert %d thr %g: open horizon (%d of %d matched)\n", q, threshold, 2 * matched, H * (D - 1));
    return InsertCode::kTopology;
  }
  if (alive_count_ - static_cast<std::int64_t>(visible_list_.size()) + H > max_facets_) {
    capacity_exceeded_ = true;
    return InsertCode::kCapacity;
  }

  // 4. Commit.  New slots are allocated before the visible facets are freed,
  // so the callers can still read the removed facets (last_removed()).
  created_.clear();
  for (int t = 0; t < H; ++t) created_.push_back(alloc_facet());
  for (int t = 0; t < H; ++t) {
    const NewFacet& nf = tentative_[t];
    Facet& F = facets_[created_[t]];
    F.v = nf.v;
    F.n = nf.n;
    F.b = nf.b;
    for (int j = 0; j < D; ++j) F.nb[j] = (j == nf.apex_slot) ? nf.nb[j] : created_[nf.nb[j]];
    F.out_head = -1;
    F.out_count = 0;
    F.furthest = -1;
    F.furthest_dist = 0.0;
    F.uid = ++uid_counter_;
    F.tested = 0;
    F.visible = 0;
    F.alive = true;
    // Re-point the surviving neighbour across the horizon ridge.
    Facet& G = facets_[nf.nb[nf.apex_slot]];
    for (int s = 0; s < D; ++s)
      if (G.nb[s] == nf.old_facet) {
        G.nb[s] = created_[t];
        break;
      }
  }
  removed_ = visible_list_;
  for (int f : removed_) facets_[f].alive = false;
  alive_count_ += H - static_cast<std::int64_t>(removed_.size());
  created_total_ += H;
  ++inserted_total_;
  // 5. Redistribute the conflict lists of the removed facets.  A point goes
  // to the new facet it is furthest beyond (Qhull's choice, which makes each
  // list's furthest point a good expansion candidate for the complete hull),
  // or, with first_found_, to the first one it is beyond: the partial hull
  // only needs to know which points may still be outside, because it scans
  // every pending point for the facet it expands.
  const int q_owner = owner_[q];
  state_[q] = PointState::kVertex;
  owner_[q] = -1;
  for (int f : removed_) {
    Facet& F = facets_[f];
    int c = F.out_head;
    F.out_head = -1;
    F.out_count = 0;
    F.furthest = -1;
    while (c >= 0) {
      const int nxt = next_[c];
      if (c != q && state_[c] == PointState::kPending) {
        const double* pc = point(c);
        int bestf = -1;
        double bestd = tol_;
        for (int nf : created_) {
          const double d = distance(facets_[nf], pc);
          if (d > bestd) {
            bestd = d;
            bestf = nf;
            if (first_found_) break;
          }
        }
        if (bestf >= 0) {
          add_to_conflict(bestf, c, bestd);
        } else {
          state_[c] = PointState::kInside;
          owner_[c] = -1;
        }
      }
      c = nxt;
    }
  }
  // q came from a facet that was not visible (only when the tolerance-level
  // visible region missed it): unlink it there.
  if (q_owner >= 0 && facets_[q_owner].alive) {
    owner_[q] = q_owner;
    remove_from_conflict(q_owner, q);
  }
  for (int f : removed_) free_.push_back(f);
  return InsertCode::kOk;
}

}  // namespace gqref
