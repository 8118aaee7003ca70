"""Why the engine misses its throughput targets (issue 3): a GPU profile.

For each workload (the same random box grasps as ``bench_engine.py``) this
measures, in one process on one device:

* the public ``gqjax.ferrari_canny`` call (chunking, CAPACITY re-solves);
* the raw compiled program at the default configuration (no re-solve), and
  how many rows it leaves at CAPACITY;
* the distance phase alone;
* the raw program at other lane counts and, for exact cones, a smaller facet
  buffer: if the time barely moves with the lanes, a step is latency/launch
  bound; if it follows lanes x facets, it is bandwidth bound;
* a device trace of one raw call (``jax.profiler``, Perfetto JSON): number of
  kernels and device-to-host copies, the sum of kernel time against wall
  time (device busy fraction), and the kernels taking the most time;
* optionally the public call at larger batches (``--batches``), and the
  public call with other settings (``--public-configs lanes=2048,horizon=256``),
  CAPACITY re-solves included.

Usage:
  python benchmarks/bench_engine_profile.py --quick       # CPU smoke run
  python benchmarks/bench_engine_profile.py               # GPU
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_engine  # noqa: E402
import common  # noqa: E402


def _trace_summary(fn, top: int = 15) -> dict:
    """Device-side summary of one call of ``fn`` from a Perfetto trace."""
    import jax

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        with jax.profiler.trace(d, create_perfetto_trace=True):
            common.block(fn())
        wall = time.perf_counter() - t0
        paths = glob.glob(f"{d}/**/perfetto_trace.json.gz", recursive=True)
        if not paths:
            return {"error": "no perfetto trace written"}
        with gzip.open(paths[0]) as fh:
            data = json.load(fh)
    events = data["traceEvents"] if isinstance(data, dict) else data
    pname = {e["pid"]: e["args"]["name"] for e in events
             if e.get("ph") == "M" and e.get("name") == "process_name"}
    dev_pids = {p for p, n in pname.items() if "/device:" in n}
    dev = [e for e in events if e.get("ph") == "X" and e.get("pid") in dev_pids]
    if not dev:
        return {"wall_s": wall, "note": "no device events (CPU backend or no CUPTI)",
                "processes": sorted(set(pname.values()))}
    by_tid = collections.Counter((e["pid"], e["tid"]) for e in dev)
    names = collections.defaultdict(lambda: [0, 0.0])
    memcpy = collections.Counter()
    for e in dev:
        nm = re.sub(r"[._]\d+$", "", e["name"])   # fold numbered clones
        names[nm][0] += 1
        names[nm][1] += e.get("dur", 0.0)
        low = e["name"].lower()
        if "memcpy" in low or "memset" in low:
            memcpy[e["name"].split()[0]] += 1
    # The busiest stream holds the kernels; the others hold copies/annotations.
    (pid, tid), _ = by_tid.most_common(1)[0]
    ks = sorted((e for e in dev if (e["pid"], e["tid"]) == (pid, tid)), key=lambda e: e["ts"])
    busy = sum(e.get("dur", 0.0) for e in ks) * 1e-6
    span = (ks[-1]["ts"] + ks[-1].get("dur", 0.0) - ks[0]["ts"]) * 1e-6
    durs = np.array([e.get("dur", 0.0) for e in ks])
    top_rows = sorted(names.items(), key=lambda kv: -kv[1][1])[:top]
    return {
        "wall_s": wall,
        "device_span_s": span,
        "kernel_events": len(ks),
        "kernel_busy_s": busy,
        "busy_fraction_of_span": busy / span if span > 0 else None,
        "median_kernel_us": float(np.median(durs)),
        "kernels_under_5us_fraction": float(np.mean(durs < 5.0)),
        "memcpy_memset_events": dict(memcpy),
        "top_kernels": [{"name": n, "count": c, "total_ms": t * 1e-3} for n, (c, t) in top_rows],
        "streams": {pname.get(p, str(p)) + f"/{t}": c for (p, t), c in by_tid.items()},
    }


def _hlo_stats(compiled) -> dict:
    """Instruction counts of an optimised program (kernels it may launch)."""
    try:
        text = compiled.as_text()
    except Exception as exc:  # noqa: BLE001 - backends without text
        return {"error": repr(exc)}
    return {"fusions": len(re.findall(r"= [^\n]*\bfusion\(", text)),
            "while_loops": len(re.findall(r"\bwhile\(", text)),
            "custom_calls": len(re.findall(r"\bcustom-call\(", text)),
            "instructions": text.count("\n  %") + text.count("\n  ROOT")}


def _summary(q) -> dict:
    import gqjax

    st = np.asarray(q.status)
    it = np.asarray(q.iterations)
    return {"iterations_mean": float(it.mean()), "iterations_max": int(it.max()),
            "capacity_rows": int(np.sum((st & int(gqjax.Status.CAPACITY)) != 0)),
            "status_counts": {str(int(s)): int(c) for s, c in zip(*np.unique(st,
                                                                                return_counts=True))}}


def profile_workload(spec, args, rng) -> dict:
    import jax
    import jax.numpy as jnp

    import gqjax
    from gqjax.metrics import gws as metrics

    name, m, cone, norm, mu, tol = spec
    B = args.batch
    pts, nrm = common.box_contacts(rng, B, m, bench_engine.EXTENTS)
    radius = float(np.linalg.norm(np.asarray(bench_engine.EXTENTS) / 2))
    model = gqjax.GraspModel(friction=mu, cone=cone, norm=norm, torque_scale=1.0 / radius)
    P = jnp.asarray(pts, jnp.float32)
    N = jnp.asarray(nrm, jnp.float32)
    b = metrics.prepare_contacts(P, N, model, mask=None, tol=tol, max_iters=None, config=None)
    rc0 = b.resolve(b.config)
    lanes0 = gqjax.defaults.lane_count(B, jax.default_backend())
    res = {"workload": name, "batch": B, "default_lanes": lanes0,
           "buffers": {"facets": rc0.facets, "horizon": rc0.horizon, "visible": rc0.visible,
                       "vertices": rc0.vertices, "max_iters": rc0.max_iters}}
    args.payload["workloads"].append(res)   # written as it fills

    def raw(rc):
        def call():
            # The pure-JAX engine (this profile is of its lanes design).
            return metrics._contacts_batched(*b.flat, None, rc=rc, backend="jax")
        return call

    t = common.time_call(lambda: gqjax.ferrari_canny(P, N, model, tol=tol).value,
                         repeats=args.repeats)
    res["public"] = {"timing": t, "grasps_per_s": B / t["median_s"]}

    variants = [("default", rc0)]
    lanes = args.lanes or [int(lanes0 * f) for f in args.lane_factors]
    for L in lanes:
        L = max(1, min(B, int(L)))
        if L != lanes0:
            variants.append((f"lanes_{L}", rc0._replace(lanes=L)))
    if cone == "exact" and args.small_facets:
        small = gqjax.Config(tol=tol, capacity=args.small_facets,
                             horizon=max(32, args.small_facets // 4))
        variants.append((f"facets_{args.small_facets}", b.resolve(small)))
    res["raw"] = {}
    for label, rc in variants:
        call = raw(rc)
        t = common.time_call(call, repeats=args.repeats)
        row = {"lanes": rc.lanes or lanes0, "facets": rc.facets, "horizon": rc.horizon,
               "timing": t, "grasps_per_s": B / t["median_s"], **_summary(call())}
        if label == "default":
            lowered = metrics._contacts_batched.lower(*b.flat, None, rc=rc, backend="jax")
            row["hlo"] = _hlo_stats(lowered.compile())
            if args.trace:
                row["trace"] = _trace_summary(call)
        res["raw"][label] = row
        print(f"  {name} {label}: {B / t['median_s']:.3e} grasps/s "
              f"(compile {t['compile_s']:.1f} s)", flush=True)
        common.write_result(args.name, args.payload)

    for text in args.public_configs:
        cfg = gqjax.Config(tol=tol, **_parse_config(text))
        t = common.time_call(lambda: gqjax.ferrari_canny(P, N, model, config=cfg).value,
                             repeats=args.repeats)
        rc = b.resolve(cfg)
        res.setdefault("public_configs", {})[text] = {
            "resolved": {"lanes": rc.lanes or lanes0, "facets": rc.facets,
                         "horizon": rc.horizon, "visible": rc.visible},
            "timing": t, "grasps_per_s": B / t["median_s"],
            "raw_capacity_rows": _summary(raw(rc)())["capacity_rows"]}
        print(f"  {name} public {text}: {B / t['median_s']:.3e} grasps/s", flush=True)
        common.write_result(args.name, args.payload)
    dist_fn = bench_engine.distance_phase_fn(model, tol, B, m)
    res["distance_phase"] = common.time_call(lambda: dist_fn(P, N), repeats=args.repeats)
    for B2 in args.batches:
        p2, n2 = common.box_contacts(rng, B2, m, bench_engine.EXTENTS)
        P2, N2 = jnp.asarray(p2, jnp.float32), jnp.asarray(n2, jnp.float32)
        t = common.time_call(lambda: gqjax.ferrari_canny(P2, N2, model, tol=tol).value,
                             repeats=max(1, args.repeats - 1))
        res.setdefault("public_batches", {})[str(B2)] = {"timing": t,
                                                         "grasps_per_s": B2 / t["median_s"]}
        print(f"  {name} public batch {B2}: {B2 / t['median_s']:.3e} grasps/s", flush=True)
    return res


def _parse_config(text: str) -> dict:
    """``"lanes=2048,horizon=256"`` -> Config keyword arguments (ints)."""
    out = {}
    for item in filter(None, text.split(",")):
        key, _, value = item.partition("=")
        out[key.strip()] = int(value)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small CPU run")
    ap.add_argument("--batch", type=int, default=65536)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", nargs="*", default=["l1_m4_k8", "exact_l1_m4"])
    ap.add_argument("--lane-factors", nargs="*", type=float, default=[0.25, 4.0],
                    help="raw-program lane counts as multiples of the default")
    ap.add_argument("--lanes", nargs="*", type=int, default=None,
                    help="raw-program lane counts (overrides --lane-factors)")
    ap.add_argument("--public-configs", nargs="*", default=[],
                    help="also time the public call with these Config settings")
    ap.add_argument("--small-facets", type=int, default=1031,
                    help="facet buffer of the exact-cone variant (0: skip)")
    ap.add_argument("--batches", nargs="*", type=int, default=[],
                    help="also time the public call at these batch sizes")
    ap.add_argument("--no-trace", dest="trace", action="store_false")
    ap.add_argument("--name", default=None)
    args = ap.parse_args(argv)
    if args.quick:
        args.batch, args.repeats = 64, 1
    env = common.environment()
    args.name = args.name or ("engine_profile_quick" if args.quick else
                              "engine_profile_" + env["device"].replace(" ", "_"))
    args.payload = {"benchmark": "engine profile (issue 3)", "environment": env,
                    "params": {"batch": args.batch, "repeats": args.repeats,
                               "lane_factors": args.lane_factors, "lanes": args.lanes,
                               "public_configs": args.public_configs,
                               "small_facets": args.small_facets, "batches": args.batches,
                               "dtype": "float32"},
                    "workloads": []}
    rng = np.random.default_rng(0)
    for spec in bench_engine.WORKLOADS:
        if spec[0] not in args.only:
            continue
        t0 = time.time()
        try:
            res = profile_workload(spec, args, rng)
        except Exception as exc:  # noqa: BLE001 - keep the other workloads
            res = {"workload": spec[0], "error": repr(exc)}
            args.payload["workloads"].append(res)
        res["wall_s"] = time.time() - t0
        common.write_result(args.name, args.payload)
    return args.payload


if __name__ == "__main__":
    main()
