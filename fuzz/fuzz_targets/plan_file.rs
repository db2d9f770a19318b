#![no_main]
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let path = common::input_file("plan.json", data);
    let _ = dahm::planner::plan_file::read_sequence(&path, 3, "prototype");
    let _ = dahm::planner::plan_file::read_sequence(&path, 20, "rps20");
});
