//! Flight logs in PX4's ULog format (docs/ULOG.md), pure: the byte layout
//! ([`format`]), the topics ([`topics`]) and [`Encoder`], which turns a
//! flight's snapshots, texts and parameters into a file's bytes. The
//! writer thread that owns the file is `crate::ulog_writer`.
//!
//! Timestamps are plant time in µs (PX4's are its boot time).

pub mod format;
pub mod topics;

use crate::config::Config;
use crate::vehicle::params;
use crate::vehicle::snapshot::LogSnapshot;
use format::{ParamValue, Payload};
use mavlink::dialects::common::{MavMessage, MavParamType};
use topics::{ON_CHANGE, REFRESH_US, TOPICS};

/// What the definitions section says about the system.
#[derive(Debug, Clone, PartialEq)]
pub struct Meta {
    pub sys_name: String,
    pub ver_sw: String,
    pub ver_hw: String,
    pub sys_uuid: String,
    /// UTC offset of local time (s); 0: the log's times are UTC.
    pub time_ref_utc: i32,
    /// The parameters: MAVLink name, value now, default.
    pub params: Vec<(&'static str, ParamValue, ParamValue)>,
}

/// A parameter's value as ULog carries it (PX4's types: INT32 or float).
pub fn param_value(i: usize, c: &Config) -> ParamValue {
    let v = params::get(i, c);
    match params::param_type(i) {
        MavParamType::MAV_PARAM_TYPE_INT32 => ParamValue::Int32(v as i32),
        _ => ParamValue::Float(v as f32),
    }
}

impl Meta {
    /// This daemon's description, with the parameters of `config`.
    pub fn of(config: &Config, sysid: u8, instance: u16) -> Meta {
        let d = Config::default();
        Meta {
            sys_name: "planar-offboard".into(),
            ver_sw: env!("CARGO_PKG_VERSION").into(),
            ver_hw: "PLANAR_SITL".into(),
            sys_uuid: format!("planar-offboard-{instance}-{sysid}"),
            time_ref_utc: 0,
            params: (0..params::count())
                .map(|i| (params::name(i), param_value(i, config), param_value(i, &d)))
                .collect(),
        }
    }
}

/// Turns a flight into ULog bytes: [`Encoder::start`] writes the
/// definitions, then each call appends its messages to `out`.
pub struct Encoder {
    /// Per topic: the plant time it was last written, and (topics logged
    /// on change) its payload then, past the timestamp.
    last: Vec<Option<(u64, Vec<u8>)>>,
    scratch: Vec<u8>,
}

impl Encoder {
    /// The header (timestamp `t0`, plant µs), flag bits, formats, info,
    /// parameters with their defaults, and a subscription per topic.
    pub fn start(meta: &Meta, t0: u64, out: &mut Vec<u8>) -> Result<Encoder, format::FormatError> {
        format::header(out, t0);
        format::flag_bits(out, [format::COMPAT_DEFAULT_PARAMETERS, 0, 0, 0, 0, 0, 0, 0], [0; 8]);
        for t in TOPICS {
            format::format(out, t.name, t.fields)?;
        }
        format::info_str(out, "sys_name", &meta.sys_name)?;
        format::info_str(out, "ver_sw", &meta.ver_sw)?;
        format::info_str(out, "ver_hw", &meta.ver_hw)?;
        format::info_str(out, "sys_uuid", &meta.sys_uuid)?;
        format::info_str(out, "sys_os_name", std::env::consts::OS)?;
        format::info_str(out, "sys_toolchain", "rustc")?;
        format::info_i32(out, "time_ref_utc", meta.time_ref_utc)?;
        format::info_str(out, "time_base", "plant time (us)")?;
        for &(name, value, _) in &meta.params {
            format::param(out, name, value)?;
        }
        for &(name, _, default) in &meta.params {
            format::param_default(out, format::DEFAULT_SYSTEM | format::DEFAULT_CONFIGURATION, name, default)?;
        }
        for (i, t) in TOPICS.iter().enumerate() {
            format::add_subscription(out, 0, i as u16, t.name)?;
        }
        Ok(Encoder { last: vec![None; TOPICS.len()], scratch: Vec::with_capacity(256) })
    }

    /// One control step: every topic that is due (its interval since it was
    /// last written, or, logged on change, changed or a second old).
    pub fn sample(&mut self, s: &LogSnapshot, out: &mut Vec<u8>) {
        let t = s.time_usec;
        for (i, topic) in TOPICS.iter().enumerate() {
            let last = &mut self.last[i];
            let due = match (&*last, topic.interval_us) {
                (None, _) => true,
                // plant time went back: a restarted plant
                (Some((lt, _)), _) if t < *lt => true,
                (Some((lt, _)), ON_CHANGE) => t - lt >= REFRESH_US,
                // a step again at the same time (a disarm's last word) writes
                // only what changed
                (Some((lt, _)), iv) => t - lt >= iv.max(1),
            };
            if !due && topic.interval_us != ON_CHANGE {
                continue;
            }
            let mut p = Payload::new(topic.fields, std::mem::take(&mut self.scratch));
            (topic.encode)(s, &mut p);
            let bytes = p.bytes;
            let changed = last.as_ref().is_none_or(|(_, prev)| prev[..] != bytes[8..]);
            if due || changed {
                let _ = format::data(out, i as u16, &bytes);
                let keep = if topic.interval_us == ON_CHANGE { bytes[8..].to_vec() } else { Vec::new() };
                *last = Some((t, keep));
            }
            self.scratch = bytes;
        }
    }

    /// A STATUSTEXT's text at syslog `level` (MAVLink's severities are syslog's).
    pub fn text(&mut self, level: u8, t: u64, text: &str, out: &mut Vec<u8>) {
        format::logged_string(out, level, t, text);
    }

    /// A parameter changed in flight.
    pub fn param(&mut self, name: &str, value: ParamValue, out: &mut Vec<u8>) {
        let _ = format::param(out, name, value);
    }
}

/// STATUSTEXT messages put back together (a long text comes in 50-byte
/// chunks under one id): the texts complete so far, with their severity.
#[derive(Debug, Default)]
pub struct Texts {
    partial: Option<(u16, u8, String)>,
}

impl Texts {
    /// Take the STATUSTEXTs among `msgs`; complete texts go to `done`.
    pub fn take<'a>(&mut self, msgs: impl IntoIterator<Item = &'a MavMessage>, done: &mut Vec<(u8, String)>) {
        for m in msgs {
            let MavMessage::STATUSTEXT(s) = m else { continue };
            let raw: &[u8] = &s.text[..];
            let n = raw.iter().position(|&b| b == 0).unwrap_or(raw.len());
            let chunk = String::from_utf8_lossy(&raw[..n]);
            let level = s.severity as u8;
            if s.id == 0 {
                done.push((level, chunk.into_owned()));
                continue;
            }
            match &mut self.partial {
                Some((id, _, text)) if *id == s.id => text.push_str(&chunk),
                _ => {
                    if let Some((_, l, t)) = self.partial.take() {
                        done.push((l, t));
                    }
                    self.partial = Some((s.id, level, chunk.into_owned()));
                }
            }
            if n < raw.len() {
                if let Some((_, l, t)) = self.partial.take() {
                    done.push((l, t));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::telemetry::statustext;
    use mavlink::dialects::common::MavSeverity;

    #[test]
    fn the_definitions_come_in_the_specs_order() {
        let mut out = Vec::new();
        let meta = Meta::of(&Config::default(), 1, 0);
        Encoder::start(&meta, 5, &mut out).unwrap();
        assert_eq!(&out[..7], &format::MAGIC);
        // after the 16-byte header: the flag bits, then formats
        assert_eq!(out[18], b'B');
        let mut kinds = Vec::new();
        let mut at = 16;
        while at < out.len() {
            let n = u16::from_le_bytes([out[at], out[at + 1]]) as usize;
            kinds.push(out[at + 2]);
            at += 3 + n;
        }
        assert_eq!(at, out.len());
        let first = |k: u8| kinds.iter().position(|&x| x == k).unwrap();
        let last = |k: u8| kinds.iter().rposition(|&x| x == k).unwrap();
        assert!(last(b'F') < first(b'I') && last(b'I') < first(b'P') && last(b'P') < first(b'Q'));
        assert!(last(b'Q') < first(b'A'), "the data section starts with the subscriptions");
        assert_eq!(kinds.iter().filter(|&&k| k == b'P').count(), params::count());
        assert_eq!(kinds.iter().filter(|&&k| k == b'A').count(), TOPICS.len());
    }

    #[test]
    fn topics_are_written_at_their_intervals_and_on_change() {
        let meta = Meta::of(&Config::default(), 1, 0);
        let mut out = Vec::new();
        let mut e = Encoder::start(&meta, 0, &mut out).unwrap();
        let mut s = topics::tests::snapshot();
        let mut counts = vec![0usize; TOPICS.len()];
        for k in 0..100u64 {
            s.time_usec = 1_000_000 + k * 10_000; // 1 s at 100 Hz
            let mut o = Vec::new();
            e.sample(&s, &mut o);
            let mut at = 0;
            while at < o.len() {
                let n = u16::from_le_bytes([o[at], o[at + 1]]) as usize;
                assert_eq!(o[at + 2], b'D');
                counts[u16::from_le_bytes([o[at + 3], o[at + 4]]) as usize] += 1;
                at += 3 + n;
            }
        }
        let c = |n: &str| counts[topics::index_of(n).unwrap()];
        assert_eq!(c("clf_qp_status"), 100, "the controller's topics at the control rate");
        assert_eq!(c("vehicle_local_position"), 10);
        assert_eq!(c("vehicle_attitude"), 20);
        assert_eq!(c("vehicle_angular_velocity"), 50);
        assert_eq!(c("vehicle_status"), 1, "unchanged within the second");
        // the same step again in another mode: only the topics that changed
        s.mode = crate::vehicle::Mode::Land;
        let mut o = Vec::new();
        e.sample(&s, &mut o);
        let ids: Vec<u16> = messages(&o).iter().map(|p| u16::from_le_bytes([p[0], p[1]])).collect();
        let id = |n: &str| topics::index_of(n).unwrap() as u16;
        assert_eq!(ids, vec![id("vehicle_status")], "{ids:?}");
    }

    /// The payloads of the data messages in `o`.
    fn messages(o: &[u8]) -> Vec<&[u8]> {
        let mut out = Vec::new();
        let mut at = 0;
        while at < o.len() {
            let n = u16::from_le_bytes([o[at], o[at + 1]]) as usize;
            out.push(&o[at + 3..at + 3 + n]);
            at += 3 + n;
        }
        out
    }

    #[test]
    fn chunked_statustexts_are_one_text() {
        let long = "a".repeat(60);
        let mut msgs = statustext(MavSeverity::MAV_SEVERITY_WARNING, &long, 7);
        msgs.extend(statustext(MavSeverity::MAV_SEVERITY_INFO, "Armed", 0));
        let mut done = Vec::new();
        let mut t = Texts::default();
        t.take(&msgs, &mut done);
        assert_eq!(done, vec![(4, long), (6, "Armed".to_string())]);
    }
}
