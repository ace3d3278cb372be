//! The I/O shell of `planar-offboard run`: links, a wall-clock tick, the
//! .tlog, shutdown. Everything it decides comes from [`Vehicle`].

use crate::config::Config;
use crate::control::SolverKind;
use crate::links::LinkSpec;
use crate::ulog_writer::{Event, FlightLog, Record};
use crate::vehicle::{Dest, Out, PeerId, Vehicle, VehicleConfig};
use mavlink::dialects::common::MavMessage;
use mavlink::MavHeader;
use planar_sim::link::{signing_now, Incoming, Link, Peer};
use planar_sim::ned;
use planar_sim::signing::{self, Key, Signing, Verdict};
use planar_sim::wire::Address;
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
    /// The ground-station links: by default PX4 SITL's GCS and API links of
    /// `instance` ([`crate::links`]).
    pub gcs: Vec<LinkSpec>,
    pub plant: Address,
    /// PX4 SITL's instance number (its ports; errors name it).
    pub instance: u16,
    pub tlog: Option<PathBuf>,
    /// Parameters kept across restarts (`NAME = value` lines, written atomically).
    pub params: Option<PathBuf>,
    /// A mission loaded at start (with its `.plan` geofence, if any).
    pub mission: Option<crate::vehicle::mission_file::MissionFile>,
    /// A geofence loaded at start (`run --fence FILE`: a `.plan`'s geoFence).
    pub fence: Vec<crate::vehicle::mission::Item>,
    /// MAVLink 2 signing of the ground-station links: the key file (PX4's
    /// format, [`signing::KEY_FILE_LEN`] bytes). A file with a key turns
    /// signing on; a missing or all-zero one leaves it off until a
    /// SETUP_SIGNING sets a key.
    pub signing: Option<PathBuf>,
    /// MAVLink 2 signing of the plant link: its own key file.
    pub plant_signing: Option<PathBuf>,
    /// ULog flight logs (docs/ULOG.md): one file per flight under this
    /// directory, `YYYY-MM-DD/HH_MM_SS.ulg` as PX4 names them.
    pub log_dir: Option<PathBuf>,
    /// Log from start to stop rather than from arm to disarm (PX4's SDLOG_MODE 1 … 0).
    pub log_from_start: bool,
    /// One fixed file instead of `log_dir`'s names (the demo's `flight.ulg`).
    pub log_file: Option<PathBuf>,
}

impl Default for DaemonOptions {
    fn default() -> Self {
        Self {
            config: Config::default(),
            solver: SolverKind::Exact,
            vehicle: VehicleConfig::default(),
            gcs: vec![crate::links::gcs_link(0), crate::links::api_link(0)],
            plant: crate::links::plant_link(0),
            instance: 0,
            tlog: None,
            params: None,
            mission: None,
            fence: Vec::new(),
            signing: None,
            plant_signing: None,
            log_dir: None,
            log_from_start: false,
            log_file: None,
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
    /// Frames dropped by the signature check.
    dropped: u64,
    /// (ground-station link, bytes) of each frame sent since the vehicle
    /// was last told (its links' budgets count them).
    sent: Vec<(usize, usize)>,
    /// Signing of the ground-station links and of the plant link.
    gcs_keys: KeyStore,
    plant_keys: KeyStore,
}

impl Router {
    fn new(
        links: Vec<Link>,
        plant: usize,
        tlog: Option<Tlog>,
        (sysid, compid): (u8, u8),
        (gcs_keys, plant_keys): (KeyStore, KeyStore),
    ) -> Self {
        let seqs = vec![0; links.len()];
        Self {
            links,
            plant,
            seqs,
            peers: HashMap::new(),
            peer_list: Vec::new(),
            tlog,
            sysid,
            compid,
            dropped: 0,
            sent: Vec::new(),
            gcs_keys,
            plant_keys,
        }
    }

    /// Persist both signing timestamps (of the key stores that have a key).
    fn save_keys(&self) {
        for k in [&self.gcs_keys, &self.plant_keys] {
            if k.signing.enabled() {
                k.save();
            }
        }
    }

    fn keys(&mut self, link: usize) -> &mut KeyStore {
        if link == self.plant {
            &mut self.plant_keys
        } else {
            &mut self.gcs_keys
        }
    }

    /// Whether a frame from `link` gets in (the signature check); the frames
    /// that do are recorded in the .tlog, except SETUP_SIGNING (it holds the key).
    fn admit(&mut self, inc: &Incoming) -> Verdict {
        let verdict = self.keys(inc.link).signing.check(&inc.raw, signing_now());
        match verdict {
            Verdict::Drop(why) => {
                self.dropped += 1;
                if self.dropped.is_power_of_two() {
                    tracing::warn!(
                        "signing: dropped a frame from {}/{} on link {} ({why:?}; {} dropped so far)",
                        inc.header.system_id,
                        inc.header.component_id,
                        inc.link,
                        self.dropped
                    );
                }
            }
            _ if signing::is_setup_signing(&inc.msg) => {}
            _ => self.record(inc.raw.bytes()),
        }
        verdict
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
        self.send_answering(outs, None).await
    }

    /// [`Router::send`]; with `unknown_command`, the COMMAND_ACK for the
    /// stand-in ([`planar_sim::wire::UNKNOWN_COMMAND_STAND_IN`]) goes out with
    /// that real id instead.
    async fn send_answering(&mut self, outs: impl IntoIterator<Item = Out>, unknown_command: Option<u16>) {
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
                Dest::Link(l) if l < self.plant => vec![(l, None)],
                Dest::Link(_) => vec![],
                Dest::Plant => vec![(self.plant, None)],
            };
            let now = signing_now();
            for (l, p) in targets {
                self.seqs[l] = self.seqs[l].wrapping_add(1);
                let header =
                    MavHeader { system_id: self.sysid as u32, component_id: self.compid, sequence: self.seqs[l] };
                // the link index is the signature's link id
                let bytes = match (&msg, unknown_command) {
                    (MavMessage::COMMAND_ACK(a), Some(id))
                        if a.command == planar_sim::wire::UNKNOWN_COMMAND_STAND_IN =>
                    {
                        let signing = &mut self.keys(l).signing;
                        let mut raw = planar_sim::wire::raw_v2(header, &msg, signing.enabled());
                        planar_sim::wire::set_command_id(&mut raw, id);
                        signing.sign(&mut raw, l as u8, now);
                        raw.raw_bytes().to_vec()
                    }
                    _ => self.keys(l).signing.encode(header, &msg, l as u8, now),
                };
                self.record(&bytes);
                self.links[l].send(p, &bytes).await;
                if l != self.plant {
                    self.sent.push((l, bytes.len()));
                }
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

/// The signing state of a set of links and the key file it is kept in.
struct KeyStore {
    signing: Signing,
    /// The key file and the task that writes it (`None`: no `--signing`).
    file: Option<(PathBuf, mpsc::UnboundedSender<Vec<u8>>)>,
}

impl KeyStore {
    /// Signing from `path` (off when `None`, or when the file is missing or
    /// holds the all-zero key).
    fn open(path: Option<&PathBuf>, tasks: &mut Vec<tokio::task::JoinHandle<()>>) -> anyhow::Result<KeyStore> {
        let Some(path) = path else { return Ok(KeyStore { signing: Signing::new(None), file: None }) };
        let key = read_key_file(path)?;
        tracing::info!(
            "signing {} ({})",
            if key.is_some() { "on" } else { "off until a SETUP_SIGNING" },
            path.display()
        );
        let (tx, task) = spawn_saver(path.clone(), 0o600);
        tasks.push(task);
        Ok(KeyStore { signing: Signing::new(key), file: Some((path.clone(), tx)) })
    }

    /// Write the key and the current timestamp (the all-zero file when off),
    /// so that a restart never goes back in time.
    fn save(&self) {
        if let Some((_, tx)) = &self.file {
            let bytes = self.signing.key().map_or([0u8; signing::KEY_FILE_LEN], |k| k.to_file_bytes());
            let _ = tx.send(bytes.to_vec());
        }
    }
}

/// The key of a key file; `None` when it does not exist yet or holds the
/// all-zero key.
fn read_key_file(path: &std::path::Path) -> anyhow::Result<Option<Key>> {
    match std::fs::read(path) {
        Ok(bytes) => {
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                if let Ok(m) = std::fs::metadata(path) {
                    if m.permissions().mode() & 0o077 != 0 {
                        tracing::warn!("signing key {} is readable by others (chmod 600 it)", path.display());
                    }
                }
            }
            Key::from_file_bytes(&bytes).map_err(|e| anyhow::anyhow!("signing key {}: {e}", path.display()))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(anyhow::anyhow!("cannot read signing key {}: {e}", path.display())),
    }
}

/// A task that writes what it is sent to `path` (atomically, with `mode`),
/// off the control loop; when writes queue up the latest wins.
fn spawn_saver(path: PathBuf, mode: u32) -> (mpsc::UnboundedSender<Vec<u8>>, tokio::task::JoinHandle<()>) {
    let (tx, mut rx) = mpsc::unbounded_channel::<Vec<u8>>();
    let task = tokio::spawn(async move {
        while let Some(mut bytes) = rx.recv().await {
            while let Ok(newer) = rx.try_recv() {
                bytes = newer;
            }
            let p = path.clone();
            let r = tokio::task::spawn_blocking(move || write_atomically(&p, &bytes, mode)).await;
            if let Ok(Err(e)) = r {
                tracing::error!("cannot write {}: {e}", path.display());
            }
        }
    });
    (tx, task)
}

/// Where the ULog files go.
enum LogPlace {
    Dir(PathBuf),
    File(PathBuf),
}

/// The daemon's flight logging (docs/ULOG.md): when a file starts and
/// stops, what goes into it; the writing is [`FlightLog`]'s thread's.
struct Logging {
    log: FlightLog,
    place: LogPlace,
    from_start: bool,
    active: bool,
    /// Logging stopped for good (a file could not be written).
    failed: bool,
    last_t: Option<u64>,
    texts: crate::ulog::Texts,
    said: Vec<(u8, String)>,
    /// The configuration the file's parameters were last written from, and
    /// its [`Vehicle::config_generation`] (compared each step, not the whole).
    config: Config,
    config_generation: u64,
    sysid: u8,
    instance: u16,
}

impl Logging {
    fn new(opts: &DaemonOptions) -> anyhow::Result<Option<Logging>> {
        let place = match (&opts.log_file, &opts.log_dir) {
            (Some(f), _) => LogPlace::File(f.clone()),
            (None, Some(d)) => LogPlace::Dir(d.clone()),
            (None, None) => return Ok(None),
        };
        let log = FlightLog::spawn(crate::ulog_writer::QUEUE)
            .map_err(|e| anyhow::anyhow!("cannot start the log writer thread: {e}"))?;
        Ok(Some(Logging {
            log,
            place,
            from_start: opts.log_from_start,
            active: false,
            failed: false,
            last_t: None,
            texts: crate::ulog::Texts::default(),
            said: Vec::new(),
            config: opts.config,
            config_generation: u64::MAX,
            sysid: opts.vehicle.sysid,
            instance: opts.instance,
        }))
    }

    /// The STATUSTEXTs among outputs about to be sent.
    fn saw(&mut self, outs: &[Out]) {
        if !self.failed {
            self.texts.take(outs.iter().map(|o| &o.msg), &mut self.said);
        }
    }

    /// After each event: start a file (armed, or the first state with
    /// `from_start`), the step's snapshot if it is new, the texts said,
    /// changed parameters, stop at disarm; the writer's news as
    /// STATUSTEXTs to send.
    fn update(&mut self, v: &Vehicle) -> Vec<Out> {
        let mut outs = Vec::new();
        while let Some(e) = self.log.take_event() {
            outs.extend(self.event(e));
        }
        if self.failed {
            self.said.clear();
            return outs;
        }
        let Some(snap) = v.log_snapshot() else {
            self.said.clear();
            return outs;
        };
        if !self.active && (self.from_start || v.armed()) {
            let path = match &self.place {
                LogPlace::File(f) => f.clone(),
                LogPlace::Dir(d) => {
                    let now = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
                    crate::ulog_writer::new_path(d, now)
                }
            };
            tracing::info!("logging to {}", path.display());
            let meta = Box::new(crate::ulog::Meta::of(&v.config, self.sysid, self.instance));
            self.log.control(Record::Start { path, meta, t0: snap.time_usec });
            (self.config, self.config_generation) = (v.config, v.config_generation());
            self.active = true;
            self.last_t = None;
        }
        if !self.active {
            self.said.clear();
            return outs;
        }
        if self.last_t != Some(snap.time_usec) {
            self.last_t = Some(snap.time_usec);
            self.log.sample(&snap);
        }
        for (level, text) in self.said.drain(..) {
            self.log.control(Record::Text { level, t: snap.time_usec, text });
        }
        if v.config_generation() != self.config_generation {
            for i in 0..crate::vehicle::params::count() {
                let (was, now) = (crate::ulog::param_value(i, &self.config), crate::ulog::param_value(i, &v.config));
                if was != now {
                    self.log.control(Record::Param { name: crate::vehicle::params::name(i), value: now });
                }
            }
            (self.config, self.config_generation) = (v.config, v.config_generation());
        }
        if !self.from_start && !v.armed() {
            // the disarmed state, when a command (not a step) disarmed
            self.log.sample(&snap);
            self.log.control(Record::Stop);
            self.active = false;
        }
        outs
    }

    fn event(&mut self, e: Event) -> Vec<Out> {
        match e {
            Event::Closed { path, bytes, dropouts } => {
                tracing::info!(
                    "log {} closed: {bytes} bytes, {dropouts} dropouts ({} samples dropped so far)",
                    path.display(),
                    self.log.dropped
                );
                Vec::new()
            }
            Event::Failed(why) => {
                self.failed = true;
                self.active = false;
                tracing::error!("logging stopped: {why}");
                crate::vehicle::telemetry::statustext(
                    mavlink::dialects::common::MavSeverity::MAV_SEVERITY_ERROR,
                    &format!("Logging stopped: {why}"),
                    0xFFFF,
                )
                .into_iter()
                .map(|msg| Out { dest: Dest::AllGcs, msg })
                .collect()
            }
        }
    }

    /// The last file closed (fsync) and the thread joined.
    fn finish(&mut self) {
        for e in self.log.finish() {
            let _ = self.event(e);
        }
    }
}

/// How often the signing timestamp is saved (the spec asks for at least once a minute).
const KEY_SAVE_EVERY: Duration = Duration::from_secs(30);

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
    for (i, spec) in opts.gcs.iter().enumerate() {
        let what = format!("{} link", spec.role.name());
        links.push(
            Link::open(i, &spec.address, tx.clone())
                .await
                .map_err(|e| open_error(e, &what, &spec.address, opts.instance))?,
        );
    }
    let plant_index = links.len();
    links.push(
        Link::open_polling(plant_index, &opts.plant, ptx, planar_sim::link::plant_link_poll())
            .await
            .map_err(|e| open_error(e, "plant link", &opts.plant, opts.instance))?,
    );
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
    vehicle.set_links(opts.gcs.iter().map(LinkSpec::telemetry).collect());
    tracing::info!("instance {}, sysid {}, plant {}", opts.instance, opts.vehicle.sysid, opts.plant);
    for spec in &opts.gcs {
        tracing::info!("{spec}");
    }
    if let Some(m) = &opts.mission {
        vehicle.load_mission(m).map_err(|e| anyhow::anyhow!("mission: {e}"))?;
        tracing::info!("mission loaded: {} items", m.items.len());
    }
    if !opts.fence.is_empty() {
        vehicle
            .load_fence(opts.fence.clone())
            .map_err(|(i, e)| anyhow::anyhow!("geofence item {i}: refused: {e:?}"))?;
        tracing::info!("geofence loaded: {} regions", vehicle.fence().regions.len());
    }
    // Files (parameters, signing keys) are written by their own tasks, off
    // the control loop (a write with fsync takes milliseconds).
    let mut savers = Vec::new();
    let keys = (
        KeyStore::open(opts.signing.as_ref(), &mut savers)?,
        KeyStore::open(opts.plant_signing.as_ref(), &mut savers)?,
    );
    let mut router = Router::new(links, plant_index, tlog, (opts.vehicle.sysid, opts.vehicle.compid), keys);
    let params_writer = opts.params.clone().map(|path| {
        let (tx, task) = spawn_saver(path, 0o644);
        savers.push(task);
        tx
    });
    let mut logging = Logging::new(&opts)?;
    let mut last_key_save = Instant::now();
    let start = Instant::now();
    // the core has no clock: SYSTEM_TIME's UNIX time is wall time 0's plus the tick's
    vehicle.unix_time_at_start = SystemTime::now().duration_since(UNIX_EPOCH).ok().map(|d| d.as_secs_f64());
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_plant_time: u64 = 0;

    loop {
        tokio::select! {
            biased;
            _ = shutdown.changed() => break,
            inc = prx.recv() => {
                let Some(inc) = inc else { break };
                if !router.admit(&inc).accepted() {
                    continue;
                }
                match &inc.msg {
                    MavMessage::ODOMETRY(o) => last_plant_time = o.time_usec,
                    MavMessage::HIL_SENSOR(s) => last_plant_time = s.time_usec,
                    MavMessage::HIL_STATE_QUATERNION(h) => last_plant_time = h.time_usec,
                    _ => {}
                }
                let t0 = Instant::now();
                let outs = vehicle.on_plant(&inc.msg, start.elapsed().as_secs_f64());
                vehicle.set_step_time_us(t0.elapsed().as_secs_f64() * 1e6);
                if let Some(l) = logging.as_mut() {
                    l.saw(&outs);
                }
                router.send(outs).await;
            }
            _ = tick.tick() => {
                let outs = vehicle.tick(start.elapsed().as_secs_f64());
                if let Some(l) = logging.as_mut() {
                    l.saw(&outs);
                }
                router.send(outs).await;
                if last_key_save.elapsed() >= KEY_SAVE_EVERY {
                    last_key_save = Instant::now();
                    router.save_keys();
                }
            }
            inc = rx.recv() => {
                let Some(inc) = inc else { break };
                let verdict = router.admit(&inc);
                if !verdict.accepted() {
                    continue;
                }
                let id = router.peer_id(inc.link, inc.peer);
                vehicle.set_peer_link(id, inc.link);
                if let MavMessage::SETUP_SIGNING(m) = &inc.msg {
                    let outs = setup_signing(&mut router.gcs_keys, m, verdict, vehicle.armed(), opts.vehicle.sysid, id);
                    router.send(outs).await;
                    continue;
                }
                let outs = vehicle.on_gcs(id, &inc.header, &inc.msg, start.elapsed().as_secs_f64());
                if let Some(l) = logging.as_mut() {
                    l.saw(&outs);
                }
                router.send_answering(outs, inc.unknown_command).await;
                if vehicle.shutdown_requested() {
                    tracing::info!("PREFLIGHT_REBOOT_SHUTDOWN: shutting down");
                    break;
                }
            }
        }
        if let Some(l) = logging.as_mut() {
            let outs = l.update(&vehicle);
            if !outs.is_empty() {
                router.send(outs).await;
            }
        }
        let now = start.elapsed().as_secs_f64();
        for (l, n) in router.sent.drain(..) {
            vehicle.sent(l, n, now);
        }
        if let (Some(w), Some(text)) = (&params_writer, vehicle.take_changed_params()) {
            let _ = w.send(text.into_bytes());
        }
    }
    // The last parameter change and the signing timestamps are on disk
    // before the daemon returns.
    router.save_keys();
    // Thrust to zero first.
    let zero = ned::actuator_controls(Input::ZERO, &opts.config.model, last_plant_time, false, opts.vehicle.lockstep);
    router.send([Out { dest: Dest::Plant, msg: MavMessage::HIL_ACTUATOR_CONTROLS(zero) }]).await;
    drop(params_writer);
    for k in [&mut router.gcs_keys, &mut router.plant_keys] {
        k.file = None;
    }
    for t in savers {
        let _ = t.await;
    }
    if let Some(l) = logging.as_mut() {
        l.finish();
    }
    router.flush()?;
    tracing::info!("daemon stopped: thrust zeroed, logs flushed");
    Ok(())
}

/// A link that would not open, as one line: a taken port says who
/// usually holds it and the flag to use ([`crate::links::port_taken`]).
fn open_error(e: anyhow::Error, what: &str, address: &Address, instance: u16) -> anyhow::Error {
    match crate::links::port_taken(what, address, instance) {
        Some(line) if planar_sim::link::is_addr_in_use(&e) => anyhow::anyhow!(line),
        _ => anyhow::anyhow!("{what} {address}: {e:#}"),
    }
}

/// A SETUP_SIGNING from ground-station peer `peer` (already through the
/// signature check as `verdict`): applied and saved, or refused; either way
/// the peer is told in a STATUSTEXT (the message has no acknowledgement).
/// The key is never logged or echoed.
fn setup_signing(
    keys: &mut KeyStore,
    m: &mavlink::dialects::common::SETUP_SIGNING_DATA,
    verdict: Verdict,
    armed: bool,
    sysid: u8,
    peer: PeerId,
) -> Vec<Out> {
    use mavlink::dialects::common::MavSeverity;
    let (severity, text) = match keys.signing.setup(m, verdict, armed, sysid, keys.file.is_some()) {
        Ok(key) => {
            keys.save();
            let on = key.is_some();
            tracing::info!("signing {} by SETUP_SIGNING", if on { "key set" } else { "turned off" });
            (MavSeverity::MAV_SEVERITY_NOTICE, if on { "signing: key set" } else { "signing: off" }.to_string())
        }
        Err(e) => {
            tracing::warn!("{e}");
            (MavSeverity::MAV_SEVERITY_WARNING, e.to_string())
        }
    };
    crate::vehicle::telemetry::statustext(severity, &text, 0)
        .into_iter()
        .map(|msg| Out { dest: Dest::Peer(peer), msg })
        .collect()
}

/// Write `bytes` to `path` through a temporary file (created with `mode` on
/// Unix) and a rename, so that a crash never leaves a half-written file.
pub fn write_atomically(path: &std::path::Path, bytes: &[u8], mode: u32) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    {
        let mut o = std::fs::OpenOptions::new();
        o.write(true).create(true).truncate(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            o.mode(mode);
        }
        #[cfg(not(unix))]
        let _ = mode;
        let mut f = o.open(&tmp)?;
        #[cfg(unix)]
        {
            // an existing temporary file keeps its old mode: set it
            use std::os::unix::fs::PermissionsExt;
            f.set_permissions(std::fs::Permissions::from_mode(mode))?;
        }
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}
