//! The vehicle's flights from sensors against flights from truth and
//! against the physical limit (issue 23, item 4; docs/NAVIGATION.md), in
//! process: no sockets, no clocks, lockstep by construction. planar-sim's
//! emulator on PX4's simulator API with PX4 gazebo-classic's sensor models
//! (`planar_sim::sensors`), the vehicle flying its navigation filter (or
//! ODOMETRY). Each flight arms once the filter allows it, takes off to
//! 5 m, then hovers (60 s scored after 60 s of hover: the steady state),
//! steps to (10, 5) (the 30 s from the step scored against the reference
//! followed), or flies the paper's circle (the last of three laps scored).
//! Used by `examples/nav_vs_limit.rs` (the table) and
//! `tests/nav_closed_loop.rs` (looser bounds). A layer above the vehicle
//! and the ground-station client, whose commands it sends.

use crate::analysis::nav_bench::tuned;
use crate::config::Config;
use crate::control::nav::SensorNoise;
use crate::control::SolverKind;
use crate::vehicle::{Dest, Vehicle, VehicleConfig};
use mavlink::dialects::common::*;
use mavlink::MavHeader;
use planar_sim::emulator::{Emulator, EmulatorConfig, Px4Sim};

/// What is flown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Flight {
    Hover,
    Step,
    /// The paper's circle (radius 10 m, 5 m/s, three laps) from the hover,
    /// its lowest point: offboard targets with velocity and acceleration;
    /// the last lap scored.
    Circle,
}

/// The circle flown, starting at `t0` from its lowest point (0, 5).
pub fn circle(t0: f64) -> crate::reference::Reference {
    let mut c = crate::analysis::experiment::paper_circle(5.0);
    c.center.y += 5.0;
    c.start = t0;
    crate::reference::Reference::Circle(c)
}
/// Laps of the circle (the last scored).
pub const CIRCLE_LAPS: f64 = 3.0;
/// Hover before the scored minute (s): the filter's transients over.
pub const HOVER_FROM: f64 = 60.0;

/// One flight's score over its scored span.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Score {
    /// The true position's RMS error against the reference followed (m).
    pub pos_rms: f64,
    /// Its RMS along x and y (m).
    pub pos_xy: (f64, f64),
    /// The flown estimate's RMS error against the truth (m), and along x, y.
    pub est_rms: f64,
    pub est_xy: (f64, f64),
    /// The flown estimate's RMS against the reference followed (m) along x
    /// and y: the controller's error on its own estimate.
    pub ctl_xy: (f64, f64),
    /// The torque's standard deviation and peak-to-peak (N·m).
    pub torque_std: f64,
    pub torque_pp: f64,
}

fn cmd(v: &mut Vehicle, c: MavCmd, p: [f32; 7], now: f64) {
    let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
    v.on_gcs(0, &h, &crate::gcs::command_long(c, p, 0), now);
}

fn target(v: &mut Vehicle, x: f32, up: f32, now: f64) {
    let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
    v.on_gcs(0, &h, &crate::gcs::position_target(0, [x, up], None, None), now);
}

fn target_pva(v: &mut Vehicle, r: &crate::reference::RefPoint, now: f64) {
    let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
    let f = |a: nalgebra::Vector2<f64>| [a.x as f32, a.y as f32];
    v.on_gcs(0, &h, &crate::gcs::position_target(0, f(r.p), Some(f(r.v)), Some(f(r.a))), now);
}

/// What the vehicle flies from: the simulator's ODOMETRY (truth), its
/// sensors with EKF2's default tuning, or its sensors with the EKF2_*
/// noises set to these sensors' ([`tuned`]), the simulator claiming its
/// fixes' true accuracy (`planar-sim --gps-accuracy 0`), and the
/// controller's own estimator off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum From {
    Truth,
    Sensors,
    Tuned,
}

/// One lockstep step in process: the emulator's PX4-API messages to the
/// vehicle, its plant outputs applied; `seen` is shown every output
/// (`msgs` a reused buffer).
pub fn lockstep_step(
    emu: &mut Emulator,
    v: &mut Vehicle,
    now: f64,
    msgs: &mut Vec<MavMessage>,
    mut seen: impl FnMut(&crate::vehicle::Out),
) {
    msgs.clear();
    emu.px4_messages(msgs);
    for m in msgs.iter() {
        for o in v.on_plant(m, now) {
            if o.dest == Dest::Plant {
                emu.apply(&o.msg);
            }
            seen(&o);
        }
    }
}

/// Fly `flight` from `from` with sensor seed `seed`; `None` if it never
/// got to fly (arming refused throughout).
pub fn fly(from: From, flight: Flight, seed: u64, noise: &SensorNoise) -> Option<Score> {
    fly_with(from, flight, seed, noise, |_| {})
}

/// [`fly`] with the vehicle's configuration changed by `tweak` after
/// `from` has set it (a gain or a tuning tried against the limit).
pub fn fly_with(
    from: From,
    flight: Flight,
    seed: u64,
    noise: &SensorNoise,
    tweak: impl FnOnce(&mut Config),
) -> Option<Score> {
    let odometry = from == From::Truth;
    let mut sensors = planar_sim::sensors::SensorConfig::default();
    let mut config = Config::default();
    if from == From::Tuned {
        (sensors.gps.eph, sensors.gps.epv) = (0.0, 0.0);
        config.nav = tuned(noise);
        // the controller's own estimator smooths a measured state; flown
        // from the filter that is the filter's job (docs/NAVIGATION.md)
        config.estimator.enabled = false;
    }
    tweak(&mut config);
    let px4 = Px4Sim { odometry, sensor_seed: seed, sensors, ..Default::default() };
    let mut emu = Emulator::new(EmulatorConfig { px4: Some(px4), ..Default::default() });
    let mut v = Vehicle::new(config, VehicleConfig::default(), SolverKind::Exact);
    let mut msgs = Vec::new();
    let (mut armed_at, mut hover_at, mut step_at) = (None::<f64>, None::<f64>, None::<f64>);
    let (mut pos, mut est, mut torque) = (Vec::new(), Vec::new(), Vec::new());
    let mut est_xy = Vec::new();
    let end = 250.0;
    for k in 0u64.. {
        let now = k as f64 * 0.01;
        let t = emu.time();
        if t > end {
            break;
        }
        lockstep_step(&mut emu, &mut v, now, &mut msgs, |_| {});
        if armed_at.is_none() && k % 50 == 0 {
            cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0., 0., 0., 0., 0., 0.], now);
            if v.armed() {
                armed_at = Some(t);
                cmd(&mut v, MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 488.0 + 5.0], now);
            }
        }
        if hover_at.is_none() && armed_at.is_some() && v.mode() == crate::vehicle::Mode::Hold {
            hover_at = Some(t);
        }
        let x = emu.x;
        let e = v.plant_state().unwrap_or_default();
        match (flight, hover_at) {
            (Flight::Hover, Some(h)) if t > h + HOVER_FROM && t <= h + HOVER_FROM + 60.0 => {
                let r = v.log_snapshot().map(|s| s.reference.p).unwrap_or_default();
                pos.push((x[0] - r.x, x[1] - r.y));
            }
            (Flight::Circle, Some(h)) if t > h + 5.0 => {
                let s0 = *step_at.get_or_insert(t);
                let c = circle(s0);
                target_pva(&mut v, &c.at(t), now);
                if (t - s0 - 0.2).abs() < 0.005 {
                    cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0., 0., 0., 0., 0.], now);
                }
                let crate::reference::Reference::Circle(cc) = c else { unreachable!() };
                if t > cc.time_of_laps(CIRCLE_LAPS - 1.0) && t <= cc.time_of_laps(CIRCLE_LAPS) {
                    let r = v.log_snapshot().map(|s| s.reference.p).unwrap_or_default();
                    pos.push((x[0] - r.x, x[1] - r.y));
                }
            }
            (Flight::Step, Some(h)) if t > h + 5.0 => {
                if k % 5 == 0 {
                    target(&mut v, 10.0, 5.0, now);
                }
                match step_at {
                    None => step_at = Some(t),
                    Some(s) if (t - s - 0.2).abs() < 0.005 => {
                        cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0., 0., 0., 0., 0.], now)
                    }
                    Some(_) => {}
                }
                if let Some(s) = step_at {
                    if t > s + 0.2 && t <= s + 30.0 {
                        let r = v.log_snapshot().map(|s| s.reference.p).unwrap_or_default();
                        pos.push((x[0] - r.x, x[1] - r.y));
                    }
                }
            }
            _ => {}
        }
        let scoring = match (flight, hover_at, step_at) {
            (Flight::Hover, Some(h), _) => t > h + HOVER_FROM && t <= h + HOVER_FROM + 60.0,
            (Flight::Step, _, Some(s)) => t > s + 0.2 && t <= s + 30.0,
            (Flight::Circle, _, Some(s)) => {
                let crate::reference::Reference::Circle(c) = circle(s) else { unreachable!() };
                t > c.time_of_laps(CIRCLE_LAPS - 1.0) && t <= c.time_of_laps(CIRCLE_LAPS)
            }
            _ => false,
        };
        if scoring {
            est.push((x[0] - e[0]).hypot(x[1] - e[1]));
            est_xy.push((x[0] - e[0], x[1] - e[1]));
            torque.push(emu.input.torque);
        }
        emu.step();
        if flight == Flight::Hover && hover_at.is_some_and(|h| t > h + HOVER_FROM + 60.0) {
            break;
        }
        if flight == Flight::Step && step_at.is_some_and(|s| t > s + 30.0) {
            break;
        }
        if flight == Flight::Circle
            && step_at.is_some_and(|s| {
                let crate::reference::Reference::Circle(c) = circle(s) else { unreachable!() };
                t > c.time_of_laps(CIRCLE_LAPS)
            })
        {
            break;
        }
    }
    if pos.is_empty() {
        return None;
    }
    let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
    let mean = torque.iter().sum::<f64>() / torque.len() as f64;
    let std = (torque.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / torque.len() as f64).sqrt();
    let (lo, hi) = torque.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &m| (a.min(m), b.max(m)));
    let px: Vec<f64> = pos.iter().map(|e| e.0).collect();
    let py: Vec<f64> = pos.iter().map(|e| e.1).collect();
    let pn: Vec<f64> = pos.iter().map(|e| e.0.hypot(e.1)).collect();
    let ex: Vec<f64> = est_xy.iter().map(|e| e.0).collect();
    let ey: Vec<f64> = est_xy.iter().map(|e| e.1).collect();
    // p̂ − r = (p − r) − (p − p̂), sample by sample
    let cx: Vec<f64> = pos.iter().zip(&est_xy).map(|(p, e)| p.0 - e.0).collect();
    let cy: Vec<f64> = pos.iter().zip(&est_xy).map(|(p, e)| p.1 - e.1).collect();
    Some(Score {
        pos_rms: rms(&pn),
        pos_xy: (rms(&px), rms(&py)),
        est_rms: rms(&est),
        est_xy: (rms(&ex), rms(&ey)),
        ctl_xy: (rms(&cx), rms(&cy)),
        torque_std: std,
        torque_pp: hi - lo,
    })
}
