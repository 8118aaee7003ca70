"""Seed 002 (Qiu & Kermani 2022) Section 4: its method vs Qhull-m vs the exact L-inf metric.

The paper's experiment: mu = 0.3, 3 / 4 / 5 contacts on a banana / power drill
/ cleanser bottle (YCB point clouds), random force-closure grasps, torques
about the point cloud's centroid with lambda = 1; its method (Algorithm 1)
against Qhull-m, m = 5, 8, 9, 10, 13, 15, 17 (Tables 2-4).  Here, for the same
contact counts, on one procedural and one real mesh each (3: a bent-ellipsoid
"banana" and lemon.stl; 4: a capsule "drill handle" and cereal.stl; 5: a
cylinder "cleanser bottle" and bottle.stl), per grasp:

* the paper's method, ``continuous_boundary_q`` (profile solver: the global
  optimum of Eqs. 36/39 as written) and its fmincon-like variant (one SLSQP
  start), with the four sub-distances and wall time;
* the exact Q of the paper's own Cartesian-product model
  (``cartesian_product_q``);
* Qhull-m as the paper describes it (unit normal force per finger, all m^n
  primitive-wrench combinations, one Qhull call: the project's norm "linf"),
  and the same with a zero wrench per finger (norm "linf0", the normalisation
  of the paper's own Eq. 8 with h = 1), for m = 5..17 as far as a per-grasp
  CPU budget allows (Qhull's cost grows like ~m^(n+2)); values are signed
  (-dist(0, P) when the origin is outside), the paper's literal min |facet
  offset| is recorded as ``unsigned_value``;
* the circumscribed m-pyramid at the largest m reached: an upper bound on the
  exact-cone value, the inscribed ones being lower bounds;
* the correct value, ``gqjax.ferrari_canny(..., GraspModel(friction=0.3,
  cone="exact", norm="linf"), tol=1e-6)`` -- one masked batch of all grasps
  (3..5 contacts padded to 5, one compile); full mode adds norm "linf0".

Grasps are force closure for the L1 8-pyramid model (the paper's "random
force-closure grasps"); under unit normal force per finger (linf) most of them
are NOT force closure, which the signed values show and the paper's unsigned
Qhull reading hides.  The difference between the paper's values and the
correct one is explained in the JSON's "explanation" field.

Timing: the host methods run single-threaded (BLAS pinned to 1) in
``--workers`` processes, one grasp per process at a time; per-call CPU time
(process_time) is what the tables show, immune to other processes on a shared
machine; the load average is recorded.  The engine's numbers are one batched
call (after a compiling first call, recorded separately).

Usage:
  python benchmarks/bench_continuous_boundary.py --quick   # CPU smoke run (< 2 min idle 2 cores)
  python benchmarks/bench_continuous_boundary.py           # full: GPU machine, 16 cores
Writes benchmarks/results/continuous_boundary[_quick].json and .png.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for _p in (str(ROOT), str(ROOT / "benchmarks")):
    if _p not in sys.path:
        sys.path.insert(0, _p)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import trimesh  # noqa: E402
from scipy.spatial import ConvexHull  # noqa: E402

import gqjax  # noqa: E402
from gqjax.baselines import continuous_boundary as cb

from common import RESULTS, environment, table, write_result  # noqa: E402

MU = 0.3
M_PAPER = (5, 8, 9, 10, 13, 15, 17)
SHARED_MESHES = ROOT.parent / "shared" / "meshes"
CLOUD_POINTS = 3000          # surface samples per object (the "point cloud")
MIN_FINGER_GAP = 0.01        # metres between any two contacts of a grasp
FC_EDGES = 8                 # inscribed pyramid used to select force-closure grasps
FC_MARGIN = 1e-5             # its L1 inradius must exceed this (N, N m)
ENGINE_TOL = 1e-6            # engine's certified gap for the exact cones (N, N m)

EXPLANATION = (
    "Correct value: gqjax.ferrari_canny(GraspModel(friction=0.3, cone='exact', norm='linf')), "
    "the L-inf Q-distance with exactly unit normal force per finger -- the limit m -> inf of the "
    "paper's own Qhull-m, whose inscribed pyramids give lower and circumscribed ones upper bounds. "
    "The paper (Eqs. 9-12) models a contact's wrench set as the Cartesian product F_i x T_i of a "
    "force set and a torque set, so its grasp wrench space is W_prod = (sum F_i) x (sum T_i): "
    "any force combined with any torque.  A contact can only apply (f, p_i x f) with the SAME f, "
    "so the true set is sum_i {(f, S_i f)}, which is contained in W_prod.  Hence "
    "Q_linf <= Q_linf0 <= Q(W_prod) (checked per grasp: 'exact_linf_below_product'); W_prod "
    "declares grasps force closure that are not (exact_linf < 0 while W_prod > 0).  The number "
    "Algorithm 1 returns is a further artefact: its sub-problems keep theta_1 free after "
    "eliminating the equal-normal condition, so the summed points leave the cones and can "
    "cancel (value ~ 0), and every sub-problem is homogeneous in the magnitudes so the value "
    "scales with the Remark's arbitrary lower bound 1e-3; it has no order relation with Q "
    "(counts 'paper_above/below_exact_linf').  The paper's Qhull step (3) reads the minimum "
    "|facet offset|, a positive number even when the origin is outside (not force closure); "
    "here Qhull-m values are signed (-dist(0, P) outside), as in the engine.")


# ---------------------------------------------------------------------------
# objects and grasps
# ---------------------------------------------------------------------------
def banana() -> trimesh.Trimesh:
    """Procedural banana: an 18 x 3.6 x 3.6 cm ellipsoid bent on a 12 cm arc."""
    m = trimesh.creation.icosphere(subdivisions=4)
    v = m.vertices * np.array([0.09, 0.018, 0.018])
    rb = 0.12
    phi = v[:, 0] / rb
    r = rb - v[:, 1]
    bent = np.stack([r * np.sin(phi), rb - r * np.cos(phi), v[:, 2]], axis=1)
    return trimesh.Trimesh(bent, m.faces, process=True)


def objects(nc: int):
    """(name, mesh) pairs for a contact count: one procedural, one real if present."""
    proc = {3: ("banana (procedural)", banana),
            4: ("capsule (procedural)", lambda: trimesh.creation.capsule(height=0.12,
                                                                          radius=0.025)),
            5: ("cylinder (procedural)", lambda: trimesh.creation.cylinder(radius=0.03,
                                                                            height=0.2,
                                                                            sections=64))}[nc]
    real = {3: "lemon", 4: "cereal", 5: "bottle"}[nc]
    out = [(proc[0], proc[1]())]
    path = SHARED_MESHES / f"{real}.stl"
    if path.exists():
        out.append((f"{real}.stl", trimesh.load(path, force="mesh")))
    return out


def l1_inradius(p, n):
    w = cb.primitive_wrenches(p, n, MU, FC_EDGES).reshape(-1, 6)
    try:
        return float(np.min(-ConvexHull(w).equations[:, -1]))
    except Exception:       # flat wrench set: not force closure
        return -1.0


def sample_grasps(mesh, nc: int, count: int, seed: int):
    """Random force-closure grasps from a surface point cloud (paper Section 4.2).

    Returns centred points (count, nc, 3), inward normals, and the centroid of
    the point cloud (the paper's centre of mass).
    """
    pts, face = trimesh.sample.sample_surface(mesh, CLOUD_POINTS, seed=seed)
    normals = -np.asarray(mesh.face_normals)[face]
    c = pts.mean(axis=0)
    rng = np.random.default_rng(seed)
    P, N, tries = [], [], 0
    while len(P) < count:
        tries += 1
        if tries > 200000:
            raise RuntimeError("could not find enough force-closure grasps")
        idx = rng.choice(len(pts), nc, replace=False)
        p = pts[idx] - c
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(nc)
        if d.min() < MIN_FINGER_GAP:
            continue
        if l1_inradius(p, normals[idx]) > FC_MARGIN:
            P.append(p)
            N.append(normals[idx])
    return np.array(P), np.array(N), c, tries


# ---------------------------------------------------------------------------
# per-grasp measurements
# ---------------------------------------------------------------------------
def timed(fn, *a, **k):
    """``fn(*a, **k)`` with its wall and CPU seconds (the machine may be shared)."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn(*a, **k)
    return out, time.perf_counter() - w0, time.process_time() - c0


def qhull_sweep(p, n, nc: int, m_list, budget_s: float, norms=("linf", "linf0")):
    """Qhull-m (linf: the paper's, unit normal force) and linf0, ascending m, in a CPU budget.

    A call is skipped when the CPU already spent on this grasp plus its
    predicted cost (the last m's cost scaled by (m / m_last)^(nc+1)) exceeds
    ``budget_s``.  Each norm's largest m reached is repeated with the
    circumscribed pyramid (an upper bound of the exact-cone value).
    """
    out = {k: {} for k in norms}
    last = {k: None for k in norms}
    spent = 0.0
    for m in m_list:
        for key in norms:
            if last[key] is not None:
                m0, t0 = last[key]
                # measured CPU growth is ~m^nc .. m^(nc+1) (hull facets)
                predicted = t0 * (m / m0) ** (nc + 1)
                if spent + predicted > budget_s:
                    continue
            q, wall, cpu = timed(cb.qhull_m_q, p, n, MU, m, include_zero=key == "linf0",
                                 strategy="all", max_points=10**7)
            spent += cpu
            last[key] = (m, cpu)
            out[key][m] = {"value": q.value, "facet_value": q.facet_value,
                           "unsigned_value": q.unsigned_value,
                           "origin_inside": q.origin_inside, "status": q.status,
                           "time_s": wall, "cpu_s": cpu, "n_points": q.n_points,
                           "n_facets": q.n_facets}
    circ = {}
    for key in norms:
        if out[key]:
            m_top = max(out[key])
            q = cb.qhull_m_q(p, n, MU, m_top, include_zero=key == "linf0", circumscribed=True,
                             strategy="incremental")
            circ[key] = {"m": m_top, "value": q.value, "time_s": q.wall_time}
    return out, circ


def paper_method(p, n):
    r, _, cpu = timed(cb.continuous_boundary_q, p, n, MU)
    s, _, cpu1 = timed(cb.continuous_boundary_q, p, n, MU, method="slsqp", n_starts=1)
    return {
        "value": r.value, "time_s": r.wall_time, "cpu_s": cpu, "slsqp1_cpu_s": cpu1,
        "branch": r.branch, "success": r.success,
        "d": {k: getattr(r, k) for k in ("d_1f", "d_1t", "d_2f", "d_2t")},
        "iterations": r.iterations, "warnings": list(r.warnings),
        "slsqp1_value": s.value, "slsqp1_time_s": s.wall_time,
        "slsqp1_d": {k: getattr(s, k) for k in ("d_1f", "d_1t", "d_2f", "d_2t")},
    }


def measure_grasp(task):
    """All host-side (numpy/scipy) measurements of one grasp; runs in a worker."""
    nc, name, p, n, budget = task
    p, n = np.asarray(p), np.asarray(n)
    rec = {"nc": nc, "object": name, "points": p.tolist(), "normals": n.tolist()}
    rec["paper"] = paper_method(p, n)
    pr, _, cpu = timed(cb.cartesian_product_q, p, n, MU)
    rec["product"] = {"value": pr.value, "force_radius": pr.force_radius,
                      "torque_radius": pr.torque_radius, "time_s": pr.wall_time, "cpu_s": cpu}
    rec["qhull"], rec["circumscribed"] = qhull_sweep(p, n, nc, M_PAPER, budget)
    return rec


def sample_task(task):
    """Sample ``count`` force-closure grasps of ``nc`` contacts on one object."""
    nc, obj, count, seed = task
    name, mesh = objects(nc)[obj]
    P, N, c, tries = sample_grasps(mesh, nc, count, seed=seed)
    info = {"nc": nc, "object": name, "grasps": count, "tries": tries, "center": c.tolist(),
            "watertight": bool(mesh.is_watertight), "extents_m": mesh.extents.tolist()}
    return info, P, N


def pool_map(fn, tasks, workers: int):
    """``map(fn, tasks)`` in ``workers`` processes (in order); inline for 1."""
    if workers <= 1 or len(tasks) <= 1:
        return [fn(t) for t in tasks]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    # spawn: never fork a process that may hold JAX's threads.  The workers do
    # host work only; keep them off the accelerator (each would otherwise
    # preallocate GPU memory if anything touched a JAX backend).
    saved = {k: os.environ.get(k) for k in ("JAX_PLATFORMS", "XLA_PYTHON_CLIENT_PREALLOCATE")}
    os.environ["JAX_PLATFORMS"] = "cpu"
    os.environ["XLA_PYTHON_CLIENT_PREALLOCATE"] = "false"
    try:
        with ProcessPoolExecutor(max_workers=min(workers, len(tasks)),
                                 mp_context=mp.get_context("spawn")) as ex:
            return list(ex.map(fn, tasks))
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def engine_values(P, N, M, norm: str):
    """The engine's exact-cone value for a masked batch (one compile for 3..5 contacts)."""
    model = gqjax.GraspModel(friction=MU, cone="exact", norm=norm)
    t0 = time.perf_counter()
    q = gqjax.ferrari_canny(P, N, model, mask=M, tol=ENGINE_TOL)
    jax.block_until_ready(q.value)
    first = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    q = gqjax.ferrari_canny(P, N, model, mask=M, tol=ENGINE_TOL)
    jax.block_until_ready(q.value)
    run, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"value": np.asarray(q.value).tolist(), "upper": np.asarray(q.upper).tolist(),
            "status": np.asarray(q.status).astype(int).tolist(),
            "iterations": np.asarray(q.iterations).astype(int).tolist(),
            "first_call_s": first, "batch_run_s": run, "per_grasp_s": run / len(P),
            "batch_cpu_s": cpu, "per_grasp_cpu_s": cpu / len(P)}


def padded_batch(records, width=5):
    """(G, width, 3) points / normals and (G, width) mask of all grasps."""
    G = len(records)
    P = np.zeros((G, width, 3))
    N = np.tile([0.0, 0.0, 1.0], (G, width, 1))
    M = np.zeros((G, width), bool)
    for g, r in enumerate(records):
        p, n = np.asarray(r["points"]), np.asarray(r["normals"])
        k = len(p)
        P[g, :k], N[g, :k], M[g, :k] = p, n, True
        P[g, k:], N[g, k:] = p[0], n[0]     # finite filler, masked out
    return P, N, M


# ---------------------------------------------------------------------------
# summaries
# ---------------------------------------------------------------------------
def _stats(x):
    x = np.asarray([v for v in x if v is not None], float)
    if x.size == 0:
        return None
    return {"n": int(x.size), "min": float(x.min()), "max": float(x.max()),
            "mean": float(x.mean()), "sd": float(x.std(ddof=1)) if x.size > 1 else 0.0,
            "median": float(np.median(x))}


def summarise(records, engine_norms):
    """Per contact count: statistics of every method and the inequalities checked."""
    summary = {}
    for nc in sorted({r["nc"] for r in records}):
        rs = [r for r in records if r["nc"] == nc]
        s = {"grasps": len(rs),
             "paper_value": _stats([r["paper"]["value"] for r in rs]),
             "paper_time_s": _stats([r["paper"]["time_s"] for r in rs]),
             "paper_cpu_s": _stats([r["paper"]["cpu_s"] for r in rs]),
             "paper_slsqp1_cpu_s": _stats([r["paper"]["slsqp1_cpu_s"] for r in rs]),
             "paper_slsqp1_value": _stats([r["paper"]["slsqp1_value"] for r in rs]),
             "paper_slsqp1_time_s": _stats([r["paper"]["slsqp1_time_s"] for r in rs]),
             "paper_branch_d2": int(sum(r["paper"]["branch"] == "d_2" for r in rs)),
             "paper_guarded": int(sum(any("(3,2)" in w for w in r["paper"]["warnings"])
                                      for r in rs)),
             "product_value": _stats([r["product"]["value"] for r in rs]),
             "product_torque_binding": int(sum(r["product"]["torque_radius"]
                                               <= r["product"]["force_radius"] for r in rs)),
             "product_time_s": _stats([r["product"]["time_s"] for r in rs]),
             "product_cpu_s": _stats([r["product"]["cpu_s"] for r in rs]),
             "qhull": {}}
        for key in ("linf", "linf0"):
            per_m = {}
            for m in M_PAPER:
                vals = [r["qhull"].get(key, {}).get(m) for r in rs]
                vals = [v for v in vals if v is not None]
                if not vals:
                    continue
                ok = [v for v in vals if v["status"] == "ok"]
                e = {"value": _stats([v["value"] for v in vals]),
                     "unsigned_value": _stats([v["unsigned_value"] for v in ok]),
                     "origin_inside": int(sum(v["origin_inside"] for v in vals)),
                     "unsigned_positive_origin_outside": int(sum(
                         (not v["origin_inside"]) and v["unsigned_value"] > 0 for v in ok)),
                     "degenerate": len(vals) - len(ok),
                     "time_s": _stats([v["time_s"] for v in ok]),
                     "cpu_s": _stats([v["cpu_s"] for v in ok]),
                     "n_facets": _stats([v["n_facets"] for v in vals])}
                ref = f"exact_{key}"
                if key in engine_norms:
                    pairs = [(r["qhull"][key][m]["value"], r[ref], r[ref + "_upper"])
                             for r in rs if m in r["qhull"].get(key, {})]
                    # signed gap; relative to max(|Q|, 1e-3) (Q in N / N m)
                    e["rel_gap_to_exact"] = _stats([(x - q) / max(abs(q), 1e-3)
                                                    for x, q, _ in pairs])
                    e["above_exact_upper"] = int(sum(x > u + 1e-9 for x, _, u in pairs))
                per_m[m] = e
            s["qhull"][key] = per_m
        for key in engine_norms:
            ref = f"exact_{key}"
            q = [r[ref] for r in rs]
            s[ref] = _stats(q)
            s[ref + "_force_closure"] = int(sum(v > 0 for v in q))
            s[ref + "_converged"] = int(sum(r[ref + "_status"] & 1 == 1 for r in rs))
            s[ref + "_gap"] = _stats([r[ref + "_upper"] - r[ref] for r in rs])
            # The inequality that holds: Q_exact <= Q(W_prod) (W_exact c W_prod).
            s[ref + "_below_product"] = int(sum(r[ref + "_upper"] <= r["product"]["value"] + 1e-9
                                                for r in rs))
            s["product_minus_" + ref] = _stats([r["product"]["value"] - r[ref] for r in rs])
            # Algorithm 1 has no order with Q: count both sides.
            s["paper_above_" + ref] = int(sum(r["paper"]["value"] > r[ref + "_upper"]
                                              for r in rs))
            s["paper_below_" + ref] = int(sum(r["paper"]["value"] < r[ref] for r in rs))
            br = [r["bracket"][key] for r in rs if key in r.get("bracket", {})]
            s[ref + "_in_qhull_bracket"] = int(sum(lo - 1e-9 <= q <= hi + 1e-9
                                                   for lo, q, hi in br))
            s[ref + "_bracket_width"] = _stats([hi - lo for lo, _, hi in br])
        summary[nc] = s
    return summary


def plot(records, summary, engine_norms, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5))
    colours = {3: "tab:red", 4: "tab:blue", 5: "tab:green"}
    ax = axes[0]
    if "linf" in engine_norms:
        for nc in sorted(summary):
            rs = [r for r in records if r["nc"] == nc]
            x = np.array([r["exact_linf"] for r in rs])
            ax.scatter(x, [r["product"]["value"] for r in rs], marker="^", color=colours[nc],
                       label=f"{nc}c: paper's model W_prod, solved exactly")
            ax.scatter(x, [r["paper"]["value"] for r in rs], marker="o", color=colours[nc],
                       label=f"{nc}c: paper's Algorithm 1")
            top = [r["qhull"]["linf"][max(r["qhull"]["linf"])] for r in rs]
            ax.scatter(x, [t["unsigned_value"] for t in top], marker="s", facecolors="none",
                       edgecolors=colours[nc], label=f"{nc}c: Qhull-m, min |facet offset|")
            if "linf0" in engine_norms:
                ax.scatter(x, [r["exact_linf0"] for r in rs], marker="+", color=colours[nc],
                           label=f"{nc}c: exact linf0 (0..1 N normal force)")
        lo = min(min(r["exact_linf"] for r in records), -1e-3)
        ax.plot([lo, 0.05], [lo, 0.05], "k--", lw=1, label="y = x")
        ax.axvline(0.0, color="grey", lw=0.8)
        ax.set_xlim(2 * lo, 0.1)
        ax.set_xscale("symlog", linthresh=1e-3)
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.set_xlabel("correct Q: exact cone, linf (gqjax.ferrari_canny); < 0: not force closure")
        ax.set_ylabel("Q of the method (symlog)")
        ax.set_title("Seed 002 vs the correct exact L-inf value")
        ax.legend(fontsize=6, loc="lower right")
    ax = axes[1]
    for nc in sorted(summary):
        for key, ls in (("linf", "-"), ("linf0", "--")):
            per_m = summary[nc]["qhull"].get(key, {})
            ms = [m for m in per_m if "rel_gap_to_exact" in per_m[m]]
            if not ms:
                continue
            y = [-per_m[m]["rel_gap_to_exact"]["median"] for m in ms]
            ax.plot(ms, np.maximum(y, 1e-7), ls, marker="o", color=colours[nc],
                    label=f"{nc} contacts, Qhull-m {key}")
    ax.set_yscale("log")
    ax.set_xlabel("m (pyramid sides)")
    ax.set_ylabel("median (exact - Qhull-m) / max(|exact|, 1e-3)")
    ax.set_title("Qhull-m (inscribed, signed) stays below the exact value")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="CPU smoke run (< 2 min on 2 cores)")
    ap.add_argument("--grasps", type=int, default=None,
                    help="grasps per contact count (default 10 full, 1 quick)")
    ap.add_argument("--qhull-budget", type=float, default=None,
                    help="CPU seconds of Qhull per grasp (default 8 full, 1 quick)")
    ap.add_argument("--workers", type=int, default=None,
                    help="processes for the host (scipy) work (default: all cores full, 2 quick)")
    ap.add_argument("--no-engine", action="store_true", help="skip gqjax.ferrari_canny")
    ap.add_argument("--engine-linf0", action="store_true",
                    help="also the exact norm='linf0' value (one more compile; default in full)")
    ap.add_argument("--skip-linf0", action="store_true",
                    help="full mode without the norm='linf0' engine pass (saves one compile)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    quick = args.quick
    grasps = args.grasps or (1 if quick else 10)
    budget = args.qhull_budget if args.qhull_budget is not None else (1.0 if quick else 8.0)
    workers = args.workers or (2 if quick else (os.cpu_count() or 1))
    engine_norms = [] if args.no_engine else (
        ["linf", "linf0"] if (args.engine_linf0 or not (quick or args.skip_linf0)) else ["linf"])
    t_start = time.perf_counter()

    # 1. grasps (host, parallel over objects)
    tasks = []
    for nc in (3, 4, 5):
        n_obj = len(objects(nc)) if not quick else 1
        share = [grasps // n_obj + (1 if i < grasps % n_obj else 0) for i in range(n_obj)]
        tasks += [(nc, i, cnt, args.seed + 17 * nc + i) for i, cnt in enumerate(share) if cnt]
    sampled = pool_map(sample_task, tasks, workers)
    sampling = [info for info, _, _ in sampled]
    t_sampled = time.perf_counter()

    # 2. the paper's method, its model solved exactly, Qhull-m (host, parallel over grasps)
    jobs = [(info["nc"], info["object"], P[g].tolist(), N[g].tolist(), budget)
            for info, P, N in sampled for g in range(len(P))]
    records = pool_map(measure_grasp, jobs, workers)
    for r in records:
        print(f"nc={r['nc']} {r['object']:22s} paper={r['paper']['value']:.3g} "
              f"prod={r['product']['value']:.4g} qhull-linf(m={max(r['qhull']['linf'])})="
              f"{r['qhull']['linf'][max(r['qhull']['linf'])]['value']:.4g}", flush=True)
    t_host = time.perf_counter()

    # 3. the correct value: one masked batch of all grasps per norm
    engine_timing = {}
    if engine_norms:
        P, N, M = padded_batch(records)
        for norm in engine_norms:
            e = engine_values(P, N, M, norm)
            engine_timing[norm] = {k: e[k] for k in ("first_call_s", "batch_run_s", "per_grasp_s",
                                                     "batch_cpu_s", "per_grasp_cpu_s")}
            for i, r in enumerate(records):
                r[f"exact_{norm}"] = e["value"][i]
                r[f"exact_{norm}_upper"] = e["upper"][i]
                r[f"exact_{norm}_status"] = e["status"][i]
                r[f"exact_{norm}_iterations"] = e["iterations"][i]
        for r in records:
            r["bracket"] = {}
            for key in engine_norms:
                if r["qhull"].get(key) and key in r["circumscribed"]:
                    lo = r["qhull"][key][max(r["qhull"][key])]["value"]
                    r["bracket"][key] = [lo, r[f"exact_{key}"], r["circumscribed"][key]["value"]]

    summary = summarise(records, engine_norms)
    name = "continuous_boundary_quick" if quick else "continuous_boundary"
    payload = {
        "benchmark": "seed 002 continuous boundary vs Qhull-m vs exact L-inf",
        "environment": environment(),
        "load_average": os.getloadavg(),
        "parameters": {"mu": MU, "m_list": M_PAPER, "grasps_per_contact_count": grasps,
                       "qhull_budget_s_per_grasp": budget, "workers": workers,
                       "engine_norms": engine_norms, "engine_tol": ENGINE_TOL,
                       "lower_bound": cb.PAPER_LOWER_BOUND, "theta_grid": cb.THETA_GRID,
                       "cloud_points": CLOUD_POINTS, "fc_edges": FC_EDGES,
                       "fc_margin": FC_MARGIN, "min_finger_gap_m": MIN_FINGER_GAP,
                       "seed": args.seed, "torque_scale": 1.0,
                       "center": "point-cloud centroid (points are centred)"},
        "explanation": EXPLANATION,
        "sampling": sampling,
        "engine_timing": engine_timing,
        "summary": summary,
        "records": records,
        "phase_wall_s": {"sampling": t_sampled - t_start, "host_methods": t_host - t_sampled,
                         "engine": time.perf_counter() - t_host},
        "total_wall_s": time.perf_counter() - t_start,
    }
    path = write_result(name, payload)
    png = RESULTS / f"{name}.png"
    plot(records, summary, engine_norms, png)
    if os.environ.get("OUT"):
        import shutil

        shutil.copy(png, Path(os.environ["OUT"]) / png.name)

    rows = []
    for nc, s in summary.items():
        rows.append([nc, "paper Alg. 1 (profile)", s["paper_value"]["min"], s["paper_value"]["max"],
                     s["paper_cpu_s"]["mean"], s["grasps"]])
        rows.append([nc, "paper Alg. 1 (SLSQP x1)", s["paper_slsqp1_value"]["min"],
                     s["paper_slsqp1_value"]["max"], s["paper_slsqp1_cpu_s"]["mean"], s["grasps"]])
        rows.append([nc, "paper model W_prod, exact", s["product_value"]["min"],
                     s["product_value"]["max"], s["product_cpu_s"]["mean"], s["grasps"]])
        for key in ("linf", "linf0"):
            for m, e in s["qhull"].get(key, {}).items():
                cpu = e["cpu_s"] or {"mean": 0.0}
                rows.append([nc, f"Qhull-{m} {key}" + (f" ({e['degenerate']} flat)"
                                                       if e["degenerate"] else ""),
                             e["value"]["min"], e["value"]["max"], cpu["mean"], e["value"]["n"]])
        for key in engine_norms:
            ex = s[f"exact_{key}"]
            rows.append([nc, f"exact {key} (gqjax, batch)", ex["min"], ex["max"],
                         engine_timing[key]["per_grasp_cpu_s"], ex["n"]])
    print(table(rows, ["nc", "method", "Q min", "Q max", "CPU s/grasp", "n"]))
    if engine_norms:
        k = engine_norms[0]
        print(table([[nc, s[f"exact_{k}_force_closure"], s[f"exact_{k}_below_product"],
                      s[f"paper_above_exact_{k}"], s[f"paper_below_exact_{k}"],
                      s[f"exact_{k}_in_qhull_bracket"], s[f"exact_{k}_converged"], s["grasps"]]
                     for nc, s in summary.items()],
                    ["nc", f"exact {k} > 0", "exact <= W_prod", "paper > exact",
                     "paper < exact", "in Qhull bracket", "engine converged", "n"]))
    print(f"wrote {path} and {png} ({payload['total_wall_s']:.0f} s: "
          + ", ".join(f"{a} {b:.0f} s" for a, b in payload["phase_wall_s"].items()) + ")")


if __name__ == "__main__":
    main()
