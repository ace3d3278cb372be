//! Planar navigation filter: position, velocity and pitch from the IMU,
//! GNSS and the barometer (issue 23, "Flying from sensors"). Pure: no I/O,
//! no clocks (time is the samples' `t_usec`), no allocation per step.
//!
//! ```text
//! IMU (250 Hz) ─▶ ring ─▶ EKF at the delayed horizon (now − max delay) ◀─ GNSS, baro rings
//!        │                       │ (predict, then fuse what the horizon reached)
//!        └──▶ output predictor (now) ◀── complementary correction toward the EKF
//! ```
//!
//! - [`filter`]: [`NavFilter`], an extended Kalman filter on the total state
//!   `[x, y, θ, ẋ, ẏ, b_ax, b_az, b_q, b_baro, d_x, d_y]` (docs/NAVIGATION.md).
//! - [`horizon`]: the fixed-capacity rings of the fused-time horizon.
//! - [`imu_check`]: the IMU's health as PX4's sensor voting judges it
//!   (stale, timed out).
//! - [`limit`]: the steady-state error of the optimal linear estimator at
//!   hover (a Riccati equation), the floor the filter is measured against.
//!
//! Inputs are this module's own plain structs ([`ImuSample`], [`GnssFix`]);
//! MAVLink HIL_SENSOR / HIL_GPS convert to them at integration.

pub mod filter;
pub mod horizon;
pub mod imu_check;
pub mod limit;

#[cfg(test)]
mod tests;

pub use filter::{
    Fusion, MeasurementStatus, NavEstimate, NavEvent, NavFilter, NavInit, NavParams, NavReject, NavStatus, PrearmError,
    Source,
};
pub use imu_check::{ImuChange, ImuCheck, ImuFault};
pub use limit::{hover_filter_rms, hover_position_limit, Limit, Rates, SensorNoise};

/// One IMU sample in the body FRD frame, as HIL_SENSOR carries it: the
/// specific force (what the accelerometer reads: `a − g`, m/s²) along body
/// x (forward) and z (down), and the pitch rate about body y (rad/s,
/// nose up positive: `q = −θ̇`), at `t_usec` (µs, the sample's time).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    pub t_usec: u64,
    pub fx: f64,
    pub fz: f64,
    pub q: f64,
}

/// One GNSS fix in the planar frame, stamped with the time it was received
/// (`t_usec`, µs); the filter takes it as valid `gnss_delay` earlier, as
/// EKF2 does with EKF2_GPS_DELAY.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GnssFix {
    pub t_usec: u64,
    /// North (planar x, m) from the origin the caller chose.
    pub x: f64,
    /// Altitude above the same origin (planar y, m, up).
    pub alt: f64,
    /// North and up velocity (m/s).
    pub vx: f64,
    pub vy: f64,
    /// The receiver's horizontal and vertical position accuracy (1σ, m)
    /// and speed accuracy (1σ, m/s); 0 or NaN when it does not say.
    pub eph: f64,
    pub epv: f64,
    pub sacc: f64,
}

impl GnssFix {
    /// The filter's fix of a decoded HIL_GPS ([`planar_sim::px4sim::gnss_of`]),
    /// received at `t_usec`; `None` when the receiver does not know its
    /// velocity (the filter fuses position and velocity together).
    pub fn of_hil(fix: &planar_sim::px4sim::GnssFix, t_usec: u64) -> Option<Self> {
        let [vx, vy] = fix.velocity?;
        Some(Self { t_usec, x: fix.x, alt: fix.altitude, vx, vy, eph: fix.eph, epv: fix.epv, sacc: f64::NAN })
    }
}

/// ESTIMATOR_STATUS_FLAGS bits (MAVLink common.xml), as the filter sets
/// them; the rules are at [`NavStatus::flags`].
pub mod flags {
    pub const ATTITUDE: u16 = 1;
    pub const VELOCITY_HORIZ: u16 = 2;
    pub const VELOCITY_VERT: u16 = 4;
    pub const POS_HORIZ_REL: u16 = 8;
    pub const POS_HORIZ_ABS: u16 = 16;
    pub const POS_VERT_ABS: u16 = 32;
    pub const POS_VERT_AGL: u16 = 64;
    pub const CONST_POS_MODE: u16 = 128;
    pub const PRED_POS_HORIZ_REL: u16 = 256;
    pub const PRED_POS_HORIZ_ABS: u16 = 512;
    pub const GPS_GLITCH: u16 = 1024;
    pub const ACCEL_ERROR: u16 = 2048;
    /// A full solution: attitude, velocity, relative and absolute
    /// position, and both predicted positions (what a healthy filter with
    /// GNSS sets, and what a handed-in state is reported as).
    pub const SOLUTION: u16 = ATTITUDE
        | VELOCITY_HORIZ
        | VELOCITY_VERT
        | POS_HORIZ_REL
        | POS_HORIZ_ABS
        | POS_VERT_ABS
        | PRED_POS_HORIZ_REL
        | PRED_POS_HORIZ_ABS;
}
