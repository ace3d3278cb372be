//! `planar-offboard`: the daemon and its tools (thin CLI over the library).

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use planar_offboard::analysis::experiment::{self, Options, Scenario};
use planar_offboard::analysis::lyapunov::{scenario_exponents_with, Method};
use planar_offboard::config::Config;
use planar_offboard::control::SolverKind;
use planar_offboard::control::SwitchRule;
use planar_offboard::links::LinkSpec;
use planar_offboard::sim::cli::{init_logging, parse_pair};
use planar_offboard::sim::disturbance::{NoiseStd, Wind};
use planar_offboard::sim::emulator::shutdown_signal;
use planar_offboard::sim::wire::Address;
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "planar-offboard", version, about = "MAVLink offboard CLF-QP controller for a planar quadrotor")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run one of the paper's experiments and write CSV, plots and metrics.
    Experiment(ExperimentArgs),
    /// Lyapunov exponents of a scenario's closed loop (the paper's method and the spectrum).
    Lyapunov(LyapunovArgs),
    /// The daemon: ground stations on --gcs, the plant on --plant.
    Run(RunArgs),
    /// Emulator + daemon + a built-in ground station in one process: take off, fly the circle, land.
    Demo(DemoArgs),
    /// Monte Carlo shards: `montecarlo merge DIR...` joins them, `montecarlo report DIR` plots one.
    Montecarlo {
        #[command(subcommand)]
        cmd: MontecarloCmd,
    },
    /// Mission files: `mission check FILE` validates a QGC WPL 110 or .plan file and prints it.
    Mission {
        #[command(subcommand)]
        cmd: MissionCmd,
    },
}

#[derive(Subcommand)]
enum MontecarloCmd {
    /// Merge the shard directories of one run (`experiment montecarlo --shard K/N --out DIR`)
    /// into DIR: all flights' rows and the summary, with 95 % Clopper-Pearson intervals.
    Merge {
        /// Shard directories (each with flights.parquet and summary.json).
        #[arg(required = true, num_args = 1..)]
        dirs: Vec<PathBuf>,
        /// Where the merged flights.parquet and summary.json go.
        #[arg(long)]
        out: PathBuf,
        /// Print the summary as one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// The histograms (settle_time.png, peak_tilt.png) and the table of a merged run (or any shard).
    Report {
        dir: PathBuf,
        /// Where the PNGs go (default: DIR).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum MissionCmd {
    /// Validate a mission file and print it as a table.
    Check { file: PathBuf },
}

fn load_mission_file(path: &std::path::Path) -> Result<planar_offboard::vehicle::mission_file::MissionFile> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    planar_offboard::vehicle::mission_file::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

#[derive(Args)]
struct RunArgs {
    /// TOML config (gains, limits, model).
    #[arg(long)]
    config: Option<PathBuf>,
    /// PX4 SITL's instance (px4 -i): sysid i+1, the GCS link bound to 18570+i sending to
    /// 127.0.0.1:14550, the API link bound to 14580+i sending to 127.0.0.1:14540+i, the plant on
    /// 4560+i.
    #[arg(long, default_value = "0", value_parser = planar_offboard::links::parse_instance)]
    instance: u16,
    /// Ground-station link, in place of the instance's GCS link (repeatable; PX4's normal streams):
    /// udpin:HOST:PORT, udpout:HOST:PORT, udp:BIND_HOST:BIND_PORT:REMOTE_HOST:REMOTE_PORT,
    /// udp://[BIND_HOST]:BIND_PORT@REMOTE_HOST:REMOTE_PORT, serial:PATH:BAUD; options after commas:
    /// mode=normal|onboard, rate=BYTES_PER_S (serial: baud/20), radio_ctl=on|off.
    #[arg(long = "gcs", value_name = "LINK")]
    gcs: Vec<LinkSpec>,
    /// The API (offboard) link in place of the instance's (PX4's onboard streams: MAVSDK,
    /// MAVROS), in the forms of --gcs; `off` for none.
    #[arg(long, value_name = "LINK|off")]
    api: Option<String>,
    /// Plant link (default udpout:127.0.0.1:4560+instance).
    #[arg(long, value_name = "LINK")]
    plant: Option<Address>,
    /// MAVLink system id of the vehicle (default instance + 1).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=250))]
    sysid: Option<u8>,
    /// Record every frame sent and received as a .tlog.
    #[arg(long)]
    tlog: Option<PathBuf>,
    /// QP solver.
    #[arg(long, default_value = "exact")]
    solver: SolverKind,
    /// Offboard target stream loss timeout (s), PX4's COM_OF_LOSS_T
    /// (overrides the config's `vehicle.offboard_loss_timeout`, default 1).
    #[arg(long)]
    offboard_loss_timeout: Option<f64>,
    /// Keep MAVLink parameters across restarts in this file (loaded at start, saved on change).
    #[arg(long)]
    params: Option<PathBuf>,
    /// Load this mission (QGC WPL 110 or .plan; a .plan's geoFence too) at start.
    #[arg(long)]
    mission: Option<PathBuf>,
    /// Load the geofence of this .plan (its geoFence section) at start.
    #[arg(long, value_name = "FILE")]
    fence: Option<PathBuf>,
    /// MAVLink 2 signing on the GCS links: key file as PX4 stores it (32-byte key, 8-byte
    /// little-endian timestamp; mode 0600). With a key, unsigned frames other than HEARTBEAT and
    /// RADIO_STATUS are dropped; a missing file means off until a ground station's SETUP_SIGNING.
    #[arg(long, value_name = "FILE")]
    signing: Option<PathBuf>,
    /// MAVLink 2 signing on the plant link: its own key file (off by default).
    #[arg(long, value_name = "FILE")]
    plant_signing: Option<PathBuf>,
    /// Write ULog flight logs (PX4's .ulg: pyulog, PlotJuggler, Flight Review; docs/ULOG.md)
    /// under DIR, one per flight, DIR/YYYY-MM-DD/HH_MM_SS.ulg (UTC), from arm to disarm.
    #[arg(long, value_name = "DIR")]
    log_dir: Option<PathBuf>,
    /// With --log-dir: one log from the first plant state to stop instead (PX4's SDLOG_MODE 1).
    #[arg(long, requires = "log_dir")]
    log_from_start: bool,
    /// On PX4's simulator API, what is flown: auto (ODOMETRY when the simulator sends it, else the
    /// navigation filter on HIL_SENSOR and HIL_GPS), odometry, truth (HIL_STATE_QUATERNION), or
    /// sensors (the filter only; ground truth is logged, never flown).
    #[arg(long, default_value = "auto", value_name = "auto|odometry|truth|sensors")]
    nav: planar_offboard::vehicle::NavSource,
}

#[derive(Args)]
struct DemoArgs {
    /// Output directory (flight.tlog, flight.ulg, flight.csv, flight.png).
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Plant time per wall time in lockstep (0: as fast as lockstep allows).
    #[arg(long, default_value_t = 5.0)]
    speed: f64,
    #[arg(long)]
    config: Option<PathBuf>,
    /// Fly this mission (QGC WPL 110 or .plan) instead of the circle.
    #[arg(long)]
    mission: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct LyapunovArgs {
    scenario: Scenario,
    #[command(flatten)]
    common: CommonArgs,
    /// How the step map is differentiated.
    #[arg(long, default_value = "piecewise")]
    method: Method,
    /// Relative perturbation of the central differences (well below the
    /// tracking error, which is micrometres: see docs/LYAPUNOV.md).
    #[arg(long, default_value_t = 1e-9)]
    eps: f64,
    /// Repetitions of the run's window averaged over, after one that aligns
    /// the tangent vectors (0: the window once, finite-time exponents only).
    #[arg(long, default_value_t = 2)]
    repeats: usize,
    /// piecewise: the piece taken where the trajectory is on a QP row's
    /// switching surface (within the solver's tolerance).
    #[arg(long, value_enum, default_value = "in-use")]
    at_switch: SwitchRule,
    /// Print the result as one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct CommonArgs {
    /// TOML config (gains, limits, model); defaults documented in docs/PARAMETERS.md.
    #[arg(long)]
    config: Option<PathBuf>,
    /// QP solver for both levels.
    #[arg(long, default_value = "exact")]
    solver: SolverKind,
    /// The paper's literal choices (zero-force objective, step reference, no tilt limit).
    #[arg(long)]
    paper: bool,
    /// Constant wind force on the plant, FX,FY in N.
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
    wind: Option<[f64; 2]>,
    /// Gaussian noise on the measured state: S or P,THETA,V,OMEGA std devs
    /// (bare --noise: 0.01 m, 0.01 rad, 0.05 m/s, 0.05 rad/s).
    #[arg(long, num_args = 0..=1, default_missing_value = "0.01,0.01,0.05,0.05", value_parser = NoiseStd::parse)]
    noise: Option<NoiseStd>,
    /// Seed of the noise generator.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Circle speed (m/s).
    #[arg(long, default_value_t = 5.0)]
    speed: f64,
    /// The plant off the controller's model, as factors on its mass and
    /// inertia: `mass=1.3,inertia=0.7`.
    #[arg(long, value_name = "mass=F,inertia=F")]
    mismatch: Option<String>,
    /// The controller sees the state this late (s, whole steps; at most 1).
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    delay: f64,
    /// Each rotor's thrust follows its command with this time constant (s; at most 1).
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    motor_tau: f64,
    /// Do not tell the controller the delay and the rotor lag: keep its
    /// config's EST_DELAY, MOT_TAU and EST_*_NOISE (without it they are
    /// --delay, --motor-tau and --noise, as a user sets them for a vehicle,
    /// and a noisy plant's position CLF row is softened, CLF_SOFT_V).
    #[arg(long)]
    unmodelled: bool,
}

/// What `experiment` runs: a scenario, or the Monte Carlo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ExperimentName {
    /// (0,0) → (50,50) in 10 s.
    P2p,
    /// Circle of radius 10 m, three laps.
    Circle,
    /// Starts (0,0) and (5,5) on the same reference to (50,50).
    Converge,
    /// The p2p path and the circle with a fence across each.
    Fence,
    /// N flights to (0, 20) from random starts on random plants (mass,
    /// inertia ±30 %, delay 0–20 ms, rotor lag 0–30 ms, wind ≤ 1 N, noise
    /// on or off), on all cores.
    Montecarlo,
}

#[derive(Args)]
struct ExperimentArgs {
    scenario: ExperimentName,
    /// Monte Carlo: the number of flights.
    #[arg(long, default_value_t = 10_000)]
    n: usize,
    /// Monte Carlo: fly only part K of N of the flights (a contiguous index range) and write
    /// its rows (flights.parquet) and summary.json to --out, for `montecarlo merge`.
    #[arg(long, value_name = "K/N")]
    shard: Option<planar_offboard::analysis::shard::Shard>,
    /// Monte Carlo: fly from sensors (PX4 gazebo-classic's IMU, GNSS and baro models and the
    /// navigation filter) instead of a measured state.
    #[arg(long)]
    sensors: bool,
    #[command(flatten)]
    common: CommonArgs,
    /// Output directory.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Print the metrics as one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

impl CommonArgs {
    fn options(&self) -> Result<Options> {
        let config = Config::load_or_default(self.config.as_deref()).context("loading the config")?;
        anyhow::ensure!(self.speed.is_finite() && self.speed > 0.0, "--speed must be > 0");
        let realism = self.realism()?;
        anyhow::ensure!(
            self.unmodelled || (realism.delay <= 0.3 && realism.motor_tau <= 0.2),
            "the controller is told --delay and --motor-tau, and takes at most 0.3 s and 0.2 s (EST_DELAY, MOT_TAU); add --unmodelled to fly a plant beyond that"
        );
        Ok(Options {
            config,
            solver: self.solver,
            paper: self.paper,
            wind: Wind { force: self.wind.unwrap_or([0.0, 0.0]), ..Default::default() },
            noise: self.noise.unwrap_or_default(),
            seed: self.seed,
            circle_speed: self.speed,
            realism,
            unmodelled: self.unmodelled,
            ..Default::default()
        })
    }

    fn realism(&self) -> Result<planar_sim::realism::Realism> {
        let r = planar_sim::realism::Realism { delay: self.delay, motor_tau: self.motor_tau, ..Default::default() };
        let r = match &self.mismatch {
            Some(m) => r.with_mismatch(m)?,
            None => r,
        };
        r.validate()?;
        Ok(r)
    }
}

/// One thread for the daemon's tasks: a plant state and its setpoint then
/// never cross threads (a wake-up across threads costs more than the whole
/// control step), and lockstep runs as fast as the link allows.
fn runtime() -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread().enable_all().build()
}

/// Errors end the program with one line and exit code 2 (clap's usage
/// errors do the same), never a backtrace.
fn main() {
    if let Err(e) = real_main() {
        eprintln!("planar-offboard: {e:#}");
        std::process::exit(2);
    }
}

fn real_main() -> Result<()> {
    init_logging();
    let cli: Cli = planar_offboard::sim::cli::parse_or_exit("planar-offboard");
    match cli.cmd {
        Cmd::Experiment(a) => {
            let scenario = match a.scenario {
                ExperimentName::P2p => Scenario::P2p,
                ExperimentName::Circle => Scenario::Circle,
                ExperimentName::Converge => Scenario::Converge,
                ExperimentName::Fence => Scenario::Fence,
                ExperimentName::Montecarlo => return montecarlo(&a),
            };
            anyhow::ensure!(a.shard.is_none(), "--shard is for `experiment montecarlo` only");
            anyhow::ensure!(!a.sensors, "--sensors is for `experiment montecarlo` only");
            let opts = a.common.options()?;
            let bar = progress_bar(experiment::steps_for(scenario, &opts) as u64, a.json);
            let outcome = experiment::run(scenario, &opts, |done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            });
            bar.finish_and_clear();
            let files = planar_offboard::analysis::report::write_all(&outcome, &a.out)
                .map_err(|e| anyhow::anyhow!("writing results to {}: {e}", a.out.display()))?;
            if a.json {
                println!("{}", serde_json::to_string(&outcome.metrics)?);
            } else {
                print!("{}", planar_offboard::analysis::report::table(&outcome.metrics));
                for f in files {
                    println!("  wrote {}", f.display());
                }
            }
        }
        Cmd::Run(a) => {
            let config = Config::load_or_default(a.config.as_deref()).context("loading the config")?;
            let i = a.instance;
            let mut links = if a.gcs.is_empty() { vec![planar_offboard::links::gcs_link(i)] } else { a.gcs };
            match a.api.as_deref() {
                Some("off") => {}
                Some(l) => links.push(
                    l.parse::<LinkSpec>()
                        .map_err(|e| anyhow::anyhow!("--api: {e}"))?
                        .with_role(planar_offboard::links::Role::Api),
                ),
                None => links.push(planar_offboard::links::api_link(i)),
            }
            let mut opts = planar_offboard::daemon::DaemonOptions {
                config,
                solver: a.solver,
                gcs: links,
                instance: i,
                plant: a.plant.unwrap_or_else(|| planar_offboard::links::plant_link(i)),
                tlog: a.tlog,
                params: a.params,
                mission: a.mission.as_deref().map(load_mission_file).transpose()?,
                fence: match a.fence.as_deref() {
                    Some(f) => {
                        let file = load_mission_file(f)?;
                        anyhow::ensure!(!file.fence.is_empty(), "{}: no geoFence polygons or circles", f.display());
                        file.fence
                    }
                    None => Vec::new(),
                },
                signing: a.signing,
                plant_signing: a.plant_signing,
                log_dir: a.log_dir,
                log_from_start: a.log_from_start,
                ..Default::default()
            };
            opts.vehicle.sysid = a.sysid.unwrap_or(i as u8 + 1);
            opts.vehicle.nav = a.nav;
            if let Some(t) = a.offboard_loss_timeout {
                opts.config.vehicle.offboard_loss_timeout = t;
                opts.config.validate().context("--offboard-loss-timeout")?;
            }
            let rt = runtime()?;
            rt.block_on(async move {
                let (stop, stop_rx) = tokio::sync::watch::channel(false);
                let mut daemon = tokio::spawn(planar_offboard::daemon::run(opts, stop_rx, None));
                tokio::select! {
                    r = &mut daemon => return r?,
                    _ = shutdown_signal() => {}
                }
                tracing::info!("signal: zeroing thrust and flushing logs");
                let _ = stop.send(true);
                // the daemon zeroes thrust and flushes its log before it returns
                tokio::time::timeout(std::time::Duration::from_secs(5), daemon)
                    .await
                    .context("daemon did not stop")???;
                Ok::<(), anyhow::Error>(())
            })?;
        }
        Cmd::Demo(a) => {
            anyhow::ensure!(
                a.speed.is_finite() && a.speed >= 0.0,
                "--speed must be >= 0 (0: as fast as lockstep allows)"
            );
            let config = Config::load_or_default(a.config.as_deref()).context("loading the config")?;
            let opts = planar_offboard::demo::DemoOptions {
                out: a.out,
                speed: a.speed,
                daemon: planar_offboard::daemon::DaemonOptions { config, ..Default::default() },
                mission: a.mission.as_deref().map(load_mission_file).transpose()?,
                ..Default::default()
            };
            let bar = progress_bar(1000, a.json);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{spinner} [{bar:40}] {percent}% {msg}")
                    .expect("template")
                    .progress_chars("=> "),
            );
            let rt = runtime()?;
            let report = rt.block_on(planar_offboard::demo::demo(opts, |f, what| {
                bar.set_position((f * 1000.0) as u64);
                bar.set_message(what.to_string());
            }))?;
            bar.finish_and_clear();
            if a.json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                if let Some((r, n)) = report.mission_items_reached {
                    println!("demo: mission flight; lockstep over loopback UDP");
                    println!("  items reached                   {:>10}", format!("{r}/{n}"));
                } else {
                    println!(
                        "demo: takeoff, 3 laps of the r = 10 m circle at 5 m/s, landing; lockstep over loopback UDP"
                    );
                    println!("  RMS tracking error after lap 1  {:>10.4} mm", 1e3 * report.rms_tracking_error_m);
                    println!("  max tracking error after lap 1  {:>10.4} mm", 1e3 * report.max_tracking_error_m);
                }
                println!(
                    "  thrust min / max                {:>7.3} / {:.3} N",
                    report.thrust_min_n, report.thrust_max_n
                );
                println!("  max |torque|                    {:>10.4} N·m", report.torque_max_abs_nm);
                println!(
                    "  plant time / wall time          {:>7.1} / {:.1} s",
                    report.plant_time_s, report.wall_time_s
                );
                println!("  landed and disarmed             {:>10}", report.landed_and_disarmed);
                for f in &report.files {
                    println!("  wrote {f}");
                }
                println!("  {}", if report.passed { "PASSED" } else { "FAILED: outside tolerance" });
            }
            if !report.passed {
                std::process::exit(1);
            }
        }
        Cmd::Montecarlo { cmd: MontecarloCmd::Merge { dirs, out, json } } => montecarlo_merge(&dirs, &out, json)?,
        Cmd::Montecarlo { cmd: MontecarloCmd::Report { dir, out } } => montecarlo_report(&dir, out.as_deref())?,
        Cmd::Mission { cmd: MissionCmd::Check { file } } => {
            let m = load_mission_file(&file)?;
            let geo = planar_offboard::vehicle::mission_file::check(&m, &Default::default())
                .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
            print!("{}", planar_offboard::vehicle::mission_file::table(&m, &geo));
            if let Some(t) = planar_offboard::vehicle::mission_file::fence_table(&m, &geo)
                .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?
            {
                print!("{t}");
            }
            println!("{}: {} items, valid", file.display(), m.items.len());
        }
        Cmd::Lyapunov(a) => {
            anyhow::ensure!(a.eps.is_finite() && a.eps > 0.0, "--eps must be > 0");
            anyhow::ensure!(
                a.common.noise.is_none(),
                "Lyapunov exponents are of the noise-free closed loop: drop --noise"
            );
            let opts = a.common.options()?;
            anyhow::ensure!(
                opts.realism.is_ideal(),
                "Lyapunov exponents are of the model's closed loop: drop --mismatch, --delay and --motor-tau"
            );
            anyhow::ensure!(a.repeats <= 1000, "--repeats must be at most 1000");
            let e = scenario_exponents_with(a.scenario, &opts, a.method, a.eps, a.repeats, a.at_switch);
            if a.json {
                println!("{}", serde_json::to_string(&e)?);
            } else {
                println!(
                    "Lyapunov exponents of the {:?} closed loop ({} states: plant 6 + controller memory {})",
                    a.scenario,
                    e.dim,
                    e.dim - 6
                );
                println!(
                    "  method {:?}, perturbation {:e}, window {:.2} s ({} steps of {} s)",
                    a.method, a.eps, e.window_s, e.settings.steps, opts.dt
                );
                let fmt = |v: &[f64]| v.iter().map(|v| format!("{v:.3}")).collect::<Vec<_>>().join(", ");
                let ft = &e.finite_time;
                println!("  one window (finite-time, depends on the start vectors):");
                println!("    lambda_1 power iteration {:>9.4} 1/s   QR {:>9.4} 1/s", ft.lambda1_power, ft.spectrum[0]);
                if a.repeats > 0 {
                    println!("  the window repeated {} times after one that aligns the vectors:", a.repeats);
                    let rel = (e.lambda1_power - e.spectrum[0]).abs() / e.spectrum[0].abs().max(f64::MIN_POSITIVE);
                    println!(
                        "    lambda_1 power iteration {:>9.4} 1/s   QR {:>9.4} 1/s   (differ by {:.1}%)",
                        e.lambda1_power,
                        e.spectrum[0],
                        100.0 * rel
                    );
                }
                println!("  spectrum (QR): [{}]", fmt(&e.spectrum));
            }
        }
    }
    Ok(())
}

/// `experiment montecarlo`: fly (all flights, or the shard's), summarise,
/// write the rows (flights.parquet) and summary.json (last, marked
/// complete) and, for a whole run, flights.csv and the histograms; print
/// the table (or JSON) and the wall time.
fn montecarlo(a: &ExperimentArgs) -> Result<()> {
    use planar_offboard::analysis::{montecarlo as mc, report, shard};
    let c = &a.common;
    anyhow::ensure!(a.n > 0, "--n must be at least 1");
    anyhow::ensure!(
        c.mismatch.is_none() && c.delay == 0.0 && c.motor_tau == 0.0 && c.wind.is_none() && c.noise.is_none() && !c.paper,
        "montecarlo draws the plant, wind and noise itself: drop --mismatch, --delay, --motor-tau, --wind, --noise, --paper"
    );
    anyhow::ensure!(c.solver == SolverKind::Exact, "montecarlo flies the exact solver");
    let part = a.shard.unwrap_or(shard::Shard::ALL);
    part.check(a.n)?;
    let config = Config::load_or_default(c.config.as_deref()).context("loading the config")?;
    // before any flight: an --out that cannot be written fails at once
    shard::prepare_dir(&a.out).map_err(|e| anyhow::anyhow!("--out: {e}"))?;
    let b = mc::CaseBox { sensors: a.sensors, ..Default::default() };
    let range = part.range(a.n);
    let bar = progress_bar(range.len() as u64, a.json);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} [{bar:40}] {pos}/{len} flights ({eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let flights = mc::run_range(range.clone(), c.seed, &b, &config, &|| bar.inc(1));
    let wall = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let rows: Vec<mc::Row> = flights.iter().map(|f| mc::Row::of(*f, &config.model)).collect();
    let summary = mc::summarize_rows(&rows, c.seed, &b);
    let mut files = Vec::new();
    if a.shard.is_none() {
        files = report::write_montecarlo(&flights, &a.out)
            .map_err(|e| anyhow::anyhow!("writing results to {}: {e}", a.out.display()))?;
    }
    let bytes = shard::encode(&rows);
    let meta = shard::ShardMeta::new(c.seed, a.n, part, &config, &b, &bytes);
    files.extend(shard::write_shard(&a.out, &meta, &bytes, &summary)?);
    if a.json {
        let mut v = serde_json::to_value(&summary)?;
        v["wall_time_s"] = serde_json::json!(wall);
        v["threads"] = serde_json::json!(rayon::current_num_threads());
        v["shard"] = serde_json::to_value(&meta)?;
        println!("{v}");
    } else {
        if a.shard.is_some() {
            println!("shard {}/{}: flights {}..{} of {}", part.k, part.of, range.start, range.end, a.n);
        }
        print!("{}", report::montecarlo_table(&summary));
        println!("wall time          {wall:.2} s on {} threads", rayon::current_num_threads());
        for f in files {
            println!("  wrote {}", f.display());
        }
    }
    Ok(())
}

/// `montecarlo merge DIR... --out DIR`: read the shards (each complete,
/// its rows file whole), check they are one run and tile it, write the
/// merged rows and the summary recomputed from them.
fn montecarlo_merge(dirs: &[PathBuf], out: &std::path::Path, json: bool) -> Result<()> {
    use planar_offboard::analysis::{montecarlo as mc, report, shard};
    let same = |a: &std::path::Path, b: &std::path::Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if let Some(d) = dirs.iter().find(|d| same(d, out)) {
        anyhow::bail!("--out {} is one of the shards: merge into another directory", d.display());
    }
    let shards = dirs.iter().map(|d| shard::read_shard(d)).collect::<Result<Vec<_>, _>>()?;
    let count = shards.len();
    let (mut meta, rows) = shard::merge(shards)?;
    let summary = mc::summarize_rows(&rows, meta.seed, &meta.case_box);
    shard::prepare_dir(out).map_err(|e| anyhow::anyhow!("--out: {e}"))?;
    let bytes = shard::encode(&rows);
    meta.set_rows_file(&bytes);
    let files = shard::write_shard(out, &meta, &bytes, &summary)?;
    if json {
        let mut v = serde_json::to_value(&summary)?;
        v["shard"] = serde_json::to_value(&meta)?;
        v["shards_merged"] = serde_json::json!(count);
        println!("{v}");
    } else {
        println!("merged {count} shards: flights 0..{} (seed {}, config {})", meta.n, meta.seed, meta.config_hash);
        print!("{}", report::montecarlo_table(&summary));
        for f in files {
            println!("  wrote {}", f.display());
        }
    }
    Ok(())
}

/// `montecarlo report DIR`: the histograms and the table of a merged run.
fn montecarlo_report(dir: &std::path::Path, out: Option<&std::path::Path>) -> Result<()> {
    use planar_offboard::analysis::{montecarlo as mc, report, shard};
    let s = shard::read_shard(dir)?;
    let flights: Vec<mc::Flight> = s.rows.iter().map(|r| r.flight).collect();
    let out = out.unwrap_or(dir);
    let files = report::montecarlo_plots(&flights, out)
        .map_err(|e| anyhow::anyhow!("writing plots to {}: {e}", out.display()))?;
    let [start, end] = s.meta.range;
    if (start, end) != (0, s.meta.n) {
        println!("shard {}/{}: flights {start}..{end} of {}", s.meta.shard.k, s.meta.shard.of, s.meta.n);
    }
    print!("{}", report::montecarlo_table(&mc::summarize_rows(&s.rows, s.meta.seed, &s.meta.case_box)));
    for f in files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}

fn progress_bar(len: u64, hidden: bool) -> indicatif::ProgressBar {
    if hidden {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} [{bar:40}] {pos}/{len} steps ({eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar
}
