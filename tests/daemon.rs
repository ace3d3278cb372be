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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_udp_reaches_the_target() {
    let mut rig =
        Rig::start(Pacing::Lockstep { speed: 0.0 }, EmulatorConfig::default(), DaemonOptions::default()).await;
    let mut gcs = GcsClient::connect(rig.gcs_addr).await.unwrap();
    let (ok, seen) = fly_to_10_5(&mut gcs, &mut rig.records, Duration::from_secs(30)).await;
    let last = seen.last().expect("plant ran");
    assert!(ok, "not within 5 cm for 1 s: last {:?} at t={}", last.x, last.t);
    // lockstep: plant time advanced in exact steps, one setpoint each
    assert!(seen.windows(2).all(|w| ((w[1].t - w[0].t) - 0.01).abs() < 1e-9));
    drop(gcs);
    rig.stop().await;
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
