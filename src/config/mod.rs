//! Every gain and limit, with units and defaults, loaded from TOML: a leaf
//! of the crate (it imports only the model).
//!
//! The defaults are written once, in the `Default` impls below; each field's
//! key, MAVLink name, unit, range and meaning once, in [`table`], which
//! drives validation (TOML and MAVLink alike), the MAVLink parameter
//! protocol and the generated `docs/PARAMETERS.md`.

pub mod table;

use planar_sim::motors::{LayoutError, MotorLayout};
use planar_sim::PlanarParams;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("config {path}: {source}")]
    Parse { path: String, source: toml::de::Error },
    /// A field outside its range (the table's), or a rule between fields.
    #[error("config field `{field}` = {value}: {reason}")]
    Invalid { field: &'static str, value: f64, reason: String },
}

/// Gains of the cascaded CLF-QP controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Position CLF weight k₁ on e_x (N/m = kg/s²), > 0.
    pub k1: f64,
    /// Desired-velocity gain c in v_d = v_ref − c (p − p_ref) (1/s), > 0.
    pub c: f64,
    /// Position CLF decay rate η₁ (1/s), > 0.
    pub eta1: f64,
    /// Diagonal of the position QP weight Q (dimensionless), each > 0.
    pub q: [f64; 2],
    /// Orientation CLF weight k₂ on θ − θ_c (N·m/rad), > 0.
    pub k2: f64,
    /// Orientation CLF decay rate η₂ (1/s), > 0.
    pub eta2: f64,
    /// Weight λ₁ on (F − F_c)² in the orientation QP (1/N² relative to 1/(N·m)²), > 0.
    pub lambda1: f64,
    /// Weight λ₂ on the slack δ² in the orientation QP, > 0.
    pub lambda2: f64,
    /// Tilt limit on θ_c (rad), in (0, π/2).
    pub tilt_max: f64,
    /// Floor on the vertical component of the commanded thrust vector (N), > 0.
    pub thrust_y_min: f64,
    /// Enforce per-rotor limits 0 ≤ uᵢ ≤ rotor_thrust_max in the orientation QP.
    pub rotor_limits: bool,
    /// Feed-forward of the reference in the objectives (ERRATA.md); `false` is the paper's zero-force objective.
    pub feedforward: bool,
    /// Saturation-aware position level: the position QP's force is kept
    /// inside the thrust polygon (tilt limit, T_y floor, `thrust_fraction` of
    /// F_max) as hard rows, and when the CLF decrease cannot be had there the
    /// largest decrease there is is taken. `false`: the CLF row alone, then the clamps.
    pub saturation_aware: bool,
    /// Share of F_max the position level may ask for, leaving the rest for torque, in (0, 1].
    pub thrust_fraction: f64,
    /// Deceleration of the approach profile far from the reference (m/s²), > 0 (`inf`: unshaped CLF).
    pub approach_accel: f64,
    /// Cap on the approach speed toward the reference (m/s), > 0 (`inf`: none).
    pub approach_speed: f64,
    /// Share of the angular acceleration M_max/J the attitude approach profile may use to stop, > 0 (`inf`: unshaped).
    pub attitude_approach_fraction: f64,
    /// Pole λ of the fence barriers (1/s): `ḧ + 2λḣ + λ²h ≥ 0`; the vehicle
    /// closes on a fence face at most at λ times its distance.
    pub barrier_rate: f64,
    /// Distance the barriers hold the vehicle's model from the fence (m),
    /// covering the attitude lag and the estimate's error.
    pub barrier_margin: f64,
    /// First-order time constant of the rotors (s), 0 … 0.2: the
    /// estimator runs them lagging and the orientation level leads its
    /// command by it (`F_c = F* + τ Ḟ*`, `M_c = M* + τ Ṁ*`); 0: instant rotors.
    pub motor_tau: f64,
    /// Softening speed of the position CLF row (m/s; 0: the paper's hard
    /// row), see `control::cascade::soften`.
    pub position_softening: f64,
    /// Evaluate the law at the middle of the step the input is held over
    /// (the state predicted there, the reference taken there), so that the
    /// held input is the law's mean over the step (false: at its start, as
    /// the paper does).
    pub midpoint: bool,
    /// The orientation QP stays closest to the torque on its CLF row's
    /// boundary (the one that makes V_θ decay at exactly η₂), so that
    /// inside the actuator polygon the attitude law is one smooth feedback
    /// (false: closest to the feed-forward J θ̈_c, and the row corrects only
    /// when that alone decreases V_θ too slowly, as the paper's QP does).
    pub attitude_nominal: bool,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            k1: 16.0,
            c: 4.0,
            eta1: 10.0,
            q: [1.0, 1.0],
            k2: 200.0,
            eta2: 60.0,
            lambda1: 100.0,
            lambda2: 1.0e6,
            tilt_max: 60f64.to_radians(),
            thrust_y_min: 1.0,
            rotor_limits: false,
            feedforward: true,
            saturation_aware: true,
            thrust_fraction: 0.9,
            approach_accel: 5.0,
            approach_speed: 5.0,
            attitude_approach_fraction: 0.5,
            barrier_rate: 4.0,
            barrier_margin: 0.3,
            motor_tau: 0.0,
            position_softening: 0.0,
            midpoint: true,
            attitude_nominal: false,
        }
    }
}

/// How targets become smooth references.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReferenceConfig {
    /// Speed limit of generated paths (m/s), > 0.
    pub speed_max: f64,
    /// Acceleration limit of generated paths (m/s²), > 0.
    pub accel_max: f64,
    /// Jerk limit of generated paths (m/s³), > 0: bounds how fast the thrust
    /// direction must turn, hence the torque a path needs.
    pub jerk_max: f64,
    /// Fraction of the controller's tilt and thrust limits a path may use, in (0, 1].
    pub limit_margin: f64,
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        Self { speed_max: 20.0, accel_max: 12.0, jerk_max: 10.0, limit_margin: 0.9 }
    }
}

/// The smallest sensor noise the controller is told (a fraction of the
/// reference noise), see [`Config::told_noise`].
pub const TOLD_NOISE_FLOOR: f64 = 0.01;

/// The largest orientation CLF rate η₂ (1/s) with noisy sensors, see
/// [`Config::told_noise`]: each 1/s of it is 3.6 N·m/rad more of the
/// attitude noise in the torque.
pub const TOLD_NOISE_ETA2: f64 = 40.0;

/// The state estimator in front of the cascade (`control::estimator`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilterConfig {
    /// Use the filter (false: the controller sees the raw measurement; the
    /// disturbance is still learned from the innovation).
    pub enabled: bool,
    /// Standard deviation of the measured x, y (m, per sample) the
    /// Kalman gains are designed for.
    pub position_noise: f64,
    /// The same for θ (rad).
    pub angle_noise: f64,
    /// The same for ẋ, ẏ (m/s).
    pub velocity_noise: f64,
    /// The same for θ̇ (rad/s).
    pub rate_noise: f64,
    /// Density of the random walk of the disturbance force (N/s/√Hz): how
    /// fast the disturbance observer follows a change; 0 disables it.
    pub disturbance_noise: f64,
    /// Bound on each component of the disturbance estimate (N), > 0.
    pub disturbance_max: f64,
    /// Rate (1/s) at which the thrust effectiveness (model mass / plant
    /// mass) is learned from the velocity error along the thrust; 0: not
    /// adapted (the force observer takes all of it).
    pub thrust_gain_rate: f64,
    /// The same for the torque effectiveness (model inertia / plant
    /// inertia), from the pitch-rate error; 0: not adapted.
    pub torque_gain_rate: f64,
    /// How late the measured state arrives (s), 0 … 0.3: the estimator
    /// predicts over it with the inputs sent since; 0: on time.
    pub delay: f64,
    /// Density of the acceleration the model does not explain (m/s²/√Hz).
    /// It includes the pitch estimate's error, which tilts the thrust the
    /// model assumes (g × 1.5 mrad at the reference noise).
    pub accel_noise: f64,
    /// Density of the angular acceleration the model does not explain
    /// (rad/s²/√Hz).
    pub angular_accel_noise: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            position_noise: 0.01,
            angle_noise: 0.01,
            velocity_noise: 0.05,
            rate_noise: 0.05,
            disturbance_noise: 0.004,
            disturbance_max: 5.0,
            thrust_gain_rate: 1.0,
            torque_gain_rate: 0.0,
            delay: 0.0,
            accel_noise: 0.005,
            angular_accel_noise: 0.01,
        }
    }
}

/// Ground-station-side settings of the vehicle: failsafe timeouts, takeoff
/// and landing, target sanity limits, and where its plane is on the Earth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleSettings {
    /// Offboard target stream loss timeout (s), PX4's COM_OF_LOSS_T.
    pub offboard_loss_timeout: f64,
    /// A plant state older than this (s) is not fresh enough to arm on.
    pub plant_stale: f64,
    /// Takeoff height above home (m), PX4's MIS_TAKEOFF_ALT.
    pub takeoff_altitude: f64,
    pub takeoff_speed: f64,
    pub land_speed: f64,
    /// Targets farther than this from home (m), or faster than
    /// `target_speed_max`, are refused as absurd.
    pub target_distance_max: f64,
    pub target_speed_max: f64,
    pub target_accel_max: f64,
    /// Home latitude, longitude (deg) and altitude AMSL (m).
    pub home_lat: f64,
    pub home_lon: f64,
    pub home_alt: f64,
    /// Heading of the vertical plane (deg from north): planar +x points this way.
    pub plane_heading_deg: f64,
    /// Largest distance of a mission item from the plane (m).
    pub plane_tolerance: f64,
    /// A plant state farther than this (m) from where the last one could
    /// have got to in the time between them is a fault, not flown on.
    pub position_jump_max: f64,
    /// AUTO.RTL's return height above home (m), PX4's RTL_RETURN_ALT.
    pub rtl_return_alt: f64,
    /// Data-link loss timeout (s), PX4's COM_DL_LOSS_T.
    pub dl_loss_timeout: f64,
    /// Data-link loss action, PX4's NAV_DLL_ACT (0 none, 1 hold, 2 return, 3 land, 6 disarm when landed).
    pub dll_action: u8,
    /// Modes exempt from the data-link loss action, PX4's COM_DLL_EXCEPT (1 mission, 2 hold, 4 offboard).
    pub dll_except: u8,
    /// Offboard loss action, PX4's COM_OBL_RC_ACT (3 return, 4 land, else hold).
    pub obl_action: u8,
    /// Position-loss failsafe delay (s), PX4's COM_POS_FS_DELAY: flown from
    /// the navigation filter, an invalid horizontal position this long
    /// (armed, airborne) lands.
    pub pos_fs_delay: f64,
    /// Path limits by axis, PX4's: horizontal speed and acceleration
    /// (MPC_XY_VEL_MAX, MPC_ACC_HOR_MAX), climb and descent speeds
    /// (MPC_Z_VEL_MAX_UP / _DN) and accelerations (MPC_ACC_UP_MAX / _DOWN_MAX).
    pub xy_vel_max: f64,
    pub acc_hor_max: f64,
    pub z_vel_max_up: f64,
    pub z_vel_max_dn: f64,
    pub acc_up_max: f64,
    pub acc_down_max: f64,
    /// What a fence breach, or a target outside the fence, does: PX4's
    /// GF_ACTION (0 none, 1 warning, 2 hold, 3 return, 5 land).
    pub fence_action: u8,
    /// Largest horizontal distance from home (m), PX4's GF_MAX_HOR_DIST; 0: none.
    pub fence_max_hor: f64,
    /// Largest height above home (m), PX4's GF_MAX_VER_DIST; 0: none.
    pub fence_max_ver: f64,
    /// The fence's floor above home (m) except while taking off and landing; 0: none.
    pub fence_floor: f64,
}

impl Default for VehicleSettings {
    fn default() -> Self {
        Self {
            offboard_loss_timeout: 1.0,
            plant_stale: 0.5,
            takeoff_altitude: 2.5,
            takeoff_speed: 1.5,
            land_speed: 0.7,
            target_distance_max: 10_000.0,
            target_speed_max: 50.0,
            target_accel_max: 50.0,
            // PX4 SITL's default home.
            home_lat: 47.397742,
            home_lon: 8.545594,
            home_alt: 488.0,
            plane_heading_deg: 0.0,
            plane_tolerance: 1.0,
            position_jump_max: 1.0,
            rtl_return_alt: 60.0,
            dl_loss_timeout: 10.0,
            dll_action: 0,
            dll_except: 0,
            obl_action: 0,
            pos_fs_delay: 1.0,
            // PX4's defaults
            xy_vel_max: 12.0,
            acc_hor_max: 5.0,
            z_vel_max_up: 3.0,
            z_vel_max_dn: 1.5,
            acc_up_max: 4.0,
            acc_down_max: 3.0,
            fence_action: 2,
            fence_max_hor: 0.0,
            fence_max_ver: 0.0,
            fence_floor: 0.5,
        }
    }
}

/// The navigation filter's noises and GNSS delay (flown from sensors,
/// docs/NAVIGATION.md), as PX4's EKF2 parameters in EKF2's units and with
/// its defaults. EKF2 takes a GNSS fix's own accuracy (eph, sacc) when it
/// is larger than these floors, so a simulator that claims a 1 m eph is
/// fused as a 1 m sensor whatever they say.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NavSettings {
    /// EKF2_ACC_NOISE (m/s²): accelerometer noise per 10 ms prediction.
    pub acc_noise: f64,
    /// EKF2_GYR_NOISE (rad/s).
    pub gyr_noise: f64,
    /// EKF2_ACC_B_NOISE (m/s³): accelerometer bias process noise.
    pub acc_b_noise: f64,
    /// EKF2_GYR_B_NOISE (rad/s²).
    pub gyr_b_noise: f64,
    /// EKF2_GPS_P_NOISE (m): GNSS position noise floor.
    pub gps_p_noise: f64,
    /// EKF2_GPS_V_NOISE (m/s): GNSS velocity noise floor.
    pub gps_v_noise: f64,
    /// EKF2_BARO_NOISE (m).
    pub baro_noise: f64,
    /// EKF2_GPS_DELAY (ms): how old a fix is when it arrives.
    pub gps_delay: f64,
    /// EKF2_TAU_VEL, EKF2_TAU_POS (s): the output predictor's time
    /// constants (how fast the estimate flown follows the filter's).
    pub tau_vel: f64,
    pub tau_pos: f64,
    /// The baro offset's random walk (m/s/√Hz); PX4's is a constant
    /// (`baro_bias_nsd`, 0.13), this filter's default 0.05.
    pub baro_b_noise: f64,
    /// The GNSS position's correlated error, modelled as a Gauss–Markov
    /// state (ours; EKF2 takes GNSS for white): its stationary 1σ
    /// horizontally and in height (m) and its correlation time (s); 0 s
    /// (the default): off, EKF2's white GNSS.
    pub gps_gm_h: f64,
    pub gps_gm_v: f64,
    pub gps_gm_tau: f64,
}

impl Default for NavSettings {
    fn default() -> Self {
        Self {
            acc_noise: 0.35,
            gyr_noise: 0.015,
            acc_b_noise: 0.003,
            gyr_b_noise: 0.001,
            gps_p_noise: 0.5,
            gps_v_noise: 0.3,
            baro_noise: 3.5,
            gps_delay: 110.0,
            tau_vel: 0.25,
            tau_pos: 0.25,
            baro_b_noise: 0.05,
            gps_gm_h: 0.0,
            gps_gm_v: 0.0,
            gps_gm_tau: 0.0,
        }
    }
}

/// The whole configuration file.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub model: PlanarParams,
    pub controller: ControllerConfig,
    pub reference: ReferenceConfig,
    pub estimator: FilterConfig,
    pub vehicle: VehicleSettings,
    /// PX4's motors (CA_ROTOR_COUNT, CA_ROTORn_PX, CA_ROTORn_CT,
    /// THR_MDL_FAC): what the outputs drive on PX4's simulator API, and the
    /// controller's rotor polygon there ([`planar_sim::motors`]).
    pub motors: MotorLayout,
    /// The navigation filter's EKF2 noises and delay (flown from sensors).
    pub nav: NavSettings,
}

impl Config {
    /// The model the controller flies on PX4's simulator API: the
    /// layout's arm and per-rotor limit, the rotor polygon in force, and
    /// as M_MAX the torque the rotors give at hover, `(L/2)·min(mg, 2T −
    /// mg)` (2.45 N·m for the default layout): the attitude law's approach
    /// profile and the floor recovery plan with the torque there is, not
    /// with the model's box (with 20 N·m the attitude law asks for torque
    /// the rotors cannot give at hover and rings between the polygon's
    /// corners).
    ///
    /// Both levels are slowed to match. The position loop (time-scale
    /// separation of the cascade): the thrust vector turns with the pitch,
    /// whose angular acceleration is now `r = M_MAX / torque_max` times the
    /// one the gains were set for, so the time it takes to turn it grows as
    /// `1/√r`; the position loop's rate `c` is scaled by `√r` and its
    /// stiffness `k₁` by `r` (the same law on a time scale `1/√r` longer).
    /// Left as set, the position loop (√k₁ = 4 /s, η₁ = 10 /s) is faster than
    /// the torque-limited attitude can turn the thrust (about 1 s for a
    /// reversal at 2.45 N·m): a small tracking error at a braking grows
    /// through the torque limit into a sustained limit cycle, θ swinging
    /// ±1 rad between the tilt limits (tests/nav_closed_loop.rs). The
    /// decrease rate `η₁` is scaled by `r^⅙` and the attitude level's rates
    /// by `∛r` (`k₂·∛r²`, `η₂·∛r`), exponents set by measurement flying
    /// from sensors (docs/NAVIGATION.md, "How good"): left at the model's
    /// gains the attitude law saturates on sensor noise (torque p-p 2.6 of
    /// 4.9 N·m at hover) and the position loop at `η₁·√r` lets the
    /// estimate's corrections through as position error (hover 1.66× the
    /// limit over 12 seeds; 1.50× so), with a gain margin of 2 on the
    /// position rates and 2.5 on `η₁` before the limit cycle.
    pub fn with_motors(&self) -> Config {
        let mut c = *self;
        if let Ok(m) = self.motors.model(&self.model) {
            let hover = m.hover_thrust();
            let at_hover = 0.5 * m.arm_length * hover.min(2.0 * m.rotor_thrust_max - hover);
            c.model = m;
            c.model.torque_max = at_hover.min(m.torque_max);
            c.controller.rotor_limits = true;
            let r = c.model.torque_max / self.model.torque_max;
            if r > 0.0 && r < 1.0 {
                let s = r.cbrt();
                c.controller.k1 *= r;
                c.controller.c *= r.sqrt();
                c.controller.eta1 *= s.sqrt();
                c.controller.k2 *= s * s;
                c.controller.eta2 *= s;
            }
        }
        c
    }

    /// Every field in its range ([`table::SETTINGS`]), then the rules
    /// between fields; the first violation names its field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for s in table::SETTINGS {
            s.check(s.get(self))?;
        }
        if let Err(e) = self.motors.planar() {
            let (field, value) = match e {
                LayoutError::Count(n) => ("motors.count", n as f64),
                LayoutError::Ct(_, v) => ("motors.ct", v),
                LayoutError::Px(_, v) => ("motors.px", v),
                LayoutError::Curve(v) => ("motors.thr_mdl_fac", v),
                LayoutError::Asymmetric { front_px, .. } => ("motors.px", front_px),
            };
            return Err(ConfigError::Invalid { field, value, reason: e.to_string() });
        }
        let hover = self.model.hover_thrust();
        if hover >= self.model.thrust_max {
            return Err(ConfigError::Invalid {
                field: "model.thrust_max",
                value: self.model.thrust_max,
                reason: "must exceed the hover thrust m·g".into(),
            });
        }
        if self.controller.thrust_fraction * self.model.thrust_max <= hover {
            return Err(ConfigError::Invalid {
                field: "controller.thrust_fraction",
                value: self.controller.thrust_fraction,
                reason: "leaves the position level less than the hover thrust m·g of model.thrust_max".into(),
            });
        }
        Ok(())
    }

    pub fn from_toml_str(s: &str, path: &str) -> Result<Self, ConfigError> {
        let c: Config = toml::from_str(s).map_err(|source| ConfigError::Parse { path: path.into(), source })?;
        c.validate()?;
        Ok(c)
    }

    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let p = path.display().to_string();
        let s = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: p.clone(), source })?;
        Self::from_toml_str(&s, &p)
    }

    /// Load `path` if given, else the defaults.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            Some(p) => Self::load(p),
            None => Ok(Self::default()),
        }
    }

    /// The controller told the sensors' noise, as a user sets EST_*_NOISE
    /// for a vehicle: the Kalman gains designed for it (the position and
    /// velocity σ at least [`TOLD_NOISE_FLOOR`] of the reference noise's: a
    /// noise-free plant gets a translational filter that all but takes the
    /// measurement, and learns a mass error at once; the pitch σ at least
    /// the reference's) and, unless the config sets one, the position CLF row
    /// softened by a third of the noise of its composite error,
    /// `σ_z = √(σ_v² + κ² σ_p²)` with `κ = c + √(k₁/m)`
    /// (`control::cascade::soften`; none for a noise-free plant), and the
    /// orientation QP's objective on its row's boundary
    /// (`controller.attitude_nominal`; not for a noise-free plant).
    pub fn told_noise(mut self, n: &planar_sim::disturbance::NoiseStd) -> Self {
        let r = planar_sim::disturbance::NoiseStd::REFERENCE;
        let floor = |s: f64, r: f64| s.max(TOLD_NOISE_FLOOR * r);
        let e = &mut self.estimator;
        e.position_noise = floor(n.position, r.position);
        // The pitch filter stays at least as slow as for the reference noise:
        // faster, a plant heavier in pitch with 20–30 ms of rotor lag keeps
        // a 0.15 m limit cycle (Monte Carlo: 98.3 % at 30 % of it, 99.6 % so).
        e.angle_noise = n.angle.max(r.angle);
        e.velocity_noise = floor(n.velocity, r.velocity);
        e.rate_noise = n.rate.max(r.rate);
        if self.controller.position_softening == 0.0 {
            let kappa = self.controller.c + (self.controller.k1 / self.model.mass).sqrt();
            let sigma_z = (n.velocity.powi(2) + (kappa * n.position).powi(2)).sqrt();
            self.controller.position_softening = sigma_z / 3.0;
        }
        // Noisy sensors: the attitude law smooth as well. Closest to the
        // feed-forward, the orientation row switches on and off with the
        // noise and passes it on rectified (torque p-p on the noisy windy
        // circle 4.9 N·m at most over seeds 0–4, 3.6 so); on exact data the
        // paper's one-sided law stays (with the hard position row the smooth
        // one passes that row's kinks on whole).
        if !n.is_zero() {
            self.controller.attitude_nominal = true;
            self.controller.eta2 = self.controller.eta2.min(TOLD_NOISE_ETA2);
        }
        self
    }

    /// The paper's literal choices: zero-force objective, no tilt limit (the
    /// step reference is chosen by the experiment).
    pub fn paper(mut self) -> Self {
        self.controller.feedforward = false;
        self.controller.midpoint = false;
        self.controller.attitude_nominal = false;
        self.controller.tilt_max = std::f64::consts::FRAC_PI_2 - 1e-9;
        self.controller.saturation_aware = false;
        self.controller.approach_accel = f64::INFINITY;
        self.controller.approach_speed = f64::INFINITY;
        self.controller.attitude_approach_fraction = f64::INFINITY;
        self.estimator.disturbance_noise = 0.0;
        self.estimator.enabled = false;
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate() {
        Config::default().validate().unwrap();
    }

    /// Told noisy sensors, both levels are made smooth and the attitude loop
    /// slower; told exact ones, the law stays as configured.
    #[test]
    fn told_noise_smooths_both_levels_only_for_noisy_sensors() {
        use planar_sim::disturbance::NoiseStd;
        let c = Config::default().told_noise(&NoiseStd::REFERENCE);
        assert!(c.controller.position_softening > 0.0);
        assert!(c.controller.attitude_nominal);
        assert_eq!(c.controller.eta2, TOLD_NOISE_ETA2);
        let c = Config::default().told_noise(&NoiseStd::default());
        assert_eq!(c.controller.position_softening, 0.0);
        assert!(!c.controller.attitude_nominal);
        assert_eq!(c.controller.eta2, ControllerConfig::default().eta2);
        // a slower rate set by the user is kept
        let mut slow = Config::default();
        slow.controller.eta2 = 20.0;
        assert_eq!(slow.told_noise(&NoiseStd::REFERENCE).controller.eta2, 20.0);
    }

    #[test]
    fn partial_toml_keeps_defaults() {
        let c = Config::from_toml_str("[controller]\nk1 = 4.0\n", "t").unwrap();
        assert_eq!(c.controller.k1, 4.0);
        assert_eq!(c.controller.k2, ControllerConfig::default().k2);
    }

    #[test]
    fn non_positive_definite_clf_is_refused_naming_the_field() {
        let e = Config::from_toml_str("[controller]\nk2 = -1.0\n", "t").unwrap_err();
        assert!(e.to_string().contains("controller.k2"), "{e}");
        assert!(e.to_string().contains("positive definite"), "{e}");
        let e = Config::from_toml_str("[model]\nthrust_max = 0\n", "t").unwrap_err();
        assert!(e.to_string().contains("model.thrust_max"), "{e}");
        let e = Config::from_toml_str("[controller]\nbogus = 1\n", "t").unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
        let e = Config::from_toml_str("[controller]\ntilt_max = 2.0\n", "t").unwrap_err();
        assert!(e.to_string().contains("tilt_max"), "{e}");
        for bad in [
            "thrust_fraction = 1.5",
            "approach_accel = 0.0",
            "approach_speed = nan",
            "attitude_approach_fraction = -1.0",
        ] {
            let e = Config::from_toml_str(&format!("[controller]\n{bad}\n"), "t").unwrap_err();
            let field = bad.split(' ').next().unwrap();
            assert!(e.to_string().contains(&format!("controller.{field}")), "{bad}: {e}");
        }
        let e = Config::from_toml_str("[controller]\nthrust_fraction = 0.2\n", "t").unwrap_err();
        assert!(e.to_string().contains("controller.thrust_fraction") && e.to_string().contains("hover"), "{e}");
        // inf turns the shaping off and is accepted
        Config::from_toml_str("[controller]\napproach_accel = inf\napproach_speed = inf\n", "t").unwrap();
        // the same range in TOML as over MAVLink (CLF_K1 ≤ 1e4)
        let e = Config::from_toml_str("[controller]\nk1 = 2e4\n", "t").unwrap_err();
        assert!(e.to_string().contains("controller.k1") && e.to_string().contains("1e4"), "{e}");
    }

    #[test]
    fn vehicle_settings_load_from_toml() {
        let c = Config::from_toml_str("[vehicle]\ntakeoff_altitude = 5.0\nhome_lat = -33.9\n", "t").unwrap();
        assert_eq!(c.vehicle.takeoff_altitude, 5.0);
        assert_eq!(c.vehicle.home_lat, -33.9);
        let e = Config::from_toml_str("[vehicle]\noffboard_loss_timeout = 0.01\n", "t").unwrap_err();
        assert!(e.to_string().contains("vehicle.offboard_loss_timeout"), "{e}");
    }

    #[test]
    fn on_the_motors_both_loops_are_slowed_to_the_torque_there_is() {
        let c = Config::default();
        let m = c.with_motors();
        let r = m.model.torque_max / c.model.torque_max;
        // the default layout: 2.45 N·m at hover against the model's 20
        assert!((m.model.torque_max - 2.4525).abs() < 1e-3, "{}", m.model.torque_max);
        // the position loop's rates by √r, η₁ by r^⅙, the attitude
        // level's rates by ∛r
        let s = r.cbrt();
        assert!((m.controller.k1 - c.controller.k1 * r).abs() < 1e-12);
        assert!((m.controller.c - c.controller.c * r.sqrt()).abs() < 1e-12);
        assert!((m.controller.eta1 - c.controller.eta1 * s.sqrt()).abs() < 1e-12);
        assert!((m.controller.k2 - c.controller.k2 * s * s).abs() < 1e-12);
        assert!((m.controller.eta2 - c.controller.eta2 * s).abs() < 1e-12);
        // the result is a valid config

        m.validate().unwrap();
        // a model whose torque box the rotors exceed is not sped up
        let mut small = c;
        small.model.torque_max = 1.0;
        let s = small.with_motors();
        assert_eq!((s.controller.k1, s.controller.k2), (c.controller.k1, c.controller.k2));
    }
}
