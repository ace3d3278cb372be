#!/usr/bin/env python3
"""Draw a flight from its ULog alone (docs/ULOG.md): the path flown over the
reference, the tracking error, the inputs, the CLF values with their
decrease bounds, and which rows were active. Reads the controller's own
topic clf_qp_status (every control step) with pyulog.

    .venv/bin/python scripts/plot_ulog.py FLIGHT.ulg [--out DIR]

Writes DIR/NAME.png (DIR defaults to the log's own directory).
"""
import argparse
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pyulog import ULog  # noqa: E402

import mavcommon  # noqa: E402


def topic(u, name):
    for d in u.data_list:
        if d.name == name:
            return d.data
    raise mavcommon.Failure(f"{name}: not in the log (a planar-offboard .ulg has it)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("ulg")
    ap.add_argument("--out", help="output directory (default: the log's)")
    a = ap.parse_args()
    try:
        u = ULog(a.ulg)
    except Exception as e:  # pyulog raises plain exceptions for a file that is not ULog
        raise mavcommon.Failure(f"{a.ulg}: cannot read as ULog: {e}")
    s = topic(u, "clf_qp_status")
    t = (s["timestamp"] - s["timestamp"][0]) * 1e-6
    px, py = s["position[0]"], s["position[1]"]
    rx, ry = s["ref_position[0]"], s["ref_position[1]"]
    err = np.hypot(px - rx, py - ry)

    fig = plt.figure(figsize=(11, 13))
    g = fig.add_gridspec(5, 1, height_ratios=[2.2, 1, 1, 1, 0.8])
    ax = fig.add_subplot(g[0])
    ax.plot(rx, ry, "--", color="0.5", label="reference")
    ax.plot(px, py, color="C0", label="flown")
    ax.set_xlabel("x north (m)")
    ax.set_ylabel("altitude (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best")
    ax.set_title(os.path.basename(a.ulg))

    ax = fig.add_subplot(g[1])
    ax.plot(t, err * 1000, color="C0")
    ax.set_ylabel("tracking error (mm)")

    ax = fig.add_subplot(g[2])
    ax.plot(t, s["thrust"], color="C1", label="thrust F (N)")
    ax2 = ax.twinx()
    ax2.plot(t, s["torque"], color="C2", label="torque M (N·m)")
    ax.set_ylabel("thrust F (N)", color="C1")
    ax2.set_ylabel("torque M (N·m)", color="C2")

    ax = fig.add_subplot(g[3])
    tiny = 1e-12
    ax.semilogy(t, np.maximum(s["v_pos"], tiny), color="C0", label="V position")
    ax.semilogy(t, np.maximum(s["v_att"], tiny), color="C3", label="V attitude")
    ax.semilogy(t, np.maximum(-s["v_pos_dot_bound"], tiny), ":", color="C0", label="−V̇ bound, position (η₁V)")
    ax.semilogy(t, np.maximum(-s["v_att_dot_bound"], tiny), ":", color="C3", label="−V̇ bound, attitude (η₂V − δ)")
    ax.set_ylabel("CLF values")
    ax.legend(loc="upper right", fontsize=8)

    ax = fig.add_subplot(g[4])
    rows = [("position row", "position_active"), ("attitude row", "attitude_active"),
            ("barrier row", "barrier_active"), ("limit", "limited")]
    for k, (label, field) in enumerate(rows):
        on = s[field].astype(float)
        ax.fill_between(t, k, k + 0.8 * on, step="post", color=f"C{k}", linewidth=0)
    ax.set_yticks([k + 0.4 for k in range(len(rows))])
    ax.set_yticklabels([r[0] for r in rows])
    ax.set_ylim(0, len(rows))
    ax.set_xlabel("plant time since the log's start (s)")
    ax.set_ylabel("active")

    fig.tight_layout()
    out = a.out or os.path.dirname(os.path.abspath(a.ulg))
    os.makedirs(out, exist_ok=True)
    png = os.path.join(out, os.path.splitext(os.path.basename(a.ulg))[0] + ".png")
    fig.savefig(png, dpi=90)
    print(f"wrote {png}")


if __name__ == "__main__":
    mavcommon.run_main(main)
