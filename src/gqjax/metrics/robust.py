"""Robust grasp quality under Gaussian contact uncertainty (Monte Carlo).

For each grasp, ``num_samples`` perturbed copies are drawn

* contact positions ``p + sigma_position * N(0, I_3)`` (isotropic, in the
  mesh's length unit);
* contact normals rotated by a random tangent rotation vector
  ``omega ~ N(0, sigma_normal^2 I_2)`` (radians):
  ``n' = cos|omega| n + sin|omega| omega/|omega|``;
* friction ``mu + sigma_friction * N(0, 1)`` per contact, floored at
  ``FRICTION_FLOOR`` (the engine needs ``mu > 0``);

and evaluated with the batched engine (Ferrari-Canny, or a task-set quality
from :mod:`gqjax.metrics.object_wrench_space`).  The summaries are the expected
quality, the probability of force closure, and their standard errors
(Dex-Net's "robust epsilon" and "probability of force closure", Mahler et al.
2016/2017).

Randomness comes only from the explicit ``key``: grasp ``g`` of the flattened
batch draws from ``jax.random.fold_in(key, g)``, so a grasp's samples depend
on its position in the batch and on the key, never on chunking or on the
other rows.
"""

from __future__ import annotations

import functools
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults
from gqjax.wrench import checks as validation
from gqjax.metrics.gws import ferrari_canny
from gqjax.wrench.model import GraspModel, tangent_frame
from gqjax.engine import Config, Status

__all__ = ["DEXNET_PRESET", "FRICTION_FLOOR", "PRESETS", "RobustQuality", "perturb_contacts",
           "robust_quality"]

# The friction floor lives in gqjax.defaults; alias because it is part of
# this module's public names (__all__) and tests read robust.FRICTION_FLOOR.
FRICTION_FLOOR = defaults.FRICTION_FLOOR

# Dex-Net's robust Ferrari-Canny defaults, from BerkeleyAutomation/dex-net
# test/config.yaml, metrics.robust_ferrari_canny (quality_type
# robust_quasi_static): gripper pose sigma_grasp_trans_{x,y,z} = 0.005 m,
# sigma_grasp_rot_{x,y,z} = 0.001 rad; object pose sigma_obj_trans = 0.01 m,
# sigma_obj_rot = 0.01 rad; params sigma_friction_coef = 0.1;
# num_quality_samples = 25 (with friction_coef 0.5, num_cone_faces 8,
# soft_fingers 1, which belong to the GraspModel, not to this preset).
# Dex-Net perturbs the two rigid poses and re-finds the contacts by closing
# the jaws on the perturbed object; we perturb contacts directly and
# independently, so its numbers are mapped, not reproduced: the relative
# gripper-object translation has per-axis sigma sqrt(0.005^2 + 0.01^2) m and
# the relative rotation sqrt(0.001^2 + 0.01^2) rad, used here as the contact
# position and normal sigmas.  The Dex-Net 2.0 paper's own values were not
# confirmed from a primary source.
DEXNET_PRESET = {
    "sigma_position": float(np.hypot(0.005, 0.01)),
    "sigma_normal": float(np.hypot(0.001, 0.01)),
    "sigma_friction": 0.1,
    "num_samples": 25,
}
PRESETS = {"dexnet": DEXNET_PRESET}


class RobustQuality(NamedTuple):
    """Monte Carlo summary of a batch of grasps (every field has the batch shape).

    Attributes:
      expected: mean quality over the valid samples (signed: not-force-closure
        samples contribute their negative value unless ``clip_at_zero``);
        ``-inf`` when no sample is valid.
      expected_std_error: standard error of ``expected`` (sample standard
        deviation / sqrt(valid samples)); ``inf`` with fewer than 2 samples.
      force_closure_probability: fraction of valid samples in force closure.
      force_closure_std_error: ``sqrt(p (1 - p) / n)`` (binomial).
      valid_samples: samples whose perturbed input was valid (int32).
      status: int32 OR of the samples' :class:`gqjax.Status` flags, so that
        MAX_ITERATIONS / CAPACITY / DEGENERATE in any sample stays visible.
    """

    expected: jax.Array
    expected_std_error: jax.Array
    force_closure_probability: jax.Array
    force_closure_std_error: jax.Array
    valid_samples: jax.Array
    status: jax.Array


def _check_sigma(name, value):
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number >= 0, got {value!r}") from exc
    if not np.isfinite(v) or v < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


def _perturb_one(key, points, normals, mu, sp, sn, sf):
    """Samples of one grasp.

    Args:
      key: PRNG key of the grasp; points, normals: (m, 3); mu: (m,).
      sp, sn, sf: sigmas (scalars); S = leading dim of the returned arrays
        is set by the caller through vmap over keys.
    Returns:
      ``(points (m, 3), normals (m, 3), mu (m,))`` of one sample.
    """
    kp, kn, kf = jax.random.split(key, 3)
    m = points.shape[0]
    dt = points.dtype
    p = points + sp * jax.random.normal(kp, (m, 3), dt)
    n, t1, t2 = jax.vmap(tangent_frame)(normals)
    om = sn * jax.random.normal(kn, (m, 2), dt)
    ang2 = om[:, 0] ** 2 + om[:, 1] ** 2
    pos = ang2 > 0
    ang = jnp.sqrt(jnp.where(pos, ang2, 1.0))
    axis = (om[:, :1] * t1 + om[:, 1:] * t2) / ang[:, None]
    n_new = jnp.where(pos[:, None], jnp.cos(ang)[:, None] * n + jnp.sin(ang)[:, None] * axis, n)
    f = jnp.maximum(mu + sf * jax.random.normal(kf, (m,), dt), defaults.FRICTION_FLOOR)
    return p, n_new, f


@functools.partial(jax.jit, static_argnames=("num_samples",))
def _sample(key, index, points, normals, mu, sp, sn, sf, *, num_samples):
    def grasp(g, p, n, f):
        keys = jax.random.split(jax.random.fold_in(key, g), num_samples)
        return jax.vmap(lambda k: _perturb_one(k, p, n, f, sp, sn, sf))(keys)

    return jax.vmap(grasp)(index, points, normals, mu)


def perturb_contacts(points, normals, friction, key, *, num_samples: int,
                     sigma_position: float, sigma_normal: float, sigma_friction: float):
    """Draw the perturbed contacts :func:`robust_quality` evaluates.

    Args:
      points, normals: (..., m, 3); friction: scalar or broadcastable to
        (..., m); key: ``jax.random`` key.
      num_samples, sigma_*: see :func:`robust_quality`.
    Returns:
      ``(points (..., S, m, 3), normals (..., S, m, 3), friction (..., S, m))``
      with ``S = num_samples``; normals are unit.
    """
    if not isinstance(num_samples, (int, np.integer)) or num_samples < 1:
        raise ValueError(f"num_samples must be a positive int, got {num_samples!r}")
    sp = _check_sigma("sigma_position", sigma_position)
    sn = _check_sigma("sigma_normal", sigma_normal)
    sf = _check_sigma("sigma_friction", sigma_friction)
    points, normals = validation.check_contacts(points, normals)
    dt = points.dtype
    batch_shape, m = points.shape[:-2], points.shape[-2]
    try:
        mu = jnp.broadcast_to(jnp.asarray(friction, dt), batch_shape + (m,))
    except ValueError as exc:
        raise ValueError(f"friction of shape {np.shape(friction)} does not broadcast to the "
                         f"contacts' shape {batch_shape + (m,)}") from exc
    B = int(np.prod(batch_shape, dtype=np.int64))
    index = jnp.arange(B, dtype=jnp.uint32)
    p, n, f = _sample(key, index, points.reshape(B, m, 3), normals.reshape(B, m, 3),
                      mu.reshape(B, m), jnp.asarray(sp, dt), jnp.asarray(sn, dt),
                      jnp.asarray(sf, dt), num_samples=int(num_samples))
    S = int(num_samples)
    return (p.reshape(batch_shape + (S, m, 3)), n.reshape(batch_shape + (S, m, 3)),
            f.reshape(batch_shape + (S, m)))


@jax.jit
def _summarise(value, fc, status, clip):
    invalid = (status & int(Status.INVALID_INPUT)) > 0
    valid = ~invalid
    n = jnp.sum(valid, axis=-1)
    nf = n.astype(value.dtype)
    v = jnp.where(clip, jnp.maximum(value, 0.0), value)
    v = jnp.where(valid, v, 0.0)
    mean = jnp.sum(v, axis=-1) / jnp.maximum(nf, 1.0)
    dev = jnp.where(valid, v - mean[..., None], 0.0)
    var = jnp.sum(dev ** 2, axis=-1) / jnp.maximum(nf - 1.0, 1.0)
    se = jnp.where(n >= 2, jnp.sqrt(var / jnp.maximum(nf, 1.0)), jnp.inf)
    p = jnp.sum(valid & fc, axis=-1) / jnp.maximum(nf, 1.0)
    pse = jnp.where(n >= 1, jnp.sqrt(p * (1.0 - p) / jnp.maximum(nf, 1.0)), jnp.inf)
    flags = jax.lax.reduce(status, np.int32(0), jax.lax.bitwise_or, (status.ndim - 1,))
    return (jnp.where(n > 0, mean, -jnp.inf), se, p.astype(value.dtype), pse,
            n.astype(jnp.int32), flags.astype(jnp.int32))


def robust_quality(points, normals, model: GraspModel, key, *, num_samples: Optional[int] = None,
                   sigma_position: Optional[float] = None, sigma_normal: Optional[float] = None,
                   sigma_friction: Optional[float] = None, preset: Optional[str] = "dexnet",
                   task_vertices=None, task_matrix=None, clip_at_zero: bool = False,
                   mask=None, config: Optional[Config] = None,
                   chunk_size: Optional[int] = None) -> RobustQuality:
    """Expected quality and probability of force closure under contact noise.

    The metric is Ferrari-Canny (:func:`gqjax.ferrari_canny`), or with
    ``task_vertices`` the polytope task quality (:func:`gqjax.ows_quality`,
    e.g. Q_OWS), or with ``task_matrix`` the ellipsoid task quality.  All
    ``B * num_samples`` perturbed grasps go to the engine as one batch
    (chunked by the engine's driver), so the work is batched on the device.

    Args:
      points, normals: (..., m, 3) nominal contacts (normals inward).
      model: :class:`gqjax.GraspModel`; its friction is the nominal mu.
      key: ``jax.random`` key (explicit: same key, same samples).
      num_samples: samples per grasp.
      sigma_position: contact position sigma (length unit of the points).
      sigma_normal: normal rotation sigma (radians, per tangent axis).
      sigma_friction: friction sigma (absolute).
      preset: ``"dexnet"`` (:data:`DEXNET_PRESET`) fills every argument left
        None; ``None`` requires all four explicitly.
      task_vertices: optional (V, 6) task polytope (see ``ows_quality``).
      task_matrix: optional (6, 6) ellipsoid matrix (see
        ``ellipsoid_task_quality``); not together with ``task_vertices``.
      clip_at_zero: count not-force-closure samples as 0, as Dex-Net's
        ``ferrari_canny_L1`` returns 0 for them (default: signed values).
      mask: optional (..., m) bool contacts in use (same for every sample).
      config, chunk_size: passed to the engine.
    Returns:
      :class:`RobustQuality` with the batch shape ``...``.
    Raises:
      ValueError: unknown preset, missing or negative sigmas, both task
        arguments, or anything the engine entry point rejects.
    """
    if preset is not None and preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)} or None")
    base = PRESETS.get(preset, {}) if preset is not None else {}
    args = {"num_samples": num_samples, "sigma_position": sigma_position,
            "sigma_normal": sigma_normal, "sigma_friction": sigma_friction}
    for name, val in args.items():
        if val is None:
            if name not in base:
                raise ValueError(f"{name} is required when preset is None")
            args[name] = base[name]
    if task_vertices is not None and task_matrix is not None:
        raise ValueError("pass task_vertices or task_matrix, not both")
    if not isinstance(model, GraspModel):
        raise ValueError(f"model must be a gqjax.GraspModel, got {type(model).__name__}")
    model.require_numeric_scale()
    points, normals = validation.check_contacts(points, normals)
    batch_shape, m = points.shape[:-2], points.shape[-2]
    S = args["num_samples"]
    p, n, f = perturb_contacts(points, normals, model.friction, key, num_samples=S,
                               sigma_position=args["sigma_position"],
                               sigma_normal=args["sigma_normal"],
                               sigma_friction=args["sigma_friction"])
    if mask is not None:
        mk = validation.check_mask(mask, batch_shape + (m,))
        mask = jnp.broadcast_to(mk[..., None, :], batch_shape + (S, m))
    sampled = model.replace(friction=f)
    kw = dict(mask=mask, config=config, chunk_size=chunk_size)
    if task_vertices is not None:
        from gqjax.metrics.object_wrench_space import ows_quality
        q = ows_quality(p, n, sampled, task_vertices, **kw)
    elif task_matrix is not None:
        from gqjax.metrics.object_wrench_space import ellipsoid_task_quality
        q = ellipsoid_task_quality(p, n, sampled, task_matrix, **kw)
    else:
        q = ferrari_canny(p, n, sampled, **kw)
    out = _summarise(q.value, q.force_closure, q.status, jnp.asarray(bool(clip_at_zero)))
    return RobustQuality(*out)
