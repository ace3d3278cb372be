//! The mission protocol (mission_type 0) as a pure state machine: upload,
//! download, clear, set current; MISSION_ITEM_INT and the legacy float
//! MISSION_ITEM / MISSION_REQUEST. Wall time is passed in; nothing here does
//! I/O. A new plan replaces the stored one only after a complete, valid
//! upload; any error or timeout leaves the stored plan untouched.
//!
//! Timeouts and retries follow the MAVLink mission protocol: 250 ms per item
//! request, 1.5 s otherwise, 5 retries, then idle. Fence and rally types are
//! answered UNSUPPORTED.

pub use super::mission_item::{supported, Geo, Item, LOCAL_RANGE};
use mavlink::dialects::common::*;

/// Most items a plan may hold (more: MAV_MISSION_NO_SPACE).
pub const MAX_ITEMS: usize = 1000;
pub const ITEM_TIMEOUT: f64 = 0.25;
pub const TIMEOUT: f64 = 1.5;
pub const RETRIES: u32 = 5;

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
                    Next::Request(items.len() as u16, *legacy)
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
            Next::Request(n, l) => vec![request(peer, n, l)],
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
