"""GraspModel conventions: tangent frames, pytree behaviour, validation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gqjax


@pytest.mark.parametrize("normal", [[0, 0, 1.0], [1.0, 0, 0], [0.3, -0.8, 0.5], [0, 0, -2.0],
                                    [1e-3, 1.0, 1e-3]])
def test_tangent_frame_is_right_handed_orthonormal(normal):
    n, t1, t2 = (np.asarray(x) for x in gqjax.tangent_frame(jnp.asarray(normal)))
    np.testing.assert_allclose(n, np.asarray(normal) / np.linalg.norm(normal), atol=1e-15)
    frame = np.stack([t1, t2, n])
    np.testing.assert_allclose(frame @ frame.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(np.cross(t1, t2), n, atol=1e-14)


def test_tangent_rule_uses_the_smallest_component_axis():
    # n = z: smallest |component| is x (lowest index on ties), so t1 = +x.
    _, t1, t2 = gqjax.tangent_frame(jnp.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(np.asarray(t1), [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(np.asarray(t2), [0, 1, 0], atol=1e-15)


def test_model_is_a_pytree_with_static_cone_and_norm():
    model = gqjax.GraspModel(friction=0.4, cone=8, norm="linf", torque_scale=2.0)
    leaves, tree = jax.tree_util.tree_flatten(model)
    assert leaves == [0.4, 2.0]
    back = jax.tree_util.tree_unflatten(tree, [0.7, 3.0])
    assert back.friction == 0.7 and back.cone == 8 and back.norm == "linf"


def test_friction_gradient_flows_through_the_model():
    p = jnp.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])
    n = -p
    model = gqjax.GraspModel(friction=0.5, cone=8)
    g = jax.grad(lambda mu: gqjax.ferrari_canny(p, n, model.replace(friction=mu)).value)(0.5)
    assert np.isfinite(float(g)) and float(g) >= 0  # more friction never hurts


def test_cone_k_normalised_to_int_and_edges():
    m = gqjax.GraspModel(cone=np.int64(6), soft_finger=0.01)
    assert m.cone == 6 and isinstance(m.cone, int) and m.edges == 8
    with pytest.raises(ValueError, match="exact"):
        gqjax.GraspModel().edges


def test_center_must_be_a_finite_point():
    with pytest.raises(ValueError, match="center"):
        gqjax.GraspModel(center=[0, 0])
    with pytest.raises(ValueError, match="center"):
        gqjax.GraspModel(center=[0, np.nan, 0])
