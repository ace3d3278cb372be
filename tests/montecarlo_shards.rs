//! `experiment montecarlo --shard K/N` and `montecarlo merge` (issue 25):
//! 1, 4 and 7 shards merge to the rows of one run, bit for bit, whatever
//! the thread count; the merge refuses shards of different runs, overlaps,
//! gaps, a truncated rows file and a shard that was killed; bad --shard and
//! --out values are one-line errors that leave nothing behind.

use planar_offboard::analysis::shard::{read_shard, row_bits, ROWS_FILE, SUMMARY_FILE};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_planar-offboard"));
    c.env_remove("RUST_BACKTRACE").env_remove("RUST_LIB_BACKTRACE");
    c
}

fn run(args: &[&str], threads: usize) -> Output {
    let out = bin().args(args).env("RAYON_NUM_THREADS", threads.to_string()).output().unwrap();
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

fn shard(dir: &Path, name: &str, n: usize, seed: u64, part: &str, extra: &[&str]) -> PathBuf {
    let d = dir.join(name);
    let (n, seed) = (n.to_string(), seed.to_string());
    let mut args = vec!["experiment", "montecarlo", "--n", &n, "--seed", &seed, "--shard", part, "--json", "--out"];
    args.push(d.to_str().unwrap());
    args.extend(extra);
    run(&args, 2);
    d
}

fn merge(dirs: &[&Path], out: &Path) -> Output {
    let mut c = bin();
    c.args(["montecarlo", "merge"]).args(dirs).arg("--out").arg(out).arg("--json");
    c.output().unwrap()
}

/// The error of a failed run: exactly one line, naming `what`.
fn one_line_error(out: &Output, what: &str) -> String {
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr).trim().to_string();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(what), "{err} (expected {what:?})");
    err
}

fn bits(dir: &Path) -> Vec<Vec<u64>> {
    read_shard(dir).unwrap().rows.iter().map(row_bits).collect()
}

#[test]
fn shards_merge_to_one_run_row_for_row() {
    let tmp = tempfile::tempdir().unwrap();
    let (n, seed) = (42usize, 5u64);
    let one = tmp.path().join("one");
    let o = run(&["experiment", "montecarlo", "--n", "42", "--seed", "5", "--json", "--out", one.to_str().unwrap()], 1);
    let one_json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(one_json["n"], 42);
    // a whole run keeps its CSV and plots, and is itself a mergeable 1/1
    for f in ["flights.csv", "settle_time.png", "peak_tilt.png", ROWS_FILE, SUMMARY_FILE] {
        assert!(one.join(f).is_file(), "{f}");
    }
    let reference = bits(&one);
    assert_eq!(reference.len(), n);
    assert_eq!(reference.iter().map(|r| r[0]).collect::<Vec<_>>(), (0..n as u64).collect::<Vec<_>>());
    let one_summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(one.join(SUMMARY_FILE)).unwrap()).unwrap();
    for of in [1usize, 4, 7] {
        let dirs: Vec<PathBuf> =
            (1..=of).map(|k| shard(tmp.path(), &format!("s{of}-{k}"), n, seed, &format!("{k}/{of}"), &[])).collect();
        // a shard is its range and nothing else
        let s = read_shard(&dirs[0]).unwrap();
        assert_eq!(s.meta.range, [0, n / of]);
        assert!(!dirs[0].join("flights.csv").exists());
        // merged in any order
        let mut refs: Vec<&Path> = dirs.iter().map(|d| d.as_path()).collect();
        refs.reverse();
        let merged = tmp.path().join(format!("merged{of}"));
        let out = merge(&refs, &merged);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert_eq!(bits(&merged), reference, "{of} shards");
        // the same rows make the same file, and the same summary
        assert_eq!(std::fs::read(merged.join(ROWS_FILE)).unwrap(), std::fs::read(one.join(ROWS_FILE)).unwrap());
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(merged.join(SUMMARY_FILE)).unwrap()).unwrap();
        assert_eq!(m["summary"], one_summary["summary"], "{of} shards");
        assert_eq!(m["range"], serde_json::json!([0, n]));
        let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(printed["shards_merged"], of);
        assert_eq!(printed["ci95"]["success"]["n"], n);
    }
    // the plots of a merged run
    let plots = tmp.path().join("plots");
    let out =
        bin().args(["montecarlo", "report"]).arg(tmp.path().join("merged4")).arg("--out").arg(&plots).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("Clopper-Pearson") && text.contains("flights            42"), "{text}");
    assert!(plots.join("settle_time.png").is_file() && plots.join("peak_tilt.png").is_file());
}

#[test]
fn merge_refuses_shards_that_are_not_one_run() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let a1 = shard(t, "a1", 6, 1, "1/3", &[]);
    let a2 = shard(t, "a2", 6, 1, "2/3", &[]);
    let a3 = shard(t, "a3", 6, 1, "3/3", &[]);
    let out = t.join("out");
    assert!(merge(&[&a1, &a2, &a3], &out).status.success());
    // another seed, another n, another config
    let seed2 = shard(t, "seed2", 6, 2, "3/3", &[]);
    one_line_error(&merge(&[&a1, &a2, &seed2], &t.join("x")), "differ in seed (1 vs 2)");
    let n9 = shard(t, "n9", 9, 1, "3/3", &[]);
    one_line_error(&merge(&[&a1, &a2, &n9], &t.join("x")), "differ in n (6 vs 9)");
    let cfg = t.join("c.toml");
    std::fs::write(&cfg, "[controller]\nk1 = 15.0\n").unwrap();
    let other = shard(t, "cfg", 6, 1, "3/3", &["--config", cfg.to_str().unwrap()]);
    one_line_error(&merge(&[&a1, &a2, &other], &t.join("x")), "differ in config hash");
    // a shard twice, a gap
    one_line_error(&merge(&[&a1, &a2, &a2, &a3], &t.join("x")), "overlap: flights 2..4 are in both");
    one_line_error(&merge(&[&a1, &a3], &t.join("x")), "gap: no shard has flights 2..4 of 6");
    // a truncated rows file: its length is not the summary's
    let cut = t.join("cut");
    std::fs::create_dir(&cut).unwrap();
    for f in [ROWS_FILE, SUMMARY_FILE] {
        std::fs::copy(a2.join(f), cut.join(f)).unwrap();
    }
    let len = std::fs::metadata(cut.join(ROWS_FILE)).unwrap().len();
    std::fs::OpenOptions::new().write(true).open(cut.join(ROWS_FILE)).unwrap().set_len(len - 100).unwrap();
    one_line_error(&merge(&[&a1, &cut, &a3], &t.join("x")), "truncated or corrupt");
    // nothing is left in an --out that a refused merge named
    assert!(!t.join("x").exists());
    // --out one of the shards
    one_line_error(&merge(&[&a1, &a2, &a3], &a1), "is one of the shards");
}

/// A shard killed while it flies leaves no summary (an earlier run's is
/// removed when it starts), so merge and resume see it as not done.
#[test]
fn a_killed_shard_is_not_taken_as_done() {
    let tmp = tempfile::tempdir().unwrap();
    let d = shard(tmp.path(), "k", 8, 1, "1/4", &[]);
    assert!(d.join(SUMMARY_FILE).is_file());
    // again, far longer, killed once it has started
    let mut child = bin()
        .args(["experiment", "montecarlo", "--n", "4000000", "--seed", "1", "--shard", "1/4", "--json", "--out"])
        .arg(&d)
        .env("RAYON_NUM_THREADS", "1")
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while d.join(SUMMARY_FILE).exists() && started.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(200));
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!d.join(SUMMARY_FILE).exists());
    one_line_error(&merge(&[&d], &tmp.path().join("x")), "not a finished shard");
}

#[test]
fn bad_shard_and_out_values_are_one_line_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("o");
    for bad in ["0/0", "5/4", "x/4", "3", "1/0"] {
        let o =
            bin().args(["experiment", "montecarlo", "--n", "4", "--shard", bad, "--out"]).arg(&out).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{bad}");
        let err = String::from_utf8_lossy(&o.stderr);
        let first = err.lines().next().unwrap();
        assert!(first.contains(&format!("'{bad}'")) && first.contains("K/N"), "{err}");
    }
    let o = bin().args(["experiment", "montecarlo", "--n", "3", "--shard", "1/4", "--out"]).arg(&out).output().unwrap();
    one_line_error(&o, "more shards than the 3 flights");
    // an --out that cannot be made: under a file
    let file = tmp.path().join("file");
    std::fs::write(&file, "").unwrap();
    let o = bin().args(["experiment", "montecarlo", "--n", "2", "--out"]).arg(file.join("sub")).output().unwrap();
    one_line_error(&o, "--out");
    assert!(!out.exists(), "nothing written for a refused command");
    let o = bin().args(["experiment", "p2p", "--shard", "1/2", "--out"]).arg(&out).output().unwrap();
    one_line_error(&o, "--shard is for `experiment montecarlo` only");
}
