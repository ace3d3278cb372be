//! The mission protocol (mission_type 0) as a pure state machine: upload,
//! download, clear, set current; MISSION_ITEM_INT and the legacy float
//! MISSION_ITEM / MISSION_REQUEST. Wall time is passed in; nothing here does
//! I/O. A new plan replaces the stored one only after a complete, valid
//! upload; any error or timeout leaves the stored plan untouched.
//!
//! Timeouts and retries follow the MAVLink mission protocol: 250 ms per item
//! request, 1.5 s otherwise, 5 retries, then idle. Fence and rally types are
//! answered UNSUPPORTED.

use crate::config::VehicleSettings;
use mavlink::dialects::common::*;

/// Most items a plan may hold (more: MAV_MISSION_NO_SPACE).
pub const MAX_ITEMS: usize = 1000;
pub const ITEM_TIMEOUT: f64 = 0.25;
pub const TIMEOUT: f64 = 1.5;
pub const RETRIES: u32 = 5;
/// Items farther than this from the origin (m, local frames) are refused.
pub const LOCAL_RANGE: f64 = 5_000.0;

/// Where the plane is: home in geodetic coordinates, the heading of the
/// vertical plane, and how far off it an item may be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geo {
    /// Home latitude, longitude (deg) and altitude AMSL (m).
    pub lat: f64,
    pub lon: f64,
    pub alt: f64,
    /// Heading of the plane (deg from north): planar +x points this way.
    pub heading_deg: f64,
    /// Largest distance of an item from the plane (m).
    pub plane_tolerance: f64,
}

impl Default for Geo {
    fn default() -> Self {
        Self::of(&VehicleSettings::default())
    }
}

const EARTH_RADIUS: f64 = 6_371_000.0;

impl Geo {
    /// The plane the vehicle's settings describe.
    pub fn of(v: &VehicleSettings) -> Self {
        Self {
            lat: v.home_lat,
            lon: v.home_lon,
            alt: v.home_alt,
            heading_deg: v.plane_heading_deg,
            plane_tolerance: v.plane_tolerance,
        }
    }

    /// Write this geo's home into the settings (heading and tolerance stay).
    pub fn set_home_of(&self, v: &mut VehicleSettings) {
        v.home_lat = self.lat;
        v.home_lon = self.lon;
        v.home_alt = self.alt;
    }

    /// (north, east) of a lat/lon (degE7) relative to home, equirectangular
    /// (good to millimetres over the few kilometres a planar mission spans).
    pub fn north_east(&self, lat_e7: i32, lon_e7: i32) -> (f64, f64) {
        let (lat, lon) = (lat_e7 as f64 * 1e-7, lon_e7 as f64 * 1e-7);
        let n = (lat - self.lat).to_radians() * EARTH_RADIUS;
        let e = (lon - self.lon).to_radians() * EARTH_RADIUS * self.lat.to_radians().cos();
        (n, e)
    }

    /// degE7 of a (north, east) offset from home (inverse of `north_east`).
    pub fn lat_lon(&self, n: f64, e: f64) -> (i32, i32) {
        let lat = self.lat + (n / EARTH_RADIUS).to_degrees();
        let lon = self.lon + (e / (EARTH_RADIUS * self.lat.to_radians().cos())).to_degrees();
        ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
    }

    /// (along the plane, off the plane) of a (north, east) offset.
    pub fn in_plane(&self, n: f64, e: f64) -> (f64, f64) {
        let (s, c) = self.heading_deg.to_radians().sin_cos();
        (n * c + e * s, -n * s + e * c)
    }

    /// An item's planar (x, altitude) and its distance off the plane;
    /// None for items without a position.
    pub fn planar(&self, it: &Item) -> Option<(f64, f64, f64)> {
        #[allow(deprecated)]
        match it.frame {
            MavFrame::MAV_FRAME_LOCAL_NED => {
                let (x, off) = self.in_plane(it.x as f64 * 1e-4, it.y as f64 * 1e-4);
                Some((x, -(it.z as f64), off))
            }
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => {
                let (n, e) = self.north_east(it.x, it.y);
                let (x, off) = self.in_plane(n, e);
                Some((x, it.z as f64, off))
            }
            MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => {
                let (n, e) = self.north_east(it.x, it.y);
                let (x, off) = self.in_plane(n, e);
                Some((x, it.z as f64 - self.alt, off))
            }
            _ => None,
        }
    }
}

/// One stored item, in MISSION_ITEM_INT form (local x, y in m × 1e4; global
/// in degE7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Item {
    pub seq: u16,
    pub frame: MavFrame,
    pub command: MavCmd,
    pub autocontinue: u8,
    pub params: [f32; 4],
    pub x: i32,
    pub y: i32,
    pub z: f32,
}

fn is_local(f: MavFrame) -> bool {
    matches!(f, MavFrame::MAV_FRAME_LOCAL_NED)
}

#[allow(deprecated)]
fn is_global(f: MavFrame) -> bool {
    matches!(
        f,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

/// Commands a plan may hold.
pub fn supported(cmd: MavCmd) -> bool {
    use MavCmd::*;
    matches!(
        cmd,
        MAV_CMD_NAV_WAYPOINT
            | MAV_CMD_NAV_LOITER_TIME
            | MAV_CMD_NAV_LOITER_UNLIM
            | MAV_CMD_NAV_TAKEOFF
            | MAV_CMD_NAV_LAND
            | MAV_CMD_NAV_RETURN_TO_LAUNCH
            | MAV_CMD_DO_CHANGE_SPEED
            | MAV_CMD_DO_JUMP
    )
}

impl Item {
    fn from_int(m: &MISSION_ITEM_INT_DATA) -> Self {
        Item {
            seq: m.seq,
            frame: m.frame,
            command: m.command,
            autocontinue: m.autocontinue,
            params: [m.param1, m.param2, m.param3, m.param4],
            x: m.x,
            y: m.y,
            z: m.z,
        }
    }

    /// A legacy float item, scaled to the INT form (None if x or y do not fit).
    fn from_float(m: &MISSION_ITEM_DATA) -> Option<Self> {
        let k = if is_local(m.frame) { 1e4 } else { 1e7 };
        let (x, y) = (m.x as f64 * k, m.y as f64 * k);
        let fits = |v: f64| v.is_finite() && v.abs() < i32::MAX as f64;
        (fits(x) && fits(y)).then(|| Item {
            seq: m.seq,
            frame: m.frame,
            command: m.command,
            autocontinue: m.autocontinue,
            params: [m.param1, m.param2, m.param3, m.param4],
            x: x.round() as i32,
            y: y.round() as i32,
            z: m.z,
        })
    }

    /// Validate against the plane; the error is the MISSION_ACK code that
    /// names what is wrong.
    pub fn check_in(&self, geo: &Geo) -> Result<(), MavMissionResult> {
        self.check()?;
        if self.has_position() {
            if let Some((x, _, off)) = geo.planar(self) {
                if x.abs() > LOCAL_RANGE {
                    return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X);
                }
                if off.abs() > geo.plane_tolerance {
                    // off the plane (east of it for the default heading north)
                    return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y);
                }
            }
        }
        Ok(())
    }

    /// Whether x, y are a position (not for DO_ commands, RTL, or takeoff/land
    /// items that leave them zero meaning "here").
    pub fn has_position(&self) -> bool {
        match self.command {
            MavCmd::MAV_CMD_NAV_WAYPOINT | MavCmd::MAV_CMD_NAV_LOITER_TIME | MavCmd::MAV_CMD_NAV_LOITER_UNLIM => true,
            MavCmd::MAV_CMD_NAV_TAKEOFF | MavCmd::MAV_CMD_NAV_LAND => self.x != 0 || self.y != 0,
            _ => false,
        }
    }

    /// Validate the item on its own; the error is the MISSION_ACK code.
    pub fn check(&self) -> Result<(), MavMissionResult> {
        use MavMissionResult::*;
        if !supported(self.command) {
            return Err(MAV_MISSION_UNSUPPORTED);
        }
        let nav = !matches!(
            self.command,
            MavCmd::MAV_CMD_DO_CHANGE_SPEED | MavCmd::MAV_CMD_DO_JUMP | MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH
        );
        if nav && !(is_local(self.frame) || is_global(self.frame)) {
            return Err(MAV_MISSION_UNSUPPORTED_FRAME);
        }
        let codes = [
            MAV_MISSION_INVALID_PARAM1,
            MAV_MISSION_INVALID_PARAM2,
            MAV_MISSION_INVALID_PARAM3,
            MAV_MISSION_INVALID_PARAM4,
        ];
        for (p, code) in self.params.iter().zip(codes) {
            // NaN is allowed where the spec uses it for "unchanged"; infinities never.
            if p.is_infinite() {
                return Err(code);
            }
        }
        if !self.z.is_finite() || self.z.abs() > 100_000.0 {
            return Err(MAV_MISSION_INVALID_PARAM7);
        }
        if nav && is_local(self.frame) {
            // m × 1e4: MAVProxy's 1e7 scaling of local items lands here.
            if (self.x as f64 * 1e-4).abs() > LOCAL_RANGE {
                return Err(MAV_MISSION_INVALID_PARAM5_X);
            }
            if (self.y as f64 * 1e-4).abs() > LOCAL_RANGE {
                return Err(MAV_MISSION_INVALID_PARAM6_Y);
            }
        }
        if nav && is_global(self.frame) {
            if self.x.unsigned_abs() > 900_000_000 {
                return Err(MAV_MISSION_INVALID_PARAM5_X);
            }
            if self.y.unsigned_abs() > 1_800_000_000 {
                return Err(MAV_MISSION_INVALID_PARAM6_Y);
            }
        }
        if self.command == MavCmd::MAV_CMD_DO_JUMP && !(self.params[0].is_finite() && self.params[0] >= 0.0) {
            return Err(MAV_MISSION_INVALID_PARAM1);
        }
        Ok(())
    }

    pub fn as_int(&self, target: (u8, u8)) -> MISSION_ITEM_INT_DATA {
        MISSION_ITEM_INT_DATA {
            param1: self.params[0],
            param2: self.params[1],
            param3: self.params[2],
            param4: self.params[3],
            x: self.x,
            y: self.y,
            z: self.z,
            seq: self.seq,
            command: self.command,
            target_system: target.0,
            target_component: target.1,
            frame: self.frame,
            current: 0,
            autocontinue: self.autocontinue,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }
    }

    pub fn as_float(&self, target: (u8, u8)) -> MISSION_ITEM_DATA {
        let k = if is_local(self.frame) { 1e-4 } else { 1e-7 };
        MISSION_ITEM_DATA {
            param1: self.params[0],
            param2: self.params[1],
            param3: self.params[2],
            param4: self.params[3],
            x: (self.x as f64 * k) as f32,
            y: (self.y as f64 * k) as f32,
            z: self.z,
            seq: self.seq,
            command: self.command,
            target_system: target.0,
            target_component: target.1,
            frame: self.frame,
            current: 0,
            autocontinue: self.autocontinue,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }
    }
}

/// Who the protocol talks to: a peer id of the shell and its MAVLink ids.
pub type Peer = (usize, (u8, u8));

#[derive(Debug, Clone)]
enum State {
    Idle,
    Upload { peer: Peer, count: u16, items: Vec<Item>, legacy: bool, deadline: f64, retries: u32 },
    Download { peer: Peer, deadline: f64, retries: u32 },
}

/// Messages to send: (peer, message).
pub type Sends = Vec<(Peer, MavMessage)>;

/// The mission protocol endpoint of the vehicle.
#[derive(Debug, Clone)]
pub struct MissionProtocol {
    /// The plane items are checked against.
    pub geo: Geo,
    plan: Vec<Item>,
    current: u16,
    state: State,
    /// Bumped on every change of the stored plan (for the flight logic).
    pub version: u32,
}

impl Default for MissionProtocol {
    fn default() -> Self {
        Self { geo: Geo::default(), plan: Vec::new(), current: 0, state: State::Idle, version: 0 }
    }
}

fn ack(peer: Peer, code: MavMissionResult) -> (Peer, MavMessage) {
    (
        peer,
        MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: peer.1 .0,
            target_component: peer.1 .1,
            mavtype: code,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        }),
    )
}

fn request(peer: Peer, seq: u16, legacy: bool) -> (Peer, MavMessage) {
    let (s, c) = peer.1;
    let msg = if legacy {
        MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
            seq,
            target_system: s,
            target_component: c,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        })
    } else {
        MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: s,
            target_component: c,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        })
    };
    (peer, msg)
}

impl MissionProtocol {
    pub fn new(geo: Geo) -> Self {
        Self { geo, ..Default::default() }
    }

    pub fn plan(&self) -> &[Item] {
        &self.plan
    }
    pub fn current(&self) -> u16 {
        self.current
    }
    pub fn busy(&self) -> bool {
        !matches!(self.state, State::Idle)
    }

    /// Replace the plan directly (e.g. `run --mission FILE`); items are checked.
    pub fn load(&mut self, items: Vec<Item>) -> Result<(), (usize, MavMissionResult)> {
        if items.len() > MAX_ITEMS {
            return Err((MAX_ITEMS, MavMissionResult::MAV_MISSION_NO_SPACE));
        }
        for (i, it) in items.iter().enumerate() {
            it.check_in(&self.geo).map_err(|e| (i, e))?;
        }
        self.plan = items;
        self.current = 0;
        self.version += 1;
        Ok(())
    }

    /// Make `seq` the current item.
    pub fn set_current(&mut self, seq: u16) -> bool {
        if (seq as usize) < self.plan.len() {
            self.current = seq;
            true
        } else {
            false
        }
    }

    fn other_transfer(&self, peer: Peer) -> bool {
        match &self.state {
            State::Upload { peer: p, .. } | State::Download { peer: p, .. } => *p != peer,
            State::Idle => false,
        }
    }

    /// A mission-protocol message from `peer` at wall time `now`.
    pub fn handle(&mut self, peer: Peer, msg: &MavMessage, now: f64) -> Sends {
        use MavMissionResult::*;
        let mission_type = match msg {
            MavMessage::MISSION_COUNT(m) => Some(m.mission_type),
            MavMessage::MISSION_REQUEST_LIST(m) => Some(m.mission_type),
            MavMessage::MISSION_CLEAR_ALL(m) => Some(m.mission_type),
            MavMessage::MISSION_ITEM_INT(m) => Some(m.mission_type),
            MavMessage::MISSION_ITEM(m) => Some(m.mission_type),
            MavMessage::MISSION_REQUEST_INT(m) => Some(m.mission_type),
            MavMessage::MISSION_REQUEST(m) => Some(m.mission_type),
            _ => None,
        };
        if mission_type.is_some_and(|t| t != MavMissionType::MAV_MISSION_TYPE_MISSION) {
            let mut a = ack(peer, MAV_MISSION_UNSUPPORTED);
            if let MavMessage::MISSION_ACK(d) = &mut a.1 {
                d.mission_type = mission_type.unwrap_or_default();
            }
            return vec![a];
        }
        match msg {
            MavMessage::MISSION_COUNT(m) => {
                if self.other_transfer(peer) {
                    return vec![ack(peer, MAV_MISSION_DENIED)];
                }
                if m.count as usize > MAX_ITEMS {
                    self.state = State::Idle;
                    return vec![ack(peer, MAV_MISSION_NO_SPACE)];
                }
                if m.count == 0 {
                    self.state = State::Idle;
                    self.plan.clear();
                    self.current = 0;
                    self.version += 1;
                    return vec![ack(peer, MAV_MISSION_ACCEPTED)];
                }
                self.state = State::Upload {
                    peer,
                    count: m.count,
                    items: Vec::with_capacity(m.count as usize),
                    legacy: false,
                    deadline: now + ITEM_TIMEOUT,
                    retries: 0,
                };
                vec![request(peer, 0, false)]
            }
            MavMessage::MISSION_ITEM_INT(m) => self.item(peer, Some(Item::from_int(m)), m.seq, false, now),
            MavMessage::MISSION_ITEM(m) => self.item(peer, Item::from_float(m), m.seq, true, now),
            MavMessage::MISSION_REQUEST_LIST(_) => {
                if self.other_transfer(peer) {
                    return vec![ack(peer, MAV_MISSION_DENIED)];
                }
                self.state = State::Download { peer, deadline: now + TIMEOUT, retries: 0 };
                vec![(peer, self.count_msg(peer))]
            }
            MavMessage::MISSION_REQUEST_INT(m) => self.send_item(peer, m.seq, false, now),
            MavMessage::MISSION_REQUEST(m) => self.send_item(peer, m.seq, true, now),
            MavMessage::MISSION_ACK(_) => {
                if matches!(&self.state, State::Download { peer: p, .. } if *p == peer) {
                    self.state = State::Idle;
                }
                vec![]
            }
            MavMessage::MISSION_CLEAR_ALL(_) => {
                if self.other_transfer(peer) {
                    return vec![ack(peer, MAV_MISSION_DENIED)];
                }
                self.state = State::Idle;
                self.plan.clear();
                self.current = 0;
                self.version += 1;
                vec![ack(peer, MAV_MISSION_ACCEPTED)]
            }
            _ => vec![],
        }
    }

    fn count_msg(&self, peer: Peer) -> MavMessage {
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: self.plan.len() as u16,
            target_system: peer.1 .0,
            target_component: peer.1 .1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
            opaque_id: 0,
        })
    }

    fn item(&mut self, peer: Peer, item: Option<Item>, seq: u16, legacy_item: bool, now: f64) -> Sends {
        let geo = self.geo;
        enum Next {
            Ignore,
            Deny,
            Rerequest(u16, bool),
            Fail(MavMissionResult),
            Done,
            Request(u16, bool),
        }
        let next = match &mut self.state {
            State::Upload { peer: p, count, items, legacy, deadline, retries } => {
                if *p != peer {
                    Next::Deny
                } else if seq != items.len() as u16 {
                    // duplicate or out of order: drop it, ask again for the one expected
                    Next::Rerequest(items.len() as u16, *legacy)
                } else {
                    *legacy = legacy_item;
                    match item.map(|it| it.check_in(&geo).map(|_| it)) {
                        None => Next::Fail(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X),
                        Some(Err(code)) => Next::Fail(code),
                        Some(Ok(it)) => {
                            items.push(it);
                            *deadline = now + ITEM_TIMEOUT;
                            *retries = 0;
                            if items.len() as u16 == *count {
                                Next::Done
                            } else {
                                Next::Request(items.len() as u16, *legacy)
                            }
                        }
                    }
                }
            }
            _ => Next::Ignore,
        };
        match next {
            Next::Ignore => vec![],
            Next::Deny => vec![ack(peer, MavMissionResult::MAV_MISSION_DENIED)],
            Next::Rerequest(n, l) | Next::Request(n, l) => vec![request(peer, n, l)],
            Next::Fail(code) => {
                self.state = State::Idle;
                vec![ack(peer, code)]
            }
            Next::Done => {
                if let State::Upload { items, .. } = std::mem::replace(&mut self.state, State::Idle) {
                    self.plan = items;
                }
                self.current = 0;
                self.version += 1;
                vec![ack(peer, MavMissionResult::MAV_MISSION_ACCEPTED)]
            }
        }
    }

    fn send_item(&mut self, peer: Peer, seq: u16, legacy: bool, now: f64) -> Sends {
        match &mut self.state {
            State::Download { peer: p, deadline, retries } if *p == peer => {
                *deadline = now + TIMEOUT;
                *retries = 0;
            }
            _ => {}
        }
        match self.plan.get(seq as usize) {
            Some(it) => {
                let msg = if legacy {
                    MavMessage::MISSION_ITEM(it.as_float(peer.1))
                } else {
                    MavMessage::MISSION_ITEM_INT(it.as_int(peer.1))
                };
                vec![(peer, msg)]
            }
            None => vec![ack(peer, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)],
        }
    }

    /// Timeouts: resend the last request (or count), then give up.
    pub fn tick(&mut self, now: f64) -> Sends {
        match &mut self.state {
            State::Idle => vec![],
            State::Upload { peer, items, legacy, deadline, retries, .. } => {
                if now < *deadline {
                    return vec![];
                }
                if *retries >= RETRIES {
                    let p = *peer;
                    self.state = State::Idle;
                    return vec![ack(p, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED)];
                }
                *retries += 1;
                *deadline = now + ITEM_TIMEOUT;
                // alternate the request kind for clients that only answer one of them
                let alt = if *retries % 2 == 0 { !*legacy } else { *legacy };
                vec![request(*peer, items.len() as u16, alt)]
            }
            State::Download { peer, deadline, retries } => {
                if now < *deadline {
                    return vec![];
                }
                if *retries >= RETRIES {
                    self.state = State::Idle; // MAVProxy never sends the final ACK
                    return vec![];
                }
                *retries += 1;
                *deadline = now + TIMEOUT;
                let p = *peer;
                vec![(p, self.count_msg(p))]
            }
        }
    }

    pub fn current_msg(&self) -> MavMessage {
        self.current_msg_with(MissionState::MISSION_STATE_NOT_STARTED)
    }

    /// MISSION_CURRENT with `state` (NO_MISSION whenever the plan is empty).
    pub fn current_msg_with(&self, state: MissionState) -> MavMessage {
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq: self.current,
            total: self.plan.len() as u16,
            mission_state: if self.plan.is_empty() { MissionState::MISSION_STATE_NO_MISSION } else { state },
            ..Default::default()
        })
    }
}

#[cfg(test)]
#[path = "mission_tests.rs"]
mod tests;
