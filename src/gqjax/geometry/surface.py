"""Object surfaces for planning: host preprocessing and differentiable queries.

Host side (numpy/trimesh, never traced): :func:`prepare_surface` cleans a mesh
(degenerate faces dropped, winding made consistent and outward), computes the
inward face normals and per-corner smoothed normals, and packs the triangles
into a :class:`Surface` pytree of device arrays.  :class:`PreparedMesh` keeps
the host mesh beside it for area-weighted sampling and for building a
:class:`SDFGrid`.

Device side (jit/vmap/grad-able, written for ONE query point; vmap outside):

* :func:`project` -- the closest point on the surface, its inward normal, the
  distance and the triangle.  Brute force over all triangles: the meshes the
  planner sees have at most a few thousand faces, and a branch-free closest
  point test per triangle (Ericson, *Real-Time Collision Detection*, 5.1.5,
  rewritten as "plane projection if inside, else nearest of the three edges")
  vectorises well on a GPU, needs no acceleration structure on the device, and
  is exact.  No inside/outside test is involved, so open (non-watertight)
  meshes work unchanged.
* :func:`winding_number` -- the generalised winding number (Jacobson et al.,
  SIGGRAPH 2013), a robust inside test for open meshes: about 1 inside, 0
  outside, and a smooth in-between value near holes.
* :func:`sdf` -- trilinear interpolation of a signed-distance grid (negative
  inside) that the host builds once from :func:`project` and
  :func:`winding_number`; used for hand-object penetration, where many points
  per hand make brute force too costly.

Contacts around sharp edges.  A contact that only lives ON the surface cannot
pass a convex crease (a box edge, a can's rim): pushed over the edge it
projects back onto the edge and stays there.  So the planners hold each
contact as a point ``x`` slightly OUTSIDE the surface (the fingertip centre of
the hand planner, or a point on the offset surface ``{d(x) = delta}`` of the
contact planner) and read the contact as the closest point ``p = proj(x)``.
The offset surface is smooth around convex edges (a rounded edge of radius
``delta``): while ``x`` travels around the edge, ``p`` stays on it and the
normal turns continuously from one face's normal to the other's, following
the direction ``(p - x) / |p - x|`` (the gradient of the distance field).
Where the nearest feature is a face interior that direction is the face
normal, and the smoothed normal below is used.  All derivatives are exact
(those of the closest-point map, piecewise smooth), and the distance's
derivative is ``(x - p) / |x - p|`` everywhere (Danskin).

Normals.  The planner differentiates the quality with respect to the contact
normal, so the normal must vary continuously with the contact: a
piecewise-constant face normal would make the objective jump across every
edge and give no normal-driven gradient.  Plain vertex-normal (Phong)
interpolation is smooth but wrong on flat faces of boxy objects (every corner
normal of a box is the average of three faces).  So corner normals are
smoothed within a crease angle: the normal at corner ``v`` of face ``f`` is the
corner-angle-weighted mean of the normals of the faces around ``v`` that are
within ``crease_angle`` of ``f``'s normal.  Flat regions keep their exact face
normal, curved regions get a continuous Phong normal, and across real creases
(and open boundaries) the normal turns with the offset direction as above.
All normals point INTO the object (the project's convention).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults

sg = jax.lax.stop_gradient

# The tolerances of this module (degenerate faces, crease angle and blend,
# inside test) live in gqjax.defaults; alias for callers that read the inside
# threshold from here (tests/test_surface.py).
INSIDE_WINDING = defaults.INSIDE_WINDING
# Default SDF grid padding beyond the mesh bounds, as a fraction of the size,
# and the default resolution (nodes per axis).
SDF_PADDING_REL = 0.5
SDF_RESOLUTION = 48
# Padding faces sit this many sizes from the centre: degenerate triangles
# there are never the nearest face and subtend no solid angle.
PAD_FACE_DISTANCE_REL = 1e3
# Query points per device chunk when the host builds an SDF grid.
SDF_CHUNK = 4096


class Surface(NamedTuple):
    """Triangles of one object on the device (a pytree; F triangles).

    Attributes:
      a, b, c: (F, 3) triangle corners.
      face_normals: (F, 3) unit inward face normals.
      corner_normals: (F, 3, 3) unit inward smoothed normals at the corners
        (``corner_normals[f, i]`` belongs to corner i of face f).
      edge_crease: (F, 3) bool, edge i of face f (corners i, i+1) is a crease
        (dihedral beyond the crease angle), an open boundary or non-manifold.
      allowed: (F,) bool; projections only land on allowed faces (forbidden
        zones of seed 003 are marked by faces).
      center: (3,) reference centre (centre of mass, or vertex centroid for
        open meshes).
      size: () the largest vertex distance from ``center`` (the GraspIt!
        radius), the planner's length unit.
    """

    a: jax.Array
    b: jax.Array
    c: jax.Array
    face_normals: jax.Array
    corner_normals: jax.Array
    edge_crease: jax.Array
    allowed: jax.Array
    center: jax.Array
    size: jax.Array


class Projection(NamedTuple):
    """Closest surface point of one query (see :func:`project`)."""

    point: jax.Array      # (3,)
    normal: jax.Array     # (3,) unit, inward, smoothed
    distance: jax.Array   # ()
    face: jax.Array       # () int32 index into the Surface's faces
    bary: jax.Array       # (3,) barycentric coordinates of ``point``


class SDFGrid(NamedTuple):
    """A regular signed-distance grid (negative inside) on the device.

    Attributes:
      origin: (3,) position of node (0, 0, 0).
      spacing: (3,) cell size per axis.
      values: (nx, ny, nz) signed distances at the nodes.
    """

    origin: jax.Array
    spacing: jax.Array
    values: jax.Array


# ---------------------------------------------------------------------------
# Host preprocessing
# ---------------------------------------------------------------------------

def _default_dtype():
    return np.dtype(jnp.result_type(float))


@dataclass(frozen=True)
class PreparedMesh:
    """A cleaned mesh on the host plus its device :class:`Surface`.

    Attributes:
      mesh: the cleaned ``trimesh.Trimesh`` (outward winding, no degenerate
        faces); its faces are the Surface's faces.
      surface: the device :class:`Surface`.
      face_index: (F,) index of each kept face in the input mesh.
      center, size: as in :class:`Surface`, float64 on the host.
      watertight: whether the input mesh is closed.
    """

    mesh: object
    surface: Surface
    face_index: np.ndarray
    center: np.ndarray
    size: float
    watertight: bool

    @property
    def dtype(self):
        return self.surface.a.dtype

    def sample(self, n: int, seed: int = 0):
        """Area-weighted random points on the allowed faces.

        Args:
          n: number of points.
          seed: integer seed of trimesh's sampler.
        Returns:
          ``(points (n, 3), faces (n,))`` as numpy arrays (faces index the
          Surface).
        """
        import trimesh

        allowed = np.asarray(self.surface.allowed)[:len(self.mesh.faces)]
        if not allowed.any():
            raise ValueError("every face is forbidden: nothing to sample")
        sub = self.mesh if allowed.all() else self.mesh.submesh([np.nonzero(allowed)[0]],
                                                                append=True)
        pts, fi = trimesh.sample.sample_surface(sub, int(n), seed=int(seed))
        faces = fi if allowed.all() else np.nonzero(allowed)[0][fi]
        return np.asarray(pts, np.float64), np.asarray(faces, np.int64)

    def sdf_grid(self, resolution: int = SDF_RESOLUTION,
                 padding: float = SDF_PADDING_REL) -> SDFGrid:
        """A signed-distance grid of this mesh (see :func:`build_sdf_grid`)."""
        return build_sdf_grid(self, resolution=resolution, padding=padding)


def _outward(mesh):
    """Make the winding consistent and the face normals point outward.

    Watertight meshes are oriented by the sign of their volume.  Open meshes
    have no volume; they are oriented so that face normals point away from
    the vertex centroid on (area-weighted) average, which is right for the
    open containers and scans the planner targets.
    """
    import trimesh

    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
    if mesh.is_watertight:
        flip = mesh.volume < 0
    else:
        rel = mesh.triangles_center - mesh.vertices.mean(axis=0)
        flip = float(np.sum(np.einsum("ij,ij->i", rel, mesh.face_normals) * mesh.area_faces)) < 0
    if flip:
        mesh.invert()
    return mesh


def _corner_normals(vertices, faces, face_normals, crease_angle_deg):
    """(F, 3, 3) crease-limited, corner-angle-weighted normals (outward)."""
    tri = vertices[faces]                                      # (F, 3, 3)
    angles = np.zeros(faces.shape, np.float64)
    for i in range(3):
        u = tri[:, (i + 1) % 3] - tri[:, i]
        w = tri[:, (i + 2) % 3] - tri[:, i]
        cosang = np.einsum("ij,ij->i", u, w) / np.maximum(
            np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1), defaults.HOST_TINY)
        angles[:, i] = np.arccos(np.clip(cosang, -1.0, 1.0))
    cos_crease = math.cos(math.radians(crease_angle_deg))
    F = len(faces)
    # For every vertex, the faces around it (CSR layout).
    flat_v = faces.reshape(-1)
    order = np.argsort(flat_v, kind="stable")
    starts = np.searchsorted(flat_v[order], np.arange(len(vertices) + 1))
    out = np.empty((F, 3, 3), np.float64)
    for f in range(F):
        for i in range(3):
            v = faces[f, i]
            ring = order[starts[v]:starts[v + 1]]            # flat corner ids
            g, gi = ring // 3, ring % 3
            keep = face_normals[g] @ face_normals[f] >= cos_crease
            acc = (angles[g[keep], gi[keep]][:, None] * face_normals[g[keep]]).sum(axis=0)
            nrm = np.linalg.norm(acc)
            out[f, i] = acc / nrm if nrm > 0 else face_normals[f]
    return out


def _edge_creases(faces, face_normals, crease_angle_deg):
    """(F, 3) bool: edge i (corners i, i+1) of each face is a crease/boundary."""
    cos_crease = math.cos(math.radians(crease_angle_deg))
    F = len(faces)
    edges = np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], 1)  # (F, 3, 2)
    key = np.sort(edges.reshape(-1, 2), axis=1)
    owners: dict = {}
    for idx, (u, v) in enumerate(map(tuple, key)):
        owners.setdefault((u, v), []).append(idx)
    crease = np.ones(F * 3, bool)
    for idx_list in owners.values():
        if len(idx_list) != 2:
            continue            # open boundary or non-manifold: a crease
        i, j = idx_list
        cosang = float(face_normals[i // 3] @ face_normals[j // 3])
        crease[i] = crease[j] = cosang < cos_crease
    return crease.reshape(F, 3)


def prepare_surface(mesh, *, crease_angle: float = defaults.CREASE_ANGLE_DEG, center=None,
                    forbidden_faces=None, pad_faces_to: Optional[int] = None,
                    dtype=None) -> PreparedMesh:
    """Clean a mesh and put its triangles on the device.

    Args:
      mesh: a ``trimesh.Trimesh`` or a mesh file path (not modified).
      crease_angle: degrees; normals are smoothed only across edges flatter
        than this (0 gives face normals).
      center: (3,) reference centre; default the centre of mass, or the
        vertex centroid for open meshes (as :func:`gqjax.geometry.mesh.center_of_mass`,
        without its warning).
      forbidden_faces: optional (F_in,) bool mask or index array of the input
        mesh's faces on which no contact may lie.
      pad_faces_to: pad the device arrays with inert faces (degenerate,
        far away, never allowed) up to this count, so that meshes of
        different sizes share compiled programs.
      dtype: float dtype of the device arrays (default: JAX's default float).
    Returns:
      A :class:`PreparedMesh`.
    Raises:
      ValueError: no usable triangle, or a bad ``forbidden_faces``.
    """
    from gqjax.geometry.mesh import load_mesh

    src = load_mesh(mesh)
    n_in = len(src.faces)
    tm = src.copy()
    dtype = np.dtype(dtype or _default_dtype())
    verts0 = np.asarray(tm.vertices, np.float64)
    if len(verts0) == 0 or n_in == 0:
        raise ValueError("the mesh has no triangles")
    if center is None:
        if src.is_watertight and src.volume > 0:
            center = np.asarray(src.center_mass, np.float64)
        else:
            center = verts0.mean(axis=0)
    center = np.asarray(center, np.float64).reshape(3)
    size = float(np.max(np.linalg.norm(verts0 - center, axis=1)))
    if not np.isfinite(size) or size <= 0:
        raise ValueError("the mesh has zero extent")

    forbid = np.zeros(n_in, bool)
    if forbidden_faces is not None:
        ff = np.asarray(forbidden_faces)
        if ff.dtype == bool:
            if ff.shape != (n_in,):
                raise ValueError(f"forbidden_faces mask must have shape ({n_in},), got {ff.shape}")
            forbid = ff.copy()
        else:
            ff = ff.astype(np.int64).reshape(-1)
            if ff.size and (ff.min() < 0 or ff.max() >= n_in):
                raise ValueError(f"forbidden_faces indices must lie in [0, {n_in})")
            forbid[ff] = True

    keep = np.asarray(tm.area_faces) > defaults.DEGENERATE_AREA_REL * size ** 2
    if not keep.any():
        raise ValueError("every face of the mesh is degenerate")
    face_index = np.nonzero(keep)[0]
    tm.update_faces(keep)
    _outward(tm)
    faces = np.asarray(tm.faces, np.int64)
    verts = np.asarray(tm.vertices, np.float64)
    fn_out = np.asarray(tm.face_normals, np.float64)
    cn_out = _corner_normals(verts, faces, fn_out, crease_angle)
    crease = _edge_creases(faces, fn_out, crease_angle)
    allowed = ~forbid[face_index]
    if not allowed.any():
        raise ValueError("every face is forbidden: no contact can be placed")
    tri = verts[faces]
    fn_in, cn_in = -fn_out, -cn_out
    if pad_faces_to is not None and int(pad_faces_to) > len(faces):
        extra = int(pad_faces_to) - len(faces)
        far = center + PAD_FACE_DISTANCE_REL * size * np.array([1.0, 0.0, 0.0])
        tri = np.concatenate([tri, np.broadcast_to(far, (extra, 3, 3))])
        unit = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (extra, 3))
        fn_in = np.concatenate([fn_in, unit])
        cn_in = np.concatenate([cn_in, np.broadcast_to(unit[:, None], (extra, 3, 3))])
        allowed = np.concatenate([allowed, np.zeros(extra, bool)])
        crease = np.concatenate([crease, np.zeros((extra, 3), bool)])
    surf = Surface(
        a=jnp.asarray(tri[:, 0], dtype), b=jnp.asarray(tri[:, 1], dtype),
        c=jnp.asarray(tri[:, 2], dtype),
        face_normals=jnp.asarray(fn_in, dtype),
        corner_normals=jnp.asarray(cn_in, dtype), edge_crease=jnp.asarray(crease),
        allowed=jnp.asarray(allowed),
        center=jnp.asarray(center, dtype), size=jnp.asarray(size, dtype))
    return PreparedMesh(mesh=tm, surface=surf, face_index=face_index, center=center,
                        size=size, watertight=bool(src.is_watertight))


BUILTIN_OBJECTS = ("cylinder", "box", "sphere", "capsule", "open_cylinder")


def builtin_object(name: str = "cylinder"):
    """A procedural test object sized for the built-in hands (metres).

    Made by ``trimesh.creation`` (no files needed, so it works on a bare
    install): ``cylinder`` (radius 30 mm, height 80 mm, a can), ``box``
    (60 x 40 x 80 mm), ``sphere`` (radius 30 mm), ``capsule`` (radius 20 mm,
    length 100 mm) and ``open_cylinder`` (the cylinder without its top cap:
    not watertight).  All are centred at the origin.

    Args:
      name: one of :data:`BUILTIN_OBJECTS`.
    Returns:
      a ``trimesh.Trimesh``.
    Raises:
      ValueError: unknown name.
    """
    import trimesh

    if name == "cylinder":
        return trimesh.creation.cylinder(radius=0.03, height=0.08, sections=24)
    if name == "box":
        return trimesh.creation.box(extents=(0.06, 0.04, 0.08))
    if name == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    if name == "capsule":
        return trimesh.creation.capsule(height=0.06, radius=0.02, count=(16, 16))
    if name == "open_cylinder":
        cyl = trimesh.creation.cylinder(radius=0.03, height=0.08, sections=24)
        top = cyl.face_normals[:, 2] > 0.99
        return trimesh.Trimesh(cyl.vertices, cyl.faces[~top], process=True)
    raise ValueError(f"unknown built-in object {name!r}; choose one of {BUILTIN_OBJECTS}")


def as_prepared(mesh, **kwargs) -> PreparedMesh:
    """``mesh`` itself if already prepared, else :func:`prepare_surface`."""
    if isinstance(mesh, PreparedMesh):
        return mesh
    if isinstance(mesh, (str, os.PathLike)) or hasattr(mesh, "faces"):
        return prepare_surface(mesh, **kwargs)
    raise ValueError(f"expected a trimesh.Trimesh, a mesh path or a PreparedMesh, "
                     f"got {type(mesh).__name__}")


# ---------------------------------------------------------------------------
# Device queries (one point; vmap outside)
# ---------------------------------------------------------------------------

def _dot(u, v):
    return jnp.sum(u * v, axis=-1)


def _safe_div(num, den):
    tiny = jnp.finfo(den.dtype).tiny
    return num / jnp.where(jnp.abs(den) > tiny, den, tiny)


def _triangle_candidates(x, a, b, c):
    """Squared distances and barycentrics of the 4 closest-point candidates.

    Candidate 0 is the projection onto the triangle's plane (infinitely far
    when it falls outside the triangle); candidates 1..3 the closest points
    on edges ab, bc, ca.  The minimum over candidates is the closest point
    on the triangle.  Broadcasts over leading axes of ``a, b, c``.

    Returns:
      ``(sq (..., 4), bary (..., 4, 3))``.
    """
    e0, e1, d = b - a, c - a, x - a
    d00, d01, d11 = _dot(e0, e0), _dot(e0, e1), _dot(e1, e1)
    d20, d21 = _dot(d, e0), _dot(d, e1)
    den = d00 * d11 - d01 * d01
    v = _safe_div(d11 * d20 - d01 * d21, den)
    w = _safe_div(d00 * d21 - d01 * d20, den)
    u = 1.0 - v - w
    inside = (u >= 0) & (v >= 0) & (w >= 0)
    p_int = a + v[..., None] * e0 + w[..., None] * e1
    sq_int = jnp.where(inside, _dot(x - p_int, x - p_int), jnp.inf)
    bary = [jnp.stack([u, v, w], -1)]
    sqs = [sq_int]
    zero = jnp.zeros_like(u)
    for p0, p1, slot in ((a, b, (0, 1)), (b, c, (1, 2)), (c, a, (2, 0))):
        e = p1 - p0
        t = jnp.clip(_safe_div(_dot(x - p0, e), _dot(e, e)), 0.0, 1.0)
        q = p0 + t[..., None] * e
        sqs.append(_dot(x - q, x - q))
        parts = [zero, zero, zero]
        parts[slot[0]] = 1.0 - t
        parts[slot[1]] = t
        bary.append(jnp.stack(parts, -1))
    return jnp.stack(sqs, -1), jnp.stack(bary, -2)


def _normalize(v):
    n = jnp.sqrt(_dot(v, v))
    return v / jnp.where(n > 0, n, 1.0)


def nearest_face(surface: Surface, x):
    """Index and squared distance of the nearest allowed triangle (no gradient).

    Args:
      surface: the object.
      x: (3,) query point.
    Returns:
      ``(face () int32, sqdist ())``.
    """
    x = sg(x)
    sq, _ = _triangle_candidates(x, surface.a, surface.b, surface.c)
    sq = jnp.min(sq, axis=-1)
    sq = jnp.where(surface.allowed, sq, jnp.inf)
    f = jnp.argmin(sq).astype(jnp.int32)
    return f, sq[f]


def project(surface: Surface, x) -> Projection:
    """Closest point on the (allowed part of the) surface, with its normal.

    Args:
      surface: the object.
      x: (3,) query point (for contacts: a point just outside the surface).
    Returns:
      :class:`Projection`.  ``point`` is the exact closest point and carries
      the exact derivative of the closest-point map.  ``normal`` is the
      smoothed normal at ``point``; where the nearest feature is a crease edge
      or vertex it turns with the direction ``(point - x) / |point - x|``
      (see the module docstring), fading to the face's normal as ``x`` reaches
      the surface (over ``defaults.CREASE_BLEND_REL * size``).
    """
    f, _ = nearest_face(surface, x)
    a, b, c = surface.a[f], surface.b[f], surface.c[f]
    sq, bary = _triangle_candidates(x, a, b, c)
    k = jnp.argmin(sg(sq))
    w = bary[k]
    point = w @ jnp.stack([a, b, c])
    diff = point - x
    distance = jnp.sqrt(jnp.maximum(_dot(diff, diff), jnp.finfo(diff.dtype).tiny))
    nf = surface.face_normals[f]
    phong = _normalize(w @ surface.corner_normals[f])
    on_edge = k > 0
    crease = on_edge & surface.edge_crease[f, jnp.maximum(k - 1, 0)]
    offset_dir = jnp.where(on_edge, diff / distance, nf)
    blend = jnp.clip(distance / (defaults.CREASE_BLEND_REL * surface.size), 0.0, 1.0)
    turn = jnp.where(crease, blend, 0.0)
    normal = _normalize(phong + turn * (offset_dir - nf))
    return Projection(point=point, normal=normal, distance=distance, face=f, bary=w)


def offset_point(surface: Surface, x, delta):
    """The point at distance ``delta`` outside the surface above ``proj(x)``.

    Along ``(x - p) / |x - p|``, except that a point behind the face it
    projects into (``x`` inside the object) is sent to the front of that
    face, so contacts never flip their normal.  No gradient (a reset).

    Args:
      surface: the object.
      x: (3,) point.
      delta: () offset distance.
    Returns:
      (3,) the offset point.
    """
    x = sg(x)
    f, _ = nearest_face(surface, x)
    a, b, c = surface.a[f], surface.b[f], surface.c[f]
    sq, bary = _triangle_candidates(x, a, b, c)
    k = jnp.argmin(sq)
    p = bary[k] @ jnp.stack([a, b, c])
    diff = x - p
    d = jnp.sqrt(_dot(diff, diff))
    out = -surface.face_normals[f]
    u = jnp.where((k > 0) & (d > 0), diff / jnp.where(d > 0, d, 1.0), out)
    return p + delta * u


def project_points(surface: Surface, x) -> Projection:
    """:func:`project` mapped over any leading axes of ``x`` (..., 3)."""
    shape = x.shape[:-1]
    flat = x.reshape(-1, 3)
    out = jax.vmap(lambda y: project(surface, y))(flat)
    return jax.tree_util.tree_map(lambda t: t.reshape(shape + t.shape[1:]), out)


def unsigned_distance(surface: Surface, x):
    """Distance from ``x`` (3,) to the surface (all faces), differentiable."""
    xs = sg(x)
    sq, bary = _triangle_candidates(xs, surface.a, surface.b, surface.c)
    sqf = jnp.min(sq, axis=-1)
    f = jnp.argmin(sqf)
    k = jnp.argmin(sq[f])
    p = bary[f, k] @ jnp.stack([surface.a[f], surface.b[f], surface.c[f]])
    diff = x - sg(p)
    return jnp.sqrt(jnp.maximum(_dot(diff, diff), jnp.finfo(diff.dtype).tiny))


def winding_number(surface: Surface, x):
    """Generalised winding number of the whole surface at ``x`` (3,).

    ``sum_f Omega_f(x) / (4 pi)`` with the solid angle of Van Oosterom &
    Strackee (1983); about 1 inside a closed outward-wound mesh, 0 outside,
    and it degrades gracefully (not abruptly) at holes of open meshes.
    Inward face normals are stored, so the outward orientation (a, b, c) is
    the stored one.
    """
    ra, rb, rc = surface.a - x, surface.b - x, surface.c - x
    la = jnp.sqrt(_dot(ra, ra))
    lb = jnp.sqrt(_dot(rb, rb))
    lc = jnp.sqrt(_dot(rc, rc))
    det = _dot(ra, jnp.cross(rb, rc))
    den = la * lb * lc + _dot(ra, rb) * lc + _dot(rb, rc) * la + _dot(rc, ra) * lb
    omega = 2.0 * jnp.arctan2(det, den)
    return jnp.sum(omega) / (4.0 * jnp.pi)


def sdf(grid: SDFGrid, x):
    """Signed distance at ``x`` (3,) by trilinear interpolation (negative inside).

    Outside the grid the value continues as the value at the clamped point
    plus the distance to the grid box, so far points still feel a gradient
    pointing back.
    """
    shape = jnp.asarray(grid.values.shape, x.dtype)
    u = (x - grid.origin) / grid.spacing
    uc = jnp.clip(u, 0.0, shape - 1.0)
    outside = jnp.sqrt(jnp.sum(((u - uc) * grid.spacing) ** 2) + jnp.finfo(x.dtype).tiny)
    i0 = jnp.clip(jnp.floor(uc), 0.0, shape - 2.0)
    t = uc - i0
    i0 = i0.astype(jnp.int32)
    v = grid.values
    acc = jnp.zeros((), x.dtype)
    for dx in (0, 1):
        wx = t[0] if dx else 1.0 - t[0]
        for dy in (0, 1):
            wy = t[1] if dy else 1.0 - t[1]
            for dz in (0, 1):
                wz = t[2] if dz else 1.0 - t[2]
                acc = acc + wx * wy * wz * v[i0[0] + dx, i0[1] + dy, i0[2] + dz]
    return acc + jnp.where(jnp.any(u != uc), outside, 0.0)


def signed_distance(surface: Surface, x):
    """Exact signed distance from ``x`` (3,) to the surface (negative inside).

    The distance to the nearest face, signed by the generalised winding
    number (inside above ``defaults.INSIDE_WINDING``), so open meshes get a
    sign too.  Costs O(faces); :func:`sdf` interpolates a grid of it.
    """
    d = unsigned_distance(surface, x)
    inside = winding_number(surface, x) > defaults.INSIDE_WINDING
    return jnp.where(inside, -d, d)


@jax.jit
def _sdf_chunk(surface: Surface, x):
    return jax.vmap(lambda y: signed_distance(surface, y))(x)


def build_sdf_grid(prepared: PreparedMesh, resolution: int = SDF_RESOLUTION,
                   padding: float = SDF_PADDING_REL) -> SDFGrid:
    """Signed-distance grid of a mesh (host driver of device queries).

    The sign comes from the generalised winding number, which tolerates the
    open meshes in ../shared (bottle, can); the magnitude is the exact
    distance to all faces (forbidden ones included: they are still solid).

    Args:
      prepared: the mesh.
      resolution: nodes along each axis of the padded bounds (>= 4).
      padding: margin around the bounds, as a fraction of the mesh size.
    Returns:
      :class:`SDFGrid` in the surface's dtype.
    """
    if int(resolution) < 4:
        raise ValueError(f"resolution must be >= 4, got {resolution}")
    surf = prepared.surface
    dtype = prepared.dtype
    lo, hi = np.asarray(prepared.mesh.bounds, np.float64)
    pad = float(padding) * prepared.size
    lo, hi = lo - pad, hi + pad
    # The same node count on every axis keeps the grid's shape (and so the
    # compiled planner step) independent of the object.
    res = int(resolution)
    counts = np.full(3, res)
    h = (hi - lo) / (res - 1)
    axes = [lo[i] + h[i] * np.arange(res) for i in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    n = len(pts)
    pad_n = (-n) % SDF_CHUNK
    pts_p = np.concatenate([pts, np.repeat(pts[:1], pad_n, 0)]) if pad_n else pts
    vals = []
    for s in range(0, len(pts_p), SDF_CHUNK):
        vals.append(np.asarray(_sdf_chunk(surf, jnp.asarray(pts_p[s:s + SDF_CHUNK], dtype))))
    vals = np.concatenate(vals)[:n].reshape(tuple(counts))
    return SDFGrid(origin=jnp.asarray(lo, dtype), spacing=jnp.asarray(h, dtype),
                   values=jnp.asarray(vals, dtype))


def sample_surface(surface: Surface, key, n: int):
    """Area-weighted uniform points on the allowed faces, on the device.

    Args:
      surface: the object.
      key: JAX PRNG key.
      n: number of points (static).
    Returns:
      ``(points (n, 3), normals (n, 3), faces (n,))`` with the smoothed
      inward normals of :func:`project`.
    """
    k1, k2 = jax.random.split(key)
    cross = jnp.cross(surface.b - surface.a, surface.c - surface.a)
    area = 0.5 * jnp.sqrt(jnp.sum(cross * cross, axis=-1))
    logits = jnp.where(surface.allowed & (area > 0), jnp.log(jnp.where(area > 0, area, 1.0)),
                       -jnp.inf)
    faces = jax.random.categorical(k1, logits, shape=(n,))
    r = jax.random.uniform(k2, (n, 2), dtype=surface.a.dtype)
    s1 = jnp.sqrt(r[:, 0])
    # Uniform barycentrics (Osada et al. 2002): (1 - sqrt r1, sqrt r1 (1 - r2), sqrt r1 r2).
    bary = jnp.stack([1.0 - s1, s1 * (1.0 - r[:, 1]), s1 * r[:, 1]], -1)
    a, b, c = surface.a[faces], surface.b[faces], surface.c[faces]
    pts = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    nrm = jnp.einsum("ni,nij->nj", bary, surface.corner_normals[faces])
    nrm = nrm / jnp.linalg.norm(nrm, axis=-1, keepdims=True)
    return pts, nrm, faces.astype(jnp.int32)
