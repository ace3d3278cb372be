//! The bodies of the fuzz targets (see `harness`), shared with the root
//! crate's `tests/fuzz_regressions.rs`.

pub mod harness;
