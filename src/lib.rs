//! dahm: digital twin and motion planner for discretely actuated hyper-redundant
//! manipulators (binary manipulators), after Motahari, Zohoor and Korayem, Robotica 2015.
//!
//! Data flows one way: `kinematics` (codes, frames, module formulas, chains) and `model`
//! (URDF in and out) -> `collision` (the `ValidityChecker` seam) -> `planner`
//! (`planner::plan`, the paper's experiments) -> `twin` (an immutable `TwinModel`, running
//! `Twin` states) -> `telemetry` (rerun, plots, output files) -> `scenario` -> `cli`.
//! `ARCHITECTURE.md` is the map.

pub mod cli;
pub mod collision;
pub mod diagnostics;
pub mod kinematics;
pub mod merge;
pub mod model;
pub mod planner;
pub mod progress;
pub mod provenance;
pub mod scenario;
pub mod shard;
pub mod table;
pub mod telemetry;
pub mod twin;
