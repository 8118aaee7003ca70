"""Random closed hand configurations: GraspIt!'s random-grasp baseline.

The baseline that a hand planner has to beat ("random hand configurations
that reach force closure"), built the way GraspIt! builds a random grasp:

1. a random wrist pose: the hand planner's own initial distribution
   (:func:`gqjax.plan.hand_planner.initial_configurations`: approach axis
   into the object at an area-weighted surface point, random roll, fingers
   at the open keyframe plus noise);
2. approach to contact: those poses put the grasp centre inside the object,
   so the open hand is backed out along its approach axis until none of its
   collision spheres touches the object (GraspIt! moves the hand in along the
   approach until first contact; from inside, the first contact-free pose on
   the way out is the same pose);
3. autoGrasp: every finger's joints move together from the open values
   towards their closing limits (one parameter ``t`` in [0, 1] per finger)
   until the finger makes first contact -- its fingertip reaches the
   surface (exact distance, minus the tip radius) or any of its collision
   spheres does (SDF grid) -- or the joints reach their limits.

The result is scored by the same engine and the same validity test as the
planner (:func:`gqjax.plan.hand_planner._hand_one`: fingertips touching
within ``CONTACT_TOL_REL``, no sphere deeper than the hand's penetration
tolerance by the exact distance (:func:`gqjax.plan.hand_planner.exact_validity`),
joints inside their limits) and ``ferrari_canny`` at the fingertip
projections.  No gradient is taken.

Model of closing: a finger is the chain of joints that move its fingertip
site and no other fingertip; joints shared by several fingertips (a palm
joint, a wrist) and spheres moved by no finger joint (the palm) stay put.
Fingers close independently and simultaneously, so each one's first contact
is found on its own; a finger stopped by a link other than its fingertip
does not touch with its fingertip, and the sample fails the touch test
(the contact model is the fingertips').  Finger-finger collisions are not
modelled (as in the planner).

The core, :func:`close_one`, acts on ONE configuration; :func:`sample_closed_hands`
draws the poses on the host and runs it vmapped over the samples in one
jitted program.
"""

from __future__ import annotations

import functools
import time
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults
from gqjax.engine import Config, Quality
from gqjax.geometry import surface as surface_lib
from gqjax.hands import Hand, hand_arrays, hand_forward
from gqjax.hands.kinematics import HandArrays, quat_to_mat
from gqjax.metrics.gws import ferrari_canny
from gqjax.plan.contact_planner import resolve_model, seed_from_key
from gqjax.plan.hand_planner import (HandWeights, _hand_one, _joints, _to_device,
                                     exact_validity, initial_configurations,
                                     penetration_tolerance)
from gqjax.wrench.model import GraspModel


class ClosingSpec(NamedTuple):
    """Which joints close which finger (device arrays, a pytree).

    Attributes:
      joint_finger: (J,) int32, the finger (fingertip index) a joint closes,
        -1 for a joint that stays put.
      sphere_finger: (K,) int32, the finger whose joints move a collision
        sphere, -1 for spheres no finger joint moves (the palm).
      target: (J,) normalised joint value (0 lower limit, 1 upper) a joint
        closes towards.
      approach: (3,) unit approach axis in the hand frame.
    """

    joint_finger: jax.Array
    sphere_finger: jax.Array
    target: jax.Array
    approach: jax.Array


class ClosedHandGrasps(NamedTuple):
    """Random closed hand configurations, in sample order (not sorted).

    Attributes:
      qpos: (S, nq) full MuJoCo configurations of the hand model.
      joints: (S, J) the closed joints (``hand.joint_names``).
      wrist_pos: (S, 3) hand-frame origin in the object frame (after the
        retreat).
      wrist_quat: (S, 4) hand-frame orientation ``[w, x, y, z]`` (unit).
      points: (S, m, 3) contacts (fingertip projections on the surface).
      normals: (S, m, 3) unit inward normals there.
      tips: (S, m, 3) fingertip sites.
      quality: :class:`gqjax.Quality` at the contacts (engine values).
      contact_gap: (S, m) ``|s_i - p_i| - r_i`` (0 when touching).
      penetration_depth: (S,) deepest collision-sphere penetration in metres
        (``max(r_k - d(c_k), 0)``, exact signed distance, tolerance not
        subtracted).
      limit_violation: (S,) as :class:`gqjax.plan.HandPlanResult`'s.
      valid: (S,) the planner's test: touching, not penetrating, in limits.
      force_closure: (S,) ``valid`` and certified force closure.
      closure: (S, m) each finger's closing parameter at first contact
        (0 open, 1 at its limits).
      stopped: (S, m) the finger made contact before its limits.
      retreat: (S,) distance (m) the open hand was backed out.
      wall_time: seconds for the call (compilation included).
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
    penetration_depth: jax.Array
    limit_violation: jax.Array
    valid: jax.Array
    force_closure: jax.Array
    closure: jax.Array
    stopped: jax.Array
    retreat: jax.Array
    wall_time: float


# ---------------------------------------------------------------------------
# Host: the finger structure of a hand
# ---------------------------------------------------------------------------

def _ancestors(model, body):
    out = []
    while body > 0:
        out.append(int(body))
        body = int(model.body_parentid[body])
    return out


def finger_structure(hand: Hand):
    """Which planned joints move which fingertip, and which spheres (host).

    Returns:
      ``(joint_finger (J,), sphere_finger (K,))`` int arrays: the fingertip
      index a joint (sphere) belongs to, -1 where none (or, for a joint,
      where it moves several fingertips).
    Raises:
      ValueError: no fingertip has a joint of its own.
    """
    m = hand.mj_model
    J = hand.num_joints
    moves = np.zeros((J, hand.num_fingertips), bool)
    jbody = np.asarray(m.jnt_bodyid)[np.asarray(hand.joint_ids)]
    for f, sid in enumerate(np.asarray(hand.tip_site_ids)):
        chain = set(_ancestors(m, int(m.site_bodyid[sid])))
        moves[:, f] = [int(b) in chain for b in jbody]
    joint_finger = np.where(moves.sum(axis=1) == 1, np.argmax(moves, axis=1), -1)
    if np.all(joint_finger < 0):
        raise ValueError("the hand has no finger joints of its own: nothing to close")
    sphere_finger = np.full(len(hand.sphere_body), -1, np.int64)
    for k, b in enumerate(np.asarray(hand.sphere_body)):
        chain = set(_ancestors(m, int(b)))
        owners = {int(joint_finger[j]) for j in range(J)
                  if joint_finger[j] >= 0 and int(jbody[j]) in chain}
        if len(owners) == 1:
            sphere_finger[k] = owners.pop()
    return joint_finger.astype(np.int64), sphere_finger


def closing_spec(hand: Hand, closing=None, dtype=None) -> ClosingSpec:
    """The device :class:`ClosingSpec` of a hand (host).

    Args:
      hand: :class:`gqjax.hands.Hand`.
      closing: optional (J,) closing directions: +1 (towards the upper limit),
        -1 (towards the lower), 0 (joint stays put).  Default +1 for every
        finger joint: the built-in hands close with positive joint values.
      dtype: float dtype of ``target``.
    Raises:
      ValueError: ``closing`` of the wrong shape or with other values.
    """
    jf, sf = finger_structure(hand)
    J = hand.num_joints
    if closing is None:
        d = np.ones(J)
    else:
        d = np.asarray(closing, np.float64)
        if d.shape != (J,) or not np.all(np.isin(d, (-1.0, 0.0, 1.0))):
            raise ValueError(f"closing must be a ({J},) array of -1, 0 or +1, got {closing!r}")
    jf = np.where(d == 0, -1, jf)
    if np.all(jf < 0):
        raise ValueError("no joint closes any finger (closing is all zero on the finger joints)")
    dt = np.dtype(dtype) if dtype is not None else np.dtype(jnp.result_type(float))
    return ClosingSpec(joint_finger=jnp.asarray(jf, jnp.int32),
                       sphere_finger=jnp.asarray(sf, jnp.int32),
                       target=jnp.asarray(np.where(d < 0, 0.0, 1.0), dt),
                       approach=jnp.asarray(np.asarray(hand.approach, np.float64), dt))


# ---------------------------------------------------------------------------
# Device: one configuration
# ---------------------------------------------------------------------------

def _bisect(fn, lo, hi, steps):
    """Per-row bisection keeping ``fn(lo) > 0 >= fn(hi)`` (arrays (m,))."""
    def body(_, lh):
        lo, hi = lh
        mid = 0.5 * (lo + hi)
        hit = fn(mid) <= 0
        return jnp.where(hit, lo, mid), jnp.where(hit, mid, hi)
    return jax.lax.fori_loop(0, steps, body, (lo, hi))


def _first_hit(g):
    """Index of the first ``g[k] <= 0`` along axis 0 of (C, ...), C if none."""
    C = g.shape[0]
    idx = jnp.arange(C).reshape((C,) + (1,) * (g.ndim - 1))
    return jnp.min(jnp.where(g <= 0, idx, C), axis=0)


def close_one(surface, grid, ha: HandArrays, mx, d0, spec: ClosingSpec, w: HandWeights,
              pos, quat, u_open, *, coarse_steps: int, bisect_steps: int,
              retreat_max_rel: float):
    """Retreat the open hand out of contact, then close each finger to first contact.

    Args:
      surface: :class:`gqjax.geometry.surface.Surface` of the object.
      grid: :class:`gqjax.geometry.surface.SDFGrid` of the object.
      ha: :class:`gqjax.hands.kinematics.HandArrays`.
      mx, d0: the hand's ``mjx.Model`` and an ``mjx.Data`` of it.
      spec: :class:`ClosingSpec`.
      w: the planner's :class:`gqjax.plan.hand_planner.HandWeights` (only its
        contact tolerance matters here: it decides ``aux["fit"]``).
      pos: (3,) wrist position in object sizes about ``surface.center``.
      quat: (4,) wrist orientation ``[w, x, y, z]``.
      u_open: (J,) open joints, normalised to [0, 1] over their ranges.
      coarse_steps: closing parameters scanned (evenly in [0, 1]) before the
        bisection; also the number of retreat distances scanned.
      bisect_steps: bisection steps refining each first contact.
      retreat_max_rel: longest retreat, in object sizes.
    Returns:
      ``aux``: the planner's geometry (``point``, ``normal``, ``gap``,
      ``tips``, ``qpos``, ``wrist``, ``limit``, ``fit``, ``spheres``, ...) of
      the closed configuration plus ``pos`` (3,) and ``u`` (J,) (normalised),
      ``closure`` (m,), ``stopped`` (m,) and ``retreat`` () in metres.  Its
      validity is :func:`gqjax.plan.hand_planner.exact_validity`'s verdict
      on the host (the exact distance), not the grid's.
    """
    size = surface.size
    m = ha.tip_ids.shape[0]
    dt = pos.dtype
    sdf = jax.vmap(lambda c: surface_lib.sdf(grid, c))
    sphere_mask = spec.sphere_finger[None, :] == jnp.arange(m)[:, None]      # (m, K)
    moving = spec.joint_finger >= 0
    finger_of = jnp.maximum(spec.joint_finger, 0)

    # -- approach: back the open hand out until no sphere touches ------------
    wrist0 = surface.center + size * pos
    open_pose = hand_forward(ha, mx, d0, wrist0, quat, _joints(ha, u_open))
    approach = quat_to_mat(quat) @ spec.approach

    def clearance(b):
        return jnp.min(sdf(open_pose.spheres - b * approach) - ha.sphere_radius,
                       initial=jnp.inf)

    b_max = retreat_max_rel * size
    bs = jnp.linspace(0.0, 1.0, coarse_steps, dtype=dt) * b_max
    cl = jax.vmap(clearance)(bs)
    k = _first_hit(-cl)          # first distance with clearance >= 0
    clear_at_0 = k == 0
    kk = jnp.clip(k, 1, coarse_steps - 1)
    # Bisect -clearance between the last touching and the first clear distance.
    _, b_hi = _bisect(lambda b: -jax.vmap(clearance)(b), bs[kk - 1][None], bs[kk][None],
                      bisect_steps)
    retreat = jnp.where(clear_at_0, 0.0, jnp.where(k < coarse_steps, b_hi[0], b_max))
    pos_r = pos - retreat * approach / size
    wrist = surface.center + size * pos_r

    # -- autoGrasp: every finger closes until its first contact --------------
    def u_at(t):                                       # t: (m,) per finger
        tj = t[finger_of]
        return jnp.where(moving, u_open + tj * (spec.target - u_open), u_open)

    def contact(t):                                    # (m,) first-contact function
        pose = hand_forward(ha, mx, d0, wrist, quat, _joints(ha, u_at(t)))
        tip_gap = jax.vmap(lambda s: surface_lib.project(surface, s).distance)(pose.tips) \
            - ha.tip_radius
        sph = sdf(pose.spheres) - ha.sphere_radius
        link = jnp.min(jnp.where(sphere_mask, sph[None, :], jnp.inf), axis=1, initial=jnp.inf)
        return jnp.minimum(tip_gap, link)

    ts = jnp.linspace(0.0, 1.0, coarse_steps, dtype=dt)
    g = jax.vmap(lambda t: contact(jnp.full((m,), t, dt)))(ts)            # (C, m)
    first = _first_hit(g)                                                 # (m,)
    stopped = first < coarse_steps
    fi = jnp.clip(first, 1, coarse_steps - 1)
    lo, _ = _bisect(contact, ts[fi - 1], ts[fi], bisect_steps)
    # Just before first contact (the bisection's clear side); 0 when touching
    # already open; 1 (the limits) when it never touches.
    t = jnp.where(first == 0, 0.0, jnp.where(stopped, lo, 1.0))
    u = u_at(t)

    _, _, aux = _hand_one(surface, grid, ha, mx, d0, w, pos_r, quat, u)
    return dict(aux, pos=pos_r, u=u, closure=t, stopped=stopped, retreat=retreat)


@functools.partial(jax.jit, static_argnames=("config", "coarse_steps", "bisect_steps",
                                             "retreat_max_rel"))
def _close_batch(pos, quat, u_open, surface, grid, ha, mx, d0, spec, w, model, *, config,
                 coarse_steps, bisect_steps, retreat_max_rel):
    one = functools.partial(close_one, surface, grid, ha, mx, d0, spec, w,
                            coarse_steps=coarse_steps, bisect_steps=bisect_steps,
                            retreat_max_rel=retreat_max_rel)
    aux = jax.vmap(one)(pos, quat, u_open)
    q = ferrari_canny(aux["point"], aux["normal"], model, config=config)
    return q, aux


# ---------------------------------------------------------------------------
# Public API (host)
# ---------------------------------------------------------------------------

def sample_closed_hands(mesh, hand: Hand, model: GraspModel, *, num_samples: int = 256,
                        key=None, closing=None, init=None,
                        contact_tol: float = defaults.CONTACT_TOL_REL,
                        penetration_tol: Optional[float] = None,
                        coarse_steps: int = defaults.CLOSE_COARSE_STEPS,
                        bisect_steps: int = defaults.CLOSE_BISECT_STEPS,
                        retreat_max: float = defaults.CLOSE_RETREAT_MAX_REL,
                        sdf_resolution: int = surface_lib.SDF_RESOLUTION, sdf_grid=None,
                        config: Optional[Config] = None, dtype=None) -> ClosedHandGrasps:
    """Random wrist poses, hands backed out of contact and closed to first contact.

    Args:
      mesh: ``trimesh.Trimesh``, mesh path, or :class:`gqjax.geometry.surface.PreparedMesh`.
      hand: :class:`gqjax.hands.Hand`.
      model: :class:`gqjax.GraspModel` of the contacts (as for ``plan_hand``).
      num_samples: configurations drawn.
      key: JAX PRNG key or int; the same key gives the same samples.
      closing: optional (J,) closing directions (see :func:`closing_spec`).
      init: optional ``(wrist_pos (S, 3), wrist_quat (S, 4), joints (S, J))``
        open configurations instead of the planner's initial distribution.
      contact_tol, penetration_tol: the planner's validity tolerances (as
        for ``plan_hand``).
      coarse_steps: scan length before each bisection (>= 2).
      bisect_steps: bisection steps (>= 0).
      retreat_max: longest retreat, in object sizes (> 0).
      sdf_resolution, sdf_grid: as for ``plan_hand``.
      config: engine :class:`gqjax.Config`.
      dtype: float dtype (default JAX's default float).
    Returns:
      :class:`ClosedHandGrasps` in sample order.
    Raises:
      ValueError: a bad hand, model, count, ``closing``, ``init`` or setting.
    """
    from mujoco import mjx

    t0 = time.perf_counter()
    if not isinstance(hand, Hand):
        raise ValueError(f"hand must be a gqjax.hands.Hand, got {type(hand).__name__}")
    if int(num_samples) < 1:
        raise ValueError(f"num_samples must be >= 1, got {num_samples}")
    if int(coarse_steps) < 2 or int(bisect_steps) < 0:
        raise ValueError("coarse_steps must be >= 2 and bisect_steps >= 0")
    if not (np.isfinite(retreat_max) and retreat_max > 0):
        raise ValueError(f"retreat_max must be positive and finite, got {retreat_max}")
    if not (np.isfinite(contact_tol) and contact_tol >= 0):
        raise ValueError(f"contact_tol must be finite and >= 0, got {contact_tol}")
    S = int(num_samples)
    prepared = surface_lib.as_prepared(mesh, dtype=dtype)
    model = resolve_model(model, prepared)
    dt = prepared.dtype
    size = prepared.size
    pen_tol = penetration_tolerance(hand, size, penetration_tol)
    spec = closing_spec(hand, closing, dt)
    grid = sdf_grid if sdf_grid is not None else prepared.sdf_grid(resolution=sdf_resolution)
    if init is None:
        pos0, quat0, u0 = initial_configurations(prepared, hand, S, seed_from_key(key))
    else:
        pos0, quat0, j0 = (np.asarray(a, np.float64) for a in init)
        if pos0.shape != (S, 3) or quat0.shape != (S, 4) or j0.shape != (S, hand.num_joints):
            raise ValueError(f"init must be ((S,3), (S,4), (S,{hand.num_joints})) with S={S}")
        if not (np.all(np.isfinite(pos0)) and np.all(np.isfinite(quat0))
                and np.all(np.isfinite(j0))):
            raise ValueError("init must be finite")
        if np.any(np.linalg.norm(quat0, axis=1) < defaults.NORMAL_MIN):
            raise ValueError("init wrist quaternions must be non-zero")
        span = hand.joint_upper - hand.joint_lower
        u0 = (j0 - hand.joint_lower) / np.where(span > 0, span, 1.0)
        if np.any(hand.joint_limited & ((u0 < 0) | (u0 > 1))):
            raise ValueError("init joints must lie inside the joint limits")
    quat0 = quat0 / np.linalg.norm(quat0, axis=1, keepdims=True)
    ha = hand_arrays(hand, dt)
    w = HandWeights(contact=jnp.asarray(1.0, dt), penetration=jnp.asarray(1.0, dt),
                    limits=jnp.asarray(1.0, dt),
                    contact_tol=jnp.asarray(contact_tol * size, dt),
                    penetration_tol=jnp.asarray(pen_tol, dt))
    q, aux = _close_batch(
        _to_device((pos0 - prepared.center) / size, dt), _to_device(quat0, dt), _to_device(u0, dt),
        prepared.surface, grid, ha, hand.mjx_model, mjx.make_data(hand.mjx_model), spec, w, model,
        config=config, coarse_steps=int(coarse_steps), bisect_steps=int(bisect_steps),
        retreat_max_rel=float(retreat_max))
    lower, upper = np.asarray(ha.lower), np.asarray(ha.upper)
    joints = lower + (upper - lower) * np.asarray(aux["u"])
    valid, depth = exact_validity(prepared.surface, aux, ha.sphere_radius, pen_tol)
    return ClosedHandGrasps(
        qpos=aux["qpos"], joints=jnp.asarray(joints, dt), wrist_pos=aux["wrist"],
        wrist_quat=jnp.asarray(quat0, dt), points=aux["point"], normals=aux["normal"],
        tips=aux["tips"], quality=q, contact_gap=aux["gap"],
        penetration_depth=jnp.asarray(depth, dt), limit_violation=aux["limit"],
        valid=jnp.asarray(valid), force_closure=jnp.asarray(valid & np.asarray(q.force_closure)),
        closure=aux["closure"], stopped=aux["stopped"], retreat=aux["retreat"],
        wall_time=time.perf_counter() - t0)
