#![no_main]
//! See `planar_fuzz::harness::sensor_path` (fuzz/src/harness.rs) for what is checked.

libfuzzer_sys::fuzz_target!(|data: &[u8]| planar_fuzz::harness::sensor_path(data));
