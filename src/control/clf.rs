//! Control Lyapunov functions in the CBF-CLF-Helper style: each gives `V`,
//! `L_f V` and `L_g V` for its control-affine (sub)system, and the QP row
//! `L_f V + L_g V u + η V ≤ δ` is built from those.

use crate::reference::RefPoint;
use nalgebra::{SVector, Vector2};

/// `V`, `L_f V`, `L_g V` of one CLF at one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClfRow<const M: usize> {
    pub v: f64,
    pub lf_v: f64,
    pub lg_v: SVector<f64, M>,
}

impl<const M: usize> ClfRow<M> {
    /// The decrease condition as `a·u ≤ b` (plus slack where the QP has one):
    /// `L_g V u ≤ −L_f V − η V`.
    pub fn as_row(&self, eta: f64) -> (SVector<f64, M>, f64) {
        (self.lg_v, -self.lf_v - eta * self.v)
    }
}

/// The approach profile of a shaped CLF error, on a distance r ≥ 0: g(r) = r
/// while the surface speed κr needs at most `accel` of deceleration
/// (r ≤ r₁ = accel/κ²), then `φ/κ` with `φ = √(2·accel·(r − r₁/2))` (C¹ at
/// r₁), φ capped at `speed`. Returns (g, g′).
pub fn approach_profile(r: f64, kappa: f64, accel: f64, speed: f64) -> (f64, f64) {
    let r1 = accel / (kappa * kappa);
    if r.is_nan() || r <= r1 {
        return (r, 1.0);
    }
    let mut phi = (2.0 * accel * (r - 0.5 * r1)).sqrt();
    let mut dphi = accel / phi;
    if phi > speed {
        phi = speed;
        dphi = 0.0;
    }
    (phi / kappa, dphi / kappa)
}

/// Position-level CLF on the "fully actuated" virtual system
/// `ṗ = v, m v̇ = f + d̂` (d̂ the disturbance estimate):
///
/// `V̂ = ½‖√m e_v + √k₁ e_x‖²`, `e_x = p − p_ref`, `e_v = v − v_d`,
/// `v_d = v_ref − c e_x`.
///
/// Far from the reference the position error enters shaped: `e_x` is
/// replaced by `σ(e_x) = ê g(‖e_x‖)`. On the surface `z = 0` the vehicle
/// closes on the reference at speed `φ = κ g` (κ = c + √(k₁/m)); `g` is the
/// identity while that needs at most `approach_accel` of deceleration
/// (`‖e_x‖ ≤ r₁ = a/κ²`), then the square-root profile
/// `φ = √(2a(r − r₁/2))` of constant deceleration (C¹ at r₁), capped at
/// `approach_speed`. Within r₁ (all of normal tracking: 8 cm at the
/// defaults) this is the CLF above, unchanged; beyond it the force the QP
/// asks for stays within what the thrust and the attitude loop can give
/// (unshaped, a 7 m error asks for ±60° of tilt, alternating).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionClf {
    pub mass: f64,
    pub k1: f64,
    pub c: f64,
    /// Deceleration a of the approach profile (m/s²), > 0; `f64::INFINITY`: unshaped.
    pub approach_accel: f64,
    /// Cap on the approach speed (m/s), > 0; `f64::INFINITY`: none.
    pub approach_speed: f64,
}

impl PositionClf {
    fn kappa(&self) -> f64 {
        self.c + (self.k1 / self.mass).sqrt()
    }

    /// `σ(e)` and its derivative along `w`.
    fn saturate(&self, e: Vector2<f64>, w: Vector2<f64>) -> (Vector2<f64>, Vector2<f64>) {
        let r = e.norm();
        let (g, dg) = approach_profile(r, self.kappa(), self.approach_accel, self.approach_speed);
        if g == r {
            return (e, w);
        }
        let u = e / r;
        let radial = u * u.dot(&w);
        (u * g, radial * dg + (w - radial) * (g / r))
    }
    /// The composite error `z = √m (v − v_ref) + (√m c + √k₁) σ(e_x)`
    /// (= `√m e_v + √k₁ e_x` within r₁).
    pub fn composite(&self, p: Vector2<f64>, v: Vector2<f64>, r: &RefPoint) -> Vector2<f64> {
        let sm = self.mass.sqrt();
        let (sx, _) = self.saturate(p - r.p, Vector2::zeros());
        (v - r.v) * sm + sx * (sm * self.c + self.k1.sqrt())
    }

    pub fn eval(&self, p: Vector2<f64>, v: Vector2<f64>, r: &RefPoint, disturbance: Vector2<f64>) -> ClfRow<2> {
        let sm = self.mass.sqrt();
        let z = self.composite(p, v, r);
        // ż = (f + d̂)/√m − √m a_ref + (√m c + √k₁) σ'(e_x)(v − v_ref)
        let (_, dsx) = self.saturate(p - r.p, v - r.v);
        let drift = disturbance / sm - r.a * sm + dsx * (sm * self.c + self.k1.sqrt());
        ClfRow { v: 0.5 * z.norm_squared(), lf_v: z.dot(&drift), lg_v: z / sm }
    }
}

/// Orientation-level CLF on `J θ̈ = M`:
/// `V_θ = ½(√J (θ̇ − θ̇_c) + √k₂ (θ − θ_c))²` (the square ERRATA.md restores).
/// Its `L_g V` is over `u = [F, M]`.
///
/// As at the position level, a large angle error enters shaped by
/// [`approach_profile`] with the angular deceleration `approach_accel`, so
/// the surface the CLF drives to can be flown with the torque there is
/// (unshaped, √(k₂/J) = 28 /s at the defaults asks 400 rad/s² to stop a
/// 0.5 rad error on it; the torque gives 80).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientationClf {
    pub inertia: f64,
    pub k2: f64,
    /// Angular deceleration of the approach profile (rad/s²), > 0; `f64::INFINITY`: unshaped.
    pub approach_accel: f64,
}

/// Commanded attitude and its derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AttitudeCommand {
    pub theta: f64,
    pub omega: f64,
    pub alpha: f64,
}

impl OrientationClf {
    /// The shaped angle error σ(θ − θ_c) and σ′.
    fn shaped(&self, theta: f64, c: &AttitudeCommand) -> (f64, f64) {
        let e = wrap_angle(theta - c.theta);
        let (g, dg) = approach_profile(e.abs(), (self.k2 / self.inertia).sqrt(), self.approach_accel, f64::INFINITY);
        (g.copysign(e), dg)
    }

    pub fn composite(&self, theta: f64, omega: f64, c: &AttitudeCommand) -> f64 {
        self.inertia.sqrt() * (omega - c.omega) + self.k2.sqrt() * self.shaped(theta, c).0
    }

    pub fn eval(&self, theta: f64, omega: f64, c: &AttitudeCommand) -> ClfRow<2> {
        let sj = self.inertia.sqrt();
        let s = self.composite(theta, omega, c);
        // ṡ = M/√J − √J θ̈_c + √k₂ σ′ (θ̇ − θ̇_c)
        let drift = -sj * c.alpha + self.k2.sqrt() * self.shaped(theta, c).1 * (omega - c.omega);
        ClfRow { v: 0.5 * s * s, lf_v: s * drift, lg_v: Vector2::new(0.0, s / sj) }
    }

    /// The torque on the decrease condition's boundary for rate `eta`: the
    /// one with `ṡ = −η s / 2`, so `V̇_θ = −η V_θ` exactly:
    /// `M = √J (√J θ̈_c − √k₂ σ′ (θ̇ − θ̇_c) − η s / 2)`. Linear in the errors
    /// (no division by `L_g V`, which vanishes with s).
    pub fn boundary_torque(&self, theta: f64, omega: f64, c: &AttitudeCommand, eta: f64) -> f64 {
        let sj = self.inertia.sqrt();
        let s = self.composite(theta, omega, c);
        sj * (sj * c.alpha - self.k2.sqrt() * self.shaped(theta, c).1 * (omega - c.omega) - 0.5 * eta * s)
    }
}

/// Wrap to (−π, π].
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a - t * ((a + std::f64::consts::PI) / t).floor();
    if r <= -std::f64::consts::PI {
        r + t
    } else {
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// L_f V + L_g V u must equal dV/dt along the virtual dynamics.
    #[test]
    fn position_lie_derivatives_match_finite_difference() {
        // unshaped; on the square-root profile; at the speed cap
        for (accel, speed) in [(f64::INFINITY, f64::INFINITY), (0.5, f64::INFINITY), (0.5, 0.5)] {
            position_lie_derivatives_at(PositionClf {
                mass: 1.3,
                k1: 7.0,
                c: 2.5,
                approach_accel: accel,
                approach_speed: speed,
            });
        }
    }

    fn position_lie_derivatives_at(clf: PositionClf) {
        let r0 = RefPoint {
            p: Vector2::new(1.0, 2.0),
            v: Vector2::new(0.3, -0.2),
            a: Vector2::new(0.5, 0.1),
            ..Default::default()
        };
        let (p, v) = (Vector2::new(1.4, 1.5), Vector2::new(-0.7, 0.9));
        let f = Vector2::new(2.0, -1.0);
        let d = Vector2::new(0.3, 0.2);
        let row = clf.eval(p, v, &r0, d);
        let vdot = row.lf_v + row.lg_v.dot(&f);
        let h = 1e-6;
        let acc = (f + d) / clf.mass;
        let r1 = RefPoint { p: r0.p + r0.v * h, v: r0.v + r0.a * h, a: r0.a, ..Default::default() };
        let v1 = clf.eval(p + v * h, v + acc * h, &r1, d).v;
        let rm = RefPoint { p: r0.p - r0.v * h, v: r0.v - r0.a * h, a: r0.a, ..Default::default() };
        let vm = clf.eval(p - v * h, v - acc * h, &rm, d).v;
        assert!(((v1 - vm) / (2.0 * h) - vdot).abs() < 1e-6, "{} vs {vdot}", (v1 - vm) / (2.0 * h));
    }

    #[test]
    fn orientation_lie_derivatives_match_finite_difference() {
        for accel in [f64::INFINITY, 2.0] {
            orientation_lie_derivatives_at(OrientationClf { inertia: 0.25, k2: 30.0, approach_accel: accel });
        }
    }

    #[test]
    fn approach_profile_is_the_identity_near_zero_and_c1_at_the_switch() {
        let (k, a) = (8.0, 5.0);
        let r1 = a / (k * k);
        assert_eq!(approach_profile(0.5 * r1, k, a, 5.0), (0.5 * r1, 1.0));
        let (below, above) =
            (approach_profile(r1 * (1.0 - 1e-9), k, a, 5.0), approach_profile(r1 * (1.0 + 1e-9), k, a, 5.0));
        assert!((below.0 - above.0).abs() < 1e-9 && (below.1 - above.1).abs() < 1e-6, "{below:?} {above:?}");
        // far away the closing speed κ g is the cap
        assert!((approach_profile(100.0, k, a, 5.0).0 * k - 5.0).abs() < 1e-12);
        // on the profile the deceleration φφ' is the given one
        let (g, dg) = approach_profile(0.3, k, a, f64::INFINITY);
        assert!((k * g * k * dg - a).abs() < 1e-9);
    }

    fn orientation_lie_derivatives_at(clf: OrientationClf) {
        let c0 = AttitudeCommand { theta: 0.2, omega: -0.3, alpha: 0.7 };
        let (th, w, m) = (0.5, 0.4, 1.5);
        let row = clf.eval(th, w, &c0);
        let vdot = row.lf_v + row.lg_v[1] * m;
        let h = 1e-6;
        let wd = m / clf.inertia;
        let cp = AttitudeCommand { theta: c0.theta + c0.omega * h, omega: c0.omega + c0.alpha * h, alpha: c0.alpha };
        let cm = AttitudeCommand { theta: c0.theta - c0.omega * h, omega: c0.omega - c0.alpha * h, alpha: c0.alpha };
        let num = (clf.eval(th + w * h, w + wd * h, &cp).v - clf.eval(th - w * h, w - wd * h, &cm).v) / (2.0 * h);
        assert!((num - vdot).abs() < 1e-6, "{num} vs {vdot}");
        assert_eq!(row.lg_v[0], 0.0, "thrust does not act on V_θ");
    }

    /// The boundary torque meets the decrease condition with equality
    /// (a·M = b for the row of rate η), and it is linear in the errors: it
    /// stays finite and continuous through s = 0, where L_g V vanishes.
    #[test]
    fn the_boundary_torque_is_on_the_row_and_smooth_through_zero() {
        let eta = 60.0;
        for accel in [f64::INFINITY, 2.0] {
            let clf = OrientationClf { inertia: 0.25, k2: 200.0, approach_accel: accel };
            let c = AttitudeCommand { theta: 0.2, omega: -0.3, alpha: 0.7 };
            for (th, w) in [(0.5, 0.4), (0.2, -0.3), (-0.4, 1.0), (0.21, -0.31)] {
                let m = clf.boundary_torque(th, w, &c, eta);
                let (a, b) = clf.eval(th, w, &c).as_row(eta);
                assert!((a[1] * m - b).abs() <= 1e-12 * (1.0 + b.abs()), "a·M {} vs b {b}", a[1] * m);
            }
            // at s = 0 (on the command) only the feed-forward is left
            assert!((clf.boundary_torque(0.2, -0.3, &c, eta) - 0.25 * 0.7).abs() < 1e-12);
            // across s = 0 the torque moves by the gain times the step
            let (m0, m1) = (clf.boundary_torque(0.2, -0.3, &c, eta), clf.boundary_torque(0.2 + 1e-9, -0.3, &c, eta));
            let gain = 0.5 * eta * (0.25f64 * 200.0).sqrt();
            assert!(((m0 - m1) / 1e-9 - gain).abs() < 1e-3 * gain, "{}", (m0 - m1) / 1e-9);
        }
    }

    #[test]
    fn clfs_are_positive_definite() {
        let clf =
            PositionClf { mass: 1.0, k1: 4.0, c: 1.0, approach_accel: f64::INFINITY, approach_speed: f64::INFINITY };
        let r = RefPoint::still(Vector2::new(3.0, 4.0));
        assert_eq!(clf.eval(r.p, Vector2::zeros(), &r, Vector2::zeros()).v, 0.0);
        assert!(clf.eval(r.p + Vector2::new(0.1, 0.0), Vector2::zeros(), &r, Vector2::zeros()).v > 0.0);
        let o = OrientationClf { inertia: 0.25, k2: 10.0, approach_accel: f64::INFINITY };
        assert!(o.eval(0.1, 0.0, &AttitudeCommand::default()).v > 0.0);
    }

    #[test]
    fn wrap() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
    }
}
