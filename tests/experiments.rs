//! The paper's experiments with the default config hold the targets.

use planar_offboard::analysis::experiment::{run, Options, Scenario};
use planar_offboard::analysis::lyapunov::{scenario_exponents, scenario_exponents_with, Method};
use planar_offboard::config::Config;
use planar_offboard::control::SwitchRule;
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

/// The ideal circle to the classical anchor's precision (feedback
/// linearisation with integral action: 4.5 µm) at the torque the circle
/// needs (p-p ≤ 0.05 N·m): the law evaluated at the middle of the step its
/// input is held over (1.4 µm; 0.107 mm at the step's start).
#[test]
fn the_ideal_circle_is_flown_to_the_classical_anchors_precision() {
    let m = run(Scenario::Circle, &Options::default(), |_, _| {}).metrics;
    let (rms, pp) = (m.rms_tracking_error_m.unwrap(), m.torque_pp_last_lap_nm.unwrap());
    assert!(rms <= 4.5e-6 && pp <= 0.05, "RMS {rms} m, torque p-p {pp} N·m");
    let mut start = Options::default();
    start.config.controller.midpoint = false;
    let at_start = run(Scenario::Circle, &start, |_, _| {}).metrics.rms_tracking_error_m.unwrap();
    assert!(at_start > 20.0 * rms, "at the step's start {at_start} m, at its middle {rms} m");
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
    off.config.estimator.disturbance_noise = 0.0;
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
    let e = scenario_exponents(Scenario::P2p, &Options::default(), Method::Tangent, 1e-6, 0);
    assert!(e.spectrum[0] < 0.0, "{e:?}");
    assert!(e.lambda1_power < 0.0, "{e:?}");
}

/// The `lyapunov` command's defaults: the piecewise Jacobian, ε = 1e-9, the
/// window repeated twice after one that aligns the vectors.
fn default_lyapunov(opts: &Options, eps: f64) -> planar_offboard::analysis::lyapunov::Exponents {
    scenario_exponents(Scenario::P2p, opts, Method::Piecewise, eps, 2)
}

#[test]
fn p2p_lambda1_is_negative_and_power_iteration_agrees_with_qr() {
    let e = default_lyapunov(&Options::default(), 1e-9);
    let (p, q) = (e.lambda1_power, e.spectrum[0]);
    assert!(p < 0.0 && q < 0.0, "{e:?}");
    assert!((p - q).abs() <= 0.05 * q.abs(), "power {p} vs QR {q}");
    // The slowest modes are the estimator's disturbance observer's (−0.80 /s
    // with the defaults, see docs/LYAPUNOV.md).
    assert!((-0.9..-0.7).contains(&q), "{q}");
}

#[test]
fn with_the_estimator_lambda1_does_not_depend_on_the_side_of_a_switch() {
    // The slowest modes are the (smooth) estimator's: the other one-sided
    // linearisation gives the same lambda_1 once its vectors have converged.
    let a = default_lyapunov(&Options::default(), 1e-9).spectrum[0];
    let e = scenario_exponents_with(Scenario::P2p, &Options::default(), Method::Piecewise, 1e-9, 8, SwitchRule::Active);
    let (p, q) = (e.lambda1_power, e.spectrum[0]);
    assert!((p - q).abs() <= 0.05 * q.abs(), "power {p} vs QR {q}");
    assert!((q - a).abs() <= 0.05 * a.abs(), "{q} vs {a}");
}

#[test]
fn piecewise_lambda1_does_not_depend_on_the_perturbation_size() {
    let l: Vec<f64> =
        [1e-8, 1e-9, 1e-10].iter().map(|&eps| default_lyapunov(&Options::default(), eps).spectrum[0]).collect();
    for v in &l {
        assert!((v - l[1]).abs() <= 0.05 * l[1].abs(), "{l:?}");
    }
}

#[test]
fn without_the_estimator_lambda1_is_the_controllers_and_the_methods_agree() {
    let e = default_lyapunov(&no_estimator(), 1e-9);
    let (p, q) = (e.lambda1_power, e.spectrum[0]);
    assert!((p - q).abs() <= 0.01 * q.abs(), "power {p} vs QR {q}");
    assert!((-2.5..-1.5).contains(&q), "{q}");
}

fn no_estimator() -> Options {
    let mut opts = Options::default();
    opts.config.estimator.enabled = false;
    opts.config.estimator.disturbance_noise = 0.0;
    opts
}

#[test]
fn converge_second_run_catches_up_inside_the_limits() {
    let opts = Options::default();
    let o = run(Scenario::Converge, &opts, |_, _| {});
    let m = &o.metrics;
    assert!(m.second_run_final_error_m.unwrap() < 1e-4, "{m:?}");
    assert!(m.second_run_settle_time_0p1m_s.unwrap() < 4.0, "{m:?}");
    // the attitude loop follows the tilt limit without overshooting it
    assert!(m.second_run_max_abs_theta_rad.unwrap() <= opts.config.controller.tilt_max + 1e-3, "{m:?}");
    inputs_within_limits(&o);
    // the distance between the runs falls by more than five orders of magnitude
    let (d0, d1) = (o.distance[0].1, o.distance.last().unwrap().1);
    assert!(d1 < 1e-5 * d0, "{d0} -> {d1}");
}

#[test]
fn converge_without_the_shaped_saturation_aware_position_level_oscillates_at_the_tilt_limit() {
    let mut opts = Options::default();
    let c = &mut opts.config.controller;
    c.saturation_aware = false;
    c.approach_accel = f64::INFINITY;
    c.approach_speed = f64::INFINITY;
    c.attitude_approach_fraction = f64::INFINITY;
    let o = run(Scenario::Converge, &opts, |_, _| {});
    let m = &o.metrics;
    // the unshaped CLF demands more than the thrust can give and the run from
    // (5,5) swings between the tilt limits for most of the run
    // (NaN: never within 0.1 m to the end)
    assert!(!(m.second_run_settle_time_0p1m_s.unwrap() <= 8.0), "{m:?}");
    assert!(m.second_run_tilt_limited_steps.unwrap() > 300, "{m:?}");
}

#[test]
fn converge_tail_decays_at_the_rate_of_the_controllers_lambda1() {
    // The estimator's modes are not excited by the converge runs: without it
    // the two runs are the same to rounding.
    let (a, b) =
        (run(Scenario::Converge, &Options::default(), |_, _| {}), run(Scenario::Converge, &no_estimator(), |_, _| {}));
    for (p, q) in a.distance.iter().zip(&b.distance) {
        assert!((p.1 - q.1).abs() <= 1e-9 * (1.0 + p.1), "t={}: {} vs {}", p.0, p.1, q.1);
    }
    // ...so the tail is to be compared with the controller's own exponent,
    // whose two one-sided values (the trajectory rides the position row's
    // switching surface) bracket it, to 10%.
    let rate = a.metrics.convergence_rate_per_s.unwrap();
    let in_use = -default_lyapunov(&no_estimator(), 1e-9).spectrum[0];
    let active =
        -scenario_exponents_with(Scenario::P2p, &no_estimator(), Method::Piecewise, 1e-9, 2, SwitchRule::Active)
            .spectrum[0];
    let (lo, hi) = (in_use.min(active), in_use.max(active));
    assert!(rate > 0.9 * lo && rate < 1.1 * hi, "tail rate {rate} vs one-sided lambda_1 {in_use}, {active}");
}

/// A raw step target 36 m away (no smooth path: the paper's kind of target,
/// or a trajectory setpoint far from the vehicle): the shaped,
/// saturation-aware cascade flies it within the tilt limit, without
/// swinging, and settles on it.
#[test]
fn a_raw_step_target_far_away_is_flown_inside_the_limits() {
    use planar_offboard::analysis::sim::{simulate, ClosedLoop};
    use planar_offboard::control::SolverKind;
    use planar_offboard::reference::Reference;
    use planar_offboard::sim::disturbance::Noise;
    use planar_sim::State;
    let cfg = Config::default();
    let target = nalgebra::Vector2::new(30.0, 20.0);
    let mut cl = ClosedLoop::new(&cfg, SolverKind::Exact, Reference::Step(target));
    let samples = simulate(&mut cl, State::zeros(), 2000, &mut Noise::new(NoiseStd::default(), 1), |_| {});
    let err = |s: &planar_offboard::analysis::sim::Sample| (s.x.fixed_rows::<2>(0) - target).norm();
    let last = samples.last().unwrap();
    assert!(err(last) < 1e-3, "{} m off at 20 s", err(last));
    let tilt = samples.iter().map(|s| s.x[2].abs()).fold(0.0, f64::max);
    assert!(tilt <= cfg.controller.tilt_max + 1e-3, "max tilt {tilt}");
    for s in &samples {
        let u = s.cmd.input;
        assert!(u.thrust >= 0.0 && u.thrust <= cfg.model.thrust_max && u.torque.abs() <= cfg.model.torque_max);
        assert!(!s.cmd.faults.any(), "{:?} at {}", s.cmd.faults, s.t);
    }
    // no swinging: the distance to the target never grows by more than 5 cm
    // once it has started to fall, and the tilt changes sign at most twice
    let mut best = f64::INFINITY;
    for s in &samples {
        let e = err(s);
        assert!(e <= best + 0.05 || best == f64::INFINITY, "distance grew to {e} from {best} at {}", s.t);
        best = best.min(e);
    }
    let flips =
        samples.windows(2).filter(|w| w[0].x[2].abs() > 0.05 && w[0].x[2].signum() != w[1].x[2].signum()).count();
    assert!(flips <= 2, "{flips} tilt reversals");
}
