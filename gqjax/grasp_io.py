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
  shortest round-trip repr, so reading back is exact.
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
import os
from pathlib import Path
from typing import Optional

import numpy as np

SCHEMA = "gqjax-grasps/1"
FORMATS = (".npz", ".json", ".csv")
RESULT_FLOATS = ("value", "lower", "upper")
RESULT_INTS = ("status", "iterations")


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


def _fmt(path) -> str:
    ext = Path(path).suffix.lower()
    if ext not in FORMATS:
        raise GraspFileError(f"{path}: unknown grasp file extension {ext!r} "
                             f"(use one of {', '.join(FORMATS)})")
    return ext


# --- writing ------------------------------------------------------------------

def save_grasps(path, grasps: GraspSet) -> Path:
    """Write ``grasps`` to ``path`` in the format its extension names."""
    path = Path(path)
    ext = _fmt(path)
    meta = dict(grasps.meta)
    meta.setdefault("schema", SCHEMA)
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    if ext == ".npz":
        arrays = {"points": grasps.points, "normals": grasps.normals, "mask": grasps.mask,
                  "friction": grasps.friction, "meta": np.asarray(json.dumps(meta))}
        for k, v in grasps.results.items():
            arrays[f"result_{k}"] = v
        np.savez(path, **arrays)
    elif ext == ".json":
        rows = []
        for i in range(grasps.n_grasps):
            row = {"points": grasps.points[i].tolist(), "normals": grasps.normals[i].tolist(),
                   "mask": grasps.mask[i].tolist(), "friction": grasps.friction[i].tolist()}
            if grasps.results:
                row["result"] = {k: v[i].tolist() for k, v in grasps.results.items()}
            rows.append(row)
        path.write_text(json.dumps({"schema": SCHEMA, "meta": meta, "grasps": rows}))
    else:
        path.write_text(_csv_text(grasps, meta))
    return path


def _csv_text(g: GraspSet, meta: dict) -> str:
    buf = io.StringIO()
    buf.write(f"# {SCHEMA} {json.dumps(meta)}\n")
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

def load_grasps(path) -> GraspSet:
    """Read a grasp file (.npz, .json or .csv) written to the schema.

    Raises:
      GraspFileError: missing file, unknown extension, or schema violation,
        with a one-line message naming the file and the problem.
    """
    path = Path(path)
    ext = _fmt(path)
    if not path.is_file():
        raise GraspFileError(f"{path}: no such grasp file")
    try:
        if ext == ".npz":
            return _load_npz(path)
        if ext == ".json":
            return _load_json(path)
        return _load_csv(path)
    except GraspFileError:
        raise
    except (KeyError, ValueError, TypeError, IndexError, OSError, json.JSONDecodeError) as exc:
        raise GraspFileError(f"{path}: not a {SCHEMA} file ({type(exc).__name__}: {exc})") \
            from exc


def _load_npz(path: Path) -> GraspSet:
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in ("points", "normals") if k not in z.files]
        if missing:
            raise GraspFileError(f"{path}: missing array(s) {missing}")
        meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
        pts = z["points"]
        res = {k[len("result_"):]: z[k] for k in z.files if k.startswith("result_")}
        return GraspSet(pts, z["normals"],
                        z["mask"] if "mask" in z.files else np.ones(pts.shape[:2], bool),
                        z["friction"] if "friction" in z.files else _default_friction(meta),
                        res, meta)


def _default_friction(meta):
    if "friction" in meta:
        return float(meta["friction"])
    raise GraspFileError("no per-contact friction and no meta.friction")


def _load_json(path: Path) -> GraspSet:
    doc = json.loads(path.read_text())
    if not isinstance(doc, dict) or "grasps" not in doc:
        raise GraspFileError(f"{path}: expected an object with a 'grasps' list")
    rows = doc["grasps"]
    meta = doc.get("meta", {})
    if not rows:
        raise GraspFileError(f"{path}: no grasps")
    pts = np.array([r["points"] for r in rows], np.float64)
    nrm = np.array([r["normals"] for r in rows], np.float64)
    mask = np.array([r.get("mask", [True] * len(r["points"])) for r in rows], bool)
    if all("friction" in r for r in rows):
        fr = np.array([np.broadcast_to(r["friction"], (len(r["points"]),)) for r in rows])
    else:
        fr = _default_friction(meta)
    res = {}
    if rows and "result" in rows[0]:
        for k in rows[0]["result"]:
            res[k] = np.array([r["result"][k] for r in rows])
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
    if np.isnan(fr).any():
        fr = np.where(np.isnan(fr), _default_friction(meta), fr)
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


def grasp_file_formats() -> tuple:
    """The extensions :func:`load_grasps` and :func:`save_grasps` accept."""
    return FORMATS


def is_grasp_file(path) -> bool:
    return Path(os.fspath(path)).suffix.lower() in FORMATS
