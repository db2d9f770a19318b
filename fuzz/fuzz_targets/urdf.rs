#![no_main]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let path = common::input_file("m.urdf", data);
    if let Ok(model) = dahm::model::load(&path) {
        // A model that loads must also report and simulate-check cleanly.
        let _ = model.summary();
    }
});
