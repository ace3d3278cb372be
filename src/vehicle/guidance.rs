//! Targets → smooth, feasible references (pure, in plant time).

use crate::reference::{PathLimits, RefPoint, Reference};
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

/// The reference the controller follows.
#[derive(Debug, Clone)]
pub struct Guidance {
    mode: RefMode,
    pub limits: PathLimits,
    last: RefPoint,
}

#[derive(Debug, Clone)]
enum RefMode {
    Path { reference: Reference, goal: Vector2<f64> },
    Velocity { p0: Vector2<f64>, v: Vector2<f64>, t0: f64 },
    Trajectory { p: Vector2<f64>, v: Vector2<f64>, a: Vector2<f64>, t0: f64 },
}

/// How far a trajectory point is extrapolated before it is held (s).
const MAX_EXTRAPOLATION: f64 = 0.5;

impl Guidance {
    pub fn hold(p: Vector2<f64>, limits: PathLimits) -> Self {
        Self { mode: RefMode::Path { reference: Reference::Hold(p), goal: p }, limits, last: RefPoint::still(p) }
    }

    /// The reference at plant time `t`.
    pub fn at(&mut self, t: f64) -> RefPoint {
        let r = match &self.mode {
            RefMode::Path { reference, .. } => reference.at(t),
            RefMode::Velocity { p0, v, t0 } => RefPoint { p: p0 + v * (t - t0).max(0.0), v: *v, ..Default::default() },
            RefMode::Trajectory { p, v, a, t0 } => {
                let tau = (t - t0).clamp(0.0, MAX_EXTRAPOLATION);
                RefPoint { p: p + v * tau + a * (0.5 * tau * tau), v: v + a * tau, a: *a, ..Default::default() }
            }
        };
        self.last = r;
        r
    }

    /// The last reference handed out.
    pub fn last(&self) -> RefPoint {
        self.last
    }

    /// Follow a new target from plant time `t`. A position equal to the
    /// current goal (a stream repeating itself) changes nothing.
    pub fn set(&mut self, target: Target, t: f64) {
        let here = self.last.p;
        match target {
            Target::Position(goal) => {
                if let RefMode::Path { goal: g, .. } = &self.mode {
                    if (g - goal).norm() < 1e-3 {
                        return;
                    }
                }
                self.mode = RefMode::Path { reference: Reference::path(here, &[goal], t, &self.limits), goal };
            }
            Target::Velocity(v) => {
                let v = clamp_norm(v, self.limits.speed_max);
                self.mode = RefMode::Velocity { p0: here, v, t0: t };
            }
            Target::Trajectory { p, v, a } => self.mode = RefMode::Trajectory { p, v, a, t0: t },
        }
    }

    /// Go to `goal` with a different speed limit (takeoff, landing).
    pub fn go_to_with_speed(&mut self, goal: Vector2<f64>, t: f64, speed_max: f64) {
        let lim = PathLimits { speed_max: speed_max.min(self.limits.speed_max), ..self.limits };
        self.mode = RefMode::Path { reference: Reference::path(self.last.p, &[goal], t, &lim), goal };
    }

    /// Hold still at `p` from now on.
    pub fn hold_at(&mut self, p: Vector2<f64>) {
        self.mode = RefMode::Path { reference: Reference::Hold(p), goal: p };
        self.last = RefPoint::still(p);
    }

    pub fn goal(&self) -> Option<Vector2<f64>> {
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
