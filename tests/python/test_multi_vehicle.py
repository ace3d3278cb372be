"""Issue 13, many vehicles: five daemons (--sysid 1..5), each with its own
lockstep planar-sim, all sending to ONE ground-station port as PX4 SITL
instances all send to 14550. One pymavlink udpin connection tells them apart by
sysid, commands vehicle 3 alone and checks that it climbs while the other four
stay disarmed on the ground.

Vehicle 3's commands (target_system 3) go to EVERY vehicle's address, so the
only thing that keeps the other four still is each daemon's target_system
filter; a daemon that ignored it would arm, acknowledge and climb too."""
import time

import pytest
from pymavlink import mavutil

from conftest import bin_path, free_udp_port
from multi_gcs import Fleet, armed, is_vehicle_heartbeat

A = mavutil.mavlink

N = 5
TARGET = 3
ALTITUDE = 2.0
STILL = 0.05  # m: how far a vehicle left alone may drift
SPEED = "1"  # lockstep paced at real time: five pairs share the 2 cores


@pytest.fixture
def fleet():
    f = Fleet()
    yield f
    f.close()


def start_vehicles(procs, gcs_port, sysids):
    """A lockstep planar-sim and a daemon `--sysid K --gcs udpout:GCS_PORT` per K."""
    for k in sysids:
        plant = free_udp_port()
        procs.start([bin_path("planar-sim"), "--lockstep", "--speed", SPEED,
                     "--link", f"udpin:127.0.0.1:{plant}"], f"sim{k}")
        procs.start([bin_path("planar-offboard"), "run", "--sysid", str(k),
                     "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--api", "off",
                     "--plant", f"udpout:127.0.0.1:{plant}"], f"daemon{k}")


class Watch:
    """Every vehicle's arming and altitude as heard, from every message."""

    def __init__(self):
        self.armed_seen = set()
        self.alt = {}  # sysid -> [altitude, ...] since `reset`

    def __call__(self, msg, addr):
        s = msg.get_srcSystem()
        if is_vehicle_heartbeat(msg) and armed(msg):
            self.armed_seen.add(s)
        elif msg.get_type() == "LOCAL_POSITION_NED":
            self.alt.setdefault(s, []).append(-msg.z)

    def reset(self):
        self.alt = {}


def fly_one_of_many(procs, fleet, daemon_sysids, target=TARGET):
    """The scenario with daemons started as `daemon_sysids` (1..N unless a
    check of the test itself wants otherwise)."""
    others = [k for k in range(1, N + 1) if k != target]
    start_vehicles(procs, fleet.port, daemon_sysids)
    hbs = fleet.wait_heartbeats(range(1, N + 1), timeout=20)
    assert not any(armed(hb) for hb in hbs.values())
    addrs = fleet.addresses(range(1, N + 1))
    assert len(set(addrs)) == N, f"one source address per vehicle: {fleet.addr}"

    ground = {k: -p.z for k, p in fleet.wait_positions(range(1, N + 1), timeout=10).items()}
    watch = Watch()
    fleet.on_message.append(watch)

    # Arm vehicle 3, the command sent to all five: exactly one ACK, from 3.
    acks = fleet.command_once(target, A.MAV_CMD_COMPONENT_ARM_DISARM, 1, to=addrs, window=1.0)
    assert acks == [(target, A.MAV_RESULT_ACCEPTED)], f"ARM for sysid {target}, sent to all: acks {acks}"
    # param7 AMSL, as QGroundControl sends it: home's altitude + the height
    amsl = fleet.home(target) + ALTITUDE
    acks = fleet.command_once(target, A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), 0, 0, amsl,
                              to=addrs, window=1.0)
    assert acks == [(target, A.MAV_RESULT_ACCEPTED)], f"TAKEOFF for sysid {target}, sent to all: acks {acks}"

    # Vehicle 3 climbs to the takeoff altitude; watch all five meanwhile.
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        p = fleet.recv("LOCAL_POSITION_NED", timeout=1, cond=lambda m: m.get_srcSystem() == target)
        if p is not None and abs(-p.z - ground[target] - ALTITUDE) < 0.1:
            break
    fleet.drain(2.0)  # and holds there, while the others keep reporting

    alt = watch.alt.get(target, [])
    assert alt, f"no positions from sysid {target}"
    climb = max(alt) - ground[target]
    assert ALTITUDE - 0.15 < climb < ALTITUDE + 0.3, f"sysid {target} climbed {climb:.2f} m, not {ALTITUDE} m"
    assert abs(alt[-1] - ground[target] - ALTITUDE) < 0.15, f"sysid {target} holds at {alt[-1]:.2f} m"
    assert target in watch.armed_seen, f"sysid {target} never reported armed"

    assert watch.armed_seen == {target}, f"armed: sysids {sorted(watch.armed_seen)}, only {target} was commanded"
    for k in others:
        a = watch.alt.get(k, [])
        assert len(a) >= 20, f"sysid {k}: only {len(a)} positions while {target} flew"
        drift = max(abs(x - ground[k]) for x in a)
        assert drift < STILL, f"sysid {k} moved {drift:.3f} m though only {target} was commanded"
    # the others still answer for themselves, disarmed, at the end
    for k in others:
        hb = fleet.recv("HEARTBEAT", timeout=3, cond=lambda m, k=k: is_vehicle_heartbeat(m) and m.get_srcSystem() == k)
        assert hb is not None and not armed(hb), f"sysid {k}: heartbeat {hb}"


def test_five_vehicles_one_gcs_port_commanded_by_sysid(procs, fleet):
    t0 = time.monotonic()
    fly_one_of_many(procs, fleet, range(1, N + 1))
    assert time.monotonic() - t0 < 60
