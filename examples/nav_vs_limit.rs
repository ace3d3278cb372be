//! How good flying from sensors is, against flying from truth and against
//! the physical limit (issue 23, item 4; docs/NAVIGATION.md):
//! `cargo run --release --example nav_vs_limit`. The flights are
//! `planar_offboard::flights`; this prints them as a table,
//! with the steady-state error of the optimal linear estimator on the
//! linearised hover for these sensors (`control::nav::hover_position_limit`),
//! the floor a position RMS is measured against.

use planar_offboard::analysis::nav_bench::{planar_sim_limit, planar_sim_noise};
use planar_offboard::flights::{fly, Flight, From};

fn main() {
    let noise = planar_sim_noise();
    let lim = planar_sim_limit();
    let limit = lim.x_rms_now.hypot(lim.y_rms_now);
    println!("the optimal linear estimator at hover, these sensors: x {:.2} mm, y {:.2} mm at now (|p| {:.2} mm); at the fused horizon x {:.2} mm, y {:.2} mm",
        lim.x_rms_now * 1e3, lim.y_rms_now * 1e3, limit * 1e3, lim.x_rms * 1e3, lim.y_rms * 1e3);
    println!(
        "{:<7} {:<8} {:>4} {:>14} {:>14} {:>13} {:>11} {:>10} {:>10}",
        "flight", "from", "seed", "pos RMS (mm)", "est RMS (mm)", "est x/y (mm)", "× limit", "M std", "M p-p"
    );
    for flight in [Flight::Hover, Flight::Step, Flight::Circle] {
        for from in [From::Truth, From::Sensors, From::Tuned] {
            for seed in [1u64, 2, 3] {
                let name = match flight {
                    Flight::Hover => "hover",
                    Flight::Step => "p2p",
                    Flight::Circle => "circle",
                };
                let fly_from = from;
                let from = match from {
                    From::Truth => "truth",
                    From::Sensors => "sensors",
                    From::Tuned => "tuned",
                };
                match fly(fly_from, flight, seed, &noise) {
                    Some(s) => println!(
                        "{name:<7} {from:<8} {seed:>4} {:>14.1} {:>14.1} {:>13} {:>11.2} {:>10.3} {:>10.3}",
                        s.pos_rms * 1e3,
                        s.est_rms * 1e3,
                        format!("{:.1}/{:.1}", s.est_xy.0 * 1e3, s.est_xy.1 * 1e3),
                        s.pos_rms / limit,
                        s.torque_std,
                        s.torque_pp
                    ),
                    None => println!("{name:<7} {from:<8} {seed:>4} did not get to fly"),
                }
            }
        }
    }
}
