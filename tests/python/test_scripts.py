"""The daemon with the pymavlink harness plant, driven by scripts/goto.py."""
import subprocess
import sys

import pytest

from conftest import SCRIPTS


@pytest.mark.parametrize("state", ["odometry", "legacy"])
def test_goto_with_harness_plant(procs, ports, state):
    gcs_port, plant_port = ports
    procs.daemon(gcs_port, plant_port)
    procs.harness(plant_port, *(["--legacy-state"] if state == "legacy" else []))
    r = subprocess.run([sys.executable, f"{SCRIPTS}/goto.py", "10,5", "--connect", f"udpout:127.0.0.1:{gcs_port}",
                        "--tolerance", "0.05", "--timeout", "40"], capture_output=True, text=True, timeout=90)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "reached (10.00, 5.00)" in r.stdout


def test_goto_fails_clearly_without_a_vehicle(ports):
    gcs_port, _ = ports
    r = subprocess.run([sys.executable, f"{SCRIPTS}/goto.py", "1,1", "--connect", f"udpout:127.0.0.1:{gcs_port}"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    assert "no vehicle heartbeat" in r.stderr


SQUARE = ("QGC WPL 110\n"
          "0\t1\t1\t16\t0\t0\t0\t0\t0\t0\t-5\t1\n"
          "1\t0\t1\t16\t0\t0\t0\t0\t10\t0\t-5\t1\n"
          "2\t0\t1\t16\t0\t0\t0\t0\t10\t0\t-15\t1\n"
          "3\t0\t1\t16\t0\t0\t0\t0\t0\t0\t-15\t1\n")


@pytest.mark.parametrize("legacy", [False, True])
def test_upload_mission_round_trip(procs, ports, tmp_path, legacy):
    gcs_port, plant_port = ports
    procs.daemon(gcs_port, plant_port)
    wp = tmp_path / "square.waypoints"
    wp.write_text(SQUARE)
    args = [sys.executable, f"{SCRIPTS}/upload_mission.py", str(wp), "--connect", f"udpout:127.0.0.1:{gcs_port}"]
    r = subprocess.run(args + (["--legacy"] if legacy else []), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "uploaded and verified 4 items" in r.stdout


def test_upload_mission_reports_bad_files(tmp_path):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("QGC WPL 110\n0\t1\t1\t16\t0\n")
    r = subprocess.run([sys.executable, f"{SCRIPTS}/upload_mission.py", str(bad)], capture_output=True, text=True, timeout=30)
    assert r.returncode != 0 and "line 2" in r.stderr
