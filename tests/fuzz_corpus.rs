//! Every input that ever made a loader fail (found by hand, by the black-box campaign or
//! by `fuzz/run-campaign.sh`) is kept under `tests/fuzz_corpus/<loader>/` and fed to its
//! loader here: each must come back as a clean, typed error (or Ok) quickly, never a
//! panic, an abort or a hang.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn inputs(loader: &str) -> Vec<PathBuf> {
    let dir = crate::repo("tests/fuzz_corpus").join(loader);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|d| d.filter_map(|e| Some(e.ok()?.path())).collect())
        .unwrap_or_default();
    files.sort();
    files
}

/// Run `load` on every input of `loader` and check it returns within 2 s; `Ok(true)` if
/// the loader accepted it.
fn feed(loader: &str, load: impl Fn(&Path) -> bool) -> usize {
    let files = inputs(loader);
    for f in &files {
        let t = Instant::now();
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| load(f)));
        assert!(result.is_ok(), "{}: the loader panicked", f.display());
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "{}: took {:?}",
            f.display(),
            t.elapsed()
        );
    }
    files.len()
}

#[test]
fn every_input_that_ever_failed_gets_a_clean_error_in_bounded_time() {
    let mut total = 0;
    total += feed("urdf", |p| dahm::model::load(p).is_ok());
    total += feed("obstacles", |p| {
        dahm::collision::obstacles::read_box_file(p).is_ok()
    });
    total += feed("scenario", |p| dahm::scenario::load(p).is_ok());
    total += feed("pneumatics", |p| {
        dahm::twin::pneumatic::PneumaticsFile::read(p).is_ok()
    });
    total += feed("calibration", |p| {
        dahm::twin::inputs::read_calibration(p, 9).is_ok()
    });
    total += feed("code", |p| {
        let text = String::from_utf8_lossy(&std::fs::read(p).unwrap()).into_owned();
        [1, 3, 20, 200]
            .iter()
            .any(|&n| dahm::kinematics::Code::parse_for(&text, n).is_ok())
    });
    total += feed("plan_file", |p| {
        dahm::planner::plan_file::read_sequence(p, 3, "prototype").is_ok()
    });
    total += feed("merge", |p| {
        let parts = dahm::merge::split_parts(&std::fs::read(p).unwrap());
        dahm::merge::merge_texts(&parts).is_ok()
    });
    assert!(total >= 2, "{total} inputs");
    // The two that crashed before their bounds: both are refused now, with the reason.
    let deep = dahm::model::load(&crate::repo(
        "tests/fuzz_corpus/urdf/deep_nesting_stack_overflow.urdf",
    ))
    .unwrap_err();
    assert!(
        deep.to_string().contains("nested 65 elements deep"),
        "{deep}"
    );
    let huge = dahm::collision::obstacles::read_box_file(&crate::repo(
        "tests/fuzz_corpus/obstacles/huge_half_extent_epa_panic.toml",
    ))
    .unwrap_err();
    assert!(huge.to_string().contains("box[0].half_extents_m"), "{huge}");
}
