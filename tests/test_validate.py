"""Tests of gqjax.sim.validate: the balanced squeeze, calibration grasps, MJX simulation.

Compiled programs, shared by every test below: the squeeze LP once (its
inputs are padded to 4 contacts and a batch of 8), and three MJX programs:
fingertips on the box (3 grasps x 3 contacts: every box simulation, whatever
its friction, squeeze mode or noise, reuses it), fingertips on a sphere (2
grasps x 4 contacts) and the parallel jaw on the box (3 grasps).

The calibration tests are textbook grasps whose outcome does not depend on
any grasp metric: an antipodal pinch of a box holds; the regular-tetrahedron
grasp of a sphere holds; three contacts on one hemisphere of a sphere fail;
a pinch whose contacts need more friction than the surface has fails (and
holds once the friction is raised above the need).
"""

from types import SimpleNamespace

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")
pytest.importorskip("mujoco.mjx")

from gqjax import defaults
from gqjax.sim import validate

EXTENTS = (0.1, 0.06, 0.06)
HX, HY, HZ = np.asarray(EXTENTS) / 2
SPHERE_RADIUS = 0.04


def _box():
    return trimesh.creation.box(extents=EXTENTS)


def _sphere():
    return trimesh.creation.icosphere(subdivisions=2, radius=SPHERE_RADIUS)


def _grasps():
    """(points, normals, mask) of three grasps on the box (inward normals)."""
    points = np.array([
        # antipodal through the centre of mass (third finger masked off)
        [[HX, 0, 0], [-HX, 0, 0], [0, 0, 0]],
        # every normal along -z: pushes the box away, cannot resist +z
        [[0.02, 0.02, HZ], [-0.02, 0.02, HZ], [0, -0.02, HZ]],
        # three fingers: two antipodal on +-y, one on +x
        [[-0.01, HY, 0], [-0.01, -HY, 0], [HX, 0, 0]],
    ])
    normals = np.array([
        [[-1, 0, 0], [1, 0, 0], [0, 0, 1]],
        [[0, 0, -1], [0, 0, -1], [0, 0, -1]],
        [[0, -1, 0], [0, 1, 0], [-1, 0, 0]],
    ], dtype=float)
    mask = np.array([[1, 1, 0], [1, 1, 1], [1, 1, 1]], dtype=bool)
    return points, normals, mask


def _pinches():
    """Two-finger pinches across x: straight, and tilted so that the line
    between the contacts leaves the normals at tan(a) = 0.5 and 0.1 -- the
    friction each needs to be in equilibrium (third finger masked off)."""
    points = np.array([[[HX, 0, 0], [-HX, 0, 0], [0, 0, 0]],
                       [[HX, 0, 0.025], [-HX, 0, -0.025], [0, 0, 0]],
                       [[HX, 0, 0.005], [-HX, 0, -0.005], [0, 0, 0]]])
    normals = np.array([[[-1, 0, 0], [1, 0, 0], [0, 0, 1]]] * 3, dtype=float)
    mask = np.array([[1, 1, 0]] * 3, dtype=bool)
    return points, normals, mask


def _sphere_grasps():
    """(points, normals, mask): the regular tetrahedron, and three contacts at
    45 degrees latitude on the upper hemisphere (fourth masked off)."""
    tet = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) / np.sqrt(3)
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    hemi = np.array([[s * np.cos(a), s * np.sin(a), c] for a in (0, 2 * np.pi / 3, 4 * np.pi / 3)]
                    + [[0, 0, 1]])
    points = SPHERE_RADIUS * np.stack([tet, hemi])
    return points, -points / SPHERE_RADIUS, np.array([[1, 1, 1, 1], [1, 1, 1, 0]], bool)


@pytest.fixture(scope="module")
def result():
    points, normals, mask = _grasps()
    return validate.simulate(_box(), (points, normals), friction=0.5, mask=mask)


@pytest.fixture(scope="module")
def sphere_result():
    points, normals, mask = _sphere_grasps()
    return validate.simulate(_sphere(), (points, normals), friction=0.5, mask=mask)


def _in_mjx_pyramid(forces, normals, mu, tol=1e-9):
    """|f.t1| + |f.t2| <= mu f.n in MJX's contact frame (math.make_frame)."""
    e = np.asarray(validate.cone_edges(normals, 1.0, "mujoco"))   # n + t1, n - t1, n + t2, ...
    t1, t2 = e[..., 0, :] - normals, e[..., 2, :] - normals
    fn = np.einsum("...d,...d", forces, normals)
    ft = np.abs(np.einsum("...d,...d", forces, t1)) + np.abs(np.einsum("...d,...d", forces, t2))
    return np.all(ft <= mu * fn + tol) and np.all(fn >= -tol)


# --- the balanced squeeze LP --------------------------------------------------

def test_cone_edges_are_mjx_contact_frame():
    import jax
    from mujoco.mjx._src import math as mjx_math

    rng = np.random.default_rng(0)
    n = rng.normal(size=(16, 3))
    n[:4] = [[1, 0, 0], [0, 1, 0], [0, 0, -1], [0, -0.6, 0.8]]    # both branches of the rule
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    e = np.asarray(validate.cone_edges(n, 0.3, "mujoco"))
    frame = np.asarray(jax.vmap(mjx_math.make_frame)(n))
    want = np.stack([n + 0.3 * frame[:, 1], n - 0.3 * frame[:, 1],
                     n + 0.3 * frame[:, 2], n - 0.3 * frame[:, 2]], axis=1)
    np.testing.assert_allclose(e, want, atol=1e-12)
    k8 = np.asarray(validate.cone_edges(n, 0.3, 8))
    np.testing.assert_allclose(np.linalg.norm(k8 - n[:, None], axis=-1), 0.3, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nkd,nd->nk", k8, n), 1.0, atol=1e-12)


def _scipy_squeeze_lp(points, normals, mask, mu, center, ts, cone="mujoco"):
    """The same LP, built independently and solved by scipy's HiGHS: optimum
    of -t + penalty * |net wrench|_1 and the least net wrench alone."""
    from scipy.optimize import linprog

    e = np.asarray(validate.cone_edges(normals, mu, cone))           # (m, k, 3)
    cols = [np.concatenate([e[i, j], ts * np.cross(points[i] - center, e[i, j])])
            for i in range(len(points)) if mask[i] for j in range(e.shape[1])]
    W = np.array(cols).T                                               # (6, K)
    K = W.shape[1]
    # variables: lambda (K), t, s+ (6), s- (6); lambda_j >= t / K
    A_eq = np.block([[W, np.zeros((6, 1)), np.eye(6), -np.eye(6)],
                     [np.ones((1, K)), np.zeros((1, 13))]])
    b_eq = np.r_[np.zeros(6), 1.0]
    A_ub = np.hstack([-np.eye(K), np.full((K, 1), 1.0 / K), np.zeros((K, 12))])
    c = np.r_[np.zeros(K), -1.0, np.full(12, defaults.VALIDATE_LP_PENALTY)]
    full = linprog(c, A_ub=A_ub, b_ub=np.zeros(K), A_eq=A_eq, b_eq=b_eq,
                   bounds=[(0, None)] * K + [(0, 1)] + [(0, None)] * 12, method="highs")
    least = linprog(np.r_[np.zeros(K + 1), np.ones(12)], A_eq=A_eq, b_eq=b_eq,
                    bounds=[(0, None)] * (K + 13), method="highs")
    return full.fun, least.fun


def _scipy_finger_lp(points, normals, mask, mu, center, ts, cone=8):
    """The "finger" objective's LP for a balanced grasp, built independently
    (HiGHS): max t s.t. zero net wrench, every edge weight >= t / k, every
    finger's normal force <= 1. Returns t."""
    from scipy.optimize import linprog

    e = np.asarray(validate.cone_edges(normals, mu, cone))[mask]    # (m', k, 3)
    m, k = e.shape[:2]
    p = points[mask]
    W = np.array([np.r_[e[i, j], ts * np.cross(p[i] - center, e[i, j])]
                  for i in range(m) for j in range(k)]).T
    fingers = np.kron(np.eye(m), np.ones((1, k)))                 # normal force of each finger
    A_ub = np.block([[fingers, np.zeros((m, 1))], [-np.eye(m * k), np.full((m * k, 1), 1 / k)]])
    b_ub = np.r_[np.ones(m), np.zeros(m * k)]
    res = linprog(np.r_[np.zeros(m * k), -1.0], A_ub=A_ub, b_ub=b_ub,
                  A_eq=np.hstack([W, np.zeros((6, 1))]), b_eq=np.zeros(6),
                  bounds=[(0, None)] * (m * k + 1), method="highs")
    return -res.fun


def _squeeze_lp_grasps():
    """8 sphere grasps (4 contacts, 3 of them with 3) with tilted normals:
    some with a balanced squeeze, some without."""
    rng = np.random.default_rng(5)
    n_grasps, m = 8, 4
    p = rng.normal(size=(n_grasps, m, 3))
    p *= 0.05 / np.linalg.norm(p, axis=-1, keepdims=True)
    nrm = -p / 0.05 + 0.4 * rng.normal(size=p.shape)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    mask = np.ones((n_grasps, m), bool)
    mask[:3, 3] = False
    return p, nrm, mask, 0.6, np.array([0.001, -0.002, 0.0]), 1 / 0.05


@pytest.mark.parametrize("cone", ["mujoco", 8])
def test_balanced_squeeze_finger_objective_matches_scipy_highs(cone):
    """The default objective: on balanced grasps the LP's t is HiGHS's
    optimum; on the others the net wrench is the least one (the "edge"
    LP's, same cones: total >= 1 with fingers <= 1 is the same ratio)."""
    p, nrm, mask, mu, center, ts = _squeeze_lp_grasps()
    n_grasps = len(p)
    assert defaults.VALIDATE_SQUEEZE_OBJECTIVE == "finger"
    sq = validate.balanced_squeeze(p, nrm, mu, mask=mask, center=center, torque_scale=ts,
                                   cone=cone)
    kinds = set()
    for g in range(n_grasps):
        _, least = _scipy_squeeze_lp(p[g], nrm[g], mask[g], mu, center, ts, cone)
        assert sq.balanced[g] == (least < 1e-9), g
        kinds.add(bool(sq.balanced[g]))
        if sq.balanced[g]:
            want = _scipy_finger_lp(p[g], nrm[g], mask[g], mu, center, ts, cone)
            np.testing.assert_allclose(sq.margin[g], want, rtol=1e-6, atol=1e-7)
        else:
            assert least - 1e-9 <= sq.residual[g] <= least + 10 / defaults.VALIDATE_LP_PENALTY
    assert kinds == {True, False}
    fn = np.einsum("nmd,nmd->nm", sq.forces, nrm)
    np.testing.assert_allclose(fn.max(axis=1), 1.0, atol=1e-12)
    assert np.all(sq.forces[~mask] == 0)
    b = sq.balanced
    np.testing.assert_allclose(sq.forces[b].sum(axis=1), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.cross(p[b], sq.forces[b]).sum(axis=1), 0.0, atol=1e-7)
    # Every active finger presses with at least t (the margin) where balanced.
    assert np.all(np.where(mask[b], fn[b], 1.0) >= sq.margin[b, None] - 1e-7)


@pytest.mark.parametrize("cone", ["mujoco", 8])
def test_balanced_squeeze_matches_scipy_highs(cone):
    p, nrm, mask, mu, center, ts = _squeeze_lp_grasps()
    n_grasps = len(p)
    sq = validate.balanced_squeeze(p, nrm, mu, mask=mask, center=center, torque_scale=ts,
                                   cone=cone, objective="edge")
    kinds = set()
    for g in range(n_grasps):
        want, least = _scipy_squeeze_lp(p[g], nrm[g], mask[g], mu, center, ts, cone)
        got = -sq.margin[g] + defaults.VALIDATE_LP_PENALTY * sq.residual[g]
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
        assert sq.balanced[g] == (least < 1e-9), g
        kinds.add(bool(sq.balanced[g]))
    assert kinds == {True, False}        # both outcomes covered
    # Forces: in the LP's cone (MJX's pyramid; the Coulomb cone the 8 edges
    # are inscribed in), strongest normal component 1, masked zero, and in
    # equilibrium where balanced.
    fn = np.einsum("nmd,nmd->nm", sq.forces, nrm)
    if cone == "mujoco":
        assert _in_mjx_pyramid(sq.forces, nrm, mu)
    else:
        ft = np.linalg.norm(sq.forces - fn[..., None] * nrm, axis=-1)
        assert np.all(ft <= mu * fn + 1e-9)
    np.testing.assert_allclose(fn.max(axis=1), 1.0, atol=1e-12)
    assert np.all(sq.forces[~mask] == 0)
    b = sq.balanced
    np.testing.assert_allclose(sq.forces[b].sum(axis=1), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.cross(p[b], sq.forces[b]).sum(axis=1), 0.0, atol=1e-7)


def test_balanced_squeeze_of_textbook_grasps():
    """Antipodal pinch: F along each normal; tetrahedron: all four equal;
    one hemisphere: no balanced squeeze; tilted pinch: forces along the line
    between the contacts once the friction exceeds its need (0.5)."""
    bp, bn, bm = _pinches()
    sp, sn, sm = _sphere_grasps()
    p = np.concatenate([bp[:2, :2], np.zeros((2, 2, 3))], 1)      # pad the pinches to 4
    n = np.concatenate([bn[:2, :2], np.tile([0, 0, 1.0], (2, 2, 1))], 1)
    m = np.concatenate([bm[:2, :2], np.zeros((2, 2), bool)], 1)
    p, n, m = np.concatenate([p, sp]), np.concatenate([n, sn]), np.concatenate([m, sm])
    sq = validate.balanced_squeeze(p, n, 0.6, mask=m)
    np.testing.assert_array_equal(sq.balanced, [True, True, True, False])
    np.testing.assert_allclose(sq.forces[0, :2], n[0, :2], atol=1e-9)
    np.testing.assert_allclose(sq.margin[[0, 2]], 1.0, atol=1e-6)
    np.testing.assert_allclose(sq.forces[2], n[2], atol=1e-6)
    chord = p[1, 1] - p[1, 0]
    np.testing.assert_allclose(np.cross(sq.forces[1, 1], chord), 0.0, atol=1e-9)
    assert 0 < sq.margin[1] < 0.5
    assert sq.residual[3] > 0.1
    low = validate.balanced_squeeze(p, n, 0.4, mask=m)
    np.testing.assert_array_equal(low.balanced, [True, False, True, False])


def test_finger_objective_loads_every_finger():
    """Four fingers on the box's +-y faces (two opposing pairs, offset): the
    "edge" objective (least edge weight per unit TOTAL force) leaves one
    finger at 0.10 of the strongest; the default "finger" objective (least
    share per unit of the STRONGEST finger, the force limit the squeeze is
    scaled to) presses every finger with at least t = 0.163 (HiGHS's
    optimum, scipy above) along its normal plus a force inside its cone, in
    equilibrium, with the same 8-edge cones."""
    p = np.array([[[0.001, -HY, 0.023], [-0.011, HY, -0.008], [-0.019, HY, -0.013],
                   [-0.046, -HY, 0.0]]])
    n = np.array([[[0, 1.0, 0], [0, -1.0, 0], [0, -1.0, 0], [0, 1.0, 0]]])
    mu, ts = 0.5, 1 / 0.066
    edge = validate.balanced_squeeze(p, n, mu, torque_scale=ts, objective="edge")
    sq = validate.balanced_squeeze(p, n, mu, torque_scale=ts)
    assert edge.balanced[0] and sq.balanced[0]
    fe = np.einsum("md,md->m", edge.forces[0], n[0])
    ff = np.einsum("md,md->m", sq.forces[0], n[0])
    assert fe.min() < 0.11                                   # nearly unloaded
    t = sq.margin[0]
    want = _scipy_finger_lp(p[0], n[0], np.ones(4, bool), mu, np.zeros(3), ts)
    np.testing.assert_allclose(t, want, rtol=1e-6)
    assert t > 1.5 * fe.min()
    np.testing.assert_allclose(ff.max(), 1.0, atol=1e-12)
    assert np.all(ff >= t - 1e-9)
    # f_i - t n_i lies in its cone (friction margin), net wrench zero.
    rest = sq.forces[0] - t * n[0]
    rn = np.einsum("md,md->m", rest, n[0])
    assert np.all(np.linalg.norm(rest - rn[:, None] * n[0], axis=-1) <= mu * rn + 1e-9)
    np.testing.assert_allclose(sq.forces[0].sum(0), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.cross(p[0], sq.forces[0]).sum(0), 0.0, atol=1e-10)
    # The edge solution's own share per unit of its strongest finger is lower.
    k = edge.weights.shape[-1]
    assert edge.weights[0].min() * k / (edge.weights[0].sum(1).max()) < t - 0.05


def test_balanced_squeeze_uses_the_simulated_coulomb_cone(result):
    """A pinch across x whose chord leaves the normals at tan(a) = 0.42 along
    the (y + z) diagonal needs friction 0.42: inside the simulated Coulomb
    cone of mu 0.5, outside MJX's 4-edge pyramid there (0.5 / sqrt(2) =
    0.354). The simulation's squeeze finds its equilibrium (forces along the
    chord), as it does for every force-closure grasp of the Coulomb cone."""
    a = 0.42 * HX / np.sqrt(2)
    p = np.array([[[HX, a, a], [-HX, -a, -a], [0, 0, 0], [0, 0, 0]]])
    n = np.array([[[-1.0, 0, 0], [1.0, 0, 0], [0, 0, 1.0], [0, 0, 1.0]]])
    m = np.array([[1, 1, 0, 0]], bool)
    s = result.settings
    assert s["cone"] == "elliptic" and s["lp_cone"] == defaults.VALIDATE_LP_CONE
    sq = validate.balanced_squeeze(p, n, 0.5, mask=m)
    assert sq.balanced[0] and sq.margin[0] > 0
    chord = p[0, 1] - p[0, 0]
    np.testing.assert_allclose(np.cross(sq.forces[0, 1], chord), 0.0, atol=1e-9)
    # MJX's pyramid has no equilibrium for it: the LP it would need.
    assert not validate.balanced_squeeze(p, n, 0.5, mask=m, cone="mujoco").balanced[0]


# --- calibration: the simulator set-up --------------------------------------

def test_calibration_antipodal_pinch_of_box_succeeds(result):
    assert result.success[0] and result.balanced[0]
    assert np.all(result.held[0])
    # Held within the compliance of the fingers: well under the threshold.
    assert np.max(result.displacement[0]) < 0.1 * result.settings["max_displacement"]
    assert np.max(result.rotation[0]) < 0.1 * result.settings["max_rotation"]
    assert result.squeeze_displacement[0] < 1e-4
    f = result.settings["squeeze_force"]
    np.testing.assert_allclose(result.squeeze_forces[0, :2], f * _grasps()[1][0, :2], atol=1e-6)


def test_calibration_tetrahedron_grasp_of_sphere_succeeds(sphere_result):
    r = sphere_result
    assert r.success[0] and r.balanced[0] and np.all(r.held[0])
    assert np.max(r.displacement[0]) < 0.1 * r.settings["max_displacement"]
    assert np.max(r.rotation[0]) < 0.1 * r.settings["max_rotation"]


def test_calibration_one_hemisphere_grasp_fails(sphere_result):
    r = sphere_result
    assert not r.success[1] and not r.balanced[1]
    # Every finger pushes down: the squeeze itself drives the sphere away
    # (millimetres in 0.2 s; the tetrahedron's moves it by microns).
    assert r.squeeze_displacement[1] > 0.1 * r.settings["max_displacement"]
    assert r.squeeze_displacement[1] > 100 * r.squeeze_displacement[0]
    # A load along -z (away from all fingers) carries it off.
    assert r.displacement[1, 5] > 10 * r.settings["max_displacement"]


def test_calibration_below_needed_friction_fails():
    points, normals, mask = _pinches()
    low = validate.simulate(_box(), (points, normals), friction=0.4, mask=mask)
    # mu 0.4: the straight pinch and the one needing 0.1 hold; the one
    # needing 0.5 has no balanced squeeze and slips.
    np.testing.assert_array_equal(low.balanced, [True, False, True])
    np.testing.assert_array_equal(low.success, [True, False, True])
    assert np.max(low.rotation[1]) > low.settings["max_rotation"]
    # Raised well above its need (0.75: friction to spare for a 1 m g load
    # along the faces on top of the 0.5 F the squeeze uses), it holds.
    high = validate.simulate(_box(), (points, normals), friction=0.75, mask=mask)
    assert high.balanced[1] and high.success[1]


def _sticking_response(points, forces, kp, load):
    """Contact forces of fingertip springs (stiffness kp, isotropic) that
    stick to a rigid object loaded by the wrench ``load`` (6,) at the origin:
    the object moves by the twist u of K u = load, each finger's force
    changes by -kp (du + dtheta x p_i)."""
    def skew(v):
        return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])

    g = [np.hstack([np.eye(3), -skew(p)]) for p in points]
    u = np.linalg.solve(kp * sum(x.T @ x for x in g), load)
    return np.array([f - kp * x @ u for f, x in zip(forces, g)])


def test_calibration_friction_is_coulomb_in_every_direction():
    """Friction mu means Coulomb's cone |f_t| <= mu f_n, whatever the
    tangential direction. Two fingers on the +x face and one on -x: under a
    +z load of 1 m g the fingers' compliant (sticking) response to the
    balanced squeeze asks finger 1 for |f_t| / f_n = 0.42, inside the cone of
    mu 0.5, along a direction 30 degrees off MuJoCo's contact-frame axis,
    where its pyramidal cone (|f_t1| + |f_t2| <= mu f_n) only has
    0.5 / (cos 30 + sin 30) = 0.37: the pyramid let that finger slide and
    turn the box by 39 degrees (13.6 mm and 62 degrees with MJX's pyramid in
    the squeeze LP; CPU MuJoCo), the Coulomb cone holds it (0.6 mm,
    1.3 degrees)."""
    points = np.array([[0.05, -0.019, -0.009], [0.05, -0.013, 0.019], [-0.05, 0.003, -0.003]])
    normals = np.array([[-1.0, 0, 0], [-1.0, 0, 0], [1.0, 0, 0]])
    r = validate.simulate(_box(), (np.stack([points] * 3), np.stack([normals] * 3)),
                          friction=0.5)
    s = r.settings
    assert s["cone"] == "elliptic"
    # The premise, from the squeeze the simulation applied.
    f = _sticking_response(points, r.squeeze_forces[0], s["kp"],
                           np.r_[0.0, 0.0, s["weight"], 0.0, 0.0, 0.0])
    fn = np.einsum("md,md->m", f, normals)
    ft = f - fn[:, None] * normals
    e = np.asarray(validate.cone_edges(normals, 1.0, "mujoco"))
    t1, t2 = e[:, 0] - normals, e[:, 2] - normals
    coulomb = np.linalg.norm(ft, axis=1) / fn
    pyramid = (np.abs(np.einsum("md,md->m", ft, t1)) + np.abs(np.einsum("md,md->m", ft, t2))) / fn
    assert np.all(coulomb < 0.9 * 0.5) and pyramid[1] > 1.1 * 0.5
    assert np.all(r.success)
    assert np.max(r.displacement[:, 4]) < 0.2 * s["max_displacement"]
    assert np.max(r.rotation[:, 4]) < 0.5 * s["max_rotation"]


# --- the rest of the fingertip mode -----------------------------------------

def test_half_space_grasp_fails(result):
    assert not result.success[1] and not result.balanced[1]
    # Its own squeeze pushes the box away along -z (millimetres in 0.2 s).
    assert result.squeeze_displacement[1] > 0.1 * result.settings["max_displacement"]
    assert result.squeeze_displacement[1] > 100 * result.squeeze_displacement[0]
    # Pushed by a load along -z it is lost; only a +z load pushes it back onto
    # the fingers.
    assert result.displacement[1, 5] > 10 * result.settings["max_displacement"]
    assert np.sum(~result.held[1]) >= 5


def test_equal_squeeze_option(result):
    points, normals, mask = _grasps()
    eq = validate.simulate(_box(), (points, normals), friction=0.5, mask=mask,
                           squeeze_mode="equal")
    assert eq.settings["squeeze_mode"] == "equal"
    f = eq.settings["squeeze_force"]
    np.testing.assert_allclose(eq.squeeze_forces, f * normals * mask[..., None])
    # The 3-finger grasp's equal squeeze leaves F along -x unbalanced (the
    # balanced one presses the +x finger less): it shifts the box further.
    np.testing.assert_array_equal(eq.balanced, [True, False, False])
    assert result.balanced[2] and eq.squeeze_residual[2] > 0.1 > result.squeeze_residual[2]
    assert eq.squeeze_displacement[2] > 3 * result.squeeze_displacement[2]
    # The antipodal pinch's balanced squeeze is the equal one: same run.
    np.testing.assert_allclose(eq.displacement[0], result.displacement[0], atol=1e-9)


def test_result_shapes_settings_and_protocol(result):
    assert result.success.shape == (3,)
    assert result.displacement.shape == (3, 6) and result.rotation.shape == (3, 6)
    assert result.squeeze_forces.shape == (3, 3, 3) and result.balanced.shape == (3,)
    assert np.all(np.isfinite(result.displacement))
    s = result.settings
    assert s["friction"] == 0.5 and s["num_contacts"] == 3 and s["hull_vertices"] == 8
    assert s["squeeze_mode"] == "balanced" and s["lp_cone"] == 8
    assert s["squeeze_objective"] == "finger"
    np.testing.assert_allclose(s["mass"], np.prod(EXTENTS) * validate.DENSITY)
    np.testing.assert_allclose(s["disturbance_force"], s["mass"] * validate.GRAVITY)
    np.testing.assert_allclose(s["squeeze_force"], s["kp"] * s["squeeze_depth"])
    assert s["margin"] == 0.0 and s["gap"] == 0.0 and s["condim"] == 3
    lines = validate.protocol_lines(s)
    text = "\n".join(lines)
    for needle in ("3 x m g", "1 x m g", "100 steps of 2 ms", "150 steps", "< 10 mm",
                   "< 10 deg", "elliptic", "condim 3", "solref 0.004 1",
                   "solimp 0.99 0.999 0.0005 0.5 2", "margin 0", "balanced",
                   "every finger's least normal force"):
        assert needle in text, needle


def test_chunks_progress_and_determinism(result):
    """Two chunks of the fixture's shape (given as an object with .points and
    .normals) give the fixture's numbers bit for bit; noise is seeded."""
    points, normals, mask = _grasps()
    box = _box()
    calls = []
    two = validate.simulate(box, SimpleNamespace(points=np.concatenate([points, points]),
                                                 normals=np.concatenate([normals, normals])),
                            friction=0.5, mask=np.concatenate([mask, mask]), batch_size=3,
                            progress=lambda done, total: calls.append((done, total)))
    assert calls == [(3, 6), (6, 6)]
    for half in (two.displacement[:3], two.displacement[3:]):
        np.testing.assert_array_equal(half, result.displacement)
    kw = dict(friction=0.5, mask=mask, position_noise=1e-3)
    a = validate.simulate(box, (points, normals), seed=3, **kw)
    c = validate.simulate(box, (points, normals), seed=4, **kw)
    assert not np.array_equal(a.displacement, c.displacement)
    assert not np.array_equal(a.displacement, result.displacement)
    # (With 1 mm of noise the pinch's axis misses the centre of mass and the
    # loads spin the box about it: point contacts resist no torque there.)
    # The squeeze forces are the nominal grasp's, whatever the noise.
    np.testing.assert_array_equal(a.squeeze_forces, result.squeeze_forces)


@pytest.mark.parametrize("kwargs, match", [
    (dict(grasps=np.zeros((2, 3, 3))), "points, normals"),
    (dict(grasps=(np.zeros((2, 3, 3)), np.zeros((2, 2, 3)))), "shape"),
    (dict(grasps=(np.zeros((2, 3, 3)), np.zeros((2, 3, 3)))), "non-zero normal"),
    (dict(grasps=(np.full((1, 2, 3), np.nan), np.ones((1, 2, 3)))), "finite"),
    (dict(friction=0.0), "friction"),
    (dict(friction=-1.0), "friction"),
    (dict(disturbance=0.0), "disturbance"),
    (dict(squeeze_objective="sum"), "squeeze_objective"),
    (dict(mask=np.ones((2, 2), bool)), "mask"),
    (dict(squeeze_steps=0), "squeeze_steps"),
    (dict(condim=5), "condim"),
    (dict(cone="round"), "cone"),
    (dict(squeeze_mode="firm"), "squeeze_mode"),
    (dict(batch_size=0), "batch_size"),
])
def test_bad_input_raises(kwargs, match):
    points, normals, _ = _grasps()
    args = dict(grasps=(points, normals), friction=0.5)
    args.update(kwargs)
    grasps = args.pop("grasps")
    with pytest.raises(ValueError, match=match):
        validate.simulate(_box(), grasps, **args)


def test_balanced_squeeze_bad_objective():
    with pytest.raises(ValueError, match="objective"):
        validate.balanced_squeeze(np.zeros((1, 2, 3)), np.ones((1, 2, 3)), 0.5, objective="sum")


def test_balanced_squeeze_bad_cone():
    with pytest.raises(ValueError, match="cone"):
        validate.balanced_squeeze(np.zeros((1, 2, 3)), np.ones((1, 2, 3)), 0.5, cone=2)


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
    # y-z): loads along x act alike on both, up to the contact solver (the
    # pads touch the box at several points each; measured 1.3 vs 2.0 mm).
    np.testing.assert_allclose(r.displacement[2, [0, 1]], r.displacement[0, [0, 1]], atol=1e-3)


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
    state, rot, squeeze = validate._hand_initial_state(model, jaw, settings, q, pos, quat,
                                                       normals, mask,
                                                       np.random.default_rng(0), 0.0)
    # Antipodal pads: the balanced squeeze presses each along its normal with
    # F, so tau = F sum_i J_i^T n_i and both slides close by F / kp = depth.
    np.testing.assert_allclose(squeeze.forces, normals, atol=1e-9)
    assert np.all(squeeze.balanced)
    np.testing.assert_allclose(state["ctrl"], g.qpos + settings["squeeze_depth"], atol=1e-12)
    assert state["qpos"].shape == (3, 2 + 7)
    np.testing.assert_array_equal(state["qpos"][:, :2], g.qpos)
    # The hand frame is the MJCF world here, so the object sits at the
    # inverse wrist pose: -t_w, and for grasp 2 turned -90 degrees about x.
    np.testing.assert_allclose(state["qpos"][:2, 2:5], -g.wrist_pos[:2], atol=1e-12)
    np.testing.assert_allclose(rot[2], [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-12)
    np.testing.assert_allclose(state["qpos"][2, 2:5], rot[2] @ -g.wrist_pos[2], atol=1e-12)


def test_hand_noise_is_seeded(jaw):
    """Position noise moves the object by a seeded draw (host side; the MJX
    program's determinism and noisy runs are the fingertip tests')."""
    model, settings = validate.build_hand_model(_box(), jaw, friction=0.5)
    q, pos, quat, normals, mask = validate._as_hand_grasps(_jaw_grasps(), jaw, None)

    def state(seed):
        return validate._hand_initial_state(model, jaw, settings, q, pos, quat, normals, mask,
                                            np.random.default_rng(seed), 1e-3)[0]

    np.testing.assert_array_equal(state(3)["qpos"], state(3)["qpos"])
    assert not np.array_equal(state(3)["qpos"], state(4)["qpos"])
    np.testing.assert_array_equal(state(3)["ctrl"], state(4)["ctrl"])      # the plan's
    # The noise is a rigid shift of the object: 1 mm scale, within the pads'
    # reach (the simulation of noisy fingertip grasps is tested above).
    shift = state(3)["qpos"] - state(0)["qpos"]
    assert 0 < np.max(np.abs(shift)) < 5e-3 and np.all(shift[:, :2] == 0)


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
    state, rot, _ = validate._hand_initial_state(model, hand, settings, q, pos, quat, normals,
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


def _three_finger_sphere_grasp(hand):
    """The three-finger hand's symmetric grasp of the sphere: every distal
    joint at 0.8 rad, the proximal ones opened to -0.570 rad, which puts the
    three fingertip centres on a circle of radius SPHERE_RADIUS + 9 mm (tip
    radius) around the palm axis, 76.2 mm above the palm; the sphere sits
    there, touched at its equator 120 degrees apart, normals radial (in the
    fingers' planes), HandPlanResult-like."""
    import mujoco

    q = np.array([-0.569968635974227, 0.8] * 3)
    data = mujoco.MjData(hand.mj_model)
    data.qpos[:] = q
    mujoco.mj_kinematics(hand.mj_model, data)
    tips = np.stack([data.site_xpos[hand.mj_model.site(t).id] for t in hand.tip_names])
    centre = np.array([0.0, 0.0, tips[0, 2]])
    radial = (tips - centre) / np.linalg.norm(tips - centre, axis=1, keepdims=True)
    return SimpleNamespace(qpos=q[None], wrist_pos=-centre[None],
                           wrist_quat=np.array([[1.0, 0, 0, 0]]), normals=-radial[None],
                           points=SPHERE_RADIUS * radial[None])


def test_hand_three_finger_sphere_grasp_holds():
    """Calibration of the hand mode: three fingertips pressing a sphere at its
    equator, 120 degrees apart, radially (the balanced squeeze is F along
    every normal) hold it. The fingers' distal links weigh grams: without
    the joint inertia that lets the 2 ms step resolve them their tips
    chattered on the sphere (joint speeds 13 rad/s after 0.4 s against a
    fixed sphere, tips up to 2 mm deep, CPU MuJoCo) and the squeeze alone
    threw it 0.1 m."""
    from gqjax.hands import three_finger

    hand = three_finger()
    r = validate.simulate(_sphere(), _three_finger_sphere_grasp(hand), hand=hand, friction=0.5)
    s = r.settings
    assert r.balanced[0]
    np.testing.assert_allclose(np.linalg.norm(r.squeeze_forces[0], axis=1),
                               s["squeeze_force"], rtol=1e-6)
    assert r.squeeze_displacement[0] < 0.05 * s["max_displacement"]
    assert r.success[0] and np.all(r.held[0])
    assert np.max(r.displacement[0]) < 0.2 * s["max_displacement"]
    assert np.max(r.rotation[0]) < 0.2 * s["max_rotation"]


def _three_finger_box_grasp():
    """Seed 4 of the valid three-finger box grasps of bench_validate (plan_hand,
    64 seeds x 50 steps, key 0): fingers 0 and 2 on the -z and +z faces,
    finger 1 on +x."""
    return SimpleNamespace(
        qpos=np.array([[-0.3836844861507416, 0.4388754367828369, -0.29101014137268066,
                        0.35162460803985596, -0.3456883132457733, 0.42131033539772034]]),
        wrist_pos=np.array([[0.029323164373636246, -0.08309589326381683, -0.00269370642490685]]),
        wrist_quat=np.array([[-0.39306679368019104, 0.29014530777931213, 0.6310694217681885,
                              0.6025493144989014]]),
        points=np.array([[[-0.007036812137812376, -0.007740661967545748, 0.029999999329447746],
                          [0.05000000074505806, 0.00491995457559824, 0.001829582150094211],
                          [-0.003322422504425049, -0.003755161538720131, -0.030000001192092896]]]),
        normals=np.array([[[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]]))


def _finger_plane_angles(model, hand, settings, state, rot):
    """Angle (degrees) between each contact normal and the plane its finger's
    two hinges move the fingertip in, at the planned configuration."""
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:] = state["qpos"][0]
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    dofs = [model.jnt_dofadr[model.joint(j).id] for j in settings["joints"]]
    jacp = np.zeros((3, model.nv))
    out = []
    for i, tip in enumerate(hand.tip_names):
        mujoco.mj_jacSite(model, data, jacp, None, model.site(tip).id)
        axis = np.linalg.svd(jacp[:, dofs])[0][:, 2]          # normal of the finger's plane
        n = rot[0] @ _three_finger_box_grasp().normals[0, i]
        out.append(np.degrees(np.arcsin(abs(axis @ n))))
    return np.array(out)


def _planned_box_squeeze():
    """The planned three-finger box grasp's hand model and initial squeezed
    state: ``(hand, grasp, model, settings, q, normals, state, rot, squeeze)``."""
    from gqjax.hands import three_finger

    hand = three_finger()
    g = _three_finger_box_grasp()
    model, settings = validate.build_hand_model(_box(), hand, friction=0.5)
    q, pos, quat, normals, mask = validate._as_hand_grasps(g, hand, None)
    state, rot, squeeze = validate._hand_initial_state(model, hand, settings, q, pos, quat,
                                                       normals, mask, np.random.default_rng(0),
                                                       0.0, points=g.points)
    return hand, g, model, settings, q, normals, state, rot, squeeze


def test_hand_squeeze_uses_the_whole_friction_cones():
    """A two-hinge finger pushes its tip only in its plane, but its links
    (the base fixed) carry any force out of that plane. In this planned grasp
    fingers 0 and 2 meet their faces 32 and 28 degrees out of their planes,
    beyond atan(0.5) = 26.6: no in-plane force lies in those friction cones,
    so a squeeze kept to the joints' directions had no equilibrium (and was
    applied outside the cones), yet the grasp holds through the squeeze and
    all six loads. The squeeze LP works on the whole cones; tau = sum J_i^T
    f_i pushes the in-plane part and the links supply the rest."""
    hand, g, model, settings, q, normals, state, rot, squeeze = _planned_box_squeeze()
    angles = _finger_plane_angles(model, hand, settings, state, rot)
    assert angles[0] > 30 and angles[2] > 27 and angles[1] < 5
    assert squeeze.balanced[0]
    f = squeeze.forces[0]
    fn = np.einsum("md,md->m", f, normals[0])
    assert np.all(np.linalg.norm(f - fn[:, None] * normals[0], axis=1) <= 0.5 * fn + 1e-9)
    r = validate.simulate(_box(), g, hand=hand, friction=0.5)
    assert r.balanced[0] and r.success[0] and np.all(r.held[0])
    assert r.squeeze_displacement[0] < 0.2 * r.settings["max_displacement"]


def test_hand_torques_act_at_the_contact_points():
    """The squeeze force f_i acts where the fingertip touches the object, not
    at the tip's centre (its site): tau = F sum_i J_i(p_i)^T f_i with J_i the
    Jacobian of the contact point p_i on the tip's body. For a sphere tip the
    normal part has the same torque either way; friction, r = 9 mm off the
    centre, does not (the distal torques of the hand set's squeezes were off
    by 5 % median, up to 36 %)."""
    import mujoco

    hand, g, model, settings, q, normals, state, rot, squeeze = _planned_box_squeeze()
    data = mujoco.MjData(model)
    data.qpos[:] = state["qpos"][0]
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    obj = model.body(validate.HAND_OBJECT).id
    dofs = [model.jnt_dofadr[model.joint(j).id] for j in settings["joints"]]
    jacp = np.zeros((3, model.nv))
    tau = np.zeros(len(dofs))
    ft = []
    for i, tip in enumerate(hand.tip_names):
        point = data.xpos[obj] + data.xmat[obj].reshape(3, 3) @ g.points[0, i]
        mujoco.mj_jac(model, data, jacp, None, point, model.site_bodyid[model.site(tip).id])
        f = rot[0] @ squeeze.forces[0, i]
        tau += jacp[:, dofs].T @ f
        n = rot[0] @ normals[0, i]
        ft.append(np.linalg.norm(f - (f @ n) * n))
    assert max(ft) > 0.1                        # friction in the squeeze: the point matters
    np.testing.assert_allclose(state["ctrl"][0] - q[0],
                               settings["squeeze_force"] * tau / np.asarray(settings["kp"]),
                               rtol=1e-9, atol=1e-12)


def test_hand_from_xml_text_needs_a_file():
    from gqjax.hands import builtin_xml, load_hand

    hand = load_hand(builtin_xml("parallel_jaw"), name="my_jaw")
    with pytest.raises(ValueError, match="MJCF"):
        validate.build_hand_model(_box(), hand, friction=0.5)


def test_hand_mode_same_protocol_and_squeeze(hand_result, result):
    r = hand_result
    s = r.settings
    # The same protocol as the fingertip mode: time line, loads, thresholds,
    # contact parameters and the balanced squeeze.
    for k in ("squeeze_steps", "disturb_steps", "timestep", "disturbance_ratio",
              "squeeze_ratio", "max_rotation", "solref", "solimp", "condim", "cone",
              "squeeze_mode", "lp_cone", "margin", "gap"):
        assert s[k] == result.settings[k], k
    # The jaw's pads are antipodal: each presses with F along its normal,
    # through tau = sum_i J_i^T f_i.
    f = s["squeeze_force"]
    g = _jaw_grasps()
    np.testing.assert_allclose(r.squeeze_forces, f * g.normals, atol=1e-6)
    assert np.all(r.balanced)
    assert any("hand parallel_jaw" in line for line in validate.protocol_lines(s))


def test_hand_torques_from_balanced_forces(jaw):
    """tau = F sum_i J_i^T R_o f_i: the jaw's slides push along the hand's y
    only and the fingers carry the rest against the fixed base, so a pinch
    whose line between the contacts is tilted from y (tan 0.67, mu 0.8) is
    squeezed along that line, as free fingertips would squeeze it, and the
    slides are driven by the forces' y parts."""
    model, settings = validate.build_hand_model(_box(), jaw, friction=0.8)
    g = _jaw_grasps()
    q, pos, quat, normals, mask = validate._as_hand_grasps(g, jaw, None)
    tilted = np.array([[[0.0, HY, 0.02], [0.0, -HY, -0.02]]] * 3)
    tilted[2] = [[0.0, 0.02, HZ], [0.0, -0.02, -HZ]]
    state, rot, squeeze = validate._hand_initial_state(model, jaw, settings, q, pos, quat,
                                                       normals, mask,
                                                       np.random.default_rng(0), 0.0,
                                                       points=tilted)
    free = validate.balanced_squeeze(tilted, normals, 0.8)
    assert np.all(free.balanced) and np.all(squeeze.balanced)
    np.testing.assert_allclose(squeeze.forces, free.forces, atol=1e-6)
    chord = tilted[:, 1] - tilted[:, 0]
    np.testing.assert_allclose(np.cross(squeeze.forces[:, 1], chord), 0.0, atol=1e-9)
    fw = np.einsum("nij,nmj->nmi", rot, squeeze.forces)         # world = hand frame
    assert np.all(np.abs(fw[..., 2]) > 0.5)                     # carried by the fingers
    kp = np.asarray(settings["kp"])
    want = q + settings["squeeze_force"] * np.stack([-fw[:, 0, 1], fw[:, 1, 1]], axis=1) / kp
    np.testing.assert_allclose(state["ctrl"], want, atol=1e-9)


def test_hull_slivers_are_welded_before_mujoco():
    # A box hull with near-duplicate corners (1e-8 of the extent apart), as
    # scanned meshes have: its slivers gave MJX zero-length face normals.
    import trimesh

    from gqjax.sim import validate as V

    box = trimesh.creation.box(extents=(0.05, 0.05, 0.08))
    v = np.asarray(box.vertices)
    jitter = v[:3] + 1e-9 * np.array([[1.0, -2.0, 0.5], [0.3, 1.0, -1.0], [-1.0, 0.2, 1.0]])
    noisy = trimesh.convex.convex_hull(np.concatenate([v, jitter]))
    assert noisy.area_faces.min() < 1e-9 * noisy.extents.max() ** 2
    _, hull, extent, _, mass = V._object_of(noisy, 0.5, None)
    assert len(hull.vertices) == 8 and hull.is_watertight
    assert hull.area_faces.min() > 0.1 * extent ** 2
    assert abs(hull.volume - box.volume) <= 1e-6 * box.volume
    # A hull thinner than the weld radius is kept as it is, not collapsed.
    thin = trimesh.creation.box(extents=(0.1, 0.1, 1e-7)).convex_hull
    assert V._welded_hull(thin, 1e-5 * 0.1) is thin


# --- contacts on the simulated hull ---------------------------------------------

def _l_block():
    """An L-shaped solid (two boxes, 0.1 m long): its hull fills the notch."""
    import trimesh

    a = trimesh.creation.box(extents=(0.1, 0.04, 0.04), transform=trimesh.transformations
                             .translation_matrix((0.0, -0.02, 0.0)))
    b = trimesh.creation.box(extents=(0.04, 0.04, 0.04), transform=trimesh.transformations
                             .translation_matrix((-0.03, 0.02, 0.0)))
    return trimesh.util.concatenate([a, b])


def test_contacts_on_hull_faces_edges_and_a_concavity():
    import trimesh

    box = trimesh.creation.box(extents=(0.1, 0.06, 0.06))
    hull = box.convex_hull
    tol = dict(distance_tol=5e-4, angle_tol=np.radians(10))
    s = np.sqrt(0.5)
    points = np.array([
        [[0.05, 0.0, 0.01], [-0.05, 0.01, 0.0]],            # two faces
        [[0.05, 0.03, 0.0], [-0.05, 0.0, 0.0]],             # an edge, its 45-degree normal
        [[0.05, 0.03, 0.0], [-0.05, 0.0, 0.0]],             # the edge, a normal outside its cone
        [[0.045, 0.0, 0.0], [-0.05, 0.0, 0.0]],             # 5 mm inside the hull
    ])
    normals = np.array([
        [[-1, 0, 0], [1, 0, 0]],
        [[-s, -s, 0], [1, 0, 0]],
        [[-np.cos(0.5), 0.0, -np.sin(0.5)], [1, 0, 0]],     # 29 degrees off the +x face, no y
        [[-1, 0, 0], [1, 0, 0]],
    ], float)
    agree = validate.contacts_on_hull(hull, points, normals, **tol)
    np.testing.assert_array_equal(agree.on_hull, [True, True, False, False])
    np.testing.assert_allclose(agree.offset, [0, 0, 0, 0.005], atol=1e-12)
    np.testing.assert_allclose(agree.angle[:2], 0.0, atol=1e-7)
    np.testing.assert_allclose(agree.angle[2], 0.5, atol=1e-7)
    # An unset (NaN) contact is not tested.
    pts = points[3:].copy()
    pts[0, 0] = np.nan
    masked = validate.contacts_on_hull(hull, pts, normals[3:], np.array([[False, True]]), **tol)
    assert masked.on_hull[0] and masked.offset[0] < 1e-12

    # A zero-area face (no normal) does not put the box's centre on its boundary.
    sliver = trimesh.Trimesh(hull.vertices, np.vstack([hull.faces, [[0, 0, 1]]]), process=False)
    centre = validate.contacts_on_hull(sliver, np.zeros((1, 1, 3)), np.array([[[1.0, 0, 0]]]),
                                       **tol)
    assert not centre.on_hull[0] and abs(centre.offset[0] - 0.03) < 1e-12

    # The L-block: a contact on the notch's inner wall is on the mesh but
    # 10 mm inside the hull that MuJoCo simulates.
    block = _l_block()
    wall = np.array([[[0.0, 0.0, 0.0], [0.05, -0.02, 0.0]]])   # notch floor (y = 0), +x end
    wall_n = np.array([[[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]]])
    inner = validate.contacts_on_hull(block.convex_hull, wall, wall_n, **tol)
    assert not inner.on_hull[0] and inner.offset[0] > 0.005


def test_simulate_flags_grasps_off_the_hull(result):
    # The box pinches all touch the hull.
    assert result.on_hull.shape == (3,) and result.on_hull.all()
    np.testing.assert_allclose(result.hull_offset, 0.0, atol=1e-9)
    assert result.settings["off_hull_grasps"] == 0
    np.testing.assert_allclose(result.settings["on_hull_distance_tol"],
                               defaults.VALIDATE_ON_HULL_DIST_REL * result.settings["extent"])
