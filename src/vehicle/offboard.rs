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
    #[error("type_mask ignores position, velocity and acceleration")]
    NothingToFollow,
    /// East (NED y) off the vehicle's plane: a place or motion it cannot
    /// fly (a position more than MIS_PLANE_TOL off, a velocity or
    /// acceleration east beyond [`EAST_VEL_TOL`] / [`EAST_ACC_TOL`]).
    #[error("east of the plane: this vehicle flies north/down only")]
    OffPlane,
    /// A roll, a roll rate or a body-frame thrust: motion out of the plane.
    #[error("roll: this vehicle pitches only")]
    Roll,
    /// SET_ACTUATOR_CONTROL_TARGET: outputs past the controller.
    #[error("direct actuator control: the controller's thrust polygon and fence rows stay in force")]
    Actuators,
}

/// SET_ATTITUDE_TARGET as this vehicle can fly it: a pitch (NED, nose up
/// positive) or a body pitch rate, and the thrust (0..1 of the largest).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSetpoint {
    pub pitch: Option<f64>,
    pub pitch_rate: Option<f64>,
    pub thrust: f64,
    /// A yaw (or yaw rate) other than the plane's heading was asked for.
    pub yaw_ignored: bool,
}

/// Parse an attitude setpoint (MAVSDK's set_attitude, set_attitude_rate).
/// A roll beyond 2° or a roll rate is refused (the vehicle cannot roll),
/// a yaw is flown as the plane's heading and flagged, the thrust must be
/// in 0..1 and the fields used finite.
pub fn parse_attitude(s: &SET_ATTITUDE_TARGET_DATA, heading_deg: f64) -> Result<AttitudeSetpoint, Refusal> {
    use AttitudeTargetTypemask as M;
    let used = |f: M| !s.type_mask.contains(f);
    if s.type_mask.contains(M::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET) {
        return Err(Refusal::Roll);
    }
    if !used(M::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE) {
        return Err(Refusal::NothingToFollow);
    }
    if !s.thrust.is_finite() {
        return Err(Refusal::NotFinite);
    }
    if !(0.0..=1.0).contains(&s.thrust) {
        return Err(Refusal::OutOfRange);
    }
    let mut yaw_ignored = false;
    let pitch = if used(M::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) {
        let [w, x, y, z] = s.q.map(|v| v as f64);
        let n = (w * w + x * x + y * y + z * z).sqrt();
        if !n.is_finite() {
            return Err(Refusal::NotFinite);
        }
        if !(0.9..=1.1).contains(&n) {
            return Err(Refusal::OutOfRange);
        }
        let (w, x, y, z) = (w / n, x / n, y / n, z / n);
        let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
        let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        if roll.abs() > 2f64.to_radians() {
            return Err(Refusal::Roll);
        }
        yaw_ignored |= angle_off(yaw.to_degrees(), heading_deg) > 1.0;
        Some(pitch)
    } else {
        None
    };
    let rate = |f: M, v: f32| -> Result<Option<f64>, Refusal> {
        if !used(f) {
            return Ok(None);
        }
        if !v.is_finite() {
            return Err(Refusal::NotFinite);
        }
        Ok(Some(v as f64))
    };
    if rate(M::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE, s.body_roll_rate)?.is_some_and(|p| p.abs() > 0.02) {
        return Err(Refusal::Roll);
    }
    yaw_ignored |=
        rate(M::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE, s.body_yaw_rate)?.is_some_and(|r| r.abs() > 0.02);
    let pitch_rate = rate(M::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE, s.body_pitch_rate)?;
    if pitch.is_none() && pitch_rate.is_none() {
        return Err(Refusal::NothingToFollow);
    }
    Ok(AttitudeSetpoint { pitch, pitch_rate, thrust: s.thrust as f64, yaw_ignored })
}

/// An attitude setpoint in force: as parsed, with the plant time it came
/// and the pitch then (a rate alone turns from there).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTarget {
    pub sp: AttitudeSetpoint,
    pub t0: f64,
    pub theta0: f64,
}

impl AttitudeTarget {
    /// What the cascade is asked for at plant time `t` (planar θ = −pitch,
    /// ω = −pitch rate): the pitch, or the rate integrated from `theta0`,
    /// within the tilt limit; the thrust in N.
    pub fn request(&self, t: f64, tilt_max: f64, thrust_max: f64) -> crate::control::cascade::AttitudeRequest {
        let w = self.sp.pitch_rate.map_or(0.0, |q| -q);
        let (theta, omega) = match self.sp.pitch {
            Some(p) => (-p, w),
            None => {
                let th = self.theta0 + w * (t - self.t0).max(0.0);
                if th.abs() >= tilt_max {
                    (tilt_max.copysign(th), 0.0)
                } else {
                    (th, w)
                }
            }
        };
        crate::control::cascade::AttitudeRequest {
            theta: theta.clamp(-tilt_max, tilt_max),
            omega,
            thrust: self.sp.thrust * thrust_max,
        }
    }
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
    let target = match (use_pos, use_vel, use_acc) {
        (true, false, _) => Target::Position(p),
        (true, true, _) => Target::Trajectory { p, v, a: if use_acc { a } else { Vector2::zeros() } },
        (false, true, _) => Target::Velocity(v),
        (false, false, true) => Target::Acceleration(a),
        (false, false, false) => return Err(Refusal::NothingToFollow),
    };
    let mut echo = s.clone();
    echo.x = p.x as f32;
    echo.z = -p.y as f32;
    echo.coordinate_frame = MavFrame::MAV_FRAME_LOCAL_NED;
    Ok(Setpoint { target, echo })
}

/// SET_POSITION_TARGET_GLOBAL_INT as the local setpoint it means: latitude
/// and longitude onto the plane (x along it, y off it, refused by
/// [`parse_target`] beyond MIS_PLANE_TOL), the altitude by its frame (AMSL;
/// above home; above the terrain, flat at the origin's altitude), the NED
/// velocity and acceleration turned onto the plane the same way.
pub fn local_of_global(
    g: &SET_POSITION_TARGET_GLOBAL_INT_DATA,
    geo: &super::mission::Geo,
    home_alt: f64,
) -> Result<SET_POSITION_TARGET_LOCAL_NED_DATA, Refusal> {
    let alt = g.alt as f64;
    let y = match g.coordinate_frame {
        MavFrame::MAV_FRAME_GLOBAL_INT | MavFrame::MAV_FRAME_GLOBAL => alt - geo.alt,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT => alt + home_alt,
        MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT => alt,
        other => return Err(Refusal::Frame(other)),
    };
    let (n, e) = geo.north_east(g.lat_int, g.lon_int);
    let (x, off) = geo.in_plane(n, e);
    let (s, c) = geo.heading_deg.to_radians().sin_cos();
    let along = |north: f32, east: f32| (north as f64 * c + east as f64 * s) as f32;
    let across = |north: f32, east: f32| (-(north as f64) * s + east as f64 * c) as f32;
    Ok(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: g.time_boot_ms,
        x: x as f32,
        y: off as f32,
        z: -y as f32,
        vx: along(g.vx, g.vy),
        vy: across(g.vx, g.vy),
        vz: g.vz,
        afx: along(g.afx, g.afy),
        afy: across(g.afx, g.afy),
        afz: g.afz,
        yaw: g.yaw,
        yaw_rate: g.yaw_rate,
        type_mask: g.type_mask,
        target_system: g.target_system,
        target_component: g.target_component,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

/// Whether a setpoint's yaw asks for a heading other than the plane's
/// (the vehicle cannot turn; it says so, as it flies the rest).
pub fn yaw_ignored(s: &SET_POSITION_TARGET_LOCAL_NED_DATA, heading_deg: f64) -> bool {
    use PositionTargetTypemask as M;
    let yaw = !s.type_mask.intersects(M::POSITION_TARGET_TYPEMASK_YAW_IGNORE) && s.yaw.is_finite();
    let rate = !s.type_mask.intersects(M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE) && s.yaw_rate.is_finite();
    (yaw && yaw_off_plane(s.yaw.to_degrees(), heading_deg)) || (rate && s.yaw_rate.abs() > 0.02)
}

/// Whether a yaw (deg; NaN: unset) is other than the plane's heading.
pub fn yaw_off_plane(yaw_deg: f32, heading_deg: f64) -> bool {
    yaw_deg.is_finite() && angle_off(yaw_deg as f64, heading_deg) > 1.0
}

/// |a − b| in degrees, wrapped to 0..180.
pub fn angle_off(a: f64, b: f64) -> f64 {
    ((a - b + 180.0).rem_euclid(360.0) - 180.0).abs()
}

impl Vehicle {
    /// SET_POSITION_TARGET_GLOBAL_INT: as the local setpoint it means.
    pub(super) fn on_global_target(&mut self, g: &SET_POSITION_TARGET_GLOBAL_INT_DATA, now: f64) {
        match local_of_global(g, &self.geo(), self.home.y) {
            Ok(s) => self.on_position_target(&s, now),
            Err(e) => self.refused(e, now),
        }
    }

    /// A refused setpoint, said once a second per reason (a refused stream
    /// comes at 20 Hz).
    pub(super) fn refused(&mut self, e: Refusal, now: f64) {
        if self.last_refusal.is_none_or(|(r, t)| r != e || now - t >= 1.0) {
            self.last_refusal = Some((e, now));
            self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("Target refused: {e}"));
        }
    }

    /// SET_ATTITUDE_TARGET: validated, then the active target (a position
    /// setpoint later replaces it).
    pub(super) fn on_attitude_target(&mut self, s: &SET_ATTITUDE_TARGET_DATA, now: f64) {
        let sp = match parse_attitude(s, self.config.vehicle.plane_heading_deg) {
            Ok(sp) => sp,
            Err(e) => return self.refused(e, now),
        };
        if sp.yaw_ignored {
            self.note_yaw_ignored(now);
        }
        let theta = self.plant.map_or(0.0, |p| p.x[2]);
        let kept = self.att_target.filter(|a| a.sp == sp);
        self.att_target = Some(kept.unwrap_or(AttitudeTarget { sp, t0: self.plant_time(), theta0: theta }));
        self.note_target(now);
    }

    /// A setpoint asked for a yaw the vehicle cannot fly: said every 10 s
    /// at most (a stream comes at 20 Hz).
    fn note_yaw_ignored(&mut self, now: f64) {
        if self.last_yaw_note.is_none_or(|t| now - t >= 10.0) {
            self.last_yaw_note = Some(now);
            self.say(MavSeverity::MAV_SEVERITY_INFO, "Setpoint yaw ignored: this vehicle faces MIS_PLANE_HDG");
        }
    }

    /// A setpoint arrived (the stream rule and the loss failsafe count it).
    fn note_target(&mut self, now: f64) {
        self.target_times.push_back(now);
        while self.target_times.len() > 64 || self.target_times.front().is_some_and(|&t| now - t > 2.0) {
            self.target_times.pop_front();
        }
    }

    /// SET_POSITION_TARGET_LOCAL_NED: validated, then the active target.
    pub(super) fn on_position_target(&mut self, s: &SET_POSITION_TARGET_LOCAL_NED_DATA, now: f64) {
        let sp = match parse_target(s, self.position(), self.home, &self.config.vehicle) {
            Ok(sp) => sp,
            Err(e) => return self.refused(e, now),
        };
        if yaw_ignored(s, self.config.vehicle.plane_heading_deg) {
            self.note_yaw_ignored(now);
        }
        let target = sp.target;
        self.offboard_target = Some(sp);
        self.note_target(now);
        if self.att_target.take().is_some() && self.mode == Mode::Offboard {
            // from attitude back to a position target: from where the vehicle is
            let x = self.plant.map(|p| p.x).unwrap_or_default();
            self.guidance.follow(Vector2::new(x[0], x[1]), Vector2::new(x[3], x[4]), self.plant_time());
        }
        if self.mode == Mode::Offboard {
            self.guidance.set(target, self.target_time(s.time_boot_ms));
        }
    }

    /// A target within COM_OF_LOSS_T: PX4's own check for entering OFFBOARD
    /// (commander's `OffboardChecks`: the last offboard_control_mode is
    /// recent). Its documentation asks for a 2 Hz stream, which the loss
    /// failsafe enforces from then on; one setpoint before the mode switch
    /// is what MAVSDK's `set_…(); start()` sends, and PX4 takes it.
    pub(super) fn stream_active(&self, now: f64) -> bool {
        self.target_times.back().is_some_and(|&t| now - t <= self.config.vehicle.offboard_loss_timeout)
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

    #[test]
    fn an_acceleration_alone_is_an_acceleration_target() {
        let (o, lim) = (Vector2::zeros(), VehicleSettings::default());
        // MAVSDK's set_acceleration_ned: position and velocity ignored
        let mut s = sp(0b0000_1100_0011_1111, f32::NAN, f32::NAN);
        (s.afx, s.afy, s.afz) = (1.0, 0.0, -0.5);
        assert_eq!(parse_target(&s, o, o, &lim).unwrap().target, Target::Acceleration(Vector2::new(1.0, 0.5)));
        s.afy = 2.0;
        assert_eq!(parse_target(&s, o, o, &lim), Err(Refusal::OffPlane));
    }

    #[test]
    fn a_global_setpoint_is_the_local_one_it_means() {
        let geo = crate::vehicle::mission::Geo { heading_deg: 90.0, ..Default::default() };
        // 10 m east (along the plane, heading east), 5 m above home at 2 m
        let (lat, lon) = geo.lat_lon(0.0, 10.0);
        let g = SET_POSITION_TARGET_GLOBAL_INT_DATA {
            lat_int: lat,
            lon_int: lon,
            alt: 5.0,
            vx: 0.0,
            vy: 1.0,
            type_mask: PositionTargetTypemask::from_bits_truncate(2552),
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ..Default::default()
        };
        let l = local_of_global(&g, &geo, 2.0).unwrap();
        // (degE7 is 1.1 cm of latitude, 0.75 cm of longitude here)
        assert!((l.x - 10.0).abs() < 1e-2 && l.y.abs() < 1e-2 && (l.z + 7.0).abs() < 1e-6, "{l:?}");
        assert!((l.vx - 1.0).abs() < 1e-6 && l.vy.abs() < 1e-6, "east velocity is along the plane");
        let amsl = SET_POSITION_TARGET_GLOBAL_INT_DATA {
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_INT,
            alt: geo.alt as f32 + 3.0,
            ..g
        };
        assert!((local_of_global(&amsl, &geo, 2.0).unwrap().z + 3.0).abs() < 1e-3);
        // north of a plane heading east: off it, refused as a local one would be
        let (lat, lon) = geo.lat_lon(5.0, 10.0);
        let off = local_of_global(&SET_POSITION_TARGET_GLOBAL_INT_DATA { lat_int: lat, lon_int: lon, ..g }, &geo, 2.0);
        let lim = VehicleSettings::default();
        assert_eq!(parse_target(&off.unwrap(), Vector2::zeros(), Vector2::zeros(), &lim), Err(Refusal::OffPlane));
        let body = SET_POSITION_TARGET_GLOBAL_INT_DATA { coordinate_frame: MavFrame::MAV_FRAME_BODY_FRD, ..g };
        assert_eq!(local_of_global(&body, &geo, 2.0), Err(Refusal::Frame(MavFrame::MAV_FRAME_BODY_FRD)));
    }

    #[test]
    fn a_yaw_other_than_the_planes_is_noticed() {
        let mut s = sp(2552, 1.0, -1.0); // 2552: yaw used, yaw rate ignored
        s.yaw = 0.0;
        assert!(!yaw_ignored(&s, 0.0));
        s.yaw = std::f32::consts::FRAC_PI_2;
        assert!(yaw_ignored(&s, 0.0) && !yaw_ignored(&s, 90.0));
        s.type_mask = PositionTargetTypemask::from_bits_truncate(2552 | 1024); // yaw ignored
        assert!(!yaw_ignored(&s, 0.0));
        assert!((angle_off(359.0, 1.0) - 2.0).abs() < 1e-9);
    }

    fn att(mask: u8, pitch_deg: f64, roll_deg: f64, thrust: f32) -> SET_ATTITUDE_TARGET_DATA {
        let (p, r) = (pitch_deg.to_radians() / 2.0, roll_deg.to_radians() / 2.0);
        // q = q_roll ⊗ q_pitch (yaw 0)
        let (cp, sp, cr, sr) = (p.cos(), p.sin(), r.cos(), r.sin());
        SET_ATTITUDE_TARGET_DATA {
            q: [(cr * cp) as f32, (sr * cp) as f32, (cr * sp) as f32, (-sr * sp) as f32],
            thrust,
            type_mask: AttitudeTargetTypemask::from_bits_truncate(mask),
            ..Default::default()
        }
    }

    #[test]
    fn attitude_setpoints_give_pitch_and_thrust_and_refuse_roll() {
        // MAVSDK set_attitude: body rates ignored (7)
        let a = parse_attitude(&att(7, -10.0, 0.0, 0.6), 0.0).unwrap();
        assert!(
            (a.pitch.unwrap() + 10f64.to_radians()).abs() < 1e-6 && a.pitch_rate.is_none() && a.thrust == 0.6f32 as f64
        );
        assert_eq!(parse_attitude(&att(7, 0.0, 10.0, 0.5), 0.0), Err(Refusal::Roll));
        assert_eq!(parse_attitude(&att(7, 0.0, 0.0, 1.5), 0.0), Err(Refusal::OutOfRange));
        assert_eq!(parse_attitude(&att(7, 0.0, 0.0, f32::NAN), 0.0), Err(Refusal::NotFinite));
        // MAVSDK set_attitude_rate: the attitude ignored (128)
        let mut r = att(128, 0.0, 0.0, 0.5);
        (r.body_pitch_rate, r.body_roll_rate) = (0.2, 0.0);
        let a = parse_attitude(&r, 0.0).unwrap();
        assert_eq!((a.pitch, a.pitch_rate), (None, Some(0.2f32 as f64)));
        r.body_roll_rate = 0.5;
        assert_eq!(parse_attitude(&r, 0.0), Err(Refusal::Roll));
        assert_eq!(parse_attitude(&att(128 | 7, 0.0, 0.0, 0.5), 0.0), Err(Refusal::NothingToFollow));
        // a rate alone turns from the pitch it started at, up to the tilt limit
        let t = AttitudeTarget { sp: a_rate(0.2), t0: 1.0, theta0: 0.1 };
        let q = t.request(2.0, 0.5, 20.0);
        assert!((q.theta - (0.1 - 0.2)).abs() < 1e-9 && (q.omega + 0.2).abs() < 1e-9 && q.thrust == 10.0);
        let q = t.request(10.0, 0.5, 20.0);
        assert!((q.theta + 0.5).abs() < 1e-9 && q.omega == 0.0, "held at the tilt limit: {q:?}");
    }

    fn a_rate(q: f64) -> AttitudeSetpoint {
        AttitudeSetpoint { pitch: None, pitch_rate: Some(q), thrust: 0.5, yaw_ignored: false }
    }
}
