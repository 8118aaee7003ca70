"""Benchmark of the differentiable grasp planners against random surface sampling.

For every object (the five real meshes in ../shared/meshes when present, and
procedural ones):

* contact-level planner (:func:`gqjax.plan.plan_contacts`): planned best and
  median Q over all seeds, against the best Q that random surface sampling
  (area-weighted on the device, scored by the batched engine) finds in the
  SAME wall-clock time, measured in the same run;
* hand-level planner (:func:`gqjax.plan.plan_hand`) with the built-in
  three-finger gripper: distinct valid force-closure grasps per second and
  the median Q over ALL seeds (a seed that is not a valid grasp counts as
  -inf), against the best VALID grasp of random hand poses (the planner's
  own initial distribution, scored by the same penalties and engine) and the
  best random surface contacts (no hand), each in the same wall-clock time;
* distinct force-closure grasps per second for both planners (rule:
  :func:`gqjax.plan.distinct_grasps`, contacts matched under permutation,
  tolerance ``DISTINCT_TOL_REL * size``);
* a convergence plot (PNG) of the planners' median and best quality over
  time with the random search's best-so-far beside them.

Compilation is excluded from every timing: each program is run once first
(all meshes are padded to one face count, and SDF grids share one shape, so
one compilation serves every object).

Each planner call is capped (``time_budget``) so the whole run fits
``--budget`` seconds (default 140 s full, 110 s quick) including compiles.

Usage:
  python benchmarks/bench_planner.py --quick      # CPU, < 2 min
  python benchmarks/bench_planner.py              # full mode (GPU, <= 150 s)

Writes benchmarks/results/planner[_quick].json (and $OUT/ when set) and
planner_convergence[_quick].png.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import functools  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from benchmarks.common import RESULTS, environment, write_result  # noqa: E402

import gqjax  # noqa: E402
from gqjax import hands, surface as surface_lib  # noqa: E402
from gqjax.plan import DISTINCT_TOL_REL, distinct_grasps, plan_contacts, plan_hand  # noqa: E402
from gqjax.plan import hand_planner as HP  # noqa: E402

SHARED = ROOT.parent / "shared"
REAL_MESHES = ("bottle", "can", "cereal", "lemon", "milk")
PROCEDURAL = ("cylinder", "box", "capsule")
# Random grasps deduplicated per search (best first): distinct_grasps is a
# host loop, and only the best few thousand matter for the count.
MAX_DEDUP = 4096


def load_object(name):
    if name in surface_lib.BUILTIN_OBJECTS:
        return surface_lib.builtin_object(name)
    return str(SHARED / "meshes" / f"{name}.stl")


def _random_eval_fn(m, batch, config):
    """Random contact grasps: area-weighted surface points, smoothed normals."""
    @jax.jit
    def run(surface, model, key):
        pts, nrm, _ = surface_lib.sample_surface(surface, key, batch * m)
        pts, nrm = pts.reshape(batch, m, 3), nrm.reshape(batch, m, 3)
        q = gqjax.ferrari_canny(pts, nrm, model, config=config)
        v = jnp.where(jnp.isfinite(q.value), q.value, -jnp.inf)
        return v, q.force_closure, pts
    return run


def _random_hand_fn(config):
    """Random hand configurations scored like the planner's output (no gradient)."""
    @jax.jit
    def run(params, surface, grid, ha, mx, d0, model, w):
        one = functools.partial(HP._hand_one, surface, grid, ha, mx, d0, w)
        _, valid, aux = jax.vmap(one)(params.pos, params.quat, params.u)
        q = gqjax.ferrari_canny(aux["point"], aux["normal"], model, config=config)
        v = jnp.where(jnp.isfinite(q.value), q.value, -jnp.inf)
        return v, valid, q.force_closure, aux["point"]
    return run


def _search_loop(draw, budget_s, size, keep_points):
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


def random_search(prepared, model, m, budget_s, seed, run):
    """Random surface sampling for ``budget_s`` seconds."""
    keys = jax.random.split(jax.random.PRNGKey(seed), 100000)

    def draw(i):
        v, fc, pts = run(prepared.surface, model, keys[i])
        return v, fc, pts
    return _search_loop(draw, budget_s, prepared.size, keep_points=True)


def random_hand_search(prepared, hand, model, S, budget_s, seed, run, grid, dt):
    """Random hand configurations (the planner's initial distribution) for ``budget_s``."""
    from mujoco import mjx

    ha = hands.hand_arrays(hand, dt)
    mx = hand.mjx_model
    d0 = mjx.make_data(mx)
    w = _hand_weights(prepared, dt)

    def draw(i):
        pos, quat, u = HP.initial_configurations(prepared, hand, S, seed + i)
        params = HP.HandParams(pos=jnp.asarray((pos - prepared.center) / prepared.size, dt),
                               quat=jnp.asarray(quat, dt), u=jnp.asarray(u, dt))
        v, valid, fc, pts = run(params, prepared.surface, grid, ha, mx, d0, model, w)
        return v, np.asarray(valid) & np.asarray(fc), pts
    return _search_loop(draw, budget_s, prepared.size, keep_points=True)


def _hand_weights(prepared, dt):
    size = prepared.size
    return HP.HandWeights(contact=jnp.asarray(1.0, dt), penetration=jnp.asarray(1.0, dt),
                          limits=jnp.asarray(1.0, dt),
                          contact_tol=jnp.asarray(HP.CONTACT_TOL_REL * size, dt),
                          penetration_tol=jnp.asarray(HP.PENETRATION_TOL_REL * size, dt))


def summarize_plan(res, size, valid=None):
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


def _ratio(a, b):
    return float(a / b) if np.isfinite(a) and np.isfinite(b) and b > 0 else None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small CPU run (< 2 min)")
    ap.add_argument("--meshes", default=None, help="comma list (default: all available)")
    ap.add_argument("--contacts", type=int, default=3)
    ap.add_argument("--friction", type=float, default=0.5)
    ap.add_argument("--cone", default="8", help="'exact' or k edges")
    ap.add_argument("--seeds", type=int, default=None, help="contact-planner seeds")
    ap.add_argument("--steps", type=int, default=None, help="contact-planner steps")
    ap.add_argument("--hand-seeds", type=int, default=None)
    ap.add_argument("--hand-steps", type=int, default=None)
    ap.add_argument("--random-batch", type=int, default=None)
    ap.add_argument("--no-contacts", action="store_true", help="hand planner only")
    ap.add_argument("--no-hand", action="store_true")
    ap.add_argument("--sdf-resolution", type=int, default=None)
    ap.add_argument("--budget", type=float, default=None,
                    help="total wall-clock budget in s (default 140 full, 110 quick); "
                         "planners get per-object time caps so the run ends in time")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()

    quick = args.quick
    seeds = args.seeds or (16 if quick else 4096)
    steps = args.steps if args.steps is not None else (20 if quick else 60)
    h_seeds = args.hand_seeds or (16 if quick else 4096)
    h_steps = args.hand_steps if args.hand_steps is not None else (30 if quick else 60)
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
        names = (list(REAL_MESHES) if have_shared else []) + list(PROCEDURAL)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        raw = {n: load_object(n) for n in names}
        prepared0 = {n: surface_lib.prepare_surface(raw[n]) for n in names}
    F = max(len(p.face_index) for p in prepared0.values())
    F_pad = int(np.ceil(F / 256) * 256)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        prepared = {n: surface_lib.prepare_surface(raw[n], pad_faces_to=F_pad) for n in names}
        models = {n: gqjax.GraspModel.for_mesh(prepared[n].mesh, friction=args.friction, cone=cone,
                                               center=tuple(prepared[n].center)) for n in names}
    hand = hands.three_finger()
    m = args.contacts
    do_c, do_h = not args.no_contacts, not args.no_hand
    if do_h and m != hand.num_fingertips:
        m = hand.num_fingertips
    dt = prepared[names[0]].dtype
    run_random = _random_eval_fn(m, batch, None)
    run_rhand = _random_hand_fn(None)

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
        plan_hand(prepared[n0], hand, models[n0], num_seeds=h_seeds, steps=1, key=0,
                  sdf_grid=grids[n0])
        random_hand_search(prepared[n0], hand, models[n0], batch, 0.0, 0, run_rhand,
                           grids[n0], dt)
    compile_s = time.perf_counter() - t_c
    dev = environment()
    print(f"compiled in {compile_s:.1f} s on {dev['device']}", flush=True)

    # Per-object time caps so the whole run fits the budget: a contact plan
    # is followed by one random search of the same length, a hand plan by two
    # (random contacts, random hand poses); the 0.8 leaves room for
    # deduplication and host overhead.
    left = budget - (time.perf_counter() - t_start)
    legs_per_object = 2 * int(do_c) + 3 * int(do_h)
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
            s = summarize_plan(res, pm.size)
            rnd = random_search(pm, model, m, res.wall_time, 200 + i, run_random)
            s["median_over_random_best"] = _ratio(s["median"], rnd["best"])
            s["best_over_random_best"] = _ratio(s["best"], rnd["best"])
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
            hs = summarize_plan(hres, pm.size, valid=hres.valid)
            rnd_c = random_search(pm, model, m, hres.wall_time, 400 + i, run_random)
            rnd_h = random_hand_search(pm, hand, model, batch, hres.wall_time, 500 + i,
                                       run_rhand, grids[n], dt)
            hs["random_contacts_best_same_time"] = rnd_c["best"]
            hs["random_hand_best_same_time"] = rnd_h["best"]
            hs["median_over_random_hand_best"] = _ratio(hs["median"], rnd_h["best"])
            hs["median_over_random_contacts_best"] = _ratio(hs["median"], rnd_c["best"])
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
    png = RESULTS / f"planner_convergence{tag}.png"
    plot(traces, png, m)
    if os.environ.get("OUT"):
        Path(os.environ["OUT"]).mkdir(parents=True, exist_ok=True)
        plot(traces, Path(os.environ["OUT"]) / png.name, m)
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
        "results": rows, "skipped_for_budget": skipped, "plot": str(png),
        "total_wall_s": time.perf_counter() - t_start,
    }
    js = write_result(f"planner{tag}", result)
    print_table(rows, result)
    if skipped:
        print(f"skipped (budget): {', '.join(skipped)}")
    print(f"wrote {js} and {png}; total {result['total_wall_s']:.1f} s")
    return result


def plot(traces, path, m):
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


def _f(x, fmt="7.4f"):
    return format(x, fmt) if isinstance(x, (int, float)) and x is not None and np.isfinite(x) \
        else format("-", ">" + fmt.split(".")[0])


def print_table(rows, result):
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
            print(f"{r['mesh']:9s} {c['time_s']:6.2f} {c['steps_run']:5d} {_f(c['best'])} "
                  f"{_f(c['median'])} {_f(rnd['best'], '8.4f')} "
                  f"{_f(c['median_over_random_best'], '7.2f')} {100 * c['fc_fraction']:5.1f} "
                  f"{c['distinct_per_s']:8.1f} {rnd['distinct_per_s']:8.1f}")
    if any("hand" in r for r in rows):
        print("three-finger hand planner vs random hand poses / random contacts (same wall clock):")
        hdr = (f"{'mesh':9s} {'t(s)':>6s} {'steps':>5s} {'valid%':>6s} {'median':>7s} "
               f"{'rnd hand':>8s} {'rnd cont':>8s} {'med/rH':>7s} {'med/rC':>7s} {'dist/s':>8s}")
        print(hdr)
        print("-" * len(hdr))
        for r in rows:
            if "hand" not in r:
                continue
            h = r["hand"]
            print(f"{r['mesh']:9s} {h['time_s']:6.2f} {h['steps_run']:5d} "
                  f"{100 * h['valid_fraction']:6.1f} {_f(h['median'])} "
                  f"{_f(h['random_hand_best_same_time'], '8.4f')} "
                  f"{_f(h['random_contacts_best_same_time'], '8.4f')} "
                  f"{_f(h['median_over_random_hand_best'], '7.2f')} "
                  f"{_f(h['median_over_random_contacts_best'], '7.2f')} "
                  f"{h['distinct_per_s']:8.1f}")


if __name__ == "__main__":
    main()
