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


def _dexnet_tangent_numpy(n):
    """Dex-Net's published rule, in numpy (SVD basis, 1000 sampled angles)."""
    u = np.linalg.svd(n.reshape(3, 1))[0]
    x, y = u[:, 1], u[:, 2]
    if np.dot(np.cross(x, y), n) < 0:
        y = -y
    best, best_theta, theta = 0.0, 0.0, 0.0
    for _ in range(1000):
        v = np.cos(theta) * x + np.sin(theta) * y
        if v[0] > best:
            best, best_theta = v[0], theta
        theta += 2 * np.pi / 1000
    return np.cos(best_theta) * x + np.sin(best_theta) * y


def test_peer_tangent_frames_follow_the_published_rules():
    rng = np.random.default_rng(7)
    normals = list(rng.normal(size=(40, 3))) + [np.eye(3)[i] * s for i in range(3)
                                                 for s in (1.0, -1.0)]
    frame = jax.jit(jax.vmap(lambda v: gqjax.tangent_frame(v, "dexnet")))
    out = frame(jnp.asarray(np.array(normals)))
    for i, v in enumerate(normals):
        n = v / np.linalg.norm(v)
        t1 = _dexnet_tangent_numpy(n)
        np.testing.assert_allclose(np.asarray(out[1][i]), t1, atol=1e-14)
        np.testing.assert_allclose(np.asarray(out[2][i]), np.cross(n, t1), atol=1e-14)
        _, g1, g2 = (np.asarray(x) for x in gqjax.tangent_frame(jnp.asarray(n), "graspit"))
        tx = np.cross(n, [1.0, 0, 0])
        tx = np.cross(n, [0, 0, 1.0]) if np.linalg.norm(tx) < 1e-12 else tx
        np.testing.assert_allclose(g1, tx / np.linalg.norm(tx), atol=1e-14)
        np.testing.assert_allclose(g2, np.cross(n, g1), atol=1e-14)


def test_default_frame_unchanged_and_callable_frames():
    n = jnp.asarray([0.3, -0.8, 0.5])
    for a, b in zip(gqjax.tangent_frame(n), gqjax.tangent_frame(n, "gqjax")):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    nn, t1, t2 = gqjax.tangent_frame(n, lambda u: jnp.array([0.0, 0.0, 1.0]))
    assert abs(float(jnp.dot(t1, nn))) < 1e-15 and abs(float(jnp.linalg.norm(t1)) - 1) < 1e-15
    np.testing.assert_allclose(np.asarray(jnp.cross(t1, t2)), np.asarray(nn), atol=1e-15)


def test_frame_and_soft_model_are_static_and_validated():
    m = gqjax.GraspModel(cone=8, tangent_frame="dexnet", soft_finger=0.005, soft_model="dexnet")
    leaves, tree = jax.tree_util.tree_flatten(m)
    back = jax.tree_util.tree_unflatten(tree, leaves)
    assert back.tangent_frame == "dexnet" and back.soft_model == "dexnet"
    # The engine rebuilds models from (cone, norm): the defaults.
    old = gqjax.GraspModel.tree_unflatten((8, "l1"), (0.5, 1.0, None, None))
    assert old.tangent_frame == "gqjax" and old.soft_model == "elliptic"
    with pytest.raises(ValueError, match="tangent_frame"):
        gqjax.GraspModel(tangent_frame="dex")
    with pytest.raises(ValueError, match="soft_model"):
        gqjax.GraspModel(soft_model="hard")
    with pytest.raises(ValueError, match="norm='l1'"):
        gqjax.GraspModel(cone=8, norm="linf", soft_finger=0.005, soft_model="dexnet")
    # Metrics that would silently drop the frame refuse the model.
    p = np.array([[0.05, 0, 0], [-0.05, 0, 0], [0, 0.05, 0]])
    with pytest.raises(ValueError, match="gqjax.metrics.peers"):
        gqjax.ferrari_canny(p, -p, m)


def test_dexnet_soft_finger_columns():
    m = gqjax.GraspModel(friction=0.4, cone=4, torque_scale=1000.0, soft_finger=0.005,
                         soft_model="dexnet")
    W = np.asarray(gqjax.contact_wrench_sets(np.array([[0.01, 0, 0]]),
                                             np.array([[0, 0, 2.0]]), m))
    c = np.pi * 0.005 ** 2 * 0.4 * 1000.0
    np.testing.assert_allclose(W[0, 4], [0, 0, 0, 0, 0, c], atol=1e-15)
    np.testing.assert_allclose(W[0, 5], [0, 0, 0, 0, 0, -c], atol=1e-15)


def test_generator_count_per_norm():
    """The one generator-count formula (issue 26: metrics used k^m for
    linf0, whose summands conv({0} U G_i D_i) hold k + 1 generators)."""
    assert gqjax.GraspModel(cone=3, norm="l1").generator_count(2) == 6
    assert gqjax.GraspModel(cone=3, norm="linf").generator_count(2) == 9
    assert gqjax.GraspModel(cone=3, norm="linf0").generator_count(2) == 16
    assert gqjax.GraspModel(cone=4, norm="linf0", soft_finger=0.01).generator_count(3) == 7 ** 3
    assert gqjax.GraspModel(cone="exact").generator_count(4) == 0
    assert gqjax.GraspModel(cone=8, norm="linf").generator_count(30) == int(1e9)


def test_linf0_default_iterations_reach_every_generator():
    """A linf0 grasp of 2 contacts x 3 edges has 16 generators: the default
    insertion limit covers them, and the value is the reference's on the
    explicit Minkowski sum with the origin in each summand."""
    from gqjax import reference

    model = gqjax.GraspModel(friction=0.7, cone=3, norm="linf0")
    rc = gqjax.Config().resolve(np.float64, exact=False, generators=model.generator_count(2))
    assert rc.max_iters >= 16
    p = np.array([[0.03, 0.0, 0.0], [-0.03, 0.004, 0.0]])
    n = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    q = gqjax.ferrari_canny(jnp.asarray(p), jnp.asarray(n), model)
    sets = np.asarray(gqjax.contact_wrench_sets(jnp.asarray(p), jnp.asarray(n), model))
    zero = np.zeros((2, 1, 6))
    W = reference.minkowski_points(np.concatenate([zero, sets], axis=1))
    ref = reference.pqh_gws(W)
    assert not (int(q.status) & int(gqjax.Status.MAX_ITERATIONS))
    assert abs(float(q.value) - ref.value) <= 1e-9 * max(1.0, abs(ref.value))
