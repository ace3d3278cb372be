//! `cargo bench`: one control step with each solver, one integrator step, a
//! whole p2p experiment without I/O, the Lyapunov spectrum of p2p, and the
//! guidance's planning (a mission leg through a waypoint, a long step):
//! what a step that starts a new leg costs on top of the control step.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::Vector2;
use planar_offboard::analysis::experiment::{run, Options, Scenario};
use planar_offboard::analysis::lyapunov::{scenario_exponents, Method};
use planar_offboard::config::Config;
use planar_offboard::control::{Cascade, SolverKind};
use planar_offboard::reference::RefPoint;
use planar_sim::model::{External, Held};
use planar_sim::{DormandPrince, Input, State};

fn control_step(c: &mut Criterion) {
    let cfg = Config::default();
    // A state off the reference so that the CLF rows are active.
    let x = State::new(0.3, -0.2, 0.1, 0.5, -0.4, 0.2);
    let r = RefPoint {
        p: Vector2::new(0.0, 0.0),
        v: Vector2::new(1.0, 0.5),
        a: Vector2::new(0.5, -0.2),
        j: Vector2::new(0.1, 0.0),
        s: Vector2::new(0.0, 0.01),
    };
    for (name, kind) in [("control_step/exact", SolverKind::Exact), ("control_step/clarabel", SolverKind::Clarabel)] {
        let mut cascade = Cascade::new(cfg.model, cfg.controller, kind);
        c.bench_function(name, |b| {
            b.iter(|| black_box(cascade.compute(black_box(&x), Vector2::zeros(), black_box(&r))))
        });
    }
}

fn integrator_step(c: &mut Criterion) {
    let p = Config::default().model;
    let held = Held { params: &p, input: Input::new(10.0, 0.1), external: External::default() };
    let x = State::new(0.3, -0.2, 0.1, 0.5, -0.4, 0.2);
    c.bench_function("integrator_step/dp5", |b| b.iter(|| black_box(DormandPrince::step(&held, black_box(&x), 0.01))));
}

fn whole_runs(c: &mut Criterion) {
    let opts = Options::default();
    c.bench_function("experiment/p2p", |b| {
        b.iter(|| black_box(run(Scenario::P2p, &opts, |_, _| {}).metrics.final_position_error_m))
    });
    let mut g = c.benchmark_group("lyapunov");
    g.sample_size(20);
    g.bench_function("spectrum_p2p/piecewise_3_windows", |b| {
        b.iter(|| black_box(scenario_exponents(Scenario::P2p, &opts, Method::Piecewise, 1e-9, 2).spectrum[0]))
    });
    g.finish();
}

fn guidance_planning(c: &mut Criterion) {
    use planar_offboard::reference::PathLimits;
    use planar_offboard::vehicle::guidance::{AxisLimits, Guidance, Target};
    let cfg = Config::default();
    let fresh = || {
        let mut g = Guidance::hold(Vector2::new(0.0, 5.0), PathLimits::from_config(&cfg))
            .with_axes(AxisLimits::of(&cfg.vehicle));
        g.at(0.0);
        g
    };
    // circle.waypoints' first pass: 15° apart on a 10 m circle
    let (a, b) = (Vector2::new(2.5882, 5.3407), Vector2::new(5.0, 6.3397));
    c.bench_function("guidance/fly_leg_through_a_waypoint", |bn| {
        bn.iter(|| {
            let mut g = fresh();
            g.fly_leg(black_box(a), Some(black_box(b)), 0.0, 20.0);
            black_box(g.goal())
        })
    });
    c.bench_function("guidance/position_step_40m", |bn| {
        bn.iter(|| {
            let mut g = fresh();
            g.set(Target::Position(black_box(Vector2::new(40.0, 5.0))), 0.0);
            black_box(g.goal())
        })
    });
}

criterion_group!(benches, control_step, integrator_step, whole_runs, guidance_planning);
criterion_main!(benches);
