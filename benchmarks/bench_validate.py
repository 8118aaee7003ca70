"""MJX physics validation: throughput, where the time goes, and metric-vs-simulation.

Three parts (see benchmarks/README_validate.md):

1. **Metric vs simulation.** On each object (a 10 x 6 x 6 cm trimesh box; in
   full mode also the cereal and milk meshes of ../shared/meshes when
   present), ``--grasps`` random 3-contact grasps (uniform surface points,
   inward face normals) and, unless ``--no-plan``, the planner's grasps
   (``gqjax.plan.plan_contacts``) are simulated with
   ``gqjax.validate.simulate`` (fingertip spheres, six +-axis disturbances
   of 1 g). Each grasp also gets Q1 (8-edge pyramids, L1), the exact-cone Q,
   Q_OWS (``gqjax.ows_quality``) and the robust Q (``gqjax.robust``,
   expected value); a metric whose module is missing or fails is recorded as
   absent. Reported: success rate per metric-quantile bin, and the Spearman
   rank correlation (scipy.stats.spearmanr) of each metric with success and
   with the negative worst displacement.
2. **Throughput.** ``simulate`` end to end (model build + transfer + MJX) on
   ``--throughput`` grasps, after a warm-up call of the same shape;
   validations/s = grasps / median wall time. Target: >= 500/s on one H100.
3. **Breakdown.** Per environment-step time of the vmapped MJX pieces on the
   same model: full ``mjx.step``; ``mjx.step`` with contacts disabled
   (smooth dynamics only); ``mjx.collision`` alone; so collision and the
   constraint solver (contact step - no-contact step - collision) are
   separated.

Usage:
  python benchmarks/bench_validate.py --quick     # CPU, small
  python benchmarks/bench_validate.py             # full (GPU)
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
FRICTION = 0.5
METRICS = ("q1", "exact", "ows", "robust")


def objects(full: bool):
    import trimesh

    objs = {"box": trimesh.creation.box(extents=(0.1, 0.06, 0.06))}
    if full:
        for name in ("cereal",):
            path = SHARED / "meshes" / f"{name}.stl"
            if path.exists():
                objs[name] = trimesh.load(path, force="mesh")
    return objs


def random_grasps(mesh, n, m, rng):
    """(n, m, 3) uniform surface points and inward face normals."""
    import trimesh

    pts, faces = trimesh.sample.sample_surface(mesh, n * m, seed=int(rng.integers(2**31)))
    normals = -np.asarray(mesh.face_normals)[faces]
    return np.asarray(pts).reshape(n, m, 3), normals.reshape(n, m, 3)


def planned_grasps(mesh, m, seeds, steps):
    import gqjax
    from gqjax.plan import plan_contacts

    model = gqjax.GraspModel.for_mesh(mesh, friction=FRICTION, cone=8, norm="l1")
    res = plan_contacts(mesh, m, model, num_seeds=seeds, steps=steps, key=0)
    return np.asarray(res.points), np.asarray(res.normals)


def metrics(mesh, points, normals, robust_samples, wanted=METRICS):
    """Per-grasp metric values (dict name -> (N,) array, or None if unavailable)."""
    import jax
    import gqjax

    out, errors = {}, {}
    l1 = gqjax.GraspModel.for_mesh(mesh, friction=FRICTION, cone=8, norm="l1")
    exact = gqjax.GraspModel.for_mesh(mesh, friction=FRICTION, cone="exact", norm="l1")

    def attempt(name, fn):
        if name not in wanted:
            out[name] = None
            errors[name] = "not requested"
            return
        t0 = time.perf_counter()
        try:
            out[name] = np.asarray(fn(), dtype=np.float64)
        except Exception as e:  # a missing/unfinished metric is recorded, not fatal
            out[name] = None
            errors[name] = f"{type(e).__name__}: {e}"[:300]
        errors[name + "_time_s"] = time.perf_counter() - t0

    attempt("q1", lambda: gqjax.ferrari_canny(points, normals, l1).value)
    attempt("exact", lambda: gqjax.ferrari_canny(points, normals, exact).value)

    def ows():
        from gqjax.object_wrench_space import object_wrench_space, ows_quality
        verts = object_wrench_space(mesh, FRICTION, center=np.asarray(l1.center),
                                    torque_scale=float(l1.torque_scale))
        return ows_quality(points, normals, l1, verts).value

    attempt("ows", ows)

    def robust():
        from gqjax.robust import robust_quality
        return robust_quality(points, normals, l1, jax.random.PRNGKey(0),
                              num_samples=robust_samples).expected

    attempt("robust", robust)
    return out, errors


def compare(values, success, worst):
    """Spearman and binned success rate of each metric."""
    from scipy.stats import spearmanr

    rep = {}
    for name, v in values.items():
        if v is None:
            rep[name] = None
            continue
        finite = np.isfinite(v)
        v = np.where(finite, v, np.min(v[finite]) - 1.0 if finite.any() else -1.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # constant inputs -> nan, recorded as such
            rho_s = spearmanr(v, success.astype(float)).statistic
            rho_d = spearmanr(v, -worst).statistic
        edges = np.quantile(v, np.linspace(0, 1, 6))
        idx = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, 4)
        bins = [dict(lo=float(edges[b]), hi=float(edges[b + 1]), count=int(np.sum(idx == b)),
                     success_rate=float(np.mean(success[idx == b])) if np.any(idx == b) else None)
                for b in range(5)]
        fc = v > 0
        # NaN (a constant outcome, e.g. no grasp held) is written as null.
        rho_s = None if not np.isfinite(rho_s) else float(rho_s)
        rho_d = None if not np.isfinite(rho_d) else float(rho_d)
        rep[name] = dict(spearman_success=rho_s, spearman_neg_displacement=rho_d,
                         bins=bins,
                         success_rate_fc=float(np.mean(success[fc])) if fc.any() else None,
                         success_rate_not_fc=float(np.mean(success[~fc])) if (~fc).any() else None,
                         fraction_fc=float(np.mean(fc)))
    return rep


def breakdown(mesh, m, batch, steps):
    """Per env-step seconds of mjx.step, step without contacts, collision alone."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    from gqjax import validate

    rng = np.random.default_rng(1)
    pts, nrm = random_grasps(mesh, batch, m, rng)
    mj_model, st = validate.build_model(mesh, m, friction=FRICTION)
    qpos, ctrl = validate._initial_state(pts, nrm, np.ones((batch, m), bool), st, rng, 0.0)
    mx = mjx.put_model(mj_model)
    d0 = mjx.make_data(mx)
    dt = d0.qpos.dtype
    # Start from a squeezed state so contacts are active while timing.
    ds = jax.vmap(lambda q, c: d0.replace(qpos=q, ctrl=c))(jnp.asarray(qpos, dt),
                                                          jnp.asarray(ctrl, dt))
    mx_nc = mx.replace(opt=mx.opt.replace(
        disableflags=mx.opt.disableflags | mjx.DisableBit.CONTACT))

    def scan(fn):
        def run(d):
            return jax.lax.scan(lambda d, _: (fn(d), None), d, None, length=steps)[0]
        return jax.jit(jax.vmap(run))

    step = scan(lambda d: mjx.step(mx, d))
    squeezed = step(ds)
    out = {}
    for name, fn in (("step", step), ("step_no_contact", scan(lambda d: mjx.step(mx_nc, d))),
                     ("collision", scan(lambda d: mjx.collision(mx, d))),
                     ("forward", scan(lambda d: mjx.forward(mx, d)))):
        t = common.time_call(lambda: fn(squeezed).qpos, repeats=3)
        out[name] = dict(per_env_step_s=t["median_s"] / (batch * steps), compile_s=t["compile_s"],
                         batch_s=t["median_s"])
    s, nc, col = (out[k]["per_env_step_s"] for k in ("step", "step_no_contact", "collision"))
    out["split"] = dict(collision=col / s, constraint_solver=max(s - nc - col, 0.0) / s,
                        smooth_dynamics=nc / s)
    out["params"] = dict(batch=batch, steps=steps, contacts=m, ncon=int(mx.nconmax)
                         if hasattr(mx, "nconmax") else None)
    return out


def plot(report, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = [(o, s) for o in report for s in report[o] if s != "settings"]
    fig, axes = plt.subplots(1, len(sets), figsize=(4.2 * len(sets), 3.6), squeeze=False)
    for ax, (obj, gset) in zip(axes[0], sets):
        rep = report[obj][gset]["metrics"]
        for name in METRICS:
            r = rep.get(name)
            if not r:
                continue
            x = np.arange(5)
            y = [b["success_rate"] if b["success_rate"] is not None else np.nan for b in r["bins"]]
            rho = r["spearman_success"]
            ax.plot(x, y, marker="o", label=f"{name} (rho={'n/a' if rho is None else f'{rho:.2f}'})")
        ax.set_title(f"{obj} / {gset} (sim success {report[obj][gset]['success_rate']:.2f})")
        ax.set_xlabel("metric quintile (low -> high)")
        ax.set_ylabel("simulated success rate")
        ax.set_ylim(-0.05, 1.05)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small CPU run")
    ap.add_argument("--grasps", type=int, default=None, help="random grasps per object (768; quick 32)")
    ap.add_argument("--contacts", type=int, default=4)
    ap.add_argument("--metrics", default=None,
                    help="comma list of q1,exact,ows,robust (all; quick: q1)")
    ap.add_argument("--plan", action="store_true", help="plan grasps in quick mode too")
    ap.add_argument("--plan-objects", default="box",
                    help="comma list of objects that get planned grasps (box: the planner "
                         "compiles per mesh, so one object keeps the full run in budget)")
    ap.add_argument("--plan-seeds", type=int, default=None, help="planner seeds (256; quick 16)")
    ap.add_argument("--plan-steps", type=int, default=None, help="planner steps (100; quick 10)")
    ap.add_argument("--no-plan", action="store_true", help="skip planned grasps")
    ap.add_argument("--robust-samples", type=int, default=None, help="(16; quick 4)")
    ap.add_argument("--throughput", type=int, default=None,
                    help="extra batch size timed beside the box batch (4096; quick 0)")
    ap.add_argument("--breakdown-batch", type=int, default=None, help="(4096; quick 0 = skip)")
    ap.add_argument("--breakdown-steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=None, help="(3; quick 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget", type=float, default=140.0,
                    help="wall seconds; the extra throughput size and the breakdown are "
                         "skipped when the run is late")
    args = ap.parse_args()
    q = args.quick
    n = args.grasps or (32 if q else 768)
    plan_seeds = args.plan_seeds or (16 if q else 256)
    plan_steps = args.plan_steps or (10 if q else 50)
    robust_samples = args.robust_samples or (4 if q else 16)
    tp = args.throughput if args.throughput is not None else (0 if q else 4096)
    bd_batch = args.breakdown_batch if args.breakdown_batch is not None else (0 if q else 4096)
    repeats = args.repeats or (1 if q else 3)
    m = args.contacts
    wanted = tuple((args.metrics or ("q1" if q else ",".join(METRICS))).split(","))
    bad = set(wanted) - set(METRICS)
    if bad:
        ap.error(f"unknown metrics {sorted(bad)}")

    from gqjax import validate

    t_start = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    report, timings = {}, {}
    objs = objects(full=not q)
    budget = args.budget
    box_run = None
    for obj, mesh in objs.items():
        sets = {"random": random_grasps(mesh, n, m, rng)}
        if not args.no_plan and (not q or args.plan) and obj in args.plan_objects.split(","):
            try:
                t0 = time.perf_counter()
                sets["planned"] = planned_grasps(mesh, m, plan_seeds, plan_steps)
                timings[f"{obj}/plan_s"] = time.perf_counter() - t0
            except Exception as e:  # planner being finished elsewhere: record and go on
                timings[f"{obj}/plan_error"] = f"{type(e).__name__}: {e}"[:300]
        # One batch per object (random + planned): one compile of the
        # simulator and of each metric serves both sets.
        pts = np.concatenate([p for p, _ in sets.values()])
        nrm = np.concatenate([v for _, v in sets.values()])
        t0 = time.perf_counter()
        res = validate.simulate(mesh, (pts, nrm), friction=FRICTION)
        timings[f"{obj}/simulate_first_s"] = time.perf_counter() - t0
        if obj == "box":
            box_run = (pts, nrm)
        t0 = time.perf_counter()
        vals, errs = metrics(mesh, pts, nrm, robust_samples, wanted)
        timings[f"{obj}/metrics_s"] = time.perf_counter() - t0
        worst = np.max(res.displacement, axis=1)
        report[obj] = {}
        lo = 0
        for gset, (p, _) in sets.items():
            sl = slice(lo, lo + len(p))
            lo += len(p)
            v = {k: (None if x is None else x[sl]) for k, x in vals.items()}
            report[obj][gset] = dict(
                grasps=len(p), success_rate=float(np.mean(res.success[sl])),
                squeeze_failures=float(np.mean(res.squeeze_displacement[sl]
                                               >= res.settings["max_displacement"])),
                metrics=compare(v, res.success[sl], worst[sl]), metric_errors=errs,
                per_grasp=dict(success=res.success[sl], worst_displacement=worst[sl],
                               worst_rotation=np.max(res.rotation[sl], axis=1),
                               **{k: x for k, x in v.items() if x is not None}))
        report[obj]["settings"] = res.settings

    # Throughput on the box, end to end (model build, transfer, MJX), warm:
    # the box batch above compiled this shape already.
    box = objs["box"]
    st = validate.SQUEEZE_STEPS + validate.DISTURB_STEPS
    throughput = []
    sizes = [len(box_run[0])] + ([tp] if tp and tp != len(box_run[0]) else [])
    for size in sizes:
        if size != len(box_run[0]):
            if time.perf_counter() - t_start > budget * 0.6:
                throughput.append(dict(grasps=size, skipped="time budget"))
                continue
            p, v = random_grasps(box, size, m, rng)
            validate.simulate(box, (p, v), friction=FRICTION)  # compile this shape
        else:
            p, v = box_run
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            validate.simulate(box, (p, v), friction=FRICTION)
            times.append(time.perf_counter() - t0)
        med = float(np.median(times))
        throughput.append(dict(grasps=size, median_s=med, times_s=times,
                               validations_per_s=size / med, env_steps_per_s=size * 6 * st / med,
                               steps_per_validation=6 * st, target_per_s=500,
                               meets_target=size / med >= 500))

    bd = None
    if bd_batch > 0:
        if time.perf_counter() - t_start < budget * 0.75:
            bd = breakdown(box, m, bd_batch, args.breakdown_steps)
        else:
            bd = dict(skipped="time budget")

    env = common.environment()
    name = "validate_quick" if q else "validate"
    payload = dict(benchmark="validate", environment=env,
                   params=dict(vars(args), grasps=n, plan_seeds=plan_seeds, plan_steps=plan_steps,
                               robust_samples=robust_samples, throughput=tp, metrics=wanted,
                               breakdown_batch=bd_batch, repeats=repeats, friction=FRICTION),
                   report=report, throughput=throughput, breakdown=bd, timings=timings,
                   total_s=time.perf_counter() - t_start)
    path = common.write_result(name, payload)
    png = common.RESULTS / f"{name}.png"
    plot(report, png)
    import os
    if os.environ.get("OUT"):
        import shutil
        shutil.copy(png, Path(os.environ["OUT"]) / png.name)

    rows = []
    for obj in report:
        for gset, r in report[obj].items():
            if gset == "settings":
                continue
            for met in METRICS:
                mr = r["metrics"].get(met)
                rows.append([obj, gset, r["grasps"], r["success_rate"], met,
                             "n/a" if not mr or mr["spearman_success"] is None
                             else mr["spearman_success"],
                             "n/a" if not mr or mr["spearman_neg_displacement"] is None
                             else mr["spearman_neg_displacement"]])
    print(common.table(rows, ["object", "set", "N", "sim success", "metric", "rho(success)",
                              "rho(-disp)"]))
    for t in throughput:
        if "skipped" in t:
            print(f"\nthroughput at {t['grasps']} grasps skipped ({t['skipped']})")
            continue
        print(f"\ndevice {env['device']}: {t['validations_per_s']:.1f} validations/s "
              f"({t['grasps']} grasps, {t['env_steps_per_s']:.3g} env-steps/s)")
    if bd and "split" in bd:
        print("breakdown per env-step: " + ", ".join(
            f"{k} {bd[k]['per_env_step_s']:.3g} s" for k in ("step", "step_no_contact",
                                                             "collision", "forward"))
              + " | split " + ", ".join(f"{k} {v:.0%}" for k, v in bd["split"].items()))
    print(f"wrote {path} and {png}; total {payload['total_s']:.1f} s")


if __name__ == "__main__":
    main()
