//! Exact, allocation-free solvers.
//!
//! * Position QP (2 variables, a few rows): enumerate active sets of size
//!   0, 1, 2 and return the one that satisfies the KKT conditions (the QP is
//!   strictly convex, so it is unique). With only the CLF row this is the
//!   closed-form min-norm controller.
//! * Orientation QP (F, M, δ): minimising over δ first leaves
//!   `φ(F, M) = ½λ₁(F − F_c)² + ½(M − M_ff)² + ½λ₂ max(0, aM − b)²`,
//!   convex, C¹ and separable. Its unconstrained minimiser is closed form; if
//!   that lies outside the actuator polygon the minimum is on the boundary,
//!   found edge by edge as the root of the monotone derivative along the edge.

use super::{AttitudeQp, AttitudeSolution, AttitudeSolver, Polygon, PositionQp, PositionSolver, QpError};
use nalgebra::{Matrix2, Vector2};

#[derive(Debug, Clone, Copy, Default)]
pub struct ExactPosition;

#[derive(Debug, Clone, Copy, Default)]
pub struct ExactAttitude;

const FEAS_TOL: f64 = 1e-10;

impl PositionSolver for ExactPosition {
    fn solve(&mut self, qp: &PositionQp) -> Result<Vector2<f64>, QpError> {
        solve_position(qp)
    }
}

/// Feasibility of g (= f − f_ff) against rows `a·g ≤ β`, scaled tolerance.
fn feasible(rows: &[(Vector2<f64>, f64)], g: Vector2<f64>) -> bool {
    rows.iter().all(|(a, b)| a.dot(&g) - b <= FEAS_TOL * (1.0 + b.abs() + a.norm() * g.norm()))
}

pub fn solve_position(qp: &PositionQp) -> Result<Vector2<f64>, QpError> {
    let qinv = Vector2::new(1.0 / qp.q.x, 1.0 / qp.q.y);
    // Rows in g = f − f_ff: a·g ≤ β = b − a·f_ff.
    let mut rows = [(Vector2::zeros(), 0.0); super::MAX_POSITION_ROWS];
    let n = qp.n_rows;
    for (i, r) in qp.rows().iter().enumerate() {
        rows[i] = (r.a, r.b - r.a.dot(&qp.f_ff));
    }
    let rows = &rows[..n];
    // Active set {}.
    if feasible(rows, Vector2::zeros()) {
        return Ok(qp.f_ff);
    }
    // Active sets {i}: g = −λ Q⁻¹a with a·g = β → λ = −β / (aᵀQ⁻¹a) ≥ 0.
    for (i, (a, b)) in rows.iter().enumerate() {
        let qa = a.component_mul(&qinv);
        let den = a.dot(&qa);
        if den <= f64::MIN_POSITIVE * 1e10 || *b > 0.0 {
            continue;
        }
        let g = qa * (b / den);
        let others_ok = rows.iter().enumerate().all(|(j, r)| j == i || feasible(std::slice::from_ref(r), g));
        if others_ok {
            return Ok(qp.f_ff + g);
        }
    }
    // Active sets {i, j}: the vertex a_i·g = β_i, a_j·g = β_j, with
    // multipliers from Q g + λ_i a_i + λ_j a_j = 0 nonnegative.
    for i in 0..n {
        for j in i + 1..n {
            let (ai, bi) = rows[i];
            let (aj, bj) = rows[j];
            let m = Matrix2::new(ai.x, ai.y, aj.x, aj.y);
            let Some(minv) = m.try_inverse() else {
                continue;
            };
            let g = minv * Vector2::new(bi, bj);
            let lam = minv.transpose() * (-g.component_mul(&qp.q));
            let lam_tol = -1e-9 * (1.0 + lam.x.abs().max(lam.y.abs()));
            if lam.x >= lam_tol && lam.y >= lam_tol && feasible(rows, g) {
                return Ok(qp.f_ff + g);
            }
        }
    }
    Err(QpError::Infeasible)
}

impl AttitudeSolver for ExactAttitude {
    fn solve(&mut self, qp: &AttitudeQp) -> Result<AttitudeSolution, QpError> {
        Ok(solve_attitude(qp))
    }
}

/// Minimiser over t ∈ [0, 1] of a convex C¹ function whose derivative is
/// `d(t) = A t + B + w h₁ max(0, h₀ + h₁ t)` (monotone non-decreasing).
fn edge_argmin(a: f64, b: f64, w: f64, h0: f64, h1: f64) -> f64 {
    let d = |t: f64| a * t + b + w * h1 * (h0 + h1 * t).max(0.0);
    if d(0.0) >= 0.0 {
        return 0.0;
    }
    if d(1.0) <= 0.0 {
        return 1.0;
    }
    // Root is in (0, 1). Split at the kink of max(0, h).
    let root_in = |lo: f64, hi: f64, active: bool| {
        let (aa, bb) = if active { (a + w * h1 * h1, b + w * h1 * h0) } else { (a, b) };
        if aa > 0.0 {
            (-bb / aa).clamp(lo, hi)
        } else {
            lo
        }
    };
    if h1 != 0.0 {
        let tk = -h0 / h1;
        if tk > 0.0 && tk < 1.0 {
            // Active side is t > tk when h1 > 0.
            if d(tk) >= 0.0 {
                return root_in(0.0, tk, h1 < 0.0);
            }
            return root_in(tk, 1.0, h1 > 0.0);
        }
    }
    root_in(0.0, 1.0, h0 + h1 * 0.5 > 0.0)
}

/// φ(F, M) after minimising out δ.
/// `min ½ Σ wᵢ(xᵢ − cᵢ)² + ½ p max(0, a·x − b)²` over a convex polygon: the
/// QP `min ½‖x − c‖²_W + ½pδ² s.t. a·x − δ ≤ b, x ∈ polygon` with δ
/// minimised out. The objective is convex, C¹; its unconstrained minimiser
/// is closed form, and if that lies outside the polygon the minimum is on
/// the boundary, found edge by edge as the root of the monotone derivative.
pub fn penalized_polygon(w: [f64; 2], c: [f64; 2], a: [f64; 2], b: f64, p: f64, polygon: &Polygon) -> [f64; 2] {
    // φ as (slack h, quadratic part): candidates are compared by the
    // difference ½p(h − h')(h + h') + (quad − quad'), which keeps the
    // quadratic part's precision when a huge, equal penalty swamps the sum.
    let parts = |x: [f64; 2]| {
        let h = (a[0] * x[0] + a[1] * x[1] - b).max(0.0);
        (h, 0.5 * w[0] * (x[0] - c[0]).powi(2) + 0.5 * w[1] * (x[1] - c[1]).powi(2))
    };
    let ac = a[0] * c[0] + a[1] * c[1];
    let free = if ac <= b {
        c
    } else {
        // x = c − μ W⁻¹a, δ = μ/p, with a·x − δ = b.
        let (wa0, wa1) = (a[0] / w[0], a[1] / w[1]);
        let mu = (ac - b) / (a[0] * wa0 + a[1] * wa1 + 1.0 / p);
        [c[0] - mu * wa0, c[1] - mu * wa1]
    };
    if polygon.violation(free[0], free[1]) <= 0.0 {
        return free;
    }
    let v = polygon.vertices();
    if v.is_empty() {
        return free;
    }
    let mut best: Option<((f64, f64), [f64; 2])> = None;
    for i in 0..v.len() {
        let p0 = v[i];
        let p1 = v[(i + 1) % v.len()];
        let d = [p1[0] - p0[0], p1[1] - p0[1]];
        let aa = w[0] * d[0] * d[0] + w[1] * d[1] * d[1];
        let bb = w[0] * d[0] * (p0[0] - c[0]) + w[1] * d[1] * (p0[1] - c[1]);
        let h0 = a[0] * p0[0] + a[1] * p0[1] - b;
        let h1 = a[0] * d[0] + a[1] * d[1];
        let t = edge_argmin(aa, bb, p, h0, h1);
        let x = [p0[0] + t * d[0], p0[1] + t * d[1]];
        let (h, q) = parts(x);
        let better = match best {
            None => true,
            Some(((hb, qb), _)) => 0.5 * p * (h - hb) * (h + hb) + (q - qb) < 0.0,
        };
        if better {
            best = Some(((h, q), x));
        }
    }
    best.map(|b| b.1).unwrap_or(v[0])
}

pub fn solve_attitude(qp: &AttitudeQp) -> AttitudeSolution {
    let (a, b) = (qp.clf_a, qp.clf_b);
    let x = penalized_polygon([qp.lambda1, 1.0], [qp.thrust_c, qp.torque_ff], [0.0, a], b, qp.lambda2, &qp.polygon);
    AttitudeSolution { thrust: x[0], torque: x[1], slack: (a * x[1] - b).max(0.0) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::qp::Polygon;

    #[test]
    fn position_inactive_row_returns_feedforward() {
        let mut qp = PositionQp::new(Vector2::new(1.0, 1.0), Vector2::new(1.0, 2.0));
        qp.push(Vector2::new(1.0, 0.0), 5.0);
        assert_eq!(solve_position(&qp).unwrap(), Vector2::new(1.0, 2.0));
    }

    #[test]
    fn position_active_row_projects() {
        let mut qp = PositionQp::new(Vector2::new(1.0, 4.0), Vector2::zeros());
        qp.push(Vector2::new(1.0, 1.0), -1.0);
        let f = solve_position(&qp).unwrap();
        // Q-weighted projection: g = Q⁻¹a β/(aᵀQ⁻¹a) = (1, 1/4)(−1)/(1.25)
        assert!((f - Vector2::new(-0.8, -0.2)).norm() < 1e-12, "{f}");
    }

    #[test]
    fn position_two_active_rows_and_infeasible() {
        let mut qp = PositionQp::new(Vector2::new(1.0, 1.0), Vector2::zeros());
        qp.push(Vector2::new(1.0, 0.0), -1.0);
        qp.push(Vector2::new(0.0, 1.0), -2.0);
        assert!((solve_position(&qp).unwrap() - Vector2::new(-1.0, -2.0)).norm() < 1e-12);
        let mut bad = PositionQp::new(Vector2::new(1.0, 1.0), Vector2::zeros());
        bad.push(Vector2::new(1.0, 0.0), -1.0);
        bad.push(Vector2::new(-1.0, 0.0), -1.0);
        assert_eq!(solve_position(&bad), Err(QpError::Infeasible));
    }

    #[test]
    fn attitude_torque_saturates_with_slack() {
        let qp = AttitudeQp {
            lambda1: 10.0,
            lambda2: 1e4,
            thrust_c: 50.0,
            torque_ff: 0.0,
            clf_a: 1.0,
            clf_b: -100.0,
            polygon: Polygon::actuator_limits(40.0, 20.0, None),
        };
        let s = solve_attitude(&qp);
        assert_eq!(s.thrust, 40.0);
        assert!((s.torque + 20.0).abs() < 1e-12);
        assert!((s.slack - 80.0).abs() < 1e-9);
    }
}
