//! PX4's simulator MAVLink API (`src/modules/simulation/simulator_mavlink`
//! in PX4-Autopilot; PX4-SITL_gazebo-classic's mavlink_interface), pure:
//! the planar state as the messages a PX4 simulator sends (HIL_SENSOR,
//! HIL_GPS, HIL_STATE_QUATERNION), and back.
//!
//! Frames and units as PX4 reads them: HIL_SENSOR in the body's FRD frame
//! (specific force m/s², so level at rest z = −g; rates rad/s; pressure
//! hPa; magnetic field gauss), HIL_GPS and HIL_STATE_QUATERNION global
//! (degE7, mm AMSL, cm/s NED; accelerations mG). The plane's +x is north
//! (the vehicle's MIS_PLANE_HDG = 0 as the emulator has it); the origin is
//! the simulator's home.

use crate::model::State;
use crate::ned;
use mavlink::dialects::common::*;

/// The earth radius of the flat-earth conversion both sides use (m).
pub const EARTH_RADIUS: f64 = 6_371_000.0;
/// Standard gravity, for mG (m/s²).
pub const G0: f64 = 9.80665;

/// A geodetic origin and the heading of the plane (deg from north).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Origin {
    pub lat: f64,
    pub lon: f64,
    pub alt: f64,
    pub heading_deg: f64,
}

impl Default for Origin {
    /// PX4 SITL's default home (Gazebo's and jMAVSim's worlds too).
    fn default() -> Self {
        Self { lat: 47.397742, lon: 8.545594, alt: 488.0, heading_deg: 0.0 }
    }
}

impl Origin {
    /// (north, east) of a lat/lon (degE7), equirectangular.
    pub fn north_east(&self, lat_e7: i32, lon_e7: i32) -> (f64, f64) {
        let (lat, lon) = (lat_e7 as f64 * 1e-7, lon_e7 as f64 * 1e-7);
        let n = (lat - self.lat).to_radians() * EARTH_RADIUS;
        let e = (lon - self.lon).to_radians() * EARTH_RADIUS * self.lat.to_radians().cos();
        (n, e)
    }

    /// degE7 of a (north, east) offset (the inverse of [`Origin::north_east`]).
    pub fn lat_lon(&self, n: f64, e: f64) -> (i32, i32) {
        let lat = self.lat + (n / EARTH_RADIUS).to_degrees();
        let lon = self.lon + (e / (EARTH_RADIUS * self.lat.to_radians().cos())).to_degrees();
        ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
    }

    /// (north, east) of planar x.
    fn ne_of(&self, x: f64) -> (f64, f64) {
        let (s, c) = self.heading_deg.to_radians().sin_cos();
        (x * c, x * s)
    }

    /// Planar x of a (north, east) offset (its part along the plane).
    fn x_of(&self, n: f64, e: f64) -> f64 {
        let (s, c) = self.heading_deg.to_radians().sin_cos();
        n * c + e * s
    }
}

/// Body FRD (x, z) of an NED (north, down) vector at planar pitch θ.
fn body_of(theta: f64, n: f64, d: f64) -> (f64, f64) {
    let (s, c) = ned::pitch_of(theta).sin_cos();
    (c * n - s * d, s * n + c * d)
}

/// The specific force (what an accelerometer reads) in the body's FRD
/// frame, from the planar acceleration `acc` = (ẍ, ÿ) (m/s², y up): `a − g`.
pub fn specific_force(theta: f64, acc: [f64; 2], gravity: f64) -> (f64, f64) {
    // NED: north ẍ, down −(ÿ + g)
    body_of(theta, acc[0], -(acc[1] + gravity))
}

/// ISA pressure (hPa) at an altitude AMSL (m), and back: what PX4's
/// simulators send and its baro driver reads.
pub fn pressure_hpa(alt: f64) -> f64 {
    1013.25 * (1.0 - alt / 44_330.0).powf(5.255)
}

pub fn altitude_of_pressure(hpa: f64) -> f64 {
    44_330.0 * (1.0 - (hpa / 1013.25).powf(1.0 / 5.255))
}

/// HIL_SENSOR's `fields_updated`: accelerometer, gyro, magnetometer, absolute
/// pressure, pressure altitude, temperature (no differential pressure).
pub const SENSOR_FIELDS: u32 = 0b1_1011_1111_1111;

/// The earth's field near PX4 SITL's home (gauss, NED), as the simulators' default.
pub const MAG_NED: [f64; 3] = [0.21523, 0.00771, 0.42741];

/// HIL_SENSOR for state `x` with planar acceleration `acc` at `time_usec`
/// (noise-free: the values the model implies).
pub fn hil_sensor(x: &State, acc: [f64; 2], gravity: f64, origin: &Origin, time_usec: u64) -> HIL_SENSOR_DATA {
    let (ax, az) = specific_force(x[2], acc, gravity);
    let (mx, mz) = body_of(x[2], MAG_NED[0], MAG_NED[2]);
    let alt = origin.alt + x[1];
    HIL_SENSOR_DATA {
        time_usec,
        xacc: ax as f32,
        yacc: 0.0,
        zacc: az as f32,
        xgyro: 0.0,
        ygyro: -x[5] as f32,
        zgyro: 0.0,
        xmag: mx as f32,
        ymag: MAG_NED[1] as f32,
        zmag: mz as f32,
        abs_pressure: pressure_hpa(alt) as f32,
        diff_pressure: 0.0,
        pressure_alt: alt as f32,
        temperature: 15.0 - 0.0065 * alt as f32,
        fields_updated: HilSensorUpdatedFlags::from_bits_truncate(SENSOR_FIELDS),
        id: 0,
    }
}

/// HIL_STATE_QUATERNION (ground truth) for state `x`.
pub fn hil_state_quaternion(
    x: &State,
    acc: [f64; 2],
    gravity: f64,
    origin: &Origin,
    time_usec: u64,
) -> HIL_STATE_QUATERNION_DATA {
    let (n, e) = origin.ne_of(x[0]);
    let (lat, lon) = origin.lat_lon(n, e);
    let (vn, ve) = origin.ne_of(x[3]);
    let (ax, az) = specific_force(x[2], acc, gravity);
    let cm = |v: f64| (v * 100.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
    let mg = |v: f64| (v / G0 * 1000.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
    let speed = (x[3] * x[3] + x[4] * x[4]).sqrt();
    HIL_STATE_QUATERNION_DATA {
        time_usec,
        attitude_quaternion: ned::quaternion_of(x[2]),
        rollspeed: 0.0,
        pitchspeed: -x[5] as f32,
        yawspeed: 0.0,
        lat,
        lon,
        alt: ((origin.alt + x[1]) * 1000.0).round() as i32,
        vx: cm(vn),
        vy: cm(ve),
        vz: cm(-x[4]),
        ind_airspeed: (speed * 100.0).round().min(u16::MAX as f64) as u16,
        true_airspeed: (speed * 100.0).round().min(u16::MAX as f64) as u16,
        xacc: mg(ax),
        yacc: 0,
        zacc: mg(az),
    }
}

/// HIL_GPS (a 3D fix of ten satellites, 0.5 m horizontal and 0.8 m
/// vertical accuracy claimed) for state `x`.
pub fn hil_gps(x: &State, origin: &Origin, time_usec: u64) -> HIL_GPS_DATA {
    let (n, e) = origin.ne_of(x[0]);
    let (lat, lon) = origin.lat_lon(n, e);
    let (vn, ve) = origin.ne_of(x[3]);
    let cm = |v: f64| (v * 100.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
    let ground = (vn * vn + ve * ve).sqrt();
    let cog = if ground > 0.05 { (ve.atan2(vn).to_degrees().rem_euclid(360.0) * 100.0) as u16 } else { u16::MAX };
    HIL_GPS_DATA {
        time_usec,
        fix_type: 3,
        lat,
        lon,
        alt: ((origin.alt + x[1]) * 1000.0).round() as i32,
        eph: 50,
        epv: 80,
        vel: (ground * 100.0).round().min(u16::MAX as f64 - 1.0) as u16,
        vn: cm(vn),
        ve: cm(ve),
        vd: cm(-x[4]),
        cog,
        satellites_visible: 10,
        ..Default::default()
    }
}

/// Why a simulator's state was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Px4StateError {
    #[error("non-finite attitude or rate in HIL_STATE_QUATERNION")]
    NonFinite,
    #[error("HIL_STATE_QUATERNION's attitude is not a unit quaternion (norm {0})")]
    NotUnit(f64),
    #[error("HIL_STATE_QUATERNION is {0:.0} m from the origin: not this vehicle's world")]
    Far(f64),
}

/// The planar state in a HIL_STATE_QUATERNION, relative to `origin`: x
/// along the plane, y = altitude above the origin, θ from the attitude's
/// pitch, velocities from cm/s (so quantised to 1 cm/s), the pitch rate.
/// The positions are degE7 (about 1.1 cm of latitude) and mm.
pub fn from_hil_state_quaternion(m: &HIL_STATE_QUATERNION_DATA, origin: &Origin) -> Result<State, Px4StateError> {
    let q = m.attitude_quaternion.map(|v| v as f64);
    if !q.iter().all(|v| v.is_finite()) || !m.pitchspeed.is_finite() {
        return Err(Px4StateError::NonFinite);
    }
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > 0.01 {
        return Err(Px4StateError::NotUnit(norm));
    }
    let [w, qx, qy, qz] = q.map(|v| v / norm);
    let pitch = (2.0 * (w * qy - qz * qx)).clamp(-1.0, 1.0).asin();
    let (n, e) = origin.north_east(m.lat, m.lon);
    let far = n.hypot(e);
    if far > 100_000.0 {
        return Err(Px4StateError::Far(far));
    }
    let x = origin.x_of(n, e);
    let y = m.alt as f64 * 1e-3 - origin.alt;
    let vx = origin.x_of(m.vx as f64 * 0.01, m.vy as f64 * 0.01);
    let vy = -(m.vz as f64) * 0.01;
    Ok(State::new(x, y, -pitch, vx, vy, -(m.pitchspeed as f64)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_at_rest_the_accelerometer_reads_minus_g_and_pressure_is_isa() {
        let x = State::zeros();
        let s = hil_sensor(&x, [0.0, 0.0], 9.81, &Origin::default(), 10_000);
        assert!((s.zacc as f64 + 9.81).abs() < 1e-6 && s.xacc.abs() < 1e-9, "{s:?}");
        assert!((s.abs_pressure as f64 - pressure_hpa(488.0)).abs() < 1e-3);
        assert!((altitude_of_pressure(pressure_hpa(488.0)) - 488.0).abs() < 1e-6);
        // tilted +θ (nose down) while hovering: the thrust's specific force stays along body −z
        let th: f64 = 0.3;
        let f = 9.81 / th.cos();
        let acc = [f * th.sin(), f * th.cos() - 9.81];
        let (ax, az) = specific_force(th, acc, 9.81);
        assert!(ax.abs() < 1e-9 && (az + f).abs() < 1e-9, "{ax} {az}");
        // the pitch rate: θ̇ > 0 is nose down, FRD's pitch rate negative
        let s = hil_sensor(&State::new(0.0, 1.0, 0.0, 0.0, 0.0, 0.5), [0.0, 0.0], 9.81, &Origin::default(), 0);
        assert_eq!(s.ygyro, -0.5);
    }

    #[test]
    fn the_ground_truth_round_trips_to_its_resolution() {
        let o = Origin::default();
        for x in [State::new(12.34, 5.678, 0.2, 3.21, -1.23, -0.7), State::new(-250.0, 40.0, -0.6, -9.99, 4.0, 2.0)] {
            let m = hil_state_quaternion(&x, [0.0, 0.0], 9.81, &o, 1);
            let back = from_hil_state_quaternion(&m, &o).unwrap();
            // degE7 is 1.1 cm of latitude; mm of altitude; cm/s of velocity
            assert!((back[0] - x[0]).abs() < 0.006, "{back:?} {x:?}");
            assert!((back[1] - x[1]).abs() < 0.0006);
            assert!((back[2] - x[2]).abs() < 1e-6 && (back[5] - x[5]).abs() < 1e-6);
            assert!((back[3] - x[3]).abs() <= 0.005 + 1e-9 && (back[4] - x[4]).abs() <= 0.005 + 1e-9);
        }
        // a plane at 90°: planar x is east
        let east = Origin { heading_deg: 90.0, ..o };
        let m = hil_state_quaternion(&State::new(10.0, 0.0, 0.0, 0.0, 0.0, 0.0), [0.0, 0.0], 9.81, &east, 1);
        assert_eq!(m.lat, (o.lat * 1e7).round() as i32);
        assert!((from_hil_state_quaternion(&m, &east).unwrap()[0] - 10.0).abs() < 0.01);
    }

    #[test]
    fn bad_ground_truth_is_refused() {
        let o = Origin::default();
        let mut m = hil_state_quaternion(&State::zeros(), [0.0, 0.0], 9.81, &o, 1);
        m.attitude_quaternion[0] = f32::NAN;
        assert_eq!(from_hil_state_quaternion(&m, &o), Err(Px4StateError::NonFinite));
        m.attitude_quaternion = [0.0; 4];
        assert!(matches!(from_hil_state_quaternion(&m, &o), Err(Px4StateError::NotUnit(_))));
        m.attitude_quaternion = [1.0, 0.0, 0.0, 0.0];
        m.lat = 0;
        assert!(matches!(from_hil_state_quaternion(&m, &o), Err(Px4StateError::Far(_))));
    }
}
