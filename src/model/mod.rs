//! Models: URDF files in `models/` are the single source of truth for geometry. This
//! room reads them into kinematic chains and writes them from dimensions.

pub mod generate;
pub mod urdf;

pub use generate::{urdf_text, CylinderSpec, ModelSpec};
pub use urdf::{load, Arm, BallConstraint, Model, ModelError, ModelErrorKind};
