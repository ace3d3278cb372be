//! The navigation filter does not allocate per step: IMU samples (with and
//! without the applied thrust), GNSS fixes, baro samples, refused input,
//! gated measurements, resets, and reading the estimate, the status and
//! the events, counted by a global allocator. One test in its own binary,
//! so no other thread allocates meanwhile.

use planar_offboard::control::nav::{GnssFix, ImuSample, NavFilter, NavParams};

#[path = "common/counting.rs"]
mod counting;
use counting::allocations;

#[test]
fn the_navigation_filter_does_not_allocate() {
    let g = 9.81;
    let mut f = NavFilter::new(NavParams::default());
    let before = allocations();
    let mut sum = 0.0;
    let mut events = 0;
    for k in 0..5_000u64 {
        let t = 1_000_000 + 4_000 * k;
        // a wobble, so the filter has something to do
        let w = (k as f64 * 0.01).sin();
        let s = ImuSample { t_usec: t, fx: 0.1 * w, fz: -g + 0.2 * w, q: 0.05 * w };
        let applied = (k % 2 == 0).then_some((g, 0.0));
        let _ = f.imu(&s, applied);
        if k % 25 == 0 && k > 50 {
            // a 10 m jump after 4 s: gated, then (14 s later) reset
            let jump = if k >= 1_000 { 10.0 } else { 0.0 };
            let fix = GnssFix { t_usec: t, x: jump, alt: 10.0, eph: 0.5, epv: 0.8, sacc: 0.2, ..Default::default() };
            let _ = f.gnss(&fix);
        }
        if k % 5 == 0 {
            let _ = f.baro(t, 10.0 + 0.1 * w);
        }
        if k % 500 == 0 {
            // refused input of every kind
            let _ = f.imu(&ImuSample { fx: f64::NAN, ..s }, None);
            let _ = f.imu(&ImuSample { t_usec: t - 4_000, ..s }, None);
            let _ = f.imu(&ImuSample { fz: -1e4, ..s }, None);
            let _ = f.gnss(&GnssFix { t_usec: t, x: f64::INFINITY, ..Default::default() });
            let _ = f.baro(t, f64::NAN);
        }
        if let Some(e) = f.estimate() {
            sum += e.state[0] + e.disturbance.y;
        }
        sum += f.status().pos_horiz_accuracy;
        let _ = f.prearm_check();
        while f.take_event().is_some() {
            events += 1;
        }
    }
    let after = allocations();
    assert!(sum.is_finite());
    assert!(events > 10 && f.status().resets_horizontal >= 2 && f.status().gnss_x.rejected > 0);
    assert_eq!(after - before, 0, "the navigation filter allocated {} times", after - before);
}
