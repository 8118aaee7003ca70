"""Contact planner vs random sampling (and a gradient-free optimiser) at equal compute.

For every object and setup (contacts m, cone), with compilation excluded from
every timing (each program runs once first):

* **planner** -- :func:`gqjax.plan.plan_contacts` (default ``method="bundle"``)
  with ``time_budget``; its wall time ``W`` (certification included) is the
  compute every baseline gets;
* **random** -- area-weighted random surface grasps scored by the same engine
  under the same model (exact cones exactly), drawn in batches for ``W``
  seconds on the same device;
* **adam** -- the previous planner (``method="adam"``) for ``W`` seconds
  (``--no-adam`` skips it);
* **anneal** -- simulated annealing on the surface (DexGraspNet's optimiser
  family), from the planner's screened seeds, given as many grasp
  evaluations as the planner spent (``--no-anneal`` skips it); its chains'
  best grasps are certified like the planner's.

Reported per method: best Q, the median Q of its best S distinct grasps
(S = the planner's seeds: what ``plan_contacts`` returns by default; for
random sampling its S best distinct draws), the top-100 median (median of
the 100 best distinct grasps), the force-closure rate, distinct force-closure grasps per second and distinct grasps per
second at or above the best random Q.  "Distinct": :func:`gqjax.plan.distinct_grasps`,
contacts matched under permutation, tolerance ``DISTINCT_TOL_REL`` (0.05) of
the object size.  Ratios: planned median / best random, planned best / best
random.

Objects: ``blob`` (a procedurally deformed icosphere, 0.1 m, 1280 faces,
non-convex: volume 0.81 of its hull; the outside-like mesh), the five
shared meshes (``../shared/meshes``, when present) and built-in objects.
The torque scale is ``"radius"`` (1 / the object's size about its centre
of mass), so Q is dimensionless and the object's units do not matter.

The hand planner (three-finger hand vs random hand poses, random closed
hands and random contacts at equal wall time) runs with ``--no-contacts``
(``--quick`` for CPU; see ``hand_main``), writing
results/planner_hand[_quick].json (``--name`` for another name).  "Random
closed hands" is GraspIt!'s random baseline
(:func:`gqjax.plan.sample_closed_hands`: the planner's initial wrist poses,
the open hand backed out of contact along its approach axis, every finger
closed until first contact), kept when valid (the planner's test) and in
force closure; per mesh its best and median FC Q, FC/s and distinct FC/s.
The hand rows also report the planned seeds' penetration (mm, exact distance,
all and valid seeds) and why invalid seeds fail (touch / penetration /
limits).

Usage:
  python benchmarks/bench_planner.py --quick          # CPU, blob, 3 contacts, ~5 min
  python benchmarks/bench_planner.py --gpu --budget 140   # device: all objects, 8192 seeds
  python benchmarks/bench_planner.py --meshes blob,lemon --setups 3:exact,4:8 --time 20
  python benchmarks/bench_planner.py --ceiling --time 5 --ceiling-factor 10
      # how high Q goes at all per object and setup (ceiling_setup):
      # results/planner_ceiling.json

Writes benchmarks/results/planner[_quick|_gpu].json (and $OUT/ when set).
"""

from __future__ import annotations

import argparse
import functools
import inspect
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from benchmarks.common import RESULTS, environment, write_result  # noqa: E402

import gqjax  # noqa: E402
from gqjax import defaults, hands
from gqjax.geometry import surface as surface_lib
from gqjax.plan import (DISTINCT_TOL_REL, ascent, distinct_grasps, local_surface,  # noqa: E402
                        plan_contacts, plan_hand, sample_closed_hands)
from gqjax.plan import contact_planner as CP  # noqa: E402
from gqjax.plan import hand_planner as HP  # noqa: E402

SHARED = ROOT.parent / "shared"
REAL_MESHES = ("bottle", "can", "cereal", "lemon", "milk")
BUILTIN = ("cylinder", "box", "capsule")
# Random draws kept for the distinct counts (best first): distinct_grasps is
# a host-side scan, and only the best grasps matter for the quality numbers
# (the JSON says when the count was capped by it).
RANDOM_KEEP = 16384
TOP = 100


def blob_mesh(size=0.1, subdivisions=3, seed=0, amplitude=0.3, frequency=3.5):
    """A non-convex, bunny-sized test object: an icosphere with six random
    plane waves on its radius, squashed to 1 : 0.75 : 0.6, scaled so its
    largest extent is ``size`` metres."""
    import trimesh

    ico = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    v = np.asarray(ico.vertices)
    rng = np.random.default_rng(seed)
    r = np.ones(len(v))
    for _ in range(6):
        k = rng.normal(size=3) * frequency
        r += amplitude / 3 * np.sin(v @ k + rng.uniform(0, 2 * np.pi))
    v = v * r[:, None] * np.array([1.0, 0.75, 0.6])
    v *= size / np.ptp(v, axis=0).max()
    return trimesh.Trimesh(v, ico.faces, process=True)


def prepared_objects(names):
    """``(F_pad, {name: prepared surface})``, every surface padded to one face
    count so that one compilation serves them all."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        raw = {n: load_object(n) for n in names}
        pre0 = {n: surface_lib.prepare_surface(raw[n]) for n in names}
        F = max(len(p.face_index) for p in pre0.values())
        F_pad = int(np.ceil(F / 256) * 256)
        return F_pad, {n: surface_lib.prepare_surface(raw[n], pad_faces_to=F_pad)
                       for n in names}


# bench_validate.py's box (10 x 6 x 6 cm), so both benchmarks' hand rows are
# about one object; "box" is the library's built-in 6 x 4 x 8 cm one.
VALIDATE_BOX = "box_10x6x6"


def load_object(name):
    if name == "blob":
        return blob_mesh()
    if name == VALIDATE_BOX:
        import trimesh

        return trimesh.creation.box(extents=(0.1, 0.06, 0.06))
    if name in surface_lib.BUILTIN_OBJECTS:
        return surface_lib.builtin_object(name)
    return str(SHARED / "meshes" / f"{name}.stl")


# ---------------------------------------------------------------------------
# Baselines
# ---------------------------------------------------------------------------

def random_search(pm, model, pen, m, batch, seconds, seed):
    """Random surface grasps for ``seconds`` (the screen program, value only)."""
    key = jax.random.PRNGKey(seed)
    # Committed like the planner's arguments, so the planner's compiled
    # screening program serves (see gqjax.plan.contact_planner.commit).
    surf, model, pen = CP.commit((pm.surface, model, pen))
    vals, pts, nrms, fs, n, n_fc = [], [], [], [], 0, 0
    t0 = time.perf_counter()
    trace_t, trace_best, best, best_feas = [], [], -np.inf, -np.inf
    while True:
        key, sub = jax.random.split(key)
        _, v, feas, p, nr, _ = ascent.screen(surf, model, pen, CP.commit(sub), n=batch, m=m,
                                             config=None)
        v = np.asarray(v, np.float64)
        v = np.where(np.isfinite(v), v, -np.inf)
        feas = np.asarray(feas, bool)
        n += len(v)
        n_fc += int((v > 0).sum())
        # keep the best RANDOM_KEEP so far
        vals.append(v)
        pts.append(np.asarray(p))
        nrms.append(np.asarray(nr))
        fs.append(feas)
        if sum(len(a) for a in vals) > 2 * RANDOM_KEEP:
            V, P, N, Fe = (np.concatenate(a) for a in (vals, pts, nrms, fs))
            o = np.argsort(-V, kind="stable")[:RANDOM_KEEP]
            vals, pts, nrms, fs = [V[o]], [P[o]], [N[o]], [Fe[o]]
        best = max(best, float(v.max()))
        best_feas = max(best_feas, float(np.max(np.where(feas, v, -np.inf))))
        el = time.perf_counter() - t0
        trace_t.append(el)
        trace_best.append(best)
        if el >= seconds:
            break
    V, P, N, Fe = (np.concatenate(a) for a in (vals, pts, nrms, fs))
    o = np.argsort(-V, kind="stable")[:RANDOM_KEEP]
    V, P, N, Fe = V[o], P[o], N[o], Fe[o]
    t1 = time.perf_counter()
    keep = distinct_grasps(P, CP.DISTINCT_TOL_REL * pm.size, mask=V > 0)
    dedup = time.perf_counter() - t1
    # "values" (the benchmark's random reference) ignore the planner's
    # minimum-separation constraint; "best_feasible" respects it.
    return {"values": V[keep], "points": P[keep], "normals": N[keep], "feasible": Fe[keep],
            "evaluated": n,
            "force_closure": n_fc, "time_s": trace_t[-1],
            "fc_rate": n_fc / n, "dedup_s": dedup, "distinct_fc": int(len(keep)),
            "distinct_capped": bool(len(V) >= RANDOM_KEEP), "best_feasible": best_feas,
            "trace_t": trace_t, "trace_best": trace_best}


@functools.partial(jax.jit, static_argnames=("config",))
def _anneal_step(x, face, J, bestJ, bestp, bestn, bestf, key, sigma, temp, surface, local, model,
                 pen, *, config):
    """One Metropolis step of every chain: tangent Gaussian move, local projection."""
    k1, k2 = jax.random.split(key)
    pr0, _ = jax.vmap(jax.vmap(
        lambda f, y: local_surface.project_local(surface, local, f, y, pen.offset)))(face, x)
    u = x - pr0.point
    u = u / jnp.maximum(jnp.linalg.norm(u, axis=-1, keepdims=True), 1e-30)
    z = jax.random.normal(k1, x.shape, x.dtype) * sigma
    z = z - jnp.sum(z * u, -1, keepdims=True) * u
    zl = jnp.linalg.norm(z, axis=-1, keepdims=True)
    lim = local.reach[face][..., None]
    z = z * jnp.where(zl > lim, lim / jnp.maximum(zl, 1e-30), 1.0)
    Jt, _, p, n, f, feas, anchor = ascent._objective(x + z, face, surface, local, model, pen,
                                                       config)[1]
    ok = jnp.log(jax.random.uniform(k2, J.shape, J.dtype)) < (Jt - J) / temp
    ok = ok & jnp.isfinite(Jt)
    w3 = ok[:, None, None]
    x, face, J = jnp.where(w3, anchor, x), jnp.where(ok[:, None], f, face), jnp.where(ok, Jt, J)
    better = Jt > bestJ
    b3 = better[:, None, None]
    return (x, face, J, jnp.where(better, Jt, bestJ), jnp.where(b3, p, bestp),
            jnp.where(b3, n, bestn), jnp.where(better[:, None], f, bestf))


_objective_jit = jax.jit(ascent._objective, static_argnames=("config",))


def anneal(pm, m, model, amodel, pen, local, S, evaluations, seed, config=None):
    """Simulated annealing of S chains for ``evaluations`` grasp evaluations.

    Start: the planner's kind of fresh seed (best of PLAN_SCREEN random
    grasps each).  Move: a tangent Gaussian displacement of every contact,
    sigma annealed geometrically from 0.1 to 0.005 of the size.  Temperature:
    geometric from 0.1 x the spread (IQR) of the starting objectives to
    1e-3 of that.  The chains' best grasps are de-duplicated and certified
    under ``model`` like the planner's.
    """
    surf = pm.surface
    dt = pm.dtype
    size = pm.size
    rng = np.random.default_rng(seed)
    src = ascent.RestartSource(surface=surf, model=amodel, pen=pen, m=m, S=S,
                               screen_factor=defaults.PLAN_SCREEN, elite_fraction=0.0,
                               sigma=0.0, reach=np.asarray(local.reach), key=jax.random.PRNGKey(seed),
                               config=config, size=size, rng=rng)
    t0 = time.perf_counter()
    x, f = src.fresh(S)
    x = jnp.asarray(x, dt)
    f = jnp.asarray(f, jnp.int32)
    J, _, p, n, f, _, anchor = _objective_jit(x, f, surf, local, amodel, pen, config=config)[1]
    x = anchor
    iters = max(int(evaluations - src.evaluations) // S - 1, 1)
    J0 = np.asarray(J)
    J0 = J0[np.isfinite(J0)]
    spread = float(np.subtract(*np.percentile(J0, [75, 25]))) if len(J0) else 1.0
    T0 = 0.1 * max(spread, 1e-6)
    key = jax.random.PRNGKey(seed + 7)
    bestJ, bestp, bestn, bestf = J, p, n, f
    for i in range(iters):
        frac = i / max(iters - 1, 1)
        sigma = 0.1 * size * (0.05 ** frac)
        temp = T0 * (1e-3 ** frac)
        key, sub = jax.random.split(key)
        x, f, J, bestJ, bestp, bestn, bestf = _anneal_step(
            x, f, J, bestJ, bestp, bestn, bestf, sub, jnp.asarray(sigma, dt),
            jnp.asarray(temp, dt), surf, local, amodel, pen, config=config)
    jax.block_until_ready(bestJ)
    evals = src.evaluations + S * (iters + 1)
    bj, bp, bn = np.asarray(bestJ), np.asarray(bestp), np.asarray(bestn)
    order = np.argsort(-np.where(np.isfinite(bj), bj, -np.inf), kind="stable")
    keep = order[distinct_grasps(bp[order], CP.DISTINCT_TOL_REL * size)]
    q = ascent.certify(bp[keep].astype(dt), bn[keep].astype(dt), model, config, 2 * S)
    return {"values": np.asarray(q.value, np.float64), "time_s": time.perf_counter() - t0,
            "evaluations": int(evals), "iterations": iters + 1}


# ---------------------------------------------------------------------------
# Summaries
# ---------------------------------------------------------------------------

def summarize(values, seconds, seeds, q_ref=None, fc_rate=None, extra=None):
    """Quality numbers of a method's distinct grasps (values sorted or not).

    ``median``: the median of the best ``seeds`` distinct grasps (what a
    planner with that many seeds returns by default); ``median_all``: of all
    of them; ``top100_median``: of the best 100.
    """
    v = np.sort(np.asarray(values, np.float64))[::-1]
    v = v[np.isfinite(v)]
    out = {"n_distinct": int(len(v)), "time_s": float(seconds)}
    out["best"] = float(v[0]) if len(v) else None
    out["median"] = float(np.median(v[:seeds])) if len(v) else None
    out["median_all"] = float(np.median(v)) if len(v) else None
    out["top100_median"] = float(np.median(v[:TOP])) if len(v) else None
    fc = int((v > 0).sum())
    out["distinct_fc"] = fc
    out["distinct_fc_per_s"] = fc / seconds if seconds > 0 else None
    out["fc_rate"] = float(fc_rate) if fc_rate is not None else (fc / len(v) if len(v) else None)
    if q_ref is not None and np.isfinite(q_ref):
        n_above = int((v >= q_ref).sum())
        out["distinct_at_or_above_random_best"] = n_above
        out["distinct_at_or_above_random_best_per_s"] = n_above / seconds
    if extra:
        out.update(extra)
    return out


def _ratio(a, b):
    return float(a / b) if a is not None and b is not None and b > 0 else None


def run_setup(name, pm, m, cone, args, plan_kw, seed):
    """All methods on one object and setup; returns the result row."""
    model = gqjax.GraspModel.for_mesh(pm.mesh, friction=args.friction, cone=cone,
                                      center=tuple(pm.center))
    amodel = ascent.resolve_ascent_model(model, "auto")
    size = pm.size
    pen, local = _penalties(pm)
    S = args.seeds
    row = {"mesh": name, "faces": int(len(pm.mesh.faces)), "size_m": size, "contacts": m,
           "cone": cone, "ascent_cone": amodel.cone}
    # -- warm-up (compiles excluded from timings) ------------------------------
    t_c = time.perf_counter()
    plan_contacts(pm, m, model, num_seeds=args.seeds, steps=2, key=seed, local_faces=local,
                  num_results=args.num_results)
    random_search(pm, model, pen, m, args.random_batch, 0.0, seed)
    if not args.no_adam:
        plan_contacts(pm, m, model, num_seeds=args.seeds, steps=1, key=seed, method="adam")
    if not args.no_anneal:
        anneal(pm, m, model, amodel, pen, local, args.seeds, 3 * args.seeds, seed)
    row["compile_s"] = time.perf_counter() - t_c
    # -- planner ---------------------------------------------------------------
    res = plan_contacts(pm, m, model, num_seeds=args.seeds, steps=args.steps, key=seed + 1,
                        time_budget=args.time, local_faces=local, num_results=args.num_results,
                        **plan_kw)
    W = res.wall_time
    v_plan = np.asarray(res.quality.value, np.float64)
    feas = np.asarray(res.feasible, bool)
    rnd = random_search(pm, model, pen, m, args.random_batch, W, seed + 2)
    rb = float(rnd["values"][0]) if len(rnd["values"]) else None
    row["random_best"] = rb
    row["planner"] = summarize(np.where(feas, v_plan, -np.inf), W, S, rb, extra={
        "evaluations": res.info["evaluations"], "runs": res.info["runs"],
        "steps_run": res.info["steps_run"], "candidates": res.info["candidates"],
        "seeds": args.seeds, "infeasible": int((~feas).sum()),
        "capped_by_num_results": bool(len(v_plan) >= args.num_results),
        "status_counts": {int(k): int(c) for k, c in zip(*np.unique(
            np.asarray(res.quality.status), return_counts=True))}})
    row["random"] = summarize(rnd["values"], rnd["time_s"], S, rb, fc_rate=rnd["fc_rate"], extra={
        "evaluated": rnd["evaluated"], "force_closure": rnd["force_closure"],
        "distinct_capped_at": RANDOM_KEEP if rnd["distinct_capped"] else None,
        "dedup_s": rnd["dedup_s"]})
    if args.throughput and seed == 0:
        # Throughput variant: no elite restarts (every run a fresh screened
        # seed), so runs end in different basins more often.
        rt = plan_contacts(pm, m, model, num_seeds=args.seeds, steps=args.steps, key=seed + 5,
                           time_budget=args.time, local_faces=local,
                           num_results=args.num_results, elite_fraction=0.0)
        vt = np.where(np.asarray(rt.feasible), np.asarray(rt.quality.value, np.float64), -np.inf)
        row["planner_no_elites"] = summarize(vt, rt.wall_time, S, rb, extra={
            "evaluations": rt.info["evaluations"], "runs": rt.info["runs"],
            "candidates": rt.info["candidates"], "elite_fraction": 0.0,
            "capped_by_num_results": bool(len(vt) >= args.num_results)})
    p = row["planner"]
    row["median_over_random_best"] = _ratio(p["median"], rb)
    row["best_over_random_best"] = _ratio(p["best"], rb)
    if not args.no_adam:
        ra = plan_contacts(pm, m, model, num_seeds=args.seeds, steps=100000, key=seed + 1,
                           method="adam", time_budget=W)
        va = np.asarray(ra.quality.value, np.float64)[np.asarray(ra.distinct)]
        row["adam"] = summarize(va, ra.wall_time, S, rb, extra={
            "evaluations": ra.info["evaluations"], "steps_run": ra.info["steps_run"]})
        row["planner_best_over_adam_best"] = _ratio(p["best"], row["adam"]["best"])
        row["planner_median_over_adam_median"] = _ratio(p["median"], row["adam"]["median"])
    if not args.no_anneal:
        sa = anneal(pm, m, model, amodel, pen, local, args.seeds, res.info["evaluations"],
                    seed + 3)
        row["anneal"] = summarize(sa["values"], sa["time_s"], S, rb, extra={
            "evaluations": sa["evaluations"], "iterations": sa["iterations"]})
        row["planner_best_over_anneal_best"] = _ratio(p["best"], row["anneal"]["best"])
        row["planner_median_over_anneal_median"] = _ratio(p["median"], row["anneal"]["median"])
    row["targets"] = {
        "median_ge_random_best": bool(row["median_over_random_best"] is not None
                                      and row["median_over_random_best"] >= 1.0),
        "best_ge_1.5x_random_best": bool(row["best_over_random_best"] is not None
                                          and row["best_over_random_best"] >= 1.5),
    }
    if "anneal" in row:
        a = row["anneal"]
        row["targets"]["beats_anneal"] = bool(
            a["best"] is not None and p["best"] >= a["best"] and p["median"] >= a["median"])
    return row


def print_table(rows, params):
    print(f"\n{params['device']}  dtype {params['dtype']}  mu={params['friction']}  "
          f"seeds {params['seeds']}  time per run {params['time']} s")
    hdr = (f"{'mesh':8s} {'m':>1s} {'cone':>5s} {'W(s)':>5s} | {'best':>6s} {'median':>6s} "
           f"{'top100':>6s} {'#dist':>5s} {'dFC/s':>7s} | {'rnd best':>8s} {'rnd t100':>8s} "
           f"{'rnd dFC/s':>9s} | {'med/rb':>6s} {'best/rb':>7s} | {'adam b':>6s} {'adam m':>6s} "
           f"| {'SA b':>6s} {'SA m':>6s}")
    print(hdr)
    print("-" * len(hdr))

    def f(x, w=6, d=4):
        return format(x, f"{w}.{d}f") if isinstance(x, (int, float)) else " " * (w - 1) + "-"

    for r in rows:
        p, rd = r["planner"], r["random"]
        a, s = r.get("adam", {}), r.get("anneal", {})
        print(f"{r['mesh']:8s} {r['contacts']:1d} {str(r['cone']):>5s} {p['time_s']:5.1f} | "
              f"{f(p['best'])} {f(p['median'])} {f(p['top100_median'])} {p['n_distinct']:5d} "
              f"{f(p['distinct_fc_per_s'], 7, 1)} | {f(rd['best'], 8)} {f(rd['top100_median'], 8)} "
              f"{f(rd['distinct_fc_per_s'], 9, 1)} | {f(r['median_over_random_best'], 6, 2)} "
              f"{f(r['best_over_random_best'], 7, 2)} | {f(a.get('best'))} {f(a.get('median'))} | "
              f"{f(s.get('best'))} {f(s.get('median'))}")


# ---------------------------------------------------------------------------
# Ceiling (--ceiling): how high Q goes at all, per object and setup
# ---------------------------------------------------------------------------

def _penalties(pm):
    """The planner's default penalties and local faces for ``pm`` (as plan_contacts)."""
    dt, size = pm.dtype, pm.size
    pen = CP.Penalties(offset=jnp.asarray(defaults.PLAN_OFFSET_REL * size, dt),
                       min_separation=jnp.asarray(CP.MIN_SEPARATION_REL * size, dt),
                       separation_weight=jnp.asarray(1.0, dt),
                       spheres=jnp.zeros((1, 4), dt), boxes=jnp.zeros((1, 2, 3), dt),
                       forbidden_weight=jnp.asarray(10.0, dt), size=pm.surface.size)
    local = local_surface.local_faces(pm, defaults.PLAN_LOCAL_FACES,
                                      offset=defaults.PLAN_OFFSET_REL * size)
    return pen, local


def _best_feasible(res):
    """(certified Q, points, normals) of the best feasible row of a PlanResult."""
    v = np.where(np.asarray(res.feasible, bool), np.asarray(res.quality.value, np.float64),
                 -np.inf)
    if not len(v) or not np.isfinite(v.max()):
        return None, None, None
    i = int(np.argmax(v))
    return float(v[i]), np.asarray(res.points[i]), np.asarray(res.normals[i])


def _trace_at(res, fractions=(0.1, 0.25, 0.5, 1.0)):
    """Best ascent-model value seen by the given fractions of the run's time."""
    t = np.asarray(res.history["time"])
    t = t - t[0]
    b = np.asarray(res.history["best_so_far"], np.float64)
    out = {}
    for f in fractions:
        i = int(np.searchsorted(t, f * t[-1], side="right")) - 1
        out[str(f)] = float(b[max(i, 0)])
    return out


def ceiling_setup(name, pm, m, cone, args, seed):
    """Estimate of the best Q reachable on one object and setup.

    With T = ``args.time`` (the benchmark's equal-time budget) and
    C = ``args.ceiling_factor`` x T:

    * ``random_equal_time``: random surface grasps for T seconds under the
      caller's model (the benchmark's reference, ``random_best``);
    * ``planner_long``: ``plan_contacts`` (defaults) for C/2 seconds;
    * ``random_refine``: random grasps scored by the ascent model for C/4
      seconds, the best ``seeds`` distinct ones ascended by ``plan_contacts``
      (``init_points``) for C/4 more; the pool's own best grasps certified
      under the caller's model count too.

    The ceiling is the best certified, feasible (minimum separation kept)
    Q of all of them; its contacts and a re-certification are recorded.
    """
    model = gqjax.GraspModel.for_mesh(pm.mesh, friction=args.friction, cone=cone,
                                      center=tuple(pm.center))
    amodel = ascent.resolve_ascent_model(model, "auto")
    amodel = CP.resolve_model(amodel, pm)
    pen, local = _penalties(pm)
    S, T = args.seeds, float(args.time)
    C = float(args.ceiling_factor) * T
    nr = args.num_results
    row = {"mesh": name, "faces": int(len(pm.mesh.faces)), "size_m": pm.size, "contacts": m,
           "cone": cone, "ascent_cone": amodel.cone, "equal_time_s": T, "ceiling_budget_s": C}
    t_c = time.perf_counter()
    plan_contacts(pm, m, model, num_seeds=S, steps=2, key=seed, local_faces=local,
                  num_results=nr)
    random_search(pm, model, pen, m, args.random_batch, 0.0, seed)
    if amodel.cone != model.cone:
        random_search(pm, amodel, pen, m, args.random_batch, 0.0, seed)
    row["compile_s"] = time.perf_counter() - t_c
    found = []                                   # (Q, method, points)

    # -- the benchmark's reference: random for T --------------------------------
    rnd = random_search(pm, model, pen, m, args.random_batch, T, seed + 2)
    rb = float(rnd["values"][0]) if len(rnd["values"]) else None
    row["random_equal_time"] = {"best": rb, "best_feasible": rnd["best_feasible"],
                                "evaluated": rnd["evaluated"], "time_s": rnd["time_s"]}
    if np.isfinite(rnd["best_feasible"]):
        i = int(np.argmax(np.where(rnd["feasible"], rnd["values"], -np.inf)))
        found.append((float(rnd["values"][i]), "random_equal_time", rnd["points"][i],
                      rnd["normals"][i]))

    # -- planner for C/2 ----------------------------------------------------------
    res = plan_contacts(pm, m, model, num_seeds=S, steps=10 ** 7, key=seed + 11,
                        time_budget=C / 2, local_faces=local, num_results=nr)
    q, pts, nrm = _best_feasible(res)
    row["planner_long"] = {"best": q, "time_s": res.wall_time,
                           "evaluations": res.info["evaluations"], "runs": res.info["runs"],
                           "ascent_best_so_far_at_time_fraction": _trace_at(res)}
    if q is not None:
        found.append((q, "planner_long", pts, nrm))

    # -- random pool for C/4 (ascent model), then refine its best for C/4 -----------
    pool = random_search(pm, amodel, pen, m, args.random_batch, C / 4, seed + 12)
    okp = np.nonzero(pool["feasible"])[0][:S]
    row["random_pool"] = {"evaluated": pool["evaluated"], "time_s": pool["time_s"],
                          "distinct_fc": pool["distinct_fc"],
                          "best_ascent_model": float(pool["values"][okp[0]]) if len(okp) else None}
    if len(okp):
        cq = ascent.certify(pool["points"][okp], pool["normals"][okp], model, None, 2 * nr)
        cv = np.where(np.isfinite(cq.value), np.asarray(cq.value, np.float64), -np.inf)
        j = int(np.argmax(cv))
        row["random_pool"]["best_certified"] = float(cv[j])
        found.append((float(cv[j]), "random_pool", pool["points"][okp[j]],
                      pool["normals"][okp[j]]))
        init = pool["points"][okp]
        if len(init) < S:
            init = np.concatenate([init, init[np.arange(S - len(init)) % len(init)]])
        ref = plan_contacts(pm, m, model, num_seeds=S, steps=10 ** 7, key=seed + 13,
                            time_budget=C / 4, local_faces=local, num_results=nr,
                            init_points=init)
        q, pts, nrm = _best_feasible(ref)
        row["random_refine"] = {"best": q, "time_s": ref.wall_time,
                                "evaluations": ref.info["evaluations"], "runs": ref.info["runs"]}
        if q is not None:
            found.append((q, "random_refine", pts, nrm))

    # -- the ceiling ---------------------------------------------------------------
    if found:
        qb, how, pb, nb = max(found, key=lambda f: f[0])
        # Re-certified at the recorded contacts and normals.
        rq = ascent.certify(np.asarray(pb)[None], np.asarray(nb)[None], model, None, 2 * nr)
        row["ceiling"] = {"value": qb, "method": how,
                          "points": np.asarray(pb, np.float64).tolist(),
                          "normals": np.asarray(nb, np.float64).tolist(),
                          "recertified": float(np.asarray(rq.value)[0])}
        row["ceiling_over_random_best"] = _ratio(qb, rb)
        row["target_1.5x_reachable"] = bool(rb is not None and rb > 0 and qb >= 1.5 * rb)
    return row


def ceiling_main(argv):
    ap = argparse.ArgumentParser(description="ceiling of Q per object and setup (--ceiling)")
    ap.add_argument("--ceiling", action="store_true")
    ap.add_argument("--meshes", default=None)
    ap.add_argument("--setups", default="3:8,4:8,3:exact,4:exact")
    ap.add_argument("--friction", type=float, default=0.5)
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--time", type=float, default=5.0,
                    help="the benchmark's equal-time budget T (random reference)")
    ap.add_argument("--ceiling-factor", type=float, default=10.0,
                    help="ceiling budget C = factor x T per object and setup")
    ap.add_argument("--num-results", type=int, default=None)
    ap.add_argument("--random-batch", type=int, default=None)
    ap.add_argument("--name", default="planner_ceiling")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    have_shared = (SHARED / "meshes").is_dir()
    names = (args.meshes.split(",") if args.meshes else
             ["blob"] + (list(REAL_MESHES) if have_shared else []) + list(BUILTIN))
    setups = [(int(a), "exact" if b == "exact" else int(b))
              for a, b in (s.split(":") for s in args.setups.split(","))]
    args.num_results = args.num_results or 4 * args.seeds
    args.random_batch = args.random_batch or defaults.PLAN_SCREEN * args.seeds
    F_pad, prepared = prepared_objects(names)
    env = environment()
    params = {"device": env["device"], "dtype": str(prepared[names[0]].dtype),
              "friction": args.friction, "seeds": args.seeds, "equal_time_s": args.time,
              "ceiling_factor": args.ceiling_factor,
              "ceiling_budget_s": args.ceiling_factor * args.time,
              "num_results": args.num_results, "random_batch": args.random_batch,
              "setups": [f"{a}:{b}" for a, b in setups], "norm": "l1",
              "torque_scale": "radius (1 / size about the centre of mass)",
              "distinct_tol_rel": defaults.DISTINCT_TOL_REL, "faces_padded_to": F_pad,
              "min_separation_rel": CP.MIN_SEPARATION_REL,
              "planner": {k: getattr(defaults, k) for k in dir(defaults)
                          if k.startswith("PLAN_") and k != "PLAN_BYTES_PER_SEED"}}
    print(f"{env['device']}: ceiling of {len(names)} objects x {len(setups)} setups, "
          f"T {args.time} s, C {args.ceiling_factor * args.time} s", flush=True)
    rows = []

    def result(partial):
        return {"benchmark": "bench_planner", "mode": "ceiling", "environment": env,
                "params": params, "results": rows, "partial": partial,
                "loadavg_end": _loadavg(), "total_wall_s": time.perf_counter() - t_start,
                "command": " ".join([Path(sys.argv[0]).name] + list(argv))}

    load0 = _loadavg()
    params["loadavg_start"] = load0
    for i, n in enumerate(names):
        for j, (m, cone) in enumerate(setups):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                row = ceiling_setup(n, prepared[n], m, cone, args, seed=1000 * i + 10 * j)
            row["loadavg"] = _loadavg()
            rows.append(row)
            write_result(args.name, result(True))
            c = row.get("ceiling", {})
            print(f"  {n} m={m} {cone}: random(T) {row['random_equal_time']['best']} | "
                  f"planner(C/2) {row['planner_long']['best']} | refine "
                  f"{row.get('random_refine', {}).get('best')} | ceiling {c.get('value')} "
                  f"({c.get('method')}) = {row.get('ceiling_over_random_best')} x random "
                  f"({time.perf_counter() - t_start:.0f} s)", flush=True)
    res = result(False)
    js = write_result(args.name, res)
    print(f"wrote {js}; total {res['total_wall_s']:.1f} s")
    return res


def _loadavg():
    try:
        return Path("/proc/loadavg").read_text().split()[:3]
    except OSError:
        return None


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--no-contacts" in argv:
        return hand_main(argv)
    if "--ceiling" in argv:
        return ceiling_main(argv)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="CPU run: blob, 3 contacts, exact and k=8")
    ap.add_argument("--gpu", action="store_true",
                    help="device scale: 8192 seeds, all objects, k=8 (the throughput setup)")
    ap.add_argument("--meshes", default=None, help="comma list (blob, shared names, built-ins)")
    ap.add_argument("--setups", default=None,
                    help="comma list of CONTACTS:CONE, e.g. 3:exact,3:8,4:exact,4:8")
    ap.add_argument("--friction", type=float, default=0.5)
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--steps", type=int, default=100000,
                    help="step cap (the time budget normally ends a run)")
    ap.add_argument("--time", type=float, default=None,
                    help="planner time budget per object and setup, s (baselines get the "
                         "planner's wall time)")
    ap.add_argument("--budget", type=float, default=None,
                    help="total wall-clock budget, s: --time is derived from it when not "
                         "given, and objects that no longer fit are skipped")
    ap.add_argument("--num-results", type=int, default=None,
                    help="distinct grasps the planner may return (default 4 x seeds; "
                         "8 x seeds with --gpu)")
    ap.add_argument("--random-batch", type=int, default=None)
    ap.add_argument("--no-adam", action="store_true", help="skip the previous (Adam) planner")
    ap.add_argument("--no-anneal", action="store_true", help="skip simulated annealing")
    ap.add_argument("--throughput", action="store_true",
                    help="also run the planner without elite restarts on the first object "
                         "and setup (distinct grasps/s); on by default with --gpu")
    ap.add_argument("--name", default=None, help="result name (default planner[_quick|_gpu])")
    ap.add_argument("--plan-kw", default="{}",
                    help='JSON dict of extra plan_contacts arguments for the planner run, '
                         'e.g. \'{"screen": 16}\' (recorded in params)')
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    import json
    plan_kw = json.loads(args.plan_kw)

    have_shared = (SHARED / "meshes").is_dir()
    if args.gpu:
        names = ["blob"] + (list(REAL_MESHES) if have_shared else list(BUILTIN))
        setups = "3:8"
        args.seeds = args.seeds or 8192
        # Room for every distinct grasp found, so the count is not capped.
        args.num_results = args.num_results or 8 * args.seeds
        args.no_adam = True
        args.throughput = True
    elif args.quick:
        names = ["blob"]
        setups = "3:exact,3:8"
        args.seeds = args.seeds or 64
    else:
        names = ["blob"] + (list(REAL_MESHES) if have_shared else []) + list(BUILTIN)
        setups = "3:exact,3:8,4:exact,4:8"
        args.seeds = args.seeds or 256
    if args.meshes:
        names = args.meshes.split(",")
    setups = [(int(a), "exact" if b == "exact" else int(b))
              for a, b in (s.split(":") for s in (args.setups or setups).split(","))]
    args.num_results = args.num_results or 4 * args.seeds
    # The planner's screening batch, so random sampling shares its program.
    args.random_batch = args.random_batch or defaults.PLAN_SCREEN * args.seeds
    legs = len(names) * len(setups)
    if args.time is None:
        if args.budget is not None:
            # per leg: planner + random (+ adam) of W each, anneal about W, compiles
            per = 2 + int(not args.no_adam) + int(not args.no_anneal)
            args.time = max(0.5 * args.budget / (legs * per), 1.0)
        else:
            args.time = 20.0 if args.quick else 10.0

    F_pad, prepared = prepared_objects(names)
    env = environment()
    print(f"{env['device']}: {len(names)} objects x {len(setups)} setups, seeds {args.seeds}, "
          f"{args.time:.1f} s per planner run", flush=True)
    tag = "_gpu" if args.gpu else ("_quick" if args.quick else "")

    def result(rows, skipped, partial=False):
        return {"benchmark": "bench_planner", "mode": tag.strip("_") or "full",
                "environment": env, "params": params, "results": rows,
                "skipped_for_budget": skipped, "partial": partial, "loadavg_end": _loadavg(),
                "total_wall_s": time.perf_counter() - t_start,
                "command": " ".join([Path(sys.argv[0]).name] + sys.argv[1:])}

    params = {"device": env["device"], "dtype": str(prepared[names[0]].dtype),
              "friction": args.friction, "seeds": args.seeds, "time": args.time,
              "steps_cap": args.steps, "num_results": args.num_results,
              "random_batch": args.random_batch, "setups": [f"{a}:{b}" for a, b in setups],
              "norm": "l1", "torque_scale": "radius (1 / size about the centre of mass)",
              "distinct_tol_rel": defaults.DISTINCT_TOL_REL, "faces_padded_to": F_pad,
              "top": TOP, "random_keep": RANDOM_KEEP,
              "planner": {k: getattr(defaults, k) for k in dir(defaults)
                          if k.startswith("PLAN_") and k != "PLAN_BYTES_PER_SEED"},
              "adam": not args.no_adam, "anneal": not args.no_anneal,
              "budget_s": args.budget, "plan_kw": plan_kw, "loadavg_start": _loadavg()}
    rows, skipped, cost = [], [], []
    for i, n in enumerate(names):
        for j, (m, cone) in enumerate(setups):
            el = time.perf_counter() - t_start
            # A setup seen before compiles nothing more: its cost is the
            # previous run's, compilation excluded (with the first setups'
            # compilations as the estimate for a new one).
            seen = (m, cone) in [(r["contacts"], r["cone"]) for r in rows]
            est = max(cost) if cost else 0.0
            if not seen and rows:
                est += max(r["compile_s"] for r in rows)
            if args.budget is not None and rows and el + est > args.budget:
                skipped.append(f"{n}:{m}:{cone}")
                continue
            t_row = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                row = run_setup(n, prepared[n], m, cone, args, plan_kw,
                                seed=1000 * i + 10 * j)
            row["loadavg"] = _loadavg()
            cost.append(time.perf_counter() - t_row - row["compile_s"])
            rows.append(row)
            # Written after every row, so a run cut short keeps what it did.
            write_result(args.name or f"planner{tag}", result(rows, skipped, partial=True))
            p = row["planner"]
            print(f"  {n} m={m} {cone}: planner best {p['best']:.4f} median {p['median']:.4f} "
                  f"| random best {row['random']['best']:.4f} | "
                  f"med/rb {row['median_over_random_best']} best/rb {row['best_over_random_best']} "
                  f"({time.perf_counter() - t_start:.0f} s)", flush=True)
    res = result(rows, skipped)
    js = write_result(args.name or f"planner{tag}", res)
    print_table(rows, params)
    if skipped:
        print(f"skipped (budget): {', '.join(skipped)}")
    print(f"wrote {js}; total {res['total_wall_s']:.1f} s")
    return res



# ---------------------------------------------------------------------------
# Hand planner (--no-contacts): the hand part of the previous benchmark,
# unchanged (three-finger hand vs random hand poses and random contacts at
# equal wall time; results/planner[_quick].json as before)
# ---------------------------------------------------------------------------

MAX_DEDUP = 4096


def _h_random_eval_fn(m, batch, config):
    """Random contact grasps: area-weighted surface points, smoothed normals."""
    @jax.jit
    def run(surface, model, key):
        pts, nrm, _ = surface_lib.sample_surface(surface, key, batch * m)
        pts, nrm = pts.reshape(batch, m, 3), nrm.reshape(batch, m, 3)
        q = gqjax.ferrari_canny(pts, nrm, model, config=config)
        v = jnp.where(jnp.isfinite(q.value), q.value, -jnp.inf)
        return v, q.force_closure, pts
    return run


def _h_random_hand_fn(config):
    """Random hand configurations scored like the planner's output (no gradient)."""
    @jax.jit
    def run(params, surface, grid, ha, mx, d0, model, w):
        one = functools.partial(HP._hand_one, surface, grid, ha, mx, d0, w)
        _, _, aux = jax.vmap(one)(params.pos, params.quat, params.u)
        q = gqjax.ferrari_canny(aux["point"], aux["normal"], model, config=config)
        v = jnp.where(jnp.isfinite(q.value), q.value, -jnp.inf)
        return v, aux["fit"], q.force_closure, aux["point"], aux["spheres"]
    return run


def _h_search_loop(draw, budget_s, size, keep_points):
    """Run ``draw(i) -> (values, ok, points)`` until ``budget_s`` (compiled before)."""
    best, n, n_ok = -np.inf, 0, 0
    trace_t, trace_best, vals, pts_ok = [], [], [], []
    t0 = time.perf_counter()
    i = 0
    while True:
        v, ok, pts = draw(i)
        v = np.asarray(v, np.float64)
        ok = np.asarray(ok, bool)
        i += 1
        n += len(v)
        n_ok += int(ok.sum())
        vo = np.where(ok, v, -np.inf)
        best = max(best, float(vo.max()))
        vals.append(vo)
        if keep_points and ok.any():
            pts_ok.append((vo[ok], np.asarray(pts)[ok]))
        el = time.perf_counter() - t0
        trace_t.append(el)
        trace_best.append(best)
        if el >= budget_s:
            break
    allv = np.concatenate(vals)
    out = {"best": best, "median": float(np.median(allv)), "evaluated": n,
           "force_closure": n_ok, "time_s": trace_t[-1], "fc_per_s": n_ok / trace_t[-1],
           "trace_t": trace_t, "trace_best": trace_best}
    if keep_points:
        if pts_ok:
            v = np.concatenate([a for a, _ in pts_ok])
            p = np.concatenate([b for _, b in pts_ok])
            order = np.argsort(-v)[:MAX_DEDUP]
            t1 = time.perf_counter()
            keep = distinct_grasps(p[order], DISTINCT_TOL_REL * size)
            out["dedup_s"] = time.perf_counter() - t1
            out["distinct"] = int(len(keep))
        else:
            out["distinct"], out["dedup_s"] = 0, 0.0
        out["distinct_per_s"] = out["distinct"] / out["time_s"]
    return out


def _h_random_search(prepared, model, m, budget_s, seed, run):
    """Random surface sampling for ``budget_s`` seconds."""
    keys = jax.random.split(jax.random.PRNGKey(seed), 100000)

    def draw(i):
        v, fc, pts = run(prepared.surface, model, keys[i])
        return v, fc, pts
    return _h_search_loop(draw, budget_s, prepared.size, keep_points=True)


def _h_random_hand_search(prepared, hand, model, S, budget_s, seed, run, grid, dt):
    """Random hand configurations (the planner's initial distribution) for ``budget_s``."""
    from mujoco import mjx

    ha = hands.hand_arrays(hand, dt)
    mx = hand.mjx_model
    d0 = mjx.make_data(mx)
    w = _h_hand_weights(prepared, hand, dt)
    tol = HP.penetration_tolerance(hand, prepared.size)

    def draw(i):
        pos, quat, u = HP.initial_configurations(prepared, hand, S, seed + i)
        params = HP.HandParams(pos=jnp.asarray((pos - prepared.center) / prepared.size, dt),
                               quat=jnp.asarray(quat, dt), u=jnp.asarray(u, dt))
        v, fit, fc, pts, spheres = run(params, prepared.surface, grid, ha, mx, d0, model, w)
        ok = np.asarray(fit) & np.asarray(fc)
        if ok.any():   # the planner's exact depth test, on the rare candidates' batches
            ok, _ = HP.exact_validity(prepared.surface, {"fit": ok, "spheres": spheres},
                                      ha.sphere_radius, tol)
        return v, ok, pts
    return _h_search_loop(draw, budget_s, prepared.size, keep_points=True)


def _h_closed_hand_search(prepared, hand, model, S, budget_s, seed, grid):
    """Random closed hands (:func:`gqjax.plan.sample_closed_hands`: the
    planner's initial wrist poses, the open hand backed out of contact, each
    finger closed to first contact) for ``budget_s``; ok = valid and force
    closure, as the planner's."""
    fc_vals = []

    def draw(i):
        r = sample_closed_hands(prepared, hand, model, num_samples=S, key=seed + i,
                                sdf_grid=grid)
        v = np.asarray(r.quality.value, np.float64)
        ok = np.asarray(r.force_closure, bool)
        fc_vals.append(v[ok])
        return np.where(np.isfinite(v), v, -np.inf), ok, r.points
    out = _h_search_loop(draw, budget_s, prepared.size, keep_points=True)
    fv = np.concatenate(fc_vals) if fc_vals else np.zeros(0)
    out["median_fc"] = float(np.median(fv)) if len(fv) else None
    out["fc_fraction"] = out["force_closure"] / max(out["evaluated"], 1)
    out["distinct_fc_per_s"] = out["distinct_per_s"]
    return out


def _h_penetration_mm(res):
    """Raw penetration (SDF grid, tolerance not subtracted) of the planned
    seeds, in mm: all seeds and the valid ones."""
    pd = np.asarray(res.penetration_depth, np.float64) * 1000.0
    valid = np.asarray(res.valid, bool)
    qs = (0.5, 0.9, 0.99, 1.0)

    def stats(x):
        if not len(x):
            return None
        return {"max": float(x.max()), "mean": float(x.mean()),
                **{f"q{int(100 * q)}": float(np.quantile(x, q)) for q in qs[:-1]},
                "over_1mm": int(np.sum(x > 1.0)), "count": int(len(x))}
    return {"all": stats(pd), "valid": stats(pd[valid])}


def _h_invalid_reasons(res, size):
    """Why seeds are not valid: how many fail the touch, the penetration and
    the limit tests (a seed may fail several)."""
    gap = np.max(np.abs(np.asarray(res.contact_gap, np.float64)), axis=1)
    pen = np.asarray(res.penetration, np.float64)
    lim = np.asarray(res.limit_violation, np.float64)
    return {"touch_fail": int(np.sum(gap > HP.CONTACT_TOL_REL * size)),
            "penetration_fail": int(np.sum(pen > 0)),
            "limit_fail": int(np.sum(lim > defaults.LIMIT_TOL_REL)),
            "max_gap_mm_median": float(np.median(gap) * 1000)}


def _h_hand_weights(prepared, hand, dt):
    size = prepared.size
    return HP.HandWeights(contact=jnp.asarray(1.0, dt), penetration=jnp.asarray(1.0, dt),
                          limits=jnp.asarray(1.0, dt),
                          contact_tol=jnp.asarray(HP.CONTACT_TOL_REL * size, dt),
                          penetration_tol=jnp.asarray(HP.penetration_tolerance(hand, size), dt))


def _h_summarize_plan(res, size, valid=None):
    v = np.asarray(res.quality.value, np.float64)
    ok = np.asarray(res.quality.force_closure, bool)
    if valid is not None:
        ok = ok & np.asarray(valid, bool)
    feas = np.asarray(getattr(res, "feasible", np.ones(len(v), bool)), bool)
    ok = ok & feas
    t0 = time.perf_counter()
    keep = distinct_grasps(np.asarray(res.points), DISTINCT_TOL_REL * size, mask=ok)
    t_dedup = time.perf_counter() - t0
    # Median over ALL seeds, counting a seed that is not a valid grasp as -inf
    # (the conservative reading of "planned median Q").
    v_ok = np.where((valid if valid is not None else feas) & np.isfinite(v), v, -np.inf)
    return {
        "best": float(np.max(v_ok)), "median": float(np.median(v_ok)),
        "median_unfiltered": float(np.median(v)),
        "fc_fraction": float(np.mean(np.asarray(res.quality.force_closure))),
        "valid_fraction": None if valid is None else float(np.mean(np.asarray(valid))),
        "fc_valid": int(ok.sum()), "distinct": int(len(keep)), "time_s": res.wall_time,
        "steps_run": int(len(res.history["time"])),
        "dedup_s": t_dedup, "distinct_per_s": len(keep) / res.wall_time,
        "distinct_per_s_incl_dedup": len(keep) / (res.wall_time + t_dedup),
        "median_valid": None if valid is None or not np.any(valid) else float(
            np.median(v[np.asarray(valid, bool)])),
        "status_counts": {int(k): int(c) for k, c in zip(*np.unique(
            np.asarray(res.quality.status), return_counts=True))},
    }


def _h_ratio(a, b):
    return float(a / b) if np.isfinite(a) and np.isfinite(b) and b > 0 else None


def hand_main(argv=None):
    ap = argparse.ArgumentParser(description="hand-planner benchmark (--no-contacts)",
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small CPU run (< 2 min)")
    ap.add_argument("--meshes", default=None, help="comma list (default: all available)")
    ap.add_argument("--contacts", type=int, default=3)
    ap.add_argument("--friction", type=float, default=0.5)
    ap.add_argument("--cone", default="8", help="'exact' or k edges")
    ap.add_argument("--seeds", type=int, default=None, help="contact-planner seeds")
    ap.add_argument("--steps", type=int, default=None, help="contact-planner steps")
    ap.add_argument("--hand-seeds", type=int, default=None)
    ap.add_argument("--hand-steps", type=int, default=None,
                    help="hand-planner steps (default: plan_hand's)")
    ap.add_argument("--random-batch", type=int, default=None)
    ap.add_argument("--no-contacts", action="store_true", help="hand planner only")
    ap.add_argument("--no-hand", action="store_true")
    ap.add_argument("--sdf-resolution", type=int, default=None)
    ap.add_argument("--budget", type=float, default=None,
                    help="total wall-clock budget in s (default 140 full, 110 quick); "
                         "planners get per-object time caps so the run ends in time")
    ap.add_argument("--name", default=None,
                    help="result name (default planner_hand[_quick])")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    loadavg_start = _loadavg()

    quick = args.quick
    seeds = args.seeds or (16 if quick else 4096)
    steps = args.steps if args.steps is not None else (20 if quick else 60)
    h_seeds = args.hand_seeds or (16 if quick else 4096)
    # The library's default steps: after 30-60 steps the fingertips of many
    # seeds have not settled on the surface yet.
    h_steps = (args.hand_steps if args.hand_steps is not None
               else inspect.signature(HP.plan_hand).parameters["steps"].default)
    batch = args.random_batch or max(seeds, h_seeds)
    sdf_res = args.sdf_resolution or (24 if quick else 40)
    budget = args.budget or (110.0 if quick else 140.0)
    cone = "exact" if args.cone == "exact" else int(args.cone)
    have_shared = (SHARED / "meshes").is_dir()
    if args.meshes:
        names = args.meshes.split(",")
    elif quick:
        names = ["lemon"] if have_shared else ["cylinder"]
    else:
        names = (list(REAL_MESHES) if have_shared else []) + list(BUILTIN)

    F_pad, prepared = prepared_objects(names)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        models = {n: gqjax.GraspModel.for_mesh(prepared[n].mesh, friction=args.friction, cone=cone,
                                               center=tuple(prepared[n].center)) for n in names}
    hand = hands.three_finger()
    m = args.contacts
    do_c, do_h = False, True   # contacts: the main benchmark above
    if do_h and m != hand.num_fingertips:
        m = hand.num_fingertips
    dt = prepared[names[0]].dtype
    run_random = _h_random_eval_fn(m, batch, None)
    run_rhand = _h_random_hand_fn(None)

    # -- compile everything once (excluded from timings) -----------------------
    t_c = time.perf_counter()
    n0 = names[0]
    jax.block_until_ready(run_random(prepared[n0].surface, models[n0], jax.random.PRNGKey(0)))
    if do_c:
        plan_contacts(prepared[n0], m, models[n0], num_seeds=seeds, steps=1, key=0)
    grids = {}
    if do_h:
        for n in names:
            grids[n] = prepared[n].sdf_grid(resolution=sdf_res)
        # Every object once, not only the first: a program that any object
        # still compiled inside a timed run would be charged to that run.
        for n in names:
            plan_hand(prepared[n], hand, models[n], num_seeds=h_seeds, steps=1, key=0,
                      sdf_grid=grids[n])
            _h_random_hand_search(prepared[n], hand, models[n], batch, 0.0, 0, run_rhand,
                                  grids[n], dt)
            _h_closed_hand_search(prepared[n], hand, models[n], batch, 0.0, 0, grids[n])
    compile_s = time.perf_counter() - t_c
    dev = environment()
    print(f"compiled in {compile_s:.1f} s on {dev['device']}", flush=True)

    # Per-object time caps so the whole run fits the budget: a contact plan
    # is followed by one random search of the same length, a hand plan by two
    # (random contacts, random hand poses); the 0.8 leaves room for
    # deduplication and host overhead.
    left = budget - (time.perf_counter() - t_start)
    legs_per_object = 2 * int(do_c) + 4 * int(do_h)
    legs = len(names) * legs_per_object
    cap = max(0.8 * left / max(legs, 1), 0.5)
    if quick:
        # Quick mode runs its few steps in full (its point is a meaningful
        # small result on a CPU, where compiles dominate the wall clock).
        cap = None

    rows, traces, skipped = [], {}, []
    per_object = (cap or 0.0) * legs_per_object
    for i, n in enumerate(names):
        # Keep the total inside the budget: skip what no longer fits.
        if rows and time.perf_counter() - t_start + per_object > budget:
            skipped.append(n)
            continue
        pm, model = prepared[n], models[n]
        row = {"mesh": n, "faces": len(pm.face_index), "watertight": pm.watertight,
               "size": pm.size}
        tr = {}
        if do_c:
            res = plan_contacts(pm, m, model, num_seeds=seeds, steps=steps, key=100 + i,
                                time_budget=cap)
            s = _h_summarize_plan(res, pm.size)
            rnd = _h_random_search(pm, model, m, res.wall_time, 200 + i, run_random)
            s["median_over_random_best"] = _h_ratio(s["median"], rnd["best"])
            s["best_over_random_best"] = _h_ratio(s["best"], rnd["best"])
            row["contact"] = s
            row["random_contacts"] = {k: v for k, v in rnd.items() if not k.startswith("trace")}
            tr.update({"contact_t": res.history["time"] - res.history["time"][0],
                       "contact_median": np.median(np.maximum.accumulate(
                           res.history["quality"], axis=0), axis=1),
                       "contact_best": res.history["best_so_far"],
                       "random_t": np.asarray(rnd["trace_t"]),
                       "random_best": np.asarray(rnd["trace_best"])})
        if do_h:
            hres = plan_hand(pm, hand, model, num_seeds=h_seeds, steps=h_steps, key=300 + i,
                             sdf_grid=grids[n], time_budget=cap)
            hs = _h_summarize_plan(hres, pm.size, valid=hres.valid)
            rnd_c = _h_random_search(pm, model, m, hres.wall_time, 400 + i, run_random)
            rnd_h = _h_random_hand_search(pm, hand, model, batch, hres.wall_time, 500 + i,
                                       run_rhand, grids[n], dt)
            rnd_ch = _h_closed_hand_search(pm, hand, model, batch, hres.wall_time, 600 + i,
                                           grids[n])
            hs["penetration_mm"] = _h_penetration_mm(hres)
            hs["invalid_reasons"] = _h_invalid_reasons(hres, pm.size)
            hs["fc_valid_fraction"] = hs["fc_valid"] / h_seeds
            hs["fc_per_s"] = hs["fc_valid"] / hres.wall_time
            hs["closed_random_hand_best_same_time"] = rnd_ch["best"]
            hs["best_over_closed_random_hand_best"] = _h_ratio(hs["best"], rnd_ch["best"])
            hs["median_over_closed_random_hand_best"] = _h_ratio(hs["median"], rnd_ch["best"])
            row["closed_random_hand"] = {k: v for k, v in rnd_ch.items()
                                         if not k.startswith("trace")}
            tr.update({"chand_t": np.asarray(rnd_ch["trace_t"]),
                       "chand_best": np.asarray(rnd_ch["trace_best"])})
            hs["random_contacts_best_same_time"] = rnd_c["best"]
            hs["random_hand_best_same_time"] = rnd_h["best"]
            hs["median_over_random_hand_best"] = _h_ratio(hs["median"], rnd_h["best"])
            hs["median_over_random_contacts_best"] = _h_ratio(hs["median"], rnd_c["best"])
            row["hand"] = hs
            row["random_hand"] = {k: v for k, v in rnd_h.items() if not k.startswith("trace")}
            row["random_contacts_hand_time"] = {k: v for k, v in rnd_c.items()
                                                if not k.startswith("trace")}
            hv = hres.history["valid"]
            hq = np.maximum.accumulate(np.where(hv, hres.history["quality"], -np.inf), axis=0)
            med = np.median(hq, axis=1)
            tr.update({"hand_t": hres.history["time"] - hres.history["time"][0],
                       "hand_median_valid": np.where(np.isfinite(med), med, np.nan),
                       "hand_valid": hv.mean(axis=1), "hand_best": hres.history["best_so_far"],
                       "rhand_t": np.asarray(rnd_h["trace_t"]),
                       "rhand_best": np.asarray(rnd_h["trace_best"])})
            if not do_c:
                tr.update({"random_t": np.asarray(rnd_c["trace_t"]),
                           "random_best": np.asarray(rnd_c["trace_best"])})
        rows.append(row)
        traces[n] = tr
        print(f"  {n}: done ({time.perf_counter() - t_start:.0f} s)", flush=True)

    tag = "_quick" if quick else ""
    png = RESULTS / (f"{args.name}_convergence.png" if args.name
                     else f"planner_hand{tag}_convergence.png")
    _h_plot(traces, png, m)
    if os.environ.get("OUT"):
        Path(os.environ["OUT"]).mkdir(parents=True, exist_ok=True)
        _h_plot(traces, Path(os.environ["OUT"]) / png.name, m)
    result = {
        "benchmark": "bench_planner", "mode": "quick" if quick else "full",
        "environment": dev,
        "params": {"contacts": m, "friction": args.friction, "cone": cone, "norm": "l1",
                   "torque_scale": "radius (about the centre of mass / centroid)",
                   "seeds": seeds, "steps": steps, "hand": "three_finger", "hand_seeds": h_seeds,
                   "hand_steps": h_steps, "random_batch": batch, "sdf_resolution": sdf_res,
                   "distinct_tol_rel": DISTINCT_TOL_REL, "faces_padded_to": F_pad,
                   "dtype": str(dt), "compile_s": compile_s, "budget_s": budget,
                   "per_run_time_cap_s": cap},
        "loadavg_start": loadavg_start, "loadavg_end": _loadavg(),
        "results": rows, "skipped_for_budget": skipped, "plot": str(png),
        "total_wall_s": time.perf_counter() - t_start,
    }
    js = write_result(args.name or f"planner_hand{tag}", result)
    _h_print_table(rows, result)
    if skipped:
        print(f"skipped (budget): {', '.join(skipped)}")
    print(f"wrote {js} and {png}; total {result['total_wall_s']:.1f} s")
    return result


def _h_plot(traces, path, m):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(traces)
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.3 * rows), squeeze=False)
    for ax, (name, tr) in zip(axes.ravel(), traces.items()):
        if "contact_t" in tr:
            ax.plot(tr["contact_t"], tr["contact_median"],
                    label="contacts: median of seeds' best Q")
            ax.plot(tr["contact_t"], tr["contact_best"], "--", label="contacts: best Q")
        ax.step(tr["random_t"], tr["random_best"], where="post", color="k", lw=1,
                label="random sampling: best Q")
        if "rhand_t" in tr:
            ax.step(tr["rhand_t"], np.where(np.isfinite(tr["rhand_best"]), tr["rhand_best"],
                                            np.nan), where="post", color="0.5", lw=1,
                    label="random 3-finger poses: best valid Q")
        if "chand_t" in tr:
            ax.step(tr["chand_t"], np.where(np.isfinite(tr["chand_best"]), tr["chand_best"],
                                            np.nan), where="post", color="tab:red", lw=1,
                    label="random closed 3-finger hands: best valid FC Q")
        if "hand_t" in tr:
            ax.plot(tr["hand_t"], tr["hand_median_valid"],
                    label="3-finger: median of seeds' best valid Q")
            ax.plot(tr["hand_t"], np.where(np.isfinite(tr["hand_best"]), tr["hand_best"], np.nan),
                    ":", label="3-finger: best valid Q")
        ax.set_title(name)
        ax.set_xlabel("wall-clock s (compiled)")
        ax.set_ylabel(f"signed Q ({m} contacts)")
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    axes.ravel()[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _h_f(x, fmt="7.4f"):
    return format(x, fmt) if isinstance(x, (int, float)) and x is not None and np.isfinite(x) \
        else format("-", ">" + fmt.split(".")[0])


def _h_print_table(rows, result):
    p = result["params"]
    print(f"\ndevice: {result['environment']['device']}  dtype {p['dtype']}  m={p['contacts']} "
          f"mu={p['friction']} cone={p['cone']}  contact {p['seeds']}x{p['steps']}  "
          f"hand {p['hand_seeds']}x{p['hand_steps']}  compile {p['compile_s']:.1f} s")
    print("contact planner vs random surface contacts (same wall clock):")
    hdr = (f"{'mesh':9s} {'t(s)':>6s} {'steps':>5s} {'best':>7s} {'median':>7s} "
           f"{'rnd best':>8s} {'med/rnd':>7s} {'FC%':>5s} {'dist/s':>8s} {'rnd d/s':>8s}")
    if any("contact" in r for r in rows):
        print(hdr)
        print("-" * len(hdr))
        for r in rows:
            if "contact" not in r:
                continue
            c, rnd = r["contact"], r["random_contacts"]
            print(f"{r['mesh']:9s} {c['time_s']:6.2f} {c['steps_run']:5d} {_h_f(c['best'])} "
                  f"{_h_f(c['median'])} {_h_f(rnd['best'], '8.4f')} "
                  f"{_h_f(c['median_over_random_best'], '7.2f')} {100 * c['fc_fraction']:5.1f} "
                  f"{c['distinct_per_s']:8.1f} {rnd['distinct_per_s']:8.1f}")
    if any("hand" in r for r in rows):
        print("three-finger hand planner vs random hand poses / random contacts (same wall clock):")
        hdr = (f"{'mesh':9s} {'t(s)':>6s} {'steps':>5s} {'valid%':>6s} {'median':>7s} "
               f"{'rnd hand':>8s} {'rnd cont':>8s} {'med/rH':>7s} {'med/rC':>7s} {'dist/s':>8s} "
               f"{'FC%':>5s} {'pen mm':>6s} {'cl best':>7s} {'cl med':>7s} {'cl FC/s':>7s} "
               f"{'cl d/s':>7s}")
        print(hdr)
        print("-" * len(hdr))
        for r in rows:
            if "hand" not in r:
                continue
            h = r["hand"]
            print(f"{r['mesh']:9s} {h['time_s']:6.2f} {h['steps_run']:5d} "
                  f"{100 * h['valid_fraction']:6.1f} {_h_f(h['median'])} "
                  f"{_h_f(h['random_hand_best_same_time'], '8.4f')} "
                  f"{_h_f(h['random_contacts_best_same_time'], '8.4f')} "
                  f"{_h_f(h['median_over_random_hand_best'], '7.2f')} "
                  f"{_h_f(h['median_over_random_contacts_best'], '7.2f')} "
                  f"{h['distinct_per_s']:8.1f} {100 * h['fc_fraction']:5.1f} "
                  f"{_h_f((h['penetration_mm']['valid'] or {}).get('max'), '6.3f')} "
                  + (f"{_h_f(r['closed_random_hand']['best'])} "
                     f"{_h_f(r['closed_random_hand']['median_fc'])} "
                     f"{r['closed_random_hand']['fc_per_s']:7.1f} "
                     f"{r['closed_random_hand']['distinct_per_s']:7.1f}"
                     if 'closed_random_hand' in r else ""))


if __name__ == "__main__":
    main()
