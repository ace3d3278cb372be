//! Dormand–Prince 5(4) (the "RK5" of the paper, made specific by ERRATA.md).
//!
//! [`DormandPrince::step`] is one fixed step of the 5th-order solution, which is
//! what the experiments use with the control held over each 0.01 s step.
//! [`Adaptive::advance`] covers an interval with error-controlled sub-steps
//! (the embedded 4th-order solution gives the local error), for when accuracy
//! rather than a fixed grid matters. Both are allocation-free.

use crate::model::Plant;
use nalgebra::SVector;

// Butcher tableau (Dormand & Prince 1980). The nodes c (1/5, 3/10, 4/5,
// 8/9, 1, 1) are not needed: the right-hand side is autonomous over a step
// (input and external force held).
const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
// 5th-order weights (also row 7 of A: FSAL).
const B1: f64 = 35.0 / 384.0;
const B3: f64 = 500.0 / 1113.0;
const B4: f64 = 125.0 / 192.0;
const B5: f64 = -2187.0 / 6784.0;
const B6: f64 = 11.0 / 84.0;
// 5th minus 4th order weights: the error estimate.
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;

/// Fixed-step Dormand–Prince 5(4).
#[derive(Debug, Clone, Copy, Default)]
pub struct DormandPrince;

impl DormandPrince {
    /// One step of size `h`; returns the 5th-order solution and the
    /// embedded error estimate (5th − 4th order).
    #[inline]
    pub fn step_with_error<const N: usize, P: Plant<N>>(
        plant: &P,
        x: &SVector<f64, N>,
        h: f64,
    ) -> (SVector<f64, N>, SVector<f64, N>) {
        let k1 = plant.deriv(x);
        let k2 = plant.deriv(&(x + k1 * (h * A21)));
        let k3 = plant.deriv(&(x + (k1 * A31 + k2 * A32) * h));
        let k4 = plant.deriv(&(x + (k1 * A41 + k2 * A42 + k3 * A43) * h));
        let k5 = plant.deriv(&(x + (k1 * A51 + k2 * A52 + k3 * A53 + k4 * A54) * h));
        let k6 = plant.deriv(&(x + (k1 * A61 + k2 * A62 + k3 * A63 + k4 * A64 + k5 * A65) * h));
        let x_new = x + (k1 * B1 + k3 * B3 + k4 * B4 + k5 * B5 + k6 * B6) * h;
        let k7 = plant.deriv(&x_new);
        let err = (k1 * E1 + k3 * E3 + k4 * E4 + k5 * E5 + k6 * E6 + k7 * E7) * h;
        (x_new, err)
    }

    /// One 5th-order step of size `h` (no error estimate: six evaluations).
    #[inline]
    pub fn step<const N: usize, P: Plant<N>>(plant: &P, x: &SVector<f64, N>, h: f64) -> SVector<f64, N> {
        let k1 = plant.deriv(x);
        let k2 = plant.deriv(&(x + k1 * (h * A21)));
        let k3 = plant.deriv(&(x + (k1 * A31 + k2 * A32) * h));
        let k4 = plant.deriv(&(x + (k1 * A41 + k2 * A42 + k3 * A43) * h));
        let k5 = plant.deriv(&(x + (k1 * A51 + k2 * A52 + k3 * A53 + k4 * A54) * h));
        let k6 = plant.deriv(&(x + (k1 * A61 + k2 * A62 + k3 * A63 + k4 * A64 + k5 * A65) * h));
        x + (k1 * B1 + k3 * B3 + k4 * B4 + k5 * B5 + k6 * B6) * h
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IntegrateError {
    #[error("step size underflow at t = {t} (h = {h}): the solution is not smooth enough")]
    StepUnderflow { t: f64, h: f64 },
    #[error("non-finite state at t = {t}")]
    NonFinite { t: f64 },
    #[error("more than {0} sub-steps")]
    TooManySteps(usize),
}

/// Error-controlled Dormand–Prince over an interval.
#[derive(Debug, Clone, Copy)]
pub struct Adaptive {
    pub rtol: f64,
    pub atol: f64,
    pub h_min: f64,
    pub max_steps: usize,
}

impl Default for Adaptive {
    fn default() -> Self {
        Self { rtol: 1e-9, atol: 1e-12, h_min: 1e-12, max_steps: 100_000 }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AdaptiveStats {
    pub accepted: usize,
    pub rejected: usize,
    /// The step size to try next (carry it to the next call).
    pub h_next: f64,
}

impl Adaptive {
    /// Advance `x` from 0 to `span`, starting with trial step `h0` (or `span`
    /// when `h0 <= 0`). The last sub-step is shortened to land on `span`.
    pub fn advance<const N: usize, P: Plant<N>>(
        &self,
        plant: &P,
        x: &SVector<f64, N>,
        span: f64,
        h0: f64,
    ) -> Result<(SVector<f64, N>, AdaptiveStats), IntegrateError> {
        let mut stats = AdaptiveStats::default();
        let mut t = 0.0;
        let mut x = *x;
        let mut h = if h0 > 0.0 { h0.min(span) } else { span };
        while t < span {
            if stats.accepted + stats.rejected >= self.max_steps {
                return Err(IntegrateError::TooManySteps(self.max_steps));
            }
            let last = t + h >= span;
            let h_try = if last { span - t } else { h };
            let (x_new, err) = DormandPrince::step_with_error(plant, &x, h_try);
            let mut e2 = 0.0;
            for i in 0..N {
                let sc = self.atol + self.rtol * x[i].abs().max(x_new[i].abs());
                e2 += (err[i] / sc).powi(2);
            }
            let e = (e2 / N as f64).sqrt();
            if !e.is_finite() {
                return Err(IntegrateError::NonFinite { t });
            }
            // Standard controller with safety factor 0.9, growth in [0.2, 5].
            let factor = if e == 0.0 { 5.0 } else { (0.9 * e.powf(-0.2)).clamp(0.2, 5.0) };
            if e <= 1.0 {
                t = if last { span } else { t + h_try };
                x = x_new;
                stats.accepted += 1;
                if !last || factor < 1.0 {
                    h = h_try * factor;
                }
            } else {
                stats.rejected += 1;
                h = h_try * factor.min(1.0);
                if h < self.h_min {
                    return Err(IntegrateError::StepUnderflow { t, h });
                }
            }
        }
        stats.h_next = h;
        Ok((x, stats))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    /// y' = -y·t² ... use a harmonic oscillator with a known solution.
    struct Oscillator;
    impl Plant<2> for Oscillator {
        fn deriv(&self, x: &Vector2<f64>) -> Vector2<f64> {
            Vector2::new(x[1], -x[0])
        }
    }

    /// Non-linear scalar ODE y' = y², y(0) = 1/2: y = 1 / (2 − t).
    struct Blowup;
    impl Plant<1> for Blowup {
        fn deriv(&self, x: &SVector<f64, 1>) -> SVector<f64, 1> {
            SVector::<f64, 1>::new(x[0] * x[0])
        }
    }

    /// Global error at t = 10 of the harmonic oscillator with n steps.
    fn err_at(n: usize) -> f64 {
        let h = 10.0 / n as f64;
        let mut x = Vector2::new(1.0, 0.0);
        for _ in 0..n {
            x = DormandPrince::step(&Oscillator, &x, h);
        }
        ((x[0] - 10f64.cos()).powi(2) + (x[1] + 10f64.sin()).powi(2)).sqrt()
    }

    #[test]
    fn order_of_convergence_is_five() {
        // Least-squares slope of log(error) against log(h) over four halvings.
        let ns = [25usize, 50, 100, 200, 400];
        let pts: Vec<(f64, f64)> = ns.iter().map(|&n| ((10.0 / n as f64).ln(), err_at(n).ln())).collect();
        let mx = pts.iter().map(|p| p.0).sum::<f64>() / pts.len() as f64;
        let my = pts.iter().map(|p| p.1).sum::<f64>() / pts.len() as f64;
        let slope = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>()
            / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
        assert!((slope - 5.0).abs() < 0.15, "measured order {slope} from {pts:?}");
    }

    #[test]
    fn error_estimate_is_fourth_order_local() {
        let x0 = SVector::<f64, 1>::new(0.5);
        let (_, e1) = DormandPrince::step_with_error(&Blowup, &x0, 0.1);
        let (_, e2) = DormandPrince::step_with_error(&Blowup, &x0, 0.05);
        let p = (e1[0].abs() / e2[0].abs()).log2();
        assert!((p - 5.0).abs() < 0.5, "local error order {p}");
    }

    #[test]
    fn step_and_step_with_error_agree() {
        let x = Vector2::new(1.0, 0.0);
        let a = DormandPrince::step(&Oscillator, &x, 0.01);
        let (b, _) = DormandPrince::step_with_error(&Oscillator, &x, 0.01);
        assert_eq!(a, b);
    }

    #[test]
    fn adaptive_meets_tolerance_on_oscillator() {
        let ad = Adaptive { rtol: 1e-10, atol: 1e-12, ..Default::default() };
        let (x, stats) = ad.advance(&Oscillator, &Vector2::new(1.0, 0.0), 10.0, 0.0).unwrap();
        assert!((x[0] - 10f64.cos()).abs() < 1e-8, "{}", x[0]);
        assert!((x[1] + 10f64.sin()).abs() < 1e-8);
        assert!(stats.accepted > 10 && stats.h_next > 0.0);
    }

    #[test]
    fn adaptive_reports_blowup() {
        let ad = Adaptive::default();
        let r = ad.advance(&Blowup, &SVector::<f64, 1>::new(0.5), 3.0, 0.0);
        assert!(r.is_err(), "{r:?}");
    }
}
