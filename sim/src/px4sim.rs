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
//!
//! The decoders a navigation filter reads the sensors with are here too:
//! [`imu_of`] (HIL_SENSOR) and [`gnss_of`] (HIL_GPS), which refuse what no
//! sensor gives ([`SensorError`]). The sensor models themselves are
//! [`crate::sensors`].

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

    /// (north, east) of a point `along` the plane and `across` it (to the
    /// right of the plane's heading); [`Origin::ne_of`] when `across` is 0.
    fn ne_of_across(&self, along: f64, across: f64) -> (f64, f64) {
        if across == 0.0 {
            return self.ne_of(along);
        }
        let (s, c) = self.heading_deg.to_radians().sin_cos();
        (along * c - across * s, along * s + across * c)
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
/// The barometer's bits of `fields_updated`: abs_pressure, pressure_alt,
/// temperature (PX4's SensorSource::BARO).
pub const BARO_FIELDS: u32 = 0x1A00;
/// The magnetometer's bits.
pub const MAG_FIELDS: u32 = 0x1C0;
/// The accelerometer's and the gyro's bits.
pub const IMU_FIELDS: u32 = 0x3F;
/// pressure_alt's bit.
pub const PRESSURE_ALT_FIELD: u32 = 0x800;
/// abs_pressure's bit.
pub const ABS_PRESSURE_FIELD: u32 = 0x200;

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
    hil_gps_at([x[0], 0.0, x[1]], [x[3], 0.0, x[4]], origin, time_usec, 0.5, 0.8)
}

/// HIL_GPS of a 3D fix of ten satellites at `pos` (m along the plane,
/// across it to the right, up from the origin) moving at `vel` (the same
/// axes, m/s), claiming `eph`/`epv` (m; PX4 reads the fields as cm).
pub fn hil_gps_at(pos: [f64; 3], vel: [f64; 3], origin: &Origin, time_usec: u64, eph: f64, epv: f64) -> HIL_GPS_DATA {
    let (n, e) = origin.ne_of_across(pos[0], pos[1]);
    let (lat, lon) = origin.lat_lon(n, e);
    let (vn, ve) = origin.ne_of_across(vel[0], vel[1]);
    let cm = |v: f64| (v * 100.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
    let acc = |v: f64| (v * 100.0).round().clamp(0.0, u16::MAX as f64 - 1.0) as u16;
    let ground = (vn * vn + ve * ve).sqrt();
    let cog = if ground > 0.05 { (ve.atan2(vn).to_degrees().rem_euclid(360.0) * 100.0) as u16 } else { u16::MAX };
    HIL_GPS_DATA {
        time_usec,
        fix_type: 3,
        lat,
        lon,
        alt: ((origin.alt + pos[2]) * 1000.0).round() as i32,
        eph: acc(eph),
        epv: acc(epv),
        vel: (ground * 100.0).round().min(u16::MAX as f64 - 1.0) as u16,
        vn: cm(vn),
        ve: cm(ve),
        vd: cm(-vel[2]),
        cog,
        satellites_visible: 10,
        ..Default::default()
    }
}

/// HIL_GPS of a receiver that has lost its fix: fix_type 1 (no fix), no
/// satellites, position zero, accuracy, speed and course unknown.
pub fn hil_gps_no_fix(time_usec: u64) -> HIL_GPS_DATA {
    HIL_GPS_DATA {
        time_usec,
        fix_type: 1,
        eph: u16::MAX,
        epv: u16::MAX,
        vel: u16::MAX,
        cog: u16::MAX,
        satellites_visible: 0,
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

/// The most an accelerometer is taken to read: 16 g (m/s²), a common IMU's range.
pub const MAX_SPECIFIC_FORCE: f64 = 16.0 * G0;
/// The most a gyro is taken to read: 2000 °/s (34.9 rad/s), the
/// navigation filter's gyro range (a sample at it is clipping).
pub const MAX_RATE: f64 = 2000.0 * std::f64::consts::PI / 180.0;
/// The pressures a barometer is taken to read (hPa).
pub const PRESSURE_RANGE: (f64, f64) = (300.0, 1200.0);
/// Fixes further than this from the origin are another vehicle's world (m).
pub const MAX_RANGE: f64 = 100_000.0;
/// HIL_GPS eph/epv (cm) at or above which a fix is too poor to use: 9999
/// (99.99 m), the "unknown" of receivers that write 9999, and UINT16_MAX,
/// MAVLink's "unknown".
pub const EPH_TOO_POOR_CM: u16 = 9999;

/// Why a sensor message was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    #[error("HIL_SENSOR has no {0} (fields_updated {1:#x})")]
    Missing(&'static str, u32),
    #[error("specific force {0:.1} m/s² is over 16 g")]
    Accel(f64),
    #[error("rate {0:.1} rad/s is over 34.9 rad/s (2000 °/s)")]
    Gyro(f64),
    #[error("pressure {0} hPa is outside 300 to 1200 hPa")]
    Pressure(f64),
    #[error("pressure altitude {0} m is outside what 300 to 1200 hPa give")]
    PressureAlt(f64),
    #[error("HIL_GPS fix_type {0}: no fix")]
    NoFix(u8),
    #[error("HIL_GPS accuracy unknown (eph or epv UINT16_MAX)")]
    AccuracyUnknown,
    #[error("HIL_GPS accuracy {0:.2} m is too poor (99.99 m or worse)")]
    TooPoor(f64),
    #[error("HIL_GPS is {0:.0} m from the origin: not this vehicle's world")]
    Far(f64),
}

/// The planar part of a HIL_SENSOR.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    pub time_usec: u64,
    /// Specific force in the body's FRD (x forward, z down; m/s²): level at rest (0, −g).
    pub specific_force: [f64; 2],
    /// FRD pitch rate (rad/s; = −θ̇).
    pub pitch_rate: f64,
    /// Barometric altitude AMSL (m): pressure_alt when its bit is set, else
    /// from abs_pressure (ISA, [`altitude_of_pressure`]), else None.
    pub baro_alt: Option<f64>,
    /// HIL_SENSOR's `fields_updated` bits.
    pub fields_updated: u32,
}

/// The planar part of a HIL_GPS fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssFix {
    pub time_usec: u64,
    /// Along the plane from the origin (m).
    pub x: f64,
    /// Above the origin (m).
    pub altitude: f64,
    /// (along the plane, up) (m/s); None when the receiver says it does not
    /// know it (vel UINT16_MAX, or vn/ve/vd at an INT16 limit, which the
    /// message cannot tell from saturated).
    pub velocity: Option<[f64; 2]>,
    /// Claimed accuracy (m; PX4 reads eph/epv as cm).
    pub eph: f64,
    pub epv: f64,
    pub fix_type: u8,
    /// None: unknown (UINT8_MAX).
    pub satellites: Option<u8>,
}

/// The planar IMU sample (and baro altitude) of a HIL_SENSOR; refuses a
/// message without the accelerometer's x, z and the gyro's y, non-finite
/// values, and values past what a sensor reads (16 g, 2000 °/s, 300 to
/// 1200 hPa).
pub fn imu_of(m: &HIL_SENSOR_DATA) -> Result<ImuSample, SensorError> {
    let f = m.fields_updated.bits();
    let has = |bit: u32| f & bit != 0;
    // xacc 1, zacc 4, ygyro 16
    if !has(1) || !has(4) {
        return Err(SensorError::Missing("accelerometer x and z", f));
    }
    if !has(16) {
        return Err(SensorError::Missing("gyro y", f));
    }
    let acc = [(1, "xacc", m.xacc), (2, "yacc", m.yacc), (4, "zacc", m.zacc)];
    let gyro = [(8, "xgyro", m.xgyro), (16, "ygyro", m.ygyro), (32, "zgyro", m.zgyro)];
    let mut norm = [0.0f64; 2];
    for (k, set) in [acc, gyro].iter().enumerate() {
        for &(_, name, v) in set.iter().filter(|(bit, _, _)| has(*bit)) {
            if !v.is_finite() {
                return Err(SensorError::NonFinite(name));
            }
            norm[k] += (v as f64) * (v as f64);
        }
    }
    let (a, w) = (norm[0].sqrt(), norm[1].sqrt());
    if a > MAX_SPECIFIC_FORCE {
        return Err(SensorError::Accel(a));
    }
    if w > MAX_RATE {
        return Err(SensorError::Gyro(w));
    }
    let mut baro_alt = None;
    if has(ABS_PRESSURE_FIELD) {
        let p = m.abs_pressure as f64;
        if !p.is_finite() {
            return Err(SensorError::NonFinite("abs_pressure"));
        }
        if !(PRESSURE_RANGE.0..=PRESSURE_RANGE.1).contains(&p) {
            return Err(SensorError::Pressure(p));
        }
        baro_alt = Some(altitude_of_pressure(p));
    }
    if has(PRESSURE_ALT_FIELD) {
        let h = m.pressure_alt as f64;
        if !h.is_finite() {
            return Err(SensorError::NonFinite("pressure_alt"));
        }
        let (lo, hi) = (altitude_of_pressure(PRESSURE_RANGE.1), altitude_of_pressure(PRESSURE_RANGE.0));
        if !(lo..=hi).contains(&h) {
            return Err(SensorError::PressureAlt(h));
        }
        baro_alt = Some(h);
    }
    Ok(ImuSample {
        time_usec: m.time_usec,
        specific_force: [m.xacc as f64, m.zacc as f64],
        pitch_rate: m.ygyro as f64,
        baro_alt,
        fields_updated: f,
    })
}

/// The planar fix of a HIL_GPS relative to `origin`; refuses no fix
/// (fix_type 0 or 1), an unknown or too poor accuracy (eph or epv
/// UINT16_MAX, or 9999 cm = 99.99 m and worse) and a position more than
/// 100 km from the origin.
pub fn gnss_of(m: &HIL_GPS_DATA, origin: &Origin) -> Result<GnssFix, SensorError> {
    if m.fix_type < 2 {
        return Err(SensorError::NoFix(m.fix_type));
    }
    if m.eph == u16::MAX || m.epv == u16::MAX {
        return Err(SensorError::AccuracyUnknown);
    }
    let worst = m.eph.max(m.epv);
    if worst >= EPH_TOO_POOR_CM {
        return Err(SensorError::TooPoor(f64::from(worst) / 100.0));
    }
    let (n, e) = origin.north_east(m.lat, m.lon);
    let altitude = m.alt as f64 * 1e-3 - origin.alt;
    let far = (n * n + e * e + altitude * altitude).sqrt();
    if far > MAX_RANGE {
        return Err(SensorError::Far(far));
    }
    let limit = |v: i16| v == i16::MAX || v == i16::MIN;
    let velocity = if m.vel == u16::MAX || limit(m.vn) || limit(m.ve) || limit(m.vd) {
        None
    } else {
        Some([origin.x_of(m.vn as f64 * 0.01, m.ve as f64 * 0.01), -(m.vd as f64) * 0.01])
    };
    Ok(GnssFix {
        time_usec: m.time_usec,
        x: origin.x_of(n, e),
        altitude,
        velocity,
        eph: f64::from(m.eph) / 100.0,
        epv: f64::from(m.epv) / 100.0,
        fix_type: m.fix_type,
        satellites: (m.satellites_visible != u8::MAX).then_some(m.satellites_visible),
    })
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

    /// hil_gps as it was before issue 23 (hil_gps_at must give the same bits).
    fn hil_gps_before(x: &State, origin: &Origin, time_usec: u64) -> HIL_GPS_DATA {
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

    #[test]
    fn hil_gps_is_what_it_was() {
        for heading_deg in [0.0, 33.0, -120.0, 180.0] {
            let o = Origin { heading_deg, ..Default::default() };
            for x in [
                State::zeros(),
                State::new(12.34, 5.678, 0.2, 3.21, -1.23, -0.7),
                State::new(-0.0, 0.0, 0.0, -400.0, 0.0, 0.0),
            ] {
                assert_eq!(hil_gps(&x, &o, 7), hil_gps_before(&x, &o, 7), "{x:?} {heading_deg}");
            }
        }
    }

    #[test]
    fn the_imu_decodes_what_hil_sensor_encodes() {
        let o = Origin::default();
        let x = State::new(3.0, 12.0, 0.25, 1.0, -0.5, 0.7);
        let acc = [1.5, -0.8];
        let m = hil_sensor(&x, acc, 9.81, &o, 123_456);
        let s = imu_of(&m).unwrap();
        let (ax, az) = specific_force(x[2], acc, 9.81);
        assert_eq!(s.time_usec, 123_456);
        assert!((s.specific_force[0] - ax).abs() < 1e-5 && (s.specific_force[1] - az).abs() < 1e-5, "{s:?}");
        assert!((s.pitch_rate + 0.7).abs() < 1e-6, "FRD pitch rate = -θ̇");
        assert!((s.baro_alt.unwrap() - 500.0).abs() < 1e-3, "pressure_alt: 488 + 12 m");
        assert_eq!(s.fields_updated, SENSOR_FIELDS);
        // without pressure_alt, from abs_pressure; without either, none
        let mut m2 = m.clone();
        m2.fields_updated = HilSensorUpdatedFlags::from_bits_truncate(SENSOR_FIELDS & !PRESSURE_ALT_FIELD);
        m2.pressure_alt = f32::NAN;
        assert!((imu_of(&m2).unwrap().baro_alt.unwrap() - 500.0).abs() < 0.05);
        m2.fields_updated = HilSensorUpdatedFlags::from_bits_truncate(IMU_FIELDS);
        m2.abs_pressure = 0.0;
        assert_eq!(imu_of(&m2).unwrap().baro_alt, None);
    }

    #[test]
    fn bad_imu_messages_are_refused() {
        let good = hil_sensor(&State::zeros(), [0.0; 2], 9.81, &Origin::default(), 1);
        let with = |f: &dyn Fn(&mut HIL_SENSOR_DATA)| {
            let mut m = good.clone();
            f(&mut m);
            imu_of(&m)
        };
        assert_eq!(with(&|m| m.zacc = f32::NAN), Err(SensorError::NonFinite("zacc")));
        assert_eq!(with(&|m| m.xgyro = f32::INFINITY), Err(SensorError::NonFinite("xgyro")));
        assert!(matches!(with(&|m| m.xacc = 160.0), Err(SensorError::Accel(_))));
        assert!(with(&|m| m.xacc = 150.0).is_ok(), "15.8 g is a reading");
        assert!(matches!(with(&|m| m.ygyro = -35.5), Err(SensorError::Gyro(_))));
        assert!(with(&|m| m.ygyro = -34.0).is_ok());
        assert_eq!(with(&|m| m.abs_pressure = 250.0), Err(SensorError::Pressure(250.0)));
        assert_eq!(with(&|m| m.abs_pressure = 1300.0), Err(SensorError::Pressure(1300.0)));
        assert_eq!(with(&|m| m.abs_pressure = f32::NAN), Err(SensorError::NonFinite("abs_pressure")));
        assert!(matches!(with(&|m| m.pressure_alt = 20_000.0), Err(SensorError::PressureAlt(_))));
        assert_eq!(with(&|m| m.pressure_alt = f32::NAN), Err(SensorError::NonFinite("pressure_alt")));
        let only = |bits: u32| {
            move |m: &mut HIL_SENSOR_DATA| m.fields_updated = HilSensorUpdatedFlags::from_bits_truncate(bits)
        };
        assert!(matches!(with(&only(BARO_FIELDS)), Err(SensorError::Missing("accelerometer x and z", _))));
        assert!(matches!(with(&only(0x7)), Err(SensorError::Missing("gyro y", _))));
        // fields not flagged are not read
        assert!(with(&|m| {
            m.abs_pressure = f32::NAN;
            m.fields_updated = HilSensorUpdatedFlags::from_bits_truncate(IMU_FIELDS)
        })
        .is_ok());
    }

    #[test]
    fn the_fix_decodes_what_hil_gps_encodes() {
        for heading_deg in [0.0, 40.0] {
            let o = Origin { heading_deg, ..Default::default() };
            let x = State::new(-123.45, 67.8, 0.0, 4.56, -1.23, 0.0);
            let f = gnss_of(&hil_gps(&x, &o, 99), &o).unwrap();
            assert!((f.x - x[0]).abs() < 0.006 && (f.altitude - x[1]).abs() < 0.0006, "{f:?}");
            let v = f.velocity.unwrap();
            assert!((v[0] - x[3]).abs() < 0.006 && (v[1] - x[4]).abs() <= 0.005 + 1e-9, "{v:?}");
            assert_eq!((f.eph, f.epv, f.fix_type, f.satellites, f.time_usec), (0.5, 0.8, 3, Some(10), 99));
        }
        let o = Origin::default();
        // off the plane: across it is not along it
        let m = hil_gps_at([10.0, 5.0, 2.0], [1.0, 3.0, 0.5], &o, 1, 1.0, 1.5);
        let f = gnss_of(&m, &o).unwrap();
        assert!((f.x - 10.0).abs() < 0.01 && (f.velocity.unwrap()[0] - 1.0).abs() < 0.006, "{f:?}");
        assert_eq!((f.eph, f.epv), (1.0, 1.5));
        // velocity unknown
        for unknown in [
            HIL_GPS_DATA { vel: u16::MAX, ..m.clone() },
            HIL_GPS_DATA { vn: i16::MAX, ..m.clone() },
            HIL_GPS_DATA { vd: i16::MIN, ..m.clone() },
        ] {
            assert_eq!(gnss_of(&unknown, &o).unwrap().velocity, None);
        }
        assert_eq!(gnss_of(&HIL_GPS_DATA { satellites_visible: u8::MAX, ..m.clone() }, &o).unwrap().satellites, None);
    }

    #[test]
    fn bad_fixes_are_refused() {
        let o = Origin::default();
        let m = hil_gps(&State::zeros(), &o, 1);
        assert_eq!(gnss_of(&HIL_GPS_DATA { fix_type: 0, ..m.clone() }, &o), Err(SensorError::NoFix(0)));
        assert_eq!(gnss_of(&HIL_GPS_DATA { fix_type: 1, ..m.clone() }, &o), Err(SensorError::NoFix(1)));
        assert!(gnss_of(&HIL_GPS_DATA { fix_type: 2, ..m.clone() }, &o).is_ok(), "2D fix");
        assert_eq!(gnss_of(&hil_gps_no_fix(5), &o), Err(SensorError::NoFix(1)));
        assert_eq!(gnss_of(&HIL_GPS_DATA { eph: u16::MAX, ..m.clone() }, &o), Err(SensorError::AccuracyUnknown));
        assert_eq!(gnss_of(&HIL_GPS_DATA { epv: u16::MAX, ..m.clone() }, &o), Err(SensorError::AccuracyUnknown));
        assert_eq!(gnss_of(&HIL_GPS_DATA { eph: 9999, ..m.clone() }, &o), Err(SensorError::TooPoor(99.99)));
        assert!(gnss_of(&HIL_GPS_DATA { eph: 9998, ..m.clone() }, &o).is_ok());
        assert!(matches!(gnss_of(&HIL_GPS_DATA { lat: 0, ..m.clone() }, &o), Err(SensorError::Far(_))));
        assert!(matches!(gnss_of(&HIL_GPS_DATA { alt: 200_000_000, ..m.clone() }, &o), Err(SensorError::Far(_))));
    }

    #[test]
    fn what_the_decoders_accept_is_always_in_range() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
        let o = Origin::default();
        let good_s = hil_sensor(&State::new(0.0, 3.0, 0.1, 0.0, 0.0, 0.2), [0.0; 2], 9.81, &o, 1);
        let good_g = hil_gps(&State::new(5.0, 3.0, 0.0, 1.0, 0.5, 0.0), &o, 1);
        let f = |rng: &mut rand_chacha::ChaCha8Rng, v: f32| -> f32 {
            match rng.gen_range(0..4) {
                0 => f32::from_bits(rng.gen()),
                1 => v * rng.gen_range(-100.0..100.0f32),
                _ => v,
            }
        };
        let (mut ok_s, mut ok_g) = (0, 0);
        for _ in 0..20_000 {
            let mut m = good_s.clone();
            m.fields_updated =
                HilSensorUpdatedFlags::from_bits_truncate(rng.gen::<u32>() | (IMU_FIELDS * rng.gen_range(0..2)));
            for x in [
                &mut m.xacc,
                &mut m.yacc,
                &mut m.zacc,
                &mut m.xgyro,
                &mut m.ygyro,
                &mut m.zgyro,
                &mut m.abs_pressure,
                &mut m.pressure_alt,
            ] {
                *x = f(&mut rng, *x);
            }
            if let Ok(s) = imu_of(&m) {
                ok_s += 1;
                assert!(s.specific_force.iter().all(|v| v.is_finite() && v.abs() <= MAX_SPECIFIC_FORCE), "{m:?}");
                assert!(s.pitch_rate.is_finite() && s.pitch_rate.abs() <= MAX_RATE, "{m:?}");
                assert!(s.baro_alt.is_none_or(|h| h.is_finite() && (-2000.0..10_000.0).contains(&h)), "{m:?}");
            }
            let mut g = good_g.clone();
            g.fix_type = rng.gen_range(0..8);
            g.eph = if rng.gen() { rng.gen() } else { g.eph };
            g.epv = if rng.gen() { rng.gen() } else { g.epv };
            g.lat = if rng.gen_range(0..4) == 0 { rng.gen() } else { g.lat + rng.gen_range(-20_000_000..20_000_000) };
            g.lon = if rng.gen_range(0..4) == 0 { rng.gen() } else { g.lon };
            g.alt = if rng.gen_range(0..4) == 0 { rng.gen() } else { g.alt };
            g.vn = if rng.gen() { rng.gen() } else { g.vn };
            if let Ok(x) = gnss_of(&g, &o) {
                ok_g += 1;
                assert!(x.fix_type >= 2 && x.eph < 99.99 && x.epv < 99.99, "{g:?}");
                assert!(x.x.abs() <= MAX_RANGE && x.altitude.abs() <= MAX_RANGE, "{g:?}");
                assert!(x.velocity.is_none_or(|v| v.iter().all(|c| c.is_finite() && c.abs() < 330.0)));
            }
        }
        assert!(ok_s > 500 && ok_g > 500, "both accept a fair share: {ok_s} {ok_g}");
    }
}
