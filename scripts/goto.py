#!/usr/bin/env python3
"""Fly the vehicle to one point or a list of points in OFFBOARD mode.

Connects as a ground station, waits for the vehicle, arms, streams position
targets at 20 Hz, switches to OFFBOARD, and exits 0 when every point was
reached within the tolerance (non-zero with a message on failure/timeout).
Points are planar: X,ALT (m; X = north, ALT = up)."""
import argparse
import math
import sys
import time

from mavcommon import PX4_OFFBOARD, Failure, command, connect, fail, mavutil, position_target, wait_vehicle


def parse_point(s):
    try:
        x, alt = (float(v) for v in s.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"point `{s}`: expected X,ALT")
    if not (math.isfinite(x) and math.isfinite(alt)):
        raise argparse.ArgumentTypeError(f"point `{s}`: not finite")
    return x, alt


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("points", nargs="+", type=parse_point, help="X,ALT points to visit in order")
    ap.add_argument("--connect", default="udpin:0.0.0.0:14540",
                    help="pymavlink address of the vehicle (default: the API link of instance 0, as PX4 SITL)")
    ap.add_argument("--tolerance", type=float, default=0.05, help="reach radius (m)")
    ap.add_argument("--settle", type=float, default=0.5, help="seconds within the tolerance that count as reached")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per point")
    args = ap.parse_args(argv)
    m = connect(args.connect)
    try:
        wait_vehicle(m)
        # The vehicle is ready to arm once it reports a position (its plant is up).
        deadline = time.time() + 15.0
        while m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5) is None:
            if time.time() > deadline:
                raise Failure("the vehicle reports no position (is its plant running?)")
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        m.mav.command_long_send(m.target_system, m.target_component, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 32, 20000, 0, 0, 0, 0, 0)
        r = command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if r != mavutil.mavlink.MAV_RESULT_ACCEPTED:
            raise Failure(f"arming refused (MAV_RESULT {r})")
        print("armed")
        for _ in range(10):
            position_target(m, *args.points[0])
            time.sleep(0.05)
        r = command(m, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 6)
        if r != mavutil.mavlink.MAV_RESULT_ACCEPTED:
            raise Failure(f"OFFBOARD refused (MAV_RESULT {r})")
        print("OFFBOARD")
        for (x, alt) in args.points:
            deadline = time.time() + args.timeout
            within = None
            last_print = 0
            while True:
                if time.time() > deadline:
                    raise Failure(f"({x}, {alt}) not reached within {args.timeout:.0f} s")
                position_target(m, x, alt)
                msg = m.recv_match(type=["LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True, timeout=0.05)
                if msg is not None and msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1 and msg.custom_mode != PX4_OFFBOARD:
                    raise Failure("the vehicle left OFFBOARD")
                if msg is None or msg.get_type() != "LOCAL_POSITION_NED":
                    continue
                err = math.hypot(msg.x - x, -msg.z - alt)
                now = time.time()
                if now - last_print > 0.5:
                    print(f"  to ({x:.2f}, {alt:.2f}): at ({msg.x:.3f}, {-msg.z:.3f}), error {err:.3f} m")
                    last_print = now
                if err <= args.tolerance:
                    within = within or now
                    if now - within >= args.settle:
                        print(f"reached ({x:.2f}, {alt:.2f}): error {err:.4f} m")
                        break
                else:
                    within = None
        return 0
    except Failure as e:
        fail(str(e))


if __name__ == "__main__":
    sys.exit(main())
