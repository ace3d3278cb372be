//! Closed-loop simulation: controller at every step of the plant, control
//! held over the step (Dormand–Prince 5(4), dt = 0.01 s by default).

use crate::control::estimator::FilterState;
use crate::control::{Command, ControlStep, Pieces};
use crate::reference::{RefPoint, Reference};
use planar_sim::disturbance::{Noise, Wind};
use planar_sim::realism::{DelayLine, Realism, Rotors};
use planar_sim::{PlanarParams, State};

/// What the plant is subjected to.
#[derive(Debug, Clone, Copy, Default)]
pub struct Disturbances {
    pub wind: Wind,
}

/// Everything the controller side remembers between steps (all of it in
/// the estimator: the cascade itself is memoryless).
pub type ControllerState = FilterState;

/// The closed-loop step map `(x, controller state) → (x', state')`.
pub struct ClosedLoop {
    /// The plant's parameters.
    pub params: PlanarParams,
    /// The controller (with its own copy of the model).
    pub controller: ControlStep,
    pub reference: Reference,
    pub dt: f64,
    pub disturbances: Disturbances,
    /// Feed the controller only positions and derivatives (the paper's step
    /// targets: velocity, acceleration, jerk, snap of the reference dropped).
    pub position_only_reference: bool,
    /// Evaluate the controller on this smooth piece instead of solving its
    /// QPs (linearisation along a trajectory; `None` in normal runs).
    pub on_piece: Option<Pieces>,
    /// The plant's rotors (a first-order lag when `Realism::motor_tau` > 0)
    /// and the measurement delay line (see [`ClosedLoop::with_realism`]).
    pub rotors: Rotors,
    pub delay: DelayLine,
}

impl ClosedLoop {
    /// The plant of `cfg.model` under its controller, following `reference`
    /// with dt = 0.01 s, undisturbed.
    pub fn new(cfg: &crate::config::Config, solver: crate::control::SolverKind, reference: Reference) -> Self {
        Self {
            params: cfg.model,
            controller: ControlStep::new(cfg, solver),
            reference,
            dt: 0.01,
            disturbances: Disturbances::default(),
            position_only_reference: false,
            on_piece: None,
            rotors: Rotors::new(0.0),
            delay: DelayLine::new(0.0, 0.01),
        }
    }

    /// The plant off the controller's model as `r` says: its mass and
    /// inertia (factors on the controller's model), the measurement delay,
    /// the rotor lag. `Realism::default()` leaves the ideal plant.
    pub fn with_realism(mut self, r: &Realism) -> Self {
        self.params = r.plant(&self.controller.model);
        self.rotors = Rotors::new(r.motor_tau);
        self.delay = DelayLine::new(r.delay, self.dt);
        self
    }

    pub fn reference_at(&self, t: f64) -> RefPoint {
        let r = self.reference.at(t);
        if self.position_only_reference {
            RefPoint::still(r.p)
        } else {
            r
        }
    }

    /// The controller's half of a step: filter the measurement `y`, run the
    /// cascade; returns the command and the next controller state.
    pub fn control(&mut self, t: f64, y: &State, cs: &ControllerState) -> (Command, ControllerState) {
        let r = self.reference_at(t);
        self.controller.run(cs, y, self.dt, &r, self.on_piece, true)
    }

    /// One step from time `t` with measured state `y` (the true state is
    /// `x`; the controller sees `y` through the delay line).
    pub fn step(&mut self, t: f64, x: &State, y: &State, cs: &ControllerState) -> (State, ControllerState, Command) {
        let seen = self.delay.push(*y);
        let (cmd, next) = self.control(t, &seen, cs);
        let external = self.disturbances.wind.at(t + 0.5 * self.dt);
        let x_next = self.rotors.step(&self.params, next.applied, external, x, self.dt);
        (x_next, next, cmd)
    }
}

/// One recorded step.
#[derive(Debug, Clone)]
pub struct Sample {
    pub t: f64,
    pub x: State,
    pub reference: RefPoint,
    pub cmd: Command,
}

/// Run the closed loop from `x0` for `steps` steps, recording each.
pub fn simulate(
    cl: &mut ClosedLoop,
    x0: State,
    steps: usize,
    noise: &mut Noise,
    mut progress: impl FnMut(usize),
) -> Vec<Sample> {
    let mut out = Vec::with_capacity(steps + 1);
    let mut x = x0;
    let mut cs = ControllerState::default();
    for k in 0..steps {
        let t = k as f64 * cl.dt;
        let y = noise.measure(&x);
        let (xn, next, cmd) = cl.step(t, &x, &y, &cs);
        out.push(Sample { t, x, reference: cl.reference_at(t), cmd });
        x = xn;
        cs = next;
        progress(k);
    }
    // Final state with the command it would get (for complete tables).
    let t = steps as f64 * cl.dt;
    let y = noise.measure(&x);
    let seen = cl.delay.push(y);
    let (cmd, _) = cl.control(t, &seen, &cs);
    out.push(Sample { t, x, reference: cl.reference_at(t), cmd });
    out
}
