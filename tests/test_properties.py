"""Hypothesis property tests of the signed quality.

Each example is one grasp of m = 4 contacts on a unit sphere (angles drawn by
hypothesis), so every example reuses one compiled program.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import gqjax

M = 4
# Each distinct model is one XLA compilation (seconds on a CPU), so examples
# reuse a few models and the default tolerance; 8 derandomized examples each.
SETTINGS = settings(max_examples=8, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])

angles = st.lists(st.tuples(st.floats(0.0, 2 * np.pi), st.floats(-0.95, 0.95)),
                  min_size=M, max_size=M)


def _grasp(ang, radius=1.0, tilt=None):
    phi = np.array([a for a, _ in ang])
    z = np.array([b for _, b in ang])
    r = np.sqrt(1 - z * z)
    p = radius * np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    n = -p / radius
    if tilt is not None:
        n = n + tilt
        n /= np.linalg.norm(n, axis=1, keepdims=True)
    return p, n


def _q(p, n, model, tol=None):
    return gqjax.ferrari_canny(p, n, model, tol=tol)


@SETTINGS
@given(ang=angles, rot=st.lists(st.floats(-3, 3), min_size=3, max_size=3),
       shift=st.lists(st.floats(-1, 1), min_size=3, max_size=3))
def test_rigid_motion_about_the_centre(ang, rot, shift):
    """Moving object, contacts and centre together leaves Q unchanged (exact cone)."""
    p, n = _grasp(ang)
    c = np.array([0.05, -0.02, 0.01])
    R = Rotation.from_rotvec(rot).as_matrix()
    t = np.asarray(shift)
    base = gqjax.GraspModel(friction=0.5, cone="exact", center=c)
    moved = base.replace(center=R @ c + t)
    q0 = _q(p, n, base)
    q1 = _q(p @ R.T + t, n @ R.T, moved)
    info = (ang, rot, shift, [(float(q.lower), float(q.upper), int(q.status), int(q.iterations))
                              for q in (q0, q1)])
    scale = max(abs(float(q0.value)), 1e-3)
    # Both frames certify an interval around the one true value.
    assert float(q0.lower) <= float(q1.upper) + 1e-12 * scale, info
    assert float(q1.lower) <= float(q0.upper) + 1e-12 * scale, info
    converged = [bool(int(q.status) & gqjax.Status.CONVERGED) for q in (q0, q1)]
    if all(converged):
        tol = 2 * gqjax.defaults.smooth_rtol(np.float64) * scale
        assert abs(float(q0.value) - float(q1.value)) <= tol, info
    else:
        # Repeated contacts can stall growth; it must say so.
        assert all(int(q.status) & (gqjax.Status.DEGENERATE | gqjax.Status.MAX_ITERATIONS)
                   for q, c in zip((q0, q1), converged) if not c), info


@SETTINGS
@given(ang=angles, perm=st.permutations(list(range(M))))
def test_contact_order_does_not_matter(ang, perm):
    p, n = _grasp(ang)
    model = gqjax.GraspModel(friction=0.4, cone=8)
    q0 = _q(p, n, model)
    q1 = _q(p[perm], n[perm], model)
    assert abs(float(q0.value) - float(q1.value)) <= 1e-11


@SETTINGS
@given(ang=angles, mu=st.floats(0.05, 1.0), grow=st.floats(1.01, 3.0),
       cone=st.sampled_from(["exact", 8]))
def test_more_friction_never_lowers_quality(ang, mu, grow, cone):
    p, n = _grasp(ang)
    lo = _q(p, n, gqjax.GraspModel(friction=mu, cone=cone))
    hi = _q(p, n, gqjax.GraspModel(friction=mu * grow, cone=cone))
    info = [(float(q.lower), float(q.value), float(q.upper), int(q.status)) for q in (lo, hi)]
    # Certified bounds: Q(mu) <= upper(mu) and lower(mu * grow) <= Q(mu * grow).
    assert float(hi.upper) >= float(lo.lower) - 1e-12, info
    if cone != "exact" and all(int(q.status) & gqjax.Status.CONVERGED for q in (lo, hi)):
        # A linearized cone's value is exact (to the float64 tolerance of the
        # solve), so the value itself must not fall, not only the bounds.
        scale = max(abs(float(lo.value)), 1e-3)
        assert float(hi.value) >= float(lo.value) - 1e-9 * scale, info


@SETTINGS
@given(ang=angles, norm=st.sampled_from(["l1", "linf"]))
def test_inscribed_exact_circumscribed(ang, norm):
    p, n = _grasp(ang)
    mu, k = 0.5, 8
    exact = _q(p, n, gqjax.GraspModel(friction=mu, cone="exact", norm=norm))
    inner = _q(p, n, gqjax.GraspModel(friction=mu, cone=k, norm=norm))
    outer = _q(p, n, gqjax.GraspModel(friction=mu / np.cos(np.pi / k), cone=k, norm=norm))
    assert float(inner.value) <= float(exact.upper) + 1e-12
    assert float(exact.lower) <= float(outer.value) + 1e-12
