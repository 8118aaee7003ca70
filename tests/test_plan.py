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
from gqjax import hands
from gqjax.geometry import surface as S
from gqjax.plan import (DISTINCT_TOL_REL, distinct_grasps, grasp_distance, plan_contacts,
                        plan_hand)
from gqjax import defaults
from gqjax.plan import ascent as A
from gqjax.plan import contact_planner as CP
from gqjax.plan import hand_planner as HP
from gqjax.plan import local_surface as LS
from helpers import demo_hand_setup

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


def _brute_penetration(mesh, hand, r):
    """(S,) deepest collision-sphere penetration of a hand result: the spheres
    placed by MuJoCo's own (CPU) kinematics at the returned qpos and wrist
    pose, depth by trimesh's signed distance (positive inside)."""
    import mujoco

    m = hand.mj_model
    d = mujoco.MjData(m)
    depth = []
    for qpos, wrist, quat in zip(*(np.asarray(a, np.float64)
                                   for a in (r.qpos, r.wrist_pos, r.wrist_quat))):
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        xmat = d.xmat[hand.sphere_body].reshape(-1, 3, 3)
        c = d.xpos[hand.sphere_body] + np.einsum("kij,kj->ki", xmat, hand.sphere_center)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, quat / np.linalg.norm(quat))
        c = ((c - hand.root_pos) @ hand.root_mat) @ R.reshape(3, 3).T + wrist
        inside = trimesh.proximity.signed_distance(mesh, c)
        depth.append(np.max(np.maximum(np.asarray(hand.sphere_radius) + inside, 0.0)))
    return np.asarray(depth)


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
    N = len(r.points)
    assert 1 <= N <= SEEDS
    assert r.points.shape == (N, 3, 3) and r.normals.shape == (N, 3, 3)
    assert _brute_distance(pm.mesh, r.points).max() < 1e-6 * pm.size
    assert _brute_distance(pm.mesh, r.initial_points).max() < 1e-6 * pm.size
    np.testing.assert_allclose(np.linalg.norm(np.asarray(r.normals), axis=-1), 1.0, atol=1e-6)
    # Inward normals: within the crease angle of their face's inward normal.
    fn = -np.asarray(pm.mesh.face_normals)[np.asarray(r.faces)]
    assert (np.sum(fn * np.asarray(r.normals), axis=-1) > 0).all()
    v = np.asarray(r.quality.value)
    feas = np.asarray(r.feasible)
    assert (np.diff(feas.astype(int)) <= 0).all()
    assert (np.diff(v[feas]) <= 0).all()
    assert r.history["quality"].shape == (31, SEEDS)
    assert (np.diff(r.history["time"]) >= 0).all()
    assert len(set(r.order.tolist())) == N
    assert r.info["method"] == "bundle" and r.info["runs"] >= SEEDS
    assert r.info["evaluations"] >= 31 * SEEDS


def test_returned_grasps_are_distinct(obj, planned):
    pm, _ = obj
    tol = planned.info["distinct_tol"]
    assert tol == pytest.approx(DISTINCT_TOL_REL * pm.size)
    p = np.asarray(planned.points)
    for i in range(1, len(p)):
        assert grasp_distance(p[i], p[:i]).min() > tol
    assert planned.distinct.all()


def test_quality_is_the_certified_value_at_the_contacts(obj, planned):
    # The engine at exactly the returned contacts gives the returned values.
    # The planner certifies [final; initial] contacts padded to 2 x seeds
    # rows; the same shape here reuses that compiled engine program.
    pm, model = obj
    r = planned
    N = len(r.points)
    pts = np.concatenate([r.points, r.initial_points]).astype(np.float32)
    nrm = np.concatenate([r.normals, r.initial_normals]).astype(np.float32)
    pad = 2 * SEEDS - len(pts)
    pts = np.concatenate([pts, np.repeat(pts[:1], pad, 0)])
    nrm = np.concatenate([nrm, np.repeat(nrm[:1], pad, 0)])
    q = gqjax.ferrari_canny(jnp.asarray(pts), jnp.asarray(nrm), model)
    np.testing.assert_allclose(np.asarray(q.value[:N]), np.asarray(r.quality.value),
                               rtol=1e-5, atol=1e-9)
    np.testing.assert_array_equal(np.asarray(q.status[:N]), np.asarray(r.quality.status))
    np.testing.assert_allclose(np.asarray(q.value[N:2 * N]), np.asarray(r.initial_quality),
                               rtol=1e-5, atol=1e-9)
    assert (np.asarray(r.quality.value) == np.asarray(r.quality.lower)).all()
    # The anchors sit the offset above their contacts.
    d = np.linalg.norm(np.asarray(r.anchors - r.points), axis=-1)
    np.testing.assert_allclose(d, defaults.PLAN_OFFSET_REL * pm.size, rtol=1e-4)


def test_planner_improves_on_its_initial_seeds(planned):
    v = np.asarray(planned.quality.value)
    v0 = np.asarray(planned.initial_quality)
    # Each run's objective is monotone (accepted steps only), and here the
    # ascent model is the model itself (8-edge cones), so Q only rises.
    assert (v >= v0 - 1e-6 * np.abs(v).max()).all()
    assert np.median(v) > np.median(v0)
    assert planned.history["best_so_far"][-1] >= planned.history["best_so_far"][0]
    assert np.asarray(planned.quality.force_closure).mean() >= 0.5


def _penalties(pm, offset=CP.OFFSET_REL):
    dt = pm.dtype
    return CP.Penalties(offset=jnp.asarray(offset * pm.size, dt),
                        min_separation=jnp.asarray(0.1 * pm.size, dt),
                        separation_weight=jnp.asarray(1.0, dt), spheres=jnp.zeros((1, 4), dt),
                        boxes=jnp.zeros((1, 2, 3), dt), forbidden_weight=jnp.asarray(10.0, dt),
                        size=pm.surface.size)


def _bundle_rows(obj, x, face):
    """J and the gradient at raw points x (S, 3, 3) through the compiled step:
    restarted rows take x as their trial, and the bundle's slot 0 is the
    gradient of J there."""
    pm, model = obj
    dt = pm.dtype
    pen = _penalties(pm, defaults.PLAN_OFFSET_REL)
    local = LS.local_faces(pm, defaults.PLAN_LOCAL_FACES, offset=defaults.PLAN_OFFSET_REL * pm.size)
    hyper = A.Hyper(*(jnp.asarray(v, dt) for v in (0.05 * pm.size, 0.2 * pm.size, 1.5, 0.7)))
    st = A.empty_state(SEEDS, 3, dt, defaults.PLAN_BUNDLE)
    args = CP.commit((st, jnp.ones(SEEDS, bool), jnp.asarray(x, dt), jnp.asarray(face, jnp.int32),
                      pm.surface, local, model, pen, hyper))
    new, _ = A.bundle_step(*args, config=None)
    return np.asarray(new.objective, np.float64), np.asarray(new.bundle[:, 0], np.float64)


def test_bundle_objective_gradient_matches_finite_differences(obj, planned):
    # The gradient the ascent uses (through the local projection and the
    # engine's envelope gradient) against central differences of J.
    pm, _ = obj
    x0 = np.asarray(planned.anchors[:1], np.float64)                   # (1, 3, 3)
    f0 = np.searchsorted(pm.face_index, np.asarray(planned.faces[:1]))   # surface faces
    rng = np.random.default_rng(0)
    k = SEEDS // 2
    v = rng.normal(size=(k, 3, 3))
    h = 1e-4 * pm.size
    x = np.concatenate([x0 + h * v, x0 - h * v])
    J, _ = _bundle_rows(obj, x, np.repeat(f0, SEEDS, 0))
    fd = (J[:k] - J[k:]) / (2 * h)
    _, g = _bundle_rows(obj, np.repeat(x0, SEEDS, 0), np.repeat(f0, SEEDS, 0))
    an = np.einsum("kij,ij->k", v, g[0])
    # float32 J: differences carry ~1e-7 |J| / h of rounding.
    np.testing.assert_allclose(an, fd, rtol=2e-2, atol=2e-2 * np.abs(fd).max())
    assert np.abs(an).max() > 0


def test_min_norm_direction_raises_every_facet_of_a_kink():
    # At a kink of min(f1, f2) the single gradient lowers the other facet;
    # the minimum-norm point of the bundle's hull raises both.
    g = np.array([[[1.0, 0.2, 0.0], [-0.6, 1.0, 0.0], [0.1, 0.1, 0.1]]])      # (1, B=3, D=3)
    mask = np.array([[True, True, False]])
    d, w = A.min_norm_point(jnp.asarray(g), jnp.asarray(mask), iters=64)
    d, w = np.asarray(d)[0], np.asarray(w)[0]
    assert w[2] == 0 and abs(w.sum() - 1) < 1e-6
    assert d @ g[0, 0] > 0 and d @ g[0, 1] > 0
    assert g[0, 0] @ g[0, 1] < 0                 # the plain gradient lowers facet 2
    # Against the exact minimiser of |w1 g1 + w2 g2| on the segment.
    a, b = g[0, 0], g[0, 1]
    t = np.clip((b - a) @ b / ((b - a) @ (b - a)), 0, 1)
    np.testing.assert_allclose(d, t * a + (1 - t) * b, atol=1e-4)


def test_local_projection_is_the_global_one_within_its_reach():
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=0.05)          # 80 faces
    pm = S.prepare_surface(mesh)
    delta = 0.02 * pm.size
    local = LS.local_faces(pm, 16, offset=delta)
    reach = np.asarray(local.reach)
    assert np.isfinite(reach).all() and (reach > 0).all()
    cand = np.asarray(local.candidates)
    assert cand.shape == (len(pm.mesh.faces), 16)
    assert (cand == np.arange(len(cand))[:, None]).any(axis=1).all()   # each face lists itself
    rng = np.random.default_rng(1)
    pts, faces = pm.sample(256, seed=3)
    n_out = np.asarray(pm.mesh.face_normals)[faces]
    anchor = pts + delta * n_out
    step = rng.normal(size=pts.shape)
    step *= (reach[faces] * rng.uniform(0, 0.999, len(pts)))[:, None] / np.linalg.norm(
        step, axis=1, keepdims=True)

    @jax.jit
    def both(f, x):
        loc = jax.vmap(lambda ff, y: LS.project_local(pm.surface, local, ff, y,
                                                      jnp.asarray(delta, pm.dtype))[0])(f, x)
        return loc, S.project_points(pm.surface, x)

    loc, glob = both(jnp.asarray(faces, jnp.int32), jnp.asarray(anchor + step, pm.dtype))
    np.testing.assert_allclose(np.asarray(loc.point), np.asarray(glob.point), atol=1e-6 * pm.size)
    # (Faces may differ where the point lies on an edge shared by both.)
    np.testing.assert_allclose(np.asarray(loc.distance), np.asarray(glob.distance),
                               atol=1e-6 * pm.size)


def test_scale_does_not_matter(obj, planned):
    # The same object in millimetres, torque scale "radius" (1 / size):
    # every length of the planner is relative to the size, so it plans the
    # same grasps scaled by 1000 with the same (dimensionless) Q.
    pm, model = obj
    mm = _open_cylinder()
    mm.apply_scale(1000.0)
    with pytest.warns(UserWarning, match="mm"):                       # MeshScaleWarning
        pmm = S.prepare_surface(mm)
        model_mm = gqjax.GraspModel(friction=0.5, cone=8, torque_scale="radius",
                                    center=tuple(pmm.center)).resolve(pmm.mesh)
    r = plan_contacts(pmm, 3, model_mm, num_seeds=SEEDS, steps=30, key=0)
    v, vm = np.asarray(planned.quality.value), np.asarray(r.quality.value)
    assert vm.max() == pytest.approx(v.max(), rel=2e-2)
    assert np.median(vm) == pytest.approx(np.median(v), rel=5e-2)
    assert r.info["distinct_tol"] == pytest.approx(1000 * planned.info["distinct_tol"], rel=1e-6)


def test_adam_method_still_runs(obj):
    pm, model = obj
    r = plan_contacts(pm, 3, model, num_seeds=SEEDS, steps=4, key=0, method="adam")
    assert r.points.shape == (SEEDS, 3, 3) and r.info["method"] == "adam"
    assert sorted(r.order.tolist()) == list(range(SEEDS))
    assert r.distinct[0]


def test_objective_gradient_matches_finite_differences(obj, planned):
    # The Adam planner's step (global projection): its gradient of -sum J.
    pm, _ = obj
    pen = _penalties(pm)
    z0 = (planned.anchors[:1] - pm.surface.center) / pm.surface.size  # (1, 3, 3)
    rng = np.random.default_rng(0)
    v = rng.normal(size=(SEEDS // 2, 3, 3))
    h = 1e-6
    z = jnp.concatenate([z0 + h * v, z0 - h * v])                     # 8 rows: +-h v_k
    J = np.asarray(_step_rows(obj, z, pen)[0])
    fd = (J[: SEEDS // 2] - J[SEEDS // 2:]) / (2 * h)
    g = np.asarray(_step_rows(obj, jnp.repeat(z0, SEEDS, 0), pen)[6][0])
    an = np.einsum("kij,ij->k", v, -g)
    np.testing.assert_allclose(an, fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())
    assert np.abs(an).max() > 0


def _step_rows(obj, z, pen):
    pm, model = obj
    opt, st, _ = CP.init_optimizer(None, z, z.dtype)
    st = CP.set_learning_rate(st, 0.0, z.dtype)
    _, _, out = CP._contact_step(z, st, pm.surface, model, pen, optimizer=opt, config=None)
    return out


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
        plan_contacts(pm, 3, model, num_seeds=2, steps=1, schedule="bogus", method="adam")
    with pytest.raises(ValueError, match="method"):
        plan_contacts(pm, 3, model, num_seeds=2, steps=1, method="sgd")
    with pytest.raises(ValueError, match="num_results"):
        plan_contacts(pm, 3, model, num_seeds=2, steps=1, num_results=0)
    with pytest.raises(ValueError, match="ascent_model"):
        plan_contacts(pm, 3, model, num_seeds=2, steps=1, ascent_model="fast")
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


def test_distinct_grasps_clustered_fallback_agrees(monkeypatch):
    # Above DEDUP_MAX_PAIRS close pairs the greedy grid scan takes over; it
    # keeps exactly what the pairwise path keeps.
    rng = np.random.default_rng(0)
    base = rng.normal(size=(40, 3, 3))
    pts = base[rng.integers(0, 40, 600)] + 0.02 * rng.normal(size=(600, 3, 3))
    a = distinct_grasps(pts, tol=0.05)
    monkeypatch.setattr(CP, "DEDUP_MAX_PAIRS", 0)
    b = distinct_grasps(pts, tol=0.05)
    np.testing.assert_array_equal(a, b)
    assert 40 <= len(a) < 600


def test_collapse_copies_drops_only_copies():
    rng = np.random.default_rng(2)
    base = rng.normal(size=(30, 3, 3))
    pts = base[rng.integers(0, 30, 300)] + 1e-4 * rng.normal(size=(300, 3, 3))
    pts[1] = pts[0][[2, 0, 1]]                                   # a permutation is a copy
    keep = A.collapse_copies(pts, tol=0.05)
    assert 1 not in keep and 0 in keep and (np.diff(keep) > 0).all()
    dropped = np.setdiff1d(np.arange(len(pts)), keep)
    for i in dropped:                                            # each within tol of an earlier one
        assert grasp_distance(pts[i], pts[:i]).min() <= 0.05
    # The greedy rule on what is left gives a pairwise-distinct set as large
    # as on everything here.
    assert len(distinct_grasps(pts[keep], 0.05)) == len(distinct_grasps(pts, 0.05))


@pytest.fixture(scope="module")
def hand_planned():
    """The hand planner on the demo's object, model and shapes.

    ``gqjax demo`` (configs/demo.yaml) plans with the three-finger hand on the
    built-in cylinder; with 8 seeds, as test_cli's demo test runs it, its
    compiled planner programs are these ones, so whichever test runs second
    loads them from the persistent compilation cache instead of compiling
    them again (the planner step is one of the suite's largest programs).
    """
    pm, model, hand, grid = demo_hand_setup()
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
    # Valid: no sphere deeper than the hand's tolerance, by the exact
    # distance (brute force here, against every triangle of the mesh).
    tol = HP.penetration_tolerance(hand, pm.size)
    assert (pen[valid] <= tol * (1 + 1e-5)).all()
    np.testing.assert_allclose(pen, _brute_penetration(pm.mesh, hand, r), atol=2e-6)
    assert (np.asarray(r.penetration) <= pen + 1e-12).all()
    assert (np.asarray(r.limit_violation)[valid] <= gqjax.defaults.LIMIT_TOL_REL).all()
    # The planner improves on its initial configurations.
    hj = r.history["objective"]
    assert np.median(hj[-1]) > np.median(hj[0])
    assert r.history["valid"][0].mean() < valid.mean()


def test_penetration_tolerance_belongs_to_the_hand():
    import dataclasses

    hand = hands.three_finger()
    tol = HP.penetration_tolerance(hand, 0.05)
    # A tenth of the smallest link radius (the distal capsules, 8 mm),
    # whatever the object's size.
    assert tol == pytest.approx(0.1 * 0.008)
    assert HP.penetration_tolerance(hand, 2.0) == tol
    assert HP.penetration_tolerance(hand, 0.05, 0.02) == pytest.approx(0.001)
    for bad in (-0.01, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="penetration_tol"):
            HP.penetration_tolerance(hand, 0.05, bad)
    flat = dataclasses.replace(hand, sphere_radius=np.zeros_like(hand.sphere_radius),
                               tip_radius=np.zeros_like(hand.tip_radius))
    with pytest.raises(ValueError, match="pass penetration_tol"):
        HP.penetration_tolerance(flat, 0.05)
    assert HP.penetration_tolerance(flat, 0.05, 0.01) == pytest.approx(5e-4)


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
                       penetration_tol=jnp.asarray(HP.penetration_tolerance(hand, pm.size), dt))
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


def test_ceiling_mode_reports_the_best_certified_feasible_grasp(obj):
    # benchmarks/bench_planner.py --ceiling, one object and setup at toy
    # budgets (same shapes as the planner calls above: 8 seeds, 3 contacts,
    # 8-edge cones, 8 results).
    import argparse
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks import bench_planner as BP

    pm, _ = obj
    args = argparse.Namespace(friction=0.5, seeds=SEEDS, time=0.3, ceiling_factor=2.0,
                              num_results=SEEDS, random_batch=defaults.PLAN_SCREEN * SEEDS)
    row = BP.ceiling_setup("open_cylinder", pm, 3, 8, args, seed=0)
    c = row["ceiling"]
    bests = [row["planner_long"]["best"], row["random_refine"]["best"],
             row["random_pool"]["best_certified"]]
    assert c["value"] == max(b for b in bests + [c["value"]] if b is not None)
    assert c["value"] >= max(b for b in bests if b is not None)
    assert c["value"] > 0
    # The recorded grasp: on the surface, separated, and certified at that Q.
    p = np.asarray(c["points"])
    assert _brute_distance(pm.mesh, p).max() < 1e-6 * pm.size
    d = [np.linalg.norm(p[i] - p[j]) for i in range(3) for j in range(i + 1, 3)]
    assert min(d) >= (1 - defaults.FEASIBILITY_SLACK_REL) * CP.MIN_SEPARATION_REL * pm.size
    assert c["recertified"] == pytest.approx(c["value"], rel=1e-6)
    rb = row["random_equal_time"]["best"]
    assert row["ceiling_over_random_best"] == pytest.approx(c["value"] / rb)
    assert row["target_1.5x_reachable"] == (c["value"] >= 1.5 * rb)


def test_pool_starts_from_the_best_distinct_screened_grasps(obj):
    # pool=16: the 8 seeds are the best distinct of 16 x 8 screened grasps
    # (steps=0: the result is those seeds, certified), against the default
    # seeds (best of PLAN_SCREEN = 4 grasps each) of the same key.
    pm, model = obj
    r0 = plan_contacts(pm, 3, model, num_seeds=SEEDS, steps=0, key=1)
    r1 = plan_contacts(pm, 3, model, num_seeds=SEEDS, steps=0, key=1, pool=16)
    assert r1.info["screen_evaluations"] >= 16 * SEEDS
    assert r0.info["screen_evaluations"] == defaults.PLAN_SCREEN * SEEDS
    q0, q1 = r0.history["quality"][0], r1.history["quality"][0]
    assert np.median(q1) > np.median(q0)
    assert np.min(q1) > 0                            # top 6% of 128 draws: force closure
    p = np.asarray(r1.points)
    assert len(p) == SEEDS                           # all distinct, all returned
    tol = r1.info["distinct_tol"]
    for i in range(1, len(p)):
        assert grasp_distance(p[i], p[:i]).min() > tol
    # Its screening counts against the time budget: with a tiny budget the
    # pooled call stops after its first step, the default one after two.
    a = plan_contacts(pm, 3, model, num_seeds=SEEDS, steps=50, key=1, time_budget=1e-9)
    b = plan_contacts(pm, 3, model, num_seeds=SEEDS, steps=50, key=1, time_budget=1e-9, pool=16)
    assert a.info["steps_run"] == 2 and b.info["steps_run"] == 1
    assert b.info["pool_s"] > 0 and a.info["pool_s"] == 0
