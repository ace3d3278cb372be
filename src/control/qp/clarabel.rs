//! Clarabel, the general interior-point solver, for both QPs.
//!
//! Each solve sets the problem up anew (with Clarabel's equilibration) and
//! then *polishes* the interior-point answer, as OSQP does: the rows whose
//! dual exceeds their slack are taken as the active set, the equality-
//! constrained KKT system of that set is solved directly, and the polished
//! point replaces Clarabel's only if it is feasible with non-negative
//! multipliers. Such a point satisfies the KKT conditions, so it is the
//! optimum; that turns Clarabel's 1e-8 stopping accuracy into machine
//! precision whenever it has found the right active set. The infeasibility
//! tolerances are tightened: with a large saturated slack (objective ~1e12)
//! the defaults reported feasible problems infeasible.
//!
//! Two shortcuts were tried and refused, both found by
//! `tests/qp_agreement.rs`: updating a cached solver in place (Clarabel
//! equilibrates once at setup, and a stale scaling gave
//! `InsufficientProgress` on problems it solves fresh), and tightening the
//! tolerances to 1e-10..1e-12 (spurious infeasibility and iteration limits
//! on problems with a large saturated slack).
//!
//! Unlike [`super::exact`] this allocates; it is the reference and the
//! solver for QPs with more rows.

use super::{AttitudeQp, AttitudeSolution, AttitudeSolver, PositionQp, PositionSolver, QpError};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use nalgebra::{DMatrix, DVector, Vector2};

fn settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .max_iter(100)
        .tol_gap_abs(1e-6)
        .tol_gap_rel(1e-6)
        .tol_feas(1e-7)
        .tol_ktratio(1e-4)
        .iterative_refinement_enable(false)
        .tol_infeas_abs(1e-14)
        .tol_infeas_rel(1e-14)
        .build()
        .expect("static Clarabel settings are valid")
}

fn status_ok(s: SolverStatus) -> Result<(), QpError> {
    match s {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(()),
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Err(QpError::Infeasible),
        other => Err(QpError::Status(format!("{other:?}"))),
    }
}

/// A dense QP `min ½xᵀdiag(p)x + qᵀx  s.t.  A x ≤ b` handed to Clarabel.
struct DenseQp<'a> {
    p: &'a [f64],
    q: &'a [f64],
    /// Row-major, `b.len()` rows of `p.len()` columns.
    a: &'a [f64],
    b: &'a [f64],
}

impl DenseQp<'_> {
    fn n(&self) -> usize {
        self.p.len()
    }
    fn m(&self) -> usize {
        self.b.len()
    }
    fn a(&self, i: usize, j: usize) -> f64 {
        self.a[i * self.n() + j]
    }

    fn solve(&self, settings: &DefaultSettings<f64>) -> Result<Vec<f64>, QpError> {
        let (n, m) = (self.n(), self.m());
        let pm = CscMatrix::new(n, n, (0..=n).collect(), (0..n).collect(), self.p.to_vec());
        // Column-major dense pattern (explicit zeros are fine).
        let colptr = (0..=n).map(|j| j * m).collect();
        let rowval = (0..n).flat_map(|_| 0..m).collect();
        let vals = (0..n).flat_map(|j| (0..m).map(move |i| (i, j))).map(|(i, j)| self.a(i, j)).collect();
        let am = CscMatrix::new(m, n, colptr, rowval, vals);
        let mut solver = DefaultSolver::new(&pm, self.q, &am, self.b, &[NonnegativeConeT(m)], settings.clone())
            .map_err(|e| QpError::Setup(e.to_string()))?;
        solver.solve();
        let sol = &solver.solution;
        // A polished point that passes the KKT test is optimal whatever the
        // status; otherwise only a solved status is taken.
        let stalled = matches!(sol.status, SolverStatus::InsufficientProgress | SolverStatus::MaxIterations);
        if matches!(sol.status, SolverStatus::Solved | SolverStatus::AlmostSolved) || stalled {
            if let Some(x) = self.polish(&sol.x, &sol.s, &sol.z) {
                return Ok(x);
            }
        }
        status_ok(sol.status)?;
        Ok(sol.x.clone())
    }

    /// Solve the KKT system of the active set guessed from (s, z); at a
    /// degenerate vertex (more active rows than make the system regular) try
    /// the set with each row left out in turn.
    ///
    /// When the duals are not conclusive (a huge saturated slack leaves the
    /// interior point far from the boundary), the sets of the k rows nearest
    /// to binding are tried too, k = 0..=n. Whatever is returned has passed
    /// the KKT test, so a wrong guess can only cost time, never accuracy.
    fn polish(&self, x: &[f64], s: &[f64], z: &[f64]) -> Option<Vec<f64>> {
        let (n, m) = (self.n(), self.m());
        let mut candidates: Vec<Vec<usize>> = vec![(0..m).filter(|&i| z[i] > s[i]).collect()];
        let mut by_residual: Vec<(f64, usize)> = (0..m)
            .map(|i| {
                let norm = (0..n).map(|j| self.a(i, j).powi(2)).sum::<f64>().sqrt().max(1e-300);
                let lhs: f64 = (0..n).map(|j| self.a(i, j) * x[j]).sum();
                ((self.b[i] - lhs) / norm, i)
            })
            .collect();
        by_residual.sort_by(|a, b| a.0.total_cmp(&b.0));
        for k in 0..=n.min(m) {
            candidates.push(by_residual[..k].iter().map(|p| p.1).collect());
        }
        candidates.iter().find_map(|active| {
            self.polish_with(x, active).or_else(|| {
                (0..active.len()).find_map(|skip| {
                    let fewer: Vec<usize> =
                        active.iter().enumerate().filter(|(k, _)| *k != skip).map(|(_, &i)| i).collect();
                    self.polish_with(x, &fewer)
                })
            })
        })
    }

    fn polish_with(&self, x: &[f64], active: &[usize]) -> Option<Vec<f64>> {
        let (n, m) = (self.n(), self.m());
        let k = active.len();
        let mut kkt = DMatrix::zeros(n + k, n + k);
        let mut rhs = DVector::zeros(n + k);
        for j in 0..n {
            kkt[(j, j)] = self.p[j];
            rhs[j] = -self.q[j];
        }
        for (r, &i) in active.iter().enumerate() {
            for j in 0..n {
                kkt[(n + r, j)] = self.a(i, j);
                kkt[(j, n + r)] = self.a(i, j);
            }
            rhs[n + r] = self.b[i];
        }
        let sol = if k == n {
            // The active rows fix x on their own; solving them apart from P
            // keeps the precision a badly scaled P (λ₂ ~ 1e6) would cost.
            let a_s = kkt.view((n, 0), (n, n)).clone_owned();
            let xs = a_s.clone().lu().solve(&rhs.rows(n, n).clone_owned())?;
            let grad = DVector::from_iterator(n, (0..n).map(|j| self.p[j] * xs[j] + self.q[j]));
            let lam = a_s.transpose().lu().solve(&(-grad))?;
            DVector::from_iterator(2 * n, xs.iter().chain(lam.iter()).cloned())
        } else {
            // Two steps of iterative refinement against the scaling of P.
            let lu = kkt.clone().lu();
            let mut sol = lu.solve(&rhs)?;
            for _ in 0..2 {
                let r = &rhs - &kkt * &sol;
                sol += lu.solve(&r)?;
            }
            sol
        };
        let xp: Vec<f64> = sol.iter().take(n).cloned().collect();
        let scale = 1.0 + x.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let feasible = (0..m).all(|i| {
            let lhs: f64 = (0..n).map(|j| self.a(i, j) * xp[j]).sum();
            lhs - self.b[i] <= 1e-9 * (scale + self.b[i].abs())
        });
        let duals_ok = sol.iter().skip(n).all(|l| *l >= -1e-9 * (1.0 + l.abs()));
        // A nearly singular system (a degenerate guess) solves to garbage:
        // the active rows must really hold with equality...
        let active_hold = active.iter().all(|&i| {
            let lhs: f64 = (0..n).map(|j| self.a(i, j) * xp[j]).sum();
            (lhs - self.b[i]).abs() <= 1e-9 * (scale + self.b[i].abs())
        });
        // ...and the polished point must not be worse than Clarabel's own.
        let obj = |v: &[f64]| (0..n).map(|j| 0.5 * self.p[j] * v[j] * v[j] + self.q[j] * v[j]).sum::<f64>();
        let (op, ox) = (obj(&xp), obj(x));
        let no_worse = !ox.is_finite() || op <= ox + 1e-6 * (1.0 + ox.abs());
        (feasible && duals_ok && active_hold && no_worse && xp.iter().all(|v| v.is_finite())).then_some(xp)
    }
}

pub struct ClarabelPosition {
    settings: DefaultSettings<f64>,
    a_buf: Vec<f64>,
    b_buf: Vec<f64>,
}

impl Default for ClarabelPosition {
    fn default() -> Self {
        Self { settings: settings(), a_buf: Vec::new(), b_buf: Vec::new() }
    }
}

impl PositionSolver for ClarabelPosition {
    fn name(&self) -> &'static str {
        "clarabel"
    }

    fn solve(&mut self, qp: &PositionQp) -> Result<Vector2<f64>, QpError> {
        if qp.n_rows == 0 {
            return Ok(qp.f_ff);
        }
        let q = [-qp.q.x * qp.f_ff.x, -qp.q.y * qp.f_ff.y];
        self.a_buf.clear();
        self.a_buf.extend(qp.rows().iter().flat_map(|r| [r.a.x, r.a.y]));
        self.b_buf.clear();
        self.b_buf.extend(qp.rows().iter().map(|r| r.b));
        let x = DenseQp { p: &[qp.q.x, qp.q.y], q: &q, a: &self.a_buf, b: &self.b_buf }.solve(&self.settings)?;
        Ok(Vector2::new(x[0], x[1]))
    }
}

pub struct ClarabelAttitude {
    settings: DefaultSettings<f64>,
    a_buf: Vec<f64>,
    b_buf: Vec<f64>,
}

impl Default for ClarabelAttitude {
    fn default() -> Self {
        Self { settings: settings(), a_buf: Vec::new(), b_buf: Vec::new() }
    }
}

impl AttitudeSolver for ClarabelAttitude {
    fn name(&self) -> &'static str {
        "clarabel"
    }

    fn solve(&mut self, qp: &AttitudeQp) -> Result<AttitudeSolution, QpError> {
        // Variables (F, M, δ). Rows: the CLF row [0, a, −1] ≤ b, then the
        // polygon sides [α, β, 0] ≤ γ.
        let q = [-qp.lambda1 * qp.thrust_c, -qp.torque_ff, 0.0];
        self.a_buf.clear();
        self.a_buf.extend([0.0, qp.clf_a, -1.0]);
        self.b_buf.clear();
        self.b_buf.push(qp.clf_b);
        for s in qp.polygon.sides() {
            self.a_buf.extend([s[0], s[1], 0.0]);
            self.b_buf.push(s[2]);
        }
        let p = [qp.lambda1, 1.0, qp.lambda2];
        let x = DenseQp { p: &p, q: &q, a: &self.a_buf, b: &self.b_buf }.solve(&self.settings)?;
        Ok(AttitudeSolution { thrust: x[0], torque: x[1], slack: x[2] })
    }
}
