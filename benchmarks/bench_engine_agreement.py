"""Compiled engine vs the C++ reference on float32-rounded mesh wrench sets.

The 5120 sets of bench_min_norm_agreement.py (five shared meshes, 256
surface grasps each for m = 3..6 contacts, L1 k = 8, mu 0.5, float32-rounded
and then used in float64) through ``gqjax.point_set_quality``'s solver
(``engine.solve`` on point-set oracles, float64, default config) against
``reference.pqh_gws``, whose distance phase is exact near the boundary
(3572f29; its near-boundary rows are certified by 300-bit KKT checks in
results/min_norm_agreement.json).  Per run: rows off by more than 1e-9 of
``max(|Q|, 1e-3 S)`` (the project's float64 standard) and by more than
1e-12 S, the largest errors, the engine's bound widths, its statuses, and
on the near-boundary not-force-closure rows the error against that
certified truth.  The engine's cost over all 5120 sets (20 batches, float64,
the default thread count, the solve calls alone; compiled by an untimed
first pass) is its process CPU time, all threads summed (on a shared box
far steadier than wall time), min and median of five passes.  A "before" run is the same script under a build of the
previous commit.

    python benchmarks/bench_engine_agreement.py --label after [--grasps 256]

Merges a section ``label`` into benchmarks/results/engine_agreement.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from bench_min_norm_agreement import NEAR, mesh_wrench_sets  # noqa: E402

OUT = common.RESULTS / "engine_agreement.json"


def engine_rows(sets):
    """Engine bounds, statuses and diagnostics of every set, one batch per
    (mesh, contact count): the sets of a batch have the same size.

    Returns:
      ``(rows, seconds)``: rows keyed by (mesh, index), and the process CPU
      time of the solves alone (inputs on the device, outputs ready).
    """
    import jax
    import jax.numpy as jnp

    import gqjax
    from gqjax import engine
    from gqjax.wrench.support import PointSetOracle

    out, seconds = {}, 0.0
    for name, L in sets.items():
        by_size = {}
        for i, W in enumerate(L):
            by_size.setdefault(len(W), []).append(i)
        for n, idx in by_size.items():
            P = jax.block_until_ready(jnp.asarray(np.stack([L[i] for i in idx])))
            oracle = PointSetOracle(P, jnp.ones(P.shape[:2], bool))
            rc = gqjax.Config().resolve(np.float64, exact=False, generators=n)
            t0 = time.process_time()
            sol = jax.block_until_ready(engine.solve(oracle, rc))
            seconds += time.process_time() - t0
            q = sol.quality
            lo, up, st = (np.asarray(v) for v in (q.lower, q.upper, q.status))
            diag = {k: np.asarray(v) for k, v in sol.diagnostics.items()}
            for j, i in enumerate(idx):
                out[(name, i)] = dict(lower=float(lo[j]), upper=float(up[j]), status=int(st[j]),
                                      **{k: int(v[j]) for k, v in diag.items()})
    return out, seconds


def summarize(sets, eng, truth):
    from gqjax import reference as R

    rows = []
    for name, L in sets.items():
        for i, W in enumerate(L):
            a = R.pqh_gws(W)
            e = eng[(name, i)]
            rows.append(dict(mesh=name, index=i, scale=a.scale, pqh_gws=a.value,
                             engine=e["lower"], upper=e["upper"], status=e["status"],
                             floor=e.get("direction_floor", -1),
                             refined=e.get("refined_iterations", -1)))
    S = np.array([r["scale"] for r in rows])
    ref = np.array([r["pqh_gws"] for r in rows])
    val = np.array([r["engine"] for r in rows])
    width = (np.array([r["upper"] for r in rows]) - val) / S
    d = np.abs(val - ref)
    rel = d / np.maximum(np.abs(ref), 1e-3 * S)
    near = (ref < 0) & (np.abs(ref) <= NEAR * S)
    nfc = ref < 0
    from gqjax import Status

    def counts(mask):
        return dict(Counter(str(Status(r["status"])) for r, m in zip(rows, mask) if m))

    t_err = []
    for t in truth:
        r = next(r for r in rows if (r["mesh"], r["index"]) == (t["mesh"], t["index"]))
        if t["truth"] is not None:
            t_err.append(dict(mesh=t["mesh"], index=t["index"], truth=t["truth"],
                              engine=r["engine"], upper=r["upper"],
                              status=str(Status(r["status"])),
                              abs_over_scale=abs(r["engine"] - t["truth"]) / t["scale"],
                              width_over_scale=(r["upper"] - r["engine"]) / t["scale"]))
    bad = [dict(r, rel_err=float(x), status=str(Status(r["status"])))
           for r, x in zip(rows, rel) if x > 1e-9]
    return dict(
        sets=len(rows), not_force_closure=int(nfc.sum()), near_boundary_nfc=int(near.sum()),
        over_1e9_rel_err=int(np.sum(rel > 1e-9)),
        over_1e9_rel_err_near_boundary=int(np.sum((rel > 1e-9) & near)),
        over_1e12_abs_over_scale=int(np.sum(d / S > 1e-12)),
        max_rel_err=float(rel.max()), max_abs_over_scale=float((d / S).max()),
        max_rel_err_not_near=float(rel[~near].max()),
        max_width_over_scale_nfc=float(width[nfc].max()),
        max_width_over_scale_near=float(width[near].max(initial=0.0)),
        statuses=counts(np.ones(len(rows), bool)), statuses_near_boundary_nfc=counts(near),
        direction_floor_rows=int(sum(r["floor"] > 0 for r in rows)),
        refined_rows=int(sum(r["refined"] > 0 for r in rows)),
        certified_truth=t_err,
        certified_max_abs_over_scale=float(max((t["abs_over_scale"] for t in t_err),
                                               default=0.0)),
        disagreeing_rows=bad)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--label", default="after")
    ap.add_argument("--grasps", type=int, default=256, help="per mesh and contact count")
    a = ap.parse_args()
    sets = mesh_wrench_sets(a.grasps)
    agreement = common.RESULTS / "min_norm_agreement.json"
    truth = []
    if agreement.exists() and a.grasps == 256:
        truth = json.loads(agreement.read_text()).get("after", {}).get("ground_truth", [])
    eng, _ = engine_rows(sets)  # also compiles the four batch shapes
    passes = [engine_rows(sets)[1] for _ in range(5)]
    summary = summarize(sets, eng, truth)
    summary["engine_cpu_seconds"] = dict(passes=passes, min=min(passes),
                                         median=float(np.median(passes)),
                                         sets_per_cpu_s=len(eng) / min(passes))
    print(a.label, {k: v for k, v in summary.items()
                    if k not in ("disagreeing_rows", "certified_truth")}, flush=True)
    data = json.loads(OUT.read_text()) if OUT.exists() else {}
    data[a.label] = dict(environment=common.environment(), parameters=vars(a), **summary)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(data, indent=1, default=float) + "\n")
    print("wrote", OUT)


if __name__ == "__main__":
    main()
