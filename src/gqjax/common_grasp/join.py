"""Similarity join of the objects' grasp sets (seed 003, Section 5, Algorithms 4-6).

IsSimilar (Algorithm 5) accepts two feature vectors when

* Eq. 27: every shape component differs by at most its tolerance; the paper
  picks the tolerances so that "the edges will not extend by more than 4 %".
  Here the one length, ``d_1``, is compared relatively,
  ``|ln d_1^x - ln d_1^y| <= ln(1 + edge)``, and every angle (``gamma``,
  the dihedral ``theta`` of n >= 4) absolutely, ``|x_i - y_i| <= angle``,
  with ``angle = edge`` radians by default: to first order a relative change
  ``delta`` of an edge next to a 45-degree angle is an angle change of
  ``delta`` radians.
* Eq. 28: each pair of respective normals is within ``2 alpha atan(mu)``
  (compared as vectors in the grasps' own frames, see
  :mod:`gqjax.common_grasp.features`).

For the nearest-neighbour structure every grasp is embedded as its shape
components divided by their tolerances (``ln d_1`` by ``ln(1 + edge)``) and
its frame normals divided by the chord ``2 sin(theta_max / 2)`` of the largest
allowed angle.  IsSimilar is then "every shape coordinate within 1 and every
normal's chord within 1", so similar grasps lie within a Chebyshev (L-inf)
distance of 1: the unit cube is Eq. 27's hyper-rectangle.  The k-d tree (scipy
``cKDTree``, L-inf metric) is asked for the ``knn`` nearest neighbours within
that cube and the nearest one that passes IsSimilar is taken: Section 5.1's
k-nearest-neighbour search ("if our custom distance criteria fail, we can find
the second closest point and so on").

The registry (Algorithm 6, InsertToZ) is built exactly in the paper's order
(object pairs ``i < j``, then the rows of ``E_i``) but in blocks: a block's
mean vectors are matched against the registry as it stood before the block
(one batched k-d tree query) and against the entries the block itself added
before them (a small tree over the block, resolved in order), which is the
sequential algorithm's result.  The registry's tree is rebuilt when the
entries added since the last build exceed a fraction of it.

Host code (numpy, scipy); nothing here is traced.
"""

from __future__ import annotations

import dataclasses
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np

from gqjax import defaults
from gqjax.common_grasp import features as feat_lib

# The IsSimilar defaults and comparison slacks live in gqjax.defaults
# (SIMILAR_EDGE_TOL, SIMILAR_ALPHA, SIMILAR_SLACK, SIMILAR_ANGLE_SLACK).
# Rebuild the registry's k-d tree once the entries added since its last build
# exceed this fraction of it (amortised O(Z log Z) in all).
REBUILD_FRACTION = 0.25
# Registry blocks smaller than this are not worth a tree of their own.
MIN_REBUILD = 4096


@dataclasses.dataclass(frozen=True)
class Tolerances:
    """IsSimilar tolerances (Eqs. 27-28).

    Attributes:
      edge: relative tolerance of lengths (Section 7.1: 0.04, "edges will not
        extend by more than 4 %").
      alpha: safety factor of Eq. 28, ``0 < alpha <= 1`` (Section 7.1: 0.5).
      angle: tolerance of the shape angles in radians (default: ``edge``).
    """

    edge: float = defaults.SIMILAR_EDGE_TOL
    alpha: float = defaults.SIMILAR_ALPHA
    angle: Optional[float] = None

    def __post_init__(self):
        if not (np.isfinite(self.edge) and self.edge > 0):
            raise ValueError(f"edge tolerance must be > 0, got {self.edge!r}")
        if not (0 < self.alpha <= 1):
            raise ValueError(f"alpha must be in (0, 1] (Eq. 28), got {self.alpha!r}")
        if self.angle is not None and not (np.isfinite(self.angle) and self.angle > 0):
            raise ValueError(f"angle tolerance must be > 0, got {self.angle!r}")

    @property
    def angle_tol(self) -> float:
        return float(self.edge if self.angle is None else self.angle)

    @property
    def log_tol(self) -> float:
        return math.log1p(self.edge)

    def normal_angle(self, mu: float) -> float:
        """Eq. 28's largest angle between respective normals, ``2 alpha atan mu``."""
        return 2.0 * self.alpha * math.atan(float(mu))

    def scaled(self, xi: float) -> "Tolerances":
        """Tolerances multiplied by ``xi`` (the paper's sensitivity analysis, Fig. 20)."""
        return Tolerances(edge=self.edge * xi, alpha=min(self.alpha * xi, 1.0),
                          angle=self.angle_tol * xi)


@dataclasses.dataclass(frozen=True)
class Space:
    """The tolerance-scaled embedding of one search (n fingers, mu, tolerances)."""

    n: int
    mu: float
    tol: Tolerances

    @property
    def shape_dim(self) -> int:
        return feat_lib.shape_dim(self.n)

    @property
    def dim(self) -> int:
        return self.shape_dim + 3 * self.n

    @property
    def chord(self) -> float:
        return 2.0 * math.sin(min(self.tol.normal_angle(self.mu), math.pi) / 2.0)

    @property
    def radius(self) -> float:
        """Chebyshev (L-inf) radius that contains every similar pair."""
        return 1.0 + 2 * defaults.SIMILAR_SLACK

    def embed(self, features: np.ndarray, local_normals: np.ndarray) -> np.ndarray:
        """Embed feature rows (N, d) and frame normals (N, n, 3) -> (N, dim)."""
        f = np.asarray(features, np.float64)
        s = f[:, :self.shape_dim].copy()
        li = feat_lib.length_index()
        s /= self.tol.angle_tol
        s[:, li] = np.log(f[:, li]) / self.tol.log_tol
        nrm = np.asarray(local_normals, np.float64).reshape(len(f), 3 * self.n) / self.chord
        return np.concatenate([s, nrm], axis=1)

    def renormalize(self, emb: np.ndarray) -> np.ndarray:
        """Project the normal blocks of (averaged) embedded rows back to unit normals."""
        out = np.array(emb, np.float64, copy=True)
        S = self.shape_dim
        nrm = out[:, S:].reshape(len(out), self.n, 3)
        ln = np.linalg.norm(nrm, axis=2, keepdims=True)
        nrm = nrm / np.where(ln > 0, ln, 1.0) / self.chord
        out[:, S:] = nrm.reshape(len(out), 3 * self.n)
        return out

    def similar(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """IsSimilar (Algorithm 5) on embedded rows: x, y (..., dim) -> (...,) bool."""
        S = self.shape_dim
        lim = 1.0 + defaults.SIMILAR_SLACK
        shape_ok = np.all(np.abs(x[..., :S] - y[..., :S]) <= lim, axis=-1)
        dn = x[..., S:] - y[..., S:]
        dn = dn.reshape(dn.shape[:-1] + (self.n, 3))
        normal_ok = np.all(np.sum(dn * dn, axis=-1) <= lim * lim, axis=-1)
        return shape_ok & normal_ok


def normals_from_features3(features: np.ndarray) -> np.ndarray:
    """Algorithm 5, step 7 for three fingers: the normals from their angles.

    Args:
      features: (..., 9) feature vectors (Eq. 26).
    Returns:
      (..., 3, 3) unit normals in the grasp frame (x along ``p_1 -> p_2``, z the
      triangle normal).
    """
    f = np.asarray(features, np.float64)
    g1, g2, d1 = f[..., 0], f[..., 1], f[..., 2]
    phi, theta = f[..., 3:6], f[..., 6:9]
    b = d1 * np.sin(g2) / np.sin(g1 + g2)                  # |p_3 - p_1|, law of sines
    p1 = np.zeros(f.shape[:-1] + (2,))
    p2 = np.stack([d1, np.zeros_like(d1)], axis=-1)
    p3 = np.stack([b * np.cos(g1), b * np.sin(g1)], axis=-1)
    out = []
    for i, (u, v) in enumerate(((p1, p2), (p2, p3), (p3, p1))):
        a = v - u
        a = a / np.linalg.norm(a, axis=-1, keepdims=True)
        ang = np.arctan2(a[..., 1], a[..., 0]) + theta[..., i]
        s = np.sin(phi[..., i])
        out.append(np.stack([s * np.cos(ang), s * np.sin(ang), np.cos(phi[..., i])], axis=-1))
    return np.stack(out, axis=-2)


def is_similar(x_features, y_features, tol: Tolerances, mu: float, *, x_normals=None,
               y_normals=None) -> bool:
    """Algorithm 5 on two feature vectors (reference form, one pair).

    Args:
      x_features, y_features: (d,) feature vectors of one finger count n.
      tol: :class:`Tolerances`; mu: friction coefficient.
      x_normals, y_normals: (n, 3) frame normals; needed for n >= 4, where
        the two angles per normal do not fix it (recovered for n = 3).
    Returns:
      bool.
    """
    x = np.asarray(x_features, float)
    y = np.asarray(y_features, float)
    d = len(x)
    n = (d + 6) // 5
    S = feat_lib.shape_dim(n)
    li = feat_lib.length_index()
    for i in range(S):                                     # Eq. 27
        if i == li:
            if abs(math.log(x[i]) - math.log(y[i])) > tol.log_tol * (1 + defaults.SIMILAR_SLACK):
                return False
        elif abs(x[i] - y[i]) > tol.angle_tol * (1 + defaults.SIMILAR_SLACK):
            return False
    if n == 3:
        xn, yn = normals_from_features3(x), normals_from_features3(y)
    else:
        if x_normals is None or y_normals is None:
            raise ValueError("n >= 4: pass x_normals and y_normals (frame normals)")
        xn, yn = np.asarray(x_normals, float), np.asarray(y_normals, float)
    lim = tol.normal_angle(mu)
    for i in range(n):                                     # Eq. 28
        c = float(np.clip(np.dot(xn[i], yn[i]), -1.0, 1.0))
        if math.acos(c) > lim + defaults.SIMILAR_ANGLE_SLACK:
            return False
    return True


# ---------------------------------------------------------------------------
# Algorithm 4: NearestNeighbor + IsSimilar between two sets
# ---------------------------------------------------------------------------

def _tree(points):
    from scipy.spatial import cKDTree

    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def nearest_similar(space: Space, queries: np.ndarray, tree, data: np.ndarray, knn: int,
                    workers: int = -1) -> Tuple[np.ndarray, np.ndarray]:
    """For each query, the nearest row of ``data`` that IsSimilar accepts.

    Args:
      queries: (B, dim) embedded rows; tree: cKDTree over ``data`` (N, dim).
      knn: neighbours examined per query (nearest first).
    Returns:
      ``(index (B,) int64, -1 where none, distance (B,))``.
    """
    B = len(queries)
    best = np.full(B, -1, np.int64)
    best_d = np.full(B, np.inf)
    if B == 0 or len(data) == 0:
        return best, best_d
    kk = min(int(knn), len(data))
    dist, nb = tree.query(queries, k=kk, p=np.inf, distance_upper_bound=space.radius,
                          workers=workers)
    dist = dist.reshape(B, kk)
    nb = nb.reshape(B, kk)
    open_ = np.ones(B, bool)
    for c in range(kk):
        rows = np.nonzero(open_ & (nb[:, c] < len(data)))[0]
        if len(rows) == 0:
            break
        ok = space.similar(queries[rows], data[nb[rows, c]])
        hit = rows[ok]
        best[hit] = nb[hit, c]
        best_d[hit] = dist[hit, c]
        open_[hit] = False
    return best, best_d


def join_pairs(space: Space, sets: Sequence[np.ndarray], knn: int = 8, workers: int = -1):
    """JoinFCGS's pair search (Algorithm 4, steps 1-5).

    Args:
      sets: per object, (N_r, dim) embedded FCGS rows.
    Returns:
      list of ``(i, j, a_rows, b_rows)`` for ``i < j``: row ``a_rows[t]`` of
      ``E_i`` and its nearest similar row ``b_rows[t]`` of ``E_j``.
    """
    trees = [_tree(s) if len(s) else None for s in sets]
    out = []
    q = len(sets)
    for i in range(q):
        for j in range(i + 1, q):
            if trees[j] is None or len(sets[i]) == 0:
                out.append((i, j, np.zeros(0, np.int64), np.zeros(0, np.int64)))
                continue
            b, _ = nearest_similar(space, sets[i], trees[j], sets[j], knn, workers)
            a = np.nonzero(b >= 0)[0]
            out.append((i, j, a, b[a]))
    return out


# ---------------------------------------------------------------------------
# Algorithm 6: InsertToZ, block by block
# ---------------------------------------------------------------------------

class Registry:
    """The registry set Z with membership bits (Algorithm 6).

    Args:
      space: the embedding.
      q: number of objects.
      knn: neighbours examined per nearest-neighbour query.
      workers: cKDTree query threads (-1: all cores).
    """

    def __init__(self, space: Space, q: int, knn: int = 8, workers: int = -1):
        self.space = space
        self.q = q
        self.knn = int(knn)
        self.workers = workers
        self._vecs = np.zeros((1024, space.dim))
        self._members = np.zeros((1024, q), bool)
        self.size = 0
        self._main = None
        self._n_main = 0
        self._tail = None
        self.contrib: List[np.ndarray] = []   # (entry, object, row) triples per block

    @property
    def vectors(self) -> np.ndarray:
        return self._vecs[:self.size]

    @property
    def members(self) -> np.ndarray:
        return self._members[:self.size]

    def _grow(self, extra):
        need = self.size + extra
        if need > len(self._vecs):
            cap = max(need, 2 * len(self._vecs))
            self._vecs = np.concatenate([self._vecs, np.zeros((cap - len(self._vecs),
                                                               self.space.dim))])
            self._members = np.concatenate([self._members,
                                            np.zeros((cap - len(self._members), self.q), bool)])

    def _snapshot_match(self, V):
        best = np.full(len(V), -1, np.int64)
        best_d = np.full(len(V), np.inf)
        for tree, lo, hi in ((self._main, 0, self._n_main), (self._tail, self._n_main, self.size)):
            if tree is None or hi <= lo:
                continue
            idx, d = nearest_similar(self.space, V, tree, self._vecs[lo:hi], self.knn,
                                     self.workers)
            better = (idx >= 0) & (d < best_d)
            best[better] = idx[better] + lo
            best_d[better] = d[better]
        return best, best_d

    def insert(self, V: np.ndarray, i: int, j: int, rows_i: np.ndarray, rows_j: np.ndarray):
        """InsertToZ for a block of pairs of objects ``i`` and ``j`` (in order).

        Args:
          V: (B, dim) embedded mean vectors of the pairs (normals renormalised).
          rows_i, rows_j: (B,) FCGS rows of the pairs (kept for RearrangeReg).
        Returns:
          (B,) registry entry of each pair.
        """
        B = len(V)
        if B == 0:
            return np.zeros(0, np.int64)
        snap, snap_d = self._snapshot_match(V)
        # Earlier rows of this block that are similar to a row, nearest first.
        kk = min(self.knn + 1, B)
        dist, nb = _tree(V).query(V, k=kk, p=np.inf, distance_upper_bound=self.space.radius,
                                  workers=self.workers)
        dist = dist.reshape(B, kk)
        nb = nb.reshape(B, kk)
        earlier = (nb < np.arange(B)[:, None])
        cand = np.zeros((B, kk), bool)
        r, c = np.nonzero(earlier)
        if len(r):
            cand[r, c] = self.space.similar(V[r], V[nb[r, c]])
        has = cand.any(axis=1)
        added = (snap < 0) & ~has
        target_row = np.full(B, -1, np.int64)       # in-block row an entry comes from
        if has.any():
            added_l = added.tolist()
            snap_l, snapd_l = snap.tolist(), snap_d.tolist()
            nb_l, d_l, cand_l = nb.tolist(), dist.tolist(), cand.tolist()
            tgt = target_row
            for rr in np.nonzero(has)[0].tolist():
                bd = snapd_l[rr] if snap_l[rr] >= 0 else math.inf
                hit = -1
                for cc in range(kk):
                    if cand_l[rr][cc]:
                        jj = nb_l[rr][cc]
                        if added_l[jj] and d_l[rr][cc] < bd:
                            hit = jj
                        if added_l[jj]:
                            break
                if hit >= 0:
                    tgt[rr] = hit
                elif snap_l[rr] < 0:
                    added_l[rr] = True
            added = np.asarray(added_l, bool)
        # Allocate new entries in row order.
        new_rows = np.nonzero(added)[0]
        self._grow(len(new_rows))
        new_ids = self.size + np.arange(len(new_rows))
        self._vecs[new_ids] = V[new_rows]
        self.size += len(new_rows)
        entry = np.where(snap >= 0, snap, -1)
        row_to_id = np.full(B, -1, np.int64)
        row_to_id[new_rows] = new_ids
        entry[new_rows] = new_ids
        via = target_row >= 0
        entry[via] = row_to_id[target_row[via]]
        self._members[entry, i] = True
        self._members[entry, j] = True
        self.contrib.append(np.stack([np.concatenate([entry, entry]),
                                      np.concatenate([np.full(B, i), np.full(B, j)]),
                                      np.concatenate([rows_i, rows_j])], axis=1))
        self._refresh_trees()
        return entry

    def _refresh_trees(self):
        tail = self.size - self._n_main
        if tail <= 0:
            self._tail = None
            return
        if tail > max(MIN_REBUILD, REBUILD_FRACTION * self._n_main):
            self._main = _tree(self._vecs[:self.size])
            self._n_main = self.size
            self._tail = None
        else:
            self._tail = _tree(self._vecs[self._n_main:self.size])

    def contributions(self) -> np.ndarray:
        """Distinct (entry, object, row) triples, sorted."""
        if not self.contrib:
            return np.zeros((0, 3), np.int64)
        c = np.concatenate(self.contrib, axis=0)
        return np.unique(c, axis=0)


def build_registry(space: Space, sets: Sequence[np.ndarray], knn: int = 8, block: int = 65536,
                   workers: int = -1, timings: Optional[dict] = None) -> Registry:
    """JoinFCGS (Algorithm 4) with InsertToZ (Algorithm 6).

    Args:
      space: the embedding.
      sets: per object, (N_r, dim) embedded FCGS rows.
      knn: neighbours per nearest-neighbour query.
      block: pairs per InsertToZ block.
      timings: optional dict that receives ``"join"`` and ``"registry"`` seconds.
    Returns:
      the :class:`Registry` (before RearrangeReg).
    """
    import time

    t0 = time.perf_counter()
    pairs = join_pairs(space, sets, knn, workers)
    t1 = time.perf_counter()
    reg = Registry(space, len(sets), knn, workers)
    for i, j, a, b in pairs:
        for s in range(0, len(a), block):
            aa, bb = a[s:s + block], b[s:s + block]
            V = space.renormalize(0.5 * (sets[i][aa] + sets[j][bb]))   # Alg. 6, step 1
            reg.insert(V, i, j, aa, bb)
    t2 = time.perf_counter()
    if timings is not None:
        timings["join"] = timings.get("join", 0.0) + (t1 - t0)
        timings["registry"] = timings.get("registry", 0.0) + (t2 - t1)
    reg.pair_counts = {(i, j): len(a) for i, j, a, _ in pairs}
    return reg
