//! `planar-sim`: the planar plant on its own. The MAVLink emulator (`--link`,
//! `--lockstep`, …) is issue 3; today this binary flies the open-loop plant
//! with a constant input, which is how the sign conventions can be checked by
//! hand: `planar-sim --thrust 9.81 --torque 0 --duration 2` hovers.

use planar_sim::model::{External, Held};
use planar_sim::{DormandPrince, Input, PlanarParams, State};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mut thrust = PlanarParams::default().hover_thrust();
    let mut torque = 0.0;
    let mut duration = 1.0;
    let mut i = 1;
    while i < args.len() {
        let val = |i: usize| -> f64 {
            args.get(i + 1).and_then(|v| v.parse().ok()).filter(|v: &f64| v.is_finite()).unwrap_or_else(|| {
                eprintln!("planar-sim: {} needs a finite number", args[i]);
                std::process::exit(2)
            })
        };
        match args[i].as_str() {
            "--thrust" => thrust = val(i),
            "--torque" => torque = val(i),
            "--duration" => duration = val(i),
            "-h" | "--help" => {
                println!("planar-sim [--thrust N] [--torque NM] [--duration S]\n  open-loop flight of the planar plant from rest at (0, 10); prints t,x,y,theta every 0.1 s");
                return;
            }
            other => {
                eprintln!("planar-sim: unknown argument `{other}` (the MAVLink emulator options come with issue 3)");
                std::process::exit(2)
            }
        }
        i += 2;
    }
    let p = PlanarParams::default();
    let held = Held { params: &p, input: Input::new(thrust, torque), external: External::default() };
    let mut x = State::new(0.0, 10.0, 0.0, 0.0, 0.0, 0.0);
    println!("t,x,y,theta");
    let steps = (duration / 0.01).round() as usize;
    for k in 0..=steps {
        if k % 10 == 0 {
            println!("{:.2},{:.6},{:.6},{:.6}", k as f64 * 0.01, x[0], x[1], x[2]);
        }
        x = DormandPrince::step(&held, &x, 0.01);
    }
}
