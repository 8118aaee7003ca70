"""Host-side mesh helpers: vertices, centre of mass, torque-scale presets.

Host code (numpy/trimesh); nothing here is traced.
"""

from __future__ import annotations

import os
import warnings

import numpy as np


def load_mesh(mesh):
    """A ``trimesh.Trimesh`` from a Trimesh, a Scene or a file path."""
    import trimesh

    if isinstance(mesh, trimesh.Trimesh):
        return mesh
    if isinstance(mesh, (str, os.PathLike)):
        path = os.fspath(mesh)
        if not os.path.exists(path):
            raise FileNotFoundError(f"mesh file not found: {path}")
        loaded = trimesh.load(path, force="mesh")
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise ValueError(f"{path} holds no triangle mesh")
        return loaded
    if isinstance(mesh, trimesh.Scene):
        return mesh.to_mesh() if hasattr(mesh, "to_mesh") else mesh.dump(concatenate=True)
    raise ValueError(f"expected a trimesh.Trimesh or a mesh path, got {type(mesh).__name__}")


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
