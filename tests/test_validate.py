"""Tests of gqjax.validate: MJX disturbance simulation of fingertip grasps.

All simulations share one batch shape (3 grasps x 3 contacts) and the same
model options, so the suite compiles the MJX program once.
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


def test_hand_mode_not_implemented():
    points, normals, _ = _grasps()
    with pytest.raises(NotImplementedError):
        validate.simulate(_box(), (points, normals), hand=object(), friction=0.5)
