//! Control barrier functions for the geofence (Ames et al., IEEE TAC 2017),
//! in the CBF-CLF-Helper shape: each barrier gives `h`, `ḣ` and the QP row
//! its condition makes in the virtual force `f` of the position level.
//!
//! The safe set is an axis-aligned box in the plane ([`SafeBox`]: the
//! x-interval the fence leaves around the vehicle and the altitude band);
//! each finite face is a barrier `h(p) = n·p − c − margin ≥ 0` with `n` the
//! inward unit normal. On the position level's model `m p̈ = f + d̂`, `h` has
//! relative degree 2, so the condition is the exponential (high-order) CBF
//! of Nguyen & Sreenath 2016 with a double pole at `−λ`:
//!
//! `ḧ + 2λḣ + λ²h ≥ 0`, with `ḣ = n·v`, `ḧ = n·(f + d̂)/m`,
//!
//! which is the row `(−n)·f ≤ n·d̂ + m(2λḣ + λ²h)`. It keeps `ψ = ḣ + λh ≥ 0`
//! and then `h ≥ 0` forward invariant (both are first-order barrier
//! conditions with rate λ). The derivation, the margin and what wins when the
//! barrier and the thrust limits cannot both hold: `docs/GEOFENCE.md`.
//!
//! Pure and allocation-free.

use super::qp::Row;
use crate::reference::RefPoint;
use nalgebra::Vector2;

/// Most barrier rows a step adds (the four faces of a box).
pub const MAX_BARRIERS: usize = 4;

/// `x ∈ [x.0, x.1]`, `y ∈ [y.0, y.1]` (m, planar frame); an infinite end
/// is no face.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeBox {
    pub x: (f64, f64),
    pub y: (f64, f64),
}

impl Default for SafeBox {
    /// The whole plane.
    fn default() -> Self {
        Self { x: (f64::NEG_INFINITY, f64::INFINITY), y: (f64::NEG_INFINITY, f64::INFINITY) }
    }
}

impl SafeBox {
    /// The faces as (inward unit normal n, offset c) with the inside `n·p ≥ c`,
    /// finite faces only, in the order x low, x high, y low, y high.
    pub fn faces(&self) -> impl Iterator<Item = (Vector2<f64>, f64)> {
        let all = [
            (Vector2::new(1.0, 0.0), self.x.0),
            (Vector2::new(-1.0, 0.0), -self.x.1),
            (Vector2::new(0.0, 1.0), self.y.0),
            (Vector2::new(0.0, -1.0), -self.y.1),
        ];
        all.into_iter().filter(|(_, c)| c.is_finite())
    }

    /// The smallest `n·p − c` over the faces: how far inside `p` is (m;
    /// negative outside, `+∞` with no face).
    pub fn depth(&self, p: Vector2<f64>) -> f64 {
        self.faces().map(|(n, c)| n.dot(&p) - c).fold(f64::INFINITY, f64::min)
    }

    /// The box with every face moved `inset` inward.
    pub fn shrunk(&self, inset: f64) -> SafeBox {
        SafeBox { x: (self.x.0 + inset, self.x.1 - inset), y: (self.y.0 + inset, self.y.1 - inset) }
    }

    /// `p` moved into the box shrunk by `inset` on every finite face (the
    /// nearest such point). A face pair closer than `2·inset` gives its
    /// middle.
    pub fn project(&self, p: Vector2<f64>, inset: f64) -> Vector2<f64> {
        let clamp = |v: f64, (lo, hi): (f64, f64)| {
            let (l, h) = (lo + inset, hi - inset);
            if l > h {
                0.5 * (lo + hi)
            } else {
                v.clamp(l, h)
            }
        };
        Vector2::new(clamp(p.x, self.x), clamp(p.y, self.y))
    }
}

/// How far inside the fence a reference is stopped, in margins: the
/// barriers hold the model one margin inside, the reference rests a second
/// margin further in, so that at rest no barrier row binds.
pub const REFERENCE_INSET_MARGINS: f64 = 2.0;

/// `r` stopped at `b` shrunk by `inset`: its position projected, and its
/// motion along each axis it was stopped on removed.
pub fn stop_at(b: &SafeBox, inset: f64, r: &RefPoint) -> RefPoint {
    let mut r = *r;
    let p = b.project(r.p, inset);
    for k in 0..2 {
        if p[k] != r.p[k] {
            r.p[k] = p[k];
            r.v[k] = 0.0;
            r.a[k] = 0.0;
            r.j[k] = 0.0;
            r.s[k] = 0.0;
        }
    }
    r
}

/// The barrier's tuning: the pole λ and the margin kept from the fence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Barrier {
    pub mass: f64,
    /// λ (1/s), > 0: the vehicle may close on a face at most at λ·h.
    pub rate: f64,
    /// Distance from the fence the barrier holds the model at (m), ≥ 0.
    pub margin: f64,
}

/// One barrier at one state: `h`, `ḣ`, and its row `a·f ≤ b`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BarrierRow {
    pub h: f64,
    pub h_dot: f64,
    pub row: Row,
}

impl Barrier {
    /// The barrier of face `(n, c)` at position `p`, velocity `v`, with
    /// disturbance estimate `d` (N).
    pub fn eval(&self, (n, c): (Vector2<f64>, f64), p: Vector2<f64>, v: Vector2<f64>, d: Vector2<f64>) -> BarrierRow {
        let h = n.dot(&p) - c - self.margin;
        let h_dot = n.dot(&v);
        let l = self.rate;
        BarrierRow { h, h_dot, row: Row { a: -n, b: n.dot(&d) + self.mass * (2.0 * l * h_dot + l * l * h) } }
    }

    /// The rows of every finite face of `b` (at most [`MAX_BARRIERS`]) and
    /// how many there are.
    pub fn rows(
        &self,
        b: &SafeBox,
        p: Vector2<f64>,
        v: Vector2<f64>,
        d: Vector2<f64>,
    ) -> ([BarrierRow; MAX_BARRIERS], usize) {
        let mut out = [BarrierRow::default(); MAX_BARRIERS];
        let mut n = 0;
        for face in b.faces() {
            out[n] = self.eval(face, p, v, d);
            n += 1;
        }
        (out, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bx() -> SafeBox {
        SafeBox { x: (-10.0, 10.0), y: (0.5, f64::INFINITY) }
    }

    #[test]
    fn faces_skip_open_ends_and_depth_is_the_nearest_face() {
        let b = bx();
        assert_eq!(b.faces().count(), 3);
        assert_eq!(b.depth(Vector2::new(9.0, 5.0)), 1.0);
        assert_eq!(b.depth(Vector2::new(0.0, 0.0)), -0.5);
        assert_eq!(SafeBox::default().depth(Vector2::new(1e9, -1e9)), f64::INFINITY);
    }

    #[test]
    fn project_clamps_into_the_inset_box() {
        let b = bx();
        assert_eq!(b.project(Vector2::new(30.0, 100.0), 1.0), Vector2::new(9.0, 100.0));
        assert_eq!(b.project(Vector2::new(-30.0, -4.0), 1.0), Vector2::new(-9.0, 1.5));
        let thin = SafeBox { x: (0.0, 1.0), y: (0.0, 1.0) };
        assert_eq!(thin.project(Vector2::new(5.0, 5.0), 2.0), Vector2::new(0.5, 0.5));
    }

    #[test]
    fn the_row_is_the_second_order_condition() {
        // x ≤ 10 face, vehicle at 8 m moving toward it at 3 m/s, wind +1 N.
        let bar = Barrier { mass: 2.0, rate: 1.5, margin: 0.5 };
        let face = (Vector2::new(-1.0, 0.0), -10.0);
        let r = bar.eval(face, Vector2::new(8.0, 3.0), Vector2::new(3.0, 0.0), Vector2::new(1.0, 0.0));
        assert!((r.h - 1.5).abs() < 1e-12 && (r.h_dot + 3.0).abs() < 1e-12);
        // ḧ = −(f_x + 1)/2 ≥ −2λḣ − λ²h = 9 − 3.375  ⇔  f_x ≤ −2(9 − 3.375) − 1: brake
        assert_eq!(r.row.a, Vector2::new(1.0, 0.0));
        assert!((r.row.b - (-2.0 * (9.0 - 3.375) - 1.0)).abs() < 1e-12, "{}", r.row.b);
        // a force meeting the row with equality gives ḧ + 2λḣ + λ²h = 0
        let fx = r.row.b;
        let hdd = -(fx + 1.0) / 2.0;
        assert!((hdd + 2.0 * 1.5 * r.h_dot + 1.5 * 1.5 * r.h).abs() < 1e-12);
    }

    #[test]
    fn rows_follow_the_faces() {
        let bar = Barrier { mass: 1.0, rate: 1.0, margin: 0.0 };
        let (rows, n) = bar.rows(&bx(), Vector2::new(0.0, 2.0), Vector2::zeros(), Vector2::zeros());
        assert_eq!(n, 3);
        // at rest: b = λ²h, h the distance to each face
        assert_eq!([rows[0].h, rows[1].h, rows[2].h], [10.0, 10.0, 1.5]);
        assert_eq!(rows[2].row.a, Vector2::new(0.0, -1.0));
    }
}
