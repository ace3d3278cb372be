#!/usr/bin/env bash
# Monte Carlo throughput (issue 12): `experiment montecarlo` with N flights
# (default 10000) on all cores, from a release build; prints flights, wall
# time, flights per second, threads and the success figures.
#
#   scripts/bench_montecarlo.sh [N] [SEED]
set -euo pipefail
n="${1:-10000}"
seed="${2:-1}"
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
cargo build --release --quiet --bin planar-offboard
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
target/release/planar-offboard experiment montecarlo --n "$n" --seed "$seed" --json --out "$out" |
    python3 -c '
import json, sys
s = json.load(sys.stdin)
n, wall = s["n"], s["wall_time_s"]
threads = s["threads"]
print(f"flights {n}  wall {wall:.2f} s  {n / wall:.0f} flights/s  on {threads} threads")
rate, possible = 100 * s["success_rate"], 100 * s["success_rate_possible"]
ground, unavoidable, later = s["failures_ground"], s["failures_ground_unavoidable"], s["failures_not_settled"]
print(f"success {rate:.2f} % ({possible:.2f} % of the possible); ground {ground} ({unavoidable} unavoidable), not there {later}")
'
