"""Hull-growth phase: grow an inner polytope of support points around the origin.

This is seed 000's PQHGWS (Algorithm 1, force-closure branch) driven by a
support function instead of a finite point list, i.e. the Expanding Polytope
Algorithm of GJK/EPA libraries (libccd, coal) in 6-D:

1. Start from a full-dimensional simplex of support points containing the
   origin (the distance phase's corral, completed along the directions it
   lacks).
2. Each step takes the facet ``F`` with the smallest score (its offset from
   the origin for Ferrari-Canny; ``offset / h_K(normal)`` for a task set K,
   seed 000 Eq. 8) and queries the support point ``s`` in its normal ``n``:

   * ``lower = score(F)``: the inner polytope P lies inside W, so no facet of
     W is nearer than P's nearest facet (seed 000 Lemma 2);
   * ``upper = min h_W(n) / h_K(n)`` over every normal queried so far;
   * stop when ``upper - lower <= tol`` or ``s`` adds nothing (for a finite
     point set: F's outside set is empty, and the value is exact);
   * else insert ``s`` beneath-beyond: drop the facets visible from ``s`` and
     cone each horizon ridge to ``s``.

Data layout.  Facets live in fixed-capacity buffers: 6 sorted vertex indices,
unit outward normal, offset, score, and the neighbour across each ridge (the
ridge opposite vertex j is shared with ``nb[f, j]``).  Slots of dropped
facets go on a free list and are reused.  New facets find their neighbours by
walking around each 4-vertex face of the horizon through the visible facets
(the link of a codimension-3 face of a 6-polytope is a cycle), which needs no
sorting or hashing.

Batching.  The loop runs over a whole chunk of grasps with an *unbatched*
predicate (``any(~done)``) and a vmapped step.  A vmapped ``while_loop``
would instead ``select`` every carried buffer between old and new state on
every iteration, so each step would cost the full facet buffer.  Here a
finished grasp's step writes nothing (its scatter indices point past the
buffers and are dropped), so a step costs the facet scan plus work
proportional to the horizon.

Buffers that overflow stop the grasp with ``CAPACITY`` and the bounds found
so far, which stay valid.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from gqjax import linalg_small
from gqjax.linalg_small import dot, matvec, vecmat

DIM = 6
# Walks around a horizon face cross at most this many visible facets; longer
# walks mean the facet graph is corrupted (flagged DEGENERATE).
MAX_WALK = 64


class HullSizes(NamedTuple):
    """Static buffer sizes of a hull-growth run."""

    max_iters: int
    facets: int
    vertices: int
    horizon: int
    visible: int


class HullTolerances(NamedTuple):
    """Absolute tolerances of one grasp (scalars, scaled by its wrench scale).

    ``tol_rel``, ``tol_floor`` and ``round_tol`` combine into the stopping
    gap ``max(tol_rel * max(|q|, tol_floor), round_tol)`` at estimate ``q``.
    """

    tol_rel: Any
    tol_floor: Any
    round_tol: Any
    vis_tol: Any
    dup_tol: Any
    flat_tol: Any


class HullState(NamedTuple):
    verts: jax.Array          # (V, 6)
    labels: Any               # pytree, leading axis V
    nv: jax.Array             # vertices in use
    fv: jax.Array             # (F, 6) int32 sorted vertex indices
    fn: jax.Array             # (F, 6) unit outward normals
    fo: jax.Array             # (F,) offsets n . v
    fs: jax.Array             # (F,) scores (offset / h_K(n))
    alive: jax.Array          # (F,) bool
    nb: jax.Array             # (F, 6) int32 neighbour across ridge opposite vertex j
    ridge_new: jax.Array      # (F, 6) int32 scratch: new facet coned on ridge (f, j)
    freelist: jax.Array       # (F,) int32 free slots in [0, nfree)
    nfree: jax.Array
    interior: jax.Array       # (6,) reference point strictly inside P
    upper: jax.Array
    upper_dir: jax.Array
    iterations: jax.Array
    done: jax.Array
    converged: jax.Array
    capacity: jax.Array
    degenerate: jax.Array
    live: jax.Array           # live facets
    peak_facets: jax.Array
    peak_horizon: jax.Array
    peak_visible: jax.Array


class HullResult(NamedTuple):
    """Outcome of hull growth for one grasp.

    Attributes:
      lower: certified lower bound (valid when ``origin_inside``).
      upper: upper bound ``min h_W(u)/h_K(u)`` over queried u.
      upper_dir: the direction that gave ``upper``.
      direction: (6,) normal of the final best facet.
      labels: pytree (7, ...) labels of the best facet's vertices (7th unused).
      weights: (7,) barycentric weights of the foot point on that facet.
      iterations, converged, capacity, degenerate, flat: diagnostics.
      origin_inside: every live facet offset was >= 0 at the end.
      peak_facets, peak_horizon, peak_visible: buffer high-water marks.
    """

    lower: jax.Array
    upper: jax.Array
    upper_dir: jax.Array
    direction: jax.Array
    labels: Any
    weights: jax.Array
    iterations: jax.Array
    converged: jax.Array
    capacity: jax.Array
    degenerate: jax.Array
    flat: jax.Array
    origin_inside: jax.Array
    peak_facets: jax.Array
    peak_horizon: jax.Array
    peak_visible: jax.Array


def gap_tol(tols: HullTolerances, q):
    """Absolute stopping gap at quality estimate ``q``."""
    return jnp.maximum(tols.tol_rel * jnp.maximum(jnp.abs(q), tols.tol_floor), tols.round_tol)


def ball_task(u):
    """Support of the unit ball: the Ferrari-Canny task set."""
    return jnp.ones((), u.dtype), u


def _first_true(mask: jax.Array, size: int, fill: int) -> jax.Array:
    """Indices of the first ``size`` True entries of a 1-D mask (pad ``fill``)."""
    pos = jnp.cumsum(mask.astype(jnp.int32)) - 1
    tgt = jnp.where(mask & (pos < size), pos, size)
    return jnp.full((size,), fill, jnp.int32).at[tgt].set(
        jnp.arange(mask.shape[0], dtype=jnp.int32), mode="drop")


def _ratio(h, hk):
    return jnp.where(hk > 0, h / jnp.where(hk > 0, hk, 1.0), jnp.inf)


def complete_simplex(oracle, dist, tols: HullTolerances, sizes: HullSizes, task: Callable):
    """Turn the distance phase's corral into a full 6-simplex of support points.

    Directions the corral does not span are filled by querying the support
    function on both sides; a direction where W has (almost) no extent makes
    W flat, and the grasp degenerate with ``Q <= min(h(d), h(-d))``.

    Returns:
      ``(verts (V,6), labels, count, upper, upper_dir, flat)``.
    """
    dtype = oracle.dtype
    V = sizes.vertices
    order = jnp.argsort(~dist.active, stable=True)
    count = jnp.sum(dist.active, dtype=jnp.int32)
    verts = jnp.zeros((V, DIM), dtype).at[:7].set(dist.points[order])
    verts = jnp.where((jnp.arange(V) < count)[:, None], verts, 0.0)
    labels = jax.tree_util.tree_map(
        lambda a: jnp.zeros((V,) + a.shape[1:], a.dtype).at[:7].set(a[order]), dist.labels)
    eye = jnp.eye(DIM, dtype=dtype)

    def add_direction(_, carry):
        verts, labels, count, upper, upper_dir, flat = carry
        need = (count < DIM + 1) & ~flat
        base = verts[0]
        emask = (jnp.arange(DIM + 1) > 0) & (jnp.arange(DIM + 1) < count)
        q, _, _ = linalg_small.masked_gram_schmidt(verts[:DIM + 1] - base, emask, tols.dup_tol)
        resid = eye - vecmat(matvec(q, eye), q)
        rn = jnp.sqrt(dot(resid, resid))
        k = jnp.argmax(rn)
        d = resid[k] / jnp.where(rn[k] > 0, rn[k], 1.0)
        hp, sp, lp = oracle.support(d)
        hm, sm, lm = oracle.support(-d)
        ext_p = dot(d, sp - base)
        ext_m = -dot(d, sm - base)
        for h_, d_ in ((hp, d), (hm, -d)):
            r_ = _ratio(h_, task(d_)[0])
            better = need & (r_ < upper)
            upper = jnp.where(better, r_, upper)
            upper_dir = jnp.where(better, d_, upper_dir)
        is_flat = jnp.maximum(ext_p, ext_m) <= tols.flat_tol
        use_p = ext_p >= ext_m
        s = jnp.where(use_p, sp, sm)
        lbl = jax.tree_util.tree_map(lambda a, b: jnp.where(use_p, a, b), lp, lm)
        add = need & ~is_flat
        idx = jnp.where(add, count, V)
        verts = verts.at[idx].set(s, mode="drop")
        labels = jax.tree_util.tree_map(lambda a, v: a.at[idx].set(v, mode="drop"), labels, lbl)
        return (verts, labels, count + add.astype(jnp.int32), upper, upper_dir,
                flat | (need & is_flat))

    # The distance phase's bound is h_W(u0) for a unit u0; against a task set
    # it bounds the ratio h_W / h_K, not h_W.
    upper0 = _ratio(dist.upper, task(dist.upper_dir)[0])
    verts, labels, count, upper, upper_dir, flat = jax.lax.fori_loop(
        0, DIM, add_direction,
        (verts, labels, count, upper0, dist.upper_dir, jnp.bool_(False)))
    return verts, labels, count, upper, upper_dir, flat


def _score(n, o, task):
    hk, _ = jax.vmap(task)(n)
    return _ratio(o, hk)


def init_state(oracle, dist, tols: HullTolerances, sizes: HullSizes, task: Callable, skip):
    """Initial simplex of one grasp (see :func:`complete_simplex`)."""
    dtype = oracle.dtype
    F = sizes.facets
    verts, labels, count, upper, upper_dir, flat = complete_simplex(oracle, dist, tols, sizes,
                                                                    task)
    # Facet j omits vertex j; its ridge opposite vertex i is shared with facet i.
    interior = jnp.mean(verts[:DIM + 1], axis=0)
    idx7 = jnp.arange(DIM + 1)
    simplex_fv = jnp.stack([jnp.concatenate([idx7[:j], idx7[j + 1:]])
                            for j in range(DIM + 1)]).astype(jnp.int32)
    fn0, fo0, ok0 = linalg_small.vmap_facet_normal(verts[simplex_fv], interior, tols.dup_tol)
    fs0 = _score(fn0, fo0, task)
    fv = jnp.zeros((F, DIM), jnp.int32).at[:DIM + 1].set(simplex_fv)
    nb = jnp.zeros((F, DIM), jnp.int32).at[:DIM + 1].set(simplex_fv)
    fn = jnp.zeros((F, DIM), dtype).at[:DIM + 1].set(fn0)
    fo = jnp.zeros((F,), dtype).at[:DIM + 1].set(fo0)
    fs = jnp.full((F,), jnp.inf, dtype).at[:DIM + 1].set(fs0)
    alive = jnp.zeros((F,), bool).at[:DIM + 1].set(True)
    freelist = jnp.arange(F, dtype=jnp.int32) + DIM + 1
    bad = flat | (count < DIM + 1) | ~jnp.all(ok0)
    state = HullState(
        verts=verts, labels=labels, nv=jnp.int32(DIM + 1), fv=fv, fn=fn, fo=fo, fs=fs,
        alive=alive, nb=nb, ridge_new=jnp.zeros((F, DIM), jnp.int32), freelist=freelist,
        nfree=jnp.int32(F - DIM - 1), interior=interior, upper=upper, upper_dir=upper_dir,
        iterations=jnp.int32(0), done=bad | skip, converged=jnp.bool_(False),
        capacity=jnp.bool_(False), degenerate=bad, live=jnp.int32(DIM + 1),
        peak_facets=jnp.int32(DIM + 1), peak_horizon=jnp.int32(0), peak_visible=jnp.int32(0))
    return state, flat, bad


def _walk_partners(fa, ridge, valid, visible, fv, nb, ridge_new):
    """Neighbouring new facets across each new ridge, by walking the horizon.

    New facet ``a`` is ``ridge[a] + {s}``; its ridge opposite ``ridge[a, i]``
    contains the 4-face ``K = ridge[a] - {ridge[a, i]}`` plus ``s``.  The
    other new facet on that ridge comes from the other horizon ridge
    containing K, found by rotating around K from ``fa[a]`` through visible
    facets until the next facet is not visible.

    Returns:
      ``(partner (H, 5) int32 new-facet index, ok)``.
    """
    H = ridge.shape[0]
    sub = jnp.array([[j for j in range(5) if j != i] for i in range(5)], jnp.int32)  # (5, 4)
    K = ridge[:, sub]                                   # (H, 5, 4)
    cur0 = jnp.broadcast_to(fa[:, None], (H, 5))
    cross0 = ridge                                      # cross away from ridge[a, i]
    done0 = ~jnp.broadcast_to(valid[:, None], (H, 5))
    partner0 = jnp.zeros((H, 5), jnp.int32)

    def cond(c):
        _, _, done, _, k = c
        return ~jnp.all(done) & (k < MAX_WALK)

    def body(c):
        cur, cross, done, partner, k = c
        cv = fv[cur]                                    # (H, 5, 6)
        pos = jnp.argmax(cv == cross[..., None], axis=-1)
        nxt = jnp.take_along_axis(nb[cur], pos[..., None], axis=-1)[..., 0]
        found = ~done & ~visible[nxt]
        hit = jnp.take_along_axis(ridge_new[cur], pos[..., None], axis=-1)[..., 0]
        in_k = jnp.any(cv[..., :, None] == K[..., None, :], axis=-1)   # (H, 5, 6)
        other = ~in_k & (cv != cross[..., None])
        keep = jnp.take_along_axis(cv, jnp.argmax(other, axis=-1)[..., None], axis=-1)[..., 0]
        step = ~done & ~found
        return (jnp.where(step, nxt, cur), jnp.where(step, keep, cross), done | found,
                jnp.where(found, hit, partner), k + 1)

    _, _, done, partner, _ = jax.lax.while_loop(
        cond, body, (cur0, cross0, done0, partner0, jnp.int32(0)))
    a = jnp.arange(H, dtype=jnp.int32)[:, None]
    ok = jnp.all(done) & jnp.all(jnp.where(valid[:, None], (partner != a) & (partner >= 0)
                                           & (partner < H), True))
    return partner, ok


def step(state: HullState, oracle, tols: HullTolerances, sizes: HullSizes, task: Callable):
    """One hull-growth iteration of one grasp (no writes once ``done``)."""
    F, V, H, VIS = sizes.facets, sizes.vertices, sizes.horizon, sizes.visible
    s = state
    score = jnp.where(s.alive, s.fs, jnp.inf)
    f = jnp.argmin(score).astype(jnp.int32)
    lo = score[f]
    u = s.fn[f]
    h, p, lbl = oracle.support(u)
    ratio = _ratio(h, task(u)[0])
    better = ~s.done & (ratio < s.upper)
    upper = jnp.where(better, ratio, s.upper)
    upper_dir = jnp.where(better, u, s.upper_dir)
    used_v = jnp.arange(V) < s.nv
    dp = s.verts - p
    duplicate = jnp.min(jnp.where(used_v, dot(dp, dp), jnp.inf)) <= tols.dup_tol ** 2
    # A support point that does not clear the visibility margin cannot be
    # inserted, so the facet is final to that margin.
    final_facet = (h - s.fo[f] <= tols.vis_tol) | duplicate
    # A final facet certifies convergence only when the gap it leaves is at
    # the margins' level; otherwise (the hull went wrong around repeated or
    # coplanar points) growth stalls, and the open gap is reported as such.
    gap = upper - lo
    closed = gap <= gap_tol(tols, lo) + tols.vis_tol + tols.dup_tol
    converged = (gap <= gap_tol(tols, lo)) | (final_facet & closed)
    stalled = final_facet & ~closed
    stop = converged | stalled | (s.iterations >= sizes.max_iters)

    # --- visible facets and the horizon -----------------------------------
    above = matvec(s.fn, p) - s.fo
    visible = s.alive & (above > tols.vis_tol)
    n_vis = jnp.sum(visible, dtype=jnp.int32)
    vis_list = _first_true(visible, VIS, F)
    vis_ok = jnp.arange(VIS) < n_vis
    vis_c = jnp.minimum(vis_list, F - 1)
    hz = vis_ok[:, None] & ~visible[s.nb[vis_c]]
    n_h = jnp.sum(hz, dtype=jnp.int32)
    hz_idx = _first_true(hz.reshape(-1), H, VIS * DIM)
    valid = jnp.arange(H) < n_h
    fa = jnp.where(valid, vis_list[jnp.minimum(hz_idx // DIM, VIS - 1)], 0)
    ja = jnp.where(valid, hz_idx % DIM, 0)

    # --- slots: reuse visible facets first, then pop the free list ---------
    a = jnp.arange(H, dtype=jnp.int32)
    pop = jnp.maximum(n_h - n_vis, 0)
    pop_pos = jnp.clip(s.nfree - 1 - (a - n_vis), 0, F - 1)
    slots = jnp.where(a < n_vis, vis_list[jnp.minimum(a, VIS - 1)], s.freelist[pop_pos])
    cap_hit = (n_vis > VIS) | (n_h > H) | (pop > s.nfree) | (s.nv >= V)

    # --- new facets ----------------------------------------------------------
    nv = s.nv
    keep = jnp.arange(DIM - 1)[None, :] + (jnp.arange(DIM - 1)[None, :] >= ja[:, None])
    fa_v = s.fv[fa]
    ridge = jnp.take_along_axis(fa_v, keep, axis=1)                       # (H, 5)
    new_fv = jnp.concatenate([ridge, jnp.full((H, 1), nv, jnp.int32)], axis=1)
    verts = s.verts.at[jnp.where(~s.done, nv, V)].set(p, mode="drop")
    n_new, o_new, ok_new = linalg_small.vmap_facet_normal(verts[new_fv], s.interior,
                                                          tols.dup_tol)
    s_new = _score(n_new, o_new, task)
    g = jnp.take_along_axis(s.nb[fa], ja[:, None], axis=1)[:, 0]
    kg = jnp.argmax(s.nb[g] == fa[:, None], axis=1).astype(jnp.int32)
    ridge_new = s.ridge_new.at[jnp.where(valid & ~s.done, fa, F), ja].set(a, mode="drop")
    partner, walk_ok = _walk_partners(fa, ridge, valid, visible, s.fv, s.nb, ridge_new)
    nb_new = jnp.concatenate([slots[partner], g[:, None]], axis=1)

    attempt = ~s.done & ~stop
    topology_ok = walk_ok & ~jnp.any(valid & ~ok_new) & (n_h > 0)
    do = attempt & ~cap_hit & topology_ok
    failed = attempt & ~do
    tgt = jnp.where(valid & do, slots, F)
    b = jnp.arange(VIS, dtype=jnp.int32)
    leftover = do & (b >= n_h) & (b < n_vis)
    lt = jnp.where(leftover, vis_list, F)
    push_pos = jnp.where(leftover, s.nfree + (b - n_h), F)
    n_left = jnp.maximum(n_vis - n_h, 0)
    done = s.done | stop | failed
    live = s.live + jnp.where(do, n_h - n_vis, 0)
    return HullState(
        verts=verts,
        labels=jax.tree_util.tree_map(
            lambda arr, v: arr.at[jnp.where(do, nv, V)].set(v, mode="drop"), s.labels, lbl),
        nv=nv + do.astype(jnp.int32),
        fv=s.fv.at[tgt].set(new_fv, mode="drop"),
        fn=s.fn.at[tgt].set(n_new, mode="drop"),
        fo=s.fo.at[tgt].set(o_new, mode="drop"),
        fs=s.fs.at[tgt].set(s_new, mode="drop"),
        alive=s.alive.at[lt].set(False, mode="drop").at[tgt].set(True, mode="drop"),
        nb=s.nb.at[tgt].set(nb_new, mode="drop").at[jnp.where(valid & do, g, F), kg].set(
            slots, mode="drop"),
        ridge_new=ridge_new,
        freelist=s.freelist.at[push_pos].set(vis_list, mode="drop"),
        nfree=s.nfree + jnp.where(do, n_left - pop, 0),
        interior=s.interior,
        upper=upper, upper_dir=upper_dir,
        iterations=s.iterations + do.astype(jnp.int32),
        done=done,
        converged=s.converged | (~s.done & converged),
        capacity=s.capacity | (failed & cap_hit),
        degenerate=s.degenerate | (failed & ~cap_hit) | (~s.done & stalled & ~converged),
        live=live,
        peak_facets=jnp.maximum(s.peak_facets, live),
        peak_horizon=jnp.maximum(s.peak_horizon, jnp.where(attempt, n_h, 0)),
        peak_visible=jnp.maximum(s.peak_visible, jnp.where(attempt, n_vis, 0)),
    )


def finalize(state: HullState, flat, bad, tols: HullTolerances, task: Callable) -> HullResult:
    """Certified bound and the optimum's support set of one grasp."""
    dtype = state.fo.dtype
    score = jnp.where(state.alive, state.fs, jnp.inf)
    f = jnp.argmin(score)
    lower = score[f]
    min_offset = jnp.min(jnp.where(state.alive, state.fo, jnp.inf))
    origin_inside = (min_offset >= 0) & ~bad
    direction = state.fn[f]
    fverts = state.verts[state.fv[f]]
    foot = lower * task(direction)[1]
    lam6 = linalg_small.barycentric(fverts, foot, tols.dup_tol)
    weights = jnp.concatenate([lam6, jnp.zeros((1,), dtype)])
    idx7 = jnp.concatenate([state.fv[f], state.fv[f][:1]])
    flabels = jax.tree_util.tree_map(lambda arr: arr[idx7], state.labels)
    return HullResult(
        lower=lower, upper=state.upper, upper_dir=state.upper_dir, direction=direction,
        labels=flabels, weights=weights, iterations=state.iterations,
        converged=state.converged & ~bad, capacity=state.capacity,
        degenerate=state.degenerate, flat=flat, origin_inside=origin_inside,
        peak_facets=state.peak_facets, peak_horizon=state.peak_horizon,
        peak_visible=state.peak_visible)


def _take(tree, idx):
    """Rows ``idx`` of a batched pytree (indices past the end clip to the last row)."""
    return jax.tree_util.tree_map(lambda a: jnp.take(a, idx, axis=0, mode="clip"), tree)


def _put(tree, idx, rows):
    """Scatter ``rows`` into a batched pytree at ``idx`` (out-of-range dropped)."""
    return jax.tree_util.tree_map(lambda a, r: a.at[idx].set(r, mode="drop"), tree, rows)


def hull_growth_batched(oracles, dist, tols: HullTolerances, sizes: HullSizes,
                        task: Callable | None = None, skip=None, *, lanes: int | None = None,
                        refill_every: int = 4) -> HullResult:
    """Grow every grasp's inner polytope until its bounds meet.

    Grasps that need hull growth (``~skip``) are queued and run on ``lanes``
    parallel lanes.  Every ``refill_every`` steps, finished lanes are
    harvested (their :class:`HullResult` written out) and refilled from the
    queue, so the work follows the mean iteration count rather than the
    slowest grasp of the batch, and the facet buffers exist only per lane.

    Args:
      oracles: batched support oracles (pytree with leading batch axis N).
      dist: batched :class:`gqjax.distance.DistanceState`.
      tols: batched :class:`HullTolerances`.
      sizes: static :class:`HullSizes`.
      task: per-grasp ``u -> (h_K(u), y_K(u))`` of the task set (shared by the
        batch), or None for the unit ball (Ferrari-Canny).
      skip: (N,) bool rows settled elsewhere (never queued).
      lanes: parallel lanes (static); default N.
      refill_every: steps between harvests (static).
    Returns:
      Batched :class:`HullResult` (skipped rows hold a not-converged result
      with ``origin_inside=False``).
    """
    task = ball_task if task is None else task
    N = dist.inside.shape[0]
    if skip is None:
        skip = jnp.zeros((N,), bool)
    L = int(min(lanes or N, N))
    K = int(max(1, min(L, (L + 1) // 2)))     # lanes harvested/refilled per round
    queue = _first_true(~skip, N, N)
    n_queue = jnp.sum(~skip, dtype=jnp.int32)

    def init_lanes(g):
        st, fl, bd = jax.vmap(lambda o, d, t, k: init_state(o, d, t, sizes, task, k))(
            _take(oracles, g), _take(dist, g), _take(tols, g), g >= N)
        return st, fl, bd

    # Every lane starts idle and the loop's refill fills it (K lanes a round),
    # so the program holds one copy of init_state: a second copy for an
    # initial fill made XLA's compile of the solver ~13% longer (16 grasps,
    # m=4, L1 k=8, CPU), while filling over two rounds delays half the lanes
    # by one round (``refill_every`` steps) once per batch.
    lane_g = jnp.full((L,), N, jnp.int32)
    shapes = jax.eval_shape(init_lanes, lane_g)
    st, flat, bad = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), shapes)
    st = st._replace(done=jnp.ones_like(st.done))       # idle lanes do no work
    lane_orc, lane_tol = _take(oracles, lane_g), _take(tols, lane_g)

    # The result buffer starts as "skipped" rows: not inside, not converged.
    # Only finalize's output structure is needed here: eval_shape traces it
    # without putting another copy of finalize into the program.
    template = jax.eval_shape(
        jax.vmap(lambda s_, f_, b_, t_: finalize(s_, f_, b_, t_, task)), st, flat, bad, lane_tol)
    results = jax.tree_util.tree_map(
        lambda a: jnp.zeros((N,) + a.shape[1:], a.dtype), template)
    results = results._replace(lower=jnp.full((N,), jnp.inf, results.lower.dtype),
                               upper=jnp.full((N,), jnp.inf, results.upper.dtype))
    head = jnp.int32(0)

    def advance(st, orc, tol):
        def one(_, x):
            return jax.vmap(lambda a, o, t: step(a, o, t, sizes, task))(x, orc, tol)
        return jax.lax.fori_loop(0, refill_every, one, st)

    def cond(c):
        return jnp.any(c[3] < N) | (c[4] < n_queue)

    def body(c):
        st, orc, tol, lane_g, head, results, flat, bad = c
        # Refill up to K idle lanes from the queue.
        idle = _first_true(lane_g >= N, K, L)
        t = jnp.arange(K, dtype=jnp.int32)
        take = (idle < L) & (head + t < n_queue)
        new_g = jnp.where(take, jnp.take(queue, head + t, mode="clip"), N)
        new_st, new_fl, new_bd = init_lanes(new_g)
        dst = jnp.where(take, idle, L)
        st = _put(st, dst, new_st)
        orc = _put(orc, dst, _take(oracles, new_g))
        tol = _put(tol, dst, _take(tols, new_g))
        flat = flat.at[dst].set(new_fl, mode="drop")
        bad = bad.at[dst].set(new_bd, mode="drop")
        lane_g = lane_g.at[dst].set(new_g, mode="drop")
        head = head + jnp.sum(take, dtype=jnp.int32)
        st = advance(st, orc, tol)
        # Harvest up to K finished lanes.
        finished = st.done & (lane_g < N)
        ids = _first_true(finished, K, L)
        fin = jax.vmap(lambda s_, f_, b_, t_: finalize(s_, f_, b_, t_, task))(
            _take(st, ids), _take(flat, ids), _take(bad, ids), _take(tol, ids))
        g_out = jnp.where(ids < L, jnp.take(lane_g, ids, mode="clip"), N)
        results = _put(results, g_out, fin)
        lane_g = lane_g.at[jnp.where(ids < L, ids, L)].set(N, mode="drop")
        return st, orc, tol, lane_g, head, results, flat, bad

    carry = (st, lane_orc, lane_tol, lane_g, head, results, flat, bad)
    carry = jax.lax.while_loop(cond, body, carry)
    return carry[5]
