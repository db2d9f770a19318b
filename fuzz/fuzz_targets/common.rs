// Shared by the targets: the loaders read files, so each input is written to a file in
// a per-process folder beside a link to the repository's models (scenarios name their
// model relative to themselves).
use std::path::PathBuf;

pub fn input_file(name: &str, data: &[u8]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dahm-fuzz-{}", std::process::id()));
    let scenarios = dir.join("scenarios");
    if !scenarios.exists() {
        std::fs::create_dir_all(&scenarios).unwrap();
        let models = concat!(env!("CARGO_MANIFEST_DIR"), "/../models");
        let _ = std::os::unix::fs::symlink(models, dir.join("models"));
    }
    let path = scenarios.join(name);
    std::fs::write(&path, data).unwrap();
    path
}
