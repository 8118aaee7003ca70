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
set -euo pipefail
SETS="${1:-2}"
GQJAX="${2:-gqjax}"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/gqjax-demo-bench.XXXXXX")"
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
         "load before [$before] after [$after]"
  done
done
