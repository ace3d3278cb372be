//! planar-sim's command line: bad input gets a clear error and a non-zero
//! exit, never a panic. (This test also makes `cargo test` build the
//! planar-sim binary itself, which the Python tests then run.)

use std::process::{Command, Output};

fn sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_planar-sim"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("planar-sim runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn help_names_the_link_the_modes_and_signing() {
    let o = sim(&["--help"]);
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    for flag in ["--link", "--lockstep", "--realtime", "--speed", "--signing", "--log-csv"] {
        assert!(out.contains(flag), "--help lacks {flag}:\n{out}");
    }
}

#[test]
fn an_unknown_link_kind_is_a_usage_error() {
    let o = sim(&["--link", "bogus:1"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("unknown link kind") && e.contains("udpin"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn a_signing_file_of_the_wrong_size_is_refused_before_any_link_opens() {
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("key");
    std::fs::write(&key, [0u8; 7]).unwrap();
    let o = sim(&["--signing", key.to_str().unwrap(), "--link", "udpin:127.0.0.1:0"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("40 bytes") && e.contains("this one 7"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn a_missing_config_file_is_refused_by_name() {
    let o = sim(&["--config", "/nonexistent/planar.toml", "--link", "udpin:127.0.0.1:0"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("/nonexistent/planar.toml"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn a_plant_off_the_model_is_checked() {
    for (args, want) in [
        (&["--mass", "-1"][..], "mass"),
        (&["--inertia", "0"][..], "inertia"),
        (&["--delay", "2"][..], "delay"),
        (&["--motor-tau", "nan"][..], "motor-tau"),
    ] {
        let mut a = args.to_vec();
        a.extend(["--link", "udpin:127.0.0.1:0"]);
        let o = sim(&a);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains(want) && !e.contains("panicked"), "{args:?}: {e}");
    }
}
