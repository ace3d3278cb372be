#!/usr/bin/env bash
# MAVProxy's `signing setup PASSPHRASE` against the daemon (not in CI: needs
# MAVProxy, e.g. `python3 -m venv /tmp/mpx && /tmp/mpx/bin/pip install MAVProxy`).
#
#   scripts/mavproxy_signing.sh [PATH/TO/mavproxy.py] [PASSPHRASE]
#
# Starts planar-sim and `planar-offboard run --signing KEYFILE` (no key yet),
# lets MAVProxy set the key (SHA-256 of the passphrase) and arm and disarm
# over its signed link, then checks: the key file holds SHA-256(passphrase)
# with mode 0600, the vehicle armed and disarmed on MAVProxy's commands, and
# an unsigned ARM from pymavlink afterwards gets no answer.
set -euo pipefail
cd "$(dirname "$0")/.."
MAVPROXY=${1:-$(command -v mavproxy.py || true)}
PASS=${2:-hunter2}  # one word: MAVProxy takes the first
[ -n "$MAVPROXY" ] && [ -x "$MAVPROXY" ] || { echo "error: mavproxy.py not found (give its path)" >&2; exit 2; }
BIN=${PLANAR_BIN_DIR:-target/release}
[ -x "$BIN/planar-offboard" ] || cargo build --release --bins
PY=${PYTHON:-.venv/bin/python}
[ -x "$PY" ] || scripts/setup-python.sh
T=$(mktemp -d)
GCS=$("$PY" -c 'import sys; sys.path.insert(0, "scripts"); import mavcommon; print(mavcommon.free_udp_port())')
PLANT=$("$PY" -c 'import sys; sys.path.insert(0, "scripts"); import mavcommon; print(mavcommon.free_udp_port())')
"$BIN/planar-sim" --link "udpin:127.0.0.1:$PLANT" --speed 1 >"$T/sim.log" 2>&1 &
SIM=$!
"$BIN/planar-offboard" run --gcs "udpin:127.0.0.1:$GCS" --api off --plant "udpout:127.0.0.1:$PLANT" --signing "$T/key" >"$T/daemon.log" 2>&1 &
DAEMON=$!
trap 'kill $SIM $DAEMON 2>/dev/null; wait 2>/dev/null; rm -rf "$T"' EXIT
sleep 1
echo "MAVProxy: signing setup, arm throttle, disarm"
(sleep 6; echo "signing setup $PASS"; sleep 3; echo "arm throttle"; sleep 4; echo "disarm"; sleep 3; echo "exit") |
  timeout 60 "$MAVPROXY" --master="udpout:127.0.0.1:$GCS" --state-basedir="$T" --logfile="$T/mavproxy.tlog" >"$T/mavproxy.log" 2>&1 || true
fail() { echo "FAIL: $*" >&2; echo "--- daemon log" >&2; cat "$T/daemon.log" >&2; exit 1; }
want=$(printf '%s' "$PASS" | sha256sum | cut -c1-64)
got=$(head -c 32 "$T/key" | od -An -tx1 | tr -d ' \n')
[ "$got" = "$want" ] || fail "key file is not SHA-256 of the passphrase"
[ "$(stat -c %a "$T/key")" = 600 ] || fail "key file mode $(stat -c %a "$T/key")"
grep -q "signing key set by SETUP_SIGNING" "$T/daemon.log" || fail "no SETUP_SIGNING applied"
grep -q "vehicle: Armed" "$T/daemon.log" || fail "MAVProxy's signed arm did not arm"
grep -q "vehicle: Disarmed" "$T/daemon.log" || fail "MAVProxy's signed disarm did not disarm"
"$PY" - "$GCS" <<'EOF' || fail "an unsigned ARM was answered"
import sys
sys.path.insert(0, "scripts")
import mavcommon
m = mavcommon.connect(f"udpout:127.0.0.1:{sys.argv[1]}")
mavcommon.wait_vehicle(m)
try:
    r = mavcommon.command(m, mavcommon.mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=2)
    print(f"unsigned ARM answered: {r}")
    sys.exit(1)
except mavcommon.Failure:
    print("unsigned ARM: no answer (dropped)")
EOF
echo "PASS: MAVProxy set the key (SHA-256 of the passphrase, file mode 600), armed and disarmed signed; unsigned ignored"
