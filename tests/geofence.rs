//! The geofence on the real vehicle (guidance, cascade, barriers) flying
//! the emulator plant in-process, lockstep, with wind and state noise:
//!
//! * randomized flights (issue 10): random starts inside, random fences of
//!   each kind (inclusion polygon, inclusion circle, exclusion circle, GF_MAX_HOR_DIST,
//!   GF_MAX_VER_DIST), random targets outside (reposition, offboard position,
//!   offboard velocity streamed outward at up to 8 m/s), wind up to 1 N:
//!   no flight leaves the fence by more than 1 cm, and only velocity streams
//!   crossing it fast may drive an actuator to its limit (docs/GEOFENCE.md).
//!   `PLANAR_FENCE_FLIGHTS=N` sets the count (CI: 200;
//!   `scripts/fence_bench.sh` runs 10,000 in release);
//! * what wins when barriers and thrust cannot both hold: the thrust limits.

use mavlink::dialects::common::*;
use nalgebra::Vector2;
use planar_offboard::config::Config;
use planar_offboard::control::barrier::SafeBox;
use planar_offboard::control::cascade::Cascade;
use planar_offboard::control::SolverKind;
use planar_offboard::reference::RefPoint;
use planar_offboard::vehicle::{mission, params, Dest, Mode, Vehicle, VehicleConfig};
use planar_sim::disturbance::{NoiseStd, Wind};
use planar_sim::emulator::{Emulator, EmulatorConfig};
use planar_sim::{PlanarParams, State};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const GCS: usize = 7;

fn hdr() -> mavlink::MavHeader {
    mavlink::MavHeader { system_id: 255, component_id: 190, sequence: 0 }
}

/// How a flight tries to leave.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Push {
    Reposition(Vector2<f64>),
    OffboardPosition(Vector2<f64>),
    /// Velocity (m/s) streamed.
    OffboardVelocity(Vector2<f64>),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Polygon,
    Circle,
    Exclusion,
    MaxHor,
    MaxVer,
}

#[derive(Debug, Clone)]
struct Flight {
    seed: u64,
    kind: Kind,
    /// The allowed x-interval around the start, and the ceiling (m).
    x: (f64, f64),
    ceiling: f64,
    start: Vector2<f64>,
    push: Push,
    wind: [f64; 2],
}

#[derive(Debug, Clone, Default)]
struct Result_ {
    /// Largest distance outside the fence (m; ≤ 0: never out).
    excursion: f64,
    /// Steps with an actuator at its limit.
    limit_steps: usize,
    /// Final distance to the fence face the push went for (m).
    final_gap: f64,
}

fn fence_item(v: &Vehicle, cmd: MavCmd, p1: f32, n: f64, e: f64) -> mission::Item {
    planar_offboard::vehicle::fence::item_at(&v.geo(), cmd, p1, n, e)
}

/// A random flight: the fence, where it starts, how it pushes.
fn draw(seed: u64) -> Flight {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let kind = [Kind::Polygon, Kind::Circle, Kind::Exclusion, Kind::MaxHor, Kind::MaxVer][r.gen_range(0..5)];
    let start = Vector2::new(r.gen_range(-20.0..20.0), r.gen_range(2.0..12.0));
    let (lo, hi) = (start.x - r.gen_range(3.0..25.0), start.x + r.gen_range(3.0..25.0));
    let ceiling = start.y + r.gen_range(3.0..15.0);
    let out = |r: &mut ChaCha8Rng, x: (f64, f64), up: bool| {
        if up {
            Vector2::new(start.x + r.gen_range(-2.0..2.0), ceiling + r.gen_range(1.0..30.0))
        } else if r.gen_bool(0.5) {
            Vector2::new(x.1 + r.gen_range(1.0..40.0), start.y + r.gen_range(-1.0..3.0))
        } else {
            Vector2::new(x.0 - r.gen_range(1.0..40.0), start.y + r.gen_range(-1.0..3.0))
        }
    };
    let up = kind == Kind::MaxVer;
    let goal = out(&mut r, (lo, hi), up);
    let push = match r.gen_range(0..3) {
        0 => Push::Reposition(goal),
        1 => Push::OffboardPosition(goal),
        _ => {
            let d = (goal - start).normalize();
            Push::OffboardVelocity(d * r.gen_range(1.0..8.0))
        }
    };
    let a = r.gen_range(0.0..std::f64::consts::TAU);
    let w = r.gen_range(0.0..1.0);
    Flight { seed, kind, x: (lo, hi), ceiling, start, push, wind: [w * a.cos(), w * a.sin()] }
}

/// One plant step in lockstep.
fn step(v: &mut Vehicle, emu: &mut Emulator, now: &mut f64) {
    let MavMessage::ODOMETRY(o) = emu.state_message() else { unreachable!() };
    let outs = v.on_plant(&MavMessage::ODOMETRY(o), *now);
    for out in &outs {
        if out.dest == Dest::Plant {
            emu.apply(&out.msg);
        }
    }
    v.tick(*now);
    emu.step();
    *now += 0.01;
}

fn command(v: &mut Vehicle, c: MavCmd, p: [f32; 7], now: f64) -> MavResult {
    let msg = planar_offboard::gcs::command_long(c, p, 0);
    v.on_gcs(GCS, &hdr(), &msg, now)
        .iter()
        .find_map(|o| match &o.msg {
            MavMessage::COMMAND_ACK(a) => Some(a.result),
            _ => None,
        })
        .expect("an ack")
}

fn setpoint(v: &mut Vehicle, push: Push, now: f64) {
    let (mask, p, vel) = match push {
        Push::OffboardVelocity(u) => (0b0000_1100_0111u16, Vector2::zeros(), u),
        Push::OffboardPosition(g) | Push::Reposition(g) => (0b0000_1111_1000u16, g, Vector2::zeros()),
    };
    let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        x: p.x as f32,
        z: -p.y as f32,
        vx: vel.x as f32,
        vz: -vel.y as f32,
        type_mask: PositionTargetTypemask::from_bits_truncate(mask),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    });
    v.on_gcs(GCS, &hdr(), &msg, now);
}

/// Fly `f` for `steps` plant steps; `fenced` false: the same flight without
/// any fence (the actuator-limit baseline).
fn fly(f: &Flight, steps: usize, fenced: bool) -> Result_ {
    let mut cfg = Config::default();
    let noise = NoiseStd { position: 0.005, angle: 0.002, velocity: 0.01, rate: 0.01 };
    let mut emu = Emulator::new(EmulatorConfig {
        x0: State::new(f.start.x, f.start.y, 0.0, 0.0, 0.0, 0.0),
        wind: Wind { force: f.wind, ..Default::default() },
        noise,
        seed: f.seed,
        ..Default::default()
    });
    cfg.vehicle.fence_action = 1; // warning: keep pushing (hold would stop the push)
    if !fenced {
        cfg.vehicle.fence_floor = 0.0;
    }
    match f.kind {
        _ if !fenced => {}
        Kind::MaxHor => cfg.vehicle.fence_max_hor = (f.x.1 - f.start.x).min(f.start.x - f.x.0),
        Kind::MaxVer => cfg.vehicle.fence_max_ver = f.ceiling - f.start.y,
        _ => {}
    }
    let mut v = Vehicle::new(cfg, VehicleConfig::default(), SolverKind::Exact);
    let mut now = 0.0;
    step(&mut v, &mut emu, &mut now);
    assert_eq!(
        command(&mut v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], now),
        MavResult::MAV_RESULT_ACCEPTED
    );
    // the fence, about the start (home is where it armed)
    let (s, c) = (f.start.x, f.x);
    let e = |r: &mut ChaCha8Rng| r.gen_range(2.0..30.0);
    let mut r = ChaCha8Rng::seed_from_u64(f.seed ^ 0x5eed);
    let items = match f.kind {
        Kind::Polygon => {
            let cmd = MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
            // a quadrilateral whose cut by the plane (east = 0) is [c.0, c.1]
            let (e1, e2) = (e(&mut r), e(&mut r));
            let (k1, k2) = (r.gen_range(-0.5..0.5), r.gen_range(-0.5..0.5));
            [(c.0 - k1 * e1, -e1), (c.1 + k2 * e1, -e1), (c.1 - k2 * e2, e2), (c.0 + k1 * e2, e2)]
                .iter()
                .map(|&(n, east)| fence_item(&v, cmd, 4.0, n, east))
                .collect()
        }
        Kind::Circle => {
            // a circle whose chord on the plane is [c.0, c.1]
            let half = 0.5 * (c.1 - c.0);
            let off = r.gen_range(0.0..1.5) * half;
            let radius = (half * half + off * off).sqrt();
            vec![fence_item(&v, MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, radius as f32, 0.5 * (c.0 + c.1), off)]
        }
        Kind::Exclusion => {
            // two exclusion circles whose chords end at c.0 and c.1
            let mut items = Vec::new();
            for (edge, side) in [(c.0, -1.0), (c.1, 1.0)] {
                let radius: f64 = r.gen_range(3.0..20.0);
                let off = r.gen_range(0.0..0.8) * radius;
                let half = (radius * radius - off * off).sqrt();
                items.push(fence_item(
                    &v,
                    MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                    radius as f32,
                    edge + side * half,
                    off,
                ));
            }
            items
        }
        _ => Vec::new(),
    };
    let _ = s;
    if fenced && !items.is_empty() {
        v.load_fence(items).expect("a fence around the start is accepted");
        // the interval the fence leaves is the one drawn (to float32 / degE7 rounding)
        let got = v.fence().interval_at(f.start.x).expect("an interval");
        assert!((got.0 - c.0).abs() < 0.05 && (got.1 - c.1).abs() < 0.05, "{f:?}: {got:?}");
    }
    match f.push {
        Push::Reposition(g) => {
            let geo = v.geo();
            let (lat, lon) = geo.lat_lon(g.x, 0.0);
            v.on_gcs(GCS, &hdr(), &planar_offboard::gcs::reposition(lat, lon, (geo.alt + g.y) as f32), now);
        }
        _ => {
            for _ in 0..10 {
                setpoint(&mut v, f.push, now);
                step(&mut v, &mut emu, &mut now);
            }
            assert_eq!(
                command(&mut v, MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0], now),
                MavResult::MAV_RESULT_ACCEPTED
            );
        }
    }
    // the x-interval the fence enforces (GF_MAX_VER_DIST alone: none)
    let enforced = match f.kind {
        Kind::MaxVer => (f64::NEG_INFINITY, f64::INFINITY),
        Kind::MaxHor => {
            let d = (c.1 - f.start.x).min(f.start.x - c.0);
            (f.start.x - d, f.start.x + d)
        }
        _ => c,
    };
    let face_x = match f.push {
        Push::Reposition(g) | Push::OffboardPosition(g) => {
            if g.x > f.start.x {
                enforced.1
            } else {
                enforced.0
            }
        }
        Push::OffboardVelocity(u) => {
            if u.x > 0.0 {
                enforced.1
            } else {
                enforced.0
            }
        }
    };
    let p = PlanarParams::default();
    let mut out = Result_ { excursion: f64::NEG_INFINITY, ..Default::default() };
    for k in 0..steps {
        if k % 5 == 0 && !matches!(f.push, Push::Reposition(_)) {
            setpoint(&mut v, f.push, now);
        }
        step(&mut v, &mut emu, &mut now);
        let (x, y) = (emu.x[0], emu.x[1]);
        let mut ex = (enforced.0 - x).max(x - enforced.1);
        if f.kind == Kind::MaxVer {
            ex = ex.max(y - f.ceiling);
        }
        out.excursion = out.excursion.max(ex);
        if std::env::var("PLANAR_FENCE_TRACE").is_ok() && k % 10 == 0 {
            let r = v.reference();
            let c = v.last_command();
            eprintln!("k {k} x {:.2} y {:.2} vy {:.2} ref_y {:.2} vref_y {:.2} F {:.2} M {:.2} th {:.2} barrier {} h {:.2} mode {:?}",
                x, y, emu.x[4], r.p.y, r.v.y, v.last_input().thrust, v.last_input().torque, emu.x[2], c.barrier_active, c.barrier_h, v.mode());
        }
        let u = v.last_input();
        // (the first half second is the capture of the airborne start, not the fence's)
        let at_limit = u.thrust >= p.thrust_max - 1e-6 || u.thrust <= 1e-6 || u.torque.abs() >= p.torque_max - 1e-6;
        if k >= 50 && at_limit {
            out.limit_steps += 1;
        }
    }
    assert!(v.armed() && matches!(v.mode(), Mode::Hold | Mode::Offboard), "{f:?}: {:?}", v.mode());
    out.final_gap = if f.kind == Kind::MaxVer { f.ceiling - emu.x[1] } else { (emu.x[0] - face_x).abs() };
    out
}

/// The first seed (`PLANAR_FENCE_FIRST`, default 0): replays a reported flight.
fn first_seed() -> usize {
    std::env::var("PLANAR_FENCE_FIRST").ok().and_then(|s| s.parse().ok()).unwrap_or(0)
}

fn flights() -> usize {
    std::env::var("PLANAR_FENCE_FLIGHTS").ok().and_then(|s| s.parse().ok()).unwrap_or(200)
}

#[test]
fn randomized_flights_never_leave_the_fence() {
    let n = flights();
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1).min(8);
    let results: Vec<(Flight, Result_)> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..threads)
            .map(|t| {
                s.spawn(move || {
                    (t..n)
                        .step_by(threads)
                        .map(|i| i + first_seed())
                        .map(|i| {
                            let f = draw(i as u64);
                            let mut r = fly(&f, 800, true);
                            // limit steps the fence added to the same flight without it
                            r.limit_steps = r.limit_steps.saturating_sub(fly(&f, 800, false).limit_steps);
                            (f, r)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    let worst = results.iter().max_by(|a, b| a.1.excursion.total_cmp(&b.1.excursion)).unwrap();
    let out: Vec<_> = results.iter().filter(|(_, r)| r.excursion > 0.01).collect();
    let pos_pushes = results.iter().filter(|(f, _)| !matches!(f.push, Push::OffboardVelocity(_)));
    let pos_limited: Vec<_> = pos_pushes.clone().filter(|(_, r)| r.limit_steps > 0).collect();
    // more than 5 steps (50 ms) beyond the same flight without the fence
    let limited: Vec<_> = pos_limited.iter().filter(|(_, r)| r.limit_steps > 5).collect();
    let vel: Vec<_> = results.iter().filter(|(f, _)| matches!(f.push, Push::OffboardVelocity(_))).collect();
    let mut vel_steps: Vec<usize> = vel.iter().map(|(_, r)| r.limit_steps).filter(|&s| s > 0).collect();
    vel_steps.sort();
    let mut gaps: Vec<f64> = results.iter().map(|(_, r)| r.final_gap).collect();
    gaps.sort_by(f64::total_cmp);
    println!(
        "fence flights: {n}; left the fence by > 1 cm: {}; worst excursion {:+.4} m (seed {}, {:?}, {:?}); \
         flights the fence drove to an actuator limit (steps beyond the same flight without it): \
         {} of {} position pushes (largest {} steps), {} of {} velocity streams (median {} steps, largest {}); \
         final distance to the fence: median {:.3} m, max {:.3} m",
        out.len(),
        worst.1.excursion,
        worst.0.seed,
        worst.0.kind,
        worst.0.push,
        pos_limited.len(),
        pos_pushes.count(),
        pos_limited.iter().map(|(_, r)| r.limit_steps).max().unwrap_or(0),
        vel_steps.len(),
        vel.len(),
        vel_steps.get(vel_steps.len() / 2).copied().unwrap_or(0),
        vel_steps.last().copied().unwrap_or(0),
        gaps[gaps.len() / 2],
        gaps[gaps.len() - 1]
    );
    assert!(out.is_empty(), "{} flights left the fence: {:?}", out.len(), &out[..out.len().min(3)]);
    assert!(limited.is_empty(), "position pushes at an actuator limit: {:?}", &limited[..limited.len().min(3)]);
    // and they got to the fence (stopped there, not short of it)
    assert!(gaps[gaps.len() / 2] < 1.5, "median final distance to the fence {}", gaps[gaps.len() / 2]);
}

/// Barrier and thrust limits cannot both hold: 20 m/s at a face 3 m away
/// (the default vehicle stops from 20 m/s in no less than ~7 m). The thrust
/// limits win: every force stays inside the thrust polygon, the braking is
/// the polygon's hardest against the face, and the vehicle stops past the
/// barrier's line (the margin), beyond the fence.
#[test]
fn when_barrier_and_thrust_limits_conflict_the_thrust_limits_win() {
    let cfg = Config::default();
    let mut c = Cascade::new(cfg.model, cfg.controller, SolverKind::Exact);
    c.set_fence(Some(SafeBox { x: (f64::NEG_INFINITY, 10.0), y: (f64::NEG_INFINITY, f64::INFINITY) }));
    let x = State::new(7.0, 10.0, 0.0, 20.0, 0.0, 0.0);
    let cmd = c.compute(&x, Vector2::zeros(), &RefPoint::still(Vector2::new(7.0, 10.0)));
    let f = cmd.force;
    assert!(c.thrust_polygon().violation(f.x, f.y) <= 1e-9, "{f} outside the thrust polygon");
    assert!(cmd.barrier_active && !cmd.faults.any(), "{cmd:?}");
    // the hardest braking the polygon has: no other vertex brakes harder
    let hardest = c.thrust_polygon().vertices().iter().map(|v| v[0]).fold(f64::INFINITY, f64::min);
    assert!((f.x - hardest).abs() < 1e-6, "braking {} vs the polygon's {hardest}", f.x);
    // and in a closed loop the vehicle stops past the barrier's line
    let mut emu = Emulator::new(EmulatorConfig { x0: x, ..Default::default() });
    let mut step = planar_offboard::control::ControlStep::new(&cfg, SolverKind::Exact);
    step.cascade.set_fence(c.fence().copied());
    let mut mem = Default::default();
    let mut x_max = f64::NEG_INFINITY;
    for _ in 0..300 {
        let (cmd, next) = step.run(&mem, &emu.x, 0.01, &RefPoint::still(Vector2::new(7.0, 10.0)), None, true);
        mem = next;
        assert!(step.cascade.thrust_polygon().violation(cmd.force.x, cmd.force.y) <= 1e-9);
        emu.apply(&MavMessage::HIL_ACTUATOR_CONTROLS(planar_sim::ned::actuator_controls(
            cmd.input, &cfg.model, 0, true, true,
        )));
        emu.step();
        x_max = x_max.max(emu.x[0]);
    }
    assert!(x_max > 10.0 - cfg.controller.barrier_margin, "stopped at {x_max}: the barrier held after all?");
}

/// With the same fence but a speed the thrust can stop within the margin,
/// the barrier holds the model and the vehicle stays inside.
#[test]
fn a_barrier_the_thrust_can_meet_holds() {
    let cfg = Config::default();
    let mut step = planar_offboard::control::ControlStep::new(&cfg, SolverKind::Exact);
    step.cascade.set_fence(Some(SafeBox { x: (f64::NEG_INFINITY, 10.0), y: (f64::NEG_INFINITY, f64::INFINITY) }));
    let x0 = State::new(0.0, 10.0, 0.0, 8.0, 0.0, 0.0);
    let mut emu = Emulator::new(EmulatorConfig { x0, ..Default::default() });
    let mut mem = Default::default();
    let mut x_max = f64::NEG_INFINITY;
    let target = RefPoint::still(Vector2::new(40.0, 10.0)); // far outside
    for _ in 0..600 {
        let (cmd, next) = step.run(&mem, &emu.x, 0.01, &target, None, true);
        mem = next;
        emu.apply(&MavMessage::HIL_ACTUATOR_CONTROLS(planar_sim::ned::actuator_controls(
            cmd.input, &cfg.model, 0, true, true,
        )));
        emu.step();
        x_max = x_max.max(emu.x[0]);
    }
    assert!(x_max < 10.0 - 0.5 * cfg.controller.barrier_margin, "flew to {x_max}");
    assert!(emu.x[0] > 10.0 - 3.0 * cfg.controller.barrier_margin, "stopped short: {:?}", emu.x);
    let _ = params::count();
}
