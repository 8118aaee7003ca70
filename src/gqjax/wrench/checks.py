"""Input checks: clear Python errors before tracing, per-row flags inside it.

Two kinds of bad input are told apart.  Misuse of the API (wrong rank, wrong
trailing dimensions, mismatched shapes, non-numeric dtypes) raises a
``ValueError`` before anything is traced.  Bad *values* inside a batch (NaN,
inf, zero normals, coincident or collinear contacts) are legitimate data: they
never raise; the affected rows get ``Status.INVALID_INPUT`` (or a degenerate
status) and the other rows are computed as if alone.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _as_float_array(x, name):
    if isinstance(x, jax.core.Tracer):
        arr = x
    else:
        try:
            arr = jnp.asarray(x)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a numeric array, got {type(x).__name__}") from exc
    if not (jnp.issubdtype(arr.dtype, jnp.floating) or jnp.issubdtype(arr.dtype, jnp.integer)):
        raise ValueError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    if not jnp.issubdtype(arr.dtype, jnp.floating):
        arr = arr.astype(jnp.result_type(float))
    return arr


def check_contacts(points, normals, *, batch: bool = True):
    """Validate contact arrays' shapes and dtypes.

    Args:
      points: (..., m, 3) contact points.
      normals: (..., m, 3) inward normals.
      batch: allow leading batch dimensions (else exactly (m, 3)).
    Returns:
      ``(points, normals)`` as floating JAX arrays of one common dtype.
    Raises:
      ValueError: on a bad rank, trailing dimension or shape mismatch.
    """
    points = _as_float_array(points, "points")
    normals = _as_float_array(normals, "normals")
    for name, arr in (("points", points), ("normals", normals)):
        if arr.ndim < 2 or arr.shape[-1] != 3:
            raise ValueError(f"{name} must have shape (..., m, 3), got {tuple(arr.shape)}")
        if not batch and arr.ndim != 2:
            raise ValueError(f"{name} must have shape (m, 3), got {tuple(arr.shape)}")
    if points.shape != normals.shape:
        raise ValueError(
            f"points {tuple(points.shape)} and normals {tuple(normals.shape)} must match")
    if points.shape[-2] < 1:
        raise ValueError("a grasp needs at least one contact")
    dtype = jnp.result_type(points.dtype, normals.dtype)
    return points.astype(dtype), normals.astype(dtype)


def check_mask(mask, shape):
    """Validate a contact mask against the contacts' batch shape ``(..., m)``."""
    if mask is None:
        return None
    mask = jnp.asarray(mask)
    if mask.dtype != jnp.bool_:
        if not jnp.issubdtype(mask.dtype, jnp.integer):
            raise ValueError(f"mask must be boolean, got dtype {mask.dtype}")
        mask = mask != 0
    try:
        return jnp.broadcast_to(mask, shape)
    except ValueError as exc:
        raise ValueError(f"mask of shape {tuple(mask.shape)} does not broadcast to {shape}") from exc


def check_points(wrenches, name="wrenches", inner=1):
    """Validate a frame-free wrench array of shape (..., [m,] n, 6)."""
    arr = _as_float_array(wrenches, name)
    if arr.ndim < 1 + inner or arr.shape[-1] != 6:
        want = "(..., n, 6)" if inner == 1 else "(..., m, k, 6)"
        raise ValueError(f"{name} must have shape {want}, got {tuple(arr.shape)}")
    if arr.shape[-2] < 1 or (inner == 2 and arr.shape[-3] < 1):
        raise ValueError(f"{name} must hold at least one wrench per set")
    return arr


def check_numpy_wrenches(wrenches, name="wrenches", dim=None):
    """Host-side check for the CPU reference: finite float64 (n, d)."""
    try:
        arr = np.asarray(wrenches, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric (n, d) array") from exc
    if arr.ndim != 2:
        raise ValueError(f"{name} must have shape (n, d), got {arr.shape}")
    if dim is not None and arr.shape[1] != dim:
        raise ValueError(f"{name} must have {dim} columns, got {arr.shape[1]}")
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(f"{name} must be non-empty, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return np.ascontiguousarray(arr)


def contact_row_valid(points, normals, mask=None):
    """Per-grasp validity of contact values (traceable, one grasp).

    Args:
      points: (m, 3); normals: (m, 3); mask: optional (m,) bool.
    Returns:
      scalar bool: every used contact is finite with a non-zero normal.
    """
    finite = jnp.all(jnp.isfinite(points), axis=-1) & jnp.all(jnp.isfinite(normals), axis=-1)
    nn = jnp.sum(jnp.where(jnp.isfinite(normals), normals, 0.0) ** 2, axis=-1)
    tiny = jnp.finfo(normals.dtype).tiny
    ok = finite & (nn > tiny ** 0.5)
    if mask is not None:
        ok = ok | ~mask
        ok = ok & jnp.any(mask)
    return jnp.all(ok)


def contact_friction(friction, shape: tuple, dtype) -> jax.Array:
    """The model's friction as one coefficient per contact.

    Args:
      friction: a scalar or an array broadcasting to ``shape``.
      shape: the contacts' shape ``(..., m)``.
      dtype: the contacts' dtype.
    Returns:
      ``shape`` array of ``dtype``.
    Raises:
      ValueError: ``friction`` does not broadcast to ``shape``.
    """
    try:
        return jnp.broadcast_to(jnp.asarray(friction, dtype), shape)
    except ValueError as exc:
        raise ValueError(f"friction of shape {np.shape(friction)} does not broadcast "
                         f"to the contacts' shape {tuple(shape)}") from exc
