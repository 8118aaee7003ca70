"""The portable backend: the engine written in JAX (any XLA device).

:func:`solve_batched` runs the two phases on each grasp's support oracle:

1. :func:`gqjax.engine.distance.min_norm_point` (Wolfe): if the origin is
   outside W, ``Q = -dist(0, W)`` with bounds from the duality gap;
2. otherwise :func:`gqjax.engine.hull_growth.hull_growth_batched` grows an
   inner polytope around the origin until ``upper - lower <= tol``.

It computes in the input dtype.  In float32 its bounds carry float32
rounding (a few 1e-7 S on top of the gap): honest to that level, which the
compiled backend (float64 inside) does not need.  Prefer ``backend="ffi"``
(the default where the extension is built).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults
from gqjax.engine import sharding
from gqjax.engine.distance import min_norm_point
from gqjax.engine.hull_growth import HullTolerances, gap_tol, hull_growth_batched
from gqjax.engine.types import Quality, ResolvedConfig, Solution, Status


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
      task: optional :class:`gqjax.wrench.support.TaskSupport` (``u -> (h_K(u),
        y_K(u))``) of a task set K shared by the batch; the quality is then ``max{r : r K in W}``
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
    flat = inside & hull.flat
    degenerate = ((inside & hull.degenerate) | stall_open) & ~converged | flat
    # The same status rules as the compiled backend (kernels/engine/solver.hpp).
    band = jnp.maximum(defaults.boundary_rtol(dtype) * tols.tol_floor / defaults.Q_FLOOR,
                       tols.round_tol)
    boundary = converged & ~flat & (lower <= band) & (upper >= -band)
    nfc = flat | (~boundary & jnp.where(converged, lower <= 0, upper <= 0))
    cap = inside & hull.capacity & ~converged
    max_it = ~converged & ~cap & ~degenerate
    status = (jnp.where(converged, int(Status.CONVERGED), 0)
              | jnp.where(nfc, int(Status.NOT_FORCE_CLOSURE), 0)
              | jnp.where(boundary, int(Status.BOUNDARY), 0)
              | jnp.where(degenerate, int(Status.DEGENERATE), 0)
              | jnp.where(max_it, int(Status.MAX_ITERATIONS), 0)
              | jnp.where(cap, int(Status.CAPACITY), 0)).astype(jnp.int32)
    iterations = dist.iterations + jnp.where(inside, hull.iterations, 0)
    if task is None:
        task_scale = jnp.ones((), dtype)
    else:
        hk, _ = task(direction)
        task_scale = jnp.where(fc_path & (hk > 0), hk, 1.0)
    q = Quality(value=lower, lower=lower, upper=upper, force_closure=(lower > 0) & ~boundary,
                iterations=iterations.astype(jnp.int32), status=status, direction=direction)
    diag = {"peak_facets": hull.peak_facets, "peak_horizon": hull.peak_horizon,
            "peak_visible": hull.peak_visible, "distance_iterations": dist.iterations}
    return Solution(q, labels, weights, task_scale, diag)


