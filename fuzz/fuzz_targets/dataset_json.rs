#![no_main]
//! Fuzz target `dataset_json`: see `kspace_fuzz::dataset_json`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kspace_fuzz::dataset_json(data));
