"""Pictures: a grasp on its object, Q histograms, planner convergence.

Host code; matplotlib's headless Agg backend, so it runs on machines without a
display (CI, GPU hosts).  Every function writes one PNG and returns its path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import numpy as np

# Faces drawn at most: a 3-D Poly3DCollection of more triangles is slow to
# render and no clearer at figure resolution.
MAX_DRAWN_FACES = 4000
CONE_EDGES_DRAWN = 12


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _tangents(n):
    e = np.eye(3)[np.argmin(np.abs(n))]
    t1 = e - (e @ n) * n
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def render_grasp(mesh, points, normals, path, *, friction: float = 0.5, mask=None,
                 direction=None, center=None, title: Optional[str] = None) -> Path:
    """PNG of a mesh with contacts, friction cones and the weakest wrench.

    Args:
      mesh: a ``trimesh.Trimesh`` (or anything :func:`gqjax.contacts.load_mesh` takes).
      points: (m, 3) contact points.
      normals: (m, 3) inward normals.
      path: output PNG.
      friction: cone half-angle is ``atan(friction)``; scalar or (m,).
      mask: (m,) contacts to draw.
      direction: optional (6,) weakest wrench direction (force, torque): drawn
        as two arrows from the centre (force red, torque purple).
      center: (3,) the torque centre; default the mesh centroid.
      title: figure title.
    Returns:
      the PNG path.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from gqjax.contacts import load_mesh

    plt = _pyplot()
    tm = load_mesh(mesh)
    pts = np.asarray(points, float).reshape(-1, 3)
    nrm = np.asarray(normals, float).reshape(-1, 3)
    keep = np.ones(len(pts), bool) if mask is None else np.asarray(mask, bool).reshape(-1)
    mu = np.broadcast_to(np.asarray(friction, float), (len(pts),))
    size = float(np.max(tm.extents))
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    faces = np.asarray(tm.faces)
    if len(faces) > MAX_DRAWN_FACES:
        faces = faces[np.linspace(0, len(faces) - 1, MAX_DRAWN_FACES).astype(int)]
    ax.add_collection3d(Poly3DCollection(np.asarray(tm.vertices)[faces], alpha=0.25,
                                         facecolor="lightsteelblue", edgecolor="none"))
    L = 0.25 * size
    for p, n, m_, k in zip(pts, nrm, mu, keep):
        if not k or not np.all(np.isfinite(p)) or not np.all(np.isfinite(n)):
            continue
        n = n / max(np.linalg.norm(n), 1e-12)
        t1, t2 = _tangents(n)
        ax.scatter(*p, color="black", s=25)
        # The cone of pushing forces lies outside the object, opening against n.
        for a in np.linspace(0, 2 * np.pi, CONE_EDGES_DRAWN, endpoint=False):
            edge = n + m_ * (np.cos(a) * t1 + np.sin(a) * t2)
            tail = p - L * edge / np.linalg.norm(edge)
            ax.plot(*np.stack([tail, p]).T, color="tab:orange", lw=0.8)
        ax.plot(*np.stack([p - L * n, p]).T, color="tab:green", lw=1.5)
    c = np.asarray(tm.vertices).mean(axis=0) if center is None else np.asarray(center, float)
    if direction is not None and np.all(np.isfinite(direction)):
        d = np.asarray(direction, float).reshape(6)
        for vec, col, lab in ((d[:3], "tab:red", "weakest force"),
                              (d[3:], "tab:purple", "weakest torque")):
            nv = np.linalg.norm(vec)
            if nv > 1e-9:
                ax.quiver(*c, *(0.5 * size * vec / nv), color=col, lw=2, label=lab)
        ax.legend(loc="upper left", fontsize=8)
    lo, hi = tm.bounds
    mid, half = (lo + hi) / 2, 0.5 * size + L
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, plt, path)


def render_histogram(values: dict, path, *, xlabel: str = "Q", title: Optional[str] = None,
                     bins: int = 40) -> Path:
    """PNG histogram of one or more value arrays (dict label -> array)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, v in values.items():
        v = np.asarray(v, float)
        v = v[np.isfinite(v)]
        if len(v):
            ax.hist(v, bins=bins, alpha=0.6, label=f"{label} (n={len(v)})")
    ax.axvline(0.0, color="black", lw=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("grasps")
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, plt, path)


def render_convergence(history: dict, path, *, keys: Sequence[str] = ("best", "median"),
                       title: Optional[str] = None) -> Path:
    """PNG of planner convergence: ``history[key]`` per step for each key present."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    drawn = 0
    for k in keys:
        if k in history:
            y = np.asarray(history[k], float)
            ax.plot(np.arange(len(y)), y, label=k)
            drawn += 1
    if not drawn:
        for k, v in history.items():
            v = np.asarray(v, float)
            if v.ndim == 1 and len(v) > 1:
                ax.plot(np.arange(len(v)), v, label=k)
    ax.set_xlabel("step")
    ax.set_ylabel("quality")
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, plt, path)


def _save(fig, plt, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
