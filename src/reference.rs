//! Reference generator: smooth `p, v, a, j, s` (position and its first four
//! derivatives) for the cascade. Pure functions of time.
//!
//! * [`Reference::Hold`]: a still point.
//! * [`Reference::Step`]: the paper's experiment, a target that jumps to its
//!   value at t = 0 (derivatives zero).
//! * [`Reference::Path`]: rest-to-rest minimum-jerk segments through
//!   waypoints, each timed so that speed, acceleration, tilt and thrust stay
//!   within limits (see [`PathLimits`]).
//! * [`Reference::Circle`]: a circle of given centre, radius and speed, with a
//!   smooth speed ramp from rest.
//! * [`Reference::Legs`]: a straight rest-to-rest path as legs that
//!   speed up, cruise at the limit and slow down.
//! * [`Reference::Leg`]: a degree-9 polynomial from any state
//!   (p, v, a, j, s) to any state, the piece of a mission flown through its
//!   waypoints without stopping ([`Leg::fastest`]).

use crate::config::{Config, ReferenceConfig};
use nalgebra::Vector2;
use planar_sim::PlanarParams;

/// One sample of the reference.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefPoint {
    pub p: Vector2<f64>,
    pub v: Vector2<f64>,
    pub a: Vector2<f64>,
    /// jerk (m/s³)
    pub j: Vector2<f64>,
    /// snap (m/s⁴)
    pub s: Vector2<f64>,
}

impl RefPoint {
    pub fn still(p: Vector2<f64>) -> Self {
        Self { p, ..Default::default() }
    }
    pub fn is_finite(&self) -> bool {
        [self.p, self.v, self.a, self.j, self.s].iter().all(|w| w.iter().all(|x| x.is_finite()))
    }

    /// The point `h` seconds on, from this one's derivatives (Taylor to
    /// the snap, which is held): exact for the polynomial pieces up to
    /// degree 4, O(h⁵) otherwise.
    pub fn ahead(&self, h: f64) -> Self {
        let (h2, h3, h4) = (h * h / 2.0, h * h * h / 6.0, h * h * h * h / 24.0);
        Self {
            p: self.p + self.v * h + self.a * h2 + self.j * h3 + self.s * h4,
            v: self.v + self.a * h + self.j * h2 + self.s * h3,
            a: self.a + self.j * h + self.s * h2,
            j: self.j + self.s * h,
            s: self.s,
        }
    }
}

/// Limits a generated path must respect.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathLimits {
    pub speed_max: f64,
    pub accel_max: f64,
    pub jerk_max: f64,
    /// Largest tilt of the thrust vector m a + [0, m g] (rad).
    pub tilt_max: f64,
    /// Largest thrust m |a + [0, g]| (N).
    pub thrust_max: f64,
    /// Smallest vertical thrust component (N).
    pub thrust_y_min: f64,
    pub mass: f64,
    pub gravity: f64,
}

impl PathLimits {
    pub fn from_config(cfg: &Config) -> Self {
        let m: &ReferenceConfig = &cfg.reference;
        let p: &PlanarParams = &cfg.model;
        Self {
            speed_max: m.speed_max,
            accel_max: m.accel_max,
            jerk_max: m.jerk_max,
            tilt_max: cfg.controller.tilt_max * m.limit_margin,
            thrust_max: p.thrust_max * m.limit_margin,
            thrust_y_min: cfg.controller.thrust_y_min / m.limit_margin,
            mass: p.mass,
            gravity: p.gravity,
        }
    }

    /// The tilt and thrust limits 0.5 % tighter: what a sampled path is
    /// checked against, so the peaks between samples stay within the true ones.
    pub fn tightened(&self) -> PathLimits {
        PathLimits {
            tilt_max: self.tilt_max * 0.995,
            thrust_max: self.thrust_max * 0.995,
            thrust_y_min: self.thrust_y_min * 1.005,
            ..*self
        }
    }

    /// Whether the acceleration `a` is flyable within the tilt and thrust limits.
    pub fn accel_ok(&self, a: Vector2<f64>) -> bool {
        self.accel_ok_within(a, self.tilt_max.tan())
    }

    /// [`Self::accel_ok`] with `tan(tilt_max)` given: a check run on every
    /// sample of every candidate leg takes it once.
    pub fn accel_ok_within(&self, a: Vector2<f64>, tan_tilt_max: f64) -> bool {
        let t = Vector2::new(a.x, a.y + self.gravity) * self.mass;
        t.y >= self.thrust_y_min && t.x.abs() <= t.y * tan_tilt_max && t.norm() <= self.thrust_max
    }
}

/// Quintic smoothstep σ(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its derivatives 0..=4.
fn smoothstep(tau: f64) -> [f64; 5] {
    let t = tau.clamp(0.0, 1.0);
    if tau <= 0.0 {
        return [0.0, 0.0, 0.0, 0.0, 0.0];
    }
    if tau >= 1.0 {
        return [1.0, 0.0, 0.0, 0.0, 0.0];
    }
    let t2 = t * t;
    let t3 = t2 * t;
    [
        t3 * (10.0 - 15.0 * t + 6.0 * t2),
        30.0 * t2 * (1.0 - t) * (1.0 - t),
        60.0 * t - 180.0 * t2 + 120.0 * t3,
        60.0 - 360.0 * t + 360.0 * t2,
        -360.0 + 720.0 * t,
    ]
}

/// A rest-to-rest minimum-jerk segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub from: Vector2<f64>,
    pub to: Vector2<f64>,
    pub start: f64,
    pub duration: f64,
}

impl Segment {
    fn at(&self, t: f64) -> RefPoint {
        let d = self.to - self.from;
        let tau = (t - self.start) / self.duration;
        let s = smoothstep(tau);
        let dur = self.duration;
        RefPoint {
            p: self.from + d * s[0],
            v: d * (s[1] / dur),
            a: d * (s[2] / (dur * dur)),
            j: d * (s[3] / (dur * dur * dur)),
            s: d * (s[4] / (dur * dur * dur * dur)),
        }
    }

    /// The shortest duration meeting `lim` (sampled check of tilt and thrust,
    /// closed form for speed and acceleration).
    pub fn fastest(from: Vector2<f64>, to: Vector2<f64>, lim: &PathLimits) -> f64 {
        let dist = (to - from).norm();
        if dist < 1e-9 {
            return 0.0;
        }
        // Peak |σ'| = 1.875, peak |σ''| = 10/√3.
        // and peak jerk 60 D / T^3.
        let mut t = (1.875 * dist / lim.speed_max)
            .max((10.0 / 3f64.sqrt() * dist / lim.accel_max).sqrt())
            .max((60.0 * dist / lim.jerk_max).cbrt());
        // Sampled at 1000 points against limits 0.5% tighter, so the peaks
        // between samples stay within the true limits.
        let tight = lim.tightened();
        let tan_tilt = tight.tilt_max.tan();
        let feasible = |dur: f64| {
            let seg = Segment { from, to, start: 0.0, duration: dur };
            (0..=1000).all(|k| tight.accel_ok_within(seg.at(dur * k as f64 / 1000.0).a, tan_tilt))
        };
        if feasible(t) {
            return t;
        }
        let mut hi = t * 2.0;
        let mut n = 0;
        while !feasible(hi) {
            hi *= 2.0;
            n += 1;
            if n > 40 {
                return hi; // unreachable for sane limits; validated configs never get here
            }
        }
        for _ in 0..40 {
            let mid = 0.5 * (t + hi);
            if feasible(mid) {
                hi = mid;
            } else {
                t = mid;
            }
        }
        hi
    }
}

/// A circle in the vertical plane, flown counter-clockwise (x toward y) for
/// positive speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    pub center: Vector2<f64>,
    pub radius: f64,
    /// Tangential speed (m/s), signed.
    pub speed: f64,
    /// Phase at t = 0 (rad).
    pub phase0: f64,
    /// Duration of the smooth speed ramp from rest (s); 0 starts at full speed.
    pub ramp: f64,
    pub start: f64,
}

impl Circle {
    /// Phase φ and its derivatives 1..=4.
    fn phase(&self, t: f64) -> [f64; 5] {
        let w = self.speed / self.radius;
        let t = (t - self.start).max(0.0);
        if self.ramp <= 0.0 {
            return [self.phase0 + w * t, w, 0.0, 0.0, 0.0];
        }
        let tr = self.ramp;
        if t >= tr {
            return [self.phase0 + w * (t - 0.5 * tr), w, 0.0, 0.0, 0.0];
        }
        let tau = t / tr;
        let s = smoothstep(tau);
        // ∫σ = 2.5τ⁴ − 3τ⁵ + τ⁶
        let integral = tau.powi(4) * (2.5 - 3.0 * tau + tau * tau);
        [self.phase0 + w * tr * integral, w * s[0], w * s[1] / tr, w * s[2] / (tr * tr), w * s[3] / (tr * tr * tr)]
    }

    /// Completed laps at time t.
    pub fn laps(&self, t: f64) -> f64 {
        (self.phase(t)[0] - self.phase0).abs() / std::f64::consts::TAU
    }

    /// Time at which `laps` laps are complete.
    pub fn time_of_laps(&self, laps: f64) -> f64 {
        let w = (self.speed / self.radius).abs();
        self.start + 0.5 * self.ramp + laps * std::f64::consts::TAU / w
    }

    fn at(&self, t: f64) -> RefPoint {
        let [phi, p1, p2, p3, p4] = self.phase(t);
        let (s, c) = phi.sin_cos();
        let u = Vector2::new(c, s);
        let up = Vector2::new(-s, c);
        let r = self.radius;
        RefPoint {
            p: self.center + u * r,
            v: up * (r * p1),
            a: (up * p2 - u * (p1 * p1)) * r,
            j: (up * (p3 - p1 * p1 * p1) - u * (3.0 * p1 * p2)) * r,
            s: (up * (p4 - 6.0 * p1 * p1 * p2) - u * (4.0 * p1 * p3 + 3.0 * p2 * p2) + u * p1.powi(4)) * r,
        }
    }
}

/// Smooth braking from velocity `v0` at `p0` to rest:
/// `v(t) = v0 (1 − σ(τ))`, τ = (t − start)/duration, σ the quintic smoothstep,
/// so acceleration, jerk and snap start and end at zero... except the
/// acceleration, which starts at zero whatever the vehicle was doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Brake {
    pub p0: Vector2<f64>,
    pub v0: Vector2<f64>,
    pub start: f64,
    pub duration: f64,
}

impl Brake {
    /// Brake from (p0, v0) at `start` within the deceleration limit `accel`.
    pub fn new(p0: Vector2<f64>, v0: Vector2<f64>, start: f64, accel: f64) -> Self {
        // peak |σ'| = 1.875
        let duration = (1.875 * v0.norm() / accel).max(1e-3);
        Self { p0, v0, start, duration }
    }

    pub fn end_point(&self) -> Vector2<f64> {
        self.p0 + self.v0 * (self.duration * 0.5)
    }

    fn at(&self, t: f64) -> RefPoint {
        let tau = ((t - self.start) / self.duration).clamp(0.0, 1.0);
        if t <= self.start {
            return RefPoint { p: self.p0, v: self.v0, ..Default::default() };
        }
        if tau >= 1.0 {
            return RefPoint::still(self.end_point());
        }
        let s = smoothstep(tau);
        let integral = tau.powi(4) * (2.5 - 3.0 * tau + tau * tau);
        let d = self.duration;
        RefPoint {
            p: self.p0 + self.v0 * (d * (tau - integral)),
            v: self.v0 * (1.0 - s[0]),
            a: -self.v0 * (s[1] / d),
            j: -self.v0 * (s[2] / (d * d)),
            s: -self.v0 * (s[3] / (d * d * d)),
        }
    }
}

/// A degree-9 polynomial leg from one state (p, v, a, j, s) to another over
/// `duration`: position and its first four derivatives are continuous
/// where legs meet, so the attitude the cascade derives from them (which
/// needs the snap for its torque feed-forward) has no kink there. Past its
/// end the leg goes on with the end's jerk (one control step at most,
/// until the next leg starts at the end time; a leg ending at rest holds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    pub start: f64,
    pub duration: f64,
    /// p(τ) = Σ c[k] τᵏ, τ = t − start.
    c: [Vector2<f64>; 10],
    end: RefPoint,
}

/// The derivatives 0..=4 of Σ c[k] τᵏ at τ.
fn derivatives(c: &[Vector2<f64>], tau: f64) -> [Vector2<f64>; 5] {
    let mut pw = [1.0; 10];
    for k in 1..10 {
        pw[k] = pw[k - 1] * tau;
    }
    let mut d = [Vector2::zeros(); 5];
    for (k, &ck) in c.iter().enumerate() {
        let mut f = 1.0; // k (k−1) … (k−i+1)
        for (i, di) in d.iter_mut().enumerate() {
            if k < i {
                break;
            }
            *di += ck * (f * pw[k - i]);
            f *= (k - i) as f64;
        }
    }
    d
}

impl Leg {
    /// The leg from `from` at `start` to `to` in `duration` (> 0).
    pub fn new(from: &RefPoint, to: &RefPoint, start: f64, duration: f64) -> Self {
        let t = duration;
        let head = [from.p, from.v, from.a * 0.5, from.j / 6.0, from.s / 24.0];
        // What the start's quartic leaves of each end condition, scaled so
        // the unknowns are d_k = c_k Tᵏ (k = 5..9): M d = r with a constant
        // M, M[i][k] = k!/(k−i)!.
        let q = derivatives(&head, t);
        let want = [to.p, to.v, to.a, to.j, to.s];
        let mut r = [Vector2::zeros(); 5];
        let mut ti = 1.0;
        for i in 0..5 {
            r[i] = (want[i] - q[i]) * ti;
            ti *= t;
        }
        const MI: [[f64; 5]; 5] = [
            [126.0, -56.0, 10.5, -1.0, 1.0 / 24.0],
            [-420.0, 196.0, -38.5, 23.0 / 6.0, -1.0 / 6.0],
            [540.0, -260.0, 53.0, -5.5, 0.25],
            [-315.0, 155.0, -32.5, 3.5, -1.0 / 6.0],
            [70.0, -35.0, 7.5, -5.0 / 6.0, 1.0 / 24.0],
        ];
        let mut c = [Vector2::zeros(); 10];
        c[..5].copy_from_slice(&head);
        for (k, row) in MI.iter().enumerate() {
            let d = row.iter().zip(&r).fold(Vector2::zeros(), |acc, (m, ri)| acc + ri * *m);
            c[5 + k] = d / t.powi(5 + k as i32);
        }
        Leg { start, duration, c, end: *to }
    }

    fn poly(&self, tau: f64) -> RefPoint {
        let [p, v, a, j, s] = derivatives(&self.c, tau);
        RefPoint { p, v, a, j, s }
    }

    /// The same leg started at `start`.
    pub fn starting(self, start: f64) -> Self {
        Leg { start, ..self }
    }

    pub fn end_time(&self) -> f64 {
        self.start + self.duration
    }

    /// The state the leg ends in.
    pub fn end(&self) -> RefPoint {
        self.end
    }

    /// Whether the leg ends at rest.
    pub fn ends_at_rest(&self) -> bool {
        self.end.v.norm() < 1e-9 && self.end.a.norm() < 1e-9 && self.end.j.norm() < 1e-9 && self.end.s.norm() < 1e-9
    }

    pub fn at(&self, t: f64) -> RefPoint {
        let tau = t - self.start;
        if tau <= 0.0 {
            return self.poly(0.0);
        }
        if tau < self.duration {
            return self.poly(tau);
        }
        let e = &self.end;
        if self.ends_at_rest() {
            return RefPoint::still(e.p);
        }
        let h = tau - self.duration;
        let (h2, h3, h4) = (h * h, h * h * h, h * h * h * h);
        RefPoint {
            p: e.p + e.v * h + e.a * (0.5 * h2) + e.j * (h3 / 6.0) + e.s * (h4 / 24.0),
            v: e.v + e.a * h + e.j * (0.5 * h2) + e.s * (h3 / 6.0),
            a: e.a + e.j * h + e.s * (0.5 * h2),
            j: e.j + e.s * h,
            s: e.s,
        }
    }

    /// The quickest leg from `from` at `start` to `to` whose samples all pass
    /// `ok` ([`Leg::quickest`] with fixed ends).
    pub fn fastest(
        from: &RefPoint,
        to: &RefPoint,
        start: f64,
        t_min: f64,
        ok: impl Fn(&RefPoint) -> bool,
    ) -> Option<Leg> {
        Leg::quickest(t_min, |dur| Leg::new(from, to, 0.0, dur), ok).map(|l| l.starting(start))
    }

    /// The quickest of the legs `make(duration)` whose samples all pass
    /// `ok`, with durations tried from `t_min` up in 5 % steps to 60 × t_min
    /// (feasibility is not monotone in the duration: a long leg between
    /// moving ends swings out and back). `None` when none passes.
    pub fn quickest(t_min: f64, make: impl Fn(f64) -> Leg, ok: impl Fn(&RefPoint) -> bool) -> Option<Leg> {
        const SAMPLES: usize = 120;
        let t_min = t_min.max(0.02);
        let mut dur = t_min;
        while dur <= 60.0 * t_min {
            let leg = make(dur);
            let at = |k: usize| ok(&leg.poly(leg.duration * k as f64 / SAMPLES as f64));
            // the same samples, every 8th first: a leg too quick for its
            // limits usually fails at a peak the coarse pass already hits
            if (0..=SAMPLES).step_by(8).all(at) && (0..=SAMPLES).filter(|k| k % 8 != 0).all(at) {
                return Some(leg);
            }
            dur *= 1.05;
        }
        None
    }
}

/// A reference trajectory.
#[derive(Debug, Clone, PartialEq)]
pub enum Reference {
    Hold(Vector2<f64>),
    Step(Vector2<f64>),
    Path(Vec<Segment>),
    Circle(Circle),
    Brake(Brake),
    Leg(Leg),
    /// Legs one after the other, each starting where the last ends.
    Legs(Vec<Leg>),
}

impl Reference {
    /// Minimum-jerk path from `start` through `waypoints`, beginning at `t0`,
    /// each segment as fast as `lim` allows.
    pub fn path(start: Vector2<f64>, waypoints: &[Vector2<f64>], t0: f64, lim: &PathLimits) -> Self {
        let mut segs = Vec::with_capacity(waypoints.len());
        let mut from = start;
        let mut t = t0;
        for &to in waypoints {
            let d = Segment::fastest(from, to, lim);
            if d > 0.0 {
                segs.push(Segment { from, to, start: t, duration: d });
            }
            t += d;
            from = to;
        }
        if segs.is_empty() {
            return Reference::Hold(from);
        }
        Reference::Path(segs)
    }

    pub fn at(&self, t: f64) -> RefPoint {
        match self {
            Reference::Hold(p) | Reference::Step(p) => RefPoint::still(*p),
            Reference::Circle(c) => c.at(t),
            Reference::Brake(b) => b.at(t),
            Reference::Leg(l) => l.at(t),
            Reference::Legs(legs) => match legs.iter().find(|l| t < l.end_time()).or(legs.last()) {
                Some(l) => l.at(t),
                None => RefPoint::default(),
            },
            Reference::Path(segs) => {
                // Segments are few; a linear scan from the end is fine and allocation-free.
                let first = &segs[0];
                if t <= first.start {
                    return RefPoint::still(first.from);
                }
                for seg in segs.iter().rev() {
                    if t >= seg.start {
                        if t >= seg.start + seg.duration {
                            return RefPoint::still(seg.to);
                        }
                        return seg.at(t);
                    }
                }
                RefPoint::still(first.from)
            }
        }
    }

    /// Time after which the reference is still (∞ for a circle).
    pub fn end_time(&self) -> f64 {
        match self {
            Reference::Hold(_) | Reference::Step(_) => 0.0,
            Reference::Circle(_) => f64::INFINITY,
            Reference::Brake(b) => b.start + b.duration,
            Reference::Leg(l) => l.end_time(),
            Reference::Legs(legs) => legs.last().map(|l| l.end_time()).unwrap_or(0.0),
            Reference::Path(segs) => segs.last().map(|s| s.start + s.duration).unwrap_or(0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central difference of `f` at t.
    fn diff(f: &dyn Fn(f64) -> Vector2<f64>, t: f64) -> Vector2<f64> {
        let h = 1e-5;
        (f(t + h) - f(t - h)) / (2.0 * h)
    }

    fn check_derivatives(r: &Reference, times: &[f64]) {
        for &t in times {
            let q = r.at(t);
            let checks = [
                (diff(&|t| r.at(t).p, t), q.v, "v"),
                (diff(&|t| r.at(t).v, t), q.a, "a"),
                (diff(&|t| r.at(t).a, t), q.j, "j"),
                (diff(&|t| r.at(t).j, t), q.s, "s"),
            ];
            for (num, ana, name) in checks {
                assert!((num - ana).norm() < 1e-4 * (1.0 + ana.norm()), "{name} at t={t}: {num} vs {ana}");
            }
        }
    }

    #[test]
    fn circle_derivatives_are_consistent() {
        let c =
            Circle { center: Vector2::new(0.0, 10.0), radius: 10.0, speed: 5.0, phase0: -1.0, ramp: 3.0, start: 0.5 };
        check_derivatives(&Reference::Circle(c), &[0.7, 1.3, 2.2, 3.0, 3.4, 4.0, 10.0]);
        let r = Reference::Circle(c);
        assert!(((r.at(30.0).p - c.center).norm() - 10.0).abs() < 1e-12);
        assert!((r.at(30.0).v.norm() - 5.0).abs() < 1e-12);
        assert!((c.laps(c.time_of_laps(2.0)) - 2.0).abs() < 1e-9);
    }

    #[test]
    fn path_derivatives_and_limits() {
        let cfg = Config::default();
        let lim = PathLimits::from_config(&cfg);
        let r = Reference::path(Vector2::zeros(), &[Vector2::new(50.0, 50.0), Vector2::new(50.0, 20.0)], 0.0, &lim);
        let end = r.end_time();
        assert!(end > 5.0 && end < 20.0, "{end}");
        check_derivatives(&r, &[0.3, 1.0, 2.5, 4.0, end - 1.0]);
        assert_eq!(r.at(end + 1.0).p, Vector2::new(50.0, 20.0));
        assert_eq!(r.at(-1.0).p, Vector2::zeros());
        for k in 0..=2000 {
            let q = r.at(end * k as f64 / 2000.0);
            assert!(lim.accel_ok(q.a), "{q:?}");
            assert!(q.v.norm() <= lim.speed_max + 1e-9);
        }
    }

    #[test]
    fn brake_derivatives_and_stop() {
        let b = Brake::new(Vector2::new(1.0, 2.0), Vector2::new(5.0, -1.0), 2.0, 3.0);
        let r = Reference::Brake(b);
        check_derivatives(&r, &[2.1, 2.5, 3.0, 4.0]);
        let end = r.end_time();
        assert_eq!(r.at(end + 1.0).p, b.end_point());
        assert!((r.at(end - 1e-9).v).norm() < 1e-6);
        let peak = (0..1000).map(|k| r.at(2.0 + (end - 2.0) * k as f64 / 1000.0).a.norm()).fold(0.0, f64::max);
        assert!(peak <= 3.0 + 1e-6, "{peak}");
    }

    #[test]
    fn p2p_duration_respects_tilt() {
        // The 60 deg tilt limit at 90% margin needs more than 7 s for (0,0) -> (50,50)...
        let mut cfg = Config::default();
        cfg.reference.jerk_max = 1e3;
        let d = Segment::fastest(Vector2::zeros(), Vector2::new(50.0, 50.0), &PathLimits::from_config(&cfg));
        assert!(d > 7.0 && d < 7.5, "{d}");
        // ...and the default jerk limit (10 m/s^3) a little more: (60 D / j)^(1/3).
        let d =
            Segment::fastest(Vector2::zeros(), Vector2::new(50.0, 50.0), &PathLimits::from_config(&Config::default()));
        assert!((d - (60.0 * 50f64.hypot(50.0) / 10.0).cbrt()).abs() < 1e-9, "{d}");
        let seg = Segment { from: Vector2::zeros(), to: Vector2::new(50.0, 50.0), start: 0.0, duration: d };
        for k in 0..=1000 {
            assert!(seg.at(d * k as f64 / 1000.0).j.norm() <= 10.0 + 1e-9);
        }
    }

    #[test]
    fn a_leg_meets_both_end_states_and_its_derivatives_are_consistent() {
        let v2 = Vector2::new;
        let from = RefPoint { p: v2(1.0, 2.0), v: v2(0.5, -0.3), a: v2(0.2, 0.1), j: v2(-0.1, 0.05), s: v2(0.03, 0.0) };
        let to = RefPoint { p: v2(4.0, 3.0), v: v2(1.0, 0.4), a: v2(-0.3, 0.2), j: v2(0.02, -0.04), s: v2(0.0, -0.02) };
        let leg = Leg::new(&from, &to, 2.0, 3.0);
        let r = Reference::Leg(leg);
        for (got, want) in [(r.at(2.0), from), (r.at(5.0 - 1e-12), to)] {
            for (g, w) in [(got.p, want.p), (got.v, want.v), (got.a, want.a), (got.j, want.j), (got.s, want.s)] {
                assert!((g - w).norm() < 1e-9, "{g} vs {w}");
            }
        }
        check_derivatives(&r, &[2.3, 3.1, 4.4, 4.9]);
        // past its end it goes on with its end's jerk, continuously
        let (e, after) = (leg.end(), r.at(5.01));
        assert!((after.p - (e.p + e.v * 0.01)).norm() < 1e-3 && (after.v - e.v).norm() < 1e-2);
        // a leg ending at rest holds there
        let rest = Leg::new(&from, &RefPoint::still(to.p), 0.0, 3.0);
        assert!(rest.ends_at_rest());
        assert_eq!(Reference::Leg(rest).at(7.0), RefPoint::still(to.p));
    }

    #[test]
    fn the_fastest_leg_is_the_shortest_duration_that_passes() {
        let from = RefPoint::still(Vector2::zeros());
        let to = RefPoint { p: Vector2::new(10.0, 0.0), v: Vector2::new(2.0, 0.0), ..Default::default() };
        let ok = |r: &RefPoint| r.v.norm() <= 3.0 && r.a.norm() <= 2.0;
        let leg = Leg::fastest(&from, &to, 0.0, 1.0, ok).unwrap();
        let samples = |l: &Leg| (0..=500).map(|k| l.at(l.duration * k as f64 / 500.0)).collect::<Vec<_>>();
        assert!(samples(&leg).iter().all(|r| r.v.norm() <= 3.0 + 1e-2 && r.a.norm() <= 2.0 + 1e-2));
        let quicker = Leg::new(&from, &to, 0.0, leg.duration / 1.05);
        assert!(!samples(&quicker).iter().all(ok), "a 5 % shorter leg passes too");
        assert!(Leg::fastest(&from, &to, 0.0, 1.0, |r: &RefPoint| r.v.norm() <= 0.1).is_none());
    }
}
