//! The command line: `mission check` on the examples and on a bad file,
//! config errors naming the field.

use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_planar-offboard"))
}

#[test]
fn mission_check_accepts_the_examples() {
    for f in ["examples/square.waypoints", "examples/circle.waypoints", "examples/takeoff-waypoints-land.plan"] {
        let out = bin().args(["mission", "check", f]).current_dir(env!("CARGO_MANIFEST_DIR")).output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{f}: {text} {}", String::from_utf8_lossy(&out.stderr));
        assert!(text.contains("valid") && text.contains("NAV_WAYPOINT"), "{text}");
    }
}

#[test]
fn mission_check_names_the_bad_line_and_item() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.waypoints");
    std::fs::write(&bad, "QGC WPL 110\n0\t1\t1\t16\t0\t0\t0\t0\t0\t0\t-5\t1\n1\t0\t1\t16\t0\t0\n").unwrap();
    let out = bin().args(["mission", "check"]).arg(&bad).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 3"), "{}", String::from_utf8_lossy(&out.stderr));
    let off = dir.path().join("off.waypoints");
    // 50 m east of the plane: refused
    std::fs::write(&off, "QGC WPL 110\n0\t1\t1\t16\t0\t0\t0\t0\t10\t50\t-5\t1\n").unwrap();
    let out = bin().args(["mission", "check"]).arg(&off).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("item 0") && err.contains("INVALID_PARAM6"), "{err}");
}

#[test]
fn a_bad_config_is_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "[controller]\nk1 = -3.0\n").unwrap();
    let out = bin().args(["experiment", "p2p", "--config"]).arg(&cfg).arg("--out").arg(dir.path()).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("controller.k1"), "{}", String::from_utf8_lossy(&out.stderr));
}
