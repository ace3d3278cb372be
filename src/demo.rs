//! `planar-offboard demo`: the emulator and the daemon in one process over
//! real loopback UDP in lockstep; a built-in ground station arms, takes off,
//! flies the paper's circle with trajectory setpoints, and lands.

use crate::analysis::report::{flight_png, Series};
use crate::daemon::{run, DaemonOptions, Ready};
use crate::gcs::GcsClient;
use crate::reference::{Circle, RefPoint, Reference};
use crate::vehicle::Mode;
use mavlink::dialects::common::*;
use mavlink::MessageData;
use nalgebra::Vector2;
use planar_sim::emulator::{serve, EmulatorConfig, Pacing, Record};
use planar_sim::wire::Address;
use plotters::style::RGBColor;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::sync::{mpsc, oneshot, watch};

#[derive(Debug, Clone)]
pub struct DemoOptions {
    pub out: PathBuf,
    pub daemon: DaemonOptions,
    /// Plant time per wall time.
    pub speed: f64,
    pub laps: f64,
    pub takeoff_altitude: f64,
    /// Pass/fail: RMS tracking error after lap 1 (m).
    pub rms_tolerance: f64,
    /// Fly this mission instead of the circle.
    pub mission: Option<crate::vehicle::mission_file::MissionFile>,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            out: "out/demo".into(),
            daemon: DaemonOptions::default(),
            speed: 5.0,
            laps: 3.0,
            takeoff_altitude: 5.0,
            rms_tolerance: 0.01,
            mission: None,
        }
    }
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct DemoReport {
    pub rms_tracking_error_m: f64,
    pub max_tracking_error_m: f64,
    pub thrust_min_n: f64,
    pub thrust_max_n: f64,
    pub torque_max_abs_nm: f64,
    pub plant_time_s: f64,
    pub wall_time_s: f64,
    pub landed_and_disarmed: bool,
    /// With a mission: (items reached, items with a position or action to reach).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mission_items_reached: Option<(usize, usize)>,
    pub passed: bool,
    pub files: Vec<String>,
    /// The flight modes as the ground station heard them change: (plant
    /// time s, PX4 name), the PNG's mode lane.
    pub modes: Vec<(f64, String)>,
}

/// The demo circle: centre (0, takeoff + 10), radius 10, lowest point at
/// the takeoff point, 5 m/s, 3 s speed ramp, starting at plant time `t0`.
fn circle(takeoff: f64, t0: f64) -> Circle {
    Circle {
        center: Vector2::new(0.0, takeoff + 10.0),
        radius: 10.0,
        speed: 5.0,
        phase0: -std::f64::consts::FRAC_PI_2,
        ramp: 3.0,
        start: t0,
    }
}

/// Run the demo; `progress(fraction)` is called as the flight goes.
pub async fn demo(opts: DemoOptions, mut progress: impl FnMut(f64, &str)) -> anyhow::Result<DemoReport> {
    std::fs::create_dir_all(&opts.out)?;
    let wall0 = std::time::Instant::now();
    let (stop, stop_rx) = watch::channel(false);
    let (rec_tx, rec_rx) = mpsc::unbounded_channel::<Record>();
    let (etx, erx) = oneshot::channel();
    let emu = tokio::spawn(serve(
        EmulatorConfig::default(),
        Address::UdpIn("127.0.0.1:0".into()),
        Pacing::Lockstep { speed: opts.speed },
        stop_rx.clone(),
        Some(rec_tx),
        Some(etx),
    ));
    let plant = erx.await?.ok_or_else(|| anyhow::anyhow!("emulator has no address"))?;
    let mut dopts = opts.daemon.clone();
    dopts.gcs = vec![Address::UdpIn("127.0.0.1:0".into()).into()];
    dopts.plant = Address::UdpOut(plant.to_string());
    let tlog = opts.out.join("flight.tlog");
    dopts.tlog = Some(tlog.clone());
    // the flight's ULog beside the .tlog (arm to disarm; docs/ULOG.md)
    dopts.log_file = Some(opts.out.join("flight.ulg"));
    dopts.mission = opts.mission.clone();
    let (dtx, drx) = oneshot::channel::<Ready>();
    let daemon = tokio::spawn(run(dopts, stop_rx, Some(dtx)));
    let ready = drx.await?;
    let mut gcs = GcsClient::connect(ready.gcs[0].ok_or_else(|| anyhow::anyhow!("no GCS address"))?).await?;
    let mut plant = PlantClock { rx: rec_rx, records: Vec::new() };

    // Fly, then stop both tasks and collect what the plant recorded.
    let flight = match &opts.mission {
        Some(m) => {
            // Every item but DO_ commands and the final land gets an ITEM_REACHED.
            let expected = m
                .items
                .iter()
                .filter(|i| {
                    !matches!(
                        i.command,
                        MavCmd::MAV_CMD_DO_CHANGE_SPEED | MavCmd::MAV_CMD_DO_JUMP | MavCmd::MAV_CMD_NAV_LAND
                    )
                })
                .count();
            fly_mission(&mut gcs, m.items.len(), &mut progress).await.map(|(r, l)| Flight::Mission((r, expected, l)))
        }
        None => fly(&mut gcs, &opts, &mut plant, &mut progress).await.map(Flight::Circle),
    };
    let _ = stop.send(true);
    let _ = tokio::time::timeout(Duration::from_secs(5), emu).await;
    let _ = tokio::time::timeout(Duration::from_secs(5), daemon).await;
    plant.drain();
    let records = plant.records;
    // the mode from each heartbeat on, at the plant time last heard
    let heard = gcs.snapshot();
    let modes = modes_heard(&heard);
    let modes: Vec<(f64, &str)> = modes.iter().map(|(t, m)| (*t, *m)).collect();
    let wall = wall0.elapsed().as_secs_f64();
    match flight? {
        Flight::Mission((reached, expected, landed)) => {
            mission_report(&opts, &records, &modes, reached, expected, landed, wall, &tlog)
        }
        Flight::Circle((circle_start, landed)) => report(&opts, &records, &modes, circle_start, landed, wall, &tlog),
    }
}

/// The mode changes the ground station heard, in plant-time order: the
/// first heartbeat's mode, then each "Mode …" text (sent at the change; a
/// heartbeat, 1 Hz of wall time, can come after a later change's text).
fn modes_heard(h: &crate::gcs::Heard) -> Vec<(f64, &'static str)> {
    let named = |name: &str| Mode::ALL.into_iter().find(|m| m.name() == name);
    let first = h.heartbeat_modes.first().and_then(|&(ms, c)| Mode::from_custom_mode(c).map(|m| (ms, m)));
    let mut out: Vec<(f64, &'static str)> = Vec::new();
    for (ms, m) in first.into_iter().chain(h.mode_texts.iter().filter_map(|(ms, n)| named(n).map(|m| (*ms, m)))) {
        if out.last().is_none_or(|l| l.1 != m.name()) {
            out.push((ms as f64 * 1e-3, m.name()));
        }
    }
    out
}

/// Trajectory setpoints every this much plant time (20 Hz).
const SETPOINT_PERIOD: f64 = 0.05;

/// The plant's clock as the built-in ground station reads it: the
/// emulator's record of every step, in this process. Trajectory setpoints
/// are stamped with it, so that they are right at any lockstep speed (the
/// vehicle's telemetry streams run on the wall clock and, far faster than
/// real time, come seconds of plant time apart).
struct PlantClock {
    rx: mpsc::UnboundedReceiver<Record>,
    records: Vec<Record>,
}

impl PlantClock {
    fn drain(&mut self) {
        while let Ok(r) = self.rx.try_recv() {
            self.records.push(r);
        }
    }

    /// The plant time of the latest step, waiting for a step later than `after`.
    async fn next_after(&mut self, after: f64) -> Option<f64> {
        loop {
            self.drain();
            match self.records.last() {
                Some(r) if r.t > after => return Some(r.t),
                _ => self.records.push(self.rx.recv().await?),
            }
        }
    }
}

/// What a flight returns: the circle's start time, or the mission's items
/// reached and expected; and whether it ended landed and disarmed.
enum Flight {
    Circle((f64, bool)),
    Mission((usize, usize, bool)),
}

/// The ground station's side of the flight; returns the circle's start
/// (plant time) and whether it ended landed and disarmed.
async fn fly(
    gcs: &mut GcsClient,
    opts: &DemoOptions,
    plant: &mut PlantClock,
    progress: &mut impl FnMut(f64, &str),
) -> anyhow::Result<(f64, bool)> {
    let long = Duration::from_secs(30);
    anyhow::ensure!(
        gcs.wait_for(long, |h| h.heartbeat.is_some() && h.position.is_some()).await,
        "no vehicle heartbeat"
    );
    // Position at 50 Hz so that the ground station knows plant time well.
    let id = LOCAL_POSITION_NED_DATA::ID as f32;
    gcs.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [id, 20_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await;
    progress(0.0, "arming");
    let r = gcs.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await;
    anyhow::ensure!(r == Some(MavResult::MAV_RESULT_ACCEPTED), "arming refused: {r:?}");
    progress(0.02, "taking off");
    // NAV_TAKEOFF's param7 is AMSL, as QGroundControl sends it: home's AMSL (the
    // config's, at the altitude the vehicle armed) + the height
    let ground = gcs.position().map_or(0.0, |(_, alt, _)| alt);
    let amsl = opts.daemon.config.vehicle.home_alt + ground + opts.takeoff_altitude;
    let r = gcs.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, amsl as f32]).await;
    anyhow::ensure!(r == Some(MavResult::MAV_RESULT_ACCEPTED), "takeoff refused: {r:?}");
    let hold = crate::vehicle::Mode::Hold.custom_mode();
    let alt = opts.takeoff_altitude;
    anyhow::ensure!(
        gcs.wait_for(long, |h| {
            h.heartbeat.as_ref().is_some_and(|hb| hb.custom_mode == hold)
                && h.position.as_ref().is_some_and(|p| (-(p.z as f64) - alt).abs() < 0.1)
        })
        .await,
        "takeoff did not complete"
    );
    // Trajectory setpoints, one every 50 ms of plant time, stamped with the
    // plant's clock: first the hover point until OFFBOARD is accepted (the
    // command's round trip can take seconds of plant time far faster than
    // real time), then the circle, which starts 1 s after that.
    let stopped = || anyhow::anyhow!("the plant stopped");
    let f = |v: Vector2<f64>| [v.x as f32, v.y as f32];
    let mut t_now = plant.next_after(f64::NEG_INFINITY).await.ok_or_else(stopped)?;
    let bottom = circle(alt, 0.0).center - Vector2::new(0.0, circle(alt, 0.0).radius);
    for _ in 0..10 {
        let t_ms = (t_now * 1000.0).round();
        gcs.target_at(t_ms as u32, f(bottom), Some([0.0; 2]), Some([0.0; 2])).await;
        t_now = plant.next_after(t_now + SETPOINT_PERIOD - 1e-9).await.ok_or_else(stopped)?;
    }
    let res = gcs.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await;
    anyhow::ensure!(res == Some(MavResult::MAV_RESULT_ACCEPTED), "OFFBOARD refused: {res:?}");
    t_now = plant.next_after(t_now).await.ok_or_else(stopped)?;
    let t_start = (t_now * 1000.0).round() * 1e-3 + 1.0;
    let c = circle(alt, t_start);
    let reference = Reference::Circle(c);
    let t_end = c.time_of_laps(opts.laps);
    progress(0.1, "circle");
    loop {
        let t_ms = (t_now * 1000.0).round();
        let t = t_ms * 1e-3;
        if t > t_end {
            break;
        }
        let r: RefPoint = if t < t_start { RefPoint::still(bottom) } else { reference.at(t) };
        gcs.target_at(t_ms as u32, f(r.p), Some(f(r.v)), Some(f(r.a))).await;
        progress(0.1 + 0.8 * ((t - t_start).max(0.0) / (t_end - t_start)).min(1.0), "circle");
        t_now = plant.next_after(t + SETPOINT_PERIOD - 1e-9).await.ok_or_else(stopped)?;
    }
    progress(0.9, "landing");
    let r = gcs.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]).await;
    anyhow::ensure!(r == Some(MavResult::MAV_RESULT_ACCEPTED), "land refused: {r:?}");
    let landed = gcs
        .wait_for(Duration::from_secs(60), |h| {
            h.heartbeat.as_ref().is_some_and(|hb| !hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED))
        })
        .await;
    progress(1.0, "done");
    Ok((t_start, landed))
}

/// Arm, MISSION_START, and wait until the vehicle has landed and disarmed;
/// returns the number of MISSION_ITEM_REACHED heard and whether it landed.
async fn fly_mission(
    gcs: &mut GcsClient,
    items: usize,
    progress: &mut impl FnMut(f64, &str),
) -> anyhow::Result<(usize, bool)> {
    anyhow::ensure!(
        gcs.wait_for(Duration::from_secs(30), |h| h.heartbeat.is_some() && h.position.is_some()).await,
        "no vehicle heartbeat"
    );
    progress(0.0, "arming");
    let r = gcs.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await;
    anyhow::ensure!(r == Some(MavResult::MAV_RESULT_ACCEPTED), "arming refused: {r:?}");
    let r = gcs.command(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]).await;
    anyhow::ensure!(r == Some(MavResult::MAV_RESULT_ACCEPTED), "mission start refused: {r:?}");
    progress(0.1, "mission");
    let armed = |h: &crate::gcs::Heard| {
        h.heartbeat.as_ref().is_some_and(|hb| hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED))
    };
    anyhow::ensure!(gcs.wait_for(Duration::from_secs(5), armed).await, "no armed heartbeat");
    let landed = gcs
        .wait_for(Duration::from_secs(600), |h| {
            h.heartbeat.as_ref().is_some_and(|hb| !hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED))
        })
        .await;
    let reached = gcs.snapshot().count.get(&MISSION_ITEM_REACHED_DATA::ID).copied().unwrap_or(0);
    progress(1.0, &format!("{reached}/{items} items reached"));
    Ok((reached, landed))
}

#[allow(clippy::too_many_arguments)]
fn mission_report(
    opts: &DemoOptions,
    records: &[Record],
    modes: &[(f64, &str)],
    reached: usize,
    expected: usize,
    landed: bool,
    wall: f64,
    tlog: &Path,
) -> anyhow::Result<DemoReport> {
    // no reference on the wire for a mission: its speed instead of a tracking error
    let speed = ("speed (m/s)", records.iter().map(|r| (r.t, r.x[3].hypot(r.x[4]))).collect());
    let title = "demo: mission flight (lockstep over UDP)";
    let mut r = flight_report(opts, records, title, None, speed, modes, landed, wall, tlog)?;
    r.mission_items_reached = Some((reached, expected));
    r.passed = landed && reached >= expected;
    Ok(r)
}

/// What every demo flight reports: `flight.csv`, `flight.png` (the path
/// flown, over `reference` if given; against plant time `first` (the
/// tracking error, or what stands for it), thrust, torque and the mode),
/// the input extremes and the times; the tracking figures are NaN and
/// `passed` false until the caller sets them.
#[allow(clippy::too_many_arguments)]
fn flight_report(
    opts: &DemoOptions,
    records: &[Record],
    title: &str,
    reference: Option<Series>,
    first: (&str, Vec<(f64, f64)>),
    modes: &[(f64, &str)],
    landed: bool,
    wall: f64,
    tlog: &Path,
) -> anyhow::Result<DemoReport> {
    anyhow::ensure!(!records.is_empty(), "the plant recorded nothing");
    let csv = write_csv(&opts.out, records)?;
    let png = opts.out.join("flight.png");
    let blue = RGBColor(31, 119, 180);
    let path = Series { label: "flown", color: blue, points: records.iter().map(|r| (r.x[0], r.x[1])).collect() };
    let series: Vec<Series> = reference.into_iter().chain([path]).collect();
    let line = |label: &'static str, points: Vec<(f64, f64)>| vec![Series { label, color: blue, points }];
    let panels = [
        (first.0, line("vehicle", first.1)),
        ("thrust F (N)", line("thrust", records.iter().map(|r| (r.t, r.input.thrust)).collect())),
        ("torque M (N·m)", line("torque", records.iter().map(|r| (r.t, r.input.torque)).collect())),
    ];
    flight_png(&png, title, &series, &panels, modes).map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    let (fmin, fmax, mmax) = input_extremes(records);
    Ok(DemoReport {
        rms_tracking_error_m: f64::NAN,
        max_tracking_error_m: f64::NAN,
        thrust_min_n: fmin,
        thrust_max_n: fmax,
        torque_max_abs_nm: mmax,
        plant_time_s: records.last().map(|r| r.t).unwrap_or(0.0),
        wall_time_s: wall,
        landed_and_disarmed: landed,
        mission_items_reached: None,
        passed: false,
        modes: modes.iter().map(|(t, m)| (*t, m.to_string())).collect(),
        files: [tlog.to_path_buf(), tlog.with_extension("ulg"), csv, png]
            .iter()
            .map(|p| p.display().to_string())
            .collect(),
    })
}

/// Smallest and largest thrust and largest |torque| the plant received.
fn input_extremes(records: &[Record]) -> (f64, f64, f64) {
    records.iter().map(|r| r.input).fold((f64::INFINITY, f64::NEG_INFINITY, 0.0f64), |(a, b, c), u| {
        (a.min(u.thrust), b.max(u.thrust), c.max(u.torque.abs()))
    })
}

/// The plant's records as `DIR/flight.csv`.
fn write_csv(dir: &Path, records: &[Record]) -> anyhow::Result<PathBuf> {
    let csv = dir.join("flight.csv");
    let mut w = std::io::BufWriter::new(std::fs::File::create(&csv)?);
    writeln!(w, "{}", Record::CSV_HEADER)?;
    for r in records {
        writeln!(w, "{}", r.csv_line())?;
    }
    w.flush()?;
    Ok(csv)
}

#[allow(clippy::too_many_arguments)]
fn report(
    opts: &DemoOptions,
    records: &[Record],
    modes: &[(f64, &str)],
    t_start: f64,
    landed: bool,
    wall: f64,
    tlog: &Path,
) -> anyhow::Result<DemoReport> {
    anyhow::ensure!(!records.is_empty(), "the plant recorded nothing");
    let c = circle(opts.takeoff_altitude, t_start);
    let reference = Reference::Circle(c);
    let (t1, t3) = (c.time_of_laps(1.0), c.time_of_laps(opts.laps));
    let errs: Vec<f64> = records
        .iter()
        .filter(|r| r.t >= t1 && r.t <= t3)
        .map(|r| (Vector2::new(r.x[0], r.x[1]) - reference.at(r.t).p).norm())
        .collect();
    anyhow::ensure!(!errs.is_empty(), "the flight never completed lap 1");
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    let max = errs.iter().cloned().fold(0.0, f64::max);
    let refp = Series {
        label: "circle reference",
        color: RGBColor(0, 0, 0),
        points: (0..=400)
            .map(|k| reference.at(t_start + (t3 - t_start) * k as f64 / 400.0).p)
            .map(|p| (p.x, p.y))
            .collect(),
    };
    let title = "demo: takeoff, three laps of the circle, landing (lockstep over UDP)";
    // the tracking error while the circle is flown (mm)
    let err: Vec<(f64, f64)> = records
        .iter()
        .filter(|r| r.t >= t_start && r.t <= t3)
        .map(|r| (r.t, 1e3 * (Vector2::new(r.x[0], r.x[1]) - reference.at(r.t).p).norm()))
        .collect();
    let mut r =
        flight_report(opts, records, title, Some(refp), ("tracking error (mm)", err), modes, landed, wall, tlog)?;
    r.rms_tracking_error_m = rms;
    r.max_tracking_error_m = max;
    r.passed = rms <= opts.rms_tolerance && landed;
    Ok(r)
}
