"""Fixtures: free ports, the project's binaries, processes that are always cleaned up."""
import os
import signal
import subprocess
import sys
import time

import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
SCRIPTS = os.path.join(ROOT, "scripts")
sys.path.insert(0, SCRIPTS)
os.environ["MAVLINK20"] = "1"

from mavcommon import free_udp_port  # noqa: E402,F401  (re-exported for the tests)


def bin_path(name):
    d = os.environ.get("PLANAR_BIN_DIR", os.path.join(ROOT, "target", "debug"))
    p = os.path.join(d, name)
    if not os.path.exists(p):
        subprocess.run(["cargo", "build", "--workspace", "--bins"], cwd=ROOT, check=True)
    return p


class Procs:
    def __init__(self, tmp):
        self.procs = []
        self.tmp = tmp

    def start(self, args, name):
        log = open(os.path.join(self.tmp, f"{name}.log"), "w")
        p = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True)
        self.procs.append((p, name, log))
        return p

    def daemon(self, gcs_port, plant_port, tlog=None):
        args = [bin_path("planar-offboard"), "run", "--gcs", f"udpin:127.0.0.1:{gcs_port}", "--api", "off", "--plant", f"udpout:127.0.0.1:{plant_port}"]
        if tlog:
            args += ["--tlog", tlog]
        return self.start(args, "daemon")

    def sim(self, plant_port, *extra):
        return self.start([bin_path("planar-sim"), "--link", f"udpin:127.0.0.1:{plant_port}", *extra], "sim")

    def harness(self, plant_port, *extra):
        return self.start([sys.executable, os.path.join(SCRIPTS, "harness_plant.py"), "--link", f"udpin:127.0.0.1:{plant_port}", *extra], "harness")

    def stop(self, p, sig=signal.SIGINT, timeout=5.0):
        if p.poll() is None:
            p.send_signal(sig)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        return p.returncode

    def close(self):
        for p, _, log in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
            log.close()


@pytest.fixture
def procs(tmp_path):
    ps = Procs(str(tmp_path))
    yield ps
    ps.close()


@pytest.fixture
def ports():
    return free_udp_port(), free_udp_port()


def gcs(port):
    import mavcommon
    m = mavcommon.connect(f"udpout:127.0.0.1:{port}")
    mavcommon.wait_vehicle(m, timeout=10)
    return m


def wait_position(m, timeout=5.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
        if msg is not None:
            return msg
    return None
