//! What the flight log records of one control step: a plain, `Copy`
//! snapshot of the vehicle (plant state, estimate, reference, the
//! cascade's inside, the outputs as sent, mode and arming). Pure; built
//! without allocation, so the shell can hand it to the log writer's thread
//! through a bounded queue.

use super::{mission, Mode, Vehicle};
use crate::control::SolverKind;
use crate::reference::RefPoint;
use mavlink::dialects::common::MavLandedState;
use nalgebra::Vector2;
use planar_sim::{ned, Input, PlanarParams, State};

/// One control step as the flight log sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogSnapshot {
    /// Plant time of the state (µs): the log's timestamp.
    pub time_usec: u64,
    /// The plant's state as received.
    pub state: State,
    /// The estimator: the state estimate, the last innovation, the
    /// disturbance force (N), the learned effectiveness errors.
    pub estimate: State,
    pub innovation: [f64; 6],
    pub disturbance: Vector2<f64>,
    pub thrust_gain_error: f64,
    pub torque_gain_error: f64,
    /// The reference followed at this step.
    pub reference: RefPoint,
    /// The position level: virtual force (N), the thrust vector after the
    /// tilt limit (N), V and its decrease bound −η₁V.
    pub force: Vector2<f64>,
    pub thrust_vector: Vector2<f64>,
    pub v_pos: f64,
    pub v_pos_dot_bound: f64,
    /// The orientation level: θ_c, θ̇_c, θ̈_c, the thrust command, V_θ and
    /// its bound −η₂V_θ + δ (δ the slack).
    pub theta_c: f64,
    pub omega_c: f64,
    pub alpha_c: f64,
    pub thrust_c: f64,
    pub v_att: f64,
    pub v_att_dot_bound: f64,
    pub slack: f64,
    /// Which rows bind ([`crate::control::Pieces`]) and what else shaped the output.
    pub position_active: bool,
    pub attitude_active: bool,
    pub interior: bool,
    pub limited: bool,
    pub recovery: bool,
    pub position_fault: bool,
    pub attitude_fault: bool,
    /// The fence's smallest barrier value (m; `+∞` without a fence) and
    /// whether a barrier row shaped the force.
    pub barrier_h: f64,
    pub barrier_active: bool,
    /// The input applied (zero disarmed), and as sent: group 0's
    /// normalised pitch torque and thrust (HIL_ACTUATOR_CONTROLS of the
    /// plant protocol, `controls[1]`, `controls[3]`), and the per-motor
    /// outputs through the mixer (`sim/src/motors.rs`).
    pub input: Input,
    pub pitch_control: f32,
    pub thrust_control: f32,
    pub motors: [f32; 16],
    pub motor_count: u8,
    pub armed: bool,
    pub mode: Mode,
    pub landed: MavLandedState,
    /// A fence is in force, the vehicle is in a breach episode, GF_ACTION.
    pub fence_on: bool,
    pub fence_breached: bool,
    pub fence_action: u8,
    /// Plant times (s) of the last arming and of the takeoff after it.
    pub armed_at: Option<f64>,
    pub took_off_at: Option<f64>,
    /// Wall time the shell measured for the step (µs).
    pub step_time_us: f64,
    pub solver: SolverKind,
    pub geo: mission::Geo,
    pub home_y: f64,
    pub sysid: u8,
    /// The controller's model (mass, inertia, limits) and the acceleration
    /// it gives the applied input at this state (m/s², rad/s²).
    pub model: PlanarParams,
    pub accel: Vector2<f64>,
    pub angular_accel: f64,
}

impl Vehicle {
    /// The last control step as the flight log records it (`None` before
    /// the first plant state).
    pub fn log_snapshot(&self) -> Option<LogSnapshot> {
        let p = self.plant?;
        let c = &self.last_cmd;
        let cfg = &self.config;
        let input = if self.armed { self.last_input } else { Input::ZERO };
        let g0 = ned::actuator_controls(input, &cfg.model, p.time_usec, self.armed, self.cfg.lockstep);
        let model = cfg.motors.model(&cfg.model).unwrap_or(cfg.model);
        let motors = if self.armed { cfg.motors.outputs(input, &model) } else { [0.0; 16] };
        Some(LogSnapshot {
            time_usec: p.time_usec,
            state: p.x,
            estimate: self.estimator.estimate,
            innovation: self.estimator.innovation,
            disturbance: self.estimator.disturbance,
            thrust_gain_error: self.estimator.thrust_gain_error,
            torque_gain_error: self.estimator.torque_gain_error,
            reference: self.guidance.last(),
            force: c.force,
            thrust_vector: c.thrust_vector,
            v_pos: c.v_pos,
            v_pos_dot_bound: -cfg.controller.eta1 * c.v_pos,
            theta_c: c.attitude_c.theta,
            omega_c: c.attitude_c.omega,
            alpha_c: c.attitude_c.alpha,
            thrust_c: c.thrust_c,
            v_att: c.v_att,
            v_att_dot_bound: -cfg.controller.eta2 * c.v_att + c.slack,
            slack: c.slack,
            position_active: c.pieces.position_active,
            attitude_active: c.pieces.attitude_active,
            interior: c.pieces.interior,
            limited: c.limited,
            recovery: c.recovery,
            position_fault: c.faults.position.is_some(),
            attitude_fault: c.faults.attitude.is_some(),
            barrier_h: c.barrier_h,
            barrier_active: c.barrier_active,
            input,
            pitch_control: g0.controls[1],
            thrust_control: g0.controls[3],
            motors,
            motor_count: cfg.motors.count.min(16) as u8,
            armed: self.armed,
            mode: self.mode,
            landed: self.landed_state(),
            fence_on: !self.fence.is_empty(),
            fence_breached: self.fence_state.breached,
            fence_action: cfg.vehicle.fence_action,
            armed_at: self.armed_at,
            took_off_at: self.took_off_at,
            step_time_us: self.step_time_us,
            solver: self.solver,
            geo: self.geo(),
            home_y: self.home.y,
            sysid: self.cfg.sysid,
            model: cfg.model,
            accel: Vector2::new(
                input.thrust * p.x[2].sin() / cfg.model.mass,
                input.thrust * p.x[2].cos() / cfg.model.mass - cfg.model.gravity,
            ),
            angular_accel: input.torque / cfg.model.inertia,
        })
    }
}
