"""Tests of gqjax.hands: built-in MJCF hands, loader, MJX kinematics."""

from importlib import resources

import mujoco
import numpy as np
import pytest

import jax
import jax.numpy as jnp
from mujoco import mjx

from gqjax import hands
from gqjax.hands.kinematics import quat_to_mat


def _cpu_fk(hand, joints, wrist_pos, wrist_quat):
    """Reference: MuJoCo's CPU kinematics, mapped to the object frame."""
    d = mujoco.MjData(hand.mj_model)
    d.qpos[:] = hand.qpos0
    d.qpos[hand.joint_qposadr] = joints
    mujoco.mj_kinematics(hand.mj_model, d)
    R = np.asarray(quat_to_mat(jnp.asarray(wrist_quat)))
    to_obj = lambda x: ((x - hand.root_pos) @ hand.root_mat) @ R.T + wrist_pos  # noqa: E731
    tips = to_obj(d.site_xpos[hand.tip_site_ids])
    xmat = d.xmat[hand.sphere_body].reshape(-1, 3, 3)
    spheres = to_obj(d.xpos[hand.sphere_body] + np.einsum("kij,kj->ki", xmat, hand.sphere_center))
    return tips, spheres


@pytest.fixture(scope="module")
def three():
    return hands.three_finger()


def test_builtin_hands_are_package_data():
    for name in hands.BUILTIN_HANDS:
        ref = resources.files("gqjax.hands").joinpath(f"{name}.xml")
        assert ref.is_file()
        assert hands.builtin_path(name).is_file()
        m = mujoco.MjModel.from_xml_string(ref.read_text())
        assert m.nsite >= 3
    with pytest.raises(ValueError, match="unknown built-in"):
        hands.builtin_path("nope")


def test_builtin_hand_structure(three):
    assert three.num_fingertips == 3 and three.num_joints == 6
    np.testing.assert_allclose(three.tip_radius, 0.009)
    np.testing.assert_allclose(three.approach, [0, 0, 1], atol=1e-12)
    # Every joint limited; the "open" keyframe is the default configuration.
    assert three.joint_limited.all()
    np.testing.assert_allclose(three.initial_joints(), [-0.3, 0.4] * 3)
    pj = hands.parallel_jaw()
    assert pj.num_fingertips == 2 and pj.num_joints == 2
    np.testing.assert_allclose(pj.joint_upper, 0.048)


def test_mjx_kinematics_matches_mujoco(three):
    ha = hands.hand_arrays(three, jnp.float64)
    d0 = mjx.make_data(three.mjx_model)
    rng = np.random.default_rng(0)
    f = jax.jit(lambda p, q, j: hands.hand_forward(ha, three.mjx_model, d0, p, q, j))
    for _ in range(3):
        joints = rng.uniform(three.joint_lower, three.joint_upper)
        pos = rng.normal(size=3) * 0.05
        quat = rng.normal(size=4)
        pose = f(jnp.asarray(pos), jnp.asarray(quat), jnp.asarray(joints))
        tips, spheres = _cpu_fk(three, joints, pos, quat)
        np.testing.assert_allclose(np.asarray(pose.tips), tips, atol=1e-12)
        np.testing.assert_allclose(np.asarray(pose.spheres), spheres, atol=1e-12)


def test_kinematics_gradient_matches_finite_differences(three):
    ha = hands.hand_arrays(three, jnp.float64)
    d0 = mjx.make_data(three.mjx_model)
    r = jnp.asarray(np.random.default_rng(1).normal(size=(3, 3)))

    def f(theta):
        pose = hands.hand_forward(ha, three.mjx_model, d0, theta[:3], theta[3:7], theta[7:])
        return jnp.sum(pose.tips * r)

    theta = jnp.asarray(np.concatenate([[0.01, -0.02, 0.03], [0.9, 0.1, -0.2, 0.3],
                                        three.initial_joints() + 0.2]))
    # One compiled program gives both the gradient and the values.
    vg = jax.jit(jax.value_and_grad(f))
    g = np.asarray(vg(theta)[1])
    h = 1e-6
    fd = np.array([(vg(theta + h * e)[0] - vg(theta - h * e)[0]) / (2 * h)
                   for e in np.eye(len(theta))])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8)


def test_collision_spheres_cover_capsules(three):
    # The proximal capsule (radius 9 mm, axis 0..50 mm) of finger 0: every axis
    # point lies within the radius of some sphere of its body, with the same radius.
    body = mujoco.mj_name2id(three.mj_model, mujoco.mjtObj.mjOBJ_BODY, "f0_base")
    sel = three.sphere_body == body
    c, r = three.sphere_center[sel], three.sphere_radius[sel]
    np.testing.assert_allclose(r, 0.009)
    axis = np.stack([np.zeros(50), np.zeros(50), np.linspace(0, 0.05, 50)], 1)
    gap = np.min(np.linalg.norm(axis[:, None] - c[None], axis=-1), axis=1)
    assert gap.max() <= 0.5 * 0.009 + 1e-12
    # Fingertip spheres are flagged as such.
    tip_body = three.mj_model.site_bodyid[three.tip_site_ids[0]]
    assert three.sphere_is_tip[three.sphere_body == tip_body].all()


def test_loader_errors():
    xml = hands.builtin_xml("three_finger")
    with pytest.raises(ValueError, match="not in the model"):
        hands.load_hand(xml, fingertips=["nope"])
    free = """<mujoco><worldbody><body name="b"><freejoint/><geom size="0.01"/>
              <site name="s"/></body></worldbody></mujoco>"""
    with pytest.raises(ValueError, match="free/ball"):
        hands.load_hand(free, fingertips=["s"])
    bare = """<mujoco><worldbody><body name="b"><joint type="hinge"/><geom size="0.01"/>
              <site name="s"/></body></worldbody></mujoco>"""
    with pytest.raises(ValueError, match="name the fingertip sites"):
        hands.load_hand(bare)
    h = hands.load_hand(bare, fingertips=["s"])
    # Unlimited joints get a unit-wide normalisation range.
    assert not h.joint_limited[0]
    assert h.joint_upper[0] - h.joint_lower[0] == pytest.approx(1.0)


def test_margins_are_zeroed_for_mjx():
    # A model MJX refuses as written (box-mesh margins), loaded through MjSpec edits.
    xml = """<mujoco><asset><mesh name="m" vertex="0 0 0 1 0 0 0 1 0 0 0 1"/></asset>
      <default><geom margin="0.001"/></default>
      <worldbody><body name="b"><joint type="hinge" range="0 1"/>
        <geom type="box" size="0.01 0.01 0.01"/><site name="s"/>
        <body name="c" pos="0.05 0 0"><joint type="hinge" range="0 1"/><geom size="0.005"/>
          <body name="d"><joint type="hinge" axis="1 0 0" range="0 1"/>
            <geom type="mesh" mesh="m"/></body></body></body></worldbody></mujoco>"""
    with pytest.raises(NotImplementedError):
        mjx.put_model(mujoco.MjModel.from_xml_string(xml))
    h = hands.load_hand(xml, fingertips=["s"])
    assert np.all(h.mj_model.geom_margin == 0)
    # The collision geometry was read before the edit: box, sphere and mesh points.
    assert set(np.unique(h.sphere_body)) == {1, 2, 3}
    assert (h.sphere_radius == 0).sum() == 4          # the mesh's 4 vertices


def test_shadow_hand_loads_into_mjx(shadow_hand_dir):
    path = shadow_hand_dir / "reach.xml"
    hand = hands.shadow_hand(path)
    assert hand.num_fingertips == 5 and hand.num_joints == 24
    # The floor plane of the scene is not part of the hand's collision geometry.
    assert len(hand.sphere_radius) > 20
    assert (hand.sphere_body != 0).all()
    # Coupled distal joints appear as fixed-tendon limits.
    assert hand.tendon_matrix.shape[1] == 24 and hand.tendon_matrix.shape[0] > 0
    ha = hands.hand_arrays(hand, jnp.float64)
    d0 = mjx.make_data(hand.mjx_model)
    joints = 0.5 * (hand.joint_lower + hand.joint_upper)
    pos, quat = np.array([0.1, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0])
    pose = jax.jit(lambda j: hands.hand_forward(ha, hand.mjx_model, d0, jnp.asarray(pos),
                                                jnp.asarray(quat), j))(jnp.asarray(joints))
    tips, _ = _cpu_fk(hand, joints, pos, quat)
    np.testing.assert_allclose(np.asarray(pose.tips), tips, atol=1e-9)
