//! Monte Carlo shards (issue 25): a part `K/N` of a run's flights, its rows
//! as a Parquet file and a JSON summary, and the merge of shards into the
//! rows and summary of one run.
//!
//! Flights are a pure function of (seed, index), so a shard is just an
//! index range: shard K of N covers [⌊(K−1)n/N⌋, ⌊Kn/N⌋). Rows are written
//! as Parquet (plain encoding, no compression: every f64 as its 8 bytes, so
//! they round-trip to the bit) and merged row for row; a merged run writes
//! the same bytes as one run of all the flights.
//!
//! The encoding and the merge's checks are pure (bytes in, bytes out);
//! [`write_shard`] and [`read_shard`] are the thin file layer: temporary
//! names, fsync, rename, and the summary (with `complete: true`) last, so a
//! killed shard leaves nothing that reads as done.

use super::montecarlo::{Case, CaseBox, Failure, Flight, Row, Summary};
use crate::config::Config;
use parquet::basic::Compression;
use parquet::column::reader::ColumnReader;
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::parser::parse_message_type;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

/// The rows file and the summary in a shard's directory.
pub const ROWS_FILE: &str = "flights.parquet";
pub const SUMMARY_FILE: &str = "summary.json";
/// What the summary's `format` says (changed when the columns change).
pub const FORMAT: &str = "planar-offboard montecarlo shard v1";
/// Rows per Parquet row group (a shard's and a merge's alike, so equal
/// rows give equal files).
pub const ROW_GROUP: usize = 65_536;

/// The Parquet schema of a rows file: one row per flight.
pub const SCHEMA: &str = "message montecarlo_flight {
  required int64 index;
  required double x0;
  required double y0;
  required double theta0;
  required double vx0;
  required double vy0;
  required double omega0;
  required double mass_factor;
  required double inertia_factor;
  required double delay;
  required double motor_tau;
  required double wind_x;
  required double wind_y;
  required boolean noise;
  required binary failure (UTF8);
  required double settle_time;
  required double peak_tilt;
  required double final_error;
  required double lowest;
  required int64 fallbacks;
  required boolean ground_unavoidable;
}";

/// Everything that can go wrong with shards, each one line naming what.
#[derive(Debug, thiserror::Error)]
pub enum ShardError {
    #[error("{0:?} is not a shard: expected K/N with 1 <= K <= N (e.g. 1/4, 4/4)")]
    BadShard(String),
    #[error("--shard {k}/{of}: more shards than the {n} flights (N must be at most --n)")]
    TooManyShards { k: usize, of: usize, n: usize },
    #[error("{path}: {what}")]
    Io { path: String, what: String },
    #[error("{path}: not a finished shard ({what})")]
    Unfinished { path: String, what: String },
    #[error("{path}: truncated or corrupt rows file ({what})")]
    Corrupt { path: String, what: String },
    #[error("{a} and {b} differ in {what} ({va} vs {vb}): shards of different runs")]
    Mismatch { what: &'static str, a: String, va: String, b: String, vb: String },
    #[error("{a} and {b} overlap: flights {from}..{to} are in both (a shard given twice?)")]
    Overlap { a: String, b: String, from: usize, to: usize },
    #[error("gap: no shard has flights {from}..{to} of {n}")]
    Gap { from: usize, to: usize, n: usize },
    #[error("no shard directories given")]
    Empty,
}

/// Shard K of N (1 ≤ K ≤ N), as Jest's and Playwright's `--shard`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub k: usize,
    pub of: usize,
}

impl FromStr for Shard {
    type Err = ShardError;
    fn from_str(s: &str) -> Result<Self, ShardError> {
        let bad = || ShardError::BadShard(s.to_string());
        let (k, of) = s.split_once('/').ok_or_else(bad)?;
        let (k, of): (usize, usize) = (k.trim().parse().map_err(|_| bad())?, of.trim().parse().map_err(|_| bad())?);
        if k == 0 || k > of {
            return Err(bad());
        }
        Ok(Self { k, of })
    }
}

impl Shard {
    pub const ALL: Shard = Shard { k: 1, of: 1 };

    /// Its flights of `0..n`: [⌊(K−1)n/N⌋, ⌊Kn/N⌋).
    pub fn range(&self, n: usize) -> Range<usize> {
        let at = |k: usize| ((k as u128 * n as u128) / self.of as u128) as usize;
        at(self.k - 1)..at(self.k)
    }

    /// Refuses more shards than flights (every shard has at least one).
    pub fn check(&self, n: usize) -> Result<(), ShardError> {
        if self.of > n {
            return Err(ShardError::TooManyShards { k: self.k, of: self.of, n });
        }
        Ok(())
    }
}

/// FNV-1a, 64 bits: a stable fingerprint of a config or a file (not a
/// defence against tampering, a check that two shards are of one run).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// The config's fingerprint: FNV-1a of its JSON (fields in declaration
/// order, floats in their shortest round-trip form).
pub fn config_hash(config: &Config) -> String {
    let json = serde_json::to_string(config).expect("a config serialises");
    format!("fnv1a64:{:016x}", fnv1a64(json.as_bytes()))
}

/// What a shard's summary.json holds besides the summary itself, and what
/// the merge checks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardMeta {
    pub format: String,
    /// planar-offboard's version that flew the rows.
    pub version: String,
    pub seed: u64,
    /// Flights of the whole run (all shards).
    pub n: usize,
    pub shard: Shard,
    /// The flight indices of this shard: [start, end).
    pub range: [usize; 2],
    pub config_hash: String,
    pub case_box: CaseBox,
    /// The rows file, its length and FNV-1a (a truncated file is refused
    /// before Parquet reads it).
    pub rows_file: String,
    pub rows_bytes: u64,
    pub rows_fnv1a64: String,
    /// Written last: true once the rows file is in place.
    pub complete: bool,
}

impl ShardMeta {
    /// The meta of `rows` (their bytes `file`) as shard `shard` of a run.
    pub fn new(seed: u64, n: usize, shard: Shard, config: &Config, b: &CaseBox, file: &[u8]) -> Self {
        let r = shard.range(n);
        let mut meta = Self {
            format: FORMAT.to_string(),
            version: env!("CARGO_PKG_VERSION").to_string(),
            seed,
            n,
            shard,
            range: [r.start, r.end],
            config_hash: config_hash(config),
            case_box: *b,
            rows_file: ROWS_FILE.to_string(),
            rows_bytes: 0,
            rows_fnv1a64: String::new(),
            complete: true,
        };
        meta.set_rows_file(file);
        meta
    }

    /// Record the rows file's length and checksum.
    pub fn set_rows_file(&mut self, file: &[u8]) {
        self.rows_file = ROWS_FILE.to_string();
        self.rows_bytes = file.len() as u64;
        self.rows_fnv1a64 = format!("{:016x}", fnv1a64(file));
    }

    /// The summary.json text: this meta with the rows' summary under
    /// `summary`.
    pub fn to_json(&self, summary: &Summary) -> String {
        let mut v = serde_json::to_value(self).expect("meta serialises");
        v["summary"] = serde_json::to_value(summary).expect("summary serialises");
        serde_json::to_string_pretty(&v).expect("json") + "\n"
    }
}

fn parquet_err(path: &str) -> impl Fn(parquet::errors::ParquetError) -> ShardError + '_ {
    move |e| ShardError::Corrupt { path: path.to_string(), what: e.to_string() }
}

/// Rows as a Parquet file's bytes (one row group per [`ROW_GROUP`] rows).
pub fn encode(rows: &[Row]) -> Vec<u8> {
    fn enc(rows: &[Row]) -> parquet::errors::Result<Vec<u8>> {
        let schema = Arc::new(parse_message_type(SCHEMA)?);
        let props = Arc::new(
            WriterProperties::builder()
                .set_compression(Compression::UNCOMPRESSED)
                .set_dictionary_enabled(false)
                .set_created_by(format!("planar-offboard {}", env!("CARGO_PKG_VERSION")))
                .build(),
        );
        let mut buf = Vec::new();
        let mut w = SerializedFileWriter::new(&mut buf, schema, props)?;
        for chunk in rows.chunks(ROW_GROUP) {
            let mut rg = w.next_row_group()?;
            let mut col = 0;
            while let Some(mut c) = rg.next_column()? {
                let f = |g: fn(&Row) -> f64| chunk.iter().map(g).collect::<Vec<f64>>();
                let s = |r: &Row| r.flight.case.start;
                match col {
                    0 => {
                        let v: Vec<i64> = chunk.iter().map(|r| r.flight.case.index as i64).collect();
                        c.typed::<Int64Type>().write_batch(&v, None, None)?;
                    }
                    1..=6 => {
                        let v: Vec<f64> = chunk.iter().map(|r| s(r)[col - 1]).collect();
                        c.typed::<DoubleType>().write_batch(&v, None, None)?;
                    }
                    7..=12 => {
                        let g: fn(&Row) -> f64 = match col {
                            7 => |r| r.flight.case.mass_factor,
                            8 => |r| r.flight.case.inertia_factor,
                            9 => |r| r.flight.case.delay,
                            10 => |r| r.flight.case.motor_tau,
                            11 => |r| r.flight.case.wind[0],
                            _ => |r| r.flight.case.wind[1],
                        };
                        c.typed::<DoubleType>().write_batch(&f(g), None, None)?;
                    }
                    13 => {
                        let v: Vec<bool> = chunk.iter().map(|r| r.flight.case.noise).collect();
                        c.typed::<BoolType>().write_batch(&v, None, None)?;
                    }
                    14 => {
                        let v: Vec<ByteArray> =
                            chunk.iter().map(|r| ByteArray::from(r.flight.failure.map_or("", |w| w.name()))).collect();
                        c.typed::<ByteArrayType>().write_batch(&v, None, None)?;
                    }
                    15..=18 => {
                        let g: fn(&Row) -> f64 = match col {
                            15 => |r| r.flight.settle_time,
                            16 => |r| r.flight.peak_tilt,
                            17 => |r| r.flight.final_error,
                            _ => |r| r.flight.lowest,
                        };
                        c.typed::<DoubleType>().write_batch(&f(g), None, None)?;
                    }
                    19 => {
                        let v: Vec<i64> = chunk.iter().map(|r| r.flight.fallbacks as i64).collect();
                        c.typed::<Int64Type>().write_batch(&v, None, None)?;
                    }
                    _ => {
                        let v: Vec<bool> = chunk.iter().map(|r| r.ground_unavoidable).collect();
                        c.typed::<BoolType>().write_batch(&v, None, None)?;
                    }
                }
                c.close()?;
                col += 1;
            }
            rg.close()?;
        }
        w.close()?;
        Ok(buf)
    }
    enc(rows).expect("writing Parquet to memory with a fixed schema")
}

/// The rows of a Parquet file written by [`encode`]; `path` names it in
/// errors. A truncated file (no footer) or another schema is refused.
pub fn decode(bytes: Vec<u8>, path: &str) -> Result<Vec<Row>, ShardError> {
    let err = parquet_err(path);
    let reader = SerializedFileReader::new(bytes::Bytes::from(bytes)).map_err(&err)?;
    let expected = parse_message_type(SCHEMA).expect("the schema parses");
    let found = reader.metadata().file_metadata().schema();
    if found.get_fields() != expected.get_fields() {
        return Err(ShardError::Corrupt { path: path.to_string(), what: "not the montecarlo rows schema".into() });
    }
    let mut rows = Vec::new();
    for g in 0..reader.num_row_groups() {
        let rg = reader.get_row_group(g).map_err(&err)?;
        let len = rg.metadata().num_rows() as usize;
        let mut d: Vec<Vec<f64>> = vec![Vec::new(); 21];
        let mut ints: Vec<Vec<i64>> = vec![Vec::new(); 21];
        let mut bools: Vec<Vec<bool>> = vec![Vec::new(); 21];
        let mut names: Vec<ByteArray> = Vec::new();
        for c in 0..21 {
            let n = match rg.get_column_reader(c).map_err(&err)? {
                ColumnReader::DoubleColumnReader(mut r) => r.read_records(len, None, None, &mut d[c]),
                ColumnReader::Int64ColumnReader(mut r) => r.read_records(len, None, None, &mut ints[c]),
                ColumnReader::BoolColumnReader(mut r) => r.read_records(len, None, None, &mut bools[c]),
                ColumnReader::ByteArrayColumnReader(mut r) => r.read_records(len, None, None, &mut names),
                _ => unreachable!("the schema was checked"),
            }
            .map_err(&err)?
            .0;
            if n != len {
                return Err(ShardError::Corrupt { path: path.into(), what: format!("column {c}: {n} of {len} rows") });
            }
        }
        for i in 0..len {
            let failure = match names[i].data() {
                b"" => None,
                b"ground" => Some(Failure::Ground),
                b"input-limit" => Some(Failure::InputLimit),
                b"not-settled" => Some(Failure::NotSettled),
                other => {
                    let what = format!("failure {:?}", String::from_utf8_lossy(other));
                    return Err(ShardError::Corrupt { path: path.into(), what });
                }
            };
            let case = Case {
                index: ints[0][i] as usize,
                start: [d[1][i], d[2][i], d[3][i], d[4][i], d[5][i], d[6][i]],
                mass_factor: d[7][i],
                inertia_factor: d[8][i],
                delay: d[9][i],
                motor_tau: d[10][i],
                wind: [d[11][i], d[12][i]],
                noise: bools[13][i],
            };
            let flight = Flight {
                case,
                failure,
                settle_time: d[15][i],
                peak_tilt: d[16][i],
                final_error: d[17][i],
                lowest: d[18][i],
                fallbacks: ints[19][i] as usize,
            };
            rows.push(Row { flight, ground_unavoidable: bools[20][i] });
        }
    }
    Ok(rows)
}

/// Every number of a row as bits (f64 by `to_bits`, so NaN equals NaN):
/// what "the same rows, bit for bit" compares.
pub fn row_bits(r: &Row) -> Vec<u64> {
    let f = &r.flight;
    let c = &f.case;
    let mut v = vec![c.index as u64];
    v.extend(c.start.iter().map(|x| x.to_bits()));
    v.extend([c.mass_factor, c.inertia_factor, c.delay, c.motor_tau, c.wind[0], c.wind[1]].map(f64::to_bits));
    v.push(c.noise as u64);
    v.push(match f.failure {
        None => 0,
        Some(Failure::Ground) => 1,
        Some(Failure::InputLimit) => 2,
        Some(Failure::NotSettled) => 3,
    });
    v.extend([f.settle_time, f.peak_tilt, f.final_error, f.lowest].map(f64::to_bits));
    v.push(f.fallbacks as u64);
    v.push(r.ground_unavoidable as u64);
    v
}

/// One shard as read: where from (for errors), its meta and rows.
#[derive(Debug, Clone)]
pub struct ShardData {
    pub label: String,
    pub meta: ShardMeta,
    pub rows: Vec<Row>,
}

/// Merge shards into the rows of the whole run, in index order, and the
/// meta of the merged run (shard 1/1). Refuses shards of different runs
/// (format, version, seed, n, config, case box), rows that are not the
/// shard's range, overlaps (a shard twice included) and gaps.
pub fn merge(mut shards: Vec<ShardData>) -> Result<(ShardMeta, Vec<Row>), ShardError> {
    let first = shards.first().ok_or(ShardError::Empty)?.clone();
    for s in &shards[1..] {
        let (a, b) = (&first.meta, &s.meta);
        let checks: [(&'static str, String, String); 6] = [
            ("format", a.format.clone(), b.format.clone()),
            ("version", a.version.clone(), b.version.clone()),
            ("seed", a.seed.to_string(), b.seed.to_string()),
            ("n", a.n.to_string(), b.n.to_string()),
            ("config hash", a.config_hash.clone(), b.config_hash.clone()),
            (
                "case box",
                serde_json::to_string(&a.case_box).expect("json"),
                serde_json::to_string(&b.case_box).expect("json"),
            ),
        ];
        for (what, va, vb) in checks {
            if va != vb {
                return Err(ShardError::Mismatch { what, a: first.label.clone(), va, b: s.label.clone(), vb });
            }
        }
    }
    for s in &shards {
        let [start, end] = s.meta.range;
        let ok = s.rows.len() == end.saturating_sub(start)
            && s.rows.iter().enumerate().all(|(i, r)| r.flight.case.index == start + i);
        if !ok || end > s.meta.n {
            let what = format!("its rows are not flights {start}..{end} of {}", s.meta.n);
            return Err(ShardError::Corrupt { path: s.label.clone(), what });
        }
    }
    shards.sort_by_key(|s| (s.meta.range[0], s.meta.range[1]));
    let n = first.meta.n;
    let mut next = 0;
    for (i, s) in shards.iter().enumerate() {
        let [start, end] = s.meta.range;
        if start > next {
            return Err(ShardError::Gap { from: next, to: start, n });
        }
        if start < next {
            let prev = &shards[i - 1];
            let to = end.min(prev.meta.range[1]);
            return Err(ShardError::Overlap { a: prev.label.clone(), b: s.label.clone(), from: start, to });
        }
        next = end;
    }
    if next < n {
        return Err(ShardError::Gap { from: next, to: n, n });
    }
    let rows: Vec<Row> = shards.into_iter().flat_map(|s| s.rows).collect();
    let mut meta = first.meta;
    meta.shard = Shard::ALL;
    meta.range = [0, n];
    Ok((meta, rows))
}

// ---- the file layer: atomic writes, checked reads ----

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> ShardError + '_ {
    move |e| ShardError::Io { path: path.display().to_string(), what: e.to_string() }
}

/// Make `dir` for a shard's output and check it can be written, before any
/// flight: removes a summary left there by an earlier run (so the
/// directory reads as unfinished until this one completes).
pub fn prepare_dir(dir: &Path) -> Result<(), ShardError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let probe = dir.join(format!(".probe-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(io_err(dir))?;
    std::fs::remove_file(&probe).map_err(io_err(&probe))?;
    let summary = dir.join(SUMMARY_FILE);
    match std::fs::remove_file(&summary) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io_err(&summary)(e)),
        _ => Ok(()),
    }
}

/// Write `bytes` to `dir/name` atomically: a temporary name in `dir`,
/// fsync, rename, fsync of the directory.
fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> Result<PathBuf, ShardError> {
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let path = dir.join(name);
    let mut f = std::fs::File::create(&tmp).map_err(io_err(&tmp))?;
    f.write_all(bytes).and_then(|_| f.sync_all()).map_err(io_err(&tmp))?;
    drop(f);
    std::fs::rename(&tmp, &path).map_err(io_err(&path))?;
    std::fs::File::open(dir).and_then(|d| d.sync_all()).map_err(io_err(dir))?;
    Ok(path)
}

/// Write a shard's rows file, then its summary.json (marked complete):
/// returns both paths.
pub fn write_shard(
    dir: &Path,
    meta: &ShardMeta,
    rows_bytes: &[u8],
    summary: &Summary,
) -> Result<[PathBuf; 2], ShardError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let rows = write_atomic(dir, ROWS_FILE, rows_bytes)?;
    let json = write_atomic(dir, SUMMARY_FILE, meta.to_json(summary).as_bytes())?;
    Ok([rows, json])
}

/// Read a shard directory written by [`write_shard`]: its summary must say
/// complete, and the rows file must have the length and checksum it says.
pub fn read_shard(dir: &Path) -> Result<ShardData, ShardError> {
    let label = dir.display().to_string();
    let sp = dir.join(SUMMARY_FILE);
    let text = std::fs::read_to_string(&sp)
        .map_err(|e| ShardError::Unfinished { path: label.clone(), what: format!("{SUMMARY_FILE}: {e}") })?;
    let meta: ShardMeta = serde_json::from_str(&text)
        .map_err(|e| ShardError::Unfinished { path: label.clone(), what: format!("{SUMMARY_FILE}: {e}") })?;
    if !meta.complete {
        return Err(ShardError::Unfinished { path: label, what: "its summary is not marked complete".into() });
    }
    if meta.format != FORMAT {
        return Err(ShardError::Unfinished {
            path: label,
            what: format!("format {:?}, expected {FORMAT:?}", meta.format),
        });
    }
    let rp = dir.join(&meta.rows_file);
    let bytes = std::fs::read(&rp).map_err(io_err(&rp))?;
    let rp_label = rp.display().to_string();
    if bytes.len() as u64 != meta.rows_bytes {
        let what = format!("{} bytes, its summary says {}", bytes.len(), meta.rows_bytes);
        return Err(ShardError::Corrupt { path: rp_label, what });
    }
    let sum = format!("{:016x}", fnv1a64(&bytes));
    if sum != meta.rows_fnv1a64 {
        let what = format!("FNV-1a {sum}, its summary says {}", meta.rows_fnv1a64);
        return Err(ShardError::Corrupt { path: rp_label, what });
    }
    let rows = decode(bytes, &rp_label)?;
    Ok(ShardData { label, meta, rows })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::montecarlo::CaseBox;

    #[test]
    fn shards_parse_and_tile_the_flights() {
        assert_eq!("3/7".parse::<Shard>().unwrap(), Shard { k: 3, of: 7 });
        for bad in ["0/0", "5/4", "0/3", "x/4", "1/", "1", "-1/4", "1/4/2", ""] {
            let e = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(e.contains(&format!("{bad:?}")) && e.contains("K/N"), "{bad}: {e}");
        }
        for (n, of) in [(60, 1), (60, 4), (60, 7), (7, 7), (1_000_003, 13)] {
            let mut next = 0;
            for k in 1..=of {
                let r = Shard { k, of }.range(n);
                assert_eq!(r.start, next);
                assert!(!r.is_empty() && r.len() <= n / of + 1);
                next = r.end;
            }
            assert_eq!(next, n);
        }
        assert!(Shard { k: 1, of: 8 }.check(7).is_err() && Shard { k: 1, of: 7 }.check(7).is_ok());
    }

    fn rows(range: Range<usize>) -> Vec<Row> {
        let b = CaseBox::default();
        range
            .map(|i| {
                let case = Case::draw(3, i, &b);
                // flights with every kind of value, NaN and −0.0 among them,
                // without flying (this test is of the file)
                let failure =
                    [None, Some(Failure::Ground), Some(Failure::InputLimit), Some(Failure::NotSettled)][i % 4];
                let flight = Flight {
                    case,
                    failure,
                    settle_time: if i % 3 == 0 { f64::NAN } else { case.start[0] / 7.0 },
                    peak_tilt: if i % 5 == 0 { -0.0 } else { case.start[2].abs() },
                    final_error: case.wind[0] * 1e-300,
                    lowest: -case.start[4],
                    fallbacks: i * 3,
                };
                Row { flight, ground_unavoidable: i % 2 == 1 }
            })
            .collect()
    }

    #[test]
    fn rows_round_trip_bit_for_bit() {
        let r = rows(0..200);
        let bytes = encode(&r);
        let back = decode(bytes.clone(), "mem").unwrap();
        assert_eq!(back.iter().map(row_bits).collect::<Vec<_>>(), r.iter().map(row_bits).collect::<Vec<_>>());
        // the file is a function of the rows
        assert_eq!(encode(&back), bytes);
        // truncated anywhere: refused, never read as fewer rows
        for cut in [bytes.len() - 1, bytes.len() - 8, bytes.len() / 2, 4, 0] {
            assert!(decode(bytes[..cut].to_vec(), "cut").is_err(), "cut at {cut}");
        }
        assert!(decode(encode(&[]), "empty").unwrap().is_empty());
    }

    fn data(label: &str, seed: u64, n: usize, shard: Shard) -> ShardData {
        let r = shard.range(n);
        let rows = rows(r);
        let meta = ShardMeta::new(seed, n, shard, &Config::default(), &CaseBox::default(), &encode(&rows));
        ShardData { label: label.into(), meta, rows }
    }

    #[test]
    fn merge_puts_shards_in_order_and_refuses_what_is_not_one_run() {
        let all = rows(0..30);
        let parts = vec![
            data("c", 3, 30, Shard { k: 3, of: 3 }),
            data("a", 3, 30, Shard { k: 1, of: 3 }),
            data("b", 3, 30, Shard { k: 2, of: 3 }),
        ];
        let (meta, merged) = merge(parts.clone()).unwrap();
        assert_eq!(merged.iter().map(row_bits).collect::<Vec<_>>(), all.iter().map(row_bits).collect::<Vec<_>>());
        assert_eq!((meta.shard, meta.range), (Shard::ALL, [0, 30]));
        // shards of different splits tile too (0..15, 15..22, 22..30)
        let mixed = vec![
            data("h", 3, 30, Shard { k: 1, of: 2 }),
            data("q4", 3, 30, Shard { k: 4, of: 4 }),
            data("q3", 3, 30, Shard { k: 3, of: 4 }),
        ];
        assert_eq!(
            merge(mixed).unwrap().1.iter().map(row_bits).collect::<Vec<_>>(),
            all.iter().map(row_bits).collect::<Vec<_>>()
        );
        let e = merge(vec![
            data("h", 3, 30, Shard { k: 1, of: 2 }),
            data("b", 3, 30, Shard { k: 2, of: 3 }),
            data("c", 3, 30, Shard { k: 3, of: 3 }),
        ])
        .unwrap_err();
        assert_eq!(e.to_string(), "h and b overlap: flights 10..15 are in both (a shard given twice?)");
        let half = vec![data("h1", 3, 30, Shard { k: 1, of: 2 }), data("t3", 3, 30, Shard { k: 3, of: 3 })];
        assert_eq!(merge(half).unwrap_err().to_string(), "gap: no shard has flights 15..20 of 30");
        let e = merge(vec![parts[1].clone(), parts[1].clone(), parts[2].clone(), parts[0].clone()]).unwrap_err();
        assert_eq!(e.to_string(), "a and a overlap: flights 0..10 are in both (a shard given twice?)");
        let e = merge(vec![parts[1].clone(), parts[2].clone()]).unwrap_err();
        assert_eq!(e.to_string(), "gap: no shard has flights 20..30 of 30");
        let e = merge(vec![parts[1].clone(), data("s", 4, 30, Shard { k: 2, of: 3 })]).unwrap_err();
        assert_eq!(e.to_string(), "a and s differ in seed (3 vs 4): shards of different runs");
        let mut other = parts[2].clone();
        other.meta.config_hash = "fnv1a64:0".into();
        assert!(merge(vec![parts[1].clone(), other]).unwrap_err().to_string().contains("config hash"));
        let mut old = parts[2].clone();
        old.meta.version = "0.0.1".into();
        assert!(merge(vec![parts[1].clone(), old]).unwrap_err().to_string().contains("version"));
        let mut short = parts[2].clone();
        short.rows.pop();
        assert!(merge(vec![short]).unwrap_err().to_string().contains("not flights 10..20"));
        assert!(matches!(merge(vec![]), Err(ShardError::Empty)));
    }

    #[test]
    fn the_config_hash_follows_the_config() {
        let a = Config::default();
        let mut b = a;
        b.controller.motor_tau += 1e-12;
        assert_eq!(config_hash(&a), config_hash(&Config::default()));
        assert_ne!(config_hash(&a), config_hash(&b));
    }
}
