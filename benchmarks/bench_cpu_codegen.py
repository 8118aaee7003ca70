"""XLA CPU codegen: compile and run time of the solver, default vs elemental emitters.

The test suite runs with ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false``
(tests/conftest.py), because XLA's CPU compile dominates it.  This script
backs that choice: for each workload it starts a fresh Python process per
setting, pinned to one core (as each of the two pytest workers effectively
is on a 2-core CI box), with the persistent cache off, and records XLA's
backend compile seconds (``/jax/core/compile/backend_compile_duration``),
the trace seconds, the run time of a second call, and whether values and
statuses are equal across settings.

Usage:
  python benchmarks/bench_cpu_codegen.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402

import common  # noqa: E402

SETTINGS = {"default": "", "elemental": "--xla_cpu_use_fusion_emitters=false"}
WORKLOADS = {"l1_k8": 8, "exact_l1": "exact"}
GRASPS = 16

CHILD = r"""
import json, os, sys, time
os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
sys.path.insert(0, sys.argv[3])
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
import common, gqjax
seconds = {}
def listen(event, duration, **_):
    key = event.rsplit("/", 1)[-1]
    seconds[key] = seconds.get(key, 0.0) + duration
jax.monitoring.register_event_duration_secs_listener(listen)
cone = sys.argv[1]
cone = int(cone) if cone.isdigit() else cone
p, n = common.sphere_contacts(np.random.default_rng(0), int(sys.argv[2]), 4)
model = gqjax.GraspModel(0.5, cone=cone)
t0 = time.perf_counter(); q = gqjax.ferrari_canny(p, n, model); jax.block_until_ready(q.value)
first = time.perf_counter() - t0
t0 = time.perf_counter(); q = gqjax.ferrari_canny(p, n, model); jax.block_until_ready(q.value)
run = time.perf_counter() - t0
print(json.dumps({"first_s": first, "run_s": run,
                  "backend_compile_s": seconds.get("backend_compile_duration", 0.0),
                  "trace_s": seconds.get("jaxpr_trace_duration", 0.0),
                  "value": np.asarray(q.value).tolist(), "status": np.asarray(q.status).tolist()}))
"""


def run_child(cone, flags):
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")
    env["PYTHONPATH"] = os.pathsep.join([str(HERE.parent), env.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, "-c", CHILD, str(cone), str(GRASPS), str(HERE)],
                         env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    results, rows = {}, []
    for name, cone in WORKLOADS.items():
        res = {label: run_child(cone, flags) for label, flags in SETTINGS.items()}
        d, e = res["default"], res["elemental"]
        same = d["status"] == e["status"] and bool(
            np.allclose(d["value"], e["value"], rtol=1e-12, atol=1e-15))
        results[name] = {
            label: {k: r[k] for k in ("first_s", "run_s", "backend_compile_s", "trace_s")}
            for label, r in res.items()}
        results[name]["same_values_and_status"] = same
        results[name]["max_abs_difference"] = float(
            np.max(np.abs(np.asarray(d["value"]) - np.asarray(e["value"]))))
        rows.append([name, f"{d['backend_compile_s']:.1f}", f"{e['backend_compile_s']:.1f}",
                     f"{d['run_s']:.3f}", f"{e['run_s']:.3f}", same])
    import jax

    jax.config.update("jax_enable_x64", True)   # as in the child processes
    env = common.environment()
    print(f"device: {env['device']} ({env['cpu']}), one core per process, {GRASPS} sphere "
          "grasps, m=4, L1, float64")
    print(common.table(rows, ["workload", "compile default s", "compile elemental s",
                              "run default s", "run elemental s", "same values"]))
    path = common.write_result("cpu_codegen", {
        "environment": env,
        "parameters": {"grasps": GRASPS, "m": 4, "norm": "l1", "friction": 0.5,
                       "dtype": "float64", "settings": SETTINGS, "cores_per_process": 1},
        "results": results})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
