//! dahm: digital twin and motion planner for discretely actuated hyper-redundant
//! manipulators (binary manipulators), after Motahari, Zohoor and Korayem, Robotica 2015.
//!
//! Data flows one way: `kinematics` (codes, frames, module formulas, chains) ->
//! `model` (URDF in and out) -> `collision` -> `planner` -> `cli`.

pub mod cli;
pub mod collision;
pub mod kinematics;
pub mod model;
pub mod planner;
pub mod scenario;
pub mod table;
pub mod telemetry;
pub mod twin;
