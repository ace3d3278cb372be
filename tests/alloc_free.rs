//! The control step (estimator + cascade with the exact solvers) does not
//! allocate: counted by a global allocator, over states near and far from
//! the reference (QP rows active and inactive, thrust polygon active, the
//! out-of-reach case) and a non-finite measurement (the fallbacks).
//! One test in its own binary, so no other thread allocates meanwhile.

use nalgebra::Vector2;
use planar_offboard::config::Config;
use planar_offboard::control::estimator::FilterState;
use planar_offboard::control::{ControlStep, SolverKind};
use planar_offboard::reference::RefPoint;
use planar_sim::State;

#[path = "common/counting.rs"]
mod counting;
use counting::allocations;

#[test]
fn the_exact_control_step_does_not_allocate() {
    let mut told = Config::default();
    told.estimator.delay = 0.03;
    told.estimator.thrust_gain_rate = 3.0;
    told.controller.motor_tau = 0.03;
    // the ideal model's, and with the predictor, the rotor lead and the adaptation
    for cfg in [Config::default(), told] {
        steps_without_allocating(&cfg);
    }
}

fn steps_without_allocating(cfg: &Config) {
    let mut step = ControlStep::new(cfg, SolverKind::Exact);
    let r = RefPoint {
        p: Vector2::new(1.0, 2.0),
        v: Vector2::new(1.0, 0.5),
        a: Vector2::new(0.5, -0.2),
        j: Vector2::new(0.1, 0.0),
        s: Vector2::new(0.0, 0.01),
    };
    let states = [
        State::new(1.0, 2.0, 0.0, 1.0, 0.5, 0.0),
        State::new(1.001, 2.0, 0.01, 1.0, 0.5, 0.0),
        State::new(8.0, 9.0, 0.0, 0.0, 0.0, 0.0),
        State::new(-30.0, 4.0, 1.0, 5.0, -8.0, 3.0),
        State::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0),
    ];
    let mut mem = FilterState::default();
    let mut outputs = 0.0;
    let before = allocations();
    for _ in 0..10 {
        for y in &states {
            let (cmd, next) = step.run(&mem, y, 0.01, &r, None, true);
            mem = next;
            outputs += cmd.input.thrust + cmd.input.torque.abs();
        }
    }
    let after = allocations();
    assert!(outputs.is_finite());
    assert_eq!(after - before, 0, "the control step allocated {} times", after - before);
}
