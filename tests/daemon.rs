//! The daemon and the emulator end to end over real loopback UDP sockets
//! (ports picked free by binding port 0).

use planar_offboard::daemon::{run, DaemonOptions, Ready};
use planar_offboard::gcs::{arm_and_offboard, GcsClient};
use planar_offboard::vehicle::NavSource;
use planar_sim::emulator::{serve, EmulatorConfig, Pacing, Px4Sim, Record};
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
    async fn start(pacing: Pacing, emu: EmulatorConfig, opts: DaemonOptions) -> Rig {
        Self::start_on(pacing, emu, opts, false).await
    }

    /// The emulator on UDP (the plant protocol), or with `px4` as a PX4
    /// simulator (a TCP server, PX4's messages, per-motor outputs) that
    /// the daemon connects to, as to Gazebo.
    async fn start_on(pacing: Pacing, emu: EmulatorConfig, mut opts: DaemonOptions, px4: bool) -> Rig {
        let (stop, stop_rx) = watch::channel(false);
        let (rec_tx, records) = mpsc::unbounded_channel();
        let (etx, erx) = oneshot::channel();
        let at = if px4 { Address::TcpIn("127.0.0.1:0".into()) } else { Address::UdpIn("127.0.0.1:0".into()) };
        let e = tokio::spawn(serve(emu, at, pacing, stop_rx.clone(), Some(rec_tx), Some(etx)));
        let plant = erx.await.unwrap().unwrap().to_string();
        opts.gcs = vec![Address::UdpIn("127.0.0.1:0".into()).into()];
        opts.plant = if px4 { Address::Tcp(plant) } else { Address::UdpOut(plant) };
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

/// Lockstep through PX4's simulator API over TCP: the target is reached,
/// plant time advances in exact steps, and every output is a motor's.
async fn px4_api_reaches_the_target(px4: Px4Sim, config: planar_offboard::config::Config, tolerance: f64) {
    px4_api_flies(px4, config, NavSource::Auto, tolerance).await
}

async fn px4_api_flies(px4: Px4Sim, config: planar_offboard::config::Config, nav: NavSource, tolerance: f64) {
    let emu = EmulatorConfig { params: px4.layout.model(&config.model).unwrap(), px4: Some(px4), ..Default::default() };
    let vehicle = planar_offboard::vehicle::VehicleConfig { nav, ..Default::default() };
    let opts = DaemonOptions { config, vehicle, ..Default::default() };
    // flown from sensors, 20x real time: the ground station's arming and
    // targets (wall clock) keep pace with the plant, as a user's would
    let flies_filter = nav != NavSource::Truth && !px4.odometry;
    let speed = if flies_filter { 20.0 } else { 0.0 };
    let mut rig = Rig::start_on(Pacing::Lockstep { speed }, emu, opts, true).await;
    let mut gcs = GcsClient::connect(rig.gcs_addr).await.unwrap();
    if flies_filter {
        // flown from the navigation filter: arming is refused until it has
        // converged (PX4's pre-arm check; the vehicle's unit tests pin the
        // refusal), then accepted
        assert!(gcs.wait_for(Duration::from_secs(10), |h| h.heartbeat.is_some()).await);
        arm_when_allowed(&mut gcs).await;
        // up to 5 m first (the step from the ground is flown from hover;
        // see the closing note of the session for the limit cycle a step
        // from the ground can fall into at the motors' torque limit)
        let takeoff = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 488.0 + 5.0];
        assert_eq!(gcs.command(MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff).await, Some(MavResult::MAV_RESULT_ACCEPTED));
        let up = tokio::time::Instant::now() + Duration::from_secs(20);
        loop {
            let mut high = false;
            while let Ok(r) = rig.records.try_recv() {
                high |= r.x[1] > 4.8;
            }
            if high {
                break;
            }
            assert!(tokio::time::Instant::now() < up, "takeoff did not reach 5 m");
            gcs.wait_for(Duration::from_millis(50), |_| false).await;
        }
    }
    let (ok, seen) = fly_to_10_5(&mut gcs, &mut rig.records, Duration::from_secs(40)).await;
    let last = seen.last().expect("plant ran");
    assert!(ok, "not within 5 cm for 1 s: last {:?} at t={}", last.x, last.t);
    assert!(seen.windows(2).all(|w| ((w[1].t - w[0].t) - 0.01).abs() < 1e-9), "one step per answer");
    // settled: within the tolerance of (10, 5)
    let end = seen.last().unwrap();
    let err = ((end.x[0] - 10.0).powi(2) + (end.x[1] - 5.0).powi(2)).sqrt();
    assert!(err < tolerance, "{err} m off at the end");
    drop(gcs);
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_api_lockstep_over_tcp_from_odometry_reaches_the_target() {
    px4_api_reaches_the_target(Px4Sim::default(), Default::default(), 1e-3).await;
}

/// `--nav truth`: the daemon flies from HIL_STATE_QUATERNION: degE7
/// positions and cm/s velocities, so it settles to about a centimetre.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_api_from_ground_truth_alone_reaches_the_target() {
    let px4 = Px4Sim { odometry: false, ..Default::default() };
    px4_api_flies(px4, Default::default(), NavSource::Truth, 0.02).await;
}

/// Without ODOMETRY the daemon flies from HIL_SENSOR and HIL_GPS alone
/// (PX4 gazebo-classic's sensor models): arming waits for the filter, and
/// the true position settles within 10 cm of the target.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_api_from_sensors_alone_reaches_the_target() {
    let px4 = Px4Sim { odometry: false, ..Default::default() };
    px4_api_flies(px4, Default::default(), NavSource::Auto, 0.10).await;
}

/// Four rotors (a front pair and a back pair) on both sides, with a
/// quadratic thrust curve.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_api_four_rotors_with_a_quadratic_curve_reach_the_target() {
    let mut config = planar_offboard::config::Config::default();
    config.motors = planar_sim::motors::MotorLayout {
        thr_mdl_fac: 1.0,
        ..planar_sim::motors::MotorLayout::four_rotor(&config.model)
    };
    config.validate().unwrap();
    px4_api_reaches_the_target(Px4Sim { layout: config.motors, ..Default::default() }, config, 1e-3).await;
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
        gcs: vec![Address::UdpIn("127.0.0.1:0".into()).into()],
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

/// Two pseudo-terminals joined master to master (what `socat pty pty` does,
/// without the tool): the plant and the daemon open the two slave paths.
struct PtyBridge {
    paths: (String, String),
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl PtyBridge {
    fn new() -> PtyBridge {
        use serialport::SerialPort;
        // The slave ends are closed here and opened again by path by the
        // links (a pty lives as long as its master); until then a master
        // reads EIO, which the copy loop waits out.
        let (m1, s1) = serialport::TTYPort::pair().expect("pty pair");
        let (m2, s2) = serialport::TTYPort::pair().expect("pty pair");
        let paths = (s1.name().unwrap(), s2.name().unwrap());
        drop((s1, s2));
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let copy = |mut from: serialport::TTYPort, mut to: serialport::TTYPort| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                use std::io::{Read, Write};
                from.set_timeout(Duration::from_millis(20)).unwrap();
                let mut buf = [0u8; 4096];
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    match from.read(&mut buf) {
                        Ok(n) if n > 0 => {
                            let _ = to.write_all(&buf[..n]);
                        }
                        Ok(_) => {}
                        Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                        Err(_) => std::thread::sleep(Duration::from_millis(5)),
                    }
                }
            });
        };
        copy(m1.try_clone_native().unwrap(), m2.try_clone_native().unwrap());
        copy(m2, m1);
        PtyBridge { paths, stop }
    }
}

impl Drop for PtyBridge {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

/// Lockstep over a serial pair (pseudo-terminals made by the test itself:
/// no tool beyond the project is needed).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_over_a_serial_pty_pair_reaches_the_target() {
    let bridge = PtyBridge::new();
    let (a, b) = bridge.paths.clone();
    let (stop, stop_rx) = watch::channel(false);
    let (rec_tx, mut records) = mpsc::unbounded_channel();
    let e = tokio::spawn(serve(
        EmulatorConfig::default(),
        Address::Serial { path: a, baud: 921_600 },
        Pacing::Lockstep { speed: 0.0 },
        stop_rx.clone(),
        Some(rec_tx),
        None,
    ));
    let opts = DaemonOptions {
        gcs: vec![Address::UdpIn("127.0.0.1:0".into()).into()],
        plant: Address::Serial { path: b, baud: 921_600 },
        ..Default::default()
    };
    let (dtx, drx) = oneshot::channel::<Ready>();
    let d = tokio::spawn(run(opts, stop_rx, Some(dtx)));
    let ready = match drx.await {
        Ok(r) => r,
        Err(_) => panic!("the daemon did not start: {:?}", d.await),
    };
    let mut gcs = GcsClient::connect(ready.gcs[0].unwrap()).await.unwrap();
    let (ok, seen) = fly_to_10_5(&mut gcs, &mut records, Duration::from_secs(40)).await;
    let last = seen.last().expect("plant ran over serial");
    assert!(ok, "not within 5 cm: last {:?} at t={}", last.x, last.t);
    let _ = stop.send(true);
    drop(gcs);
    let _ = tokio::time::timeout(Duration::from_secs(5), e).await;
    let _ = tokio::time::timeout(Duration::from_secs(5), d).await;
    drop(bridge);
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
            gcs: vec![Address::UdpIn("127.0.0.1:0".into()).into()],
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
        gcs: vec![Address::UdpIn("127.0.0.1:0".into()).into(), Address::UdpIn("127.0.0.1:0".into()).into()],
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
    assert_eq!(b.command(MavCmd::MAV_CMD_DO_SET_RELAY, [1.0; 7]).await, Some(MavResult::MAV_RESULT_UNSUPPORTED));
    assert!(b.snapshot().acks.iter().all(|x| x.command == MavCmd::MAV_CMD_DO_SET_RELAY));
    let _ = stop.send(true);
    d.await.unwrap().unwrap();
}

/// A datagram holding several frames is recorded in the .tlog frame by
/// frame, each once (not the datagram once per frame); every frame in it is
/// handled.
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
    for name in ["CLF_K1", "CLF_K2"] {
        let frame = planar_sim::wire::encode(h, &read(name));
        let count = log.windows(frame.len()).filter(|w| *w == &frame[..]).count();
        assert_eq!(count, 1, "{name}'s frame is in the .tlog once");
    }
}

/// The plant link signed on both ends (`--plant-signing` and planar-sim's
/// `--signing`) flies; with different keys no setpoint gets through, so
/// lockstep plant time never advances.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_signed_plant_link_flies_and_a_wrong_key_stops_it() {
    use planar_sim::signing::Key;
    let dir = tempfile::tempdir().unwrap();
    let key_file = dir.path().join("plant-key");
    let key = Key::new([5; 32], 1).unwrap();
    std::fs::write(&key_file, key.to_file_bytes()).unwrap();
    let opts = DaemonOptions { plant_signing: Some(key_file.clone()), ..Default::default() };
    let emu = EmulatorConfig { signing: Some(key), ..Default::default() };
    let mut rig = Rig::start(Pacing::Lockstep { speed: 0.0 }, emu, opts).await;
    let mut gcs = GcsClient::connect(rig.gcs_addr).await.unwrap();
    let (ok, seen) = fly_to_10_5(&mut gcs, &mut rig.records, Duration::from_secs(30)).await;
    assert!(ok, "signed plant link: reached the target, last {:?}", seen.last().map(|r| r.x));
    drop(gcs);
    rig.stop().await;

    let opts = DaemonOptions { plant_signing: Some(key_file), ..Default::default() };
    let emu = EmulatorConfig { signing: Key::new([6; 32], 1), ..Default::default() };
    let mut rig = Rig::start(Pacing::Lockstep { speed: 0.0 }, emu, opts).await;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let mut steps = 0;
    while rig.records.try_recv().is_ok() {
        steps += 1;
    }
    assert_eq!(steps, 0, "with the wrong key no setpoint is accepted: the plant never steps");
    rig.stop().await;
}

/// A PX4 simulator that goes away mid-flight and comes back restarted
/// (time from 0, on the ground): the daemon says the link was lost,
/// reconnects by itself, says the restart, and flies the new plant to
/// the target it still holds.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_api_simulator_restart_is_reconnected_and_flown_on() {
    let emu = || EmulatorConfig { px4: Some(Px4Sim::default()), ..Default::default() };
    let pacing = Pacing::Lockstep { speed: 0.0 };
    let (stop1, stop1_rx) = watch::channel(false);
    let (rec1, mut records1) = mpsc::unbounded_channel();
    let (etx, erx) = oneshot::channel();
    let sim1 =
        tokio::spawn(serve(emu(), Address::TcpIn("127.0.0.1:0".into()), pacing, stop1_rx, Some(rec1), Some(etx)));
    let addr = erx.await.unwrap().unwrap();
    let (stop, stop_rx) = watch::channel(false);
    let mut opts = DaemonOptions::default();
    opts.gcs = vec![Address::UdpIn("127.0.0.1:0".into()).into()];
    opts.plant = Address::Tcp(addr.to_string());
    opts.config.vehicle.plant_stale = 0.3;
    let (dtx, drx) = oneshot::channel::<Ready>();
    let daemon = tokio::spawn(run(opts, stop_rx, Some(dtx)));
    let mut gcs = GcsClient::connect(drx.await.unwrap().gcs[0].unwrap()).await.unwrap();
    let (ok, _) = fly_to_10_5(&mut gcs, &mut records1, Duration::from_secs(30)).await;
    assert!(ok, "the first simulator's flight");
    // the simulator goes away
    let _ = stop1.send(true);
    sim1.await.unwrap().unwrap();
    assert!(
        gcs.wait_for(Duration::from_secs(5), |h| h.statustext.iter().any(|t| t.contains("Plant link lost"))).await,
        "{:?}",
        gcs.snapshot().statustext
    );
    // and comes back on the same port, restarted
    let (stop2, stop2_rx) = watch::channel(false);
    let (rec2, mut records2) = mpsc::unbounded_channel();
    let (etx, erx) = oneshot::channel();
    let sim2 = tokio::spawn(serve(emu(), Address::TcpIn(addr.to_string()), pacing, stop2_rx, Some(rec2), Some(etx)));
    assert_eq!(erx.await.unwrap(), Some(addr));
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    let mut reached = false;
    while tokio::time::Instant::now() < deadline && !reached {
        gcs.target([10.0, 5.0], None, None).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
        while let Ok(r) = records2.try_recv() {
            reached |= ((r.x[0] - 10.0).powi(2) + (r.x[1] - 5.0).powi(2)).sqrt() < 0.05;
        }
    }
    let said = gcs.snapshot().statustext;
    assert!(reached, "the restarted plant flown to the target: {said:?}");
    assert!(said.iter().any(|t| t.contains("Plant restarted")), "{said:?}");
    assert!(said.iter().any(|t| t.contains("Plant link back")), "{said:?}");
    let _ = stop2.send(true);
    let _ = stop.send(true);
    sim2.await.unwrap().unwrap();
    tokio::time::timeout(Duration::from_secs(5), daemon).await.unwrap().unwrap().unwrap();
}

/// On the rotors' polygon with a little measurement noise the attitude law
/// must plan with the torque the rotors give at hover (2.45 N·m here), not
/// the model's 20 N·m box: with the box, seeds 2 and 3 of this noise rang
/// between the polygon's corners (±5 N·m each step) and left the target.
/// Paced at 20× real time: at full lockstep speed the ground station's
/// wall-clock arm-then-OFFBOARD leaves the vehicle armed on the ground for
/// hundreds of plant seconds, and on seed 3 the thrust adaptation drifts
/// there under noise until the climb command falls below mg (noted, not
/// fixed here; it is the estimator's, not the motors').
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_api_with_noise_flies_within_the_rotor_polygon() {
    for seed in [2, 3] {
        let noise = planar_sim::disturbance::NoiseStd::parse("0.001").unwrap();
        let emu = EmulatorConfig { px4: Some(Px4Sim::default()), noise, seed, ..Default::default() };
        let mut rig = Rig::start_on(Pacing::Lockstep { speed: 20.0 }, emu, DaemonOptions::default(), true).await;
        let mut gcs = GcsClient::connect(rig.gcs_addr).await.unwrap();
        let (ok, seen) = fly_to_10_5(&mut gcs, &mut rig.records, Duration::from_secs(40)).await;
        let last = seen.last().expect("plant ran");
        assert!(ok, "seed {seed}: not within 5 cm for 1 s: last {:?} at t={}", last.x, last.t);
        let peak = seen.iter().map(|r| r.input.torque.abs()).fold(0.0, f64::max);
        assert!(peak <= 5.0 + 1e-6, "seed {seed}: torque {peak} beyond what the rotors give");
        drop(gcs);
        rig.stop().await;
    }
}

/// ARM, retried every 100 ms until accepted (flown from sensors, arming
/// waits for the navigation filter's pre-arm check); within 30 s.
async fn arm_when_allowed(gcs: &mut GcsClient) {
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while gcs.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm).await != Some(MavResult::MAV_RESULT_ACCEPTED) {
        assert!(tokio::time::Instant::now() < deadline, "arming never accepted");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Flown from sensors with `faults` (lockstep at 20x): armed once the
/// filter allows it (retried every 100 ms), taking off to 5 m.
async fn from_sensors_taking_off(faults: planar_sim::sensors::Faults) -> (Rig, GcsClient) {
    let sensors = planar_sim::sensors::SensorConfig { faults, ..Default::default() };
    let px4 = Px4Sim { odometry: false, sensors, ..Default::default() };
    let emu = EmulatorConfig { px4: Some(px4), ..Default::default() };
    let rig = Rig::start_on(Pacing::Lockstep { speed: 20.0 }, emu, DaemonOptions::default(), true).await;
    let mut gcs = GcsClient::connect(rig.gcs_addr).await.unwrap();
    assert!(gcs.wait_for(Duration::from_secs(10), |h| h.heartbeat.is_some()).await);
    arm_when_allowed(&mut gcs).await;
    let takeoff = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 488.0 + 5.0];
    assert_eq!(gcs.command(MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff).await, Some(MavResult::MAV_RESULT_ACCEPTED));
    (rig, gcs)
}

/// The plant's records until `done` says so or 60 s of wall time pass.
async fn records_until(rig: &mut Rig, gcs: &mut GcsClient, done: impl Fn(&[Record]) -> bool) -> Vec<Record> {
    let mut seen: Vec<Record> = Vec::new();
    let wall = tokio::time::Instant::now() + Duration::from_secs(60);
    while !done(&seen) && tokio::time::Instant::now() < wall {
        while let Ok(r) = rig.records.try_recv() {
            seen.push(r);
        }
        gcs.wait_for(Duration::from_millis(50), |_| false).await;
    }
    seen
}

/// PX4's position-loss failsafe, flown from sensors: GNSS lost for 10 s
/// while holding 5 m up. The filter dead-reckons, the position turns
/// invalid after EKF2_NOAID_TOUT (5 s), COM_POS_FS_DELAY (1 s) later the
/// vehicle lands on the barometer and the IMU, each said; the true
/// touchdown is gentle (≤ 1 m/s).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gnss_lost_at_5_m_dead_reckons_then_lands() {
    let t0 = 30.0;
    let faults = planar_sim::sensors::Faults { gps_loss: Some((t0, 10.0)), ..Default::default() };
    let (mut rig, mut gcs) = from_sensors_taking_off(faults).await;
    let seen = records_until(&mut rig, &mut gcs, |s| s.last().is_some_and(|r| r.t > t0 + 6.0 && r.landed)).await;
    let texts = gcs.snapshot().statustext;
    let before = seen.iter().filter(|r| r.t > t0 - 1.0 && r.t < t0).collect::<Vec<_>>();
    assert!(!before.is_empty() && before.iter().all(|r| (r.x[1] - 5.0).abs() < 0.5), "holding 5 m before the loss");
    let touch = seen.iter().position(|r| r.t > t0 && r.landed).unwrap_or_else(|| panic!("never landed: {texts:?}"));
    let (at, v) = (seen[touch].t, seen[touch - 1].x[4]);
    assert!(at > t0 + 6.0, "landed {at} s, before the failsafe could act");
    assert!(v.abs() <= 1.0, "touchdown at {v} m/s");
    for want in ["Position lost: dead reckoning", "Failsafe: no position, landing"] {
        assert!(texts.iter().any(|t| t.starts_with(want)), "{want:?} not said: {texts:?}");
    }
    println!("GNSS lost at {t0} s for 10 s: landed at {at:.2} s, touchdown {v:.2} m/s");
    drop(gcs);
    rig.stop().await;
}

/// The gyro sticks (it repeats its last reading) while holding 5 m up,
/// flown from sensors: after PX4's 100 equal samples the IMU is STALE,
/// said CRITICAL, and with no attitude left PX4's failsafe ends in flight
/// termination: motors off at once, said, and arming refused afterwards.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stuck_gyro_in_the_air_terminates_as_px4_does() {
    let t0 = 30.0;
    let faults = planar_sim::sensors::Faults { gyro_stuck: Some(t0), ..Default::default() };
    let (mut rig, mut gcs) = from_sensors_taking_off(faults).await;
    let seen = records_until(&mut rig, &mut gcs, |s| s.last().is_some_and(|r| r.t >= t0 + 3.0)).await;
    let texts = gcs.snapshot().statustext;
    let before = seen.iter().rev().find(|r| r.t < t0).map(|r| r.x).expect("records before the fault");
    assert!((before[1] - 5.0).abs() < 0.5, "holding 5 m up before the fault: {before:?}");
    for want in ["Gyro #0 fail: STALE!", "Failsafe: no attitude, flight termination", "Flight termination"] {
        assert!(texts.iter().any(|t| t.starts_with(want)), "{want:?} not said: {texts:?}");
    }
    // the 100th equal sample at 100 Hz: one second after the fault, the motors are off
    let cut = seen.iter().find(|r| r.t > t0 && r.input.thrust == 0.0).map(|r| r.t).expect("the motors never stopped");
    assert!(cut > t0 + 0.9 && cut < t0 + 1.2, "motors off at {cut:.2} s");
    assert!(seen.iter().filter(|r| r.t > cut).all(|r| r.input.thrust == 0.0), "the motors came back");
    let refused = gcs.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await;
    assert_eq!(refused, Some(MavResult::MAV_RESULT_DENIED), "re-armed after termination");
    println!("gyro stuck at {t0} s: terminated at {cut:.2} s");
    drop(gcs);
    rig.stop().await;
}

/// A GNSS jump of 10 m while holding 5 m up, flown from sensors: the gate
/// rejects the fixes (said), the vehicle holds where it truly is; when
/// EKF2's timeout resets the position to GNSS, the hold moves with the
/// estimate, so the vehicle still does not move.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_gnss_jump_is_rejected_and_the_hold_does_not_move() {
    let t0 = 30.0;
    let faults = planar_sim::sensors::Faults { gps_jump: Some((t0, 10.0)), ..Default::default() };
    let (mut rig, mut gcs) = from_sensors_taking_off(faults).await;
    let seen = records_until(&mut rig, &mut gcs, |s| s.last().is_some_and(|r| r.t >= t0 + 25.0)).await;
    let texts = gcs.snapshot().statustext;
    let at = |t: f64| seen.iter().find(|r| r.t >= t).map(|r| r.x).unwrap_or_else(|| panic!("no record at {t}"));
    let before = at(t0);
    let worst = seen
        .iter()
        .filter(|r| r.t >= t0 && r.t <= t0 + 25.0)
        .map(|r| (r.x[0] - before[0]).hypot(r.x[1] - before[1]))
        .fold(0.0, f64::max);
    assert!((before[1] - 5.0).abs() < 0.5, "holding 5 m up before the jump: {before:?}");
    assert!(worst < 0.5, "the vehicle moved {worst:.2} m after the GNSS jump: {texts:?}");
    assert!(texts.iter().any(|t| t.contains("rejected")), "the gate said nothing: {texts:?}");
    assert!(texts.iter().any(|t| t.contains("reset position")), "no reset to GNSS: {texts:?}");
    println!("GNSS jump of 10 m at {t0} s: moved at most {worst:.3} m over 25 s");
    drop(gcs);
    rig.stop().await;
}
