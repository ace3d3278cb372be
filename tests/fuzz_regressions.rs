//! Every crash the fuzz targets (`fuzz/`, docs/FUZZING.md) found, replayed
//! against the same function: the harness is the fuzz crate's own file,
//! included here, so a test and its target cannot drift apart. Each test
//! holds its input inline (the artifact's bytes) and says what it was.

#[path = "../fuzz/src/harness.rs"]
mod harness;

use mavlink::dialects::common::*;
use mavlink::MavHeader;

/// The harness's checksum repair writes the checksums the encoder writes
/// (so repaired inputs reach the payload decoder), for MAVLink 1 and 2 and
/// a 32-bit system id.
#[test]
fn checksum_repair_matches_the_encoder() {
    let msg = planar_offboard::gcs::command_long(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0], 0);
    for system_id in [255, 70_000] {
        let frame = planar_sim::wire::encode(MavHeader { system_id, component_id: 190, sequence: 4 }, &msg);
        let mut broken = frame.clone();
        let n = broken.len();
        broken[n - 1] ^= 0x5a;
        harness::repair_crcs(&mut broken);
        assert_eq!(broken, frame, "system id {system_id}");
    }
    let mut v1 = Vec::new();
    let h = MavHeader { system_id: 1, component_id: 1, sequence: 0 };
    mavlink::write_versioned_msg(
        &mut v1,
        mavlink::MavlinkVersion::V1,
        h,
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
    )
    .unwrap();
    let mut broken = v1.clone();
    let n = broken.len();
    broken[n - 1] ^= 1;
    harness::repair_crcs(&mut broken);
    assert_eq!(broken, v1);
}

/// vehicle_gcs, seed `takeoff-land` (minimised): arm on the ground, NAV_LAND,
/// fly. After a second on the ground the vehicle disarms, and the setpoint
/// answering that very state still carried the landing thrust (18 %) under
/// a disarmed HIL_ACTUATOR_CONTROLS: one more step of thrust after "Disarmed".
/// (A resent state after a disarm got the last thrust again the same way.)
/// Fixed in vehicle/control.rs: a setpoint is zero whenever it says disarmed.
#[test]
fn vehicle_gcs_disarm_on_landing_sent_the_landing_thrust() {
    const INPUT: &[u8] = &[
        0x00, 0x08, 0x00, 0x01, 0x00, 0x00, 0x01, 0x00, 0x00, 0x80, 0x3f, 0x00, 0xff, 0xff, 0x5b, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x08, 0xaf, 0x40, 0x01, 0x03, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x0c, 0x5b, 0x00, 0x00,
        0x00, 0x00, 0x00, 0x00, 0x08, 0xaf,
    ];
    harness::vehicle_gcs(INPUT);
}

/// The same, written out: the state on which the landed vehicle disarms, and
/// a resend of it, get zero thrust.
#[test]
fn a_setpoint_that_says_disarmed_commands_nothing() {
    use planar_offboard::vehicle::{Dest, Vehicle};
    let mut v = Vehicle::new(Default::default(), Default::default(), Default::default());
    let mut emu = planar_sim::emulator::Emulator::new(Default::default());
    let mut now = 0.0;
    let setpoint = |out: &[planar_offboard::vehicle::Out]| {
        out.iter()
            .find_map(|o| match &o.msg {
                MavMessage::HIL_ACTUATOR_CONTROLS(c) if o.dest == Dest::Plant => Some(c.clone()),
                _ => None,
            })
            .expect("a state gets a setpoint")
    };
    let state = emu.state_message();
    v.on_plant(&state, now);
    let command = |v: &mut Vehicle, c: MavCmd, p1: f32, now: f64| {
        let msg = planar_offboard::gcs::command_long(c, [p1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0);
        v.on_gcs(0, &harness::GCS_HEADER, &msg, now);
    };
    command(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, now);
    command(&mut v, MavCmd::MAV_CMD_NAV_LAND, 0.0, now);
    assert!(v.armed());
    for _ in 0..500 {
        emu.step();
        now += 0.01;
        let state = emu.state_message();
        let sp = setpoint(&v.on_plant(&state, now));
        if !v.armed() {
            assert_eq!(sp.controls, [0.0; 16], "the setpoint of the disarming state");
            let again = setpoint(&v.on_plant(&state, now));
            assert_eq!(again.controls, [0.0; 16], "its resend");
            return;
        }
        emu.apply(&MavMessage::HIL_ACTUATOR_CONTROLS(sp));
    }
    panic!("never disarmed on the ground");
}

/// config_toml, seed `paper.toml` (the paper's config, `Config::paper`):
/// `inf` turns a shaping setting off in TOML, but the `--params FILE` the
/// daemon saves (`params::to_text`: `CLF_APPR_ACC = inf`) was refused when
/// read back (`must be finite`), so after any PARAM_SET the daemon would
/// not start again with that file. Fixed in vehicle/params.rs: the file
/// takes what the TOML takes; PARAM_SET still only finite values.
#[test]
fn config_toml_inf_setting_saved_params_did_not_load_back() {
    harness::config_toml(b"[controller]\napproach_accel = inf\n");
}

/// mission_protocol: a `load` of items with a NaN parameter (NAV_LAND's
/// param1, "unchanged") stored them as given, and the harness's own
/// `assert_eq!` on the plan failed on NaN ≠ NaN. Not a bug of the vehicle:
/// the harness compares items field by field now (NaN equal to itself);
/// kept so the input stays handled.
#[test]
fn mission_protocol_plan_with_a_nan_parameter() {
    const INPUT: &[u8] = &[
        0xd7, 0xd7, 0xd7, 0xd7, 0x01, 0x00, 0x2a, 0x16, 0xce, 0xb2, 0x9b, 0xd8, 0xd7, 0xd7, 0xd7, 0xd7, 0xd7, 0x04,
        0xc1, 0xb2, 0xce, 0x16, 0xd7, 0xd7, 0xd7, 0xd7, 0xd7, 0xd7, 0xd7, 0xd7, 0xd7, 0xd7, 0xd7, 0xd7, 0x00, 0x00,
        0x04, 0x02, 0x00, 0x01, 0x01, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x00, 0x00,
    ];
    harness::mission_protocol(INPUT);
}

/// wire_datagram (after the unknown-command stand-in came to
/// `wire::Frame::from_raw`): a MAVLink 1 COMMAND_INT with an empty payload
/// (command id 0, not in the dialect) decodes to the stand-in
/// MAV_CMD_USER_5, which the harness's reference read (a plain
/// `MavMessage::parse`) skipped, so decode_all was "not a prefix" of it. Not
/// a bug of the decoder: the harness reads with `Frame::from_raw` now; kept
/// so the input stays handled (bit 0 of the first byte: checksums repaired).
#[test]
fn wire_datagram_unknown_command_id_in_a_mavlink1_frame() {
    const INPUT: &[u8] =
        &[0x09, 0xfe, 0x00, 0x00, 0x00, 0xff, 0xfe, 0x00, 0x00, 0xff, 0xfe, 0x00, 0xbe, 0x4a, 0x5f, 0x4b, 0x31, 0x00];
    harness::wire_datagram(INPUT);
    let mut frame = INPUT[1..].to_vec();
    harness::repair_crcs(&mut frame);
    let got = planar_sim::wire::decode_frames(&frame);
    assert!(
        got.iter().any(|f| f.unknown_command == Some(0)
            && matches!(&f.msg, MavMessage::COMMAND_INT(c) if c.command == planar_sim::wire::UNKNOWN_COMMAND_STAND_IN)),
        "{got:?}"
    );
}

/// wire_datagram, when the datagram decoder stopped using the crate's
/// reader (session 12): a frame with a good checksum whose payload does
/// not parse (here a HEARTBEAT whose MAV_TYPE is 255) is a frame all the
/// same. The crate's reader skips all of it; the decoder looked for frames
/// inside it and found the whole HEARTBEAT carried in its payload.
#[test]
fn a_frame_that_does_not_parse_is_skipped_whole() {
    use mavlink::{MavHeader, Message};
    let header = MavHeader { system_id: 1, component_id: 1, sequence: 0 };
    let inner = planar_sim::wire::encode(header, &MavMessage::HEARTBEAT(Default::default()));
    let mut payload = vec![0, 0, 0, 0, 0xff, 0, 0, 0, 3];
    payload.extend_from_slice(&inner);
    let mut outer = vec![0xfd, payload.len() as u8, 0, 0, 7, 1, 1, 0, 0, 0];
    outer.extend_from_slice(&payload);
    let crc = planar_sim::wire::checksum(&outer[1..], MavMessage::extra_crc(0));
    outer.extend_from_slice(&crc.to_le_bytes());
    assert!(planar_sim::wire::decode_frames_with_reader(&outer).is_empty(), "the crate's reader skips it");
    assert!(planar_sim::wire::decode_frames(&outer).is_empty(), "the decoder found a frame inside a frame");
    let mut dec = planar_sim::wire::StreamDecoder::default();
    let mut got = Vec::new();
    dec.push(&outer, &mut got);
    assert!(got.is_empty(), "the stream decoder found a frame inside a frame");
    // the harness (bit 0 of the first byte clear: the checksums as they are)
    let mut input = vec![0u8];
    input.extend_from_slice(&outer);
    harness::wire_datagram(&input);
}

/// The TCP stream reader on a stream of real frames with garbage between
/// them (not a crash: the target's seed input, kept so the harness runs in CI).
#[test]
fn tcp_stream_harness_runs_on_frames_and_garbage() {
    let h = MavHeader { system_id: 1, component_id: 1, sequence: 2 };
    let mut data = vec![1u8, 77];
    for k in 0..20u8 {
        data.extend(planar_sim::wire::encode(
            h,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA { custom_mode: k as u32, ..Default::default() }),
        ));
        data.extend([0xFD, k, 0x01, 0xFE]);
    }
    data.extend([0u8; 300]);
    harness::tcp_stream(&data);
}

/// sensor_path (session 12, its first runs), three panics in the sensor
/// path, fixed: the output predictor's `tau.clamp(dt, 10.0)` panicked in
/// release builds too ("min > max") once a step was longer than 10 s (an
/// IMU gap); the horizon's `t + lag` and the baro's and GNSS's
/// `valid + LATE_TOLERANCE_US` overflowed near u64::MAX.
#[test]
fn sensor_path_gap_and_overflows() {
    harness::sensor_path(&[0, 9, 5, 199, 0, 0, 0, 0, 156, 0, 255, 255]);
    harness::sensor_path(&[0, 0, 5, 49, 0, 0, 0, 0, 7, 0, 0, 0, 0, 0, 0, 0, 0, 1]);
    harness::sensor_path(&[
        126, 204, 204, 255, 255, 255, 255, 255, 255, 255, 255, 255, 204, 204, 204, 204, 204, 0, 0, 0, 0, 0, 0, 182, 11,
        0, 0, 0, 0, 0, 0,
    ]);
}

/// vehicle_plant, found by sensor_path's run (session 12): a HIL_SENSOR at
/// time 1 then one at u64::MAX overflowed the vehicle's restart check
/// (`t + RESTART_BACK_USEC`); and a daemon flying from sensors panicked
/// on the first sample after a 20 s jump of the IMU's time (the clamp above).
#[test]
fn vehicle_plant_sensor_times_at_the_extremes() {
    let mut input = vec![0u8, 3, 6, 61];
    input.extend(1u64.to_le_bytes());
    input.extend([0u8; 52]);
    input.extend([0x15, 3, 6, 61]);
    input.extend([0xffu8; 8]);
    input.extend([0u8; 52]);
    input.push(0x15);
    harness::vehicle_plant(&input);

    use planar_offboard::vehicle::{NavSource, Vehicle, VehicleConfig};
    let cfg = VehicleConfig { nav: NavSource::Sensors, ..Default::default() };
    let mut v = Vehicle::new(Default::default(), cfg, planar_offboard::control::SolverKind::Exact);
    let x = planar_sim::State::zeros();
    let origin = planar_sim::px4sim::Origin::default();
    let sensor = |t: u64| MavMessage::HIL_SENSOR(planar_sim::px4sim::hil_sensor(&x, [0.0, 0.0], 9.81, &origin, t));
    let gps = |t: u64| MavMessage::HIL_GPS(planar_sim::px4sim::hil_gps(&x, &origin, t));
    let mut t = 0;
    for k in 0..400u64 {
        t = k * 10_000;
        v.on_plant(&sensor(t), t as f64 * 1e-6);
        if k % 20 == 0 {
            v.on_plant(&gps(t), t as f64 * 1e-6);
        }
    }
    for k in 0..100u64 {
        let t2 = t + 20_000_000 + k * 10_000;
        let out = v.on_plant(&sensor(t2), t2 as f64 * 1e-6);
        assert!(!out.is_empty(), "every sensor step is answered");
    }
}

/// sensor_path (session 12): HIL_SENSORs years apart. The filter bridged
/// the gap with the last sample held and its estimate ran to infinity
/// (1e112 m); a gap over MAX_BRIDGE_US (1 s) now starts the filter again
/// from its last estimate.
#[test]
fn sensor_path_imu_gap_of_years() {
    const INPUT: &[u8] = &[
        1, 3, 7, 187, 1, 5, 254, 1, 5, 30, 30, 5, 0, 1, 30, 5, 254, 1, 69, 30, 5, 254, 1, 5, 61, 151, 30, 0, 0, 0, 255,
        255, 255, 255, 0, 0, 0, 0, 13, 0, 0, 0, 71, 46, 5, 0, 1, 30, 5, 254, 1, 69, 30, 5, 254, 1, 5, 61, 151, 30, 5,
        254, 1, 251, 30, 5, 254, 65, 5, 30, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 59, 0, 0, 3, 4,
        192, 198, 45, 42, 0, 0, 71, 30, 5, 0, 1, 30, 5, 254, 1, 69, 30, 5, 254, 1, 5, 61, 151, 30, 5, 254, 1, 251, 30,
        5, 254, 65, 5, 30, 5, 151, 30, 5, 254, 1, 5, 30, 5, 254, 65, 5, 30, 199, 199, 199, 199, 199, 199, 199, 199,
        199, 199, 199, 199, 199, 199, 199, 199, 199, 199, 199, 199, 199, 199, 5, 254, 1, 5, 30,
    ];
    harness::sensor_path(INPUT);
}
