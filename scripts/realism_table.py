#!/usr/bin/env python3
"""The README's realism table: the paper's circle and p2p under each plant
realism knob alone and all together, next to the ideal plant.

    scripts/realism_table.py [--bin target/release/planar-offboard]

Each row runs `planar-offboard experiment SCENARIO ... --json` twice: with
the controller told the delay and the rotor lag (EST_DELAY, MOT_TAU; the
default of `experiment`) and with `--unmodelled`. Mass and inertia errors
are never told: the default learns the thrust effectiveness (EST_THR_L = 3),
the rows say what adapting nothing or the torque too (EST_TRQ_L = 3) gives.
Prints a Markdown table.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

KNOBS = [
    ("ideal plant", []),
    ("mass ×1.3", ["--mismatch", "mass=1.3"]),
    ("mass ×0.7", ["--mismatch", "mass=0.7"]),
    ("inertia ×1.3", ["--mismatch", "inertia=1.3"]),
    ("inertia ×0.7", ["--mismatch", "inertia=0.7"]),
    ("delay 20 ms", ["--delay", "0.02"]),
    ("rotor lag 30 ms", ["--motor-tau", "0.03"]),
    ("noise (default) + wind (1, 0) N", ["--noise", "--wind", "1,0", "--seed", "0"]),
    ("all: mass ×1.3, inertia ×1.3, delay 20 ms, lag 30 ms, noise, wind",
     ["--mismatch", "mass=1.3,inertia=1.3", "--delay", "0.02", "--motor-tau", "0.03", "--noise", "--wind", "1,0", "--seed", "0"]),
    ("all, mass ×0.7", ["--mismatch", "mass=0.7,inertia=1.3", "--delay", "0.02", "--motor-tau", "0.03", "--noise", "--wind", "1,0", "--seed", "0"]),
]


def run(bin_path, scenario, args, config=None):
    with tempfile.TemporaryDirectory() as out:
        cmd = [bin_path, "experiment", scenario, *args, "--json", "--out", out]
        if config:
            cmd += ["--config", config]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            sys.exit(f"{' '.join(cmd)} failed: {p.stderr.strip()}")
        return json.loads(p.stdout)


def mm(v):
    return "–" if v is None else ((f"{v * 1e3:.2f}" if v >= 1e-4 else f"{v * 1e3:.4f}") if v < 1 else f"{v:.1f} m")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "planar-offboard"))
    a = ap.parse_args()
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write("[estimator]\nthrust_gain_rate = 0.0\n")
        plain = f.name
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write("[estimator]\ntorque_gain_rate = 3.0\n")
        torque = f.name
    print("| plant | controller | circle RMS after lap 1 (mm) | circle torque std / p-p, last lap (N·m) "
          "| p2p error at 10 s (mm) | p2p within 0.1 m of its path from (s) | fallbacks |")
    print("|---|---|---|---|---|---|---|")
    for name, args in KNOBS:
        told_differs = "--delay" in args or "--motor-tau" in args
        variants = [("told" if told_differs else "default", args, None)]
        if told_differs:
            variants.append(("untold (`--unmodelled`)", args + ["--unmodelled"], None))
        if "--mismatch" in args and "mass" in " ".join(args):
            variants.append(("no mass adaptation (EST_THR_L = 0)", args, plain))
        if "--mismatch" in args and "inertia" in " ".join(args):
            variants.append(("torque adaptation (EST_TRQ_L = 3)", args, torque))
        for label, v, cfg in variants:
            c = run(a.bin, "circle", v, cfg)
            p = run(a.bin, "p2p", v, cfg)
            settle = p.get("settle_time_0p1m_s")
            settle = "never" if settle is None or settle != settle else f"{settle:.2f}"
            print(f"| {name} | {label} | {mm(c['rms_tracking_error_m'])} | "
                  f"{c['torque_std_last_lap_nm']:.3f} / {c['torque_pp_last_lap_nm']:.2f} | "
                  f"{mm(p['final_position_error_m'])} | {settle} | {c['qp_fallbacks'] + p['qp_fallbacks']} |")
    os.unlink(plain)
    os.unlink(torque)


if __name__ == "__main__":
    main()
