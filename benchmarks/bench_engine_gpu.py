"""Issue 20's benchmark: the compiled engine's CUDA handler through the public
``ferrari_canny`` call, beside this machine's CPU baselines in one process.

Workloads (issue 20): L1 m=4 k=8, L1 m=4 k=32, exact L1 m=4 (tol 1e-4),
exact L-inf m=3, 4, 5 (mu 0.3, tol 1e-4), each on random box grasps
(0.2 x 0.06 x 0.04 m) and random mesh grasps (``--mesh``, default the
shared bottle when present, else a built-in annulus), float32, torque
scale 1 / max radius.  Per workload and source:

* the first call (compile included) and the median of ``--repeats`` steady
  calls at ``--batch`` grasps; grasps/s over all grasps, the rate of
  force-closure grasps found, and the throughput of a batch made only of
  force-closure grasps (tiled from the first run's);
* status counts, mean iterations and buffer peaks;
* on the host CPU in the same process: scipy Qhull on one core and on a
  ``--pool`` of processes, the C++ reference ``pqh_gws`` on one core (exact
  cones: on the inscribed 64-edge pyramid, an approximation), and the
  compiled engine's CPU handler on all cores.

Then one ``--big`` batch (default 10^7 L1 m=4 k=8 box grasps) in one call,
chunked by the public driver.

    python benchmarks/bench_engine_gpu.py [--batch 65536] [--only l1_m4_k8 ...]

Writes benchmarks/results/engine_gpu.json (and $OUT/engine_gpu.json).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

WORKLOADS = [  # name, m, cone, norm, friction, tol
    ("l1_m4_k8", 4, 8, "l1", 0.5, None),
    ("l1_m4_k32", 4, 32, "l1", 0.5, None),
    ("exact_l1_m4", 4, "exact", "l1", 0.5, 1e-4),
    ("exact_linf_m3", 3, "exact", "linf", 0.3, 1e-4),
    ("exact_linf_m4", 4, "exact", "linf", 0.3, 1e-4),
    ("exact_linf_m5", 5, "exact", "linf", 0.3, 1e-4),
]
TARGETS = {"l1_m4_k8": 1e6, "exact_l1_m4": 1e6, "exact_linf_m5": 1e5}
SHARED_MESH = Path(__file__).resolve().parents[2] / "shared" / "meshes" / "bottle.stl"


def mesh_source(path):
    import trimesh

    if path:
        mesh = trimesh.load(path, force="mesh")
        return mesh, Path(path).name
    mesh = trimesh.creation.annulus(r_min=0.02, r_max=0.05, height=0.04, sections=24)
    return mesh, "built-in annulus"


def grasps(source, mesh, n, m, seed):
    rng = np.random.default_rng(seed)
    if source == "box":
        p, nrm = common.box_contacts(rng, n, m)
    else:
        import trimesh

        pts, faces = trimesh.sample.sample_surface(mesh, n * m, seed=seed)
        p = (np.asarray(pts) - mesh.centroid).reshape(n, m, 3)
        nrm = -np.asarray(mesh.face_normals)[faces].reshape(n, m, 3)
    return p.astype(np.float32), nrm.astype(np.float32)


def run_one(gqjax, jax, name, m, cone, norm, mu, tol, source, mesh, a):
    from gqjax import defaults
    p, n = grasps(source, mesh, a.batch, m, seed=20)
    scale = 1.0 / float(np.max(np.linalg.norm(p.reshape(-1, 3), axis=1)))
    model = gqjax.GraspModel(friction=mu, cone=cone, norm=norm, torque_scale=scale)
    fn = lambda p_=p, n_=n: gqjax.ferrari_canny(p_, n_, model, tol=tol).value  # noqa: E731
    t = common.time_call(fn, repeats=a.repeats)
    q = gqjax.ferrari_canny(p, n, model, tol=tol)
    st = np.asarray(q.status)
    fc = np.asarray(q.force_closure)
    row = dict(workload=name, source=source, m=m, cone=str(cone), norm=norm, friction=mu,
               tol=tol, batch=a.batch, dtype="float32", first_call_s=t["first_s"],
               compile_s=t["compile_s"], run_s=t["median_s"],
               grasps_per_s=a.batch / t["median_s"],
               force_closure_fraction=float(fc.mean()),
               force_closure_found_per_s=float(fc.sum()) / t["median_s"],
               iterations_mean=float(np.asarray(q.iterations).mean()),
               iterations_max=int(np.asarray(q.iterations).max()))
    for flag in ("CONVERGED", "NOT_FORCE_CLOSURE", "DEGENERATE", "MAX_ITERATIONS", "CAPACITY",
                 "INVALID_INPUT", "BOUNDARY"):
        row[f"status_{flag.lower()}"] = int(np.sum(st & int(getattr(gqjax.Status, flag)) > 0))
    for layout in a.layouts:
        if layout == defaults.FFI_GPU_LAYOUT:
            continue
        default, defaults.FFI_GPU_LAYOUT = defaults.FFI_GPU_LAYOUT, layout
        try:
            tl = common.time_call(fn, repeats=a.repeats)
        finally:
            defaults.FFI_GPU_LAYOUT = default
        row[f"layout_{layout}_grasps_per_s"] = a.batch / tl["median_s"]
    row["layout"] = defaults.FFI_GPU_LAYOUT
    if fc.any():
        idx = np.resize(np.flatnonzero(fc), a.batch)
        pf, nf = p[idx], n[idx]
        tf = common.time_call(lambda: gqjax.ferrari_canny(pf, nf, model, tol=tol).value,
                              repeats=a.repeats)
        row["force_closure_only_grasps_per_s"] = a.batch / tf["median_s"]
    if name in TARGETS:
        row["target_grasps_per_s"] = TARGETS[name]
        row["target_met"] = row["grasps_per_s"] >= TARGETS[name]
    # The same grasps on this machine's CPU, in this process.
    if not a.no_cpu:
        from bench_engine import time_baselines

        row["cpu"] = time_baselines(p[: a.qhull * a.pool].astype(float),
                                    n[: a.qhull * a.pool].astype(float), model, a.qhull, a.pool)
        cpu = jax.devices("cpu")[0]
        B = min(a.batch, a.cpu_batch)
        with jax.default_device(cpu):
            pc, nc = p[:B], n[:B]
            tc = common.time_call(lambda: gqjax.ferrari_canny(pc, nc, model, tol=tol).value,
                                  repeats=1)
        row["cpu"]["cpu_handler_grasps_per_s"] = B / tc["median_s"]
        row["cpu"]["cpu_handler_batch"] = B
        one = row["cpu"].get("qhull_one_core_grasps_per_s")
        if one:
            row["speedup_vs_qhull_one_core"] = row["grasps_per_s"] / one
        row["speedup_vs_cpu_handler"] = row["grasps_per_s"] / row["cpu"]["cpu_handler_grasps_per_s"]
    return row


def big_batch(gqjax, a):
    rng = np.random.default_rng(1)
    p, n = common.box_contacts(rng, a.big, 4)
    p, n = p.astype(np.float32), n.astype(np.float32)
    model = gqjax.GraspModel(friction=0.5, cone=8, torque_scale=1.0 / 0.1)
    done = []
    t0 = time.perf_counter()
    q = gqjax.ferrari_canny(p, n, model, progress=lambda d, t: done.append(d))
    v = np.asarray(q.value)
    dt = time.perf_counter() - t0
    return dict(workload="l1_m4_k8", source="box", batch=a.big, seconds=dt,
                grasps_per_s=a.big / dt, chunks=len(done), finite=bool(np.isfinite(v).all()),
                force_closure_fraction=float(np.asarray(q.force_closure).mean()))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=65536)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--sources", nargs="*", default=["box", "mesh"])
    ap.add_argument("--mesh", default=str(SHARED_MESH) if SHARED_MESH.exists() else "")
    ap.add_argument("--qhull", type=int, default=64, help="grasps per Qhull core")
    ap.add_argument("--pool", type=int, default=16, help="Qhull processes")
    ap.add_argument("--cpu-batch", type=int, default=8192, help="grasps for the CPU handler")
    ap.add_argument("--no-cpu", action="store_true", help="skip the CPU baselines")
    ap.add_argument("--big", type=int, default=10_000_000, help="0 skips the big batch")
    ap.add_argument("--layouts", nargs="*", default=["soa", "contiguous"],
                    help="CUDA workspace layouts to time (the default one first)")
    ap.add_argument("--name", default="engine_gpu")
    a = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)  # float32 inputs stay float32
    import gqjax
    from gqjax import engine

    env = common.environment()
    env["backend"] = engine.backend_for("auto", contacts=5)
    mesh, mesh_name = mesh_source(a.mesh)
    rows = []
    for name, m, cone, norm, mu, tol in WORKLOADS:
        if a.only and name not in a.only:
            continue
        for source in a.sources:
            row = run_one(gqjax, jax, name, m, cone, norm, mu, tol, source, mesh, a)
            row["mesh"] = mesh_name if source == "mesh" else "box 0.2 x 0.06 x 0.04 m"
            rows.append(row)
            print(f"{name:15s} {source:4s} {row['grasps_per_s']:12.4g} grasps/s  "
                  f"fc {row['force_closure_fraction']:.2f}  compile {row['compile_s']:.1f} s  "
                  f"degenerate {row['status_degenerate']}  vs qhull x"
                  f"{row.get('speedup_vs_qhull_one_core', float('nan')):.0f}", flush=True)
            common.write_result(a.name, {"environment": env, "parameters": vars(a),
                                         "rows": rows})
    big = big_batch(gqjax, a) if a.big else None
    if big:
        print(f"big batch {a.big}: {big['grasps_per_s']:.4g} grasps/s in {big['chunks']} chunks")
    path = common.write_result(a.name, {"environment": env, "parameters": vars(a), "rows": rows,
                                        "big_batch": big})
    print("wrote", path)


if __name__ == "__main__":
    main()
