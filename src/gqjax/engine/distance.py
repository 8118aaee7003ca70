"""Distance phase: the minimum-norm point of W from its support function.

Wolfe's algorithm (Wolfe 1976, "Finding the nearest point in a polytope"),
driven by a support oracle as in GJK: keep a *corral* of at most d+1 = 7
affinely independent support points whose convex hull's minimum-norm point
``x`` lies in its relative interior; each major step adds the support point in
direction ``-x`` and minor steps drop points until the invariant holds again.

Certified bounds come from duality at every step: ``x`` is a point of W, so
``dist(0, W) <= |x|``; and ``u = -x/|x|`` gives ``dist(0, W) >= -h_W(u)``.  In
quality terms ``Q in [-|x|, h_W(u)]`` whenever the origin is outside W.  For a
polytope the algorithm is finite and exact; for smooth sets it stops at the
requested gap.

If ``|x|`` reaches the zero tolerance the origin is (within tolerance) in W
and the corral seeds the hull-growth phase.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from gqjax import linalg_small
from gqjax.linalg_small import dot, sum_last, vecmat

CORRAL = 7  # d + 1 in 6-D


class DistanceState(NamedTuple):
    """Result of the distance phase for one grasp.

    Attributes:
      points: (7, 6) corral points.
      labels: pytree with leading axis 7, the points' oracle labels.
      weights: (7,) convex weights of ``x`` (zero off the corral).
      active: (7,) bool corral membership.
      x: (6,) current minimum-norm point estimate (a point of W).
      upper: scalar, best upper bound on Q seen (``min h_W(u)`` over queries).
      upper_dir: (6,) the direction that gave ``upper``.
      iterations: int32 major iterations used.
      converged: bool, the gap closed (origin outside, bounds final).
      inside: bool, ``|x| <= zero_tol``: origin in W within tolerance.
      stalled: bool, no progress was possible (duplicate or dependent point).
    """

    points: jax.Array
    labels: Any
    weights: jax.Array
    active: jax.Array
    x: jax.Array
    upper: jax.Array
    upper_dir: jax.Array
    iterations: jax.Array
    converged: jax.Array
    inside: jax.Array
    stalled: jax.Array


def min_norm_point(oracle, *, gap_tol, zero_tol, dup_tol, max_iters: int) -> DistanceState:
    """Run Wolfe's algorithm on one grasp's support oracle.

    Args:
      oracle: a support oracle (:mod:`gqjax.wrench.support`).
      gap_tol: ``q -> absolute gap`` at which the distance is final.
      zero_tol: ``|x|`` under which the origin counts as inside W.
      dup_tol: distance under which a support point repeats a corral point.
      max_iters: major-iteration limit (static).
    Returns:
      A :class:`DistanceState`.
    """
    dtype = oracle.dtype
    tiny = dup_tol
    u0 = jnp.zeros((6,), dtype).at[0].set(1.0)
    h0, p0, l0 = oracle.support(u0)
    points = jnp.zeros((CORRAL, 6), dtype).at[0].set(p0)
    label0 = oracle.empty_label()
    labels = jax.tree_util.tree_map(
        lambda e, v: jnp.zeros((CORRAL,) + e.shape, e.dtype).at[0].set(v), label0, l0)
    weights = jnp.zeros((CORRAL,), dtype).at[0].set(1.0)
    active = jnp.zeros((CORRAL,), bool).at[0].set(True)
    inf = jnp.asarray(jnp.inf, dtype)
    state = DistanceState(points, labels, weights, active, p0, inf, u0,
                          jnp.int32(0), jnp.bool_(False), jnp.bool_(False), jnp.bool_(False))

    def norm(v):
        return jnp.sqrt(dot(v, v))

    def minor_cycle(points, weights, active):
        """Restore the corral invariant after a point was added.

        Returns ``(w, act, x, ok)``; ``ok`` is False when rounding broke the
        step (the augmented corral was affinely dependent, or the line
        search emptied it), and the caller then keeps its previous state.
        """

        def cond(c):
            return ~c[3] & (c[4] < CORRAL + 1)

        def body(c):
            w, act, indep, _, k = c
            y, alpha, independent = linalg_small.affine_min_norm(points, act, tiny)
            indep = jnp.where(k == 0, independent, indep)
            interior = jnp.all(jnp.where(act, alpha > 0, True))
            # Line search from w towards alpha until the first weight hits 0.
            ratio = jnp.where(act & (alpha <= 0), w / jnp.where(act & (alpha <= 0), w - alpha, 1.0),
                              jnp.inf)
            drop = jnp.argmin(ratio)
            theta = jnp.clip(ratio[drop], 0.0, 1.0)
            w_line = w + theta * (alpha - w)
            w_line = jnp.where(act, jnp.maximum(w_line, 0.0), 0.0)
            act_line = act & (w_line > 0)
            act_line = act_line.at[drop].set(False)
            w_line = jnp.where(act_line, w_line, 0.0)
            w_line = w_line / jnp.maximum(sum_last(w_line), jnp.finfo(w.dtype).tiny)
            w_new = jnp.where(interior, jnp.where(act, alpha, 0.0), w_line)
            act_new = jnp.where(interior, act, act_line)
            return w_new, act_new, indep, interior | ~jnp.any(act_new), k + 1

        w, act, indep, _, _ = jax.lax.while_loop(
            cond, body, (weights, active, jnp.bool_(True), jnp.bool_(False), jnp.int32(0)))
        total = sum_last(jnp.where(act, w, 0.0))
        ok = indep & jnp.any(act) & (total > 0) & jnp.all(jnp.where(act, w >= 0, True))
        w = jnp.where(act, w, 0.0) / jnp.maximum(total, jnp.finfo(w.dtype).tiny)
        x = vecmat(w, points)
        return w, act, x, ok

    def cond(s: DistanceState):
        return ~(s.converged | s.inside | s.stalled) & (s.iterations < max_iters)

    def body(s: DistanceState):
        nx = norm(s.x)
        inside = nx <= zero_tol
        u = -s.x / jnp.where(nx > 0, nx, 1.0)
        h, p, lbl = oracle.support(u)
        better = h < s.upper
        upper = jnp.where(better, h, s.upper)
        upper_dir = jnp.where(better, u, s.upper_dir)
        lower = -nx
        tol_abs = gap_tol(lower)
        # A gap closed at upper >= 0 means |Q| <= tol: the origin is on W's
        # boundary to tolerance, reported as not force closure.
        converged = upper - lower <= tol_abs
        dist_to_corral = jnp.sqrt(dot(s.points - p, s.points - p))
        duplicate = jnp.any(s.active & (dist_to_corral <= dup_tol))
        # No improving point: for a polytope x is already the nearest point.
        no_progress = dot(p, s.x) >= dot(s.x, s.x) - 0.5 * tol_abs * nx
        stop = inside | converged | duplicate | no_progress
        slot = jnp.argmin(s.active)
        points = s.points.at[slot].set(p)
        labels = jax.tree_util.tree_map(lambda a, v: a.at[slot].set(v), s.labels, lbl)
        active = s.active.at[slot].set(True)
        weights = s.weights.at[slot].set(0.0)
        w, act, x, step_ok = minor_cycle(points, weights, active)
        # Wolfe's |x| decreases strictly in exact arithmetic; when rounding
        # stops it doing so (or breaks the step), x is optimal to rounding and
        # tied support points could otherwise make the corral cycle.
        no_decrease = (norm(x) >= nx) | ~step_ok
        stall = ~stop & no_decrease
        stop = stop | stall

        def pick(new, old):
            return jnp.where(stop, old, new)

        return DistanceState(
            points=jnp.where(stop, s.points, points),
            labels=jax.tree_util.tree_map(pick, labels, s.labels),
            weights=pick(w, s.weights),
            active=pick(act, s.active),
            x=pick(x, s.x),
            upper=upper,
            upper_dir=upper_dir,
            iterations=s.iterations + jnp.where(stop, 0, 1).astype(jnp.int32),
            converged=converged & ~inside,
            inside=inside,
            stalled=(duplicate | no_progress | stall) & ~inside & ~converged,
        )

    return jax.lax.while_loop(cond, body, state)

