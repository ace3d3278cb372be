//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>):
//! the key file as PX4 stores it, the check of every incoming frame and the
//! signature of every outgoing one. Pure: the caller passes the time (as a
//! signing timestamp, [`timestamp_from_unix_us`]); the file I/O is the
//! daemon's. The SHA-256 signature itself is the `mavlink` crate's
//! (`mav2-message-signing`).
//!
//! With a key:
//! - a MAVLink 2 frame is accepted when its signature is valid and its
//!   timestamp is newer than the last one of its stream (link id, system id,
//!   component id); a stream not seen before is accepted when it is at most
//!   one minute behind our own timestamp (the spec's rule);
//! - unsigned frames are dropped except HEARTBEAT and RADIO_STATUS
//!   ([`ACCEPTED_UNSIGNED`]), and MAVLink 1 frames are dropped whatever
//!   they hold (they cannot be signed: accepting them would be a downgrade,
//!   CVE-2020-10283);
//! - outgoing frames are signed, with a timestamp that rises by at least one
//!   per frame and never falls below the wall clock or anything seen.
//!
//! Without a key every frame is accepted and nothing is signed.

use crate::wire::RawFrame;
use mavlink::dialects::common::{MavMessage, SETUP_SIGNING_DATA};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, Message};
use std::collections::HashMap;

/// Bytes of a key file: the 32-byte secret, then the timestamp as 8 bytes
/// little-endian (PX4's `mavlink/mavlink-key`).
pub const KEY_FILE_LEN: usize = 40;
/// 10 µs units in one minute: how far behind our timestamp a new stream may be.
pub const NEW_STREAM_WINDOW: u64 = 60 * 100_000;
/// Most streams remembered; beyond it the one with the oldest timestamp is
/// forgotten (it then has to be within [`NEW_STREAM_WINDOW`] again).
pub const MAX_STREAMS: usize = 256;
/// Message ids accepted unsigned while signing is on: HEARTBEAT (so that a
/// ground station without the key can still see and be seen) and
/// RADIO_STATUS (a radio modem cannot sign).
pub const ACCEPTED_UNSIGNED: [u32; 2] = [0, 109];
const IFLAG_SIGNED: u8 = 0x01;
/// Seconds from the Unix epoch to 2015-01-01 00:00:00 UTC, where signing
/// timestamps start.
const EPOCH_2015: u64 = 1_420_070_400;

/// A signing timestamp (10 µs units since 2015-01-01) from microseconds since
/// the Unix epoch.
pub fn timestamp_from_unix_us(unix_us: u64) -> u64 {
    unix_us.saturating_sub(EPOCH_2015 * 1_000_000) / 10
}

/// A secret key and the timestamp stored with it. `Debug` never shows the secret.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Key {
    pub secret: [u8; 32],
    pub timestamp: u64,
}

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Key").field("secret", &"<redacted>").field("timestamp", &self.timestamp).finish()
    }
}

/// Why a key file cannot be used.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum KeyFileError {
    #[error(
        "a signing key file holds {KEY_FILE_LEN} bytes (32-byte key, 8-byte little-endian timestamp), this one {0}"
    )]
    Length(usize),
}

impl Key {
    /// The key of a key file: `None` for an empty file or for the all-zero
    /// key with timestamp 0, which PX4 and the spec take as "signing off".
    pub fn from_file_bytes(bytes: &[u8]) -> Result<Option<Key>, KeyFileError> {
        if bytes.is_empty() {
            return Ok(None);
        }
        if bytes.len() != KEY_FILE_LEN {
            return Err(KeyFileError::Length(bytes.len()));
        }
        let mut secret = [0u8; 32];
        secret.copy_from_slice(&bytes[..32]);
        let mut ts = [0u8; 8];
        ts.copy_from_slice(&bytes[32..]);
        Ok(Key::new(secret, u64::from_le_bytes(ts)))
    }

    /// A key, or `None` for the all-zero key with timestamp 0 (off).
    pub fn new(secret: [u8; 32], timestamp: u64) -> Option<Key> {
        (timestamp != 0 || secret != [0; 32]).then_some(Key { secret, timestamp })
    }

    /// The 40 bytes of the key file.
    pub fn to_file_bytes(&self) -> [u8; KEY_FILE_LEN] {
        let mut out = [0u8; KEY_FILE_LEN];
        out[..32].copy_from_slice(&self.secret);
        out[32..].copy_from_slice(&self.timestamp.to_le_bytes());
        out
    }
}

/// What became of an incoming frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Signed with our key, in order.
    Signed,
    /// Unsigned, and let in: signing is off, or it is a message on the
    /// unsigned list.
    Unsigned,
    /// Dropped.
    Drop(DropReason),
}

impl Verdict {
    pub fn accepted(self) -> bool {
        !matches!(self, Verdict::Drop(_))
    }
}

/// Why an incoming frame was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    /// Unsigned while signing is on.
    Unsigned,
    /// A MAVLink 1 frame while signing is on.
    Mavlink1,
    /// Signed, but not with our key (or altered).
    BadSignature,
    /// Not newer than the last frame of its stream.
    Replay,
    /// A new stream more than a minute behind our timestamp.
    StaleStream,
}

/// Why a SETUP_SIGNING was not applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SetupRefusal {
    #[error("signing: no key file configured (--signing FILE)")]
    NotConfigured,
    #[error("signing: key change refused while armed")]
    Armed,
    #[error("signing: key change must be signed with the current key")]
    NotSigned,
    #[error("signing: SETUP_SIGNING for another system")]
    OtherSystem,
}

/// The signing state of a set of links that share one key (all ground-station
/// links, or the plant link).
#[derive(Debug)]
pub struct Signing {
    key: Option<[u8; 32]>,
    /// Our timestamp: the highest sent or accepted, never below the wall clock.
    timestamp: u64,
    /// The last timestamp of each stream (signature link id, sysid, compid).
    streams: HashMap<(u8, u32, u8), u64>,
}

impl Signing {
    /// Signing with `key` (off with `None`).
    pub fn new(key: Option<Key>) -> Self {
        Self { key: key.map(|k| k.secret), timestamp: key.map_or(0, |k| k.timestamp), streams: HashMap::new() }
    }

    /// Whether a key is set (incoming frames checked, outgoing signed).
    pub fn enabled(&self) -> bool {
        self.key.is_some()
    }

    /// The key and our current timestamp, to persist (`None` when off).
    pub fn key(&self) -> Option<Key> {
        self.key.map(|secret| Key { secret, timestamp: self.timestamp })
    }

    /// Our current timestamp.
    pub fn timestamp(&self) -> u64 {
        self.timestamp
    }

    /// Check an incoming frame at signing time `now`.
    pub fn check(&mut self, frame: &RawFrame, now: u64) -> Verdict {
        let Some(secret) = self.key else { return Verdict::Unsigned };
        self.timestamp = self.timestamp.max(now);
        let v2 = match frame {
            RawFrame::V1(_) => return Verdict::Drop(DropReason::Mavlink1),
            RawFrame::V2(v2) => v2,
        };
        if v2.incompatibility_flags() & IFLAG_SIGNED == 0 {
            return if ACCEPTED_UNSIGNED.contains(&v2.message_id()) {
                Verdict::Unsigned
            } else {
                Verdict::Drop(DropReason::Unsigned)
            };
        }
        let mut expected = [0u8; 6];
        v2.calculate_signature(&secret, &mut expected);
        if expected != v2.signature_value() {
            return Verdict::Drop(DropReason::BadSignature);
        }
        let ts = v2.signature_timestamp();
        let stream = (v2.signature_link_id(), v2.system_id(), v2.component_id());
        match self.streams.get(&stream) {
            Some(&last) if ts <= last => return Verdict::Drop(DropReason::Replay),
            Some(_) => {}
            None if ts.saturating_add(NEW_STREAM_WINDOW) < self.timestamp => {
                return Verdict::Drop(DropReason::StaleStream)
            }
            None => {
                if self.streams.len() >= MAX_STREAMS {
                    if let Some(oldest) = self.streams.iter().min_by_key(|(_, t)| **t).map(|(k, _)| *k) {
                        self.streams.remove(&oldest);
                    }
                }
            }
        }
        self.streams.insert(stream, ts);
        self.timestamp = self.timestamp.max(ts);
        Verdict::Signed
    }

    /// Encode `msg` as a MAVLink 2 frame, signed with `link_id` at signing
    /// time `now` when a key is set, plain otherwise.
    pub fn encode(&mut self, header: MavHeader, msg: &MavMessage, link_id: u8, now: u64) -> Vec<u8> {
        if self.key.is_none() {
            return crate::wire::encode(header, msg);
        }
        let mut raw = crate::wire::raw_v2(header, msg, true);
        self.sign(&mut raw, link_id, now);
        raw.raw_bytes().to_vec()
    }

    /// Sign a frame serialised for signing ([`crate::wire::raw_v2`] with
    /// `signed`) with `link_id` at signing time `now`; nothing without a key.
    pub fn sign(&mut self, raw: &mut MAVLinkV2MessageRaw, link_id: u8, now: u64) {
        let Some(secret) = self.key else { return };
        self.timestamp = self.timestamp.max(now);
        let ts = self.timestamp.to_le_bytes();
        raw.signature_timestamp_bytes_mut().copy_from_slice(&ts[..6]);
        *raw.signature_link_id_mut() = link_id;
        let mut sig = [0u8; 6];
        raw.calculate_signature(&secret, &mut sig);
        raw.signature_value_mut().copy_from_slice(&sig);
        self.timestamp += 1;
    }

    /// Apply a SETUP_SIGNING that came in as `verdict`, while `armed`, for a
    /// vehicle with system id `sysid`; `configured` says whether a key file
    /// was given. The first key is accepted unsigned (there is nothing to
    /// sign it with); a change needs a frame signed with the current key; no
    /// change while armed. The all-zero key with timestamp 0 turns signing
    /// off. Returns the key to persist (`None`: off).
    pub fn setup(
        &mut self,
        m: &SETUP_SIGNING_DATA,
        verdict: Verdict,
        armed: bool,
        sysid: u8,
        configured: bool,
    ) -> Result<Option<Key>, SetupRefusal> {
        if !configured {
            return Err(SetupRefusal::NotConfigured);
        }
        if m.target_system != 0 && m.target_system != sysid {
            return Err(SetupRefusal::OtherSystem);
        }
        if armed {
            return Err(SetupRefusal::Armed);
        }
        if self.enabled() && verdict != Verdict::Signed {
            return Err(SetupRefusal::NotSigned);
        }
        let key = Key::new(m.secret_key, m.initial_timestamp);
        self.key = key.map(|k| k.secret);
        // The timestamp never goes back: a key change must not reopen a window.
        self.timestamp = self.timestamp.max(m.initial_timestamp);
        self.streams.clear();
        Ok(self.key())
    }
}

/// The message id of SETUP_SIGNING (256).
pub fn is_setup_signing(msg: &MavMessage) -> bool {
    msg.message_id() == 256
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::decode_frames;
    use mavlink::dialects::common::{MavCmd, COMMAND_LONG_DATA, HEARTBEAT_DATA};

    const SECRET: [u8; 32] = [7; 32];
    const NOW: u64 = 600_000_000_000;

    fn arm() -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            target_system: 1,
            ..Default::default()
        })
    }

    fn gcs() -> MavHeader {
        MavHeader { system_id: 255, component_id: 190, sequence: 0 }
    }

    fn frame(bytes: &[u8]) -> RawFrame {
        let mut f = decode_frames(bytes);
        assert_eq!(f.len(), 1, "one frame");
        f.remove(0).raw
    }

    fn on() -> Signing {
        Signing::new(Key::new(SECRET, NOW))
    }

    #[test]
    fn key_files_read_and_write_as_px4_stores_them() {
        let k = Key::new(SECRET, 0x0102_0304_0506).unwrap();
        let bytes = k.to_file_bytes();
        assert_eq!(bytes.len(), 40);
        assert_eq!(&bytes[32..], &[6, 5, 4, 3, 2, 1, 0, 0]);
        assert_eq!(Key::from_file_bytes(&bytes), Ok(Some(k)));
        assert_eq!(Key::from_file_bytes(&[0; 40]), Ok(None), "all zero: off");
        assert_eq!(Key::from_file_bytes(&[]), Ok(None), "empty: no key yet");
        assert_eq!(Key::from_file_bytes(&[1; 39]), Err(KeyFileError::Length(39)));
        assert!(
            format!("{k:?}").contains("redacted") && !format!("{k:?}").contains("7, 7"),
            "Debug hides the secret: {k:?}"
        );
    }

    #[test]
    fn signed_frames_from_the_key_holder_get_in_in_order_only() {
        let mut sender = on();
        let mut us = on();
        let a = sender.encode(gcs(), &arm(), 3, NOW);
        let b = sender.encode(gcs(), &arm(), 3, NOW);
        assert_eq!(us.check(&frame(&a), NOW), Verdict::Signed);
        assert_eq!(us.check(&frame(&b), NOW), Verdict::Signed);
        // the same frame again, or an older one: a replay
        assert_eq!(us.check(&frame(&b), NOW), Verdict::Drop(DropReason::Replay));
        assert_eq!(us.check(&frame(&a), NOW), Verdict::Drop(DropReason::Replay));
    }

    #[test]
    fn unsigned_wrongly_signed_and_mavlink1_frames_are_dropped() {
        let mut us = on();
        let plain = crate::wire::encode(gcs(), &arm());
        assert_eq!(us.check(&frame(&plain), NOW), Verdict::Drop(DropReason::Unsigned));
        let mut other = Signing::new(Key::new([8; 32], NOW));
        let wrong = other.encode(gcs(), &arm(), 0, NOW);
        assert_eq!(us.check(&frame(&wrong), NOW), Verdict::Drop(DropReason::BadSignature));
        // a flipped payload bit behind a valid CRC is caught by the signature
        let mut good = on().encode(gcs(), &arm(), 0, NOW + 5);
        good[12] ^= 1;
        let tampered = {
            let mut r = MAVLinkV2MessageRaw::new();
            r.as_mut_slice()[..good.len()].copy_from_slice(&good);
            RawFrame::V2(r)
        };
        assert_eq!(us.check(&tampered, NOW), Verdict::Drop(DropReason::BadSignature));
        let mut v1 = Vec::new();
        mavlink::write_versioned_msg(&mut v1, mavlink::MavlinkVersion::V1, gcs(), &arm()).unwrap();
        assert_eq!(us.check(&frame(&v1), NOW), Verdict::Drop(DropReason::Mavlink1));
        // a MAVLink 1 HEARTBEAT too: no downgrade
        let mut v1hb = Vec::new();
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        mavlink::write_versioned_msg(&mut v1hb, mavlink::MavlinkVersion::V1, gcs(), &hb).unwrap();
        assert_eq!(us.check(&frame(&v1hb), NOW), Verdict::Drop(DropReason::Mavlink1));
    }

    #[test]
    fn an_unsigned_heartbeat_gets_in_and_without_a_key_everything_does() {
        let mut us = on();
        let hb = crate::wire::encode(gcs(), &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        assert_eq!(us.check(&frame(&hb), NOW), Verdict::Unsigned);
        let mut off = Signing::new(None);
        assert_eq!(off.check(&frame(&crate::wire::encode(gcs(), &arm())), NOW), Verdict::Unsigned);
        let out = off.encode(gcs(), &arm(), 0, NOW);
        assert_eq!(out, crate::wire::encode(gcs(), &arm()), "no key: not signed");
    }

    #[test]
    fn a_new_stream_more_than_a_minute_behind_is_dropped() {
        let mut us = on();
        let mut sender = Signing::new(Key::new(SECRET, 0));
        let old = sender.encode(gcs(), &arm(), 1, NOW - NEW_STREAM_WINDOW - 1);
        assert_eq!(us.check(&frame(&old), NOW), Verdict::Drop(DropReason::StaleStream));
        let mut sender = Signing::new(Key::new(SECRET, 0));
        let recent = sender.encode(gcs(), &arm(), 1, NOW - NEW_STREAM_WINDOW + 10);
        assert_eq!(us.check(&frame(&recent), NOW), Verdict::Signed);
    }

    #[test]
    fn outgoing_timestamps_rise_and_follow_the_clock() {
        let mut us = on();
        let a = frame(&us.encode(gcs(), &arm(), 0, NOW));
        let b = frame(&us.encode(gcs(), &arm(), 0, NOW));
        let c = frame(&us.encode(gcs(), &arm(), 0, NOW + 1000));
        let ts = |f: &RawFrame| match f {
            RawFrame::V2(v) => v.signature_timestamp(),
            RawFrame::V1(_) => unreachable!(),
        };
        assert!(ts(&a) < ts(&b) && ts(&b) < ts(&c), "{} {} {}", ts(&a), ts(&b), ts(&c));
        assert_eq!(ts(&c), NOW + 1000);
        // a clock behind the stored timestamp never takes it back
        let mut us = Signing::new(Key::new(SECRET, NOW));
        assert_eq!(ts(&frame(&us.encode(gcs(), &arm(), 0, 5))), NOW);
        assert_eq!(us.key().unwrap().timestamp, NOW + 1, "persisted timestamp is past what was sent");
    }

    fn setup(secret: [u8; 32], ts: u64) -> SETUP_SIGNING_DATA {
        SETUP_SIGNING_DATA { initial_timestamp: ts, target_system: 1, target_component: 1, secret_key: secret }
    }

    #[test]
    fn setup_signing_follows_the_rules() {
        // first key: unsigned is fine
        let mut s = Signing::new(None);
        assert_eq!(s.setup(&setup(SECRET, NOW), Verdict::Unsigned, false, 1, false), Err(SetupRefusal::NotConfigured));
        assert_eq!(s.setup(&setup(SECRET, NOW), Verdict::Unsigned, true, 1, true), Err(SetupRefusal::Armed));
        assert_eq!(s.setup(&setup(SECRET, NOW), Verdict::Unsigned, false, 2, true), Err(SetupRefusal::OtherSystem));
        assert!(!s.enabled());
        assert_eq!(s.setup(&setup(SECRET, NOW), Verdict::Unsigned, false, 1, true), Ok(Key::new(SECRET, NOW)));
        assert!(s.enabled());
        // then: only signed with the current key, never while armed
        assert_eq!(s.setup(&setup([9; 32], NOW), Verdict::Unsigned, false, 1, true), Err(SetupRefusal::NotSigned));
        assert_eq!(s.setup(&setup([9; 32], NOW), Verdict::Signed, true, 1, true), Err(SetupRefusal::Armed));
        assert_eq!(s.key().unwrap().secret, SECRET, "refusals change nothing");
        assert_eq!(s.setup(&setup([9; 32], 5), Verdict::Signed, false, 1, true).unwrap().unwrap().secret, [9; 32]);
        assert_eq!(s.timestamp(), NOW, "a lower initial timestamp never takes ours back");
        // all zero: off
        assert_eq!(s.setup(&setup([0; 32], 0), Verdict::Signed, false, 1, true), Ok(None));
        assert!(!s.enabled());
    }

    /// Every single-bit change of a signed frame, anywhere (header, payload,
    /// checksum, link id, timestamp, signature), is either not a frame any
    /// more or is dropped: none gets in as signed. Arbitrary bytes never panic.
    #[test]
    fn no_bit_flip_of_a_signed_frame_gets_in() {
        let good = on().encode(gcs(), &arm(), 2, NOW + 100);
        for bit in 0..good.len() * 8 {
            let mut b = good.clone();
            b[bit / 8] ^= 1 << (bit % 8);
            for f in decode_frames(&b) {
                let mut us = on();
                let v = us.check(&f.raw, NOW);
                assert!(!matches!(v, Verdict::Signed), "bit {bit} flipped got in: {v:?}");
            }
        }
        let mut us = on();
        assert_eq!(us.check(&frame(&good), NOW), Verdict::Signed, "the frame itself does");
        // garbage: no panic, nothing signed
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        for _ in 0..2000 {
            let mut bytes = vec![0xFDu8];
            for _ in 0..60 {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                bytes.push(x as u8);
            }
            bytes[2] |= 1; // claims to be signed
            for f in decode_frames(&bytes) {
                assert!(!matches!(us.check(&f.raw, NOW), Verdict::Signed));
            }
        }
    }

    #[test]
    fn the_streams_table_is_bounded() {
        let mut us = on();
        for sysid in 0..(MAX_STREAMS as u32 + 10) {
            let mut sender = Signing::new(Key::new(SECRET, 0));
            let h = MavHeader { system_id: sysid % 250 + 1, component_id: (sysid / 250) as u8, sequence: 0 };
            let f = sender.encode(h, &arm(), 0, NOW + sysid as u64);
            assert_eq!(us.check(&frame(&f), NOW), Verdict::Signed);
        }
        assert!(us.streams.len() <= MAX_STREAMS);
    }
}
