//! The digital twin of the pneumatic prototype: cylinder pneumatics (`pneumatic`) and
//! the rapier3d world built from the URDF (`world`), runs of it (`replay`) and its input
//! files (`inputs`).

pub mod contacts;
pub mod experiments;
pub mod inputs;
pub mod pneumatic;
pub mod reduced;
pub mod replay;
pub mod world;
