//! Steady-state Kalman gains of the estimator (pure, allocation-free).
//!
//! The estimator ([`super::estimator`]) predicts with the full nonlinear
//! model and corrects with a constant gain. The gain is the steady-state
//! Kalman gain of the model linearised per channel, where the channels are
//! exactly decoupled once the input is known:
//!
//! - each translational axis (x and y alike): state `[p, v, b]`, with `b`
//!   the disturbance acceleration (the disturbance force over the mass, a
//!   random walk), `ṗ = v`, `v̇ = a_u + b + w_a`, `ḃ = w_b`; position and
//!   velocity measured;
//! - pitch: state `[θ, ω]`, `θ̇ = ω`, `ω̇ = α_u + w_α`; angle and rate
//!   measured.
//!
//! `w_a`, `w_b`, `w_α` are white with the densities [`Noise`] gives; the
//! measurements carry white noise of the given standard deviation per
//! sample. The gain solves the discrete algebraic Riccati equation of the
//! sampled system (Van Loan's exact discretisation of the process noise),
//! by the doubling algorithm, once per configuration and step length.
//!
//! Unlike a per-component gain, the Kalman gain corrects the velocity from
//! the position innovation too: with σ_p = 1 cm and σ_v = 5 cm/s at 100 Hz
//! the positions say more about the velocity than the velocity
//! measurements do, and a filter that ignores that must trade noise for lag.

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Matrix3x2, SMatrix};

/// What the gains are designed for: measurement noise (standard deviation
/// per sample) and process noise (white-noise densities).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// σ of the measured x, y (m).
    pub position: f64,
    /// σ of the measured θ (rad).
    pub angle: f64,
    /// σ of the measured ẋ, ẏ (m/s).
    pub velocity: f64,
    /// σ of the measured θ̇ (rad/s).
    pub rate: f64,
    /// Density of the unmodelled acceleration (m/s²/√Hz).
    pub accel: f64,
    /// Density of the unmodelled angular acceleration (rad/s²/√Hz).
    pub angular_accel: f64,
    /// Density of the disturbance acceleration's random walk (m/s³/√Hz);
    /// 0: no disturbance state (its gain row is zero).
    pub disturbance: f64,
}

/// The steady-state gains: `x̂ = x⁻ + K (y − x⁻)` per channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// `[p, v, b]` from the `[p, v]` innovation (the same for x and y).
    pub translation: Matrix3x2<f64>,
    /// `[θ, ω]` from the `[θ, ω]` innovation.
    pub pitch: Matrix2<f64>,
}

impl Noise {
    /// What the estimator's settings ask the gains to be designed for, with
    /// the model's mass (the disturbance is set as a force).
    pub fn of(cfg: &crate::config::FilterConfig, mass: f64) -> Self {
        Self {
            position: cfg.position_noise,
            angle: cfg.angle_noise,
            velocity: cfg.velocity_noise,
            rate: cfg.rate_noise,
            accel: cfg.accel_noise,
            angular_accel: cfg.angular_accel_noise,
            disturbance: cfg.disturbance_noise / mass,
        }
    }
}

impl Gains {
    /// The gains for step `dt` (s, > 0). Measurement σ of zero are taken
    /// as a millionth of a unit (the gain is then a pass-through).
    pub fn design(n: &Noise, dt: f64) -> Self {
        let tiny = |s: f64| if s.is_finite() && s > 1e-6 { s } else { 1e-6 };
        let dens = |q: f64| if q.is_finite() && q > 0.0 { q * q } else { 0.0 };
        let (h, h2, h3) = (dt, dt * dt, dt * dt * dt);
        // translation
        let f = Matrix3::new(1.0, h, 0.5 * h2, 0.0, 1.0, h, 0.0, 0.0, 1.0);
        let (qa, qb) = (dens(n.accel), dens(n.disturbance));
        let (h4, h5) = (h2 * h2, h2 * h3);
        let q = Matrix3::new(
            qa * h3 / 3.0 + qb * h5 / 20.0,
            qa * h2 / 2.0 + qb * h4 / 8.0,
            qb * h3 / 6.0,
            qa * h2 / 2.0 + qb * h4 / 8.0,
            qa * h + qb * h3 / 3.0,
            qb * h2 / 2.0,
            qb * h3 / 6.0,
            qb * h2 / 2.0,
            qb * h,
        );
        let hm = Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        let r = Matrix2::new(tiny(n.position).powi(2), 0.0, 0.0, tiny(n.velocity).powi(2));
        let mut translation = steady_gain(&f, &q, &hm, &r);
        if qb == 0.0 {
            // no disturbance state: b stays at what the caller holds
            translation.row_mut(2).fill(0.0);
        }
        // pitch
        let f = Matrix2::new(1.0, h, 0.0, 1.0);
        let qw = dens(n.angular_accel);
        let q = Matrix2::new(qw * h3 / 3.0, qw * h2 / 2.0, qw * h2 / 2.0, qw * h);
        let r = Matrix2::new(tiny(n.angle).powi(2), 0.0, 0.0, tiny(n.rate).powi(2));
        let pitch = steady_gain(&f, &q, &Matrix2::identity(), &r);
        Self { translation, pitch }
    }
}

/// The steady-state (filtered-form) Kalman gain of `x' = F x + w`,
/// `y = H x + v`, `w ~ (0, Q)`, `v ~ (0, R)`: `K = P Hᵀ (H P Hᵀ + R)⁻¹`
/// with `P` the prior covariance solving the DARE. Structured doubling
/// algorithm (quadratic convergence; a few dozen iterations at most).
fn steady_gain<const N: usize>(
    f: &SMatrix<f64, N, N>,
    q: &SMatrix<f64, N, N>,
    h: &SMatrix<f64, 2, N>,
    r: &SMatrix<f64, 2, 2>,
) -> SMatrix<f64, N, 2> {
    let ident = SMatrix::<f64, N, N>::identity();
    let r_inv = r.try_inverse().unwrap_or_else(SMatrix::<f64, 2, 2>::identity);
    // SDA on the dual (filtering) DARE: A = Fᵀ, G = Hᵀ R⁻¹ H, Hq = Q.
    let mut a = f.transpose();
    let mut g = h.transpose() * r_inv * h;
    let mut p = *q;
    for _ in 0..64 {
        let w = match (ident + g * p).try_inverse() {
            Some(w) => w,
            None => break,
        };
        let a_next = a * w * a;
        let g_next = g + a * w * g * a.transpose();
        let p_next = p + a.transpose() * p * w * a;
        let done = (p_next - p).norm() <= 1e-15 * p_next.norm().max(1e-300);
        a = a_next;
        g = g_next;
        p = p_next;
        if done {
            break;
        }
    }
    // p is the prior covariance P⁻ of the steady state.
    let s = h * p * h.transpose() + r;
    let s_inv = s.try_inverse().unwrap_or_else(SMatrix::<f64, 2, 2>::zeros);
    p * h.transpose() * s_inv
}

#[cfg(test)]
mod tests {
    use super::*;

    const REF: Noise = Noise {
        position: 0.01,
        angle: 0.01,
        velocity: 0.05,
        rate: 0.05,
        accel: 0.002,
        angular_accel: 0.01,
        disturbance: 0.002,
    };

    /// The doubling result is the fixed point of the plain Riccati recursion.
    #[test]
    fn the_gain_is_the_riccati_fixed_point() {
        let dt = 0.01;
        let k = Gains::design(&REF, dt);
        // iterate the covariance recursion of the pitch channel to steady state
        let f = Matrix2::new(1.0, dt, 0.0, 1.0);
        let qw = REF.angular_accel * REF.angular_accel;
        let q = Matrix2::new(qw * dt.powi(3) / 3.0, qw * dt * dt / 2.0, qw * dt * dt / 2.0, qw * dt);
        let r = Matrix2::new(1e-4, 0.0, 0.0, 25e-4);
        let mut p = Matrix2::identity();
        let mut gain = Matrix2::zeros();
        for _ in 0..200_000 {
            let prior = f * p * f.transpose() + q;
            gain = prior * (prior + r).try_inverse().unwrap();
            p = (Matrix2::identity() - gain) * prior;
        }
        assert!((gain - k.pitch).norm() < 1e-9, "{gain} vs {}", k.pitch);
    }

    /// The filter it makes is stable (the closed error map's spectral
    /// radius is below one) and cuts the noise of every measured channel.
    #[test]
    fn the_error_map_is_stable_and_the_noise_falls() {
        let dt = 0.01;
        let k = Gains::design(&REF, dt);
        let f = Matrix3::new(1.0, dt, 0.5 * dt * dt, 0.0, 1.0, dt, 0.0, 0.0, 1.0);
        let hm = Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        let e = (Matrix3::identity() - k.translation * hm) * f;
        let rho = e.complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max);
        assert!(rho < 1.0, "spectral radius {rho}");
        assert!(k.translation[(0, 0)] < 0.5 && k.translation[(1, 1)] < 0.5, "{}", k.translation);
        // the velocity is corrected from the position innovation
        assert!(k.translation[(1, 0)] > 0.0, "{}", k.translation);
        // the disturbance is learned from both
        assert!(k.translation[(2, 0)] > 0.0 && k.translation[(2, 1)] > 0.0, "{}", k.translation);
        let no_dist = Gains::design(&Noise { disturbance: 0.0, ..REF }, dt);
        assert_eq!(no_dist.translation.row(2).norm(), 0.0);
    }

    /// Measurements with (almost) no noise are taken nearly as they are.
    #[test]
    fn exact_measurements_are_taken_as_they_are() {
        let k = Gains::design(&Noise { position: 0.0, angle: 0.0, velocity: 0.0, rate: 0.0, ..REF }, 0.01);
        let (ref_k, diag) = (Gains::design(&REF, 0.01), |m: &Matrix2<f64>| [m[(0, 0)], m[(1, 1)]]);
        for (g, r) in diag(&k.pitch).iter().zip(diag(&ref_k.pitch)) {
            assert!(*g > 0.85 && *g > 5.0 * r, "{}", k.pitch);
        }
        // with the velocity exact too, the position is half predicted from it
        let (t, tr): (Matrix2<f64>, Matrix2<f64>) =
            (k.translation.fixed_rows::<2>(0).into(), ref_k.translation.fixed_rows::<2>(0).into());
        assert!(t[(1, 1)] > 0.85 && t[(0, 0)] > 5.0 * tr[(0, 0)], "{}", k.translation);
    }
}
