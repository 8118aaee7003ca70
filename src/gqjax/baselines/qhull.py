"""Qhull baseline of the signed Ferrari-Canny quality (host code, numpy/scipy).

This is the "QuickHull" column of seed 000 (Liu & Carpin 2016, Section 7.1):
the complete convex hull of the wrenches from ``scipy.spatial.ConvexHull``
(Qhull, Barber et al. 1996), then

* origin strictly inside: ``Q = min_j o_j``, the least facet offset (Eqs. 3, 5);
* otherwise: ``Q = -dist(0, W)``, the exact Euclidean distance from the origin
  to the hull, from :func:`min_norm_point` (Wolfe's algorithm, written here in
  numpy independently of the C++ reference so the two cross-check, and
  finished in exact rational arithmetic so that the distance is exact however
  close the origin is); ``Q = 0`` when that distance is within the tolerance
  (origin on the boundary).

Qhull refuses flat input (``QH6154`` "initial simplex is flat", ``QH6214`` too
few points for a simplex).  Such a wrench set has no interior, so its quality
is 0 if it contains the origin and ``-dist`` otherwise; that case is handled
explicitly and flagged ``Status.DEGENERATE``.

Host code only: never import this from jitted modules.
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from gqjax.defaults import REFERENCE_WOLFE_ITERS_PER_POINT as WOLFE_ITERS_PER_POINT
from gqjax.defaults import REFERENCE_ZERO_ULPS_PER_DIM as ZERO_TOL_ULPS_PER_DIM
from gqjax.engine import Status


@dataclasses.dataclass(frozen=True)
class MinNormPoint:
    """Minimum-norm point of a finite point set's convex hull.

    Attributes:
      x: (d,) the point of conv(P) nearest the origin.
      distance: ``|x|``, an upper bound on ``dist(0, conv P)``.
      lower: certified lower bound ``max(0, min_i p_i.x / |x|)``.
      iterations: major iterations (both phases, see :func:`min_norm_point`).
      inside: ``|x| <= zero_tol`` (origin in the hull to tolerance).
      converged: optimal: the numpy solver's exact certificate held (it is
        False only if the iteration cap ran out); the C++ solver's settled
        duality gap is within a few tolerances.
      corral: indices of the points whose convex combination is ``x``.
      weights: their weights (non-negative, sum 1).
    """

    x: np.ndarray
    distance: float
    lower: float
    iterations: int
    inside: bool
    converged: bool
    corral: np.ndarray
    weights: np.ndarray


@dataclasses.dataclass(frozen=True)
class QhullResult:
    """Output of :func:`qhull_quality`.

    Attributes:
      value: signed quality Q (see the module docstring).
      force_closure: origin strictly inside the hull (``Q > tolerance``).
      status: :class:`gqjax.Status` flags (CONVERGED, NOT_FORCE_CLOSURE,
        DEGENERATE).
      facets: number of facets Qhull returned (0 when it refused the input).
      vertices: number of hull vertices Qhull returned.
      distance_iterations: Wolfe iterations (0 for force closure).
      direction: (d,) nearest facet's normal (Q >= 0) or ``-x/|x|`` (Q < 0).
      scale: S, the largest input norm.
      tolerance: the zero tolerance used.
      message: Qhull's error text for degenerate input, else "".
    """

    value: float
    force_closure: bool
    status: Status
    facets: int
    vertices: int
    distance_iterations: int
    direction: np.ndarray
    scale: float
    tolerance: float
    message: str = ""


def check_point_array(points, name: str = "wrenches", max_dim: int | None = None) -> np.ndarray:
    """Validate a host (n, d) point array and return it as C-contiguous float64.

    Args:
      points: array-like (n, d) of real numbers.
      name: argument name for error messages.
      max_dim: largest accepted d.
    Returns:
      (n, d) float64 C-contiguous copy-or-view.
    Raises:
      ValueError: non-numeric/complex/bool dtype, wrong rank, empty, d out of
        range, or NaN/inf entries.
    """
    try:
        arr = np.asarray(points)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real numeric (n, d) array") from exc
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be a real numeric (n, d) array, got dtype {arr.dtype}")
    if arr.ndim != 2:
        raise ValueError(f"{name} must have shape (n, d), got {arr.shape}")
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(f"{name} must be non-empty, got shape {arr.shape}")
    if max_dim is not None and arr.shape[1] > max_dim:
        raise ValueError(f"{name} must have at most {max_dim} columns, got {arr.shape[1]}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def zero_tolerance(points: np.ndarray) -> tuple[float, float]:
    """Return ``(S, tol)``: the data scale and the zero tolerance."""
    scale = float(np.sqrt(np.max(np.einsum("ij,ij->i", points, points))))
    tol = ZERO_TOL_ULPS_PER_DIM * points.shape[1] * np.finfo(np.float64).eps * scale
    return scale, tol


def _affine_minimizer(S: np.ndarray, rank_tol: float):
    """Weights (sum 1) of the least-norm point of aff(S); None if dependent.

    Solves ``min |s_0 + E a|`` with ``E = [s_i - s_0]`` by SVD least squares
    (a different factorization from the C++ reference's Householder QR).
    """
    k = S.shape[0]
    if k == 1:
        return np.ones(1)
    E = (S[1:] - S[0]).T
    a, _, rank, sv = np.linalg.lstsq(E, -S[0], rcond=None)
    if rank < k - 1 or sv[-1] <= rank_tol:
        return None
    return np.concatenate([[1.0 - a.sum()], a])


class _ExactPoints:
    """The rows of a float64 array as exact integers: ``P = N * 2**shift``.

    Every float64 is an integer times a power of two, so one common shift
    makes the whole array integral; rows are converted on demand because the
    exact phase only touches the corral and the few points whose float test is
    ambiguous (a Minkowski sum can hold 2**18 rows).
    """

    def __init__(self, P: np.ndarray):
        self.P = P
        mant, expo = np.frexp(P)
        # mant * 2**53 is an integer below 2**53 in magnitude: exact in int64.
        self._mant = (mant * 2.0 ** 53).astype(np.int64)
        self._expo = expo.astype(np.int64) - 53
        nz = self._mant != 0
        self.shift = int(self._expo[nz].min()) if nz.any() else 0
        self._rows: dict[int, tuple[int, ...]] = {}

    def row(self, i: int) -> tuple[int, ...]:
        r = self._rows.get(i)
        if r is None:
            r = tuple(int(m) << int(e - self.shift) if m else 0
                      for m, e in zip(self._mant[i], self._expo[i]))
            self._rows[i] = r
        return r


def _exact_affine_minimizer(rows: list[tuple[int, ...]]):
    """Exact least-norm point of aff(rows) and its affine weights.

    Solves ``(E^T E) a = -E^T s_0`` with ``E = [s_i - s_0]`` in rational
    arithmetic (the normal equations are harmless when nothing is rounded).

    Returns:
      ``(X, den, mu)``: the point is ``X / den`` (integer vector, den > 0, in
      the units of :class:`_ExactPoints`) and ``mu`` its Fraction weights
      (sum 1); ``None`` if the rows are affinely dependent.
    """
    s0 = rows[0]
    E = [tuple(a - b for a, b in zip(r, s0)) for r in rows[1:]]
    K = len(E)
    A = [[Fraction(sum(a * b for a, b in zip(E[i], E[j]))) for j in range(K)]
         + [Fraction(-sum(a * b for a, b in zip(E[i], s0)))] for i in range(K)]
    for c in range(K):  # Gauss-Jordan; any nonzero pivot is exact
        piv = next((r for r in range(c, K) if A[r][c] != 0), None)
        if piv is None:
            return None
        A[c], A[piv] = A[piv], A[c]
        inv = 1 / A[c][c]
        A[c] = [v * inv for v in A[c]]
        for r in range(K):
            if r != c and A[r][c] != 0:
                f = A[r][c]
                A[r] = [v - f * w for v, w in zip(A[r], A[c])]
    a = [A[i][K] for i in range(K)]
    mu = [1 - sum(a, Fraction(0))] + a
    den = math.lcm(1, *(v.denominator for v in a))
    num = [v.numerator * (den // v.denominator) for v in a]
    X = tuple(den * s0[c] + sum(n * e[c] for n, e in zip(num, E)) for c in range(len(s0)))
    return X, den, mu


def _exact_wolfe(P: np.ndarray, corral, weights, max_iter: int):
    """Wolfe's algorithm in exact rational arithmetic, warm-started.

    Starts from the float phase's final corral and weights, settles them with
    the exact affine minimizer (minor cycles if its weights are not all
    positive) and takes major steps while some point has ``p.x < |x|^2``
    exactly.  Exact Wolfe terminates with the true minimum-norm point; the
    float phase only makes it short (usually no extra major step).

    Args:
      P: (n, d) float64 points.
      corral: indices of the float phase's support points.
      weights: their (positive) float weights.
      max_iter: cap on the exact major steps.
    Returns:
      ``(x, xx, corral, weights, steps, optimal)``: the minimum-norm point
      rounded to float64, ``|x|^2`` (exact, then rounded), the final corral and
      its weights rounded to float64, the exact major steps taken, and whether
      the optimality certificate ``min_j p_j.x >= |x|^2`` (or ``x = 0``) holds
      exactly (False only if ``max_iter`` ran out).
    """
    ex = _ExactPoints(P)
    eps = np.finfo(np.float64).eps
    d = P.shape[1]
    unit = Fraction(2) ** ex.shift
    pnorm = np.sqrt(np.einsum("ij,ij->i", P, P))
    S = [int(i) for i, w in zip(corral, weights) if w > 0]
    lam = [Fraction(float(w)) for w in weights if w > 0]
    tot = sum(lam, Fraction(0))
    lam = [w / tot for w in lam]
    steps = 0
    while True:
        # Minor cycle: move toward the affine minimizer, dropping the points
        # whose weight reaches zero.
        while True:
            sol = _exact_affine_minimizer([ex.row(i) for i in S])
            if sol is None:
                # Only the float phase's corral can be dependent (rounding let
                # it pass the float rank test); a point added below is never
                # (it lies strictly below the plane of aff(S)).  Restart from
                # the heaviest point.
                S, lam = [S[max(range(len(S)), key=lam.__getitem__)]], [Fraction(1)]
                continue
            X, den, mu = sol
            if all(m > 0 for m in mu):
                lam = mu
                break
            theta = min(w / (w - m) for w, m in zip(lam, mu) if m <= 0)
            lam = [(1 - theta) * w + theta * m for w, m in zip(lam, mu)]
            keep = [i for i, w in enumerate(lam) if w > 0]
            S, lam = [S[i] for i in keep], [lam[i] for i in keep]
        XX = sum(v * v for v in X)
        x = np.array([float(Fraction(v, den) * unit) for v in X])
        xx = float(Fraction(XX, den * den) * unit * unit)
        if XX == 0:
            optimal = True
            break
        # The certificate p_j.x >= |x|^2 for all j.  Float dot products decide
        # every point but the near-ties, which are decided exactly:
        # |x_f - x| <= eps |x| / 2, and a d-term dot rounds by < d eps |p||x|.
        slack = P @ x - xx
        margin = 4.0 * (d + 2) * eps * pnorm * np.sqrt(xx) + 4.0 * eps * xx
        j = int(np.argmin(slack))
        if slack[j] >= -margin[j]:
            j, best = -1, 0
            for i in np.flatnonzero(np.abs(slack) <= margin):
                v = sum(a * b for a, b in zip(X, ex.row(int(i)))) * den - XX
                if v < best:
                    j, best = int(i), v
        if j < 0:
            optimal = True
            break
        if steps >= max_iter:
            optimal = False
            break
        S.append(j)
        lam.append(Fraction(0))
        steps += 1
    return x, xx, S, np.array([float(w) for w in lam]), steps, optimal


def min_norm_point(points, *, gap_tol: float | None = None, zero_tol: float | None = None,
                   max_iter: int | None = None) -> MinNormPoint:
    """Wolfe's minimum-norm-point algorithm (Wolfe 1976) over a finite set.

    Two phases: Wolfe in float64 (SVD affine minimizers), then, unless the
    origin is inside, Wolfe in exact rational arithmetic warm-started from
    the float phase's corral (:func:`_exact_wolfe`).  The result is the exact
    minimum-norm point rounded to float64, certified by ``min_j p_j.x >=
    |x|^2`` evaluated exactly.

    Args:
      points: (n, d) array.
      gap_tol: the float phase stops when ``|x| - min_i p_i.x/|x| <= gap_tol``
        (default: the zero tolerance of :func:`zero_tolerance`).
      zero_tol: ``inside`` when ``|x| <= zero_tol`` (same default).
      max_iter: major-iteration cap of each phase (default
        ``WOLFE_ITERS_PER_POINT * n + 500``).
    Returns:
      :class:`MinNormPoint`.
    """
    P = check_point_array(points, "points")
    n, d = P.shape
    _, tol = zero_tolerance(P)
    gap_tol = tol if gap_tol is None else gap_tol
    zero_tol = tol if zero_tol is None else zero_tol
    max_iter = WOLFE_ITERS_PER_POINT * n + 500 if max_iter is None else max_iter
    # New corral points clear aff(corral) by more than the gap (> gap_tol).
    rank_tol = 0.5 * gap_tol
    S = [int(np.argmin(np.einsum("ij,ij->i", P, P)))]
    lam = np.ones(1)
    x = P[S[0]].copy()
    it = 0
    inside = False
    for it in range(max_iter):
        nx = float(np.linalg.norm(x))
        if nx <= zero_tol:
            inside = True
            break
        dots = P @ x
        j = int(np.argmin(dots))
        if nx - dots[j] / nx <= gap_tol:
            break
        if j in S or len(S) == d + 1:
            break  # rounding floor: no admissible improving point
        S_old, lam_old = list(S), lam.copy()
        S.append(j)
        lam = np.append(lam, 0.0)
        ok = True
        for _ in range(d + 2):  # minor cycle
            mu = _affine_minimizer(P[S], rank_tol)
            if mu is None:
                ok = False
                break
            if np.all(mu > 0):
                lam = mu
                break
            neg = mu <= 0
            ratios = lam[neg] / (lam[neg] - mu[neg])
            theta = float(ratios.min())
            arg = np.flatnonzero(neg)[int(np.argmin(ratios))]
            lam = (1 - theta) * lam + theta * mu
            lam[arg] = 0.0
            keep = lam > 0
            S = [s for s, kp in zip(S, keep) if kp]
            lam = lam[keep]
        if ok:
            lam = lam / lam.sum()
            xn = lam @ P[S]
        if not ok or not float(xn @ xn) < float(x @ x):
            S, lam = S_old, lam_old
            break
        x = xn
    else:
        it = max_iter
    dist = float(np.linalg.norm(x))
    inside = inside or dist <= zero_tol
    converged = True
    if not inside:
        # The float phase's x is a sum of points of norm up to S, so it is off
        # by ~eps*S in every component: within 1e-8 S of the origin that turns
        # its direction by ~1e-8 rad and lets it stop on the wrong face with a
        # gap far above rounding.  The exact phase settles the face.
        x, xx, S, lam, steps, converged = _exact_wolfe(P, S, lam, max_iter)
        it = int(it) + steps
        dist = float(np.sqrt(xx))
        inside = dist <= zero_tol
    lower = 0.0 if inside else min(dist, max(0.0, float(np.min(P @ x)) / dist))
    return MinNormPoint(x=x, distance=dist, lower=lower, iterations=int(it), inside=bool(inside),
                        converged=bool(converged), corral=np.asarray(S, dtype=np.int64),
                        weights=np.asarray(lam))


def _not_force_closure(P, tol, fallback_dir, status, **fields) -> QhullResult:
    mn = min_norm_point(P, gap_tol=tol, zero_tol=tol)
    status |= Status.NOT_FORCE_CLOSURE
    if mn.converged:
        status |= Status.CONVERGED
    else:
        status |= Status.MAX_ITERATIONS
    if mn.inside:
        value, direction = 0.0, fallback_dir
    else:
        value, direction = -mn.distance, -mn.x / mn.distance
    return QhullResult(value=value, force_closure=False, status=status,
                       distance_iterations=mn.iterations, direction=direction, tolerance=tol,
                       **fields)


def qhull_quality(wrenches) -> QhullResult:
    """Signed Ferrari-Canny quality of conv(wrenches) from the full Qhull hull.

    Args:
      wrenches: (n, d) array (6-D wrenches; any d >= 2 that Qhull accepts).
    Returns:
      :class:`QhullResult`; ``value`` is Q (> 0 force closure inradius, < 0
      minus the distance, 0 on the boundary or for flat input).
    Raises:
      ValueError: bad shape, dtype, or non-finite entries.
    """
    P = check_point_array(wrenches)
    n, d = P.shape
    scale, tol = zero_tolerance(P)
    if d < 2:
        raise ValueError("qhull_quality needs d >= 2 (Qhull does not do 1-D hulls)")
    try:
        hull = ConvexHull(P)
    except QhullError as exc:
        # Flat input (QH6154), too few points (QH6214) or all points equal:
        # the set has no interior, so Q is 0 or -dist.
        text = str(exc).strip().splitlines()
        flat_dir = np.zeros(d)
        return _not_force_closure(P, tol, flat_dir, Status.DEGENERATE, facets=0, vertices=0,
                                  scale=scale, message=text[0] if text else "QhullError")
    normals = hull.equations[:, :-1]
    norms = np.linalg.norm(normals, axis=1)
    normals = normals / norms[:, None]
    offsets = -hull.equations[:, -1] / norms  # n.x <= offset inside
    j = int(np.argmin(offsets))
    fields = dict(facets=int(len(offsets)), vertices=int(len(hull.vertices)), scale=scale)
    if offsets[j] > tol:
        return QhullResult(value=float(offsets[j]), force_closure=True, status=Status.CONVERGED,
                           distance_iterations=0, direction=normals[j].copy(), tolerance=tol,
                           **fields)
    return _not_force_closure(P, tol, normals[j].copy(), Status(0), **fields)
