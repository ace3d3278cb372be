#!/usr/bin/env python3
"""The Monte Carlo over a Dask cluster (issue 25): shards of
`planar-offboard experiment montecarlo --shard K/N`, one task each, then
`planar-offboard montecarlo merge`.

  scripts/montecarlo_dask.py --n N --seed S --shards K [--workers W | --scheduler tcp://HOST:PORT] --out DIR

Without --scheduler it starts a distributed.LocalCluster of W workers (one
thread each: a shard runs with RAYON_NUM_THREADS=1, one core per worker).
With --scheduler it connects to a running cluster (`dask scheduler` and
`dask worker --nthreads 1` on the nodes, or dask-jobqueue's SLURMCluster /
PBSCluster: docs/MONTECARLO.md); the binary and --out must then be on a
file system every worker sees.

Each shard K writes DIR/shard-K-of-N/{flights.parquet,summary.json}; the
summary, with "complete": true, is written last. A failed task is retried
(--retries, default 2); shards already complete on disk are skipped, so a
run stopped half-way goes on where it stopped when started again with the
same arguments. The merged run is DIR/merged (flights.parquet,
summary.json with the Clopper-Pearson intervals); `planar-offboard
montecarlo report DIR/merged` draws its histograms.
"""
import argparse
import json
import os
import subprocess
import sys
import time
import uuid

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))


def default_binary():
    d = os.environ.get("PLANAR_BIN_DIR", os.path.join(ROOT, "target", "release"))
    return os.path.join(d, "planar-offboard")


def shard_dir(out, k, of):
    return os.path.join(out, f"shard-{k:0{len(str(of))}d}-of-{of}")


def shard_done(d, n, seed, k, of):
    """The shard's summary says complete, for this run and this part, and its
    rows file has the length the summary gives (a file cut short is redone)."""
    try:
        with open(os.path.join(d, "summary.json")) as f:
            s = json.load(f)
        rows = os.path.join(d, s["rows_file"])
        return (
            s.get("complete") is True
            and s["n"] == n
            and s["seed"] == seed
            and s["shard"] == {"k": k, "of": of}
            and os.path.getsize(rows) == s["rows_bytes"]
        )
    except (OSError, ValueError, KeyError, TypeError):
        return False


def run_shard(binary, n, seed, k, of, d, config=None):
    """One task: fly shard k/of on one core; what it reports back."""
    args = [binary, "experiment", "montecarlo", "--n", str(n), "--seed", str(seed), "--shard", f"{k}/{of}", "--out", d, "--json"]
    if config:
        args += ["--config", config]
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    env.pop("RUST_BACKTRACE", None)
    started = time.monotonic()
    p = subprocess.run(args, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        last = (p.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise RuntimeError(f"shard {k}/{of}: exit {p.returncode}: {last}")
    s = json.loads(p.stdout)
    return {"k": k, "flights": s["n"], "successes": s["successes"], "wall_time_s": time.monotonic() - started}


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, required=True, help="flights in all")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--shards", type=int, required=True, help="shards (tasks); at most --n")
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, help="LocalCluster workers (default: the cores here)")
    where.add_argument("--scheduler", help="a running Dask scheduler, tcp://HOST:PORT")
    ap.add_argument("--out", required=True, help="directory of the shards and of the merged run (DIR/merged)")
    ap.add_argument("--config", help="TOML config passed to every shard")
    ap.add_argument("--retries", type=int, default=2, help="retries of a failed shard (default 2)")
    ap.add_argument("--bin", default=default_binary(), help="planar-offboard (default: $PLANAR_BIN_DIR or target/release)")
    a = ap.parse_args(argv)
    if a.n < 1:
        ap.error(f"--n {a.n}: must be at least 1")
    if not 1 <= a.shards <= a.n:
        ap.error(f"--shards {a.shards}: must be from 1 to --n ({a.n})")
    if a.workers is not None and a.workers < 1:
        ap.error(f"--workers {a.workers}: must be at least 1")
    if a.retries < 0:
        ap.error(f"--retries {a.retries}: must be at least 0")
    if not os.access(a.bin, os.X_OK):
        ap.error(f"--bin {a.bin}: not an executable (build it: cargo build --release -p planar-offboard)")
    return a


def main(argv=None):
    a = parse_args(sys.argv[1:] if argv is None else argv)
    out = os.path.abspath(a.out)
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as e:
        print(f"--out {a.out}: {e.strerror}", file=sys.stderr)
        return 2
    binary = os.path.abspath(a.bin)
    config = os.path.abspath(a.config) if a.config else None
    dirs = {k: shard_dir(out, k, a.shards) for k in range(1, a.shards + 1)}
    todo = [k for k, d in dirs.items() if not shard_done(d, a.n, a.seed, k, a.shards)]
    print(f"montecarlo: {a.n} flights, seed {a.seed}, {a.shards} shards; "
          f"{a.shards - len(todo)} already done (skipped), {len(todo)} to fly", flush=True)
    started = time.monotonic()
    failed = []
    if todo:
        # imported here: --help and the checks above need no Dask
        from distributed import Client, LocalCluster, as_completed

        if a.scheduler:
            cluster = None
            client = Client(a.scheduler)
        else:
            workers = a.workers or os.cpu_count() or 1
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        try:
            threads = client.nthreads()  # every worker (scheduler_info() lists only a few)
            print(f"dask: {len(threads)} workers, {sum(threads.values())} threads ({client.scheduler.address})", flush=True)
            run = uuid.uuid4().hex[:8]
            futures = {
                client.submit(run_shard, binary, a.n, a.seed, k, a.shards, dirs[k], config,
                              retries=a.retries, pure=False, key=f"montecarlo-shard-{k}-of-{a.shards}-{run}"): k
                for k in todo
            }
            flown = 0
            for i, fut in enumerate(as_completed(futures), 1):
                k = futures[fut]
                try:
                    r = fut.result()
                except Exception as e:  # the task's own error, after its retries
                    failed.append(k)
                    print(f"[{i}/{len(todo)}] shard {k}/{a.shards} FAILED after {a.retries} retries: {e}", flush=True)
                    continue
                flown += r["flights"]
                el = time.monotonic() - started
                print(f"[{i}/{len(todo)}] shard {k}/{a.shards}: {r['flights']} flights in {r['wall_time_s']:.1f} s; "
                      f"{flown} flown, {flown / el:.0f} flights/s overall, {el:.0f} s", flush=True)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    wall = time.monotonic() - started
    if failed:
        print(f"montecarlo: shards {sorted(failed)} failed; run again to retry them (done shards are kept)", file=sys.stderr)
        return 1
    merged = os.path.join(out, "merged")
    p = subprocess.run([binary, "montecarlo", "merge", *[dirs[k] for k in sorted(dirs)], "--out", merged])
    if p.returncode != 0:
        return p.returncode
    print(f"montecarlo: {len(todo)} shards flown in {wall:.1f} s; merged into {merged}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
