//! Clarabel, the general interior-point solver, for both QPs.
//!
//! One Clarabel solver per QP shape is kept and its data overwritten in
//! place each solve (`update_P/q/A/b`), so the setup (allocation, symbolic
//! factorisation) is paid once. Clarabel's own equilibration is switched
//! off, because it is computed once at setup and goes stale under in-place
//! updates (a stale scaling gave `InsufficientProgress` on problems a fresh
//! solver solves); the same Ruiz scaling is done here instead, on every
//! solve, before the data goes in (see [`DenseQp::solve`]).
//!
//! The interior-point answer is then *polished*, as OSQP does: the rows
//! whose dual exceeds their slack are taken as the active set, the
//! equality-constrained KKT system of that set is solved directly, and the
//! polished point replaces Clarabel's only if it is feasible with
//! non-negative multipliers, its active rows hold, and it is no worse. Such a
//! point satisfies the KKT conditions, so it is the optimum; that turns
//! Clarabel's stopping accuracy into machine precision whenever it has found
//! the right active set. The infeasibility tolerances are tightened: with a
//! large saturated slack (objective ~1e12) the defaults reported feasible
//! problems infeasible. Tightening the optimality tolerances to 1e-10..1e-12
//! was tried and refused (spurious infeasibility and iteration limits on
//! problems with a large saturated slack), both found by
//! `tests/qp_agreement.rs`.
//!
//! Unlike [`super::exact`] this allocates (Clarabel's solve and the polish);
//! it is the reference and the solver for QPs with more rows.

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
        .equilibrate_enable(false)
        .input_sparse_dropzeros(false)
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

    fn solve(&self, cache: &mut Cache) -> Result<Vec<f64>, QpError> {
        let (n, m) = (self.n(), self.m());
        // Our own equilibration (Clarabel's is off so that its data can be
        // overwritten in place without going stale): Clarabel's Ruiz scaling,
        // ported for a diagonal P and a dense A. The solver sees
        // c·½x̃ᵀD P D x̃ + c·(Dq)ᵀx̃ s.t. E A D x̃ ≤ E b, with x = D x̃.
        let Cache { d, e, a_rows, a_vals, p_vals, q_vals, b_vals, .. } = cache;
        d.clear();
        d.resize(n, 1.0);
        e.clear();
        e.resize(m, 1.0);
        p_vals.clear();
        p_vals.extend_from_slice(self.p);
        q_vals.clear();
        q_vals.extend_from_slice(self.q);
        b_vals.clear();
        b_vals.extend_from_slice(self.b);
        // Row-major working copy of A.
        a_rows.clear();
        a_rows.extend_from_slice(self.a);
        let mut c = 1.0;
        let (lo, hi) = (1e-4, 1e4);
        let (mut dw, mut ew) = ([0.0; MAX_N], [0.0; MAX_M]);
        if n > MAX_N || m > MAX_M {
            return Err(QpError::Setup(format!("QP of {n} variables and {m} rows is larger than {MAX_N}×{MAX_M}")));
        }
        for _ in 0..10 {
            for j in 0..n {
                let col = (0..m).map(|i| a_rows[i * n + j].abs()).fold(p_vals[j].abs(), f64::max);
                dw[j] = (if col == 0.0 { 1.0 } else { 1.0 / col.sqrt() }).clamp(lo / d[j], hi / d[j]);
            }
            for i in 0..m {
                let row = (0..n).map(|j| a_rows[i * n + j].abs()).fold(0.0, f64::max);
                ew[i] = (if row == 0.0 { 1.0 } else { 1.0 / row.sqrt() }).clamp(lo / e[i], hi / e[i]);
            }
            for j in 0..n {
                p_vals[j] *= dw[j] * dw[j];
                q_vals[j] *= dw[j];
                d[j] *= dw[j];
            }
            for i in 0..m {
                for j in 0..n {
                    a_rows[i * n + j] *= ew[i] * dw[j];
                }
                b_vals[i] *= ew[i];
                e[i] *= ew[i];
            }
            let mean_p = p_vals.iter().map(|v| v.abs()).sum::<f64>() / n as f64;
            let q_inf = q_vals.iter().map(|v| v.abs()).fold(0.0, f64::max);
            if mean_p != 0.0 && q_inf != 0.0 {
                let ct = (1.0 / mean_p.max(q_inf)).clamp(lo / c, hi / c);
                p_vals.iter_mut().for_each(|v| *v *= ct);
                q_vals.iter_mut().for_each(|v| *v *= ct);
                c *= ct;
            }
        }
        // Clarabel wants A column-major.
        a_vals.clear();
        a_vals.extend((0..n).flat_map(|j| (0..m).map(move |i| (i, j))).map(|(i, j)| a_rows[i * n + j]));
        if [&p_vals, &q_vals, &a_vals, &b_vals].iter().any(|v| v.iter().any(|x| !x.is_finite())) {
            return Err(QpError::Setup("problem data is not finite".into()));
        }
        // Same shape as last time: overwrite the data in place.
        if let Some((cn, cm, solver)) = &mut cache.solver {
            let same = *cn == n && *cm == m;
            if !same
                || solver
                    .update_P(&cache.p_vals)
                    .and_then(|_| solver.update_q(&cache.q_vals))
                    .and_then(|_| solver.update_A(&cache.a_vals))
                    .and_then(|_| solver.update_b(&cache.b_vals))
                    .is_err()
            {
                cache.solver = None;
            }
        }
        if cache.solver.is_none() {
            let pm = CscMatrix::new(n, n, (0..=n).collect(), (0..n).collect(), cache.p_vals.clone());
            let colptr = (0..=n).map(|j| j * m).collect();
            let rowval = (0..n).flat_map(|_| 0..m).collect();
            let am = CscMatrix::new(m, n, colptr, rowval, cache.a_vals.clone());
            let solver = DefaultSolver::new(
                &pm,
                &cache.q_vals,
                &am,
                &cache.b_vals,
                &[NonnegativeConeT(m)],
                cache.settings.clone(),
            )
            .map_err(|e| QpError::Setup(e.to_string()))?;
            cache.solver = Some((n, m, solver));
        }
        let (_, _, solver) = cache.solver.as_mut().expect("set above");
        solver.solve();
        let sol = &solver.solution;
        // Back to the problem's own units.
        let x: Vec<f64> = (0..n).map(|j| sol.x[j] * cache.d[j]).collect();
        let sl: Vec<f64> = (0..m).map(|i| sol.s[i] / cache.e[i]).collect();
        let z: Vec<f64> = (0..m).map(|i| sol.z[i] * cache.e[i] / c).collect();
        // A polished point that passes the KKT test is optimal whatever the
        // status; otherwise only a solved status is taken.
        // An "infeasible" verdict is polished too: on a badly scaled problem
        // that a slack makes feasible (a saturated orientation QP, slack ~1e3,
        // objective ~1e13) Clarabel can report infeasibility, and a KKT
        // certificate overrules it.
        if let Some(xp) = self.polish(&x, &sl, &z) {
            return Ok(xp);
        }
        status_ok(sol.status)?;
        Ok(x)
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
        let with_subsets = |active: &[usize]| {
            self.polish_with(x, active).or_else(|| {
                (0..active.len()).find_map(|skip| {
                    let fewer: Vec<usize> =
                        active.iter().enumerate().filter(|(k, _)| *k != skip).map(|(_, &i)| i).collect();
                    self.polish_with(x, &fewer)
                })
            })
        };
        // The duals' guess first (almost always right), then the sets of the
        // k rows nearest to binding.
        let guess: Vec<usize> = (0..m).filter(|&i| z[i] > s[i]).collect();
        if let Some(p) = with_subsets(&guess) {
            return Some(p);
        }
        let mut by_residual: Vec<(f64, usize)> = (0..m)
            .map(|i| {
                let norm = (0..n).map(|j| self.a(i, j).powi(2)).sum::<f64>().sqrt().max(1e-300);
                let lhs: f64 = (0..n).map(|j| self.a(i, j) * x[j]).sum();
                ((self.b[i] - lhs) / norm, i)
            })
            .collect();
        by_residual.sort_by(|a, b| a.0.total_cmp(&b.0));
        if let Some(p) =
            (0..=n.min(m)).find_map(|k| with_subsets(&by_residual[..k].iter().map(|p| p.1).collect::<Vec<_>>()))
        {
            return Some(p);
        }
        // Last resort (Clarabel's point says little, e.g. after an
        // infeasibility verdict): every active set of at most n rows. The
        // problems are tiny (n ≤ 3, m ≤ 9: at most 130 sets).
        let mut set = Vec::with_capacity(n);
        fn each(m: usize, k: usize, from: usize, set: &mut Vec<usize>, f: &mut dyn FnMut(&[usize]) -> bool) -> bool {
            if set.len() == k {
                return f(set);
            }
            for i in from..m {
                set.push(i);
                if each(m, k, i + 1, set, f) {
                    return true;
                }
                set.pop();
            }
            false
        }
        let mut found = None;
        for k in 0..=n.min(m) {
            set.clear();
            if each(m, k, 0, &mut set, &mut |a| {
                found = self.polish_with(x, a);
                found.is_some()
            }) {
                break;
            }
        }
        found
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
        // Tolerances scale with the candidate, not with Clarabel's point (which
        // may be far off after an infeasibility verdict).
        let scale = 1.0 + xp.iter().map(|v| v.abs()).fold(0.0, f64::max);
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
        // ...and the polished point must not be worse than Clarabel's own
        // (when that is feasible: an infeasible point may cost less).
        let obj = |v: &[f64]| (0..n).map(|j| 0.5 * self.p[j] * v[j] * v[j] + self.q[j] * v[j]).sum::<f64>();
        let (op, ox) = (obj(&xp), obj(x));
        let x_feasible = (0..m).all(|i| {
            let lhs: f64 = (0..n).map(|j| self.a(i, j) * x[j]).sum();
            lhs - self.b[i] <= 1e-9 * (scale + self.b[i].abs())
        });
        let no_worse = !ox.is_finite() || !x_feasible || op <= ox + 1e-6 * (1.0 + ox.abs());
        (feasible && duals_ok && active_hold && no_worse && xp.iter().all(|v| v.is_finite())).then_some(xp)
    }
}

/// Largest QP handed over (variables, rows).
const MAX_N: usize = 4;
const MAX_M: usize = 16;

/// A Clarabel solver kept between solves of problems of one shape, its
/// data overwritten in place (no equilibration, so nothing goes stale).
struct Cache {
    settings: DefaultSettings<f64>,
    solver: Option<(usize, usize, DefaultSolver<f64>)>,
    d: Vec<f64>,
    e: Vec<f64>,
    p_vals: Vec<f64>,
    q_vals: Vec<f64>,
    a_rows: Vec<f64>,
    a_vals: Vec<f64>,
    b_vals: Vec<f64>,
}

impl Default for Cache {
    fn default() -> Self {
        Self {
            settings: settings(),
            solver: None,
            d: Vec::new(),
            e: Vec::new(),
            p_vals: Vec::new(),
            q_vals: Vec::new(),
            a_rows: Vec::new(),
            a_vals: Vec::new(),
            b_vals: Vec::new(),
        }
    }
}

#[derive(Default)]
pub struct ClarabelPosition {
    cache: Cache,
    a_buf: Vec<f64>,
    b_buf: Vec<f64>,
}

impl PositionSolver for ClarabelPosition {
    fn solve(&mut self, qp: &PositionQp) -> Result<Vector2<f64>, QpError> {
        if qp.n_rows == 0 {
            return Ok(qp.f_ff);
        }
        let q = [-qp.q.x * qp.f_ff.x, -qp.q.y * qp.f_ff.y];
        self.a_buf.clear();
        self.a_buf.extend(qp.rows().iter().flat_map(|r| [r.a.x, r.a.y]));
        self.b_buf.clear();
        self.b_buf.extend(qp.rows().iter().map(|r| r.b));
        let x = DenseQp { p: &[qp.q.x, qp.q.y], q: &q, a: &self.a_buf, b: &self.b_buf }.solve(&mut self.cache)?;
        Ok(Vector2::new(x[0], x[1]))
    }
}

#[derive(Default)]
pub struct ClarabelAttitude {
    cache: Cache,
    a_buf: Vec<f64>,
    b_buf: Vec<f64>,
}

impl AttitudeSolver for ClarabelAttitude {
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
        let x = DenseQp { p: &p, q: &q, a: &self.a_buf, b: &self.b_buf }.solve(&mut self.cache)?;
        Ok(AttitudeSolution { thrust: x[0], torque: x[1], slack: x[2] })
    }
}
