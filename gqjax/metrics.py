"""Public batched metrics: Ferrari-Canny on contacts, point sets, Minkowski sums.

Each entry point validates its arguments in Python (clear errors before any
tracing), flattens the batch, and maps a single-grasp core with ``jax.vmap``
through the chunking driver.  Per grasp, bad values (NaN, zero normals, ...)
are replaced by a harmless dummy so that nothing downstream produces NaN, and
the row is flagged ``INVALID_INPUT``; other rows never see it.

Gradients: the solver itself runs on stop-gradient inputs (its while loops
are not differentiated).  The value then gets the envelope-theorem gradient
through a surrogate ``u* . x*(theta)``: ``u*`` is the optimal direction and
``x*`` the optimal wrench re-evaluated from the labels of the support points
that span the optimum (the nearest facet's vertices, or the distance phase's
corral), with their barycentric weights held fixed.  This is Danskin's
theorem for ``Q = min_u max_{w in W} u.w``; it is exact when the optimum is
unique and stays correct under ties between contacts (L1), where
differentiating ``h_W(u*)`` alone would pick one contact arbitrarily.
"""

from __future__ import annotations

import functools
from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import driver, validation
from gqjax import wrench as wrench_lib
from gqjax.linalg_small import dot
from gqjax.model import GraspModel
from gqjax.quality import Config, Quality, Solution, invalid_quality, solve
from gqjax.support import ContactOracle, MinkowskiOracle, PointSetOracle

sg = jax.lax.stop_gradient


def _merge_config(config: Optional[Config], tol, max_iters) -> Config:
    cfg = config or Config()
    changes = {}
    if tol is not None:
        changes["tol"] = tol
    if max_iters is not None:
        changes["max_iters"] = max_iters
    return Config(**{**cfg.__dict__, **changes}) if changes else cfg


def _with_gradient(sol: Solution, oracle_grad) -> Quality:
    """Attach the envelope-theorem gradient to ``value`` and ``lower``."""
    q = sol.quality
    u = sg(q.direction)
    x_star = oracle_grad.optimal_point(sol.labels, sg(sol.weights), u)
    surrogate = dot(u, x_star) / sg(sol.task_scale)
    value = sg(q.value) + surrogate - sg(surrogate)
    return q._replace(value=value, lower=value)


# ---------------------------------------------------------------------------
# Contacts
# ---------------------------------------------------------------------------

_DUMMY_NORMAL = (0.0, 0.0, 1.0)


def _sanitize_contacts(points, normals, mask, mu):
    valid = validation.contact_row_valid(points, normals, mask)
    mu_ok = jnp.isfinite(mu) & (mu > 0)
    valid = valid & jnp.all(mu_ok | ~mask)
    dummy_n = jnp.asarray(_DUMMY_NORMAL, normals.dtype)
    points = jnp.where(valid, points, 0.0)
    normals = jnp.where(valid, normals, dummy_n)
    mu = jnp.where(valid, mu, 0.5)
    mask = jnp.where(valid, mask, True)
    return valid, points, normals, mask, mu


def contact_quality_one(points, normals, mask, mu, model: GraspModel, rc, task=None):
    """Quality of one contact grasp (the vmapped core).

    Args:
      points, normals: (m, 3).
      mask: (m,) bool contacts in use.
      mu: (m,) friction per contact (traced; overrides ``model.friction``).
      model: GraspModel (static cone/norm; traced scale/centre/soft finger).
      rc: ResolvedConfig.
      task: optional ``u -> (h_K, y_K)`` task-set support (no gradient).
    Returns:
      (Quality, Solution) for the grasp.
    """
    valid, points, normals, mask, mu = _sanitize_contacts(points, normals, mask, mu)
    model_g = model.replace(friction=mu)
    basis = wrench_lib.contact_basis(points, normals, model_g)
    rim = wrench_lib.rim_coefficients(model, basis.dtype) if model.linearized else None
    oracle = ContactOracle(sg(basis), rim, mask, model.norm)
    sol = solve(oracle, rc, task=task)
    q = _with_gradient(sol, oracle._replace(basis=basis))
    return invalid_quality(q, ~valid), sol


def _contact_generators(model: GraspModel, m: int) -> int:
    if not model.linearized:
        return 0
    k = model.edges
    if model.norm == "l1":
        return m * k
    return int(min(float(k) ** m, 1e9))


@functools.partial(jax.jit, static_argnames=("rc", "cone", "norm"))
def _contacts_batched(points, normals, mask, mu, ts, center, soft, *, rc, cone, norm):
    # Friction is per contact and traced (it comes in as ``mu``); the pytree
    # constructor skips validation of traced leaves.
    model = GraspModel.tree_unflatten((cone, norm), (1.0, ts, center, soft))

    def one(p, n, mk, m_):
        q, _ = contact_quality_one(p, n, mk, m_, model, rc)
        return q

    return jax.vmap(one)(points, normals, mask, mu)


def ferrari_canny(points, normals, model: GraspModel, *, mask=None, tol=None, max_iters=None,
                  config: Optional[Config] = None, chunk_size: Optional[int] = None,
                  progress: Optional[Callable[[int, int], None]] = None) -> Quality:
    """Signed Ferrari-Canny quality of contact grasps (any batch shape).

    Args:
      points: (..., m, 3) contact points.
      normals: (..., m, 3) inward contact normals (need not be unit).
      model: :class:`gqjax.GraspModel` (friction, cone, norm, torque scale).
      mask: optional (..., m) bool; False drops a contact, so grasps with
        fewer contacts can share a batch.
      tol: relative tolerance (exact cones); see :class:`gqjax.Config`.
      max_iters: hull-growth iteration limit.
      config: a full :class:`gqjax.Config` (``tol``/``max_iters`` override it).
      chunk_size: grasps per device chunk (default: from device memory).
      progress: ``progress(done, total)`` after each chunk.
    Returns:
      :class:`gqjax.Quality` with the batch shape ``...``.
    Raises:
      ValueError: bad shapes/dtypes, non-positive friction, unknown norm, or
        an unresolved ``torque_scale="radius"``.
    """
    if not isinstance(model, GraspModel):
        raise ValueError(f"model must be a gqjax.GraspModel, got {type(model).__name__}")
    model.require_numeric_scale()
    points, normals = validation.check_contacts(points, normals)
    dtype = points.dtype
    batch_shape, m = points.shape[:-2], points.shape[-2]
    mask = validation.check_mask(mask, batch_shape + (m,))
    if mask is None:
        mask = jnp.ones(batch_shape + (m,), bool)
    try:
        mu = jnp.broadcast_to(jnp.asarray(model.friction, dtype), batch_shape + (m,))
    except ValueError as exc:
        raise ValueError(f"friction of shape {np.shape(model.friction)} does not broadcast "
                         f"to the contacts' shape {batch_shape + (m,)}") from exc
    cfg = _merge_config(config, tol, max_iters)
    rc = cfg.resolve(dtype, exact=not model.linearized, generators=_contact_generators(model, m))
    B = int(np.prod(batch_shape, dtype=np.int64))
    flat = (points.reshape(B, m, 3), normals.reshape(B, m, 3), mask.reshape(B, m),
            mu.reshape(B, m))
    ts = jnp.asarray(model.torque_scale, dtype)
    center = jnp.zeros(3, dtype) if model.center is None else jnp.asarray(model.center, dtype)
    soft = None if model.soft_finger is None else jnp.asarray(model.soft_finger, dtype)

    def fn(p, n, mk, mu_):
        return _contacts_batched(p, n, mk, mu_, ts, center, soft, rc=rc, cone=model.cone,
                                 norm=model.norm)

    out = driver.run_chunked(fn, flat, B, chunk_size=chunk_size,
                             bytes_per_grasp=driver.state_bytes(rc, m * 4 * points.dtype.itemsize),
                             progress=progress)
    return _reshape(out, batch_shape)


def _reshape(q: Quality, batch_shape) -> Quality:
    return Quality(*[
        x.reshape(batch_shape + x.shape[1:]) for x in q])


# ---------------------------------------------------------------------------
# Frame-free wrench sets
# ---------------------------------------------------------------------------

def _point_valid(points, mask):
    finite = jnp.all(jnp.isfinite(points), axis=-1)
    ok = jnp.all(finite | ~mask) & jnp.any(mask)
    return ok


@functools.partial(jax.jit, static_argnames=("rc",))
def _points_batched(points, mask, *, rc):
    def one(w, mk):
        valid = _point_valid(w, mk)
        w_safe = jnp.where(valid, jnp.where(mk[:, None], w, 0.0), 0.0)
        mk_safe = jnp.where(valid, mk, jnp.ones_like(mk))
        w_safe = jnp.where(jnp.isfinite(w_safe), w_safe, 0.0)
        oracle = PointSetOracle(sg(w_safe), mk_safe)
        sol = solve(oracle, rc)
        q = _with_gradient(sol, oracle._replace(points=w_safe))
        return invalid_quality(q, ~valid)

    return jax.vmap(one)(points, mask)


def point_set_quality(wrenches, *, mask=None, tol=None, max_iters=None,
                      config: Optional[Config] = None, chunk_size: Optional[int] = None,
                      progress: Optional[Callable[[int, int], None]] = None) -> Quality:
    """Signed quality of ``W = conv(wrenches)``, frame-free.

    Args:
      wrenches: (..., n, 6) points of W.
      mask: optional (..., n) bool points in use.
      tol, max_iters, config, chunk_size, progress: as :func:`ferrari_canny`.
    Returns:
      :class:`gqjax.Quality` with the batch shape ``...``.
    """
    w = validation.check_points(wrenches)
    batch_shape, n = w.shape[:-2], w.shape[-2]
    mask = validation.check_mask(mask, batch_shape + (n,))
    if mask is None:
        mask = jnp.ones(batch_shape + (n,), bool)
    cfg = _merge_config(config, tol, max_iters)
    rc = cfg.resolve(w.dtype, exact=False, generators=n)
    B = int(np.prod(batch_shape, dtype=np.int64))
    flat = (w.reshape(B, n, 6), mask.reshape(B, n))

    def fn(a, b):
        return _points_batched(a, b, rc=rc)

    out = driver.run_chunked(fn, flat, B, chunk_size=chunk_size,
                             bytes_per_grasp=driver.state_bytes(rc, 4) + n * 6 * w.dtype.itemsize,
                             progress=progress)
    return _reshape(out, batch_shape)


@functools.partial(jax.jit, static_argnames=("rc",))
def _minkowski_batched(sets, mask, *, rc):
    def one(s, mk):
        finite = jnp.all(jnp.isfinite(s), axis=-1)
        valid = jnp.all(finite | ~mk) & jnp.any(mk)
        s_safe = jnp.where(valid & mk[..., None], s, 0.0)
        s_safe = jnp.where(jnp.isfinite(s_safe), s_safe, 0.0)
        mk_safe = jnp.where(valid, mk, jnp.ones_like(mk))
        oracle = MinkowskiOracle(sg(s_safe), mk_safe)
        sol = solve(oracle, rc)
        q = _with_gradient(sol, oracle._replace(sets=s_safe))
        return invalid_quality(q, ~valid)

    return jax.vmap(one)(sets, mask)


def minkowski_quality(sets, *, mask=None, tol=None, max_iters=None,
                      config: Optional[Config] = None, chunk_size: Optional[int] = None,
                      progress: Optional[Callable[[int, int], None]] = None) -> Quality:
    """Signed quality of ``W = sum_i conv(sets[i])`` (Minkowski sum).

    Args:
      sets: (..., m, k, 6) generators of the m summands.
      mask: optional (..., m) bool summands in use, or (..., m, k) bool
        generators in use (a summand with none in use is ``{0}``).
      tol, max_iters, config, chunk_size, progress: as :func:`ferrari_canny`.
    Returns:
      :class:`gqjax.Quality` with the batch shape ``...``.
    """
    s = validation.check_points(sets, name="sets", inner=2)
    batch_shape, m, k = s.shape[:-3], s.shape[-3], s.shape[-2]
    if mask is not None:
        mask = jnp.asarray(mask)
        if mask.shape[-1:] == (m,) and mask.ndim == len(batch_shape) + 1:
            mask = mask[..., None]
        mask = validation.check_mask(mask, batch_shape + (m, k))
    else:
        mask = jnp.ones(batch_shape + (m, k), bool)
    cfg = _merge_config(config, tol, max_iters)
    rc = cfg.resolve(s.dtype, exact=False, generators=int(min(float(k) ** m, 1e9)))
    B = int(np.prod(batch_shape, dtype=np.int64))
    flat = (s.reshape(B, m, k, 6), mask.reshape(B, m, k))

    def fn(a, b):
        return _minkowski_batched(a, b, rc=rc)

    out = driver.run_chunked(fn, flat, B, chunk_size=chunk_size,
                             bytes_per_grasp=driver.state_bytes(rc, 4 * m) + m * k * 6 * 4,
                             progress=progress)
    return _reshape(out, batch_shape)
