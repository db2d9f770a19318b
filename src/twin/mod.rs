//! The digital twin of the pneumatic prototype: cylinder pneumatics (`pneumatic`) and
//! the rapier3d world built from the URDF (`world`).

pub mod pneumatic;
pub mod replay;
pub mod world;
