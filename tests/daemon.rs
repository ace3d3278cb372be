//! The daemon and the emulator end to end over real loopback UDP sockets
//! (ports picked free by binding port 0).

use planar_offboard::daemon::{run, DaemonOptions, Ready};
use planar_offboard::gcs::{arm_and_offboard, GcsClient};
use planar_sim::emulator::{serve, EmulatorConfig, Pacing, Record};
use planar_sim::wire::Address;
use std::net::SocketAddr;
use std::time::Duration;
use tokio::sync::{mpsc, oneshot, watch};

struct Rig {
    gcs_addr: SocketAddr,
    stop: watch::Sender<bool>,
    records: mpsc::UnboundedReceiver<Record>,
    tasks: Vec<tokio::task::JoinHandle<anyhow::Result<()>>>,
}

impl Rig {
    async fn start(pacing: Pacing, emu: EmulatorConfig, mut opts: DaemonOptions) -> Rig {
        let (stop, stop_rx) = watch::channel(false);
        let (rec_tx, records) = mpsc::unbounded_channel();
        let (etx, erx) = oneshot::channel();
        let e = tokio::spawn(serve(
            emu,
            Address::UdpIn("127.0.0.1:0".into()),
            pacing,
            stop_rx.clone(),
            Some(rec_tx),
            Some(etx),
        ));
        let plant = erx.await.unwrap().unwrap();
        opts.gcs = vec![Address::UdpIn("127.0.0.1:0".into())];
        opts.plant = Address::UdpOut(plant.to_string());
        let (dtx, drx) = oneshot::channel::<Ready>();
        let d = tokio::spawn(run(opts, stop_rx, Some(dtx)));
        let ready = drx.await.unwrap();
        Rig { gcs_addr: ready.gcs[0].unwrap(), stop, records, tasks: vec![e, d] }
    }

    async fn stop(self) -> Vec<Record> {
        let _ = self.stop.send(true);
        for t in self.tasks {
            tokio::time::timeout(Duration::from_secs(5), t).await.expect("task stops").unwrap().unwrap();
        }
        let mut recs = self.records;
        let mut out = Vec::new();
        while let Ok(r) = recs.try_recv() {
            out.push(r);
        }
        out
    }
}

/// Stream (10, 5) at 20 Hz until the true position is within 5 cm (or time runs out).
async fn fly_to_10_5(
    gcs: &mut GcsClient,
    rig_records: &mut mpsc::UnboundedReceiver<Record>,
    wall_limit: Duration,
) -> (bool, Vec<Record>) {
    assert!(arm_and_offboard(gcs, [10.0, 5.0]).await, "arm and OFFBOARD accepted");
    let deadline = tokio::time::Instant::now() + wall_limit;
    let mut seen = Vec::new();
    let mut within_since: Option<f64> = None;
    while tokio::time::Instant::now() < deadline {
        gcs.target([10.0, 5.0], None, None).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
        while let Ok(r) = rig_records.try_recv() {
            let err = ((r.x[0] - 10.0).powi(2) + (r.x[1] - 5.0).powi(2)).sqrt();
            if err < 0.05 {
                within_since.get_or_insert(r.t);
            } else {
                within_since = None;
            }
            seen.push(r);
        }
        if let (Some(t0), Some(last)) = (within_since, seen.last()) {
            if last.t - t0 > 1.0 {
                return (true, seen);
            }
        }
    }
    (false, seen)
}

/// Lockstep over UDP at plant step `dt`: the target is reached, and plant
/// time advances in exact steps, one setpoint each.
async fn lockstep_reaches_the_target_at(dt: f64) {
    let emu = EmulatorConfig { dt, ..Default::default() };
    let mut rig = Rig::start(Pacing::Lockstep { speed: 0.0 }, emu, DaemonOptions::default()).await;
    let mut gcs = GcsClient::connect(rig.gcs_addr).await.unwrap();
    let (ok, seen) = fly_to_10_5(&mut gcs, &mut rig.records, Duration::from_secs(30)).await;
    let last = seen.last().expect("plant ran");
    assert!(ok, "not within 5 cm for 1 s: last {:?} at t={}", last.x, last.t);
    assert!(seen.windows(2).all(|w| ((w[1].t - w[0].t) - dt).abs() < 1e-9));
    drop(gcs);
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_udp_reaches_the_target() {
    lockstep_reaches_the_target_at(EmulatorConfig::default().dt).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_at_250hz_reaches_the_target() {
    lockstep_reaches_the_target_at(0.004).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn realtime_100hz_for_10s_reaches_the_target() {
    let mut rig = Rig::start(Pacing::RealTime, EmulatorConfig::default(), DaemonOptions::default()).await;
    let mut gcs = GcsClient::connect(rig.gcs_addr).await.unwrap();
    let (ok, seen) = fly_to_10_5(&mut gcs, &mut rig.records, Duration::from_secs(10)).await;
    let last = seen.last().expect("plant ran");
    assert!(ok, "not within 5 cm: last {:?} at t={}", last.x, last.t);
    drop(gcs);
    rig.stop().await;
}

use mavlink::dialects::common::{MavCmd, MavModeFlag, MavResult};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_clients_on_one_port_get_their_own_acks() {
    let rig = Rig::start(Pacing::Lockstep { speed: 1.0 }, EmulatorConfig::default(), DaemonOptions::default()).await;
    let mut a = GcsClient::connect(rig.gcs_addr).await.unwrap();
    let mut b = GcsClient::connect(rig.gcs_addr).await.unwrap();
    b.compid = 191;
    assert!(a.wait_for(Duration::from_secs(5), |h| h.heartbeat.is_some()).await);
    assert!(b.wait_for(Duration::from_secs(5), |h| h.heartbeat.is_some()).await);
    let ra = a.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await;
    let rb = b.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [30.0, 50_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await;
    assert_eq!(ra, Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(rb, Some(MavResult::MAV_RESULT_ACCEPTED));
    tokio::time::sleep(Duration::from_millis(200)).await;
    let (ha, hb) = (a.snapshot(), b.snapshot());
    assert!(
        ha.acks.iter().all(|x| x.command == MavCmd::MAV_CMD_REQUEST_MESSAGE && x.target_component == 190),
        "{:?}",
        ha.acks
    );
    assert!(
        hb.acks.iter().all(|x| x.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL && x.target_component == 191),
        "{:?}",
        hb.acks
    );
    // both get the telemetry
    assert!(ha.count.get(&0).copied().unwrap_or(0) >= 1 && hb.count.get(&0).copied().unwrap_or(0) >= 1);
    drop((a, b));
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stream_loss_holds_bad_targets_are_refused_and_disarm_cuts_thrust() {
    let mut rig =
        Rig::start(Pacing::Lockstep { speed: 2.0 }, EmulatorConfig::default(), DaemonOptions::default()).await;
    let mut gcs = GcsClient::connect(rig.gcs_addr).await.unwrap();
    assert!(arm_and_offboard(&mut gcs, [2.0, 3.0]).await);
    for _ in 0..20 {
        gcs.target([2.0, 3.0], None, None).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // NaN, infinite and absurd targets: refused, the echoed target unchanged
    for p in [[f32::NAN, 3.0], [f32::INFINITY, 3.0], [1.0e7, 3.0]] {
        gcs.target(p, None, None).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
        gcs.target([2.0, 3.0], None, None).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let t = gcs.snapshot().target.expect("target echoed");
    assert_eq!((t.x, t.z), (2.0, -3.0));
    assert!(gcs.snapshot().statustext.iter().any(|s| s.contains("refused")));
    // stop streaming: within the 1 s loss timeout (+ one heartbeat) the vehicle holds
    let hold = planar_offboard::vehicle::Mode::Hold.custom_mode();
    let stopped = tokio::time::Instant::now();
    assert!(
        gcs.wait_for(Duration::from_secs(3), |h| h.heartbeat.as_ref().is_some_and(|hb| hb.custom_mode == hold)).await
    );
    assert!(stopped.elapsed() < Duration::from_millis(2100), "{:?}", stopped.elapsed());
    assert!(gcs.snapshot().statustext.iter().any(|s| s.contains("lost")));
    // forced disarm in flight: zero thrust from the next setpoints on
    while rig.records.try_recv().is_ok() {}
    let r = gcs.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await;
    assert_eq!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
    while rig.records.try_recv().is_ok() {}
    tokio::time::sleep(Duration::from_millis(200)).await;
    let after: Vec<Record> = std::iter::from_fn(|| rig.records.try_recv().ok()).collect();
    assert!(after.len() > 5);
    // The first record may be the step whose setpoint was already on its way
    // when the disarm arrived; every setpoint computed after it is zero.
    assert!(
        after.iter().skip(1).all(|r| r.input.thrust == 0.0),
        "thrust after disarm: {:?}",
        after.iter().map(|r| r.input.thrust).collect::<Vec<_>>()
    );
    assert!(
        gcs.wait_for(Duration::from_secs(2), |h| h
            .heartbeat
            .as_ref()
            .is_some_and(|hb| !hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)))
            .await
    );
    drop(gcs);
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn arming_is_refused_without_plant_state() {
    // A plant address where nothing listens.
    let dead = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let (stop, stop_rx) = watch::channel(false);
    let opts = DaemonOptions {
        gcs: vec![Address::UdpIn("127.0.0.1:0".into())],
        plant: Address::UdpOut(dead.to_string()),
        ..Default::default()
    };
    let (dtx, drx) = oneshot::channel::<Ready>();
    let d = tokio::spawn(run(opts, stop_rx, Some(dtx)));
    let ready = drx.await.unwrap();
    let mut gcs = GcsClient::connect(ready.gcs[0].unwrap()).await.unwrap();
    assert!(gcs.wait_for(Duration::from_secs(3), |h| h.heartbeat.is_some()).await);
    let r = gcs.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await;
    assert_eq!(r, Some(MavResult::MAV_RESULT_DENIED));
    assert!(gcs.snapshot().statustext.iter().any(|s| s.contains("no fresh plant state")));
    let _ = stop.send(true);
    d.await.unwrap().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_over_a_socat_serial_pair_reaches_the_target() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("plant"), dir.path().join("daemon"));
    let mut socat = std::process::Command::new("socat")
        .arg(format!("pty,raw,echo=0,link={}", a.display()))
        .arg(format!("pty,raw,echo=0,link={}", b.display()))
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("socat (installed by .ci/run) makes the serial pair");
    struct Kill(std::process::Child);
    impl Drop for Kill {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    for _ in 0..100 {
        if a.exists() && b.exists() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _guard = Kill(std::mem::replace(&mut socat, std::process::Command::new("true").spawn().unwrap()));
    let (stop, stop_rx) = watch::channel(false);
    let (rec_tx, mut records) = mpsc::unbounded_channel();
    let e = tokio::spawn(serve(
        EmulatorConfig::default(),
        Address::Serial { path: a.display().to_string(), baud: 921_600 },
        Pacing::Lockstep { speed: 0.0 },
        stop_rx.clone(),
        Some(rec_tx),
        None,
    ));
    let opts = DaemonOptions {
        gcs: vec![Address::UdpIn("127.0.0.1:0".into())],
        plant: Address::Serial { path: b.display().to_string(), baud: 921_600 },
        ..Default::default()
    };
    let (dtx, drx) = oneshot::channel::<Ready>();
    let d = tokio::spawn(run(opts, stop_rx, Some(dtx)));
    let ready = drx.await.unwrap();
    let mut gcs = GcsClient::connect(ready.gcs[0].unwrap()).await.unwrap();
    let (ok, seen) = fly_to_10_5(&mut gcs, &mut records, Duration::from_secs(40)).await;
    let last = seen.last().expect("plant ran over serial");
    assert!(ok, "not within 5 cm: last {:?} at t={}", last.x, last.t);
    let _ = stop.send(true);
    drop(gcs);
    let _ = tokio::time::timeout(Duration::from_secs(5), e).await;
    let _ = tokio::time::timeout(Duration::from_secs(5), d).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn parameters_persist_across_restarts() {
    use mavlink::dialects::common::{MavMessage, MavParamType, PARAM_SET_DATA};
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("params.txt");
    for round in 0..2 {
        let dead = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
        let (stop, stop_rx) = watch::channel(false);
        let opts = DaemonOptions {
            gcs: vec![Address::UdpIn("127.0.0.1:0".into())],
            plant: Address::UdpOut(dead.to_string()),
            params: Some(file.clone()),
            ..Default::default()
        };
        let (dtx, drx) = oneshot::channel::<Ready>();
        let d = tokio::spawn(run(opts, stop_rx, Some(dtx)));
        let ready = drx.await.unwrap();
        let mut gcs = GcsClient::connect(ready.gcs[0].unwrap()).await.unwrap();
        assert!(gcs.wait_for(Duration::from_secs(3), |h| h.heartbeat.is_some()).await);
        if round == 0 {
            gcs.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: 7.5,
                target_system: 1,
                target_component: 1,
                param_id: "CLF_K1".into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }))
            .await;
            assert!(gcs.wait_for(Duration::from_secs(2), |h| h.params.get("CLF_K1") == Some(&7.5)).await);
        } else {
            // the restarted daemon loaded it
            gcs.send(&MavMessage::PARAM_REQUEST_READ(mavlink::dialects::common::PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: 1,
                target_component: 1,
                param_id: "CLF_K1".into(),
            }))
            .await;
            assert!(gcs.wait_for(Duration::from_secs(2), |h| h.params.get("CLF_K1") == Some(&7.5)).await);
        }
        let _ = stop.send(true);
        d.await.unwrap().unwrap();
        let text = std::fs::read_to_string(&file).unwrap();
        assert!(text.contains("CLF_K1 = 7.5"), "round {round}: {text}");
        assert!(!dir.path().join("params.tmp").exists());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn several_gcs_links_at_once() {
    let dead = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let (stop, stop_rx) = watch::channel(false);
    let opts = DaemonOptions {
        gcs: vec![Address::UdpIn("127.0.0.1:0".into()), Address::UdpIn("127.0.0.1:0".into())],
        plant: Address::UdpOut(dead.to_string()),
        ..Default::default()
    };
    let (dtx, drx) = oneshot::channel::<Ready>();
    let d = tokio::spawn(run(opts, stop_rx, Some(dtx)));
    let ready = drx.await.unwrap();
    assert_eq!(ready.gcs.len(), 2);
    let mut a = GcsClient::connect(ready.gcs[0].unwrap()).await.unwrap();
    let mut b = GcsClient::connect(ready.gcs[1].unwrap()).await.unwrap();
    assert!(a.wait_for(Duration::from_secs(3), |h| h.heartbeat.is_some()).await);
    assert!(b.wait_for(Duration::from_secs(3), |h| h.heartbeat.is_some()).await);
    assert_eq!(
        a.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await,
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(
        b.command(MavCmd::MAV_CMD_DO_FLIGHTTERMINATION, [1.0; 7]).await,
        Some(MavResult::MAV_RESULT_UNSUPPORTED)
    );
    assert!(b.snapshot().acks.iter().all(|x| x.command == MavCmd::MAV_CMD_DO_FLIGHTTERMINATION));
    let _ = stop.send(true);
    d.await.unwrap().unwrap();
}

/// A datagram holding several frames is one record of the .tlog, not one
/// per frame; every frame in it is still handled.
#[tokio::test]
async fn a_datagram_of_two_frames_is_logged_once_and_both_are_handled() {
    use mavlink::dialects::common::*;
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("t.tlog");
    let opts = DaemonOptions { tlog: Some(tlog.clone()), ..Default::default() };
    let rig = Rig::start(Pacing::Lockstep { speed: 10.0 }, EmulatorConfig::default(), opts).await;
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let h = mavlink::MavHeader { system_id: 255, component_id: 190, sequence: 1 };
    let read = |name: &str| {
        MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
        })
    };
    let mut datagram = planar_sim::wire::encode(h, &read("CLF_K1"));
    datagram.extend(planar_sim::wire::encode(h, &read("CLF_K2")));
    sock.send_to(&datagram, rig.gcs_addr).await.unwrap();
    let mut names = std::collections::HashSet::new();
    let mut buf = [0u8; 4096];
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    while names.len() < 2 && tokio::time::Instant::now() < deadline {
        if let Ok(Ok((n, _))) = tokio::time::timeout(Duration::from_millis(200), sock.recv_from(&mut buf)).await {
            for (_, m) in planar_sim::wire::decode_all(&buf[..n]) {
                if let MavMessage::PARAM_VALUE(p) = m {
                    names.insert(p.param_id.to_str().unwrap().to_string());
                }
            }
        }
    }
    assert_eq!(names.len(), 2, "both frames answered: {names:?}");
    rig.stop().await;
    let log = std::fs::read(&tlog).unwrap();
    let count = log.windows(datagram.len()).filter(|w| *w == &datagram[..]).count();
    assert_eq!(count, 1, "the datagram is in the .tlog once");
}
