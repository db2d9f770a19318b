//! Telemetry: the only room that knows rerun. Commands open a [`Recorder`] (a file, a
//! spawned viewer, a gRPC connection, or nothing), and the logging functions turn
//! library data (scenes, plans, poses) into rerun entities. A disabled recorder is a
//! no-op, so tests and benchmarks pay nothing.
//!
//! Entities (stable names; see the README):
//! - `world` — view coordinates, Z up (static)
//! - `world/case_space` — the case-space square/cube (static `Boxes3D`)
//! - `world/obstacles` — obstacle cuboids (static `Boxes3D`)
//! - `world/grid/occupied` — obstacle-matrix cells (static `Boxes3D`)
//! - `world/arm/frames/m{k}` — module k's top frame (`Transform3D`, world pose)
//! - `world/arm/body` — legs/links and plates (`LineStrips3D`)
//! - `world/plan/trajectory`, `world/plan/precision_frames`, `world/plan/traced` — the
//!   desired straight trajectory, the precision frames and the traced end-frame path
//! - `world/plan/swept` — swept cells of the current change (per `step`)
//! - `plan/config`, `plan/summary` — commanded code per step, status and errors (text)
//!
//! Timelines: `step` (planner steps: one per commanded configuration) and `sim_time`
//! (seconds; the constant-speed replay of a plan, each change taking one second).

pub mod files;
pub mod plot;
pub mod rerun_log;

pub use rerun_log::{RecordOptions, Recorder, TelemetryError};
