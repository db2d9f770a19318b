#![no_main]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let path = common::input_file("p.toml", data);
    let _ = dahm::twin::pneumatic::PneumaticsFile::read(&path);
});
