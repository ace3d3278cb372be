//! The fuzz targets' bodies: one function per target, `fn(&[u8])`, that
//! panics when a property fails. The cargo-fuzz binaries
//! (`fuzz/fuzz_targets/*.rs`) call them; `tests/fuzz_regressions.rs` includes
//! this file (`#[path]`) and replays each crash found against the same
//! function, so a regression test and its target can never drift apart.
//!
//! Only `planar_offboard`, `planar_sim` and `mavlink` are used here (the
//! root crate's dependencies), so both builds compile it unchanged.
//!
//! Structured inputs (message sequences) are read with [`Bytes`], which
//! yields zeros once the input is used up; [`Seed`] writes the same format,
//! for the seed corpora (`fuzz/examples/seeds.rs`).
#![allow(dead_code, deprecated)]

use mavlink::dialects::common::*;
use mavlink::{MavHeader, MavlinkVersion, Message, MessageData};
use num_traits::FromPrimitive;
use planar_offboard::config::Config;
use planar_offboard::control::SolverKind;
use planar_offboard::vehicle::mission::{Geo, Item, MissionProtocol, Peer, MAX_ITEMS};
use planar_offboard::vehicle::{mission_file, params, Dest, Mode, Out, Vehicle, VehicleConfig};
use planar_sim::emulator::Emulator;
use planar_sim::wire::{decode_all, encode};
use std::cell::Cell;
use std::rc::Rc;

// ───────────────────────────── input reading ─────────────────────────────

/// The fuzz input as a stream of fields; zeros after its end.
pub struct Bytes<'a>(&'a [u8]);

impl<'a> Bytes<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Bytes(data)
    }
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
    pub fn take(&mut self, n: usize) -> &'a [u8] {
        let (a, b) = self.0.split_at(n.min(self.0.len()));
        self.0 = b;
        a
    }
    pub fn rest(&mut self) -> &'a [u8] {
        self.take(self.0.len())
    }
    fn array<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0u8; N];
        let t = self.take(N);
        a[..t.len()].copy_from_slice(t);
        a
    }
    pub fn u8(&mut self) -> u8 {
        self.array::<1>()[0]
    }
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.array())
    }
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.array())
    }
    pub fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.array())
    }
    pub fn pick<T: Copy>(&mut self, from: &[T]) -> T {
        from[self.u8() as usize % from.len()]
    }
    /// A float the way a ground station might send it: a small number, a
    /// special value (NaN, ±inf, extremes), or raw bits.
    pub fn f32(&mut self) -> f32 {
        match self.u8() % 5 {
            0 => self.u8() as i8 as f32,
            1 => f32::from_bits(self.u32()),
            2 => self.pick(&SPECIAL_F32),
            3 => self.u16() as i16 as f32 / 16.0,
            _ => self.u16() as f32,
        }
    }
}

pub const SPECIAL_F32: [f32; 16] = [
    0.0,
    -0.0,
    1.0,
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::MAX,
    f32::MIN,
    f32::MIN_POSITIVE,
    1e-30,
    21196.0,
    1e7,
    3.0,
    0.5,
    -1.0,
    1000.0,
];

/// The tag of [`Bytes::f32`] that gives a float's raw bits.
const F32_RAW: u8 = 1;

/// A message of one of `ids` (or, for 255, of any id) from its payload
/// bytes, decoded as the frame decoder decodes a CRC-valid frame: the fuzz
/// input never has to get a checksum right.
pub fn message(b: &mut Bytes, ids: &[u32]) -> Option<MavMessage> {
    let sel = b.u8();
    let id = if sel == 255 { b.u32() & 0xff_ffff } else { ids[sel as usize % ids.len()] };
    let len = b.u8() as usize;
    MavMessage::parse(MavlinkVersion::V2, id, b.take(len)).ok()
}

// ─────────────────────────────── seed writing ───────────────────────────────

/// Writes inputs in the format the targets read (for seed corpora).
#[derive(Default)]
pub struct Seed(pub Vec<u8>);

impl Seed {
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    pub fn bytes(&mut self, v: &[u8]) -> &mut Self {
        self.0.extend(v);
        self
    }
    /// A float exactly (the raw-bits tag of [`Bytes::f32`]).
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.u8(F32_RAW).u32(v.to_bits())
    }
    /// The index of `v` in `from`, for [`Bytes::pick`].
    pub fn pick<T: PartialEq>(&mut self, from: &[T], v: &T) -> &mut Self {
        let i = from.iter().position(|x| x == v).expect("seed value is in the list");
        self.u8(i as u8)
    }
    /// A message for [`message`] (by its index in `ids`, else as 255 + id).
    pub fn message(&mut self, ids: &[u32], msg: &MavMessage) -> &mut Self {
        let id = msg.message_id();
        match ids.iter().position(|&x| x == id) {
            Some(i) => self.u8(i as u8),
            None => self.u8(255).u32(id),
        };
        let mut buf = [0u8; 255];
        let n = msg.ser(MavlinkVersion::V2, &mut buf);
        self.u8(n as u8).bytes(&buf[..n])
    }
}

// ───────────────────────────── MAVLink framing ─────────────────────────────

/// CRC-16/MCRF4XX (MAVLink's X.25 checksum), one byte.
fn crc_accumulate(crc: u16, b: u8) -> u16 {
    let mut t = b ^ (crc & 0xff) as u8;
    t ^= t << 4;
    (crc >> 8) ^ ((t as u16) << 8) ^ ((t as u16) << 3) ^ ((t as u16) >> 4)
}

fn crc(data: &[u8], extra: u8) -> u16 {
    let c = data.iter().fold(0xffff, |c, &b| crc_accumulate(c, b));
    crc_accumulate(c, extra)
}

/// Give every frame that starts at a magic byte (and fits) a valid
/// checksum, in place, so mutated frames reach the payload decoder instead
/// of dying at the CRC. Frames are walked as the decoder frames them
/// (MAVLink 1; MAVLink 2 with the SIGNED and SYSID32 flags).
pub fn repair_crcs(buf: &mut [u8]) {
    let mut i = 0;
    while i < buf.len() {
        let (header, msgid, extra_len) = match buf[i] {
            0xFE if i + 6 <= buf.len() => (5, buf[i + 5] as u32, 0),
            0xFD if i + 3 <= buf.len() => {
                let flags = buf[i + 2];
                let header = if flags & 0x02 != 0 { 12 } else { 9 };
                let signature = if flags & 0x01 != 0 { 13 } else { 0 };
                if i + 1 + header > buf.len() {
                    break;
                }
                let id = &buf[i + header - 2..i + header + 1];
                (header, u32::from_le_bytes([id[0], id[1], id[2], 0]), signature)
            }
            _ => {
                i += 1;
                continue;
            }
        };
        let len = buf[i + 1] as usize;
        let end = i + 1 + header + len;
        if end + 2 + extra_len > buf.len() {
            i += 1;
            continue;
        }
        let c = crc(&buf[i + 1..end], MavMessage::extra_crc(msgid));
        buf[end..end + 2].copy_from_slice(&c.to_le_bytes());
        i = end + 2 + extra_len;
    }
}

/// A frame as bytes (MAVLink 2, as the codec writes it) with its header,
/// comparable even when a float field is NaN.
fn canonical(frames: &[(MavHeader, MavMessage)]) -> Vec<(MavHeader, Vec<u8>)> {
    frames.iter().map(|(h, m)| (*h, encode(*h, m))).collect()
}

/// A raw frame the reader checked (CRC, known id) as header and message,
/// as `wire::decode_frames` and `link::read_stream` turn it
/// (`wire::Frame::from_raw`; None: the payload does not parse).
fn parse_raw(raw: mavlink::MAVLinkMessageRaw) -> Option<(MavHeader, MavMessage)> {
    planar_sim::wire::Frame::from_raw(raw).map(|f| (f.header, f.msg))
}

/// Every frame the crate's reader finds in `bytes`, to the end (no cap).
fn read_to_end(bytes: &[u8]) -> Vec<(MavHeader, MavMessage)> {
    let mut r = mavlink::MavlinkReader::new(bytes);
    let mut out = Vec::new();
    // every error consumes at least the byte it started at
    for _ in 0..bytes.len() + 16 {
        match r.read_any_raw_message::<MavMessage>() {
            Ok(raw) => out.extend(parse_raw(raw)),
            Err(mavlink::error::MessageReadError::Io(_)) => break,
            Err(_) => continue,
        }
    }
    out
}

fn fnv1a(data: &[u8]) -> u64 {
    data.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

// ─────────────────────────────── 1. decoders ───────────────────────────────

/// `wire::decode_all` on a datagram. Byte 0 bit 0: repair the checksums
/// first. Checked: no panic; the result is a prefix of what the reader
/// finds to the end (decode_all stops after 256 reads); every decoded frame
/// encodes to a frame that decodes to itself (same header, same bytes).
pub fn wire_datagram(data: &[u8]) {
    let Some((&ctl, rest)) = data.split_first() else { return };
    let mut bytes = rest.to_vec();
    if ctl & 1 == 1 {
        repair_crcs(&mut bytes);
    }
    let got = canonical(&decode_all(&bytes));
    let all = canonical(&read_to_end(&bytes));
    assert!(all.starts_with(&got), "decode_all is not a prefix of the whole read");
    for (h, e) in &got {
        let again = decode_all(e);
        assert_eq!(again.len(), 1, "a decoded frame re-encodes to one frame");
        assert_eq!(canonical(&again), vec![(*h, e.clone())], "re-encoding changes the frame");
    }
}

/// A serial port: the bytes in chunks with a read timeout before some of
/// them, then (the port left open) endless end markers.
struct Port {
    data: Vec<u8>,
    pos: usize,
    rng: u32,
    timeouts: bool,
    end: Vec<u8>,
    end_pos: usize,
    done: Rc<Cell<bool>>,
}

impl std::io::Read for Port {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.rng = self.rng.wrapping_mul(1_103_515_245).wrapping_add(12_345);
        let r = self.rng >> 16;
        if self.timeouts && r & 1 == 1 {
            return Err(std::io::ErrorKind::TimedOut.into());
        }
        if buf.is_empty() {
            return Ok(0);
        }
        let n = buf.len().min(1 + (r as usize >> 1) % 48);
        if self.pos < self.data.len() {
            let n = n.min(self.data.len() - self.pos);
            buf[..n].copy_from_slice(&self.data[self.pos..self.pos + n]);
            self.pos += n;
            self.done.set(self.pos == self.data.len());
            return Ok(n);
        }
        self.done.set(true);
        let n = n.min(self.end.len() - self.end_pos);
        buf[..n].copy_from_slice(&self.end[self.end_pos..self.end_pos + n]);
        self.end_pos = (self.end_pos + n) % self.end.len();
        Ok(n)
    }
}

/// `link::read_stream` (the serial reader) over the bytes in chunks, with
/// read timeouts between some (it sleeps 20 ms on any other read error: the
/// port here never gives one). Byte 0: bit 0 repair checksums, bit 1
/// timeouts; byte 1 seeds the chunk sizes. After the data the port serves a
/// frame that depends on the data (so the input cannot contain it) until
/// `forward` sees it and stops the reader. Checked: no panic, no hang, and
/// the frames read start with exactly those the reader finds in the whole
/// buffer at once (chunking and timeouts lose or add nothing).
pub fn wire_stream(data: &[u8]) {
    let mut b = Bytes::new(data);
    let ctl = b.u8();
    let seed = b.u8();
    let mut bytes = b.rest().to_vec();
    if ctl & 1 == 1 {
        repair_crcs(&mut bytes);
    }
    let whole = canonical(&read_to_end(&bytes));
    let end_header = MavHeader { system_id: 0xEE, component_id: 0xEE, sequence: 0 };
    let end_msg = MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity: MavSeverity::MAV_SEVERITY_DEBUG,
        text: format!("end {:016x}", fnv1a(&bytes)).as_str().into(),
        id: 0,
        chunk_seq: 0,
    });
    let end = encode(end_header, &end_msg);
    let done = Rc::new(Cell::new(bytes.is_empty()));
    let port = Port {
        data: bytes,
        pos: 0,
        rng: seed as u32,
        timeouts: ctl & 2 != 0,
        end: end.clone(),
        end_pos: 0,
        done: done.clone(),
    };
    let mut got = Vec::new();
    planar_sim::link::read_stream(port, |f| {
        let e = encode(f.header, &f.msg);
        if done.get() && f.header == end_header && e == end {
            return false;
        }
        got.push((f.header, e));
        true
    });
    assert!(
        got.starts_with(&whole),
        "the stream read {} frames, the whole buffer {}: chunking changed them",
        got.len(),
        whole.len()
    );
}

/// `wire::StreamDecoder` (the TCP links' reader) fed the bytes in chunks
/// whose sizes come from byte 1 (byte 0 bit 0: repair checksums).
/// Checked: no panic; the frames are the same whatever the chunking (all
/// at once, or byte by byte); it never holds more than one frame's bytes;
/// each frame it gives re-encodes to a frame with a valid checksum.
pub fn tcp_stream(data: &[u8]) {
    let mut b = Bytes::new(data);
    let ctl = b.u8();
    let mut seed = b.u8() as u32 | 1;
    let mut bytes = b.rest().to_vec();
    if ctl & 1 == 1 {
        repair_crcs(&mut bytes);
    }
    let whole = {
        let mut d = planar_sim::wire::StreamDecoder::default();
        let mut out = Vec::new();
        d.push(&bytes, &mut out);
        out.iter().map(|f| (f.header, f.raw.bytes().to_vec())).collect::<Vec<_>>()
    };
    let mut d = planar_sim::wire::StreamDecoder::default();
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12_345);
        let n = ((seed >> 16) as usize % 97 + 1).min(bytes.len() - at);
        d.push(&bytes[at..at + n], &mut out);
        assert!(d.pending() <= planar_sim::wire::MAX_FRAME_LEN, "holds {} bytes", d.pending());
        at += n;
    }
    let chunked: Vec<_> = out.iter().map(|f| (f.header, f.raw.bytes().to_vec())).collect();
    assert_eq!(chunked, whole, "chunking changed the frames");
    for f in &out {
        assert_eq!(planar_sim::wire::decode_frames(f.raw.bytes()).len(), 1, "a frame it gave does not decode alone");
    }
}

// ──────────────────────────── vehicle fixtures ────────────────────────────

/// Messages a ground station sends that the vehicle handles (or might).
pub const GCS_IDS: [u32; 25] = [
    HEARTBEAT_DATA::ID,
    SET_MODE_DATA::ID,
    PARAM_REQUEST_READ_DATA::ID,
    PARAM_REQUEST_LIST_DATA::ID,
    PARAM_SET_DATA::ID,
    MISSION_ITEM_DATA::ID,
    MISSION_REQUEST_DATA::ID,
    MISSION_SET_CURRENT_DATA::ID,
    MISSION_REQUEST_LIST_DATA::ID,
    MISSION_COUNT_DATA::ID,
    MISSION_CLEAR_ALL_DATA::ID,
    MISSION_ACK_DATA::ID,
    MISSION_REQUEST_INT_DATA::ID,
    MISSION_ITEM_INT_DATA::ID,
    COMMAND_INT_DATA::ID,
    COMMAND_LONG_DATA::ID,
    SET_POSITION_TARGET_LOCAL_NED_DATA::ID,
    SET_POSITION_TARGET_GLOBAL_INT_DATA::ID,
    SET_ATTITUDE_TARGET_DATA::ID,
    REQUEST_DATA_STREAM_DATA::ID,
    MANUAL_CONTROL_DATA::ID,
    TIMESYNC_DATA::ID,
    SYSTEM_TIME_DATA::ID,
    COMMAND_ACK_DATA::ID,
    // appended (issue 21): the links' radio throttle
    RADIO_STATUS_DATA::ID,
];

/// Messages a plant sends.
pub const PLANT_IDS: [u32; 8] = [
    ODOMETRY_DATA::ID,
    LOCAL_POSITION_NED_DATA::ID,
    ATTITUDE_DATA::ID,
    HEARTBEAT_DATA::ID,
    HIL_STATE_QUATERNION_DATA::ID,
    EXTENDED_SYS_STATE_DATA::ID,
    // appended (issue 22): the rest of PX4's simulator API
    HIL_SENSOR_DATA::ID,
    HIL_GPS_DATA::ID,
];

/// Commands worth sending (the vehicle's, and some it refuses).
pub const COMMANDS: [MavCmd; 19] = [
    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
    MavCmd::MAV_CMD_DO_SET_MODE,
    MavCmd::MAV_CMD_NAV_TAKEOFF,
    MavCmd::MAV_CMD_NAV_LAND,
    MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MavCmd::MAV_CMD_DO_REPOSITION,
    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
    MavCmd::MAV_CMD_REQUEST_MESSAGE,
    MavCmd::MAV_CMD_MISSION_START,
    MavCmd::MAV_CMD_DO_SET_HOME,
    MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
    MavCmd::MAV_CMD_GET_HOME_POSITION,
    MavCmd::MAV_CMD_DO_CHANGE_SPEED,
    MavCmd::MAV_CMD_NAV_WAYPOINT,
    MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MavCmd::MAV_CMD_NAV_LOITER_UNLIM,
    MavCmd::MAV_CMD_DO_JUMP,
    MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
    MavCmd::MAV_CMD_DO_FLIGHTTERMINATION,
];

/// Mission item commands (the supported ones first, then refused ones; NAV_DELAY, supported since, last).
pub const ITEM_COMMANDS: [MavCmd; 11] = [
    MavCmd::MAV_CMD_NAV_WAYPOINT,
    MavCmd::MAV_CMD_NAV_TAKEOFF,
    MavCmd::MAV_CMD_NAV_LAND,
    MavCmd::MAV_CMD_NAV_LOITER_TIME,
    MavCmd::MAV_CMD_NAV_LOITER_UNLIM,
    MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MavCmd::MAV_CMD_DO_CHANGE_SPEED,
    MavCmd::MAV_CMD_DO_JUMP,
    MavCmd::MAV_CMD_NAV_LOITER_TURNS,
    MavCmd::MAV_CMD_DO_SET_SERVO,
    MavCmd::MAV_CMD_NAV_DELAY,
];

pub const FRAMES: [MavFrame; 8] = [
    MavFrame::MAV_FRAME_LOCAL_NED,
    MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MavFrame::MAV_FRAME_GLOBAL,
    MavFrame::MAV_FRAME_GLOBAL_INT,
    MavFrame::MAV_FRAME_MISSION,
    MavFrame::MAV_FRAME_LOCAL_ENU,
    MavFrame::MAV_FRAME_BODY_FRD,
];

pub const MODES: [Mode; 6] = [Mode::Hold, Mode::Offboard, Mode::Takeoff, Mode::Land, Mode::Mission, Mode::Rtl];

/// A ground station's header (QGC's ids).
pub const GCS_HEADER: MavHeader = MavHeader { system_id: 255, component_id: 190, sequence: 0 };

/// Who a message goes to: mostly the vehicle (1/1), sometimes broadcast or anyone.
fn target(b: &mut Bytes) -> (u8, u8) {
    match b.u8() % 4 {
        0 | 1 => (1, 1),
        2 => (0, 0),
        _ => (b.u8(), b.u8()),
    }
}

/// A coordinate pair of `frame`: near home on the plane, small local
/// metres (×1e4), or anything.
fn xy(b: &mut Bytes, geo: &Geo, frame: MavFrame) -> (i32, i32) {
    let local = matches!(frame, MavFrame::MAV_FRAME_LOCAL_NED | MavFrame::MAV_FRAME_LOCAL_ENU);
    match b.u8() % 4 {
        0 if local => ((b.u16() as i16 as i32) * 100, b.u8() as i8 as i32 * 100),
        0 => ((geo.lat * 1e7) as i32 + (b.u16() as i16 as i32) * 10, (geo.lon * 1e7) as i32 + b.u8() as i8 as i32),
        1 => (b.u32() as i32, b.u32() as i32),
        2 => (0, 0),
        _ => ((b.u16() as i16 as i32) * 10_000, 0),
    }
}

/// A mission item for `seq` (as MISSION_ITEM_INT).
fn item(b: &mut Bytes, geo: &Geo, seq: u16, target: (u8, u8)) -> MISSION_ITEM_INT_DATA {
    let command = b.pick(&ITEM_COMMANDS);
    let frame = b.pick(&FRAMES);
    let (param1, param2, param3, param4) = (b.f32(), b.f32(), b.f32(), b.f32());
    let (x, y) = xy(b, geo, frame);
    let z = b.f32();
    MISSION_ITEM_INT_DATA {
        param1,
        param2,
        param3,
        param4,
        x,
        y,
        z,
        seq,
        command,
        target_system: target.0,
        target_component: target.1,
        frame,
        current: 0,
        autocontinue: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }
}

/// The legacy float form of an item (local m, global deg).
fn legacy(m: &MISSION_ITEM_INT_DATA) -> MISSION_ITEM_DATA {
    let k = if matches!(m.frame, MavFrame::MAV_FRAME_LOCAL_NED | MavFrame::MAV_FRAME_LOCAL_ENU) { 1e-4 } else { 1e-7 };
    MISSION_ITEM_DATA {
        param1: m.param1,
        param2: m.param2,
        param3: m.param3,
        param4: m.param4,
        x: (m.x as f64 * k) as f32,
        y: (m.y as f64 * k) as f32,
        z: m.z,
        seq: m.seq,
        command: m.command,
        target_system: m.target_system,
        target_component: m.target_component,
        frame: m.frame,
        current: m.current,
        autocontinue: m.autocontinue,
        mission_type: m.mission_type,
    }
}

/// Upload a plan of up to 16 items, as a ground station does: COUNT, then
/// each requested item (from the input, made once), until an ACK or the
/// vehicle stops asking. `send` delivers a message and returns the replies.
fn upload(b: &mut Bytes, geo: &Geo, mut send: impl FnMut(&MavMessage) -> Vec<MavMessage>) {
    let ctl = b.u8();
    let n = (ctl % 16) as u16 + 1;
    let legacy_items = ctl & 0x10 != 0;
    let t = target(b);
    let items: Vec<_> = (0..n).map(|seq| item(b, geo, seq, t)).collect();
    let count = if ctl & 0x20 != 0 { b.u16() } else { n };
    let mut replies = send(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count,
        target_system: t.0,
        target_component: t.1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        opaque_id: 0,
    }));
    for _ in 0..2 * n + 4 {
        let seq = replies.iter().find_map(|m| match m {
            MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
            MavMessage::MISSION_REQUEST(r) => Some(r.seq),
            _ => None,
        });
        let Some(it) = seq.and_then(|s| items.get(s as usize)) else { return };
        let msg =
            if legacy_items { MavMessage::MISSION_ITEM(legacy(it)) } else { MavMessage::MISSION_ITEM_INT(it.clone()) };
        replies = send(&msg);
    }
}

/// What every output of the vehicle must satisfy: it encodes to one
/// decodable frame (checked when `decode`), and a setpoint is finite,
/// inside the actuator's range, and zero when disarmed.
fn check_outputs(v: &Vehicle, out: &[Out], decode: bool) {
    let h = MavHeader { system_id: v.cfg.sysid as u32, component_id: v.cfg.compid, sequence: 0 };
    for o in out {
        let frame = encode(h, &o.msg);
        if decode {
            assert_eq!(decode_all(&frame).len(), 1, "output {:?} does not decode", o.msg.message_name());
        }
        if let MavMessage::HIL_ACTUATOR_CONTROLS(c) = &o.msg {
            assert_eq!(o.dest, Dest::Plant, "setpoints go to the plant");
            assert!(c.controls.iter().all(|u| u.is_finite()), "non-finite setpoint {:?}", c.controls);
            assert!((0.0..=1.0).contains(&c.controls[3]), "thrust out of range: {}", c.controls[3]);
            assert!((-1.0..=1.0).contains(&c.controls[1]), "torque out of range: {}", c.controls[1]);
            if !c.mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED) {
                assert!(c.controls.iter().all(|&u| u == 0.0), "disarmed but motors commanded: {:?}", c.controls);
            }
        }
    }
}

/// A vehicle, an emulated plant, and the wall clock.
pub struct World {
    pub v: Vehicle,
    pub emu: Emulator,
    pub now: f64,
    /// Plant steps flown so far (bounded per input).
    pub flown: usize,
    ticks: usize,
}

/// Most plant steps one input may fly (30 s of plant time: a takeoff and
/// a landing, or a short mission).
pub const FLY_BUDGET: usize = 3000;
/// Most operations one input may hold.
pub const MAX_OPS: usize = 512;

impl World {
    pub fn new(solver: SolverKind) -> Self {
        Self::with_config(Config::default(), solver)
    }

    pub fn with_config(config: Config, solver: SolverKind) -> Self {
        let mut v = Vehicle::new(config, VehicleConfig::default(), solver);
        // peers 0 and 1 on a UDP link, peer 2 on a 57600-baud radio link
        // (its budget and RADIO_STATUS throttle in play: `sent` below)
        use planar_offboard::vehicle::links::{LinkMode, LinkTelemetry, UDP_DATARATE};
        v.set_links(vec![
            LinkTelemetry::new(LinkMode::Normal, UDP_DATARATE).sitl_gcs(),
            LinkTelemetry::new(LinkMode::Normal, 2880.0).with_radio_ctl(true),
        ]);
        for peer in 0..3 {
            v.set_peer_link(peer, peer / 2);
        }
        World { v, emu: Emulator::new(Default::default()), now: 0.0, flown: 0, ticks: 0 }
    }

    /// What the shell does with outputs: each frame on a ground-station
    /// link counted against its budget.
    fn sent(&mut self, out: &[Out]) {
        for o in out {
            let n = planar_offboard::vehicle::links::frame_len(&o.msg);
            match o.dest {
                Dest::Link(l) => self.v.sent(l, n, self.now),
                Dest::AllGcs => (0..2).for_each(|l| self.v.sent(l, n, self.now)),
                Dest::Peer(p) => self.v.sent(p / 2, n, self.now),
                Dest::Plant => {}
            }
        }
    }

    pub fn gcs(&mut self, peer: usize, h: MavHeader, msg: &MavMessage) -> Vec<Out> {
        let out = self.v.on_gcs(peer, &h, msg, self.now);
        check_outputs(&self.v, &out, true);
        self.sent(&out);
        out
    }

    /// A plant frame; a state gets at most one setpoint, stamped with its time.
    pub fn plant(&mut self, msg: &MavMessage) -> Vec<Out> {
        let out = self.v.on_plant(msg, self.now);
        check_outputs(&self.v, &out, self.ticks % 8 == 0);
        let setpoints: Vec<_> = out
            .iter()
            .filter_map(|o| match &o.msg {
                MavMessage::HIL_ACTUATOR_CONTROLS(c) => Some(c.time_usec),
                _ => None,
            })
            .collect();
        assert!(setpoints.len() <= 1, "{} setpoints for one state", setpoints.len());
        let time = match msg {
            MavMessage::ODOMETRY(o) => Some(o.time_usec),
            MavMessage::HIL_STATE_QUATERNION(h) => Some(h.time_usec),
            MavMessage::HIL_SENSOR(s) => Some(s.time_usec),
            MavMessage::LOCAL_POSITION_NED(p) => Some(p.time_boot_ms as u64 * 1000),
            _ => None,
        };
        if let Some(&t) = setpoints.first() {
            assert_eq!(Some(t), time, "the setpoint echoes its state's time");
        }
        out
    }

    /// A wall tick (the decode check on every 8th: the same streams each time).
    pub fn tick(&mut self, dt: f64) {
        self.now += dt;
        let out = self.v.tick(self.now);
        check_outputs(&self.v, &out, self.ticks % 8 == 0);
        self.sent(&out);
        self.ticks += 1;
    }

    /// Fly `steps` plant steps of 10 ms in lockstep (the emulator's state
    /// in, its setpoint out, a wall tick each step).
    pub fn fly(&mut self, steps: usize) {
        let steps = steps.min(FLY_BUDGET - self.flown);
        self.flown += steps;
        for _ in 0..steps {
            let state = self.emu.state_message();
            for o in self.plant(&state) {
                if o.dest == Dest::Plant {
                    self.emu.apply(&o.msg);
                }
            }
            self.tick(0.01);
            self.emu.step();
        }
    }

    /// A COMMAND_LONG / COMMAND_INT; one that is for us is acknowledged
    /// exactly once, to its sender.
    fn command(&mut self, b: &mut Bytes, peer: usize) {
        let ctl = b.u8();
        let command = if ctl & 0x80 != 0 {
            MavCmd::from_u16(b.u16()).unwrap_or(MavCmd::MAV_CMD_NAV_WAYPOINT)
        } else {
            COMMANDS[ctl as usize % COMMANDS.len()]
        };
        let t = target(b);
        let p: [f32; 7] = std::array::from_fn(|_| b.f32());
        let msg = if ctl & 0x40 != 0 {
            let frame = b.pick(&FRAMES);
            let (x, y) = xy(b, &self.v.geo(), frame);
            MavMessage::COMMAND_INT(COMMAND_INT_DATA {
                param1: p[0],
                param2: p[1],
                param3: p[2],
                param4: p[3],
                x,
                y,
                z: p[6],
                command,
                target_system: t.0,
                target_component: t.1,
                frame,
                current: 0,
                autocontinue: 0,
            })
        } else {
            planar_offboard::gcs::command_long(command, p, 0)
        };
        let msg = retarget(msg, t);
        let out = self.gcs(peer, GCS_HEADER, &msg);
        let for_us = (t.0 == 0 || t.0 == self.v.cfg.sysid) && (t.1 == 0 || t.1 == self.v.cfg.compid);
        let acks: Vec<_> =
            out.iter().filter(|o| matches!(&o.msg, MavMessage::COMMAND_ACK(a) if a.command == command)).collect();
        if for_us {
            assert_eq!(acks.len(), 1, "{command:?} acknowledged {} times", acks.len());
            assert_eq!(acks[0].dest, Dest::Peer(peer), "the ack goes to the sender");
        } else {
            assert!(acks.is_empty(), "a command for another vehicle was acknowledged");
        }
    }

    fn set_mode(&mut self, b: &mut Bytes, peer: usize) {
        let ctl = b.u8();
        let custom = if ctl & 0x80 != 0 { b.u32() } else { MODES[ctl as usize % MODES.len()].custom_mode() };
        let (main, sub) = ((custom >> 16) & 0xff, custom >> 24);
        let msg = if ctl & 0x40 != 0 {
            MavMessage::SET_MODE(SET_MODE_DATA {
                custom_mode: custom,
                target_system: 1,
                base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            })
        } else {
            planar_offboard::gcs::command_long(
                MavCmd::MAV_CMD_DO_SET_MODE,
                [1.0, main as f32, sub as f32, 0.0, 0.0, 0.0, 0.0],
                0,
            )
        };
        self.gcs(peer, GCS_HEADER, &msg);
    }

    fn position_target(&mut self, b: &mut Bytes, peer: usize) {
        let ctl = b.u8();
        let type_mask = PositionTargetTypemask::from_bits_truncate(match ctl % 4 {
            0 => 0b0000_1111_1111_1000, // position only
            1 => 0b0000_1111_1100_0111, // velocity only
            2 => 0,
            _ => b.u16(),
        });
        let coordinate_frame = if ctl & 0x80 != 0 { b.pick(&FRAMES) } else { MavFrame::MAV_FRAME_LOCAL_NED };
        let time_boot_ms = if ctl & 0x40 != 0 { b.u32() } else { (self.emu.time() * 1000.0) as u32 };
        let t = target(b);
        let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms,
            x: b.f32(),
            y: b.f32(),
            z: b.f32(),
            vx: b.f32(),
            vy: b.f32(),
            vz: b.f32(),
            afx: b.f32(),
            afy: b.f32(),
            afz: b.f32(),
            yaw: b.f32(),
            yaw_rate: b.f32(),
            type_mask,
            target_system: t.0,
            target_component: t.1,
            coordinate_frame,
        });
        self.gcs(peer, GCS_HEADER, &msg);
    }

    fn param(&mut self, b: &mut Bytes, peer: usize) {
        let ctl = b.u8();
        let i = b.u8() as usize % params::count();
        let mut name: [u8; 16] = [0; 16];
        let n = params::name(i).as_bytes();
        name[..n.len()].copy_from_slice(n);
        let msg = match ctl % 4 {
            0 | 1 => MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: b.f32(),
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }),
            2 => MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: b.u16() as i16,
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
            }),
            _ => MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system: 1, target_component: 1 }),
        };
        self.gcs(peer, GCS_HEADER, &msg);
    }

    fn heartbeat(&mut self, peer: usize) {
        let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..Default::default()
        });
        self.gcs(peer, GCS_HEADER, &msg);
    }

    fn upload(&mut self, b: &mut Bytes, peer: usize) {
        let geo = self.v.geo();
        upload(b, &geo, |m| self.gcs(peer, GCS_HEADER, m).into_iter().map(|o| o.msg).collect());
    }

    /// A plant state built from fields (ODOMETRY, LOCAL_POSITION_NED, ATTITUDE).
    fn plant_state(&mut self, b: &mut Bytes) {
        let ctl = b.u8();
        let last = self.v.plant_state().map(|_| self.emu.time_usec).unwrap_or(0);
        let time_usec = match ctl >> 6 {
            0 => last + 10_000,
            1 => last.wrapping_add(b.u16() as u64 * 100),
            2 => last.wrapping_sub(b.u16() as u64 * 100),
            _ => b.u64(),
        };
        let msg = match ctl % 3 {
            0 => {
                let frame = |b: &mut Bytes| match b.u8() {
                    0..=127 => MavFrame::MAV_FRAME_LOCAL_NED,
                    128..=191 => MavFrame::MAV_FRAME_BODY_FRD,
                    v => MavFrame::from_u8(v).unwrap_or(MavFrame::MAV_FRAME_LOCAL_FRD),
                };
                let (frame_id, child_frame_id) = (frame(b), frame(b));
                let mut o = planar_sim::ned::odometry(&planar_sim::State::zeros(), time_usec);
                o.frame_id = frame_id;
                o.child_frame_id = child_frame_id;
                o.x = b.f32();
                o.z = b.f32();
                o.q = [b.f32(), b.f32(), b.f32(), b.f32()];
                o.vx = b.f32();
                o.vz = b.f32();
                o.pitchspeed = b.f32();
                MavMessage::ODOMETRY(o)
            }
            1 => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: (time_usec / 1000) as u32,
                x: b.f32(),
                y: b.f32(),
                z: b.f32(),
                vx: b.f32(),
                vy: b.f32(),
                vz: b.f32(),
            }),
            _ => MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: (time_usec / 1000) as u32,
                roll: b.f32(),
                pitch: b.f32(),
                yaw: b.f32(),
                rollspeed: b.f32(),
                pitchspeed: b.f32(),
                yawspeed: b.f32(),
            }),
        };
        self.plant(&msg);
    }
}

fn retarget(mut msg: MavMessage, t: (u8, u8)) -> MavMessage {
    if let Some(s) = msg.target_system_id_mut() {
        *s = t.0;
    }
    if let Some(c) = msg.target_component_id_mut() {
        *c = t.1;
    }
    msg
}

/// Operations of the vehicle targets (one byte each, then its fields).
pub mod op {
    pub const GCS_RAW: u8 = 0;
    pub const COMMAND: u8 = 1;
    pub const SET_MODE: u8 = 2;
    pub const TARGET: u8 = 3;
    pub const UPLOAD: u8 = 4;
    pub const PARAM: u8 = 5;
    pub const HEARTBEAT: u8 = 6;
    pub const TICK: u8 = 7;
    pub const FLY: u8 = 8;
    pub const PLANT_RAW: u8 = 9;
    pub const PLANT_STATE: u8 = 10;
    pub const COUNT: u8 = 11;
}

/// The solver for the first byte: Clarabel (25 times slower) for 1 only.
fn solver(first: u8) -> SolverKind {
    if first == 1 {
        SolverKind::Clarabel
    } else {
        SolverKind::Exact
    }
}

fn run_ops(b: &mut Bytes, w: &mut World) {
    for _ in 0..MAX_OPS {
        if b.is_empty() {
            break;
        }
        let o = b.u8();
        let peer = (o >> 6) as usize % 3;
        match (o & 0x3f) % op::COUNT {
            op::GCS_RAW => {
                let h = MavHeader { system_id: b.u8() as u32, component_id: b.u8(), sequence: b.u8() };
                if let Some(m) = message(b, &GCS_IDS) {
                    w.gcs(peer, h, &m);
                }
            }
            op::COMMAND => w.command(b, peer),
            op::SET_MODE => w.set_mode(b, peer),
            op::TARGET => w.position_target(b, peer),
            op::UPLOAD => w.upload(b, peer),
            op::PARAM => w.param(b, peer),
            op::HEARTBEAT => w.heartbeat(peer),
            op::TICK => {
                let ms = b.u16() as f64;
                w.tick(ms * 1e-3)
            }
            op::FLY => {
                let n = b.u8() as usize + 1;
                w.fly(n)
            }
            op::PLANT_RAW => {
                if let Some(m) = message(b, &PLANT_IDS) {
                    w.plant(&m);
                }
            }
            _ => w.plant_state(b),
        }
    }
}

// ─────────────────────────────── 2., 3. vehicle ──────────────────────────────

/// `Vehicle::on_gcs` with everything else moving: a sequence of ground
/// station messages (raw payloads of [`GCS_IDS`], commands, mode changes,
/// targets, whole mission uploads, parameters, heart beats) from three
/// peers, wall ticks, and lockstep flight against the emulator (so arming,
/// takeoff, missions, offboard and failsafes run). Byte 0 is not used:
/// the solver is the exact one (Clarabel is 25 times slower and would take
/// the run; `vehicle_plant` has it). Checked: no panic, every output
/// encodes, setpoints finite / in range / zero when disarmed, one ack per
/// command for us.
pub fn vehicle_gcs(data: &[u8]) {
    let mut b = Bytes::new(data);
    b.u8(); // (was the solver; Clarabel is vehicle_plant's)
    let mut w = World::new(SolverKind::Exact);
    run_ops(&mut b, &mut w);
}

/// `Vehicle::on_plant` fed plant frames: ODOMETRY / LOCAL_POSITION_NED /
/// ATTITUDE built from arbitrary floats, frames and times (repeats, going
/// back, jumps, u64 extremes), raw plant payloads, interleaved with the
/// emulator's real states, arming and mode commands so the controller runs
/// armed. Byte 0 = 1: the Clarabel solver. Checked as for [`vehicle_gcs`],
/// plus: one setpoint per state at most, stamped with the state's time.
pub fn vehicle_plant(data: &[u8]) {
    let mut b = Bytes::new(data);
    let solver = solver(b.u8());
    let mut w = World::new(solver);
    for _ in 0..MAX_OPS {
        if b.is_empty() {
            break;
        }
        let o = b.u8();
        match o % 8 {
            0..=2 => w.plant_state(&mut b),
            3 => {
                if let Some(m) = message(&mut b, &PLANT_IDS) {
                    w.plant(&m);
                }
            }
            4 => {
                let n = b.u8() as usize % 64 + 1;
                w.fly(n)
            }
            5 => w.command(&mut b, 0),
            6 => w.set_mode(&mut b, 0),
            _ => {
                let ms = b.u8() as f64;
                w.tick(ms * 1e-3)
            }
        }
    }
}

// ─────────────────────────────── 4. mission ───────────────────────────────

/// Messages of the mission protocol.
pub const MISSION_IDS: [u32; 10] = [
    MISSION_COUNT_DATA::ID,
    MISSION_ITEM_INT_DATA::ID,
    MISSION_ITEM_DATA::ID,
    MISSION_REQUEST_LIST_DATA::ID,
    MISSION_REQUEST_INT_DATA::ID,
    MISSION_REQUEST_DATA::ID,
    MISSION_ACK_DATA::ID,
    MISSION_CLEAR_ALL_DATA::ID,
    MISSION_SET_CURRENT_DATA::ID,
    HEARTBEAT_DATA::ID,
];

/// Items equal field by field, a NaN parameter equal to itself.
fn same_items(a: &[Item], b: &[Item]) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

fn check_protocol(m: &MissionProtocol) {
    let plan = m.plan();
    assert!(plan.len() <= MAX_ITEMS, "{} items stored", plan.len());
    assert!((m.current() as usize) < plan.len() || (plan.is_empty() && m.current() == 0), "current {}", m.current());
    for (i, it) in plan.iter().enumerate() {
        assert_eq!(it.seq as usize, i, "item {i} stored with seq {}", it.seq);
        assert_eq!(it.check_in(&m.geo), Ok(()), "stored item {i} fails its check: {it:?}");
    }
}

/// The mission protocol machine (`MissionProtocol`, pure) fed message
/// sequences from three peers (raw mission payloads, whole uploads with
/// items from the input, loads, set-current) with wall time advancing
/// (timeouts, retries). Checked: no panic; the stored plan has at most
/// MAX_ITEMS items, each in sequence and valid; `current` is inside it;
/// every reply to a message goes to its sender and is addressed to its ids;
/// the plan changes only with an ACCEPTED ack; a sent item is the stored one.
pub fn mission_protocol(data: &[u8]) {
    let mut b = Bytes::new(data);
    let mut m = MissionProtocol::new(Geo::default());
    let mut now = 0.0;
    let peers: [Peer; 3] = [(0, (255, 190)), (1, (255, 190)), (2, (42, 1))];
    let check_sends = |m: &MissionProtocol, peer: Peer, sends: &[(Peer, MavMessage)]| {
        for (p, msg) in sends {
            assert_eq!(*p, peer, "a reply to {peer:?} went to {p:?}");
            assert_eq!(msg.target_system_id(), Some(peer.1 .0), "{msg:?}");
            assert_eq!(msg.target_component_id(), Some(peer.1 .1), "{msg:?}");
            if let MavMessage::MISSION_ITEM_INT(d) = msg {
                let it = m.plan().get(d.seq as usize).expect("a sent item is a stored one");
                assert_eq!((d.command, d.frame, d.x, d.y), (it.command, it.frame, it.x, it.y));
                assert_eq!(d.z.to_bits(), it.z.to_bits());
            }
        }
    };
    for _ in 0..MAX_OPS {
        if b.is_empty() {
            break;
        }
        let o = b.u8();
        let peer = peers[(o >> 6) as usize % 3];
        let version = m.version;
        match o % 6 {
            0..=1 => {
                let Some(msg) = message(&mut b, &MISSION_IDS) else { continue };
                let sends = m.handle(peer, &msg, now);
                check_sends(&m, peer, &sends);
                if m.version != version {
                    let accepted = sends.iter().any(|(_, s)| {
                        matches!(s, MavMessage::MISSION_ACK(a) if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED)
                    });
                    assert!(accepted, "the plan changed without an ACCEPTED ack");
                }
            }
            2 => {
                let geo = m.geo;
                upload(&mut b, &geo, |msg| {
                    let sends = m.handle(peer, msg, now);
                    check_sends(&m, peer, &sends);
                    now += 0.01;
                    sends.into_iter().map(|(_, s)| s).collect()
                });
            }
            3 => {
                now += b.u16() as f64 * 1e-3;
                let sends = m.tick(now);
                if let Some(&(p, _)) = sends.first() {
                    check_sends(&m, p, &sends);
                }
            }
            4 => {
                let seq = b.u16();
                assert_eq!(m.set_current(seq), (seq as usize) < m.plan().len());
            }
            _ => {
                let n = b.u8() as usize % 8;
                let geo = m.geo;
                let items: Vec<Item> = (0..n)
                    .map(|s| {
                        let d = item(&mut b, &geo, s as u16, (1, 1));
                        Item {
                            seq: d.seq,
                            frame: d.frame,
                            command: d.command,
                            autocontinue: d.autocontinue,
                            params: [d.param1, d.param2, d.param3, d.param4],
                            x: d.x,
                            y: d.y,
                            z: d.z,
                        }
                    })
                    .collect();
                let before = m.plan().to_vec();
                if m.load(items.clone()).is_ok() {
                    assert!(same_items(m.plan(), &items), "a load stored other items");
                } else {
                    assert!(same_items(m.plan(), &before), "a refused load changed the plan");
                }
            }
        }
        check_protocol(&m);
    }
}

// ─────────────────────────────── 5. readers ───────────────────────────────

/// `mission_file::parse` (QGC WPL 110 and .plan JSON) on any text. Checked:
/// no panic; a parsed file's items are numbered in order; `check` and
/// `table` run on it; loading it into a vehicle either fails or stores
/// exactly its items.
pub fn mission_file(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let Ok(file) = mission_file::parse(&text) else { return };
    for (i, it) in file.items.iter().enumerate() {
        assert_eq!(it.seq as usize, i % 65536, "item {i} has seq {}", it.seq);
    }
    let geo = Geo::default();
    let _ = mission_file::table(&file, &geo);
    let checked = mission_file::check(&file, &geo);
    let mut v = Vehicle::new(Config::default(), VehicleConfig::default(), SolverKind::Exact);
    match v.load_mission(&file) {
        Ok(()) => {
            assert!(checked.is_ok(), "loaded a file that check() refuses");
            assert!(same_items(v.mission.plan(), &file.items), "the loaded plan is not the file's");
        }
        Err(_) => assert!(v.mission.plan().is_empty(), "a refused file left items"),
    }
}

fn param_rows_equal(a: &Config, b: &Config) -> bool {
    params::all().iter().all(|s| s.get(a).to_bits() == s.get(b).to_bits() || s.get(a) == s.get(b))
}

/// `params::apply_text` (the `--params FILE` reader) on any text, onto the
/// default config. Checked: no panic; on error nothing changed; on success
/// the config is valid, and the text the daemon saves for it
/// (`params::to_text`) loads back onto the default config to the same
/// parameters (what a restart does).
pub fn params_text(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let mut c = Config::default();
    match params::apply_text(&text, &mut c) {
        Err(_) => assert_eq!(c, Config::default(), "a refused file changed the config"),
        Ok(()) => {
            c.validate().expect("an applied params file leaves a valid config");
            let saved = params::to_text(&c);
            let mut again = Config::default();
            if let Err(e) = params::apply_text(&saved, &mut again) {
                panic!("the saved parameters do not load back: {e}\n{saved}");
            }
            assert!(param_rows_equal(&again, &c), "the saved parameters load back different");
        }
    }
}

/// `Config::from_toml_str` (the `--config FILE` reader) on any text.
/// Checked: no panic; an accepted config is valid, serialises back to TOML
/// that reads to the same config, its parameter text (`--params FILE`, as
/// the daemon saves it) loads back onto it unchanged, and a vehicle with it
/// arms and takes off for half a second against the emulator with
/// setpoints as [`vehicle_gcs`] checks them.
pub fn config_toml(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let Ok(c) = Config::from_toml_str(&text, "fuzz.toml") else { return };
    c.validate().expect("an accepted config is valid");
    let toml = toml::to_string(&c).expect("a config serialises");
    let back = Config::from_toml_str(&toml, "again.toml").expect("a serialised config reads back");
    assert_eq!(back, c, "TOML round trip changed the config");
    let saved = params::to_text(&c);
    let mut again = c;
    if let Err(e) = params::apply_text(&saved, &mut again) {
        panic!("the saved parameters do not load back onto their own config: {e}");
    }
    assert_eq!(again, c);
    let mut w = World::with_config(c, SolverKind::Exact);
    w.fly(1);
    // NAV_TAKEOFF's param7 NaN: to MIS_TAKEOFF_ALT
    for (command, p7) in [(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0), (MavCmd::MAV_CMD_NAV_TAKEOFF, f32::NAN)] {
        let msg = planar_offboard::gcs::command_long(command, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, p7], 0);
        w.gcs(0, GCS_HEADER, &msg);
    }
    w.fly(50);
}

// ───────────────────────────── 6. sensor path ─────────────────────────────

use planar_offboard::control::nav::{
    GnssFix as NavFix, ImuSample as NavImu, NavEstimate, NavFilter, NavParams, NavReject,
};
use planar_sim::px4sim::{self, Origin};

/// Most IMU samples one [`sensor_path`] input may feed (30 s at 100 Hz).
pub const SENSOR_BUDGET: usize = 3000;

/// HIL_SENSOR `fields_updated` sets [`sensor_path`] picks from (else raw
/// bits): planar-sim's and the MuJoCo bridge's full set, PX4 gazebo's IMU
/// only, with the magnetometer, with the baro, the three planar fields alone.
pub const SENSOR_FIELD_SETS: [u32; 6] = [px4sim::SENSOR_FIELDS, 0x1FFF, 0x3F, 0x3F | 0x1C0, 0x3F | 0x1A00, 0x15];

/// HIL_GPS eph/epv (cm) [`sensor_path`] picks from (else raw): good,
/// excellent, zero (unsaid), the last usable, too poor, unknown.
pub const SENSOR_EPH: [u16; 6] = [100, 30, 0, 9998, 9999, u16::MAX];

/// Headings of the plane (MIS_PLANE_HDG, deg) the origin is taken with.
pub const SENSOR_HEADINGS: [f64; 4] = [0.0, 90.0, -33.3, 180.0];

/// EKF2_GPS_DELAY (ms, `nav.gps_delay`) the filter is made with: the
/// default, and its range's ends and middle.
pub const SENSOR_GPS_DELAYS: [f64; 4] = [110.0, 0.0, 300.0, 50.0];

/// HIL_SENSOR `fields_updated` bits of the barometer (abs_pressure,
/// pressure_alt), as src/vehicle/nav.rs feeds it.
const BARO_BITS: u32 = (1 << 9) | (1 << 11);

/// A jump back in plant time larger than this restarts the filter, as
/// src/vehicle/nav.rs does (`vehicle::control::RESTART_BACK_USEC`).
const RESTART_BACK_USEC: u64 = 1_000_000;

/// The vehicle's sensor path (src/vehicle/nav.rs `on_hil_sensor`,
/// `on_hil_gps`) without the vehicle: the decoders, the origin from the
/// first 3D fix, the filter.
struct SensorPath {
    nav: NavFilter,
    params: NavParams,
    origin: Origin,
    origin_set: bool,
    last_imu_usec: Option<u64>,
    /// The input's clock (µs).
    t: u64,
    /// The thrust and torque the controller applied (None: on the ground).
    applied: Option<(f64, f64)>,
    /// What was fed to this filter (since its last restart).
    fed_imu: u64,
    fed_gnss: u64,
    fed_baro: u64,
    samples: usize,
}

fn check_estimate(e: Option<NavEstimate>, what: &str) {
    let Some(e) = e else { return };
    let finite = e.state.iter().all(|v| v.is_finite())
        && e.disturbance.iter().all(|v| v.is_finite())
        && e.accel_bias.iter().all(|v| v.is_finite())
        && e.gyro_bias.is_finite()
        && e.baro_bias.is_finite()
        && e.pos_sd.iter().all(|v| v.is_finite())
        && e.vel_sd.iter().all(|v| v.is_finite())
        && e.theta_sd.is_finite();
    assert!(finite, "the {what} estimate is not finite: {e:?}");
}

/// A sensor value: `nominal` (tag 0), a little off it (1: ± 1.27 in
/// steps of 0.01), else any float [`Bytes::f32`] gives (NaN, ±inf, raw bits).
fn sensor_f32(b: &mut Bytes, nominal: f32) -> f32 {
    match b.u8() % 3 {
        0 => nominal,
        1 => nominal + b.u8() as i8 as f32 * 0.01,
        _ => b.f32(),
    }
}

impl SensorPath {
    fn new(heading_deg: f64, gps_delay_ms: f64, gnss_error_modelled: bool) -> Self {
        let mut c = Config::default();
        c.nav.gps_delay = gps_delay_ms;
        if gnss_error_modelled {
            (c.nav.gps_gm_h, c.nav.gps_gm_v, c.nav.gps_gm_tau) = (0.011, 0.022, 0.6);
        }
        let params = NavParams::for_config(&c.model, &c.nav);
        SensorPath {
            nav: NavFilter::new(params),
            params,
            origin: Origin { heading_deg, ..Origin::default() },
            origin_set: false,
            last_imu_usec: None,
            t: 0,
            applied: None,
            fed_imu: 0,
            fed_gnss: 0,
            fed_baro: 0,
            samples: 0,
        }
    }

    /// The next message time: a usual step forward (tags 0–3, with up to
    /// 255 µs of jitter), a long one, back a little or a lot, the same
    /// again, or anywhere (u64 extremes included).
    fn time(&mut self, b: &mut Bytes) -> u64 {
        self.t = match b.u8() % 8 {
            k @ 0..=3 => self.t.saturating_add([10_000, 4_000, 2_000, 20_000][k as usize] + b.u8() as u64),
            4 => self.t.saturating_add(b.u32() as u64),
            5 => self.t.saturating_sub(b.u16() as u64),
            6 => self.t,
            _ => {
                let raw = b.u64();
                b.pick(&[0, u64::MAX, u64::MAX - 1, self.t.saturating_sub(RESTART_BACK_USEC + 1), raw])
            }
        };
        self.t
    }

    /// The filter's counters say that what was fed is all it was given,
    /// and its estimates are finite.
    fn check(&self) {
        let s = self.nav.status();
        assert_eq!(s.imu_accepted + s.imu_rejected + s.imu_gaps, self.fed_imu, "IMU samples counted: {s:?}");
        assert_eq!(s.gnss_received + s.gnss_refused, self.fed_gnss, "GNSS fixes counted: {s:?}");
        assert_eq!(s.baro_received + s.baro_refused, self.fed_baro, "baro samples counted: {s:?}");
        check_estimate(self.nav.estimate(), "output");
        check_estimate(self.nav.delayed(), "delayed");
    }

    /// HIL_SENSOR as `on_hil_sensor` takes it: decoded, and only what
    /// `imu_of` accepts goes into the filter (the baro once the origin is set).
    fn hil_sensor(&mut self, m: &HIL_SENSOR_DATA) {
        let Ok(imu) = px4sim::imu_of(m) else { return };
        let [fx, fz] = imu.specific_force;
        let norm = (fx * fx + fz * fz).sqrt();
        assert!(
            norm.is_finite() && norm <= px4sim::MAX_SPECIFIC_FORCE && imu.pitch_rate.abs() <= px4sim::MAX_RATE,
            "imu_of accepted {imu:?} from {m:?}"
        );
        assert!(imu.baro_alt.is_none_or(f64::is_finite), "imu_of accepted a baro altitude {imu:?}");
        assert_eq!((imu.time_usec, imu.fields_updated), (m.time_usec, m.fields_updated.bits()));
        self.samples += 1;
        // (saturating: near u64::MAX the vehicle's `time_usec + RESTART_BACK_USEC` overflows)
        if self.last_imu_usec.is_some_and(|prev| imu.time_usec.saturating_add(RESTART_BACK_USEC) < prev) {
            self.nav = NavFilter::new(self.params);
            self.last_imu_usec = None;
            (self.fed_imu, self.fed_gnss, self.fed_baro) = (0, 0, 0);
        }
        let sample = NavImu { t_usec: imu.time_usec, fx, fz, q: imu.pitch_rate };
        self.fed_imu += 1;
        let r = self.nav.imu(&sample, self.applied);
        assert!(
            !matches!(r, Err(NavReject::NotFinite(_))),
            "imu_of accepted what the filter finds not finite: {sample:?}"
        );
        let accepted = r.is_ok();
        if accepted {
            self.last_imu_usec = Some(imu.time_usec);
        }
        if let (true, true, Some(alt)) = (accepted, self.origin_set, imu.baro_alt) {
            if imu.fields_updated & BARO_BITS != 0 {
                self.fed_baro += 1;
                let r = self.nav.baro(imu.time_usec, alt - self.origin.alt);
                assert!(
                    !matches!(r, Err(NavReject::NotFinite(_))),
                    "a baro altitude {alt} the filter finds not finite"
                );
            }
        }
        while self.nav.take_event().is_some() {}
        self.check();
    }

    /// HIL_GPS as `on_hil_gps` takes it: the first 3D fix sets the origin
    /// (when its lat/lon are a place), only what `gnss_of` accepts and has a
    /// velocity goes into the filter, stamped with the time it is received.
    fn hil_gps(&mut self, m: &HIL_GPS_DATA) {
        if !self.origin_set && m.fix_type >= 3 {
            let (lat, lon, alt) = (m.lat as f64 * 1e-7, m.lon as f64 * 1e-7, m.alt as f64 * 1e-3);
            if lat.abs() <= 90.0 && lon.abs() <= 180.0 {
                self.origin = Origin { lat, lon, alt, ..self.origin };
            }
            self.origin_set = true;
        }
        let Ok(fix) = px4sim::gnss_of(m, &self.origin) else { return };
        let fields = [fix.x, fix.altitude, fix.eph, fix.epv];
        assert!(fields.iter().all(|v| v.is_finite()), "gnss_of accepted {fix:?} from {m:?}");
        assert!(
            fix.x.abs() <= px4sim::MAX_RANGE && fix.altitude.abs() <= px4sim::MAX_RANGE,
            "gnss_of accepted a fix beyond its range: {fix:?}"
        );
        assert!(fix.fix_type >= 2 && fix.eph < 99.99 && fix.epv < 99.99, "gnss_of accepted {fix:?}");
        let Some([vx, vy]) = fix.velocity else { return };
        assert!(vx.is_finite() && vy.is_finite(), "gnss_of accepted a velocity {fix:?}");
        let t_usec = self.last_imu_usec.unwrap_or(fix.time_usec).max(fix.time_usec);
        let f = NavFix { t_usec, x: fix.x, alt: fix.altitude, vx, vy, eph: fix.eph, epv: fix.epv, sacc: f64::NAN };
        self.fed_gnss += 1;
        let r = self.nav.gnss(&f);
        assert!(!matches!(r, Err(NavReject::NotFinite(_))), "gnss_of accepted what the filter finds not finite: {f:?}");
        while self.nav.take_event().is_some() {}
        self.check();
    }

    /// A HIL_SENSOR from the input: each field near hover or anything.
    fn sensor_op(&mut self, b: &mut Bytes) {
        let time_usec = self.time(b);
        let fields = match b.u8() {
            k @ 0..=127 => SENSOR_FIELD_SETS[k as usize % SENSOR_FIELD_SETS.len()],
            _ => b.u32(),
        };
        let alt = 488.0 + b.u8() as i8 as f32;
        let m = HIL_SENSOR_DATA {
            time_usec,
            xacc: sensor_f32(b, 0.0),
            yacc: sensor_f32(b, 0.0),
            zacc: sensor_f32(b, -9.81),
            xgyro: sensor_f32(b, 0.0),
            ygyro: sensor_f32(b, 0.0),
            zgyro: sensor_f32(b, 0.0),
            xmag: 0.2154,
            ymag: 0.0068,
            zmag: 0.4262,
            abs_pressure: sensor_f32(b, px4sim::pressure_hpa(alt as f64) as f32),
            diff_pressure: 0.0,
            pressure_alt: sensor_f32(b, alt),
            temperature: 15.0,
            fields_updated: HilSensorUpdatedFlags::from_bits_retain(fields),
            id: 0,
        };
        self.hil_sensor(&m);
    }

    /// A HIL_GPS from the input: near the origin or anywhere, any fix
    /// type, accuracy, velocity and satellites.
    fn gps_op(&mut self, b: &mut Bytes) {
        let time_usec = self.time(b);
        let (lat0, lon0) = ((self.origin.lat * 1e7).round() as i32, (self.origin.lon * 1e7).round() as i32);
        let near = |b: &mut Bytes, v0: i32| match b.u8() % 3 {
            0 => v0.wrapping_add(b.u8() as i8 as i32),
            1 => v0.wrapping_add(b.u16() as i16 as i32 * 256),
            _ => b.u32() as i32,
        };
        let lat = near(b, lat0);
        let lon = near(b, lon0);
        let alt = near(b, (self.origin.alt * 1e3).round() as i32);
        let fix_type = match b.u8() % 4 {
            0 | 1 => 3,
            2 => b.pick(&[0, 1, 2, 4, 5, 6, 8]),
            _ => b.u8(),
        };
        let acc = |b: &mut Bytes| match b.u8() {
            k @ 0..=191 => SENSOR_EPH[k as usize % SENSOR_EPH.len()],
            _ => b.u16(),
        };
        let (eph, epv) = (acc(b), acc(b));
        let vel = match b.u8() % 4 {
            0..=2 => 0,
            _ => b.pick(&[u16::MAX, u16::MAX - 1, 100]),
        };
        let speed = |b: &mut Bytes| match b.u8() % 4 {
            0 | 1 => b.u8() as i8 as i16,
            2 => b.pick(&[i16::MAX, i16::MIN, i16::MAX - 1, i16::MIN + 1]),
            _ => b.u16() as i16,
        };
        let (vn, ve, vd) = (speed(b), speed(b), speed(b));
        let satellites_visible = b.pick(&[10, 0, u8::MAX, 4]);
        let m = HIL_GPS_DATA {
            time_usec,
            lat,
            lon,
            alt,
            eph,
            epv,
            vel,
            vn,
            ve,
            vd,
            cog: u16::MAX,
            fix_type,
            satellites_visible,
            ..Default::default()
        };
        self.hil_gps(&m);
    }

    /// A stretch of plausible flight: `n` HIL_SENSORs of a hover at
    /// (x, alt) every 4 or 10 ms (planar-sim's messages), with a HIL_GPS
    /// of that position every 200 ms, measured 110 ms before it is sent
    /// (PX4's gazebo): the filter starts, aligns and fuses, so that what
    /// follows meets a converged filter.
    fn hover_op(&mut self, b: &mut Bytes) {
        let n = b.u8() as usize + 1;
        let dt = b.pick(&[10_000u64, 4_000]);
        let x = planar_sim::State::new(b.u8() as i8 as f64, b.u8() as f64 * 0.1, 0.0, 0.0, 0.0, 0.0);
        let g = self.params.gravity;
        for _ in 0..n {
            if self.samples >= SENSOR_BUDGET {
                return;
            }
            self.t = self.t.saturating_add(dt);
            let m = px4sim::hil_sensor(&x, [0.0, 0.0], g, &self.origin, self.t);
            self.hil_sensor(&m);
            if self.t % 200_000 < dt {
                let m = px4sim::hil_gps(&x, &self.origin, self.t.saturating_sub(110_000));
                self.hil_gps(&m);
            }
        }
    }
}

/// The sensor path of a vehicle flown from PX4's simulator API
/// (src/vehicle/nav.rs): HIL_SENSOR and HIL_GPS with any field values (any
/// f32 bits, NaN and ±inf included; any fields_updated, fix_type, eph/epv,
/// velocity; times forward, repeated, back a little and a lot, and to the
/// u64 extremes), between stretches of plausible hover, decoded by
/// `px4sim::imu_of` / `gnss_of`, and what they accept fed to a
/// `NavFilter` (made as the vehicle makes it, with the plane's heading and
/// EKF2_GPS_DELAY from the input's first two bytes) as the vehicle feeds it
/// (the baro once an origin is set, the fix stamped with the last IMU time,
/// a new filter when time jumps back more than 1 s), with the thrust and
/// torque applied in flight or none.
/// Checked: no panic; what the decoders accept is finite and in their
/// ranges; the filter never finds it not finite; its counters account for
/// exactly what it was fed (nothing the decoders refused); every estimate
/// (output and delayed) is finite.
pub fn sensor_path(data: &[u8]) {
    let mut b = Bytes::new(data);
    let heading = b.pick(&SENSOR_HEADINGS);
    // EKF2_GPS_DELAY from the byte's value, and from its top bit the GNSS
    // error taken for white (EKF2's) or modelled as its Gauss–Markov states
    // (planar-sim's tuning, analysis::nav_bench::tuned): inputs written
    // before the second choice keep their meaning
    let k = b.u8();
    let delay = SENSOR_GPS_DELAYS[k as usize % SENSOR_GPS_DELAYS.len()];
    let gm = k >= 128;
    let mut p = SensorPath::new(heading, delay, gm);
    for _ in 0..MAX_OPS {
        if b.is_empty() || p.samples >= SENSOR_BUDGET {
            break;
        }
        match b.u8() % 8 {
            0..=2 => p.sensor_op(&mut b),
            3 | 4 => p.gps_op(&mut b),
            5 | 6 => p.hover_op(&mut b),
            _ => {
                // the controller's output over what follows: on the ground
                // (none), hover, or anything it can command (0 to 40 N, ±20 N·m)
                p.applied = match b.u8() % 3 {
                    0 => None,
                    1 => Some((9.81, 0.0)),
                    _ => Some((b.u8() as f64 / 255.0 * 40.0, b.u8() as i8 as f64 / 127.0 * 20.0)),
                };
            }
        }
    }
}
