"""Batch driver: split huge batches into device-sized chunks.

Library entry points hand a jitted, vmapped per-grasp function to
:func:`run_chunked`.  Under a trace (inside the user's ``jit``/``grad``/
``vmap``) the function is applied directly; on concrete arrays the batch is
cut into equal chunks (the last one padded with copies of a real row, so one
compiled program serves every chunk), and a progress callback is told after
each chunk.
"""

from __future__ import annotations

import math
from typing import Callable, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults

# The chunking limits and their reasons live in gqjax.defaults ("Driver").
CPU_BUDGET_BYTES = defaults.DRIVER_CPU_BUDGET_BYTES
DEVICE_FRACTION = defaults.DRIVER_DEVICE_FRACTION
MIN_CHUNK = defaults.DRIVER_MIN_CHUNK
MAX_CHUNK = defaults.DRIVER_MAX_CHUNK
MIN_BUCKET = defaults.DRIVER_MIN_BUCKET


def is_traced(*arrays) -> bool:
    leaves = jax.tree_util.tree_leaves(arrays)
    return any(isinstance(a, jax.core.Tracer) for a in leaves)


def device_budget_bytes() -> int:
    """Bytes one chunk may occupy on the default device."""
    # CPU reports None; a plugin without the query raises NotImplementedError
    # (or XLA's RuntimeError subclass). Anything else is a real fault and
    # propagates.
    try:
        stats = jax.devices()[0].memory_stats()
    except (NotImplementedError, RuntimeError):
        stats = None
    if stats and stats.get("bytes_limit"):
        return int(stats["bytes_limit"] * DEVICE_FRACTION)
    return CPU_BUDGET_BYTES


def default_chunk(bytes_per_grasp: int, reserved_bytes: int = 0) -> int:
    """Largest power-of-two chunk per device whose working set fits the
    budget less ``reserved_bytes`` (a solver's fixed workspace), times the
    number of devices the batch is spread over (:mod:`gqjax.engine.sharding`)."""
    from gqjax.engine import sharding

    total = device_budget_bytes()
    budget = max(total - int(reserved_bytes), total // 4)
    n = max(1, budget // max(int(bytes_per_grasp), 1))
    n = 1 << int(math.floor(math.log2(n)))
    return int(min(max(n, MIN_CHUNK), MAX_CHUNK)) * len(sharding.devices())


def bucket(n: int) -> int:
    """Padded batch size for ``n`` rows."""
    if n <= 1:
        return 1
    return max(MIN_BUCKET, 1 << int(math.ceil(math.log2(n))))


def _pad_rows(part, size):
    n = jax.tree_util.tree_leaves(part)[0].shape[0]
    if n == size:
        return part
    return jax.tree_util.tree_map(
        lambda p: jnp.concatenate([p, jnp.repeat(p[:1], size - n, axis=0)], axis=0), part)


def run_chunked(fn: Callable, args: Sequence, batch: int, *, chunk_size: Optional[int],
                bytes_per_grasp: int, progress: Optional[Callable[[int, int], None]] = None,
                reserved_bytes: int = 0):
    """Apply ``fn`` (vmapped over axis 0 of every arg) chunk by chunk.

    Args:
      fn: jitted function of ``args``, each with leading dimension ``batch``;
        returns a pytree of arrays with that leading dimension.
      args: the batched inputs.
      batch: leading dimension.
      chunk_size: grasps per chunk; None derives it from device memory.
      bytes_per_grasp: working-set estimate used for the default.
      progress: optional ``progress(done, total)`` called after every chunk.
      reserved_bytes: device memory the solver takes whatever the chunk
        (left out of the default chunk's budget).
    Returns:
      ``fn``'s output for the whole batch.
    """
    if is_traced(args) or batch == 0:
        return fn(*args)
    chunk = chunk_size or default_chunk(bytes_per_grasp, reserved_bytes)
    if chunk < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    if batch <= chunk:
        size = min(bucket(batch), chunk)
        out = fn(*_pad_rows(list(args), size))
        out = jax.tree_util.tree_map(lambda x: x[:batch], out)
        if progress is not None:  # on completion, not on dispatch
            jax.block_until_ready(out)
            progress(batch, batch)
        return out
    outs = []
    for start in range(0, batch, chunk):
        stop = min(start + chunk, batch)
        part = _pad_rows(jax.tree_util.tree_map(lambda a: a[start:stop], list(args)), chunk)
        out = fn(*part)
        out = jax.tree_util.tree_map(lambda x: x[: stop - start], out)
        outs.append(out)
        if progress is not None:
            jax.block_until_ready(out)
            progress(stop, batch)
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs, axis=0), *outs)


def solve_with_retry(make_fn: Callable, cfg, resolve: Callable, args: Sequence, batch: int, *,
                     chunk_size, bytes_per_grasp: Callable, progress=None, retries: int,
                     growth: int, capacity_flag: int, reserved_bytes: int = 0):
    """Run a solver, then re-run rows that overflowed their buffers.

    Args:
      make_fn: ``rc -> fn(*args)`` batched solver for a resolved config.
      cfg: the user's :class:`gqjax.Config`.
      resolve: ``cfg -> rc``.
      args, batch, chunk_size, progress, reserved_bytes: as :func:`run_chunked`.
      bytes_per_grasp: ``rc -> bytes`` working-set estimate.
      retries, growth: how often, and by what factor, to grow the buffers.
      capacity_flag: the Status bit that marks an overflow.
    Returns:
      The solver output (a Quality) with retried rows replaced.
    """
    rc = resolve(cfg)
    out = run_chunked(make_fn(rc), args, batch, chunk_size=chunk_size,
                      bytes_per_grasp=bytes_per_grasp(rc), progress=progress,
                      reserved_bytes=reserved_bytes)
    if is_traced(args) or batch == 0:
        return out
    for _ in range(retries):
        rows = np.flatnonzero(np.asarray(out.status) & capacity_flag)
        if rows.size == 0:
            break
        cfg = cfg.grown(rc, growth)
        rc = resolve(cfg)
        idx = jnp.asarray(rows)
        sub = run_chunked(make_fn(rc), jax.tree_util.tree_map(lambda a: a[idx], list(args)),
                          int(rows.size),
                          chunk_size=None, bytes_per_grasp=bytes_per_grasp(rc),
                          reserved_bytes=reserved_bytes)
        out = jax.tree_util.tree_map(lambda o, r: o.at[idx].set(r), out, sub)
    return out


def state_bytes(rc, label_bytes: int) -> int:
    """Rough per-grasp working set of the solver for a resolved config."""
    item = np.dtype(rc.dtype).itemsize
    facet = rc.facets * (6 * 4 * 3 + 6 * item + 2 * item + 4 + 1)
    verts = rc.vertices * (6 * item + label_bytes)
    horizon = rc.horizon * (6 * 6 * item + 6 * 4 * 3 + 5 * 4 * 3)
    return 4 * (facet + verts + horizon) + 4096
