//! Property tests: the exact solvers and Clarabel agree to 1e-6 and the
//! exact solutions satisfy the KKT conditions, over 10,000 random problems
//! each, with bounds active and inactive.

use nalgebra::{DMatrix, DVector, Vector2};
use planar_offboard::control::clf::PositionClf;
use planar_offboard::control::qp::clarabel::{ClarabelAttitude, ClarabelPosition};
use planar_offboard::control::qp::exact::{solve_attitude, solve_position};
use planar_offboard::control::qp::{AttitudeQp, AttitudeSolution, AttitudeSolver, Polygon, PositionQp, PositionSolver};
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

/// A position QP built from a random state and reference through the CLF.
fn position_qp() -> impl Strategy<Value = PositionQp> {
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
            let clf = PositionClf { mass: 1.0, k1, c };
            let r = RefPoint { p: pr, v: vr, a: ar, ..Default::default() };
            let row = clf.eval(p, v, &r, d);
            let (a, b) = row.as_row(eta);
            let f_ff = if ff { ar - d } else { Vector2::zeros() };
            let mut qp = PositionQp::new(Vector2::new(q1, q2), f_ff);
            qp.push(a, b);
            qp
        })
}

fn attitude_qp() -> impl Strategy<Value = AttitudeQp> {
    (-5.0..60.0f64, -30.0..30.0f64, -50.0..50.0f64, -2000.0..100.0f64, 1.0..1000.0f64, 10.0..1e6f64, any::<bool>())
        .prop_map(|(fc, mff, a, b, l1, l2, rotors)| AttitudeQp {
            lambda1: l1,
            lambda2: l2,
            thrust_c: fc,
            torque_ff: mff,
            clf_a: a,
            clf_b: b,
            polygon: Polygon::actuator_limits(40.0, 20.0, rotors.then_some((0.5, 20.0))),
        })
}

/// KKT of the position QP at f.
fn position_kkt(qp: &PositionQp, f: Vector2<f64>) -> Result<(), String> {
    let r = qp.rows()[0];
    let grad = (f - qp.f_ff).component_mul(&qp.q);
    let viol = r.a.dot(&f) - r.b;
    let scale = 1.0 + r.b.abs() + r.a.norm() * (1.0 + f.norm());
    if viol > 1e-9 * scale {
        return Err(format!("infeasible by {viol}"));
    }
    if viol < -1e-9 * scale {
        // inactive: gradient must vanish
        if grad.norm() > 1e-9 * (1.0 + qp.f_ff.norm()) {
            return Err(format!("inactive row but gradient {grad}"));
        }
        return Ok(());
    }
    if r.a.norm() < 1e-300 {
        return Ok(());
    }
    let lam = -grad.dot(&r.a) / r.a.norm_squared();
    let res = grad + r.a * lam;
    if lam < -1e-9 * (1.0 + grad.norm()) / r.a.norm() || res.norm() > 1e-8 * (1.0 + grad.norm()) {
        return Err(format!("multiplier {lam} residual {res}"));
    }
    Ok(())
}

/// KKT of the orientation QP at (F, M, δ): multipliers of the active rows by
/// least squares must be non-negative and make the Lagrangian stationary.
fn attitude_kkt(qp: &AttitudeQp, s: &AttitudeSolution) -> Result<(), String> {
    let x = [s.thrust, s.torque, s.slack];
    let grad = DVector::from_vec(vec![qp.lambda1 * (x[0] - qp.thrust_c), x[1] - qp.torque_ff, qp.lambda2 * x[2]]);
    let mut rows: Vec<([f64; 3], f64)> = vec![([0.0, qp.clf_a, -1.0], qp.clf_b)];
    rows.extend(qp.polygon.sides().iter().map(|s| ([s[0], s[1], 0.0], s[2])));
    let mut active = Vec::new();
    for (g, b) in &rows {
        let val = g[0] * x[0] + g[1] * x[1] + g[2] * x[2] - b;
        let scale = 1.0 + b.abs() + g.iter().map(|v| v.abs()).sum::<f64>() * 60.0;
        if val > 1e-8 * scale {
            return Err(format!("row {g:?} violated by {val}"));
        }
        if val > -1e-7 * scale {
            active.push(*g);
        }
    }
    if active.is_empty() {
        return if grad.norm() < 1e-7 * (1.0 + grad.amax()) {
            Ok(())
        } else {
            Err(format!("no active row, gradient {grad}"))
        };
    }
    // At a degenerate vertex the multipliers are not unique: look for a
    // non-negative set among the subsets of the active rows.
    let g = 1.0 + grad.amax();
    let mut best = String::new();
    for mask in 1u32..(1 << active.len()) {
        let rows: Vec<[f64; 3]> = (0..active.len()).filter(|k| mask & (1 << k) != 0).map(|k| active[k]).collect();
        if rows.len() > 3 {
            continue;
        }
        let a = DMatrix::from_fn(3, rows.len(), |i, j| rows[j][i]);
        let Ok(lam) = a.clone().svd(true, true).solve(&(-&grad), 1e-12) else { continue };
        let res = &a * &lam + &grad;
        if lam.iter().all(|l| *l >= -1e-6 * g) && res.amax() <= 1e-6 * g {
            return Ok(());
        }
        best = format!("multipliers {lam} residual {res}");
    }
    Err(format!("no non-negative multipliers for active {active:?}: {best}"))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn position_solvers_agree_and_kkt_holds(qp in position_qp()) {
        let exact = solve_position(&qp).expect("the CLF row alone is always feasible");
        prop_assert!(qp.check(exact).is_ok());
        position_kkt(&qp, exact).map_err(TestCaseError::fail)?;
        let cl = CP.with(|c| c.borrow_mut().solve(&qp)).map_err(|e| TestCaseError::fail(format!("clarabel: {e} on {:?}", qp.rows())))?;
        let tol = 1e-6 * (1.0 + exact.norm());
        prop_assert!((exact - cl).norm() <= tol, "exact {} clarabel {} diff {:e}", exact, cl, (exact - cl).norm());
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
