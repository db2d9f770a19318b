//! The one seam between a twin's state (`twin::state`) and what integrates its arm: the
//! reduced-coordinate engine (`twin::reduced`) or the rapier3d world (`twin::rapier`).
//! A `Twin` holds one `Box<dyn ArmEngine>` chosen once in `Twin::new`; every reading of
//! the arm goes through the link poses and cylinder readings this trait gives, so no
//! accessor of `Twin` branches on the engine, and a reduced twin holds no rapier world.

use std::sync::Arc;

use nalgebra::Isometry3;

use super::contacts::ContactScene;
use super::model::{TwinError, TwinModel};
use crate::collision::ObstacleShape;

/// One cylinder's node-to-node length and rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CylinderReading {
    pub length_m: f64,
    pub rate_m_per_s: f64,
}

/// `load(i, x_m, rate_m_per_s)`: cylinder i's axial force (N, + extends) and its dry
/// friction's bound (N) for the coming step, at piston position `x_m` from the retracted
/// end and the rate (`CylinderState::load_for_step`).
pub(super) type Loads<'a> = dyn FnMut(usize, f64, f64) -> (f64, f64) + 'a;

/// An engine's state of the arm.
pub(super) trait ArmEngine: std::fmt::Debug + Send {
    /// The engine's name as results and recordings give it.
    fn name(&self) -> &'static str;
    /// World poses of every link now, in the model's link order.
    fn poses(&self) -> &[Isometry3<f64>];
    /// Cylinder `i`'s length and rate now (model order).
    fn reading(&self, model: &TwinModel, i: usize) -> CylinderReading;
    /// Advance by `dt_s` (the model's step, or a part of it: `TwinModel::coupling_substeps`)
    /// with the loads `load` gives, held over it.
    fn step(&mut self, model: &TwinModel, dt_s: f64, load: &mut Loads<'_>)
    -> Result<(), TwinError>;
    /// Let the arm's colliders touch `obstacles` (`scene` holds both as parry shapes).
    fn add_obstacles(
        &mut self,
        model: &TwinModel,
        scene: &Arc<ContactScene>,
        obstacles: &[ObstacleShape],
    );
    /// A copy that steps on independently.
    fn boxed_clone(&self) -> Box<dyn ArmEngine>;
}
