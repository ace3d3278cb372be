//! Output of the experiments: CSV, PNG plots and metric tables.

use super::experiment::{Metrics, Outcome, Run, Scenario};
use nalgebra::Vector2;
use plotters::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};

pub const CSV_HEADER: &str =
    "t,x,y,theta,vx,vy,omega,F,M,u1,u2,x_ref,y_ref,theta_c,omega_c,V_pos,V_att,slack,fx,fy,dist_x,dist_y";

/// Write one run as CSV (SI units, radians).
pub fn write_csv(run: &Run, path: &Path) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "{CSV_HEADER}")?;
    for s in &run.samples {
        let x = &s.x;
        let c = &s.cmd;
        writeln!(
            w,
            "{:.4},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.6e},{:.6e},{:.6e},{:.9},{:.9},{:.9},{:.9}",
            s.t, x[0], x[1], x[2], x[3], x[4], x[5],
            c.input.thrust, c.input.torque, c.rotors.u1, c.rotors.u2,
            s.reference.p.x, s.reference.p.y, c.attitude_c.theta, c.attitude_c.omega,
            c.v_pos, c.v_att, c.slack, c.force.x, c.force.y, c.disturbance.x, c.disturbance.y
        )?;
    }
    w.flush()
}

/// Rows of (name, value, unit) for the table.
pub fn metric_rows(m: &Metrics) -> Vec<(&'static str, String, &'static str)> {
    let f = |v: f64| {
        if v.is_nan() {
            "never".to_string()
        } else {
            format!("{v:.6}")
        }
    };
    let mut rows = vec![
        ("final position error", f(m.final_position_error_m), "m"),
        ("settle time (0.1 m)", f(m.settle_time_0p1m_s), "s"),
        ("max |theta|", f(m.max_abs_theta_rad), "rad"),
        ("theta p-p, last 3 s", f(m.theta_pp_last3s_rad), "rad"),
        ("torque p-p, last 3 s", f(m.torque_pp_last3s_nm), "N·m"),
        ("thrust min", f(m.thrust_min_n), "N"),
        ("thrust max", f(m.thrust_max_n), "N"),
        ("max |torque|", f(m.torque_max_abs_nm), "N·m"),
        ("control energy ∫F²+M² dt", f(m.control_energy), "N²·s"),
        ("max slack", f(m.slack_max), ""),
        ("QP fallbacks", m.qp_fallbacks.to_string(), "steps"),
        ("tilt/floor limited", m.tilt_limited_steps.to_string(), "steps"),
    ];
    // the scenario's own rows, where it has them
    let optional: [(&'static str, Option<String>, &'static str); 14] = [
        ("RMS tracking error after lap 1", m.rms_tracking_error_m.map(f), "m"),
        ("max tracking error after lap 1", m.max_tracking_error_m.map(f), "m"),
        ("torque p-p, last lap", m.torque_pp_last_lap_nm.map(f), "N·m"),
        ("torque std, last lap", m.torque_std_last_lap_nm.map(f), "N·m"),
        ("distance decay rate of the two runs", m.convergence_rate_per_s.map(f), "1/s"),
        ("second run final error", m.second_run_final_error_m.map(f), "m"),
        ("second run within 0.1 m after", m.second_run_settle_time_0p1m_s.map(f), "s"),
        ("second run max |theta|", m.second_run_max_abs_theta_rad.map(f), "rad"),
        ("second run steps at a thrust limit", m.second_run_tilt_limited_steps.map(|v| v.to_string()), ""),
        ("second run QP fallbacks", m.second_run_qp_fallbacks.map(|v| v.to_string()), ""),
        ("p2p: least distance inside the fence", m.fence_min_distance_m.map(f), "m"),
        ("p2p: steps a barrier shaped the force", m.fence_barrier_steps.map(|v| v.to_string()), ""),
        ("circle: least distance inside the fence", m.circle_fence_min_distance_m.map(f), "m"),
        ("circle: steps a barrier shaped the force", m.circle_fence_barrier_steps.map(|v| v.to_string()), ""),
    ];
    rows.extend(optional.into_iter().filter_map(|(name, v, unit)| v.map(|v| (name, v, unit))));
    rows
}

pub fn table(m: &Metrics) -> String {
    let rows = metric_rows(m);
    let w = rows.iter().map(|r| r.0.chars().count()).max().unwrap_or(10);
    let mut s =
        format!("{} ({} solver{})\n", m.scenario, m.solver, if m.paper { ", paper's literal choices" } else { "" });
    for (name, val, unit) in rows {
        let pad = w - name.chars().count();
        s.push_str(&format!("  {name}{}  {val:>14} {unit}\n", " ".repeat(pad)));
    }
    s
}

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

fn ensure_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

type PlotResult<T> = Result<T, Box<dyn std::error::Error>>;

/// A series: label, colour, points.
pub struct Series<'a> {
    pub label: &'a str,
    pub color: RGBColor,
    pub points: Vec<(f64, f64)>,
}

type Line<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

/// A panel of a quantity and what it follows (reference, command).
fn followed<'a>(axis: &'a str, a: Line<'a>, b: Line<'a>) -> (&'a str, bool, Vec<Series<'a>>) {
    let s = |(label, color, points): Line<'a>| Series { label, color, points };
    (axis, false, vec![s(a), s(b)])
}

fn bounds(series: &[Series], log_y: bool) -> (f64, f64, f64, f64) {
    let mut b = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for &(x, y) in &s.points {
            if !x.is_finite() || !y.is_finite() || (log_y && y <= 0.0) {
                continue;
            }
            b = (b.0.min(x), b.1.max(x), b.2.min(y), b.3.max(y));
        }
    }
    if !b.0.is_finite() {
        return (0.0, 1.0, if log_y { 1e-12 } else { 0.0 }, 1.0);
    }
    if b.1 - b.0 < 1e-12 {
        b.1 = b.0 + 1.0;
    }
    if log_y {
        b.2 = b.2.max(1e-16);
        if b.3 / b.2 < 10.0 {
            b.3 = b.2 * 10.0;
        }
    } else {
        let pad = ((b.3 - b.2) * 0.05).max(1e-9);
        b.2 -= pad;
        b.3 += pad;
    }
    b
}

/// The series as lines with a legend, the points `keep` keeps (a log axis
/// cannot show y ≤ 0).
fn draw_lines<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    series: &[Series],
    keep: impl Fn(&(f64, f64)) -> bool,
) -> PlotResult<()>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    for s in series {
        let c = s.color;
        chart
            .draw_series(LineSeries::new(s.points.iter().cloned().filter(|p| keep(p)), c.stroke_width(2)))?
            .label(s.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()?;
    Ok(())
}

/// Draw panels stacked vertically (each with its own y axis) into one PNG.
pub fn plot_panels(
    path: &Path,
    title: &str,
    x_label: &str,
    panels: &[(&str, bool, Vec<Series>)],
    equal_axes: bool,
) -> PlotResult<()> {
    ensure_font();
    let h = if equal_axes { 800 } else { 260 * panels.len() as u32 + 60 };
    let root = BitMapBackend::new(path, (1000, h)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 24))?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, (ylabel, log_y, series)) in areas.iter().zip(panels) {
        let (x0, x1, mut y0, mut y1) = bounds(series, *log_y);
        let (mut x0, mut x1) = (x0, x1);
        if equal_axes {
            let span = (x1 - x0).max(y1 - y0) * 1.05;
            let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
            x0 = cx - span / 2.0;
            x1 = cx + span / 2.0;
            y0 = cy - span / 2.0;
            y1 = cy + span / 2.0;
        }
        let mut b = ChartBuilder::on(area);
        b.margin(10).x_label_area_size(40).y_label_area_size(80);
        if *log_y {
            let mut chart = b.build_cartesian_2d(x0..x1, (y0..y1).log_scale())?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(*ylabel)
                .y_label_formatter(&|v| format!("{v:.0e}"))
                .label_style(("sans-serif", 14))
                .draw()?;
            draw_lines(&mut chart, series, |p| p.1 > 0.0 && p.1.is_finite())?;
        } else {
            let mut chart = b.build_cartesian_2d(x0..x1, y0..y1)?;
            chart
                .configure_mesh()
                .x_desc(if equal_axes { "x (m)" } else { x_label })
                .y_desc(*ylabel)
                .label_style(("sans-serif", 14))
                .draw()?;
            draw_lines(&mut chart, series, |p| p.1.is_finite())?;
        }
    }
    root.present()?;
    Ok(())
}

/// A flight as a person looks at it afterwards: the path flown (over a
/// reference, if any) on equal axes at the top, and below it, against
/// plant time, each of `panels` (tracking error, thrust, torque, …) and a
/// lane of the flight mode (`modes`: the mode from each time on, by name).
pub fn flight_png(
    path: &Path,
    title: &str,
    flown: &[Series],
    panels: &[(&str, Vec<Series>)],
    modes: &[(f64, &str)],
) -> PlotResult<()> {
    ensure_font();
    let (top, lane, mode_lane) = (560u32, 200u32, 150u32);
    let h = 40 + top + lane * panels.len() as u32 + mode_lane;
    let root = BitMapBackend::new(path, (1000, h)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let (path_area, rest) = root.split_vertically(top);
    // the path, equal axes
    let (x0, x1, y0, y1) = bounds(flown, false);
    let span = (x1 - x0).max(y1 - y0) * 1.05;
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let mut chart = ChartBuilder::on(&path_area)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(120)
        .build_cartesian_2d(cx - span * 0.9..cx + span * 0.9, cy - span / 2.0..cy + span / 2.0)?;
    chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").label_style(("sans-serif", 14)).draw()?;
    draw_lines(&mut chart, flown, |p| p.1.is_finite())?;
    // time panels share the time axis
    let t_end = panels
        .iter()
        .flat_map(|(_, ss)| ss.iter().flat_map(|s| s.points.iter().map(|p| p.0)))
        .fold(0.0f64, f64::max)
        .max(1e-3);
    let mut area = rest;
    for (ylabel, series) in panels {
        let (a, b) = area.split_vertically(lane);
        let (_, _, y0, y1) = bounds(series, false);
        let mut chart = ChartBuilder::on(&a)
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(120)
            .build_cartesian_2d(0.0..t_end, y0..y1)?;
        chart.configure_mesh().y_desc(*ylabel).label_style(("sans-serif", 13)).draw()?;
        draw_lines(&mut chart, series, |p| p.1.is_finite())?;
        area = b;
    }
    // the mode lane: a step line over the modes seen, named on its axis
    let mut names: Vec<&str> = Vec::new();
    for (_, m) in modes {
        if !names.contains(m) {
            names.push(m);
        }
    }
    let level = |m: &str| names.iter().position(|n| *n == m).unwrap_or(0) as f64;
    let mut steps = Vec::new();
    for (k, (t, m)) in modes.iter().enumerate() {
        let end = modes.get(k + 1).map_or(t_end, |n| n.0);
        steps.push((*t, level(m)));
        steps.push((end, level(m)));
    }
    let n = names.len().max(1) as f64;
    let mut chart = ChartBuilder::on(&area)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(120)
        .build_cartesian_2d(0.0..t_end, -0.5..n - 0.5)?;
    chart
        .configure_mesh()
        .x_desc("plant time (s)")
        .y_labels(names.len().max(1))
        .y_label_formatter(&|v| {
            let k = v.round();
            if (v - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < names.len() {
                names[k as usize].to_string()
            } else {
                String::new()
            }
        })
        .label_style(("sans-serif", 13))
        .draw()?;
    chart.draw_series(LineSeries::new(steps, BLACK.stroke_width(2)))?;
    root.present()?;
    Ok(())
}

const BLUE_: RGBColor = RGBColor(31, 119, 180);
const ORANGE_: RGBColor = RGBColor(255, 127, 14);
const GREEN_: RGBColor = RGBColor(44, 160, 44);
const RED_: RGBColor = RGBColor(214, 39, 40);

fn col(run: &Run, f: impl Fn(&super::sim::Sample) -> f64) -> Vec<(f64, f64)> {
    run.samples.iter().map(|s| (s.t, f(s))).collect()
}

/// `experiment fence`: each run's path with its fence drawn, and h(p) (the
/// distance inside the fence) with the barrier row's activity over time.
fn fence_plots(outcome: &Outcome, dir: &Path) -> PlotResult<Vec<PathBuf>> {
    use super::experiment::{CIRCLE_FENCE, P2P_FENCE};
    let mut files = Vec::new();
    for (run, fence) in outcome.runs.iter().zip([P2P_FENCE, CIRCLE_FENCE]) {
        let ys = run.samples.iter().map(|s| s.x[1]).chain(run.samples.iter().map(|s| s.reference.p.y));
        let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| (a.min(y), b.max(y)));
        let wall = vec![(fence.x.1, lo - 1.0), (fence.x.1, hi + 1.0)];
        let p = dir.join(format!("{}_path.png", run.label));
        let series = vec![
            Series {
                label: "reference",
                color: BLACK,
                points: run.samples.iter().map(|s| (s.reference.p.x, s.reference.p.y)).collect(),
            },
            Series { label: "vehicle", color: BLUE_, points: run.samples.iter().map(|s| (s.x[0], s.x[1])).collect() },
            Series { label: "fence", color: RED_, points: wall },
        ];
        plot_panels(
            &p,
            &format!("{}: path and fence (x ≤ {} m)", run.label, fence.x.1),
            "x (m)",
            &[("y (m)", false, series)],
            true,
        )?;
        files.push(p);
        let p = dir.join(format!("{}_barrier.png", run.label));
        let h = col(run, |s| fence.depth(Vector2::new(s.x[0], s.x[1])));
        let margin: Vec<(f64, f64)> = h.iter().map(|&(t, _)| (t, 0.0)).collect();
        plot_panels(
            &p,
            &format!("{}: distance inside the fence and the barrier row", run.label),
            "t (s)",
            &[
                (
                    "h (m)",
                    false,
                    vec![
                        Series { label: "distance inside the fence", color: BLUE_, points: h },
                        Series { label: "fence", color: RED_, points: margin },
                    ],
                ),
                (
                    "barrier row",
                    false,
                    vec![Series {
                        label: "active (1) / slack (0)",
                        color: ORANGE_,
                        points: col(run, |s| if s.cmd.barrier_active { 1.0 } else { 0.0 }),
                    }],
                ),
            ],
            false,
        )?;
        files.push(p);
    }
    Ok(files)
}

/// Write the CSV files and the PNG figures of an outcome into `dir`;
/// returns the files written.
pub fn write_all(outcome: &Outcome, dir: &Path) -> PlotResult<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let mut files = Vec::new();
    let single = outcome.runs.len() == 1;
    for run in &outcome.runs {
        let p = if single { dir.join("trajectory.csv") } else { dir.join(format!("trajectory_{}.csv", run.label)) };
        write_csv(run, &p)?;
        files.push(p);
    }
    let scen = format!("{:?}", outcome.scenario).to_lowercase();
    let r0 = &outcome.runs[0];
    // Path.
    let mut path_series = vec![Series {
        label: "reference",
        color: BLACK,
        points: r0.samples.iter().map(|s| (s.reference.p.x, s.reference.p.y)).collect(),
    }];
    let colors = [BLUE_, ORANGE_];
    for (i, run) in outcome.runs.iter().enumerate() {
        path_series.push(Series {
            label: &run.label,
            color: colors[i % 2],
            points: run.samples.iter().map(|s| (s.x[0], s.x[1])).collect(),
        });
    }
    let p = dir.join("path.png");
    plot_panels(&p, &format!("{scen}: path in the vertical plane"), "x (m)", &[("y (m)", false, path_series)], true)?;
    files.push(p);
    // States.
    let p = dir.join("states.png");
    plot_panels(
        &p,
        &format!("{scen}: states ({})", r0.label),
        "t (s)",
        &[
            followed("x (m)", ("x", BLUE_, col(r0, |s| s.x[0])), ("x_ref", BLACK, col(r0, |s| s.reference.p.x))),
            followed("y (m)", ("y", BLUE_, col(r0, |s| s.x[1])), ("y_ref", BLACK, col(r0, |s| s.reference.p.y))),
            followed(
                "theta (rad)",
                ("theta", BLUE_, col(r0, |s| s.x[2])),
                ("theta_c", RED_, col(r0, |s| s.cmd.attitude_c.theta)),
            ),
        ],
        false,
    )?;
    files.push(p);
    // Inputs.
    let p = dir.join("inputs.png");
    plot_panels(
        &p,
        &format!("{scen}: inputs ({})", r0.label),
        "t (s)",
        &[
            followed(
                "F (N)",
                ("F", BLUE_, col(r0, |s| s.cmd.input.thrust)),
                ("F_c", RED_, col(r0, |s| s.cmd.thrust_c)),
            ),
            ("M (N·m)", false, vec![Series { label: "M", color: GREEN_, points: col(r0, |s| s.cmd.input.torque) }]),
        ],
        false,
    )?;
    files.push(p);
    // Lyapunov functions.
    let p = dir.join("clf.png");
    plot_panels(
        &p,
        &format!("{scen}: CLF values ({})", r0.label),
        "t (s)",
        &[
            ("V_pos", true, vec![Series { label: "V_pos", color: BLUE_, points: col(r0, |s| s.cmd.v_pos) }]),
            ("V_att", true, vec![Series { label: "V_att", color: ORANGE_, points: col(r0, |s| s.cmd.v_att) }]),
        ],
        false,
    )?;
    files.push(p);
    if outcome.scenario == Scenario::Fence {
        files.extend(fence_plots(outcome, dir)?);
    }
    if outcome.scenario == Scenario::Converge {
        let p = dir.join("distance.png");
        plot_panels(
            &p,
            "converge: distance between the runs from (0,0) and (5,5)",
            "t (s)",
            &[(
                "|x_a − x_b| (state norm)",
                true,
                vec![Series { label: "distance", color: RED_, points: outcome.distance.clone() }],
            )],
            false,
        )?;
        files.push(p);
    }
    Ok(files)
}

/// A histogram of `values` (finite ones) in `bins` equal bins, as a PNG.
pub fn histogram_png(path: &Path, title: &str, x_label: &str, values: &[f64], bins: usize) -> PlotResult<()> {
    ensure_font();
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    let (lo, hi) = if v.is_empty() {
        (0.0, 1.0)
    } else if hi > lo {
        (lo, hi)
    } else {
        (lo - 0.5, lo + 0.5)
    };
    let bins = bins.max(1);
    let w = (hi - lo) / bins as f64;
    let mut counts = vec![0usize; bins];
    for x in &v {
        counts[(((x - lo) / w) as usize).min(bins - 1)] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 1.05;
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(lo..hi, 0.0..top)?;
    chart.configure_mesh().x_desc(x_label).y_desc("flights").label_style(("sans-serif", 14)).draw()?;
    chart.draw_series(counts.iter().enumerate().map(|(i, &c)| {
        let x0 = lo + i as f64 * w;
        Rectangle::new([(x0, 0.0), (x0 + w, c as f64)], BLUE_.filled())
    }))?;
    root.present()?;
    Ok(())
}

/// The Monte Carlo's files in `dir`: flights.csv (one row per flight) and
/// histograms of settle time (successes) and peak tilt (all flights).
pub fn write_montecarlo(flights: &[super::montecarlo::Flight], dir: &Path) -> PlotResult<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let csv = dir.join("flights.csv");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&csv)?);
    writeln!(
        f,
        "index,x0,y0,theta0,vx0,vy0,omega0,mass_factor,inertia_factor,delay,motor_tau,wind_x,wind_y,noise,failure,settle_time,peak_tilt,final_error,lowest,fallbacks"
    )?;
    for fl in flights {
        let c = &fl.case;
        let s = c.start;
        let why = fl.failure.map_or("", |w| w.name());
        writeln!(
            f,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            c.index,
            s[0],
            s[1],
            s[2],
            s[3],
            s[4],
            s[5],
            c.mass_factor,
            c.inertia_factor,
            c.delay,
            c.motor_tau,
            c.wind[0],
            c.wind[1],
            c.noise as u8,
            why,
            fl.settle_time,
            fl.peak_tilt,
            fl.final_error,
            fl.lowest,
            fl.fallbacks
        )?;
    }
    f.flush()?;
    let mut files = vec![csv];
    files.extend(montecarlo_plots(flights, dir)?);
    Ok(files)
}

/// The Monte Carlo's histograms in `dir`: settle time (successes) and peak
/// tilt (all flights); `montecarlo report` draws them from a merged file.
pub fn montecarlo_plots(flights: &[super::montecarlo::Flight], dir: &Path) -> PlotResult<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let settle = dir.join("settle_time.png");
    let ok: Vec<f64> = flights.iter().filter(|f| f.failure.is_none()).map(|f| f.settle_time).collect();
    histogram_png(&settle, "Settle time (within 0.1 m for good), successful flights", "s", &ok, 40)?;
    let tilt = dir.join("peak_tilt.png");
    let tilts: Vec<f64> = flights.iter().map(|f| f.peak_tilt.to_degrees()).collect();
    histogram_png(&tilt, "Peak tilt, all flights", "degrees", &tilts, 40)?;
    Ok(vec![settle, tilt])
}

/// A rate as a person reads it: 0.99720, 2.800e-3, 1.230e-5.
fn sci(v: f64) -> String {
    if v == 0.0 || v == 1.0 || v.is_nan() {
        format!("{v}")
    } else if v >= 0.01 {
        format!("{v:.5}")
    } else {
        format!("{v:.3e}")
    }
}

/// The Monte Carlo summary as a table a person reads.
pub fn montecarlo_table(s: &super::montecarlo::Summary) -> String {
    let mut out = String::new();
    let p = |v: [f64; 4], scale: f64| {
        format!("{:.2} / {:.2} / {:.2} / {:.2}", v[0] * scale, v[1] * scale, v[2] * scale, v[3] * scale)
    };
    out += &format!(
        "flights            {}  (seed {})\nsuccess            {} ({:.2} %; {:.2} % of the {} that could succeed)\nfailed: ground     {} ({} no vehicle could avoid)\nfailed: inputs     {}\nfailed: not there  {}\n",
        s.n,
        s.seed,
        s.successes,
        100.0 * s.success_rate,
        100.0 * s.success_rate_possible,
        s.n - s.failures_ground_unavoidable,
        s.failures_ground,
        s.failures_ground_unavoidable,
        s.failures_input_limit,
        s.failures_not_settled
    );
    out += &format!("settle time (s)    p50 / p90 / p99 / max  {}\n", p(s.settle_time_percentiles_s, 1.0));
    out += &format!(
        "peak tilt (deg)    p50 / p90 / p99 / max  {}\n",
        p(s.peak_tilt_percentiles_rad, 180.0 / std::f64::consts::PI)
    );
    out += &format!("QP fallbacks       {}\n", s.fallbacks);
    let ci = &s.ci95;
    let r = |name: &str, r: &super::interval::Rate| {
        format!("  {name:<24} {:>9} / {:<9} {:<10} [{}, {}]\n", r.k, r.n, sci(r.rate), sci(r.lower), sci(r.upper))
    };
    out += "95 % intervals (Clopper-Pearson)       k / n         rate       [lower, upper]\n";
    out += &r("success", &ci.success);
    out += &r("success of the possible", &ci.success_possible);
    out += &r("ground", &ci.ground);
    out += &r("ground, avoidable", &ci.ground_avoidable);
    out += &r("inputs", &ci.input_limit);
    out += &r("not there", &ci.not_settled);
    if !s.worst.is_empty() {
        out += "worst failures (index: why; start x y θ vx vy ω; mass, inertia, delay, lag, wind, noise; final error, lowest)\n";
        for f in s.worst.iter().take(10) {
            let c = &f.case;
            let st = c.start;
            out += &format!(
                "  {}: {}; ({:.1} {:.1} {:.2} {:.1} {:.1} {:.1}); m×{:.2} J×{:.2} {:.0} ms {:.0} ms ({:.2},{:.2}) N {}; {:.3} m, {:.2} m\n",
                c.index,
                f.failure.map_or("ok", |w| w.name()),
                st[0],
                st[1],
                st[2],
                st[3],
                st[4],
                st[5],
                c.mass_factor,
                c.inertia_factor,
                c.delay * 1e3,
                c.motor_tau * 1e3,
                c.wind[0],
                c.wind[1],
                if c.noise { "noise" } else { "clean" },
                f.final_error,
                f.lowest
            );
        }
    }
    out
}
