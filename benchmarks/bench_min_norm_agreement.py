"""Reference vs Qhull comparator on float32-rounded mesh wrench sets (issue 19).

The five shared meshes (../shared/meshes), 256 surface grasps each for m = 3,
4, 5, 6 contacts (the sampler of bench_engine_statuses.py, seed = m): 5120
wrench sets of the L1 model (k = 8, mu 0.5, torque scale 1 / the mesh
radius), built in float64 and rounded to float32 (then used in float64).
Per set: ``reference.pqh_gws`` (C++, Wolfe in kernels/min_norm_point.hpp)
and ``reference.qhull_quality`` (scipy Qhull + the numpy Wolfe of
gqjax.baselines.qhull), their disagreement (absolute, over S, and the test
suite's ``|a - c| / max(|c|, 1e-3 S)``), and on the near-boundary
not-force-closure rows (|Q| <= 1e-6 S) a ground truth independent of both:
each implementation's final corral is re-solved in 300-bit mpmath and its
KKT certificate checked (weights > 0, min_j p_j.x >= |x|^2); a corral that
passes gives the exact distance.  Then pqh_gws is timed on the 1024 bottle
sets (5 passes, one thread, CPU time) and qhull_quality once.  A "before"
run is the same script under a build of the previous commit.

    python benchmarks/bench_min_norm_agreement.py --label after [--grasps 256]

Merges a section ``label`` into benchmarks/results/min_norm_agreement.json;
with a ``before`` section present, an ``after`` run also scores the before
values against its certified ground truth.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"
OUT = common.RESULTS / "min_norm_agreement.json"
NEAR = 1e-6  # |Q| / S below which a row counts as near the boundary


def surface(mesh, n, m, seed):
    import trimesh

    pts, faces = trimesh.sample.sample_surface(mesh, n * m, seed=seed)
    p = (np.asarray(pts) - mesh.centroid).reshape(n, m, 3)
    return p, -np.asarray(mesh.face_normals)[faces].reshape(n, m, 3)


def wrench_sets(mesh, grasps):
    """The mesh's 4 * grasps float32-rounded (m * 8, 6) wrench sets."""
    import jax

    import gqjax
    from gqjax.wrench.cones import contact_basis, rim_coefficients

    scale = float(1 / np.max(np.linalg.norm(mesh.vertices - mesh.centroid, axis=1)))
    model = gqjax.GraspModel(friction=0.5, cone=8, norm="l1", torque_scale=scale)
    basis = jax.jit(jax.vmap(lambda a, b: contact_basis(a, b, model)))
    rim = np.asarray(rim_coefficients(model, jax.numpy.float64))
    out = []
    for m in (3, 4, 5, 6):
        p, nrm = surface(mesh, grasps, m, seed=m)
        W = np.einsum("kr,nmrd->nmkd", rim, np.asarray(basis(p, nrm))).reshape(grasps, -1, 6)
        out += [w.astype(np.float32).astype(np.float64) for w in W]
    return out


def certify(W, corral):
    """Distance of ``corral``'s affine minimizer and its KKT residuals, 300-bit.

    Returns ``(distance, min_weight, min_slack)`` (slack = min_j p_j.x/|x| -
    |x|, in distance units); the corral is optimal iff min_weight > 0 and
    min_slack >= 0 up to the 300-bit rounding (~1e-80 S).
    """
    import mpmath as mp

    mp.mp.prec = 300
    P = [[mp.mpf(float(v)) for v in row] for row in W]
    s = [P[int(i)] for i in corral]
    k = len(s)
    M = mp.matrix(k + 1, k + 1)
    rhs = mp.matrix(k + 1, 1)
    for i in range(k):
        for j in range(k):
            M[i, j] = mp.fsum(a * b for a, b in zip(s[i], s[j]))
        M[i, k] = M[k, i] = 1
    rhs[k] = 1
    sol = mp.lu_solve(M, rhs)
    mu = [sol[i] for i in range(k)]
    x = [mp.fsum(mu[i] * s[i][c] for i in range(k)) for c in range(len(s[0]))]
    nx = mp.sqrt(mp.fsum(v * v for v in x))
    slack = min(mp.fsum(a * b for a, b in zip(x, p)) for p in P) / nx - nx
    return float(nx), float(min(mu)), float(slack)


def agreement(sets):
    from gqjax import reference as R

    rows = []
    for name, L in sets.items():
        for i, W in enumerate(L):
            a, c = R.pqh_gws(W), R.qhull_quality(W)
            rows.append(dict(mesh=name, index=i, pqh_gws=a.value, qhull=c.value, scale=a.scale,
                             pqh_status=str(a.status), qhull_status=str(c.status)))
    d = np.array([abs(r["pqh_gws"] - r["qhull"]) for r in rows])
    S = np.array([r["scale"] for r in rows])
    rel = d / np.maximum(np.abs([r["qhull"] for r in rows]), 1e-3 * S)
    bad = [dict(r, abs_over_scale=float(x)) for r, x in zip(rows, d / S) if x > 1e-12]
    summary = dict(sets=len(rows), max_abs_over_scale=float(np.max(d / S)),
                   max_rel_err=float(np.max(rel)), over_1e9_abs_over_scale=int(np.sum(d / S > 1e-9)),
                   over_1e9_rel_err=int(np.sum(rel > 1e-9)),
                   over_1e12_abs_over_scale=int(np.sum(d / S > 1e-12)),
                   not_force_closure=int(sum(r["qhull"] < 0 for r in rows)),
                   near_boundary=int(sum(abs(r["qhull"]) <= NEAR * r["scale"] for r in rows)),
                   disagreeing_rows=bad)
    return rows, summary


def ground_truth(sets, rows):
    """Certified exact distances of the near-boundary not-force-closure rows."""
    from gqjax.baselines import qhull as QB
    from gqjax import reference as R

    out = []
    for r in rows:
        if min(r["pqh_gws"], r["qhull"]) >= 0 or abs(r["qhull"]) > NEAR * r["scale"]:
            continue
        W = sets[r["mesh"]][r["index"]]
        row = dict(mesh=r["mesh"], index=r["index"], scale=r["scale"])
        for label, mn in (("cpp", R.min_norm_point(W)), ("numpy", QB.min_norm_point(W))):
            dist, wmin, slack = certify(W, mn.corral)
            row[label] = dict(distance=mn.distance, certified_distance=dist, min_weight=wmin,
                              min_slack_over_scale=slack / r["scale"],
                              optimal=bool(wmin > 0 and slack >= -1e-60 * r["scale"]))
        truths = [row[k]["certified_distance"] for k in ("cpp", "numpy") if row[k]["optimal"]]
        row["truth"] = -truths[0] if truths else None
        out.append(row)
    return out


def timing(sets, repeats=5):
    """pqh_gws over the bottle's sets: process CPU time and the C++ self-timed
    seconds (both less sensitive than wall time to the other jobs on a shared
    box), min and median of ``repeats`` passes; qhull_quality once."""
    from gqjax import reference as R

    W = sets["bottle"]
    for w in W[:32]:  # warm-up
        R.pqh_gws(w)
    cpu, cxx = [], []
    for _ in range(repeats):
        t0 = time.process_time()
        cxx.append(sum(R.pqh_gws(w).seconds for w in W))
        cpu.append(time.process_time() - t0)
    t0 = time.process_time()
    for w in W:
        R.qhull_quality(w)
    tq = time.process_time() - t0
    return dict(sets=len(W), repeats=repeats, pqh_gws_cpu_s=cpu, pqh_gws_cxx_s=cxx,
                pqh_gws_cpu_min_s=min(cpu), pqh_gws_cpu_median_s=float(np.median(cpu)),
                pqh_gws_cxx_min_s=min(cxx), pqh_gws_sets_per_cpu_s=len(W) / min(cpu),
                qhull_quality_cpu_s=tq)


def score_before(before_rows, truth):
    """Errors of a before run's values against this run's certified truth."""
    by = {(r["mesh"], r["index"]): r for r in before_rows}
    err = {"pqh_gws": [], "qhull": []}
    for t in truth:
        b = by.get((t["mesh"], t["index"]))
        if b is None or t["truth"] is None:
            continue
        for k in err:
            err[k].append(abs(b[k] - t["truth"]) / t["scale"])
    return {k: dict(rows=len(v), wrong_over_1e12=int(np.sum(np.array(v) > 1e-12)),
                    max_abs_over_scale=float(max(v, default=0.0))) for k, v in err.items()}


def mesh_wrench_sets(grasps: int) -> dict:
    """Mesh name -> the float32-rounded wrench sets of :func:`wrench_sets`,
    in float64 (the shared meshes; exits when they are absent)."""
    import jax
    import trimesh

    jax.config.update("jax_enable_x64", True)
    meshes = {p.stem: trimesh.load(p, force="mesh") for p in sorted(MESHES.glob("*.stl"))}
    if not meshes:
        raise SystemExit(f"no meshes in {MESHES}")
    return {name: wrench_sets(mesh, grasps) for name, mesh in meshes.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--label", default="after")
    ap.add_argument("--grasps", type=int, default=256, help="per mesh and contact count")
    ap.add_argument("--no-truth", action="store_true", help="skip the mpmath certificates")
    a = ap.parse_args()
    sets = mesh_wrench_sets(a.grasps)
    rows, summary = agreement(sets)
    print(a.label, {k: v for k, v in summary.items() if k != "disagreeing_rows"}, flush=True)
    sec = dict(environment=common.environment(), parameters=vars(a), agreement=summary,
               near_boundary_values=[r for r in rows if r["qhull"] < 0
                                     and abs(r["qhull"]) <= NEAR * r["scale"]])
    if not a.no_truth:
        truth = ground_truth(sets, rows)
        sec["ground_truth"] = truth
        sec["ground_truth_summary"] = {
            k: dict(optimal=sum(t[k]["optimal"] for t in truth),
                    wrong_over_1e12=sum(t["truth"] is not None and
                                        abs(t[k]["distance"] + t["truth"]) > 1e-12 * t["scale"]
                                        for t in truth))
            for k in ("cpp", "numpy")}
        sec["ground_truth_summary"]["rows"] = len(truth)
        sec["ground_truth_summary"]["uncertified"] = sum(t["truth"] is None for t in truth)
        print("ground truth", sec["ground_truth_summary"], flush=True)
    sec["timing_bottle"] = timing(sets)
    print("timing", sec["timing_bottle"], flush=True)
    data = json.loads(OUT.read_text()) if OUT.exists() else {}
    data[a.label] = sec
    if a.label != "before" and "before" in data and "ground_truth" in sec:
        data[a.label]["before_scored"] = score_before(data["before"]["near_boundary_values"],
                                                      sec["ground_truth"])
        print("before scored", data[a.label]["before_scored"], flush=True)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(data, indent=1, default=float) + "\n")
    print("wrote", OUT)


if __name__ == "__main__":
    main()
