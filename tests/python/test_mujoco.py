"""MuJoCo as the plant (docs/MUJOCO.md): the model's physics on its own, the
bridge's PX4 simulator API against a scripted autopilot, and the daemon
flying on it (a mission; the same flight on planar-sim, tracks compared)."""
import math
import os
import socket
import subprocess
import sys
import time

import pytest

from conftest import ROOT, SCRIPTS

mujoco = pytest.importorskip("mujoco", reason="the mujoco package is not installed (pip install -r scripts/requirements.txt)")

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402,F401
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

import mujoco_bridge as mb  # noqa: E402

A = mavlink
BRIDGE = os.path.join(SCRIPTS, "mujoco_bridge.py")
U_HOVER = 1.0 * 9.81 / (2 * 20.0)  # 0.24525: both motors at hover, f = 0


# --- the physics on its own --------------------------------------------------

def run(q, seconds, dt=0.01):
    for _ in range(int(round(seconds / dt))):
        q.step(dt)
    return q.state()


def test_model_numbers_are_exact():
    q = mb.Quad()
    assert q.mass == 1.0 and q.inertia == 0.25 and q.g == 9.81
    assert q.px == [0.25, -0.25], "rotor 0 front, rotor 1 back"
    assert q.n_rotors == 2


def test_hover_holds_altitude():
    q = mb.Quad()
    q.reset(0.0, 1.0, 0.0)
    q.set_outputs([U_HOVER, U_HOVER])
    x = run(q, 10.0)
    assert abs(x[1] - 1.0) < 1e-6 and abs(x[0]) < 1e-9 and abs(x[2]) < 1e-9, x
    acc, gyro = q.imu()
    assert abs(acc[2] + 9.81) < 1e-6 and abs(acc[0]) < 1e-9, acc


def test_equal_thrust_above_hover_climbs_at_f_over_m_minus_g():
    q = mb.Quad()
    q.reset(0.0, 1.0, 0.0)
    q.set_thrusts([7.0, 7.0])
    x = run(q, 1.0)
    a = 14.0 / 1.0 - 9.81
    assert abs(x[1] - (1.0 + 0.5 * a)) < 1e-6 and abs(x[4] - a) < 1e-6, x
    assert abs(x[2]) < 1e-12
    acc, _ = q.imu()
    assert abs(acc[2] + 14.0) < 1e-6, "specific force = thrust / m, FRD down negative"


def test_back_rotor_above_front_pitches_nose_down_positive_theta():
    q = mb.Quad()
    q.reset(0.0, 2.0, 0.0)
    q.set_thrusts([4.0, 6.0])  # front 4 N, back 6 N
    f, m = q.command_fm()
    assert f == 10.0 and abs(m - 0.5) < 1e-12, "M = -(0.25 * 4 - 0.25 * 6)"
    q.step(0.01)
    x = q.state()
    assert abs(x[5] / 0.01 - m / 0.25) < 1e-9, "theta'' = M / J"
    acc, gyro = q.imu()
    assert gyro[1] < 0, "FRD pitch rate = -theta'"
    x = run(q, 0.5)
    assert x[2] > 0 and x[3] > 0, "nose down: thrust tilted north, moving north"


def test_resting_on_the_ground_is_altitude_zero_with_one_g_up():
    q = mb.Quad()
    q.reset(0.0, 0.0, 0.0)
    x = run(q, 2.0)
    acc, gyro = q.imu()
    assert abs(x[1]) < 1e-5, f"altitude on the ground {x[1] * 1000:.4f} mm"
    assert abs(acc[2] + 9.81) < 1e-4 and abs(acc[0]) < 1e-6, acc
    assert q.on_ground() and q.landed()
    # dropped from 0.5 m it lands and comes to rest at 0
    q.reset(0.0, 0.5, 0.0)
    x = run(q, 3.0)
    assert abs(x[1]) < 1e-4 and abs(x[4]) < 1e-3 and abs(x[2]) < 1e-3, x


def test_motor_model_and_lag():
    q = mb.Quad(thr_mdl_fac=0.5, motor_tau=0.05)
    q.reset(0.0, 5.0, 0.0)
    q.set_outputs([0.5, float("nan")])
    assert q.cmd == [20.0 * (0.5 * 0.25 + 0.5 * 0.5), 0.0], "rel = f u^2 + (1 - f) u; NaN is 0"
    run(q, 0.05)
    assert abs(q.actual[0] - q.cmd[0] * (1 - math.exp(-1))) < 1e-9
    assert q.set_outputs([2.0, -1.0, 0.3, 0.0]) == 1, "one non-zero output past the rotors"
    assert q.cmd == [20.0, 0.0], "clamped to [0, 1]"
    q.set_outputs([1.0, 1.0], armed=False)
    assert q.cmd == [0.0, 0.0], "not armed: motors off"


def test_selftest_flag():
    r = subprocess.run([sys.executable, BRIDGE, "--selftest"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FAIL" not in r.stdout


# --- the bridge's PX4 simulator API, against a scripted autopilot -------------

def free_tcp_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


class Autopilot:
    """PX4's side of the simulator link, scripted: connects, reads, answers."""

    def __init__(self, port, timeout=10.0):
        deadline = time.time() + timeout
        while True:
            try:
                self.sock = socket.create_connection(("127.0.0.1", port), timeout=1.0)
                break
            except OSError:
                if time.time() > deadline:
                    raise
                time.sleep(0.05)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(2.0)
        self.mav = mavlink.MAVLink(self, srcSystem=1, srcComponent=1)
        self.parser = mavlink.MAVLink(None)
        self.pending = []

    def write(self, buf):
        self.sock.sendall(buf)

    def recv(self, type_, timeout=5.0):
        deadline = time.time() + timeout
        while time.time() < deadline:
            while self.pending:
                m = self.pending.pop(0)
                if m.get_type() == type_:
                    return m
            data = self.sock.recv(65536)
            if not data:
                return None
            self.pending += self.parser.parse_buffer(data) or []
        return None

    def step(self, controls, t_usec, armed=True):
        c = list(controls) + [0.0] * (16 - len(controls))
        self.mav.hil_actuator_controls_send(t_usec, c, 1 | (128 if armed else 0), 1)

    def close(self):
        self.sock.close()


@pytest.fixture
def bridge(procs):
    def start(*extra):
        port = free_tcp_port()
        procs.start([sys.executable, BRIDGE, "--port", str(port), *extra], "bridge")
        return port
    return start


def test_lockstep_messages_at_rest_and_in_hover(bridge):
    port = bridge("--rate", "250", "--no-freerun")
    ap = Autopilot(port)
    s = ap.recv("HIL_SENSOR")
    assert s.time_usec == 0 and s.fields_updated == 0x1BFF
    assert abs(s.zacc + 9.81) < 1e-3 and abs(s.xacc) < 1e-3 and abs(s.ygyro) < 1e-6
    assert abs(s.pressure_alt - 488.0) < 1e-3 and 950 < s.abs_pressure < 960, s
    st = ap.recv("HIL_STATE_QUATERNION")
    assert st.lat == 473977420 and st.lon == 85455940 and st.alt == 488000 and abs(st.zacc + 1000) < 2, st
    assert list(st.attitude_quaternion) == [1.0, 0.0, 0.0, 0.0]
    o = ap.recv("ODOMETRY")
    assert (o.frame_id, o.child_frame_id) == (A.MAV_FRAME_LOCAL_NED, A.MAV_FRAME_BODY_FRD) and o.z == 0.0, o
    gps = ap.recv("HIL_GPS")
    assert gps.fix_type == 3 and gps.satellites_visible == 10 and gps.alt == 488000
    # lockstep: one step per answer, the time advancing by 4 ms each; 0.2 s of
    # full thrust then hover thrust
    t = s.time_usec
    for k in range(1000):
        u = 1.0 if k < 50 else U_HOVER
        ap.step([u, u], t)
        s = ap.recv("HIL_SENSOR")
        assert s.time_usec == t + 4000, (k, s.time_usec, t)
        t = s.time_usec
    st = ap.recv("HIL_STATE_QUATERNION")  # in the order sent: HIL_SENSOR, HIL_STATE_QUATERNION, ODOMETRY
    o = ap.recv("ODOMETRY")
    # 0.2 s at 40 N: v = 30.19 * 0.2, then drifting up at that speed
    v = (40.0 - 9.81) * 0.2
    assert abs(-o.vz - v) < 0.05 and abs(-st.vz / 100 - v) < 0.05, (o.vz, st.vz)
    assert o.z < -10.0 and abs(o.x) < 1e-6
    ap.close()


def test_reconnect_keeps_the_physics_state_and_junk_is_survived(bridge, procs):
    port = bridge("--y0", "3.0", "--no-freerun")
    ap = Autopilot(port)
    s = ap.recv("HIL_SENSOR")
    t = s.time_usec
    for k in range(40):
        if k == 20:
            ap.sock.sendall(b"\xfd\x09garbage\x00\x01\xfe\x05")
        # NaN, out of range, and more motors than the model has
        ap.step([float("nan"), 7.0, 0.5, 0.5, 0.5], t)
        if k == 20:  # the frame after the junk may be eaten by the parser's resync: say it again
            time.sleep(0.05)
            ap.step([float("nan"), 7.0, 0.5, 0.5, 0.5], t)
        s = ap.recv("HIL_SENSOR")
        assert s is not None and s.time_usec > t
        t = s.time_usec
    o = ap.recv("ODOMETRY")
    assert o.q[2] < -0.01, "the back rotor at full thrust, the front off: nose down (FRD pitch < 0)"
    ap.close()
    time.sleep(0.3)
    ap = Autopilot(port)
    s2 = ap.recv("HIL_SENSOR")
    o2 = ap.recv("ODOMETRY")
    assert s2.time_usec == t and o2.z == o.z and o2.q[2] == o.q[2], "frozen while nobody was connected"
    ap.close()
    p = procs.procs[-1][0]
    assert p.poll() is None, "the bridge survived"
    assert procs.stop(p, sig=15) == 0
    log = open(os.path.join(procs.tmp, "bridge.log")).read()
    assert "past the model's 2 rotors" in log and log.count("autopilot connected") == 2, log


def test_jitter_and_realtime(bridge):
    port = bridge("--rate", "50", "--jitter", "0.2")
    ap = Autopilot(port)
    s = ap.recv("HIL_SENSOR")
    t, steps = s.time_usec, []
    for _ in range(50):
        ap.step([0, 0], t)
        s = ap.recv("HIL_SENSOR")
        steps.append(s.time_usec - t)
        t = s.time_usec
    assert all(16000 <= d <= 24000 for d in steps) and len(set(steps)) > 10, steps
    ap.close()
    port = bridge("--realtime", "--rate", "100")
    ap = Autopilot(port)
    t0 = time.time()
    first = ap.recv("HIL_SENSOR").time_usec
    n = 0
    while time.time() - t0 < 1.0:
        last = ap.recv("HIL_SENSOR").time_usec  # nobody answers: the wall clock steps it
        n += 1
    assert 80 <= n <= 110 and 0.8e6 <= last - first <= 1.1e6, (n, last - first)
    ap.close()
