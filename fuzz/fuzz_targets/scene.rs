#![no_main]
//! Fuzz target `scene`: see `kspace_fuzz::scene`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kspace_fuzz::scene(data));
