"""How often exact cones overflow the solver's buffers, default vs larger buffers.

For each workload (exact cone, m=4 random sphere grasps, float64) the batch is
solved under ``jax.jit``, where the driver cannot re-solve overflowing rows,
so ``CAPACITY`` counts what a user's jitted call sees (and what a concrete
call re-solves in a second, 4x larger program).  It is run with the default
buffers and with ``capacity=10240, horizon=1024, visible=1024`` (the test
suite's ``EXACT_BUFFERS``); for the latter it also reports the buffer
high-water marks (most live facets, new and deleted facets per insertion).

Usage:
  python benchmarks/bench_capacity.py            # 16 grasps per workload
  python benchmarks/bench_capacity.py --grasps 64
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402

import common  # noqa: E402

WORKLOADS = [  # name, norm, tol (None: the float64 default)
    ("exact_l1", "l1", None),
    ("exact_linf", "linf", None),
    ("exact_linf0", "linf0", None),
    ("exact_l1_tol1e-11", "l1", 1e-11),
]
LARGE = {"capacity": 10240, "horizon": 1024, "visible": 1024}


def peaks(p, n, model, cfg):
    """Largest buffer high-water marks over the batch (solver diagnostics)."""
    from gqjax.metrics import gws as metrics

    b = metrics.prepare_contacts(p, n, model, mask=None, tol=None, max_iters=None, config=cfg)
    rc = b.resolve(b.config)
    _, sol = jax.jit(lambda *a: metrics.contact_quality(*a, rc))(*b.flat)
    return {k: int(np.max(np.asarray(sol.diagnostics[k])))
            for k in ("peak_facets", "peak_horizon", "peak_visible")}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grasps", type=int, default=16)
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    import gqjax

    p, n = common.sphere_contacts(np.random.default_rng(3), args.grasps, 4)
    results, rows = {}, []
    for name, norm, tol in WORKLOADS:
        model = gqjax.GraspModel(friction=0.5, cone="exact", norm=norm)
        entry = {}
        for label, extra in (("default", {}), ("large", LARGE)):
            cfg = gqjax.Config(tol=tol, **extra)
            q = jax.jit(lambda a, b, c=cfg: gqjax.ferrari_canny(a, b, model, config=c))(p, n)
            st = np.asarray(q.status)
            entry[label] = {
                "buffers": cfg.resolve(np.float64, exact=True, generators=0)._asdict(),
                "capacity_rows": int(np.sum((st & gqjax.Status.CAPACITY) > 0)),
                "converged_rows": int(np.sum((st & gqjax.Status.CONVERGED) > 0)),
                "iterations_max": int(np.max(np.asarray(q.iterations))),
            }
        entry["large"]["peaks"] = peaks(p, n, model, gqjax.Config(tol=tol, **LARGE))
        results[name] = entry
        pk = entry["large"]["peaks"]
        rows.append([name, args.grasps, entry["default"]["capacity_rows"],
                     entry["large"]["capacity_rows"], entry["large"]["converged_rows"],
                     f"{pk['peak_facets']}/{pk['peak_horizon']}/{pk['peak_visible']}"])
    env = common.environment()
    print(f"device: {env['device']} ({env['cpu']}), {args.grasps} sphere grasps, m=4, float64")
    print(common.table(rows, ["workload", "grasps", "CAPACITY default", "CAPACITY large",
                              "CONVERGED large", "peak facets/new/deleted (large)"]))
    path = common.write_result("capacity", {
        "environment": env,
        "parameters": {"grasps": args.grasps, "m": 4, "friction": 0.5, "seed": 3,
                       "large_buffers": LARGE, "dtype": "float64"},
        "results": results})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
