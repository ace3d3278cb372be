#!/usr/bin/env python3
"""Lockstep speed of two processes over loopback UDP (or, with --px4-api,
PX4's simulator API over TCP), as a user runs them.

Starts `planar-sim --lockstep --speed 0` and `planar-offboard run --mission
FILE` (release binaries), arms and starts the mission from pymavlink, and
measures plant seconds per wall second over the whole flight, arm to
disarm (the mission's loop is flown --repeats times so that it lasts a few
hundred plant seconds). Prints one table (--json: one
object). Build first: `cargo build --release`.

One lockstep step is one state datagram out and one setpoint datagram back,
so a step costs at least one loopback UDP round trip plus the control step;
`scripts/bench_latency.py` measures that round trip (a bare rust-mavlink
echo) and the daemon's own latency.
"""
import argparse
import json
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mavcommon import Failure, command, connect, free_udp_port, mavutil, run_main, wait_vehicle  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def long_mission(src, repeats, path):
    """`src` (QGC WPL 110) with a DO_JUMP back to item 1, `repeats` times,
    before its last item: the flight lasts long enough to time."""
    lines = [l for l in open(src).read().splitlines() if l.strip()]
    head, items = lines[0], [l.split("\t") for l in lines[1:]]
    last = items.pop()
    items.append([str(len(items)), "0", "2", "177", "1", str(repeats), "0", "0", "0", "0", "0", "1"])
    last[0] = str(len(items))
    items.append(last)
    with open(path, "w") as f:
        f.write(head + "\n" + "\n".join("\t".join(i) for i in items) + "\n")


def run(args, mission, csv):
    bindir = args.bin_dir
    gcs_port, plant_port = free_udp_port(), free_udp_port()
    env = dict(os.environ, RUST_LOG="warn")
    if args.px4_api:
        # PX4's simulator API: planar-sim a TCP server, the daemon connecting (as PX4 to Gazebo)
        sim_link, plant_link = f"tcpin:127.0.0.1:{plant_port}", f"tcp:127.0.0.1:{plant_port}"
    else:
        sim_link, plant_link = f"udpin:127.0.0.1:{plant_port}", f"udpout:127.0.0.1:{plant_port}"
    sim = subprocess.Popen([os.path.join(bindir, "planar-sim"), "--lockstep", "--speed", "0",
                            "--link", sim_link, "--log-csv", csv] + (["--px4-api"] if args.px4_api else []), env=env)
    daemon = subprocess.Popen([os.path.join(bindir, "planar-offboard"), "run", "--mission", mission,
                               "--gcs", f"udpin:127.0.0.1:{gcs_port}", "--api", "off",
                               "--plant", plant_link], env=env)
    try:
        m = connect(f"udpout:127.0.0.1:{gcs_port}")
        wait_vehicle(m, timeout=20)
        if m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=10) is None:
            raise Failure("no position from the vehicle")
        # Wall time from the ARM command to the STATUSTEXT "Disarmed" (sent
        # at once, not on a wall-clock stream); plant time of the same span
        # from the plant's own record: from the first step with thrust to
        # the last.
        t_arm = time.perf_counter()
        if command(m, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
            raise Failure("arming refused")
        if command(m, mavutil.mavlink.MAV_CMD_MISSION_START, 0, 0) != 0:
            raise Failure("mission start refused")
        while True:
            msg = m.recv_match(type="STATUSTEXT", blocking=True, timeout=args.timeout)
            if msg is None:
                raise Failure(f"the vehicle did not land and disarm within {args.timeout} s")
            if msg.text.startswith("Disarmed"):
                t_end = time.perf_counter()
                break
    finally:
        for p in (daemon, sim):
            p.terminate()
        for p in (daemon, sim):
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
    rows = [l.split(",") for l in open(csv).read().splitlines()[1:]]
    header = open(csv).readline().strip().split(",")
    ti, fi = header.index("t"), header.index("F")
    powered = [float(r[ti]) for r in rows if float(r[fi]) > 0.0]
    if not powered:
        raise Failure("the plant never saw thrust")
    plant = powered[-1] - powered[0]
    wall = t_end - t_arm
    return {"plant_s": round(plant, 2), "wall_s": round(wall, 3), "rate": round(plant / wall, 1),
            "wall_per_step_us": round(wall / (plant / args.dt) * 1e6, 1)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", default=os.path.join(ROOT, "examples", "circle.waypoints"))
    ap.add_argument("--bin-dir", default=os.path.join(ROOT, "target", "release"))
    ap.add_argument("--repeats", type=int, default=8, help="laps of the mission's loop (DO_JUMP back to item 1)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--dt", type=float, default=0.01, help="the plant's step (planar-sim --rate 100)")
    ap.add_argument("--px4-api", action="store_true",
                    help="through PX4's simulator API over TCP (planar-sim --px4-api) instead of the plant protocol")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    import tempfile
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        mission = os.path.join(tmp, "long.waypoints")
        long_mission(args.mission, args.repeats, mission)
        for k in range(args.runs):
            results.append(run(args, mission, os.path.join(tmp, f"plant{k}.csv")))
    rates = sorted(r["rate"] for r in results)
    out = {"runs": results, "median_rate": rates[len(rates) // 2]}
    if args.json:
        print(json.dumps(out))
    else:
        how = "PX4's simulator API over loopback TCP" if args.px4_api else "loopback UDP"
        print(f"lockstep, 2 processes over {how}, {args.mission} (loop x{args.repeats + 1})")
        print(f"{'run':>4} {'plant s':>9} {'wall s':>8} {'x real time':>12} {'wall/step (us)':>15}")
        for i, r in enumerate(results):
            print(f"{i:>4} {r['plant_s']:>9} {r['wall_s']:>8} {r['rate']:>12} {r['wall_per_step_us']:>15}")
        print(f"median: {out['median_rate']} x real time")
    return 0


if __name__ == "__main__":
    run_main(main)
