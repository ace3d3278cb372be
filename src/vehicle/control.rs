//! The plant side: a state in, the control step, HIL_ACTUATOR_CONTROLS
//! out; then what depends on where the vehicle is (takeoff complete,
//! mission progress, landing detection), all on plant time.

use super::{mission_exec, Dest, Mode, NavSource, Out, PlantSample, StateSource, Vehicle};
use crate::control::estimator::FilterState;
use mavlink::dialects::common::*;
use nalgebra::Vector2;
use planar_sim::ned;
use planar_sim::State;

/// Plant time going back by more than this (µs) is a restart of the plant;
/// less is a reordered, stale state.
pub const RESTART_BACK_USEC: u64 = 1_000_000;
/// Plant time jumping forward by more than this (µs) is a restart too: the
/// estimator cannot predict over it.
pub const GAP_USEC: u64 = 500_000;
/// Consecutive jumped states (at 100 Hz: 0.5 s) after which the new place is
/// taken as a reset of the plant.
pub const JUMP_RESET_STEPS: u32 = 50;

impl Vehicle {
    /// A frame from the plant: a state gets the control step's setpoint.
    pub fn on_plant(&mut self, msg: &MavMessage, now: f64) -> Vec<Out> {
        let (x, time_usec) = match msg {
            // PX4's simulator API: the first of its messages says so
            MavMessage::HIL_SENSOR(s) => {
                self.px4_api_heard();
                if self.flies_from_sensors() {
                    return self.on_hil_sensor(s, now);
                }
                // no state from the simulator yet: answer so that it steps
                // on (motors off), as PX4 answers every sensor step
                return match self.state_source {
                    StateSource::None => vec![self.setpoint(planar_sim::Input::ZERO, s.time_usec)],
                    _ => Vec::new(),
                };
            }
            MavMessage::HIL_GPS(g) => {
                self.px4_api_heard();
                if self.flies_from_sensors() {
                    return self.on_hil_gps(g);
                }
                return Vec::new();
            }
            MavMessage::HIL_STATE_QUATERNION(h) => {
                self.px4_api_heard();
                if self.state_source == StateSource::Sensors {
                    // ground truth beside the filter's estimate: kept, never flown
                    if let Ok(x) = planar_sim::px4sim::from_hil_state_quaternion(h, &self.origin()) {
                        self.nav_state.truth = Some((h.time_usec, x));
                    }
                    return Vec::new();
                }
                if self.state_source == StateSource::Odometry
                    || matches!(self.cfg.nav, NavSource::Odometry | NavSource::Sensors)
                {
                    // ground truth only, when the simulator sends ODOMETRY
                    return Vec::new();
                }
                if self.state_source == StateSource::None && !self.armed && self.plant.is_none() {
                    self.origin_from_fix(h.lat, h.lon, h.alt);
                }
                self.state_source = StateSource::GroundTruth;
                match planar_sim::px4sim::from_hil_state_quaternion(h, &self.origin()) {
                    Ok(x) => (x, h.time_usec),
                    Err(e) => {
                        self.say(MavSeverity::MAV_SEVERITY_ERROR, format!("Plant state refused: {e}"));
                        return self.drain_status();
                    }
                }
            }
            MavMessage::ODOMETRY(_) if matches!(self.cfg.nav, NavSource::Truth | NavSource::Sensors) => {
                return Vec::new();
            }
            MavMessage::ODOMETRY(o) if self.state_source != StateSource::Odometry => {
                // from now on the state comes from ODOMETRY; a first one for
                // the time already answered (after the same step's ground
                // truth or sensors) gets no second answer
                let before = self.state_source;
                self.state_source = StateSource::Odometry;
                let answered = self.plant.map(|p| p.time_usec) == Some(o.time_usec)
                    || (before == StateSource::Sensors && self.nav_state_last_imu() == Some(o.time_usec));
                if matches!(before, StateSource::GroundTruth | StateSource::Sensors) && answered {
                    return Vec::new();
                }
                return self.on_plant(msg, now);
            }
            MavMessage::ODOMETRY(o) => match ned::from_odometry(o) {
                Ok(x) => (x, o.time_usec),
                Err(e) => {
                    self.say(MavSeverity::MAV_SEVERITY_ERROR, format!("Plant state refused: {e}"));
                    return self.drain_status();
                }
            },
            MavMessage::ATTITUDE(a) => {
                self.last_attitude = Some(a.clone());
                return Vec::new();
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                let Some(a) = self.last_attitude.clone() else { return Vec::new() };
                match ned::from_position_attitude(p, &a) {
                    Ok(x) => (x, p.time_boot_ms as u64 * 1000),
                    Err(e) => {
                        self.say(MavSeverity::MAV_SEVERITY_ERROR, format!("Plant state refused: {e}"));
                        return self.drain_status();
                    }
                }
            }
            _ => return Vec::new(),
        };
        self.control(x, time_usec, now)
    }

    /// Run the cascade on a plant state (also used for LOCAL_POSITION_NED + ATTITUDE plants).
    ///
    /// Plant time decides what a state is: the same `time_usec` again (a
    /// lockstep plant resends its state when no answer came; UDP can
    /// duplicate) gets the setpoint already computed for it, and changes
    /// nothing; an older one (reordered) is dropped; a jump back of more than
    /// [`RESTART_BACK_USEC`] or forward of more than [`GAP_USEC`] is a restart
    /// of the plant, and only that starts the estimator afresh.
    pub fn control(&mut self, x: State, time_usec: u64, now: f64) -> Vec<Out> {
        let prev = self.plant.map(|p| p.time_usec);
        let dt = match prev {
            Some(p) if time_usec == p => {
                if let Some(s) = self.plant.as_mut() {
                    s.wall = now;
                }
                return self.last_setpoint_again(time_usec);
            }
            Some(p) if time_usec < p && p - time_usec <= RESTART_BACK_USEC => {
                // reordered (UDP), or a simulator whose clock went back a little: dropped, said once a second
                if self.last_time_back_note.is_none_or(|t| now - t >= 1.0) {
                    self.last_time_back_note = Some(now);
                    self.say(MavSeverity::MAV_SEVERITY_WARNING, "Plant time went back: state dropped");
                }
                return self.drain_status();
            }
            Some(p) if time_usec > p && time_usec - p <= GAP_USEC => (time_usec - p) as f64 * 1e-6,
            _ => {
                // First state, or a restart / jump of plant time: start the estimator afresh.
                if prev.is_some() {
                    self.say(MavSeverity::MAV_SEVERITY_WARNING, "Plant restarted (its time jumped): estimator reset");
                }
                self.estimator = FilterState::default();
                0.01
            }
        };
        if let Some(p) = self.plant.filter(|_| prev.is_some_and(|p| time_usec > p && time_usec - p <= GAP_USEC)) {
            if self.jumped(&p.x, &x, dt) {
                self.jumps += 1;
                if self.jumps < JUMP_RESET_STEPS {
                    if self.jumps == 1 {
                        self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Plant state jumped: not flown on");
                    }
                    return self.last_setpoint_again(time_usec);
                }
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Plant state jumped for 0.5 s: taken as a reset");
                self.estimator = FilterState::default();
            }
        }
        self.jumps = 0;
        self.plant = Some(PlantSample { x, time_usec, wall: now });
        // at rest (the land detector's test): still, level rate, for how long
        let still = x[3].hypot(x[4]) < 0.1 && x[5].abs() < 0.1;
        let t_now = time_usec as f64 * 1e-6;
        self.at_rest_since = if still { self.at_rest_since.or(Some(t_now)) } else { None };
        let t = time_usec as f64 * 1e-6;
        let pos = Vector2::new(x[0], x[1]);
        self.fence_before_step(pos);
        let (cmd, mem) = match (self.mode, self.att_target) {
            (Mode::Offboard, Some(a)) => {
                // the reference follows the vehicle, so that leaving the
                // attitude setpoint (a failsafe, a mode) brakes from its motion
                self.guidance.follow(pos, Vector2::new(x[3], x[4]), t);
                let m = &self.config.model;
                let req = a.request(t, self.config.controller.tilt_max, m.thrust_max);
                self.controller.run_request(&self.estimator, &x, dt, &req, self.armed)
            }
            _ => {
                let r = self.guidance.at(t);
                // PX4's ground idle: armed on the ground, holding, before a
                // takeoff, with the reference not above the ground, the
                // rotors idle (zero thrust) instead of hovering in place on
                // the ground (which slides and hops the body about, and on
                // sensors corrupts the estimate before the flight)
                let ground_idle = self.mode == Mode::Hold
                    && self.idle_on_ground
                    && self.took_off_at.is_none()
                    && self.landed_state() == MavLandedState::MAV_LANDED_STATE_ON_GROUND
                    && r.p.y <= self.home.y + 0.05
                    && r.v.y <= 0.0;
                // leaving the ground idle the estimator starts afresh, as at
                // arming (its model flew zero thrust against the ground)
                if std::mem::replace(&mut self.ground_idle, ground_idle) && !ground_idle {
                    self.estimator = FilterState::default();
                }
                self.controller.run(&self.estimator, &x, dt, &r, None, self.armed && !ground_idle)
            }
        };
        let input = mem.applied;
        self.estimator = mem;
        self.last_cmd = cmd;
        self.last_input = input;
        self.position_failsafe(t, now);
        let logic = self.mode_logic(x, t, now);
        if self.armed && self.took_off_at.is_none() && self.landed_state() != MavLandedState::MAV_LANDED_STATE_ON_GROUND
        {
            self.took_off_at = Some(t);
        }
        let mut out = vec![self.setpoint(input, time_usec)];
        out.extend(logic);
        self.fence_after_step(pos, t, now, &mut out);
        out.extend(self.drain_status());
        out
    }

    /// Is `x` farther from `prev` than the model allows in `dt` (the largest
    /// thrust plus gravity, from `prev`'s velocity), by COM_POS_JUMP?
    fn jumped(&self, prev: &State, x: &State, dt: f64) -> bool {
        let m = &self.config.model;
        let a_max = m.thrust_max / m.mass + m.gravity;
        let predicted = Vector2::new(prev[0] + prev[3] * dt, prev[1] + prev[4] * dt);
        let off = (Vector2::new(x[0], x[1]) - predicted).norm();
        // a non-finite state is the estimator's and the cascade's to refuse
        off.is_finite() && off > 0.5 * a_max * dt * dt + self.config.vehicle.position_jump_max
    }

    /// The input already commanded, stamped for the state at `time_usec`
    /// (a duplicate or a refused state changes nothing), and what is to say.
    fn last_setpoint_again(&mut self, time_usec: u64) -> Vec<Out> {
        let mut out = vec![self.setpoint(self.last_input, time_usec)];
        out.extend(self.drain_status());
        out
    }

    /// The HIL_ACTUATOR_CONTROLS for the state at `time_usec`: zero when
    /// disarmed (also when the mode logic has just disarmed, or for a state
    /// resent after a disarm, whose input was computed armed).
    /// On PX4's simulator API the controls are one normalised output per
    /// motor through the mixer ([`planar_sim::motors`]), 0 when disarmed,
    /// never NaN; on the plant protocol, group 0's pitch and thrust.
    pub(super) fn setpoint(&self, input: planar_sim::Input, time_usec: u64) -> Out {
        let input = if self.armed { input } else { planar_sim::Input::ZERO };
        let mut c = ned::actuator_controls(input, &self.config.model, time_usec, self.armed, self.cfg.lockstep);
        if self.px4_api {
            let model = self.config.motors.model(&self.config.model).unwrap_or(self.config.model);
            c.controls = self.config.motors.outputs(input, &model);
        }
        Out { dest: Dest::Plant, msg: MavMessage::HIL_ACTUATOR_CONTROLS(c) }
    }

    /// A message of PX4's simulator API: from the first one on, the
    /// outputs are per motor and the controller flies the motors' polygon.
    fn px4_api_heard(&mut self) {
        if !self.px4_api {
            self.px4_api = true;
            self.controller.set_config(&self.config.with_motors());
            let n = self.config.motors.count;
            self.say(MavSeverity::MAV_SEVERITY_INFO, format!("PX4 simulator API: {n} motors"));
        }
    }

    /// Take the simulator's first fix as the global origin, as PX4's
    /// estimator does (home and the plane's origin move there).
    pub(super) fn origin_from_fix(&mut self, lat: i32, lon: i32, alt_mm: i32) {
        let (lat, lon, alt) = (lat as f64 * 1e-7, lon as f64 * 1e-7, alt_mm as f64 * 1e-3);
        if !(lat.abs() <= 90.0 && lon.abs() <= 180.0 && alt.is_finite()) {
            return;
        }
        let mut c = self.config;
        if (c.vehicle.home_lat, c.vehicle.home_lon, c.vehicle.home_alt) == (lat, lon, alt) {
            return;
        }
        (c.vehicle.home_lat, c.vehicle.home_lon, c.vehicle.home_alt) = (lat, lon, alt);
        self.apply_config(c, self.cfg);
        self.say(MavSeverity::MAV_SEVERITY_INFO, "Global origin set from the simulator's first fix");
    }

    /// The plane's origin as PX4's simulator messages are read against it.
    pub(super) fn origin(&self) -> planar_sim::px4sim::Origin {
        self.geo().origin()
    }

    /// Land at `x` (descending from where a smooth stop ends).
    pub(super) fn land_at(&mut self, x: f64, t: f64) {
        // no floor while landing
        self.apply_fence(Mode::Land);
        self.guidance.at(t);
        self.guidance.go_to_with_speed(Vector2::new(x, self.home.y - 0.3), t, self.config.vehicle.land_speed);
    }

    /// Takeoff completion, mission progress and landing detection (plant time).
    fn mode_logic(&mut self, x: State, t: f64, now: f64) -> Vec<Out> {
        let mut out = Vec::new();
        if self.mode == Mode::Mission && self.exec.is_some() && self.mission.version != self.exec_version {
            self.say(MavSeverity::MAV_SEVERITY_WARNING, "Mission changed in flight: holding");
            let _ = self.set_mode(Mode::Hold, now);
        }
        if let (Mode::Mission, Some(mut exec)) = (self.mode, self.exec.take()) {
            let pos = Vector2::new(x[0], x[1]);
            let vel = Vector2::new(x[3], x[4]);
            let mut landing = false;
            let f =
                mission_exec::Follower { pos, vel, settled: self.guidance.settled(), passed: self.guidance.passed() };
            for a in exec.step(self.mission.plan(), &self.mission.geo, self.home, f, t) {
                match a {
                    mission_exec::Action::GoTo { goal, speed } => {
                        let sp = speed.or(self.cruise_speed).unwrap_or(self.guidance.limits.speed_max);
                        self.guidance.at(t);
                        if self.guidance.passed() {
                            // on from the waypoint just passed, to a stop
                            self.guidance.fly_leg(goal, None, t, sp);
                        } else {
                            self.guidance.go_to_with_speed(goal, t, sp);
                        }
                    }
                    mission_exec::Action::PassThrough { goal, next, speed } => {
                        let sp = speed.or(self.cruise_speed).unwrap_or(self.guidance.limits.speed_max);
                        self.guidance.at(t);
                        self.guidance.fly_leg(goal, Some(next), t, sp);
                    }
                    mission_exec::Action::Hold => {
                        self.guidance.at(t);
                        self.guidance.stop(t);
                    }
                    mission_exec::Action::Land { x } => {
                        self.land_at(x, t);
                        landing = true;
                    }
                    mission_exec::Action::Current(seq) => {
                        self.mission.set_current(seq);
                        out.push(Out {
                            dest: Dest::AllGcs,
                            msg: self.mission.current_msg_with(MissionState::MISSION_STATE_ACTIVE),
                        });
                    }
                    mission_exec::Action::Reached(seq) => {
                        out.push(Out {
                            dest: Dest::AllGcs,
                            msg: MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq }),
                        });
                    }
                    mission_exec::Action::Finished => {
                        self.mission_complete = Some((self.mission.version, self.mission.current()));
                        self.say(MavSeverity::MAV_SEVERITY_INFO, "Mission finished: holding");
                        out.push(Out {
                            dest: Dest::AllGcs,
                            msg: self.mission.current_msg_with(MissionState::MISSION_STATE_COMPLETE),
                        });
                    }
                }
            }
            let finished = exec.finished;
            self.exec = Some(exec);
            if landing {
                // A land item: the landing logic below takes over (and disarms).
                self.mode = Mode::Land;
                self.exec = None;
                self.say(MavSeverity::MAV_SEVERITY_INFO, "Mode AUTO.LAND");
            } else if finished {
                let _ = self.set_mode(Mode::Hold, now);
            }
        }
        match self.mode {
            Mode::Rtl => {
                // each leg flown (the reference settled at it, the vehicle there): the next; then land
                let pos = Vector2::new(x[0], x[1]);
                if let Some(goal) = self.guidance.goal() {
                    if self.guidance.settled() && (pos - goal).norm() < 0.5 {
                        match self.rtl.pop() {
                            Some(next) => {
                                self.guidance.at(t);
                                self.guidance.go_to_with_speed(next, t, self.guidance.limits.speed_max);
                            }
                            None => {
                                self.say(MavSeverity::MAV_SEVERITY_INFO, "RTL: home, landing");
                                self.say(MavSeverity::MAV_SEVERITY_INFO, "Mode AUTO.LAND");
                                self.land_at(goal.x, t);
                                self.mode = Mode::Land;
                            }
                        }
                    }
                }
            }
            Mode::Takeoff => {
                if let Some(goal) = self.guidance.goal() {
                    if (Vector2::new(x[0], x[1]) - goal).norm() < 0.1 && x[4].abs() < 0.2 {
                        self.say(MavSeverity::MAV_SEVERITY_INFO, "Takeoff complete");
                        let _ = self.set_mode(Mode::Hold, now);
                    }
                }
            }
            Mode::Land if self.armed => {
                let on_ground = x[1] <= self.home.y + 0.05 && x[4].abs() < 0.1;
                match (on_ground, self.landed_since) {
                    (true, None) => self.landed_since = Some(t),
                    (true, Some(t0)) if t - t0 > 1.0 => {
                        self.say(MavSeverity::MAV_SEVERITY_INFO, "Landed");
                        self.armed = false;
                        self.say(MavSeverity::MAV_SEVERITY_INFO, "Disarmed");
                        self.landed_since = None;
                    }
                    (false, _) => self.landed_since = None,
                    _ => {}
                }
            }
            _ => {}
        }
        out
    }
}
