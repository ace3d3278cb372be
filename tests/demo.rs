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
    for f in ["flight.tlog", "flight.csv", "flight.png"] {
        let m = std::fs::metadata(dir.path().join(f)).unwrap();
        assert!(m.len() > 1000, "{f} is {} bytes", m.len());
    }
}
