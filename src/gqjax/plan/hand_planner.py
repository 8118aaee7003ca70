"""Hand-level grasp planner: MJX kinematics + the certified quality, optax.

Each seed is a hand configuration ``theta = (wrist position, wrist quaternion,
joint values)``.  MJX forward kinematics (:func:`gqjax.hands.hand_forward`)
maps it to the fingertip sites ``s_i`` and the hand's collision spheres; the
contacts are the projections ``p_i = proj(s_i)`` onto the object surface with
their inward normals ``n_i`` (:func:`gqjax.geometry.surface.project`).  The objective
of every seed, all seeds in one batch, is

    J = Q(p, n) - w_c   * sum_i |d(s_i) - r_i| / size           (touch)
                - w_pen * sum_k relu(rho_k - phi(c_k)) / size        (no penetration)
                - w_lim * sum_j [relu(u_j - 1) + relu(-u_j)]     (joint limits)
                - w_lim * sum_t tendon-limit violation / range_t  (joint couplings)

with ``d`` the exact distance to the surface, ``r_i`` the fingertip's contact
radius, ``phi`` the object's signed-distance grid (negative inside; built on
the host with winding-number signs, so open meshes work), ``c_k, rho_k`` the
collision spheres, and ``u_j`` the joints normalised to their range.  The
penalties are exact (linear): above finite weights their minimisers touch,
do not penetrate and respect the limits, where squared penalties would leave
a residual.  The penetration penalty starts at zero depth; its tolerance
(:func:`penetration_tolerance`, by default a tenth of the hand's smallest
collision sphere) only decides validity (a penalty starting at the tolerance
let the ascent sink links that deep for free).  The ascent reads depths off
the grid; the returned grasps' depths and validity come from the exact
signed distance (:func:`exact_validity`).  Q, the engine's signed
Ferrari-Canny quality at the projected contacts, is the potential quality of
the grasp the fingertips are reaching for; it equals the grasp's quality
once they touch.

Parameters are normalised so one Adam learning rate serves all of them: the
wrist position in object sizes, the quaternion as is (renormalised every
step), joints in units of their range.  Seeds start from area-weighted
surface points: the hand's approach axis points into the object there, the
grasp centre (mean fingertip of the initial pose) sits inside the object, and
the roll about the approach axis is random.

Self-collisions between fingers and MuJoCo's equality constraints are not
modelled (kinematics only); fixed tendons that couple joints (the Shadow
Hand's distal joints) are, through their length limits.
"""

from __future__ import annotations

import functools
import time
from typing import Callable, NamedTuple, Optional, Union

import jax
import jax.numpy as jnp
import numpy as np
import optax

from gqjax import defaults
from gqjax.plan import export_cache
from gqjax.geometry import surface as surface_lib
from gqjax.hands import Hand, hand_arrays, hand_forward
from gqjax.hands.kinematics import HandArrays, mat_to_quat
from gqjax.metrics.gws import ferrari_canny
from gqjax.wrench.model import GraspModel
from gqjax.plan.contact_planner import (_DEFAULT_OPTIMIZER, RESTART_REL, RESTARTS, commit,
                                        init_optimizer, make_schedule, reset_rows,
                                        resolve_model, restart_steps, safe_quality,
                                        seed_from_key, set_learning_rate, sort_order,
                                        tree_where)
from gqjax.engine import Config, Quality

sg = jax.lax.stop_gradient

# Default Adam learning rate (normalised units per step).
LEARNING_RATE = 0.02
# The touch, penetration and joint-limit tolerances live in gqjax.defaults;
# aliases for callers that read them from here (tests, benchmarks).
CONTACT_TOL_REL = defaults.CONTACT_TOL_REL
PENETRATION_TOL_RADIUS_REL = defaults.PENETRATION_TOL_RADIUS_REL
# Seeds start with the grasp centre this far (fraction of the distance from
# the sampled surface point to the object centre) inside the object.
INIT_DEPTH_RANGE = (0.2, 0.8)
# Noise on the initial normalised joints.
INIT_JOINT_NOISE = 0.05


class HandPlanResult(NamedTuple):
    """Planned hand grasps, sorted best first (valid before invalid).

    Attributes:
      qpos: (S, nq) full MuJoCo configurations of the hand model.
      joints: (S, J) the planned joints (``hand.joint_names``).
      wrist_pos: (S, 3) hand-frame origin in the object frame.
      wrist_quat: (S, 4) hand-frame orientation ``[w, x, y, z]`` (unit).
      points: (S, m, 3) contacts (fingertip projections on the surface).
      normals: (S, m, 3) unit inward normals there.
      tips: (S, m, 3) fingertip sites.
      quality: :class:`gqjax.Quality` of the contacts (engine values).
      contact_gap: (S, m) ``|s_i - p_i| - r_i`` (0 when touching).
      penetration: (S,) deepest collision-sphere penetration beyond the
        tolerance, in metres (exact distance).
      valid: (S,) touching, not penetrating beyond the tolerance (exact
        distance), inside joint limits.
      objective: (S,) J.
      faces: (S, m) contact faces (input mesh indices).
      initial_quality: (S,) value at the initial configuration.
      history: dict of numpy arrays (T = steps + 1 rows): ``quality``,
        ``objective``, ``valid`` (T, S) in seed order; ``time``,
        ``learning_rate``, ``best_so_far`` (best valid quality) (T,).
      order: (S,) original seed of each row.
      wall_time: seconds for the call (compilation included).
      penetration_depth: (S,) deepest collision-sphere penetration in
        metres, tolerance not subtracted (``max(r_k - d(c_k), 0)`` with the
        exact signed distance ``d``, not the grid).
      limit_violation: (S,) largest joint-limit violation (fraction of the
        joint's range) plus the summed tendon-limit violations (fraction of
        their ranges) at the returned configuration (joints are clipped to
        their limits first, so only couplings can leave a violation).
      penetration_tol: the penetration tolerance ``valid`` used, in metres
        (:func:`penetration_tolerance`).
    """

    qpos: jax.Array
    joints: jax.Array
    wrist_pos: jax.Array
    wrist_quat: jax.Array
    points: jax.Array
    normals: jax.Array
    tips: jax.Array
    quality: Quality
    contact_gap: jax.Array
    penetration: jax.Array
    valid: jax.Array
    objective: jax.Array
    faces: jax.Array
    initial_quality: jax.Array
    history: dict
    order: np.ndarray
    wall_time: float
    penetration_depth: Optional[jax.Array] = None
    limit_violation: Optional[jax.Array] = None
    penetration_tol: Optional[float] = None


class HandParams(NamedTuple):
    pos: jax.Array    # (S, 3) wrist position in object sizes about the centre
    quat: jax.Array   # (S, 4)
    u: jax.Array      # (S, J) joints normalised to [0, 1] over their range


class HandWeights(NamedTuple):
    contact: jax.Array
    penetration: jax.Array
    limits: jax.Array
    contact_tol: jax.Array
    penetration_tol: jax.Array


def _joints(ha: HandArrays, u):
    return ha.lower + (ha.upper - ha.lower) * u


def _hand_one(surface, grid, ha, mx, d0, w: HandWeights, pos, quat, u):
    """Geometry and penalties of one configuration (vmapped by the step)."""
    size = surface.size
    wrist = surface.center + size * pos
    pose = hand_forward(ha, mx, d0, wrist, quat, _joints(ha, u))
    pr = jax.vmap(lambda s: surface_lib.project(surface, s))(pose.tips)
    gap = pr.distance - ha.tip_radius
    phi = jax.vmap(lambda c: surface_lib.sdf(grid, c))(pose.spheres)
    raw = jax.nn.relu(ha.sphere_radius - phi)
    depth = jax.nn.relu(ha.sphere_radius - phi - w.penetration_tol)
    lim = jnp.where(ha.limited, jax.nn.relu(u - 1.0) + jax.nn.relu(-u), 0.0)
    q_j = _joints(ha, u)
    if ha.tendon_matrix.shape[0]:
        length = ha.tendon_matrix @ q_j + ha.tendon_offset
        width = jnp.maximum(ha.tendon_upper - ha.tendon_lower, jnp.finfo(u.dtype).eps)
        tend = (jax.nn.relu(length - ha.tendon_upper) + jax.nn.relu(ha.tendon_lower - length)) / width
        tend_sum = jnp.sum(tend)
    else:
        tend_sum = jnp.zeros((), u.dtype)
    penalty = (w.contact * jnp.sum(jnp.abs(gap)) / size
               + w.penetration * jnp.sum(raw) / size
               + w.limits * (jnp.sum(lim) + tend_sum))
    # ``depth`` is already the penetration beyond the tolerance: valid when
    # none is left (a sphere sunk at most ``penetration_tol``; comparing
    # ``depth`` with the tolerance again let spheres sink twice as deep).
    fit = ((jnp.max(jnp.abs(gap)) <= w.contact_tol)
           & (jnp.max(lim, initial=0.0) <= defaults.LIMIT_TOL_REL)
           & (tend_sum <= defaults.LIMIT_TOL_REL))
    valid = fit & (jnp.max(depth, initial=0.0) <= 0.0)
    # The returned grasps' depths come from the exact distance
    # (exact_validity); the grid's are only the ascent's.
    aux = dict(point=pr.point, normal=pr.normal, face=pr.face, gap=gap, tips=pose.tips,
               qpos=pose.qpos, wrist=wrist, limit=jnp.max(lim, initial=0.0) + tend_sum,
               fit=fit, spheres=pose.spheres)
    return penalty, valid, aux


def _hand_objective(params: HandParams, surface, grid, ha, mx, d0, model, w, config):
    one = functools.partial(_hand_one, surface, grid, ha, mx, d0, w)
    penalty, valid, aux = jax.vmap(one)(params.pos, params.quat, params.u)
    q = ferrari_canny(aux["point"], aux["normal"], model, config=config)
    J = safe_quality(q.value) - penalty
    return -jnp.sum(J), (J, q, valid, aux)


def _hand_step(params, opt_state, surface, grid, ha, mx, d0, model, w, *, optimizer, config):
    """One evaluation + optimiser step of all seeds (arguments committed, see
    :func:`gqjax.plan.contact_planner.commit`).

    Returns ``(params_new, opt_state, (J, q, valid, aux, grad of -sum J))``.
    """
    args = commit((params, opt_state, surface, grid, ha, mx, d0, model, w))
    step = functools.partial(_hand_step_jit, optimizer=optimizer, config=config)
    if optimizer is not _DEFAULT_OPTIMIZER:
        # A user's optimizer is code known only by identity: nothing to key on.
        return step(*args)
    # Tracing this step (MJX kinematics, the engine, their gradient) costs
    # seconds in every new process; the CLI keeps it exported on disk.
    return export_cache.call("hand_step", step, args, static=("optax-adam-injected", config))


@functools.partial(jax.jit, static_argnames=("optimizer", "config"))
def _hand_step_jit(params, opt_state, surface, grid, ha, mx, d0, model, w, *, optimizer,
                   config):
    (_, (J, q, valid, aux)), g = jax.value_and_grad(_hand_objective, has_aux=True)(
        params, surface, grid, ha, mx, d0, model, w, config)
    updates, opt_state = optimizer.update(g, opt_state, params)
    new = optax.apply_updates(params, updates)
    qn = new.quat / jnp.linalg.norm(new.quat, axis=-1, keepdims=True)
    new = new._replace(quat=sg(qn))
    return new, opt_state, (J, q, valid, aux, g)


# ---------------------------------------------------------------------------
# Initialisation (host)
# ---------------------------------------------------------------------------

def _rotation_between(a, b):
    """Rotation matrix taking unit vector a to unit vector b."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1 + defaults.ANTIPARALLEL_TOL:
        # Opposite: rotate by pi about any axis orthogonal to a.
        axis = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def _axis_angle(axis, ang):
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K


def initial_configurations(prepared, hand: Hand, num_seeds: int, seed: int):
    """Seed configurations around area-weighted surface points (host).

    Returns:
      ``(wrist_pos (S, 3), wrist_quat (S, 4), u (S, J))`` as numpy arrays,
      positions in metres (object frame).
    """
    rng = np.random.default_rng(seed)
    pts, faces = prepared.sample(num_seeds, seed=seed)
    n_in = np.asarray(prepared.surface.face_normals, np.float64)[faces]
    c = prepared.center
    span = hand.joint_upper - hand.joint_lower
    u0 = (hand.initial_joints() - hand.joint_lower) / np.where(span > 0, span, 1.0)
    pos = np.zeros((num_seeds, 3))
    quat = np.zeros((num_seeds, 4))
    u = np.clip(u0[None] + INIT_JOINT_NOISE * rng.standard_normal((num_seeds, len(u0))), 0, 1)
    lo_d, hi_d = INIT_DEPTH_RANGE
    for s in range(num_seeds):
        to_c = c - pts[s]
        dist = np.linalg.norm(to_c)
        a = n_in[s] + (to_c / dist if dist > 0 else 0.0)
        a = a / np.linalg.norm(a) if np.linalg.norm(a) > defaults.INIT_APPROACH_MIN else n_in[s]
        reach = max(dist, defaults.INIT_DEPTH_MIN_REL * prepared.size)
        g = pts[s] + a * rng.uniform(lo_d, hi_d) * reach
        R = _axis_angle(a, rng.uniform(0, 2 * np.pi)) @ _rotation_between(hand.approach, a)
        pos[s] = g - R @ hand.palm_point
        quat[s] = mat_to_quat(R)
    return pos, quat, u


def _restart(prepared, hand, params, opt_state, value, valid, S, seed, dt):
    """Re-initialise stalled seeds (host), zeroing their optimiser state."""
    # Stalled by quality alone: a seed still reaching for its contacts (not
    # yet valid) keeps going while its potential grasp is good.
    v = np.asarray(value, np.float64)
    fin = np.isfinite(v)
    best = np.max(v[fin]) if fin.any() else 0.0
    mask = ~(fin & (v > RESTART_REL * max(best, 0.0)))
    if not mask.any():
        return params, opt_state
    pos, quat, u = initial_configurations(prepared, hand, S, seed)
    fresh = HandParams(pos=_to_device((pos - prepared.center) / prepared.size, dt),
                       quat=_to_device(quat, dt), u=_to_device(u, dt))
    return _reseed_rows(*commit((mask, fresh, params, opt_state)))


def _to_device(x, dtype):
    """Host array to device, rounded on the host (``jnp.asarray`` would compile
    a copy program per shape, in every process)."""
    return jax.device_put(np.asarray(x, np.dtype(dtype)))


# The planner loop's per-seed selections as single programs: run eagerly they
# were a dozen small programs each, every one traced and compiled (or loaded
# from the compilation cache) again in every process.
@jax.jit
def _reseed_rows(mask, fresh, params, opt_state):
    return tree_where(mask, fresh, params), reset_rows(opt_state, mask, mask.shape[0])


@jax.jit
def _keep_best(best, cur):
    """``cur`` where it beats ``best`` (valid first, then higher J), per seed."""
    (best_j, best_valid, _), (j, valid, _) = best, cur
    better = (valid & ~best_valid) | ((valid == best_valid) & (j > best_j))
    return tree_where(better, cur, best)


def penetration_tolerance(hand: Hand, size: float, penetration_tol: Optional[float] = None
                          ) -> float:
    """How deep a collision sphere may sink before a grasp is not valid (metres).

    Args:
      hand: the hand; its smallest positive collision-sphere (or fingertip)
        radius sets the default.
      size: the object's size (metres), for a relative ``penetration_tol``.
      penetration_tol: ``None`` for the default,
        ``defaults.PENETRATION_TOL_RADIUS_REL`` of that radius (0.8 mm for
        ``three_finger()``); a float is a fraction of the object size.
    Raises:
      ValueError: a negative or non-finite ``penetration_tol``, or a hand
        without a positive radius and no ``penetration_tol``.
    """
    if penetration_tol is None:
        # Mesh geoms become radius-0 vertex spheres: they set no length scale.
        radii = np.concatenate([np.ravel(hand.sphere_radius), np.ravel(hand.tip_radius)])
        radii = radii[np.isfinite(radii) & (radii > 0)]
        if not radii.size:
            raise ValueError(f"hand {hand.name!r} has no sphere of positive radius to scale "
                             "the penetration tolerance; pass penetration_tol")
        return defaults.PENETRATION_TOL_RADIUS_REL * float(np.min(radii))
    v = float(penetration_tol)
    if not (np.isfinite(v) and v >= 0):
        raise ValueError(f"penetration_tol must be finite and >= 0, got {penetration_tol}")
    return v * float(size)


@jax.jit
def _exact_depth(surface, spheres, radius):
    """(S,) deepest penetration of spheres (S, K, 3) of radii (K,), exact distance."""
    def one(centres):
        sd = jax.vmap(lambda x: surface_lib.signed_distance(surface, x))(centres)
        return jnp.max(jax.nn.relu(radius - sd), initial=0.0)

    return jax.lax.map(one, spheres, batch_size=defaults.EXACT_DEPTH_BATCH)


def exact_validity(surface, aux, radius, tol: float):
    """The final validity test, penetration by the exact distance (host).

    The ascent sees the SDF grid, whose trilinear interpolation misses depth
    near edges and creases by up to a fraction of a cell; the verdict on a
    returned grasp uses the exact signed distance (nearest face, winding
    number) of every collision sphere instead.

    Args:
      surface: the object's :class:`gqjax.geometry.surface.Surface`.
      aux: the batch's geometry from ``_hand_one`` (``spheres`` (S, K, 3) and
        ``fit`` (S,): touching and inside the limits).
      radius: (K,) collision-sphere radii.
      tol: the penetration tolerance in metres (:func:`penetration_tolerance`).
    Returns:
      ``(valid (S,) bool, depth (S,))`` numpy arrays, depth in metres.
    """
    depth = np.asarray(_exact_depth(surface, aux["spheres"], radius), np.float64)
    return np.asarray(aux["fit"], bool) & (depth <= tol), depth


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------

def plan_hand(mesh, hand: Hand, model: GraspModel, *, num_seeds: int = 256, steps: int = 200,
              key=None, learning_rate: float = LEARNING_RATE,
              schedule: Union[str, Callable, None] = "cosine",
              optimizer: Optional[optax.GradientTransformation] = None,
              contact_weight: float = 1.0, penetration_weight: float = 1.0,
              limit_weight: float = 1.0, contact_tol: float = defaults.CONTACT_TOL_REL,
              penetration_tol: Optional[float] = None,
              sdf_resolution: int = surface_lib.SDF_RESOLUTION, sdf_grid=None,
              restarts: int = RESTARTS, init=None,
              config: Optional[Config] = None, time_budget: Optional[float] = None,
              dtype=None,
              progress: Optional[Callable[[int, int], None]] = None) -> HandPlanResult:
    """Plan hand configurations whose fingertip contacts maximise the quality.

    Args:
      mesh: ``trimesh.Trimesh``, mesh path, or :class:`gqjax.geometry.surface.PreparedMesh`.
      hand: :class:`gqjax.hands.Hand` (e.g. ``gqjax.hands.three_finger()``).
      model: :class:`gqjax.GraspModel` for the contacts (``"radius"`` torque
        scale resolved on the mesh).
      num_seeds: configurations optimised in parallel.
      steps: optimiser steps.
      key: JAX PRNG key or int for the initial configurations.
      learning_rate: peak Adam step (normalised units).
      schedule: as :func:`gqjax.plan.plan_contacts`.
      optimizer: optional optax optimizer replacing Adam + schedule.
      contact_weight, penetration_weight, limit_weight: penalty weights.
      contact_tol: touch tolerance, a fraction of the object size.
      penetration_tol: ``None`` (default) for the hand's tolerance, or a
        fraction of the object size (see :func:`penetration_tolerance`).
        Valid grasps are checked with the exact distance at the end.
      sdf_resolution: nodes per axis of the SDF grid.
      sdf_grid: a prebuilt :class:`gqjax.geometry.surface.SDFGrid` (reuse across calls).
      restarts: how many times (evenly spaced) seeds whose (potential)
        quality is not positive or below ``RESTART_REL`` of the best are
        re-initialised (0: never).
      init: optional ``(wrist_pos (S, 3), wrist_quat (S, 4), joints (S, J))``.
      config: engine :class:`gqjax.Config`.
      time_budget: stop early after this many seconds.
      progress: optional ``progress(done, total)`` after each optimiser step
        (the CLI's progress bar).
      dtype: float dtype (default JAX's default float).
    Returns:
      :class:`HandPlanResult`, best first.
    """
    from mujoco import mjx

    t0 = time.perf_counter()
    if not isinstance(hand, Hand):
        raise ValueError(f"hand must be a gqjax.hands.Hand, got {type(hand).__name__}")
    if int(num_seeds) < 1 or int(steps) < 0:
        raise ValueError("num_seeds must be >= 1 and steps >= 0")
    S = int(num_seeds)
    lr_fn = make_schedule(learning_rate, steps, schedule)
    prepared = surface_lib.as_prepared(mesh, dtype=dtype)
    model = resolve_model(model, prepared)
    surf = prepared.surface
    dt = prepared.dtype
    size = prepared.size
    grid = sdf_grid if sdf_grid is not None else prepared.sdf_grid(resolution=sdf_resolution)
    ha = hand_arrays(hand, dt)
    mx = hand.mjx_model
    d0 = mjx.make_data(mx)
    pen_tol = penetration_tolerance(hand, size, penetration_tol)
    w = HandWeights(contact=jnp.asarray(contact_weight, dt),
                    penetration=jnp.asarray(penetration_weight, dt),
                    limits=jnp.asarray(limit_weight, dt),
                    contact_tol=jnp.asarray(contact_tol * size, dt),
                    penetration_tol=jnp.asarray(pen_tol, dt))

    if init is None:
        pos0, quat0, u0 = initial_configurations(prepared, hand, S, seed_from_key(key))
    else:
        pos0, quat0, j0 = (np.asarray(a, np.float64) for a in init)
        if pos0.shape != (S, 3) or quat0.shape != (S, 4) or j0.shape != (S, hand.num_joints):
            raise ValueError(f"init must be ((S,3), (S,4), (S,{hand.num_joints})) with S={S}")
        span = hand.joint_upper - hand.joint_lower
        u0 = (j0 - hand.joint_lower) / np.where(span > 0, span, 1.0)
    params = HandParams(pos=_to_device((pos0 - prepared.center) / size, dt),
                        quat=_to_device(quat0 / np.linalg.norm(quat0, axis=1, keepdims=True), dt),
                        u=_to_device(u0, dt))

    opt, opt_state, inject = init_optimizer(optimizer, params, dt)
    hist_q, hist_j, hist_v, hist_t, hist_lr = [], [], [], [], []
    best = None
    reseed_at = restart_steps(int(steps), int(restarts))
    base_seed = seed_from_key(key)
    for t in range(int(steps) + 1):
        lr = float(lr_fn(min(t, max(int(steps) - 1, 0))))
        if inject:
            opt_state = set_learning_rate(opt_state, lr, dt)
        new, opt_state, (J, q, valid, aux, _) = _hand_step(
            params, opt_state, surf, grid, ha, mx, d0, model, w, optimizer=opt, config=config)
        cur = (J, valid, params)
        if best is None:
            best = cur
            init_q = q.value
        else:
            best = _keep_best(*commit((best, cur)))
        hist_q.append(q.value)
        hist_j.append(J)
        hist_v.append(valid)
        hist_lr.append(lr)
        if t + 1 in reseed_at:
            new, opt_state = _restart(prepared, hand, new, opt_state, q.value, valid, S,
                                      base_seed + t + 1, dt)
        jax.block_until_ready(J)
        if progress is not None:
            progress(t + 1, int(steps) + 1)
        hist_t.append(time.perf_counter() - t0)
        params = new
        if time_budget is not None and hist_t[-1] - hist_t[0] >= float(time_budget):
            break

    # Final evaluation of the best configurations, joints clipped to their
    # limits, by the same compiled step (its update is discarded).  The
    # clipping and the sorting below run on the host (exact either way):
    # as eager device ops (and jnp.asarray copies) they were some 40 more
    # small programs per process.
    bp = best[2]
    u = np.asarray(bp.u)
    bp = bp._replace(u=jax.device_put(np.where(np.asarray(ha.limited), np.clip(u, 0.0, 1.0), u)))
    _, _, (J, q, _, aux, _) = _hand_step(bp, opt_state, surf, grid, ha, mx, d0, model, w,
                                      optimizer=opt, config=config)
    valid, depth = exact_validity(surf, aux, ha.sphere_radius, pen_tol)
    order = sort_order(q.value, valid)

    def take(a):
        return jax.device_put(np.asarray(a)[order])

    hq = np.stack([np.asarray(v) for v in hist_q])
    hv = np.stack([np.asarray(v) for v in hist_v])
    hist = {
        "quality": hq,
        "objective": np.stack([np.asarray(v) for v in hist_j]),
        "valid": hv,
        "time": np.asarray(hist_t),
        "learning_rate": np.asarray(hist_lr),
        "best_so_far": np.maximum.accumulate(
            np.max(np.where(hv & np.isfinite(hq), hq, -np.inf), axis=1)),
    }
    faces = np.asarray(prepared.face_index)[np.asarray(aux["face"])]
    lower, upper = np.asarray(ha.lower), np.asarray(ha.upper)
    joints = lower + (upper - lower) * np.asarray(bp.u)
    return HandPlanResult(
        qpos=take(aux["qpos"]), joints=take(joints), wrist_pos=take(aux["wrist"]),
        wrist_quat=take(bp.quat), points=take(aux["point"]), normals=take(aux["normal"]),
        tips=take(aux["tips"]), quality=jax.tree_util.tree_map(take, q),
        contact_gap=take(aux["gap"]), penetration=take(np.maximum(depth - pen_tol, 0.0)),
        valid=take(valid), objective=take(J), faces=take(faces), initial_quality=take(init_q),
        history=hist, order=order, wall_time=time.perf_counter() - t0,
        penetration_depth=take(depth), limit_violation=take(aux["limit"]),
        penetration_tol=pen_tol)
