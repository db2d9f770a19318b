#![no_main]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    // A calibration of the 9-cylinder prototype, read and checked as every twin command
    // reads it (the model and pneumatics are loaded once elsewhere; fuzzing them here
    // would only slow the campaign down).
    let path = common::input_file("c.toml", data);
    let _ = dahm::twin::inputs::read_calibration(&path, 9);
});
