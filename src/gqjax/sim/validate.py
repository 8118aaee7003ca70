"""Physics validation of grasps in MuJoCo MJX: batched disturbance tests.

A grasp is validated the way DexGraspNet (Wang et al., ICRA 2023) and Get a
Grip (Lum et al., 2024) validate theirs in Isaac Gym -- squeeze, then "gravity"
along six directions -- but in MJX, on the accelerator, in one batch, with a
squeeze that is in equilibrium for the grasp.

The protocol (defaults; every value used is in ``ValidationResult.settings``
and printed by ``gqjax validate``; the numbers live in :mod:`gqjax.defaults`,
section "Validation protocol"):

1. **Object.** A free rigid body whose collision geometry is the **convex
   hull** of the mesh (``trimesh.Trimesh.convex_hull``; MuJoCo collides
   meshes through their hull anyway, no convex decomposition is done), of
   mass ``hull volume x 1000 kg/m^3`` unless ``mass=`` is given. The
   model has no gravity: the disturbance stands for it.
2. **Fingers.** Fingertip mode: one sphere per contact ``(p_i, n_i)`` (``n_i``
   points INTO the object), radius 6 % of the hull's largest extent, mass
   0.2 x the object's, on three world-axis slide joints with position
   actuators of stiffness ``kp`` and critical damping. It starts touching
   the surface, at ``p_i - r n_i``. Hand mode: the hand's
   MJCF at its planned configuration, base fixed (an ideal arm), every
   planned joint's inertia raised to at least 0.2 x the object's mass at
   its lever (armature, so that the 2 ms step resolves light finger links),
   see :func:`simulate` and :func:`build_hand_model`.
3. **Squeeze** (``squeeze_mode``):

   * ``"balanced"`` (default): contact forces ``f_i`` in equilibrium for the
     grasp, ``sum_i f_i = 0`` and ``sum_i p_i x f_i = 0``, from the grasp's
     own wrench set: :func:`balanced_squeeze`, a small LP per grasp (batched,
     JAX, float64): non-negative weights on the 8 edges of a pyramid
     inscribed in each contact's Coulomb friction cone (with pyramidal cones,
     ``cone="pyramidal"``: the 4 edges ``n +- mu t1``, ``n +- mu t2`` of
     MJX's own pyramid in the contact frame it builds), zero net wrench,
     every finger's normal force at most the strongest's, maximising the
     weakest finger's normal force and friction margin
     (``squeeze_objective="finger"``; ``"edge"``, the objective before:
     unit total normal force, maximising the least edge weight); scaled so
     the strongest finger presses with ``F = squeeze x m g`` (3 m g). A grasp
     with no balanced squeeze (no equilibrium in those cones: not force
     closure, or friction below what the grasp needs) gets the squeeze of
     least net wrench and is flagged ``balanced = False``; its net wrench
     pushes the object, as any squeeze of it would.
   * ``"equal"``: every finger presses with ``F`` along its normal (the
     protocol before issue 24). A grasp whose normals do not sum to about
     zero is pushed by its own squeeze until the fingers' springs balance it
     (or off the object).

   Fingertip mode: each finger's set-point is ``f_i / kp`` past its touching
   position (``p_i - r n_i``), so at contact its spring pushes with ``f_i``;
   ``kp = F / depth``, depth = half the radius. Hand mode: the joint
   set-points are the planned ones plus ``tau / kp_j`` with
   ``tau = sum_i J_i^T f_i`` (``J_i`` the Jacobians of the contact points
   on the fingertips at the plan), the torques that press the tips with the
   same balanced forces (what the joints cannot push, the fixed-base
   fingers' links carry). In both
   modes the set-points move linearly from the start (fingertips touching
   the surface; the planned joints) to these over the first 50 steps
   (0.1 s), a quasi-static close with no impact, and stay there.
4. **Time line.** ``squeeze_steps`` (100) steps of 2 ms (0.2 s) with no load,
   then, six times from the squeezed state, ``disturb_steps`` (150) steps
   (0.3 s) with a constant force of ``disturbance x m g`` (1 m g) on the
   object's centre of mass along +x, -x, +y, -y, +z, -z (the object frame's
   axes).
5. **Success.** The squeeze moved the centre of mass less than
   ``max_displacement`` (10 % of the hull's largest extent: 10 mm for a
   10 cm object) and turned the object less than ``max_rotation`` (10
   degrees) from its initial pose, and in each of the six directions the
   disturbance moved and turned it less than the same thresholds from the
   squeezed pose by the end of its 0.3 s. A grasp is tested only where its
   contacts lie on the simulated hull (:func:`contacts_on_hull`: within
   0.5 % of the extent of its boundary, normals within 10 degrees of its
   normal cone): a contact in a concavity the hull fills, or inside an
   open mesh, has the fingertip touch the hull instead, so such a grasp is
   flagged ``on_hull = False`` and its outcome does not test it.
6. **Contacts in MuJoCo.** Elliptic friction cones (``cone``): Coulomb's
   ``|f_t| <= mu f_n`` in every tangential direction (MuJoCo's pyramidal
   cone, an option, is ``|f_t1| + |f_t2| <= mu f_n`` in its contact frame,
   ``mu / sqrt(2)`` along the frame's diagonals, and its soft edges crept
   and chattered; ``gqjax.defaults.VALIDATE_CONE`` has the measurements),
   ``condim`` 3 (frictional point contact; 4 adds torsional friction),
   sliding friction ``mu`` on every geom (torsional 0.005, rolling 0.0001:
   used only with condim 4 / 6), solref ``(2 x timestep, 1)`` = (0.004 s,
   1), solimp ``(0.99, 0.999, 0.0005, 0.5, 2)``, margin 0, gap 0; Euler
   integrator, Newton solver with up to 20 iterations and 8 line-search
   iterations. MuJoCo's default softness lets a loaded contact creep.

Everything runs as one jitted function vmapped over grasps and directions
(:class:`mujoco.mjx.Data`; the MJX model is shared; only ``qpos``, ``ctrl``
and ``xfrc_applied`` differ between grasps), in chunks of ``batch_size``
grasps that reuse one compiled program. :func:`protocol_lines` states the
protocol of a result in words, with its numbers.

Host code (trimesh, MJCF assembly, hand Jacobians) builds the model and the
set-points; the squeeze LP and the simulation are traced.
"""

from __future__ import annotations

import contextlib
import functools
import time
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults
from gqjax.geometry.mesh import load_mesh
from gqjax.hands.kinematics import quat_to_mat

# --- protocol (values in gqjax.defaults, "Validation protocol") ---------------
# Module-level names kept for callers; see gqjax.defaults for each value's why.
__all__ = [
    "SqueezeForces",
    "ValidationResult",
    "balanced_squeeze",
    "build_hand_model",
    "build_model",
    "cone_edges",
    "pose_of",
    "protocol_lines",
    "simulate",
]

GRAVITY = defaults.VALIDATE_GRAVITY
DISTURBANCE_RATIO = defaults.VALIDATE_DISTURBANCE_RATIO
SQUEEZE_RATIO = defaults.VALIDATE_SQUEEZE_RATIO
FINGERTIP_RADIUS_REL = defaults.VALIDATE_FINGERTIP_RADIUS_REL
SQUEEZE_DEPTH_REL = defaults.VALIDATE_SQUEEZE_DEPTH_REL
START_GAP_REL = defaults.VALIDATE_START_GAP_REL
MAX_DISPLACEMENT_REL = defaults.VALIDATE_MAX_DISPLACEMENT_REL
MAX_ROTATION = defaults.VALIDATE_MAX_ROTATION
FINGER_MASS_REL = defaults.VALIDATE_FINGER_MASS_REL
TIMESTEP = defaults.VALIDATE_TIMESTEP
SQUEEZE_STEPS = defaults.VALIDATE_SQUEEZE_STEPS
DISTURB_STEPS = defaults.VALIDATE_DISTURB_STEPS
SOLVER_ITERATIONS = defaults.VALIDATE_SOLVER_ITERATIONS
LS_ITERATIONS = defaults.VALIDATE_LS_ITERATIONS
CONE = defaults.VALIDATE_CONE
#: Friction cones :func:`simulate` accepts (MuJoCo's ``option/cone``).
CONES = ("elliptic", "pyramidal")
SOLREF_TIMESTEPS = defaults.VALIDATE_SOLREF_TIMESTEPS
SOLIMP = tuple(defaults.VALIDATE_SOLIMP)
DENSITY = defaults.VALIDATE_DENSITY
PARK_DISTANCE_REL = defaults.VALIDATE_PARK_DISTANCE_REL
HAND_SQUEEZE_DEPTH_REL = defaults.VALIDATE_HAND_SQUEEZE_DEPTH_REL
TORSIONAL = defaults.VALIDATE_TORSIONAL_FRICTION
ROLLING = defaults.VALIDATE_ROLLING_FRICTION
#: Squeeze modes of :func:`simulate`.
SQUEEZE_MODES = ("balanced", "equal")
#: Objectives of the balanced squeeze LP (:func:`balanced_squeeze`):
#: ``"finger"`` maximises every finger's least normal force and friction
#: margin against a per-finger force limit (the strongest finger);
#: ``"edge"`` (before) the least edge weight per unit total normal force.
SQUEEZE_OBJECTIVES = ("finger", "edge")
SQUEEZE_OBJECTIVE = defaults.VALIDATE_SQUEEZE_OBJECTIVE

# --- hand mode ------------------------------------------------------------------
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
#: Their names, in the same order.
DIRECTION_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z")


class ValidationResult(NamedTuple):
    """Per-grasp outcome of :func:`simulate` (numpy arrays, N grasps, m contacts).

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
      squeeze_forces: (N, m, 3) commanded contact forces (N) in the object
        frame (zero for masked contacts).
      balanced: (N,) bool: the squeeze is in equilibrium (net wrench below
        ``defaults.VALIDATE_LP_BALANCE_TOL``); the equal squeeze is tested
        the same way.
      squeeze_residual: (N,) the squeeze's net wrench, L1 over force and
        torque / hull radius, per unit of total normal force.
      squeeze_margin: (N,) the balanced LP's ``t`` in [0, 1]
        (:class:`SqueezeForces`; 1: every finger equally loaded along its
        normal; > 0 with a balanced squeeze means force closure for the
        LP's cones when the grasp's wrenches span 6-D); 0 for the equal
        squeeze.
      on_hull: (N,) bool: the grasp's contacts lie on the simulated convex
        hull (:func:`contacts_on_hull`, tolerances
        ``defaults.VALIDATE_ON_HULL_DIST_REL`` x extent and
        ``VALIDATE_ON_HULL_ANGLE``). Where False a fingertip touches another
        surface than the grasp's (a concavity filled by the hull, the inside
        of an open mesh), so ``success`` does not test the grasp. None in
        hand mode when the grasps carry no ``points``.
      hull_offset: (N,) the largest contact distance (m) from the hull's
        boundary (None with ``on_hull``).
      hull_angle: (N,) the largest angle (rad) of a contact normal to the
        hull's normal cone (None with ``on_hull``).
    """

    success: np.ndarray
    displacement: np.ndarray
    rotation: np.ndarray
    squeeze_displacement: np.ndarray
    squeeze_rotation: np.ndarray
    held: np.ndarray
    settings: dict
    wall_time: float
    squeeze_forces: Optional[np.ndarray] = None
    balanced: Optional[np.ndarray] = None
    squeeze_residual: Optional[np.ndarray] = None
    squeeze_margin: Optional[np.ndarray] = None
    on_hull: Optional[np.ndarray] = None
    hull_offset: Optional[np.ndarray] = None
    hull_angle: Optional[np.ndarray] = None


class SqueezeForces(NamedTuple):
    """Per-grasp squeeze of :func:`balanced_squeeze` (numpy, N grasps, m contacts).

    Attributes:
      forces: (N, m, 3) contact forces on the object, in units where the
        strongest finger's normal component is 1 (zero for masked contacts).
      balanced: (N,) bool, net wrench below the tolerance.
      residual: (N,) net wrench (L1 of force and torque / radius) per unit
        total normal force.
      margin: (N,) the LP's ``t`` in [0, 1]: objective ``"finger"``, the
        weakest finger's uniform normal force per unit of the strongest
        finger's; ``"edge"``, the least edge weight times the active edges.
      weights: (N, m, k) edge weights (sum 1 over the active edges).
    """

    forces: np.ndarray
    balanced: np.ndarray
    residual: np.ndarray
    margin: np.ndarray
    weights: np.ndarray


# --- balanced squeeze (the LP) --------------------------------------------------

@contextlib.contextmanager
def _float64():
    """Trace and run inside with float64 enabled (the LP's precision)."""
    ctx = getattr(jax, "enable_x64", None)
    if ctx is None:  # older JAX
        from jax.experimental import enable_x64 as ctx
        with ctx():
            yield
        return
    with ctx(True):
        yield


def cone_edges(normals, friction, cone="mujoco"):
    """(..., m, k, 3) friction-cone edges at unit normal force.

    ``cone="mujoco"``: MJX's pyramidal cone, the k = 4 edges
    ``n + mu t1, n - mu t1, n + mu t2, n - mu t2`` in the contact frame MJX
    builds from the normal (``mujoco.mjx`` ``math.make_frame``: ``t1`` the
    unit projection of y, or of z when ``|n_y| >= 0.5``; ``t2 = n x t1``).
    ``cone=k`` (int): the pyramid ``n + mu (cos a t1 + sin a t2)``,
    ``a = 2 pi j / k``, inscribed in the circular cone, with gqjax's frame
    rule (``t1`` from the coordinate axis of smallest ``|n|`` component).
    ``friction`` broadcasts against ``normals[..., 0]``.
    """
    n = normals
    mu = jnp.asarray(friction, n.dtype)[..., None, None]
    if cone == "mujoco":
        y = jnp.array([0.0, 1.0, 0.0], n.dtype)
        z = jnp.array([0.0, 0.0, 1.0], n.dtype)
        e = jnp.where(((n[..., 1] > -0.5) & (n[..., 1] < 0.5))[..., None], y, z)
    else:
        axis = jnp.argmin(jnp.abs(n), axis=-1)
        e = jax.nn.one_hot(axis, 3, dtype=n.dtype)
    t1 = e - jnp.sum(e * n, -1, keepdims=True) * n
    t1 = t1 / jnp.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = jnp.cross(n, t1)
    if cone == "mujoco":
        tang = jnp.stack([t1, -t1, t2, -t2], axis=-2)
    else:
        a = 2.0 * jnp.pi * jnp.arange(int(cone), dtype=n.dtype) / int(cone)
        tang = (jnp.cos(a)[:, None] * t1[..., None, :] + jnp.sin(a)[:, None] * t2[..., None, :])
    return n[..., None, :] + mu * tang


def _lp_ipm(A, b, c, iters, stop):
    """min c.x s.t. A x = b, x >= 0 (one small dense LP), Mehrotra predictor-corrector.

    Infeasible start from Mehrotra's point; the normal equations (p x p) are
    solved by Cholesky with a tiny diagonal shift. The iterate of least
    ``max|b - A x| + max|c - A^T y - s| / (1 + max|c|) + x.s / n`` is
    returned: the normal equations of an iterate converged far below the
    stop test lose accuracy, and later iterates could wander. Returns
    ``(x, merit)``.
    """
    p, n = A.shape
    eye = jnp.eye(p, dtype=A.dtype)
    cmax = 1.0 + jnp.max(jnp.abs(c))
    AAt = A @ A.T + 1e-12 * eye
    x = A.T @ jnp.linalg.solve(AAt, b)
    y = jnp.linalg.solve(AAt, A @ c)
    s = c - A.T @ y
    x = x + jnp.maximum(-1.5 * jnp.min(x), 0.0)
    s = s + jnp.maximum(-1.5 * jnp.min(s), 0.0)
    xs = x @ s
    x = x + 0.5 * xs / jnp.sum(s)
    s = s + 0.5 * xs / jnp.sum(x)

    def merit(x, y, s):
        return (jnp.max(jnp.abs(b - A @ x)) + jnp.max(jnp.abs(c - A.T @ y - s)) / cmax
                + x @ s / n)

    def step_length(v, dv):
        ratio = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
        return jnp.minimum(1.0, jnp.min(ratio))

    def body(_, carry):
        (x, y, s), best = carry
        rp = b - A @ x
        rd = c - A.T @ y - s
        mu = x @ s / n
        done = ((mu < stop) & (jnp.max(jnp.abs(rp)) < stop)
                & (jnp.max(jnp.abs(rd)) < stop * cmax))
        d = x / s
        M = (A * d) @ A.T
        M = M + (1e-15 * jnp.max(jnp.diag(M)) + 1e-300) * eye
        L = jnp.linalg.cholesky(M)

        def direction(rc):
            rhs = rp - A @ (rc / s) + A @ (d * rd)
            dy = jax.scipy.linalg.cho_solve((L, True), rhs)
            ds = rd - A.T @ dy
            return (rc - x * ds) / s, dy, ds

        dx, dy, ds = direction(-x * s)
        ap, ad = step_length(x, dx), step_length(s, ds)
        sigma = ((x + ap * dx) @ (s + ad * ds) / n / mu) ** 3
        dx, dy, ds = direction(-x * s + sigma * mu - dx * ds)
        ap, ad = 0.99 * step_length(x, dx), 0.99 * step_length(s, ds)
        new = (x + ap * dx, y + ad * dy, s + ad * ds)
        new = jax.tree_util.tree_map(lambda o, v: jnp.where(done, o, v), (x, y, s), new)
        better = merit(*new) < merit(*best)
        best = jax.tree_util.tree_map(lambda o, v: jnp.where(better, v, o), best, new)
        return new, best

    init = (x, y, s)
    _, best = jax.lax.fori_loop(0, iters, body, (init, init))
    return best[0], merit(*best)


def _squeeze_lp(points, normals, mask, friction, blocked, center, torque_scale, *, cone, iters,
                stop, penalty, objective="finger"):
    """The balanced-squeeze LP of ONE grasp (see :func:`balanced_squeeze`).

    Edge weights ``lambda = nu + (uniform part)`` on the active edges, ``nu >= 0``;
    ``G`` holds the edge wrenches ``[e, s (p - c) x e]``, ``B`` the edges'
    components along each contact's blocked directions (``blocked`` (m, 3, 3)
    rows; zero rows block nothing). Masked contacts' columns are zero with
    cost 1 (driven to 0). Slacks ``s+, s- >= 0`` (6 + 3m each) carry the net
    wrench at ``penalty`` per unit.

    ``objective="edge"`` (K active edges, ``lambda = nu + t / K``;
    variables ``[nu (m k), t, s+, s-]``)::

      min  -t + penalty * sum(s+ + s-)
      s.t. [G; B] nu + t mean_active([G; B]) + s+ - s- = 0
           sum(nu) + t = 1                         (unit total normal force)

    ``objective="finger"`` (k edges per contact, ``lambda_ij = nu_ij + t / k``:
    every active finger's force is ``t n_i`` plus a force inside its cone;
    variables ``[nu, t, u (m), w, s+, s-]``)::

      min  -t + penalty * sum(s+ + s-)
      s.t. [G; B] nu + t sum_i mean_j([G; B]_ij) + s+ - s- = 0
           sum_j nu_ij + t + u_i = 1               (each finger's normal force <= 1)
           sum(nu) + m_active t - w = 1            (total normal force >= 1)

    The total's lower bound only keeps a grasp with no balanced squeeze from
    the zero squeeze; with one, the optimum has its strongest finger at 1
    (a balanced squeeze scales), so the bound is slack.

    Returns ``(forces (m, 3), residual (), t (), weights (m, k))``: the forces
    with their blocked components removed (what is applied) and their L1 net
    wrench per unit total normal force; ``t`` the objective's least share
    (``"edge"``: of the total, over K edges; ``"finger"``: each finger's
    uniform normal force per unit of the strongest finger's normal force).
    """
    m = points.shape[0]
    dt = points.dtype
    e = cone_edges(normals, friction, cone)                        # (m, k, 3)
    k = e.shape[1]
    tq = torque_scale * jnp.cross((points - center)[:, None, :], e)
    act = jnp.repeat(mask[:, None], k, axis=1).reshape(m * k)
    w = (jnp.concatenate([e, tq], -1).reshape(m * k, 6)) * act[:, None]
    # Blocked rows: contact i's edges dotted with its 3 blocked directions.
    bl = jnp.einsum("ird,ikd->irk", blocked, e)                    # (m, 3, k)
    bl = (bl[:, :, None, :] * jnp.eye(m, dtype=dt)[:, None, :, None]).reshape(3 * m, m * k)
    bl = bl * act[None]                                           # row (i, r), column (j, k)
    rows = jnp.concatenate([w.T, bl], axis=0)                      # (6 + 3m, m k)
    nr = rows.shape[0]
    nv = m * k
    eye = jnp.eye(nr, dtype=dt)
    actf = act.astype(dt)
    if objective == "edge":
        na = jnp.maximum(jnp.sum(act), 1)
        A = jnp.concatenate([
            jnp.concatenate([rows, (jnp.sum(rows, 1) / na)[:, None], eye, -eye], axis=1),
            jnp.concatenate([actf, jnp.ones(1, dt), jnp.zeros(2 * nr, dt)])[None]],
            axis=0)
        b = jnp.zeros(nr + 1, dt).at[nr].set(1.0)
        c = jnp.concatenate([jnp.where(act, 0.0, 1.0).astype(dt), -jnp.ones(1, dt),
                             jnp.full(2 * nr, penalty, dt)])
    elif objective == "finger":
        maskf = mask.astype(dt)
        # Finger rows: contact i's edge columns (its normal force) + t + u_i.
        fing = jnp.repeat(jnp.eye(m, dtype=dt), k, axis=1) * actf[None]   # (m, m k)
        A = jnp.concatenate([
            jnp.concatenate([rows, (jnp.sum(rows, 1) / k)[:, None], jnp.zeros((nr, m + 1), dt),
                             eye, -eye], axis=1),
            jnp.concatenate([fing, maskf[:, None], jnp.eye(m, dtype=dt), jnp.zeros((m, 1), dt),
                             jnp.zeros((m, 2 * nr), dt)], axis=1),
            jnp.concatenate([actf, jnp.sum(maskf)[None], jnp.zeros(m, dt), -jnp.ones(1, dt),
                             jnp.zeros(2 * nr, dt)])[None]],
            axis=0)
        b = jnp.concatenate([jnp.zeros(nr, dt), jnp.ones(m, dt),
                             jnp.any(mask).astype(dt)[None]])
        c = jnp.concatenate([jnp.where(act, 0.0, 1.0).astype(dt), -jnp.ones(1, dt),
                             jnp.zeros(m + 1, dt), jnp.full(2 * nr, penalty, dt)])
    else:
        raise ValueError(f"objective must be one of {SQUEEZE_OBJECTIVES}, got {objective!r}")
    x, _ = _lp_ipm(A, b, c, iters, stop)
    x = jnp.maximum(x, 0.0)
    t = jnp.clip(x[nv], 0.0, 1.0)
    share = t / (jnp.maximum(jnp.sum(act), 1) if objective == "edge" else k)
    lam = jnp.where(act, x[:nv] + share, 0.0)
    if objective == "finger":
        # The least share per unit of the strongest finger's normal force.
        t = jnp.clip(t / jnp.maximum(jnp.max(jnp.sum(lam.reshape(m, k), 1)), 1e-300), 0.0, 1.0)
    lam = lam / jnp.maximum(jnp.sum(lam), 1e-300)
    forces = jnp.einsum("mk,mkd->md", lam.reshape(m, k), e)
    forces = forces - jnp.einsum("mrd,mr->md", blocked, jnp.einsum("mrd,md->mr", blocked, forces))
    forces = jnp.where(mask[:, None], forces, 0.0)
    net = jnp.concatenate([jnp.sum(forces, 0),
                           torque_scale * jnp.sum(jnp.cross(points - center, forces), 0)])
    total = jnp.maximum(jnp.sum(forces * normals), 1e-300)
    return forces, jnp.sum(jnp.abs(net)) / total, t, lam.reshape(m, k)


@functools.partial(jax.jit, static_argnames=("cone", "iters", "stop", "penalty", "objective"))
def _squeeze_lp_batch(points, normals, mask, friction, blocked, center, torque_scale, *, cone,
                      iters, stop, penalty, objective):
    fn = functools.partial(_squeeze_lp, cone=cone, iters=iters, stop=stop, penalty=penalty,
                           objective=objective)
    return jax.vmap(fn, in_axes=(0, 0, 0, 0, 0, None, None))(points, normals, mask, friction,
                                                             blocked, center, torque_scale)


def _net_residual(points, normals, mask, forces, center, torque_scale):
    """L1 net wrench of (N, m, 3) forces per unit total normal force (host numpy)."""
    f = np.where(mask[..., None], forces, 0.0)
    net = np.concatenate([f.sum(1), torque_scale * np.cross(points - center, f).sum(1)], -1)
    total = np.maximum(np.sum(np.einsum("nmd,nmd->nm", f, normals), 1), 1e-300)
    return np.sum(np.abs(net), -1) / total


def balanced_squeeze(points, normals, friction, *, mask=None, center=None,
                     torque_scale: Optional[float] = None, cone=defaults.VALIDATE_LP_CONE,
                     cone_fraction: Optional[float] = None, blocked=None,
                     batch_size: Optional[int] = None,
                     objective: str = SQUEEZE_OBJECTIVE) -> SqueezeForces:
    """Contact forces in equilibrium for each grasp: a small LP per grasp, batched.

    For each grasp, non-negative weights ``lambda_ij`` on the edges
    ``e_ij`` of each contact's friction cone (:func:`cone_edges`; by default
    8 edges inscribed in the Coulomb cone the simulation uses; every edge
    has unit normal component) with zero net wrench
    ``sum_ij [e_ij, s (p_i - c) x e_ij] lambda_ij = 0`` (the internal forces
    of grasp force optimisation), chosen by ``objective``:

    * ``"finger"`` (default, ``defaults.VALIDATE_SQUEEZE_OBJECTIVE``): every
      finger's normal force at most 1 (its force limit), maximise ``t`` with
      ``lambda_ij >= t / k`` on each of a contact's k edges: each finger's
      force is ``t n_i`` plus a force inside its cone, so every finger
      presses with at least ``t`` and has a friction margin of at least
      ``mu t cos(pi / k)`` in every tangential direction -- the max-min
      margin of grasp force optimisation (Kerr & Roth 1986; Buss, Hashimoto
      & Moore 1996) against per-finger force limits. ``t`` is then the
      weakest finger's guaranteed share of the strongest finger's force.
    * ``"edge"`` (the objective before): unit total normal force
      (``sum lambda = 1``), maximise the least weight ``t`` (every edge
      carries at least ``t / K`` of the total, K active edges over all
      fingers). Normalised by the total rather than by the strongest
      finger, its optimum can leave a finger weaker than ``"finger"``'s
      does (0.10 of the strongest against ``t`` = 0.163 on the +-y box
      grasp of tests/test_validate.py); on the random box grasps of
      bench_validate the two optima nearly coincide.

    Grasps without a balanced squeeze get the least net wrench (L1, within
    ``1 / defaults.VALIDATE_LP_PENALTY``; ``"finger"``: with total normal
    force >= 1), then the largest ``t``. The forces are
    ``f_i = sum_j lambda_ij e_ij`` scaled so that the strongest finger's
    normal component is 1.

    The LP (:func:`_squeeze_lp`; ``"finger"``: 7 + 4m rows, ``m k + 14 + 7m``
    columns; ``"edge"``: 7 + 3m rows, ``m k + 13 + 6m``) is solved by
    a batched interior-point method in JAX, float64 (on any device); tests
    check it against scipy's HiGHS.

    Args:
      points, normals: (N, m, 3) contacts and inward normals (object frame).
      friction: Coulomb coefficient, scalar or (N,).
      mask: optional (N, m) bool of active contacts.
      center: (3,) torque reference (default the origin; with a zero net
        force the net torque does not depend on it, only the residual's
        weighting does).
      torque_scale: ``s`` (default 1 / the largest ``|p - c|`` over the batch).
      cone: ``"mujoco"`` (MJX's 4-edge pyramid in its contact frame, the
        simulated cone with ``cone="pyramidal"``) or an int k (k edges
        inscribed in the circular cone; default
        ``defaults.VALIDATE_LP_CONE`` = 8).
      cone_fraction: the LP's friction as a fraction of ``friction``
        (default 1 for ``"mujoco"``; ``defaults.VALIDATE_LP_CONE_FRACTION``
        = 1 for k edges, inside the simulated Coulomb cone; 1/sqrt(2) puts
        them inside MuJoCo's pyramid in any frame).
      blocked: optional (N, m, r, 3), r <= 3: directions each contact force
        may not have (orthonormal rows, or zero rows for none), e.g. those of
        a finger whose links could not carry a reaction there; the forces are
        kept out of them (exactly when possible, else at the LP's penalty)
        and any remainder is removed before the residual is measured.
        (:func:`simulate`'s hand mode blocks nothing: a fixed-base finger's
        links carry what its joints cannot push.)
      batch_size: grasps per compiled call (default all).
      objective: ``"finger"`` or ``"edge"`` (above, :data:`SQUEEZE_OBJECTIVES`).

    Returns:
      :class:`SqueezeForces`.
    """
    if cone != "mujoco" and (isinstance(cone, bool) or not isinstance(cone, (int, np.integer))
                             or cone < 3):
        raise ValueError(f"cone must be 'mujoco' or an int >= 3, got {cone!r}")
    if objective not in SQUEEZE_OBJECTIVES:
        raise ValueError(f"objective must be one of {SQUEEZE_OBJECTIVES}, got {objective!r}")
    if cone_fraction is None:
        cone_fraction = 1.0 if cone == "mujoco" else defaults.VALIDATE_LP_CONE_FRACTION
    cone = cone if cone == "mujoco" else int(cone)
    points = np.asarray(points, np.float64)
    normals = np.asarray(normals, np.float64)
    if points.ndim == 2:
        points, normals = points[None], normals[None]
    n, m, _ = points.shape
    mask = np.ones((n, m), bool) if mask is None else np.asarray(mask, bool)
    nn = np.linalg.norm(normals, axis=-1, keepdims=True)
    normals = np.where(mask[..., None] & (nn > 0), normals / np.where(nn > 0, nn, 1.0),
                       np.array([0.0, 0.0, 1.0]))
    points = np.where(mask[..., None], points, 0.0)
    center = np.zeros(3) if center is None else np.asarray(center, np.float64)
    if torque_scale is None:
        r = np.linalg.norm(points - center, axis=-1)[mask]
        torque_scale = 1.0 / max(float(r.max()) if r.size else 1.0, 1e-12)
    mu = np.broadcast_to(np.asarray(friction, np.float64) * float(cone_fraction), (n,))
    # Canonical shapes, so that few programs serve every call: contacts
    # padded (masked) to a multiple of 4, the batch to a power of two >= 8.
    mp = 4 * -(-m // 4)
    bl = np.zeros((n, mp, 3, 3))
    if blocked is not None:
        blk = np.asarray(blocked, np.float64)
        if blk.ndim != 4 or blk.shape[:2] != (n, m) or blk.shape[2] > 3 or blk.shape[3] != 3:
            raise ValueError(f"blocked must have shape ({n}, {m}, r <= 3, 3), got {blk.shape}")
        bl[:, :m, :blk.shape[2]] = np.where(mask[:, :, None, None], blk, 0.0)
    grow = ((0, 0), (0, mp - m), (0, 0))
    points_lp = np.pad(points, grow)
    normals_lp = np.pad(normals, grow)
    normals_lp[:, m:, 2] = 1.0
    mask_lp = np.pad(mask, grow[:2])
    bs = n if batch_size is None else max(1, min(int(batch_size), n))
    bs = max(8, 1 << (bs - 1).bit_length())
    kw = dict(cone=cone, iters=int(defaults.VALIDATE_LP_ITERATIONS),
              stop=float(defaults.VALIDATE_LP_STOP), penalty=float(defaults.VALIDATE_LP_PENALTY),
              objective=str(objective))
    outs = []
    with _float64():
        for lo in range(0, n, bs):
            sl = [a[lo:lo + bs] for a in (points_lp, normals_lp, mask_lp, mu, bl)]
            pad = bs - len(sl[0])
            if pad:
                sl = [np.concatenate([a, np.repeat(a[-1:], pad, 0)]) for a in sl]
            res = _squeeze_lp_batch(*(jnp.asarray(a) for a in sl), jnp.asarray(center),
                                    jnp.asarray(torque_scale, jnp.float64), **kw)
            outs.append([np.asarray(x)[:bs - pad] for x in res])
    forces, residual, t, lam = (np.concatenate(x) for x in zip(*outs))
    forces, lam = forces[:, :m], lam[:, :m]
    fn = np.einsum("nmd,nmd->nm", forces, normals)
    top = np.max(np.where(mask, fn, 0.0), axis=1)
    forces = forces / np.where(top > 0, top, 1.0)[:, None, None]
    forces = np.where(mask[..., None], forces, 0.0)
    balanced = residual <= defaults.VALIDATE_LP_BALANCE_TOL
    return SqueezeForces(forces=forces, balanced=balanced, residual=residual, margin=t,
                         weights=lam)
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


def _hull_settings(hull) -> dict:
    """Centre of mass, radius and contact extras shared by both model builders."""
    c = np.asarray(hull.center_mass, np.float64)
    radius = float(np.max(np.linalg.norm(np.asarray(hull.vertices) - c, axis=1)))
    return dict(center_of_mass=c.tolist(), hull_radius=radius, margin=0.0, gap=0.0,
                friction_torsional=TORSIONAL, friction_rolling=ROLLING)


def _positive(name, value):
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


# --- model -------------------------------------------------------------------

def _check_cone(cone):
    if cone not in CONES:
        raise ValueError(f"cone must be one of {CONES}, got {cone!r}")


def _fmt(a) -> str:
    return " ".join(f"{x:.10g}" for x in np.ravel(a))


def _mjcf(hull, m: int, *, mass, friction, radius, kp, damping, finger_mass, timestep,
          iterations, ls_iterations, condim, cone) -> str:
    """MJCF text: a free object (hull mesh) and ``m`` slide-jointed fingertips."""
    fingers, actuators = [], []
    for i in range(m):
        joints = "".join(
            f'<joint name="f{i}{a}" type="slide" axis="{ax}" damping="{damping:.10g}"/>'
            for a, ax in zip("xyz", ("1 0 0", "0 1 0", "0 0 1")))
        fingers.append(
            f'<body name="finger{i}">{joints}'
            f'<geom type="sphere" size="{radius:.10g}" mass="{finger_mass:.10g}" '
            f'friction="{friction:.10g} {TORSIONAL:.10g} {ROLLING:.10g}" condim="{condim}" '
            f'contype="2" conaffinity="1" margin="0" gap="0"/></body>')
        actuators.extend(
            f'<position joint="f{i}{a}" kp="{kp:.10g}" ctrllimited="false"/>' for a in "xyz")
    solref = f'solref="{SOLREF_TIMESTEPS * timestep:.10g} 1" solimp="{_fmt(SOLIMP)}"'
    fingers = [f.replace("<geom ", f"<geom {solref} ") for f in fingers]
    return f"""
<mujoco model="gqjax_validate">
  <compiler inertiafromgeom="true" boundmass="1e-9" boundinertia="1e-12"/>
  <option timestep="{timestep:.10g}" gravity="0 0 0" cone="{cone}" iterations="{iterations}"
          ls_iterations="{ls_iterations}" integrator="Euler"/>
  <asset><mesh name="hull" vertex="{_fmt(hull.vertices)}" face="{_fmt(hull.faces.astype(int))}"/>
  </asset>
  <worldbody>
    <body name="object"><freejoint name="object"/>
      <geom type="mesh" mesh="hull" mass="{mass:.10g}"
            friction="{friction:.10g} {TORSIONAL:.10g} {ROLLING:.10g}" condim="{condim}"
            contype="1" conaffinity="2" margin="0" gap="0" {solref}/>
    </body>
    {''.join(fingers)}
  </worldbody>
  <actuator>{''.join(actuators)}</actuator>
</mujoco>"""


def _object_of(mesh, friction, mass):
    """``(trimesh, convex hull, largest extent, friction, mass)`` of the
    simulated object: its collision geometry is the hull, its mass the
    hull's volume times DENSITY unless given."""
    tm = load_mesh(mesh)
    hull = tm.convex_hull
    extent = float(np.max(hull.extents))
    if not np.isfinite(extent) or extent <= 0:
        raise ValueError("mesh has a degenerate convex hull")
    hull = _welded_hull(hull, defaults.VALIDATE_HULL_WELD_REL * extent)
    mu = _positive("friction", friction)
    mass = float(hull.volume * DENSITY) if mass is None else _positive("mass", mass)
    return tm, hull, extent, mu, mass


def _welded_hull(hull, radius: float):
    """The convex hull again after welding vertices closer than ``radius``.

    MuJoCo builds its collision polytope from the hull's vertices; clusters
    of nearly coincident vertices leave sliver faces whose normals MJX
    cannot normalise.  Each cluster keeps its first vertex (scipy's KD-tree
    finds the pairs).
    """
    import scipy.spatial
    import trimesh

    v = np.asarray(hull.vertices, np.float64)
    pairs = scipy.spatial.cKDTree(v).query_pairs(radius, output_type="ndarray")
    if not len(pairs):
        return hull
    drop = np.zeros(len(v), bool)
    for i, j in sorted(map(tuple, np.sort(pairs, axis=1))):
        if not drop[i]:
            drop[j] = True
    try:
        welded = trimesh.convex.convex_hull(v[~drop])
    except Exception:  # noqa: BLE001 - a hull thinner than radius: keep it as it is
        return hull
    return welded if welded.is_volume and welded.volume > 0 else hull


class HullAgreement(NamedTuple):
    """Whether grasps' contacts lie on the simulated hull (:func:`contacts_on_hull`).

    Attributes:
      on_hull: (N,) bool: every set contact is within the distance tolerance
        of the hull's boundary and its normal within the angle tolerance of
        the hull's normal cone there.
      offset: (N,) the largest distance (m) of a set contact from the hull's
        boundary (0 without set contacts).
      angle: (N,) the largest angle (rad) between a set contact's outward
        normal ``-n_i`` and the hull's normal cone at the contact.
    """

    on_hull: np.ndarray
    offset: np.ndarray
    angle: np.ndarray


def contacts_on_hull(hull, points, normals, mask=None, *,
                     distance_tol: float, angle_tol: float) -> HullAgreement:
    """Test each grasp's contacts against the convex hull MuJoCo simulates (host).

    The hull is ``{x : a_f . x <= b_f}`` over its faces ``f`` (outward unit
    normals ``a_f``). A mesh point lies inside it, so its distance to the
    boundary is ``min_f (b_f - a_f . x)`` exactly. The hull's normal cone at
    the point is spanned by the ``a_f`` of the faces within ``distance_tol``
    (one face inside a facet, two along an edge, several at a vertex); the
    angle of ``-n_i`` to that cone is 0 inside it, else the angle to its
    non-negative least-squares projection (scipy's NNLS).

    Args:
      hull: ``trimesh.Trimesh``, convex (the simulated object).
      points: (N, m, 3) contact points.
      normals: (N, m, 3) unit inward normals.
      mask: optional (N, m) bool, the contacts that are set.
      distance_tol: largest distance from the boundary (m).
      angle_tol: largest angle to the normal cone (rad).
    Returns:
      :class:`HullAgreement`.
    """
    from scipy.optimize import nnls

    p = np.asarray(points, np.float64)
    u = -np.asarray(normals, np.float64)
    n, m, _ = p.shape
    mask = np.ones((n, m), bool) if mask is None else np.asarray(mask, bool)
    # Unset contacts may hold anything (NaN); they are not tested.
    p = np.where(mask[..., None], p, 0.0)
    u = np.where(mask[..., None], u, 0.0)
    a = np.asarray(hull.face_normals, np.float64)
    c = np.asarray(hull.triangles_center, np.float64)
    # A zero-area face has no normal (trimesh gives 0): its "plane" would put
    # every point on the boundary.
    keep = np.linalg.norm(a, axis=1) > 0.5
    a, c = a[keep], c[keep]
    b = np.einsum("fd,fd->f", a, c)
    flat_p, flat_u = p.reshape(-1, 3), u.reshape(-1, 3)
    dist = np.empty(len(flat_p))
    ang = np.empty(len(flat_p))
    cos_tol = np.cos(angle_tol)
    # Chunks keep the (points x faces) slack matrix small on large batches.
    for lo in range(0, len(flat_p), 4096):
        pc, uc = flat_p[lo:lo + 4096], flat_u[lo:lo + 4096]
        slack = b[None] - pc @ a.T
        d = slack.min(axis=1)
        active = slack <= np.maximum(d, 0.0)[:, None] + distance_tol
        cos = np.where(active, uc @ a.T, -np.inf).max(axis=1)
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        # Off every active face by more than the tolerance: it may still lie
        # in the cone between them (an edge or vertex contact).
        for i in np.nonzero((cos < cos_tol) & (active.sum(axis=1) > 1))[0]:
            cols = a[active[i]].T
            w, _ = nnls(cols, uc[i])
            v = cols @ w
            nv = np.linalg.norm(v)
            angle[i] = (np.arccos(np.clip(v @ uc[i] / nv, -1.0, 1.0)) if nv > 0
                        else np.pi / 2)
        dist[lo:lo + len(pc)] = np.abs(d)
        ang[lo:lo + len(pc)] = angle
    dist = np.where(mask, dist.reshape(n, m), 0.0)
    ang = np.where(mask, ang.reshape(n, m), 0.0)
    ok = np.all((dist <= distance_tol) & (ang <= angle_tol), axis=1)
    return HullAgreement(on_hull=ok, offset=dist.max(axis=1, initial=0.0),
                         angle=ang.max(axis=1, initial=0.0))


def build_model(mesh, num_contacts: int, *, friction: float, mass: Optional[float] = None,
                fingertip_radius: Optional[float] = None, squeeze: float = SQUEEZE_RATIO,
                timestep: float = TIMESTEP, iterations: int = SOLVER_ITERATIONS,
                ls_iterations: int = LS_ITERATIONS, condim: int = 3, cone: str = CONE):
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
      cone: MuJoCo friction cone, ``"elliptic"`` (Coulomb's circular cone of
        ``friction``) or ``"pyramidal"`` (MuJoCo's 4-edge pyramid
        ``|f_t1| + |f_t2| <= mu f_n``).

    Returns:
      ``(mujoco.MjModel, settings dict)``.
    """
    import mujoco

    tm, hull, extent, mu, mass = _object_of(mesh, friction, mass)
    radius = (FINGERTIP_RADIUS_REL * extent if fingertip_radius is None
              else _positive("fingertip_radius", fingertip_radius))
    squeeze = _positive("squeeze", squeeze)
    if condim not in (3, 4, 6):
        raise ValueError(f"condim must be 3, 4 or 6, got {condim}")
    _check_cone(cone)
    depth = SQUEEZE_DEPTH_REL * radius
    weight = mass * GRAVITY
    kp = squeeze * weight / depth
    finger_mass = FINGER_MASS_REL * mass
    # Critical damping of each finger's position loop.
    damping = float(2.0 * np.sqrt(kp * finger_mass))
    xml = _mjcf(hull, num_contacts, mass=mass, friction=mu, radius=radius, kp=kp,
                damping=damping, finger_mass=finger_mass, timestep=timestep,
                iterations=int(iterations), ls_iterations=int(ls_iterations), condim=condim,
                cone=cone)
    model = mujoco.MjModel.from_xml_string(xml)
    settings = dict(friction=mu, mass=mass, weight=weight, fingertip_radius=radius,
                    squeeze_ratio=squeeze, squeeze_force=squeeze * weight, squeeze_depth=depth,
                    kp=kp, damping=damping, finger_mass=finger_mass, timestep=timestep,
                    solver_iterations=int(iterations), ls_iterations=int(ls_iterations),
                    condim=condim, cone=cone,
                    solref=[SOLREF_TIMESTEPS * timestep, 1.0], solimp=list(SOLIMP),
                    hull_vertices=int(len(hull.vertices)), extent=extent,
                    object="convex hull (trimesh)", gravity_in_model=0.0,
                    **_hull_settings(hull))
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
                     condim: int = 3, cone: str = CONE):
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
      speed at ``qpos0``) and ``depth = HAND_SQUEEZE_DEPTH_REL * extent``;
      a joint whose inertia at ``qpos0`` is below ``rho m L_j^2`` (``rho =
      defaults.VALIDATE_HAND_JOINT_MASS_REL``, 0.2, the fingertip mode's
      finger mass ratio; ``m`` the object's mass) gets the difference as
      armature (a motor's reflected inertia; the damping includes it).

    Args:
      mesh: ``trimesh.Trimesh`` or path; its convex hull is the object.
      hand: :class:`gqjax.hands.Hand` loaded from a file or a built-in.
      friction, mass, squeeze, timestep, iterations, ls_iterations, condim, cone:
        as :func:`build_model`.

    Returns:
      ``(mujoco.MjModel, settings dict)``; settings hold ``kp``,
      ``damping`` and ``armature`` (added) (J,) per planned joint, ``lever``
      (J,) and the geoms excluded from contact.

    Raises:
      ValueError: bad settings, a hand without a usable MJCF source.
    """
    import mujoco

    from gqjax.hands.loader import geom_spheres

    tm, hull, extent, mu, mass = _object_of(mesh, friction, mass)
    squeeze = _positive("squeeze", squeeze)
    if condim not in (3, 4, 6):
        raise ValueError(f"condim must be 3, 4 or 6, got {condim}")
    _check_cone(cone)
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
    spec.option.cone = (mujoco.mjtCone.mjCONE_ELLIPTIC if cone == "elliptic"
                        else mujoco.mjtCone.mjCONE_PYRAMIDAL)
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
        g.friction = [mu, TORSIONAL, ROLLING]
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
                 friction=[mu, TORSIONAL, ROLLING], condim=condim, contype=1, conaffinity=2,
                 solref=solref, solimp=list(SOLIMP), margin=0.0, gap=0.0)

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
    # Finger links of a few grams chattered on the object at the protocol's
    # 2 ms step (defaults.VALIDATE_HAND_JOINT_MASS_REL): every planned joint
    # gets at least the inertia of the fingertip mode's finger mass at its
    # lever, as a motor's reflected inertia (armature) would give it.
    mujoco.mj_setConst(model, data)
    inertia = np.asarray(model.dof_M0[dofs], np.float64)
    armature = np.maximum(0.0, defaults.VALIDATE_HAND_JOINT_MASS_REL * mass * lever ** 2
                          - inertia)
    for j, a in zip(names, armature):
        spec.joint(j).armature = float(spec.joint(j).armature) + float(a)
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[:len(hand.qpos0)] = hand.qpos0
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
                    damping=damping.tolist(), armature=armature.tolist(),
                    joint_mass_ratio=float(defaults.VALIDATE_HAND_JOINT_MASS_REL),
                    contact_geoms=contact_geoms,
                    excluded_geoms=excluded, sphere_covered_geoms=sphere_geoms, timestep=timestep,
                    solver_iterations=int(iterations), ls_iterations=int(ls_iterations),
                    condim=condim, cone=cone, solref=solref, solimp=list(SOLIMP),
                    hull_vertices=int(len(hull.vertices)), extent=extent,
                    object="convex hull (trimesh)", gravity_in_model=0.0,
                    **_hull_settings(hull))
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
                        position_noise, *, points=None, squeeze_mode="balanced",
                        batch_size=None, squeeze_objective=SQUEEZE_OBJECTIVE):
    """Per-grasp ``mjx.Data`` fields, object rotations and squeeze (host), hand mode.

    The simulation world is the hand's MJCF world: the hand stays where its
    MJCF puts it and the object starts at the planned relative pose. With
    ``(p0, R0)`` the hand frame (the root body at ``qpos0``) and
    ``(t_w, R_w)`` the wrist pose (the hand frame in the object frame), the
    object frame sits at ``R_o = R0 R_w^T``, ``p_o = p0 - R_o t_w``, the
    planner's map ``x_obj = R_w R0^T (x - p0) + t_w`` inverted.

    (MJX applies mocap poses after its kinematic tree pass, so the children
    of a mocap body would not follow a per-grasp wrist pose; moving the free
    object instead needs no mocap.)

    The squeeze forces ``f_i`` (object frame, :func:`_squeeze`) come from the
    contacts ``points`` (default: the fingertip sites at the plan, in the
    object frame) and ``normals``, anywhere in the friction cones. Each
    planned joint's set-point is its planned value plus ``tau_j / kp_j``
    with ``tau = F sum_i J_i^T R_o f_i`` (``J_i``: the position Jacobian of
    contact ``i``'s point on its fingertip's body at the planned
    configuration, the site when no points are given; ``F`` the squeeze
    force): the joints push the part of ``f_i`` they can push (a two-hinge
    finger its plane, a slide its axis); the rest, ``null(J_i^T)``, the
    finger's links carry against the fixed base, as they would any reaction.
    Position noise moves the object only; the set-points are those of the
    plan.

    Returns:
      ``(state, R_o, squeeze)``: ``state`` a dict of ``qpos`` (N, nq) and
      ``ctrl`` (N, nu); ``R_o`` (N, 3, 3) the object frames' rotations in the
      world; ``squeeze`` the :class:`SqueezeForces` (unit strongest finger).
    """
    import mujoco

    n = len(qpos)
    nq_h = qpos.shape[1]
    names = settings["joints"]
    dofs = np.asarray([model.jnt_dofadr[model.joint(j).id] for j in names], np.int64)
    acts = [model.actuator(f"gqjax_{j}").id for j in names]
    qadr = np.asarray([model.jnt_qposadr[model.joint(j).id] for j in names], np.int64)
    tips = [model.site(t).id for t in hand.tip_names]
    m = len(tips)
    kp = np.asarray(settings["kp"])
    obj_qadr = int(model.jnt_qposadr[model.joint(HAND_OBJECT).id])
    p0 = np.asarray(hand.root_pos, np.float64)
    R0 = np.asarray(hand.root_mat, np.float64)
    full = np.zeros((n, model.nq))
    rot = np.zeros((n, 3, 3))
    jac = np.zeros((n, m, 3, len(names)))
    tips_obj = np.zeros((n, m, 3))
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
        po = p0 - Ro @ pos[s]
        q[obj_qadr:obj_qadr + 3] = po
        q[obj_qadr + 3:obj_qadr + 7] = qo
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        for i, sid in enumerate(tips):
            # The force acts where the tip touches, not at its site: friction
            # a tip radius off the site turns the distal joint too.
            if points is None:
                mujoco.mj_jacSite(model, data, jacp, None, sid)
            else:
                mujoco.mj_jac(model, data, jacp, None, Ro @ points[s, i] + po,
                              int(model.site_bodyid[sid]))
            jac[s, i] = jacp[:, dofs]
            tips_obj[s, i] = (data.site_xpos[sid] - po) @ Ro
        full[s] = q
        rot[s] = Ro
    if position_noise > 0:
        shift = rng.normal(scale=position_noise, size=(n, 3))
        full[:, obj_qadr:obj_qadr + 3] -= np.einsum("nij,nj->ni", rot, shift)
    contacts = tips_obj if points is None else points
    # No force direction is blocked: what the joints cannot push (out of a
    # planar finger's plane) its links carry, the base being fixed. Keeping
    # the squeeze to the joints' directions left it no equilibrium on 39 of
    # 39 planned three-finger box grasps (33 have a contact normal more than
    # atan(mu) out of its finger's plane) and commanded in-plane forces up
    # to 3.9 mu f_n tangential, while such grasps hold in the simulation.
    squeeze = _squeeze(contacts, normals, mask, settings, squeeze_mode, batch_size,
                       objective=squeeze_objective)
    f_world = np.einsum("nij,nmj->nmi", rot, squeeze.forces)
    tau = np.einsum("nmd,nmdj->nj", np.where(mask[..., None], f_world, 0.0), jac)
    ctrl0 = np.zeros((n, model.nu))
    ctrl0[:, acts] = full[:, qadr]
    ctrl = ctrl0.copy()
    ctrl[:, acts] += settings["squeeze_force"] * tau / kp
    return dict(qpos=full, ctrl=ctrl, ctrl0=ctrl0), rot, squeeze


def _lp_cone(sim_cone):
    """The squeeze LP's cone for a simulated cone: its own edges when it is
    MJX's pyramid, else edges inscribed in the Coulomb cone."""
    return "mujoco" if sim_cone == "pyramidal" else defaults.VALIDATE_LP_CONE


def _squeeze(points, normals, mask, settings, mode, batch_size=None,
             blocked=None, objective=SQUEEZE_OBJECTIVE) -> SqueezeForces:
    """The squeeze of every grasp, unit strongest finger (object frame).

    ``blocked`` (N, m, 3, 3): directions each contact force cannot have (see
    :func:`balanced_squeeze`); the equal squeeze has them removed too.
    """
    mu = settings["friction"]
    center = np.asarray(settings["center_of_mass"], np.float64)
    ts = 1.0 / settings["hull_radius"]
    n, m, _ = normals.shape
    if mode == "balanced":
        return balanced_squeeze(points, normals, mu, mask=mask, center=center, torque_scale=ts,
                                blocked=blocked, batch_size=batch_size,
                                cone=_lp_cone(settings["cone"]), objective=objective)
    forces = np.where(mask[..., None], normals, 0.0)
    if blocked is not None:
        forces = forces - np.einsum("nmrd,nmr->nmd", blocked,
                                    np.einsum("nmrd,nmd->nmr", blocked, forces))
    residual = _net_residual(np.where(mask[..., None], points, 0.0), normals, mask, forces,
                             center, ts)
    return SqueezeForces(forces=forces, balanced=residual <= defaults.VALIDATE_LP_BALANCE_TOL,
                         residual=residual, margin=np.zeros(n),
                         weights=np.zeros((n, m, 0)))

# --- simulation (traced) -------------------------------------------------------

def _quat_angle(q, q0):
    """Rotation angle between unit quaternions ``q`` (4,) and ``q0`` (4,)."""
    c = jnp.clip(jnp.abs(jnp.dot(q, q0)), 0.0, 1.0)
    return 2.0 * jnp.arccos(c)


def _run_one(mx, d0, state, force, *, obj_body, obj_qadr, squeeze_steps, disturb_steps,
             ramp_steps):
    """Squeeze, then one constant disturbance, for ONE grasp and direction.

    Both phases run in a single ``lax.scan`` over one traced ``mjx.step`` (the
    force is switched on at ``squeeze_steps``): one step trace instead of two
    halves the compile time, at the price of repeating the squeeze phase for
    each direction. The actuator set-points move linearly from ``ctrl0`` to
    ``ctrl`` over the first ``ramp_steps`` steps (a quasi-static close, no
    impact), then stay.

    Args:
      mx: ``mjx.Model``; d0: ``mjx.Data`` template.
      state: dict of the grasp's ``qpos`` (nq,) initial configuration (the
        object's free joint anywhere), ``ctrl`` (nu,) the squeeze's actuator
        set-points and ``ctrl0`` (nu,) the set-points at the start.
      force: (3,) disturbance force on the object's centre of mass.

    Returns:
      (disp (), rot (), squeeze_disp (), squeeze_rot (), finite ()): the
      disturbance's displacement/rotation from the squeezed pose, the
      squeeze's from the initial pose, and whether the state stayed finite.
    """
    from mujoco import mjx

    state = dict(state)
    ctrl0, ctrl1 = state.pop("ctrl0"), state.pop("ctrl")
    # The initial centre of mass from the free joint and the model's
    # body_ipos (the object body is a child of the world; saves tracing a
    # separate mjx.forward).
    d = d0.replace(ctrl=ctrl0, **state)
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
        a = jnp.minimum((t + 1).astype(ctrl0.dtype) / max(ramp_steps, 1), 1.0)
        d = d.replace(xfrc_applied=jnp.where(t >= squeeze_steps, loaded, zero),
                      ctrl=ctrl0 + a * (ctrl1 - ctrl0))
        return (mjx.step(mx, d), ref), None

    init = (d, (com0, quat0))
    (d, (com_s, quat_s)), _ = jax.lax.scan(step, init, jnp.arange(squeeze_steps + disturb_steps))
    disp, rot = pose(d, com_s, quat_s)
    s_disp, s_rot = pose_of(com_s, quat_s, com0, quat0)
    return disp, rot, s_disp, s_rot, jnp.all(jnp.isfinite(d.qpos))


def pose_of(com, quat, com0, quat0):
    """Displacement () and rotation angle () of pose (com, quat) from (com0, quat0)."""
    return jnp.linalg.norm(com - com0), _quat_angle(quat, quat0)


def _simulate_batch_impl(mx, d0, state, forces, *, obj_body, obj_qadr, squeeze_steps,
                         disturb_steps, ramp_steps):
    """:func:`_run_one` over grasps and directions: state leaves (B, ...), forces (B, 6, 3).

    The B x 6 runs are one flat vmap (a nested vmap traces and lowers
    slower). The model is an argument (not a closure) so that every call with
    the same shapes and options reuses one compiled program.
    """
    b, nd, _ = forces.shape
    one = functools.partial(_run_one, obj_body=obj_body, obj_qadr=obj_qadr,
                            squeeze_steps=squeeze_steps, disturb_steps=disturb_steps,
                            ramp_steps=ramp_steps)
    flat = jax.tree_util.tree_map(lambda a: jnp.repeat(a, nd, axis=0), state)
    out = jax.vmap(one, in_axes=(None, None, 0, 0))(mx, d0, flat, forces.reshape(b * nd, 3))
    disp, rot, s_disp, s_rot, fin = (a.reshape(b, nd) for a in out)
    return disp, rot, s_disp[:, 0], s_rot[:, 0], jnp.all(fin, axis=1)


_STATIC = ("obj_body", "obj_qadr", "squeeze_steps", "disturb_steps", "ramp_steps")
_simulate_batch = jax.jit(_simulate_batch_impl, static_argnames=_STATIC)
# Small CPU batches: XLA's backend optimisation costs more than it saves
# (defaults.VALIDATE_CPU_FAST_COMPILE_MAX).
_simulate_batch_fast_compile = jax.jit(
    _simulate_batch_impl, static_argnames=_STATIC,
    compiler_options={"xla_backend_optimization_level": 0})


def _batch_program(batch: int):
    if jax.default_backend() == "cpu" and batch <= defaults.VALIDATE_CPU_FAST_COMPILE_MAX:
        return _simulate_batch_fast_compile
    return _simulate_batch


def _initial_state(points, normals, mask, settings, rng, position_noise, forces=None):
    """qpos (N, nq) and ctrl (N, nu) for every grasp (host numpy), fingertip mode.

    ``forces`` (N, m, 3): the squeeze, unit strongest finger (default: the
    equal squeeze, ``n_i``); finger ``i``'s set-point is
    ``depth * forces_i`` past its touching position ``p_i - r n_i``, so its
    spring (``kp = F / depth``) pushes with ``F forces_i`` at contact.
    Position noise moves the fingers, not their forces.
    """
    n, m, _ = points.shape
    r = settings["fingertip_radius"]
    gap = START_GAP_REL * r
    depth = settings["squeeze_depth"]
    if forces is None:
        forces = normals
    if position_noise > 0:
        points = points + rng.normal(scale=position_noise, size=points.shape)
    start = points - (r + gap) * normals
    target = points - r * normals + depth * forces
    # Masked fingertips are parked far away and held there.
    park = np.broadcast_to((PARK_DISTANCE_REL * settings["extent"]
                            * (1.0 + np.arange(m, dtype=np.float64)))[None, :, None], (1, m, 3))
    start = np.where(mask[..., None], start, park)
    target = np.where(mask[..., None], target, park)
    obj = np.tile(np.array([0.0, 0, 0, 1, 0, 0, 0]), (n, 1))
    qpos = np.concatenate([obj, start.reshape(n, 3 * m)], axis=1)
    ctrl = target.reshape(n, 3 * m)
    return dict(qpos=qpos, ctrl=ctrl, ctrl0=start.reshape(n, 3 * m))


def _default_batch() -> int:
    platform = jax.default_backend()
    return (defaults.VALIDATE_BATCH_CPU if platform == "cpu"
            else defaults.VALIDATE_BATCH_ACCELERATOR)


def simulate(mesh, grasps, *, hand=None, friction: float, mask=None, mass: Optional[float] = None,
             fingertip_radius: Optional[float] = None, squeeze: float = SQUEEZE_RATIO,
             squeeze_mode: str = "balanced", squeeze_objective: str = SQUEEZE_OBJECTIVE,
             disturbance: float = DISTURBANCE_RATIO, max_displacement: Optional[float] = None,
             max_rotation: float = MAX_ROTATION, squeeze_steps: int = SQUEEZE_STEPS,
             disturb_steps: int = DISTURB_STEPS, timestep: float = TIMESTEP,
             iterations: int = SOLVER_ITERATIONS, ls_iterations: int = LS_ITERATIONS,
             condim: int = 3, cone: str = CONE, position_noise: float = 0.0, seed: int = 0,
             batch_size: Optional[int] = None,
             progress: Optional[Callable[[int, int], None]] = None) -> ValidationResult:
    """Simulate each grasp under six disturbances in MJX (the module doc's protocol).

    Two contact models share the protocol (squeeze, six disturbances, the
    success thresholds) and the batched MJX program:

    * ``hand=None``: fingertip spheres, one per contact, position-controlled
      to press with the squeeze forces (module doc, item 3).
    * ``hand=`` a :class:`gqjax.hands.Hand`: the hand itself at its planned
      configuration (:func:`build_hand_model`). The hand's base is fixed and
      the object starts at the planned pose relative to it (the planned
      wrist pose, inverted); its collision geoms touch the object (spheres,
      capsules, boxes and meshes as they are; cylinders and ellipsoids
      through spheres covering them, see :data:`MESH_COLLIDING_GEOMS`); the
      six disturbances act along the object frame's axes; every planned
      joint is held by a position actuator whose set-point is the planned
      value plus ``tau_j / kp_j`` with ``tau = F sum_i J_i^T f_i``
      (``J_i`` the Jacobian of contact point ``i`` on its fingertip's body at
      the plan, ``f_i`` the same squeeze
      forces as the fingertip mode's, from the grasp's contacts: ``.points``
      when the grasps have them, else the fingertip sites), so each finger
      presses on the object with its share of the squeeze and a tip that
      stopped short of the surface (within ``HAND_SQUEEZE_DEPTH_REL`` of the
      extent) still closes onto it. Limits of the hand mode: the base
      (wrist) is rigidly fixed, i.e. an ideal arm; joint limits, fixed
      tendons and equality constraints of the MJCF are kept, its own
      actuators and sensors are replaced or dropped, self-collisions between
      fingers are off, geoms of types with no sphere cover are left out of
      contact (listed in ``settings["excluded_geoms"]``); the hand's
      friction is the ``friction`` given, not the MJCF's; a finger with
      fewer joints than 3 presses with the part of ``f_i`` its joints can
      push (``J_i^T f_i``) and its links carry the rest; only the built-in
      hands are tested in
      simulation (the Shadow Hand builds and loads into MJX, untested beyond
      that).

    Args:
      mesh: ``trimesh.Trimesh`` or mesh path (metres). The object simulated is
        its convex hull.
      grasps: fingertip mode: an object with ``.points`` and ``.normals``
        (both (N, m, 3); e.g. :class:`gqjax.plan.PlanResult`) or a tuple
        ``(points, normals)``; normals point INTO the object; a single grasp
        (m, 3) is accepted as N = 1. Hand mode: an object with ``.qpos``
        (N, nq) hand configurations, ``.wrist_pos`` (N, 3),
        ``.wrist_quat`` (N, 4) (the hand frame in the object frame),
        ``.normals`` (N, m, 3) at the m fingertips and optionally
        ``.points`` (N, m, 3), e.g. :class:`gqjax.plan.HandPlanResult`.
      hand: ``None`` (fingertip spheres) or the :class:`gqjax.hands.Hand`
        the grasps were planned with (loaded from a file, or a built-in).
      friction: Coulomb coefficient of every contact.
      mask: optional (N, m) bool; fingertip mode: unset contacts get no
        fingertip; hand mode: unset fingertips do not add to the squeeze.
      mass: object mass (kg); default hull volume x :data:`DENSITY`.
      fingertip_radius: sphere radius (m); default a fraction of the extent
        (fingertip mode only).
      squeeze: the strongest finger's squeeze force, in object weights.
      squeeze_mode: ``"balanced"`` (forces in equilibrium,
        :func:`balanced_squeeze`) or ``"equal"`` (every finger ``F`` along
        its normal).
      squeeze_objective: the balanced squeeze LP's objective,
        ``"finger"`` (default: every finger's least normal force and friction
        margin, against the strongest finger's force) or ``"edge"`` (the
        least edge weight per unit total force); see :func:`balanced_squeeze`.
      disturbance: disturbance force, in object weights.
      max_displacement: success threshold on the centre-of-mass displacement
        (m); default :data:`MAX_DISPLACEMENT_REL` x the hull's largest extent.
      max_rotation: success threshold on rotation (rad).
      squeeze_steps, disturb_steps, timestep: the protocol's time line.
      iterations, ls_iterations: MJX constraint-solver iterations.
      condim: 3 (frictional point contact) or 4 (plus torsional friction).
      cone: MuJoCo friction cone, ``"elliptic"`` or ``"pyramidal"`` (see
        :func:`build_model`).
      position_noise: std (m) of Gaussian noise added to the contact points
        (fingertip mode) or to the wrist position (hand mode) before the
        simulation (0: none); drawn from ``seed``. The squeeze forces are
        those of the nominal grasp.
      seed: seed of that noise; results are deterministic for a fixed seed.
      batch_size: grasps per device batch (default
        ``defaults.VALIDATE_BATCH_ACCELERATOR`` on an accelerator,
        ``VALIDATE_BATCH_CPU`` on CPU, at most N). Batches are padded, so
        every batch reuses one compiled program.
      progress: optional ``progress(done, total)`` called after each batch
        (grasps done so far).

    The simulation runs in JAX's default float precision (float32, or
    float64 with ``jax_enable_x64``), which is what ``mjx.put_model`` gives;
    MJX does not support mixing the two. The squeeze LP runs in float64.

    Returns:
      :class:`ValidationResult`.

    Raises:
      ValueError: malformed grasps, non-positive settings, an unknown
        squeeze mode, a hand without a usable MJCF.
    """
    from mujoco import mjx

    t0 = time.perf_counter()
    disturbance = _positive("disturbance", disturbance)
    max_rotation = _positive("max_rotation", max_rotation)
    if squeeze_mode not in SQUEEZE_MODES:
        raise ValueError(f"squeeze_mode must be one of {SQUEEZE_MODES}, got {squeeze_mode!r}")
    if squeeze_objective not in SQUEEZE_OBJECTIVES:
        raise ValueError(f"squeeze_objective must be one of {SQUEEZE_OBJECTIVES}, got "
                         f"{squeeze_objective!r}")
    for name, v in (("squeeze_steps", squeeze_steps), ("disturb_steps", disturb_steps)):
        if int(v) != v or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v}")
    if position_noise < 0:
        raise ValueError(f"position_noise must be >= 0, got {position_noise}")
    timestep = _positive("timestep", timestep)
    if batch_size is not None and (int(batch_size) != batch_size or batch_size < 1):
        raise ValueError(f"batch_size must be a positive integer, got {batch_size}")
    rng = np.random.default_rng(seed)
    mesh = load_mesh(mesh)    # once: the model and the hull test below share it
    if hand is None:
        points, normals, mask = _as_grasps(grasps, mask)
        n, m, _ = points.shape
        bs = min(n, int(batch_size or _default_batch()))
        mj_model, settings = build_model(mesh, m, friction=friction, mass=mass,
                                         fingertip_radius=fingertip_radius, squeeze=squeeze,
                                         timestep=timestep, iterations=iterations,
                                         ls_iterations=ls_iterations, condim=condim,
                                         cone=cone)
        sq = _squeeze(points, normals, mask, settings, squeeze_mode, bs,
                      objective=squeeze_objective)
        state = _initial_state(points, normals, mask, settings, rng, float(position_noise),
                               forces=sq.forces)
        rot_obj = np.broadcast_to(np.eye(3), (n, 3, 3))
        obj_name = "object"
    else:
        from gqjax.hands import Hand

        if not isinstance(hand, Hand):
            raise ValueError(f"hand must be a gqjax.hands.Hand, got {type(hand).__name__}")
        if fingertip_radius is not None:
            raise ValueError("fingertip_radius applies to fingertip spheres (hand=None) only")
        qpos, wpos, wquat, normals, mask = _as_hand_grasps(grasps, hand, mask)
        points = getattr(grasps, "points", None)
        if points is not None:
            points = np.asarray(points, np.float64).reshape(normals.shape)
            if not np.all(np.isfinite(points[mask])):
                raise ValueError("points must be finite where the mask is set")
        n, m = mask.shape
        bs = min(n, int(batch_size or _default_batch()))
        mj_model, settings = build_hand_model(mesh, hand, friction=friction, mass=mass,
                                              squeeze=squeeze, timestep=timestep,
                                              iterations=iterations,
                                              ls_iterations=ls_iterations, condim=condim,
                                              cone=cone)
        state, rot_obj, sq = _hand_initial_state(mj_model, hand, settings, qpos, wpos, wquat,
                                                 normals, mask, rng, float(position_noise),
                                                 points=points, squeeze_mode=squeeze_mode,
                                                 batch_size=bs,
                                                 squeeze_objective=squeeze_objective)
        obj_name = HAND_OBJECT
    max_disp = (MAX_DISPLACEMENT_REL * settings["extent"] if max_displacement is None
                else _positive("max_displacement", max_displacement))
    # The six directions are the object frame's axes (the world's in
    # fingertip mode): (N, 6, 3) world forces.
    state["forces"] = np.einsum("nij,dj->ndi", rot_obj, DIRECTIONS) * (
        disturbance * settings["weight"])

    ramp = min(int(defaults.VALIDATE_SQUEEZE_RAMP_STEPS), int(squeeze_steps))
    mx = mjx.put_model(mj_model)
    d0 = mjx.make_data(mx)
    dtype = d0.qpos.dtype
    obj_body = mj_model.body(obj_name).id
    obj_qadr = int(mj_model.jnt_qposadr[mj_model.joint(obj_name).id])
    fn = functools.partial(_batch_program(bs), mx, d0, obj_body=obj_body, obj_qadr=obj_qadr,
                           squeeze_steps=int(squeeze_steps), disturb_steps=int(disturb_steps),
                           ramp_steps=ramp)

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
        if progress is not None:
            progress(min(start + bs, n), n)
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
                    disturbance_force=disturbance * settings["weight"],
                    max_displacement=max_disp, max_rotation=max_rotation,
                    squeeze_steps=int(squeeze_steps), disturb_steps=int(disturb_steps),
                    squeeze_time=int(squeeze_steps) * timestep, squeeze_ramp_steps=ramp,
                    disturb_time=int(disturb_steps) * timestep,
                    directions=DIRECTIONS.tolist(), position_noise=float(position_noise),
                    seed=int(seed), dtype=str(dtype), num_grasps=n, num_contacts=m,
                    batch_size=bs, squeeze_mode=squeeze_mode,
                    reference="squeeze: initial pose; disturbance: squeezed pose")
    if squeeze_mode == "balanced":
        settings.update(lp_cone=_lp_cone(settings["cone"]), squeeze_objective=squeeze_objective,
                        lp_penalty=float(defaults.VALIDATE_LP_PENALTY),
                        balance_tol=float(defaults.VALIDATE_LP_BALANCE_TOL))
    if hand is None:
        settings.update(mode="fingertips", start_gap=START_GAP_REL * settings["fingertip_radius"])
    agree = HullAgreement(None, None, None)
    if points is not None:
        _, hull, extent, _, _ = _object_of(mesh, friction, mass)
        dist_tol = float(defaults.VALIDATE_ON_HULL_DIST_REL) * extent
        angle_tol = float(defaults.VALIDATE_ON_HULL_ANGLE)
        agree = contacts_on_hull(hull, points, normals, mask, distance_tol=dist_tol,
                                 angle_tol=angle_tol)
        settings.update(on_hull_distance_tol=dist_tol, on_hull_angle_tol=angle_tol,
                        off_hull_grasps=int(np.sum(~agree.on_hull)))
    return ValidationResult(success=success, displacement=disp, rotation=rot,
                            squeeze_displacement=s_disp, squeeze_rotation=s_rot, held=held,
                            settings=settings, wall_time=time.perf_counter() - t0,
                            squeeze_forces=sq.forces * settings["squeeze_force"],
                            balanced=np.asarray(sq.balanced, bool),
                            squeeze_residual=np.asarray(sq.residual, np.float64),
                            squeeze_margin=np.asarray(sq.margin, np.float64),
                            on_hull=agree.on_hull, hull_offset=agree.offset,
                            hull_angle=agree.angle)


def protocol_lines(settings: dict) -> list:
    """The protocol of a result's ``settings`` in words, with its numbers (for printing)."""
    s = settings
    mm = 1e3 * float(s["max_displacement"])
    deg = float(np.degrees(s["max_rotation"]))
    dt_ms = 1e3 * float(s["timestep"])
    if s.get("mode") == "hand":
        fingers = (f"hand {s.get('hand', '?')} (base fixed), joint set-points closed by "
                   f"tau = sum_i J_i^T f_i, joint inertia >= "
                   f"{float(s.get('joint_mass_ratio', 0.0)):g} x m L^2 (armature)")
    else:
        fingers = (f"fingertip spheres r {1e3 * float(s['fingertip_radius']):.3g} mm, "
                   f"set-points f_i / kp past the surface (kp {float(s['kp']):.3g} N/m)")
    if s.get("squeeze_mode") == "equal":
        how = "equal: every finger along its normal"
    else:
        how = ("balanced: zero net wrench, forces in MJX's 4-edge friction pyramid (LP)"
               if s.get("lp_cone") == "mujoco" else
               f"balanced: zero net wrench, forces in {s.get('lp_cone')}-edge pyramids "
               f"inscribed in the friction cones (LP)")
        how += {"finger": ", maximising every finger's least normal force and friction "
                          "margin per unit of the strongest finger's",
                "edge": ", maximising the least edge weight per unit total normal force"
                }.get(s.get("squeeze_objective"), "")
    flag = ""
    if "on_hull_distance_tol" in s:
        flag = (f"; grasps with a contact > {1e3 * float(s['on_hull_distance_tol']):.3g} mm "
                f"inside it or a normal > {np.degrees(float(s['on_hull_angle_tol'])):.3g} deg "
                f"off its normals are flagged on_hull = False, untested")
    return [
        f"squeeze ({how}): strongest finger {float(s['squeeze_force']):.3g} N = "
        f"{float(s['squeeze_ratio']):g} x m g (mass {float(s['mass']):.3g} kg), "
        f"{int(s['squeeze_steps'])} steps of {dt_ms:g} ms ({float(s['squeeze_time']):g} s, "
        f"set-points ramped over the first {int(s['squeeze_ramp_steps'])}); {fingers}",
        f"disturbance: {float(s['disturbance_force']):.3g} N = "
        f"{float(s['disturbance_ratio']):g} x m g on the centre of mass along +-x, +-y, +-z "
        f"(object frame), each for {int(s['disturb_steps'])} steps ({float(s['disturb_time']):g}"
        f" s) from the squeezed state; no gravity otherwise",
        f"success: the squeeze and each of the 6 disturbances move the centre of mass "
        f"< {mm:.3g} mm and turn the object < {deg:.3g} deg",
        f"contacts: MuJoCo {s['cone']} cones, condim {s['condim']}, friction "
        f"{float(s['friction']):g} (torsional {float(s['friction_torsional']):g}, rolling "
        f"{float(s['friction_rolling']):g}), solref {_fmt(s['solref'])}, "
        f"solimp {_fmt(s['solimp'])}, margin {float(s['margin']):g}, gap {float(s['gap']):g}; "
        f"object: convex hull ({s['hull_vertices']} vertices{flag}); Newton up to "
        f"{s['solver_iterations']} iterations",
    ]
