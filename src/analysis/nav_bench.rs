//! What flying from sensors is measured against (issue 23,
//! docs/NAVIGATION.md): planar-sim's sensors as the limit's noise model
//! ([`planar_sim_noise`], [`planar_sim_limit`]), EKF2 tuned to them
//! ([`tuned`]), and a plant state measured by those sensors and estimated
//! by the navigation filter for in-process closed loops without a vehicle
//! ([`SensedNav`], the Monte Carlo's). The vehicle's own flights from
//! sensors are `crate::flights`'s.

use crate::config::NavSettings;
use crate::control::nav::{hover_position_limit, Limit, Rates, SensorNoise};

/// The filter's parameters for the sensors planar-sim flies at 100 Hz:
/// EKF2's noises set to the sensors' (the densities as EKF2's per-10-ms
/// values: × 10), the GNSS position's Gauss–Markov error modelled as it is
/// (`gps_gm_*`; the fixes' white noise is below EKF2_GPS_P_NOISE's 1 cm
/// floor), and the GNSS velocity floor [`GNSS_VEL_FACTOR`] times the
/// sensor's.
pub fn tuned(n: &SensorNoise) -> NavSettings {
    NavSettings {
        acc_noise: n.accel * 10.0,
        gyr_noise: n.gyro * 10.0,
        gps_p_noise: n.gnss_pos_h.max(0.01),
        gps_v_noise: (n.gnss_vel_h * GNSS_VEL_FACTOR).max(0.01),
        baro_noise: n.baro.max(0.01),
        gps_delay: 110.0,
        gps_gm_h: n.gnss_gm_h,
        gps_gm_v: n.gnss_gm_v,
        gps_gm_tau: n.gnss_gm_tau,
        // the baro does not drift in planar-sim, and the fixes are good:
        // the predictor may follow the filter faster than EKF2's 0.25 s, at
        // EKF2_TAU_POS's minimum, and the velocity without smoothing
        // (EKF2_TAU_VEL has no minimum): its error is what the position
        // loop answers most (docs/NAVIGATION.md)
        baro_b_noise: 0.001,
        tau_pos: 0.1,
        tau_vel: 0.0,
        ..Default::default()
    }
}

/// EKF2 fuses the vertical GNSS velocity with 1.5 times the horizontal's
/// σ; gazebo's (and planar-sim's) vertical velocity noise is twice the
/// horizontal. Between trusting the horizontal as it is (the vertical
/// then over-trusted) and the vertical as it is (the horizontal
/// under-trusted) the hover's steady-state error
/// ([`crate::control::nav::hover_filter_rms`]) is least with the floor at
/// 1.3 times the horizontal σ (`the_velocity_floor_is_the_best_compromise`:
/// 1.027× the limit, against 1.050× at 1.0 and 1.033× at 1.5).
pub const GNSS_VEL_FACTOR: f64 = 1.3;

/// planar-sim's GNSS rate (Hz): its gazebo GPS model's.
pub const GNSS_HZ: f64 = 5.0;

/// The sensors planar-sim flies (`planar_sim::sensors` defaults at its
/// 100 Hz step): IMU densities; GNSS 5 Hz, 0.11 s late, its white noise,
/// its Gauss–Markov bias (`b ← (1 − 1/60) b + w` each 10 ms step: about
/// 11 mm / 22 mm, correlated over 0.6 s) and white velocity 0.2 / 0.4
/// (m/s)/√Hz × √dt; the baro's 1 Pa at 100 Hz steps, published every
/// third (33.3 Hz).
pub fn planar_sim_noise() -> SensorNoise {
    let rho = 1.225 * (1.0 - 488.0 / 44_330.0f64).powf(4.256);
    let g = planar_sim::sensors::GpsModel::default();
    let i = planar_sim::sensors::ImuModel::default();
    let dt: f64 = 0.01;
    let phi = 1.0 - 1.0 / g.correlation_time;
    let gm = |rw: f64| (rw * rw * dt.powi(3) / (1.0 - phi * phi)).sqrt();
    SensorNoise {
        accel: i.accel_noise_density,
        gyro: i.gyro_noise_density,
        accel_bias: i.accel_random_walk,
        gyro_bias: i.gyro_random_walk,
        gnss_pos_h: g.xy_noise_density * dt.sqrt(),
        gnss_pos_v: g.z_noise_density * dt.sqrt(),
        gnss_vel_h: g.vxy_noise_density * dt.sqrt(),
        gnss_vel_v: g.vz_noise_density * dt.sqrt(),
        baro: 1.0 / (rho * 9.80665),
        baro_drift: 0.0,
        gnss_gm_h: gm(g.xy_random_walk),
        gnss_gm_v: gm(g.z_random_walk),
        gnss_gm_tau: SensorNoise::gm_tau(dt, g.correlation_time),
    }
}

/// The limit for [`planar_sim_noise`] at planar-sim's rates (IMU 100 Hz,
/// GNSS 5 Hz 0.11 s late, baro 33.3 Hz).
pub fn planar_sim_limit() -> Limit {
    let rates = Rates { imu: 100.0, gnss: GNSS_HZ, baro: 100.0 / 3.0, gnss_delay: 0.11 };
    hover_position_limit(&planar_sim_noise(), &rates, 9.81)
}

/// A plant state measured by the sensors of PX4's simulators and
/// estimated by the navigation filter, for in-process closed loops
/// without a vehicle ([`super::montecarlo`] with sensors): planar-sim's
/// sensor models (`planar_sim::sensors`) make HIL_SENSOR and HIL_GPS of
/// the true state, decoded as the vehicle decodes them
/// (`planar_sim::px4sim::{imu_of, gnss_of}`) and fused by a
/// [`crate::control::nav::NavFilter`].
pub struct SensedNav {
    sensors: planar_sim::sensors::Sensors,
    nav: crate::control::nav::NavFilter,
    origin: planar_sim::px4sim::Origin,
    gravity: f64,
    last_v: Option<[f64; 2]>,
    dt: f64,
}

impl SensedNav {
    /// Sensors `cfg` at step `dt` (s) seeded `seed`, the filter with
    /// `params`, started at `x0` (a vehicle whose filter had converged
    /// before it was thrown into `x0`: position, velocity and pitch known,
    /// the sensors' biases still to learn).
    pub fn new(
        cfg: planar_sim::sensors::SensorConfig,
        params: crate::control::nav::NavParams,
        x0: &planar_sim::State,
        dt: f64,
        seed: u64,
    ) -> Self {
        let mut nav = crate::control::nav::NavFilter::new(params);
        nav.reset(crate::control::nav::NavInit {
            x: x0[0],
            y: x0[1],
            theta: x0[2],
            vx: x0[3],
            vy: x0[4],
            ..Default::default()
        });
        Self {
            sensors: planar_sim::sensors::Sensors::new(cfg, dt, seed),
            nav,
            origin: Default::default(),
            gravity: params.gravity,
            last_v: None,
            dt,
        }
    }

    /// The sensors at plant time `t_usec` of true state `x` (its
    /// acceleration over the last step from the velocity's change), with
    /// the thrust and torque applied over it; the estimate flown (`None`
    /// until the filter has one).
    pub fn measure(&mut self, x: &planar_sim::State, t_usec: u64, applied: (f64, f64)) -> Option<planar_sim::State> {
        let v = [x[3], x[4]];
        let acc = self.last_v.map_or([0.0, 0.0], |p| [(v[0] - p[0]) / self.dt, (v[1] - p[1]) / self.dt]);
        self.last_v = Some(v);
        let m = self.sensors.hil_sensor(x, acc, self.gravity, &self.origin, t_usec);
        if let Ok(imu) = planar_sim::px4sim::imu_of(&m) {
            let sample = crate::control::nav::ImuSample {
                t_usec: imu.time_usec,
                fx: imu.specific_force[0],
                fz: imu.specific_force[1],
                q: imu.pitch_rate,
            };
            if self.nav.imu(&sample, Some(applied)).is_ok() {
                if let (Some(alt), true) = (imu.baro_alt, imu.fields_updated & planar_sim::px4sim::BARO_FIELDS != 0) {
                    let _ = self.nav.baro(imu.time_usec, alt - self.origin.alt);
                }
            }
        }
        if let Some(g) = self.sensors.hil_gps(x, &self.origin, t_usec) {
            let fix = planar_sim::px4sim::gnss_of(&g, &self.origin).ok();
            if let Some(f) = fix.and_then(|f| crate::control::nav::GnssFix::of_hil(&f, t_usec.max(f.time_usec))) {
                let _ = self.nav.gnss(&f);
            }
        }
        while self.nav.take_event().is_some() {}
        self.nav.estimate().map(|e| e.state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::nav::{hover_filter_rms, NavParams};

    /// The hover's steady-state error (|p| now, m) of the filter tuned with
    /// the velocity floor `k` times the sensor's, on planar-sim's sensors
    /// (its fixes claim 1 cm and 2 cm: their whole error, in cm).
    fn cost(k: f64) -> f64 {
        let n = planar_sim_noise();
        let nav = NavSettings { gps_v_noise: n.gnss_vel_h * k, ..tuned(&n) };
        let p = NavParams::for_config(&crate::config::Config::default().model, &nav);
        let rates = Rates { imu: 100.0, gnss: GNSS_HZ, baro: 100.0 / 3.0, gnss_delay: 0.11 };
        let r = hover_filter_rms(&SensorNoise::as_tuned(&p, 0.01, 0.02, 0.0), &n, &rates, 9.81);
        r.x_rms_now.hypot(r.y_rms_now)
    }

    #[test]
    fn the_velocity_floor_is_the_best_compromise() {
        let best = cost(GNSS_VEL_FACTOR);
        for k in [1.2, 1.4] {
            assert!(best <= cost(k), "factor {k}: {:.4e} against {best:.4e} at {GNSS_VEL_FACTOR}", cost(k));
        }
        // and the tuning is within 4 % of the limit (the price of EKF2's
        // vertical ratio and its 1 cm floor on the fixes' white noise)
        let lim = planar_sim_limit();
        let ratio = best / lim.x_rms_now.hypot(lim.y_rms_now);
        assert!((1.0..1.04).contains(&ratio), "tuned at {ratio:.4}× the limit");
    }
}
