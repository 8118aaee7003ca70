"""Tests of gqjax.metrics.object_wrench_space: the OWS (seed 000 Eq. 6), Q_OWS (Eqs. 7-9),
ellipsoid task sets and Borst et al.'s enclosing ellipsoid.

Compilation dominates on CPU, so every engine call here uses one shape: 24
grasps of 4 contacts with ``chunk_size=32`` (one 32-row program per
metric/dtype: polytope f64 and f32, ellipsoid f64) and the same OWS.  The
references are numpy/Qhull and the C++ PQHOWS, so no Ferrari-Canny program
is compiled here.  Exact cones are exercised by benchmarks/bench_ows.py.
"""

from __future__ import annotations

import warnings

import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

import gqjax
import importlib

# gqjax.metrics.object_wrench_space is also the name of the contract function, which
# the package re-exports; the module itself comes from importlib.
ows_mod = importlib.import_module("gqjax.metrics.object_wrench_space")
from gqjax.metrics.object_wrench_space import (borst_ellipsoid, ellipsoid_task_quality,
                                       object_wrench_space, object_wrench_space_points,
                                       ows_quality)

MU = 0.5
K = 6
RADIUS = 0.05
CHUNK = 32
NFC = int(gqjax.Status.NOT_FORCE_CLOSURE)
INVALID = int(gqjax.Status.INVALID_INPUT)


# ---------------------------------------------------------------------------
# Independent numpy/Qhull references
# ---------------------------------------------------------------------------

def brute_force_ows(wrenches, vertices):
    """Seed 000 Eqs. 8-9 on the complete Qhull hull (None when not force closure).

    ``r_ij = o(H_j, 0) / (v_i . n_j)``, ``Q = min{r_ij : r_ij > 0}``.
    """
    hull = ConvexHull(wrenches)
    normals, b = hull.equations[:, :-1], hull.equations[:, -1]   # n.x + b <= 0 inside
    offsets = -b
    scale = np.max(np.linalg.norm(wrenches, axis=1))
    if np.min(offsets) <= 1e-12 * scale:
        return None
    dots = vertices @ normals.T                                    # (V, F)
    r = np.where(dots > 0, offsets[None, :] / np.where(dots > 0, dots, 1.0), np.inf)
    return float(np.min(r[r > 0]))


def qhull_inradius(wrenches):
    """Least facet offset of conv(wrenches) (None when the origin is not inside)."""
    hull = ConvexHull(wrenches)
    offsets = -hull.equations[:, -1]
    return float(np.min(offsets)) if np.min(offsets) > 0 else None


def rel_err(a, b):
    return abs(a - b) / abs(b)


# ---------------------------------------------------------------------------
# Fixtures
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def sphere_mesh():
    return trimesh.creation.icosphere(subdivisions=0, radius=RADIUS)


@pytest.fixture(scope="module")
def model():
    # Icosphere centred at the origin (its centre of mass); GraspIt!'s radius scale.
    return gqjax.GraspModel(friction=MU, cone=K, torque_scale=1.0 / RADIUS)


@pytest.fixture(scope="module")
def ows(sphere_mesh, tmp_path_factory):
    return object_wrench_space(sphere_mesh, MU, center=np.zeros(3), torque_scale=1.0 / RADIUS,
                               cone_samples=4, cache_dir=tmp_path_factory.mktemp("owscache"))


@pytest.fixture(scope="module")
def grasps():
    """24 seeded 4-contact grasps on the sphere: mostly force closure, a few
    not; row 22 has its last contact masked out, row 23 a NaN."""
    rng = np.random.default_rng(7)
    B, m = 24, 4
    p = rng.normal(size=(B, m, 3))
    p = RADIUS * p / np.linalg.norm(p, axis=-1, keepdims=True)
    n = -p / RADIUS + rng.normal(scale=0.25, size=(B, m, 3))
    # Rows 0-2: every contact in one hemisphere, so W misses the origin.
    p[:3, :, 2] = np.abs(p[:3, :, 2])
    n[:3] = -p[:3] / RADIUS
    n[:3, :, 2] -= 2.0
    mask = np.ones((B, m), bool)
    mask[22, 3] = False
    p[23, 1, 0] = np.nan
    return p, n, mask


@pytest.fixture(scope="module")
def ows_result(grasps, model, ows):
    p, n, mask = grasps
    return ows_quality(p, n, model, ows, mask=mask, chunk_size=CHUNK)


def _wrenches(p, n, model, mask_row=None):
    if mask_row is not None:
        p, n = p[mask_row], n[mask_row]
    return np.asarray(gqjax.contact_wrench_sets(p, n, model)).reshape(-1, 6)


# ---------------------------------------------------------------------------
# Object wrench space (host)
# ---------------------------------------------------------------------------

def test_ows_is_the_hull_of_the_eq6_wrenches(sphere_mesh, ows):
    pts = object_wrench_space_points(sphere_mesh, MU, center=np.zeros(3),
                                     torque_scale=1.0 / RADIUS, cone_samples=4)
    # 20 faces x 3 corners, all distinct (vertex, face normal) pairs, 4 + 1 samples each.
    assert pts.shape == (20 * 3 * 5, 6)
    np.testing.assert_allclose(np.linalg.norm(pts[:, :3], axis=1), 1.0, rtol=0, atol=1e-14)
    # Every returned vertex is a sample, and every sample is inside conv(vertices).
    d = np.min(np.linalg.norm(ows[:, None, :] - pts[None, :, :], axis=-1), axis=1)
    assert np.all(d == 0.0)
    eq = ConvexHull(ows).equations
    assert np.max(pts @ eq[:, :6].T + eq[:, 6]) <= 1e-12
    # On a sphere every sampled wrench is extreme except a few.
    assert len(ows) >= 0.5 * len(pts)


def test_ows_unit_forces_cover_the_cone_boundary_and_axis():
    n = np.array([[0.0, 0.0, 1.0]])
    e = ows_mod._unit_cone_forces(n, 0.5, 8)
    assert e.shape == (1, 9, 3)
    np.testing.assert_allclose(np.linalg.norm(e, axis=-1), 1.0, atol=1e-15)
    ang = np.arccos(e[0] @ n[0])
    np.testing.assert_allclose(ang[:8], np.arctan(0.5), atol=1e-14)
    assert ang[8] == 0.0


def test_ows_vertex_normals_mode(sphere_mesh):
    pts = object_wrench_space_points(sphere_mesh, MU, center=np.zeros(3), cone_samples=3,
                                     normals="vertex")
    assert pts.shape == (12 * 4, 6)
    # The icosphere's vertex normals are radial: the axis force is -v/|v|.
    axis_forces = pts.reshape(12, 4, 6)[:, 3, :3]
    v = np.asarray(sphere_mesh.vertices)
    np.testing.assert_allclose(axis_forces, -v / np.linalg.norm(v, axis=1, keepdims=True),
                               atol=1e-12)


def test_ows_cache_roundtrip_and_key(sphere_mesh, tmp_path, monkeypatch):
    kw = dict(center=np.zeros(3), torque_scale=1.0 / RADIUS, cone_samples=3, cache_dir=tmp_path)
    first = object_wrench_space(sphere_mesh, MU, **kw)
    files = sorted(tmp_path.glob("ows-*.npz"))
    assert len(files) == 1

    def no_hull(points):
        raise AssertionError("the cached OWS should not be recomputed")

    monkeypatch.setattr(ows_mod, "_hull_vertices", no_hull)
    again = object_wrench_space(sphere_mesh, MU, **kw)
    np.testing.assert_array_equal(first, again)
    monkeypatch.undo()
    # Another parameter is another key; cache=False neither reads nor writes.
    object_wrench_space(sphere_mesh, 0.4, **kw)
    assert len(list(tmp_path.glob("ows-*.npz"))) == 2
    object_wrench_space(sphere_mesh, 0.3, cache=False, **kw)
    assert len(list(tmp_path.glob("ows-*.npz"))) == 2
    # A corrupt cache file is ignored and rewritten.
    files[0].write_bytes(b"not an npz")
    np.testing.assert_array_equal(object_wrench_space(sphere_mesh, MU, **kw), first)


def test_ows_cache_dir_from_environment(sphere_mesh, tmp_path, monkeypatch):
    monkeypatch.setenv(ows_mod.OWS_CACHE_ENV, str(tmp_path / "env"))
    assert ows_mod.ows_cache_dir() == tmp_path / "env"
    object_wrench_space(sphere_mesh, MU, center=np.zeros(3), cone_samples=3)
    assert len(list((tmp_path / "env").glob("ows-*.npz"))) == 1


def test_ows_non_watertight_falls_back_to_centroid(sphere_mesh, tmp_path):
    open_mesh = trimesh.Trimesh(sphere_mesh.vertices, sphere_mesh.faces[1:], process=False)
    assert not open_mesh.is_watertight
    with pytest.warns(UserWarning, match="watertight"):
        pts = object_wrench_space_points(open_mesh, MU, cone_samples=3)
    # The centroid of the icosphere's vertices is the origin.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ref = object_wrench_space_points(open_mesh, MU, center=open_mesh.vertices.mean(axis=0),
                                         cone_samples=3)
    np.testing.assert_allclose(pts, ref, atol=1e-15)


def test_ows_mesh_loads_from_path(tmp_path):
    path = tmp_path / "can.stl"       # 40 faces: a few hundred OWS vertices in < 1 s
    trimesh.creation.cylinder(radius=0.03, height=0.1, sections=10).export(path)
    V = object_wrench_space(path, MU, torque_scale="radius", cone_samples=3, cache_dir=tmp_path)
    assert V.ndim == 2 and V.shape[1] == 6 and len(V) > 100
    assert np.all(np.isfinite(V))


def test_ows_qhull_failure_is_a_value_error(sphere_mesh, monkeypatch):
    import scipy.spatial

    def broken(*args, **kwargs):
        raise scipy.spatial.QhullError("QH6154 initial simplex is flat")

    monkeypatch.setattr(scipy.spatial, "ConvexHull", broken)
    with pytest.raises(ValueError, match="lower-dimensional"):
        object_wrench_space(sphere_mesh, MU, center=np.zeros(3), cache=False)


@pytest.mark.parametrize("kwargs, match", [
    (dict(friction=0.0), "friction"),
    (dict(friction=float("nan")), "friction"),
    (dict(cone_samples=2), "cone_samples"),
    (dict(cone_samples=4.0), "cone_samples"),
    (dict(normals="smooth"), "normals"),
    (dict(torque_scale="diameter"), "torque_scale"),
    (dict(torque_scale=-1.0), "torque_scale"),
    (dict(center=(0.0, 0.0)), "center"),
])
def test_ows_rejects_bad_arguments(sphere_mesh, kwargs, match):
    args = dict(friction=MU, center=np.zeros(3), cache=False)
    args.update(kwargs)
    friction = args.pop("friction")
    with pytest.raises(ValueError, match=match):
        object_wrench_space(sphere_mesh, friction, **args)


# ---------------------------------------------------------------------------
# Q_OWS on the engine
# ---------------------------------------------------------------------------

def test_ows_quality_matches_brute_force_eqs_8_9(grasps, model, ows, ows_result):
    p, n, mask = grasps
    q = ows_result
    n_fc = 0
    for b in range(22 + 1):
        W = _wrenches(p[b], n[b], model, mask[b])
        ref = brute_force_ows(W, ows)
        if ref is None:
            assert not bool(q.force_closure[b])
            assert int(q.status[b]) & NFC
            assert float(q.value[b]) <= 0
        else:
            n_fc += 1
            assert bool(q.force_closure[b])
            assert rel_err(float(q.value[b]), ref) <= 1e-9, b
            assert float(q.lower[b]) <= float(q.upper[b])
    assert n_fc >= 10  # the comparison is not vacuous
    assert not np.asarray(q.force_closure[:3]).any()


def test_ows_quality_flags_invalid_rows_only(ows_result):
    q = ows_result
    assert int(q.status[23]) & INVALID and not bool(q.force_closure[23])
    assert float(q.value[23]) == -np.inf
    assert not np.any(np.asarray(q.status[:23]) & INVALID)
    assert np.all(np.isfinite(np.asarray(q.value[:23])))


def test_ows_quality_matches_cpp_reference(grasps, model, ows, ows_result):
    from gqjax.baselines import reference
    p, n, mask = grasps
    q = ows_result
    for b in range(23):
        W = _wrenches(p[b], n[b], model, mask[b])
        for ref in (reference.pqh_ows(W, ows), reference.brute_force_ows(W, ows)):
            assert bool(q.force_closure[b]) == ref.force_closure, b
            if ref.force_closure:
                assert rel_err(float(q.value[b]), ref.value) <= 1e-9, b


def test_ows_quality_of_negated_set_is_the_resistance_reading(grasps, model, ows, ows_result):
    # Same compiled program (same shapes); Q(-K) is the resisting-wrench reading.
    p, n, mask = grasps
    q_neg = ows_quality(p, n, model, -ows, mask=mask, chunk_size=CHUNK)
    checked = 0
    for b in (3, 4, 5, 6):
        W = _wrenches(p[b], n[b], model, mask[b])
        ref = brute_force_ows(W, -ows)
        if ref is not None:
            checked += 1
            assert rel_err(float(q_neg.value[b]), ref) <= 1e-9
    assert checked >= 2


def test_ows_quality_of_a_small_task_set_scales_inversely(grasps, model, ows, ows_result):
    """Q(cK) = Q(K) / c, also for c K with support < 1 (the engine's seeded
    Ferrari-Canny upper bound does not cap it)."""
    p, n, mask = grasps
    q_small = ows_quality(p, n, model, 0.05 * ows, mask=mask, chunk_size=CHUNK)
    fc = np.asarray(ows_result.force_closure)
    np.testing.assert_array_equal(np.asarray(q_small.force_closure), fc)
    assert fc.sum() >= 10
    np.testing.assert_allclose(np.asarray(q_small.value)[fc],
                               np.asarray(ows_result.value)[fc] / 0.05, rtol=1e-9)
    up = np.asarray(q_small.upper)[fc]
    assert np.all(np.asarray(q_small.lower)[fc] <= up)
    # Rows without force closure keep W's signed distance, whatever K is.
    np.testing.assert_array_equal(np.asarray(q_small.value)[~fc],
                                  np.asarray(ows_result.value)[~fc])


def test_ows_quality_float32_follows_dtype(grasps, model, ows, ows_result):
    p, n, mask = grasps
    q32 = ows_quality(p[:22].astype(np.float32), n[:22].astype(np.float32), model,
                      ows.astype(np.float32), mask=mask[:22], chunk_size=CHUNK)
    assert q32.value.dtype == jnp.float32
    fc = np.asarray(ows_result.force_closure[:22])
    v64 = np.asarray(ows_result.value[:22])
    v32 = np.asarray(q32.value, np.float64)
    assert np.array_equal(np.asarray(q32.force_closure), fc)
    scale = np.maximum(np.abs(v64), 1e-3)
    assert np.max(np.abs(v32 - v64)[fc] / scale[fc]) <= 1e-4


@pytest.mark.parametrize("bad, match", [
    (np.zeros((4, 5)), "shape"),
    (np.zeros((4, 6)), "all zero"),
    (np.full((4, 6), np.nan), "NaN"),
    (np.ones((2, 4, 6)), r"\(V, 6\)"),
])
def test_ows_quality_rejects_bad_task_vertices(grasps, model, bad, match):
    p, n, _ = grasps
    with pytest.raises(ValueError, match=match):
        ows_quality(p, n, model, bad)


def test_ows_quality_rejects_non_model(grasps, ows):
    p, n, _ = grasps
    with pytest.raises(ValueError, match="GraspModel"):
        ows_quality(p, n, "l1", ows)


# ---------------------------------------------------------------------------
# Ellipsoid task sets
# ---------------------------------------------------------------------------

def _valid_rows(grasps):
    p, n, mask = grasps
    return p[:23], n[:23], mask[:23]


def _qhull_inradii(grasps, model):
    p, n, mask = _valid_rows(grasps)
    return np.array([np.nan if (r := qhull_inradius(_wrenches(p[b], n[b], model, mask[b])))
                     is None else r for b in range(len(p))])


@pytest.mark.parametrize("scale", [1.0, 4.0, 0.01])
def test_ball_task_is_ferrari_canny_scaled(grasps, model, scale):
    """A = s^2 I is the ball of radius s: Q = Q_FC / s (Q_FC from Qhull).

    s = 1 is Ferrari-Canny itself; s < 1 makes h_K < 1 everywhere, which the
    engine's seeded Ferrari-Canny upper bound would cap without the rescale.
    """
    p, n, mask = _valid_rows(grasps)
    ref = _qhull_inradii(grasps, model)
    q = ellipsoid_task_quality(p, n, model, scale ** 2 * np.eye(6), mask=mask, chunk_size=CHUNK)
    ok = np.isfinite(ref)
    assert ok.sum() >= 10
    np.testing.assert_array_equal(np.asarray(q.force_closure), ok)
    np.testing.assert_allclose(np.asarray(q.value)[ok], ref[ok] / scale, rtol=1e-9)
    assert np.all(np.asarray(q.value)[~ok] <= 0)


def test_ellipsoid_matches_qhull_of_the_transformed_gws(grasps, model):
    """Q = inradius of L^-1 W for E = L B (Borst et al. with QuickHull)."""
    p, n, mask = _valid_rows(grasps)
    rng = np.random.default_rng(3)
    R, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    # Eigenvalues on both sides of 1: h_E < 1 in some directions.
    A = R @ np.diag([0.2, 0.5, 1.0, 2.0, 5.0, 8.0]) @ R.T
    L = np.linalg.cholesky(A)
    q = ellipsoid_task_quality(p, n, model, A, mask=mask, chunk_size=CHUNK)
    checked = 0
    for b in range(23):
        W = _wrenches(p[b], n[b], model, mask[b])
        ref = qhull_inradius(np.linalg.solve(L, W.T).T)
        if ref is None:
            assert not bool(q.force_closure[b])
            continue
        checked += 1
        assert rel_err(float(q.value[b]), ref) <= 1e-9, b
    assert checked >= 10


@pytest.mark.parametrize("bad, match", [
    (np.ones((6, 5)), "shape"),
    (np.triu(np.ones((6, 6))), "symmetric"),
    (-np.eye(6), "semidefinite"),
    (np.zeros((6, 6)), "zero"),
    (np.full((6, 6), np.inf), "NaN or inf"),
])
def test_ellipsoid_rejects_bad_matrices(grasps, model, bad, match):
    p, n, _ = grasps
    with pytest.raises(ValueError, match=match):
        ellipsoid_task_quality(p, n, model, bad)


# ---------------------------------------------------------------------------
# Borst et al.'s enclosing ellipsoid
# ---------------------------------------------------------------------------

def test_borst_ellipsoid_of_symmetric_polytopes():
    d = 6
    cube = np.array(np.meshgrid(*[[-1.0, 1.0]] * d)).reshape(d, -1).T
    np.testing.assert_allclose(borst_ellipsoid(cube), d * np.eye(d), atol=1e-6)
    cross = np.concatenate([np.eye(d), -np.eye(d)])
    np.testing.assert_allclose(borst_ellipsoid(cross), np.eye(d), atol=1e-6)


def test_borst_ellipsoid_is_linear_covariant_and_encloses():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(80, 6))
    A = borst_ellipsoid(P)
    M = rng.normal(size=(6, 6))
    A2 = borst_ellipsoid(P @ M.T)
    np.testing.assert_allclose(A2, M @ A @ M.T, rtol=1e-5, atol=1e-6 * np.abs(A2).max())
    inside = np.einsum("ij,ji->i", P, np.linalg.solve(A, P.T))
    assert np.max(inside) <= 1.0 + 1e-12
    # Minimal: at least d+1 points touch the boundary (John's condition).
    assert np.sum(inside >= 1.0 - 1e-6) >= 7


def test_borst_ellipsoid_rejects_flat_points():
    with pytest.raises(ValueError, match="span"):
        borst_ellipsoid(np.random.default_rng(0).normal(size=(20, 6)) * [1, 1, 1, 1, 1, 0])


def test_borst_approximation_is_a_lower_bound_of_q_ows(grasps, model, ows, ows_result):
    p, n, mask = _valid_rows(grasps)
    A = borst_ellipsoid(ows)
    q = ellipsoid_task_quality(p, n, model, A, mask=mask, chunk_size=CHUNK)
    fc = np.asarray(ows_result.force_closure[:23])
    approx, exact = np.asarray(q.value)[fc], np.asarray(ows_result.value[:23])[fc]
    assert np.all(approx <= exact * (1 + 1e-9))
    assert np.all(approx > 0)
