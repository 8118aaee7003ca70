"""Tests of gqjax.validate: MJX disturbance simulation of grasps.

The fingertip-sphere simulations share one batch shape (3 grasps x 3
contacts) and the hand-mode ones another (3 parallel-jaw grasps), so the
suite compiles the MJX program twice.
"""

from types import SimpleNamespace

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")
pytest.importorskip("mujoco.mjx")

from gqjax import validate  # noqa: E402

EXTENTS = (0.1, 0.06, 0.06)


def _box():
    return trimesh.creation.box(extents=EXTENTS)


def _grasps():
    """(points, normals, mask) of three grasps on the box (inward normals)."""
    hx, hy, hz = np.asarray(EXTENTS) / 2
    points = np.array([
        # antipodal through the centre of mass (third finger masked off)
        [[hx, 0, 0], [-hx, 0, 0], [0, 0, 0]],
        # every normal along -z: pushes the box away, cannot resist +z
        [[0.02, 0.02, hz], [-0.02, 0.02, hz], [0, -0.02, hz]],
        # three fingers: two antipodal on +-y, one on +x
        [[-0.01, hy, 0], [-0.01, -hy, 0], [hx, 0, 0]],
    ])
    normals = np.array([
        [[-1, 0, 0], [1, 0, 0], [0, 0, 1]],
        [[0, 0, -1], [0, 0, -1], [0, 0, -1]],
        [[0, -1, 0], [0, 1, 0], [-1, 0, 0]],
    ], dtype=float)
    mask = np.array([[1, 1, 0], [1, 1, 1], [1, 1, 1]], dtype=bool)
    return points, normals, mask


@pytest.fixture(scope="module")
def result():
    points, normals, mask = _grasps()
    return validate.simulate(_box(), (points, normals), friction=0.5, mask=mask)


def test_antipodal_box_grasp_succeeds(result):
    assert result.success[0]
    assert np.all(result.held[0])
    # Held within the compliance of the fingers: well under the threshold.
    assert np.max(result.displacement[0]) < 0.5 * result.settings["max_displacement"]
    assert np.max(result.rotation[0]) < result.settings["max_rotation"]
    assert result.squeeze_displacement[0] < 1e-3


def test_half_space_grasp_fails(result):
    assert not result.success[1]
    # It cannot even survive the squeeze: the box is pushed away along -z.
    assert result.squeeze_displacement[1] > result.settings["max_displacement"]
    # Pushed by a load along -z it is lost; only a +z load pushes it back onto
    # the fingers.
    assert result.displacement[1, 5] > 10 * result.settings["max_displacement"]
    assert np.sum(~result.held[1]) >= 5


def test_result_shapes_and_settings(result):
    assert result.success.shape == (3,)
    assert result.displacement.shape == (3, 6) and result.rotation.shape == (3, 6)
    assert np.all(np.isfinite(result.displacement))
    s = result.settings
    assert s["friction"] == 0.5 and s["num_contacts"] == 3 and s["hull_vertices"] == 8
    np.testing.assert_allclose(s["mass"], np.prod(EXTENTS) * validate.DENSITY)
    np.testing.assert_allclose(s["disturbance_force"], s["mass"] * validate.GRAVITY)
    np.testing.assert_allclose(s["squeeze_force"], s["kp"] * s["squeeze_depth"])


def test_deterministic_for_fixed_seed_and_object_input(result):
    points, normals, mask = _grasps()
    box = _box()
    kw = dict(friction=0.5, mask=mask, position_noise=1e-3)
    a = validate.simulate(box, (points, normals), seed=3, **kw)
    b = validate.simulate(box, SimpleNamespace(points=points, normals=normals), seed=3, **kw)
    c = validate.simulate(box, (points, normals), seed=4, **kw)
    np.testing.assert_array_equal(a.displacement, b.displacement)
    np.testing.assert_array_equal(a.rotation, b.rotation)
    np.testing.assert_array_equal(a.success, b.success)
    assert not np.array_equal(a.displacement, c.displacement)
    # Noise-free: the same as the fixture's run.
    d = validate.simulate(box, SimpleNamespace(points=points, normals=normals), friction=0.5,
                          mask=mask)
    np.testing.assert_array_equal(d.displacement, result.displacement)


@pytest.mark.parametrize("kwargs, match", [
    (dict(grasps=np.zeros((2, 3, 3))), "points, normals"),
    (dict(grasps=(np.zeros((2, 3, 3)), np.zeros((2, 2, 3)))), "shape"),
    (dict(grasps=(np.zeros((2, 3, 3)), np.zeros((2, 3, 3)))), "non-zero normal"),
    (dict(grasps=(np.full((1, 2, 3), np.nan), np.ones((1, 2, 3)))), "finite"),
    (dict(friction=0.0), "friction"),
    (dict(friction=-1.0), "friction"),
    (dict(disturbance=0.0), "disturbance"),
    (dict(mask=np.ones((2, 2), bool)), "mask"),
    (dict(squeeze_steps=0), "squeeze_steps"),
    (dict(condim=5), "condim"),
])
def test_bad_input_raises(kwargs, match):
    points, normals, _ = _grasps()
    args = dict(grasps=(points, normals), friction=0.5)
    args.update(kwargs)
    grasps = args.pop("grasps")
    with pytest.raises(ValueError, match=match):
        validate.simulate(_box(), grasps, **args)


# --- hand mode ---------------------------------------------------------------
# One batch shape (3 grasps of the built-in parallel jaw) for every hand-mode
# simulation below: one more compile.

def _jaw_grasps():
    """Hand-placed parallel-jaw grasps of the box (HandPlanResult-like).

    The jaw's pads face each other along the hand's y axis, 98 mm apart when
    open (qpos 0) and 2 * 0.049 - 2 q apart at qpos (q, q); the pads' centres
    sit 45 mm in front of the hand frame along its approach axis z. The box
    is 60 mm across in y and z, so q = 0.019 touches it.
    """
    s = np.sqrt(0.5)
    return SimpleNamespace(
        qpos=np.array([[0.019, 0.019], [0.0, 0.0], [0.019, 0.019]]),
        wrist_pos=np.array([[0.0, 0.0, -0.045], [0.0, 0.0, -0.045], [0.0, 0.045, 0.0]]),
        # grasp 2: rotated 90 degrees about x (jaw along z, approach along -y)
        wrist_quat=np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0], [s, s, 0, 0]]),
        # normals at [left_pad, right_pad], pointing into the box
        normals=np.array([[[0, -1, 0], [0, 1, 0]], [[0, -1, 0], [0, 1, 0]],
                          [[0, 0, -1], [0, 0, 1]]], dtype=float))


@pytest.fixture(scope="module")
def jaw():
    from gqjax.hands import parallel_jaw

    return parallel_jaw()


@pytest.fixture(scope="module")
def hand_result(jaw):
    return validate.simulate(_box(), _jaw_grasps(), hand=jaw, friction=0.5)


def test_hand_parallel_jaw_grasp_holds(hand_result):
    r = hand_result
    for g in (0, 2):  # across y, and across z with a rotated wrist
        assert r.success[g]
        assert np.all(r.held[g])
        assert np.max(r.displacement[g]) < 0.5 * r.settings["max_displacement"]
        assert np.max(r.rotation[g]) < 0.5 * r.settings["max_rotation"]
        assert r.squeeze_displacement[g] < 1e-3
    # The two placements are congruent (turned about x, the box is square in
    # y-z): loads along x act alike on both, up to the contact solver.
    np.testing.assert_allclose(r.displacement[2, [0, 1]], r.displacement[0, [0, 1]], atol=5e-4)


def test_hand_open_hand_fails(hand_result):
    r = hand_result
    assert not r.success[1]
    # The fingers never touch: the squeeze does not move the box, and loads
    # along x and +z carry it away freely (0.5 a t^2 with a = g over 0.3 s).
    assert r.squeeze_displacement[1] < 1e-9
    free = 0.5 * validate.GRAVITY * (r.settings["disturb_steps"] * r.settings["timestep"]) ** 2
    np.testing.assert_allclose(r.displacement[1, [0, 1, 4]], free, rtol=0.05)
    assert np.sum(~r.held[1]) == 6


def test_hand_settings(hand_result, jaw):
    s = hand_result.settings
    assert s["mode"] == "hand" and s["hand"] == "parallel_jaw"
    assert s["joints"] == ["left", "right"] and s["num_contacts"] == 2
    assert set(s["contact_geoms"]) == {"palm", "left_finger", "right_finger"}
    assert s["excluded_geoms"] == []
    # Slide joints: lever 1, kp = f / depth.
    np.testing.assert_allclose(s["lever"], 1.0)
    np.testing.assert_allclose(s["kp"], s["squeeze_force"] / s["squeeze_depth"])
    np.testing.assert_allclose(s["squeeze_depth"],
                               validate.HAND_SQUEEZE_DEPTH_REL * max(EXTENTS))


def test_hand_set_points_close_past_the_plan(jaw):
    model, settings = validate.build_hand_model(_box(), jaw, friction=0.5)
    g = _jaw_grasps()
    q, pos, quat, normals, mask = validate._as_hand_grasps(g, jaw, None)
    state, rot = validate._hand_initial_state(model, jaw, settings, q, pos, quat, normals,
                                              mask, np.random.default_rng(0), 0.0)
    # Each pad presses along its normal: both slides close by f / kp = depth.
    np.testing.assert_allclose(state["ctrl"], g.qpos + settings["squeeze_depth"], atol=1e-12)
    assert state["qpos"].shape == (3, 2 + 7)
    np.testing.assert_array_equal(state["qpos"][:, :2], g.qpos)
    # The hand frame is the MJCF world here, so the object sits at the
    # inverse wrist pose: -t_w, and for grasp 2 turned -90 degrees about x.
    np.testing.assert_allclose(state["qpos"][:2, 2:5], -g.wrist_pos[:2], atol=1e-12)
    np.testing.assert_allclose(rot[2], [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-12)
    np.testing.assert_allclose(state["qpos"][2, 2:5], rot[2] @ -g.wrist_pos[2], atol=1e-12)


def test_hand_deterministic_for_fixed_seed(hand_result, jaw):
    kw = dict(hand=jaw, friction=0.5, position_noise=1e-3)
    a = validate.simulate(_box(), _jaw_grasps(), seed=3, **kw)
    b = validate.simulate(_box(), _jaw_grasps(), seed=3, **kw)
    c = validate.simulate(_box(), _jaw_grasps(), seed=4, **kw)
    np.testing.assert_array_equal(a.displacement, b.displacement)
    np.testing.assert_array_equal(a.rotation, b.rotation)
    np.testing.assert_array_equal(a.success, b.success)
    assert not np.array_equal(a.displacement, c.displacement)
    np.testing.assert_array_equal(a.success, hand_result.success)
    d = validate.simulate(_box(), _jaw_grasps(), hand=jaw, friction=0.5)
    np.testing.assert_array_equal(d.displacement, hand_result.displacement)


@pytest.mark.parametrize("edit, kwargs, match", [
    (lambda g: SimpleNamespace(points=g.qpos, normals=g.normals), {}, "wrist_pos"),
    (lambda g: g.__dict__.update(qpos=g.qpos[:, :1]) or g, {}, "qpos"),
    (lambda g: g.__dict__.update(wrist_quat=0 * g.wrist_quat) or g, {}, "non-zero"),
    (lambda g: g.__dict__.update(wrist_pos=np.full((3, 3), np.nan)) or g, {}, "finite"),
    (lambda g: g, dict(fingertip_radius=0.01), "fingertip_radius"),
    (lambda g: g, dict(mask=np.ones((3, 3), bool)), "mask"),
])
def test_hand_bad_input_raises(jaw, edit, kwargs, match):
    with pytest.raises(ValueError, match=match):
        validate.simulate(_box(), edit(_jaw_grasps()), hand=jaw, friction=0.5, **kwargs)


def test_hand_must_be_a_hand():
    points, normals, _ = _grasps()
    with pytest.raises(ValueError, match="gqjax.hands.Hand"):
        validate.simulate(_box(), (points, normals), hand=object(), friction=0.5)


def test_hand_wrist_pose_convention_matches_planner(tmp_path):
    """The simulated fingertips sit where the planner's kinematics put them.

    The planner (gqjax.hands.hand_forward) maps a site x of the hand's MJCF
    world to the object frame as R_w R0^T (x - p0) + t_w, with (p0, R0) the
    root body's pose at qpos0 and (t_w, R_w) the wrist pose. A root body
    placed off the origin and turned in its MJCF checks both frames.
    """
    import mujoco

    from gqjax.hands import builtin_xml, load_hand

    xml = builtin_xml("parallel_jaw").replace(
        '<body name="base">', '<body name="base" pos="0.3 -0.2 0.1" euler="0.4 0.2 -0.7">')
    path = tmp_path / "jaw_offset.xml"
    path.write_text(xml)
    hand = load_hand(str(path))
    assert np.linalg.norm(hand.root_pos) > 0.1
    model, settings = validate.build_hand_model(_box(), hand, friction=0.5)
    g = SimpleNamespace(qpos=np.array([[0.01, 0.03]]), wrist_pos=np.array([[0.02, -0.01, 0.05]]),
                        wrist_quat=np.array([[0.9, 0.1, -0.3, 0.2]]),
                        normals=np.array([[[0, -1.0, 0], [0, 1.0, 0]]]))
    q, pos, quat, normals, mask = validate._as_hand_grasps(g, hand, None)
    state, rot = validate._hand_initial_state(model, hand, settings, q, pos, quat, normals,
                                              mask, np.random.default_rng(0), 0.0)
    data = mujoco.MjData(model)
    data.qpos[:] = state["qpos"][0]
    mujoco.mj_kinematics(model, data)
    # Fingertips relative to the simulated object's frame.
    obj = model.body(validate.HAND_OBJECT).id
    world = np.stack([data.site_xpos[model.site(t).id] for t in hand.tip_names])
    sim_tips = (world - data.xpos[obj]) @ data.xmat[obj].reshape(3, 3)
    np.testing.assert_allclose(data.xmat[obj].reshape(3, 3), rot[0], atol=1e-12)

    hd = mujoco.MjData(hand.mj_model)
    hd.qpos[:] = g.qpos[0]
    mujoco.mj_kinematics(hand.mj_model, hd)
    Rw = np.zeros(9)
    mujoco.mju_quat2Mat(Rw, quat[0])
    x = hd.site_xpos[hand.tip_site_ids]
    planner_tips = ((x - hand.root_pos) @ hand.root_mat) @ Rw.reshape(3, 3).T + pos[0]
    np.testing.assert_allclose(sim_tips, planner_tips, atol=1e-12)


def test_hand_cylinder_covered_by_massless_spheres():
    """MJX has no cylinder-mesh collision: the three-finger palm (a cylinder)
    touches the object through spheres that add no mass."""
    from gqjax.hands import three_finger

    hand = three_finger()
    model, s = validate.build_hand_model(_box(), hand, friction=0.5)
    assert s["sphere_covered_geoms"] == ["palm"] and s["excluded_geoms"] == []
    assert {"f0_proximal", "f0_tip", "palm"} <= set(s["contact_geoms"])
    palm = model.geom("palm").id
    assert model.geom_contype[palm] == 0 and model.geom_conaffinity[palm] == 0
    cover = [g for g in range(model.ngeom) if model.geom(g).name.startswith("gqjax_palm_s")]
    assert len(cover) > 1
    assert all(model.geom_contype[g] == 2 and model.geom_conaffinity[g] == 1 for g in cover)
    assert all(model.geom_bodyid[g] == model.geom_bodyid[palm] for g in cover)
    nb = hand.mj_model.nbody
    np.testing.assert_allclose(model.body_mass[:nb], hand.mj_model.body_mass, rtol=1e-12)
    # every hand contact geom uses the simulation's friction, not the MJCF's 1.0
    hand_geoms = [g for g in range(model.ngeom) if model.geom_contype[g] == 2]
    np.testing.assert_allclose(model.geom_friction[hand_geoms, 0], 0.5)
    # joint gains follow kp = f L^2 / depth with critical damping
    np.testing.assert_allclose(s["kp"], s["squeeze_force"] * np.square(s["lever"])
                               / s["squeeze_depth"])
    assert np.all(np.asarray(s["lever"]) > 0.02)


def test_hand_from_xml_text_needs_a_file():
    from gqjax.hands import builtin_xml, load_hand

    hand = load_hand(builtin_xml("parallel_jaw"), name="my_jaw")
    with pytest.raises(ValueError, match="MJCF"):
        validate.build_hand_model(_box(), hand, friction=0.5)
