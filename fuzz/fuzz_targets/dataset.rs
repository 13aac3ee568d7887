#![no_main]
//! Fuzz target `dataset`: see `kspace_fuzz::dataset`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kspace_fuzz::dataset(data));
