"""Physics validation of grasps in MuJoCo MJX: batched disturbance tests.

A grasp is validated the way DexGraspNet (Wang et al., ICRA 2023) and
Get a Grip (Lum et al., 2024) validate theirs in Isaac Gym, but in MJX, on
the same accelerator and in one batch:

1. The object is a free rigid body whose collision geometry is the **convex
   hull** of the input mesh (``trimesh.Trimesh.convex_hull``). MuJoCo itself
   collides meshes through their convex hull, so a non-convex object is
   simulated as its hull; no convex decomposition is done here (a contact on
   a concave part of the surface lies inside the hull and is simulated as a
   slightly deeper initial squeeze).
2. Each contact ``(p_i, n_i)`` (``n_i`` points INTO the object, gqjax's
   convention) gets a fingertip sphere of radius ``r`` with three world-axis
   slide joints and three position actuators. The sphere starts just outside
   the surface at ``p_i - (r + gap) n_i`` and its set-point is
   ``p_i - r n_i + depth n_i``: the finger squeezes along the normal with a
   force of about ``kp * depth = squeeze * m g`` and resists tangential
   motion with the same stiffness ``kp``.

   Hand mode (``hand=``, :func:`build_hand_model`): the contacts are instead
   the planner's hand (:func:`gqjax.plan.plan_hand`) at its planned
   ``qpos``, fixed where its MJCF puts it, the object placed at the planned
   pose relative to the hand, the hand's collision geoms touching it. Each
   planned joint has a position actuator whose set-point is the planned
   value closed a little further, by ``tau_j / kp_j`` with ``tau = squeeze * m g * sum_i J_i^T
   n_i`` (``J_i`` the fingertip Jacobians at the plan): every finger presses
   on the object with about ``squeeze * m g`` along its contact normal.
   Limits: see :func:`simulate`.
3. Phase one (``squeeze_steps``) closes the fingers with no external load.
   Phase two (``disturb_steps``) is run six times from the squeezed state,
   each with a constant force ``disturbance * m g`` on the object's centre of
   mass along one of +x, -x, +y, -y, +z, -z (the peers' "gravity along six
   directions"; the model's own gravity is off, so the position-controlled
   fingers carry no load of their own).
4. A grasp succeeds when the squeeze moved the object's centre of mass
   less than ``max_displacement`` and turned it less than ``max_rotation``
   (radians) from its initial pose, and, in every direction, the disturbance
   moved and turned it less than the same thresholds from the squeezed pose
   by the end.

Everything runs as one jitted function vmapped over :class:`mujoco.mjx.Data`
(the MJX model is shared; only ``qpos``, ``ctrl`` and ``xfrc_applied``
differ between grasps). In hand mode the world is the hand's MJCF world, and
the six disturbance directions are the object frame's axes turned into it.

Host code (trimesh, MJCF assembly) builds the model; the simulation is traced.
"""

from __future__ import annotations

import functools
import time
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults
from gqjax.contacts import load_mesh
from gqjax.hands.kinematics import quat_to_mat

# --- protocol defaults (candidates for gqjax.defaults) -----------------------
# (The zero-normal and joint-lever thresholds live in gqjax.defaults.)
#: Gravity magnitude used to turn mass ratios into forces (m/s^2).
GRAVITY = 9.81
#: Disturbance force as a multiple of the object's weight (DexGraspNet: 1 g).
DISTURBANCE_RATIO = 1.0
#: Squeeze force per finger as a multiple of the object's weight.
SQUEEZE_RATIO = 3.0
#: Fingertip radius as a fraction of the hull's largest extent.
FINGERTIP_RADIUS_REL = 0.06
#: Set-point depth behind the surface as a fraction of the fingertip radius;
#: sets the finger stiffness kp = squeeze * m g / depth.
SQUEEZE_DEPTH_REL = 0.5
#: Initial clearance between fingertip and surface, fraction of the radius.
START_GAP_REL = 0.05
#: Success thresholds: centre-of-mass displacement as a fraction of the hull's
#: largest extent, and rotation (radians, ~10 degrees).
MAX_DISPLACEMENT_REL = 0.1
MAX_ROTATION = 0.1745
#: Fingertip mass as a fraction of the object mass (small, but heavy enough
#: that kp / m_f is resolved by the time step).
FINGER_MASS_REL = 0.2
#: Simulation time step (s) and the steps of each phase.
TIMESTEP = 0.002
SQUEEZE_STEPS = 100
DISTURB_STEPS = 150
#: Constraint-solver iterations (MJX Newton); a handful suffices for a few
#: contacts and keeps the batch fast.
SOLVER_ITERATIONS = 8
LS_ITERATIONS = 8
#: Contact softness: time constant as a multiple of the time step (MuJoCo's
#: stiffest stable choice is 2) and a stiff impedance. MuJoCo's default
#: (0.02 s, 0.9-0.95) lets a loaded frictional contact creep ~5 cm/s, which
#: would fail every grasp; these values cut the creep ~15x (CPU MuJoCo check
#: on a 10 cm box held antipodally under 1 g).
SOLREF_TIMESTEPS = 2.0
SOLIMP = (0.99, 0.999, 0.0005, 0.5, 2.0)
#: Object density (kg/m^3) used for the mass when none is given.
DENSITY = 1000.0
#: Parking distance of masked (inactive) fingertips, in hull extents.
PARK_DISTANCE_REL = 10.0

# --- hand mode (candidates for gqjax.defaults) ---------------------------------
#: Hand mode: how far past its planned contact each fingertip is commanded,
#: as a fraction of the hull's largest extent. It exceeds the planner's
#: touch tolerance (2 % of the size), so a tip left a little short of the
#: surface still closes onto it, and it sets the joint stiffness
#: kp_j = squeeze * m g * L_j^2 / depth (L_j: the joint's lever, the fastest
#: fingertip speed per unit joint speed at the hand's qpos0).
HAND_SQUEEZE_DEPTH_REL = 0.05
#: Hand geom types that collide with the object hull as they are (the
#: pairs with a mesh that MJX's collision driver implements). MJX has no
#: cylinder- or ellipsoid-mesh collision: those geoms touch the object
#: through massless spheres covering them (gqjax.hands.loader.geom_spheres,
#: the planner's own collision spheres) and keep their mass and inertia as
#: non-colliding geoms.
MESH_COLLIDING_GEOMS = ("mjGEOM_SPHERE", "mjGEOM_CAPSULE", "mjGEOM_BOX", "mjGEOM_MESH")
SPHERE_COVERED_GEOMS = ("mjGEOM_CYLINDER", "mjGEOM_ELLIPSOID")
#: Name of the object body added to a hand's model.
HAND_OBJECT = "gqjax_object"

#: The six disturbance directions, in the order of the result's columns.
DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
                      dtype=np.float64)


class ValidationResult(NamedTuple):
    """Per-grasp outcome of :func:`simulate` (numpy arrays, N grasps).

    Attributes:
      success: (N,) bool: the squeeze left the object in place (thresholds
        below) and it was held in all six directions.
      displacement: (N, 6) centre-of-mass displacement (m) at the end of each
        disturbance, from the squeezed pose (order of :data:`DIRECTIONS`).
      rotation: (N, 6) rotation angle (rad) at the end of each disturbance,
        from the squeezed pose.
      squeeze_displacement: (N,) displacement of the squeeze phase (from the
        initial pose).
      squeeze_rotation: (N,) rotation of the squeeze phase.
      held: (N, 6) bool, held in each direction (the squeeze not included).
      settings: dict of every setting used (forces, thresholds, steps, ...).
      wall_time: seconds for the call (model build and compile included).
    """

    success: np.ndarray
    displacement: np.ndarray
    rotation: np.ndarray
    squeeze_displacement: np.ndarray
    squeeze_rotation: np.ndarray
    held: np.ndarray
    settings: dict
    wall_time: float


# --- input handling -----------------------------------------------------------

def _as_grasps(grasps, mask):
    """(points (N,m,3), normals (N,m,3), mask (N,m)) float64/bool from the input."""
    if hasattr(grasps, "points") and hasattr(grasps, "normals"):
        points, normals = grasps.points, grasps.normals
    elif isinstance(grasps, (tuple, list)) and len(grasps) == 2:
        points, normals = grasps
    else:
        raise ValueError("grasps must have .points and .normals (e.g. a PlanResult) or be a "
                         "(points, normals) tuple")
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.ndim == 2:
        points, normals = points[None], normals[None] if normals.ndim == 2 else normals
    if points.ndim != 3 or points.shape[-1] != 3 or normals.shape != points.shape:
        raise ValueError(f"points and normals must both have shape (N, m, 3); got "
                         f"{points.shape} and {normals.shape}")
    if points.shape[0] == 0 or points.shape[1] == 0:
        raise ValueError(f"need at least one grasp with one contact, got {points.shape}")
    if mask is None:
        mask = np.ones(points.shape[:2], dtype=bool)
    else:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != points.shape[:2]:
            raise ValueError(f"mask must have shape {points.shape[:2]}, got {mask.shape}")
    if not (np.all(np.isfinite(points[mask])) and np.all(np.isfinite(normals[mask]))):
        raise ValueError("points and normals must be finite where the mask is set")
    norms = np.linalg.norm(normals, axis=-1)
    if np.any(norms[mask] < defaults.NORMAL_MIN):
        raise ValueError("every active contact needs a non-zero normal")
    normals = normals / np.where(norms > 0, norms, 1.0)[..., None]
    return points, normals, mask


def _positive(name, value):
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


# --- model -------------------------------------------------------------------

def _fmt(a) -> str:
    return " ".join(f"{x:.10g}" for x in np.ravel(a))


def _mjcf(hull, m: int, *, mass, friction, radius, kp, damping, finger_mass, timestep,
          iterations, ls_iterations, condim) -> str:
    # Pyramidal cones (MuJoCo's default): elliptic cones with these stiff
    # contacts diverged under a tangential load in the CPU check above.
    """MJCF text: a free object (hull mesh) and ``m`` slide-jointed fingertips."""
    fingers, actuators = [], []
    for i in range(m):
        joints = "".join(
            f'<joint name="f{i}{a}" type="slide" axis="{ax}" damping="{damping:.10g}"/>'
            for a, ax in zip("xyz", ("1 0 0", "0 1 0", "0 0 1")))
        fingers.append(
            f'<body name="finger{i}">{joints}'
            f'<geom type="sphere" size="{radius:.10g}" mass="{finger_mass:.10g}" '
            f'friction="{friction:.10g} 0.005 0.0001" condim="{condim}" contype="2" '
            f'conaffinity="1"/></body>')
        actuators.extend(
            f'<position joint="f{i}{a}" kp="{kp:.10g}" ctrllimited="false"/>' for a in "xyz")
    solref = f'solref="{SOLREF_TIMESTEPS * timestep:.10g} 1" solimp="{_fmt(SOLIMP)}"'
    fingers = [f.replace("<geom ", f"<geom {solref} ") for f in fingers]
    return f"""
<mujoco model="gqjax_validate">
  <compiler inertiafromgeom="true" boundmass="1e-9" boundinertia="1e-12"/>
  <option timestep="{timestep:.10g}" gravity="0 0 0" cone="pyramidal" iterations="{iterations}"
          ls_iterations="{ls_iterations}" integrator="Euler"/>
  <asset><mesh name="hull" vertex="{_fmt(hull.vertices)}" face="{_fmt(hull.faces.astype(int))}"/>
  </asset>
  <worldbody>
    <body name="object"><freejoint name="object"/>
      <geom type="mesh" mesh="hull" mass="{mass:.10g}" friction="{friction:.10g} 0.005 0.0001"
            condim="{condim}" contype="1" conaffinity="2" {solref}/>
    </body>
    {''.join(fingers)}
  </worldbody>
  <actuator>{''.join(actuators)}</actuator>
</mujoco>"""


def build_model(mesh, num_contacts: int, *, friction: float, mass: Optional[float] = None,
                fingertip_radius: Optional[float] = None, squeeze: float = SQUEEZE_RATIO,
                timestep: float = TIMESTEP, iterations: int = SOLVER_ITERATIONS,
                ls_iterations: int = LS_ITERATIONS, condim: int = 3):
    """The MuJoCo model of an object hull and ``num_contacts`` fingertips.

    Args:
      mesh: ``trimesh.Trimesh`` or path; its convex hull is the collision body.
      num_contacts: fingertips ``m``.
      friction: Coulomb coefficient (both object and fingertip geoms).
      mass: object mass in kg (default: hull volume x :data:`DENSITY`).
      fingertip_radius: sphere radius in m (default
        :data:`FINGERTIP_RADIUS_REL` x the hull's largest extent).
      squeeze: per-finger squeeze force in object weights.
      timestep, iterations, ls_iterations: MuJoCo options.
      condim: contact dimensionality (3: point contact with friction;
        4: adds torsional friction, the soft-finger model).

    Returns:
      ``(mujoco.MjModel, settings dict)``.
    """
    import mujoco

    tm = load_mesh(mesh)
    hull = tm.convex_hull
    extent = float(np.max(hull.extents))
    if not np.isfinite(extent) or extent <= 0:
        raise ValueError("mesh has a degenerate convex hull")
    mu = _positive("friction", friction)
    mass = float(hull.volume * DENSITY) if mass is None else _positive("mass", mass)
    radius = (FINGERTIP_RADIUS_REL * extent if fingertip_radius is None
              else _positive("fingertip_radius", fingertip_radius))
    squeeze = _positive("squeeze", squeeze)
    if condim not in (3, 4, 6):
        raise ValueError(f"condim must be 3, 4 or 6, got {condim}")
    depth = SQUEEZE_DEPTH_REL * radius
    weight = mass * GRAVITY
    kp = squeeze * weight / depth
    finger_mass = FINGER_MASS_REL * mass
    # Critical damping of each finger's position loop.
    damping = float(2.0 * np.sqrt(kp * finger_mass))
    xml = _mjcf(hull, num_contacts, mass=mass, friction=mu, radius=radius, kp=kp,
                damping=damping, finger_mass=finger_mass, timestep=timestep,
                iterations=int(iterations), ls_iterations=int(ls_iterations), condim=condim)
    model = mujoco.MjModel.from_xml_string(xml)
    settings = dict(friction=mu, mass=mass, weight=weight, fingertip_radius=radius,
                    squeeze_ratio=squeeze, squeeze_force=squeeze * weight, squeeze_depth=depth,
                    kp=kp, damping=damping, finger_mass=finger_mass, timestep=timestep,
                    solver_iterations=int(iterations), ls_iterations=int(ls_iterations),
                    condim=condim, cone="pyramidal",
                    solref=[SOLREF_TIMESTEPS * timestep, 1.0], solimp=list(SOLIMP),
                    hull_vertices=int(len(hull.vertices)), extent=extent,
                    object="convex hull (trimesh)", gravity_in_model=0.0)
    return model, settings


# --- hand model ------------------------------------------------------------------

def _hand_spec(hand):
    """A fresh, unedited ``mujoco.MjSpec`` of a :class:`gqjax.hands.Hand`.

    The hand's compiled model may have had its collisions switched off by the
    loader (kinematics only), so the spec is re-read from its source.
    """
    import mujoco

    from gqjax.hands import BUILTIN_HANDS, builtin_xml

    src = getattr(hand, "source", "")
    if src and src != "<string>":
        return mujoco.MjSpec.from_file(str(src))
    if getattr(hand, "name", None) in BUILTIN_HANDS:
        return mujoco.MjSpec.from_string(builtin_xml(hand.name))
    raise ValueError("hand mode needs the hand's MJCF: load the hand from a file path "
                     "(gqjax.hands.load_hand(path)) or use a built-in hand")


def build_hand_model(mesh, hand, *, friction: float, mass: Optional[float] = None,
                     squeeze: float = SQUEEZE_RATIO, timestep: float = TIMESTEP,
                     iterations: int = SOLVER_ITERATIONS, ls_iterations: int = LS_ITERATIONS,
                     condim: int = 3):
    """The MuJoCo model of a hand (fixed base) and a free object hull.

    The hand's MJCF is re-read and edited through ``mujoco.MjSpec``:

    * the hand stays where its MJCF puts it (the world is the MJCF's); the
      object hull is added as a free body, placed per grasp at the planned
      pose relative to the hand (:func:`_hand_initial_state`), so one model
      serves the batch;
    * hand geoms collide with the object only (not with each other); their
      friction, ``condim``, solref and solimp are the object's (MuJoCo would
      otherwise take the larger friction of the pair); spheres, capsules,
      boxes and meshes collide as they are, cylinders and ellipsoids through
      massless spheres covering them (:data:`SPHERE_COVERED_GEOMS`); other
      types are switched off and listed in the settings;
    * the hand's own actuators, keyframes, gravity and non-hand geoms are
      removed; every planned joint gets a position actuator of gain
      ``kp_j = squeeze * m g * L_j^2 / depth`` and critical joint damping
      ``2 sqrt(kp_j M_jj)`` (``M_jj``: joint inertia at ``qpos0``), where
      ``L_j`` is the joint's lever (largest fingertip speed per unit joint
      speed at ``qpos0``) and ``depth = HAND_SQUEEZE_DEPTH_REL * extent``.

    Args:
      mesh: ``trimesh.Trimesh`` or path; its convex hull is the object.
      hand: :class:`gqjax.hands.Hand` loaded from a file or a built-in.
      friction, mass, squeeze, timestep, iterations, ls_iterations, condim:
        as :func:`build_model`.

    Returns:
      ``(mujoco.MjModel, settings dict)``; settings hold ``kp`` and
      ``damping`` (J,) per planned joint, ``lever`` (J,) and the geoms
      excluded from contact.

    Raises:
      ValueError: bad settings, a hand without a usable MJCF source.
    """
    import mujoco

    from gqjax.hands.loader import geom_spheres

    tm = load_mesh(mesh)
    hull = tm.convex_hull
    extent = float(np.max(hull.extents))
    if not np.isfinite(extent) or extent <= 0:
        raise ValueError("mesh has a degenerate convex hull")
    mu = _positive("friction", friction)
    mass = float(hull.volume * DENSITY) if mass is None else _positive("mass", mass)
    squeeze = _positive("squeeze", squeeze)
    if condim not in (3, 4, 6):
        raise ValueError(f"condim must be 3, 4 or 6, got {condim}")
    weight = mass * GRAVITY
    force = squeeze * weight
    depth = HAND_SQUEEZE_DEPTH_REL * extent

    spec = _hand_spec(hand)
    root_name = hand.mj_model.body(int(hand.root_body)).name
    root = spec.body(root_name)
    if root is None:
        raise ValueError(f"hand root body {root_name!r} not found in the hand's MJCF")
    for a in list(spec.actuators):
        spec.delete(a)
    for k in list(spec.keys):
        spec.delete(k)
    for p in list(spec.pairs):
        spec.delete(p)
    for e in list(spec.excludes):
        spec.delete(e)
    # Sensors may refer to the deleted actuators; the protocol reads none.
    for x in list(spec.sensors):
        spec.delete(x)
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.timestep = timestep
    spec.option.iterations = int(iterations)
    spec.option.ls_iterations = int(ls_iterations)
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER

    # Which geoms belong to the hand: read from a compile of the spec as
    # loaded (bodies may be unnamed, so go by compiled ids).
    m0 = spec.compile()
    root_id = m0.body(root_name).id
    hand_geom = {g: int(m0.body_rootid[m0.geom_bodyid[g]]) == root_id for g in range(m0.ngeom)}
    solref = [SOLREF_TIMESTEPS * timestep, 1.0]
    colliding = {getattr(mujoco.mjtGeom, t) for t in MESH_COLLIDING_GEOMS}
    covered = {getattr(mujoco.mjtGeom, t) for t in SPHERE_COVERED_GEOMS}
    contact_geoms, excluded, sphere_geoms = [], [], []

    def make_contact(g):
        g.contype, g.conaffinity = 2, 1
        g.friction = [mu, 0.005, 0.0001]
        g.condim = condim
        g.solref = solref
        g.solimp = list(SOLIMP)

    # Ids are read before any geom is added (adding one resets them).
    for i, (g, gid) in enumerate([(g, int(g.id)) for g in spec.geoms]):
        g.margin = 0.0
        g.gap = 0.0
        in_hand = hand_geom.get(gid, False)
        if not (g.contype or g.conaffinity):
            continue
        name = g.name or f"geom{i}"
        if in_hand and g.type in colliding:
            make_contact(g)
            contact_geoms.append(name)
            continue
        g.contype, g.conaffinity = 0, 0
        if not in_hand:
            continue
        centres, radii = (geom_spheres(m0, gid) if g.type in covered
                          else (np.zeros((0, 3)), np.zeros(0)))
        if len(centres) == 0 or np.any(radii <= 0):
            excluded.append(name)
            continue
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m0.geom_quat[gid])
        local = np.asarray(m0.geom_pos[gid]) + centres @ R.reshape(3, 3).T
        for k, (c, r) in enumerate(zip(local, radii)):
            sg = g.parent.add_geom(name=f"gqjax_{name}_s{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                                   size=[float(r), 0, 0], pos=c.tolist(), density=0.0,
                                   group=g.group)
            make_contact(sg)
        sphere_geoms.append(name)
        contact_geoms.append(name)

    spec.add_mesh(name=HAND_OBJECT, uservert=np.asarray(hull.vertices, np.float64).ravel(),
                  userface=np.asarray(hull.faces, np.int32).ravel())
    obj = spec.worldbody.add_body(name=HAND_OBJECT)
    obj.add_freejoint(name=HAND_OBJECT)
    obj.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=HAND_OBJECT, mass=mass,
                 friction=[mu, 0.005, 0.0001], condim=condim, contype=1, conaffinity=2,
                 solref=solref, solimp=list(SOLIMP))

    names = list(hand.joint_names)
    for j in names:
        spec.add_actuator(name=f"gqjax_{j}", target=j,
                          trntype=mujoco.mjtTrn.mjTRN_JOINT).set_to_position(kp=1.0)
    model = spec.compile()

    # Levers at qpos0: fingertip speed per joint speed.
    data = mujoco.MjData(model)
    data.qpos[:len(hand.qpos0)] = hand.qpos0
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    jids = [model.joint(j).id for j in names]
    dofs = np.asarray([model.jnt_dofadr[j] for j in jids], np.int64)
    lever = np.zeros(len(names))
    jacp = np.zeros((3, model.nv))
    for t in hand.tip_names:
        mujoco.mj_jacSite(model, data, jacp, None, model.site(t).id)
        lever = np.maximum(lever, np.linalg.norm(jacp[:, dofs], axis=0))
    moving = lever > defaults.LEVER_MIN
    fallback = float(np.max(lever)) if np.any(moving) else 1.0
    lever = np.where(moving, lever, fallback)
    kp = force * lever ** 2 / depth
    mujoco.mj_setConst(model, data)
    damping = 2.0 * np.sqrt(kp * np.asarray(model.dof_M0[dofs], np.float64))
    for a, j, k, c in zip(spec.actuators, names, kp, damping):
        a.set_to_position(kp=float(k))
        # MuJoCo 4 stores damping as (linear, polynomial terms); keep it linear.
        jd = np.zeros_like(np.asarray(spec.joint(j).damping, np.float64))
        jd.reshape(-1)[0] = c
        spec.joint(j).damping = jd if jd.ndim else float(c)
    model = spec.compile()
    if model.nq != hand.mj_model.nq + 7:
        raise ValueError("the hand's MJCF does not match the loaded hand (qpos size differs)")

    settings = dict(mode="hand", hand=getattr(hand, "name", "hand"), friction=mu, mass=mass,
                    weight=weight, squeeze_ratio=squeeze, squeeze_force=force,
                    squeeze_depth=depth, joints=names, lever=lever.tolist(), kp=kp.tolist(),
                    damping=damping.tolist(), contact_geoms=contact_geoms,
                    excluded_geoms=excluded, sphere_covered_geoms=sphere_geoms, timestep=timestep,
                    solver_iterations=int(iterations), ls_iterations=int(ls_iterations),
                    condim=condim, cone="pyramidal", solref=solref, solimp=list(SOLIMP),
                    hull_vertices=int(len(hull.vertices)), extent=extent,
                    object="convex hull (trimesh)", gravity_in_model=0.0)
    return model, settings


def _as_hand_grasps(grasps, hand, mask):
    """(qpos (N, nq_h), wrist_pos (N, 3), wrist_quat (N, 4), normals (N, m, 3), mask (N, m))."""
    need = ("qpos", "wrist_pos", "wrist_quat", "normals")
    if not all(hasattr(grasps, a) for a in need):
        raise ValueError("with hand=..., grasps must have .qpos, .wrist_pos, .wrist_quat and "
                         ".normals (e.g. a gqjax.plan.HandPlanResult)")
    qpos, pos, quat, normals = (np.asarray(getattr(grasps, a), np.float64) for a in need)
    if qpos.ndim == 1:
        qpos, pos, quat, normals = qpos[None], pos[None], quat[None], normals[None]
    n, m, nq = len(qpos), hand.num_fingertips, hand.mj_model.nq
    if n == 0:
        raise ValueError("need at least one grasp")
    for name, a, shape in (("qpos", qpos, (n, nq)), ("wrist_pos", pos, (n, 3)),
                           ("wrist_quat", quat, (n, 4)), ("normals", normals, (n, m, 3))):
        if a.shape != shape:
            raise ValueError(f"{name} must have shape {shape} for this hand, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite")
    qn = np.linalg.norm(quat, axis=1)
    if np.any(qn < defaults.NORMAL_MIN):
        raise ValueError("wrist_quat must be non-zero")
    if mask is None:
        mask = np.ones((n, m), dtype=bool)
    else:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (n, m):
            raise ValueError(f"mask must have shape {(n, m)}, got {mask.shape}")
    nn = np.linalg.norm(normals, axis=-1)
    if np.any(nn[mask] < defaults.NORMAL_MIN):
        raise ValueError("every active contact needs a non-zero normal")
    normals = normals / np.where(nn > 0, nn, 1.0)[..., None]
    return qpos, pos, quat / qn[:, None], normals, mask


def _hand_initial_state(model, hand, settings, qpos, pos, quat, normals, mask, rng,
                        position_noise):
    """Per-grasp ``mjx.Data`` fields and object rotations (host numpy), hand mode.

    The simulation world is the hand's MJCF world: the hand stays where its
    MJCF puts it and the object starts at the planned relative pose. With
    ``(p0, R0)`` the hand frame (the root body at ``qpos0``) and
    ``(t_w, R_w)`` the wrist pose (the hand frame in the object frame), the
    object frame sits at ``R_o = R0 R_w^T``, ``p_o = p0 - R_o t_w``, the
    planner's map ``x_obj = R_w R0^T (x - p0) + t_w`` inverted.

    (MJX applies mocap poses after its kinematic tree pass, so the children
    of a mocap body would not follow a per-grasp wrist pose; moving the free
    object instead needs no mocap.)

    Each planned joint's set-point is its planned value plus
    ``tau_j / kp_j`` with ``tau = f sum_i J_i^T n_i`` (``J_i``: fingertip
    ``i``'s position Jacobian at the planned configuration, ``n_i`` its
    inward contact normal, ``f`` the squeeze force): the joint torques that
    would push every tip into the object along its normal with force ``f``.

    Returns:
      ``(state, R_o)``: ``state`` a dict of ``qpos`` (N, nq) and ``ctrl``
      (N, nu); ``R_o`` (N, 3, 3) the object frames' rotations in the world.
    """
    import mujoco

    n = len(qpos)
    nq_h = qpos.shape[1]
    if position_noise > 0:
        pos = pos + rng.normal(scale=position_noise, size=pos.shape)
    names = settings["joints"]
    dofs = np.asarray([model.jnt_dofadr[model.joint(j).id] for j in names], np.int64)
    acts = [model.actuator(f"gqjax_{j}").id for j in names]
    qadr = np.asarray([model.jnt_qposadr[model.joint(j).id] for j in names], np.int64)
    tips = [model.site(t).id for t in hand.tip_names]
    kp = np.asarray(settings["kp"])
    obj_qadr = int(model.jnt_qposadr[model.joint(HAND_OBJECT).id])
    p0 = np.asarray(hand.root_pos, np.float64)
    R0 = np.asarray(hand.root_mat, np.float64)
    full = np.zeros((n, model.nq))
    ctrl = np.zeros((n, model.nu))
    rot = np.zeros((n, 3, 3))
    data = mujoco.MjData(model)
    jacp = np.zeros((3, model.nv))
    Rw = np.zeros(9)
    qo = np.zeros(4)
    for s in range(n):
        mujoco.mju_quat2Mat(Rw, quat[s])
        Ro = R0 @ Rw.reshape(3, 3).T
        mujoco.mju_mat2Quat(qo, Ro.reshape(9))
        q = np.zeros(model.nq)
        q[:nq_h] = qpos[s]
        q[obj_qadr:obj_qadr + 3] = p0 - Ro @ pos[s]
        q[obj_qadr + 3:obj_qadr + 7] = qo
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        tau = np.zeros(len(names))
        for i, sid in enumerate(tips):
            if mask[s, i]:
                mujoco.mj_jacSite(model, data, jacp, None, sid)
                tau += (Ro @ normals[s, i]) @ jacp[:, dofs]
        full[s] = q
        rot[s] = Ro
        ctrl[s, acts] = q[qadr] + settings["squeeze_force"] * tau / kp
    return dict(qpos=full, ctrl=ctrl), rot


# --- simulation (traced) -------------------------------------------------------

def _quat_angle(q, q0):
    """Rotation angle between unit quaternions ``q`` (4,) and ``q0`` (4,)."""
    c = jnp.clip(jnp.abs(jnp.dot(q, q0)), 0.0, 1.0)
    return 2.0 * jnp.arccos(c)


def _run_one(mx, d0, state, force, *, obj_body, obj_qadr, squeeze_steps, disturb_steps):
    """Squeeze, then one constant disturbance, for ONE grasp and direction.

    Both phases run in a single ``lax.scan`` over one traced ``mjx.step`` (the
    force is switched on at ``squeeze_steps``): one step trace instead of two
    halves the compile time, at the price of repeating the squeeze phase for
    each direction.

    Args:
      mx: ``mjx.Model``; d0: ``mjx.Data`` template.
      state: dict of the grasp's ``mjx.Data`` fields: ``qpos`` (nq,) initial
        configuration (the object's free joint anywhere) and ``ctrl`` (nu,)
        actuator set-points.
      force: (3,) disturbance force on the object's centre of mass.

    Returns:
      (disp (), rot (), squeeze_disp (), squeeze_rot (), finite ()): the
      disturbance's displacement/rotation from the squeezed pose, the
      squeeze's from the initial pose, and whether the state stayed finite.
    """
    from mujoco import mjx

    # The initial centre of mass from the free joint and the model's
    # body_ipos (the object body is a child of the world; saves tracing a
    # separate mjx.forward).
    d = d0.replace(**state)
    quat0 = state["qpos"][obj_qadr + 3:obj_qadr + 7]
    com0 = state["qpos"][obj_qadr:obj_qadr + 3] + quat_to_mat(quat0) @ mx.body_ipos[obj_body]
    zero = jnp.zeros_like(d.xfrc_applied)
    loaded = zero.at[obj_body, :3].set(force)

    def pose(d, com_ref, quat_ref):
        return (jnp.linalg.norm(d.xipos[obj_body] - com_ref),
                _quat_angle(d.qpos[obj_qadr + 3:obj_qadr + 7], quat_ref))

    def step(carry, t):
        d, ref = carry
        # Keep the squeezed pose, just before the load comes on: the
        # disturbance is judged from there.
        now = (d.xipos[obj_body], d.qpos[obj_qadr + 3:obj_qadr + 7])
        ref = jax.tree_util.tree_map(lambda a, b: jnp.where(t == squeeze_steps, a, b), now, ref)
        d = d.replace(xfrc_applied=jnp.where(t >= squeeze_steps, loaded, zero))
        return (mjx.step(mx, d), ref), None

    init = (d, (com0, quat0))
    (d, (com_s, quat_s)), _ = jax.lax.scan(step, init, jnp.arange(squeeze_steps + disturb_steps))
    disp, rot = pose(d, com_s, quat_s)
    s_disp, s_rot = pose_of(com_s, quat_s, com0, quat0)
    return disp, rot, s_disp, s_rot, jnp.all(jnp.isfinite(d.qpos))


def pose_of(com, quat, com0, quat0):
    """Displacement () and rotation angle () of pose (com, quat) from (com0, quat0)."""
    return jnp.linalg.norm(com - com0), _quat_angle(quat, quat0)


@functools.partial(jax.jit, static_argnames=("obj_body", "obj_qadr", "squeeze_steps",
                                             "disturb_steps"))
def _simulate_batch(mx, d0, state, forces, *, obj_body, obj_qadr, squeeze_steps,
                    disturb_steps):
    """:func:`_run_one` vmapped over grasps: state leaves (B, ...), forces (B, 6, 3).

    The model is an argument (not a closure) so that every call with the same
    shapes and options reuses one compiled program.
    """
    one = functools.partial(_run_one, obj_body=obj_body, obj_qadr=obj_qadr,
                            squeeze_steps=squeeze_steps, disturb_steps=disturb_steps)
    per_dir = jax.vmap(one, in_axes=(None, None, None, 0))
    disp, rot, s_disp, s_rot, fin = jax.vmap(per_dir, in_axes=(None, None, 0, 0))(
        mx, d0, state, forces)
    return disp, rot, s_disp[:, 0], s_rot[:, 0], jnp.all(fin, axis=1)


def _initial_state(points, normals, mask, settings, rng, position_noise):
    """qpos (N, nq) and ctrl (N, nu) for every grasp (host numpy)."""
    n, m, _ = points.shape
    r = settings["fingertip_radius"]
    gap = START_GAP_REL * r
    depth = settings["squeeze_depth"]
    if position_noise > 0:
        points = points + rng.normal(scale=position_noise, size=points.shape)
    start = points - (r + gap) * normals
    target = points - r * normals + depth * normals
    # Masked fingertips are parked far away and held there.
    park = np.broadcast_to((PARK_DISTANCE_REL * settings["extent"]
                            * (1.0 + np.arange(m, dtype=np.float64)))[None, :, None], (1, m, 3))
    start = np.where(mask[..., None], start, park)
    target = np.where(mask[..., None], target, park)
    obj = np.tile(np.array([0.0, 0, 0, 1, 0, 0, 0]), (n, 1))
    qpos = np.concatenate([obj, start.reshape(n, 3 * m)], axis=1)
    ctrl = target.reshape(n, 3 * m)
    return dict(qpos=qpos, ctrl=ctrl)


def simulate(mesh, grasps, *, hand=None, friction: float, mask=None, mass: Optional[float] = None,
             fingertip_radius: Optional[float] = None, squeeze: float = SQUEEZE_RATIO,
             disturbance: float = DISTURBANCE_RATIO, max_displacement: Optional[float] = None,
             max_rotation: float = MAX_ROTATION, squeeze_steps: int = SQUEEZE_STEPS,
             disturb_steps: int = DISTURB_STEPS, timestep: float = TIMESTEP,
             iterations: int = SOLVER_ITERATIONS, ls_iterations: int = LS_ITERATIONS,
             condim: int = 3, position_noise: float = 0.0, seed: int = 0,
             batch_size: Optional[int] = None) -> ValidationResult:
    """Simulate each grasp under six disturbances in MJX (see the module doc).

    Two contact models share the protocol (squeeze, six disturbances, the
    success thresholds) and the batched MJX program:

    * ``hand=None``: fingertip spheres, one per contact, position-controlled
      to squeeze along the contact normals (module doc, item 2).
    * ``hand=`` a :class:`gqjax.hands.Hand`: the hand itself at its planned
      configuration (:func:`build_hand_model`). The hand's base is fixed and
      the object starts at the planned pose relative to it (the planned
      wrist pose, inverted); its collision geoms touch the object (spheres,
      capsules, boxes and meshes as they are; cylinders and ellipsoids
      through spheres covering them, see :data:`MESH_COLLIDING_GEOMS`); the
      six disturbances act along the object frame's axes; every planned
      joint is held by a position actuator whose set-point is the planned
      value closed a little further, by ``tau_j / kp_j`` with ``tau = f sum_i J_i^T n_i``
      (fingertip Jacobians ``J_i`` at the plan, inward normals ``n_i``,
      squeeze force ``f = squeeze * m g``), so each finger presses on the
      object with about ``f`` and a tip that stopped short of the surface
      (within ``HAND_SQUEEZE_DEPTH_REL`` of the extent) still closes onto
      it. Limits of the hand mode: the base (wrist) is rigidly fixed, i.e.
      an ideal arm; joint limits, fixed tendons and equality constraints of
      the MJCF are kept, its own actuators and sensors are replaced or
      dropped, self-collisions between fingers are off, geoms of types
      with no sphere cover are left out of contact (listed in
      ``settings["excluded_geoms"]``); the hand's friction is the
      ``friction`` given, not the MJCF's; the model has no gravity (the
      disturbance stands for it); the equal per-finger squeeze pushes an
      unbalanced grasp (normals not summing to about zero) off, as in the
      fingertip mode; only the built-in hands are tested in simulation
      (the Shadow Hand builds and loads into MJX, untested beyond that).

    Args:
      mesh: ``trimesh.Trimesh`` or mesh path (metres). The object simulated is
        its convex hull.
      grasps: fingertip mode: an object with ``.points`` and ``.normals``
        (both (N, m, 3); e.g. :class:`gqjax.plan.PlanResult`) or a tuple
        ``(points, normals)``; normals point INTO the object; a single grasp
        (m, 3) is accepted as N = 1. Hand mode: an object with ``.qpos``
        (N, nq) hand configurations, ``.wrist_pos`` (N, 3),
        ``.wrist_quat`` (N, 4) (the hand frame in the object frame) and
        ``.normals`` (N, m, 3) at the m fingertips, e.g.
        :class:`gqjax.plan.HandPlanResult`.
      hand: ``None`` (fingertip spheres) or the :class:`gqjax.hands.Hand`
        the grasps were planned with (loaded from a file, or a built-in).
      friction: Coulomb coefficient of every contact.
      mask: optional (N, m) bool; fingertip mode: unset contacts get no
        fingertip; hand mode: unset fingertips do not add to the squeeze.
      mass: object mass (kg); default hull volume x :data:`DENSITY`.
      fingertip_radius: sphere radius (m); default a fraction of the extent
        (fingertip mode only).
      squeeze: squeeze force per finger, in object weights.
      disturbance: disturbance force, in object weights.
      max_displacement: success threshold on the centre-of-mass displacement
        (m); default :data:`MAX_DISPLACEMENT_REL` x the hull's largest extent.
      max_rotation: success threshold on rotation (rad).
      squeeze_steps, disturb_steps, timestep: the protocol's time line.
      iterations, ls_iterations: MJX constraint-solver iterations.
      condim: 3 (frictional point contact) or 4 (plus torsional friction).
      position_noise: std (m) of Gaussian noise added to the contact points
        (fingertip mode) or to the wrist position (hand mode) before the
        simulation (0: none); drawn from ``seed``.
      seed: seed of that noise; results are deterministic for a fixed seed.
      batch_size: grasps per device batch (default: all at once). Fixed
        batches are padded, so every batch reuses one compiled program.

    The simulation runs in JAX's default float precision (float32, or
    float64 with ``jax_enable_x64``), which is what ``mjx.put_model`` gives;
    MJX does not support mixing the two.

    Returns:
      :class:`ValidationResult`.

    Raises:
      ValueError: malformed grasps, non-positive settings, a hand without a
        usable MJCF.
    """
    from mujoco import mjx

    t0 = time.perf_counter()
    disturbance = _positive("disturbance", disturbance)
    max_rotation = _positive("max_rotation", max_rotation)
    for name, v in (("squeeze_steps", squeeze_steps), ("disturb_steps", disturb_steps)):
        if int(v) != v or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v}")
    if position_noise < 0:
        raise ValueError(f"position_noise must be >= 0, got {position_noise}")
    timestep = _positive("timestep", timestep)
    rng = np.random.default_rng(seed)
    if hand is None:
        points, normals, mask = _as_grasps(grasps, mask)
        n, m, _ = points.shape
        mj_model, settings = build_model(mesh, m, friction=friction, mass=mass,
                                         fingertip_radius=fingertip_radius, squeeze=squeeze,
                                         timestep=timestep, iterations=iterations,
                                         ls_iterations=ls_iterations, condim=condim)
        state = _initial_state(points, normals, mask, settings, rng, float(position_noise))
        rot_obj = np.broadcast_to(np.eye(3), (n, 3, 3))
        obj_name = "object"
    else:
        from gqjax.hands import Hand

        if not isinstance(hand, Hand):
            raise ValueError(f"hand must be a gqjax.hands.Hand, got {type(hand).__name__}")
        if fingertip_radius is not None:
            raise ValueError("fingertip_radius applies to fingertip spheres (hand=None) only")
        qpos, wpos, wquat, normals, mask = _as_hand_grasps(grasps, hand, mask)
        n, m = mask.shape
        mj_model, settings = build_hand_model(mesh, hand, friction=friction, mass=mass,
                                              squeeze=squeeze, timestep=timestep,
                                              iterations=iterations,
                                              ls_iterations=ls_iterations, condim=condim)
        state, rot_obj = _hand_initial_state(mj_model, hand, settings, qpos, wpos, wquat,
                                             normals, mask, rng, float(position_noise))
        obj_name = HAND_OBJECT
    max_disp = (MAX_DISPLACEMENT_REL * settings["extent"] if max_displacement is None
                else _positive("max_displacement", max_displacement))
    # The six directions are the object frame's axes (the world's in
    # fingertip mode): (N, 6, 3) world forces.
    state["forces"] = np.einsum("nij,dj->ndi", rot_obj, DIRECTIONS) * (
        disturbance * settings["weight"])

    mx = mjx.put_model(mj_model)
    d0 = mjx.make_data(mx)
    dtype = d0.qpos.dtype
    obj_body = mj_model.body(obj_name).id
    obj_qadr = int(mj_model.jnt_qposadr[mj_model.joint(obj_name).id])
    fn = functools.partial(_simulate_batch, mx, d0, obj_body=obj_body, obj_qadr=obj_qadr,
                           squeeze_steps=int(squeeze_steps), disturb_steps=int(disturb_steps))

    bs = n if batch_size is None else max(1, int(batch_size))
    outs = []
    for start in range(0, n, bs):
        chunk = {k: v[start:start + bs] for k, v in state.items()}
        pad = bs - len(chunk["qpos"])
        if pad:
            chunk = {k: np.concatenate([v, np.repeat(v[-1:], pad, 0)]) for k, v in chunk.items()}
        forces = chunk.pop("forces")
        res = fn({k: jnp.asarray(v, dtype) for k, v in chunk.items()},
                 jnp.asarray(forces, dtype))
        outs.append([np.asarray(x)[:bs - pad] for x in res])
    disp, rot, s_disp, s_rot, finite = (np.concatenate(x) for x in zip(*outs))
    # A simulation that blew up (non-finite state) counts as a failure.
    disp = np.where(finite[:, None], disp, np.inf).astype(np.float64)
    rot = np.where(finite[:, None], rot, np.pi).astype(np.float64)
    s_disp = np.where(finite, s_disp, np.inf).astype(np.float64)
    s_rot = np.where(finite, s_rot, np.pi).astype(np.float64)
    squeezed = (s_disp < max_disp) & (s_rot < max_rotation)
    held = (disp < max_disp) & (rot < max_rotation)
    success = squeezed & np.all(held, axis=1) & np.any(mask, axis=1)
    settings.update(disturbance_ratio=disturbance,
                    disturbance_force=disturbance * settings["weight"], max_displacement=max_disp, max_rotation=max_rotation,
                    squeeze_steps=int(squeeze_steps), disturb_steps=int(disturb_steps),
                    directions=DIRECTIONS.tolist(), position_noise=float(position_noise),
                    seed=int(seed), dtype=str(dtype), num_grasps=n, num_contacts=m,
                    reference="squeeze: initial pose; disturbance: squeezed pose")
    if hand is None:
        settings.update(mode="fingertips", start_gap=START_GAP_REL * settings["fingertip_radius"])
    return ValidationResult(success=success, displacement=disp, rotation=rot,
                            squeeze_displacement=s_disp, squeeze_rotation=s_rot, held=held,
                            settings=settings, wall_time=time.perf_counter() - t0)
