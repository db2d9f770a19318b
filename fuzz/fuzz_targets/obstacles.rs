#![no_main]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let path = common::input_file("o.toml", data);
    let _ = dahm::collision::obstacles::read_box_file(&path);
});
