"""The ``gqjax`` command line.

Subcommands: demo, score, plan, ows, validate, common-grasp, bench, render.
Every command takes ``--config FILE|PRESET`` (YAML; presets in configs/), lets
flags override it, prints a one-line error without a traceback unless
``--debug`` is given, and exits with:

* 0 success;
* 1 unexpected internal error (rerun with --debug and report it);
* 2 bad command line (argparse's convention);
* 3 bad input file (missing, unreadable, not the schema);
* 4 a capability or optional dependency this install lacks.

This is the only module (with the benchmarks) that reads configs/.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_INPUT, EXIT_MISSING = 0, 1, 2, 3, 4
EXIT_BROKEN_PIPE = 141      # 128 + SIGPIPE, what a Unix tool's shell reports


class CLIError(Exception):
    """An error reported as one line with an exit code."""

    def __init__(self, message: str, code: int = EXIT_USAGE):
        super().__init__(message)
        self.code = code


# --- configs --------------------------------------------------------------------

def config_dirs() -> list:
    """Where presets are looked up: the installed copy, then the source tree."""
    here = Path(__file__).resolve().parent           # gqjax/cli
    return [here.parent / "configs", here.parents[2] / "configs"]


def preset_names() -> list:
    names = set()
    for d in config_dirs():
        if d.is_dir():
            names |= {p.stem for p in d.glob("*.yaml")}
    return sorted(names)


def load_config(spec: Optional[str]) -> dict:
    """A YAML config by path or preset name ({} for None)."""
    import yaml

    if spec is None:
        return {}
    path = Path(spec)
    if not path.is_file():
        for d in config_dirs():
            cand = d / f"{spec}.yaml"
            if cand.is_file():
                path = cand
                break
        else:
            raise CLIError(f"config {spec!r} is neither a file nor a preset "
                           f"({', '.join(preset_names())})", EXIT_INPUT)
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise CLIError(f"{path}: invalid YAML ({str(exc).splitlines()[0]})", EXIT_INPUT) from exc
    if not isinstance(doc, dict):
        raise CLIError(f"{path}: a config must be a YAML mapping", EXIT_INPUT)
    return doc


def _cone(value):
    if value is None:
        return None
    if isinstance(value, str) and value != "exact":
        try:
            return int(value)
        except ValueError as exc:
            raise CLIError(f"--cone must be 'exact' or an integer, got {value!r}") from exc
    return value


def _torque(value):
    if value is None or value == "radius":
        return value
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise CLIError(f"--torque-scale must be 'radius' or a number, got {value!r}") from exc


def model_settings(cfg: dict, args) -> dict:
    """Model fields from the config's ``model`` section, overridden by flags."""
    base = {"friction": 0.5, "cone": "exact", "norm": "l1", "torque_scale": "radius",
            "center": "com", "soft_finger": None}
    base.update(cfg.get("model", {}) or {})
    for key in ("friction", "cone", "norm", "torque_scale", "soft_finger"):
        v = getattr(args, key, None)
        if v is not None:
            base[key] = v
    if getattr(args, "center", None) is not None:
        base["center"] = args.center
    base["cone"] = _cone(base["cone"])
    base["torque_scale"] = _torque(base["torque_scale"])
    return base


def build_model(settings: dict, mesh):
    """A :class:`gqjax.GraspModel` resolved on ``mesh`` (radius preset, centre)."""
    from gqjax import GraspModel

    center = settings["center"]
    if isinstance(center, str) and center not in ("com", "origin"):
        try:
            center = [float(x) for x in center.split(",")]
        except ValueError as exc:
            raise CLIError(f"--center must be 'com', 'origin' or x,y,z, got {center!r}") from exc
    if center == "origin":
        center = None
    try:
        model = GraspModel(friction=float(settings["friction"]), cone=settings["cone"],
                           norm=settings["norm"], torque_scale=settings["torque_scale"],
                           center=None if isinstance(center, str) or center is None
                           else np.asarray(center, float),
                           soft_finger=settings.get("soft_finger"),
                           tangent_frame=settings.get("tangent_frame") or "gqjax",
                           soft_model=settings.get("soft_model") or "elliptic")
        if isinstance(center, str) or isinstance(model.torque_scale, str):
            model = model.resolve(mesh, center="com" if center == "com" else "keep")
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    return model


def solver_settings(cfg: dict, args) -> dict:
    s = dict(cfg.get("solver", {}) or {})
    if getattr(args, "tol", None) is not None:
        s["tol"] = args.tol
    if getattr(args, "max_iters", None) is not None:
        s["max_iters"] = args.max_iters
    return {k: s.get(k) for k in ("tol", "max_iters")}


# --- inputs ---------------------------------------------------------------------

def length_factor(args) -> float:
    """Metres per unit of the input mesh and grasp file (``--units``, ``--scale``)."""
    from gqjax.geometry.mesh import UNITS

    units = getattr(args, "units", None) or "m"
    scale = getattr(args, "scale", None)
    return UNITS[units] * (1.0 if scale is None else float(scale))


def read_mesh(spec: Optional[str], default: str = "cylinder", factor: float = 1.0):
    """A checked mesh, in metres, from a file (any format trimesh reads) or a
    built-in object name.

    Every command loads its meshes here (through :func:`gqjax.geometry.mesh.load_mesh`),
    so an unreadable or degenerate mesh is refused the same way everywhere.

    Args:
      spec: file path or built-in name; None for ``default``.
      default: built-in used when ``spec`` is None.
      factor: metres per mesh unit (``--units``/``--scale``); the size
        warning is given after scaling.
    Returns:
      ``(trimesh.Trimesh, label)``.
    Raises:
      CLIError: missing, unparseable or degenerate mesh (exit 3).
    """
    from gqjax.geometry import mesh as contacts
    from gqjax.geometry.surface import BUILTIN_OBJECTS, builtin_object

    name = spec or default
    builtin = name in BUILTIN_OBJECTS and not Path(name).exists()
    try:
        mesh = builtin_object(name) if builtin else contacts.load_mesh(name, check=False)
    except FileNotFoundError:
        raise CLIError(f"{name}: no such mesh file (or built-in object: "
                       f"{', '.join(BUILTIN_OBJECTS)})", EXIT_INPUT) from None
    except ValueError as exc:   # MeshError: one line naming the file already
        raise CLIError(str(exc), EXIT_INPUT) from None
    if factor != 1.0:
        mesh = mesh.copy()
        mesh.apply_scale(factor)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", contacts.MeshScaleWarning)
            contacts.check_mesh(mesh)
    except contacts.MeshError as exc:
        raise CLIError(f"{name}: {exc}", EXIT_INPUT) from None
    for w in caught:   # one plain line naming the file, not Python's warning format
        warn(f"{name}: {w.message}")
    label = f"builtin:{name}" if builtin else str(name)
    return _warn_open(mesh, label), label


def _warn_open(mesh, name):
    if not mesh.is_watertight:
        warn(f"{name} is not watertight; the centre of mass falls back to the vertex centroid")
    return mesh


def read_grasps(path: str, friction: Optional[float] = None, factor: float = 1.0):
    """A grasp file, points in metres; ``friction`` fills contacts without one."""
    from gqjax.io.grasp_files import GraspFileError, load_grasps

    try:
        gs = load_grasps(path, friction=friction)
    except GraspFileError as exc:
        raise CLIError(str(exc), EXIT_INPUT) from None
    if factor != 1.0:
        gs.points = gs.points * factor
    return gs


def check_contacts_on_surface(mesh, gs, quiet: bool = False):
    """Per-grasp distance of the farthest used contact from the surface.

    Returns:
      ``(distance (N,), off (N,) bool, tol)``; prints one warning line when
      any grasp is off the surface by more than
      ``defaults.SURFACE_DISTANCE_TOL_REL`` of the mesh's largest extent.
    """
    from gqjax import defaults
    from gqjax.geometry import mesh as contacts

    extent = float(np.max(mesh.extents))
    tol = defaults.SURFACE_DISTANCE_TOL_REL * extent
    n_used = int(gs.mask.sum())
    bar = Progress(n_used, "surface check", not quiet and n_used >= 20_000, unit="contact")
    try:
        d = contacts.surface_distance(mesh, gs.points, gs.mask, progress=bar)
    finally:
        bar.close()
    off = np.nan_to_num(d, nan=0.0) > tol
    if off.any():
        warn(f"{int(off.sum())} of {gs.n_grasps} grasps have a contact farther than "
             f"{tol:.3g} m from the mesh surface (up to {np.nanmax(d):.3g} m): wrong units "
             "(--units), frame or mesh? (columns off_surface, surface_distance)")
    return d, off, tol


# --- warnings, progress ------------------------------------------------------------

_warned: set = set()


def warn(message: str):
    """One ``warning:`` line on stderr, each distinct message once."""
    if message in _warned:
        return
    _warned.add(message)
    print(f"warning: {message}", file=sys.stderr)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """``warnings.showwarning`` for the CLI: one line, no source path."""
    warn(str(message).splitlines()[0] if str(message) else category.__name__)


class Progress:
    """A tqdm progress bar on stderr, with rate and ETA.

    Enabled unless ``--quiet``.  In a terminal it redraws every second even
    between updates (a first chunk includes XLA's compile: tens of seconds
    with no update); piped to a file it writes a line every 10 s at most.
    Called as ``progress(done, total)``, the API's progress signature.
    """

    def __init__(self, total: int, label: str, enabled: bool = True, unit: str = "grasp"):
        self.bar = None
        self.done = 0
        self._stop = None
        if not enabled or total <= 0:
            return
        from tqdm import tqdm

        import os

        tty = sys.stderr.isatty()
        try:
            size = os.get_terminal_size(sys.stderr.fileno()) if tty else None
        except (OSError, ValueError):
            size = None
        cols = size.columns if size and size.lines > 0 else 0
        # A pseudo-terminal that reports no size (some CI runners, script(1))
        # makes tqdm draw nothing (it hides bars below "row 0"): fix a size.
        width = {} if cols >= 20 else {"ncols": 80, "nrows": 24}
        self.bar = tqdm(total=int(total), desc=label, unit=unit, unit_scale=True,
                        file=sys.stderr, mininterval=0.2 if tty else 10.0,
                        dynamic_ncols=cols >= 20, leave=False, **width)
        if tty:
            import threading

            self._stop = threading.Event()

            def tick():
                while not self._stop.wait(1.0):
                    try:
                        self.bar.refresh()
                    except Exception:
                        return

            threading.Thread(target=tick, daemon=True).start()

    def __call__(self, done: int, total: int):
        if self.bar is not None:
            if total != self.bar.total:
                self.bar.total = int(total)
            self.bar.update(max(int(done) - self.done, 0))
        self.done = int(done)

    def close(self):
        if self._stop is not None:
            self._stop.set()
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


# --- outputs: checked before any work ---------------------------------------------

def check_output(path, kind: str, flag: str = "--out"):
    """Refuse an output path that cannot be written, before computing.

    Args:
      path: the path given (None: nothing to check).
      kind: ``"grasps"`` (.npz/.json/.csv), ``"png"`` or ``"dir"`` (a report
        folder, created if missing, files in it overwritten).
      flag: the option, for the message.
    Raises:
      CLIError: exit 2, one line.
    """
    import os

    from gqjax.io.grasp_files import FORMATS

    if path is None:
        return
    p = Path(path)
    if kind == "dir":
        if p.exists() and not p.is_dir():
            raise CLIError(f"{flag} {p}: exists and is not a folder")
    else:
        if p.is_dir():
            raise CLIError(f"{flag} {p}: is a folder; give a file name")
        ext = p.suffix.lower()
        want = FORMATS if kind == "grasps" else (".png",)
        if ext not in want:
            raise CLIError(f"{flag} {p}: unknown extension {ext or '(none)'!r} "
                           f"(use {', '.join(want)})")
    anc = p.parent if kind != "dir" else p
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise CLIError(f"{flag} {p}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise CLIError(f"{flag} {p}: {anc} is not writable")


def refuse_if_too_big(estimate: float, what: str, on_device: bool = True):
    """Exit 2 before the work when ``estimate`` bytes will not fit."""
    from gqjax.runtime import check_memory

    msg = check_memory(estimate, what, on_device=on_device)
    if msg:
        raise CLIError(msg)


# --- output helpers ---------------------------------------------------------------

def status_counts(status) -> dict:
    """Count of grasps carrying each :class:`gqjax.Status` flag (not exclusive)."""
    from gqjax import Status

    st = np.asarray(status)
    return {f.name: int(np.sum((st & int(f)) != 0)) for f in Status}


def status_names(bits: int) -> str:
    """``"CONVERGED|NOT_FORCE_CLOSURE"`` for a status value."""
    from gqjax import Status

    names = [f.name for f in Status if bits & int(f)]
    return "|".join(names) if names else "-"


# Exclusive outcomes of a solve, each grasp in exactly one (README, "Summaries").
OUTCOMES = (
    ("converged, force closure",
     "Q > 0, certified to the tolerance (exact for k-edge cones)"),
    ("converged, not force closure",
     "Q <= 0: minus the origin's distance from the wrench space"),
    ("converged, on the boundary",
     "|Q| within rounding of 0 (BOUNDARY): neither force closure nor its absence claimed"),
    ("bounded only",
     "stopped early (DEGENERATE, MAX_ITERATIONS, CAPACITY): Q is a certified lower bound"),
    ("invalid input",
     "NaN/inf, zero normal, bad friction or no contact: no value (null in JSON)"),
)
INVALID = 4   # index of "invalid input" in OUTCOMES


def outcome_masks(status) -> list:
    """Boolean masks of the :data:`OUTCOMES`, in order (they partition)."""
    from gqjax import Status

    st = np.asarray(status).astype(np.int64)
    inv = (st & int(Status.INVALID_INPUT)) != 0
    conv = ((st & int(Status.CONVERGED)) != 0) & ~inv
    nfc = (st & int(Status.NOT_FORCE_CLOSURE)) != 0
    # BOUNDARY (engines that have it): converged at Q = 0 to rounding.
    bnd = (st & int(getattr(Status, "BOUNDARY", 0))) != 0
    return [conv & ~nfc & ~bnd, conv & nfc, conv & ~nfc & bnd, ~inv & ~conv, inv]


def outcome_counts(status) -> dict:
    return {name: int(m.sum()) for (name, _), m in zip(OUTCOMES, outcome_masks(status))}


def print_outcomes(status, file=None):
    """The exclusive outcome table, then the flags (a grasp may carry several)."""
    file = file or sys.stdout
    counts = outcome_counts(status)
    print_table([(name, counts[name], meaning) for name, meaning in OUTCOMES],
                ["outcome", "grasps", "meaning"], file=file, left=(0, 2))
    flags = {k: v for k, v in status_counts(status).items() if v}
    print("status flags (a grasp may carry several): "
          + (", ".join(f"{k} {v}" for k, v in flags.items()) or "none"), file=file)


def print_table(rows: Sequence[Sequence], header: Sequence[str], file=None,
                left: Sequence[int] = ()):
    """A plain-text table; columns in ``left`` are left-aligned."""
    file = file or sys.stdout
    cells = [[str(c) for c in header]] + [[_cell(c) for c in r] for r in rows]
    width = [max(len(r[j]) for r in cells) for j in range(len(header))]
    for i, r in enumerate(cells):
        print("  ".join(c.ljust(w) if j in left else c.rjust(w)
                        for j, (c, w) in enumerate(zip(r, width))).rstrip(), file=file)
        if i == 0:
            print("  ".join("-" * w for w in width), file=file)


def _cell(c):
    if isinstance(c, float):
        return f"{c:.6g}"
    return str(c)


def quality_summary(q, seconds: float) -> list:
    """Rows of the score summary; Q statistics over grasps with a value."""
    v = np.asarray(q.value, float)
    n = len(v)
    valid = ~outcome_masks(q.status)[INVALID] & np.isfinite(v)
    fin = v[valid]
    none = "n/a (no valid grasp)"
    gap = (np.asarray(q.upper, float) - np.asarray(q.lower, float))[valid]
    gap = gap[np.isfinite(gap)]
    return [("grasps", n), ("force closure (certified)", int(np.asarray(q.force_closure).sum())),
            ("Q max", float(fin.max()) if len(fin) else none),
            ("Q median", float(np.median(fin)) if len(fin) else none),
            ("gap max (upper - lower)", float(gap.max()) if len(gap) else none),
            ("seconds", round(seconds, 3)), ("grasps/s", round(n / max(seconds, 1e-9), 1))]


def _model_meta(model) -> dict:
    c = None if model.center is None else [float(x) for x in np.asarray(model.center)]
    return {"friction": float(np.mean(np.asarray(model.friction))), "cone": model.cone,
            "norm": model.norm, "torque_scale": float(np.asarray(model.torque_scale)),
            "center": c, "soft_finger": None if model.soft_finger is None
            else float(model.soft_finger), "units": "m",
            "tangent_frame": model.tangent_frame if isinstance(model.tangent_frame, str)
            else repr(model.tangent_frame), "soft_model": model.soft_model,
            "conventions": "points in metres; normals point into the object"}


# --- commands ---------------------------------------------------------------------

def cmd_score(args) -> int:
    import gqjax
    from gqjax.io.grasp_files import GraspSet, save_grasps

    check_output(args.out, "grasps")
    check_output(args.histogram, "png", "--histogram")
    cfg, factor, mesh, mesh_name = read_inputs(args)
    gs = read_grasps(args.grasps, friction=args.friction, factor=factor)
    settings = model_settings(cfg, args)
    model = build_model(settings, mesh)
    dist, off, tol = check_contacts_on_surface(mesh, gs, args.quiet)
    friction = gs.friction if args.friction is None else np.full(gs.mask.shape, args.friction)
    model = model.replace(friction=np.asarray(friction, float))
    sv = solver_settings(cfg, args)
    bar = Progress(gs.n_grasps, "score", not args.quiet)
    t0 = time.perf_counter()
    peer = cfg.get("peer")
    if peer is not None:
        # A peer preset (configs/dexnet*.yaml, graspit.yaml): the peer's own
        # number goes into result.value; gqjax's certified signed value stays
        # in result.lower and result.gqjax_value (README, "Coming from ...").
        from gqjax.metrics import peers

        try:
            pq = peers.quality(gs.points, gs.normals, model, peer, mask=gs.mask)
        except ValueError as exc:
            raise CLIError(str(exc)) from exc
        q = pq.certified
        peer_extra = {"value": pq.peer_value, "gqjax_value": np.asarray(q.value, float)}
    else:
        q = gqjax.ferrari_canny(gs.points, gs.normals, model, mask=gs.mask, tol=sv["tol"],
                                max_iters=sv["max_iters"], progress=bar)
        peer_extra = {}
    np.asarray(q.value)                  # waits for the device
    dt = time.perf_counter() - t0
    bar.close()
    meta = dict(gs.meta)
    meta.update({"mesh": mesh_name, "model": _model_meta(model), "gqjax": gqjax.__version__,
                 "metric": "ferrari_canny", "units": "m", "surface_distance_tol": tol})
    if peer is not None:
        meta.update({"peer": peer, "value": f"{peer}'s own number; gqjax's certified signed "
                     "value is in lower and gqjax_value"})
    out = GraspSet.from_quality(gs.points, gs.normals, friction, q, mask=gs.mask, meta=meta,
                                extra={"surface_distance": dist,
                                       "off_surface": off.astype(np.int32), **peer_extra})
    if args.out:
        save_grasps(args.out, out)
    print(f"scored {gs.n_grasps} grasps of {mesh_name} ({model.norm}, cone {model.cone}, "
          f"mu {meta['model']['friction']:.3g})")
    print_table(quality_summary(q, dt) + [("off the surface", int(off.sum()))], ["", "value"],
                left=(0,))
    print_outcomes(q.status)
    if args.out:
        print(f"wrote {args.out}")
    if args.histogram:
        from gqjax.io.render import render_histogram

        render_histogram({"Q": np.asarray(q.value)}, args.histogram, title=mesh_name)
        print(f"wrote {args.histogram}")
    return EXIT_OK


def import_feature(module: str, what: str):
    """An optional feature's module, or a one-line exit naming what is missing
    (e.g. MuJoCo for the physics validation)."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise CLIError(f"{what} unavailable: {exc}", EXIT_MISSING) from None


def read_inputs(args):
    """What every command on a mesh reads first: ``(config, length factor,
    mesh, mesh name)``, each checked (an unknown --config, bad --units or
    --scale, or an unreadable mesh exits with one line)."""
    cfg = load_config(args.config)
    factor = length_factor(args)
    mesh, mesh_name = read_mesh(args.mesh, factor=factor)
    return cfg, factor, mesh, mesh_name


def cmd_render(args) -> int:
    from gqjax.io.render import render_grasp

    check_output(args.out, "png")
    _, factor, mesh, mesh_name = read_inputs(args)   # an unknown --config fails here too
    gs = read_grasps(args.grasps, friction=0.5, factor=factor)  # friction: drawing only
    idx = args.index
    if idx is None:
        v = gs.results.get("value")
        idx = int(np.nanargmax(np.where(np.isfinite(v), v, -np.inf))) \
            if v is not None and np.isfinite(v).any() else 0
    if not 0 <= idx < gs.n_grasps:
        raise CLIError(f"--index {idx} out of range (file has {gs.n_grasps} grasps)")
    center = gs.meta.get("model", {}).get("center")
    direction = gs.results["direction"][idx] if "direction" in gs.results else None
    title = f"{mesh_name} grasp {idx}"
    if "value" in gs.results:
        title += f"  Q = {float(gs.results['value'][idx]):.4g}"
    render_grasp(mesh, gs.points[idx], gs.normals[idx], args.out,
                 friction=gs.friction[idx], mask=gs.mask[idx], direction=direction,
                 center=center, title=title)
    print(f"wrote {args.out}")
    return EXIT_OK


def plan_options(args, cfg) -> dict:
    """The planner's settings: config ``plan`` section, overridden by flags."""
    pc = dict(cfg.get("plan", {}) or {})
    pc.pop("object", None)   # the mesh actually used is recorded instead
    for key in ("hand", "num_seeds", "steps", "seed", "n_contacts"):
        v = getattr(args, key, None)
        if v is not None:
            pc[key] = v
    pc.setdefault("hand", "three_finger")
    pc.setdefault("num_seeds", 256)
    pc.setdefault("steps", 200)
    pc.setdefault("seed", 0)
    for key in ("num_seeds", "steps", "n_contacts"):
        if key in pc and (int(pc[key]) != pc[key] or int(pc[key]) < (0 if key == "steps" else 1)):
            raise CLIError(f"plan.{key} must be a positive integer, got {pc[key]!r}")
    from gqjax import defaults

    refuse_if_too_big(int(pc["num_seeds"]) * defaults.PLAN_BYTES_PER_SEED,
                      f"--seeds {int(pc['num_seeds'])}")
    return pc


def cached_sdf_grid(mesh, enabled: bool = True):
    """The hand planner's SDF grid of ``mesh``, from the user's cache if there.

    Building the grid (48^3 signed distances) costs seconds on a CPU on every
    run, compiled or not; it depends only on the mesh, the resolution, the
    dtype and the code that builds it, which together key the cache file
    (``<cache dir>/gqjax/sdf/<sha256>.npz``, next to the compilation cache).

    Args:
      mesh: the ``trimesh.Trimesh`` the planner gets.
      enabled: False builds the grid without touching the cache (--no-cache).
    Returns:
      a :class:`gqjax.geometry.surface.SDFGrid`.
    """
    import hashlib

    import jax.numpy as jnp

    from gqjax import runtime
    from gqjax.geometry import surface
    from gqjax._version import __version__
    from gqjax.runtime import atomic_output

    def build():
        return surface.prepare_surface(mesh).sdf_grid()

    dtype = np.dtype(jnp.result_type(float))
    if not enabled:
        return build()
    h = hashlib.sha256()
    for part in (np.ascontiguousarray(mesh.vertices, np.float64).tobytes(),
                 np.ascontiguousarray(mesh.faces, np.int64).tobytes(),
                 f"{surface.SDF_RESOLUTION} {surface.SDF_PADDING_REL} {dtype} "
                 f"{__version__}".encode(), Path(surface.__file__).read_bytes()):
        h.update(part)
    path = runtime.default_cache_dir().parent / "sdf" / f"{h.hexdigest()}.npz"
    try:
        with np.load(path) as z:
            return surface.SDFGrid(*(jnp.asarray(z[k], dtype) for k in surface.SDFGrid._fields))
    except Exception:  # missing or unreadable: rebuild (and rewrite) it
        pass
    grid = build()
    try:
        with atomic_output(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, **{k: np.asarray(v) for k, v in grid._asdict().items()})
    except OSError:
        pass   # a read-only cache only costs the rebuild
    return grid


def _plan(args, cfg, mesh, mesh_name, pc):
    import jax

    from gqjax import hands, plan

    model = build_model(model_settings(cfg, args), mesh)
    key = jax.random.PRNGKey(int(pc["seed"]))
    hand = None
    if pc["hand"] != "contacts":
        name = pc["hand"]
        if name in hands.BUILTIN_HANDS:
            hand = getattr(hands, name)()
        elif Path(name).is_file():
            raise CLIError(f"hand {name!r}: external MJCF hands need fingertip site names; "
                           "use the Python API gqjax.hands.load_hand(path, fingertips=...)")
        else:
            raise CLIError(f"unknown hand {name!r} (built-in: {', '.join(hands.BUILTIN_HANDS)}, "
                           "or 'contacts')")
    bar = Progress(int(pc["steps"]) + 1, "plan (step 1 compiles)", not args.quiet, unit="step")
    try:
        if hand is None:
            res = plan.plan_contacts(mesh, int(pc.get("n_contacts", 3)), model,
                                     num_seeds=int(pc["num_seeds"]), steps=int(pc["steps"]),
                                     key=key, progress=bar)
        else:
            grid = cached_sdf_grid(mesh, enabled=not (args.no_cache or _cache_disabled()))
            res = plan.plan_hand(mesh, hand, model, num_seeds=int(pc["num_seeds"]),
                                 steps=int(pc["steps"]), key=key, progress=bar,
                                 sdf_grid=grid)
    finally:
        bar.close()
    return res, model, pc


def _write_plan_report(res, model, pc, mesh, mesh_name, out: Path, top: int) -> list:
    """Write the report folder (all files or none: built aside, moved in)."""
    import gqjax
    from gqjax.io.grasp_files import GraspSet, dumps_strict, save_grasps
    from gqjax.io.render import render_convergence, render_grasp, render_histogram
    from gqjax.runtime import atomic_output

    q = res.quality
    value = np.asarray(q.value, float)
    S = len(value)
    meta = {"mesh": mesh_name, "model": _model_meta(model), "gqjax": gqjax.__version__,
            "units": "m", "planner": {k: v for k, v in pc.items()}}
    gs = GraspSet.from_quality(np.asarray(res.points), np.asarray(res.normals),
                               np.full(np.asarray(res.points).shape[:2],
                                       meta["model"]["friction"]), q, meta=meta)
    names = []
    with atomic_output(out, directory=True) as tmp:
        save_grasps(tmp / "grasps.npz", gs)
        names.append("grasps.npz")
        render_histogram({"planned": value, "initial": np.asarray(res.initial_quality)},
                         tmp / "quality_histogram.png", title=f"{mesh_name}: Q")
        names.append("quality_histogram.png")
        render_convergence(res.history, tmp / "convergence.png",
                           title=f"planner convergence on {mesh_name}")
        names.append("convergence.png")
        center = None if model.center is None else np.asarray(model.center)
        tips = getattr(res, "tips", None)
        wrist = getattr(res, "wrist_pos", None)
        tips, wrist = (None if a is None else np.asarray(a) for a in (tips, wrist))
        points, normals, direction = (np.asarray(a) for a in (res.points, res.normals,
                                                              q.direction))
        for i in range(min(top, S)):
            render_grasp(mesh, points[i], normals[i],
                         tmp / f"grasp_{i}.png", friction=meta["model"]["friction"],
                         direction=direction[i], center=center,
                         tips=None if tips is None else tips[i],
                         wrist=None if wrist is None else wrist[i],
                         title=f"{mesh_name} #{i}  Q = {value[i]:.4g}")
            names.append(f"grasp_{i}.png")
        valid = ~outcome_masks(q.status)[INVALID] & np.isfinite(value)
        summary = {"mesh": mesh_name, "seeds": int(pc["num_seeds"]), "grasps": S,
                   "force_closure": int(np.asarray(q.force_closure).sum()),
                   "best_q": float(value[valid].max()) if valid.any() else None,
                   "median_q": float(np.median(value[valid])) if valid.any() else None,
                   "wall_time_s": float(res.wall_time), "units": "m",
                   "outcomes": outcome_counts(q.status),
                   "outcome_meanings": dict(OUTCOMES),
                   "status_flags": status_counts(q.status),
                   "model": meta["model"], "planner": meta["planner"]}
        hand = _hand_validity(res)
        if hand is not None:
            ok = hand["valid"]
            summary["hand"] = {
                "valid": int(ok.sum()),
                "valid_force_closure": int((ok & np.asarray(q.force_closure, bool)).sum()),
                "penetration_tol_mm": hand["tol_mm"],
                "max_penetration_mm_valid": float(hand["depth_mm"][ok].max()) if ok.any()
                else None,
                "penetration_mm": hand["depth_mm"].tolist()}
        (tmp / "summary.json").write_text(dumps_strict(summary, indent=2, default=str))
        names.append("summary.json")
    return [out / n for n in names]


def _print_plan(res, mesh_name, top: int):
    # Host copies first: indexing device arrays one row at a time compiles
    # (or loads) a small program per field.
    import jax

    q = jax.tree_util.tree_map(np.asarray, res.quality)
    value = np.asarray(q.value, float)
    hand = _hand_validity(res)
    rows = []
    for i in range(min(top, len(value))):
        row = (i, float(value[i]), float(q.upper[i]), bool(q.force_closure[i]),
               int(q.iterations[i]), status_names(int(q.status[i])))
        if hand is not None:
            row += (bool(hand["valid"][i]), f"{hand['depth_mm'][i]:.2f}")
        rows.append(row)
    info = getattr(res, "info", None) or {}
    if info.get("method") == "bundle":
        what = (f"{len(value)} distinct grasps of {info['runs']} ascents, "
                f"{info['evaluations']} evaluations")
        every = f"all {len(value)} grasps"
    else:
        what, every = f"{len(value)} seeds", f"all {len(value)} seeds"
    print(f"best grasps on {mesh_name} ({what}, {res.wall_time:.1f} s incl. compilation):")
    head = ["rank", "Q (certified)", "upper", "force closure", "iters", "status"]
    print_table(rows, head + (["valid hand", "penetration mm"] if hand is not None else []))
    print(f"{every}:")
    print_outcomes(q.status)
    if hand is not None:
        print(f"valid hand configurations (fingertips touching, no collision sphere deeper "
              f"than {hand['tol_mm']:.2f} mm, joints in limits): {int(hand['valid'].sum())} "
              f"of {len(value)}")


def _hand_validity(res):
    """Per-grasp validity of a hand plan (None for contact plans): ``valid``,
    ``depth_mm`` (deepest collision-sphere penetration) and ``tol_mm``."""
    depth = getattr(res, "penetration_depth", None)
    if depth is None or getattr(res, "valid", None) is None:
        return None
    tol = getattr(res, "penetration_tol", None)
    return {"valid": np.asarray(res.valid, bool), "depth_mm": 1e3 * np.asarray(depth, float),
            "tol_mm": float("nan") if tol is None else 1e3 * float(tol)}


def _plan_and_report(args, config_name: str, *, demo: bool) -> int:
    """``gqjax plan`` and ``gqjax demo``: plan, print the best grasps, write the report."""
    check_output(args.out, "dir")
    cfg = load_config(args.config or config_name)
    pc = plan_options(args, cfg)
    default = (cfg.get("plan") or {}).get("object", "cylinder")
    if demo:      # the built-in default object, no units to apply
        mesh, mesh_name = read_mesh(None, default=default)
        print(f"gqjax demo: planning grasps with the built-in "
              f"{pc['hand']} hand on {mesh_name} (the first run compiles, a minute or two "
              "on a CPU; later runs load the compiled programs from the cache)")
    else:
        mesh, mesh_name = read_mesh(args.mesh, default=default, factor=length_factor(args))
    res, model, pc = _plan(args, cfg, mesh, mesh_name, pc)
    _print_plan(res, mesh_name, args.top)
    files = _write_plan_report(res, model, pc, mesh, mesh_name, Path(args.out), args.top)
    if demo:
        print(f"report: {args.out}/ ({', '.join(f.name for f in files)})")
    else:
        print(f"wrote {len(files)} files to {args.out}/")
    return EXIT_OK


def cmd_plan(args) -> int:
    return _plan_and_report(args, "planner", demo=False)


def cmd_demo(args) -> int:
    return _plan_and_report(args, "demo", demo=True)


def cmd_ows(args) -> int:
    import gqjax
    from gqjax.io.grasp_files import GraspSet, save_grasps

    ows_lib = import_feature("gqjax.metrics.object_wrench_space", "object wrench space")
    from gqjax import defaults

    check_output(args.out, "grasps")
    if args.out and args.grasps is None:
        raise CLIError("--out needs --grasps (the OWS alone writes no file)")
    cfg, factor, mesh, mesh_name = read_inputs(args)
    gs = None if args.grasps is None else read_grasps(args.grasps, friction=args.friction,
                                                      factor=factor)
    points = 3 * len(mesh.faces) * (args.cone_samples + 1)   # Eq. 6: per face corner
    refuse_if_too_big(points * defaults.OWS_BYTES_PER_POINT,
                      f"--cone-samples {args.cone_samples} on {len(mesh.faces)} faces "
                      f"({points} wrenches)", on_device=False)
    settings = model_settings(cfg, args)
    model = build_model(settings, mesh)
    t0 = time.perf_counter()
    with Progress(1, "OWS hull (Qhull)", not args.quiet, unit="hull") as bar:
        V = ows_lib.object_wrench_space(mesh, float(settings["friction"]), center=model.center,
                                torque_scale=float(np.asarray(model.torque_scale)),
                                cone_samples=args.cone_samples)
        bar(1, 1)
    print(f"OWS of {mesh_name}: {len(V)} hull vertices ({time.perf_counter() - t0:.1f} s)")
    if gs is None:
        return EXIT_OK
    dist, off, tol = check_contacts_on_surface(mesh, gs, args.quiet)
    t0 = time.perf_counter()
    q = ows_lib.ows_quality(gs.points, gs.normals, model.replace(friction=gs.friction), V)
    q.value.block_until_ready()
    dt = time.perf_counter() - t0
    print_table(quality_summary(q, dt) + [("off the surface", int(off.sum()))],
                ["Q_OWS", "value"], left=(0,))
    print_outcomes(q.status)
    if args.out:
        meta = dict(gs.meta, mesh=mesh_name, model=_model_meta(model), metric="ows_quality",
                    gqjax=gqjax.__version__, units="m", surface_distance_tol=tol)
        save_grasps(args.out, GraspSet.from_quality(
            gs.points, gs.normals, gs.friction, q, mask=gs.mask, meta=meta,
            extra={"surface_distance": dist, "off_surface": off.astype(np.int32)}))
        print(f"wrote {args.out}")
    return EXIT_OK


def cmd_validate(args) -> int:
    sim = import_feature("gqjax.sim.validate", "physics validation")
    check_output(args.out, "grasps")
    cfg, factor, mesh, mesh_name = read_inputs(args)
    friction = float(model_settings(cfg, args)["friction"])
    gs = read_grasps(args.grasps, friction=friction, factor=factor)
    _, off, _ = check_contacts_on_surface(mesh, gs, args.quiet)
    n = len(gs.points)
    mask = np.broadcast_to(np.asarray(gs.mask, bool), gs.points.shape[:2])
    finite = np.isfinite(gs.points).all(-1) & np.isfinite(gs.normals).all(-1)
    valid = np.all(finite | ~mask, axis=1) & mask.any(axis=1)
    if not valid.any():
        raise CLIError("no grasp has finite contacts to simulate", EXIT_INPUT)
    t0 = time.perf_counter()
    with Progress(int(valid.sum()), "MJX simulation (the first chunk compiles)",
                  not args.quiet) as bar:
        res = sim.simulate(mesh, (gs.points[valid], gs.normals[valid]), friction=friction,
                       mask=mask[valid], squeeze_mode=args.squeeze_mode,
                       squeeze_objective=args.squeeze_objective, batch_size=args.batch,
                       progress=bar)
    dt = time.perf_counter() - t0

    def full(x, fill):
        x = np.asarray(x)
        out = np.full((n,) + x.shape[1:], fill, dtype=np.result_type(x, type(fill)))
        out[valid] = x
        return out

    ok = full(res.success, False).astype(bool)
    st = res.settings
    balanced = full(res.balanced, False).astype(bool)
    squeezed = ((np.asarray(res.squeeze_displacement) < st["max_displacement"])
                & (np.asarray(res.squeeze_rotation) < st["max_rotation"]))
    print(f"validated {len(ok)} grasps of {mesh_name} in MJX: {int(ok.sum())} succeeded, "
          f"{len(ok) - int(ok.sum())} failed ({dt:.1f} s incl. compilation, "
          f"chunks of {st['batch_size']})")
    if not valid.all():
        print(f"{int((~valid).sum())} grasps with non-finite contacts (or none) were not "
              f"simulated: counted as failed, NaN displacements")
    print("protocol (gqjax.sim.validate; success = held through the squeeze and all 6 "
          "disturbances):")
    for line in sim.protocol_lines(st):
        print(f"  {line}")
    disp = full(res.displacement, np.nan)
    rot = full(res.rotation, np.nan)
    nv = int(valid.sum())
    print(f"squeeze: {int(balanced.sum())} of {nv} in equilibrium (balanced), "
          f"{nv - int(squeezed.sum())} moved the object past the thresholds")
    print(f"worst-direction displacement median "
          f"{1e3 * np.median(np.asarray(res.displacement).max(axis=1)):.3g} mm, rotation median "
          f"{np.degrees(np.median(np.asarray(res.rotation).max(axis=1))):.3g} deg; "
          f"held in all 6 directions: {int(np.asarray(res.held).all(axis=1).sum())}")
    on_hull = full(res.on_hull, False).astype(bool)
    n_off = int((valid & ~on_hull).sum())
    if n_off:
        print(f"warning: {n_off} of {nv} grasps have a contact off the simulated convex hull "
              f"(> {1e3 * st['on_hull_distance_tol']:.3g} mm inside it, or a normal > "
              f"{np.degrees(st['on_hull_angle_tol']):.3g} deg from the hull's): the fingertip "
              f"touches the hull instead, so their outcome does not test the grasp "
              f"(sim_on_hull = 0 in --out)")
    print("note: Q > 0 (force closure) says some finger forces resist every wrench; the "
          "simulation tests one squeeze of bounded force against 1 m g loads with MuJoCo's "
          "contacts, so force-closure grasps can still fail it")
    if args.out:
        from gqjax.io.grasp_files import GraspSet, save_grasps

        extra = {"sim_success": ok.astype(np.int32),
                 "sim_displacement": disp, "sim_rotation": rot,
                 "sim_squeeze_displacement": full(res.squeeze_displacement, np.nan),
                 "sim_squeeze_rotation": full(res.squeeze_rotation, np.nan),
                 "sim_balanced": balanced.astype(np.int32),
                 "sim_on_hull": on_hull.astype(np.int32),
                 "sim_hull_offset": full(res.hull_offset, np.nan),
                 "off_surface": off.astype(np.int32)}
        meta = dict(gs.meta, units="m", simulation={
            "displacement_units": "m", "rotation_units": "rad",
            "max_displacement_m": float(st["max_displacement"]),
            "max_rotation_rad": float(st["max_rotation"]),
            "squeeze_force_n": float(st["squeeze_force"]),
            "squeeze_mode": st["squeeze_mode"],
            "disturbance_force_n": float(st["disturbance_force"]),
            "squeeze_time_s": float(st["squeeze_time"]),
            "disturb_time_s": float(st["disturb_time"]),
            "timestep_s": float(st["timestep"]),
            "on_hull_distance_tol_m": float(st["on_hull_distance_tol"]),
            "on_hull_angle_tol_rad": float(st["on_hull_angle_tol"]),
            "protocol": sim.protocol_lines(st)})
        save_grasps(args.out, GraspSet(gs.points, gs.normals, gs.mask, gs.friction,
                                       dict(gs.results, **extra), meta))
        print(f"wrote {args.out}")
    return EXIT_OK


def cmd_common_grasp(args) -> int:
    from gqjax.common_grasp import search

    from math import comb

    from gqjax import defaults

    cfg = load_config(args.config or "seed003")
    if len(args.meshes) < 2:
        raise CLIError("common-grasp needs at least two meshes")
    if args.fingers < 3:
        raise CLIError(f"--fingers must be >= 3, got {args.fingers}")
    per = comb(args.vertices, args.fingers) * (
        defaults.COMMON_GRASP_BYTES_PER_FINGER * args.fingers
        + defaults.COMMON_GRASP_BYTES_PER_CANDIDATE)
    refuse_if_too_big(len(args.meshes) * per,
                      f"--vertices {args.vertices} with {args.fingers} fingers "
                      f"(C({args.vertices}, {args.fingers}) = "
                      f"{comb(args.vertices, args.fingers):.3g} candidates per object)",
                      on_device=False)
    factor = length_factor(args)
    meshes = [read_mesh(m, factor=factor)[0] for m in args.meshes]
    names = [str(m) for m in args.meshes]
    settings = model_settings(cfg, args)
    from gqjax import GraspModel

    try:
        model = GraspModel(friction=float(settings["friction"]), cone=settings["cone"],
                           norm=settings["norm"], torque_scale=settings["torque_scale"])
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    t0 = time.perf_counter()
    bars = {}

    def progress(stage, done, total):
        # One bar per stage of the search (enumeration, scoring, joining...).
        if stage not in bars:
            for b in bars.values():
                b.close()
            bars[stage] = Progress(total, stage, not args.quiet, unit="item")
        bars[stage](done, total)

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # numpy chatter, not the user's
            res = search(meshes, args.fingers, model, vertices=args.vertices, q_min=args.q_min,
                         seed=args.seed, progress=progress)
    finally:
        for b in bars.values():
            b.close()
    dt = time.perf_counter() - t0
    rows = []
    for i, r in enumerate(np.asarray(res.cover)):
        members = [names[j] for j in np.flatnonzero(np.asarray(res.members)[r])]
        rows.append((i, int(r), float(np.asarray(res.entry_quality)[r]), ", ".join(members)))
    print(f"common {args.fingers}-finger grasps of {len(meshes)} objects "
          f"({len(np.asarray(res.entry_quality))} registry rows, {dt:.1f} s):")
    print_table(rows, ["cover", "row", "weakest Q", "objects"])
    if res.uncovered:
        print("no common grasp covers: " + ", ".join(str(u) for u in res.uncovered))
    return EXIT_OK


def cmd_bench(args) -> int:
    import jax

    import gqjax
    from gqjax import GraspModel

    cfg = load_config(args.config or "bench")
    suites = cfg.get("suites", {})
    if args.suite not in suites:
        raise CLIError(f"unknown suite {args.suite!r} (have: {', '.join(suites)})")
    suite = suites[args.suite]
    batch = int(args.batch if args.batch is not None else suite.get("batch", 1024))
    from gqjax import defaults

    refuse_if_too_big(batch * defaults.BENCH_BYTES_PER_GRASP, f"--batch {batch}",
                      on_device=False)
    rng = np.random.default_rng(0)
    rows = []
    bar = Progress(len(suite["workloads"]), f"bench {args.suite}", not args.quiet,
                   unit="workload")
    for name, (m, cone, norm, mu, tol) in suite["workloads"].items():
        p = rng.normal(size=(batch, m, 3))
        p /= np.linalg.norm(p, axis=-1, keepdims=True)
        model = GraspModel(friction=mu, cone=_cone(cone), norm=norm)
        pts, nrm = jax.device_put(p), jax.device_put(-p)
        t0 = time.perf_counter()
        gqjax.ferrari_canny(pts, nrm, model, tol=tol).value.block_until_ready()
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        q = gqjax.ferrari_canny(pts, nrm, model, tol=tol)
        q.value.block_until_ready()
        steady = time.perf_counter() - t0
        rows.append((name, batch, round(max(first - steady, 0.0), 2), round(steady, 4),
                     round(batch / steady), int(np.sum(np.asarray(q.status) & 1))))
        bar(len(rows), len(suite["workloads"]))
    bar.close()
    dev = jax.devices()[0]
    print(f"device: {getattr(dev, 'device_kind', dev)} ({jax.default_backend()}), "
          f"jax {jax.__version__}, gqjax {gqjax.__version__}; sphere grasps, random")
    print_table(rows, ["workload", "batch", "compile s", "steady s", "grasps/s", "converged"])
    print("full benchmarks with baselines: python benchmarks/bench_engine.py (source tree)")
    return EXIT_OK


# --- parser ---------------------------------------------------------------------

EXAMPLES = {
    "demo": "gqjax demo\n  gqjax demo --out my_report --seeds 64",
    "score": ("gqjax score mug.obj grasps.npz --out scored.json\n"
              "  gqjax score part.stl grasps.csv --config dexnet --friction 0.8"),
    "plan": ("gqjax plan bottle.stl --hand three_finger --seeds 512 --out plan_report\n"
             "  gqjax plan cylinder --hand contacts --contacts 4"),
    "ows": "gqjax ows mug.obj --grasps grasps.npz --out ows_scored.npz",
    "validate": ("gqjax validate mug.obj scored.npz --out validated.npz\n"
                 "  gqjax validate box grasps.json --squeeze-mode equal --batch 1024"),
    "common-grasp": "gqjax common-grasp a.stl b.stl c.stl\n  gqjax common-grasp can.stl bottle.stl --vertices 200",
    "bench": "gqjax bench\n  gqjax bench --suite engine --batch 65536",
    "render": "gqjax render mug.obj scored.npz --index 0 --out grasp.png",
}


def _int(text):
    """An integer, also written as 1e6 (users write big counts that way)."""
    try:
        return int(text)
    except ValueError:
        f = float(text)          # ValueError for non-numbers, caught by the callers
        if not (np.isfinite(f) and f.is_integer()):
            raise ValueError(text) from None
        return int(f)


def _int_at_least(lo: int, what: str):
    """argparse type: an integer >= ``lo`` (one-line error otherwise)."""
    def parse(text):
        try:
            v = _int(text)
        except ValueError:
            v = None
        if v is None or v < lo:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return v
    return parse


_positive_int = _int_at_least(1, "a positive integer")
_nonneg_int = _int_at_least(0, "an integer >= 0")


def _positive_float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def _model_flags(p):
    g = p.add_argument_group("grasp model", "override --config; defaults: the config's, "
                             "else friction 0.5, cone exact, norm l1, torque-scale radius, "
                             "center com")
    g.add_argument("--friction", type=_positive_float,
                   help="friction coefficient mu > 0; replaces a grasp file's friction and "
                        "fills files that have none")
    g.add_argument("--cone", help="'exact' or k (edges of the inscribed pyramid)")
    g.add_argument("--norm", choices=["l1", "linf", "linf0"], help="wrench-space norm")
    g.add_argument("--torque-scale", dest="torque_scale",
                   help="'radius' (1 / max vertex distance) or a number")
    g.add_argument("--center", help="'com', 'origin' or x,y,z (torque centre, metres)")
    g.add_argument("--soft-finger", dest="soft_finger", type=float,
                   help="torsional friction gamma")


def _unit_flags(p):
    from gqjax.geometry.mesh import UNITS

    g = p.add_argument_group("units (results are always in metres)")
    g.add_argument("--units", choices=list(UNITS), default="m",
                   help="length unit of the mesh file and of the grasp file's points")
    g.add_argument("--scale", type=_positive_float,
                   help="extra factor applied to the mesh and the points after --units "
                        "(default: none)")


def _plan_flags(p):
    p.add_argument("--hand", help="three_finger, parallel_jaw, or 'contacts' (free fingertips) "
                                  "(default: from the config, three_finger)")
    p.add_argument("--contacts", dest="n_contacts", type=_positive_int,
                   help="fingertips for --hand contacts (default: from the config, 3)")
    p.add_argument("--seeds", dest="num_seeds", type=_positive_int,
                   help="seeds optimised in parallel (default: from the config)")
    p.add_argument("--steps", type=_nonneg_int, help="optimiser steps (default: from the config)")
    p.add_argument("--seed", type=int, help="PRNG seed (default: from the config, 0)")
    p.add_argument("--top", type=_nonneg_int, default=5, help="grasps printed and drawn")


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage dump) and exit code 2."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _Formatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Examples kept as written; ``(default: X)`` shown where there is one."""

    def _get_help_string(self, action):
        text = action.help or ""
        if ("%(default)" in text or "default:" in text or action.default in (None, False)
                or action.default is argparse.SUPPRESS):
            return text
        return text + " (default: %(default)s)"


def build_parser() -> argparse.ArgumentParser:
    from gqjax._version import __version__

    ap = _Parser(
        prog="gqjax", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Batched, certified, differentiable grasp-quality metrics (JAX).",
        epilog="examples:\n  gqjax demo\n  gqjax score mesh.obj grasps.npz --out scored.npz\n"
               "  gqjax render mesh.obj scored.npz --out grasp.png\n\n"
               "exit codes: 0 ok, 1 internal error, 2 bad arguments, 3 bad input file, "
               "4 missing capability, 130 interrupted (Ctrl-C)\n"
               f"compiled programs are cached in {_cache_dir_text()} "
               "(--no-cache or GQJAX_CACHE_DIR=0 turns it off)")
    ap.add_argument("--version", action="version", version=f"gqjax {__version__}")
    ap.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    def add(name, fn, help_, *flag_groups):
        p = sub.add_parser(name, help=help_, description=help_,
                           formatter_class=_Formatter,
                           epilog="examples:\n  " + EXAMPLES[name])
        p.add_argument("--config", help=f"YAML file or preset ({', '.join(preset_names())})")
        p.add_argument("--debug", action="store_true", help="show tracebacks")
        p.add_argument("--quiet", action="store_true", help="no progress bars")
        p.add_argument("--no-cache", dest="no_cache", action="store_true",
                       help="do not use the persistent compilation cache "
                            f"({_cache_dir_text()})")
        p.set_defaults(func=fn)
        for group in flag_groups:   # the flag sets commands share
            group(p)
        return p

    p = add("demo", cmd_demo, "plan grasps with a built-in hand on a built-in object; "
            "print a table and write a report folder", _plan_flags, _model_flags)
    p.add_argument("--out", default="gqjax_report", help="report folder")

    p = add("score", cmd_score, "compute the Ferrari-Canny quality of the grasps in a file",
            _model_flags, _unit_flags)
    p.add_argument("mesh", help="mesh file (OBJ, STL, PLY, GLB, OFF, ...) or built-in object")
    p.add_argument("grasps", help="grasp file (.npz, .json, .csv)")
    p.add_argument("--tol", type=_positive_float,
                   help="relative gap for exact cones (default: the engine's, 1e-4 in float32)")
    p.add_argument("--max-iters", dest="max_iters", type=_positive_int,
                   help="hull-growth iterations (default: the engine's)")
    p.add_argument("--out", help="write the grasps with results (.npz, .json, .csv)")
    p.add_argument("--histogram", help="write a Q histogram PNG")

    p = add("plan", cmd_plan, "plan grasps on a mesh (hand-level or contact-level)",
            _plan_flags, _model_flags, _unit_flags)
    p.add_argument("mesh", nargs="?", help="mesh file or built-in object (default: config)")
    p.add_argument("--out", default="gqjax_plan", help="report folder")

    p = add("ows", cmd_ows, "object wrench space of a mesh, and Q_OWS of grasps",
            _model_flags, _unit_flags)
    p.add_argument("mesh", help="mesh file or built-in object")
    p.add_argument("--grasps", help="grasp file to score against the OWS")
    p.add_argument("--cone-samples", dest="cone_samples", type=_positive_int, default=8,
                   help="friction-cone edges sampled per contact point of the surface")
    p.add_argument("--out", help="write Q_OWS results (.npz, .json, .csv)")

    p = add("validate", cmd_validate, "simulate grasps in MuJoCo MJX under disturbances",
            _model_flags, _unit_flags)
    p.add_argument("mesh", help="mesh file or built-in object")
    p.add_argument("grasps", help="grasp file (.npz, .json, .csv)")
    p.add_argument("--squeeze-mode", dest="squeeze_mode", choices=["balanced", "equal"],
                   default="balanced",
                   help="balanced: contact forces in equilibrium for the grasp (an LP per "
                        "grasp); equal: every finger the same force along its normal")
    p.add_argument("--squeeze-objective", dest="squeeze_objective", choices=["finger", "edge"],
                   default="finger",
                   help="the balanced squeeze's LP objective: finger: the largest least "
                        "finger share under each finger's force limit (max-min friction "
                        "margin); edge: the largest least cone-edge weight per unit total "
                        "force (the objective before)")
    p.add_argument("--batch", type=_positive_int,
                   help="grasps per simulated chunk (default: 4096 on a GPU, 32 on CPU)")
    p.add_argument("--out", help="write the grasps with simulation results")

    p = add("common-grasp", cmd_common_grasp,
            "search grasps common to several objects (seed 003, 3D-OCOG)",
            _model_flags, _unit_flags)
    p.add_argument("meshes", nargs="+", help="two or more mesh files or built-in objects")
    p.add_argument("--fingers", type=_positive_int, default=3, help="fingers n >= 3")
    p.add_argument("--vertices", type=_positive_int, default=450,
                   help="candidate contacts per object")
    p.add_argument("--q-min", dest="q_min", type=float, default=0.1, help="least quality kept")
    p.add_argument("--seed", type=int, default=0, help="seed of the surface sampling")

    p = add("bench", cmd_bench, "engine throughput on this machine")
    p.add_argument("--suite", default="quick",
                   help="workload suite of configs/bench.yaml (quick, engine)")
    p.add_argument("--batch", type=_positive_int,
                   help="grasps per workload (default: the suite's)")

    p = add("render", cmd_render, "draw a grasp (contacts, cones, weakest wrench) on a mesh",
            _unit_flags)
    p.add_argument("mesh", help="mesh file or built-in object")
    p.add_argument("grasps", help="grasp file (.npz, .json, .csv)")
    p.add_argument("--index", type=_nonneg_int, help="grasp to draw (default: best by value)")
    p.add_argument("--out", default="grasp.png", help="PNG path")
    return ap


def _cache_dir_text() -> str:
    from gqjax.runtime import default_cache_dir

    return str(default_cache_dir()).replace(str(Path.home()), "~")


def _cache_disabled() -> bool:
    from gqjax.runtime import cache_disabled_by_env

    return cache_disabled_by_env()


def _setup_cache(args):
    """The persistent compilation cache, on unless turned off or set by the user."""
    import jax

    from gqjax import runtime

    if args.no_cache or runtime.cache_disabled_by_env():
        # Also a cache set through JAX's own JAX_COMPILATION_CACHE_DIR.
        jax.config.update("jax_enable_compilation_cache", False)
        return None
    if jax.config.jax_compilation_cache_dir:   # the user's own JAX setting wins
        return jax.config.jax_compilation_cache_dir
    return runtime.enable_compilation_cache()


def _export_cache(args):
    """The exported-program cache for this command, off with the compilation cache."""
    import contextlib

    if args.no_cache or _cache_disabled():
        return contextlib.nullcontext()
    from gqjax.plan import export_cache

    return export_cache.enabled()


def _quiet_imports(command: str):
    """Import MJX with its stdout chatter swallowed (it prints "Failed to
    import warp" on every import without NVIDIA Warp, into our tables)."""
    if command not in ("demo", "plan", "validate"):
        return
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        try:
            import mujoco.mjx  # noqa: F401
        except Exception:  # reported where it is used
            pass


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the CLI.

    Args:
      argv: arguments (default ``sys.argv[1:]``).  Called without them (the
        ``gqjax`` script, ``python -m gqjax.cli``), Ctrl-C exits at once with
        130 and deletes partial outputs, and the process ends as soon as the
        command has (:func:`_end_process`); called with a list (tests,
        embedding) the process's signal handling is left alone and main
        returns.
    Returns:
      the exit code.
    """
    code = _main(argv)
    if argv is None:
        _end_process(code)
    return code


def _end_process(code: int) -> None:
    """Exit with ``code`` now, skipping the interpreter's teardown.

    Freeing the modules and objects of JAX, MuJoCo and matplotlib took
    0.7-1.0 s after every command on the 2-core box (a tenth of a warm
    ``gqjax demo``), and nothing needs it: outputs are complete and renamed
    into place before this point, and the atexit handlers (JAX's backend
    shutdown, logging) still run.
    """
    import atexit
    import os

    run_exit_handlers = getattr(atexit, "_run_exitfuncs", None)
    if run_exit_handlers is None:   # not CPython: the ordinary exit
        return
    run_exit_handlers()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # noqa: BLE001 - a closed pipe: nothing left to say
            pass
    os._exit(code)


def _main(argv: Optional[Sequence[str]]) -> int:
    interactive = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), "")
    if interactive:
        from gqjax.runtime import install_interrupt_handler

        install_interrupt_handler(
            lambda: f"gqjax {command}: interrupted; no partial output left".replace("  ", " "))
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.command is None:
        ap.print_help()
        return EXIT_USAGE
    debug = args.debug or "--debug" in argv
    warnings.showwarning = _show_warning
    # read_mesh reports open meshes and implausible sizes once, naming the
    # file; the library's own warnings about the same mesh would repeat them.
    from gqjax.geometry.mesh import MeshScaleWarning

    warnings.filterwarnings("ignore", message="mesh is not watertight")
    warnings.filterwarnings("ignore", category=MeshScaleWarning)
    try:
        _setup_cache(args)
        _quiet_imports(args.command)
        with _export_cache(args):
            return int(args.func(args) or EXIT_OK)
    except CLIError as exc:
        if debug:
            raise
        print(f"gqjax {args.command}: error: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        print(f"gqjax {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`gqjax demo | head`): stop as a Unix tool
        # does on SIGPIPE, silently, with 128 + SIGPIPE; stdout goes to
        # /dev/null so the interpreter's last flush cannot raise again.
        import os

        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return EXIT_BROKEN_PIPE
    except MemoryError:
        print(f"gqjax {args.command}: error: out of memory; ask for less (fewer grasps, "
              "seeds or samples)", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # the one-line contract: no traceback without --debug
        if debug:
            raise
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        code = EXIT_USAGE if isinstance(exc, ValueError) else EXIT_INTERNAL
        print(f"gqjax {args.command}: error: {msg} (rerun with --debug for details)",
              file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
