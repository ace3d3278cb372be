//! planar-sim's command line: bad input gets one clear line and exit code
//! 2, never a panic or a backtrace. (This test also makes `cargo test` build the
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
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("40 bytes") && e.contains("this one 7"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn a_missing_config_file_is_refused_by_name() {
    let o = sim(&["--config", "/nonexistent/planar.toml", "--link", "udpin:127.0.0.1:0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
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
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains(want) && !e.contains("panicked"), "{args:?}: {e}");
    }
}

/// A start-up error is one line on stderr, whatever the error.
fn one_line(o: &Output) {
    let e = stderr(o);
    assert_eq!(e.trim_end().lines().count(), 1, "{e}");
}

#[test]
fn a_taken_port_and_a_bad_instance_are_one_line_each() {
    let holder = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = holder.local_addr().unwrap().port();
    let o = Command::new(env!("CARGO_BIN_EXE_planar-sim"))
        .args(["--link", &format!("udpin:127.0.0.1:{port}")])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    one_line(&o);
    let e = stderr(&o);
    assert!(e.contains(&format!("udp port {port} is taken")) && e.contains("--instance N"), "{e}");
    for bad in ["250", "-1", "x"] {
        let o = sim(&[&format!("--instance={bad}")]);
        assert_eq!(o.status.code(), Some(2));
        one_line(&o);
        assert!(stderr(&o).contains("0 to 249"), "{}", stderr(&o));
    }
    let o = sim(&["--link", "sctp:1.2.3.4:5"]);
    one_line(&o);
    assert!(stderr(&o).contains("udpin:HOST:PORT"), "the accepted forms: {}", stderr(&o));
    let o = sim(&["--config", "/nonexistent/planar.toml", "--link", "udpin:127.0.0.1:0"]);
    one_line(&o);
}

#[test]
fn bad_sensor_flags_are_one_line_naming_the_value_and_what_is_accepted() {
    for (args, says) in [
        (&["--px4-api", "--sensor-noise", "-1"][..], "`-1`: expected a finite scale >= 0"),
        (&["--px4-api", "--sensor-noise", "nan"][..], "`nan`: expected a finite scale >= 0"),
        (&["--px4-api", "--gps-loss", "5"][..], "`5`: expected T0:DUR"),
        (&["--px4-api", "--gps-loss", "5:0"][..], "`5:0`: expected T0:DUR"),
        (&["--px4-api", "--gps-jump", "-2:10"][..], "`-2:10`: expected T0:METRES"),
        (&["--px4-api", "--gyro-stuck", "soon"][..], "`soon`: expected T0"),
        (&["--sensor-noise", "2"][..], "--px4-api"),
        (&["--no-gps"][..], "--px4-api"),
    ] {
        let mut a = args.to_vec();
        a.extend(["--link", "udpin:127.0.0.1:0"]);
        let o = sim(&a);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert_eq!(e.trim_end().lines().count(), 1, "{args:?}: {e}");
        assert!(e.contains(says) && !e.contains("panicked"), "{args:?}: {e}");
    }
}
