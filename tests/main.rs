//! One integration test binary (one link of rapier + rerun): kinematics properties,
//! URDF models, collision checkers and the CLI contract.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test fixtures fail loudly"
)]

mod cli;
mod collision;
mod example;
mod fuzz_corpus;
mod kinematics;
mod models;
mod planner;
mod robustness;
mod scenarios;
mod telemetry;
mod twin;

use std::path::PathBuf;

pub fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path)
}
