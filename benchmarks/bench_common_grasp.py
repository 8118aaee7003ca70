"""Benchmark: the seed-003 common-grasp search (3D-OCOG) end to end, per stage.

Cases (Section 7.1 of seed 003: mu = 1.15, s = 5 cone edges, Q_d = 0.1, edge
tolerance 4 %, alpha = 0.5):

* ``4obj``: 4 objects, k = 450 vertices, 3 fingers (paper: ~30 h in MATLAB);
* ``7obj``: 7 objects, k = 250, 3 fingers (paper: 16 h);
* ``4fing``: 4 objects, k = 100, 4 fingers (paper: 51 h);
* ``mug`` (optional): one mug, its handle and its rim as two regions, mu = 0.6
  (Figure 18: one gripper configuration that grasps the mug either way).

Objects: the meshes of ../shared/meshes (robosuite household objects, metres)
plus procedural trimesh solids, all of the same scale as the paper's objects.

Usage::

    python benchmarks/bench_common_grasp.py --quick        # CPU, tiny k (~2 min)
    python benchmarks/bench_common_grasp.py                # GPU, the seed's settings
    python benchmarks/bench_common_grasp.py --cases 4obj --vertices 450

Writes ``benchmarks/results/common_grasp[_quick].json`` (device, versions,
parameters, per-stage seconds, counts) and one PNG per case with the best
common grasp (or the cover's grasps) drawn on every object.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SHARED = ROOT.parent / "shared" / "meshes"
RESULTS = ROOT / "benchmarks" / "results"

import jax  # noqa: E402
import trimesh  # noqa: E402

import gqjax  # noqa: E402
from gqjax import common_grasp as cg  # noqa: E402

# The seed's reported runtimes (Section 7.1), hours.
SEED_HOURS = {"4obj": 30.0, "7obj": 16.0, "4fing": 51.0}
# The seed's reported counts (Section 7.1) for comparison.
SEED_COUNTS = {"4obj": {"fcgs_mean": 915630, "registry": 53796, "common_to_all": 82,
                        "best_q": 0.41},
               "7obj": {"common_to_all": 111, "best_q": 0.32}}
FULL = {"4obj": dict(objects=4, vertices=450, fingers=3),
        "7obj": dict(objects=7, vertices=250, fingers=3),
        "4fing": dict(objects=4, vertices=100, fingers=4),
        "mug": dict(objects=2, vertices=200, fingers=3, mu=0.6)}
QUICK = {"4obj": dict(objects=4, vertices=16, fingers=3),
         "7obj": dict(objects=7, vertices=12, fingers=3),
         "4fing": dict(objects=4, vertices=9, fingers=4),
         "mug": dict(objects=2, vertices=16, fingers=3, mu=0.6)}


def procedural():
    """Procedural objects of the household meshes' scale (metres)."""
    box = trimesh.creation.box((0.05, 0.05, 0.12))
    cyl = trimesh.creation.cylinder(0.03, 0.12, sections=48)
    cap = trimesh.creation.capsule(0.08, 0.025, count=(24, 24))
    return [cg.GraspObject(box, "box"), cg.GraspObject(cyl, "cylinder"),
            cg.GraspObject(cap, "capsule")]


def mug():
    """A procedural mug: open cup, bottom and a torus handle (metres)."""
    body = trimesh.creation.annulus(r_min=0.035, r_max=0.04, height=0.1, sections=48)
    bottom = trimesh.creation.cylinder(radius=0.04, height=0.008, sections=48)
    bottom.apply_translation([0, 0, -0.046])
    handle = trimesh.creation.torus(major_radius=0.03, minor_radius=0.007, major_sections=32,
                                    minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.055, 0, 0])
    return trimesh.util.concatenate([body, bottom, handle])


def mug_regions():
    """The mug's handle (outside the cup) and its rim band, as two objects."""
    m = mug()
    handle = cg.Box([0.045, -1, -1], [1, 1, 1])
    rim = cg.Box([-1, -1, 0.035], [0.045, 1, 1])
    return cg.regions_of(m, [handle, rim], name="mug")


def objects(count):
    """The first ``count`` objects: shared meshes first, then procedural ones."""
    out = []
    if SHARED.is_dir():
        for name in ("milk", "cereal", "can", "bottle", "lemon"):
            path = SHARED / f"{name}.stl"
            if path.exists():
                out.append(cg.GraspObject(trimesh.load(path, force="mesh"), name))
    out += procedural()
    if len(out) < count:
        raise SystemExit(f"need {count} objects, have {len(out)}")
    return out[:count]


def device_info():
    d = jax.devices()[0]
    return {"platform": d.platform, "device_kind": getattr(d, "device_kind", str(d)),
            "count": jax.device_count()}


def versions():
    import scipy

    return {"python": platform.python_version(), "jax": jax.__version__,
            "jaxlib": getattr(jax.lib, "__version__", None) or jax.__version__,
            "numpy": np.__version__, "scipy": scipy.__version__,
            "trimesh": trimesh.__version__, "gqjax": gqjax.__version__}


def run_case(name, spec, args):
    objs = mug_regions() if name == "mug" else objects(spec["objects"])
    mu = spec.get("mu", args.mu)
    model = cg.seed_model(friction=mu, cone="exact" if args.exact else args.cone)
    tol = cg.Tolerances(edge=args.edge, alpha=args.alpha)
    last = {"t": time.perf_counter()}

    def progress(stage, done, total):
        if time.perf_counter() - last["t"] > 5 or done == total:
            last["t"] = time.perf_counter()
            print(f"  [{name}] {stage}: {done}/{total}", file=sys.stderr, flush=True)

    kw = {}
    if args.score_batch:
        kw["score_batch"] = args.score_batch
    if args.enum_chunk:
        kw["enum_chunk"] = args.enum_chunk
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # non-watertight meshes: centroid fallback
        t0 = time.perf_counter()
        res = cg.search(objs, spec["fingers"], model, vertices=spec["vertices"], q_min=args.q_min,
                        tolerances=tol, reduction=args.reduction, progress=progress, **kw)
        wall = time.perf_counter() - t0
    combos = sum(s.stats["combinations"] for s in res.sets)
    scored = sum(s.stats["scored"] for s in res.sets)
    t = res.timings
    best = res.best()
    out = {
        "case": name, "objects": res.objects, "fingers": spec["fingers"],
        "vertices": spec["vertices"], "wall_s": wall, "timings_s": t,
        "combinations": combos, "scored": scored,
        "combinations_per_s": combos / max(t.get("enumerate", 0) + t.get("score", 0), 1e-9),
        "scored_per_s": scored / max(t.get("score", 1e-9), 1e-9),
        "fcgs": {s.name: len(s) for s in res.sets},
        "per_object": {s.name: s.stats for s in res.sets},
        "registry": res.stats["registry"], "common_to_all": res.stats["common_to_all"],
        "cover": res.cover.tolist(), "cover_objects": [
            [res.objects[j] for j in np.nonzero(res.members[c])[0]] for c in res.cover],
        "best": None if best is None else {
            "row": best, "quality": float(res.entry_quality[best]),
            "features": res.features[best].tolist()},
        "seed_hours": SEED_HOURS.get(name),
        "speedup_vs_seed": None if args.quick or name not in SEED_HOURS
        else SEED_HOURS[name] * 3600 / wall,
        "seed_counts": SEED_COUNTS.get(name),
        "settings": res.settings,
    }
    plot(res, RESULTS / f"common_grasp_{name}{'_quick' if args.quick else ''}.png", name)
    return out


def plot(res, path, title):
    """Draw the chosen common grasp(s) on every object (matplotlib Agg, 3-D)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    q = len(res.objects)
    cols = min(q, 4)
    rows = math.ceil(q / cols)
    fig = plt.figure(figsize=(4 * cols, 4 * rows))
    best = res.best()
    for r, s in enumerate(res.sets):
        ax = fig.add_subplot(rows, cols, r + 1, projection="3d")
        row = best if best is not None else int(res.assignment[r])
        c = s.vertices.mean(0)
        h = 0.55 * float(np.ptp(s.vertices, axis=0).max())
        if s.mesh is not None:
            tri = np.asarray(s.mesh.vertices)[np.asarray(s.mesh.faces)]
            # Only the faces inside the view (a region object shows its region).
            tri = tri[np.all(np.abs(tri.mean(axis=1) - c) <= h, axis=1)]
            if len(tri) > 3000:
                tri = tri[np.random.default_rng(0).choice(len(tri), 3000, replace=False)]
            ax.add_collection3d(Poly3DCollection(tri, alpha=0.08, facecolor="0.6",
                                                 edgecolor="0.75", linewidths=0.2))
        tm = s.vertices
        ax.scatter(tm[:, 0], tm[:, 1], tm[:, 2], s=1, c="0.45")
        if row >= 0 and res.members[row, r]:
            p = res.points[row, r]
            n = res.normals[row, r]
            L = 0.25 * float(np.ptp(s.vertices, axis=0).max())
            ax.add_collection3d(Poly3DCollection([p], alpha=0.35, facecolor="tab:blue"))
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=40, c="tab:red", depthshade=False)
            ax.quiver(p[:, 0] - L * n[:, 0], p[:, 1] - L * n[:, 1], p[:, 2] - L * n[:, 2],
                      n[:, 0], n[:, 1], n[:, 2], length=L, color="tab:red")
            ax.set_title(f"{s.name}\nQ = {res.quality[row, r]:.3f} (row {row})", fontsize=9)
        else:
            ax.set_title(f"{s.name}\n(no common grasp)", fontsize=9)
        ax.set_xlim(c[0] - h, c[0] + h)
        ax.set_ylim(c[1] - h, c[1] + h)
        ax.set_zlim(c[2] - h, c[2] + h)
        ax.set_box_aspect((1, 1, 1))
        ax.tick_params(labelsize=6)
    fig.suptitle(f"3D-OCOG {title}: {res.n_fingers} fingers, "
                 f"{len(res.common())} grasps common to all objects", fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="CPU-sized k (minutes)")
    ap.add_argument("--cases", default=None,
                    help="comma list of 4obj,7obj,4fing,mug (default: 4obj,7obj,4fing; "
                    "--quick: 4obj,7obj,mug, since the 4-contact engine alone compiles for "
                    "~2 min on a CPU)")
    ap.add_argument("--vertices", type=int, default=None, help="override k for every case")
    ap.add_argument("--mu", type=float, default=1.15)
    ap.add_argument("--cone", type=int, default=5, help="cone edges s (paper: 5)")
    ap.add_argument("--exact", action="store_true", help="exact friction cones instead")
    ap.add_argument("--q-min", type=float, default=0.1)
    ap.add_argument("--edge", type=float, default=0.04)
    ap.add_argument("--alpha", type=float, default=0.5)
    ap.add_argument("--reduction", default="sample")
    ap.add_argument("--score-batch", type=int, default=None)
    ap.add_argument("--enum-chunk", type=int, default=None)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    table = QUICK if args.quick else FULL
    if args.cases is None:
        args.cases = "4obj,7obj,mug" if args.quick else "4obj,7obj,4fing"
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    results = []
    for name in cases:
        spec = dict(table[name])
        if args.vertices:
            spec["vertices"] = args.vertices
        print(f"case {name}: {spec}", file=sys.stderr, flush=True)
        results.append(run_case(name, spec, args))
    payload = {"benchmark": "common_grasp", "quick": args.quick, "device": device_info(),
               "versions": versions(), "x64": bool(jax.config.jax_enable_x64),
               "params": {"mu": args.mu, "cone": "exact" if args.exact else args.cone,
                          "q_min": args.q_min,
                          "edge": args.edge, "alpha": args.alpha, "reduction": args.reduction,
                          "forces": "unit", "torque_scale": 1000.0},
               "cases": results, "time": time.strftime("%Y-%m-%d %H:%M:%S")}
    out = Path(args.out) if args.out else RESULTS / (
        "common_grasp_quick.json" if args.quick else "common_grasp.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(payload, indent=1, default=str))
    stages = ("compile", "surface", "enumerate", "score", "features", "join", "registry",
              "rearrange", "classify", "total")
    print(f"\ndevice: {payload['device']['device_kind']}  jax {jax.__version__}")
    print("case   k   n  q  " + " ".join(f"{s[:9]:>9}" for s in stages) + "   comb/s    FCGS  Z"
          "  all  bestQ  vs seed")
    for r in results:
        t = r["timings_s"]
        fc = int(np.mean(list(r["fcgs"].values())))
        bq = r["best"]["quality"] if r["best"] else float("nan")
        sp = f"{r['speedup_vs_seed']:.0f}x" if r["speedup_vs_seed"] else "-"
        print(f"{r['case']:<6}{r['vertices']:>4}{r['fingers']:>3}{len(r['objects']):>3}  "
              + " ".join(f"{t.get(s, 0.0):9.2f}" for s in stages)
              + f" {r['combinations_per_s']:8.0f} {fc:7d} {r['registry']:3d}"
              f" {r['common_to_all']:4d} {bq:6.3f} {sp:>8}")
    print(f"\nwrote {out}")
    return payload


if __name__ == "__main__":
    main()
