"""Grasp files: one schema in three formats (.npz, .json, .csv).

Host code (numpy, json, csv); nothing here is traced.

Schema ``gqjax-grasps/1`` (README, "Grasp files"):

* ``points``  (N, m, 3) float64 contact points, in the mesh's frame and units.
* ``normals`` (N, m, 3) float64 contact normals pointing INTO the object.
* ``mask``    (N, m) bool, which contacts a grasp uses (grasps with fewer
  contacts share a file).  Default: all True.
* ``friction`` (N, m) float64 friction coefficient per contact.
* results, all optional, per grasp: ``value``, ``lower``, ``upper``
  (float64), ``status`` (int32, :class:`gqjax.Status` bits),
  ``iterations`` (int32), ``force_closure`` (bool), ``direction`` (N, 6),
  plus any further per-grasp float column a command adds (e.g. ``q_ows``).
* ``meta``: a JSON object (model conventions, units, the writing version).

Layouts:

* ``.npz``: one array per field, ``meta`` as a JSON string.
* ``.json``: ``{"schema", "meta", "grasps": [{"points", "normals", "mask",
  "friction", "result": {...}}]}``.  Floats are written with Python's
  shortest round-trip repr, so reading back is exact.  The file is strict
  JSON: a value with no finite number (an ``INVALID_INPUT`` row's bounds, a
  NaN contact) is ``null``, and ``status`` says why.  Reading maps ``null``
  back to ``-inf`` for ``value``/``lower``, ``+inf`` for ``upper`` (the
  engine's convention for an unknown bound) and NaN elsewhere.
* ``.csv``: one row per contact (``grasp, contact, px, py, pz, nx, ny, nz,
  friction, mask``) with the grasp's results repeated on each of its rows
  (``direction`` as ``d0..d5``); the first line is ``# gqjax-grasps/1`` and
  the meta JSON.  Floats use repr, so the round trip is exact too.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import zipfile
from pathlib import Path
from typing import Optional

import numpy as np

SCHEMA = "gqjax-grasps/1"
FORMATS = (".npz", ".json", ".csv")
RESULT_FLOATS = ("value", "lower", "upper")
RESULT_INTS = ("status", "iterations", "off_surface")


class GraspFileError(ValueError):
    """A grasp file that cannot be read or does not follow the schema."""


@dataclasses.dataclass
class GraspSet:
    """Grasps of one object and (optionally) their results.

    Attributes:
      points: (N, m, 3) contact points.
      normals: (N, m, 3) inward contact normals.
      mask: (N, m) bool.
      friction: (N, m) friction coefficients.
      results: per-grasp arrays, leading dimension N.
      meta: JSON-serialisable metadata.
    """

    points: np.ndarray
    normals: np.ndarray
    mask: np.ndarray
    friction: np.ndarray
    results: dict = dataclasses.field(default_factory=dict)
    meta: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        self.points = np.asarray(self.points, np.float64)
        self.normals = np.asarray(self.normals, np.float64)
        if self.points.ndim != 3 or self.points.shape[-1] != 3:
            raise GraspFileError(f"points must have shape (N, m, 3), got {self.points.shape}")
        if self.normals.shape != self.points.shape:
            raise GraspFileError(f"normals shape {self.normals.shape} differs from points "
                                 f"shape {self.points.shape}")
        shape = self.points.shape[:2]
        self.mask = np.broadcast_to(np.asarray(self.mask, bool), shape).copy()
        try:
            self.friction = np.broadcast_to(np.asarray(self.friction, np.float64), shape).copy()
        except ValueError as exc:
            raise GraspFileError(f"friction does not broadcast to {shape}") from exc
        res = {}
        for k, v in self.results.items():
            v = np.asarray(v)
            if v.shape[:1] != (shape[0],):
                raise GraspFileError(f"result {k!r} has shape {v.shape}, expected leading "
                                     f"dimension {shape[0]}")
            res[k] = v
        self.results = res

    @property
    def n_grasps(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_contacts(self) -> int:
        return int(self.points.shape[1])

    @classmethod
    def from_quality(cls, points, normals, friction, quality, *, mask=None, meta=None,
                     extra: Optional[dict] = None) -> "GraspSet":
        """A GraspSet holding a :class:`gqjax.Quality`'s fields as results."""
        p = np.asarray(points, np.float64)
        res = quality_results(quality)
        res.update({k: np.asarray(v) for k, v in (extra or {}).items()})
        return cls(p, normals, np.ones(p.shape[:2], bool) if mask is None else mask,
                   friction, res, dict(meta or {}))


def quality_results(quality) -> dict:
    """Per-grasp result arrays of a batched :class:`gqjax.Quality` (1-D batch)."""
    return {
        "value": np.asarray(quality.value, np.float64),
        "lower": np.asarray(quality.lower, np.float64),
        "upper": np.asarray(quality.upper, np.float64),
        "status": np.asarray(quality.status, np.int32),
        "iterations": np.asarray(quality.iterations, np.int32),
        "force_closure": np.asarray(quality.force_closure, bool),
        "direction": np.asarray(quality.direction, np.float64),
    }


def strict_json(obj):
    """``obj`` with every non-finite float replaced by None (JSON null).

    Handles dicts, lists, tuples, numpy arrays and scalars, so that
    ``json.dumps(strict_json(x), allow_nan=False)`` never fails on NaN/inf.
    """
    if isinstance(obj, dict):
        return {str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict_json(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        x = float(obj)
        return x if math.isfinite(x) else None
    return obj


def dumps_strict(obj, **kwargs) -> str:
    """``json.dumps`` of :func:`strict_json` (null for NaN/inf), strict."""
    return json.dumps(strict_json(obj), allow_nan=False, **kwargs)


# null in a JSON grasp file: the value each result column reads it back as.
_NULL_AS = {"value": -np.inf, "lower": -np.inf, "upper": np.inf}


def _from_null(x, fill):
    """A nested list with None replaced by ``fill``, as a float array."""
    if isinstance(x, list):
        return [_from_null(v, fill) for v in x]
    return fill if x is None else x


def _fmt(path) -> str:
    ext = Path(path).suffix.lower()
    if ext not in FORMATS:
        raise GraspFileError(f"{path}: unknown grasp file extension {ext!r} "
                             f"(use one of {', '.join(FORMATS)})")
    return ext


# --- writing ------------------------------------------------------------------

def save_grasps(path, grasps: GraspSet) -> Path:
    """Write ``grasps`` to ``path`` in the format its extension names."""
    from gqjax.runtime import atomic_output

    path = Path(path)
    ext = _fmt(path)
    meta = dict(grasps.meta)
    meta.setdefault("schema", SCHEMA)
    # Written under a temporary name and renamed when complete: a failure or
    # Ctrl-C midway leaves no partial file (and an older file intact).
    with atomic_output(path) as tmp:
        if ext == ".npz":
            arrays = {"points": grasps.points, "normals": grasps.normals, "mask": grasps.mask,
                      "friction": grasps.friction, "meta": np.asarray(dumps_strict(meta))}
            for k, v in grasps.results.items():
                arrays[f"result_{k}"] = v
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)
        elif ext == ".json":
            rows = []
            for i in range(grasps.n_grasps):
                row = {"points": grasps.points[i], "normals": grasps.normals[i],
                       "mask": grasps.mask[i], "friction": grasps.friction[i]}
                if grasps.results:
                    row["result"] = {k: v[i] for k, v in grasps.results.items()}
                rows.append(row)
            tmp.write_text(dumps_strict({"schema": SCHEMA, "meta": meta, "grasps": rows}))
        else:
            tmp.write_text(_csv_text(grasps, meta))
    return path


def _csv_text(g: GraspSet, meta: dict) -> str:
    buf = io.StringIO()
    buf.write(f"# {SCHEMA} {dumps_strict(meta)}\n")
    res_cols = []
    for k, v in g.results.items():
        if v.ndim == 1:
            res_cols.append((k, k, None))
        elif v.ndim == 2:
            prefix = "d" if k == "direction" else f"{k}_"
            res_cols += [(f"{prefix}{j}", k, j) for j in range(v.shape[1])]
        else:
            raise GraspFileError(f"result {k!r} of shape {v.shape} has no CSV layout")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["grasp", "contact", "px", "py", "pz", "nx", "ny", "nz", "friction", "mask"]
               + [c for c, _, _ in res_cols])
    for i in range(g.n_grasps):
        tail = []
        for _, k, j in res_cols:
            x = g.results[k][i] if j is None else g.results[k][i, j]
            tail.append(_scalar_text(x))
        for c in range(g.n_contacts):
            w.writerow([i, c, *(repr(float(x)) for x in g.points[i, c]),
                        *(repr(float(x)) for x in g.normals[i, c]),
                        repr(float(g.friction[i, c])), int(g.mask[i, c])] + tail)
    return buf.getvalue()


def _scalar_text(x) -> str:
    x = np.asarray(x)
    if x.dtype == bool:
        return str(int(x))
    if np.issubdtype(x.dtype, np.integer):
        return str(int(x))
    return repr(float(x))


# --- reading ------------------------------------------------------------------

def load_grasps(path, *, friction: Optional[float] = None) -> GraspSet:
    """Read a grasp file (.npz, .json or .csv) written to the schema.

    Args:
      path: the file.
      friction: coefficient for contacts the file gives no friction for
        (the CLI's ``--friction``); the file's ``meta.friction`` otherwise.
    Returns:
      a :class:`GraspSet` with at least one grasp.
    Raises:
      GraspFileError: missing file, unknown extension, or schema violation,
        with a one-line message naming the file and the problem.  Shape
        errors are reported before a missing friction.
    """
    path = Path(path)
    ext = _fmt(path)
    if path.is_dir():
        raise GraspFileError(f"{path}: is a directory, not a grasp file")
    if not path.is_file():
        raise GraspFileError(f"{path}: no such grasp file")
    try:
        if ext == ".npz":
            gs = _load_npz(path)
        elif ext == ".json":
            gs = _load_json(path)
        else:
            gs = _load_csv(path)
    except GraspFileError as exc:
        msg = str(exc)
        raise GraspFileError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    except Exception as exc:  # numpy/zipfile/json/csv raise many types on bad files
        detail = str(exc).splitlines()[0] if str(exc).strip() else ""
        raise GraspFileError(f"{path}: not a {SCHEMA} file ({type(exc).__name__}"
                             f"{': ' + detail[:160] if detail else ''})") from exc
    if gs.n_grasps == 0 or gs.n_contacts == 0:
        raise GraspFileError(f"{path}: no grasps (points has shape {gs.points.shape})")
    return _fill_friction(path, gs, friction)


def _fill_friction(path, gs: GraspSet, friction):
    """Fill missing (NaN) friction from ``friction`` or meta; check it."""
    fr = gs.friction
    missing = np.isnan(fr)
    if missing.any():
        fill = friction if friction is not None else gs.meta.get("friction")
        if fill is None:
            raise GraspFileError(f"{path}: no per-contact friction and no meta.friction "
                                 "(pass --friction MU, or friction= in the API)")
        try:
            fill = float(fill)
        except (TypeError, ValueError):
            raise GraspFileError(f"{path}: meta.friction must be a number, got "
                                 f"{fill!r}") from None
        fr = np.where(missing, fill, fr)
    used = gs.mask
    bad = used & ~(np.isfinite(fr) & (fr > 0))
    if bad.any():
        g, c = (int(x) for x in np.argwhere(bad)[0])
        raise GraspFileError(f"{path}: friction must be finite and > 0 on every used contact; "
                             f"{int(bad.sum())} not (first: grasp {g} contact {c} has "
                             f"{float(fr[g, c])!r})")
    gs.friction = fr
    return gs


def _load_npz(path: Path) -> GraspSet:
    # np.load treats a file that is not a zip archive as a pickle and then
    # complains about allow_pickle; say what is wrong instead.
    if not zipfile.is_zipfile(path):
        raise GraspFileError(f"{path}: not an .npz archive (empty, corrupt or another format)")
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in ("points", "normals") if k not in z.files]
        if missing:
            raise GraspFileError(f"{path}: missing array(s) {missing}"
                                 + (" (the archive is empty)" if not z.files else ""))
        meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
        if not isinstance(meta, dict):
            raise GraspFileError(f"{path}: meta must be a JSON object")
        pts = z["points"]
        res = {k[len("result_"):]: z[k] for k in z.files if k.startswith("result_")}
        return GraspSet(pts, z["normals"],
                        z["mask"] if "mask" in z.files else np.ones(pts.shape[:2], bool),
                        z["friction"] if "friction" in z.files else np.nan,
                        res, meta)


def _load_json(path: Path) -> GraspSet:
    doc = json.loads(path.read_text())
    if not isinstance(doc, dict) or "grasps" not in doc:
        raise GraspFileError(f"{path}: expected an object with a 'grasps' list")
    rows = doc["grasps"]
    meta = doc.get("meta", {}) or {}
    if not isinstance(rows, list) or not rows:
        raise GraspFileError(f"{path}: no grasps")
    if not isinstance(meta, dict):
        raise GraspFileError(f"{path}: meta must be a JSON object")
    if not all(isinstance(r, dict) and "points" in r and "normals" in r for r in rows):
        raise GraspFileError(f"{path}: every grasp needs 'points' and 'normals'")
    try:
        pts = np.array([_from_null(r["points"], np.nan) for r in rows], np.float64)
        nrm = np.array([_from_null(r["normals"], np.nan) for r in rows], np.float64)
    except ValueError as exc:
        raise GraspFileError(f"{path}: points/normals are not (N, m, 3) arrays of numbers "
                             f"(grasps differ in shape?)") from exc
    # Shapes first: a friction problem is reported only for a well-formed file.
    GraspSet(pts, nrm, True, 0.5)
    m = pts.shape[1]
    mask = np.array([r.get("mask", [True] * m) for r in rows], bool)
    fr = np.array([np.broadcast_to(np.asarray(_from_null(r["friction"], np.nan), float), (m,))
                   if "friction" in r else np.full(m, np.nan) for r in rows])
    res = {}
    if rows and "result" in rows[0]:
        for k in rows[0]["result"]:
            fill = _NULL_AS.get(k, np.nan)
            res[k] = np.array([_from_null(r["result"][k], fill) for r in rows])
        res = _result_dtypes(res)
    return GraspSet(pts, nrm, mask, fr, res, meta)


def _result_dtypes(res: dict) -> dict:
    out = {}
    for k, v in res.items():
        if k in RESULT_INTS:
            out[k] = v.astype(np.int32)
        elif k == "force_closure":
            out[k] = v.astype(bool)
        else:
            out[k] = v.astype(np.float64)
    return out


def _load_csv(path: Path) -> GraspSet:
    text = path.read_text()
    first, _, body = text.partition("\n")
    meta = {}
    if first.startswith("#"):
        head = first[1:].strip()
        if head.startswith(SCHEMA):
            head = head[len(SCHEMA):].strip()
        meta = json.loads(head) if head else {}
    else:
        body = text
    reader = csv.DictReader(io.StringIO(body))
    need = {"grasp", "contact", "px", "py", "pz", "nx", "ny", "nz"}
    if reader.fieldnames is None or not need <= set(reader.fieldnames):
        raise GraspFileError(f"{path}: CSV header must contain {sorted(need)}")
    rows = list(reader)
    if not rows:
        raise GraspFileError(f"{path}: no grasps")
    gi = np.array([int(r["grasp"]) for r in rows])
    ci = np.array([int(r["contact"]) for r in rows])
    N, m = int(gi.max()) + 1, int(ci.max()) + 1
    pts = np.zeros((N, m, 3))
    nrm = np.zeros((N, m, 3))
    mask = np.zeros((N, m), bool)
    fr = np.full((N, m), np.nan)
    for r, g, c in zip(rows, gi, ci):
        pts[g, c] = [float(r["px"]), float(r["py"]), float(r["pz"])]
        nrm[g, c] = [float(r["nx"]), float(r["ny"]), float(r["nz"])]
        mask[g, c] = bool(int(r.get("mask", 1) or 1))
        if r.get("friction") not in (None, ""):
            fr[g, c] = float(r["friction"])
    base = {"grasp", "contact", "px", "py", "pz", "nx", "ny", "nz", "friction", "mask"}
    extra = [f for f in reader.fieldnames if f not in base]
    first_row = {}
    for r, g in zip(rows, gi):
        first_row.setdefault(int(g), r)
    res: dict = {}
    dcols = sorted((f for f in extra if f[:1] == "d" and f[1:].isdigit()), key=lambda f: int(f[1:]))
    for f in extra:
        if f in dcols:
            continue
        res[f] = np.array([float(first_row[g][f]) for g in range(N)])
    if dcols:
        res["direction"] = np.array([[float(first_row[g][f]) for f in dcols] for g in range(N)])
    return GraspSet(pts, nrm, mask, fr, _result_dtypes(res), meta)
