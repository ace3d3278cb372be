//! MAVLink on the wire: a pure codec (datagrams and byte streams) and the
//! address syntax both binaries accept. The sockets live in [`crate::link`].

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkVersion};

/// MAVLink's checksum (CRC-16/MCRF4XX, the X.25 CRC) over `data` and then
/// the message's CRC_EXTRA byte: what `mavlink::calculate_crc` computes,
/// with the `crc` crate's slice-by-16 tables (the crate's own takes a byte
/// at a time, several times slower, and a lockstep step pays it for every
/// frame on both ends: `cargo bench --bench wire`). Pinned against the
/// crate's in the tests below.
pub fn checksum(data: &[u8], extra_crc: u8) -> u16 {
    let mut d = MAVLINK_CRC.digest();
    d.update(data);
    d.update(&[extra_crc]);
    d.finalize()
}

static MAVLINK_CRC: crc::Crc<u16, crc::Table<16>> = crc::Crc::<u16, crc::Table<16>>::new(&crc::CRC_16_MCRF4XX);

/// MAVLink 2 header bytes after the magic byte (no 32-bit system id).
const V2_HEADER: usize = 9;
/// Incompatibility flags: the frame is signed (13 bytes after the
/// checksum); its system id has 32 bits (3 more header bytes).
const IFLAG_SIGNED: u8 = 0x01;
const IFLAG_SYSID32: u8 = 0x02;

/// Encode one MAVLink 2 frame.
pub fn encode(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    encode_into(&mut out, header, msg);
    out
}

/// Append one MAVLink 2 frame of `msg` to `out`: the bytes
/// `mavlink::write_versioned_msg` writes (the tests compare them), with
/// [`checksum`] (a system id above 255 takes the crate's own path).
pub fn encode_into(out: &mut Vec<u8>, header: MavHeader, msg: &MavMessage) {
    use mavlink::Message;
    if header.system_id > u8::MAX as u32 {
        // Writing into a Vec cannot fail.
        let _ = mavlink::write_versioned_msg(out, MavlinkVersion::V2, header, msg);
        return;
    }
    let start = out.len();
    out.resize(start + 1 + V2_HEADER + 255, 0);
    let n = msg.ser(MavlinkVersion::V2, &mut out[start + 1 + V2_HEADER..]);
    let id = msg.message_id().to_le_bytes();
    out[start..start + 1 + V2_HEADER].copy_from_slice(&[
        mavlink::MAV_STX_V2,
        n as u8,
        0,
        0,
        header.sequence,
        header.system_id as u8,
        header.component_id,
        id[0],
        id[1],
        id[2],
    ]);
    let end = start + 1 + V2_HEADER + n;
    let crc = checksum(&out[start + 1..end], MavMessage::extra_crc(msg.message_id()));
    out.truncate(end);
    out.extend_from_slice(&crc.to_le_bytes());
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

/// The length of the frame `rest` starts with, from its header (`None`:
/// not a magic byte; `Some(None)`: the length is still to come).
/// As the crate's frame decoder: a MAVLink 2 header with an
/// incompatibility flag it does not know is not a frame.
fn frame_len(rest: &[u8]) -> Option<Option<usize>> {
    match rest.first()? {
        &mavlink::MAV_STX_V2 if rest.len() >= 3 => {
            let flags = rest[2];
            if flags & !(IFLAG_SIGNED | IFLAG_SYSID32) != 0 {
                return None;
            }
            let header = V2_HEADER + if flags & IFLAG_SYSID32 != 0 { 3 } else { 0 };
            Some(Some(1 + header + rest[1] as usize + 2 + if flags & IFLAG_SIGNED != 0 { 13 } else { 0 }))
        }
        &mavlink::MAV_STX if rest.len() >= 2 => Some(Some(6 + rest[1] as usize + 2)),
        &mavlink::MAV_STX_V2 | &mavlink::MAV_STX => Some(None),
        _ => None,
    }
}

/// One whole frame (`bytes` is exactly its length by its header), its
/// checksum checked against its message's CRC_EXTRA as the crate's reader
/// checks it: `Err` when it fails (not a frame), else the frame when its
/// payload parses (a frame that does not parse is still a frame: the
/// reader skips all of it). A MAVLink 2 frame with a 32-bit system id
/// takes the crate's reader.
fn frame_of(bytes: &[u8]) -> Result<Option<Frame>, ()> {
    use mavlink::Message;
    let (end, id, v1) = match bytes[0] {
        mavlink::MAV_STX_V2 if bytes[2] & !IFLAG_SIGNED == 0 => {
            (1 + V2_HEADER + bytes[1] as usize, u32::from_le_bytes([bytes[7], bytes[8], bytes[9], 0]), false)
        }
        mavlink::MAV_STX => (6 + bytes[1] as usize, bytes[5] as u32, true),
        _ => {
            return match mavlink::MavlinkReader::new(bytes).read_any_raw_message::<MavMessage>() {
                Ok(raw) if raw_len(&raw) == bytes.len() => Ok(Frame::from_raw(raw)),
                _ => Err(()),
            }
        }
    };
    if checksum(&bytes[1..end], MavMessage::extra_crc(id)) != u16::from_le_bytes([bytes[end], bytes[end + 1]]) {
        return Err(());
    }
    let raw = if v1 {
        let mut a = mavlink::MAVLinkV1MessageRaw::new().into_inner();
        a.get_mut(..bytes.len()).ok_or(())?.copy_from_slice(bytes);
        mavlink::MAVLinkMessageRaw::V1(mavlink::MAVLinkV1MessageRaw::from_bytes_unparsed(a))
    } else {
        let mut a = mavlink::MAVLinkV2MessageRaw::new().into_inner();
        a.get_mut(..bytes.len()).ok_or(())?.copy_from_slice(bytes);
        mavlink::MAVLinkMessageRaw::V2(mavlink::MAVLinkV2MessageRaw::from_bytes_unparsed(a))
    };
    Ok(Frame::from_raw(raw))
}

fn raw_len(raw: &mavlink::MAVLinkMessageRaw) -> usize {
    match raw {
        mavlink::MAVLinkMessageRaw::V1(f) => f.raw_bytes().len(),
        mavlink::MAVLinkMessageRaw::V2(f) => f.raw_bytes().len(),
    }
}

/// Decode the frames in `buf` from `at` on into `out`: a whole frame with
/// a good checksum is taken, anything else skipped a byte at a time to the
/// next magic byte. Returns where an incomplete frame starts (or the end).
fn scan(buf: &[u8], mut at: usize, out: &mut Vec<Frame>) -> usize {
    while at < buf.len() {
        let rest = &buf[at..];
        let len = match frame_len(rest) {
            Some(Some(len)) => len,
            Some(None) => break, // the length is still to come
            None => {
                at += 1;
                continue;
            }
        };
        if rest.len() < len {
            break;
        }
        match frame_of(&rest[..len]) {
            Ok(f) => {
                out.extend(f);
                at += len;
            }
            // not a frame after all (a magic byte inside garbage, a bad
            // checksum): resynchronise
            Err(()) => at += 1,
        }
    }
    at
}

/// Decode every CRC-valid frame (MAVLink 1 or 2) in `buf` (a datagram),
/// with its bytes; garbage between or after frames is skipped.
pub fn decode_frames(buf: &[u8]) -> Vec<Frame> {
    let mut out = Vec::new();
    scan(buf, 0, &mut out);
    out
}

/// [`decode_frames`] with the crate's own reader (the rare frames the
/// fast path leaves to it, and the reference the tests compare with).
pub fn decode_frames_with_reader(buf: &[u8]) -> Vec<Frame> {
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
        if self.buf.is_empty() {
            // the usual case (a read of whole frames): decoded in place
            let at = scan(bytes, 0, out);
            self.keep(&bytes[at..]);
            return;
        }
        self.buf.extend_from_slice(bytes);
        let at = scan(&self.buf, 0, out);
        self.buf.drain(..at);
        let cut = self.buf.len().saturating_sub(MAX_FRAME_LEN);
        self.buf.drain(..cut);
    }

    /// Hold `rest` (the start of a frame) for the next push; a partial
    /// frame is never longer than the longest frame.
    fn keep(&mut self, rest: &[u8]) {
        let cut = rest.len().saturating_sub(MAX_FRAME_LEN);
        self.buf.clear();
        self.buf.extend_from_slice(&rest[cut..]);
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

    /// Every message of the dialect, with its default (all-zero) fields and
    /// with fields parsed from pseudo-random bytes (where they parse).
    fn every_message() -> Vec<MavMessage> {
        use mavlink::Message;
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut out = Vec::new();
        for id in 0..=u16::MAX as u32 {
            let Some(m) = MavMessage::default_message_from_id(id) else { continue };
            out.push(m);
            for _ in 0..4 {
                let bytes: Vec<u8> = (0..255).map(|_| rng.gen()).collect();
                if let Ok(m) = MavMessage::parse(MavlinkVersion::V2, id, &bytes) {
                    out.push(m);
                }
            }
        }
        out
    }

    #[test]
    fn the_checksum_is_the_crates() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for n in 0..300 {
            let data: Vec<u8> = (0..n).map(|_| rng.gen()).collect();
            let extra: u8 = rng.gen();
            assert_eq!(checksum(&data, extra), mavlink::calculate_crc(&data, extra), "{n} bytes");
        }
        // MAVLink's check value: "123456789" is 0x6F91 under CRC-16/MCRF4XX
        // (the extra byte is one more byte of data)
        assert_eq!(checksum(b"12345678", b'9'), 0x6F91);
    }

    #[test]
    fn encoding_writes_the_crates_bytes_for_every_message() {
        let msgs = every_message();
        assert!(msgs.len() > 300, "{} messages", msgs.len());
        for (i, m) in msgs.iter().enumerate() {
            let h = MavHeader { system_id: (i % 256) as u32, component_id: (i % 7) as u8, sequence: i as u8 };
            let mut want = Vec::new();
            mavlink::write_versioned_msg(&mut want, MavlinkVersion::V2, h, m).unwrap();
            assert_eq!(encode(h, m), want, "{m:?}");
        }
        // a 32-bit system id: the crate's own path
        let h = MavHeader { system_id: 70_000, component_id: 1, sequence: 0 };
        let mut want = Vec::new();
        mavlink::write_versioned_msg(&mut want, MavlinkVersion::V2, h, &msgs[0]).unwrap();
        assert_eq!(encode(h, &msgs[0]), want);
    }

    #[test]
    fn decoding_finds_what_the_crates_reader_finds() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let msgs = every_message();
        let key = crate::signing::Key { secret: [9; 32], timestamp: 0 };
        let mut signer = crate::signing::Signing::new(Some(key));
        for (i, chunk) in msgs.chunks(5).enumerate() {
            let mut buf = Vec::new();
            for (k, m) in chunk.iter().enumerate() {
                let h = MavHeader { system_id: 1 + k as u32, component_id: 1, sequence: i as u8 };
                match (i + k) % 4 {
                    0 => buf.extend(encode(h, m)),
                    1 => mavlink::write_versioned_msg(&mut buf, MavlinkVersion::V1, h, m).map(|_| ()).unwrap_or(()),
                    2 => buf.extend(signer.encode(h, m, 1, 1000 + i as u64)),
                    _ => buf.extend((0..rng.gen_range(0..20)).map(|_| rng.gen::<u8>())),
                }
            }
            // now and then a flipped byte: that frame (and only it) is lost
            if i % 3 == 0 && !buf.is_empty() {
                let at = rng.gen_range(0..buf.len());
                buf[at] ^= 1 << rng.gen_range(0..8);
            }
            let fast: Vec<_> =
                decode_frames(&buf).into_iter().map(|f| (f.header, format!("{:?}", f.msg), f.raw)).collect();
            let slow: Vec<_> = decode_frames_with_reader(&buf)
                .into_iter()
                .map(|f| (f.header, format!("{:?}", f.msg), f.raw))
                .collect();
            assert_eq!(fast, slow, "chunk {i}");
            // the stream decoder, fed in pieces, finds the same
            let mut dec = StreamDecoder::default();
            let mut got = Vec::new();
            let mut rest = &buf[..];
            while !rest.is_empty() {
                let n = rng.gen_range(1..=rest.len().min(100));
                dec.push(&rest[..n], &mut got);
                rest = &rest[n..];
            }
            let streamed: Vec<_> = got.into_iter().map(|f| (f.header, format!("{:?}", f.msg), f.raw)).collect();
            assert_eq!(streamed, slow, "chunk {i}, streamed");
        }
    }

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
