"""Object wrench space and grasp quality against a task wrench set (seed 000 Section 6).

Seed 000 (Liu & Carpin 2016) Section 4.2 defines, after Pollard and
Strandberg & Wahlberg, the object wrench space (OWS, Eq. 6): the wrenches
``[e, s (v - c) x e]`` of unit-length forces ``e`` inside the friction cone at
every mesh vertex ``v``, and the metric (Eq. 7)

    Q_OWS = max{r > 0 : r * OWS subset GWS}.

Section 6 (PQHOWS) computes it by growing a partial hull of the GWS, always
expanding the facet that limits the inflation factor.  This module runs the
same idea on the engine's support-function hull growth
(:mod:`gqjax.hull_growth`): for any convex task set K given by its support
function ``h_K``,

    Q = max{r : r K subset W} = min_u h_W(u) / h_K(u),

and the hull growth ranks facets by ``offset / h_K(normal)`` (seed 000 Eq. 8
with ``h_K(n) = max_i v_i . n`` for a polytope, i.e. the facet's smallest
inflation factor over the OWS vertices).  The same engine therefore serves

* :func:`ows_quality`: K a polytope given by its vertices (the OWS from
  :func:`object_wrench_space`, or any task wrench space, seed 000 Section 8);
* :func:`ellipsoid_task_quality`: K an ellipsoid ``{L z : |z| <= 1}`` with
  ``A = L L^T``, ``h_K(u) = sqrt(u^T A u)`` (A = I is Ferrari-Canny);
* :func:`borst_ellipsoid`: Borst et al.'s approximation of the OWS by its
  minimum-volume enclosing ellipsoid (the approximate method seed 000
  Section 7.2 compares against).

Layout: the OWS construction, its disk cache and the ellipsoid fit are host
code (numpy, scipy Qhull, trimesh, file I/O) and never traced; the quality
functions validate in Python and then call one jitted batched core.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import tempfile
import warnings
from pathlib import Path
from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults, engine
from gqjax.geometry import mesh as contacts
from gqjax.metrics import gws as metrics
from gqjax.wrench import checks as validation
from gqjax.linalg_small import dot, matvec
from gqjax.wrench.model import GraspModel
from gqjax.engine import Config, Quality, Status
from gqjax.wrench.support import TaskSupport

__all__ = [
    "OWS_CACHE_ENV",
    "borst_ellipsoid",
    "ellipsoid_task_quality",
    "object_wrench_space",
    "object_wrench_space_points",
    "ows_cache_dir",
    "ows_quality",
]

# Environment variable naming the OWS cache directory (overridden by the
# ``cache_dir`` argument; default ``$XDG_CACHE_HOME/gqjax`` or ~/.cache/gqjax).
OWS_CACHE_ENV = "GQJAX_CACHE_DIR"
# Bumped whenever the OWS construction changes, so stale cache files are
# never read back.
_OWS_CACHE_VERSION = 1

# Two face normals at one vertex that agree to this many decimals are the
# same friction cone (coplanar triangles of one flat face); deduplicating them
# only saves Qhull time, it cannot change the hull.
_NORMAL_DEDUP_DECIMALS = 9

# A task matrix A counts as symmetric when |A - A^T| <= this times max|A|,
# and as positive semidefinite when its smallest eigenvalue is >= -this times
# its largest.  Both are rounding-level for a 6x6 float64 matrix.
_TASK_MATRIX_RTOL = 1e-9

# Khachiyan / Todd-Yildirim stopping rule for the minimum-volume enclosing
# ellipsoid: every point satisfies x^T A^-1 x <= 1 + tol and every support
# point >= 1 - tol.  1e-7 puts the ellipsoid's support function within about
# 1e-7 of the exact MVEE's, far below the approximation error being measured.
MVEE_TOL = 1e-7
MVEE_MAX_ITERS = 200_000


# ---------------------------------------------------------------------------
# Object wrench space (host code)
# ---------------------------------------------------------------------------

def _tangent_frames(n: np.ndarray):
    """numpy twin of :func:`gqjax.wrench.model.tangent_frame` for (N, 3) unit normals."""
    k = np.argmin(np.abs(n), axis=1)
    e = np.eye(3)[k]
    t1 = e - np.sum(e * n, axis=1, keepdims=True) * n
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return t1, t2


def _contact_cones(tm, normals: str):
    """Points and inward unit normals whose friction cones make up the OWS."""
    vertices = np.asarray(tm.vertices, dtype=np.float64)
    if normals == "face":
        # Eq. 6 ranges over the corners v_{j,c} of every triangle j: a force
        # anywhere on triangle j lies in that triangle's cone, and its wrench
        # is linear in the point, so the triangle's corners with the face
        # normal span it exactly ("the computation can be limited to the
        # vertices").  A vertex therefore carries one cone per distinct
        # adjacent face normal.
        faces = np.asarray(tm.faces, dtype=np.int64)
        fn = np.asarray(tm.face_normals, dtype=np.float64)
        idx = faces.reshape(-1)
        nrm = -np.repeat(fn, 3, axis=0)
    else:
        idx = np.arange(len(vertices))
        nrm = -np.asarray(tm.vertex_normals, dtype=np.float64)
    length = np.linalg.norm(nrm, axis=1)
    ok = np.isfinite(length) & (length > 0.5)
    if not np.all(ok):
        warnings.warn(f"dropping {int(np.sum(~ok))} mesh {normals} normals that are zero or "
                      "not finite (degenerate faces or unreferenced vertices)", UserWarning,
                      stacklevel=3)
    idx, nrm = idx[ok], nrm[ok] / length[ok, None]
    if len(idx) == 0:
        raise ValueError("the mesh has no usable normals")
    key = np.concatenate([idx[:, None].astype(np.float64),
                          np.round(nrm, _NORMAL_DEDUP_DECIMALS)], axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    first = np.sort(first)
    return vertices[idx[first]], nrm[first]


def _unit_cone_forces(n: np.ndarray, mu: float, cone_samples: int) -> np.ndarray:
    """(N, cone_samples + 1, 3) unit force directions in each friction cone.

    ``cone_samples`` directions on the cone's boundary, ``(n + mu (cos a t1 +
    sin a t2)) / sqrt(1 + mu^2)``, plus the axis ``n``.  Eq. 6 takes unit-length
    forces ``e`` (not unit normal force as the GWS does): a disturbance is a
    force of given magnitude, whatever its direction.  The unit vectors of a
    cone form a spherical cap whose every point is extreme, so the rim alone
    would miss the cap's bulge; the axis is its apex.  Both are inscribed, so
    the sampled OWS lies inside the exact one.
    """
    t1, t2 = _tangent_frames(n)
    a = 2.0 * np.pi * np.arange(cone_samples) / cone_samples
    rim = (n[:, None, :] + mu * (np.cos(a)[None, :, None] * t1[:, None, :]
                                 + np.sin(a)[None, :, None] * t2[:, None, :]))
    rim /= np.sqrt(1.0 + mu * mu)
    return np.concatenate([rim, n[:, None, :]], axis=1)


def _check_friction(friction) -> float:
    try:
        mu = float(friction)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"friction must be a positive scalar, got {friction!r}") from exc
    if not np.isfinite(mu) or mu <= 0:
        raise ValueError(f"friction must be a finite number > 0, got {friction!r}")
    return mu


def _resolve_frame(tm, center, torque_scale):
    if center is None:
        c = contacts.center_of_mass(tm)  # warns (centroid) on non-watertight meshes
    else:
        c = np.asarray(center, dtype=np.float64)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"center must be a finite (3,) point, got {center!r}")
    if isinstance(torque_scale, str):
        if torque_scale != "radius":
            raise ValueError(f"torque_scale must be a positive float or 'radius', "
                             f"got {torque_scale!r}")
        s = contacts.radius_torque_scale(np.asarray(tm.vertices, dtype=np.float64), c)
    else:
        try:
            s = float(torque_scale)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"torque_scale must be a positive float or 'radius', "
                             f"got {torque_scale!r}") from exc
        if not np.isfinite(s) or s <= 0:
            raise ValueError(f"torque_scale must be a finite number > 0, got {torque_scale!r}")
    return c, s


def _check_options(cone_samples, normals):
    if (not isinstance(cone_samples, (int, np.integer)) or isinstance(cone_samples, bool)
            or cone_samples < 3):
        raise ValueError(f"cone_samples must be an int >= 3, got {cone_samples!r}")
    if normals not in ("face", "vertex"):
        raise ValueError(f"normals must be 'face' or 'vertex', got {normals!r}")
    return int(cone_samples)


def object_wrench_space_points(mesh, friction, *, center=None, torque_scale=1.0,
                               cone_samples: int = 8, normals: str = "face") -> np.ndarray:
    """Every sampled wrench of Eq. 6 (before the hull), host code.

    Args: as :func:`object_wrench_space`.
    Returns:
      (P, 6) float64 wrenches ``[e, s (v - c) x e]``, ``cone_samples + 1`` per
      (vertex, cone) pair.
    """
    mu = _check_friction(friction)
    cone_samples = _check_options(cone_samples, normals)
    tm = contacts.load_mesh(mesh)
    c, s = _resolve_frame(tm, center, torque_scale)
    return _ows_points(tm, mu, c, s, cone_samples, normals)


def _ows_points(tm, mu, c, s, cone_samples, normals):
    v, n = _contact_cones(tm, normals)
    e = _unit_cone_forces(n, mu, cone_samples)                       # (N, k+1, 3)
    r = (v - c)[:, None, :]
    w = np.concatenate([e, s * np.cross(r, e)], axis=-1)
    return np.ascontiguousarray(w.reshape(-1, 6))


def _hull_vertices(points: np.ndarray) -> np.ndarray:
    """Indices of the hull vertices, via Qhull (scipy)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return np.sort(ConvexHull(points).vertices)
    except QhullError as first:
        # Flat mesh faces give many exactly coplanar wrenches; Qhull's facet
        # merging can then fail ("wide merge", QH6271).  Joggling the input
        # (option QJ, perturbations ~1e-11 of the extent) avoids merging; the
        # indices still refer to the exact points, and a near-coplanar point
        # reported as a vertex is harmless (it lies in the hull).
        try:
            return np.sort(ConvexHull(points, qhull_options="QJ").vertices)
        except QhullError as exc:
            raise ValueError(
                "Qhull could not build the object wrench space's hull (it is probably "
                "lower-dimensional, e.g. a degenerate mesh); Qhull said: "
                f"{str(first).splitlines()[0]}") from exc


def ows_cache_dir(cache_dir=None) -> Path:
    """The OWS cache directory: ``cache_dir``, ``$GQJAX_CACHE_DIR``, or the user cache."""
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get(OWS_CACHE_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "gqjax"


def _cache_key(tm, mu, c, s, cone_samples, normals) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(tm.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(tm.faces, dtype=np.int64).tobytes())
    params = {"version": _OWS_CACHE_VERSION, "friction": repr(mu), "torque_scale": repr(s),
              "center": [repr(float(x)) for x in c], "cone_samples": cone_samples,
              "normals": normals}
    h.update(json.dumps(params, sort_keys=True).encode())
    return h.hexdigest()


def _cache_load(path: Path) -> Optional[np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            v = np.array(data["vertices"], dtype=np.float64)
    except (OSError, KeyError, ValueError):
        return None
    if v.ndim != 2 or v.shape[1] != 6 or len(v) == 0 or not np.all(np.isfinite(v)):
        return None
    return v


def _cache_store(path: Path, vertices: np.ndarray, meta: dict) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".ows-", suffix=".npz")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, vertices=vertices, meta=np.array(json.dumps(meta)))
        os.replace(tmp, path)  # atomic: concurrent readers never see a partial file
    except OSError as exc:
        warnings.warn(f"could not write the OWS cache file {path}: {exc}", UserWarning,
                      stacklevel=3)


def object_wrench_space(mesh, friction, *, center=None, torque_scale=1.0,
                        cone_samples: int = 8, normals: str = "face", cache: bool = True,
                        cache_dir=None) -> np.ndarray:
    """Vertices of the convex hull of the object wrench space (seed 000 Eq. 6).

    For every mesh vertex ``v`` and friction cone there, the wrenches
    ``[e, s (v - c) x e]`` of unit-length forces ``e`` in the cone (the cone's
    axis ``n`` plus ``cone_samples`` directions on its boundary, see
    :func:`_unit_cone_forces`); their convex hull is computed with Qhull once
    and its vertices returned (by Theorem 1 of seed 000 the hull gives the
    same ``Q_OWS`` as the OWS itself).

    Args:
      mesh: a ``trimesh.Trimesh`` or a mesh file path (loaded with trimesh).
      friction: friction coefficient ``mu > 0`` of the disturbance forces.
      center: torque reference ``c`` (3,); None uses the mesh's centre of mass
        (the vertex centroid, with a ``UserWarning``, for non-watertight
        meshes).  Must match the ``GraspModel.center`` used for the grasps.
      torque_scale: ``s`` (positive float) or ``"radius"`` (``1/max|v - c|``);
        must match ``GraspModel.torque_scale``.
      cone_samples: boundary directions per cone (>= 3).
      normals: ``"face"`` (default): one cone per distinct adjacent face normal
        at every vertex, which Eq. 6's indexing over triangle corners
        describes and which is exact for the triangulated surface; or
        ``"vertex"``: one cone per vertex about trimesh's averaged vertex
        normal (fewer wrenches, an approximation for smooth objects).  Face
        winding must be outward (inward normals are their negation).
      cache: read/write the result in the cache directory.
      cache_dir: cache directory (default :func:`ows_cache_dir`); the file name
        is the SHA-256 of the mesh's vertices and faces and of every parameter.
    Returns:
      (V, 6) float64 hull vertices, in increasing order of sample index.
    Raises:
      ValueError: bad parameters, a mesh without usable normals, or an OWS
        Qhull cannot triangulate (lower-dimensional).
    """
    mu = _check_friction(friction)
    cone_samples = _check_options(cone_samples, normals)
    tm = contacts.load_mesh(mesh)
    c, s = _resolve_frame(tm, center, torque_scale)
    path = None
    if cache:
        key = _cache_key(tm, mu, c, s, cone_samples, normals)
        path = ows_cache_dir(cache_dir) / f"ows-{key}.npz"
        hit = _cache_load(path) if path.exists() else None
        if hit is not None:
            return hit
    points = _ows_points(tm, mu, c, s, cone_samples, normals)
    vertices = np.ascontiguousarray(points[_hull_vertices(points)])
    if path is not None:
        meta = {"friction": mu, "torque_scale": s, "center": c.tolist(),
                "cone_samples": cone_samples, "normals": normals, "points": int(len(points)),
                "version": _OWS_CACHE_VERSION}
        _cache_store(path, vertices, meta)
    return vertices


# ---------------------------------------------------------------------------
# Borst et al.: the OWS's minimum-volume enclosing ellipsoid (host code)
# ---------------------------------------------------------------------------

def borst_ellipsoid(points, *, tol: float = MVEE_TOL, max_iters: int = MVEE_MAX_ITERS
                    ) -> np.ndarray:
    """Origin-centred minimum-volume enclosing ellipsoid of a point set.

    Borst, Fischer & Hirzinger (2004) approximate the OWS by an enclosing
    ellipsoid and map it to a ball with a linear map (seed 000 [18]); a
    linear map fixes the origin, so the ellipsoid is centred at the origin:
    ``E = {x : x^T A^-1 x <= 1} = {L z : |z| <= 1}``, ``A = L L^T``, whose
    support function is ``sqrt(u^T A u)`` (pass A to
    :func:`ellipsoid_task_quality`).  Being enclosing, E gives a quality
    ``<= Q_OWS``.

    The centred MVEE's dual is ``max log det X(w)``, ``X(w) = sum_i w_i p_i
    p_i^T`` over the simplex, with ``A = d X(w*)``; it is solved by Khachiyan's
    algorithm with Todd & Yildirim's away steps (linear convergence), written
    here because neither scipy nor another well-kept Python library offers an
    MVEE.  A is finally scaled so that every point is inside exactly.

    Args:
      points: (n, d) float array spanning R^d (e.g. OWS hull vertices).
      tol: relative optimality tolerance (see ``MVEE_TOL``).
      max_iters: iteration limit; on reaching it the (still enclosing, not
        quite minimal) ellipsoid is returned with a ``RuntimeWarning``.
    Returns:
      (d, d) symmetric positive definite float64 ``A``.
    Raises:
      ValueError: bad array, or points that do not span R^d.
    """
    P = validation.check_numpy_wrenches(points, name="points")
    n, d = P.shape
    if np.linalg.matrix_rank(P) < d:
        raise ValueError(f"the points span fewer than {d} dimensions: no enclosing "
                         "ellipsoid with non-empty interior")
    w = np.full(n, 1.0 / n)
    converged = False
    for _ in range(max_iters):
        X = (P * w[:, None]).T @ P
        kappa = np.einsum("ij,ji->i", P, np.linalg.solve(X, P.T))
        jp = int(np.argmax(kappa))
        support = w > 0
        jm = int(np.flatnonzero(support)[np.argmin(kappa[support])])
        gain_up = kappa[jp] / d - 1.0
        gain_away = 1.0 - kappa[jm] / d
        if max(gain_up, gain_away) <= tol:
            converged = True
            break
        if gain_up >= gain_away:
            j, k = jp, kappa[jp]
            tau = (k - d) / (d * (k - 1.0))
        else:
            j, k = jm, kappa[jm]
            drop = -w[j] / (1.0 - w[j]) if w[j] < 1.0 else -np.inf
            tau = max((k - d) / (d * (k - 1.0)), drop) if k > 1.0 else drop
        w *= 1.0 - tau
        w[j] += tau
        w[w < 0] = 0.0  # a full drop step leaves -0 or tiny negatives
    if not converged:
        warnings.warn(f"borst_ellipsoid: no convergence to tol={tol} in {max_iters} "
                      "iterations; the ellipsoid encloses the points but is not minimal",
                      RuntimeWarning, stacklevel=2)
    X = (P * w[:, None]).T @ P
    A = d * X
    A = 0.5 * (A + A.T)
    inside = np.einsum("ij,ji->i", P, np.linalg.solve(A, P.T))
    return A * max(1.0, float(np.max(inside)))


# ---------------------------------------------------------------------------
# Task-set quality on the engine
# ---------------------------------------------------------------------------



@functools.partial(jax.jit, static_argnames=("rc", "kind", "backend"))
def _task_batched(points, normals, mask, model, task_data, params, *, rc, kind, backend):
    task = TaskSupport(kind, jax.lax.stop_gradient(task_data))
    q, _ = metrics.contact_quality(points, normals, mask, model, rc, task=task,
                                   backend=backend, params=params)
    return q


def _task_quality(points, normals, model, task_data, kind, *, mask, tol, max_iters, config,
                  chunk_size, progress) -> Quality:
    """Shared driver of :func:`ows_quality` and :func:`ellipsoid_task_quality`."""
    b = metrics.prepare_contacts(points, normals, model, mask=mask, tol=tol,
                                 max_iters=max_iters, config=config)
    dtype = b.flat[0].dtype
    task_data = jnp.asarray(task_data, dtype)

    m = b.flat[0].shape[1]

    def make_fn(rc):
        be, rc_static, params = engine.call_args(rc, contacts=m, norm=model.norm,
                                                    task_kind=kind)

        def fn(p, n, mk, mdl):
            return _task_batched(p, n, mk, mdl, task_data, params, rc=rc_static, kind=kind,
                                 backend=be)
        return fn

    # Budget for the new facets' task scores (horizon x task rows) in case XLA
    # materialises them instead of fusing the max.
    rows = task_data.shape[0]

    def bytes_per_grasp(rc):
        be = engine.backend_for(rc.backend, contacts=m)
        return engine.working_set_bytes(rc, be, b.label_bytes) + rc.horizon * rows * dtype.itemsize

    out = engine.solve_with_retry(
        make_fn, b.config, b.resolve, b.flat, b.size, chunk_size=chunk_size,
        bytes_per_grasp=bytes_per_grasp,
        progress=progress, retries=b.config.capacity_retries, growth=defaults.CAPACITY_GROWTH,
        capacity_flag=int(Status.CAPACITY),
        reserved_bytes=engine.reserved_bytes(
            engine.backend_for(b.config.backend, contacts=m)))
    return metrics._reshape(out, b.batch_shape)


def _check_task_vertices(task_vertices):
    arr = validation.check_points(task_vertices, name="task_vertices")
    if arr.ndim != 2:
        raise ValueError(f"task_vertices must have shape (V, 6), got {tuple(arr.shape)}")
    if not engine.is_traced(arr):
        a = np.asarray(arr)
        if not np.all(np.isfinite(a)):
            raise ValueError("task_vertices contain NaN or inf")
        if not np.any(a != 0):
            raise ValueError("task_vertices are all zero: K = {0} fits any grasp at any scale")
    return arr


def ows_quality(points, normals, model: GraspModel, task_vertices, *, mask=None, tol=None,
                max_iters=None, config: Optional[Config] = None,
                chunk_size: Optional[int] = None,
                progress: Optional[Callable[[int, int], None]] = None) -> Quality:
    """``Q = max{r : r conv(task_vertices) subset W}`` for contact grasps (seed 000 Eq. 7).

    With ``task_vertices = object_wrench_space(...)`` this is Strandberg &
    Wahlberg's Q_OWS, which seed 000 computes with PQHOWS; any polytope task
    wrench space works the same way (seed 000 Section 8).  The engine grows
    the partial hull of the GWS W ranking facets by ``offset / h_K(normal)``
    with ``h_K(n) = max_j v_j . n``, i.e. the facet's smallest inflation
    factor of Eq. 8 over all vertices at once, so Eq. 9's minimum is reached
    without the complete hull; the hull growth needs ``y_K`` (the maximising
    vertex) for the optimum's foot point and gradient.

    Sign convention: Eq. 7 compares OWS itself with the GWS, as written in the
    seed (and the C++ reference).  A grasp resisting a disturbance wrench w
    must apply -w (the minus sign in the seed's f* formula); for that reading
    pass ``-task_vertices``.

    Args:
      points: (..., m, 3) contact points.
      normals: (..., m, 3) inward contact normals.
      model: :class:`gqjax.GraspModel`; its centre and torque scale must be
        the ones the task wrenches were built with.
      task_vertices: (V, 6) points whose convex hull is K (extra interior
        points are harmless), shared by the batch; K is held constant (no
        gradient flows into it).
      mask, tol, max_iters, config, chunk_size, progress: as
        :func:`gqjax.ferrari_canny`.
    Returns:
      :class:`gqjax.Quality` with the batch shape ``...``; ``value = lower``
      certified.  Where Q is undefined (origin not strictly inside W)
      ``force_closure`` is False, ``NOT_FORCE_CLOSURE`` is set and ``value``
      is the signed Ferrari-Canny distance ``-dist(0, W) <= 0``, not a Q_OWS.
    Raises:
      ValueError: as :func:`gqjax.ferrari_canny`, and for task vertices that
        are not a finite (V, 6) array or are all zero.
    """
    V = _check_task_vertices(task_vertices)
    return _task_quality(points, normals, model, V, "polytope", mask=mask, tol=tol,
                         max_iters=max_iters, config=config, chunk_size=chunk_size,
                         progress=progress)


def _check_task_matrix(A):
    arr = validation._as_float_array(A, "A")
    if arr.shape != (6, 6):
        raise ValueError(f"A must have shape (6, 6), got {tuple(arr.shape)}")
    if engine.is_traced(arr):
        return 0.5 * (arr + arr.T)
    a = np.asarray(arr, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError("A contains NaN or inf")
    big = float(np.max(np.abs(a)))
    if big == 0:
        raise ValueError("A is zero: the task set {0} fits any grasp at any scale")
    if float(np.max(np.abs(a - a.T))) > _TASK_MATRIX_RTOL * big:
        raise ValueError("A must be symmetric (h_K(u) = sqrt(u^T A u))")
    sym = 0.5 * (a + a.T)
    eig = np.linalg.eigvalsh(sym)
    if eig[0] < -_TASK_MATRIX_RTOL * eig[-1]:
        raise ValueError(f"A must be positive semidefinite, its smallest eigenvalue is {eig[0]:.3g}")
    return jnp.asarray(sym, arr.dtype)


def ellipsoid_task_quality(points, normals, model: GraspModel, A, *, mask=None, tol=None,
                           max_iters=None, config: Optional[Config] = None,
                           chunk_size: Optional[int] = None,
                           progress: Optional[Callable[[int, int], None]] = None) -> Quality:
    """``Q = max{r : r E subset W}`` for the ellipsoid ``E = {L z : |z| <= 1}``, ``A = L L^T``.

    ``h_E(u) = sqrt(u^T A u)`` with maximiser ``A u / h_E(u)``.  ``A = I`` is
    the unit ball, i.e. Ferrari-Canny (:func:`gqjax.ferrari_canny`);
    ``A = borst_ellipsoid(ows_vertices)`` is Borst et al.'s approximation of
    Q_OWS, solved here by partial hull growth (seed 000 Section 7.2's
    "ellipsoid + PQHGWS"; the "ellipsoid + QuickHull" variant maps W by
    ``L^-1`` and takes the inradius of the complete hull, same value).

    Args:
      points, normals, model, mask, tol, max_iters, config, chunk_size,
        progress: as :func:`ows_quality`.
      A: (6, 6) symmetric positive semidefinite matrix (a singular A is a
        flat ellipsoid, which is allowed).
    Returns:
      :class:`gqjax.Quality`, flagged as in :func:`ows_quality`.
    Raises:
      ValueError: as :func:`gqjax.ferrari_canny`, and for an A that is not a
        finite symmetric PSD non-zero (6, 6) matrix.
    """
    A = _check_task_matrix(A)
    return _task_quality(points, normals, model, A, "ellipsoid", mask=mask, tol=tol,
                         max_iters=max_iters, config=config, chunk_size=chunk_size,
                         progress=progress)
