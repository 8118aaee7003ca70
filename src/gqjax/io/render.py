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
                 direction=None, center=None, title: Optional[str] = None, tips=None,
                 wrist=None, units: str = "m") -> Path:
    """PNG of a mesh with contacts, friction cones and the weakest wrench.

    Args:
      mesh: a ``trimesh.Trimesh`` (or anything :func:`gqjax.geometry.mesh.load_mesh` takes).
      points: (m, 3) contact points.
      normals: (m, 3) inward normals.
      path: output PNG.
      friction: cone half-angle is ``atan(friction)``; scalar or (m,).
      mask: (m,) contacts to draw.
      direction: optional (6,) weakest wrench direction (force, torque): drawn
        as two arrows from the centre (force red, torque purple).
      center: (3,) the torque centre; default the mesh centroid.
      title: figure title.
      tips: optional (m, 3) fingertip sites of a planned hand, drawn with a
        line to their contacts (the hand planner's ``tips``).
      wrist: optional (3,) hand-frame origin, drawn with lines to the tips.
      units: length unit of the axes' labels.
    Returns:
      the PNG path.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from gqjax.geometry.mesh import load_mesh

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
    labelled = set()

    def once(label):
        # One legend entry per kind of line, however many contacts draw it.
        if label in labelled:
            return None
        labelled.add(label)
        return label

    for p, n, m_, k in zip(pts, nrm, mu, keep):
        if not k or not np.all(np.isfinite(p)) or not np.all(np.isfinite(n)):
            continue
        n = n / max(np.linalg.norm(n), 1e-12)
        t1, t2 = _tangents(n)
        ax.scatter(*p, color="black", s=25, label=once("contact"))
        # The cone of pushing forces lies outside the object, opening against
        # n.  Its edges are one line broken by NaNs: twelve 3-D line artists
        # per contact were about a seventh of a picture's CPU time.
        segs = []
        for a in np.linspace(0, 2 * np.pi, CONE_EDGES_DRAWN, endpoint=False):
            edge = n + m_ * (np.cos(a) * t1 + np.sin(a) * t2)
            segs += [p - L * edge / np.linalg.norm(edge), p, np.full(3, np.nan)]
        ax.plot(*np.array(segs[:-1]).T, color="tab:orange", lw=0.8,
                label=once("friction cone edges"))
        ax.plot(*np.stack([p - L * n, p]).T, color="tab:green", lw=1.5,
                label=once("contact normal (inward)"))
    if tips is not None:
        tp = np.asarray(tips, float).reshape(-1, 3)
        ok = np.all(np.isfinite(tp), axis=1)
        ax.scatter(*tp[ok].T, color="tab:blue", marker="^", s=40, label=once("fingertip"))
        for t, p, k in zip(tp, pts, keep):
            if k and np.all(np.isfinite(t)) and np.all(np.isfinite(p)):
                ax.plot(*np.stack([t, p]).T, color="tab:blue", lw=0.8, ls=":")
        if wrist is not None and np.all(np.isfinite(wrist)):
            w = np.asarray(wrist, float).reshape(3)
            ax.scatter(*w, color="tab:blue", marker="s", s=40, label=once("hand (wrist)"))
            for t in tp[ok]:
                ax.plot(*np.stack([w, t]).T, color="tab:blue", lw=1.5,
                        label=once("hand (wrist to fingertip)"))
    c = np.asarray(tm.vertices).mean(axis=0) if center is None else np.asarray(center, float)
    if direction is not None and np.all(np.isfinite(direction)):
        d = np.asarray(direction, float).reshape(6)
        for vec, col, lab in ((d[:3], "tab:red", "weakest force"),
                              (d[3:], "tab:purple", "weakest torque")):
            nv = np.linalg.norm(vec)
            if nv > 1e-9:
                ax.quiver(*c, *(0.5 * size * vec / nv), color=col, lw=2,
                          label=f"{lab} direction")
    if labelled or direction is not None:
        ax.legend(loc="upper left", fontsize=7)
    lo, hi = tm.bounds
    extra = [np.asarray(x, float).reshape(-1, 3) for x in (tips, wrist) if x is not None]
    extra = np.concatenate(extra) if extra else np.zeros((0, 3))
    extra = extra[np.all(np.isfinite(extra), axis=1)]
    if len(extra):   # keep the hand in view
        lo, hi = np.minimum(lo, extra.min(axis=0)), np.maximum(hi, extra.max(axis=0))
    mid, half = (lo + hi) / 2, 0.5 * float(np.max(hi - lo)) + L
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel(f"x ({units})")
    ax.set_ylabel(f"y ({units})")
    ax.set_zlabel(f"z ({units})")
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


def render_convergence(history: dict, path, *, title: Optional[str] = None) -> Path:
    """PNG of planner convergence per optimiser step.

    Args:
      history: a planner's ``history``: ``quality`` (T, S) and, when the
        planner has feasibility, ``valid`` (T, S).  Drawn: the best quality
        so far and the median, both over the valid seeds (so the best line
        is never below the median), and the median of all seeds dashed.
        Steps before any seed is valid have no best/median point; a note
        says so.  Other 1-D entries are drawn as they are when there is no
        ``quality``.
      path: output PNG.
      title: figure title.
    Returns:
      the PNG path.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    drawn = 0
    if "quality" in history:
        q = np.asarray(history["quality"], float)
        q = np.where(np.isfinite(q), q, np.nan)
        valid = np.asarray(history.get("valid", np.ones(q.shape, bool)), bool) & np.isfinite(q)
        qv = np.where(valid, q, np.nan)
        steps = np.arange(len(q))
        any_valid = valid.any(axis=1)
        best = np.maximum.accumulate(np.where(any_valid, np.nanmax(
            np.where(valid, q, -np.inf), axis=1), -np.inf))
        best = np.where(np.isfinite(best), best, np.nan)
        with np.errstate(all="ignore"):
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)   # all-NaN steps
                med_valid = np.nanmedian(qv, axis=1)
                med_all = np.nanmedian(q, axis=1)
        what = "valid seeds" if "valid" in history else "seeds"
        for y, label, style in ((best, f"best so far ({what})", "-"),
                                (med_valid, f"median ({what})", "-"),
                                (med_all, "median (all seeds)", "--")):
            if "valid" not in history and label.startswith("median (all"):
                continue
            if np.isfinite(y).any():
                ax.plot(steps, y, style, label=label)
                drawn += 1
        if not any_valid.any():
            ax.text(0.5, 0.5, "no valid seed at any step", transform=ax.transAxes,
                    ha="center", va="center")
        elif not any_valid[0]:
            first = int(np.argmax(any_valid))
            ax.axvline(first, color="grey", lw=0.6, ls=":")
            ax.text(first, 0.02, f" first valid seed: step {first}", color="grey",
                    fontsize=7, transform=ax.get_xaxis_transform())
    else:
        for k, v in history.items():
            v = np.asarray(v, float)
            if v.ndim == 1 and len(v) > 1 and np.isfinite(v).any():
                ax.plot(np.arange(len(v)), v, label=k)
                drawn += 1
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("Q (signed Ferrari-Canny)")
    if drawn:
        ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, plt, path)


def _save(fig, plt, path) -> Path:
    from matplotlib.layout_engine import TightLayoutEngine

    from gqjax.runtime import atomic_output

    path = Path(path)
    # The layout of fig.tight_layout(), applied once.  tight_layout() leaves a
    # placeholder layout engine on the figure, and savefig then draws the
    # whole figure an extra time (drawing disabled, every artist still laid
    # out) before the real draw: about 15% of a 3-D grasp picture's CPU
    # time, for the same pixels.
    TightLayoutEngine().execute(fig)
    # A temporary name renamed when complete: no half-written PNG on Ctrl-C.
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path
