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

import dataclasses
import functools
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults, engine
from gqjax.wrench import checks as validation
from gqjax.wrench import cones as wrench_lib
from gqjax.engine import Config, Quality, Solution, Status, invalid_quality
from gqjax.linalg_small import dot
from gqjax.wrench.model import GraspModel
from gqjax.wrench.support import ContactOracle, MinkowskiOracle, PointSetOracle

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
    # (s - sg(s)) is exactly 0 in the forward pass, so the value keeps its
    # outward rounding; (v + s) - s would round it away when |s| >> |v|.
    value = sg(q.value) + (surrogate - sg(surrogate))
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


def contact_quality(points, normals, mask, model: GraspModel, rc, task=None, *,
                    backend: str = "auto", params=None):
    """Quality of a batch of contact grasps (the traceable core).

    Args:
      points, normals: (B, m, 3).
      mask: (B, m) bool contacts in use.
      model: the batched model of :meth:`GraspModel.per_grasp` (friction
        (B, m), torque scale (B,), centre (B, 3), soft finger (B, m) or None;
        static cone/norm).
      rc: ResolvedConfig (static; None with the compiled backend and
        ``params``).
      task: optional :class:`gqjax.wrench.support.TaskSupport` shared by the batch
        (held constant: no gradient flows into K).
      backend, params: as :func:`gqjax.engine.solve`.
    Returns:
      ``(Quality, Solution)`` with leading axis B; Quality's value/lower carry
      the envelope-theorem gradient.
    """
    valid, points, normals, mask, mu = jax.vmap(_sanitize_contacts)(
        points, normals, mask, model.friction)
    model = model.with_friction(mu)
    basis = jax.vmap(wrench_lib.contact_basis)(points, normals, model)
    B = basis.shape[0]
    rim = None
    if model.linearized:
        rim = jnp.broadcast_to(wrench_lib.rim_coefficients(model, basis.dtype),
                               (B,) + (model.edges, 4))
    oracles = ContactOracle(sg(basis), rim, mask, model.norm)
    sol = engine.solve(oracles, rc, task, backend=backend, params=params)
    q = jax.vmap(_with_gradient)(sol, dataclasses.replace(oracles, basis=basis))
    return jax.vmap(invalid_quality)(q, ~valid), sol


@functools.partial(jax.jit, static_argnames=("rc", "backend"))
def _contacts_batched(points, normals, mask, model, params, *, rc, backend):
    q, _ = contact_quality(points, normals, mask, model, rc, backend=backend, params=params)
    return q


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
    b = prepare_contacts(points, normals, model, mask=mask, tol=tol, max_iters=max_iters,
                         config=config)

    m = b.flat[0].shape[1]

    def make_fn(rc):
        be, rc_static, params = engine.call_args(rc, contacts=m, norm=model.norm)

        def fn(p, n, mk, mdl):
            return _contacts_batched(p, n, mk, mdl, params, rc=rc_static, backend=be)
        return fn

    out = _solve(make_fn, b.config, b.resolve, b.flat, b.size, chunk_size, progress,
                 label_bytes=b.label_bytes, contacts=m)
    return _reshape(out, b.batch_shape)


class ContactBatch(NamedTuple):
    """Validated, flattened contact inputs shared by the contact metrics.

    Attributes:
      flat: ``(points (B,m,3), normals (B,m,3), mask (B,m), model)``, with
        ``model`` the batched :meth:`GraspModel.per_grasp` (friction per
        contact a field of it); the driver chunks every leaf.
      size: B, the flattened batch size.
      batch_shape: the caller's batch shape.
      config: the merged :class:`Config`.
      resolve: ``Config -> ResolvedConfig`` for this model and dtype.
      label_bytes: bytes of one support point's label (contact coefficients).
    """

    flat: tuple
    size: int
    batch_shape: tuple
    config: Config
    resolve: Callable
    label_bytes: int


def prepare_contacts(points, normals, model: GraspModel, *, mask, tol, max_iters,
                     config: Optional[Config]) -> ContactBatch:
    """Validate contact inputs in Python (before any tracing) and flatten the batch.

    Args:
      points, normals: (..., m, 3) contacts.
      model: :class:`gqjax.GraspModel`.
      mask: optional (..., m) bool.
      tol, max_iters, config: as :func:`ferrari_canny`.
    Returns:
      :class:`ContactBatch`.
    Raises:
      ValueError: as :func:`ferrari_canny`.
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
    batched = model.per_grasp(batch_shape, m, dtype)
    cfg = _merge_config(config, tol, max_iters)
    gens = model.generator_count(m)

    def resolve(c):
        return c.resolve(dtype, exact=not model.linearized, generators=gens)

    resolve(cfg)  # validate before tracing
    B = int(np.prod(batch_shape, dtype=np.int64))
    flat = (points.reshape(B, m, 3), normals.reshape(B, m, 3), mask.reshape(B, m), batched)
    return ContactBatch(flat, B, batch_shape, cfg, resolve, m * 4 * dtype.itemsize)


def _solve(make_fn, cfg, resolve, flat, B, chunk_size, progress, *, label_bytes, extra_bytes=0,
           contacts=0, summands=0):
    def bytes_per_grasp(rc):
        be = engine.backend_for(rc.backend, contacts=contacts, summands=summands)
        return engine.working_set_bytes(rc, be, label_bytes) + extra_bytes

    be = engine.backend_for(cfg.backend, contacts=contacts, summands=summands)
    return engine.solve_with_retry(
        make_fn, cfg, resolve, flat, B, chunk_size=chunk_size,
        bytes_per_grasp=bytes_per_grasp,
        progress=progress, retries=cfg.capacity_retries, growth=defaults.CAPACITY_GROWTH,
        capacity_flag=int(Status.CAPACITY), reserved_bytes=engine.reserved_bytes(be))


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


def _sanitize_points(w, mk):
    valid = _point_valid(w, mk)
    w_safe = jnp.where(valid & mk[..., None], w, 0.0)
    w_safe = jnp.where(jnp.isfinite(w_safe), w_safe, 0.0)
    mk_safe = jnp.where(valid, mk, jnp.ones_like(mk))
    return valid, w_safe, mk_safe


def _quality_of(oracles_grad, stopped, rc, valid, task=None, *, backend="auto", params=None):
    sol = engine.solve(stopped, rc, task, backend=backend, params=params)
    q = jax.vmap(_with_gradient)(sol, oracles_grad)
    return jax.vmap(invalid_quality)(q, ~valid)


@functools.partial(jax.jit, static_argnames=("oracle", "rc", "backend"))
def _finite_set_batched(generators, mask, params, *, oracle, rc, backend):
    """Quality of a batch of finitely generated sets; ``oracle`` is
    :class:`PointSetOracle` or :class:`MinkowskiOracle`."""
    valid, g, mk = jax.vmap(_sanitize_points)(generators, mask)
    return _quality_of(oracle(g, mk), oracle(sg(g), mk), rc, valid, backend=backend,
                       params=params)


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

    def resolve(c):
        return c.resolve(w.dtype, exact=False, generators=n)

    resolve(cfg)
    B = int(np.prod(batch_shape, dtype=np.int64))
    flat = (w.reshape(B, n, 6), mask.reshape(B, n))

    def make_fn(rc):
        be, rc_static, params = engine.call_args(rc)
        return lambda a, b: _finite_set_batched(a, b, params, oracle=PointSetOracle,
                                                 rc=rc_static, backend=be)

    out = _solve(make_fn, cfg, resolve, flat, B, chunk_size, progress, label_bytes=4,
                 extra_bytes=n * 6 * w.dtype.itemsize)
    return _reshape(out, batch_shape)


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
    gens = int(min(float(k) ** m, 1e9))

    def resolve(c):
        return c.resolve(s.dtype, exact=False, generators=gens)

    resolve(cfg)
    B = int(np.prod(batch_shape, dtype=np.int64))
    flat = (s.reshape(B, m, k, 6), mask.reshape(B, m, k))

    def make_fn(rc):
        be, rc_static, params = engine.call_args(rc, summands=m)
        return lambda a, b: _finite_set_batched(a, b, params, oracle=MinkowskiOracle,
                                                 rc=rc_static, backend=be)

    out = _solve(make_fn, cfg, resolve, flat, B, chunk_size, progress, label_bytes=4 * m,
                 extra_bytes=m * k * 6 * s.dtype.itemsize, summands=m)
    return _reshape(out, batch_shape)
