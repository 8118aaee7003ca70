"""Classic grasp quality measures, batched (GraspIt!, Dex-Net, Roa & Suarez 2015).

Roa & Suarez, "Grasp quality measures: review and performance" (Autonomous
Robots 38, 2015) group the measures by what they use.  This module provides
the ones the issue lists, with the review's names:

* :func:`min_singular_value` -- Q_MSV, smallest singular value of the grasp
  matrix (Li & Sastry); Dex-Net ``min_singular`` with ``matrix="edges"``.
* :func:`isotropy_index` -- Q_GII, ``sigma_min / sigma_max`` (Kim et al.);
  Dex-Net ``grasp_isotropy`` with ``matrix="edges"``.
* :func:`grasp_polygon_area` -- Q_AGP, area of the grasp polygon (Mirtich &
  Canny for three fingers).
* :func:`contact_centroid_distance` -- Q_DCC, distance from the contacts'
  centroid to the centre of mass (Ding et al.).
* :func:`gws_volume` -- Q_VGWS, volume of the grasp wrench space, exact on
  the CPU with Qhull (GraspIt!'s "volume" quality measure); and
  :func:`gws_volume_mc`, a Monte Carlo estimate on the accelerator that says
  what it computes (an unbiased estimate with a standard error, not a bound).

Conventions follow :mod:`gqjax.wrench.model`: wrench ``[f, s (p - c) x f]`` with the
model's torque scale ``s`` and centre ``c``.  The batched functions take
``(..., m, 3)`` contacts and an optional ``(..., m)`` mask and return
``(...)`` arrays; a row with invalid values (NaN/inf, a zero normal, no
contact in use) gets ``-inf`` (every measure here is otherwise ``>= 0``) and
never changes the other rows.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults, engine
from gqjax.metrics import gws as metrics
from gqjax.wrench import checks as validation
from gqjax.wrench import cones as wrench_lib
from gqjax.linalg_small import dot
from gqjax.wrench.model import GraspModel, tangent_frame

from gqjax.engine import Config, Status
from gqjax.wrench.support import TaskSupport

__all__ = [
    "VolumeEstimate",
    "contact_centroid_distance",
    "grasp_matrix",
    "grasp_polygon_area",
    "gws_volume",
    "gws_volume_mc",
    "isotropy_index",
    "min_singular_value",
]

# The polygon hull-edge and flat-rank tolerances live in gqjax.defaults
# (POLYGON_RTOL, FLAT_RANK_RTOL).

# Largest explicit Minkowski sum gws_volume hulls for the L-inf norms; the
# sum is pruned to its hull vertices after every summand, so this bounds the
# intermediate point count, not k**m.
_MINKOWSKI_MAX_POINTS = 2 ** 18

# Volume of the unit ball in R^6, pi^3 / 3!.
UNIT_BALL_VOLUME_6 = math.pi ** 3 / 6.0


# ---------------------------------------------------------------------------
# Shared input handling
# ---------------------------------------------------------------------------

def _prepare(points, normals, model, mask):
    if not isinstance(model, GraspModel):
        raise ValueError(f"model must be a gqjax.GraspModel, got {type(model).__name__}")
    model.require_numeric_scale()
    points, normals = validation.check_contacts(points, normals)
    batch_shape, m = points.shape[:-2], points.shape[-2]
    mask = validation.check_mask(mask, batch_shape + (m,))
    if mask is None:
        mask = jnp.ones(batch_shape + (m,), bool)
    return points, normals, mask, batch_shape, m


def _model_frame(model: GraspModel, dtype):
    s = jnp.asarray(model.torque_scale, dtype)
    c = jnp.zeros(3, dtype) if model.center is None else jnp.asarray(model.center, dtype)
    return s, c


def _sanitize(points, normals, mask):
    """Per-row validity, and inputs with bad rows replaced by a harmless dummy."""
    valid = validation.contact_row_valid(points, normals, mask)
    dummy = jnp.asarray((0.0, 0.0, 1.0), normals.dtype)
    points = jnp.where(valid, jnp.where(mask[:, None], points, 0.0), 0.0)
    normals = jnp.where(valid & mask[:, None], normals, dummy)
    return valid, points, normals


# ---------------------------------------------------------------------------
# Grasp matrix measures (Q_MSV, Q_GII)
# ---------------------------------------------------------------------------

def _grasp_matrix_one(points, normals, mask, s, c, gamma):
    """(6, 3m [+ m]) grasp matrix of one grasp; unused contacts give zero columns."""
    m = points.shape[0]
    r = points - c
    eye = jnp.eye(3, dtype=points.dtype)
    # Column j of contact i: the wrench of a unit force along axis j.
    forces = jnp.broadcast_to(eye, (m, 3, 3))                          # (m, j, 3)
    torques = s * jnp.cross(r[:, None, :], forces)                     # (m, j, 3)
    cols = jnp.concatenate([forces, torques], axis=-1)                 # (m, 3, 6)
    if gamma is not None:
        n, _, _ = jax.vmap(tangent_frame)(normals)
        g = jnp.broadcast_to(gamma, (m,))[:, None]                     # scalar or per contact
        tors = jnp.concatenate([jnp.zeros_like(n), (s * g) * n], axis=-1)[:, None, :]
        cols = jnp.concatenate([cols, tors], axis=1)
    cols = jnp.where(mask[:, None, None], cols, 0.0)
    return cols.reshape(-1, 6).T


def _edge_matrix_one(points, normals, mask, model):
    """(6, k' m) matrix of the linearized cones' primitive wrenches (Dex-Net's G)."""
    basis = wrench_lib.contact_basis(points, normals, model)
    rim = wrench_lib.rim_coefficients(model, basis.dtype)
    w = jnp.einsum("jr,irc->ijc", rim, basis)                          # (m, k', 6)
    w = jnp.where(mask[:, None, None], w, 0.0)
    return w.reshape(-1, 6).T


def _singular_values(G):
    """All 6 singular values (descending); zero columns pad G to >= 6 columns."""
    if G.shape[1] < 6:
        G = jnp.concatenate([G, jnp.zeros((6, 6 - G.shape[1]), G.dtype)], axis=1)
    return jnp.linalg.svd(G, compute_uv=False)


@functools.partial(jax.jit, static_argnames=("matrix", "kind"))
def _svd_measure(points, normals, mask, model, *, matrix, kind):
    # model: the batched GraspModel.per_grasp (one pytree, friction per contact).
    def one(p, n, mk, mdl):
        valid, p, n = _sanitize(p, n, mk)
        if matrix == "contact":
            G = _grasp_matrix_one(p, n, mk, mdl.torque_scale, mdl.center, mdl.soft_finger)
        else:
            G = _edge_matrix_one(p, n, mk, mdl)
        sv = _singular_values(G)
        if kind == "min":
            val = sv[5]
        else:
            val = jnp.where(sv[0] > 0, sv[5] / jnp.where(sv[0] > 0, sv[0], 1.0), 0.0)
        return jnp.where(valid, val, -jnp.inf)

    return jax.vmap(one)(points, normals, mask, model)


def _svd_entry(points, normals, model, mask, matrix, kind):
    if matrix not in ("contact", "edges"):
        raise ValueError(f"matrix must be 'contact' or 'edges', got {matrix!r}")
    points, normals, mask, batch_shape, m = _prepare(points, normals, model, mask)
    if matrix == "edges" and not model.linearized:
        raise ValueError("matrix='edges' needs a linearized cone (cone=k): the exact cone has "
                         "no finite set of edge wrenches")
    B = int(np.prod(batch_shape, dtype=np.int64))
    out = _svd_measure(points.reshape(B, m, 3), normals.reshape(B, m, 3), mask.reshape(B, m),
                       model.per_grasp(batch_shape, m, points.dtype), matrix=matrix, kind=kind)
    return out.reshape(batch_shape)


def grasp_matrix(points, normals, model: GraspModel, *, mask=None) -> jax.Array:
    """Grasp matrix G mapping contact forces to object wrenches.

    Hard contacts: the 3 columns of contact i are the wrenches ``[e_j, s (p_i
    - c) x e_j]`` of unit forces along the world axes (a per-contact rotation
    to the contact frame would not change any singular value).  Soft fingers
    add ``[0, s gamma n_i]``, the torsion column in the engine's normalised
    units (:func:`gqjax.wrench.cones.contact_basis`).

    Args:
      points: (..., m, 3); normals: (..., m, 3) inward; model: GraspModel.
      mask: optional (..., m) bool; unused contacts give zero columns.
    Returns:
      (..., 6, 3m) (or (..., 6, 4m) with soft fingers); rows with invalid
      input are all zero.
    """
    points, normals, mask, batch_shape, m = _prepare(points, normals, model, mask)
    s, c = _model_frame(model, points.dtype)
    gamma = None if model.soft_finger is None else jnp.asarray(model.soft_finger, points.dtype)
    B = int(np.prod(batch_shape, dtype=np.int64))

    def one(p, n, mk):
        valid, p, n = _sanitize(p, n, mk)
        return jnp.where(valid, _grasp_matrix_one(p, n, mk, s, c, gamma), 0.0)

    G = jax.vmap(one)(points.reshape(B, m, 3), normals.reshape(B, m, 3), mask.reshape(B, m))
    return G.reshape(batch_shape + G.shape[1:])


def min_singular_value(points, normals, model: GraspModel, *, mask=None,
                       matrix: str = "contact") -> jax.Array:
    """Smallest singular value of the grasp matrix (Roa & Suarez Q_MSV).

    ``sigma_6(G)``: how far G is from losing rank, i.e. the weakest direction
    in which the contact forces produce wrenches.  With ``matrix="contact"``
    G is :func:`grasp_matrix` (6 x 3m, Li & Sastry; Roa & Suarez).  With
    ``matrix="edges"`` G holds the linearized cones' primitive wrenches
    (6 x k m), which is what Dex-Net's ``PointGraspMetrics3D.min_singular``
    decomposes (its forces are the friction-cone edges).  Fewer than 6
    independent columns give 0.

    Args:
      points, normals, model, mask: as :func:`grasp_matrix`.
      matrix: ``"contact"`` or ``"edges"`` (needs ``cone=k``).
    Returns:
      (...) float array (``-inf`` on invalid rows).
    """
    return _svd_entry(points, normals, model, mask, matrix, "min")


def isotropy_index(points, normals, model: GraspModel, *, mask=None,
                   matrix: str = "contact") -> jax.Array:
    """Grasp isotropy index ``sigma_min(G) / sigma_max(G)`` (Roa & Suarez Q_GII).

    1 for a grasp that produces every wrench direction equally well, 0 for a
    singular one.  ``matrix`` as in :func:`min_singular_value`
    (``"edges"`` is Dex-Net's ``grasp_isotropy``, which also maps an
    undefined ratio to 0).

    Returns:
      (...) float array in [0, 1] (``-inf`` on invalid rows).
    """
    return _svd_entry(points, normals, model, mask, matrix, "isotropy")


# ---------------------------------------------------------------------------
# Geometric measures (Q_AGP, Q_DCC)
# ---------------------------------------------------------------------------

def _polygon_area_one(points, mask):
    """Area of conv(contacts projected on their least-squares plane), one grasp."""
    dtype = points.dtype
    w = mask.astype(dtype)
    cnt = jnp.maximum(jnp.sum(w), 1.0)
    centroid = jnp.sum(points * w[:, None], axis=0) / cnt
    X = (points - centroid) * w[:, None]
    _, vecs = jnp.linalg.eigh(X.T @ X)          # ascending: vecs[:, 0] is the plane normal
    q = jnp.stack([X @ vecs[:, 2], X @ vecs[:, 1]], axis=-1)           # (m, 2)
    ext2 = jnp.max(jnp.where(mask, dot(q, q), 0.0))
    tiny = jnp.finfo(dtype).tiny
    area_tol = defaults.POLYGON_RTOL * jnp.maximum(ext2, tiny)
    dup_tol2 = defaults.POLYGON_RTOL * jnp.maximum(ext2, tiny)
    m = points.shape[0]
    # A point repeated (to tolerance) counts once: keep its first occurrence.
    d2 = jnp.sum((q[:, None, :] - q[None, :, :]) ** 2, axis=-1)
    earlier = jnp.tril(jnp.ones((m, m), bool), k=-1)
    dup = jnp.any(earlier & (d2 <= dup_tol2) & mask[None, :], axis=1)
    alive = mask & ~dup
    # Edge i -> j bounds the hull counter-clockwise iff every other point is
    # strictly left of it or lies on the segment [q_i, q_j] (collinear hull
    # points then give one edge, not several overlapping ones).
    e = q[None, :, :] - q[:, None, :]                                   # (i, j, 2)
    rel = q[None, None, :, :] - q[:, None, None, :]                     # (i, j, k, 2)
    cross = e[:, :, None, 0] * rel[..., 1] - e[:, :, None, 1] * rel[..., 0]
    el2 = jnp.maximum(dot(e, e), tiny)
    t = (e[:, :, None, 0] * rel[..., 0] + e[:, :, None, 1] * rel[..., 1]) / el2[:, :, None]
    on_seg = (jnp.abs(cross) <= area_tol) & (t >= 0) & (t <= 1)
    ok = (cross > area_tol) | on_seg | ~alive[None, None, :]
    idx = jnp.arange(m)
    ok = ok | (idx[None, None, :] == idx[:, None, None]) | (idx[None, None, :] == idx[None, :, None])
    edge = jnp.all(ok, axis=2) & alive[:, None] & alive[None, :] & (idx[:, None] != idx[None, :])
    shoelace = q[:, None, 0] * q[None, :, 1] - q[None, :, 0] * q[:, None, 1]
    area = 0.5 * jnp.sum(jnp.where(edge, shoelace, 0.0))
    return jnp.maximum(area, 0.0)


@jax.jit
def _polygon_area_batched(points, normals, mask):
    def one(p, n, mk):
        valid, p, _ = _sanitize(p, n, mk)
        return jnp.where(valid, _polygon_area_one(p, mk), -jnp.inf)

    return jax.vmap(one)(points, normals, mask)


def _points_and_mask(points, mask):
    """Checked ``(points (..., m, 3), mask (..., m), batch_shape, m)`` of the
    point-only metrics (the mask defaults to all contacts)."""
    pts = validation._as_float_array(points, "points")
    if pts.ndim < 2 or pts.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., m, 3), got {tuple(pts.shape)}")
    batch_shape, m = pts.shape[:-2], pts.shape[-2]
    mask = validation.check_mask(mask, batch_shape + (m,))
    if mask is None:
        mask = jnp.ones(batch_shape + (m,), bool)
    return pts, mask, batch_shape, m


def grasp_polygon_area(points, *, mask=None) -> jax.Array:
    """Area of the grasp polygon (Roa & Suarez Q_AGP; Mirtich & Canny).

    For three contacts this is the area of their triangle.  For m contacts it
    is the area of the convex hull of the contacts after orthogonal
    projection onto their least-squares plane (through their centroid, normal
    along the smallest principal axis); coplanar contacts give the area of
    their convex polygon exactly.  Fewer than three distinct contacts, or
    collinear ones, give 0.

    Args:
      points: (..., m, 3) contact points.
      mask: optional (..., m) bool contacts in use.
    Returns:
      (...) float array (``-inf`` on rows with NaN/inf or no contact).
    """
    pts, mask, batch_shape, m = _points_and_mask(points, mask)
    B = int(np.prod(batch_shape, dtype=np.int64))
    ones = jnp.broadcast_to(jnp.asarray((0.0, 0.0, 1.0), pts.dtype), (B, m, 3))
    out = _polygon_area_batched(pts.reshape(B, m, 3), ones, mask.reshape(B, m))
    return out.reshape(batch_shape)


def contact_centroid_distance(points, model: GraspModel, *, mask=None) -> jax.Array:
    """Distance from the contacts' centroid to the centre of mass (Roa & Suarez Q_DCC).

    The centroid is the mean of the contact points in use (for three contacts
    also the centroid of their triangle; for more it is the vertex centroid,
    not the polygon's area centroid).  The centre of mass is
    ``model.center`` (the origin when None), as set by
    :meth:`gqjax.GraspModel.for_mesh`.  Smaller is better: gravity and
    inertial forces then produce less torque.

    Args:
      points: (..., m, 3) contact points.
      model: GraspModel whose ``center`` is the centre of mass.
      mask: optional (..., m) bool.
    Returns:
      (...) float array (``-inf`` on rows with NaN/inf or no contact).
    """
    if not isinstance(model, GraspModel):
        raise ValueError(f"model must be a gqjax.GraspModel, got {type(model).__name__}")
    pts, mask, batch_shape, m = _points_and_mask(points, mask)
    _, c = _model_frame(model, pts.dtype)
    finite = jnp.all(jnp.isfinite(pts), axis=-1)
    valid = jnp.all(finite | ~mask, axis=-1) & jnp.any(mask, axis=-1)
    w = mask.astype(pts.dtype)
    safe = jnp.where(mask[..., None] & finite[..., None], pts, 0.0)
    centroid = jnp.sum(safe * w[..., None], axis=-2) / jnp.maximum(jnp.sum(w, -1), 1.0)[..., None]
    d = jnp.sqrt(jnp.sum((centroid - c) ** 2, axis=-1))
    return jnp.where(valid, d, -jnp.inf)


# ---------------------------------------------------------------------------
# GWS volume (Q_VGWS)
# ---------------------------------------------------------------------------

def _generator_sets(points, normals, model):
    """(m, k', 6) numpy primitive wrenches of one grasp."""
    return np.asarray(wrench_lib.contact_wrench_sets(points, normals, model), dtype=np.float64)


def _hull_volume(P: np.ndarray) -> float:
    from scipy.spatial import ConvexHull, QhullError

    P = P - P.mean(axis=0)
    if len(P) < 7 or np.linalg.matrix_rank(
            P, tol=defaults.FLAT_RANK_RTOL * max(np.abs(P).max(), defaults.HOST_TINY)) < 6:
        return 0.0  # flat: zero 6-D volume
    try:
        return float(ConvexHull(P).volume)
    except QhullError:
        try:
            return float(ConvexHull(P, qhull_options="QJ").volume)
        except QhullError:
            # A full-dimensional set Qhull cannot hull even joggled: no value
            # (the caller reports it; 0.0 here would read as a flat W).
            return None


def _hull_points(P: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull, QhullError

    if len(P) <= 7:
        return P
    try:
        return P[ConvexHull(P).vertices]
    except QhullError:
        return P  # flat so far: keep everything


def _wrench_space_points(sets: np.ndarray, norm: str) -> np.ndarray:
    """Finite point set whose hull is W for a linearized model (host)."""
    if norm == "l1":
        return sets.reshape(-1, 6)
    if norm == "linf0":
        sets = np.concatenate([sets, np.zeros((sets.shape[0], 1, 6))], axis=1)
    acc = sets[0]
    for s in sets[1:]:
        total = acc.shape[0] * s.shape[0]
        if total > _MINKOWSKI_MAX_POINTS:
            raise ValueError(f"the Minkowski sum needs {total} points (> "
                             f"{_MINKOWSKI_MAX_POINTS}); use gws_volume_mc")
        acc = _hull_points((acc[:, None, :] + s[None, :, :]).reshape(-1, 6))
    return acc


def gws_volume(points, normals, model: GraspModel, *, mask=None, return_status: bool = False):
    """Exact 6-D volume of the grasp wrench space W, CPU (Roa & Suarez Q_VGWS).

    GraspIt!'s "volume" quality measure: the volume of the convex hull of the
    wrench space (``norm="l1"``: the primitive wrenches; ``"linf"``/``"linf0"``:
    their explicit Minkowski sum, pruned to hull vertices after each
    summand), computed by Qhull.  A flat (lower-dimensional) W has volume 0.
    (Dex-Net's ``wrench_volume`` is a different number: ``sqrt(prod sigma_i)``
    of the edge matrix.)

    Host code: loops over the batch in Python.

    Args:
      points, normals: (..., m, 3); model: a linearized GraspModel (``cone=k``).
      mask: optional (..., m) bool.
      return_status: also return per-grasp :class:`gqjax.Status` flags.
    Returns:
      (...) float64 numpy array (``-inf`` on invalid rows); with
      ``return_status``, ``(volume, status)`` where status is
      ``INVALID_INPUT`` on invalid rows, ``DEGENERATE`` (volume ``-inf``, no value) where
      Qhull failed on a full-dimensional W, else 0.
    Raises:
      ValueError: exact cones (no finite generator set), bad shapes, or a
        Minkowski sum too large to enumerate.
      RuntimeError: Qhull failed on a grasp's full-dimensional W (without
        ``return_status``; the message names the grasp).
    """
    points, normals, mask, batch_shape, m = _prepare(points, normals, model, mask)
    if not model.linearized:
        raise ValueError("gws_volume needs a linearized cone (cone=k); for exact cones use "
                         "gws_volume_mc")
    P = np.asarray(points, np.float64).reshape(-1, m, 3)
    N = np.asarray(normals, np.float64).reshape(-1, m, 3)
    M = np.asarray(mask).reshape(-1, m)
    mu = np.broadcast_to(np.asarray(model.friction, np.float64), batch_shape + (m,)).reshape(-1, m)
    out = np.empty(len(P))
    status = np.zeros(len(P), np.int32)
    for b in range(len(P)):
        used = M[b]
        ok = (used.any() and np.all(np.isfinite(P[b][used])) and np.all(np.isfinite(N[b][used]))
              and np.all(np.linalg.norm(N[b][used], axis=1) > 0))
        if not ok:
            out[b], status[b] = -np.inf, int(Status.INVALID_INPUT)
            continue
        mdl = model.replace(friction=mu[b][used])
        sets = _generator_sets(P[b][used], N[b][used], mdl)
        vol = _hull_volume(_wrench_space_points(sets, model.norm))
        if vol is None:
            if not return_status:
                raise RuntimeError(f"gws_volume: Qhull failed on grasp {b} (a full-dimensional "
                                   "wrench space); pass return_status=True for per-grasp "
                                   "statuses")
            out[b], status[b] = -np.inf, int(Status.DEGENERATE)
            continue
        out[b] = vol
    if return_status:
        return out.reshape(batch_shape), status.reshape(batch_shape)
    return out.reshape(batch_shape)


class VolumeEstimate(NamedTuple):
    """Monte Carlo GWS volume (see :func:`gws_volume_mc`).

    Attributes:
      value: (...) unbiased estimate of vol(W).
      std_error: (...) its standard error (from the antithetic pair means).
      status: (...) int32 OR of the ray-shooting solves' :class:`gqjax.Status`
        flags (INVALID_INPUT for invalid rows; MAX_ITERATIONS/CAPACITY/
        DEGENERATE say a radius is only a bound).
    """

    value: jax.Array
    std_error: jax.Array
    status: jax.Array


def _e1_task(dtype) -> TaskSupport:
    # K = {e_1}: h_K(v) = v_1, so max{r : r e_1 in W'} is W's radial function.
    return TaskSupport("polytope", jnp.eye(1, 6, dtype=dtype))


def _householder(u):
    """Orthogonal symmetric H with ``H u = e_1`` (u unit)."""
    e1 = jax.nn.one_hot(0, u.shape[0], dtype=u.dtype)
    v = u - e1
    vv = dot(v, v)
    return jnp.eye(u.shape[0], dtype=u.dtype) - jnp.where(
        vv > 0, 2.0 / jnp.where(vv > 0, vv, 1.0), 0.0) * jnp.outer(v, v)


def _radial_sets(sets, mask, directions, norm):
    """Per (grasp, direction) generator sets of ``H_u (W - c)`` and the centre c.

    Args:
      sets: (b, m, k, 6) primitive wrenches; mask: (b, m) contacts in use.
      directions: (D, 6) unit directions.
    Returns:
      ``(rows (b*D, m, k', 6), rmask (b*D, m, k'))``: Minkowski summands (one
      summand holding every point for L1) of the shifted, rotated W.
    """
    b, m, k, _ = sets.shape
    dt = sets.dtype
    mk = jnp.broadcast_to(mask[:, :, None], (b, m, k))
    if norm == "linf0":
        sets = jnp.concatenate([sets, jnp.zeros((b, m, 1, 6), dt)], axis=2)
        mk = jnp.concatenate([mk, mask[:, :, None]], axis=2)
    w = mk.astype(dt)
    if norm == "l1":
        pts = sets.reshape(b, 1, -1, 6)
        pm = mk.reshape(b, 1, -1)
        c = jnp.sum(pts * pm[..., None], axis=2)[:, 0] / jnp.maximum(jnp.sum(pm, -1), 1)
        shifted = pts - c[:, None, None, :]
        smask = pm
    else:
        # The centre of a Minkowski sum of polytopes: sum of the summands'
        # vertex means (each in its summand's relative interior).
        cnt = jnp.maximum(jnp.sum(w, axis=2), 1.0)                    # (b, m)
        means = jnp.sum(sets * w[..., None], axis=2) / cnt[..., None]  # (b, m, 6)
        used = jnp.maximum(jnp.sum(mask, axis=1), 1)[:, None, None]
        shifted = sets - jnp.sum(means * mask[..., None], axis=1)[:, None, None, :] / used
        shifted = jnp.where(mask[:, :, None, None], shifted, 0.0)
        smask = mk
    H = jax.vmap(_householder)(directions)                             # (D, 6, 6)
    rot = jnp.einsum("dij,bmkj->bdmki", H, shifted)
    R = b * directions.shape[0]
    rows = rot.reshape((R,) + shifted.shape[1:])
    rmask = jnp.broadcast_to(smask[:, None], (b, directions.shape[0]) + smask.shape[1:])
    return rows, rmask.reshape((R,) + smask.shape[1:])


def _radial_core(points, normals, mask, model, directions, params, *, rc, backend):
    """Radial function of every grasp's W about its centre, in every direction.

    Args:
      points, normals: (b, m, 3); mask: (b, m); model: the batched
        :meth:`GraspModel.per_grasp`; directions: (D, 6) unit vectors.
    Returns:
      ``(valid (b,), rho (b, D), status (b, D))``: ``rho[g, d] = max{t : c_g +
      t u_d in W_g}`` from the engine (task set ``{e_1}`` on ``H_u (W - c)``).
    """
    from gqjax.wrench.support import MinkowskiOracle, PointSetOracle

    norm = model.norm

    def gens(p, n, mk, mdl):
        valid, p, n = _sanitize(p, n, mk)
        mdl = mdl.with_friction(jnp.where(valid, mdl.friction, 0.5))
        basis = wrench_lib.contact_basis(p, n, mdl)
        rim = wrench_lib.rim_coefficients(mdl, basis.dtype)
        return valid, jnp.einsum("jr,irc->ijc", rim, basis)

    valid, sets = jax.vmap(gens)(points, normals, mask, model)        # (b,), (b, m, k', 6)
    rows, rmask = _radial_sets(jax.lax.stop_gradient(sets), mask, directions, norm)
    if norm == "l1":
        oracles = PointSetOracle(rows[:, 0], rmask[:, 0])
    else:
        oracles = MinkowskiOracle(rows, rmask)
    sol = engine.solve(oracles, rc, _e1_task(rows.dtype), backend=backend, params=params)
    b, D = points.shape[0], directions.shape[0]
    return valid, sol.quality.value.reshape(b, D), sol.quality.status.reshape(b, D)


_radial_batched = jax.jit(_radial_core, static_argnames=("rc", "backend"))


@jax.jit
def _volume_from_radii(valid, rho, st):
    """Volume estimate, standard error and status from (b, D) radii (pairs u, -u)."""
    # The centre is interior for a full-dimensional W; a flat W (radius 0 or
    # not positive) has zero volume.
    rho = jnp.where(jnp.isfinite(rho) & (rho > 0), rho, 0.0)
    samples = UNIT_BALL_VOLUME_6 * rho ** 6
    pairs = 0.5 * (samples[:, 0::2] + samples[:, 1::2])                 # antithetic (u, -u)
    npairs = pairs.shape[1]
    est = jnp.mean(pairs, axis=1)
    var = jnp.sum((pairs - est[:, None]) ** 2, axis=1) / (npairs - 1)
    se = jnp.sqrt(var / npairs)
    keep = ~(int(Status.NOT_FORCE_CLOSURE) | int(Status.CONVERGED))
    status = jax.lax.reduce(st & keep, np.int32(0), jax.lax.bitwise_or, (1,))
    status = status | jnp.where(jnp.all((st & int(Status.CONVERGED)) > 0, axis=1),
                                int(Status.CONVERGED), 0)
    inv = int(Status.INVALID_INPUT)
    return (jnp.where(valid, est, -jnp.inf), jnp.where(valid, se, jnp.inf),
            jnp.where(valid, status, inv).astype(jnp.int32))


def _directions(key, num_directions, dtype):
    half = jax.random.normal(key, (num_directions // 2, 6), dtype)
    half = half / jnp.sqrt(jnp.sum(half ** 2, axis=1, keepdims=True))
    return jnp.stack([half, -half], axis=1).reshape(num_directions, 6)


def gws_volume_mc(points, normals, model: GraspModel, key, *, num_directions: int = 256,
                  mask=None, config: Optional[Config] = None,
                  chunk_size: Optional[int] = None) -> VolumeEstimate:
    """Monte Carlo estimate of the 6-D volume of W on the accelerator.

    What it computes: with c an interior point of W (the mean of the
    primitive wrenches; for Minkowski sums the sum of the summands' means)
    and ``rho(u) = max{t : c + t u in W}`` the radial function,

        vol(W) = vol(B^6) * E_u[rho(u)^6],   u uniform on the unit sphere,

    so the mean of ``vol(B^6) rho(u)^6`` over ``num_directions`` random
    directions (antithetic pairs u, -u) is an unbiased estimate; its standard
    error comes from the spread of the pair means.  Each ``rho(u)`` is exact:
    the engine's hull growth with the task set ``K = {e_1}`` on ``H_u (W -
    c)``, ``H_u`` the Householder reflection taking u to ``e_1`` (one solve
    per direction).  It is neither a lower nor an upper bound; increase
    ``num_directions`` (error ~ 1/sqrt(num_directions)) for precision.  The
    same key gives the same directions for every grasp (common random
    numbers, so grasps compare with less noise), and a row's estimate does
    not depend on the rest of the batch.

    Args:
      points, normals, model, mask: as :func:`gws_volume` (linearized cones).
      key: ``jax.random`` key for the directions.
      num_directions: even number of directions (>= 4).
      config: :class:`gqjax.Config` for the ray-shooting solves.
      chunk_size: grasps per chunk (each grasp costs ``num_directions``
        solves).
    Returns:
      :class:`VolumeEstimate`.
    Raises:
      ValueError: exact cones, bad shapes, or an odd/too small
        ``num_directions``.
    """
    if (not isinstance(num_directions, (int, np.integer)) or num_directions < 4
            or num_directions % 2):
        raise ValueError(f"num_directions must be an even int >= 4, got {num_directions!r}")
    points, normals, mask, batch_shape, m = _prepare(points, normals, model, mask)
    if not model.linearized:
        raise ValueError("gws_volume_mc needs a linearized cone (cone=k)")
    dtype = points.dtype
    directions = _directions(key, num_directions, dtype)
    k = model.edges
    gens = model.generator_count(m)
    cfg = config or Config()
    rc = cfg.resolve(dtype, exact=False, generators=gens)
    B = int(np.prod(batch_shape, dtype=np.int64))
    flat = (points.reshape(B, m, 3), normals.reshape(B, m, 3), mask.reshape(B, m),
            model.per_grasp(batch_shape, m, dtype))

    be, rc_static, params = engine.call_args(rc, summands=0 if model.norm == "l1" else m,
                                                task_kind="polytope")

    def fn(p, n, mk, mdl):
        return _volume_from_radii(*_radial_batched(
            p, n, mk, mdl, directions, params, rc=rc_static, backend=be))

    per_grasp = (num_directions * engine.working_set_bytes(rc, be, 4 * m)
                 + num_directions * m * (k + 1) * 48)
    est, se, st = engine.run_chunked(fn, flat, B, chunk_size=chunk_size,
                                     bytes_per_grasp=per_grasp)
    return VolumeEstimate(est.reshape(batch_shape), se.reshape(batch_shape),
                          st.reshape(batch_shape))
