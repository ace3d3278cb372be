//! Instrumentation of tests/nav_closed_loop.rs's flight (issue 23's limit
//! cycle): the same step from the ground flown from ODOMETRY (O) and from
//! the sensors (S), side by side per step — truth, the state flown (meas),
//! the controller's estimator (est), the cascade's force, θ_c/ω_c/α_c,
//! F_c, the input, V_pos/V_att, the attitude slack — and a summary of the
//! last 10 s. Controller settings from the environment (P_K1, P_ETA1,
//! P_L1, P_L2, P_AAF, P_TILT, P_AA); rows: FROM, TO, EVERY; STEPS.
//! `cargo run --example limit_cycle_probe`.

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use planar_offboard::control::SolverKind;
use planar_offboard::vehicle::{Vehicle, VehicleConfig};
use planar_sim::emulator::{Emulator, EmulatorConfig, Px4Sim};

fn cmd(v: &mut Vehicle, c: MavCmd, p: [f32; 7], now: f64) {
    let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
    v.on_gcs(0, &h, &planar_offboard::gcs::command_long(c, p, 0), now);
}

struct Row {
    t: f64,
    truth: [f64; 6],
    meas: [f64; 6],
    est: [f64; 6],
    dist: [f64; 2],
    tge: f64,
    kt: f64,
    thc: [f64; 3],
    fc: f64,
    u: [f64; 2],
    uemu: [f64; 2],
    vpos: f64,
    vatt: f64,
    slack: f64,
    lim: bool,
    force: [f64; 2],
    mode: String,
}

fn fly(odometry: bool, steps: u64) -> Vec<Row> {
    let emu_cfg = EmulatorConfig { px4: Some(Px4Sim { odometry, ..Default::default() }), ..Default::default() };
    let mut emu = Emulator::new(emu_cfg);
    let mut config = planar_offboard::config::Config::default();
    let env = |k: &str| std::env::var(k).ok().and_then(|s| s.parse::<f64>().ok());
    if let Some(v) = env("P_L1") {
        config.controller.lambda1 = v;
    }
    if let Some(v) = env("P_L2") {
        config.controller.lambda2 = v;
    }
    if let Some(v) = env("P_AAF") {
        config.controller.attitude_approach_fraction = v;
    }
    if let Some(v) = env("P_K1") {
        config.controller.k1 = v;
    }
    if let Some(v) = env("P_ETA1") {
        config.controller.eta1 = v;
    }
    if let Some(v) = env("P_TILT") {
        config.controller.tilt_max = v.to_radians();
    }
    if let Some(v) = env("P_AA") {
        config.controller.approach_accel = v;
    }
    let mut v = Vehicle::new(config, VehicleConfig::default(), SolverKind::Exact);
    let mut msgs = Vec::new();
    let mut armed = false;
    let mut rows = Vec::new();
    for k in 0..steps {
        let now = k as f64 * 0.01;
        let t = emu.time();
        planar_offboard::flights::lockstep_step(&mut emu, &mut v, now, &mut msgs, |o| {
            if let MavMessage::STATUSTEXT(s) = &o.msg {
                println!(
                    "[{}] {:.2} {}",
                    odometry as u8,
                    t,
                    String::from_utf8_lossy(&s.text[..]).trim_end_matches('\0')
                );
            }
        });
        if !armed && k % 100 == 0 {
            cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0., 0., 0., 0., 0., 0.], now);
            armed = v.armed();
            if armed {
                println!("armed at {:.2}", emu.time());
            }
        }
        if emu.time() > 20.0 {
            use PositionTargetTypemask as M;
            let mask = M::POSITION_TARGET_TYPEMASK_Y_IGNORE
                | M::POSITION_TARGET_TYPEMASK_VX_IGNORE
                | M::POSITION_TARGET_TYPEMASK_VY_IGNORE
                | M::POSITION_TARGET_TYPEMASK_VZ_IGNORE
                | M::POSITION_TARGET_TYPEMASK_AX_IGNORE
                | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
                | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
                | M::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
            let t = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                x: 10.0,
                z: -5.0,
                type_mask: mask,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                target_system: 1,
                target_component: 1,
                ..Default::default()
            });
            let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
            v.on_gcs(0, &h, &t, now);
            if k == 2050 {
                cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0., 0., 0., 0., 0.], now);
            }
        }
        let c = v.last_command().clone();
        let f = *v.filter_state();
        let a = |s: &planar_sim::State| [s[0], s[1], s[2], s[3], s[4], s[5]];
        rows.push(Row {
            t: emu.time(),
            truth: a(&emu.x),
            meas: a(&v.plant_state().unwrap_or_default()),
            est: a(&f.estimate),
            dist: [f.disturbance.x, f.disturbance.y],
            tge: f.thrust_gain_error,
            kt: f.torque_gain_error,
            thc: [c.attitude_c.theta, c.attitude_c.omega, c.attitude_c.alpha],
            fc: c.thrust_c,
            u: [c.input.thrust, c.input.torque],
            uemu: [emu.input.thrust, emu.input.torque],
            vpos: c.v_pos,
            vatt: c.v_att,
            slack: c.slack,
            lim: c.limited,
            force: [c.force.x, c.force.y],
            mode: format!("{:?}", v.mode()),
        });
        emu.step();
    }
    rows
}

fn main() {
    let steps: u64 = std::env::var("STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(3000);
    let a = fly(true, steps);
    let b = fly(false, steps);
    let from: f64 = std::env::var("FROM").ok().and_then(|s| s.parse().ok()).unwrap_or(20.4);
    let to: f64 = std::env::var("TO").ok().and_then(|s| s.parse().ok()).unwrap_or(25.0);
    let every: usize = std::env::var("EVERY").ok().and_then(|s| s.parse().ok()).unwrap_or(5);
    for (tag, run) in [("O", &a), ("S", &b)] {
        let tail: Vec<_> = run.iter().filter(|r| r.t > run.last().unwrap().t - 10.0).collect();
        let worst = tail.iter().map(|r| (r.truth[0] - 10.0).hypot(r.truth[1] - 5.0)).fold(0.0, f64::max);
        let mmax = tail.iter().map(|r| r.u[1].abs()).fold(0.0, f64::max);
        println!("SUMMARY {tag} worst dist last 10 s {worst:.3} max |M| {mmax:.3}");
    }
    for (i, (r, s)) in a.iter().zip(&b).enumerate() {
        if r.t < from || r.t > to || i % every != 0 {
            continue;
        }
        for (tag, r) in [("O", r), ("S", s)] {
            println!(
                "{tag} t {:.2} {} tru x {:.3} y {:.3} th {:.3} vx {:.3} vy {:.3} om {:.3} | meas y {:+.3} vy {:+.3} est y {:+.3} | meas-tru th {:+.4} om {:+.4} vx {:+.3} vy {:+.3} | est-meas th {:+.4} om {:+.4} vy {:+.3} | d {:.2} {:.2} tge {:+.3} kt {:+.3} | f {:.2} {:.2} thc {:.3} {:.3} {:.2} Fc {:.2} u {:.2} {:.3} emu {:.2} {:.3} V {:.2} {:.2} s {:.2} lim {}",
                r.t, r.mode, r.truth[0], r.truth[1], r.truth[2], r.truth[3], r.truth[4], r.truth[5],
                r.meas[1], r.meas[4], r.est[1], r.meas[2]-r.truth[2], r.meas[5]-r.truth[5], r.meas[3]-r.truth[3], r.meas[4]-r.truth[4],
                r.est[2]-r.meas[2], r.est[5]-r.meas[5], r.est[4]-r.meas[4],
                r.dist[0], r.dist[1], r.tge, r.kt, r.force[0], r.force[1], r.thc[0], r.thc[1], r.thc[2], r.fc, r.u[0], r.u[1], r.uemu[0], r.uemu[1], r.vpos, r.vatt, r.slack, r.lim as u8
            );
        }
    }
}
