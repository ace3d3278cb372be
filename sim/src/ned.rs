//! The planar ↔ NED mapping of `docs/CONVENTIONS.md`, in one place for both
//! the emulator and the daemon.
//!
//! planar x = north, planar y = up = −down, θ = −pitch (FRD, nose up
//! positive), M = −(pitch torque). The vehicle faces north; roll and yaw are
//! zero. ODOMETRY velocities are in the child frame BODY_FRD.

use crate::model::{Input, PlanarParams, State};
use mavlink::dialects::common::{
    HilActuatorControlsFlags, MavEstimatorType, MavFrame, MavModeFlag, ATTITUDE_DATA, HIL_ACTUATOR_CONTROLS_DATA,
    LOCAL_POSITION_NED_DATA, ODOMETRY_DATA,
};

/// NED pitch (rad) of planar θ.
pub fn pitch_of(theta: f64) -> f64 {
    -theta
}

/// The attitude quaternion [w, x, y, z] (NED/FRD) of planar pitch θ: a
/// rotation by `pitch_of(θ)` about east.
pub fn quaternion_of(theta: f64) -> [f32; 4] {
    let half = pitch_of(theta) / 2.0;
    [half.cos() as f32, 0.0, half.sin() as f32, 0.0]
}

/// Planar state as an ODOMETRY message at `time_usec`.
pub fn odometry(x: &State, time_usec: u64) -> ODOMETRY_DATA {
    let pitch = pitch_of(x[2]);
    let (s, c) = pitch.sin_cos();
    let (vn, vd) = (x[3], -x[4]);
    // body FRD velocity = Rᵀ v_ned, R = rotation by pitch about east
    let (vbx, vbz) = (c * vn - s * vd, s * vn + c * vd);
    let cov = [f32::NAN; 21];
    ODOMETRY_DATA {
        time_usec,
        x: x[0] as f32,
        y: 0.0,
        z: -x[1] as f32,
        q: quaternion_of(x[2]),
        vx: vbx as f32,
        vy: 0.0,
        vz: vbz as f32,
        rollspeed: 0.0,
        pitchspeed: -x[5] as f32,
        yawspeed: 0.0,
        pose_covariance: cov,
        velocity_covariance: cov,
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        reset_counter: 0,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_NAIVE,
        quality: 100,
    }
}

/// Why a state message was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StateError {
    #[error("non-finite value in the plant state")]
    NonFinite,
    #[error("unsupported ODOMETRY frame {0:?}/{1:?} (need LOCAL_NED with BODY_FRD or LOCAL_NED velocities)")]
    Frame(MavFrame, MavFrame),
}

/// Planar state from an ODOMETRY message (pitch from the quaternion; the
/// east, roll and yaw parts are dropped: the vehicle lives in the plane).
pub fn from_odometry(o: &ODOMETRY_DATA) -> Result<State, StateError> {
    if o.frame_id != MavFrame::MAV_FRAME_LOCAL_NED && o.frame_id != MavFrame::MAV_FRAME_LOCAL_FRD {
        return Err(StateError::Frame(o.frame_id, o.child_frame_id));
    }
    let [w, qx, qy, qz] = o.q.map(|v| v as f64);
    // pitch = asin(2(w qy − qz qx))
    let pitch = (2.0 * (w * qy - qz * qx)).clamp(-1.0, 1.0).asin();
    let (s, c) = pitch.sin_cos();
    let (vb_x, vb_z) = (o.vx as f64, o.vz as f64);
    let (vn, vd) = match o.child_frame_id {
        MavFrame::MAV_FRAME_BODY_FRD => (c * vb_x + s * vb_z, -s * vb_x + c * vb_z),
        MavFrame::MAV_FRAME_LOCAL_NED => (vb_x, vb_z),
        other => return Err(StateError::Frame(o.frame_id, other)),
    };
    let x = State::new(o.x as f64, -(o.z as f64), -pitch, vn, -vd, -(o.pitchspeed as f64));
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err(StateError::NonFinite)
    }
}

/// Planar state from LOCAL_POSITION_NED + ATTITUDE (plants without ODOMETRY).
pub fn from_position_attitude(p: &LOCAL_POSITION_NED_DATA, a: &ATTITUDE_DATA) -> Result<State, StateError> {
    let x =
        State::new(p.x as f64, -(p.z as f64), -(a.pitch as f64), p.vx as f64, -(p.vz as f64), -(a.pitchspeed as f64));
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err(StateError::NonFinite)
    }
}

/// HIL_ACTUATOR_CONTROLS for `(F, M)`: group-0 order, pitch torque in
/// −1..1 (= −M / M_MAX), thrust in 0..1 (= F / F_MAX).
pub fn actuator_controls(
    u: Input,
    p: &PlanarParams,
    time_usec: u64,
    armed: bool,
    lockstep: bool,
) -> HIL_ACTUATOR_CONTROLS_DATA {
    let mut controls = [0.0f32; 16];
    controls[1] = (-u.torque / p.torque_max).clamp(-1.0, 1.0) as f32;
    controls[3] = (u.thrust / p.thrust_max).clamp(0.0, 1.0) as f32;
    let mut mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    HIL_ACTUATOR_CONTROLS_DATA {
        time_usec,
        flags: if lockstep {
            HilActuatorControlsFlags::HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
        } else {
            HilActuatorControlsFlags::empty()
        },
        controls,
        mode,
    }
}

/// `(F, M)` from group-0 controls, clamped to the plant's limits; anything
/// non-finite counts as zero.
pub fn input_from_controls(controls: &[f32], p: &PlanarParams) -> Input {
    let f = |i: usize| controls.get(i).map(|v| *v as f64).filter(|v| v.is_finite()).unwrap_or(0.0);
    Input::new((f(3).clamp(0.0, 1.0)) * p.thrust_max, -(f(1).clamp(-1.0, 1.0)) * p.torque_max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odometry_round_trip() {
        let x = State::new(3.0, 7.0, 0.4, -1.5, 2.0, 0.3);
        let o = odometry(&x, 123);
        assert!(o.z < 0.0, "altitude up is NED down negative");
        assert!(o.q[2] < 0.0, "positive θ is nose down: negative pitch");
        let y = from_odometry(&o).unwrap();
        assert!((x - y).norm() < 1e-5, "{x} vs {y}");
    }

    #[test]
    fn position_attitude_round_trip() {
        let x = State::new(-2.0, 4.0, -0.2, 0.5, -0.7, -0.1);
        let p = LOCAL_POSITION_NED_DATA { x: -2.0, y: 0.0, z: -4.0, vx: 0.5, vy: 0.0, vz: 0.7, time_boot_ms: 0 };
        let a = ATTITUDE_DATA { pitch: 0.2, pitchspeed: 0.1, ..Default::default() };
        assert!((from_position_attitude(&p, &a).unwrap() - x).norm() < 1e-6);
    }

    #[test]
    fn actuator_round_trip_and_signs() {
        let p = PlanarParams::default();
        let u = Input::new(10.0, 2.0);
        let c = actuator_controls(u, &p, 5, true, true);
        assert!(c.controls[1] < 0.0, "positive planar torque is negative pitch torque");
        let v = input_from_controls(&c.controls, &p);
        assert!((v.thrust - 10.0).abs() < 1e-5 && (v.torque - 2.0).abs() < 1e-5);
        let bad = input_from_controls(&[f32::NAN, f32::NAN, 0.0, f32::INFINITY], &p);
        assert_eq!(bad.torque, 0.0);
        assert_eq!(bad.thrust, 0.0);
    }
}
