//! Daemon latency over loopback UDP, beside its baseline:
//! `cargo bench --bench latency [-- --samples N --flood RATE]`.
//!
//! 1. Baseline: a bare rust-mavlink UDP echo (decode the ODOMETRY, answer a
//!    HIL_ACTUATOR_CONTROLS) in a thread of this process, polling its
//!    socket: one loopback round trip plus the codec, the least any plant
//!    link can cost. The client polls too, so that no measurement includes
//!    the wake-up of a sleeping core (tens of µs on this VM).
//!    The same echo again while the flood of 3. arrives at a second socket
//!    it drains and decodes: the flood's cost to the machine (the flooder's
//!    thread, the loopback, the codec) before any of the daemon's.
//! 2. The daemon (`planar-offboard run`, the release binary, its own
//!    process): plant state in → HIL_ACTUATOR_CONTROLS out, timed from the
//!    send of each ODOMETRY to the receipt of the setpoint that echoes its
//!    `time_usec`. The vehicle is disarmed (the control step runs all the
//!    same: the estimator and the cascade run on every state).
//! 3. The same while a ground station floods the daemon's GCS port with
//!    valid messages (HEARTBEAT and SET_POSITION_TARGET_LOCAL_NED, `--flood`
//!    per second, default 10,000).
//!
//! 4. A second daemon, as 2. but logging a ULog from its start
//!    (`--log-dir DIR --log-from-start`, docs/ULOG.md), timed in blocks
//!    that alternate with 2.'s so that the machine's drift falls on both
//!    alike: the log's writer thread is off the control path, so this
//!    should match 2. A third daemon, as 2., alternates with both: the
//!    two equal daemons' difference is the comparison's resolution. Also
//!    prints the CPU each thread of the logging daemon used.
//!
//! Prints median, p90, p99 and max of each (µs), and the ratios the issue
//! asks about. Timings belong here, never in tests.

use mavlink::dialects::common::*;
use mavlink::MavHeader;
use planar_sim::ned;
use planar_sim::wire::{decode_all, encode};
use planar_sim::State;
use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn hdr(seq: u8) -> MavHeader {
    MavHeader { system_id: 1, component_id: 160, sequence: seq }
}

fn odometry(t_usec: u64) -> Vec<u8> {
    let x = State::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    encode(hdr(t_usec as u8), &MavMessage::ODOMETRY(ned::odometry(&x, t_usec)))
}

/// Send states to `to` from `sock`, one at a time, and time each answer.
fn measure(sock: &UdpSocket, to: std::net::SocketAddr, samples: usize, t0_usec: u64) -> Vec<f64> {
    let mut buf = [0u8; 2048];
    let mut out = Vec::with_capacity(samples);
    let mut t_usec = t0_usec;
    let warmup = samples / 10;
    for i in 0..samples + warmup {
        t_usec += 10_000;
        let frame = odometry(t_usec);
        let start = Instant::now();
        sock.send_to(&frame, to).expect("send");
        let mut resend = start + Duration::from_millis(200);
        'wait: loop {
            // Polled, not blocking: a sleeping core's wake-up is not the link's latency.
            let Ok((n, _)) = sock.recv_from(&mut buf) else {
                if Instant::now() > resend {
                    // a lost datagram: send the state again
                    sock.send_to(&frame, to).expect("send");
                    resend = Instant::now() + Duration::from_millis(200);
                }
                std::hint::spin_loop();
                continue;
            };
            for (_, msg) in decode_all(&buf[..n]) {
                if let MavMessage::HIL_ACTUATOR_CONTROLS(c) = msg {
                    if c.time_usec == t_usec {
                        break 'wait;
                    }
                }
            }
        }
        if i >= warmup {
            out.push(start.elapsed().as_secs_f64() * 1e6);
        }
    }
    out
}

/// The echo, until `stop` is set (a spinning thread left behind would take
/// a core from the daemon).
fn echo_server(stop: std::sync::Arc<std::sync::atomic::AtomicBool>, drain: Option<UdpSocket>) -> std::net::SocketAddr {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_nonblocking(true).unwrap();
    let addr = sock.local_addr().unwrap();
    if let Some(d) = &drain {
        d.set_nonblocking(true).unwrap();
    }
    // polls its socket, as the client does: the least a round trip costs
    std::thread::spawn(move || {
        let mut buf = [0u8; 2048];
        let p = planar_sim::PlanarParams::default();
        let mut seq = 0u8;
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            // a ground station's messages, decoded and dropped
            if let Some(d) = &drain {
                while let Ok((n, _)) = d.recv_from(&mut buf) {
                    std::hint::black_box(decode_all(&buf[..n]));
                }
            }
            let Ok((n, from)) = sock.recv_from(&mut buf) else {
                std::hint::spin_loop();
                continue;
            };
            for (_, msg) in decode_all(&buf[..n]) {
                if let MavMessage::ODOMETRY(o) = msg {
                    seq = seq.wrapping_add(1);
                    let c = ned::actuator_controls(planar_sim::Input::ZERO, &p, o.time_usec, false, true);
                    let _ = sock.send_to(&encode(hdr(seq), &MavMessage::HIL_ACTUATOR_CONTROLS(c)), from);
                }
            }
        }
    });
    addr
}

/// CPU time (ms, user + system) of each thread of a process, by name
/// (Linux's /proc; empty elsewhere).
fn thread_cpu_ms(pid: u32) -> Vec<(String, f64)> {
    let tick_ms = 10.0; // USER_HZ is 100 on every Linux this runs on
    let mut out = Vec::new();
    for t in std::fs::read_dir(format!("/proc/{pid}/task")).into_iter().flatten().flatten() {
        let Ok(stat) = std::fs::read_to_string(t.path().join("stat")) else { continue };
        // "tid (comm) state ..." with utime, stime the 14th and 15th fields
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else { continue };
        let name = stat[open + 1..close].to_string();
        let f: Vec<&str> = stat[close + 2..].split_whitespace().collect();
        let ticks: f64 = f.get(11).and_then(|u| u.parse().ok()).unwrap_or(0.0)
            + f.get(12).and_then(|s| s.parse().ok()).unwrap_or(0.0);
        out.push((name, ticks * tick_ms));
    }
    out
}

struct Daemon(Child);

impl Daemon {
    /// `planar-offboard run` on a free ground-station port with its API
    /// link off, its plant link pointed at `client` (logging a ULog from
    /// its start into `log_dir` if given); its port and the address it
    /// sends from, learnt from its first datagram (one not in `known`).
    fn start(
        client: &UdpSocket,
        known: &[std::net::SocketAddr],
        log_dir: Option<&std::path::Path>,
    ) -> (Daemon, u16, std::net::SocketAddr) {
        let gcs_port = UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let plant = client.local_addr().unwrap();
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_planar-offboard"));
        cmd.args(["run", "--gcs", &format!("udpin:127.0.0.1:{gcs_port}"), "--api", "off"])
            .args(["--plant", &format!("udpout:{plant}")]);
        if let Some(dir) = log_dir {
            cmd.args(["--log-dir".as_ref(), dir.as_os_str(), "--log-from-start".as_ref()]);
        }
        let d = Daemon(cmd.env("RUST_LOG", "warn").stdout(Stdio::null()).spawn().expect("start planar-offboard"));
        let mut buf = [0u8; 2048];
        let addr = loop {
            if let Ok((_, from)) = client.recv_from(&mut buf) {
                if !known.contains(&from) {
                    break from;
                }
            }
        };
        (d, gcs_port, addr)
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn stats(name: &str, v: &mut [f64]) -> (f64, f64) {
    v.sort_by(|a, b| a.total_cmp(b));
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    println!("{name:<42} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>8}", q(0.5), q(0.9), q(0.99), v[v.len() - 1], v.len());
    (q(0.5), q(0.99))
}

/// A ground station sending valid messages to `to` at `rate` per second
/// (HEARTBEAT and SET_POSITION_TARGET_LOCAL_NED), from its own thread.
struct Flood {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<f64>,
}

impl Flood {
    fn start(to: std::net::SocketAddr, flood_rate: f64) -> Flood {
        let gcs_sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let thread = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                // bursts every millisecond, sleeping between them (a spinning
                // flooder would take the daemon's core on this 2-core machine)
                let per_ms = (flood_rate / 1000.0).max(1.0) as u64;
                let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    mavtype: MavType::MAV_TYPE_GCS,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                    ..Default::default()
                });
                let sp = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                    x: 1.0,
                    z: -2.0,
                    type_mask: PositionTargetTypemask::from_bits_truncate(2552),
                    target_system: 1,
                    target_component: 1,
                    coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
                    ..Default::default()
                });
                let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
                let (a, b) = (encode(h, &hb), encode(h, &sp));
                let start = Instant::now();
                let mut k = 0u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let due = (k as f64 / flood_rate * 1e6) as u64;
                    let now = start.elapsed().as_micros() as u64;
                    if now >= due {
                        for _ in 0..per_ms {
                            let _ = gcs_sock.send_to(if k % 10 == 0 { &a } else { &b }, to);
                            k += 1;
                        }
                    } else {
                        std::thread::sleep(Duration::from_micros(due - now));
                    }
                }
                k as f64 / start.elapsed().as_secs_f64()
            })
        };
        Flood { stop, thread }
    }

    /// Stop it; the rate it reached.
    fn stop(self) -> f64 {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread.join().unwrap()
    }
}

fn arg(name: &str, default: f64) -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn main() {
    // `cargo bench` passes --bench; nothing else of libtest applies here.
    let samples = arg("--samples", 20_000.0) as usize;
    let flood_rate = arg("--flood", 10_000.0);
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    client.set_nonblocking(true).unwrap();

    // 1. the bare echo
    let echo_stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let echo = echo_server(echo_stop.clone(), None);
    let mut base = measure(&client, echo, samples, 0);
    echo_stop.store(true, std::sync::atomic::Ordering::Relaxed);

    // 1b. the echo while the same flood arrives at a second socket it
    // drains: what the flood costs the machine (the flooder's thread, the
    // loopback, the decoding) before the daemon's share
    let echo_stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let drain = UdpSocket::bind("127.0.0.1:0").unwrap();
    let drain_addr = drain.local_addr().unwrap();
    let echo = echo_server(echo_stop.clone(), Some(drain));
    let flood = Flood::start(drain_addr, flood_rate);
    std::thread::sleep(Duration::from_millis(300));
    let mut base_flooded = measure(&client, echo, samples, 50_000_000);
    let base_rate = flood.stop();
    echo_stop.store(true, std::sync::atomic::Ordering::Relaxed);

    // 2. the daemon, as its own process, its plant link pointed at us
    let (daemon, gcs_port, daemon_addr) = Daemon::start(&client, &[], None);

    // 4. a second daemon logging a ULog from its start. Measured in blocks
    // alternating with the daemon of 2. (each idle, its link asleep, while
    // the other is timed; a pause between blocks lets the writer finish
    // its share), so that the machine's drift from minute to minute falls
    // on both alike.
    let log_dir = std::env::temp_dir().join(format!("planar-latency-ulog-{}", std::process::id()));
    let (logging_daemon, _, logging_addr) = Daemon::start(&client, &[daemon_addr], Some(&log_dir));
    // and a third daemon as 2. (no log): the spread between two equal
    // daemons is the comparison's resolution
    let (twin, _, twin_addr) = Daemon::start(&client, &[daemon_addr, logging_addr], None);
    let blocks = 20;
    let per_block = (samples / blocks).max(10);
    let span = (per_block + per_block / 10) as u64 * 10_000;
    let (mut quiet, mut logging, mut quiet2) = (Vec::new(), Vec::new(), Vec::new());
    let cpu_before = thread_cpu_ms(logging_daemon.0.id());
    for k in 0..blocks as u64 {
        std::thread::sleep(Duration::from_millis(20));
        quiet.extend(measure(&client, daemon_addr, per_block, 1_000_000 + k * span));
        std::thread::sleep(Duration::from_millis(20));
        logging.extend(measure(&client, logging_addr, per_block, 200_000_000 + k * span));
        std::thread::sleep(Duration::from_millis(20));
        quiet2.extend(measure(&client, twin_addr, per_block, 300_000_000 + k * span));
    }
    drop(twin);
    std::thread::sleep(Duration::from_millis(20));
    let cpu = thread_cpu_ms(logging_daemon.0.id());

    // 3. the daemon of 2. under a ground-station flood
    let gcs_to: std::net::SocketAddr = format!("127.0.0.1:{gcs_port}").parse().unwrap();
    let flood = Flood::start(gcs_to, flood_rate);
    std::thread::sleep(Duration::from_millis(300));
    let mut flooded = measure(&client, daemon_addr, samples, 100_000_000);
    let rate = flood.stop();
    drop(daemon);
    drop(logging_daemon);
    let log_bytes: u64 = std::fs::read_dir(&log_dir)
        .into_iter()
        .flatten()
        .flatten()
        .flat_map(|d| std::fs::read_dir(d.path()).into_iter().flatten().flatten())
        .filter_map(|f| f.metadata().ok().map(|m| m.len()))
        .sum();
    let _ = std::fs::remove_dir_all(&log_dir);

    println!("latency over loopback UDP (µs), state in → setpoint out, {samples} samples each");
    println!("(2. and 4. in {blocks} alternating blocks of {per_block})");
    println!("{:<42} {:>9} {:>9} {:>9} {:>9} {:>8}", "", "median", "p90", "p99", "max", "n");
    let (b50, b99) = stats("bare rust-mavlink echo (baseline)", &mut base);
    let (q50, q99) = stats("planar-offboard run", &mut quiet);
    let (_, bf99) = stats(&format!("bare echo, flood {base_rate:.0}/s on a 2nd socket"), &mut base_flooded);
    let (f50, f99) = stats(&format!("planar-offboard run, GCS flood {rate:.0}/s"), &mut flooded);
    let (l50, l99) = stats("planar-offboard run, logging a ULog", &mut logging);
    let (t50, t99) = stats("planar-offboard run, its twin (no log)", &mut quiet2);
    println!("median vs baseline: {:.2}x quiet, {:.2}x flooded (target ≤ 2x)", q50 / b50, f50 / b50);
    println!(
        "p99: {q99:.1} µs quiet, {f99:.1} µs flooded (target ≤ 100 µs); baseline p99 {b99:.1} µs quiet, {bf99:.1} µs flooded"
    );
    println!(
        "logging a ULog: median {l50:.1} µs, p99 {l99:.1} µs against {q50:.1}, {q99:.1} and the twin's {t50:.1}, {t99:.1}; {log_bytes} bytes written"
    );
    println!(
        "  change with logging: median {:+.1} µs, p99 {:+.1} µs; two equal daemons differ by {:+.1}, {:+.1}",
        l50 - (q50 + t50) / 2.0,
        l99 - (q99 + t99) / 2.0,
        t50 - q50,
        t99 - q99
    );
    let threads: Vec<String> = cpu
        .iter()
        .map(|(name, ms)| {
            let before = cpu_before.iter().find(|(n, _)| n == name).map_or(0.0, |(_, b)| *b);
            format!("{name} {:.0} ms", ms - before)
        })
        .collect();
    println!("the logging daemon's CPU while measured, by thread: {}", threads.join(", "));
}
