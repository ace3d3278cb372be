//! State estimator between the measurement and the controller: a state
//! filter and the disturbance observer, sharing one model prediction.
//!
//! A constant-gain predictor–corrector (a steady-state Kalman filter with
//! diagonal gain): the estimate is propagated through the plant model with
//! the input that was applied and the disturbance estimate, then pulled
//! toward the measurement by a per-component gain in (0, 1]:
//!
//! ```text
//! x̂⁻ = Φ(x̂, u_applied, d̂, dt)      (Dormand–Prince, as the plant)
//! x̂  = x̂⁻ + K ∘ (y − x̂⁻)
//! ```
//! With exact model and input the prediction is exact, so the filter adds no
//! lag to noise-free tracking; with noise it averages over about 1/K steps.
//! Gains of 1 make it a pass-through.
//!
//! The disturbance observer compares the velocity estimate with the model's
//! prediction (which already includes the current estimate d̂):
//!
//! ```text
//! d̂ ← clamp(d̂ + L m (v̂ − v⁻), ±d_max)
//! ```
//! With the filter off (v̂ = measured v) this is the discrete momentum
//! observer `d̂ = L (m v − σ)`, `σ̇ = F[sin θ, cos θ] − [0, m g] + d̂`: a
//! constant external force is learned at rate L (1/s). Because the prediction
//! is the same Dormand–Prince step as the plant's, the zero-order hold of the
//! input is not mistaken for a disturbance. The clamp is the anti-windup.
//!
//! **Delay and rotor lag (issue 12).** With `delay` D > 0 the measurement is
//! of the state D ago (rounded to whole steps, at most
//! [`MAX_DELAY_STEPS`]` − 1`): the filter and the observer run on that
//! delayed time line, and the estimate handed to the controller is the
//! delayed one rolled forward through the inputs sent since (a predictor, as
//! the Smith predictor and PX4's EKF2 delay buffers do). With `motor_tau`
//! τ > 0 every prediction runs the rotors as the plant does (first-order lag,
//! [`Rotors`]), and the estimate carries the thrust the rotors give now
//! ([`FilterState::rotors`]); the cascade's lead needs it.

use crate::config::FilterConfig;
use crate::control::clf::wrap_angle;
use crate::control::kalman::Gains;
use nalgebra::Vector2;
use planar_sim::model::External;
use planar_sim::realism::Rotors;
use planar_sim::{Input, PlanarParams, RotorThrusts, State};

/// The longest measurement delay the predictor covers, in steps (its input
/// buffer is this long; a longer `delay` is cut to it).
pub const MAX_DELAY_STEPS: usize = 32;

/// Thrust and torque effectiveness are adapted within 1 ± this (a plant
/// from 0.6 to 2.5 times the model's mass or inertia).
pub const GAIN_ERROR_MAX: f64 = 0.6;

/// Torques below this fraction of the torque limit teach the torque
/// effectiveness little (its update is normalised by M² + (this·M_max)²).
pub const TORQUE_GAIN_NORM: f64 = 0.05;

/// The torque effectiveness is learned only from steps whose pitch
/// innovations are within this many of the measurement's σ.
pub const TORQUE_GAIN_GATE: f64 = 3.0;

/// Filter memory: the estimate and the input applied since it was made.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FilterState {
    /// The state now (the delayed estimate rolled forward over the delay).
    pub estimate: State,
    /// The input commanded for the coming step.
    pub applied: Input,
    pub disturbance: Vector2<f64>,
    /// The plant's thrust effectiveness less one: its acceleration along
    /// the thrust is (1 + this) times the model's (model mass / plant mass,
    /// or a rotor efficiency error); 0 without adaptation.
    pub thrust_gain_error: f64,
    /// The same for the torque: the plant's pitch acceleration is (1 + this)
    /// times the model's (model inertia / plant inertia); 0 without adaptation.
    pub torque_gain_error: f64,
    pub started: bool,
    /// The thrust each rotor gives now (the command's, without lag).
    pub rotors: RotorThrusts,
    /// The last measurement's innovation `y − x̂⁻` (planar order `[x, y, θ,
    /// ẋ, ẏ, θ̇]`, the angle wrapped; zeros at a start or a bad measurement),
    /// for the flight log.
    pub innovation: [f64; 6],
    /// The estimate at the last measurement's own time, and the rotors then.
    past: State,
    past_rotors: RotorThrusts,
    /// The inputs commanded since `past`, oldest first.
    sent: Sent,
}

/// A fixed ring of the inputs sent over the delay (allocation-free).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Sent {
    buf: [Input; MAX_DELAY_STEPS],
    head: usize,
    len: usize,
}

impl Sent {
    fn push(&mut self, u: Input) {
        if self.len == MAX_DELAY_STEPS {
            self.pop();
        }
        self.buf[(self.head + self.len) % MAX_DELAY_STEPS] = u;
        self.len += 1;
    }
    fn pop(&mut self) -> Option<Input> {
        (self.len > 0).then(|| {
            let u = self.buf[self.head];
            self.head = (self.head + 1) % MAX_DELAY_STEPS;
            self.len -= 1;
            u
        })
    }
    fn iter(&self) -> impl Iterator<Item = Input> + '_ {
        (0..self.len).map(|i| self.buf[(self.head + i) % MAX_DELAY_STEPS])
    }
}

impl FilterState {
    /// The closed-loop state of the ideal case (no delay, no lag), for the
    /// Lyapunov analysis: estimate, applied input, disturbance estimate.
    pub const DIM: usize = 6 + 2 + 2;
    pub fn to_array(&self, out: &mut [f64]) {
        out[..6].copy_from_slice(self.estimate.as_slice());
        out[6] = self.applied.thrust;
        out[7] = self.applied.torque;
        out[8] = self.disturbance.x;
        out[9] = self.disturbance.y;
    }
    pub fn from_array(a: &[f64]) -> Self {
        let estimate = State::from_column_slice(&a[..6]);
        Self {
            estimate,
            applied: Input::new(a[6], a[7]),
            disturbance: Vector2::new(a[8], a[9]),
            started: true,
            past: estimate,
            ..Default::default()
        }
    }

    /// The same memory, recording the input commanded for the coming step.
    pub fn with_applied(mut self, u: Input) -> Self {
        self.applied = if u.thrust.is_finite() && u.torque.is_finite() { u } else { Input::ZERO };
        self.sent.push(self.applied);
        self
    }

    /// The delay in whole steps of `dt` that `cfg.delay` asks for.
    pub fn delay_steps(cfg: &FilterConfig, dt: f64) -> usize {
        if cfg.delay > 0.0 && dt > 0.0 {
            ((cfg.delay / dt).round() as usize).min(MAX_DELAY_STEPS - 1)
        } else {
            0
        }
    }
}

/// Estimator step: the state estimate and disturbance estimate given the
/// measurement `y` (of the state `cfg.delay` ago), `dt` after the last one,
/// with rotors of lag `motor_tau` (pure). The returned memory carries both;
/// the caller records the input it then commands ([`FilterState::with_applied`]).
pub fn estimate(
    cfg: &FilterConfig,
    gains: &Gains,
    params: &PlanarParams,
    motor_tau: f64,
    mem: &FilterState,
    y: &State,
    dt: f64,
) -> FilterState {
    let y_ok = y.iter().all(|v| v.is_finite());
    let finite = |x: &State| x.iter().all(|v| v.is_finite());
    if !mem.started || !finite(&mem.estimate) || !finite(&mem.past) {
        // Nothing to predict from: take the measurement as it is, the rotors
        // as giving what was last commanded.
        let rotors = params.unmix(mem.applied);
        return FilterState {
            estimate: *y,
            applied: mem.applied,
            disturbance: Vector2::zeros(),
            thrust_gain_error: 0.0,
            torque_gain_error: 0.0,
            started: y_ok,
            rotors,
            innovation: [0.0; 6],
            past: *y,
            past_rotors: rotors,
            sent: Sent::default(),
        };
    }
    let n = FilterState::delay_steps(cfg, dt);
    let ext = external(mem.disturbance);
    let gains_then = (mem.thrust_gain_error, mem.torque_gain_error);
    let mut sent = mem.sent;
    // Without delay the measurement's time is the estimate's.
    let (mut past, past_rotors) = if n == 0 { (mem.estimate, mem.rotors) } else { (mem.past, mem.past_rotors) };
    let mut past_rotors = Rotors { tau: motor_tau, actual: past_rotors };
    // More inputs than the delay covers (it was shortened): roll them in.
    while sent.len > n + 1 {
        if let Some(u) = sent.pop() {
            past = past_rotors.step(params, effective(u, gains_then), ext, &past, dt);
        }
    }
    // The prediction to the measurement's time, with the input sent then.
    // Fewer inputs than the delay: the measurement is still of the time of
    // `past` (a delay line gives its oldest state until it has filled).
    let u_then = if sent.len == n + 1 {
        sent.pop()
    } else if n == 0 {
        Some(mem.applied)
    } else {
        None
    };
    let torque_before = params.mix(past_rotors.actual).torque;
    let pred = match u_then {
        Some(u) => past_rotors.step(params, effective(u, gains_then), ext, &past, dt),
        None => past,
    };
    let mut innovation = [0.0; 6];
    let (x, d, k, kt) = if !y_ok {
        // A bad measurement: coast on the model.
        (pred, mem.disturbance, mem.thrust_gain_error, mem.torque_gain_error)
    } else {
        for (i, v) in innovation.iter_mut().enumerate() {
            *v = if i == 2 { wrap_angle(y[2] - pred[2]) } else { y[i] - pred[i] };
        }
        // The Kalman correction per channel (kalman.rs): [p, v, b] of each
        // axis from its [p, v] innovation, [θ, ω] from theirs.
        let kt_ = &gains.translation;
        let kp_ = &gains.pitch;
        let mut corr = [0.0; 6];
        let mut db = Vector2::zeros();
        for j in 0..2 {
            let (ip, iv) = (y[j] - pred[j], y[3 + j] - pred[3 + j]);
            corr[j] = kt_[(0, 0)] * ip + kt_[(0, 1)] * iv;
            corr[3 + j] = kt_[(1, 0)] * ip + kt_[(1, 1)] * iv;
            db[j] = kt_[(2, 0)] * ip + kt_[(2, 1)] * iv;
        }
        let (ia, iw) = (wrap_angle(y[2] - pred[2]), y[5] - pred[5]);
        corr[2] = kp_[(0, 0)] * ia + kp_[(0, 1)] * iw;
        corr[5] = kp_[(1, 0)] * ia + kp_[(1, 1)] * iw;
        let x = if cfg.enabled {
            let mut x = pred;
            for i in 0..6 {
                x[i] = pred[i] + corr[i];
            }
            x
        } else {
            *y
        };
        let dv = Vector2::new(corr[3], corr[4]);
        // The thrust effectiveness takes the part of the velocity error
        // along the thrust (a mass or rotor-efficiency error scales the
        // thrust); the force observer the rest, and the parallel part only
        // when the effectiveness is not adapted.
        let thrust = u_then.map_or(0.0, |u| u.thrust);
        let along = Vector2::new(pred[2].sin(), pred[2].cos());
        let adapt = cfg.thrust_gain_rate > 0.0 && thrust > 0.1 * params.hover_thrust();
        let k = adapted(
            cfg.thrust_gain_rate,
            mem.thrust_gain_error,
            adapt.then(|| cfg.thrust_gain_rate * params.mass * along.dot(&dv) / thrust),
        );
        // The torque effectiveness from the pitch-rate error, against the
        // torque the rotors gave over the step (lagging: not the command),
        // normalised so that small torques teach little.
        let m = 0.5 * (torque_before + params.mix(past_rotors.actual).torque) * (1.0 + mem.torque_gain_error);
        let m0 = TORQUE_GAIN_NORM * params.torque_max;
        let kt = adapted(
            cfg.torque_gain_rate,
            mem.torque_gain_error,
            // only while the pitch filter is converged: in a transient its
            // rate lags the plant's, and what it teaches has the wrong sign
            u_then
                .filter(|_| {
                    ia.abs() <= TORQUE_GAIN_GATE * cfg.angle_noise && iw.abs() <= TORQUE_GAIN_GATE * cfg.rate_noise
                })
                .map(|_| cfg.torque_gain_rate * params.inertia * corr[5] * m / (m * m + m0 * m0)),
        );
        let d = if cfg.disturbance_noise > 0.0 {
            let dd = db * params.mass;
            let dd = if adapt { dd - along * along.dot(&dd) } else { dd };
            (mem.disturbance + dd).map(|c| c.clamp(-cfg.disturbance_max, cfg.disturbance_max))
        } else {
            Vector2::zeros()
        };
        (x, d, k, kt)
    };
    // Over the delay: roll the estimate forward through the inputs sent since.
    let mut now = Rotors { tau: motor_tau, actual: past_rotors.actual };
    let mut estimate = x;
    for u in sent.iter() {
        estimate = now.step(params, effective(u, (k, kt)), external(d), &estimate, dt);
    }
    FilterState {
        estimate,
        applied: mem.applied,
        disturbance: d,
        thrust_gain_error: k,
        torque_gain_error: kt,
        started: true,
        rotors: now.actual,
        innovation,
        past: x,
        past_rotors: past_rotors.actual,
        sent,
    }
}

/// An effectiveness estimate less one after a step: `old` moved by `step`
/// (`None`: nothing to learn from this step), within ±[`GAIN_ERROR_MAX`];
/// 0 when not adapted (`rate` 0).
fn adapted(rate: f64, old: f64, step: Option<f64>) -> f64 {
    if rate <= 0.0 {
        return 0.0;
    }
    step.map_or(old, |s| (old + s).clamp(-GAIN_ERROR_MAX, GAIN_ERROR_MAX))
}

/// The input as the plant takes it: thrust and torque times their effectiveness.
pub(crate) fn effective(u: Input, gains: (f64, f64)) -> Input {
    Input::new(u.thrust * (1.0 + gains.0), u.torque * (1.0 + gains.1))
}

fn external(d: Vector2<f64>) -> External {
    External { force_x: d.x, force_y: d.y, torque: 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::kalman::Noise as KNoise;

    /// One estimator step with the gains the settings design for 10 ms.
    fn est(cfg: &FilterConfig, p: &PlanarParams, tau: f64, mem: &FilterState, y: &State) -> FilterState {
        estimate(cfg, &Gains::design(&KNoise::of(cfg, p.mass), 0.01), p, tau, mem, y, 0.01)
    }
    use planar_sim::disturbance::{Noise, NoiseStd};
    use planar_sim::model::Held;
    use planar_sim::DormandPrince;

    #[test]
    fn exact_prediction_adds_no_error() {
        let p = PlanarParams::default();
        let cfg = FilterConfig::default();
        let u = Input::new(10.5, 0.2);
        let mut mem = FilterState {
            estimate: State::new(0.0, 1.0, 0.1, 1.0, 0.0, 0.0),
            applied: u,
            started: true,
            ..Default::default()
        };
        let mut x = mem.estimate;
        for _ in 0..100 {
            x = DormandPrince::step(&Held { params: &p, input: u, external: External::default() }, &x, 0.01);
            mem = est(&cfg, &p, 0.0, &mem, &x).with_applied(u);
        }
        assert!((mem.estimate - x).norm() < 1e-12);
        assert!(mem.disturbance.norm() < 1e-9, "{}", mem.disturbance);
    }

    #[test]
    fn noise_is_reduced() {
        let p = PlanarParams::default();
        let cfg = FilterConfig::default();
        let hover = Input::new(p.hover_thrust(), 0.0);
        let x = State::new(1.0, 2.0, 0.0, 0.0, 0.0, 0.0);
        let mut noise = Noise::new(NoiseStd::REFERENCE, 3);
        let mut mem = FilterState { estimate: x, applied: hover, started: true, ..Default::default() };
        let (mut raw, mut filt) = (0.0, 0.0);
        for k in 0..2000 {
            let y = noise.measure(&x);
            mem = est(&cfg, &p, 0.0, &mem, &y).with_applied(hover);
            if k > 200 {
                raw += (y[2] - x[2]).powi(2);
                filt += (mem.estimate[2] - x[2]).powi(2);
            }
        }
        assert!(filt < 0.2 * raw, "filtered {filt} raw {raw}");
    }

    #[test]
    fn disabled_is_pass_through() {
        let p = PlanarParams::default();
        let cfg = FilterConfig { enabled: false, ..Default::default() };
        let y = State::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0);
        let mem = FilterState { started: true, ..Default::default() };
        assert_eq!(est(&cfg, &p, 0.0, &mem, &y).estimate, y);
    }

    #[test]
    fn observer_learns_a_constant_force() {
        let p = PlanarParams::default();
        // the force observer alone (a force along the thrust would otherwise
        // be shared with the thrust effectiveness)
        let cfg = FilterConfig { thrust_gain_rate: 0.0, torque_gain_rate: 0.0, ..Default::default() };
        let hover = Input::new(p.hover_thrust(), 0.0);
        let wind = External { force_x: 1.0, force_y: -0.5, torque: 0.0 };
        let mut x = State::new(0.0, 5.0, 0.0, 0.0, 0.0, 0.0);
        let mut mem = est(&cfg, &p, 0.0, &FilterState::default(), &x).with_applied(hover);
        for _ in 0..2000 {
            x = DormandPrince::step(&Held { params: &p, input: hover, external: wind }, &x, 0.01);
            mem = est(&cfg, &p, 0.0, &mem, &x).with_applied(hover);
        }
        // 20 s: the disturbance state's slowest pole is about 0.6/s at the defaults.
        assert!((mem.disturbance - Vector2::new(1.0, -0.5)).norm() < 1e-2, "{}", mem.disturbance);
    }

    #[test]
    fn the_predictor_gives_the_state_now_from_a_late_measurement() {
        use planar_sim::realism::{DelayLine, Rotors};
        let p = PlanarParams::default();
        let cfg = FilterConfig { delay: 0.03, ..Default::default() };
        let tau = 0.02;
        let mut plant = Rotors::new(tau);
        let mut line = DelayLine::new(0.03, 0.01);
        let mut x = State::new(0.0, 5.0, 0.0, 1.0, 0.0, 0.0);
        let mut mem = FilterState::default();
        for k in 0..200 {
            let u = Input::new(p.hover_thrust() + (k as f64 * 0.1).sin(), 0.3 * (k as f64 * 0.07).cos());
            let seen = line.push(x);
            mem = est(&cfg, &p, tau, &mem, &seen).with_applied(u);
            if k > 10 {
                // the estimate is of now, not of 30 ms ago, and so are the rotors
                assert!((mem.estimate - x).norm() < 1e-9, "step {k}: {} vs {}", mem.estimate, x);
                assert!((mem.rotors.u1 - plant.actual.u1).abs() < 1e-9, "step {k}");
                assert!((seen - x).norm() > 1e-4, "the measurement was late");
            }
            x = plant.step(&p, u, External::default(), &x, 0.01);
        }
    }

    #[test]
    fn the_thrust_effectiveness_is_learned() {
        let model = PlanarParams::default();
        let plant = PlanarParams { mass: 0.7 * model.mass, ..model };
        let cfg = FilterConfig { thrust_gain_rate: 1.0, ..Default::default() };
        let mut x = State::new(0.0, 5.0, 0.0, 0.0, 0.0, 0.0);
        let mut mem = est(&cfg, &model, 0.0, &FilterState::default(), &x);
        for k in 0..1500 {
            // a thrust that swings and tilts: the effectiveness shows
            let u =
                Input::new(0.7 * model.hover_thrust() + 2.0 * (k as f64 * 0.05).sin(), 0.05 * (k as f64 * 0.03).sin());
            mem = mem.with_applied(u);
            x = DormandPrince::step(&Held { params: &plant, input: u, external: External::default() }, &x, 0.01);
            mem = est(&cfg, &model, 0.0, &mem, &x);
        }
        // model mass / plant mass = 1/0.7: the error is 0.43
        assert!((mem.thrust_gain_error - (1.0 / 0.7 - 1.0)).abs() < 0.02, "{}", mem.thrust_gain_error);
        assert!(mem.disturbance.norm() < 0.2, "{}", mem.disturbance);
    }

    /// A pitch transient the filter has not caught up with (innovations
    /// beyond TORQUE_GAIN_GATE σ) teaches the torque effectiveness nothing;
    /// a converged one does.
    #[test]
    fn the_torque_effectiveness_learns_only_from_a_converged_pitch_filter() {
        let p = PlanarParams::default();
        let cfg = FilterConfig { torque_gain_rate: 3.0, ..Default::default() };
        let gains = Gains::design(&KNoise::of(&cfg, p.mass), 0.01);
        let u = Input::new(p.hover_thrust(), 2.0);
        let x = State::new(0.0, 5.0, 0.0, 0.0, 0.0, 0.0);
        let mem = FilterState { estimate: x, applied: u, started: true, ..Default::default() }.with_applied(u);
        let exact = DormandPrince::step(&Held { params: &p, input: u, external: External::default() }, &x, 0.01);
        // the plant turned 1 rad/s faster than the model says: a transient
        let mut far = exact;
        far[5] += 1.0;
        assert_eq!(estimate(&cfg, &gains, &p, 0.0, &mem, &far, 0.01).torque_gain_error, 0.0);
        // a small error, within the gate: learned from
        let mut near = exact;
        near[5] += 0.05;
        assert!(estimate(&cfg, &gains, &p, 0.0, &mem, &near, 0.01).torque_gain_error > 0.0);
    }
}
