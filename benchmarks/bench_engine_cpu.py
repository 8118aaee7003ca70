"""Issue 19's CPU benchmark: the default ferrari_canny (compiled engine) against
single-thread reference.pqh_gws on the same mesh grasps, in one run.

    python benchmarks/bench_engine_cpu.py [--grasps 1024] [--mesh PATH] [--no-jax-backend]

``--no-jax-backend`` skips the JAX backend's timing (minutes on a 2-core
box), for before/after runs of a change to the compiled solver alone.

Writes benchmarks/results/engine_cpu.json (device, versions, parameters).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np
import trimesh

import gqjax
from gqjax.baselines import reference
from gqjax.wrench import cones as wrench

from common import environment

R = Path(__file__).resolve().parent
SHARED = R.parent.parent / "shared" / "meshes" / "bottle.stl"


def mesh_grasps(mesh, n, m, seed):
    pts, faces = trimesh.sample.sample_surface(mesh, n * m, seed=seed)
    nrm = -np.asarray(mesh.face_normals)[faces]
    return np.asarray(pts).reshape(n, m, 3), nrm.reshape(n, m, 3)


def timed(fn, repeats=3):
    t0 = time.perf_counter()
    out = fn()
    jax.block_until_ready(out.value)
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn().value)
        runs.append(time.perf_counter() - t0)
    return out, first, float(np.median(runs))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--grasps", type=int, default=1024)
    ap.add_argument("--mesh", default=str(SHARED) if SHARED.exists() else "")
    ap.add_argument("--out", default=str(R / "results" / "engine_cpu.json"))
    ap.add_argument("--no-jax-backend", action="store_true")
    a = ap.parse_args()
    if a.mesh:
        mesh = trimesh.load(a.mesh, force="mesh")
        name = Path(a.mesh).name
    else:
        mesh = trimesh.creation.annulus(r_min=0.02, r_max=0.05, height=0.04, sections=24)
        name = "built-in annulus"
    scale = float(1.0 / np.max(np.linalg.norm(mesh.vertices - mesh.centroid, axis=1)))
    rows = []
    for label, m, cone, norm, mu in [("l1_m4_k8", 4, 8, "l1", 0.5),
                                     ("exact_l1_m4", 4, "exact", "l1", 0.5),
                                     ("exact_linf_m5", 5, "exact", "linf", 0.3)]:
        p, n = mesh_grasps(mesh, a.grasps, m, seed=7)
        p = p - mesh.centroid
        model = gqjax.GraspModel(friction=mu, cone=cone, norm=norm, torque_scale=scale)
        p32, n32 = p.astype(np.float32), n.astype(np.float32)
        q, first, run = timed(lambda: gqjax.ferrari_canny(p32, n32, model))
        st = np.asarray(q.status)
        row = dict(workload=label, m=m, cone=str(cone), norm=norm, friction=mu, dtype="float32",
                   grasps=a.grasps, first_call_s=first, run_s=run,
                   grasps_per_s=a.grasps / run,
                   degenerate=int(np.sum(st & 4 > 0)), converged=int(np.sum(st & 1 > 0)),
                   force_closure=int(np.sum(np.asarray(q.force_closure))))
        if not a.no_jax_backend:
            _, jfirst, jrun = timed(lambda: gqjax.ferrari_canny(
                p32, n32, model, config=gqjax.Config(backend="jax")), repeats=1)
            row.update(jax_backend_first_call_s=jfirst, jax_backend_run_s=jrun,
                       jax_backend_grasps_per_s=a.grasps / jrun)
        if cone != "exact":
            W = [np.asarray(wrench.contact_wrench_sets(p32[i].astype(np.float64),
                                                       n32[i].astype(np.float64), model)).reshape(-1, 6)
                 for i in range(a.grasps)]
            t0 = time.perf_counter()
            ref = np.array([reference.pqh_gws(w).value for w in W])
            tr = time.perf_counter() - t0
            row.update(pqh_gws_1thread_s=tr, pqh_gws_grasps_per_s=a.grasps / tr,
                       speedup_vs_pqh_gws=(a.grasps / run) / (a.grasps / tr),
                       max_abs_diff_vs_pqh_gws=float(np.max(np.abs(np.asarray(q.value, np.float64) - ref))))
        rows.append(row)
        print(json.dumps(row))
    out = dict(benchmark="engine_cpu", mesh=name, environment=environment(), rows=rows)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))
    print("wrote", a.out)


if __name__ == "__main__":
    main()
