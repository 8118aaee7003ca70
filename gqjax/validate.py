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
differ between grasps).

Host code (trimesh, MJCF assembly) builds the model; the simulation is traced.
"""

from __future__ import annotations

import functools
import time
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax.contacts import load_mesh

# --- protocol defaults (candidates for gqjax.defaults) -----------------------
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
#: Shortest normal accepted as a direction (shorter: "zero normal" error).
NORMAL_MIN = 1e-12
#: Parking distance of masked (inactive) fingertips, in hull extents.
PARK_DISTANCE_REL = 10.0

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
    if np.any(norms[mask] < NORMAL_MIN):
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


# --- simulation (traced) -------------------------------------------------------

def _quat_angle(q, q0):
    """Rotation angle between unit quaternions ``q`` (4,) and ``q0`` (4,)."""
    c = jnp.clip(jnp.abs(jnp.dot(q, q0)), 0.0, 1.0)
    return 2.0 * jnp.arccos(c)


def _run_one(mx, d0, qpos, ctrl, force, *, obj_body, obj_qadr, squeeze_steps, disturb_steps):
    """Squeeze, then one constant disturbance, for ONE grasp and direction.

    Both phases run in a single ``lax.scan`` over one traced ``mjx.step`` (the
    force is switched on at ``squeeze_steps``): one step trace instead of two
    halves the compile time, at the price of repeating the squeeze phase for
    each direction.

    Args:
      mx: ``mjx.Model``; d0: ``mjx.Data`` template.
      qpos: (nq,) initial configuration; ctrl: (nu,) fingertip set-points.
      force: (3,) disturbance force on the object's centre of mass.

    Returns:
      (disp (), rot (), squeeze_disp (), squeeze_rot (), finite ()): the
      disturbance's displacement/rotation from the squeezed pose, the
      squeeze's from the initial pose, and whether the state stayed finite.
    """
    from mujoco import mjx

    # The object starts at the identity pose, so its centre of mass is the
    # model's body_ipos (saves tracing a separate mjx.forward).
    d = d0.replace(qpos=qpos, ctrl=ctrl)
    com0 = mx.body_ipos[obj_body]
    quat0 = qpos[obj_qadr + 3:obj_qadr + 7]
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
def _simulate_batch(mx, d0, qpos, ctrl, forces, *, obj_body, obj_qadr, squeeze_steps,
                    disturb_steps):
    """:func:`_run_one` vmapped over grasps: qpos (B, nq), ctrl (B, nu), forces (6, 3).

    The model is an argument (not a closure) so that every call with the same
    shapes and options reuses one compiled program.
    """
    one = functools.partial(_run_one, obj_body=obj_body, obj_qadr=obj_qadr,
                            squeeze_steps=squeeze_steps, disturb_steps=disturb_steps)
    per_dir = jax.vmap(one, in_axes=(None, None, None, None, 0))
    disp, rot, s_disp, s_rot, fin = jax.vmap(per_dir, in_axes=(None, None, 0, 0, None))(
        mx, d0, qpos, ctrl, forces)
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
    return qpos, ctrl


def simulate(mesh, grasps, *, hand=None, friction: float, mask=None, mass: Optional[float] = None,
             fingertip_radius: Optional[float] = None, squeeze: float = SQUEEZE_RATIO,
             disturbance: float = DISTURBANCE_RATIO, max_displacement: Optional[float] = None,
             max_rotation: float = MAX_ROTATION, squeeze_steps: int = SQUEEZE_STEPS,
             disturb_steps: int = DISTURB_STEPS, timestep: float = TIMESTEP,
             iterations: int = SOLVER_ITERATIONS, ls_iterations: int = LS_ITERATIONS,
             condim: int = 3, position_noise: float = 0.0, seed: int = 0,
             batch_size: Optional[int] = None) -> ValidationResult:
    """Simulate each grasp under six disturbances in MJX (see the module doc).

    Args:
      mesh: ``trimesh.Trimesh`` or mesh path (metres). The object simulated is
        its convex hull.
      grasps: either an object with ``.points`` and ``.normals`` (both
        (N, m, 3); e.g. :class:`gqjax.plan.PlanResult`) or a tuple
        ``(points, normals)``. Normals point INTO the object. A single grasp
        (m, 3) is accepted as N = 1.
      hand: must be ``None`` (fingertip spheres). Hand models are not
        simulated yet; passing one raises ``NotImplementedError``.
      friction: Coulomb coefficient of every contact.
      mask: optional (N, m) bool; unset contacts get no fingertip.
      mass: object mass (kg); default hull volume x :data:`DENSITY`.
      fingertip_radius: sphere radius (m); default a fraction of the extent.
      squeeze: squeeze force per finger, in object weights.
      disturbance: disturbance force, in object weights.
      max_displacement: success threshold on the centre-of-mass displacement
        (m); default :data:`MAX_DISPLACEMENT_REL` x the hull's largest extent.
      max_rotation: success threshold on rotation (rad).
      squeeze_steps, disturb_steps, timestep: the protocol's time line.
      iterations, ls_iterations: MJX constraint-solver iterations.
      condim: 3 (frictional point contact) or 4 (plus torsional friction).
      position_noise: std (m) of Gaussian noise added to contact points
        before placing fingertips (0: none); drawn from ``seed``.
      seed: seed of that noise; results are deterministic for a fixed seed.
      batch_size: grasps per device batch (default: all at once). Fixed
        batches are padded, so every batch reuses one compiled program.

    The simulation runs in JAX's default float precision (float32, or
    float64 with ``jax_enable_x64``), which is what ``mjx.put_model`` gives;
    MJX does not support mixing the two.

    Returns:
      :class:`ValidationResult`.

    Raises:
      ValueError: malformed grasps, non-positive settings.
      NotImplementedError: ``hand`` is not ``None``.
    """
    from mujoco import mjx

    t0 = time.perf_counter()
    if hand is not None:
        raise NotImplementedError("simulate(hand=...) is not implemented yet: validate the "
                                  "hand's contacts (result.points, result.normals) with "
                                  "fingertip spheres (hand=None)")
    points, normals, mask = _as_grasps(grasps, mask)
    disturbance = _positive("disturbance", disturbance)
    max_rotation = _positive("max_rotation", max_rotation)
    for name, v in (("squeeze_steps", squeeze_steps), ("disturb_steps", disturb_steps)):
        if int(v) != v or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v}")
    if position_noise < 0:
        raise ValueError(f"position_noise must be >= 0, got {position_noise}")
    n, m, _ = points.shape
    mj_model, settings = build_model(mesh, m, friction=friction, mass=mass,
                                     fingertip_radius=fingertip_radius, squeeze=squeeze,
                                     timestep=_positive("timestep", timestep),
                                     iterations=iterations, ls_iterations=ls_iterations,
                                     condim=condim)
    max_disp = (MAX_DISPLACEMENT_REL * settings["extent"] if max_displacement is None
                else _positive("max_displacement", max_displacement))
    rng = np.random.default_rng(seed)
    qpos, ctrl = _initial_state(points, normals, mask, settings, rng, float(position_noise))
    forces = DIRECTIONS * disturbance * settings["weight"]

    mx = mjx.put_model(mj_model)
    d0 = mjx.make_data(mx)
    dtype = d0.qpos.dtype
    obj_body = mj_model.body("object").id
    obj_qadr = int(mj_model.jnt_qposadr[mj_model.joint("object").id])
    fn = functools.partial(_simulate_batch, mx, d0, obj_body=obj_body, obj_qadr=obj_qadr,
                           squeeze_steps=int(squeeze_steps), disturb_steps=int(disturb_steps))

    bs = n if batch_size is None else max(1, int(batch_size))
    outs = []
    for start in range(0, n, bs):
        q, c = qpos[start:start + bs], ctrl[start:start + bs]
        pad = bs - len(q)
        if pad:
            q = np.concatenate([q, np.repeat(q[-1:], pad, 0)])
            c = np.concatenate([c, np.repeat(c[-1:], pad, 0)])
        res = fn(jnp.asarray(q, dtype), jnp.asarray(c, dtype), jnp.asarray(forces, dtype))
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
    settings.update(disturbance_ratio=disturbance, disturbance_force=disturbance * settings["weight"],
                    max_displacement=max_disp, max_rotation=max_rotation,
                    squeeze_steps=int(squeeze_steps), disturb_steps=int(disturb_steps),
                    directions=DIRECTIONS.tolist(), position_noise=float(position_noise),
                    seed=int(seed), dtype=str(dtype), num_grasps=n, num_contacts=m,
                    reference="squeeze: initial pose; disturbance: squeezed pose", start_gap=START_GAP_REL * settings["fingertip_radius"])
    return ValidationResult(success=success, displacement=disp, rotation=rot,
                            squeeze_displacement=s_disp, squeeze_rotation=s_rot, held=held,
                            settings=settings, wall_time=time.perf_counter() - t0)
