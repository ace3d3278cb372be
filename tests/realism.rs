//! The plant off the controller's model (issue 12's plant realism): mass
//! and inertia mismatch, measurement delay, rotor lag, in the offline
//! experiments; the ideal plant stays the default (tests/no_fence_figures.rs
//! pins today's figures).

use planar_offboard::analysis::experiment::{run, Metrics, Options, Scenario};
use planar_sim::realism::Realism;

fn metrics(scenario: Scenario, realism: Realism) -> Metrics {
    run(scenario, &Options { realism, ..Default::default() }, |_, _| {}).metrics
}

fn rms(m: &Metrics) -> f64 {
    m.rms_tracking_error_m.unwrap()
}

/// A 30 % heavier plant: the disturbance observer (2 rad/s) takes the
/// missing thrust as a force, and the p2p flight settles within 0.1 m of the
/// target before its 10 s are up (8.8 s; 69 mm off at 10 s, still closing:
/// the mass error times the path's acceleration is a force that changes
/// faster than the observer follows).
#[test]
fn a_heavier_plant_is_absorbed_by_the_observer() {
    let ideal = metrics(Scenario::P2p, Realism::default());
    let heavy = metrics(Scenario::P2p, Realism::default().with_mismatch("mass=1.3").unwrap());
    assert!(heavy.final_position_error_m < 0.1, "heavy: {} m off at the end", heavy.final_position_error_m);
    assert!(heavy.settle_time_0p1m_s < 10.0, "heavy: never within 0.1 m: {heavy:?}");
    // the plant really was heavier: it needed more thrust than the ideal one
    assert!(heavy.thrust_max_n > ideal.thrust_max_n * 1.1, "{} vs {}", heavy.thrust_max_n, ideal.thrust_max_n);
    let light = metrics(Scenario::P2p, Realism::default().with_mismatch("mass=0.7,inertia=1.3").unwrap());
    assert!(light.final_position_error_m < 0.1 && light.settle_time_0p1m_s < 10.0, "light: {light:?}");
}

/// Each imperfection costs circle precision against the ideal plant (so it
/// is really there), and these leave the loop stable: delay up to 30 ms (the
/// error is the delay's, v·D: 50 mm at 10 ms, 150 mm at 30 ms), inertia
/// ±30 % (about 1 mm), rotor lag of 5 ms. Rotor lag of 20 ms and more is not
/// here: today's attitude loop goes unstable with it (RMS 5 m, torque
/// bang-bang between its limits); making the controller cope is issue 12's
/// next step.
#[test]
fn delay_lag_and_inertia_cost_precision_but_not_stability() {
    let ideal = rms(&metrics(Scenario::Circle, Realism::default()));
    for (what, r) in [
        ("delay 10 ms", Realism { delay: 0.01, ..Default::default() }),
        ("delay 30 ms", Realism { delay: 0.03, ..Default::default() }),
        ("rotor lag 5 ms", Realism { motor_tau: 0.005, ..Default::default() }),
        ("inertia x1.3", Realism { inertia_factor: 1.3, ..Default::default() }),
        ("inertia x0.7", Realism { inertia_factor: 0.7, ..Default::default() }),
    ] {
        let m = metrics(Scenario::Circle, r);
        let e = rms(&m);
        println!(
            "circle, {what}: RMS {:.3} mm (ideal {:.4} mm), max |theta| {:.3} rad",
            e * 1e3,
            ideal * 1e3,
            m.max_abs_theta_rad
        );
        assert!(e > ideal * 1.5, "{what}: RMS {e} not worse than ideal {ideal}");
        assert!(e < 0.5 && m.max_abs_theta_rad < 1.2 && m.final_position_error_m < 1.0, "{what}: unstable: {m:?}");
    }
}

/// The noise figures the issue asks every noise run to report.
#[test]
fn noise_runs_report_torque_std_and_peak_to_peak() {
    let m = metrics(Scenario::Circle, Realism::default());
    let (std, pp) = (m.torque_std_last_lap_nm.unwrap(), m.torque_pp_last_lap_nm.unwrap());
    assert!(std > 0.0 && std <= pp, "{std} {pp}");
    let json = serde_json::to_value(&m).unwrap();
    assert!(json.get("torque_std_last_lap_nm").is_some() && json.get("torque_pp_last_lap_nm").is_some());
}
