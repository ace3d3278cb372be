//! The I/O shell of `planar-offboard run`: links, a wall-clock tick, the
//! .tlog, shutdown. Everything it decides comes from [`Vehicle`].

use crate::config::Config;
use crate::control::SolverKind;
use crate::vehicle::{Dest, Out, PeerId, Vehicle, VehicleConfig};
use mavlink::dialects::common::MavMessage;
use mavlink::MavHeader;
use planar_sim::link::{Incoming, Link, Peer};
use planar_sim::ned;
use planar_sim::wire::{encode, Address};
use planar_sim::Input;
use std::collections::HashMap;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::sync::{mpsc, oneshot, watch};

#[derive(Debug, Clone)]
pub struct DaemonOptions {
    pub config: Config,
    pub solver: SolverKind,
    pub vehicle: VehicleConfig,
    pub gcs: Vec<Address>,
    pub plant: Address,
    pub tlog: Option<PathBuf>,
    /// Parameters kept across restarts (`NAME = value` lines, written atomically).
    pub params: Option<PathBuf>,
    /// A mission loaded at start.
    pub mission: Option<crate::vehicle::mission_file::MissionFile>,
}

impl Default for DaemonOptions {
    fn default() -> Self {
        Self {
            config: Config::default(),
            solver: SolverKind::Exact,
            vehicle: VehicleConfig::default(),
            gcs: vec![Address::UdpIn("127.0.0.1:14550".into())],
            plant: Address::UdpOut("127.0.0.1:4560".into()),
            tlog: None,
            params: None,
            mission: None,
        }
    }
}

/// What the daemon tells its caller once its links are open.
#[derive(Debug, Clone)]
pub struct Ready {
    /// Local addresses of the GCS links (None for serial).
    pub gcs: Vec<Option<SocketAddr>>,
    pub plant: Option<SocketAddr>,
}

/// A .tlog: `[u64 big-endian µs since the epoch][raw frame]`, repeated.
struct Tlog {
    w: std::io::BufWriter<std::fs::File>,
}

impl Tlog {
    fn record(&mut self, bytes: &[u8]) {
        let us = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_micros() as u64).unwrap_or(0);
        let _ = self.w.write_all(&us.to_be_bytes());
        let _ = self.w.write_all(bytes);
    }
}

/// Where the vehicle's outputs go: the links, each with its own sequence
/// number, the ground-station peers numbered as the vehicle knows them, and
/// the .tlog, which records every frame sent and received.
struct Router {
    links: Vec<Link>,
    plant: usize,
    seqs: Vec<u8>,
    peers: HashMap<(usize, Peer), PeerId>,
    peer_list: Vec<(usize, Peer)>,
    tlog: Option<Tlog>,
    sysid: u8,
    compid: u8,
}

impl Router {
    fn new(links: Vec<Link>, plant: usize, tlog: Option<Tlog>, sysid: u8, compid: u8) -> Self {
        let seqs = vec![0; links.len()];
        Self { links, plant, seqs, peers: HashMap::new(), peer_list: Vec::new(), tlog, sysid, compid }
    }

    /// The vehicle's number for a ground-station peer (new peers get the next).
    fn peer_id(&mut self, link: usize, peer: Peer) -> PeerId {
        let list = &mut self.peer_list;
        *self.peers.entry((link, peer)).or_insert_with(|| {
            list.push((link, peer));
            list.len() - 1
        })
    }

    fn record(&mut self, bytes: &[u8]) {
        if bytes.is_empty() {
            return;
        }
        if let Some(t) = self.tlog.as_mut() {
            t.record(bytes);
        }
    }

    /// Send each output where it belongs. The plant learns where the vehicle
    /// is from its heartbeat, so HEARTBEATs to all ground stations go to the
    /// plant link too.
    async fn send(&mut self, outs: impl IntoIterator<Item = Out>) {
        for Out { dest, msg } in outs {
            let targets: Vec<(usize, Option<Peer>)> = match dest {
                Dest::Peer(id) => self.peer_list.get(id).map(|&(l, p)| vec![(l, Some(p))]).unwrap_or_default(),
                Dest::AllGcs => {
                    let mut t: Vec<(usize, Option<Peer>)> = (0..self.plant).map(|l| (l, None)).collect();
                    if matches!(msg, MavMessage::HEARTBEAT(_)) {
                        t.push((self.plant, None));
                    }
                    t
                }
                Dest::Plant => vec![(self.plant, None)],
            };
            for (l, p) in targets {
                self.seqs[l] = self.seqs[l].wrapping_add(1);
                let header =
                    MavHeader { system_id: self.sysid as u32, component_id: self.compid, sequence: self.seqs[l] };
                let bytes = encode(header, &msg);
                self.record(&bytes);
                self.links[l].send(p, &bytes).await;
            }
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self.tlog.as_mut() {
            Some(t) => t.w.flush(),
            None => Ok(()),
        }
    }
}

/// Run the daemon until `shutdown` turns true. On shutdown the plant gets a
/// zero-thrust setpoint first, then the .tlog is flushed.
pub async fn run(
    opts: DaemonOptions,
    mut shutdown: watch::Receiver<bool>,
    ready: Option<oneshot::Sender<Ready>>,
) -> anyhow::Result<()> {
    // Plant states have their own channel and are served first: a busy
    // ground station never delays a setpoint.
    let (tx, mut rx) = mpsc::channel::<Incoming>(4096);
    let (ptx, mut prx) = mpsc::channel::<Incoming>(64);
    let mut links = Vec::new();
    for (i, a) in opts.gcs.iter().enumerate() {
        links.push(Link::open(i, a, tx.clone()).await?);
    }
    let plant_index = links.len();
    links.push(Link::open_polling(plant_index, &opts.plant, ptx, planar_sim::link::plant_link_poll()).await?);
    drop(tx);
    if let Some(r) = ready {
        let _ = r.send(Ready {
            gcs: links[..plant_index].iter().map(|l| l.local_addr()).collect(),
            plant: links[plant_index].local_addr(),
        });
    }
    let tlog = match &opts.tlog {
        Some(p) => Some(Tlog {
            w: std::io::BufWriter::new(
                std::fs::File::create(p).map_err(|e| anyhow::anyhow!("cannot create tlog {}: {e}", p.display()))?,
            ),
        }),
        None => None,
    };
    let mut config = opts.config;
    if let Some(p) = &opts.params {
        if p.exists() {
            let text =
                std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("cannot read params {}: {e}", p.display()))?;
            crate::vehicle::params::apply_text(&text, &mut config)
                .map_err(|e| anyhow::anyhow!("params {}: {e}", p.display()))?;
            tracing::info!("parameters loaded from {}", p.display());
        }
    }
    let mut vehicle = Vehicle::new(config, opts.vehicle, opts.solver);
    if let Some(m) = &opts.mission {
        vehicle.load_mission(m).map_err(|e| anyhow::anyhow!("mission: {e}"))?;
        tracing::info!("mission loaded: {} items", m.items.len());
    }
    let mut router = Router::new(links, plant_index, tlog, opts.vehicle.sysid, opts.vehicle.compid);
    // Parameter changes are saved by their own task, off the control loop
    // (a write with fsync takes milliseconds); the latest text wins.
    let (params_writer, params_task) = match opts.params.clone() {
        Some(path) => {
            let (tx, mut rx) = mpsc::unbounded_channel::<String>();
            let task = tokio::spawn(async move {
                while let Some(mut text) = rx.recv().await {
                    while let Ok(newer) = rx.try_recv() {
                        text = newer;
                    }
                    let p = path.clone();
                    let r = tokio::task::spawn_blocking(move || write_atomically(&p, &text)).await;
                    if let Ok(Err(e)) = r {
                        tracing::error!("cannot save parameters to {}: {e}", path.display());
                    }
                }
            });
            (Some(tx), Some(task))
        }
        None => (None, None),
    };
    let start = Instant::now();
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_plant_time: u64 = 0;

    loop {
        tokio::select! {
            biased;
            _ = shutdown.changed() => break,
            inc = prx.recv() => {
                let Some(inc) = inc else { break };
                router.record(&inc.raw);
                if let MavMessage::ODOMETRY(o) = &inc.msg {
                    last_plant_time = o.time_usec;
                }
                let t0 = Instant::now();
                let outs = vehicle.on_plant(&inc.msg, start.elapsed().as_secs_f64());
                vehicle.set_step_time_us(t0.elapsed().as_secs_f64() * 1e6);
                router.send(outs).await;
            }
            _ = tick.tick() => {
                let outs = vehicle.tick(start.elapsed().as_secs_f64());
                router.send(outs).await;
            }
            inc = rx.recv() => {
                let Some(inc) = inc else { break };
                router.record(&inc.raw);
                let id = router.peer_id(inc.link, inc.peer);
                let outs = vehicle.on_gcs(id, &inc.header, &inc.msg, start.elapsed().as_secs_f64());
                router.send(outs).await;
            }
        }
        if let (Some(w), Some(text)) = (&params_writer, vehicle.take_changed_params()) {
            let _ = w.send(text);
        }
    }
    // The last parameter change is on disk before the daemon returns.
    drop(params_writer);
    if let Some(t) = params_task {
        let _ = t.await;
    }
    // Thrust to zero first.
    let zero = ned::actuator_controls(Input::ZERO, &opts.config.model, last_plant_time, false, opts.vehicle.lockstep);
    router.send([Out { dest: Dest::Plant, msg: MavMessage::HIL_ACTUATOR_CONTROLS(zero) }]).await;
    router.flush()?;
    tracing::info!("daemon stopped: thrust zeroed, logs flushed");
    Ok(())
}

/// Write `text` to `path` through a temporary file and a rename, so that a
/// crash never leaves a half-written file.
pub fn write_atomically(path: &std::path::Path, text: &str) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}
