"""Seed 002: Qiu & Kermani's continuous-boundary L-inf Q-distance, as a baseline.

Qiu & Kermani, "A new approach for grasp quality calculation using continuous
boundary formulation of grasp wrench space", 2022 (``shared/seeds/002``).

The paper models contact ``i``'s wrench set as the Cartesian product
``W_i = F_i x T_i`` (Eq. 11) of the force set ``F_i = R_i FC`` and the torque
set ``T_i = S_i R_i FC`` (Eqs. 9-10), ``FC`` being the circular friction cone
truncated at normal force ``h = 1`` (Eq. 8; Section 3.5 sets ``h = 1``).  A
contact can only apply the wrenches ``{(f, S_i f) : f in F_i}``, the "diagonal"
of that product, so the paper's grasp wrench space

    W_prod = (F_1 + ... + F_n) x (T_1 + ... + T_n)        (Eq. 12)

strictly contains the true one, ``W_true = sum_i {(f, S_i f) : f in F_i}``.
This module reproduces the paper's method as a *baseline*.  The correct value
it is compared with is :func:`gqjax.ferrari_canny` with ``cone="exact",
norm="linf"``: the L-inf Q-distance with each finger pushing exactly unit
normal force, the limit ``m -> inf`` of the paper's own Qhull-m (Section 4.1,
"given unit normal forces").  ``norm="linf0"`` (0..1 of unit normal force,
``conv({0} U D_i) = R_i FC`` with ``h = 1``: ``W_true`` above) is the same
metric with the paper's Eq. (8) normalisation.  The sets are nested,

    W_linf  subset  W_linf0 = W_true  subset  W_prod,

and the signed Q is monotone under inclusion, so

    Q_linf  <=  Q_linf0  <=  Q(W_prod) = cartesian_product_q(...).value.

This is the only inequality between the paper's model and the correct value:
``W_prod`` over-estimates.  The value Algorithm 1 returns has none: it is
proportional to the Remark's arbitrary bound (point 2 below), positive even
for a single contact (never force closure), and ~0 on most force-closure
grasps.

Three host-side (numpy/scipy, never jitted) functions:

* :func:`continuous_boundary_q` -- the paper's Algorithm 1 as written: the four
  sub-problems ``d_1f`` (Eq. 36), ``d_1t`` (Eq. 37), ``d_2f`` (Eq. 38) and
  ``d_2t`` (Eq. 39), with the Remark's lower bound ``1e-3`` on the decision
  variables, combined by Eq. (31): ``Q = sqrt(2 min(d_1f + d_1t, d_2f + d_2t))``.
* :func:`cartesian_product_q` -- what the paper's *model* gives when solved
  exactly: the inradius about the origin of ``W_prod``, which is
  ``min(r_F, r_T)`` with ``r_F``, ``r_T`` the inradii of the 3-D sums
  ``F_1 + ... + F_n`` and ``T_1 + ... + T_n``.  It separates the modelling
  error (``W_prod`` is too large, so its Q is an upper bound of the true Q,
  for both normalisations) from the errors of the paper's parameterisation.
* :func:`qhull_m_q` -- the paper's "conventional Qhull-based method"
  (Section 4.1): an ``m``-sided inscribed pyramid per contact, every
  combination of primitive wrenches (their Minkowski sum), one Qhull hull, the
  smallest facet distance (signed; ``-dist`` when the origin is outside).
  Inscribed pyramids give lower bounds of the exact-cone Q of the same norm,
  circumscribed ones upper bounds.

What the paper's formulation does, read literally (and reproduced here):

1. Eq. (20) / (28) eliminate ``sin(theta_1)`` with the third row of
   ``v_i = M_i v_1`` but keep ``theta_1`` free, so for ``i > 1`` the pair
   ``(cos theta_i, sin theta_i)`` is a linear function of ``cos theta_1`` that
   is generally not a unit vector: the summed points are not on the cones.
   The equal-normal condition (Eq. 15) is ``n - 1`` equations in one unknown
   and has no solution for a force-closure grasp; the paper never imposes it.
2. Every sub-problem is homogeneous of degree 2 in its magnitudes, so with the
   Remark's bound ``x >= lb`` each ``d`` equals ``lb**2`` times its value at
   ``lb = 1`` (while the upper bound 1 is inactive): the returned Q is
   proportional to the arbitrary ``lb`` (``Q ~ 1e-3`` for ``lb = 1e-3``, as in
   the paper's Tables 2-4, whose "Proposed" rows span 1.2e-7 .. 1.3e-3).
3. Eq. (28) inverts ``S_i R_i``, but ``S_i = Skew(p_i - c)`` has rank 2; we use
   the Moore-Penrose pseudo-inverse (the least-squares reading).

How the sub-problems are solved (scipy only):

* ``d_1f``, ``d_2t`` (Eqs. 36, 39; "trigonometric polynomials" solved by
  fmincon in the paper, a local method).  For fixed ``theta_1`` the cost is a
  convex quadratic in the magnitudes over a box, solved exactly by bounded
  least squares (``scipy.optimize.lsq_linear``, BVLS).  ``method="profile"``
  (default) minimises that profile over a ``theta_1`` grid and refines the best
  grid minima with bounded Brent: the global minimum of the problem as written,
  up to the grid.  ``method="slsqp"`` is the fmincon-like alternative: SLSQP on
  all variables from ``n_starts`` evenly spaced ``theta_1`` starts, best kept.
* ``d_1t``, ``d_2f`` (Eqs. 37, 38; SOCPs solved by SeDuMi in the paper): convex,
  so SLSQP's KKT point is the global minimum; the cone constraint is written as
  ``mu^2 x_n^2 - x_1^2 - x_2^2 >= 0``, smooth and equivalent because
  ``x_n >= lb > 0``.

All sub-problems are solved in the variables ``x / lb`` with the linear maps
divided by their largest norm, an exact rescaling that keeps the objectives at
O(1); without it SLSQP's absolute ``ftol`` stops at the start point (the
unscaled costs are ~1e-9 for centimetre torque arms).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Optional

import numpy as np
from scipy.optimize import lsq_linear, minimize, minimize_scalar
from scipy.spatial import ConvexHull, QhullError

from gqjax import defaults

# The Remark after Eq. (39): lower bound on the decision variables that keeps
# the sub-problems off their trivial zero solutions.
PAPER_LOWER_BOUND = 1e-3

# theta_1 grid for the profile solver of Eqs. (36)/(39).  The profile is
# Lipschitz in theta_1 with constant ~ |Phi| / lb; 720 points (0.5 degree)
# bracket every basin seen on the paper-style grasps, and bounded Brent then
# refines to defaults.THETA_XTOL.
THETA_GRID = 720
THETA_REFINE = 4          # best grid minima that are refined

# SLSQP iteration cap for all sub-problems (objectives are O(1) after
# rescaling); its ftol is defaults.SLSQP_FTOL.
SLSQP_MAXITER = 500

# Sphere search of cartesian_product_q: Fibonacci directions, then
# Nelder-Mead from the best few (tolerances: defaults.SPHERE_XATOL/FATOL).
SPHERE_DIRECTIONS = 4096
SPHERE_REFINE = 8

# The remaining tolerances (the Eq. (20)/(28) ratio guard, the SOCP duality
# gap, the Qhull baseline's rank test) live in gqjax.defaults too.

_SUBPROBLEMS = ("d_1f", "d_1t", "d_2f", "d_2t")


# ---------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class SubproblemResult:
    """One least-squares sub-problem of Algorithm 1.

    Attributes:
      value: the minimum ``d`` (``1/2 |w|^2``).
      x: the minimiser in the paper's variables: ``(theta_1, c_1..c_n)`` for
        Eqs. (36)/(39), ``(x_11, x_12, x_1n, ..., x_n1, x_n2, x_nn)`` for the
        SOCPs (37)/(38).
      point: (3,) the force or torque vector at the minimiser.
      success: the solver reported success.
      message: the solver's message.
      iterations: solver iterations (summed over starts / refinements).
      evaluations: objective evaluations (profile: bounded LS solves).
      wall_time: seconds.
      gap: for the convex SOCPs (37)/(38), the Frank-Wolfe duality gap
        ``w.(w - s)`` at the returned point ``w`` (``s`` the set's point of
        least ``w.s``), a certified bound ``value - gap <= optimum <= value``;
        None for the non-convex Eqs. (36)/(39).
    """

    value: float
    x: np.ndarray
    point: np.ndarray
    success: bool
    message: str
    iterations: int
    evaluations: int
    wall_time: float
    gap: Optional[float] = None


@dataclasses.dataclass(frozen=True)
class ContinuousBoundaryResult:
    """Output of :func:`continuous_boundary_q`.

    Attributes:
      value: the paper's Q-distance, ``sqrt(2 min(d_1, d_2))`` (Eq. 31).
      d_1f, d_1t, d_2f, d_2t: the four sub-distances (Eqs. 36-39).
      d_1, d_2: ``d_1f + d_1t`` and ``d_2f + d_2t`` (Eqs. 34-35).
      branch: ``"d_1"`` or ``"d_2"``, whichever is smaller.
      subproblems: name -> :class:`SubproblemResult`.
      success: all four solvers succeeded.
      iterations: total solver iterations.
      wall_time: seconds for the whole call (grasp matrices included).
      lower_bound: the Remark's bound that was used.
      method: ``"profile"`` or ``"slsqp"``.
      warnings: notes on ill-conditioned steps (guarded divisions).
    """

    value: float
    d_1f: float
    d_1t: float
    d_2f: float
    d_2t: float
    d_1: float
    d_2: float
    branch: str
    subproblems: dict
    success: bool
    iterations: int
    wall_time: float
    lower_bound: float
    method: str
    warnings: tuple


@dataclasses.dataclass(frozen=True)
class ProductSetResult:
    """Output of :func:`cartesian_product_q`.

    Attributes:
      value: inradius about the origin of ``W_prod`` = ``min(force_radius,
        torque_radius)`` (both sums contain the origin, so this is >= 0).
      force_radius: ``min_|u|=1 h(u)`` of ``F_1 + ... + F_n``.
      torque_radius: the same for ``T_1 + ... + T_n``.
      force_direction, torque_direction: (3,) minimising unit directions.
      wall_time: seconds.
    """

    value: float
    force_radius: float
    torque_radius: float
    force_direction: np.ndarray
    torque_direction: np.ndarray
    wall_time: float


@dataclasses.dataclass(frozen=True)
class QhullResult:
    """Output of :func:`qhull_m_q`.

    Attributes:
      value: the signed Ferrari-Canny Q of the polytope P, the convention of
        :func:`gqjax.ferrari_canny`: the inradius about the origin when
        ``origin_inside``, else ``-dist(0, P)`` (Wolfe's min-norm point,
        :func:`gqjax.baselines.qhull.min_norm_point`); 0 when the origin is on
        the boundary of P or in a flat P.
      facet_value: ``min`` over hull facets of the origin's signed distance to
        the facet plane; equals ``value`` when ``origin_inside``, otherwise
        the largest facet violation, a number in ``[-dist(0, P), 0)`` that is
        NOT the distance (0.0 for a flat hull).
      unsigned_value: ``min`` over facets of the *unsigned* distance
        ``|b|`` from the origin to the facet planes -- the paper's step (3)
        read literally; equals ``value`` when ``origin_inside``, but is an
        arbitrary small positive number when the origin is outside.
      origin_inside: the origin is strictly inside the 6-D hull.
      status: ``"ok"`` or ``"degenerate"`` (hull of dimension < 6).
      m_edges, include_zero, circumscribed, strategy: the settings used.
      n_points: points handed to the final Qhull call.
      n_vertices, n_facets: of the final hull.
      wall_time: seconds (building the sums included).
    """

    value: float
    facet_value: float
    unsigned_value: float
    origin_inside: bool
    status: str
    m_edges: int
    include_zero: bool
    circumscribed: bool
    strategy: str
    n_points: int
    n_vertices: int
    n_facets: int
    wall_time: float


# ---------------------------------------------------------------------------
# input checks and grasp matrices (Algorithm 1, step 1)
# ---------------------------------------------------------------------------
def _check_grasp(points, normals, friction, center, torque_scale):
    p = np.asarray(points, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
        raise ValueError(f"points must have shape (m, 3) with m >= 1, got {p.shape}")
    if n.shape != p.shape:
        raise ValueError(f"normals must have the shape of points {p.shape}, got {n.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))):
        raise ValueError("points and normals must be finite")
    nn = np.linalg.norm(n, axis=1)
    if np.any(nn <= 0):
        raise ValueError(f"contact normals must be non-zero (rows {np.flatnonzero(nn <= 0)})")
    mu = np.asarray(friction, dtype=np.float64)
    if mu.ndim != 0 or not np.isfinite(mu) or mu <= 0:
        raise ValueError(f"friction must be one finite number > 0 (the paper's mu), "
                         f"got {friction!r}")
    c = np.zeros(3) if center is None else np.asarray(center, dtype=np.float64)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"center must be a finite (3,) point, got {center!r}")
    s = np.asarray(torque_scale, dtype=np.float64)
    if s.ndim != 0 or not np.isfinite(s) or s <= 0:
        raise ValueError(f"torque_scale must be a finite number > 0, got {torque_scale!r}")
    return p, n / nn[:, None], float(mu), c, float(s)


def contact_frames(normals: np.ndarray) -> np.ndarray:
    """Contact frames ``R_i = [t1 t2 n]`` in the project's tangent convention.

    Args:
      normals: (m, 3) unit inward normals.
    Returns:
      (m, 3, 3) rotations whose columns are ``t1, t2, n`` (the paper's
      ``R_i``, mapping local ``[f_1, f_2, f_n]`` to the inertial frame); the
      same frames as :func:`gqjax.tangent_frame`.
    """
    n = np.asarray(normals, dtype=np.float64)
    k = np.argmin(np.abs(n), axis=1)
    e = np.eye(3)[k]
    t1 = e - np.sum(e * n, axis=1, keepdims=True) * n
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2, n], axis=2)


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3, 3) cross-product matrices: ``skew(v) @ x == cross(v, x)``."""
    v = np.asarray(v, dtype=np.float64)
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def grasp_matrices(points, normals, center=None, torque_scale=1.0):
    """Algorithm 1, step 1: ``R_i`` and ``S_i = s Skew(p_i - c)``.

    Args:
      points: (m, 3) contact points.
      normals: (m, 3) unit inward normals.
      center: (3,) torque reference (the paper: the point cloud's centroid).
      torque_scale: ``s``; the paper's ``lambda = 1`` (Eq. 2) means 1.0.
    Returns:
      ``(R, S)``, each (m, 3, 3).
    """
    c = np.zeros(3) if center is None else np.asarray(center, dtype=np.float64)
    return contact_frames(normals), torque_scale * skew(np.asarray(points) - c)


def boundary_angle_coefficients(M: np.ndarray, mu: float):
    """Eq. (20) / Eq. (28): ``cos, sin theta_i`` as linear functions of ``cos theta_1``.

    Args:
      M: (3, 3) ``R_i^T R_1`` (Eq. 20) or ``(S_i R_i)^{-1} S_1 R_1`` (Eq. 28).
      mu: friction coefficient.
    Returns:
      ``(a_c, b_c, a_s, b_s, guarded)`` with ``cos theta_i = a_c cos theta_1 +
      b_c`` and ``sin theta_i = a_s cos theta_1 + b_s``; ``guarded`` is True when
      the (3,2) entry was below defaults.RATIO_GUARD and was replaced.
    """
    r = M
    r32 = r[2, 1]
    scale = max(1.0, float(np.max(np.abs(r))))
    guarded = abs(r32) < defaults.RATIO_GUARD * scale
    if guarded:
        r32 = defaults.RATIO_GUARD * scale * (1.0 if r32 >= 0 else -1.0)
    a_c = r[0, 0] - r[0, 1] * r[2, 0] / r32
    b_c = (r[0, 1] * (r[2, 2] - 1.0) / r32 - r[0, 2]) * mu
    a_s = r[1, 0] - r[1, 1] * r[2, 0] / r32
    b_s = (r[1, 1] * (r[2, 2] - 1.0) / r32 - r[1, 2]) * mu
    return a_c, b_c, a_s, b_s, guarded


# ---------------------------------------------------------------------------
# Eqs. (36) and (39): "boundary" sub-problems
# ---------------------------------------------------------------------------
class _BoundaryProblem:
    """``min 1/2 |sum_i c_i A_i g_i(theta_1)|^2``, ``c in [lb, 1]^n`` (Eqs. 36/39).

    ``g_1 = [mu cos t, mu sin t, 1]`` and, for ``i > 1``,
    ``g_i = [mu (a_c cos t + b_c), mu (a_s cos t + b_s), 1]`` (Eqs. 20/28).
    Variables are scaled: ``c = lb y``, ``A = sigma A_hat``.
    """

    def __init__(self, A: np.ndarray, Ms: list, mu: float, lb: float):
        self.n = A.shape[0]
        self.mu = mu
        self.lb = lb
        self.sigma = max(float(np.max(np.linalg.norm(A, ord=2, axis=(1, 2)))), defaults.HOST_TINY)
        self.A = A / self.sigma
        coef = [boundary_angle_coefficients(M, mu) for M in Ms]
        self.coef = np.array([c[:4] for c in coef]).reshape(-1, 4)
        self.guarded = [i + 2 for i, c in enumerate(coef) if c[4]]

    def directions(self, theta: np.ndarray) -> np.ndarray:
        """(T, n, 3) local vectors ``g_i(theta)`` for a (T,) array of angles."""
        ct, st = np.cos(theta), np.sin(theta)
        g = np.empty(theta.shape + (self.n, 3))
        g[..., 0, 0] = self.mu * ct
        g[..., 0, 1] = self.mu * st
        if self.n > 1:
            a_c, b_c, a_s, b_s = self.coef.T
            g[..., 1:, 0] = self.mu * (a_c * ct[..., None] + b_c)
            g[..., 1:, 1] = self.mu * (a_s * ct[..., None] + b_s)
        g[..., 2] = 1.0
        return g

    def columns(self, theta: float) -> np.ndarray:
        """(3, n) matrix ``Phi(theta)`` whose columns are ``A_hat_i g_i``."""
        g = self.directions(np.asarray([theta]))[0]
        return np.einsum("ijk,ik->ji", self.A, g)

    def profile(self, theta: float):
        """Exact minimum over the box for fixed theta (bounded least squares)."""
        phi = self.columns(theta)
        r = lsq_linear(phi, np.zeros(3), bounds=(1.0, 1.0 / self.lb), method="bvls")
        return float(r.cost), r.x, int(r.nit)

    def unscale(self, value, theta, y):
        c = self.lb * np.asarray(y)
        point = self.sigma * self.columns(theta) @ c
        return (self.lb * self.sigma) ** 2 * value, np.concatenate([[theta % (2 * np.pi)], c]), point


def _solve_boundary_profile(prob: _BoundaryProblem, grid: int) -> SubproblemResult:
    t0 = time.perf_counter()
    thetas = np.linspace(0.0, 2 * np.pi, grid, endpoint=False)
    vals = np.empty(grid)
    nit = 0
    for k, th in enumerate(thetas):
        vals[k], _, it = prob.profile(th)
        nit += it
    evals = grid
    # local minima of the circular grid sequence, best first
    is_min = (vals <= np.roll(vals, 1)) & (vals <= np.roll(vals, -1))
    cand = np.flatnonzero(is_min)
    cand = cand[np.argsort(vals[cand])][:THETA_REFINE]
    h = 2 * np.pi / grid
    best = (vals[cand[0]], thetas[cand[0]])
    for k in cand:
        r = minimize_scalar(lambda th: prob.profile(th)[0], bounds=(thetas[k] - h, thetas[k] + h),
                            method="bounded", options={"xatol": defaults.THETA_XTOL})
        evals += int(r.nfev)
        nit += int(r.nit)
        if r.fun < best[0]:
            best = (float(r.fun), float(r.x))
    val, y, _ = prob.profile(best[1])
    d, x, point = prob.unscale(val, best[1], y)
    return SubproblemResult(d, x, point, True, "profile: theta grid + bounded Brent, exact box LS",
                            nit, evals, time.perf_counter() - t0)


def _solve_boundary_slsqp(prob: _BoundaryProblem, n_starts: int) -> SubproblemResult:
    t0 = time.perf_counter()
    n = prob.n

    def fun(z):
        phi = prob.columns(z[0])
        w = phi @ z[1:]
        return 0.5 * float(w @ w)

    def jac(z):
        th, y = z[0], z[1:]
        phi = prob.columns(th)
        w = phi @ y
        # d g_i / d theta: g_1 -> [-mu sin, mu cos, 0]; g_i -> [-mu a_c sin, -mu a_s sin, 0]
        dg = np.zeros((n, 3))
        dg[0, 0], dg[0, 1] = -prob.mu * np.sin(th), prob.mu * np.cos(th)
        if n > 1:
            dg[1:, 0] = -prob.mu * prob.coef[:, 0] * np.sin(th)
            dg[1:, 1] = -prob.mu * prob.coef[:, 2] * np.sin(th)
        dphi = np.einsum("ijk,ik->ji", prob.A, dg)
        return np.concatenate([[w @ (dphi @ y)], phi.T @ w])

    bounds = [(0.0, 2 * np.pi)] + [(1.0, 1.0 / prob.lb)] * n
    best, nit, nfev, ok, msg = None, 0, 0, False, ""
    for j in range(n_starts):
        z0 = np.concatenate([[2 * np.pi * (j + 0.5) / n_starts], np.ones(n)])
        r = minimize(fun, z0, jac=jac, bounds=bounds, method="SLSQP",
                     options={"ftol": defaults.SLSQP_FTOL, "maxiter": SLSQP_MAXITER})
        nit += int(r.nit)
        nfev += int(r.nfev)
        if best is None or r.fun < best.fun:
            best = r
        ok = ok or bool(r.success)
        msg = str(r.message)
    d, x, point = prob.unscale(float(best.fun), float(best.x[0]), best.x[1:])
    return SubproblemResult(d, x, point, bool(best.success), f"SLSQP x{n_starts}: {best.message}",
                            nit, nfev, time.perf_counter() - t0)


# ---------------------------------------------------------------------------
# Eqs. (37) and (38): second-order-cone sub-problems
# ---------------------------------------------------------------------------
def _solve_socp(A: np.ndarray, mu: float, lb: float) -> SubproblemResult:
    """``min 1/2 |sum_i A_i x_i|^2``, ``x_in in [lb, 1]``, ``|x_it| <= mu x_in``.

    Args:
      A: (n, 3, 3) maps from local contact coordinates (``R_i`` or ``S_i R_i``).
    """
    t0 = time.perf_counter()
    n = A.shape[0]
    sigma = max(float(np.max(np.linalg.norm(A, ord=2, axis=(1, 2)))), defaults.HOST_TINY)
    J = np.concatenate(list(A / sigma), axis=1)            # (3, 3n)

    def fun(y):
        w = J @ y
        return 0.5 * float(w @ w)

    def jac(y):
        return J.T @ (J @ y)

    def cone(y):
        y = y.reshape(n, 3)
        return mu * mu * y[:, 2] ** 2 - y[:, 0] ** 2 - y[:, 1] ** 2

    def cone_jac(y):
        y = y.reshape(n, 3)
        g = np.zeros((n, n, 3))
        idx = np.arange(n)
        g[idx, idx, 0] = -2 * y[:, 0]
        g[idx, idx, 1] = -2 * y[:, 1]
        g[idx, idx, 2] = 2 * mu * mu * y[:, 2]
        return g.reshape(n, 3 * n)

    bounds = [(None, None), (None, None), (1.0, 1.0 / lb)] * n
    y0 = np.tile([0.0, 0.0, 1.0], n)
    r = minimize(fun, y0, jac=jac, bounds=bounds, method="SLSQP",
                 constraints=[{"type": "ineq", "fun": cone, "jac": cone_jac}],
                 options={"ftol": defaults.SLSQP_FTOL, "maxiter": SLSQP_MAXITER})
    y = r.x.reshape(n, 3)
    # SLSQP may end a hair outside the cone; pull tangential parts back in so
    # the reported point is feasible (changes the value at rounding level).
    rad = np.linalg.norm(y[:, :2], axis=1)
    lim = mu * y[:, 2]
    shrink = np.where(rad > lim, lim / np.maximum(rad, defaults.HOST_TINY), 1.0)
    y[:, :2] *= shrink[:, None]
    y[:, 2] = np.clip(y[:, 2], 1.0, 1.0 / lb)
    x = lb * y
    point = np.einsum("ijk,ik->j", A, x)
    d = 0.5 * float(point @ point)
    gap = _socp_gap(A, mu, lb, point)
    # Certified when the optimum is pinned to within the tolerance: either the
    # gap is small, or the value itself is (then 0 <= optimum <= value).
    tol = defaults.SOCP_GAP_RTOL * (lb * sigma) ** 2
    ok = bool(r.success) or min(gap, d) <= tol
    return SubproblemResult(d, x.reshape(-1), point, ok, f"SLSQP: {r.message}",
                            int(r.nit), int(r.nfev), time.perf_counter() - t0, gap)


def _socp_gap(A: np.ndarray, mu: float, lb: float, w: np.ndarray) -> float:
    """Frank-Wolfe gap ``w.w - min_{v in K} w.v`` of ``K = sum_i A_i C_lb``.

    ``min`` of ``g.x`` over ``{lb <= x_n <= 1, |x_t| <= mu x_n}`` is
    ``x_n (g_n - mu |g_t|)`` at ``x_n = lb`` or 1, whichever is smaller.
    """
    g = np.einsum("ijk,j->ik", A, w)                    # A_i^T w, (n, 3)
    k = g[:, 2] - mu * np.linalg.norm(g[:, :2], axis=1)
    lin = float(np.sum(np.minimum(lb * k, k)))
    return max(float(w @ w) - lin, 0.0)


# ---------------------------------------------------------------------------
# Algorithm 1
# ---------------------------------------------------------------------------
def continuous_boundary_q(points, normals, friction, *, center=None, torque_scale=1.0,
                          lower_bound: float = PAPER_LOWER_BOUND, method: str = "profile",
                          n_starts: int = 8, theta_grid: int = THETA_GRID
                          ) -> ContinuousBoundaryResult:
    """The paper's Q-distance (Algorithm 1; Eqs. 31-39), as written.

    Args:
      points: (m, 3) contact points ``p_i``.
      normals: (m, 3) inward contact normals ``n_i`` (normalised here).
      friction: the paper's single ``mu`` (Eq. 3).
      center: (3,) the object's centre ``c`` (the paper uses the point cloud's
        centroid); default the origin, as in :class:`gqjax.GraspModel`.
      torque_scale: ``s`` in ``S_i = s Skew(p_i - c)``; the paper's 1.0.
      lower_bound: the Remark's lower bound on the decision variables
        (``f_1i``, ``t_1in``, ``f_2in``, ``t_2i``); the paper suggests 1e-3.
      method: ``"profile"`` (global over a theta grid, exact in the
        magnitudes) or ``"slsqp"`` (fmincon-like local solver, multi-start) for
        Eqs. (36) and (39).  The SOCPs (37)/(38) always use SLSQP (convex).
      n_starts: theta_1 starts for ``method="slsqp"``.
      theta_grid: grid size for ``method="profile"``.
    Returns:
      :class:`ContinuousBoundaryResult` (value, four sub-distances, solver
      details, wall time).
    Raises:
      ValueError: on malformed input.
    """
    t0 = time.perf_counter()
    p, n, mu, c, s = _check_grasp(points, normals, friction, center, torque_scale)
    lb = float(lower_bound)
    if not (np.isfinite(lb) and 0.0 < lb < 1.0):
        raise ValueError(f"lower_bound must be in (0, 1) (the paper uses 1e-3), got {lower_bound!r}")
    if method not in ("profile", "slsqp"):
        raise ValueError(f"method must be 'profile' or 'slsqp', got {method!r}")
    if int(n_starts) < 1 or int(theta_grid) < 8:
        raise ValueError("n_starts must be >= 1 and theta_grid >= 8")

    R, S = grasp_matrices(p, n, c, s)
    SR = S @ R
    warnings = []
    # Eq. (20): M_i = R_i^T R_1.
    Mf = [R[i].T @ R[0] for i in range(1, len(p))]
    # Eq. (28): M_i = (S_i R_i)^{-1} S_1 R_1 -- S_i has rank 2, so pinv.
    Mt = [np.linalg.pinv(SR[i]) @ SR[0] for i in range(1, len(p))]
    if len(p) > 1:
        warnings.append("Eq. (28): S_i R_i is singular (rank 2); used the pseudo-inverse")

    subs = {}
    for name, A, Ms in (("d_1f", R, Mf), ("d_2t", SR, Mt)):
        prob = _BoundaryProblem(A, Ms, mu, lb)
        if prob.guarded:
            eq = "20" if name == "d_1f" else "28"
            warnings.append(f"Eq. ({eq}): (3,2) entry of M_i ~ 0 for contacts {prob.guarded} "
                            f"(division guarded by {defaults.RATIO_GUARD:g})")
        subs[name] = (_solve_boundary_profile(prob, int(theta_grid)) if method == "profile"
                      else _solve_boundary_slsqp(prob, int(n_starts)))
    subs["d_1t"] = _solve_socp(SR, mu, lb)   # Eq. (37)
    subs["d_2f"] = _solve_socp(R, mu, lb)    # Eq. (38)

    d = {k: subs[k].value for k in _SUBPROBLEMS}
    d1 = d["d_1f"] + d["d_1t"]
    d2 = d["d_2f"] + d["d_2t"]
    dmin = min(d1, d2)
    return ContinuousBoundaryResult(
        value=float(np.sqrt(2.0 * max(dmin, 0.0))),
        d_1f=d["d_1f"], d_1t=d["d_1t"], d_2f=d["d_2f"], d_2t=d["d_2t"], d_1=d1, d_2=d2,
        branch="d_1" if d1 <= d2 else "d_2",
        subproblems={k: subs[k] for k in _SUBPROBLEMS},
        success=all(subs[k].success for k in _SUBPROBLEMS),
        iterations=sum(subs[k].iterations for k in _SUBPROBLEMS),
        wall_time=time.perf_counter() - t0,
        lower_bound=lb, method=method, warnings=tuple(warnings))


# ---------------------------------------------------------------------------
# the paper's model solved exactly
# ---------------------------------------------------------------------------
def _truncated_cone_support(v: np.ndarray, n: np.ndarray, mu: float) -> np.ndarray:
    """Support of ``{f : 0 <= f.n <= 1, |f_t| <= mu f.n}`` at rows of v (..., 3)."""
    vn = v @ n
    vt = np.sqrt(np.maximum(np.sum(v * v, axis=-1) - vn * vn, 0.0))
    return np.maximum(vn + mu * vt, 0.0)


def _fibonacci_sphere(k: int) -> np.ndarray:
    i = np.arange(k) + 0.5
    z = 1.0 - 2.0 * i / k
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _min_on_sphere(h, directions: int, refine: int):
    """``min_{|u|=1} h(u)`` for a continuous h: lattice, then Nelder-Mead."""
    U = _fibonacci_sphere(directions)
    vals = h(U)
    best_u, best_v = U[np.argmin(vals)], float(np.min(vals))
    for k in np.argsort(vals)[:refine]:
        u0 = U[k]
        # local chart: u(a, b) = normalize(u0 + a e1 + b e2)
        e1 = np.cross(u0, np.eye(3)[np.argmin(np.abs(u0))])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u0, e1)

        def chart(ab, u0=u0, e1=e1, e2=e2):
            u = u0 + ab[0] * e1 + ab[1] * e2
            return u / np.linalg.norm(u)

        r = minimize(lambda ab: float(h(chart(ab)[None])[0]), np.zeros(2), method="Nelder-Mead",
                     options={"xatol": defaults.SPHERE_XATOL, "fatol": defaults.SPHERE_FATOL,
                              "maxiter": 4000,
                              "initial_simplex": np.array([[0, 0], [0.05, 0], [0, 0.05]])})
        if r.fun < best_v:
            best_v, best_u = float(r.fun), chart(r.x)
    return best_v, best_u


def cartesian_product_q(points, normals, friction, *, center=None, torque_scale=1.0,
                        directions: int = SPHERE_DIRECTIONS, refine: int = SPHERE_REFINE
                        ) -> ProductSetResult:
    """Exact Q of the paper's Cartesian-product wrench space (Eq. 12).

    A ball of radius r about the origin of R^6 lies in ``A x B`` iff the 3-D
    balls lie in A and in B (project, and conversely ``B6(r) ⊂ B3(r) x B3(r)``),
    so ``Q(W_prod) = min(r_F, r_T)`` with ``r = min_{|u|=1} h(u)`` the signed
    inradius of each 3-D sum.  Support functions: ``h_F(u) = sum_i
    h_FC(u; n_i)`` and ``h_T(u) = sum_i h_FC(S_i^T u; n_i)`` with
    ``h_FC(v; n) = max(0, v.n + mu |v_t|)`` (the truncated cone, h = 1).
    The sphere search (lattice + Nelder-Mead) is accurate to ~1e-9 relative
    but not certified; tests bracket it with 3-D hulls.

    Args:
      points, normals, friction, center, torque_scale: as in
        :func:`continuous_boundary_q`.
      directions: lattice size on the unit sphere.
      refine: lattice minima refined by Nelder-Mead.
    Returns:
      :class:`ProductSetResult`.
    """
    t0 = time.perf_counter()
    p, n, mu, c, s = _check_grasp(points, normals, friction, center, torque_scale)
    S = s * skew(p - c)

    def h_force(U):
        return sum(_truncated_cone_support(U, n[i], mu) for i in range(len(p)))

    def h_torque(U):
        # u . (S_i f) = (S_i^T u) . f
        return sum(_truncated_cone_support(U @ S[i], n[i], mu) for i in range(len(p)))

    rf, uf = _min_on_sphere(h_force, int(directions), int(refine))
    rt, ut = _min_on_sphere(h_torque, int(directions), int(refine))
    rf, rt = max(rf, 0.0), max(rt, 0.0)
    return ProductSetResult(min(rf, rt), rf, rt, uf, ut, time.perf_counter() - t0)


def product_set_bracket(points, normals, friction, *, center=None, torque_scale=1.0,
                        edges: int = 256):
    """Certified bracket of :func:`cartesian_product_q` by 3-D hulls.

    Inscribed / circumscribed ``edges``-sided pyramids (apex at the origin,
    height 1) bound each truncated cone from inside / outside, so the 3-D
    inradii of their Minkowski sums (Qhull, vertices pruned after each
    contact) bracket ``r_F`` and ``r_T``, and hence ``min(r_F, r_T)``.

    Returns:
      ``(lower, upper)`` floats, ``lower <= Q(W_prod) <= upper``.
    """
    p, n, mu, c, s = _check_grasp(points, normals, friction, center, torque_scale)
    k = int(edges)
    if k < 3:
        raise ValueError(f"edges must be >= 3, got {edges!r}")
    R = contact_frames(n)
    S = s * skew(p - c)
    a = 2 * np.pi * np.arange(k) / k
    out = []
    for rim in (mu, mu / np.cos(np.pi / k)):
        local = np.stack([rim * np.cos(a), rim * np.sin(a), np.ones(k)], axis=1)
        F = np.einsum("ijk,mk->imj", R, local)                       # (n, k, 3)
        F = np.concatenate([F, np.zeros((len(p), 1, 3))], axis=1)     # apex
        radii = []
        for sets in (F, np.einsum("ijk,imk->imj", S, F)):
            P = _hull_vertices(sets[0])
            for i in range(1, len(p)):
                P = _hull_vertices((P[:, None, :] + sets[i][None]).reshape(-1, 3))
            X = P - P.mean(axis=0)
            sv = np.linalg.svd(X, compute_uv=False)
            if sv.size < 3 or sv[2] <= defaults.HULL_RANK_RTOL * max(sv[0], defaults.HOST_TINY):
                radii.append(0.0)            # flat sum: origin on its boundary
            else:
                radii.append(max(float(np.min(-ConvexHull(P).equations[:, -1])), 0.0))
        out.append(min(radii))
    return out[0], out[1]


# ---------------------------------------------------------------------------
# Qhull-m baseline (Section 4.1)
# ---------------------------------------------------------------------------
def primitive_wrenches(points, normals, friction, m_edges, *, center=None, torque_scale=1.0,
                       circumscribed=False) -> np.ndarray:
    """Primitive wrenches of an m-sided pyramid per contact (unit normal force).

    Rim forces ``n + mu' (cos a t1 + sin a t2)``, ``a = 2 pi j / m``, with the
    project's tangent frame (so they match ``GraspModel(cone=m)``);
    ``mu' = mu`` (inscribed pyramid, the paper's) or ``mu / cos(pi / m)``
    (circumscribed: contains the circular cone, for upper bounds).

    Returns:
      (n_contacts, m, 6) wrenches ``[f, s (p - c) x f]``.
    """
    p, n, mu, c, s = _check_grasp(points, normals, friction, center, torque_scale)
    m = int(m_edges)
    R = contact_frames(n)
    a = 2 * np.pi * np.arange(m) / m
    rim = mu / np.cos(np.pi / m) if circumscribed else mu
    local = np.stack([rim * np.cos(a), rim * np.sin(a), np.ones(m)], axis=1)   # (m, 3)
    f = np.einsum("ijk,mk->imj", R, local)                                     # (n, m, 3)
    t = s * np.cross((p - c)[:, None, :], f)
    return np.concatenate([f, t], axis=-1)


def _hull_vertices(P: np.ndarray) -> np.ndarray:
    """Vertices of conv(P) for points of any affine dimension (Qhull in the span)."""
    mean = P.mean(axis=0)
    X = P - mean
    _, sv, Vt = np.linalg.svd(X, full_matrices=False)
    if sv.size == 0 or sv[0] == 0:
        return P[:1]
    r = int(np.sum(sv > defaults.HULL_RANK_RTOL * sv[0]))
    Y = X @ Vt[:r].T
    if r == 1:
        return P[[int(np.argmin(Y[:, 0])), int(np.argmax(Y[:, 0]))]]
    return P[ConvexHull(Y).vertices]


def qhull_m_q(points, normals, friction, m_edges, *, center=None, torque_scale=1.0,
              include_zero: bool = False, circumscribed: bool = False, strategy: str = "all",
              max_points: int = 4_000_000) -> QhullResult:
    """The paper's Qhull-m baseline: L-inf Q of an m-sided-pyramid grasp.

    Section 4.1: "(1) Given unit normal forces, the primitive wrench vectors at
    a contact point were generated by linearizing the friction cone as an
    m-sided pyramid ... (2) Considering all combinations among primitive
    wrenches (i.e., the Minkowski sum of primitive wrenches), the convex hull
    ... was constructed by invoking the Qhull program. (3) The distance from
    the origin to the facets ... the minimum value is regarded as the value of
    Q-distance."  With ``include_zero=False`` (the paper) each finger applies
    exactly unit normal force: the project's ``norm="linf"``, ``cone=m``.
    ``include_zero=True`` adds the zero wrench to every contact (``norm=
    "linf0"``, 0..1 of unit normal force, the normalisation of the paper's own
    Eq. 8 with h = 1).  The inscribed pyramid is inside the cone, so the value
    approaches the exact-cone value of the same norm from below as m grows.

    Args:
      points, normals, friction, center, torque_scale: as in
        :func:`continuous_boundary_q`.
      m_edges: pyramid sides ``m >= 3``.
      include_zero: add the zero wrench per contact (linf0) or not (linf).
      circumscribed: use the circumscribed pyramid (an upper bound).
      strategy: ``"all"`` -- every one of the ``m^n`` (or ``(m+1)^n``)
        combinations in one Qhull call, as in the paper; ``"incremental"`` --
        the same polytope, keeping only hull vertices after each contact is
        added (vertices of a Minkowski sum are sums of vertices), far cheaper.
      max_points: refuse ``"all"`` beyond this many combinations.
    Returns:
      :class:`QhullResult`.
    """
    t0 = time.perf_counter()
    if isinstance(m_edges, bool) or not isinstance(m_edges, (int, np.integer)) or m_edges < 3:
        raise ValueError(f"m_edges must be an int >= 3, got {m_edges!r}")
    if strategy not in ("all", "incremental"):
        raise ValueError(f"strategy must be 'all' or 'incremental', got {strategy!r}")
    W = primitive_wrenches(points, normals, friction, m_edges, center=center,
                           torque_scale=torque_scale, circumscribed=circumscribed)
    if include_zero:
        W = np.concatenate([W, np.zeros((W.shape[0], 1, 6))], axis=1)
    nc, k = W.shape[0], W.shape[1]
    if strategy == "all":
        total = k ** nc
        if total > max_points:
            raise ValueError(f"{k}^{nc} = {total} combinations exceed max_points={max_points}; "
                             "use strategy='incremental' (same polytope)")
        P = np.zeros((1, 6))
        for i in range(nc):
            P = (P[:, None, :] + W[i][None, :, :]).reshape(-1, 6)
    else:
        P = W[0]
        for i in range(1, nc):
            P = _hull_vertices(P)
            P = (P[:, None, :] + W[i][None, :, :]).reshape(-1, 6)
    n_points = len(P)
    # Full-dimensional check first: Qhull refuses flat input.
    X = P - P.mean(axis=0)
    sv = np.linalg.svd(X, compute_uv=False)
    hull = None
    if sv.size >= 6 and int(np.sum(
            sv > defaults.HULL_RANK_RTOL * max(sv[0], defaults.HOST_TINY))) == 6:
        try:
            hull = ConvexHull(P)
        except QhullError:
            hull = None
    if hull is None:
        return QhullResult(_minus_distance(P), 0.0, 0.0, False, "degenerate", int(m_edges),
                           include_zero, circumscribed, strategy, n_points, 0, 0,
                           time.perf_counter() - t0)
    # equations: unit normal a, offset b, interior a.x + b <= 0; origin distance -b.
    b = hull.equations[:, -1]
    q = float(np.min(-b))
    inside = q > 0
    value = q if inside else _minus_distance(P[hull.vertices])
    return QhullResult(value, q, float(np.min(np.abs(b))), inside, "ok", int(m_edges),
                       include_zero, circumscribed, strategy, n_points, len(hull.vertices),
                       len(hull.equations), time.perf_counter() - t0)


def _minus_distance(P: np.ndarray) -> float:
    """``-dist(0, conv(P))`` (0.0 when the origin is in it, within tolerance)."""
    # Lazy: the project's Wolfe solver (host numpy) is the one the engine's
    # Qhull baseline is tested with; importing it at module level is fine too
    # (no cycle), but keeps this module's import light.
    from gqjax.baselines.qhull import min_norm_point

    mn = min_norm_point(P)
    return 0.0 if mn.inside else -float(mn.distance)


__all__ = [
    "PAPER_LOWER_BOUND",
    "ContinuousBoundaryResult",
    "ProductSetResult",
    "QhullResult",
    "SubproblemResult",
    "boundary_angle_coefficients",
    "cartesian_product_q",
    "contact_frames",
    "continuous_boundary_q",
    "grasp_matrices",
    "primitive_wrenches",
    "product_set_bracket",
    "qhull_m_q",
    "skew",
]
