"""Tests of gqjax.plan.hand_sampling: random hands closed to first contact (CPU).

One object (the built-in cylinder, as the demo's hand plan), one model and
one batch shape (8 samples), so the closing program compiles once.
"""

import numpy as np
import pytest
import trimesh

import gqjax
from gqjax import defaults, hands
from gqjax.plan import hand_planner as HP
from gqjax.plan import ClosedHandGrasps, sample_closed_hands
from gqjax.plan import hand_sampling as HS
from helpers import demo_hand_setup

N = 8


@pytest.fixture(scope="module")
def setup():
    pm, model, hand, grid = demo_hand_setup()
    r = sample_closed_hands(pm, hand, model, num_samples=N, key=0, sdf_grid=grid)
    return pm, model, hand, grid, r


def _distance(mesh, points):
    tri = np.asarray(mesh.triangles)
    out = []
    for p in np.asarray(points, np.float64).reshape(-1, 3):
        cp = trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), 0))
        out.append(np.min(np.linalg.norm(cp - p, axis=1)))
    return np.asarray(out)


def test_finger_structure_of_the_three_finger_hand():
    hand = hands.three_finger()
    jf, sf = HS.finger_structure(hand)
    # Joints f0_proximal, f0_distal, f1_..., f2_...: two per finger.
    names = list(hand.joint_names)
    for j, n in enumerate(names):
        assert jf[j] == int(n[1]), (n, jf)
    # Palm spheres are moved by no finger; every finger has spheres of its own.
    palm = hand.mj_model.body("base").id
    sb = np.asarray(hand.sphere_body)
    assert (sf[sb == palm] == -1).all() and (sb == palm).any()
    for f in range(3):
        assert (sf == f).any()


def test_shapes_and_joint_limits(setup):
    pm, _, hand, _, r = setup
    assert isinstance(r, ClosedHandGrasps)
    assert r.qpos.shape == (N, hand.mj_model.nq) and r.points.shape == (N, 3, 3)
    assert r.closure.shape == (N, 3) and r.retreat.shape == (N,)
    j = np.asarray(r.joints)
    assert (j >= hand.joint_lower - 1e-6).all() and (j <= hand.joint_upper + 1e-6).all()
    # Closing only moves the joints towards their closing (upper) limits.
    c = np.asarray(r.closure)
    assert ((c >= 0) & (c <= 1)).all()
    assert (np.asarray(r.limit_violation) <= defaults.LIMIT_TOL_REL).all()
    for name in ("points", "normals", "tips", "contact_gap", "penetration_depth"):
        assert np.isfinite(np.asarray(getattr(r, name))).all(), name


def test_closed_tips_touch_and_nothing_penetrates(setup):
    pm, _, hand, _, r = setup
    valid = np.asarray(r.valid)
    assert valid.sum() >= N // 2, valid
    size = pm.size
    # A valid sample's fingertips touch: the exact distance of each tip site
    # to the mesh is the tip radius, to within the touch tolerance; a finger
    # that closed stops just before first contact, so never inside by more
    # than rounding (one already touching when open may be inside, within
    # the tolerance).
    d = _distance(pm.mesh, np.asarray(r.tips)).reshape(-1, 3) - 0.009
    assert (np.abs(d[valid]) <= defaults.CONTACT_TOL_REL * size).all(), d[valid]
    closed = np.asarray(r.closure) > 0
    assert closed.any()
    assert (d[closed] >= -1e-5 * size).all(), d[closed]
    np.testing.assert_allclose(d, np.asarray(r.contact_gap), atol=1e-5 * size)
    # Contacts are the tips' projections, on the surface.
    assert _distance(pm.mesh, np.asarray(r.points)).max() < 1e-5 * size
    # Fingers that stopped at first contact after moving, with the open hand
    # backed out of contact, leave no sphere inside the object (SDF grid).
    pen = np.asarray(r.penetration_depth)
    moved = np.asarray(r.stopped).all(axis=1) & (np.asarray(r.closure) > 0).all(axis=1)
    assert moved.any()
    assert (pen[moved] <= 1e-4 * size).all(), pen[moved]
    assert (pen[valid] <= HP.penetration_tolerance(hand, size) * (1 + 1e-5)).all()


def test_force_closure_rows_are_force_closure_by_the_engine(setup):
    pm, model, _, _, r = setup
    fc = np.asarray(r.force_closure)
    assert (fc <= np.asarray(r.valid)).all()
    q = gqjax.ferrari_canny(np.asarray(r.points), np.asarray(r.normals), model)
    np.testing.assert_array_equal(np.asarray(q.force_closure) & np.asarray(r.valid), fc)
    np.testing.assert_allclose(np.asarray(q.value), np.asarray(r.quality.value), rtol=1e-5,
                               atol=1e-7)
    assert (np.asarray(r.quality.value)[fc] > 0).all()


def test_deterministic_for_a_key(setup):
    pm, model, hand, grid, r = setup
    again = sample_closed_hands(pm, hand, model, num_samples=N, key=0, sdf_grid=grid)
    for name in ("qpos", "wrist_pos", "points", "closure", "retreat", "valid"):
        np.testing.assert_array_equal(np.asarray(getattr(r, name)),
                                      np.asarray(getattr(again, name)), err_msg=name)
    other = sample_closed_hands(pm, hand, model, num_samples=N, key=1, sdf_grid=grid)
    assert not np.allclose(np.asarray(other.wrist_pos), np.asarray(r.wrist_pos))


def test_closing_a_closed_hand_again_changes_nothing(setup):
    pm, model, hand, grid, r = setup
    # From a result's own configuration (given as ``init``) the hand is
    # already out of contact (no retreat) and every finger already at first
    # contact (closure ~ 0), so the joints come back as they were.
    again = sample_closed_hands(pm, hand, model, num_samples=N, sdf_grid=grid,
                                init=(np.asarray(r.wrist_pos), np.asarray(r.wrist_quat),
                                      np.asarray(r.joints)))
    ok = np.asarray(r.valid) & np.asarray(r.stopped).all(axis=1)
    assert ok.any()
    assert (np.asarray(again.retreat)[ok] <= 1e-5 * pm.size).all()
    assert (np.asarray(again.closure)[ok] <= 1e-3).all()
    np.testing.assert_allclose(np.asarray(again.joints)[ok], np.asarray(r.joints)[ok], atol=1e-3)
    np.testing.assert_array_equal(np.asarray(again.valid)[ok], True)


def test_bad_input_is_rejected(setup):
    pm, model, hand, grid, _ = setup
    with pytest.raises(ValueError, match="hand must be"):
        sample_closed_hands(pm, "three_finger", model, num_samples=N)
    with pytest.raises(ValueError, match="num_samples"):
        sample_closed_hands(pm, hand, model, num_samples=0, sdf_grid=grid)
    with pytest.raises(ValueError, match="closing"):
        sample_closed_hands(pm, hand, model, num_samples=N, sdf_grid=grid, closing=[1, 1])
    with pytest.raises(ValueError, match="no joint closes"):
        sample_closed_hands(pm, hand, model, num_samples=N, sdf_grid=grid,
                            closing=np.zeros(hand.num_joints))
    with pytest.raises(ValueError, match="init must be"):
        sample_closed_hands(pm, hand, model, num_samples=N, sdf_grid=grid,
                            init=(np.zeros((N, 3)), np.zeros((N, 4)), np.zeros((N, 2))))
    J = np.tile(hand.initial_joints(), (N, 1))
    with pytest.raises(ValueError, match="finite"):
        sample_closed_hands(pm, hand, model, num_samples=N, sdf_grid=grid,
                            init=(np.full((N, 3), np.nan), np.tile([1.0, 0, 0, 0], (N, 1)), J))
    with pytest.raises(ValueError, match="coarse_steps"):
        sample_closed_hands(pm, hand, model, num_samples=N, sdf_grid=grid, coarse_steps=1)
    with pytest.raises(ValueError, match="model must be"):
        sample_closed_hands(pm, hand, "model", num_samples=N, sdf_grid=grid)
