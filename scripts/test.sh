#!/usr/bin/env bash
# The project's test command (README, .ci/run): every Rust test of the
# workspace, then the Python tests (pytest, in .venv, made when missing),
# then one summary line over all of them.
set -euo pipefail
cd "$(dirname "$0")/.."
log=$(mktemp)
trap 'rm -f "$log"' EXIT
status=0
# Compile first: a build error stops here. The build also makes both
# binaries in target/debug (the integration tests of each crate run its
# binary), so the Python tests need no second build with other features.
phase() { printf 'phase: %s done at %d s\n' "$1" "$SECONDS"; }
cargo test --workspace --all-targets --locked --no-run
phase "build"
cargo test --workspace --all-targets --locked 2>&1 | tee "$log" || status=$?
phase "cargo test"
[ -x .venv/bin/python ] && .venv/bin/python -c "import pymavlink, pytest, matplotlib, mavsdk, xdist, MAVProxy, serial, mujoco, dask, distributed, pyarrow, pyulog" 2>/dev/null || scripts/setup-python.sh
phase "python set-up"
# Two workers (the tests mostly wait on lockstep flights); a file's tests
# stay on one worker.
PLANAR_BIN_DIR="$PWD/target/debug" .venv/bin/python -m pytest -q -n 2 --dist loadfile tests/python 2>&1 | tee -a "$log" || status=$?
phase "pytest"
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i+1) ~ /^passed/) p += $i; if ($(i+1) ~ /^failed/) f += $i } }
     /^[0-9]+ (passed|failed)/ || / passed in / || / failed in / { for (i = 1; i <= NF; i++) { if ($(i+1) ~ /^passed/) p += $i; if ($(i+1) ~ /^failed/) f += $i } }
     END { printf "tests: %d passed, %d failed\n", p, f }' "$log"
exit "$status"
