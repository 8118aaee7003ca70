"""Tests of gqjax.metrics.classic against NumPy / Qhull computations of the same measures."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

import gqjax
from gqjax.metrics import classic

RADIUS = 0.05


@pytest.fixture(scope="module")
def grasps():
    rng = np.random.default_rng(11)
    B, m = 6, 4
    p = rng.normal(size=(B, m, 3))
    p = RADIUS * p / np.linalg.norm(p, axis=-1, keepdims=True)
    n = -p / RADIUS + rng.normal(scale=0.25, size=(B, m, 3))
    return p, n


@pytest.fixture(scope="module")
def model():
    return gqjax.GraspModel(friction=0.5, cone=6, torque_scale=1.0 / RADIUS,
                            center=np.array([0.003, -0.002, 0.001]))


def numpy_grasp_matrix(p, s, c):
    cols = []
    for pi in p:
        r = pi - c
        for e in np.eye(3):
            cols.append(np.concatenate([e, s * np.cross(r, e)]))
    return np.array(cols).T


# ---------------------------------------------------------------------------
# Grasp matrix measures
# ---------------------------------------------------------------------------

def test_grasp_matrix_matches_numpy(grasps, model):
    p, n = grasps
    G = np.asarray(classic.grasp_matrix(p, n, model))
    assert G.shape == (6, 6, 12)
    for b in range(6):
        np.testing.assert_allclose(G[b], numpy_grasp_matrix(p[b], 1 / RADIUS, model.center),
                                   atol=1e-15)


def test_min_singular_value_and_isotropy_match_numpy_svd(grasps, model):
    p, n = grasps
    msv = np.asarray(classic.min_singular_value(p, n, model))
    iso = np.asarray(classic.isotropy_index(p, n, model))
    for b in range(6):
        sv = np.linalg.svd(numpy_grasp_matrix(p[b], 1 / RADIUS, model.center), compute_uv=False)
        np.testing.assert_allclose(msv[b], sv[5], rtol=1e-12)
        np.testing.assert_allclose(iso[b], sv[5] / sv[0], rtol=1e-12)
    assert np.all((iso > 0) & (iso <= 1))


def test_edge_matrix_variant_is_dexnets_cone_edge_svd(grasps, model):
    p, n = grasps
    msv = np.asarray(classic.min_singular_value(p, n, model, matrix="edges"))
    iso = np.asarray(classic.isotropy_index(p, n, model, matrix="edges"))
    for b in range(6):
        E = np.asarray(gqjax.contact_wrench_sets(p[b], n[b], model)).reshape(-1, 6).T
        sv = np.linalg.svd(E, compute_uv=False)
        np.testing.assert_allclose(msv[b], sv[5], rtol=1e-12)
        np.testing.assert_allclose(iso[b], sv[5] / sv[0], rtol=1e-12)
    with pytest.raises(ValueError, match="linearized"):
        classic.min_singular_value(p, n, model.replace(cone="exact"), matrix="edges")
    with pytest.raises(ValueError, match="matrix"):
        classic.min_singular_value(p, n, model, matrix="cone")


def test_singular_measures_mask_invalid_and_rank_deficiency(grasps, model):
    p, n = grasps
    p, n = p.copy(), n.copy()
    mask = np.ones((6, 4), bool)
    mask[1, 2:] = False          # two contacts: G has rank <= 6 but 6 columns
    mask[2, 1:] = False          # one contact: 3 columns, sigma_6 = 0
    p[3, 0, 0] = np.nan
    msv = np.asarray(classic.min_singular_value(p, n, model, mask=mask))
    sv = np.linalg.svd(numpy_grasp_matrix(p[1, :2], 1 / RADIUS, model.center), compute_uv=False)
    np.testing.assert_allclose(msv[1], sv[5], rtol=1e-9, atol=1e-14)
    assert msv[2] == pytest.approx(0.0, abs=1e-14)
    assert msv[3] == -np.inf
    ref = np.asarray(classic.min_singular_value(p[[0, 4, 5]], n[[0, 4, 5]], model))
    np.testing.assert_array_equal(msv[[0, 4, 5]], ref)


def test_soft_finger_adds_torsion_columns(grasps, model):
    p, n = grasps
    soft = model.replace(soft_finger=0.01)
    G = np.asarray(classic.grasp_matrix(p, n, soft))
    assert G.shape == (6, 6, 16)
    nn = n[0] / np.linalg.norm(n[0], axis=1, keepdims=True)
    tors = G[0].T.reshape(4, 4, 6)[:, 3]
    np.testing.assert_allclose(tors[:, :3], 0.0)
    np.testing.assert_allclose(tors[:, 3:], (1 / RADIUS) * 0.01 * nn, atol=1e-15)


# ---------------------------------------------------------------------------
# Geometric measures
# ---------------------------------------------------------------------------

def test_polygon_area_of_triangles_is_half_the_cross_product():
    rng = np.random.default_rng(0)
    tri = rng.normal(size=(20, 3, 3))
    area = np.asarray(classic.grasp_polygon_area(tri))
    ref = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    np.testing.assert_allclose(area, ref, rtol=1e-12)


def test_polygon_area_of_planar_point_sets_matches_qhull():
    rng = np.random.default_rng(1)
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    for trial in range(10):
        xy = rng.normal(size=(7, 2))
        if trial == 0:   # a collinear hull point and an interior point
            xy[5] = 0.5 * (xy[0] + xy[1])
            xy[6] = xy[:5].mean(axis=0)
        if trial == 1:   # a duplicate contact
            xy[6] = xy[2]
        pts = np.concatenate([xy, np.zeros((7, 1))], axis=1) @ R.T + [1.0, 2.0, 3.0]
        ref = ConvexHull(xy).volume
        assert float(classic.grasp_polygon_area(pts)) == pytest.approx(ref, rel=1e-10)


def test_polygon_area_degenerate_and_masked_cases():
    line = np.array([[0.0, 0, 0], [1, 1, 1], [2, 2, 2], [0.5, 0.5, 0.5]])
    assert float(classic.grasp_polygon_area(line)) == pytest.approx(0.0, abs=1e-12)
    square = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [5, 5, 0]])
    mask = np.array([True, True, True, True, False])
    assert float(classic.grasp_polygon_area(square, mask=mask)) == pytest.approx(1.0, rel=1e-12)
    bad = square.copy()
    bad[0, 0] = np.nan
    out = np.asarray(classic.grasp_polygon_area(np.stack([square, bad])))
    # Hull (0,0), (1,0), (5,5), (0,1): shoelace area 5.
    assert out[1] == -np.inf and out[0] == pytest.approx(5.0, rel=1e-12)


def test_polygon_area_of_non_planar_contacts_uses_the_best_fit_plane():
    rng = np.random.default_rng(2)
    xy = rng.normal(size=(6, 2))
    z = 1e-3 * np.array([1, -1, 1, -1, 1, -1.0])
    pts = np.concatenate([xy, z[:, None]], axis=1)
    c = pts - pts.mean(axis=0)
    _, _, vt = np.linalg.svd(c)
    proj = c @ vt[:2].T
    ref = ConvexHull(proj).volume
    assert float(classic.grasp_polygon_area(pts)) == pytest.approx(ref, rel=1e-10)


def test_contact_centroid_distance(grasps, model):
    p, _ = grasps
    d = np.asarray(classic.contact_centroid_distance(p, model))
    ref = np.linalg.norm(p.mean(axis=1) - model.center, axis=1)
    np.testing.assert_allclose(d, ref, rtol=1e-13)
    mask = np.array([True, False, True, True])
    d2 = float(classic.contact_centroid_distance(p[0], model, mask=mask))
    assert d2 == pytest.approx(np.linalg.norm(p[0][mask].mean(axis=0) - model.center))


# ---------------------------------------------------------------------------
# GWS volume
# ---------------------------------------------------------------------------

def test_gws_volume_l1_and_linf_match_qhull(grasps, model):
    p, n = grasps
    v1 = classic.gws_volume(p[:3], n[:3], model)
    for b in range(3):
        W = np.asarray(gqjax.contact_wrench_sets(p[b], n[b], model)).reshape(-1, 6)
        assert v1[b] == pytest.approx(ConvexHull(W).volume, rel=1e-9)
    linf = gqjax.GraspModel(friction=0.5, cone=4, norm="linf", torque_scale=1 / RADIUS)
    v8 = classic.gws_volume(p[:2, :3], n[:2, :3], linf)
    for b in range(2):
        S = np.asarray(gqjax.contact_wrench_sets(p[b, :3], n[b, :3], linf))
        M = np.array([a + b_ + c for a, b_, c in itertools.product(*S)])
        assert v8[b] == pytest.approx(ConvexHull(M).volume, rel=1e-9)


def test_gws_volume_qhull_failure_is_an_error_or_a_status(grasps, model, monkeypatch):
    """A Qhull failure is never a placeholder volume (issue 26: it was 0.0)."""
    import scipy.spatial

    p, n = grasps
    p, n = p[:3].copy(), n[:3].copy()
    p[2, 0, 0] = np.nan
    good = classic.gws_volume(p[:2], n[:2], model)
    real = scipy.spatial.ConvexHull
    calls = {"n": 0}

    def flaky(P, *args, **kwargs):          # the 2nd grasp's hull (both tries) fails
        calls["n"] += 1
        if calls["n"] in (2, 3):
            raise scipy.spatial.QhullError("QH6154 simulated failure")
        return real(P, *args, **kwargs)

    monkeypatch.setattr(scipy.spatial, "ConvexHull", flaky)
    with pytest.raises(RuntimeError, match="grasp 1"):
        classic.gws_volume(p, n, model)
    calls["n"] = 0
    v, status = classic.gws_volume(p, n, model, return_status=True)
    assert v[0] == good[0] and status[0] == 0
    assert v[1] == -np.inf and status[1] == int(gqjax.Status.DEGENERATE)
    assert v[2] == -np.inf and status[2] == int(gqjax.Status.INVALID_INPUT)


def test_gws_volume_flat_invalid_and_exact(grasps, model):
    p, n = grasps
    p, n = p[:2].copy(), n[:2].copy()
    p[1, 0, 0] = np.nan
    mask = np.array([[True, False, False, False], [True] * 4])
    v = classic.gws_volume(p, n, model, mask=mask)
    assert v[0] == 0.0          # one contact: a 2-D cone cross-section, flat in 6-D
    assert v[1] == -np.inf
    with pytest.raises(ValueError, match="linearized"):
        classic.gws_volume(p, n, model.replace(cone="exact"))


def _lp_radius(W, c, u):
    n = len(W)
    A = np.zeros((7, n + 1))
    A[:6, :n] = (W - c).T
    A[:6, n] = -u
    A[6, :n] = 1
    b = np.zeros(7)
    b[6] = 1
    res = linprog(-np.eye(n + 1)[n], A_eq=A, b_eq=b, bounds=[(0, None)] * (n + 1),
                  method="highs")
    return -res.fun


@pytest.fixture(scope="module")
def radial(grasps, model):
    # 8 grasps: the same compiled program as gws_volume_mc on 2 grasps (the
    # driver pads small batches to 8 rows).
    p, n = grasps
    p, n = np.concatenate([p, p[:2]]), np.concatenate([n, n[:2]])
    dirs = classic._directions(jax.random.PRNGKey(0), 8, jnp.float64)
    rc = gqjax.Config().resolve(jnp.float64, exact=False, generators=24)
    be, rc_static, params = gqjax.engine.call_args(rc, task_kind="polytope")
    batched = model.replace(friction=0.5).per_grasp((8,), 4, jnp.float64)
    out = classic._radial_batched(jnp.asarray(p), jnp.asarray(n), jnp.ones((8, 4), bool),
                                  batched, dirs, params, rc=rc_static, backend=be)
    return p, n, np.asarray(dirs), out


def test_mc_directions_are_unit_antithetic_pairs():
    d = np.asarray(classic._directions(jax.random.PRNGKey(3), 16, jnp.float64))
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-15)
    np.testing.assert_array_equal(d[0::2], -d[1::2])


def test_radial_function_matches_linear_programming(radial, model):
    p, n, dirs, (valid, rho, status) = radial
    assert np.all(np.asarray(valid))
    for b in range(3):
        W = np.asarray(gqjax.contact_wrench_sets(p[b], n[b], model)).reshape(-1, 6)
        c = W.mean(axis=0)
        for d in range(len(dirs)):
            assert float(rho[b, d]) == pytest.approx(_lp_radius(W, c, dirs[d]), rel=1e-9)


def test_volume_estimate_is_the_radial_formula(radial):
    _, _, _, (valid, rho, status) = radial
    est, se, st = classic._volume_from_radii(valid, rho, status)
    samples = classic.UNIT_BALL_VOLUME_6 * np.asarray(rho) ** 6
    pairs = 0.5 * (samples[:, 0::2] + samples[:, 1::2])
    np.testing.assert_allclose(np.asarray(est), pairs.mean(axis=1), rtol=1e-13)
    np.testing.assert_allclose(np.asarray(se), pairs.std(axis=1, ddof=1) / 2.0, rtol=1e-12)
    assert np.all(np.asarray(st) & int(gqjax.Status.CONVERGED))


def test_gws_volume_mc_is_the_radial_estimate(radial, model):
    # Same key and shapes as the fixture: the public function must return
    # exactly the estimate of the radii checked above (row order and
    # independence from the rest of the batch included).
    p, n, _, (valid, rho, status) = radial
    est = classic.gws_volume_mc(p[:2], n[:2], model, jax.random.PRNGKey(0), num_directions=8)
    ref = classic._volume_from_radii(valid, rho, status)
    np.testing.assert_array_equal(np.asarray(est.value), np.asarray(ref[0])[:2])
    np.testing.assert_array_equal(np.asarray(est.std_error), np.asarray(ref[1])[:2])
    bad_p = p[:2].copy()
    bad_p[1, 0, 0] = np.nan
    est2 = classic.gws_volume_mc(bad_p, n[:2], model, jax.random.PRNGKey(0), num_directions=8)
    assert float(est2.value[1]) == -np.inf
    assert int(est2.status[1]) & int(gqjax.Status.INVALID_INPUT)
    assert float(est2.value[0]) == float(est.value[0])


def test_gws_volume_mc_rejects_bad_arguments(grasps, model):
    p, n = grasps
    with pytest.raises(ValueError, match="even"):
        classic.gws_volume_mc(p, n, model, jax.random.PRNGKey(0), num_directions=7)
    with pytest.raises(ValueError, match="linearized"):
        classic.gws_volume_mc(p, n, model.replace(cone="exact"), jax.random.PRNGKey(0))
