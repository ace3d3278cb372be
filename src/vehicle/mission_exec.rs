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
    /// Fly through the point toward `next` without stopping (a waypoint
    /// with no hold time, followed by another position item), as PX4 does.
    PassThrough { goal: Vector2<f64>, next: Vector2<f64>, speed: Option<f64> },
    /// Descend at x and land (then disarm).
    Land { x: f64 },
    /// Item `seq` is now the current one.
    Current(u16),
    /// Item `seq` was reached.
    Reached(u16),
    /// Stop where the reference is and wait there (NAV_DELAY).
    Hold,
    /// The last item is done: hold.
    Finished,
}

/// What the executor knows of the vehicle and its reference each step.
#[derive(Debug, Clone, Copy, Default)]
pub struct Follower {
    pub pos: Vector2<f64>,
    pub vel: Vector2<f64>,
    /// The reference has come to rest at the commanded goal.
    pub settled: bool,
    /// The reference has just flown through the commanded goal (a
    /// [`Action::PassThrough`] leg ended).
    pub passed: bool,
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
    /// The current item is flown through, not to a stop.
    passing: bool,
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
    /// The cruise speed of the legs from now on (DO_CHANGE_SPEED as a command).
    pub fn set_speed(&mut self, speed: Option<f64>) {
        self.speed = speed;
    }

    /// Start at item `first`.
    pub fn start(plan_len: usize, first: u16) -> Self {
        Self { idx: first as usize, jumps: vec![None; plan_len], ..Default::default() }
    }

    /// The goal of the next position item after the current one, following
    /// speed changes and the jumps that are still to be taken, if the
    /// vehicle can fly on to it without stopping (a waypoint or a loiter).
    fn next_position(&self, plan: &[Item], geo: &Geo, here: Vector2<f64>) -> Option<Vector2<f64>> {
        let mut j = self.idx + 1;
        for _ in 0..plan.len() {
            let it = plan.get(j)?;
            match it.command {
                MavCmd::MAV_CMD_DO_CHANGE_SPEED => j += 1,
                MavCmd::MAV_CMD_DO_JUMP => {
                    let initial = if it.params[1].is_finite() { it.params[1] as i32 } else { 0 };
                    let left = self.jumps.get(j).copied().flatten().unwrap_or(initial);
                    let target = it.params[0] as usize;
                    j = if left != 0 && target < plan.len() { target } else { j + 1 };
                }
                MavCmd::MAV_CMD_NAV_WAYPOINT | MavCmd::MAV_CMD_NAV_LOITER_TIME | MavCmd::MAV_CMD_NAV_LOITER_UNLIM
                    if it.has_position() =>
                {
                    return Some(goal_of(it, geo, here));
                }
                _ => return None,
            }
        }
        None
    }

    /// One step on plant time `t` with the vehicle and its reference as `f`
    /// says. An item flown to a stop counts as reached when the reference
    /// has come to rest at it with the vehicle within the acceptance radius
    /// and slow; an item flown through, when the reference passes it with
    /// the vehicle within the radius (otherwise the reference stops there
    /// and the first rule applies).
    pub fn step(&mut self, plan: &[Item], geo: &Geo, home: Vector2<f64>, f: Follower, t: f64) -> Vec<Action> {
        let Follower { pos, vel, settled, passed } = f;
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
                MavCmd::MAV_CMD_NAV_DELAY => {
                    // wait param1 seconds where the vehicle is, then go on
                    if !self.commanded {
                        self.commanded = true;
                        self.hold_until = Some(t + it.params[0].max(0.0) as f64);
                        out.push(Action::Hold);
                        return out;
                    }
                    if self.hold_until.is_some_and(|until| t < until) {
                        return out;
                    }
                    out.push(Action::Reached(it.seq));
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
                    if *left != 0 && target < plan.len() {
                        if *left > 0 {
                            *left -= 1;
                        }
                        self.idx = target;
                        self.commanded = false;
                        self.passing = false;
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
                    _ => {
                        let goal = goal_of(it, geo, pos);
                        let no_hold = !(it.params[0] > 0.0);
                        let next = (it.command == MavCmd::MAV_CMD_NAV_WAYPOINT && no_hold && it.has_position())
                            .then(|| self.next_position(plan, geo, pos))
                            .flatten();
                        self.passing = next.is_some();
                        match next {
                            Some(next) => out.push(Action::PassThrough { goal, next, speed: self.speed }),
                            None => out.push(Action::GoTo { goal, speed: self.speed }),
                        }
                    }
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
            let slow = vel.norm() < ARRIVAL_SPEED;
            let arrived = match it.command {
                MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => {
                    settled && slow && (pos.x - home.x).abs() < radius.max(ACCEPT_RADIUS)
                }
                _ => (pos - goal).norm() < radius && ((self.passing && passed) || (settled && slow)),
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
        self.passing = false;
        self.hold_until = None;
        if self.idx < plan.len() {
            out.push(Action::Current(self.idx as u16));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::MavFrame;

    fn it(seq: u16, command: MavCmd, x_m: f64, alt: f32, p1: f32, p2: f32) -> Item {
        Item {
            seq,
            frame: MavFrame::MAV_FRAME_LOCAL_NED,
            command,
            autocontinue: 1,
            params: [p1, p2, 0.0, 0.0],
            x: (x_m * 1e4) as i32,
            y: 0,
            z: -alt,
        }
    }

    /// Drive the executor with a vehicle that is always exactly at the goal
    /// it was last sent to (an ideal follower), collecting actions.
    fn run(plan: &[Item], steps: usize) -> Vec<Action> {
        run_timed(plan, steps).into_iter().map(|(_, a)| a).collect()
    }

    /// The same, each action with the plant time it was taken at.
    fn run_timed(plan: &[Item], steps: usize) -> Vec<(f64, Action)> {
        let geo = Geo::default();
        let mut e = Executor::start(plan.len(), 0);
        let mut pos = Vector2::new(0.0, 0.0);
        let mut all = Vec::new();
        for k in 0..steps {
            let t = k as f64 * 0.1;
            let f = Follower { pos, settled: true, passed: true, ..Default::default() };
            let acts = e.step(plan, &geo, Vector2::zeros(), f, t);
            for a in &acts {
                if let Action::GoTo { goal, .. } | Action::PassThrough { goal, .. } = a {
                    pos = *goal;
                }
            }
            all.extend(acts.into_iter().map(|a| (t, a)));
            if e.finished {
                break;
            }
        }
        all
    }

    fn reached(a: &[Action]) -> Vec<u16> {
        a.iter().filter_map(|x| if let Action::Reached(s) = x { Some(*s) } else { None }).collect()
    }

    #[test]
    fn jump_repeats_and_loiter_time_holds() {
        let plan = [
            it(0, MavCmd::MAV_CMD_NAV_WAYPOINT, 1.0, 5.0, 0.0, 0.0),
            it(1, MavCmd::MAV_CMD_NAV_LOITER_TIME, 2.0, 5.0, 1.0, 0.0),
            it(2, MavCmd::MAV_CMD_DO_JUMP, 0.0, 0.0, 0.0, 2.0), // back to 0, twice
            it(3, MavCmd::MAV_CMD_NAV_WAYPOINT, 3.0, 5.0, 0.0, 0.0),
        ];
        let timed = run_timed(&plan, 500);
        let a: Vec<Action> = timed.iter().map(|(_, a)| a.clone()).collect();
        assert_eq!(reached(&a), vec![0, 1, 0, 1, 0, 1, 3]);
        assert_eq!(a.last(), Some(&Action::Finished));
        // each pass: the loiter holds its 1 s, then the jump goes back to item 0
        // (twice), the third time on to item 3
        let loiters: Vec<usize> = (0..a.len()).filter(|&i| a[i] == Action::Reached(1)).collect();
        assert_eq!(loiters.len(), 3);
        for (pass, &i) in loiters.iter().enumerate() {
            let j = i + a[i..].iter().position(|x| *x == Action::Current(2)).unwrap();
            let held = timed[j].0 - timed[i].0;
            assert!((held - 1.0).abs() < 0.15, "pass {pass}: loiter held {held} s");
            let after = if pass < 2 { Action::Current(0) } else { Action::Current(3) };
            assert_eq!(a[j + 1], after, "pass {pass}: after the jump item");
        }
    }

    #[test]
    fn change_speed_is_applied_to_later_goals_and_unlimited_loiter_never_ends() {
        let plan = [
            it(0, MavCmd::MAV_CMD_DO_CHANGE_SPEED, 0.0, 0.0, 1.0, 2.5),
            it(1, MavCmd::MAV_CMD_NAV_WAYPOINT, 4.0, 5.0, 0.0, 0.0),
            it(2, MavCmd::MAV_CMD_NAV_LOITER_UNLIM, 4.0, 6.0, 0.0, 0.0),
            it(3, MavCmd::MAV_CMD_NAV_WAYPOINT, 0.0, 5.0, 0.0, 0.0),
        ];
        let a = run(&plan, 300);
        // flown through on to the loiter, at the new speed
        let (goal, next) = (Vector2::new(4.0, 5.0), Vector2::new(4.0, 6.0));
        assert!(a.contains(&Action::PassThrough { goal, next, speed: Some(2.5) }));
        assert_eq!(reached(&a), vec![1, 2], "the unlimited loiter holds");
        assert!(!a.contains(&Action::Finished));
    }

    fn at(pos: Vector2<f64>, vel: Vector2<f64>, settled: bool, passed: bool) -> Follower {
        Follower { pos, vel, settled, passed }
    }

    #[test]
    fn not_reached_until_settled_and_inside_the_radius() {
        let plan = [it(0, MavCmd::MAV_CMD_NAV_WAYPOINT, 5.0, 5.0, 0.0, 0.5)];
        let geo = Geo::default();
        let mut e = Executor::start(1, 0);
        let (zero, near) = (Vector2::zeros(), Vector2::new(4.7, 5.0));
        let acts = e.step(&plan, &geo, zero, at(zero, zero, true, false), 0.0);
        assert_eq!(acts, vec![Action::GoTo { goal: Vector2::new(5.0, 5.0), speed: None }], "the last item stops");
        assert!(reached(&e.step(&plan, &geo, zero, at(near, zero, false, false), 0.1)).is_empty(), "reference moving");
        assert!(reached(&e.step(&plan, &geo, zero, at(near, zero, false, true), 0.15)).is_empty(), "not a pass item");
        assert!(
            reached(&e.step(&plan, &geo, zero, at(near, Vector2::new(1.0, 0.0), true, false), 0.2)).is_empty(),
            "too fast"
        );
        assert_eq!(reached(&e.step(&plan, &geo, zero, at(near, zero, true, false), 0.3)), vec![0]);
    }

    #[test]
    fn a_waypoint_without_hold_is_passed_through_inside_its_radius() {
        let plan = [
            it(0, MavCmd::MAV_CMD_NAV_WAYPOINT, 5.0, 5.0, 0.0, 0.5),
            it(1, MavCmd::MAV_CMD_DO_CHANGE_SPEED, 0.0, 0.0, 1.0, 3.0),
            it(2, MavCmd::MAV_CMD_NAV_WAYPOINT, 10.0, 6.0, 2.0, 0.5), // holds 2 s
            it(3, MavCmd::MAV_CMD_NAV_WAYPOINT, 12.0, 6.0, 0.0, 0.5),
        ];
        let geo = Geo::default();
        let mut e = Executor::start(plan.len(), 0);
        let zero = Vector2::zeros();
        let (w0, w2) = (Vector2::new(5.0, 5.0), Vector2::new(10.0, 6.0));
        let fast = Vector2::new(2.0, 0.0);
        let acts = e.step(&plan, &geo, zero, at(zero, zero, true, false), 0.0);
        assert_eq!(
            acts,
            vec![Action::PassThrough { goal: w0, next: w2, speed: None }],
            "through 0, past the speed change, on to 2"
        );
        // the leg ended, but the vehicle is outside the radius: not yet
        assert!(reached(&e.step(&plan, &geo, zero, at(Vector2::new(4.0, 5.0), fast, false, true), 1.0)).is_empty());
        // inside, moving fast, the reference passing: reached, and on to item 2 (a hold: flown to a stop)
        let acts = e.step(&plan, &geo, zero, at(Vector2::new(4.8, 5.0), fast, false, true), 1.1);
        assert_eq!(
            acts,
            vec![
                Action::Reached(0),
                Action::Current(1),
                Action::Current(2),
                Action::GoTo { goal: w2, speed: Some(3.0) },
            ]
        );
        // a hold item is not reached by passing it
        assert!(reached(&e.step(&plan, &geo, zero, at(w2, fast, false, true), 2.0)).is_empty());
        assert_eq!(reached(&e.step(&plan, &geo, zero, at(w2, zero, true, false), 2.1)), vec![2]);
        // the last waypoint stops
        let acts = e.step(&plan, &geo, zero, at(w2, zero, true, false), 4.2);
        assert!(acts.contains(&Action::GoTo { goal: Vector2::new(12.0, 6.0), speed: Some(3.0) }), "{acts:?}");
    }

    #[test]
    fn the_next_position_follows_a_jump_that_is_still_to_be_taken() {
        let plan = [
            it(0, MavCmd::MAV_CMD_NAV_WAYPOINT, 1.0, 5.0, 0.0, 0.0),
            it(1, MavCmd::MAV_CMD_NAV_WAYPOINT, 2.0, 5.0, 0.0, 0.0),
            it(2, MavCmd::MAV_CMD_DO_JUMP, 0.0, 0.0, 0.0, 1.0), // back to 0 once
            it(3, MavCmd::MAV_CMD_NAV_LAND, 3.0, 0.0, 0.0, 0.0),
        ];
        let a = run(&plan, 200);
        let passes: Vec<(f64, f64)> = a
            .iter()
            .filter_map(|x| if let Action::PassThrough { goal, next, .. } = x { Some((goal.x, next.x)) } else { None })
            .collect();
        // 0 → 1, 1 → (jump) 0, 0 → 1; then 1 is followed by the land: it stops
        assert_eq!(passes, vec![(1.0, 2.0), (2.0, 1.0), (1.0, 2.0)]);
        assert!(a.contains(&Action::GoTo { goal: Vector2::new(2.0, 5.0), speed: None }));
        assert_eq!(reached(&a), vec![0, 1, 0, 1]);
    }
}
