//! `planar-sim`: the planar plant emulator on a MAVLink link (thin shell over
//! `planar_sim::emulator`).

use anyhow::{Context, Result};
use clap::Parser;
use planar_sim::cli::{init_logging, parse_pair};
use planar_sim::disturbance::{NoiseStd, Wind};
use planar_sim::emulator::{serve, shutdown_signal, EmulatorConfig, Pacing, Record};
use planar_sim::wire::Address;
use planar_sim::{PlanarParams, State};
use std::io::Write;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "planar-sim",
    version,
    about = "Planar quadrotor plant emulator speaking MAVLink (ODOMETRY out, HIL_ACTUATOR_CONTROLS in)"
)]
struct Cli {
    /// PX4 SITL's instance (px4 -i): the plant listens on 127.0.0.1:4560+i, where
    /// `planar-offboard run --instance i` sends.
    #[arg(long, default_value = "0", value_parser = planar_sim::cli::parse_instance)]
    instance: u16,
    /// Link (default udpin:127.0.0.1:4560+instance): udpin:HOST:PORT, udpout:HOST:PORT,
    /// udp:BIND_HOST:BIND_PORT:REMOTE_HOST:REMOTE_PORT or serial:PATH:BAUD.
    #[arg(long)]
    link: Option<Address>,
    /// Advance only when the setpoint for the last state has arrived (default).
    #[arg(long, conflicts_with = "realtime")]
    lockstep: bool,
    /// Step on the wall clock, holding the last setpoint.
    #[arg(long)]
    realtime: bool,
    /// In lockstep, pace plant time at this multiple of real time (0: as fast as the controller answers).
    #[arg(long, default_value_t = 0.0)]
    speed: f64,
    /// Step rate (Hz).
    #[arg(long, default_value_t = 100.0)]
    rate: f64,
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    x0: f64,
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    y0: f64,
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    theta0: f64,
    /// Constant wind force FX,FY (N).
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
    wind: Option<[f64; 2]>,
    /// Periodic gust along the wind: AMPLITUDE,PERIOD (N, s).
    #[arg(long, value_parser = parse_pair)]
    gust: Option<[f64; 2]>,
    /// Gaussian noise on the reported state: S or P,THETA,V,OMEGA std devs.
    #[arg(long, value_parser = NoiseStd::parse)]
    noise: Option<NoiseStd>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// TOML file whose [model] table sets the plant parameters.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write t,x,y,theta,vx,vy,omega,F,M,landed per step.
    #[arg(long)]
    log_csv: Option<PathBuf>,
    /// MAVLink 2 signing: key file as PX4 stores it (32-byte key, 8-byte little-endian
    /// timestamp), the daemon's `--plant-signing` file. Frames out are signed; unsigned ones
    /// in (but HEARTBEAT) are dropped.
    #[arg(long, value_name = "FILE")]
    signing: Option<PathBuf>,
    /// The plant's mass (kg), overriding the config's (a plant off the controller's model).
    #[arg(long, value_name = "KG", allow_hyphen_values = true)]
    mass: Option<f64>,
    /// The plant's pitch inertia (kg·m²), overriding the config's.
    #[arg(long, value_name = "KGM2", allow_hyphen_values = true)]
    inertia: Option<f64>,
    /// Report the state this late (s, in whole steps; at most 1).
    #[arg(long, value_name = "S", default_value_t = 0.0, allow_hyphen_values = true)]
    delay: f64,
    /// Each rotor's thrust follows its command with this first-order time constant (s; at most 1).
    #[arg(long, value_name = "S", default_value_t = 0.0, allow_hyphen_values = true)]
    motor_tau: f64,
    /// Speak PX4's simulator API, as Gazebo and jMAVSim do: listen on TCP 4560+instance (unless
    /// --link says otherwise), send HIL_SENSOR every step and HIL_GPS at 5 Hz through the sensor
    /// models of PX4's gazebo-classic (--sensor-noise), HIL_STATE_QUATERNION and ODOMETRY every
    /// step, and take per-motor HIL_ACTUATOR_CONTROLS through the config's [motors] (PX4's
    /// CA_ROTOR* layout; default two rotors).
    #[arg(long)]
    px4_api: bool,
    /// With --px4-api: send no ODOMETRY (the autopilot flies from HIL_STATE_QUATERNION).
    #[arg(long, requires = "px4_api")]
    no_odometry: bool,
    /// With --px4-api: the sensor models' noise, biases and drift times SCALE (default 1: PX4
    /// gazebo-classic's IMU, GPS at 5 Hz 0.12 s late, baro; docs/SIMULATORS.md). 0: the exact
    /// values, HIL_GPS at 10 Hz undelayed and the baro every step, as before issue 23.
    #[arg(long, value_name = "SCALE", value_parser = parse_scale, requires = "px4_api", allow_hyphen_values = true)]
    sensor_noise: Option<f64>,
    /// With --px4-api: the IMU without noise or bias (the exact specific force and rate).
    #[arg(long, requires = "px4_api")]
    no_imu_noise: bool,
    /// With --px4-api: send no HIL_GPS.
    #[arg(long, requires = "px4_api")]
    no_gps: bool,
    /// With --px4-api: no barometer in HIL_SENSOR (its fields_updated bits clear).
    #[arg(long, requires = "px4_api")]
    no_baro: bool,
    /// With --px4-api: the accuracy HIL_GPS claims, eph and epv (m): gazebo's std_xy, std_z
    /// (1 m) by default, though its fixes are good to about 1 cm; 0: the fixes' own σ. An
    /// autopilot (EKF2) fuses a fix as no better than it claims.
    #[arg(long, value_name = "METRES", value_parser = parse_accuracy, requires = "px4_api", allow_hyphen_values = true)]
    gps_accuracy: Option<f64>,
    /// With --px4-api: the seed of the sensors' noise (default: --seed).
    #[arg(long, value_name = "N", requires = "px4_api")]
    sensor_seed: Option<u64>,
    /// With --px4-api: the GNSS loses its fix from T0 for DUR s of plant time (HIL_GPS fix_type 1).
    #[arg(long, value_name = "T0:DUR", value_parser = parse_gps_loss, requires = "px4_api", allow_hyphen_values = true)]
    gps_loss: Option<(f64, f64)>,
    /// With --px4-api: the GNSS position jumps by METRES along the plane's x from T0 on, held.
    #[arg(long, value_name = "T0:METRES", value_parser = parse_gps_jump, requires = "px4_api", allow_hyphen_values = true)]
    gps_jump: Option<(f64, f64)>,
    /// With --px4-api: the gyro sticks at T0 (s of plant time): it reads its last value from then on.
    #[arg(long, value_name = "T0", value_parser = parse_t0, requires = "px4_api", allow_hyphen_values = true)]
    gyro_stuck: Option<f64>,
}

/// `--sensor-noise`: a finite scale >= 0.
fn parse_scale(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("`{s}`: expected a finite scale >= 0 (1: PX4's sensor noise, 0: none)")),
    }
}

/// `--gps-accuracy METRES`: a finite length >= 0.
fn parse_accuracy(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("`{s}`: expected metres >= 0 (0: the fixes' own σ)")),
    }
}

/// `--gyro-stuck T0`: a finite time >= 0 (s).
fn parse_t0(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("`{s}`: expected T0, a time >= 0 s of plant time")),
    }
}

/// `A:B` as two finite numbers.
fn parse_colon_pair(s: &str) -> Option<(f64, f64)> {
    let (a, b) = s.split_once(':')?;
    let (a, b) = (a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?);
    (a.is_finite() && b.is_finite()).then_some((a, b))
}

/// `--gps-loss T0:DUR`: T0 >= 0, DUR > 0 (s).
fn parse_gps_loss(s: &str) -> Result<(f64, f64), String> {
    match parse_colon_pair(s) {
        Some((t0, d)) if t0 >= 0.0 && d > 0.0 => Ok((t0, d)),
        _ => Err(format!("`{s}`: expected T0:DUR, seconds of plant time with T0 >= 0 and DUR > 0 (e.g. 10:5)")),
    }
}

/// `--gps-jump T0:METRES`: T0 >= 0 (s), any finite offset (m).
fn parse_gps_jump(s: &str) -> Result<(f64, f64), String> {
    match parse_colon_pair(s) {
        Some((t0, d)) if t0 >= 0.0 => Ok((t0, d)),
        _ => Err(format!("`{s}`: expected T0:METRES, T0 >= 0 s of plant time and a finite offset in m (e.g. 10:-20)")),
    }
}

#[derive(serde::Deserialize, Default)]
#[serde(default)]
struct ConfigFile {
    model: PlanarParams,
    /// The motors (`[motors]`: count, px, ct, thr_mdl_fac; the daemon reads the same table).
    motors: Option<planar_sim::motors::MotorLayout>,
}

/// Errors end the program with one line and exit code 2 (clap's usage
/// errors do the same), never a backtrace.
fn main() {
    // One thread: lockstep waits on the link, and a wake-up across threads
    // costs more than a plant step.
    let r = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(anyhow::Error::from)
        .and_then(|rt| rt.block_on(real_main()));
    if let Err(e) = r {
        eprintln!("planar-sim: {e:#}");
        std::process::exit(2);
    }
}

async fn real_main() -> Result<()> {
    init_logging();
    let cli: Cli = planar_sim::cli::parse_or_exit("planar-sim");
    let link = cli.link.clone().unwrap_or_else(|| {
        if cli.px4_api {
            planar_sim::wire::Address::TcpIn(format!("127.0.0.1:{}", 4560 + cli.instance))
        } else {
            planar_sim::cli::sim_link(cli.instance)
        }
    });
    anyhow::ensure!(cli.rate.is_finite() && cli.rate >= 1.0 && cli.rate <= 2000.0, "--rate must be in [1, 2000] Hz");
    anyhow::ensure!(cli.speed.is_finite() && cli.speed >= 0.0, "--speed must be >= 0");
    for (n, v) in [("--x0", cli.x0), ("--y0", cli.y0), ("--theta0", cli.theta0)] {
        anyhow::ensure!(v.is_finite(), "{n} must be finite");
    }
    let (params, motors) = match &cli.config {
        Some(p) => {
            let s = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            let c: ConfigFile = toml::from_str(&s).with_context(|| format!("parsing {}", p.display()))?;
            c.model.validate()?;
            (c.model, c.motors)
        }
        None => (PlanarParams::default(), None),
    };
    let mut params = params;
    if let Some(m) = cli.mass {
        params.mass = m;
    }
    if let Some(j) = cli.inertia {
        params.inertia = j;
    }
    params.validate().context("--mass / --inertia")?;
    let realism = planar_sim::realism::Realism { delay: cli.delay, motor_tau: cli.motor_tau, ..Default::default() };
    realism.validate()?;
    let signing = match &cli.signing {
        Some(p) => {
            let bytes = std::fs::read(p).with_context(|| format!("reading the signing key {}", p.display()))?;
            let key = planar_sim::signing::Key::from_file_bytes(&bytes)
                .with_context(|| format!("signing key {}", p.display()))?;
            Some(key.with_context(|| format!("signing key {}: all zero (signing off)", p.display()))?)
        }
        None => None,
    };
    let gust = cli.gust.unwrap_or([0.0, 0.0]);
    let cfg = EmulatorConfig {
        params,
        dt: 1.0 / cli.rate,
        x0: State::new(cli.x0, cli.y0, cli.theta0, 0.0, 0.0, 0.0),
        wind: Wind { force: cli.wind.unwrap_or([0.0, 0.0]), gust_amplitude: gust[0], gust_period: gust[1] },
        noise: cli.noise.unwrap_or_default(),
        seed: cli.seed,
        signing,
        delay: cli.delay,
        motor_tau: cli.motor_tau,
        px4: None,
        ..Default::default()
    };
    let mut cfg = cfg;
    if cli.px4_api {
        let layout = motors.unwrap_or_else(|| planar_sim::motors::MotorLayout::two_rotor(&cfg.params));
        // the plant is the layout's: its arm and per-rotor limit
        cfg.params = layout.model(&cfg.params).map_err(|e| anyhow::anyhow!("[motors]: {e}"))?;
        let mut sensors = planar_sim::sensors::SensorConfig::with_scale(cli.sensor_noise.unwrap_or(1.0));
        sensors.imu_noise = !cli.no_imu_noise;
        sensors.gps_enabled = !cli.no_gps;
        sensors.baro_enabled = !cli.no_baro;
        if let Some(a) = cli.gps_accuracy {
            (sensors.gps.eph, sensors.gps.epv) = (a, a);
        }
        sensors.faults =
            planar_sim::sensors::Faults { gps_loss: cli.gps_loss, gps_jump: cli.gps_jump, gyro_stuck: cli.gyro_stuck };
        sensors.validate()?;
        tracing::info!(
            "sensors: noise x{}{}{}{}",
            sensors.scale,
            if cli.no_imu_noise { ", IMU exact" } else { "" },
            if cli.no_gps { ", no GPS" } else { "" },
            if cli.no_baro { ", no baro" } else { "" }
        );
        cfg.px4 = Some(planar_sim::emulator::Px4Sim {
            layout,
            odometry: !cli.no_odometry,
            sensors,
            sensor_seed: cli.sensor_seed.unwrap_or(cli.seed),
            ..Default::default()
        });
    }
    let pacing = if cli.realtime { Pacing::RealTime } else { Pacing::Lockstep { speed: cli.speed } };
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let (rec_tx, mut rec_rx) = tokio::sync::mpsc::unbounded_channel::<Record>();
    let writer = cli.log_csv.clone().map(|path| {
        tokio::task::spawn_blocking(move || -> Result<()> {
            let mut w = std::io::BufWriter::new(
                std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
            );
            writeln!(w, "{}", Record::CSV_HEADER)?;
            // Drained every 20 ms rather than woken per record: a wake-up
            // per step (a futex and a context switch on the other core)
            // cost lockstep a third of its speed (297x against 421x, median
            // of 6 alternating runs of scripts/bench_lockstep.py).
            loop {
                loop {
                    match rec_rx.try_recv() {
                        Ok(r) => writeln!(w, "{}", r.csv_line())?,
                        Err(tokio::sync::mpsc::error::TryRecvError::Empty) => break,
                        Err(tokio::sync::mpsc::error::TryRecvError::Disconnected) => {
                            w.flush()?;
                            return Ok(());
                        }
                    }
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
        })
    });
    tracing::info!("planar-sim on {link}, {:?}, {} Hz", pacing, cli.rate);
    if !realism.is_ideal() || cli.mass.is_some() || cli.inertia.is_some() {
        tracing::info!(
            "plant: mass {} kg, inertia {} kg·m², delay {} s, rotor lag {} s",
            params.mass,
            params.inertia,
            cli.delay,
            cli.motor_tau
        );
    }
    let server = tokio::spawn(serve(cfg, link.clone(), pacing, stop_rx, cli.log_csv.as_ref().map(|_| rec_tx), None));
    tokio::select! {
        r = server => {
            r?.map_err(|e| match planar_sim::cli::port_taken("link", &link, cli.instance) {
                Some(line) if planar_sim::link::is_addr_in_use(&e) => anyhow::anyhow!(line),
                _ => e,
            })?;
        }
        _ = shutdown_signal() => { let _ = stop_tx.send(true); }
    }
    if let Some(w) = writer {
        // the sender was moved into serve(); it is dropped once serve returns
        let _ = tokio::time::timeout(std::time::Duration::from_secs(2), w).await;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_flags_parse_and_say_what_is_accepted() {
        assert_eq!(parse_scale("0"), Ok(0.0));
        assert_eq!(parse_scale("2.5"), Ok(2.5));
        for bad in ["-1", "nan", "inf", "x"] {
            assert!(parse_scale(bad).unwrap_err().contains("scale >= 0"), "{bad}");
        }
        assert_eq!(parse_accuracy("0"), Ok(0.0));
        for bad in ["-1", "nan", "x"] {
            assert!(parse_accuracy(bad).unwrap_err().contains("metres >= 0"), "{bad}");
        }
        assert_eq!(parse_gps_loss("10:5"), Ok((10.0, 5.0)));
        for bad in ["10", "10:0", "-1:5", "a:b", "1:2:3", "10,5"] {
            assert!(parse_gps_loss(bad).unwrap_err().contains("T0:DUR"), "{bad}");
        }
        assert_eq!(parse_gps_jump("3:-20"), Ok((3.0, -20.0)));
        assert!(parse_gps_jump("-3:20").unwrap_err().contains("T0:METRES"));
        assert!(parse_gps_jump("3:inf").is_err());
        assert_eq!(parse_t0("4"), Ok(4.0));
        assert!(parse_t0("-4").unwrap_err().contains("T0"));
    }
}
