//! The planar navigation EKF with a fused-time horizon and an output
//! predictor, after PX4's EKF2 (pure; fixed-size matrices; no allocation).
//!
//! State (total state, [`idx`]): `[x, y, θ, ẋ, ẏ, b_ax, b_az, b_q, b_baro,
//! d_x, d_y, g_x, g_y]` — planar position and velocity (y up), pitch, the
//! accelerometer bias on body x and z (FRD, m/s²), the gyro bias (FRD pitch
//! rate, rad/s), the barometer's offset from the GNSS height (m), the
//! external force (N, planar) the controller adapts to, and the GNSS
//! position's correlated error (m, x and height; a first-order Gauss–Markov
//! process when `gps_gm_tau` > 0, otherwise held at zero: EKF2's white GNSS).
//!
//! - **Prediction** on each IMU sample (INS mechanisation, trapezoidal over
//!   the sample pair): `θ̇ = −(q − b_q)`, `[ẍ, ÿ] = R(θ)(f − b_a) − [0, g]`
//!   with `ẍ = c f'_x − s f'_z`, `ÿ = −(s f'_x + c f'_z) − g` (the inverse of
//!   `planar_sim::px4sim::specific_force`). The force disturbance does not
//!   enter the kinematics (the accelerometer already measures it).
//! - **Disturbance**: with the applied `(F, M)` the accelerometer is also a
//!   measurement of it: `f = [d_bx, −F + d_bz]/m + b_a`, `d_b` the force in
//!   body axes. Fused as a consider (Schmidt) update: only `d` is corrected,
//!   so the accelerometer noise that already drives the INS is not used a
//!   second time on the kinematic states; Joseph form keeps `P` consistent.
//! - **GNSS** (x, altitude, ẋ, ẏ) and **baro** (`y + b_baro`) are fused
//!   one scalar at a time at the delayed horizon, each behind its own
//!   innovation gate; see docs/NAVIGATION.md for every rule.

use super::horizon::Ring;
use super::{flags, GnssFix, ImuSample};
use crate::control::clf::wrap_angle;
use nalgebra::{SMatrix, SVector, Vector2};
use planar_sim::{PlanarParams, State};
use std::fmt;
use thiserror::Error;

/// Number of filter states.
pub const N: usize = 13;
type Mat = SMatrix<f64, N, N>;
type Col = SVector<f64, N>;

/// State indices.
pub mod idx {
    pub const X: usize = 0;
    pub const Y: usize = 1;
    pub const TH: usize = 2;
    pub const VX: usize = 3;
    pub const VY: usize = 4;
    pub const BAX: usize = 5;
    pub const BAZ: usize = 6;
    pub const BQ: usize = 7;
    pub const BB: usize = 8;
    pub const DX: usize = 9;
    pub const DY: usize = 10;
    pub const GX: usize = 11;
    pub const GY: usize = 12;
}
use idx::*;

/// IMU samples (and output states) the horizon can hold: 0.5 s at 250 Hz.
pub const IMU_CAPACITY: usize = 128;
/// GNSS fixes waiting for the horizon.
pub const GNSS_CAPACITY: usize = 16;
/// Baro samples waiting for the horizon.
pub const BARO_CAPACITY: usize = 32;
/// Events kept for the caller (STATUSTEXT); the oldest is dropped.
pub const EVENT_CAPACITY: usize = 16;
/// EKF2's BADACC_PROBATION: how long ACCEL_ERROR is held (µs).
pub const BADACC_PROBATION_US: u64 = 10_000_000;
/// EKF2's `vert_innov_test_lim`: the normalised vertical innovations beyond
/// which the INS is taken as falling (σ).
pub const VERT_INNOV_TEST_LIM: f64 = 3.0;
/// A measurement valid this much before the horizon is still fused there
/// (µs); older ones are refused as too old.
pub const LATE_TOLERANCE_US: u64 = 20_000;
/// The longest IMU gap bridged with the last sample held (µs); a longer
/// one starts the filter again from its last estimate.
pub const MAX_BRIDGE_US: u64 = 1_000_000;
/// Low-pass weight of the published test ratios (per measurement).
pub const RATIO_FILTER: f64 = 0.1;

/// EKF2_PREDICT_US (10 ms): EKF2 adds `(σ·dt)²` of process noise per
/// prediction of this length for EKF2_ACC_NOISE, EKF2_GYR_NOISE and the
/// bias noises (covariance.cpp, `predictCovariance`), so its σ is a density
/// of `σ·√dt`: ours are densities, the defaults EKF2's σ times √(10 ms).
pub const EKF2_PREDICT_S: f64 = 0.01;

/// The filter's settings. Defaults are PX4's (docs/NAVIGATION.md cites each).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavParams {
    /// Vehicle mass (kg) and gravity (m/s²), from the model.
    pub mass: f64,
    pub gravity: f64,
    /// Accelerometer white noise density (m/s²/√Hz): EKF2_ACC_NOISE 0.35
    /// as a density ([`EKF2_PREDICT_S`]): 0.035.
    pub acc_noise: f64,
    /// Gyro white noise density (rad/s/√Hz): EKF2_GYR_NOISE 0.015 → 0.0015.
    pub gyr_noise: f64,
    /// Accelerometer bias random walk (m/s³/√Hz): EKF2_ACC_B_NOISE 0.003 → 0.0003.
    pub acc_b_noise: f64,
    /// Gyro bias random walk (rad/s²/√Hz): EKF2_GYR_B_NOISE 0.001 → 0.0001.
    pub gyr_b_noise: f64,
    /// Baro offset random walk (m/s/√Hz); ours, 0.05.
    pub baro_b_noise: f64,
    /// Disturbance-force random walk (N/s/√Hz); ours, 0.2.
    pub dist_noise: f64,
    /// GNSS position noise floor (m): EKF2_GPS_P_NOISE 0.5.
    pub gps_p_noise: f64,
    /// GNSS velocity noise floor (m/s): EKF2_GPS_V_NOISE 0.3.
    pub gps_v_noise: f64,
    /// The GNSS position's correlated error (ours; EKF2 takes it for
    /// white): stationary 1σ horizontally and in height (m) and correlation
    /// time (s) of a first-order Gauss–Markov error (`ġ = −g/τ + w`, as
    /// gazebo's GPS plugin makes it), estimated as states `g_x`, `g_y`; a
    /// fix's white noise is then what of its eph/epv that error does not
    /// explain, floored at `gps_p_noise`. `gps_gm_tau` 0: off (white).
    pub gps_gm_h: f64,
    pub gps_gm_v: f64,
    pub gps_gm_tau: f64,
    /// Gates (σ): EKF2_GPS_P_GATE 5, EKF2_GPS_V_GATE 5, EKF2_BARO_GATE 5;
    /// the disturbance observation's is ours (5).
    pub gps_p_gate: f64,
    pub gps_v_gate: f64,
    pub baro_gate: f64,
    pub dist_gate: f64,
    /// Baro noise (m): EKF2_BARO_NOISE 3.5.
    pub baro_noise: f64,
    /// Delays (µs): EKF2_GPS_DELAY 110 ms, EKF2_BARO_DELAY 0.
    pub gps_delay_us: u64,
    pub baro_delay_us: u64,
    /// Output predictor time constants (s): EKF2_TAU_VEL, EKF2_TAU_POS 0.25.
    pub tau_vel: f64,
    pub tau_pos: f64,
    /// EKF2 `reset_timeout_max` (7 s): GNSS reset after horizontal aiding
    /// failed this long (position alone: twice this).
    pub reset_timeout_us: u64,
    /// EKF2_NOAID_TOUT (5 s): dead reckoning longer than this invalidates
    /// the horizontal solution.
    pub noaid_timeout_us: u64,
    /// EKF2 `hgt_fusion_timeout_max` (5 s): height fusion failing this long
    /// resets the height to GNSS.
    pub hgt_timeout_us: u64,
    /// An IMU interval longer than this is a stall (µs); ours, 50 ms.
    pub imu_gap_max_us: u64,
    /// Sensor ranges: beyond them a sample is clipping (ours: 16 g, 2000 °/s).
    pub accel_range: f64,
    pub gyro_range: f64,
    /// Initial 1σ: EKF2_ANGERR_INIT 0.1 rad, EKF2_ABIAS_INIT 0.2 m/s²,
    /// EKF2_GBIAS_INIT 0.1 rad/s; position, velocity, disturbance ours.
    pub init_pos_sd: f64,
    pub init_vel_sd: f64,
    pub init_att_sd: f64,
    pub init_abias_sd: f64,
    pub init_gbias_sd: f64,
    pub init_dist_sd: f64,
    /// Learning limits: EKF2_ABL_LIM 0.4 m/s², EKF2_GYR_B_LIM 0.15 rad/s;
    /// the disturbance's as the estimator's `disturbance_max` (5 N).
    pub abias_lim: f64,
    pub gbias_lim: f64,
    pub dist_max: f64,
    /// Accelerometer bias learning is inhibited while the pitch rate or the
    /// specific force, each low-passed over `abl_tau`, is past these:
    /// EKF2_ABL_GYRLIM 3 rad/s, EKF2_ABL_ACCLIM 25 m/s², EKF2_ABL_TAU 0.5 s
    /// (in violent motion the model's errors would be learned as bias).
    pub abl_gyr_lim: f64,
    pub abl_acc_lim: f64,
    pub abl_tau: f64,
    /// Pre-arm limits on the published test ratios: COM_ARM_EKF_POS 0.5,
    /// COM_ARM_EKF_VEL 0.5, COM_ARM_EKF_HGT 1.0.
    pub arm_pos_ratio: f64,
    pub arm_vel_ratio: f64,
    pub arm_hgt_ratio: f64,
    /// Accuracy limits: COM_POS_FS_EPH 5 m (horizontal position), and
    /// COM_VEL_FS_EVH 1 m/s (velocity); vertical position and pitch ours
    /// (5 m, 0.15 rad).
    pub pos_fs_eph: f64,
    pub vel_fs_evh: f64,
    pub hgt_fs_epv: f64,
    pub att_sd_max: f64,
    /// GNSS must have been fused this long before arming: EKF2_REQ_GPS_H 10 s.
    pub arm_gnss_time_us: u64,
}

impl NavParams {
    /// [`NavParams::for_vehicle`] with the EKF2 noises and delay of `nav`.
    pub fn for_config(model: &PlanarParams, nav: &crate::config::NavSettings) -> Self {
        let k = EKF2_PREDICT_S.sqrt();
        Self {
            acc_noise: nav.acc_noise * k,
            gyr_noise: nav.gyr_noise * k,
            acc_b_noise: nav.acc_b_noise * k,
            gyr_b_noise: nav.gyr_b_noise * k,
            gps_p_noise: nav.gps_p_noise,
            gps_v_noise: nav.gps_v_noise,
            gps_gm_h: nav.gps_gm_h,
            gps_gm_v: nav.gps_gm_v,
            gps_gm_tau: nav.gps_gm_tau,
            baro_noise: nav.baro_noise,
            gps_delay_us: (nav.gps_delay * 1e3).round() as u64,
            tau_vel: nav.tau_vel,
            tau_pos: nav.tau_pos,
            baro_b_noise: nav.baro_b_noise,
            ..Self::for_vehicle(model)
        }
    }
}

impl NavParams {
    /// The GNSS correlated error's stationary 1σ (horizontal, height) when
    /// it is modelled; `None`: white GNSS (EKF2).
    pub fn gnss_gm(&self) -> Option<(f64, f64)> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        (self.gps_gm_tau > 0.0 && self.gps_gm_tau.is_finite() && ok(self.gps_gm_h) && ok(self.gps_gm_v))
            .then_some((self.gps_gm_h, self.gps_gm_v))
    }

    /// A fix's white position noise (m) for its claimed accuracy `acc` (eph
    /// or epv; not finite or ≤ 0: unknown), the modelled correlated part
    /// `gm` of it taken out, floored at `floor`.
    pub fn gnss_white(acc: f64, gm: f64, floor: f64) -> f64 {
        if acc.is_finite() && acc > 0.0 {
            (acc * acc - gm * gm).max(0.0).sqrt().max(floor)
        } else {
            floor
        }
    }
}

impl Default for NavParams {
    fn default() -> Self {
        Self::for_vehicle(&PlanarParams::default())
    }
}

impl NavParams {
    /// PX4's defaults with the model's mass and gravity.
    pub fn for_vehicle(p: &PlanarParams) -> Self {
        Self {
            mass: p.mass,
            gravity: p.gravity,
            acc_noise: 0.35 * EKF2_PREDICT_S.sqrt(),
            gyr_noise: 0.015 * EKF2_PREDICT_S.sqrt(),
            acc_b_noise: 0.003 * EKF2_PREDICT_S.sqrt(),
            gyr_b_noise: 0.001 * EKF2_PREDICT_S.sqrt(),
            baro_b_noise: 0.05,
            dist_noise: 0.2,
            gps_p_noise: 0.5,
            gps_v_noise: 0.3,
            gps_gm_h: 0.0,
            gps_gm_v: 0.0,
            gps_gm_tau: 0.0,
            gps_p_gate: 5.0,
            gps_v_gate: 5.0,
            baro_gate: 5.0,
            dist_gate: 5.0,
            baro_noise: 3.5,
            gps_delay_us: 110_000,
            baro_delay_us: 0,
            tau_vel: 0.25,
            tau_pos: 0.25,
            reset_timeout_us: 7_000_000,
            noaid_timeout_us: 5_000_000,
            hgt_timeout_us: 5_000_000,
            imu_gap_max_us: 50_000,
            accel_range: 16.0 * 9.80665,
            gyro_range: 2000f64.to_radians(),
            init_pos_sd: 10.0,
            init_vel_sd: 5.0,
            init_att_sd: 0.1,
            init_abias_sd: 0.2,
            init_gbias_sd: 0.1,
            init_dist_sd: 2.0,
            abl_gyr_lim: 3.0,
            abl_acc_lim: 25.0,
            abl_tau: 0.5,
            abias_lim: 0.4,
            gbias_lim: 0.15,
            dist_max: 5.0,
            arm_pos_ratio: 0.5,
            arm_vel_ratio: 0.5,
            arm_hgt_ratio: 1.0,
            pos_fs_eph: 5.0,
            vel_fs_evh: 1.0,
            hgt_fs_epv: 5.0,
            att_sd_max: 0.15,
            arm_gnss_time_us: 10_000_000,
        }
    }

    /// The delayed horizon's lag behind the newest IMU sample (µs): the
    /// largest sensor delay.
    pub fn horizon_lag_us(&self) -> u64 {
        self.gps_delay_us.max(self.baro_delay_us)
    }
}

/// Which input a report is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    Imu,
    Gnss,
    Baro,
}

/// An input the filter refused (never fused). Its text suits a STATUSTEXT.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum NavReject {
    #[error("nav: {0:?} sample not finite, rejected")]
    NotFinite(Source),
    #[error("nav: {sensor:?} time went backwards ({prev_usec} -> {t_usec} us), rejected")]
    TimeBackwards { sensor: Source, prev_usec: u64, t_usec: u64 },
    #[error("nav: IMU gap of {gap_us} us (stall): sample not integrated, bridged")]
    ImuGap { gap_us: u64 },
    #[error("nav: IMU sample out of range (clipping), rejected")]
    OutOfRange,
    #[error("nav: {0:?} before the first IMU sample, rejected")]
    NotStarted(Source),
    #[error("nav: {sensor:?} valid {late_us} us behind the fusion horizon, rejected")]
    TooOld { sensor: Source, late_us: u64 },
}

/// What `gnss` / `baro` did with a measurement: queued until the horizon
/// reaches `valid_usec` (`fused_now`: it did already, in this call). The
/// outcome of the fusion (accepted or gated) is in [`NavStatus`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fusion {
    pub valid_usec: u64,
    pub fused_now: bool,
}

/// Something the caller may want to tell the operator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NavEvent {
    /// A measurement failed its innovation gate.
    Rejected { what: &'static str, test_ratio: f64 },
    /// States were reset to a measurement.
    Reset { what: &'static str },
    /// An input was refused.
    Input(NavReject),
    /// A ring was full: its oldest entry was dropped.
    Dropped(Source),
}

impl Default for NavEvent {
    fn default() -> Self {
        NavEvent::Dropped(Source::Imu)
    }
}

impl fmt::Display for NavEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NavEvent::Rejected { what, test_ratio } => {
                write!(f, "nav: {what} rejected (test ratio {test_ratio:.1})")
            }
            NavEvent::Reset { what } => write!(f, "nav: reset {what}"),
            NavEvent::Input(r) => write!(f, "{r}"),
            NavEvent::Dropped(s) => write!(f, "nav: {s:?} buffer full, oldest dropped"),
        }
    }
}

/// One measurement's last innovation and its bookkeeping.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MeasurementStatus {
    /// `z − h(x̂)` and its variance `H P Hᵀ + R` at the last fusion attempt.
    pub innovation: f64,
    pub innovation_var: f64,
    /// EKF2's test ratio `ν² / (gate² S)`: above 1 the measurement is rejected.
    pub test_ratio: f64,
    /// The test ratio low-passed over measurements (weight [`RATIO_FILTER`]).
    pub test_ratio_filtered: f64,
    pub fused: u32,
    pub rejected: u32,
    /// Horizon times (µs) of the last fusion and of the first rejection in
    /// the current run of rejections (None: the last one passed).
    pub last_fused_usec: Option<u64>,
    pub rejecting_since_usec: Option<u64>,
}

impl MeasurementStatus {
    fn record(&mut self, innov: f64, var: f64, ratio: f64, t: u64) -> bool {
        self.innovation = innov;
        self.innovation_var = var;
        self.test_ratio = ratio;
        self.test_ratio_filtered += RATIO_FILTER * (ratio - self.test_ratio_filtered);
        let pass = ratio <= 1.0;
        if pass {
            self.fused += 1;
            self.last_fused_usec = Some(t);
            self.rejecting_since_usec = None;
        } else {
            self.rejected += 1;
            self.rejecting_since_usec.get_or_insert(t);
        }
        pass
    }
}

/// Health of the filter (ESTIMATOR_STATUS and more).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NavStatus {
    /// Time of the delayed horizon and of the newest IMU sample (µs).
    pub horizon_usec: u64,
    pub now_usec: u64,
    pub gnss_x: MeasurementStatus,
    pub gnss_alt: MeasurementStatus,
    pub gnss_vx: MeasurementStatus,
    pub gnss_vy: MeasurementStatus,
    pub baro: MeasurementStatus,
    /// The accelerometer against the applied thrust (body z; x alike).
    pub applied_fz: MeasurementStatus,
    pub applied_fx: MeasurementStatus,
    pub imu_accepted: u64,
    pub imu_rejected: u64,
    pub imu_gaps: u64,
    pub gnss_received: u64,
    pub gnss_refused: u64,
    pub baro_received: u64,
    pub baro_refused: u64,
    pub dropped: u64,
    pub resets_horizontal: u32,
    pub resets_vertical: u32,
    pub resets_baro: u32,
    pub last_reject: Option<NavReject>,
    /// ESTIMATOR_STATUS_FLAGS ([`super::flags`]); the rules:
    ///
    /// - ATTITUDE: started and σ_θ ≤ `att_sd_max`.
    /// - VELOCITY_HORIZ: GNSS position or velocity fused within
    ///   `noaid_timeout` and σ_ẋ ≤ `vel_fs_evh`.
    /// - VELOCITY_VERT: GNSS height or vertical velocity or baro fused within
    ///   `hgt_timeout` and σ_ẏ ≤ `vel_fs_evh`.
    /// - POS_HORIZ_ABS: GNSS position fused within `noaid_timeout` and
    ///   eph ≤ `pos_fs_eph`.
    /// - POS_HORIZ_REL: VELOCITY_HORIZ and eph ≤ `pos_fs_eph` (dead
    ///   reckoning on GNSS velocity keeps a relative position).
    /// - POS_VERT_ABS: GNSS height or baro fused within `hgt_timeout` and
    ///   epv ≤ `hgt_fs_epv`.
    /// - PRED_POS_HORIZ_REL / _ABS: a valid GNSS fix was received within
    ///   `reset_timeout` (the filter has what it needs to give, or reset
    ///   to, a position).
    /// - GPS_GLITCH: the last GNSS position or velocity failed its gate.
    /// - ACCEL_ERROR: within BADACC_PROBATION of the accelerometer clipping
    ///   or of vertical position and GNSS vertical velocity innovations both
    ///   beyond VERT_INNOV_TEST_LIM σ with the same sign (EKF2's bad
    ///   vertical acceleration).
    /// - POS_VERT_AGL, CONST_POS_MODE: never.
    pub flags: u16,
    /// ESTIMATOR_STATUS ratios: √ of the filtered test ratios (as EKF2
    /// publishes them); 1 is the gate.
    pub vel_ratio: f64,
    pub pos_horiz_ratio: f64,
    pub pos_vert_ratio: f64,
    /// 1σ accuracies of the estimate at the horizon (m).
    pub pos_horiz_accuracy: f64,
    pub pos_vert_accuracy: f64,
    /// Time since the last GNSS horizontal position fusion (µs), None
    /// before the first: how long the filter has been dead reckoning.
    pub dead_reckoning_us: Option<u64>,
}

/// The estimate handed to the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavEstimate {
    pub t_usec: u64,
    /// Planar `[x, y, θ, ẋ, ẏ, θ̇]`.
    pub state: State,
    /// Force disturbance (N, planar x and y), as the estimator's.
    pub disturbance: Vector2<f64>,
    /// Accelerometer bias (body x, z; m/s²), gyro bias (rad/s), baro offset (m).
    pub accel_bias: Vector2<f64>,
    pub gyro_bias: f64,
    pub baro_bias: f64,
    /// 1σ of x, y (m), of ẋ, ẏ (m/s) and of θ (rad), at the horizon.
    pub pos_sd: Vector2<f64>,
    pub vel_sd: Vector2<f64>,
    pub theta_sd: f64,
}

/// An explicit initial state (else the first IMU sample aligns the pitch
/// assuming rest, and GNSS sets position and velocity when it starts).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NavInit {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub vx: f64,
    pub vy: f64,
    pub accel_bias: [f64; 2],
    pub gyro_bias: f64,
    pub disturbance: [f64; 2],
}

/// Why the vehicle may not arm, PX4's pre-arm wording where it has one.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PrearmError {
    #[error("Preflight Fail: navigation filter not started")]
    NotStarted,
    #[error("Preflight Fail: attitude not aligned")]
    Attitude,
    #[error("Preflight Fail: GNSS not fused")]
    NoGnss,
    #[error("Preflight Fail: GNSS fused for {0:.1} s only")]
    GnssSettling(f64),
    #[error("Preflight Fail: EKF Vel Error (ratio {0:.2})")]
    VelRatio(f64),
    #[error("Preflight Fail: EKF Horiz Pos Error (ratio {0:.2})")]
    PosRatio(f64),
    #[error("Preflight Fail: EKF Hgt Error (ratio {0:.2})")]
    HgtRatio(f64),
    #[error("Preflight Fail: horizontal position accuracy {0:.2} m")]
    PosAccuracy(f64),
    #[error("Preflight Fail: height accuracy {0:.2} m")]
    HgtAccuracy(f64),
    #[error("Preflight Fail: velocity accuracy {0:.2} m/s")]
    VelAccuracy(f64),
    #[error("Preflight Fail: GNSS glitch")]
    Glitch,
    #[error("Preflight Fail: accelerometer error")]
    AccelError,
}

/// `F P Fᵀ` for a step Jacobian `F = I + E` with `E` sparse (the INS
/// couplings, a dozen entries of 121): `P + E P`, then that `+ (·) Eᵀ`,
/// each a row or column operation per entry of `E`.
fn sparse_congruence(f: &Mat, p: &Mat) -> Mat {
    let mut e = [(0usize, 0usize, 0.0f64); 4 * N];
    let mut n = 0;
    for r in 0..N {
        for c in 0..N {
            let v = f[(r, c)] - if r == c { 1.0 } else { 0.0 };
            if v != 0.0 {
                if n == e.len() {
                    // denser than the INS's: the plain product
                    return f * p * f.transpose();
                }
                e[n] = (r, c, v);
                n += 1;
            }
        }
    }
    let mut a = *p;
    for &(r, c, v) in &e[..n] {
        for j in 0..N {
            a[(r, j)] += v * p[(c, j)];
        }
    }
    let mut b = a;
    for &(r, c, v) in &e[..n] {
        for i in 0..N {
            b[(i, r)] += v * a[(i, c)];
        }
    }
    b
}

/// EKF2's innovation test ratio `ν² / (gate² S)`, the gate at least 1σ
/// (`math::max(gate, 1.f)` in EKF2); NaN counts as a failure.
fn test_ratio(innov: f64, var: f64, gate: f64) -> f64 {
    let g = gate.max(1.0);
    let r = innov * innov / (g * g * var);
    if r.is_nan() {
        f64::INFINITY
    } else {
        r
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Buffered {
    s: ImuSample,
    applied: Option<(f64, f64)>,
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Output {
    t: u64,
    th: f64,
    v: Vector2<f64>,
    p: Vector2<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Baro {
    t: u64,
    alt: f64,
}

/// The navigation filter.
#[derive(Debug, Clone)]
pub struct NavFilter {
    p: NavParams,
    x: Col,
    cov: Mat,
    started: bool,
    init: Option<NavInit>,
    /// Horizon time and the sample the state was last propagated with.
    t_h: u64,
    h_prev: ImuSample,
    /// The last horizon step (s).
    h_dt: f64,
    /// |pitch rate| and |specific force| at the horizon, low-passed over
    /// `abl_tau` (the accelerometer bias learning's inhibition).
    abl_rate: f64,
    abl_acc: f64,
    imu_ring: Ring<Buffered, IMU_CAPACITY>,
    gnss_ring: Ring<GnssFix, GNSS_CAPACITY>,
    baro_ring: Ring<Baro, BARO_CAPACITY>,
    out: Output,
    out_ring: Ring<Output, IMU_CAPACITY>,
    out_prev: ImuSample,
    att_corr: f64,
    vel_integ: Vector2<f64>,
    pos_integ: Vector2<f64>,
    last_gnss_rx: Option<u64>,
    last_baro_rx: Option<u64>,
    gnss_started_at: Option<u64>,
    baro_initialised: bool,
    t_hpos: Option<u64>,
    /// The horizon time of the last GNSS fix processed (fused or refused).
    last_fix_h: Option<u64>,
    t_hvel: Option<u64>,
    t_vert: Option<u64>,
    t_gnss_hgt: Option<u64>,
    t_bad_acc: Option<u64>,
    glitch: bool,
    /// Normalised vertical innovations of the last height and vertical
    /// velocity fusions (for the bad vertical acceleration check).
    vert_pos_norm: f64,
    vert_vel_norm: f64,
    status: NavStatus,
    events: Ring<NavEvent, EVENT_CAPACITY>,
}

impl NavFilter {
    pub fn new(params: NavParams) -> Self {
        Self {
            p: params,
            x: Col::zeros(),
            cov: Mat::zeros(),
            started: false,
            init: None,
            t_h: 0,
            h_prev: ImuSample::default(),
            abl_rate: 0.0,
            abl_acc: 0.0,
            h_dt: 0.0,
            imu_ring: Ring::default(),
            gnss_ring: Ring::default(),
            baro_ring: Ring::default(),
            out: Output::default(),
            out_ring: Ring::default(),
            out_prev: ImuSample::default(),
            att_corr: 0.0,
            vel_integ: Vector2::zeros(),
            pos_integ: Vector2::zeros(),
            last_gnss_rx: None,
            last_baro_rx: None,
            gnss_started_at: None,
            baro_initialised: false,
            t_hpos: None,
            last_fix_h: None,
            t_hvel: None,
            t_vert: None,
            t_gnss_hgt: None,
            t_bad_acc: None,
            glitch: false,
            vert_pos_norm: 0.0,
            vert_vel_norm: 0.0,
            status: NavStatus::default(),
            events: Ring::default(),
        }
    }

    pub fn params(&self) -> &NavParams {
        &self.p
    }

    /// New noises and gates from the next sample on (the state and its
    /// covariance kept). The delays and the horizon are the filter's
    /// from its start: a new delay needs a new filter.
    pub fn set_params(&mut self, p: NavParams) {
        self.p = NavParams { gps_delay_us: self.p.gps_delay_us, baro_delay_us: self.p.baro_delay_us, ..p };
    }

    /// Starts again from `init` at the next IMU sample (buffers emptied,
    /// GNSS and baro fusion to restart; the counters are kept).
    pub fn reset(&mut self, init: NavInit) {
        let status = self.status;
        let events = self.events;
        *self = Self::new(self.p);
        self.init = Some(init);
        self.status = NavStatus { flags: 0, ..status };
        self.events = events;
        self.event(NavEvent::Reset { what: "all states (commanded)" });
    }

    /// The oldest event not yet taken.
    pub fn take_event(&mut self) -> Option<NavEvent> {
        self.events.pop()
    }

    pub fn status(&self) -> &NavStatus {
        &self.status
    }

    fn event(&mut self, e: NavEvent) {
        self.events.push(e);
    }

    fn refuse(&mut self, r: NavReject) -> Result<Fusion, NavReject> {
        self.status.last_reject = Some(r);
        self.event(NavEvent::Input(r));
        Err(r)
    }

    // ---------------------------------------------------------------- IMU

    /// One IMU sample, with the thrust and torque `(F, M)` the controller
    /// applied over it (N, N·m), if known: the filter's time advances.
    pub fn imu(&mut self, s: &ImuSample, applied: Option<(f64, f64)>) -> Result<(), NavReject> {
        let bad = |r: NavReject, me: &mut Self| {
            me.status.imu_rejected += 1;
            me.refuse(r).map(|_| ())
        };
        if !(s.fx.is_finite() && s.fz.is_finite() && s.q.is_finite()) {
            return bad(NavReject::NotFinite(Source::Imu), self);
        }
        if s.fx.abs() > self.p.accel_range || s.fz.abs() > self.p.accel_range || s.q.abs() > self.p.gyro_range {
            self.t_bad_acc = Some(self.status.now_usec);
            return bad(NavReject::OutOfRange, self);
        }
        let applied = applied.filter(|(f, m)| f.is_finite() && m.is_finite());
        if !self.started {
            self.start(s);
            self.status.imu_accepted += 1;
            return Ok(());
        }
        let last = self.out_prev;
        if s.t_usec <= last.t_usec {
            return bad(
                NavReject::TimeBackwards { sensor: Source::Imu, prev_usec: last.t_usec, t_usec: s.t_usec },
                self,
            );
        }
        let gap = s.t_usec - last.t_usec;
        if gap > MAX_BRIDGE_US {
            // Too long to bridge (held over seconds, the last sample's small
            // errors grow without bound): start again from this sample, at
            // the last estimate with the initial uncertainties; GNSS and the
            // baro correct it from there.
            let init = self.estimate().map_or(NavInit::default(), |e| NavInit {
                x: e.state[0],
                y: e.state[1],
                theta: e.state[2],
                vx: e.state[3],
                vy: e.state[4],
                accel_bias: [e.accel_bias.x, e.accel_bias.y],
                gyro_bias: e.gyro_bias,
                disturbance: [e.disturbance.x, e.disturbance.y],
            });
            let r = NavReject::ImuGap { gap_us: gap };
            self.reset(init);
            self.start(s);
            self.status.imu_gaps += 1;
            self.status.last_reject = Some(r);
            self.event(NavEvent::Input(r));
            return Err(r);
        }
        let (sample, result) = if gap > self.p.imu_gap_max_us {
            // A stall: the interval is bridged with the last good sample held
            // (its process noise covers the gap); this sample's values are
            // not used, the next interval starts from its time.
            self.status.imu_gaps += 1;
            let r = NavReject::ImuGap { gap_us: gap };
            self.status.last_reject = Some(r);
            self.event(NavEvent::Input(r));
            (ImuSample { t_usec: s.t_usec, ..last }, Err(r))
        } else {
            self.status.imu_accepted += 1;
            (*s, Ok(()))
        };
        self.output_step(&sample);
        if self.imu_ring.push(Buffered { s: sample, applied: applied.filter(|_| result.is_ok()) }).is_some() {
            self.status.dropped += 1;
            self.event(NavEvent::Dropped(Source::Imu));
        }
        self.status.now_usec = sample.t_usec;
        self.advance_horizon();
        self.update_status();
        result
    }

    fn start(&mut self, s: &ImuSample) {
        let p = self.p;
        let mut x = Col::zeros();
        let mut d = Col::zeros();
        d[X] = p.init_pos_sd;
        d[Y] = p.init_pos_sd;
        d[VX] = p.init_vel_sd;
        d[VY] = p.init_vel_sd;
        d[TH] = p.init_att_sd;
        d[BAX] = p.init_abias_sd;
        d[BAZ] = p.init_abias_sd;
        d[BQ] = p.init_gbias_sd;
        d[BB] = p.baro_noise.max(1.0);
        d[DX] = p.init_dist_sd;
        d[DY] = p.init_dist_sd;
        if let Some((gh, gv)) = p.gnss_gm() {
            d[GX] = gh;
            d[GY] = gv;
        }
        match self.init {
            Some(i) => {
                x[X] = i.x;
                x[Y] = i.y;
                x[TH] = wrap_angle(i.theta);
                x[VX] = i.vx;
                x[VY] = i.vy;
                x[BAX] = i.accel_bias[0];
                x[BAZ] = i.accel_bias[1];
                x[BQ] = i.gyro_bias;
                x[DX] = i.disturbance[0];
                x[DY] = i.disturbance[1];
            }
            // tilt from gravity, at rest: f = (−g sin θ, −g cos θ)
            None => x[TH] = (-s.fx).atan2(-s.fz),
        }
        self.x = x;
        self.cov = Mat::from_diagonal(&d.component_mul(&d));
        self.started = true;
        self.t_h = s.t_usec;
        self.h_prev = *s;
        self.out_prev = *s;
        self.out = Output { t: s.t_usec, th: x[TH], v: Vector2::new(x[VX], x[VY]), p: Vector2::new(x[X], x[Y]) };
        self.out_ring.clear();
        self.out_ring.push(self.out);
        self.imu_ring.clear();
        self.status.now_usec = s.t_usec;
        self.status.horizon_usec = s.t_usec;
    }

    /// The INS step from `a` to `b`, as EKF2's `predictState`: the angle
    /// from the trapezoid of the two rates (instantaneous samples, as
    /// PX4's IMU integrator takes the gyro's), the velocity from `b`'s
    /// specific force (the mean over the interval ending at `b`: what a
    /// simulator's physics step gives, and PX4's delta velocity over
    /// `dt`) rotated into the world at the *updated* angle, the position
    /// from the trapezoid of the velocities; with biases `ba`, `bq` and an
    /// extra angle `corr`: new (θ, v, p) and the rotation angle and
    /// bias-corrected specific force used.
    #[allow(clippy::too_many_arguments)]
    fn mech(
        g: f64,
        a: &ImuSample,
        b: &ImuSample,
        th: f64,
        v: Vector2<f64>,
        p: Vector2<f64>,
        ba: Vector2<f64>,
        bq: f64,
        corr: f64,
    ) -> (f64, Vector2<f64>, Vector2<f64>, f64, Vector2<f64>, f64) {
        let dt = (b.t_usec - a.t_usec) as f64 * 1e-6;
        let q = 0.5 * (a.q + b.q);
        let f = Vector2::new(b.fx, b.fz) - ba;
        let th1 = th - (q - bq) * dt + corr;
        let (s, c) = th1.sin_cos();
        let acc = Vector2::new(c * f.x - s * f.y, -(s * f.x + c * f.y) - g);
        let v1 = v + acc * dt;
        let p1 = p + (v + v1) * (0.5 * dt);
        (wrap_angle(th1), v1, p1, th1, f, dt)
    }

    fn output_step(&mut self, s: &ImuSample) {
        let ba = Vector2::new(self.x[BAX], self.x[BAZ]);
        let (th, v, p, ..) = Self::mech(
            self.p.gravity,
            &self.out_prev,
            s,
            self.out.th,
            self.out.v,
            self.out.p,
            ba,
            self.x[BQ],
            self.att_corr,
        );
        self.out = Output { t: s.t_usec, th, v, p };
        self.out_prev = *s;
        if self.out_ring.push(self.out).is_some() {
            // cannot happen while the IMU ring is as long: kept in step
            self.status.dropped += 1;
        }
    }

    fn advance_horizon(&mut self) {
        let lag = self.p.horizon_lag_us();
        while let Some(b) = self.imu_ring.oldest().copied() {
            if b.s.t_usec.saturating_add(lag) > self.status.now_usec {
                break;
            }
            self.imu_ring.pop();
            self.predict(&b.s);
            if let Some((f, _m)) = b.applied {
                self.fuse_applied(&b.s, f);
            }
            self.fuse_due();
            self.correct_output();
        }
        self.status.horizon_usec = self.t_h;
    }

    fn predict(&mut self, s: &ImuSample) {
        let p = self.p;
        let x0 = self.x;
        let ba = Vector2::new(x0[BAX], x0[BAZ]);
        let (th, v, pos, rot, f, dt) = Self::mech(
            p.gravity,
            &self.h_prev,
            s,
            x0[TH],
            Vector2::new(x0[VX], x0[VY]),
            Vector2::new(x0[X], x0[Y]),
            ba,
            x0[BQ],
            0.0,
        );
        self.x[TH] = th;
        self.x[VX] = v.x;
        self.x[VY] = v.y;
        self.x[X] = pos.x;
        self.x[Y] = pos.y;
        self.h_prev = *s;
        self.t_h = s.t_usec;
        self.h_dt = dt;
        let a = dt / (p.abl_tau + dt);
        self.abl_rate += a * (s.q.abs() - self.abl_rate);
        self.abl_acc += a * (s.fx.hypot(s.fz) - self.abl_acc);
        // Jacobian of the step
        let (sn, cs) = rot.sin_cos();
        let dax_dth = -sn * f.x - cs * f.y;
        let day_dth = -(cs * f.x - sn * f.y);
        let mut fm = Mat::identity();
        fm[(TH, BQ)] = dt;
        let acc_rows = [(VX, dax_dth, -cs, sn), (VY, day_dth, sn, cs)];
        for (k, (row, dth, dbx, dbz)) in acc_rows.into_iter().enumerate() {
            let prow = X + k;
            // the rotation angle is the updated one: ∂/∂b_q = dt ∂/∂θ
            for (col, da) in [(TH, dth), (BAX, dbx), (BAZ, dbz), (BQ, dth * dt)] {
                fm[(row, col)] = da * dt;
                fm[(prow, col)] = 0.5 * da * dt * dt;
            }
            fm[(prow, row)] = dt;
        }
        let mut q = Mat::zeros();
        let qa = p.acc_noise * p.acc_noise;
        for (pi, vi) in [(X, VX), (Y, VY)] {
            q[(vi, vi)] = qa * dt;
            q[(pi, pi)] = qa * dt * dt * dt / 3.0;
            q[(pi, vi)] = qa * dt * dt / 2.0;
            q[(vi, pi)] = qa * dt * dt / 2.0;
        }
        q[(TH, TH)] = p.gyr_noise * p.gyr_noise * dt;
        q[(BAX, BAX)] = p.acc_b_noise * p.acc_b_noise * dt;
        q[(BAZ, BAZ)] = p.acc_b_noise * p.acc_b_noise * dt;
        q[(BQ, BQ)] = p.gyr_b_noise * p.gyr_b_noise * dt;
        q[(BB, BB)] = p.baro_b_noise * p.baro_b_noise * dt;
        q[(DX, DX)] = p.dist_noise * p.dist_noise * dt;
        q[(DY, DY)] = p.dist_noise * p.dist_noise * dt;
        if let Some((gh, gv)) = p.gnss_gm() {
            let phi = (-dt / p.gps_gm_tau).exp();
            self.x[GX] *= phi;
            self.x[GY] *= phi;
            fm[(GX, GX)] = phi;
            fm[(GY, GY)] = phi;
            q[(GX, GX)] = gh * gh * (1.0 - phi * phi);
            q[(GY, GY)] = gv * gv * (1.0 - phi * phi);
        }
        self.cov = sparse_congruence(&fm, &self.cov) + q;
        self.condition();
    }

    /// Keeps the covariance symmetric with a non-negative diagonal, and the
    /// biases and disturbance within their learning limits.
    fn condition(&mut self) {
        self.cov = 0.5 * (self.cov + self.cov.transpose());
        for i in 0..N {
            let v = self.cov[(i, i)];
            if v.is_nan() || v <= 0.0 {
                self.cov[(i, i)] = 1e-12;
            }
        }
        let p = self.p;
        self.x[TH] = wrap_angle(self.x[TH]);
        for (i, lim) in [(BAX, p.abias_lim), (BAZ, p.abias_lim), (BQ, p.gbias_lim), (DX, p.dist_max), (DY, p.dist_max)]
        {
            self.x[i] = self.x[i].clamp(-lim, lim);
        }
    }

    /// A scalar update `z = hᵀx + v`, `v ~ (0, r)`, with innovation `innov`;
    /// `mask`: the states it may correct (a consider update otherwise).
    fn update(&mut self, h: &Col, innov: f64, r: f64, mask: Option<&[usize]>) {
        let ph = self.cov * h;
        let s = h.dot(&ph) + r;
        if s.is_nan() || s <= 0.0 {
            return;
        }
        let mut k = ph / s;
        if let Some(m) = mask {
            for i in 0..N {
                if !m.contains(&i) {
                    k[i] = 0.0;
                }
            }
        }
        self.x += k * innov;
        // Joseph form, (I − k hᵀ) P (I − k hᵀ)ᵀ + k r kᵀ, expanded to outer
        // products (O(N²), not O(N³)): P − k (Ph)ᵀ − (Ph) kᵀ + s k kᵀ; exact
        // for any k, so a masked (consider) gain keeps P consistent too
        let kph = k * ph.transpose();
        self.cov -= kph + kph.transpose();
        self.cov += (k * k.transpose()) * s;
        self.condition();
    }

    /// The states a GNSS or baro update may correct: all, or all but the
    /// accelerometer biases while their learning is inhibited (EKF2_ABL_*).
    fn aiding_mask(&self) -> Option<&'static [usize]> {
        const NO_ACC_BIAS: [usize; N - 2] = [X, Y, TH, VX, VY, BQ, BB, DX, DY, GX, GY];
        let p = &self.p;
        (self.abl_rate > p.abl_gyr_lim || self.abl_acc > p.abl_acc_lim).then_some(&NO_ACC_BIAS[..])
    }

    fn innov_var(&self, h: &Col, r: f64) -> f64 {
        h.dot(&(self.cov * h)) + r
    }

    fn fuse_applied(&mut self, s: &ImuSample, thrust: f64) {
        let p = self.p;
        let (sn, cs) = self.x[TH].sin_cos();
        let (dx, dy) = (self.x[DX], self.x[DY]);
        let m = p.mass;
        let rate_dt = self.h_dt.max(1e-4);
        let r = p.acc_noise * p.acc_noise / rate_dt;
        let t = self.t_h;
        // body x: (c dx − s dy)/m + b_ax
        let mut h = Col::zeros();
        h[DX] = cs / m;
        h[DY] = -sn / m;
        h[BAX] = 1.0;
        h[TH] = (-sn * dx - cs * dy) / m;
        let innov = s.fx - ((cs * dx - sn * dy) / m + self.x[BAX]);
        let var = self.innov_var(&h, r);
        let ratio = test_ratio(innov, var, p.dist_gate);
        if self.status.applied_fx.record(innov, var, ratio, t) {
            self.update(&h, innov, r, Some(&[DX, DY]));
        }
        // body z: (−F − (s dx + c dy))/m + b_az
        let (sn, cs) = self.x[TH].sin_cos();
        let (dx, dy) = (self.x[DX], self.x[DY]);
        let mut h = Col::zeros();
        h[DX] = -sn / m;
        h[DY] = -cs / m;
        h[BAZ] = 1.0;
        h[TH] = (-cs * dx + sn * dy) / m;
        let innov = s.fz - ((-thrust - (sn * dx + cs * dy)) / m + self.x[BAZ]);
        let var = self.innov_var(&h, r);
        let ratio = test_ratio(innov, var, p.dist_gate);
        if self.status.applied_fz.record(innov, var, ratio, t) {
            self.update(&h, innov, r, Some(&[DX, DY]));
        }
    }

    // -------------------------------------------------------------- aiding

    /// A GNSS fix (received at `fix.t_usec`; valid `gps_delay` earlier).
    pub fn gnss(&mut self, fix: &GnssFix) -> Result<Fusion, NavReject> {
        let finite = [fix.x, fix.alt, fix.vx, fix.vy].iter().all(|v| v.is_finite());
        if !finite {
            self.status.gnss_refused += 1;
            return self.refuse(NavReject::NotFinite(Source::Gnss));
        }
        if !self.started {
            self.status.gnss_refused += 1;
            return self.refuse(NavReject::NotStarted(Source::Gnss));
        }
        if let Some(prev) = self.last_gnss_rx {
            if fix.t_usec <= prev {
                self.status.gnss_refused += 1;
                return self.refuse(NavReject::TimeBackwards {
                    sensor: Source::Gnss,
                    prev_usec: prev,
                    t_usec: fix.t_usec,
                });
            }
        }
        let valid = fix.t_usec.saturating_sub(self.p.gps_delay_us);
        if valid.saturating_add(LATE_TOLERANCE_US) < self.t_h {
            self.status.gnss_refused += 1;
            return self.refuse(NavReject::TooOld { sensor: Source::Gnss, late_us: self.t_h - valid });
        }
        self.last_gnss_rx = Some(fix.t_usec);
        self.status.gnss_received += 1;
        let queued = GnssFix { t_usec: valid, ..*fix };
        if self.gnss_ring.insert_sorted(queued, |f| f.t_usec).is_some() {
            self.status.dropped += 1;
            self.event(NavEvent::Dropped(Source::Gnss));
        }
        let before = self.status.gnss_x.fused + self.status.gnss_x.rejected + self.resets();
        self.fuse_due();
        self.update_status();
        let after = self.status.gnss_x.fused + self.status.gnss_x.rejected + self.resets();
        Ok(Fusion { valid_usec: valid, fused_now: after != before })
    }

    /// A barometric altitude (m, same origin as the GNSS altitude) sampled
    /// at `t_usec` (valid `baro_delay` earlier).
    pub fn baro(&mut self, t_usec: u64, alt_m: f64) -> Result<Fusion, NavReject> {
        if !alt_m.is_finite() {
            self.status.baro_refused += 1;
            return self.refuse(NavReject::NotFinite(Source::Baro));
        }
        if !self.started {
            self.status.baro_refused += 1;
            return self.refuse(NavReject::NotStarted(Source::Baro));
        }
        if let Some(prev) = self.last_baro_rx {
            if t_usec <= prev {
                self.status.baro_refused += 1;
                return self.refuse(NavReject::TimeBackwards { sensor: Source::Baro, prev_usec: prev, t_usec });
            }
        }
        let valid = t_usec.saturating_sub(self.p.baro_delay_us);
        if valid.saturating_add(LATE_TOLERANCE_US) < self.t_h {
            self.status.baro_refused += 1;
            return self.refuse(NavReject::TooOld { sensor: Source::Baro, late_us: self.t_h - valid });
        }
        self.last_baro_rx = Some(t_usec);
        self.status.baro_received += 1;
        if self.baro_ring.insert_sorted(Baro { t: valid, alt: alt_m }, |b| b.t).is_some() {
            self.status.dropped += 1;
            self.event(NavEvent::Dropped(Source::Baro));
        }
        let before = self.status.baro.fused + self.status.baro.rejected;
        self.fuse_due();
        self.update_status();
        Ok(Fusion { valid_usec: valid, fused_now: self.status.baro.fused + self.status.baro.rejected != before })
    }

    fn resets(&self) -> u32 {
        self.status.resets_horizontal + self.status.resets_vertical
    }

    /// Fuses the queued measurements the horizon has reached, oldest first.
    fn fuse_due(&mut self) {
        loop {
            let g = self.gnss_ring.oldest().filter(|f| f.t_usec <= self.t_h).map(|f| f.t_usec);
            let b = self.baro_ring.oldest().filter(|s| s.t <= self.t_h).map(|s| s.t);
            match (g, b) {
                (Some(tg), Some(tb)) if tb < tg => {
                    let s = self.baro_ring.pop().unwrap_or_default();
                    self.fuse_baro(s.alt);
                }
                (Some(_), _) => {
                    let f = self.gnss_ring.pop().unwrap_or_default();
                    self.fuse_gnss(&f);
                }
                (None, Some(_)) => {
                    let s = self.baro_ring.pop().unwrap_or_default();
                    self.fuse_baro(s.alt);
                }
                (None, None) => break,
            }
        }
    }

    fn timed_out(&self, t: Option<u64>, timeout: u64) -> bool {
        t.is_none_or(|t| self.t_h.saturating_sub(t) > timeout)
    }

    /// Sets state `i` to `z` with variance `var`, uncorrelated.
    fn reset_state(&mut self, i: usize, z: f64, var: f64) -> f64 {
        let delta = z - self.x[i];
        self.x[i] = z;
        for j in 0..N {
            self.cov[(i, j)] = 0.0;
            self.cov[(j, i)] = 0.0;
        }
        self.cov[(i, i)] = var;
        delta
    }

    /// Moves the output predictor's history with a reset of the filter
    /// (EKF2's output predictor resets), so the output does not slew.
    fn shift_output(&mut self, dp: Vector2<f64>, dv: Vector2<f64>) {
        self.out_ring.for_each_mut(|o| {
            o.p += dp;
            o.v += dv;
        });
        self.out.p += dp;
        self.out.v += dv;
        self.pos_integ = Vector2::zeros();
        self.vel_integ = Vector2::zeros();
    }

    /// After position state `i` was reset to a fix: the fix's correlated
    /// error `g` back to its prior (zero, σ `gm`), and the position's error
    /// (the fix's, −g − w) correlated with it.
    fn reset_gnss_error(&mut self, i: usize, g: usize, gm: f64) {
        self.reset_state(g, 0.0, gm * gm);
        self.cov[(i, i)] += gm * gm;
        self.cov[(i, g)] = -gm * gm;
        self.cov[(g, i)] = -gm * gm;
    }

    fn reset_horizontal(&mut self, f: &GnssFix, sp: f64, sv: f64, why: &'static str) {
        let dp = self.reset_state(X, f.x, sp * sp);
        if let Some((gh, _)) = self.p.gnss_gm() {
            self.reset_gnss_error(X, GX, gh);
        }
        let dv = self.reset_state(VX, f.vx, sv * sv);
        self.shift_output(Vector2::new(dp, 0.0), Vector2::new(dv, 0.0));
        self.t_hpos = Some(self.t_h);
        self.t_hvel = Some(self.t_h);
        self.status.gnss_x.rejecting_since_usec = None;
        self.status.gnss_vx.rejecting_since_usec = None;
        self.glitch = false;
        self.status.resets_horizontal += 1;
        self.event(NavEvent::Reset { what: why });
    }

    fn reset_vertical(&mut self, f: &GnssFix, sh: f64, svz: f64, why: &'static str) {
        let old_y = self.x[Y];
        let dp = self.reset_state(Y, f.alt, sh * sh);
        if let Some((_, gv)) = self.p.gnss_gm() {
            self.reset_gnss_error(Y, GY, gv);
        }
        let dv = self.reset_state(VY, f.vy, svz * svz);
        // the baro reads the same: its offset takes the jump
        if self.baro_initialised {
            self.x[BB] -= self.x[Y] - old_y;
        }
        self.shift_output(Vector2::new(0.0, dp), Vector2::new(0.0, dv));
        self.t_vert = Some(self.t_h);
        self.t_gnss_hgt = Some(self.t_h);
        self.status.gnss_alt.rejecting_since_usec = None;
        self.status.resets_vertical += 1;
        self.event(NavEvent::Reset { what: why });
    }

    fn fuse_gnss(&mut self, f: &GnssFix) {
        let p = self.p;
        let ok = |v: f64| v.is_finite() && v > 0.0;
        // EKF2: GNSS height noise max(vacc, 1.5 EKF2_GPS_P_NOISE), vertical
        // velocity variance 1.5² that of the horizontal; with the
        // correlated error modelled, what of eph/epv it does not explain
        let gm = p.gnss_gm();
        let (gh, gv) = gm.unwrap_or((0.0, 0.0));
        let sp = NavParams::gnss_white(f.eph, gh, p.gps_p_noise);
        let sh = NavParams::gnss_white(f.epv, gv, 1.5 * p.gps_p_noise);
        let sv = if ok(f.sacc) { f.sacc.max(p.gps_v_noise) } else { p.gps_v_noise };
        let svz = 1.5 * sv;
        let t = self.t_h;
        if self.gnss_started_at.is_none() {
            // EKF2 "starting GPS fusion": position and velocity reset to it
            self.reset_horizontal(f, sp, sv, "position and velocity to GNSS (GNSS start)");
            self.reset_vertical(f, sh, svz, "height and vertical velocity to GNSS (GNSS start)");
            self.gnss_started_at = Some(t);
            self.last_fix_h = Some(t);
            return;
        }
        // GNSS back after an outage longer than EKF2_NOAID_TOUT (no fix at
        // all, not fixes refused by the gate): EKF2 starts GNSS fusion again
        // with a reset to it, rather than fusing a dead-reckoned error away
        // at a large gain
        let resumed = self.last_fix_h.is_some_and(|t0| t.saturating_sub(t0) > p.noaid_timeout_us);
        self.last_fix_h = Some(t);
        if resumed {
            self.reset_horizontal(f, sp, sv, "position and velocity to GNSS (GNSS resumed)");
            return;
        }
        // gate every component against the prior, then fuse those that pass
        let e = |i: usize| {
            let mut h = Col::zeros();
            h[i] = 1.0;
            h
        };
        // GNSS position measures the position plus its correlated error
        // (zero and unknown to the filter when that is not modelled)
        let pos = |i: usize, g: usize| {
            let mut h = e(i);
            if gm.is_some() {
                h[g] = 1.0;
            }
            h
        };
        let tests = [
            (X, pos(X, GX), f.x, sp, p.gps_p_gate),
            (Y, pos(Y, GY), f.alt, sh, p.baro_gate),
            (VX, e(VX), f.vx, sv, p.gps_v_gate),
            (VY, e(VY), f.vy, svz, p.gps_v_gate),
        ];
        let mut pass = [false; 4];
        for (k, &(i, h, z, sd, gate)) in tests.iter().enumerate() {
            let innov = z - h.dot(&self.x);
            let var = self.innov_var(&h, sd * sd);
            let ratio = test_ratio(innov, var, gate);
            let st = match i {
                X => &mut self.status.gnss_x,
                Y => &mut self.status.gnss_alt,
                VX => &mut self.status.gnss_vx,
                _ => &mut self.status.gnss_vy,
            };
            pass[k] = st.record(innov, var, ratio, t);
            if i == Y {
                self.vert_pos_norm = innov / var.sqrt();
            }
            if i == VY {
                self.vert_vel_norm = innov / var.sqrt();
            }
            if !pass[k] {
                let what = ["GNSS position", "GNSS height", "GNSS velocity", "GNSS vertical velocity"][k];
                self.event(NavEvent::Rejected { what, test_ratio: ratio });
            }
        }
        for (k, &(_, h, z, sd, _)) in tests.iter().enumerate() {
            if pass[k] {
                let innov = z - h.dot(&self.x);
                self.update(&h, innov, sd * sd, self.aiding_mask());
            }
        }
        if pass[0] {
            self.t_hpos = Some(t);
        }
        if pass[2] {
            self.t_hvel = Some(t);
        }
        if pass[1] {
            self.t_gnss_hgt = Some(t);
        }
        if pass[1] || pass[3] {
            self.t_vert = Some(t);
        }
        self.glitch = !(pass[0] && pass[2]);
        self.check_vertical_accel();
        // EKF2 shouldResetGpsFusion: horizontal aiding (position and
        // velocity) failed for reset_timeout_max, or position alone for twice that
        let aiding_out =
            self.timed_out(self.t_hpos, p.reset_timeout_us) && self.timed_out(self.t_hvel, p.reset_timeout_us);
        if aiding_out || self.timed_out(self.t_hpos, 2 * p.reset_timeout_us) {
            self.reset_horizontal(f, sp, sv, "position and velocity to GNSS (fusion timeout)");
        }
        // GNSS is the height reference: height failing for hgt_timeout resets it
        if self.timed_out(self.t_gnss_hgt, p.hgt_timeout_us) {
            self.reset_vertical(f, sh, svz, "height to GNSS (height fusion timeout)");
        }
    }

    fn fuse_baro(&mut self, alt: f64) {
        let p = self.p;
        let r = p.baro_noise * p.baro_noise;
        let t = self.t_h;
        if !self.baro_initialised {
            // offset = baro − y: its error is −(y's error) plus the baro noise
            self.x[BB] = alt - self.x[Y];
            for j in 0..N {
                let c = -self.cov[(Y, j)];
                self.cov[(BB, j)] = c;
                self.cov[(j, BB)] = c;
            }
            self.cov[(BB, BB)] = self.cov[(Y, Y)] + r;
            self.baro_initialised = true;
            self.status.resets_baro += 1;
            self.event(NavEvent::Reset { what: "baro offset (baro start)" });
            return;
        }
        let mut h = Col::zeros();
        h[Y] = 1.0;
        h[BB] = 1.0;
        let innov = alt - (self.x[Y] + self.x[BB]);
        let var = self.innov_var(&h, r);
        let ratio = test_ratio(innov, var, p.baro_gate);
        if self.status.baro.record(innov, var, ratio, t) {
            self.update(&h, innov, r, self.aiding_mask());
            self.t_vert = Some(t);
            if self.gnss_started_at.is_none() {
                self.vert_pos_norm = innov / var.sqrt();
            }
        } else {
            self.event(NavEvent::Rejected { what: "baro height", test_ratio: ratio });
            if let Some(since) = self.status.baro.rejecting_since_usec {
                if t.saturating_sub(since) > p.hgt_timeout_us {
                    // the baro has drifted off the GNSS height: relearn its offset
                    self.baro_initialised = false;
                    self.status.baro.rejecting_since_usec = None;
                }
            }
        }
    }

    /// EKF2's bad vertical acceleration check (simplified: no clipping
    /// counter): the INS is falling or rising away from both the height
    /// and the vertical velocity measurements.
    fn check_vertical_accel(&mut self) {
        let (a, b) = (self.vert_pos_norm, self.vert_vel_norm);
        if a.abs() > VERT_INNOV_TEST_LIM && b.abs() > VERT_INNOV_TEST_LIM && a * b > 0.0 {
            self.t_bad_acc = Some(self.t_h);
        }
    }

    // ---------------------------------------------------- output predictor

    /// EKF2's complementary output filter (OutputPredictor::correctOutputStates):
    /// the output at the horizon's time is compared with the filter's state;
    /// the angle error becomes a per-step angle correction, the velocity and
    /// position errors a PI correction applied to the whole output history.
    fn correct_output(&mut self) {
        // the output history is one entry per IMU sample, like the horizon's
        let mut o = None;
        while let Some(e) = self.out_ring.oldest().copied() {
            if e.t > self.t_h {
                break;
            }
            self.out_ring.pop();
            o = Some(e);
        }
        let Some(o) = o.filter(|o| o.t == self.t_h) else { return };
        let p = self.p;
        let dt = self.h_dt.max(1e-6);
        let lag = (self.status.now_usec.saturating_sub(self.t_h) as f64 * 1e-6).max(dt);
        self.att_corr = wrap_angle(self.x[TH] - o.th) * 0.5 * dt / lag;
        // at most the whole error in one step (a step longer than the time
        // constant, after an IMU gap: `clamp(dt, 10)` would panic past 10 s)
        let vel_gain = dt / p.tau_vel.max(dt);
        let pos_gain = dt / p.tau_pos.max(dt);
        let ve = Vector2::new(self.x[VX], self.x[VY]) - o.v;
        let pe = Vector2::new(self.x[X], self.x[Y]) - o.p;
        self.vel_integ += ve;
        self.pos_integ += pe;
        let vc = ve * vel_gain + self.vel_integ * (vel_gain * vel_gain * 0.1);
        let pc = pe * pos_gain + self.pos_integ * (pos_gain * pos_gain * 0.1);
        self.out_ring.for_each_mut(|o| {
            o.v += vc;
            o.p += pc;
        });
        self.out.v += vc;
        self.out.p += pc;
    }

    // -------------------------------------------------------------- output

    /// The estimate at the newest IMU sample's time (None before the first).
    pub fn estimate(&self) -> Option<NavEstimate> {
        self.started.then(|| {
            let rate = -(self.out_prev.q - self.x[BQ]);
            self.make_estimate(self.out.t, self.out.p, self.out.th, self.out.v, rate)
        })
    }

    /// The filter's own state at the delayed horizon (no prediction).
    pub fn delayed(&self) -> Option<NavEstimate> {
        self.started.then(|| {
            let rate = -(self.h_prev.q - self.x[BQ]);
            let x = &self.x;
            self.make_estimate(self.t_h, Vector2::new(x[X], x[Y]), x[TH], Vector2::new(x[VX], x[VY]), rate)
        })
    }

    fn make_estimate(&self, t: u64, p: Vector2<f64>, th: f64, v: Vector2<f64>, rate: f64) -> NavEstimate {
        let x = &self.x;
        let sd = |i: usize| self.cov[(i, i)].max(0.0).sqrt();
        NavEstimate {
            t_usec: t,
            state: State::new(p.x, p.y, th, v.x, v.y, rate),
            disturbance: Vector2::new(x[DX], x[DY]),
            accel_bias: Vector2::new(x[BAX], x[BAZ]),
            gyro_bias: x[BQ],
            baro_bias: x[BB],
            pos_sd: Vector2::new(sd(X), sd(Y)),
            vel_sd: Vector2::new(sd(VX), sd(VY)),
            theta_sd: sd(TH),
        }
    }

    /// The covariance at the horizon (state order [`idx`]).
    pub fn covariance(&self) -> &SMatrix<f64, N, N> {
        &self.cov
    }

    fn update_status(&mut self) {
        let p = self.p;
        let sd = |i: usize| self.cov[(i, i)].max(0.0).sqrt();
        let st = &mut self.status;
        st.pos_horiz_accuracy = sd(X);
        st.pos_vert_accuracy = sd(Y);
        st.vel_ratio = st.gnss_vx.test_ratio_filtered.max(st.gnss_vy.test_ratio_filtered).max(0.0).sqrt();
        st.pos_horiz_ratio = st.gnss_x.test_ratio_filtered.max(0.0).sqrt();
        st.pos_vert_ratio = st.gnss_alt.test_ratio_filtered.max(st.baro.test_ratio_filtered).max(0.0).sqrt();
        st.dead_reckoning_us = self.t_hpos.map(|t| self.t_h.saturating_sub(t));
        let mut fl = 0u16;
        if self.started {
            let recent = |t: Option<u64>, to: u64| t.is_some_and(|t| self.t_h.saturating_sub(t) <= to);
            if sd(TH) <= p.att_sd_max {
                fl |= flags::ATTITUDE;
            }
            let hvel_aided = recent(self.t_hpos, p.noaid_timeout_us) || recent(self.t_hvel, p.noaid_timeout_us);
            if hvel_aided && sd(VX) <= p.vel_fs_evh {
                fl |= flags::VELOCITY_HORIZ;
            }
            if recent(self.t_vert, p.hgt_timeout_us) && sd(VY) <= p.vel_fs_evh {
                fl |= flags::VELOCITY_VERT;
            }
            if recent(self.t_hpos, p.noaid_timeout_us) && sd(X) <= p.pos_fs_eph {
                fl |= flags::POS_HORIZ_ABS;
            }
            if fl & flags::VELOCITY_HORIZ != 0 && sd(X) <= p.pos_fs_eph {
                fl |= flags::POS_HORIZ_REL;
            }
            let hgt =
                recent(self.t_gnss_hgt, p.hgt_timeout_us) || recent(self.status.baro.last_fused_usec, p.hgt_timeout_us);
            if hgt && sd(Y) <= p.hgt_fs_epv {
                fl |= flags::POS_VERT_ABS;
            }
            let rx = self.last_gnss_rx.is_some_and(|t| self.status.now_usec.saturating_sub(t) <= p.reset_timeout_us);
            if rx {
                fl |= flags::PRED_POS_HORIZ_REL | flags::PRED_POS_HORIZ_ABS;
            }
            if self.glitch {
                fl |= flags::GPS_GLITCH;
            }
            let now = self.status.now_usec.max(self.t_h);
            if self.t_bad_acc.is_some_and(|t| now.saturating_sub(t) <= BADACC_PROBATION_US) {
                fl |= flags::ACCEL_ERROR;
            }
        }
        self.status.flags = fl;
    }

    /// Whether the filter is fit to fly on: [`Self::prearm_check`] passes.
    pub fn converged(&self) -> bool {
        self.prearm_check().is_ok()
    }

    /// PX4-style pre-arm checks of the estimate (COM_ARM_EKF_*; accuracies).
    pub fn prearm_check(&self) -> Result<(), PrearmError> {
        let p = &self.p;
        let st = &self.status;
        if !self.started {
            return Err(PrearmError::NotStarted);
        }
        if st.flags & flags::ATTITUDE == 0 {
            return Err(PrearmError::Attitude);
        }
        let Some(t0) = self.gnss_started_at else { return Err(PrearmError::NoGnss) };
        if st.flags & flags::POS_HORIZ_ABS == 0 {
            return Err(if st.pos_horiz_accuracy > p.pos_fs_eph {
                PrearmError::PosAccuracy(st.pos_horiz_accuracy)
            } else {
                PrearmError::NoGnss
            });
        }
        if st.flags & flags::GPS_GLITCH != 0 {
            return Err(PrearmError::Glitch);
        }
        if st.flags & flags::ACCEL_ERROR != 0 {
            return Err(PrearmError::AccelError);
        }
        let since = self.t_h.saturating_sub(t0);
        if since < p.arm_gnss_time_us {
            return Err(PrearmError::GnssSettling(since as f64 * 1e-6));
        }
        if st.vel_ratio > p.arm_vel_ratio {
            return Err(PrearmError::VelRatio(st.vel_ratio));
        }
        if st.pos_horiz_ratio > p.arm_pos_ratio {
            return Err(PrearmError::PosRatio(st.pos_horiz_ratio));
        }
        if st.pos_vert_ratio > p.arm_hgt_ratio {
            return Err(PrearmError::HgtRatio(st.pos_vert_ratio));
        }
        if st.pos_horiz_accuracy > p.pos_fs_eph {
            return Err(PrearmError::PosAccuracy(st.pos_horiz_accuracy));
        }
        if st.pos_vert_accuracy > p.hgt_fs_epv {
            return Err(PrearmError::HgtAccuracy(st.pos_vert_accuracy));
        }
        let evh = self.cov[(VX, VX)].max(self.cov[(VY, VY)]).sqrt();
        if evh > p.vel_fs_evh {
            return Err(PrearmError::VelAccuracy(evh));
        }
        Ok(())
    }

    /// Whether the horizontal position may be used (PX4: the local position
    /// is invalid once its accuracy exceeds COM_POS_FS_EPH, and EKF2 stops
    /// reporting it after EKF2_NOAID_TOUT of dead reckoning): POS_HORIZ_ABS
    /// or POS_HORIZ_REL.
    pub fn position_valid(&self) -> bool {
        self.status.flags & (flags::POS_HORIZ_ABS | flags::POS_HORIZ_REL) != 0
    }
}

#[cfg(test)]
mod abl_tests {
    use super::*;

    /// EKF2_ABL_GYRLIM: past 3 rad/s (low-passed over 0.5 s) GNSS and the
    /// baro correct everything but the accelerometer biases; at rest again
    /// they learn them again.
    #[test]
    fn accelerometer_bias_learning_is_inhibited_in_violent_motion() {
        let mut f = NavFilter::new(NavParams::default());
        let sample = |t, q| ImuSample { t_usec: t, fx: 0.0, fz: -9.81, q };
        let mut t = 0;
        for _ in 0..100 {
            t += 10_000;
            let _ = f.imu(&sample(t, 0.0), None);
        }
        assert!(f.aiding_mask().is_none(), "learning at rest");
        for _ in 0..200 {
            t += 10_000;
            let _ = f.imu(&sample(t, 5.0), None);
        }
        let m = f.aiding_mask().expect("inhibited at 5 rad/s");
        assert!(!m.contains(&BAX) && !m.contains(&BAZ) && m.contains(&X) && m.contains(&TH));
        let before = (f.x[BAX], f.x[BAZ], f.x[X]);
        let mut h = Col::zeros();
        h[X] = 1.0;
        f.cov[(X, BAX)] = 0.01;
        f.cov[(BAX, X)] = 0.01;
        f.update(&h, 1.0, 0.01, f.aiding_mask());
        assert_eq!((f.x[BAX], f.x[BAZ]), (before.0, before.1), "the biases were corrected");
        assert!(f.x[X] != before.2, "the position was not");
        for _ in 0..300 {
            t += 10_000;
            let _ = f.imu(&sample(t, 0.0), None);
        }
        assert!(f.aiding_mask().is_none(), "learning again at rest");
    }

    /// The sparse `F P Fᵀ` is the dense product, for the INS's Jacobian
    /// and for one too dense for the sparse path.
    #[test]
    fn the_sparse_congruence_is_the_product() {
        let mut p = Mat::zeros();
        for i in 0..N {
            for j in 0..N {
                p[(i, j)] = ((i * 7 + j * 3) % 11) as f64 * 0.1 + if i == j { 2.0 } else { 0.0 };
            }
        }
        let p = p * p.transpose();
        let mut f = Mat::identity();
        for (r, c, v) in [(TH, BQ, 0.01), (VX, TH, 0.098), (X, VX, 0.01), (VY, BAZ, -0.01), (X, TH, 4e-4)] {
            f[(r, c)] = v;
        }
        let dense = f * p * f.transpose();
        assert!((sparse_congruence(&f, &p) - dense).norm() <= 1e-12 * dense.norm());
        let g = Mat::from_fn(|i, j| 0.01 * ((i + 2 * j) % 5) as f64) + Mat::identity();
        let dense = g * p * g.transpose();
        assert!((sparse_congruence(&g, &p) - dense).norm() <= 1e-12 * dense.norm());
    }
}
