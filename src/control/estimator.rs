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

use crate::config::FilterConfig;
use crate::control::clf::wrap_angle;
use nalgebra::Vector2;
use planar_sim::model::{External, Held};
use planar_sim::{DormandPrince, Input, PlanarParams, State};

/// Filter memory: the estimate and the input applied since it was made.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FilterState {
    pub estimate: State,
    pub applied: Input,
    pub disturbance: Vector2<f64>,
    pub started: bool,
}

impl FilterState {
    pub const DIM: usize = 6 + 2 + 2;
    pub fn to_array(&self, out: &mut [f64]) {
        out[..6].copy_from_slice(self.estimate.as_slice());
        out[6] = self.applied.thrust;
        out[7] = self.applied.torque;
        out[8] = self.disturbance.x;
        out[9] = self.disturbance.y;
    }
    pub fn from_array(a: &[f64]) -> Self {
        Self {
            estimate: State::from_column_slice(&a[..6]),
            applied: Input::new(a[6], a[7]),
            disturbance: Vector2::new(a[8], a[9]),
            started: true,
        }
    }
}

/// Estimator step: the state estimate and disturbance estimate given the
/// measurement `y` (pure). The returned memory carries both; the caller sets
/// `applied` to the input it then commands (see [`FilterState::with_applied`]).
pub fn estimate(cfg: &FilterConfig, params: &PlanarParams, mem: &FilterState, y: &State, dt: f64) -> FilterState {
    let y_ok = y.iter().all(|v| v.is_finite());
    if !mem.started || !mem.estimate.iter().all(|v| v.is_finite()) {
        // Nothing to predict from: take the measurement as it is.
        return FilterState { estimate: *y, applied: mem.applied, disturbance: Vector2::zeros(), started: y_ok };
    }
    let held = Held { params, input: mem.applied, external: external(mem.disturbance) };
    let pred = DormandPrince::step(&held, &mem.estimate, dt);
    if !y_ok {
        // A bad measurement: coast on the model.
        return FilterState { estimate: pred, ..*mem };
    }
    let x = if cfg.enabled {
        let k = cfg.gains();
        let mut x = pred;
        for i in 0..6 {
            let innov = if i == 2 { wrap_angle(y[i] - pred[i]) } else { y[i] - pred[i] };
            x[i] = pred[i] + k[i] * innov;
        }
        x
    } else {
        *y
    };
    let mut d = mem.disturbance;
    if cfg.observer_gain > 0.0 {
        let dv = Vector2::new(x[3] - pred[3], x[4] - pred[4]);
        d = (d + dv * (cfg.observer_gain * params.mass)).map(|c| c.clamp(-cfg.disturbance_max, cfg.disturbance_max));
    } else {
        d = Vector2::zeros();
    }
    FilterState { estimate: x, applied: mem.applied, disturbance: d, started: true }
}

impl FilterState {
    /// The same memory, recording the input commanded for the coming step.
    pub fn with_applied(self, u: Input) -> Self {
        Self { applied: if u.thrust.is_finite() && u.torque.is_finite() { u } else { Input::ZERO }, ..self }
    }
}

fn external(d: Vector2<f64>) -> External {
    External { force_x: d.x, force_y: d.y, torque: 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use planar_sim::disturbance::{Noise, NoiseStd};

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
            mem = estimate(&cfg, &p, &mem, &x, 0.01).with_applied(u);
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
            mem = estimate(&cfg, &p, &mem, &y, 0.01).with_applied(hover);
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
        assert_eq!(estimate(&cfg, &p, &mem, &y, 0.01).estimate, y);
    }

    #[test]
    fn observer_learns_a_constant_force() {
        let p = PlanarParams::default();
        let cfg = FilterConfig { enabled: false, ..Default::default() };
        let hover = Input::new(p.hover_thrust(), 0.0);
        let wind = External { force_x: 1.0, force_y: -0.5, torque: 0.0 };
        let mut x = State::new(0.0, 5.0, 0.0, 0.0, 0.0, 0.0);
        let mut mem = estimate(&cfg, &p, &FilterState::default(), &x, 0.01).with_applied(hover);
        for _ in 0..300 {
            x = DormandPrince::step(&Held { params: &p, input: hover, external: wind }, &x, 0.01);
            mem = estimate(&cfg, &p, &mem, &x, 0.01).with_applied(hover);
        }
        // 3 s at L = 2/s: within e^-6 of the truth.
        assert!((mem.disturbance - Vector2::new(1.0, -0.5)).norm() < 1e-2, "{}", mem.disturbance);
    }
}
