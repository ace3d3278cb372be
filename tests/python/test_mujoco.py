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

try:
    import mujoco  # noqa: F401
except ImportError as e:  # not installed, or its shared library does not load
    pytest.skip(f"MuJoCo tests need the mujoco package (pip install -r scripts/requirements.txt): {e}",
                allow_module_level=True)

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


def test_linear_drag():
    q = mb.Quad(drag=0.5)
    q.reset(0.0, 5.0, 0.0, vx=1.0, vy=0.0)
    q.set_outputs([U_HOVER, U_HOVER])
    x = run(q, 2.0)
    assert abs(x[3] - math.exp(-0.5 * 2.0 / 1.0)) < 1e-6, "v = v0 exp(-C t / m)"
    assert abs(x[1] - 5.0) < 1e-9 and abs(x[0] - (1 - math.exp(-1.0)) / 0.5) < 1e-6, x


def test_selftest_flag():
    r = subprocess.run([sys.executable, BRIDGE, "--selftest"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "FAIL" not in r.stdout


# --- the bridge's PX4 simulator API, against a scripted autopilot -------------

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
    assert 60 <= n <= 115 and 0.6e6 <= last - first <= 1.15e6, (n, last - first)
    ap.close()


# --- the daemon flying on MuJoCo (PX4's simulator API over TCP) ---------------

from pymavlink import mavutil as _mavutil  # noqa: E402

import mavcommon  # noqa: E402
from conftest import bin_path, free_udp_port, gcs  # noqa: E402
from mavcommon import free_tcp_port  # noqa: E402

STEP = [  # takeoff to 3 m, hover 2 s, a 2 m step north held 3 s, land
    "QGC WPL 110",
    "0\t1\t1\t22\t0\t0\t0\t0\t0\t0\t-3\t1",
    "1\t0\t1\t16\t2\t0.05\t0\t0\t0\t0\t-3\t1",
    "2\t0\t1\t16\t3\t0.05\t0\t0\t2\t0\t-3\t1",
    "3\t0\t1\t21\t0\t0\t0\t0\t2\t0\t0\t1",
]
CIRCLE = os.path.join(ROOT, "examples", "circle.waypoints")


def read_csv(path):
    import csv
    with open(path) as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def arm_when_allowed(m, within=30.0, every=0.2):
    """Arm, again every `every` s while it is refused (flown from the
    navigation filter, the daemon refuses until the filter has converged:
    COMMAND_ACK DENIED and a "Preflight Fail: ..." STATUSTEXT), for up to
    `within` s of wall time, as tests/daemon.rs's arm_when_allowed. Returns
    the number of refusals and the STATUSTEXTs heard."""
    refused, texts, next_hb = 0, [], 0.0
    deadline = time.time() + within
    while True:
        assert time.time() < deadline, f"arming refused for {within:.0f} s ({refused} times): {texts[-5:]}"
        if time.time() >= next_hb:
            m.mav.heartbeat_send(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_hb = time.time() + 1.0
        sent = time.time()
        m.mav.command_long_send(m.target_system, m.target_component, A.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                1, 0, 0, 0, 0, 0, 0)
        result = None
        while result is None and time.time() < sent + every:
            msg = m.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=every)
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                texts.append(msg.text)
            elif msg.command == A.MAV_CMD_COMPONENT_ARM_DISARM:
                result = msg.result
        if result == A.MAV_RESULT_ACCEPTED:
            return refused, texts
        refused += result is not None
        time.sleep(max(0.0, sent + every - time.time()))


def fly_mission(procs, tmp_path, plant, mission, name, daemon_extra=(), timeout=50.0, arm_within=None):
    """Start the plant (`plant(port)` -> argv) and the daemon with `mission`
    loaded, arm, AUTO.MISSION; the items reached, whether it disarmed, the
    plant's CSV rows and the wall time. The plant is stopped (its CSV
    flushed) before returning. With `arm_within` (s) arming is retried
    until it is allowed (arm_when_allowed), then AUTO.MISSION is set."""
    port, gcs_port = free_tcp_port(), free_udp_port()
    csv_path = str(tmp_path / f"{name}.csv")
    p = procs.start(plant(port) + ["--log-csv", csv_path], name)
    d = procs.start([bin_path("planar-offboard"), "run", "--plant", f"tcp:127.0.0.1:{port}", "--gcs",
                     f"udpin:127.0.0.1:{gcs_port}", "--api", "off", "--mission", mission, *daemon_extra],
                    f"daemon-{name}")
    t0 = time.time()
    m = gcs(gcs_port)
    deadline = time.time() + 10
    while m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5) is None:
        assert time.time() < deadline, "no position from the daemon"
    # arm and AUTO.MISSION in one burst: both land on the same plant step,
    # so that the takeoff starts with the first thrust in every run
    acks, texts = {}, []
    if arm_within is not None:
        _, texts = arm_when_allowed(m, arm_within)
        acks[A.MAV_CMD_COMPONENT_ARM_DISARM] = A.MAV_RESULT_ACCEPTED
    for _ in range(3):
        for cmd, params in ((A.MAV_CMD_COMPONENT_ARM_DISARM, (1,)), (A.MAV_CMD_DO_SET_MODE, (1, 4, 4))):
            if cmd not in acks:
                p7 = list(params) + [0.0] * (7 - len(params))
                m.mav.command_long_send(m.target_system, m.target_component, cmd, 0, *p7)
        deadline = time.time() + 2.0
        while len(acks) < 2 and time.time() < deadline:
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
            if ack is not None and ack.command not in acks:
                acks[ack.command] = ack.result
        if len(acks) == 2:
            break
    ok = A.MAV_RESULT_ACCEPTED
    assert acks == {A.MAV_CMD_COMPONENT_ARM_DISARM: ok, A.MAV_CMD_DO_SET_MODE: ok}, acks
    reached, disarmed = [], False
    deadline, next_hb = time.time() + timeout, 0.0
    while time.time() < deadline:
        if time.time() >= next_hb:
            m.mav.heartbeat_send(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_hb = time.time() + 1.0
        msg = m.recv_match(type=["MISSION_ITEM_REACHED", "HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ITEM_REACHED":
            reached.append(msg.seq)
        elif msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
        elif msg.get_srcComponent() == 1 and reached and not (msg.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED):
            disarmed = True
            break
    wall = time.time() - t0
    procs.stop(d)
    assert procs.stop(p) == 0, f"{name} did not exit cleanly"
    return reached, disarmed, read_csv(csv_path), wall, texts


def mujoco_plant(*extra):
    return lambda port: [sys.executable, BRIDGE, "--port", str(port), *extra]


def planar_sim_plant(*extra):
    return lambda port: [bin_path("planar-sim"), "--px4-api", "--lockstep", "--speed", "0", "--link",
                         f"tcpin:127.0.0.1:{port}", *extra]


def first(rows, pred):
    return next(i for i, r in enumerate(rows) if pred(r))


def compare(a, b, start_a, start_b, rows=None):
    """Max |difference| of x, y, theta between two CSVs aligned at rows
    start_a / start_b, over the rows (offsets) where `rows(ra, rb)` holds."""
    worst = {"x": 0.0, "y": 0.0, "theta": 0.0}
    for k in range(min(len(a) - start_a, len(b) - start_b)):
        ra, rb = a[start_a + k], b[start_b + k]
        if rows is not None and not rows(ra, rb):
            continue
        for c in worst:
            worst[c] = max(worst[c], abs(ra[c] - rb[c]))
    return worst


def circle_error(rows, centre=(0.0, 15.0), radius=10.0, above=5.5):
    """Max and RMS of the true distance from the circle of
    examples/circle.waypoints (centre (0, 15), radius 10 m), over the rows
    above `above` m: the circle's part of the flight (the takeoff ends and
    the landing starts at its bottom, 5 m). The waypoints' chords sag
    10 (1 - cos 7.5 deg) = 8.6 cm inside it."""
    d = [abs(math.hypot(r["x"] - centre[0], r["y"] - centre[1]) - radius) for r in rows if r["y"] > above]
    return max(d), math.sqrt(sum(e * e for e in d) / len(d)), len(d)


# what each case flies: the bridge's extra flags, the daemon's, whether
# arming waits for the filter, and the bounds: the landing's |x| and |y|
# from (0, 0) and the largest true distance from the circle (m)
SOURCES = {
    "odometry": ((), (), False, (0.05, 1e-3), 0.01),
    # without ODOMETRY: flown from HIL_STATE_QUATERNION (`--nav truth`; by
    # default the daemon would fly its navigation filter on the sensors)
    "ground-truth": (("--no-odometry",), ("--nav", "truth"), False, (0.05, 1e-3), 0.01),
    # from MuJoCo's accelerometer and gyro, GNSS and baro through PX4
    # gazebo-classic's sensor models: the daemon's default (`--nav auto`)
    # flies its navigation filter, and refuses to arm until it has
    # converged. Measured (21 runs): 37-110 mm off the circle at most, RMS
    # 17-52 mm, landed within 78 mm of x = 0 (the GNSS's error); with the
    # fixes 0.4 s late instead of 0.12 s (a filter fusing them at the wrong
    # time) 4.6 m off the circle
    "sensors": (("--no-odometry", "--sensor-noise", "1"), (), True, (0.15, 0.01), 0.25),
}


@pytest.mark.parametrize("source", list(SOURCES))
def test_circle_mission_on_mujoco(procs, tmp_path, source):
    extra, nav, wait_filter, (land_x, land_y), bound = SOURCES[source]
    reached, disarmed, rows, wall, texts = fly_mission(procs, tmp_path, mujoco_plant(*extra), CIRCLE, "mujoco", nav,
                                                       arm_within=30.0 if wait_filter else None)
    assert reached == list(range(26)), (reached, texts)
    assert disarmed, texts
    last = rows[-1]
    top = max(r["y"] for r in rows)
    worst, rms, n = circle_error(rows)
    # landed where the circle closes (0, 0), at rest on the ground
    assert abs(last["x"]) < land_x and abs(last["y"]) < land_y and last["landed"] == 1.0, last
    assert 24.5 < top < 25.5, top
    log = open(os.path.join(procs.tmp, "mujoco.log")).read()
    assert "past the model" not in log, log
    print(f"circle on MuJoCo ({source}): {len(reached)} items, landed at x = {last['x'] * 1000:.1f} mm, "
          f"top {top:.3f} m, off the circle max {worst * 1000:.1f} mm, RMS {rms * 1000:.1f} mm ({n} rows), "
          f"{wall:.1f} s wall, {rows[-1]['t']:.1f} s plant")
    assert n > 1000 and worst < bound and rms < bound / 2, (worst, rms, n)


def segments(rows):
    """Row indices where the step mission's parts start, found in the
    track: the takeoff (the first thrust: armed in AUTO.MISSION at once),
    the position step (first torque), the landing (first descent after the
    step)."""
    arm = first(rows, lambda r: r["F"] > 0.0)
    step = first(rows, lambda r: abs(r["M"]) > 1e-3)
    land = step + first(rows[step:], lambda r: r["vy"] < -0.05)
    return [arm, step, land, len(rows)]


def compare_segments(a, b):
    """Max |difference| of x, y, theta per part of the flight, over the rows
    where both are off the ground, each part aligned at its start in both
    tracks: a start found by a threshold or decided by a reach condition
    may fall a plant step apart, so the alignment within +-2 steps of it
    that agrees best is taken (the shift is returned)."""
    sa, sb = segments(a), segments(b)
    out = []
    for k in range(3):
        best = None
        for shift in range(-2, 3):
            ib = sb[k] + shift
            n = min(sa[k + 1] - sa[k], sb[k + 1] - ib)
            w = compare(a[:sa[k] + n], b[:ib + n], sa[k], ib, lambda ra, rb: ra["y"] > 0.05 and rb["y"] > 0.05)
            w["shift"] = shift
            if best is None or max(w["x"], w["y"]) < max(best["x"], best["y"]):
                best = w
        out.append(best)
    return out, sa, sb


def fly_both(procs, tmp_path, lag=None):
    mission = tmp_path / "step.waypoints"
    mission.write_text("\n".join(STEP) + "\n")
    mj_extra, ps_extra, daemon_extra = (), (), ()
    if lag:
        cfg = tmp_path / "lag.toml"
        cfg.write_text(f"[controller]\nmotor_tau = {lag}\n")
        daemon_extra = ("--config", str(cfg))
        # planar-sim holds each rotor at its mean over ceil(dt / tau) pieces of a step
        mj_extra = ("--motor-tau", str(lag), "--lag-pieces", str(min(4, max(1, math.ceil(0.01 / lag)))))
        ps_extra = ("--motor-tau", str(lag))
    r1, d1, mj, w1, t1 = fly_mission(procs, tmp_path, mujoco_plant(*mj_extra), str(mission), "mujoco", daemon_extra)
    r2, d2, ps, w2, t2 = fly_mission(procs, tmp_path, planar_sim_plant(*ps_extra), str(mission), "planar-sim",
                                     daemon_extra)
    assert r1 == r2 == [0, 1, 2] and d1 and d2, (r1, r2, t1, t2)
    for rows in (mj, ps):
        assert abs(rows[-1]["x"] - 2.0) < 0.01 and abs(rows[-1]["y"]) < 1e-3, rows[-1]
    return mj, ps, w1, w2


def test_same_flight_on_mujoco_and_planar_sim_without_lag(procs, tmp_path):
    mj, ps, w1, w2 = fly_both(procs, tmp_path)
    parts, sa, sb = compare_segments(mj, ps)
    # hover: the last second before the step, on MuJoCo
    hover = mj[sa[1] - 100:sa[1]]
    drift = max(abs(r["y"] - 3.0) for r in hover), max(abs(r["x"]) for r in hover)
    names = ("takeoff+hover", "step", "landing")
    print("no lag: " + "; ".join(f"{n}: max |dx| {p['x'] * 1000:.4f} mm, |dy| {p['y'] * 1000:.4f} mm, "
                                 f"|dtheta| {p['theta']:.1e} (shift {p['shift']})" for n, p in zip(names, parts))
          + f"; hover on MuJoCo |y - 3| <= {drift[0] * 1000:.4f} mm, |x| <= {drift[1] * 1000:.4f} mm"
          + f"; parts start {[r - sa[0] for r in sa[1:3]]} vs {[r - sb[0] for r in sb[1:3]]} steps after the takeoff"
          + f"; wall {w1:.1f} s (MuJoCo), {w2:.1f} s (planar-sim)")
    for p in parts:
        assert p["x"] < 2e-3 and p["y"] < 2e-3 and p["theta"] < 1e-3, parts
    assert drift[0] < 0.01 and drift[1] < 1e-3, drift


def test_same_flight_on_mujoco_and_planar_sim_with_motor_lag(procs, tmp_path):
    mj, ps, w1, w2 = fly_both(procs, tmp_path, lag=0.03)
    parts, sa, sb = compare_segments(mj, ps)
    names = ("takeoff+hover", "step", "landing")
    print("motor lag 0.03 s: " + "; ".join(f"{n}: max |dx| {p['x'] * 1000:.4f} mm, |dy| {p['y'] * 1000:.4f} mm, "
                                           f"|dtheta| {p['theta']:.1e} (shift {p['shift']})"
                                           for n, p in zip(names, parts)))
    # the climb: planar-sim lets a lagging rotor lift the vehicle off only at
    # a step's end (its ground zeroes the velocity within the step), MuJoCo's
    # contact within it: millimetres on the way up, then the same hover
    for p in parts:
        assert p["x"] < 3e-3 and p["y"] < 3e-3 and p["theta"] < 1e-2, parts


@pytest.mark.parametrize("rate,jitter", [("250", "0.2"), ("50", "0")], ids=["250Hz-jitter", "50Hz"])
def test_step_mission_on_mujoco_at_other_rates(procs, tmp_path, rate, jitter):
    mission = tmp_path / "step.waypoints"
    mission.write_text("\n".join(STEP) + "\n")
    plant = mujoco_plant("--rate", rate, "--jitter", jitter)
    reached, disarmed, rows, wall, texts = fly_mission(procs, tmp_path, plant, str(mission), "mujoco")
    assert reached == [0, 1, 2] and disarmed, (reached, texts)
    steps = {round((b["t"] - a["t"]) * 1e6) for a, b in zip(rows, rows[1:])}
    nominal = 1e6 / float(rate)
    assert min(steps) >= nominal * (1 - float(jitter)) - 100 and max(steps) <= nominal * (1 + float(jitter)) + 100
    start = first(rows, lambda r: abs(r["M"]) > 1e-3)
    hover = rows[start - int(float(rate)):start]
    drift = max(abs(r["y"] - 3.0) for r in hover)
    assert drift < 0.01, drift
    assert abs(rows[-1]["x"] - 2.0) < 0.01 and abs(rows[-1]["y"]) < 1e-3, rows[-1]
    print(f"{rate} Hz, jitter {jitter}: hover |y - 3| <= {drift * 1000:.3f} mm, landed at x {rows[-1]['x']:.4f} m, "
          f"{len(steps)} distinct step lengths, {wall:.1f} s wall")
