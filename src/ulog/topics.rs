//! The logged topics: PX4's uORB names, field names and types (PX4's
//! `msg/*.msg`, each cut to the fields this vehicle fills and the ones
//! Flight Review's and PlotJuggler's views read), and this controller's
//! own, each built from a [`LogSnapshot`]. Pure.
//!
//! Frames are PX4's: local NED (x along the plane = planar x, z = −y),
//! body FRD (pitch = −θ), thrust and torque setpoints normalised (thrust
//! −z). Intervals are PX4's default logging profile (`logged_topics.cpp`);
//! 0 is every control step, [`ON_CHANGE`] when the content changes (and
//! once a second).

use super::format::{arr, f, Field, Payload, Ty::*};
use crate::vehicle::snapshot::LogSnapshot;
use crate::vehicle::Mode;
use mavlink::dialects::common::MavLandedState;
use planar_sim::ned;

/// Logged when the content changes, and at least every this many µs.
pub const ON_CHANGE: u64 = u64::MAX;
pub const REFRESH_US: u64 = 1_000_000;

/// One logged topic.
pub struct Topic {
    pub name: &'static str,
    pub fields: &'static [Field],
    /// Logging interval in plant µs (0: every step; [`ON_CHANGE`]).
    pub interval_us: u64,
    pub encode: fn(&LogSnapshot, &mut Payload),
}

/// PX4's `vehicle_status.nav_state` of a mode.
pub fn nav_state(m: Mode) -> u8 {
    match m {
        Mode::Mission => 3,
        Mode::Hold => 4,
        Mode::Rtl => 5,
        Mode::Offboard => 14,
        Mode::Takeoff => 17,
        Mode::Land => 18,
    }
}

/// PX4's `vehicle_status.arming_state`: 1 disarmed, 2 armed.
pub fn arming_state(armed: bool) -> u8 {
    if armed {
        2
    } else {
        1
    }
}

fn us(t: Option<f64>) -> u64 {
    t.map_or(0, |t| (t * 1e6).round().max(0.0) as u64)
}

/// Planar (x, y) as NED `[x, 0, −y]`.
fn ned3(x: f64, y: f64) -> [f32; 3] {
    [x as f32, 0.0, -y as f32]
}

const T: Field = f(U64, "timestamp");
const TS: Field = f(U64, "timestamp_sample");

pub static TOPICS: &[Topic] = &[
    Topic {
        name: "vehicle_local_position",
        fields: &[
            T,
            TS,
            f(Bool, "xy_valid"),
            f(Bool, "z_valid"),
            f(Bool, "v_xy_valid"),
            f(Bool, "v_z_valid"),
            f(F32, "x"),
            f(F32, "y"),
            f(F32, "z"),
            f(F32, "vx"),
            f(F32, "vy"),
            f(F32, "vz"),
            f(F32, "z_deriv"),
            f(F32, "ax"),
            f(F32, "ay"),
            f(F32, "az"),
            f(F32, "heading"),
            f(Bool, "xy_global"),
            f(Bool, "z_global"),
            f(U64, "ref_timestamp"),
            f(F64, "ref_lat"),
            f(F64, "ref_lon"),
            f(F32, "ref_alt"),
            f(F32, "eph"),
            f(F32, "epv"),
        ],
        interval_us: 100_000,
        encode: |s, p| {
            let x = &s.state;
            p.u64(s.time_usec).u64(s.time_usec).bool(true).bool(true).bool(true).bool(true);
            p.f32s(&ned3(x[0], x[1])).f32s(&ned3(x[3], x[4])).f32(-x[4] as f32);
            p.f32s(&ned3(s.accel.x, s.accel.y)).f32(0.0).bool(true).bool(true).u64(0);
            p.f64(s.geo.lat).f64(s.geo.lon).f32(s.geo.alt as f32).f32(0.0).f32(0.0);
        },
    },
    Topic {
        name: "vehicle_global_position",
        fields: &[
            T,
            TS,
            f(F64, "lat"),
            f(F64, "lon"),
            f(F32, "alt"),
            f(F32, "eph"),
            f(F32, "epv"),
            f(Bool, "dead_reckoning"),
        ],
        interval_us: 200_000,
        encode: |s, p| {
            let (sn, cs) = s.geo.heading_deg.to_radians().sin_cos();
            let (lat, lon) = s.geo.lat_lon(s.state[0] * cs, s.state[0] * sn);
            p.u64(s.time_usec).u64(s.time_usec).f64(lat as f64 * 1e-7).f64(lon as f64 * 1e-7);
            p.f32((s.geo.alt + s.state[1]) as f32).f32(0.0).f32(0.0).bool(false);
        },
    },
    Topic {
        name: "vehicle_attitude",
        fields: &[T, TS, arr(F32, 4, "q"), arr(F32, 4, "delta_q_reset"), f(U8, "quat_reset_counter")],
        interval_us: 50_000,
        encode: |s, p| {
            p.u64(s.time_usec).u64(s.time_usec).f32s(&ned::quaternion_of(s.state[2])).f32s(&[0.0; 4]).u8(0);
        },
    },
    Topic {
        name: "vehicle_angular_velocity",
        fields: &[T, TS, arr(F32, 3, "xyz"), arr(F32, 3, "xyz_derivative")],
        interval_us: 20_000,
        encode: |s, p| {
            p.u64(s.time_usec).u64(s.time_usec).f32s(&[0.0, -s.state[5] as f32, 0.0]);
            p.f32s(&[0.0, -s.angular_accel as f32, 0.0]);
        },
    },
    Topic {
        name: "trajectory_setpoint",
        fields: &[
            T,
            arr(F32, 3, "position"),
            arr(F32, 3, "velocity"),
            arr(F32, 3, "acceleration"),
            arr(F32, 3, "jerk"),
            f(F32, "yaw"),
            f(F32, "yawspeed"),
        ],
        interval_us: 200_000,
        encode: |s, p| {
            let r = &s.reference;
            p.u64(s.time_usec).f32s(&ned3(r.p.x, r.p.y)).f32s(&ned3(r.v.x, r.v.y));
            p.f32s(&ned3(r.a.x, r.a.y)).f32s(&ned3(r.j.x, r.j.y)).f32(0.0).f32(0.0);
        },
    },
    Topic {
        name: "vehicle_local_position_setpoint",
        fields: &[
            T,
            f(F32, "x"),
            f(F32, "y"),
            f(F32, "z"),
            f(F32, "yaw"),
            f(F32, "yawspeed"),
            f(F32, "vx"),
            f(F32, "vy"),
            f(F32, "vz"),
            arr(F32, 3, "acceleration"),
            arr(F32, 3, "thrust"),
        ],
        interval_us: 100_000,
        encode: |s, p| {
            let r = &s.reference;
            let tv = s.thrust_vector / s.model.thrust_max;
            p.u64(s.time_usec).f32s(&ned3(r.p.x, r.p.y)).f32(0.0).f32(0.0).f32s(&ned3(r.v.x, r.v.y));
            p.f32s(&ned3(r.a.x, r.a.y)).f32s(&ned3(tv.x, tv.y));
        },
    },
    Topic {
        name: "vehicle_attitude_setpoint",
        fields: &[
            T,
            f(F32, "roll_body"),
            f(F32, "pitch_body"),
            f(F32, "yaw_body"),
            f(F32, "yaw_sp_move_rate"),
            arr(F32, 4, "q_d"),
            arr(F32, 3, "thrust_body"),
        ],
        interval_us: 50_000,
        encode: |s, p| {
            p.u64(s.time_usec).f32(0.0).f32(-s.theta_c as f32).f32(0.0).f32(0.0);
            p.f32s(&ned::quaternion_of(s.theta_c)).f32s(&[0.0, 0.0, -(s.thrust_c / s.model.thrust_max) as f32]);
        },
    },
    Topic {
        name: "vehicle_rates_setpoint",
        fields: &[T, f(F32, "roll"), f(F32, "pitch"), f(F32, "yaw"), arr(F32, 3, "thrust_body")],
        interval_us: 20_000,
        encode: |s, p| {
            p.u64(s.time_usec).f32(0.0).f32(-s.omega_c as f32).f32(0.0);
            p.f32s(&[0.0, 0.0, -(s.thrust_c / s.model.thrust_max) as f32]);
        },
    },
    Topic {
        name: "vehicle_thrust_setpoint",
        fields: &[T, TS, arr(F32, 3, "xyz")],
        interval_us: 20_000,
        encode: |s, p| {
            p.u64(s.time_usec).u64(s.time_usec).f32s(&[0.0, 0.0, -s.thrust_control]);
        },
    },
    Topic {
        name: "vehicle_torque_setpoint",
        fields: &[T, TS, arr(F32, 3, "xyz")],
        interval_us: 20_000,
        encode: |s, p| {
            p.u64(s.time_usec).u64(s.time_usec).f32s(&[0.0, s.pitch_control, 0.0]);
        },
    },
    Topic {
        name: "actuator_motors",
        fields: &[T, TS, f(U16, "reversible_flags"), arr(F32, 12, "control")],
        interval_us: 100_000,
        encode: |s, p| {
            p.u64(s.time_usec).u64(s.time_usec).u16(0);
            for i in 0..12 {
                // PX4: NaN for the outputs no motor uses
                p.f32(if i < s.motor_count as usize { s.motors[i] } else { f32::NAN });
            }
        },
    },
    Topic {
        name: "vehicle_status",
        fields: &[
            T,
            f(U64, "armed_time"),
            f(U64, "takeoff_time"),
            f(U8, "arming_state"),
            f(U8, "nav_state"),
            f(U8, "nav_state_user_intention"),
            f(U8, "vehicle_type"),
            f(Bool, "failsafe"),
            f(U8, "system_type"),
            f(U8, "system_id"),
            f(U8, "component_id"),
        ],
        interval_us: ON_CHANGE,
        encode: |s, p| {
            let armed_time = if s.armed { us(s.armed_at) } else { 0 };
            let takeoff_time = if s.armed { us(s.took_off_at) } else { 0 };
            let nav = nav_state(s.mode);
            p.u64(s.time_usec).u64(armed_time).u64(takeoff_time).u8(arming_state(s.armed)).u8(nav).u8(nav);
            // VEHICLE_TYPE_ROTARY_WING, MAV_TYPE_QUADROTOR
            p.u8(1).bool(false).u8(2).u8(s.sysid).u8(1);
        },
    },
    Topic {
        name: "vehicle_land_detected",
        fields: &[
            T,
            f(Bool, "freefall"),
            f(Bool, "ground_contact"),
            f(Bool, "maybe_landed"),
            f(Bool, "landed"),
            f(Bool, "in_ground_effect"),
            f(Bool, "in_descend"),
            f(Bool, "at_rest"),
        ],
        interval_us: ON_CHANGE,
        encode: |s, p| {
            let landed = s.landed == MavLandedState::MAV_LANDED_STATE_ON_GROUND;
            let near = s.state[1] <= s.home_y + 0.05;
            p.u64(s.time_usec).bool(false).bool(near).bool(landed).bool(landed).bool(false);
            p.bool(s.state[4] < -0.1).bool(landed && s.state[3].hypot(s.state[4]) < 0.1);
        },
    },
    Topic {
        name: "geofence_result",
        fields: &[
            T,
            f(U8, "geofence_violation_reason"),
            f(Bool, "primary_geofence_breached"),
            f(U8, "primary_geofence_action"),
            f(Bool, "home_required"),
        ],
        interval_us: ON_CHANGE,
        encode: |s, p| {
            // reason 1: the fence's own breach (PX4's 1 is "max distance"; 0 none)
            let reason = if s.fence_breached { 1 } else { 0 };
            p.u64(s.time_usec).u8(reason).bool(s.fence_breached).u8(if s.fence_on { s.fence_action } else { 0 });
            p.bool(false);
        },
    },
    Topic {
        name: "estimator_states",
        fields: &[T, TS, arr(F32, 24, "states"), f(U8, "n_states")],
        interval_us: 1_000_000,
        encode: |s, p| {
            // EKF2's layout: q 0–3, velocity NED 4–6, position NED 7–9, gyro
            // bias 10–12, accelerometer bias 13–15 (here: the disturbance
            // observer's acceleration d̂/m), magnetic field, wind: zero
            let e = &s.estimate;
            let d = s.disturbance / s.model.mass;
            p.u64(s.time_usec).u64(s.time_usec).f32s(&ned::quaternion_of(e[2]));
            p.f32s(&ned3(e[3], e[4])).f32s(&ned3(e[0], e[1])).f32s(&[0.0; 3]).f32s(&ned3(d.x, d.y));
            p.f32s(&[0.0; 8]).u8(24);
        },
    },
    Topic {
        name: "estimator_innovations",
        fields: &[
            T,
            TS,
            arr(F32, 2, "ev_hvel"),
            f(F32, "ev_vvel"),
            arr(F32, 2, "ev_hpos"),
            f(F32, "ev_vpos"),
            f(F32, "heading"),
        ],
        interval_us: 0,
        encode: |s, p| {
            // the plant state is PX4's external vision (ODOMETRY); NED; as
            // EKF2's, prediction − measurement (the estimator's y − x̂⁻ negated)
            let i = &s.innovation;
            p.u64(s.time_usec).u64(s.time_usec).f32s(&[-i[3] as f32, 0.0]).f32(i[4] as f32);
            p.f32s(&[-i[0] as f32, 0.0]).f32(i[1] as f32).f32(0.0);
        },
    },
    Topic {
        name: "clf_qp_status",
        fields: &[
            T,
            f(F32, "v_pos"),
            f(F32, "v_pos_dot_bound"),
            f(F32, "v_att"),
            f(F32, "v_att_dot_bound"),
            f(F32, "slack"),
            f(Bool, "position_active"),
            f(Bool, "attitude_active"),
            f(Bool, "interior"),
            f(Bool, "limited"),
            f(Bool, "recovery"),
            f(Bool, "position_fault"),
            f(Bool, "attitude_fault"),
            f(F32, "barrier_h"),
            f(Bool, "barrier_active"),
            f(U8, "solver"),
            f(F32, "solve_time_us"),
            arr(F32, 2, "force"),
            arr(F32, 2, "thrust_vector"),
            f(F32, "thrust_c"),
            f(F32, "theta_c"),
            f(F32, "omega_c"),
            f(F32, "alpha_c"),
            f(F32, "thrust"),
            f(F32, "torque"),
            arr(F32, 2, "position"),
            arr(F32, 2, "ref_position"),
            arr(F32, 2, "ref_velocity"),
            f(F32, "theta"),
        ],
        interval_us: 0,
        encode: |s, p| {
            let v = |a: nalgebra::Vector2<f64>| [a.x as f32, a.y as f32];
            p.u64(s.time_usec).f32(s.v_pos as f32).f32(s.v_pos_dot_bound as f32).f32(s.v_att as f32);
            p.f32(s.v_att_dot_bound as f32).f32(s.slack as f32);
            p.bool(s.position_active).bool(s.attitude_active).bool(s.interior).bool(s.limited).bool(s.recovery);
            p.bool(s.position_fault).bool(s.attitude_fault).f32(s.barrier_h as f32).bool(s.barrier_active);
            p.u8(s.solver as u8).f32(s.step_time_us as f32).f32s(&v(s.force)).f32s(&v(s.thrust_vector));
            p.f32(s.thrust_c as f32).f32(s.theta_c as f32).f32(s.omega_c as f32).f32(s.alpha_c as f32);
            p.f32(s.input.thrust as f32).f32(s.input.torque as f32);
            p.f32s(&[s.state[0] as f32, s.state[1] as f32]).f32s(&v(s.reference.p)).f32s(&v(s.reference.v));
            p.f32(s.state[2] as f32);
        },
    },
    Topic {
        name: "clf_qp_estimator",
        fields: &[
            T,
            arr(F32, 6, "estimate"),
            arr(F32, 6, "innovation"),
            arr(F32, 2, "disturbance"),
            f(F32, "thrust_gain_error"),
            f(F32, "torque_gain_error"),
        ],
        interval_us: 0,
        encode: |s, p| {
            p.u64(s.time_usec);
            for v in s.estimate.iter().chain(s.innovation.iter()) {
                p.f32(*v as f32);
            }
            p.f32s(&[s.disturbance.x as f32, s.disturbance.y as f32]);
            p.f32(s.thrust_gain_error as f32).f32(s.torque_gain_error as f32);
        },
    },
];

/// The index of a topic (its `msg_id` in the log).
pub fn index_of(name: &str) -> Option<usize> {
    TOPICS.iter().position(|t| t.name == name)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::config::Config;
    use crate::control::SolverKind;
    use crate::vehicle::{Vehicle, VehicleConfig};

    /// A snapshot of a vehicle that has seen one state.
    pub(crate) fn snapshot() -> LogSnapshot {
        let mut v = Vehicle::new(Config::default(), VehicleConfig::default(), SolverKind::Exact);
        let mut x = planar_sim::State::zeros();
        x[0] = 1.5;
        x[1] = 2.0;
        x[2] = 0.1;
        x[4] = -0.5;
        v.control(x, 1_000_000, 0.0);
        v.log_snapshot().unwrap()
    }

    #[test]
    fn every_topic_fills_its_format_exactly() {
        let s = snapshot();
        for t in TOPICS {
            let mut p = Payload::new(t.fields, Vec::new());
            (t.encode)(&s, &mut p);
            assert!(p.complete(), "{}: fields left unwritten", t.name);
            assert_eq!(p.bytes.len(), super::super::format::size_of(t.fields), "{}", t.name);
            assert_eq!(&p.bytes[..8], &s.time_usec.to_le_bytes(), "{}: the timestamp comes first", t.name);
            assert_eq!(t.fields[0], T, "{}", t.name);
        }
        let names: std::collections::HashSet<_> = TOPICS.iter().map(|t| t.name).collect();
        assert_eq!(names.len(), TOPICS.len(), "topic names are unique");
    }

    #[test]
    fn the_local_position_is_ned_of_the_plant_state() {
        let s = snapshot();
        let t = &TOPICS[index_of("vehicle_local_position").unwrap()];
        let mut p = Payload::new(t.fields, Vec::new());
        (t.encode)(&s, &mut p);
        // after timestamp, timestamp_sample, four bools: x, y, z, vx, vy, vz
        let at = |k: usize| f32::from_le_bytes(p.bytes[20 + 4 * k..24 + 4 * k].try_into().unwrap());
        assert_eq!((at(0), at(1), at(2)), (1.5, 0.0, -2.0));
        assert_eq!(at(5), 0.5, "vz is down");
    }

    #[test]
    fn modes_are_px4_nav_states() {
        assert_eq!(nav_state(Mode::Offboard), 14);
        assert_eq!(nav_state(Mode::Hold), 4);
        assert_eq!(nav_state(Mode::Land), 18);
        assert_eq!((arming_state(false), arming_state(true)), (1, 2));
    }
}
