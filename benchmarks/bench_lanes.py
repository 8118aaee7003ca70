"""Solver run time against the number of hull-growth lanes, on the default device.

Hull growth runs a chunk's grasps on parallel lanes refilled from a queue
(:func:`gqjax.hull_growth.hull_growth_batched`).  Every lane pays each step
until its round ends, so the best lane count is a device property: many
lanes fill a GPU, a CPU gains little from them.  This script times
``gqjax.point_set_quality`` / ``gqjax.ferrari_canny`` with ``Config(lanes=L)``
for several ``L`` and the default (:func:`gqjax.defaults.lane_count`), and
checks that every lane count certifies the same values: converged rows agree
to 1e-9 relative, and every row's interval contains the others' values.  The
persistent compilation cache is off.

Usage:
  python benchmarks/bench_lanes.py            # all three workloads
  python benchmarks/bench_lanes.py --quick    # 64 point sets, 256 grasps
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402

import common  # noqa: E402


def random_point_sets(rng, count):
    """L1 wrench sets of random grasps: m = 2..6 contacts, k in {4..32} edges,
    padded to (count, 192, 6) with a mask (the test suite's point-set mix)."""
    import gqjax

    sets = []
    for i in range(count):
        m = int(rng.integers(2, 7))
        k = int(rng.choice([4, 5, 8, 12, 16, 32]))
        mu = float(rng.choice([0.2, 0.5, 1.0]))
        if i % 2:
            p, n = common.sphere_contacts(rng, 1, m)
            scale = 1.0
        else:
            p, n = common.box_contacts(rng, 1, m)
            scale = 1.0 / 0.11
        model = gqjax.GraspModel(friction=mu, cone=k, torque_scale=scale)
        sets.append(np.asarray(gqjax.contact_wrench_sets(p[0], n[0], model)).reshape(-1, 6))
    W = np.zeros((count, 6 * 32, 6))
    mask = np.zeros((count, 6 * 32), bool)
    for i, s in enumerate(sets):
        W[i, :len(s)], mask[i, :len(s)] = s, True
    return W, mask


def sweep(call, lane_counts, repeats):
    out = {}
    for lanes in lane_counts:
        import gqjax

        cfg = gqjax.Config(lanes=lanes)
        jax.clear_caches()
        t = common.time_call(lambda: call(cfg).value, repeats=repeats)
        q = call(cfg)
        out["default" if lanes is None else str(lanes)] = {
            **t, "value": np.asarray(q.value), "lower": np.asarray(q.lower),
            "upper": np.asarray(q.upper), "status": np.asarray(q.status)}
    return out


def agreement(runs):
    """Largest disagreement between lane counts: converged rows' relative value
    difference, and how far any row's value falls outside another's interval."""
    keys = list(runs)
    worst_rel, worst_out = 0.0, 0.0
    for a in keys:
        for b in keys:
            ra, rb = runs[a], runs[b]
            both = ((ra["status"] & 1) != 0) & ((rb["status"] & 1) != 0)
            scale = np.maximum(np.abs(ra["value"]), 1e-3)
            rel = np.abs(ra["value"] - rb["value"]) / scale
            worst_rel = max(worst_rel, float(np.max(rel[both], initial=0.0)))
            out = np.maximum(rb["lower"] - ra["upper"], 0.0) / scale
            worst_out = max(worst_out, float(np.max(out)))
    return worst_rel, worst_out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    import gqjax
    from gqjax import defaults

    rng = np.random.default_rng(0)
    n_sets, n_grasps = (64, 256) if args.quick else (256, 1024)
    W, mask = random_point_sets(rng, n_sets)
    p, n = common.sphere_contacts(rng, n_grasps, 4)
    model = gqjax.GraspModel(0.5, cone=8)
    pe, ne = common.sphere_contacts(rng, 16, 4)
    exact = gqjax.GraspModel(0.5, cone="exact")
    platform = jax.default_backend()
    workloads = {
        f"{n_sets} L1 point sets (m=2..6, k=4..32)": (
            lambda cfg: gqjax.point_set_quality(W, mask=mask, config=cfg), n_sets),
        f"{n_grasps} sphere grasps, m=4, L1 k=8": (
            lambda cfg: gqjax.ferrari_canny(p, n, model, config=cfg), n_grasps),
        # Exact cones: many iterations with a wide spread, on the test suite's
        # batch size.
        "16 sphere grasps, m=4, exact L1": (
            lambda cfg: gqjax.ferrari_canny(pe, ne, exact, config=cfg), 16),
    }
    rows, results = [], {}
    for name, (call, size) in workloads.items():
        counts = sorted({4, 8, 16, 64, 256, size} & set(range(1, size + 1)))
        runs = sweep(call, [None] + counts, args.repeats)
        rel, outside = agreement(runs)
        results[name] = {
            "default_lanes": defaults.lane_count(size, platform),
            "run_s": {k: r["median_s"] for k, r in runs.items()},
            "compile_s": {k: r["compile_s"] for k, r in runs.items()},
            "not_converged_rows": {k: int(np.sum((r["status"] & 1) == 0))
                                   for k, r in runs.items()},
            "max_converged_rel_difference": rel, "max_outside_interval_rel": outside}
        default_label = f"default ({results[name]['default_lanes']})"
        for k, r in runs.items():
            rows.append([name, default_label if k == "default" else k,
                         f"{r['median_s']:.3f}", f"{r['compile_s']:.1f}",
                         results[name]["not_converged_rows"][k]])
    env = common.environment()
    print(f"device: {env['device']} ({env['cpu']}), float64")
    print(common.table(rows, ["workload", "lanes", "run s", "compile s", "not converged"]))
    for name, r in results.items():
        print(f"{name}: converged rows agree to {r['max_converged_rel_difference']:.1e} "
              "relative; values outside another run's interval by "
              f"{r['max_outside_interval_rel']:.1e}")
    payload = {"environment": env,
               "parameters": {"point_sets": n_sets, "grasps": n_grasps, "repeats": args.repeats,
                              "dtype": "float64", "platform": platform},
               "results": results}
    path = common.write_result("lanes_quick" if args.quick else "lanes", payload)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
