"""3D-OCOG: one gripper configuration for a set of objects (seed 003, Algorithm 8).

Per object (Algorithm 3): reduce the mesh to ``k`` candidate contacts with
inward normals, enumerate all ``C(k, n)`` finger combinations in device
chunks, drop those Theorem 3 proves not force closure (and those whose force
bound is below ``Q_d``), score the rest with :func:`gqjax.ferrari_canny`, keep
``Q >= Q_d`` and turn each kept grasp into its feature vector (Algorithm 1).
Across objects: the similarity join and registry (Algorithms 4-6), the mean
vectors of RearrangeReg, and the classification (Algorithm 7).

The paper's quality (Section 3, Eqs. 2-7) is the L1 largest-ball radius of
``conv{w_ik}`` whose primitive forces are UNIT vectors on the rim of an
s-sided pyramid (s = 5), torques ``p x f`` in the object frame with lengths in
millimetres (the paper's d_1 = 69.7 mm).  With gqjax's unit-normal-force rim
points ``n + mu (cos a t1 + sin a t2)`` (length ``sqrt(1 + mu^2)``), that is
``GraspModel(friction=mu, cone=5, norm="l1", torque_scale=1000.0)`` on meshes
in metres, with the torque centre at the object's centre of mass, and
``Q_paper = Q_gqjax / sqrt(1 + mu^2)`` (exact for L1 polytopes: every
generator is scaled by the same factor).  ``forces="unit"`` (default) reports
and thresholds qualities in the paper's units; ``forces="normal"`` in
gqjax's.  For the exact cone the same factor is applied (the hull of the
unit-length rim circle; the cone's spherical cap is not added).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Any, Callable, Dict, List, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from gqjax.geometry import mesh as contacts_lib
from gqjax import defaults
from gqjax.metrics.gws import ferrari_canny
from gqjax.wrench.model import GraspModel
from gqjax.engine import Config, Status
from gqjax.common_grasp import classification as classify_lib
from gqjax.common_grasp import combinations as comb
from gqjax.common_grasp import features as feat_lib
from gqjax.common_grasp import join as join_lib
from gqjax.common_grasp import regions as surface

FILTERS = ("theorem3", "bound")
# Chunk sizes when none is given: combinations unranked and filtered per
# device call, and grasps per engine call (one compiled shape each).
ENUM_CHUNK = {"cpu": 1 << 14, "gpu": 1 << 21}
SCORE_BATCH = {"cpu": 256, "gpu": 1 << 16}
FEATURE_BATCH = {"cpu": 1 << 12, "gpu": 1 << 18}
# Gathers of feature rows are padded to a multiple of this many rows, so that
# only a few index shapes are ever compiled.
GATHER_QUANTUM = 1 << 12
# The tie tolerance of the canonical order (TIE_ULPS) lives in gqjax.defaults.


def seed_model(friction: float = 1.15, cone: Any = 5) -> GraspModel:
    """The seed's grasp model (Section 7.1): mu = 1.15, s = 5, L1, torques in mm.

    Use it with ``forces="unit"`` (the default of :func:`search`); the centre is
    set per object (its centre of mass).
    """
    return GraspModel(friction=friction, cone=cone, norm="l1", torque_scale=1000.0)


@dataclasses.dataclass
class ObjectGraspSet:
    """The force-closure grasp set (FCGS) of one object (Algorithm 3).

    Attributes:
      name: the object's name.
      vertices, normals: (k, 3) candidate contacts and inward unit normals.
      center: (3,) torque centre; model: the resolved GraspModel used.
      contacts: (N, n) int32 candidate indices per FCGS row, in canonical
        finger order (finger i of every object is the same gripper finger).
      quality: (N,) quality of each row (units of ``forces``).
      features: (N, d) feature vectors (Algorithm 1).
      local_points, local_normals: (N, n, 3) the grasps in their own frames.
      grasp: (N,) index of the scored grasp a row comes from (rows repeat a
        grasp when its canonical order is tied).
      stats: counts and solver statuses.
      mesh: the object's trimesh (for plotting).
    """

    name: str
    vertices: np.ndarray
    normals: np.ndarray
    center: np.ndarray
    model: GraspModel
    contacts: np.ndarray
    quality: np.ndarray
    features: np.ndarray
    local_points: np.ndarray
    local_normals: np.ndarray
    grasp: np.ndarray
    stats: Dict[str, Any]
    mesh: Any = None

    def __len__(self):
        return len(self.contacts)


@dataclasses.dataclass
class CommonGraspResult:
    """Output of :func:`search`.

    Registry rows (S of them) are grasp configurations common to two or more
    objects; ``cover`` is Algorithm 7's choice.

    Attributes:
      objects: names, one per object (q).
      n_fingers: n.
      features: (S, d) registry feature vectors (RearrangeReg means).
      design_points, design_normals: (S, n, 3) the gripper configuration: mean
        contact points and unit normals in the grasp frame.
      members: (S, q) bool membership bits.
      contacts: (S, q, n) int32 candidate indices realising each row on each
        member object (its best-quality contributor), -1 for non-members.
      quality: (S, q) quality of those realisations, -inf for non-members.
      entry_quality: (S,) weakest member quality of each row.
      cover: (sigma,) rows chosen by Algorithm 7 (best first).
      assignment: (q,) the cover row that grasps each object (-1: none).
      uncovered: objects no registry row covers.
      sets: per-object :class:`ObjectGraspSet`.
      timings: seconds per stage.
      stats: counts.
      settings: the search's parameters.
    """

    objects: List[str]
    n_fingers: int
    features: np.ndarray
    design_points: np.ndarray
    design_normals: np.ndarray
    members: np.ndarray
    contacts: np.ndarray
    quality: np.ndarray
    entry_quality: np.ndarray
    cover: np.ndarray
    assignment: np.ndarray
    uncovered: tuple
    sets: List[ObjectGraspSet]
    timings: Dict[str, float]
    stats: Dict[str, Any]
    settings: Dict[str, Any]

    @functools.cached_property
    def points(self) -> np.ndarray:
        """(S, q, n, 3) contact points of each row on each member (0 elsewhere)."""
        return self._gather("vertices")

    @functools.cached_property
    def normals(self) -> np.ndarray:
        """(S, q, n, 3) inward contact normals (0 for non-members)."""
        return self._gather("normals")

    def _gather(self, field):
        S, q, n = self.contacts.shape
        out = np.zeros((S, q, n, 3))
        for r, s in enumerate(self.sets):
            m = self.members[:, r]
            out[m, r] = getattr(s, field)[self.contacts[m, r]]
        return out

    def common(self) -> np.ndarray:
        """Rows common to ALL objects, best weakest quality first."""
        rows = np.nonzero(self.members.all(axis=1))[0]
        return rows[np.argsort(-self.entry_quality[rows], kind="stable")]

    def best(self) -> Optional[int]:
        """The best row common to all objects (the paper's output), or None."""
        rows = self.common()
        return int(rows[0]) if len(rows) else None


def _backend_kind():
    return "cpu" if jax.default_backend() == "cpu" else "gpu"


def _default_dtype(dtype):
    if dtype is not None:
        return jnp.dtype(dtype)
    return jnp.asarray(0.0).dtype


def _resolve_model(model: GraspModel, mesh, center):
    ts = model.torque_scale
    if isinstance(ts, str):
        ts = contacts_lib.radius_torque_scale(np.asarray(mesh.vertices), center)
    return model.replace(torque_scale=ts, center=np.asarray(center, float))


def _time(timings, stage, t0):
    t = time.perf_counter()
    timings[stage] = timings.get(stage, 0.0) + (t - t0)
    return t


def _score_fn(model, dtype, score_batch, config):
    def score(P, N):
        q = ferrari_canny(P, N, model, config=config, chunk_size=score_batch)
        return q.value, q.status
    return score


@jax.jit
def _take_rows(features, local_points, local_normals, g, p):
    return features[g, p], local_points[g, p], local_normals[g, p]


def _gather_fn(n):
    @jax.jit
    def gather(points, normals, idx):
        return points[idx], normals[idx]
    return gather


def enumerate_and_score(points, normals, n, model, *, q_min_engine, filters, dtype,
                        enum_chunk, score_batch, config, timings, progress=None, name=""):
    """Algorithms 2-3 on one object: all C(k, n) grasps, filtered and scored.

    Args:
      points, normals: (k, 3) float64 candidates and inward unit normals.
      n: fingers; model: resolved GraspModel (numeric scale and centre).
      q_min_engine: Q_d in the engine's units (unit normal force).
      filters: subset of ("theorem3", "bound").
      dtype: computation dtype; enum_chunk, score_batch: chunk sizes.
      config: engine Config or None.
      timings: dict receiving "enumerate" and "score" seconds.
    Returns:
      ``(idx (M, n) int32, value (M,) engine quality, stats dict)`` of the
      grasps with certified ``value >= q_min_engine``.
    """
    k = len(points)
    total = comb.count(k, n)
    stats = {"k": k, "combinations": total, "rejected_theorem3": 0, "rejected_bound": 0,
             "scored": 0, "force_closure": 0, "kept": 0, "status": {}}
    if total == 0:
        return np.zeros((0, n), np.int32), np.zeros(0), stats
    big = total + enum_chunk >= np.iinfo(np.int32).max
    if big and not jax.config.jax_enable_x64:
        raise ValueError(f"C({k}, {n}) = {total} combinations need int64 ranks: enable "
                         "jax_enable_x64 or use fewer vertices")
    table = jnp.asarray(comb.binomial_table(k, n, np.int64 if big else np.int32))
    P = jnp.asarray(points, dtype)
    N = jnp.asarray(normals, dtype)
    mu = jnp.asarray(float(model.friction), dtype)
    use3 = "theorem3" in filters
    useb = "bound" in filters
    q_bound = jnp.asarray(q_min_engine if useb else -np.inf, dtype)
    score = _score_fn(model, dtype, score_batch, config)
    gather = _gather_fn(n)

    kept_idx, kept_val = [], []
    buf: List[np.ndarray] = []
    status_counts: Dict[int, int] = {}
    pending = []        # one batch in flight: its host work overlaps the next one's solve

    def collect():
        t0 = time.perf_counter()
        rows, val, st = pending.pop()
        m = len(rows)
        val = np.asarray(val)[:m]
        st = np.asarray(st)[:m]
        u, c = np.unique(st, return_counts=True)
        for a, b in zip(u.tolist(), c.tolist()):
            status_counts[a] = status_counts.get(a, 0) + b
        stats["scored"] += m
        stats["force_closure"] += int(np.sum(val > 0))
        ok = (val >= q_min_engine) & ((st & int(Status.INVALID_INPUT)) == 0)
        kept_idx.append(rows[ok])
        kept_val.append(val[ok])
        _time(timings, "score", t0)

    def dispatch(rows):
        t0 = time.perf_counter()
        pad = score_batch - len(rows)
        rows_p = np.concatenate([rows, np.repeat(rows[:1], pad, axis=0)]) if pad else rows
        Pg, Ng = gather(P, N, jnp.asarray(rows_p))
        val, st = score(Pg, Ng)
        _time(timings, "score", t0)
        if pending:
            collect()
        pending.append((rows, val, st))

    for start in range(0, total, enum_chunk):
        t0 = time.perf_counter()
        idx, inside, keep3, keepb = comb.filter_chunk(
            jnp.asarray(start, table.dtype), jnp.asarray(total, table.dtype), table, N, mu,
            q_bound, chunk=enum_chunk, norm=model.norm)
        inside = np.asarray(inside)
        keep3 = np.asarray(keep3) | (not use3)
        keepb = np.asarray(keepb)
        stats["rejected_theorem3"] += int(np.sum(inside & ~keep3))
        stats["rejected_bound"] += int(np.sum(inside & keep3 & ~keepb))
        sel = inside & keep3 & keepb
        rows = np.asarray(idx)[sel]
        _time(timings, "enumerate", t0)
        if len(rows):
            buf.append(rows)
        nbuf = sum(len(b) for b in buf)
        if nbuf >= score_batch:
            allr = np.concatenate(buf)
            pos = 0
            while len(allr) - pos >= score_batch:
                dispatch(allr[pos:pos + score_batch])
                pos += score_batch
            buf = [allr[pos:]]
        if progress is not None:
            progress(f"enumerate {name}", min(start + enum_chunk, total), total)
    rest = np.concatenate(buf) if buf else np.zeros((0, n), np.int32)
    if len(rest):
        dispatch(rest)
    if pending:
        collect()
    stats["status"] = {str(Status(s)): c for s, c in sorted(status_counts.items())}
    idx = np.concatenate(kept_idx) if kept_idx else np.zeros((0, n), np.int32)
    val = np.concatenate(kept_val) if kept_val else np.zeros(0)
    stats["kept"] = len(idx)
    return idx.astype(np.int32), val, stats


def warm_up(points, normals, n, model, *, dtype, enum_chunk, score_batch, feature_batch,
            config):
    """Compile the three device stages once on real data (timed as "compile").

    Each jitted stage compiles on its first call; running it here keeps the
    per-stage timings of the search steady-state numbers.
    """
    k = len(points)
    total = comb.count(k, n)
    big = total + enum_chunk >= np.iinfo(np.int32).max
    table = jnp.asarray(comb.binomial_table(k, n, np.int64 if big else np.int32))
    P = jnp.asarray(points, dtype)
    N = jnp.asarray(normals, dtype)
    out = comb.filter_chunk(jnp.asarray(0, table.dtype), jnp.asarray(total, table.dtype), table,
                            N, jnp.asarray(float(model.friction), dtype),
                            jnp.asarray(0.0, dtype), chunk=enum_chunk, norm=model.norm)
    jax.block_until_ready(out)
    rows = np.asarray(out[0])[:1]
    Pg, Ng = _gather_fn(n)(P, N, jnp.asarray(np.repeat(rows, score_batch, axis=0)))
    jax.block_until_ready(_score_fn(model, dtype, score_batch, config)(Pg, Ng))
    if n in (3, 4):
        jax.block_until_ready(feat_lib.grasp_features(Pg[:1].repeat(feature_batch, 0),
                                                      Ng[:1].repeat(feature_batch, 0),
                                                      jnp.asarray(0.0, dtype)))


def grasp_rows(points, normals, idx, n, *, dtype, tie, batch, timings):
    """Feature vectors (Algorithm 1) of the kept grasps.

    Returns:
      ``(grasp (R,), contacts (R, n) canonical order, features (R, d),
      local_points (R, n, 3), local_normals (R, n, 3))``.
    """
    t0 = time.perf_counter()
    M = len(idx)
    d = feat_lib.feature_dim(n)
    if M == 0:
        z = np.zeros((0, n, 3))
        return (np.zeros(0, np.int64), np.zeros((0, n), np.int32), np.zeros((0, d)), z, z)
    if n in (3, 4):
        Pd = jnp.asarray(points, dtype)
        Nd = jnp.asarray(normals, dtype)
        tie_d = jnp.asarray(tie, dtype)
        orders = feat_lib.candidate_orders(n)
        out = {k: [] for k in ("g", "c", "f", "lp", "ln")}
        for s in range(0, M, batch):
            rows = idx[s:s + batch]
            m = len(rows)
            rows_p = np.concatenate([rows, np.repeat(rows[:1], batch - m, axis=0)]) \
                if m < batch else rows
            gf = feat_lib.grasp_features(Pd[rows_p], Nd[rows_p], tie_d)
            valid = np.asarray(gf.valid)[:m]
            g, p = np.nonzero(valid)
            # Gather the valid orders on the device (padded to a few fixed
            # lengths) instead of copying all n! orders to the host.
            L = len(g)
            Lp = -(-max(L, 1) // GATHER_QUANTUM) * GATHER_QUANTUM
            gi = jnp.asarray(np.pad(g, (0, Lp - L)))
            pi = jnp.asarray(np.pad(p, (0, Lp - L)))
            f_, lp_, ln_ = _take_rows(gf.features, gf.local_points, gf.local_normals, gi, pi)
            order = orders[p]
            out["g"].append(g + s)
            out["c"].append(np.take_along_axis(rows[g], order, axis=1))
            out["f"].append(np.asarray(f_, np.float64)[:L])
            out["lp"].append(np.asarray(lp_, np.float64)[:L])
            out["ln"].append(np.asarray(ln_, np.float64)[:L])
        res = tuple(np.concatenate(out[k]) for k in ("g", "c", "f", "lp", "ln"))
    else:
        gs, cs, fs, lps, lns = [], [], [], [], []
        for gi, rows in enumerate(idx):
            r = feat_lib.features_general(points[rows], normals[rows])
            if r is None:
                continue
            f, order, _ = r
            p, nr = points[rows][order], normals[rows][order]
            lp, ln = feat_lib.design(jnp.asarray(p), jnp.asarray(nr))
            gs.append(gi)
            cs.append(rows[order])
            fs.append(f)
            lps.append(np.asarray(lp))
            lns.append(np.asarray(ln))
        res = (np.array(gs, np.int64), np.array(cs, np.int32).reshape(-1, n),
               np.array(fs).reshape(-1, d), np.array(lps).reshape(-1, n, 3),
               np.array(lns).reshape(-1, n, 3))
    _time(timings, "features", t0)
    return res


def _rearrange(reg: join_lib.Registry, sets: List[ObjectGraspSet], space: join_lib.Space):
    """RearrangeReg (end of Algorithm 4) and the per-object realisations."""
    S, q = reg.size, len(sets)
    n = space.n
    d = feat_lib.feature_dim(n)
    C = reg.contributions()
    entry, obj, row = C[:, 0], C[:, 1], C[:, 2]
    off = np.cumsum([0] + [len(s) for s in sets])
    g = off[obj] + row
    F = np.concatenate([s.features for s in sets]) if off[-1] else np.zeros((0, d))
    LP = np.concatenate([s.local_points for s in sets]) if off[-1] else np.zeros((0, n, 3))
    LN = np.concatenate([s.local_normals for s in sets]) if off[-1] else np.zeros((0, n, 3))
    Q = np.concatenate([s.quality for s in sets]) if off[-1] else np.zeros(0)
    cnt = np.bincount(entry, minlength=S).astype(np.float64)
    starts = np.searchsorted(entry, np.arange(S))

    def mean(x):
        if S == 0:
            return np.zeros((0,) + x.shape[1:])
        s = np.add.reduceat(x[g], starts, axis=0)
        return s / cnt.reshape((-1,) + (1,) * (x.ndim - 1))

    features = mean(F)
    if n == 3:
        # theta_i lives on a circle: average it as a direction.
        th = F[g][:, 6:9]
        cs = np.add.reduceat(np.cos(th), starts, axis=0) if S else np.zeros((0, 3))
        sn = np.add.reduceat(np.sin(th), starts, axis=0) if S else np.zeros((0, 3))
        t = np.arctan2(sn, cs)
        features[:, 6:9] = np.where(t <= -np.pi / 2, t + 2 * np.pi, t)
    dp = mean(LP)
    dn = mean(LN)
    dn /= np.maximum(np.linalg.norm(dn, axis=-1, keepdims=True), defaults.HOST_TINY)
    # Best-quality contributor per (entry, object).
    order = np.lexsort((-Q[g], obj, entry))
    e2, o2, g2 = entry[order], obj[order], g[order]
    first = np.ones(len(e2), bool)
    first[1:] = (e2[1:] != e2[:-1]) | (o2[1:] != o2[:-1])
    e2, o2, g2 = e2[first], o2[first], g2[first]
    contacts = np.full((S, q, n), -1, np.int32)
    quality = np.full((S, q), -np.inf)
    allc = np.concatenate([s.contacts for s in sets]) if off[-1] else np.zeros((0, n), np.int32)
    contacts[e2, o2] = allc[g2]
    quality[e2, o2] = Q[g2]
    return features, dp, dn, contacts, quality


def search(meshes: Sequence[Any], n_fingers: int = 3, model: Optional[GraspModel] = None, *,
           vertices: int = 450, q_min: float = 0.1, forces: str = "unit",
           tolerances: Optional[join_lib.Tolerances] = None, reduction: str = "sample",
           seed: int = 0, filters: Sequence[str] = FILTERS, knn: int = 4,
           exact_cover_max: int = classify_lib.EXACT_MAX_Q, dtype=None,
           enum_chunk: Optional[int] = None, score_batch: Optional[int] = None,
           feature_batch: Optional[int] = None, tie_rtol: Optional[float] = None,
           config: Optional[Config] = None, registry_block: int = 65536, workers: int = -1,
           warmup: bool = True,
           progress: Optional[Callable[[str, int, int], None]] = None) -> CommonGraspResult:
    """Search a common n-finger grasp of a set of objects (3D-OCOG, Algorithm 8).

    Args:
      meshes: objects: ``trimesh.Trimesh``, mesh paths, or
        :class:`~gqjax.common_grasp.GraspObject` (regions, centre); at least 2.
        Use :func:`~gqjax.common_grasp.regions_of` for regions of one object.
      n_fingers: fingers n >= 3 (feature dimension 9 for 3, 5n - 6 above).
      model: GraspModel; default :func:`seed_model` (mu 1.15, 5-sided cones,
        L1, torques in mm).  Its centre is replaced per object by the object's
        centre (default: centre of mass); ``torque_scale="radius"`` is
        resolved per object.  Friction must be a scalar.
      vertices: k, candidate contacts per object (Section 7.1: 450).
      q_min: Q_d, the least quality kept (Algorithm 2), in ``forces`` units.
      forces: ``"unit"`` (the paper's unit primitive forces; default) or
        ``"normal"`` (gqjax's unit normal force); see the module docstring.
      tolerances: IsSimilar tolerances (default: edge 4 %, alpha 0.5).
      reduction: ``"sample"`` or ``"decimate"`` (:mod:`.surface`).
      seed: seed of the surface sampling.
      filters: pre-filters, any of ``("theorem3", "bound")``.
      knn: neighbours examined per nearest-neighbour query (Section 5.1).
      exact_cover_max: largest q classified exactly (greedy above).
      dtype: computation dtype (default: JAX's default float).
      enum_chunk, score_batch, feature_batch: device chunk sizes (defaults by
        backend); each distinct size compiles once.
      tie_rtol: relative tie tolerance of the canonical order (default
        ``64 eps``).
      config: engine :class:`gqjax.Config` (iteration limits, tolerance).
      registry_block: pairs per InsertToZ block.
      workers: cKDTree query threads (-1: all cores).
      warmup: compile the device stages first, timed as ``"compile"`` (the
        other stages then report steady-state seconds).
      progress: optional ``progress(stage, done, total)``.
    Returns:
      :class:`CommonGraspResult`.
    Raises:
      ValueError: fewer than 2 objects, n < 3, bad forces/filters, non-scalar
        friction, or an object without candidates.
    """
    t_start = time.perf_counter()
    timings: Dict[str, float] = {}
    items = list(meshes)
    if len(items) < 2:
        raise ValueError("a common grasp needs at least two objects (or two regions of one "
                         "object, see regions_of)")
    n = int(n_fingers)
    if n < 3:
        raise ValueError(f"n_fingers must be >= 3 (force closure with point contacts), got {n}")
    if forces not in ("unit", "normal"):
        raise ValueError(f"forces must be 'unit' or 'normal', got {forces!r}")
    bad = set(filters) - set(FILTERS)
    if bad:
        raise ValueError(f"unknown filters {sorted(bad)}; choose from {FILTERS}")
    model = seed_model() if model is None else model
    if not isinstance(model, GraspModel):
        raise ValueError(f"model must be a gqjax.GraspModel, got {type(model).__name__}")
    if np.ndim(model.friction) != 0:
        raise ValueError("a common-grasp search needs one scalar friction coefficient")
    mu = float(model.friction)
    tol = tolerances or join_lib.Tolerances()
    dtype = _default_dtype(dtype)
    kind = _backend_kind()
    enum_chunk = int(enum_chunk or ENUM_CHUNK[kind])
    score_batch = int(score_batch or SCORE_BATCH[kind])
    feature_batch = int(feature_batch or FEATURE_BATCH[kind])
    tie = float(tie_rtol if tie_rtol is not None else defaults.TIE_ULPS * np.finfo(dtype).eps)
    scale = 1.0 / math.sqrt(1.0 + mu * mu) if forces == "unit" else 1.0
    q_min_engine = float(q_min) / scale
    space = join_lib.Space(n, mu, tol)

    objs = [surface.as_object(it, i) for i, it in enumerate(items)]
    sets: List[ObjectGraspSet] = []
    for oi, obj in enumerate(objs):
        t0 = time.perf_counter()
        pts, nrm = surface.reduce_surface(obj, vertices, method=reduction, seed=seed)
        center = surface.object_center(obj)
        m_obj = _resolve_model(model, obj.mesh, center)
        t0 = _time(timings, "surface", t0)
        if len(pts) < n:
            raise ValueError(f"object {obj.name!r} has {len(pts)} candidates, fewer than "
                             f"{n} fingers")
        if warmup and oi == 0:
            warm_up(pts, nrm, n, m_obj, dtype=dtype, enum_chunk=enum_chunk,
                    score_batch=score_batch, feature_batch=feature_batch, config=config)
            _time(timings, "compile", t0)
        idx, val, st = enumerate_and_score(
            pts, nrm, n, m_obj, q_min_engine=q_min_engine, filters=tuple(filters), dtype=dtype,
            enum_chunk=enum_chunk, score_batch=score_batch, config=config, timings=timings,
            progress=progress, name=obj.name)
        g, c, f, lp, ln = grasp_rows(pts, nrm, idx, n, dtype=dtype, tie=tie,
                                     batch=feature_batch, timings=timings)
        st["rows"] = len(g)
        st["degenerate"] = int(len(idx) - len(np.unique(g)))
        sets.append(ObjectGraspSet(obj.name, pts, nrm, center, m_obj, c, val[g] * scale, f, lp,
                                   ln, g, st, obj.mesh))

    t0 = time.perf_counter()
    emb = [space.embed(s.features, s.local_normals) for s in sets]
    t0 = _time(timings, "join", t0)
    reg = join_lib.build_registry(space, emb, knn=knn, block=registry_block, workers=workers,
                                  timings=timings)
    t0 = time.perf_counter()
    features, dp, dn, contacts, quality = _rearrange(reg, sets, space)
    members = reg.members.copy()
    entry_quality = np.where(members, quality, np.inf).min(axis=1) if len(members) else \
        np.zeros(0)
    t0 = _time(timings, "rearrange", t0)
    cover = classify_lib.classify(members, entry_quality, quality, exact_max_q=exact_cover_max)
    _time(timings, "classify", t0)
    timings["total"] = time.perf_counter() - t_start

    stats = {
        "objects": {s.name: s.stats for s in sets},
        "pairs": {f"{objs[i].name}|{objs[j].name}": int(v) for (i, j), v in
                  reg.pair_counts.items()},
        "registry": int(reg.size),
        "common_to_all": int(np.sum(members.all(axis=1))) if len(members) else 0,
        "cover_size": int(len(cover.entries)),
        "cover_exact": bool(cover.exact),
    }
    settings = {
        "n_fingers": n, "vertices": int(vertices), "q_min": float(q_min), "forces": forces,
        "friction": mu, "cone": model.cone, "norm": model.norm,
        "torque_scale": model.torque_scale if isinstance(model.torque_scale, str)
        else float(np.asarray(model.torque_scale)),
        "tolerances": {"edge": tol.edge, "alpha": tol.alpha, "angle": tol.angle_tol,
                       "normal_angle": tol.normal_angle(mu)},
        "reduction": reduction, "seed": seed, "filters": list(filters), "knn": knn,
        "dtype": np.dtype(dtype).name, "enum_chunk": enum_chunk, "score_batch": score_batch,
        "tie_rtol": tie, "backend": jax.default_backend(),
    }
    return CommonGraspResult(
        objects=[s.name for s in sets], n_fingers=n, features=features, design_points=dp,
        design_normals=dn, members=members, contacts=contacts, quality=quality,
        entry_quality=entry_quality, cover=cover.entries, assignment=cover.assignment,
        uncovered=cover.uncovered, sets=sets, timings=timings, stats=stats, settings=settings)
