#![no_main]
//! Fuzz target `image_state`: see `kspace_fuzz::image_state`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kspace_fuzz::image_state(data));
