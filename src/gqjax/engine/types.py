"""The engine's types: the Quality result, its Status flags, the solver Config.

Both backends (:mod:`gqjax.engine.jax_backend`, :mod:`gqjax.engine.ffi`)
return a :class:`Solution`: the certified value (``value == lower``), both
bounds, a :class:`Status`, the iteration count, the weakest wrench
direction, and the support set (labels and weights) that gradients use.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults
from gqjax.engine.hull_growth import HullSizes


class Status(enum.IntFlag):
    """Per-grasp outcome flags (combine with ``|``; test with ``&``).

    CONVERGED: ``upper - lower <= max(tol * max(|Q|, Q_FLOOR S), floor)``,
      the floor being the rounding level of the arithmetic
      (:func:`gqjax.defaults.gap_floor`); for polytopes: the exact value.
      (The compiled engine's one exception: a non-force-closure row whose
      distance phase could not be settled may converge on the wider
      direction floor, ``defaults.DIRECTION_ULPS_64``; its
      ``diagnostics["direction_floor"]`` is 1.)
    NOT_FORCE_CLOSURE: certified not force closure: ``upper <= 0``, or
      converged with ``lower <= 0`` outside the BOUNDARY band (W flat too).
      A row whose open bounds straddle zero gets neither this flag nor
      force closure.
    DEGENERATE: W is flat (lower-dimensional), or a phase stalled with its
      gap still open above the floor; the bounds returned are still valid.
    MAX_ITERATIONS: the iteration limit stopped the solver before convergence.
    CAPACITY: a facet/vertex/horizon buffer overflowed; bounds still valid.
    INVALID_INPUT: NaN/inf, zero normal, non-positive friction or no contact;
      ``value = lower = -inf``, ``upper = +inf``.
    BOUNDARY: converged with ``|Q|`` within the rounding band
      (:func:`gqjax.defaults.boundary_band`): the origin is on W's boundary
      to the precision of the input; neither force closure nor
      NOT_FORCE_CLOSURE is claimed.
    """

    CONVERGED = 1 << 0
    NOT_FORCE_CLOSURE = 1 << 1
    DEGENERATE = 1 << 2
    MAX_ITERATIONS = 1 << 3
    CAPACITY = 1 << 4
    INVALID_INPUT = 1 << 5
    BOUNDARY = 1 << 6

    def __str__(self) -> str:
        if self.value == 0:
            return "NONE"
        return "|".join(f.name for f in type(self) if f.value & self.value)


class Quality(NamedTuple):
    """Grasp quality of a batch (every field has the batch shape, ``direction``
    adds a trailing 6).

    Attributes:
      value: the certified signed quality (equals ``lower``): ``Q > 0`` is the
        radius of the largest origin-centred ball in W (force closure),
        ``Q < 0`` is minus the distance from the origin to W.
      lower, upper: bounds on the exact Q of the model (equal, to rounding,
        for linearized cones and point sets).
      force_closure: ``value > 0``, i.e. certified force closure.
      iterations: distance-phase plus hull-growth iterations.
      status: int32 :class:`Status` flags.
      direction: (..., 6) unit weakest wrench direction: the normal of the
        final nearest facet (force closure) or the direction W cannot reach
        at all (not force closure).
    """

    value: jax.Array
    lower: jax.Array
    upper: jax.Array
    force_closure: jax.Array
    iterations: jax.Array
    status: jax.Array
    direction: jax.Array


@dataclasses.dataclass(frozen=True)
class Config:
    """Solver settings; every unset field gets a dtype-aware default.

    Attributes:
      tol: relative stopping tolerance, ``upper - lower <= tol * max(|Q|,
        1e-3 S)``.  Default: exact for polytopes (rounding level), and
        :func:`gqjax.defaults.smooth_rtol` for exact cones.
      max_iters: hull-growth insertion limit (default: the number of
        generators for polytopes, capped at 240; 160 for exact cones).
      distance_iters: distance-phase limit (default 64).
      capacity: facet-buffer size (default derived from ``max_iters``).
      horizon: most new facets per insertion (default: a quarter of
        ``capacity``, capped at 512).
      visible: most facets one insertion may delete (default: ``horizon``).
      lanes: parallel hull-growth lanes per chunk (default
        :func:`gqjax.defaults.lane_count` of the chunk size and the
        default backend).
      retries: on concrete inputs, how often rows that overflowed a buffer
        (``CAPACITY``) are re-solved with ``defaults.CAPACITY_GROWTH`` times
        larger buffers, each time in another compiled program (default
        ``defaults.CAPACITY_RETRIES``).  0 keeps such rows as they are:
        certified bounds, ``CAPACITY`` set.  Calls traced inside a
        ``jit``/``grad``/``vmap`` never re-solve.  Not part of the compiled
        program.
      backend: ``"auto"`` (default: the compiled solver where it is built
        and the input fits it, else JAX), ``"ffi"`` or ``"jax"``
        (:func:`gqjax.engine.backend_for`).  With the compiled solver,
        ``tol``, the limits and the buffer sizes are runtime arguments:
        changing them compiles nothing.
    """

    tol: Optional[float] = None
    max_iters: Optional[int] = None
    distance_iters: Optional[int] = None
    capacity: Optional[int] = None
    horizon: Optional[int] = None
    visible: Optional[int] = None
    lanes: Optional[int] = None
    retries: Optional[int] = None
    backend: str = "auto"

    def __post_init__(self):
        if self.backend not in ("auto", "ffi", "jax"):
            raise ValueError(f"backend must be 'auto', 'ffi' or 'jax', got {self.backend!r}")
        if self.tol is not None and not (np.isfinite(self.tol) and self.tol >= 0):
            raise ValueError(f"tol must be a finite number >= 0, got {self.tol!r}")
        for name in ("max_iters", "distance_iters", "capacity", "horizon", "visible", "lanes"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, (int, np.integer)) or v < 1):
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if self.retries is not None and (not isinstance(self.retries, (int, np.integer))
                                         or self.retries < 0):
            raise ValueError(f"retries must be an int >= 0, got {self.retries!r}")
        if self.max_iters is not None and self.max_iters > defaults.VERTEX_MAX - 8:
            raise ValueError(f"max_iters must be <= {defaults.VERTEX_MAX - 8} "
                             "(vertex indices are packed into 8 bits)")

    @property
    def capacity_retries(self) -> int:
        """``retries``, or its default."""
        return defaults.CAPACITY_RETRIES if self.retries is None else int(self.retries)

    def grown(self, rc: "ResolvedConfig", factor: int) -> "Config":
        """A copy with ``factor`` times the buffers of ``rc`` (CAPACITY retry).

        A retry never uses less than the buffers derived from ``max_iters``:
        a user's small capacity should cost a retry, not a result.
        """
        base = rc.facets if rc.explicit else max(
            rc.facets, defaults.ffi_buffers(rc.max_iters, rc.facets, rc.horizon, rc.visible)[0])
        facets = max(base * factor, defaults.facet_capacity(rc.max_iters))
        horizon = min(max(rc.horizon * factor, defaults.horizon_capacity(facets)), facets)
        return dataclasses.replace(
            self, capacity=facets, horizon=horizon,
            visible=min(max(rc.visible * factor, horizon), facets))

    def resolve(self, dtype, *, exact: bool, generators: int) -> "ResolvedConfig":
        """Fill defaults for a dtype and a wrench-set kind (static numbers)."""
        tol = self.tol
        if tol is None:
            tol = defaults.smooth_rtol(dtype) if exact else 0.0
        max_iters = self.max_iters
        if max_iters is None:
            max_iters = defaults.MAX_ITERS_SMOOTH if exact else min(
                max(int(generators), 8), defaults.VERTEX_MAX - 16)
        dist_iters = self.distance_iters or defaults.MAX_DISTANCE_ITERS
        facets = self.capacity or defaults.facet_capacity(max_iters)
        horizon = min(self.horizon or defaults.horizon_capacity(facets), facets)
        visible = min(self.visible or horizon, facets)
        return ResolvedConfig(float(tol), int(max_iters), int(dist_iters), int(facets),
                              int(defaults.vertex_capacity(max_iters)), int(horizon),
                              int(visible), np.dtype(dtype).name, self.lanes, self.backend,
                              self.capacity is not None)


class ResolvedConfig(NamedTuple):
    tol: float
    max_iters: int
    distance_iters: int
    facets: int
    vertices: int
    horizon: int
    visible: int
    dtype: str
    lanes: Optional[int] = None
    backend: str = "auto"
    # True when Config.capacity was given (or grown by a retry): the compiled
    # backend then uses the buffers as they are instead of its own defaults.
    explicit: bool = False

    def sizes(self) -> HullSizes:
        return HullSizes(self.max_iters, self.facets, self.vertices, self.horizon, self.visible)


class Solution(NamedTuple):
    """Solver output: the Quality fields plus the support set for gradients.

    Attributes:
      quality: :class:`Quality` (no gradient attached yet).
      labels: pytree with leading axes (..., 7): labels of the points spanning
        the optimum (nearest facet's vertices, or the distance corral).
      weights: (..., 7) their convex weights.
      task_scale: h_K at the optimal direction (1 for Ferrari-Canny).
      diagnostics: dict of per-row solver counters: buffer high-water marks
        (peak facets/horizon/visible), distance-phase iterations; the
        compiled backend adds ``refined_iterations`` and ``direction_floor``
        (:data:`gqjax.engine.ffi.DIAGNOSTICS`).
    """

    quality: Quality
    labels: Any
    weights: jax.Array
    task_scale: jax.Array
    diagnostics: Any


def invalid_quality(q: Quality, invalid) -> Quality:
    """Overwrite a row's outputs with the INVALID_INPUT sentinel."""
    ninf = jnp.asarray(-jnp.inf, q.value.dtype)
    return Quality(
        value=jnp.where(invalid, ninf, q.value),
        lower=jnp.where(invalid, ninf, q.lower),
        upper=jnp.where(invalid, -ninf, q.upper),
        force_closure=jnp.where(invalid, False, q.force_closure),
        iterations=jnp.where(invalid, 0, q.iterations),
        status=jnp.where(invalid, int(Status.INVALID_INPUT) | int(Status.NOT_FORCE_CLOSURE),
                         q.status).astype(jnp.int32),
        direction=jnp.where(invalid, 0.0, q.direction),
    )
