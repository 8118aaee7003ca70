"""Engine statuses and buffer peaks on outside meshes (issues 19 and 20).

Three measurements through the public calls (CPU handler, default backend):

* status counts (DEGENERATE, MAX_ITERATIONS, CAPACITY, NOT_FORCE_CLOSURE,
  BOUNDARY) on ``--grasps`` surface grasps of each shared mesh
  (../shared/meshes), for L1 m=2..6 with k = 8, 4, 8, 16, 32 and exact
  cones (L1 m=3/4, L-inf m=4/5), in float64 and float32, and from the
  solver's diagnostics (a second, raw call) the rows whose distance phase
  was settled and those whose CONVERGED rests on the direction floor alone
  (DIRECTION_ULPS_64; absent from a build without those diagnostics);
* the solver's buffer high-water marks (live facets, horizon, visible) on
  512 float32 box and bottle grasps per workload: what sized the GPU's lean
  buffers (gqjax.defaults.FFI_GPU_*);
* exact cones at tol 1e-9 and 1e-11 on 512 random box grasps: where the
  distance phase meets float64's rounding floor on a smooth set.

    python benchmarks/bench_engine_statuses.py [--grasps 1024]

Writes benchmarks/results/engine_statuses.json.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"
STATUS_CASES = [(2, 8, "l1", 0.5), (3, 4, "l1", 0.5), (4, 8, "l1", 0.5), (5, 16, "l1", 0.5),
                (6, 32, "l1", 0.5), (3, "exact", "l1", 0.5), (4, "exact", "l1", 0.5),
                (4, "exact", "linf", 0.3), (5, "exact", "linf", 0.3)]
PEAK_CASES = [("l1_m4_k8", 4, 8, "l1", 0.5, None), ("l1_m4_k32", 4, 32, "l1", 0.5, None),
              ("exact_l1_m4", 4, "exact", "l1", 0.5, 1e-4),
              ("exact_linf_m5", 5, "exact", "linf", 0.3, 1e-4)]


def surface(mesh, n, m, seed):
    import trimesh

    pts, faces = trimesh.sample.sample_surface(mesh, n * m, seed=seed)
    p = (np.asarray(pts) - mesh.centroid).reshape(n, m, 3)
    return p, -np.asarray(mesh.face_normals)[faces].reshape(n, m, 3)


def distance_diagnostics(gqjax, p, nrm, model):
    """Settled and direction-floor row counts of one batch (raw solver call
    with the default buffers; ``None`` where the build has no such
    diagnostics)."""
    import jax.numpy as jnp

    from gqjax import engine
    from gqjax.metrics import gws as metrics

    B, m = p.shape[:2]
    gen = m * (model.edges if model.linearized else 0)
    rc = gqjax.Config().resolve(p.dtype, exact=not model.linearized, generators=gen)
    _, _, prm = engine.call_args(rc, contacts=m, norm=model.norm)
    _, sol = metrics.contact_quality(jnp.asarray(p), jnp.asarray(nrm), jnp.ones((B, m), bool),
                                     model.per_grasp((B,), m, p.dtype), None, backend="ffi",
                                     params=prm)
    d = sol.diagnostics
    if "direction_floor" not in d:
        return None, None
    return (int(np.sum(np.asarray(d["refined_iterations"]) > 0)),
            int(np.sum(np.asarray(d["direction_floor"]) > 0)))


def status_rates(gqjax, meshes, n):
    rows = []
    for (m, cone, norm, mu) in STATUS_CASES:
        for dt in (np.float64, np.float32):
            tot = dict(m=m, cone=str(cone), norm=norm, friction=mu, dtype=np.dtype(dt).name,
                       grasps=0, degenerate=0, max_iterations=0, capacity=0,
                       not_force_closure=0, boundary=0, settled=0, direction_floor=0,
                       per_mesh={})
            for name, mesh in meshes.items():
                p, nrm = surface(mesh, n, m, seed=m)
                scale = float(1 / np.max(np.linalg.norm(mesh.vertices - mesh.centroid, axis=1)))
                model = gqjax.GraspModel(friction=mu, cone=cone, norm=norm, torque_scale=scale)
                st = np.asarray(gqjax.ferrari_canny(p.astype(dt), nrm.astype(dt), model).status)
                d = int(np.sum(st & int(gqjax.Status.DEGENERATE) > 0))
                tot["grasps"] += n
                tot["degenerate"] += d
                tot["max_iterations"] += int(np.sum(st & int(gqjax.Status.MAX_ITERATIONS) > 0))
                tot["capacity"] += int(np.sum(st & int(gqjax.Status.CAPACITY) > 0))
                tot["not_force_closure"] += int(
                    np.sum(st & int(gqjax.Status.NOT_FORCE_CLOSURE) > 0))
                tot["boundary"] += int(np.sum(st & int(gqjax.Status.BOUNDARY) > 0))
                tot["per_mesh"][name] = d
                settled, floor = distance_diagnostics(gqjax, p.astype(dt), nrm.astype(dt), model)
                for key, v in (("settled", settled), ("direction_floor", floor)):
                    tot[key] = None if v is None or tot[key] is None else tot[key] + v
            tot["degenerate_fraction"] = tot["degenerate"] / tot["grasps"]
            rows.append(tot)
            print(f"m={m} {cone} {norm} {tot['dtype']}: DEGENERATE {tot['degenerate']}/"
                  f"{tot['grasps']}, NOT_FORCE_CLOSURE {tot['not_force_closure']}, BOUNDARY "
                  f"{tot['boundary']}, settled {tot['settled']}, direction floor "
                  f"{tot['direction_floor']}", flush=True)
    return rows


def buffer_peaks(gqjax, bottle):
    import jax.numpy as jnp

    from gqjax import engine
    from gqjax.metrics import gws as metrics

    rows = []
    for name, m, cone, norm, mu, tol in PEAK_CASES:
        for source in ("box", "bottle"):
            B = 512
            if source == "box":
                p, nrm = common.box_contacts(np.random.default_rng(0), B, m)
            else:
                p, nrm = surface(bottle, B, m, seed=1)
            p, nrm = p.astype(np.float32), nrm.astype(np.float32)
            model = gqjax.GraspModel(friction=mu, cone=cone, norm=norm,
                                     torque_scale=1 / float(np.abs(p).max()))
            gen = m * (model.edges if model.linearized else 0)
            rc = gqjax.Config(tol=tol).resolve(np.float32, exact=not model.linearized,
                                               generators=gen)
            _, _, prm = engine.call_args(rc, contacts=m, norm=norm)
            _, sol = metrics.contact_quality(jnp.asarray(p), jnp.asarray(nrm),
                                             jnp.ones((B, m), bool),
                                             model.per_grasp((B,), m, jnp.float32), None,
                                             backend="ffi", params=prm)
            d = {k: np.asarray(v) for k, v in sol.diagnostics.items()}
            rows.append(dict(workload=name, source=source, grasps=B,
                             cpu_buffers=dict(zip(("facets", "vertices", "horizon", "visible"),
                                                  engine.ffi.params(rc, norm=norm).ints[2:6]
                                                  .tolist())),
                             facets_p99=float(np.percentile(d["peak_facets"], 99)),
                             facets_max=int(d["peak_facets"].max()),
                             horizon_max=int(d["peak_horizon"].max()),
                             visible_max=int(d["peak_visible"].max())))
            print(name, source, rows[-1]["facets_max"], flush=True)
    return rows


def tight_tolerance(gqjax):
    rows = []
    rng = np.random.default_rng(0)
    for norm, m in (("l1", 3), ("l1", 4), ("linf", 4)):
        p, nrm = common.box_contacts(rng, 512, m)
        model = gqjax.GraspModel(friction=0.5, cone="exact", norm=norm, torque_scale=10.0)
        for tol in (1e-9, 1e-11):
            q = gqjax.ferrari_canny(p, nrm, model, tol=tol)
            st = np.asarray(q.status)
            vals, cnt = np.unique(st, return_counts=True)
            gap = (np.asarray(q.upper) - np.asarray(q.lower)) / np.maximum(
                np.abs(np.asarray(q.lower)), 1e-300)
            stalled = (st & int(gqjax.Status.DEGENERATE)) > 0
            rows.append(dict(norm=norm, m=m, tol=tol, grasps=512,
                             statuses={str(gqjax.Status(int(v))): int(c)
                                       for v, c in zip(vals, cnt)},
                             degenerate=int(stalled.sum()),
                             degenerate_rel_gap_range=[float(gap[stalled].min(initial=np.inf)),
                                                       float(gap[stalled].max(initial=0.0))]))
            print(norm, m, tol, rows[-1]["statuses"], flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grasps", type=int, default=1024)
    a = ap.parse_args()
    import jax
    import trimesh

    jax.config.update("jax_enable_x64", True)
    import gqjax

    meshes = {p.stem: trimesh.load(p, force="mesh") for p in sorted(MESHES.glob("*.stl"))}
    if not meshes:
        raise SystemExit(f"no meshes in {MESHES}")
    out = {"environment": common.environment(), "parameters": vars(a),
           "meshes": sorted(meshes)}
    out["status_rates"] = status_rates(gqjax, meshes, a.grasps)
    out["buffer_peaks"] = buffer_peaks(gqjax, meshes.get("bottle", next(iter(meshes.values()))))
    out["tight_tolerance"] = tight_tolerance(gqjax)
    print("wrote", common.write_result("engine_statuses", out))


if __name__ == "__main__":
    main()
