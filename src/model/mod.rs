//! Models: URDF files in `models/` are the single source of truth for geometry. This
//! room reads them into kinematic chains and writes them from dimensions.

pub mod generate;
pub mod report;
pub mod urdf;

pub use generate::{CylinderSpec, ModelSpec, urdf_text};
pub use report::{FkFrame, FkReport};
pub use urdf::{Arm, BallConstraint, Model, ModelError, ModelErrorKind, load, parse};
