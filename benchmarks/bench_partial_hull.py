"""Partial hull vs full hull: seed 000 (Liu & Carpin 2016) Section 7.1, Figs. 6-7.

Random grasps with 4 contacts on a bar (a long thin box; uniformly sampled
surface points, inward face normals, friction 0.5, k-edge pyramids, l1 GWS,
torque scale 1/radius about the bar's centre).  For every grasp we run

* PQHGWS (``gqjax.baselines.reference.pqh_gws``, the partial hull),
* the same C++ code building the complete hull (``quickhull_gws``),
* the scipy Qhull baseline (``qhull_quality``: full hull + exact distance for
  non-force-closure grasps), and scipy's ``ConvexHull`` alone,

check that all values agree, and record points processed, hyperplanes
created and time.  Ratios are full/partial per grasp (the paper's "speedup").

Timing: single thread (BLAS/OpenMP pinned to 1 before numpy loads).  PQHGWS:
one warm-up call per grasp, then the median of ``--repeats`` calls (default
9).  Our full hull: warm-up + 1 call.  scipy: 1 call (Qhull has no caches or
compilation to warm, and a call takes 10 ms to seconds).  Both wall time (perf_counter) and the calling thread's CPU time
(thread_time) are recorded; the headline uses CPU time because it is immune
to other processes on a shared machine (the load average is recorded too).

Usage:
  python benchmarks/bench_partial_hull.py            # full: 200 grasps at k=32 + sweep
  python benchmarks/bench_partial_hull.py --quick    # CPU smoke run (< 2 min)
Writes benchmarks/results/partial_hull[_quick].json and .png.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import cpu_setup  # noqa: E402,F401  (one BLAS thread, float64; before numpy)

import jax  # noqa: E402
import numpy as np  # noqa: E402

import trimesh  # noqa: E402
from scipy.spatial import ConvexHull  # noqa: E402

import gqjax  # noqa: E402
from gqjax.baselines import reference as R
from gqjax.wrench.cones import contact_basis, rim_coefficients  # noqa: E402

from benchmarks import common  # noqa: E402

RESULTS = common.RESULTS
BAR_EXTENTS = (0.30, 0.03, 0.03)  # metres: a 10:1 bar


def bar_grasps(count, m, mu, rng):
    """Contact bases (count, m, 4, 6) of random grasps on the bar.

    Grasps whose wrenches are flat (all contacts on one face: every force has
    the same normal component, W lies in a hyperplane, Qhull refuses it with
    QH6154 and no hull is built) are redrawn; their number is returned.
    """
    mesh = trimesh.creation.box(extents=BAR_EXTENTS)
    radius = float(np.max(np.linalg.norm(mesh.vertices, axis=1)))
    model = gqjax.GraspModel(friction=mu, cone=4, torque_scale=1.0 / radius)
    fn = jax.jit(jax.vmap(lambda p, n: contact_basis(p, n, model)))
    P, N, B = [], [], []
    redrawn = 0
    while len(B) < count:
        pts, fid = trimesh.sample.sample_surface(mesh, m, seed=int(rng.integers(2**31)))
        p, n = np.asarray(pts), -np.asarray(mesh.face_normals[fid])
        b = np.asarray(fn(p[None], n[None]))[0]
        if R.pqh_gws(wrenches_for(b, 4)).rank < 6:
            redrawn += 1
            continue
        P.append(p)
        N.append(n)
        B.append(b)
    return np.array(P), np.array(N), np.array(B), 1.0 / radius, redrawn


def wrenches_for(basis, k):
    """(m,4,6) basis -> (m*k, 6): exactly gqjax.contact_wrench_sets' rows."""
    model = gqjax.GraspModel(friction=0.5, cone=k)
    rim = np.asarray(rim_coefficients(model, jax.numpy.float64))
    return np.einsum("kr,mrd->mkd", rim, basis).reshape(-1, 6)


def timed(fn, arg, repeats, warmup=True):
    """Warm-up + median of `repeats` calls: (result, wall s, thread-CPU s)."""
    out = fn(arg) if warmup else None
    walls, cpus = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.thread_time()
        out = fn(arg)
        c1, w1 = time.thread_time(), time.perf_counter()
        walls.append(w1 - w0)
        cpus.append(c1 - c0)
    return out, float(np.median(walls)), float(np.median(cpus))


def run_k(bases, k, repeats, scipy_count, full_repeats, hull_only_count=0):
    rows = []
    for i, B in enumerate(bases):
        W = wrenches_for(B, k)
        a, aw, ac = timed(R.pqh_gws, W, repeats)
        b, bw, bc = timed(R.quickhull_gws, W, full_repeats)
        row = dict(force_closure=a.force_closure, value=a.value,
                   partial_points=a.points_processed, full_points=b.points_processed,
                   partial_hyperplanes=a.hyperplanes, full_hyperplanes=b.hyperplanes,
                   partial_iterations=a.iterations, partial_cpp_s=a.seconds,
                   full_cpp_s=b.seconds, partial_wall_s=aw, partial_cpu_s=ac,
                   full_wall_s=bw, full_cpu_s=bc)
        scale = a.scale
        err = abs(a.value - b.value) / max(abs(b.value), 1e-3 * scale)
        assert err <= 1e-9 and a.force_closure == b.force_closure, (k, i, a, b)
        if i < scipy_count:
            # One call, no warm-up: Qhull has no caches or compilation, and a
            # call takes 10 ms to seconds here.
            c, cw, cc = timed(R.qhull_quality, W, 1, warmup=False)
            err = abs(a.value - c.value) / max(abs(c.value), 1e-3 * scale)
            assert err <= 1e-9 and a.force_closure == c.force_closure, (k, i, a, c)
            row.update(scipy_wall_s=cw, scipy_cpu_s=cc, scipy_facets=c.facets)
        if i < hull_only_count:  # scipy's ConvexHull alone (no distance step)
            _, hw, hc = timed(ConvexHull, W, 1, warmup=False)
            row.update(convexhull_wall_s=hw, convexhull_cpu_s=hc)
        rows.append(row)
    return rows


def summarize(rows, key_time="cpu"):
    def arr(name):
        return np.array([r[name] for r in rows if name in r], float)

    s = dict(grasps=len(rows), force_closure_fraction=float(np.mean(arr("force_closure"))))
    for what in ("points", "hyperplanes"):
        p, f = arr(f"partial_{what}"), arr(f"full_{what}")
        s[f"partial_{what}_mean"] = float(p.mean())
        s[f"full_{what}_mean"] = float(f.mean())
        s[f"{what}_ratio_mean"] = float(np.mean(f / p))
    for clock in ("cpu", "wall"):
        s[f"partial_{clock}_s_median"] = float(np.median(arr(f"partial_{clock}_s")))
    s["partial_cpp_s_median"] = float(np.median(arr("partial_cpp_s")))
    s["full_cpp_s_median"] = float(np.median(arr("full_cpp_s")))
    for base in ("full", "scipy", "convexhull"):
        for clock in ("cpu", "wall"):
            t = arr(f"{base}_{clock}_s")
            if len(t) == 0:
                continue
            # the partial times of the same grasps (scipy runs on a prefix)
            p = np.array([r[f"partial_{clock}_s"] for r in rows if f"{base}_{clock}_s" in r])
            s[f"{base}_{clock}_s_median"] = float(np.median(t))
            s[f"time_ratio_vs_{base}_{clock}_mean"] = float(np.mean(t / p))
            s[f"time_ratio_vs_{base}_{clock}_of_medians"] = float(np.median(t) / np.median(p))
            s[f"{base}_{clock}_count"] = int(len(t))
    return s


def plot(main_rows, sweep, path, k_main):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 3, figsize=(14, 8))
    idx = np.arange(len(main_rows))
    for j, (what, label) in enumerate([("points", "points processed"),
                                        ("hyperplanes", "hyperplanes created")]):
        p = np.array([r[f"partial_{what}"] for r in main_rows], float)
        f = np.array([r[f"full_{what}"] for r in main_rows], float)
        ax[0, j].semilogy(idx, f, ".", label="full QuickHull (ours)")
        ax[0, j].semilogy(idx, p, ".", label="PQHGWS")
        ax[0, j].set_title(f"k={k_main}: {label} (mean ratio {np.mean(f / p):.1f})")
        ax[0, j].set_xlabel("grasp")
        ax[0, j].legend()
    tp = np.array([r["partial_cpu_s"] for r in main_rows])
    tf = np.array([r["full_cpu_s"] for r in main_rows])
    ax[0, 2].semilogy(idx, 1e3 * tf, ".", label="full QuickHull (ours)")
    sc = [(i, r["scipy_cpu_s"]) for i, r in enumerate(main_rows) if "scipy_cpu_s" in r]
    if sc:
        ax[0, 2].semilogy([i for i, _ in sc], [1e3 * t for _, t in sc], ".", label="scipy Qhull")
    ax[0, 2].semilogy(idx, 1e3 * tp, ".", label="PQHGWS")
    ax[0, 2].set_title(f"k={k_main}: CPU time per grasp [ms]")
    ax[0, 2].set_xlabel("grasp")
    ax[0, 2].legend()
    ks = sorted(sweep)
    for j, (key, label) in enumerate([("points_ratio_mean", "points ratio"),
                                       ("hyperplanes_ratio_mean", "hyperplanes ratio")]):
        ax[1, j].plot(ks, [sweep[k][key] for k in ks], "o-")
        ax[1, j].set_title(f"full / partial: {label} (mean)")
        ax[1, j].set_xlabel("cone edges k")
    ax[1, 2].semilogy(ks, [sweep[k]["time_ratio_vs_full_cpu_mean"] for k in ks], "o-",
                      label="vs full QuickHull (ours)")
    kq = [k for k in ks if "time_ratio_vs_scipy_cpu_mean" in sweep[k]]
    ax[1, 2].semilogy(kq, [sweep[k]["time_ratio_vs_scipy_cpu_mean"] for k in kq], "s-",
                      label="vs scipy Qhull")
    ax[1, 2].axhline(40, color="gray", ls=":", label="seed 000: ~40x")
    ax[1, 2].set_title("time ratio (mean, CPU time)")
    ax[1, 2].set_xlabel("cone edges k")
    ax[1, 2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small CPU smoke run")
    ap.add_argument("--grasps", type=int, default=None, help="grasps at the main k")
    ap.add_argument("--k", type=int, default=32, help="main number of cone edges")
    ap.add_argument("--sweep", type=str, default=None, help="comma-separated k values")
    ap.add_argument("--sweep-grasps", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=None, help="timed calls of PQHGWS")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    quick = args.quick
    grasps = args.grasps or (20 if quick else 200)
    sweep_ks = [int(x) for x in (args.sweep or ("4,8,16,32" if quick else
                                               "4,8,12,16,24,32,48,64")).split(",")]
    sweep_grasps = args.sweep_grasps or (8 if quick else 30)
    repeats = args.repeats or (5 if quick else 9)
    # Calls of 10 ms to seconds vary little: fewer repeats for the baselines.
    full_repeats = 1
    # scipy Qhull takes seconds per grasp at large k: compare on a prefix
    scipy_budget = {k: (sweep_grasps if k <= 32 else (2 if quick else 6)) for k in sweep_ks}

    rng = np.random.default_rng(args.seed)
    t_start = time.time()
    _, _, bases, tscale, redrawn = bar_grasps(grasps, 4, 0.5, rng)
    # The benchmark's wrenches are the engine's: check one grasp against the API.
    P0, N0, B0, _, _ = bar_grasps(1, 4, 0.5, np.random.default_rng(args.seed + 1))
    api = gqjax.contact_wrench_sets(P0[0], N0[0], gqjax.GraspModel(friction=0.5, cone=8,
                                                                   torque_scale=tscale))
    assert np.allclose(wrenches_for(B0[0], 8), np.asarray(api).reshape(-1, 6), atol=1e-14)

    print(f"main experiment: {grasps} grasps, 4 contacts, k={args.k}", flush=True)
    main_rows = run_k(bases, args.k, repeats, grasps, full_repeats,
                      hull_only_count=min(grasps, 10 if quick else 40))
    main_summary = summarize(main_rows)
    sweep = {}
    _, _, sweep_bases, _, redrawn_sweep = bar_grasps(sweep_grasps, 4, 0.5,
                                                     np.random.default_rng(args.seed + 2))
    for k in sweep_ks:
        print(f"sweep k={k}", flush=True)
        rows = run_k(sweep_bases, k, repeats, scipy_budget[k], 1)
        sweep[k] = summarize(rows)
    elapsed = time.time() - t_start

    stem = "partial_hull_quick" if quick else "partial_hull"
    env = common.environment()
    meta = dict(
        benchmark="partial hull vs full hull (seed 000 Sec. 7.1, Figs. 6-7)",
        # the timed code is CPU-only (C++ reference, scipy): the device is the CPU
        device=common.cpu_model(), load_average=list(os.getloadavg()),
        platform=platform.platform(), environment=env,
        params=dict(quick=quick, grasps=grasps, contacts=4, friction=0.5, k_main=args.k,
                    sweep_k=sweep_ks, sweep_grasps=sweep_grasps, scipy_grasps=scipy_budget,
                    repeats_partial=repeats, repeats_full=full_repeats, repeats_scipy=1,
                    convexhull_only_grasps=min(grasps, 10 if quick else 40),
                    bar_extents_m=BAR_EXTENTS, torque_scale=tscale, norm="l1",
                    seed=args.seed, threads=1, timing="median of repeats after 1 warm-up",
                    flat_grasps_redrawn=dict(main=redrawn, sweep=redrawn_sweep)),
        elapsed_s=elapsed,
    )
    out = dict(meta=meta, main=dict(summary=main_summary, grasps=main_rows),
               sweep={str(k): v for k, v in sweep.items()})
    path = common.write_result(stem, out)
    plot(main_rows, sweep, RESULTS / f"{stem}.png", args.k)
    if os.environ.get("OUT"):
        plot(main_rows, sweep, Path(os.environ["OUT"]) / f"{stem}.png", args.k)

    s = main_summary
    print(f"\nDevice: {meta['device']}  (load avg {meta['load_average'][0]:.1f})")
    print(f"k={args.k}: {s['grasps']} grasps, force closure {s['force_closure_fraction']:.0%}")
    print(f"  points processed   partial {s['partial_points_mean']:8.1f}  full "
          f"{s['full_points_mean']:9.1f}  ratio(mean) {s['points_ratio_mean']:7.1f}")
    print(f"  hyperplanes        partial {s['partial_hyperplanes_mean']:8.1f}  full "
          f"{s['full_hyperplanes_mean']:9.1f}  ratio(mean) {s['hyperplanes_ratio_mean']:7.1f}")
    print(f"  CPU time [ms]      partial {1e3 * s['partial_cpu_s_median']:8.3f}  full "
          f"{1e3 * s['full_cpu_s_median']:9.2f}  scipy {1e3 * s['scipy_cpu_s_median']:9.2f}"
          f"  ConvexHull {1e3 * s['convexhull_cpu_s_median']:9.2f}  (medians)")
    print(f"  time ratio (mean)  vs full {s['time_ratio_vs_full_cpu_mean']:7.1f}   vs scipy "
          f"{s['time_ratio_vs_scipy_cpu_mean']:7.1f}   vs ConvexHull only "
          f"{s['time_ratio_vs_convexhull_cpu_mean']:7.1f}   (wall: vs scipy "
          f"{s['time_ratio_vs_scipy_wall_mean']:.1f})")
    print("\n   k  grasps  FC%   pts ratio  hyp ratio  t/full  t/scipy  partial ms  full ms  scipy ms")
    for k in sweep_ks:
        v = sweep[k]
        print(f"{k:4d} {v['grasps']:7d} {100 * v['force_closure_fraction']:4.0f} "
              f"{v['points_ratio_mean']:10.1f} {v['hyperplanes_ratio_mean']:10.1f} "
              f"{v['time_ratio_vs_full_cpu_mean']:7.1f} "
              f"{v.get('time_ratio_vs_scipy_cpu_mean', float('nan')):8.1f} "
              f"{1e3 * v['partial_cpu_s_median']:11.3f} {1e3 * v['full_cpu_s_median']:8.2f} "
              f"{1e3 * v.get('scipy_cpu_s_median', float('nan')):9.2f}")
    print(f"\nwrote {path} and .png  ({elapsed:.0f} s)")


if __name__ == "__main__":
    main()
