#![no_main]
//! Fuzz target `roadmap`: see `kspace_fuzz::roadmap`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kspace_fuzz::roadmap(data));
