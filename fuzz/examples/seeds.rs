//! Writes the seed inputs of every target into `fuzz/corpus/<target>/seed-*`
//! (real frames, the example missions, the default and the paper config,
//! and scripted flights in the vehicle targets' input format).
//!
//! cargo +nightly run --manifest-path fuzz/Cargo.toml --example seeds

#![allow(deprecated)]

use mavlink::dialects::common::*;
use mavlink::{MavHeader, MavlinkVersion};
use planar_fuzz::harness::{
    op, Seed, COMMANDS, FRAMES, GCS_HEADER, GCS_IDS, ITEM_COMMANDS, MISSION_IDS, MODES, PLANT_IDS,
};
use planar_offboard::config::Config;
use planar_offboard::gcs::command_long;
use planar_offboard::vehicle::{params, Mode};
use planar_sim::wire::encode;
use std::path::{Path, PathBuf};

fn write(root: &Path, target: &str, name: &str, data: &[u8]) {
    let dir = root.join(target);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(format!("seed-{name}")), data).unwrap();
}

/// Real frames: what a ground station and a plant send, and what the vehicle sends back.
fn frames() -> Vec<(&'static str, Vec<u8>)> {
    let h = GCS_HEADER;
    let v = MavHeader { system_id: 1, component_id: 1, sequence: 9 };
    let x = planar_sim::State::new(1.0, 3.0, 0.1, 0.5, -0.2, 0.05);
    let mut out = vec![
        (
            "heartbeat",
            encode(
                h,
                &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    mavtype: MavType::MAV_TYPE_GCS,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                    ..Default::default()
                }),
            ),
        ),
        ("arm", encode(h, &command_long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0))),
        ("odometry", encode(v, &MavMessage::ODOMETRY(planar_sim::ned::odometry(&x, 1_230_000)))),
        (
            "target",
            encode(
                h,
                &MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                    x: 2.0,
                    z: -3.0,
                    type_mask: PositionTargetTypemask::from_bits_truncate(2552),
                    target_system: 1,
                    target_component: 1,
                    coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                    ..Default::default()
                }),
            ),
        ),
        (
            "mission_item_int",
            encode(
                h,
                &MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                    x: 100_000,
                    z: -5.0,
                    command: MavCmd::MAV_CMD_NAV_WAYPOINT,
                    target_system: 1,
                    target_component: 1,
                    frame: MavFrame::MAV_FRAME_LOCAL_NED,
                    autocontinue: 1,
                    ..Default::default()
                }),
            ),
        ),
        (
            "statustext",
            encode(
                v,
                &MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                    severity: MavSeverity::MAV_SEVERITY_INFO,
                    text: "Mission: 7 items".into(),
                    id: 0,
                    chunk_seq: 0,
                }),
            ),
        ),
        (
            "param_set",
            encode(
                h,
                &MavMessage::PARAM_SET(PARAM_SET_DATA {
                    param_value: 9.0,
                    target_system: 1,
                    target_component: 1,
                    param_id: "CLF_K1".into(),
                    param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
                }),
            ),
        ),
        (
            "hil_actuator_controls",
            encode(
                v,
                &MavMessage::HIL_ACTUATOR_CONTROLS(planar_sim::ned::actuator_controls(
                    planar_sim::Input::new(8.0, 0.01),
                    &planar_sim::PlanarParams::default(),
                    1_230_000,
                    true,
                    true,
                )),
            ),
        ),
        (
            "sysid32",
            encode(
                MavHeader { system_id: 70_000, component_id: 1, sequence: 3 },
                &command_long(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7], 0),
            ),
        ),
    ];
    let mut v1 = Vec::new();
    mavlink::write_versioned_msg(&mut v1, MavlinkVersion::V1, h, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()))
        .unwrap();
    out.push(("mavlink1", v1));
    out
}

/// The vehicle targets' operations, written in their input format.
struct Ops(Seed);

impl Ops {
    fn new() -> Self {
        let mut s = Seed::default();
        s.u8(0); // the exact solver
        Ops(s)
    }
    fn op(&mut self, o: u8) -> &mut Seed {
        self.0.u8(o)
    }
    fn command(&mut self, c: MavCmd, p: [f32; 7]) -> &mut Self {
        let i = COMMANDS.iter().position(|&x| x == c).unwrap() as u8;
        self.op(op::COMMAND).u8(i).u8(0);
        for v in p {
            self.0.f32(v);
        }
        self
    }
    fn mode(&mut self, m: Mode) -> &mut Self {
        self.op(op::SET_MODE).pick(&MODES, &m);
        self
    }
    fn target(&mut self, x: f32, z: f32) -> &mut Self {
        self.op(op::TARGET).u8(0).u8(0);
        for v in [x, 0.0, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] {
            self.0.f32(v);
        }
        self
    }
    /// A local plan: (command, x m, altitude m).
    fn upload(&mut self, items: &[(MavCmd, i16, f32)]) -> &mut Self {
        self.op(op::UPLOAD).u8(items.len() as u8 - 1).u8(0);
        for &(c, x, alt) in items {
            self.0.pick(&ITEM_COMMANDS, &c).pick(&FRAMES, &MavFrame::MAV_FRAME_LOCAL_NED);
            for p in [0.0, 0.05, 0.0, 0.0] {
                self.0.f32(p);
            }
            // xy tag 0 (local): x in cm, y 0
            self.0.u8(0).u16((x as i32 * 100) as i16 as u16).u8(0);
            self.0.f32(-alt);
        }
        self
    }
    fn fly(&mut self, steps: usize) -> &mut Self {
        let mut left = steps;
        while left > 0 {
            let n = left.min(256);
            self.op(op::FLY).u8((n - 1) as u8);
            left -= n;
        }
        self
    }
    fn tick(&mut self, ms: u16) -> &mut Self {
        self.op(op::TICK).u16(ms);
        self
    }
    fn heartbeat(&mut self) -> &mut Self {
        self.op(op::HEARTBEAT);
        self
    }
    fn param_set(&mut self, name: &str, v: f32) -> &mut Self {
        let i = params::index_of(name).unwrap() as u8;
        self.op(op::PARAM).u8(0).u8(i).f32(v);
        self
    }
    fn raw(&mut self, msg: &MavMessage) -> &mut Self {
        self.op(op::GCS_RAW).u8(255).u8(190).u8(0).message(&GCS_IDS, msg);
        self
    }
    fn bytes(&self) -> Vec<u8> {
        self.0 .0.clone()
    }
}

const ARM: [f32; 7] = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
/// NAV_TAKEOFF to MIS_TAKEOFF_ALT (param7 is AMSL; NaN: the default height).
const TAKEOFF: [f32; 7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, f32::NAN];

fn vehicle_seeds(root: &Path) {
    use MavCmd::*;
    let t = "vehicle_gcs";
    let mut s = Ops::new();
    s.heartbeat().fly(1).command(MAV_CMD_COMPONENT_ARM_DISARM, ARM);
    s.command(MAV_CMD_NAV_TAKEOFF, TAKEOFF).fly(800);
    s.command(MAV_CMD_NAV_LAND, [0.0; 7]).fly(1200);
    write(root, t, "takeoff-land", &s.bytes());

    let mut s = Ops::new();
    s.heartbeat().fly(1);
    s.upload(&[
        (MAV_CMD_NAV_TAKEOFF, 0, 5.0),
        (MAV_CMD_NAV_WAYPOINT, 10, 5.0),
        (MAV_CMD_NAV_WAYPOINT, 10, 8.0),
        (MAV_CMD_NAV_LAND, 0, 0.0),
    ]);
    s.command(MAV_CMD_COMPONENT_ARM_DISARM, ARM).command(MAV_CMD_MISSION_START, [0.0; 7]).fly(4000);
    write(root, t, "mission", &s.bytes());

    let mut s = Ops::new();
    s.fly(1).command(MAV_CMD_COMPONENT_ARM_DISARM, ARM);
    for k in 0..6 {
        s.target(k as f32 * 0.5, -2.0).fly(10);
    }
    s.mode(Mode::Offboard);
    for k in 0..30 {
        s.target(3.0 + k as f32 * 0.1, -3.0).fly(20);
    }
    s.tick(2000).fly(200).mode(Mode::Rtl).fly(1500);
    write(root, t, "offboard-loss-rtl", &s.bytes());

    let mut s = Ops::new();
    s.heartbeat().param_set("CLF_K1", 9.0).param_set("MPC_THR_FRAC", 0.2);
    s.op(op::PARAM).u8(3).u8(0);
    s.fly(1).command(MAV_CMD_COMPONENT_ARM_DISARM, ARM).command(MAV_CMD_NAV_TAKEOFF, TAKEOFF).fly(300);
    s.heartbeat().tick(6000).fly(500);
    write(root, t, "params-datalink-loss", &s.bytes());

    let mut s = Ops::new();
    s.command(MAV_CMD_DO_SET_HOME, [0.0, 0.0, 0.0, 0.0, 47.4, 8.5, 500.0]);
    s.command(MAV_CMD_SET_MESSAGE_INTERVAL, [32.0, 20_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    s.command(MAV_CMD_REQUEST_MESSAGE, [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    s.command(MAV_CMD_GET_HOME_POSITION, [0.0; 7]);
    s.fly(1).command(MAV_CMD_COMPONENT_ARM_DISARM, ARM).command(MAV_CMD_NAV_TAKEOFF, TAKEOFF).fly(600);
    s.command(MAV_CMD_DO_REPOSITION, [-1.0, 1.0, 0.0, f32::NAN, 47.397_83, 8.545_594, 495.0]).fly(800);
    s.tick(1000);
    write(root, t, "commands-reposition", &s.bytes());

    let mut s = Ops::new();
    for msg in [
        MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
        MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq: 0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
        MavMessage::MISSION_ACK(MISSION_ACK_DATA { target_system: 1, target_component: 1, ..Default::default() }),
        MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
        MavMessage::MISSION_SET_CURRENT(MISSION_SET_CURRENT_DATA { seq: 0, target_system: 1, target_component: 1 }),
        MavMessage::SET_MODE(SET_MODE_DATA {
            custom_mode: Mode::Hold.custom_mode(),
            target_system: 1,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        }),
        MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 1,
            param_id: "MPC_XY_VEL_MAX".into(),
        }),
        command_long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, 0),
        MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            command: MavCmd::MAV_CMD_DO_REPOSITION,
            x: 473_978_300,
            y: 85_455_940,
            z: 495.0,
            param1: -1.0,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_INT,
            ..Default::default()
        }),
    ] {
        s.raw(&msg);
    }
    write(root, t, "raw-messages", &s.bytes());

    let t = "vehicle_plant";
    let mut s = Ops::new();
    // op 4: fly n (n % 64 + 1); op 5: command; op 0..2: a state; op 7: tick
    s.0.u8(4).u8(9);
    s.0.u8(5).u8(0).u8(0);
    for v in ARM {
        s.0.f32(v);
    }
    s.0.u8(5).u8(2).u8(0);
    for v in TAKEOFF {
        s.0.f32(v);
    }
    for _ in 0..10 {
        s.0.u8(4).u8(63);
    }
    // ODOMETRY at the next time, LOCAL_NED/BODY_FRD, 1 m up, level
    s.0.u8(0).u8(0).u8(0).u8(128);
    for v in [0.0, -1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] {
        s.0.f32(v);
    }
    // ATTITUDE then LOCAL_POSITION_NED at +20 ms
    s.0.u8(2).u8(0b0100_0001).u16(200);
    for _ in 0..6 {
        s.0.f32(0.0);
    }
    s.0.u8(1).u8(0b0100_0000).u16(200);
    for v in [0.0, 0.0, -1.0, 0.0, 0.0, 0.0] {
        s.0.f32(v);
    }
    s.0.u8(7).u8(100).u8(4).u8(63);
    write(root, t, "armed-states", &s.bytes());
    let mut clarabel = s.bytes();
    clarabel[0] = 1; // the Clarabel solver
    write(root, t, "armed-states-clarabel", &clarabel);
    let mut s = Ops::new();
    let x = planar_sim::State::new(0.0, 2.0, 0.0, 0.0, 0.0, 0.0);
    for k in 0..20u64 {
        s.0.u8(3).message(&PLANT_IDS, &MavMessage::ODOMETRY(planar_sim::ned::odometry(&x, k * 10_000)));
    }
    write(root, t, "odometry-stream", &s.bytes());
}

fn mission_seeds(root: &Path) {
    let t = "mission_protocol";
    let h = |m: &MavMessage| {
        let mut s = Seed::default();
        s.u8(0).message(&MISSION_IDS, m);
        s.0
    };
    let mut s = Seed::default();
    // op 2: a whole upload of 3 local waypoints from peer 0
    s.u8(2).u8(2).u8(0);
    for x in [0i16, 10, 20] {
        s.u8(0).u8(0);
        for p in [0.0, 0.05, 0.0, 0.0] {
            s.f32(p);
        }
        s.u8(0).u16((x as i32 * 100) as i16 as u16).u8(0).f32(-5.0);
    }
    let mut download = s.0.clone();
    download.extend(h(&MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })));
    for seq in 0..3 {
        download.extend(h(&MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })));
    }
    download.extend(h(&MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })));
    write(root, t, "upload-download", &download);
    let mut partial = h(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 2,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    }));
    // a tick of 300 ms (a retry), then the other peer tries, then a timeout
    partial.extend([3, 0x2c, 0x01]);
    partial.extend(
        h(&MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }))
        .iter()
        .enumerate()
        .map(|(i, &b)| if i == 0 { 0x42 } else { b }),
    );
    partial.extend([3, 0xff, 0xff, 4, 0, 0]);
    write(root, t, "timeouts", &partial);

    let t = "mission_file";
    for f in ["circle.waypoints", "square.waypoints", "takeoff-waypoints-land.plan"] {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples").join(f);
        write(root, t, f, &std::fs::read(p).unwrap());
    }
}

fn config_seeds(root: &Path) {
    let c = Config::default();
    write(root, "config_toml", "default.toml", toml::to_string(&c).unwrap().as_bytes());
    write(root, "config_toml", "paper.toml", toml::to_string(&c.paper()).unwrap().as_bytes());
    write(root, "config_toml", "small.toml", b"[controller]\nk1 = 4.0\n\n[vehicle]\nobl_action = 3\n");
    write(root, "params_text", "default.params", params::to_text(&c).as_bytes());
    write(root, "params_text", "some.params", b"# saved\nCLF_K1 = 9\n\nMPC_THR_FRAC = 0.9\n");
}

fn main() {
    let root: PathBuf = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus");
    for (name, f) in frames() {
        write(&root, "wire_datagram", name, &[&[0u8][..], &f].concat());
        write(&root, "wire_stream", name, &[&[2u8, 7][..], &f].concat());
    }
    let all: Vec<u8> = frames().into_iter().flat_map(|(_, f)| f).collect();
    let mut noisy = vec![0u8, 0xFD, 0x13];
    noisy.extend(&all);
    noisy.extend([0xFE, 0x22, 0x00, 0x55]);
    write(&root, "wire_datagram", "several", &noisy);
    noisy[0] = 3;
    noisy.insert(1, 200);
    write(&root, "wire_stream", "several", &noisy);
    vehicle_seeds(&root);
    mission_seeds(&root);
    config_seeds(&root);
    println!("seeds written under {}", root.display());
}
