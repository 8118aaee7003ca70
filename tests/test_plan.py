"""Tests of gqjax.plan: contact-level and hand-level planners (small, CPU).

Every planner call here uses the same shapes (8 seeds, 3 contacts, one mesh,
one model), so each planner step compiles once for the whole file.
"""

import numpy as np
import pytest
import trimesh

import jax
import jax.numpy as jnp

import gqjax
from gqjax import hands, surface as S
from gqjax.plan import (DISTINCT_TOL_REL, distinct_grasps, grasp_distance, plan_contacts,
                        plan_hand)
from gqjax.plan import contact_planner as CP
from gqjax.plan import hand_planner as HP

SEEDS = 8


def _open_cylinder():
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.08, sections=16)
    top = cyl.face_normals[:, 2] > 0.99
    return trimesh.Trimesh(cyl.vertices, cyl.faces[~top], process=True)


def _brute_distance(mesh, points):
    tri = np.asarray(mesh.triangles)
    out = []
    for p in np.asarray(points).reshape(-1, 3):
        cp = trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), 0))
        out.append(np.min(np.linalg.norm(cp - p, axis=1)))
    return np.asarray(out)


@pytest.fixture(scope="module")
def obj():
    pm = S.prepare_surface(_open_cylinder())
    assert not pm.watertight
    model = gqjax.GraspModel(friction=0.5, cone=8, torque_scale="radius",
                             center=tuple(pm.center)).resolve(pm.mesh)
    return pm, model


@pytest.fixture(scope="module")
def planned(obj):
    pm, model = obj
    return plan_contacts(pm, 3, model, num_seeds=SEEDS, steps=30, key=0)


def test_contacts_lie_on_the_surface_and_are_sorted(obj, planned):
    pm, _ = obj
    r = planned
    assert r.points.shape == (SEEDS, 3, 3) and r.normals.shape == (SEEDS, 3, 3)
    assert _brute_distance(pm.mesh, r.points).max() < 1e-6 * pm.size
    np.testing.assert_allclose(np.linalg.norm(np.asarray(r.normals), axis=-1), 1.0, atol=1e-12)
    # Inward normals: within the crease angle of their face's inward normal.
    fn = -np.asarray(pm.mesh.face_normals)[np.asarray(r.faces)]
    assert (np.sum(fn * np.asarray(r.normals), axis=-1) > 0).all()
    v = np.asarray(r.quality.value)
    feas = np.asarray(r.feasible)
    assert (np.diff(feas.astype(int)) <= 0).all()
    assert (np.diff(v[feas]) <= 0).all()
    assert r.history["quality"].shape == (31, SEEDS)
    assert (np.diff(r.history["time"]) >= 0).all()
    assert sorted(r.order.tolist()) == list(range(SEEDS))


def test_quality_is_the_engines_value_at_the_contacts(obj, planned):
    # Re-evaluate the returned contacts: their free points (anchors) project
    # back onto them, and the engine (inside the compiled step) gives the
    # same certified values.  (A direct gqjax.ferrari_canny call would
    # compile the engine once more for this file.)
    pm, _ = obj
    pen = _penalties(pm)
    d = np.linalg.norm(np.asarray(planned.anchors - planned.points), axis=-1)
    np.testing.assert_allclose(d, CP.OFFSET_REL * pm.size, rtol=1e-9)
    z = (planned.anchors - pm.surface.center) / pm.surface.size
    J, q, p, n, f, feas, _ = _step_rows(obj, z, pen)
    np.testing.assert_allclose(np.asarray(p), np.asarray(planned.points), atol=1e-12)
    np.testing.assert_allclose(np.asarray(n), np.asarray(planned.normals), atol=1e-9)
    np.testing.assert_allclose(np.asarray(q.value), np.asarray(planned.quality.value),
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(q.status), np.asarray(planned.quality.status))
    np.testing.assert_array_equal(np.asarray(feas), np.asarray(planned.feasible))
    assert (np.asarray(q.value) == np.asarray(q.lower)).all()


def test_planner_improves_on_its_initial_seeds(planned):
    v = np.asarray(planned.quality.value)
    v0 = np.asarray(planned.initial_quality)
    assert v.max() >= v0.max()
    assert np.median(v) > np.median(v0)
    assert (v >= v0 - 1e-12).sum() >= SEEDS - 1       # best-so-far per seed, restarts aside
    assert planned.history["best_so_far"][-1] >= planned.history["best_so_far"][0]
    assert np.asarray(planned.quality.force_closure).mean() >= 0.5


def _step_rows(obj, z, pen):
    pm, model = obj
    opt, st, _ = CP.init_optimizer(None, z, z.dtype)
    st = CP.set_learning_rate(st, 0.0, z.dtype)
    _, _, out = CP._contact_step(z, st, pm.surface, model, pen, optimizer=opt, config=None)
    return out


def _penalties(pm, offset=CP.OFFSET_REL):
    dt = pm.dtype
    return CP.Penalties(offset=jnp.asarray(offset * pm.size, dt),
                        min_separation=jnp.asarray(0.1 * pm.size, dt),
                        separation_weight=jnp.asarray(1.0, dt), spheres=jnp.zeros((1, 4), dt),
                        boxes=jnp.zeros((1, 2, 3), dt), forbidden_weight=jnp.asarray(10.0, dt),
                        size=pm.surface.size)


def test_objective_gradient_matches_finite_differences(obj, planned):
    pm, _ = obj
    pen = _penalties(pm)
    # The best planned grasp, its contacts' free points on the offset surface.
    z0 = (planned.anchors[:1] - pm.surface.center) / pm.surface.size  # (1, 3, 3)
    rng = np.random.default_rng(0)
    v = rng.normal(size=(SEEDS // 2, 3, 3))
    h = 1e-6
    z = jnp.concatenate([z0 + h * v, z0 - h * v])                     # 8 rows: +-h v_k
    J = np.asarray(_step_rows(obj, z, pen)[0])
    fd = (J[: SEEDS // 2] - J[SEEDS // 2:]) / (2 * h)
    g = np.asarray(_step_rows(obj, jnp.repeat(z0, SEEDS, 0), pen)[6][0])
    # The step returns the gradient of -sum(J).
    an = np.einsum("kij,ij->k", v, -g)
    np.testing.assert_allclose(an, fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())
    assert np.abs(an).max() > 0


def test_forbidden_zones_are_avoided(obj):
    pm, model = obj
    mesh = _open_cylinder()
    bottom = np.nonzero(mesh.face_normals[:, 2] < -0.99)[0]
    zone = np.array([[0.03, 0.0, 0.0, 0.025]])                        # a sphere on the side
    pmz = S.prepare_surface(mesh, forbidden_faces=bottom)
    r = plan_contacts(pmz, 3, model, num_seeds=SEEDS, steps=30, key=1, forbidden_spheres=zone)
    assert not np.isin(np.asarray(r.faces), bottom).any()
    feas = np.asarray(r.feasible)
    assert feas.any()
    d = np.linalg.norm(np.asarray(r.points)[feas] - zone[0, :3], axis=-1)
    assert d.min() >= zone[0, 3] - CP.FEASIBILITY_SLACK_REL * pm.size
    # Separation holds on the feasible grasps.
    p = np.asarray(r.points)[feas]
    pair = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)[:, [0, 0, 1], [1, 2, 2]]
    assert pair.min() >= (1 - CP.FEASIBILITY_SLACK_REL) * 0.1 * pm.size


def test_bad_arguments_raise(obj):
    pm, model = obj
    with pytest.raises(ValueError, match="n_contacts"):
        plan_contacts(pm, 0, model, num_seeds=2, steps=1)
    with pytest.raises(ValueError, match="init_points"):
        plan_contacts(pm, 3, model, num_seeds=2, steps=1, init_points=np.zeros((2, 2, 3)))
    with pytest.raises(ValueError, match="forbidden_spheres"):
        plan_contacts(pm, 3, model, num_seeds=2, steps=1, forbidden_spheres=np.zeros((1, 3)))
    with pytest.raises(ValueError, match="GraspModel"):
        plan_contacts(pm, 3, "model", num_seeds=2, steps=1)
    with pytest.raises(ValueError, match="schedule"):
        plan_contacts(pm, 3, model, num_seeds=2, steps=1, schedule="bogus")
    with pytest.raises(ValueError, match="Hand"):
        plan_hand(pm, "hand", model)


def test_distinct_grasps_rule():
    base = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]])
    perm = base[[2, 0, 1]]
    near = base + np.array([0.01, 0.0, 0.0])
    far = base + np.array([0.0, 0.0, 0.5])
    pts = np.stack([base, perm, near, far])
    np.testing.assert_allclose(grasp_distance(base, pts), [0, 0, 0.01, 0.5], atol=1e-12)
    np.testing.assert_array_equal(distinct_grasps(pts, tol=0.05), [0, 3])
    np.testing.assert_array_equal(distinct_grasps(pts, tol=0.05, mask=[False, True, True, True]),
                                  [1, 3])
    np.testing.assert_array_equal(distinct_grasps(pts, tol=0.001), [0, 2, 3])
    assert 0 < DISTINCT_TOL_REL < 1


@pytest.fixture(scope="module")
def hand_planned():
    """The hand planner on the demo's object, model and shapes.

    ``gqjax demo`` (configs/demo.yaml) plans with the three-finger hand on the
    built-in cylinder; with 8 seeds, as test_cli's demo test runs it, its
    compiled planner programs are these ones, so whichever test runs second
    loads them from the persistent compilation cache instead of compiling
    them again (the planner step is one of the suite's largest programs).
    """
    mesh = S.builtin_object("cylinder")
    pm = S.prepare_surface(mesh)
    model = gqjax.GraspModel(friction=0.5, cone=8, norm="l1",
                             torque_scale="radius").resolve(mesh, center="com")
    hand = hands.three_finger()
    grid = pm.sdf_grid()
    r = plan_hand(pm, hand, model, num_seeds=SEEDS, steps=40, key=2, sdf_grid=grid)
    return pm, model, hand, grid, r


def test_hand_planner_end_to_end(hand_planned):
    pm, _, hand, _, r = hand_planned
    assert r.qpos.shape == (SEEDS, hand.mj_model.nq) and r.wrist_quat.shape == (SEEDS, 4)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(r.wrist_quat), axis=1), 1.0, atol=1e-9)
    valid = np.asarray(r.valid)
    assert valid.any()
    assert (np.diff(valid.astype(int)) <= 0).all()
    # Contacts on the surface; valid grasps touch (tip sphere radius) and
    # respect the joint limits.
    assert _brute_distance(pm.mesh, r.points).max() < 1e-6 * pm.size
    tips = np.asarray(r.tips)[valid]
    d = _brute_distance(pm.mesh, tips).reshape(-1, 3)
    np.testing.assert_allclose(d, 0.009, atol=HP.CONTACT_TOL_REL * pm.size)
    j = np.asarray(r.joints)[valid]
    assert (j >= hand.joint_lower - 1e-12).all() and (j <= hand.joint_upper + 1e-12).all()
    # Per-grasp penetration (raw, metres) and limit violations are reported.
    pen = np.asarray(r.penetration_depth)
    assert pen.shape == (SEEDS,) and (pen >= 0).all()
    # Valid: at most the tolerance beyond the tolerance-free penalty's zero.
    assert (pen[valid] <= 2 * HP.PENETRATION_TOL_REL * pm.size + 1e-9).all()
    assert (np.asarray(r.penetration) <= pen + 1e-12).all()
    assert (np.asarray(r.limit_violation)[valid] <= gqjax.defaults.LIMIT_TOL_REL).all()
    # The planner improves on its initial configurations.
    hj = r.history["objective"]
    assert np.median(hj[-1]) > np.median(hj[0])
    assert r.history["valid"][0].mean() < valid.mean()


def test_hand_objective_gradient_matches_finite_differences(hand_planned):
    from mujoco import mjx

    pm, model, hand, grid, r = hand_planned
    dt = pm.dtype
    ha = hands.hand_arrays(hand, dt)
    mx = hand.mjx_model
    d0 = mjx.make_data(mx)
    w = HP.HandWeights(contact=jnp.asarray(1.0, dt), penetration=jnp.asarray(1.0, dt),
                       limits=jnp.asarray(1.0, dt),
                       contact_tol=jnp.asarray(HP.CONTACT_TOL_REL * pm.size, dt),
                       penetration_tol=jnp.asarray(HP.PENETRATION_TOL_REL * pm.size, dt))
    span = hand.joint_upper - hand.joint_lower
    u = (np.asarray(r.joints[0]) - hand.joint_lower) / span
    base = HP.HandParams(pos=(r.wrist_pos[:1] - pm.surface.center) / pm.size,
                         quat=r.wrist_quat[:1], u=jnp.asarray(u[None], dt))
    # Back the fingertips off the surface a little so the |gap| kinks are not hit.
    base = base._replace(u=jnp.clip(base.u - 0.05, 0.02, 0.98))
    rng = np.random.default_rng(3)
    k = SEEDS // 2
    dirs = HP.HandParams(pos=jnp.asarray(rng.normal(size=(k, 3)), dt),
                         quat=jnp.asarray(rng.normal(size=(k, 4)), dt),
                         u=jnp.asarray(rng.normal(size=(k, hand.num_joints)), dt))
    h = 1e-6
    rows = jax.tree_util.tree_map(lambda b, v: jnp.concatenate([b + h * v, b - h * v]), base, dirs)
    opt, st, _ = CP.init_optimizer(None, rows, dt)
    st = CP.set_learning_rate(st, 0.0, dt)
    out = HP._hand_step(rows, st, pm.surface, grid, ha, mx, d0, model, w, optimizer=opt,
                        config=None)[2]
    J = np.asarray(out[0])
    fd = (J[:k] - J[k:]) / (2 * h)
    reps = jax.tree_util.tree_map(lambda b: jnp.repeat(b, SEEDS, 0), base)
    g = HP._hand_step(reps, st, pm.surface, grid, ha, mx, d0, model, w, optimizer=opt,
                      config=None)[2][4]
    an = sum(np.einsum("ki,i->k", np.asarray(vv), -np.asarray(gg[0]))
             for vv, gg in zip(dirs, g))
    np.testing.assert_allclose(an, fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())
