#!/usr/bin/env bash
# Monte Carlo through Dask (issue 25): N flights (default 10^6) through
# scripts/montecarlo_dask.py on a LocalCluster of each worker count given
# (default 1, then 2), from a release build, into a fresh directory each
# time (no resume). Prints per run the wall time (cluster start, shards and
# merge), flights per second and per second per core, and the failure rate
# with its 95 % Clopper-Pearson interval (of all flights, and of the
# flights some vehicle could have saved).
#
#   scripts/bench_montecarlo_dask.sh [N] [SEED] [WORKERS...]
#   SHARDS=K overrides the shard count (default: N/10000, at least 4 per worker)
#
# 10^6 flights take about 20 minutes on 2 cores and twice that on 1: run it
# on a machine nobody else is building on.
set -euo pipefail
n="${1:-1000000}"
seed="${2:-1}"
if [ $# -gt 2 ]; then workers=("${@:3}"); else workers=(1 2); fi
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
cargo build --release --quiet --bin planar-offboard
[ -x .venv/bin/python ] && .venv/bin/python -c "import dask, distributed" 2>/dev/null || scripts/setup-python.sh >/dev/null
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
for w in "${workers[@]}"; do
    shards="${SHARDS:-$(( n / 10000 > 4 * w ? n / 10000 : 4 * w ))}"
    (( shards > n )) && shards="$n"
    dir="$out/w$w"
    t0=$(date +%s.%N)
    PLANAR_BIN_DIR="$root/target/release" .venv/bin/python scripts/montecarlo_dask.py \
        --n "$n" --seed "$seed" --shards "$shards" --workers "$w" --out "$dir" > "$out/log-w$w" 2>&1 ||
        { cat "$out/log-w$w"; exit 1; }
    t1=$(date +%s.%N)
    python3 - "$dir/merged/summary.json" "$w" "$shards" "$t0" "$t1" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
w, shards, wall = int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[5]) - float(sys.argv[4])
m, ci = s["summary"], s["summary"]["ci95"]
n = m["n"]
ok, poss = ci["success"], ci["success_possible"]
print(f"workers {w}: {n} flights in {shards} shards, wall {wall:.1f} s: {n / wall:.0f} flights/s, {n / wall / w:.0f} flights/s per core")
print(f"  failures {n - ok['k']} of {n} = {1 - ok['rate']:.3e}, 95 % [{1 - ok['upper']:.3e}, {1 - ok['lower']:.3e}]")
print(f"  avoidable failures {poss['n'] - poss['k']} of {poss['n']} possible = {1 - poss['rate']:.3e}, 95 % [{1 - poss['upper']:.3e}, {1 - poss['lower']:.3e}]")
PY
done
