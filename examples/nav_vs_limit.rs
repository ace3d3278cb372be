//! How good flying from sensors is, against flying from truth and against
//! the physical limit (issue 23, item 4; docs/NAVIGATION.md):
//! `cargo run --release --example nav_vs_limit [-- --seeds N] [--gains K E [A]]`.
//! The flights are `planar_offboard::flights`; this prints them as a
//! table, with the steady-state error of the optimal linear estimator on
//! the linearised hover for these sensors
//! (`control::nav::hover_position_limit`), the floor a position RMS is
//! measured against, and per flight and tuning the spread over the seeds.
//! `--seeds N` flies seeds 1..=N (default 3); `--flights hover,p2p,circle`
//! and `--from truth,sensors,tuned` pick what is flown (all by default); `--gains K E` multiplies the
//! position loop's rates (c and √k₁ by K), η₁ by E and the attitude
//! loop's rates (√k₂ and η₂) by A on top of the vehicle's own (the gain
//! margin to the limit cycle, docs/NAVIGATION.md).

use clap::Parser;
use planar_offboard::analysis::nav_bench::{planar_sim_limit, planar_sim_noise};
use planar_offboard::flights::{fly_with, Flight, From};

#[derive(Parser)]
struct Args {
    /// Fly seeds 1..=N.
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// K E [A]: the position rates × K, η₁ × E, the attitude rates × A.
    #[arg(long, num_args = 2..=3, value_names = ["K", "E", "A"])]
    gains: Vec<f64>,
    /// Only these flights (hover, p2p, circle); all when absent.
    #[arg(long, value_delimiter = ',')]
    flights: Vec<String>,
    /// Only these ways to fly (truth, sensors, tuned); all when absent.
    #[arg(long, value_delimiter = ',')]
    from: Vec<String>,
}

fn main() {
    let args = Args::parse();
    let seeds = args.seeds;
    let g = |i: usize| args.gains.get(i).copied().unwrap_or(1.0);
    let (gk, ge, ga) = (g(0), g(1), g(2));
    let noise = planar_sim_noise();
    let lim = planar_sim_limit();
    let limit = lim.x_rms_now.hypot(lim.y_rms_now);
    println!("the optimal linear estimator at hover, these sensors: x {:.2} mm, y {:.2} mm at now (|p| {:.2} mm); at the fused horizon x {:.2} mm, y {:.2} mm",
        lim.x_rms_now * 1e3, lim.y_rms_now * 1e3, limit * 1e3, lim.x_rms * 1e3, lim.y_rms * 1e3);
    if (gk, ge, ga) != (1.0, 1.0, 1.0) {
        println!("position loop rates × {gk}, η₁ × {ge}, attitude rates × {ga}");
    }
    println!(
        "{:<7} {:<8} {:>4} {:>14} {:>13} {:>14} {:>13} {:>13} {:>9} {:>8} {:>8}",
        "flight",
        "from",
        "seed",
        "pos RMS (mm)",
        "pos x/y (mm)",
        "est RMS (mm)",
        "est x/y (mm)",
        "p̂−r x/y (mm)",
        "× limit",
        "M std",
        "M p-p"
    );
    let mut summary = Vec::new();
    for flight in [Flight::Hover, Flight::Step, Flight::Circle] {
        for from in [From::Truth, From::Sensors, From::Tuned] {
            let name = match flight {
                Flight::Hover => "hover",
                Flight::Step => "p2p",
                Flight::Circle => "circle",
            };
            let label = match from {
                From::Truth => "truth",
                From::Sensors => "sensors",
                From::Tuned => "tuned",
            };
            let wanted = |list: &[String], x: &str| list.is_empty() || list.iter().any(|w| w == x);
            if !wanted(&args.flights, name) || !wanted(&args.from, label) {
                continue;
            }
            let (mut ratios, mut pp) = (Vec::new(), Vec::new());
            for seed in 1..=seeds {
                let s = fly_with(from, flight, seed, &noise, |c| {
                    c.controller.k1 *= gk * gk;
                    c.controller.c *= gk;
                    c.controller.eta1 *= ge;
                    c.controller.k2 *= ga * ga;
                    c.controller.eta2 *= ga;
                });
                match s {
                    Some(s) => {
                        println!(
                            "{name:<7} {label:<8} {seed:>4} {:>14.1} {:>13} {:>14.1} {:>13} {:>13} {:>9.2} {:>8.3} {:>8.3}",
                            s.pos_rms * 1e3,
                            format!("{:.1}/{:.1}", s.pos_xy.0 * 1e3, s.pos_xy.1 * 1e3),
                            s.est_rms * 1e3,
                            format!("{:.1}/{:.1}", s.est_xy.0 * 1e3, s.est_xy.1 * 1e3),
                            format!("{:.1}/{:.1}", s.ctl_xy.0 * 1e3, s.ctl_xy.1 * 1e3),
                            s.pos_rms / limit,
                            s.torque_std,
                            s.torque_pp
                        );
                        ratios.push(s.pos_rms / limit);
                        pp.push(s.torque_pp);
                    }
                    None => println!("{name:<7} {label:<8} {seed:>4} did not get to fly"),
                }
            }
            summary.push((name, label, ratios, pp));
        }
    }
    println!(
        "\n{:<7} {:<8} {:>8} {:>22} {:>10} {:>20} {:>14}",
        "flight", "from", "flown", "× limit min/med/max", "mean", "pooled (≈95 %)", "M p-p max"
    );
    for (name, label, mut r, pp) in summary {
        if r.is_empty() {
            println!("{name:<7} {label:<8} {:>8}", "0");
            continue;
        }
        r.sort_by(|a, b| a.total_cmp(b));
        let med = if r.len() % 2 == 1 { r[r.len() / 2] } else { 0.5 * (r[r.len() / 2 - 1] + r[r.len() / 2]) };
        // the RMS over all the seeds' scored spans (equal lengths), and an
        // interval from the spread of the seeds' mean squares
        let n = r.len() as f64;
        let ms = r.iter().map(|x| x * x).sum::<f64>() / n;
        let sd = (r.iter().map(|x| (x * x - ms).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
        let half = 2.0 * sd / n.sqrt();
        println!(
            "{name:<7} {label:<8} {:>8} {:>22} {:>10.3} {:>20} {:>14.2}",
            format!("{}/{}", r.len(), seeds),
            format!("{:.2}/{:.2}/{:.2}", r[0], med, r[r.len() - 1]),
            r.iter().sum::<f64>() / n,
            format!("{:.3} ({:.2}–{:.2})", ms.sqrt(), (ms - half).max(0.0).sqrt(), (ms + half).sqrt()),
            pp.iter().fold(0.0f64, |a, &b| a.max(b))
        );
    }
}
