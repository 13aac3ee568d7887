#![no_main]
//! Fuzz target `path`: see `kspace_fuzz::path`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kspace_fuzz::path(data));
