//! The two QPs of the cascade, one trait per QP and two solvers each:
//! [`exact`] (closed form / tiny active set, allocation-free, the default) and
//! [`clarabel`] (the general interior-point solver, built once and updated).
//!
//! Every solution goes through [`PositionQp::check`] or
//! [`AttitudeQp::check`] before it is used: status, finiteness, constraints.

pub mod clarabel;
pub mod exact;

use nalgebra::Vector2;

/// Most linear rows a position QP may carry (the CLF row, the five sides of
/// the thrust polygon, four fence barriers, and room for more).
pub const MAX_POSITION_ROWS: usize = 12;
/// Most half-planes of a polygon (the (F, M) box plus rotor limits; the
/// thrust polygon cut by the four fence barriers).
pub const MAX_POLYGON_SIDES: usize = 16;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QpError {
    #[error("QP solver status {0}")]
    Status(String),
    #[error("QP solution is not finite")]
    NonFinite,
    #[error("QP solution violates {what} by {amount:e}")]
    Violation { what: &'static str, amount: f64 },
    #[error("QP is infeasible")]
    Infeasible,
    #[error("QP setup failed: {0}")]
    Setup(String),
}

/// One linear inequality `a·x ≤ b`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Row {
    pub a: Vector2<f64>,
    pub b: f64,
}

/// `min ½ (f − f_ff)ᵀ diag(q) (f − f_ff)  s.t.  a_i·f ≤ b_i`.
///
/// Row 0 is the CLF row; the others may be the sides of a polygon (the
/// thrust limits) and the fence barriers. When the CLF row and the thrust
/// limits cannot both hold the QP is infeasible, and the cascade takes
/// [`Polygon::support`] instead: the force of the polygon with the largest
/// decrease of V̂.
///
/// The same type carries the fence's safety filter (`Cascade`): `f_ff` the
/// CLF-QP's force, the rows the thrust polygon and the barriers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionQp {
    pub q: Vector2<f64>,
    pub f_ff: Vector2<f64>,
    pub rows: [Row; MAX_POSITION_ROWS],
    pub n_rows: usize,
}

impl PositionQp {
    pub fn new(q: Vector2<f64>, f_ff: Vector2<f64>) -> Self {
        Self { q, f_ff, rows: [Row::default(); MAX_POSITION_ROWS], n_rows: 0 }
    }

    /// Add the sides of `polygon` as rows (after the CLF row).
    pub fn push_polygon(&mut self, polygon: &Polygon) -> bool {
        if self.n_rows + polygon.n_sides > MAX_POSITION_ROWS {
            return false;
        }
        for s in polygon.sides() {
            self.push(Vector2::new(s[0], s[1]), s[2]);
        }
        true
    }

    /// The minimiser with row `i` held active and the others left out:
    /// `f_ff + Q⁻¹a (b − a·f_ff)/(aᵀQ⁻¹a)` (`f_ff` for a zero row).
    pub fn on_row(&self, i: usize) -> Vector2<f64> {
        let r = self.rows[i];
        let qa = r.a.component_div(&self.q);
        let den = r.a.dot(&qa);
        if den > 0.0 {
            self.f_ff + qa * ((r.b - r.a.dot(&self.f_ff)) / den)
        } else {
            self.f_ff
        }
    }

    /// Add `a·f ≤ b`; returns false (and adds nothing) when full.
    pub fn push(&mut self, a: Vector2<f64>, b: f64) -> bool {
        if self.n_rows == MAX_POSITION_ROWS {
            return false;
        }
        self.rows[self.n_rows] = Row { a, b };
        self.n_rows += 1;
        true
    }

    pub fn rows(&self) -> &[Row] {
        &self.rows[..self.n_rows]
    }

    pub fn objective(&self, f: Vector2<f64>) -> f64 {
        let g = f - self.f_ff;
        0.5 * (self.q.x * g.x * g.x + self.q.y * g.y * g.y)
    }

    /// Accept `f` only when finite and feasible to a tolerance scaled by the
    /// row's size.
    pub fn check(&self, f: Vector2<f64>) -> Result<Vector2<f64>, QpError> {
        if !(f.x.is_finite() && f.y.is_finite()) {
            return Err(QpError::NonFinite);
        }
        for (i, r) in self.rows().iter().enumerate() {
            let viol = r.a.dot(&f) - r.b;
            let tol = 1e-7 * (1.0 + r.b.abs() + r.a.norm() * (1.0 + f.norm()));
            if viol > tol {
                let what = if i == 0 { "the position QP's first row" } else { "the thrust limits or a fence barrier" };
                return Err(QpError::Violation { what, amount: viol });
            }
        }
        Ok(f)
    }
}

/// A convex polygon in (F, M) as half-planes `α F + β M ≤ γ`, with its
/// vertices (counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Polygon {
    pub sides: [[f64; 3]; MAX_POLYGON_SIDES],
    pub n_sides: usize,
    pub vertices: [[f64; 2]; MAX_POLYGON_SIDES],
    pub n_vertices: usize,
}

impl Polygon {
    /// `0 ≤ F ≤ F_max`, `|M| ≤ M_max`, and with `rotors = Some((L, u_max))`
    /// also `0 ≤ u₁, u₂ ≤ u_max` where `u₁,₂ = F/2 ± M/L`.
    pub fn actuator_limits(thrust_max: f64, torque_max: f64, rotors: Option<(f64, f64)>) -> Self {
        let mut p = Polygon {
            sides: [[0.0; 3]; MAX_POLYGON_SIDES],
            n_sides: 0,
            vertices: [[0.0; 2]; MAX_POLYGON_SIDES],
            n_vertices: 4,
        };
        p.vertices[..4].copy_from_slice(&[
            [0.0, -torque_max],
            [thrust_max, -torque_max],
            [thrust_max, torque_max],
            [0.0, torque_max],
        ]);
        let box_sides = [[-1.0, 0.0, 0.0], [1.0, 0.0, thrust_max], [0.0, -1.0, torque_max], [0.0, 1.0, torque_max]];
        for s in box_sides {
            p.sides[p.n_sides] = s;
            p.n_sides += 1;
        }
        if let Some((l, umax)) = rotors {
            let h = 0.5 * l;
            // u₂ ≥ 0: M − (L/2)F ≤ 0;  u₁ ≥ 0: −M − (L/2)F ≤ 0
            // u₁ ≤ umax: M + (L/2)F ≤ L umax;  u₂ ≤ umax: −M + (L/2)F ≤ L umax
            for s in [[-h, 1.0, 0.0], [-h, -1.0, 0.0], [h, 1.0, l * umax], [h, -1.0, l * umax]] {
                p.clip(s);
            }
        }
        p
    }

    /// The convex polygon with these vertices, counter-clockwise (at most
    /// [`MAX_POLYGON_SIDES`]; more are ignored).
    pub fn from_vertices(vertices: &[[f64; 2]]) -> Self {
        let n = vertices.len().min(MAX_POLYGON_SIDES);
        let mut p = Polygon {
            sides: [[0.0; 3]; MAX_POLYGON_SIDES],
            n_sides: n,
            vertices: [[0.0; 2]; MAX_POLYGON_SIDES],
            n_vertices: n,
        };
        p.vertices[..n].copy_from_slice(&vertices[..n]);
        for i in 0..n {
            let (a, b) = (vertices[i], vertices[(i + 1) % n]);
            // Outward normal of a counter-clockwise edge, normalised.
            let (nx, ny) = (b[1] - a[1], a[0] - b[0]);
            let len = nx.hypot(ny).max(f64::MIN_POSITIVE);
            p.sides[i] = [nx / len, ny / len, (nx * a[0] + ny * a[1]) / len];
        }
        p
    }

    /// This polygon cut by the half-plane `s[0] x + s[1] y ≤ s[2]` (no
    /// vertices when they do not meet). Allocation-free.
    pub fn clipped(&self, s: [f64; 3]) -> Self {
        let mut p = *self;
        p.clip(s);
        p
    }

    /// Sutherland–Hodgman clip by one half-plane (fixed capacity).
    fn clip(&mut self, s: [f64; 3]) {
        let inside = |v: &[f64; 2]| s[0] * v[0] + s[1] * v[1] - s[2];
        let mut out = [[0.0; 2]; MAX_POLYGON_SIDES];
        let mut n = 0;
        for i in 0..self.n_vertices {
            let a = self.vertices[i];
            let b = self.vertices[(i + 1) % self.n_vertices];
            let (da, db) = (inside(&a), inside(&b));
            if da <= 0.0 && n < MAX_POLYGON_SIDES {
                out[n] = a;
                n += 1;
            }
            if (da < 0.0 && db > 0.0) || (da > 0.0 && db < 0.0) {
                let t = da / (da - db);
                if n < MAX_POLYGON_SIDES {
                    out[n] = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                    n += 1;
                }
            }
        }
        self.vertices = out;
        self.n_vertices = n;
        if self.n_sides < MAX_POLYGON_SIDES {
            self.sides[self.n_sides] = s;
            self.n_sides += 1;
        }
    }

    pub fn sides(&self) -> &[[f64; 3]] {
        &self.sides[..self.n_sides]
    }

    pub fn vertices(&self) -> &[[f64; 2]] {
        &self.vertices[..self.n_vertices]
    }

    /// The point of the polygon that minimises `a·x`: a vertex, or, when an
    /// edge is level with it (to 1e-9 relative), the point of that edge
    /// nearest `x0` in the metric diag(w). Allocation-free.
    pub fn support(&self, a: [f64; 2], x0: [f64; 2], w: [f64; 2]) -> [f64; 2] {
        let v = self.vertices();
        let n = v.len();
        if n == 0 {
            return x0;
        }
        let dot = |p: [f64; 2]| a[0] * p[0] + a[1] * p[1];
        let k = (0..n).min_by(|&i, &j| dot(v[i]).total_cmp(&dot(v[j]))).expect("n > 0");
        let best = dot(v[k]);
        let scale = 1e-9 * (1.0 + a[0].hypot(a[1]) * v.iter().map(|p| p[0].hypot(p[1])).fold(0.0, f64::max));
        let mut out = v[k];
        let mut out_d = f64::INFINITY;
        for other in [(k + 1) % n, (k + n - 1) % n] {
            if other == k || dot(v[other]) - best > scale {
                continue;
            }
            // The edge (v[k], v[other]) is level: nearest point to x0 on it.
            let (p0, p1) = (v[k], v[other]);
            let d = [p1[0] - p0[0], p1[1] - p0[1]];
            let dd = w[0] * d[0] * d[0] + w[1] * d[1] * d[1];
            let t = if dd > 0.0 {
                ((w[0] * d[0] * (x0[0] - p0[0]) + w[1] * d[1] * (x0[1] - p0[1])) / dd).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let x = [p0[0] + t * d[0], p0[1] + t * d[1]];
            let dist = w[0] * (x[0] - x0[0]).powi(2) + w[1] * (x[1] - x0[1]).powi(2);
            if dist < out_d {
                out = x;
                out_d = dist;
            }
        }
        out
    }

    /// Largest violation of any side (≤ 0 inside).
    pub fn violation(&self, f: f64, m: f64) -> f64 {
        self.sides().iter().map(|s| s[0] * f + s[1] * m - s[2]).fold(f64::NEG_INFINITY, f64::max)
    }
}

/// `min ½λ₁(F − F_c)² + ½(M − M_ff)² + ½λ₂δ²`
/// `s.t. a M − δ ≤ b` (the orientation CLF row), `(F, M) ∈ polygon`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeQp {
    pub lambda1: f64,
    pub lambda2: f64,
    pub thrust_c: f64,
    pub torque_ff: f64,
    pub clf_a: f64,
    pub clf_b: f64,
    pub polygon: Polygon,
}

/// Solution of the orientation QP.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AttitudeSolution {
    pub thrust: f64,
    pub torque: f64,
    pub slack: f64,
}

impl AttitudeQp {
    /// The minimiser with the polygon left out: F = F_c, and M = M_ff with
    /// the CLF row inactive, or `M = M_ff − μa`, `δ = μ/λ₂` with it active.
    pub fn interior(&self, clf_active: bool) -> AttitudeSolution {
        let (a, b) = (self.clf_a, self.clf_b);
        let m = if clf_active {
            self.torque_ff - a * (a * self.torque_ff - b) / (a * a + 1.0 / self.lambda2)
        } else {
            self.torque_ff
        };
        AttitudeSolution { thrust: self.thrust_c, torque: m, slack: (a * m - b).max(0.0) }
    }

    pub fn objective(&self, s: &AttitudeSolution) -> f64 {
        0.5 * self.lambda1 * (s.thrust - self.thrust_c).powi(2)
            + 0.5 * (s.torque - self.torque_ff).powi(2)
            + 0.5 * self.lambda2 * s.slack * s.slack
    }

    /// Accept a solution only when finite and inside the actuator polygon
    /// (to 1e-6; a violation that small is projected onto the box). The slack
    /// is recomputed as the least one that makes the CLF row hold.
    pub fn check(&self, s: AttitudeSolution) -> Result<AttitudeSolution, QpError> {
        if !(s.thrust.is_finite() && s.torque.is_finite() && s.slack.is_finite()) {
            return Err(QpError::NonFinite);
        }
        let viol = self.polygon.violation(s.thrust, s.torque);
        if viol > 1e-6 {
            return Err(QpError::Violation { what: "the actuator limits", amount: viol });
        }
        let v = self.polygon.vertices();
        let (fmax, mmax) =
            (v.iter().map(|p| p[0]).fold(0.0, f64::max), v.iter().map(|p| p[1].abs()).fold(0.0, f64::max));
        let thrust = s.thrust.clamp(0.0, fmax);
        let torque = s.torque.clamp(-mmax, mmax);
        let slack = (self.clf_a * torque - self.clf_b).max(0.0);
        Ok(AttitudeSolution { thrust, torque, slack })
    }
}

/// A solver of the position QP.
pub trait PositionSolver: Send {
    fn solve(&mut self, qp: &PositionQp) -> Result<Vector2<f64>, QpError>;
}

/// A solver of the orientation QP.
pub trait AttitudeSolver: Send {
    fn solve(&mut self, qp: &AttitudeQp) -> Result<AttitudeSolution, QpError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn support_is_the_lowest_vertex_or_the_nearest_point_of_a_level_edge() {
        let sq = Polygon::from_vertices(&[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]);
        for s in sq.sides() {
            assert!((s[0] * 1.0 + s[1] * 1.0 - s[2]) < 0.0, "centre inside side {s:?}");
        }
        assert_eq!(sq.support([1.0, 1.0], [5.0, 5.0], [1.0, 1.0]), [0.0, 0.0]);
        assert_eq!(sq.support([-1.0, 0.5], [0.0, 0.0], [1.0, 1.0]), [2.0, 0.0]);
        // a = (0, 1): the bottom edge is level; nearest to x0 = (1.5, 7) is (1.5, 0)
        assert_eq!(sq.support([0.0, 1.0], [1.5, 7.0], [1.0, 1.0]), [1.5, 0.0]);
        assert_eq!(sq.support([0.0, 1.0], [-3.0, 7.0], [1.0, 1.0]), [0.0, 0.0]);
    }

    #[test]
    fn rotor_polygon_is_the_diamond_in_the_box() {
        let p = Polygon::actuator_limits(40.0, 20.0, Some((0.5, 20.0)));
        // u1 = u2 = 10 → (20, 0) inside; (10, 2.6) needs u1 = 10.2, u2 = -0.2 → outside.
        assert!(p.violation(20.0, 0.0) < 0.0);
        assert!(p.violation(10.0, 2.6) > 0.0);
        assert!(p.violation(10.0, 2.4) < 0.0);
        // vertices: (0,0), (20, ±5), (40, 0)
        assert_eq!(p.n_vertices, 4, "{:?}", p.vertices());
        for v in p.vertices() {
            assert!(p.violation(v[0], v[1]) < 1e-12);
        }
        let b = Polygon::actuator_limits(40.0, 20.0, None);
        assert_eq!(b.n_vertices, 4);
        assert!(b.violation(40.0, 20.0).abs() < 1e-12);
    }
}
