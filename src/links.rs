//! The daemon's links as a user names them, and PX4 SITL's layout of them
//! per instance (`ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink`):
//! instance i has sysid i+1, a GCS link bound to 18570+i sending to
//! QGroundControl's 127.0.0.1:14550, an API (offboard) link bound to
//! 14580+i sending to 127.0.0.1:14540+i (MAVSDK's and MAVROS's default),
//! and its simulator at 4560+i. Pure: parsing and the defaults; the
//! sockets are [`planar_sim::link`]'s.

use crate::vehicle::links::{serial_datarate, LinkMode, LinkTelemetry, UDP_DATARATE};
use planar_sim::wire::Address;

pub use planar_sim::cli::{parse_instance, port_taken, sim_link, MAX_INSTANCE};

/// What a ground-station link is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// A ground station's (QGroundControl, MAVProxy, scripts): PX4's
    /// normal mode by default.
    Gcs,
    /// An API's or onboard computer's (MAVSDK, MAVROS): PX4's onboard mode.
    Api,
}

impl Role {
    pub fn name(self) -> &'static str {
        match self {
            Role::Gcs => "GCS",
            Role::Api => "API",
        }
    }
}

/// A ground-station link: where, what for, and its options
/// (`ADDRESS[,mode=normal|onboard][,rate=BYTES_PER_S][,radio_ctl=on|off]`).
#[derive(Debug, Clone, PartialEq)]
pub struct LinkSpec {
    pub address: Address,
    pub role: Role,
    /// The streams it carries (default: the role's).
    pub mode: Option<LinkMode>,
    /// Its data-rate budget in bytes/s (default: serial baud/20, half the
    /// line, as PX4; UDP 4,000,000, as PX4 SITL's `-r 4000000`).
    pub rate: Option<f64>,
    /// Slow the streams on RADIO_STATUS (default: on for serial, as PX4's
    /// MAV_x_RADIO_CTL; off for UDP, as PX4 SITL's links).
    pub radio_ctl: Option<bool>,
}

/// The options a link takes, for error messages.
pub const LINK_OPTIONS: &str = "mode=normal|onboard, rate=BYTES_PER_S, radio_ctl=on|off";

impl From<Address> for LinkSpec {
    fn from(address: Address) -> Self {
        LinkSpec { address, role: Role::Gcs, mode: None, rate: None, radio_ctl: None }
    }
}

impl LinkSpec {
    pub fn with_role(mut self, role: Role) -> Self {
        self.role = role;
        self
    }

    pub fn mode(&self) -> LinkMode {
        self.mode.unwrap_or(match self.role {
            Role::Gcs => LinkMode::Normal,
            Role::Api => LinkMode::Onboard,
        })
    }

    /// The data rate in force (bytes/s).
    pub fn datarate(&self) -> f64 {
        self.rate.unwrap_or(match self.address {
            Address::Serial { baud, .. } => serial_datarate(baud),
            _ => UDP_DATARATE,
        })
    }

    /// The link's telemetry as the vehicle keeps it. A UDP link in normal
    /// mode is PX4 SITL's GCS link, with its 50 Hz position and attitude.
    pub fn telemetry(&self) -> LinkTelemetry {
        let serial = matches!(self.address, Address::Serial { .. });
        let t = LinkTelemetry::new(self.mode(), self.datarate()).with_radio_ctl(self.radio_ctl.unwrap_or(serial));
        if self.mode() == LinkMode::Normal && !serial {
            t.sitl_gcs()
        } else {
            t
        }
    }
}

impl std::fmt::Display for LinkSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({} link, {} mode, {} B/s)", self.address, self.role.name(), self.mode().name(), self.datarate())
    }
}

impl std::str::FromStr for LinkSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let mut parts = s.split(',');
        let address: Address = parts.next().unwrap_or("").parse()?;
        let mut spec = LinkSpec::from(address);
        for opt in parts {
            let (k, v) = opt
                .split_once('=')
                .ok_or_else(|| format!("link `{s}`: option `{opt}` is not KEY=VALUE (accepted: {LINK_OPTIONS})"))?;
            match k {
                "mode" => spec.mode = Some(v.parse().map_err(|e| format!("link `{s}`: {e}"))?),
                "rate" => {
                    let r = v.parse::<f64>().ok().filter(|r| r.is_finite() && *r >= 10.0 && *r <= 10_000_000.0);
                    spec.rate = Some(r.ok_or_else(|| {
                        format!("link `{s}`: rate `{v}`: expected bytes per second from 10 to 10000000")
                    })?);
                }
                "radio_ctl" => {
                    spec.radio_ctl = Some(match v {
                        "on" | "1" | "true" => true,
                        "off" | "0" | "false" => false,
                        _ => return Err(format!("link `{s}`: radio_ctl `{v}`: expected on or off")),
                    })
                }
                _ => return Err(format!("link `{s}`: unknown option `{k}` (accepted: {LINK_OPTIONS})")),
            }
        }
        Ok(spec)
    }
}

/// PX4 SITL's GCS link of instance `i`: bound to 18570+i on every
/// address, sending to 127.0.0.1:14550.
pub fn gcs_link(i: u16) -> LinkSpec {
    LinkSpec::from(Address::Udp { bind: format!("0.0.0.0:{}", 18570 + i), remote: "127.0.0.1:14550".into() })
}

/// PX4 SITL's API (offboard) link of instance `i`: bound to 14580+i,
/// sending to 127.0.0.1:14540+i (14549 past instance 9, as PX4, so that
/// it never reaches QGroundControl's 14550).
pub fn api_link(i: u16) -> LinkSpec {
    let remote = if i > 9 { 14549 } else { 14540 + i };
    LinkSpec::from(Address::Udp { bind: format!("0.0.0.0:{}", 14580 + i), remote: format!("127.0.0.1:{remote}") })
        .with_role(Role::Api)
}

/// The plant link of instance `i`: the daemon sends to 127.0.0.1:4560+i.
pub fn plant_link(i: u16) -> Address {
    Address::UdpOut(format!("127.0.0.1:{}", 4560 + i))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instances_lay_out_as_px4_sitl() {
        assert_eq!(
            gcs_link(0).address,
            Address::Udp { bind: "0.0.0.0:18570".into(), remote: "127.0.0.1:14550".into() }
        );
        assert_eq!(
            api_link(2).address,
            Address::Udp { bind: "0.0.0.0:14582".into(), remote: "127.0.0.1:14542".into() }
        );
        // past 9 the API link's remote stays below QGroundControl's port
        assert_eq!(api_link(12).address.to_string(), "udp:0.0.0.0:14592:127.0.0.1:14549");
        assert_eq!(plant_link(3), Address::UdpOut("127.0.0.1:4563".into()));
        assert_eq!(sim_link(3), Address::UdpIn("127.0.0.1:4563".into()));
        assert_eq!((gcs_link(0).mode(), api_link(0).mode()), (LinkMode::Normal, LinkMode::Onboard));
        assert_eq!(parse_instance("249"), Ok(249));
        for bad in ["250", "-1", "x", ""] {
            assert!(parse_instance(bad).unwrap_err().contains("0 to 249"), "{bad}");
        }
    }

    #[test]
    fn link_options_parse_and_bad_ones_are_named() {
        let s: LinkSpec = "serial:/dev/ttyUSB0:57600".parse().unwrap();
        assert_eq!(s.datarate(), 2880.0, "half the line, as PX4");
        assert!(s.telemetry().radio_ctl, "serial links throttle on RADIO_STATUS");
        let s: LinkSpec = "udpin:0.0.0.0:14550,mode=onboard,rate=20000,radio_ctl=on".parse().unwrap();
        assert_eq!((s.mode(), s.datarate(), s.radio_ctl), (LinkMode::Onboard, 20000.0, Some(true)));
        assert_eq!("udpout:127.0.0.1:1".parse::<LinkSpec>().unwrap().datarate(), UDP_DATARATE);
        for (bad, says) in [
            ("udpin:0.0.0.0:1,mode=fast", "normal or onboard"),
            ("udpin:0.0.0.0:1,rate=0", "10 to 10000000"),
            ("udpin:0.0.0.0:1,rate=nan", "10 to 10000000"),
            ("udpin:0.0.0.0:1,speed=3", "unknown option"),
            ("udpin:0.0.0.0:1,radio_ctl", "KEY=VALUE"),
            ("sctp:1.2.3.4:5", "unknown link kind"),
        ] {
            let e = bad.parse::<LinkSpec>().unwrap_err();
            assert!(e.contains(says) && !e.contains('\n'), "{bad}: {e}");
        }
    }

    #[test]
    fn a_taken_port_says_who_usually_holds_it() {
        let e = port_taken("GCS link", &gcs_link(1).address, 1).unwrap();
        assert!(e.contains("udp port 18571") && e.contains("instance 1") && e.contains("--instance N"), "{e}");
        let qgc = Address::UdpIn("0.0.0.0:14550".into());
        assert!(port_taken("GCS link", &qgc, 0).unwrap().contains("QGroundControl"));
        let sim = Address::TcpIn("127.0.0.1:4562".into());
        assert!(port_taken("plant link", &sim, 0).unwrap().contains("tcp port 4562"), "a TCP listener says tcp");
        assert_eq!(port_taken("plant link", &plant_link(0), 0), None, "udpout binds no known port");
        assert!(!e.contains('\n'));
    }
}
