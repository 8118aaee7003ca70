"""The wrench model: bases, primitive wrenches, torque scale and centre."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import gqjax
from gqjax.wrench import cones as wrench


def test_contact_wrench_sets_follow_the_documented_model():
    p = np.array([[0.1, 0.0, 0.0], [-0.1, 0.02, 0.0]])
    n = np.array([[-1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])  # unnormalised on purpose
    c = np.array([0.0, 0.01, 0.0])
    model = gqjax.GraspModel(friction=0.3, cone=6, torque_scale=2.5, center=c)
    W = np.asarray(gqjax.contact_wrench_sets(p, n, model))
    assert W.shape == (2, 6, 6)
    for i in range(2):
        nh, t1, t2 = (np.asarray(x) for x in gqjax.tangent_frame(jnp.asarray(n[i])))
        for j in range(6):
            a = 2 * np.pi * j / 6
            f = nh + 0.3 * (np.cos(a) * t1 + np.sin(a) * t2)
            want = np.concatenate([f, 2.5 * np.cross(p[i] - c, f)])
            np.testing.assert_allclose(W[i, j], want, atol=1e-14)
        # Unit normal force, friction within the cone.
        np.testing.assert_allclose(W[i, :, :3] @ nh, 1.0, atol=1e-14)


def test_soft_finger_adds_torsion_poles():
    model = gqjax.GraspModel(friction=0.5, cone=4, soft_finger=0.01, torque_scale=3.0)
    W = np.asarray(gqjax.contact_wrench_sets(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), model))
    assert W.shape == (1, 6, 6)
    np.testing.assert_allclose(W[0, 4], [0, 0, 1, 0, 0, 3.0 * 0.01], atol=1e-15)
    np.testing.assert_allclose(W[0, 5], [0, 0, 1, 0, 0, -3.0 * 0.01], atol=1e-15)


def test_exact_cone_has_no_primitive_set():
    with pytest.raises(ValueError, match="linearized"):
        gqjax.contact_wrench_sets(np.zeros((2, 3)), np.ones((2, 3)), gqjax.GraspModel())


def test_wrench_scale_is_the_largest_axis_wrench():
    p = jnp.array([[1.0, 0, 0], [0, 2.0, 0]])
    n = jnp.array([[0, 0, 1.0], [0, 0, 1.0]])
    E = wrench.contact_basis(p, n, gqjax.GraspModel())
    np.testing.assert_allclose(float(wrench.wrench_scale(E)), np.sqrt(1 + 4.0))


def test_radius_preset_resolves_on_a_mesh():
    import trimesh

    mesh = trimesh.creation.box(extents=(0.2, 0.1, 0.1))
    model = gqjax.GraspModel.for_mesh(mesh, friction=0.5, cone=8)
    np.testing.assert_allclose(model.torque_scale, 1 / np.linalg.norm([0.1, 0.05, 0.05]))
    np.testing.assert_allclose(model.center, 0.0, atol=1e-12)
