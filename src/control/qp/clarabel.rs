//! Clarabel, the general interior-point solver, for both QPs.
//!
//! Each problem is built once with a fixed (dense) sparsity pattern and then
//! updated in place every step (`update_q`, `update_A`, `update_b`), the
//! "built once" variant of the paper's cvxpy pipeline. Presolve is off so the
//! structure never changes. Unlike [`super::exact`] this allocates inside
//! Clarabel; it is the reference and the solver for QPs with more rows.

use super::{AttitudeQp, AttitudeSolution, AttitudeSolver, PositionQp, PositionSolver, QpError};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus,
};
use nalgebra::Vector2;

fn settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .tol_gap_abs(1e-11)
        .tol_gap_rel(1e-11)
        .tol_feas(1e-11)
        .tol_ktratio(1e-9)
        .max_iter(100)
        .build()
        .expect("static Clarabel settings are valid")
}

/// Dense m × n CSC pattern (column-major values), explicit zeros kept.
fn dense_csc(m: usize, n: usize, values: &[f64]) -> CscMatrix<f64> {
    let colptr = (0..=n).map(|j| j * m).collect();
    let rowval = (0..n).flat_map(|_| 0..m).collect();
    CscMatrix::new(m, n, colptr, rowval, values.to_vec())
}

fn diag_csc(d: &[f64]) -> CscMatrix<f64> {
    let n = d.len();
    CscMatrix::new(n, n, (0..=n).collect(), (0..n).collect(), d.to_vec())
}

fn status_ok(s: SolverStatus) -> Result<(), QpError> {
    match s {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(()),
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            Err(QpError::Infeasible)
        }
        other => Err(QpError::Status(format!("{other:?}"))),
    }
}

/// Cached solver keyed by the data that fixes its structure.
struct Cached<K> {
    key: K,
    solver: DefaultSolver<f64>,
}

#[derive(Default)]
pub struct ClarabelPosition {
    cache: Option<Cached<(usize, [u64; 2])>>,
    a_buf: Vec<f64>,
    b_buf: Vec<f64>,
}

impl PositionSolver for ClarabelPosition {
    fn name(&self) -> &'static str {
        "clarabel"
    }

    fn solve(&mut self, qp: &PositionQp) -> Result<Vector2<f64>, QpError> {
        let m = qp.n_rows;
        let q = [-qp.q.x * qp.f_ff.x, -qp.q.y * qp.f_ff.y];
        self.a_buf.clear();
        for col in 0..2 {
            self.a_buf.extend(qp.rows().iter().map(|r| r.a[col]));
        }
        self.b_buf.clear();
        self.b_buf.extend(qp.rows().iter().map(|r| r.b));
        if m == 0 {
            return Ok(qp.f_ff);
        }
        let key = (m, [qp.q.x.to_bits(), qp.q.y.to_bits()]);
        match &mut self.cache {
            Some(c) if c.key == key => {
                c.solver
                    .update_q(&q.to_vec())
                    .map_err(|e| QpError::Setup(e.to_string()))?;
                c.solver
                    .update_A(&self.a_buf)
                    .map_err(|e| QpError::Setup(e.to_string()))?;
                c.solver
                    .update_b(&self.b_buf)
                    .map_err(|e| QpError::Setup(e.to_string()))?;
            }
            _ => {
                let p = diag_csc(&[qp.q.x, qp.q.y]);
                let a = dense_csc(m, 2, &self.a_buf);
                let solver =
                    DefaultSolver::new(&p, &q, &a, &self.b_buf, &[NonnegativeConeT(m)], settings())
                        .map_err(|e| QpError::Setup(e.to_string()))?;
                self.cache = Some(Cached { key, solver });
            }
        }
        let c = self.cache.as_mut().expect("just set");
        c.solver.solve();
        status_ok(c.solver.solution.status)?;
        Ok(Vector2::new(c.solver.solution.x[0], c.solver.solution.x[1]))
    }
}

#[derive(Default)]
pub struct ClarabelAttitude {
    cache: Option<Cached<[u64; 3]>>,
    a_buf: Vec<f64>,
    b_buf: Vec<f64>,
}

impl AttitudeSolver for ClarabelAttitude {
    fn name(&self) -> &'static str {
        "clarabel"
    }

    fn solve(&mut self, qp: &AttitudeQp) -> Result<AttitudeSolution, QpError> {
        // Variables (F, M, δ). Rows: the CLF row [0, a, −1] ≤ b, then the
        // polygon sides [α, β, 0] ≤ γ.
        let sides = qp.polygon.sides();
        let m = 1 + sides.len();
        let q = [-qp.lambda1 * qp.thrust_c, -qp.torque_ff, 0.0];
        self.a_buf.clear();
        self.a_buf.push(0.0);
        self.a_buf.extend(sides.iter().map(|s| s[0]));
        self.a_buf.push(qp.clf_a);
        self.a_buf.extend(sides.iter().map(|s| s[1]));
        self.a_buf.push(-1.0);
        self.a_buf.extend(sides.iter().map(|_| 0.0));
        self.b_buf.clear();
        self.b_buf.push(qp.clf_b);
        self.b_buf.extend(sides.iter().map(|s| s[2]));
        let key = [qp.lambda1.to_bits(), qp.lambda2.to_bits(), m as u64];
        match &mut self.cache {
            Some(c) if c.key == key => {
                c.solver
                    .update_q(&q.to_vec())
                    .map_err(|e| QpError::Setup(e.to_string()))?;
                c.solver
                    .update_A(&self.a_buf)
                    .map_err(|e| QpError::Setup(e.to_string()))?;
                c.solver
                    .update_b(&self.b_buf)
                    .map_err(|e| QpError::Setup(e.to_string()))?;
            }
            _ => {
                let p = diag_csc(&[qp.lambda1, 1.0, qp.lambda2]);
                let a = dense_csc(m, 3, &self.a_buf);
                let solver =
                    DefaultSolver::new(&p, &q, &a, &self.b_buf, &[NonnegativeConeT(m)], settings())
                        .map_err(|e| QpError::Setup(e.to_string()))?;
                self.cache = Some(Cached { key, solver });
            }
        }
        let c = self.cache.as_mut().expect("just set");
        c.solver.solve();
        status_ok(c.solver.solution.status)?;
        let x = &c.solver.solution.x;
        Ok(AttitudeSolution {
            thrust: x[0],
            torque: x[1],
            slack: x[2],
        })
    }
}
