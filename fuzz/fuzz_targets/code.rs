#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        for modules in [1, 3, 20, 200] {
            let _ = dahm::kinematics::Code::parse_for(text, modules);
        }
    }
});
