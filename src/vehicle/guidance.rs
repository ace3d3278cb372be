//! Targets → smooth, feasible references (pure, in plant time), kept
//! inside the geofence: a goal outside is moved to the nearest point inside
//! ([`Guidance::set_fence`]), and a velocity or trajectory reference stops
//! there.

use crate::control::barrier::SafeBox;
use crate::reference::{Brake, PathLimits, RefPoint, Reference};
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
    Velocity {
        p0: Vector2<f64>,
        v: Vector2<f64>,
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

    /// `goal` moved inside the fence (and `cut` set when it moved).
    fn keep_in(&mut self, goal: Vector2<f64>) -> Vector2<f64> {
        let Some((b, inset)) = self.fence else {
            self.cut = None;
            return goal;
        };
        let g = b.project(goal, inset);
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
        if let (Some((goal, speed)), RefMode::Path { reference, .. }) = (self.then, &self.mode) {
            if t >= reference.end_time() {
                self.then = None;
                self.last = reference.at(t);
                self.path_now(goal, t, speed);
            }
        }
        let r = match &self.mode {
            RefMode::Path { reference, .. } => reference.at(t),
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
        let r = if matches!(self.mode, RefMode::Path { .. }) { r } else { self.stop_at_fence(r) };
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
            self.mode = RefMode::Path { reference: Reference::path(self.last.p, &[goal], t, &lim), goal };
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

    /// Hold still at `p` from now on (the reference jumps there: only for
    /// a vehicle at rest, e.g. on arming).
    pub fn hold_at(&mut self, p: Vector2<f64>) {
        self.mode = RefMode::Path { reference: Reference::Hold(p), goal: p };
        self.last = RefPoint::still(p);
        self.then = None;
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
            RefMode::Path { goal, .. } => Some(*goal),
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
}
