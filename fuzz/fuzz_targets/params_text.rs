#![no_main]
//! See `planar_fuzz::harness::params_text` (fuzz/src/harness.rs) for what is checked.

libfuzzer_sys::fuzz_target!(|data: &[u8]| planar_fuzz::harness::params_text(data));
