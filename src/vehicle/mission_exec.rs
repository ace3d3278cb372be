//! Flying a stored plan (AUTO.MISSION), pure: items become planar goals,
//! arrivals are detected on plant time, and the executor says what the
//! vehicle should do next.

use super::mission::{Geo, Item};
use mavlink::dialects::common::MavCmd;
use nalgebra::Vector2;

/// Default acceptance radius when an item gives none (m).
pub const ACCEPT_RADIUS: f64 = 0.1;
/// Speed below which an arrival counts (m/s).
pub const ARRIVAL_SPEED: f64 = 0.3;

/// What the executor wants from the vehicle.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Fly to the point (x, altitude) under this speed limit.
    GoTo { goal: Vector2<f64>, speed: Option<f64> },
    /// Descend at x and land (then disarm).
    Land { x: f64 },
    /// Item `seq` is now the current one.
    Current(u16),
    /// Item `seq` was reached.
    Reached(u16),
    /// The last item is done: hold.
    Finished,
}

#[derive(Debug, Clone, Default)]
pub struct Executor {
    idx: usize,
    /// The current item's goal was commanded.
    commanded: bool,
    /// Time the current item's hold ends (after arrival).
    hold_until: Option<f64>,
    /// Remaining repeats of each DO_JUMP, by index.
    jumps: Vec<Option<i32>>,
    speed: Option<f64>,
    pub finished: bool,
}

fn goal_of(it: &Item, geo: &Geo, here: Vector2<f64>) -> Vector2<f64> {
    match geo.planar(it) {
        Some((x, alt, _)) if it.has_position() => Vector2::new(x, alt),
        Some((_, alt, _)) => Vector2::new(here.x, alt),
        None => here,
    }
}

impl Executor {
    /// Start at item `first`.
    pub fn start(plan_len: usize, first: u16) -> Self {
        Self { idx: first as usize, jumps: vec![None; plan_len], ..Default::default() }
    }

    pub fn index(&self) -> usize {
        self.idx
    }

    /// One step on plant time `t` with the vehicle at `pos` moving at `vel`.
    /// `settled`: the reference has come to rest at the commanded goal (paths are
    /// rest to rest, so an item counts as reached only then, with the vehicle
    /// within the acceptance radius and slow).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        plan: &[Item],
        geo: &Geo,
        home: Vector2<f64>,
        pos: Vector2<f64>,
        vel: Vector2<f64>,
        settled: bool,
        t: f64,
    ) -> Vec<Action> {
        let mut out = Vec::new();
        // Bounded: DO_ commands and jumps are taken in the same step.
        for _ in 0..plan.len() + 2 {
            if self.finished {
                return out;
            }
            let Some(it) = plan.get(self.idx) else {
                self.finished = true;
                out.push(Action::Finished);
                return out;
            };
            match it.command {
                MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                    if it.params[1].is_finite() && it.params[1] > 0.0 {
                        self.speed = Some(it.params[1] as f64);
                    }
                    self.next(&mut out, plan);
                    continue;
                }
                MavCmd::MAV_CMD_DO_JUMP => {
                    let left = self.jumps[self.idx].get_or_insert(if it.params[1].is_finite() {
                        it.params[1] as i32
                    } else {
                        0
                    });
                    let target = it.params[0] as usize;
                    if (*left > 0 || *left < 0) && target < plan.len() {
                        if *left > 0 {
                            *left -= 1;
                        }
                        self.idx = target;
                        self.commanded = false;
                        self.hold_until = None;
                        out.push(Action::Current(self.idx as u16));
                    } else {
                        self.jumps[self.idx] = None; // a later pass through restarts the count
                        self.next(&mut out, plan);
                    }
                    continue;
                }
                _ => {}
            }
            if !self.commanded {
                self.commanded = true;
                match it.command {
                    MavCmd::MAV_CMD_NAV_LAND => {
                        let x = if it.has_position() { goal_of(it, geo, pos).x } else { pos.x };
                        out.push(Action::Land { x });
                    }
                    MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => out
                        .push(Action::GoTo { goal: Vector2::new(home.x, pos.y.max(home.y + 1.0)), speed: self.speed }),
                    _ => out.push(Action::GoTo { goal: goal_of(it, geo, pos), speed: self.speed }),
                }
                return out;
            }
            // Arrival.
            let goal = match it.command {
                MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => Vector2::new(home.x, pos.y),
                MavCmd::MAV_CMD_NAV_LAND => return out, // the land logic ends the flight
                _ => goal_of(it, geo, pos),
            };
            let radius = if it.command == MavCmd::MAV_CMD_NAV_WAYPOINT && it.params[1] > 0.0 {
                it.params[1] as f64
            } else {
                ACCEPT_RADIUS
            };
            let arrived = settled
                && match it.command {
                    MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                        (pos.x - home.x).abs() < radius.max(ACCEPT_RADIUS) && vel.norm() < ARRIVAL_SPEED
                    }
                    _ => (pos - goal).norm() < radius && vel.norm() < ARRIVAL_SPEED,
                };
            if !arrived && self.hold_until.is_none() {
                return out;
            }
            let hold = match it.command {
                MavCmd::MAV_CMD_NAV_WAYPOINT | MavCmd::MAV_CMD_NAV_LOITER_TIME => it.params[0].max(0.0) as f64,
                MavCmd::MAV_CMD_NAV_LOITER_UNLIM => f64::INFINITY,
                _ => 0.0,
            };
            match self.hold_until {
                None => {
                    out.push(Action::Reached(it.seq));
                    self.hold_until = Some(t + hold);
                    if hold > 0.0 {
                        return out;
                    }
                }
                Some(until) if t < until => return out,
                Some(_) => {}
            }
            if it.command == MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH {
                // RTL ends with a landing at home.
                self.hold_until = None;
                out.push(Action::Land { x: home.x });
                self.finished = true;
                return out;
            }
            self.next(&mut out, plan);
        }
        out
    }

    fn next(&mut self, out: &mut Vec<Action>, plan: &[Item]) {
        self.idx += 1;
        self.commanded = false;
        self.hold_until = None;
        if self.idx < plan.len() {
            out.push(Action::Current(self.idx as u16));
        }
    }
}
