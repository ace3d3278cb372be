//! Closed loop on a PX4 simulator's sensors, in process (no sockets): the
//! emulator with PX4 gazebo-classic's sensor models, the vehicle flying
//! its navigation filter: armed in Hold on the ground, then an OFFBOARD
//! step to (10, 5) from the ground, which must settle there.
//! `cargo test --test nav_closed_loop -- --nocapture`.
//!
//! The regression of issue 23's limit cycle (θ swinging ±1 rad, M at the
//! motors' M_MAX 2.45 N·m, F 2-35 N, never settling). It was the
//! cascade's, not the estimate's: flown on the exact ground truth from
//! 23.0 s on (once entered) it went on, and from ODOMETRY a ground start
//! held level entered it too. The position loop, tuned for the model's
//! 20 N·m, was faster (√k₁ = 4 /s, η₁ = 10 /s) than the torque-limited
//! pitch can turn the thrust; from sensors the lift-off came ~0.3 s later
//! (the ground idle ended on a 5 cm drift of the height estimate, the body
//! pinned on the ground at F < mg), the small tracking error at the braking
//! grew through the torque limit. `Config::with_motors` now scales the
//! position loop to the torque there is.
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
fn a_step_from_the_ground_flown_from_sensors_settles() {
    let emu_cfg = EmulatorConfig { px4: Some(Px4Sim { odometry: false, ..Default::default() }), ..Default::default() };
    let mut emu = Emulator::new(emu_cfg);
    let config = planar_offboard::config::Config::default();
    let mut v = Vehicle::new(config, VehicleConfig::default(), SolverKind::Exact);
    let mut msgs = Vec::new();
    let mut armed_at = None;
    let mut stats = Vec::new();
    let mut settled = Vec::new();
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
        if emu.time() > 195.0 {
            settled.push(((emu.x[0] - 10.0).hypot(emu.x[1] - 5.0), emu.input.torque));
        }
        if emu.time() > 30.0 {
            stats.push((emu.x[0] - est[0], emu.x[1] - est[1], emu.x[2] - est[2]));
        }
        emu.step();
    }
    let n = stats.len() as f64;
    let rms = |f: fn(&(f64, f64, f64)) -> f64| (stats.iter().map(|s| f(s).powi(2)).sum::<f64>() / n).sqrt();
    println!("est err rms x {:.4} y {:.4} th {:.4}", rms(|s| s.0), rms(|s| s.1), rms(|s| s.2));
    // settled: the last 5 s within 10 cm of (10, 5), at rest, and the
    // torque off its limit (in the cycle it sat at ±M_MAX)
    let end = emu.x;
    assert!((end[0] - 10.0).hypot(end[1] - 5.0) < 0.1, "not settled at (10, 5): {end:?}");
    let (worst, torque) = settled.iter().fold((0.0f64, 0.0f64), |(w, m), s| (w.max(s.0), m.max(s.1.abs())));
    assert!(worst < 0.1, "off (10, 5) by up to {worst:.3} m in the last 5 s");
    assert!(end[3].hypot(end[4]) < 0.1 && end[5].abs() < 0.1, "not at rest: {end:?}");
    assert!(torque < 0.5 * 2.45, "torque up to {torque:.2} N·m in the last 5 s");
}

/// Issue 23's "how good, against the limit", with looser bounds than the
/// benchmark's targets (`examples/nav_vs_limit.rs` prints the table): flown
/// from sensors with the filter tuned to them, the hover's position RMS
/// over four seeds' minutes within 1.6× the optimal estimator's
/// steady-state error (the target is 1.5×; 24 seeds give 1.39×) and the
/// estimate's within 1.25×, the circle's last lap within 2.5× with torque
/// p-p ≤ 4 N·m; with PX4's default tuning, worse than tuned (the tuning is
/// what closes it).
#[test]
fn flown_from_sensors_against_the_limit() {
    use planar_offboard::analysis::nav_bench::{planar_sim_limit, planar_sim_noise};
    use planar_offboard::flights::{fly, Flight, From};
    let noise = planar_sim_noise();
    let lim = planar_sim_limit();
    let limit = lim.x_rms_now.hypot(lim.y_rms_now);
    assert!((limit - 0.0149).abs() < 0.001, "the limit moved: {lim:?}");
    let hovers: Vec<_> =
        (1..=4).map(|seed| fly(From::Tuned, Flight::Hover, seed, &noise).expect("the tuned hover flew")).collect();
    let pooled = |f: fn(&planar_offboard::flights::Score) -> f64| {
        (hovers.iter().map(|s| f(s).powi(2)).sum::<f64>() / hovers.len() as f64).sqrt()
    };
    let (hover, hover_est) = (pooled(|s| s.pos_rms), pooled(|s| s.est_rms));
    let circle = fly(From::Tuned, Flight::Circle, 1, &noise).expect("the tuned circle flew");
    let default = fly(From::Sensors, Flight::Hover, 1, &noise).expect("the default hover flew");
    eprintln!(
        "limit {:.1} mm; tuned hover {:.3}× (estimate {:.3}×) over 4 seeds; circle {circle:?}; PX4 defaults {default:?}",
        limit * 1e3,
        hover / limit,
        hover_est / limit
    );
    assert!(hover < 1.6 * limit, "hover {:.1} mm: {:.2}× the limit", hover * 1e3, hover / limit);
    assert!(hover_est < 1.25 * limit, "hover estimate {:.2}× the limit", hover_est / limit);
    assert!(circle.pos_rms < 2.5 * limit, "circle {:.2}× the limit", circle.pos_rms / limit);
    assert!(circle.torque_pp <= 4.0, "circle's last lap torque p-p {:.2} N·m", circle.torque_pp);
    assert!(
        default.pos_rms > hovers[0].pos_rms,
        "PX4's defaults {:.1} mm vs tuned {:.1} mm",
        default.pos_rms * 1e3,
        hovers[0].pos_rms * 1e3
    );
}
