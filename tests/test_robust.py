"""Tests of gqjax.metrics.robust: perturbation statistics, determinism, convergence.

Every engine call here has 4 contacts, the cone-6 model of
tests/test_object_wrench_space.py, ``chunk_size=32`` with more than 16 rows
and the metric ``task_matrix=I`` (the unit ball: Ferrari-Canny, checked
there), so this file and that one share one compiled program.  The default
Ferrari-Canny path is checked by dispatch (a stub) rather than by compiling
a second solver.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import ConvexHull

import gqjax
from gqjax.metrics import robust
from gqjax.metrics.object_wrench_space import ellipsoid_task_quality
from gqjax.metrics.robust import DEXNET_PRESET, perturb_contacts, robust_quality

RADIUS = 0.05
CHUNK = 32
BALL = np.eye(6)


@pytest.fixture(scope="module")
def model():
    return gqjax.GraspModel(friction=0.5, cone=6, torque_scale=1.0 / RADIUS)


@pytest.fixture(scope="module")
def grasps():
    rng = np.random.default_rng(5)
    p = rng.normal(size=(2, 4, 3))
    p = RADIUS * p / np.linalg.norm(p, axis=-1, keepdims=True)
    n = -p / RADIUS + rng.normal(scale=0.25, size=(2, 4, 3))
    return p, n


def test_dexnet_preset_values():
    # Dex-Net test/config.yaml robust_ferrari_canny: gripper 0.005 m / 0.001 rad,
    # object 0.01 m / 0.01 rad, friction 0.1, 25 samples.
    assert DEXNET_PRESET["sigma_position"] == pytest.approx(np.hypot(0.005, 0.01))
    assert DEXNET_PRESET["sigma_normal"] == pytest.approx(np.hypot(0.001, 0.01))
    assert DEXNET_PRESET["sigma_friction"] == 0.1
    assert DEXNET_PRESET["num_samples"] == 25


def test_perturbation_statistics():
    p = np.zeros((1, 2, 3))
    n = np.array([[[0.0, 0.0, 1.0], [1.0, 2.0, -0.5]]])
    S = 4000
    pp, nn, ff = perturb_contacts(p, n, 0.5, jax.random.PRNGKey(0), num_samples=S,
                                  sigma_position=0.01, sigma_normal=0.05, sigma_friction=0.1)
    assert pp.shape == (1, S, 2, 3) and nn.shape == (1, S, 2, 3) and ff.shape == (1, S, 2)
    dp = np.asarray(pp).reshape(-1, 3)
    np.testing.assert_allclose(dp.std(axis=0), 0.01, rtol=0.05)
    assert np.all(np.abs(dp.mean(axis=0)) < 5 * 0.01 / np.sqrt(2 * S))
    nn = np.asarray(nn)
    np.testing.assert_allclose(np.linalg.norm(nn, axis=-1), 1.0, atol=1e-14)
    n0 = n[0] / np.linalg.norm(n[0], axis=-1, keepdims=True)
    ang = np.arccos(np.clip(np.sum(nn[0] * n0, axis=-1), -1, 1))
    # |omega| for omega ~ N(0, s^2 I_2) has E|omega|^2 = 2 s^2.
    np.testing.assert_allclose(np.mean(ang ** 2, axis=0), 2 * 0.05 ** 2, rtol=0.06)
    f = np.asarray(ff).reshape(-1)
    assert f.mean() == pytest.approx(0.5, abs=5 * 0.1 / np.sqrt(2 * S))
    assert f.std() == pytest.approx(0.1, rel=0.05)
    _, _, f_low = perturb_contacts(p, n, 0.05, jax.random.PRNGKey(0), num_samples=S,
                                   sigma_position=0.0, sigma_normal=0.0, sigma_friction=0.1)
    assert float(np.min(f_low)) == robust.FRICTION_FLOOR


def test_samples_depend_on_key_and_row_index_only():
    rng = np.random.default_rng(0)
    p, n = rng.normal(size=(3, 4, 3)), rng.normal(size=(3, 4, 3))
    kw = dict(num_samples=5, sigma_position=0.01, sigma_normal=0.02, sigma_friction=0.1)
    a = perturb_contacts(p, n, 0.5, jax.random.PRNGKey(1), **kw)
    b = perturb_contacts(p, n, 0.5, jax.random.PRNGKey(1), **kw)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    p2 = p.copy()
    p2[2] += 1.0      # changing another row leaves row 0's noise alone
    c = perturb_contacts(p2, n, 0.5, jax.random.PRNGKey(1), **kw)
    np.testing.assert_array_equal(np.asarray(a[0][0]), np.asarray(c[0][0]))
    np.testing.assert_allclose(np.asarray(a[0][2]) - p[2], np.asarray(c[0][2]) - p2[2],
                               rtol=0, atol=1e-14)
    d = perturb_contacts(p, n, 0.5, jax.random.PRNGKey(2), **kw)
    assert not np.allclose(np.asarray(a[0]), np.asarray(d[0]))


def _qhull_inradius(p, n, model):
    W = np.asarray(gqjax.contact_wrench_sets(p, n, model)).reshape(-1, 6)
    off = -ConvexHull(W).equations[:, -1]
    return float(np.min(off)) if np.min(off) > 0 else None


def test_zero_noise_reproduces_the_nominal_quality(grasps, model):
    p, n = grasps
    r = robust_quality(p, n, model, jax.random.PRNGKey(0), preset=None, num_samples=16,
                       sigma_position=0.0, sigma_normal=0.0, sigma_friction=0.0,
                       task_matrix=BALL, chunk_size=CHUNK)
    # Grasp 0 is force closure (Q = Qhull inradius), grasp 1 is not (Q < 0).
    ref0 = _qhull_inradius(p[0], n[0], model)
    assert ref0 is not None and _qhull_inradius(p[1], n[1], model) is None
    e = np.asarray(r.expected)
    assert e[0] == pytest.approx(ref0, rel=1e-9)
    assert e[1] < 0
    try:
        from gqjax.baselines import reference
    except ImportError:
        reference = None
    if reference is not None:   # the exact signed distance of the non-force-closure grasp
        W1 = np.asarray(gqjax.contact_wrench_sets(p[1], n[1], model)).reshape(-1, 6)
        assert e[1] == pytest.approx(reference.pqh_gws(W1).value, rel=1e-9)
    assert np.all(np.asarray(r.expected_std_error) <= 1e-12 * np.abs(e))
    np.testing.assert_array_equal(np.asarray(r.force_closure_probability), [1.0, 0.0])
    np.testing.assert_array_equal(np.asarray(r.valid_samples), [16, 16])


def test_default_metric_is_ferrari_canny(grasps, model, monkeypatch):
    calls = []

    def stub(p, n, mdl, **kw):
        calls.append((np.shape(p), np.shape(mdl.friction), kw))
        return ellipsoid_task_quality(p, n, mdl, BALL, **kw)

    monkeypatch.setattr(robust, "ferrari_canny", stub)
    p, n = grasps
    kw = dict(preset=None, num_samples=16, sigma_position=0.01, sigma_normal=0.1,
              sigma_friction=0.1, chunk_size=CHUNK)
    got = robust_quality(p, n, model, jax.random.PRNGKey(2), **kw)
    want = robust_quality(p, n, model, jax.random.PRNGKey(2), task_matrix=BALL, **kw)
    assert len(calls) == 1
    assert calls[0][0] == (2, 16, 4, 3) and calls[0][1] == (2, 16, 4)
    assert calls[0][2]["chunk_size"] == CHUNK
    for a, b in zip(got, want):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_dexnet_preset_fills_the_arguments(grasps, model, monkeypatch):
    # The metric is stubbed (no solver compile): this checks the arguments.
    seen = {}
    real_perturb = robust.perturb_contacts

    def perturb(*args, **kw):
        seen.update(kw)
        return real_perturb(*args, **kw)

    def metric(p, n, mdl, **kw):
        shape = np.shape(p)[:-1]
        z = jnp.zeros(shape[:-1], p.dtype)
        st = jnp.full(shape[:-1], int(gqjax.Status.CONVERGED), jnp.int32)
        return gqjax.Quality(z + 1.0, z + 1.0, z + 1.0, z == 0, st, st,
                             jnp.zeros(shape[:-1] + (6,), p.dtype))

    monkeypatch.setattr(robust, "perturb_contacts", perturb)
    monkeypatch.setattr(robust, "ferrari_canny", metric)
    p, n = grasps
    r = robust_quality(p[:1], n[:1], model, jax.random.PRNGKey(4))
    assert seen == {k: DEXNET_PRESET[k] for k in ("num_samples", "sigma_position",
                                                  "sigma_normal", "sigma_friction")}
    assert int(r.valid_samples[0]) == DEXNET_PRESET["num_samples"]
    assert float(r.force_closure_probability[0]) == 1.0
    # An explicit argument overrides the preset's value.
    robust_quality(p[:1], n[:1], model, jax.random.PRNGKey(4), sigma_friction=0.0)
    assert seen["sigma_friction"] == 0.0 and seen["num_samples"] == 25
    with pytest.raises(ValueError, match="required"):
        robust_quality(p, n, model, jax.random.PRNGKey(4), preset=None, num_samples=4)
    with pytest.raises(ValueError, match="preset"):
        robust_quality(p, n, model, jax.random.PRNGKey(4), preset="graspit")
    with pytest.raises(ValueError, match="sigma_normal"):
        robust_quality(p, n, model, jax.random.PRNGKey(4), sigma_normal=-1.0)
    with pytest.raises(ValueError, match="not both"):
        robust_quality(p, n, model, jax.random.PRNGKey(4), task_vertices=np.eye(6),
                       task_matrix=np.eye(6))


def test_estimates_converge_as_samples_grow(grasps, model):
    """Nested estimates agree within their standard errors, which shrink ~ 1/sqrt(N)."""
    p, n = grasps
    kw = dict(preset=None, sigma_position=0.012, sigma_normal=0.25, sigma_friction=0.1,
              task_matrix=BALL, chunk_size=CHUNK)
    # N >= 16: 2 x N rows fill whole 32-row chunks (the shared program).
    res = {N: robust_quality(p, n, model, jax.random.PRNGKey(N), num_samples=N, **kw)
           for N in (16, 64, 256)}
    ref = res[256]
    for N in (16, 64):
        r = res[N]
        for fld, se in (("expected", "expected_std_error"),
                        ("force_closure_probability", "force_closure_std_error")):
            diff = np.abs(np.asarray(getattr(r, fld)) - np.asarray(getattr(ref, fld)))
            tol = 4 * np.hypot(np.asarray(getattr(r, se)), np.asarray(getattr(ref, se))) + 1e-12
            assert np.all(diff <= tol), (N, fld)
    se16, se256 = np.asarray(res[16].expected_std_error), np.asarray(ref.expected_std_error)
    assert np.all(se256 < se16)
    # ~ 1/sqrt(N): a factor 4 between N = 16 and 256, loosely.
    assert np.all((se16 / se256 > 2.0) & (se16 / se256 < 8.0))
    p_fc = np.asarray(ref.force_closure_probability)
    assert np.any((p_fc > 0.05) & (p_fc < 0.95))   # the noise level makes the test non-trivial


def test_clip_at_zero_and_invalid_rows(grasps, model):
    p, n = grasps
    p = p.copy()
    kw = dict(preset=None, num_samples=16, sigma_position=0.012, sigma_normal=0.25,
              sigma_friction=0.1, task_matrix=BALL, chunk_size=CHUNK)
    signed = robust_quality(p, n, model, jax.random.PRNGKey(9), **kw)
    clipped = robust_quality(p, n, model, jax.random.PRNGKey(9), clip_at_zero=True, **kw)
    assert np.all(np.asarray(clipped.expected) >= np.asarray(signed.expected))
    assert np.all(np.asarray(clipped.expected) >= 0)
    np.testing.assert_array_equal(np.asarray(clipped.force_closure_probability),
                                  np.asarray(signed.force_closure_probability))
    p[1, 2, 1] = np.nan
    bad = robust_quality(p, n, model, jax.random.PRNGKey(9), **kw)
    assert int(bad.valid_samples[1]) == 0 and float(bad.expected[1]) == -np.inf
    assert int(bad.status[1]) & int(gqjax.Status.INVALID_INPUT)
    assert float(bad.expected[0]) == float(signed.expected[0])
