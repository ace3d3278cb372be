#!/usr/bin/env python3
"""Many lockstep vehicles on one host, one ground station: does it scale?

Starts N pairs `planar-sim --lockstep --speed 0` + `planar-offboard run
--sysid K --gcs udpout:127.0.0.1:P` (K = 1..N, release binaries from
target/release unless --bin-dir), all sending to ONE ground-station port P as
PX4 SITL instances all send to 14550. One pymavlink connection on P arms each
vehicle and takes it off to --altitude, where it holds. After --warmup s (wall)
it measures over --window s (wall):

  - each vehicle's plant-time advance, from its LOCAL_POSITION_NED
    time_boot_ms (the plant's clock) against the wall time it was received;
  - each process's CPU time, utime + stime from /proc/PID/stat.

It prints one table: N, aggregate plant s per wall s, the per-vehicle plant
rate (min / median / max), CPU % per daemon and per sim, the busy cores (all
CPU time / wall time, the ground station included) and plant s per CPU s.
With --scaling 1,2,5,10,20 it runs each N in turn and then prints aggregate
rate against N, against a linear speed-up from N=1, and per busy core. On a
host with C cores no more than C processes run at once, so the aggregate can
grow linearly only until the busy cores reach C; the output says where that is.

A lock-stepped pair is a ping-pong: its rate depends on whether the scheduler
puts the sim and the daemon on one core (cheap wake-ups) or on two (a
cross-core wake-up per datagram), so one run at small N can vary by 2-3x on
an idle host. --runs R repeats each N and the summary takes the run with the
median aggregate rate.

Exit status 0, or 1 with an `error:` line (a vehicle silent, a command refused,
a binary missing). Build first: `cargo build --release`.
"""
import argparse
import ctypes
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mavcommon import Failure, run_main  # noqa: E402
from multi_gcs import A, Fleet, armed, free_udp_port, is_vehicle_heartbeat  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TICK = os.sysconf("SC_CLK_TCK")
CPUS = os.cpu_count() or 1


def _die_with_parent():
    """Children get SIGTERM if this script dies without cleaning up."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def cpu_seconds(pid):
    """utime + stime of a process (all its threads), in seconds."""
    with open(f"/proc/{pid}/stat") as f:
        rest = f.read().rsplit(")", 1)[1].split()
    return (int(rest[11]) + int(rest[12])) / TICK  # fields 14 and 15


def own_cpu_seconds():
    t = os.times()
    return t.user + t.system


def binaries(bin_dir):
    out = {}
    for name in ("planar-offboard", "planar-sim"):
        p = os.path.join(bin_dir, name)
        if not os.access(p, os.X_OK):
            raise Failure(f"no {name} in {bin_dir} (cargo build --release, or --bin-dir target/debug)")
        out[name] = p
    return out


def describe(path):
    st = os.stat(path)
    return f"{path} ({time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(st.st_mtime))}, {st.st_size / 1e6:.0f} MB)"


class Rig:
    """N pairs and the ground station; `close` always ends every process."""

    def __init__(self, bins, n, speed, logdir):
        self.fleet = Fleet()
        self.daemons, self.sims, self.logs = {}, {}, []
        self.logdir = logdir
        env = dict(os.environ, RUST_LOG="warn")
        try:
            for k in range(1, n + 1):
                plant = free_udp_port()
                self.sims[k] = self._start([bins["planar-sim"], "--lockstep", "--speed", str(speed),
                                            "--link", f"udpin:127.0.0.1:{plant}"], f"sim{k}", env)
                self.daemons[k] = self._start([bins["planar-offboard"], "run", "--sysid", str(k),
                                               "--gcs", f"udpout:127.0.0.1:{self.fleet.port}", "--api", "off",
                                               "--plant", f"udpout:127.0.0.1:{plant}"], f"daemon{k}", env)
        except BaseException:
            self.close()
            raise

    def _start(self, args, name, env):
        log = open(os.path.join(self.logdir, f"{name}.log"), "w")
        self.logs.append(log)
        return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=env, preexec_fn=_die_with_parent)

    def check_alive(self):
        for name, procs in (("daemon", self.daemons), ("sim", self.sims)):
            for k, p in procs.items():
                if p.poll() is not None:
                    raise Failure(f"{name} {k} exited with status {p.returncode}")

    def close(self):
        procs = list(self.daemons.values()) + list(self.sims.values())
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in self.logs:
            log.close()
        self.fleet.close()


def fly(rig, n, altitude, timeout):
    """Arm each vehicle, take it off, wait until every one holds near altitude."""
    fleet = rig.fleet
    sysids = list(range(1, n + 1))
    fleet.wait_heartbeats(sysids, timeout=timeout)
    ground = {k: -p.z for k, p in fleet.wait_positions(sysids, timeout=timeout).items()}
    for k in sysids:
        r = fleet.command(k, A.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=5)
        if r != A.MAV_RESULT_ACCEPTED:
            raise Failure(f"sysid {k}: arming refused (MAV_RESULT {r})")
        r = fleet.takeoff(k, altitude)
        if r != A.MAV_RESULT_ACCEPTED:
            raise Failure(f"sysid {k}: takeoff refused (MAV_RESULT {r})")
    up = set()
    deadline = time.monotonic() + timeout
    while up != set(sysids):
        rig.check_alive()
        if time.monotonic() > deadline:
            raise Failure(f"sysids {sorted(set(sysids) - up)} not at {altitude} m within {timeout:.0f} s")
        p = fleet.recv("LOCAL_POSITION_NED", timeout=1)
        if p is not None and abs(-p.z - ground[p.get_srcSystem()] - altitude) < 0.2:
            up.add(p.get_srcSystem())
    return ground


def measure(rig, n, window, altitude, ground):
    """Plant-time rate per vehicle and CPU per process over `window` s of wall."""
    fleet = rig.fleet
    first, last, down, disarmed = {}, {}, set(), set()

    def watch(msg, addr):
        s = msg.get_srcSystem()
        if msg.get_type() == "LOCAL_POSITION_NED":
            now = time.perf_counter()
            first.setdefault(s, (now, msg.time_boot_ms * 1e-3))
            last[s] = (now, msg.time_boot_ms * 1e-3)
            if s in ground and abs(-msg.z - ground[s] - altitude) > 0.5:
                down.add(s)
        elif is_vehicle_heartbeat(msg) and not armed(msg):
            disarmed.add(s)

    procs = {("daemon", k): p.pid for k, p in rig.daemons.items()}
    procs.update({("sim", k): p.pid for k, p in rig.sims.items()})
    cpu0 = {key: cpu_seconds(pid) for key, pid in procs.items()}
    gcs0, t0 = own_cpu_seconds(), time.perf_counter()
    fleet.on_message.append(watch)
    try:
        fleet.drain(window)
    finally:
        fleet.on_message.remove(watch)
    wall = time.perf_counter() - t0
    cpu = {key: (cpu_seconds(pid) - cpu0[key]) / wall for key, pid in procs.items()}
    gcs_cpu = (own_cpu_seconds() - gcs0) / wall
    rig.check_alive()

    silent = [k for k in range(1, n + 1) if k not in first or last[k][0] - first[k][0] < window / 2]
    if silent:
        raise Failure(f"sysids {silent}: too few LOCAL_POSITION_NED in the {window:.0f} s window")
    if disarmed:
        raise Failure(f"sysids {sorted(disarmed)} disarmed during the window")
    rates = sorted((last[k][1] - first[k][1]) / (last[k][0] - first[k][0]) for k in range(1, n + 1))
    daemon_cpu = [cpu[("daemon", k)] for k in range(1, n + 1)]
    sim_cpu = [cpu[("sim", k)] for k in range(1, n + 1)]
    busy = sum(daemon_cpu) + sum(sim_cpu) + gcs_cpu
    aggregate = sum(rates)
    return {
        "n": n, "wall_s": round(wall, 2), "aggregate": aggregate,
        "rate_min": rates[0], "rate_median": statistics.median(rates), "rate_max": rates[-1],
        "daemon_cpu_mean": 100 * statistics.mean(daemon_cpu), "daemon_cpu_max": 100 * max(daemon_cpu),
        "sim_cpu_mean": 100 * statistics.mean(sim_cpu), "sim_cpu_max": 100 * max(sim_cpu),
        "gcs_cpu": 100 * gcs_cpu, "busy_cores": busy,
        "per_core": aggregate / busy if busy > 0 else float("nan"),
        "off_altitude": sorted(down),
    }


def run_one(bins, n, args):
    with tempfile.TemporaryDirectory(prefix=f"bench_multi_{n}_") as logdir:
        rig = Rig(bins, n, args.speed, logdir)
        try:
            ground = fly(rig, n, args.altitude, args.timeout)
            rig.fleet.drain(args.warmup)
            return measure(rig, n, args.window, args.altitude, ground)
        except Failure as e:
            try:
                rig.check_alive()  # a process that died is the better reason
            except Failure as dead:
                e = dead
            # keep the logs of a failed run
            keep = tempfile.mkdtemp(prefix=f"bench_multi_{n}_failed_")
            for f in os.listdir(logdir):
                os.replace(os.path.join(logdir, f), os.path.join(keep, f))
            raise Failure(f"N={n}: {e} (logs in {keep})") from None
        finally:
            rig.close()


HEAD = (f"{'N':>4} {'agg plant s/s':>14} {'per vehicle min/median/max':>28} {'daemon CPU% mean/max':>21} "
        f"{'sim CPU% mean/max':>18} {'GCS CPU%':>9} {'busy cores':>11} {'plant s/CPU s':>14}")


def row(r):
    per = f"{r['rate_min']:.1f}/{r['rate_median']:.1f}/{r['rate_max']:.1f}"
    d = f"{r['daemon_cpu_mean']:.0f}/{r['daemon_cpu_max']:.0f}"
    s = f"{r['sim_cpu_mean']:.0f}/{r['sim_cpu_max']:.0f}"
    line = (f"{r['n']:>4} {r['aggregate']:>14.1f} {per:>28} {d:>21} {s:>18} {r['gcs_cpu']:>9.0f} "
            f"{r['busy_cores']:>11.2f} {r['per_core']:>14.1f}")
    if r["off_altitude"]:
        line += f"  (left {len(r['off_altitude'])} vehicle(s) off altitude: {r['off_altitude']})"
    return line


def scaling_summary(results, median=False):
    base = results[0]
    lines = ["", "scaling (aggregate plant s per wall s" + (", the median run of each N" if median else "") + "):",
             f"{'N':>4} {'aggregate':>10} {'x vs N=' + str(base['n']):>10} {'linear':>8} "
             f"{'efficiency':>11} {'busy cores':>11} {'per busy core':>14}"]
    for r in results:
        speedup = r["aggregate"] / base["aggregate"]
        linear = r["n"] / base["n"]
        lines.append(f"{r['n']:>4} {r['aggregate']:>10.1f} {speedup:>10.2f} {linear:>8.1f} "
                     f"{100 * speedup / linear:>10.0f}% {r['busy_cores']:>11.2f} {r['per_core']:>14.1f}")
    per_pair = base["busy_cores"] / base["n"]
    knee = CPUS / per_pair if per_pair > 0 else float("inf")
    lines += ["", f"this host has {CPUS} CPU(s): at most {CPUS} processes run at once. One pair keeps "
              f"{per_pair:.2f} cores busy at N={base['n']}, so linear scaling is possible only up to "
              f"N ~ {knee:.1f}; beyond that the aggregate can at best stay flat (the cores are shared), "
              f"and 'per busy core' shows whether the work per plant second stays constant."]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-n", "--vehicles", type=int, default=20, help="number of vehicles (default 20)")
    ap.add_argument("--scaling", help="comma-separated N values to run in turn, e.g. 1,2,5,10,20")
    ap.add_argument("--bin-dir", default=os.path.join(ROOT, "target", "release"))
    ap.add_argument("--speed", type=float, default=0.0, help="planar-sim --speed (0: as fast as possible)")
    ap.add_argument("--altitude", type=float, default=2.0, help="takeoff altitude (m)")
    ap.add_argument("--warmup", type=float, default=3.0, help="wall s of hold before measuring")
    ap.add_argument("--window", type=float, default=10.0, help="wall s measured")
    ap.add_argument("--timeout", type=float, default=60.0, help="wall s for start-up and for takeoff")
    ap.add_argument("--runs", type=int, default=1, help="runs per N; the summary takes the median one")
    ap.add_argument("--json", action="store_true", help="one JSON object instead of tables")
    args = ap.parse_args(argv)
    try:
        ns = [int(x) for x in args.scaling.split(",")] if args.scaling else [args.vehicles]
    except ValueError:
        raise Failure(f"--scaling takes comma-separated integers, not {args.scaling!r}") from None
    if args.runs < 1:
        raise Failure("--runs must be at least 1")
    if not 0.5 < args.altitude < 1000:
        raise Failure("--altitude must be in (0.5, 1000) m above home (the daemon refuses other takeoff heights)")
    if not ns or any(not 1 <= n <= 250 for n in ns):
        raise Failure("each N must be in 1..250 (one sysid each)")
    bins = binaries(args.bin_dir)
    if not args.json:
        print(f"{'bench_multi':s}: N lockstep vehicles (planar-sim --lockstep --speed {args.speed:g} + "
              f"planar-offboard --sysid K), one GCS port, {CPUS} CPU(s)")
        for p in bins.values():
            print(f"  {describe(os.path.abspath(p))}")
        print(f"  each vehicle holding at {args.altitude:g} m; {args.warmup:g} s warm-up, {args.window:g} s window "
              f"(wall); rates in plant s per wall s")
        print(HEAD, flush=True)
    results, runs = [], []
    for n in ns:
        these = []
        for _ in range(args.runs):
            r = run_one(bins, n, args)
            these.append(r)
            if not args.json:
                print(row(r), flush=True)
        runs += these
        results.append(sorted(these, key=lambda r: r["aggregate"])[(len(these) - 1) // 2])
    if args.json:
        print(json.dumps({"cpus": CPUS, "bins": bins, "runs": runs, "median_runs": results}))
    elif len(results) > 1:
        print(scaling_summary(results, median=args.runs > 1))
    return 0


if __name__ == "__main__":
    run_main(main)
