"""Local closest-point queries for the contact planner.

:func:`gqjax.geometry.surface.project` tests every triangle of the mesh, which is
exact and branch-free but costs O(F) per contact: on a CPU it dominated the
planner's step (about 1.1 ms per 3-contact grasp on a 1280-face mesh against
about 0.2 ms for the engine's exact-cone quality).  A contact moves by a
bounded step per iteration, so its new closest face is one of the faces
near its current face.  :func:`local_faces` lists, for every face ``f``, the
``K`` allowed faces nearest to it (by triangle-to-triangle distance) and the distance ``r_f`` of the farthest one listed;
:func:`project_local` projects onto those ``K`` triangles only.

Exactness.  Let ``x`` lie at distance ``delta`` above its closest point on
face ``f`` and move by ``|s| <= L``.  The new closest face ``g`` is within
``delta + L`` of ``x + s``, so ``dist(g, f) <= 2 (delta + L)``.  Hence when
``L < r_f / 2 - delta`` every face that can be the closest one is listed,
and the local projection equals the global one.  The planner clips each
contact's step to that ``reach`` (:attr:`LocalFaces.reach`, floored at
``defaults.PLAN_LOCAL_REACH_FLOOR_REL`` of the size, where the guarantee
is given up for progress; the result is then still the closest point of a
listed face, so it lies on the surface).  Meshes with at most ``K``
allowed faces list all of them and are always exact.
"""

from __future__ import annotations

import hashlib
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults
from gqjax.geometry import surface as surface_lib

sg = jax.lax.stop_gradient

# Query-vertex rows per chunk of the host-side face-distance computation.
_CHUNK = 256
# Built lists, keyed by the surface's bytes and K (plan_contacts is called
# repeatedly on one mesh by the benchmark and the CLI).
_CACHE: dict = {}
_CACHE_MAX = 8


class LocalFaces(NamedTuple):
    """Per-face candidate lists (a pytree of device arrays).

    Attributes:
      candidates: (F, K) int32 indices of the K allowed faces nearest to each
        face, nearest first (the face itself among them when allowed).
      reach: (F,) the largest step of a contact on that face for which the
        local projection is exact, ``r_f / 2 - delta`` (infinite when every
        allowed face is listed), floored (see the module docstring).
    """

    candidates: jax.Array
    reach: jax.Array


@jax.jit
def _vertex_face_sq(v, a, b, c):
    """(n, F) squared distance of points ``v`` (n, 3) to every triangle."""
    sq, _ = jax.vmap(lambda x: surface_lib._triangle_candidates(x, a, b, c))(v)
    return jnp.min(sq, axis=-1)


def _nearest_lists(surface, allowed, k):
    """The ``k`` allowed faces nearest to every face, and the k-th distance.

    Face-to-face distance: the smaller of the two vertex-to-triangle
    distances (each triangle's vertices against the other triangle), exact
    unless the closest pair is two edge interiors, where it can overestimate
    by a fraction of an edge; ``r_f`` is read from the same numbers, so such
    a face is only listed later.  Computed in blocks of rows (memory
    O(F * block)).

    Returns:
      ``(idx (F, k) int64, r (F,) float64)``.
    """
    tri = np.stack([np.asarray(t, np.float32) for t in (surface.a, surface.b, surface.c)], 1)
    F = len(tri)
    a, b, c = (jnp.asarray(tri[:, i]) for i in range(3))
    verts = jnp.asarray(tri.reshape(-1, 3))
    idx = np.empty((F, k), np.int64)
    r = np.empty(F, np.float64)
    for s in range(0, F, _CHUNK):
        rows = np.arange(s, min(s + _CHUNK, F))
        blk = np.concatenate([rows, np.full(_CHUNK - len(rows), rows[-1])])   # fixed shape
        bt = tri[blk]
        # vertices of the block's faces against every triangle: (3C, F)
        d1 = np.asarray(_vertex_face_sq(jnp.asarray(bt.reshape(-1, 3)), a, b, c))
        d1 = d1.reshape(_CHUNK, 3, F).min(axis=1)
        # every vertex against the block's triangles: (3F, C)
        d2 = np.asarray(_vertex_face_sq(verts, *(jnp.asarray(bt[:, i]) for i in range(3))))
        d2 = d2.reshape(F, 3, _CHUNK).min(axis=1).T
        d = np.sqrt(np.maximum(np.minimum(d1, d2), 0.0)).astype(np.float64)[:len(rows)]
        d[:, ~allowed] = np.inf
        order = np.argsort(d, axis=1, kind="stable")[:, :k]
        idx[rows] = order
        r[rows] = np.take_along_axis(d, order[:, -1:], axis=1)[:, 0]
    return idx, r


def local_faces(prepared, k: int = defaults.PLAN_LOCAL_FACES, offset: float = 0.0
                ) -> LocalFaces:
    """Candidate faces of every face of a :class:`gqjax.geometry.surface.PreparedMesh`.

    Args:
      prepared: the prepared mesh (its allowed faces are the candidates).
      k: faces per list; meshes with at most ``k`` allowed faces list them all
        (lists always have ``min(k, F)`` entries, repeating the last one).
      offset: the contacts' offset distance ``delta`` (absolute), subtracted
        from ``r_f / 2`` in :attr:`LocalFaces.reach`.
    Returns:
      :class:`LocalFaces` in the surface's dtype.
    """
    surf = prepared.surface
    allowed = np.asarray(surf.allowed, bool)
    F = len(allowed)
    n_allowed = int(allowed.sum())
    # Lists have min(k, F) entries whatever the allowed count (short lists
    # repeat their last face), so masks of forbidden faces change no shape.
    width = max(1, min(int(k), F))
    k = max(1, min(width, n_allowed))
    key = _cache_key(surf, (k, width), offset)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    floor = defaults.PLAN_LOCAL_REACH_FLOOR_REL * prepared.size
    if k == n_allowed:
        idx = np.broadcast_to(np.nonzero(allowed)[0], (F, k))
        reach = np.full(F, np.inf)
    else:
        idx, r = _nearest_lists(surf, allowed, k)
        reach = np.maximum(r / 2.0 - float(offset), floor)
    if width > k:
        idx = np.concatenate([idx, np.repeat(idx[:, -1:], width - k, axis=1)], axis=1)
    dt = surf.a.dtype
    out = LocalFaces(candidates=jnp.asarray(np.ascontiguousarray(idx), jnp.int32),
                     reach=jnp.asarray(np.minimum(reach, np.finfo(dt).max), dt))
    if len(_CACHE) >= _CACHE_MAX:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = out
    return out


def _cache_key(surf, k, offset):
    h = hashlib.sha256()
    for arr in (surf.a, surf.b, surf.c, surf.allowed, surf.size):
        h.update(np.ascontiguousarray(np.asarray(arr)).tobytes())
    h.update(f"{k} {float(offset)!r} {defaults.PLAN_LOCAL_REACH_FLOOR_REL!r}".encode())
    return h.hexdigest()


def _sub_surface(surface, cand):
    return surface._replace(
        a=surface.a[cand], b=surface.b[cand], c=surface.c[cand],
        face_normals=surface.face_normals[cand], corner_normals=surface.corner_normals[cand],
        edge_crease=surface.edge_crease[cand], allowed=surface.allowed[cand])


def project_local(surface, local: LocalFaces, face, x, delta):
    """Closest point of ``x`` on the faces listed for ``face``, and its anchor.

    Args:
      surface: the :class:`gqjax.geometry.surface.Surface`.
      local: :class:`LocalFaces` of that surface.
      face: () int32, the contact's current face (its list is searched).
      x: (3,) query point (differentiable).
      delta: () offset distance.
    Returns:
      ``(projection, anchor)``: a :class:`gqjax.geometry.surface.Projection` whose
      ``face`` indexes the whole surface, with the derivatives of
      :func:`gqjax.geometry.surface.project`; and the point ``delta`` outside the
      surface above it (no gradient), along ``(x - p) / |x - p|`` where the
      closest feature is an edge or a vertex and along the outward face
      normal on a face interior (as :func:`gqjax.geometry.surface.offset_point`).
    """
    cand = local.candidates[face]
    sub = _sub_surface(surface, cand)
    pr = surface_lib.project(sub, x)
    xs, ps = sg(x), sg(pr.point)
    diff = xs - ps
    d = jnp.sqrt(jnp.sum(diff * diff))
    outward = -sub.face_normals[pr.face]
    on_edge = jnp.min(sg(pr.bary)) <= 0
    u = jnp.where(on_edge & (d > 0), diff / jnp.where(d > 0, d, 1.0), outward)
    return pr._replace(face=cand[pr.face]), ps + delta * u
