//! What makes the plant a real vehicle's rather than the controller's model
//! (issue 12): its mass and inertia off the model by a factor, the state
//! measured late, and rotors whose thrust follows its command with a lag.
//! Pure, shared by the emulator and the offline closed loop. The default is
//! the ideal plant (factors 1, no delay, no lag): nothing changes.

use crate::integrate::DormandPrince;
use crate::model::{External, Held, Input, PlanarParams, RotorThrusts, State};
use std::collections::VecDeque;

/// How the plant differs from the controller's model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Realism {
    /// The plant's mass is the model's times this.
    pub mass_factor: f64,
    /// The plant's pitch inertia is the model's times this.
    pub inertia_factor: f64,
    /// The state reaches the controller this late (s).
    pub delay: f64,
    /// Each rotor's thrust follows its command with this first-order time
    /// constant (s); 0: at once.
    pub motor_tau: f64,
}

impl Default for Realism {
    fn default() -> Self {
        Self { mass_factor: 1.0, inertia_factor: 1.0, delay: 0.0, motor_tau: 0.0 }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RealismError {
    #[error("`{0}` must be finite and > 0 (got {1})")]
    NotPositive(&'static str, f64),
    #[error("`{0}` must be finite and in [0, 1] s (got {1})")]
    OutOfRange(&'static str, f64),
    #[error("--mismatch: `{0}` is not KEY=FACTOR with KEY mass or inertia")]
    Syntax(String),
}

impl Realism {
    /// Refuse factors that are not positive and delays or lags outside [0, 1] s.
    pub fn validate(&self) -> Result<(), RealismError> {
        for (name, v) in [("mass", self.mass_factor), ("inertia", self.inertia_factor)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(RealismError::NotPositive(name, v));
            }
        }
        for (name, v) in [("delay", self.delay), ("motor-tau", self.motor_tau)] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(RealismError::OutOfRange(name, v));
            }
        }
        Ok(())
    }

    /// `--mismatch mass=1.3,inertia=0.7` (either or both) into the factors.
    pub fn with_mismatch(mut self, spec: &str) -> Result<Self, RealismError> {
        for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (k, v) = part.split_once('=').ok_or_else(|| RealismError::Syntax(part.into()))?;
            let v: f64 = v.trim().parse().map_err(|_| RealismError::Syntax(part.into()))?;
            match k.trim() {
                "mass" => self.mass_factor = v,
                "inertia" => self.inertia_factor = v,
                _ => return Err(RealismError::Syntax(part.into())),
            }
        }
        self.validate()?;
        Ok(self)
    }

    /// The plant's parameters for a controller `model`.
    pub fn plant(&self, model: &PlanarParams) -> PlanarParams {
        PlanarParams { mass: model.mass * self.mass_factor, inertia: model.inertia * self.inertia_factor, ..*model }
    }

    pub fn is_ideal(&self) -> bool {
        *self == Self::default()
    }
}

/// The most sub-steps a step of [`Rotors::step`] takes (a lag much shorter
/// than the step is then resolved to dt/4; its effect is small anyway).
pub const MAX_SUBSTEPS: usize = 4;

/// Rotors with a first-order lag: the thrust each gives, and the step of the
/// rigid body under it. With τ = 0 this is the held input over the step,
/// exactly as [`DormandPrince::step`] with [`Held`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Rotors {
    pub tau: f64,
    /// The thrust each rotor gives now (N).
    pub actual: RotorThrusts,
}

impl Rotors {
    pub fn new(tau: f64) -> Self {
        Self { tau, actual: RotorThrusts::default() }
    }

    /// Advance the body `x` by `dt` with the rotors commanded to `cmd`:
    /// sub-steps of at most τ (and at most [`MAX_SUBSTEPS`]), the rotor thrusts moving exactly
    /// (exponentially) toward the command between them and held within each.
    /// The command is not clamped, as the ideal plant's is not: the limits
    /// are the controller's (its polygon, per rotor with `rotor_limits`), so
    /// that the lag is the only thing this knob changes.
    pub fn step(&mut self, params: &PlanarParams, cmd: Input, external: External, x: &State, dt: f64) -> State {
        if self.tau <= 0.0 {
            self.actual = params.unmix(cmd);
            let held = Held { params, input: cmd, external };
            return DormandPrince::step(&held, x, dt);
        }
        let target = params.unmix(cmd);
        let n = ((dt / self.tau).ceil() as usize).clamp(1, MAX_SUBSTEPS);
        let h = dt / n as f64;
        let mut x = *x;
        for _ in 0..n {
            // the thrust over this sub-step: the mean of the exponential
            let (mean, end) = self.over(target, h);
            let held = Held { params, input: params.mix(mean), external };
            x = DormandPrince::step(&held, &x, h);
            self.actual = end;
        }
        x
    }

    /// The rotors commanded to `target` for `h` from where they are: their
    /// mean thrust over it and the thrust they end at (exact for the
    /// first-order lag; without lag, the command throughout).
    pub fn over(&self, target: RotorThrusts, h: f64) -> (RotorThrusts, RotorThrusts) {
        if self.tau <= 0.0 || h <= 0.0 {
            return (target, target);
        }
        let (t1, t2) = (target.u1, target.u2);
        let (a1, a2) = (self.actual.u1, self.actual.u2);
        let k = (-h / self.tau).exp();
        let m = (1.0 - k) * self.tau / h; // mean of e^{-s/τ} over [0, h]
        (
            RotorThrusts { u1: t1 + (a1 - t1) * m, u2: t2 + (a2 - t2) * m },
            RotorThrusts { u1: t1 + (a1 - t1) * k, u2: t2 + (a2 - t2) * k },
        )
    }
}

/// The measurement delay: states go in each step, the one from `steps`
/// steps ago comes out (the oldest there is until the line has filled).
/// Its buffer is allocated once.
#[derive(Debug, Clone)]
pub struct DelayLine {
    steps: usize,
    buf: VecDeque<State>,
}

impl DelayLine {
    /// A delay of `delay` s at steps of `dt` s (rounded to whole steps).
    pub fn new(delay: f64, dt: f64) -> Self {
        let steps = if delay > 0.0 && dt > 0.0 { (delay / dt).round() as usize } else { 0 };
        Self { steps, buf: VecDeque::with_capacity(steps + 1) }
    }

    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Put in the state measured now; get the one measured `steps` ago.
    pub fn push(&mut self, y: State) -> State {
        if self.steps == 0 {
            return y;
        }
        self.buf.push_back(y);
        if self.buf.len() > self.steps + 1 {
            self.buf.pop_front();
        }
        self.buf[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mismatch_parses_and_is_checked() {
        let r = Realism::default().with_mismatch("mass=1.3,inertia=0.7").unwrap();
        assert_eq!((r.mass_factor, r.inertia_factor), (1.3, 0.7));
        let p = r.plant(&PlanarParams::default());
        assert!((p.mass - 1.3).abs() < 1e-12 && (p.inertia - 0.175).abs() < 1e-12);
        assert!(Realism::default().with_mismatch("mass=0").is_err());
        assert!(Realism::default().with_mismatch("weight=2").is_err());
        assert!(Realism::default().with_mismatch("mass").is_err());
        assert!(Realism { delay: 2.0, ..Default::default() }.validate().is_err());
        assert!(Realism::default().is_ideal());
    }

    #[test]
    fn without_lag_the_rotors_are_the_held_input() {
        let p = PlanarParams::default();
        let x = State::new(0.0, 5.0, 0.1, 1.0, 0.0, 0.2);
        let u = Input::new(12.0, 0.5);
        let ext = External::default();
        let held = Held { params: &p, input: u, external: ext };
        assert_eq!(Rotors::new(0.0).step(&p, u, ext, &x, 0.01), DormandPrince::step(&held, &x, 0.01));
    }

    #[test]
    fn a_rotor_reaches_63_percent_of_a_step_after_tau() {
        let p = PlanarParams::default();
        let mut r = Rotors::new(0.03);
        let x = State::new(0.0, 50.0, 0.0, 0.0, 0.0, 0.0);
        let cmd = Input::new(20.0, 0.0); // 10 N each
        for _ in 0..3 {
            r.step(&p, cmd, External::default(), &x, 0.01);
        }
        let want = 10.0 * (1.0 - (-1.0f64).exp());
        assert!((r.actual.u1 - want).abs() < 1e-9 && (r.actual.u2 - want).abs() < 1e-9, "{:?}", r.actual);
        // and the body felt less than the commanded thrust over those steps
        let mut lag = Rotors::new(0.03);
        let mut ideal = Rotors::new(0.0);
        let (mut a, mut b) = (x, x);
        for _ in 0..3 {
            a = lag.step(&p, cmd, External::default(), &a, 0.01);
            b = ideal.step(&p, cmd, External::default(), &b, 0.01);
        }
        assert!(a[4] < b[4], "lagging rotors climb slower: {} vs {}", a[4], b[4]);
    }

    #[test]
    fn the_delay_line_gives_the_state_of_steps_ago() {
        let mut d = DelayLine::new(0.03, 0.01);
        assert_eq!(d.steps(), 3);
        let s = |k: f64| State::new(k, 0.0, 0.0, 0.0, 0.0, 0.0);
        let out: Vec<f64> = (0..6).map(|k| d.push(s(k as f64))[0]).collect();
        assert_eq!(out, vec![0.0, 0.0, 0.0, 0.0, 1.0, 2.0]);
        assert_eq!(DelayLine::new(0.0, 0.01).push(s(7.0))[0], 7.0);
    }
}
