#![no_main]
//! Fuzz target `model_card`: see `kspace_fuzz::model_card`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kspace_fuzz::model_card(data));
