"""Host-side mesh helpers: loading and checking, centre of mass, torque scale.

:func:`load_mesh` is the one mesh loader of gqjax (every command and every
API entry point that takes a mesh goes through it): a corrupt file raises a
one-line :class:`MeshError` that says so (and names a package only when one
is truly missing), a mesh without a surface (collinear, zero-area faces) is
refused the same way everywhere, and an implausible size warns with the
likely unit (:func:`scale_advice`).  :func:`surface_distance` /
:func:`off_surface` check grasp contacts against the surface.

Host code (numpy/trimesh); nothing here is traced.
"""

from __future__ import annotations

import os
import warnings

import numpy as np

from gqjax import defaults


class MeshError(ValueError):
    """A mesh that cannot be read, or that has no surface to grasp.

    The message is one line naming the file (when there is one) and the
    problem; a package that is truly missing is named as such.
    """


class MeshScaleWarning(UserWarning):
    """A mesh whose size suggests other units than metres."""


# Unit names and their size in metres, for the scale check's suggestion.
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}


def load_mesh(mesh, *, check: bool = True):
    """A ``trimesh.Trimesh`` from a Trimesh, a Scene or a file path.

    Args:
      mesh: a ``trimesh.Trimesh``, a ``trimesh.Scene`` or a mesh file path
        (any format trimesh reads).
      check: run :func:`check_mesh` (refuse collinear/empty meshes, warn on a
        size outside ``defaults.MESH_EXTENT_MIN .. MESH_EXTENT_MAX`` metres).
    Returns:
      a ``trimesh.Trimesh``.
    Raises:
      FileNotFoundError: no such file.
      MeshError: the file cannot be parsed, or the mesh is degenerate.
    """
    import trimesh

    if isinstance(mesh, trimesh.Trimesh):
        tm = mesh
    elif isinstance(mesh, (str, os.PathLike)):
        tm = _read_mesh_file(os.fspath(mesh))
    elif isinstance(mesh, trimesh.Scene):
        tm = mesh.to_mesh() if hasattr(mesh, "to_mesh") else mesh.dump(concatenate=True)
    else:
        raise ValueError(f"expected a trimesh.Trimesh or a mesh path, got {type(mesh).__name__}")
    if check:
        try:
            check_mesh(tm)
        except MeshError as exc:
            if isinstance(mesh, (str, os.PathLike)):
                raise MeshError(f"{os.fspath(mesh)}: {exc}") from None
            raise
    return tm


def _read_mesh_file(path: str):
    import trimesh

    if not os.path.exists(path):
        raise FileNotFoundError(f"mesh file not found: {path}")
    if os.path.isdir(path):
        raise MeshError(f"{path}: is a directory, not a mesh file")
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # trimesh chatter about textures/materials
            loaded = trimesh.load(path, force="mesh")
    except ModuleNotFoundError as exc:
        # trimesh imports optional packages lazily, some only when a file is
        # not plain UTF-8 (charset_normalizer), so a corrupt file can surface
        # as a missing package: say both.
        raise MeshError(f"{path}: cannot parse it as {ext or 'a mesh'} (corrupt or another "
                        f"format?); reading it also needs the missing package "
                        f"{exc.name!r} (pip install {exc.name})") from exc
    except Exception as exc:  # trimesh raises many types on bad files
        detail = str(exc).splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise MeshError(f"{path}: cannot parse it as {ext or 'a mesh'} (corrupt or another "
                        f"format?): {detail[:200]}") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(f"{path}: cannot parse it as {ext or 'a mesh'}: no triangles found "
                        "(corrupt, empty, or a point cloud)")
    return loaded


def check_mesh(tm) -> float:
    """Refuse meshes without a surface to grasp; warn on implausible sizes.

    Args:
      tm: a ``trimesh.Trimesh``.
    Returns:
      the largest extent of the bounding box (mesh units, metres by
      convention).
    Raises:
      MeshError: no triangles, non-finite vertices, collinear vertices, or
        every face of zero area (message says "degenerate").
    Warns:
      MeshScaleWarning: the largest extent lies outside
        ``defaults.MESH_EXTENT_MIN .. MESH_EXTENT_MAX`` (see
        :func:`scale_advice`).
    """
    v = np.asarray(tm.vertices, np.float64)
    if len(v) == 0 or len(tm.faces) == 0:
        raise MeshError("degenerate mesh: it has no triangles")
    if not np.all(np.isfinite(v)):
        raise MeshError("degenerate mesh: some vertices are NaN or infinite")
    extent = float(np.max(v.max(axis=0) - v.min(axis=0)))
    centred = v - v.mean(axis=0)
    sv = np.sqrt(np.clip(np.linalg.eigvalsh(centred.T @ centred), 0.0, None))[::-1]
    if extent <= 0 or sv[1] <= defaults.MESH_RANK_RTOL * sv[0]:
        raise MeshError("degenerate mesh: its vertices are collinear (or a single point), "
                        "so it has no surface to grasp")
    if not np.any(np.asarray(tm.area_faces) > defaults.DEGENERATE_AREA_REL * extent ** 2):
        raise MeshError("degenerate mesh: every face has zero area")
    advice = scale_advice(extent)
    if advice:
        warnings.warn(advice, MeshScaleWarning, stacklevel=3)
    return extent


def scale_advice(extent: float) -> str:
    """A one-line warning for an implausible object size ("" if plausible).

    Args:
      extent: largest bounding-box extent, in metres (after any unit
        conversion).
    Returns:
      a message naming the likely unit of the file, or ``""``.
    """
    lo, hi = defaults.MESH_EXTENT_MIN, defaults.MESH_EXTENT_MAX
    if lo <= extent <= hi:
        return ""
    # The unit that brings the size closest (in log scale) to the middle of
    # the plausible range is the likely one.
    mid = np.sqrt(lo * hi)
    guess = min(UNITS, key=lambda u: abs(np.log(extent * UNITS[u] / mid)))
    what = "large" if extent > hi else "small"
    msg = (f"mesh is {extent:.4g} m across (largest extent), {what} for a grasped object "
           f"({lo:g} .. {hi:g} m expected)")
    if guess != "m":
        return msg + f"; if it is in {guess}, pass --units {guess} (API: scale it by " \
                     f"{UNITS[guess]:g})"
    return msg + "; rescale it (--scale) if its units are not metres"


def surface_distance(mesh, points, mask=None, *, chunk: int = 65536,
                     progress=None) -> np.ndarray:
    """Largest distance of each grasp's used contacts from the mesh surface.

    Args:
      mesh: anything :func:`load_mesh` takes.
      points: (N, m, 3) contact points (mesh units).
      mask: optional (N, m) bool; unused contacts are ignored.
      chunk: contacts per closest-point query (bounds memory).
      progress: optional ``progress(done, total)`` in contacts.
    Returns:
      (N,) float64 distances; NaN for a grasp with a non-finite used contact
      (the engine flags those ``INVALID_INPUT``) or none used.
    """
    import trimesh

    tm = load_mesh(mesh, check=False)
    p = np.asarray(points, np.float64)
    N, m = p.shape[:2]
    use = np.ones((N, m), bool) if mask is None else np.asarray(mask, bool)
    flat = p.reshape(-1, 3)
    ok = np.all(np.isfinite(flat), axis=1)
    d = np.full(len(flat), np.nan)
    idx = np.flatnonzero(ok & use.reshape(-1))
    query = trimesh.proximity.ProximityQuery(tm)
    for s in range(0, len(idx), chunk):
        part = idx[s:s + chunk]
        _, dist, _ = query.on_surface(flat[part])
        d[part] = dist
        if progress is not None:
            progress(min(s + chunk, len(idx)), len(idx))
    d = np.where(use.reshape(-1), d, -np.inf).reshape(N, m)
    bad = ~np.all(np.isfinite(p), axis=-1) & use
    out = np.max(d, axis=1)
    out[bad.any(axis=1) | ~use.any(axis=1)] = np.nan
    return out


def off_surface(mesh, points, mask=None, *, tol: float = None) -> np.ndarray:
    """Per grasp: is a used contact farther than ``tol`` from the surface?

    Args:
      mesh, points, mask: as :func:`surface_distance`.
      tol: absolute distance (mesh units); default
        ``defaults.SURFACE_DISTANCE_TOL_REL`` x the largest extent.
    Returns:
      (N,) bool (False for grasps with non-finite contacts: they are
      ``INVALID_INPUT`` already).
    """
    tm = load_mesh(mesh, check=False)
    if tol is None:
        tol = defaults.SURFACE_DISTANCE_TOL_REL * float(np.max(tm.extents))
    d = surface_distance(tm, points, mask)
    return np.nan_to_num(d, nan=0.0) > tol


def mesh_vertices(mesh) -> np.ndarray:
    """(N, 3) float64 vertices of a mesh, path, or vertex array."""
    if isinstance(mesh, np.ndarray) or (isinstance(mesh, (list, tuple))
                                        and not isinstance(mesh, str)):
        v = np.asarray(mesh, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
            raise ValueError(f"vertices must have shape (N, 3), got {v.shape}")
        return v
    return np.asarray(load_mesh(mesh).vertices, dtype=np.float64)


def center_of_mass(mesh) -> np.ndarray:
    """Centre of mass of a watertight mesh; the vertex centroid otherwise.

    A non-watertight mesh has no enclosed volume, so its centre of mass is
    undefined; the fallback is announced with a ``UserWarning``.
    """
    if isinstance(mesh, np.ndarray):
        return mesh_vertices(mesh).mean(axis=0)
    tm = load_mesh(mesh)
    if tm.is_watertight and tm.volume > 0:
        return np.asarray(tm.center_mass, dtype=np.float64)
    warnings.warn("mesh is not watertight: centre of mass undefined, using the vertex "
                  "centroid", UserWarning, stacklevel=2)
    return np.asarray(tm.vertices, dtype=np.float64).mean(axis=0)


def radius_torque_scale(vertices, center=None) -> float:
    """GraspIt!'s torque scale ``1 / max_v |v - c|``."""
    v = mesh_vertices(vertices)
    c = np.zeros(3) if center is None else np.asarray(center, dtype=np.float64)
    r = float(np.max(np.linalg.norm(v - c, axis=1)))
    if not np.isfinite(r) or r <= 0:
        raise ValueError("cannot derive a torque scale: all vertices sit at the centre")
    return 1.0 / r
