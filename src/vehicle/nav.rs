//! The vehicle on a PX4 simulator's sensors (issue 23): HIL_SENSOR and
//! HIL_GPS decoded ([`planar_sim::px4sim::imu_of`], [`gnss_of`]), checked,
//! and fused by the navigation filter ([`crate::control::nav`]); its
//! estimate is the state the controller flies and the telemetry reports.
//! Also the filter's health as PX4 reports it: ESTIMATOR_STATUS, the GPS
//! bit of SYS_STATUS (MAVSDK's `is_global_position_ok`, and through it
//! `is_local_position_ok`), and the pre-arm check.
//!
//! [`gnss_of`]: planar_sim::px4sim::gnss_of

use super::{Mode, NavSource, Out, StateSource, Vehicle};
use crate::control::nav::{flags, GnssFix, ImuSample, NavEvent, NavFilter};
use mavlink::dialects::common::*;
use planar_sim::{px4sim, Input, State};

/// HIL_SENSOR `fields_updated` bits of the barometer (abs_pressure, pressure_alt).
const BARO_BITS: u32 = (1 << 9) | (1 << 11);

/// A sensor refusal or a filter event of one kind is said at most once
/// in this much plant time (s); the counts are in ESTIMATOR_STATUS and the log.
const NOTE_EVERY: f64 = 1.0;

/// The vehicle's side of the sensor path.
#[derive(Debug, Clone, Default)]
pub(super) struct NavState {
    /// The global origin was taken from the simulator's first GNSS fix.
    origin_set: bool,
    /// Plant time (s) a note of each kind was last said: IMU refused,
    /// GNSS refused, filter event.
    last_note: [Option<f64>; 3],
    /// The simulator's ground truth (HIL_STATE_QUATERNION) at its time,
    /// when the filter is flown: logged and scored, never flown.
    pub truth: Option<(u64, State)>,
    /// The last IMU sample's time (µs): a GNSS fix is stamped with it
    /// when received (its own time is when it was measured).
    last_imu_usec: Option<u64>,
    /// Plant time (s) the horizontal position became invalid, and whether
    /// the position-loss failsafe has acted on it.
    invalid_since: Option<f64>,
    failsafe: bool,
    /// The filter reset its position or height since the last control step.
    moved: bool,
    /// The IMU's health (stale, timed out), as PX4's sensor voting judges it.
    imu: crate::control::nav::ImuCheck,
}

impl Vehicle {
    /// The last IMU sample's time (µs), once one was taken.
    pub(super) fn nav_state_last_imu(&self) -> Option<u64> {
        self.nav_state.last_imu_usec
    }

    /// Whether HIL_SENSOR and HIL_GPS are flown (else, on PX4's simulator
    /// API, they are only heard).
    pub(super) fn flies_from_sensors(&self) -> bool {
        match self.cfg.nav {
            NavSource::Sensors => true,
            NavSource::Auto => matches!(self.state_source, StateSource::None | StateSource::Sensors),
            NavSource::Odometry | NavSource::Truth => false,
        }
    }

    fn note(&mut self, kind: usize, sev: MavSeverity, text: String) {
        let t = self.plant_time();
        if self.nav_state.last_note[kind].is_none_or(|last| t - last >= NOTE_EVERY || t < last) {
            self.nav_state.last_note[kind] = Some(t);
            self.say(sev, text);
        }
    }

    /// What the filter said since the last call, as STATUSTEXTs (rate-limited).
    fn nav_events(&mut self) {
        while let Some(e) = self.nav.take_event() {
            let sev = match e {
                NavEvent::Reset { .. } => MavSeverity::MAV_SEVERITY_WARNING,
                NavEvent::Rejected { .. } => MavSeverity::MAV_SEVERITY_WARNING,
                NavEvent::Input(_) => MavSeverity::MAV_SEVERITY_ERROR,
                NavEvent::Dropped(_) => MavSeverity::MAV_SEVERITY_WARNING,
            };
            // a reset is always said: it moves the estimate. As PX4's
            // position controller does with the estimator's reset deltas,
            // the vehicle does not chase the jump: holding or landing, it
            // plans again from the new estimate.
            if let NavEvent::Reset { what } = e {
                self.say(sev, e.to_string());
                self.nav_state.moved |= what.starts_with("position") || what.starts_with("height");
            } else {
                self.note(2, sev, e.to_string());
            }
        }
    }

    /// HIL_SENSOR when the filter is flown: the IMU sample (and the
    /// barometer when its bits are set) into the filter, then one control
    /// step on its estimate, answered at the sample's time. A refused
    /// sample is said and answered with the last input (a lockstep
    /// simulator waits for every answer); before the filter has an
    /// estimate the answer is zero.
    pub(super) fn on_hil_sensor(&mut self, s: &HIL_SENSOR_DATA, now: f64) -> Vec<Out> {
        let decoded = px4sim::imu_of(s);
        if self.state_source == StateSource::Sensors || decoded.is_ok() {
            let reading = decoded.as_ref().ok().map(|_| ([s.xgyro, s.ygyro, s.zgyro], [s.xacc, s.yacc, s.zacc]));
            let in_air = self.armed && self.landed_state() != MavLandedState::MAV_LANDED_STATE_ON_GROUND;
            if let Some(change) = self.nav_state.imu.observe(s.time_usec, reading, in_air) {
                self.imu_failsafe(change);
            }
        }
        if self.terminated {
            // motors off until reboot; the simulator still steps
            let mut out = vec![self.setpoint(Input::ZERO, s.time_usec)];
            out.extend(self.drain_status());
            return out;
        }
        let imu = match decoded {
            Ok(i) => i,
            // `auto` and no state yet: a HIL_SENSOR without an IMU is not flown
            Err(_) if self.cfg.nav == NavSource::Auto && self.state_source == StateSource::None => {
                return vec![self.setpoint(Input::ZERO, s.time_usec)];
            }
            Err(e) => {
                self.note(0, MavSeverity::MAV_SEVERITY_ERROR, format!("IMU refused: {e}"));
                let mut out = vec![self.setpoint(self.last_input, s.time_usec)];
                out.extend(self.drain_status());
                return out;
            }
        };
        self.state_source = StateSource::Sensors;
        // a simulator restarted (its time far back): a new filter, the origin kept
        if self
            .nav_state
            .last_imu_usec
            .is_some_and(|prev| imu.time_usec.saturating_add(super::control::RESTART_BACK_USEC) < prev)
        {
            self.nav = NavFilter::new(*self.nav.params());
            self.nav_state.last_imu_usec = None;
            self.say(MavSeverity::MAV_SEVERITY_WARNING, "Simulator restarted: navigation filter reset");
        }
        // the thrust and torque applied are the filter's disturbance
        // observation; on the ground (disarmed, or armed and not yet off)
        // the ground's reaction is in the accelerometer too: not given
        let on_ground = self.landed_state() == MavLandedState::MAV_LANDED_STATE_ON_GROUND;
        let applied = (self.armed && !on_ground).then_some((self.last_input.thrust, self.last_input.torque));
        let sample = ImuSample {
            t_usec: imu.time_usec,
            fx: imu.specific_force[0],
            fz: imu.specific_force[1],
            q: imu.pitch_rate,
        };
        let accepted = self.nav.imu(&sample, applied).is_ok();
        if accepted {
            self.nav_state.last_imu_usec = Some(imu.time_usec);
        }
        if let (true, true, Some(alt)) = (accepted, self.nav_state.origin_set, imu.baro_alt) {
            if imu.fields_updated & BARO_BITS != 0 {
                let _ = self.nav.baro(imu.time_usec, alt - self.origin().alt);
            }
        }
        self.nav_events();
        match self.nav.estimate().filter(|_| accepted) {
            Some(est) => {
                if std::mem::take(&mut self.nav_state.moved) && self.armed {
                    self.replan_after_reset(&est.state, s.time_usec as f64 * 1e-6);
                }
                self.control(est.state, s.time_usec, now)
            }
            None if accepted => {
                let mut out = vec![self.setpoint(Input::ZERO, s.time_usec)];
                out.extend(self.drain_status());
                out
            }
            None => {
                let mut out = vec![self.setpoint(self.last_input, s.time_usec)];
                out.extend(self.drain_status());
                out
            }
        }
    }

    /// HIL_GPS when the filter is flown: the first good fix (disarmed) is
    /// the global origin, as PX4's estimator takes it; each fix is stamped
    /// with the time it was received (the last IMU sample's) and fused at
    /// the filter's horizon. A fix without a position (fix type 0 or 1,
    /// unknown or useless accuracy, NaN) is refused and said.
    pub(super) fn on_hil_gps(&mut self, g: &HIL_GPS_DATA) -> Vec<Out> {
        if !self.nav_state.origin_set && !self.armed && g.fix_type >= 3 {
            self.origin_from_fix(g.lat, g.lon, g.alt);
            self.nav_state.origin_set = true;
        }
        let fix = match px4sim::gnss_of(g, &self.origin()) {
            Ok(f) => f,
            Err(e) => {
                self.note(1, MavSeverity::MAV_SEVERITY_WARNING, format!("GNSS refused: {e}"));
                return self.drain_status();
            }
        };
        let t_usec = self.nav_state.last_imu_usec.unwrap_or(fix.time_usec).max(fix.time_usec);
        let Some(f) = GnssFix::of_hil(&fix, t_usec) else {
            self.note(1, MavSeverity::MAV_SEVERITY_WARNING, "GNSS refused: no velocity".into());
            return self.drain_status();
        };
        let _ = self.nav.gnss(&f);
        self.nav_events();
        self.drain_status()
    }

    /// PX4's position-loss failsafe, at each control step (plant time `t`):
    /// flown from the filter, a horizontal position invalid (dead reckoning
    /// past EKF2_NOAID_TOUT, or its accuracy past COM_POS_FS_EPH) for
    /// COM_POS_FS_DELAY while armed and airborne lands (AUTO.LAND at the
    /// dead-reckoned position, descending at MPC_LAND_SPEED on the
    /// barometer and the IMU). Said when the position goes, when the
    /// failsafe acts, and when the position is back; the landing goes on
    /// (a ground station may take the vehicle back, as on PX4).
    pub(super) fn position_failsafe(&mut self, t: f64, now: f64) {
        if self.state_source != StateSource::Sensors {
            return;
        }
        let valid = self.nav.position_valid();
        match self.nav_state.invalid_since {
            Some(_) if valid => {
                self.nav_state.invalid_since = None;
                if self.armed || self.nav_state.failsafe {
                    self.say(MavSeverity::MAV_SEVERITY_INFO, "Position valid again");
                }
                self.nav_state.failsafe = false;
            }
            None if !valid && self.nav.status().gnss_x.fused > 0 => {
                self.nav_state.invalid_since = Some(t);
                if self.armed {
                    self.say(MavSeverity::MAV_SEVERITY_WARNING, "Position lost: dead reckoning");
                }
            }
            Some(t0)
                if !valid && !self.nav_state.failsafe && self.armed && t - t0 >= self.config.vehicle.pos_fs_delay =>
            {
                let airborne = self.position().y > self.home.y + 0.2;
                if airborne && self.mode != Mode::Land {
                    self.nav_state.failsafe = true;
                    self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Failsafe: no position, landing");
                    if self.set_mode(Mode::Land, now).is_err() {
                        self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Failsafe: landing refused");
                    }
                }
            }
            _ => {}
        }
    }

    /// PX4's answer to a failed IMU, flown from the filter: said at once
    /// (CRITICAL); in the air no attitude and no rates are left to fly on,
    /// no mode can run, and PX4's failsafe falls through RTL, Land and
    /// Descend (each needs the attitude) to flight termination: motors off
    /// until reboot. On the ground the failure stops arming (the pre-arm
    /// check says it) until the IMU is good again.
    fn imu_failsafe(&mut self, change: crate::control::nav::ImuChange) {
        use crate::control::nav::ImuChange;
        match change {
            ImuChange::Failed(f) => {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, f.text());
                let airborne = self.armed && self.landed_state() != MavLandedState::MAV_LANDED_STATE_ON_GROUND;
                if airborne && !self.terminated {
                    self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Failsafe: no attitude, flight termination");
                    self.terminate();
                }
            }
            ImuChange::Recovered => self.say(MavSeverity::MAV_SEVERITY_INFO, "IMU data good again"),
        }
    }

    /// After a reset of the filter's position: a hold holds where the
    /// vehicle now is, a landing lands below it, its descent planned from
    /// the new estimate's position and velocity (other modes fly their own
    /// targets, which a ground station or the plan gives in the world frame).
    fn replan_after_reset(&mut self, x: &State, t: f64) {
        let p = nalgebra::Vector2::new(x[0], x[1]);
        // the plant sample the jump check compares with moves too, and the
        // controller's estimator starts again from the new estimate (its
        // innovation would otherwise be the whole jump)
        if let Some(s) = self.plant.as_mut() {
            s.x = *x;
        }
        self.estimator = crate::control::estimator::FilterState::default();
        match self.mode {
            Mode::Hold => self.guidance.hold_at(p),
            // from the new estimate's state: the descent goes on from
            // where the vehicle now is, not from the reference of the old
            // estimate (a 1.8 m step of error at 2 m up, after 10 s of
            // dead reckoning, otherwise)
            Mode::Land => {
                self.guidance.follow(p, nalgebra::Vector2::new(x[3], x[4]), t);
                self.land_at(p.x, t);
            }
            _ => {}
        }
    }

    /// The pre-arm check of the estimate flown: the filter's when it is
    /// flown (PX4's "Preflight Fail: …"), else none.
    pub(super) fn nav_prearm(&self) -> Result<(), String> {
        if let Some(f) = self.nav_state.imu.fault() {
            return Err(format!("Preflight Fail: {}", f.text().trim_end_matches('!')));
        }
        if self.state_source == StateSource::Sensors {
            self.nav.prearm_check().map_err(|e| e.to_string())
        } else {
            Ok(())
        }
    }

    /// Whether the global (and so the local) position is valid: the
    /// filter's rule when it is flown, else the plant state coming in.
    pub(super) fn position_ok(&self) -> bool {
        if self.state_source == StateSource::Sensors {
            self.nav.position_valid()
        } else {
            self.plant.is_some() && !self.plant_lost
        }
    }

    /// ESTIMATOR_STATUS: the filter's flags, test ratios and accuracies
    /// when it is flown; with a handed-in state (ODOMETRY, ground truth)
    /// every solution flag while it comes in, ratios 0, accuracies the
    /// estimator's design noise.
    pub(super) fn estimator_status(&self) -> MavMessage {
        let time_usec = self.plant.map_or(0, |p| p.time_usec);
        let m = if self.state_source == StateSource::Sensors {
            let st = self.nav.status();
            ESTIMATOR_STATUS_DATA {
                time_usec,
                vel_ratio: st.vel_ratio as f32,
                pos_horiz_ratio: st.pos_horiz_ratio as f32,
                pos_vert_ratio: st.pos_vert_ratio as f32,
                mag_ratio: 0.0,
                hagl_ratio: 0.0,
                tas_ratio: 0.0,
                pos_horiz_accuracy: st.pos_horiz_accuracy as f32,
                pos_vert_accuracy: st.pos_vert_accuracy as f32,
                flags: EstimatorStatusFlags::from_bits_truncate(st.flags),
            }
        } else {
            let ok = self.plant.is_some() && !self.plant_lost;
            let all = flags::SOLUTION;
            let e = &self.config.estimator;
            ESTIMATOR_STATUS_DATA {
                time_usec,
                pos_horiz_accuracy: e.position_noise as f32,
                pos_vert_accuracy: e.position_noise as f32,
                flags: EstimatorStatusFlags::from_bits_truncate(if ok { all } else { 0 }),
                ..Default::default()
            }
        };
        MavMessage::ESTIMATOR_STATUS(m)
    }
}
