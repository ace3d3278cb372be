"""One ground station for many vehicles on one UDP port.

PX4 SITL instances all send to the ground station's port (14550), each from
its own source port; the ground station tells them apart by sysid and answers
each at the address its datagrams come from. `Fleet` is that ground station:
one pymavlink `udpin` connection whose received datagrams are tagged with their
source address (recorded per sysid in `Fleet.addr`), and whose sends go only to
the addresses asked for (pymavlink's own udpin sends every message to every
client it has heard, so `m.mav.*_send` is not used here).

Used by tests/python/test_multi_vehicle.py and scripts/bench_multi.py.
"""
import errno
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import mavcommon  # noqa: E402
from mavcommon import Failure, free_udp_port, mavutil  # noqa: E402,F401

A = mavutil.mavlink


def armed(hb):
    return bool(hb.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED)


def is_vehicle_heartbeat(msg):
    return (msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1
            and msg.type != A.MAV_TYPE_GCS and msg.autopilot != A.MAV_AUTOPILOT_INVALID)


class Fleet:
    """A ground station (sysid 255) on udpin HOST:PORT (PORT 0: a free one,
    see `.port`) for any number of vehicles.

    Every message received goes through `on_message` callbacks (msg, address)
    before `recv` filters it, so a test can watch all vehicles while it waits
    for one. GCS heartbeats go to every known vehicle once a second while
    `recv` runs."""

    def __init__(self, host="127.0.0.1", port=0, sysid=255, compid=190):
        self.m = mavcommon.connect(f"udpin:{host}:{port}", sysid, compid)
        self.host = host
        self.port = self.m.port.getsockname()[1]
        self.addr = {}  # sysid -> (host, port) its datagrams come from
        self.home_amsl = {}  # sysid -> home's altitude AMSL (m), from HOME_POSITION
        self.on_message = []
        self._last_from = None
        self._next_hb = 0.0
        self.m.recv = self._recv_datagram
        inner = self.m.recv_msg
        self.m.recv_msg = lambda: self._seen(inner())

    def close(self):
        self.m.close()

    # -- receive ----------------------------------------------------------
    def _recv_datagram(self, n=None):
        try:
            data, a = self.m.port.recvfrom(65535)
        except OSError as e:
            if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                return b""
            raise
        self._last_from = a
        return data

    def _seen(self, msg):
        # One frame per datagram (the daemon sends each message on its own),
        # so the frame parsed now came from the datagram received last.
        if msg is not None and msg.get_type() != "BAD_DATA":
            self.addr[msg.get_srcSystem()] = self._last_from
            if msg.get_type() == "HOME_POSITION":
                self.home_amsl[msg.get_srcSystem()] = msg.altitude / 1000.0
            for f in self.on_message:
                f(msg, self._last_from)
        return msg

    def recv(self, types=None, timeout=0.5, cond=None):
        """The next message of `types` (and satisfying `cond`), or None after
        `timeout` s. Keeps the GCS heartbeat going meanwhile."""
        deadline = time.monotonic() + timeout
        while True:
            self.heartbeat_tick()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self.m.recv_match(type=types, blocking=True, timeout=min(left, 0.25))
            if msg is not None and msg.get_type() != "BAD_DATA" and (cond is None or cond(msg)):
                return msg

    def drain(self, seconds):
        """Receive (and so watch) everything for `seconds`."""
        self.recv(types="__none__", timeout=seconds)

    # -- send -------------------------------------------------------------
    def addresses(self, sysids=None):
        return [self.addr[s] for s in (sorted(self.addr) if sysids is None else sysids) if s in self.addr]

    def send(self, msg, addrs):
        """Pack `msg` once (one sequence number) and send it to each address."""
        mav = self.m.mav
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        for a in addrs:
            try:
                self.m.port.sendto(buf, a)
            except OSError:
                pass  # a datagram link is lossy by nature

    def heartbeat_tick(self, period=1.0):
        now = time.monotonic()
        if now >= self._next_hb:
            self._next_hb = now + period
            self.send(self.m.mav.heartbeat_encode(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0),
                      self.addresses())

    # -- ground-station calls ----------------------------------------------
    def wait_heartbeats(self, sysids, timeout=15.0):
        """{sysid: HEARTBEAT} once every vehicle in `sysids` has been heard."""
        want, got = set(sysids), {}
        deadline = time.monotonic() + timeout
        while not want <= set(got) and time.monotonic() < deadline:
            hb = self.recv("HEARTBEAT", timeout=deadline - time.monotonic(), cond=is_vehicle_heartbeat)
            if hb is not None:
                got[hb.get_srcSystem()] = hb
        if not want <= set(got):
            raise Failure(f"heartbeats within {timeout:.0f} s from sysids {sorted(got)}, "
                          f"missing {sorted(want - set(got))}")
        return got

    def wait_positions(self, sysids, timeout=10.0):
        """{sysid: LOCAL_POSITION_NED} once every vehicle in `sysids` reports one."""
        want, got = set(sysids), {}
        deadline = time.monotonic() + timeout
        while not want <= set(got) and time.monotonic() < deadline:
            p = self.recv("LOCAL_POSITION_NED", timeout=deadline - time.monotonic())
            if p is not None:
                got[p.get_srcSystem()] = p
        if not want <= set(got):
            raise Failure(f"no LOCAL_POSITION_NED within {timeout:.0f} s from sysids {sorted(want - set(got))}")
        return got

    def command_long(self, target, cmd, params, confirmation=0):
        p = list(params) + [0.0] * (7 - len(params))
        return self.m.mav.command_long_encode(target, 1, cmd, confirmation, *p)

    def command_once(self, target, cmd, *params, to=None, window=1.0):
        """Send one COMMAND_LONG for `target` (to the addresses `to`, default
        the target's own) and collect every COMMAND_ACK for `cmd` heard within
        `window` s: [(sysid, result), ...]."""
        self.send(self.command_long(target, cmd, params), to if to is not None else self.addresses([target]))
        acks = []
        deadline = time.monotonic() + window
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return acks
            ack = self.recv("COMMAND_ACK", timeout=left, cond=lambda a: a.command == cmd)
            if ack is not None:
                acks.append((ack.get_srcSystem(), ack.result))

    def command(self, target, cmd, *params, to=None, timeout=3.0):
        """COMMAND_LONG with resends (incremented confirmation) until `target`
        acknowledges it; returns MAV_RESULT (Failure after `timeout` s)."""
        addrs = to if to is not None else self.addresses([target])
        deadline = time.monotonic() + timeout
        confirmation = 0
        while time.monotonic() < deadline:
            self.send(self.command_long(target, cmd, params, confirmation), addrs)
            ack = self.recv("COMMAND_ACK", timeout=0.5,
                            cond=lambda a: a.command == cmd and a.get_srcSystem() == target)
            if ack is not None:
                return ack.result
            confirmation = min(confirmation + 1, 255)
        raise Failure(f"no COMMAND_ACK for command {cmd} from sysid {target} within {timeout:.0f} s")

    def arm(self, target, to=None):
        return self.command(target, A.MAV_CMD_COMPONENT_ARM_DISARM, 1, to=to)

    def home(self, target, timeout=5.0):
        """Home's altitude AMSL of `target` (m), from its HOME_POSITION."""
        if target not in self.home_amsl:
            self.recv("HOME_POSITION", timeout=timeout, cond=lambda m: m.get_srcSystem() == target)
        if target not in self.home_amsl:
            raise Failure(f"no HOME_POSITION from sysid {target} within {timeout:.0f} s")
        return self.home_amsl[target]

    def takeoff(self, target, height, to=None):
        """NAV_TAKEOFF to `height` m above home: param7 is AMSL, as QGroundControl sends it."""
        amsl = self.home(target) + height
        return self.command(target, A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, amsl, to=to)


