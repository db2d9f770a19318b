#![no_main]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    // The calibration beside the prototype: loaded and cross-checked as every twin
    // command loads it.
    let path = common::input_file("c.toml", data);
    let model_path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/prototype.urdf"));
    if let Ok(model) = dahm::model::load(model_path) {
        let _ = dahm::twin::inputs::TwinInputs::load(
            model,
            model_path,
            None,
            Some(&path),
            dahm::twin::inputs::MissingCalibration::Fail,
        );
    }
});
