//! The flight log's writer thread end to end (docs/ULOG.md): a flight's
//! snapshots through `FlightLog` into a file that yule_log (a maintained
//! Rust ULog parser) reads back with the values it was given; a queue that
//! fills drops samples and says so in dropout messages; a full disk stops
//! the log with one line.

use planar_offboard::config::Config;
use planar_offboard::control::SolverKind;
use planar_offboard::ulog::{topics, Meta};
use planar_offboard::ulog_writer::{Event, FlightLog, Record};
use planar_offboard::vehicle::snapshot::LogSnapshot;
use planar_offboard::vehicle::{params, Vehicle, VehicleConfig};
use std::path::Path;
use yule_log::builder::ULogParserBuilder;
use yule_log::model::inst::FieldValue;
use yule_log::model::msg::UlogMessage;

const DT_US: u64 = 10_000;

/// `n` control steps of a vehicle on the ground moving north 1 cm a step.
fn flight(n: u64) -> Vec<LogSnapshot> {
    let mut v = Vehicle::new(Config::default(), VehicleConfig::default(), SolverKind::Exact);
    (0..n)
        .map(|k| {
            let mut x = planar_sim::State::zeros();
            x[0] = 0.01 * k as f64;
            x[3] = 1.0;
            v.control(x, 1_000_000 + k * DT_US, k as f64 * 0.01);
            v.log_snapshot().unwrap()
        })
        .collect()
}

fn start(log: &mut FlightLog, path: &Path) {
    let meta = Box::new(Meta::of(&Config::default(), 1, 0));
    log.control(Record::Start { path: path.to_path_buf(), meta, t0: 1_000_000 });
}

/// The messages after the 16-byte header: (type, payload).
fn messages(bytes: &[u8]) -> Vec<(u8, &[u8])> {
    let mut out = Vec::new();
    let mut at = 16;
    while at + 3 <= bytes.len() {
        let n = u16::from_le_bytes([bytes[at], bytes[at + 1]]) as usize;
        out.push((bytes[at + 2], &bytes[at + 3..at + 3 + n]));
        at += 3 + n;
    }
    assert_eq!(at, bytes.len(), "the file ends at a message's end");
    out
}

fn data_count(bytes: &[u8], topic: &str) -> usize {
    let id = topics::index_of(topic).unwrap() as u16;
    messages(bytes).iter().filter(|(k, p)| *k == b'D' && u16::from_le_bytes([p[0], p[1]]) == id).count()
}

fn parse(path: &Path) -> Vec<UlogMessage> {
    let reader = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    ULogParserBuilder::new(reader).build().unwrap().map(|m| m.expect("yule_log parses every message")).collect()
}

#[test]
fn a_flight_reads_back_with_yule_log() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("2026-01-01").join("12_00_00.ulg");
    let snaps = flight(200);
    let mut log = FlightLog::spawn(snaps.len() + 16).unwrap();
    start(&mut log, &path);
    for s in &snaps {
        log.sample(s);
    }
    log.control(Record::Text { level: 4, t: 1_500_000, text: "a warning".into() });
    let events = log.finish();
    let size = std::fs::metadata(&path).unwrap().len();
    assert_eq!(events, vec![Event::Closed { path: path.clone(), bytes: size, dropouts: 0 }]);
    assert_eq!(log.dropped, 0);

    let msgs = parse(&path);
    let mut names = std::collections::HashMap::new();
    let (mut xs, mut status, mut params_seen, mut texts) = (Vec::new(), 0, 0, Vec::new());
    let mut sys_name = None;
    for m in &msgs {
        match m {
            UlogMessage::Header(h) => assert_eq!(h.timestamp, 1_000_000),
            UlogMessage::AddSubscription(s) => {
                names.insert(s.msg_id, s.message_name.clone());
            }
            UlogMessage::Info(i) if i.key == "sys_name" => {
                if let FieldValue::ArrayChar(c) = &i.value {
                    sys_name = Some(c.iter().map(|c| c.0 as char).collect::<String>());
                }
            }
            UlogMessage::Parameter(_) => params_seen += 1,
            UlogMessage::LoggedString(l) => texts.push((l.level as u8, l.timestamp, l.msg.clone())),
            UlogMessage::LoggedData(d) => match names[&d.msg_id].as_str() {
                "vehicle_local_position" => {
                    let x = d.data.fields.iter().find(|f| &*f.name == "x").unwrap();
                    let FieldValue::ScalarF32(x) = x.value else { panic!("x is a float: {x:?}") };
                    xs.push((d.timestamp, x));
                }
                "clf_qp_status" => status += 1,
                _ => {}
            },
            _ => {}
        }
    }
    assert_eq!(sys_name.as_deref(), Some("planar-offboard"));
    assert_eq!(params_seen, params::count());
    assert_eq!(texts, vec![(b'4', 1_500_000, "a warning".to_string())]);
    assert_eq!(status, snaps.len(), "the controller's topic at every step");
    // positions at PX4's 100 ms: every tenth step, the value it was given
    assert_eq!(xs.len(), snaps.len() / 10);
    for (k, (t, x)) in xs.iter().enumerate() {
        let s = &snaps[k * 10];
        assert_eq!((*t, *x), (s.time_usec, s.state[0] as f32));
    }
}

#[test]
fn a_full_queue_drops_samples_and_writes_dropouts() {
    let dir = tempfile::tempdir().unwrap();
    // a FIFO: the writer thread blocks opening it until a reader comes, so
    // the queue fills without any timing
    let fifo = dir.path().join("log.ulg");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status().expect("mkfifo");
    assert!(made.success());
    let snaps = flight(60);
    let mut log = FlightLog::spawn(4).unwrap();
    start(&mut log, &fifo);
    for s in &snaps {
        log.sample(s);
    }
    assert!(log.dropped >= 50, "{} of 60 dropped with room for 4", log.dropped);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(fifo).unwrap())
    };
    let events = log.finish();
    let bytes = reader.join().unwrap();
    assert!(matches!(&events[..], [Event::Closed { dropouts, .. }] if *dropouts == log.dropouts), "{events:?}");
    assert!(log.dropouts >= 1);
    // what got through, and the dropouts: one message per run of drops,
    // lasting at least the steps lost
    assert_eq!(data_count(&bytes, "clf_qp_status") as u64, snaps.len() as u64 - log.dropped);
    let lost: Vec<u64> = messages(&bytes)
        .iter()
        .filter(|(k, _)| *k == b'O')
        .map(|(_, p)| u16::from_le_bytes([p[0], p[1]]) as u64)
        .collect();
    assert_eq!(lost.len() as u64, log.dropouts);
    let ms: u64 = lost.iter().sum();
    assert!(ms >= (log.dropped - log.dropouts) * DT_US / 1000 && ms <= 60 * DT_US / 1000, "{lost:?}");
    // yule_log reads the dropouts too
    std::fs::remove_file(&fifo).unwrap();
    std::fs::write(&fifo, &bytes).unwrap();
    let marks = parse(&fifo).iter().filter(|m| matches!(m, UlogMessage::DropoutMark(_))).count();
    assert_eq!(marks as u64, log.dropouts);
}

#[test]
fn a_full_disk_stops_the_log_with_one_line() {
    let mut log = FlightLog::spawn(16).unwrap();
    start(&mut log, Path::new("/dev/full"));
    for s in &flight(5) {
        log.sample(s);
    }
    let events = log.finish();
    let [Event::Failed(why)] = &events[..] else { panic!("{events:?}") };
    assert!(why.contains("/dev/full") && !why.contains('\n'), "{why}");
}
