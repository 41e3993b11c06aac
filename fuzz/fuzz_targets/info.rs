//! Parsing and validation only (`read_info`), on arbitrary bytes.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = fxz::decode::read_info(data, &fxz::Limits::default());
});
