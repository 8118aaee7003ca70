"""Contact-level grasp planner: gradient ascent of the certified quality.

Each seed is a set of ``m`` fingertip contacts that move freely on the object
surface.  A step evaluates, for every seed at once (the engine's batched
:func:`gqjax.ferrari_canny` maps the single-grasp core with ``vmap``),

    J = Q(p, n) - w_sep * sum_{i<j} relu(d_min - |p_i - p_j|) / d_min
                - w_forbid * sum_i depth_i / size

where ``p = proj(x)`` are the closest surface points of free 3-D points ``x``
held on the offset surface at distance ``delta`` outside the object
(:func:`gqjax.geometry.surface.project`; the offset lets contacts travel around sharp
edges, see :mod:`gqjax.geometry.surface`), ``n`` the smoothed inward normals there, ``Q`` the engine's signed Ferrari-Canny quality (for grasps that are not
force closure ``Q = -dist(0, W)``, whose gradient drives them towards force
closure), and ``depth_i`` how deep contact i lies inside a forbidden sphere or
box.  The penalties are exact (linear hinge) penalties: above a finite weight
their minimisers satisfy the constraints exactly, which squared penalties
never do.  Faces marked forbidden are excluded from the projection itself (a
hard constraint).

Two ascents of J (``plan_contacts(method=...)``):

* ``"bundle"`` (default): :mod:`gqjax.plan.ascent` -- a monotone trust-region
  ascent along the minimum-norm point of a bundle of gradients, contacts
  projected onto the faces near their current face
  (:mod:`gqjax.plan.local_surface`), stalled seeds restarted; the result is
  the best distinct grasps of all runs, certified under the caller's model.
* ``"adam"`` (the previous planner, kept for comparison): projected ascent,
  optax's Adam (cosine-decayed learning rate) updates ``x`` in units of the
  object size, then ``x`` is reset onto the offset surface (global
  projection).  The best iterate of each seed (by ``J``) is kept, and the
  result reports the engine's quality evaluated at exactly the returned
  contacts.

This module holds the shared parts (penalties, zones, distinct grasps, the
result type) and the Adam loop.
"""

from __future__ import annotations

import functools
import itertools
import math
import time
from typing import Callable, NamedTuple, Optional, Union

import jax
import jax.numpy as jnp
import numpy as np
import optax

from gqjax import defaults
from gqjax.metrics.gws import ferrari_canny
from gqjax.wrench.model import GraspModel
from gqjax.engine import Config, Quality
from gqjax.geometry import surface as surface_lib

sg = jax.lax.stop_gradient

# Default learning rate (object sizes per Adam step) and the cosine schedule's
# final fraction of it.
LEARNING_RATE = 0.02
LR_FINAL_FRACTION = 0.05
# Contacts are held this far outside the surface (fraction of the size): the
# radius of the rounded edges they travel around.  Larger than the first Adam
# steps, so an iterate does not jump through a thin wall.
OFFSET_REL = 0.05
# Default minimum contact separation, as a fraction of the object size.
MIN_SEPARATION_REL = 0.1
# Feasibility slack and the distinct-grasp tolerance live in gqjax.defaults;
# aliases for callers that read them from here (tests, benchmarks, and
# gqjax.plan's DISTINCT_TOL_REL export).
FEASIBILITY_SLACK_REL = defaults.FEASIBILITY_SLACK_REL
DISTINCT_TOL_REL = defaults.DISTINCT_TOL_REL
# Quality floor substituted for rows the engine flags INVALID_INPUT (value
# -inf), so one such row cannot poison the optimiser state of the others.
INVALID_FLOOR = -1.0
# distinct_grasps checks close pairs (by contact centroid) in chunks of this
# many, and falls back to a greedy scan above DEDUP_MAX_PAIRS close pairs.
DEDUP_CHUNK = 65536
DEDUP_MAX_PAIRS = 2_000_000

# Seeds that stalled are restarted from fresh random contacts at evenly spaced
# checkpoints: the signed quality of a grasp far from force closure is often
# flat in the contacts (on a flat face the normals, hence the force cones, do
# not change), and grasps can sit on the force-closure boundary (Q = 0+) where
# the supporting facet through the origin does not move.  A seed counts as
# stalled when its quality is at most RESTART_REL times the best current one
# (or not positive).
RESTARTS = 2
RESTART_REL = 0.05

# One optimiser object for all calls, so the jitted step is compiled once per
# shape: the schedule's learning rate is injected as a traced hyperparameter.
_DEFAULT_OPTIMIZER = optax.inject_hyperparams(optax.adam)(learning_rate=1.0)


class PlanResult(NamedTuple):
    """Planned contact grasps, sorted best first (feasible before infeasible).

    Attributes:
      points: (S, m, 3) contact points on the surface.
      normals: (S, m, 3) unit inward normals there.
      quality: :class:`gqjax.Quality` of the grasps (batch S): the engine's
        certified values at ``points``/``normals``.
      objective: (S,) the planner's objective J at the returned grasps.
      feasible: (S,) bool, separation and forbidden zones respected.
      faces: (S, m) index of each contact's face in the input mesh.
      anchors: (S, m, 3) the free points, on the offset surface, whose
        closest surface points are ``points`` (with ``normals`` they fix the
        contacts' normals at crease edges; pass them back as ``init_points``
        of a new call to continue).
      initial_points: (S, m, 3) the seeds' starting contacts (same order).
      initial_quality: (S,) the engine's value at the starting contacts
        (``"bundle"``: the start of the run that ended in the row, certified
        under the caller's model with ``initial_normals``).
      history: dict of numpy arrays, one row per evaluated iterate
        (T = steps + 1): ``quality`` (T, S) and ``objective`` (T, S) in the
        seeds' original order, ``best_so_far`` (T,) the best feasible
        quality seen, ``time`` (T,) seconds since the call began,
        ``learning_rate`` (T,).
      order: (S,) original seed index of each returned row (``"adam"``);
        for ``"bundle"`` the row's index in the candidate list (finished
        runs in restart order, then the seeds' last runs).
      wall_time: seconds for the whole call (compilation included).
      distinct: (S,) bool, the row is more than ``info["distinct_tol"]`` from
        every better row (:func:`distinct_grasps`); all True for
        ``"bundle"``, whose rows are distinct by construction.
      initial_normals: (S, m, 3) the normals used at ``initial_points``
        (at a crease they turn with the anchor, so they are not a function
        of the point alone).
      info: dict: ``method``, ``distinct_tol`` (absolute),
        ``evaluations`` (grasp evaluations, screening included),
        ``gradient_evaluations``, ``runs`` (ascents started), ``candidates``
        (grasps the result was chosen from), ``ascent_model``, ``steps_run``.

    With ``"bundle"`` the rows number at most ``num_results`` (fewer when
    fewer distinct grasps were found); with ``"adam"`` one per seed.
    """

    points: jax.Array
    normals: jax.Array
    quality: Quality
    objective: jax.Array
    feasible: jax.Array
    faces: jax.Array
    anchors: jax.Array
    initial_points: jax.Array
    initial_quality: jax.Array
    history: dict
    order: np.ndarray
    wall_time: float
    distinct: Optional[np.ndarray] = None
    info: Optional[dict] = None
    initial_normals: Optional[jax.Array] = None


class Penalties(NamedTuple):
    """Traced penalty parameters (changing them never recompiles)."""

    offset: jax.Array             # () contact offset distance
    min_separation: jax.Array     # () absolute length
    separation_weight: jax.Array  # ()
    spheres: jax.Array            # (K, 4) centre, radius
    boxes: jax.Array              # (L, 2, 3) lower, upper corners
    forbidden_weight: jax.Array   # ()
    size: jax.Array               # () object size


# ---------------------------------------------------------------------------
# Penalties (one grasp)
# ---------------------------------------------------------------------------

def separation_violation(points, d_min):
    """Summed hinge ``relu(d_min - |p_i - p_j|)`` over pairs i < j.

    Args:
      points: (m, 3).
      d_min: () minimum separation.
    Returns:
      ``(violation (), min_pair_distance ())``.
    """
    m = points.shape[0]
    if m < 2:
        z = jnp.zeros((), points.dtype)
        return z, jnp.asarray(jnp.inf, points.dtype)
    i, j = np.triu_indices(m, 1)
    diff = points[i] - points[j]
    dist = jnp.sqrt(jnp.sum(diff * diff, axis=-1) + jnp.finfo(points.dtype).tiny)
    return jnp.sum(jax.nn.relu(d_min - dist)), jnp.min(dist)


def forbidden_depth(points, spheres, boxes):
    """Per-contact depth inside the forbidden spheres and boxes.

    Args:
      points: (m, 3).
      spheres: (K, 4) ``[cx, cy, cz, r]``.
      boxes: (L, 2, 3) ``[lower, upper]`` axis-aligned corners.
    Returns:
      (m,) summed depth (0 outside every zone).
    """
    depth = jnp.zeros(points.shape[:1], points.dtype)
    if spheres.shape[0]:
        d = points[:, None, :] - spheres[None, :, :3]
        r = jnp.sqrt(jnp.sum(d * d, axis=-1) + jnp.finfo(points.dtype).tiny)
        depth = depth + jnp.sum(jax.nn.relu(spheres[None, :, 3] - r), axis=1)
    if boxes.shape[0]:
        lo, hi = boxes[None, :, 0, :], boxes[None, :, 1, :]
        p = points[:, None, :]
        inner = jnp.min(jnp.minimum(p - lo, hi - p), axis=-1)     # (m, L)
        depth = depth + jnp.sum(jax.nn.relu(inner), axis=1)
    return depth


def contact_penalty(points, pen: Penalties):
    """Penalty of one grasp and its feasibility.

    Args:
      points: (m, 3) contacts.
      pen: :class:`Penalties`.
    Returns:
      ``(penalty (), feasible () bool)``.
    """
    d_min = pen.min_separation
    viol, dmin_pair = separation_violation(points, d_min)
    depth = forbidden_depth(points, pen.spheres, pen.boxes)
    scale_sep = jnp.where(d_min > 0, d_min, 1.0)
    penalty = pen.separation_weight * viol / scale_sep + pen.forbidden_weight * jnp.sum(
        depth) / pen.size
    feasible = (dmin_pair >= (1.0 - defaults.FEASIBILITY_SLACK_REL) * d_min) & (
        jnp.max(depth, initial=0.0) <= defaults.FEASIBILITY_SLACK_REL * pen.size)
    return penalty, feasible


def safe_quality(value):
    """The engine's value with INVALID_INPUT rows (-inf) floored."""
    return jnp.where(jnp.isfinite(value), value, jnp.asarray(INVALID_FLOOR, value.dtype))


# ---------------------------------------------------------------------------
# The jitted step (all seeds)
# ---------------------------------------------------------------------------

def _contact_objective(z, surface, model, pen, config):
    x = surface.center + surface.size * z
    pr = surface_lib.project_points(surface, x)                  # (S, m)
    q = ferrari_canny(pr.point, pr.normal, model, config=config)
    penalty, feasible = jax.vmap(lambda p: contact_penalty(p, pen))(pr.point)
    J = safe_quality(q.value) - penalty
    return -jnp.sum(J), (J, q, pr, feasible)


def _offset(surface, x, delta):
    flat = x.reshape(-1, 3)
    out = jax.vmap(lambda y: surface_lib.offset_point(surface, y, delta))(flat)
    return out.reshape(x.shape)


@jax.jit
def _offset_jit(surface, x, delta):
    return _offset(surface, x, delta)


def commit(tree):
    """Place every array leaf of ``tree`` on the default device, committed.

    jit caches a program per argument placement: an array made by
    ``jnp.asarray`` is uncommitted, a jit output committed, so a loop that
    feeds outputs back would compile the (expensive) step twice or three
    times.  Committing every argument of every call keeps one program.
    """
    dev = jax.devices()[0]
    here = jax.sharding.SingleDeviceSharding(dev)

    def put(x):
        # Leaves already committed there are kept: device_put costs about
        # 30 us a leaf even then, 7 ms a step for the hand step's 260 leaves.
        if isinstance(x, jax.Array) and x.committed and x.sharding == here:
            return x
        return jax.device_put(x, dev)

    return jax.tree_util.tree_map(put, tree)


def _contact_step(z, opt_state, surface, model, pen, *, optimizer, config):
    """Evaluate the iterate ``z`` (S, m, 3), then take one optimiser step.

    Returns ``(z_new, opt_state, (J, q, points, normals, faces, feasible,
    grad of -sum J))``.
    """
    z, opt_state, surface, model, pen = commit((z, opt_state, surface, model, pen))
    return _contact_step_jit(z, opt_state, surface, model, pen, optimizer=optimizer,
                             config=config)


@functools.partial(jax.jit, static_argnames=("optimizer", "config"))
def _contact_step_jit(z, opt_state, surface, model, pen, *, optimizer, config):
    (_, (J, q, pr, feasible)), g = jax.value_and_grad(
        _contact_objective, has_aux=True)(z, surface, model, pen, config)
    updates, opt_state = optimizer.update(g, opt_state, z)
    z_new = optax.apply_updates(z, updates)
    # Projected ascent: put the iterate back on the offset surface.
    x_new = _offset(surface, surface.center + surface.size * z_new, pen.offset)
    z_new = sg((x_new - surface.center) / surface.size)
    return z_new, opt_state, (J, q, pr.point, pr.normal, pr.face, feasible, g)


# ---------------------------------------------------------------------------
# Host driver helpers shared with the hand planner
# ---------------------------------------------------------------------------

def reset_rows(state, mask, num_seeds):
    """Zero the optimiser-state rows (leading axis = seeds) selected by ``mask``."""
    def f(leaf):
        if hasattr(leaf, "ndim") and leaf.ndim >= 1 and leaf.shape[0] == num_seeds:
            m = mask.reshape(mask.shape + (1,) * (leaf.ndim - 1))
            return jnp.where(m, jnp.zeros_like(leaf), leaf)
        return leaf

    return jax.tree_util.tree_map(f, state)


def stalled(value):
    """Seeds to restart: quality <= RESTART_REL * the best (and <= 0 always)."""
    best = jnp.max(jnp.where(jnp.isfinite(value), value, -jnp.inf))
    return ~(value > RESTART_REL * jnp.maximum(best, 0.0))


def restart_steps(steps: int, restarts: int) -> set:
    """Steps after which stalled seeds are restarted (evenly spaced)."""
    if restarts <= 0 or steps < 2:
        return set()
    return {int(round(steps * k / (restarts + 1))) for k in range(1, restarts + 1)} - {0}


@jax.jit
def _reseed(z, opt_state, surface, key, mask, delta):
    S, m = z.shape[:2]
    pts, _, _ = surface_lib.sample_surface(surface, key, S * m)
    x = _offset(surface, pts.reshape(S, m, 3), delta)
    z_new = jnp.where(mask[:, None, None], (x - surface.center) / surface.size, z)
    return z_new, reset_rows(opt_state, mask, S)


def resolve_model(model, prepared) -> GraspModel:
    """The model with a numeric torque scale (``"radius"`` resolved on the mesh)."""
    if not isinstance(model, GraspModel):
        raise ValueError(f"model must be a gqjax.GraspModel, got {type(model).__name__}")
    if isinstance(model.torque_scale, str):
        model = model.resolve(prepared.mesh)
    return model


def make_schedule(learning_rate, steps, schedule):
    """A step -> learning-rate function (default cosine decay)."""
    if callable(schedule):
        return schedule
    if schedule in (None, "cosine"):
        return optax.cosine_decay_schedule(float(learning_rate), max(int(steps), 1),
                                           alpha=LR_FINAL_FRACTION)
    if schedule == "exponential":
        return optax.exponential_decay(float(learning_rate), max(int(steps), 1),
                                       LR_FINAL_FRACTION)
    if schedule == "constant":
        return optax.constant_schedule(float(learning_rate))
    raise ValueError(f"schedule must be 'cosine', 'exponential', 'constant' or a callable, "
                     f"got {schedule!r}")


def init_optimizer(optimizer, params, dtype):
    """``(optimizer, state, injects_lr)`` for the default or a user's optax optimizer."""
    if optimizer is None:
        opt = _DEFAULT_OPTIMIZER
        state = opt.init(params)
        return opt, state, True
    if not isinstance(optimizer, optax.GradientTransformation):
        raise ValueError("optimizer must be an optax.GradientTransformation")
    # Optimisers minimise; the objective is negated inside the step.
    return optimizer, optimizer.init(params), False


def set_learning_rate(state, lr, dtype):
    """Inject the schedule's learning rate into an ``inject_hyperparams`` state."""
    state.hyperparams["learning_rate"] = jnp.asarray(lr, dtype)
    return state


def seed_from_key(key) -> int:
    """A non-negative int seed for host samplers (trimesh) from a JAX key."""
    if key is None:
        key = jax.random.PRNGKey(0)
    if isinstance(key, (int, np.integer)):
        return int(key)
    return int(jax.random.randint(key, (), 0, np.iinfo(np.int32).max))


def _check_zones(spheres, boxes, dtype):
    sp = np.zeros((0, 4)) if spheres is None else np.asarray(spheres, np.float64)
    if sp.ndim == 1 and sp.size == 4:
        sp = sp[None]
    if sp.ndim != 2 or sp.shape[1] != 4:
        raise ValueError(f"forbidden_spheres must have shape (K, 4) [cx, cy, cz, r], got {sp.shape}")
    if np.any(sp[:, 3] < 0) or not np.all(np.isfinite(sp)):
        raise ValueError("forbidden_spheres need finite centres and radii >= 0")
    bx = np.zeros((0, 2, 3)) if boxes is None else np.asarray(boxes, np.float64)
    if bx.ndim == 2 and bx.shape == (2, 3):
        bx = bx[None]
    if bx.ndim != 3 or bx.shape[1:] != (2, 3):
        raise ValueError(f"forbidden_boxes must have shape (L, 2, 3) [lower, upper], got {bx.shape}")
    if np.any(bx[:, 0] > bx[:, 1]) or not np.all(np.isfinite(bx)):
        raise ValueError("forbidden_boxes need finite corners with lower <= upper")
    # Pad to a power-of-two count (at least one) with inert zones, so that
    # plans with and without zones share one compiled step.
    ks = _padded_count(len(sp))
    kb = _padded_count(len(bx))
    sp = np.concatenate([sp, np.zeros((ks - len(sp), 4))])          # radius 0: inert
    bx = np.concatenate([bx, np.zeros((kb - len(bx), 2, 3))])       # empty box: inert
    return jnp.asarray(sp, dtype), jnp.asarray(bx, dtype)


def _padded_count(k):
    return 1 << max(int(k) - 1, 0).bit_length()


def sort_order(value, feasible) -> np.ndarray:
    """Indices sorting grasps best first: feasible ones, then by value."""
    v = np.asarray(value, np.float64)
    v = np.where(np.isfinite(v), v, -np.inf)
    return np.lexsort((-v, ~np.asarray(feasible, bool)))


def tree_take(tree, idx):
    return jax.tree_util.tree_map(lambda a: a[idx], tree)


def tree_where(cond, a, b):
    def sel(x, y):
        c = cond.reshape(cond.shape + (1,) * (x.ndim - cond.ndim))
        return jnp.where(c, x, y)

    return jax.tree_util.tree_map(sel, a, b)


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------

def plan_contacts(mesh, n_contacts: int, model: GraspModel, *, num_seeds: int = 256,
                  steps: int = 200, key=None, method: str = "bundle",
                  num_results: Optional[int] = None,
                  learning_rate: float = LEARNING_RATE,
                  schedule: Union[str, Callable, None] = "cosine",
                  optimizer: Optional[optax.GradientTransformation] = None,
                  min_separation: float = MIN_SEPARATION_REL, separation_weight: float = 1.0,
                  forbidden_spheres=None, forbidden_boxes=None, forbidden_faces=None,
                  forbidden_weight: float = 10.0, offset: Optional[float] = None,
                  restarts: Optional[int] = None, init_points=None,
                  config: Optional[Config] = None, time_budget: Optional[float] = None,
                  crease_angle: float = defaults.CREASE_ANGLE_DEG,
                  ascent_model: Union[str, GraspModel, None] = "auto",
                  screen: int = defaults.PLAN_SCREEN,
                  pool: int = defaults.PLAN_POOL,
                  elite_fraction: float = defaults.PLAN_ELITE_FRACTION,
                  elite_sigma: float = defaults.PLAN_ELITE_SIGMA_REL,
                  local_faces: Union[int, "LocalFaces"] = defaults.PLAN_LOCAL_FACES,
                  dtype=None,
                  progress: Optional[Callable[[int, int], None]] = None) -> PlanResult:
    """Plan fingertip contacts that maximise the signed Ferrari-Canny quality.

    Two methods (the objective ``J`` is the same, see the module docstring):

    * ``"bundle"`` (default, :mod:`gqjax.plan.ascent`): a monotone
      trust-region ascent along the minimum-norm point of a bundle of
      gradients (the fix for the envelope gradient's zigzag across the kinks
      of ``Q = min`` over facets), contacts projected onto nearby faces only,
      stalled seeds restarted from perturbed elites or fresh screened seeds,
      exact L1 cones ascended on their inscribed 8-edge pyramid.  The result
      is the best *distinct* grasps of all runs, certified under ``model``.
    * ``"adam"``: the previous planner (optax Adam on the envelope gradient,
      cosine schedule, global projection, ``restarts`` evenly spaced
      re-draws); one result row per seed.

    Units.  Every length parameter is a fraction of the object size (the
    largest vertex distance from the centre), so an object in mm, cm or m
    gives the same grasps up to scale once the quality's torque scale is
    scale-free: ``torque_scale="radius"`` (1 / that size, GraspIt!'s
    convention, the CLI's default) makes Q dimensionless; a numeric torque
    scale (e.g. 1.0 in the mesh's units) weighs torques by the unit chosen.

    Args:
      mesh: ``trimesh.Trimesh``, a mesh file path, or a
        :class:`gqjax.geometry.surface.PreparedMesh` (open meshes are fine).
      n_contacts: contacts per grasp ``m >= 1``.
      model: :class:`gqjax.GraspModel`; ``torque_scale="radius"`` is resolved
        on the mesh (its centre is kept; use ``GraspModel.for_mesh`` for
        torques about the centre of mass).
      num_seeds: grasps optimised in parallel ``S``.
      steps: optimiser steps (each one evaluation, value and gradient, per
        seed).
      key: JAX PRNG key (or int) for the initial area-weighted samples.
      method: ``"bundle"`` or ``"adam"`` (above).
      num_results: ``"bundle"``: at most this many distinct grasps are
        returned (default ``num_seeds``).
      learning_rate, schedule, optimizer: ``"adam"`` only: peak step in
        object sizes; ``"cosine"``, ``"exponential"``, ``"constant"`` or an
        optax schedule; an optax GradientTransformation replacing both.
      min_separation: minimum contact distance as a fraction of the size.
      separation_weight: weight of the separation penalty.
      forbidden_spheres: (K, 4) ``[cx, cy, cz, r]`` zones (soft penalty).
      forbidden_boxes: (L, 2, 3) axis-aligned ``[lower, upper]`` zones (soft).
      forbidden_faces: (F,) bool mask or indices of faces no contact may
        touch (hard: excluded from the projection); seed 003's forbidden
        zones marked on the mesh.
      forbidden_weight: weight of the zone penalty.
      offset: distance (fraction of the size) outside the surface at which
        the contacts' anchor points are held (default
        ``defaults.PLAN_OFFSET_REL`` for ``"bundle"``, ``OFFSET_REL`` for
        ``"adam"``).
      restarts: ``"bundle"``: 0 never restarts a seed, anything else (the
        default) restarts stalled seeds whenever they stall; ``"adam"``: how
        many evenly spaced times stalled seeds are re-drawn (default 2).
      init_points: optional (S, m, 3) starting points (projected first).
      config: engine :class:`gqjax.Config` used for every evaluation and for
        the certification.
      time_budget: stop the ascent after this many seconds (checked per
        step; the final certification comes on top).
      crease_angle: normal smoothing crease (degrees), see
        :mod:`gqjax.geometry.surface`.
      ascent_model: ``"bundle"``: the model ascended, ``"auto"`` (exact L1
        cones ascend on their inscribed ``defaults.PLAN_SURROGATE_EDGES``-edge
        pyramid, every other model on itself), ``None`` (the model itself) or
        a :class:`gqjax.GraspModel`.  Returned qualities are always the
        engine's certified values under ``model``.
      screen: ``"bundle"``: fresh seeds are the best of this many random
        grasps each (0 or 1: plain random seeds).
      pool: ``"bundle"``: > 0 screens ``pool x num_seeds`` random grasps up
        front (batched, value only) and starts from the best distinct ones;
        later fresh restarts take the pool's next best first.  Its time
        counts against ``time_budget``.  Ignored with ``init_points``.
      elite_fraction: ``"bundle"``: fraction of restarts from perturbed elites.
      elite_sigma: ``"bundle"``: their tangent perturbation, fraction of the size.
      local_faces: ``"bundle"``: faces searched per contact (see
        :mod:`gqjax.plan.local_surface`), or prebuilt
        :class:`gqjax.plan.local_surface.LocalFaces`.
      dtype: float dtype (default JAX's default float).
      progress: optional ``progress(done, total)`` after each optimiser step
        (the CLI's progress bar).
    Returns:
      :class:`PlanResult`, best first.
    Raises:
      ValueError: bad sizes, zones, model or mesh.
    """
    t0 = time.perf_counter()
    if method not in ("bundle", "adam"):
        raise ValueError(f"method must be 'bundle' or 'adam', got {method!r}")
    if int(n_contacts) < 1:
        raise ValueError(f"n_contacts must be >= 1, got {n_contacts}")
    if int(num_seeds) < 1:
        raise ValueError(f"num_seeds must be >= 1, got {num_seeds}")
    if int(steps) < 0:
        raise ValueError(f"steps must be >= 0, got {steps}")
    if num_results is not None and int(num_results) < 1:
        raise ValueError(f"num_results must be >= 1, got {num_results}")
    m, S = int(n_contacts), int(num_seeds)
    if method == "adam":
        lr_fn = make_schedule(learning_rate, steps, schedule)
    prepared = surface_lib.as_prepared(mesh, crease_angle=crease_angle,
                                       forbidden_faces=forbidden_faces, dtype=dtype)
    if forbidden_faces is not None and isinstance(mesh, surface_lib.PreparedMesh):
        raise ValueError("pass forbidden_faces to prepare_surface when giving a PreparedMesh")
    model = resolve_model(model, prepared)
    surf = prepared.surface
    dt = prepared.dtype
    if offset is None:
        offset = defaults.PLAN_OFFSET_REL if method == "bundle" else OFFSET_REL
    spheres, boxes = _check_zones(forbidden_spheres, forbidden_boxes, dt)
    pen = Penalties(offset=jnp.asarray(float(offset) * prepared.size, dt),
                    min_separation=jnp.asarray(float(min_separation) * prepared.size, dt),
                    separation_weight=jnp.asarray(separation_weight, dt), spheres=spheres,
                    boxes=boxes, forbidden_weight=jnp.asarray(forbidden_weight, dt),
                    size=surf.size)
    if init_points is not None and np.shape(init_points) != (S, m, 3):
        raise ValueError(f"init_points must have shape ({S}, {m}, 3), got "
                         f"{np.shape(init_points)}")
    if method == "bundle":
        from gqjax.plan import ascent

        return ascent.plan(prepared, m, model, pen, num_seeds=S, steps=int(steps), key=key,
                           config=config, time_budget=time_budget,
                           restarts=True if restarts is None else bool(restarts),
                           num_results=S if num_results is None else int(num_results),
                           ascent_model=ascent_model, screen=screen, pool=int(pool),
                           elite_fraction=elite_fraction, elite_sigma=elite_sigma,
                           local_faces=local_faces, offset=float(offset) * prepared.size,
                           progress=progress, init_points=init_points, t0=t0)
    restarts = RESTARTS if restarts is None else int(restarts)

    if init_points is None:
        pts, _ = prepared.sample(S * m, seed=seed_from_key(key))
        x0 = pts.reshape(S, m, 3)
    else:
        x0 = np.asarray(init_points, np.float64)
    x0 = surface_lib.project_points(surf, jnp.asarray(x0, dt)).point
    z = (_offset_jit(*commit((surf, x0, pen.offset))) - surf.center) / surf.size

    opt, opt_state, inject = init_optimizer(optimizer, z, dt)
    hist_q, hist_j, hist_t, hist_lr = [], [], [], []
    best = None
    n_eval = int(steps) + 1
    reseed_at = restart_steps(int(steps), int(restarts))
    rkey = jax.random.PRNGKey(seed_from_key(key) + 1)
    for t in range(n_eval):
        lr = float(lr_fn(min(t, max(int(steps) - 1, 0))))
        if inject:
            opt_state = set_learning_rate(opt_state, lr, dt)
        z_new, opt_state, out = _contact_step(z, opt_state, surf, model, pen,
                                              optimizer=opt, config=config)
        J, q, p, n, f, feas, _ = out
        cur = (J, q, p, n, f, feas, z)
        if best is None:
            best = cur
            init_q = q.value
            init_n = n
        else:
            # Feasible iterates beat infeasible ones; then the objective.
            better = (feas & ~best[5]) | ((feas == best[5]) & (J > best[0]))
            best = tree_where(better, cur, best)
        hist_q.append(q.value)
        hist_j.append(J)
        hist_lr.append(lr)
        if t + 1 in reseed_at:
            rkey, sub = jax.random.split(rkey)
            z_new, opt_state = _reseed(*commit((z_new, opt_state, surf, sub, stalled(q.value),
                                                pen.offset)))
        jax.block_until_ready(J)
        if progress is not None:
            progress(t + 1, n_eval)
        hist_t.append(time.perf_counter() - t0)
        z = z_new
        if time_budget is not None and hist_t[-1] - hist_t[0] >= float(time_budget):
            break

    J, q, p, n, f, feas, zb = best
    anchors = surf.center + surf.size * zb
    order = sort_order(q.value, feas)
    oj = jnp.asarray(order)
    hq = np.stack([np.asarray(v) for v in hist_q])
    hj = np.stack([np.asarray(v) for v in hist_j])
    hist = {
        "quality": hq,
        "objective": hj,
        "time": np.asarray(hist_t),
        "learning_rate": np.asarray(hist_lr),
        "best_so_far": np.maximum.accumulate(np.max(np.where(np.isfinite(hq), hq, -np.inf),
                                                    axis=1)),
    }
    faces = jnp.asarray(prepared.face_index)[f]
    tol = DISTINCT_TOL_REL * prepared.size
    pts = p[oj]
    distinct = np.zeros(S, bool)
    distinct[distinct_grasps(np.asarray(pts), tol)] = True
    info = {"method": "adam", "distinct_tol": tol, "evaluations": S * len(hist_t),
            "gradient_evaluations": S * len(hist_t), "runs": S * (1 + len(reseed_at)),
            "candidates": S, "ascent_model": model, "steps_run": len(hist_t)}
    return PlanResult(points=pts, normals=n[oj], quality=tree_take(q, oj), objective=J[oj],
                      feasible=feas[oj], faces=faces[oj], anchors=anchors[oj],
                      initial_points=x0[oj],
                      initial_quality=init_q[oj], history=hist, order=order,
                      wall_time=time.perf_counter() - t0, distinct=distinct, info=info,
                      initial_normals=init_n[oj])


# ---------------------------------------------------------------------------
# Distinct grasps
# ---------------------------------------------------------------------------

def grasp_distance(a, b, perms=None):
    """Permutation-invariant distance between contact sets.

    ``min over contact matchings pi of max_i |a_i - b_pi(i)|``.

    Args:
      a: (m, 3) one grasp.
      b: (K, m, 3) grasps to compare with.
      perms: optional (P, m) permutations (default: all of them).
    Returns:
      (K,) distances.
    """
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    m = a.shape[0]
    if perms is None:
        perms = np.asarray(list(itertools.permutations(range(m))), np.int64)
    ap = a[perms]                                                 # (P, m, 3)
    d = np.linalg.norm(b[:, None, :, :] - ap[None], axis=-1)      # (K, P, m)
    return d.max(axis=-1).min(axis=-1)


def distinct_grasps(points, tol: float, mask=None, max_permutations: int = 720) -> np.ndarray:
    """Greedy set of mutually distinct grasps, in the given order.

    Rule: walking the grasps in order (pass them best first), a grasp is kept
    when its :func:`grasp_distance` to every grasp kept so far exceeds
    ``tol``.  Contacts are matched under all permutations (fingers of a
    symmetric hand are interchangeable); the result is a maximal set whose
    members differ by more than ``tol`` in at least one contact.

    Args:
      points: (N, m, 3) contacts.
      tol: distance (same units as ``points``), e.g.
        ``defaults.DISTINCT_TOL_REL * size``.
      mask: optional (N,) bool of candidates (e.g. force closure & feasible).
      max_permutations: refuse ``m!`` above this (m <= 6).
    Returns:
      Indices into ``points`` of the kept grasps.
    """
    pts = np.asarray(points, np.float64)
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise ValueError(f"points must have shape (N, m, 3), got {pts.shape}")
    N, m = pts.shape[:2]
    cand = np.arange(N) if mask is None else np.nonzero(np.asarray(mask, bool))[0]
    if math.factorial(m) > max_permutations:
        raise ValueError(f"{m} contacts have {math.factorial(m)} matchings (> {max_permutations})")
    perms = np.asarray(list(itertools.permutations(range(m))), np.int64)
    if len(cand) == 0:
        return np.zeros(0, np.int64)
    # Prefilter with a KD-tree on the contact centroids: for any matching,
    # max_i |a_i - b_pi(i)| >= |mean(a) - mean(b)|, so only grasps whose
    # centroids are within tol can be duplicates (exact, not a heuristic).
    from scipy.spatial import cKDTree

    sub = pts[cand]
    cen = sub.mean(axis=1)
    radius = float(tol) * (1 + defaults.DEDUP_RADIUS_SLACK_REL) + defaults.HOST_TINY
    pairs = cKDTree(cen).query_pairs(r=radius, output_type="ndarray")
    if len(pairs) > DEDUP_MAX_PAIRS:
        # Heavily clustered input (many copies of a few grasps): the greedy
        # scan against the kept grasps whose centroids lie in the 27 grid
        # cells (side = the query radius) around the candidate's is cheaper
        # than checking every close pair; same rule, same result.
        cell = np.floor(cen / radius).astype(np.int64)
        offsets = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]
        grid: dict = {}
        kept_mask = np.zeros(len(cand), bool)
        for k in range(len(cand)):
            cx, cy, cz = (int(v) for v in cell[k])
            near = [j for dx, dy, dz in offsets for j in grid.get((cx + dx, cy + dy, cz + dz), ())]
            if near and np.min(grasp_distance(sub[k], sub[near], perms)) <= tol:
                continue
            kept_mask[k] = True
            grid.setdefault((cx, cy, cz), []).append(k)
        return cand[kept_mask].astype(np.int64)
    dup = np.zeros(len(pairs), bool)
    for s0 in range(0, len(pairs), DEDUP_CHUNK):
        pr = pairs[s0:s0 + DEDUP_CHUNK]
        a = sub[pr[:, 0]][:, None]                                 # (C, 1, m, 3)
        b = sub[pr[:, 1]][:, perms]                                # (C, P, m, 3)
        d = np.linalg.norm(a - b, axis=-1).max(axis=-1).min(axis=-1)
        dup[s0:s0 + DEDUP_CHUNK] = d <= tol
    # Greedy in the given order: k is dropped when a kept earlier grasp is a
    # duplicate of it.
    pr = np.sort(pairs[dup], axis=1)                                # (lo, hi)
    order = np.argsort(pr[:, 1], kind="stable")
    hi, lo = pr[order, 1], pr[order, 0]
    starts = np.searchsorted(hi, np.arange(len(cand) + 1))
    kept_mask = np.zeros(len(cand), bool)
    for k in range(len(cand)):
        earlier = lo[starts[k]:starts[k + 1]]
        kept_mask[k] = not kept_mask[earlier].any()
    return cand[kept_mask].astype(np.int64)
