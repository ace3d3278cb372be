"""Missions from pymavlink: flown square with MISSION_ITEM_REACHED in order,
upload/download through a lossy relay, an aborted upload keeps the old plan."""
import math
import random
import socket
import threading
import time

from pymavlink import mavutil

import mavcommon
import mission_upload
from conftest import free_udp_port, gcs, wait_position

A = mavutil.mavlink

SQUARE = [  # (command, x north m, altitude m, p1 hold s, p2 acceptance m)
    (A.MAV_CMD_NAV_TAKEOFF, 0, 5, 0, 0),
    (A.MAV_CMD_NAV_WAYPOINT, 0, 5, 0, 0.05),
    (A.MAV_CMD_NAV_WAYPOINT, 10, 5, 0, 0.05),
    (A.MAV_CMD_NAV_WAYPOINT, 10, 15, 0, 0.05),
    (A.MAV_CMD_NAV_WAYPOINT, 0, 15, 0, 0.05),
    (A.MAV_CMD_NAV_LAND, 0, 0, 0, 0),
]


def plan(square):
    """SQUARE-style tuples as LOCAL_NED items."""
    return [mission_upload.item(seq, cmd, x=x, z=-alt, param1=p1, param2=p2)
            for seq, (cmd, x, alt, p1, p2) in enumerate(square)]


def upload(m, items, timeout=20.0):
    """Upload with MISSION_ITEM_INT, answering every request (a client with its own
    retries: MISSION_COUNT again when the vehicle goes idle or cancels)."""
    return mission_upload.upload(m, plan(items), timeout=timeout, total=timeout, restart_cancelled=True)


def download(m, timeout=20.0):
    """Download with requests repeated every 0.3 s, within timeout."""
    result, back = mission_upload.download(m, timeout=timeout, resend=0.3)
    assert back is not None, f"download refused: MAV_MISSION_RESULT {result}"
    return back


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


def fly(m, timeout):
    """(seq, last position (x, alt) heard, the speed then) for each
    MISSION_ITEM_REACHED, until the vehicle disarms after one or the timeout."""
    reached, pos, speed = [], None, 0.0
    deadline = time.time() + timeout
    next_heartbeat = 0.0
    while time.time() < deadline:
        if time.time() >= next_heartbeat:
            # a ground station's 1 Hz HEARTBEAT: the vehicle's link keeps it as a peer
            m.mav.heartbeat_send(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_heartbeat = time.time() + 1.0
        msg = m.recv_match(type=["MISSION_ITEM_REACHED", "LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        t = msg.get_type()
        if t == "LOCAL_POSITION_NED":
            pos, speed = (msg.x, -msg.z), math.hypot(msg.vx, msg.vz)
        elif t == "MISSION_ITEM_REACHED":
            reached.append((msg.seq, pos, speed))
        elif t == "HEARTBEAT" and msg.get_srcComponent() == 1 and reached and not (msg.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED):
            break
    return reached


def test_square_is_flown_with_items_reached_in_order(procs, ports):
    m = start_flying_rig(procs, ports)
    assert upload(m, SQUARE) == A.MAV_MISSION_ACCEPTED
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    assert mavcommon.command(m, A.MAV_CMD_MISSION_START, 0, 0) == A.MAV_RESULT_ACCEPTED
    reached = fly(m, 120)
    assert [r[0] for r in reached] == [0, 1, 2, 3, 4], reached
    for (seq, p, _), (_, x, alt, _, acc) in zip(reached, SQUARE):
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
        for way in (0, 1):
            threading.Thread(target=self._pump, args=(way,), daemon=True).start()

    def _pump(self, way):
        """Way 0: GCS -> daemon (and learn the GCS's address); way 1: daemon -> GCS."""
        src, dst = (self.sock, self.up) if way == 0 else (self.up, self.sock)
        src.settimeout(0.2)
        while not self.stop:
            try:
                data, addr = src.recvfrom(65536)
            except socket.timeout:
                continue
            if way == 0:
                self.client = addr
            to = self.daemon if way == 0 else self.client
            if to is None or self.rng.random() < self.loss:
                self.dropped[way] += 1
                continue
            dst.sendto(data, to)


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
    mission_upload.send_item(m, mission_upload.item(req.seq, A.MAV_CMD_NAV_WAYPOINT, x=999, z=-50))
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

    def at(seq, cmd, n, alt):  # n m north of home
        return mission_upload.item(seq, cmd, x=lat0 + math.degrees(n / 6371000.0), y=lon0, z=alt,
                                   frame=A.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                   param2=0.05 if cmd == A.MAV_CMD_NAV_WAYPOINT else 0)

    items = [at(0, A.MAV_CMD_NAV_TAKEOFF, 0, 5.0), at(1, A.MAV_CMD_NAV_WAYPOINT, 8, 5.0),
             at(2, A.MAV_CMD_NAV_WAYPOINT, 8, 12.0), at(3, A.MAV_CMD_NAV_LAND, 0, 0.0)]
    # no retries: every request and the final ack within 3 s
    assert mission_upload.upload(m, items, timeout=3.0, restart_after=None) == A.MAV_MISSION_ACCEPTED
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    assert mavcommon.command(m, A.MAV_CMD_DO_SET_MODE, 1, 4, 4) == A.MAV_RESULT_ACCEPTED
    reached = fly(m, 90)
    assert [r[0] for r in reached] == [0, 1, 2], reached
    # item 1 (no hold time, a waypoint after it) is flown through, as PX4
    # flies it: reached inside its 0.05 m radius while moving, so the last
    # position heard (10 Hz of wall time, the plant at 2x) may be up to
    # 0.2 s of plant time behind
    seq, p1, v1 = reached[1]
    assert math.hypot(p1[0] - 8.0, p1[1] - 5.0) < 0.06 + 0.2 * v1, reached
    assert v1 > 0.1, f"flown through, not stopped at: {reached}"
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
