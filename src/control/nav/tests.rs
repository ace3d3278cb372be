//! Simulation tests of the navigation filter (seeded, deterministic).
//!
//! The truth is a flat trajectory evaluated exactly at every IMU time: the
//! position and its derivatives up to jerk give the thrust vector
//! `T = m(a + [0, g]) − d`, the pitch `θ = atan2(T_x, T_y)`, the thrust
//! `F = |T|` and the pitch rate from `Ṫ = m j`; the IMU reads
//! `px4sim::specific_force` of the mean acceleration over the interval
//! ending at its time (the velocity's change over it, as a simulator's
//! physics step gives it and PX4's delta velocity is) at the pitch then,
//! and `q = −θ̇` then, plus noise and random-walk biases.
//! GNSS is the truth one delay ago plus white noise, stamped when it
//! arrives; the baro is the height plus a drift plus noise.

use super::filter::{NavFilter, NavInit, NavParams, NavReject, PrearmError, Source};
use super::limit::{hover_position_limit, Rates, SensorNoise};
use super::{flags, GnssFix, ImuSample};
use crate::control::clf::wrap_angle;
use nalgebra::Vector2;
use planar_sim::px4sim::specific_force;
use planar_sim::State;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const M: f64 = 1.0;
const G: f64 = 9.81;
const IMU_US: u64 = 4_000;

/// Position, velocity, acceleration and jerk at time t (s).
type Traj = fn(f64) -> [[f64; 2]; 4];

fn hover(_t: f64) -> [[f64; 2]; 4] {
    [[0.0, 10.0], [0.0; 2], [0.0; 2], [0.0; 2]]
}

/// A 5 m quintic step in x from 20 s over 3 s.
fn step(t: f64) -> [[f64; 2]; 4] {
    let (t0, dur, a) = (20.0, 3.0, 5.0);
    let s = ((t - t0) / dur).clamp(0.0, 1.0);
    let inside = t > t0 && t < t0 + dur;
    let d = |v: f64| if inside { v } else { 0.0 };
    let p = a * (10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5));
    let v = d(a / dur * (30.0 * s * s - 60.0 * s.powi(3) + 30.0 * s.powi(4)));
    let acc = d(a / dur.powi(2) * (60.0 * s - 180.0 * s * s + 120.0 * s.powi(3)));
    let j = d(a / dur.powi(3) * (60.0 - 360.0 * s + 360.0 * s * s));
    [[p, 10.0], [v, 0.0], [acc, 0.0], [j, 0.0]]
}

/// A vertical circle of radius 5 m at 0.5 rad/s about (0, 10).
fn circle(t: f64) -> [[f64; 2]; 4] {
    let (r, w) = (5.0, 0.5);
    let (s, c) = (w * t).sin_cos();
    [
        [r * c, 10.0 + r * s],
        [-r * w * s, r * w * c],
        [-r * w * w * c, -r * w * w * s],
        [r * w.powi(3) * s, -r * w.powi(3) * c],
    ]
}

/// The truth at t: state, planar acceleration, thrust.
fn truth(traj: Traj, t: f64, d: [f64; 2]) -> (State, [f64; 2], f64) {
    let [p, v, a, j] = traj(t);
    let tx = M * a[0] - d[0];
    let ty = M * (a[1] + G) - d[1];
    let (dtx, dty) = (M * j[0], M * j[1]);
    let th = tx.atan2(ty);
    let n2 = tx * tx + ty * ty;
    let rate = (ty * dtx - tx * dty) / n2;
    (State::new(p[0], p[1], th, v[0], v[1], rate), a, n2.sqrt())
}

struct Sim {
    rng: ChaCha8Rng,
    noise: SensorNoise,
    traj: Traj,
    d: [f64; 2],
    ba: [f64; 2],
    bq: f64,
    drift: f64,
    gnss_delay_us: u64,
    gnss_every: u64,
    baro_every: u64,
    k: u64,
    /// Applied (F, M) given to the filter.
    applied: bool,
    /// GNSS off between these times (µs), and a jump in x (m) from a time.
    outage: (u64, u64),
    jump: (u64, f64),
    jitter_us: u64,
    /// The previous IMU time (µs), for the interval's mean acceleration.
    prev_us: Option<u64>,
    /// The GNSS position's Gauss–Markov error (x, height; m), when the
    /// noise has one.
    gm: [f64; 2],
}

impl Sim {
    fn new(seed: u64, noise: SensorNoise, traj: Traj) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise,
            traj,
            d: [0.0; 2],
            ba: [0.05, -0.08],
            bq: 0.01,
            drift: 0.0,
            gnss_delay_us: 120_000,
            gnss_every: 25,
            baro_every: 5,
            k: 0,
            applied: false,
            outage: (u64::MAX, u64::MAX),
            jump: (u64::MAX, 0.0),
            jitter_us: 0,
            prev_us: None,
            gm: [0.0; 2],
        }
    }

    fn n(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    /// The k-th IMU time: regular, or off by up to ± `jitter_us` (a fixed
    /// scramble of k, so the test stays deterministic).
    fn t_usec(&self) -> u64 {
        let j = self.jitter_us;
        let off = if j == 0 { 0 } else { (self.k.wrapping_mul(2_654_435_761) % (2 * j + 1)) as i64 - j as i64 };
        ((1_000_000 + self.k * IMU_US) as i64 + off) as u64
    }

    /// One IMU period: advances the biases, feeds the filter its IMU sample
    /// and whatever GNSS and baro are due; the truth now.
    fn tick(&mut self, f: &mut NavFilter) -> State {
        let dt = IMU_US as f64 * 1e-6;
        let rate = 1.0 / dt;
        let n = self.noise;
        self.ba[0] += n.accel_bias * dt.sqrt() * self.n();
        self.ba[1] += n.accel_bias * dt.sqrt() * self.n();
        self.bq += n.gyro_bias * dt.sqrt() * self.n();
        self.drift += n.baro_drift * dt.sqrt() * self.n();
        if n.gnss_gm_tau > 0.0 {
            let phi = (-dt / n.gnss_gm_tau).exp();
            let w = (1.0 - phi * phi).sqrt();
            self.gm[0] = phi * self.gm[0] + n.gnss_gm_h * w * self.n();
            self.gm[1] = phi * self.gm[1] + n.gnss_gm_v * w * self.n();
        }
        let t_us = self.t_usec();
        let t = t_us as f64 * 1e-6;
        let (x, acc, thrust) = truth(self.traj, t, self.d);
        let acc = match self.prev_us.replace(t_us) {
            Some(p) => {
                let (xp, _, _) = truth(self.traj, p as f64 * 1e-6, self.d);
                let h = (t_us - p) as f64 * 1e-6;
                [(x[3] - xp[3]) / h, (x[4] - xp[4]) / h]
            }
            None => acc,
        };
        let (fx, fz) = specific_force(x[2], acc, G);
        let s = ImuSample {
            t_usec: t_us,
            fx: fx + self.ba[0] + n.accel * rate.sqrt() * self.n(),
            fz: fz + self.ba[1] + n.accel * rate.sqrt() * self.n(),
            q: -x[5] + self.bq + n.gyro * rate.sqrt() * self.n(),
        };
        let applied = self.applied.then_some((thrust, 0.0));
        f.imu(&s, applied).expect("a good IMU sample");
        // (fixes valid before the filter's first sample would be too old)
        let up = self.k * IMU_US > self.gnss_delay_us + IMU_US;
        if up && self.k % self.gnss_every == 0 && !(t_us >= self.outage.0 && t_us < self.outage.1) {
            let then = (t_us - self.gnss_delay_us) as f64 * 1e-6;
            let (y, _, _) = truth(self.traj, then, self.d);
            let jump = if t_us >= self.jump.0 { self.jump.1 } else { 0.0 };
            let fix = GnssFix {
                t_usec: t_us,
                x: y[0] + n.gnss_pos_h * self.n() + jump + self.gm[0],
                alt: y[1] + n.gnss_pos_v * self.n() + self.gm[1],
                vx: y[3] + n.gnss_vel_h * self.n(),
                vy: y[4] + n.gnss_vel_v * self.n(),
                // the receiver's claim: its whole error
                eph: n.gnss_pos_h.hypot(n.gnss_gm_h),
                epv: n.gnss_pos_v.hypot(n.gnss_gm_v),
                sacc: n.gnss_vel_h,
            };
            f.gnss(&fix).expect("a good fix");
        }
        if self.k % self.baro_every == 0 {
            let alt = x[1] + self.drift + n.baro * self.n();
            f.baro(t_us, alt).expect("a good baro sample");
        }
        self.k += 1;
        x
    }

    /// The truth at the filter's horizon.
    fn truth_at(&self, t_usec: u64) -> State {
        truth(self.traj, t_usec as f64 * 1e-6, self.d).0
    }
}

/// Filter settings matched to the simulated sensors (an optimal filter).
fn matched(n: &SensorNoise, delay_us: u64) -> NavParams {
    NavParams {
        acc_noise: n.accel,
        gyr_noise: n.gyro,
        acc_b_noise: n.accel_bias,
        gyr_b_noise: n.gyro_bias,
        baro_b_noise: n.baro_drift.max(1e-5),
        gps_p_noise: n.gnss_pos_h,
        gps_v_noise: n.gnss_vel_h,
        gps_gm_h: n.gnss_gm_h,
        gps_gm_v: n.gnss_gm_v,
        gps_gm_tau: n.gnss_gm_tau,
        baro_noise: n.baro,
        gps_delay_us: delay_us,
        ..NavParams::default()
    }
}

/// Wrong initial state: 0.1 rad of pitch, no biases, 3 m and 1 m/s off.
fn wrong_init(f: &mut NavFilter, traj: Traj) {
    let (x, _, _) = truth(traj, 1.0, [0.0; 2]);
    f.reset(NavInit {
        x: x[0] + 3.0,
        y: x[1] - 3.0,
        theta: x[2] + 0.1,
        vx: x[3] + 1.0,
        vy: x[4],
        ..Default::default()
    });
    while f.take_event().is_some() {}
}

#[derive(Default)]
struct Rms {
    sum: [f64; 3],
    n: usize,
}

impl Rms {
    fn add(&mut self, e: [f64; 3]) {
        for (s, v) in self.sum.iter_mut().zip(e) {
            *s += v * v;
        }
        self.n += 1;
    }
    fn get(&self, i: usize) -> f64 {
        (self.sum[i] / self.n as f64).sqrt()
    }
}

fn err(est: &State, truth: &State) -> [f64; 3] {
    [est[0] - truth[0], est[1] - truth[1], wrap_angle(est[2] - truth[2])]
}

/// Runs `secs` seconds; RMS of the horizon and the now estimates over the
/// steps after `skip` seconds.
fn run(sim: &mut Sim, f: &mut NavFilter, secs: f64, skip: f64) -> (Rms, Rms) {
    let (mut delayed, mut now) = (Rms::default(), Rms::default());
    let steps = (secs * 250.0) as u64;
    let start = sim.k;
    while sim.k < start + steps {
        let x = sim.tick(f);
        if (sim.k - start) as f64 / 250.0 > skip {
            let d = f.delayed().unwrap();
            delayed.add(err(&d.state, &sim.truth_at(d.t_usec)));
            now.add(err(&f.estimate().unwrap().state, &x));
        }
    }
    (delayed, now)
}

/// Swinging ±0.6 rad at 1 Hz (the Monte Carlo's hardest plants settle
/// so), exact sensors at 250 Hz, as planar-sim sends them (the
/// accelerometer the mean over the step ending at the sample, at the pitch
/// then): the estimate follows to 3e-5 rad and 5e-5 m/s. Until session 13
/// the filter took the samples for instantaneous (trapezoid of two
/// samples, rotated at the mid angle): half a step late, 1.4 mrad and
/// 13 mm/s off here (at planar-sim's 100 Hz in the Monte Carlo 10–16 mrad
/// and ±45 mm/s, enough to keep a marginal closed loop swinging,
/// docs/MONTECARLO.md).
#[test]
fn a_fast_pitch_swing_is_followed_exactly_from_exact_sensors() {
    fn swing(t: f64) -> [[f64; 2]; 4] {
        let (a, w) = (0.15, 2.0 * std::f64::consts::PI);
        let (s, c) = (w * t).sin_cos();
        [[a * s, 10.0], [a * w * c, 0.0], [-a * w * w * s, 0.0], [-a * w.powi(3) * c, 0.0]]
    }
    let n = SensorNoise::default();
    let mut sim = Sim::new(5, n, swing);
    (sim.ba, sim.bq) = ([0.0; 2], 0.0);
    sim.gnss_delay_us = 0;
    let (th, _, _) = truth(swing, 1.25, [0.0; 2]);
    assert!(th[2].abs() > 0.5, "the swing reaches {:.2} rad", th[2]);
    let floor = NavParams { gps_p_noise: 0.01, gps_v_noise: 0.01, baro_noise: 0.01, ..NavParams::default() };
    let mut f = NavFilter::new(NavParams { gravity: G, gps_delay_us: 0, tau_pos: 0.1, tau_vel: 0.1, ..floor });
    let x0 = truth(swing, 1.0, [0.0; 2]).0;
    f.reset(NavInit { x: x0[0], y: x0[1], theta: x0[2], vx: x0[3], vy: x0[4], ..Default::default() });
    let (mut worst_th, mut worst_v) = (0.0f64, 0.0f64);
    for _ in 0..(20 * 250) {
        let x = sim.tick(&mut f);
        let e = f.estimate().unwrap().state;
        if sim.k > 5 * 250 {
            worst_th = worst_th.max(wrap_angle(e[2] - x[2]).abs());
            worst_v = worst_v.max((e[3] - x[3]).hypot(e[4] - x[4]));
        }
    }
    eprintln!("swing: pitch off by up to {worst_th:.2e} rad, velocity by up to {worst_v:.2e} m/s");
    assert!(worst_th < 2e-4, "pitch off by up to {worst_th:.2e} rad");
    assert!(worst_v < 1e-3, "velocity off by up to {worst_v:.2e} m/s");
}

#[test]
fn hover_rms_is_near_the_riccati_limit() {
    let n = SensorNoise::gazebo_classic().white();
    let delay = 120_000;
    let limit = hover_position_limit(&n, &Rates { gnss_delay: 0.12, ..Rates::default() }, G);
    let mut sim = Sim::new(1, n, hover);
    sim.gnss_delay_us = delay;
    // the output predictor at EKF2_TAU_POS's smallest time constant: at the
    // default 0.25 s its smoothing costs about 1.4× the limit now
    let mut f = NavFilter::new(NavParams { gravity: G, tau_pos: 0.1, tau_vel: 0.1, ..matched(&n, delay) });
    wrong_init(&mut f, hover);
    let (d, now) = run(&mut sim, &mut f, 90.0, 40.0);
    let (rx, ry) = (d.get(0) / limit.x_rms, d.get(1) / limit.y_rms);
    eprintln!(
        "hover: horizon x {:.3e} y {:.3e} (limit {:.3e} {:.3e}); now x {:.3e} y {:.3e} (limit {:.3e} {:.3e})",
        d.get(0),
        d.get(1),
        limit.x_rms,
        limit.y_rms,
        now.get(0),
        now.get(1),
        limit.x_rms_now,
        limit.y_rms_now
    );
    assert!(rx < 1.5 && ry < 1.5, "horizon RMS / limit: x {rx:.2}, y {ry:.2}");
    // an estimate far below the optimal one's RMS would mean a wrong limit
    assert!(rx > 0.7 && ry > 0.7, "horizon RMS / limit: x {rx:.2}, y {ry:.2}");
    let (nx, ny) = (now.get(0) / limit.x_rms_now, now.get(1) / limit.y_rms_now);
    assert!(nx < 1.5 && ny < 1.5, "now RMS / limit: x {nx:.2}, y {ny:.2}");
}

/// gazebo's GNSS error as it is, a Gauss–Markov bias correlated over
/// 0.24 s, and the filter modelling it (`gps_gm_*`): at the horizon the
/// estimate is at the limit for these sensors (which knows the bias for
/// what it is), as the white-matched filter is at the white limit above;
/// the same filter taking the error for white (EKF2's model, its σ the
/// bias's whole spread) is worse on the same sensors and seed.
#[test]
fn hover_with_the_gnss_error_modelled_is_at_the_limit() {
    let n = SensorNoise::gazebo_classic();
    let limit = hover_position_limit(&n, &Rates { gnss_delay: 0.12, ..Rates::default() }, G);
    let rms = |params: NavParams| {
        let mut sim = Sim::new(1, n, hover);
        let mut f = NavFilter::new(NavParams { gravity: G, tau_pos: 0.1, tau_vel: 0.1, ..params });
        wrong_init(&mut f, hover);
        let (d, _) = run(&mut sim, &mut f, 90.0, 40.0);
        (d.get(0), d.get(1))
    };
    let (gx, gy) = rms(matched(&n, 120_000));
    let white = NavParams { gps_gm_tau: 0.0, ..matched(&n.white(), 120_000) };
    let (wx, wy) = rms(white);
    let (rx, ry) = (gx / limit.x_rms, gy / limit.y_rms);
    eprintln!(
        "modelled: x {rx:.3}, y {ry:.3} of the limit; white: x {:.3}, y {:.3}",
        wx / limit.x_rms,
        wy / limit.y_rms
    );
    assert!((0.8..1.15).contains(&rx) && (0.8..1.15).contains(&ry), "horizon RMS / limit: x {rx:.2}, y {ry:.2}");
    assert!(gx.hypot(gy) < wx.hypot(wy), "modelled {:.3e} against white {:.3e}", gx.hypot(gy), wx.hypot(wy));
}

/// IMU samples 4 ms ± 1 ms apart (a HIL link's jitter): the horizon and
/// the prediction take each interval as it comes; the hover RMS stays
/// within 1.5× the (regular-rate) limit.
#[test]
fn jittered_imu_times_are_handled() {
    let n = SensorNoise::gazebo_classic().white();
    let limit = hover_position_limit(&n, &Rates { gnss_delay: 0.12, ..Rates::default() }, G);
    let mut sim = Sim::new(11, n, hover);
    sim.jitter_us = 1_000;
    let mut f = NavFilter::new(NavParams { gravity: G, tau_pos: 0.1, tau_vel: 0.1, ..matched(&n, 120_000) });
    wrong_init(&mut f, hover);
    let (d, now) = run(&mut sim, &mut f, 60.0, 30.0);
    assert_eq!(f.status().imu_rejected + f.status().imu_gaps, 0);
    let (rx, ry) = (d.get(0) / limit.x_rms, d.get(1) / limit.y_rms);
    assert!(rx < 1.5 && ry < 1.5, "horizon RMS / limit: x {rx:.2}, y {ry:.2}");
    assert!(now.get(0) < 1.5 * limit.x_rms_now && now.get(1) < 1.5 * limit.y_rms_now);
}

/// PX4's default settings (inflated noises), gazebo-classic's sensors: from
/// a wrong start the filter converges on a step and a circle, and the
/// biases it can see converge.
#[test]
fn converges_from_a_wrong_start_and_learns_the_biases() {
    // constant IMU biases (the gazebo model's wander faster than EKF2's
    // bias noise follows); a baro 2 m off that drifts
    let n = SensorNoise { accel_bias: 0.0, gyro_bias: 0.0, baro_drift: 0.05, ..SensorNoise::gazebo_classic().white() };
    for (name, traj) in [("step", step as Traj), ("circle", circle as Traj)] {
        let mut sim = Sim::new(2, n, traj);
        sim.drift = 2.0;
        let mut f = NavFilter::new(NavParams { gps_delay_us: sim.gnss_delay_us, gravity: G, ..NavParams::default() });
        wrong_init(&mut f, traj);
        let (_, now) = run(&mut sim, &mut f, 120.0, 30.0);
        eprintln!("{name}: now RMS x {:.3} y {:.3} θ {:.4}", now.get(0), now.get(1), now.get(2));
        assert!(now.get(0) < 0.03 && now.get(1) < 0.03, "{name}: x {} y {}", now.get(0), now.get(1));
        assert!(now.get(2) < 0.005, "{name}: θ {}", now.get(2));
        let e = f.estimate().unwrap();
        eprintln!("{name}: biases {:?} {} vs {:?} {}", e.accel_bias, e.gyro_bias, sim.ba, sim.bq);
        assert!((e.gyro_bias - sim.bq).abs() < 5e-4, "{name}: gyro bias {} vs {}", e.gyro_bias, sim.bq);
        assert!((e.accel_bias.y - sim.ba[1]).abs() < 0.005, "{name}: z bias {} vs {}", e.accel_bias.y, sim.ba[1]);
        eprintln!("{name}: baro offset {} vs {}", e.baro_bias, sim.drift);
        assert!((e.baro_bias - sim.drift).abs() < 0.3, "{name}: baro offset {} vs {}", e.baro_bias, sim.drift);
        if name == "circle" {
            // the tilt changes: the x bias separates from the pitch
            assert!((e.accel_bias.x - sim.ba[0]).abs() < 0.03, "x bias {} vs {}", e.accel_bias.x, sim.ba[0]);
        }
    }
}

/// Three minutes of hover with gazebo's wandering IMU biases: with the
/// accelerometer bias noise set to the sensor's (6e-3 m/s³/√Hz, EKF2's
/// parameter 0.06) the unobservable tilt/x-bias pair stays put. (With
/// EKF2's default, 20 times less, it runs off after ~90 s: the EKF's
/// spurious information along an unobservable direction; docs/NAVIGATION.md.)
#[test]
fn wandering_biases_with_matched_bias_noise_stay_bounded() {
    let n = SensorNoise::gazebo_classic().white();
    let mut sim = Sim::new(2, n, hover);
    let p =
        NavParams { acc_b_noise: n.accel_bias, gps_delay_us: sim.gnss_delay_us, gravity: G, ..NavParams::default() };
    let mut f = NavFilter::new(p);
    wrong_init(&mut f, hover);
    // (the first 10 s converge from the 0.1 rad start)
    run(&mut sim, &mut f, 10.0, 0.0);
    let mut worst: f64 = 0.0;
    for _ in 0..17 {
        let (d, _) = run(&mut sim, &mut f, 10.0, 0.0);
        worst = worst.max(d.get(2));
    }
    assert!(worst < 0.02, "pitch RMS over 10 s reached {worst}");
    assert!(f.estimate().unwrap().accel_bias.x.abs() < 0.3);
}

/// GNSS 200 ms late on a circle: with the delay the filter knows, the
/// estimate now is right; taking the fixes as current lags by the delay.
#[test]
fn delay_compensation_matters() {
    let n = SensorNoise {
        gnss_pos_h: 0.05,
        gnss_pos_v: 0.05,
        gnss_vel_h: 0.05,
        gnss_vel_v: 0.05,
        ..SensorNoise::gazebo_classic().white()
    };
    let mut rms = [0.0; 2];
    for (i, delay) in [200_000, 0].into_iter().enumerate() {
        let mut sim = Sim::new(3, n, circle);
        sim.gnss_delay_us = 200_000;
        let mut f = NavFilter::new(NavParams { gravity: G, ..matched(&n, delay) });
        let (_, now) = run(&mut sim, &mut f, 60.0, 20.0);
        rms[i] = now.get(0).hypot(now.get(1));
    }
    eprintln!("delay known {:.4} m, ignored {:.4} m", rms[0], rms[1]);
    // the circle's speed is 2.5 m/s: 200 ms is 0.5 m
    assert!(rms[0] < 0.05, "{rms:?}");
    assert!(rms[1] > 5.0 * rms[0], "{rms:?}");
}

#[test]
fn a_gnss_jump_is_gated_then_reset_after_the_timeout() {
    let n = SensorNoise::gazebo_classic().white();
    let mut sim = Sim::new(4, n, hover);
    let jump_at = 1_000_000 + 30 * 1_000_000;
    sim.jump = (jump_at, 10.0);
    let mut f = NavFilter::new(NavParams { gps_delay_us: sim.gnss_delay_us, gravity: G, ..NavParams::default() });
    run(&mut sim, &mut f, 30.0, 0.0);
    let fused = f.status().gnss_x.fused;
    let resets = f.status().resets_horizontal;
    while f.take_event().is_some() {}
    let mut reset_at = None;
    let mut glitched = false;
    while sim.t_usec() < jump_at + 20_000_000 {
        let x = sim.tick(&mut f);
        glitched |= f.status().flags & flags::GPS_GLITCH != 0;
        while let Some(e) = f.take_event() {
            if let super::NavEvent::Reset { what } = e {
                assert!(what.contains("timeout"), "{what}");
                reset_at.get_or_insert(sim.t_usec());
            }
        }
        if reset_at.is_none() {
            // rejected: the estimate stays with the truth
            assert!((f.estimate().unwrap().state[0] - x[0]).abs() < 0.3, "followed the jump");
        }
    }
    let st = f.status();
    assert!(glitched && st.gnss_x.rejected > 100, "rejected {}", st.gnss_x.rejected);
    assert_eq!(st.resets_horizontal, resets + 1);
    // EKF2: position alone failing (velocity still fused) resets after 2 × 7 s
    let after = (reset_at.unwrap() - jump_at) as f64 * 1e-6;
    assert!((14.0..14.6).contains(&after), "reset {after} s after the jump");
    // and then it follows the (new) GNSS
    assert!(st.gnss_x.fused > fused + 20);
    assert!((f.estimate().unwrap().state[0] - 10.0).abs() < 0.3);
    assert_eq!(st.flags & flags::GPS_GLITCH, 0);
}

#[test]
fn a_gnss_outage_dead_reckons_and_recovers() {
    let n = SensorNoise::gazebo_classic().white();
    let mut sim = Sim::new(5, n, circle);
    let lost = 1_000_000 + 30_000_000;
    sim.outage = (lost, lost + 10_000_000);
    let mut f = NavFilter::new(NavParams { gps_delay_us: sim.gnss_delay_us, gravity: G, ..NavParams::default() });
    let (_, before) = run(&mut sim, &mut f, 30.0, 20.0);
    let mut worst: f64 = 0.0;
    let mut lost_abs_after = None;
    while sim.t_usec() < lost + 10_000_000 {
        let x = sim.tick(&mut f);
        worst = worst.max((f.estimate().unwrap().state[0] - x[0]).abs());
        let dr = f.status().dead_reckoning_us.unwrap() as f64 * 1e-6;
        let abs = f.status().flags & flags::POS_HORIZ_ABS != 0;
        if !abs {
            lost_abs_after.get_or_insert(dr);
        }
        assert!(!abs || f.position_valid());
    }
    // EKF2_NOAID_TOUT: invalid after 5 s without GNSS (the horizon lags the loss)
    let t = lost_abs_after.expect("POS_HORIZ_ABS cleared");
    assert!((5.0..5.1).contains(&t), "cleared after {t} s of dead reckoning");
    assert!(!f.position_valid());
    assert!(worst > 3.0 * before.get(0), "dead reckoning error {worst} vs {}", before.get(0));
    let (_, after) = run(&mut sim, &mut f, 20.0, 5.0);
    assert!(f.position_valid() && f.status().flags & flags::POS_HORIZ_ABS != 0);
    assert!(after.get(0) < 2.0 * before.get(0) + 0.02, "recovered {} vs {}", after.get(0), before.get(0));
}

#[test]
fn bad_input_is_refused_and_reported() {
    let mut f = NavFilter::new(NavParams::default());
    let s = ImuSample { t_usec: 1_000, fx: 0.0, fz: -G, q: 0.0 };
    assert_eq!(f.gnss(&GnssFix::default()), Err(NavReject::NotStarted(Source::Gnss)));
    f.imu(&s, None).unwrap();
    f.imu(&ImuSample { t_usec: 5_000, ..s }, None).unwrap();
    let before = f.estimate().unwrap();
    assert_eq!(f.imu(&ImuSample { t_usec: 9_000, fx: f64::NAN, ..s }, None), Err(NavReject::NotFinite(Source::Imu)));
    assert_eq!(
        f.imu(&ImuSample { t_usec: 9_000, q: f64::INFINITY, ..s }, None),
        Err(NavReject::NotFinite(Source::Imu))
    );
    assert_eq!(
        f.imu(&ImuSample { t_usec: 4_000, ..s }, None),
        Err(NavReject::TimeBackwards { sensor: Source::Imu, prev_usec: 5_000, t_usec: 4_000 })
    );
    assert_eq!(f.imu(&ImuSample { t_usec: 9_000, fz: -1e4, ..s }, None), Err(NavReject::OutOfRange));
    assert_eq!(f.estimate().unwrap(), before, "nothing was fused");
    assert_eq!(f.status().imu_rejected, 4);
    let fix = GnssFix { t_usec: 200_000, x: f64::NAN, ..Default::default() };
    assert_eq!(f.gnss(&fix), Err(NavReject::NotFinite(Source::Gnss)));
    assert_eq!(f.baro(9_000, f64::NAN), Err(NavReject::NotFinite(Source::Baro)));
    f.baro(5_000, 0.0).unwrap();
    assert!(matches!(f.baro(5_000, 0.0), Err(NavReject::TimeBackwards { .. })));
    // a stall: reported, the filter goes on from the new time
    let gap = f.imu(&ImuSample { t_usec: 505_000, ..s }, None);
    assert_eq!(gap, Err(NavReject::ImuGap { gap_us: 500_000 }));
    assert_eq!(f.status().imu_gaps, 1);
    f.imu(&ImuSample { t_usec: 509_000, ..s }, None).unwrap();
    // every refusal is an event with a message for a STATUSTEXT
    let mut texts = 0;
    while let Some(e) = f.take_event() {
        assert!(e.to_string().starts_with("nav: "), "{e}");
        texts += 1;
    }
    assert!(texts >= 8, "{texts}");
    assert_eq!(f.status().last_reject, Some(NavReject::ImuGap { gap_us: 500_000 }));
}

#[test]
fn estimator_status_flags_follow_their_rules() {
    use mavlink::dialects::common::EstimatorStatusFlags as F;
    let pairs = [
        (flags::ATTITUDE, F::ESTIMATOR_ATTITUDE),
        (flags::VELOCITY_HORIZ, F::ESTIMATOR_VELOCITY_HORIZ),
        (flags::VELOCITY_VERT, F::ESTIMATOR_VELOCITY_VERT),
        (flags::POS_HORIZ_REL, F::ESTIMATOR_POS_HORIZ_REL),
        (flags::POS_HORIZ_ABS, F::ESTIMATOR_POS_HORIZ_ABS),
        (flags::POS_VERT_ABS, F::ESTIMATOR_POS_VERT_ABS),
        (flags::POS_VERT_AGL, F::ESTIMATOR_POS_VERT_AGL),
        (flags::CONST_POS_MODE, F::ESTIMATOR_CONST_POS_MODE),
        (flags::PRED_POS_HORIZ_REL, F::ESTIMATOR_PRED_POS_HORIZ_REL),
        (flags::PRED_POS_HORIZ_ABS, F::ESTIMATOR_PRED_POS_HORIZ_ABS),
        (flags::GPS_GLITCH, F::ESTIMATOR_GPS_GLITCH),
        (flags::ACCEL_ERROR, F::ESTIMATOR_ACCEL_ERROR),
    ];
    for (ours, theirs) in pairs {
        assert_eq!(ours as u32, theirs.bits() as u32);
    }
    let n = SensorNoise::gazebo_classic().white();
    let mut sim = Sim::new(6, n, hover);
    sim.outage = (0, 1_000_000 + 3_000_000);
    let mut f = NavFilter::new(NavParams { gps_delay_us: sim.gnss_delay_us, gravity: G, ..NavParams::default() });
    run(&mut sim, &mut f, 2.0, 0.0);
    // no GNSS yet: the pitch is unaided (its σ grows with the gyro bias's),
    // and the baro alone gives changes of height, not the height above the
    // origin (σ_y stays 10 m > 5 m)
    let fl = f.status().flags;
    let th_sd = f.estimate().unwrap().theta_sd;
    assert_eq!(fl & flags::ATTITUDE != 0, th_sd <= f.params().att_sd_max, "σ_θ {th_sd}");
    assert_eq!(fl & flags::POS_VERT_ABS, 0);
    let none = flags::POS_HORIZ_ABS | flags::POS_HORIZ_REL | flags::VELOCITY_HORIZ | flags::PRED_POS_HORIZ_ABS;
    assert_eq!(fl & none, 0, "{fl:b}");
    run(&mut sim, &mut f, 5.0, 0.0);
    let all = flags::SOLUTION;
    assert_eq!(f.status().flags, all, "{:b}", f.status().flags);
    let st = f.status();
    assert!(st.pos_horiz_accuracy < 0.5 && st.pos_vert_accuracy < 0.5);
    assert!(st.vel_ratio < 0.5 && st.pos_horiz_ratio < 0.5 && st.pos_vert_ratio < 1.0);
    assert_eq!(f.status().flags & flags::ACCEL_ERROR, 0);
    // a vertical accelerometer error: the z reading is 15 m/s² off (far
    // beyond what the bias state learns quickly): the INS falls away from
    // both the height and the vertical velocity
    sim.ba[1] += 15.0;
    let mut seen = None;
    for k in 0..500 {
        sim.tick(&mut f);
        if f.status().flags & flags::ACCEL_ERROR != 0 {
            seen.get_or_insert(k);
        }
    }
    assert!(seen.is_some(), "ACCEL_ERROR");
    assert_eq!(f.prearm_check(), Err(PrearmError::AccelError));
    // a clipping sample sets it too, and it is held BADACC_PROBATION (10 s)
    let mut f = NavFilter::new(NavParams::default());
    let s = ImuSample { t_usec: 1_000, fx: 0.0, fz: -G, q: 0.0 };
    f.imu(&s, None).unwrap();
    assert_eq!(f.imu(&ImuSample { t_usec: 5_000, fz: -200.0, ..s }, None), Err(NavReject::OutOfRange));
    for k in 2..2600u64 {
        f.imu(&ImuSample { t_usec: 1_000 + 4_000 * k, ..s }, None).unwrap();
        let set = f.status().flags & flags::ACCEL_ERROR != 0;
        assert_eq!(set, 4_000 * k <= 10_000_000, "at {} s", 4e-3 * k as f64);
    }
}

#[test]
fn prearm_refuses_before_convergence_and_accepts_after() {
    let n = SensorNoise::gazebo_classic().white();
    let mut sim = Sim::new(7, n, hover);
    let mut f = NavFilter::new(NavParams { gps_delay_us: sim.gnss_delay_us, gravity: G, ..NavParams::default() });
    assert_eq!(f.prearm_check(), Err(PrearmError::NotStarted));
    wrong_init(&mut f, hover);
    sim.tick(&mut f);
    assert!(!f.converged());
    run(&mut sim, &mut f, 0.1, 0.0);
    assert_eq!(f.prearm_check(), Err(PrearmError::NoGnss));
    run(&mut sim, &mut f, 3.0, 0.0);
    let e = f.prearm_check().unwrap_err();
    assert!(matches!(e, PrearmError::GnssSettling(_)), "{e}");
    assert!(e.to_string().starts_with("Preflight Fail"));
    run(&mut sim, &mut f, 15.0, 0.0);
    assert_eq!(f.prearm_check(), Ok(()));
    assert!(f.converged());
}

/// With the applied thrust the accelerometer shows the external force;
/// without it the disturbance is a random walk that stays where it was.
#[test]
fn the_disturbance_is_learned_from_the_applied_thrust() {
    let n = SensorNoise::gazebo_classic().white();
    for applied in [true, false] {
        let mut sim = Sim::new(8, n, hover);
        sim.d = [1.0, -0.5];
        sim.applied = applied;
        let mut f = NavFilter::new(NavParams { gps_delay_us: sim.gnss_delay_us, gravity: G, ..NavParams::default() });
        run(&mut sim, &mut f, 40.0, 0.0);
        let e = f.estimate().unwrap();
        let err = (e.disturbance - Vector2::new(1.0, -0.5)).norm();
        eprintln!("applied {applied}: d {:?}", e.disturbance);
        if applied {
            assert!(err < 0.1, "{:?}", e.disturbance);
            assert!(f.status().applied_fz.fused > 9000);
        } else {
            assert_eq!(e.disturbance, Vector2::zeros());
            assert_eq!(f.status().applied_fz.fused, 0);
        }
    }
}

/// GNSS noise is the receiver's accuracy, floored at EKF2_GPS_P_NOISE,
/// EKF2_GPS_V_NOISE (height: 1.5 × the position floor; vertical velocity
/// 1.5 × the horizontal).
#[test]
fn gnss_noise_follows_the_receiver_floored_at_the_parameters() {
    let n = SensorNoise::gazebo_classic().white();
    let mut sim = Sim::new(9, n, hover);
    let mut f = NavFilter::new(NavParams { gps_delay_us: sim.gnss_delay_us, gravity: G, ..NavParams::default() });
    run(&mut sim, &mut f, 20.0, 0.0);
    let p = *f.params();
    let var = |f: &NavFilter, i: usize| f.covariance()[(i, i)];
    // one fix at a time, fused at once (valid at the horizon: the delay is
    // a whole number of IMU periods)
    for (eph, epv, sacc) in [(3.0, 4.0, 0.8), (0.01, 0.01, 0.01), (f64::NAN, 0.0, -1.0)] {
        // a tick that sent no fix, so this one's time is new
        sim.tick(&mut f);
        while (sim.k - 1) % sim.gnss_every == 0 {
            sim.tick(&mut f);
        }
        let t = f.status().now_usec;
        let (px, py, pvx, pvy) = (var(&f, 0), var(&f, 1), var(&f, 3), var(&f, 4));
        let truth = sim.truth_at(t - p.gps_delay_us);
        let fix = GnssFix { t_usec: t, x: truth[0], alt: truth[1], vx: truth[3], vy: truth[4], eph, epv, sacc };
        assert!(f.gnss(&fix).unwrap().fused_now);
        let ok = |v: f64| v.is_finite() && v > 0.0;
        let sp = if ok(eph) { eph.max(p.gps_p_noise) } else { p.gps_p_noise };
        let sh = if ok(epv) { epv.max(1.5 * p.gps_p_noise) } else { 1.5 * p.gps_p_noise };
        let sv = if ok(sacc) { sacc.max(p.gps_v_noise) } else { p.gps_v_noise };
        let st = f.status();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b;
        assert!(close(st.gnss_x.innovation_var, px + sp * sp), "eph {eph}");
        assert!(close(st.gnss_alt.innovation_var, py + sh * sh), "epv {epv}");
        assert!(close(st.gnss_vx.innovation_var, pvx + sv * sv), "sacc {sacc}");
        assert!(close(st.gnss_vy.innovation_var, pvy + 2.25 * sv * sv), "sacc {sacc}");
    }
}

/// A height jump in GNSS is gated, then taken after `hgt_fusion_timeout_max`
/// (5 s); a baro that jumps is gated, then its offset is learned again.
#[test]
fn height_and_baro_jumps_are_gated_then_reset() {
    let n = SensorNoise::gazebo_classic().white();
    let mut sim = Sim::new(10, n, hover);
    let mut f = NavFilter::new(NavParams { gps_delay_us: sim.gnss_delay_us, gravity: G, ..NavParams::default() });
    run(&mut sim, &mut f, 20.0, 0.0);
    // the baro jumps 40 m (beyond 5 × 3.5 m)
    sim.drift = 40.0;
    let resets = f.status().resets_baro;
    let rejected = f.status().baro.rejected;
    let (_, now) = run(&mut sim, &mut f, 8.0, 0.0);
    assert!(f.status().baro.rejected > rejected + 100);
    assert_eq!(f.status().resets_baro, resets + 1, "offset learned again");
    assert!(now.get(1) < 0.1, "height held by GNSS: {}", now.get(1));
    assert!((f.estimate().unwrap().baro_bias - 40.0).abs() < 1.0);
    let fused = f.status().baro.fused;
    run(&mut sim, &mut f, 2.0, 0.0);
    assert!(f.status().baro.fused > fused + 50);
    let resets = f.status().resets_vertical;
    assert_eq!(f.status().flags & flags::ACCEL_ERROR, 0);
    // GNSS height jumps 20 m for good: the jump is in the truth seen by
    // GNSS only; emulate by moving the whole hover (GNSS and baro) up
    fn high(t: f64) -> [[f64; 2]; 4] {
        let [mut p, v, a, j] = hover(t);
        p[1] += 20.0;
        [p, v, a, j]
    }
    sim.traj = high;
    sim.drift -= 20.0; // the baro reads as before: only GNSS moved
    let mut reset_after = None;
    let start = sim.t_usec();
    while sim.t_usec() < start + 8_000_000 {
        sim.tick(&mut f);
        if f.status().resets_vertical > resets {
            reset_after.get_or_insert((sim.t_usec() - start) as f64 * 1e-6);
        }
    }
    let after = reset_after.expect("height reset to GNSS");
    assert!((5.0..5.5).contains(&after), "reset {after} s after the jump");
    assert!((f.estimate().unwrap().state[1] - 30.0).abs() < 0.5);
}
