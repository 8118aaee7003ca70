"""Tests of the exact C++ reference (gqjax.baselines.reference, kernels/): PQHGWS, the
full-hull mode, PQHOWS and the Eqs. 8-9 brute force (seed 000).

Accuracy criterion: values agree to 1e-9 relative to ``max(|Q|, 1e-3 S)``
with S the largest wrench norm (the floor keeps near-zero qualities from
demanding digits that rounding of a 6-D hull does not carry); force-closure
flags must be identical.  The scipy Qhull baseline
(:func:`gqjax.baselines.reference.qhull_quality`) is the independent oracle.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import zlib

import jax
import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

import gqjax
from gqjax.baselines import qhull as qhull_baseline
from gqjax.baselines import reference as R
from gqjax.engine import Status
from gqjax.wrench.cones import contact_basis, rim_coefficients
from helpers import exact_sq_distance, near_boundary_rims

# The wrench bases below must be float64 (tests/conftest.py enables x64 for the
# whole suite; repeated here so this module is correct when run alone).
jax.config.update("jax_enable_x64", True)

RTOL = 1e-9


def rel_err(a, b, scale):
    return abs(a - b) / max(abs(b), 1e-3 * scale)


# ---------------------------------------------------------------------------
# Grasp generation.  Wrenches are the engine's l1 model: contact_wrench_sets
# rows = rim coefficients (1, cos a_j, sin a_j, 0) times the per-contact basis.
# The basis is computed for all contacts of a test at once with a single
# jitted, fixed-size vmap (one compilation); test_basis_matches_... pins this
# to gqjax.contact_wrench_sets itself.
# ---------------------------------------------------------------------------
_CHUNK = 1024


@functools.lru_cache(maxsize=None)
def _basis_fn():
    def one(p, n, mu, s, c):
        model = gqjax.GraspModel(friction=mu, cone=4, torque_scale=s, center=c)
        return contact_basis(p[None], n[None], model)[0]

    return jax.jit(jax.vmap(one))


def contact_bases(points, normals, mu, scale, center):
    """(N,3),(N,3),(N,),(N,),(N,3) -> (N,4,6) float64 contact bases."""
    N = len(points)
    out = []
    for s in range(0, N, _CHUNK):
        sl = slice(s, s + _CHUNK)
        arrs = [np.asarray(a[sl], np.float64) for a in (points, normals, mu, scale, center)]
        pad = _CHUNK - len(arrs[0])
        if pad:
            arrs = [np.concatenate([a, np.repeat(a[-1:], pad, 0)]) for a in arrs]
        out.append(np.asarray(_basis_fn()(*arrs))[: _CHUNK - pad])
    return np.concatenate(out)


@functools.lru_cache(maxsize=None)
def rim(k):
    """(k, 4) rim coefficients of the k-edge pyramid (the engine's)."""
    return np.asarray(rim_coefficients(gqjax.GraspModel(cone=k), jax.numpy.float64))


def sets_from_basis(basis, k):
    """(m,4,6) basis -> (m,k,6) primitive wrenches (contact_wrench_sets)."""
    return np.einsum("kr,mrd->mkd", rim(k), basis)


def _primitive_meshes():
    return {
        "box": trimesh.creation.box(extents=[0.1, 0.06, 0.04]),
        "bar": trimesh.creation.box(extents=[0.4, 0.03, 0.03]),
        "icosphere": trimesh.creation.icosphere(subdivisions=2, radius=0.05),
        "cylinder": trimesh.creation.cylinder(radius=0.03, height=0.12, sections=24),
        "capsule": trimesh.creation.capsule(height=0.1, radius=0.02),
    }


class Grasps:
    """Seeded random grasps on one object: per grasp (m, 4, 6) bases."""

    def __init__(self, obj, count, ms, rng):
        self.bases = []
        if obj == "sphere":  # analytic sphere of radius 0.05 about the origin
            m_all = rng.choice(ms, count)
            P, N, owners = [], [], []
            for g, m in enumerate(m_all):
                u = rng.normal(size=(m, 3))
                u /= np.linalg.norm(u, axis=1, keepdims=True)
                P.append(0.05 * u)
                N.append(-u)
                owners.append(np.full(m, g))
            c, radius = np.zeros(3), 0.05
        else:
            mesh = obj
            c = np.asarray(mesh.centroid)
            radius = float(np.max(np.linalg.norm(mesh.vertices - c, axis=1)))
            m_all = rng.choice(ms, count)
            P, N, owners = [], [], []
            for g, m in enumerate(m_all):
                pts, fid = trimesh.sample.sample_surface(mesh, int(m), seed=int(rng.integers(2**31)))
                P.append(np.asarray(pts))
                N.append(-np.asarray(mesh.face_normals[fid]))
                owners.append(np.full(m, g))
        P, N, owners = np.concatenate(P), np.concatenate(N), np.concatenate(owners)
        mu = np.repeat(rng.uniform(0.2, 1.0, count), m_all)
        B = contact_bases(P, N, mu, np.full(len(P), 1.0 / radius), np.tile(c, (len(P), 1)))
        self.bases = [B[owners == g] for g in range(count)]


OBJECTS = {"sphere": "sphere", **_primitive_meshes()}


def check_certificate(W, res, tol_factor=16.0):
    """The returned direction u certifies the value: h_W(u) = max_i u.w_i = Q."""
    h = float(np.max(W @ res.direction))
    assert abs(h - res.value) <= tol_factor * res.tolerance + 1e-12 * res.scale, (h, res.value)


def compare_to_qhull(W, *, check_full=True):
    a = R.pqh_gws(W)
    c = R.qhull_quality(W)
    assert rel_err(a.value, c.value, a.scale) <= RTOL, (a, c)
    assert a.force_closure == c.force_closure, (a, c)
    assert bool(a.status & Status.CONVERGED)
    assert a.skipped == 0
    if check_full:
        b = R.quickhull_gws(W)
        assert rel_err(b.value, c.value, a.scale) <= RTOL, (b, c)
        assert b.force_closure == c.force_closure
    if a.value != 0.0:
        check_certificate(W, a)
    return a, c


# ---------------------------------------------------------------------------
# Contracts between modules
# ---------------------------------------------------------------------------
def test_status_bits_are_gqjax_status():
    from gqjax import _reference_ext as ext

    assert ext.STATUS_CONVERGED == Status.CONVERGED
    assert ext.STATUS_NOT_FORCE_CLOSURE == Status.NOT_FORCE_CLOSURE
    assert ext.STATUS_DEGENERATE == Status.DEGENERATE
    assert ext.STATUS_MAX_ITERATIONS == Status.MAX_ITERATIONS
    assert ext.STATUS_CAPACITY == Status.CAPACITY


def test_tolerance_rule_shared_with_qhull_baseline():
    assert R.DIST_TOL_ULPS_PER_DIM == qhull_baseline.ZERO_TOL_ULPS_PER_DIM
    W = np.random.default_rng(0).normal(size=(20, 6))
    assert R.distance_tolerance(W) == pytest.approx(qhull_baseline.zero_tolerance(W)[1], rel=1e-15)


@pytest.mark.parametrize("k", [4, 7, 16, 32])
def test_basis_wrenches_are_contact_wrench_sets(k):
    rng = np.random.default_rng(k)
    for _ in range(2):
        m = 3
        p = rng.normal(size=(m, 3)) * 0.05
        n = rng.normal(size=(m, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        mu, s, c = 0.4, 7.0, np.array([0.01, -0.02, 0.03])
        model = gqjax.GraspModel(friction=mu, cone=k, torque_scale=s, center=c)
        want = np.asarray(gqjax.contact_wrench_sets(p, n, model))
        B = contact_bases(p, n, np.full(m, mu), np.full(m, s), np.tile(c, (m, 1)))
        np.testing.assert_allclose(sets_from_basis(B, k), want, rtol=0, atol=1e-14)


# ---------------------------------------------------------------------------
# Random grasps against scipy Qhull (thousands)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(OBJECTS))
def test_l1_grasps_match_qhull(name):
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    g = Grasps(OBJECTS[name], 260, [2, 3, 4, 5, 6], rng)
    n_fc = 0
    for B in g.bases:
        m = len(B)
        # Qhull's cost explodes with the cocircular rims; keep its share small.
        k = int(rng.choice([4, 5, 6, 8] if m <= 4 else [4, 5]))
        W = sets_from_basis(B, k).reshape(-1, 6)
        a, _ = compare_to_qhull(W, check_full=m * k <= 24)
        n_fc += a.force_closure
    # Both branches of the algorithm are exercised on every object.
    assert 0 < n_fc < len(g.bases)


def test_object_mesh_grasps_match_qhull(object_meshes):
    meshes = object_meshes
    rng = np.random.default_rng(7)
    n_fc = n = 0
    for mesh in meshes.values():
        g = Grasps(mesh, 60, [3, 4, 5], rng)
        for B in g.bases:
            k = int(rng.choice([4, 6, 8] if len(B) <= 4 else [4, 5]))
            a, _ = compare_to_qhull(sets_from_basis(B, k).reshape(-1, 6), check_full=False)
            n_fc += a.force_closure
            n += 1
    assert 0 < n_fc < n


def test_large_k_grasps_match_qhull():
    """A few grasps with many cone edges (Qhull takes ~0.1 s each here)."""
    rng = np.random.default_rng(11)
    g = Grasps(OBJECTS["bar"], 12, [4], rng)
    for B in g.bases:
        compare_to_qhull(sets_from_basis(B, 16).reshape(-1, 6))


# ---------------------------------------------------------------------------
# Partial hull == full hull, and cheaper
# ---------------------------------------------------------------------------
def test_partial_equals_full_hull_many_grasps():
    rng = np.random.default_rng(3)
    total = 0
    for name in ("sphere", "box", "cylinder", "capsule"):
        g = Grasps(OBJECTS[name], 400, [3, 4, 5, 6], rng)
        for B in g.bases:
            k = int(rng.choice([4, 6, 8] if len(B) <= 4 else [4, 5]))
            W = sets_from_basis(B, k).reshape(-1, 6)
            a, b = R.pqh_gws(W), R.quickhull_gws(W)
            assert rel_err(a.value, b.value, a.scale) <= RTOL, (a, b)
            assert a.force_closure == b.force_closure
            assert a.skipped == 0 and b.skipped == 0
            total += 1
    assert total == 1600


def test_partial_hull_processes_fewer_points_and_hyperplanes():
    """Seed 000 Fig. 6 on a bar: the partial hull is much cheaper."""
    rng = np.random.default_rng(5)
    g = Grasps(OBJECTS["bar"], 40, [4], rng)
    rows = []
    for B in g.bases:
        W = sets_from_basis(B, 16).reshape(-1, 6)
        a, b = R.pqh_gws(W), R.quickhull_gws(W)
        assert rel_err(a.value, b.value, a.scale) <= RTOL
        rows.append((a.points_processed, b.points_processed, a.hyperplanes, b.hyperplanes,
                     a.iterations, b.iterations))
    rows = np.array(rows, float)
    assert np.all(rows[:, 0] <= rows[:, 1])
    assert np.all(rows[:, 2] < rows[:, 3])
    assert np.mean(rows[:, 1] / rows[:, 0]) > 2.0
    assert np.mean(rows[:, 3] / rows[:, 2]) > 10.0
    # iterations = points added after the initial simplex
    np.testing.assert_array_equal(rows[:, 0] - 7, rows[:, 4])


# ---------------------------------------------------------------------------
# L-inf: explicit Minkowski sums
# ---------------------------------------------------------------------------
def test_linf_minkowski_grasps_match_qhull():
    rng = np.random.default_rng(13)
    g = Grasps(OBJECTS["box"], 120, [2, 3], rng)
    n_fc = 0
    for i, B in enumerate(g.bases):
        m = len(B)
        k = int(rng.choice([3, 4, 5, 6, 8] if m == 2 else [3, 4]))
        W = R.minkowski_points(sets_from_basis(B, k))
        assert W.shape == (k ** m, 6)
        a, _ = compare_to_qhull(W, check_full=i % 3 == 0)
        n_fc += a.force_closure
    assert 0 < n_fc < len(g.bases)


def test_minkowski_points_enumerates_all_sums():
    sets = np.arange(2 * 3 * 2, dtype=float).reshape(2, 3, 2)
    out = R.minkowski_points(sets)
    want = np.array([a + b for a, b in itertools.product(sets[0], sets[1])])
    np.testing.assert_array_equal(out, want)
    assert R.minkowski_points(sets[:1]).shape == (3, 2)


def test_minkowski_points_size_limit():
    m = int(np.ceil(np.log(R.MINKOWSKI_MAX_POINTS + 1) / np.log(8)))
    with pytest.raises(ValueError, match="MINKOWSKI_MAX_POINTS"):
        R.minkowski_points(np.zeros((m, 8, 6)))
    for bad in (np.zeros((4, 6)), np.zeros((2, 0, 6)), np.full((2, 2, 6), np.nan),
                np.zeros((2, 2, 6), complex)):
        with pytest.raises(ValueError):
            R.minkowski_points(bad)


# ---------------------------------------------------------------------------
# PQHOWS vs the Eqs. 8-9 brute force
# ---------------------------------------------------------------------------
def eqs_8_9_from_scipy(W, V):
    """Eqs. 8-9 on scipy's facets: min_j o_j / max_i v_i.n_j (h > 0)."""
    eq = ConvexHull(W).equations
    nrm = np.linalg.norm(eq[:, :-1], axis=1)
    normals, offsets = eq[:, :-1] / nrm[:, None], -eq[:, -1] / nrm
    h = np.max(V @ normals.T, axis=0)
    ok = h > 0
    return float(np.min(offsets[ok] / h[ok])), float(np.min(offsets))


def _ows_sets(rng):
    """A few task/object wrench sets K (vertices of CH(K))."""
    box = trimesh.creation.box(extents=[0.1, 0.06, 0.04])
    c = np.asarray(box.centroid)
    radius = float(np.max(np.linalg.norm(box.vertices - c, axis=1)))
    verts = np.asarray(box.vertices)
    vn = -np.asarray(box.vertex_normals)
    B = contact_bases(verts, vn, np.full(len(verts), 0.5), np.full(len(verts), 1 / radius),
                      np.tile(c, (len(verts), 1)))
    ows = sets_from_basis(B, 4).reshape(-1, 6)  # unit forces in the cones at the vertices
    ows = ows[ConvexHull(ows).vertices]
    cross = np.concatenate([np.eye(6), -np.eye(6)])
    rand = rng.normal(size=(30, 6)) * rng.uniform(0.2, 2.0, 6)
    return {"object": ows, "cross": cross, "random": rand, "one_sided": np.abs(rand)}


def test_pqh_ows_matches_brute_force_and_scipy():
    rng = np.random.default_rng(17)
    K = _ows_sets(rng)
    g = Grasps(OBJECTS["box"], 150, [3, 4, 5], rng)
    n_fc = 0
    for i, B in enumerate(g.bases):
        k = int(rng.choice([4, 6, 8] if len(B) <= 4 else [4, 5]))
        W = sets_from_basis(B, k).reshape(-1, 6)
        V = list(K.values())[i % len(K)]
        p, b = R.pqh_ows(W, V), R.brute_force_ows(W, V)
        gws = R.pqh_gws(W)
        assert p.force_closure == b.force_closure == gws.force_closure
        if not p.force_closure:  # undefined: the signed GWS quality, flagged
            assert p.status & Status.NOT_FORCE_CLOSURE and b.status & Status.NOT_FORCE_CLOSURE
            assert rel_err(p.value, gws.value, gws.scale) <= RTOL
            assert rel_err(b.value, gws.value, gws.scale) <= RTOL
            continue
        n_fc += 1
        want, _ = eqs_8_9_from_scipy(W, V)
        assert p.status & Status.CONVERGED and not p.status & Status.NOT_FORCE_CLOSURE
        assert abs(p.value - want) <= RTOL * want, (p.value, want)
        assert abs(b.value - want) <= RTOL * want, (b.value, want)
        # the limiting facet: r V touches it and r V stays inside W
        h = np.max(V @ p.direction)
        assert abs(p.value * h - np.max(W @ p.direction)) <= 1e-9 * gws.scale
        assert p.hyperplanes <= b.hyperplanes
    assert n_fc >= 20


def test_pqh_ows_scaling_and_ball_bound():
    rng = np.random.default_rng(19)
    g = Grasps(OBJECTS["sphere"], 60, [4, 5], rng)
    u = rng.normal(size=(200, 6))
    u /= np.linalg.norm(u, axis=1, keepdims=True)  # K inside the unit ball
    checked = 0
    for B in g.bases:
        W = sets_from_basis(B, 6).reshape(-1, 6)
        q = R.pqh_gws(W)
        if not q.force_closure:
            continue
        r1 = R.pqh_ows(W, u).value
        r2 = R.pqh_ows(W, 2.0 * u).value
        assert r2 == pytest.approx(r1 / 2.0, rel=1e-12)
        assert r1 >= q.value * (1 - 1e-12)  # r B in W  =>  r K in W
        checked += 1
    assert checked >= 5


def test_pqh_ows_zero_set_is_unbounded():
    W = np.concatenate([np.eye(6), -np.eye(6)])
    r = R.pqh_ows(W, np.zeros((3, 6)))
    assert r.value == np.inf and r.force_closure


# ---------------------------------------------------------------------------
# Hand-made degenerate cases
# ---------------------------------------------------------------------------
def _wrenches(p, n, mu, k):
    m = len(p)
    B = contact_bases(p, n, np.full(m, mu), np.ones(m), np.zeros((m, 3)))
    return sets_from_basis(B, k).reshape(-1, 6)


def _assert_flat(res, value):
    assert res.status & Status.DEGENERATE
    assert res.status & Status.NOT_FORCE_CLOSURE
    assert not res.force_closure
    assert res.rank < res.direction.shape[0]
    assert res.value == pytest.approx(value, abs=1e-12)


def test_flat_set_through_origin():
    rng = np.random.default_rng(0)
    Y = rng.normal(size=(40, 5))
    W = np.concatenate([Y, np.zeros((40, 1))], axis=1) @ np.linalg.qr(rng.normal(size=(6, 6)))[0]
    for f in (R.pqh_gws, R.quickhull_gws):
        _assert_flat(f(W), 0.0)
    c = R.qhull_quality(W)
    assert c.status & Status.DEGENERATE and c.value == 0.0 and "QH6154" in c.message
    o = R.pqh_ows(W, np.eye(6))
    assert not o.force_closure and o.status & Status.DEGENERATE


def test_flat_set_off_the_origin():
    rng = np.random.default_rng(1)
    Y = rng.normal(size=(40, 5))
    Y -= Y.mean(0)  # 0 strictly inside conv(Y) in R^5
    W = np.concatenate([Y, np.ones((40, 1))], axis=1)  # hyperplane x6 = 1
    _assert_flat(R.pqh_gws(W), -1.0)
    assert R.qhull_quality(W).value == pytest.approx(-1.0, abs=1e-12)
    # origin in the affine hull but outside the set: the distance in R^5
    Y2 = Y + np.array([3.0, 0, 0, 0, 0])
    W2 = np.concatenate([Y2, np.zeros((40, 1))], axis=1)
    want = qhull_baseline.qhull_quality(Y2).value  # a full-dimensional 5-D hull
    assert want < 0
    res = R.pqh_gws(W2)
    _assert_flat(res, want)
    check_certificate(W2, res)


def test_duplicated_points_do_not_change_q():
    rng = np.random.default_rng(2)
    g = Grasps(OBJECTS["box"], 30, [4], rng)
    for B in g.bases:
        W = sets_from_basis(B, 6).reshape(-1, 6)
        base = R.pqh_gws(W)
        W2 = np.concatenate([W, W, W[::3]])[rng.permutation(len(W) * 2 + len(W[::3]))]
        for f in (R.pqh_gws, R.quickhull_gws):
            r = f(W2)
            assert rel_err(r.value, base.value, base.scale) <= 1e-12
            assert r.force_closure == base.force_closure


def test_two_antipodal_contacts_are_flat():
    p = np.array([[0.05, 0, 0], [-0.05, 0, 0]])
    W = _wrenches(p, -p / 0.05, 0.5, 8)
    # torque about the contact axis is zero: W lies in a 5-D subspace
    for f in (R.pqh_gws, R.quickhull_gws):
        _assert_flat(f(W), 0.0)
    c = R.qhull_quality(W)
    assert c.status & Status.DEGENERATE and c.value == 0.0


def test_collinear_contacts_are_flat():
    p = np.array([[-0.05, 0, 0], [0.0, 0, 0], [0.05, 0, 0]])
    n = np.array([[0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0]])
    W = _wrenches(p, n, 0.5, 6)
    res = R.pqh_gws(W)
    c = R.qhull_quality(W)
    assert res.status & Status.DEGENERATE and c.status & Status.DEGENERATE
    assert res.value == pytest.approx(c.value, abs=1e-12)
    assert res.value <= 0.0


def test_origin_on_a_facet_and_on_a_vertex():
    rng = np.random.default_rng(3)
    Y = rng.normal(size=(12, 5))
    Y -= Y.mean(0)
    on_plane = np.concatenate([np.zeros((12, 1)), Y], axis=1)  # facet x1 = 0 through 0
    above = np.concatenate([rng.uniform(0.5, 1.0, (8, 1)), rng.normal(size=(8, 5))], axis=1)
    W = np.concatenate([on_plane, above])
    for f in (R.pqh_gws, R.quickhull_gws, R.qhull_quality):
        r = f(W)
        assert r.value == 0.0 and not r.force_closure
        assert r.status & Status.NOT_FORCE_CLOSURE and not r.status & Status.DEGENERATE
    # the origin is a vertex of a cone-shaped set
    V = np.concatenate([np.zeros((1, 6)), rng.uniform(0.1, 1.0, (20, 6))])
    for f in (R.pqh_gws, R.quickhull_gws, R.qhull_quality):
        assert f(V).value == 0.0


@pytest.mark.parametrize("n", [1, 2, 3, 5, 6])
def test_fewer_than_seven_points(n):
    rng = np.random.default_rng(n)
    W = rng.normal(size=(n, 6)) + 2.0
    res = R.pqh_gws(W)
    c = R.qhull_quality(W)
    mn = qhull_baseline.min_norm_point(W)
    assert res.status & Status.DEGENERATE and c.status & Status.DEGENERATE
    assert res.value == pytest.approx(-mn.distance, rel=1e-12)
    assert c.value == pytest.approx(-mn.distance, rel=1e-12)
    check_certificate(W, res)
    if n == 1:
        assert res.value == pytest.approx(-np.linalg.norm(W[0]), rel=1e-15)


def test_all_points_at_origin_and_single_zero():
    for W in (np.zeros((1, 6)), np.zeros((9, 6))):
        r = R.pqh_gws(W)
        assert r.value == 0.0 and r.status & Status.DEGENERATE and r.rank == 0


def test_scale_invariance():
    rng = np.random.default_rng(4)
    g = Grasps(OBJECTS["capsule"], 20, [4], rng)
    for B in g.bases:
        W = sets_from_basis(B, 6).reshape(-1, 6)
        q = R.pqh_gws(W)
        for c in (1e-6, 1e6):
            r = R.pqh_gws(c * W)
            assert r.value == pytest.approx(c * q.value, rel=1e-12, abs=1e-15 * c * q.scale)
            assert r.force_closure == q.force_closure


def test_near_coplanar_perturbed_rims():
    """Rims perturbed by a few ulps (rounding-level noise on exact coplanarity)."""
    rng = np.random.default_rng(6)
    g = Grasps(OBJECTS["box"], 60, [4, 5], rng)
    for B in g.bases:
        W = sets_from_basis(B, 6).reshape(-1, 6)
        Wn = W * (1 + rng.choice([-1, 1], W.shape) * rng.integers(0, 8, W.shape) * 2.0 ** -52)
        compare_to_qhull(Wn)


def float32_rounded_sets(count=100, seed=2):
    """Grasp wrench sets rounded to float32, then used in float64.

    Rounding scatters the structurally coplanar wrenches (a contact's rim, a
    planar patch's shared force directions) by ~1e-8 S, so the hull has many
    facets of height 1e-9..1e-6 S.  Unrefined normals misjudged visibility on
    them and folded the surface: before the fix (issue 19), pqh_gws was wrong
    on 4 of these 300 sets (by up to 89%) and quickhull_gws on 8.
    """
    meshes = {
        "cylinder": OBJECTS["cylinder"],
        "capsule": OBJECTS["capsule"],
        "annulus": trimesh.creation.annulus(r_min=0.02, r_max=0.04, height=0.03, sections=24),
    }
    rng = np.random.default_rng(seed)
    sets = []
    for mesh in meshes.values():
        for B in Grasps(mesh, count, [3, 4, 5], rng).bases:
            k = int(rng.choice([4, 6, 8]))
            sets.append(sets_from_basis(B, k).reshape(-1, 6).astype(np.float32).astype(np.float64))
    return sets


def test_float32_rounded_grasps_match_qhull():
    """Issue 19 item 4: pqh_gws == quickhull_gws == Qhull on float32-rounded sets."""
    n_fc = n_cmp = n_drop = 0
    for W in float32_rounded_sets():
        a, b = R.pqh_gws(W), R.quickhull_gws(W)
        assert rel_err(a.value, b.value, a.scale) <= RTOL, (a, b)
        assert a.force_closure == b.force_closure and a.skipped == 0
        # (The complete hull drops one point of one annulus set, where float32
        # rounding keeps exact coplanarities of a flat face: it is flagged
        # DEGENERATE and its value still agrees.)
        n_drop += b.skipped > 0
        c = R.qhull_quality(W)
        # Near-boundary rows included: both distance phases are exact there
        # (before the settle phase they agreed only to ~1e-8 S).
        n_cmp += 1
        assert rel_err(a.value, c.value, a.scale) <= RTOL, (a, c)
        assert a.force_closure == c.force_closure
        if a.force_closure:
            n_fc += 1
            assert a.status == Status.CONVERGED, a
            check_certificate(W, a)
    assert n_cmp > 250 and 0 < n_fc < n_cmp and n_drop <= 1


# ---------------------------------------------------------------------------
# General dimension
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("d", [2, 3, 4, 5, 6])
def test_general_dimension_matches_qhull(d):
    rng = np.random.default_rng(100 + d)
    n_fc = 0
    for t in range(250):
        n = int(rng.integers(1, 40))
        if t % 3 == 0:  # structured: points on a few circles in random 2-flats
            c = max(1, n // 6)
            A = rng.normal(size=(c, 2, d))
            o = rng.normal(size=(c, d)) * 0.5
            a = 2 * np.pi * np.arange(6) / 6
            P = (o[:, None] + np.cos(a)[None, :, None] * A[:, 0, None]
                 + np.sin(a)[None, :, None] * A[:, 1, None]).reshape(-1, d)
        else:
            P = rng.normal(size=(n, d)) + rng.normal(size=d) * rng.uniform(0, 2)
        a = R.pqh_gws(P)
        b = R.quickhull_gws(P)
        c = R.qhull_quality(P)
        assert rel_err(a.value, c.value, a.scale) <= RTOL, (d, a, c)
        assert rel_err(b.value, c.value, a.scale) <= RTOL, (d, b, c)
        assert a.force_closure == b.force_closure == c.force_closure
        n_fc += a.force_closure
        if a.value != 0.0:
            check_certificate(P, a)
    assert n_fc > 20


def test_dimension_one():
    assert R.pqh_gws(np.array([[-2.0], [3.0]])).value == 2.0
    r = R.pqh_gws(np.array([[1.0], [3.0]]))
    assert r.value == -1.0 and not r.force_closure
    assert R.pqh_gws(np.array([[0.0], [3.0]])).value == 0.0
    assert R.pqh_ows(np.array([[-2.0], [3.0]]), np.array([[1.0], [-4.0]])).value == 0.5


def test_hull_facets_are_a_valid_hull():
    rng = np.random.default_rng(8)
    g = Grasps(OBJECTS["cylinder"], 5, [4], rng)
    for B in g.bases:
        W = sets_from_basis(B, 8).reshape(-1, 6)
        h = R.hull_facets(W)
        tol = h.result.tolerance
        # every point inside every facet; every facet through its vertices
        assert np.max(W @ h.normals.T - h.offsets) <= 64 * tol
        for nrm, b, v in zip(h.normals, h.offsets, h.vertices):
            np.testing.assert_allclose(W[v] @ nrm, b, atol=1e3 * tol)
        # same supporting planes as Qhull: each of ours is one of Qhull's
        eq = ConvexHull(W).equations
        assert np.min(h.offsets) == pytest.approx(np.min(-eq[:, -1]), rel=1e-9, abs=1e-12)
        assert h.result.facets == len(h.offsets)


# ---------------------------------------------------------------------------
# Wolfe distance: C++ vs numpy, certificates
# ---------------------------------------------------------------------------
def test_min_norm_point_cpp_matches_numpy():
    rng = np.random.default_rng(9)
    for t in range(300):
        d = int(rng.integers(2, 7))
        n = int(rng.integers(1, 60))
        P = rng.normal(size=(n, d)) + rng.normal(size=d) * 2
        a = R.min_norm_point(P)
        b = qhull_baseline.min_norm_point(P)
        assert a.inside == b.inside
        assert a.distance == pytest.approx(b.distance, rel=1e-13, abs=1e-13)
        if not a.inside:
            # The settled gap is at the tolerance, not amplified by S/|x|.
            tol = R.distance_tolerance(P)
            assert a.lower <= a.distance and a.distance - a.lower <= 4 * tol
            assert a.converged
            np.testing.assert_allclose(a.weights @ P[a.corral], a.x, atol=1e-12)
            assert np.all(a.weights > 0) and a.weights.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("seed", [0, 1, 2, 4, 5])
def test_near_boundary_distance_is_exact(seed):
    """Rims ~1e-8 S from the origin, float32-rounded (tests/test_qhull_baseline.py
    builds them): the plain Wolfe iteration stopped there on a wrong face
    with gaps ~1e-7 S; the settled value is the exact distance."""
    P = near_boundary_rims(seed)
    mn = R.min_norm_point(P)
    want = math.sqrt(exact_sq_distance(P, mn.corral))
    assert mn.converged and not mn.inside
    assert mn.distance == pytest.approx(want, rel=1e-13)
    assert mn.distance - mn.lower <= 4 * R.distance_tolerance(P)
    for f in (R.pqh_gws, R.quickhull_gws):
        r = f(P)
        assert r.status == Status.CONVERGED | Status.NOT_FORCE_CLOSURE, r
        assert r.value == pytest.approx(-want, rel=1e-13)
        check_certificate(P, r)
    assert R.qhull_quality(P).value == pytest.approx(-want, rel=1e-13)


# ---------------------------------------------------------------------------
# Misuse
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [
    np.zeros(6), np.zeros((2, 3, 6)), np.zeros((0, 6)), np.zeros((3, 0)),
    np.array([[1.0, np.nan]] * 3), np.array([[np.inf, 0.0]] * 3),
    np.zeros((4, 6), complex), np.zeros((4, 6), bool), np.array([["a", "b"]]),
    [[1, 2], [3]], None,
])
def test_bad_arrays_raise_value_error(bad):
    for f in (R.pqh_gws, R.quickhull_gws, R.qhull_quality, R.min_norm_point,
              R.hull_facets, lambda w: R.pqh_ows(w, np.ones((1, 6)))):
        with pytest.raises(ValueError):
            f(bad)


def test_dimension_limits():
    with pytest.raises(ValueError, match="at most"):
        R.pqh_gws(np.zeros((12, R.MAX_DIM + 1)))
    with pytest.raises(ValueError, match="d >= 2"):
        R.qhull_quality(np.zeros((3, 1)))
    with pytest.raises(ValueError, match="d >= 2"):
        R.hull_facets(np.zeros((3, 1)))


def test_ows_argument_checks():
    W = np.concatenate([np.eye(6), -np.eye(6)])
    with pytest.raises(ValueError, match="columns"):
        R.pqh_ows(W, np.ones((3, 5)))
    with pytest.raises(ValueError):
        R.brute_force_ows(W, np.full((2, 6), np.nan))


def test_accepts_integer_float32_and_jax_arrays():
    W = np.concatenate([np.eye(6), -np.eye(6)])
    want = R.pqh_gws(W).value
    assert want == pytest.approx(1 / np.sqrt(6), rel=1e-14)
    for x in (W.astype(int), W.astype(np.float32), jax.numpy.asarray(W), W.tolist(),
              np.asfortranarray(W)):
        assert R.pqh_gws(x).value == want


def test_result_is_frozen():
    r = R.pqh_gws(np.concatenate([np.eye(6), -np.eye(6)]))
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.value = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        r.direction[0] = 2.0
