//! Kinematics: configuration codes, frames and their metric, the two module kinds and
//! the chain. It sits below `model` (the URDF loader builds these types), because the
//! module formulas are the spec's contract and the URDF only supplies their dimensions.

pub mod chain;
pub mod code;
pub mod index;
pub mod module;
pub mod pose;
pub mod rps;
pub mod vgt;

pub use chain::{Chain, ChainCache, MAX_SUFFIX_MODULES, StateInfo, SuffixTables};
pub use code::{Code, CodeError, STATES_PER_MODULE, actuator_bits};
pub use index::{FrameIndex, Nearest};
pub use module::{Body, Capsule, EnclosingBall, KinematicsError, Module, Plate, enclosing_ball};
pub use pose::{DEFAULT_W_ROT_M_PER_RAD, Pose};
pub use rps::RpsModule;
pub use vgt::VgtModule;
