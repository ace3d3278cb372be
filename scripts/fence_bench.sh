#!/usr/bin/env bash
# The geofence's randomized closed-loop flights at full size (issue 10):
#   scripts/fence_bench.sh [N]     (default 10,000; CI runs 200 in the test suite)
# Each flight: the vehicle (guidance, cascade, barriers) on the emulator plant,
# lockstep, with wind up to 1 N and state noise; random fences of each kind,
# random starts inside, random targets and streams outside (tests/geofence.rs).
# Prints the summary: flights that left the fence by more than 1 cm, the worst
# excursion, flights the fence drove to an actuator limit, and the time taken.
set -euo pipefail
cd "$(dirname "$0")/.."
n="${1:-10000}"
cargo test --release --locked -q --test geofence --no-run 2>/dev/null || cargo test --release --locked --test geofence --no-run
start=$(date +%s.%N)
PLANAR_FENCE_FLIGHTS="$n" cargo test --release --locked -q --test geofence randomized_flights_never_leave_the_fence -- --nocapture 2>&1 \
  | grep -E "fence flights|test result|panicked|left the fence"
end=$(date +%s.%N)
printf "wall time: %.1f s for %s flights\n" "$(echo "$end - $start" | bc)" "$n"
