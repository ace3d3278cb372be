#!/usr/bin/env python3
"""Soak: lockstep flights for a given wall time under a ground station that
does random valid and invalid things through a lossy link.

    scripts/soak.py --minutes M [--seed S] [--loss 0.3] [--speed 5]
                    [--bin-dir DIR] [--out DIR] [--json]

Starts `planar-sim --lockstep --speed SPEED` and `planar-offboard run` on
free ports. The ground station (pymavlink, MAVLink 2, 1 Hz HEARTBEAT) talks
to the daemon through an in-process UDP proxy that drops each datagram with
probability --loss in both directions and now and then drops the link
entirely for 1-12 s. Its random walk: arm/disarm (also forced), takeoff,
modes (OFFBOARD with a setpoint stream, AUTO.LOITER/MISSION/RTL/LAND/TAKEOFF,
invalid ones, SET_MODE), mission uploads (valid; bad counts, out-of-order and
wrong-seq items, off-plane, far and NaN items, unsupported commands, aborted
uploads), downloads, clears, fence/rally uploads (mission_type 1, 2),
parameters (valid, out of range, rule-breaking, NaN/inf, unknown names; the
data-link failsafe COM_DL_LOSS_T / NAV_DLL_ACT among them), malformed
COMMAND_LONG/COMMAND_INT (unknown ids, NaN/inf params, other targets),
garbage datagrams, MAVLink 1 frames, several frames in one datagram.

The pace: lockstep at --speed times real time (default 5, the demo's). The
daemon's ground-station rules (offboard loss, data-link loss, mission
protocol timeouts, the 1 Hz heartbeat) run on the wall clock and its
control on plant time; at 5x a takeoff takes ~0.4 s of wall time and a
landing from 20 m ~6 s, so the walk's actions (one every ~0.2-3 s) land in
every phase of a flight, and 20 minutes are ~6000 plant seconds (600k
control steps). --speed 0 (unpaced) makes every flight finish between two
actions and turns a 1 s offboard loss into minutes of plant time.

Checks (exit 1 when any fails):
- the daemon never exits or panics (its stderr is watched for "panicked"),
  exits 0 on SIGINT at the end, and its HEARTBEAT never stops for > 3 s;
- every COMMAND_LONG / COMMAND_INT for the vehicle that reached it got a
  COMMAND_ACK within 3 s (seen at the proxy, before the loss: exact);
- every command the ground station sent on a live link (no link drop during
  its retries) was acknowledged within --retries tries 0.25 s apart (with
  30% loss a try fails with p = 0.51; 20 tries: 1.4e-6 per command);
- commands for another system or component are never answered;
- the daemon is only armed when an arm (ARM_DISARM param1 >= 0.5) reached
  it since it was last seen disarmed (auto-disarm after landing is fine);
- every PARAM_SET of a known name that reached it got a PARAM_VALUE, valid
  sets were taken and invalid ones refused;
- mission uploads: a valid plan is never refused with a definite code, an
  invalid one never accepted, a download matches the last known plan;
- plant time never stalls for > 10 s (lockstep keeps going);
- RSS (VmRSS, sampled every --rss-every s): the median of the last quarter
  of the run exceeds the first quarter's by no more than max(--rss-mb MiB,
  --rss-pct %). After start-up the daemon holds bounded state (16 peers,
  <= 1000 mission items, fixed streams), so its RSS should be flat; a few
  hundred KiB of allocator drift is normal. 2 MiB in the ~15 minutes
  between the quarters of a 20-minute run is 2.3 KiB/s: a leak of 4 bytes
  per control step (500 steps/s at 5x) or of 1 KiB per ground-station
  message fails it.

Prints the figures and the RSS curve (minute -> RSS); with --out also
writes summary.json, rss.csv, rss.png, actions.log, daemon.log, the .tlog,
the plant CSV and the parameter file there.
"""
import argparse
import json
import math
import os
import random
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict, deque

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mavcommon import Failure, connect, free_udp_port, mavutil, param_value, run_main, wait_vehicle  # noqa: E402
import mission_upload  # noqa: E402
from mission_upload import item  # noqa: E402

A = mavutil.mavlink
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VEHICLE = (1, 1)
NAN = float("nan")
INF = float("inf")
HOME_LAT, HOME_LON = 47.3977, 8.5456  # the default home (docs/PARAMETERS.md): the plane is lon = HOME_LON

# A command id sent only to other targets: any COMMAND_ACK for it is an answer to a command not for us.
FOREIGN_CMD = A.MAV_CMD_DO_SET_SERVO
# Command ids outside MAV_CMD, and known ones this vehicle does not do (UNSUPPORTED expected).
UNKNOWN_CMDS = [1, 5, 9999, 12345, 42424, 65535]
UNSUPPORTED_CMDS = [A.MAV_CMD_DO_CHANGE_SPEED, A.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, A.MAV_CMD_DO_CONTROL_VIDEO,
                    A.MAV_CMD_USER_1, A.MAV_CMD_DO_SET_ROI]

MODES = {  # DO_SET_MODE param2, param3 (PX4 main, sub mode)
    "OFFBOARD": (6, 0), "AUTO.LOITER": (4, 3), "AUTO.MISSION": (4, 4), "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6), "AUTO.TAKEOFF": (4, 2),
}

# Parameters the walk sets to valid values (flights stay flyable), as (low, high) or choices.
SAFE_PARAMS = {
    "COM_DL_LOSS_T": (2.0, 15.0), "NAV_DLL_ACT": [0, 1, 2, 3, 6], "COM_DLL_EXCEPT": list(range(8)),
    "COM_OBL_RC_ACT": list(range(6)), "COM_OF_LOSS_T": (0.3, 3.0), "MIS_TAKEOFF_ALT": (1.0, 15.0),
    "MPC_TKO_SPEED": (0.5, 3.0), "MPC_LAND_SPEED": (0.5, 2.0), "RTL_RETURN_ALT": (3.0, 40.0),
    "REF_SPEED_MAX": (3.0, 20.0), "REF_ACC_MAX": (3.0, 12.0), "MIS_PLANE_TOL": (0.5, 3.0),
    "CLF_K1": (12.0, 20.0), "CLF_C": (3.0, 5.0), "EST_DIST_NOISE": (0.0, 4.0),
}
# Sets that must be refused: outside the range, not one of the choices, or breaking a rule between fields.
BAD_PARAMS = [("COM_DL_LOSS_T", 0.5), ("COM_DL_LOSS_T", 1000.0), ("NAV_DLL_ACT", 4.0), ("NAV_DLL_ACT", -1.0),
              ("COM_DLL_EXCEPT", 8.0), ("COM_OBL_RC_ACT", 6.0), ("MPC_TILTMAX", 2.0), ("MPC_TILTMAX", 0.0),
              ("MPC_THR_FRAC", 0.2), ("CLF_K1", -1.0), ("MIS_TAKEOFF_ALT", 0.1), ("EST_DIST_NOISE", 101.0),
              ("COM_OF_LOSS_T", 0.0), ("MPC_LAND_SPEED", 1e9)]
UNKNOWN_PARAMS = ["FOO_BAR", "", "COM_DL_LOSS_TT", "X" * 16, "mpc_tiltmax", "SYS_AUTOSTART"]


class Log:
    """actions.log: one line per action (and link drop), from both threads."""

    def __init__(self, path, t0):
        self.f = open(path, "w")
        self.t0 = t0
        self.lock = threading.Lock()

    def write(self, what):
        with self.lock:
            self.f.write(f"{time.time() - self.t0:9.2f} {what}\n")

    def close(self):
        with self.lock:
            self.f.close()


def f32(v):
    return struct.unpack("<f", struct.pack("<f", v))[0]


def dialect():
    return mavutil.mavlink  # the v2 common dialect module (MAVLINK20=1)


# --------------------------------------------------------------------------------------------
# The lossy link, and what the daemon really received and said (seen before the loss).
# --------------------------------------------------------------------------------------------
class Proxy(threading.Thread):
    ACK_TIMEOUT = 3.0
    GRACE = 1.0  # an arm that reached the daemon this long before a disarmed observation still counts

    def __init__(self, daemon_port, loss, rng, log, drops=True, first_drop=(8.0, 20.0)):
        super().__init__(daemon=True)
        self.log = log
        self.gs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gs.bind(("127.0.0.1", 0))
        self.port = self.gs.getsockname()[1]
        self.ds = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ds.bind(("127.0.0.1", 0))
        for s in (self.gs, self.ds):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.setblocking(False)
        self.daemon_addr = ("127.0.0.1", daemon_port)
        self.gcs_addr = None
        self.target_loss = loss
        self.loss = 0.0  # off until set_lossy()
        self.rng = rng
        self.lock = threading.Lock()
        self.running = True
        self.drops_enabled = False
        self.drops_wanted = drops
        self.first_drop = first_drop
        self.next_drop = math.inf
        self.drop_until = 0.0
        self.drops = []  # (start, end)
        self.stats = Counter()
        # commands for us that reached the daemon: command id -> deque of (t, description)
        self.pending = defaultdict(deque)
        self.delivered_unanswered = []
        self.ack_latency = []
        self.spurious_acks = Counter()
        self.foreign_delivered = 0
        self.foreign_answered = 0
        # parameters: name -> deque of delivery times
        self.known_params = set()
        self.param_pending = defaultdict(deque)
        self.param_unanswered = []
        # arming truth
        self.t0 = time.time()
        self.last_arm_delivery = -math.inf
        self.last_disarm_obs = self.t0
        self.armed = False
        self.arms = 0
        self.arm_violations = []
        self.airborne = False
        self.flights = 0
        self.max_alt = 0.0
        # liveness
        self.last_hb = None
        self.max_hb_gap = 0.0
        self.plant_ms = None
        self.plant_advance_t = None
        self.max_plant_stall = 0.0
        self.statustext = Counter()
        self.modes_seen = Counter()
        self._mode = None

    # ---- called from the main thread ----
    def set_lossy(self):
        with self.lock:
            self.loss = self.target_loss
            self.drops_enabled = self.drops_wanted
            now = time.time()
            self.next_drop = now + self.rng.uniform(*self.first_drop)

    def set_clean(self):
        with self.lock:
            self.loss = 0.0
            self.drops_enabled = False
            self.drop_until = min(self.drop_until, time.time())
            if self.drops and self.drops[-1][1] > time.time():
                self.drops[-1] = (self.drops[-1][0], time.time())

    def dropped_during(self, a, b):
        with self.lock:
            spans = list(self.drops)
        return any(s < b and e > a for s, e in spans)

    def in_drop(self):
        return time.time() < self.drop_until

    def stop(self):
        self.running = False

    # ---- the thread ----
    def run(self):
        import select
        last_sweep = time.time()
        while self.running:
            r, _, _ = select.select([self.gs, self.ds], [], [], 0.05)
            now = time.time()
            for s in r:
                while True:
                    try:
                        data, addr = s.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break
                    if s is self.gs:
                        self.gcs_addr = addr
                        self._up(data, now)
                    else:
                        self._down(data, now)
            if now - last_sweep > 0.25:
                last_sweep = now
                self._sweep(now)

    def _link_state(self, now):
        with self.lock:
            if self.drops_enabled and now >= self.next_drop and now >= self.drop_until:
                length = self.rng.uniform(1.0, 12.0)
                self.drop_until = now + length
                self.drops.append((now, now + length))
                self.next_drop = now + length + self.rng.uniform(20.0, 80.0)
                self.stats["link_drops"] += 1
                self.log.write(f"link drop for {length:.1f} s")
            dropped = now < self.drop_until
            return dropped

    def _lose(self, now):
        if self._link_state(now):
            return True
        return self.rng.random() < self.loss

    def _parse(self, data):
        p = dialect().MAVLink(None)
        p.robust_parsing = True
        try:
            msgs = p.parse_buffer(data) or []
        except Exception:
            return []
        return [m for m in msgs if m.get_type() != "BAD_DATA"]

    def _up(self, data, now):
        if self._lose(now):
            self.stats["up_dropped"] += 1
            return
        self.stats["up_sent"] += 1
        for msg in self._parse(data):
            self._observe_up(msg, now)
        try:
            self.ds.sendto(data, self.daemon_addr)
        except OSError:
            self.stats["up_send_error"] += 1

    def _observe_up(self, msg, now):
        t = msg.get_type()
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            ours = msg.target_system in (0, VEHICLE[0]) and msg.target_component in (0, VEHICLE[1])
            if not ours:
                self.foreign_delivered += 1
                return
            with self.lock:
                self.pending[msg.command].append((now, f"{t} {msg.command} p1={msg.param1:g} p2={msg.param2:g}"))
            if msg.command == A.MAV_CMD_COMPONENT_ARM_DISARM and math.isfinite(msg.param1) and msg.param1 >= 0.5:
                self.last_arm_delivery = now
        elif t == "PARAM_SET":
            name = msg.param_id if isinstance(msg.param_id, str) else ""
            if name in self.known_params and 1 <= msg.param_type <= 10 and msg.target_system in (0, VEHICLE[0]):
                with self.lock:
                    self.param_pending[name].append(now)

    def _down(self, data, now):
        for msg in self._parse(data):
            self._observe_down(msg, now)
        if self.gcs_addr is None:
            return
        if self._lose(now):
            self.stats["down_dropped"] += 1
            return
        self.stats["down_sent"] += 1
        try:
            self.gs.sendto(data, self.gcs_addr)
        except OSError:
            self.stats["down_send_error"] += 1

    def _observe_down(self, msg, now):
        if (msg.get_srcSystem(), msg.get_srcComponent()) != VEHICLE:
            return
        t = msg.get_type()
        if t == "HEARTBEAT":
            if self.last_hb is not None:
                self.max_hb_gap = max(self.max_hb_gap, now - self.last_hb)
            self.last_hb = now
            self._armed_obs(bool(msg.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED), now, "HEARTBEAT")
            if msg.custom_mode != self._mode:
                self._mode = msg.custom_mode
                self.modes_seen[mode_name(msg.custom_mode)] += 1
        elif t == "STATUSTEXT":
            text = msg.text
            self.statustext[text.split(":")[0][:40]] += 1
            if text.startswith("Armed"):
                self._armed_obs(True, now, "STATUSTEXT Armed")
            elif text.startswith("Disarmed"):
                self._armed_obs(False, now, "STATUSTEXT Disarmed")
        elif t == "COMMAND_ACK":
            with self.lock:
                q = self.pending.get(msg.command)
                if q:
                    t_sent, _ = q.popleft()
                    self.ack_latency.append(now - t_sent)
                elif msg.command == FOREIGN_CMD:
                    self.foreign_answered += 1
                else:
                    self.spurious_acks[msg.command] += 1
        elif t == "PARAM_VALUE":
            with self.lock:
                q = self.param_pending.get(msg.param_id)
                if q:
                    q.popleft()
        elif t == "LOCAL_POSITION_NED":
            alt = -msg.z
            if self.armed and alt > 1.0 and not self.airborne:
                self.airborne = True
                self.flights += 1
            self.max_alt = max(self.max_alt, alt)
            self._plant(msg.time_boot_ms, now)
        elif t in ("ATTITUDE", "GLOBAL_POSITION_INT"):
            self._plant(msg.time_boot_ms, now)

    def _plant(self, ms, now):
        if self.plant_ms is None or ms > self.plant_ms:
            if self.plant_advance_t is not None:
                self.max_plant_stall = max(self.max_plant_stall, now - self.plant_advance_t)
            self.plant_ms = ms
            self.plant_advance_t = now

    def _armed_obs(self, armed, now, how):
        if armed:
            if not self.last_arm_delivery >= self.last_disarm_obs - self.GRACE:
                if not self.armed or not self.arm_violations or self.arm_violations[-1][0] < self.last_disarm_obs:
                    self.arm_violations.append((now, how, self.last_arm_delivery, self.last_disarm_obs))
            if not self.armed:
                self.armed = True
                self.arms += 1
                self.airborne = False
        else:
            self.last_disarm_obs = now
            self.armed = False

    def _sweep(self, now):
        with self.lock:
            for cmd, q in self.pending.items():
                while q and now - q[0][0] > self.ACK_TIMEOUT:
                    t, what = q.popleft()
                    self.delivered_unanswered.append((t - self.t0, cmd, what))
            for name, q in self.param_pending.items():
                while q and now - q[0] > self.ACK_TIMEOUT:
                    self.param_unanswered.append((q.popleft() - self.t0, name))
        if self.last_hb is not None:
            self.max_hb_gap = max(self.max_hb_gap, now - self.last_hb)
        if self.plant_advance_t is not None:
            self.max_plant_stall = max(self.max_plant_stall, now - self.plant_advance_t)


def mode_name(custom_mode):
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    for name, (mm, ss) in MODES.items():
        if (mm, ss) == (main, sub):
            return name
    return {(4, 1): "AUTO.READY"}.get((main, sub), f"{main}/{sub}")


# --------------------------------------------------------------------------------------------
# RSS sampling
# --------------------------------------------------------------------------------------------
def rss_kib(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


class Sampler(threading.Thread):
    def __init__(self, daemon_pid, sim_pid, every, proxy, t0):
        super().__init__(daemon=True)
        self.pids = (daemon_pid, sim_pid)
        self.every = every
        self.proxy = proxy
        self.t0 = t0
        self.samples = []  # (t, daemon KiB, sim KiB, plant s)
        self.running = True

    def sample(self):
        d, s = (rss_kib(p) for p in self.pids)
        ms = self.proxy.plant_ms
        self.samples.append((time.time() - self.t0, d, s, None if ms is None else ms / 1000.0))

    def run(self):
        while self.running:
            self.sample()
            end = time.time() + self.every
            while self.running and time.time() < end:
                time.sleep(0.1)


# --------------------------------------------------------------------------------------------
# The ground station
# --------------------------------------------------------------------------------------------
class Ground:
    def __init__(self, port, proxy, rng, args, log):
        self.m = connect(f"udpout:127.0.0.1:{port}")
        self.m.message_hooks.append(self._hook)
        self.proxy = proxy
        self.rng = rng
        self.args = args
        self.log = log
        self.acks = []  # (t, command, result)
        self.param_values = []  # (t, name, value)
        self.mission_msgs = deque(maxlen=500)  # (index, t, msg)
        self.mission_seq = 0
        self.armed = False
        self.alt = 0.0
        self.mode = None
        self.next_hb = 0.0
        self.stream_until = 0.0
        self.stream_kind = "pos"
        self.stream_target = (0.0, 5.0)
        self.next_sp = 0.0
        self.c = Counter()  # figures
        self.unanswered = []  # (t, what, live)
        self.results = Counter()
        self.params = {}
        self.plan = []  # the last plan known to be stored (None: unknown)
        self.mission_mismatch = []
        self.param_mismatch = []
        self.mission_results = Counter()
        self.param_count = None

    # ---- receiving ----
    def _hook(self, m, msg):
        t = msg.get_type()
        now = time.time()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == VEHICLE:
            if t == "HEARTBEAT":
                self.armed = bool(msg.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED)
                self.mode = mode_name(msg.custom_mode)
            elif t == "COMMAND_ACK":
                self.acks.append((now, msg.command, msg.result))
                if len(self.acks) > 1000:
                    del self.acks[:500]
            elif t == "PARAM_VALUE":
                self.param_count = msg.param_count
                self.param_values.append((now, msg.param_id, param_value(msg)))
                if len(self.param_values) > 1000:
                    del self.param_values[:500]
            elif t == "LOCAL_POSITION_NED":
                self.alt = -msg.z
            elif t.startswith("MISSION_") and t not in ("MISSION_CURRENT", "MISSION_ITEM_REACHED"):
                self.mission_seq += 1
                self.mission_msgs.append((self.mission_seq, now, msg))
        self.pump(now)

    def pump(self, now=None):
        now = now or time.time()
        if now >= self.next_hb:
            self.m.mav.heartbeat_send(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.next_hb = now + 1.0
        if now < self.stream_until and now >= self.next_sp:
            self.next_sp = now + 0.1
            self._setpoint()

    def wait(self, seconds):
        end = time.time() + seconds
        while True:
            left = end - time.time()
            if left <= 0:
                return
            self.m.recv_match(blocking=True, timeout=min(left, 0.05))
            self.pump()

    def write(self, data):
        """One raw datagram (frames packed by hand, garbage); keeps the sequence number going."""
        self.m.write(data)
        self.m.mav.seq = (self.m.mav.seq + 1) % 256

    def note(self, what):
        self.log.write(what)

    # ---- commands ----
    def command(self, cmd, params=(), name=None, target=VEHICLE, v1=False, use_int=False, xyz=None,
                frame=A.MAV_FRAME_GLOBAL, prefix=b"", tries=None):
        """Send with retries until a COMMAND_ACK for cmd; the result or None."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        tries = tries or self.args.retries
        t0 = time.time()
        mark = t0
        result = None
        n = 0
        for n in range(1, tries + 1):
            if use_int:
                x, y, z = xyz
                msg = self.m.mav.command_int_encode(target[0], target[1], frame, cmd, 0, 0, p[0], p[1], p[2], p[3],
                                                    x, y, z)
            else:
                msg = self.m.mav.command_long_encode(target[0], target[1], cmd, min(n - 1, 255), *p)
            self.write(prefix + msg.pack(self.m.mav, force_mavlink1=v1))
            end = time.time() + self.args.retry_interval
            while result is None and time.time() < end:
                self.m.recv_match(blocking=True, timeout=0.02)
                self.pump()
                for (t, c, r) in self.acks:
                    if t >= mark and c == cmd:
                        result = r
                        break
            if result is not None:
                break
        t1 = time.time()
        label = name or f"cmd {cmd}"
        self.c["commands"] += 1
        if result is None:
            live = not self.proxy.dropped_during(t0 - 0.05, t1 + 0.05)
            self.unanswered.append((t0 - self.proxy.t0, label, cmd, live))
            self.c["unanswered_live" if live else "unanswered_drop"] += 1
            self.note(f"{label} {p} -> NO ACK after {n} tries ({'live link' if live else 'link drop'})")
        else:
            self.c["acked"] += 1
            self.c["acked_first_try"] += n == 1
            self.results[(label, result_name(result))] += 1
            self.note(f"{label} {[round(v, 3) for v in p]} -> {result_name(result)} (try {n})")
        return result

    # ---- setpoints ----
    def _setpoint(self):
        r = self.rng
        x, alt = self.stream_target
        kind = self.stream_kind
        frame = A.MAV_FRAME_LOCAL_NED
        vals = dict(x=x, y=0.0, z=-alt, vx=0.0, vy=0.0, vz=0.0, ax=0.0, ay=0.0, az=0.0)
        if kind == "pos":
            mask = 2552
        elif kind == "vel":
            mask = 2503
            vals.update(vx=r.uniform(-2, 2), vz=r.uniform(-1, 1))
        elif kind == "traj":
            mask = 2048 | 1024
        else:  # an invalid one now and then
            bad = r.choice(["nan", "huge", "frame", "mask", "far", "body"])
            mask = 2552
            if bad == "nan":
                vals["x"] = NAN
            elif bad == "huge":
                mask, vals["vx"] = 2503, 1e6
            elif bad == "frame":
                frame = r.choice([A.MAV_FRAME_GLOBAL, A.MAV_FRAME_LOCAL_ENU, 99])
            elif bad == "mask":
                mask = 0xFFFF
            elif bad == "far":
                vals["x"] = 5e4
            elif bad == "body":
                frame, vals["x"], vals["z"] = A.MAV_FRAME_BODY_NED, r.uniform(-2, 2), r.uniform(-1, 1)
        if kind != "pos" and kind != "bad" and r.random() < 0.05:
            vals["x"] = NAN
        self.m.mav.set_position_target_local_ned_send(0, VEHICLE[0], VEHICLE[1], frame, mask, vals["x"], vals["y"],
                                                     vals["z"], vals["vx"], vals["vy"], vals["vz"], vals["ax"],
                                                     vals["ay"], vals["az"], 0, 0)
        self.c["setpoints"] += 1

    # ---- parameters ----
    def fetch_params(self, timeout=15.0):
        end = time.time() + timeout
        self.m.mav.param_request_list_send(*VEHICLE)
        while time.time() < end:
            self.wait(0.5)
            for _, name, v in self.param_values:
                self.params[name] = v
            self.param_values.clear()
            if self.param_count is not None and len(self.params) >= self.param_count:
                break
            self.m.mav.param_request_list_send(*VEHICLE)
        if not self.params:
            raise Failure("no PARAM_VALUE in answer to PARAM_REQUEST_LIST")
        return self.params

    def param_set(self, name, value, expect):
        """expect: True (valid: taken), False (refused), None (unknown name: no answer expected)."""
        raw = name.encode() if isinstance(name, str) else name
        self.c["param_sets"] += 1
        tries = self.args.retries if expect is not None else 2
        got = None
        t0 = time.time()
        for _ in range(tries):
            mark = time.time()
            self.m.mav.param_set_send(VEHICLE[0], VEHICLE[1], raw, value, A.MAV_PARAM_TYPE_REAL32)
            end = time.time() + self.args.retry_interval
            while got is None and time.time() < end:
                self.m.recv_match(blocking=True, timeout=0.02)
                self.pump()
                for (t, n, v) in self.param_values:
                    if t >= mark and n == name:
                        got = v
                        break
            if got is not None:
                break
        if expect is None:
            self.c["param_unknown"] += 1
            self.note(f"PARAM_SET {name!r} = {value} (unknown) -> {'PARAM_VALUE ' + str(got) if got is not None else 'no answer'}")
            if got is not None:
                self.param_mismatch.append((t0 - self.proxy.t0, name, value, "answered for an unknown name"))
            return
        if got is None:
            live = not self.proxy.dropped_during(t0 - 0.05, time.time() + 0.05)
            self.c["param_unanswered_live" if live else "param_unanswered_drop"] += 1
            self.note(f"PARAM_SET {name} = {value} -> no PARAM_VALUE ({'live' if live else 'drop'})")
            return
        taken = got == f32(value) or (value != value and got != got)  # NaN taken if NaN comes back
        self.c["param_taken" if taken else "param_refused"] += 1
        self.params[name] = got
        self.note(f"PARAM_SET {name} = {value} -> {got} ({'taken' if taken else 'refused'})")
        if taken != expect:
            self.param_mismatch.append((t0 - self.proxy.t0, name, value, f"expected {'taken' if expect else 'refused'}, got {got}"))

    # ---- missions ----
    def mission_acks_since(self, t):
        return [(tt, msg) for _, tt, msg in self.mission_msgs if tt >= t and msg.get_type() == "MISSION_ACK"]

    def raw_upload(self, items, count=None, mission_type=0, behaviour="normal", give_up=6.0):
        """A hand-driven upload: MISSION_COUNT, then answer each request per behaviour, until a
        MISSION_ACK (its type) or give_up seconds (None). Behaviours: normal, wrong_seq (answer the
        first request with a wrong item), out_of_order (send the next item before the one asked),
        mixed (alternate MISSION_ITEM and MISSION_ITEM_INT), short (count > items: answer requests
        beyond them with the last item), abort (answer half, then go silent)."""
        n = len(items) if count is None else count
        t0 = time.time()
        self.m.mav.mission_count_send(VEHICLE[0], VEHICLE[1], n, mission_type)
        answered = 0
        first = True
        heard = False
        last_count = t0
        seen = self.mission_seq
        end = t0 + give_up
        while time.time() < end:
            self.m.recv_match(blocking=True, timeout=0.02)
            self.pump()
            msgs = [msg for i, _, msg in list(self.mission_msgs) if i > seen]
            seen = self.mission_seq
            for msg in msgs:
                kind = msg.get_type()
                if kind == "MISSION_ACK":
                    return msg.type
                if kind not in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                    continue
                heard = True
                seq = msg.seq
                if behaviour == "abort" and answered >= max(1, len(items) // 2):
                    continue
                if seq >= len(items):
                    if behaviour == "short" and items:
                        it = dict(items[-1])
                        it["seq"] = len(items) - 1
                        mission_upload.send_item(self.m, it)
                    continue
                it = dict(items[seq])
                it["mission_type"] = mission_type
                legacy = behaviour == "mixed" and seq % 2 == 1
                if behaviour == "wrong_seq" and first:
                    wrong = dict(it)
                    wrong["seq"] = (seq + self.rng.randint(1, 5)) % max(n, 2)
                    send_item(self.m, wrong, legacy)
                if behaviour == "out_of_order" and first and seq + 1 < len(items):
                    send_item(self.m, dict(items[seq + 1], mission_type=mission_type), legacy)
                first = False
                send_item(self.m, it, legacy)
                answered += 1
            if not heard and time.time() - last_count > 0.5:
                self.m.mav.mission_count_send(VEHICLE[0], VEHICLE[1], n, mission_type)
                last_count = time.time()
        return None


def send_item(m, it, legacy=False):
    """mission_upload.send_item with a mission_type."""
    mt = it.get("mission_type", 0)
    if legacy:
        m.mav.mission_item_send(VEHICLE[0], VEHICLE[1], it["seq"], it["frame"], it["command"], it["current"],
                                it["autocontinue"], it["param1"], it["param2"], it["param3"], it["param4"],
                                it["x"], it["y"], it["z"], mt)
    else:
        x, y = mission_upload.scaled(it) if all(math.isfinite(it[k]) for k in ("x", "y")) else (0, 0)
        m.mav.mission_item_int_send(VEHICLE[0], VEHICLE[1], it["seq"], it["frame"], it["command"], it["current"],
                                    it["autocontinue"], it["param1"], it["param2"], it["param3"], it["param4"],
                                    x, y, it["z"], mt)


def result_name(r):
    e = A.enums["MAV_RESULT"].get(r)
    return e.name.replace("MAV_RESULT_", "") if e else str(r)


def mission_result_name(r):
    if r is None:
        return "no answer"
    e = A.enums["MAV_MISSION_RESULT"].get(r)
    return e.name.replace("MAV_MISSION_", "") if e else str(r)


# --------------------------------------------------------------------------------------------
# Missions
# --------------------------------------------------------------------------------------------
def valid_mission(r):
    items = []

    def add(cmd, **kw):
        items.append(item(len(items), cmd, **kw))

    if r.random() < 0.5:
        add(A.MAV_CMD_NAV_TAKEOFF, z=-r.uniform(2, 10))
    for _ in range(r.randint(1, 6)):
        k = r.random()
        if k < 0.15:
            add(A.MAV_CMD_NAV_LOITER_TIME, x=r.uniform(-20, 20), z=-r.uniform(2, 15), param1=r.uniform(0.5, 3))
        elif k < 0.25:
            add(A.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=r.uniform(1, 10))
        elif k < 0.35:
            lat = HOME_LAT + r.uniform(-20, 20) / 111320.0
            add(A.MAV_CMD_NAV_WAYPOINT, x=lat, y=HOME_LON, z=r.uniform(2, 15), frame=A.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        else:
            add(A.MAV_CMD_NAV_WAYPOINT, x=r.uniform(-25, 25), z=-r.uniform(2, 20), param1=r.choice([0, 0, 0.5]),
                param2=r.uniform(0.2, 1.0))
    if len(items) >= 2 and r.random() < 0.2:
        add(A.MAV_CMD_DO_JUMP, param1=r.randint(0, len(items) - 1), param2=r.randint(1, 2))
    end = r.random()
    if end < 0.3:
        add(A.MAV_CMD_NAV_LAND, x=r.uniform(-10, 10), z=0.0)
    elif end < 0.45:
        add(A.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    return items


def broken_mission(r):
    """(kind, items, count, behaviour, legacy) for an upload that must not be accepted."""
    items = valid_mission(r)
    k = r.randrange(len(items))
    kind = r.choice(["off_plane", "far", "nan", "unsupported_item", "unknown_item", "bad_frame", "no_space",
                     "short", "abort"])
    count, behaviour, legacy = None, "normal", False
    bad = dict(items[k])
    if kind == "off_plane":
        bad.update(command=A.MAV_CMD_NAV_WAYPOINT, frame=A.MAV_FRAME_LOCAL_NED, y=r.choice([-1, 1]) * r.uniform(5, 50))
    elif kind == "far":
        bad.update(command=A.MAV_CMD_NAV_WAYPOINT, frame=A.MAV_FRAME_LOCAL_NED, x=r.choice([1e5, -3e4, 9e4]))
    elif kind == "nan":
        legacy = True
        bad.update(command=A.MAV_CMD_NAV_WAYPOINT, frame=A.MAV_FRAME_LOCAL_NED, **{r.choice(["x", "z"]): NAN})
    elif kind == "unsupported_item":
        bad.update(command=r.choice([A.MAV_CMD_DO_SET_SERVO, A.MAV_CMD_NAV_SPLINE_WAYPOINT, A.MAV_CMD_DO_SET_ROI]))
    elif kind == "unknown_item":
        bad.update(command=r.choice([9999, 31999, 4]))
    elif kind == "bad_frame":
        bad.update(frame=r.choice([99, 250]))
    elif kind == "no_space":
        count = r.choice([1001, 5000, 65535])
    elif kind == "short":
        count = len(items) + r.randint(1, 5)
        behaviour = "short"
    elif kind == "abort":
        items = items + [item(len(items), A.MAV_CMD_NAV_WAYPOINT, z=-5.0)]
        behaviour = "abort"
    items[k] = bad
    return kind, items, count, behaviour, legacy


# --------------------------------------------------------------------------------------------
# The walk
# --------------------------------------------------------------------------------------------
class Walk:
    CALM = 40.0  # seconds a landing is left alone (at 5x: 200 plant s)

    def __init__(self, g, rng):
        self.g = g
        self.r = rng
        self.calm_until = 0.0

    def step(self):
        g = self.g
        armed, alt = g.armed, g.alt
        if time.time() < self.calm_until and armed:
            # a landing in progress: only what leaves the flight alone
            acts = [(2, self.param_valid), (2, self.param_bad), (1, self.param_unknown), (1, self.param_read),
                    (1, self.download), (1, self.request_message), (1, self.unknown_command),
                    (1, self.foreign_command), (1, self.garbage), (1, self.two_in_one), (1, self.fence),
                    (0.5, self.intervals), (6, self.idle)]
            return self._pick(acts)
        acts = [
            (6 if not armed else 0.5, self.arm),
            (1.5 if armed else 0.3, self.disarm),
            (4 if armed and alt < 1 else 1, self.takeoff),
            (5 if armed else 1.5, self.mode),
            (3 if armed else 0.5, self.offboard),
            (1.5, self.land_rtl),
            (2 if armed else 0.5, self.mission_start),
            (1, self.reposition),
            (1, self.set_mode_msg),
            (1.5, self.upload_valid),
            (1.5, self.upload_broken),
            (1, self.upload_odd),
            (0.7, self.download),
            (0.4, self.clear),
            (0.5, self.mission_misc),
            (0.7, self.fence),
            (2, self.param_valid),
            (1.5, self.param_bad),
            (0.6, self.param_unknown),
            (0.4, self.param_read),
            (0.8, self.intervals),
            (0.6, self.request_message),
            (1, self.unknown_command),
            (1, self.nan_command),
            (0.5, self.foreign_command),
            (0.8, self.v1_frame),
            (1, self.garbage),
            (0.5, self.two_in_one),
            (4, self.idle),
            (3 if armed and alt > 1 else 0, self.land_and_wait),
        ]
        self._pick(acts)

    def _pick(self, acts):
        r = self.r
        total = sum(w for w, _ in acts)
        x = r.uniform(0, total)
        for w, f in acts:
            x -= w
            if x <= 0:
                f()
                return
        self.idle()

    # -- flight --
    def arm(self):
        force = self.r.random() < 0.1
        p1 = self.r.choice([1.0, 1.0, 1.0, 0.7])
        self.g.c["arms_requested"] += 1
        self.g.command(A.MAV_CMD_COMPONENT_ARM_DISARM, [p1, 21196.0 if force else 0.0], "ARM")

    def disarm(self):
        force = self.r.random() < 0.1
        self.g.c["disarms_requested"] += 1
        self.g.command(A.MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 21196.0 if force else 0.0],
                       "DISARM(force)" if force else "DISARM")

    def takeoff(self):
        # param7 is AMSL (home 488 m in the default config): heights above home, and
        # bare heights, below home, and absurd altitudes, which are refused
        home = 488.0
        alt = self.r.choice([NAN, home + self.r.uniform(1, 15), home + self.r.uniform(1, 15), self.r.uniform(1, 15),
                             -5.0, 5000.0])
        if self.r.random() < 0.6:
            self.g.command(A.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, NAN, NAN, NAN, alt], "NAV_TAKEOFF")
        else:
            self.g.command(A.MAV_CMD_DO_SET_MODE, [1, 4, 2], "MODE AUTO.TAKEOFF")

    def mode(self):
        r = self.r
        if r.random() < 0.15:
            p = r.choice([[0, 4, 3], [1, 99, 0], [1, NAN, 0], [1, 4, 99], [1, 4, NAN], [INF, 4, 3], [1, 3, 0]])
            self.g.command(A.MAV_CMD_DO_SET_MODE, p, "MODE invalid")
            return
        name = r.choice(list(MODES))
        if name == "OFFBOARD" and self.g.stream_until < time.time() and r.random() < 0.8:
            self.start_stream()
            self.g.wait(r.uniform(0.3, 1.0))
        self.g.command(A.MAV_CMD_DO_SET_MODE, [1, *MODES[name]], f"MODE {name}")

    def start_stream(self):
        r = self.r
        g = self.g
        g.stream_until = time.time() + r.uniform(2, 12)
        g.stream_kind = r.choice(["pos", "pos", "pos", "vel", "traj", "bad"])
        g.stream_target = (r.uniform(-20, 20), r.uniform(1, 15))
        g.c["streams"] += 1
        g.note(f"setpoint stream {g.stream_kind} to {g.stream_target} for {g.stream_until - time.time():.1f} s")

    def offboard(self):
        self.start_stream()
        if self.r.random() < 0.7:
            self.g.wait(self.r.uniform(0.3, 1.0))
            self.g.command(A.MAV_CMD_DO_SET_MODE, [1, *MODES["OFFBOARD"]], "MODE OFFBOARD")

    def land_rtl(self):
        if self.r.random() < 0.5:
            self.g.command(A.MAV_CMD_NAV_LAND, [0, 0, 0, NAN, NAN, NAN, NAN], "NAV_LAND")
        else:
            self.g.command(A.MAV_CMD_NAV_RETURN_TO_LAUNCH, [], "NAV_RETURN_TO_LAUNCH")

    def land_and_wait(self):
        """NAV_LAND or RTL, then leave the flight alone until disarmed (or CALM s)."""
        if self.r.random() < 0.6:
            res = self.g.command(A.MAV_CMD_NAV_LAND, [0, 0, 0, NAN, NAN, NAN, NAN], "NAV_LAND (then wait)")
        else:
            res = self.g.command(A.MAV_CMD_NAV_RETURN_TO_LAUNCH, [], "NAV_RETURN_TO_LAUNCH (then wait)")
        if res == A.MAV_RESULT_ACCEPTED:
            self.calm_until = time.time() + self.CALM
            self.g.c["landings_waited"] += 1

    def mission_start(self):
        first = self.r.choice([0, 0, 1, NAN, 99, -1])
        self.g.command(A.MAV_CMD_MISSION_START, [first, 0], "MISSION_START")

    def reposition(self):
        r = self.r
        dn = r.uniform(-20, 20)
        lat = int((HOME_LAT + dn / 111320.0) * 1e7)
        lon = int(HOME_LON * 1e7)
        kind = r.choice(["on", "on", "off", "max", "nan"])
        if kind == "off":
            lon += int(r.uniform(50, 500) / 75000.0 * 1e7)
        if kind == "max":
            lat = lon = 2 ** 31 - 1
        alt = 488.0 + r.uniform(2, 20) if kind != "nan" else NAN
        self.g.command(A.MAV_CMD_DO_REPOSITION, [r.choice([-1, 3, NAN]), 1, 0, NAN], f"DO_REPOSITION({kind})",
                       use_int=True, xyz=(lat, lon, alt), frame=A.MAV_FRAME_GLOBAL)

    def set_mode_msg(self):
        name = self.r.choice(list(MODES))
        main, sub = MODES[name]
        base = self.r.choice([1, 1, 0, 81, 89])
        self.g.m.mav.set_mode_send(VEHICLE[0], base, (main << 16) | (sub << 24))
        self.g.c["set_mode_msgs"] += 1
        self.g.note(f"SET_MODE base {base} {name}")
        self.g.wait(0.2)

    # -- missions --
    def _record(self, kind, valid, res, items):
        g = self.g
        name = mission_result_name(res)
        g.mission_results[(kind, name)] += 1
        g.note(f"mission upload {kind} ({len(items)} items) -> {name}")
        if res == A.MAV_MISSION_ACCEPTED:
            g.c["missions_accepted"] += 1
        elif res is None:
            g.c["missions_no_answer"] += 1
        else:
            g.c["missions_refused"] += 1
        definite_refusal = res is not None and res not in (A.MAV_MISSION_ACCEPTED, A.MAV_MISSION_OPERATION_CANCELLED,
                                                             A.MAV_MISSION_DENIED)
        if valid and definite_refusal:
            g.mission_mismatch.append((time.time() - g.proxy.t0, kind, name, "valid plan refused"))
        if not valid and res == A.MAV_MISSION_ACCEPTED:
            g.mission_mismatch.append((time.time() - g.proxy.t0, kind, name, "invalid plan accepted"))
        if res == A.MAV_MISSION_ACCEPTED and valid:
            g.plan = [(it["command"]) for it in items]
        elif res is None and valid:
            g.plan = None  # it may have been stored and only the ACK lost
        elif res == A.MAV_MISSION_ACCEPTED:
            g.plan = None

    def upload_valid(self):
        g = self.g
        items = valid_mission(self.r)
        legacy = self.r.random() < 0.25
        try:
            res = mission_upload.upload(g.m, items, timeout=5.0, legacy=legacy, total=20.0, restart_cancelled=True)
        except Failure:
            res = None
        self._record("valid" + (" legacy" if legacy else ""), True, res, items)

    def upload_broken(self):
        kind, items, count, behaviour, legacy = broken_mission(self.r)
        g = self.g
        if legacy or (count is None and behaviour == "normal"):
            try:
                res = mission_upload.upload(g.m, items, timeout=5.0, legacy=legacy, total=8.0, restart_cancelled=False,
                                            restart_after=None if kind in ("unknown_item", "bad_frame") else 1.5)
            except Failure:
                res = None
        else:
            res = g.raw_upload(items, count=count, behaviour=behaviour, give_up=6.0)
        self._record(kind, False, res, items)
        if behaviour == "abort" and res is None:
            g.plan = g.plan  # unchanged: the daemon cancels on its own

    def upload_odd(self):
        """Uploads that are valid although the ground station misbehaves: wrong seq, out of order,
        MISSION_ITEM and MISSION_ITEM_INT mixed; and count 0 (clears)."""
        g = self.g
        kind = self.r.choice(["wrong_seq", "out_of_order", "mixed", "zero"])
        items = [] if kind == "zero" else valid_mission(self.r)
        res = None
        for _ in range(3):  # a cancel under loss: again
            res = g.raw_upload(items, behaviour="normal" if kind == "zero" else kind, give_up=6.0)
            if res != A.MAV_MISSION_OPERATION_CANCELLED:
                break
        self._record(kind, True, res, items)

    def download(self):
        g = self.g
        try:
            res, got = mission_upload.download(g.m, timeout=10.0, resend=0.3)
        except Failure:
            g.c["downloads_failed"] += 1
            g.note("mission download: timed out")
            return
        g.c["downloads"] += 1
        if got is None:
            g.note(f"mission download refused: {mission_result_name(res)}")
            return
        cmds = [it.command for it in got]
        g.note(f"mission download: {len(cmds)} items")
        if g.plan is not None and cmds != g.plan:
            g.mission_mismatch.append((time.time() - g.proxy.t0, "download", f"{len(cmds)} items",
                                       f"expected {len(g.plan)}: {g.plan} got {cmds}"))
        g.plan = cmds

    def clear(self):
        g = self.g
        t0 = time.time()
        res = None
        for _ in range(self.g.args.retries):
            g.m.mav.mission_clear_all_send(VEHICLE[0], VEHICLE[1], 0)
            g.wait(0.25)
            acks = g.mission_acks_since(t0)
            if acks:
                res = acks[-1][1].type
                break
        g.note(f"MISSION_CLEAR_ALL -> {mission_result_name(res)}")
        g.c["clears"] += 1
        g.plan = [] if res == A.MAV_MISSION_ACCEPTED else None

    def mission_misc(self):
        g, r = self.g, self.r
        k = r.choice(["set_current_cmd", "set_current_msg", "stray_item", "stray_ack", "bad_request"])
        if k == "set_current_cmd":
            g.command(A.MAV_CMD_DO_SET_MISSION_CURRENT, [r.choice([0, 1, 2, 50, NAN, -3])], "DO_SET_MISSION_CURRENT")
        elif k == "set_current_msg":
            g.m.mav.mission_set_current_send(VEHICLE[0], VEHICLE[1], r.randint(0, 20))
        elif k == "stray_item":
            send_item(g.m, item(r.randint(0, 5), A.MAV_CMD_NAV_WAYPOINT, x=3.0, z=-4.0), r.random() < 0.5)
        elif k == "stray_ack":
            g.m.mav.mission_ack_send(VEHICLE[0], VEHICLE[1], r.choice([0, 1, 13]), 0)
        else:
            g.m.mav.mission_request_int_send(VEHICLE[0], VEHICLE[1], r.randint(0, 2000), 0)
        g.note(f"mission {k}")
        g.wait(0.2)

    def fence(self):
        """A fence (mission_type 1) or rally (2) upload: UNSUPPORTED is a valid answer today; if
        the vehicle asks for items, a polygon / rally points are sent."""
        g, r = self.g, self.r
        mt = r.choice([1, 1, 2])
        n = r.randint(3, 6)
        if mt == 1:
            items = [item(i, A.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, frame=A.MAV_FRAME_GLOBAL, param1=n,
                          x=HOME_LAT + 1e-4 * math.cos(2 * math.pi * i / n), y=HOME_LON + 1e-4 * math.sin(2 * math.pi * i / n))
                     for i in range(n)]
        else:
            items = [item(i, A.MAV_CMD_NAV_RALLY_POINT, frame=A.MAV_FRAME_GLOBAL_RELATIVE_ALT, x=HOME_LAT, y=HOME_LON, z=10)
                     for i in range(n)]
        res = None
        for _ in range(4):
            res = g.raw_upload(items, mission_type=mt, give_up=1.5)
            if res is not None:
                break
        g.c["fence_uploads"] += 1
        g.mission_results[(f"mission_type {mt}", mission_result_name(res))] += 1
        g.note(f"mission_type {mt} upload ({n} items) -> {mission_result_name(res)}")

    # -- parameters --
    def param_valid(self):
        r = self.r
        name = r.choice(list(SAFE_PARAMS))
        spec = SAFE_PARAMS[name]
        cur = self.g.params.get(name)
        for _ in range(5):
            v = float(r.choice(spec)) if isinstance(spec, list) else round(r.uniform(*spec), 3)
            if cur is None or f32(v) != cur:
                break
        self.g.param_set(name, v, True)

    def param_bad(self):
        r = self.r
        if r.random() < 0.35:
            name = r.choice(list(SAFE_PARAMS) + ["MPC_TILTMAX", "CLF_ETA1"])
            v = r.choice([NAN, INF, -INF])
        else:
            name, v = r.choice(BAD_PARAMS)
        self.g.param_set(name, v, False)

    def param_unknown(self):
        self.g.param_set(self.r.choice(UNKNOWN_PARAMS), self.r.uniform(-10, 10), None)

    def param_read(self):
        g, r = self.g, self.r
        if r.random() < 0.2:
            g.m.mav.param_request_list_send(*VEHICLE)
            g.note("PARAM_REQUEST_LIST")
            g.wait(0.5)
        else:
            idx = r.choice([-1, 0, 5, 37, 38, 500])
            name = r.choice(list(SAFE_PARAMS) + ["NOPE"]) if idx == -1 else b""
            g.m.mav.param_request_read_send(VEHICLE[0], VEHICLE[1], name.encode() if isinstance(name, str) else name, idx)
            g.note(f"PARAM_REQUEST_READ {name!r} {idx}")
            g.wait(0.2)

    # -- commands --
    def intervals(self):
        r = self.r
        msg_id = r.choice([30, 31, 32, 33, 85, 147, 245, 1, 24, 242, 251, 42, 9999, 0, NAN, -1])
        if msg_id == 32:  # the soak reads plant time from LOCAL_POSITION_NED: keep it streaming
            us = r.choice([0, 20000, 100000, 500000])
        else:
            us = r.choice([-1, 0, 0, 1000, 20000, 100000, 500000, 1e7, NAN, -5])
        self.g.command(A.MAV_CMD_SET_MESSAGE_INTERVAL, [msg_id, us], "SET_MESSAGE_INTERVAL")

    def request_message(self):
        msg_id = self.r.choice([0, 148, 242, 32, 33, 1, 9999, 1e9, NAN, -1])
        self.g.command(A.MAV_CMD_REQUEST_MESSAGE, [msg_id], "REQUEST_MESSAGE")

    def unknown_command(self):
        r = self.r
        if r.random() < 0.5:
            cmd = r.choice(UNKNOWN_CMDS)
            self.g.command(cmd, [r.uniform(-10, 10) for _ in range(7)], f"unknown id {cmd}")
        else:
            cmd = r.choice(UNSUPPORTED_CMDS)
            self.g.command(cmd, [r.uniform(-10, 10) for _ in range(7)], f"unsupported {cmd}")

    def nan_command(self):
        r = self.r
        cmd = r.choice([A.MAV_CMD_COMPONENT_ARM_DISARM, A.MAV_CMD_DO_SET_MODE, A.MAV_CMD_NAV_TAKEOFF,
                        A.MAV_CMD_SET_MESSAGE_INTERVAL, A.MAV_CMD_DO_SET_HOME, A.MAV_CMD_MISSION_START,
                        A.MAV_CMD_DO_SET_MISSION_CURRENT, A.MAV_CMD_GET_HOME_POSITION])
        p = [r.choice([NAN, INF, -INF, 0.0, 1e38, -1e38]) for _ in range(7)]
        if cmd == A.MAV_CMD_COMPONENT_ARM_DISARM:
            p[0] = r.choice([NAN, INF, -INF])  # never a valid arm
        if cmd == A.MAV_CMD_DO_SET_HOME:
            p[0], p[4] = 0.0, NAN  # a point with a NaN latitude: refused (a valid one would move the plane)
        self.g.command(cmd, p, f"NaN/inf params {cmd}")

    def foreign_command(self):
        target = self.r.choice([(7, 1), (1, 42), (200, 0)])
        g = self.g
        for _ in range(3):
            msg = g.m.mav.command_long_encode(target[0], target[1], FOREIGN_CMD, 0, 1, 1500, 0, 0, 0, 0, 0)
            g.write(msg.pack(g.m.mav))
            g.wait(0.1)
        g.c["foreign_commands"] += 1
        g.note(f"command {FOREIGN_CMD} for {target} (must not be answered)")

    def v1_frame(self):
        r = self.r
        g = self.g
        if r.random() < 0.3:
            g.m.mav.heartbeat_send(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0, force_mavlink1=True)
            g.m.mav.param_request_read_send(VEHICLE[0], VEHICLE[1], b"COM_DL_LOSS_T", -1, force_mavlink1=True)
            g.note("MAVLink 1 HEARTBEAT and PARAM_REQUEST_READ")
            g.wait(0.2)
            return
        cmd = r.choice([(A.MAV_CMD_GET_HOME_POSITION, [], "v1 GET_HOME_POSITION"),
                        (A.MAV_CMD_REQUEST_MESSAGE, [148], "v1 REQUEST_MESSAGE"),
                        (A.MAV_CMD_DO_SET_MODE, [1, 4, 3], "v1 MODE AUTO.LOITER")])
        g.command(cmd[0], cmd[1], cmd[2], v1=True)

    def garbage(self):
        r = self.r
        g = self.g
        kind = r.choice(["random", "big", "magic", "truncated", "bad_crc", "unknown_id", "zeros"])
        if kind == "random":
            data = bytes(r.getrandbits(8) for _ in range(r.randint(1, 300)))
        elif kind == "big":
            data = bytes(r.getrandbits(8) for _ in range(r.randint(1500, 9000)))
        elif kind == "magic":
            data = bytes([r.choice([0xFD, 0xFE])]) + bytes(r.getrandbits(8) for _ in range(r.randint(0, 40)))
        elif kind in ("truncated", "bad_crc"):
            msg = g.m.mav.command_long_encode(1, 1, A.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            buf = bytearray(msg.pack(g.m.mav))
            if kind == "truncated":
                data = bytes(buf[:r.randint(1, len(buf) - 1)])
            else:
                i = r.randint(10, len(buf) - 1)
                buf[i] ^= 0x5A
                data = bytes(buf)
        elif kind == "unknown_id":
            payload = bytes(r.getrandbits(8) for _ in range(20))
            data = bytes([0xFD, len(payload), 0, 0, 0, 255, 190, 0x4E, 0x61, 0xBC]) + payload + b"\x12\x34"
        else:
            data = bytes(r.randint(1, 64))
        g.write(data)
        g.c["garbage"] += 1
        g.note(f"garbage {kind} ({len(data)} bytes)")
        g.wait(0.1)

    def two_in_one(self):
        """A datagram with a prefix (garbage without magic bytes, or a HEARTBEAT frame) and a command."""
        g, r = self.g, self.r
        if r.random() < 0.5:
            prefix = bytes(r.choice([b for b in range(256) if b not in (0xFD, 0xFE)]) for _ in range(r.randint(1, 40)))
        else:
            prefix = g.m.mav.heartbeat_encode(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(g.m.mav)
        g.command(A.MAV_CMD_GET_HOME_POSITION, [], "prefixed GET_HOME_POSITION", prefix=prefix)

    def idle(self):
        self.g.wait(self.r.uniform(0.2, 2.5))


# --------------------------------------------------------------------------------------------
# Running it
# --------------------------------------------------------------------------------------------
def plant_figures(csv_path):
    """(total plant s, s with thrust, s airborne) from planar-sim's --log-csv."""
    total = powered = air = 0.0
    first = last = None
    prev = None
    try:
        with open(csv_path) as f:
            header = f.readline().strip().split(",")
            ti, fi, li = header.index("t"), header.index("F"), header.index("landed")
            for line in f:
                p = line.split(",")
                if len(p) != len(header):
                    continue
                t = float(p[ti])
                if first is None:
                    first = t
                if prev is not None and t > prev:
                    dt = t - prev
                    if float(p[fi]) > 0.0:
                        powered += dt
                    if p[li].strip() == "0":
                        air += dt
                prev = last = t
    except (OSError, ValueError):
        return None
    if first is not None:
        total = last - first
    return total, powered, air


def median(v):
    v = sorted(v)
    if not v:
        return None
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def rss_summary(samples, duration, mb, pct):
    pts = [(t, d) for t, d, _, _ in samples if d is not None]
    q = duration / 4.0
    first = [d for t, d in pts if t < q]
    last = [d for t, d in pts if t >= 3 * q]
    out = {"samples": len(pts)}
    if not first or not last:
        out.update(ok=False, why="too few samples")
        return out
    f, l = median(first), median(last)
    limit = max(mb * 1024.0, pct / 100.0 * f)
    out.update(start_kib=pts[0][1], end_kib=pts[-1][1], max_kib=max(d for _, d in pts), min_kib=min(d for _, d in pts),
               first_quarter_median_kib=f, last_quarter_median_kib=l, growth_kib=l - f, limit_kib=limit,
               ok=(l - f) <= limit)
    return out


def rss_table(samples, duration):
    """Rows (label, daemon KiB, sim KiB, plant s): one per minute (every 5 s for runs under 2 minutes)."""
    step = 60.0 if duration >= 120 else 5.0
    rows = []
    mark = 0.0
    for s in samples:
        if s[0] >= mark - 1e-9:
            rows.append(s)
            mark = (math.floor(s[0] / step + 1e-9) + 1) * step
    if samples and rows[-1] is not samples[-1]:
        rows.append(samples[-1])
    return step, rows


def plot_rss(samples, path):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    t = [s[0] / 60.0 for s in samples]
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, [(s[1] or 0) / 1024.0 for s in samples], label="planar-offboard")
    ax.plot(t, [(s[2] or 0) / 1024.0 for s in samples], label="planar-sim", alpha=0.7)
    ax.set_xlabel("wall time (min)")
    ax.set_ylabel("VmRSS (MiB)")
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title("soak: resident set size")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, required=True, help="wall time of the random walk")
    ap.add_argument("--seed", type=int, default=None, help="random seed (default: from the clock; printed)")
    ap.add_argument("--loss", type=float, default=0.3, help="datagram loss each way (default 0.3)")
    ap.add_argument("--no-drops", action="store_true", help="no whole-link drops")
    ap.add_argument("--speed", type=float, default=5.0, help="planar-sim --speed (lockstep pace, x real time)")
    ap.add_argument("--bin-dir", default=os.path.join(ROOT, "target", "release"))
    ap.add_argument("--out", help="directory for summary.json, rss.csv, rss.png, actions.log, daemon.log, .tlog, plant CSV")
    ap.add_argument("--retries", type=int, default=20, help="tries per command / PARAM_SET (default 20)")
    ap.add_argument("--retry-interval", type=float, default=0.25)
    ap.add_argument("--rss-every", type=float, default=None, help="seconds between RSS samples (default 5; 1 under 2 min)")
    ap.add_argument("--rss-mb", type=float, default=2.0, help="allowed RSS growth, MiB (default 2)")
    ap.add_argument("--rss-pct", type=float, default=20.0, help="allowed RSS growth, %% of the first quarter (default 20)")
    ap.add_argument("--min-commands", type=int, default=0,
                    help="walk on past --minutes until this many commands were sent (at most 4x the time), so a "
                         "short soak on a loaded machine still covers what it should")
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    args = ap.parse_args(argv)
    seed = args.seed if args.seed is not None else int(time.time()) % 100000
    duration = args.minutes * 60.0
    rss_every = args.rss_every or (5.0 if duration >= 120 else 1.0)
    for b in ("planar-offboard", "planar-sim"):
        if not os.path.exists(os.path.join(args.bin_dir, b)):
            raise Failure(f"{b} not found in {args.bin_dir} (cargo build --release, or --bin-dir)")
    tmp = None
    if args.out:
        out = os.path.abspath(args.out)
        os.makedirs(out, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="soak-")
        out = tmp.name
    try:
        return run(args, seed, duration, rss_every, out)
    finally:
        if tmp is not None:
            tmp.cleanup()


def run(args, seed, duration, rss_every, out):
    rng = random.Random(seed)
    gcs_port, plant_port = free_udp_port(), free_udp_port()
    env = dict(os.environ, RUST_LOG=os.environ.get("RUST_LOG", "info"), RUST_BACKTRACE="1")
    csv = os.path.join(out, "plant.csv")
    daemon_log_path = os.path.join(out, "daemon.log")
    sim_log = open(os.path.join(out, "sim.log"), "w")
    daemon_log = open(daemon_log_path, "w")
    log = Log(os.path.join(out, "actions.log"), time.time())
    sim = subprocess.Popen([os.path.join(args.bin_dir, "planar-sim"), "--lockstep", "--speed", str(args.speed),
                            "--link", f"udpin:127.0.0.1:{plant_port}", "--log-csv", csv],
                           stdout=sim_log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    daemon = subprocess.Popen([os.path.join(args.bin_dir, "planar-offboard"), "run",
                               "--gcs", f"udpin:127.0.0.1:{gcs_port}", "--api", "off", "--plant", f"udpout:127.0.0.1:{plant_port}",
                               "--tlog", os.path.join(out, "soak.tlog"), "--params", os.path.join(out, "params.txt")],
                              stdout=daemon_log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    proxy = Proxy(gcs_port, args.loss, random.Random(seed + 1), log, drops=not args.no_drops,
                  first_drop=(min(8.0, duration / 4), min(20.0, duration / 2)))
    proxy.start()
    sampler = None
    failures = []
    final = None
    exit_code = None
    t_walk = None
    g = None
    try:
        g = Ground(proxy.port, proxy, rng, args, log)
        try:
            wait_vehicle(g.m, timeout=20)
            if g.m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=10) is None:
                raise Failure("no LOCAL_POSITION_NED from the vehicle (is planar-sim running?)")
            params = g.fetch_params()
        except Failure as e:
            daemon_log.flush()
            tail = open(daemon_log_path, errors="replace").read()[-1500:]
            raise Failure(f"{e} (daemon {'exited ' + str(daemon.poll()) if daemon.poll() is not None else 'running'}; "
                          f"its log ends:\n{tail})")
        proxy.known_params = set(params)
        g.note(f"seed {seed}: {len(params)} parameters; loss {args.loss} from now on")
        proxy.set_lossy()
        sampler = Sampler(daemon.pid, sim.pid, rss_every, proxy, time.time())
        sampler.start()
        walk = Walk(g, rng)
        t_walk = time.time()
        end = t_walk + duration
        hard_end = t_walk + 4 * duration
        last_check = 0.0
        while time.time() < end or (g.c["commands"] < args.min_commands and time.time() < hard_end):
            walk.step()
            if time.time() - last_check > 1.0:
                last_check = time.time()
                if daemon.poll() is not None:
                    failures.append(f"the daemon exited with status {daemon.returncode} during the soak")
                    break
                if sim.poll() is not None:
                    failures.append(f"planar-sim exited with status {sim.returncode} during the soak")
                    break
        g.stream_until = 0.0
        g.wait(Proxy.ACK_TIMEOUT + 0.5)  # let the last answers come (and the proxy time out the missing)
        if daemon.poll() is None:
            final = clean_round(g, proxy, rng)
    finally:
        if sampler is not None:
            sampler.running = False
            sampler.join(2)
            sampler.sample()
        proxy.stop()
        proxy.join(2)
        if daemon.poll() is None:
            daemon.send_signal(signal.SIGINT)
            try:
                exit_code = daemon.wait(10)
            except subprocess.TimeoutExpired:
                daemon.kill()
                daemon.wait()
                exit_code = "hung on SIGINT (killed)"
        else:
            exit_code = f"had exited ({daemon.returncode})"
        if sim.poll() is None:
            sim.send_signal(signal.SIGINT)
            try:
                sim.wait(5)
            except subprocess.TimeoutExpired:
                sim.kill()
                sim.wait()
        daemon_log.close()
        sim_log.close()
        log.close()
    walked = time.time() - (t_walk or time.time())
    return report(args, seed, duration, walked, out, g, proxy, sampler, failures, exit_code, csv, daemon_log_path,
                  final)


def clean_round(g, proxy, rng):
    """After the walk, on a clean link (no loss, no drops): a command, a valid upload, a download and a
    parameter read must all work at once: no protocol state left stuck. Returns what failed."""
    proxy.set_clean()
    g.wait(2.0)  # the mission protocol's own timeouts (1.5 s) run out
    bad = []
    if g.command(A.MAV_CMD_GET_HOME_POSITION, [], "final GET_HOME_POSITION", tries=3) != A.MAV_RESULT_ACCEPTED:
        bad.append("GET_HOME_POSITION not ACCEPTED")
    items = valid_mission(rng)
    try:
        res = mission_upload.upload(g.m, items, timeout=3.0, restart_after=None)
    except Failure as e:
        res = str(e)
    if res != A.MAV_MISSION_ACCEPTED:
        bad.append(f"valid upload: {mission_result_name(res) if not isinstance(res, str) else res}")
    else:
        try:
            res, got = mission_upload.download(g.m, timeout=3.0)
            if got is None or [it.command for it in got] != [it["command"] for it in items]:
                bad.append("download differs from the upload")
        except Failure as e:
            bad.append(f"download: {e}")
    g.param_values.clear()
    mark = time.time()
    g.m.mav.param_request_read_send(VEHICLE[0], VEHICLE[1], b"COM_DL_LOSS_T", -1)
    g.wait(1.0)
    if not any(t >= mark and n == "COM_DL_LOSS_T" for t, n, _ in g.param_values):
        bad.append("PARAM_REQUEST_READ unanswered")
    g.note(f"clean-link round: {'ok' if not bad else bad}")
    return bad


def report(args, seed, duration, walked, out, g, proxy, sampler, failures, exit_code, csv, daemon_log_path, final):
    text = open(daemon_log_path, errors="replace").read()
    panics = [line for line in text.splitlines() if "panicked" in line]
    log_levels = Counter(w for line in text.splitlines() for w in line.split()[1:2] if w in ("WARN", "ERROR"))
    checks = {}

    def check(name, ok, detail):
        checks[name] = {"ok": bool(ok), "detail": detail}

    check("daemon alive, no panic", not failures and not panics, "; ".join(failures + panics[:5]) or "ok")
    check("clean exit on SIGINT", exit_code == 0, f"exit status {exit_code}")
    check("clean link afterwards: command, upload, download, param read", final == [],
          "ok" if final == [] else ("not run" if final is None else "; ".join(final)))
    check("heartbeat never stops > 3 s", proxy.max_hb_gap <= 3.0, f"largest gap {proxy.max_hb_gap:.2f} s")
    check("plant time never stalls > 10 s", proxy.max_plant_stall <= 10.0, f"largest stall {proxy.max_plant_stall:.2f} s")
    du = proxy.delivered_unanswered
    by_cmd = Counter(c for _, c, _ in du)
    check("every command that reached the daemon answered", not du,
          f"{len(du)} unanswered" + (f", by command id: {dict(by_cmd)}; first: {du[:3]}" if du else ""))
    live = [u for u in g.unanswered if u[3]]
    check(f"every command on a live link answered within {args.retries} tries", not live,
          f"{len(live)} unanswered on a live link" + (f": {Counter(u[1] for u in live)}" if live else ""))
    check("commands for other targets not answered", proxy.foreign_answered == 0,
          f"{proxy.foreign_delivered} delivered, {proxy.foreign_answered} answered")
    check("never armed without an arm request", not proxy.arm_violations,
          f"{len(proxy.arm_violations)} violations" +
          (": " + "; ".join(f"at {t - proxy.t0:.1f} s ({how}), last arm request {a - proxy.t0:.1f} s, last seen disarmed {d - proxy.t0:.1f} s"
                            for t, how, a, d in proxy.arm_violations[:5]) if proxy.arm_violations else ""))
    pu = proxy.param_unanswered
    check("every PARAM_SET answered, valid taken, invalid refused", not pu and not g.param_mismatch,
          f"{len(pu)} unanswered, {len(g.param_mismatch)} unexpected" +
          (f": {pu[:3]} {g.param_mismatch[:3]}" if pu or g.param_mismatch else ""))
    check("missions: valid accepted, invalid refused, downloads match", not g.mission_mismatch,
          f"{len(g.mission_mismatch)} unexpected" + (f": {g.mission_mismatch[:3]}" if g.mission_mismatch else ""))
    samples = sampler.samples if sampler else []
    rss = rss_summary(samples, walked, args.rss_mb, args.rss_pct)
    check("RSS flat", rss.get("ok"),
          (f"first-quarter median {rss['first_quarter_median_kib'] / 1024:.2f} MiB, last-quarter "
           f"{rss['last_quarter_median_kib'] / 1024:.2f} MiB, growth {rss['growth_kib']:.0f} KiB "
           f"(limit {rss['limit_kib']:.0f} KiB)") if "growth_kib" in rss else rss.get("why", ""))
    plant = plant_figures(csv)
    c = g.c
    lat = sorted(proxy.ack_latency)
    figures = {
        "seed": seed, "minutes": round(walked / 60.0, 2), "loss": args.loss, "speed": args.speed,
        "commands_sent": c["commands"], "commands_acked": c["acked"], "acked_first_try": c["acked_first_try"],
        "unanswered_live": c["unanswered_live"], "unanswered_during_drops": c["unanswered_drop"],
        "commands_delivered_unanswered": len(du), "delivered_unanswered_by_cmd": dict(by_cmd),
        "ack_latency_ms_median": round(1000 * median(lat), 2) if lat else None,
        "ack_latency_ms_max": round(1000 * lat[-1], 2) if lat else None,
        "arms_requested": c["arms_requested"], "disarms_requested": c["disarms_requested"], "arms": proxy.arms,
        "flights": proxy.flights, "max_altitude_m": round(proxy.max_alt, 1),
        "missions_accepted": c["missions_accepted"], "missions_refused": c["missions_refused"],
        "missions_no_answer": c["missions_no_answer"], "downloads": c["downloads"],
        "downloads_failed": c["downloads_failed"], "clears": c["clears"], "fence_rally_uploads": c["fence_uploads"],
        "param_sets": c["param_sets"], "params_taken": c["param_taken"], "params_refused": c["param_refused"],
        "params_unknown_names": c["param_unknown"], "param_unanswered_live": c["param_unanswered_live"],
        "param_unanswered_during_drops": c["param_unanswered_drop"],
        "setpoint_streams": c["streams"], "setpoints": c["setpoints"], "set_mode_msgs": c["set_mode_msgs"],
        "garbage_datagrams": c["garbage"], "foreign_commands": c["foreign_commands"],
        "link_drops": proxy.stats["link_drops"],
        "datagrams": {k: v for k, v in proxy.stats.items() if k != "link_drops"},
        "plant_s_total": round(plant[0], 1) if plant else None,
        "plant_s_powered": round(plant[1], 1) if plant else None,
        "plant_s_airborne": round(plant[2], 1) if plant else None,
        "modes_seen": dict(proxy.modes_seen),
        "daemon_log_warn_error": dict(log_levels),
        "statustext": dict(proxy.statustext.most_common(25)),
        "command_results": {f"{k[0]} -> {k[1]}": v for k, v in sorted(g.results.items())},
        "mission_results": {f"{k[0]} -> {k[1]}": v for k, v in sorted(g.mission_results.items())},
        "rss": rss,
    }
    step, rows = rss_table(samples, walked)
    summary = {"ok": all(v["ok"] for v in checks.values()), "checks": checks, "figures": figures,
               "rss_curve": [{"t_s": round(t, 1), "daemon_kib": d, "sim_kib": s, "plant_s": p} for t, d, s, p in samples]}
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1, default=str)
    with open(os.path.join(out, "rss.csv"), "w") as f:
        f.write("t_s,daemon_kib,sim_kib,plant_s\n")
        for t, d, s, p in samples:
            f.write(f"{t:.1f},{d},{s},{p}\n")
    png = args.out and plot_rss(samples, os.path.join(out, "rss.png"))
    if args.json:
        print(json.dumps({k: v for k, v in summary.items() if k != "rss_curve"}, default=str))
    else:
        f = figures
        print(f"soak: {f['minutes']} min, seed {seed}, loss {args.loss:.0%} each way, {f['link_drops']} link drops, "
              f"lockstep at {args.speed}x")
        print(f"commands: {f['commands_sent']} sent, {f['commands_acked']} acked ({f['acked_first_try']} at the first try), "
              f"{f['unanswered_live']} unanswered on a live link, {f['unanswered_during_drops']} during link drops; "
              f"{f['commands_delivered_unanswered']} reached the daemon and were never answered"
              + (f" {f['delivered_unanswered_by_cmd']}" if f['delivered_unanswered_by_cmd'] else ""))
        print(f"ACK latency at the proxy: median {f['ack_latency_ms_median']} ms, max {f['ack_latency_ms_max']} ms")
        print(f"arming: {f['arms_requested']} arms requested, {f['arms']} arms, {f['flights']} flights "
              f"(max altitude {f['max_altitude_m']} m), {f['disarms_requested']} disarms requested")
        print(f"missions: {f['missions_accepted']} accepted, {f['missions_refused']} refused, {f['missions_no_answer']} "
              f"unanswered uploads; {f['downloads']} downloads ({f['downloads_failed']} timed out), {f['clears']} clears, "
              f"{f['fence_rally_uploads']} fence/rally uploads")
        print(f"params: {f['param_sets']} sets, {f['params_taken']} taken, {f['params_refused']} refused, "
              f"{f['params_unknown_names']} unknown names, {f['param_unanswered_live']} unanswered on a live link")
        print(f"other: {f['setpoint_streams']} setpoint streams ({f['setpoints']} setpoints), {f['set_mode_msgs']} SET_MODE, "
              f"{f['garbage_datagrams']} garbage datagrams, {f['foreign_commands']} commands for other targets")
        if plant:
            print(f"plant: {plant[0]:.0f} s of plant time, {plant[1]:.0f} s with thrust, {plant[2]:.0f} s airborne")
        print(f"RSS (VmRSS, MiB), every {step:.0f} s:" if step < 60 else "RSS (VmRSS, MiB) by minute:")
        print(f"{'min' if step >= 60 else 's':>6} {'daemon':>8} {'sim':>8} {'plant s':>9}")
        for t, d, s, p in rows:
            lab = f"{t / 60:.1f}" if step >= 60 else f"{t:.0f}"
            print(f"{lab:>6} {(d or 0) / 1024:8.2f} {(s or 0) / 1024:8.2f} {p if p is not None else float('nan'):9.1f}")
        if "max_kib" in rss:
            print(f"daemon RSS: start {rss['start_kib'] / 1024:.2f}, end {rss['end_kib'] / 1024:.2f}, "
                  f"max {rss['max_kib'] / 1024:.2f} MiB")
        for name, v in checks.items():
            print(f"{'PASS' if v['ok'] else 'FAIL'}  {name}: {v['detail']}")
        if png:
            print(f"RSS plot: {os.path.join(out, 'rss.png')}")
        if args.out:
            print(f"details: {out}/summary.json, actions.log, daemon.log")
    return 0 if summary["ok"] else 1


if __name__ == "__main__":
    run_main(main)
