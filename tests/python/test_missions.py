"""Missions from pymavlink: flown square with MISSION_ITEM_REACHED in order,
upload/download through a lossy relay, an aborted upload keeps the old plan."""
import math
import random
import socket
import subprocess
import sys
import threading
import time

from pymavlink import mavutil

import mavcommon
from conftest import SCRIPTS, free_udp_port, gcs, wait_position

A = mavutil.mavlink

SQUARE = [  # (command, x north m, altitude m, p1 hold s, p2 acceptance m)
    (A.MAV_CMD_NAV_TAKEOFF, 0, 5, 0, 0),
    (A.MAV_CMD_NAV_WAYPOINT, 0, 5, 0, 0.05),
    (A.MAV_CMD_NAV_WAYPOINT, 10, 5, 0, 0.05),
    (A.MAV_CMD_NAV_WAYPOINT, 10, 15, 0, 0.05),
    (A.MAV_CMD_NAV_WAYPOINT, 0, 15, 0, 0.05),
    (A.MAV_CMD_NAV_LAND, 0, 0, 0, 0),
]


def upload(m, items, timeout=20.0):
    """Upload with MISSION_ITEM_INT, answering every request (a client with its own retries)."""
    m.mav.mission_count_send(m.target_system, m.target_component, len(items), 0)
    deadline = time.time() + timeout
    last = time.time()
    while time.time() < deadline:
        msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=0.3)
        if msg is None:
            if time.time() - last > 1.5:  # the vehicle went idle: start again
                m.mav.mission_count_send(m.target_system, m.target_component, len(items), 0)
                last = time.time()
            continue
        last = time.time()
        if msg.get_type() == "MISSION_ACK":
            if msg.type == A.MAV_MISSION_ACCEPTED:
                return msg.type
            if msg.type != A.MAV_MISSION_OPERATION_CANCELLED:
                return msg.type
            m.mav.mission_count_send(m.target_system, m.target_component, len(items), 0)
            continue
        cmd, x, alt, p1, p2 = items[msg.seq]
        m.mav.mission_item_int_send(m.target_system, m.target_component, msg.seq, A.MAV_FRAME_LOCAL_NED, cmd, 0, 1,
                                    p1, p2, 0, 0, int(x * 1e4), 0, -alt, 0)
    raise AssertionError("upload did not complete")


def download(m, timeout=20.0):
    deadline = time.time() + timeout
    count = None
    got = {}
    while time.time() < deadline:
        if count is None:
            m.mav.mission_request_list_send(m.target_system, m.target_component, 0)
            msg = m.recv_match(type="MISSION_COUNT", blocking=True, timeout=0.3)
            if msg is not None:
                count = msg.count
            continue
        missing = [s for s in range(count) if s not in got]
        if not missing:
            m.mav.mission_ack_send(m.target_system, m.target_component, A.MAV_MISSION_ACCEPTED, 0)
            return [got[s] for s in range(count)]
        m.mav.mission_request_int_send(m.target_system, m.target_component, missing[0], 0)
        msg = m.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=0.3)
        if msg is not None:
            got[msg.seq] = msg
    raise AssertionError("download did not complete")


def start_flying_rig(procs, ports):
    """Daemon and a lockstep plant paced at 2x real time, positions at 50 Hz
    (so that the position heard with MISSION_ITEM_REACHED is fresh)."""
    gcs_port, plant_port = ports
    procs.daemon(gcs_port, plant_port)
    procs.sim(plant_port, "--speed", "2")
    m = gcs(gcs_port)
    assert wait_position(m, 10) is not None
    assert mavcommon.command(m, A.MAV_CMD_SET_MESSAGE_INTERVAL, A.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000) == A.MAV_RESULT_ACCEPTED
    return m


def test_square_is_flown_with_items_reached_in_order(procs, ports):
    m = start_flying_rig(procs, ports)
    assert upload(m, SQUARE) == A.MAV_MISSION_ACCEPTED
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    assert mavcommon.command(m, A.MAV_CMD_MISSION_START, 0, 0) == A.MAV_RESULT_ACCEPTED
    reached, pos = [], None
    deadline = time.time() + 120
    while time.time() < deadline:
        msg = m.recv_match(type=["MISSION_ITEM_REACHED", "LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        t = msg.get_type()
        if t == "LOCAL_POSITION_NED":
            pos = (msg.x, -msg.z)
        elif t == "MISSION_ITEM_REACHED":
            reached.append((msg.seq, pos))
        elif t == "HEARTBEAT" and msg.get_srcComponent() == 1 and reached and not (msg.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED):
            break
    assert [r[0] for r in reached] == [0, 1, 2, 3, 4], reached
    for (seq, p), (_, x, alt, _, acc) in zip(reached, SQUARE):
        # the position heard last (50 Hz, vehicle slower than 0.3 m/s): within the radius + 1 cm
        assert p is not None and math.hypot(p[0] - x, p[1] - alt) < max(acc, 0.1) + 0.01, (seq, p)


class LossyRelay:
    """UDP relay GCS <-> daemon dropping a fraction of datagrams each way."""

    def __init__(self, daemon_port, loss, seed=1):
        self.daemon = ("127.0.0.1", daemon_port)
        self.port = free_udp_port()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", self.port))
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up.bind(("127.0.0.1", 0))
        self.client = None
        self.loss = loss
        self.rng = random.Random(seed)
        self.stop = False
        self.dropped = [0, 0]
        for target in (self._down, self._upward):
            threading.Thread(target=target, daemon=True).start()

    def _down(self):
        self.sock.settimeout(0.2)
        while not self.stop:
            try:
                data, addr = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            self.client = addr
            if self.rng.random() < self.loss:
                self.dropped[0] += 1
                continue
            self.up.sendto(data, self.daemon)

    def _upward(self):
        self.up.settimeout(0.2)
        while not self.stop:
            try:
                data, _ = self.up.recvfrom(65536)
            except socket.timeout:
                continue
            if self.client is None or self.rng.random() < self.loss:
                self.dropped[1] += 1
                continue
            self.sock.sendto(data, self.client)


def test_upload_and_download_under_30_percent_loss(procs, ports):
    gcs_port, plant_port = ports
    procs.daemon(gcs_port, plant_port)
    relay = LossyRelay(gcs_port, 0.3)
    try:
        m = mavcommon.connect(f"udpout:127.0.0.1:{relay.port}")
        mavcommon.wait_vehicle(m, timeout=20)
        items = SQUARE * 3
        assert upload(m, items, timeout=60) == A.MAV_MISSION_ACCEPTED
        back = download(m, timeout=60)
        assert [(b.command, b.x, round(-b.z, 3)) for b in back] == [(c, int(x * 1e4), alt) for c, x, alt, _, _ in items]
        assert relay.dropped[0] > 5 and relay.dropped[1] > 5, relay.dropped
    finally:
        relay.stop = True


def test_aborted_upload_keeps_the_old_mission_flyable(procs, ports):
    gcs_port, plant_port = ports
    procs.daemon(gcs_port, plant_port)
    procs.sim(plant_port)
    m = gcs(gcs_port)
    assert wait_position(m, 10) is not None
    assert upload(m, SQUARE) == A.MAV_MISSION_ACCEPTED
    # start a second upload and walk away after one item
    m.mav.mission_count_send(m.target_system, m.target_component, 4, 0)
    req = m.recv_match(type="MISSION_REQUEST_INT", blocking=True, timeout=3)
    m.mav.mission_item_int_send(m.target_system, m.target_component, req.seq, A.MAV_FRAME_LOCAL_NED, A.MAV_CMD_NAV_WAYPOINT,
                                0, 1, 0, 0, 0, 0, 999 * 10000, 0, -50, 0)
    ack = m.recv_match(type="MISSION_ACK", blocking=True, timeout=5)
    assert ack is not None and ack.type == A.MAV_MISSION_OPERATION_CANCELLED
    back = download(m)
    assert len(back) == len(SQUARE) and back[2].x == 100000
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    assert mavcommon.command(m, A.MAV_CMD_MISSION_START, 0, 0) == A.MAV_RESULT_ACCEPTED
    seen = set()
    deadline = time.time() + 60
    while time.time() < deadline and 2 not in seen:
        msg = m.recv_match(type="MISSION_ITEM_REACHED", blocking=True, timeout=0.5)
        if msg is not None:
            seen.add(msg.seq)
    assert 2 in seen, seen


def test_global_frame_mission_relative_to_home(procs, ports):
    m = start_flying_rig(procs, ports)
    assert mavcommon.command(m, A.MAV_CMD_GET_HOME_POSITION) == A.MAV_RESULT_ACCEPTED
    home = m.recv_match(type="HOME_POSITION", blocking=True, timeout=3)
    assert home is not None
    lat0, lon0 = home.latitude * 1e-7, home.longitude * 1e-7

    def north(n):
        return int(round((lat0 + math.degrees(n / 6371000.0)) * 1e7)), int(round(lon0 * 1e7))

    items = [(A.MAV_CMD_NAV_TAKEOFF, north(0), 5.0), (A.MAV_CMD_NAV_WAYPOINT, north(8), 5.0),
             (A.MAV_CMD_NAV_WAYPOINT, north(8), 12.0), (A.MAV_CMD_NAV_LAND, north(0), 0.0)]
    m.mav.mission_count_send(m.target_system, m.target_component, len(items), 0)
    while True:
        msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=3)
        assert msg is not None
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == A.MAV_MISSION_ACCEPTED
            break
        cmd, (lat, lon), alt = items[msg.seq]
        m.mav.mission_item_int_send(m.target_system, m.target_component, msg.seq, A.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd,
                                    0, 1, 0, 0.05 if cmd == A.MAV_CMD_NAV_WAYPOINT else 0, 0, 0, lat, lon, alt, 0)
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    assert mavcommon.command(m, A.MAV_CMD_DO_SET_MODE, 1, 4, 4) == A.MAV_RESULT_ACCEPTED
    reached, pos = [], None
    deadline = time.time() + 90
    while time.time() < deadline:
        msg = m.recv_match(type=["MISSION_ITEM_REACHED", "LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        if msg.get_type() == "LOCAL_POSITION_NED":
            pos = (msg.x, -msg.z)
        elif msg.get_type() == "MISSION_ITEM_REACHED":
            reached.append((msg.seq, pos))
        elif msg.get_srcComponent() == 1 and reached and not (msg.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED):
            break
    assert [r[0] for r in reached] == [0, 1, 2], reached
    assert math.hypot(reached[1][1][0] - 8.0, reached[1][1][1] - 5.0) < 0.06, reached
    assert math.hypot(reached[2][1][0] - 8.0, reached[2][1][1] - 12.0) < 0.06, reached


def test_parameters_from_pymavlink(procs, ports):
    gcs_port, plant_port = ports
    procs.daemon(gcs_port, plant_port)
    m = gcs(gcs_port)
    m.mav.param_request_list_send(m.target_system, m.target_component)
    names = {}
    deadline = time.time() + 5
    total = None
    while time.time() < deadline and (total is None or len(names) < total):
        p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if p is not None:
            names[p.param_id] = p.param_value
            total = p.param_count
    assert total and len(names) == total and "CLF_K1" in names and "COM_OF_LOSS_T" in names
    m.mav.param_set_send(m.target_system, m.target_component, b"CLF_K2", 150.0, A.MAV_PARAM_TYPE_REAL32)
    p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
    assert p.param_id == "CLF_K2" and p.param_value == 150.0
    m.mav.param_set_send(m.target_system, m.target_component, b"CLF_K2", -5.0, A.MAV_PARAM_TYPE_REAL32)
    p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
    assert p.param_id == "CLF_K2" and p.param_value == 150.0, "refused: the value in force comes back"
    m.mav.param_request_read_send(m.target_system, m.target_component, b"CLF_K2", -1)
    p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
    assert p.param_value == 150.0
