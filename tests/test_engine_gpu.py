"""The compiled engine's CUDA handler against its CPU handler, row for row.

Run on a GPU machine with ``pytest -m gpu`` (benchmarks/gpu_suite.sh does);
skipped where JAX has no CUDA device or the handler is not built.  Both
handlers run the same solver templates (kernels/engine/), float64 inside,
without fused multiply-adds, so values agree to 1e-9 (float64 input) and
statuses are equal.
"""

from __future__ import annotations

import numpy as np
import jax
import pytest
import trimesh

import gqjax
from gqjax import engine
from gqjax.engine import Status
from helpers import box_grasps, mesh_grasps, wrench_scale

pytestmark = pytest.mark.gpu


def _cuda_ready() -> bool:
    try:
        return bool(jax.devices("gpu")) and engine.ffi.available("gpu")
    except RuntimeError:
        return False


needs_cuda = pytest.mark.skipif(not _cuda_ready(), reason="no CUDA device or handler")

CASES = [  # name, m, cone, norm, friction, tol
    ("l1_m4_k8", 4, 8, "l1", 0.5, None),
    ("l1_m4_k32", 4, 32, "l1", 0.5, None),
    ("exact_l1_m4", 4, "exact", "l1", 0.5, 1e-4),
    ("exact_l1_m3_tight", 3, "exact", "l1", 0.5, 1e-9),
    ("exact_linf_m5", 5, "exact", "linf", 0.3, 1e-4),
    ("exact_linf0_m4", 4, "exact", "linf0", 0.3, 1e-4),
]


def _grasps(kind, n, m, seed):
    rng = np.random.default_rng(seed)
    if kind == "box":
        return box_grasps(rng, n, m)
    mesh = trimesh.creation.annulus(r_min=0.02, r_max=0.05, height=0.04, sections=24)
    return mesh_grasps(rng, mesh, n, m)


def _on(device, fn):
    with jax.default_device(device):
        q = fn()
        return jax.tree_util.tree_map(np.asarray, q)


def _compare(fn, scale, *, atol_rel):
    cpu = _on(jax.devices("cpu")[0], fn)
    gpu = _on(jax.devices("gpu")[0], fn)
    np.testing.assert_array_equal(gpu.status, cpu.status)
    for field in ("lower", "upper"):
        a, b = getattr(gpu, field), getattr(cpu, field)
        finite = np.isfinite(b)
        np.testing.assert_array_equal(np.isfinite(a), finite)
        err = np.abs(a - b)[finite] / np.maximum(scale, 1.0)[finite]
        assert err.max(initial=0.0) <= atol_rel, (field, err.max())
    np.testing.assert_array_equal(gpu.force_closure, cpu.force_closure)
    return cpu


@needs_cuda
@pytest.mark.parametrize("kind", ["box", "mesh"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_cuda_matches_cpu_handler(case, dtype, kind):
    name, m, cone, norm, mu, tol = case
    p, n = _grasps(kind, 512, m, seed=hash((name, kind)) % 2**31)
    p = p - p.reshape(-1, 3).mean(0)
    model = gqjax.GraspModel(friction=mu, cone=cone, norm=norm, torque_scale=10.0)
    p, n = p.astype(dtype), n.astype(dtype)
    q = _compare(lambda: gqjax.ferrari_canny(p, n, model, tol=tol),
                 wrench_scale(p.astype(float), n.astype(float), model),
                 atol_rel=1e-9 if dtype == np.float64 else 1e-6)
    assert np.mean(q.status & Status.DEGENERATE > 0) <= 0.01


@needs_cuda
def test_cuda_bad_rows_and_sets():
    p, n = _grasps("box", 64, 4, seed=3)
    p[5, 1] = np.nan
    n[9, 2] = 0.0
    model = gqjax.GraspModel(friction=0.5, cone=8)
    q = _compare(lambda: gqjax.ferrari_canny(p, n, model), np.ones(64), atol_rel=1e-9)
    assert q.status[5] & Status.INVALID_INPUT and q.status[9] & Status.INVALID_INPUT
    rng = np.random.default_rng(0)
    w = rng.normal(size=(256, 40, 6))
    _compare(lambda: gqjax.point_set_quality(w), np.ones(256), atol_rel=1e-9)
    sets = rng.normal(size=(128, 3, 8, 6)) * 0.3
    _compare(lambda: gqjax.minkowski_quality(sets), np.ones(128), atol_rel=1e-9)


@needs_cuda
def test_cuda_chunked_batch_and_capacity_retry():
    p, n = _grasps("box", 3000, 4, seed=11)
    model = gqjax.GraspModel(friction=0.5, cone=8)
    with jax.default_device(jax.devices("gpu")[0]):
        whole = gqjax.ferrari_canny(p, n, model)
        chunked = gqjax.ferrari_canny(p, n, model, chunk_size=1024)
        small = gqjax.ferrari_canny(p, n, model, config=gqjax.Config(capacity=64))
    np.testing.assert_array_equal(np.asarray(chunked.value), np.asarray(whole.value))
    st = np.asarray(small.status)
    assert not np.any(st & Status.CAPACITY)
    np.testing.assert_allclose(np.asarray(small.value), np.asarray(whole.value), atol=1e-9)
