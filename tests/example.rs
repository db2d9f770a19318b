//! The library example (`examples/library.rs`) runs and gives sane numbers.

#[allow(dead_code, reason = "the example's main is not called here")]
#[path = "../examples/library.rs"]
mod library;

#[test]
fn the_library_example_runs() {
    let s = library::run(&crate::repo("")).unwrap();
    assert!(s.error1.is_finite() && s.error1 < 0.05, "{s:?}");
    assert!(s.exact_collision_free, "{s:?}");
    // The paper's worst cylinder deviates by about a third of its stroke.
    assert!(s.m1c2_max_dev > 0.2 && s.m1c2_max_dev < 0.45, "{s:?}");
}
