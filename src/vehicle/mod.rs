//! The vehicle as ground stations see it: a pure state machine.
//!
//! `on_gcs`, `on_plant` and `tick` take an event and the wall-clock time in
//! seconds and return the frames to send. No sockets, no clocks: the I/O
//! shell (`crate::daemon`) moves frames and time. Ground-station rules (heart
//! beat, offboard stream rate and loss, telemetry intervals) run on the wall
//! clock; control runs on plant time (the state's `time_usec`).

pub mod guidance;
pub mod mission;
pub mod mission_exec;
pub mod mission_file;
pub mod modes;
pub mod params;

use crate::config::Config;
use crate::control::estimator::{estimate, FilterState};
use crate::control::{Cascade, Command, SolverKind};
use crate::reference::PathLimits;
use guidance::{Guidance, Target};
use mavlink::dialects::common::*;
use mavlink::MavHeader;
pub use modes::Mode;
use nalgebra::Vector2;
use planar_sim::ned;
use planar_sim::{Input, State};
use std::collections::VecDeque;

/// A ground-station peer, as numbered by the shell.
pub type PeerId = usize;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dest {
    Peer(PeerId),
    AllGcs,
    Plant,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Out {
    pub dest: Dest,
    pub msg: MavMessage,
}

/// Who the vehicle is on the link (the settings that are not parameters;
/// those are in [`Config::vehicle`](crate::config::VehicleSettings)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleConfig {
    pub sysid: u8,
    pub compid: u8,
    /// Set HIL_ACTUATOR_CONTROLS' LOCKSTEP flag.
    pub lockstep: bool,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        Self { sysid: 1, compid: 1, lockstep: true }
    }
}

/// Telemetry streams with default intervals (s); 0 = off.
const STREAMS: [(u32, f64); 9] = [
    (32, 0.1),   // LOCAL_POSITION_NED
    (30, 0.1),   // ATTITUDE
    (31, 0.1),   // ATTITUDE_QUATERNION
    (85, 0.25),  // POSITION_TARGET_LOCAL_NED
    (245, 1.0),  // EXTENDED_SYS_STATE
    (1, 1.0),    // SYS_STATUS
    (242, 2.0),  // HOME_POSITION
    (251, 0.25), // NAMED_VALUE_FLOAT (controller values)
    (42, 1.0),   // MISSION_CURRENT
];

#[derive(Debug, Clone, Copy)]
struct Stream {
    id: u32,
    interval: f64,
    next: f64,
}

/// The last plant state.
#[derive(Debug, Clone, Copy)]
struct PlantSample {
    x: State,
    time_usec: u64,
    wall: f64,
}

/// The vehicle.
pub struct Vehicle {
    pub cfg: VehicleConfig,
    pub config: Config,
    cascade: Cascade,
    estimator: FilterState,
    guidance: Guidance,
    armed: bool,
    mode: Mode,
    plant: Option<PlantSample>,
    last_cmd: Command,
    last_input: Input,
    /// Wall times of recent offboard targets (rate rule).
    target_times: VecDeque<f64>,
    offboard_target: Option<(Target, SET_POSITION_TARGET_LOCAL_NED_DATA)>,
    home: Vector2<f64>,
    landed_since: Option<f64>,
    streams: Vec<Stream>,
    next_heartbeat: f64,
    qp_time_us: f64,
    status: VecDeque<(MavSeverity, String)>,
    /// Plants without ODOMETRY: the last ATTITUDE, paired with the next LOCAL_POSITION_NED.
    last_attitude: Option<ATTITUDE_DATA>,
    /// Parameters changed since the shell last saved them.
    params_dirty: bool,
    /// The mission protocol endpoint and the stored plan.
    pub mission: mission::MissionProtocol,
    /// Flying the plan (AUTO.MISSION).
    exec: Option<mission_exec::Executor>,
    exec_version: u32,
}

fn statustext(sev: MavSeverity, text: &str) -> MavMessage {
    let mut bytes = [0u8; 50];
    for (b, c) in bytes.iter_mut().zip(text.bytes()) {
        *b = c;
    }
    MavMessage::STATUSTEXT(STATUSTEXT_DATA { severity: sev, text: bytes.into(), id: 0, chunk_seq: 0 })
}

/// (target_system, target_component) of a mission-protocol message.
fn mission_target(msg: &MavMessage) -> Option<(u8, u8)> {
    Some(match msg {
        MavMessage::MISSION_COUNT(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_REQUEST_LIST(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_CLEAR_ALL(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_ITEM_INT(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_ITEM(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_REQUEST_INT(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_REQUEST(m) => (m.target_system, m.target_component),
        MavMessage::MISSION_ACK(m) => (m.target_system, m.target_component),
        _ => return None,
    })
}

fn param_name(id: &mavlink::types::CharArray<16>) -> String {
    id.iter().take_while(|b| **b != 0).map(|b| *b as char).collect()
}

fn v2(x: f32, z: f32) -> Vector2<f64> {
    // NED north, down → planar x, up
    Vector2::new(x as f64, -(z as f64))
}

impl Vehicle {
    pub fn new(config: Config, cfg: VehicleConfig, solver: SolverKind) -> Self {
        let limits = PathLimits::from_config(&config);
        Self {
            cfg,
            config,
            cascade: Cascade::new(config.model, config.controller, solver),
            estimator: FilterState::default(),
            guidance: Guidance::hold(Vector2::zeros(), limits),
            armed: false,
            mode: Mode::Hold,
            plant: None,
            last_cmd: Command::default(),
            last_input: Input::ZERO,
            target_times: VecDeque::new(),
            offboard_target: None,
            home: Vector2::zeros(),
            landed_since: None,
            streams: STREAMS.iter().map(|&(id, interval)| Stream { id, interval, next: 0.0 }).collect(),
            next_heartbeat: 0.0,
            qp_time_us: 0.0,
            status: VecDeque::new(),
            last_attitude: None,
            params_dirty: false,
            mission: mission::MissionProtocol::new(mission::Geo::of(&config.vehicle)),
            exec: None,
            exec_version: 0,
        }
    }

    pub fn armed(&self) -> bool {
        self.armed
    }
    pub fn mode(&self) -> Mode {
        self.mode
    }
    /// The planar state last reported by the plant.
    pub fn plant_state(&self) -> Option<State> {
        self.plant.map(|p| p.x)
    }
    pub fn last_input(&self) -> Input {
        self.last_input
    }
    pub fn last_command(&self) -> &Command {
        &self.last_cmd
    }
    /// The reference the controller followed at the last plant state.
    pub fn reference(&self) -> crate::reference::RefPoint {
        self.guidance.last()
    }
    /// The active offboard target, if any.
    pub fn offboard_target(&self) -> Option<Target> {
        self.offboard_target.as_ref().map(|t| t.0)
    }
    /// Shell-measured duration of the last control step (µs), for telemetry.
    pub fn set_qp_time_us(&mut self, us: f64) {
        self.qp_time_us = us;
    }

    fn say(&mut self, sev: MavSeverity, text: impl Into<String>) {
        let t = text.into();
        tracing::info!(target: "vehicle", "{t}");
        self.status.push_back((sev, t));
        while self.status.len() > 16 {
            self.status.pop_front();
        }
    }

    /// Where the plane is (home and heading), for missions.
    pub fn geo(&self) -> mission::Geo {
        mission::Geo::of(&self.config.vehicle)
    }

    fn plant_time(&self) -> f64 {
        self.plant.map(|p| p.time_usec as f64 * 1e-6).unwrap_or(0.0)
    }

    fn position(&self) -> Vector2<f64> {
        self.plant.map(|p| Vector2::new(p.x[0], p.x[1])).unwrap_or(self.home)
    }

    fn plant_fresh(&self, now: f64) -> bool {
        self.plant.is_some_and(|p| now - p.wall <= self.config.vehicle.plant_stale)
    }

    fn stream_active(&self, now: f64) -> bool {
        let recent = self.target_times.iter().filter(|&&t| now - t <= 1.0).count();
        let last_ok = self.target_times.back().is_some_and(|&t| now - t <= 0.5);
        recent > 2 && last_ok
    }

    fn set_mode(&mut self, mode: Mode, now: f64) -> Result<(), MavResult> {
        match mode {
            Mode::Offboard => {
                if !self.stream_active(now) || self.offboard_target.is_none() {
                    self.say(MavSeverity::MAV_SEVERITY_WARNING, "Offboard refused: no target stream (> 2 Hz)");
                    return Err(MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
                }
                if let Some((tg, ms)) = self.offboard_target.as_ref().map(|t| (t.0, t.1.time_boot_ms)) {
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
                let goal = Vector2::new(p.x, self.home.y + self.config.vehicle.takeoff_altitude);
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
        self.mode = mode;
        Ok(())
    }

    fn arm(&mut self, arm: bool, force: bool, now: f64) -> MavResult {
        if arm {
            if self.armed {
                return MavResult::MAV_RESULT_ACCEPTED;
            }
            if !self.plant_fresh(now) {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Arming denied: no fresh plant state");
                return MavResult::MAV_RESULT_DENIED;
            }
            let p = self.position();
            self.home = Vector2::new(p.x, p.y);
            self.guidance.hold_at(p);
            self.estimator = FilterState::default();
            self.armed = true;
            self.mode = Mode::Hold;
            self.landed_since = None;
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

    fn ack(&self, peer: PeerId, h: &MavHeader, command: MavCmd, result: MavResult) -> Out {
        Out {
            dest: Dest::Peer(peer),
            msg: MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command,
                result,
                progress: 0,
                result_param2: 0,
                target_system: h.system_id as u8,
                target_component: h.component_id,
            }),
        }
    }

    fn param_value(&self, i: usize) -> MavMessage {
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: params::get(i, &self.config) as f32,
            param_count: params::count() as u16,
            param_index: i as u16,
            param_id: params::name(i).into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    /// Load a mission file as the stored plan (its planned home, if any,
    /// becomes the vehicle's geodetic home).
    pub fn load_mission(&mut self, file: &mission_file::MissionFile) -> Result<(), String> {
        let geo = mission_file::check(file, &self.geo()).map_err(|e| e.to_string())?;
        let mut c = self.config;
        geo.set_home_of(&mut c.vehicle);
        self.apply_config(c, self.cfg);
        self.mission.load(file.items.clone()).map_err(|(i, e)| format!("item {i}: refused: {e:?}"))
    }

    fn mission_current(&self) -> MavMessage {
        match (&self.exec, self.mode) {
            (Some(e), Mode::Mission) if !e.finished => {
                self.mission.current_msg_with(MissionState::MISSION_STATE_ACTIVE)
            }
            _ => self.mission.current_msg(),
        }
    }

    /// Set parameter `i`; accepted values take effect at the next control step.
    pub fn set_param(&mut self, i: usize, value: f64) -> Result<(), params::ParamError> {
        let mut c = self.config;
        params::set(i, value, &mut c)?;
        self.apply_config(c, self.cfg);
        Ok(())
    }

    /// Replace the whole configuration (validated by the caller).
    pub fn apply_config(&mut self, c: Config, v: VehicleConfig) {
        if c == self.config && v == self.cfg {
            return;
        }
        self.config = c;
        self.cfg = v;
        self.cascade.set_config(c.model, c.controller);
        self.guidance.limits = PathLimits::from_config(&c);
        self.mission.geo = mission::Geo::of(&c.vehicle);
        self.params_dirty = true;
    }

    /// The parameters as `NAME = value` text when they changed since the
    /// last call (for `--params FILE`).
    pub fn take_changed_params(&mut self) -> Option<String> {
        std::mem::take(&mut self.params_dirty).then(|| params::to_text(&self.config))
    }

    fn for_us(&self, system: u8, component: u8) -> bool {
        (system == 0 || system == self.cfg.sysid) && (component == 0 || component == self.cfg.compid)
    }

    /// A frame from a ground station.
    pub fn on_gcs(&mut self, peer: PeerId, h: &MavHeader, msg: &MavMessage, now: f64) -> Vec<Out> {
        let mut out = Vec::new();
        match msg {
            MavMessage::COMMAND_LONG(c) if self.for_us(c.target_system, c.target_component) => {
                let p = [c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7];
                let r = self.command(c.command, p, None, peer, &mut out, now);
                out.push(self.ack(peer, h, c.command, r));
            }
            MavMessage::COMMAND_INT(c) if self.for_us(c.target_system, c.target_component) => {
                let p = [c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z];
                let r = self.command(c.command, p, Some((c.x, c.y)), peer, &mut out, now);
                out.push(self.ack(peer, h, c.command, r));
            }
            MavMessage::SET_MODE(m) if m.target_system == self.cfg.sysid => {
                if let Some(mode) = Mode::from_custom_mode(m.custom_mode) {
                    let _ = self.set_mode(mode, now);
                } else {
                    self.say(MavSeverity::MAV_SEVERITY_WARNING, "Unsupported mode");
                }
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) if self.for_us(s.target_system, s.target_component) => {
                self.offboard(s, now);
            }
            MavMessage::PARAM_REQUEST_LIST(m) if self.for_us(m.target_system, m.target_component) => {
                out.extend((0..params::count()).map(|i| Out { dest: Dest::Peer(peer), msg: self.param_value(i) }));
            }
            MavMessage::PARAM_REQUEST_READ(m) if self.for_us(m.target_system, m.target_component) => {
                let i = if m.param_index >= 0 {
                    Some(m.param_index as usize).filter(|&i| i < params::count())
                } else {
                    params::index_of(&param_name(&m.param_id))
                };
                match i {
                    Some(i) => out.push(Out { dest: Dest::Peer(peer), msg: self.param_value(i) }),
                    None => self.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        format!("Unknown parameter {}", param_name(&m.param_id)),
                    ),
                }
            }
            MavMessage::PARAM_SET(m) if self.for_us(m.target_system, m.target_component) => {
                let name = param_name(&m.param_id);
                match params::index_of(&name) {
                    Some(i) => {
                        if let Err(e) = self.set_param(i, m.param_value as f64) {
                            self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("Param refused: {e}"));
                        }
                        // Always the value now in force (the old one when refused), to everyone.
                        out.push(Out { dest: Dest::AllGcs, msg: self.param_value(i) });
                    }
                    None => self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("Unknown parameter {name}")),
                }
            }
            MavMessage::MISSION_COUNT(_)
            | MavMessage::MISSION_REQUEST_LIST(_)
            | MavMessage::MISSION_CLEAR_ALL(_)
            | MavMessage::MISSION_ITEM_INT(_)
            | MavMessage::MISSION_ITEM(_)
            | MavMessage::MISSION_REQUEST_INT(_)
            | MavMessage::MISSION_REQUEST(_)
            | MavMessage::MISSION_ACK(_) => {
                if mission_target(msg).is_some_and(|(s, c)| self.for_us(s, c)) {
                    let version = self.mission.version;
                    let sends = self.mission.handle((peer, (h.system_id as u8, h.component_id)), msg, now);
                    out.extend(sends.into_iter().map(|((p, _), m)| Out { dest: Dest::Peer(p), msg: m }));
                    if self.mission.version != version {
                        self.say(
                            MavSeverity::MAV_SEVERITY_INFO,
                            format!("Mission: {} items", self.mission.plan().len()),
                        );
                        out.push(Out { dest: Dest::AllGcs, msg: self.mission.current_msg() });
                    }
                }
            }
            MavMessage::MISSION_SET_CURRENT(m) if m.target_system == self.cfg.sysid || m.target_system == 0 => {
                if self.mission.set_current(m.seq) {
                    out.push(Out { dest: Dest::AllGcs, msg: self.mission.current_msg() });
                } else {
                    self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("No mission item {}", m.seq));
                }
            }
            _ => {}
        }
        out.extend(self.drain_status());
        out
    }

    fn command(
        &mut self,
        cmd: MavCmd,
        p: [f32; 7],
        xy: Option<(i32, i32)>,
        peer: PeerId,
        out: &mut Vec<Out>,
        now: f64,
    ) -> MavResult {
        use MavCmd::*;
        use MavResult::*;
        if p.iter().take(4).any(|v| v.is_infinite()) {
            return MAV_RESULT_DENIED;
        }
        match cmd {
            MAV_CMD_COMPONENT_ARM_DISARM => {
                if !p[0].is_finite() {
                    return MAV_RESULT_DENIED;
                }
                self.arm(p[0] >= 0.5, p[1] == 21196.0, now)
            }
            MAV_CMD_DO_SET_MODE => {
                if !(p[1].is_finite() && p[2].is_finite()) || (p[0] as u32) & 1 == 0 {
                    return MAV_RESULT_UNSUPPORTED;
                }
                match Mode::from_px4(p[1] as u32, p[2] as u32) {
                    Some(m) => match self.set_mode(m, now) {
                        Ok(()) => MAV_RESULT_ACCEPTED,
                        Err(r) => r,
                    },
                    None => MAV_RESULT_UNSUPPORTED,
                }
            }
            MAV_CMD_NAV_TAKEOFF => {
                if p[6].is_finite() && p[6] > 0.5 && p[6] < 1000.0 {
                    self.config.vehicle.takeoff_altitude = p[6] as f64;
                }
                match self.set_mode(Mode::Takeoff, now) {
                    Ok(()) => MAV_RESULT_ACCEPTED,
                    Err(r) => r,
                }
            }
            MAV_CMD_NAV_LAND => match self.set_mode(Mode::Land, now) {
                Ok(()) => MAV_RESULT_ACCEPTED,
                Err(r) => r,
            },
            MAV_CMD_SET_MESSAGE_INTERVAL => {
                let (id, us) = (p[0], p[1]);
                if !(id.is_finite() && us.is_finite()) {
                    return MAV_RESULT_DENIED;
                }
                let Some(s) = self.streams.iter_mut().find(|s| s.id == id as u32) else {
                    return MAV_RESULT_UNSUPPORTED;
                };
                let default = STREAMS.iter().find(|d| d.0 == s.id).map(|d| d.1).unwrap_or(1.0);
                s.interval = if us < 0.0 {
                    0.0
                } else if us == 0.0 {
                    default
                } else {
                    (us as f64 * 1e-6).max(0.001)
                };
                s.next = now;
                MAV_RESULT_ACCEPTED
            }
            MAV_CMD_REQUEST_MESSAGE => {
                if !p[0].is_finite() {
                    return MAV_RESULT_DENIED;
                }
                match self.message(p[0] as u32) {
                    Some(m) => {
                        out.push(Out { dest: Dest::Peer(peer), msg: m });
                        MAV_RESULT_ACCEPTED
                    }
                    None => MAV_RESULT_UNSUPPORTED,
                }
            }
            MAV_CMD_MISSION_START => {
                if p[0].is_finite() && p[0] >= 0.0 && (p[0] as usize) < self.mission.plan().len() {
                    self.mission.set_current(p[0] as u16);
                }
                match self.set_mode(Mode::Mission, now) {
                    Ok(()) => MAV_RESULT_ACCEPTED,
                    Err(r) => r,
                }
            }
            MAV_CMD_DO_SET_HOME => {
                let mut c = self.config;
                if p[0] >= 0.5 {
                    // use the current position: home moves to it in the plane
                    let here = self.position();
                    self.home = Vector2::new(here.x, self.home.y);
                } else {
                    let (lat, lon) = match xy {
                        Some((x, y)) => (x as f64 * 1e-7, y as f64 * 1e-7),
                        None => (p[4] as f64, p[5] as f64),
                    };
                    if !(lat.is_finite()
                        && lon.is_finite()
                        && lat.abs() <= 90.0
                        && lon.abs() <= 180.0
                        && p[6].is_finite())
                    {
                        return MAV_RESULT_DENIED;
                    }
                    c.vehicle.home_lat = lat;
                    c.vehicle.home_lon = lon;
                    c.vehicle.home_alt = p[6] as f64;
                    self.apply_config(c, self.cfg);
                }
                out.push(Out { dest: Dest::AllGcs, msg: self.home_position() });
                MAV_RESULT_ACCEPTED
            }
            MAV_CMD_DO_SET_MISSION_CURRENT => {
                if !(p[0].is_finite() && p[0] >= 0.0) {
                    return MAV_RESULT_DENIED;
                }
                if self.mission.set_current(p[0] as u16) {
                    out.push(Out { dest: Dest::AllGcs, msg: self.mission.current_msg() });
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_DENIED
                }
            }
            MAV_CMD_GET_HOME_POSITION => {
                out.push(Out { dest: Dest::Peer(peer), msg: self.home_position() });
                MAV_RESULT_ACCEPTED
            }
            _ => MAV_RESULT_UNSUPPORTED,
        }
    }

    /// SET_POSITION_TARGET_LOCAL_NED: validated, then the active target.
    fn offboard(&mut self, s: &SET_POSITION_TARGET_LOCAL_NED_DATA, now: f64) {
        let bits = s.type_mask.bits();
        let ignore = |b: u16| bits & b != 0;
        let use_pos = !ignore(1) && !ignore(4);
        let use_vel = !ignore(8) && !ignore(32);
        let use_acc = !ignore(64) && !ignore(256) && !ignore(512);
        let vals = [s.x, s.y, s.z, s.vx, s.vy, s.vz, s.afx, s.afy, s.afz];
        let used = |i: usize| match i {
            0..=2 => use_pos,
            3..=5 => use_vel,
            _ => use_acc,
        };
        if (0..9).any(|i| used(i) && !vals[i].is_finite()) {
            self.say(MavSeverity::MAV_SEVERITY_WARNING, "Target refused: not finite");
            return;
        }
        let here = self.position();
        let (mut p, v, a) = (v2(s.x, s.z), v2(s.vx, s.vz), v2(s.afx, s.afz));
        match s.coordinate_frame {
            MavFrame::MAV_FRAME_LOCAL_NED => {}
            // Heading north: body axes are NED axes; position is relative.
            #[allow(deprecated)]
            MavFrame::MAV_FRAME_BODY_NED => p += here,
            other => {
                self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("Target refused: frame {other:?} unsupported"));
                return;
            }
        }
        let absurd = (use_pos && (p - self.home).norm() > self.config.vehicle.target_distance_max)
            || (use_vel && v.norm() > self.config.vehicle.target_speed_max)
            || (use_acc && a.norm() > self.config.vehicle.target_accel_max);
        if absurd {
            self.say(MavSeverity::MAV_SEVERITY_WARNING, "Target refused: out of range");
            return;
        }
        let target = match (use_pos, use_vel) {
            (true, false) => Target::Position(p),
            (true, true) => Target::Trajectory { p, v, a: if use_acc { a } else { Vector2::zeros() } },
            (false, true) => Target::Velocity(v),
            (false, false) => {
                self.say(MavSeverity::MAV_SEVERITY_WARNING, "Target refused: type_mask ignores position and velocity");
                return;
            }
        };
        let mut echo = s.clone();
        echo.x = p.x as f32;
        echo.z = -p.y as f32;
        echo.coordinate_frame = MavFrame::MAV_FRAME_LOCAL_NED;
        self.offboard_target = Some((target, echo));
        self.target_times.push_back(now);
        while self.target_times.len() > 64 || self.target_times.front().is_some_and(|&t| now - t > 2.0) {
            self.target_times.pop_front();
        }
        if self.mode == Mode::Offboard {
            self.guidance.set(target, self.target_time(s.time_boot_ms));
        }
    }

    /// The plant time a target refers to: its `time_boot_ms` when that is
    /// within a second of the vehicle's clock (a sender that knows it, as in
    /// lockstep), else the time it arrived.
    fn target_time(&self, time_boot_ms: u32) -> f64 {
        let now = self.plant_time();
        let t = time_boot_ms as f64 * 1e-3;
        if time_boot_ms > 0 && (t - now).abs() < 1.0 {
            t
        } else {
            now
        }
    }

    /// A frame from the plant: a state gets the control step's setpoint.
    pub fn on_plant(&mut self, msg: &MavMessage, now: f64) -> Vec<Out> {
        let (x, time_usec) = match msg {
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
    pub fn control(&mut self, x: State, time_usec: u64, now: f64) -> Vec<Out> {
        let prev = self.plant.map(|p| p.time_usec);
        self.plant = Some(PlantSample { x, time_usec, wall: now });
        let t = time_usec as f64 * 1e-6;
        let dt = match prev {
            Some(p) if time_usec > p && time_usec - p <= 500_000 => (time_usec - p) as f64 * 1e-6,
            _ => {
                // First state, or a restart / jump of plant time: start the estimator afresh.
                self.estimator = FilterState::default();
                0.01
            }
        };
        let est = estimate(&self.config.estimator, &self.config.model, &self.estimator, &x, dt);
        let r = self.guidance.at(t);
        let cmd = self.cascade.compute(&est.estimate, est.disturbance, &r);
        let input = if self.armed { cmd.input } else { Input::ZERO };
        self.estimator = est.with_applied(input);
        self.last_cmd = cmd;
        self.last_input = input;
        let logic = self.mode_logic(x, t, now);
        let mut out = vec![Out {
            dest: Dest::Plant,
            msg: MavMessage::HIL_ACTUATOR_CONTROLS(ned::actuator_controls(
                input,
                &self.config.model,
                time_usec,
                self.armed,
                self.cfg.lockstep,
            )),
        }];
        out.extend(logic);
        out.extend(self.drain_status());
        out
    }

    /// Land at `x` (descending from where a smooth stop ends).
    fn land_at(&mut self, x: f64, t: f64) {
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
            let settled = self.guidance.settled();
            for a in exec.step(self.mission.plan(), &self.mission.geo, self.home, pos, vel, settled, t) {
                match a {
                    mission_exec::Action::GoTo { goal, speed } => {
                        let sp = speed.unwrap_or(self.guidance.limits.speed_max);
                        self.guidance.at(t);
                        self.guidance.go_to_with_speed(goal, t, sp);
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

    /// Wall-clock duties: heartbeat, telemetry, offboard loss failsafe.
    pub fn tick(&mut self, now: f64) -> Vec<Out> {
        let mut out = Vec::new();
        if self.mode == Mode::Offboard {
            let age = self.target_times.back().map(|&t| now - t).unwrap_or(f64::INFINITY);
            if age > self.config.vehicle.offboard_loss_timeout {
                self.say(MavSeverity::MAV_SEVERITY_WARNING, "Offboard target lost: holding position");
                let _ = self.set_mode(Mode::Hold, now);
            }
        }
        let sends = self.mission.tick(now);
        out.extend(sends.into_iter().map(|((p, _), m)| Out { dest: Dest::Peer(p), msg: m }));
        if now >= self.next_heartbeat {
            out.push(Out { dest: Dest::AllGcs, msg: self.heartbeat() });
            self.next_heartbeat = if self.next_heartbeat == 0.0 { now + 1.0 } else { self.next_heartbeat + 1.0 };
            if self.next_heartbeat < now {
                self.next_heartbeat = now + 1.0;
            }
        }
        for i in 0..self.streams.len() {
            let s = self.streams[i];
            if s.interval > 0.0 && now >= s.next {
                if s.id == 251 {
                    out.extend(self.named_values().into_iter().map(|m| Out { dest: Dest::AllGcs, msg: m }));
                } else if let Some(m) = self.message(s.id) {
                    out.push(Out { dest: Dest::AllGcs, msg: m });
                }
                let next = s.next + s.interval;
                self.streams[i].next = if next < now { now + s.interval } else { next };
            }
        }
        out.extend(self.drain_status());
        out
    }

    fn drain_status(&mut self) -> Vec<Out> {
        self.status.drain(..).map(|(sev, t)| Out { dest: Dest::AllGcs, msg: statustext(sev, &t) }).collect()
    }

    pub fn heartbeat(&self) -> MavMessage {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: self.mode.custom_mode(),
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: base,
            system_status: if self.armed { MavState::MAV_STATE_ACTIVE } else { MavState::MAV_STATE_STANDBY },
            mavlink_version: 3,
        })
    }

    fn home_position(&self) -> MavMessage {
        let g = self.geo();
        MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: (g.lat * 1e7).round() as i32,
            longitude: (g.lon * 1e7).round() as i32,
            altitude: (g.alt * 1000.0).round() as i32,
            x: self.home.x as f32,
            z: -self.home.y as f32,
            q: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        })
    }

    /// One message by id (telemetry or on request).
    fn message(&self, id: u32) -> Option<MavMessage> {
        let ms = (self.plant_time() * 1000.0) as u32;
        let x = self.plant.map(|p| p.x);
        Some(match id {
            0 => self.heartbeat(),
            148 => MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
                flight_sw_version: 0x0001_0000,
                uid: 0x504c_414e_4152, // "PLANAR"
                ..Default::default()
            }),
            242 => self.home_position(),
            32 => {
                let x = x?;
                MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: ms,
                    x: x[0] as f32,
                    y: 0.0,
                    z: -x[1] as f32,
                    vx: x[3] as f32,
                    vy: 0.0,
                    vz: -x[4] as f32,
                })
            }
            30 => {
                let x = x?;
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: ms,
                    pitch: ned::pitch_of(x[2]) as f32,
                    pitchspeed: -x[5] as f32,
                    ..Default::default()
                })
            }
            31 => {
                let x = x?;
                let pitch = ned::pitch_of(x[2]);
                MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                    time_boot_ms: ms,
                    q1: (pitch / 2.0).cos() as f32,
                    q3: (pitch / 2.0).sin() as f32,
                    pitchspeed: -x[5] as f32,
                    ..Default::default()
                })
            }
            85 => {
                let (_, echo) = self.offboard_target.as_ref()?;
                MavMessage::POSITION_TARGET_LOCAL_NED(POSITION_TARGET_LOCAL_NED_DATA {
                    time_boot_ms: ms,
                    x: echo.x,
                    y: echo.y,
                    z: echo.z,
                    vx: echo.vx,
                    vy: echo.vy,
                    vz: echo.vz,
                    afx: echo.afx,
                    afy: echo.afy,
                    afz: echo.afz,
                    yaw: echo.yaw,
                    yaw_rate: echo.yaw_rate,
                    type_mask: echo.type_mask,
                    coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                })
            }
            245 => {
                let landed = match (self.armed, self.mode) {
                    (false, _) => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                    (true, Mode::Takeoff) => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
                    (true, Mode::Land) => MavLandedState::MAV_LANDED_STATE_LANDING,
                    (true, _) => MavLandedState::MAV_LANDED_STATE_IN_AIR,
                };
                MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                    vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                    landed_state: landed,
                })
            }
            1 => MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                load: 0,
                voltage_battery: u16::MAX,
                current_battery: -1,
                battery_remaining: -1,
                ..Default::default()
            }),
            42 => self.mission_current(),
            251 => return None, // sent as a group by `named_values`
            _ => return None,
        })
    }

    /// The controller's inner values as NAMED_VALUE_FLOATs.
    pub fn named_values(&self) -> Vec<MavMessage> {
        let ms = (self.plant_time() * 1000.0) as u32;
        [
            ("V_pos", self.last_cmd.v_pos),
            ("V_att", self.last_cmd.v_att),
            ("slack", self.last_cmd.slack),
            ("qp_us", self.qp_time_us),
        ]
        .iter()
        .map(|(n, v)| {
            MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
                time_boot_ms: ms,
                value: *v as f32,
                name: (*n).into(),
            })
        })
        .collect()
    }
}

#[cfg(test)]
mod tests;
