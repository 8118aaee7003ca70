#!/usr/bin/env bash
# First, second and third `gqjax demo` into an empty cache (issue 22), as in
# benchmarks/README.md, "`gqjax demo` with the persistent compilation cache".
#
#   bash benchmarks/bench_demo_cache.sh [SETS] [GQJAX]   # default 2 sets, gqjax on PATH
#
# Each set points XDG_CACHE_HOME at a fresh folder (so the compilation, SDF
# and exported-program caches all start empty) and runs the demo three times
# under /usr/bin/time -v.  One line per run: wall, user and system CPU,
# peak RSS, the planning time the demo reports, and the load average before
# and after (the dev box is shared: read the walls beside the loads).
# The lines also go to benchmarks/results/demo_cache.json (or $OUT/), with
# the machine and versions.
set -euo pipefail
SETS="${1:-2}"
GQJAX="${2:-gqjax}"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/gqjax-demo-bench.XXXXXX")"
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
trap 'rm -rf "$WORK"' EXIT
field() { grep "$1" "$2" | awk '{print $NF}'; }
for s in $(seq 1 "$SETS"); do
  mkdir -p "$WORK/$s/cache"
  for i in 1 2 3; do
    before="$(cut -d' ' -f1-3 /proc/loadavg)"
    XDG_CACHE_HOME="$WORK/$s/cache" /usr/bin/time -v "$GQJAX" demo --out "$WORK/$s/out$i" \
      > "$WORK/$s/log$i" 2> "$WORK/$s/time$i"
    after="$(cut -d' ' -f1-3 /proc/loadavg)"
    plan="$(grep -oE '[0-9.]+ s incl. compilation' "$WORK/$s/log$i" | awk '{print $1}')"
    echo "set $s run $i: wall $(field Elapsed "$WORK/$s/time$i")" \
         "user $(field 'User time' "$WORK/$s/time$i") s sys $(field 'System time' "$WORK/$s/time$i") s" \
         "rss $(( $(field 'Maximum resident' "$WORK/$s/time$i") / 1024 )) MB planning ${plan} s" \
         "load before [$before] after [$after]" | tee -a "$WORK/lines"
  done
done
python3 - "$WORK/lines" "$SETS" "$HERE" <<'PY'
import json, os, re, sys
sys.path.insert(0, sys.argv[3])
import common  # environment(): device, CPU, versions

runs = []
for line in open(sys.argv[1]):
    m = re.match(r"set (\d+) run (\d+): wall (\S+) user (\S+) s sys (\S+) s rss (\d+) MB "
                 r"planning (\S*) s load before \[(.*)\] after \[(.*)\]", line)
    if not m:
        continue
    parts = [float(x) for x in m.group(3).split(":")]
    wall = sum(v * 60 ** i for i, v in enumerate(reversed(parts)))
    runs.append(dict(set=int(m.group(1)), run=int(m.group(2)), wall_s=wall,
                     cpu_s=float(m.group(4)) + float(m.group(5)), rss_mb=int(m.group(6)),
                     planning_s=float(m.group(7)) if m.group(7) else None,
                     load_before=[float(x) for x in m.group(8).split()],
                     load_after=[float(x) for x in m.group(9).split()]))
for r in runs:
    first = next(f for f in runs if f["set"] == r["set"] and f["run"] == 1)
    r["speedup_wall"] = first["wall_s"] / r["wall_s"]
    r["speedup_cpu"] = first["cpu_s"] / r["cpu_s"]
payload = dict(environment=common.environment(), parameters=dict(sets=int(sys.argv[2]),
               command="gqjax demo", cache="fresh XDG_CACHE_HOME per set"), runs=runs)
out = os.environ.get("OUT") or os.path.join(sys.argv[3], "results")
path = os.path.join(out, "demo_cache.json")
with open(path, "w") as f:
    json.dump(payload, f, indent=1)
print("wrote", path)
PY
