//! The floor recovery: when the body falls onto a floor (a fence's bottom,
//! the Monte Carlo's ground) faster than that floor's barrier can brake
//! within the thrust polygon, the cascade hands the rotors to this law,
//! the one that loses least height: full thrust, the body levelled as fast
//! as the torque allows. Pure functions of the barrier rows and the state;
//! [`super::cascade::Cascade`] decides when and clips the result into its
//! polygon.
//!
//! The levelling torque follows the time-optimal switching curve
//! `σ = θ + ω|ω|/(2α)` = 0 (α a fraction [`FLOOR_RECOVERY_ACCEL`] of
//! M_max/J, for an inertia error), linear within [`FLOOR_RECOVERY_BAND`]
//! of it to end without chatter. The barrier row is met again once level
//! and braking; the cascade then takes over.

use super::barrier::BarrierRow;
use super::clf::wrap_angle;
use planar_sim::{Input, PlanarParams};

/// The fraction of M_max/J the floor recovery counts on to level the body
/// (a plant up to 1/this heavier in pitch is still levelled without overshoot).
pub const FLOOR_RECOVERY_ACCEL: f64 = 0.75;
/// The share of the best braking (level, full thrust) a fall onto a floor
/// may need before the floor recovery takes over.
pub const FLOOR_RECOVERY_NEED: f64 = 0.1;
/// The angle band (rad) within which the recovery's torque is linear in
/// the switching function.
pub const FLOOR_RECOVERY_BAND: f64 = 0.05;

/// Whether a barrier row is a floor: its normal points down within about
/// 25° (the row's `a` is minus the barrier's normal).
fn is_floor(br: &BarrierRow) -> bool {
    br.row.a.y < -0.9 * br.row.a.norm()
}

/// Whether the fall onto any floor among `barriers` needs more than
/// [`FLOOR_RECOVERY_NEED`] of the best braking there is, `(F_max − m g)/m`
/// (level, full thrust), to stop within the floor's distance (`h` plus
/// the barrier's `margin`, at least 1 mm).
pub fn needed(barriers: &[BarrierRow], margin: f64, p: &PlanarParams) -> bool {
    let brake = (p.thrust_max - p.mass * p.gravity) / p.mass;
    barriers.iter().any(|br| {
        let d = (br.h + margin).max(1e-3);
        is_floor(br) && br.h_dot < 0.0 && br.h_dot * br.h_dot / (2.0 * d) > FLOOR_RECOVERY_NEED * brake
    })
}

/// The recovery's input at pitch `theta` and pitch rate `omega`: full
/// thrust, and the torque toward the switching curve (0 for a non-finite
/// state). Not yet clipped into the thrust polygon.
pub fn input(p: &PlanarParams, theta: f64, omega: f64) -> Input {
    let alpha = FLOOR_RECOVERY_ACCEL * p.torque_max / p.inertia;
    let sigma = wrap_angle(theta) + omega * omega.abs() / (2.0 * alpha);
    let torque = -p.torque_max * (sigma / FLOOR_RECOVERY_BAND).clamp(-1.0, 1.0);
    Input::new(p.thrust_max, if torque.is_finite() { torque } else { 0.0 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::qp::Row;
    use nalgebra::Vector2;

    fn floor_row(h: f64, h_dot: f64) -> BarrierRow {
        BarrierRow { h, h_dot, row: Row { a: Vector2::new(0.0, -1.0), b: 0.0 } }
    }

    #[test]
    fn only_a_fast_fall_onto_a_floor_needs_it() {
        let p = PlanarParams::default();
        let brake = (p.thrust_max - p.mass * p.gravity) / p.mass;
        // the speed at which stopping within 1 m takes exactly the share
        let v = (2.0 * 1.0 * FLOOR_RECOVERY_NEED * brake).sqrt();
        assert!(needed(&[floor_row(1.0, -1.01 * v)], 0.0, &p));
        assert!(!needed(&[floor_row(1.0, -0.99 * v)], 0.0, &p));
        assert!(!needed(&[floor_row(1.0, 5.0)], 0.0, &p), "rising");
        // a wall (normal along x) is not a floor however fast
        let wall = BarrierRow { h: 0.1, h_dot: -10.0, row: Row { a: Vector2::new(-1.0, 0.0), b: 0.0 } };
        assert!(!needed(&[wall], 0.0, &p));
        // the margin counts as distance
        assert!(!needed(&[floor_row(1.0, -1.01 * v)], 0.1, &p));
    }

    #[test]
    fn full_thrust_and_a_torque_toward_the_switching_curve() {
        let p = PlanarParams::default();
        let alpha = FLOOR_RECOVERY_ACCEL * p.torque_max / p.inertia;
        for (theta, omega) in [(0.5, 0.0), (-0.5, 0.0), (0.3, -3.0), (-0.3, 4.0)] {
            let u = input(&p, theta, omega);
            let sigma = theta + omega * omega.abs() / (2.0 * alpha);
            assert_eq!(u.thrust, p.thrust_max);
            assert!(sigma.abs() > FLOOR_RECOVERY_BAND, "θ {theta} ω {omega} is outside the band");
            assert_eq!(u.torque, -p.torque_max * sigma.signum(), "saturated outside the band: θ {theta} ω {omega}");
        }
        // linear inside the band, zero on the curve
        let u = input(&p, 0.5 * FLOOR_RECOVERY_BAND, 0.0);
        assert!((u.torque + 0.5 * p.torque_max).abs() < 1e-12, "{u:?}");
        assert_eq!(input(&p, 0.0, 0.0).torque, 0.0);
        assert_eq!(input(&p, f64::NAN, 0.0).torque, 0.0, "never NaN");
    }
}
