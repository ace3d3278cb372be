//! The plant off the controller's model (issue 12's plant realism): mass
//! and inertia mismatch, measurement delay, rotor lag, in the offline
//! experiments; the ideal plant stays the default (tests/no_fence_figures.rs
//! pins today's figures).

use planar_offboard::analysis::experiment::{run, Metrics, Options, Scenario};
use planar_sim::disturbance::{NoiseStd, Wind};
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

fn metrics_unmodelled(scenario: Scenario, realism: Realism) -> Metrics {
    run(scenario, &Options { realism, unmodelled: true, ..Default::default() }, |_, _| {}).metrics
}

/// Each imperfection costs circle precision when the controller is not told
/// of it (so it is really there): delay (the error is the delay's, v·D:
/// 50 mm at 10 ms), inertia ±30 % (about 1 mm, never told), rotor lag of
/// 5 ms (0.36 mm) and 30 ms (2 mm).
#[test]
fn untold_delay_lag_and_inertia_cost_precision() {
    let ideal = rms(&metrics(Scenario::Circle, Realism::default()));
    for (what, r) in [
        ("delay 10 ms", Realism { delay: 0.01, ..Default::default() }),
        ("rotor lag 5 ms", Realism { motor_tau: 0.005, ..Default::default() }),
        ("inertia x1.3", Realism { inertia_factor: 1.3, ..Default::default() }),
        ("inertia x0.7", Realism { inertia_factor: 0.7, ..Default::default() }),
    ] {
        let m = metrics_unmodelled(Scenario::Circle, r);
        let e = rms(&m);
        println!("circle, {what} untold: RMS {:.3} mm (ideal {:.4} mm)", e * 1e3, ideal * 1e3);
        assert!(e > ideal * 1.5, "{what}: RMS {e} not worse than ideal {ideal}");
        assert!(e < 0.5 && m.max_abs_theta_rad < 1.2 && m.final_position_error_m < 1.0, "{what}: unstable: {m:?}");
    }
    let m = metrics_unmodelled(Scenario::Circle, Realism { motor_tau: 0.03, ..Default::default() });
    assert!(rms(&m) > 10.0 * ideal, "an untold 30 ms rotor lag costs precision: {m:?}");
}

/// Told the delay and the rotor lag (EST_DELAY, MOT_TAU), the controller
/// predicts over the delay and leads its command through the lag: the
/// circle with 20 ms of delay and 30 ms of lag stays under 1 cm RMS (the
/// issue's figure; it is as precise as the ideal plant's, 0.1 mm, when the
/// model is right), and so do lags up to 50 ms and delays up to 100 ms.
#[test]
fn told_delay_and_lag_keep_the_circle_under_a_centimetre() {
    let ideal = rms(&metrics(Scenario::Circle, Realism::default()));
    for (what, r) in [
        ("delay 20 ms + lag 30 ms", Realism { delay: 0.02, motor_tau: 0.03, ..Default::default() }),
        ("lag 20 ms", Realism { motor_tau: 0.02, ..Default::default() }),
        ("lag 50 ms", Realism { motor_tau: 0.05, ..Default::default() }),
        ("delay 100 ms", Realism { delay: 0.1, ..Default::default() }),
    ] {
        let m = metrics(Scenario::Circle, r);
        let e = rms(&m);
        println!("circle, {what}: RMS {:.4} mm (ideal {:.4} mm)", e * 1e3, ideal * 1e3);
        assert!(e < 0.01, "{what}: RMS {e} m");
        // the prediction and the lead undo all but 0.1 mm of it (untold:
        // 2–100 mm; the ideal plant's is 1.4 µm with the midpoint, which
        // the delay's whole-step prediction and the lag's lead do not reach)
        assert!(e < 1e-4, "{what}: RMS {e} m, ideal {ideal} m: the prediction and the lead should undo it");
        assert!(m.final_position_error_m < 0.01 && m.qp_fallbacks == 0, "{what}: {m:?}");
    }
    // and the p2p flight, whose torque is ten times the circle's
    let m = metrics(Scenario::P2p, Realism { delay: 0.02, motor_tau: 0.03, ..Default::default() });
    assert!(m.final_position_error_m < 0.01 && m.settle_time_0p1m_s < 10.0, "p2p: {m:?}");
}

/// The thrust (EST_THR_L = 3/s, the default) and the torque effectiveness
/// (EST_TRQ_L = 3/s; off by default: it needs MOT_TAU and EST_DELAY right,
/// docs/ARCHITECTURE.md) adapted.
fn adapting(realism: Realism) -> Options {
    let mut config = planar_offboard::config::Config::default();
    config.estimator.torque_gain_rate = 3.0;
    Options { config, realism, ..Default::default() }
}

/// Mass and inertia ±30 % (never told): with the thrust and torque
/// effectiveness adapted, both scenarios converge at every corner, with and
/// without 20 ms of delay and 30 ms of lag: the circle to 0.15–0.33 mm RMS
/// (the controller told the plant is noise-free: the Kalman filter then
/// takes the positions and velocities almost as measured; 0.5–1 mm before
/// it), p2p within 0.1 m of its path by 1.2 s (2.7 s, and 6.7 s at the
/// hardest corner, before). The force observer alone leaves 1 cm.
#[test]
fn mass_and_inertia_off_by_30_percent_converge() {
    let corners = ["mass=1.3,inertia=1.3", "mass=1.3,inertia=0.7", "mass=0.7,inertia=1.3", "mass=0.7,inertia=0.7"];
    let cases = corners.iter().flat_map(|c| [(*c, false), (*c, true)]);
    for (spec, lag) in cases {
        let mut r = Realism::default().with_mismatch(spec).unwrap();
        if lag {
            r = Realism { delay: 0.02, motor_tau: 0.03, ..r };
        }
        let p2p = run(Scenario::P2p, &adapting(r), |_, _| {}).metrics;
        let circle = run(Scenario::Circle, &adapting(r), |_, _| {}).metrics;
        println!(
            "{spec}{}: p2p {:.4} m at 10 s (within 0.1 m at {:.2} s); circle RMS {:.2} mm",
            if lag { " + delay 20 ms + lag 30 ms" } else { "" },
            p2p.final_position_error_m,
            p2p.settle_time_0p1m_s,
            rms(&circle) * 1e3,
        );
        assert!(p2p.final_position_error_m < 0.005 && p2p.settle_time_0p1m_s < 2.0, "{spec} p2p: {p2p:?}");
        let bound = if lag { 0.001 } else { 5e-4 };
        assert!(rms(&circle) < bound && circle.final_position_error_m < 0.01, "{spec} circle: {circle:?}");
    }
    // Without the adaptation the same mass error costs the circle 1 cm.
    let mut config = planar_offboard::config::Config::default();
    config.estimator.thrust_gain_rate = 0.0;
    let r = Realism::default().with_mismatch("mass=1.3").unwrap();
    let plain = run(Scenario::Circle, &Options { config, realism: r, ..Default::default() }, |_, _| {}).metrics;
    assert!(rms(&plain) > 0.005, "{plain:?}");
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

/// The noise scenario (circle, wind (1, 0) N, the reference noise,
/// seeds 0–4), the controller told the noise: within the targets on
/// every seed (RMS ≤ 5 mm, torque std ≤ 0.6 N·m, p-p ≤ 4 N·m), so better
/// than the classical anchor (feedback linearisation with integral action:
/// 6.3 mm RMS, torque std 0.78 N·m, p-p 5.8 N·m) on all three at once.
/// Measured: 4.27–4.79 mm, 0.28–0.36 N·m, 2.2–3.6 N·m. Before the Kalman
/// filter, the softened rows and the midpoint: 5.6 mm, 1.10 N·m, 12.5 N·m.
#[test]
fn the_noisy_circle_meets_the_targets_and_beats_the_classical_anchor() {
    for seed in 0..5 {
        let opts = Options {
            noise: NoiseStd::REFERENCE,
            wind: Wind { force: [1.0, 0.0], ..Default::default() },
            seed,
            ..Default::default()
        };
        let m = run(Scenario::Circle, &opts, |_, _| {}).metrics;
        let (std, pp, rms) = (m.torque_std_last_lap_nm.unwrap(), m.torque_pp_last_lap_nm.unwrap(), rms(&m));
        println!("noisy circle, seed {seed}: RMS {:.2} mm, torque std {std:.3} N·m, p-p {pp:.2} N·m", rms * 1e3);
        assert!(rms <= 5e-3 && std <= 0.6 && pp <= 4.0, "seed {seed}: RMS {rms} std {std} p-p {pp}");
        assert_eq!(m.qp_fallbacks, 0);
    }
}
