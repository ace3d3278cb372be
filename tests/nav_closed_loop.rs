//! Closed loop on a PX4 simulator's sensors, in process (no sockets): the
//! emulator with PX4 gazebo-classic's sensor models, the vehicle flying
//! its navigation filter. A reproducer (ignored: it fails today) of the
//! limit cycle found in issue 23: armed in Hold on the ground, then an
//! OFFBOARD step to (10, 5) from the ground; the braking at the end
//! saturates the motors' torque (M_MAX 2.45 N·m) and, flown from the
//! sensors, never recovers (from ODOMETRY, `odometry: true`, it does).
//! `cargo test --test nav_closed_loop -- --ignored --nocapture`.
//!
//! Tried in this loop without removing the cycle (session 11): tilt limit
//! 25-60 deg, jerk limit 5, MPC_ACC_HOR_MAX 3, orientation gains k2/eta2
//! 25/20 and 50/30, position gains k1/eta1 4/5, thrust adaptation off,
//! disturbance observer off, no midpoint rule, targets at 100/20/2 Hz,
//! sensor noise scale 0/0.3/1. With `odometry: true` (ODOMETRY flown) the
//! same flight settles. Once in the cycle the estimate follows the truth
//! closely (pitch within 0.02 rad, rate within 0.02 rad/s): the cycle is
//! the controller's at the motors' torque limit, entered from the state
//! the ground phase leaves (the vehicle slides and hops on the ground
//! armed in Hold, and the emulator's IMU does not feel the ground's
//! impulses).

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use planar_offboard::control::SolverKind;
use planar_offboard::vehicle::{Dest, Vehicle, VehicleConfig};
use planar_sim::emulator::{Emulator, EmulatorConfig, Px4Sim};

fn cmd(v: &mut Vehicle, c: MavCmd, p: [f32; 7], now: f64) -> Vec<planar_offboard::vehicle::Out> {
    let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
    v.on_gcs(0, &h, &planar_offboard::gcs::command_long(c, p, 0), now)
}

#[test]
#[ignore = "open (issue 23): the torque-saturated limit cycle"]
fn a_step_from_the_ground_flown_from_sensors_settles() {
    let emu_cfg = EmulatorConfig { px4: Some(Px4Sim { odometry: false, ..Default::default() }), ..Default::default() };
    let mut emu = Emulator::new(emu_cfg);
    let config = planar_offboard::config::Config::default();
    let mut v = Vehicle::new(config, VehicleConfig::default(), SolverKind::Exact);
    let mut msgs = Vec::new();
    let mut armed_at = None;
    let mut stats = Vec::new();
    for k in 0..20000u64 {
        let now = k as f64 * 0.01;
        msgs.clear();
        emu.px4_messages(&mut msgs);
        let mut answered = false;
        for m in &msgs {
            for o in v.on_plant(m, now) {
                if o.dest == Dest::Plant {
                    emu.apply(&o.msg);
                    answered = true;
                }
                if let MavMessage::STATUSTEXT(s) = &o.msg {
                    println!("{:.2} {}", emu.time(), String::from_utf8_lossy(&s.text[..]).trim_end_matches('\0'));
                }
            }
        }
        assert!(answered);
        if armed_at.is_none() && k % 100 == 0 {
            cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0., 0., 0., 0., 0., 0.], now);
            if v.armed() {
                armed_at = Some(emu.time());
            }
        }
        if emu.time() > 20.0 {
            let t = planar_offboard::gcs::position_target(0, [10.0, 5.0], None, None);
            let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
            v.on_gcs(0, &h, &t, now);
            if k == 2050 {
                cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0., 0., 0., 0., 0.], now);
            }
        }
        let est = v.plant_state().unwrap_or_default();
        if (k % 100 == 0 && emu.time() < 60.0) || (emu.time() > 23.5 && emu.time() < 25.0 && k % 5 == 0) {
            let x = emu.x;
            println!(
                "t {:.1} truth x {:.3} y {:.3} th {:.3} | est x {:.3} y {:.3} th {:.3} vx {:.3} vy {:.3} | mode {:?} F {:.2} M {:.3} om {:.3}/{:.3}",
                emu.time(), x[0], x[1], x[2], est[0], est[1], est[2], est[3], est[4], v.mode(), emu.input.thrust, emu.input.torque, x[5], est[5]
            );
        }
        if emu.time() > 30.0 {
            stats.push((emu.x[0] - est[0], emu.x[1] - est[1], emu.x[2] - est[2]));
        }
        emu.step();
    }
    let n = stats.len() as f64;
    let rms = |f: fn(&(f64, f64, f64)) -> f64| (stats.iter().map(|s| f(s).powi(2)).sum::<f64>() / n).sqrt();
    println!("est err rms x {:.4} y {:.4} th {:.4}", rms(|s| s.0), rms(|s| s.1), rms(|s| s.2));
    let end = emu.x;
    assert!((end[0] - 10.0).hypot(end[1] - 5.0) < 0.1, "not settled at (10, 5): {end:?}");
}
