"""Objects for the common-grasp search: k contact candidates with inward normals.

Seed 003 (Sintov, Menassa & Shapiro, 3D-OCOG) meshes every object to ``k``
vertices with a normal at each (Section 7.1: COMSOL meshes with k = 450), and
lets the user mark regions where no finger may go (Algorithm 8, step 3).  The
mug example (Figure 18) treats two *allowed* regions of one object as two
objects.  This module turns a mesh into those ``k`` candidates.

Two reductions are offered:

* ``"sample"`` (default): an area-weighted dense surface sample (trimesh),
  thinned to ``k`` well-spread points by farthest-point sampling, each with
  the normal of the face it lies on.  This mimics a uniform remesher such as
  the paper's COMSOL mesh: points are spread evenly and every normal is a
  true surface normal, also on boxes, where averaged vertex normals at edges
  and corners are meaningless contact normals.
* ``"decimate"``: the mesh's own vertices with area-weighted vertex normals;
  a mesh with more than ``k`` vertices is reduced by quadric decimation
  (``trimesh.Trimesh.simplify_quadric_decimation``, which needs the
  ``fast-simplification`` package); one with fewer is subdivided first.

Host code (numpy/trimesh); nothing here is traced.  Normals point INTO the
object (the gqjax convention; trimesh's point outward).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, Callable, Optional, Sequence, Union

import numpy as np

from gqjax.geometry import mesh as contacts

# Dense-sample size per requested point for the "sample" reduction: with 40
# candidates per kept point, farthest-point sampling spreads the k points to
# within a few percent of the ideal spacing (the spacing of a uniform mesh).
SAMPLES_PER_POINT = 40
# At least this many dense samples, so small k still see the whole surface.
MIN_DENSE_SAMPLES = 4000
# Decimation retries to land on exactly k vertices (each collapse removes
# about one vertex; boundary and non-manifold collapses make the count drift).
DECIMATE_RETRIES = 6


# ---------------------------------------------------------------------------
# Regions
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Box:
    """Axis-aligned box region ``lo <= p <= hi`` (object coordinates)."""

    lo: Sequence[float]
    hi: Sequence[float]

    def __call__(self, points: np.ndarray) -> np.ndarray:
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        return np.all((points >= lo) & (points <= hi), axis=-1)


@dataclasses.dataclass(frozen=True)
class Sphere:
    """Ball region ``|p - center| <= radius``."""

    center: Sequence[float]
    radius: float

    def __call__(self, points: np.ndarray) -> np.ndarray:
        c = np.asarray(self.center, float)
        return np.linalg.norm(points - c, axis=-1) <= float(self.radius)


@dataclasses.dataclass(frozen=True)
class HalfSpace:
    """Half-space region ``normal . p >= offset``."""

    normal: Sequence[float]
    offset: float

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return points @ np.asarray(self.normal, float) >= float(self.offset)


Region = Union[Box, Sphere, HalfSpace, Callable[[np.ndarray], np.ndarray]]


def region_mask(points: np.ndarray, allowed: Optional[Sequence[Region]] = None,
                forbidden: Optional[Sequence[Region]] = None) -> np.ndarray:
    """Which points a finger may touch.

    Args:
      points: (N, 3) object-frame points.
      allowed: regions of which a point must lie in at least one (None: all).
      forbidden: regions in none of which a point may lie.
    Returns:
      (N,) bool.
    """
    points = np.asarray(points, float)
    ok = np.ones(len(points), bool)
    if allowed is not None:
        inside = np.zeros(len(points), bool)
        for region in allowed:
            inside |= _apply(region, points)
        ok &= inside
    for region in forbidden or ():
        ok &= ~_apply(region, points)
    return ok


def _apply(region, points):
    if not callable(region):
        raise ValueError(f"a region must be Box, Sphere, HalfSpace or a callable, got "
                         f"{type(region).__name__}")
    mask = np.asarray(region(points))
    if mask.shape != (len(points),) or mask.dtype != bool:
        raise ValueError(f"region {region!r} must return an (N,) bool mask, got "
                         f"{mask.dtype} {mask.shape}")
    return mask


# ---------------------------------------------------------------------------
# Objects
# ---------------------------------------------------------------------------

@dataclasses.dataclass
class GraspObject:
    """One object (or one region of an object) of the common-grasp search.

    Args:
      mesh: a ``trimesh.Trimesh`` or a mesh path.
      name: label used in results and plots.
      allowed: regions fingers must touch (Figure 18a's red meshes), or None.
      forbidden: regions no finger may touch (Algorithm 8, step 3).
      center: torque reference: ``"com"`` (centre of mass; vertex centroid with
        a warning on non-watertight meshes), or a (3,) point.  Regions of one
        object keep the whole object's centre.
    """

    mesh: Any
    name: Optional[str] = None
    allowed: Optional[Sequence[Region]] = None
    forbidden: Optional[Sequence[Region]] = None
    center: Any = "com"


def as_object(item, index: int) -> GraspObject:
    """A :class:`GraspObject` from a GraspObject, a Trimesh or a path."""
    if isinstance(item, GraspObject):
        obj = item
    else:
        obj = GraspObject(mesh=item)
    mesh = contacts.load_mesh(obj.mesh)
    name = obj.name
    if name is None:
        src = obj.mesh if isinstance(obj.mesh, str) else getattr(obj.mesh, "metadata", {}).get(
            "file_name")
        name = str(src).rsplit("/", 1)[-1].rsplit(".", 1)[0] if src else f"object{index}"
    return dataclasses.replace(obj, mesh=mesh, name=name)


def regions_of(mesh, regions: Sequence[Region], name: str = "object",
               center: Any = "com") -> list:
    """Regions of one object as separate objects (the mug of Figure 18).

    Searching a common grasp of these objects finds one gripper configuration
    that can grasp the object in any of the regions (e.g. a mug by its handle
    or by its rim).  All regions share the whole object's torque centre.

    Args:
      mesh: the object's mesh (Trimesh or path).
      regions: one allowed region (or a tuple of regions) per pseudo-object.
      name: base name; pseudo-objects are named ``name/0``, ``name/1``, ...
      center: ``"com"`` or a (3,) point, shared by all regions.
    Returns:
      list of :class:`GraspObject`.
    """
    tm = contacts.load_mesh(mesh)
    c = contacts.center_of_mass(tm) if isinstance(center, str) and center == "com" else center
    out = []
    for i, region in enumerate(regions):
        allowed = tuple(region) if isinstance(region, (list, tuple)) else (region,)
        out.append(GraspObject(mesh=tm, name=f"{name}/{i}", allowed=allowed,
                               center=np.asarray(c, float)))
    return out


# ---------------------------------------------------------------------------
# Reduction to k candidate contacts
# ---------------------------------------------------------------------------

def farthest_points(points: np.ndarray, k: int, start: int = 0) -> np.ndarray:
    """Indices of ``k`` farthest-point-sampled rows of ``points``.

    Hand-written: neither trimesh nor scipy ship farthest-point sampling, and
    the greedy loop is a few vectorised numpy lines (O(k N)).

    Args:
      points: (N, 3).
      k: number to keep (<= N).
      start: index of the first point.
    Returns:
      (k,) int indices, in selection order.
    """
    n = len(points)
    k = min(int(k), n)
    chosen = np.empty(k, np.int64)
    chosen[0] = start
    d2 = np.sum((points - points[start]) ** 2, axis=1)
    for i in range(1, k):
        j = int(np.argmax(d2))
        chosen[i] = j
        d2 = np.minimum(d2, np.sum((points - points[j]) ** 2, axis=1))
    return chosen


def reduce_surface(obj: GraspObject, k: int, *, method: str = "sample", seed: int = 0):
    """``k`` candidate contacts with inward unit normals on an object.

    Args:
      obj: the object (mesh already loaded, see :func:`as_object`).
      k: number of candidates (the paper's mesh size).
      method: ``"sample"`` or ``"decimate"`` (module docstring).
      seed: seed of the dense surface sample.
    Returns:
      ``(points (k', 3), normals (k', 3))`` float64 with ``k' <= k`` (fewer
      only when the allowed region holds fewer candidates).
    Raises:
      ValueError: unknown method, ``k < 1``, or no candidate left in the
        allowed region.
    """
    if int(k) < 1:
        raise ValueError(f"vertices must be >= 1, got {k}")
    mesh = obj.mesh
    if method == "sample":
        pts, nrm = _reduce_sample(mesh, int(k), obj, seed)
    elif method == "decimate":
        pts, nrm = _reduce_decimate(mesh, int(k), obj)
    else:
        raise ValueError(f"unknown reduction {method!r}; choose 'sample' or 'decimate'")
    if len(pts) == 0:
        raise ValueError(f"object {obj.name!r}: no contact candidate is left in its allowed "
                         "region (check allowed/forbidden regions)")
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    return pts, nrm


def _reduce_sample(mesh, k, obj, seed):
    import trimesh

    count = max(MIN_DENSE_SAMPLES, SAMPLES_PER_POINT * k)
    pts, face = trimesh.sample.sample_surface(mesh, count, seed=seed)
    nrm = -np.asarray(mesh.face_normals)[face]
    ok = region_mask(pts, obj.allowed, obj.forbidden)
    pts, nrm = np.asarray(pts)[ok], nrm[ok]
    if len(pts) == 0:
        return pts, nrm
    # Start from the sample farthest from the centroid: deterministic and on
    # the object's silhouette, like a mesh's extreme vertex.
    start = int(np.argmax(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1)))
    idx = farthest_points(pts, k, start)
    return pts[idx], nrm[idx]


def _reduce_decimate(mesh, k, obj):
    import trimesh
    import trimesh.remesh

    tm = trimesh.Trimesh(vertices=np.asarray(mesh.vertices), faces=np.asarray(mesh.faces),
                         process=True)
    while len(tm.vertices) < k:
        v, f = trimesh.remesh.subdivide(tm.vertices, tm.faces)
        tm = trimesh.Trimesh(vertices=v, faces=f, process=True)
    if len(tm.vertices) > k:
        import importlib.util

        if importlib.util.find_spec("fast_simplification") is None:
            raise ValueError("method='decimate' needs the fast-simplification package "
                             "(pip install fast-simplification); or use method='sample'")
        target = len(tm.faces) - 2 * (len(tm.vertices) - k)
        best = tm
        for _ in range(DECIMATE_RETRIES):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                dec = tm.simplify_quadric_decimation(face_count=max(int(target), 4))
            dec = trimesh.Trimesh(vertices=dec.vertices, faces=dec.faces, process=True)
            nv = len(dec.vertices)
            if abs(nv - k) < abs(len(best.vertices) - k) or best is tm:
                best = dec
            if nv == k:
                break
            target += 2 * (k - nv)
        tm = best
    pts = np.asarray(tm.vertices, float)
    nrm = -np.asarray(tm.vertex_normals, float)
    if len(pts) > k:  # decimation overshoot: keep a well-spread subset
        idx = np.sort(farthest_points(pts, k))
        pts, nrm = pts[idx], nrm[idx]
    ok = region_mask(pts, obj.allowed, obj.forbidden)
    return pts[ok], nrm[ok]


def object_center(obj: GraspObject) -> np.ndarray:
    """Torque reference point of an object (``"com"`` or explicit)."""
    c = obj.center
    if isinstance(c, str):
        if c != "com":
            raise ValueError(f"center must be 'com' or a (3,) point, got {c!r}")
        return contacts.center_of_mass(obj.mesh)
    c = np.asarray(c, float)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"center must be a finite (3,) point, got {obj.center!r}")
    return c
