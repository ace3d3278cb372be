//! Targets → smooth, feasible references (pure, in plant time), kept
//! inside the geofence: a goal outside is moved to the nearest point inside
//! ([`Guidance::set_fence`]), and a velocity or trajectory reference stops
//! there.

use crate::control::barrier::SafeBox;
use crate::reference::{Brake, Leg, PathLimits, RefPoint, Reference};
use nalgebra::Vector2;

/// What a ground station asked for, in the planar frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target {
    /// A point: flown through a minimum-jerk path within the limits.
    Position(Vector2<f64>),
    /// A velocity: the reference position integrates it.
    Velocity(Vector2<f64>),
    /// A trajectory point with feed-forward: extrapolated from its time.
    Trajectory { p: Vector2<f64>, v: Vector2<f64>, a: Vector2<f64> },
    /// An acceleration: the reference's velocity and position integrate it
    /// from the reference's state, each velocity component stopping at its
    /// axis limit.
    Acceleration(Vector2<f64>),
}

/// Speed and acceleration limits by axis (PX4's MPC_XY_VEL_MAX,
/// MPC_ACC_HOR_MAX, MPC_Z_VEL_MAX_UP / _DN, MPC_ACC_UP_MAX / _DOWN_MAX).
/// A straight path gets the largest scalar limits whose components keep
/// inside them: along a unit direction u, speed ≤ xy / |u_x| and
/// ≤ z_up (z_dn) / |u_y| when climbing (descending); acceleration likewise,
/// with the smaller of up and down (a path accelerates and decelerates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisLimits {
    pub xy_vel: f64,
    pub acc_hor: f64,
    pub z_vel_up: f64,
    pub z_vel_dn: f64,
    pub acc_up: f64,
    pub acc_down: f64,
}

impl AxisLimits {
    /// No limit by axis.
    pub const NONE: AxisLimits = AxisLimits {
        xy_vel: f64::INFINITY,
        acc_hor: f64::INFINITY,
        z_vel_up: f64::INFINITY,
        z_vel_dn: f64::INFINITY,
        acc_up: f64::INFINITY,
        acc_down: f64::INFINITY,
    };

    pub fn of(v: &crate::config::VehicleSettings) -> Self {
        AxisLimits {
            xy_vel: v.xy_vel_max,
            acc_hor: v.acc_hor_max,
            z_vel_up: v.z_vel_max_up,
            z_vel_dn: v.z_vel_max_dn,
            acc_up: v.acc_up_max,
            acc_down: v.acc_down_max,
        }
    }

    /// The scalar (speed, acceleration) limits of a straight path along `d`.
    pub fn along(&self, d: Vector2<f64>) -> (f64, f64) {
        let n = d.norm();
        if !(n > 1e-9) {
            return (f64::INFINITY, f64::INFINITY);
        }
        let (ux, uy) = (d.x.abs() / n, d.y / n);
        let cap = |lim: f64, u: f64| if u > 1e-9 { lim / u } else { f64::INFINITY };
        let z_vel = if uy > 0.0 { self.z_vel_up } else { self.z_vel_dn };
        let speed = cap(self.xy_vel, ux).min(cap(z_vel, uy.abs()));
        let accel = cap(self.acc_hor, ux).min(cap(self.acc_up.min(self.acc_down), uy.abs()));
        (speed, accel)
    }

    /// A velocity target inside the limits, component by component.
    pub fn clamp_velocity(&self, v: Vector2<f64>) -> Vector2<f64> {
        Vector2::new(v.x.clamp(-self.xy_vel, self.xy_vel), v.y.clamp(-self.z_vel_dn, self.z_vel_up))
    }
}

/// The reference the controller follows.
#[derive(Debug, Clone)]
pub struct Guidance {
    mode: RefMode,
    pub limits: PathLimits,
    /// Limits by axis, on top of `limits`.
    pub axes: AxisLimits,
    last: RefPoint,
    /// Plant time of `last`.
    last_t: f64,
    /// A goal (and speed limit) to fly to once the current braking ends.
    then: Option<(Vector2<f64>, f64)>,
    /// The box targets are kept in and how far inside it they stop (m).
    fence: Option<(SafeBox, f64)>,
    /// The point outside the fence the current target (or the reference)
    /// was moved from, if the fence moved it.
    cut: Option<Vector2<f64>>,
}

/// Below this reference speed (m/s) a new path starts at once; above it the
/// reference first brakes to rest.
pub const MOVING: f64 = 0.05;
/// Deceleration used when braking (fraction of the path acceleration limit).
pub const BRAKE_FRACTION: f64 = 0.5;

#[derive(Debug, Clone)]
enum RefMode {
    Path {
        reference: Reference,
        goal: Vector2<f64>,
    },
    /// A leg through `goal` without stopping (a mission waypoint passed
    /// through): when it ends, the next leg starts from its end state at
    /// its end time ([`Guidance::fly_leg`]); if none is given in the step
    /// it ended in, the reference stops at `goal`.
    Pass {
        leg: Leg,
        goal: Vector2<f64>,
        speed: f64,
        /// Plant time of the first step that saw the leg ended.
        ended_at: Option<f64>,
    },
    Velocity {
        p0: Vector2<f64>,
        v: Vector2<f64>,
        t0: f64,
    },
    Acceleration {
        p0: Vector2<f64>,
        v0: Vector2<f64>,
        a: Vector2<f64>,
        t0: f64,
    },
    /// The latest trajectory point plus a correction (e, ė) that starts at
    /// the difference to the previous reference and decays critically damped.
    Trajectory {
        new: Traj,
        e0: Vector2<f64>,
        ed0: Vector2<f64>,
        tb: f64,
    },
}

/// A trajectory point extrapolated from its time, with the jerk the stream
/// implies: the difference of its last two accelerations over their time
/// stamps, bounded by the path jerk limit. Setpoints carry no jerk, and
/// without it the thrust direction's rate has no feed-forward: the attitude
/// QP, whose feedback acts only when its CLF rate is missed, then turns the
/// vehicle in bursts of torque.
#[derive(Debug, Clone, Copy)]
struct Traj {
    p: Vector2<f64>,
    v: Vector2<f64>,
    a: Vector2<f64>,
    j: Vector2<f64>,
    t0: f64,
}

impl Traj {
    fn at(&self, t: f64) -> (Vector2<f64>, Vector2<f64>, Vector2<f64>) {
        let tau = (t - self.t0).clamp(-MAX_EXTRAPOLATION, MAX_EXTRAPOLATION);
        let (t2, t3) = (tau * tau, tau * tau * tau);
        (
            self.p + self.v * tau + self.a * (0.5 * t2) + self.j * (t3 / 6.0),
            self.v + self.a * tau + self.j * (0.5 * t2),
            self.a + self.j * tau,
        )
    }
}

/// Stream points further apart than this (s) give no jerk estimate.
const JERK_GAP: f64 = 0.5;

/// Bandwidth (rad/s) with which the reference converges onto a new
/// trajectory point: a stream whose points disagree slightly (timing,
/// extrapolation) gives a reference continuous in position and velocity
/// instead of steps.
pub const CONVERGE: f64 = 8.0;

/// How far a trajectory point is extrapolated before it is held (s).
const MAX_EXTRAPOLATION: f64 = 0.5;

impl Guidance {
    pub fn hold(p: Vector2<f64>, limits: PathLimits) -> Self {
        Self {
            mode: RefMode::Path { reference: Reference::Hold(p), goal: p },
            limits,
            axes: AxisLimits::NONE,
            last: RefPoint::still(p),
            last_t: 0.0,
            then: None,
            fence: None,
            cut: None,
        }
    }

    /// Keep targets `inset` inside `fence` from now on (`None`: no fence).
    /// Applies to targets set from now on and, for velocity and trajectory
    /// references, to the reference itself at every step.
    pub fn set_fence(&mut self, fence: Option<SafeBox>, inset: f64) {
        self.fence = fence.map(|b| (b, inset));
    }

    /// Where the current target (or the reference) was outside the fence,
    /// if the fence moved it.
    pub fn cut(&self) -> Option<Vector2<f64>> {
        self.cut
    }

    /// `p` moved inside the fence (unchanged without one).
    fn fenced(&self, p: Vector2<f64>) -> Vector2<f64> {
        self.fence.map_or(p, |(b, inset)| b.project(p, inset))
    }

    /// `goal` moved inside the fence (and `cut` set when it moved).
    fn keep_in(&mut self, goal: Vector2<f64>) -> Vector2<f64> {
        let g = self.fenced(goal);
        self.cut = ((g - goal).norm() > 1e-9).then_some(goal);
        g
    }

    /// A reference stopped at the fence: position projected, and motion
    /// along each axis it was stopped on removed.
    fn stop_at_fence(&mut self, r: RefPoint) -> RefPoint {
        let Some((b, inset)) = self.fence else {
            return r;
        };
        let stopped = crate::control::barrier::stop_at(&b, inset, &r);
        if stopped.p != r.p {
            self.cut = Some(r.p);
        }
        stopped
    }

    /// With limits by axis.
    pub fn with_axes(mut self, axes: AxisLimits) -> Self {
        self.axes = axes;
        self
    }

    /// The reference at plant time `t`.
    pub fn at(&mut self, t: f64) -> RefPoint {
        if let RefMode::Pass { leg, goal, speed, ended_at } = &mut self.mode {
            if t >= leg.end_time() {
                match *ended_at {
                    None => *ended_at = Some(t),
                    Some(seen) if t > seen => {
                        // No next leg came in the step this one ended in:
                        // stop at its goal, from its end state.
                        let (goal, speed, from, t0) = (*goal, *speed, leg.end(), leg.end_time());
                        self.last = from;
                        self.last_t = t0;
                        self.stop_leg(&from, goal, t0, speed);
                    }
                    _ => {}
                }
            }
        }
        if let (Some((goal, speed)), RefMode::Path { reference, .. }) = (self.then, &self.mode) {
            if t >= reference.end_time() {
                self.then = None;
                self.last = reference.at(t);
                self.path_now(goal, t, speed);
            }
        }
        let r = match &self.mode {
            RefMode::Path { reference, .. } => reference.at(t),
            RefMode::Pass { leg, .. } => leg.at(t),
            RefMode::Velocity { p0, v, t0 } => {
                let tau = (t - t0).max(0.0);
                match self.fence {
                    // Each axis's speed toward the fence is held to what can
                    // still stop at it braking at the path's braking
                    // deceleration, √(2·a·d): the reference brakes smoothly to
                    // a stop there (integrated step by step from the last).
                    Some((b, inset)) => {
                        let a = self.limits.accel_max * BRAKE_FRACTION;
                        let dt = (t - self.last_t).clamp(0.0, 0.1);
                        let mut r = RefPoint { p: self.last.p, ..Default::default() };
                        let bounds = [(b.x.0 + inset, b.x.1 - inset), (b.y.0 + inset, b.y.1 - inset)];
                        for (k, &(lo, hi)) in bounds.iter().enumerate() {
                            let (vk, end) = (v[k], if v[k] > 0.0 { hi } else { lo });
                            let room = ((end - r.p[k]) * vk.signum()).max(0.0);
                            let limit = (2.0 * a * room).sqrt();
                            if vk != 0.0 && end.is_finite() && vk.abs() > limit {
                                r.v[k] = limit.copysign(vk);
                                r.a[k] = -a.copysign(vk);
                                self.cut = Some(p0 + v * tau);
                            } else {
                                r.v[k] = vk;
                            }
                            r.p[k] += r.v[k] * dt;
                            if end.is_finite() && (r.p[k] - end) * vk.signum() > 0.0 {
                                r.p[k] = end;
                            }
                        }
                        r
                    }
                    None => RefPoint { p: p0 + v * tau, v: *v, ..Default::default() },
                }
            }
            RefMode::Acceleration { p0, v0, a, t0 } => {
                // per axis: v = v0 + a τ until it meets the limit, then held there
                let tau = (t - t0).max(0.0);
                let lim = [(self.axes.xy_vel, self.axes.xy_vel), (self.axes.z_vel_dn, self.axes.z_vel_up)];
                let mut r = RefPoint::default();
                for k in 0..2 {
                    let cap = (if a[k] > 0.0 { lim[k].1 } else { lim[k].0 }).min(self.limits.speed_max);
                    let end = cap.copysign(a[k]);
                    let hit = if a[k] != 0.0 { ((end - v0[k]) / a[k]).max(0.0) } else { f64::INFINITY };
                    if tau < hit {
                        r.p[k] = p0[k] + v0[k] * tau + 0.5 * a[k] * tau * tau;
                        r.v[k] = v0[k] + a[k] * tau;
                        r.a[k] = a[k];
                    } else {
                        r.p[k] = p0[k] + v0[k] * hit + 0.5 * a[k] * hit * hit + end * (tau - hit);
                        r.v[k] = end;
                    }
                }
                r
            }
            RefMode::Trajectory { new, e0, ed0, tb } => {
                let (pn, vn, an) = new.at(t);
                let jn = if (t - new.t0).abs() < MAX_EXTRAPOLATION { new.j } else { Vector2::zeros() };
                let w = CONVERGE;
                let dt = (t - tb).max(0.0);
                let k = (-w * dt).exp();
                let b = ed0 + e0 * w;
                let e = (e0 + b * dt) * k;
                let ed = (ed0 - b * (w * dt)) * k;
                // The correction's own acceleration is left out of the
                // feed-forward: it would turn every disagreement between
                // stream points into a kick of the thrust direction.
                RefPoint { p: pn + e, v: vn + ed, a: an, j: jn, ..Default::default() }
            }
        };
        // Paths go to goals already inside (`keep_in`); streams are stopped here.
        let r =
            if matches!(self.mode, RefMode::Path { .. } | RefMode::Pass { .. }) { r } else { self.stop_at_fence(r) };
        self.last = r;
        self.last_t = t;
        r
    }

    /// The last reference handed out.
    pub fn last(&self) -> RefPoint {
        self.last
    }

    /// Fly to `goal` now: a minimum-jerk path from the reference if it is at
    /// rest, else a smooth stop first and the path after it.
    fn path_now(&mut self, goal: Vector2<f64>, t: f64, speed_max: f64) {
        let (axis_speed, axis_accel) = self.axes.along(goal - self.last.p);
        let lim = PathLimits {
            speed_max: speed_max.min(self.limits.speed_max).min(axis_speed),
            accel_max: self.limits.accel_max.min(axis_accel),
            ..self.limits
        };
        if self.last.v.norm() > MOVING {
            let b = Brake::new(self.last.p, self.last.v, t, self.limits.accel_max * BRAKE_FRACTION);
            self.mode = RefMode::Path { reference: Reference::Brake(b), goal };
            self.then = Some((goal, lim.speed_max));
        } else {
            // From rest: a degree-9 leg, whose snap (and so the torque
            // feed-forward) starts and ends at zero; the minimum-jerk
            // segment's starts at 360 d/T⁴, a kick of torque at every start.
            let reference = match self.rest_to_rest(self.last.p, goal, t, lim.speed_max) {
                Some(r) => r,
                None => Reference::path(self.last.p, &[goal], t, &lim),
            };
            self.mode = RefMode::Path { reference, goal };
            self.then = None;
        }
    }

    /// Follow a new target from plant time `t`. A position equal to the
    /// current goal (a stream repeating itself) changes nothing.
    pub fn set(&mut self, target: Target, t: f64) {
        let here = self.last.p;
        match target {
            Target::Position(goal) => {
                let goal = self.keep_in(goal);
                if let RefMode::Path { goal: g, .. } = &self.mode {
                    if (g - goal).norm() < 1e-3 {
                        return;
                    }
                }
                self.path_now(goal, t, self.limits.speed_max);
            }
            Target::Velocity(v) => {
                self.cut = None;
                let v = self.axes.clamp_velocity(clamp_norm(v, self.limits.speed_max));
                self.mode = RefMode::Velocity { p0: here, v, t0: t };
                self.then = None;
            }
            Target::Acceleration(a) => {
                self.cut = None;
                let a = clamp_norm(a, self.limits.accel_max);
                let a = Vector2::new(
                    a.x.clamp(-self.axes.acc_hor, self.axes.acc_hor),
                    a.y.clamp(-self.axes.acc_down, self.axes.acc_up),
                );
                // from the reference's velocity, within the limits
                let v0 = self.axes.clamp_velocity(clamp_norm(self.last.v, self.limits.speed_max));
                self.mode = RefMode::Acceleration { p0: here, v0, a, t0: t };
                self.then = None;
            }
            Target::Trajectory { p, v, a } => {
                self.cut = None;
                let j = match &self.mode {
                    RefMode::Trajectory { new: old, .. } if t > old.t0 + 1e-4 && t - old.t0 <= JERK_GAP => {
                        clamp_norm((a - old.a) / (t - old.t0), self.limits.jerk_max)
                    }
                    _ => Vector2::zeros(),
                };
                let new = Traj { p, v, a, j, t0: t };
                // Continuous in position and velocity with the reference now.
                let tb = self.last_t;
                let (pn, vn, _) = new.at(tb);
                self.mode = RefMode::Trajectory { new, e0: self.last.p - pn, ed0: self.last.v - vn, tb };
                self.then = None;
            }
        }
    }

    /// Go to `goal` with a different speed limit (takeoff, landing), braking first if moving.
    pub fn go_to_with_speed(&mut self, goal: Vector2<f64>, t: f64, speed_max: f64) {
        let goal = self.keep_in(goal);
        self.path_now(goal, t, speed_max);
    }

    /// Stop smoothly from the current reference and hold where it ends.
    pub fn stop(&mut self, t: f64) {
        let here = self.last.p;
        if self.last.v.norm() > MOVING {
            let b = Brake::new(here, self.last.v, t, self.limits.accel_max * BRAKE_FRACTION);
            self.mode = RefMode::Path { reference: Reference::Brake(b), goal: b.end_point() };
        } else {
            self.mode = RefMode::Path { reference: Reference::Hold(here), goal: here };
        }
        self.then = None;
    }

    /// Follow the vehicle at `p` moving at `v` (while a ground station flies
    /// it by attitude): the reference is its state, moving on at `v`, so a
    /// stop from here brakes from that motion.
    pub fn follow(&mut self, p: Vector2<f64>, v: Vector2<f64>, t: f64) {
        self.mode = RefMode::Velocity { p0: p, v, t0: t };
        self.last = RefPoint { p, v, ..Default::default() };
        self.last_t = t;
        self.then = None;
    }

    /// Hold still at `p` from now on (the reference jumps there: only for
    /// a vehicle at rest, e.g. on arming).
    pub fn hold_at(&mut self, p: Vector2<f64>) {
        self.mode = RefMode::Path { reference: Reference::Hold(p), goal: p };
        self.last = RefPoint::still(p);
        self.then = None;
    }

    /// Fly to `goal` along one leg from the reference's state, through it
    /// toward `next` without stopping when `next` is given (a mission
    /// waypoint with no hold time), else coming to rest there. A leg that
    /// follows a passed one starts at that one's end, from its end state,
    /// so the reference stays continuous up to its snap.
    ///
    /// The pass velocity points along the bisector of the legs in and out,
    /// at the cruise speed (capped by the axis limits along it) times
    /// cos²(α/2) for a turn of α; the pass acceleration is that of the
    /// circle through the three points (at most half the path acceleration
    /// limit), with its jerk and snap, so a polygon of close waypoints is flown as
    /// the curve through them. The speed is lowered (×0.9, up to 24 times)
    /// until the leg is feasible and the vehicle could still stop at
    /// `next`; if no pass is feasible the leg stops at `goal`, and if no
    /// leg is, the old brake-then-path.
    pub fn fly_leg(&mut self, goal: Vector2<f64>, next: Option<Vector2<f64>>, t: f64, speed: f64) {
        let (from, t0) = match &self.mode {
            RefMode::Pass { leg, .. } if t >= leg.end_time() => (leg.end(), leg.end_time()),
            _ => (self.last, t),
        };
        self.last = from;
        self.last_t = t0;
        let goal = self.keep_in(goal);
        let speed = speed.min(self.limits.speed_max);
        let len = (goal - from.p).norm();
        if let Some(next) = next.map(|n| self.fenced(n)) {
            let out_len = (next - goal).norm();
            if len > 1e-3 && out_len > 1e-3 {
                let (u_in, u_out) = ((goal - from.p) / len, (next - goal) / out_len);
                let cos = u_in.dot(&u_out);
                let bis = u_in + u_out;
                if cos > -0.9 && bis.norm() > 1e-6 {
                    let dir = bis.normalize();
                    let kappa = 2.0 * (u_in.x * u_out.y - u_in.y * u_out.x).abs() / (next - from.p).norm();
                    let turn = u_out - u_in;
                    let normal = if turn.norm() > 1e-9 { turn.normalize() } else { Vector2::zeros() };
                    let ok = self.leg_ok(speed, Some(u_in));
                    let ok_out = self.leg_ok(speed, Some(u_out));
                    let mut v = speed.min(self.axes.along(dir).0) * 0.5 * (1.0 + cos);
                    for _ in 0..24 {
                        let a_n = (v * v * kappa).min(0.5 * self.limits.accel_max);
                        let exit = RefPoint {
                            p: goal,
                            v: dir * v,
                            a: normal * a_n,
                            // circular motion at ω = a_n / v: j = −v ω² t̂, s = −v ω³ n̂
                            j: if v > 1e-6 { dir * (-a_n * a_n / v) } else { Vector2::zeros() },
                            s: if v > 1e-6 { normal * (-a_n * a_n * a_n / (v * v)) } else { Vector2::zeros() },
                        };
                        let can_stop = || {
                            Leg::fastest(&exit, &RefPoint::still(next), 0.0, self.t_min(out_len, speed), &ok_out)
                                .is_some()
                        };
                        if let Some(leg) = Leg::fastest(&from, &exit, t0, self.t_min(len, speed), &ok) {
                            if can_stop() {
                                self.mode = RefMode::Pass { leg, goal, speed, ended_at: None };
                                self.then = None;
                                return;
                            }
                        }
                        v *= 0.9;
                    }
                }
            }
        }
        self.stop_leg(&from, goal, t0, speed);
    }

    /// A leg from `from` (at `t0`) to rest at `goal`, or brake-then-path if
    /// none is feasible.
    fn stop_leg(&mut self, from: &RefPoint, goal: Vector2<f64>, t0: f64, speed: f64) {
        let len = (goal - from.p).norm();
        if len < 1e-6 && from.v.norm() < 1e-6 && from.a.norm() < 1e-6 {
            self.mode = RefMode::Path { reference: Reference::Hold(goal), goal };
            self.then = None;
            return;
        }
        let at_rest = from.v.norm() < 1e-9 && from.a.norm() < 1e-9 && from.j.norm() < 1e-9;
        if at_rest {
            if let Some(reference) = self.rest_to_rest(from.p, goal, t0, speed) {
                self.mode = RefMode::Path { reference, goal };
                self.then = None;
                return;
            }
        }
        match Leg::fastest(
            from,
            &RefPoint::still(goal),
            t0,
            self.t_min(len, speed),
            self.leg_ok(speed, Some(goal - from.p)),
        ) {
            Some(leg) => {
                self.mode = RefMode::Path { reference: Reference::Leg(leg), goal };
                self.then = None;
            }
            None => self.path_now(goal, t0, speed),
        }
    }

    /// A straight path from rest at `from` to rest at `goal`, starting at
    /// `t0`: a leg speeding up to the cruise speed v, a cruise at v, and a
    /// leg slowing down, each of the end legs the quickest that keeps to the
    /// limits on its own (it covers v T / 2). A single polynomial from rest to rest
    /// averages 1/2.5 of its peak speed; with the cruise a long step flies
    /// at the limit, as PX4's does. v starts at the lowest speed limit
    /// along the path and is lowered (×0.9) until both end legs fit.
    /// `None` when the path is degenerate or nothing fits.
    fn rest_to_rest(&self, from: Vector2<f64>, goal: Vector2<f64>, t0: f64, speed: f64) -> Option<Reference> {
        let len = (goal - from).norm();
        if !(len > 1e-9) || !len.is_finite() {
            return None;
        }
        let u = (goal - from) / len;
        let ok = self.leg_ok(speed, Some(u));
        let mut v = speed.min(self.limits.speed_max).min(self.axes.along(u).0);
        for _ in 0..60 {
            let cruise = RefPoint { v: u * v, ..Default::default() };
            let up = |dur: f64| {
                Leg::new(&RefPoint::still(from), &RefPoint { p: from + u * (v * dur / 2.0), ..cruise }, 0.0, dur)
            };
            let down = |dur: f64| {
                Leg::new(&RefPoint { p: goal - u * (v * dur / 2.0), ..cruise }, &RefPoint::still(goal), 0.0, dur)
            };
            // each end leg the quickest that passes, from the bound the speed
            // change itself sets
            let t_lo = (v / self.limits.accel_max).max((v / self.limits.jerk_max).sqrt());
            if let (Some(a), Some(z)) = (Leg::quickest(t_lo, up, &ok), Leg::quickest(t_lo, down, &ok)) {
                let (d_up, d_down) = (v * a.duration / 2.0, v * z.duration / 2.0);
                if d_up + d_down <= len {
                    let a = a.starting(t0);
                    let cruise_t = (len - d_up - d_down) / v;
                    let mut legs = vec![a];
                    if cruise_t > 1e-9 {
                        let c0 = RefPoint { p: from + u * d_up, ..cruise };
                        let c1 = RefPoint { p: goal - u * d_down, ..cruise };
                        legs.push(Leg::new(&c0, &c1, a.end_time(), cruise_t));
                    }
                    legs.push(z.starting(a.end_time() + cruise_t));
                    return Some(Reference::Legs(legs));
                }
            }
            v *= 0.9;
        }
        None
    }

    /// A lower bound on the duration of any leg of length `len`: the time
    /// at the speed, acceleration or jerk limit alone.
    fn t_min(&self, len: f64, speed: f64) -> f64 {
        (len / speed).max((len / self.limits.accel_max).sqrt()).max((len / self.limits.jerk_max).cbrt())
    }

    /// Whether a reference sample is within the path limits (speed capped
    /// at `speed`; tilt and thrust 0.5 % inside theirs, as paths are
    /// sampled) and the limits by axis.
    /// With `along`, also: never moving backward along it (a leg between
    /// moving ends that is too short for its speeds would swing back).
    fn leg_ok(&self, speed: f64, along: Option<Vector2<f64>>) -> impl Fn(&RefPoint) -> bool {
        let (lim, ax) = (self.limits, self.axes);
        let along = along.filter(|d| d.norm() > 1e-3).map(|d| d.normalize());
        let tight = lim.tightened();
        let tan_tilt = tight.tilt_max.tan();
        move |r: &RefPoint| {
            r.v.norm() <= speed * (1.0 + 1e-9)
                && r.a.norm() <= lim.accel_max
                && r.j.norm() <= lim.jerk_max
                && r.v.x.abs() <= ax.xy_vel
                && r.v.y <= ax.z_vel_up
                && -r.v.y <= ax.z_vel_dn
                && r.a.x.abs() <= ax.acc_hor
                && r.a.y <= ax.acc_up
                && -r.a.y <= ax.acc_down
                && tight.accel_ok_within(r.a, tan_tilt)
                && along.is_none_or(|u| r.v.dot(&u) >= -1e-6)
        }
    }

    /// The leg through the current goal has ended (the reference is at the
    /// waypoint, moving on): the moment a mission passes it.
    pub fn passed(&self) -> bool {
        matches!(self.mode, RefMode::Pass { ended_at: Some(_), .. })
    }

    /// The reference has come to rest at its goal (no braking or path pending).
    pub fn settled(&self) -> bool {
        self.then.is_none()
            && matches!(self.mode, RefMode::Path { .. })
            && self.last.v == Vector2::zeros()
            && self.last.a == Vector2::zeros()
    }

    pub fn goal(&self) -> Option<Vector2<f64>> {
        if let Some((g, _)) = self.then {
            return Some(g);
        }
        match &self.mode {
            RefMode::Path { goal, .. } | RefMode::Pass { goal, .. } => Some(*goal),
            _ => None,
        }
    }
}

fn clamp_norm(v: Vector2<f64>, max: f64) -> Vector2<f64> {
    let n = v.norm();
    if n > max {
        v * (max / n)
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    /// A circle streamed at 20 Hz as (p, v, a) points: between points the
    /// reference follows the circle to the jerk the stream implies, so the
    /// thrust direction gets its rate as feed-forward.
    #[test]
    fn a_streamed_circle_gets_its_jerk_and_stays_on_the_circle_between_points() {
        let (r, w) = (10.0, 0.5);
        let circle = |t: f64| {
            let (s, c) = (w * t).sin_cos();
            (
                Vector2::new(r * s, -r * c),
                Vector2::new(r * w * c, r * w * s),
                Vector2::new(-r * w * w * s, r * w * w * c),
                Vector2::new(-r * w * w * w * c, -r * w * w * w * s),
            )
        };
        let mut g = Guidance::hold(circle(0.0).0, PathLimits::from_config(&Config::default()));
        let mut worst = 0.0f64;
        for k in 0..200 {
            let t = k as f64 * 0.05;
            let (p, v, a, _) = circle(t);
            g.set(Target::Trajectory { p, v, a }, t);
            for i in 0..5 {
                let tt = t + i as f64 * 0.01;
                let rp = g.at(tt);
                if k > 60 {
                    let (p, _, _, j) = circle(tt);
                    worst = worst.max((rp.p - p).norm());
                    // the jerk is the circle's, to the difference quotient's error
                    assert!((rp.j - j).norm() < 0.05 * j.norm(), "t={tt}: {} vs {j}", rp.j);
                }
            }
        }
        assert!(worst < 1e-4, "{worst} m off the circle between points");
    }

    #[test]
    fn the_jerk_estimate_is_bounded_and_needs_two_close_points() {
        let lim = PathLimits::from_config(&Config::default());
        let mut g = Guidance::hold(Vector2::zeros(), lim);
        g.set(Target::Trajectory { p: Vector2::zeros(), v: Vector2::zeros(), a: Vector2::zeros() }, 1.0);
        // an acceleration step between two points 10 ms apart: bounded
        g.set(Target::Trajectory { p: Vector2::zeros(), v: Vector2::zeros(), a: Vector2::new(5.0, 0.0) }, 1.01);
        assert!((g.at(1.01).j.norm() - lim.jerk_max).abs() < 1e-9);
        // a point long after the last: no estimate
        g.set(Target::Trajectory { p: Vector2::zeros(), v: Vector2::zeros(), a: Vector2::new(1.0, 0.0) }, 5.0);
        assert_eq!(g.at(5.0).j, Vector2::zeros());
    }

    fn guidance() -> Guidance {
        let cfg = Config::default();
        Guidance::hold(Vector2::new(0.0, 20.0), PathLimits::from_config(&cfg)).with_axes(AxisLimits::of(&cfg.vehicle))
    }

    /// Samples 1 ms apart are continuous up to the jerk: no step of p, v, a
    /// or j larger than its derivative's largest value allows (×1.1).
    fn assert_continuous(rs: &[RefPoint]) {
        let dt = 1e-3;
        let max = |f: &dyn Fn(&RefPoint) -> f64| rs.iter().map(f).fold(0.0, f64::max);
        let bounds = [max(&|r| r.v.norm()), max(&|r| r.a.norm()), max(&|r| r.j.norm()), max(&|r| r.s.norm())];
        for w in rs.windows(2) {
            let (q, r) = (&w[0], &w[1]);
            let steps = [(r.p - q.p).norm(), (r.v - q.v).norm(), (r.a - q.a).norm(), (r.j - q.j).norm()];
            for (i, (d, b)) in steps.iter().zip(bounds).enumerate() {
                assert!(*d <= 1.1 * b * dt + 1e-9, "derivative {i} steps by {d} (bound {b}) at {q:?} → {r:?}");
            }
        }
    }

    fn sampled(g: &mut Guidance, t_end: f64) -> Vec<RefPoint> {
        (0..=(t_end * 1000.0) as usize).map(|k| g.at(k as f64 * 1e-3)).collect()
    }

    /// A long position step speeds up, cruises at the axis limit and slows
    /// down, its snap starting and ending at zero (no kick of torque).
    #[test]
    fn a_long_step_cruises_at_the_limit_and_starts_without_a_kick() {
        let mut g = guidance();
        g.at(0.0);
        g.set(Target::Position(Vector2::new(0.0, 40.0)), 0.0);
        let r0 = g.at(0.0);
        assert!(r0.s.norm() < 1e-9 && r0.j.norm() < 1e-9, "starts at rest to the snap: {r0:?}");
        let rs = sampled(&mut g, 15.0);
        assert_continuous(&rs);
        let up = g.axes.z_vel_up;
        let at_top = rs.iter().filter(|r| (r.v.y - up).abs() < 1e-6).count();
        assert!(at_top > 3000, "cruises at MPC_Z_VEL_MAX_UP {up} for {at_top} ms");
        assert!(rs.iter().all(|r| r.v.y <= up + 1e-9 && r.a.y <= g.axes.acc_up && -r.a.y <= g.axes.acc_down));
        assert!(g.settled() && (rs.last().unwrap().p.y - 40.0).abs() < 1e-9, "at rest at 40 m by 15 s");
    }

    /// Waypoints around a circle flown through: each leg starts where the
    /// last ends, continuous up to the jerk, never stopping, on the circle.
    #[test]
    fn legs_through_points_of_a_circle_join_smoothly_and_stay_on_it() {
        let mut g = guidance();
        let (c, radius) = (Vector2::new(0.0, 30.0), 10.0);
        let point = |k: usize| {
            let a = -std::f64::consts::FRAC_PI_2 + k as f64 * std::f64::consts::PI / 12.0;
            c + Vector2::new(a.cos(), a.sin()) * radius
        };
        g.hold_at(point(0));
        g.at(0.0);
        g.fly_leg(point(1), Some(point(2)), 0.0, 20.0);
        let (mut k, mut worst, mut slowest) = (1, 0.0f64, f64::INFINITY);
        let mut rs = vec![g.at(0.0)];
        for step in 1..60_000 {
            let t = step as f64 * 1e-3;
            let r = g.at(t);
            if g.passed() {
                k += 1;
                if k == 24 {
                    break;
                }
                g.fly_leg(point(k), Some(point(k + 1)), t, 20.0);
            }
            // the next leg takes over from the ended one's end, at its end time
            let next = g.at(t);
            let d = [(r.p - next.p).norm(), (r.v - next.v).norm(), (r.a - next.a).norm(), (r.j - next.j).norm()];
            // (within the sub-millisecond it ran past the end: the new leg's
            // own fifth derivative shows in the jerk there)
            let tol = [1e-9, 1e-8, 1e-5, 2e-3];
            assert!(d.iter().zip(tol).all(|(x, e)| *x < e), "the join at {t} s moves the reference: {d:?}");
            if k > 2 {
                // past the first leg, which starts from rest
                worst = worst.max(((next.p - c).norm() - radius).abs());
                slowest = slowest.min(next.v.norm());
            }
            rs.push(next);
        }
        assert_eq!(k, 24, "all passed");
        assert_continuous(&rs);
        assert!(slowest > 1.0, "never stops: {slowest}");
        assert!(worst < 5e-3, "on the circle: {worst} m off");
        println!(
            "circle of 24 points: the legs' reference is at most {:.2} mm off it, slowest {slowest:.2} m/s",
            worst * 1e3
        );
    }

    #[test]
    fn an_acceleration_target_integrates_to_the_axis_speed_limits() {
        let mut g = guidance();
        g.at(0.0);
        g.set(Target::Acceleration(Vector2::new(3.0, -1.0)), 0.0);
        let r = g.at(1.0);
        assert!((r.v - Vector2::new(3.0, -1.0)).norm() < 1e-9 && (r.p - Vector2::new(1.5, 19.5)).norm() < 1e-9);
        let r = g.at(10.0);
        let (xy, dn) = (g.axes.xy_vel, g.axes.z_vel_dn);
        assert_eq!((r.v.x, r.v.y), (xy, -dn), "held at MPC_XY_VEL_MAX and MPC_Z_VEL_MAX_DN");
        assert_eq!(r.a, Vector2::zeros());
        // continuous where the limit is met: 4 s at 3 m/s² reaches 12 m/s
        let (before, after) = (g.at(4.0 - 1e-6), g.at(4.0 + 1e-6));
        assert!((before.p - after.p).norm() < 1e-4 && (before.v - after.v).norm() < 1e-4);
        // beyond the path acceleration or axis limits, it is clamped
        g.set(Target::Acceleration(Vector2::new(50.0, 0.0)), 10.0);
        assert!(g.at(10.1).a.x <= g.axes.acc_hor);
    }
}
