//! `planar-offboard demo` end to end: emulator + daemon + built-in ground
//! station over loopback UDP in lockstep; it must meet its own tolerances.

use planar_offboard::demo::{demo, DemoOptions};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn demo_flies_the_circle_and_lands() {
    let dir = tempfile::tempdir().unwrap();
    let opts = DemoOptions { out: dir.path().to_path_buf(), ..Default::default() };
    let report = demo(opts, |_, _| {}).await.expect("demo runs");
    assert!(report.landed_and_disarmed, "{report:?}");
    assert!(report.rms_tracking_error_m < 0.01, "{report:?}");
    assert!(report.passed);
    // the PNG's mode lane: the modes the ground station heard, in order
    let names: Vec<&str> = report.modes.iter().map(|m| m.1.as_str()).collect();
    let order = ["AUTO.TAKEOFF", "OFFBOARD", "AUTO.LAND"];
    let at: Vec<usize> = order.iter().map(|o| names.iter().position(|n| n == o).expect(o)).collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "{:?}", report.modes);
    assert!(report.modes.windows(2).all(|w| w[0].0 <= w[1].0), "in plant-time order: {:?}", report.modes);
    for f in ["flight.tlog", "flight.ulg", "flight.csv", "flight.png"] {
        let m = std::fs::metadata(dir.path().join(f)).unwrap();
        assert!(m.len() > 1000, "{f} is {} bytes", m.len());
    }
}

/// The demo's figures do not depend on the lockstep speed: its ground
/// station stamps setpoints with the plant's clock, not the wall's. Flown
/// unpaced (`--speed 0`) and at 5x, the RMS after lap 1 agrees within 10%
/// and the torque stays far from its limit in both.
#[tokio::test(flavor = "current_thread")]
async fn the_demo_flies_the_same_at_any_speed() {
    let mut rms = Vec::new();
    for speed in [0.0, 5.0] {
        let dir = tempfile::tempdir().unwrap();
        let opts = DemoOptions { out: dir.path().to_path_buf(), speed, laps: 1.5, ..Default::default() };
        let r = demo(opts, |_, _| {}).await.expect("demo runs");
        assert!(r.passed && r.landed_and_disarmed, "speed {speed}: {r:?}");
        assert!(r.torque_max_abs_nm < 10.0, "speed {speed}: torque {} N·m", r.torque_max_abs_nm);
        rms.push(r.rms_tracking_error_m);
    }
    assert!((rms[0] - rms[1]).abs() <= 0.1 * rms[1], "RMS unpaced {} vs 5x {}", rms[0], rms[1]);
}
