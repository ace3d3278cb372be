//! Unit tests of the vehicle state machine (no sockets: events in, frames out).
//! Over 500 lines: one scenario per test, sharing the helpers at the top.

use super::params;
use super::*;
use mavlink::MessageData;
use planar_sim::ned;

const GCS: PeerId = 7;

fn hdr() -> MavHeader {
    MavHeader { system_id: 255, component_id: 190, sequence: 0 }
}

fn vehicle() -> Vehicle {
    Vehicle::new(Config::default(), VehicleConfig::default(), SolverKind::Exact)
}

fn cmd(v: &mut Vehicle, command: MavCmd, p: [f32; 7], now: f64) -> (MavResult, Vec<Out>) {
    let msg = crate::gcs::command_long(command, p, 0);
    let out = v.on_gcs(GCS, &hdr(), &msg, now);
    let ack = out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::COMMAND_ACK(a) if a.command == command => {
                assert_eq!(o.dest, Dest::Peer(GCS), "ack goes to the sender only");
                assert_eq!((a.target_system, a.target_component), (255, 190));
                Some(a.result)
            }
            _ => None,
        })
        .expect("every command is acknowledged");
    (ack, out)
}

fn state(v: &mut Vehicle, x: State, t_usec: u64, now: f64) -> Input {
    let out = v.on_plant(&MavMessage::ODOMETRY(ned::odometry(&x, t_usec)), now);
    let sp = out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::HIL_ACTUATOR_CONTROLS(c) if o.dest == Dest::Plant => Some(c.clone()),
            _ => None,
        })
        .expect("every state gets a setpoint");
    assert_eq!(sp.time_usec, t_usec, "setpoint echoes the state's time");
    ned::input_from_controls(&sp.controls, &v.config.model)
}

fn target(v: &mut Vehicle, x: f32, z: f32, now: f64) {
    let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        x,
        z,
        type_mask: PositionTargetTypemask::from_bits_truncate(2552),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    });
    v.on_gcs(GCS, &hdr(), &msg, now);
}

const ARM: [f32; 7] = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
const OFFBOARD: [f32; 7] = [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0];

#[test]
fn arming_needs_fresh_plant_state() {
    let mut v = vehicle();
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 0.0).0, MavResult::MAV_RESULT_DENIED);
    state(&mut v, State::zeros(), 10_000, 0.0);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 1.0).0, MavResult::MAV_RESULT_DENIED, "stale");
    state(&mut v, State::zeros(), 20_000, 1.0);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 1.1).0, MavResult::MAV_RESULT_ACCEPTED);
    assert!(v.armed());
}

#[test]
fn disarmed_means_zero_thrust_and_disarm_cuts_at_once() {
    let mut v = vehicle();
    let x = State::new(0.0, 3.0, 0.0, 0.0, 0.0, 0.0);
    assert_eq!(state(&mut v, State::zeros(), 10_000, 0.0), Input::ZERO);
    cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 0.01);
    state(&mut v, State::zeros(), 15_000, 0.015);
    // 3 m up at once: a jump the model cannot make in a step, so plant time
    // restarts with it (a jump within a run would not be flown on)
    let u = state(&mut v, x, 2_000_000, 0.02);
    assert!(u.thrust > 0.5, "armed: thrust {u:?}");
    // In flight a plain disarm is refused; the forced one is not.
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7], 0.03).0, MavResult::MAV_RESULT_DENIED);
    let forced = [0.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, forced, 0.03).0, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(state(&mut v, x, 2_010_000, 0.04), Input::ZERO);
}

#[test]
fn offboard_needs_a_recent_target_and_falls_back_to_hold() {
    let mut v = vehicle();
    state(&mut v, State::zeros(), 10_000, 0.0);
    cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 0.0);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD, 0.0).0, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    // a target older than COM_OF_LOSS_T (1 s) is no stream
    target(&mut v, 10.0, -5.0, 0.1);
    let late = 0.1 + v.config.vehicle.offboard_loss_timeout + 0.01;
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD, late).0, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    // one recent target is enough, as on PX4 (MAVSDK's set_...() then start())
    target(&mut v, 10.0, -5.0, 0.65);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD, 0.7).0, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(v.mode(), Mode::Offboard);
    let hb = v.heartbeat();
    let MavMessage::HEARTBEAT(h) = hb else { panic!() };
    assert_eq!(h.custom_mode, 6 << 16);
    assert!(h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    // the stream stops: within the loss timeout, hold
    v.tick(1.6);
    assert_eq!(v.mode(), Mode::Offboard, "0.9 s is within the timeout");
    let out = v.tick(1.8);
    assert_eq!(v.mode(), Mode::Hold);
    assert!(out
        .iter()
        .any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(s) if s.severity == MavSeverity::MAV_SEVERITY_WARNING)));
}

#[test]
fn bad_targets_are_refused_and_the_active_one_kept() {
    let mut v = vehicle();
    state(&mut v, State::zeros(), 10_000, 0.0);
    target(&mut v, 10.0, -5.0, 0.0);
    let good = v.offboard_target();
    assert_eq!(good, Some(Target::Position(Vector2::new(10.0, 5.0))));
    for (x, z) in [(f32::NAN, -5.0), (f32::INFINITY, 0.0), (1.0e7, -5.0), (0.0, -3.0e6)] {
        target(&mut v, x, z, 0.1);
        assert_eq!(v.offboard_target(), good, "target ({x}, {z}) must be refused");
    }
}

#[test]
fn unknown_commands_are_unsupported_and_intervals_change_rates() {
    let mut v = vehicle();
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_DO_SET_RELAY, [1.0; 7], 0.0).0, MavResult::MAV_RESULT_UNSUPPORTED);
    state(&mut v, State::zeros(), 10_000, 0.0);
    let count = |v: &mut Vehicle, from: f64| -> usize {
        (0..100)
            .flat_map(|k| v.tick(from + 0.01 * k as f64))
            .filter(|o| matches!(o.msg, MavMessage::LOCAL_POSITION_NED(_)))
            .count()
    };
    let before = count(&mut v, 0.0);
    assert!((29..=31).contains(&before), "30 Hz on an onboard link, as PX4: {before}");
    let (r, _) = cmd(&mut v, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [32.0, 20_000.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1.0);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    let after = count(&mut v, 1.0);
    assert!((49..=51).contains(&after), "50 Hz after the change: {after}");
    let (_, out) = cmd(&mut v, MavCmd::MAV_CMD_REQUEST_MESSAGE, [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 2.0);
    let av = out.iter().find_map(|o| match &o.msg {
        MavMessage::AUTOPILOT_VERSION(a) => Some(a.capabilities.bits()),
        _ => None,
    });
    // MISSION_INT, COMMAND_INT, SET_POSITION_TARGET_LOCAL_NED, MAVLINK2, PARAM_ENCODE_BYTEWISE (as PX4)
    assert_eq!(av, Some(4 | 8 | 16 | 128 | 8192));
}

#[test]
fn takeoff_then_hold_then_land_and_disarm() {
    let mut v = vehicle();
    let mut emu = planar_sim::emulator::Emulator::new(Default::default());
    let mut now = 0.0;
    let step = |v: &mut Vehicle, emu: &mut planar_sim::emulator::Emulator, now: &mut f64| {
        let MavMessage::ODOMETRY(o) = emu.state_message() else { unreachable!() };
        for out in v.on_plant(&MavMessage::ODOMETRY(o), *now) {
            if out.dest == Dest::Plant {
                emu.apply(&out.msg);
            }
        }
        v.tick(*now);
        emu.step();
        *now += 0.01;
    };
    step(&mut v, &mut emu, &mut now);
    cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, now);
    assert_eq!(
        cmd(&mut v, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 488.0 + 3.0], now).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    for _ in 0..800 {
        step(&mut v, &mut emu, &mut now);
    }
    assert_eq!(v.mode(), Mode::Hold, "takeoff ends in hold");
    assert!((emu.x[1] - 3.0).abs() < 0.05, "at takeoff altitude: {}", emu.x[1]);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7], now).0, MavResult::MAV_RESULT_ACCEPTED);
    for _ in 0..1200 {
        step(&mut v, &mut emu, &mut now);
    }
    assert!(emu.landed, "on the ground: y = {}", emu.x[1]);
    assert!(!v.armed(), "disarmed after landing");
}

#[test]
fn landing_from_speed_brakes_smoothly() {
    let mut v = vehicle();
    let mut emu = planar_sim::emulator::Emulator::new(planar_sim::emulator::EmulatorConfig {
        x0: State::new(0.0, 5.0, 0.0, 0.0, 0.0, 0.0),
        ..Default::default()
    });
    let mut now = 0.0;
    let mut max_tilt_after_land: f64 = 0.0;
    let mut landing = false;
    for k in 0..1500 {
        let t = emu.time();
        if k == 1 {
            cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, now);
        }
        if (2..300).contains(&k) {
            // a trajectory along +x at up to 5 m/s
            let vx = (t * 2.0).min(5.0) as f32;
            let x = if t < 2.5 { t * t } else { 6.25 + 5.0 * (t - 2.5) } as f32;
            let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: (t * 1000.0) as u32,
                x,
                z: -5.0,
                vx,
                type_mask: PositionTargetTypemask::from_bits_truncate(2 | 16 | 64 | 128 | 256 | 1024 | 2048),
                target_system: 1,
                target_component: 1,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                ..Default::default()
            });
            v.on_gcs(GCS, &hdr(), &msg, now);
        }
        if k == 20 {
            assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD, now).0, MavResult::MAV_RESULT_ACCEPTED);
        }
        if k == 300 {
            assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7], now).0, MavResult::MAV_RESULT_ACCEPTED);
            landing = true;
        }
        let MavMessage::ODOMETRY(o) = emu.state_message() else { unreachable!() };
        for out in v.on_plant(&MavMessage::ODOMETRY(o), now) {
            if out.dest == Dest::Plant {
                emu.apply(&out.msg);
            }
        }
        if landing && k < 500 {
            let r = v.reference();
            if k % 20 == 0 {
                eprintln!(
                    "t={:.2} x={:.3} vx={:.3} th={:.3} ref p=({:.3},{:.3}) v=({:.3},{:.3}) a=({:.3},{:.3}) M={:.2}",
                    t,
                    emu.x[0],
                    emu.x[3],
                    emu.x[2],
                    r.p.x,
                    r.p.y,
                    r.v.x,
                    r.v.y,
                    r.a.x,
                    r.a.y,
                    v.last_input().torque
                );
            }
            max_tilt_after_land = max_tilt_after_land.max(emu.x[2].abs());
        }
        v.tick(now);
        emu.step();
        now += 0.01;
    }
    assert!(max_tilt_after_land < 0.7, "braking tilt {max_tilt_after_land}");
    assert!(!v.armed() && emu.landed);
}

#[test]
fn mission_upload_goes_through_the_vehicle_and_fences_to_their_own_endpoint() {
    let mut v = vehicle();
    let msg = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 1,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let out = v.on_gcs(GCS, &hdr(), &msg, 0.0);
    assert!(out.iter().any(|o| o.dest == Dest::Peer(GCS)
        && matches!(&o.msg, MavMessage::MISSION_REQUEST_INT(r) if r.seq == 0 && r.target_system == 255)));
    let item = MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        seq: 0,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        frame: MavFrame::MAV_FRAME_LOCAL_NED,
        x: 50_000,
        z: -5.0,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let out = v.on_gcs(GCS, &hdr(), &item, 0.1);
    assert!(out
        .iter()
        .any(|o| matches!(&o.msg, MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED)));
    assert!(out
        .iter()
        .any(|o| o.dest == Dest::AllGcs && matches!(&o.msg, MavMessage::MISSION_CURRENT(c) if c.total == 1)));
    assert_eq!(v.mission.plan().len(), 1);
    let fence = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 1,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
        ..Default::default()
    });
    // a fence upload goes to the fence endpoint (its own requests), and the plan stays
    let out = v.on_gcs(GCS, &hdr(), &fence, 0.2);
    assert!(out.iter().any(|o| matches!(&o.msg,
        MavMessage::MISSION_REQUEST_INT(r) if r.seq == 0 && r.mission_type == MavMissionType::MAV_MISSION_TYPE_FENCE)));
    assert_eq!(v.mission.plan().len(), 1);
}

#[path = "geofence_tests.rs"]
mod geofence;

fn param_set(v: &mut Vehicle, name: &str, value: f32, now: f64) -> (f32, Vec<Out>) {
    let msg = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    let out = v.on_gcs(GCS, &hdr(), &msg, now);
    let val = out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::PARAM_VALUE(p) if p.param_id.to_str() == Ok(name) => Some(p.param_value),
            _ => None,
        })
        .expect("PARAM_SET is always answered with PARAM_VALUE");
    (val, out)
}

/// EKF2's parameters reach the navigation filter at once; EKF2_GPS_DELAY
/// (a new horizon, the filter starts again) is refused while armed with
/// the old value, and taken disarmed.
#[test]
fn ekf2_parameters_set_the_navigation_filter() {
    let mut v = vehicle();
    assert_eq!(param_set(&mut v, "EKF2_GPS_P_NOISE", 0.02, 0.0).0, 0.02);
    assert!((v.nav.params().gps_p_noise - 0.02).abs() < 1e-7);
    assert_eq!(param_set(&mut v, "EKF2_ACC_NOISE", 0.1, 0.0).0, 0.1);
    assert!((v.nav.params().acc_noise - 0.01).abs() < 1e-7, "as a density: × √0.01 s");
    assert_eq!(param_set(&mut v, "EKF2_GPS_P_NOISE", 0.001, 0.0).0, 0.02, "below PX4's 0.01: refused");
    state(&mut v, State::zeros(), 10_000, 0.0);
    state(&mut v, State::zeros(), 20_000, 0.01);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 0.02).0, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(param_set(&mut v, "EKF2_GPS_DELAY", 200.0, 0.03).0, 110.0, "refused armed");
    assert_eq!(v.nav.params().gps_delay_us, 110_000);
    assert_eq!(param_set(&mut v, "EKF2_TAU_POS", 0.1, 0.03).0, 0.1, "a noise is taken armed");
    cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7], 0.04);
    assert!(!v.armed());
    assert_eq!(param_set(&mut v, "EKF2_GPS_DELAY", 200.0, 0.05).0, 200.0);
    assert_eq!(v.nav.params().gps_delay_us, 200_000);
    assert!((v.nav.params().gps_p_noise - 0.02).abs() < 1e-7, "the rest kept");
}

#[test]
fn parameters_list_read_set_and_refuse() {
    let mut v = vehicle();
    let out = v.on_gcs(
        GCS,
        &hdr(),
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system: 1, target_component: 1 }),
        0.0,
    );
    let values: Vec<&PARAM_VALUE_DATA> = out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::PARAM_VALUE(p) => Some(p),
            _ => None,
        })
        .collect();
    assert_eq!(values.len(), params::count());
    assert!(values
        .iter()
        .enumerate()
        .all(|(i, p)| p.param_index as usize == i && p.param_count as usize == values.len()));
    let (val, _) = param_set(&mut v, "CLF_K1", 9.0, 0.0);
    assert_eq!(val, 9.0);
    assert_eq!(v.config.controller.k1, 9.0);
    for bad in [-1.0f32, f32::NAN, 1e9] {
        let (val, out) = param_set(&mut v, "CLF_K1", bad, 0.0);
        assert_eq!(val, 9.0, "refused: the value in force is sent back");
        assert!(out.iter().any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(_))));
    }
    let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "COM_OF_LOSS_T".into(),
    });
    let out = v.on_gcs(GCS, &hdr(), &read, 0.0);
    assert!(out.iter().any(|o| matches!(&o.msg, MavMessage::PARAM_VALUE(p) if p.param_value == 1.0)));
    assert_eq!(v.take_changed_params().map(|t| t.contains("CLF_K1 = 9")), Some(true));
    assert_eq!(v.take_changed_params(), None);
}

#[test]
fn a_gain_changed_in_flight_changes_the_response() {
    // Hold at (0, 5) against a 1 N wind; the disturbance observer (EST_DIST_NOISE)
    // cancels it. Turning the observer off in flight leaves a steady error.
    let mut v = vehicle();
    let mut emu = planar_sim::emulator::Emulator::new(planar_sim::emulator::EmulatorConfig {
        x0: State::new(0.0, 5.0, 0.0, 0.0, 0.0, 0.0),
        wind: planar_sim::disturbance::Wind { force: [1.0, 0.0], ..Default::default() },
        ..Default::default()
    });
    let mut now = 0.0;
    let err_at = |v: &mut Vehicle, emu: &mut planar_sim::emulator::Emulator, steps: usize, now: &mut f64| {
        for _ in 0..steps {
            let MavMessage::ODOMETRY(o) = emu.state_message() else { unreachable!() };
            for out in v.on_plant(&MavMessage::ODOMETRY(o), *now) {
                if out.dest == Dest::Plant {
                    emu.apply(&out.msg);
                }
            }
            emu.step();
            *now += 0.01;
        }
        ((emu.x[0]).powi(2) + (emu.x[1] - 5.0).powi(2)).sqrt()
    };
    err_at(&mut v, &mut emu, 1, &mut now);
    cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, now);
    let with_observer = err_at(&mut v, &mut emu, 800, &mut now);
    assert_eq!(param_set(&mut v, "EST_DIST_NOISE", 0.0, now).0, 0.0);
    let without = err_at(&mut v, &mut emu, 800, &mut now);
    assert!(with_observer < 2e-3, "{with_observer}");
    assert!(without > 5.0 * with_observer && without > 5e-3, "with {with_observer} without {without}");
}

/// Upload `items` as the plan; every frame the vehicle sent back.
fn upload_plan(v: &mut Vehicle, items: &[mission::Item]) -> Vec<Out> {
    let mut all = Vec::new();
    let out = v.on_gcs(
        GCS,
        &hdr(),
        &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
        0.0,
    );
    let mut next = out.iter().find_map(|o| match &o.msg {
        MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
        _ => None,
    });
    all.extend(out.iter().cloned());
    while let Some(seq) = next {
        let out = v.on_gcs(GCS, &hdr(), &MavMessage::MISSION_ITEM_INT(items[seq as usize].as_int((1, 1))), 0.0);
        all.extend(out.iter().cloned());
        next = out.iter().find_map(|o| match &o.msg {
            MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
            _ => None,
        });
        if let Some(a) = out.iter().find_map(|o| match &o.msg {
            MavMessage::MISSION_ACK(a) => Some(a.mavtype),
            _ => None,
        }) {
            assert_eq!(a, MavMissionResult::MAV_MISSION_ACCEPTED);
        }
    }
    assert_eq!(v.mission.plan().len(), items.len());
    all
}

/// Fly the stored plan in-process; returns (seq, true position) at each ITEM_REACHED.
fn fly_mission(v: &mut Vehicle, steps: usize) -> (Vec<(u16, Vector2<f64>)>, planar_sim::emulator::Emulator) {
    let mut emu = planar_sim::emulator::Emulator::new(Default::default());
    let mut now = 0.0;
    let mut reached = Vec::new();
    for k in 0..steps {
        let MavMessage::ODOMETRY(o) = emu.state_message() else { unreachable!() };
        let mut outs = v.on_plant(&MavMessage::ODOMETRY(o), now);
        if k == 1 {
            assert_eq!(cmd(v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, now).0, MavResult::MAV_RESULT_ACCEPTED);
            assert_eq!(cmd(v, MavCmd::MAV_CMD_MISSION_START, [0.0; 7], now).0, MavResult::MAV_RESULT_ACCEPTED);
        }
        outs.extend(v.tick(now));
        for out in outs {
            match &out.msg {
                MavMessage::HIL_ACTUATOR_CONTROLS(_) => {
                    emu.apply(&out.msg);
                }
                MavMessage::MISSION_ITEM_REACHED(r) => reached.push((r.seq, Vector2::new(emu.x[0], emu.x[1]))),
                _ => {}
            }
        }
        emu.step();
        now += 0.01;
        if !v.armed() && k > 100 {
            break;
        }
    }
    (reached, emu)
}

/// One sample of a recorded flight: plant time, state, input sent.
struct Sample {
    t: f64,
    x: State,
    u: Input,
}

/// Fly the stored plan in-process as [`fly_mission`], recording every step:
/// (seq, plant time) at each ITEM_REACHED, and the samples.
fn fly_mission_recorded(v: &mut Vehicle, steps: usize) -> (Vec<(u16, f64)>, Vec<Sample>) {
    let mut emu = planar_sim::emulator::Emulator::new(Default::default());
    let (mut now, mut reached, mut samples) = (0.0, Vec::new(), Vec::new());
    for k in 0..steps {
        if k == 1 {
            assert_eq!(cmd(v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, now).0, MavResult::MAV_RESULT_ACCEPTED);
            assert_eq!(cmd(v, MavCmd::MAV_CMD_MISSION_START, [0.0; 7], now).0, MavResult::MAV_RESULT_ACCEPTED);
        }
        let t = emu.time_usec as f64 * 1e-6;
        for out in fly_step(v, &mut emu, &mut now) {
            if let MavMessage::MISSION_ITEM_REACHED(r) = &out.msg {
                reached.push((r.seq, t));
            }
        }
        samples.push(Sample { t, x: emu.x, u: v.last_input() });
        if !v.armed() && k > 100 {
            break;
        }
    }
    (reached, samples)
}

/// The paper's circle as 24 waypoints with no hold time
/// (`examples/circle.waypoints`) is flown as PX4 flies such a mission: each
/// waypoint passed once inside its acceptance radius without stopping, as
/// one continuous loop on the circle, within the limits and with no input
/// at one.
#[test]
fn the_circle_of_waypoints_is_flown_as_one_continuous_loop() {
    let mut v = vehicle();
    let file = mission_file::parse(include_str!("../../examples/circle.waypoints")).unwrap();
    upload_plan(&mut v, &file.items);
    let (reached, samples) = fly_mission_recorded(&mut v, 12_000);
    let seqs: Vec<u16> = reached.iter().map(|r| r.0).collect();
    assert_eq!(seqs, (0..26).collect::<Vec<u16>>(), "every item reached once, in order, then the landing");
    assert!(!v.armed(), "landed and disarmed");
    // The loop: from item 1 (the circle's bottom, where the takeoff ends)
    // round to item 25 (the same point).
    let (t1, t25) = (reached[1].1, reached[25].1);
    let (centre, radius) = (Vector2::new(0.0, 15.0), 10.0);
    let lap: Vec<&Sample> = samples.iter().filter(|s| s.t >= t1 && s.t <= t25).collect();
    let off: Vec<f64> = lap.iter().map(|s| (Vector2::new(s.x[0], s.x[1]) - centre).norm() - radius).collect();
    let rms = (off.iter().map(|e| e * e).sum::<f64>() / off.len() as f64).sqrt();
    let worst = off.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    // no stop between the first pass and the last: the slowest speed from
    // item 2 to item 24
    let (t2, t24) = (reached[2].1, reached[24].1);
    let slowest = samples
        .iter()
        .filter(|s| s.t >= t2 && s.t <= t24)
        .map(|s| Vector2::new(s.x[3], s.x[4]).norm())
        .fold(f64::INFINITY, f64::min);
    let model = v.config.model;
    let torque = lap.iter().map(|s| s.u.torque.abs()).fold(0.0, f64::max);
    let at_limit = lap
        .iter()
        .filter(|s| {
            s.u.thrust >= 0.999 * model.thrust_max || s.u.thrust <= 1e-3 || s.u.torque.abs() >= 0.999 * model.torque_max
        })
        .count();
    println!(
        "circle.waypoints: lap {:.2} s, RMS {:.2} mm, max {:.2} mm off the circle, slowest {slowest:.2} m/s, max |torque| {torque:.2} N·m",
        t25 - t1,
        rms * 1e3,
        worst * 1e3
    );
    assert!(slowest > 1.0, "a continuous loop: slowest {slowest:.2} m/s between items 2 and 24");
    assert!(rms < 3e-3 && worst < 2e-2, "on the circle: RMS {rms:.4} m, max {worst:.4} m");
    assert!(torque < 0.25 * model.torque_max, "no torque kicks at the joins: {torque:.2} N·m");
    assert_eq!(at_limit, 0, "no input at a limit");
    assert!(t25 - t1 < 40.0, "lap time {:.1} s", t25 - t1);
}

fn item(seq: u16, command: MavCmd, frame: MavFrame, x: i32, y: i32, z: f32, p1: f32, p2: f32) -> mission::Item {
    mission::Item { seq, frame, command, autocontinue: 1, params: [p1, p2, 0.0, 0.0], x, y, z }
}

#[test]
fn the_square_mission_is_flown_in_order() {
    let mut v = vehicle();
    let l = MavFrame::MAV_FRAME_LOCAL_NED;
    let wp = MavCmd::MAV_CMD_NAV_WAYPOINT;
    let plan = [
        item(0, MavCmd::MAV_CMD_NAV_TAKEOFF, l, 0, 0, -5.0, 0.0, 0.0),
        item(1, wp, l, 0, 0, -5.0, 0.0, 0.05),
        item(2, wp, l, 100_000, 0, -5.0, 0.5, 0.05),
        item(3, wp, l, 100_000, 0, -15.0, 0.0, 0.05),
        item(4, wp, l, 0, 0, -15.0, 0.0, 0.05),
        item(5, MavCmd::MAV_CMD_NAV_LAND, l, 0, 0, 0.0, 0.0, 0.0),
    ];
    upload_plan(&mut v, &plan);
    let (reached, emu) = fly_mission(&mut v, 20_000);
    let seqs: Vec<u16> = reached.iter().map(|r| r.0).collect();
    assert_eq!(seqs, vec![0, 1, 2, 3, 4], "ITEM_REACHED in order");
    let goals = [(0.0, 5.0), (0.0, 5.0), (10.0, 5.0), (10.0, 15.0), (0.0, 15.0)];
    for ((seq, p), g) in reached.iter().zip(goals) {
        let r = if *seq == 0 { mission_exec::ACCEPT_RADIUS } else { 0.05 };
        assert!((p - Vector2::new(g.0, g.1)).norm() < r, "item {seq} reached at {p}, goal {g:?}");
    }
    assert!(emu.landed && !v.armed(), "landed and disarmed at the end");
}

#[test]
fn a_global_frame_mission_relative_to_home_is_flown_the_same() {
    let mut v = vehicle();
    let geo = v.geo();
    let g = MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT;
    let wp = MavCmd::MAV_CMD_NAV_WAYPOINT;
    let at = |n: f64| geo.lat_lon(n, 0.0);
    let (a0, a1) = (at(0.0), at(10.0));
    let plan = [
        item(0, MavCmd::MAV_CMD_NAV_TAKEOFF, g, 0, 0, 5.0, 0.0, 0.0),
        item(1, wp, g, a1.0, a1.1, 5.0, 0.0, 0.05),
        item(2, wp, g, a1.0, a1.1, 15.0, 0.0, 0.05),
        item(3, wp, g, a0.0, a0.1, 15.0, 0.0, 0.05),
        item(4, MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, g, 0, 0, 0.0, 0.0, 0.0),
    ];
    upload_plan(&mut v, &plan);
    let (reached, emu) = fly_mission(&mut v, 30_000);
    assert_eq!(reached.iter().map(|r| r.0).collect::<Vec<_>>(), vec![0, 1, 2, 3, 4]);
    assert!((reached[1].1 - Vector2::new(10.0, 5.0)).norm() < 0.05, "{}", reached[1].1);
    assert!((reached[2].1 - Vector2::new(10.0, 15.0)).norm() < 0.05, "{}", reached[2].1);
    assert!(emu.landed && !v.armed(), "RTL lands at home");
    assert!(emu.x[0].abs() < 0.2, "at home: {}", emu.x[0]);
    // off the plane: refused at upload with INVALID_PARAM6
    let off = geo.lat_lon(5.0, 3.0);
    let out = v.on_gcs(
        GCS,
        &hdr(),
        &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 1,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
        0.0,
    );
    assert!(!out.is_empty());
    let out = v.on_gcs(
        GCS,
        &hdr(),
        &MavMessage::MISSION_ITEM_INT(item(0, wp, g, off.0, off.1, 5.0, 0.0, 0.0).as_int((1, 1))),
        0.0,
    );
    assert!(out.iter().any(
        |o| matches!(&o.msg, MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y)
    ));
    assert_eq!(v.mission.plan().len(), plan.len(), "the flown plan is kept");
}

#[test]
fn set_home_moves_the_global_frame_and_legacy_set_current_works() {
    let mut v = vehicle();
    let msg = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        command: MavCmd::MAV_CMD_DO_SET_HOME,
        x: 470_000_000,
        y: 80_000_000,
        z: 400.0,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        ..Default::default()
    });
    let out = v.on_gcs(GCS, &hdr(), &msg, 0.0);
    assert!(out
        .iter()
        .any(|o| matches!(&o.msg, MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_ACCEPTED)));
    assert!(out.iter().any(|o| matches!(&o.msg, MavMessage::HOME_POSITION(h) if h.latitude == 470_000_000 && h.longitude == 80_000_000 && h.altitude == 400_000)));
    // an item 10 m north of the new home, in the GLOBAL frame (AMSL altitude)
    let (lat, lon) = v.geo().lat_lon(10.0, 0.0);
    let it = item(0, MavCmd::MAV_CMD_NAV_WAYPOINT, MavFrame::MAV_FRAME_GLOBAL_INT, lat, lon, 405.0, 0.0, 0.0);
    let (x, alt, off) = v.geo().planar(&it).unwrap();
    // degE7 resolves 1.1 cm of latitude
    assert!((x - 10.0).abs() < 0.012 && (alt - 5.0).abs() < 1e-4 && off.abs() < 0.012, "{x} {alt} {off}");
    upload_plan(&mut v, &[it, mission::Item { seq: 1, ..it }, mission::Item { seq: 2, ..it }]);
    let out = v.on_gcs(
        GCS,
        &hdr(),
        &MavMessage::MISSION_SET_CURRENT(MISSION_SET_CURRENT_DATA { seq: 2, target_system: 1, target_component: 1 }),
        0.1,
    );
    assert!(out.iter().any(|o| matches!(&o.msg, MavMessage::MISSION_CURRENT(c) if c.seq == 2 && c.total == 3)));
    assert_eq!(v.mission.current(), 2);
}

/// A repeated plant state (a lockstep plant resends it when no answer came;
/// UDP can duplicate) gets the setpoint already computed and changes
/// nothing, an older one is dropped, and only a restart of plant time
/// resets the estimator: the vehicle that saw duplicates and a stale state
/// commands exactly what the one that did not commands.
#[test]
fn duplicate_and_stale_plant_states_change_nothing() {
    let states: Vec<State> = (0..80)
        .map(|k| {
            let t = k as f64 * 0.01;
            // off the hold point and moving: the filter and the observer have work
            State::new(0.3 * t, 0.2 + 0.1 * t, 0.02, 0.3, 0.1, -0.01)
        })
        .collect();
    let (mut a, mut b) = (vehicle(), vehicle());
    for v in [&mut a, &mut b] {
        state(v, states[0], 10_000, 0.0);
        assert_eq!(cmd(v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 0.0).0, MavResult::MAV_RESULT_ACCEPTED);
    }
    for (k, x) in states.iter().enumerate().skip(1) {
        let t = 10_000 + 10_000 * k as u64;
        let now = k as f64 * 0.01;
        let ua = state(&mut a, *x, t, now);
        let ub = state(&mut b, *x, t, now);
        assert_eq!(ua, ub, "step {k}");
        if k == 30 {
            // the same time again, even with another state in it: the same setpoint
            let moved = State::new(9.0, 9.0, 0.5, 0.0, 0.0, 0.0);
            assert_eq!(state(&mut b, moved, t, now), ub, "a duplicate gets the setpoint already sent");
            // an older state: no setpoint at all
            let out = b.on_plant(&MavMessage::ODOMETRY(ned::odometry(&moved, t - 20_000)), now);
            assert!(!out.iter().any(|o| o.dest == Dest::Plant), "a stale state is dropped");
        }
    }
    assert!(a.last_input().thrust > 0.0);
    // a restart of plant time (here a jump of 10 s) is taken: flown on again
    let out = b.on_plant(&MavMessage::ODOMETRY(ned::odometry(&states[0], 10_810_000)), 1.0);
    assert!(out.iter().any(|o| o.dest == Dest::Plant));
}

/// The plant link: states stop → CRITICAL in the heartbeat, a STATUSTEXT,
/// arming refused; states back → said, STANDBY again, and flown on.
#[test]
fn plant_link_loss_is_reported_and_its_return_too() {
    let mut v = vehicle();
    let status = |v: &Vehicle| match v.heartbeat() {
        MavMessage::HEARTBEAT(h) => h.system_status,
        _ => unreachable!(),
    };
    let texts = |out: &[Out]| -> Vec<String> {
        out.iter()
            .filter_map(|o| match &o.msg {
                MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap_or("").to_string()),
                _ => None,
            })
            .collect()
    };
    // no plant yet: not "lost", it never was there
    assert!(texts(&v.tick(0.0)).iter().all(|t| !t.contains("Plant")));
    state(&mut v, State::zeros(), 10_000, 0.0);
    assert!(texts(&v.tick(0.1)).is_empty());
    assert_eq!(status(&v), MavState::MAV_STATE_STANDBY);
    let out = v.tick(1.0); // 1 s without a state (COM_PLANT_STALE 0.5 s)
    assert!(texts(&out).iter().any(|t| t.contains("Plant link lost")), "{:?}", texts(&out));
    assert_eq!(status(&v), MavState::MAV_STATE_CRITICAL);
    assert!(texts(&v.tick(1.1)).is_empty(), "said once");
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 1.1).0, MavResult::MAV_RESULT_DENIED);
    // states come back (plant time jumped: the estimator restarts)
    state(&mut v, State::zeros(), 5_000_000, 1.2);
    let out = v.tick(1.25);
    assert!(texts(&out).iter().any(|t| t.contains("Plant link back")));
    assert_eq!(status(&v), MavState::MAV_STATE_STANDBY);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 1.3).0, MavResult::MAV_RESULT_ACCEPTED);
}

/// A plant state farther than the model allows from the last one is not
/// flown on (the last setpoint again, one CRITICAL text); half a second of
/// them in a row is a reset of the plant, taken.
#[test]
fn a_state_that_jumps_is_a_fault_not_flown_on() {
    let mut v = vehicle();
    let here = State::new(0.0, 2.0, 0.0, 0.0, 0.0, 0.0);
    state(&mut v, here, 10_000, 0.0);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 0.0).0, MavResult::MAV_RESULT_ACCEPTED);
    let mut t = 10_000;
    for k in 0..20 {
        t += 10_000;
        state(&mut v, here, t, 0.01 * k as f64);
    }
    let before = v.last_input();
    let far = State::new(5.0, 2.0, 0.0, 0.0, 0.0, 0.0); // 5 m in 10 ms
    t += 10_000;
    let out = v.on_plant(&MavMessage::ODOMETRY(ned::odometry(&far, t)), 0.3);
    let sp = out.iter().find_map(|o| match &o.msg {
        MavMessage::HIL_ACTUATOR_CONTROLS(c) => Some(ned::input_from_controls(&c.controls, &v.config.model)),
        _ => None,
    });
    let sp = sp.expect("a setpoint");
    assert!(
        (sp.thrust - before.thrust).abs() < 1e-4 && (sp.torque - before.torque).abs() < 1e-4,
        "the last setpoint again"
    );
    assert!(out
        .iter()
        .any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(s) if s.severity == MavSeverity::MAV_SEVERITY_CRITICAL)));
    assert_eq!(v.plant_state(), Some(here), "not taken as the vehicle's state");
    // back where it was: flown on as before
    t += 10_000;
    state(&mut v, here, t, 0.31);
    assert_eq!(v.plant_state(), Some(here));
    // the plant really is elsewhere now: after 0.5 s of it, taken
    for k in 0..60 {
        t += 10_000;
        state(&mut v, far, t, 0.32 + 0.01 * k as f64);
    }
    assert_eq!(v.plant_state(), Some(far));
    // a real move within the model's reach is never a jump: 2 m/s for 10 ms
    t += 10_000;
    let moved = State::new(5.02, 2.0, 0.0, 2.0, 0.0, 0.0);
    state(&mut v, moved, t, 1.0);
    assert!((v.plant_state().unwrap()[0] - 5.02).abs() < 1e-5, "taken");
}

/// One plant step of a vehicle flying the emulator in lockstep, `now` its wall clock.
fn fly_step(v: &mut Vehicle, emu: &mut planar_sim::emulator::Emulator, now: &mut f64) -> Vec<Out> {
    let MavMessage::ODOMETRY(o) = emu.state_message() else { unreachable!() };
    let mut all = v.on_plant(&MavMessage::ODOMETRY(o), *now);
    for out in &all {
        if out.dest == Dest::Plant {
            emu.apply(&out.msg);
        }
    }
    all.extend(v.tick(*now));
    emu.step();
    *now += 0.01;
    all
}

fn said(out: &[Out], text: &str) -> bool {
    out.iter().any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(s) if s.text.to_str().unwrap_or("").contains(text)))
}

/// Offboard loss with COM_OBL_RC_ACT = 3: AUTO.RTL climbs to RTL_RETURN_ALT
/// above home, flies home, lands and disarms.
#[test]
fn offboard_loss_can_return_home_and_rtl_lands_there() {
    let mut v = vehicle();
    param_set(&mut v, "COM_OBL_RC_ACT", 3.0, 0.0);
    param_set(&mut v, "RTL_RETURN_ALT", 8.0, 0.0);
    let mut emu = planar_sim::emulator::Emulator::new(Default::default());
    let mut now = 0.0;
    fly_step(&mut v, &mut emu, &mut now);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, now).0, MavResult::MAV_RESULT_ACCEPTED);
    for k in 0..800 {
        target(&mut v, 15.0, -4.0, now);
        if k == 5 {
            assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD, now).0, MavResult::MAV_RESULT_ACCEPTED);
        }
        fly_step(&mut v, &mut emu, &mut now);
    }
    assert!((emu.x[0] - 15.0).abs() < 0.1 && (emu.x[1] - 4.0).abs() < 0.1, "at the target: {:?}", emu.x);
    // the stream stops: after COM_OF_LOSS_T, AUTO.RTL
    let mut texts = Vec::new();
    let mut max_alt: f64 = 0.0;
    for _ in 0..4000 {
        texts.extend(fly_step(&mut v, &mut emu, &mut now));
        max_alt = max_alt.max(emu.x[1]);
        if !v.armed() {
            break;
        }
    }
    assert!(said(&texts, "Offboard target lost: returning"), "the action is said");
    assert!(said(&texts, "Mode AUTO.RTL"));
    assert!((max_alt - 8.0).abs() < 0.2, "climbed to RTL_RETURN_ALT: {max_alt}");
    assert!(emu.landed && emu.x[0].abs() < 0.2, "landed at home: {:?}", emu.x);
    assert!(!v.armed(), "and disarmed");
}

/// Data-link loss: no ground-station HEARTBEAT for COM_DL_LOSS_T while armed
/// → NAV_DLL_ACT (here 3, land), said when it fires and when the link is back;
/// with NAV_DLL_ACT 0 it is only said; COM_DLL_EXCEPT exempts a mode.
#[test]
fn data_link_loss_lands_when_told_to() {
    let gcs_heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    });
    for (action, except, lands) in [(3.0, 0.0, true), (0.0, 0.0, false), (3.0, 2.0, false)] {
        let mut v = vehicle();
        param_set(&mut v, "NAV_DLL_ACT", action, 0.0);
        param_set(&mut v, "COM_DLL_EXCEPT", except, 0.0);
        param_set(&mut v, "COM_DL_LOSS_T", 5.0, 0.0); // fires at 6 s, in hold after the takeoff
        let mut emu = planar_sim::emulator::Emulator::new(Default::default());
        let mut now = 0.0;
        v.on_gcs(GCS, &hdr(), &gcs_heartbeat, now);
        fly_step(&mut v, &mut emu, &mut now);
        cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, now);
        cmd(&mut v, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 488.0 + 3.0], now);
        let mut out = Vec::new();
        for k in 0..900 {
            if k < 100 {
                v.on_gcs(GCS, &hdr(), &gcs_heartbeat, now); // the link, for the first second
            }
            out.extend(fly_step(&mut v, &mut emu, &mut now));
        }
        assert!(said(&out, "Data link lost"), "action {action}: said");
        assert_eq!(v.mode() == Mode::Land || !v.armed(), lands, "action {action} except {except}: mode {:?}", v.mode());
        out.extend(v.on_gcs(GCS, &hdr(), &gcs_heartbeat, now));
        out.extend(v.tick(now));
        assert!(said(&out, "Data link regained"));
    }
}

/// After the last item the vehicle holds, and MISSION_CURRENT stays
/// COMPLETE (MAVSDK's progress and is_mission_finished read it) until the
/// plan or its current item changes.
#[test]
fn a_finished_mission_stays_complete_while_holding() {
    let mut v = vehicle();
    let l = MavFrame::MAV_FRAME_LOCAL_NED;
    let plan = [
        item(0, MavCmd::MAV_CMD_NAV_TAKEOFF, l, 0, 0, -3.0, 0.0, 0.0),
        item(1, MavCmd::MAV_CMD_NAV_WAYPOINT, l, 20_000, 0, -3.0, 0.0, 0.1),
    ];
    upload_plan(&mut v, &plan);
    let (reached, _) = fly_mission(&mut v, 2_000);
    assert_eq!(reached.iter().map(|r| r.0).collect::<Vec<_>>(), vec![0, 1]);
    assert_eq!(v.mode(), Mode::Hold);
    let state = |v: &Vehicle| match v.message(MISSION_CURRENT_DATA::ID) {
        Some(MavMessage::MISSION_CURRENT(m)) => (m.mission_state, m.total),
        other => panic!("{other:?}"),
    };
    assert_eq!(state(&v), (MissionState::MISSION_STATE_COMPLETE, 2));
    v.tick(100.0);
    assert_eq!(state(&v).0, MissionState::MISSION_STATE_COMPLETE, "still, while holding");
    assert!(v.mission.set_current(0));
    assert_eq!(state(&v).0, MissionState::MISSION_STATE_NOT_STARTED, "a new current item: not started");
}

/// NAV_TAKEOFF's param7 is that takeoff's altitude AMSL (QGroundControl
/// sends home's AMSL + the height); the stored MIS_TAKEOFF_ALT is not
/// changed by it (NaN: MIS_TAKEOFF_ALT). An altitude that is not above home
/// (a height sent as if it were AMSL) is refused, saying why.
#[test]
fn a_takeoff_request_never_changes_mis_takeoff_alt() {
    let mut v = vehicle();
    state(&mut v, State::zeros(), 10_000, 0.0);
    cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 0.0);
    let before = v.config.vehicle.takeoff_altitude;
    let home_amsl = v.config.vehicle.home_alt as f32;
    let (r, out) = cmd(&mut v, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 7.0], 0.0);
    assert_eq!(r, MavResult::MAV_RESULT_DENIED, "7 m AMSL is below home ({home_amsl} m)");
    assert!(said(&out, "param7 is AMSL"));
    let (r, _) = cmd(&mut v, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, home_amsl + 7.0], 0.0);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(v.config.vehicle.takeoff_altitude, before, "MIS_TAKEOFF_ALT unchanged");
    assert_eq!(v.guidance.goal().map(|g| g.y), Some(7.0), "this takeoff goes to 7 m");
    cmd(&mut v, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, f32::NAN], 0.0);
    assert_eq!(v.guidance.goal().map(|g| g.y), Some(before), "NaN: MIS_TAKEOFF_ALT");
}

/// GLOBAL_POSITION_INT (MAVSDK's telemetry.position): the planar state on
/// the plane through home, in degE7 and mm AMSL; streamed and settable.
#[test]
fn global_position_follows_the_plane_through_home() {
    let mut v = vehicle();
    state(&mut v, State::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 10_000, 0.0);
    cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 0.0);
    state(&mut v, State::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 20_000, 0.01);
    let x = State::new(10.0, 4.0, 0.0, 2.0, -1.0, 0.0);
    // 10 m away at once: sent as a restart of plant time (a jump within a run is refused)
    state(&mut v, x, 3_000_000, 0.02);
    let Some(MavMessage::GLOBAL_POSITION_INT(g)) = v.message(GLOBAL_POSITION_INT_DATA::ID) else { panic!() };
    let geo = v.geo();
    assert_eq!((g.lat, g.lon), geo.lat_lon(10.0, 0.0), "10 m north of home (plane heading north)");
    assert_eq!(g.alt, ((geo.alt + 4.0) * 1000.0).round() as i32);
    assert_eq!(g.relative_alt, 4000);
    assert_eq!((g.vx, g.vy, g.vz), (200, 0, 100), "north at 2 m/s, descending at 1 m/s (NED z is down)");
    let (r, _) = cmd(&mut v, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [33.0, 200_000.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.1);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
}

/// A vehicle armed, taken off to 3 m (NAV_TAKEOFF, AMSL) and holding there,
/// its emulator, and the wall time.
fn taken_off_to_3m() -> (Vehicle, planar_sim::emulator::Emulator, f64) {
    let mut v = vehicle();
    let mut emu = planar_sim::emulator::Emulator::new(Default::default());
    let mut now = 0.0;
    fly_step(&mut v, &mut emu, &mut now);
    cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, now);
    cmd(&mut v, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 488.0 + 3.0], now);
    for _ in 0..500 {
        fly_step(&mut v, &mut emu, &mut now);
    }
    (v, emu, now)
}

/// DO_REPOSITION (MAVSDK's goto_location, a COMMAND_INT in degE7 and m
/// AMSL): flown to on the plane, then held; a point off the plane is DENIED.
#[test]
fn reposition_flies_to_a_point_on_the_plane_and_holds() {
    let (mut v, mut emu, mut now) = taken_off_to_3m();
    let geo = v.geo();
    let goto = |v: &mut Vehicle, n: f64, e: f64, alt: f32, now: f64| {
        let (lat, lon) = geo.lat_lon(n, e);
        let msg = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            command: MavCmd::MAV_CMD_DO_REPOSITION,
            frame: MavFrame::MAV_FRAME_GLOBAL,
            param1: -1.0,
            param2: 1.0,
            param4: f32::NAN,
            x: lat,
            y: lon,
            z: alt,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        v.on_gcs(GCS, &hdr(), &msg, now)
            .iter()
            .find_map(|o| match &o.msg {
                MavMessage::COMMAND_ACK(a) => Some(a.result),
                _ => None,
            })
            .unwrap()
    };
    assert_eq!(goto(&mut v, 50.0, 30.0, geo.alt as f32 + 5.0, now), MavResult::MAV_RESULT_DENIED, "30 m off the plane");
    assert_eq!(goto(&mut v, 12.0, 0.0, geo.alt as f32 + 6.0, now), MavResult::MAV_RESULT_ACCEPTED);
    for _ in 0..1500 {
        fly_step(&mut v, &mut emu, &mut now);
    }
    assert_eq!(v.mode(), Mode::Hold);
    assert!((emu.x[0] - 12.0).abs() < 0.05 && (emu.x[1] - 6.0).abs() < 0.05, "at the point: {:?}", emu.x);
}

/// SYS_STATUS says what MAVSDK's health and QGC read: the plant state as
/// gyro, accelerometer and position source, PREARM_CHECK healthy exactly
/// when arming would be accepted; EXTENDED_SYS_STATE's landed state comes
/// from where the vehicle is, not only from the mode.
#[test]
fn health_bits_and_landed_state_follow_the_plant() {
    use MavSysStatusSensor as S;
    let bits = |v: &Vehicle| v.sensor_bits();
    let landed = |v: &Vehicle| v.landed_state();
    let mut v = vehicle();
    let (present, _, health) = bits(&v);
    assert!(present.contains(S::MAV_SYS_STATUS_PREARM_CHECK | S::MAV_SYS_STATUS_SENSOR_GPS));
    assert!(!health.contains(S::MAV_SYS_STATUS_PREARM_CHECK), "no plant: not armable");
    assert!(!health.contains(S::MAV_SYS_STATUS_SENSOR_GPS));
    state(&mut v, State::zeros(), 10_000, 0.0);
    v.tick(0.0);
    let (_, _, health) = bits(&v);
    assert!(health
        .contains(S::MAV_SYS_STATUS_PREARM_CHECK | S::MAV_SYS_STATUS_SENSOR_GPS | S::MAV_SYS_STATUS_SENSOR_3D_GYRO));
    // what MAVSDK's health_all_ok needs: gyro, accelerometer and the heading
    // source ("magnetometer") present, enabled and healthy
    let all = S::MAV_SYS_STATUS_SENSOR_3D_GYRO | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL | S::MAV_SYS_STATUS_SENSOR_3D_MAG;
    let (present, enabled, health) = bits(&v);
    assert!(
        present.contains(all) && enabled.contains(all) && health.contains(all),
        "{present:?} {enabled:?} {health:?}"
    );
    assert_eq!(landed(&v), MavLandedState::MAV_LANDED_STATE_ON_GROUND);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 0.05).0, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(landed(&v), MavLandedState::MAV_LANDED_STATE_ON_GROUND, "armed on the ground is on the ground");
    let (_, enabled, _) = bits(&v);
    assert!(enabled.contains(S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL), "control enabled while armed");
    // (a second of plant time later: a gap, not a jump)
    state(&mut v, State::new(0.0, 3.0, 0.0, 0.0, 0.0, 0.0), 1_010_000, 0.1);
    assert_eq!(landed(&v), MavLandedState::MAV_LANDED_STATE_IN_AIR);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7], 0.1).0, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(landed(&v), MavLandedState::MAV_LANDED_STATE_LANDING);
    // the plant goes silent: unhealthy and not armable
    v.tick(1.0);
    let (_, _, health) = bits(&v);
    assert!(!health.contains(S::MAV_SYS_STATUS_PREARM_CHECK) && !health.contains(S::MAV_SYS_STATUS_SENSOR_GPS));
    // GPS_RAW_INT: the fix goes with the plant
    let Some(MavMessage::GPS_RAW_INT(g)) = v.message(GPS_RAW_INT_DATA::ID) else { panic!("GPS_RAW_INT") };
    assert_eq!(g.fix_type, GpsFixType::GPS_FIX_TYPE_NO_FIX);
    state(&mut v, State::new(0.0, 3.0, 0.0, 0.0, 0.0, 0.0), 2_010_000, 1.1);
    v.tick(1.1);
    let Some(MavMessage::GPS_RAW_INT(g)) = v.message(GPS_RAW_INT_DATA::ID) else { panic!("GPS_RAW_INT") };
    assert_eq!(g.fix_type, GpsFixType::GPS_FIX_TYPE_3D_FIX);
    assert_eq!(g.alt, 491_000, "home 488 m AMSL + 3 m");
}

/// DO_CHANGE_SPEED as a command: the path in flight goes on at the new
/// cruise speed, later repositions fly at it, −2 goes back to the limit, −1
/// changes nothing, and a bad speed is DENIED.
#[test]
fn change_speed_sets_the_cruise_speed_of_paths() {
    let (mut v, mut emu, mut now) = taken_off_to_3m();
    let speed = |p: [f32; 7], v: &mut Vehicle, now: f64| cmd(v, MavCmd::MAV_CMD_DO_CHANGE_SPEED, p, now).0;
    for bad in [
        [1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0],
        [1.0, f32::NAN, -1.0, 0.0, 0.0, 0.0, 0.0],
        [7.0, 2.0, -1.0, 0.0, 0.0, 0.0, 0.0],
    ] {
        assert_eq!(speed(bad, &mut v, now), MavResult::MAV_RESULT_DENIED, "{bad:?}");
    }
    let geo = v.geo();
    let (lat, lon) = geo.lat_lon(40.0, 0.0);
    let reposition = |v: &mut Vehicle, now: f64| {
        v.on_gcs(GCS, &hdr(), &crate::gcs::reposition(lat, lon, geo.alt as f32 + 3.0), now);
    };
    // 40 m at the default limit, then 1.5 m/s from halfway
    reposition(&mut v, now);
    let max = v.guidance.limits.speed_max;
    let mut top = 0.0f64;
    while emu.x[0] < 20.0 && now < 60.0 {
        fly_step(&mut v, &mut emu, &mut now);
        top = top.max(v.reference().v.x.abs());
    }
    assert!(top > 2.0, "the default limit is faster: {top:.2} (max {max})");
    assert_eq!(speed([1.0, 1.5, -1.0, 0.0, 0.0, 0.0, 0.0], &mut v, now), MavResult::MAV_RESULT_ACCEPTED);
    // braking to the new speed takes a while; after that the reference stays at or under it
    for _ in 0..300 {
        fly_step(&mut v, &mut emu, &mut now);
    }
    let mut later = 0.0f64;
    for _ in 0..500 {
        fly_step(&mut v, &mut emu, &mut now);
        later = later.max(v.reference().v.x.abs());
    }
    assert!(later <= 1.5 + 1e-6 && later > 1.0, "the path in flight goes on at 1.5 m/s: {later:.3}");
    assert_eq!(
        speed([1.0, -1.0, -1.0, 0.0, 0.0, 0.0, 0.0], &mut v, now),
        MavResult::MAV_RESULT_ACCEPTED,
        "-1: no change"
    );
    assert_eq!(v.cruise_speed, Some(1.5));
    assert_eq!(
        speed([1.0, -2.0, -1.0, 0.0, 0.0, 0.0, 0.0], &mut v, now),
        MavResult::MAV_RESULT_ACCEPTED,
        "-2: default"
    );
    assert_eq!(v.cruise_speed, None);
}

/// An offboard position step flown as PX4 flies one: shaped by the MPC_*
/// velocity and acceleration limits, a level 8 m step at 20 m holds its
/// altitude within 0.1 m and no input reaches a limit; a climb keeps to
/// MPC_Z_VEL_MAX_UP and a descent to MPC_Z_VEL_MAX_DN.
#[test]
fn position_steps_fly_inside_the_mpc_limits() {
    let mut v = vehicle();
    let start = State::new(0.0, 20.0, 0.0, 0.0, 0.0, 0.0);
    let mut emu =
        planar_sim::emulator::Emulator::new(planar_sim::emulator::EmulatorConfig { x0: start, ..Default::default() });
    let mut now = 0.0;
    fly_step(&mut v, &mut emu, &mut now);
    cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, now);
    let model = v.config.model;
    let fly = |v: &mut Vehicle, emu: &mut planar_sim::emulator::Emulator, now: &mut f64, goal: [f32; 2], secs: f64| {
        let (mut dy, mut vx, mut vup, mut vdn, mut sat) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0usize);
        let y0 = emu.x[1];
        for k in 0..(secs * 100.0) as usize {
            if k % 5 == 0 {
                target(v, goal[0], -goal[1], *now);
            }
            if k == 20 {
                assert_eq!(cmd(v, MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD, *now).0, MavResult::MAV_RESULT_ACCEPTED);
            }
            fly_step(v, emu, now);
            dy = dy.max((emu.x[1] - y0).abs());
            vx = vx.max(emu.x[3].abs());
            vup = vup.max(emu.x[4]);
            vdn = vdn.max(-emu.x[4]);
            let u = v.last_input();
            if u.thrust >= 0.999 * model.thrust_max || u.thrust <= 1e-3 || u.torque.abs() >= 0.999 * model.torque_max {
                sat += 1;
            }
        }
        (dy, vx, vup, vdn, sat)
    };
    let (dy, vx, _, _, sat) = fly(&mut v, &mut emu, &mut now, [8.0, 20.0], 12.0);
    assert!((emu.x[0] - 8.0).abs() < 0.05, "reached x = 8: {}", emu.x[0]);
    assert!(dy < 0.1, "a level step holds its altitude: {dy:.3} m off");
    assert_eq!(sat, 0, "no input at a limit");
    let xy = v.config.vehicle.xy_vel_max;
    assert!(vx <= xy * 1.05, "MPC_XY_VEL_MAX {xy}: {vx:.2}");
    let (_, _, vup, _, sat) = fly(&mut v, &mut emu, &mut now, [8.0, 40.0], 15.0);
    assert!((emu.x[1] - 40.0).abs() < 0.05, "climbed to 40: {}", emu.x[1]);
    let up = v.config.vehicle.z_vel_max_up;
    assert!(vup <= up * 1.05 && vup > 0.8 * up, "MPC_Z_VEL_MAX_UP {up}: {vup:.2}");
    assert_eq!(sat, 0);
    let (_, _, _, vdn, sat) = fly(&mut v, &mut emu, &mut now, [8.0, 25.0], 20.0);
    assert!((emu.x[1] - 25.0).abs() < 0.05, "down to 25: {}", emu.x[1]);
    let dn = v.config.vehicle.z_vel_max_dn;
    assert!(vdn <= dn * 1.05 && vdn > 0.8 * dn, "MPC_Z_VEL_MAX_DN {dn}: {vdn:.2}");
    assert_eq!(sat, 0);
}

fn request(v: &mut Vehicle, id: u32, now: f64) -> (MavResult, Option<MavMessage>) {
    let (r, out) = cmd(v, MavCmd::MAV_CMD_REQUEST_MESSAGE, [id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], now);
    (r, out.into_iter().map(|o| o.msg).find(|m| m.message_id() == id))
}

/// The messages a PX4 ground station can ask for, each from the plant
/// state and the controller's input, answered on request and as streams.
#[test]
fn every_telemetry_message_a_px4_link_has_is_there_on_request_and_as_a_stream() {
    let (mut v, mut emu, mut now) = taken_off_to_3m();
    for _ in 0..50 {
        fly_step(&mut v, &mut emu, &mut now);
    }
    let x = emu.x;
    let alt0 = v.geo().alt;
    let ids = [
        ALTITUDE_DATA::ID,
        VFR_HUD_DATA::ID,
        SYSTEM_TIME_DATA::ID,
        ODOMETRY_DATA::ID,
        HIGHRES_IMU_DATA::ID,
        ACTUATOR_OUTPUT_STATUS_DATA::ID,
        HIL_STATE_QUATERNION_DATA::ID,
        GPS_GLOBAL_ORIGIN_DATA::ID,
        FLIGHT_INFORMATION_DATA::ID,
    ];
    for id in ids {
        let (r, m) = request(&mut v, id, now);
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "REQUEST_MESSAGE {id}");
        match m.unwrap_or_else(|| panic!("no reply to REQUEST_MESSAGE {id}")) {
            MavMessage::ALTITUDE(a) => {
                assert!((a.altitude_amsl as f64 - (alt0 + x[1])).abs() < 1e-3);
                assert!(
                    (a.altitude_relative as f64 - x[1]).abs() < 1e-3 && (a.bottom_clearance as f64 - x[1]).abs() < 1e-3
                );
            }
            MavMessage::VFR_HUD(h) => {
                let hover = 100.0 * v.config.model.hover_thrust() / v.config.model.thrust_max;
                assert!((h.throttle as f64 - hover).abs() <= 2.0, "throttle {} near hover {hover:.0}", h.throttle);
                assert!((h.alt as f64 - (alt0 + x[1])).abs() < 1e-3 && h.heading == 0);
            }
            MavMessage::SYSTEM_TIME(t) => {
                assert_eq!(t.time_unix_usec, 0, "no clock given: unknown");
                assert_eq!(t.time_boot_ms, (emu.time_usec / 1000) as u32 - 10, "the last state's time");
            }
            MavMessage::ODOMETRY(o) => assert!((o.z as f64 + x[1]).abs() < 1e-3),
            MavMessage::HIGHRES_IMU(i) => {
                assert!((i.zacc as f64 + v.last_input().thrust / v.config.model.mass).abs() < 1e-4, "specific force");
                assert!(i.xmag.is_nan() && i.fields_updated.bits() == 63);
            }
            MavMessage::ACTUATOR_OUTPUT_STATUS(a) => {
                let m = v.config.model;
                let r = m.unmix(v.last_input());
                assert_eq!(a.active, 2);
                assert!((a.actuator[0] as f64 - r.u1 / m.rotor_thrust_max).abs() < 1e-5);
                assert!((a.actuator[1] as f64 - r.u2 / m.rotor_thrust_max).abs() < 1e-5);
            }
            MavMessage::HIL_STATE_QUATERNION(h) => {
                let Some(MavMessage::GLOBAL_POSITION_INT(g)) = v.message(GLOBAL_POSITION_INT_DATA::ID) else {
                    panic!()
                };
                assert_eq!((h.lat, h.lon, h.alt), (g.lat, g.lon, g.alt));
            }
            MavMessage::GPS_GLOBAL_ORIGIN(o) => {
                let g = v.geo();
                assert_eq!((o.latitude, o.longitude), ((g.lat * 1e7).round() as i32, (g.lon * 1e7).round() as i32));
                assert_eq!(o.altitude, (g.alt * 1000.0).round() as i32);
            }
            MavMessage::FLIGHT_INFORMATION(f) => {
                assert_eq!(f.flight_uuid, 1, "the first arming");
                assert!(f.takeoff_time_utc > f.arming_time_utc, "armed at plant time 0, then took off: {f:?}");
            }
            other => panic!("{other:?}"),
        }
        // each stream can be set to 10 Hz (PX4 streams the origin too, at 1 Hz by default)
        let (r, _) =
            cmd(&mut v, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [id as f32, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0], now);
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "SET_MESSAGE_INTERVAL {id}");
        let n = (0..100).flat_map(|k| v.tick(now + 0.01 * k as f64)).filter(|o| o.msg.message_id() == id).count();
        assert!((9..=11).contains(&n), "{id} at 10 Hz: {n}");
    }
    // with the shell's clock: UNIX time
    v.unix_time_at_start = Some(1.8e9);
    v.tick(now + 1.0);
    let Some(MavMessage::SYSTEM_TIME(t)) = v.message(SYSTEM_TIME_DATA::ID) else { panic!() };
    assert!((t.time_unix_usec as f64 * 1e-6 - (1.8e9 + now + 1.0)).abs() < 1e-3);
}

#[test]
fn set_gps_global_origin_moves_the_frame_when_disarmed_and_always_answers() {
    let mut v = vehicle();
    state(&mut v, State::zeros(), 10_000, 0.0);
    let set = |v: &mut Vehicle, lat: f64, now: f64| {
        let msg = MavMessage::SET_GPS_GLOBAL_ORIGIN(SET_GPS_GLOBAL_ORIGIN_DATA {
            latitude: (lat * 1e7) as i32,
            longitude: 85_000_000,
            altitude: 500_000,
            target_system: 1,
            time_usec: 0,
        });
        let out = v.on_gcs(GCS, &hdr(), &msg, now);
        out.into_iter().find_map(|o| match o.msg {
            MavMessage::GPS_GLOBAL_ORIGIN(g) => Some(g),
            _ => None,
        })
    };
    let g = set(&mut v, 47.5, 0.0).expect("GPS_GLOBAL_ORIGIN answers");
    assert_eq!((g.latitude, g.longitude, g.altitude), (475_000_000, 85_000_000, 500_000));
    assert!((v.geo().lat - 47.5).abs() < 1e-9 && (v.geo().alt - 500.0).abs() < 1e-9, "the frame moved");
    let Some(MavMessage::GLOBAL_POSITION_INT(p)) = v.message(GLOBAL_POSITION_INT_DATA::ID) else { panic!() };
    assert_eq!((p.lat, p.alt), (475_000_000, 500_000), "the position follows");
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 0.01).0, MavResult::MAV_RESULT_ACCEPTED);
    let g = set(&mut v, 10.0, 0.02).expect("answers armed too");
    assert_eq!(g.latitude, 475_000_000, "armed: not moved");
    let g = set(&mut v, 120.0, 0.03).unwrap();
    assert_eq!(g.latitude, 475_000_000);
}

/// DO_FLIGHTTERMINATION cuts the motors at once and locks arming out until
/// a reboot; PREFLIGHT_REBOOT_SHUTDOWN is refused armed, and disarmed
/// restarts the vehicle (keeping plan and parameters) or asks the shell to
/// stop.
#[test]
fn terminate_locks_out_until_reboot_and_reboot_keeps_what_px4_keeps() {
    let (mut v, mut emu, mut now) = taken_off_to_3m();
    let reboot = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, reboot, now).0, MavResult::MAV_RESULT_DENIED);
    let plan = [item(0, MavCmd::MAV_CMD_NAV_WAYPOINT, MavFrame::MAV_FRAME_LOCAL_NED, 10_000, 0, -3.0, 0.0, 0.0)];
    upload_plan(&mut v, &plan);
    param_set(&mut v, "MPC_XY_VEL_MAX", 7.0, now);
    let (r, out) = cmd(&mut v, MavCmd::MAV_CMD_DO_FLIGHTTERMINATION, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], now);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(said(&out, "Flight termination") && !v.armed());
    let out = fly_step(&mut v, &mut emu, &mut now);
    let zero = out.iter().any(|o| matches!(&o.msg, MavMessage::HIL_ACTUATOR_CONTROLS(c) if c.controls[3] == 0.0));
    assert!(zero, "motors off at once");
    let off = [0.0; 7];
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_DO_FLIGHTTERMINATION, off, now).0, MavResult::MAV_RESULT_DENIED);
    let (r, out) = cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, now);
    assert_eq!(r, MavResult::MAV_RESULT_DENIED, "no arming after termination");
    assert!(said(&out, "reboot first"));
    for _ in 0..300 {
        fly_step(&mut v, &mut emu, &mut now); // falls to the ground
    }
    let (r, out) = cmd(&mut v, MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, reboot, now);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(said(&out, "Rebooted"));
    assert_eq!(v.mission.plan().len(), 1, "the plan survives a reboot");
    assert_eq!(v.config.vehicle.xy_vel_max, 7.0, "and the parameters");
    fly_step(&mut v, &mut emu, &mut now);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, now).0, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7], now).0, MavResult::MAV_RESULT_ACCEPTED);
    assert!(!v.shutdown_requested());
    let shutdown = [2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, shutdown, now).0, MavResult::MAV_RESULT_ACCEPTED);
    assert!(v.shutdown_requested());
    let bootloader = [3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        cmd(&mut v, MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, bootloader, now).0,
        MavResult::MAV_RESULT_UNSUPPORTED
    );
}

/// NAV_DELAY (what MAVSDK sends for a mission item's loiter_time_s) waits
/// its param1 seconds where the vehicle is; a time-of-day delay is refused.
#[test]
fn nav_delay_waits_where_the_vehicle_is() {
    let mut v = vehicle();
    let l = MavFrame::MAV_FRAME_LOCAL_NED;
    let mission = MavFrame::MAV_FRAME_MISSION;
    let plan = [
        item(0, MavCmd::MAV_CMD_NAV_TAKEOFF, l, 0, 0, -3.0, 0.0, 0.0),
        item(1, MavCmd::MAV_CMD_NAV_WAYPOINT, l, 20_000, 0, -3.0, 0.0, 0.1),
        mission::Item { z: f32::NAN, ..item(2, MavCmd::MAV_CMD_NAV_DELAY, mission, 0, 0, 0.0, 3.0, -1.0) },
        item(3, MavCmd::MAV_CMD_NAV_WAYPOINT, l, 40_000, 0, -3.0, 0.0, 0.1),
    ];
    upload_plan(&mut v, &plan);
    let (reached, samples) = fly_mission_recorded(&mut v, 3000);
    let at = |seq: u16| reached.iter().find(|r| r.0 == seq).map(|r| r.1).unwrap_or_else(|| panic!("{seq} reached"));
    let waited = at(2) - at(1);
    assert!((waited - 3.0).abs() < 0.05, "waited {waited:.2} s");
    let still = samples.iter().filter(|s| s.t > at(1) + 0.5 && s.t < at(2)).all(|s| (s.x[0] - 2.0).abs() < 0.05);
    assert!(still, "at the waypoint while waiting");
    assert!(at(3) > at(2));
    let bad = mission::Item { params: [-1.0, 12.0, 0.0, 0.0], ..plan[2] };
    assert_eq!(bad.check(), Err(MavMissionResult::MAV_MISSION_INVALID_PARAM1));
}

/// Offboard acceleration setpoints (MAVSDK's set_acceleration_ned) are
/// flown: the velocity grows as asked (its cap at MPC_XY_VEL_MAX is the
/// guidance's test); a
/// global setpoint (set_position_global) flies to its point on the plane.
#[test]
fn offboard_acceleration_and_global_setpoints_are_flown() {
    let (mut v, mut emu, mut now) = taken_off_to_3m();
    let accel = |v: &mut Vehicle, ax: f32, now: f64| {
        let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            afx: ax,
            type_mask: PositionTargetTypemask::from_bits_truncate(0b0000_1100_0011_1111),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        });
        v.on_gcs(GCS, &hdr(), &msg, now);
    };
    let y0 = emu.x[1];
    let mut top = 0.0f64;
    for k in 0..600 {
        if k % 5 == 0 {
            accel(&mut v, 1.0, now);
        }
        if k == 20 {
            assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD, now).0, MavResult::MAV_RESULT_ACCEPTED);
        }
        fly_step(&mut v, &mut emu, &mut now);
        if k == 220 {
            // 2 s of 1 m/s² since OFFBOARD: about 2 m/s
            assert!((emu.x[3] - 2.0).abs() < 0.25, "vx {:.2} after 2 s at 1 m/s²", emu.x[3]);
        }
        top = top.max(emu.x[3]);
    }
    assert!((emu.x[1] - y0).abs() < 0.1, "altitude held: {:.2}", emu.x[1] - y0);
    let xy = v.config.vehicle.xy_vel_max;
    assert!(top > 5.0 && top <= xy * 1.05, "5.8 s at 1 m/s², under MPC_XY_VEL_MAX {xy}: {top:.2}");
    // a global position setpoint 10 m back along the plane, 2 m up (relative to home)
    let geo = v.geo();
    let here = emu.x[0];
    let (lat, lon) = geo.lat_lon(here - 10.0, 0.0);
    let global = SET_POSITION_TARGET_GLOBAL_INT_DATA {
        lat_int: lat,
        lon_int: lon,
        alt: 5.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(2552),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        ..Default::default()
    };
    for k in 0..3000 {
        if k % 5 == 0 {
            v.on_gcs(GCS, &hdr(), &MavMessage::SET_POSITION_TARGET_GLOBAL_INT(global.clone()), now);
        }
        fly_step(&mut v, &mut emu, &mut now);
    }
    assert!((emu.x[0] - (here - 10.0)).abs() < 0.05 && (emu.x[1] - 5.0).abs() < 0.05, "at {:?}", emu.x);
}

/// The vehicle faces MIS_PLANE_HDG: a yaw other than that, in a setpoint, a
/// reposition or a mission waypoint, is accepted and said to be ignored.
#[test]
fn a_yaw_the_vehicle_cannot_fly_is_said_to_be_ignored() {
    let (mut v, mut emu, mut now) = taken_off_to_3m();
    let l = MavFrame::MAV_FRAME_LOCAL_NED;
    let yawed = mission::Item {
        params: [0.0, 0.0, 0.0, 90.0],
        ..item(0, MavCmd::MAV_CMD_NAV_WAYPOINT, l, 0, 0, -3.0, 0.0, 0.0)
    };
    let plain = mission::Item { params: [0.0, 0.0, 0.0, f32::NAN], ..yawed };
    let upload_says = |v: &mut Vehicle, items: &[mission::Item]| said(&upload_plan(v, items), "yaw of 1 items ignored");
    assert!(!upload_says(&mut v, &[plain]));
    assert!(upload_says(&mut v, &[yawed]));
    let p = |yaw: f32| [-1.0, 1.0, 0.0, yaw, f32::NAN, f32::NAN, f32::NAN];
    let (r, out) = cmd(&mut v, MavCmd::MAV_CMD_DO_REPOSITION, p(90.0), now);
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert!(said(&out, "Reposition yaw ignored"));
    assert!(!said(&cmd(&mut v, MavCmd::MAV_CMD_DO_REPOSITION, p(f32::NAN), now).1, "yaw ignored"));
    let yaw_setpoint = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        z: -3.0,
        yaw: 1.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(2552),
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    });
    assert!(said(&v.on_gcs(GCS, &hdr(), &yaw_setpoint, now), "Setpoint yaw ignored"));
    assert!(!said(&v.on_gcs(GCS, &hdr(), &yaw_setpoint, now + 0.05), "yaw ignored"), "said every 10 s at most");
    fly_step(&mut v, &mut emu, &mut now);
}

/// OFFBOARD attitude setpoints (MAVSDK's set_attitude): the vehicle pitches
/// as asked with the thrust asked and accelerates along the plane; when the
/// stream stops it falls back to holding, braking from its motion.
#[test]
fn offboard_attitude_setpoints_are_flown_and_their_loss_brakes() {
    let (mut v, mut emu, mut now) = taken_off_to_3m();
    let m = v.config.model;
    let pitch = -5f64.to_radians(); // nose down: forward (north)
    let thrust = (m.hover_thrust() / pitch.cos() / m.thrust_max) as f32;
    let msg = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        q: [(pitch / 2.0).cos() as f32, 0.0, (pitch / 2.0).sin() as f32, 0.0],
        thrust,
        type_mask: AttitudeTargetTypemask::from_bits_truncate(7),
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let y0 = emu.x[1];
    for k in 0..300 {
        if k % 5 == 0 {
            v.on_gcs(GCS, &hdr(), &msg, now);
        }
        if k == 1 {
            assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD, now).0, MavResult::MAV_RESULT_ACCEPTED);
        }
        fly_step(&mut v, &mut emu, &mut now);
    }
    assert!((emu.x[2] + pitch).abs() < 0.01, "pitched as asked: θ {:.3} for pitch {pitch:.3}", emu.x[2]);
    let a = 9.81 * pitch.tan().abs();
    assert!((emu.x[3] - a * 2.9).abs() < 0.5, "accelerating at g·tan(5°): vx {:.2}", emu.x[3]);
    assert!((emu.x[1] - y0).abs() < 0.3, "about level: {:.2} m", emu.x[1] - y0);
    // the stream stops: after COM_OF_LOSS_T the vehicle holds, braking
    for _ in 0..1000 {
        fly_step(&mut v, &mut emu, &mut now);
    }
    assert_eq!(v.mode(), Mode::Hold);
    assert!(emu.x[3].abs() < 0.05 && emu.x[4].abs() < 0.05, "stopped: {:?}", emu.x);
}

/// Each link keeps its own streams: SET_MESSAGE_INTERVAL and RADIO_STATUS
/// act on the link they came on; an absurd RADIO_STATUS is said and
/// ignored, and the streams go on as before.
#[test]
fn links_keep_their_own_streams_intervals_and_radio_throttle() {
    use links::{LinkMode, LinkTelemetry};
    let mut v = vehicle();
    v.set_links(vec![
        LinkTelemetry::new(LinkMode::Normal, links::UDP_DATARATE),
        LinkTelemetry::new(LinkMode::Normal, 2880.0).with_radio_ctl(true),
    ]);
    let (udp, radio) = (GCS, GCS + 1);
    v.set_peer_link(udp, 0);
    v.set_peer_link(radio, 1);
    state(&mut v, State::zeros(), 10_000, 0.0);
    let count = |v: &mut Vehicle, from: f64, link: usize, id: u32| -> usize {
        (0..200)
            .flat_map(|k| v.tick(from + 0.01 * k as f64))
            .filter(|o| o.dest == Dest::Link(link) && o.msg.message_id() == id)
            .count()
    };
    assert_eq!(count(&mut v, 0.0, 0, ATTITUDE_DATA::ID), 30, "15 Hz on a normal link");
    assert_eq!(count(&mut v, 2.0, 1, ATTITUDE_DATA::ID), 30);
    // an interval set from the peer on link 1 changes link 1 only
    let msg = crate::gcs::command_long(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [30.0, 200_000.0, 0., 0., 0., 0., 0.], 0);
    v.on_gcs(radio, &hdr(), &msg, 4.0);
    assert_eq!(count(&mut v, 4.0, 1, ATTITUDE_DATA::ID), 10, "5 Hz on link 1");
    assert_eq!(count(&mut v, 6.0, 0, ATTITUDE_DATA::ID), 30, "15 Hz on link 0");
    // RADIO_STATUS at 10 % txbuf slows link 1 (serial-like: radio_ctl), not link 0
    let rs = |txbuf: u8| MavMessage::RADIO_STATUS(RADIO_STATUS_DATA { txbuf, rssi: 200, ..Default::default() });
    for k in 0..10 {
        v.on_gcs(radio, &MavHeader { system_id: 51, component_id: 68, sequence: k }, &rs(10), 8.0 + 0.01 * k as f64);
    }
    assert!(v.link(1).unwrap().rate_mult() < 0.2, "{}", v.link(1).unwrap().rate_mult());
    assert_eq!(v.link(0).unwrap().rate_mult(), 1.0);
    let slowed = count(&mut v, 8.1, 1, ATTITUDE_DATA::ID);
    assert!(slowed <= 2, "5 Hz x 0.107: {slowed}");
    // an absurd one: a STATUSTEXT, and nothing changes
    let before = v.link(1).unwrap().rate_mult();
    let out = v.on_gcs(radio, &hdr(), &rs(250), 10.2);
    let out: Vec<Out> = out.into_iter().chain(v.tick(10.2)).collect();
    assert!(out.iter().any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(t)
        if String::from_utf8_lossy(&t.text[..]).contains("RADIO_STATUS ignored: txbuf 250"))));
    assert_eq!(v.link(1).unwrap().rate_mult(), before);
    // once said, not again for 10 s
    let again: Vec<Out> = v.on_gcs(radio, &hdr(), &rs(250), 11.0).into_iter().chain(v.tick(11.0)).collect();
    assert!(!again.iter().any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(_))));
    // the radio gone quiet for MAV_RADIO_TOUT: back to the set rate
    assert_eq!(count(&mut v, 16.0, 1, ATTITUDE_DATA::ID), 10);
}

/// PX4's simulator API on the plant link: detected from its messages,
/// answered per motor through the mixer (0 while disarmed, the rest of the
/// slots 0), flown from HIL_STATE_QUATERNION until ODOMETRY comes (then
/// from ODOMETRY only, one answer per step), the motor parameters held
/// while armed, bad ground truth refused with a STATUSTEXT.
#[test]
fn px4_simulator_api_per_motor_outputs_and_the_motors_held_in_flight() {
    use planar_sim::px4sim::{hil_state_quaternion, Origin};
    let mut v = vehicle();
    let answers = |out: &[Out]| -> Vec<HIL_ACTUATOR_CONTROLS_DATA> {
        out.iter()
            .filter_map(|o| match &o.msg {
                MavMessage::HIL_ACTUATOR_CONTROLS(c) if o.dest == Dest::Plant => Some(c.clone()),
                _ => None,
            })
            .collect()
    };
    // a HIL_SENSOR before any state: PX4's API from now on, answered with motors off
    let out = v.on_plant(&MavMessage::HIL_SENSOR(HIL_SENSOR_DATA { time_usec: 10_000, ..Default::default() }), 0.0);
    assert_eq!(answers(&out).len(), 1);
    assert_eq!(answers(&out)[0].controls, [0.0; 16]);
    assert_eq!(v.plant_api(), (true, StateSource::None));
    let o = Origin::default();
    let hsq = |x: &State, t: u64| MavMessage::HIL_STATE_QUATERNION(hil_state_quaternion(x, [0.0, 0.0], 9.81, &o, t));
    let mut t = 10_000u64;
    let mut now = 0.0;
    for _ in 0..20 {
        t += 10_000;
        now += 0.01;
        let a = answers(&v.on_plant(&hsq(&State::zeros(), t), now));
        assert_eq!(a.len(), 1);
        assert_eq!(a[0].controls, [0.0; 16], "disarmed: every motor off");
        assert_eq!(a[0].time_usec, t);
    }
    assert_eq!(v.plant_api().1, StateSource::GroundTruth);
    assert_eq!(
        cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0., 0., 0., 0., 0., 0.], now).0,
        MavResult::MAV_RESULT_ACCEPTED
    );
    // armed at rest on the ground, hover-level commands: two motors, the rest of the slots 0
    t += 10_000;
    let a = answers(&v.on_plant(&hsq(&State::new(0.0, 1.0, 0.0, 0.0, 0.0, 0.0), t), now + 0.01));
    let c = a[0].controls;
    assert!(c[0] > 0.0 && c[0] <= 1.0 && c[1] > 0.0 && c[1] <= 1.0, "{c:?}");
    assert!(c[2..].iter().all(|&u| u == 0.0) && c.iter().all(|u| u.is_finite()));
    assert!(a[0].mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    // ODOMETRY for the same step: no second answer; from then on ground truth is not flown
    assert!(answers(
        &v.on_plant(&MavMessage::ODOMETRY(ned::odometry(&State::new(0.0, 1.0, 0.0, 0.0, 0.0, 0.0), t)), now + 0.01)
    )
    .is_empty());
    assert_eq!(v.plant_api().1, StateSource::Odometry);
    assert!(answers(&v.on_plant(&hsq(&State::zeros(), t + 10_000), now + 0.02)).is_empty());
    assert_eq!(
        answers(&v.on_plant(
            &MavMessage::ODOMETRY(ned::odometry(&State::new(0.0, 1.0, 0.0, 0.0, 0.0, 0.0), t + 10_000)),
            now + 0.02
        ))
        .len(),
        1
    );
    // the motors cannot change while armed: PARAM_VALUE with the old value, and why
    let (val, out) = param_set(&mut v, "CA_ROTOR0_PX", 0.4, now + 0.03);
    assert_eq!(val, 0.25);
    assert!(out.iter().any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(_))) || !v.drain_status().is_empty());
    let (val, _) = param_set(&mut v, "CA_ROTOR_COUNT", 4.0, now + 0.03);
    assert_eq!(super::params::decode(MavParamType::MAV_PARAM_TYPE_INT32, val), 2.0);
    // a gain may (as before)
    assert!((param_set(&mut v, "CBF_RATE", 2.0, now + 0.03).0 - 2.0).abs() < 1e-6);
    // disarmed, an asymmetric layout is refused by name, a symmetric one taken
    cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 21196.0, 0., 0., 0., 0., 0.], now + 0.04);
    let (val, out) = param_set(&mut v, "CA_ROTOR0_PX", 0.4, now + 0.05);
    assert_eq!(val, 0.25);
    let said: Vec<String> = out
        .iter()
        .chain(v.drain_status().iter())
        .filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(t) => Some(String::from_utf8_lossy(&t.text[..]).into_owned()),
            _ => None,
        })
        .collect();
    assert!(said.iter().any(|t| t.contains("CA_ROTOR0_PX")), "{said:?}");
    assert!((param_set(&mut v, "CA_ROTOR0_CT", 20.0, now + 0.05).0 - 20.0).abs() < 1e-6);
}

/// Bad ground truth from a PX4 simulator is refused and said; the last
/// good state stands.
#[test]
fn bad_ground_truth_is_refused_and_said() {
    use planar_sim::px4sim::{hil_state_quaternion, Origin};
    let mut v = vehicle();
    let mut h = hil_state_quaternion(&State::zeros(), [0.0, 0.0], 9.81, &Origin::default(), 10_000);
    v.on_plant(&MavMessage::HIL_STATE_QUATERNION(h.clone()), 0.0);
    h.time_usec = 20_000;
    h.attitude_quaternion = [f32::NAN, 0.0, 0.0, 0.0];
    let out = v.on_plant(&MavMessage::HIL_STATE_QUATERNION(h), 0.01);
    assert!(out.iter().any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(t)
        if String::from_utf8_lossy(&t.text[..]).contains("Plant state refused"))));
    assert!(!out.iter().any(|o| o.dest == Dest::Plant));
    assert_eq!(v.plant_state(), Some(State::zeros()));
}

/// Flown from a PX4 simulator's sensors (PX4 gazebo-classic's models on
/// HIL_SENSOR and HIL_GPS, at rest on the ground): arming is refused
/// with PX4's reason until the filter has converged, and accepted after;
/// ESTIMATOR_STATUS and SYS_STATUS's GPS bit follow the filter; ground
/// truth is kept, not flown; a NaN sample is refused and said, and the
/// step still answered.
#[test]
fn flown_from_sensors_arming_waits_for_the_filter() {
    use planar_sim::px4sim::{hil_state_quaternion, Origin};
    use planar_sim::sensors::{SensorConfig, Sensors};
    let mut v = vehicle();
    let o = Origin::default();
    let x = State::zeros();
    let mut sensors = Sensors::new(SensorConfig::default(), 0.01, 7);
    let g = Config::default().model.gravity;
    let mut texts = Vec::new();
    let mut step = |v: &mut Vehicle, k: u64, texts: &mut Vec<String>| -> Vec<Out> {
        let t = 10_000 * k;
        let mut out =
            v.on_plant(&MavMessage::HIL_SENSOR(sensors.hil_sensor(&x, [0.0, 0.0], g, &o, t)), k as f64 * 0.01);
        if let Some(gps) = sensors.hil_gps(&x, &o, t) {
            out.extend(v.on_plant(&MavMessage::HIL_GPS(gps), k as f64 * 0.01));
        }
        let hsq = hil_state_quaternion(&x, [0.0, 0.0], g, &o, t);
        assert!(v.on_plant(&MavMessage::HIL_STATE_QUATERNION(hsq), k as f64 * 0.01).is_empty(), "truth not flown");
        texts.extend(out.iter().filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(s) => Some(String::from_utf8_lossy(&s.text[..]).trim_end_matches('\0').to_string()),
            _ => None,
        }));
        out
    };
    let arm =
        |v: &mut Vehicle, now: f64| cmd(v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0., 0., 0., 0., 0., 0.], now);
    // 2 s of sensors: every step answered, the filter not yet settled
    for k in 1..=200 {
        let out = step(&mut v, k, &mut texts);
        assert_eq!(out.iter().filter(|o| o.dest == Dest::Plant).count(), 1, "step {k} answered once");
    }
    assert_eq!(v.plant_api(), (true, StateSource::Sensors));
    let (r, out) = arm(&mut v, 2.0);
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    assert!(
        out.iter().any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(s)
            if String::from_utf8_lossy(&s.text[..]).starts_with("Preflight Fail"))),
        "said why"
    );
    let health = |v: &Vehicle| v.sensor_bits().2;
    assert!(!health(&v).contains(MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK));
    // 15 s more: converged, the position valid, armed
    for k in 201..=1700 {
        step(&mut v, k, &mut texts);
    }
    let Some(MavMessage::ESTIMATOR_STATUS(es)) = v.message(ESTIMATOR_STATUS_DATA::ID) else { panic!() };
    let need = EstimatorStatusFlags::ESTIMATOR_ATTITUDE
        | EstimatorStatusFlags::ESTIMATOR_VELOCITY_HORIZ
        | EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_ABS
        | EstimatorStatusFlags::ESTIMATOR_POS_VERT_ABS;
    assert!(es.flags.contains(need), "{:?}", es.flags);
    assert!(es.pos_horiz_accuracy > 0.0 && es.pos_horiz_accuracy < 1.0, "{}", es.pos_horiz_accuracy);
    assert!(health(&v)
        .contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS | MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK));
    let est = v.position();
    assert!(est.norm() < 0.5, "the estimate at rest near the origin: {est:?}");
    assert_eq!(arm(&mut v, 17.0).0, MavResult::MAV_RESULT_ACCEPTED, "{texts:?}");
    // a NaN accelerometer sample: refused and said, the step answered with the last input
    let mut bad = sensors.hil_sensor(&x, [0.0, 0.0], g, &o, 10_000 * 1701);
    bad.xacc = f32::NAN;
    let out = v.on_plant(&MavMessage::HIL_SENSOR(bad), 17.01);
    assert_eq!(out.iter().filter(|o| o.dest == Dest::Plant).count(), 1);
    assert!(out.iter().any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(s)
        if String::from_utf8_lossy(&s.text[..]).starts_with("IMU refused"))));
    // a fix of type 1 (no fix): refused and said, never fused
    let before = v.nav.status().gnss_received;
    let mut nofix = sensors.hil_gps(&x, &o, 10_000 * 1702).unwrap_or_else(|| planar_sim::px4sim::hil_gps_no_fix(0));
    nofix.fix_type = 1;
    nofix.time_usec = 10_000 * 1702;
    let out = v.on_plant(&MavMessage::HIL_GPS(nofix), 17.02);
    assert_eq!(v.nav.status().gnss_received, before);
    assert!(out.iter().any(|o| matches!(&o.msg, MavMessage::STATUSTEXT(s)
        if String::from_utf8_lossy(&s.text[..]).starts_with("GNSS refused"))));
}
