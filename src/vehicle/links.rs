//! Each ground-station link's telemetry, as PX4's `mavlink` module keeps it
//! per instance (`src/modules/mavlink/mavlink_main.cpp`): a link mode that
//! says which streams it carries at which rates, a data-rate budget the
//! streams are scaled to fit (`update_rate_mult`), and the RADIO_STATUS
//! throttle that slows them while a radio's buffer fills
//! (`update_radio_status`). Pure: the time is passed in, and the shell
//! reports the bytes it sent ([`LinkTelemetry::sent`]).
//!
//! Streams give way: commands' acks, the mission and parameter protocols
//! and STATUSTEXT are sent whatever the budget says (they are counted
//! against it), and a stream is sent only while the link's byte bucket has
//! room for it, so that what a link carries stays within its budget over
//! any window longer than the bucket's depth ([`BUCKET_S`]).

use mavlink::dialects::common::*;
use mavlink::MessageData;

/// PX4's link modes (`mavlink start -m`): which streams a link carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LinkMode {
    /// A ground station's link (PX4's "normal"; its SITL GCS link).
    Normal,
    /// An onboard computer's or an API's link (PX4's "onboard"; its SITL
    /// offboard/API link, what MAVSDK and MAVROS read).
    Onboard,
}

impl LinkMode {
    pub fn name(self) -> &'static str {
        match self {
            LinkMode::Normal => "normal",
            LinkMode::Onboard => "onboard",
        }
    }

    /// The streams of the mode: (message id, rate in Hz), PX4's
    /// `configure_streams_to_default` for the messages this vehicle has,
    /// then this vehicle's own (the controller's NAMED_VALUE_FLOATs,
    /// MISSION_CURRENT and FENCE_STATUS, which PX4 sends from its mission
    /// manager and not at all). A message PX4 streams "unlimited" (on each
    /// update) is given the rate it updates at here. Messages of neither
    /// list (ODOMETRY on a normal link, HIL_STATE_QUATERNION, …) are there
    /// at rate 0, for SET_MESSAGE_INTERVAL to start.
    pub fn streams(self) -> &'static [(u32, f64)] {
        match self {
            LinkMode::Normal => NORMAL,
            LinkMode::Onboard => ONBOARD,
        }
    }
}

impl std::str::FromStr for LinkMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "normal" => Ok(LinkMode::Normal),
            "onboard" => Ok(LinkMode::Onboard),
            _ => Err(format!("link mode `{s}`: expected normal or onboard")),
        }
    }
}

/// PX4's MAVLINK_MODE_NORMAL (`configure_streams_to_default`, PX4 main of
/// March 2026), for the messages this vehicle has.
const NORMAL: &[(u32, f64)] = &[
    (ALTITUDE_DATA::ID, 1.0),
    (ATTITUDE_DATA::ID, 15.0),
    (ATTITUDE_QUATERNION_DATA::ID, 10.0),
    (ESTIMATOR_STATUS_DATA::ID, 0.5),
    (EXTENDED_SYS_STATE_DATA::ID, 1.0),
    (GLOBAL_POSITION_INT_DATA::ID, 5.0),
    (GPS_GLOBAL_ORIGIN_DATA::ID, 1.0),
    (GPS_RAW_INT_DATA::ID, 5.0),
    (HOME_POSITION_DATA::ID, 0.5),
    (LOCAL_POSITION_NED_DATA::ID, 1.0),
    (NAMED_VALUE_FLOAT_DATA::ID, 1.0),
    (POSITION_TARGET_LOCAL_NED_DATA::ID, 1.5),
    (SYS_STATUS_DATA::ID, 1.0),
    (VFR_HUD_DATA::ID, 4.0),
    // this vehicle's own
    (MISSION_CURRENT_DATA::ID, 1.0),
    (FENCE_STATUS_DATA::ID, 1.0),
    // off until asked for
    (SYSTEM_TIME_DATA::ID, 0.0),
    (ODOMETRY_DATA::ID, 0.0),
    (HIGHRES_IMU_DATA::ID, 0.0),
    (ACTUATOR_OUTPUT_STATUS_DATA::ID, 0.0),
    (HIL_STATE_QUATERNION_DATA::ID, 0.0),
    (FLIGHT_INFORMATION_DATA::ID, 0.0),
];

/// PX4 SITL's GCS link: `px4-rc.mavlink` starts it in normal mode and
/// raises these (`mavlink stream -r 50 -s …`), for the messages this
/// vehicle has.
const SITL_GCS: &[(u32, f64)] = &[
    (POSITION_TARGET_LOCAL_NED_DATA::ID, 50.0),
    (LOCAL_POSITION_NED_DATA::ID, 50.0),
    (GLOBAL_POSITION_INT_DATA::ID, 50.0),
    (ATTITUDE_DATA::ID, 50.0),
    (ATTITUDE_QUATERNION_DATA::ID, 50.0),
];

/// PX4's MAVLINK_MODE_ONBOARD, for the messages this vehicle has.
const ONBOARD: &[(u32, f64)] = &[
    (HIGHRES_IMU_DATA::ID, 50.0),
    (LOCAL_POSITION_NED_DATA::ID, 30.0),
    (ATTITUDE_DATA::ID, 100.0),
    (ALTITUDE_DATA::ID, 10.0),
    (ODOMETRY_DATA::ID, 30.0),
    (ATTITUDE_QUATERNION_DATA::ID, 50.0),
    (ESTIMATOR_STATUS_DATA::ID, 1.0),
    (EXTENDED_SYS_STATE_DATA::ID, 5.0),
    (GLOBAL_POSITION_INT_DATA::ID, 50.0),
    (GPS_GLOBAL_ORIGIN_DATA::ID, 1.0),
    // PX4: unlimited (each GNSS update); this vehicle's fix is the plant
    // state, so it is given a receiver's 10 Hz
    (GPS_RAW_INT_DATA::ID, 10.0),
    (HOME_POSITION_DATA::ID, 0.5),
    (NAMED_VALUE_FLOAT_DATA::ID, 10.0),
    (POSITION_TARGET_LOCAL_NED_DATA::ID, 10.0),
    (SYS_STATUS_DATA::ID, 5.0),
    (SYSTEM_TIME_DATA::ID, 1.0),
    (VFR_HUD_DATA::ID, 10.0),
    // this vehicle's own
    (MISSION_CURRENT_DATA::ID, 1.0),
    (FENCE_STATUS_DATA::ID, 1.0),
    // off until asked for
    (ACTUATOR_OUTPUT_STATUS_DATA::ID, 0.0),
    (HIL_STATE_QUATERNION_DATA::ID, 0.0),
    (FLIGHT_INFORMATION_DATA::ID, 0.0),
];

/// A UDP link's data rate (bytes/s) when none is given: what PX4 SITL's
/// `px4-rc.mavlink` starts its GCS and API links with (`-r 4000000`).
pub const UDP_DATARATE: f64 = 4_000_000.0;

/// A serial link's data rate when none is given: half the line, baud/20
/// bytes/s (PX4: 10 bits a byte on the wire, half of them for the streams).
pub fn serial_datarate(baud: u32) -> f64 {
    baud as f64 / 20.0
}

/// The byte bucket holds this much of the link's data rate (s): a burst
/// of streams is at most this long, and a link's bytes over any window T
/// are at most `datarate · (T + BUCKET_S)` plus the traffic that never
/// gives way.
pub const BUCKET_S: f64 = 0.1;

/// RADIO_STATUS txbuf (%) below which PX4 cuts the stream rates by 20 %
/// a report (RADIO_BUFFER_CRITICAL_LOW_PERCENTAGE).
pub const RADIO_BUFFER_CRITICAL_LOW: u8 = 25;
/// … by 2.5 % a report (RADIO_BUFFER_LOW_PERCENTAGE).
pub const RADIO_BUFFER_LOW: u8 = 35;
/// … above which it raises them 2.5 % a report (RADIO_BUFFER_HALF_PERCENTAGE).
pub const RADIO_BUFFER_HALF: u8 = 50;
/// Without a RADIO_STATUS for this long (s) the throttle is let go
/// (PX4's MAV_RADIO_TIMEOUT default).
pub const RADIO_TIMEOUT: f64 = 5.0;
/// The rate multiplier's range (PX4: at least 5 % so that something is
/// always sent; never above 1 on a link without flow control).
pub const RATE_MULT_MIN: f64 = 0.05;
/// The radio throttle's floor (PX4: 1 %, "to allow recovery").
pub const RADIO_MULT_MIN: f64 = 0.01;

/// The non-payload bytes of a MAVLink 2 frame (header 10, checksum 2).
const FRAME_OVERHEAD: usize = 12;

/// The bytes `msg` takes on the wire as an unsigned MAVLink 2 frame
/// (payload with its trailing zeros trimmed, as MAVLink 2 sends it).
pub fn frame_len(msg: &MavMessage) -> usize {
    let mut buf = [0u8; 255];
    let n = mavlink::Message::ser(msg, mavlink::MavlinkVersion::V2, &mut buf);
    FRAME_OVERHEAD + n
}

/// One stream of one link.
#[derive(Debug, Clone, Copy)]
struct Stream {
    id: u32,
    /// Interval before scaling (s); 0: off.
    interval: f64,
    /// The mode's interval, for SET_MESSAGE_INTERVAL's "default".
    default: f64,
    /// When it is next due (wall time, s).
    next: f64,
    /// Bytes a send of it took, averaged (for the budget's scaling).
    size: f64,
}

/// What a RADIO_STATUS did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RadioVerdict {
    /// Taken: the throttle follows its txbuf.
    Taken,
    /// A txbuf above 100 %: ignored (said once a while).
    Absurd,
    /// The link does not throttle on RADIO_STATUS (PX4's UDP links: no
    /// `-s`); only its arrival is noted.
    NotThrottled,
}

/// A ground-station link's telemetry state.
#[derive(Debug, Clone)]
pub struct LinkTelemetry {
    pub mode: LinkMode,
    /// The link's data-rate budget (bytes/s).
    pub datarate: f64,
    streams: Vec<Stream>,
    /// PX4's `_rate_mult`: every stream's interval is divided by it.
    rate_mult: f64,
    /// PX4's `_radio_status_mult`, and when a RADIO_STATUS last came.
    radio_mult: f64,
    radio_heard: Option<f64>,
    /// Software throttling on RADIO_STATUS (PX4's `-s`, MAV_x_RADIO_CTL:
    /// on for serial links, off for UDP ones).
    pub radio_ctl: bool,
    /// The byte bucket (may go negative: traffic that never gives way).
    tokens: f64,
    tokens_at: f64,
    /// Bytes sent, all told.
    pub bytes_sent: u64,
}

impl LinkTelemetry {
    pub fn new(mode: LinkMode, datarate: f64) -> Self {
        let streams = mode
            .streams()
            .iter()
            .map(|&(id, hz)| {
                let interval = if hz > 0.0 { 1.0 / hz } else { 0.0 };
                Stream { id, interval, default: interval, next: 0.0, size: 0.0 }
            })
            .collect();
        let datarate = if datarate.is_finite() && datarate > 0.0 { datarate } else { UDP_DATARATE };
        let mut l = Self {
            mode,
            datarate,
            streams,
            rate_mult: 1.0,
            radio_mult: 1.0,
            radio_heard: None,
            radio_ctl: false,
            tokens: datarate * BUCKET_S,
            tokens_at: 0.0,
            bytes_sent: 0,
        };
        for s in &mut l.streams {
            s.size = FRAME_OVERHEAD as f64 + 40.0;
        }
        l.update_rate_mult(0.0);
        l
    }

    /// PX4 SITL's GCS link: normal mode with `px4-rc.mavlink`'s 50 Hz
    /// position and attitude streams.
    pub fn sitl_gcs(mut self) -> Self {
        for &(id, hz) in SITL_GCS {
            if let Some(s) = self.streams.iter_mut().find(|s| s.id == id) {
                s.interval = 1.0 / hz;
                s.default = s.interval;
            }
        }
        self.update_rate_mult(0.0);
        self
    }

    /// Throttle on RADIO_STATUS (see [`LinkTelemetry::radio_ctl`]).
    pub fn with_radio_ctl(mut self, on: bool) -> Self {
        self.radio_ctl = on;
        self
    }

    /// The multiplier the stream rates run at now (1: the mode's rates).
    pub fn rate_mult(&self) -> f64 {
        self.rate_mult
    }

    /// SET_MESSAGE_INTERVAL on this link: `us` < 0 stops the stream, 0
    /// restores the mode's interval, > 0 sets it (at most 1 kHz). False
    /// for a message that is not a stream.
    pub fn set_interval(&mut self, id: u32, us: f32, now: f64) -> bool {
        let Some(s) = self.streams.iter_mut().find(|s| s.id == id) else {
            return false;
        };
        s.interval = if us < 0.0 {
            0.0
        } else if us == 0.0 {
            s.default
        } else {
            (us as f64 * 1e-6).max(0.001)
        };
        s.next = now;
        true
    }

    /// The interval a stream is set to (s, before scaling; 0 off).
    pub fn interval(&self, id: u32) -> Option<f64> {
        self.streams.iter().find(|s| s.id == id).map(|s| s.interval)
    }

    /// PX4's `update_rate_mult`: the streams' bytes per second at their
    /// set rates against the data rate, and the radio's throttle.
    fn update_rate_mult(&mut self, now: f64) {
        let rate: f64 = self.streams.iter().filter(|s| s.interval > 0.0).map(|s| s.size / s.interval).sum();
        let bandwidth = if rate > 0.0 { (self.datarate / rate).min(1.0) } else { 1.0 };
        if self.radio_heard.is_some_and(|t| now - t > RADIO_TIMEOUT) {
            self.radio_heard = None;
            self.radio_mult = 1.0;
        }
        self.rate_mult = bandwidth.min(self.radio_mult).clamp(RATE_MULT_MIN, 1.0);
    }

    /// A RADIO_STATUS heard on this link (PX4's `update_radio_status`).
    pub fn radio_status(&mut self, txbuf: u8, now: f64) -> RadioVerdict {
        if txbuf > 100 {
            return RadioVerdict::Absurd;
        }
        self.radio_heard = Some(now);
        if !self.radio_ctl {
            return RadioVerdict::NotThrottled;
        }
        if txbuf < RADIO_BUFFER_CRITICAL_LOW {
            self.radio_mult *= 0.80;
        } else if txbuf < RADIO_BUFFER_LOW {
            self.radio_mult *= 0.975;
        } else if txbuf > RADIO_BUFFER_HALF {
            self.radio_mult *= 1.025;
        }
        self.radio_mult = self.radio_mult.clamp(RADIO_MULT_MIN, 1.0);
        self.update_rate_mult(now);
        RadioVerdict::Taken
    }

    /// `bytes` went out on this link at `now` (any frame: the streams and
    /// the traffic that never gives way).
    pub fn sent(&mut self, bytes: usize, now: f64) {
        self.refill(now);
        self.tokens -= bytes as f64;
        self.bytes_sent += bytes as u64;
    }

    fn refill(&mut self, now: f64) {
        let dt = (now - self.tokens_at).max(0.0);
        self.tokens = (self.tokens + dt * self.datarate).min(self.datarate * BUCKET_S);
        self.tokens_at = self.tokens_at.max(now);
    }

    /// The streams due at `now` that the bucket has room for: `make(id)`
    /// builds the messages (none when the vehicle has nothing for it yet)
    /// and they are pushed to `out`; the shell reports them with
    /// [`LinkTelemetry::sent`] when they go out. A due stream without room
    /// waits for a later call.
    pub fn due<F>(&mut self, now: f64, mut make: F, out: &mut Vec<MavMessage>)
    where
        F: FnMut(u32, &mut Vec<MavMessage>),
    {
        self.refill(now);
        self.update_rate_mult(now);
        let mult = self.rate_mult;
        // what this call's streams leave in the bucket (the shell's `sent` takes it)
        let mut room = self.tokens;
        for i in 0..self.streams.len() {
            let s = self.streams[i];
            if s.interval <= 0.0 || now < s.next {
                continue;
            }
            if room < s.size {
                // no room: the stream waits (streams give way)
                continue;
            }
            let start = out.len();
            make(s.id, out);
            let bytes: usize = out[start..].iter().map(frame_len).sum();
            let interval = s.interval / mult;
            let next = s.next + interval;
            let st = &mut self.streams[i];
            st.next = if next < now { now + interval } else { next };
            if bytes > 0 {
                st.size = 0.8 * st.size + 0.2 * bytes as f64;
                room -= bytes as f64;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn att() -> MavMessage {
        MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: 1, roll: 0.1, pitch: 0.2, yaw: 0.3, ..Default::default() })
    }

    /// Streams sent in `secs` of 10 ms ticks, by id.
    fn run(l: &mut LinkTelemetry, from: f64, secs: f64) -> std::collections::HashMap<u32, usize> {
        let mut n = std::collections::HashMap::new();
        let mut out = Vec::new();
        let steps = (secs / 0.01).round() as usize;
        for k in 0..steps {
            out.clear();
            let mut ids = Vec::new();
            let now = from + 0.01 * k as f64;
            l.due(
                now,
                |id, o| {
                    ids.push(id);
                    o.push(att());
                },
                &mut out,
            );
            for m in &out {
                l.sent(frame_len(m), now);
            }
            for id in ids {
                *n.entry(id).or_default() += 1;
            }
        }
        n
    }

    #[test]
    fn the_modes_carry_pxs_rates() {
        let mut l = LinkTelemetry::new(LinkMode::Onboard, UDP_DATARATE);
        let n = run(&mut l, 0.0, 10.0);
        // ATTITUDE at 100 Hz on an onboard link, 15 Hz on a normal one
        assert!((995..=1001).contains(&n[&ATTITUDE_DATA::ID]), "{n:?}");
        assert!((299..=301).contains(&n[&ODOMETRY_DATA::ID]), "{n:?}");
        assert!(!n.contains_key(&ACTUATOR_OUTPUT_STATUS_DATA::ID), "off until asked");
        let mut g = LinkTelemetry::new(LinkMode::Normal, UDP_DATARATE);
        let n = run(&mut g, 0.0, 10.0);
        assert!((149..=151).contains(&n[&ATTITUDE_DATA::ID]), "{n:?}");
        assert!(!n.contains_key(&ODOMETRY_DATA::ID), "not a normal stream");
        assert_eq!(g.rate_mult(), 1.0, "4 MB/s carries every stream");
        // SET_MESSAGE_INTERVAL: per link; 0 back to the mode's; < 0 off
        assert!((9..=11).contains(&n[&LOCAL_POSITION_NED_DATA::ID]), "1 Hz: {n:?}");
        // PX4 SITL's GCS link raises position and attitude to 50 Hz
        let mut sitl = LinkTelemetry::new(LinkMode::Normal, UDP_DATARATE).sitl_gcs();
        let n = run(&mut sitl, 0.0, 10.0);
        assert!((499..=501).contains(&n[&LOCAL_POSITION_NED_DATA::ID]), "{n:?}");
        assert!((39..=41).contains(&n[&VFR_HUD_DATA::ID]), "the others stay: {n:?}");
        assert!(g.set_interval(ODOMETRY_DATA::ID, 20_000.0, 10.0));
        assert!((49..=51).contains(&run(&mut g, 10.0, 1.0)[&ODOMETRY_DATA::ID]));
        assert!(g.set_interval(ODOMETRY_DATA::ID, 0.0, 11.0));
        assert_eq!(g.interval(ODOMETRY_DATA::ID), Some(0.0));
        assert!(g.set_interval(ATTITUDE_DATA::ID, -1.0, 11.0));
        assert!(!run(&mut g, 11.0, 1.0).contains_key(&ATTITUDE_DATA::ID));
        assert!(!g.set_interval(12345, 1000.0, 12.0), "not a stream");
    }

    #[test]
    fn a_slow_link_scales_its_streams_to_fit_and_never_goes_over() {
        // 57600 baud: 2880 bytes/s, against ~1000 msgs/s of an onboard set
        let mut l = LinkTelemetry::new(LinkMode::Onboard, serial_datarate(57600));
        run(&mut l, 0.0, 2.0);
        assert!(l.rate_mult() < 0.5, "scaled: {}", l.rate_mult());
        let before = l.bytes_sent;
        run(&mut l, 2.0, 30.0);
        let rate = (l.bytes_sent - before) as f64 / 30.0;
        assert!(rate <= 2880.0 * (1.0 + BUCKET_S / 30.0), "{rate} B/s");
        assert!(rate > 0.8 * 2880.0, "the budget is used: {rate} B/s");
        // traffic that never gives way (acks, parameters) takes its room from the streams
        let before = l.bytes_sent;
        let mut streamed = 0;
        for k in 0..1000 {
            let now = 32.0 + 0.01 * k as f64;
            l.sent(20, now); // 2000 B/s of acks
            let mut out = Vec::new();
            l.due(now, |_, o| o.push(att()), &mut out);
            for m in &out {
                l.sent(frame_len(m), now);
                streamed += frame_len(m);
            }
        }
        let total = (l.bytes_sent - before) as f64 / 10.0;
        assert!(total <= 2880.0 * 1.05, "{total} B/s");
        assert!((streamed as f64 / 10.0) < 1000.0, "streams gave way: {} B/s", streamed as f64 / 10.0);
    }

    #[test]
    fn radio_status_slows_the_streams_and_lets_go() {
        // a UDP link (no software throttling, as PX4's) notes it and goes on
        let mut udp = LinkTelemetry::new(LinkMode::Normal, UDP_DATARATE);
        assert_eq!(udp.radio_status(10, 0.0), RadioVerdict::NotThrottled);
        assert_eq!(udp.rate_mult(), 1.0);
        let mut l = LinkTelemetry::new(LinkMode::Normal, UDP_DATARATE).with_radio_ctl(true);
        let before = run(&mut l, 0.0, 1.0)[&ATTITUDE_DATA::ID];
        for k in 0..10 {
            assert_eq!(l.radio_status(10, 1.0 + 0.1 * k as f64), RadioVerdict::Taken);
        }
        // 0.8^10 = 0.107
        assert!((l.rate_mult() - 0.8f64.powi(10)).abs() < 1e-9, "{}", l.rate_mult());
        let slowed = run(&mut l, 2.0, 1.0)[&ATTITUDE_DATA::ID];
        assert!(slowed * 5 < before, "{before} -> {slowed}");
        // between 35 and 50 %: held; above 50 %: back up 2.5 % a report
        l.radio_status(40, 3.0);
        assert!((l.rate_mult() - 0.8f64.powi(10)).abs() < 1e-9);
        for k in 0..200 {
            l.radio_status(90, 3.0 + 0.01 * k as f64);
        }
        assert_eq!(l.rate_mult(), 1.0, "recovered, never above 1");
        // absurd reports are ignored
        l.radio_status(10, 6.0);
        assert_eq!(l.radio_status(250, 6.1), RadioVerdict::Absurd);
        assert!((l.rate_mult() - 0.8).abs() < 1e-9);
        // and the radio gone quiet lets the throttle go
        run(&mut l, 6.0 + RADIO_TIMEOUT + 0.5, 0.1);
        assert_eq!(l.rate_mult(), 1.0);
    }
}
