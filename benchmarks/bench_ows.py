"""Object wrench space metric: seed 000 (Liu & Carpin 2016) Section 7.2, Figs. 8-9.

One object (the cereal box of ../shared/meshes, a trimesh box if absent), its
OWS computed once (``gqjax.metrics.object_wrench_space``: face-normal cones,
``--cone-samples`` unit forces on each cone's boundary plus its axis; its hull
vertex count is recorded), and ``--grasps`` force-closure grasps of 4 contacts
(Ferrari-Canny Q > 1e-6, so that none sits on the force-closure boundary)
sampled uniformly on the surface (inward face normals, friction 0.5, k-edge
pyramids, L1 GWS, torques about the centre of mass scaled by 1/radius).  The
OWS, its Borst ellipsoid and the grasps' wrenches are prepared before any
timing, as in the paper ("the preliminary computation of OWS ... is excluded").

Methods of Fig. 8 (time per grasp):

1. ``brute_force``: scipy Qhull of the GWS + Eqs. 8-9 over all (vertex, facet)
   pairs (numpy);
2. ``cpp_pqhows``: the C++ PQHOWS reference (``gqjax.baselines.reference.pqh_ows``);
   ``cpp_brute_force`` is the same C++ code with the complete hull;
3. ``ellipsoid_quickhull``: Borst et al.: map W by ``L^-1`` (``A = L L^T``,
   the OWS's centred minimum-volume enclosing ellipsoid) and take the
   inradius of scipy Qhull's complete hull;
4. ``ellipsoid_partial_hull``: the same with the C++ PQHGWS
   (``reference.pqh_gws``), and ``engine_ellipsoid`` with the GPU engine
   (``gqjax.ellipsoid_task_quality``);
5. ``engine_ows``: the GPU engine (``gqjax.ows_quality``), for the same
   linearized cones and for exact cones.

CPU methods are timed per grasp (``perf_counter``, one call).  Engine methods
run the whole batch: the first call (compilation included) is reported
separately, then the median of ``--repeats`` calls with ``block_until_ready``;
the per-grasp time is batch time / batch size.  Throughput (the issue's
target: >= 1e4 Q_OWS/s on one H100 with exact cones and ~500 OWS vertices) is
measured on a larger batch of distinct force-closure grasps.

Fig. 9: relative error ``|Q_OWS - Q_ell| / Q_OWS`` of the ellipsoid
approximation, per grasp (exact Q from the brute force for linearized cones,
from the engine for exact cones).

Usage:
  python benchmarks/bench_ows.py            # full (GPU): 200 grasps, 8192-grasp throughput
  python benchmarks/bench_ows.py --extra    # + exact-cone f64 and ellipsoid engine runs
  python benchmarks/bench_ows.py --quick    # CPU smoke run
Writes benchmarks/results/ows[_quick].json and .png.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import cpu_setup  # noqa: E402,F401  (one BLAS thread, float64; before numpy)

import jax  # noqa: E402
import numpy as np  # noqa: E402

import trimesh  # noqa: E402
from scipy.linalg import solve_triangular  # noqa: E402
from scipy.spatial import ConvexHull  # noqa: E402

import gqjax  # noqa: E402
from gqjax.geometry import mesh as contacts
from gqjax.metrics.object_wrench_space import (borst_ellipsoid, ellipsoid_task_quality,  # noqa: E402
                                       object_wrench_space, ows_quality)

from benchmarks import common  # noqa: E402

try:
    from gqjax.baselines import reference as REF
except ImportError:  # C++ extension not built on this machine
    REF = None

SHARED = ROOT.parent / "shared"
MESH = SHARED / "meshes" / "cereal.stl"
FRICTION = 0.5
CONTACTS = 4
# Grasps are kept when their Ferrari-Canny quality exceeds this (wrench
# scale ~1: the torque scale is 1/radius and forces have unit normal part).
MIN_QUALITY = 1e-6


def load_object():
    if MESH.exists():
        return trimesh.load(MESH, force="mesh"), str(MESH.name)
    return trimesh.creation.box(extents=(0.1, 0.03, 0.15)), "trimesh box 0.10x0.03x0.15"


def surface_grasps(mesh, n, seed):
    """``n`` grasps of CONTACTS points sampled uniformly on the surface, inward face normals."""
    pts, fidx = trimesh.sample.sample_surface(mesh, n * CONTACTS, seed=seed)
    return (pts.reshape(n, CONTACTS, 3),
            -np.asarray(mesh.face_normals)[fidx].reshape(n, CONTACTS, 3))


def sample_grasps(mesh, model, n, seed, batch=256):
    """``n`` grasps with Ferrari-Canny Q > MIN_QUALITY under ``model``.

    Filtered with the C++ PQHGWS on the CPU when the extension is built (no
    engine compile); otherwise with :func:`gqjax.ferrari_canny`.
    """
    P, N = [], []
    have = 0
    while have < n:
        p, nn = surface_grasps(mesh, batch, seed)
        seed += 1
        if REF is not None:
            fc = np.array([REF.pqh_gws(np.asarray(gqjax.contact_wrench_sets(a, b, model))
                                       .reshape(-1, 6)).value > MIN_QUALITY
                           for a, b in zip(p, nn)])
        else:
            fc = np.asarray(gqjax.ferrari_canny(p, nn, model).value) > MIN_QUALITY
        P.append(p[fc])
        N.append(nn[fc])
        have += int(fc.sum())
    return np.concatenate(P)[:n], np.concatenate(N)[:n]


# ---------------------------------------------------------------------------
# CPU methods (one grasp each)
# ---------------------------------------------------------------------------

def brute_force(W, V):
    """Seed 000 Eqs. 8-9 on the complete scipy hull."""
    hull = ConvexHull(W)
    nrm, b = hull.equations[:, :-1], hull.equations[:, -1]
    off = -b
    if np.min(off) <= 0:
        return np.nan, len(hull.equations)
    d = V @ nrm.T
    r = np.where(d > 0, off[None, :] / np.where(d > 0, d, 1.0), np.inf)
    return float(np.min(r)), len(hull.equations)


def ellipsoid_quickhull(W, L):
    Wt = solve_triangular(L, W.T, lower=True).T
    off = -ConvexHull(Wt).equations[:, -1]
    return float(np.min(off)) if np.min(off) > 0 else np.nan


def time_per_grasp(fn, items):
    vals, times = [], []
    for it in items:
        t0 = time.perf_counter()
        v = fn(*it)
        times.append(time.perf_counter() - t0)
        vals.append(v)
    return vals, np.asarray(times)


def summary(times):
    t = np.asarray(times, float)
    return {"median_s": float(np.median(t)), "mean_s": float(np.mean(t)),
            "p90_s": float(np.percentile(t, 90)), "total_s": float(np.sum(t))}


def statuses(q):
    st = np.asarray(q.status)
    vals, counts = np.unique(st, return_counts=True)
    def name(v):
        return "|".join(f.name for f in gqjax.Status if v & f) or "0"

    return {name(int(v)): int(c) for v, c in zip(vals, counts)}


def engine_run(fn, repeats):
    """Timing of a batched engine call: first call (compile) and the median."""
    res = common.time_call(fn, repeats=repeats)
    return res


def rel_errors(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b) & (b > 0)
    return np.abs(a[ok] - b[ok]) / b[ok]


def err_stats(e):
    if len(e) == 0:
        return {"n": 0}
    return {"n": int(len(e)), "max": float(np.max(e)), "median": float(np.median(e)),
            "mean": float(np.mean(e)), "p90": float(np.percentile(e, 90))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small CPU run")
    ap.add_argument("--grasps", type=int, default=None, help="grasps of Figs. 8-9 (200)")
    ap.add_argument("--edges", type=int, default=8, help="pyramid edges k of the GWS")
    ap.add_argument("--cone-samples", type=int, default=4, help="OWS unit forces per cone rim")
    ap.add_argument("--throughput", type=int, default=None,
                    help="force-closure grasps timed for throughput (8192; quick: skipped)")
    ap.add_argument("--tp-chunk", type=int, default=8192, help="engine chunk of the throughput runs")
    ap.add_argument("--tp-pool-factor", type=int, default=6,
                    help="unfiltered pool = factor x throughput grasps (about 23%% are kept)")
    ap.add_argument("--extra", action="store_true",
                    help="also exact-cone f64 and ellipsoid engine runs (more compiles)")
    ap.add_argument("--repeats", type=int, default=None, help="engine repeats (5; quick 2)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    quick = args.quick
    n = args.grasps or (8 if quick else 200)
    n_tp = args.throughput if args.throughput is not None else (0 if quick else 8192)
    repeats = args.repeats or (1 if quick else 5)

    mesh, mesh_name = load_object()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # degenerate faces of the STL, noted below
        center = contacts.center_of_mass(mesh)
        s = contacts.radius_torque_scale(np.asarray(mesh.vertices), center)
        t0 = time.perf_counter()
        V = object_wrench_space(mesh, FRICTION, center=center, torque_scale=s,
                                cone_samples=args.cone_samples, cache=False)
        ows_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    A = borst_ellipsoid(V)
    mvee_s = time.perf_counter() - t0
    L = np.linalg.cholesky(A)
    lin = gqjax.GraspModel(friction=FRICTION, cone=args.edges, torque_scale=s, center=center)
    exact = lin.replace(cone="exact")
    print(f"object {mesh_name}: OWS {len(V)} hull vertices ({ows_s:.2f} s), "
          f"Borst ellipsoid {mvee_s:.2f} s", flush=True)

    P, N = sample_grasps(mesh, lin, n, args.seed, batch=128 if quick else 1024)
    W = np.stack([np.asarray(gqjax.contact_wrench_sets(p, q, lin)).reshape(-1, 6)
                  for p, q in zip(P, N)])
    rows, methods, timing = [], {}, {}

    # 1. brute force (scipy Qhull + Eqs. 8-9)
    vals, t = time_per_grasp(lambda w: brute_force(w, V), [(w,) for w in W])
    q_brute = np.array([v[0] for v in vals])
    methods["brute_force"] = {**summary(t), "facets_mean": float(np.mean([v[1] for v in vals]))}
    timing["brute_force"] = t
    # 2. C++ PQHOWS and its complete-hull brute force
    if REF is not None:
        res, t = time_per_grasp(lambda w: REF.pqh_ows(w, V), [(w,) for w in W])
        q_cpp = np.array([r.value if r.force_closure else np.nan for r in res])
        methods["cpp_pqhows"] = {**summary(t), "cpp_seconds_median": float(
            np.median([r.seconds for r in res])),
            "hyperplanes_mean": float(np.mean([r.hyperplanes for r in res]))}
        timing["cpp_pqhows"] = t
        res, t = time_per_grasp(lambda w: REF.brute_force_ows(w, V), [(w,) for w in W])
        methods["cpp_brute_force"] = {**summary(t), "hyperplanes_mean": float(
            np.mean([r.hyperplanes for r in res]))}
        timing["cpp_brute_force"] = t
    else:
        q_cpp = None
    # 3. ellipsoid + QuickHull (scipy)
    vals, t = time_per_grasp(lambda w: ellipsoid_quickhull(w, L), [(w,) for w in W])
    q_ell_qh = np.array(vals)
    methods["ellipsoid_quickhull"] = summary(t)
    timing["ellipsoid_quickhull"] = t
    # 4. ellipsoid + partial hull (C++ PQHGWS on L^-1 W)
    if REF is not None:
        Wt = [solve_triangular(L, w.T, lower=True).T for w in W]
        res, t = time_per_grasp(lambda w: REF.pqh_gws(w), [(w,) for w in Wt])
        q_ell_pqh = np.array([r.value for r in res])
        methods["ellipsoid_partial_hull_cpp"] = summary(t)
        timing["ellipsoid_partial_hull_cpp"] = t
    else:
        q_ell_pqh = None

    # 4b/5. engine, whole batch.  Every distinct (model, dtype, task kind,
    # batch bucket) is one compile, so the default runs only what Figs. 8-9
    # and the throughput target need; --extra adds the exact-cone f64 and
    # ellipsoid engine runs.
    engine = {}
    runs = {"engine_ows_linear_f64": lambda: ows_quality(P, N, lin, V)}
    if args.extra:
        runs["engine_ellipsoid_linear_f64"] = lambda: ellipsoid_task_quality(P, N, lin, A)
    if args.extra:
        runs["engine_ows_exact_f64"] = lambda: ows_quality(P, N, exact, V)
        runs["engine_ellipsoid_exact_f64"] = lambda: ellipsoid_task_quality(P, N, exact, A)
    results = {}
    for name, fn in runs.items():
        r = engine_run(fn, repeats)
        q = fn()
        results[name] = q
        engine[name] = {"first_call_s": r["first_s"], "compile_s": r["compile_s"],
                        "batch_median_s": r["median_s"], "per_grasp_s": r["median_s"] / n,
                        "grasps_per_s": n / r["median_s"], "statuses": statuses(q),
                        "iterations_mean": float(np.mean(np.asarray(q.iterations)))}
        print(f"{name}: {r['median_s']:.4f} s / {n} grasps (first call {r['first_s']:.1f} s)",
              flush=True)

    # Throughput (the target): exact cones, float32, the same OWS.
    # A pool of unfiltered surface grasps is solved once (compile included);
    # its force-closure rows with Q > MIN_QUALITY are then timed in whole
    # chunks of --tp-chunk grasps, so both calls share one compiled program.
    throughput = {}
    V32 = V.astype(np.float32)
    if n_tp > 0:
        chunk = args.tp_chunk
        pool = max(n_tp, chunk) * args.tp_pool_factor
        pool = -(-pool // chunk) * chunk
        Pp, Np = surface_grasps(mesh, pool, args.seed + 1000)
        Pp, Np = Pp.astype(np.float32), Np.astype(np.float32)
        t0 = time.perf_counter()
        qp = common.block(ows_quality(Pp, Np, exact, V32, chunk_size=chunk))
        pool_s = time.perf_counter() - t0
        keep = np.flatnonzero(np.asarray(qp.force_closure) & (np.asarray(qp.value) > MIN_QUALITY))
        ntime = min(len(keep) // chunk * chunk, -(-n_tp // chunk) * chunk)
        throughput["pool"] = {"grasps": pool, "first_call_s": pool_s,
                              "force_closure": int(len(keep)), "statuses": statuses(qp)}
        print(f"throughput pool: {pool} grasps, {len(keep)} force closure, "
              f"{pool_s:.1f} s (compile included)", flush=True)
        if ntime == 0:
            print("throughput: too few force-closure grasps in the pool for one chunk; "
                  "raise --tp-pool-factor", flush=True)
        else:
            Pt, Nt = Pp[keep[:ntime]], Np[keep[:ntime]]
            r = common.time_call(lambda: ows_quality(Pt, Nt, exact, V32, chunk_size=chunk),
                                 repeats=max(2, repeats // 2), warmup=0)
            q = ows_quality(Pt, Nt, exact, V32, chunk_size=chunk)
            it = np.asarray(q.iterations)
            throughput["ows_exact_f32"] = {
                "grasps": ntime, "chunk_size": chunk, "batch_median_s": r["median_s"],
                "times_s": r["times_s"], "grasps_per_s": ntime / r["median_s"],
                "statuses": statuses(q), "iterations_mean": float(it.mean()),
                "iterations_max": int(it.max()),
                "target_grasps_per_s": 1e4, "meets_target": bool(ntime / r["median_s"] >= 1e4)}
            print(f"throughput ows_exact_f32: {ntime / r['median_s']:.4g} grasps/s "
                  f"({ntime} force-closure grasps)", flush=True)

    # Accuracy
    q_lin = np.asarray(results["engine_ows_linear_f64"].value)
    q_lin_fc = np.asarray(results["engine_ows_linear_f64"].force_closure)
    q_eng_lin = np.where(q_lin_fc, q_lin, np.nan)
    accuracy = {
        "engine_vs_brute_force": err_stats(rel_errors(q_eng_lin, q_brute)),
        "engine_vs_brute_force_over_1e-9": int(np.sum(rel_errors(q_eng_lin, q_brute) > 1e-9)),
    }
    if "engine_ellipsoid_linear_f64" in results:
        accuracy["ellipsoid_engine_vs_quickhull"] = err_stats(rel_errors(
            np.asarray(results["engine_ellipsoid_linear_f64"].value), q_ell_qh))
    if q_cpp is not None:
        accuracy["engine_vs_cpp_pqhows"] = err_stats(rel_errors(q_eng_lin, q_cpp))
        accuracy["cpp_pqhows_vs_brute_force"] = err_stats(rel_errors(q_cpp, q_brute))
        accuracy["ellipsoid_cpp_pqhgws_vs_quickhull"] = err_stats(rel_errors(q_ell_pqh, q_ell_qh))
    # Fig. 9: ellipsoid approximation error
    fig9_lin = np.abs(q_brute - q_ell_qh) / np.abs(q_brute)
    fig9 = {"linear": err_stats(fig9_lin[np.isfinite(fig9_lin)])}
    fig9_ex, q_ex = None, None
    if "engine_ows_exact_f64" in results:
        q_ex = np.asarray(results["engine_ows_exact_f64"].value)
        q_ex_ell = np.asarray(results["engine_ellipsoid_exact_f64"].value)
        fig9_ex = np.abs(q_ex - q_ex_ell) / np.abs(q_ex)
        fig9["exact"] = err_stats(fig9_ex[np.isfinite(fig9_ex)])
        accuracy["linear_over_exact_ratio"] = err_stats(q_brute / q_ex)

    payload = {
        "benchmark": "ows (seed 000 Section 7.2, Figs. 8-9)",
        "environment": common.environment(),
        "load_average": list(os.getloadavg()),
        "params": {"quick": quick, "object": mesh_name, "friction": FRICTION,
                   "contacts": CONTACTS, "edges": args.edges, "norm": "l1",
                   "cone_samples": args.cone_samples, "ows_normals": "face",
                   "ows_hull_vertices": int(len(V)), "torque_scale": s,
                   "center": center.tolist(), "grasps": n, "throughput_grasps": n_tp,
                   "repeats": repeats, "seed": args.seed, "min_ferrari_canny": MIN_QUALITY,
                   "extra": bool(args.extra), "tp_chunk": args.tp_chunk,
                   "tp_pool_factor": args.tp_pool_factor,
                   "engine_timing": "first call (compile) separately, then median of repeats "
                                    "with block_until_ready; per grasp = batch time / batch",
                   "engine_tol_exact": {"float64": gqjax.Config().resolve(
                       np.float64, exact=True, generators=0).tol,
                       "float32": gqjax.Config().resolve(np.float32, exact=True,
                                                         generators=0).tol}},
        "setup_s": {"ows": ows_s, "borst_ellipsoid": mvee_s},
        "elapsed_s": time.perf_counter() - t_start,
        "cpu_methods_per_grasp": methods,
        "engine": engine,
        "throughput": throughput,
        "accuracy": accuracy,
        "fig9_relative_error": fig9,
        "per_grasp": {"q_brute_force": q_brute, "q_ellipsoid_quickhull": q_ell_qh,
                      "q_engine_linear": q_lin, "q_engine_exact": q_ex,
                      **{f"t_{k}": v for k, v in timing.items()}},
    }
    name = "ows_quick" if quick else "ows"
    path = common.write_result(name, payload)
    plot(path.with_suffix(".png"), timing, engine, n, fig9_lin, fig9_ex, len(V),
         payload["environment"]["device"])

    rows = [[k, v["median_s"], v["mean_s"]] for k, v in methods.items()]
    rows += [[k, v["per_grasp_s"], v["per_grasp_s"]] for k, v in engine.items()]
    print(common.table(rows, ["method", "median s/grasp", "mean s/grasp"]))
    print(common.table([[k, v.get("max", float("nan")), v.get("median", float("nan"))]
                        for k, v in {**{f"fig9_{k}": v for k, v in fig9.items()},
                                     **{k: v for k, v in accuracy.items()
                                        if isinstance(v, dict)}}.items()],
                       ["relative error", "max", "median"]))
    if throughput:
        print(common.table([[k, v["grasps"], v["grasps_per_s"]] for k, v in throughput.items()
                            if "grasps_per_s" in v], ["throughput", "grasps", "grasps/s"]))
    print(f"wrote {path} ({payload['elapsed_s']:.0f} s)")


def plot(path, timing, engine, n, fig9_lin, fig9_ex, nv, device):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    x = np.arange(n)
    for name, t in timing.items():
        ax[0].plot(x, t, lw=1, label=name)
    for name, e in engine.items():
        ax[0].plot(x, np.full(n, e["per_grasp_s"]), lw=1.5, ls="--",
                   label=f"{name} (batch / {n})")
    ax[0].set_yscale("log")
    ax[0].set_xlabel("grasp")
    ax[0].set_ylabel("time per grasp [s]")
    ax[0].set_title(f"Fig. 8: Q_OWS time, OWS of {nv} vertices ({device})")
    ax[0].legend(fontsize=6)
    ax[1].plot(x, fig9_lin, ".", label="linearized cones (vs brute force)")
    if fig9_ex is not None:
        ax[1].plot(x, fig9_ex, "x", label="exact cones (engine)")
    ax[1].set_yscale("log")
    ax[1].set_xlabel("grasp")
    ax[1].set_ylabel("|Q_OWS - Q_ellipsoid| / Q_OWS")
    ax[1].set_title("Fig. 9: Borst et al. ellipsoid approximation error")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    out = os.environ.get("OUT")
    if out:
        fig.savefig(Path(out) / path.name, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
