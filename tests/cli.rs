//! The command line: `mission check` on the examples and on a bad file,
//! config errors naming the field.

use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_planar-offboard"))
}

#[test]
fn mission_check_accepts_the_examples() {
    for f in ["examples/square.waypoints", "examples/circle.waypoints", "examples/takeoff-waypoints-land.plan"] {
        let out = bin().args(["mission", "check", f]).current_dir(env!("CARGO_MANIFEST_DIR")).output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{f}: {text} {}", String::from_utf8_lossy(&out.stderr));
        assert!(text.contains("valid") && text.contains("NAV_WAYPOINT"), "{text}");
    }
}

/// A .plan's geoFence: `mission check` prints its regions and the allowed
/// x-intervals of the plane; `run --fence` wants a file that has one, and
/// refuses one that does not contain home (the daemon does not start).
#[test]
fn the_geofence_of_a_plan_is_checked_and_loaded() {
    let root = env!("CARGO_MANIFEST_DIR");
    let out = bin().args(["mission", "check", "examples/fence.plan"]).current_dir(root).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("inclusion polygon") && text.contains("exclusion circle"), "{text}");
    assert!(text.contains("allowed x along the plane (m): [-30.00, 20.53] [27.46, 40.00]"), "{text}");
    let out = bin()
        .args([
            "run",
            "--fence",
            "examples/takeoff-waypoints-land.plan",
            "--gcs",
            "udpin:127.0.0.1:0",
            "--plant",
            "udpout:127.0.0.1:9",
            "--api",
            "off",
        ])
        .current_dir(root)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no geoFence"), "{}", String::from_utf8_lossy(&out.stderr));
    // the same fence moved 50 m north no longer contains home: refused at start
    let dir = tempfile::tempdir().unwrap();
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{root}/examples/fence.plan")).unwrap()).unwrap();
    let mut moved = plan.clone();
    for v in moved["geoFence"]["polygons"][0]["polygon"].as_array_mut().unwrap() {
        v[0] = serde_json::json!(v[0].as_f64().unwrap() + 0.00045);
    }
    let f = dir.path().join("moved.plan");
    std::fs::write(&f, moved.to_string()).unwrap();
    let out = bin()
        .args(["run", "--gcs", "udpin:127.0.0.1:0", "--api", "off", "--plant", "udpout:127.0.0.1:9", "--fence"])
        .arg(&f)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("geofence item") && err.contains("DENIED"), "{err}");
}

#[test]
fn mission_check_names_the_bad_line_and_item() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.waypoints");
    std::fs::write(&bad, "QGC WPL 110\n0\t1\t1\t16\t0\t0\t0\t0\t0\t0\t-5\t1\n1\t0\t1\t16\t0\t0\n").unwrap();
    let out = bin().args(["mission", "check"]).arg(&bad).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 3"), "{}", String::from_utf8_lossy(&out.stderr));
    let off = dir.path().join("off.waypoints");
    // 50 m east of the plane: refused
    std::fs::write(&off, "QGC WPL 110\n0\t1\t1\t16\t0\t0\t0\t0\t10\t50\t-5\t1\n").unwrap();
    let out = bin().args(["mission", "check"]).arg(&off).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("item 0") && err.contains("INVALID_PARAM6"), "{err}");
}

#[test]
fn a_bad_config_is_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "[controller]\nk1 = -3.0\n").unwrap();
    let out = bin().args(["experiment", "p2p", "--config"]).arg(&cfg).arg("--out").arg(dir.path()).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("controller.k1"), "{}", String::from_utf8_lossy(&out.stderr));
}

/// Bad links, ports and instances are one line on stderr and exit code 2,
/// before anything opens.
#[test]
fn bad_links_and_instances_are_one_line_and_exit_2() {
    for (args, says) in [
        (&["--gcs", "sctp:1.2.3.4:5"][..], "unknown link kind"),
        (&["--gcs", "udpin:127.0.0.1:70000"][..], "bad port `70000`"),
        (&["--gcs", "udpin:127.0.0.1:0,mode=fast"][..], "normal or onboard"),
        (&["--gcs", "serial:/dev/null:57600,rate=-5"][..], "10 to 10000000"),
        (&["--api", "udpout:127.0.0.1:0"][..], "port 0"),
        (&["--plant", "udp:1:2:3"][..], "udp:BIND_HOST"),
        (&["--instance=250"][..], "0 to 249"),
        (&["--instance", "x"][..], "0 to 249"),
        (&["--sysid", "0"][..], "sysid"),
    ] {
        let mut a = vec!["run"];
        a.extend(args);
        let out = bin().args(&a).env_remove("RUST_LOG").output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(says) && !err.contains("panicked"), "{args:?}: {err}");
    }
    // a port held by another program names the port, its link and the flag
    let holder = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = holder.local_addr().unwrap().port();
    let out = bin()
        .args(["run", "--gcs", &format!("udpin:127.0.0.1:{port}"), "--api", "off", "--plant", "udpout:127.0.0.1:9"])
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains(&format!("GCS link udpin:127.0.0.1:{port}: udp port {port} is taken")), "{err}");
    assert!(err.contains("--instance N"), "{err}");
}

/// `planar-offboard run` as a user starts it, spoken to over UDP.
mod run {
    use mavlink::dialects::common::*;
    use mavlink::MavHeader;
    use planar_sim::wire::{decode_all, encode};
    use std::net::UdpSocket;
    use std::process::{Child, Command};
    use std::time::{Duration, Instant};

    struct Daemon(Child);

    impl Drop for Daemon {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }

    fn free_port() -> u16 {
        UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
    }

    fn start(extra: &[&str]) -> (Daemon, UdpSocket, std::net::SocketAddr) {
        let (gcs, plant) = (free_port(), free_port());
        let mut args = vec![
            "run".to_string(),
            "--gcs".into(),
            format!("udpin:127.0.0.1:{gcs}"),
            "--api".into(),
            "off".into(),
            "--plant".into(),
            format!("udpout:127.0.0.1:{plant}"),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        let child = Command::new(env!("CARGO_BIN_EXE_planar-offboard"))
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env("RUST_LOG", "warn")
            .spawn()
            .unwrap();
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
        (Daemon(child), sock, format!("127.0.0.1:{gcs}").parse().unwrap())
    }

    /// Send `msg` (again every 0.5 s) until a reply `pick` accepts arrives.
    fn ask<T>(
        sock: &UdpSocket,
        to: std::net::SocketAddr,
        msg: &MavMessage,
        pick: impl Fn(&MavMessage) -> Option<T>,
    ) -> T {
        let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut buf = [0u8; 4096];
        let mut sent = Instant::now() - Duration::from_secs(1);
        while Instant::now() < deadline {
            if sent.elapsed() > Duration::from_millis(500) {
                sock.send_to(&encode(h, msg), to).unwrap();
                sent = Instant::now();
            }
            if let Ok((n, _)) = sock.recv_from(&mut buf) {
                if let Some(t) = decode_all(&buf[..n]).iter().find_map(|(_, m)| pick(m)) {
                    return t;
                }
            }
        }
        panic!("no answer to {msg:?}");
    }

    fn mission_count(sock: &UdpSocket, to: std::net::SocketAddr) -> u16 {
        let req = MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        });
        ask(sock, to, &req, |m| match m {
            MavMessage::MISSION_COUNT(c) => Some(c.count),
            _ => None,
        })
    }

    fn param(sock: &UdpSocket, to: std::net::SocketAddr, set: Option<f32>) -> f32 {
        let msg = match set {
            Some(v) => MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: v,
                target_system: 1,
                target_component: 1,
                param_id: "CLF_K1".into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }),
            None => MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: 1,
                target_component: 1,
                param_id: "CLF_K1".into(),
            }),
        };
        ask(sock, to, &msg, |m| match m {
            MavMessage::PARAM_VALUE(p) if p.param_id.to_str() == Ok("CLF_K1") => Some(p.param_value),
            _ => None,
        })
    }

    #[test]
    fn run_loads_its_mission_and_keeps_its_parameters() {
        let dir = tempfile::tempdir().unwrap();
        let params = dir.path().join("params.txt");
        let p = params.to_str().unwrap();
        {
            let (_d, sock, to) = start(&["--mission", "examples/square.waypoints", "--params", p]);
            let items = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/square.waypoints"))
                .unwrap()
                .lines()
                .skip(1)
                .filter(|l| !l.trim().is_empty())
                .count();
            assert_eq!(mission_count(&sock, to) as usize, items, "run --mission loads the plan");
            assert_eq!(param(&sock, to, Some(9.0)), 9.0);
            let deadline = Instant::now() + Duration::from_secs(5);
            while !std::fs::read_to_string(&params).is_ok_and(|t| t.contains("CLF_K1 = 9")) {
                assert!(Instant::now() < deadline, "run --params saves a change");
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        let (_d, sock, to) = start(&["--params", p]);
        assert_eq!(param(&sock, to, None), 9.0, "and loads it at the next start");
        assert_eq!(mission_count(&sock, to), 0, "no --mission: no plan");
    }
}
