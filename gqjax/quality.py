"""The Quality result, its Status flags, the solver Config, and ``solve``.

``solve`` runs the two phases on one grasp's support oracle:

1. :func:`gqjax.distance.min_norm_point` (Wolfe): if the origin is outside W,
   ``Q = -dist(0, W)`` with bounds from the duality gap;
2. otherwise :func:`gqjax.hull_growth.hull_growth` grows an inner polytope
   around the origin until ``upper - lower <= tol``.

It returns the certified value (``value == lower``), both bounds, a
:class:`Status`, the iteration count, the weakest wrench direction, and the
support set (labels and weights) that gradients use.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults
from gqjax.distance import min_norm_point
from gqjax import sharding
from gqjax.hull_growth import HullSizes, HullTolerances, gap_tol, hull_growth_batched


class Status(enum.IntFlag):
    """Per-grasp outcome flags (combine with ``|``; test with ``&``).

    CONVERGED: ``upper - lower <= tol`` (for polytopes: the exact value).
    NOT_FORCE_CLOSURE: the value is <= 0 (origin outside W or on its boundary).
    DEGENERATE: W is flat (lower-dimensional), the hull became numerically
      degenerate, or a phase stalled at rounding with its gap still open; the
      bounds returned are still valid.
    MAX_ITERATIONS: the iteration limit stopped the solver before convergence.
    CAPACITY: a facet/vertex/horizon buffer overflowed; bounds still valid.
    INVALID_INPUT: NaN/inf, zero normal, non-positive friction or no contact;
      ``value = lower = -inf``, ``upper = +inf``.
    """

    CONVERGED = 1
    NOT_FORCE_CLOSURE = 2
    DEGENERATE = 4
    MAX_ITERATIONS = 8
    CAPACITY = 16
    INVALID_INPUT = 32


class Quality(NamedTuple):
    """Grasp quality of a batch (every field has the batch shape, ``direction``
    adds a trailing 6).

    Attributes:
      value: the certified signed quality (equals ``lower``): ``Q > 0`` is the
        radius of the largest origin-centred ball in W (force closure),
        ``Q < 0`` is minus the distance from the origin to W.
      lower, upper: bounds on the exact Q of the model (equal, to rounding,
        for linearized cones and point sets).
      force_closure: ``value > 0``, i.e. certified force closure.
      iterations: distance-phase plus hull-growth iterations.
      status: int32 :class:`Status` flags.
      direction: (..., 6) unit weakest wrench direction: the normal of the
        final nearest facet (force closure) or the direction W cannot reach
        at all (not force closure).
    """

    value: jax.Array
    lower: jax.Array
    upper: jax.Array
    force_closure: jax.Array
    iterations: jax.Array
    status: jax.Array
    direction: jax.Array


@dataclasses.dataclass(frozen=True)
class Config:
    """Solver settings; every unset field gets a dtype-aware default.

    Attributes:
      tol: relative stopping tolerance, ``upper - lower <= tol * max(|Q|,
        1e-3 S)``.  Default: exact for polytopes (rounding level), and
        :func:`gqjax.defaults.smooth_rtol` for exact cones.
      max_iters: hull-growth insertion limit (default: the number of
        generators for polytopes, capped at 240; 160 for exact cones).
      distance_iters: distance-phase limit (default 64).
      capacity: facet-buffer size (default derived from ``max_iters``).
      horizon: most new facets per insertion (default: a quarter of
        ``capacity``, capped at 512).
      visible: most facets one insertion may delete (default: ``horizon``).
      lanes: parallel hull-growth lanes per chunk (default
        :func:`gqjax.defaults.lane_count` of the chunk size and the
        default backend).
      retries: on concrete inputs, how often rows that overflowed a buffer
        (``CAPACITY``) are re-solved with ``defaults.CAPACITY_GROWTH`` times
        larger buffers, each time in another compiled program (default
        ``defaults.CAPACITY_RETRIES``).  0 keeps such rows as they are:
        certified bounds, ``CAPACITY`` set.  Calls traced inside a
        ``jit``/``grad``/``vmap`` never re-solve.  Not part of the compiled
        program.
    """

    tol: Optional[float] = None
    max_iters: Optional[int] = None
    distance_iters: Optional[int] = None
    capacity: Optional[int] = None
    horizon: Optional[int] = None
    visible: Optional[int] = None
    lanes: Optional[int] = None
    retries: Optional[int] = None

    def __post_init__(self):
        if self.tol is not None and not (np.isfinite(self.tol) and self.tol >= 0):
            raise ValueError(f"tol must be a finite number >= 0, got {self.tol!r}")
        for name in ("max_iters", "distance_iters", "capacity", "horizon", "visible", "lanes"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, (int, np.integer)) or v < 1):
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if self.retries is not None and (not isinstance(self.retries, (int, np.integer))
                                         or self.retries < 0):
            raise ValueError(f"retries must be an int >= 0, got {self.retries!r}")
        if self.max_iters is not None and self.max_iters > defaults.VERTEX_MAX - 8:
            raise ValueError(f"max_iters must be <= {defaults.VERTEX_MAX - 8} "
                             "(vertex indices are packed into 8 bits)")

    @property
    def capacity_retries(self) -> int:
        """``retries``, or its default."""
        return defaults.CAPACITY_RETRIES if self.retries is None else int(self.retries)

    def grown(self, rc: "ResolvedConfig", factor: int) -> "Config":
        """A copy with ``factor`` times the buffers of ``rc`` (CAPACITY retry).

        A retry never uses less than the buffers derived from ``max_iters``:
        a user's small capacity should cost a retry, not a result.
        """
        facets = max(rc.facets * factor, defaults.facet_capacity(rc.max_iters))
        horizon = min(max(rc.horizon * factor, defaults.horizon_capacity(facets)), facets)
        return dataclasses.replace(
            self, capacity=facets, horizon=horizon,
            visible=min(max(rc.visible * factor, horizon), facets))

    def resolve(self, dtype, *, exact: bool, generators: int) -> "ResolvedConfig":
        """Fill defaults for a dtype and a wrench-set kind (static numbers)."""
        tol = self.tol
        if tol is None:
            tol = defaults.smooth_rtol(dtype) if exact else 0.0
        max_iters = self.max_iters
        if max_iters is None:
            max_iters = defaults.MAX_ITERS_SMOOTH if exact else min(
                max(int(generators), 8), defaults.VERTEX_MAX - 16)
        dist_iters = self.distance_iters or defaults.MAX_DISTANCE_ITERS
        facets = self.capacity or defaults.facet_capacity(max_iters)
        horizon = min(self.horizon or defaults.horizon_capacity(facets), facets)
        visible = min(self.visible or horizon, facets)
        return ResolvedConfig(float(tol), int(max_iters), int(dist_iters), int(facets),
                              int(defaults.vertex_capacity(max_iters)), int(horizon),
                              int(visible), np.dtype(dtype).name, self.lanes)


class ResolvedConfig(NamedTuple):
    tol: float
    max_iters: int
    distance_iters: int
    facets: int
    vertices: int
    horizon: int
    visible: int
    dtype: str
    lanes: Optional[int] = None

    def sizes(self) -> HullSizes:
        return HullSizes(self.max_iters, self.facets, self.vertices, self.horizon, self.visible)


class Solution(NamedTuple):
    """Solver output: the Quality fields plus the support set for gradients.

    Attributes:
      quality: :class:`Quality` (no gradient attached yet).
      labels: pytree with leading axes (..., 7): labels of the points spanning
        the optimum (nearest facet's vertices, or the distance corral).
      weights: (..., 7) their convex weights.
      task_scale: h_K at the optimal direction (1 for Ferrari-Canny).
      diagnostics: dict of buffer high-water marks (peak facets/horizon/visible).
    """

    quality: Quality
    labels: Any
    weights: jax.Array
    task_scale: jax.Array
    diagnostics: Any


def tolerances(rc: ResolvedConfig, scale) -> HullTolerances:
    """Absolute tolerances for a grasp of wrench scale ``scale``."""
    dt = np.dtype(rc.dtype)
    return HullTolerances(
        tol_rel=jnp.asarray(rc.tol, scale.dtype),
        tol_floor=defaults.Q_FLOOR * scale,
        round_tol=defaults.poly_rtol(dt) * scale,
        vis_tol=defaults.visible_rtol(dt) * scale,
        dup_tol=defaults.duplicate_rtol(dt) * scale,
        flat_tol=defaults.flat_rtol(dt) * scale,
    )


def solve_batched(oracles, rc: ResolvedConfig, task=None) -> Solution:
    """Signed quality of a batch of wrench spaces.

    Args:
      oracles: support oracles with a leading batch axis (inputs already
        stop-gradiented by the caller).
      rc: resolved configuration (static).
      task: optional per-grasp ``u -> (h_K(u), y_K(u))`` of a task set K
        shared by the batch; the quality is then ``max{r : r K in W}``
        (undefined, and flagged not force closure, when the origin is
        outside W).
    Returns:
      A batched :class:`Solution`.
    """
    return sharding.shard_batch(lambda o: _solve_local(o, rc, task), oracles)


def _solve_local(oracles, rc: ResolvedConfig, task) -> Solution:
    """:func:`solve_batched` on one device."""
    tols = jax.vmap(lambda o: tolerances(rc, o.scale()))(oracles)

    def distance_one(o, t):
        return min_norm_point(o, gap_tol=lambda q: gap_tol(t, q), zero_tol=t.round_tol,
                              dup_tol=t.dup_tol, max_iters=rc.distance_iters)

    dist = jax.vmap(distance_one)(oracles, tols)
    # Rows settled by the distance phase start their hull loop done.
    n = dist.inside.shape[0]
    hull = hull_growth_batched(oracles, dist, tols, rc.sizes(), task=task, skip=~dist.inside,
                               lanes=rc.lanes or defaults.lane_count(n, jax.default_backend()),
                               refill_every=defaults.LANE_REFILL)
    return jax.vmap(lambda d, h, t: _assemble(d, h, t, task))(dist, hull, tols)


def _distance_direction(dist):
    nx = jnp.sqrt(jnp.sum(dist.x ** 2))
    return nx, jnp.where(nx > 0, -dist.x / jnp.where(nx > 0, nx, 1.0), dist.upper_dir)


def _assemble(dist, hull, tols, task) -> Solution:
    dtype = dist.x.dtype
    nx, d_dir = _distance_direction(dist)
    d_lower = -nx
    inside = dist.inside
    fc_path = inside & hull.origin_inside
    lower = jnp.where(fc_path, hull.lower, d_lower)
    if task is None:
        upper = jnp.where(inside, hull.upper, dist.upper)
    else:
        # max{r : r K in W} is undefined without force closure: report the
        # (negative) Ferrari-Canny distance bound instead, flagged.
        upper = jnp.where(fc_path, hull.upper, jnp.minimum(dist.upper, 0.0))
    upper = jnp.maximum(upper, lower)
    direction = jnp.where(fc_path, hull.direction, d_dir)
    labels = jax.tree_util.tree_map(lambda a, b: jnp.where(fc_path, a, b),
                                    hull.labels, dist.labels)
    weights = jnp.where(fc_path, hull.weights, dist.weights)

    tol_abs = gap_tol(tols, lower)
    closed = upper - lower <= tol_abs
    # A distance phase that stalls (its next support point is already in the
    # corral, or |x| stops decreasing) leaves x optimal only to the rounding
    # of the corral solve: |x| is then accurate to second order, but the gap
    # to h_W(-x/|x|) is first order and can stay open (float32: up to ~300
    # ulps of S).  Such a row keeps its valid bounds and is flagged
    # DEGENERATE, like a stalled hull growth, instead of CONVERGED.
    # (dist.stalled already excludes dist.converged.)
    stall_open = ~inside & dist.stalled & ~closed
    converged = jnp.where(inside, hull.converged, dist.converged) | closed
    nfc = lower <= 0
    degenerate = (inside & (hull.degenerate | hull.flat)) | stall_open
    max_it = ~converged & ~hull.capacity & ~degenerate
    status = (jnp.where(converged, int(Status.CONVERGED), 0)
              | jnp.where(nfc, int(Status.NOT_FORCE_CLOSURE), 0)
              | jnp.where(degenerate, int(Status.DEGENERATE), 0)
              | jnp.where(max_it, int(Status.MAX_ITERATIONS), 0)
              | jnp.where(inside & hull.capacity, int(Status.CAPACITY), 0)).astype(jnp.int32)
    iterations = dist.iterations + jnp.where(inside, hull.iterations, 0)
    if task is None:
        task_scale = jnp.ones((), dtype)
    else:
        hk, _ = task(direction)
        task_scale = jnp.where(fc_path & (hk > 0), hk, 1.0)
    q = Quality(value=lower, lower=lower, upper=upper, force_closure=lower > 0,
                iterations=iterations.astype(jnp.int32), status=status, direction=direction)
    diag = {"peak_facets": hull.peak_facets, "peak_horizon": hull.peak_horizon,
            "peak_visible": hull.peak_visible, "distance_iterations": dist.iterations}
    return Solution(q, labels, weights, task_scale, diag)


def invalid_quality(q: Quality, invalid) -> Quality:
    """Overwrite a row's outputs with the INVALID_INPUT sentinel."""
    ninf = jnp.asarray(-jnp.inf, q.value.dtype)
    return Quality(
        value=jnp.where(invalid, ninf, q.value),
        lower=jnp.where(invalid, ninf, q.lower),
        upper=jnp.where(invalid, -ninf, q.upper),
        force_closure=jnp.where(invalid, False, q.force_closure),
        iterations=jnp.where(invalid, 0, q.iterations),
        status=jnp.where(invalid, int(Status.INVALID_INPUT) | int(Status.NOT_FORCE_CLOSURE),
                         q.status).astype(jnp.int32),
        direction=jnp.where(invalid, 0.0, q.direction),
    )
