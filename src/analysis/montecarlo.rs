//! Monte Carlo of the closed loop (issue 12): many flights to one target
//! from random starts, each on a random plant (mass and inertia off the
//! model, measurement delay, rotor lag, wind, noise on or off), judged by
//! what a user asks of a controller: there and settled in time, never
//! through the ground, inputs always within their limits.
//!
//! Pure: a case is a function of (seed, index), a flight a function of its
//! case and the config; [`run`] flies them on all cores (rayon) and the
//! result does not depend on how many.

use super::interval::Rate;
use super::sim::{ClosedLoop, Disturbances};
use crate::config::Config;
use crate::control::barrier::SafeBox;
use crate::control::SolverKind;
use crate::reference::{RefPoint, Reference};
use nalgebra::Vector2;
use planar_sim::disturbance::{Noise, NoiseStd, Wind};
use planar_sim::realism::Realism;
use planar_sim::{PlanarParams, State};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// The target every flight goes to (m): 20 m up, so that starts ±20 m
/// around it are on or above the ground.
pub const TARGET: Vector2<f64> = Vector2::new(0.0, 20.0);
/// How long each flight lasts, and by when it must have settled (s).
pub const DURATION: f64 = 15.0;
/// "There": within this distance of the target (m).
pub const RADIUS: f64 = 0.1;

/// The box the cases are drawn from (uniformly, each independently).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CaseBox {
    /// Start position within ± this of the target, cut at the ground (m).
    pub position: f64,
    /// Start velocity components within ± this (m/s).
    pub velocity: f64,
    /// Start pitch within ± this (rad).
    pub theta: f64,
    /// Start pitch rate within ± this (rad/s).
    pub omega: f64,
    /// Mass and inertia factors within 1 ± this.
    pub mismatch: f64,
    /// Measurement delay up to this (s; told to the controller).
    pub delay_max: f64,
    /// Rotor lag up to this (s; told to the controller).
    pub motor_tau_max: f64,
    /// Wind force up to this, any direction (N).
    pub wind_max: f64,
    /// Fly from sensors (PX4 gazebo-classic's models, the navigation
    /// filter tuned to them, [`super::nav_bench::SensedNav`]) instead of a
    /// measured state; the noise draw then scales the sensors' noise (on: 1,
    /// off: exact sensors). Issue 23.
    #[serde(default)]
    pub sensors: bool,
}

impl Default for CaseBox {
    fn default() -> Self {
        Self {
            position: 20.0,
            velocity: 5.0,
            theta: 60f64.to_radians(),
            omega: 3.0,
            mismatch: 0.3,
            delay_max: 0.02,
            motor_tau_max: 0.03,
            wind_max: 1.0,
            sensors: false,
        }
    }
}

/// One flight's start and plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Case {
    pub index: usize,
    /// [x, y, θ, ẋ, ẏ, θ̇]
    pub start: [f64; 6],
    pub mass_factor: f64,
    pub inertia_factor: f64,
    pub delay: f64,
    pub motor_tau: f64,
    pub wind: [f64; 2],
    pub noise: bool,
}

impl Case {
    /// Case `index` of the set drawn with `seed` (the same on any machine).
    pub fn draw(seed: u64, index: usize, b: &CaseBox) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(index as u64);
        let mut u = |h: f64| if h > 0.0 { rng.gen_range(-h..=h) } else { 0.0 };
        let x = TARGET.x + u(b.position);
        let y = (TARGET.y + u(b.position)).max(0.0);
        let start = [x, y, u(b.theta), u(b.velocity), u(b.velocity), u(b.omega)];
        let mass_factor = 1.0 + u(b.mismatch);
        let inertia_factor = 1.0 + u(b.mismatch);
        let delay = 0.5 * (b.delay_max + u(b.delay_max));
        let motor_tau = 0.5 * (b.motor_tau_max + u(b.motor_tau_max));
        let (w, dir) = (0.5 * (b.wind_max + u(b.wind_max)), u(std::f64::consts::PI));
        let noise = u(1.0) > 0.0;
        Self {
            index,
            start,
            mass_factor,
            inertia_factor,
            delay,
            motor_tau,
            wind: [w * dir.cos(), w * dir.sin()],
            noise,
        }
    }

    /// No vehicle with this plant could keep off the ground from this
    /// start. Its best case: the rotors spin up from rest (first-order, its
    /// lag τ) to the full thrust F_MAX, and the body levels as fast as the
    /// full torque M_MAX turns it. The torque comes from the same lagged
    /// rotors, so from rest |M(t)| ≤ M_MAX(1 − e^{−t/τ}) whatever is
    /// commanded within the limits, and θ stays within the reach of
    /// θ₀ + ω₀t ± α(t²/2 − τt + τ²(1 − e^{−t/τ})) (α = M_MAX/J; ± ½αt²
    /// without lag). The upward acceleration is then at most
    /// F(t)·cos(least |θ| reachable)/m − g. If even that meets the ground, no
    /// controller could avoid it: a bound from the physics alone (full
    /// thrust and full torque at once, no delay, are more than any
    /// controller has), so such a case is not the controller's failure; the
    /// draw keeps it and the summary says so.
    pub fn ground_unavoidable(&self, model: &PlanarParams) -> bool {
        let (mut y, mut v) = (self.start[1], self.start[4]);
        let m = model.mass * self.mass_factor;
        let alpha = model.torque_max / (model.inertia * self.inertia_factor);
        let (th0, w0) = (self.start[2], self.start[5]);
        let h = 1e-4;
        let mut t = 0.0;
        while v < 0.0 {
            let thrust = if self.motor_tau > 0.0 {
                model.thrust_max * (1.0 - (-t / self.motor_tau).exp())
            } else {
                model.thrust_max
            };
            let tau = self.motor_tau;
            let reach = if tau > 0.0 {
                alpha * (0.5 * t * t - tau * t + tau * tau * (1.0 - (-t / tau).exp()))
            } else {
                0.5 * alpha * t * t
            };
            let (lo, hi) = (th0 + w0 * t - reach, th0 + w0 * t + reach);
            let least = if lo <= 0.0 && hi >= 0.0 { 0.0 } else { lo.abs().min(hi.abs()) };
            let a = thrust * least.min(std::f64::consts::FRAC_PI_2).cos() / m - model.gravity;
            y += v * h + 0.5 * a * h * h;
            v += a * h;
            t += h;
            if y < 0.0 {
                return true;
            }
        }
        false
    }

    pub fn realism(&self) -> Realism {
        Realism {
            mass_factor: self.mass_factor,
            inertia_factor: self.inertia_factor,
            delay: self.delay,
            motor_tau: self.motor_tau,
        }
    }
}

/// Why a flight failed (the first reason found, in this order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Failure {
    /// Below the ground (y < 0) at some step.
    Ground,
    /// An input outside the actuator limits (never expected: the QPs' rows).
    InputLimit,
    /// Not within the radius of the target at the end, or it left it again.
    NotSettled,
}

impl Failure {
    /// Its name in the CSV and JSON (as serde writes it).
    pub fn name(self) -> &'static str {
        match self {
            Self::Ground => "ground",
            Self::InputLimit => "input-limit",
            Self::NotSettled => "not-settled",
        }
    }
}

/// How one flight went.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Flight {
    pub case: Case,
    pub failure: Option<Failure>,
    /// From this time on within [`RADIUS`] of the target (s; NaN: never).
    pub settle_time: f64,
    pub peak_tilt: f64,
    pub final_error: f64,
    pub lowest: f64,
    pub fallbacks: usize,
}

/// Fly one case with `config` (the controller told the delay and the lag,
/// never the mass and inertia), from a measured state.
pub fn fly(case: &Case, config: &Config, seed: u64) -> Flight {
    fly_from(case, config, seed, false)
}

/// [`fly`], from sensors when `sensors` ([`CaseBox::sensors`]): the
/// controller's state is the navigation filter's estimate, started at the
/// case's start (a filter that had converged before the vehicle was thrown
/// there; the sensors' biases it has to learn), EKF2 tuned to the sensors
/// ([`super::nav_bench::tuned`]) and the fixes claiming their true accuracy.
pub fn fly_from(case: &Case, config: &Config, seed: u64, sensors: bool) -> Flight {
    let std = if case.noise { NoiseStd::REFERENCE } else { NoiseStd::default() };
    let mut cfg = config.told_noise(&std);
    cfg.estimator.delay = case.delay;
    cfg.controller.motor_tau = case.motor_tau;
    let dt = 0.01;
    let mut cl = ClosedLoop {
        disturbances: Disturbances { wind: Wind { force: case.wind, ..Default::default() } },
        ..ClosedLoop::new(&cfg, SolverKind::Exact, Reference::Step(TARGET))
    }
    .with_realism(&case.realism());
    // The ground is a fence face the controller knows (as a vehicle's
    // floor, GF_FLOOR): its barrier brakes a fall as hard as the thrust allows.
    cl.controller.cascade.set_fence(Some(SafeBox { x: (f64::NEG_INFINITY, f64::INFINITY), y: (0.0, f64::INFINITY) }));
    let case_seed = seed ^ (case.index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let mut noise = Noise::new(std, case_seed);
    let mut sensed = sensors.then(|| {
        let mut sc = planar_sim::sensors::SensorConfig::with_scale(if case.noise { 1.0 } else { 0.0 });
        (sc.gps.eph, sc.gps.epv) = (0.0, 0.0);
        let n = super::nav_bench::planar_sim_noise();
        let tuned = super::nav_bench::tuned(&n);
        // exact sensors (scale 0) send their fixes undelayed (planar_sim::sensors)
        // (and have no error to model)
        let nav = crate::config::NavSettings {
            gps_delay: if case.noise { tuned.gps_delay } else { 0.0 },
            gps_gm_tau: if case.noise { tuned.gps_gm_tau } else { 0.0 },
            ..tuned
        };
        let p = crate::control::nav::NavParams::for_config(&cfg.model, &nav);
        super::nav_bench::SensedNav::new(sc, p, &State::from_row_slice(&case.start), 0.01, case_seed)
    });
    let params = cl.params;
    let steps = (DURATION / dt).round() as usize;
    let mut x = State::from_row_slice(&case.start);
    let mut cs: super::sim::ControllerState = Default::default();
    let (mut settle, mut peak, mut lowest, mut fallbacks) = (f64::NAN, 0.0f64, f64::INFINITY, 0);
    let mut input_fault = false;
    let r = RefPoint::still(TARGET);
    for k in 0..=steps {
        let t = k as f64 * dt;
        let err = (Vector2::new(x[0], x[1]) - r.p).norm();
        if err < RADIUS {
            if settle.is_nan() {
                settle = t;
            }
        } else {
            settle = f64::NAN;
        }
        peak = peak.max(x[2].abs());
        lowest = lowest.min(x[1]);
        if k == steps || !x.iter().all(|v| v.is_finite()) {
            break;
        }
        let y = match sensed.as_mut() {
            Some(s) => {
                let u = cs.applied;
                s.measure(&x, (t * 1e6).round() as u64, (u.thrust, u.torque)).unwrap_or(x)
            }
            None => noise.measure(&x),
        };
        let (xn, next, cmd) = cl.step(t, &x, &y, &cs);
        let u = next.applied;
        input_fault |=
            !(u.thrust >= 0.0 && u.thrust <= params.thrust_max + 1e-9 && u.torque.abs() <= params.torque_max + 1e-9);
        fallbacks += cmd.faults.any() as usize;
        x = xn;
        cs = next;
    }
    let final_error = (Vector2::new(x[0], x[1]) - r.p).norm();
    let failure = if lowest < 0.0 {
        Some(Failure::Ground)
    } else if input_fault {
        Some(Failure::InputLimit)
    } else if settle.is_nan() || !(final_error < RADIUS) {
        Some(Failure::NotSettled)
    } else {
        None
    };
    Flight { case: *case, failure, settle_time: settle, peak_tilt: peak, final_error, lowest, fallbacks }
}

/// Fly cases `0..n` of `seed` on all cores; `progress` is called after each
/// flight (from any thread).
pub fn run(n: usize, seed: u64, b: &CaseBox, config: &Config, progress: &(dyn Fn() + Sync)) -> Vec<Flight> {
    run_range(0..n, seed, b, config, progress)
}

/// Fly cases `range` of `seed` on all cores (a shard: the same flights as
/// those indices of [`run`], whatever the split or the thread count).
pub fn run_range(
    range: Range<usize>,
    seed: u64,
    b: &CaseBox,
    config: &Config,
    progress: &(dyn Fn() + Sync),
) -> Vec<Flight> {
    range
        .into_par_iter()
        .map(|i| {
            let f = fly_from(&Case::draw(seed, i, b), config, seed, b.sensors);
            progress();
            f
        })
        .collect()
}

/// The numbers a person reads off a Monte Carlo.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub n: usize,
    pub seed: u64,
    pub case_box: CaseBox,
    pub successes: usize,
    pub success_rate: f64,
    pub failures_ground: usize,
    /// Of the ground failures, those no vehicle could have avoided
    /// ([`Case::ground_unavoidable`]).
    pub failures_ground_unavoidable: usize,
    /// Successes among the flights that could succeed at all.
    pub success_rate_possible: f64,
    pub failures_input_limit: usize,
    pub failures_not_settled: usize,
    /// Settle time percentiles over the successes: 50, 90, 99, 100 (s).
    pub settle_time_percentiles_s: [f64; 4],
    /// Peak tilt percentiles over all flights: 50, 90, 99, 100 (rad).
    pub peak_tilt_percentiles_rad: [f64; 4],
    pub fallbacks: usize,
    /// Clopper–Pearson 95 % intervals of the rates.
    pub ci95: Intervals,
    /// The failed flights (up to 20), worst first (largest final error).
    pub worst: Vec<Flight>,
}

/// The summary's rates with their exact 95 % intervals.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Intervals {
    pub success: Rate,
    /// Successes of the flights that could succeed at all.
    pub success_possible: Rate,
    pub ground: Rate,
    /// Ground failures some vehicle could have avoided, of the possible.
    pub ground_avoidable: Rate,
    pub input_limit: Rate,
    pub not_settled: Rate,
}

/// A flight as a row of the shard files: the flight and whether its case
/// is one no vehicle could keep off the ground ([`Case::ground_unavoidable`]
/// with the config's model, so the merge needs no config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub flight: Flight,
    pub ground_unavoidable: bool,
}

impl Row {
    pub fn of(flight: Flight, model: &PlanarParams) -> Self {
        Self { ground_unavoidable: flight.case.ground_unavoidable(model), flight }
    }
}

fn percentiles(mut v: Vec<f64>) -> [f64; 4] {
    if v.is_empty() {
        return [f64::NAN; 4];
    }
    v.sort_by(f64::total_cmp);
    let at = |p: f64| v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    [at(0.5), at(0.9), at(0.99), at(1.0)]
}

pub fn summarize(flights: &[Flight], seed: u64, b: &CaseBox, model: &PlanarParams) -> Summary {
    let rows: Vec<Row> = flights.iter().map(|f| Row::of(*f, model)).collect();
    summarize_rows(&rows, seed, b)
}

/// [`summarize`] of rows (each knows whether its case was hopeless).
pub fn summarize_rows(rows: &[Row], seed: u64, b: &CaseBox) -> Summary {
    let flights: Vec<Flight> = rows.iter().map(|r| r.flight).collect();
    let ok: Vec<&Flight> = flights.iter().filter(|f| f.failure.is_none()).collect();
    let count = |w: Failure| flights.iter().filter(|f| f.failure == Some(w)).count();
    let mut worst: Vec<Flight> = flights.iter().filter(|f| f.failure.is_some()).copied().collect();
    worst.sort_by(|a, b| b.final_error.total_cmp(&a.final_error));
    worst.truncate(20);
    let unavoidable = rows.iter().filter(|r| r.flight.failure == Some(Failure::Ground) && r.ground_unavoidable).count();
    let possible = flights.len() - unavoidable;
    let cp = |k: usize, n: usize| Rate::clopper_pearson(k as u64, n as u64, 0.95);
    let ci95 = Intervals {
        success: cp(ok.len(), flights.len()),
        success_possible: cp(ok.len(), possible),
        ground: cp(count(Failure::Ground), flights.len()),
        ground_avoidable: cp(count(Failure::Ground) - unavoidable, possible),
        input_limit: cp(count(Failure::InputLimit), flights.len()),
        not_settled: cp(count(Failure::NotSettled), flights.len()),
    };
    let flights = &flights[..];
    Summary {
        n: flights.len(),
        seed,
        case_box: *b,
        successes: ok.len(),
        success_rate: if flights.is_empty() { f64::NAN } else { ok.len() as f64 / flights.len() as f64 },
        failures_ground: count(Failure::Ground),
        failures_ground_unavoidable: unavoidable,
        success_rate_possible: if possible == 0 { f64::NAN } else { ok.len() as f64 / possible as f64 },
        failures_input_limit: count(Failure::InputLimit),
        failures_not_settled: count(Failure::NotSettled),
        settle_time_percentiles_s: percentiles(ok.iter().map(|f| f.settle_time).collect()),
        peak_tilt_percentiles_rad: percentiles(flights.iter().map(|f| f.peak_tilt).collect()),
        fallbacks: flights.iter().map(|f| f.fallbacks).sum(),
        ci95,
        worst,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cases_are_reproducible_and_inside_the_box() {
        let b = CaseBox::default();
        assert_eq!(Case::draw(7, 3, &b), Case::draw(7, 3, &b));
        assert_ne!(Case::draw(7, 3, &b), Case::draw(7, 4, &b));
        for i in 0..500 {
            let c = Case::draw(1, i, &b);
            assert!((c.start[0] - TARGET.x).abs() <= 20.0 && c.start[1] >= 0.0 && c.start[1] <= TARGET.y + 20.0);
            assert!(c.start[2].abs() <= b.theta && c.start[5].abs() <= 3.0);
            assert!((0.7..=1.3).contains(&c.mass_factor) && (0.7..=1.3).contains(&c.inertia_factor));
            assert!((0.0..=0.02).contains(&c.delay) && (0.0..=0.03).contains(&c.motor_tau));
            assert!(c.wind[0].hypot(c.wind[1]) <= 1.0 + 1e-12);
        }
    }

    /// Flown from sensors (issue 23): the first 60 flights of the default
    /// draw all get there (the 10⁴-flight run is docs/NAVIGATION.md's), and
    /// the flights differ from those on a measured state (the sensors are flown).
    #[test]
    fn flights_from_sensors_get_there() {
        let b = CaseBox { sensors: true, ..CaseBox::default() };
        let config = Config::default();
        let mut differ = 0;
        for i in 0..60 {
            let case = Case::draw(1, i, &b);
            let f = fly_from(&case, &config, 1, true);
            let possible = !case.ground_unavoidable(&config.model);
            assert!(!possible || f.failure.is_none(), "flight {i}: {f:?}");
            differ += (f.settle_time != fly(&case, &config, 1).settle_time) as usize;
        }
        assert!(differ > 30, "only {differ} of 60 flights changed with the sensors");
    }

    /// The ten possible flights of seed 1's 10⁴ that session 12 lost from
    /// sensors (three lost the state, one hit the ground, six kept
    /// swinging on the hardest plants), all from the filter integrating
    /// the accelerometer as instantaneous samples half a step late
    /// (docs/MONTECARLO.md): each gets there, as on a measured state.
    #[test]
    fn the_ten_starts_lost_from_sensors_in_session_12_settle() {
        let b = CaseBox { sensors: true, ..CaseBox::default() };
        let config = Config::default();
        for i in [9175, 1015, 5480, 3016, 1778, 5432, 4807, 4421, 7968, 4360] {
            let case = Case::draw(1, i, &b);
            assert!(!case.ground_unavoidable(&config.model), "flight {i} is possible");
            let f = fly_from(&case, &config, 1, true);
            assert!(f.failure.is_none(), "flight {i}: {f:?}");
        }
    }

    #[test]
    fn a_start_at_the_target_on_the_ideal_plant_succeeds_at_once() {
        let case = Case {
            index: 0,
            start: [TARGET.x, TARGET.y, 0.0, 0.0, 0.0, 0.0],
            mass_factor: 1.0,
            inertia_factor: 1.0,
            delay: 0.0,
            motor_tau: 0.0,
            wind: [0.0, 0.0],
            noise: false,
        };
        let f = fly(&case, &Config::default(), 1);
        assert_eq!(f.failure, None, "{f:?}");
        assert_eq!(f.settle_time, 0.0);
        // and a start below the ground's reach fails for the ground, which
        // no vehicle could have avoided
        let falling = Case { start: [0.0, 0.05, 0.0, 0.0, -5.0, 0.0], ..case };
        assert_eq!(fly(&falling, &Config::default(), 1).failure, Some(Failure::Ground));
        let model = PlanarParams::default();
        assert!(falling.ground_unavoidable(&model));
        // 5 m/s down needs 5²/(2·(40 − 9.81)) = 0.41 m at full thrust from rest
        assert!(!Case { start: [0.0, 0.45, 0.0, 0.0, -5.0, 0.0], ..case }.ground_unavoidable(&model));
        assert!(Case { start: [0.0, 0.40, 0.0, 0.0, -5.0, 0.0], ..case }.ground_unavoidable(&model));
        // a lag leaves less
        assert!(Case { start: [0.0, 0.45, 0.0, 0.0, -5.0, 0.0], motor_tau: 0.03, ..case }.ground_unavoidable(&model));
    }

    /// The torque spins up with the rotors too: flight 5021 of the default
    /// draw (0.57 m up, falling at 4.9 m/s, 48° tilted and turning away,
    /// J×1.22, 10 ms of lag), which reaches 17 mm below the ground, cannot
    /// level in time even at full thrust and full torque once both lag; with
    /// the torque taken as instant it would have counted as avoidable. Less
    /// tilted (40°), the same fall is avoidable.
    #[test]
    fn the_torque_lags_with_the_rotors_in_the_ground_bound() {
        let model = PlanarParams::default();
        let case = Case {
            index: 5021,
            start: [14.26, 0.56897, -0.84455, 4.673, -4.92207, -0.86010],
            mass_factor: 0.89659,
            inertia_factor: 1.21507,
            delay: 0.0074,
            motor_tau: 0.0099543,
            wind: [0.0, 0.0],
            noise: false,
        };
        assert!(case.ground_unavoidable(&model));
        let mut less = case;
        less.start[2] = -0.7;
        assert!(!less.ground_unavoidable(&model));
    }
}
