#!/usr/bin/env python3
"""A planar quadrotor plant written with pymavlink: the "pymavlink-driven
harness" of the product, a stand-in for planar-sim that the daemon must not
be able to tell apart.

Integrates the same model (x'' = F sin(th)/m, y'' = F cos(th)/m - g,
th'' = M/J) with classical RK4 in plain Python, control held over each step;
rests on the ground at y = 0. Listens like planar-sim (udpin:127.0.0.1:4560),
sends HEARTBEAT (its own ids) and ODOMETRY (or, with --legacy-state,
LOCAL_POSITION_NED + ATTITUDE) every step, applies HIL_ACTUATOR_CONTROLS
(group 0: pitch torque -1..1 = -M/M_MAX, thrust 0..1 = F/F_MAX). Lockstep
(default): one step per answered state. --realtime: wall-clock steps, motors
cut after 0.5 s without a setpoint."""
import argparse
import math
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

M, J, G, F_MAX, M_MAX = 1.0, 0.25, 9.81, 40.0, 20.0
SYSID, COMPID = 1, 160


def deriv(s, f, tq):
    x, y, th, vx, vy, w = s
    return [vx, vy, w, f * math.sin(th) / M, f * math.cos(th) / M - G, tq / J]


def rk4(s, f, tq, h):
    k1 = deriv(s, f, tq)
    k2 = deriv([a + 0.5 * h * b for a, b in zip(s, k1)], f, tq)
    k3 = deriv([a + 0.5 * h * b for a, b in zip(s, k2)], f, tq)
    k4 = deriv([a + h * b for a, b in zip(s, k3)], f, tq)
    return [a + h / 6.0 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(s, k1, k2, k3, k4)]


def ground(s, f):
    if s[1] <= 0.0:
        lift = f * math.cos(s[2]) - M * G
        s[1] = 0.0
        if s[4] < 0.0 or lift <= 0.0:
            s[2] = s[3] = s[4] = s[5] = 0.0
    return s


def send_state(m, s, t_usec, legacy):
    x, y, th, vx, vy, w = s
    pitch = -th
    if legacy:
        m.mav.attitude_send(t_usec // 1000, 0.0, pitch, 0.0, 0.0, -w, 0.0)
        m.mav.local_position_ned_send(t_usec // 1000, x, 0.0, -y, vx, 0.0, -vy)
    else:
        c, sn = math.cos(pitch), math.sin(pitch)
        vn, vd = vx, -vy
        vbx, vbz = c * vn - sn * vd, sn * vn + c * vd  # body FRD velocity
        q = [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]
        nan = [float("nan")] * 21
        m.mav.odometry_send(t_usec, mavutil.mavlink.MAV_FRAME_LOCAL_NED, mavutil.mavlink.MAV_FRAME_BODY_FRD,
                            x, 0.0, -y, q, vbx, 0.0, vbz, 0.0, -w, 0.0, nan, nan, 0, 1, 100)


def controls_to_input(c):
    def val(i):
        v = c[i] if i < len(c) else 0.0
        return v if math.isfinite(v) else 0.0
    return min(max(val(3), 0.0), 1.0) * F_MAX, -min(max(val(1), -1.0), 1.0) * M_MAX


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--link", default="udpin:127.0.0.1:4560", help="pymavlink address to serve the plant on")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="advance one step per answered state (default)")
    mode.add_argument("--realtime", action="store_true", help="step on the wall clock")
    ap.add_argument("--rate", type=float, default=100.0, help="steps per second")
    ap.add_argument("--x0", type=float, default=0.0)
    ap.add_argument("--y0", type=float, default=0.0)
    ap.add_argument("--theta0", type=float, default=0.0)
    ap.add_argument("--legacy-state", action="store_true", help="send LOCAL_POSITION_NED + ATTITUDE instead of ODOMETRY")
    ap.add_argument("--duration", type=float, default=0.0, help="stop after this much plant time (s); 0 = run until killed")
    args = ap.parse_args(argv)
    if not (1.0 <= args.rate <= 2000.0):
        print("error: --rate must be in [1, 2000]", file=sys.stderr)
        return 2
    h = 1.0 / args.rate
    m = mavutil.mavlink_connection(args.link, source_system=SYSID, source_component=COMPID, dialect="common")
    s = ground([args.x0, args.y0, args.theta0, 0.0, 0.0, 0.0], 0.0)
    f, tq = 0.0, 0.0
    t_usec = 0
    step_usec = int(round(h * 1e6))
    last_hb = 0.0
    last_sp = time.time()
    print(f"harness plant on {args.link}, {'real time' if args.realtime else 'lockstep'}, {args.rate:g} Hz", file=sys.stderr)
    # udpin learns its peer from the first datagram: wait for the daemon's heartbeat.
    while m.recv_match(blocking=True, timeout=1.0) is None:
        pass
    next_wall = time.time()
    while args.duration <= 0.0 or t_usec * 1e-6 < args.duration:
        now = time.time()
        if now - last_hb >= 1.0:
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GENERIC, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavutil.mavlink.MAV_STATE_ACTIVE)
            last_hb = now
        send_state(m, s, t_usec, args.legacy_state)
        if args.realtime:
            next_wall += h
            while True:
                msg = m.recv_match(type=["HIL_ACTUATOR_CONTROLS", "SET_ACTUATOR_CONTROL_TARGET"], blocking=True,
                                   timeout=max(0.0, next_wall - time.time()))
                if msg is None:
                    break
                f, tq = controls_to_input(msg.controls)
                last_sp = time.time()
            if time.time() - last_sp > 0.5:
                f, tq = 0.0, 0.0
        else:
            resend = time.time() + 0.1
            while True:
                msg = m.recv_match(type=["HIL_ACTUATOR_CONTROLS", "SET_ACTUATOR_CONTROL_TARGET"], blocking=True, timeout=0.1)
                if msg is not None:
                    f, tq = controls_to_input(msg.controls)
                    if msg.time_usec == t_usec:
                        break
                if time.time() > resend:
                    send_state(m, s, t_usec, args.legacy_state)
                    resend = time.time() + 0.1
        s = ground(rk4(s, f, tq, h), f)
        t_usec += step_usec
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        sys.exit(0)
