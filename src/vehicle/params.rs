//! MAVLink parameters: every controller gain and limit and every failsafe
//! timeout, by a name of at most 16 characters, with unit and range
//! (documented in `docs/PARAMETERS.md`). Pure: get, set with validation,
//! and a text form for `--params FILE`.

use crate::config::Config;
use crate::vehicle::VehicleConfig;

/// One parameter: where it lives and what it may be.
pub struct ParamDef {
    pub name: &'static str,
    pub unit: &'static str,
    pub min: f64,
    pub max: f64,
    get: fn(&Config, &VehicleConfig) -> f64,
    set: fn(&mut Config, &mut VehicleConfig, f64),
}

macro_rules! p {
    ($name:literal, $unit:literal, $min:expr, $max:expr, |$c:ident, $v:ident| $field:expr) => {
        ParamDef {
            name: $name,
            unit: $unit,
            min: $min,
            max: $max,
            get: |$c: &Config, $v: &VehicleConfig| {
                let _ = (&$c, &$v);
                $field
            },
            set: |$c: &mut Config, $v: &mut VehicleConfig, x: f64| {
                let _ = (&$c, &$v);
                $field = x;
            },
        }
    };
}

/// The parameter table (index order is the MAVLink `param_index`).
pub static PARAMS: &[ParamDef] = &[
    p!("CLF_K1", "N/m", 1e-3, 1e4, |c, v| c.controller.k1),
    p!("CLF_C", "1/s", 1e-3, 100.0, |c, v| c.controller.c),
    p!("CLF_ETA1", "1/s", 1e-3, 1000.0, |c, v| c.controller.eta1),
    p!("CLF_Q_X", "", 1e-6, 1e6, |c, v| c.controller.q[0]),
    p!("CLF_Q_Y", "", 1e-6, 1e6, |c, v| c.controller.q[1]),
    p!("CLF_K2", "N.m/rad", 1e-3, 1e5, |c, v| c.controller.k2),
    p!("CLF_ETA2", "1/s", 1e-3, 1000.0, |c, v| c.controller.eta2),
    p!("QP_LAMBDA1", "", 1e-6, 1e9, |c, v| c.controller.lambda1),
    p!("QP_LAMBDA2", "", 1e-3, 1e12, |c, v| c.controller.lambda2),
    p!("MPC_TILTMAX", "rad", 0.01, 1.5, |c, v| c.controller.tilt_max),
    p!("MPC_TY_MIN", "N", 0.01, 100.0, |c, v| c.controller.thrust_y_min),
    p!("REF_SPEED_MAX", "m/s", 0.1, 100.0, |c, v| c.reference.speed_max),
    p!("REF_ACC_MAX", "m/s^2", 0.1, 100.0, |c, v| c.reference.accel_max),
    p!("REF_JERK_MAX", "m/s^3", 0.1, 1000.0, |c, v| c.reference.jerk_max),
    p!("REF_MARGIN", "", 0.05, 1.0, |c, v| c.reference.limit_margin),
    p!("EST_POS_K", "", 1e-4, 1.0, |c, v| c.estimator.position_gain),
    p!("EST_ANG_K", "", 1e-4, 1.0, |c, v| c.estimator.angle_gain),
    p!("EST_VEL_K", "", 1e-4, 1.0, |c, v| c.estimator.velocity_gain),
    p!("EST_RATE_K", "", 1e-4, 1.0, |c, v| c.estimator.rate_gain),
    p!("EST_OBS_L", "1/s", 0.0, 50.0, |c, v| c.estimator.observer_gain),
    p!("EST_DIST_MAX", "N", 0.01, 100.0, |c, v| c.estimator.disturbance_max),
    p!("COM_OF_LOSS_T", "s", 0.1, 60.0, |c, v| v.offboard_loss_timeout),
    p!("COM_PLANT_STALE", "s", 0.05, 10.0, |c, v| v.plant_stale),
    p!("MIS_TAKEOFF_ALT", "m", 0.5, 1000.0, |c, v| v.takeoff_altitude),
    p!("MPC_TKO_SPEED", "m/s", 0.1, 10.0, |c, v| v.takeoff_speed),
    p!("MPC_LAND_SPEED", "m/s", 0.1, 10.0, |c, v| v.land_speed),
    p!("MIS_PLANE_HDG", "deg", -360.0, 360.0, |c, v| v.geo.heading_deg),
    p!("MIS_PLANE_TOL", "m", 0.01, 1000.0, |c, v| v.geo.plane_tolerance),
    p!("MPC_THR_FRAC", "", 0.1, 1.0, |c, v| c.controller.thrust_fraction),
    p!("CLF_APPR_ACC", "m/s^2", 0.1, 1e6, |c, v| c.controller.approach_accel),
    p!("CLF_APPR_SPD", "m/s", 0.1, 1e6, |c, v| c.controller.approach_speed),
    p!("CLF_APPR_ATT", "", 0.01, 1e6, |c, v| c.controller.attitude_approach_fraction),
];

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("unknown parameter `{0}`")]
    Unknown(String),
    #[error("{name} = {value} is outside [{min}, {max}]")]
    Range { name: &'static str, value: f64, min: f64, max: f64 },
    #[error("{name} = {value} refused: {reason}")]
    Invalid { name: &'static str, value: f64, reason: String },
}

pub fn index_of(name: &str) -> Option<usize> {
    PARAMS.iter().position(|p| p.name == name)
}

pub fn get(i: usize, c: &Config, v: &VehicleConfig) -> f64 {
    (PARAMS[i].get)(c, v)
}

/// Set parameter `i` to `value` if it is in range and the whole config stays
/// valid (CLFs positive definite, limits positive); otherwise nothing changes.
pub fn set(i: usize, value: f64, c: &mut Config, v: &mut VehicleConfig) -> Result<(), ParamError> {
    let d = &PARAMS[i];
    if !(value.is_finite() && value >= d.min && value <= d.max) {
        return Err(ParamError::Range { name: d.name, value, min: d.min, max: d.max });
    }
    let (mut c2, mut v2) = (*c, *v);
    (d.set)(&mut c2, &mut v2, value);
    c2.validate().map_err(|e| ParamError::Invalid { name: d.name, value, reason: e.to_string() })?;
    *c = c2;
    *v = v2;
    Ok(())
}

/// `NAME = value` lines, one per parameter.
pub fn to_text(c: &Config, v: &VehicleConfig) -> String {
    PARAMS.iter().enumerate().map(|(i, p)| format!("{} = {}\n", p.name, get(i, c, v))).collect()
}

/// Apply `NAME = value` lines (blank lines and `#` comments allowed); an
/// error names the line and leaves nothing applied.
pub fn apply_text(text: &str, c: &mut Config, v: &mut VehicleConfig) -> Result<(), String> {
    let (mut c2, mut v2) = (*c, *v);
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (name, val) = line.split_once('=').ok_or_else(|| format!("line {}: expected NAME = value", n + 1))?;
        let name = name.trim();
        let i = index_of(name).ok_or_else(|| format!("line {}: unknown parameter `{name}`", n + 1))?;
        let x: f64 = val.trim().parse().map_err(|e| format!("line {}: {e}", n + 1))?;
        set(i, x, &mut c2, &mut v2).map_err(|e| format!("line {}: {e}", n + 1))?;
    }
    *c = c2;
    *v = v2;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_fit_mavlink_and_defaults_are_in_range() {
        let (c, v) = (Config::default(), VehicleConfig::default());
        for (i, p) in PARAMS.iter().enumerate() {
            assert!(p.name.len() <= 16, "{}", p.name);
            let x = get(i, &c, &v);
            assert!(x >= p.min && x <= p.max, "{} default {x}", p.name);
        }
        let mut names: Vec<&str> = PARAMS.iter().map(|p| p.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), PARAMS.len());
    }

    #[test]
    fn set_validates_and_round_trips_through_text() {
        let (mut c, mut v) = (Config::default(), VehicleConfig::default());
        let k1 = index_of("CLF_K1").unwrap();
        set(k1, 9.0, &mut c, &mut v).unwrap();
        assert_eq!(c.controller.k1, 9.0);
        assert!(set(k1, -1.0, &mut c, &mut v).is_err());
        assert!(set(k1, f64::NAN, &mut c, &mut v).is_err());
        assert_eq!(c.controller.k1, 9.0, "a refused set changes nothing");
        let text = to_text(&c, &v);
        let (mut c2, mut v2) = (Config::default(), VehicleConfig::default());
        apply_text(&text, &mut c2, &mut v2).unwrap();
        assert_eq!(c2, c);
        let e = apply_text("CLF_K1 = 3\nBOGUS = 1\n", &mut c2, &mut v2).unwrap_err();
        assert!(e.contains("line 2"), "{e}");
        assert_eq!(c2.controller.k1, 9.0, "nothing applied on error");
    }
}
