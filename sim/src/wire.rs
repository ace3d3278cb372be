//! MAVLink on the wire: a pure codec (datagrams and byte streams) and the
//! address syntax both binaries accept. The sockets live in [`crate::link`].

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkVersion};

/// Encode one MAVLink 2 frame.
pub fn encode(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    // Writing into a Vec cannot fail.
    let _ = mavlink::write_versioned_msg(&mut out, MavlinkVersion::V2, header, msg);
    out
}

/// The bytes of one received frame, as the `mavlink` crate parsed them
/// (for the signature check and the .tlog).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RawFrame {
    V1(mavlink::MAVLinkV1MessageRaw),
    V2(mavlink::MAVLinkV2MessageRaw),
}

impl RawFrame {
    /// The frame as it came over the wire (signature included).
    pub fn bytes(&self) -> &[u8] {
        match self {
            RawFrame::V1(f) => f.raw_bytes(),
            RawFrame::V2(f) => f.raw_bytes(),
        }
    }
}

/// One decoded frame: its header, its message and its bytes.
#[derive(Debug, Clone)]
pub struct Frame {
    pub header: MavHeader,
    pub msg: MavMessage,
    pub raw: RawFrame,
    /// A COMMAND_LONG / COMMAND_INT whose command id the common dialect does
    /// not have (the crate cannot decode it): `msg` holds it with the id
    /// replaced by [`UNKNOWN_COMMAND_STAND_IN`], and this is the real id, so
    /// that the command still gets its COMMAND_ACK (UNSUPPORTED, as PX4
    /// answers it) with the id it came with ([`set_command_id`]).
    pub unknown_command: Option<u16>,
}

/// What an unknown command id reaches the vehicle as: a command it does not
/// support (a user command nobody defines), so it is answered UNSUPPORTED
/// through the vehicle's own path (target check, reply to the sender).
pub const UNKNOWN_COMMAND_STAND_IN: mavlink::dialects::common::MavCmd =
    mavlink::dialects::common::MavCmd::MAV_CMD_USER_5;

/// Byte offset of `command` (u16) in COMMAND_LONG's and COMMAND_INT's payloads.
const COMMAND_OFFSET: usize = 28;

impl Frame {
    /// A frame of a raw message the crate has checked (CRC, known id); `None`
    /// when the payload does not parse (but see [`Frame::unknown_command`]).
    pub fn from_raw(raw: mavlink::MAVLinkMessageRaw) -> Option<Frame> {
        let header =
            MavHeader { system_id: raw.system_id(), component_id: raw.component_id(), sequence: raw.sequence() };
        let (msgid, version) = (raw.message_id(), raw.version());
        let (msg, unknown_command) = match <MavMessage as mavlink::Message>::parse(version, msgid, raw.payload()) {
            Ok(m) => (m, None),
            Err(_) if msgid == 75 || msgid == 76 => {
                // MAVLink 2 trims trailing zeros: pad, then read and replace the id
                let mut p = [0u8; 64];
                let n = raw.payload().len().min(p.len());
                p[..n].copy_from_slice(&raw.payload()[..n]);
                let id = u16::from_le_bytes([p[COMMAND_OFFSET], p[COMMAND_OFFSET + 1]]);
                p[COMMAND_OFFSET..COMMAND_OFFSET + 2].copy_from_slice(&(UNKNOWN_COMMAND_STAND_IN as u16).to_le_bytes());
                let m =
                    <MavMessage as mavlink::Message>::parse(version, msgid, &p[..n.max(COMMAND_OFFSET + 2)]).ok()?;
                (m, Some(id))
            }
            Err(_) => return None,
        };
        let raw = match raw {
            mavlink::MAVLinkMessageRaw::V1(f) => RawFrame::V1(f),
            mavlink::MAVLinkMessageRaw::V2(f) => RawFrame::V2(f),
        };
        Some(Frame { header, msg, raw, unknown_command })
    }
}

/// A MAVLink 2 frame of `msg`, marked for signing when `signed` (the
/// signature itself is [`crate::signing::Signing::sign`]'s).
pub fn raw_v2(header: MavHeader, msg: &MavMessage, signed: bool) -> mavlink::MAVLinkV2MessageRaw {
    let mut raw = mavlink::MAVLinkV2MessageRaw::new();
    if signed {
        raw.serialize_message_for_signing(header, msg);
    } else {
        raw.serialize_message(header, msg);
    }
    raw
}

/// Put command id `id` into a COMMAND_ACK frame (its first payload field)
/// and recompute the checksum: the answer to a command the dialect does
/// not know ([`Frame::unknown_command`]). Sign after this, not before.
pub fn set_command_id(raw: &mut mavlink::MAVLinkV2MessageRaw, id: u16) {
    let len = raw.payload_length() as usize;
    let header_len = raw.header().len();
    let buf = raw.as_mut_slice();
    buf[1 + header_len..1 + header_len + 2].copy_from_slice(&id.to_le_bytes());
    let extra = <MavMessage as mavlink::Message>::extra_crc(77);
    let crc = mavlink::calculate_crc(&buf[1..1 + header_len + len], extra);
    buf[1 + header_len + len..1 + header_len + len + 2].copy_from_slice(&crc.to_le_bytes());
}

/// Decode every CRC-valid frame (MAVLink 1 or 2) in `buf`, with its bytes;
/// garbage between or after frames is skipped.
pub fn decode_frames(buf: &[u8]) -> Vec<Frame> {
    let mut out = Vec::new();
    let mut reader = mavlink::MavlinkReader::new(buf);
    // The reader resynchronises on the next magic byte after a bad frame and
    // ends with an I/O error at the end of the buffer.
    for _ in 0..256 {
        match reader.read_any_raw_message::<MavMessage>() {
            Ok(raw) => out.extend(Frame::from_raw(raw)),
            Err(mavlink::error::MessageReadError::Io(_)) => break,
            Err(_) => continue,
        }
    }
    out
}

/// Decode every CRC-valid frame (MAVLink 1 or 2) in `buf`; garbage between
/// or after frames is skipped.
pub fn decode_all(buf: &[u8]) -> Vec<(MavHeader, MavMessage)> {
    decode_frames(buf).into_iter().map(|f| (f.header, f.msg)).collect()
}

/// Frames out of a byte stream that arrives in arbitrary pieces (a TCP
/// connection): bytes are kept until they make a whole frame; a frame
/// whose checksum fails, or bytes that are not one, are skipped one byte
/// at a time to the next magic byte. Pure, and bounded: it never holds
/// more than one frame's worth of bytes between calls.
#[derive(Debug, Default)]
pub struct StreamDecoder {
    buf: Vec<u8>,
}

/// The longest MAVLink frame: a v2 header of 10, 255 payload bytes, the
/// checksum and a signature.
pub const MAX_FRAME_LEN: usize = 10 + 255 + 2 + 13;

impl StreamDecoder {
    /// Add `bytes` and decode every frame they complete into `out`.
    pub fn push(&mut self, bytes: &[u8], out: &mut Vec<Frame>) {
        self.buf.extend_from_slice(bytes);
        let mut at = 0;
        while at < self.buf.len() {
            let rest = &self.buf[at..];
            let len = match rest[0] {
                0xFD if rest.len() >= 3 => 10 + rest[1] as usize + 2 + if rest[2] & 1 != 0 { 13 } else { 0 },
                0xFE if rest.len() >= 2 => 6 + rest[1] as usize + 2,
                0xFD | 0xFE => break, // the length is still to come
                _ => {
                    at += 1;
                    continue;
                }
            };
            if rest.len() < len {
                break;
            }
            let frames = decode_frames(&rest[..len]);
            match frames.into_iter().next() {
                // a whole frame, checksum good: taken
                Some(f) if f.raw.bytes().len() == len => {
                    out.push(f);
                    at += len;
                }
                // not a frame after all (a magic byte inside garbage): resynchronise
                _ => at += 1,
            }
        }
        self.buf.drain(..at);
        // a partial frame is never longer than the longest frame
        if self.buf.len() > MAX_FRAME_LEN {
            let cut = self.buf.len() - MAX_FRAME_LEN;
            self.buf.drain(..cut);
        }
    }

    /// Bytes held for a frame still to complete.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }
}

// Byte streams (serial) are read with the mavlink crate's own
// `MavlinkReader`, which keeps a partial frame across reads and read
// timeouts and resynchronises after garbage (tested below); see `link.rs`.

/// Where a link goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    /// Listen on HOST:PORT, answer whoever sends.
    UdpIn(String),
    /// Send to HOST:PORT from a random local port.
    UdpOut(String),
    /// Bound to `bind`, sending to `remote` from the start, and answering
    /// whoever else sends to `bind` (PX4 SITL's links: bound to 18570+i,
    /// sending to QGroundControl's 14550).
    Udp { bind: String, remote: String },
    /// A serial device at a baud rate.
    Serial { path: String, baud: u32 },
    /// Connect to a TCP server at HOST:PORT (retrying until it listens,
    /// reconnecting after a drop): PX4's way to its simulator.
    Tcp(String),
    /// Listen for TCP connections on HOST:PORT (each one a peer): a PX4
    /// simulator's side, or MAVProxy's and QGroundControl's TCP links.
    TcpIn(String),
}

/// The link forms both binaries accept, for error messages.
pub const ADDRESS_FORMS: &str = "udpin:HOST:PORT, udpout:HOST:PORT, udp:BIND_HOST:BIND_PORT:REMOTE_HOST:REMOTE_PORT, udp://[BIND_HOST]:BIND_PORT@[REMOTE_HOST:REMOTE_PORT] (MAVROS), udp:HOST:PORT (listen, as pymavlink), tcp:HOST:PORT (connect), tcpin:HOST:PORT (listen), serial:PATH:BAUD";

impl Address {
    /// The local UDP port this link binds, if it binds a known one.
    pub fn bound_port(&self) -> Option<u16> {
        let port = |hp: &str| hp.rsplit_once(':').and_then(|(_, p)| p.parse::<u16>().ok());
        match self {
            Address::UdpIn(hp) => port(hp),
            Address::Udp { bind, .. } => port(bind),
            Address::TcpIn(hp) => port(hp),
            _ => None,
        }
    }
}

impl std::fmt::Display for Address {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Address::UdpIn(hp) => write!(f, "udpin:{hp}"),
            Address::UdpOut(hp) => write!(f, "udpout:{hp}"),
            Address::Udp { bind, remote } => write!(f, "udp:{bind}:{remote}"),
            Address::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
            Address::Tcp(hp) => write!(f, "tcp:{hp}"),
            Address::TcpIn(hp) => write!(f, "tcpin:{hp}"),
        }
    }
}

/// `HOST:PORT` checked: a host (empty: `empty_host`, or an error when
/// `None`) and a port in 0..=65535 (`allow_zero`: 0 too, the kernel's pick).
fn host_port(whole: &str, r: &str, empty_host: Option<&str>, allow_zero: bool) -> Result<String, String> {
    let (h, p) = r
        .rsplit_once(':')
        .ok_or_else(|| format!("address `{whole}`: expected HOST:PORT in `{r}` (accepted: {ADDRESS_FORMS})"))?;
    let port = p.parse::<u16>().map_err(|_| format!("address `{whole}`: bad port `{p}` (a number in 1..=65535)"))?;
    if port == 0 && !allow_zero {
        return Err(format!("address `{whole}`: port 0 (a number in 1..=65535)"));
    }
    let h = match (h.is_empty(), empty_host) {
        (false, _) => h,
        (true, Some(d)) => d,
        (true, None) => return Err(format!("address `{whole}`: empty host in `{r}` (accepted: {ADDRESS_FORMS})")),
    };
    Ok(format!("{h}:{port}"))
}

impl std::str::FromStr for Address {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if let Some(rest) = s.strip_prefix("udp://") {
            // MAVROS: udp://[BIND_HOST]:BIND_PORT@[REMOTE_HOST:REMOTE_PORT]
            let (bind, remote) = rest.split_once('@').ok_or_else(|| {
                format!("address `{s}`: expected udp://[BIND_HOST]:BIND_PORT@[REMOTE_HOST:REMOTE_PORT]")
            })?;
            let bind = host_port(s, bind, Some("0.0.0.0"), true)?;
            return Ok(if remote.is_empty() {
                Address::UdpIn(bind)
            } else {
                Address::Udp { bind, remote: host_port(s, remote, None, false)? }
            });
        }
        let (kind, rest) =
            s.split_once(':').ok_or_else(|| format!("address `{s}`: no link kind (accepted: {ADDRESS_FORMS})"))?;
        match kind {
            "udpin" => Ok(Address::UdpIn(host_port(s, rest, None, true)?)),
            "udpout" => Ok(Address::UdpOut(host_port(s, rest, None, false)?)),
            "tcp" | "tcpout" => Ok(Address::Tcp(host_port(s, rest, None, false)?)),
            "tcpin" => Ok(Address::TcpIn(host_port(s, rest, None, true)?)),
            "udp" => match rest.split(':').count() {
                // pymavlink's and MAVProxy's udp:HOST:PORT listens
                2 => Ok(Address::UdpIn(host_port(s, rest, None, true)?)),
                4 => {
                    let mut it = rest.splitn(3, ':');
                    let (bh, bp, remote) = (it.next().unwrap_or(""), it.next().unwrap_or(""), it.next().unwrap_or(""));
                    let bind = host_port(s, &format!("{bh}:{bp}"), None, true)?;
                    Ok(Address::Udp { bind, remote: host_port(s, remote, None, false)? })
                }
                _ => Err(format!(
                    "address `{s}`: expected udp:HOST:PORT or udp:BIND_HOST:BIND_PORT:REMOTE_HOST:REMOTE_PORT"
                )),
            },
            "serial" => {
                let (path, baud) =
                    rest.rsplit_once(':').ok_or_else(|| format!("address `{s}`: expected serial:PATH:BAUD"))?;
                let baud = baud
                    .parse::<u32>()
                    .map_err(|_| format!("address `{s}`: bad baud rate `{baud}` (a number such as 57600)"))?;
                if path.is_empty() || baud == 0 {
                    return Err(format!("address `{s}`: empty path or zero baud (expected serial:PATH:BAUD)"));
                }
                Ok(Address::Serial { path: path.into(), baud })
            }
            other => Err(format!("address `{s}`: unknown link kind `{other}` (accepted: {ADDRESS_FORMS})")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavAutopilot, MavType, HEARTBEAT_DATA};

    #[test]
    fn round_trip_and_garbage() {
        let h = MavHeader { system_id: 1, component_id: 1, sequence: 7 };
        let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            ..Default::default()
        });
        let mut buf = vec![0x00, 0xFD, 0x13];
        buf.extend(encode(h, &msg));
        buf.extend(encode(h, &msg));
        buf.extend([0xFE, 0x01]);
        let got = decode_all(&buf);
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].0, h);
        assert_eq!(got[0].1, msg);
        // each frame comes with its own bytes
        let frames = decode_frames(&buf);
        assert_eq!(frames[1].raw.bytes(), &encode(h, &msg)[..]);
    }

    /// A command id the dialect does not know still decodes (as the stand-in,
    /// with its real id beside it, everything else intact), and an ACK can
    /// carry that id with a valid checksum.
    #[test]
    fn unknown_command_ids_decode_and_can_be_answered() {
        use mavlink::dialects::common::{MavCmd, COMMAND_LONG_DATA};
        let h = MavHeader { system_id: 255, component_id: 190, sequence: 9 };
        let long = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            param1: 1.5,
            target_system: 1,
            target_component: 1,
            confirmation: 2,
            ..Default::default()
        });
        let mut raw = raw_v2(h, &long, false);
        let len = raw.payload_length() as usize;
        let buf = raw.as_mut_slice();
        buf[10 + COMMAND_OFFSET..10 + COMMAND_OFFSET + 2].copy_from_slice(&9999u16.to_le_bytes());
        let crc = mavlink::calculate_crc(&buf[1..10 + len], <MavMessage as mavlink::Message>::extra_crc(76));
        buf[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
        let parsed = <MavMessage as mavlink::Message>::parse(mavlink::MavlinkVersion::V2, 76, raw.payload());
        assert!(parsed.is_err(), "the crate alone cannot decode it");
        let f = decode_frames(raw.raw_bytes());
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].unknown_command, Some(9999));
        let MavMessage::COMMAND_LONG(c) = &f[0].msg else { panic!("{:?}", f[0].msg) };
        assert_eq!((c.command, c.param1, c.target_system, c.confirmation), (UNKNOWN_COMMAND_STAND_IN, 1.5, 1, 2));
        // the answer
        let ack = MavMessage::COMMAND_ACK(mavlink::dialects::common::COMMAND_ACK_DATA {
            command: UNKNOWN_COMMAND_STAND_IN,
            result: mavlink::dialects::common::MavResult::MAV_RESULT_UNSUPPORTED,
            target_system: 255,
            target_component: 190,
            ..Default::default()
        });
        let mut a = raw_v2(h, &ack, false);
        set_command_id(&mut a, 9999);
        assert!(a.has_valid_crc::<MavMessage>());
        assert_eq!(&a.payload()[..3], &[0x0f, 0x27, 3], "id 9999, UNSUPPORTED");
        // and a known id is a plain frame
        assert_eq!(decode_frames(&encode(h, &long))[0].unknown_command, None);
    }

    /// A serial port: bytes in chunks, a read timeout between them.
    struct Trickle(std::collections::VecDeque<Vec<u8>>, bool);

    impl std::io::Read for Trickle {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            self.1 = !self.1;
            if self.1 {
                return Err(std::io::ErrorKind::TimedOut.into());
            }
            let Some(c) = self.0.pop_front() else { return Err(std::io::ErrorKind::UnexpectedEof.into()) };
            buf[..c.len()].copy_from_slice(&c);
            Ok(c.len())
        }
    }

    #[test]
    fn the_stream_reader_keeps_a_frame_across_read_timeouts_and_skips_garbage() {
        let h = MavHeader { system_id: 1, component_id: 1, sequence: 3 };
        let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let mut bytes = vec![0xFD, 0x09, 0x00, 0x55];
        bytes.extend(encode(h, &msg));
        // a false start whose length runs over the next two frames
        bytes.extend([0xFE, 0x22, 0x00]);
        bytes.extend(encode(h, &msg));
        bytes.extend(encode(h, &msg));
        bytes.extend([0u8; 64]);
        let chunks = bytes.chunks(5).map(|c| c.to_vec()).collect();
        let mut r = mavlink::MavlinkReader::new(Trickle(chunks, false));
        let mut got = Vec::new();
        for _ in 0..200 {
            match r.read_any_message::<MavMessage>() {
                Ok(m) => got.push(m),
                Err(mavlink::error::MessageReadError::Io(e)) if e.kind() == std::io::ErrorKind::UnexpectedEof => break,
                Err(_) => continue,
            }
        }
        assert_eq!(got, vec![(h, msg.clone()), (h, msg.clone()), (h, msg)]);
    }

    #[test]
    fn the_stream_decoder_takes_frames_in_any_pieces() {
        let h = MavHeader { system_id: 1, component_id: 1, sequence: 3 };
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let long = MavMessage::COMMAND_LONG(mavlink::dialects::common::COMMAND_LONG_DATA {
            param1: 1.0,
            param7: 7.0,
            ..Default::default()
        });
        let mut bytes = vec![0x00, 0xFD, 0x55];
        bytes.extend(encode(h, &hb));
        bytes.extend([0xFE, 0x22, 0x00]); // a false start
        bytes.extend(encode(h, &long));
        let mut corrupt = encode(h, &hb);
        let n = corrupt.len();
        corrupt[n - 1] ^= 0xFF; // bad checksum: skipped
        bytes.extend(corrupt);
        bytes.extend(encode(h, &hb));
        // a false start claims up to 280 bytes: the frames after it come
        // out once that many have arrived (as MAVLink's own parsers do)
        bytes.extend([0u8; 300]);
        for piece in [1, 2, 3, 7, 64, bytes.len()] {
            let mut d = StreamDecoder::default();
            let mut out = Vec::new();
            for c in bytes.chunks(piece) {
                d.push(c, &mut out);
            }
            let got: Vec<_> = out.iter().map(|f| f.msg.clone()).collect();
            assert_eq!(got, vec![hb.clone(), long.clone(), hb.clone()], "pieces of {piece}");
            assert!(d.pending() <= MAX_FRAME_LEN);
        }
        // garbage alone is not kept
        let mut d = StreamDecoder::default();
        d.push(&[0x00; 5000], &mut Vec::new());
        assert_eq!(d.pending(), 0);
        d.push(&[0xFD; 5000], &mut Vec::new());
        assert!(d.pending() <= MAX_FRAME_LEN);
    }

    #[test]
    fn addresses() {
        assert_eq!("udpin:127.0.0.1:14550".parse(), Ok(Address::UdpIn("127.0.0.1:14550".into())));
        assert_eq!(
            "serial:/dev/ttyUSB0:57600".parse(),
            Ok(Address::Serial { path: "/dev/ttyUSB0".into(), baud: 57600 })
        );
        assert_eq!("tcp:127.0.0.1:4560".parse(), Ok(Address::Tcp("127.0.0.1:4560".into())));
        assert_eq!("tcpin:0.0.0.0:4560".parse(), Ok(Address::TcpIn("0.0.0.0:4560".into())));
        assert!("tcp:127.0.0.1:0".parse::<Address>().is_err(), "nobody listens on port 0");
        assert!("udpin:host:99999".parse::<Address>().is_err());
        assert!("udpout:127.0.0.1:0".parse::<Address>().is_err(), "nobody listens on port 0");
        // both ends, in our spelling and MAVROS's
        let both = Address::Udp { bind: "0.0.0.0:18570".into(), remote: "127.0.0.1:14550".into() };
        assert_eq!("udp:0.0.0.0:18570:127.0.0.1:14550".parse(), Ok(both.clone()));
        assert_eq!(both.to_string().parse(), Ok(both.clone()));
        assert_eq!(both.bound_port(), Some(18570));
        assert_eq!(
            "udp://:14540@127.0.0.1:14557".parse(),
            Ok(Address::Udp { bind: "0.0.0.0:14540".into(), remote: "127.0.0.1:14557".into() })
        );
        assert_eq!("udp://127.0.0.1:14540@".parse(), Ok(Address::UdpIn("127.0.0.1:14540".into())));
        // pymavlink's udp:HOST:PORT listens
        assert_eq!("udp:0.0.0.0:14550".parse(), Ok(Address::UdpIn("0.0.0.0:14550".into())));
        for bad in ["udp:1:2:3", "udp://:14540", "udp://:x@1.2.3.4:5", "udp:a:1:b:70000", "serial:/dev/x:fast", "bogus"]
        {
            let e = bad.parse::<Address>().unwrap_err();
            assert!(e.contains(bad), "{bad}: {e}");
        }
    }
}
