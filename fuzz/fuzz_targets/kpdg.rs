#![no_main]
//! Fuzz target `kpdg`: see `kspace_fuzz::kpdg`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kspace_fuzz::kpdg(data));
