//! Nothing from the network can panic the vehicle or leave it without an
//! answer: random bytes into the codec, random commands and targets into the
//! state machine (property tests).

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use planar_offboard::config::Config;
use planar_offboard::control::SolverKind;
use planar_offboard::vehicle::{Dest, Vehicle, VehicleConfig};
use planar_sim::wire::decode_all;
use planar_sim::{ned, State};
use proptest::prelude::*;

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![any::<f32>(), Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY), -1e6f32..1e6f32]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn codec_survives_garbage(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = decode_all(&bytes);
        // the serial path: the mavlink crate's stream reader, to the end
        let mut r = mavlink::MavlinkReader::new(&bytes[..]);
        for _ in 0..bytes.len() + 1 {
            if let Err(mavlink::error::MessageReadError::Io(_)) = r.read_any_message::<MavMessage>() {
                break;
            }
        }
    }

    #[test]
    fn every_command_gets_one_ack_and_the_state_stays_sane(
        cmd in 0u16..1200,
        p in proptest::array::uniform7(any_f32()),
        targets in proptest::collection::vec((proptest::array::uniform9(any_f32()), any::<u16>(), 0u8..25), 0..6),
    ) {
        let mut v = Vehicle::new(Config::default(), VehicleConfig::default(), SolverKind::Exact);
        v.on_plant(&MavMessage::ODOMETRY(ned::odometry(&State::new(0.0, 1.0, 0.0, 0.0, 0.0, 0.0), 10_000)), 0.0);
        let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
        for (k, (t, mask, frame)) in targets.iter().enumerate() {
            let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                x: t[0], y: t[1], z: t[2], vx: t[3], vy: t[4], vz: t[5], afx: t[6], afy: t[7], afz: t[8],
                type_mask: PositionTargetTypemask::from_bits_truncate(*mask),
                coordinate_frame: num_traits_frame(*frame),
                target_system: 1, target_component: 1, ..Default::default()
            });
            v.on_gcs(0, &h, &msg, 0.01 * k as f64);
        }
        let Some(command) = mavcmd(cmd) else { return Ok(()) };
        let msg = planar_offboard::gcs::command_long(command, p, 0);
        let out = v.on_gcs(0, &h, &msg, 0.1);
        let acks = out.iter().filter(|o| matches!(&o.msg, MavMessage::COMMAND_ACK(a) if a.command == command)).count();
        prop_assert_eq!(acks, 1);
        // The next control step is finite and within the actuator limits.
        let out = v.on_plant(&MavMessage::ODOMETRY(ned::odometry(&State::new(0.0, 1.0, 0.0, 0.0, 0.0, 0.0), 20_000)), 0.11);
        let sp = out.iter().find_map(|o| match (&o.dest, &o.msg) {
            (Dest::Plant, MavMessage::HIL_ACTUATOR_CONTROLS(c)) => Some(c.controls),
            _ => None,
        });
        let sp = sp.expect("a setpoint for the state");
        prop_assert!(sp.iter().all(|c| c.is_finite() && c.abs() <= 1.0));
        for _ in 0..3 { v.tick(0.2); }
    }
}

/// Any command id the dialect knows (the crate refuses unknown ids when it decodes).
fn mavcmd(id: u16) -> Option<MavCmd> {
    <MavCmd as num_traits::FromPrimitive>::from_u16(id)
}

fn num_traits_frame(v: u8) -> MavFrame {
    <MavFrame as num_traits::FromPrimitive>::from_u8(v).unwrap_or(MavFrame::MAV_FRAME_LOCAL_NED)
}
