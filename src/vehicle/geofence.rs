//! The vehicle's geofence: the fence protocol endpoint's checks (PX4's:
//! home inside, the vehicle inside when airborne), the box the controller's
//! barriers and the guidance keep the vehicle in at each step, breach
//! episodes with GF_ACTION taken once, and FENCE_STATUS. Pure (plant and
//! wall time passed in).

use super::fence::{self, breach_type, Fence, Limits};
use super::mission::{self, Peer};
use super::{Dest, Mode, Out, Vehicle};
use mavlink::dialects::common::*;
use nalgebra::Vector2;

/// Where the guidance stops a target, in multiples of CBF_MARGIN inside the
/// fence (the controller's own stop, `control::barrier`).
pub const STOP_INSET_MARGINS: f64 = crate::control::barrier::REFERENCE_INSET_MARGINS;

/// The breach bookkeeping FENCE_STATUS reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FenceState {
    /// The vehicle is outside the fence, or the fence is what stopped its target.
    pub breached: bool,
    pub count: u16,
    pub kind: FenceBreach,
    /// Plant time of the last breach (ms).
    pub time_ms: u32,
}

impl Default for FenceState {
    fn default() -> Self {
        Self { breached: false, count: 0, kind: FenceBreach::FENCE_BREACH_NONE, time_ms: 0 }
    }
}

impl Vehicle {
    /// The fence in force.
    pub fn fence(&self) -> &Fence {
        &self.fence
    }

    /// Replace the fence directly (`run --fence FILE`, a .plan's geoFence):
    /// the same checks as an upload.
    pub fn load_fence(&mut self, items: Vec<mission::Item>) -> Result<(), (usize, MavMissionResult)> {
        let mut check = self.fence_check();
        self.fence_proto.load_checked(items, &mut check)?;
        self.fence_changed();
        Ok(())
    }

    /// The check of a whole fence before it replaces the one in force: the
    /// items make a fence ([`Fence::from_items`]), it contains home, and an
    /// airborne vehicle is inside it. Refusals are said.
    fn fence_check(&self) -> impl FnMut(&[mission::Item]) -> Result<(), (usize, MavMissionResult)> {
        let geo = self.geo();
        let home = if self.armed { self.home } else { self.position() };
        let here = self.position();
        let airborne = self.armed && here.y > self.home.y + 0.2;
        move |items: &[mission::Item]| {
            let f = Fence::from_items(items, &geo)?;
            if f.is_empty() {
                return Ok(());
            }
            let inside = |x: f64| f.allowed.iter().any(|&(a, b)| x >= a && x <= b);
            if !inside(home.x) {
                return Err((items.len().saturating_sub(1), MavMissionResult::MAV_MISSION_DENIED));
            }
            if airborne && !inside(here.x) {
                return Err((items.len().saturating_sub(1), MavMissionResult::MAV_MISSION_DENIED));
            }
            Ok(())
        }
    }

    /// A mission-protocol message of mission_type FENCE.
    pub(super) fn on_fence_message(&mut self, peer: Peer, msg: &MavMessage, now: f64) -> Vec<(Peer, MavMessage)> {
        let version = self.fence_proto.version;
        let mut check = self.fence_check();
        let mut refused = None;
        let sends = self.fence_proto.handle_checked(peer, msg, now, &mut |items| {
            let r = check(items);
            refused = r.err();
            r
        });
        if let Some((_, code)) = refused {
            let why = match code {
                MavMissionResult::MAV_MISSION_DENIED => {
                    if self.armed && self.position().y > self.home.y + 0.2 {
                        "Geofence refused: not around home and vehicle"
                    } else {
                        "Geofence refused: home is outside it"
                    }
                }
                _ => "Geofence refused: invalid polygon",
            };
            self.say(MavSeverity::MAV_SEVERITY_WARNING, why);
        }
        if self.fence_proto.version != version {
            self.fence_changed();
        }
        sends
    }

    fn fence_changed(&mut self) {
        self.fence = Fence::from_items(self.fence_proto.plan(), &self.geo()).unwrap_or_default();
        let n = self.fence.regions.len();
        self.say(
            MavSeverity::MAV_SEVERITY_INFO,
            if n == 0 { "Geofence cleared".to_string() } else { format!("Geofence: {n} regions") },
        );
        self.apply_fence(self.mode);
    }

    /// The parameter limits around home, with the floor held as `mode` has it.
    fn fence_limits(&self, mode: Mode) -> Limits {
        let v = &self.config.vehicle;
        let floor_on = self.armed && self.floor_reached && mode != Mode::Land && v.fence_floor > 0.0;
        Limits {
            home: if self.armed { self.home } else { self.position() },
            max_hor: v.fence_max_hor,
            max_ver: v.fence_max_ver,
            floor: floor_on.then_some(v.fence_floor),
        }
    }

    /// The box for the vehicle where it is now in `mode`, given to the
    /// controller (barrier rows) and the guidance (targets stop inside it).
    pub(super) fn apply_fence(&mut self, mode: Mode) {
        let b = fence::safe_box(Some(&self.fence), self.position().x, &self.fence_limits(mode));
        self.controller.cascade.set_fence(b);
        let inset = STOP_INSET_MARGINS * self.config.controller.barrier_margin;
        self.guidance.set_fence(b, inset);
    }

    /// Before a control step: the floor is held once the vehicle and its
    /// reference have climbed past it (by the stop inset) since arming;
    /// never while landing.
    pub(super) fn fence_before_step(&mut self, p: Vector2<f64>) {
        let above =
            self.home.y + self.config.vehicle.fence_floor + STOP_INSET_MARGINS * self.config.controller.barrier_margin;
        if !self.armed || self.mode == Mode::Land {
            self.floor_reached = false;
        } else if p.y >= above && self.guidance.last().p.y >= above {
            self.floor_reached = true;
        }
        self.apply_fence(self.mode);
    }

    /// After a control step: a breach episode (the vehicle outside, or its
    /// target stopped by the fence) starts → GF_ACTION, once, with a
    /// STATUSTEXT, and FENCE_STATUS; it ends when neither holds.
    pub(super) fn fence_after_step(&mut self, p: Vector2<f64>, t: f64, now: f64, out: &mut Vec<Out>) {
        let Some(b) = self.controller.cascade.fence().copied() else {
            if self.fence_state.breached {
                self.fence_state.breached = false;
                out.push(Out { dest: Dest::AllGcs, msg: self.fence_status() });
            }
            return;
        };
        let outside = breach_type(&b, p);
        let inset = STOP_INSET_MARGINS * self.config.controller.barrier_margin;
        let cut = self.guidance.cut().map(|raw| breach_type(&b.shrunk(inset), raw));
        let kind = match (outside, cut) {
            (FenceBreach::FENCE_BREACH_NONE, Some(k)) => k,
            (k, _) => k,
        };
        let breached = self.armed && kind != FenceBreach::FENCE_BREACH_NONE;
        if breached == self.fence_state.breached {
            return;
        }
        self.fence_state.breached = breached;
        if breached {
            self.fence_state.count = self.fence_state.count.wrapping_add(1);
            self.fence_state.kind = kind;
            self.fence_state.time_ms = (t * 1000.0) as u32;
            self.fence_action(outside != FenceBreach::FENCE_BREACH_NONE, now);
        }
        out.push(Out { dest: Dest::AllGcs, msg: self.fence_status() });
    }

    /// GF_ACTION, once per breach episode: 1 warning, 2 hold (the guidance
    /// still stops at the fence), 3 return, 5 land; 0 nothing.
    fn fence_action(&mut self, outside: bool, now: f64) {
        let what = if outside { "Geofence breached" } else { "Geofence: target outside" };
        match self.config.vehicle.fence_action {
            1 => self.say(MavSeverity::MAV_SEVERITY_WARNING, what),
            2 => {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, format!("{what}: holding"));
                if self.mode != Mode::Hold && self.mode != Mode::Land {
                    // Hold without a new stop: the reference goes on to the
                    // point inside the fence it was given.
                    self.say(MavSeverity::MAV_SEVERITY_INFO, format!("Mode {}", Mode::Hold.name()));
                    self.mode = Mode::Hold;
                    self.exec = None;
                    self.rtl.clear();
                }
            }
            3 => {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, format!("{what}: returning"));
                if self.mode != Mode::Rtl && self.set_mode(Mode::Rtl, now).is_err() {
                    let _ = self.set_mode(Mode::Hold, now);
                }
            }
            5 => {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, format!("{what}: landing"));
                if self.mode != Mode::Land {
                    let _ = self.set_mode(Mode::Land, now);
                }
            }
            _ => {}
        }
    }

    pub(super) fn fence_status(&self) -> MavMessage {
        let s = &self.fence_state;
        MavMessage::FENCE_STATUS(FENCE_STATUS_DATA {
            breach_time: s.time_ms,
            breach_count: s.count,
            breach_status: s.breached as u8,
            breach_type: s.kind,
            breach_mitigation: FenceMitigate::FENCE_MITIGATE_VEL_LIMIT,
        })
    }
}
