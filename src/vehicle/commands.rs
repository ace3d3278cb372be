//! COMMAND_LONG and COMMAND_INT: parsed into a [`VehicleCommand`] (pure,
//! refusing malformed parameters with the result PX4 gives), then applied;
//! modes and arming, which other paths (SET_MODE, failsafes, mission logic)
//! share.

use super::{guidance, mission_exec, Dest, Mode, Out, PeerId, Vehicle};
use crate::control::estimator::FilterState;
use mavlink::dialects::common::*;
use nalgebra::Vector2;

/// AUTO.RTL descends on a path to this height above home (m), then lands at
/// MPC_LAND_SPEED.
pub const RTL_LAND_HEIGHT: f64 = 2.0;

/// PX4's magic number in ARM_DISARM's param2 that forces a disarm in flight.
pub const FORCE_DISARM: f32 = 21196.0;

/// A command the vehicle understands, with its parameters checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VehicleCommand {
    Arm {
        arm: bool,
        force: bool,
    },
    SetMode(Mode),
    /// NAV_TAKEOFF; param7 the altitude to climb to, AMSL (m), as
    /// QGroundControl sends it (home's AMSL + the height); NaN:
    /// MIS_TAKEOFF_ALT above home.
    Takeoff {
        altitude_amsl: Option<f64>,
    },
    Land,
    /// NAV_RETURN_TO_LAUNCH: AUTO.RTL.
    ReturnToLaunch,
    /// DO_REPOSITION: fly to a geodetic point (NaN fields: where it is) and
    /// hold there, at `speed` (m/s) when given.
    Reposition {
        speed: Option<f64>,
        lat_e7: Option<i32>,
        lon_e7: Option<i32>,
        alt_amsl: Option<f64>,
    },
    SetMessageInterval {
        id: u32,
        interval_us: f32,
    },
    RequestMessage {
        id: u32,
    },
    /// MISSION_START from item `first` when given.
    MissionStart {
        first: Option<u16>,
    },
    /// DO_SET_HOME: here, or at a geodetic point.
    SetHome(HomeAt),
    SetMissionCurrent(u16),
    GetHomePosition,
    /// DO_CHANGE_SPEED: the cruise speed along paths (m/s), `None`: back
    /// to the default (param2 −2). The planar path has one speed limit, so
    /// every speed type (param1 0–3) sets it.
    ChangeSpeed(Option<f64>),
    /// DO_CHANGE_SPEED with param2 −1: no change.
    KeepSpeed,
    /// DO_FLIGHTTERMINATION with param1 ≥ 0.5: motors off at once, and no
    /// arming until a reboot (PX4's lockdown).
    Terminate,
    /// DO_FLIGHTTERMINATION with param1 < 0.5.
    TerminateOff,
    /// PREFLIGHT_REBOOT_SHUTDOWN param1 1 (reboot) or 2 (shutdown).
    Reboot,
    Shutdown,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HomeAt {
    Here,
    Point { lat: f64, lon: f64, alt: f64 },
}

/// Parse a command's seven parameters (COMMAND_INT's x, y as degE7 in
/// `xy`). Err is the COMMAND_ACK result: UNSUPPORTED for what the vehicle
/// does not do, DENIED for parameters it cannot take.
pub fn parse(cmd: MavCmd, p: [f32; 7], xy: Option<(i32, i32)>) -> Result<VehicleCommand, MavResult> {
    use MavCmd::*;
    use MavResult::*;
    use VehicleCommand as C;
    if p.iter().take(4).any(|v| v.is_infinite()) {
        return Err(MAV_RESULT_DENIED);
    }
    let index = |v: f32| if v.is_finite() && v >= 0.0 { Ok(v as u32) } else { Err(MAV_RESULT_DENIED) };
    Ok(match cmd {
        MAV_CMD_COMPONENT_ARM_DISARM => {
            if !p[0].is_finite() {
                return Err(MAV_RESULT_DENIED);
            }
            C::Arm { arm: p[0] >= 0.5, force: p[1] == FORCE_DISARM }
        }
        MAV_CMD_DO_SET_MODE => {
            // param1 must have MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: PX4 modes are custom modes.
            if !(p[1].is_finite() && p[2].is_finite()) || (p[0] as u32) & 1 == 0 {
                return Err(MAV_RESULT_UNSUPPORTED);
            }
            C::SetMode(Mode::from_px4(p[1] as u32, p[2] as u32).ok_or(MAV_RESULT_UNSUPPORTED)?)
        }
        MAV_CMD_NAV_TAKEOFF => {
            if p[6].is_infinite() {
                return Err(MAV_RESULT_DENIED);
            }
            C::Takeoff { altitude_amsl: p[6].is_finite().then_some(p[6] as f64) }
        }
        MAV_CMD_NAV_LAND => C::Land,
        MAV_CMD_NAV_RETURN_TO_LAUNCH => C::ReturnToLaunch,
        MAV_CMD_DO_REPOSITION => {
            let (lat, lon) = match xy {
                // COMMAND_INT: degE7 (INT32_MAX: unchanged)
                Some((x, y)) => ((x != i32::MAX).then_some(x), (y != i32::MAX).then_some(y)),
                None => {
                    let e7 = |v: f32| (v.is_finite() && v.abs() <= 180.0).then(|| (v as f64 * 1e7).round() as i32);
                    if p[4].is_finite() && p[4].abs() > 90.0 || p[5].is_finite() && p[5].abs() > 180.0 {
                        return Err(MAV_RESULT_DENIED);
                    }
                    (e7(p[4]), e7(p[5]))
                }
            };
            if lat.is_some_and(|l| l.unsigned_abs() > 900_000_000)
                || lon.is_some_and(|l| l.unsigned_abs() > 1_800_000_000)
            {
                return Err(MAV_RESULT_DENIED);
            }
            let speed = (p[0].is_finite() && p[0] > 0.0).then_some(p[0] as f64);
            C::Reposition { speed, lat_e7: lat, lon_e7: lon, alt_amsl: p[6].is_finite().then_some(p[6] as f64) }
        }
        MAV_CMD_DO_CHANGE_SPEED => {
            if !(p[0].is_finite() && (0.0..=3.0).contains(&p[0]) && p[1].is_finite()) {
                return Err(MAV_RESULT_DENIED);
            }
            match p[1] {
                v if v == -1.0 => C::KeepSpeed,
                v if v == -2.0 => C::ChangeSpeed(None),
                v if v > 0.0 => C::ChangeSpeed(Some(v as f64)),
                _ => return Err(MAV_RESULT_DENIED),
            }
        }
        MAV_CMD_SET_MESSAGE_INTERVAL => {
            if !p[1].is_finite() {
                return Err(MAV_RESULT_DENIED);
            }
            C::SetMessageInterval { id: index(p[0])?, interval_us: p[1] }
        }
        MAV_CMD_REQUEST_MESSAGE => C::RequestMessage { id: index(p[0])? },
        MAV_CMD_MISSION_START => C::MissionStart { first: index(p[0]).ok().map(|i| i.min(u16::MAX as u32) as u16) },
        MAV_CMD_DO_SET_HOME => {
            if p[0] >= 0.5 {
                C::SetHome(HomeAt::Here)
            } else {
                let (lat, lon) = match xy {
                    Some((x, y)) => (x as f64 * 1e-7, y as f64 * 1e-7),
                    None => (p[4] as f64, p[5] as f64),
                };
                let alt = p[6] as f64;
                if !(lat.is_finite() && lon.is_finite() && lat.abs() <= 90.0 && lon.abs() <= 180.0 && alt.is_finite()) {
                    return Err(MAV_RESULT_DENIED);
                }
                C::SetHome(HomeAt::Point { lat, lon, alt })
            }
        }
        MAV_CMD_DO_SET_MISSION_CURRENT => C::SetMissionCurrent(index(p[0])?.min(u16::MAX as u32) as u16),
        MAV_CMD_GET_HOME_POSITION => C::GetHomePosition,
        MAV_CMD_DO_FLIGHTTERMINATION if p[0].is_finite() => {
            if p[0] >= 0.5 {
                C::Terminate
            } else {
                C::TerminateOff
            }
        }
        MAV_CMD_DO_FLIGHTTERMINATION => return Err(MAV_RESULT_DENIED),
        // param1 1: reboot, 2: shutdown the autopilot; 0 (nothing for the
        // autopilot: param2 is for an onboard computer) and 3 (bootloader)
        // are not this vehicle's
        MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN if p[0] == 1.0 => C::Reboot,
        MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN if p[0] == 2.0 => C::Shutdown,
        MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN => return Err(MAV_RESULT_UNSUPPORTED),
        _ => return Err(MAV_RESULT_UNSUPPORTED),
    })
}

fn result(r: Result<(), MavResult>) -> MavResult {
    r.err().unwrap_or(MavResult::MAV_RESULT_ACCEPTED)
}

impl Vehicle {
    /// Parse and apply a command; the result for its COMMAND_ACK. Replies
    /// other than the ACK go to `out`.
    pub(super) fn command(
        &mut self,
        cmd: MavCmd,
        p: [f32; 7],
        xy: Option<(i32, i32)>,
        peer: PeerId,
        out: &mut Vec<Out>,
        now: f64,
    ) -> MavResult {
        use MavResult::*;
        use VehicleCommand as C;
        let c = match parse(cmd, p, xy) {
            Ok(c) => c,
            Err(r) => return r,
        };
        match c {
            C::Arm { arm, force } => self.arm(arm, force, now),
            C::SetMode(m) => result(self.set_mode(m, now)),
            C::Takeoff { altitude_amsl } => {
                // this takeoff's height above home; MIS_TAKEOFF_ALT itself stays as it is
                let home_amsl = self.geo().alt + self.home.y;
                let height = altitude_amsl.map(|a| a - home_amsl);
                if let Some(h) = height {
                    if !(h > 0.5 && h < 1000.0) {
                        let text = format!(
                            "Takeoff refused: param7 is AMSL; {:.1} m is {h:.1} m from home ({home_amsl:.1} m AMSL)",
                            altitude_amsl.unwrap_or(f64::NAN)
                        );
                        self.say(MavSeverity::MAV_SEVERITY_WARNING, &text);
                        return MAV_RESULT_DENIED;
                    }
                }
                self.takeoff_request = height;
                let r = result(self.set_mode(Mode::Takeoff, now));
                self.takeoff_request = None;
                r
            }
            C::Land => result(self.set_mode(Mode::Land, now)),
            C::ReturnToLaunch => result(self.set_mode(Mode::Rtl, now)),
            C::Reposition { speed, lat_e7, lon_e7, alt_amsl } => {
                let r = self.reposition(speed, lat_e7, lon_e7, alt_amsl, now);
                let heading = self.config.vehicle.plane_heading_deg;
                if r == MAV_RESULT_ACCEPTED && super::offboard::yaw_off_plane(p[3], heading) {
                    self.say(
                        MavSeverity::MAV_SEVERITY_INFO,
                        "Reposition yaw ignored: this vehicle faces MIS_PLANE_HDG",
                    );
                }
                r
            }
            C::SetMessageInterval { id, interval_us } => {
                if self.set_interval(peer, id, interval_us, now) {
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_UNSUPPORTED
                }
            }
            C::RequestMessage { id } => match self.message(id) {
                Some(m) => {
                    out.push(Out { dest: Dest::Peer(peer), msg: m });
                    MAV_RESULT_ACCEPTED
                }
                None => MAV_RESULT_UNSUPPORTED,
            },
            C::MissionStart { first } => {
                if let Some(i) = first.filter(|&i| (i as usize) < self.mission.plan().len()) {
                    self.mission.set_current(i);
                }
                result(self.set_mode(Mode::Mission, now))
            }
            C::SetHome(at) => {
                match at {
                    // home moves to the current position in the plane
                    HomeAt::Here => self.home = Vector2::new(self.position().x, self.home.y),
                    HomeAt::Point { lat, lon, alt } => {
                        let mut c = self.config;
                        c.vehicle.home_lat = lat;
                        c.vehicle.home_lon = lon;
                        c.vehicle.home_alt = alt;
                        self.apply_config(c, self.cfg);
                    }
                }
                out.push(Out { dest: Dest::AllGcs, msg: self.home_position() });
                MAV_RESULT_ACCEPTED
            }
            C::SetMissionCurrent(seq) => {
                if self.mission.set_current(seq) {
                    out.push(Out { dest: Dest::AllGcs, msg: self.mission_current() });
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_DENIED
                }
            }
            C::GetHomePosition => {
                out.push(Out { dest: Dest::Peer(peer), msg: self.home_position() });
                MAV_RESULT_ACCEPTED
            }
            C::KeepSpeed => MAV_RESULT_ACCEPTED,
            C::ChangeSpeed(v) => self.change_speed(v),
            C::Terminate => {
                self.terminate();
                MAV_RESULT_ACCEPTED
            }
            C::TerminateOff if self.terminated => {
                self.say(MavSeverity::MAV_SEVERITY_WARNING, "Flight termination holds until reboot");
                MAV_RESULT_DENIED
            }
            C::TerminateOff => MAV_RESULT_ACCEPTED,
            C::Reboot | C::Shutdown if self.armed => {
                self.say(MavSeverity::MAV_SEVERITY_WARNING, "Reboot and shutdown refused: armed");
                MAV_RESULT_DENIED
            }
            C::Reboot => {
                self.reboot(now);
                MAV_RESULT_ACCEPTED
            }
            C::Shutdown => {
                self.say(MavSeverity::MAV_SEVERITY_NOTICE, "Shutting down");
                self.shutdown_requested = true;
                MAV_RESULT_ACCEPTED
            }
        }
    }

    /// DO_CHANGE_SPEED: the cruise speed of paths from now on (reposition,
    /// mission legs, the rest of a path in flight), at most MPC_XY_VEL_MAX's
    /// path limit; `None`: back to that limit.
    fn change_speed(&mut self, v: Option<f64>) -> MavResult {
        let max = self.guidance.limits.speed_max;
        self.cruise_speed = v.map(|v| v.min(max));
        if let Some(e) = self.exec.as_mut() {
            e.set_speed(self.cruise_speed);
        }
        let speed = self.cruise_speed.unwrap_or(max);
        if self.armed && matches!(self.mode, Mode::Hold | Mode::Mission) && !self.guidance.settled() {
            if let Some(goal) = self.guidance.goal() {
                let t = self.plant_time();
                self.guidance.at(t);
                self.guidance.go_to_with_speed(goal, t, speed);
            }
        }
        self.say(MavSeverity::MAV_SEVERITY_INFO, &format!("Cruise speed {speed:.1} m/s"));
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// DO_REPOSITION (MAVSDK's goto_location): the point on the plane, then
    /// hold there. Off the plane by more than MIS_PLANE_TOL: DENIED, as for
    /// any place this vehicle cannot reach.
    fn reposition(
        &mut self,
        speed: Option<f64>,
        lat_e7: Option<i32>,
        lon_e7: Option<i32>,
        alt_amsl: Option<f64>,
        now: f64,
    ) -> MavResult {
        if !self.armed {
            self.say(MavSeverity::MAV_SEVERITY_WARNING, "Reposition refused: not armed");
            return MavResult::MAV_RESULT_DENIED;
        }
        let geo = self.geo();
        let here = self.position();
        let (here_lat, here_lon) = {
            let (s, c) = geo.heading_deg.to_radians().sin_cos();
            geo.lat_lon(here.x * c, here.x * s)
        };
        let (n, e) = geo.north_east(lat_e7.unwrap_or(here_lat), lon_e7.unwrap_or(here_lon));
        let (x, off) = geo.in_plane(n, e);
        if off.abs() > geo.plane_tolerance {
            self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("Reposition refused: {off:.1} m off the plane"));
            return MavResult::MAV_RESULT_DENIED;
        }
        let y = alt_amsl.map_or(here.y, |a| a - geo.alt);
        if !(x.is_finite() && y.is_finite())
            || (Vector2::new(x, y) - self.home).norm() > self.config.vehicle.target_distance_max
        {
            return MavResult::MAV_RESULT_DENIED;
        }
        if let Err(r) = self.set_mode(Mode::Hold, now) {
            return r;
        }
        let t = self.plant_time();
        self.guidance.at(t);
        let speed = speed.or(self.cruise_speed).unwrap_or(self.guidance.limits.speed_max);
        self.guidance.go_to_with_speed(Vector2::new(x, y), t, speed);
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// Enter `mode`, or say why not (the COMMAND_ACK result).
    pub(super) fn set_mode(&mut self, mode: Mode, now: f64) -> Result<(), MavResult> {
        match mode {
            Mode::Offboard => {
                if !self.stream_active(now) || (self.offboard_target.is_none() && self.att_target.is_none()) {
                    self.say(MavSeverity::MAV_SEVERITY_WARNING, "Offboard refused: no target within COM_OF_LOSS_T");
                    return Err(MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
                }
                // an attitude rate turns from the pitch at the switch
                let (t_now, theta) = (self.plant_time(), self.plant.map_or(0.0, |p| p.x[2]));
                if let Some(a) = self.att_target.as_mut() {
                    (a.t0, a.theta0) = (t_now, theta);
                }
                let position = self.offboard_target.as_ref().filter(|_| self.att_target.is_none());
                if let Some((tg, ms)) = position.map(|t| (t.target, t.echo.time_boot_ms)) {
                    let t = self.target_time(ms);
                    self.guidance.set(tg, t);
                }
            }
            Mode::Hold => {
                // Brake smoothly from the current reference and hold.
                let t = self.plant_time();
                self.guidance.at(t);
                self.guidance.stop(t);
            }
            Mode::Takeoff => {
                if !self.armed {
                    return Err(MavResult::MAV_RESULT_DENIED);
                }
                let t = self.plant_time();
                let p = self.guidance.at(t).p;
                let height = self.takeoff_request.unwrap_or(self.config.vehicle.takeoff_altitude);
                let goal = Vector2::new(p.x, self.home.y + height);
                self.guidance.go_to_with_speed(goal, t, self.config.vehicle.takeoff_speed);
            }
            Mode::Mission => {
                if !self.armed {
                    self.say(MavSeverity::MAV_SEVERITY_WARNING, "Mission refused: not armed");
                    return Err(MavResult::MAV_RESULT_DENIED);
                }
                if self.mission.plan().is_empty() {
                    self.say(MavSeverity::MAV_SEVERITY_WARNING, "Mission refused: no mission");
                    return Err(MavResult::MAV_RESULT_DENIED);
                }
                self.exec = Some(mission_exec::Executor::start(self.mission.plan().len(), self.mission.current()));
                self.exec_version = self.mission.version;
            }
            Mode::Rtl => {
                if !self.armed {
                    return Err(MavResult::MAV_RESULT_DENIED);
                }
                // Up first (from where a smooth stop ends), across to above
                // home, down to RTL_LAND_HEIGHT, then the landing; the legs
                // are paths within the path limits (REF_SPEED_MAX, …).
                let t = self.plant_time();
                let p = self.guidance.at(t).p;
                let alt = p.y.max(self.home.y + self.config.vehicle.rtl_return_alt);
                let low = self.home.y + RTL_LAND_HEIGHT;
                self.rtl.clear();
                self.rtl.push(Vector2::new(self.home.x, low.min(alt)));
                self.rtl.push(Vector2::new(self.home.x, alt));
                self.guidance.go_to_with_speed(Vector2::new(p.x, alt), t, self.guidance.limits.speed_max);
            }
            Mode::Land => {
                // Where a smooth stop from the current reference ends, then
                // straight down to a little below the ground so that the
                // vehicle settles on it.
                let t = self.plant_time();
                let r = self.guidance.at(t);
                let stop = crate::reference::Brake::new(
                    r.p,
                    r.v,
                    t,
                    self.guidance.limits.accel_max * guidance::BRAKE_FRACTION,
                );
                let x = if r.v.norm() > guidance::MOVING { stop.end_point().x } else { r.p.x };
                self.land_at(x, t);
            }
        }
        if self.mode != mode {
            self.say(MavSeverity::MAV_SEVERITY_INFO, format!("Mode {}", mode.name()));
        }
        if mode != Mode::Mission {
            self.exec = None;
        }
        if mode != Mode::Rtl {
            self.rtl.clear();
        }
        if mode != Mode::Offboard {
            self.att_target = None;
        }
        self.mode = mode;
        Ok(())
    }

    /// PREFLIGHT_REBOOT_SHUTDOWN 1, disarmed: the vehicle starts over as a
    /// PX4 does after a reboot. What a PX4 keeps on its SD card stays (the
    /// parameters, the plan, the fence and rally points); the rest (the
    /// termination lockdown, mode, home, stream rates, the estimator, the
    /// offboard stream, the cruise speed) is as at start.
    /// Flight termination (MAV_CMD_DO_FLIGHTTERMINATION, or PX4's last
    /// failsafe fallback): motors off and disarmed, latched until reboot.
    pub(super) fn terminate(&mut self) {
        if !self.terminated {
            self.terminated = true;
            self.armed = false;
            self.exec = None;
            self.mode = Mode::Hold;
            self.say(MavSeverity::MAV_SEVERITY_EMERGENCY, "Flight termination: motors off until reboot");
        }
    }

    pub(super) fn reboot(&mut self, now: f64) {
        let keep = (
            self.mission.clone(),
            self.fence_proto.clone(),
            self.rally.clone(),
            self.fence.clone(),
            self.plant,
            self.unix_time_at_start,
            self.flights,
        );
        let fresh = Vehicle::new(self.config, self.cfg, self.solver);
        *self = fresh;
        (self.mission, self.fence_proto, self.rally, self.fence, self.plant, self.unix_time_at_start, self.flights) =
            keep;
        self.apply_fence(self.mode);
        self.wall_now = now;
        self.say(MavSeverity::MAV_SEVERITY_NOTICE, "Rebooted");
    }

    pub(super) fn arm(&mut self, arm: bool, force: bool, now: f64) -> MavResult {
        if arm {
            if self.armed {
                return MavResult::MAV_RESULT_ACCEPTED;
            }
            if self.terminated {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Arming denied: flight terminated, reboot first");
                return MavResult::MAV_RESULT_DENIED;
            }
            if !self.plant_fresh(now) {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Arming denied: no fresh plant state");
                return MavResult::MAV_RESULT_DENIED;
            }
            if let Err(why) = self.nav_prearm() {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, why);
                return MavResult::MAV_RESULT_DENIED;
            }
            let p = self.position();
            self.home = Vector2::new(p.x, p.y);
            self.guidance.hold_at(p);
            self.estimator = FilterState::default();
            let t = self.plant_time();
            self.idle_on_ground = self.at_rest_since.is_some_and(|t0| t - t0 >= super::GROUND_REST_S);
            self.ground_idle = false;
            self.armed = true;
            self.mode = Mode::Hold;
            self.landed_since = None;
            self.armed_at = Some(self.plant_time());
            self.took_off_at = None;
            self.flights += 1;
            self.say(MavSeverity::MAV_SEVERITY_INFO, "Armed");
        } else {
            if !self.armed {
                return MavResult::MAV_RESULT_ACCEPTED;
            }
            let airborne = self.position().y > self.home.y + 0.2;
            if airborne && !force {
                self.say(MavSeverity::MAV_SEVERITY_WARNING, "Disarm refused in flight (param2 21196 forces)");
                return MavResult::MAV_RESULT_DENIED;
            }
            self.armed = false;
            self.say(MavSeverity::MAV_SEVERITY_INFO, "Disarmed");
        }
        MavResult::MAV_RESULT_ACCEPTED
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const Z: [f32; 7] = [0.0; 7];

    fn with(i: usize, v: f32) -> [f32; 7] {
        let mut p = Z;
        p[i] = v;
        p
    }

    #[test]
    fn commands_parse_as_px4_reads_them() {
        use MavCmd::*;
        assert_eq!(
            parse(MAV_CMD_COMPONENT_ARM_DISARM, [0.0, FORCE_DISARM, 0.0, 0.0, 0.0, 0.0, 0.0], None),
            Ok(VehicleCommand::Arm { arm: false, force: true })
        );
        assert_eq!(
            parse(MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0], None),
            Ok(VehicleCommand::SetMode(Mode::Offboard))
        );
        // base mode without the custom-mode flag, or an unknown PX4 mode
        assert_eq!(
            parse(MAV_CMD_DO_SET_MODE, [0.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0], None),
            Err(MavResult::MAV_RESULT_UNSUPPORTED)
        );
        assert_eq!(
            parse(MAV_CMD_DO_SET_MODE, [1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0], None),
            Err(MavResult::MAV_RESULT_UNSUPPORTED)
        );
        assert_eq!(
            parse(MAV_CMD_NAV_TAKEOFF, with(6, 495.5), None),
            Ok(VehicleCommand::Takeoff { altitude_amsl: Some(495.5) })
        );
        assert_eq!(
            parse(MAV_CMD_NAV_TAKEOFF, with(6, f32::NAN), None),
            Ok(VehicleCommand::Takeoff { altitude_amsl: None })
        );
        assert_eq!(parse(MAV_CMD_NAV_TAKEOFF, with(6, f32::INFINITY), None), Err(MavResult::MAV_RESULT_DENIED));
        assert_eq!(
            parse(MAV_CMD_DO_SET_HOME, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 488.0], Some((473_977_420, 85_455_940))),
            Ok(VehicleCommand::SetHome(HomeAt::Point { lat: 47.397742, lon: 8.545594, alt: 488.0 }))
        );
        assert_eq!(parse(MAV_CMD_DO_SET_HOME, with(4, 91.0), None), Err(MavResult::MAV_RESULT_DENIED));
        assert_eq!(parse(MAV_CMD_DO_FLIGHTTERMINATION, Z, None), Ok(VehicleCommand::TerminateOff));
        assert_eq!(parse(MAV_CMD_DO_FLIGHTTERMINATION, with(0, 1.0), None), Ok(VehicleCommand::Terminate));
        assert_eq!(parse(MAV_CMD_DO_FLIGHTTERMINATION, with(0, f32::NAN), None), Err(MavResult::MAV_RESULT_DENIED));
        assert_eq!(parse(MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, with(0, 1.0), None), Ok(VehicleCommand::Reboot));
        assert_eq!(parse(MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, with(0, 2.0), None), Ok(VehicleCommand::Shutdown));
        assert_eq!(parse(MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, Z, None), Err(MavResult::MAV_RESULT_UNSUPPORTED));
        assert_eq!(parse(MAV_CMD_DO_SET_RELAY, Z, None), Err(MavResult::MAV_RESULT_UNSUPPORTED));
    }

    #[test]
    fn malformed_parameters_are_denied_not_guessed() {
        use MavCmd::*;
        for cmd in [MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE] {
            assert_eq!(parse(cmd, with(0, f32::NAN), None), Err(MavResult::MAV_RESULT_DENIED), "{cmd:?}");
            assert_eq!(parse(cmd, with(0, f32::INFINITY), None), Err(MavResult::MAV_RESULT_DENIED), "{cmd:?}");
        }
        assert_eq!(parse(MAV_CMD_DO_SET_MISSION_CURRENT, with(0, -1.0), None), Err(MavResult::MAV_RESULT_DENIED));
        assert_eq!(
            parse(MAV_CMD_MISSION_START, with(0, f32::NAN), None),
            Ok(VehicleCommand::MissionStart { first: None })
        );
    }
}
