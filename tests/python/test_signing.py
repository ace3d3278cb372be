"""MAVLink 2 signing against pymavlink's own signing (`setup_signing`).

The daemon runs with `--signing FILE`. A signed pymavlink ground station
flies it; unsigned, wrongly signed and replayed frames are sent as raw
datagrams from a socket of their own, so that whatever the daemon answers
them (it must answer nothing) comes back to that socket."""
import os
import socket
import stat
import struct
import time

import pytest
from pymavlink import mavutil

import mavcommon
from conftest import bin_path, wait_position

A = mavutil.mavlink
EPOCH_2015 = 1420070400


def now_ts():
    return int((time.time() - EPOCH_2015) * 100_000)


def write_key(path, key, ts=0):
    with open(path, "wb") as f:
        f.write(key + struct.pack("<Q", ts))
    os.chmod(path, 0o600)


def start(procs, gcs_port, plant_port, key_file):
    return procs.start(
        [bin_path("planar-offboard"), "run", "--gcs", f"udpin:127.0.0.1:{gcs_port}", "--api", "off",
         "--plant", f"udpout:127.0.0.1:{plant_port}", "--signing", str(key_file)],
        "daemon")


def signed_gcs(port, key, link_id=1):
    m = mavcommon.connect(f"udpout:127.0.0.1:{port}")
    m.setup_signing(key, sign_outgoing=True, link_id=link_id)
    mavcommon.wait_vehicle(m, timeout=10)
    return m


class Raw:
    """A bare UDP socket: frames packed by hand (unsigned, or signed with any
    key), and the frames that come back parsed without checking signatures."""

    def __init__(self, port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(0.1)
        self.addr = ("127.0.0.1", port)
        self.parser = A.MAVLink(None)
        self.parser.robust_parsing = True

    def packer(self, key=None, link_id=9, ts=None):
        mav = A.MAVLink(None, srcSystem=255, srcComponent=190)
        if key is not None:
            mav.signing.secret_key = key
            mav.signing.sign_outgoing = True
            mav.signing.link_id = link_id
            mav.signing.timestamp = now_ts() if ts is None else ts
        return mav

    def arm_frame(self, mav, arm=1):
        return A.MAVLink_command_long_message(1, 1, A.MAV_CMD_COMPONENT_ARM_DISARM, 0, arm, 0, 0, 0, 0, 0, 0).pack(mav)

    def send(self, frame, seconds=1.5):
        """Send `frame` three times over `seconds` (as a GCS retries), and
        return the COMMAND_ACKs that came back."""
        acks = []
        end = time.time() + seconds
        next_send = 0.0
        sent = 0
        while time.time() < end:
            if sent < 3 and time.time() >= next_send:
                self.sock.sendto(frame, self.addr)
                sent += 1
                next_send = time.time() + seconds / 3
            try:
                data, _ = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() == "COMMAND_ACK":
                    acks.append(msg)
        return acks


def armed(m, seconds=1.0):
    """The armed flag of the vehicle's HEARTBEATs over `seconds` (any armed one counts)."""
    end = time.time() + seconds
    seen = False
    while time.time() < end:
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)
        if hb is not None and hb.get_srcComponent() == 1:
            seen = seen or bool(hb.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED)
    return seen


def test_signed_flight_and_unsigned_forged_or_replayed_arms_are_ignored(procs, ports, tmp_path):
    gcs_port, plant_port = ports
    key = os.urandom(32)
    key_file = tmp_path / "mavlink-key"
    write_key(key_file, key)
    start(procs, gcs_port, plant_port, key_file)
    procs.sim(plant_port)
    m = signed_gcs(gcs_port, key)
    assert wait_position(m, 10) is not None, "signed telemetry reaches a signed pymavlink"
    # an id the dialect does not have gets its signed UNSUPPORTED, with its own id
    assert mavcommon.command(m, 9999, 0) == A.MAV_RESULT_UNSUPPORTED
    raw = Raw(gcs_port)

    # unsigned ARM: dropped, no ACK of any kind
    assert raw.send(raw.arm_frame(raw.packer())) == []
    # ARM signed with another key: dropped
    assert raw.send(raw.arm_frame(raw.packer(key=os.urandom(32)))) == []
    # MAVLink 1 ARM: dropped (no downgrade)
    v1 = raw.packer()
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    frame = A.MAVLink_command_long_message(1, 1, A.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(v1, force_mavlink1=True)
    assert frame[0] == 0xFE
    assert raw.send(frame) == []
    assert not armed(m), "nothing above armed it"

    # a correctly signed ARM from the raw socket is accepted once ...
    signed_arm = raw.arm_frame(raw.packer(key=key, link_id=9))
    acks = raw.send(signed_arm, seconds=1.0)
    assert acks and acks[0].result == A.MAV_RESULT_ACCEPTED, acks
    assert len(acks) == 1, "the resends of the same frame are replays: one ACK"
    assert armed(m)
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 0) == A.MAV_RESULT_ACCEPTED
    deadline = time.time() + 3
    while armed(m, 0.3) and time.time() < deadline:
        pass
    assert not armed(m)
    # ... and the captured frame replayed later is ignored
    time.sleep(0.5)
    assert raw.send(signed_arm) == []
    assert not armed(m), "a replayed ARM never arms"

    # the signed ground station flies a full offboard flight: up to 3 m, over to x = 2, land, disarm
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    for _ in range(10):
        mavcommon.position_target(m, 0.0, 3.0)
        time.sleep(0.05)
    assert mavcommon.command(m, A.MAV_CMD_DO_SET_MODE, 1, 6) == A.MAV_RESULT_ACCEPTED
    for (x, alt) in [(0.0, 3.0), (2.0, 3.0)]:
        deadline = time.time() + 20
        while True:
            mavcommon.position_target(m, x, alt)
            p = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
            if p is not None and abs(p.x - x) < 0.1 and abs(-p.z - alt) < 0.1:
                break
            assert time.time() < deadline, f"did not reach {x, alt}: {p}"
    assert mavcommon.command(m, A.MAV_CMD_DO_SET_MODE, 1, 4, 6) == A.MAV_RESULT_ACCEPTED  # AUTO.LAND
    deadline = time.time() + 30
    while armed(m, 0.5):
        assert time.time() < deadline, "landed and disarmed"
    p = wait_position(m, 5)
    assert p is not None and abs(p.z) < 0.1


def read_key_file(path, timeout=3.0):
    """The key and timestamp of a key file (written off the control loop: wait for it)."""
    deadline = time.time() + timeout
    while not os.path.exists(path) and time.time() < deadline:
        time.sleep(0.05)
    data = open(path, "rb").read()
    assert len(data) == 40
    return data[:32], struct.unpack("<Q", data[32:])[0]


def statustext(m, needle, timeout=3.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        t = m.recv_match(type="STATUSTEXT", blocking=True, timeout=0.3)
        if t is not None and needle in t.text:
            return t.text
    return None


def test_setup_signing_first_unsigned_then_signed_only_persisted_and_turned_off(procs, ports, tmp_path):
    gcs_port, plant_port = ports
    key_file = tmp_path / "mavlink-key"
    assert not key_file.exists()
    d = start(procs, gcs_port, plant_port, key_file)
    procs.sim(plant_port)
    m = mavcommon.connect(f"udpout:127.0.0.1:{gcs_port}")
    mavcommon.wait_vehicle(m, timeout=10)
    assert wait_position(m, 10) is not None
    # no key yet: everything gets in, and the first SETUP_SIGNING is accepted unsigned
    key = os.urandom(32)
    t0 = now_ts()
    m.mav.setup_signing_send(1, 1, key, t0)
    assert statustext(m, "signing: key set") is not None
    secret, ts = read_key_file(key_file)
    assert secret == key and ts >= t0
    assert stat.S_IMODE(os.stat(key_file).st_mode) == 0o600
    # now unsigned commands get nothing
    with pytest.raises(mavcommon.Failure):
        mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.5)
    # an unsigned key change is refused (the key holder's frames are signed)
    m.mav.setup_signing_send(1, 1, os.urandom(32), now_ts())
    m.setup_signing(key, sign_outgoing=True, link_id=2)
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED, "signed: accepted"
    assert read_key_file(key_file)[0] == key, "the unsigned change did not land"
    # no key change while armed, even signed
    m.mav.setup_signing_send(1, 1, os.urandom(32), now_ts())
    assert statustext(m, "refused while armed") is not None
    assert read_key_file(key_file)[0] == key
    assert mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 0) == A.MAV_RESULT_ACCEPTED
    # the timestamp is saved at shutdown: past the last frame the daemon signed
    # (telemetry goes out at 10 Hz or more, signed with the wall clock)
    t_stop = now_ts()
    assert procs.stop(d) == 0
    secret, ts = read_key_file(key_file)
    assert secret == key and ts >= t_stop - 50_000, (ts, t_stop)
    # a restart keeps the key: unsigned still refused, signed accepted
    start(procs, gcs_port, plant_port, key_file)
    m2 = mavcommon.connect(f"udpout:127.0.0.1:{gcs_port}")
    mavcommon.wait_vehicle(m2, timeout=10)
    with pytest.raises(mavcommon.Failure):
        mavcommon.command(m2, A.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.5)
    m3 = signed_gcs(gcs_port, key, link_id=3)
    assert mavcommon.command(m3, A.MAV_CMD_COMPONENT_ARM_DISARM, 0) == A.MAV_RESULT_ACCEPTED
    # the all-zero key, signed, turns signing off (and the file says so)
    m3.mav.setup_signing_send(1, 1, bytes(32), 0)
    deadline = time.time() + 3
    while read_key_file(key_file) != (bytes(32), 0):
        assert time.time() < deadline, "the file is zeroed"
        time.sleep(0.1)
    assert mavcommon.command(m2, A.MAV_CMD_COMPONENT_ARM_DISARM, 0) == A.MAV_RESULT_ACCEPTED, "unsigned gets in again"


def test_setup_signing_without_a_key_file_is_refused(procs, ports):
    gcs_port, plant_port = ports
    procs.daemon(gcs_port, plant_port)
    m = mavcommon.connect(f"udpout:127.0.0.1:{gcs_port}")
    mavcommon.wait_vehicle(m, timeout=10)
    m.mav.setup_signing_send(1, 1, os.urandom(32), now_ts())
    assert statustext(m, "no key file configured") is not None
    # still unsigned and answering
    assert mavcommon.command(m, A.MAV_CMD_DO_SET_MODE, 1, 4, 3) == A.MAV_RESULT_ACCEPTED


def test_plant_signing_flags_of_both_binaries(procs, tmp_path):
    """`run --plant-signing FILE` with `planar-sim --signing FILE`: the plant's
    states get in and arming is allowed; with another key in the sim they
    are dropped, so the vehicle has no plant and refuses to arm."""
    for sim_key, armable in [(b"\x05" * 32, True), (b"\x06" * 32, False)]:
        gcs_port, plant_port = mavcommon.free_udp_port(), mavcommon.free_udp_port()
        daemon_file, sim_file = tmp_path / "daemon-plant-key", tmp_path / "sim-key"
        write_key(daemon_file, b"\x05" * 32, 1)
        write_key(sim_file, sim_key, 1)
        d = procs.start(
            [bin_path("planar-offboard"), "run", "--gcs", f"udpin:127.0.0.1:{gcs_port}", "--api", "off",
             "--plant", f"udpout:127.0.0.1:{plant_port}", "--plant-signing", str(daemon_file)], "daemon")
        s = procs.sim(plant_port, "--signing", str(sim_file))
        m = mavcommon.connect(f"udpout:127.0.0.1:{gcs_port}")
        mavcommon.wait_vehicle(m, timeout=10)
        if armable:
            # the plant's states are in once the vehicle reports a position
            assert m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=10) is not None
        else:
            # the plant learns the vehicle from its 1 Hz heartbeat: give it three
            time.sleep(3.0)
            assert m.recv_match(type="LOCAL_POSITION_NED", blocking=False) is None
        result = mavcommon.command(m, A.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert (result == A.MAV_RESULT_ACCEPTED) == armable, (sim_key[:1], result)
        procs.stop(s)
        procs.stop(d)
