"""Engine throughput (issue 3): grasps/s on the GPU beside scipy Qhull and the C++ reference.

Workloads (issue 3): L1 m=4 k=8; L1 m=4 k=32 (seed 000's); exact L1 m=4;
exact L-inf m=3,4,5 with mu=0.3 (seed 002's; norm "linf0", each finger
0..1 of unit normal force, is seed 002's normalisation and is run too).
Exact cones use tol 1e-4 relative.  Contacts are random points on a
0.2 x 0.06 x 0.04 m box with inward normals, torque scale 1/max radius.

For each workload: compile time (first call minus steady state), steady
throughput at a batch of ``--batch`` grasps (median of ``--repeats``),
iteration statistics and status counts, the distance phase alone, and the
CPU baselines in the same process: scipy Qhull (one core, and all cores with
a process pool) and the C++ partial hull (one core) where the wrench set is
finite.  Exact cones have no finite Qhull input; their Qhull baseline is the
inscribed 64-edge pyramid, which is an approximation (stated in the JSON).

Usage:
  python benchmarks/bench_engine.py --quick          # CPU smoke run
  python benchmarks/bench_engine.py                  # full (GPU)
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

WORKLOADS = [
    # name, m, cone, norm, friction, tol
    ("l1_m4_k8", 4, 8, "l1", 0.5, None),
    ("exact_l1_m4", 4, "exact", "l1", 0.5, 1e-4),
    ("exact_linf_m5", 5, "exact", "linf", 0.3, 1e-4),
    ("l1_m4_k32", 4, 32, "l1", 0.5, None),
    ("exact_linf_m3", 3, "exact", "linf", 0.3, 1e-4),
    ("exact_linf_m4", 4, "exact", "linf", 0.3, 1e-4),
    ("exact_linf0_m5", 5, "exact", "linf0", 0.3, 1e-4),
]
EXTENTS = (0.2, 0.06, 0.04)
TARGETS = {"l1_m4_k8": 1e6, "exact_l1_m4": 1e6, "exact_linf_m5": 1e5}


def qhull_value(w):
    from gqjax.baselines.reference import qhull_quality

    return qhull_quality(w).value


def _qhull_many(ws):
    return [qhull_value(w) for w in ws]


def wrench_sets(points, normals, model, k_for_exact=64):
    import gqjax

    lin = model if model.linearized else model.replace(cone=k_for_exact)
    ws = []
    for p, n in zip(points, normals):
        s = np.asarray(gqjax.contact_wrench_sets(p, n, lin), dtype=np.float64)
        if model.norm == "l1":
            ws.append(s.reshape(-1, 6))
        else:
            ws.append(None)  # L-inf needs the explicit Minkowski sum: too large for Qhull
    return ws


def time_baselines(points, normals, model, n_single, pool_size):
    """scipy Qhull (1 core and a pool) and the C++ partial hull on CPU."""
    out = {}
    ws = [w for w in wrench_sets(points[:n_single * pool_size], normals[:n_single * pool_size],
                                 model) if w is not None]
    if not ws:
        return {"note": "L-inf wrench sets are Minkowski sums of k^m points; no Qhull run"}
    try:
        from gqjax.baselines import reference
    except Exception as exc:  # extension missing
        return {"error": f"gqjax.baselines.reference unavailable: {exc}"}
    single = ws[:n_single]
    t0 = time.perf_counter()
    for w in single:
        reference.qhull_quality(w)
    t = (time.perf_counter() - t0) / len(single)
    out["qhull_one_core_s_per_grasp"] = t
    out["qhull_one_core_grasps_per_s"] = 1.0 / t
    if pool_size > 1 and len(ws) >= pool_size:
        chunks = [ws[i::pool_size] for i in range(pool_size)]
        with mp.get_context("spawn").Pool(pool_size) as pool:
            pool.map(_qhull_many, [c[:1] for c in chunks])  # warm the workers
            t0 = time.perf_counter()
            pool.map(_qhull_many, chunks)
            tp = time.perf_counter() - t0
        out["qhull_all_cores_grasps_per_s"] = len(ws) / tp
        out["qhull_pool_processes"] = pool_size
    if hasattr(reference, "pqh_gws"):
        t0 = time.perf_counter()
        for w in single:
            reference.pqh_gws(w)
        t = (time.perf_counter() - t0) / len(single)
        out["cpp_pqh_one_core_grasps_per_s"] = 1.0 / t
    if not model.linearized:
        out["note"] = "exact cone: Qhull/C++ run on the inscribed 64-edge pyramid (approximate)"
    return out


def distance_phase_fn(model, tol, B, m):
    """A jitted ``(points, normals) -> iterations`` running only Wolfe's
    distance phase on a float32 batch of ``B`` grasps of ``m`` contacts."""
    import jax
    import jax.numpy as jnp

    import gqjax
    from gqjax import distance, hull_growth, quality
    from gqjax.wrench import support
    from gqjax.wrench import cones as wrench

    cfg = gqjax.Config(tol=tol).resolve(jnp.float32, exact=not model.linearized,
                                        generators=m * (model.edges if model.linearized else 0))

    @jax.jit
    def dist_only(p, n):
        mask = jnp.ones((B, m), bool)
        basis = jax.vmap(lambda a, b: wrench.contact_basis(a, b, model))(p, n)
        rim = None
        if model.linearized:
            rim = jnp.broadcast_to(wrench.rim_coefficients(model, jnp.float32),
                                   (B, model.edges, 4))
        orc = support.ContactOracle(basis, rim, mask, model.norm)
        tols = jax.vmap(lambda o: quality.tolerances(cfg, o.scale()))(orc)
        d = jax.vmap(lambda o, t: distance.min_norm_point(
            o, gap_tol=lambda v: hull_growth.gap_tol(t, v), zero_tol=t.round_tol,
            dup_tol=t.dup_tol, max_iters=cfg.distance_iters))(orc, tols)
        return d.iterations

    return dist_only


def run_workload(spec, args, rng):
    import jax.numpy as jnp

    import gqjax

    name, m, cone, norm, mu, tol = spec
    B = args.batch
    pts, nrm = common.box_contacts(rng, B, m, EXTENTS)
    radius = float(np.linalg.norm(np.asarray(EXTENTS) / 2))
    model = gqjax.GraspModel(friction=mu, cone=cone, norm=norm, torque_scale=1.0 / radius)
    P = jnp.asarray(pts, jnp.float32)
    N = jnp.asarray(nrm, jnp.float32)

    def call():
        return gqjax.ferrari_canny(P, N, model, tol=tol, chunk_size=args.chunk).value

    timing = common.time_call(call, repeats=args.repeats)
    q = gqjax.ferrari_canny(P, N, model, tol=tol, chunk_size=args.chunk)
    st = np.asarray(q.status)
    it = np.asarray(q.iterations)
    res = {
        "workload": name, "m": m, "cone": cone, "norm": norm, "friction": mu, "tol": tol,
        "batch": B, "chunk": args.chunk, "timing": timing,
        "grasps_per_s": B / timing["median_s"],
        "iterations": {"mean": float(it.mean()), "p50": float(np.median(it)),
                       "p99": float(np.percentile(it, 99)), "max": int(it.max())},
        "status_counts": {str(gqjax.Status(int(s))): int(c)
                          for s, c in zip(*np.unique(st, return_counts=True))},
        "force_closure_fraction": float(np.mean(np.asarray(q.force_closure))),
    }
    # Distance phase alone: how much of the time is Wolfe's.
    dist_only = distance_phase_fn(model, tol, B, m)
    if B <= (args.chunk or B):
        res["distance_phase"] = common.time_call(lambda: dist_only(P, N), repeats=args.repeats)
    res["baselines"] = time_baselines(pts, nrm, model, args.qhull_grasps(m, cone),
                                      args.pool)
    qs = res["baselines"].get("qhull_one_core_grasps_per_s")
    if qs:
        res["speedup_vs_qhull_one_core"] = res["grasps_per_s"] / qs
    if name in TARGETS:
        res["target_grasps_per_s"] = TARGETS[name]
        res["target_met"] = res["grasps_per_s"] >= TARGETS[name]
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small CPU run")
    ap.add_argument("--batch", type=int, default=None)
    ap.add_argument("--chunk", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--pool", type=int, default=None, help="processes for the Qhull pool")
    ap.add_argument("--only", nargs="*", default=None, help="workload names to run")
    ap.add_argument("--big", type=int, default=0, help="also run L1 k=8 on this many grasps")
    ap.add_argument("--name", default=None, help="result file name")
    args = ap.parse_args(argv)
    if args.quick:
        args.batch = args.batch or 64
        args.repeats = 1
        args.pool = args.pool or 1
    args.batch = args.batch or (1 << 17)
    args.pool = args.pool or os.cpu_count() or 1
    n_small = 5 if args.quick else 60
    args.qhull_grasps = lambda m, cone: max(2, n_small // (8 if cone == 32 or cone == "exact"
                                                            else 1))
    rng = np.random.default_rng(0)
    env = common.environment()
    name = args.name or ("engine_quick" if args.quick else "engine_" + env["device"].replace(
        " ", "_"))
    payload = {"benchmark": "engine throughput (issue 3)", "environment": env,
               "params": {"batch": args.batch, "chunk": args.chunk, "repeats": args.repeats,
                          "box_extents_m": EXTENTS, "dtype": "float32"},
               "workloads": []}
    rows = []
    for spec in WORKLOADS:
        if args.only and spec[0] not in args.only:
            continue
        t0 = time.time()
        try:
            res = run_workload(spec, args, rng)
        except Exception as exc:  # keep the other workloads' numbers
            res = {"workload": spec[0], "error": repr(exc)}
        res["wall_s"] = time.time() - t0
        payload["workloads"].append(res)
        common.write_result(name, payload)
        rows.append([res["workload"], res.get("grasps_per_s", float("nan")),
                     res.get("timing", {}).get("compile_s", float("nan")),
                     res.get("iterations", {}).get("mean", float("nan")),
                     res.get("iterations", {}).get("max", -1),
                     res.get("speedup_vs_qhull_one_core", float("nan"))])
        print(common.table(rows[-1:], ["workload", "grasps/s", "compile s", "it mean",
                                        "it max", "x qhull1"]), flush=True)
    if args.big:
        import jax.numpy as jnp

        import gqjax

        pts, nrm = common.box_contacts(rng, args.big, 4, EXTENTS)
        model = gqjax.GraspModel(friction=0.5, cone=8, torque_scale=1.0 / float(
            np.linalg.norm(np.asarray(EXTENTS) / 2)))
        t0 = time.perf_counter()
        q = gqjax.ferrari_canny(jnp.asarray(pts, jnp.float32), jnp.asarray(nrm, jnp.float32),
                                model)
        common.block(q.value)
        dt = time.perf_counter() - t0
        payload["big_batch"] = {"grasps": args.big, "seconds": dt, "grasps_per_s": args.big / dt,
                                "converged_fraction": float(np.mean(np.asarray(q.status) & 1))}
        common.write_result(name, payload)
    print()
    print(common.table(rows, ["workload", "grasps/s", "compile s", "it mean", "it max",
                              "x qhull1"]))
    return payload


if __name__ == "__main__":
    main()
