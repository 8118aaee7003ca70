"""The engine: signed wrench-space quality of a batch of support oracles.

One front door, :func:`solve`, used by every metric, the planners, the
object wrench space and the common-grasp search.  Two backends compute the
same thing:

* ``"ffi"``: the per-grasp C++ solver (kernels/engine/) behind ``jax.ffi``,
  float64 inside, threads on the CPU (:mod:`gqjax.engine.ffi`);
* ``"jax"``: the pure-JAX engine (:mod:`gqjax.engine.jax_backend`), portable
  to any XLA device (TPU, or a build without the extension).

``backend="auto"`` (the default) takes the compiled solver where it exists
for the platform and the input fits it (at most 16 contacts or 64
Minkowski summands), else the JAX engine.

Besides :func:`solve`, the front door holds what a metric needs to call it:
the engine's public types (:class:`Status`, :class:`Quality`,
:class:`Config`, :class:`Solution`), :func:`call_args` (backend and runtime
parameters of one solver program), the memory a solve needs
(:func:`working_set_bytes`, :func:`reserved_bytes`) and the chunking driver
(:func:`run_chunked`, :func:`solve_with_retry`).  Nothing outside
``gqjax/engine/`` imports the engine's other modules.
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp

from gqjax import defaults
from gqjax.engine import driver, ffi, jax_backend, sharding
from gqjax.engine.driver import is_traced, run_chunked, solve_with_retry
from gqjax.engine.sharding import set_devices
from gqjax.engine.types import (Config, Quality, ResolvedConfig, Solution, Status,
                                invalid_quality)
from gqjax.wrench.support import ContactOracle, MinkowskiOracle, TaskSupport

BACKENDS = ("auto", "ffi", "jax")

__all__ = ["BACKENDS", "Config", "Quality", "ResolvedConfig", "Solution", "Status",
           "backend_for", "call_args", "invalid_quality", "is_traced", "reserved_bytes",
           "ffi_target_names", "register_ffi_targets", "run_chunked", "set_devices", "solve",
           "solve_with_retry", "working_set_bytes"]


def backend_for(backend: str, *, contacts: int = 0, summands: int = 0,
                platform: Optional[str] = None) -> str:
    """The backend that runs: ``"ffi"`` or ``"jax"``.

    Args:
      backend: ``"auto"``, ``"ffi"`` or ``"jax"``.
      contacts: contacts per grasp (contact oracles), 0 otherwise.
      summands: Minkowski summands per grasp, 0 otherwise.
      platform: the JAX platform (default: ``jax.default_backend()``).
    Raises:
      ValueError: an unknown name, or ``"ffi"`` where it cannot run.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "jax":
        return "jax"
    fits = contacts <= defaults.FFI_MAX_CONTACTS and summands <= defaults.FFI_MAX_SUMMANDS
    have = ffi.available(platform)
    if backend == "ffi":
        if not have:
            raise ValueError(
                "backend='ffi': the compiled engine is not built for platform "
                f"{platform or jax.default_backend()!r} (gqjax._engine_ext); use backend='jax'")
        if not fits:
            raise ValueError(
                f"backend='ffi' holds at most {defaults.FFI_MAX_CONTACTS} contacts and "
                f"{defaults.FFI_MAX_SUMMANDS} Minkowski summands; use backend='jax'")
        return "ffi"
    return "ffi" if have and fits else "jax"


def oracle_backend(backend: str, oracles) -> str:
    """:func:`backend_for` of a (batched) oracle."""
    if isinstance(oracles, ContactOracle):
        return backend_for(backend, contacts=oracles.basis.shape[-3])
    if isinstance(oracles, MinkowskiOracle):
        return backend_for(backend, summands=oracles.sets.shape[-3])
    return backend_for(backend)


def solve(oracles, rc: Optional[ResolvedConfig], task: Optional[TaskSupport] = None, *,
          backend: str = "auto", params: Optional[tuple] = None) -> Solution:
    """Signed quality of a batch of wrench spaces: the engine's front door.

    Args:
      oracles: support oracles (:mod:`gqjax.wrench.support`) with a leading batch
        axis, inputs already stop-gradiented by the caller.
      rc: the resolved configuration; static for the JAX backend, and the
        source of ``params`` when they are not given.
      task: optional task set K shared by the batch; the quality is then
        ``max{r : r K in W}`` (seed 000 Eq. 7; undefined, and reported as
        the negative distance bound, without force closure).
      backend: ``"auto"``, ``"ffi"`` or ``"jax"`` (see :func:`backend_for`).
      params: ``(fparams, iparams)`` of :func:`gqjax.engine.ffi.params`,
        passed as traced arrays so that tolerances and limits are runtime
        arguments of the compiled program (compiled backend only).
    Returns:
      A batched :class:`Solution`.
    """
    be = oracle_backend(backend, oracles)
    if be == "jax":
        if rc is None:
            raise ValueError("the JAX backend needs a static ResolvedConfig")
        return jax_backend.solve_batched(oracles, rc, task=task)
    if params is None:
        norm = oracles.norm if isinstance(oracles, ContactOracle) else "l1"
        p = ffi.params(rc, norm=norm, task_kind=None if task is None else task.kind)
        params = (p.floats, p.ints)
    fparams, iparams = params
    return sharding.shard_batch(lambda o: ffi.solve_batched(o, fparams, iparams, task), oracles)


def call_args(rc: ResolvedConfig, *, contacts: int = 0, summands: int = 0, norm: str = "l1",
              task_kind: Optional[str] = None):
    """``(backend, static_rc, params)`` for one solver program.

    The compiled backend gets the config as traced parameter arrays (no
    compile key); the JAX backend keeps ``rc`` static and ignores ``params``.

    Args:
      rc: the resolved configuration.
      contacts, summands, norm, task_kind: what the program solves (see
        :func:`backend_for` and :func:`gqjax.engine.ffi.params`).
    """
    be = backend_for(rc.backend, contacts=contacts, summands=summands)
    p = ffi.params(rc, norm=norm, task_kind=task_kind)
    params = (jnp.asarray(p.floats), jnp.asarray(p.ints))
    return be, (None if be == "ffi" else rc), params


def working_set_bytes(rc: ResolvedConfig, backend: str, label_bytes: int) -> int:
    """Per-grasp device working set of a solve (for the chunk size).

    Args:
      rc: the resolved configuration.
      backend: ``"ffi"`` or ``"jax"`` (:func:`backend_for`).
      label_bytes: bytes of one support point's label.
    """
    if backend == "ffi":
        # Inputs and outputs only: the compiled solver's hulls live in
        # per-thread workspaces (CPU) or in a persistent grid's fixed
        # workspace (CUDA, :func:`reserved_bytes`), not per grasp.
        return 7 * label_bytes + 512
    return driver.state_bytes(rc, label_bytes)


def reserved_bytes(backend: str) -> int:
    """Device memory a solve takes whatever its chunk: the CUDA handler's
    workspace budget (:func:`gqjax.engine.ffi.scratch_budget_mib`)."""
    return ffi.scratch_budget_mib() << 20 if backend == "ffi" else 0


def ffi_target_names() -> tuple:
    """Names of the compiled solver's XLA custom-call targets."""
    return tuple(f"gqjax_{h}" for h in ffi._HANDLERS)


def register_ffi_targets() -> None:
    """Register the compiled solver's targets for the CPU and, where the CUDA
    handler exists, the default GPU backend: what tracing a compiled-backend
    solve does.  A program loaded without that trace (``jax.export``) needs
    them registered first.  A no-op without the extension."""
    if ffi._engine_ext is None:
        return
    ffi._register("cpu")
    if jax.default_backend() != "cpu" and ffi.available():
        ffi._register(jax.default_backend())
