"""Peer presets against our own implementations of the peers' algorithms (issue 21).

For each object, contact count and preset (``dexnet``, ``dexnet-hard``,
``graspit``): random surface grasps scored by ``gqjax.metrics.peers.score``
and by the step-by-step implementations of Dex-Net's ``ferrari_canny_L1`` and
GraspIt!'s epsilon in tests/peer_references.py (test code, kept out of the
package on purpose: it is the independent check).  Reported per case: the
largest relative difference (against ``max(|ref|, 1e-6 S)``), rows above
1e-6, the peer's non-force-closure rows, Dex-Net's boundary rows (origin on
the hull, where its number is the regulariser over Qhull's simplex) and the
preset's time per grasp.

For Dex-Net it also measures how ill-conditioned the peer's own number is:
the rows whose reference value moves by more than 1e-6 when the same unit
normals are renormalised (a change of at most an ulp per component).

    python benchmarks/bench_peers.py             # 200 grasps per case
    python benchmarks/bench_peers.py --grasps 32 --name peers_quick
    python benchmarks/bench_peers.py --cli       # through `gqjax score` (float32 JAX)

``--cli`` scores 64 random 4-contact sphere grasps with ``gqjax score MESH
GRASPS --config NAME`` in a fresh process (JAX's float32 default, as a user
runs it) and compares ``result.value`` with the references; ``--python``
picks the interpreter, so an older checkout's CLI can be measured the same
way.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402
import peer_references as ref  # noqa: E402

from gqjax import defaults  # noqa: E402
from gqjax.metrics import peers  # noqa: E402

SHARED = ROOT.parent / "shared" / "meshes"


def objects(shared: bool) -> dict:
    out = {"sphere": trimesh.creation.icosphere(subdivisions=3, radius=0.05),
           "box": trimesh.creation.box(extents=(0.1, 0.06, 0.04))}
    if shared and SHARED.is_dir():
        for path in sorted(SHARED.glob("*.stl")):
            out[path.stem] = trimesh.load(path, force="mesh")
    return out


def grasps(mesh, n: int, m: int, seed: int):
    pts, faces = trimesh.sample.sample_surface(mesh, n * m, seed=seed)
    nrm = -np.asarray(mesh.face_normals)[faces]
    return np.asarray(pts).reshape(n, m, 3), nrm.reshape(n, m, 3)


def reference(name, mesh, model, p, n):
    """The peer's number per grasp by our step-by-step implementation."""
    c = np.asarray(model.center)
    vals, scales, renorm = [], [], []
    for b in range(len(p)):
        if name == "graspit":
            radius = np.max(np.linalg.norm(mesh.vertices - c, axis=1))
            W = ref.graspit_wrenches(p[b], n[b], 0.5, 8, c, radius)
            vals.append(ref.graspit_reference(W))
            renorm.append(vals[-1])
        else:
            soft = name == "dexnet"
            W = ref.dexnet_grasp_matrix(p[b], n[b], 0.5, 8, 1000.0, c, soft=soft)
            vals.append(ref.dexnet_reference(W))
            unit = n[b] / np.linalg.norm(n[b], axis=1, keepdims=True)
            renorm.append(ref.dexnet_reference(
                ref.dexnet_grasp_matrix(p[b], unit, 0.5, 8, 1000.0, c, soft=soft)))
        scales.append(np.max(np.linalg.norm(W, axis=1)))
    return np.array(vals), np.array(scales), np.array(renorm)


def cli_run(args):
    """The presets through the CLI in a fresh float32 process."""
    import subprocess
    import tempfile

    from gqjax.io.grasp_files import GraspSet, load_grasps, save_grasps

    tmp = Path(tempfile.mkdtemp())
    objects(False)["sphere"].export(tmp / "sphere.stl")
    mesh = trimesh.load(tmp / "sphere.stl")
    p, n = grasps(mesh, args.grasps, 4, seed=7)
    save_grasps(tmp / "g.npz", GraspSet(p, n, True, 0.5))
    version = subprocess.run([args.python, "-c", "import gqjax; print(gqjax.__version__, "
                              "gqjax.__file__)"], capture_output=True, text=True).stdout.strip()
    cases = {}
    for name in ("dexnet", "dexnet-hard", "graspit"):
        subprocess.run([args.python, "-m", "gqjax.cli", "score", str(tmp / "sphere.stl"),
                        str(tmp / "g.npz"), "--config", name, "--out", str(tmp / f"{name}.json"),
                        "--quiet", "--no-cache"], check=True)
        got = load_grasps(tmp / f"{name}.json").results["value"]
        model, _ = peers.preset(name, mesh)
        want, S, _ = reference(name, mesh, model, p, n)
        err = np.abs(got - want) / np.maximum(np.abs(want), 1e-6 * S)
        cases[name] = {"grasps": len(p), "max_rel": float(err.max()),
                       "rows_above_1e-6": int((err > 1e-6).sum())}
        print(name, cases[name], flush=True)
    common.write_result(args.name if args.name != "peers" else "peers_cli", {
        "environment": common.environment(), "cli_python": args.python, "cli_gqjax": version,
        "parameters": {"object": "icosphere r 0.05 m (STL)", "contacts": 4, "seed": 7,
                       "friction": 0.5, "jax_precision": "float32 (the CLI's default)"},
        "cases": cases})


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grasps", type=int, default=None, help="per case (200; --cli 64)")
    ap.add_argument("--no-shared", action="store_true", help="sphere and box only")
    ap.add_argument("--cli", action="store_true", help="through `gqjax score` (see above)")
    ap.add_argument("--python", default=sys.executable, help="interpreter for --cli")
    ap.add_argument("--name", default="peers")
    args = ap.parse_args()
    if args.cli:
        args.grasps = args.grasps or 64
        return cli_run(args)
    args.grasps = args.grasps or 200
    rows, cases = [], {}
    for kind, mesh in objects(not args.no_shared).items():
        for m in (3, 4):
            p, n = grasps(mesh, args.grasps, m, seed=1000 * m + len(kind))
            for name in ("dexnet", "dexnet-hard", "graspit"):
                model, _ = peers.preset(name, mesh)
                t0 = time.perf_counter()
                got = peers.score(p, n, name, mesh)
                dt = time.perf_counter() - t0
                want, S, renorm = reference(name, mesh, model, p, n)
                floor = np.maximum(np.abs(want), 1e-6 * S)
                err = np.abs(got.peer_value - want) / floor
                moved = np.abs(renorm - want) / floor
                nfc = (defaults.GRASPIT_NOT_FORCE_CLOSURE if name == "graspit"
                       else defaults.DEXNET_NOT_FORCE_CLOSURE)
                boundary = ((np.abs(got.value) <= defaults.PEER_BOUNDARY_RTOL * S)
                            & (want > 0) & (name == "dexnet"))
                case = {"object": kind, "contacts": m, "preset": name, "grasps": len(p),
                        "max_rel": float(err.max()), "rows_above_1e-6": int((err > 1e-6).sum()),
                        "peer_not_force_closure": int((want == nfc).sum()),
                        "dexnet_boundary_rows": int(boundary.sum()),
                        "boundary_max_abs": float(np.abs(got.peer_value - want)[boundary]
                                                  .max(initial=0.0)),
                        "renormalised_normals_rows_moved": int((moved > 1e-6).sum()),
                        "renormalised_normals_max_abs": float(np.abs(renorm - want).max()),
                        "seconds_per_grasp_incl_compile": dt / len(p)}
                cases[f"{name}/{kind}/m{m}"] = case
                rows.append([name, kind, m, len(p), f"{case['max_rel']:.2g}",
                             case["rows_above_1e-6"], case["peer_not_force_closure"],
                             case["dexnet_boundary_rows"],
                             case["renormalised_normals_rows_moved"],
                             f"{1e3 * case['seconds_per_grasp_incl_compile']:.2f}"])
                print(" ".join(map(str, rows[-1])), flush=True)
    print(common.table(rows, ["preset", "object", "m", "grasps", "max rel", "> 1e-6",
                              "peer not FC", "boundary", "renorm moved", "ms/grasp"]))
    worst = max(c["max_rel"] for c in cases.values())
    common.write_result(args.name, {
        "environment": common.environment(),
        "parameters": {"grasps": args.grasps, "friction": 0.5, "edges": 8,
                       "rtol": 1e-6, "floor": "1e-6 S", "objects": sorted({c["object"] for c in
                                                                            cases.values()})},
        "cases": cases, "max_rel": worst,
        "rows_above_1e-6": sum(c["rows_above_1e-6"] for c in cases.values()),
        "rows": sum(c["grasps"] for c in cases.values())})


if __name__ == "__main__":
    main()
