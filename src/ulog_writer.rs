//! The flight log's I/O (docs/ULOG.md): a writer thread owns the .ulg file
//! and the [`crate::ulog::Encoder`]; the daemon's loop hands it plain
//! records through a bounded queue and never waits for it.
//!
//! - [`FlightLog`] is the daemon's side: `try_send` only; a sample that
//!   finds the queue full is dropped and counted, and the next one that
//!   gets through is preceded by a dropout message with the plant time
//!   lost. Starts, stops and texts that find it full wait in order in a
//!   small queue of its own (samples are dropped meanwhile).
//! - The thread polls the queue (it sleeps [`POLL`] when it is empty, so
//!   the loop's `try_send` never wakes it) and writes what it gets to the
//!   file every [`FLUSH_EVERY`] with a sync message (a daemon killed
//!   mid-flight leaves a file readable up to the last flush), and fsyncs
//!   at a stop (disarm, shutdown).
//! - A file that cannot be created or written stops the logging: the error
//!   comes back as one line ([`FlightLog::take_event`]), the daemon says
//!   it in a STATUSTEXT and on stderr, and flies on.

use crate::ulog::{format::ParamValue, Encoder, Meta};
use crate::vehicle::snapshot::LogSnapshot;
use std::collections::VecDeque;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::time::{Duration, Instant};

/// Records the queue holds: [`POLL`] twice over at 51,200 steps a second
/// (a lockstep flight at 512× real time), 20 s at 100 Hz.
pub const QUEUE: usize = 2048;
/// How often the thread writes what it has to the file.
pub const FLUSH_EVERY: Duration = Duration::from_millis(500);
/// How long the thread sleeps when the queue is empty. Each wake-up takes
/// a core from the control loop or its peer on a machine where both
/// poll (the latency bench's p99: +5 µs at 5 ms, +35 µs at 1 ms, +1 µs
/// at 20 ms; docs/ULOG.md), so the thread wakes rarely and drains the
/// queue in one go.
pub const POLL: Duration = Duration::from_millis(20);

/// What the daemon hands the writer thread.
#[derive(Debug)]
pub enum Record {
    /// Open `path` (its directory made) and write the definitions.
    Start {
        path: PathBuf,
        meta: Box<Meta>,
        t0: u64,
    },
    Sample(LogSnapshot),
    Text {
        level: u8,
        t: u64,
        text: String,
    },
    Param {
        name: &'static str,
        value: ParamValue,
    },
    /// Samples lost over `ms` of plant time.
    Dropout {
        ms: u64,
    },
    /// Write everything, fsync, close.
    Stop,
}

/// What the thread tells the daemon.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A file was closed: its path, size, and the dropouts written into it.
    Closed { path: PathBuf, bytes: u64, dropouts: u64 },
    /// Logging failed (one line).
    Failed(String),
}

struct Open {
    path: PathBuf,
    file: std::fs::File,
    enc: Encoder,
    buf: Vec<u8>,
    bytes: u64,
    dropouts: u64,
}

impl Open {
    fn flush(&mut self) -> std::io::Result<()> {
        if self.buf.is_empty() {
            return Ok(());
        }
        crate::ulog::format::sync(&mut self.buf);
        self.file.write_all(&self.buf)?;
        self.bytes += self.buf.len() as u64;
        self.buf.clear();
        Ok(())
    }
}

fn open(path: &Path, meta: &Meta, t0: u64) -> Result<Open, String> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("cannot create log directory {}: {e}", dir.display()))?;
    }
    let file = std::fs::File::create(path).map_err(|e| format!("cannot create log {}: {e}", path.display()))?;
    let mut buf = Vec::with_capacity(1 << 16);
    let enc = Encoder::start(meta, t0, &mut buf).map_err(|e| format!("log {}: {e}", path.display()))?;
    let mut o = Open { path: path.to_path_buf(), file, enc, buf, bytes: 0, dropouts: 0 };
    // the definitions on disk at once: a file is readable from its start
    o.flush().map_err(|e| format!("cannot write log {}: {e}", path.display()))?;
    Ok(o)
}

/// The writer thread: records in, files out, until the sender goes.
fn run(rx: Receiver<Record>, events: mpsc::Sender<Event>) {
    let mut cur: Option<Open> = None;
    let mut last_flush = Instant::now();
    loop {
        // polled, not waited on: a sender never has a sleeping thread to
        // wake (a system call on the control loop's side per sample)
        let rec = match rx.try_recv() {
            Ok(r) => Some(r),
            Err(mpsc::TryRecvError::Empty) => {
                std::thread::sleep(POLL);
                None
            }
            Err(mpsc::TryRecvError::Disconnected) => {
                if let Some(o) = cur.take() {
                    close(o, &events);
                }
                return;
            }
        };
        let mut failed = None;
        match (rec, cur.as_mut()) {
            (Some(Record::Start { path, meta, t0 }), _) => {
                if let Some(o) = cur.take() {
                    close(o, &events);
                }
                match open(&path, &meta, t0) {
                    Ok(o) => cur = Some(o),
                    Err(e) => {
                        let _ = events.send(Event::Failed(e));
                    }
                }
                last_flush = Instant::now();
            }
            (Some(Record::Stop), _) => {
                if let Some(o) = cur.take() {
                    close(o, &events);
                }
            }
            (Some(Record::Sample(s)), Some(o)) => o.enc.sample(&s, &mut o.buf),
            (Some(Record::Text { level, t, text }), Some(o)) => o.enc.text(level, t, &text, &mut o.buf),
            (Some(Record::Param { name, value }), Some(o)) => o.enc.param(name, value, &mut o.buf),
            (Some(Record::Dropout { ms }), Some(o)) => {
                crate::ulog::format::dropout(&mut o.buf, ms);
                o.dropouts += 1;
            }
            (Some(_), None) | (None, _) => {}
        }
        if let Some(o) = cur.as_mut() {
            if last_flush.elapsed() >= FLUSH_EVERY || o.buf.len() >= 1 << 16 {
                last_flush = Instant::now();
                if let Err(e) = o.flush() {
                    failed = Some(format!("cannot write log {}: {e}", o.path.display()));
                }
            }
        }
        if let Some(e) = failed {
            cur = None;
            let _ = events.send(Event::Failed(e));
        }
    }
}

/// Flush, fsync and close a file; say how it ended.
fn close(mut o: Open, events: &mpsc::Sender<Event>) {
    // a pipe or a device cannot be synced (EINVAL): nothing is lost by that
    let r = o.flush().and_then(|_| match o.file.sync_all() {
        Err(e) if e.kind() == std::io::ErrorKind::InvalidInput => Ok(()),
        r => r,
    });
    let _ = events.send(match r {
        Ok(()) => Event::Closed { path: o.path.clone(), bytes: o.bytes, dropouts: o.dropouts },
        Err(e) => Event::Failed(format!("cannot write log {}: {e}", o.path.display())),
    });
}

/// The daemon's side of the flight log.
pub struct FlightLog {
    tx: Option<SyncSender<Record>>,
    events: Receiver<Event>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Records other than samples that found the queue full, in order.
    pending: VecDeque<Record>,
    /// Samples dropped since the last that got through: the plant time of
    /// the first, and how many.
    dropping: Option<(u64, u64)>,
    /// Samples dropped in all, and the plant time of the last.
    pub dropped: u64,
    last_dropped: u64,
    /// Dropout messages sent.
    pub dropouts: u64,
}

impl FlightLog {
    /// Start the writer thread (with a queue of `queue` records).
    pub fn spawn(queue: usize) -> std::io::Result<FlightLog> {
        let (tx, rx) = mpsc::sync_channel(queue);
        let (etx, events) = mpsc::channel();
        let thread = std::thread::Builder::new().name("ulog-writer".into()).spawn(move || run(rx, etx))?;
        Ok(FlightLog {
            tx: Some(tx),
            events,
            thread: Some(thread),
            pending: VecDeque::new(),
            dropping: None,
            dropped: 0,
            last_dropped: 0,
            dropouts: 0,
        })
    }

    fn try_send(&mut self, r: Record) -> Result<(), Record> {
        match self.tx.as_ref().map(|tx| tx.try_send(r)) {
            Some(Ok(())) => Ok(()),
            Some(Err(TrySendError::Full(r))) => Err(r),
            // the thread is gone: nothing to keep
            Some(Err(TrySendError::Disconnected(_))) | None => Ok(()),
        }
    }

    /// Send what waits, in order, as far as the queue takes it.
    fn drain_pending(&mut self) -> bool {
        while let Some(r) = self.pending.pop_front() {
            if let Err(r) = self.try_send(r) {
                self.pending.push_front(r);
                return false;
            }
        }
        true
    }

    /// A start, stop, text or parameter change: sent in order, never lost,
    /// never waited for.
    pub fn control(&mut self, r: Record) {
        if self.drain_pending() {
            if let Err(r) = self.try_send(r) {
                self.pending.push_back(r);
            }
        } else {
            self.pending.push_back(r);
        }
    }

    /// A control step's snapshot: sent, or dropped and counted.
    pub fn sample(&mut self, s: &LogSnapshot) {
        let t = s.time_usec;
        if !self.drain_pending() {
            return self.drop_one(t);
        }
        if let Some((t0, _)) = self.dropping {
            let ms = t.saturating_sub(t0).div_ceil(1000).max(1);
            if self.try_send(Record::Dropout { ms }).is_err() {
                return self.drop_one(t);
            }
            self.dropouts += 1;
            self.dropping = None;
        }
        if self.try_send(Record::Sample(*s)).is_err() {
            self.drop_one(t);
        }
    }

    fn drop_one(&mut self, t: u64) {
        self.dropped += 1;
        self.last_dropped = t;
        let d = self.dropping.get_or_insert((t, 0));
        d.1 += 1;
    }

    /// What the thread has said since the last call.
    pub fn take_event(&mut self) -> Option<Event> {
        self.events.try_recv().ok()
    }

    /// Stop: the records still waiting (blocking: the flight is over), a
    /// stop, and the thread joined. Returns what the thread said last.
    pub fn finish(&mut self) -> Vec<Event> {
        if let Some(tx) = self.tx.take() {
            for r in self.pending.drain(..) {
                let _ = tx.send(r);
            }
            // samples lost at the end: said before the file closes
            if let Some((t0, _)) = self.dropping.take() {
                let ms = self.last_dropped.saturating_sub(t0).div_ceil(1000).max(1);
                let _ = tx.send(Record::Dropout { ms });
                self.dropouts += 1;
            }
            let _ = tx.send(Record::Stop);
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.events.try_iter().collect()
    }
}

impl Drop for FlightLog {
    fn drop(&mut self) {
        self.finish();
    }
}

/// PX4's file name for a log started at `unix_s` (UTC): `YYYY-MM-DD/HH_MM_SS.ulg`.
pub fn px4_name(unix_s: u64) -> PathBuf {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    // civil date from days since 1970-01-01 (H. Hinnant's algorithm)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    PathBuf::from(format!("{y:04}-{m:02}-{d:02}")).join(format!(
        "{:02}_{:02}_{:02}.ulg",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    ))
}

/// A new file's path under `dir` for a flight started at `unix_s`: PX4's
/// name, `_1`, `_2`, … added when a file of that second exists.
pub fn new_path(dir: &Path, unix_s: u64) -> PathBuf {
    let p = dir.join(px4_name(unix_s));
    if !p.exists() {
        return p;
    }
    let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    (1..).map(|k| p.with_file_name(format!("{stem}_{k}.ulg"))).find(|q| !q.exists()).unwrap_or(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_are_named_as_px4_names_them() {
        assert_eq!(px4_name(0), PathBuf::from("1970-01-01/00_00_00.ulg"));
        // 2024-02-29 13:05:09 UTC
        assert_eq!(px4_name(1_709_211_909), PathBuf::from("2024-02-29/13_05_09.ulg"));
        assert_eq!(px4_name(951_782_400), PathBuf::from("2000-02-29/00_00_00.ulg"));
    }
}
