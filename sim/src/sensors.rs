//! The sensor models of PX4's gazebo-classic simulators
//! (github.com/PX4/PX4-SITL_gazebo-classic at 807b67bb, what PX4's
//! `make px4_sitl gazebo-classic` runs), pure: the IMU of
//! `src/gazebo_imu_plugin.cpp`, the GPS of `src/gazebo_gps_plugin.cpp`, the
//! barometer of `src/gazebo_barometer_plugin.cpp` and the magnetometer of
//! `src/gazebo_magnetometer_plugin.cpp`, with the
//! parameters PX4's default `iris` model runs (`models/iris/iris.sdf.jinja`,
//! `models/gps/gps.sdf`), a global noise scale, per-sensor off switches and
//! faults (GNSS lost, GNSS jump, a stuck gyro).
//!
//! No I/O and no clocks: the plant time comes in (µs), and every draw comes
//! from seeded ChaCha8 generators (one stream per sensor, as
//! [`crate::disturbance`] seeds its noise), so a seed gives the same
//! readings bit for bit. With [`SensorConfig::ideal`] (scale 0, GPS at 10 Hz
//! undelayed, baro and magnetometer every step) the readings are the model's exact values,
//! the messages the emulator sent before issue 23.
//!
//! Frames: the IMU in the body's FRD axes (specific force m/s², rates
//! rad/s), as [`crate::px4sim`] sends them; the GPS in the plane's axes
//! (along the plane, across it, up; m and m/s), which the caller turns into
//! lat/lon. The plugins' horizontal noise is the same on both world axes,
//! so it is the same on any pair of horizontal axes.

use crate::model::State;
use crate::px4sim::{self, Origin};
use mavlink::dialects::common::{HilSensorUpdatedFlags, HIL_GPS_DATA, HIL_SENSOR_DATA};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::VecDeque;

/// The IMU of `src/gazebo_imu_plugin.cpp` (rotors_simulator heritage): per
/// axis white noise of a noise density, a Gauss–Markov bias and a turn-on
/// bias. Defaults: `include/gazebo_imu_plugin.h` lines 38–54 ("Default
/// values for use with IIM42653 IMU"), which PX4's iris runs since
/// PX4-SITL_gazebo-classic#1065 (70683dc7, March 2025) removed the iris
/// overrides (`models/iris/iris.sdf.jinja` lines 567–571 set only the link
/// and the topic).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuModel {
    /// rad/s/√Hz; default 0.0008726646 (gazebo_imu_plugin.h:39–40).
    pub gyro_noise_density: f64,
    /// rad/s²/√Hz; default 0.0 (gazebo_imu_plugin.h:41–42).
    pub gyro_random_walk: f64,
    /// s; default 1000.0 (gazebo_imu_plugin.h:43–44).
    pub gyro_bias_correlation_time: f64,
    /// rad/s; default 0.0 (gazebo_imu_plugin.h:45–46).
    pub gyro_turn_on_bias_sigma: f64,
    /// m/s²/√Hz; default 0.00637 (gazebo_imu_plugin.h:47–48).
    pub accel_noise_density: f64,
    /// m/s³/√Hz; default 0.0 (gazebo_imu_plugin.h:49–50).
    pub accel_random_walk: f64,
    /// s; default 300.0 (gazebo_imu_plugin.h:51–52).
    pub accel_bias_correlation_time: f64,
    /// m/s²; default 0.0 (gazebo_imu_plugin.h:53–54).
    pub accel_turn_on_bias_sigma: f64,
}

impl Default for ImuModel {
    fn default() -> Self {
        Self {
            gyro_noise_density: 0.0008726646,
            gyro_random_walk: 0.0,
            gyro_bias_correlation_time: 1000.0,
            gyro_turn_on_bias_sigma: 0.0,
            accel_noise_density: 0.00637,
            accel_random_walk: 0.0,
            accel_bias_correlation_time: 300.0,
            accel_turn_on_bias_sigma: 0.0,
        }
    }
}

impl ImuModel {
    /// The iris overrides PX4-SITL_gazebo-classic had before #1065 (the
    /// ADIS16448-like values of `models/iris/iris.sdf.jinja` at 506f10c4):
    /// a model with a bias random walk and a turn-on bias.
    pub const IRIS_BEFORE_2025: ImuModel = ImuModel {
        gyro_noise_density: 0.00018665,
        gyro_random_walk: 3.8785e-05,
        gyro_bias_correlation_time: 1000.0,
        gyro_turn_on_bias_sigma: 0.0087,
        accel_noise_density: 0.00186,
        accel_random_walk: 0.006,
        accel_bias_correlation_time: 300.0,
        accel_turn_on_bias_sigma: 0.196,
    };
}

/// The GPS of `src/gazebo_gps_plugin.cpp`. Defaults:
/// `include/gazebo_gps_plugin.h` lines 54–60 (the same values the iris's
/// `models/gps/gps.sdf` lines 81–87 set), the delay line 113 and the
/// correlation time line 129; eph/epv `src/gazebo_gps_plugin.cpp` lines
/// 309–312 (1 m, sent as 100 cm by `gazebo_mavlink_interface.cpp` 790–791).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsModel {
    /// Fixes sent per second; default 5 (`kDefaultUpdateRate`, h:54; the
    /// plugin element of gps.sdf sets none, so it calls SetUpdateRate(5)).
    pub rate_hz: f64,
    /// s; default 0.12 (`gps_delay_`, h:113). The fix sent is the oldest one
    /// measured less than this ago (cpp:347–367): at steps of dt that is
    /// the largest multiple of dt below the delay (0.11 s at 100 Hz).
    pub delay: f64,
    /// (m/s)/√Hz; default 2.0 (h:55).
    pub xy_random_walk: f64,
    /// (m/s)/√Hz; default 4.0 (h:56).
    pub z_random_walk: f64,
    /// m/√Hz; default 2.0e-4 (h:57).
    pub xy_noise_density: f64,
    /// m/√Hz; default 4.0e-4 (h:58).
    pub z_noise_density: f64,
    /// (m/s)/√Hz; default 0.2 (h:59).
    pub vxy_noise_density: f64,
    /// (m/s)/√Hz; default 0.4 (h:60).
    pub vz_noise_density: f64,
    /// s; default 60 (`gps_corellation_time_`, h:129).
    pub correlation_time: f64,
    /// The horizontal and vertical accuracy claimed (m); default 1.0 each
    /// (cpp:309–312). The fix claims at least the model's own 1σ error.
    pub eph: f64,
    pub epv: f64,
}

impl Default for GpsModel {
    fn default() -> Self {
        Self {
            rate_hz: 5.0,
            delay: 0.12,
            xy_random_walk: 2.0,
            z_random_walk: 4.0,
            xy_noise_density: 2.0e-4,
            z_noise_density: 4.0e-4,
            vxy_noise_density: 0.2,
            vz_noise_density: 0.4,
            correlation_time: 60.0,
            eph: 1.0,
            epv: 1.0,
        }
    }
}

/// The barometer of `src/gazebo_barometer_plugin.cpp`: 1 Pa RMS white
/// noise (cpp:182) and a linear drift of `drift_pa_per_sec` (cpp:183; iris
/// 0, `iris.sdf.jinja`:445), published when more than 1/rate has passed
/// since the last (cpp:139; iris `pubRate` 50, `iris.sdf.jinja`:443, the
/// plugin's DEFAULT_PUB_RATE h:67 too). The comparison is strict, so at
/// steps of dt it publishes every ⌊1/(rate·dt)⌋+1 steps (33.3 Hz at 100 Hz
/// steps, 41.7 Hz at Gazebo's 250 Hz).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroModel {
    /// None: every step (the ideal sensors).
    pub rate_hz: Option<f64>,
    /// Pa RMS; default 1.0.
    pub noise_pa: f64,
    /// Pa/s; default 0.0.
    pub drift_pa_per_sec: f64,
}

impl Default for BaroModel {
    fn default() -> Self {
        Self { rate_hz: Some(50.0), noise_pa: 1.0, drift_pa_per_sec: 0.0 }
    }
}

/// The magnetometer of `src/gazebo_magnetometer_plugin.cpp`: the IMU's
/// Gauss–Markov model (addNoise, lines 152–169) with the time since its
/// last publication as dt, published when more than 1/rate has passed
/// (line 180). Values: iris's (`iris.sdf.jinja` lines 433–440), the same
/// as the plugin's defaults (`include/gazebo_magnetometer_plugin.h` lines
/// 68–73). At 100 Hz steps the strict comparison publishes every other
/// step (50 Hz). The field itself is [`px4sim::MAG_NED`], not the plugin's
/// WMM table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagModel {
    /// None: every step (the ideal sensors); default 100 Hz (iris `pubRate`, line 435).
    pub rate_hz: Option<f64>,
    /// gauss/√Hz; default 0.0004 (line 436).
    pub noise_density: f64,
    /// gauss·√Hz as the plugin says (a bias random walk); default 6.4e-6 (line 437).
    pub random_walk: f64,
    /// s; default 600 (line 438).
    pub bias_correlation_time: f64,
}

impl Default for MagModel {
    fn default() -> Self {
        Self { rate_hz: Some(100.0), noise_density: 0.0004, random_walk: 6.4e-6, bias_correlation_time: 600.0 }
    }
}

/// Sensor faults, all in plant time (s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Faults {
    /// (t0, duration): fixes measured in [t0, t0 + duration) are no fix
    /// (HIL_GPS fix_type 1, no position, accuracy unknown).
    pub gps_loss: Option<(f64, f64)>,
    /// (t0, metres): fixes measured from t0 on are off by this much along
    /// the plane's +x, held.
    pub gps_jump: Option<(f64, f64)>,
    /// t0: from then on the gyro reads the last value it gave before t0.
    pub gyro_stuck: Option<f64>,
}

/// What the sensors are: PX4's gazebo-classic models by default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorConfig {
    /// Every noise, bias and drift amplitude is the model's times this
    /// (0: noise-free; the timing stays the model's).
    pub scale: f64,
    /// The IMU with its noise (off: the exact values; the IMU is still sent,
    /// it is PX4's lockstep clock).
    pub imu_noise: bool,
    /// Send HIL_GPS at all.
    pub gps_enabled: bool,
    /// Send the barometer's fields at all.
    pub baro_enabled: bool,
    pub imu: ImuModel,
    pub gps: GpsModel,
    pub baro: BaroModel,
    pub mag: MagModel,
    pub faults: Faults,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            scale: 1.0,
            imu_noise: true,
            gps_enabled: true,
            baro_enabled: true,
            imu: ImuModel::default(),
            gps: GpsModel::default(),
            baro: BaroModel::default(),
            mag: MagModel::default(),
            faults: Faults::default(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorConfigError {
    #[error("sensor `{0}` must be finite and >= 0 (got {1})")]
    Negative(&'static str, f64),
    #[error("sensor `{0}` must be finite and > 0 (got {1})")]
    NotPositive(&'static str, f64),
    #[error("the GPS correlation time must be >= 1 s: the plugin takes 1/τ off its bias every step (got {0})")]
    GpsCorrelation(f64),
}

impl SensorConfig {
    /// The sensors the emulator had before issue 23: exact values, HIL_GPS
    /// at 10 Hz undelayed claiming 0.5 m / 0.8 m, the baro every step.
    pub fn ideal() -> Self {
        Self {
            scale: 0.0,
            gps: GpsModel { rate_hz: 10.0, delay: 0.0, eph: 0.5, epv: 0.8, ..Default::default() },
            baro: BaroModel { rate_hz: None, ..Default::default() },
            mag: MagModel { rate_hz: None, ..Default::default() },
            ..Default::default()
        }
    }

    /// PX4's models at a noise `scale`; 0 gives [`SensorConfig::ideal`]
    /// (`planar-sim --sensor-noise`).
    pub fn with_scale(scale: f64) -> Self {
        if scale == 0.0 {
            Self::ideal()
        } else {
            Self { scale, ..Default::default() }
        }
    }

    pub fn validate(&self) -> Result<(), SensorConfigError> {
        let i = &self.imu;
        let g = &self.gps;
        let b = &self.baro;
        let f = &self.faults;
        let mut nonneg = vec![
            ("scale", self.scale),
            ("gyro_noise_density", i.gyro_noise_density),
            ("gyro_random_walk", i.gyro_random_walk),
            ("gyro_turn_on_bias_sigma", i.gyro_turn_on_bias_sigma),
            ("accel_noise_density", i.accel_noise_density),
            ("accel_random_walk", i.accel_random_walk),
            ("accel_turn_on_bias_sigma", i.accel_turn_on_bias_sigma),
            ("gps delay", g.delay),
            ("gps xy_random_walk", g.xy_random_walk),
            ("gps z_random_walk", g.z_random_walk),
            ("gps xy_noise_density", g.xy_noise_density),
            ("gps z_noise_density", g.z_noise_density),
            ("gps vxy_noise_density", g.vxy_noise_density),
            ("gps vz_noise_density", g.vz_noise_density),
            ("gps eph", g.eph),
            ("gps epv", g.epv),
            ("baro noise_pa", b.noise_pa),
            ("baro drift_pa_per_sec", b.drift_pa_per_sec.abs()),
            ("mag noise_density", self.mag.noise_density),
            ("mag random_walk", self.mag.random_walk),
        ];
        if let Some((t0, _)) = f.gps_loss {
            nonneg.push(("gps loss start", t0));
        }
        if let Some((t0, d)) = f.gps_jump {
            nonneg.push(("gps jump start", t0));
            if !d.is_finite() {
                return Err(SensorConfigError::Negative("gps jump", d));
            }
        }
        if let Some(t0) = f.gyro_stuck {
            nonneg.push(("gyro stuck start", t0));
        }
        for (n, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SensorConfigError::Negative(n, v));
            }
        }
        let mut pos = vec![
            ("gyro_bias_correlation_time", i.gyro_bias_correlation_time),
            ("accel_bias_correlation_time", i.accel_bias_correlation_time),
            ("gps rate_hz", g.rate_hz),
            ("mag bias_correlation_time", self.mag.bias_correlation_time),
        ];
        if let Some(r) = b.rate_hz {
            pos.push(("baro rate_hz", r));
        }
        if let Some(r) = self.mag.rate_hz {
            pos.push(("mag rate_hz", r));
        }
        if let Some((_, d)) = f.gps_loss {
            pos.push(("gps loss duration", d));
        }
        for (n, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(SensorConfigError::NotPositive(n, v));
            }
        }
        if !(g.correlation_time.is_finite() && g.correlation_time >= 1.0) {
            return Err(SensorConfigError::GpsCorrelation(g.correlation_time));
        }
        Ok(())
    }
}

/// One IMU reading, body FRD.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuReading {
    /// Specific force (m/s²).
    pub accel: [f64; 3],
    /// Angular rate (rad/s).
    pub gyro: [f64; 3],
}

/// One GPS fix as measured, in the plane's axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsSample {
    /// When it was measured (µs of plant time).
    pub time_usec: u64,
    /// False while the GNSS is lost: no fix.
    pub fix: bool,
    /// (along the plane, across it, up) from the origin (m).
    pub pos: [f64; 3],
    /// The same axes (m/s).
    pub vel: [f64; 3],
}

/// One barometer reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroReading {
    /// Absolute pressure (hPa).
    pub pressure_hpa: f64,
    /// Pressure altitude AMSL, with the noise's effect (m).
    pub pressure_alt: f64,
}

/// The plugins' state: biases, the GPS delay line, the baro's drift, the
/// generators.
#[derive(Debug, Clone)]
pub struct Sensors {
    cfg: SensorConfig,
    dt: f64,
    rng_imu: ChaCha8Rng,
    rng_gps: ChaCha8Rng,
    rng_baro: ChaCha8Rng,
    rng_mag: ChaCha8Rng,
    mag_bias: [f64; 3],
    last_mag_usec: u64,
    held_mag: Option<[f64; 3]>,
    gyro_bias: [f64; 3],
    accel_bias: [f64; 3],
    last_gyro: Option<[f64; 3]>,
    gps_bias: [f64; 3],
    gps_buffer: VecDeque<GpsSample>,
    next_gps_usec: u64,
    last_baro_usec: u64,
    baro_drift_pa: f64,
    held_baro: Option<BaroReading>,
}

/// The plugin's delay buffer's limit (`gps_buffer_size_max_`, gazebo_gps_plugin.h:114).
pub const GPS_BUFFER_MAX: usize = 1000;

fn usec(s: f64) -> u64 {
    (s * 1e6).round() as u64
}

impl Sensors {
    /// The sensors of steps of `dt` s, seeded; the turn-on biases are drawn
    /// here, once (gazebo_imu_plugin.cpp:173–180).
    pub fn new(cfg: SensorConfig, dt: f64, seed: u64) -> Self {
        let stream = |k: u64| {
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            r.set_stream(k);
            r
        };
        let mut s = Self {
            cfg,
            dt,
            rng_imu: stream(1),
            rng_gps: stream(2),
            rng_baro: stream(3),
            rng_mag: stream(4),
            mag_bias: [0.0; 3],
            last_mag_usec: 0,
            held_mag: None,
            gyro_bias: [0.0; 3],
            accel_bias: [0.0; 3],
            last_gyro: None,
            gps_bias: [0.0; 3],
            gps_buffer: VecDeque::with_capacity(GPS_BUFFER_MAX + 1),
            next_gps_usec: 0,
            last_baro_usec: 0,
            baro_drift_pa: 0.0,
            held_baro: None,
        };
        let k = s.imu_scale();
        if k > 0.0 {
            let (sg, sa) = (k * cfg.imu.gyro_turn_on_bias_sigma, k * cfg.imu.accel_turn_on_bias_sigma);
            for i in 0..3 {
                s.gyro_bias[i] = sg * s.normal_imu();
                s.accel_bias[i] = sa * s.normal_imu();
            }
        }
        s
    }

    pub fn config(&self) -> &SensorConfig {
        &self.cfg
    }

    /// The biases now (gyro rad/s, accel m/s²), body FRD.
    pub fn imu_bias(&self) -> ([f64; 3], [f64; 3]) {
        (self.gyro_bias, self.accel_bias)
    }

    /// The GPS position bias now (along, across, up; m).
    pub fn gps_bias(&self) -> [f64; 3] {
        self.gps_bias
    }

    fn imu_scale(&self) -> f64 {
        if self.cfg.imu_noise {
            self.cfg.scale
        } else {
            0.0
        }
    }

    fn normal_imu(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng_imu)
    }

    /// The IMU at `t_usec` for the true specific force and rate (body FRD):
    /// gazebo_imu_plugin.cpp's addNoise (lines 187–237) with its dt the step:
    /// per axis `b ← φ b + σ_b,d n`, `y = x + b + σ_d n`, where
    /// `σ_d = density / √dt`, `φ = e^(−dt/τ)` and
    /// `σ_b,d = √(−σ_b² τ/2 (e^(−2dt/τ) − 1))` (Maybeck 4-114), gyro
    /// first. A stuck gyro reads the last value it gave before its t0.
    pub fn imu(&mut self, t_usec: u64, accel: [f64; 3], gyro: [f64; 3]) -> ImuReading {
        let k = self.imu_scale();
        let (mut a, mut g) = (accel, gyro);
        if k > 0.0 {
            let m = self.cfg.imu;
            let dt = self.dt;
            let gm = |density: f64, walk: f64, tau: f64| {
                let sd = k * density / dt.sqrt();
                let sb = k * walk;
                let sbd = (-sb * sb * tau / 2.0 * ((-2.0 * dt / tau).exp() - 1.0)).sqrt();
                (sd, sbd, (-dt / tau).exp())
            };
            let (sd, sbd, phi) = gm(m.gyro_noise_density, m.gyro_random_walk, m.gyro_bias_correlation_time);
            for (i, gi) in g.iter_mut().enumerate() {
                self.gyro_bias[i] = phi * self.gyro_bias[i] + sbd * self.normal_imu();
                *gi += self.gyro_bias[i] + sd * self.normal_imu();
            }
            let (sd, sbd, phi) = gm(m.accel_noise_density, m.accel_random_walk, m.accel_bias_correlation_time);
            for (i, ai) in a.iter_mut().enumerate() {
                self.accel_bias[i] = phi * self.accel_bias[i] + sbd * self.normal_imu();
                *ai += self.accel_bias[i] + sd * self.normal_imu();
            }
        }
        if let Some(t0) = self.cfg.faults.gyro_stuck {
            if t_usec >= usec(t0) {
                g = *self.last_gyro.get_or_insert(g);
            } else {
                self.last_gyro = Some(g);
            }
        }
        ImuReading { accel: a, gyro: g }
    }

    /// Measure the GPS at `t_usec` (every step, as the plugin's
    /// OnWorldUpdate, lines 223–329) for the true position and velocity
    /// (along, across, up); the fix to send now when one is due
    /// ([`GpsModel::rate_hz`]), through the delay line (OnSensorUpdate,
    /// lines 331–371). The first fix goes at t = 0 (nothing older is
    /// buffered yet, as on the plugin's first send).
    ///
    /// Per axis and step: `n = density √dt ν`, `w = walk √dt ν`,
    /// `b ← b + w dt − b/τ` (the plugin's line 286: `b/τ` without a dt, so
    /// the bias's spread depends on the step), position `p + n + b`
    /// (altitude `p − n + b`, line 307), velocity `v + n_v` (up `v − n_v`).
    pub fn gps(&mut self, t_usec: u64, pos: [f64; 3], vel: [f64; 3]) -> Option<GpsSample> {
        if !self.cfg.gps_enabled {
            return None;
        }
        let m = self.cfg.gps;
        let k = self.cfg.scale;
        let mut p = pos;
        let mut v = vel;
        if k > 0.0 {
            let sq = self.dt.sqrt();
            let mut nu = [0.0; 9];
            for x in nu.iter_mut() {
                *x = StandardNormal.sample(&mut self.rng_gps);
            }
            let np = [m.xy_noise_density, m.xy_noise_density, m.z_noise_density].map(|d| k * d * sq);
            let nv = [m.vxy_noise_density, m.vxy_noise_density, m.vz_noise_density].map(|d| k * d * sq);
            let nw = [m.xy_random_walk, m.xy_random_walk, m.z_random_walk].map(|d| k * d * sq);
            for i in 0..3 {
                let b = self.gps_bias[i];
                self.gps_bias[i] = b + nw[i] * nu[6 + i] * self.dt - b / m.correlation_time;
            }
            for i in 0..2 {
                p[i] += np[i] * nu[i] + self.gps_bias[i];
                v[i] += nv[i] * nu[3 + i];
            }
            p[2] += -np[2] * nu[2] + self.gps_bias[2];
            v[2] -= nv[2] * nu[5];
        }
        if let Some((t0, d)) = self.cfg.faults.gps_jump {
            if t_usec >= usec(t0) {
                p[0] += d;
            }
        }
        let fix = match self.cfg.faults.gps_loss {
            Some((t0, dur)) => !(t_usec >= usec(t0) && t_usec < usec(t0 + dur)),
            None => true,
        };
        let sample = GpsSample { time_usec: t_usec, fix, pos: p, vel: v };
        let delay = usec(m.delay);
        if delay > 0 {
            self.gps_buffer.push_back(sample);
        }
        if t_usec < self.next_gps_usec {
            // the plugin pops only when it sends; keep the line bounded
            while self.gps_buffer.len() > GPS_BUFFER_MAX {
                self.gps_buffer.pop_front();
            }
            return None;
        }
        self.next_gps_usec = t_usec + usec(1.0 / m.rate_hz).max(1);
        if delay == 0 {
            return Some(sample);
        }
        while let Some(front) = self.gps_buffer.front() {
            if t_usec - front.time_usec >= delay || self.gps_buffer.len() > GPS_BUFFER_MAX {
                self.gps_buffer.pop_front();
            } else {
                break;
            }
        }
        self.gps_buffer.front().copied()
    }

    /// The accuracy a fix claims (m): the model's eph/epv, or its own 1σ
    /// error when that is larger (noise `d √dt`, and the bias's stationary
    /// spread `w √dt dt / √(1 − (1 − 1/τ)²)`, both times the scale).
    pub fn eph_epv(&self) -> (f64, f64) {
        let m = self.cfg.gps;
        let k = self.cfg.scale;
        let dt = self.dt;
        let phi = 1.0 - 1.0 / m.correlation_time;
        let sigma = |d: f64, w: f64| k * (d * d * dt + w * w * dt * dt * dt / (1.0 - phi * phi)).sqrt();
        (m.eph.max(sigma(m.xy_noise_density, m.xy_random_walk)), m.epv.max(sigma(m.z_noise_density, m.z_random_walk)))
    }

    /// The barometer at `t_usec` for the true altitude AMSL (m) under
    /// `gravity` (m/s²), when it publishes (see [`BaroModel`]): the ISA
    /// pressure of [`px4sim::pressure_hpa`] plus the noise and drift in Pa,
    /// and the pressure altitude less their effect,
    /// `alt − (noise + drift)/(g ρ)` with ρ the ISA density
    /// (gazebo_barometer_plugin.cpp:182–197). The plugin's Box–Muller is
    /// fed normal rather than uniform variates (lines 164–166), which gives
    /// a noise of mean −0.085 Pa and RMS 1.009 Pa; this one is Gaussian,
    /// 1 Pa RMS, as the plugin's comment says.
    pub fn baro(&mut self, t_usec: u64, alt_amsl: f64, gravity: f64) -> Option<BaroReading> {
        if !self.cfg.baro_enabled {
            return None;
        }
        let truth = px4sim::pressure_hpa(alt_amsl);
        let dt = match self.cfg.baro.rate_hz {
            None => self.dt,
            Some(rate) => {
                // in µs, so that a step of exactly 1/rate is not more than it
                let since = t_usec.saturating_sub(self.last_baro_usec) as f64;
                if since <= 1e6 / rate {
                    return None;
                }
                since * 1e-6
            }
        };
        self.last_baro_usec = t_usec;
        let k = self.cfg.scale;
        if k == 0.0 {
            return Some(BaroReading { pressure_hpa: truth, pressure_alt: alt_amsl });
        }
        let n: f64 = StandardNormal.sample(&mut self.rng_baro);
        let noise = k * self.cfg.baro.noise_pa * n;
        self.baro_drift_pa += k * self.cfg.baro.drift_pa_per_sec * dt;
        let err = noise + self.baro_drift_pa;
        let temperature = 288.15 - 0.0065 * alt_amsl;
        let density = 1.225 / (288.15 / temperature).powf(4.256);
        Some(BaroReading { pressure_hpa: truth + err * 0.01, pressure_alt: alt_amsl - err / (gravity * density) })
    }

    /// The magnetometer at `t_usec` for the true field in the body (gauss),
    /// when it publishes (see [`MagModel`]).
    pub fn mag(&mut self, t_usec: u64, field: [f64; 3]) -> Option<[f64; 3]> {
        let m = self.cfg.mag;
        let dt = match m.rate_hz {
            None => self.dt,
            Some(rate) => {
                let since = t_usec.saturating_sub(self.last_mag_usec) as f64;
                if since <= 1e6 / rate {
                    return None;
                }
                since * 1e-6
            }
        };
        self.last_mag_usec = t_usec;
        let k = self.cfg.scale;
        if k == 0.0 {
            return Some(field);
        }
        let tau = m.bias_correlation_time;
        let sd = k * m.noise_density / dt.sqrt();
        let sb = k * m.random_walk;
        let sbd = (-sb * sb * tau / 2.0 * ((-2.0 * dt / tau).exp() - 1.0)).sqrt();
        let phi = (-dt / tau).exp();
        let mut y = field;
        for (i, yi) in y.iter_mut().enumerate() {
            let (n1, n2): (f64, f64) =
                (StandardNormal.sample(&mut self.rng_mag), StandardNormal.sample(&mut self.rng_mag));
            self.mag_bias[i] = phi * self.mag_bias[i] + sbd * n1;
            *yi += self.mag_bias[i] + sd * n2;
        }
        Some(y)
    }

    /// HIL_SENSOR of state `x` under planar acceleration `acc` at
    /// `time_usec`: [`px4sim::hil_sensor`]'s with the IMU, magnetometer and
    /// barometer measured. The magnetometer's and the baro's fields are
    /// flagged in `fields_updated` only when they published (their values
    /// are held between).
    pub fn hil_sensor(
        &mut self,
        x: &State,
        acc: [f64; 2],
        gravity: f64,
        origin: &Origin,
        time_usec: u64,
    ) -> HIL_SENSOR_DATA {
        let mut m = px4sim::hil_sensor(x, acc, gravity, origin, time_usec);
        let (ax, az) = px4sim::specific_force(x[2], acc, gravity);
        let r = self.imu(time_usec, [ax, 0.0, az], [0.0, -x[5], 0.0]);
        [m.xacc, m.yacc, m.zacc] = r.accel.map(|v| v as f32);
        [m.xgyro, m.ygyro, m.zgyro] = r.gyro.map(|v| v as f32);
        let alt = origin.alt + x[1];
        let fresh = self.baro(time_usec, alt, gravity);
        let mut fields = px4sim::SENSOR_FIELDS;
        if fresh.is_none() {
            fields &= !px4sim::BARO_FIELDS;
        }
        let field = [m.xmag, m.ymag, m.zmag].map(f64::from);
        let mag = self.mag(time_usec, field);
        if mag.is_none() {
            fields &= !px4sim::MAG_FIELDS;
        }
        if let Some(b) = mag.or(self.held_mag) {
            [m.xmag, m.ymag, m.zmag] = b.map(|v| v as f32);
        }
        if mag.is_some() {
            self.held_mag = mag;
        }
        if let Some(b) = fresh.or(self.held_baro) {
            m.abs_pressure = b.pressure_hpa as f32;
            m.pressure_alt = b.pressure_alt as f32;
        }
        if fresh.is_some() {
            self.held_baro = fresh;
        }
        m.fields_updated = HilSensorUpdatedFlags::from_bits_truncate(fields);
        m
    }

    /// HIL_GPS of state `x` at `time_usec` when a fix is due: the fix
    /// measured [`GpsModel::delay`] ago, stamped with the time it was
    /// measured (the plugin stamps the measurement's sim time plus the
    /// world's start time, gazebo_gps_plugin.cpp:297–298 and
    /// mavlink_interface.cpp:287; the emulator's world starts at 0).
    pub fn hil_gps(&mut self, x: &State, origin: &Origin, time_usec: u64) -> Option<HIL_GPS_DATA> {
        let s = self.gps(time_usec, [x[0], 0.0, x[1]], [x[3], 0.0, x[4]])?;
        if !s.fix {
            return Some(px4sim::hil_gps_no_fix(s.time_usec));
        }
        let (eph, epv) = self.eph_epv();
        Some(px4sim::hil_gps_at(s.pos, s.vel, origin, s.time_usec, eph, epv))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;

    fn t(k: usize) -> u64 {
        (k as u64) * 10_000
    }

    fn std_of(v: &[f64]) -> (f64, f64) {
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        (mean, (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0)).sqrt())
    }

    #[test]
    fn defaults_are_px4s() {
        let c = SensorConfig::default();
        assert_eq!(c.imu.gyro_noise_density, 0.0008726646);
        assert_eq!(c.imu.accel_noise_density, 0.00637);
        assert_eq!((c.imu.gyro_random_walk, c.imu.accel_random_walk), (0.0, 0.0));
        assert_eq!((c.imu.gyro_bias_correlation_time, c.imu.accel_bias_correlation_time), (1000.0, 300.0));
        assert_eq!((c.gps.rate_hz, c.gps.delay, c.gps.correlation_time), (5.0, 0.12, 60.0));
        assert_eq!((c.gps.xy_random_walk, c.gps.z_random_walk), (2.0, 4.0));
        assert_eq!((c.gps.vxy_noise_density, c.gps.vz_noise_density), (0.2, 0.4));
        assert_eq!(c.baro, BaroModel { rate_hz: Some(50.0), noise_pa: 1.0, drift_pa_per_sec: 0.0 });
        assert!(c.validate().is_ok() && SensorConfig::ideal().validate().is_ok());
        assert!(SensorConfig { scale: -1.0, ..c }.validate().is_err());
        let bad_tau = SensorConfig { gps: GpsModel { correlation_time: 0.5, ..c.gps }, ..c };
        assert_eq!(bad_tau.validate(), Err(SensorConfigError::GpsCorrelation(0.5)));
        let bad_loss = SensorConfig { faults: Faults { gps_loss: Some((1.0, 0.0)), ..c.faults }, ..c };
        assert!(bad_loss.validate().is_err());
    }

    #[test]
    fn white_noise_matches_the_noise_density() {
        let mut s = Sensors::new(SensorConfig::default(), DT, 3);
        let (mut gx, mut az) = (Vec::new(), Vec::new());
        for k in 0..40_000 {
            let r = s.imu(t(k), [0.0, 0.0, -9.81], [0.0, 0.0, 0.0]);
            gx.push(r.gyro[0]);
            az.push(r.accel[2] + 9.81);
        }
        let (mg, sg) = std_of(&gx);
        let (ma, sa) = std_of(&az);
        let want_g = 0.0008726646 / DT.sqrt();
        let want_a = 0.00637 / DT.sqrt();
        assert!((sg / want_g - 1.0).abs() < 0.02, "gyro σ {sg} vs {want_g}");
        assert!((sa / want_a - 1.0).abs() < 0.02, "accel σ {sa} vs {want_a}");
        assert!(mg.abs() < 4.0 * want_g / 200.0 && ma.abs() < 4.0 * want_a / 200.0, "zero mean: {mg} {ma}");
        // the scale scales it
        let mut s2 = Sensors::new(SensorConfig { scale: 3.0, ..Default::default() }, DT, 3);
        let v: Vec<f64> = (0..40_000).map(|k| s2.imu(t(k), [0.0; 3], [0.0; 3]).gyro[1]).collect();
        assert!((std_of(&v).1 / (3.0 * want_g) - 1.0).abs() < 0.02);
    }

    #[test]
    fn the_bias_random_walk_grows_as_specified() {
        // a random walk without white noise, many independent runs: the
        // variance of the bias after n steps is σ_b² τ/2 (1 − e^(−2 n dt/τ)),
        // σ_b² n dt while n dt ≪ τ
        let tau = 1000.0;
        let imu = ImuModel {
            gyro_noise_density: 0.0,
            gyro_random_walk: 0.01,
            gyro_bias_correlation_time: tau,
            accel_noise_density: 0.0,
            ..Default::default()
        };
        let cfg = SensorConfig { imu, ..Default::default() };
        let (n1, n2) = (200, 1000);
        let (mut b1, mut b2) = (Vec::new(), Vec::new());
        for seed in 0..400 {
            let mut s = Sensors::new(cfg, DT, seed);
            for k in 0..n2 {
                let r = s.imu(t(k), [0.0; 3], [0.0; 3]);
                if k + 1 == n1 {
                    b1.extend(r.gyro);
                }
            }
            b2.extend(s.imu_bias().0);
        }
        let var = |n: usize| 0.01f64.powi(2) * tau / 2.0 * (1.0 - (-2.0 * n as f64 * DT / tau).exp());
        let (_, s1) = std_of(&b1);
        let (_, s2) = std_of(&b2);
        // 1200 samples: a variance estimate's spread is 4 %; 4σ
        assert!((s1 * s1 / var(n1) - 1.0).abs() < 0.17, "{} vs {}", s1 * s1, var(n1));
        assert!((s2 * s2 / var(n2) - 1.0).abs() < 0.17, "{} vs {}", s2 * s2, var(n2));
        assert!((var(n2) / (0.01f64.powi(2) * n2 as f64 * DT) - 1.0).abs() < 0.01, "t ≪ τ here");
        // ∝ t: five times the steps, five times the variance
        let ratio = s2 * s2 / (s1 * s1);
        assert!((ratio / 5.0 - 1.0).abs() < 0.2, "{ratio}");
    }

    #[test]
    fn the_turn_on_bias_is_drawn_once() {
        let imu = ImuModel {
            gyro_noise_density: 0.0,
            accel_noise_density: 0.0,
            gyro_turn_on_bias_sigma: 0.1,
            accel_turn_on_bias_sigma: 0.2,
            ..Default::default()
        };
        let cfg = SensorConfig { imu, ..Default::default() };
        let mut s = Sensors::new(cfg, DT, 9);
        let (g0, a0) = s.imu_bias();
        assert!(g0.iter().chain(&a0).all(|b| *b != 0.0));
        // no new draws: without a random walk the bias only decays, φ = e^(−dt/τ) a step
        for k in 0..1000 {
            let r = s.imu(t(k), [0.0; 3], [0.0; 3]);
            let (pg, pa) = ((-(k as f64 + 1.0) * DT / 1000.0).exp(), (-(k as f64 + 1.0) * DT / 300.0).exp());
            for i in 0..3 {
                assert!((r.gyro[i] - g0[i] * pg).abs() < 1e-12 && (r.accel[i] - a0[i] * pa).abs() < 1e-12, "{k}");
            }
        }
        // and over seeds it has the configured spread
        let g: Vec<f64> = (0..2000).flat_map(|seed| Sensors::new(cfg, DT, seed).imu_bias().0).collect();
        let (_, sg) = std_of(&g);
        assert!((sg / 0.1 - 1.0).abs() < 0.05, "{sg}");
    }

    #[test]
    fn the_same_seed_gives_the_same_readings() {
        let run = |seed| {
            let mut s = Sensors::new(SensorConfig { imu: ImuModel::IRIS_BEFORE_2025, ..Default::default() }, DT, seed);
            (0..500)
                .map(|k| {
                    let i = s.imu(t(k), [0.1, 0.0, -9.8], [0.0, 0.3, 0.0]);
                    let g = s.gps(t(k), [k as f64 * 0.01, 0.0, 5.0], [1.0, 0.0, 0.0]);
                    let b = s.baro(t(k), 500.0, 9.81);
                    (i, g, b)
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn scale_zero_is_todays_output_bit_for_bit() {
        let o = Origin::default();
        let mut s = Sensors::new(SensorConfig::ideal(), DT, 1);
        let mut x = State::new(-3.0, 12.5, 0.2, 1.5, -0.7, -0.3);
        let mut gps = 0;
        for k in 0..300 {
            x[0] += 0.015;
            x[1] += 0.007;
            x[5] = if k == 7 { 0.0 } else { -0.3 + k as f64 * 1e-3 };
            let acc = [0.3, -0.1 * k as f64];
            let want = px4sim::hil_sensor(&x, acc, 9.81, &o, t(k));
            let got = s.hil_sensor(&x, acc, 9.81, &o, t(k));
            assert_eq!(format!("{got:?}"), format!("{want:?}"), "step {k}");
            assert_eq!(got.ygyro.to_bits(), want.ygyro.to_bits());
            // HIL_GPS at 10 Hz, at t = 0, 0.1 s, ...
            let g = s.hil_gps(&x, &o, t(k));
            if k % 10 == 0 {
                assert_eq!(g, Some(px4sim::hil_gps(&x, &o, t(k))), "step {k}");
                gps += 1;
            } else {
                assert_eq!(g, None);
            }
        }
        assert_eq!(gps, 30);
        // a plane at 70°: still the same
        let o = Origin { heading_deg: 70.0, ..o };
        let mut s = Sensors::new(SensorConfig::ideal(), DT, 1);
        assert_eq!(s.hil_gps(&x, &o, 0), Some(px4sim::hil_gps(&x, &o, 0)));
    }

    #[test]
    fn the_gps_fix_arrives_delayed_as_the_plugin_sends_it() {
        // noise-free, PX4's timing: 5 Hz, the oldest fix measured less than 0.12 s ago
        let cfg = SensorConfig { scale: 0.0, ..Default::default() };
        let mut s = Sensors::new(cfg, DT, 1);
        let mut sent = Vec::new();
        for k in 0..300 {
            if let Some(f) = s.gps(t(k), [k as f64, 0.0, 0.0], [0.0; 3]) {
                sent.push((t(k), f));
            }
        }
        assert_eq!(sent.len(), 15, "5 Hz over 3 s");
        assert_eq!(sent[0].1.time_usec, 0, "the first, at t = 0, has nothing older");
        for (now, f) in &sent[1..] {
            assert_eq!(now % 200_000, 0, "every 0.2 s");
            assert_eq!(now - f.time_usec, 110_000, "measured 0.11 s before: the largest step below 0.12 s");
            assert_eq!(f.pos[0], (f.time_usec / 10_000) as f64, "the fix of that time");
        }
        // a delay that is a whole number of steps less a little: exactly it
        let cfg = SensorConfig { gps: GpsModel { delay: 0.0505, ..cfg.gps }, ..cfg };
        let mut s = Sensors::new(cfg, DT, 1);
        let late: Vec<u64> =
            (0..100).filter_map(|k| s.gps(t(k), [0.0; 3], [0.0; 3]).map(|f| t(k) - f.time_usec)).collect();
        assert_eq!(late[1..], [50_000; 4]);
    }

    #[test]
    fn gps_noise_and_drift_are_the_plugins() {
        let mut s = Sensors::new(
            SensorConfig { gps: GpsModel { delay: 0.0, rate_hz: 100.0, ..Default::default() }, ..Default::default() },
            DT,
            4,
        );
        let (mut vx, mut bz) = (Vec::new(), Vec::new());
        for k in 0..50_000 {
            let f = s.gps(t(k), [0.0; 3], [0.0; 3]).unwrap();
            vx.push(f.vel[0]);
            if k > 2_000 && k % 50 == 0 {
                bz.push(s.gps_bias()[2]);
            }
        }
        let (_, sv) = std_of(&vx);
        assert!((sv / (0.2 * DT.sqrt()) - 1.0).abs() < 0.02, "velocity σ {sv}");
        // the bias's stationary spread: w √dt dt / √(1 − (1 − 1/τ)²)
        let phi: f64 = 1.0 - 1.0 / 60.0;
        let want = 4.0 * DT.sqrt() * DT / (1.0 - phi * phi).sqrt();
        let (_, sb) = std_of(&bz);
        assert!((sb / want - 1.0).abs() < 0.15, "{sb} vs {want}");
        let (eph, epv) = s.eph_epv();
        assert_eq!((eph, epv), (1.0, 1.0), "the plugin's claim covers its error");
        let big = Sensors::new(SensorConfig { scale: 200.0, ..Default::default() }, DT, 1).eph_epv();
        assert!(big.1 > 1.0 && big.1 > 200.0 * want, "{big:?}");
    }

    #[test]
    fn faults_do_what_they_say() {
        let faults = Faults { gps_loss: Some((1.0, 0.5)), gps_jump: Some((2.0, 25.0)), gyro_stuck: Some(0.5) };
        let cfg = SensorConfig { scale: 0.0, faults, ..Default::default() };
        let mut s = Sensors::new(cfg, DT, 1);
        let mut fixes = Vec::new();
        for k in 0..300 {
            let rate = k as f64 * 0.01;
            let r = s.imu(t(k), [0.0; 3], [0.0, rate, 0.0]);
            let want = if k < 50 { rate } else { 0.49 };
            assert!((r.gyro[1] - want).abs() < 1e-12, "step {k}: {}", r.gyro[1]);
            if let Some(f) = s.gps(t(k), [10.0, 0.0, 3.0], [0.0; 3]) {
                fixes.push(f);
            }
        }
        for f in &fixes {
            let tm = f.time_usec as f64 * 1e-6;
            assert_eq!(f.fix, !(1.0 - 1e-9..1.5 - 1e-9).contains(&tm), "{tm}");
            assert_eq!(f.pos[0], if tm >= 2.0 - 1e-9 { 35.0 } else { 10.0 }, "{tm}");
        }
        assert!(fixes.iter().any(|f| !f.fix) && fixes.iter().any(|f| f.pos[0] == 35.0));
        // a fix lost is sent as no fix; off sends nothing; no baro, no baro fields
        let o = Origin::default();
        let mut s = Sensors::new(cfg, DT, 1);
        let msgs: Vec<_> = (0..200).filter_map(|k| s.hil_gps(&State::zeros(), &o, t(k))).collect();
        assert!(msgs.iter().any(|m| m.fix_type == 1 && m.eph == u16::MAX && m.satellites_visible == 0));
        let off = SensorConfig { gps_enabled: false, baro_enabled: false, ..Default::default() };
        let mut s = Sensors::new(off, DT, 1);
        for k in 0..100 {
            assert!(s.hil_gps(&State::zeros(), &o, t(k)).is_none());
            let m = s.hil_sensor(&State::zeros(), [0.0; 2], 9.81, &o, t(k));
            assert_eq!(m.fields_updated.bits() & px4sim::BARO_FIELDS, 0);
        }
        // no IMU noise: the exact values, the rest noisy
        let quiet = SensorConfig { imu_noise: false, ..Default::default() };
        let mut s = Sensors::new(quiet, DT, 1);
        assert_eq!(s.imu(0, [0.0, 0.0, -9.81], [0.0; 3]), ImuReading { accel: [0.0, 0.0, -9.81], gyro: [0.0; 3] });
    }

    #[test]
    fn the_magnetometer_is_the_plugins() {
        let mut s = Sensors::new(SensorConfig::default(), DT, 8);
        let mut at = Vec::new();
        let mut x = Vec::new();
        for k in 0..40_000 {
            if let Some(m) = s.mag(t(k), [0.2, 0.0, 0.4]) {
                at.push(k);
                x.push(m[0] - 0.2);
            }
        }
        assert_eq!(&at[..3], &[2, 4, 6], "more than 0.01 s since the last: every other step at 100 Hz");
        // σ_d = density/√(0.02 s); the bias (6.4e-6 over 400 s) adds ~1e-4 G at most
        let (_, sd) = std_of(&x);
        let want = 0.0004 / 0.02f64.sqrt();
        assert!((sd / want - 1.0).abs() < 0.04, "{sd} vs {want}");
        // in HIL_SENSOR: its bits only when it published
        let mut s = Sensors::new(SensorConfig::default(), DT, 8);
        let o = Origin::default();
        let bits: Vec<u32> = (0..4)
            .map(|k| s.hil_sensor(&State::zeros(), [0.0; 2], 9.81, &o, t(k)).fields_updated.bits() & px4sim::MAG_FIELDS)
            .collect();
        assert_eq!(bits, [0, 0, px4sim::MAG_FIELDS, 0]);
    }

    #[test]
    fn the_baro_publishes_at_its_rate_with_its_noise() {
        let mut s = Sensors::new(SensorConfig::default(), DT, 2);
        let mut at = Vec::new();
        let mut err = Vec::new();
        for k in 0..30_000 {
            if let Some(b) = s.baro(t(k), 488.0, 9.81) {
                at.push(k);
                err.push((b.pressure_hpa - px4sim::pressure_hpa(488.0)) * 100.0);
                // the altitude error is the pressure error over g ρ
                let rho = 1.225 / (288.15f64 / (288.15 - 0.0065 * 488.0)).powf(4.256);
                assert!(((b.pressure_alt - 488.0) + err.last().unwrap() / (9.81 * rho)).abs() < 1e-6);
            }
        }
        assert_eq!(&at[..3], &[3, 6, 9], "more than 0.02 s since the last: every third step at 100 Hz");
        let (m, sd) = std_of(&err);
        assert!((sd - 1.0).abs() < 0.03 && m.abs() < 0.05, "{m} {sd}");
        // a drift adds up linearly
        let drift = SensorConfig {
            baro: BaroModel { noise_pa: 0.0, drift_pa_per_sec: 2.0, ..Default::default() },
            ..Default::default()
        };
        let mut s = Sensors::new(drift, DT, 2);
        let last = (0..1001).filter_map(|k| s.baro(t(k), 0.0, 9.81)).last().unwrap();
        assert!(((last.pressure_hpa - px4sim::pressure_hpa(0.0)) * 100.0 - 2.0 * 9.99).abs() < 1e-6);
    }
}
