//! The vehicle as ground stations see it: a pure state machine.
//!
//! `on_gcs`, `on_plant` and `tick` take an event and the wall-clock time in
//! seconds and return the frames to send. No sockets, no clocks: the I/O
//! shell (the daemon) moves frames and time. Ground-station rules (heart
//! beat, offboard stream rate and loss, telemetry intervals) run on the wall
//! clock; control runs on plant time (the state's `time_usec`).
//!
//! Where each message is handled:
//! - [`Vehicle::on_gcs`] (here) dispatches ground-station messages;
//! - `commands.rs`: COMMAND_LONG / COMMAND_INT, SET_MODE's modes, arming;
//! - `offboard.rs`: SET_POSITION_TARGET_LOCAL_NED;
//! - `params.rs`: PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET;
//! - `mission.rs`: the mission protocol (MISSION_*), `mission_item.rs` the
//!   items and their frame, `mission_exec.rs` flies a plan, `mission_file.rs`
//!   reads QGC WPL 110 and `.plan` files;
//! - `telemetry.rs`: HEARTBEAT, streams, REQUEST_MESSAGE replies, STATUSTEXT;
//! - `control.rs`: plant states (ODOMETRY, LOCAL_POSITION_NED + ATTITUDE)
//!   → HIL_ACTUATOR_CONTROLS, and the mode logic that depends on position.

pub mod commands;
mod control;
pub mod fence;
pub mod geofence;
pub mod guidance;
pub mod links;
pub mod mission;
pub mod mission_exec;
pub mod mission_file;
pub mod mission_item;
pub mod modes;
mod nav;
pub mod offboard;
pub mod params;
pub mod snapshot;
pub mod telemetry;

use crate::config::Config;
use crate::control::estimator::FilterState;
use crate::control::{Command, ControlStep, SolverKind};
use crate::reference::PathLimits;
use guidance::{Guidance, Target};
use mavlink::dialects::common::*;
use mavlink::{MavHeader, Message};
pub use modes::Mode;
use nalgebra::Vector2;
use planar_sim::{Input, State};
use std::collections::VecDeque;

/// A ground-station peer, as numbered by the shell.
pub type PeerId = usize;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dest {
    Peer(PeerId),
    /// Every ground-station link (every peer of each).
    AllGcs,
    /// One ground-station link (its streams), by the shell's index.
    Link(usize),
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
    /// What a PX4 simulator's state comes from (`run --nav`).
    pub nav: NavSource,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        Self { sysid: 1, compid: 1, lockstep: true, nav: NavSource::Auto }
    }
}

/// How long the vehicle must have been still before arming to be taken
/// as standing on the ground (and idle there until a takeoff).
pub const GROUND_REST_S: f64 = 0.5;

/// What the vehicle flies from on PX4's simulator API (`run --nav`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NavSource {
    /// ODOMETRY when the simulator sends it (motion capture / vision, as
    /// PX4 takes it), else the navigation filter on HIL_SENSOR and HIL_GPS;
    /// HIL_STATE_QUATERNION alone (no sensors) is flown as ground truth.
    #[default]
    Auto,
    /// ODOMETRY only.
    Odometry,
    /// HIL_STATE_QUATERNION (ground truth) only, as before issue 23.
    Truth,
    /// The navigation filter on HIL_SENSOR and HIL_GPS only; ODOMETRY and
    /// ground truth are logged, never flown.
    Sensors,
}

impl std::str::FromStr for NavSource {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Self::Auto),
            "odometry" => Ok(Self::Odometry),
            "truth" => Ok(Self::Truth),
            "sensors" => Ok(Self::Sensors),
            _ => Err(format!("--nav `{s}`: expected auto, odometry, truth or sensors")),
        }
    }
}

/// Where the plant's states come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateSource {
    /// None yet.
    None,
    /// ODOMETRY (the plant protocol; a PX4 simulator's mocap/vision), or
    /// LOCAL_POSITION_NED + ATTITUDE.
    Odometry,
    /// PX4's simulator API without ODOMETRY: HIL_STATE_QUATERNION.
    GroundTruth,
    /// PX4's simulator API: the navigation filter on HIL_SENSOR and HIL_GPS.
    Sensors,
}

/// The last plant state.
#[derive(Debug, Clone, Copy)]
struct PlantSample {
    x: State,
    time_usec: u64,
    wall: f64,
}

/// Why a mission file could not be loaded at start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LoadMissionError {
    #[error(transparent)]
    File(#[from] mission_file::FileError),
    #[error("item {0}: refused: {1:?}")]
    Refused(usize, MavMissionResult),
    #[error("geofence item {0}: refused: {1:?}")]
    FenceRefused(usize, MavMissionResult),
}

/// The vehicle.
pub struct Vehicle {
    pub cfg: VehicleConfig,
    pub config: Config,
    controller: ControlStep,
    estimator: FilterState,
    guidance: Guidance,
    armed: bool,
    mode: Mode,
    plant: Option<PlantSample>,
    last_cmd: Command,
    last_input: Input,
    /// Wall times of recent offboard targets (rate rule).
    target_times: VecDeque<f64>,
    offboard_target: Option<offboard::Setpoint>,
    home: Vector2<f64>,
    landed_since: Option<f64>,
    /// Each ground-station link's streams and budget, by the shell's
    /// index; and the link each peer is on.
    links: Vec<links::LinkTelemetry>,
    peer_links: Vec<usize>,
    /// When an absurd RADIO_STATUS was last said.
    last_radio_note: Option<f64>,
    /// The plant speaks PX4's simulator API (per-motor outputs).
    px4_api: bool,
    state_source: StateSource,
    /// When a plant time going back was last said.
    last_time_back_note: Option<f64>,
    next_heartbeat: f64,
    step_time_us: f64,
    status: VecDeque<(MavSeverity, String)>,
    statustext_id: u16,
    /// Plants without ODOMETRY: the last ATTITUDE, paired with the next LOCAL_POSITION_NED.
    last_attitude: Option<ATTITUDE_DATA>,
    /// Parameters changed since the shell last saved them.
    params_dirty: bool,
    /// Bumped by each change of `config` ([`Vehicle::config_generation`]).
    config_generation: u64,
    /// Armed on the ground before a takeoff, the rotors idling (PX4's ground idle).
    ground_idle: bool,
    /// Plant time (s) since which the vehicle has been still, and whether it
    /// was still for [`GROUND_REST_S`] when armed: only then is it taken to
    /// be on the ground and idles there (a body armed as it falls, or in
    /// the air, is flown).
    at_rest_since: Option<f64>,
    idle_on_ground: bool,
    /// The navigation filter on a PX4 simulator's sensors ([`nav`]).
    nav: crate::control::nav::NavFilter,
    nav_state: nav::NavState,
    /// The plant's states stopped (see [`Vehicle::tick`]).
    plant_lost: bool,
    /// Consecutive plant states refused as jumps.
    jumps: u32,
    /// AUTO.RTL: the legs still to fly after the climb, the next last.
    rtl: Vec<Vector2<f64>>,
    /// Wall time of the last ground-station HEARTBEAT, and whether the data
    /// link counts as lost.
    last_gcs_heartbeat: Option<f64>,
    link_lost: bool,
    /// The mission protocol endpoint and the stored plan.
    pub mission: mission::MissionProtocol,
    /// Flying the plan (AUTO.MISSION).
    exec: Option<mission_exec::Executor>,
    exec_version: u32,
    /// NAV_TAKEOFF's own height, while the command is applied.
    takeoff_request: Option<f64>,
    /// The plan (version, current item) last flown to its end.
    mission_complete: Option<(u32, u16)>,
    /// DO_CHANGE_SPEED's cruise speed (m/s); `None`: the path speed limit.
    cruise_speed: Option<f64>,
    /// The fence and rally endpoints of the mission protocol (mission_type 1, 2).
    pub fence_proto: mission::MissionProtocol,
    pub rally: mission::MissionProtocol,
    /// The fence in force (from `fence_proto`'s items).
    fence: fence::Fence,
    /// The vehicle has climbed past the fence floor since arming.
    floor_reached: bool,
    fence_state: geofence::FenceState,
    /// The last setpoint refusal said, and when (said once a second per reason).
    last_refusal: Option<(offboard::Refusal, f64)>,
    /// FLIGHT_INFORMATION: plant times of the last arming and of the
    /// takeoff after it, and the number of armings (the flight's id).
    armed_at: Option<f64>,
    took_off_at: Option<f64>,
    flights: u64,
    /// UNIX time (s) of wall time 0, for SYSTEM_TIME; set by the shell
    /// (the core has no clock). `None`: SYSTEM_TIME says 0, unknown.
    pub unix_time_at_start: Option<f64>,
    /// Wall time of the last tick.
    wall_now: f64,
    /// DO_FLIGHTTERMINATION happened: no arming until a reboot.
    terminated: bool,
    /// PREFLIGHT_REBOOT_SHUTDOWN 2 was accepted: the shell stops the daemon.
    shutdown_requested: bool,
    /// The solver the controller was built with (a reboot builds it again).
    solver: SolverKind,
    /// When a setpoint's ignored yaw was last said (every 10 s at most).
    last_yaw_note: Option<f64>,
    /// The attitude setpoint in force (OFFBOARD flies it instead of a
    /// position target while it is newer).
    att_target: Option<offboard::AttitudeTarget>,
}

impl Vehicle {
    pub fn new(config: Config, cfg: VehicleConfig, solver: SolverKind) -> Self {
        let limits = PathLimits::from_config(&config);
        Self {
            cfg,
            config,
            controller: ControlStep::new(&config, solver),
            estimator: FilterState::default(),
            guidance: Guidance::hold(Vector2::zeros(), limits).with_axes(guidance::AxisLimits::of(&config.vehicle)),
            armed: false,
            mode: Mode::Hold,
            plant: None,
            last_cmd: Command::default(),
            last_input: Input::ZERO,
            target_times: VecDeque::new(),
            offboard_target: None,
            home: Vector2::zeros(),
            landed_since: None,
            links: vec![links::LinkTelemetry::new(links::LinkMode::Onboard, links::UDP_DATARATE)],
            peer_links: Vec::new(),
            last_radio_note: None,
            px4_api: false,
            state_source: StateSource::None,
            last_time_back_note: None,
            next_heartbeat: 0.0,
            step_time_us: 0.0,
            status: VecDeque::new(),
            statustext_id: 0,
            last_attitude: None,
            params_dirty: false,
            config_generation: 0,
            ground_idle: false,
            at_rest_since: None,
            idle_on_ground: false,
            nav: crate::control::nav::NavFilter::new(crate::control::nav::NavParams::for_config(
                &config.model,
                &config.nav,
            )),
            nav_state: nav::NavState::default(),
            plant_lost: false,
            jumps: 0,
            rtl: Vec::with_capacity(2),
            last_gcs_heartbeat: None,
            link_lost: false,
            mission: mission::MissionProtocol::new(mission::Geo::of(&config.vehicle)),
            exec: None,
            exec_version: 0,
            mission_complete: None,
            cruise_speed: None,
            takeoff_request: None,
            fence_proto: mission::MissionProtocol::of_type(
                MavMissionType::MAV_MISSION_TYPE_FENCE,
                mission::Geo::of(&config.vehicle),
            ),
            rally: mission::MissionProtocol::of_type(
                MavMissionType::MAV_MISSION_TYPE_RALLY,
                mission::Geo::of(&config.vehicle),
            ),
            fence: fence::Fence::default(),
            floor_reached: false,
            fence_state: geofence::FenceState::default(),
            last_refusal: None,
            armed_at: None,
            took_off_at: None,
            flights: 0,
            unix_time_at_start: None,
            wall_now: 0.0,
            terminated: false,
            shutdown_requested: false,
            solver,
            last_yaw_note: None,
            att_target: None,
        }
    }

    pub fn armed(&self) -> bool {
        self.armed
    }
    pub fn mode(&self) -> Mode {
        self.mode
    }
    /// Whether the plant speaks PX4's simulator API, and where its states come from.
    pub fn plant_api(&self) -> (bool, StateSource) {
        (self.px4_api, self.state_source)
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
    /// The controller's estimator memory after the last control step.
    pub fn filter_state(&self) -> &FilterState {
        &self.estimator
    }
    /// The reference the controller followed at the last plant state.
    pub fn reference(&self) -> crate::reference::RefPoint {
        self.guidance.last()
    }
    /// The active offboard target, if any.
    pub fn offboard_target(&self) -> Option<Target> {
        self.offboard_target.as_ref().map(|t| t.target)
    }
    /// Wall time the shell measured for the last plant state's handling
    /// (µs), reported as NAMED_VALUE_FLOAT `step_us`.
    pub fn set_step_time_us(&mut self, us: f64) {
        self.step_time_us = us;
    }
    /// Where the plane is (home and heading), for missions.
    pub fn geo(&self) -> mission::Geo {
        mission::Geo::of(&self.config.vehicle)
    }

    /// The ground-station links the shell has, in its order (the vehicle
    /// starts with one onboard link at UDP's rate).
    pub fn set_links(&mut self, links: Vec<links::LinkTelemetry>) {
        if !links.is_empty() {
            self.links = links;
        }
    }

    /// Ground-station peer `peer` is on link `link`.
    pub fn set_peer_link(&mut self, peer: PeerId, link: usize) {
        if peer >= self.peer_links.len() {
            self.peer_links.resize(peer + 1, 0);
        }
        self.peer_links[peer] = link.min(self.links.len() - 1);
    }

    fn link_of(&self, peer: PeerId) -> usize {
        self.peer_links.get(peer).copied().unwrap_or(0)
    }

    /// The shell sent `bytes` on ground-station link `link` at `now` (every
    /// frame: the link's budget counts them all).
    pub fn sent(&mut self, link: usize, bytes: usize, now: f64) {
        if let Some(l) = self.links.get_mut(link) {
            l.sent(bytes, now);
        }
    }

    /// A ground-station link's telemetry (its mode, budget, rate).
    pub fn link(&self, link: usize) -> Option<&links::LinkTelemetry> {
        self.links.get(link)
    }

    /// A RADIO_STATUS from `peer`: its link's streams follow the radio's
    /// buffer (PX4's software throttling); an absurd one is ignored, said
    /// at most every 10 s.
    fn on_radio_status(&mut self, peer: PeerId, r: &RADIO_STATUS_DATA, now: f64) {
        let l = self.link_of(peer);
        if self.links[l].radio_status(r.txbuf, now) == links::RadioVerdict::Absurd
            && self.last_radio_note.is_none_or(|t| now - t >= 10.0)
        {
            self.last_radio_note = Some(now);
            self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("RADIO_STATUS ignored: txbuf {} % (0-100)", r.txbuf));
        }
    }

    fn say(&mut self, sev: MavSeverity, text: impl Into<String>) {
        let t = text.into();
        tracing::info!(target: "vehicle", "{t}");
        self.status.push_back((sev, t));
        while self.status.len() > 16 {
            self.status.pop_front();
        }
    }

    fn drain_status(&mut self) -> Vec<Out> {
        let mut out = Vec::new();
        while let Some((sev, t)) = self.status.pop_front() {
            // ids of chunked texts: 1, 2, … (0 is "not chunked")
            self.statustext_id = self.statustext_id.checked_add(1).unwrap_or(1);
            let msgs = telemetry::statustext(sev, &t, self.statustext_id);
            out.extend(msgs.into_iter().map(|msg| Out { dest: Dest::AllGcs, msg }));
        }
        out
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

    /// Load a mission file as the stored plan (its planned home, if any,
    /// becomes the vehicle's geodetic home).
    pub fn load_mission(&mut self, file: &mission_file::MissionFile) -> Result<(), LoadMissionError> {
        let geo = mission_file::check(file, &self.geo())?;
        let mut c = self.config;
        geo.set_home_of(&mut c.vehicle);
        self.apply_config(c, self.cfg);
        if !file.fence.is_empty() {
            self.load_fence(file.fence.clone()).map_err(|(i, e)| LoadMissionError::FenceRefused(i, e))?;
        }
        self.mission.load(file.items.clone()).map_err(|(i, e)| LoadMissionError::Refused(i, e))
    }

    /// Set parameter `i`; accepted values take effect at the next control step.
    pub fn set_param(&mut self, i: usize, value: f64) -> Result<(), params::ParamError> {
        let row = params::all()[i];
        if self.armed && row.key.starts_with("motors.") && value != row.get(&self.config) {
            return Err(params::ParamError::Refused {
                name: row.param.unwrap_or(row.key),
                value,
                field: row.key,
                reason: "cannot change while armed (the motors are in use)".into(),
            });
        }
        if self.armed && row.key == "nav.gps_delay" && value != row.get(&self.config) {
            return Err(params::ParamError::Refused {
                name: row.param.unwrap_or(row.key),
                value,
                field: row.key,
                reason: "cannot change while armed (the navigation filter would start again)".into(),
            });
        }
        let mut c = self.config;
        params::set(i, value, &mut c)?;
        self.apply_config(c, self.cfg);
        Ok(())
    }

    /// Replace the whole configuration (validated by the caller).
    /// How many times [`Vehicle::apply_config`] changed the configuration:
    /// a reader that keeps a copy compares this, not the whole of it, each step.
    pub fn config_generation(&self) -> u64 {
        self.config_generation
    }

    pub fn apply_config(&mut self, c: Config, v: VehicleConfig) {
        if c == self.config && v == self.cfg {
            return;
        }
        if c.nav != self.config.nav || c.model != self.config.model {
            let p = crate::control::nav::NavParams::for_config(&c.model, &c.nav);
            if c.nav.gps_delay != self.config.nav.gps_delay {
                // a new horizon: the filter starts again (only disarmed: set_param refuses it armed)
                self.nav = crate::control::nav::NavFilter::new(p);
            } else {
                self.nav.set_params(p);
            }
        }
        self.config = c;
        self.cfg = v;
        self.config_generation += 1;
        self.controller.set_config(&if self.px4_api { c.with_motors() } else { c });
        self.guidance.limits = PathLimits::from_config(&c);
        self.guidance.axes = guidance::AxisLimits::of(&c.vehicle);
        self.mission.geo = mission::Geo::of(&c.vehicle);
        self.fence_proto.geo = self.mission.geo;
        self.rally.geo = self.mission.geo;
        self.params_dirty = true;
    }

    /// The parameters as `NAME = value` text when they changed since the
    /// last call (for `--params FILE`).
    pub fn take_changed_params(&mut self) -> Option<String> {
        std::mem::take(&mut self.params_dirty).then(|| params::to_text(&self.config))
    }

    /// Is a message with this target (0 = broadcast) for us? Messages
    /// without a target are.
    fn for_us(&self, msg: &MavMessage) -> bool {
        msg.target_system_id().is_none_or(|s| s == 0 || s == self.cfg.sysid)
            && msg.target_component_id().is_none_or(|c| c == 0 || c == self.cfg.compid)
    }

    /// A frame from a ground station: each message to its handler (see the
    /// module documentation for where each lives).
    pub fn on_gcs(&mut self, peer: PeerId, h: &MavHeader, msg: &MavMessage, now: f64) -> Vec<Out> {
        let mut out = Vec::new();
        self.heard_gcs(msg, now);
        if !self.for_us(msg) {
            return out;
        }
        match msg {
            MavMessage::COMMAND_LONG(c) => {
                let p = [c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7];
                let r = self.command(c.command, p, None, peer, &mut out, now);
                out.push(ack(peer, h, c.command, r));
            }
            MavMessage::COMMAND_INT(c) => {
                let p = [c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z];
                let r = self.command(c.command, p, Some((c.x, c.y)), peer, &mut out, now);
                out.push(ack(peer, h, c.command, r));
            }
            MavMessage::SET_MODE(m) => match Mode::from_custom_mode(m.custom_mode) {
                Some(mode) => {
                    let _ = self.set_mode(mode, now);
                }
                None => self.say(MavSeverity::MAV_SEVERITY_WARNING, "Unsupported mode"),
            },
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => self.on_position_target(s, now),
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(g) => self.on_global_target(g, now),
            MavMessage::SET_ATTITUDE_TARGET(a) => self.on_attitude_target(a, now),
            MavMessage::RADIO_STATUS(r) => self.on_radio_status(peer, r, now),
            MavMessage::SET_ACTUATOR_CONTROL_TARGET(_) => self.refused(offboard::Refusal::Actuators, now),
            MavMessage::PARAM_REQUEST_LIST(_) | MavMessage::PARAM_REQUEST_READ(_) | MavMessage::PARAM_SET(_) => {
                self.on_param(peer, msg, &mut out)
            }
            MavMessage::MISSION_COUNT(_)
            | MavMessage::MISSION_REQUEST_LIST(_)
            | MavMessage::MISSION_CLEAR_ALL(_)
            | MavMessage::MISSION_ITEM_INT(_)
            | MavMessage::MISSION_ITEM(_)
            | MavMessage::MISSION_REQUEST_INT(_)
            | MavMessage::MISSION_REQUEST(_)
            | MavMessage::MISSION_ACK(_) => {
                let from = (peer, (h.system_id as u8, h.component_id));
                let sends = match mission::mission_type_of(msg).unwrap_or_default() {
                    MavMissionType::MAV_MISSION_TYPE_MISSION => {
                        let version = self.mission.version;
                        let sends = self.mission.handle(from, msg, now);
                        if self.mission.version != version {
                            let n = self.mission.plan().len();
                            self.say(MavSeverity::MAV_SEVERITY_INFO, format!("Mission: {n} items"));
                            let heading = self.config.vehicle.plane_heading_deg;
                            let yawed = (self.mission.plan().iter())
                                .filter(|it| {
                                    it.command == MavCmd::MAV_CMD_NAV_WAYPOINT
                                        && offboard::yaw_off_plane(it.params[3], heading)
                                })
                                .count();
                            if yawed > 0 {
                                self.say(
                                    MavSeverity::MAV_SEVERITY_INFO,
                                    format!("Mission: yaw of {yawed} items ignored: this vehicle faces MIS_PLANE_HDG"),
                                );
                            }
                            out.push(Out { dest: Dest::AllGcs, msg: self.mission_current() });
                        }
                        sends
                    }
                    MavMissionType::MAV_MISSION_TYPE_FENCE => self.on_fence_message(from, msg, now),
                    MavMissionType::MAV_MISSION_TYPE_RALLY => self.rally.handle(from, msg, now),
                    MavMissionType::MAV_MISSION_TYPE_ALL => self.clear_all(from, msg, now),
                };
                out.extend(sends.into_iter().map(|((p, _), m)| Out { dest: Dest::Peer(p), msg: m }));
            }
            MavMessage::SET_GPS_GLOBAL_ORIGIN(o) => self.on_set_origin(o, &mut out),
            MavMessage::MISSION_SET_CURRENT(m) => {
                if self.mission.set_current(m.seq) {
                    out.push(Out { dest: Dest::AllGcs, msg: self.mission_current() });
                } else {
                    self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("No mission item {}", m.seq));
                }
            }
            _ => {}
        }
        out.extend(self.drain_status());
        out
    }

    /// SET_GPS_GLOBAL_ORIGIN: the local frame's origin is the configured
    /// home location, so it moves that (as DO_SET_HOME with a point does),
    /// when disarmed; armed, it is refused with a STATUSTEXT. Either way
    /// GPS_GLOBAL_ORIGIN answers, as the spec asks.
    fn on_set_origin(&mut self, o: &SET_GPS_GLOBAL_ORIGIN_DATA, out: &mut Vec<Out>) {
        let (lat, lon, alt) = (o.latitude as f64 * 1e-7, o.longitude as f64 * 1e-7, o.altitude as f64 * 1e-3);
        if self.armed {
            self.say(MavSeverity::MAV_SEVERITY_WARNING, "Global origin not moved: armed");
        } else if lat.abs() > 90.0 || lon.abs() > 180.0 {
            self.say(MavSeverity::MAV_SEVERITY_WARNING, "Global origin not moved: latitude or longitude out of range");
        } else {
            let mut c = self.config;
            (c.vehicle.home_lat, c.vehicle.home_lon, c.vehicle.home_alt) = (lat, lon, alt);
            self.apply_config(c, self.cfg);
            self.say(MavSeverity::MAV_SEVERITY_INFO, "Global origin moved");
            out.push(Out { dest: Dest::AllGcs, msg: self.home_position() });
        }
        out.push(Out { dest: Dest::AllGcs, msg: self.gps_global_origin() });
    }

    /// A PREFLIGHT_REBOOT_SHUTDOWN 2 was accepted: the shell should stop
    /// (thrust zeroed, logs flushed), as on SIGTERM.
    pub fn shutdown_requested(&self) -> bool {
        self.shutdown_requested
    }

    /// Wall-clock duties: offboard loss failsafe, mission protocol
    /// timeouts, heartbeat and telemetry.
    pub fn tick(&mut self, now: f64) -> Vec<Out> {
        let mut out = Vec::new();
        self.wall_now = now;
        if self.mode == Mode::Offboard {
            let age = self.target_times.back().map(|&t| now - t).unwrap_or(f64::INFINITY);
            if age > self.config.vehicle.offboard_loss_timeout {
                // COM_OBL_RC_ACT: 3 return, 4 land, else hold (this vehicle's position mode)
                let (mode, what) = match self.config.vehicle.obl_action {
                    3 => (Mode::Rtl, "returning"),
                    4 => (Mode::Land, "landing"),
                    _ => (Mode::Hold, "holding position"),
                };
                self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("Offboard target lost: {what}"));
                if self.set_mode(mode, now).is_err() {
                    let _ = self.set_mode(Mode::Hold, now);
                }
            }
        }
        self.data_link_failsafe(now);
        // The plant link: lost when its last state is older than
        // COM_PLANT_STALE (once there has been one); said once each way.
        let lost = self.plant.is_some() && !self.plant_fresh(now);
        if lost != self.plant_lost {
            self.plant_lost = lost;
            if lost {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Plant link lost: no state");
            } else {
                self.say(MavSeverity::MAV_SEVERITY_INFO, "Plant link back");
            }
        }
        let mut sends = self.mission.tick(now);
        sends.extend(self.fence_proto.tick(now));
        sends.extend(self.rally.tick(now));
        out.extend(sends.into_iter().map(|((p, _), m)| Out { dest: Dest::Peer(p), msg: m }));
        self.telemetry(now, &mut out);
        out.extend(self.drain_status());
        out
    }
}

impl Vehicle {
    /// MISSION_CLEAR_ALL with mission_type ALL clears the plan, the fence
    /// and the rally points (each as its own CLEAR_ALL would; one ACK).
    /// Other messages of type ALL are not a transfer: UNSUPPORTED.
    fn clear_all(&mut self, from: mission::Peer, msg: &MavMessage, now: f64) -> mission::Sends {
        use MavMissionType::*;
        let all = MAV_MISSION_TYPE_ALL;
        let MavMessage::MISSION_CLEAR_ALL(m) = msg else {
            return vec![mission::ack_of(from, all, MavMissionResult::MAV_MISSION_UNSUPPORTED)];
        };
        let mut codes = Vec::with_capacity(3);
        for kind in [MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY] {
            let one = MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA { mission_type: kind, ..m.clone() });
            let sends = match kind {
                MAV_MISSION_TYPE_MISSION => {
                    let s = self.mission.handle(from, &one, now);
                    self.say(MavSeverity::MAV_SEVERITY_INFO, "Mission: 0 items");
                    s
                }
                MAV_MISSION_TYPE_FENCE => self.on_fence_message(from, &one, now),
                _ => self.rally.handle(from, &one, now),
            };
            codes.extend(sends.into_iter().filter_map(|(_, s)| match s {
                MavMessage::MISSION_ACK(a) => Some(a.mavtype),
                _ => None,
            }));
        }
        let code = codes
            .into_iter()
            .find(|c| *c != MavMissionResult::MAV_MISSION_ACCEPTED)
            .unwrap_or(MavMissionResult::MAV_MISSION_ACCEPTED);
        vec![mission::ack_of(from, all, code)]
    }

    /// A ground station's HEARTBEAT keeps the data link alive.
    fn heard_gcs(&mut self, msg: &MavMessage, now: f64) {
        if let MavMessage::HEARTBEAT(h) = msg {
            if h.mavtype == MavType::MAV_TYPE_GCS {
                self.last_gcs_heartbeat = Some(now);
            }
        }
    }

    /// Data-link loss (PX4's COM_DL_LOSS_T, NAV_DLL_ACT, COM_DLL_EXCEPT):
    /// armed, a ground station was heard, none for the timeout → the action,
    /// once; said when it fires and when a ground station is back.
    fn data_link_failsafe(&mut self, now: f64) {
        let v = self.config.vehicle;
        let lost = self.last_gcs_heartbeat.is_some_and(|t| now - t > v.dl_loss_timeout);
        if !lost {
            if self.link_lost {
                self.link_lost = false;
                self.say(MavSeverity::MAV_SEVERITY_INFO, "Data link regained");
            }
            return;
        }
        if self.link_lost || !self.armed {
            return;
        }
        self.link_lost = true;
        let exempt = match self.mode {
            Mode::Mission => v.dll_except & 1 != 0,
            Mode::Hold => v.dll_except & 2 != 0,
            Mode::Offboard => v.dll_except & 4 != 0,
            _ => false,
        };
        let airborne = self.position().y > self.home.y + 0.2;
        let action = match (v.dll_action, exempt) {
            (_, true) | (0, _) => None,
            (1, _) => Some((Mode::Hold, "holding")),
            (2, _) => Some((Mode::Rtl, "returning")),
            (3, _) => Some((Mode::Land, "landing")),
            (6, _) if airborne => Some((Mode::Land, "landing, then disarming")),
            (6, _) => {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Data link lost: disarming");
                self.arm(false, false, now);
                return;
            }
            _ => None,
        };
        match action {
            Some((mode, what)) => {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, format!("Data link lost: {what}"));
                if self.set_mode(mode, now).is_err() {
                    let _ = self.set_mode(Mode::Hold, now);
                }
            }
            None => self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Data link lost"),
        }
    }
}

/// The COMMAND_ACK to the sender of a command.
fn ack(peer: PeerId, h: &MavHeader, command: MavCmd, result: MavResult) -> Out {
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

#[cfg(test)]
mod tests;
