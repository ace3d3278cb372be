"""The geofence end to end, through unmodified clients: pymavlink's mission
protocol with mission_type FENCE (upload, download, PX4's refusals as this
daemon has them, MISSION_CLEAR_ALL), a flight in OFFBOARD at a target
outside the fence (stopped inside it, FENCE_STATUS, STATUSTEXT, GF_ACTION 2
= AUTO.LOITER), and MAVSDK-Python's geofence plugin (upload, clear).

The scenarios are those of src/vehicle/geofence_tests.rs: an inclusion
rectangle north -20 m ... +10 m, east +-5 m around home; the vehicle's plane
is the north axis through home (MIS_PLANE_HDG 0), so the fence leaves it
x in [-20, 10] m."""
import asyncio
import contextlib
import csv
import math
import threading
import time
import warnings

from pymavlink import mavutil

import mavcommon
import mission_upload
from conftest import bin_path, free_udp_port, gcs

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # the 'mavsdk' name's rename notice
    from mavsdk import System
    from mavsdk.geofence import Circle, FenceType, GeofenceData, GeofenceError, Point, Polygon

A = mavutil.mavlink
FENCE = A.MAV_MISSION_TYPE_FENCE
MISSION = A.MAV_MISSION_TYPE_MISSION
INCLUSION = A.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION  # 5001
CIRCLE_INCLUSION = A.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION  # 5003
EARTH_RADIUS = 6371000.0
PX4_MAIN_AUTO, PX4_SUB_LOITER, PX4_MAIN_OFFBOARD = 4, 3, 6
FENCE_NORTH = 10.0  # the rectangle's north edge, m from home


def px4_mode(custom_mode):
    """(main, sub) of a PX4 HEARTBEAT custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


class Gcs:
    """A pymavlink ground station that keeps, on the side, what it hears while
    waiting for something else: every STATUSTEXT, FENCE_STATUS, vehicle
    HEARTBEAT and LOCAL_POSITION_NED. It sends its own 1 Hz HEARTBEAT (the
    vehicle's data-link failsafe counts on one)."""

    def __init__(self, port):
        self.m = gcs(port)
        self.texts, self.fence_status, self.modes, self.positions = [], [], [], []
        self.next_heartbeat = 0.0

    def heartbeat(self):
        if time.time() >= self.next_heartbeat:
            self.m.mav.heartbeat_send(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.next_heartbeat = time.time() + 1.0

    def note(self, msg):
        t = msg.get_type()
        if t == "STATUSTEXT":
            self.texts.append(msg.text)
        elif t == "FENCE_STATUS":
            self.fence_status.append(msg)
        elif t == "HEARTBEAT" and msg.get_srcComponent() == 1 and msg.type != A.MAV_TYPE_GCS:
            self.modes.append(px4_mode(msg.custom_mode))
        elif t == "LOCAL_POSITION_NED":
            self.positions.append(msg)

    def recv(self, types, timeout, cond=None):
        """The first message of one of `types` (that `cond` accepts) within
        timeout seconds, or None; everything heard meanwhile is noted."""
        types = [types] if isinstance(types, str) else list(types)
        deadline = time.time() + timeout
        while True:
            left = deadline - time.time()
            if left <= 0:
                return None
            self.heartbeat()
            msg = self.m.recv_match(blocking=True, timeout=min(left, 0.2))
            if msg is None:
                continue
            self.note(msg)
            if msg.get_type() in types and (cond is None or cond(msg)):
                return msg

    def drain(self, seconds):
        """Listen for `seconds`, noting everything."""
        self.recv([], seconds)

    @contextlib.contextmanager
    def listening(self):
        """Keep reading (and noting) from a thread while the caller waits on
        something else, such as a MAVSDK call: a socket left unread for half
        a second fills with the streams and drops what comes next (a
        STATUSTEXT, on a loaded machine). Nothing else may use this ground
        station meanwhile."""
        stop = threading.Event()

        def loop():
            while not stop.is_set():
                self.recv([], 0.1)

        t = threading.Thread(target=loop, daemon=True)
        t.start()
        try:
            yield self
        finally:
            stop.set()
            t.join()

    def command(self, cmd, *params, timeout=5.0):
        """COMMAND_LONG, resent until its COMMAND_ACK; the MAV_RESULT."""
        p = list(params) + [0.0] * (7 - len(params))
        deadline = time.time() + timeout
        confirmation = 0
        while time.time() < deadline:
            self.m.mav.command_long_send(self.m.target_system, self.m.target_component, cmd, confirmation, *p)
            ack = self.recv("COMMAND_ACK", 0.5, cond=lambda a: a.command == cmd)
            if ack is not None:
                return ack.result
            confirmation = min(confirmation + 1, 255)
        raise AssertionError(f"no COMMAND_ACK for command {cmd} within {timeout} s")

    def said(self, *words):
        """A STATUSTEXT heard so far contains all of `words`."""
        return any(all(w in t for w in words) for t in self.texts)

    def home(self):
        """HOME_POSITION: (lat degE7, lon degE7, altitude AMSL m)."""
        assert self.command(A.MAV_CMD_GET_HOME_POSITION) == A.MAV_RESULT_ACCEPTED
        h = self.recv("HOME_POSITION", 5)
        assert h is not None, "no HOME_POSITION"
        return h.latitude, h.longitude, h.altitude * 1e-3

    def param(self, name):
        self.m.mav.param_request_read_send(self.m.target_system, self.m.target_component, name.encode(), -1)
        p = self.recv("PARAM_VALUE", 5, cond=lambda p: p.param_id == name)
        assert p is not None, f"no PARAM_VALUE {name}"
        return mavcommon.param_value(p)

    def position_target(self, x, alt):
        mavcommon.position_target(self.m, x, alt)


# --- fence items --------------------------------------------------------------------------------


def lat_lon(home, north, east):
    """degE7 of a point `north`, `east` metres from home (equirectangular)."""
    lat0, lon0 = home[0] * 1e-7, home[1] * 1e-7
    lat = lat0 + math.degrees(north / EARTH_RADIUS)
    lon = lon0 + math.degrees(east / (EARTH_RADIUS * math.cos(math.radians(lat0))))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def fence_item(home, north, east, command=INCLUSION, param1=4.0, frame=A.MAV_FRAME_GLOBAL_INT):
    lat, lon = lat_lon(home, north, east)
    return dict(command=command, frame=frame, param1=param1, x=lat, y=lon)


def rectangle(home, n0, n1, e=5.0):
    """An inclusion polygon north n0..n1 m, east -e..e m of home: 4 vertices, param1 = 4."""
    return [fence_item(home, n, east) for n, east in ((n0, -e), (n1, -e), (n1, e), (n0, e))]


def send_fence_item(g, seq, it):
    g.m.mav.mission_item_int_send(g.m.target_system, g.m.target_component, seq, it["frame"], it["command"],
                                  0, 1, it["param1"], 0, 0, 0, it["x"], it["y"], 0.0, FENCE)


def upload_fence(g, items, timeout=10.0):
    """MISSION_COUNT (mission_type FENCE), each MISSION_REQUEST_INT answered with
    its MISSION_ITEM_INT, until the MISSION_ACK: (its MAV_MISSION_RESULT, the
    seqs the vehicle asked for in order). Every request and the ACK must be of
    mission_type FENCE, and the requests MISSION_REQUEST_INT (as MAVSDK needs)."""
    g.m.mav.mission_count_send(g.m.target_system, g.m.target_component, len(items), FENCE, 0)
    asked = []
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = g.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], deadline - time.time())
        if msg is None:
            break
        assert msg.mission_type == FENCE, f"{msg.get_type()} of mission_type {msg.mission_type} in a fence upload"
        if msg.get_type() == "MISSION_ACK":
            return msg.type, asked
        # a MISSION_REQUEST (float) only comes as a retry after a request went unanswered
        assert msg.get_type() == "MISSION_REQUEST_INT" or msg.seq in asked, msg
        assert msg.seq < len(items), f"the vehicle asked for item {msg.seq} of {len(items)}"
        if msg.seq not in asked:
            asked.append(msg.seq)
        send_fence_item(g, msg.seq, items[msg.seq])
    raise AssertionError(f"fence upload: no MISSION_ACK within {timeout} s (asked for {asked})")


def download_fence(g, timeout=10.0):
    """MISSION_REQUEST_LIST (FENCE) -> MISSION_COUNT -> MISSION_REQUEST_INT per
    item -> the final MISSION_ACK; the MISSION_ITEM_INTs in order (requests
    resent after 0.5 s without an answer)."""
    deadline = time.time() + timeout
    count = None
    while count is None:
        assert time.time() < deadline, "no MISSION_COUNT for a fence MISSION_REQUEST_LIST"
        g.m.mav.mission_request_list_send(g.m.target_system, g.m.target_component, FENCE)
        c = g.recv(["MISSION_COUNT", "MISSION_ACK"], 0.5)
        if c is not None:
            assert c.get_type() == "MISSION_COUNT", f"download refused: {c}"
            assert c.mission_type == FENCE, c
            count = c.count
    items = []
    while len(items) < count:
        assert time.time() < deadline, f"fence item {len(items)} of {count} not received"
        seq = len(items)
        g.m.mav.mission_request_int_send(g.m.target_system, g.m.target_component, seq, FENCE)
        it = g.recv("MISSION_ITEM_INT", 0.5, cond=lambda i: i.seq == seq)
        if it is not None:
            assert it.mission_type == FENCE, it
            items.append(it)
    g.m.mav.mission_ack_send(g.m.target_system, g.m.target_component, A.MAV_MISSION_ACCEPTED, FENCE, 0)
    return items


def assert_fence_is(g, items):
    """The fence downloaded is `items`: command, frame, lat, lon, param1, in order."""
    back = download_fence(g)
    got = [(b.command, b.frame, b.x, b.y, b.param1) for b in back]
    want = [(i["command"], i["frame"], i["x"], i["y"], i["param1"]) for i in items]
    assert got == want, f"downloaded fence {got}, uploaded {want}"


def clear_fence(g):
    """MISSION_CLEAR_ALL (FENCE): the MISSION_ACK, which must be of type FENCE."""
    g.m.mav.mission_clear_all_send(g.m.target_system, g.m.target_component, FENCE)
    ack = g.recv("MISSION_ACK", 5)
    assert ack is not None, "no MISSION_ACK for MISSION_CLEAR_ALL (FENCE)"
    assert ack.mission_type == FENCE, ack
    return ack.type


# --- the rigs ------------------------------------------------------------------------------------


def start(procs, ports, *sim_args):
    """The daemon and a lockstep planar-sim; a Gcs once positions come."""
    gcs_port, plant_port = ports
    procs.daemon(gcs_port, plant_port)
    sim = procs.sim(plant_port, *sim_args)
    g = Gcs(gcs_port)
    assert g.recv("LOCAL_POSITION_NED", 10) is not None, "no LOCAL_POSITION_NED"
    return g, sim


def read_csv(path):
    """planar-sim's --log-csv rows as (t, x, y) floats."""
    with open(path) as f:
        return [(float(r["t"]), float(r["x"]), float(r["y"])) for r in csv.DictReader(f)]


# --- the tests -----------------------------------------------------------------------------------


def test_offboard_target_outside_the_fence_stops_inside_it_and_holds(procs, ports, tmp_path):
    """A fence uploaded and downloaded back with pymavlink; in flight, an
    OFFBOARD position target 40 m north (30 m outside the fence) is flown to
    the fence and stopped inside it: x never past 10 - 0.15 m (the plant's own
    log, every step, and LOCAL_POSITION_NED), ending above 8.5 m; a
    FENCE_STATUS with the breach (status 1, BOUNDARY), a STATUSTEXT
    "Geofence ...", and GF_ACTION 2 (the default) makes the mode AUTO.LOITER.
    Then, the fence cleared, the same kind of target is flown past 10 m: the
    fence is what stopped the vehicle."""
    log = str(tmp_path / "plant.csv")
    g, sim = start(procs, ports, "--speed", "4", "--log-csv", log)
    # positions at 50 Hz of wall time (12.5 Hz of plant time at speed 4)
    assert g.command(A.MAV_CMD_SET_MESSAGE_INTERVAL, A.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000) == A.MAV_RESULT_ACCEPTED
    home = g.home()

    fence = rectangle(home, -20.0, FENCE_NORTH)
    code, asked = upload_fence(g, fence)
    assert code == A.MAV_MISSION_ACCEPTED, f"MISSION_ACK {code}"
    assert asked == [0, 1, 2, 3]
    g.drain(0.3)
    assert g.said("Geofence"), g.texts
    assert_fence_is(g, fence)
    assert g.param("GF_ACTION") == 2.0, "the default GF_ACTION: hold"

    # arm, take off to 3 m (NAV_TAKEOFF's param7 AMSL, as QGroundControl sends it)
    assert g.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    assert g.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), 0, 0, home[2] + 3.0) == A.MAV_RESULT_ACCEPTED
    up = g.recv("LOCAL_POSITION_NED", 60, cond=lambda p: abs(-p.z - 3.0) < 0.1 and abs(p.vz) < 0.05)
    assert up is not None, f"did not reach 3 m: {g.positions[-1] if g.positions else None}"

    # OFFBOARD at 40 m north, 3 m up: the stream first (PX4's rule), then the mode
    texts_before, status_before = len(g.texts), len(g.fence_status)
    first_flight = len(g.positions)
    for _ in range(10):
        g.position_target(40.0, 3.0)
        g.recv("LOCAL_POSITION_NED", 0.05)
    assert g.command(A.MAV_CMD_DO_SET_MODE, 1, PX4_MAIN_OFFBOARD, 0) == A.MAV_RESULT_ACCEPTED

    def fly(x_target, done, timeout):
        """Stream the target at about 20 Hz until done(position) or the timeout."""
        deadline = time.time() + timeout
        next_target = 0.0
        while time.time() < deadline:
            if time.time() >= next_target:
                g.position_target(x_target, 3.0)
                next_target = time.time() + 0.05
            p = g.recv("LOCAL_POSITION_NED", 0.05)
            if p is not None and done(p):
                return p
        return None

    # settled at the fence: inside the last 1.5 m, at rest, in AUTO.LOITER
    settled = fly(40.0, lambda p: p.x > FENCE_NORTH - 1.5 and abs(p.vx) < 0.02 and g.modes
                  and g.modes[-1] == (PX4_MAIN_AUTO, PX4_SUB_LOITER), 60)
    g.drain(0.5)  # a little longer at rest: it stays
    xs = [p.x for p in g.positions[first_flight:]]
    assert settled is not None, f"never settled near the fence: x {xs[-1] if xs else None}, modes {g.modes[-3:]}"
    assert max(xs) < FENCE_NORTH - 0.15, f"LOCAL_POSITION_NED x reached {max(xs):.3f} m"
    assert xs[-1] > FENCE_NORTH - 1.5, f"stopped short: x {xs[-1]:.3f} m"
    fenced_until = g.positions[-1].time_boot_ms * 1e-3  # plant time: all of it so far flown with the fence

    assert not any(s.breach_status for s in g.fence_status[:status_before]), "a breach before OFFBOARD"
    breach = [s for s in g.fence_status[status_before:] if s.breach_status == 1]
    assert breach, f"no FENCE_STATUS with breach_status 1: {g.fence_status}"
    assert breach[0].breach_count >= 1 and breach[0].breach_type == A.FENCE_BREACH_BOUNDARY, breach[0]
    new_texts = g.texts[texts_before:]
    assert any("Geofence" in t for t in new_texts), new_texts
    # OFFBOARD was accepted; GF_ACTION 2 then took the vehicle to AUTO.LOITER, where it stays
    assert g.modes[-1] == (PX4_MAIN_AUTO, PX4_SUB_LOITER), f"mode after the breach {g.modes[-1]}, not AUTO.LOITER"

    # the control: no fence, and the same kind of target is flown past the old fence
    assert clear_fence(g) == A.MAV_MISSION_ACCEPTED
    assert download_fence(g) == []
    for _ in range(10):
        g.position_target(14.0, 3.0)
        g.recv("LOCAL_POSITION_NED", 0.05)
    assert g.command(A.MAV_CMD_DO_SET_MODE, 1, PX4_MAIN_OFFBOARD, 0) == A.MAV_RESULT_ACCEPTED
    past = fly(14.0, lambda p: p.x > FENCE_NORTH + 0.5, 60)
    assert past is not None, f"without the fence the vehicle did not pass {FENCE_NORTH + 0.5} m: {g.positions[-1].x}"

    # the plant's own log, every step, up to the clear
    assert procs.stop(sim) is not None
    rows = [r for r in read_csv(log) if r[0] <= fenced_until]
    assert len(rows) > 500, f"only {len(rows)} plant steps logged before {fenced_until} s"
    x_max = max(x for _, x, _ in rows)
    assert x_max < FENCE_NORTH - 0.15, f"the plant flew to x = {x_max:.3f} m with the fence"
    assert rows[-1][1] > 8.5, rows[-1]


def test_refused_fences_leave_the_accepted_one_and_clear_keeps_the_mission(procs, ports):
    """PX4's refusals as the daemon answers them, each leaving the accepted
    fence in force (downloaded after every refusal): a polygon of 2 vertices
    -> INVALID_PARAM1; a NAV_WAYPOINT in a fence -> UNSUPPORTED; a fence
    without home -> DENIED with a STATUSTEXT. MISSION_CLEAR_ALL of type FENCE
    -> ACCEPTED (type FENCE) and an empty fence; the mission is untouched."""
    g, _ = start(procs, ports, "--speed", "1")
    home = g.home()
    good = rectangle(home, -20.0, FENCE_NORTH)
    assert upload_fence(g, good)[0] == A.MAV_MISSION_ACCEPTED
    assert_fence_is(g, good)

    # a polygon whose vertex count (param1) is 2, with its 2 vertices
    two = [fence_item(home, -5.0, 0.0, param1=2.0), fence_item(home, 5.0, 0.0, param1=2.0)]
    code, asked = upload_fence(g, two)
    assert code == A.MAV_MISSION_INVALID_PARAM1, f"MISSION_ACK {code}"
    assert asked == [0], "refused at the item itself"
    assert_fence_is(g, good)

    # a mission command (NAV_WAYPOINT, 16) in a fence upload
    bad = [dict(it) for it in good]
    bad[1]["command"] = A.MAV_CMD_NAV_WAYPOINT
    code, asked = upload_fence(g, bad)
    assert code == A.MAV_MISSION_UNSUPPORTED, f"MISSION_ACK {code}"
    assert asked == [0, 1]
    assert_fence_is(g, good)

    # a valid fence that does not contain home (north +5 ... +30 m)
    texts_before = len(g.texts)
    code, asked = upload_fence(g, rectangle(home, 5.0, 30.0))
    assert code == A.MAV_MISSION_DENIED, f"MISSION_ACK {code}"
    assert asked == [0, 1, 2, 3]
    g.drain(0.3)
    assert any("Geofence" in t and "home" in t for t in g.texts[texts_before:]), g.texts[texts_before:]
    assert_fence_is(g, good)

    # a mission (mission_type 0), then the fence cleared: the mission stays
    mission = [mission_upload.item(0, A.MAV_CMD_NAV_WAYPOINT, x=0.0, z=-5.0),
               mission_upload.item(1, A.MAV_CMD_NAV_WAYPOINT, x=5.0, z=-5.0)]
    assert mission_upload.upload(g.m, mission, timeout=5.0) == A.MAV_MISSION_ACCEPTED
    assert clear_fence(g) == A.MAV_MISSION_ACCEPTED
    assert download_fence(g) == []
    result, back = mission_upload.download(g.m, timeout=10.0, resend=0.5)
    assert result == A.MAV_MISSION_ACCEPTED and back is not None
    assert [(b.command, b.x, b.z, b.mission_type) for b in back] == [(16, 0, -5.0, MISSION), (16, 50000, -5.0, MISSION)]


async def first(gen, timeout=10.0):
    async def one():
        async for x in gen:
            return x
    return await asyncio.wait_for(one(), timeout)


def test_mavsdk_upload_and_clear_geofence(procs):
    """MAVSDK-Python's geofence plugin, as against PX4: upload_geofence with a
    polygon and a circle (both inclusion, both around home) succeeds and is
    what a pymavlink download on a second ground-station link of the daemon
    gives, and what MAVSDK's own download_geofence gives back; a fence without
    home raises GeofenceError (ERROR) and leaves the fence in force;
    clear_geofence succeeds and the fence is empty ("Geofence cleared")."""
    mavsdk_port, gcs_port, plant = free_udp_port(), free_udp_port(), free_udp_port()
    procs.start([bin_path("planar-sim"), "--lockstep", "--speed", "1", "--link", f"udpin:127.0.0.1:{plant}"], "sim")
    procs.start([bin_path("planar-offboard"), "run", "--api", f"udpout:127.0.0.1:{mavsdk_port}",
                 "--gcs", f"udpin:127.0.0.1:{gcs_port}", "--plant", f"udpout:127.0.0.1:{plant}"], "daemon")
    g = Gcs(gcs_port)
    assert g.recv("LOCAL_POSITION_NED", 10) is not None
    home = g.home()
    lat0, lon0 = home[0] * 1e-7, home[1] * 1e-7

    def point(north, east):
        lat, lon = lat_lon(home, north, east)
        return Point(lat * 1e-7, lon * 1e-7)

    corners = [(-20.0, -5.0), (10.0, -5.0), (10.0, 5.0), (-20.0, 5.0)]
    polygon = Polygon([point(n, e) for n, e in corners], FenceType.INCLUSION)
    circle = Circle(Point(lat0, lon0), 25.0, FenceType.INCLUSION)

    async def run():
        drone = System(port=free_udp_port())  # mavsdk_server's own gRPC port
        await drone.connect(system_address=f"udpin://0.0.0.0:{mavsdk_port}")

        async def connected():
            async for s in drone.core.connection_state():
                if s.is_connected:
                    return
        await asyncio.wait_for(connected(), 30)
        await first(drone.telemetry.position(), 15)  # the vehicle is talking
        with g.listening():
            await drone.geofence.upload_geofence(GeofenceData([polygon], [circle]))
        uploaded = download_fence(g)
        want = [(INCLUSION, 4.0, *lat_lon(home, n, e)) for n, e in corners]
        want.append((CIRCLE_INCLUSION, 25.0, *lat_lon(home, 0.0, 0.0)))
        assert [(i.command, i.param1, i.x, i.y) for i in uploaded] == want
        g.drain(0.3)
        assert g.said("Geofence: 2 regions"), g.texts
        # and MAVSDK's own download gives it back
        back = await asyncio.wait_for(drone.geofence.download_geofence(), 20)
        assert len(back.polygons) == 1 and len(back.circles) == 1, str(back)
        got = [(p.latitude_deg, p.longitude_deg) for p in back.polygons[0].points]
        sent = [(p.latitude_deg, p.longitude_deg) for p in polygon.points]
        assert all(abs(a - b) < 1e-7 for u, v in zip(got, sent) for a, b in zip(u, v)) and len(got) == 4, (got, sent)
        assert back.polygons[0].fence_type == FenceType.INCLUSION
        c = back.circles[0]
        assert abs(c.point.latitude_deg - lat0) < 1e-7 and abs(c.point.longitude_deg - lon0) < 1e-7
        assert c.radius == 25.0 and c.fence_type == FenceType.INCLUSION

        # refused: a polygon north +5 ... +30 m does not contain home
        away = Polygon([point(5.0 + 25.0 * (n > 0), e) for n, e in corners], FenceType.INCLUSION)
        try:
            await drone.geofence.upload_geofence(GeofenceData([away], []))
            raise AssertionError("a fence without home was accepted")
        except GeofenceError as e:
            # MAV_MISSION_DENIED, as MAVSDK maps it
            assert e._result.result == e._result.Result.ERROR, e
        assert [(i.command, i.param1, i.x, i.y) for i in download_fence(g)] == want, "the fence in force stays"

        with g.listening():
            await drone.geofence.clear_geofence()
        assert download_fence(g) == []
        g.drain(0.3)
        assert g.said("Geofence cleared"), g.texts

    asyncio.run(asyncio.wait_for(run(), 90))
