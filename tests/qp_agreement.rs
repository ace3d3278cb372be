//! Property tests: the exact solvers and Clarabel agree to 1e-6 and the
//! exact solutions satisfy the KKT conditions, over 10,000 random problems
//! each, with bounds active and inactive: the position CLF-QP, the fence's
//! barrier filter (thrust polygon plus barrier rows; infeasible for both
//! alike) and the orientation QP.

use nalgebra::{DMatrix, DVector, Vector2};
use planar_offboard::config::ControllerConfig;
use planar_offboard::control::cascade::thrust_polygon;
use planar_offboard::control::clf::PositionClf;
use planar_offboard::control::qp::clarabel::{ClarabelAttitude, ClarabelPosition};
use planar_offboard::control::qp::exact::{solve_attitude, solve_position};
use planar_offboard::control::qp::{
    AttitudeQp, AttitudeSolution, AttitudeSolver, Polygon, PositionQp, PositionSolver, QpError,
};
use planar_offboard::reference::RefPoint;
use proptest::prelude::*;
use std::cell::RefCell;

thread_local! {
    static CP: RefCell<ClarabelPosition> = RefCell::new(ClarabelPosition::default());
    static CA: RefCell<ClarabelAttitude> = RefCell::new(ClarabelAttitude::default());
}

fn v2(r: f64) -> impl Strategy<Value = Vector2<f64>> {
    (-r..r, -r..r).prop_map(|(a, b)| Vector2::new(a, b))
}

/// A position QP built from a random state and reference through the CLF,
/// with (or without) a random thrust polygon (dropped again when the CLF row
/// cannot be met inside it: the cascade then does not solve a QP).
fn position_qp() -> impl Strategy<Value = PositionQp> {
    (clf_position_qp(), any::<bool>(), 0.3..1.45f64, 0.2..3.0f64, 0.5..1.0f64).prop_map(
        |(qp, with_polygon, tilt, floor, fraction)| {
            if with_polygon {
                let cfg = ControllerConfig {
                    tilt_max: tilt,
                    thrust_y_min: floor,
                    thrust_fraction: fraction,
                    ..Default::default()
                };
                let mut with = qp;
                with.push_polygon(&thrust_polygon(&cfg, 40.0, 9.81));
                if solve_position(&with) != Err(QpError::Infeasible) {
                    return with;
                }
            }
            qp
        },
    )
}

fn clf_position_qp() -> impl Strategy<Value = PositionQp> {
    (
        v2(60.0),
        v2(20.0),
        v2(60.0),
        v2(20.0),
        v2(10.0),
        v2(3.0),
        (0.2..5.0f64, 0.2..5.0f64),
        (1.0..40.0f64, 0.5..8.0f64, 1.0..20.0f64),
        any::<bool>(),
    )
        .prop_map(|(p, v, pr, vr, ar, d, (q1, q2), (k1, c, eta), ff)| {
            let clf = PositionClf { mass: 1.0, k1, c, approach_accel: f64::INFINITY, approach_speed: f64::INFINITY };
            let r = RefPoint { p: pr, v: vr, a: ar, ..Default::default() };
            let row = clf.eval(p, v, &r, d);
            let (a, b) = row.as_row(eta);
            let f_ff = if ff { ar - d } else { Vector2::zeros() };
            let mut qp = PositionQp::new(Vector2::new(q1, q2), f_ff);
            qp.push(a, b);
            qp
        })
}

/// The fence's filter QP (`Cascade`): nearest a nominal force `f*` inside
/// the thrust polygon and 1–4 barrier rows `−n·f ≤ b` (n = ±x, ±y as the
/// faces of a box give them), `b` from a random state near or past a face.
fn barrier_qp() -> impl Strategy<Value = PositionQp> {
    (
        v2(40.0),
        (0.2..5.0f64, 0.2..5.0f64),
        (0.3..1.45f64, 0.2..3.0f64, 0.5..1.0f64),
        proptest::collection::vec((0usize..4, -40.0..40.0f64), 1..=4),
    )
        .prop_map(|(nominal, (q1, q2), (tilt, floor, fraction), faces)| {
            let cfg = ControllerConfig {
                tilt_max: tilt,
                thrust_y_min: floor,
                thrust_fraction: fraction,
                ..Default::default()
            };
            let mut qp = PositionQp::new(Vector2::new(q1, q2), nominal);
            qp.push_polygon(&thrust_polygon(&cfg, 40.0, 9.81));
            let normals =
                [Vector2::new(1.0, 0.0), Vector2::new(-1.0, 0.0), Vector2::new(0.0, 1.0), Vector2::new(0.0, -1.0)];
            for (k, b) in faces {
                qp.push(-normals[k], b);
            }
            qp
        })
}

fn attitude_qp() -> impl Strategy<Value = AttitudeQp> {
    // b down to −1e5: a saturated attitude (rates of 20+ rad/s off) asks
    // for slacks in the thousands.
    (-5.0..60.0f64, -30.0..30.0f64, -200.0..200.0f64, -5.0..2.0f64, 1.0..1000.0f64, 10.0..1e6f64, any::<bool>())
        .prop_map(|(fc, mff, a, lb, l1, l2, rotors)| AttitudeQp {
            lambda1: l1,
            lambda2: l2,
            thrust_c: fc,
            torque_ff: mff,
            clf_a: a,
            clf_b: if lb < 0.0 { -(10f64.powf(-lb)) } else { 100.0 * lb },
            polygon: Polygon::actuator_limits(40.0, 20.0, rotors.then_some((0.5, 20.0))),
        })
}

/// KKT conditions of `min ½xᵀdiag(p)x + qᵀx s.t. gᵢ·x ≤ bᵢ` at x: feasible,
/// and non-negative multipliers of the active rows (found by least squares
/// over the subsets of them, since at a degenerate vertex they are not
/// unique) that make the Lagrangian stationary.
fn dense_kkt(p: &[f64], q: &[f64], rows: &[(Vec<f64>, f64)], x: &[f64]) -> Result<(), String> {
    let n = x.len();
    let grad = DVector::from_iterator(n, (0..n).map(|j| p[j] * x[j] + q[j]));
    let xs = 1.0 + x.iter().map(|v| v.abs()).fold(0.0, f64::max);
    let mut active = Vec::new();
    for (g, b) in rows {
        let val: f64 = g.iter().zip(x).map(|(a, b)| a * b).sum::<f64>() - b;
        let scale = 1.0 + b.abs() + g.iter().map(|v| v.abs()).sum::<f64>() * xs;
        if val > 1e-8 * scale {
            return Err(format!("row {g:?} violated by {val}"));
        }
        if val > -1e-7 * scale {
            active.push(g.clone());
        }
    }
    let gs = 1.0 + grad.amax();
    if grad.amax() <= 1e-7 * gs {
        return Ok(());
    }
    let mut best = format!("no active row, gradient {grad}");
    for mask in 1u32..(1 << active.len()) {
        let sel: Vec<&Vec<f64>> = (0..active.len()).filter(|k| mask & (1 << k) != 0).map(|k| &active[k]).collect();
        if sel.len() > n {
            continue;
        }
        let a = DMatrix::from_fn(n, sel.len(), |i, j| sel[j][i]);
        let Ok(lam) = a.clone().svd(true, true).solve(&(-&grad), 1e-12) else { continue };
        let res = &a * &lam + &grad;
        if lam.iter().all(|l| *l >= -1e-6 * gs) && res.amax() <= 1e-6 * gs {
            return Ok(());
        }
        best = format!("multipliers {lam} residual {res}");
    }
    Err(format!("no non-negative multipliers for active {active:?}: {best}"))
}

/// KKT of the position QP at f.
fn position_kkt(qp: &PositionQp, f: Vector2<f64>) -> Result<(), String> {
    let q = [-qp.q.x * qp.f_ff.x, -qp.q.y * qp.f_ff.y];
    let rows: Vec<(Vec<f64>, f64)> = qp.rows().iter().map(|r| (vec![r.a.x, r.a.y], r.b)).collect();
    dense_kkt(&[qp.q.x, qp.q.y], &q, &rows, &[f.x, f.y])
}

/// KKT of the orientation QP at (F, M, δ).
fn attitude_kkt(qp: &AttitudeQp, s: &AttitudeSolution) -> Result<(), String> {
    let mut rows: Vec<(Vec<f64>, f64)> = vec![(vec![0.0, qp.clf_a, -1.0], qp.clf_b)];
    rows.extend(qp.polygon.sides().iter().map(|s| (vec![s[0], s[1], 0.0], s[2])));
    dense_kkt(
        &[qp.lambda1, 1.0, qp.lambda2],
        &[-qp.lambda1 * qp.thrust_c, -qp.torque_ff, 0.0],
        &rows,
        &[s.thrust, s.torque, s.slack],
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn position_solvers_agree_and_kkt_holds(qp in position_qp()) {
        let exact = solve_position(&qp).expect("the CLF row alone is always feasible, and infeasible polygons were dropped");
        prop_assert!(qp.check(exact).is_ok());
        position_kkt(&qp, exact).map_err(TestCaseError::fail)?;
        let cl = CP.with(|c| c.borrow_mut().solve(&qp)).map_err(|e| TestCaseError::fail(format!("clarabel: {e} on {:?}", qp.rows())))?;
        let tol = 1e-6 * (1.0 + exact.norm());
        prop_assert!((exact - cl).norm() <= tol, "exact {} clarabel {} diff {:e}", exact, cl, (exact - cl).norm());
    }

    #[test]
    fn barrier_filter_solvers_agree_and_kkt_holds(qp in barrier_qp()) {
        let cl = CP.with(|c| c.borrow_mut().solve(&qp));
        match solve_position(&qp) {
            Ok(exact) => {
                prop_assert!(qp.check(exact).is_ok());
                position_kkt(&qp, exact).map_err(TestCaseError::fail)?;
                let cl = cl.map_err(|e| TestCaseError::fail(format!("clarabel: {e}, exact {exact} on {:?}", qp.rows())))?;
                let tol = 1e-6 * (1.0 + exact.norm());
                prop_assert!((exact - cl).norm() <= tol, "exact {} clarabel {} diff {:e}", exact, cl, (exact - cl).norm());
            }
            // barriers the thrust polygon cannot meet: both say so
            Err(QpError::Infeasible) => prop_assert_eq!(cl, Err(QpError::Infeasible)),
            Err(e) => return Err(TestCaseError::fail(format!("exact: {e}"))),
        }
    }

    #[test]
    fn attitude_solvers_agree_and_kkt_holds(qp in attitude_qp()) {
        let exact = solve_attitude(&qp);
        prop_assert!(qp.check(exact).is_ok(), "{:?}", qp.check(exact));
        attitude_kkt(&qp, &exact).map_err(TestCaseError::fail)?;
        let cl = CA.with(|c| c.borrow_mut().solve(&qp)).map_err(|e| TestCaseError::fail(format!("clarabel: {e} on {qp:?}")))?;
        let tol = 1e-6;
        let d = [(exact.thrust - cl.thrust).abs(), (exact.torque - cl.torque).abs(), (exact.slack - cl.slack).abs() / (1.0 + exact.slack.abs())];
        prop_assert!(d.iter().all(|v| *v <= tol), "exact {:?} clarabel {:?} diff {:?} tol {:e}", exact, cl, d, tol);
        // the objective of the exact solution is no worse
        prop_assert!(qp.objective(&exact) <= qp.objective(&cl) + 1e-9 * (1.0 + qp.objective(&cl).abs()));
    }
}
