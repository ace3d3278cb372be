"""The daemon on its defaults, as PX4 SITL (issue 21): clients connect with
theirs and no flags. QGroundControl binds 0.0.0.0:14550 and waits;
MAVSDK's System().connect() listens on 14540; instance i is sysid i+1 on
18570+i / 14580+i sending to 14550 / 14540+i, its plant on 4560+i.

These tests use those fixed ports, so they live in one file (pytest-xdist's
--dist loadfile runs a file on one worker) and no other test binds or
sends to them (every other test names its links)."""
import os
import socket
import subprocess
import sys
import threading
import time
import warnings

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

import mavcommon
from conftest import ROOT, bin_path, free_udp_port

A = mavutil.mavlink


def need_free(port):
    """The fixed port is free, or the test cannot mean anything: fail in
    CI, skip on a developer's machine (QGroundControl open, say)."""
    deadline = time.time() + 10.0  # the previous test's processes may still be going
    while True:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("0.0.0.0", port))
            return
        except OSError:
            if time.time() < deadline:
                time.sleep(0.2)
                continue
            if os.environ.get("CI"):
                raise
            pytest.skip(f"UDP {port} is taken on this machine (QGroundControl or a PX4 SITL running?)")
        finally:
            s.close()


def sim(procs, instance=0, speed="4"):
    return procs.start([bin_path("planar-sim"), "--lockstep", "--speed", speed, "--instance", str(instance)],
                       f"sim{instance}")


def daemon(procs, *args, name="daemon"):
    return procs.start([bin_path("planar-offboard"), "run", *args], name)


class Qgc:
    """A ground station as QGroundControl is one: a socket bound to
    0.0.0.0:14550 that never sends first, keeps each vehicle's address from
    its heartbeats and answers there."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("0.0.0.0", 14550))
        self.sock.settimeout(0.1)
        self.mav = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.vehicles = {}  # sysid -> (address, last HEARTBEAT)
        self.acks = []
        self.first_heartbeat = None
        self.lock = threading.Lock()
        self.stop = False
        self.t0 = time.time()
        self.thread = threading.Thread(target=self.read, daemon=True)
        self.thread.start()

    def read(self):
        parsers = {}
        while not self.stop:
            try:
                data, addr = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            p = parsers.setdefault(addr, mav.MAVLink(None))
            p.robust_parsing = True
            for m in p.parse_buffer(data) or []:
                t = m.get_type()
                with self.lock:
                    if t == "HEARTBEAT" and m.get_srcComponent() == 1:
                        self.vehicles[m.get_srcSystem()] = (addr, m)
                        if self.first_heartbeat is None:
                            self.first_heartbeat = time.time() - self.t0
                    elif t == "COMMAND_ACK":
                        self.acks.append((m.get_srcSystem(), m))

    def command(self, sysid, cmd, *params, timeout=5.0):
        p = list(params) + [0.0] * (7 - len(params))
        addr = self.vehicles[sysid][0]
        deadline = time.time() + timeout
        while time.time() < deadline:
            with self.lock:
                self.acks.clear()
            self.sock.sendto(self.mav.command_long_encode(sysid, 1, cmd, 0, *p).pack(self.mav), addr)
            end = time.time() + 0.5
            while time.time() < end:
                with self.lock:
                    for s, a in self.acks:
                        if s == sysid and a.command == cmd:
                            return a.result
                time.sleep(0.01)
        raise AssertionError(f"no COMMAND_ACK from sysid {sysid}")

    def armed(self, sysid):
        with self.lock:
            hb = self.vehicles[sysid][1]
        return bool(hb.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED)

    def close(self):
        self.stop = True
        self.thread.join()
        self.sock.close()


def wait(pred, timeout, what):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"{what}: not within {timeout} s")


def test_qgc_on_14550_hears_the_vehicle_unasked_and_flies_it(procs):
    need_free(14550)
    # bound before the daemon starts, as QGroundControl is; it sends nothing first
    m = mavutil.mavlink_connection("udpin:0.0.0.0:14550", source_system=255, source_component=190, dialect="common")
    try:
        sim(procs)
        t0 = time.time()
        daemon(procs)
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
        assert hb is not None, "no HEARTBEAT within 2 s of the daemon's start"
        assert (hb.get_srcSystem(), hb.get_srcComponent(), hb.autopilot) == (1, 1, A.MAV_AUTOPILOT_PX4)
        assert time.time() - t0 < 2.0
        # it came from the GCS link's bound port, PX4 SITL's 18570
        assert m.port.getsockname()[1] == 14550 and {a[1] for a in m.clients} == {18570}, m.clients
        m.target_system, m.target_component = 1, 1
        pos = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=5)
        assert pos is not None
        # fly it from that socket: arm, offboard to 3 m and 4 m north, land
        assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
        for _ in range(10):
            mavcommon.position_target(m, 0.0, 3.0)
            time.sleep(0.05)
        assert mavcommon.command(m, A.MAV_CMD_DO_SET_MODE, 1, 6) == A.MAV_RESULT_ACCEPTED  # OFFBOARD
        deadline = time.time() + 30
        p = None
        while time.time() < deadline:
            mavcommon.position_target(m, 4.0, 3.0)
            p = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
            if p is not None and abs(p.x - 4.0) < 0.05 and abs(-p.z - 3.0) < 0.05:
                break
        assert p is not None and abs(p.x - 4.0) < 0.05 and abs(-p.z - 3.0) < 0.05, p
        assert mavcommon.command(m, A.MAV_CMD_NAV_LAND, 0) == A.MAV_RESULT_ACCEPTED
        deadline = time.time() + 40
        while time.time() < deadline:
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
            if hb is not None and not hb.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED:
                break
        assert hb is not None and not hb.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED, "landed and disarmed"
    finally:
        m.close()


def test_mavsdk_connects_with_no_address_takes_off_flies_offboard_and_lands(procs):
    """examples/mavsdk_offboard.py: System().connect(), MAVSDK's default
    udpin://0.0.0.0:14540."""
    need_free(14540)
    sim(procs)
    daemon(procs)
    r = subprocess.run([sys.executable, os.path.join(ROOT, "examples", "mavsdk_offboard.py"),
                        "--grpc-port", str(free_udp_port())], capture_output=True, text=True, timeout=150)
    assert r.returncode == 0, r.stdout + r.stderr
    for said in ("connected", "took off", "landed and disarmed"):
        assert said in r.stdout, r.stdout
    import re
    at = [(float(n), float(u)) for n, u in re.findall(r"offboard: at (-?[\d.]+) m north, (-?[\d.]+) m up", r.stdout)]
    assert len(at) == 2 and abs(at[0][0] - 5.0) < 0.05 and abs(at[1][0]) < 0.05, r.stdout
    assert all(abs(u - 3.0) < 0.05 for _, u in at), r.stdout


def test_pymavlink_on_14540_and_mavproxy_on_14550_see_the_vehicle(procs, tmp_path):
    need_free(14540)
    need_free(14550)
    api = mavutil.mavlink_connection("udpin:0.0.0.0:14540", dialect="common")
    daemon(procs)
    hb = api.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
    assert hb is not None and hb.get_srcSystem() == 1, "the API link sends to 14540 from the start"
    # the onboard set: ODOMETRY and HIGHRES_IMU come on the API link unasked
    sim(procs)
    seen = set()
    deadline = time.time() + 5
    while time.time() < deadline and not {"ODOMETRY", "HIGHRES_IMU", "SYSTEM_TIME"} <= seen:
        msg = api.recv_match(blocking=True, timeout=0.5)
        if msg is not None:
            seen.add(msg.get_type())
    assert {"ODOMETRY", "HIGHRES_IMU", "SYSTEM_TIME"} <= seen, seen
    api.close()
    mavproxy = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
    p = subprocess.Popen([sys.executable, mavproxy, "--master=udpin:0.0.0.0:14550", "--non-interactive"],
                         cwd=str(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True)
    out = []

    def read():
        for line in p.stdout:
            out.append(line)
    t = threading.Thread(target=read, daemon=True)
    t.start()
    try:
        wait(lambda: any("online system 1" in line for line in out), 20, "MAVProxy: online system 1")
    finally:
        p.kill()
        p.wait()
    assert any("Detected vehicle 1:1" in line for line in out), "".join(out)


def test_three_instances_one_qgc_three_mavsdk_systems(procs):
    need_free(14550)
    for port in (14540, 14541, 14542):
        need_free(port)
    qgc = Qgc()
    try:
        for i in range(3):
            sim(procs, i)
            daemon(procs, "--instance", str(i), name=f"daemon{i}")
        wait(lambda: set(qgc.vehicles) >= {1, 2, 3}, 5, "heartbeats of sysids 1, 2, 3 at 14550")
        assert {qgc.vehicles[k][0][1] for k in (1, 2, 3)} == {18570, 18571, 18572}
        wait(lambda: False not in [qgc.vehicles[k][1] is not None for k in (1, 2, 3)], 1, "heartbeats")
        time.sleep(1.0)  # a plant state each, so that arming is allowed
        # each commanded alone: arm 2, then 1; 3 stays disarmed throughout
        assert qgc.command(2, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
        wait(lambda: qgc.armed(2), 3, "vehicle 2 armed")
        time.sleep(1.2)
        assert not qgc.armed(1) and not qgc.armed(3)
        assert qgc.command(1, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
        wait(lambda: qgc.armed(1), 3, "vehicle 1 armed")
        assert qgc.command(2, A.MAV_CMD_COMPONENT_ARM_DISARM, 0) == A.MAV_RESULT_ACCEPTED
        wait(lambda: not qgc.armed(2), 3, "vehicle 2 disarmed")
        time.sleep(1.2)
        assert qgc.armed(1) and not qgc.armed(3)
    finally:
        qgc.close()
    # three MAVSDK Systems on 14540..14542 each connect, each to its own vehicle
    import asyncio
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from mavsdk import System

    async def connect(i):
        drone = System(port=free_udp_port())
        await drone.connect(system_address=f"udpin://0.0.0.0:{14540 + i}")
        async for s in drone.core.connection_state():
            if s.is_connected:
                break
        info = await drone.info.get_identification()
        async for st in drone.telemetry.armed():
            return info, st

    async def all_three():
        return await asyncio.wait_for(asyncio.gather(*(connect(i) for i in range(3))), 60)

    got = asyncio.run(all_three())
    assert [armed for _, armed in got] == [True, False, False], "instance 0 (sysid 1) is the armed one"


def test_a_serial_gcs_link_stays_within_its_budget_and_slows_on_radio_status(procs):
    """57600 baud over a pty pair: PX4's baud/20 = 2880 B/s for the
    streams, with a mission flying; RADIO_STATUS at 10 % txbuf slows them."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    gcs_port, plant = free_udp_port(), free_udp_port()
    procs.start([bin_path("planar-sim"), "--lockstep", "--speed", "1", "--link", f"udpin:127.0.0.1:{plant}"], "sim")
    daemon(procs, "--gcs", f"serial:{path}:57600", "--gcs", f"udpin:127.0.0.1:{gcs_port},mode=onboard",
           "--api", "off", "--plant", f"udpout:127.0.0.1:{plant}",
           "--mission", os.path.join(ROOT, "examples", "circle.waypoints"))
    got = []  # (time, bytes)
    stop = threading.Event()

    def read():
        while not stop.is_set():
            try:
                data = os.read(master, 65536)
            except OSError:
                return
            got.append((time.time(), len(data)))
    t = threading.Thread(target=read, daemon=True)
    t.start()
    try:
        m = mavcommon.connect(f"udpout:127.0.0.1:{gcs_port}")
        mavcommon.wait_vehicle(m)
        wait(lambda: m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5) is not None, 10, "a state")
        assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
        assert mavcommon.command(m, A.MAV_CMD_DO_SET_MODE, 1, 4, 4) == A.MAV_RESULT_ACCEPTED  # AUTO.MISSION

        def rate(a, b):
            return sum(n for (t, n) in got if a <= t < b) / (b - a)
        t0 = time.time() + 2.0
        time.sleep(32.0)
        flown = rate(t0, t0 + 30.0)
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
        assert hb is not None and hb.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED, "still flying the mission (or its landing)"
        # within the budget (the bucket's 0.1 s over 30 s aside), and it was used
        assert flown <= 2880 * (1 + 0.1 / 30) + 20, flown
        assert flown > 0.6 * 2880, flown
        # RADIO_STATUS from the radio (SiK's 51/68), 10 % txbuf, 4 a second
        radio = mav.MAVLink(None, srcSystem=51, srcComponent=68)
        t1 = time.time()
        while time.time() < t1 + 3.0:
            os.write(master, radio.radio_status_encode(200, 200, 10, 40, 40, 0, 0).pack(radio))
            time.sleep(0.25)
        slowed = rate(time.time() - 1.5, time.time())
        assert slowed < 0.5 * flown, (flown, slowed)
        print(f"serial 57600: {flown:.0f} B/s with the mission flying, {slowed:.0f} B/s after RADIO_STATUS 10 %")
    finally:
        stop.set()
        os.close(master)
        os.close(slave)


def test_a_second_daemon_on_taken_ports_says_so_in_one_line(procs):
    need_free(14550)
    first = daemon(procs)
    time.sleep(0.5)
    assert first.poll() is None
    env = {k: v for k, v in os.environ.items() if k != "RUST_LOG"}
    r = subprocess.run([bin_path("planar-offboard"), "run"], capture_output=True, text=True, timeout=10, env=env)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "udp port 18570 is taken" in lines[0] and "--instance N" in lines[0], lines[0]
    # and the next instance starts beside it
    second = daemon(procs, "--instance", "1", name="second")
    time.sleep(1.0)
    assert second.poll() is None and first.poll() is None
