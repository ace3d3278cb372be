//! The physical limit of position estimation at hover: the steady-state
//! error of the optimal linear estimator with the given sensors (pure;
//! fixed-size matrices). docs/NAVIGATION.md has the derivation.
//!
//! Linearised at hover (θ = 0, F = m g) the navigation error splits into
//! two independent channels of four states each:
//!
//! - horizontal `[δx, δẋ, e, δb_q]` with `e = g δθ − δb_ax`, the only
//!   combination of tilt and accelerometer bias the position sees
//!   (separately they are unobservable at constant attitude):
//!   `δẍ = e + n_a`, `ė = −g δb_q − g n_g − w_ba`, `δḃ_q = w_bq`;
//!   GNSS x and ẋ measured;
//! - vertical `[δy, δẏ, δb_az, δb_baro]`: `δÿ = δb_az + n_a`, biases random
//!   walks; GNSS height and ẏ, and the baro `y + b_baro`, measured.
//!
//! Each is sampled at the IMU rate (Van Loan's exact discretisation) with
//! GNSS every `imu/gnss` steps and the baro every `imu/baro`: a periodic
//! Riccati equation, solved by iterating its period map to the fixed point.
//! [`hover_filter_rms`] runs the same recursion for a filter tuned to
//! other noises (its gains from its own covariance, the true error
//! covariance from them with the true noises): the price of a tuning.
//! The horizontal channel has one measurement rate, so it is also the DARE
//! of the system lifted to the GNSS period, which [`dare`] (a structured
//! doubling algorithm) solves: the two must agree, and do (tests).

use nalgebra::{SMatrix, SVector};

type M5 = SMatrix<f64, 5, 5>;
type M10 = SMatrix<f64, 10, 10>;
type V5 = SVector<f64, 5>;

/// Sensor noise of the plant (white noise densities per √Hz; per-sample σ
/// for GNSS and baro); `Default`: none (exact sensors).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorNoise {
    /// Accelerometer noise density (m/s²/√Hz).
    pub accel: f64,
    /// Gyro noise density (rad/s/√Hz).
    pub gyro: f64,
    /// Accelerometer and gyro bias random walks (m/s³/√Hz, rad/s²/√Hz).
    pub accel_bias: f64,
    pub gyro_bias: f64,
    /// GNSS position σ per fix, horizontal and vertical (m).
    pub gnss_pos_h: f64,
    pub gnss_pos_v: f64,
    /// GNSS velocity σ per fix (m/s).
    pub gnss_vel_h: f64,
    pub gnss_vel_v: f64,
    /// Baro σ per sample (m) and its drift's random walk (m/s/√Hz).
    pub baro: f64,
    pub baro_drift: f64,
    /// The GNSS position error's Gauss–Markov part (gazebo's GPS bias):
    /// stationary σ horizontal and vertical (m), correlation time (s);
    /// 0: none (the error is white, `gnss_pos_*` per fix).
    pub gnss_gm_h: f64,
    pub gnss_gm_v: f64,
    pub gnss_gm_tau: f64,
}

impl SensorNoise {
    /// PX4-SITL_gazebo-classic's default sensors (docs/NAVIGATION.md cites
    /// the plugins): the ADIS16448 IMU model, the GPS plugin's white noise,
    /// its bias (a Gauss–Markov process: the channels' fifth state) and
    /// velocity noise at the 4 ms world step, the barometer's 1 Pa.
    pub fn gazebo_classic() -> Self {
        let dt: f64 = 0.004;
        // gps_bias += rw √dt n dt − gps_bias / 60 per world step
        let gm = |rw: f64| (rw * rw * dt.powi(3) / (1.0 - (1.0 - 1.0 / 60.0f64).powi(2))).sqrt();
        // 1 Pa at the home altitude of 488 m (ISA density 1.169 kg/m³)
        let rho = 1.225 * (1.0 - 488.0 / 44_330.0f64).powf(4.256);
        Self {
            accel: 2.0 * 2.0e-3,
            gyro: 2.0 * 35.0 / 3600.0 / 180.0 * std::f64::consts::PI,
            accel_bias: 2.0 * 3.0e-3,
            gyro_bias: 2.0 * 4.0 / 3600.0 / 180.0 * std::f64::consts::PI,
            // the white part: 2e-4 and 4e-4 m/√Hz at the world step
            gnss_pos_h: 2.0e-4 * dt.sqrt(),
            gnss_pos_v: 4.0e-4 * dt.sqrt(),
            gnss_vel_h: 0.2 * dt.sqrt(),
            gnss_vel_v: 0.4 * dt.sqrt(),
            baro: 1.0 / (rho * 9.80665),
            baro_drift: 0.0,
            gnss_gm_h: gm(2.0),
            gnss_gm_v: gm(4.0),
            gnss_gm_tau: Self::gm_tau(dt, 60.0),
        }
    }
}

impl SensorNoise {
    /// The same sensors with the GNSS position error taken as white noise
    /// of its whole stationary σ per fix (the Gauss–Markov part folded in):
    /// what a filter that models it as white (EKF2, [`super::NavFilter`])
    /// is matched to, and the limit before session 12.
    pub fn white(self) -> Self {
        Self {
            gnss_pos_h: self.gnss_pos_h.hypot(self.gnss_gm_h),
            gnss_pos_v: self.gnss_pos_v.hypot(self.gnss_gm_v),
            gnss_gm_h: 0.0,
            gnss_gm_v: 0.0,
            gnss_gm_tau: 0.0,
            ..self
        }
    }

    /// The correlation time (s) of gazebo's GPS bias, `b ← b − b/n` each
    /// world step of `dt` (s): `φ = 1 − 1/n` per step, `τ = −dt / ln φ`
    /// (n = 60: 0.24 s at gazebo's 4 ms, 0.60 s at planar-sim's 10 ms).
    pub fn gm_tau(dt: f64, n: f64) -> f64 {
        -dt / (1.0 - 1.0 / n).ln()
    }
}

/// Sensor rates (Hz) and the GNSS delay (s) the output predictor covers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rates {
    pub imu: f64,
    pub gnss: f64,
    pub baro: f64,
    pub gnss_delay: f64,
}

impl Default for Rates {
    /// The issue's: IMU 250 Hz, GNSS 10 Hz delayed 110 ms, baro 50 Hz.
    fn default() -> Self {
        Self { imu: 250.0, gnss: 10.0, baro: 50.0, gnss_delay: 0.11 }
    }
}

/// Steady-state RMS estimation errors at hover (averaged over the IMU
/// steps of a GNSS period).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limit {
    /// At the fused-time horizon, after each step's updates (m, m/s).
    pub x_rms: f64,
    pub y_rms: f64,
    pub vx_rms: f64,
    pub vy_rms: f64,
    /// Predicted over the delay to now with the IMU alone: what a
    /// controller can have at best (m).
    pub x_rms_now: f64,
    pub y_rms_now: f64,
    /// Periods the periodic Riccati iteration took.
    pub iterations: usize,
}

/// `exp(A)` by scaling and squaring with a Taylor series (fixed size).
pub fn expm<const K: usize>(a: &SMatrix<f64, K, K>) -> SMatrix<f64, K, K> {
    let norm = a.abs().row_sum().max();
    let mut s = 0;
    let mut scale = 1.0;
    while norm * scale > 0.25 {
        scale *= 0.5;
        s += 1;
    }
    let x = a * scale;
    let mut term = SMatrix::<f64, K, K>::identity();
    let mut sum = term;
    for k in 1..=14 {
        term = term * x / k as f64;
        sum += term;
    }
    for _ in 0..s {
        sum = sum * sum;
    }
    sum
}

/// Van Loan: `Φ = e^{A h}` and `Q_d = ∫₀ʰ e^{A t} Q_c e^{Aᵀ t} dt`.
pub fn van_loan(a: &M5, qc: &M5, h: f64) -> (M5, M5) {
    let mut m = M10::zeros();
    m.fixed_view_mut::<5, 5>(0, 0).copy_from(&(-a * h));
    m.fixed_view_mut::<5, 5>(0, 5).copy_from(&(qc * h));
    m.fixed_view_mut::<5, 5>(5, 5).copy_from(&(a.transpose() * h));
    let e = expm(&m);
    let phi_t = e.fixed_view::<5, 5>(5, 5).into_owned();
    let phi = phi_t.transpose();
    let qd = phi * e.fixed_view::<5, 5>(0, 5).into_owned();
    (phi, 0.5 * (qd + qd.transpose()))
}

/// The stabilising solution (prior covariance) of the filtering DARE
/// `P = A P Aᵀ − A P Hᵀ (H P Hᵀ + R)⁻¹ H P Aᵀ + Q` by the structured
/// doubling algorithm (Chu, Fan, Lin 2005): with `G = Hᵀ R⁻¹ H`,
/// `A_{k+1} = A_k (I + G_k H_k)⁻¹ A_k`, `G_{k+1} = G_k + A_k (I + G_k H_k)⁻¹ G_k A_kᵀ`,
/// `H_{k+1} = H_k + A_kᵀ H_k (I + G_k H_k)⁻¹ A_k` from `(Aᵀ, G, Q)`;
/// `H_k → P` quadratically. None if it does not converge.
pub fn dare<const K: usize, const J: usize>(
    a: &SMatrix<f64, K, K>,
    q: &SMatrix<f64, K, K>,
    h: &SMatrix<f64, J, K>,
    r: &SMatrix<f64, J, J>,
) -> Option<SMatrix<f64, K, K>> {
    let ri = r.try_inverse()?;
    let mut ak = a.transpose();
    let mut gk = h.transpose() * ri * h;
    let mut hk = *q;
    let eye = SMatrix::<f64, K, K>::identity();
    for _ in 0..64 {
        let w = (eye + gk * hk).try_inverse()?;
        let a1 = ak * w * ak;
        let g1 = gk + ak * w * gk * ak.transpose();
        let h1 = hk + ak.transpose() * hk * w * ak;
        let change = (h1 - hk).norm() / h1.norm().max(f64::MIN_POSITIVE);
        ak = a1;
        gk = 0.5 * (g1 + g1.transpose());
        hk = 0.5 * (h1 + h1.transpose());
        if change < 1e-15 {
            return Some(hk);
        }
    }
    (hk.iter().all(|v| v.is_finite())).then_some(hk)
}

/// The periodic Riccati iteration's cap (periods).
pub const MAX_PERIODS: usize = 200_000;

/// One channel's linear model at the IMU rate and its measurements.
/// State 4 is the GNSS position error's Gauss–Markov part.
struct Channel {
    phi: M5,
    qd: M5,
    /// The prior to start the iteration from (the GM state at its
    /// stationary variance: zero when there is none).
    p0: M5,
    /// (row, σ², every how many IMU steps)
    meas: [(V5, f64, usize); 3],
    n_meas: usize,
}

impl Channel {
    fn update(p: &mut M5, h: &V5, r: f64) {
        let ph = *p * h;
        let s = h.dot(&ph) + r;
        let k = ph / s;
        let ikh = M5::identity() - k * h.transpose();
        *p = ikh * *p * ikh.transpose() + k * k.transpose() * r;
        *p = 0.5 * (*p + p.transpose());
    }

    /// One IMU step `k` (1-based in the period): predict, then the
    /// measurements due at it.
    fn step(&self, p: &M5, k: usize) -> M5 {
        let mut p = self.phi * p * self.phi.transpose() + self.qd;
        for (h, r, every) in &self.meas[..self.n_meas] {
            if k % every == 0 {
                Self::update(&mut p, h, *r);
            }
        }
        p
    }

    /// The covariance after a whole period of `n` steps.
    fn period(&self, p: &M5, n: usize) -> M5 {
        (1..=n).fold(*p, |p, k| self.step(&p, k))
    }

    /// The periodic steady state at the end of a period (after its
    /// updates), and the periods it took.
    fn solve(&self, n: usize) -> (M5, usize) {
        let mut p = self.p0;
        for it in 1..=MAX_PERIODS {
            let p1 = self.period(&p, n);
            let change = change(&p, &p1);
            p = p1;
            // rounding keeps the change near 1e-16 × the condition number
            if change < 1e-12 {
                return (p, it);
            }
        }
        (p, MAX_PERIODS)
    }

    /// Mean over the period's steps of the (p, v) variances, at the
    /// horizon and predicted `d` steps ahead without measurements.
    fn averages(&self, p_end: &M5, n: usize, d: usize) -> (f64, f64, f64) {
        let (mut pp, mut vv, mut now) = (0.0, 0.0, 0.0);
        let mut p = *p_end;
        for k in 1..=n {
            p = self.step(&p, k);
            pp += p[(0, 0)];
            vv += p[(1, 1)];
            let ahead = (0..d).fold(p, |q, _| self.phi * q * self.phi.transpose() + self.qd);
            now += ahead[(0, 0)];
        }
        (pp / n as f64, vv / n as f64, now / n as f64)
    }
}

/// The largest change of a covariance entry, each scaled by its own
/// standard deviations (`|ΔP_ij| / √(P_ii P_jj)`): a norm would be led by
/// the largest variance and miss a slow small one.
fn change(p: &M5, p1: &M5) -> f64 {
    let mut worst: f64 = 0.0;
    for i in 0..5 {
        for j in 0..5 {
            let scale = (p1[(i, i)] * p1[(j, j)]).sqrt();
            if scale > 0.0 {
                worst = worst.max((p1[(i, j)] - p[(i, j)]).abs() / scale);
            }
        }
    }
    worst
}

/// A filter designed for one channel's noise, run on another's: the
/// filter's own covariance (which makes its gains) and the true error
/// covariance that its gains give (Joseph form with the true noise).
struct Pair<'a> {
    filter: &'a Channel,
    truth: &'a Channel,
}

impl Pair<'_> {
    fn step(&self, (pf, pt): (M5, M5), k: usize) -> (M5, M5) {
        let (f, t) = (self.filter, self.truth);
        let mut pf = f.phi * pf * f.phi.transpose() + f.qd;
        let mut pt = t.phi * pt * t.phi.transpose() + t.qd;
        for j in 0..f.n_meas {
            let (h, rf, every) = f.meas[j];
            let (ht, rt, _) = t.meas[j];
            if k % every == 0 {
                let ph = pf * h;
                let gain = ph / (h.dot(&ph) + rf);
                Channel::update(&mut pf, &h, rf);
                let ikh = M5::identity() - gain * ht.transpose();
                pt = ikh * pt * ikh.transpose() + gain * gain.transpose() * rt;
                pt = 0.5 * (pt + pt.transpose());
            }
        }
        (pf, pt)
    }

    fn solve(&self, n: usize, pt0: M5) -> ((M5, M5), usize) {
        let mut p = (M5::identity() * 1e2, pt0);
        for it in 1..=MAX_PERIODS {
            let p1 = (1..=n).fold(p, |p, k| self.step(p, k));
            let change = change(&p.0, &p1.0).max(change(&p.1, &p1.1));
            p = p1;
            if change < 1e-12 {
                return (p, it);
            }
        }
        (p, MAX_PERIODS)
    }

    /// As [`Channel::averages`], of the true error.
    fn averages(&self, end: (M5, M5), n: usize, d: usize) -> (f64, f64, f64) {
        let t = self.truth;
        let (mut pp, mut vv, mut now) = (0.0, 0.0, 0.0);
        let mut p = end;
        for k in 1..=n {
            p = self.step(p, k);
            pp += p.1[(0, 0)];
            vv += p.1[(1, 1)];
            let ahead = (0..d).fold(p.1, |q, _| t.phi * q * t.phi.transpose() + t.qd);
            now += ahead[(0, 0)];
        }
        (pp / n as f64, vv / n as f64, now / n as f64)
    }
}

fn unit(i: usize, j: Option<usize>) -> V5 {
    let mut h = V5::zeros();
    h[i] = 1.0;
    if let Some(j) = j {
        h[j] = 1.0;
    }
    h
}

fn channels(n: &SensorNoise, r: &Rates, g: f64) -> (Channel, Channel, usize) {
    channels_with(n, r, g, n.baro_drift > 0.0)
}

/// The channels; `baro_offset`: the baro measures `y + b_baro` (else `y`).
fn channels_with(n: &SensorNoise, r: &Rates, g: f64, baro_offset: bool) -> (Channel, Channel, usize) {
    let dt = 1.0 / r.imu;
    let every_g = (r.imu / r.gnss).round().max(1.0) as usize;
    let every_b = (r.imu / r.baro).round().max(1.0) as usize;
    let period = lcm(every_g, every_b);
    let sq = |v: f64| v * v;
    // the GNSS error's Gauss–Markov state: ḃ = −b/τ + w, E[w²] = 2σ²/τ
    let gm = |a: &mut M5, sigma: f64| {
        if sigma > 0.0 && n.gnss_gm_tau > 0.0 {
            a[(4, 4)] = -1.0 / n.gnss_gm_tau;
            2.0 * sq(sigma) / n.gnss_gm_tau
        } else {
            0.0
        }
    };
    let p0 = |sigma: f64| {
        let mut p = M5::identity() * 1e2;
        p[(4, 4)] = if n.gnss_gm_tau > 0.0 { sq(sigma) } else { 0.0 };
        p
    };
    // horizontal [p, v, e, b_q, b_gnss]
    let mut a = M5::zeros();
    a[(0, 1)] = 1.0;
    a[(1, 2)] = 1.0;
    a[(2, 3)] = -g;
    let q_gm = gm(&mut a, n.gnss_gm_h);
    let qc = M5::from_diagonal(&V5::new(0.0, sq(n.accel), sq(g * n.gyro) + sq(n.accel_bias), sq(n.gyro_bias), q_gm));
    let (phi, qd) = van_loan(&a, &qc, dt);
    let hor = Channel {
        phi,
        qd,
        p0: p0(n.gnss_gm_h),
        meas: [
            (unit(0, Some(4)), sq(n.gnss_pos_h), every_g),
            (unit(1, None), sq(n.gnss_vel_h), every_g),
            (unit(0, None), 0.0, 1),
        ],
        n_meas: 2,
    };
    // vertical [p, v, b_az, b_baro, b_gnss]
    let mut a = M5::zeros();
    a[(0, 1)] = 1.0;
    a[(1, 2)] = 1.0;
    let q_gm = gm(&mut a, n.gnss_gm_v);
    let qc = M5::from_diagonal(&V5::new(0.0, sq(n.accel), sq(n.accel_bias), sq(n.baro_drift), q_gm));
    let (phi, qd) = van_loan(&a, &qc, dt);
    let ver = Channel {
        phi,
        qd,
        p0: p0(n.gnss_gm_v),
        meas: [
            (unit(0, Some(4)), sq(n.gnss_pos_v), every_g),
            (unit(1, None), sq(n.gnss_vel_v), every_g),
            // a baro offset without drift is, in the steady state, known
            // exactly (its variance decays as 1/t): the baro then measures y
            (unit(0, baro_offset.then_some(3)), sq(n.baro), every_b),
        ],
        n_meas: 3,
    };
    (hor, ver, period)
}

fn lcm(a: usize, b: usize) -> usize {
    let gcd = |mut a: usize, mut b: usize| {
        while b != 0 {
            (a, b) = (b, a % b);
        }
        a
    };
    a / gcd(a, b) * b
}

/// The steady-state RMS estimation error at hover with sensors `n` at
/// rates `r` (gravity `g`): the floor under any estimator of these
/// sensors, and so under the position RMS of any closed loop flying on them
/// (docs/NAVIGATION.md).
pub fn hover_position_limit(n: &SensorNoise, r: &Rates, g: f64) -> Limit {
    let (hor, ver, period) = channels(n, r, g);
    let d = (r.gnss_delay * r.imu).round() as usize;
    let (ph, ih) = hor.solve(period);
    let (pv, iv) = ver.solve(period);
    let (xx, vxx, xnow) = hor.averages(&ph, period, d);
    let (yy, vyy, ynow) = ver.averages(&pv, period, d);
    Limit {
        x_rms: xx.sqrt(),
        y_rms: yy.sqrt(),
        vx_rms: vxx.sqrt(),
        vy_rms: vyy.sqrt(),
        x_rms_now: xnow.sqrt(),
        y_rms_now: ynow.sqrt(),
        iterations: ih.max(iv),
    }
}

impl SensorNoise {
    /// The noise a [`NavFilter`](super::NavFilter) with `p` is designed
    /// for, when the receiver reports accuracies `eph`, `epv` (m) and
    /// `sacc` (m/s): its densities, and its GNSS and baro σ after the
    /// floors (docs/NAVIGATION.md).
    pub fn as_tuned(p: &super::NavParams, eph: f64, epv: f64, sacc: f64) -> Self {
        let v = |a: f64, floor: f64| if a.is_finite() && a > 0.0 { a.max(floor) } else { floor };
        let sv = v(sacc, p.gps_v_noise);
        // white GNSS (EKF2's) unless the filter models the correlated error
        let (gh, gv) = p.gnss_gm().unwrap_or((0.0, 0.0));
        Self {
            accel: p.acc_noise,
            gyro: p.gyr_noise,
            accel_bias: p.acc_b_noise,
            gyro_bias: p.gyr_b_noise,
            gnss_pos_h: super::NavParams::gnss_white(eph, gh, p.gps_p_noise),
            gnss_pos_v: super::NavParams::gnss_white(epv, gv, 1.5 * p.gps_p_noise),
            gnss_vel_h: sv,
            gnss_vel_v: 1.5 * sv,
            baro: p.baro_noise,
            baro_drift: p.baro_b_noise,
            gnss_gm_h: gh,
            gnss_gm_v: gv,
            gnss_gm_tau: if p.gnss_gm().is_some() { p.gps_gm_tau } else { 0.0 },
        }
    }
}

/// The steady-state RMS error at hover of the linear filter designed for
/// `tuned` (e.g. [`SensorNoise::as_tuned`]) flying on sensors `truth`: the
/// price of a tuning. With `tuned == truth` it is [`hover_position_limit`].
/// The true baro reads `y + b_baro`, its offset zero at the start.
pub fn hover_filter_rms(tuned: &SensorNoise, truth: &SensorNoise, r: &Rates, g: f64) -> Limit {
    let (fh, fv, period) = channels(tuned, r, g);
    let (th, tv, _) = channels_with(truth, r, g, true);
    let d = (r.gnss_delay * r.imu).round() as usize;
    let mut pt0 = M5::identity() * 1e2;
    // the offset is known to start at zero (a constant offset is the filter's to learn)
    pt0[(3, 3)] = 0.0;
    let hor = Pair { filter: &fh, truth: &th };
    let ver = Pair { filter: &fv, truth: &tv };
    let (ph, ih) = hor.solve(period, M5::identity() * 1e2);
    let (pv, iv) = ver.solve(period, pt0);
    let (xx, vxx, xnow) = hor.averages(ph, period, d);
    let (yy, vyy, ynow) = ver.averages(pv, period, d);
    Limit {
        x_rms: xx.sqrt(),
        y_rms: yy.sqrt(),
        vx_rms: vxx.sqrt(),
        vy_rms: vyy.sqrt(),
        x_rms_now: xnow.sqrt(),
        y_rms_now: ynow.sqrt(),
        iterations: ih.max(iv),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix1, Matrix2};

    fn residual<const K: usize, const J: usize>(
        p: &SMatrix<f64, K, K>,
        a: &SMatrix<f64, K, K>,
        q: &SMatrix<f64, K, K>,
        h: &SMatrix<f64, J, K>,
        r: &SMatrix<f64, J, J>,
    ) -> f64 {
        let s = h * p * h.transpose() + r;
        let rhs = a * p * a.transpose() - a * p * h.transpose() * s.try_inverse().unwrap() * h * p * a.transpose() + q;
        (rhs - p).norm() / p.norm()
    }

    /// A random walk measured each step: `P² − qP − qr = 0`.
    #[test]
    fn scalar_dare_matches_its_closed_form() {
        for (q, r) in [(1.0, 1.0), (1e-4, 2.0), (3.0, 1e-3)] {
            let p = dare(&Matrix1::new(1.0), &Matrix1::new(q), &Matrix1::new(1.0), &Matrix1::new(r)).unwrap()[(0, 0)];
            let exact = 0.5 * (q + (q * q + 4.0 * q * r).sqrt());
            assert!((p - exact).abs() <= 1e-12 * exact, "q {q} r {r}: {p} vs {exact}");
        }
        // and a stable scalar a: P = a²P r/(P + r) + q
        let (a, q, r) = (0.9f64, 0.5, 2.0);
        let p = dare(&Matrix1::new(a), &Matrix1::new(q), &Matrix1::new(1.0), &Matrix1::new(r)).unwrap()[(0, 0)];
        // P² + P(r − a² r − q) − q r = 0
        let b = r - a * a * r - q;
        let exact = 0.5 * (-b + (b * b + 4.0 * q * r).sqrt());
        assert!((p - exact).abs() <= 1e-12 * exact);
    }

    #[test]
    fn the_dare_solution_satisfies_the_dare() {
        let g = 9.81;
        let n = SensorNoise::gazebo_classic();
        let (hor, _, _) = channels(&n, &Rates::default(), g);
        // the horizontal channel lifted to the GNSS period
        let steps = 25;
        let (mut phi, mut q) = (M5::identity(), M5::zeros());
        for _ in 0..steps {
            phi = hor.phi * phi;
            q = hor.phi * q * hor.phi.transpose() + hor.qd;
        }
        let h = SMatrix::<f64, 2, 5>::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0);
        let r = Matrix2::new(n.gnss_pos_h.powi(2), 0.0, 0.0, n.gnss_vel_h.powi(2));
        let p = dare(&phi, &q, &h, &r).unwrap();
        assert!(residual(&p, &phi, &q, &h, &r) < 1e-9, "{}", residual(&p, &phi, &q, &h, &r));
        // the periodic iteration's fixed point is the same covariance: its
        // prior (one period after the update) is the DARE's
        let (post, _) = hor.solve(steps);
        let prior = (0..steps).fold(post, |p, _| hor.phi * p * hor.phi.transpose() + hor.qd);
        assert!((prior - p).norm() / p.norm() < 1e-8, "{prior} vs {p}");
    }

    #[test]
    fn the_periodic_fixed_point_is_one() {
        let n = SensorNoise::gazebo_classic();
        let (hor, ver, period) = channels(&n, &Rates::default(), 9.81);
        for c in [&hor, &ver] {
            let (p, _) = c.solve(period);
            let p1 = c.period(&p, period);
            assert!((p1 - p).norm() / p.norm() < 1e-9);
        }
    }

    #[test]
    fn expm_and_van_loan_of_a_double_integrator() {
        // A = [[0,1],[0,0]] embedded: e^{Ah} = I + A h; Q_d of white
        // acceleration q: [[q h³/3, q h²/2], [q h²/2, q h]]
        let mut a = M5::zeros();
        a[(0, 1)] = 1.0;
        let mut qc = M5::zeros();
        qc[(1, 1)] = 2.0;
        let h = 0.1;
        let (phi, qd) = van_loan(&a, &qc, h);
        assert!((phi[(0, 1)] - h).abs() < 1e-14 && (phi[(0, 0)] - 1.0).abs() < 1e-14);
        assert!((qd[(0, 0)] - 2.0 * h.powi(3) / 3.0).abs() < 1e-15);
        assert!((qd[(0, 1)] - 2.0 * h * h / 2.0).abs() < 1e-15);
        assert!((qd[(1, 1)] - 2.0 * h).abs() < 1e-14);
        let r = expm(&(Matrix2::new(0.0, -1.0, 1.0, 0.0) * 1.3));
        assert!((r[(0, 0)] - 1.3f64.cos()).abs() < 1e-13 && (r[(1, 0)] - 1.3f64.sin()).abs() < 1e-13);
    }

    /// The limit for PX4-SITL_gazebo-classic's sensors at the rates
    /// (the numbers docs/NAVIGATION.md gives), and how it moves.
    #[test]
    fn hover_limit_for_the_default_sensors() {
        let n = SensorNoise::gazebo_classic();
        let l = hover_position_limit(&n, &Rates::default(), 9.81);
        // below the GNSS error (filtered over fixes), above nothing
        let (sh, sv) = (n.gnss_pos_h.hypot(n.gnss_gm_h), n.gnss_pos_v.hypot(n.gnss_gm_v));
        assert!(l.x_rms < sh && l.x_rms > 0.2 * sh, "{l:?}");
        assert!(l.y_rms < sv && l.y_rms > 0.2 * sv, "{l:?}");
        assert!(l.x_rms_now >= l.x_rms && l.y_rms_now >= l.y_rms);
        assert!(l.iterations < MAX_PERIODS, "converged");
        // pinned (docs/NAVIGATION.md), to 1 %
        let pin = |v: f64, want: f64| assert!((v / want - 1.0).abs() < 0.01, "{v} vs {want}");
        pin(l.x_rms, X_RMS_PINNED);
        pin(l.y_rms, Y_RMS_PINNED);
        // the GNSS bias taken for white noise of its σ (the limit before
        // session 12): optimistic, since a correlated error averages out
        // more slowly over the fixes
        let w = hover_position_limit(&n.white(), &Rates::default(), 9.81);
        pin(w.x_rms, 1.6167e-3);
        pin(w.y_rms, 2.9020e-3);
        assert!(l.x_rms > 1.2 * w.x_rms && l.y_rms > 1.2 * w.y_rms, "{l:?} vs {w:?}");
        // worse sensors, larger limit; faster GNSS, smaller
        let worse = SensorNoise { gnss_gm_h: 2.0 * n.gnss_gm_h, ..n };
        assert!(hover_position_limit(&worse, &Rates::default(), 9.81).x_rms > l.x_rms);
        let fast = Rates { gnss: 50.0, ..Rates::default() };
        assert!(hover_position_limit(&n, &fast, 9.81).x_rms < l.x_rms);
    }

    /// A filter tuned to the sensors is the optimal one; PX4's tuning on
    /// gazebo's sensors costs (numbers in docs/NAVIGATION.md).
    #[test]
    fn a_tuning_costs_against_the_limit() {
        let n = SensorNoise::gazebo_classic();
        let r = Rates::default();
        let l = hover_position_limit(&n, &r, 9.81);
        let same = hover_filter_rms(&n, &n, &r, 9.81);
        for (a, b) in
            [(same.x_rms, l.x_rms), (same.y_rms, l.y_rms), (same.x_rms_now, l.x_rms_now), (same.vy_rms, l.vy_rms)]
        {
            assert!((a / b - 1.0).abs() < 1e-6, "{a} vs {b}");
        }
        // PX4's defaults, with gazebo's reported eph = epv = 1 m (the plugin's
        // fixed std_xy, std_z) and no speed accuracy
        let px4 = SensorNoise::as_tuned(&crate::control::nav::NavParams::default(), 1.0, 1.0, 0.0);
        let c = hover_filter_rms(&px4, &n, &r, 9.81);
        eprintln!("PX4 tuning on gazebo: {c:?}");
        assert!(c.x_rms > 1.5 * l.x_rms && c.y_rms > 1.5 * l.y_rms, "{c:?} vs {l:?}");
        assert!(c.iterations < MAX_PERIODS);
        // any other tuning is worse than the optimal one
        for k in [0.5, 2.0] {
            let off = SensorNoise { gnss_pos_h: k * n.gnss_pos_h, gnss_pos_v: k * n.gnss_pos_v, ..n };
            let o = hover_filter_rms(&off, &n, &r, 9.81);
            assert!(o.x_rms >= l.x_rms * (1.0 - 1e-9) && o.y_rms >= l.y_rms * (1.0 - 1e-9));
        }
    }

    /// 2.2477 mm and 4.2200 mm (at now: 2.631 mm, 4.782 mm).
    const X_RMS_PINNED: f64 = 2.2477e-3;
    const Y_RMS_PINNED: f64 = 4.2200e-3;
}
