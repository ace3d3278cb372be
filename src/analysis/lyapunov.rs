//! Lyapunov exponents of a discrete closed-loop step map.
//!
//! The paper's method: treat the control as a function of the state,
//! u = u(x), take the Jacobian of the closed-loop step map by central
//! differences at every step, and run power iteration with renormalisation
//! for λ₁; the whole spectrum comes from repeated QR (Benettin et al. 1980).
//!
//! Two things matter for this controller (see `docs/LYAPUNOV.md`):
//! * the controller's memory (the estimator: state estimate, last input,
//!   disturbance estimate) is part of the state whose exponents are taken;
//!   the map here is over `[plant state; controller state]`;
//! * the min-norm CLF-QP is only piecewise smooth. [`Method::Jacobian`]
//!   differences along the coordinate axes (the paper's); [`Method::Tangent`]
//!   differences along the propagated tangent vectors themselves, which is
//!   what a perturbation actually experiences when the map is not linear
//!   across a switch.

use super::experiment::{setup, Options, Scenario};
use super::sim::{ClosedLoop, ControllerState};
use crate::control::SwitchRule;
use nalgebra::{DMatrix, DVector};
use planar_sim::State;
use serde::Serialize;

/// A discrete-time map `z_{k+1} = Φ_k(z_k)`.
pub trait StepMap {
    fn dim(&self) -> usize;
    /// Time step (s) the exponents are measured against.
    fn dt(&self) -> f64;
    fn step(&mut self, k: usize, z: &[f64], out: &mut [f64]);
    /// Fix the smooth piece of a piecewise-smooth map to the one in use at
    /// `(k, z)`, for the steps that follow until the next call (default: the
    /// map is smooth, nothing to do).
    fn linearize_at(&mut self, _k: usize, _z: &[f64]) {}
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Full Jacobian by central differences along the coordinate axes, each
    /// evaluated on the smooth piece the trajectory is on (the QPs' active
    /// sets held): the Jacobian of a piecewise-smooth map.
    Piecewise,
    /// Full Jacobian by central differences along the coordinate axes,
    /// across switches of the QPs' active sets (the paper's, literally).
    Jacobian,
    /// Central differences along each propagated tangent vector.
    Tangent,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Settings {
    pub method: Method,
    /// Relative perturbation h = eps · max(1, |z_i|) (Jacobian, Piecewise) or eps (Tangent).
    pub eps: f64,
    /// Steps taken before the window starts (the transient left out).
    pub skip: usize,
    /// Steps in the window.
    pub steps: usize,
    /// Repetitions of the window averaged over. 0: the window once (its
    /// finite-time exponents). R ≥ 1: the window is run 1 + R times, the
    /// tangent vectors carried over from each run to the next; the first run
    /// only aligns them, and the exponents are averaged over the other R.
    pub repeats: usize,
}

/// Exponents over one window (1/s).
#[derive(Debug, Clone, Serialize)]
pub struct Estimate {
    /// λ₁ by power iteration.
    pub lambda1_power: f64,
    /// The spectrum by repeated QR, largest first.
    pub spectrum: Vec<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Exponents {
    pub settings: Settings,
    pub dim: usize,
    pub window_s: f64,
    /// λ₁ by power iteration (1/s): over the repetitions (or the one window).
    pub lambda1_power: f64,
    /// The spectrum by repeated QR, largest first (1/s), likewise.
    pub spectrum: Vec<f64>,
    /// The first window alone, from the start vectors (uniform for power
    /// iteration, the identity for QR): finite-time exponents, which depend
    /// on those start vectors.
    pub finite_time: Estimate,
}

/// Run the map from `z0`, returning λ₁ by power iteration and the spectrum.
pub fn exponents(map: &mut dyn StepMap, z0: &[f64], s: Settings) -> Exponents {
    let n = map.dim();
    let mut z = z0.to_vec();
    let mut next = vec![0.0; n];
    for k in 0..s.skip {
        map.step(k, &z, &mut next);
        std::mem::swap(&mut z, &mut next);
    }
    let z_window = z.clone();
    let t = s.steps.max(1) as f64 * map.dt();
    let mut w = DVector::from_element(n, 1.0 / (n as f64).sqrt());
    let mut q = DMatrix::<f64>::identity(n, n);
    let (mut zp, mut zm, mut fp, mut fm) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let (mut e, mut col) = (vec![0.0; n], vec![0.0; n]);
    let mut jac = DMatrix::<f64>::zeros(n, n);
    let mut jq = DMatrix::<f64>::zeros(n, n);
    let mut jw: DVector<f64>;
    let mut first: Option<Estimate> = None;
    let (mut power_total, mut sums_total) = (0.0, vec![0.0; n]);
    for pass in 0..=s.repeats {
        z.copy_from_slice(&z_window);
        let mut sum_power = 0.0;
        let mut sums = vec![0.0; n];
        for k in s.skip..s.skip + s.steps {
            // Directional central difference along v.
            let mut directional = |map: &mut dyn StepMap, z: &[f64], v: &[f64], h: f64, out: &mut [f64]| {
                for i in 0..n {
                    zp[i] = z[i] + h * v[i];
                    zm[i] = z[i] - h * v[i];
                }
                map.step(k, &zp, &mut fp);
                map.step(k, &zm, &mut fm);
                for i in 0..n {
                    out[i] = (fp[i] - fm[i]) / (2.0 * h);
                }
            };
            if s.method == Method::Piecewise {
                map.linearize_at(k, &z);
            }
            match s.method {
                Method::Jacobian | Method::Piecewise => {
                    for i in 0..n {
                        e.iter_mut().for_each(|x| *x = 0.0);
                        e[i] = 1.0;
                        let h = s.eps * z[i].abs().max(1.0);
                        directional(map, &z, &e, h, &mut col);
                        jac.set_column(i, &DVector::from_column_slice(&col));
                    }
                    jw = &jac * &w;
                    jq = &jac * &q;
                }
                Method::Tangent => {
                    directional(map, &z, w.as_slice(), s.eps, &mut col);
                    jw = DVector::from_column_slice(&col);
                    for j in 0..n {
                        let qj: Vec<f64> = q.column(j).iter().cloned().collect();
                        directional(map, &z, &qj, s.eps, &mut col);
                        jq.set_column(j, &DVector::from_column_slice(&col));
                    }
                }
            }
            let nw = jw.norm();
            sum_power += nw.ln();
            w = &jw / nw;
            let qr = jq.clone().qr();
            let r = qr.r();
            let mut qn = qr.q();
            for i in 0..n {
                let rii = r[(i, i)];
                sums[i] += rii.abs().ln();
                if rii < 0.0 {
                    let c = -qn.column(i);
                    qn.set_column(i, &c);
                }
            }
            q = qn;
            map.step(k, &z, &mut next);
            std::mem::swap(&mut z, &mut next);
        }
        if pass == 0 {
            first = Some(Estimate { lambda1_power: sum_power / t, spectrum: sorted(sums.iter().map(|v| v / t)) });
        } else {
            power_total += sum_power;
            sums_total.iter_mut().zip(&sums).for_each(|(a, b)| *a += b);
        }
    }
    let finite_time = first.expect("at least one pass");
    let (lambda1_power, spectrum) = if s.repeats == 0 {
        (finite_time.lambda1_power, finite_time.spectrum.clone())
    } else {
        let tt = t * s.repeats as f64;
        (power_total / tt, sorted(sums_total.iter().map(|v| v / tt)))
    };
    Exponents { settings: s, dim: n, window_s: t, lambda1_power, spectrum, finite_time }
}

fn sorted(it: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = it.collect();
    v.sort_by(|a, b| b.total_cmp(a));
    v
}

/// The closed loop of an experiment as a map over `[x; controller state]`,
/// noise-free (the controller measures the true state).
pub struct ClosedLoopMap {
    pub cl: ClosedLoop,
}

impl StepMap for ClosedLoopMap {
    fn dim(&self) -> usize {
        6 + ControllerState::DIM
    }
    fn dt(&self) -> f64 {
        self.cl.dt
    }
    fn step(&mut self, k: usize, z: &[f64], out: &mut [f64]) {
        let x = State::from_column_slice(&z[..6]);
        let cs = ControllerState::from_array(&z[6..]);
        let t = k as f64 * self.cl.dt;
        let (xn, csn, _) = self.cl.step(t, &x, &x, &cs);
        out[..6].copy_from_slice(xn.as_slice());
        csn.to_array(&mut out[6..]);
    }
    fn linearize_at(&mut self, k: usize, z: &[f64]) {
        let x = State::from_column_slice(&z[..6]);
        let cs = ControllerState::from_array(&z[6..]);
        self.cl.on_piece = None;
        let (cmd, _) = self.cl.control(k as f64 * self.cl.dt, &x, &cs);
        self.cl.on_piece = Some(cmd.pieces);
    }
}

/// Exponents of a scenario's closed loop over its whole run (after the
/// first step, which initialises the estimator).
pub fn scenario_exponents(scenario: Scenario, opts: &Options, method: Method, eps: f64, repeats: usize) -> Exponents {
    scenario_exponents_with(scenario, opts, method, eps, repeats, SwitchRule::InUse)
}

/// [`scenario_exponents`] with the piece on a switching surface named by `rule`
/// (used by [`Method::Piecewise`]).
pub fn scenario_exponents_with(
    scenario: Scenario,
    opts: &Options,
    method: Method,
    eps: f64,
    repeats: usize,
    rule: SwitchRule,
) -> Exponents {
    let (mut cl, x0, steps) = setup(scenario, opts);
    cl.controller.cascade.switch_rule = rule;
    // First step: the estimator starts from the measurement.
    let (x1, cs1, _) = cl.step(0.0, &x0, &x0, &ControllerState::default());
    let mut z0 = vec![0.0; 6 + ControllerState::DIM];
    z0[..6].copy_from_slice(x1.as_slice());
    cs1.to_array(&mut z0[6..]);
    let mut map = ShiftedMap { inner: ClosedLoopMap { cl }, offset: 1 };
    exponents(&mut map, &z0, Settings { method, eps, skip: 0, steps: steps - 1, repeats })
}

/// A map started `offset` steps into its run.
struct ShiftedMap<M> {
    inner: M,
    offset: usize,
}

impl<M: StepMap> StepMap for ShiftedMap<M> {
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn dt(&self) -> f64 {
        self.inner.dt()
    }
    fn step(&mut self, k: usize, z: &[f64], out: &mut [f64]) {
        self.inner.step(k + self.offset, z, out)
    }
    fn linearize_at(&mut self, k: usize, z: &[f64]) {
        self.inner.linearize_at(k + self.offset, z)
    }
}

/// The Lorenz system (σ = 10, ρ = 28, β = 8/3) stepped by Dormand–Prince,
/// for validating the method.
pub struct Lorenz {
    pub dt: f64,
}

struct LorenzRhs;
impl planar_sim::model::Plant<3> for LorenzRhs {
    fn deriv(&self, x: &nalgebra::Vector3<f64>) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::new(10.0 * (x[1] - x[0]), x[0] * (28.0 - x[2]) - x[1], x[0] * x[1] - 8.0 / 3.0 * x[2])
    }
}

impl StepMap for Lorenz {
    fn dim(&self) -> usize {
        3
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn step(&mut self, _k: usize, z: &[f64], out: &mut [f64]) {
        let x = nalgebra::Vector3::new(z[0], z[1], z[2]);
        let y = planar_sim::DormandPrince::step(&LorenzRhs, &x, self.dt);
        out.copy_from_slice(y.as_slice());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lorenz_spectrum_matches_the_literature() {
        // 0.906, 0, −14.57 (Sprott). 300 s after a 20 s transient.
        for method in [Method::Jacobian, Method::Piecewise, Method::Tangent] {
            let mut m = Lorenz { dt: 0.01 };
            let e = exponents(
                &mut m,
                &[1.0, 1.0, 20.0],
                Settings { method, eps: 1e-7, skip: 2000, steps: 30_000, repeats: 0 },
            );
            let s = &e.spectrum;
            assert!((s[0] - 0.906).abs() < 0.02 * 0.906, "{method:?} {s:?}");
            assert!(s[1].abs() < 0.02, "{method:?} {s:?}");
            assert!((s[2] + 14.57).abs() < 0.02 * 14.57, "{method:?} {s:?}");
            assert!((e.lambda1_power - 0.906).abs() < 0.02 * 0.906, "{method:?} {}", e.lambda1_power);
            // the sum is the mean divergence −(σ + 1 + β)
            assert!((s.iter().sum::<f64>() + 13.0 + 2.0 / 3.0).abs() < 0.05);
        }
    }
}
