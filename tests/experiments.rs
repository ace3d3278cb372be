//! The paper's experiments with the default config hold the targets.

use planar_offboard::analysis::experiment::{run, Options, Scenario};
use planar_offboard::analysis::lyapunov::{scenario_exponents, Method};
use planar_offboard::config::Config;
use planar_offboard::sim::disturbance::{NoiseStd, Wind};

fn inputs_within_limits(o: &planar_offboard::analysis::experiment::Outcome) {
    let p = Config::default().model;
    for run in &o.runs {
        for s in &run.samples {
            let u = s.cmd.input;
            assert!(u.thrust >= 0.0 && u.thrust <= p.thrust_max, "thrust {u:?} at t={}", s.t);
            assert!(u.torque.abs() <= p.torque_max, "torque {u:?} at t={}", s.t);
            assert!(!s.cmd.faults.any(), "QP fault {:?} at t={}", s.cmd.faults, s.t);
        }
    }
}

#[test]
fn p2p_reaches_the_target_within_a_millimetre_inside_the_tilt_limit() {
    let opts = Options::default();
    let o = run(Scenario::P2p, &opts, |_, _| {});
    let m = &o.metrics;
    assert!(m.final_position_error_m < 1e-3, "{m:?}");
    assert!(m.max_abs_theta_rad <= opts.config.controller.tilt_max, "{m:?}");
    assert!(m.settle_time_0p1m_s < 10.0);
    inputs_within_limits(&o);
}

#[test]
fn circle_tracks_better_than_lqr_without_torque_chatter() {
    let o = run(Scenario::Circle, &Options::default(), |_, _| {});
    let m = &o.metrics;
    assert!(m.rms_tracking_error_m.unwrap() < 0.44e-3, "{m:?}");
    assert!(m.torque_pp_last_lap_nm.unwrap() < 0.1, "{m:?}");
    assert!(o.runs[0].samples.last().unwrap().t >= 3.0 * 2.0 * std::f64::consts::PI * 10.0 / 5.0);
    inputs_within_limits(&o);
}

#[test]
fn circle_with_wind_and_noise_stays_within_a_centimetre() {
    let opts = Options {
        wind: Wind { force: [1.0, 0.0], ..Default::default() },
        noise: NoiseStd::REFERENCE,
        seed: 7,
        ..Default::default()
    };
    let o = run(Scenario::Circle, &opts, |_, _| {});
    let m = &o.metrics;
    assert!(m.rms_tracking_error_m.unwrap() < 0.01, "{m:?}");
    // no chatter between the torque limits: at most two isolated steps at a
    // limit (a transient while the estimator converges), and after the first
    // lap well inside them
    let mmax = opts.config.model.torque_max;
    let at_limit = o.runs[0].samples.iter().filter(|s| s.cmd.input.torque.abs() >= 0.99 * mmax).count();
    assert!(at_limit <= 2, "{at_limit} steps at the torque limit");
    let lap1 = planar_offboard::analysis::experiment::paper_circle(5.0).time_of_laps(1.0);
    let late = o.runs[0].samples.iter().filter(|s| s.t >= lap1).map(|s| s.cmd.input.torque.abs()).fold(0.0, f64::max);
    assert!(late < 0.5 * mmax, "max |M| after lap 1: {late}");
    inputs_within_limits(&o);
    // without the disturbance observer the same wind costs far more
    let mut off = opts.clone();
    off.config.estimator.observer_gain = 0.0;
    let m_off = run(Scenario::Circle, &off, |_, _| {}).metrics;
    assert!(m_off.rms_tracking_error_m.unwrap() > 3.0 * m.rms_tracking_error_m.unwrap(), "{m_off:?}");
}

#[test]
fn the_papers_literal_choices_do_worse() {
    let ours = run(Scenario::P2p, &Options::default(), |_, _| {}).metrics;
    let paper = run(Scenario::P2p, &Options { paper: true, ..Default::default() }, |_, _| {}).metrics;
    // the step target tilts the vehicle far beyond the smooth reference's need
    assert!(paper.max_abs_theta_rad > ours.max_abs_theta_rad + 0.3, "{paper:?}");
}

#[test]
fn solvers_give_the_same_flight() {
    let a = run(Scenario::P2p, &Options::default(), |_, _| {});
    let b = run(
        Scenario::P2p,
        &Options { solver: planar_offboard::control::SolverKind::Clarabel, ..Default::default() },
        |_, _| {},
    );
    let (ea, eb) = (a.runs[0].samples.last().unwrap(), b.runs[0].samples.last().unwrap());
    assert!((ea.x - eb.x).norm() < 1e-4, "{} vs {}", ea.x, eb.x);
}

#[test]
fn p2p_is_contracting_by_the_tangent_method() {
    let e = scenario_exponents(Scenario::P2p, &Options::default(), Method::Tangent, 1e-6, 0.0);
    assert!(e.spectrum[0] < 0.0, "{e:?}");
    assert!(e.lambda1_power < 0.0, "{e:?}");
}
