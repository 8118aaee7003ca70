"""Compile and run time of the solver with rolled vs unrolled small-algebra loops.

``gqjax.linalg_small`` keeps its Gram-Schmidt and back-substitution column
loops rolled (``lax.fori_loop``) on CPU and unrolled elsewhere.  This script
measures that choice on the default device: for each workload it times the
first call (compile + run) and the median of ``--repeats`` further calls of
``gqjax.ferrari_canny`` with each loop form forced, and checks that both
forms give the same values.  The persistent compilation cache is off, so
every first call compiles.

Usage:
  python benchmarks/bench_loop_form.py            # 64 grasps, L1 k=8 and exact L1
  python benchmarks/bench_loop_form.py --quick    # 16 grasps, L1 k=8 only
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


def run_form(form, workloads, p, n, repeats):
    import gqjax
    from gqjax import linalg_small

    original = linalg_small._loop

    def forced(count, body, init, unroll):
        return original(count, body, init, form == "unrolled")

    linalg_small._loop = forced
    try:
        out = {}
        for cone in workloads:
            model = gqjax.GraspModel(0.5, cone=cone)
            jax.clear_caches()
            t = common.time_call(lambda: gqjax.ferrari_canny(p, n, model).value,
                                 repeats=repeats)
            q = gqjax.ferrari_canny(p, n, model)
            out[str(cone)] = {**t, "values": np.asarray(q.value),
                              "status": np.asarray(q.status)}
        return out
    finally:
        linalg_small._loop = original


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--grasps", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    grasps = args.grasps or (16 if args.quick else 64)
    workloads = [8] if args.quick else [8, "exact"]
    p, n = common.sphere_contacts(np.random.default_rng(0), grasps, 4)
    res = {form: run_form(form, workloads, p, n, args.repeats) for form in ("rolled", "unrolled")}
    rows, summary = [], {}
    for cone in map(str, workloads):
        r, u = res["rolled"][cone], res["unrolled"][cone]
        same = bool(np.array_equal(r["status"], u["status"])
                    and np.allclose(r["values"], u["values"], rtol=1e-12, atol=1e-15))
        summary[cone] = {
            "rolled_compile_s": r["compile_s"], "unrolled_compile_s": u["compile_s"],
            "rolled_run_s": r["median_s"], "unrolled_run_s": u["median_s"],
            "compile_ratio": r["compile_s"] / u["compile_s"],
            "run_ratio": r["median_s"] / u["median_s"], "same_values": same,
            "max_abs_difference": float(np.max(np.abs(r["values"] - u["values"]))),
        }
        rows.append([cone, f"{r['compile_s']:.1f}", f"{u['compile_s']:.1f}",
                     f"{r['median_s']:.3f}", f"{u['median_s']:.3f}", same])
    env = common.environment()
    print(f"device: {env['device']} ({env['cpu']}), {grasps} sphere grasps, m=4, L1, float64")
    print(common.table(rows, ["cone", "compile rolled s", "compile unrolled s",
                              "run rolled s", "run unrolled s", "same values"]))
    payload = {"environment": env,
               "parameters": {"grasps": grasps, "m": 4, "norm": "l1", "friction": 0.5,
                              "repeats": args.repeats, "dtype": "float64",
                              "workloads": [str(w) for w in workloads]},
               "results": summary}
    path = common.write_result("loop_form_quick" if args.quick else "loop_form", payload)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
