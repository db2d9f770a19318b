#![no_main]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let path = common::input_file("s.toml", data);
    // Ok or a typed error, never a panic; libFuzzer's -timeout bounds the time.
    let _ = dahm::scenario::load(&path);
});
