//! The MAVLink parameter protocol's view of the settings table
//! ([`crate::config::table`]): the rows with a MAVLink name, by
//! `param_index`; get, set with validation, and a text form for
//! `--params FILE`. Pure.

use super::{Dest, Out, PeerId, Vehicle};
use crate::config::table::{self, Setting};
use crate::config::{Config, ConfigError};
use mavlink::dialects::common::*;
use std::sync::OnceLock;

/// The MAVLink parameters, in `param_index` order.
pub fn all() -> &'static [&'static Setting] {
    static P: OnceLock<Vec<&'static Setting>> = OnceLock::new();
    P.get_or_init(|| table::params().collect())
}

/// Number of MAVLink parameters.
pub fn count() -> usize {
    all().len()
}

/// The MAVLink name of parameter `i`.
pub fn name(i: usize) -> &'static str {
    all()[i].param.unwrap_or("")
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("unknown parameter `{0}`")]
    Unknown(String),
    /// Outside the row's range, or breaking a rule between fields (`field`
    /// names the field that refused: the parameter's own or another's).
    #[error("{name} = {value} refused: {field} {reason}")]
    Refused { name: &'static str, value: f64, field: &'static str, reason: String },
}

/// A `--params FILE` line that cannot be applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamsFileError {
    #[error("line {line}: expected NAME = value")]
    Syntax { line: usize },
    #[error("line {line}: {value:?} is not a number")]
    Number { line: usize, value: String },
    #[error("line {line}: {source}")]
    Param {
        line: usize,
        #[source]
        source: ParamError,
    },
}

pub fn index_of(name: &str) -> Option<usize> {
    all().iter().position(|p| p.param == Some(name))
}

pub fn get(i: usize, c: &Config) -> f64 {
    all()[i].get(c)
}

/// Set parameter `i` to `value` if the whole config stays valid (the row's
/// range, then the rules between fields); otherwise nothing changes.
pub fn set(i: usize, value: f64, c: &mut Config) -> Result<(), ParamError> {
    set_value(i, value, c, false)
}

/// [`set`]; `from_text`: a `--params FILE` value, which may be `inf` where
/// the TOML may (the file is written by [`to_text`]).
fn set_value(i: usize, value: f64, c: &mut Config, from_text: bool) -> Result<(), ParamError> {
    let d = all()[i];
    let name = d.param.unwrap_or("");
    let refused = |e: ConfigError| match e {
        ConfigError::Invalid { field, reason, .. } => ParamError::Refused { name, value, field, reason },
        other => ParamError::Refused { name, value, field: d.key, reason: other.to_string() },
    };
    // MAVLink carries finite values only; `inf` is a TOML spelling (and
    // the params file's); the row's check refuses it where it is not.
    if !value.is_finite() && !from_text {
        return Err(refused(ConfigError::Invalid { field: d.key, value, reason: "must be finite".into() }));
    }
    d.check(value).map_err(refused)?;
    let mut c2 = *c;
    d.set_unchecked(&mut c2, value);
    c2.validate().map_err(refused)?;
    *c = c2;
    Ok(())
}

/// `NAME = value` lines, one per parameter.
pub fn to_text(c: &Config) -> String {
    all().iter().map(|p| format!("{} = {}\n", p.param.unwrap_or(""), p.get(c))).collect()
}

/// Apply `NAME = value` lines (blank lines and `#` comments allowed); an
/// error names the line and leaves nothing applied.
pub fn apply_text(text: &str, c: &mut Config) -> Result<(), ParamsFileError> {
    let mut c2 = *c;
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (name, val) = line.split_once('=').ok_or(ParamsFileError::Syntax { line: line_no })?;
        let name = name.trim();
        let param = |source| ParamsFileError::Param { line: line_no, source };
        let i = index_of(name).ok_or_else(|| param(ParamError::Unknown(name.into())))?;
        let x: f64 =
            val.trim().parse().map_err(|_| ParamsFileError::Number { line: line_no, value: val.trim().into() })?;
        set_value(i, x, &mut c2, true).map_err(param)?;
    }
    *c = c2;
    Ok(())
}

impl Vehicle {
    /// PARAM_REQUEST_LIST (every parameter to the asker), PARAM_REQUEST_READ
    /// (one, by index or name), PARAM_SET (to everyone: the value now in
    /// force, the old one when refused, with a STATUSTEXT saying why).
    pub(super) fn on_param(&mut self, peer: PeerId, msg: &MavMessage, out: &mut Vec<Out>) {
        match msg {
            MavMessage::PARAM_REQUEST_LIST(_) => {
                out.extend((0..count()).map(|i| Out { dest: Dest::Peer(peer), msg: self.param_value(i) }));
            }
            MavMessage::PARAM_REQUEST_READ(m) => {
                let name = m.param_id.to_str().unwrap_or("");
                let i = if m.param_index >= 0 {
                    Some(m.param_index as usize).filter(|&i| i < count())
                } else {
                    index_of(name)
                };
                match i {
                    Some(i) => out.push(Out { dest: Dest::Peer(peer), msg: self.param_value(i) }),
                    None => self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("Unknown parameter {name}")),
                }
            }
            MavMessage::PARAM_SET(m) => {
                let name = m.param_id.to_str().unwrap_or("");
                match index_of(name) {
                    Some(i) => {
                        if let Err(e) = self.set_param(i, decode(m.param_type, m.param_value)) {
                            self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("Param refused: {e}"));
                        }
                        out.push(Out { dest: Dest::AllGcs, msg: self.param_value(i) });
                    }
                    None => self.say(MavSeverity::MAV_SEVERITY_WARNING, format!("Unknown parameter {name}")),
                }
            }
            _ => {}
        }
    }

    fn param_value(&self, i: usize) -> MavMessage {
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: encode(param_type(i), get(i, &self.config)),
            param_count: count() as u16,
            param_index: i as u16,
            param_id: name(i).into(),
            param_type: param_type(i),
        })
    }
}

/// The type a parameter is announced with: INT32 for the enumerations and
/// bit masks (NAV_DLL_ACT, COM_DLL_EXCEPT, COM_OBL_RC_ACT, GF_ACTION, as PX4
/// has them: MAVSDK's get/set_param_int want that), REAL32 for the rest.
/// As PX4 (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, announced in
/// AUTOPILOT_VERSION) an INT32's bits travel in `param_value`'s four bytes
/// ([`encode`], [`decode`]).
/// `param_value` of a value of type `t`: the bits of the integer for the
/// integer types (bytewise, as PX4), the number itself for REAL32.
pub fn encode(t: MavParamType, v: f64) -> f32 {
    use MavParamType::*;
    match t {
        MAV_PARAM_TYPE_INT32 => f32::from_bits(v as i32 as u32),
        MAV_PARAM_TYPE_UINT32 => f32::from_bits(v as u32),
        _ => v as f32,
    }
}

/// The value a PARAM_SET of type `t` carries (the inverse of [`encode`];
/// 8- and 16-bit integer types in the low bytes, as PX4 reads them).
pub fn decode(t: MavParamType, raw: f32) -> f64 {
    use MavParamType::*;
    let b = raw.to_bits();
    match t {
        MAV_PARAM_TYPE_INT32 => b as i32 as f64,
        MAV_PARAM_TYPE_UINT32 => b as f64,
        MAV_PARAM_TYPE_INT16 => b as u16 as i16 as f64,
        MAV_PARAM_TYPE_UINT16 => b as u16 as f64,
        MAV_PARAM_TYPE_INT8 => b as u8 as i8 as f64,
        MAV_PARAM_TYPE_UINT8 => b as u8 as f64,
        _ => raw as f64,
    }
}

pub fn param_type(i: usize) -> MavParamType {
    match all()[i].kind {
        crate::config::table::Kind::Choice(_) | crate::config::table::Kind::Flag => MavParamType::MAV_PARAM_TYPE_INT32,
        _ => MavParamType::MAV_PARAM_TYPE_REAL32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mavlink_index_order_is_kept() {
        // Ground stations cache parameters by index: these must never move.
        let first = ["CLF_K1", "CLF_C", "CLF_ETA1", "CLF_Q_X", "CLF_Q_Y", "CLF_K2", "CLF_ETA2"];
        for (i, n) in first.iter().enumerate() {
            assert_eq!(name(i), *n);
        }
        assert_eq!(index_of("MIS_PLANE_TOL"), Some(27));
        assert_eq!(index_of("CLF_APPR_ATT"), Some(31));
        assert_eq!(index_of("COM_POS_JUMP"), Some(32));
        assert_eq!(index_of("COM_OBL_RC_ACT"), Some(37));
        assert_eq!(index_of("MPC_XY_VEL_MAX"), Some(38));
        assert_eq!(index_of("MPC_ACC_DOWN_MAX"), Some(43));
        assert_eq!(index_of("GF_ACTION"), Some(44));
        assert_eq!(index_of("CBF_MARGIN"), Some(49));
        assert_eq!(index_of("EST_DELAY"), Some(50));
        assert_eq!(index_of("MOT_TAU"), Some(51));
        assert_eq!(index_of("EST_THR_L"), Some(52));
        assert_eq!(index_of("EST_TRQ_L"), Some(53));
        // the Kalman filter's noise rows took the indices of the per-component gains
        assert_eq!(index_of("EST_POS_NOISE"), index_of("EST_DIST_MAX").map(|i| i - 5));
        assert_eq!(index_of("EST_DIST_NOISE"), index_of("EST_DIST_MAX").map(|i| i - 1));
        assert_eq!(index_of("EST_ACC_NOISE"), Some(54));
        assert_eq!(index_of("EST_AACC_NOISE"), Some(55));
        assert_eq!(index_of("CLF_SOFT_V"), Some(56));
        // PX4's motors, appended (issue 22)
        assert_eq!(index_of("CA_ROTOR_COUNT"), Some(57));
        assert_eq!(index_of("CA_ROTOR0_PX"), Some(58));
        assert_eq!(index_of("CA_ROTOR0_CT"), Some(62));
        assert_eq!(index_of("THR_MDL_FAC"), Some(66));
        // the position-loss failsafe, appended (issue 23)
        assert_eq!(index_of("COM_POS_FS_DELAY"), Some(67));
        // EKF2's noises, delay and output predictor, appended (issue 23)
        assert_eq!(index_of("EKF2_ACC_NOISE"), Some(68));
        assert_eq!(index_of("EKF2_GPS_DELAY"), Some(75));
        assert_eq!(index_of("EKF2_TAU_POS"), Some(77));
        assert_eq!(count(), 78);
    }

    #[test]
    fn integers_travel_bytewise_and_reals_as_numbers() {
        use MavParamType::*;
        assert_eq!(encode(MAV_PARAM_TYPE_INT32, 2.0).to_bits(), 2);
        assert_eq!(decode(MAV_PARAM_TYPE_INT32, f32::from_bits(6)), 6.0);
        assert_eq!(decode(MAV_PARAM_TYPE_INT32, encode(MAV_PARAM_TYPE_INT32, -1.0)), -1.0);
        assert_eq!(decode(MAV_PARAM_TYPE_UINT8, f32::from_bits(0xffff_ff05)), 5.0);
        assert_eq!(encode(MAV_PARAM_TYPE_REAL32, 2.5), 2.5);
        // a REAL32 PARAM_SET of an INT32 parameter is taken by its number
        assert_eq!(decode(MAV_PARAM_TYPE_REAL32, 3.0), 3.0);
    }

    #[test]
    fn enumerations_are_int32_as_px4_has_them() {
        for n in ["NAV_DLL_ACT", "COM_DLL_EXCEPT", "COM_OBL_RC_ACT", "GF_ACTION"] {
            assert_eq!(param_type(index_of(n).unwrap()), MavParamType::MAV_PARAM_TYPE_INT32, "{n}");
        }
        for n in ["CLF_K1", "COM_DL_LOSS_T", "GF_MAX_HOR_DIST", "CBF_RATE"] {
            assert_eq!(param_type(index_of(n).unwrap()), MavParamType::MAV_PARAM_TYPE_REAL32, "{n}");
        }
    }

    #[test]
    fn set_validates_and_round_trips_through_text() {
        let mut c = Config::default();
        let k1 = index_of("CLF_K1").unwrap();
        set(k1, 9.0, &mut c).unwrap();
        assert_eq!(c.controller.k1, 9.0);
        assert!(set(k1, -1.0, &mut c).is_err());
        assert!(set(k1, f64::NAN, &mut c).is_err());
        assert!(set(index_of("CLF_APPR_ACC").unwrap(), f64::INFINITY, &mut c).is_err());
        assert_eq!(c.controller.k1, 9.0, "a refused set changes nothing");
        let e = set(index_of("MPC_THR_FRAC").unwrap(), 0.2, &mut c).unwrap_err();
        assert!(e.to_string().contains("hover"), "a rule between fields: {e}");
        let text = to_text(&c);
        let mut c2 = Config::default();
        apply_text(&text, &mut c2).unwrap();
        assert_eq!(c2, c);
        let e = apply_text("CLF_K1 = 3\nBOGUS = 1\n", &mut c2).unwrap_err();
        assert!(matches!(e, ParamsFileError::Param { line: 2, source: ParamError::Unknown(_) }), "{e}");
        assert_eq!(c2.controller.k1, 9.0, "nothing applied on error");
        assert!(matches!(apply_text("CLF_K1 = x", &mut c2), Err(ParamsFileError::Number { line: 1, .. })));
    }
}
