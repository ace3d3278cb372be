"""Shared helpers for the scripts: MAVLink 2, connection, ground-station calls."""
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

# PX4 custom_mode packing: main << 16 | sub << 24
PX4_OFFBOARD = 6 << 16
PX4_LOITER = (4 << 16) | (3 << 24)


class Failure(Exception):
    """A clear, user-facing failure: the scripts print it and exit non-zero."""


def connect(address, sysid=255, compid=190):
    m = mavutil.mavlink_connection(address, source_system=sysid, source_component=compid, dialect="common")
    return m


def wait_vehicle(m, timeout=10.0):
    """Send GCS heartbeats until the vehicle's heartbeat arrives."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.get_srcComponent() == 1 and hb.type != mavutil.mavlink.MAV_TYPE_GCS:
            m.target_system = hb.get_srcSystem()
            m.target_component = hb.get_srcComponent()
            return hb
    raise Failure(f"no vehicle heartbeat within {timeout:.0f} s")


def command(m, cmd, *params, timeout=3.0):
    """COMMAND_LONG with resends (incremented confirmation); returns MAV_RESULT."""
    p = list(params) + [0.0] * (7 - len(params))
    deadline = time.time() + timeout
    confirmation = 0
    while time.time() < deadline:
        m.mav.command_long_send(m.target_system, m.target_component, cmd, confirmation, *p)
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        while ack is not None and ack.command != cmd:
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        if ack is not None:
            return ack.result
        confirmation = min(confirmation + 1, 255)
    raise Failure(f"no COMMAND_ACK for command {cmd} within {timeout:.0f} s")


def position_target(m, x, alt, vx=None, valt=None):
    """SET_POSITION_TARGET_LOCAL_NED: planar x (north) and altitude (up)."""
    mask = 2 | 16 | 128 | 1024 | 2048 | 64 | 256
    if vx is None:
        mask |= 8 | 32
        vx = valt = 0.0
    m.mav.set_position_target_local_ned_send(
        0, m.target_system, m.target_component, mavutil.mavlink.MAV_FRAME_LOCAL_NED, mask,
        x, 0, -alt, vx, 0, -(valt or 0.0), 0, 0, 0, 0, 0)


def free_tcp_port():
    """A TCP port on 127.0.0.1 that nobody listens on right now."""
    import socket
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def free_udp_port():
    """A UDP port on 127.0.0.1 that nobody uses right now."""
    import socket
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def run_main(main):
    """Exit with main()'s status; a Failure or ^C is one `error:` line and 1."""
    try:
        sys.exit(main())
    except Failure as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(1)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        sys.exit(1)


def fail(msg):
    print(f"error: {msg}", file=sys.stderr)
    sys.exit(1)


def param_value(msg):
    """The value of a PARAM_VALUE: the number for REAL32, the integer from the
    four bytes for the integer types (PX4's bytewise encoding, which the daemon
    announces as MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)."""
    import struct
    from pymavlink.dialects.v20 import common as A
    raw = struct.pack("<f", msg.param_value)
    if msg.param_type == A.MAV_PARAM_TYPE_INT32:
        return struct.unpack("<i", raw)[0]
    if msg.param_type == A.MAV_PARAM_TYPE_UINT32:
        return struct.unpack("<I", raw)[0]
    return msg.param_value
