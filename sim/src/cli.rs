//! What both binaries' command lines share: number-pair arguments and the
//! log set-up.

use std::io::IsTerminal;

/// `A,B` as two finite numbers (`--wind FX,FY`, `--gust AMPLITUDE,PERIOD`).
pub fn parse_pair(s: &str) -> Result<[f64; 2], String> {
    let v: Vec<f64> =
        s.split(',').map(|p| p.trim().parse::<f64>().map_err(|e| format!("`{s}`: {e}"))).collect::<Result<_, _>>()?;
    match v.as_slice() {
        [a, b] if a.is_finite() && b.is_finite() => Ok([*a, *b]),
        _ => Err(format!("expected two finite numbers A,B, got `{s}`")),
    }
}

/// The highest PX4 SITL instance: PX4's MAV_SYS_ID is at most 250, and
/// instance i is sysid i+1.
pub const MAX_INSTANCE: u16 = 249;

/// An instance number as the command line gives it (`--instance`, PX4's
/// `px4 -i`).
pub fn parse_instance(s: &str) -> Result<u16, String> {
    s.parse::<u16>().ok().filter(|i| *i <= MAX_INSTANCE).ok_or_else(|| {
        format!("instance `{s}`: expected 0 to {MAX_INSTANCE} (PX4's px4 -i; the sysid is instance + 1)")
    })
}

/// The emulator's link of instance `i`: it listens on 127.0.0.1:4560+i
/// (PX4 SITL's simulator port).
pub fn sim_link(i: u16) -> crate::wire::Address {
    crate::wire::Address::UdpIn(format!("127.0.0.1:{}", 4560 + i))
}

/// The command line parsed, or one line on stderr and exit code 2 (clap's
/// own error is several: the message, tips, the usage); `--help` and
/// `--version` print as clap prints them.
pub fn parse_or_exit<T: clap::Parser>(program: &str) -> T {
    match T::try_parse() {
        Ok(t) => t,
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            eprintln!("{program}: {}", one_line(&e.to_string()));
            std::process::exit(2);
        }
    }
}

/// A clap error's lines up to its usage, as one line.
fn one_line(text: &str) -> String {
    text.lines()
        .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
        .map(|l| l.trim())
        .filter(|l| !l.is_empty())
        .map(|l| l.strip_prefix("error: ").unwrap_or(l))
        .collect::<Vec<_>>()
        .join("; ")
}

/// The one line a taken port gets at start: which port of which link,
/// what usually holds it, and the flag to use; `None` for a link that
/// binds no port of its own (udpout, tcp, serial).
pub fn port_taken(what: &str, address: &crate::wire::Address, instance: u16) -> Option<String> {
    let port = address.bound_port()?;
    let proto = if matches!(address, crate::wire::Address::TcpIn(_)) { "tcp" } else { "udp" };
    let holder = match port {
        14550 => "QGroundControl listens there: a vehicle sends to 14550, it does not bind it".to_string(),
        14540..=14549 => "MAVSDK or MAVROS listens there: the API link sends to it, it does not bind it".to_string(),
        p @ 18570..=18819 => {
            format!("the GCS link of instance {}: another planar-offboard or a PX4 SITL holds it", p - 18570)
        }
        p @ 14580..=14829 => {
            format!("the API link of instance {}: another planar-offboard or a PX4 SITL holds it", p - 14580)
        }
        p @ 4560..=4809 => format!("the simulator of instance {}: another planar-sim or simulator holds it", p - 4560),
        _ => "another program holds it".to_string(),
    };
    Some(format!(
        "{what} {address}: {proto} port {port} is taken ({holder}); start this one with --instance N (this is instance {instance}), or name the link yourself"
    ))
}

/// Log to stderr at `RUST_LOG` (default `info`), in colour only when stderr
/// is a terminal (no ANSI codes in files and pipes).
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clap_errors_become_one_line() {
        let e = "error: the following required arguments were not provided:\n  <SCENARIO>\n\nUsage: x <SCENARIO>\n\nFor more information, try '--help'.\n";
        assert_eq!(one_line(e), "the following required arguments were not provided:; <SCENARIO>");
    }

    #[test]
    fn pairs() {
        assert_eq!(parse_pair("1,-2.5"), Ok([1.0, -2.5]));
        assert_eq!(parse_pair(" 3 , 4 "), Ok([3.0, 4.0]));
        for bad in ["1", "1,2,3", "a,1", "inf,0", "1,nan"] {
            assert!(parse_pair(bad).is_err(), "{bad}");
        }
    }
}
