"""Hull-growth phase: grow an inner polytope of support points around the origin.

This is seed 000's PQHGWS (Algorithm 1, force-closure branch) driven by a
support function instead of a finite point list, i.e. the Expanding Polytope
Algorithm of GJK/EPA libraries (libccd, coal) in 6-D:

1. Start from a full-dimensional simplex of support points containing the
   origin (the distance phase's corral, completed along the directions it
   lacks).
2. Each step takes the facet ``F`` with the smallest score (its offset from
   the origin for Ferrari-Canny; ``offset / h_K(normal)`` for a task set K,
   seed 000 Eq. 8), queries the support point ``s`` in its normal ``n``:

   * ``lower = score(F)``: the inner polytope P is inside W, so no facet of W
     is nearer than P's nearest facet (seed 000 Lemma 2);
   * ``upper = min h_W(n) / h_K(n)`` over every normal queried so far;
   * stop when ``upper - lower <= tol`` or ``s`` adds nothing (for a finite
     point set: F's outside set is empty, and the value is exact);
   * else insert ``s`` beneath-beyond: the facets visible from ``s`` (found by
     flooding from F through ridge adjacency, so rounding cannot make
     disconnected islands) are dropped and each horizon ridge is coned to
     ``s``.

Facets live in fixed-capacity buffers: each stores its 6 vertex indices (kept
sorted), unit outward normal, offset, score and the neighbour across each of
its 6 ridges (the ridge opposite vertex j is shared with ``nb[f, j]``).  New
facets find each other by sorting packed 4-vertex keys of their new ridges.
Buffers that overflow stop the loop with ``CAPACITY`` and the bounds found so
far, which stay valid.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from gqjax import linalg_small
from gqjax.linalg_small import dot, matvec, vecmat
from gqjax.distance import DistanceState

DIM = 6


class HullConfig(NamedTuple):
    """Static sizes and absolute tolerances of one hull-growth run.

    ``tol_rel``, ``tol_floor`` and ``round_tol`` combine into the stopping
    gap ``max(tol_rel * max(|q|, tol_floor), round_tol)`` at estimate ``q``.
    """

    tol_rel: Any
    tol_floor: Any
    round_tol: Any
    vis_tol: Any
    dup_tol: Any
    flat_tol: Any
    max_iters: int
    facets: int
    vertices: int
    horizon: int


class HullState(NamedTuple):
    verts: jax.Array          # (V, 6)
    labels: Any               # pytree, leading axis V
    nv: jax.Array             # int32 vertices in use
    fv: jax.Array             # (F, 6) int32 sorted vertex indices
    fn: jax.Array             # (F, 6) unit outward normals
    fo: jax.Array             # (F,) offsets n . v
    fs: jax.Array             # (F,) scores (offset / h_K(n))
    alive: jax.Array          # (F,) bool
    nb: jax.Array             # (F, 6) int32 neighbour across ridge opposite vertex j
    interior: jax.Array       # (6,) reference point strictly inside P
    upper: jax.Array
    upper_dir: jax.Array
    iterations: jax.Array
    done: jax.Array
    converged: jax.Array
    capacity: jax.Array
    degenerate: jax.Array
    best: jax.Array           # int32 facet with the smallest score at the end
    peak_facets: jax.Array    # int32 most live facets seen (capacity sizing)
    peak_horizon: jax.Array   # int32 largest horizon seen


class HullResult(NamedTuple):
    """Outcome of hull growth for one grasp.

    Attributes:
      lower: certified lower bound (valid when ``origin_inside``).
      upper: upper bound ``min h_W(u)/h_K(u)`` over queried u.
      direction: (6,) normal of the final best facet.
      labels: pytree (7, ...) labels of the best facet's vertices (7th unused).
      weights: (7,) barycentric weights of the foot point on the facet.
      iterations, converged, capacity, degenerate, flat: diagnostics.
      origin_inside: every facet offset was >= 0 at the end.
      peak_facets, peak_horizon: buffer high-water marks.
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


def gap_tol(cfg, q):
    """Absolute stopping gap at quality estimate ``q``."""
    return jnp.maximum(cfg.tol_rel * jnp.maximum(jnp.abs(q), cfg.tol_floor), cfg.round_tol)


def _ball_task(u):
    return jnp.ones((), u.dtype), u


def _pack4(a, b, c, d):
    a, b, c, d = (x.astype(jnp.uint32) for x in (a, b, c, d))
    return (a << 24) | (b << 16) | (c << 8) | d


def _first_true(mask: jax.Array, size: int, fill: int) -> jax.Array:
    """Indices of the first ``size`` True entries of a 1-D mask (pad ``fill``)."""
    pos = jnp.cumsum(mask) - 1
    tgt = jnp.where(mask & (pos < size), pos, size)
    return jnp.full((size,), fill, jnp.int32).at[tgt].set(
        jnp.arange(mask.shape[0], dtype=jnp.int32), mode="drop")


def complete_simplex(oracle, dist: DistanceState, cfg: HullConfig, task: Callable):
    """Turn the distance phase's corral into a full 6-simplex of support points.

    Directions the corral does not span are filled by querying the support
    function on both sides; a direction where W has (almost) no extent makes
    W flat, and the grasp degenerate with ``Q <= min(h(d), h(-d))``.

    Returns:
      ``(verts (V,6), labels, count, upper, upper_dir, flat)``.
    """
    dtype = oracle.dtype
    V = cfg.vertices
    order = jnp.argsort(~dist.active, stable=True)
    count = jnp.sum(dist.active).astype(jnp.int32)
    verts = jnp.zeros((V, DIM), dtype).at[:7].set(dist.points[order])
    verts = jnp.where((jnp.arange(V) < count)[:, None], verts, 0.0)
    labels = jax.tree_util.tree_map(
        lambda a: jnp.zeros((V,) + a.shape[1:], a.dtype).at[:7].set(a[order]), dist.labels)
    upper, upper_dir = dist.upper, dist.upper_dir
    flat = jnp.bool_(False)
    eye = jnp.eye(DIM, dtype=dtype)
    for _ in range(DIM):
        need = (count < DIM + 1) & ~flat
        base = verts[0]
        emask = (jnp.arange(DIM + 1) > 0) & (jnp.arange(DIM + 1) < count)
        q, _, _ = linalg_small.masked_gram_schmidt(verts[:DIM + 1] - base, emask, cfg.dup_tol)
        resid = eye - vecmat(matvec(q, eye), q)
        rn = jnp.sqrt(dot(resid, resid))
        k = jnp.argmax(rn)
        d = resid[k] / jnp.where(rn[k] > 0, rn[k], 1.0)
        hp, sp, lp = oracle.support(d)
        hm, sm, lm = oracle.support(-d)
        ext_p = dot(d, sp - base)
        ext_m = -dot(d, sm - base)
        hkp, _ = task(d)
        hkm, _ = task(-d)
        rp = jnp.where(hkp > 0, hp / jnp.where(hkp > 0, hkp, 1.0), jnp.inf)
        rm = jnp.where(hkm > 0, hm / jnp.where(hkm > 0, hkm, 1.0), jnp.inf)
        for r_, d_ in ((rp, d), (rm, -d)):
            better = need & (r_ < upper)
            upper = jnp.where(better, r_, upper)
            upper_dir = jnp.where(better, d_, upper_dir)
        is_flat = jnp.maximum(ext_p, ext_m) <= cfg.flat_tol
        use_p = ext_p >= ext_m
        s = jnp.where(use_p, sp, sm)
        lbl = jax.tree_util.tree_map(lambda a, b: jnp.where(use_p, a, b), lp, lm)
        add = need & ~is_flat
        idx = jnp.where(add, count, V)
        verts = verts.at[idx].set(s, mode="drop")
        labels = jax.tree_util.tree_map(lambda a, v: a.at[idx].set(v, mode="drop"), labels, lbl)
        count = count + add.astype(jnp.int32)
        flat = flat | (need & is_flat)
    return verts, labels, count, upper, upper_dir, flat


def hull_growth(oracle, dist: DistanceState, cfg: HullConfig,
                task: Callable | None = None, skip=False) -> HullResult:
    """Grow the inner polytope until the bounds meet (one grasp).

    Args:
      oracle: support oracle of W.
      dist: the distance phase's final state (its corral seeds the simplex).
      cfg: sizes and absolute tolerances.
      task: ``u -> (h_K(u), y_K(u))``, the task set's support value and
        maximiser; None for the unit ball (Ferrari-Canny).
      skip: bool; when True the loop starts finished (rows that the distance
        phase already settled cost no hull iterations).
    Returns:
      A :class:`HullResult`.
    """
    task = _ball_task if task is None else task
    dtype = oracle.dtype
    F, V, H = cfg.facets, cfg.vertices, cfg.horizon
    verts, labels, count, upper, upper_dir, flat = complete_simplex(oracle, dist, cfg, task)

    # Initial simplex: facet j omits vertex j; its ridge opposite vertex i is
    # shared with facet i.
    interior = jnp.mean(verts[:DIM + 1], axis=0)
    idx7 = jnp.arange(DIM + 1)
    simplex_fv = jnp.stack([jnp.concatenate([idx7[:j], idx7[j + 1:]]) for j in range(DIM + 1)])
    simplex_fv = simplex_fv.astype(jnp.int32)
    fn0, fo0, ok0 = linalg_small.vmap_facet_normal(verts[simplex_fv], interior, cfg.dup_tol)

    def score_of(n, o):
        hk, _ = jax.vmap(task)(n)
        return jnp.where(hk > 0, o / jnp.where(hk > 0, hk, 1.0), jnp.inf)

    fs0 = score_of(fn0, fo0)
    fv = jnp.zeros((F, DIM), jnp.int32).at[:DIM + 1].set(simplex_fv)
    nb = jnp.zeros((F, DIM), jnp.int32).at[:DIM + 1].set(simplex_fv)
    fn = jnp.zeros((F, DIM), dtype).at[:DIM + 1].set(fn0)
    fo = jnp.zeros((F,), dtype).at[:DIM + 1].set(fo0)
    fs = jnp.full((F,), jnp.inf, dtype).at[:DIM + 1].set(fs0)
    alive = jnp.zeros((F,), bool).at[:DIM + 1].set(True)
    bad_simplex = flat | (count < DIM + 1) | ~jnp.all(ok0)

    state = HullState(verts, labels, jnp.int32(DIM + 1), fv, fn, fo, fs, alive, nb, interior,
                      upper, upper_dir, jnp.int32(0), bad_simplex | skip, jnp.bool_(False),
                      jnp.bool_(False), bad_simplex, jnp.int32(0), jnp.int32(DIM + 1),
                      jnp.int32(0))

    def cond(s: HullState):
        return ~s.done

    def body(s: HullState):
        score = jnp.where(s.alive, s.fs, jnp.inf)
        f = jnp.argmin(score).astype(jnp.int32)
        lo = score[f]
        u = s.fn[f]
        h, p, lbl = oracle.support(u)
        hk, _ = task(u)
        ratio = jnp.where(hk > 0, h / jnp.where(hk > 0, hk, 1.0), jnp.inf)
        better = ratio < s.upper
        upper = jnp.where(better, ratio, s.upper)
        upper_dir = jnp.where(better, u, s.upper_dir)
        used_v = jnp.arange(V) < s.nv
        dmin = jnp.min(jnp.where(used_v, dot(s.verts - p, s.verts - p), jnp.inf))
        duplicate = dmin <= cfg.dup_tol ** 2
        # A support point that does not clear the visibility margin cannot be
        # inserted, so the facet is final to that margin.
        final_facet = (h - s.fo[f] <= cfg.vis_tol) | duplicate
        converged = (upper - lo <= gap_tol(cfg, lo)) | final_facet
        out_of_iters = s.iterations >= cfg.max_iters
        stop = converged | out_of_iters

        # --- visible region: flood from f through adjacency -------------------
        cand = s.alive & (matvec(s.fn, p) - s.fo > cfg.vis_tol)
        vis0 = jnp.zeros((F,), bool).at[f].set(True) & cand

        def vcond(c):
            return c[1]

        def vbody(c):
            vis, _ = c
            grown = cand & (vis | jnp.any(vis[s.nb], axis=1))
            return grown, jnp.any(grown != vis)

        visible, _ = jax.lax.while_loop(vcond, vbody, (vis0, jnp.bool_(True)))

        # --- horizon ridges ----------------------------------------------------
        hz = visible[:, None] & ~visible[s.nb]
        n_h = jnp.sum(hz).astype(jnp.int32)
        flat_idx = _first_true(hz.reshape(-1), H, F * DIM)
        valid = jnp.arange(H) < n_h
        fa = jnp.where(valid, flat_idx // DIM, 0)
        ja = jnp.where(valid, flat_idx % DIM, 0)
        free = ~s.alive | visible
        slots = _first_true(free, H, F)
        enough_slots = jnp.sum(free) >= n_h
        cap_hit = (n_h > H) | ~enough_slots | (s.nv >= V)

        nv = s.nv
        keep = jnp.arange(DIM - 1)[None, :] + (jnp.arange(DIM - 1)[None, :] >= ja[:, None])
        ridge = jnp.take_along_axis(s.fv[fa], keep, axis=1)            # (H, 5)
        new_fv = jnp.concatenate([ridge, jnp.full((H, 1), nv, jnp.int32)], axis=1)
        verts = s.verts.at[jnp.minimum(nv, V - 1)].set(
            jnp.where(nv < V, p, s.verts[jnp.minimum(nv, V - 1)]))
        n_new, o_new, ok_new = linalg_small.vmap_facet_normal(verts[new_fv], s.interior,
                                                              cfg.dup_tol)
        degenerate_new = jnp.any(valid & ~ok_new)
        s_new = score_of(n_new, o_new)
        g = jnp.take_along_axis(s.nb[fa], ja[:, None], axis=1)[:, 0]   # (H,)
        kg = jnp.argmax(s.nb[g] == fa[:, None], axis=1).astype(jnp.int32)

        # --- adjacency among new facets via sorted ridge keys -------------------
        r = ridge
        sub = [(1, 2, 3, 4), (0, 2, 3, 4), (0, 1, 3, 4), (0, 1, 2, 4), (0, 1, 2, 3)]
        keys = jnp.stack([_pack4(r[:, a], r[:, b], r[:, c], r[:, d]) for a, b, c, d in sub],
                         axis=1)                                           # (H, 5)
        keys = jnp.where(valid[:, None], keys, jnp.uint32(0xFFFFFFFF))
        order = jnp.argsort(keys.reshape(-1))
        ks = keys.reshape(-1)[order]
        e1, e2 = order[0::2], order[1::2]
        pair_valid = jnp.arange(H * (DIM - 1) // 2) < (n_h * (DIM - 1)) // 2
        matched = jnp.all(jnp.where(pair_valid, ks[0::2] == ks[1::2], True))
        topology_ok = matched & ((n_h * (DIM - 1)) % 2 == 0)
        a1, i1 = e1 // (DIM - 1), e1 % (DIM - 1)
        a2, i2 = e2 // (DIM - 1), e2 % (DIM - 1)
        nb_new = jnp.zeros((H, DIM), jnp.int32).at[:, DIM - 1].set(g)
        tgt_a1 = jnp.where(pair_valid, a1, H)
        tgt_a2 = jnp.where(pair_valid, a2, H)
        nb_new = nb_new.at[tgt_a1, i1].set(slots[a2], mode="drop")
        nb_new = nb_new.at[tgt_a2, i2].set(slots[a1], mode="drop")

        insert_ok = ~cap_hit & topology_ok & ~degenerate_new & (n_h > 0)
        do_insert = ~stop & insert_ok
        tgt = jnp.where(valid & do_insert, slots, F)
        fv = s.fv.at[tgt].set(new_fv, mode="drop")
        fn = s.fn.at[tgt].set(n_new, mode="drop")
        fo = s.fo.at[tgt].set(o_new, mode="drop")
        fs = s.fs.at[tgt].set(s_new, mode="drop")
        nb = s.nb.at[tgt].set(nb_new, mode="drop")
        g_tgt = jnp.where(valid & do_insert, g, F)
        nb = nb.at[g_tgt, kg].set(slots, mode="drop")
        alive = jnp.where(do_insert, s.alive & ~visible, s.alive)
        alive = alive.at[tgt].set(True, mode="drop")
        labels = jax.tree_util.tree_map(
            lambda a, v: a.at[jnp.where(do_insert, nv, V)].set(v, mode="drop"), s.labels, lbl)

        failed = ~stop & ~insert_ok
        done = stop | failed
        return HullState(
            verts=jnp.where(do_insert, verts, s.verts), labels=labels,
            nv=nv + do_insert.astype(jnp.int32), fv=fv, fn=fn, fo=fo, fs=fs, alive=alive, nb=nb,
            interior=s.interior, upper=upper, upper_dir=upper_dir,
            iterations=s.iterations + do_insert.astype(jnp.int32),
            done=done, converged=converged,
            capacity=failed & cap_hit,
            degenerate=s.degenerate | (failed & ~cap_hit),
            best=f,
            peak_facets=jnp.maximum(s.peak_facets, jnp.sum(alive).astype(jnp.int32)),
            peak_horizon=jnp.maximum(s.peak_horizon, jnp.where(stop, 0, n_h)))

    final = jax.lax.while_loop(cond, body, state)

    # Certified lower bound and the optimum's support set.
    score = jnp.where(final.alive, final.fs, jnp.inf)
    f = jnp.argmin(score)
    lower = score[f]
    min_offset = jnp.min(jnp.where(final.alive, final.fo, jnp.inf))
    origin_inside = (min_offset >= 0) & ~bad_simplex
    direction = final.fn[f]
    fverts = final.verts[final.fv[f]]
    _, yk = task(direction)
    foot = lower * yk
    lam6 = linalg_small.barycentric(fverts, foot, cfg.dup_tol)
    weights = jnp.concatenate([lam6, jnp.zeros((1,), dtype)])
    idx7 = jnp.concatenate([final.fv[f], final.fv[f][:1]])
    flabels = jax.tree_util.tree_map(lambda a: a[idx7], final.labels)
    return HullResult(lower=lower, upper=final.upper, upper_dir=final.upper_dir,
                      direction=direction, labels=flabels, weights=weights,
                      iterations=final.iterations, converged=final.converged & ~bad_simplex,
                      capacity=final.capacity, degenerate=final.degenerate, flat=flat,
                      origin_inside=origin_inside, peak_facets=final.peak_facets,
                      peak_horizon=final.peak_horizon)
