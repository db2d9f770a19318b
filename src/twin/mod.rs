//! The digital twin of a pneumatic 3-RPS arm, in the model/data shape of MuJoCo:
//!
//! - `settings`: the engine choice and the solver settings, validated once;
//! - `model`: the immutable [`TwinModel`] (bodies, joints, closures, cylinders, the arm's
//!   one list of colliders, the link tree) read from the URDF;
//! - `state`: a running [`Twin`], one state of a model, stepping through the seam in
//!   `engine` to one of the two engines, `reduced` (the default: the cylinder lengths as
//!   coordinates, solved to convergence) or `rapier` (rapier3d's impulse-joint world);
//! - `pneumatic`: the cylinders' ISO 6358 pneumatics and the cylinder law both engines
//!   load their arms with; `contacts`: arm-obstacle contacts for both engines;
//! - `inputs` (the files), `replay` (transitions, calibration, plan execution, audits)
//!   and `experiments` (the studies behind `dahm bench twin` and `dahm twin …`).
//!
//! - `checker`: `--collision dynamic`, a change judged by the twin's own motion;
//!   `schedule` and `brake`: valve schedules (switching offsets, brake windows) searched
//!   with the twin.
//!
//! Files import downward only: settings ← model ← contacts ← engine ← {reduced, rapier}
//! ← state ← replay ← checker ← brake ← schedule ← timing ← experiments.

pub mod brake;
pub mod checker;
pub mod contacts;
pub mod deviation;
mod engine;
pub mod execution;
pub mod experiments;
pub mod inputs;
pub mod model;
pub mod pneumatic;
mod rapier;
mod recursive;
mod reduced;
pub mod replay;
pub mod schedule;
pub mod settings;
pub mod state;
pub mod timing;
pub mod tracking;

pub use engine::CylinderReading;
pub use model::{ArmCollider, ColliderShape, LegShape, TwinCylinder, TwinError, TwinModel};
pub use rapier::CylinderRig;
pub use settings::{Engine, RAPIER_PRECISION, SettingsError, SettingsField, TwinSettings};
pub use state::{FrameError, LegSegment, ObstacleContacts, Twin};
