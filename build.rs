//! Build script: the git commit the binary is built from and whether the working tree
//! differed from it, for the provenance every result records (`src/provenance.rs`).
//! Outside a git checkout (a source tarball) both are "unknown".

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

fn main() {
    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".to_owned());
    let dirty = match git(&["status", "--porcelain", "--untracked-files=no"]) {
        Some(status) => (!status.is_empty()).to_string(),
        None => "unknown".to_owned(),
    };
    println!("cargo:rustc-env=DAHM_GIT_COMMIT={commit}");
    println!("cargo:rustc-env=DAHM_GIT_DIRTY={dirty}");
    // A new commit, a staged change or an edited source changes what is recorded. A
    // commit on a branch leaves .git/HEAD as it is ("ref: refs/heads/main") and moves the
    // branch's ref, so that file is watched too (and packed-refs, where a ref may live;
    // only files that exist: cargo reruns a script whose watched file is missing every
    // time).
    for path in [
        ".git/HEAD",
        ".git/index",
        "src",
        "models",
        "Cargo.toml",
        "Cargo.lock",
    ] {
        println!("cargo:rerun-if-changed={path}");
    }
    let branch = std::fs::read_to_string(".git/HEAD").ok().and_then(|head| {
        head.strip_prefix("ref: ")
            .map(|r| format!(".git/{}", r.trim()))
    });
    for path in branch.into_iter().chain([".git/packed-refs".to_owned()]) {
        if std::path::Path::new(&path).exists() {
            println!("cargo:rerun-if-changed={path}");
        }
    }
}
