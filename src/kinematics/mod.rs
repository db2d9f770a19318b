//! Kinematics: configuration codes, frames and their metric, the two module kinds and
//! the chain. It sits below `model` (the URDF loader builds these types), because the
//! module formulas are the spec's contract and the URDF only supplies their dimensions.

pub mod chain;
pub mod code;
pub mod module;
pub mod pose;
pub mod rps;
pub mod vgt;

pub use chain::{Chain, ChainCache, StateInfo};
pub use code::{actuator_bits, Code, CodeError, STATES_PER_MODULE};
pub use module::{enclosing_ball, Body, Capsule, EnclosingBall, KinematicsError, Module, Plate};
pub use pose::{Pose, DEFAULT_W_ROT_M_PER_RAD};
pub use rps::RpsModule;
pub use vgt::VgtModule;
