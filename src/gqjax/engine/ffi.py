"""The compiled backend: the per-grasp C++ solver behind ``jax.ffi``.

One solver (kernels/engine/solver.hpp), float64 inside whatever the input
dtype, is registered as XLA FFI handlers (``gqjax._engine_ext``); the CPU
handler spreads a batch over threads.  Every number that is not a shape (the
tolerances, the iteration limits, the buffer sizes) travels in two small
parameter arrays, so it is a runtime argument of the compiled program, never
a compile key.  The float32 bounds are rounded outward from float64.

Inside ``jit``/``vmap`` the call is an ordinary custom call (``vmap``
flattens the extra batch axes into the solver's batch); ``grad`` never
differentiates it (its inputs are stop-gradiented): the envelope-theorem
gradient is attached around it by the metrics.
"""

from __future__ import annotations

import ctypes
import os
import warnings
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults
from gqjax.engine import cuda_build
from gqjax.engine.types import Quality, ResolvedConfig, Solution, Status
from gqjax.wrench.support import ContactOracle, MinkowskiOracle, PointSetOracle, TaskSupport

try:  # built by scikit-build-core when jaxlib's FFI headers are present
    from gqjax import _engine_ext
except ImportError:  # pragma: no cover - depends on the build
    _engine_ext = None

_NORM_CODES = {"l1": 0, "linf": 1, "linf0": 2}
_TASK_CODES = {None: 0, "polytope": 1, "ellipsoid": 2}
_HANDLERS = ("contacts", "points", "minkowski")
_GPU_LAYOUTS = {"soa": 0, "contiguous": 1}
# Per-grasp diagnostics, in the order of kernels/engine/handler.hpp's
# write_result: buffer high-water marks, distance-phase major iterations,
# solves on settled points (0: the plain Wolfe iteration closed the gap or
# found the origin), and 1 where CONVERGED rests only on the direction floor
# (DIRECTION_ULPS_64) because settling the distance phase failed.
DIAGNOSTICS = ("peak_facets", "peak_horizon", "peak_visible", "distance_iterations",
               "refined_iterations", "direction_floor")
_registered: set = set()
_cuda_state: dict = {}


def _is_cuda(platform: str) -> bool:
    if platform == "cuda":
        return True
    if platform != "gpu":
        return False
    try:  # "gpu" is also ROCm's name; the handler is CUDA-only
        return "cuda" in jax.devices("gpu")[0].client.platform_version.lower()
    except Exception:  # noqa: BLE001 - no GPU client
        return False


def _cuda_library():
    """The loaded CUDA handler library, or None (the reason is kept and
    warned about once)."""
    if "lib" in _cuda_state:
        return _cuda_state["lib"]
    lib = None
    try:
        path = cuda_build.installed_library()
        if path is None:
            major, minor = jax.devices("gpu")[0].compute_capability.split(".")
            path = cuda_build.build(f"sm_{major}{minor}")
        lib = ctypes.cdll.LoadLibrary(str(path))
    except Exception as err:  # noqa: BLE001 - any failure means: use the JAX backend
        warnings.warn(f"gqjax: the CUDA engine handler is unavailable ({err}); "
                      "the pure-JAX engine runs on the GPU instead", RuntimeWarning,
                      stacklevel=3)
    _cuda_state["lib"] = lib
    return lib


def available(platform: Optional[str] = None) -> bool:
    """Whether the compiled solver exists for ``platform`` (default: JAX's).

    On a CUDA GPU this loads the handler library, building it once with the
    CUDA compiler of ``gqjax[cuda]`` when ``pip install`` did not
    (:mod:`gqjax.engine.cuda_build`).
    """
    if _engine_ext is None:
        return False
    platform = platform or jax.default_backend()
    if platform == "cpu":
        return True
    return _is_cuda(platform) and _cuda_library() is not None


def _register(platform: str) -> None:
    key = "cpu" if platform == "cpu" else "cuda"
    if key in _registered:
        return
    if key == "cpu":
        for name, capsule in _engine_ext.cpu_handlers.items():
            jax.ffi.register_ffi_target(f"gqjax_{name}", capsule, platform="cpu")
    else:
        lib = _cuda_library()
        for name in _HANDLERS:
            fn = getattr(lib, f"Gq{name.capitalize()}Cuda")
            jax.ffi.register_ffi_target(f"gqjax_{name}", jax.ffi.pycapsule(fn), platform="CUDA")
    _registered.add(key)


class Params(NamedTuple):
    """The call's runtime parameters (layout: kernels/engine/handler.hpp)."""

    floats: np.ndarray  # (12,) float32
    ints: np.ndarray    # (11,) int32


def params(rc: ResolvedConfig, *, norm: str = "l1", task_kind: Optional[str] = None,
           threads: Optional[int] = None) -> Params:
    """Parameter arrays for a resolved config (host numpy; pass them traced)."""
    f = np.array([rc.tol, defaults.Q_FLOOR, defaults.GAP_FLOOR_ULPS_64, defaults.ZERO_ULPS_64,
                  defaults.VISIBLE_ULPS_64, defaults.DUPLICATE_ULPS_64, defaults.FLAT_ULPS_IN,
                  defaults.BOUNDARY_ULPS_IN, defaults.GAP_FLOOR_ULPS_IN,
                  defaults.VISIBLE_ULPS_IN, defaults.DUPLICATE_ULPS_IN,
                  defaults.DIRECTION_ULPS_64], np.float32)
    if threads is None:
        threads = int(os.environ.get("GQJAX_THREADS", "0") or 0)
    facets, horizon, visible = buffer_sizes(rc)
    i = np.array([rc.max_iters, rc.distance_iters, facets, rc.vertices, horizon, visible,
                  _NORM_CODES[norm], _TASK_CODES[task_kind], threads,
                  scratch_budget_mib(), _GPU_LAYOUTS[defaults.FFI_GPU_LAYOUT]], np.int32)
    return Params(f, i)


def _on_gpu() -> bool:
    return jax.default_backend() != "cpu"


def buffer_sizes(rc: ResolvedConfig):
    """``(facets, horizon, visible)`` of the compiled solver for ``rc``: the
    config's when given explicitly (or grown by a CAPACITY retry), else the
    compiled defaults (lean ones on the GPU, gqjax.defaults)."""
    if rc.explicit:
        return rc.facets, rc.horizon, rc.visible
    if _on_gpu():
        return defaults.ffi_buffers(rc.max_iters, rc.facets, rc.horizon, rc.visible,
                                    per_iter=defaults.FFI_GPU_FACETS_PER_ITER,
                                    horizon_max=defaults.FFI_GPU_HORIZON_MAX)
    return defaults.ffi_buffers(rc.max_iters, rc.facets, rc.horizon, rc.visible)


def scratch_budget_mib() -> int:
    """The CUDA handler's workspace budget (MiB): FFI_GPU_SCRATCH_MIB, at most
    FFI_GPU_SCRATCH_FRACTION of the memory JAX reserved; 0 on the CPU."""
    if not _on_gpu():
        return 0
    mib = defaults.FFI_GPU_SCRATCH_MIB
    try:
        limit = jax.devices()[0].memory_stats().get("bytes_limit", 0)
    except Exception:  # noqa: BLE001 - backends without memory stats
        limit = 0
    if limit:
        mib = min(mib, int(limit * defaults.FFI_GPU_SCRATCH_FRACTION) >> 20)
    return max(int(mib), 64)


def _out_types(batch, dtype, label_shape, label_dtype):
    B = tuple(batch)
    return (
        jax.ShapeDtypeStruct(B, dtype),            # lower
        jax.ShapeDtypeStruct(B, dtype),            # upper
        jax.ShapeDtypeStruct(B + (6,), dtype),     # direction
        jax.ShapeDtypeStruct(B + (7,), dtype),     # weights
        jax.ShapeDtypeStruct(B, dtype),            # task scale
        jax.ShapeDtypeStruct(B, jnp.int32),        # status
        jax.ShapeDtypeStruct(B, jnp.int32),        # iterations
        jax.ShapeDtypeStruct(B + (len(DIAGNOSTICS),), jnp.int32),
        jax.ShapeDtypeStruct(B + label_shape, label_dtype),
    )


def solve_batched(oracles, fparams, iparams, task: Optional[TaskSupport] = None) -> Solution:
    """Signed quality of a batch of wrench spaces with the compiled solver.

    Args:
      oracles: a batched :class:`ContactOracle`, :class:`PointSetOracle` or
        :class:`MinkowskiOracle` (leading axis B; inputs stop-gradiented).
      fparams, iparams: the arrays of :func:`params` (traced or concrete).
      task: optional task set K shared by the batch.
    Returns:
      A batched :class:`gqjax.engine.Solution`.
    """
    _register("cpu")
    if jax.default_backend() != "cpu" and available():
        _register(jax.default_backend())
    dtype = oracles.dtype
    if task is None:
        tdata = jnp.zeros((0, 6), dtype)
    else:
        tdata = jnp.asarray(task.data, dtype)
    if isinstance(oracles, ContactOracle):
        B, m = oracles.basis.shape[:2]
        rim = (jnp.zeros((0, 4), dtype) if oracles.rim is None
               else jnp.asarray(oracles.rim[0] if oracles.rim.ndim == 3 else oracles.rim, dtype))
        call = jax.ffi.ffi_call("gqjax_contacts", _out_types((B,), dtype, (7, m, 4), dtype),
                                vmap_method="broadcast_all")
        outs = call(oracles.basis, rim, oracles.mask, tdata, fparams, iparams)
    elif isinstance(oracles, PointSetOracle):
        B = oracles.points.shape[0]
        call = jax.ffi.ffi_call("gqjax_points", _out_types((B,), dtype, (7,), jnp.int32),
                                vmap_method="broadcast_all")
        outs = call(oracles.points, oracles.mask, tdata, fparams, iparams)
    elif isinstance(oracles, MinkowskiOracle):
        B, m = oracles.sets.shape[:2]
        call = jax.ffi.ffi_call("gqjax_minkowski", _out_types((B,), dtype, (7, m), jnp.int32),
                                vmap_method="broadcast_all")
        outs = call(oracles.sets, oracles.mask, tdata, fparams, iparams)
    else:
        raise TypeError(f"the compiled engine has no oracle {type(oracles).__name__}")
    lower, upper, direction, weights, task_scale, status, iterations, diag, labels = outs
    boundary = (status & int(Status.BOUNDARY)) != 0
    q = Quality(value=lower, lower=lower, upper=upper, force_closure=(lower > 0) & ~boundary,
                iterations=iterations, status=status, direction=direction)
    diagnostics = {k: diag[..., i] for i, k in enumerate(DIAGNOSTICS)}
    return Solution(q, labels, weights, task_scale, diagnostics)
