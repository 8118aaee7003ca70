"""Sharded solves equal single-device ones (8 forced CPU host devices).

Runs in a subprocess because the device count is fixed when JAX starts.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

SCRIPT = textwrap.dedent("""
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import gqjax
    from gqjax.engine import sharding
    assert len(jax.devices()) == 8, jax.devices()
    rng = np.random.default_rng(0)
    # 16 grasps, m=4, k=8: the single-device solve is the suite's shared
    # 16-grasp program (a persistent-cache hit when it was compiled first).
    p = rng.normal(size=(16, 4, 3)); p /= np.linalg.norm(p, axis=-1, keepdims=True)
    n = -p + 0.2 * rng.normal(size=p.shape)
    n[5] = np.nan                              # a bad row stays a bad row
    model = gqjax.GraspModel(friction=0.5, cone=8)
    task = 0.05 * np.concatenate([np.eye(6), -np.eye(6)])

    def run():
        return (gqjax.ferrari_canny(p, n, model),)

    sharded = run()
    # Every solve goes through quality.solve_batched: the OWS path lowers to a
    # sharded program too (lowering only; its numbers are the engine's).
    hlo = jax.jit(lambda a, b: gqjax.ows_quality(a, b, model, task).value).lower(p, n).as_text()
    sharding.set_devices(jax.devices()[:1])
    single = run()
    for a, b in zip(sharded, single):
        for f in a._fields:
            x, y = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
            if x.dtype.kind == "f":
                assert np.allclose(x, y, rtol=1e-12, atol=1e-14, equal_nan=False), f
            else:
                assert np.array_equal(x, y), f
    assert int(single[0].status[5]) & int(gqjax.Status.INVALID_INPUT)
    print("SHARDED_OK", "shard_map" in hlo or "sharding" in hlo)
""")


def test_sharded_equals_single_device():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=8")
    env["JAX_PLATFORMS"] = "cpu"
    root = Path(__file__).resolve().parents[1]
    env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "SHARDED_OK True" in r.stdout, r.stdout[-2000:]
