//! How good flying from sensors is, against flying from truth and against
//! the physical limit (issue 23, item 4; docs/NAVIGATION.md):
//! `cargo run --release --example nav_vs_limit`.
//!
//! In process (no sockets, lockstep by construction): planar-sim's
//! emulator on PX4's simulator API with PX4 gazebo-classic's sensor models
//! (`sim/src/sensors.rs`), the vehicle flying its navigation filter (or,
//! for the truth column, ODOMETRY). Each flight arms once the filter
//! allows it, takes off to 5 m, and then either hovers (the last 60 s
//! scored) or flies a point-to-point step to (10, 5) from hover (the 30 s
//! from the step scored, against the reference the vehicle followed).
//! Printed per flight: the true position's RMS error, the estimate's RMS
//! error, the torque's standard deviation and peak-to-peak; and the
//! steady-state error of the optimal linear estimator on the linearised
//! hover for these sensors (`control::nav::hover_position_limit`), the
//! floor a hover's position RMS is measured against.

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use planar_offboard::control::nav::{hover_position_limit, Rates, SensorNoise};
use planar_offboard::control::SolverKind;
use planar_offboard::vehicle::{Dest, Vehicle, VehicleConfig};
use planar_sim::emulator::{Emulator, EmulatorConfig, Px4Sim};

#[derive(Clone, Copy, PartialEq)]
enum Flight {
    Hover,
    Step,
}

struct Score {
    pos_rms: f64,
    est_rms: f64,
    torque_std: f64,
    torque_pp: f64,
}

fn cmd(v: &mut Vehicle, c: MavCmd, p: [f32; 7], now: f64) {
    let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
    v.on_gcs(0, &h, &planar_offboard::gcs::command_long(c, p, 0), now);
}

fn target(v: &mut Vehicle, x: f32, up: f32, now: f64) {
    let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
    v.on_gcs(0, &h, &planar_offboard::gcs::position_target(0, [x, up], None, None), now);
}

fn fly(odometry: bool, flight: Flight, seed: u64) -> Option<Score> {
    let px4 = Px4Sim { odometry, sensor_seed: seed, ..Default::default() };
    let mut emu = Emulator::new(EmulatorConfig { px4: Some(px4), ..Default::default() });
    let mut v = Vehicle::new(Default::default(), VehicleConfig::default(), SolverKind::Exact);
    let mut msgs = Vec::new();
    let (mut armed_at, mut hover_at, mut step_at) = (None::<f64>, None::<f64>, None::<f64>);
    let (mut pos, mut est, mut torque) = (Vec::new(), Vec::new(), Vec::new());
    let end = 150.0;
    for k in 0u64.. {
        let now = k as f64 * 0.01;
        let t = emu.time();
        if t > end {
            break;
        }
        msgs.clear();
        emu.px4_messages(&mut msgs);
        for m in &msgs {
            for o in v.on_plant(m, now) {
                if o.dest == Dest::Plant {
                    emu.apply(&o.msg);
                }
            }
        }
        if armed_at.is_none() && k % 50 == 0 {
            cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0., 0., 0., 0., 0., 0.], now);
            if v.armed() {
                armed_at = Some(t);
                cmd(&mut v, MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 488.0 + 5.0], now);
            }
        }
        if hover_at.is_none() && armed_at.is_some() && v.mode() == planar_offboard::vehicle::Mode::Hold {
            hover_at = Some(t);
        }
        let x = emu.x;
        let e = v.plant_state().unwrap_or_default();
        match (flight, hover_at) {
            (Flight::Hover, Some(h)) if t > h + 10.0 && t <= h + 70.0 => {
                let r = v.log_snapshot().map(|s| s.reference.p).unwrap_or_default();
                pos.push((x[0] - r.x).hypot(x[1] - r.y));
            }
            (Flight::Step, Some(h)) if t > h + 5.0 => {
                if k % 5 == 0 {
                    target(&mut v, 10.0, 5.0, now);
                }
                if step_at.is_none() {
                    step_at = Some(t);
                } else if (t - step_at.unwrap() - 0.2).abs() < 0.005 {
                    cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0., 0., 0., 0., 0.], now);
                }
                if let Some(s) = step_at {
                    if t > s + 0.2 && t <= s + 30.0 {
                        let r = v.log_snapshot().map(|s| s.reference.p).unwrap_or_default();
                        pos.push((x[0] - r.x).hypot(x[1] - r.y));
                    }
                }
            }
            _ => {}
        }
        let scoring = match (flight, hover_at, step_at) {
            (Flight::Hover, Some(h), _) => t > h + 10.0 && t <= h + 70.0,
            (Flight::Step, _, Some(s)) => t > s + 0.2 && t <= s + 30.0,
            _ => false,
        };
        if scoring {
            est.push((x[0] - e[0]).hypot(x[1] - e[1]));
            torque.push(emu.input.torque);
        }
        emu.step();
        if flight == Flight::Hover && hover_at.is_some_and(|h| t > h + 70.0) {
            break;
        }
        if flight == Flight::Step && step_at.is_some_and(|s| t > s + 30.0) {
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
    Some(Score { pos_rms: rms(&pos), est_rms: rms(&est), torque_std: std, torque_pp: hi - lo })
}

fn main() {
    // the sensors planar-sim flies (sim/src/sensors.rs defaults at its 100 Hz step):
    // IMU densities; GNSS 5 Hz, its Gauss-Markov bias about 11 mm / 22 mm and
    // white velocity 0.2 / 0.4 (m/s)/√Hz × √dt; the baro's 1 Pa at 100 Hz steps
    // published every third (33.3 Hz); delay 0.11 s
    let rho = 1.225 * (1.0 - 488.0 / 44_330.0f64).powf(4.256);
    let noise = SensorNoise {
        accel: 0.00637,
        gyro: 0.0008726646,
        accel_bias: 0.0,
        gyro_bias: 0.0,
        gnss_pos_h: 0.011,
        gnss_pos_v: 0.022,
        gnss_vel_h: 0.02,
        gnss_vel_v: 0.04,
        baro: 1.0 / (rho * 9.80665),
        baro_drift: 0.0,
    };
    let rates = Rates { imu: 100.0, gnss: 5.0, baro: 100.0 / 3.0, gnss_delay: 0.11 };
    let lim = hover_position_limit(&noise, &rates, 9.81);
    let limit = lim.x_rms_now.hypot(lim.y_rms_now);
    println!("the optimal linear estimator at hover, these sensors: x {:.2} mm, y {:.2} mm at now (|p| {:.2} mm); at the fused horizon x {:.2} mm, y {:.2} mm",
        lim.x_rms_now * 1e3, lim.y_rms_now * 1e3, limit * 1e3, lim.x_rms * 1e3, lim.y_rms * 1e3);
    println!(
        "{:<7} {:<8} {:>4} {:>14} {:>14} {:>11} {:>10} {:>10}",
        "flight", "from", "seed", "pos RMS (mm)", "est RMS (mm)", "× limit", "M std", "M p-p"
    );
    for flight in [Flight::Hover, Flight::Step] {
        for odometry in [true, false] {
            for seed in [1u64, 2, 3] {
                let name = if flight == Flight::Hover { "hover" } else { "p2p" };
                let from = if odometry { "truth" } else { "sensors" };
                match fly(odometry, flight, seed) {
                    Some(s) => println!(
                        "{name:<7} {from:<8} {seed:>4} {:>14.1} {:>14.1} {:>11.2} {:>10.3} {:>10.3}",
                        s.pos_rms * 1e3,
                        s.est_rms * 1e3,
                        s.pos_rms / limit,
                        s.torque_std,
                        s.torque_pp
                    ),
                    None => println!("{name:<7} {from:<8} {seed:>4} did not get to fly"),
                }
            }
        }
    }
}
