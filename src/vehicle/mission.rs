//! The mission protocol as a pure state machine, one endpoint per
//! mission_type (mission, fence, rally: [`MissionProtocol::of_type`]):
//! upload, download, clear, set current; MISSION_ITEM_INT and the legacy
//! float MISSION_ITEM / MISSION_REQUEST. Wall time is passed in; nothing here
//! does I/O. A new plan replaces the stored one only after a complete, valid
//! upload (each item checked as it comes, the whole by the caller's check
//! when the last has come); any error or timeout leaves the stored plan
//! untouched.
//!
//! Timeouts and retries follow the MAVLink mission protocol: 250 ms per item
//! request, 1.5 s otherwise, 5 retries, then idle.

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

/// The mission protocol endpoint of the vehicle for one mission_type.
#[derive(Debug, Clone)]
pub struct MissionProtocol {
    /// Which mission_type this endpoint stores (and answers with).
    pub kind: MavMissionType,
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
        Self {
            kind: MavMissionType::MAV_MISSION_TYPE_MISSION,
            geo: Geo::default(),
            plan: Vec::new(),
            current: 0,
            state: State::Idle,
            version: 0,
        }
    }
}

/// MISSION_ACK with `code` for `kind`.
pub fn ack_of(peer: Peer, kind: MavMissionType, code: MavMissionResult) -> (Peer, MavMessage) {
    (
        peer,
        MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: peer.1 .0,
            target_component: peer.1 .1,
            mavtype: code,
            mission_type: kind,
            opaque_id: 0,
        }),
    )
}

/// The mission_type of a mission-protocol message (None for others).
pub fn mission_type_of(msg: &MavMessage) -> Option<MavMissionType> {
    match msg {
        MavMessage::MISSION_COUNT(m) => Some(m.mission_type),
        MavMessage::MISSION_REQUEST_LIST(m) => Some(m.mission_type),
        MavMessage::MISSION_CLEAR_ALL(m) => Some(m.mission_type),
        MavMessage::MISSION_ITEM_INT(m) => Some(m.mission_type),
        MavMessage::MISSION_ITEM(m) => Some(m.mission_type),
        MavMessage::MISSION_REQUEST_INT(m) => Some(m.mission_type),
        MavMessage::MISSION_REQUEST(m) => Some(m.mission_type),
        MavMessage::MISSION_ACK(m) => Some(m.mission_type),
        _ => None,
    }
}

/// A check of a whole upload before it is stored: the refused item and why.
pub type WholeCheck<'a> = &'a mut dyn FnMut(&[Item]) -> Result<(), (usize, MavMissionResult)>;

impl MissionProtocol {
    pub fn new(geo: Geo) -> Self {
        Self { geo, ..Default::default() }
    }

    /// An endpoint for `kind` (fence and rally items are checked as such).
    pub fn of_type(kind: MavMissionType, geo: Geo) -> Self {
        Self { kind, geo, ..Default::default() }
    }

    fn ack(&self, peer: Peer, code: MavMissionResult) -> (Peer, MavMessage) {
        ack_of(peer, self.kind, code)
    }

    fn request(&self, peer: Peer, seq: u16, legacy: bool) -> (Peer, MavMessage) {
        let (s, c) = peer.1;
        let mission_type = self.kind;
        let msg = if legacy {
            MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
                seq,
                target_system: s,
                target_component: c,
                mission_type,
            })
        } else {
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: s,
                target_component: c,
                mission_type,
            })
        };
        (peer, msg)
    }

    /// Most items this endpoint stores.
    pub fn max_items(&self) -> usize {
        match self.kind {
            MavMissionType::MAV_MISSION_TYPE_FENCE | MavMissionType::MAV_MISSION_TYPE_RALLY => {
                super::fence::MAX_FENCE_ITEMS
            }
            _ => MAX_ITEMS,
        }
    }

    /// One item on its own, as this endpoint's type has it.
    fn check_item(&self, it: &Item) -> Result<(), MavMissionResult> {
        match self.kind {
            MavMissionType::MAV_MISSION_TYPE_FENCE => super::fence::check_item(it),
            MavMissionType::MAV_MISSION_TYPE_RALLY => super::fence::check_rally_item(it),
            _ => it.check_in(&self.geo),
        }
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
        self.load_checked(items, &mut |_| Ok(()))
    }

    /// [`MissionProtocol::load`] with a check of the whole.
    pub fn load_checked(&mut self, items: Vec<Item>, whole: WholeCheck) -> Result<(), (usize, MavMissionResult)> {
        if items.len() > self.max_items() {
            return Err((self.max_items(), MavMissionResult::MAV_MISSION_NO_SPACE));
        }
        for (i, it) in items.iter().enumerate() {
            self.check_item(it).map_err(|e| (i, e))?;
        }
        whole(&items)?;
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

    /// A mission-protocol message of this endpoint's type from `peer` at
    /// wall time `now` (the caller routes by mission_type).
    pub fn handle(&mut self, peer: Peer, msg: &MavMessage, now: f64) -> Sends {
        self.handle_checked(peer, msg, now, &mut |_| Ok(()))
    }

    /// [`MissionProtocol::handle`] with a check of a complete upload before
    /// it replaces the stored plan (a refusal is the MISSION_ACK's code).
    pub fn handle_checked(&mut self, peer: Peer, msg: &MavMessage, now: f64, whole: WholeCheck) -> Sends {
        use MavMissionResult::*;
        let kind = self.kind;
        let ack = |peer, code| ack_of(peer, kind, code);
        match msg {
            MavMessage::MISSION_COUNT(m) => {
                if self.other_transfer(peer) {
                    return vec![ack(peer, MAV_MISSION_DENIED)];
                }
                if m.count as usize > self.max_items() {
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
                vec![self.request(peer, 0, false)]
            }
            MavMessage::MISSION_ITEM_INT(m) => self.item(peer, Some(Item::from_int(m)), m.seq, false, now, whole),
            MavMessage::MISSION_ITEM(m) => self.item(peer, Item::from_float(m), m.seq, true, now, whole),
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
            mission_type: self.kind,
            opaque_id: 0,
        })
    }

    fn item(
        &mut self,
        peer: Peer,
        item: Option<Item>,
        seq: u16,
        legacy_item: bool,
        now: f64,
        whole: WholeCheck,
    ) -> Sends {
        let checked = item.map(|it| self.check_item(&it).map(|_| it));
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
                    match checked {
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
            Next::Deny => vec![self.ack(peer, MavMissionResult::MAV_MISSION_DENIED)],
            Next::Request(n, l) => vec![self.request(peer, n, l)],
            Next::Fail(code) => {
                self.state = State::Idle;
                vec![self.ack(peer, code)]
            }
            Next::Done => {
                let State::Upload { items, .. } = std::mem::replace(&mut self.state, State::Idle) else {
                    return vec![];
                };
                if let Err((_, code)) = whole(&items) {
                    return vec![self.ack(peer, code)];
                }
                self.plan = items;
                self.current = 0;
                self.version += 1;
                vec![self.ack(peer, MavMissionResult::MAV_MISSION_ACCEPTED)]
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
                    let mut m = it.as_float(peer.1);
                    m.mission_type = self.kind;
                    MavMessage::MISSION_ITEM(m)
                } else {
                    let mut m = it.as_int(peer.1);
                    m.mission_type = self.kind;
                    MavMessage::MISSION_ITEM_INT(m)
                };
                vec![(peer, msg)]
            }
            None => vec![self.ack(peer, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)],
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
                    return vec![self.ack(p, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED)];
                }
                *retries += 1;
                *deadline = now + ITEM_TIMEOUT;
                // alternate the request kind for clients that only answer one of them
                let alt = if *retries % 2 == 0 { !*legacy } else { *legacy };
                let (p, seq) = (*peer, items.len() as u16);
                vec![self.request(p, seq, alt)]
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
