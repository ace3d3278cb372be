//! The cascade: position CLF-QP → thrust vector → (θ_c, θ̇_c, θ̈_c) →
//! orientation CLF-QP → (F, M).
//!
//! [`Cascade::compute`] is a pure function of (state estimate, disturbance
//! estimate, reference) apart from solver caches: all memory lives in the
//! estimator ([`super::estimator`]). Allocation-free with the exact solvers.
//!
//! About 640 lines of code (725 with their comments and blank lines) and
//! 225 of unit tests: the cascade is one computation (its levels share the thrust
//! vector, the pieces and the fallbacks), so it stays in one file; the
//! floor recovery it hands the rotors to is its own ([`super::recovery`]).

use super::barrier::{stop_at, Barrier, SafeBox, REFERENCE_INSET_MARGINS};
use super::clf::{AttitudeCommand, OrientationClf, PositionClf};
use super::qp::clarabel::{ClarabelAttitude, ClarabelPosition};
use super::qp::exact::{ExactAttitude, ExactPosition};
use super::qp::{AttitudeQp, AttitudeSolution, AttitudeSolver, Polygon, PositionQp, PositionSolver, QpError};
use super::recovery;
pub use super::recovery::{FLOOR_RECOVERY_ACCEL, FLOOR_RECOVERY_BAND, FLOOR_RECOVERY_NEED};
use crate::config::ControllerConfig;
use crate::reference::RefPoint;
use nalgebra::Vector2;
use planar_sim::model::idx;
use planar_sim::{Input, PlanarParams, RotorThrusts, State};

/// Which solver backs both QPs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SolverKind {
    #[default]
    Exact,
    Clarabel,
}

impl std::str::FromStr for SolverKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "exact" => Ok(Self::Exact),
            "clarabel" => Ok(Self::Clarabel),
            _ => Err(format!("unknown solver `{s}` (exact | clarabel)")),
        }
    }
}

/// What went wrong in a step, if anything (the step still produced a safe output).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Faults {
    pub position: Option<QpError>,
    pub attitude: Option<QpError>,
}

impl Faults {
    pub fn any(&self) -> bool {
        self.position.is_some() || self.attitude.is_some()
    }
}

/// Output of one control step.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Command {
    pub input: Input,
    pub rotors: RotorThrusts,
    /// Virtual force of the position QP (N).
    pub force: Vector2<f64>,
    /// Commanded thrust vector after the tilt limit and floor (N).
    pub thrust_vector: Vector2<f64>,
    pub thrust_c: f64,
    pub attitude_c: AttitudeCommand,
    pub v_pos: f64,
    pub v_att: f64,
    pub slack: f64,
    /// Disturbance estimate d̂ (N).
    pub disturbance: Vector2<f64>,
    /// The tilt limit or the T_y floor shaped the thrust vector.
    pub limited: bool,
    /// A QP result was refused and the fallback law used.
    pub faults: Faults,
    /// The smooth piece of the control law this command came from.
    pub pieces: Pieces,
    /// The smallest fence barrier value h (m past the margin; `+∞` without
    /// a fence) and whether a barrier row shaped the force.
    pub barrier_h: f64,
    pub barrier_active: bool,
    /// The floor recovery, not the cascade, gave the input.
    pub recovery: bool,
}

/// How [`Pieces`] names the piece on the switching surface of a CLF row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum SwitchRule {
    /// The piece the solver's answer is on (the row counts as active when
    /// the answer left the feed-forward by more than rounding).
    #[default]
    InUse,
    /// The row counts as active whenever the feed-forward alone misses it.
    Active,
}

/// Which smooth piece of the cascade a command came from. The controller is
/// piecewise smooth (the min-norm QPs switch their CLF rows on and off, the
/// tilt limit clamps), and its derivative along a trajectory is the
/// derivative of the piece in use. [`Cascade::compute_on`] evaluates one
/// given piece; the Lyapunov analysis linearises with it (`docs/LYAPUNOV.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Pieces {
    /// The position CLF row is active (the force left the feed-forward).
    pub position_active: bool,
    /// The orientation CLF row is active (the torque left M_ff).
    pub attitude_active: bool,
    /// No clamp acted, no fallback was used, and the input lies inside the
    /// actuator polygon: the two flags then identify the piece. When false,
    /// [`Cascade::compute_on`] solves the QPs as [`Cascade::compute`] does.
    pub interior: bool,
}

/// What the position level hands on: its QP (for which of its rows bind),
/// the feed-forward and CLF row, the CLF value, the force it chose, and how.
struct PositionLevel {
    qp: PositionQp,
    f_ff: Vector2<f64>,
    row_a: Vector2<f64>,
    row_b: f64,
    v_pos: f64,
    nominal: Vector2<f64>,
    out_of_reach: bool,
    faults: Faults,
}

/// A ground station's attitude setpoint: the pitch to hold (planar θ,
/// rad), its rate (rad/s) and the total thrust (N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeRequest {
    pub theta: f64,
    pub omega: f64,
    pub thrust: f64,
}

/// The cascaded CLF-QP controller.
pub struct Cascade {
    params: PlanarParams,
    cfg: ControllerConfig,
    pos_clf: PositionClf,
    att_clf: OrientationClf,
    polygon: Polygon,
    /// The forces f the position level may ask for (thrust vector f + [0, mg]
    /// within the tilt limit, above the T_y floor, below thrust_fraction·F_max).
    thrust_polygon: Polygon,
    /// tan(tilt_max), kept with the config.
    tan_tilt_max: f64,
    pos_solver: Box<dyn PositionSolver>,
    /// The geofence as a box around the vehicle, if any, and its barrier.
    fence: Option<SafeBox>,
    barrier: Barrier,
    /// How commands name their piece on a switching surface (Lyapunov analysis).
    pub switch_rule: SwitchRule,
    att_solver: Box<dyn AttitudeSolver>,
}

impl Cascade {
    pub fn new(params: PlanarParams, cfg: ControllerConfig, solver: SolverKind) -> Self {
        let (pos_solver, att_solver): (Box<dyn PositionSolver>, Box<dyn AttitudeSolver>) = match solver {
            SolverKind::Exact => (Box::new(ExactPosition), Box::new(ExactAttitude)),
            SolverKind::Clarabel => (Box::<ClarabelPosition>::default(), Box::<ClarabelAttitude>::default()),
        };
        let mut c = Self {
            params,
            cfg,
            pos_clf: PositionClf {
                mass: 0.0,
                k1: 0.0,
                c: 0.0,
                approach_accel: f64::INFINITY,
                approach_speed: f64::INFINITY,
            },
            att_clf: OrientationClf { inertia: 0.0, k2: 0.0, approach_accel: f64::INFINITY },
            polygon: Polygon::actuator_limits(0.0, 0.0, None),
            thrust_polygon: Polygon::actuator_limits(0.0, 0.0, None),
            tan_tilt_max: 0.0,
            pos_solver,
            att_solver,
            fence: None,
            barrier: Barrier { mass: 0.0, rate: 1.0, margin: 0.0 },
            switch_rule: SwitchRule::default(),
        };
        c.set_config(params, cfg);
        c
    }

    /// Change gains and limits; takes effect at the next step.
    pub fn set_config(&mut self, params: PlanarParams, cfg: ControllerConfig) {
        self.params = params;
        self.cfg = cfg;
        self.pos_clf = PositionClf {
            mass: params.mass,
            k1: cfg.k1,
            c: cfg.c,
            approach_accel: cfg.approach_accel,
            approach_speed: cfg.approach_speed,
        };
        self.att_clf = OrientationClf {
            inertia: params.inertia,
            k2: cfg.k2,
            approach_accel: cfg.attitude_approach_fraction * params.torque_max / params.inertia,
        };
        let rotors = cfg.rotor_limits.then_some((params.arm_length, params.rotor_thrust_max));
        self.polygon = Polygon::actuator_limits(params.thrust_max, params.torque_max, rotors);
        self.thrust_polygon = thrust_polygon(&cfg, params.thrust_max, params.hover_thrust());
        self.tan_tilt_max = cfg.tilt_max.tan();
        self.barrier = Barrier { mass: params.mass, rate: cfg.barrier_rate, margin: cfg.barrier_margin };
    }

    /// Keep the vehicle inside `fence` (the box the geofence leaves around
    /// it) from the next step on; `None`: no fence. Every finite face becomes
    /// a hard barrier row of the position QP (`super::barrier`).
    pub fn set_fence(&mut self, fence: Option<SafeBox>) {
        self.fence = fence;
    }

    pub fn fence(&self) -> Option<&SafeBox> {
        self.fence.as_ref()
    }

    /// The forces the position level may ask for (see [`thrust_polygon`]).
    pub fn thrust_polygon(&self) -> &Polygon {
        &self.thrust_polygon
    }

    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    pub fn params(&self) -> &PlanarParams {
        &self.params
    }

    pub fn polygon(&self) -> &Polygon {
        &self.polygon
    }

    /// The control law at state estimate `x` with disturbance estimate `dist` (N).
    pub fn compute(&mut self, x: &State, dist: Vector2<f64>, r: &RefPoint) -> Command {
        self.compute_on(x, dist, r, None)
    }

    /// An attitude setpoint flown with the hard rows still in force: its
    /// thrust vector F (sin θ, cos θ) less gravity is the force the position
    /// level would have asked for, and from there on it is the cascade's:
    /// the fence's barrier rows filter it, the thrust polygon, tilt limit and
    /// T_y floor shape it, and the orientation QP tracks the direction (at
    /// the requested rate). The position CLF does not act: `v_pos` is NaN.
    pub fn compute_request(&mut self, x: &State, dist: Vector2<f64>, req: &AttitudeRequest) -> Command {
        let dist = if dist.x.is_finite() && dist.y.is_finite() { dist } else { Vector2::zeros() };
        let mg = self.params.hover_thrust();
        let force = Vector2::new(req.theta.sin(), req.theta.cos()) * req.thrust - Vector2::new(0.0, mg);
        let mut qp = PositionQp::new(Vector2::new(self.cfg.q[0], self.cfg.q[1]), force);
        // an empty first row, as the CLF row's place, so the polygon rows
        // are where the saturation check reads them
        qp.push(Vector2::zeros(), 0.0);
        if self.cfg.saturation_aware {
            qp.push_polygon(&self.thrust_polygon);
        }
        // inside the thrust polygon: the nearest force there (hover if the
        // projection fails, the documented fallback)
        let mut faults = Faults::default();
        let nominal = match self.pos_solver.solve(&qp).and_then(|f| qp.check(f)) {
            Ok(f) => f,
            Err(e) => {
                faults.position = Some(e);
                Vector2::zeros()
            }
        };
        let level = PositionLevel {
            qp,
            f_ff: force,
            row_a: Vector2::zeros(),
            row_b: 0.0,
            v_pos: f64::NAN,
            nominal,
            out_of_reach: false,
            faults,
        };
        let here = RefPoint::still(Vector2::new(x[idx::X], x[idx::Y]));
        self.finish(x, dist, &here, None, level, Some(req.omega))
    }

    /// [`Cascade::compute`] on a given smooth piece: with `Some(pieces)` whose
    /// `interior` is set, the QPs are not solved; their solution on that
    /// active set is evaluated in closed form, whether or not its rows would
    /// switch at this state. Any other `on` is plain `compute`.
    pub fn compute_on(&mut self, x: &State, dist: Vector2<f64>, r: &RefPoint, on: Option<Pieces>) -> Command {
        let on = on.filter(|p| p.interior);
        let p = Vector2::new(x[idx::X], x[idx::Y]);
        let v = Vector2::new(x[idx::VX], x[idx::VY]);
        let m = self.params.mass;
        let cfg = self.cfg;

        let dist = if dist.x.is_finite() && dist.y.is_finite() { dist } else { Vector2::zeros() };

        // --- position level -------------------------------------------------
        // A reference outside the fence is stopped at it (a second margin
        // inside the barriers'), as the guidance stops targets: the CLF then
        // never pulls the vehicle toward a point it may not reach.
        let stopped;
        let r = match &self.fence {
            Some(b) => {
                stopped = stop_at(b, REFERENCE_INSET_MARGINS * self.barrier.margin, r);
                &stopped
            }
            None => r,
        };
        let row = self.pos_clf.eval(p, v, r, dist);
        let f_ff = if cfg.feedforward { r.a * m - dist } else { Vector2::zeros() };
        let mut qp = PositionQp::new(Vector2::new(cfg.q[0], cfg.q[1]), f_ff);
        let (a, b) = row.as_row(cfg.eta1);
        let b = soften(a, b, f_ff, cfg.q, cfg.position_softening);
        qp.push(a, b);
        if cfg.saturation_aware {
            qp.push_polygon(&self.thrust_polygon);
        }
        let mut faults = Faults::default();
        let mut out_of_reach = false;
        let nominal = match on {
            // The min-norm solution with the row held active (or not).
            Some(pc) if pc.position_active => qp.on_row(0),
            Some(_) => f_ff,
            None => {
                match self.pos_solver.solve(&qp).and_then(|f| qp.check(f)) {
                    Ok(f) => f,
                    Err(QpError::Infeasible) if cfg.saturation_aware && a.iter().chain([&b]).all(|v| v.is_finite()) => {
                        // The CLF decrease is out of reach within the thrust
                        // limits: the force there with the largest decrease.
                        out_of_reach = true;
                        let s = self.thrust_polygon.support([a.x, a.y], [f_ff.x, f_ff.y], cfg.q);
                        Vector2::new(s[0], s[1])
                    }
                    Err(e) => {
                        faults.position = Some(e);
                        self.position_fallback(p, v, r, dist)
                    }
                }
            }
        };
        let level = PositionLevel { qp, f_ff, row_a: a, row_b: b, v_pos: row.v, nominal, out_of_reach, faults };
        self.finish(x, dist, r, on, level, None)
    }

    /// The rest of the cascade from the position level's force: the fence's
    /// barrier rows filter it, the tilt limit and the T_y floor shape the
    /// thrust vector, and the orientation QP tracks its direction. `rate`:
    /// the attitude command's rate when a ground station gave one (an
    /// attitude setpoint), instead of the reference's flat rates.
    fn finish(
        &mut self,
        x: &State,
        dist: Vector2<f64>,
        r: &RefPoint,
        on: Option<Pieces>,
        level: PositionLevel,
        rate: Option<f64>,
    ) -> Command {
        let PositionLevel { qp, f_ff, row_a: a, row_b: b, v_pos, nominal, mut out_of_reach, mut faults } = level;
        let p = Vector2::new(x[idx::X], x[idx::Y]);
        let v = Vector2::new(x[idx::VX], x[idx::VY]);
        let (theta, omega) = (x[idx::THETA], x[idx::OMEGA]);
        let m = self.params.mass;
        let mg = self.params.hover_thrust();
        let cfg = self.cfg;
        // --- the fence: barrier rows filter the CLF-QP's force ---------------
        let (barriers, n_barriers) = match &self.fence {
            Some(b) => self.barrier.rows(b, p, v, dist),
            None => (Default::default(), 0),
        };
        let barrier_h = barriers[..n_barriers].iter().map(|b| b.h).fold(f64::INFINITY, f64::min);
        let holds =
            |f: Vector2<f64>, r: &super::qp::Row| r.a.dot(&f) - r.b <= 1e-9 * (1.0 + r.b.abs() + r.a.norm() * f.norm());
        // The filter QP is built only when a barrier row refuses the CLF-QP's force.
        let barrier_active = barriers[..n_barriers].iter().any(|br| !holds(nominal, &br.row));
        // Falling onto a floor faster than its barrier can brake: the
        // recovery ([`recovery`]), not the cascade.
        let floor_recovery = recovery::needed(&barriers[..n_barriers], self.barrier.margin, &self.params);
        let force = if !barrier_active {
            nominal
        } else {
            let mut filter = PositionQp::new(qp.q, nominal);
            if cfg.saturation_aware {
                filter.push_polygon(&self.thrust_polygon);
            }
            let first_barrier = filter.n_rows;
            for br in &barriers[..n_barriers] {
                filter.push(br.row.a, br.row.b);
            }
            match self.pos_solver.solve(&filter).and_then(|f| filter.check(f)) {
                Ok(f) => f,
                Err(QpError::Infeasible) => {
                    out_of_reach = true;
                    self.barriers_out_of_reach(&filter, first_barrier)
                }
                Err(e) => {
                    faults.position = Some(e);
                    self.barriers_out_of_reach(&filter, first_barrier)
                }
            }
        };
        // The piece: the one the solver's answer is on (InUse), or read off
        // the data (Active: the row is active when the feed-forward alone
        // misses it). They differ only on the switching surface, within the
        // solver's tolerance, where the two one-sided derivatives differ.
        let position_active = match self.switch_rule {
            SwitchRule::InUse => (force - f_ff).norm() > 1e-12 * (1.0 + f_ff.norm()),
            SwitchRule::Active => a.dot(&f_ff) > b,
        };
        // Did a thrust limit or a barrier shape the force?
        let binds = |row: &super::qp::Row| row.a.dot(&nominal) - row.b > -1e-9 * (1.0 + row.b.abs());
        let saturated = out_of_reach || barrier_active || qp.rows().iter().skip(1).any(binds);

        // --- thrust vector → F_c, θ_c ---------------------------------------
        let mut t = force + Vector2::new(0.0, mg);
        let mut limited = saturated;
        if t.y < cfg.thrust_y_min {
            t.y = cfg.thrust_y_min;
            limited = true;
        }
        let tx_max = t.y * self.tan_tilt_max;
        if t.x.abs() > tx_max {
            t.x = tx_max.copysign(t.x);
            limited = true;
        }
        let theta_c = t.x.atan2(t.y);
        let (s, c) = theta.sin_cos();
        let thrust_c = (t.x * s + t.y * c).max(0.0);
        let attitude_c = if let Some(w) = rate {
            AttitudeCommand { theta: theta_c, omega: if limited { 0.0 } else { w }, alpha: 0.0 }
        } else if limited || !cfg.feedforward {
            AttitudeCommand { theta: theta_c, omega: 0.0, alpha: 0.0 }
        } else {
            let (w, al) = flat_attitude_rates(r.a * m - dist + Vector2::new(0.0, mg), r.j * m, r.s * m);
            AttitudeCommand { theta: theta_c, omega: w, alpha: al }
        };

        // --- orientation level ----------------------------------------------
        let arow = self.att_clf.eval(theta, omega, &attitude_c);
        let (aa, ab) = arow.as_row(cfg.eta2);
        // The torque the objective stays closest to: the row's boundary
        // (attitude_nominal), or the feed-forward.
        let torque_ff = if cfg.attitude_nominal {
            self.att_clf.boundary_torque(theta, omega, &attitude_c, cfg.eta2)
        } else if cfg.feedforward {
            self.params.inertia * attitude_c.alpha
        } else {
            0.0
        };
        let aqp = AttitudeQp {
            lambda1: cfg.lambda1,
            lambda2: cfg.lambda2,
            thrust_c,
            torque_ff,
            clf_a: aa[1],
            clf_b: ab,
            polygon: self.polygon,
        };
        let solved = match on {
            // Interior of the polygon: F = F_c, and M from the CLF row held
            // active (M = M_ff − μa, δ = μ/λ₂) or not (M = M_ff).
            Some(pc) => Ok(aqp.interior(pc.attitude_active)),
            None => self.att_solver.solve(&aqp).and_then(|s| aqp.check(s)),
        };
        let sol = match solved {
            Ok(s) => s,
            Err(e) => {
                faults.attitude = Some(e);
                self.attitude_fallback(&aqp, theta, omega, &attitude_c)
            }
        };
        let input = if floor_recovery { self.floor_recovery(theta, omega) } else { Input::new(sol.thrust, sol.torque) };
        limited |= floor_recovery;
        let attitude_active = match self.switch_rule {
            SwitchRule::InUse => (sol.torque - torque_ff).abs() > 1e-12 * (1.0 + torque_ff.abs()),
            SwitchRule::Active => aqp.clf_a * torque_ff > aqp.clf_b,
        };
        let m_piece = aqp.interior(attitude_active).torque;
        let pieces = Pieces {
            position_active,
            attitude_active,
            // The piece's closed form is the QP's answer only inside the polygon.
            interior: !limited && !faults.any() && thrust_c > 0.0 && self.polygon.violation(thrust_c, m_piece) < 0.0,
        };

        Command {
            input,
            rotors: self.params.unmix(input),
            force,
            thrust_vector: t,
            thrust_c,
            attitude_c,
            v_pos,
            v_att: arow.v,
            slack: sol.slack,
            disturbance: dist,
            limited,
            faults,
            pieces,
            barrier_h,
            barrier_active,
            recovery: floor_recovery,
        }
    }

    /// `cmd` (the law at `x` with disturbance estimate `dist` and reference
    /// `r`) led through rotors of time constant `tau`: backstepping through a
    /// first-order actuator. With `u̇ = (u_c − u)/τ`, the command
    /// `u_c = u* + τ u̇*` makes the error `e = u − u*` obey `ė = −e/τ`
    /// whatever u* does, so both levels see their own law up to a transient
    /// that dies at the rotors' rate (`docs/ARCHITECTURE.md`, rotor lag).
    /// `u̇*` is the derivative of the piece in use along the model flow with
    /// the thrust the rotors give now (`actual`) and along the reference, a
    /// forward difference over the control period `dt` (over a shorter step
    /// a jump of u* between pieces would be led `dt/h` times too much); the led command is pulled back
    /// into the actuator polygon along the segment from u* (inside it).
    pub fn lead(
        &mut self,
        cmd: Command,
        x: &State,
        dist: Vector2<f64>,
        r: &RefPoint,
        actual: Input,
        tau: f64,
        dt: f64,
    ) -> Command {
        if !(tau > 0.0 && dt > 0.0) || cmd.faults.any() {
            return cmd;
        }
        let h = dt;
        let ext = planar_sim::model::External { force_x: dist.x, force_y: dist.y, torque: 0.0 };
        let xh = x + self.params.deriv(x, actual, &ext) * h;
        let rh = RefPoint { p: r.p + r.v * h, v: r.v + r.a * h, a: r.a + r.j * h, j: r.j + r.s * h, s: r.s };
        let ahead = self.compute_on(&xh, dist, &rh, Some(cmd.pieces));
        // Not across the hand-over between the floor recovery and the
        // cascade: the difference there is a jump, not a rate (led, it cut
        // the thrust of a fast fall to zero for two steps as the recovery
        // ended), and the recovery asks the limits anyway.
        if ahead.faults.any() || cmd.recovery || ahead.recovery {
            return cmd;
        }
        let (u, w) = (cmd.input, ahead.input);
        let led = Input::new(u.thrust + tau * (w.thrust - u.thrust) / h, u.torque + tau * (w.torque - u.torque) / h);
        if !(led.thrust.is_finite() && led.torque.is_finite()) {
            return cmd;
        }
        let input = self.toward(u, led);
        Command { input, rotors: self.params.unmix(input), ..cmd }
    }

    /// `cmd` for a plant whose thrust and torque are `gain` and
    /// `torque_gain` times the model's (the estimator's effectiveness
    /// estimates): each divided by its gain, kept in
    /// the actuator polygon along the segment from the model's.
    pub fn with_gains(&self, cmd: Command, gain: f64, torque_gain: f64) -> Command {
        let ok = |g: f64| g.is_finite() && g > 0.0;
        if !(ok(gain) && ok(torque_gain)) || (gain == 1.0 && torque_gain == 1.0) {
            return cmd;
        }
        let want = Input::new(cmd.input.thrust / gain, cmd.input.torque / torque_gain);
        let input = self.toward(cmd.input, want);
        Command { input, rotors: self.params.unmix(input), ..cmd }
    }

    /// The point of the segment from `from` (inside the actuator polygon)
    /// to `to` farthest along it that is still inside (bisection).
    fn toward(&self, from: Input, to: Input) -> Input {
        if self.polygon.violation(to.thrust, to.torque) <= 0.0 {
            return to;
        }
        let at = |s: f64| {
            Input::new(from.thrust + s * (to.thrust - from.thrust), from.torque + s * (to.torque - from.torque))
        };
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            let p = at(mid);
            if self.polygon.violation(p.thrust, p.torque) <= 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        at(lo)
    }

    /// The force when the thrust polygon and the fence barriers (rows of
    /// `filter` from `first_barrier` on) do not meet: the vehicle is too fast
    /// or too close to a face to stop in time. The thrust limits win: the
    /// point of the polygon that least violates the most violated barrier
    /// (nearest the CLF-QP's force along it). Without the polygon
    /// (`saturation_aware` off) that barrier's own projection.
    fn barriers_out_of_reach(&self, filter: &PositionQp, first_barrier: usize) -> Vector2<f64> {
        let f0 = filter.f_ff;
        let barriers = &filter.rows()[first_barrier..];
        let Some(worst) = barriers.iter().max_by(|x, y| (x.a.dot(&f0) - x.b).total_cmp(&(y.a.dot(&f0) - y.b))) else {
            return f0;
        };
        let n = worst.a.norm().max(f64::MIN_POSITIVE);
        let (a, b) = ([worst.a.x / n, worst.a.y / n], worst.b / n);
        let f = if self.cfg.saturation_aware {
            let s = super::qp::exact::penalized_polygon(
                self.cfg.q,
                [f0.x, f0.y],
                a,
                b,
                BARRIER_BREACH_WEIGHT,
                &self.thrust_polygon,
            );
            Vector2::new(s[0], s[1])
        } else {
            let mut one = PositionQp::new(filter.q, f0);
            one.push(worst.a, worst.b);
            one.on_row(0)
        };
        if f.x.is_finite() && f.y.is_finite() {
            f
        } else {
            Vector2::zeros()
        }
    }

    /// The floor recovery's input ([`recovery::input`]), reached from half
    /// thrust as far as the thrust polygon allows.
    fn floor_recovery(&self, theta: f64, omega: f64) -> Input {
        let p = &self.params;
        self.toward(Input::new(0.5 * p.thrust_max, 0.0), recovery::input(p, theta, omega))
    }

    /// Fallback when the position QP result is refused: the fixed-gain law
    /// that meets the CLF decrease condition with equality,
    /// `f = f_ff − √m((η₁/2) z + (√m c + √k₁)(v − v_ref))`… written from the
    /// CLF itself so that `L_g V f = −L_f V − η₁ V` holds.
    fn position_fallback(&self, p: Vector2<f64>, v: Vector2<f64>, r: &RefPoint, dist: Vector2<f64>) -> Vector2<f64> {
        let sm = self.params.mass.sqrt();
        let z = self.pos_clf.composite(p, v, r);
        let f = r.a * self.params.mass
            - dist
            - ((z * (0.5 * self.cfg.eta1)) + (v - r.v) * (sm * self.cfg.c + self.cfg.k1.sqrt())) * sm;
        if f.x.is_finite() && f.y.is_finite() {
            f
        } else {
            Vector2::zeros() // hover thrust vector
        }
    }

    /// Fallback when the orientation QP result is refused: `F = F_c` and the
    /// torque making `ṡ = −(η₂/2) s` (the row's boundary, [`OrientationClf::boundary_torque`]), both clamped into the box and the polygon
    /// (torque first shrunk toward 0 until the point is inside).
    fn attitude_fallback(&self, qp: &AttitudeQp, theta: f64, omega: f64, c: &AttitudeCommand) -> AttitudeSolution {
        let m_raw = self.att_clf.boundary_torque(theta, omega, c, self.cfg.eta2);
        let fmax = self.params.thrust_max;
        let mmax = self.params.torque_max;
        let f = if qp.thrust_c.is_finite() { qp.thrust_c.clamp(0.0, fmax) } else { self.params.hover_thrust() };
        let mut m = if m_raw.is_finite() { m_raw.clamp(-mmax, mmax) } else { 0.0 };
        for _ in 0..60 {
            if self.polygon.violation(f, m) <= 0.0 {
                break;
            }
            m *= 0.5;
        }
        if self.polygon.violation(f, m) > 0.0 {
            m = 0.0;
        }
        AttitudeSolution { thrust: f, torque: m, slack: (qp.clf_a * m - qp.clf_b).max(0.0) }
    }
}

/// Weight of the most violated barrier when no force of the thrust polygon
/// meets all barriers (the thrust limits win; this one is violated least).
pub const BARRIER_BREACH_WEIGHT: f64 = 1.0e6;

/// The thrust polygon in force coordinates f = T − [0, mg]: thrust vectors T
/// with T_y ≥ thrust_y_min, |T_x| ≤ T_y tan(tilt_max), and |T| ≤ thrust_fraction·F_max
/// (the arc replaced by two chords, so the polygon lies inside the disc).
pub fn thrust_polygon(cfg: &ControllerConfig, thrust_max: f64, mg: f64) -> Polygon {
    let (s, c) = cfg.tilt_max.sin_cos();
    let top = cfg.thrust_fraction * thrust_max;
    let floor = cfg.thrust_y_min.min(0.5 * top * c);
    let tan = s / c;
    let t = [[-floor * tan, floor], [floor * tan, floor], [top * s, top * c], [0.0, top], [-top * s, top * c]];
    let v: Vec<[f64; 2]> = t.iter().map(|p| [p[0], p[1] - mg]).collect();
    Polygon::from_vertices(&v)
}

/// The position CLF row `a·f ≤ b` softened by the speed `s` (m/s; 0: the
/// row as it is). The min-norm answer of a hard row moves the force by
/// `viol / (aᵀQ⁻¹a)` along `Q⁻¹a`, with `viol = a·f_ff − b`; as the composite
/// error z (and with it `a = L_g V = z/√m`) passes near zero its direction
/// turns while that step does not shrink (it tends to the velocity error
/// along ẑ), so measurement noise near the reference turns into force, and
/// thrust-direction, jumps. Softened, the step is
/// `viol / (aᵀQ⁻¹a + s²)`: the relaxed CLF-QP with slack weight 1/s², which
/// is Lipschitz at z = 0 and the hard row once `|a| ≫ s`. The row is
/// returned with `b` moved so that its hard projection is that step.
// The negated comparisons are meant: a NaN speed or violation leaves the row as it is.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
pub fn soften(a: Vector2<f64>, b: f64, f_ff: Vector2<f64>, q: [f64; 2], s: f64) -> f64 {
    let viol = a.dot(&f_ff) - b;
    if !(s > 0.0) || !(viol > 0.0) {
        return b;
    }
    let n2 = a.x * a.x / q[0] + a.y * a.y / q[1];
    a.dot(&f_ff) - viol * n2 / (n2 + s * s)
}

/// θ̇ and θ̈ of the thrust direction θ = atan2(T_x, T_y) from T and its first
/// two time derivatives (differential flatness: T = m a_ref + [0, m g] − d̂,
/// Ṫ = m j_ref, T̈ = m s_ref).
pub fn flat_attitude_rates(t: Vector2<f64>, td: Vector2<f64>, tdd: Vector2<f64>) -> (f64, f64) {
    let d = t.norm_squared();
    if d < 1e-12 {
        return (0.0, 0.0);
    }
    let n = t.y * td.x - t.x * td.y;
    let nd = t.y * tdd.x - t.x * tdd.y;
    let dd = 2.0 * t.dot(&td);
    (n / d, (nd * d - n * dd) / (d * d))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn off_reference() -> (State, RefPoint) {
        let x = State::new(0.3, -0.2, 0.1, 0.5, -0.4, 0.2);
        let r = RefPoint {
            p: Vector2::new(0.0, 0.0),
            v: Vector2::zeros(),
            a: Vector2::new(0.5, -0.2),
            j: Vector2::new(0.1, 0.0),
            s: Vector2::new(0.0, 0.01),
        };
        (x, r)
    }

    #[test]
    fn compute_on_its_own_piece_is_compute() {
        let cfg = ControllerConfig::default();
        let mut c = Cascade::new(PlanarParams::default(), cfg, SolverKind::Exact);
        let (x, r) = off_reference();
        for scale in [1e-2, 1e-3, 1e-6] {
            let xs = State::from_iterator(x.iter().map(|v| v * scale));
            let a = c.compute(&xs, Vector2::zeros(), &r);
            assert!(a.pieces.interior, "{a:?}");
            let b = c.compute_on(&xs, Vector2::zeros(), &r, Some(a.pieces));
            assert!((a.input.thrust - b.input.thrust).abs() <= 1e-12 * a.input.thrust.abs(), "{a:?} {b:?}");
            assert!((a.input.torque - b.input.torque).abs() <= 1e-12 * (1.0 + a.input.torque.abs()), "{a:?} {b:?}");
        }
    }

    #[test]
    fn compute_on_holds_a_piece_across_its_switch() {
        let mut c = Cascade::new(PlanarParams::default(), ControllerConfig::default(), SolverKind::Exact);
        let (x, r) = off_reference();
        let x = x * 1e-2;
        let active = c.compute(&x, Vector2::zeros(), &r);
        assert!(active.pieces.interior && active.pieces.position_active, "{:?}", active.pieces);
        // Held inactive, the force is the feed-forward alone.
        let inactive = Pieces { position_active: false, ..active.pieces };
        let b = c.compute_on(&x, Vector2::zeros(), &r, Some(inactive));
        assert_eq!(b.force, r.a * PlanarParams::default().mass);
        // A piece that is not interior means "solve".
        let solve = Pieces { interior: false, ..inactive };
        assert_eq!(c.compute_on(&x, Vector2::zeros(), &r, Some(solve)).input, active.input);
    }

    #[test]
    fn flat_rates_match_finite_difference() {
        let tf = |t: f64| Vector2::new((t * 0.7).sin() * 3.0, 9.81 + t.cos());
        let th = |t: f64| tf(t).x.atan2(tf(t).y);
        let h = 1e-4;
        let t0 = 0.8;
        let td = (tf(t0 + h) - tf(t0 - h)) / (2.0 * h);
        let tdd = (tf(t0 + h) - 2.0 * tf(t0) + tf(t0 - h)) / (h * h);
        let (w, a) = flat_attitude_rates(tf(t0), td, tdd);
        let wn = (th(t0 + h) - th(t0 - h)) / (2.0 * h);
        let an = (th(t0 + h) - 2.0 * th(t0) + th(t0 - h)) / (h * h);
        assert!((w - wn).abs() < 1e-6 && (a - an).abs() < 1e-4, "{w} {wn} {a} {an}");
    }

    #[test]
    fn hover_trim_at_the_target() {
        let p = PlanarParams::default();
        let mut c = Cascade::new(p, ControllerConfig::default(), SolverKind::Exact);
        let x = State::new(2.0, 3.0, 0.0, 0.0, 0.0, 0.0);
        let cmd = c.compute(&x, Vector2::zeros(), &RefPoint::still(Vector2::new(2.0, 3.0)));
        assert!((cmd.input.thrust - p.hover_thrust()).abs() < 1e-12, "{:?}", cmd.input);
        assert!(cmd.input.torque.abs() < 1e-12);
        assert!((cmd.rotors.u1 - cmd.rotors.u2).abs() < 1e-12);
    }

    #[test]
    fn sign_conventions_of_the_response() {
        let p = PlanarParams::default();
        let mut c = Cascade::new(p, ControllerConfig::default(), SolverKind::Exact);
        // Target to +x: tilt command positive, torque positive from level.
        let cmd = c.compute(&State::zeros(), Vector2::zeros(), &RefPoint::still(Vector2::new(1.0, 0.0)));
        assert!(cmd.attitude_c.theta > 0.0 && cmd.input.torque > 0.0, "{cmd:?}");
        // Target above: more than hover thrust, no torque.
        let cmd = c.compute(&State::zeros(), Vector2::zeros(), &RefPoint::still(Vector2::new(0.0, 1.0)));
        assert!(cmd.input.thrust > p.hover_thrust() && cmd.input.torque.abs() < 1e-12, "{cmd:?}");
    }

    #[test]
    fn tilt_limit_and_floor_hold() {
        let p = PlanarParams::default();
        let cfg = ControllerConfig::default();
        let mut c = Cascade::new(p, cfg, SolverKind::Exact);
        // Far below and to the side, falling: force would point down.
        let x = State::new(0.0, 100.0, 0.0, 0.0, 30.0, 0.0);
        let cmd = c.compute(&x, Vector2::zeros(), &RefPoint::still(Vector2::new(-100.0, 0.0)));
        assert!(cmd.thrust_vector.y >= cfg.thrust_y_min);
        assert!(cmd.attitude_c.theta.abs() <= cfg.tilt_max + 1e-12);
        assert!(cmd.limited);
    }

    #[test]
    fn far_from_the_reference_the_force_stays_in_the_thrust_polygon() {
        let p = PlanarParams::default();
        let cfg = ControllerConfig::default();
        let mut c = Cascade::new(p, cfg, SolverKind::Exact);
        for (x, y, vx, vy) in [(7.0, 7.0, 0.0, 0.0), (-30.0, 4.0, 5.0, -8.0), (0.0, -20.0, 0.0, -15.0)] {
            let s = State::new(x, y, 0.0, vx, vy, 0.0);
            let cmd = c.compute(&s, Vector2::zeros(), &RefPoint::still(Vector2::zeros()));
            let f = cmd.force;
            assert!(c.thrust_polygon().violation(f.x, f.y) <= 1e-9, "{f} outside");
            let t = cmd.thrust_vector;
            assert!(t.y >= cfg.thrust_y_min - 1e-9 && t.x.abs() <= t.y * cfg.tilt_max.tan() + 1e-9, "{t}");
            assert!(t.norm() <= cfg.thrust_fraction * p.thrust_max + 1e-9, "{t}");
            assert!(cmd.limited && !cmd.faults.any(), "{cmd:?}");
            // at rest, the force points back toward the reference
            if vx == 0.0 && vy == 0.0 {
                assert!(f.dot(&Vector2::new(x, y)) < 0.0, "{f} at ({x}, {y})");
            }
        }
    }

    #[test]
    fn non_finite_state_never_reaches_the_actuator() {
        let p = PlanarParams::default();
        let mut c = Cascade::new(p, ControllerConfig::default(), SolverKind::Exact);
        let x = State::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0);
        let cmd = c.compute(&x, Vector2::zeros(), &RefPoint::still(Vector2::zeros()));
        assert!(cmd.input.thrust.is_finite() && cmd.input.torque.is_finite());
        assert!(cmd.input.thrust >= 0.0 && cmd.input.thrust <= p.thrust_max);
        assert!(cmd.faults.any());
    }

    /// An attitude setpoint is flown with the hard rows in force: asked to
    /// tilt toward a fence face it is about to cross, the barrier rows turn
    /// the force around; away from the fence the pitch and thrust asked
    /// for are what the orientation level tracks.
    #[test]
    fn an_attitude_request_keeps_to_the_fence() {
        let p = PlanarParams::default();
        let mut c = Cascade::new(p, ControllerConfig::default(), SolverKind::Exact);
        let req = AttitudeRequest { theta: 0.3, omega: 0.0, thrust: p.hover_thrust() / 0.3f64.cos() };
        let free = c.compute_request(&State::new(0.0, 10.0, 0.3, 0.0, 0.0, 0.0), Vector2::zeros(), &req);
        assert!((free.attitude_c.theta - 0.3).abs() < 1e-9, "{:?}", free.attitude_c);
        assert!((free.thrust_c - req.thrust).abs() < 1e-6 && !free.barrier_active && free.v_pos.is_nan());
        c.set_fence(Some(SafeBox { x: (-20.0, 10.0), y: (0.0, f64::INFINITY) }));
        let near = c.compute_request(&State::new(9.0, 10.0, 0.3, 3.0, 0.0, 0.0), Vector2::zeros(), &req);
        assert!(near.barrier_active && near.force.x < 0.0, "brakes before the fence: {:?}", near.force);
        assert!(near.attitude_c.theta < 0.0, "tilted back: {}", near.attitude_c.theta);
    }

    /// The default cascade with a floor at y = 0 (the Monte Carlo's ground),
    /// and a target 20 m above it.
    fn over_a_floor() -> (PlanarParams, Cascade, RefPoint) {
        let p = PlanarParams::default();
        let mut c = Cascade::new(p, ControllerConfig::default(), SolverKind::Exact);
        c.set_fence(Some(SafeBox { x: (f64::NEG_INFINITY, f64::INFINITY), y: (0.0, f64::INFINITY) }));
        (p, c, RefPoint::still(Vector2::new(0.0, 20.0)))
    }

    /// Falling fast onto a floor: full thrust, and the torque levels the
    /// body (toward θ = 0, braking the spin as it gets there); a slow
    /// descent to the same floor is the cascade's.
    #[test]
    fn a_fast_fall_onto_the_floor_is_a_full_thrust_levelling_recovery() {
        let (p, mut c, r) = over_a_floor();
        for (theta, omega) in [(0.5, 0.0), (-0.5, 0.0), (0.1, -3.0)] {
            let cmd = c.compute(&State::new(0.0, 1.0, theta, 0.0, -4.0, omega), Vector2::zeros(), &r);
            assert_eq!(cmd.input.thrust, p.thrust_max, "θ {theta} ω {omega}: {:?}", cmd.input);
            // the switching curve θ + ω|ω|/(2α) gives the torque's sign
            let alpha = FLOOR_RECOVERY_ACCEL * p.torque_max / p.inertia;
            let sigma = theta + omega * omega.abs() / (2.0 * alpha);
            assert!(cmd.input.torque * sigma < 0.0 && cmd.limited, "θ {theta} ω {omega}: {:?}", cmd.input);
        }
        let here = RefPoint::still(Vector2::new(0.0, 5.0));
        let slow = c.compute(&State::new(0.0, 5.0, 0.0, 0.0, -0.5, 0.0), Vector2::zeros(), &here);
        assert!(slow.input.thrust < 0.9 * p.thrust_max && !slow.limited, "{:?}", slow.input);
    }

    /// Leading the command through the rotor lag differentiates it over a
    /// step; across the hand-over between the floor recovery and the cascade
    /// that difference is a jump, and led it cut a fast fall's thrust to
    /// zero. The recovery's command is not led, nor the cascade's at the
    /// hand-over: falling at 3.3 m/s, the thrust stays above hover at every
    /// height through the hand-over.
    #[test]
    fn the_rotor_lead_is_not_taken_across_the_floor_recoverys_hand_over() {
        let (p, mut c, r) = over_a_floor();
        let actual = Input::new(p.thrust_max, p.torque_max);
        let (mut seen_recovery, mut seen_cascade) = (false, false);
        for k in 0..200 {
            let h = 0.5 + 0.01 * k as f64;
            let x = State::new(0.0, h, -0.3, 0.0, -3.3, 5.0);
            let cmd = c.compute(&x, Vector2::zeros(), &r);
            let led = c.lead(cmd.clone(), &x, Vector2::zeros(), &r, actual, 0.023, 0.01);
            if cmd.recovery {
                seen_recovery = true;
                assert_eq!(led.input, cmd.input, "h {h}: the recovery is not led");
            } else {
                seen_cascade = true;
            }
            assert!(led.input.thrust > p.hover_thrust(), "h {h}: {:?} (recovery {})", led.input, cmd.recovery);
        }
        assert!(seen_recovery && seen_cascade, "the sweep crosses the hand-over");
    }

    /// The softened row's min-norm step is `viol/(aᵀQ⁻¹a + s²)` along
    /// `Q⁻¹a`: the hard row's for `|a| ≫ s` or s = 0, shrinking with |a|
    /// near z = 0 (Lipschitz there), and a row the feed-forward meets, or
    /// a NaN, is left alone.
    #[test]
    fn the_softened_row_is_the_relaxed_clf_qp() {
        let (f_ff, q) = (Vector2::new(1.0, 2.0), [1.0, 4.0]);
        let step = |a: Vector2<f64>, b: f64, s: f64| {
            let b2 = soften(a, b, f_ff, q, s);
            let n2 = a.x * a.x / q[0] + a.y * a.y / q[1];
            (a.dot(&f_ff) - b2) / n2 // the hard projection's multiplier on the softened row
        };
        let a = Vector2::new(0.3, -0.4);
        let b = a.dot(&f_ff) - 0.5; // violated by 0.5
        let n2 = 0.09 + 0.16 / 4.0;
        assert!((step(a, b, 0.0) - 0.5 / n2).abs() < 1e-12, "s = 0: the hard row");
        assert!((step(a, b, 0.2) - 0.5 / (n2 + 0.04)).abs() < 1e-12);
        // near z = 0 the correction shrinks with |a| (hard: it would not)
        let tiny = a * 1e-3;
        let (soft, hard) = (step(tiny, tiny.dot(&f_ff) - 5e-4, 0.2) * tiny.norm(), 5e-4 / tiny.norm());
        assert!(soft < 1e-3 * hard, "soft {soft}, hard {hard}");
        assert_eq!(soften(a, a.dot(&f_ff) + 1.0, f_ff, q, 0.2), a.dot(&f_ff) + 1.0, "met: unchanged");
        assert_eq!(soften(a, b, f_ff, q, f64::NAN), b);
    }
}
