#!/usr/bin/env python3
"""Plot a flight to PNG: a .tlog (LOCAL_POSITION_NED, ATTITUDE, HIL_ACTUATOR_CONTROLS)
or a CSV written by planar-offboard / planar-sim (columns t,x,y,theta,...,F,M).
Panels: path in the vertical plane, states over time, inputs over time."""
import argparse
import csv
import os
import sys

os.environ.setdefault("MAVLINK20", "1")


def from_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "t" not in rows[0]:
        raise SystemExit(f"error: {path}: not a flight CSV (no column t)")
    col = lambda k: [float(r[k]) for r in rows] if k in rows[0] else None  # noqa: E731
    return dict(t=col("t"), x=col("x"), y=col("y"), theta=col("theta"), F=col("F"), M=col("M"))


def from_tlog(path):
    from pymavlink import mavutil
    m = mavutil.mavlink_connection(path, dialect="common")
    d = dict(t=[], x=[], y=[], theta=[], F=[], M=[], ti=[])
    pitch = 0.0
    while True:
        msg = m.recv_match(type=["LOCAL_POSITION_NED", "ATTITUDE", "HIL_ACTUATOR_CONTROLS"])
        if msg is None:
            break
        if msg.get_type() == "ATTITUDE":
            pitch = msg.pitch
        elif msg.get_type() == "LOCAL_POSITION_NED":
            d["t"].append(msg.time_boot_ms / 1000.0)
            d["x"].append(msg.x)
            d["y"].append(-msg.z)
            d["theta"].append(-pitch)
        else:
            d["ti"].append(msg.time_usec / 1e6)
            d["F"].append(msg.controls[3] * 40.0)
            d["M"].append(-msg.controls[1] * 20.0)
    if not d["t"]:
        raise SystemExit(f"error: {path}: no LOCAL_POSITION_NED in the log")
    return d


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("log", help=".tlog or .csv")
    ap.add_argument("-o", "--out", default=None, help="PNG path (default: LOG with .png)")
    args = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    d = from_tlog(args.log) if args.log.endswith(".tlog") else from_csv(args.log)
    out = args.out or os.path.splitext(args.log)[0] + ".png"
    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    ax[0][0].plot(d["x"], d["y"])
    ax[0][0].set_xlabel("x (m)"); ax[0][0].set_ylabel("y (m)"); ax[0][0].set_aspect("equal", "datalim"); ax[0][0].set_title("path")
    ax[0][1].plot(d["t"], d["x"], label="x"); ax[0][1].plot(d["t"], d["y"], label="y")
    ax[0][1].set_xlabel("t (s)"); ax[0][1].set_ylabel("m"); ax[0][1].legend(); ax[0][1].set_title("position")
    ax[1][0].plot(d["t"], d["theta"]); ax[1][0].set_xlabel("t (s)"); ax[1][0].set_ylabel("theta (rad)"); ax[1][0].set_title("pitch")
    ti = d.get("ti") or d["t"]
    if d["F"]:
        ax[1][1].plot(ti, d["F"], label="F (N)"); ax[1][1].plot(ti, d["M"], label="M (N·m)"); ax[1][1].legend()
    ax[1][1].set_xlabel("t (s)"); ax[1][1].set_title("inputs")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
