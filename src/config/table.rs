//! The one table of settings: for every configurable number or switch its
//! TOML key, its MAVLink parameter name (if it has one), unit, range and
//! meaning, and where it lives in [`Config`]. The defaults are not written
//! here: they are read from `Config::default()`.
//!
//! Three things are driven by it, so that they cannot disagree:
//! [`Config::validate`] (a TOML file and a PARAM_SET meet the same range),
//! the MAVLink parameter protocol (`vehicle::params`: the rows with a
//! MAVLink name, in table order, are the `param_index` order, so new rows
//! are appended), and `docs/PARAMETERS.md` ([`markdown`], with a test that
//! the committed file is current).
//!
//! Longer than 500 lines because it is the table: one row per setting
//! (about 50), kept in one place on purpose.

use super::{Config, ConfigError};
use std::fmt::Write;

/// One end of a range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bound {
    /// The value may equal it.
    Closed(f64),
    /// The value must be strictly beyond it.
    Open(f64),
    /// No bound on this side (the value must still be finite unless the row allows `inf`).
    None,
}

/// What values a setting takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// A real number in `lo … hi`; `inf_off`: `inf` is also accepted and
    /// turns the feature off (TOML only: MAVLink carries finite values).
    Real { lo: Bound, hi: Bound, inf_off: bool },
    /// A switch (`true` / `false`; 1 / 0 as a number).
    Flag,
    /// One of these whole numbers (an action, a bit mask).
    Choice(&'static [u8]),
}

/// One row of the table.
pub struct Setting {
    /// `section.field` as in the TOML file (`controller.q[0]` for array elements).
    pub key: &'static str,
    /// The MAVLink parameter name (≤ 16 characters), if it is one.
    pub param: Option<&'static str>,
    pub unit: &'static str,
    pub kind: Kind,
    /// What it means, one line (Markdown).
    pub doc: &'static str,
    /// Why the range is what it is, added to a refusal (may be empty).
    pub why: &'static str,
    get: fn(&Config) -> f64,
    set: fn(&mut Config, f64),
}

impl Setting {
    pub fn get(&self, c: &Config) -> f64 {
        (self.get)(c)
    }

    /// Write `value` into `c` without checking (see [`Setting::check`]).
    pub fn set_unchecked(&self, c: &mut Config, value: f64) {
        (self.set)(c, value)
    }

    /// Refuse a value outside the row's range, naming the key.
    pub fn check(&self, value: f64) -> Result<(), ConfigError> {
        let ok = match self.kind {
            Kind::Flag => value == 0.0 || value == 1.0,
            Kind::Choice(set) => set.iter().any(|&c| c as f64 == value),
            Kind::Real { lo, hi, inf_off } => {
                (inf_off && value == f64::INFINITY) || (value.is_finite() && above(lo, value) && below(hi, value))
            }
        };
        if ok {
            return Ok(());
        }
        let mut reason = format!("must be {}", self.range_text());
        if !self.why.is_empty() {
            reason.push(' ');
            reason.push_str(self.why);
        }
        Err(ConfigError::Invalid { field: self.key, value, reason })
    }

    /// The range as a reader writes it: `in (0, 1]`, `> 0`, `true or false`.
    pub fn range_text(&self) -> String {
        match self.kind {
            Kind::Flag => "true or false".into(),
            Kind::Choice(set) => {
                format!("one of {}", set.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(", "))
            }
            Kind::Real { lo, hi, inf_off } => {
                let r = match (lo, hi) {
                    (Bound::Open(a), Bound::None) => format!("finite and > {}", num(a)),
                    (Bound::Closed(a), Bound::None) => format!("finite and ≥ {}", num(a)),
                    (Bound::None, Bound::None) => "finite".into(),
                    (lo, hi) => {
                        let l = match lo {
                            Bound::Open(a) => format!("({}", num(a)),
                            Bound::Closed(a) => format!("[{}", num(a)),
                            Bound::None => "(−∞".into(),
                        };
                        let h = match hi {
                            Bound::Open(b) => format!("{})", num(b)),
                            Bound::Closed(b) => format!("{}]", num(b)),
                            Bound::None => "∞)".into(),
                        };
                        format!("in {l}, {h}")
                    }
                };
                if inf_off {
                    format!("{r} (or inf: off)")
                } else {
                    r
                }
            }
        }
    }
}

fn above(lo: Bound, v: f64) -> bool {
    match lo {
        Bound::Closed(a) => v >= a,
        Bound::Open(a) => v > a,
        Bound::None => true,
    }
}

fn below(hi: Bound, v: f64) -> bool {
    match hi {
        Bound::Closed(b) => v <= b,
        Bound::Open(b) => v < b,
        Bound::None => true,
    }
}

/// A number as the docs write it: `1e-3`, `0.5`, `1.5708` (π/2).
fn num(x: f64) -> String {
    if x == std::f64::consts::FRAC_PI_2 {
        return "π/2".into();
    }
    if x != 0.0 && (x.abs() >= 1e4 || x.abs() < 1e-2) {
        return format!("{x:e}");
    }
    let s = format!("{x:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

const POSITIVE: Kind = Kind::Real { lo: Bound::Open(0.0), hi: Bound::None, inf_off: false };
const fn range(lo: Bound, hi: Bound) -> Kind {
    Kind::Real { lo, hi, inf_off: false }
}
const fn pos_to(hi: f64) -> Kind {
    Kind::Real { lo: Bound::Open(0.0), hi: Bound::Closed(hi), inf_off: false }
}
const fn closed(lo: f64, hi: f64) -> Kind {
    Kind::Real { lo: Bound::Closed(lo), hi: Bound::Closed(hi), inf_off: false }
}
const SHAPING: Kind = Kind::Real { lo: Bound::Open(0.0), hi: Bound::None, inf_off: true };
const PD: &str = "for the CLF to be positive definite";

macro_rules! row {
    ($key:literal, $param:expr, $unit:literal, $kind:expr, $doc:literal, $why:expr, |$c:ident| $field:expr) => {
        Setting {
            key: $key,
            param: $param,
            unit: $unit,
            kind: $kind,
            doc: $doc,
            why: $why,
            get: |$c: &Config| $field,
            set: |$c: &mut Config, x: f64| $field = x,
        }
    };
    ($key:literal, $param:expr, choice $set:expr, $doc:literal, |$c:ident| $field:expr) => {
        Setting {
            key: $key,
            param: $param,
            unit: "",
            kind: Kind::Choice($set),
            doc: $doc,
            why: "",
            get: |$c: &Config| $field as f64,
            set: |$c: &mut Config, x: f64| $field = x as u8,
        }
    };
    ($key:literal, flag, $doc:literal, |$c:ident| $field:expr) => {
        Setting {
            key: $key,
            param: None,
            unit: "",
            kind: Kind::Flag,
            doc: $doc,
            why: "",
            get: |$c: &Config| if $field { 1.0 } else { 0.0 },
            set: |$c: &mut Config, x: f64| $field = x != 0.0,
        }
    };
}

/// The table. Rows with a MAVLink name come first, in `param_index` order
/// (append new ones at the end of that block); the TOML-only rows follow.
pub static SETTINGS: &[Setting] = &[
    row!("controller.k1", Some("CLF_K1"), "N/m", pos_to(1e4), "position CLF weight k₁ on e_x (on PX4's simulator API times M_MAX at hover / torque_max, docs/SIMULATORS.md)", PD, |c| c
        .controller
        .k1),
    row!("controller.c", Some("CLF_C"), "1/s", pos_to(100.0), "v_d = v_ref − c (p − p_ref) (on PX4's simulator API times √(M_MAX at hover / torque_max))", PD, |c| c
        .controller
        .c),
    row!(
        "controller.eta1",
        Some("CLF_ETA1"),
        "1/s",
        pos_to(1000.0),
        "position CLF rate: V̂̇ ≤ −η₁ V̂ (on PX4's simulator API times (M_MAX at hover / torque_max)^⅙)",
        "",
        |c| c.controller.eta1
    ),
    row!(
        "controller.q[0]",
        Some("CLF_Q_X"),
        "",
        pos_to(1e6),
        "Q's x weight in ½(f − m a_ref)ᵀQ(f − m a_ref)",
        "",
        |c| c.controller.q[0]
    ),
    row!("controller.q[1]", Some("CLF_Q_Y"), "", pos_to(1e6), "Q's y weight", "", |c| c.controller.q[1]),
    row!(
        "controller.k2",
        Some("CLF_K2"),
        "N·m/rad",
        pos_to(1e5),
        "orientation CLF weight k₂ on θ − θ_c (on PX4's simulator API times (M_MAX at hover / torque_max)^⅔)",
        PD,
        |c| c.controller.k2
    ),
    row!(
        "controller.eta2",
        Some("CLF_ETA2"),
        "1/s",
        pos_to(1000.0),
        "orientation CLF rate: V̇_θ + η₂V_θ ≤ δ (on PX4's simulator API times ∛(M_MAX at hover / torque_max))",
        "",
        |c| c.controller.eta2
    ),
    row!("controller.lambda1", Some("QP_LAMBDA1"), "", pos_to(1e9), "weight λ₁ on (F − F_c)²", "", |c| c
        .controller
        .lambda1),
    row!("controller.lambda2", Some("QP_LAMBDA2"), "", pos_to(1e12), "weight λ₂ on the slack δ²", "", |c| c
        .controller
        .lambda2),
    row!(
        "controller.tilt_max",
        Some("MPC_TILTMAX"),
        "rad",
        range(Bound::Open(0.0), Bound::Open(std::f64::consts::FRAC_PI_2)),
        "limit on θ_c (default 60°)",
        "",
        |c| c.controller.tilt_max
    ),
    row!(
        "controller.thrust_y_min",
        Some("MPC_TY_MIN"),
        "N",
        pos_to(100.0),
        "floor on the vertical thrust component",
        "",
        |c| c.controller.thrust_y_min
    ),
    row!(
        "reference.speed_max",
        Some("REF_SPEED_MAX"),
        "m/s",
        pos_to(100.0),
        "speed limit of generated paths",
        "",
        |c| c.reference.speed_max
    ),
    row!(
        "reference.accel_max",
        Some("REF_ACC_MAX"),
        "m/s²",
        pos_to(100.0),
        "acceleration limit of generated paths",
        "",
        |c| c.reference.accel_max
    ),
    row!(
        "reference.jerk_max",
        Some("REF_JERK_MAX"),
        "m/s³",
        pos_to(1000.0),
        "jerk limit of generated paths: bounds how fast the thrust direction must turn, hence the torque a path needs",
        "",
        |c| c.reference.jerk_max
    ),
    row!(
        "reference.limit_margin",
        Some("REF_MARGIN"),
        "",
        pos_to(1.0),
        "fraction of tilt_max and of the thrust a path may use",
        "",
        |c| c.reference.limit_margin
    ),
    // The Kalman design's measurement noise (in place of the per-component
    // gains these indices held before the Kalman filter).
    row!(
        "estimator.position_noise",
        Some("EST_POS_NOISE"),
        "m",
        pos_to(10.0),
        "standard deviation of the measured x, y per sample, which the Kalman gains are designed for",
        "",
        |c| c.estimator.position_noise
    ),
    row!("estimator.angle_noise", Some("EST_ANG_NOISE"), "rad", pos_to(1.0), "the same for θ", "", |c| c
        .estimator
        .angle_noise),
    row!("estimator.velocity_noise", Some("EST_VEL_NOISE"), "m/s", pos_to(10.0), "the same for ẋ, ẏ", "", |c| c
        .estimator
        .velocity_noise),
    row!("estimator.rate_noise", Some("EST_RATE_NOISE"), "rad/s", pos_to(10.0), "the same for θ̇", "", |c| c
        .estimator
        .rate_noise),
    row!(
        "estimator.disturbance_noise",
        Some("EST_DIST_NOISE"),
        "N/s/√Hz",
        closed(0.0, 100.0),
        "random-walk density of the disturbance force: how fast the disturbance observer follows a change; 0 disables it",
        "",
        |c| c.estimator.disturbance_noise
    ),
    row!(
        "estimator.disturbance_max",
        Some("EST_DIST_MAX"),
        "N",
        pos_to(100.0),
        "bound on each component of d̂ (anti-windup)",
        "",
        |c| c.estimator.disturbance_max
    ),
    row!(
        "vehicle.offboard_loss_timeout",
        Some("COM_OF_LOSS_T"),
        "s",
        closed(0.1, 60.0),
        "offboard target stream loss: brake and hold after this long without a target",
        "",
        |c| c.vehicle.offboard_loss_timeout
    ),
    row!(
        "vehicle.plant_stale",
        Some("COM_PLANT_STALE"),
        "s",
        closed(0.05, 10.0),
        "age of the last plant state that still allows arming; older, the plant link counts as lost (HEARTBEAT CRITICAL, STATUSTEXT)",
        "",
        |c| c.vehicle.plant_stale
    ),
    row!(
        "vehicle.takeoff_altitude",
        Some("MIS_TAKEOFF_ALT"),
        "m",
        closed(0.5, 1000.0),
        "takeoff height above home",
        "",
        |c| c.vehicle.takeoff_altitude
    ),
    row!("vehicle.takeoff_speed", Some("MPC_TKO_SPEED"), "m/s", closed(0.1, 10.0), "takeoff climb speed", "", |c| c
        .vehicle
        .takeoff_speed),
    row!("vehicle.land_speed", Some("MPC_LAND_SPEED"), "m/s", closed(0.1, 10.0), "landing descent speed", "", |c| c
        .vehicle
        .land_speed),
    row!(
        "vehicle.plane_heading_deg",
        Some("MIS_PLANE_HDG"),
        "deg",
        closed(-360.0, 360.0),
        "heading of the vertical plane from north: planar +x points this way",
        "",
        |c| c.vehicle.plane_heading_deg
    ),
    row!(
        "vehicle.plane_tolerance",
        Some("MIS_PLANE_TOL"),
        "m",
        closed(0.01, 1000.0),
        "largest distance of a mission item from the plane",
        "",
        |c| c.vehicle.plane_tolerance
    ),
    row!(
        "controller.thrust_fraction",
        Some("MPC_THR_FRAC"),
        "",
        pos_to(1.0),
        "share of F_MAX the position level may ask for (the rest is left for torque)",
        "",
        |c| c.controller.thrust_fraction
    ),
    row!(
        "controller.approach_accel",
        Some("CLF_APPR_ACC"),
        "m/s²",
        SHAPING,
        "deceleration of the position approach profile: beyond r₁ = a/κ² (κ = c + √(k₁/m), r₁ = 8 cm) the \
         position error enters V̂ shaped so that the surface V̂ = 0 closes at √(2a(r − r₁/2))",
        "",
        |c| c.controller.approach_accel
    ),
    row!("controller.approach_speed", Some("CLF_APPR_SPD"), "m/s", SHAPING, "cap on that closing speed", "", |c| c
        .controller
        .approach_speed),
    row!(
        "controller.attitude_approach_fraction",
        Some("CLF_APPR_ATT"),
        "",
        SHAPING,
        "the same for the angle error, with the angular deceleration fraction·M_MAX/J (r₁ = 0.05 rad)",
        "",
        |c| c.controller.attitude_approach_fraction
    ),
    row!(
        "vehicle.position_jump_max",
        Some("COM_POS_JUMP"),
        "m",
        closed(0.01, 1000.0),
        "a plant state this far beyond where the last one could have got to (at the model's largest acceleration) is a fault: not flown on; 0.5 s of them in a row is taken as a reset",
        "",
        |c| c.vehicle.position_jump_max
    ),
    row!(
        "vehicle.rtl_return_alt",
        Some("RTL_RETURN_ALT"),
        "m",
        closed(0.0, 1000.0),
        "AUTO.RTL climbs to at least this height above home before it flies home and lands",
        "",
        |c| c.vehicle.rtl_return_alt
    ),
    row!(
        "vehicle.dl_loss_timeout",
        Some("COM_DL_LOSS_T"),
        "s",
        closed(1.0, 300.0),
        "data-link loss: this long without a HEARTBEAT from any ground station (after one was heard) while armed",
        "",
        |c| c.vehicle.dl_loss_timeout
    ),
    row!(
        "vehicle.dll_action",
        Some("NAV_DLL_ACT"),
        choice &[0, 1, 2, 3, 6],
        "what data-link loss does: 0 nothing, 1 hold, 2 return (AUTO.RTL), 3 land, 6 disarm when landed (land first when airborne)",
        |c| c.vehicle.dll_action
    ),
    row!(
        "vehicle.dll_except",
        Some("COM_DLL_EXCEPT"),
        choice &[0, 1, 2, 3, 4, 5, 6, 7],
        "modes data-link loss leaves alone, bits: 1 mission, 2 hold, 4 offboard",
        |c| c.vehicle.dll_except
    ),
    row!(
        "vehicle.obl_action",
        Some("COM_OBL_RC_ACT"),
        choice &[0, 1, 2, 3, 4, 5],
        "what offboard loss (COM_OF_LOSS_T) does: 0, 1, 2, 5 hold (PX4's position, altitude, manual, hold: this vehicle's hold), 3 return, 4 land",
        |c| c.vehicle.obl_action
    ),
    row!(
        "vehicle.xy_vel_max",
        Some("MPC_XY_VEL_MAX"),
        "m/s",
        closed(0.5, 50.0),
        "largest horizontal speed of a path (position steps, missions, repositions, RTL)",
        "",
        |c| c.vehicle.xy_vel_max
    ),
    row!(
        "vehicle.acc_hor_max",
        Some("MPC_ACC_HOR_MAX"),
        "m/s²",
        closed(0.5, 20.0),
        "largest horizontal acceleration of a path",
        "",
        |c| c.vehicle.acc_hor_max
    ),
    row!(
        "vehicle.z_vel_max_up",
        Some("MPC_Z_VEL_MAX_UP"),
        "m/s",
        closed(0.5, 20.0),
        "largest climb speed of a path",
        "",
        |c| c.vehicle.z_vel_max_up
    ),
    row!(
        "vehicle.z_vel_max_dn",
        Some("MPC_Z_VEL_MAX_DN"),
        "m/s",
        closed(0.5, 20.0),
        "largest descent speed of a path",
        "",
        |c| c.vehicle.z_vel_max_dn
    ),
    row!(
        "vehicle.acc_up_max",
        Some("MPC_ACC_UP_MAX"),
        "m/s²",
        closed(0.5, 20.0),
        "largest upward acceleration of a path",
        "",
        |c| c.vehicle.acc_up_max
    ),
    row!(
        "vehicle.acc_down_max",
        Some("MPC_ACC_DOWN_MAX"),
        "m/s²",
        closed(0.5, 20.0),
        "largest downward acceleration of a path",
        "",
        |c| c.vehicle.acc_down_max
    ),
    row!(
        "vehicle.fence_action",
        Some("GF_ACTION"),
        choice &[0, 1, 2, 3, 5],
        "what a fence breach or a target outside the fence does (once, with a STATUSTEXT): 0 nothing, 1 warning, 2 hold, 3 return (AUTO.RTL), 5 land",
        |c| c.vehicle.fence_action
    ),
    row!(
        "vehicle.fence_max_hor",
        Some("GF_MAX_HOR_DIST"),
        "m",
        closed(0.0, 10_000.0),
        "fence: largest distance from home along the plane; 0: none",
        "",
        |c| c.vehicle.fence_max_hor
    ),
    row!(
        "vehicle.fence_max_ver",
        Some("GF_MAX_VER_DIST"),
        "m",
        closed(0.0, 10_000.0),
        "fence: largest height above home; 0: none",
        "",
        |c| c.vehicle.fence_max_ver
    ),
    row!(
        "vehicle.fence_floor",
        Some("GF_FLOOR"),
        "m",
        closed(0.0, 100.0),
        "fence floor above home, held except while taking off and landing (the project's own); 0: none",
        "",
        |c| c.vehicle.fence_floor
    ),
    row!(
        "controller.barrier_rate",
        Some("CBF_RATE"),
        "1/s",
        closed(0.05, 20.0),
        "fence barrier pole λ: ḧ + 2λḣ + λ²h ≥ 0, so a fence face is closed on at most at λ times its distance",
        "",
        |c| c.controller.barrier_rate
    ),
    row!(
        "controller.barrier_margin",
        Some("CBF_MARGIN"),
        "m",
        closed(0.0, 5.0),
        "distance the fence barriers hold the controller's model from the fence (covers the attitude lag)",
        "",
        |c| c.controller.barrier_margin
    ),
    row!(
        "estimator.delay",
        Some("EST_DELAY"),
        "s",
        closed(0.0, 0.3),
        "how late the plant's state arrives; the estimator predicts over it with the inputs sent since (whole steps, at most 31)",
        "",
        |c| c.estimator.delay
    ),
    row!(
        "controller.motor_tau",
        Some("MOT_TAU"),
        "s",
        closed(0.0, 0.2),
        "rotor time constant (first-order lag); the estimator models it and the orientation level leads its command by it",
        "",
        |c| c.controller.motor_tau
    ),
    row!(
        "estimator.thrust_gain_rate",
        Some("EST_THR_L"),
        "1/s",
        closed(0.0, 50.0),
        "rate at which the thrust effectiveness (model mass / plant mass) is learned from the velocity error along the thrust; 0: not adapted",
        "",
        |c| c.estimator.thrust_gain_rate
    ),
    row!(
        "estimator.torque_gain_rate",
        Some("EST_TRQ_L"),
        "1/s",
        closed(0.0, 50.0),
        "the same for the torque effectiveness (model inertia / plant inertia), from the pitch-rate error against the torque the rotors gave; 0: not adapted",
        "",
        |c| c.estimator.torque_gain_rate
    ),
    row!(
        "estimator.accel_noise",
        Some("EST_ACC_NOISE"),
        "m/s²/√Hz",
        pos_to(100.0),
        "density of the acceleration the model does not explain (Kalman process noise), including the thrust tilted by the pitch estimate's error (g × 1.5 mrad at the reference noise)",
        "",
        |c| c.estimator.accel_noise
    ),
    row!(
        "estimator.angular_accel_noise",
        Some("EST_AACC_NOISE"),
        "rad/s²/√Hz",
        pos_to(1000.0),
        "the same for the pitch acceleration",
        "",
        |c| c.estimator.angular_accel_noise
    ),
    row!(
        "controller.position_softening",
        Some("CLF_SOFT_V"),
        "m/s",
        closed(0.0, 10.0),
        "softening speed s of the position CLF row (the relaxed CLF-QP with slack weight 1/s²): keeps sensor noise near the reference from jerking the thrust direction; 0: the paper's hard row",
        "",
        |c| c.controller.position_softening
    ),
    Setting {
        key: "motors.count",
        param: Some("CA_ROTOR_COUNT"),
        unit: "",
        kind: Kind::Choice(&[2, 3, 4]),
        doc: "rotors on PX4's simulator API (HIL_ACTUATOR_CONTROLS' controls[0..n]); not while armed",
        why: "",
        get: |c: &Config| c.motors.count as f64,
        set: |c: &mut Config, x: f64| c.motors.count = x as usize,
    },
    row!(
        "motors.px[0]",
        Some("CA_ROTOR0_PX"),
        "m",
        closed(-5.0, 5.0),
        "rotor 0's position along the body's x axis, forward (north when level) positive; not while armed",
        "",
        |c| c.motors.px[0]
    ),
    row!(
        "motors.px[1]",
        Some("CA_ROTOR1_PX"),
        "m",
        closed(-5.0, 5.0),
        "rotor 1's position along the body's x axis, forward (north when level) positive; not while armed",
        "",
        |c| c.motors.px[1]
    ),
    row!(
        "motors.px[2]",
        Some("CA_ROTOR2_PX"),
        "m",
        closed(-5.0, 5.0),
        "rotor 2's position along the body's x axis, forward (north when level) positive; not while armed",
        "",
        |c| c.motors.px[2]
    ),
    row!(
        "motors.px[3]",
        Some("CA_ROTOR3_PX"),
        "m",
        closed(-5.0, 5.0),
        "rotor 3's position along the body's x axis, forward (north when level) positive; not while armed",
        "",
        |c| c.motors.px[3]
    ),
    row!(
        "motors.ct[0]",
        Some("CA_ROTOR0_CT"),
        "N",
        closed(0.0, 1000.0),
        "rotor 0's thrust at full output (PX4: thrust = CT · rel(u)); not while armed",
        "",
        |c| c.motors.ct[0]
    ),
    row!(
        "motors.ct[1]",
        Some("CA_ROTOR1_CT"),
        "N",
        closed(0.0, 1000.0),
        "rotor 1's thrust at full output (PX4: thrust = CT · rel(u)); not while armed",
        "",
        |c| c.motors.ct[1]
    ),
    row!(
        "motors.ct[2]",
        Some("CA_ROTOR2_CT"),
        "N",
        closed(0.0, 1000.0),
        "rotor 2's thrust at full output (PX4: thrust = CT · rel(u)); not while armed",
        "",
        |c| c.motors.ct[2]
    ),
    row!(
        "motors.ct[3]",
        Some("CA_ROTOR3_CT"),
        "N",
        closed(0.0, 1000.0),
        "rotor 3's thrust at full output (PX4: thrust = CT · rel(u)); not while armed",
        "",
        |c| c.motors.ct[3]
    ),
    row!(
        "motors.thr_mdl_fac",
        Some("THR_MDL_FAC"),
        "",
        closed(0.0, 1.0),
        "thrust curve: rel(u) = f·u² + (1 − f)·u of a motor's output u (0 linear, 1 quadratic), inverted exactly; not while armed",
        "",
        |c| c.motors.thr_mdl_fac
    ),
    row!(
        "vehicle.pos_fs_delay",
        Some("COM_POS_FS_DELAY"),
        "s",
        closed(1.0, 100.0),
        "flown from the navigation filter: how long the horizontal position may be invalid, armed and airborne, before the position-loss failsafe lands",
        "",
        |c| c.vehicle.pos_fs_delay
    ),
    row!(
        "nav.acc_noise",
        Some("EKF2_ACC_NOISE"),
        "m/s²",
        closed(0.01, 1.0),
        "flown from sensors: accelerometer noise per 10 ms prediction (the filter's density is this × √0.01 s)",
        "",
        |c| c.nav.acc_noise
    ),
    row!(
        "nav.gyr_noise",
        Some("EKF2_GYR_NOISE"),
        "rad/s",
        closed(0.0001, 0.1),
        "flown from sensors: gyro noise per 10 ms prediction",
        "",
        |c| c.nav.gyr_noise
    ),
    row!(
        "nav.acc_b_noise",
        Some("EKF2_ACC_B_NOISE"),
        "m/s³",
        closed(0.0, 0.1),
        "flown from sensors: accelerometer bias process noise (PX4's range ends at 0.01; gazebo's bias walk needs 0.06)",
        "",
        |c| c.nav.acc_b_noise
    ),
    row!(
        "nav.gyr_b_noise",
        Some("EKF2_GYR_B_NOISE"),
        "rad/s²",
        closed(0.0, 0.01),
        "flown from sensors: gyro bias process noise",
        "",
        |c| c.nav.gyr_b_noise
    ),
    row!(
        "nav.gps_p_noise",
        Some("EKF2_GPS_P_NOISE"),
        "m",
        closed(0.01, 10.0),
        "flown from sensors: GNSS position noise floor (a fix's own eph counts when larger)",
        "",
        |c| c.nav.gps_p_noise
    ),
    row!(
        "nav.gps_v_noise",
        Some("EKF2_GPS_V_NOISE"),
        "m/s",
        closed(0.01, 5.0),
        "flown from sensors: GNSS velocity noise floor (a fix's own speed accuracy counts when larger)",
        "",
        |c| c.nav.gps_v_noise
    ),
    row!(
        "nav.baro_noise",
        Some("EKF2_BARO_NOISE"),
        "m",
        closed(0.01, 15.0),
        "flown from sensors: barometric height noise",
        "",
        |c| c.nav.baro_noise
    ),
    row!(
        "nav.gps_delay",
        Some("EKF2_GPS_DELAY"),
        "ms",
        closed(0.0, 300.0),
        "flown from sensors: how old a GNSS fix is when it arrives; not while armed (the filter starts again)",
        "",
        |c| c.nav.gps_delay
    ),
    row!(
        "nav.tau_vel",
        Some("EKF2_TAU_VEL"),
        "s",
        closed(0.0, 1.0),
        "flown from sensors: the output predictor's velocity time constant (PX4 sets no minimum; below the IMU step it is the step: no smoothing)",
        "",
        |c| c.nav.tau_vel
    ),
    row!(
        "nav.tau_pos",
        Some("EKF2_TAU_POS"),
        "s",
        closed(0.1, 1.0),
        "flown from sensors: the output predictor's position time constant",
        "",
        |c| c.nav.tau_pos
    ),
    // TOML only from here on.
    row!(
        "nav.baro_b_noise",
        None,
        "m/s/√Hz",
        closed(0.0, 1.0),
        "flown from sensors: the baro offset's random walk (PX4's is a constant, 0.13)",
        "",
        |c| c.nav.baro_b_noise
    ),
    row!(
        "nav.gps_gm_h",
        None,
        "m",
        closed(0.0, 10.0),
        "flown from sensors: the GNSS position's correlated error, 1σ horizontally (a Gauss–Markov state; EKF2 takes GNSS for white)",
        "",
        |c| c.nav.gps_gm_h
    ),
    row!(
        "nav.gps_gm_v",
        None,
        "m",
        closed(0.0, 10.0),
        "flown from sensors: the same in height",
        "",
        |c| c.nav.gps_gm_v
    ),
    row!(
        "nav.gps_gm_tau",
        None,
        "s",
        closed(0.0, 3600.0),
        "flown from sensors: its correlation time; 0: not modelled (EKF2's white GNSS)",
        "",
        |c| c.nav.gps_gm_tau
    ),
    row!("model.mass", None, "kg", POSITIVE, "m", "", |c| c.model.mass),
    row!("model.inertia", None, "kg·m²", POSITIVE, "J, pitch inertia", "", |c| c.model.inertia),
    row!("model.gravity", None, "m/s²", POSITIVE, "g", "", |c| c.model.gravity),
    row!("model.thrust_max", None, "N", POSITIVE, "F_MAX, 0 ≤ F ≤ F_MAX; must exceed m·g", "", |c| c
        .model
        .thrust_max),
    row!("model.torque_max", None, "N·m", POSITIVE, "M_MAX, \\|M\\| ≤ M_MAX", "", |c| c.model.torque_max),
    row!("model.arm_length", None, "m", POSITIVE, "L, distance between the rotors", "", |c| c.model.arm_length),
    row!(
        "model.rotor_thrust_max",
        None,
        "N",
        POSITIVE,
        "per-rotor limit (used when `controller.rotor_limits`)",
        "",
        |c| c.model.rotor_thrust_max
    ),
    row!("controller.rotor_limits", flag, "add 0 ≤ u₁, u₂ ≤ rotor_thrust_max to the orientation QP", |c| c
        .controller
        .rotor_limits),
    row!(
        "controller.feedforward",
        flag,
        "reference feed-forward in both objectives (false: the paper's ½fᵀQf, ½M²)",
        |c| c.controller.feedforward
    ),
    row!(
        "controller.saturation_aware",
        flag,
        "the position QP keeps f inside the thrust polygon (tilt_max, thrust_y_min, thrust_fraction·F_MAX) as hard \
         rows; when the CLF row cannot hold there, the polygon's force with the largest decrease of V̂ is taken \
         (false: the CLF row alone, then clamps)",
        |c| c.controller.saturation_aware
    ),
    row!(
        "controller.midpoint",
        flag,
        "evaluate the law at the middle of the step the input is held over (state predicted there, reference taken there), so the held input is its mean over the step (false: at the step's start, as the paper does)",
        |c| c.controller.midpoint
    ),
    row!(
        "controller.attitude_nominal",
        flag,
        "the orientation QP stays closest to the torque on its CLF row's boundary (V̇_θ = −η₂V_θ exactly), so inside the actuator polygon the attitude law is one smooth feedback that sensor noise cannot switch on and off (false: closest to the feed-forward J θ̈_c, the row correcting only when that alone decreases V_θ too slowly, as the paper's QP does); the experiments set it, and η₂ ≤ 40 /s, when they tell the controller its sensors are noisy",
        |c| c.controller.attitude_nominal
    ),
    row!("estimator.enabled", flag, "state filter on (false: the controller sees the raw measurement)", |c| c
        .estimator
        .enabled),
    row!(
        "vehicle.target_distance_max",
        None,
        "m",
        POSITIVE,
        "offboard position targets farther than this from home are refused",
        "",
        |c| c.vehicle.target_distance_max
    ),
    row!(
        "vehicle.target_speed_max",
        None,
        "m/s",
        POSITIVE,
        "offboard velocity targets faster than this are refused",
        "",
        |c| c.vehicle.target_speed_max
    ),
    row!(
        "vehicle.target_accel_max",
        None,
        "m/s²",
        POSITIVE,
        "offboard acceleration targets larger than this are refused",
        "",
        |c| c.vehicle.target_accel_max
    ),
    row!(
        "vehicle.home_lat",
        None,
        "deg",
        closed(-90.0, 90.0),
        "home latitude (DO_SET_HOME and .plan files move it)",
        "",
        |c| c.vehicle.home_lat
    ),
    row!("vehicle.home_lon", None, "deg", closed(-180.0, 180.0), "home longitude", "", |c| c.vehicle.home_lon),
    row!("vehicle.home_alt", None, "m", range(Bound::None, Bound::None), "home altitude AMSL", "", |c| c
        .vehicle
        .home_alt),
];

/// The rows that are MAVLink parameters, in `param_index` order.
pub fn params() -> impl Iterator<Item = &'static Setting> {
    SETTINGS.iter().filter(|s| s.param.is_some())
}

/// The row of a TOML key.
pub fn by_key(key: &str) -> Option<&'static Setting> {
    SETTINGS.iter().find(|s| s.key == key)
}

fn value_text(s: &Setting, v: f64) -> String {
    match s.kind {
        Kind::Flag => (v != 0.0).to_string(),
        Kind::Choice(_) => (v as u8).to_string(),
        Kind::Real { .. } if v == f64::INFINITY => "inf".into(),
        Kind::Real { .. } => num(v),
    }
}

/// `docs/PARAMETERS.md`'s tables, generated from [`SETTINGS`] and the defaults.
pub fn markdown() -> String {
    let d = Config::default();
    let mut out = String::new();
    let mut sections: Vec<&str> = Vec::new();
    for s in SETTINGS {
        let sec = s.key.split('.').next().unwrap_or("");
        if !sections.contains(&sec) {
            sections.push(sec);
        }
    }
    // The file's order: the plant first, then the way down the cascade.
    sections.sort_by_key(|s| ["model", "controller", "reference", "estimator", "vehicle"].iter().position(|x| x == s));
    for sec in sections {
        let _ = writeln!(
            out,
            "## `[{sec}]`\n| field | MAVLink | unit | default | range | meaning |\n|---|---|---|---|---|---|"
        );
        for s in SETTINGS.iter().filter(|s| s.key.split('.').next() == Some(sec)) {
            let field = &s.key[sec.len() + 1..];
            let unit = if s.unit.is_empty() { "–" } else { s.unit };
            let param = s.param.unwrap_or("–");
            let _ = writeln!(
                out,
                "| {field} | {param} | {unit} | {} | {} | {} |",
                value_text(s, s.get(&d)),
                s.range_text(),
                s.doc
            );
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_names_are_unique_and_defaults_in_range() {
        let d = Config::default();
        let mut keys: Vec<&str> = SETTINGS.iter().map(|s| s.key).collect();
        keys.sort();
        keys.dedup();
        assert_eq!(keys.len(), SETTINGS.len());
        let mut names: Vec<&str> = params().filter_map(|s| s.param).collect();
        let n = names.len();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), n);
        for s in SETTINGS {
            assert!(s.param.is_none_or(|p| p.len() <= 16), "{}", s.key);
            s.check(s.get(&d)).unwrap_or_else(|e| panic!("default of {}: {e}", s.key));
        }
        // The MAVLink rows come first (param_index order), then the TOML-only ones.
        let first_toml_only = SETTINGS.iter().position(|s| s.param.is_none()).unwrap();
        assert!(SETTINGS[first_toml_only..].iter().all(|s| s.param.is_none()));
    }

    #[test]
    fn get_and_set_address_the_same_field() {
        for (i, s) in SETTINGS.iter().enumerate() {
            let mut c = Config::default();
            let v = match s.kind {
                Kind::Flag => 1.0 - s.get(&c),
                Kind::Choice(set) => set.iter().map(|&k| k as f64).find(|&x| x != s.get(&c)).unwrap(),
                Kind::Real { .. } => s.get(&c) * 0.5 + 0.125,
            };
            s.set_unchecked(&mut c, v);
            assert_eq!(s.get(&c), v, "{}", s.key);
            // and no other row moved
            let d = Config::default();
            for (j, o) in SETTINGS.iter().enumerate() {
                if j != i {
                    assert_eq!(o.get(&c).to_bits(), o.get(&d).to_bits(), "{} moved {}", s.key, o.key);
                }
            }
        }
    }

    #[test]
    fn ranges_refuse_what_they_say() {
        let k1 = by_key("controller.k1").unwrap();
        assert!(k1.check(16.0).is_ok());
        assert!(k1.check(2e4).is_err(), "capped in TOML as over MAVLink");
        let e = k1.check(0.0).unwrap_err().to_string();
        assert!(e.contains("controller.k1") && e.contains("(0, 1e4]") && e.contains("positive definite"), "{e}");
        let tilt = by_key("controller.tilt_max").unwrap();
        assert!(tilt.check(std::f64::consts::FRAC_PI_2).is_err());
        assert!(tilt.range_text().contains("π/2"));
        let obs = by_key("estimator.disturbance_noise").unwrap();
        assert!(obs.check(0.0).is_ok() && obs.check(-1e-9).is_err() && obs.check(f64::NAN).is_err());
        let appr = by_key("controller.approach_accel").unwrap();
        assert!(appr.check(f64::INFINITY).is_ok() && appr.check(f64::NEG_INFINITY).is_err());
        assert!(k1.check(f64::INFINITY).is_err());
        let flag = by_key("controller.feedforward").unwrap();
        assert!(flag.check(1.0).is_ok() && flag.check(0.5).is_err());
    }
}
