//! One control step, the same wherever the controller runs (the vehicle,
//! the offline closed loop, the allocation test): measurement → estimator →
//! cascade → the input actually applied, which the estimator remembers.

use super::cascade::{AttitudeRequest, Cascade, Command, Pieces, SolverKind};
use super::estimator::{effective, estimate, FilterState};
use super::kalman::{Gains, Noise};
use crate::config::{Config, FilterConfig};
use crate::reference::RefPoint;
use planar_sim::{Input, PlanarParams, State};

/// The controller: the cascade and its estimator's settings, with the
/// model the controller believes in (which need not be the plant's).
pub struct ControlStep {
    pub cascade: Cascade,
    pub filter: FilterConfig,
    pub model: PlanarParams,
    /// The estimator's Kalman gains and the (filter, mass, step) they were
    /// designed for: designed again when any of them changes.
    gains: Gains,
    gains_for: (FilterConfig, f64, f64),
}

impl ControlStep {
    pub fn new(config: &Config, solver: SolverKind) -> Self {
        let dt = 0.01;
        Self {
            cascade: Cascade::new(config.model, config.controller, solver),
            filter: config.estimator,
            model: config.model,
            gains: Gains::design(&Noise::of(&config.estimator, config.model.mass), dt),
            gains_for: (config.estimator, config.model.mass, dt),
        }
    }

    /// Change gains, limits and model; takes effect at the next step.
    pub fn set_config(&mut self, config: &Config) {
        self.cascade.set_config(config.model, config.controller);
        self.filter = config.estimator;
        self.model = config.model;
    }

    /// One step from the controller's memory `mem`, measurement `y` taken
    /// `dt` after the last one, and reference `r`. `enabled` false (a
    /// disarmed vehicle) applies zero input while the estimator runs on.
    /// `on`: evaluate the QPs on that smooth piece (see
    /// [`Cascade::compute_on`]). Returns the command and the next memory,
    /// whose `applied` is the input to send. Allocation-free with the exact
    /// solvers (`tests/alloc_free.rs`).
    pub fn run(
        &mut self,
        mem: &FilterState,
        y: &State,
        dt: f64,
        r: &RefPoint,
        on: Option<Pieces>,
        enabled: bool,
    ) -> (Command, FilterState) {
        let model = self.model;
        let midpoint = self.cascade.config().midpoint && dt > 0.0 && dt.is_finite();
        self.step_with(mem, y, dt, enabled, |cascade, est, tau| {
            // The input is held over the coming step: evaluated at the step's
            // middle, the law's value there is its mean over the step to
            // second order (at the start, the held input lags the law by
            // dt/2: 0.107 mm on the ideal circle, 1.4 µm so). The middle
            // state needs the input itself: one fixed-point pass, from the
            // input held over the last step.
            let (x, r, rotors) = if midpoint {
                let h = 0.5 * dt;
                let rh = r.ahead(h);
                let held = effective(est.applied, (est.thrust_gain_error, est.torque_gain_error));
                let (x0, _) = midway(&model, est, held, tau, h);
                let first = cascade.compute_on(&x0, est.disturbance, &rh, on);
                let (x1, rot) = midway(&model, est, first.input, tau, h);
                (x1, rh, rot)
            } else {
                (est.estimate, *r, est.rotors)
            };
            let cmd = cascade.compute_on(&x, est.disturbance, &r, on);
            if tau > 0.0 {
                let actual = model.mix(rotors);
                return cascade.lead(cmd, &x, est.disturbance, &r, actual, tau, dt);
            }
            cmd
        })
    }

    /// One step flying a ground station's attitude setpoint (OFFBOARD
    /// attitude): the estimator as in [`Self::run`], then
    /// [`Cascade::compute_request`], whose hard rows (fence barriers, thrust
    /// polygon, tilt limit) hold as for any target. No lead through the
    /// rotor lag: the request has no model flow to differentiate along.
    pub fn run_request(
        &mut self,
        mem: &FilterState,
        y: &State,
        dt: f64,
        req: &AttitudeRequest,
        enabled: bool,
    ) -> (Command, FilterState) {
        self.step_with(mem, y, dt, enabled, |cascade, est, _| {
            cascade.compute_request(&est.estimate, est.disturbance, req)
        })
    }

    /// Estimate, apply `law` to the estimate, correct for the learned
    /// thrust and torque effectiveness, and remember the input applied.
    fn step_with(
        &mut self,
        mem: &FilterState,
        y: &State,
        dt: f64,
        enabled: bool,
        law: impl FnOnce(&mut Cascade, &FilterState, f64) -> Command,
    ) -> (Command, FilterState) {
        let tau = self.cascade.config().motor_tau;
        let gains = self.gains(dt);
        let est = estimate(&self.filter, &gains, &self.model, tau, mem, y, dt);
        let mut cmd = law(&mut self.cascade, &est, tau);
        cmd = self.cascade.with_gains(cmd, 1.0 + est.thrust_gain_error, 1.0 + est.torque_gain_error);
        let input = if enabled { cmd.input } else { Input::ZERO };
        (cmd, est.with_applied(input))
    }

    /// The Kalman gains for steps of `dt`: kept while the filter settings,
    /// the mass and the step stay (a step within 2 % of the design's counts
    /// as the same: the gains change smoothly with it, and a plant's time
    /// stamps jitter), designed again otherwise (no allocation).
    pub fn gains(&mut self, dt: f64) -> Gains {
        let (f, m, d) = self.gains_for;
        let same_dt = (dt - d).abs() <= 0.02 * d || !(dt > 0.0 && dt.is_finite());
        if f != self.filter || m != self.model.mass || !same_dt {
            let dt = if dt > 0.0 && dt.is_finite() { dt } else { d };
            self.gains = Gains::design(&Noise::of(&self.filter, self.model.mass), dt);
            self.gains_for = (self.filter, self.model.mass, dt);
        }
        self.gains
    }
}

/// The model's state and rotors `h` on from the estimate, the rotors
/// commanded to `u` (as the model takes it: the law's input). The rotors'
/// mean thrust over `h` (`Rotors::over`) drives one midpoint-rule step:
/// over half a control period its error is O(h³), a fraction of a
/// micrometre, at a quarter of a Dormand–Prince step's cost.
fn midway(model: &PlanarParams, est: &FilterState, u: Input, tau: f64, h: f64) -> (State, planar_sim::RotorThrusts) {
    let (mean, end) = planar_sim::realism::Rotors { tau, actual: est.rotors }.over(model.unmix(u), h);
    let mean = model.mix(mean);
    let ext = planar_sim::model::External { force_x: est.disturbance.x, force_y: est.disturbance.y, torque: 0.0 };
    let x0 = est.estimate;
    let k1 = model.deriv(&x0, mean, &ext);
    let k2 = model.deriv(&(x0 + k1 * (0.5 * h)), mean, &ext);
    let x = x0 + k2 * h;
    if x.iter().all(|v| v.is_finite()) {
        (x, end)
    } else {
        (est.estimate, est.rotors)
    }
}
