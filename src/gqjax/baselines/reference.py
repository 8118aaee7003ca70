"""Exact CPU reference for grasp quality on finite wrench sets (seed 000).

The ground truth the JAX engine is tested against: a C++17 partial QuickHull
(``kernels/``, built into :mod:`gqjax._reference_ext` with nanobind) after
Liu & Carpin 2016, "Partial convex hull algorithms for efficient grasp quality
evaluation".  This module is the only importer of the extension; it validates
arrays (clear ``ValueError`` for misuse) and wraps the results.

Functions (wrenches are 6-D, but every function accepts any ``(n, d)`` with
``1 <= d <= MAX_DIM``; the hull code is dimension-generic):

* :func:`pqh_gws` -- PQHGWS (Algorithm 1): signed Ferrari-Canny quality of
  ``W = conv(wrenches)``.  ``Q > 0``: radius of the largest origin-centred
  ball in W (Eqs. 3, 5), found by growing the hull only until the nearest
  facet is certain.  ``Q < 0``: minus the EXACT distance from the origin to W
  (Wolfe's min-norm point; the paper's facet offset can overestimate Q when
  the nearest point is on a lower-dimensional face).  ``Q = 0``: origin on the
  boundary (within tolerance) or W flat around the origin.
* :func:`quickhull_gws` -- the same value from the complete QuickHull.
* :func:`pqh_ows` -- PQHOWS (Algorithm 2): ``Q_OWS = max{r : r conv(OWS) in
  W}`` (Eq. 7); :func:`brute_force_ows` -- Eqs. 8-9 over the complete hull.
* :func:`qhull_quality` -- the scipy Qhull baseline
  (:mod:`gqjax.baselines.qhull`).
* :func:`minkowski_points` -- explicit Minkowski sums for the L-inf model.

Tolerance: distances within ``DIST_TOL_ULPS_PER_DIM * d * eps * S`` (S = the
largest input norm, about 8.5e-14 S in 6-D) count as zero; see
``kernels/pqh.hpp`` for the rationale.  Each result reports ``scale`` and
``tolerance``.  Host code only: do not call from jitted functions.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gqjax import _reference_ext as _ext
from gqjax.baselines.qhull import (MinNormPoint, QhullResult, check_point_array,
                                  qhull_quality)
from gqjax import defaults
from gqjax.baselines.continuous_boundary import continuous_boundary_q  # seed 002 baseline (numpy/scipy)
from gqjax.engine import Status

__all__ = [
    "continuous_boundary_q",
    "DIST_TOL_ULPS_PER_DIM",
    "MAX_DIM",
    "MINKOWSKI_MAX_POINTS",
    "HullFacets",
    "MinNormPoint",
    "QhullResult",
    "ReferenceResult",
    "brute_force_ows",
    "distance_tolerance",
    "hull_facets",
    "min_norm_point",
    "minkowski_points",
    "pqh_gws",
    "pqh_ows",
    "qhull_quality",
    "quickhull_gws",
]

MAX_DIM: int = int(_ext.MAX_DIM)
DIST_TOL_ULPS_PER_DIM: float = float(_ext.DIST_TOL_ULPS_PER_DIM)

# Largest explicit Minkowski sum minkowski_points builds: k**m points.  2**18
# points of 6 float64 are 12.6 MB, and their complete 6-D hull is already far
# beyond what a reference test should wait for.
MINKOWSKI_MAX_POINTS: int = defaults.MINKOWSKI_MAX_POINTS


@dataclasses.dataclass(frozen=True)
class ReferenceResult:
    """Result of the C++ reference.

    Attributes:
      value: signed Q (GWS) or Q_OWS; see the function docstrings.
      force_closure: origin strictly inside W.
      status: :class:`gqjax.Status` flags: CONVERGED, NOT_FORCE_CLOSURE,
        DEGENERATE (flat input, or a numerically dropped point); CAPACITY if
        the facet cap was hit (value then a bound, CONVERGED unset).
      points_processed: points added to the hull, initial simplex included
        (seed 000 Fig. 6, "processed points").
      hyperplanes: facets created (Fig. 6, "generated hyperplanes").
      iterations: hull expansions after the initial simplex.
      direction: (d,) weakest unit direction: the final nearest facet's normal
        (Q >= 0; for OWS the limiting facet's), or ``-x/|x|`` for the
        minimum-norm point x (Q < 0).
      facets: live facets when the algorithm stopped.
      distance_iterations: Wolfe iterations (0 when not needed).
      rank: affine dimension of the wrenches (at the tolerance).
      repairs: insertions that needed a looser visibility pass (rounding).
      skipped: points dropped because no consistent insertion existed.
      hidden: facets treated as coplanar with an inserted point (rounding).
      scale: S, the largest wrench norm.
      tolerance: the absolute zero/distance tolerance.
      seconds: C++ wall time of the computation.
    """

    value: float
    force_closure: bool
    status: Status
    points_processed: int
    hyperplanes: int
    iterations: int
    direction: np.ndarray
    facets: int
    distance_iterations: int
    rank: int
    repairs: int
    skipped: int
    hidden: int
    scale: float
    tolerance: float
    seconds: float


@dataclasses.dataclass(frozen=True)
class HullFacets:
    """The complete hull: (F, d) unit normals, (F,) offsets (``n.x <= b``
    inside), (F, d) vertex indices, and the :class:`ReferenceResult`."""

    normals: np.ndarray
    offsets: np.ndarray
    vertices: np.ndarray
    result: ReferenceResult


def _readonly(a, dtype=np.float64, shape=None) -> np.ndarray:
    arr = np.asarray(a, dtype=dtype)
    if shape is not None:
        arr = arr.reshape(shape)
    arr.flags.writeable = False
    return arr


def _wrap(r) -> ReferenceResult:
    return ReferenceResult(
        value=float(r.value), force_closure=bool(r.force_closure), status=Status(int(r.status)),
        points_processed=int(r.points_processed), hyperplanes=int(r.hyperplanes),
        iterations=int(r.iterations), direction=_readonly(r.direction), facets=int(r.facets),
        distance_iterations=int(r.distance_iterations), rank=int(r.rank),
        repairs=int(r.repairs), skipped=int(r.skipped), hidden=int(r.hidden), scale=float(r.scale),
        tolerance=float(r.tolerance), seconds=float(r.seconds))


def _points(x, name="wrenches") -> np.ndarray:
    return check_point_array(x, name, max_dim=MAX_DIM)


def _ows(wrenches, ows_vertices):
    P = _points(wrenches)
    V = _points(ows_vertices, "ows_vertices")
    if V.shape[1] != P.shape[1]:
        raise ValueError(f"ows_vertices have {V.shape[1]} columns but wrenches have "
                         f"{P.shape[1]}")
    return P, V


def pqh_gws(wrenches) -> ReferenceResult:
    """PQHGWS (seed 000 Algorithm 1): signed Ferrari-Canny quality, partial hull.

    Args:
      wrenches: (n, 6) float64 wrenches (any (n, d), 1 <= d <= MAX_DIM).
    Returns:
      :class:`ReferenceResult` with ``value`` = Q: the least facet offset of
      conv(wrenches) when the origin is strictly inside (force closure), else
      ``-dist(0, conv(wrenches))`` (0 on the boundary; 0 with DEGENERATE for a
      flat set containing the origin).
    Raises:
      ValueError: bad shape/dtype, NaN or inf.
    """
    return _wrap(_ext.gws_quality(_points(wrenches), True))


def quickhull_gws(wrenches) -> ReferenceResult:
    """The same quality as :func:`pqh_gws` from the complete QuickHull.

    Args and Returns: as :func:`pqh_gws` (the statistics describe the full
    hull, the baseline of seed 000 Fig. 6).
    """
    return _wrap(_ext.gws_quality(_points(wrenches), False))


def pqh_ows(wrenches, ows_vertices) -> ReferenceResult:
    """PQHOWS (seed 000 Algorithm 2): ``Q_OWS = max{r : r conv(OWS) in W}``.

    Args:
      wrenches: (n, 6) wrenches whose hull is the GWS W.
      ows_vertices: (v, 6) vertices of CH(OWS) (any finite set spanning it).
    Returns:
      :class:`ReferenceResult`.  When the origin is strictly inside W,
      ``value = Q_OWS`` (Eq. 7; ``inf`` if every OWS point is 0) and
      ``force_closure`` is True.  Otherwise the metric is undefined:
      ``force_closure`` is False, NOT_FORCE_CLOSURE is set and ``value`` is
      the signed GWS quality (``-dist`` or 0), as the JAX engine reports task
      metrics.
    Raises:
      ValueError: bad arrays or mismatched dimensions.
    """
    P, V = _ows(wrenches, ows_vertices)
    return _wrap(_ext.ows_quality(P, V, False))


def brute_force_ows(wrenches, ows_vertices) -> ReferenceResult:
    """Eqs. 8-9 of seed 000 on the complete hull: ``min_j o_j / max_i v_i.n_j``
    over facets j with ``max_i v_i.n_j > 0``.  Same contract as :func:`pqh_ows`."""
    P, V = _ows(wrenches, ows_vertices)
    return _wrap(_ext.ows_quality(P, V, True))


def hull_facets(wrenches) -> HullFacets:
    """The complete hull's facets from the C++ QuickHull (d >= 2).

    Degenerate (flat) input yields zero facets and a DEGENERATE result.
    """
    P = _points(wrenches)
    if P.shape[1] < 2:
        raise ValueError("hull_facets needs d >= 2")
    h = _ext.full_hull(P)
    d = P.shape[1]
    return HullFacets(normals=_readonly(h.normals, shape=(-1, d)),
                      offsets=_readonly(h.offsets),
                      vertices=_readonly(h.vertices, dtype=np.int64, shape=(-1, d)),
                      result=_wrap(h.result))


def min_norm_point(points) -> MinNormPoint:
    """The C++ Wolfe minimum-norm point of conv(points) (reference tolerances)."""
    P = _points(points, "points")
    m = _ext.min_norm_point(P)
    return MinNormPoint(x=_readonly(m.x), distance=float(m.norm), lower=float(m.lower),
                        iterations=int(m.iterations), inside=bool(m.inside),
                        converged=bool(m.converged),
                        corral=_readonly(m.corral, dtype=np.int64),
                        weights=_readonly(m.weights))


def distance_tolerance(points) -> float:
    """The absolute tolerance the reference uses for ``points``."""
    return float(_ext.distance_tolerance(_points(points, "points")))


def minkowski_points(sets) -> np.ndarray:
    """Explicit Minkowski sum of m finite sets (the L-inf wrench space, Eq. 2).

    Args:
      sets: (m, k, d) array, set i = ``sets[i]`` (k points each).
    Returns:
      (k**m, d) float64 array of all sums ``sets[0, j0] + ... + sets[m-1,
      j_{m-1}]``, with ``j0`` varying slowest.
    Raises:
      ValueError: bad array, or ``k**m > MINKOWSKI_MAX_POINTS``.
    """
    try:
        arr = np.asarray(sets)
    except (TypeError, ValueError) as exc:
        raise ValueError("sets must be a real numeric (m, k, d) array") from exc
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"sets must be a real numeric (m, k, d) array, got dtype {arr.dtype}")
    if arr.ndim != 3 or min(arr.shape) < 1:
        raise ValueError(f"sets must have shape (m, k, d) with m, k, d >= 1, got {arr.shape}")
    m, k, d = arr.shape
    total = k ** m
    if total > MINKOWSKI_MAX_POINTS:
        raise ValueError(f"Minkowski sum of {m} sets of {k} points has {k}**{m} = {total} "
                         f"points, above MINKOWSKI_MAX_POINTS = {MINKOWSKI_MAX_POINTS}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError("sets contains NaN or inf")
    acc = arr[0]
    for s in arr[1:]:
        acc = (acc[:, None, :] + s[None, :, :]).reshape(-1, d)
    return np.ascontiguousarray(acc)
