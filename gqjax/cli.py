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


class CLIError(Exception):
    """An error reported as one line with an exit code."""

    def __init__(self, message: str, code: int = EXIT_USAGE):
        super().__init__(message)
        self.code = code


# --- configs --------------------------------------------------------------------

def config_dirs() -> list:
    """Where presets are looked up: the installed copy, then the source tree."""
    here = Path(__file__).resolve().parent
    return [here / "configs", here.parent / "configs"]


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
                           soft_finger=settings.get("soft_finger"))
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

def read_mesh(spec: Optional[str], default: str = "cylinder"):
    """A mesh from a file (any format trimesh reads) or a built-in object name."""
    from gqjax import contacts
    from gqjax.surface import BUILTIN_OBJECTS, builtin_object

    name = spec or default
    if name in BUILTIN_OBJECTS and not Path(name).exists():
        return _warn_open(builtin_object(name), name), f"builtin:{name}"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # trimesh chatter about textures/materials
            mesh = contacts.load_mesh(name)
    except FileNotFoundError:
        raise CLIError(f"{name}: no such mesh file (or built-in object: "
                       f"{', '.join(BUILTIN_OBJECTS)})", EXIT_INPUT) from None
    except Exception as exc:  # trimesh raises many types on bad files
        raise CLIError(f"{name}: cannot read mesh ({type(exc).__name__}: "
                       f"{str(exc).splitlines()[0] if str(exc) else 'unreadable'})",
                       EXIT_INPUT) from None
    return _warn_open(mesh, name), str(name)


def _warn_open(mesh, name):
    if not mesh.is_watertight:
        print(f"warning: {name} is not watertight; the centre of mass falls back to the "
              "vertex centroid", file=sys.stderr)
    return mesh


def read_grasps(path: str):
    from gqjax.grasp_io import GraspFileError, load_grasps

    try:
        return load_grasps(path)
    except GraspFileError as exc:
        raise CLIError(str(exc), EXIT_INPUT) from None


# --- progress -------------------------------------------------------------------

class Progress:
    """A grasps/s progress bar on stderr (tqdm), silent for small jobs."""

    def __init__(self, total: int, label: str, enabled: bool = True):
        self.bar = None
        self.done = 0
        if enabled and total >= 10_000 and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=label, unit="grasp", unit_scale=True,
                            file=sys.stderr)

    def __call__(self, done: int, total: int):
        if self.bar is not None:
            self.bar.update(done - self.done)
        self.done = done

    def close(self):
        if self.bar is not None:
            self.bar.close()


# --- output helpers ---------------------------------------------------------------

def status_counts(status) -> dict:
    from gqjax import Status

    st = np.asarray(status)
    return {f.name: int(np.sum((st & int(f)) != 0)) for f in Status}


def status_names(bits: int) -> str:
    """``"CONVERGED|NOT_FORCE_CLOSURE"`` for a status value."""
    from gqjax import Status

    names = [f.name for f in Status if bits & int(f)]
    return "|".join(names) if names else "-"


def print_table(rows: Sequence[Sequence], header: Sequence[str], file=None):
    file = file or sys.stdout
    cells = [[str(c) for c in header]] + [[_cell(c) for c in r] for r in rows]
    width = [max(len(r[j]) for r in cells) for j in range(len(header))]
    for i, r in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(r, width)), file=file)
        if i == 0:
            print("  ".join("-" * w for w in width), file=file)


def _cell(c):
    if isinstance(c, float):
        return f"{c:.6g}"
    return str(c)


def quality_summary(q, seconds: float) -> list:
    v = np.asarray(q.value, float)
    fc = np.asarray(q.force_closure, bool)
    n = len(v)
    fin = v[np.isfinite(v)]
    return [("grasps", n), ("force closure", int(fc.sum())),
            ("Q max", float(fin.max()) if len(fin) else float("nan")),
            ("Q median", float(np.median(fin)) if len(fin) else float("nan")),
            ("gap max", float(np.max(np.asarray(q.upper) - np.asarray(q.lower))[()]
                              if n else 0.0)),
            ("seconds", round(seconds, 3)), ("grasps/s", round(n / max(seconds, 1e-9), 1))]


def _model_meta(model) -> dict:
    c = None if model.center is None else [float(x) for x in np.asarray(model.center)]
    return {"friction": float(np.mean(np.asarray(model.friction))), "cone": model.cone,
            "norm": model.norm, "torque_scale": float(np.asarray(model.torque_scale)),
            "center": c, "soft_finger": None if model.soft_finger is None
            else float(model.soft_finger), "units": "metres; normals point into the object"}


# --- commands ---------------------------------------------------------------------

def cmd_score(args) -> int:
    import gqjax
    from gqjax.grasp_io import GraspSet, save_grasps

    cfg = load_config(args.config)
    mesh, mesh_name = read_mesh(args.mesh)
    gs = read_grasps(args.grasps)
    settings = model_settings(cfg, args)
    model = build_model(settings, mesh)
    friction = gs.friction if args.friction is None else np.full(gs.mask.shape, args.friction)
    model = model.replace(friction=np.asarray(friction, float))
    sv = solver_settings(cfg, args)
    bar = Progress(gs.n_grasps, "score", not args.quiet)
    t0 = time.perf_counter()
    q = gqjax.ferrari_canny(gs.points, gs.normals, model, mask=gs.mask, tol=sv["tol"],
                            max_iters=sv["max_iters"], progress=bar)
    q.value.block_until_ready()
    dt = time.perf_counter() - t0
    bar.close()
    meta = dict(gs.meta)
    meta.update({"mesh": mesh_name, "model": _model_meta(model), "gqjax": gqjax.__version__,
                 "metric": "ferrari_canny"})
    out = GraspSet.from_quality(gs.points, gs.normals, friction, q, mask=gs.mask, meta=meta)
    if args.out:
        save_grasps(args.out, out)
    print(f"scored {gs.n_grasps} grasps of {mesh_name} ({model.norm}, cone {model.cone}, "
          f"mu {meta['model']['friction']:.3g})")
    print_table(quality_summary(q, dt), ["", "value"])
    counts = {k: v for k, v in status_counts(q.status).items() if v}
    print("status: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    if args.out:
        print(f"wrote {args.out}")
    if args.histogram:
        from gqjax.render import render_histogram

        render_histogram({"Q": np.asarray(q.value)}, args.histogram, title=mesh_name)
        print(f"wrote {args.histogram}")
    return EXIT_OK


def cmd_render(args) -> int:
    from gqjax.render import render_grasp

    mesh, mesh_name = read_mesh(args.mesh)
    gs = read_grasps(args.grasps)
    idx = args.index
    if idx is None:
        idx = int(np.nanargmax(gs.results["value"])) if "value" in gs.results else 0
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


def _plan(args, cfg, mesh, mesh_name):
    import jax

    from gqjax import hands, plan

    pc = dict(cfg.get("plan", {}) or {})
    for key in ("hand", "num_seeds", "steps", "seed", "n_contacts"):
        v = getattr(args, key, None)
        if v is not None:
            pc[key] = v
    pc.setdefault("hand", "three_finger")
    pc.setdefault("num_seeds", 256)
    pc.setdefault("steps", 200)
    pc.setdefault("seed", 0)
    model = build_model(model_settings(cfg, args), mesh)
    key = jax.random.PRNGKey(int(pc["seed"]))
    if pc["hand"] == "contacts":
        res = plan.plan_contacts(mesh, int(pc.get("n_contacts", 3)), model,
                                 num_seeds=int(pc["num_seeds"]), steps=int(pc["steps"]), key=key)
    else:
        name = pc["hand"]
        if name in hands.BUILTIN_HANDS:
            hand = getattr(hands, name)()
        elif Path(name).is_file():
            raise CLIError(f"hand {name!r}: external MJCF hands need fingertip site names; "
                           "use the Python API gqjax.hands.load_hand(path, fingertips=...)")
        else:
            raise CLIError(f"unknown hand {name!r} (built-in: {', '.join(hands.BUILTIN_HANDS)}, "
                           "or 'contacts')")
        res = plan.plan_hand(mesh, hand, model, num_seeds=int(pc["num_seeds"]),
                             steps=int(pc["steps"]), key=key)
    return res, model, pc


def _write_plan_report(res, model, pc, mesh, mesh_name, out: Path, top: int) -> list:
    import gqjax
    from gqjax.grasp_io import GraspSet, save_grasps
    from gqjax.render import render_convergence, render_grasp, render_histogram

    out.mkdir(parents=True, exist_ok=True)
    q = res.quality
    value = np.asarray(q.value, float)
    S = len(value)
    meta = {"mesh": mesh_name, "model": _model_meta(model), "gqjax": gqjax.__version__,
            "planner": {k: v for k, v in pc.items()}}
    gs = GraspSet.from_quality(np.asarray(res.points), np.asarray(res.normals),
                               np.full(np.asarray(res.points).shape[:2],
                                       meta["model"]["friction"]), q, meta=meta)
    save_grasps(out / "grasps.npz", gs)
    files = [out / "grasps.npz"]
    files.append(render_histogram({"planned": value, "initial": np.asarray(res.initial_quality)},
                                  out / "quality_histogram.png", title=f"{mesh_name}: Q"))
    hist = {}
    if "best_so_far" in res.history:
        hist["best"] = res.history["best_so_far"]
    if "quality" in res.history:
        qh = np.asarray(res.history["quality"], float)
        hist["median"] = np.nanmedian(np.where(np.isfinite(qh), qh, np.nan), axis=1)
    files.append(render_convergence(hist or res.history, out / "convergence.png",
                                    title="planner convergence"))
    center = None if model.center is None else np.asarray(model.center)
    for i in range(min(top, S)):
        files.append(render_grasp(mesh, np.asarray(res.points[i]), np.asarray(res.normals[i]),
                                  out / f"grasp_{i}.png", friction=meta["model"]["friction"],
                                  direction=np.asarray(q.direction[i]), center=center,
                                  title=f"{mesh_name} #{i}  Q = {value[i]:.4g}"))
    summary = {"mesh": mesh_name, "seeds": S, "force_closure": int(np.sum(value > 0)),
               "best_q": float(value[0]), "median_q": float(np.median(value)),
               "wall_time_s": float(res.wall_time), "status": status_counts(q.status),
               "model": meta["model"], "planner": meta["planner"]}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    files.append(out / "summary.json")
    return files


def _print_plan(res, mesh_name, top: int):
    q = res.quality
    value = np.asarray(q.value, float)
    rows = []
    for i in range(min(top, len(value))):
        rows.append((i, float(value[i]), float(q.upper[i]), bool(q.force_closure[i]),
                     int(q.iterations[i]), status_names(int(q.status[i]))))
    print(f"best grasps on {mesh_name} ({len(value)} seeds, {res.wall_time:.1f} s incl. "
          "compilation):")
    print_table(rows, ["rank", "Q (certified)", "upper", "force closure", "iters", "status"])


def cmd_plan(args) -> int:
    cfg = load_config(args.config or "planner")
    mesh, mesh_name = read_mesh(args.mesh, default=(cfg.get("plan") or {}).get("object",
                                                                              "cylinder"))
    res, model, pc = _plan(args, cfg, mesh, mesh_name)
    _print_plan(res, mesh_name, args.top)
    files = _write_plan_report(res, model, pc, mesh, mesh_name, Path(args.out), args.top)
    print(f"wrote {len(files)} files to {args.out}/")
    return EXIT_OK


def cmd_demo(args) -> int:
    cfg = load_config(args.config or "demo")
    mesh, mesh_name = read_mesh(None, default=(cfg.get("plan") or {}).get("object",
                                                                         "cylinder"))
    print(f"gqjax demo: planning grasps with the built-in "
          f"{(cfg.get('plan') or {}).get('hand', 'three_finger')} hand on "
          f"{mesh_name} (first run compiles; expect a minute or two on a CPU)")
    res, model, pc = _plan(args, cfg, mesh, mesh_name)
    _print_plan(res, mesh_name, args.top)
    files = _write_plan_report(res, model, pc, mesh, mesh_name, Path(args.out), args.top)
    print(f"report: {args.out}/ ({', '.join(f.name for f in files)})")
    return EXIT_OK


def cmd_ows(args) -> int:
    import gqjax
    from gqjax.grasp_io import GraspSet, save_grasps

    try:
        from gqjax.object_wrench_space import object_wrench_space, ows_quality
    except ImportError as exc:
        raise CLIError(f"object wrench space unavailable: {exc}", EXIT_MISSING) from None
    cfg = load_config(args.config)
    mesh, mesh_name = read_mesh(args.mesh)
    settings = model_settings(cfg, args)
    model = build_model(settings, mesh)
    V = object_wrench_space(mesh, float(settings["friction"]), center=model.center,
                            torque_scale=float(np.asarray(model.torque_scale)),
                            cone_samples=args.cone_samples)
    print(f"OWS of {mesh_name}: {len(V)} hull vertices")
    if args.grasps is None:
        return EXIT_OK
    gs = read_grasps(args.grasps)
    t0 = time.perf_counter()
    q = ows_quality(gs.points, gs.normals, model.replace(friction=gs.friction), V)
    q.value.block_until_ready()
    dt = time.perf_counter() - t0
    print_table(quality_summary(q, dt), ["Q_OWS", "value"])
    if args.out:
        meta = dict(gs.meta, mesh=mesh_name, model=_model_meta(model), metric="ows_quality",
                    gqjax=gqjax.__version__)
        save_grasps(args.out, GraspSet.from_quality(gs.points, gs.normals, gs.friction, q,
                                                    mask=gs.mask, meta=meta))
        print(f"wrote {args.out}")
    return EXIT_OK


def cmd_validate(args) -> int:
    try:
        from gqjax.validate import simulate
    except ImportError as exc:
        raise CLIError(f"physics validation unavailable: {exc}", EXIT_MISSING) from None
    cfg = load_config(args.config)
    mesh, mesh_name = read_mesh(args.mesh)
    gs = read_grasps(args.grasps)
    friction = float(model_settings(cfg, args)["friction"])
    t0 = time.perf_counter()
    res = simulate(mesh, (gs.points, gs.normals), friction=friction)
    dt = time.perf_counter() - t0
    ok = np.asarray(res.success, bool)
    print(f"validated {len(ok)} grasps of {mesh_name} in MJX: {int(ok.sum())} succeeded "
          f"({dt:.1f} s)")
    if args.out:
        from gqjax.grasp_io import GraspSet, save_grasps

        extra = {"sim_success": ok.astype(np.int32),
                 "sim_displacement": np.asarray(res.displacement, float),
                 "sim_rotation": np.asarray(res.rotation, float)}
        save_grasps(args.out, GraspSet(gs.points, gs.normals, gs.mask, gs.friction,
                                       dict(gs.results, **extra), gs.meta))
        print(f"wrote {args.out}")
    return EXIT_OK


def cmd_common_grasp(args) -> int:
    from gqjax.common_grasp import search

    cfg = load_config(args.config or "seed003")
    if len(args.meshes) < 2:
        raise CLIError("common-grasp needs at least two meshes")
    meshes = [read_mesh(m)[0] for m in args.meshes]
    names = [str(m) for m in args.meshes]
    settings = model_settings(cfg, args)
    from gqjax import GraspModel

    try:
        model = GraspModel(friction=float(settings["friction"]), cone=settings["cone"],
                           norm=settings["norm"], torque_scale=settings["torque_scale"])
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    t0 = time.perf_counter()
    res = search(meshes, args.fingers, model, vertices=args.vertices, q_min=args.q_min,
                 seed=args.seed)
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
    batch = int(args.batch or suite.get("batch", 1024))
    rng = np.random.default_rng(0)
    rows = []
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
    "validate": "gqjax validate mug.obj scored.npz --out validated.npz",
    "common-grasp": "gqjax common-grasp a.stl b.stl c.stl\n  gqjax common-grasp can.stl bottle.stl --vertices 200",
    "bench": "gqjax bench\n  gqjax bench --suite engine --batch 65536",
    "render": "gqjax render mug.obj scored.npz --index 0 --out grasp.png",
}


def _model_flags(p):
    g = p.add_argument_group("grasp model (override --config)")
    g.add_argument("--friction", type=float, help="friction coefficient mu > 0")
    g.add_argument("--cone", help="'exact' or k (edges of the inscribed pyramid)")
    g.add_argument("--norm", choices=["l1", "linf", "linf0"], help="wrench-space norm")
    g.add_argument("--torque-scale", dest="torque_scale",
                   help="'radius' (1 / max vertex distance) or a number")
    g.add_argument("--center", help="'com', 'origin' or x,y,z (torque centre)")
    g.add_argument("--soft-finger", dest="soft_finger", type=float,
                   help="torsional friction gamma")


def _plan_flags(p):
    p.add_argument("--hand", help="three_finger, parallel_jaw, or 'contacts' (free fingertips)")
    p.add_argument("--contacts", dest="n_contacts", type=int, help="fingertips for --hand contacts")
    p.add_argument("--seeds", dest="num_seeds", type=int, help="seeds optimised in parallel")
    p.add_argument("--steps", type=int, help="optimiser steps")
    p.add_argument("--seed", type=int, help="PRNG seed")
    p.add_argument("--top", type=int, default=5, help="grasps printed and drawn")


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage dump) and exit code 2."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from gqjax._version import __version__

    ap = _Parser(
        prog="gqjax", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Batched, certified, differentiable grasp-quality metrics (JAX).",
        epilog="examples:\n  gqjax demo\n  gqjax score mesh.obj grasps.npz --out scored.npz\n"
               "  gqjax render mesh.obj scored.npz --out grasp.png\n\n"
               "exit codes: 0 ok, 1 internal error, 2 bad arguments, 3 bad input file, "
               "4 missing capability")
    ap.add_argument("--version", action="version", version=f"gqjax {__version__}")
    ap.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    def add(name, fn, help_):
        p = sub.add_parser(name, help=help_, description=help_,
                           formatter_class=argparse.RawDescriptionHelpFormatter,
                           epilog="examples:\n  " + EXAMPLES[name])
        p.add_argument("--config", help=f"YAML file or preset ({', '.join(preset_names())})")
        p.add_argument("--debug", action="store_true", help="show tracebacks")
        p.set_defaults(func=fn)
        return p

    p = add("demo", cmd_demo, "plan grasps with a built-in hand on a built-in object; "
            "print a table and write a report folder")
    _plan_flags(p)
    _model_flags(p)
    p.add_argument("--out", default="gqjax_report", help="report folder")

    p = add("score", cmd_score, "compute the Ferrari-Canny quality of the grasps in a file")
    p.add_argument("mesh", help="mesh file (OBJ, STL, PLY, GLB, OFF, ...) or built-in object")
    p.add_argument("grasps", help="grasp file (.npz, .json, .csv)")
    _model_flags(p)
    p.add_argument("--tol", type=float, help="relative gap for exact cones")
    p.add_argument("--max-iters", dest="max_iters", type=int, help="hull-growth iterations")
    p.add_argument("--out", help="write the grasps with results (.npz, .json, .csv)")
    p.add_argument("--histogram", help="write a Q histogram PNG")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = add("plan", cmd_plan, "plan grasps on a mesh (hand-level or contact-level)")
    p.add_argument("mesh", nargs="?", help="mesh file or built-in object (default: config)")
    _plan_flags(p)
    _model_flags(p)
    p.add_argument("--out", default="gqjax_plan", help="report folder")

    p = add("ows", cmd_ows, "object wrench space of a mesh, and Q_OWS of grasps")
    p.add_argument("mesh")
    p.add_argument("--grasps", help="grasp file to score against the OWS")
    p.add_argument("--cone-samples", dest="cone_samples", type=int, default=8)
    _model_flags(p)
    p.add_argument("--out", help="write Q_OWS results")

    p = add("validate", cmd_validate, "simulate grasps in MuJoCo MJX under disturbances")
    p.add_argument("mesh")
    p.add_argument("grasps")
    _model_flags(p)
    p.add_argument("--out", help="write the grasps with simulation results")

    p = add("common-grasp", cmd_common_grasp,
            "search grasps common to several objects (seed 003, 3D-OCOG)")
    p.add_argument("meshes", nargs="+")
    p.add_argument("--fingers", type=int, default=3, help="fingers n >= 3")
    p.add_argument("--vertices", type=int, default=450, help="candidate contacts per object")
    p.add_argument("--q-min", dest="q_min", type=float, default=0.1, help="least quality kept")
    p.add_argument("--seed", type=int, default=0)
    _model_flags(p)

    p = add("bench", cmd_bench, "engine throughput on this machine")
    p.add_argument("--suite", default="quick")
    p.add_argument("--batch", type=int)

    p = add("render", cmd_render, "draw a grasp (contacts, cones, weakest wrench) on a mesh")
    p.add_argument("mesh")
    p.add_argument("grasps")
    p.add_argument("--index", type=int, help="grasp to draw (default: best by value)")
    p.add_argument("--out", default="grasp.png", help="PNG path")
    return ap


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.command is None:
        ap.print_help()
        return EXIT_USAGE
    debug = args.debug or "--debug" in argv
    try:
        return int(args.func(args) or EXIT_OK)
    except CLIError as exc:
        if debug:
            raise
        print(f"gqjax {args.command}: error: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        print(f"gqjax {args.command}: interrupted", file=sys.stderr)
        return 130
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
