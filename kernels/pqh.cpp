// Drivers of the partial-hull algorithms (seed 000 Algorithms 1 and 2), the
// complete-hull baseline and the Eqs. 8-9 brute force, on top of
// quickhull.hpp, plus the dimension dispatch.  See pqh.hpp for the contract.
#include "pqh.hpp"

#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <queue>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "min_norm_point.hpp"
#include "quickhull.hpp"

namespace gqref {
namespace {

using Clock = std::chrono::steady_clock;
constexpr double kEps = std::numeric_limits<double>::epsilon();
constexpr double kInf = std::numeric_limits<double>::infinity();

double elapsed(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// S = max_i |p_i| and tol (see pqh.hpp).
void data_scale(const double* pts, int n, int d, double* scale, double* tol) {
  double s2 = 0.0;
  for (long i = 0; i < n; ++i) {
    double nn = 0.0;
    for (int c = 0; c < d; ++c) nn += pts[i * d + c] * pts[i * d + c];
    s2 = std::fmax(s2, nn);
  }
  *scale = std::sqrt(s2);
  *tol = kDistUlpsPerDim * d * kEps * *scale;
}

int wolfe_max_iter(int n) { return 50 * n + 500; }

// Lazy min-heap entry: stale when the slot died or was recycled (uid).
struct HeapEntry {
  double key;
  std::uint32_t uid;
  int slot;
  bool operator>(const HeapEntry& o) const { return key > o.key; }
};
using MinHeap = std::priority_queue<HeapEntry, std::vector<HeapEntry>, std::greater<HeapEntry>>;

template <int D>
int pop_alive(MinHeap* heap, const Quickhull<D>& hull) {
  while (!heap->empty()) {
    const HeapEntry e = heap->top();
    const auto& F = hull.facets()[e.slot];
    if (F.alive && F.uid == e.uid) return e.slot;  // left on the heap: still valid
    heap->pop();
  }
  return -1;
}

template <int D>
void fill_stats(const Quickhull<D>& hull, Result* r) {
  r->points_processed = hull.points_inserted();
  r->hyperplanes = hull.facets_created();
  r->facets = hull.alive_facets();
  r->repairs = hull.repairs();
  r->skipped = hull.skipped();
  r->hidden = hull.hidden() + hull.merged();
  if (hull.skipped() > 0) r->status |= kDegenerate;
  if (hull.capacity_exceeded()) r->status |= kCapacity;
}

// The origin is not strictly inside W (certified by a final facet with
// b <= tol, or by flatness): Q = -dist(0, W) from Wolfe's algorithm, snapped
// to 0 when the distance is within tol.  `fallback_dir` is used when Q = 0.
template <int D>
void not_force_closure(const double* pts, int n, const double* fallback_dir, Result* r) {
  const MinNorm<D> mn = min_norm_point<D>(pts, n, r->tolerance, r->tolerance, wolfe_max_iter(n));
  r->distance_iterations = mn.iterations;
  r->force_closure = false;
  r->status |= kNotForceClosure;
  r->status |= mn.converged ? kConverged : kMaxIterations;
  r->direction.assign(D, 0.0);
  if (mn.inside || mn.norm <= r->tolerance) {
    r->value = 0.0;
    if (fallback_dir != nullptr)
      for (int i = 0; i < D; ++i) r->direction[i] = fallback_dir[i];
  } else {
    r->value = -mn.norm;
    for (int i = 0; i < D; ++i) r->direction[i] = -mn.x[i] / mn.norm;
  }
}

template <int D>
void degenerate(const double* pts, int n, const Quickhull<D>& hull, Result* r) {
  r->status |= kDegenerate;
  r->points_processed = static_cast<std::int64_t>(hull.simplex().size());
  r->hyperplanes = 0;
  not_force_closure<D>(pts, n, hull.flat_normal().data(), r);
}

// Complete QuickHull: expand facets with non-empty conflict lists in FIFO
// order (as Qhull's facet list does) until every list is empty.
template <int D>
void run_full(Quickhull<D>* hull, Result* r) {
  std::vector<int> queue(hull->last_created().begin(), hull->last_created().end());
  for (std::size_t head = 0; head < queue.size(); ++head) {
    const int f = queue[head];
    const auto& F = hull->facets()[f];
    if (!F.alive || F.out_count == 0) continue;
    const int q = F.furthest;
    hull->insert(q, f);
    ++r->iterations;
    if (hull->capacity_exceeded()) break;
    for (int nf : hull->last_created())
      if (hull->facets()[nf].out_count > 0) queue.push_back(nf);
    if (hull->facets()[f].alive && hull->facets()[f].out_count > 0) queue.push_back(f);
  }
}

template <int D>
int min_offset_facet(const Quickhull<D>& hull) {
  int best = -1;
  double bb = kInf;
  const auto& fs = hull.facets();
  for (int f = 0; f < static_cast<int>(fs.size()); ++f)
    if (fs[f].alive && fs[f].b < bb) {
      bb = fs[f].b;
      best = f;
    }
  return best;
}

// The certificate of a final facet f (see quickhull.hpp, "Certification"):
// every input point, vertices of the surface included, lies within the
// largest accepted visibility threshold of H(f).  Then h_W(n_f) <= b_f +
// threshold, and with b_f the least offset of a closed surface around the
// origin whose vertices are in W, b_f <= Q <= b_f + threshold.
template <int D>
bool certified(const Quickhull<D>& hull, int f) {
  return hull.excess(f) <= hull.accepted_threshold();
}

// Final facet f: Q = b_f if b_f > tol (Lemma 2: the nearest facet of W), else
// the origin is not strictly inside.  If f fails its certificate (a surface
// that rounding folded, or a dropped point beyond it) the value is only the
// lower bound b_f: DEGENERATE, never CONVERGED.
template <int D>
void finish_gws(const double* pts, int n, const Quickhull<D>& hull, int f, Result* r) {
  const auto& F = hull.facets()[f];
  const bool ok = certified<D>(hull, f);
  if (F.b > r->tolerance) {
    r->value = F.b;
    r->force_closure = true;
    r->status |= ok ? kConverged : kDegenerate;
    r->direction.assign(F.n.begin(), F.n.end());
  } else {
    not_force_closure<D>(pts, n, F.n.data(), r);
    if (!ok) r->status = (r->status & ~kConverged) | kDegenerate;
  }
}

// PQHGWS, Algorithm 1.  Every iteration takes the facet of least offset
// b = o(H(F), 0).  If nothing lies beyond it, it is a facet of the complete
// hull: with b > tol it is the nearest facet (Q = b; every other facet of the
// current hull is farther and the current hull is inside W), with b <= tol
// its hyperplane certifies that the origin is not strictly inside W.
// Otherwise the facet is expanded towards its furthest outside point.
//
// Deviation from the paper's line 10 (explained): before force closure is
// established the paper expands argmax{o(F,0) | o(F,0) < 0} using the facet
// offset of Definition 8, which needs a point-to-simplex distance per facet;
// we expand the facet of least hyperplane offset (most negative b, Algorithm
// 2's lines 11-15, "accelerates the process of including the origin").  Both
// are heuristics for which facet to grow; the certificate above is what makes
// the result exact.  And where the paper returns that facet's offset for a
// non-force-closure grasp, we return the exact distance (Wolfe), because the
// nearest point may lie on a lower-dimensional face (see min_norm_point.hpp).
template <int D>
Result gws_impl(const double* pts, int n, bool partial) {
  const auto t0 = Clock::now();
  Result r;
  data_scale(pts, n, D, &r.scale, &r.tolerance);
  Quickhull<D> hull(pts, n, r.tolerance, kApexRel * r.scale, kMaxFacets);
  r.rank = hull.build_simplex();
  if (r.rank < D) {
    degenerate<D>(pts, n, hull, &r);
    r.seconds = elapsed(t0);
    return r;
  }
  int final_facet = -1;
  if (partial) {
    hull.set_first_found(true);
    MinHeap heap;
    for (int f : hull.last_created()) heap.push({hull.facets()[f].b, hull.facets()[f].uid, f});
    while (true) {
      const int f = pop_alive(&heap, hull);
      double dq;
      const int q = hull.furthest_above(f, &dq);
      if (q < 0) {
        final_facet = f;
        break;
      }
      hull.insert(q, f);
      ++r.iterations;
      if (hull.capacity_exceeded()) break;
      for (int nf : hull.last_created())
        heap.push({hull.facets()[nf].b, hull.facets()[nf].uid, nf});
    }
  } else {
    run_full<D>(&hull, &r);
    if (!hull.capacity_exceeded()) final_facet = min_offset_facet<D>(hull);
  }
  fill_stats<D>(hull, &r);
  if (final_facet >= 0) {
    finish_gws<D>(pts, n, hull, final_facet, &r);
  } else {
    // Capacity exceeded: the distance is still exact if the origin is
    // outside; otherwise return the current hull's inradius (a lower bound).
    const int f = min_offset_facet<D>(hull);
    Result tmp = r;
    not_force_closure<D>(pts, n, hull.facets()[f].n.data(), &tmp);
    if (tmp.value < 0.0) {
      r = tmp;
    } else {
      r.value = std::fmax(hull.facets()[f].b, 0.0);
      r.force_closure = r.value > r.tolerance;
      if (!r.force_closure) r.status |= kNotForceClosure;
      r.direction.assign(hull.facets()[f].n.begin(), hull.facets()[f].n.end());
      r.distance_iterations = tmp.distance_iterations;
    }
  }
  r.seconds = elapsed(t0);
  return r;
}

// OWS side data per facet slot: a linked list of the OWS vertices whose ray
// from the origin leaves the current hull through the facet, and the least
// inflation factor r_min(F) among them (Algorithm 2, lines 16-25).
struct OwsLists {
  std::vector<int> head;     // per facet slot
  std::vector<double> rmin;  // per facet slot
  std::vector<int> next;     // per OWS vertex

  void grow(int slots) {
    if (static_cast<int>(head.size()) < slots) {
      head.resize(slots, -1);
      rmin.resize(slots, kInf);
    }
  }
};

// Inflation factor of Eq. 8: r_ij = o(H_j, 0) / (v_i . n_j), for v_i.n_j > 0.
template <int D>
inline double inflation(const typename Quickhull<D>::Facet& F, const double* v) {
  const double vn = dot<D>(v, F.n.data());
  return vn > 0.0 ? F.b / vn : kInf;
}

template <int D>
void assign_ows(const Quickhull<D>& hull, const double* ows, int i, const std::vector<int>& cand,
                OwsLists* L) {
  const double* v = ows + static_cast<long>(i) * D;
  int best = -1;
  double br = kInf;
  auto scan = [&](int f) {
    const double rr = inflation<D>(hull.facets()[f], v);
    if (rr < br) {
      br = rr;
      best = f;
    }
  };
  for (int f : cand) scan(f);
  if (best < 0) {
    // Rounding left the ray without an exit among the new facets (or the
    // candidates are "all facets" and v = 0): search every live facet.
    const auto& fs = hull.facets();
    for (int f = 0; f < static_cast<int>(fs.size()); ++f)
      if (fs[f].alive) scan(f);
  }
  if (best < 0) return;  // v = 0: never limits the inflation
  L->next[i] = L->head[best];
  L->head[best] = i;
  L->rmin[best] = std::fmin(L->rmin[best], br);
}

template <int D>
Result ows_impl(const double* pts, int n, const double* ows, int m, bool brute) {
  const auto t0 = Clock::now();
  Result r;
  data_scale(pts, n, D, &r.scale, &r.tolerance);
  Quickhull<D> hull(pts, n, r.tolerance, kApexRel * r.scale, kMaxFacets);
  r.rank = hull.build_simplex();
  if (r.rank < D) {  // W is flat: the origin cannot be strictly inside
    degenerate<D>(pts, n, hull, &r);
    r.seconds = elapsed(t0);
    return r;
  }
  auto undefined = [&](int f) {  // Q_OWS undefined: report the GWS value
    fill_stats<D>(hull, &r);
    not_force_closure<D>(pts, n, hull.facets()[f].n.data(), &r);
    r.seconds = elapsed(t0);
    return r;
  };
  r.direction.assign(D, 0.0);
  if (brute) {
    // Eqs. 8-9: Q = min_j o_j / max_i (v_i . n_j) over facets with max > 0.
    run_full<D>(&hull, &r);
    const int f0 = min_offset_facet<D>(hull);
    if (hull.facets()[f0].b <= r.tolerance) return undefined(f0);
    double q = kInf;
    const auto& fs = hull.facets();
    for (int f = 0; f < static_cast<int>(fs.size()); ++f) {
      if (!fs[f].alive) continue;
      double h = -kInf;
      for (int i = 0; i < m; ++i) h = std::fmax(h, dot<D>(ows + static_cast<long>(i) * D, fs[f].n.data()));
      if (h > 0.0 && fs[f].b / h < q) {
        q = fs[f].b / h;
        r.direction.assign(fs[f].n.begin(), fs[f].n.end());
      }
    }
    fill_stats<D>(hull, &r);
    r.value = q;
    r.force_closure = true;
    r.status |= kConverged;
    if (hull.capacity_exceeded()) r.status &= ~kConverged;
    r.seconds = elapsed(t0);
    return r;
  }
  // PQHOWS, Algorithm 2.  Phase 1 (lines 3-15): grow towards the origin by
  // expanding the facet of least offset until every offset exceeds tol.
  hull.set_first_found(true);
  MinHeap heap;
  for (int f : hull.last_created()) heap.push({hull.facets()[f].b, hull.facets()[f].uid, f});
  while (true) {
    const int f = pop_alive(&heap, hull);
    if (hull.facets()[f].b > r.tolerance) break;  // origin strictly inside
    double dq;
    const int q = hull.furthest_above(f, &dq);
    if (q < 0) return undefined(f);  // line 13: not force closure
    hull.insert(q, f);
    ++r.iterations;
    if (hull.capacity_exceeded()) return undefined(min_offset_facet<D>(hull));
    for (int nf : hull.last_created()) heap.push({hull.facets()[nf].b, hull.facets()[nf].uid, nf});
  }
  // Phase 2 (lines 16-19): associate every OWS vertex with the facet its ray
  // leaves through (least positive r_ij, Lemma 4).
  OwsLists L;
  L.next.assign(m, -1);
  L.grow(hull.num_slots());
  std::vector<int> all;
  for (int f = 0; f < hull.num_slots(); ++f)
    if (hull.facets()[f].alive) all.push_back(f);
  for (int i = 0; i < m; ++i) assign_ows<D>(hull, ows, i, all, &L);
  MinHeap rheap;
  for (int f : all)
    if (L.rmin[f] < kInf) rheap.push({L.rmin[f], hull.facets()[f].uid, f});
  // Phase 3 (lines 20-27): expand the facet of least r_min until it is final.
  // A final facet is a facet of W, so its ray factor is exact, and every other
  // ray leaves W no earlier than it leaves the current hull (Lemma 3).
  double q_ows = kInf;
  bool ows_certified = true;
  while (true) {
    const int f = pop_alive(&rheap, hull);
    if (f < 0) break;  // no OWS vertex limits the inflation
    double dq;
    const int q = hull.furthest_above(f, &dq);
    if (q < 0) {
      q_ows = L.rmin[f];
      r.direction.assign(hull.facets()[f].n.begin(), hull.facets()[f].n.end());
      ows_certified = certified<D>(hull, f);
      break;
    }
    const bool ok = hull.insert(q, f);
    ++r.iterations;
    if (hull.capacity_exceeded()) break;
    if (!ok) continue;
    L.grow(hull.num_slots());
    for (int nf : hull.last_created()) {
      L.head[nf] = -1;
      L.rmin[nf] = kInf;
    }
    // The rays of the removed facets now leave through the new cone facets
    // (line 24): the new hull differs from the old only there.
    for (int g : hull.last_removed()) {
      int i = L.head[g];
      L.head[g] = -1;
      L.rmin[g] = kInf;
      while (i >= 0) {
        const int nxt = L.next[i];
        assign_ows<D>(hull, ows, i, hull.last_created(), &L);
        i = nxt;
      }
    }
    for (int nf : hull.last_created())
      if (L.rmin[nf] < kInf) rheap.push({L.rmin[nf], hull.facets()[nf].uid, nf});
  }
  fill_stats<D>(hull, &r);
  r.value = q_ows;
  r.force_closure = true;
  if (!ows_certified) r.status |= kDegenerate;
  else if (!hull.capacity_exceeded()) r.status |= kConverged;
  r.seconds = elapsed(t0);
  return r;
}

template <int D>
HullExport full_hull_impl(const double* pts, int n) {
  const auto t0 = Clock::now();
  HullExport out;
  out.d = D;
  Result& r = out.result;
  data_scale(pts, n, D, &r.scale, &r.tolerance);
  Quickhull<D> hull(pts, n, r.tolerance, kApexRel * r.scale, kMaxFacets);
  r.rank = hull.build_simplex();
  if (r.rank < D) {
    degenerate<D>(pts, n, hull, &r);
    r.seconds = elapsed(t0);
    return out;
  }
  run_full<D>(&hull, &r);
  fill_stats<D>(hull, &r);
  finish_gws<D>(pts, n, hull, min_offset_facet<D>(hull), &r);
  for (const auto& F : hull.facets()) {
    if (!F.alive) continue;
    out.normals.insert(out.normals.end(), F.n.begin(), F.n.end());
    out.offsets.push_back(F.b);
    out.vertices.insert(out.vertices.end(), F.v.begin(), F.v.end());
  }
  r.seconds = elapsed(t0);
  return out;
}

template <int D>
MinNormOut min_norm_impl(const double* pts, int n) {
  double scale, tol;
  data_scale(pts, n, D, &scale, &tol);
  const MinNorm<D> mn = min_norm_point<D>(pts, n, tol, tol, wolfe_max_iter(n));
  MinNormOut o;
  o.x.assign(mn.x.begin(), mn.x.end());
  o.norm = mn.norm;
  o.lower = mn.lower;
  o.iterations = mn.iterations;
  o.inside = mn.inside;
  o.converged = mn.converged;
  o.stalled = mn.stalled;
  o.corral.assign(mn.corral.begin(), mn.corral.begin() + mn.corral_size);
  o.weights.assign(mn.weights.begin(), mn.weights.begin() + mn.corral_size);
  return o;
}

// d = 1: the hull is the interval [lo, hi]; closed forms of the same rules.
MinNormOut min_norm_line(const double* x, int n) {
  double scale, tol;
  data_scale(x, n, 1, &scale, &tol);
  int lo = 0, hi = 0;
  for (int i = 1; i < n; ++i) {
    if (x[i] < x[lo]) lo = i;
    if (x[i] > x[hi]) hi = i;
  }
  MinNormOut o;
  const int s = x[lo] > 0.0 ? lo : (x[hi] < 0.0 ? hi : -1);
  o.x.assign(1, s >= 0 ? x[s] : 0.0);
  o.norm = o.lower = std::fabs(o.x[0]);
  o.inside = o.norm <= tol;
  o.converged = true;
  if (s >= 0) {
    o.corral = {s};
    o.weights = {1.0};
  } else {  // 0 = w x_lo + (1 - w) x_hi
    const double span = x[hi] - x[lo];
    const double w = span > 0.0 ? x[hi] / span : 1.0;
    o.corral = {lo, hi};
    o.weights = {w, 1.0 - w};
  }
  return o;
}

Result line_quality(const double* x, int n, const double* ows, int m, bool want_ows) {
  const auto t0 = Clock::now();
  Result r;
  data_scale(x, n, 1, &r.scale, &r.tolerance);
  const double tol = r.tolerance;
  double lo = kInf, hi = -kInf;
  for (int i = 0; i < n; ++i) {
    lo = std::fmin(lo, x[i]);
    hi = std::fmax(hi, x[i]);
  }
  r.direction.assign(1, 0.0);
  r.rank = (hi - lo > tol) ? 1 : 0;
  r.points_processed = r.rank + 1;
  r.hyperplanes = r.rank ? 2 : 0;
  r.facets = r.hyperplanes;
  if (r.rank == 0) r.status |= kDegenerate;
  if (r.rank == 1 && lo < -tol && hi > tol) {
    r.force_closure = true;
    r.status |= kConverged;
    if (!want_ows) {
      r.value = std::fmin(-lo, hi);
      r.direction[0] = (hi <= -lo) ? 1.0 : -1.0;
    } else {
      double q = kInf;
      for (int i = 0; i < m; ++i) {
        if (ows[i] > 0.0 && hi / ows[i] < q) { q = hi / ows[i]; r.direction[0] = 1.0; }
        if (ows[i] < 0.0 && lo / ows[i] < q) { q = lo / ows[i]; r.direction[0] = -1.0; }
      }
      r.value = q;
    }
  } else {
    const double dist = lo > 0.0 ? lo : (hi < 0.0 ? -hi : 0.0);
    r.status |= kNotForceClosure | kConverged;
    r.value = dist > tol ? -dist : 0.0;
    r.direction[0] = lo > 0.0 ? -1.0 : 1.0;
  }
  r.seconds = elapsed(t0);
  return r;
}

void check_args(int n, int d) {
  if (n < 1) throw std::invalid_argument("need at least one point");
  if (d < 1 || d > kMaxDim)
    throw std::invalid_argument("dimension must be in [1, " + std::to_string(kMaxDim) +
                                "], got " + std::to_string(d));
}

// Runs f(std::integral_constant<int, D>{}) for the runtime dimension d in
// [2, kMaxDim]: every algorithm is a template on D (fixed-size vectors on the
// stack), and this is the one place where the runtime value picks the instance.
template <class F>
auto with_dim(int d, F&& f) {
  switch (d) {
    case 2: return f(std::integral_constant<int, 2>{});
    case 3: return f(std::integral_constant<int, 3>{});
    case 4: return f(std::integral_constant<int, 4>{});
    case 5: return f(std::integral_constant<int, 5>{});
    case 6: return f(std::integral_constant<int, 6>{});
    case 7: return f(std::integral_constant<int, 7>{});
    default: return f(std::integral_constant<int, kMaxDim>{});
  }
}

}  // namespace

Result gws_quality(const double* pts, int n, int d, bool partial) {
  check_args(n, d);
  if (d == 1) return line_quality(pts, n, nullptr, 0, false);
  return with_dim(d, [&](auto D) { return gws_impl<decltype(D)::value>(pts, n, partial); });
}

Result ows_quality(const double* pts, int n, int d, const double* ows, int m, int ows_d,
                   bool brute_force) {
  check_args(n, d);
  if (m < 1) throw std::invalid_argument("need at least one OWS vertex");
  if (ows_d != d)
    throw std::invalid_argument("OWS vertices have dimension " + std::to_string(ows_d) +
                                ", wrenches " + std::to_string(d));
  if (d == 1) return line_quality(pts, n, ows, m, true);
  return with_dim(d, [&](auto D) {
    return ows_impl<decltype(D)::value>(pts, n, ows, m, brute_force);
  });
}

HullExport full_hull(const double* pts, int n, int d) {
  check_args(n, d);
  if (d < 2) throw std::invalid_argument("full_hull needs d >= 2");
  return with_dim(d, [&](auto D) { return full_hull_impl<decltype(D)::value>(pts, n); });
}

MinNormOut min_norm_point(const double* pts, int n, int d) {
  check_args(n, d);
  if (d == 1) return min_norm_line(pts, n);
  return with_dim(d, [&](auto D) { return min_norm_impl<decltype(D)::value>(pts, n); });
}

double distance_tolerance(const double* pts, int n, int d) {
  check_args(n, d);
  double scale, tol;
  data_scale(pts, n, d, &scale, &tol);
  return tol;
}

}  // namespace gqref
