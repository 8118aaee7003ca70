"""MJX physics validation (issue 24): metric vs simulation, and validations/s.

1. **Metric vs simulation.** On each object -- a 10 x 6 x 6 cm box and the
   five shared meshes of ../shared/meshes (bottle, can, cereal, lemon,
   milk) when present -- three grasp sets are simulated with
   ``gqjax.sim.validate.simulate`` (protocol in its module doc; balanced squeeze
   unless ``--squeeze-mode equal``):

   * ``random``: ``--grasps`` uniform surface samples of ``--contacts``
     contacts, inward face normals (fingertip spheres);
   * ``planned``: the contact planner's seeds (``gqjax.plan.plan_contacts``,
     all ``--plan-seeds`` of them, best first; fingertip spheres);
   * ``hand``: the 3-finger hand planner's valid seeds (``gqjax.plan.plan_hand``
     with ``gqjax.hands.three_finger()``, of ``--hand-seeds``), simulated in
     hand mode (``simulate(..., hand=...)``);
   * ``random_hand``: random closed 3-finger hands that reach force closure
     (``gqjax.plan.sample_closed_hands``: the planner's initial wrist poses,
     backed out of contact, every finger closed to first contact; valid by
     the planner's test and certified force closure), the first
     ``--random-hand-grasps`` of them in sample order, simulated in hand mode
     exactly like ``hand``.  Reported beside it (``hand_vs_random_hand``, per
     object and pooled): the success rate of the planner's best
     ``TOP_HAND`` (100, or all valid seeds if fewer) against the random
     closed FC hands' and their ratio (issue 23's target: >= 2).

   Each grasp also gets Q1 (8-edge pyramids, L1), the exact-cone Q and
   Q_OWS (``gqjax.metrics.object_wrench_space.ows_quality``). Reported per object
   and set and pooled per set: success rate by metric decile, Spearman of
   each metric with success and with minus the worst displacement, success
   of force-closure grasps (Q1 > 0) in the top Q1 decile, success of
   non-force-closure grasps, the balanced fraction, the equal squeeze's
   success on the same grasps with ``--compare-equal``, and the balanced
   squeeze's with the other LP objective (``--squeeze-objective``: "finger",
   the default, or "edge", see ``gqjax.sim.validate.balanced_squeeze``) with
   ``--compare-objective``; per grasp also the squeeze's weakest finger (per
   unit of the strongest) and its total normal force (m g). The rates,
   deciles and correlations count the grasps the simulation tests, those
   whose contacts lie on the simulated convex hull
   (``ValidationResult.on_hull``; a contact in a concavity or inside an open
   mesh has its fingertip touch the hull instead); ``all_grasps`` and
   ``metrics_all_grasps`` count every grasp. The top decile is each
   object's own (Q1's scale differs between objects), pooled rows join
   them. Nothing here is tuned: the simulator is not fitted to the metric.
2. **Throughput.** ``simulate`` end to end (model build, squeeze LP,
   transfer, MJX) on ``--throughput`` random box grasps in chunks of
   ``--batch``, warm (after one call of the same shapes): validations/s =
   grasps / median wall time. Target: >= 500/s on one H100. It runs first,
   so that a late run still has its device number.
3. **Breakdown** (``--breakdown-batch``): per env-step time of vmapped
   ``mjx.step``, ``mjx.step`` without contacts, ``mjx.collision`` alone and
   ``mjx.forward``, from a squeezed state.

Usage:
  python benchmarks/bench_validate.py --quick                  # CPU smoke run (box)
  python benchmarks/bench_validate.py --batch 512 --backend mjx --throughput 16384 \
      --throughput-batch 4096 --compare-equal --budget 520      # GPU
"""

from __future__ import annotations

import argparse
import inspect
import os
import shutil
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
SHARED_MESHES = ("bottle", "can", "cereal", "lemon", "milk")
METRICS = ("q1", "exact", "ows")
SETS = ("random", "planned", "hand", "random_hand")
# Planned hand grasps compared with random closed hands: the best TOP_HAND.
TOP_HAND = 100


def common_loadavg():
    try:
        return Path("/proc/loadavg").read_text().split()[:3]
    except OSError:
        return None


def load_objects(names):
    import trimesh

    objs, missing = {}, []
    for name in names:
        if name == "box":
            objs[name] = trimesh.creation.box(extents=(0.1, 0.06, 0.06))
            continue
        path = SHARED / "meshes" / f"{name}.stl"
        if path.exists():
            objs[name] = trimesh.load(path, force="mesh")
        else:
            missing.append(name)
    return objs, missing


def random_grasps(mesh, n, m, rng):
    """(n, m, 3) uniform surface points and inward face normals."""
    import trimesh

    pts, faces = trimesh.sample.sample_surface(mesh, n * m, seed=int(rng.integers(2**31)))
    normals = -np.asarray(mesh.face_normals)[faces]
    return np.asarray(pts).reshape(n, m, 3), normals.reshape(n, m, 3)


def grasp_model(mesh, friction, cone):
    import gqjax

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # non-watertight centre-of-mass warning, once per mesh
        return gqjax.GraspModel.for_mesh(mesh, friction=friction, cone=cone, norm="l1")


def planned_contacts(mesh, m, seeds, steps, friction):
    from gqjax.plan import plan_contacts

    res = plan_contacts(mesh, m, grasp_model(mesh, friction, 8), num_seeds=seeds, steps=steps,
                        key=0)
    return np.asarray(res.points), np.asarray(res.normals)


def planned_hand(mesh, seeds, steps, friction):
    from gqjax.hands import three_finger
    from gqjax.plan import plan_hand

    hand = three_finger()
    res = plan_hand(mesh, hand, grasp_model(mesh, friction, 8), num_seeds=seeds, steps=steps,
                    key=0)
    return hand, res


def random_closed_hands(mesh, count, friction, seed, batch=256, max_samples=16384):
    """The first ``count`` random closed hands in force closure (sample order).

    Returns ``(hand, grasps, stats)``: ``grasps`` a
    :class:`gqjax.plan.ClosedHandGrasps` of the FC rows (at most ``count``),
    ``stats`` how many were drawn and how many were valid / FC."""
    from gqjax.geometry import surface as surface_lib
    from gqjax.hands import three_finger
    from gqjax.plan import sample_closed_hands

    hand = three_finger()
    pm = surface_lib.as_prepared(mesh)
    grid = pm.sdf_grid()
    model = grasp_model(mesh, friction, 8)
    rows, drawn, n_valid, n_fc, i = [], 0, 0, 0, 0
    t0 = time.perf_counter()
    while n_fc < count and drawn < max_samples:
        r = sample_closed_hands(pm, hand, model, num_samples=batch, key=seed + i, sdf_grid=grid)
        i += 1
        drawn += batch
        fc = np.asarray(r.force_closure, bool)
        n_valid += int(np.asarray(r.valid).sum())
        n_fc += int(fc.sum())
        rows.append(type(r)(*(np.asarray(x)[fc] if hasattr(x, "shape") and
                              np.shape(x)[:1] == fc.shape else x for x in r)))
    fields = {}
    for name in rows[0]._fields:
        v0 = getattr(rows[0], name)
        if name == "quality":
            fields[name] = type(v0)(*(np.concatenate([getattr(r.quality, f) for r in rows])[:count]
                                      for f in v0._fields))
        elif hasattr(v0, "shape"):
            fields[name] = np.concatenate([getattr(r, name) for r in rows])[:count]
        else:
            fields[name] = v0
    grasps = type(rows[0])(**fields)
    stats = dict(drawn=drawn, valid=n_valid, force_closure=n_fc,
                 fc_fraction=n_fc / drawn, kept=int(len(grasps.qpos)),
                 sample_s=time.perf_counter() - t0)
    return hand, grasps, stats


def hand_vs_random(hand_pg, random_pg, top=TOP_HAND):
    """Success of the planner's best ``top`` valid grasps (its rows come best
    first) against random closed FC hands', and the ratio (target >= 2)."""
    if hand_pg is None or random_pg is None:
        return None

    def rate(x):
        return float(np.mean(x)) if len(x) else None

    s_top, s_rnd = hand_pg["success"][:top], random_pg["success"]
    # The grasps the simulation tests (contacts on the simulated hull).
    t_top = np.asarray(hand_pg.get("on_hull", np.ones(len(hand_pg["success"]), bool)))[:top]
    t_rnd = np.asarray(random_pg.get("on_hull", np.ones(len(s_rnd), bool)))
    r_top, r_rnd = rate(s_top[t_top]), rate(s_rnd[t_rnd])
    ratio = (r_top / r_rnd) if r_top is not None and r_rnd else None
    a_top, a_rnd = rate(s_top), rate(s_rnd)
    return dict(planned_top=int(len(s_top)), planned_top_tested=int(t_top.sum()),
                planned_top_success=r_top,
                planned_top_fc=int(np.sum(hand_pg["planner_fc"][:top])),
                random_fc_hands=int(len(s_rnd)), random_fc_hands_tested=int(t_rnd.sum()),
                random_fc_hand_success=r_rnd,
                ratio=ratio, target_ratio=2.0,
                meets_target=None if ratio is None else bool(ratio >= 2.0),
                all_grasps=dict(planned_top_success=a_top, random_fc_hand_success=a_rnd,
                                ratio=(a_top / a_rnd) if a_top is not None and a_rnd else None),
                note=None if r_rnd else "random FC hands: no success (ratio undefined)")


def metrics(mesh, points, normals, friction, wanted):
    """Per-grasp metric values (name -> (N,) array or None) and errors/timings."""
    import gqjax

    out, notes = {}, {}
    l1 = grasp_model(mesh, friction, 8)
    exact = grasp_model(mesh, friction, "exact")

    def attempt(name, fn):
        if name not in wanted:
            out[name] = None
            return
        t0 = time.perf_counter()
        try:
            out[name] = np.asarray(fn(), dtype=np.float64)
        except Exception as e:  # a failing metric is recorded, not fatal
            out[name] = None
            notes[name + "_error"] = f"{type(e).__name__}: {e}"[:300]
        notes[name + "_s"] = time.perf_counter() - t0

    attempt("q1", lambda: gqjax.ferrari_canny(points, normals, l1).value)
    attempt("exact", lambda: gqjax.ferrari_canny(points, normals, exact).value)

    def ows():
        from gqjax.metrics.object_wrench_space import object_wrench_space, ows_quality
        verts = object_wrench_space(mesh, friction, center=np.asarray(l1.center),
                                    torque_scale=float(l1.torque_scale))
        return ows_quality(points, normals, l1, verts).value

    attempt("ows", ows)
    return out, notes


def spearman(a, b):
    from scipy.stats import spearmanr

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # constant input -> nan, written as null
        r = spearmanr(a, b).statistic
    return None if not np.isfinite(r) else float(r)


def deciles(v, success, bins=10):
    """Success rate per quantile bin of v (ties kept in one bin)."""
    edges = np.quantile(v, np.linspace(0, 1, bins + 1))
    idx = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, bins - 1)
    return [dict(lo=float(edges[b]), hi=float(edges[b + 1]), count=int(np.sum(idx == b)),
                 success_rate=float(np.mean(success[idx == b])) if np.any(idx == b) else None)
            for b in range(bins)]


def compare(values, success, worst):
    """Per metric: Spearman with success and -worst displacement, deciles."""
    rep = {}
    for name, v in values.items():
        if v is None:
            continue
        if len(v) == 0:      # no grasp tested (all off the hull)
            rep[name] = dict(spearman_success=None, spearman_neg_displacement=None, deciles=[])
            continue
        finite = np.isfinite(v)
        v = np.where(finite, v, np.min(v[finite]) - 1.0 if finite.any() else -1.0)
        rep[name] = dict(spearman_success=spearman(v, success.astype(float)),
                         spearman_neg_displacement=spearman(v, -worst),
                         deciles=deciles(v, success))
    return rep


def top_decile(q1, tested):
    """(N,) bool: the tested grasps in the top Q1 decile of the tested ones
    (of one object: Q1's scale differs between objects)."""
    top = np.zeros(len(q1), bool)
    if tested.any():
        top[tested] = q1[tested] >= np.quantile(q1[tested], 0.9)
    return top


def targets(q1, success, tested=None, top=None):
    """The issue's two rate targets, from Q1 (force closure = Q1 > 0).

    ``tested``: the grasps the simulation tests (contacts on the simulated
    hull, ``ValidationResult.on_hull``; default all). ``top``: precomputed
    top-decile membership (pooled sets: each object's own decile).
    """
    tested = np.ones(len(q1), bool) if tested is None else np.asarray(tested, bool)
    top = top_decile(q1, tested) if top is None else np.asarray(top, bool) & tested
    fc = (q1 > 0) & tested
    nfc = (q1 <= 0) & tested
    top_fc = top & fc
    return dict(
        grasps_tested=int(tested.sum()),
        fraction_fc=float(np.mean(fc[tested])) if tested.any() else None,
        success_fc=float(np.mean(success[fc])) if fc.any() else None,
        success_not_fc=float(np.mean(success[nfc])) if nfc.any() else None,
        not_fc_grasps=int(nfc.sum()), not_fc_held=int(np.sum(success[nfc])),
        top_decile_fc_grasps=int(top_fc.sum()),
        top_decile_fc_held=int(np.sum(success[top_fc])),
        success_top_decile_fc=float(np.mean(success[top_fc])) if top_fc.any() else None,
        target_top_decile_fc=0.8, target_not_fc=0.05)


def squeeze_loads(res, normals, settings):
    """Per grasp: the weakest and the total squeeze normal force, in units
    of the strongest finger's (the objective's effect) and of m g."""
    fn = np.einsum("nmd,nmd->nm", res.squeeze_forces, normals)
    top = np.maximum(fn.max(axis=1), 1e-300)
    return dict(squeeze_weakest_finger=fn.min(axis=1) / top,
                squeeze_total_normal_mg=fn.sum(axis=1) / settings["weight"])


def summarize(per_grasp):
    """Report of one grasp set from its per-grasp arrays."""
    s = per_grasp["success"]
    worst = per_grasp["worst_displacement"]
    vals = {k: per_grasp.get(k) for k in METRICS}
    # The targets and correlations count the grasps the simulation tests
    # (contacts on the simulated hull); "all_grasps" / "metrics_all_grasps"
    # count every grasp as simulated.
    tested = per_grasp.get("on_hull")
    on = np.ones(len(s), bool) if tested is None else np.asarray(tested, bool)
    top = per_grasp.get("top_decile")
    rep = dict(grasps=int(len(s)), success_rate=float(np.mean(s)),
               success_rate_tested=float(np.mean(s[on])) if on.any() else None,
               squeeze_failures=float(np.mean(per_grasp["squeeze_failed"])),
               balanced=float(np.mean(per_grasp["balanced"])),
               metrics=compare({k: None if v is None else v[on] for k, v in vals.items()},
                               s[on], worst[on]),
               metrics_all_grasps=compare(vals, s, worst))
    if vals["q1"] is not None:
        rep.update(targets(vals["q1"], s, tested, top))
        rep["all_grasps"] = targets(vals["q1"], s, None, per_grasp.get("top_decile_all"))
    if "equal_success" in per_grasp:
        rep["equal_squeeze_success_rate"] = float(np.mean(per_grasp["equal_success"]))
        if vals["q1"] is not None:
            rep["equal_squeeze"] = targets(vals["q1"], per_grasp["equal_success"], tested, top)
    if "other_objective_success" in per_grasp:
        rep["other_objective_success_rate"] = float(np.mean(per_grasp["other_objective_success"]))
        if vals["q1"] is not None:
            rep["other_objective"] = targets(vals["q1"], per_grasp["other_objective_success"],
                                             tested, top)
            rep["other_objective"]["spearman_q1_success"] = spearman(
                vals["q1"], per_grasp["other_objective_success"].astype(float))
    return rep


def breakdown(mesh, m, batch, steps, friction):
    """Per env-step seconds of mjx.step, step without contacts, collision, forward."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    from gqjax.sim import validate

    rng = np.random.default_rng(1)
    pts, nrm = random_grasps(mesh, batch, m, rng)
    mj_model, st = validate.build_model(mesh, m, friction=friction)
    state = validate._initial_state(pts, nrm, np.ones((batch, m), bool), st, rng, 0.0)
    mx = mjx.put_model(mj_model)
    d0 = mjx.make_data(mx)
    dt = d0.qpos.dtype
    ds = jax.vmap(lambda q, c: d0.replace(qpos=q, ctrl=c))(jnp.asarray(state["qpos"], dt),
                                                          jnp.asarray(state["ctrl"], dt))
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
        out[name] = dict(per_env_step_s=t["median_s"] / (batch * steps),
                         compile_s=t["compile_s"], batch_s=t["median_s"])
    s, nc, col = (out[k]["per_env_step_s"] for k in ("step", "step_no_contact", "collision"))
    out["split"] = dict(collision=col / s, constraint_solver=max(s - nc - col, 0.0) / s,
                        smooth_dynamics=nc / s)
    out["params"] = dict(batch=batch, steps=steps, contacts=m)
    return out


def plot(pooled, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = [s for s in SETS if s in pooled]
    if not sets:
        return
    fig, axes = plt.subplots(1, len(sets), figsize=(4.4 * len(sets), 3.6), squeeze=False)
    for ax, gset in zip(axes[0], sets):
        rep = pooled[gset]
        for name in METRICS:
            r = rep["metrics"].get(name)
            if not r:
                continue
            y = [b["success_rate"] if b["success_rate"] is not None else np.nan
                 for b in r["deciles"]]
            rho = r["spearman_success"]
            ax.plot(np.arange(1, 11), y, marker="o",
                    label=f"{name} (rho={'n/a' if rho is None else f'{rho:.2f}'})")
        ax.set_title(f"{gset}: N={rep['grasps']}, success {rep['success_rate']:.2f}")
        ax.set_xlabel("metric decile (low -> high)")
        ax.set_ylabel("simulated success rate")
        ax.set_ylim(-0.05, 1.05)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small CPU run: the box only")
    ap.add_argument("--objects", default=None,
                    help="comma list of box," + ",".join(SHARED_MESHES) + " (all; quick: box)")
    ap.add_argument("--sets", default=None,
                    help="comma list of random,planned,hand (all; quick: random,planned)")
    ap.add_argument("--grasps", type=int, default=None, help="random grasps per object "
                    "(512; quick 64)")
    ap.add_argument("--contacts", type=int, default=4)
    ap.add_argument("--friction", type=float, default=0.5)
    ap.add_argument("--metrics", default=None, help="comma list of q1,exact,ows (all; quick q1)")
    ap.add_argument("--plan-seeds", type=int, default=None, help="contact planner seeds "
                    "(512, the random set's size: one program; quick 32)")
    ap.add_argument("--plan-steps", type=int, default=None, help="(50; quick 20)")
    ap.add_argument("--hand-seeds", type=int, default=None, help="hand planner seeds "
                    "(128; quick 16)")
    ap.add_argument("--hand-steps", type=int, default=None, help="(plan_hand's default)")
    ap.add_argument("--hand-max", type=int, default=None,
                    help="simulate at most this many of the hand planner's valid seeds, best "
                         "first (default all)")
    ap.add_argument("--random-hand-grasps", type=int, default=None,
                    help="random closed FC hands simulated (random_hand set; 100; quick 16)")
    ap.add_argument("--squeeze-mode", default="balanced", choices=("balanced", "equal"))
    ap.add_argument("--squeeze-objective", default=None, choices=("finger", "edge"),
                    help="balanced squeeze LP objective (default the library's, "
                         "defaults.VALIDATE_SQUEEZE_OBJECTIVE)")
    ap.add_argument("--squeeze-ratio", type=float, default=None,
                    help="strongest finger's squeeze force in object weights (default the "
                         "library's, defaults.VALIDATE_SQUEEZE_RATIO; a sensitivity check, "
                         "not the protocol)")
    ap.add_argument("--compare-equal", action="store_true",
                    help="also simulate the equal squeeze on the same grasps")
    ap.add_argument("--compare-objective", action="store_true",
                    help="also simulate the balanced squeeze with the other LP objective on "
                         "the same grasps")
    ap.add_argument("--backend", default="mjx", choices=("mjx",),
                    help="simulator (MuJoCo MJX on JAX's default device)")
    ap.add_argument("--batch", type=int, default=None,
                    help="grasps per device chunk (simulate's batch_size; default the "
                         "library's: 4096 on an accelerator, 32 on CPU, "
                         "defaults.VALIDATE_BATCH_ACCELERATOR / _CPU)")
    ap.add_argument("--throughput", type=int, default=None,
                    help="random box grasps timed for validations/s, before the metric sets "
                         "(8192; quick 0 = --grasps of them; < 0 skips)")
    ap.add_argument("--throughput-batch", type=int, default=None,
                    help="chunk size of the throughput run (default --batch)")
    ap.add_argument("--breakdown-batch", type=int, default=None, help="(0 = skip; default 0)")
    ap.add_argument("--breakdown-steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=None, help="throughput repeats (3; quick 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget", type=float, default=500.0,
                    help="wall seconds: objects, sets and the throughput run are skipped "
                         "(and recorded as skipped) once the run is late")
    ap.add_argument("--name", default=None, help="result name (validate; quick validate_quick)")
    args = ap.parse_args()
    q = args.quick
    names = (args.objects or ("box" if q else ",".join(("box",) + SHARED_MESHES))).split(",")
    sets = (args.sets or ("random,planned" if q else ",".join(SETS))).split(",")
    wanted = tuple((args.metrics or ("q1" if q else ",".join(METRICS))).split(","))
    for label, got, allowed in (("sets", sets, SETS), ("metrics", wanted, METRICS),
                                ("objects", names, ("box",) + SHARED_MESHES)):
        if set(got) - set(allowed):
            ap.error(f"unknown {label} {sorted(set(got) - set(allowed))}")
    n = args.grasps or (64 if q else 512)
    plan_seeds = args.plan_seeds or (32 if q else 512)
    plan_steps = args.plan_steps or (20 if q else 50)
    hand_seeds = args.hand_seeds or (16 if q else 128)
    # plan_hand's default: after 20-50 steps many seeds' fingertips have not
    # settled on the surface yet.
    if args.hand_steps:
        hand_steps = args.hand_steps
    else:
        from gqjax.plan import plan_hand

        hand_steps = inspect.signature(plan_hand).parameters["steps"].default
    random_hand_n = args.random_hand_grasps or (16 if q else TOP_HAND)
    tp = args.throughput if args.throughput is not None else (0 if q else 8192)
    repeats = args.repeats or (1 if q else 3)
    m, mu = args.contacts, args.friction
    name = args.name or ("validate_quick" if q else "validate")

    from gqjax.sim import validate

    t_start = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    objs, missing = load_objects(names)
    report, timings, per_set, skipped = {}, {}, {}, []
    settings_seen = {}
    from gqjax import defaults

    objective = args.squeeze_objective or defaults.VALIDATE_SQUEEZE_OBJECTIVE
    other_objective = "edge" if objective == "finger" else "finger"
    sim_kw = dict(friction=mu, squeeze_mode=args.squeeze_mode, batch_size=args.batch,
                  squeeze_objective=objective)
    if args.squeeze_ratio is not None:
        sim_kw["squeeze"] = args.squeeze_ratio

    def late(frac):
        return time.perf_counter() - t_start > args.budget * frac

    env = common.environment()
    try:
        import importlib.metadata as md
        env["mujoco_mjx"] = md.version("mujoco-mjx")
    except Exception:
        env["mujoco_mjx"] = None
    throughput, bd, pooled = None, None, {}
    hvr = {}
    loadavg_start = common_loadavg()
    planner_q = {}

    def dump():
        payload = dict(benchmark="validate", issue=24, environment=env,
                       params=dict(vars(args), objects=list(objs), missing_objects=missing,
                                   sets=sets, grasps=n, plan_seeds=plan_seeds,
                                   plan_steps=plan_steps, hand_seeds=hand_seeds,
                                   hand_steps=hand_steps, random_hand_grasps=random_hand_n,
                                   top_hand=TOP_HAND, throughput=tp, metrics=wanted,
                                   repeats=repeats, squeeze_objective=objective),
                       protocol={k: validate.protocol_lines(v) for k, v in settings_seen.items()},
                       pooled=pooled, report=report, throughput=throughput, breakdown=bd,
                       hand_vs_random_hand=hvr, loadavg_start=loadavg_start,
                       loadavg_end=common_loadavg(),
                       timings=timings, skipped=skipped, settings=settings_seen,
                       total_s=time.perf_counter() - t_start)
        return payload, common.write_result(name, payload)

    # Throughput first (the device's number; the metric sets then fill the
    # budget): warm simulate() on random box grasps in chunks of
    # --throughput-batch.
    import trimesh

    box = trimesh.creation.box(extents=(0.1, 0.06, 0.06))
    size = tp or n
    tp_kw = dict(sim_kw, batch_size=args.throughput_batch or args.batch)
    if tp < 0:
        throughput = dict(grasps=0, skipped="--throughput < 0")
    else:
        p, v = random_grasps(box, size, m, np.random.default_rng(args.seed + 1))
        t0 = time.perf_counter()
        validate.simulate(box, (p, v), **tp_kw)  # compiles this chunk shape
        first = time.perf_counter() - t0
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = validate.simulate(box, (p, v), **tp_kw)
            times.append(time.perf_counter() - t0)
        med = float(np.median(times))
        st = r.settings
        steps = st["squeeze_steps"] + st["disturb_steps"]
        throughput = dict(grasps=size, batch_size=st["batch_size"], first_call_s=first,
                          median_s=med, times_s=times, validations_per_s=size / med,
                          env_steps_per_s=size * 6 * steps / med,
                          steps_per_validation=6 * steps, target_per_s=500,
                          meets_target=size / med >= 500, squeeze_mode=args.squeeze_mode)
    dump()  # a run cut short by its time limit still leaves the device's number

    for obj, mesh in objs.items():
        report[obj] = {}
        for gset in sets:
            if late(0.7):
                skipped.append(f"{obj}/{gset}")
                continue
            key = f"{obj}/{gset}"
            t0 = time.perf_counter()
            try:
                if gset == "random":
                    pts, nrm = random_grasps(mesh, n, m, rng)
                    grasps, hand = (pts, nrm), None
                elif gset == "planned":
                    pts, nrm = planned_contacts(mesh, m, plan_seeds, plan_steps, mu)
                    grasps, hand = (pts, nrm), None
                elif gset == "hand":
                    hand, res = planned_hand(mesh, hand_seeds, hand_steps, mu)
                    # Only the planner's valid seeds (touching, not penetrating, in
                    # the joint limits) are grasps; a penetrating seed is ejected by
                    # the contact solver at its first step.
                    ok = np.array(res.valid, bool)
                    timings[key + "/valid_seeds"] = int(ok.sum())
                    timings[key + "/fc_valid_seeds"] = int(
                        (ok & np.asarray(res.quality.force_closure, bool)).sum())
                    timings[key + "/seeds"] = int(len(ok))
                    if args.hand_max is not None:
                        # Rows come valid first, best first: the best valid ones.
                        ok = ok & (np.cumsum(ok) <= args.hand_max)
                    if not ok.any():
                        timings[key + "/error"] = "no valid hand seed"
                        continue
                    grasps = type(res)(*(np.asarray(x)[ok] if hasattr(x, "shape") and
                                         np.shape(x)[:1] == ok.shape else x for x in res))
                    timings[key + "/penetration_mm_max"] = float(
                        np.max(np.asarray(grasps.penetration_depth)) * 1000)
                    pts, nrm = np.asarray(grasps.points), np.asarray(grasps.normals)
                    planner_q[key] = (np.asarray(grasps.quality.value, np.float64),
                                      np.asarray(grasps.quality.force_closure, bool))
                elif gset == "random_hand":
                    hand, grasps, rstats = random_closed_hands(mesh, random_hand_n, mu,
                                                               args.seed + 7000)
                    timings.update({f"{key}/{k}": v for k, v in rstats.items()})
                    if len(grasps.qpos):
                        timings[key + "/penetration_mm_max"] = float(
                            np.max(np.asarray(grasps.penetration_depth)) * 1000)
                    if not len(grasps.qpos):
                        timings[key + "/error"] = "no random closed hand in force closure"
                        continue
                    pts, nrm = np.asarray(grasps.points), np.asarray(grasps.normals)
                    planner_q[key] = (np.asarray(grasps.quality.value, np.float64),
                                      np.asarray(grasps.quality.force_closure, bool))
            except Exception as e:  # a planner failing on one mesh is recorded, not fatal
                timings[key + "/error"] = f"{type(e).__name__}: {e}"[:300]
                continue
            timings[key + "/inputs_s"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            res_sim = validate.simulate(mesh, grasps, hand=hand, **sim_kw)
            timings[key + "/simulate_s"] = time.perf_counter() - t0
            timings[key + "/validations_per_s_incl_compile"] = len(pts) / timings[key + "/simulate_s"]
            st = res_sim.settings
            settings_seen[f"{obj}/{'hand' if hand is not None else 'fingertips'}"] = st
            pg = dict(success=res_sim.success, balanced=res_sim.balanced,
                      squeeze_failed=(res_sim.squeeze_displacement >= st["max_displacement"])
                      | (res_sim.squeeze_rotation >= st["max_rotation"]),
                      worst_displacement=np.max(res_sim.displacement, axis=1),
                      worst_rotation=np.max(res_sim.rotation, axis=1),
                      squeeze_margin=res_sim.squeeze_margin,
                      on_hull=(np.ones(len(pts), bool) if res_sim.on_hull is None
                               else res_sim.on_hull),
                      **squeeze_loads(res_sim, nrm, st))
            if args.compare_equal:
                other = "equal" if args.squeeze_mode == "balanced" else "balanced"
                t0 = time.perf_counter()
                eq = validate.simulate(mesh, grasps, hand=hand, **dict(sim_kw, squeeze_mode=other))
                timings[key + f"/simulate_{other}_s"] = time.perf_counter() - t0
                pg["equal_success"] = eq.success
            if args.compare_objective and args.squeeze_mode == "balanced":
                t0 = time.perf_counter()
                ob = validate.simulate(mesh, grasps, hand=hand,
                                       **dict(sim_kw, squeeze_objective=other_objective))
                timings[key + f"/simulate_{other_objective}_s"] = time.perf_counter() - t0
                pg["other_objective_success"] = ob.success
                pg.update({"other_objective_" + k: v
                           for k, v in squeeze_loads(ob, nrm, ob.settings).items()})
            t0 = time.perf_counter()
            vals, notes = metrics(mesh, pts, nrm, mu, wanted)
            timings[key + "/metrics_s"] = time.perf_counter() - t0
            timings.update({f"{key}/{k}": v for k, v in notes.items()})
            pg.update({k: v for k, v in vals.items() if v is not None})
            if vals.get("q1") is not None:
                # Each object's own top decile (kept for the pooled rows).
                pg["top_decile"] = top_decile(vals["q1"], pg["on_hull"])
                pg["top_decile_all"] = top_decile(vals["q1"], np.ones(len(pts), bool))
            if key in planner_q:
                pg["planner_quality"], pg["planner_fc"] = planner_q[key]
            report[obj][gset] = dict(summarize(pg), per_grasp=pg)
            per_set.setdefault(gset, []).append(pg)
            if gset in ("hand", "random_hand"):
                h, rh = report[obj].get("hand"), report[obj].get("random_hand")
                if h and rh:
                    hvr[obj] = hand_vs_random(h["per_grasp"], rh["per_grasp"])
            dump()

    for gset, rows in per_set.items():
        keys = set.intersection(*(set(r) for r in rows))
        pooled[gset] = summarize({k: np.concatenate([r[k] for r in rows]) for k in keys})
    # Pooled planned-top vs random-FC-hand: every object's top grasps and
    # random FC hands together (objects with both sets only).
    both = [o for o in hvr if hvr[o] is not None]
    if both:
        def joined(gset, key, top=None):
            return np.concatenate([report[o][gset]["per_grasp"][key][:top] for o in both])

        hvr["ALL"] = hand_vs_random(
            {k: joined("hand", k, TOP_HAND) for k in ("success", "planner_fc", "on_hull")},
            {k: joined("random_hand", k) for k in ("success", "on_hull")},
            top=TOP_HAND * len(both))

    if args.breakdown_batch:
        bd = (dict(skipped="time budget") if late(0.85) else
              breakdown(box, m, args.breakdown_batch, args.breakdown_steps, mu))

    payload, path = dump()
    png = common.RESULTS / f"{name}.png"
    plot(pooled, png)
    if os.environ.get("OUT") and png.exists():
        shutil.copy(png, Path(os.environ["OUT"]) / png.name)

    def fmt(x, spec=".2f"):
        return "n/a" if x is None else format(x, spec)

    rows = []
    for obj in report:
        for gset, r in report[obj].items():
            mr = r["metrics"]
            rows.append([obj, gset, r["grasps"], r.get("grasps_tested", "n/a"),
                         fmt(r["success_rate"]), fmt(r["balanced"]),
                         fmt(r.get("fraction_fc")), fmt(r.get("success_top_decile_fc")),
                         fmt(r.get("success_not_fc")),
                         fmt((r.get("all_grasps") or {}).get("success_top_decile_fc")),
                         fmt((r.get("all_grasps") or {}).get("success_not_fc")),
                         *(fmt(mr[k]["spearman_success"]) if k in mr else "n/a"
                           for k in METRICS),
                         fmt(r.get("equal_squeeze_success_rate")),
                         fmt((r.get("other_objective") or {}).get("success_top_decile_fc"))])
    for gset, r in pooled.items():
        mr = r["metrics"]
        rows.append(["ALL", gset, r["grasps"], r.get("grasps_tested", "n/a"),
                     fmt(r["success_rate"]), fmt(r["balanced"]),
                     fmt(r.get("fraction_fc")), fmt(r.get("success_top_decile_fc")),
                     fmt(r.get("success_not_fc")),
                     fmt((r.get("all_grasps") or {}).get("success_top_decile_fc")),
                     fmt((r.get("all_grasps") or {}).get("success_not_fc")),
                     *(fmt(mr[k]["spearman_success"]) if k in mr else "n/a" for k in METRICS),
                     fmt(r.get("equal_squeeze_success_rate")),
                     fmt((r.get("other_objective") or {}).get("success_top_decile_fc"))])
    # "on hull": grasps whose contacts lie on the simulated hull, which the
    # FC / top-decile / non-FC columns count; "(all)": every grasp.
    print(common.table(rows, ["object", "set", "N", "on hull", "success", "balanced", "FC",
                              "top10% FC ok", "non-FC ok", "top10% (all)", "non-FC (all)",
                              "rho q1", "rho exact", "rho ows", "equal ok",
                              f"{other_objective} top10% FC ok"]))
    if throughput and "skipped" not in throughput:
        print(f"\ndevice {env['device']}: {throughput['validations_per_s']:.1f} validations/s "
              f"({throughput['grasps']} box grasps in chunks of {throughput['batch_size']}, "
              f"{throughput['env_steps_per_s']:.3g} env-steps/s; first call "
              f"{throughput['first_call_s']:.1f} s)")
    if bd and "split" in bd:
        print("breakdown per env-step: " + ", ".join(
            f"{k} {bd[k]['per_env_step_s']:.3g} s" for k in ("step", "step_no_contact",
                                                             "collision", "forward"))
              + " | split " + ", ".join(f"{k} {v:.0%}" for k, v in bd["split"].items()))
    for obj, h in hvr.items():
        if h:
            print(f"{obj}: planned top-{h['planned_top']} hand success "
                  f"{fmt(h['planned_top_success'])} ({h['planned_top_tested']} on the hull) "
                  f"vs random closed FC hands {fmt(h['random_fc_hand_success'])} "
                  f"({h['random_fc_hands_tested']} of {h['random_fc_hands']} on the hull): "
                  f"ratio {fmt(h['ratio'])} (target >= 2; every grasp: "
                  f"{fmt(h['all_grasps']['ratio'])})")
    if skipped:
        print("skipped (time budget): " + ", ".join(skipped))
    print(f"wrote {path}; total {payload['total_s']:.1f} s")


if __name__ == "__main__":
    main()
