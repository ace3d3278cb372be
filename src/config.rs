//! Every gain and limit, with units and defaults, loaded from TOML.
//!
//! `docs/PARAMETERS.md` is the human-readable table of what is here; the
//! defaults below are the only place the numbers are written.

use crate::control::estimator::FilterConfig;
use planar_sim::PlanarParams;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("config {path}: {source}")]
    Parse { path: String, source: toml::de::Error },
    #[error("config field `{field}` = {value}: {reason}")]
    Invalid { field: String, value: f64, reason: &'static str },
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

/// The whole configuration file.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub model: PlanarParams,
    pub controller: ControllerConfig,
    pub reference: ReferenceConfig,
    pub estimator: FilterConfig,
}

fn positive(field: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::Invalid { field: field.into(), value, reason: "must be finite and > 0" })
    }
}

impl ControllerConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let pd = "must be finite and > 0 for the CLF to be positive definite";
        for (f, v) in [("controller.k1", self.k1), ("controller.k2", self.k2), ("controller.c", self.c)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::Invalid { field: f.into(), value: v, reason: pd });
            }
        }
        positive("controller.eta1", self.eta1)?;
        positive("controller.q[0]", self.q[0])?;
        positive("controller.q[1]", self.q[1])?;
        positive("controller.eta2", self.eta2)?;
        positive("controller.lambda1", self.lambda1)?;
        positive("controller.lambda2", self.lambda2)?;
        positive("controller.thrust_y_min", self.thrust_y_min)?;
        for (f, v) in [
            ("controller.approach_accel", self.approach_accel),
            ("controller.approach_speed", self.approach_speed),
            ("controller.attitude_approach_fraction", self.attitude_approach_fraction),
        ] {
            if v.is_nan() || v <= 0.0 {
                return Err(ConfigError::Invalid { field: f.into(), value: v, reason: "must be > 0 (inf: none)" });
            }
        }
        if !(self.thrust_fraction.is_finite() && self.thrust_fraction > 0.0 && self.thrust_fraction <= 1.0) {
            return Err(ConfigError::Invalid {
                field: "controller.thrust_fraction".into(),
                value: self.thrust_fraction,
                reason: "must be in (0, 1]",
            });
        }
        if !(self.tilt_max.is_finite() && self.tilt_max > 0.0 && self.tilt_max < std::f64::consts::FRAC_PI_2) {
            return Err(ConfigError::Invalid {
                field: "controller.tilt_max".into(),
                value: self.tilt_max,
                reason: "must be in (0, π/2) rad",
            });
        }
        Ok(())
    }
}

impl Config {
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.model.validate().map_err(|e| match e {
            planar_sim::ModelError::NotPositive { field, value } => {
                ConfigError::Invalid { field: format!("model.{field}"), value, reason: "must be finite and > 0" }
            }
        })?;
        self.controller.validate()?;
        let usable = self.controller.thrust_fraction * self.model.thrust_max;
        if usable <= self.model.mass * self.model.gravity {
            return Err(ConfigError::Invalid {
                field: "controller.thrust_fraction".into(),
                value: self.controller.thrust_fraction,
                reason: "leaves the position level less than the hover thrust m·g of model.thrust_max",
            });
        }
        positive("reference.speed_max", self.reference.speed_max)?;
        positive("reference.accel_max", self.reference.accel_max)?;
        positive("reference.jerk_max", self.reference.jerk_max)?;
        let m = self.reference.limit_margin;
        if !(m.is_finite() && m > 0.0 && m <= 1.0) {
            return Err(ConfigError::Invalid {
                field: "reference.limit_margin".into(),
                value: m,
                reason: "must be in (0, 1]",
            });
        }
        for (f, v) in [
            ("estimator.position_gain", self.estimator.position_gain),
            ("estimator.angle_gain", self.estimator.angle_gain),
            ("estimator.velocity_gain", self.estimator.velocity_gain),
            ("estimator.rate_gain", self.estimator.rate_gain),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                return Err(ConfigError::Invalid { field: f.into(), value: v, reason: "must be in (0, 1]" });
            }
        }
        positive("estimator.disturbance_max", self.estimator.disturbance_max)?;
        let l = self.estimator.observer_gain;
        if !(l.is_finite() && (0.0..=50.0).contains(&l)) {
            return Err(ConfigError::Invalid {
                field: "estimator.observer_gain".into(),
                value: l,
                reason: "must be in [0, 50] 1/s",
            });
        }
        if self.model.hover_thrust() >= self.model.thrust_max {
            return Err(ConfigError::Invalid {
                field: "model.thrust_max".into(),
                value: self.model.thrust_max,
                reason: "must exceed the hover thrust m·g",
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

    /// The paper's literal choices: zero-force objective, no tilt limit (the
    /// step reference is chosen by the experiment).
    pub fn paper(mut self) -> Self {
        self.controller.feedforward = false;
        self.controller.tilt_max = std::f64::consts::FRAC_PI_2 - 1e-9;
        self.controller.saturation_aware = false;
        self.controller.approach_accel = f64::INFINITY;
        self.controller.approach_speed = f64::INFINITY;
        self.controller.attitude_approach_fraction = f64::INFINITY;
        self.estimator.observer_gain = 0.0;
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
    }
}
