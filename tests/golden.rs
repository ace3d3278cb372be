//! The daemon's HEARTBEAT, COMMAND_ACK and PX4 mode encoding against golden
//! frames produced by pymavlink 2.4.50 (MAVLINK20=1, srcSystem=1,
//! srcComponent=1), e.g.
//! `mav.heartbeat_encode(MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, 1|128, 6<<16, MAV_STATE_ACTIVE, 3).pack(mav)`.

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use planar_offboard::config::Config;
use planar_offboard::control::SolverKind;
use planar_offboard::vehicle::{Mode, Vehicle, VehicleConfig};
use planar_sim::wire::encode;
use planar_sim::{ned, State};

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn h(seq: u8) -> MavHeader {
    MavHeader { system_id: 1, component_id: 1, sequence: seq }
}

fn armed_vehicle() -> (Vehicle, Vec<MavMessage>) {
    let mut v = Vehicle::new(Config::default(), VehicleConfig::default(), SolverKind::Exact);
    v.on_plant(&MavMessage::ODOMETRY(ned::odometry(&State::zeros(), 10_000)), 0.0);
    let arm = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let out = v.on_gcs(0, &MavHeader { system_id: 255, component_id: 190, sequence: 0 }, &arm, 0.0);
    (v, out.into_iter().map(|o| o.msg).collect())
}

#[test]
fn heartbeat_loiter_disarmed_matches_pymavlink() {
    let v = Vehicle::new(Config::default(), VehicleConfig::default(), SolverKind::Exact);
    assert_eq!(v.mode(), Mode::Hold);
    assert_eq!(hex(&encode(h(7), &v.heartbeat())), "fd09000007010100000000000403020c010303fb21");
}

#[test]
fn command_ack_matches_pymavlink() {
    let (_, out) = armed_vehicle();
    let ack = out.iter().find(|m| matches!(m, MavMessage::COMMAND_ACK(_))).expect("ack");
    assert_eq!(hex(&encode(h(6), ack)), "fd0a00000601014d00009001000000000000ffbe4833");
}

#[test]
fn heartbeat_offboard_armed_matches_pymavlink() {
    let (mut v, _) = armed_vehicle();
    for k in 0..10 {
        let t = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            type_mask: PositionTargetTypemask::from_bits_truncate(2552),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        });
        v.on_gcs(0, &MavHeader { system_id: 255, component_id: 190, sequence: k }, &t, 0.05 * k as f64);
    }
    let set = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        param2: 6.0,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    v.on_gcs(0, &MavHeader { system_id: 255, component_id: 190, sequence: 0 }, &set, 0.45);
    assert_eq!(v.mode(), Mode::Offboard);
    assert_eq!(hex(&encode(h(5), &v.heartbeat())), "fd09000005010100000000000600020c810403a037");
}
