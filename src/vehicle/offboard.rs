//! SET_POSITION_TARGET_LOCAL_NED: the pure parse of one setpoint into a
//! planar [`Target`] ([`parse_target`]), and the offboard stream rules
//! (rate for entering OFFBOARD, the stamp a trajectory point refers to).

use super::guidance::Target;
use super::{Mode, Vehicle};
use crate::config::VehicleSettings;
use mavlink::dialects::common::*;
use nalgebra::Vector2;

/// Why a setpoint was refused (the vehicle says so in STATUSTEXT).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Refusal {
    #[error("not finite")]
    NotFinite,
    #[error("frame {0:?} unsupported")]
    Frame(MavFrame),
    #[error("out of range")]
    OutOfRange,
    #[error("type_mask ignores position and velocity")]
    NothingToFollow,
    /// East (NED y) off the vehicle's plane: a place or motion it cannot
    /// fly (a position more than MIS_PLANE_TOL off, a velocity or
    /// acceleration east beyond [`EAST_VEL_TOL`] / [`EAST_ACC_TOL`]).
    #[error("east of the plane: this vehicle flies north/down only")]
    OffPlane,
}

/// A velocity east (m/s) a setpoint may carry and still be flown (as 0).
pub const EAST_VEL_TOL: f32 = 0.1;
/// An acceleration east (m/s²) a setpoint may carry and still be flown (as 0).
pub const EAST_ACC_TOL: f32 = 0.5;

/// A parsed setpoint: the target and the setpoint as the vehicle echoes it
/// (POSITION_TARGET_LOCAL_NED: position made absolute, LOCAL_NED).
#[derive(Debug, Clone, PartialEq)]
pub struct Setpoint {
    pub target: Target,
    pub echo: SET_POSITION_TARGET_LOCAL_NED_DATA,
}

/// NED north, down → planar x, up.
fn planar(x: f32, z: f32) -> Vector2<f64> {
    Vector2::new(x as f64, -(z as f64))
}

/// Parse a setpoint given where the vehicle is (`here`, for BODY_NED) and
/// its home (for the distance limit). The fields a type_mask ignores may be
/// anything (NaN included); the used ones must be finite and sane. A
/// position needs x and z, a velocity vx and vz, an acceleration all three
/// of afx, afz and not FORCE_SET (forces are not accelerations).
pub fn parse_target(
    s: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    here: Vector2<f64>,
    home: Vector2<f64>,
    limits: &VehicleSettings,
) -> Result<Setpoint, Refusal> {
    use PositionTargetTypemask as M;
    let ignores = |f: M| s.type_mask.intersects(f);
    let use_pos = !ignores(M::POSITION_TARGET_TYPEMASK_X_IGNORE | M::POSITION_TARGET_TYPEMASK_Z_IGNORE);
    let use_vel = !ignores(M::POSITION_TARGET_TYPEMASK_VX_IGNORE | M::POSITION_TARGET_TYPEMASK_VZ_IGNORE);
    let use_acc = !ignores(
        M::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | M::POSITION_TARGET_TYPEMASK_FORCE_SET,
    );
    let finite = |v: [f32; 3]| v.iter().all(|x| x.is_finite());
    if (use_pos && !finite([s.x, s.y, s.z]))
        || (use_vel && !finite([s.vx, s.vy, s.vz]))
        || (use_acc && !finite([s.afx, s.afy, s.afz]))
    {
        return Err(Refusal::NotFinite);
    }
    // The vehicle flies its plane: east is refused, not dropped (PX4 would
    // fly it; a planar vehicle answers as for any place it cannot reach).
    let used = |f: M| !ignores(f);
    if (use_pos && used(M::POSITION_TARGET_TYPEMASK_Y_IGNORE) && s.y.abs() as f64 > limits.plane_tolerance)
        || (use_vel && used(M::POSITION_TARGET_TYPEMASK_VY_IGNORE) && s.vy.abs() > EAST_VEL_TOL)
        || (use_acc && used(M::POSITION_TARGET_TYPEMASK_AY_IGNORE) && s.afy.abs() > EAST_ACC_TOL)
    {
        return Err(Refusal::OffPlane);
    }
    let (mut p, v, a) = (planar(s.x, s.z), planar(s.vx, s.vz), planar(s.afx, s.afz));
    match s.coordinate_frame {
        MavFrame::MAV_FRAME_LOCAL_NED => {}
        // Heading north: body axes are NED axes; position is relative.
        #[allow(deprecated)]
        MavFrame::MAV_FRAME_BODY_NED => p += here,
        other => return Err(Refusal::Frame(other)),
    }
    let absurd = (use_pos && (p - home).norm() > limits.target_distance_max)
        || (use_vel && v.norm() > limits.target_speed_max)
        || (use_acc && a.norm() > limits.target_accel_max);
    if absurd {
        return Err(Refusal::OutOfRange);
    }
    let target = match (use_pos, use_vel) {
        (true, false) => Target::Position(p),
        (true, true) => Target::Trajectory { p, v, a: if use_acc { a } else { Vector2::zeros() } },
        (false, true) => Target::Velocity(v),
        (false, false) => return Err(Refusal::NothingToFollow),
    };
    let mut echo = s.clone();
    echo.x = p.x as f32;
    echo.z = -p.y as f32;
    echo.coordinate_frame = MavFrame::MAV_FRAME_LOCAL_NED;
    Ok(Setpoint { target, echo })
}

impl Vehicle {
    /// SET_POSITION_TARGET_LOCAL_NED: validated, then the active target.
    pub(super) fn on_position_target(&mut self, s: &SET_POSITION_TARGET_LOCAL_NED_DATA, now: f64) {
        let sp = match parse_target(s, self.position(), self.home, &self.config.vehicle) {
            Ok(sp) => sp,
            Err(e) => {
                // said once a second per reason: a refused stream comes at 20 Hz
                if self.last_refusal.is_none_or(|(r, t)| r != e || now - t >= 1.0) {
                    self.last_refusal = Some((e, now));
                    self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("Target refused: {e}"));
                }
                return;
            }
        };
        let target = sp.target;
        self.offboard_target = Some(sp);
        self.target_times.push_back(now);
        while self.target_times.len() > 64 || self.target_times.front().is_some_and(|&t| now - t > 2.0) {
            self.target_times.pop_front();
        }
        if self.mode == Mode::Offboard {
            self.guidance.set(target, self.target_time(s.time_boot_ms));
        }
    }

    /// More than 2 targets in the last second and one in the last 0.5 s
    /// (PX4's rule for entering OFFBOARD).
    pub(super) fn stream_active(&self, now: f64) -> bool {
        let recent = self.target_times.iter().filter(|&&t| now - t <= 1.0).count();
        let last_ok = self.target_times.back().is_some_and(|&t| now - t <= 0.5);
        recent > 2 && last_ok
    }

    /// The plant time a target refers to: its `time_boot_ms` when that is
    /// within a second of the vehicle's clock (a sender that knows it, as in
    /// lockstep), else the time it arrived.
    pub(super) fn target_time(&self, time_boot_ms: u32) -> f64 {
        let now = self.plant_time();
        let t = time_boot_ms as f64 * 1e-3;
        if time_boot_ms > 0 && (t - now).abs() < 1.0 {
            t
        } else {
            now
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sp(mask: u16, x: f32, z: f32) -> SET_POSITION_TARGET_LOCAL_NED_DATA {
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            x,
            z,
            type_mask: PositionTargetTypemask::from_bits_truncate(mask),
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        }
    }

    #[test]
    fn type_masks_give_the_targets_px4_gives() {
        let (o, lim) = (Vector2::zeros(), VehicleSettings::default());
        // 2552: position only (velocity, acceleration, yaw rate ignored)
        let t = parse_target(&sp(2552, 3.0, -2.0), o, o, &lim).unwrap().target;
        assert_eq!(t, Target::Position(Vector2::new(3.0, 2.0)));
        // 2503: velocity only
        let mut s = sp(2503, f32::NAN, f32::NAN);
        s.vx = 1.0;
        s.vz = -0.5;
        assert_eq!(parse_target(&s, o, o, &lim).unwrap().target, Target::Velocity(Vector2::new(1.0, 0.5)));
        // position + velocity, acceleration ignored (its NaN fields do not matter)
        let mut s = sp(0b0000_1111_1100_0000, 1.0, -1.0);
        s.afx = f32::NAN;
        let t = parse_target(&s, o, o, &lim).unwrap().target;
        assert!(matches!(t, Target::Trajectory { a, .. } if a == Vector2::zeros()));
        // FORCE_SET: the acceleration fields are forces, not used
        let mut s = sp(512, 1.0, -1.0);
        s.afx = 3.0;
        assert!(
            matches!(parse_target(&s, o, o, &lim).unwrap().target, Target::Trajectory { a, .. } if a == Vector2::zeros())
        );
    }

    #[test]
    fn bad_setpoints_are_refused_with_their_reason() {
        let (o, lim) = (Vector2::zeros(), VehicleSettings::default());
        assert_eq!(parse_target(&sp(2552, f32::NAN, 0.0), o, o, &lim), Err(Refusal::NotFinite));
        assert_eq!(parse_target(&sp(2552, 2e4, 0.0), o, o, &lim), Err(Refusal::OutOfRange));
        assert_eq!(parse_target(&sp(0xFFF, 0.0, 0.0), o, o, &lim), Err(Refusal::NothingToFollow));
        let mut s = sp(2552, 1.0, 0.0);
        s.coordinate_frame = MavFrame::MAV_FRAME_GLOBAL;
        assert_eq!(parse_target(&s, o, o, &lim), Err(Refusal::Frame(MavFrame::MAV_FRAME_GLOBAL)));
    }

    #[test]
    fn east_is_refused_not_dropped() {
        let (o, lim) = (Vector2::zeros(), VehicleSettings::default());
        let mut s = sp(2552, 1.0, -1.0);
        s.y = 3.0;
        assert_eq!(parse_target(&s, o, o, &lim), Err(Refusal::OffPlane));
        s.y = 0.5; // within MIS_PLANE_TOL (1 m): flown on the plane
        assert_eq!(parse_target(&s, o, o, &lim).unwrap().target, Target::Position(Vector2::new(1.0, 1.0)));
        s.type_mask = PositionTargetTypemask::from_bits_truncate(2552 | 2); // y ignored: anything goes
        s.y = 50.0;
        assert!(parse_target(&s, o, o, &lim).is_ok());
        let mut v = sp(2503, f32::NAN, f32::NAN);
        (v.vx, v.vz, v.vy) = (1.0, 0.0, 1.0);
        assert_eq!(parse_target(&v, o, o, &lim), Err(Refusal::OffPlane));
        v.vy = 0.05;
        assert!(parse_target(&v, o, o, &lim).is_ok());
    }

    #[test]
    #[allow(deprecated)]
    fn body_ned_positions_are_relative_and_echoed_absolute() {
        let lim = VehicleSettings::default();
        let here = Vector2::new(10.0, 5.0);
        let mut s = sp(2552, 1.0, -1.0);
        s.coordinate_frame = MavFrame::MAV_FRAME_BODY_NED;
        let p = parse_target(&s, here, Vector2::zeros(), &lim).unwrap();
        assert_eq!(p.target, Target::Position(Vector2::new(11.0, 6.0)));
        assert_eq!((p.echo.x, p.echo.z, p.echo.coordinate_frame), (11.0, -6.0, MavFrame::MAV_FRAME_LOCAL_NED));
    }
}
