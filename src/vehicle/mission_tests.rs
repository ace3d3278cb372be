//! Every path of the mission protocol, including loss, duplication and
//! reordering of each message kind.

use super::*;
use proptest::prelude::*;

const GCS: Peer = (0, (255, 190));
const OTHER: Peer = (1, (255, 191));

fn wp(seq: u16, x_m: f64, alt: f32) -> Item {
    Item {
        seq,
        frame: MavFrame::MAV_FRAME_LOCAL_NED,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        autocontinue: 1,
        params: [0.0; 4],
        x: (x_m * 1e4) as i32,
        y: 0,
        z: -alt,
    }
}

fn count(n: u16) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

fn item_int(it: &Item) -> MavMessage {
    MavMessage::MISSION_ITEM_INT(it.as_int((1, 1)))
}

fn acks(s: &Sends) -> Vec<MavMissionResult> {
    s.iter()
        .filter_map(|(_, m)| match m {
            MavMessage::MISSION_ACK(a) => Some(a.mavtype),
            _ => None,
        })
        .collect()
}

fn requested(s: &Sends) -> Option<(u16, bool)> {
    s.iter().find_map(|(_, m)| match m {
        MavMessage::MISSION_REQUEST_INT(r) => Some((r.seq, false)),
        MavMessage::MISSION_REQUEST(r) => Some((r.seq, true)),
        _ => None,
    })
}

fn upload(mp: &mut MissionProtocol, items: &[Item]) -> Vec<MavMissionResult> {
    let mut out = mp.handle(GCS, &count(items.len() as u16), 0.0);
    while let Some((seq, _)) = requested(&out) {
        out = mp.handle(GCS, &item_int(&items[seq as usize]), 0.0);
    }
    acks(&out)
}

fn square() -> Vec<Item> {
    vec![wp(0, 0.0, 5.0), wp(1, 10.0, 5.0), wp(2, 10.0, 15.0), wp(3, 0.0, 15.0)]
}

#[test]
fn upload_then_download_int_and_float() {
    let mut mp = MissionProtocol::default();
    assert_eq!(upload(&mut mp, &square()), vec![MavMissionResult::MAV_MISSION_ACCEPTED]);
    assert_eq!(mp.plan(), &square()[..]);
    let out = mp.handle(GCS, &MavMessage::MISSION_REQUEST_LIST(Default::default()), 0.0);
    assert!(matches!(&out[0].1, MavMessage::MISSION_COUNT(c) if c.count == 4));
    let out = mp.handle(
        GCS,
        &MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA { seq: 1, ..Default::default() }),
        0.1,
    );
    assert!(matches!(&out[0].1, MavMessage::MISSION_ITEM_INT(i) if i.x == 100_000 && i.seq == 1));
    let out = mp.handle(GCS, &MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA { seq: 1, ..Default::default() }), 0.2);
    assert!(matches!(&out[0].1, MavMessage::MISSION_ITEM(i) if (i.x - 10.0).abs() < 1e-6));
    let out = mp.handle(
        GCS,
        &MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA { seq: 9, ..Default::default() }),
        0.3,
    );
    assert_eq!(acks(&out), vec![MavMissionResult::MAV_MISSION_INVALID_SEQUENCE]);
    mp.handle(GCS, &MavMessage::MISSION_ACK(Default::default()), 0.4);
    assert!(!mp.busy());
}

#[test]
fn legacy_float_upload() {
    let mut mp = MissionProtocol::default();
    let mut out = mp.handle(GCS, &count(2), 0.0);
    for it in &square()[..2] {
        assert!(requested(&out).is_some());
        out = mp.handle(GCS, &MavMessage::MISSION_ITEM(it.as_float((1, 1))), 0.0);
    }
    assert_eq!(acks(&out), vec![MavMissionResult::MAV_MISSION_ACCEPTED]);
    assert_eq!(mp.plan()[1].x, 100_000);
}

#[test]
fn errors_leave_the_old_plan() {
    use MavMissionResult::*;
    let mut mp = MissionProtocol::default();
    upload(&mut mp, &square());
    let old = mp.plan().to_vec();
    let mut bad = square();
    bad[2].command = MavCmd::MAV_CMD_DO_SET_SERVO;
    assert_eq!(upload(&mut mp, &bad), vec![MAV_MISSION_UNSUPPORTED]);
    let mut bad = square();
    bad[1].frame = MavFrame::MAV_FRAME_BODY_FRD;
    assert_eq!(upload(&mut mp, &bad), vec![MAV_MISSION_UNSUPPORTED_FRAME]);
    let mut bad = square();
    bad[1].x = 100_000 * 1000; // MAVProxy's 1e7 scaling of a 10 m local item
    assert_eq!(upload(&mut mp, &bad), vec![MAV_MISSION_INVALID_PARAM5_X]);
    let mut bad = square();
    bad[3].params[1] = f32::INFINITY;
    assert_eq!(upload(&mut mp, &bad), vec![MAV_MISSION_INVALID_PARAM2]);
    assert_eq!(acks(&mp.handle(GCS, &count(5000), 0.0)), vec![MAV_MISSION_NO_SPACE]);
    assert_eq!(mp.plan(), &old[..]);
    // a fence endpoint takes fence items only: a waypoint is UNSUPPORTED there
    let mut fp = MissionProtocol::of_type(MavMissionType::MAV_MISSION_TYPE_FENCE, Geo::default());
    assert_eq!(upload(&mut fp, &square()), vec![MAV_MISSION_UNSUPPORTED]);
    assert!(fp.plan().is_empty());
    assert_eq!(mp.plan(), &old[..]);
}

#[test]
fn clear_and_count_zero() {
    let mut mp = MissionProtocol::default();
    upload(&mut mp, &square());
    assert_eq!(
        acks(&mp.handle(GCS, &MavMessage::MISSION_CLEAR_ALL(Default::default()), 0.0)),
        vec![MavMissionResult::MAV_MISSION_ACCEPTED]
    );
    assert!(mp.plan().is_empty());
    upload(&mut mp, &square());
    assert_eq!(acks(&mp.handle(GCS, &count(0), 0.0)), vec![MavMissionResult::MAV_MISSION_ACCEPTED]);
    assert!(mp.plan().is_empty());
}

#[test]
fn a_second_client_is_refused_never_mixed() {
    let mut mp = MissionProtocol::default();
    let items = square();
    let out = mp.handle(GCS, &count(4), 0.0);
    assert_eq!(requested(&out), Some((0, false)));
    mp.handle(GCS, &item_int(&items[0]), 0.0);
    assert_eq!(acks(&mp.handle(OTHER, &count(2), 0.0)), vec![MavMissionResult::MAV_MISSION_DENIED]);
    assert_eq!(acks(&mp.handle(OTHER, &item_int(&wp(1, 99.0, 1.0)), 0.0)), vec![MavMissionResult::MAV_MISSION_DENIED]);
    let mut out = mp.handle(GCS, &item_int(&items[1]), 0.0);
    while let Some((seq, _)) = requested(&out) {
        out = mp.handle(GCS, &item_int(&items[seq as usize]), 0.0);
    }
    assert_eq!(mp.plan(), &items[..]);
}

#[test]
fn out_of_order_and_duplicates_are_re_requested() {
    let mut mp = MissionProtocol::default();
    let items = square();
    mp.handle(GCS, &count(4), 0.0);
    assert_eq!(requested(&mp.handle(GCS, &item_int(&items[2]), 0.0)), Some((0, false)), "out of order dropped");
    assert_eq!(requested(&mp.handle(GCS, &item_int(&items[0]), 0.0)), Some((1, false)));
    assert_eq!(requested(&mp.handle(GCS, &item_int(&items[0]), 0.0)), Some((1, false)), "duplicate dropped");
}

#[test]
fn timeouts_resend_then_cancel_keeping_the_old_plan() {
    let mut mp = MissionProtocol::default();
    upload(&mut mp, &square());
    let old = mp.plan().to_vec();
    mp.handle(GCS, &count(2), 0.0);
    let mut t = 0.0;
    let mut resends = 0;
    let mut cancelled = false;
    for _ in 0..20 {
        t += ITEM_TIMEOUT + 0.01;
        let out = mp.tick(t);
        if requested(&out).is_some() {
            resends += 1;
        }
        if acks(&out) == vec![MavMissionResult::MAV_MISSION_OPERATION_CANCELLED] {
            cancelled = true;
            break;
        }
    }
    assert_eq!(resends, RETRIES);
    assert!(cancelled && !mp.busy());
    assert_eq!(mp.plan(), &old[..]);
    // a download whose final ACK never comes (MAVProxy) goes idle
    mp.handle(GCS, &MavMessage::MISSION_REQUEST_LIST(Default::default()), 100.0);
    for k in 1..=10 {
        mp.tick(100.0 + k as f64 * (TIMEOUT + 0.01));
    }
    assert!(!mp.busy());
}

/// A ground station over a lossy, duplicating, reordering link, with its
/// own retries: the upload and the download complete and agree.
fn lossy_round_trip(seed: u64, loss: f64) -> (Vec<Item>, Vec<Item>) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let items: Vec<Item> = (0..12).map(|i| wp(i, i as f64 * 3.0, 5.0 + i as f32)).collect();
    let mut mp = MissionProtocol::default();
    let mut t = 0.0;
    let mut to_vehicle: Vec<MavMessage> = Vec::new();
    let mut to_gcs: Vec<MavMessage> = Vec::new();
    let mut gcs_done = false;
    let mut last_gcs_send = -1.0;
    // upload
    for _ in 0..20_000 {
        t += 0.01;
        if !gcs_done && t - last_gcs_send > 1.0 && !mp.busy() {
            to_vehicle.push(count(items.len() as u16));
            last_gcs_send = t;
        }
        let deliver = |q: &mut Vec<MavMessage>, rng: &mut rand_chacha::ChaCha8Rng| -> Vec<MavMessage> {
            let mut out = Vec::new();
            if q.len() > 1 && rng.gen_bool(0.2) {
                q.swap(0, 1);
            }
            for m in q.drain(..) {
                if rng.gen_bool(loss) {
                    continue;
                }
                if rng.gen_bool(0.1) {
                    out.push(m.clone());
                }
                out.push(m);
            }
            out
        };
        for m in deliver(&mut to_vehicle, &mut rng) {
            for (_, r) in mp.handle(GCS, &m, t) {
                to_gcs.push(r);
            }
        }
        for (_, r) in mp.tick(t) {
            to_gcs.push(r);
        }
        for m in deliver(&mut to_gcs, &mut rng) {
            match m {
                MavMessage::MISSION_REQUEST_INT(r) => to_vehicle.push(item_int(&items[r.seq as usize])),
                MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED => gcs_done = true,
                _ => {}
            }
        }
        if gcs_done && mp.plan().len() == items.len() && !mp.busy() {
            break;
        }
    }
    // download, the GCS retrying each request after 0.3 s
    let mut got: Vec<Option<Item>> = Vec::new();
    let mut want_count = true;
    let mut last = -1.0;
    for _ in 0..20_000 {
        t += 0.01;
        if t - last > 0.3 {
            last = t;
            if want_count {
                to_vehicle.push(MavMessage::MISSION_REQUEST_LIST(Default::default()));
            } else if let Some(seq) = got.iter().position(|g| g.is_none()) {
                to_vehicle.push(MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                    seq: seq as u16,
                    ..Default::default()
                }));
            } else {
                break;
            }
        }
        let deliver = |q: &mut Vec<MavMessage>, rng: &mut rand_chacha::ChaCha8Rng| -> Vec<MavMessage> {
            q.drain(..).filter(|_| !rng.gen_bool(loss)).collect()
        };
        for m in deliver(&mut to_vehicle, &mut rng) {
            for (_, r) in mp.handle(GCS, &m, t) {
                to_gcs.push(r);
            }
        }
        for (_, r) in mp.tick(t) {
            to_gcs.push(r);
        }
        for m in deliver(&mut to_gcs, &mut rng) {
            match m {
                MavMessage::MISSION_COUNT(c) if want_count => {
                    got = vec![None; c.count as usize];
                    want_count = false;
                    last = -1.0;
                }
                MavMessage::MISSION_ITEM_INT(i) if !want_count => {
                    if let Some(slot) = got.get_mut(i.seq as usize) {
                        *slot = Some(Item::from_int(&i));
                        last = -1.0;
                    }
                }
                _ => {}
            }
        }
    }
    (items, got.into_iter().flatten().collect())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]
    #[test]
    fn upload_and_download_complete_under_30_percent_loss(seed in any::<u64>()) {
        let (up, down) = lossy_round_trip(seed, 0.3);
        prop_assert_eq!(down, up);
    }
}

/// Parameters a command does not use may be NaN ("unset", as MAVSDK's
/// MissionPlan sends DO_CHANGE_SPEED's z); used ones must still be valid.
#[test]
fn nan_is_unset_where_a_command_does_not_use_it() {
    let mut speed = wp(1, 0.0, 0.0);
    speed.command = MavCmd::MAV_CMD_DO_CHANGE_SPEED;
    speed.params = [1.0, 5.0, -1.0, 0.0];
    speed.z = f32::NAN;
    assert_eq!(speed.check(), Ok(()));
    speed.z = f32::INFINITY;
    assert_eq!(speed.check(), Err(MavMissionResult::MAV_MISSION_INVALID_PARAM7));
    let mut w = wp(0, 10.0, 5.0);
    w.z = f32::NAN;
    assert_eq!(w.check(), Err(MavMissionResult::MAV_MISSION_INVALID_PARAM7), "a waypoint's altitude is used");
    let mut plan = vec![wp(0, 0.0, 5.0), speed, wp(2, 10.0, 5.0)];
    plan[1].z = f32::NAN;
    let mut mp = MissionProtocol::default();
    assert_eq!(upload(&mut mp, &plan), vec![MavMissionResult::MAV_MISSION_ACCEPTED]);
    assert_eq!(mp.plan().len(), 3);
}
