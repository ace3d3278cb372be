"""The MuJoCo bridge's sensor model (scripts/mujoco_bridge.py SensorModel, PX4
gazebo-classic's, as sim/src/sensors.rs): its statistics and timing on their
own, and the bridge's HIL_SENSOR/HIL_GPS with --sensor-noise 1 against a
scripted autopilot."""
import math
import os
import statistics
import sys
import time

import pytest

from conftest import SCRIPTS

try:
    import mujoco  # noqa: F401
except ImportError as e:
    pytest.skip(f"the bridge needs the mujoco package: {e}", allow_module_level=True)

import mujoco_bridge as mb  # noqa: E402
from test_mujoco import Autopilot, free_tcp_port, U_HOVER  # noqa: E402

BRIDGE = os.path.join(SCRIPTS, "mujoco_bridge.py")
DT = 0.01


def test_imu_white_noise_matches_the_noise_density():
    m = mb.SensorModel(1.0, 3)
    g, a = [], []
    for _ in range(20000):
        acc, gyro = m.imu((0.0, 0.0, -9.81), (0.0, 0.0, 0.0), DT)
        g.append(gyro[1])
        a.append(acc[2] + 9.81)
    assert abs(statistics.stdev(g) / (0.0008726646 / math.sqrt(DT)) - 1) < 0.03
    assert abs(statistics.stdev(a) / (0.00637 / math.sqrt(DT)) - 1) < 0.03
    # scale 2: twice that
    m = mb.SensorModel(2.0, 3)
    g = [m.imu((0, 0, 0), (0, 0, 0), DT)[1][0] for _ in range(20000)]
    assert abs(statistics.stdev(g) / (2 * 0.0008726646 / math.sqrt(DT)) - 1) < 0.03


def test_gps_is_sent_at_5_hz_measured_0_11_s_before_and_the_baro_every_third_step():
    m = mb.SensorModel(1.0, 1)
    sent, baro = [], []
    for k in range(300):
        t = k * 10000
        f = m.gps(t, (k * 0.01, 0.0, 5.0), (1.0, 0.0, 0.0), DT)
        if f is not None:
            sent.append((t, f[0]))
        if m.baro(t, 493.0, 954.0, 9.81) is not None:
            baro.append(k)
    assert len(sent) == 15 and sent[0] == (0, 0)
    assert all(now % 200000 == 0 and now - meas == 110000 for now, meas in sent[1:]), sent
    assert baro[:3] == [3, 6, 9]
    # the velocity noise: 0.2 sqrt(dt) per axis
    v = [m.gps(k * 10000, (0, 0, 0), (0, 0, 0), DT) for k in range(300, 20300)]
    vn = [f[2][0] for f in v if f is not None][1:]  # the first was measured moving at 1 m/s
    assert len(vn) == 999
    assert abs(statistics.stdev(vn) / (0.2 * math.sqrt(DT)) - 1) < 0.09
    assert m.eph_epv(DT) == (1.0, 1.0)


class Recorder(Autopilot):
    """The scripted autopilot, keeping the HIL_GPS it reads past."""

    def __init__(self, port):
        super().__init__(port)
        self.gps = []

    def recv(self, type_, timeout=5.0):
        deadline = time.time() + timeout
        while time.time() < deadline:
            while self.pending:
                m = self.pending.pop(0)
                if m.get_type() == "HIL_GPS":
                    self.gps.append(m)
                if m.get_type() == type_:
                    return m
            data = self.sock.recv(65536)
            if not data:
                return None
            self.pending += self.parser.parse_buffer(data) or []
        return None


def test_the_bridge_with_sensor_noise_sends_the_model(procs):
    port = free_tcp_port()
    procs.start([sys.executable, BRIDGE, "--port", str(port), "--no-freerun", "--sensor-noise", "1", "--y0", "2"],
                "bridge")
    ap = Recorder(port)
    gyros, baro, mags = [], 0, 0
    s = ap.recv("HIL_SENSOR")
    t = s.time_usec
    for k in range(200):
        ap.step([U_HOVER, U_HOVER], t)
        s = ap.recv("HIL_SENSOR")
        assert s.time_usec == t + 10000
        t = s.time_usec
        gyros.append(s.ygyro)
        baro += bool(s.fields_updated & mb.BARO)
        assert s.fields_updated & 0x3F == 0x3F
        mags += bool(s.fields_updated & mb.MAG)
    fixes = ap.gps
    ap.close()
    sd = statistics.stdev(gyros)
    assert 0.5 < sd / (0.0008726646 / math.sqrt(DT)) < 1.5, sd
    assert 60 <= baro <= 70, baro  # every third step of 200
    assert 95 <= mags <= 105, mags  # every other step
    # t = 0 to 1.8 s (the fix of 2.0 s comes after the last HIL_SENSOR read)
    assert len(fixes) == 10 and all(f.eph == 100 and f.epv == 100 and f.fix_type == 3 for f in fixes), fixes
    # stamped with the time they were measured: 0.11 s before a multiple of 0.2 s
    assert all((f.time_usec + 110000) % 200000 == 0 for f in fixes[1:]), [f.time_usec for f in fixes]
