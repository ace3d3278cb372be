//! Property test of the cascade over the whole state space: for any finite
//! state, disturbance estimate and reference (up to kilometres and hundreds
//! of m/s off), with either solver, the command is finite, within the
//! actuator limits, its thrust vector inside the thrust polygon, and no QP
//! result was refused. This covers the shaped CLFs, the polygon rows and the
//! out-of-reach support point.

use nalgebra::Vector2;
use planar_offboard::config::Config;
use planar_offboard::control::{Cascade, SolverKind};
use planar_offboard::reference::RefPoint;
use planar_sim::State;
use proptest::prelude::*;

fn v2(r: f64) -> impl Strategy<Value = Vector2<f64>> {
    (-r..r, -r..r).prop_map(|(a, b)| Vector2::new(a, b))
}

/// A magnitude spread over orders: |x| up to 10^k.
fn wide(k: i32) -> impl Strategy<Value = Vector2<f64>> {
    (v2(1.0), -3..=k).prop_map(|(v, e)| v * 10f64.powi(e))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 20_000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn any_finite_state_gives_a_command_within_the_limits(
        p in wide(3), v in wide(2), th in -std::f64::consts::PI..std::f64::consts::PI, om in -30.0..30.0f64,
        d in v2(5.0), rp in wide(3), rv in v2(20.0), ra in v2(12.0), rj in v2(10.0), rs in v2(10.0),
        clarabel in proptest::bool::weighted(0.1), rotors in any::<bool>(),
    ) {
        let mut cfg = Config::default();
        cfg.controller.rotor_limits = rotors;
        let kind = if clarabel { SolverKind::Clarabel } else { SolverKind::Exact };
        let mut c = Cascade::new(cfg.model, cfg.controller, kind);
        let x = State::new(p.x, p.y, th, v.x, v.y, om);
        let r = RefPoint { p: rp, v: rv, a: ra, j: rj, s: rs };
        let cmd = c.compute(&x, d, &r);
        let u = cmd.input;
        prop_assert!(u.thrust.is_finite() && u.torque.is_finite(), "{cmd:?}");
        prop_assert!(u.thrust >= 0.0 && u.thrust <= cfg.model.thrust_max + 1e-9, "{cmd:?}");
        prop_assert!(u.torque.abs() <= cfg.model.torque_max + 1e-9, "{cmd:?}");
        prop_assert!(c.polygon().violation(u.thrust, u.torque) <= 1e-6, "{cmd:?}");
        let f = cmd.force;
        prop_assert!(c.thrust_polygon().violation(f.x, f.y) <= 1e-6 * (1.0 + f.norm()), "force {f} outside: {cmd:?}");
        prop_assert!(!cmd.faults.any(), "{:?} at {x} ref {r:?}", cmd.faults);
    }
}
