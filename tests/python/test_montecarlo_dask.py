"""scripts/montecarlo_dask.py (issue 25): 6 shards on a LocalCluster of 2
workers merge to the rows of one run; a shard left unfinished (no summary, a
half-written temporary file, a rows file cut short) is flown again on
resume and the finished ones are not; pyarrow reads the rows."""
import json
import os
import subprocess
import sys

import pyarrow.parquet as pq

from conftest import SCRIPTS, bin_path

N, SEED, SHARDS = 36, 3, 6


def dask_script(out, *extra):
    args = [sys.executable, os.path.join(SCRIPTS, "montecarlo_dask.py"), "--n", str(N), "--seed", str(SEED),
            "--shards", str(SHARDS), "--workers", "2", "--out", str(out), "--bin", bin_path("planar-offboard"), *extra]
    r = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def one_run(out):
    r = subprocess.run([bin_path("planar-offboard"), "experiment", "montecarlo", "--n", str(N), "--seed", str(SEED),
                        "--out", str(out), "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return out / "flights.parquet"


def shard(out, k):
    return out / f"shard-{k}-of-{SHARDS}"


def test_six_shards_on_two_workers_merge_to_one_run_and_resume(tmp_path):
    reference = one_run(tmp_path / "one")
    out = tmp_path / "dask"
    text = dask_script(out)
    assert f"0 already done (skipped), {SHARDS} to fly" in text, text
    assert "dask: 2 workers, 2 threads" in text, text
    assert f"[{SHARDS}/{SHARDS}]" in text and "Clopper-Pearson" in text, text
    merged = out / "merged" / "flights.parquet"
    assert merged.read_bytes() == reference.read_bytes()
    # pyarrow reads the file: every flight once, in order, the columns named
    t = pq.read_table(merged)
    assert t.num_rows == N
    assert t.column("index").to_pylist() == list(range(N))
    assert {"settle_time", "peak_tilt", "lowest", "failure", "ground_unavoidable"} <= set(t.column_names)
    assert t.column("peak_tilt").to_pylist() == pq.read_table(reference).column("peak_tilt").to_pylist()
    summary = json.loads((out / "merged" / "summary.json").read_text())
    assert summary["complete"] and summary["n"] == N and summary["range"] == [0, N]
    assert summary["summary"]["ci95"]["success"]["n"] == N

    # shard 2 killed while writing: its summary gone (removed when it
    # started), a temporary file and a rows file cut short left behind;
    # shard 5's rows file cut short after the fact
    s2, s5 = shard(out, 2), shard(out, 5)
    (s2 / "summary.json").unlink()
    (s2 / ".flights.parquet.tmp-12345").write_bytes(b"PAR1 half")
    rows2 = s2 / "flights.parquet"
    rows2.write_bytes(rows2.read_bytes()[:100])
    rows5 = s5 / "flights.parquet"
    rows5.write_bytes(rows5.read_bytes()[:-10])
    untouched = {k: os.stat(shard(out, k) / "summary.json").st_mtime_ns for k in (1, 3, 4, 6)}
    text = dask_script(out)
    assert f"{SHARDS - 2} already done (skipped), 2 to fly" in text, text
    assert "shard 2/6" in text and "shard 5/6" in text and "shard 1/6" not in text, text
    for k, t in untouched.items():
        assert os.stat(shard(out, k) / "summary.json").st_mtime_ns == t, k
    assert merged.read_bytes() == reference.read_bytes()

    # all done: nothing to fly, merged again
    text = dask_script(out)
    assert f"{SHARDS} already done (skipped), 0 to fly" in text, text
    assert merged.read_bytes() == reference.read_bytes()


def test_a_failed_shard_is_retried(tmp_path):
    """A --bin that fails shard 2's first attempt: with retries the run
    completes and merges to one run; with none it stops before the merge,
    naming the shard, and the next run flies only that shard."""
    real = bin_path("planar-offboard")
    marker = tmp_path / "failed-once"
    flaky = tmp_path / "flaky-planar-offboard"
    flaky.write_text("#!/bin/sh\n"
                     f'case "$*" in *"--shard 2/{SHARDS}"*) [ -e "{marker}" ] || {{ touch "{marker}"; exit 3; }} ;; esac\n'
                     f'exec "{real}" "$@"\n')
    flaky.chmod(0o755)
    reference = one_run(tmp_path / "one")
    out = tmp_path / "retried"
    dask_script(out, "--bin", str(flaky))
    assert marker.exists()
    assert (out / "merged" / "flights.parquet").read_bytes() == reference.read_bytes()

    marker.unlink()
    out = tmp_path / "no-retries"
    args = [sys.executable, os.path.join(SCRIPTS, "montecarlo_dask.py"), "--n", str(N), "--seed", str(SEED),
            "--shards", str(SHARDS), "--workers", "2", "--out", str(out), "--bin", str(flaky), "--retries", "0"]
    r = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stdout + r.stderr
    assert f"shard 2/{SHARDS} FAILED" in r.stdout and "exit 3" in r.stdout, r.stdout
    assert "shards [2] failed" in r.stderr, r.stderr
    assert not (out / "merged").exists()
    text = dask_script(out, "--bin", str(flaky))
    assert f"{SHARDS - 1} already done (skipped), 1 to fly" in text, text
    assert (out / "merged" / "flights.parquet").read_bytes() == reference.read_bytes()


def test_bad_arguments_are_one_line_errors(tmp_path):
    for extra, what in [(["--shards", "0"], "--shards 0"), (["--shards", "99"], "--shards 99"),
                        (["--workers", "0"], "--workers 0"), (["--bin", "/nonexistent"], "--bin /nonexistent")]:
        args = [sys.executable, os.path.join(SCRIPTS, "montecarlo_dask.py"), "--n", "10", "--shards", "2",
                "--out", str(tmp_path / "o"), "--bin", bin_path("planar-offboard"), *extra]
        r = subprocess.run(args, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, r.stderr
        assert what in r.stderr.strip().splitlines()[-1], r.stderr
    assert not (tmp_path / "o").exists()
