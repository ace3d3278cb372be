//! The geofence through the vehicle: the fence protocol (mission_type 1)
//! with PX4's refusals, and flights that meet the fence: targets outside are
//! stopped inside it, GF_ACTION is taken once, FENCE_STATUS says so.

use super::*;

const FENCE: MavMissionType = MavMissionType::MAV_MISSION_TYPE_FENCE;

/// A fence item at (north, east) m from the planar origin.
fn at(v: &Vehicle, cmd: MavCmd, p1: f32, n: f64, e: f64) -> mission::Item {
    super::fence::item_at(&v.geo(), cmd, p1, n, e)
}

/// An inclusion rectangle north n0..n1, east ±5 m.
fn rectangle(v: &Vehicle, n0: f64, n1: f64) -> Vec<mission::Item> {
    let c = MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
    [(n0, -5.0), (n1, -5.0), (n1, 5.0), (n0, 5.0)].iter().map(|&(n, e)| at(v, c, 4.0, n, e)).collect()
}

/// Upload `items` as a fence; the MISSION_ACK codes (FENCE type each) and what else was said.
fn upload_fence(v: &mut Vehicle, items: &[mission::Item], now: f64) -> (Vec<MavMissionResult>, Vec<Out>) {
    let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: items.len() as u16,
        target_system: 1,
        target_component: 1,
        mission_type: FENCE,
        opaque_id: 0,
    });
    let mut all = Vec::new();
    let mut out = v.on_gcs(GCS, &hdr(), &count, now);
    loop {
        all.extend(out.iter().cloned());
        let next = out.iter().find_map(|o| match &o.msg {
            MavMessage::MISSION_REQUEST_INT(r) => {
                assert_eq!(r.mission_type, FENCE);
                Some(r.seq)
            }
            _ => None,
        });
        let Some(seq) = next else { break };
        let mut m = items[seq as usize].as_int((1, 1));
        m.seq = seq;
        m.mission_type = FENCE;
        out = v.on_gcs(GCS, &hdr(), &MavMessage::MISSION_ITEM_INT(m), now);
    }
    let acks = all
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::MISSION_ACK(a) => {
                assert_eq!(a.mission_type, FENCE);
                Some(a.mavtype)
            }
            _ => None,
        })
        .collect();
    (acks, all)
}

fn download_fence(v: &mut Vehicle, now: f64) -> Vec<MISSION_ITEM_INT_DATA> {
    let list = MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: FENCE,
    });
    let out = v.on_gcs(GCS, &hdr(), &list, now);
    let n = out
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::MISSION_COUNT(c) if c.mission_type == FENCE => Some(c.count),
            _ => None,
        })
        .expect("a MISSION_COUNT of type FENCE");
    (0..n)
        .map(|seq| {
            let req = MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: 1,
                target_component: 1,
                mission_type: FENCE,
            });
            v.on_gcs(GCS, &hdr(), &req, now)
                .into_iter()
                .find_map(|o| match o.msg {
                    MavMessage::MISSION_ITEM_INT(i) => Some(i),
                    _ => None,
                })
                .expect("the item")
        })
        .collect()
}

#[test]
fn fence_upload_download_clear_and_px4s_refusals() {
    let mut v = vehicle();
    let mut emu = planar_sim::emulator::Emulator::new(Default::default());
    let mut now = 0.0;
    fly_step(&mut v, &mut emu, &mut now);
    let good = rectangle(&v, -20.0, 10.0);
    let (acks, out) = upload_fence(&mut v, &good, now);
    assert_eq!(acks, vec![MavMissionResult::MAV_MISSION_ACCEPTED]);
    assert!(said(&out, "Geofence: 1 regions"));
    let down = download_fence(&mut v, now);
    assert_eq!(down.len(), 4);
    assert!(down.iter().all(|i| i.mission_type == FENCE && i.param1 == 4.0));
    assert_eq!((down[1].x, down[1].y), (good[1].x, good[1].y));
    let in_force = v.fence().clone();
    assert_eq!(in_force.allowed.len(), 1);

    // each refusal leaves the fence in force as it was
    let refused = |v: &mut Vehicle, items: &[mission::Item], code: MavMissionResult| {
        let (acks, _) = upload_fence(v, items, now);
        assert_eq!(acks, vec![code], "{items:?}");
        assert_eq!(v.fence(), &in_force);
    };
    let mut bad = good.clone();
    bad[0].params[0] = f32::NAN;
    refused(&mut v, &bad, MavMissionResult::MAV_MISSION_INVALID_PARAM1);
    let mut bad = good.clone();
    bad[2].params[0] = 2.0;
    refused(&mut v, &bad, MavMissionResult::MAV_MISSION_INVALID_PARAM1);
    let mut bad = good.clone();
    bad[3].params[0] = 5.0; // counts that differ within one polygon
    refused(&mut v, &bad, MavMissionResult::MAV_MISSION_INVALID_PARAM1);
    let mut bad = good.clone();
    bad[1].command = MavCmd::MAV_CMD_NAV_WAYPOINT;
    refused(&mut v, &bad, MavMissionResult::MAV_MISSION_UNSUPPORTED);
    // a fence that does not contain home (the vehicle at the origin, disarmed)
    let apart = rectangle(&v, 5.0, 30.0);
    refused(&mut v, &apart, MavMissionResult::MAV_MISSION_DENIED);

    // airborne: a fence the vehicle is outside of is refused, one around it taken
    cmd(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM, now);
    cmd(&mut v, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 488.0 + 3.0], now);
    for _ in 0..400 {
        fly_step(&mut v, &mut emu, &mut now);
    }
    let g = v.geo();
    let (lat, lon) = g.lat_lon(8.0, 0.0);
    let goto = crate::gcs::reposition(lat, lon, g.alt as f32 + 3.0);
    v.on_gcs(GCS, &hdr(), &goto, now);
    for _ in 0..800 {
        fly_step(&mut v, &mut emu, &mut now);
    }
    assert!((emu.x[0] - 8.0).abs() < 0.1, "{:?}", emu.x);
    // contains home (x = 0) but not the vehicle at 8 m
    let fence = rectangle(&v, -20.0, 5.0);
    let (acks, out) = upload_fence(&mut v, &fence, now);
    assert_eq!(acks, vec![MavMissionResult::MAV_MISSION_DENIED]);
    assert!(said(&out, "not around home and vehicle"));
    assert_eq!(v.fence(), &in_force);

    // cleared by CLEAR_ALL of type FENCE; the mission plan is not touched
    upload_plan(&mut v, &[item(0, MavCmd::MAV_CMD_NAV_WAYPOINT, MavFrame::MAV_FRAME_LOCAL_NED, 0, 0, -5.0, 0.0, 0.0)]);
    let clear = |kind| {
        MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: kind,
        })
    };
    let out = v.on_gcs(GCS, &hdr(), &clear(FENCE), now);
    assert!(out.iter().any(|o| matches!(&o.msg,
        MavMessage::MISSION_ACK(a) if a.mission_type == FENCE && a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED)));
    assert!(v.fence().is_empty() && v.mission.plan().len() == 1);
    // ALL clears everything, with one ACK of type ALL
    let fence = rectangle(&v, -20.0, 10.0);
    upload_fence(&mut v, &fence, now);
    assert!(!v.fence().is_empty());
    let out = v.on_gcs(GCS, &hdr(), &clear(MavMissionType::MAV_MISSION_TYPE_ALL), now);
    let acks: Vec<_> = out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::MISSION_ACK(a) => Some((a.mission_type, a.mavtype)),
            _ => None,
        })
        .collect();
    assert_eq!(acks, vec![(MavMissionType::MAV_MISSION_TYPE_ALL, MavMissionResult::MAV_MISSION_ACCEPTED)]);
    assert!(v.fence().is_empty() && v.mission.plan().is_empty());
    // rally points are stored and downloaded too
    let rally = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 0,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_RALLY,
        opaque_id: 0,
    });
    let out = v.on_gcs(GCS, &hdr(), &rally, now);
    assert!(out.iter().any(|o| matches!(&o.msg, MavMessage::MISSION_ACK(a)
        if a.mission_type == MavMissionType::MAV_MISSION_TYPE_RALLY && a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED)));
}

fn fence_status(out: &[Out]) -> Option<FENCE_STATUS_DATA> {
    out.iter().rev().find_map(|o| match &o.msg {
        MavMessage::FENCE_STATUS(f) => Some(f.clone()),
        _ => None,
    })
}

/// A reposition beyond the fence: flown to the fence and stopped inside it,
/// GF_ACTION (hold, the default) taken once, FENCE_STATUS on change.
#[test]
fn a_target_outside_the_fence_is_stopped_inside_it() {
    let (mut v, mut emu, mut now) = taken_off_to_3m();
    let fence = rectangle(&v, -20.0, 10.0);
    let (acks, _) = upload_fence(&mut v, &fence, now);
    assert_eq!(acks, vec![MavMissionResult::MAV_MISSION_ACCEPTED]);
    let g = v.geo();
    let (lat, lon) = g.lat_lon(40.0, 0.0);
    let goto = crate::gcs::reposition(lat, lon, g.alt as f32 + 3.0);
    v.on_gcs(GCS, &hdr(), &goto, now);
    let mut statuses = Vec::new();
    let mut said_hold = 0;
    let mut x_max = f64::NEG_INFINITY;
    for _ in 0..2000 {
        let out = fly_step(&mut v, &mut emu, &mut now);
        if out.iter().any(|o| o.dest == Dest::AllGcs && matches!(o.msg, MavMessage::FENCE_STATUS(_))) {
            statuses.push(fence_status(&out).unwrap());
        }
        said_hold += out
            .iter()
            .filter(|o| {
                matches!(&o.msg, MavMessage::STATUSTEXT(s)
            if s.text.to_str().unwrap_or("").contains("Geofence: target outside: holding"))
            })
            .count();
        x_max = x_max.max(emu.x[0]);
    }
    let fence_x = 10.0;
    let margin = v.config.controller.barrier_margin;
    assert!(x_max < fence_x - margin * 0.5, "flew to {x_max}");
    assert!(emu.x[0] > fence_x - 3.0 * margin, "stopped short: {:?}", emu.x);
    assert_eq!(said_hold, 1, "GF_ACTION once");
    assert_eq!(v.mode(), Mode::Hold);
    let f = statuses.iter().find(|s| s.breach_status == 1).expect("a FENCE_STATUS with the breach");
    assert_eq!(f.breach_count, 1);
    assert_eq!(f.breach_type, FenceBreach::FENCE_BREACH_BOUNDARY);
    assert_eq!(f.breach_mitigation, FenceMitigate::FENCE_MITIGATE_VEL_LIMIT);
}

/// Offboard velocity streamed out through the fence at 4 m/s: the
/// reference stops at the fence, the barrier holds the vehicle inside, and
/// with GF_ACTION 1 (warning) the vehicle stays in OFFBOARD.
#[test]
fn an_offboard_stream_outward_never_leaves_the_fence() {
    let (mut v, mut emu, mut now) = taken_off_to_3m();
    let i = params::index_of("GF_ACTION").unwrap();
    v.set_param(i, 1.0).unwrap();
    let fence = rectangle(&v, -20.0, 10.0);
    upload_fence(&mut v, &fence, now);
    let vel = |v: &mut Vehicle, vx: f32, now: f64| {
        let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            vx,
            type_mask: PositionTargetTypemask::from_bits_truncate(0b0000_1100_0111),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        });
        v.on_gcs(GCS, &hdr(), &msg, now);
    };
    for _ in 0..20 {
        vel(&mut v, 4.0, now);
        fly_step(&mut v, &mut emu, &mut now);
    }
    assert_eq!(cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD, now).0, MavResult::MAV_RESULT_ACCEPTED);
    let mut x_max = f64::NEG_INFINITY;
    for k in 0..1500 {
        if k % 5 == 0 {
            vel(&mut v, 4.0, now);
        }
        fly_step(&mut v, &mut emu, &mut now);
        x_max = x_max.max(emu.x[0]);
    }
    assert!(x_max < 10.0 - 0.5 * v.config.controller.barrier_margin, "flew to {x_max}");
    assert!(emu.x[0] > 9.0, "{:?}", emu.x);
    assert_eq!(v.mode(), Mode::Offboard);
}

/// GF_MAX_VER_DIST and the floor: a climb target above the ceiling stops
/// under it; a target below the floor stops above it; LAND still lands.
#[test]
fn the_ceiling_and_the_floor_hold_and_landing_is_not_stopped() {
    let (mut v, mut emu, mut now) = taken_off_to_3m();
    let i = params::index_of("GF_ACTION").unwrap();
    v.set_param(i, 1.0).unwrap(); // warning: stay in OFFBOARD
    let i = params::index_of("GF_MAX_VER_DIST").unwrap();
    v.set_param(i, 6.0).unwrap();
    for _ in 0..20 {
        target(&mut v, 0.0, -20.0, now);
        fly_step(&mut v, &mut emu, &mut now);
    }
    cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD, now);
    let mut y_max = f64::NEG_INFINITY;
    for k in 0..1500 {
        if k % 5 == 0 {
            target(&mut v, 0.0, -20.0, now);
        }
        fly_step(&mut v, &mut emu, &mut now);
        y_max = y_max.max(emu.x[1]);
    }
    assert!(y_max < 6.0 && emu.x[1] > 5.0, "ceiling: max {y_max}, now {:?}", emu.x);
    let mut y_min = f64::INFINITY;
    for k in 0..1500 {
        if k % 5 == 0 {
            target(&mut v, 0.0, 0.0, now);
        }
        fly_step(&mut v, &mut emu, &mut now);
        y_min = y_min.min(emu.x[1]);
    }
    let floor = v.config.vehicle.fence_floor;
    assert!(y_min > floor && emu.x[1] < floor + 1.0, "floor: min {y_min}, now {:?}", emu.x);
    assert_eq!(v.mode(), Mode::Offboard);
    cmd(&mut v, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7], now);
    for _ in 0..1500 {
        fly_step(&mut v, &mut emu, &mut now);
    }
    assert!(!v.armed() && emu.x[1] < 0.05, "landed and disarmed: {:?}", emu.x);
}

/// GF_ACTION 3 (return) and 5 (land): a target outside the fence sends the
/// vehicle home and down, or down where it is; either way inside the fence.
#[test]
fn gf_action_return_and_land() {
    for (action, mode) in [(3.0, Mode::Rtl), (5.0, Mode::Land)] {
        let (mut v, mut emu, mut now) = taken_off_to_3m();
        let i = params::index_of("GF_ACTION").unwrap();
        v.set_param(i, action).unwrap();
        let i = params::index_of("GF_MAX_VER_DIST").unwrap();
        v.set_param(i, 20.0).unwrap(); // under RTL_RETURN_ALT (60 m): the climb stops at the ceiling
        let fence = rectangle(&v, -20.0, 10.0);
        upload_fence(&mut v, &fence, now);
        for _ in 0..20 {
            target(&mut v, 30.0, -3.0, now);
            fly_step(&mut v, &mut emu, &mut now);
        }
        cmd(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, OFFBOARD, now);
        let mut saw = false;
        let (mut x_max, mut y_max) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for k in 0..6000 {
            if k % 5 == 0 {
                target(&mut v, 30.0, -3.0, now);
            }
            fly_step(&mut v, &mut emu, &mut now);
            saw |= v.mode() == mode;
            x_max = x_max.max(emu.x[0]);
            y_max = y_max.max(emu.x[1]);
            if !v.armed() {
                break;
            }
        }
        assert!(saw, "GF_ACTION {action}: never in {mode:?}");
        assert!(!v.armed() && emu.x[1] < 0.05, "GF_ACTION {action}: landed and disarmed: {:?}", emu.x);
        assert!(x_max < 10.0 && y_max < 20.0, "GF_ACTION {action}: left the fence: x {x_max}, y {y_max}");
        if mode == Mode::Rtl {
            assert!(emu.x[0].abs() < 0.5, "returned home: {:?}", emu.x);
        }
    }
}
