"""Tests of the scipy Qhull baseline (gqjax.baselines.qhull): analytic values,
Qhull's flat-input errors handled explicitly, and the numpy Wolfe distance
(exact near the boundary)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from gqjax.baselines import qhull as QB
from gqjax.engine import Status
from helpers import exact_sq_distance, near_boundary_rims


def cube(d, lo=-1.0, hi=1.0):
    return np.array(np.meshgrid(*[[lo, hi]] * d)).reshape(d, -1).T


def cross(d):
    return np.concatenate([np.eye(d), -np.eye(d)])


@pytest.mark.parametrize("d", [2, 3, 6])
def test_analytic_force_closure_values(d):
    r = QB.qhull_quality(cube(d))
    assert r.force_closure and r.status == Status.CONVERGED
    assert r.value == pytest.approx(1.0, rel=1e-14)
    assert abs(np.max(np.abs(r.direction)) - 1.0) < 1e-14  # an axis normal
    r = QB.qhull_quality(cross(d))
    assert r.value == pytest.approx(1.0 / np.sqrt(d), rel=1e-14)
    r = QB.qhull_quality(2.0 * cross(d) + 0.1 * np.eye(d)[0])  # off-centre
    assert r.force_closure and 0 < r.value < 2.0 / np.sqrt(d)


@pytest.mark.parametrize("d", [2, 4, 6])
def test_analytic_distances(d):
    r = QB.qhull_quality(cube(d, 1.0, 2.0))  # nearest point is the corner (1,..,1)
    assert not r.force_closure and r.status & Status.NOT_FORCE_CLOSURE
    assert r.value == pytest.approx(-np.sqrt(d), rel=1e-13)
    np.testing.assert_allclose(r.direction, -np.ones(d) / np.sqrt(d), atol=1e-12)
    # nearest point on an edge/face, not a vertex: the facet offset would be
    # wrong (too close to 0) while the distance is exact
    P = cube(d, -1.0, 1.0) + 3.0 * np.eye(d)[0]
    r = QB.qhull_quality(P)
    assert r.value == pytest.approx(-2.0, rel=1e-13)


def test_flat_input_is_degenerate_not_an_error():
    rng = np.random.default_rng(0)
    flat = np.concatenate([rng.normal(size=(30, 5)), np.zeros((30, 1))], axis=1)
    r = QB.qhull_quality(flat)
    assert r.status & Status.DEGENERATE and r.value == 0.0 and not r.force_closure
    assert "QH6154" in r.message and r.facets == 0
    r = QB.qhull_quality(flat + np.eye(6)[5])  # flat, at distance 1
    assert r.status & Status.DEGENERATE and r.value == pytest.approx(-1.0, abs=1e-12)
    few = rng.normal(size=(4, 6)) + 5.0  # too few points for a 6-D simplex
    r = QB.qhull_quality(few)
    assert r.status & Status.DEGENERATE and "QH6214" in r.message
    assert r.value == pytest.approx(-QB.min_norm_point(few).distance, rel=1e-15) and r.value < -5
    r = QB.qhull_quality(np.zeros((10, 6)))
    assert r.value == 0.0 and r.status & Status.DEGENERATE


def test_origin_on_boundary_is_zero():
    P = cube(6, 0.0, 1.0)  # origin is a vertex
    r = QB.qhull_quality(P)
    assert r.value == 0.0 and not r.force_closure and r.status & Status.NOT_FORCE_CLOSURE


def _slsqp_distance(P):
    n = len(P)
    res = minimize(lambda w: float(np.sum((w @ P) ** 2)), np.full(n, 1.0 / n),
                   jac=lambda w: 2.0 * P @ (w @ P), method="SLSQP",
                   bounds=[(0, 1)] * n, constraints=[{"type": "eq", "fun": lambda w: w.sum() - 1}],
                   options={"ftol": 1e-16, "maxiter": 500})
    return float(np.sqrt(res.fun))


def test_min_norm_point_against_slsqp_and_certificate():
    rng = np.random.default_rng(1)
    for t in range(40):
        d = int(rng.integers(2, 7))
        P = rng.normal(size=(int(rng.integers(2, 25)), d)) + rng.normal(size=d) * 2
        mn = QB.min_norm_point(P)
        if mn.inside:
            continue
        assert mn.converged
        # feasibility: x is the stated convex combination
        assert np.all(mn.weights > 0) and mn.weights.sum() == pytest.approx(1.0, rel=1e-14)
        np.testing.assert_allclose(mn.weights @ P[mn.corral], mn.x, atol=1e-12)
        # optimality certificate: the plane through x orthogonal to x separates
        assert np.min(P @ mn.x) / mn.distance == pytest.approx(mn.distance, rel=1e-10)
        assert mn.distance == pytest.approx(_slsqp_distance(P), rel=1e-6)


def test_min_norm_point_inside_and_trivial_cases():
    assert QB.min_norm_point(cross(6)).inside
    mn = QB.min_norm_point(np.array([[3.0, 4.0]]))
    assert mn.distance == 5.0 and mn.iterations == 0
    mn = QB.min_norm_point(np.array([[1.0, -1.0], [1.0, 1.0]]))  # segment x = 1
    assert mn.distance == pytest.approx(1.0, rel=1e-15)
    np.testing.assert_allclose(mn.x, [1.0, 0.0], atol=1e-15)


# ---------------------------------------------------------------------------
# Near the boundary: the distance is exact (also used by test_reference.py)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2, 4, 5])
def test_near_boundary_distance_is_exact(seed):
    P = near_boundary_rims(seed)
    S = float(np.max(np.linalg.norm(P, axis=1)))
    mn = QB.min_norm_point(P)
    want = math.sqrt(exact_sq_distance(P, mn.corral))
    assert 1e-9 * S < want < 1e-7 * S  # the case is the one described
    assert mn.converged and not mn.inside
    assert mn.distance == pytest.approx(want, rel=1e-14)
    assert mn.lower <= mn.distance and mn.lower == pytest.approx(want, rel=1e-6)
    np.testing.assert_allclose(mn.weights @ P[mn.corral], mn.x, rtol=0, atol=1e-14 * S)
    r = QB.qhull_quality(P)
    assert r.status == Status.CONVERGED | Status.NOT_FORCE_CLOSURE
    assert r.value == pytest.approx(-want, rel=1e-14)
    # The exact phase alone (the float phase stops at its first point) gets
    # there too: the answer does not depend on where the float phase stopped.
    cold = QB.min_norm_point(P, gap_tol=10 * S)
    assert cold.converged and cold.distance == pytest.approx(want, rel=1e-14)


@pytest.mark.parametrize("bad", [np.zeros(6), np.zeros((0, 6)), np.full((3, 2), np.nan),
                                 np.zeros((3, 2), complex), "abc", [[1.0], [2.0, 3.0]]])
def test_bad_input_raises(bad):
    with pytest.raises(ValueError):
        QB.qhull_quality(bad)
    with pytest.raises(ValueError):
        QB.min_norm_point(bad)


def test_one_dimensional_input_is_refused():
    with pytest.raises(ValueError, match="d >= 2"):
        QB.qhull_quality(np.array([[1.0], [2.0]]))


def test_check_point_array_converts_to_float64():
    a = QB.check_point_array(np.arange(6, dtype=np.int32).reshape(3, 2))
    assert a.dtype == np.float64 and a.flags.c_contiguous
    with pytest.raises(ValueError, match="at most 3"):
        QB.check_point_array(np.zeros((2, 4)), max_dim=3)
