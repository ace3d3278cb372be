//! The paper's scenarios and the metrics we judge them by.

use super::sim::{simulate, ClosedLoop, Disturbances, Sample};
use crate::config::Config;
use crate::control::barrier::SafeBox;
use crate::control::SolverKind;
use crate::reference::{Circle, PathLimits, Reference};
use nalgebra::Vector2;
use planar_sim::disturbance::{Noise, NoiseStd, Wind};
use planar_sim::realism::Realism;
use planar_sim::State;
use serde::Serialize;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Scenario {
    /// (0,0) → (50,50) in 10 s.
    P2p,
    /// Circle of radius 10 m, three laps.
    Circle,
    /// Starts (0,0) and (5,5) on the same reference to (50,50).
    Converge,
    /// The p2p path with a fence across it (x ≤ 30 m) and the circle with
    /// one across it (x ≤ 6 m): the controller's barriers alone (no guidance
    /// moves the targets) keep the vehicle inside.
    Fence,
}

/// Everything an experiment run depends on.
#[derive(Debug, Clone)]
pub struct Options {
    pub config: Config,
    pub solver: SolverKind,
    /// The paper's literal choices: zero-force objective, step reference, no tilt limit.
    pub paper: bool,
    pub wind: Wind,
    pub noise: NoiseStd,
    pub seed: u64,
    pub dt: f64,
    /// Circle speed (m/s).
    pub circle_speed: f64,
    /// The plant off the controller's model: mass and inertia factors, the
    /// measurement delay, rotor lag (ideal by default).
    pub realism: Realism,
    /// Leave the controller's EST_DELAY and MOT_TAU as in `config`; false:
    /// the controller is told the plant's delay and rotor lag, as a user
    /// sets them for a vehicle (mass and inertia errors are never told).
    pub unmodelled: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            config: Config::default(),
            solver: SolverKind::Exact,
            paper: false,
            wind: Wind::default(),
            noise: NoiseStd::default(),
            seed: 1,
            dt: 0.01,
            circle_speed: 5.0,
            realism: Realism::default(),
            unmodelled: false,
        }
    }
}

pub const P2P_START: Vector2<f64> = Vector2::new(0.0, 0.0);
pub const P2P_TARGET: Vector2<f64> = Vector2::new(50.0, 50.0);
pub const P2P_DURATION: f64 = 10.0;
pub const CONVERGE_SECOND_START: Vector2<f64> = Vector2::new(5.0, 5.0);
pub const CIRCLE_RADIUS: f64 = 10.0;
pub const CIRCLE_LAPS: f64 = 3.0;
/// The fence of the p2p run of `experiment fence`: a wall at x = 30 m.
pub const P2P_FENCE: SafeBox = SafeBox { x: (f64::NEG_INFINITY, 30.0), y: (f64::NEG_INFINITY, f64::INFINITY) };
/// The fence of the circle run: a wall at x = 6 m across the circle (x ∈ [−10, 10]).
pub const CIRCLE_FENCE: SafeBox = SafeBox { x: (f64::NEG_INFINITY, 6.0), y: (f64::NEG_INFINITY, f64::INFINITY) };

/// The circle of the experiments: centre (0, 10), starting from rest at its
/// lowest point (the origin), speed ramped up over 3 s.
pub fn paper_circle(speed: f64) -> Circle {
    Circle {
        center: Vector2::new(0.0, CIRCLE_RADIUS),
        radius: CIRCLE_RADIUS,
        speed,
        phase0: -std::f64::consts::FRAC_PI_2,
        ramp: 3.0,
        start: 0.0,
    }
}

/// One simulated flight.
#[derive(Debug, Clone)]
pub struct Run {
    pub label: String,
    pub samples: Vec<Sample>,
}

#[derive(Debug, Clone, Serialize, Default)]
pub struct Metrics {
    pub scenario: String,
    pub solver: String,
    pub paper: bool,
    pub duration_s: f64,
    pub reference_duration_s: f64,
    pub final_position_error_m: f64,
    /// Time after which the tracking error stays below 0.1 m (NaN if never).
    pub settle_time_0p1m_s: f64,
    pub max_abs_theta_rad: f64,
    pub theta_pp_last3s_rad: f64,
    pub torque_pp_last3s_nm: f64,
    pub thrust_min_n: f64,
    pub thrust_max_n: f64,
    pub torque_max_abs_nm: f64,
    /// ∫ (F² + M²) dt
    pub control_energy: f64,
    pub slack_max: f64,
    pub qp_fallbacks: usize,
    pub tilt_limited_steps: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rms_tracking_error_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_tracking_error_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub torque_pp_last_lap_nm: Option<f64>,
    /// circle: standard deviation of the torque over the last lap (N·m): what
    /// the motors feel of the sensor noise the controller passes through.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub torque_std_last_lap_nm: Option<f64>,
    /// converge: fitted decay rate of the distance between the two runs over
    /// its tail, where it is below 1e-3 of its start (1/s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub convergence_rate_per_s: Option<f64>,
    /// converge: the run from (5,5), its error at the end, the time after
    /// which its tracking error stays below 0.1 m, its largest tilt, and its
    /// steps with a limit shaping the thrust vector.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub second_run_final_error_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub second_run_settle_time_0p1m_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub second_run_max_abs_theta_rad: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub second_run_tilt_limited_steps: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub second_run_qp_fallbacks: Option<usize>,
    /// fence: the smallest distance inside the fence over the run (m;
    /// negative: outside), and the steps a barrier row shaped the force;
    /// the same for the circle run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fence_min_distance_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fence_barrier_steps: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub circle_fence_min_distance_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub circle_fence_barrier_steps: Option<usize>,
}

pub struct Outcome {
    pub scenario: Scenario,
    pub runs: Vec<Run>,
    pub metrics: Metrics,
    /// converge: (t, distance) between the runs.
    pub distance: Vec<(f64, f64)>,
}

fn reference_for(scenario: Scenario, opts: &Options) -> Reference {
    let lim = PathLimits::from_config(&opts.config);
    match (scenario, opts.paper) {
        (Scenario::Fence, _) => reference_for(Scenario::P2p, opts),
        (Scenario::Circle, _) => Reference::Circle(paper_circle(opts.circle_speed)),
        (_, true) => Reference::Step(P2P_TARGET),
        (_, false) => Reference::path(P2P_START, &[P2P_TARGET], 0.0, &lim),
    }
}

fn closed_loop(scenario: Scenario, opts: &Options) -> ClosedLoop {
    let mut cfg = if opts.paper { opts.config.paper() } else { opts.config };
    if !opts.unmodelled {
        cfg.estimator.delay = opts.realism.delay;
        cfg.controller.motor_tau = opts.realism.motor_tau;
        cfg = cfg.told_noise(&opts.noise);
    }
    ClosedLoop {
        dt: opts.dt,
        disturbances: Disturbances { wind: opts.wind },
        position_only_reference: opts.paper,
        ..ClosedLoop::new(&cfg, opts.solver, reference_for(scenario, opts))
    }
    .with_realism(&opts.realism)
}

/// Number of steps a scenario runs.
pub fn steps_for(scenario: Scenario, opts: &Options) -> usize {
    let dur = match scenario {
        Scenario::Circle => paper_circle(opts.circle_speed).time_of_laps(CIRCLE_LAPS),
        Scenario::Fence => P2P_DURATION + paper_circle(opts.circle_speed).time_of_laps(CIRCLE_LAPS),
        _ => P2P_DURATION,
    };
    (dur / opts.dt).round() as usize
}

/// The closed loop and start state of a scenario (for Lyapunov analysis):
/// the model's loop, so without the effectiveness adaptation (on the model
/// it learns nothing, and its states would add modes that are neutral at
/// hover, where a thrust and a vertical force error cannot be told apart).
pub fn setup(scenario: Scenario, opts: &Options) -> (ClosedLoop, State, usize) {
    let mut opts = opts.clone();
    opts.config.estimator.thrust_gain_rate = 0.0;
    opts.config.estimator.torque_gain_rate = 0.0;
    (closed_loop(scenario, &opts), State::zeros(), steps_for(scenario, &opts))
}

/// Run a scenario; `progress(done, total)` is called as it goes.
pub fn run(scenario: Scenario, opts: &Options, mut progress: impl FnMut(usize, usize)) -> Outcome {
    if scenario == Scenario::Fence {
        return run_fence(opts, progress);
    }
    let steps = steps_for(scenario, opts);
    let starts: Vec<(String, Vector2<f64>)> = match scenario {
        Scenario::Converge => vec![("start_0_0".into(), P2P_START), ("start_5_5".into(), CONVERGE_SECOND_START)],
        Scenario::P2p => vec![("p2p".into(), P2P_START)],
        Scenario::Circle => vec![("circle".into(), P2P_START)],
        Scenario::Fence => unreachable!("run_fence"),
    };
    let total = steps * starts.len();
    let mut runs = Vec::new();
    for (i, (label, p0)) in starts.into_iter().enumerate() {
        let mut cl = closed_loop(scenario, opts);
        let mut noise = Noise::new(opts.noise, opts.seed.wrapping_add(i as u64));
        let x0 = State::new(p0.x, p0.y, 0.0, 0.0, 0.0, 0.0);
        let samples = simulate(&mut cl, x0, steps, &mut noise, |k| progress(i * steps + k + 1, total));
        runs.push(Run { label, samples });
    }
    let reference = reference_for(scenario, opts);
    let mut metrics = metrics_of(&runs[0].samples, scenario, opts, &reference);
    let mut distance = Vec::new();
    if scenario == Scenario::Converge {
        distance = runs[0].samples.iter().zip(&runs[1].samples).map(|(a, b)| (a.t, (a.x - b.x).norm())).collect();
        metrics.convergence_rate_per_s = Some(decay_rate(&distance));
        let m2 = metrics_of(&runs[1].samples, scenario, opts, &reference);
        metrics.second_run_final_error_m = Some(m2.final_position_error_m);
        metrics.second_run_settle_time_0p1m_s = Some(m2.settle_time_0p1m_s);
        metrics.second_run_max_abs_theta_rad = Some(m2.max_abs_theta_rad);
        metrics.second_run_tilt_limited_steps = Some(m2.tilt_limited_steps);
        metrics.second_run_qp_fallbacks = Some(m2.qp_fallbacks);
    }
    Outcome { scenario, runs, metrics, distance }
}

/// `experiment fence`: the p2p and the circle runs, each with a fence
/// across it ([`P2P_FENCE`], [`CIRCLE_FENCE`]) given to the controller only:
/// the reference goes on through the fence, the barriers keep the vehicle
/// inside. Metrics of the p2p run, plus the fence figures of both.
fn run_fence(opts: &Options, mut progress: impl FnMut(usize, usize)) -> Outcome {
    let parts = [(Scenario::P2p, P2P_FENCE, "p2p_fence"), (Scenario::Circle, CIRCLE_FENCE, "circle_fence")];
    let total = steps_for(Scenario::Fence, opts);
    let mut done = 0;
    let mut runs = Vec::new();
    let mut figures = Vec::new();
    for (i, (scenario, fence, label)) in parts.into_iter().enumerate() {
        let steps = steps_for(scenario, opts);
        let mut cl = closed_loop(scenario, opts);
        cl.controller.cascade.set_fence(Some(fence));
        let mut noise = Noise::new(opts.noise, opts.seed.wrapping_add(i as u64));
        let samples = simulate(&mut cl, State::zeros(), steps, &mut noise, |k| progress(done + k + 1, total));
        done += steps;
        let min = samples.iter().map(|s| fence.depth(Vector2::new(s.x[0], s.x[1]))).fold(f64::INFINITY, f64::min);
        let active = samples.iter().filter(|s| s.cmd.barrier_active).count();
        figures.push((min, active));
        runs.push(Run { label: label.into(), samples });
    }
    let mut metrics = metrics_of(&runs[0].samples, Scenario::P2p, opts, &reference_for(Scenario::P2p, opts));
    metrics.scenario = "fence".into();
    metrics.fence_min_distance_m = Some(figures[0].0);
    metrics.fence_barrier_steps = Some(figures[0].1);
    metrics.circle_fence_min_distance_m = Some(figures[1].0);
    metrics.circle_fence_barrier_steps = Some(figures[1].1);
    Outcome { scenario: Scenario::Fence, runs, metrics, distance: Vec::new() }
}

/// Least-squares slope of ln(distance) over the tail of the run: from the
/// first time the distance is below 1e-3 of its initial value (the runs are
/// then close enough for the small-perturbation regime), leaving out what
/// falls below 1e-12 of it (rounding) (−slope: 1/s).
pub fn decay_rate(d: &[(f64, f64)]) -> f64 {
    let d0 = d.first().map(|p| p.1).unwrap_or(0.0);
    let Some(start) = d.iter().position(|p| p.1 < 1e-3 * d0) else {
        return f64::NAN;
    };
    let pts: Vec<(f64, f64)> = d[start..].iter().filter(|p| p.1 > 1e-12 * d0).map(|p| (p.0, p.1.ln())).collect();
    if pts.len() < 10 {
        return f64::NAN;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    -sxy / sxx
}

fn peak_to_peak<'a>(it: impl Iterator<Item = &'a f64>) -> f64 {
    let (lo, hi) = it.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    if lo.is_finite() {
        hi - lo
    } else {
        0.0
    }
}

pub fn metrics_of(s: &[Sample], scenario: Scenario, opts: &Options, reference: &Reference) -> Metrics {
    let dt = opts.dt;
    let end = s.last().map(|x| x.t).unwrap_or(0.0);
    let pos = |x: &Sample| Vector2::new(x.x[0], x.x[1]);
    // Tracking error against the (true, full) reference.
    let err: Vec<f64> = s.iter().map(|x| (pos(x) - reference.at(x.t).p).norm()).collect();
    let settle = match err.iter().rposition(|&e| e > 0.1) {
        None => 0.0,
        Some(i) if i + 1 < s.len() => s[i + 1].t,
        Some(_) => f64::NAN,
    };
    let last3: Vec<&Sample> = s.iter().filter(|x| x.t >= end - 3.0 - 1e-9).collect();
    let thetas: Vec<f64> = last3.iter().map(|x| x.x[2]).collect();
    let torques: Vec<f64> = last3.iter().map(|x| x.cmd.input.torque).collect();
    let inputs = &s[..s.len().saturating_sub(1)]; // the last sample's command is never applied
    let mut m = Metrics {
        scenario: format!("{scenario:?}").to_lowercase(),
        solver: format!("{:?}", opts.solver).to_lowercase(),
        paper: opts.paper,
        duration_s: end,
        reference_duration_s: reference.end_time().min(end),
        final_position_error_m: *err.last().unwrap_or(&f64::NAN),
        settle_time_0p1m_s: settle,
        max_abs_theta_rad: s.iter().map(|x| x.x[2].abs()).fold(0.0, f64::max),
        theta_pp_last3s_rad: peak_to_peak(thetas.iter()),
        torque_pp_last3s_nm: peak_to_peak(torques.iter()),
        thrust_min_n: inputs.iter().map(|x| x.cmd.input.thrust).fold(f64::INFINITY, f64::min),
        thrust_max_n: inputs.iter().map(|x| x.cmd.input.thrust).fold(f64::NEG_INFINITY, f64::max),
        torque_max_abs_nm: inputs.iter().map(|x| x.cmd.input.torque.abs()).fold(0.0, f64::max),
        control_energy: inputs.iter().map(|x| (x.cmd.input.thrust.powi(2) + x.cmd.input.torque.powi(2)) * dt).sum(),
        slack_max: inputs.iter().map(|x| x.cmd.slack).fold(0.0, f64::max),
        qp_fallbacks: inputs.iter().filter(|x| x.cmd.faults.any()).count(),
        tilt_limited_steps: inputs.iter().filter(|x| x.cmd.limited).count(),
        ..Default::default()
    };
    if let Reference::Circle(c) = reference {
        let t1 = c.time_of_laps(1.0);
        let after: Vec<f64> = s.iter().zip(&err).filter(|(x, _)| x.t >= t1).map(|(_, e)| *e).collect();
        if !after.is_empty() {
            m.rms_tracking_error_m = Some((after.iter().map(|e| e * e).sum::<f64>() / after.len() as f64).sqrt());
            m.max_tracking_error_m = Some(after.iter().cloned().fold(0.0, f64::max));
        }
        let tl = c.time_of_laps(CIRCLE_LAPS - 1.0);
        m.torque_pp_last_lap_nm = Some(peak_to_peak(inputs.iter().filter(|x| x.t >= tl).map(|x| &x.cmd.input.torque)));
        let last: Vec<f64> = inputs.iter().filter(|x| x.t >= tl).map(|x| x.cmd.input.torque).collect();
        if !last.is_empty() {
            let mean = last.iter().sum::<f64>() / last.len() as f64;
            let var = last.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / last.len() as f64;
            m.torque_std_last_lap_nm = Some(var.sqrt());
        }
    }
    m
}
