//! Obstacle contacts of the arm: the model's one list of arm colliders (barrels and rods
//! as capsules, plates as discs; the rapier engine builds its colliders from the same
//! list) against fixed cuboids, found by parry's contact manifolds at the links' poses.
//! Both engines report contacts from here.
//!
//! Why: a plan audit with obstacles needs contacts, and the reduced engine has no collider
//! pipeline. Each contact becomes one row of the engine's impulse problem: its normal
//! speed through the link's point Jacobian, a non-negative impulse that keeps the gap from
//! closing past zero within the substep, and two friction rows bounded by the friction
//! coefficient times it (Coulomb's pyramid), as rapier's contact constraints are built.

use nalgebra::{Isometry3, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::shape::{Capsule, Cuboid, Cylinder, Shape};

use super::model::{ColliderShape, TwinModel};
use crate::collision::ObstacleShape;
use crate::collision::exact::pose_f32;

/// Friction coefficient of an arm-obstacle contact: rapier's default for both colliders
/// (0.5, averaged), which the reference world's colliders keep.
pub const CONTACT_FRICTION: f64 = 0.5;

/// Contacts are looked for this far out (m), so that a link closing in within a substep is
/// caught before it passes the surface (a speculative contact).
pub const PREDICTION_M: f64 = 2e-3;

/// A reduced arm's link closer to an obstacle than this (m) touches it (its contacts are
/// hard, so a link resting on an obstacle sits at about zero distance, either side; the
/// exact checker's tolerance).
pub const TOUCH_M: f64 = 1e-5;

/// A penetrated contact is pushed out at this fraction of its depth per substep.
pub const DEPTH_CORRECTION: f64 = 0.2;

/// One point where an arm link meets (or nearly meets) an obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactPoint {
    /// The arm's link.
    pub link: usize,
    /// The point on the arm link's surface, world frame, m.
    pub point_m: Vector3<f64>,
    /// Unit normal from the arm into the obstacle, world frame.
    pub normal: Vector3<f64>,
    /// Signed distance, m (negative when they overlap).
    pub distance_m: f64,
}

/// An arm collider as a parry shape: link, pose in the link, shape.
struct ArmCollider {
    link: usize,
    local: Isometry3<f64>,
    shape: Box<dyn Shape>,
}

/// The arm's colliders and the obstacles.
pub struct ContactScene {
    arm: Vec<ArmCollider>,
    obstacles: Vec<(Pose, Cuboid)>,
}

impl std::fmt::Debug for ContactScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "ContactScene({} arm colliders, {} obstacles)",
            self.arm.len(),
            self.obstacles.len()
        )
    }
}

fn v64(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

impl ContactScene {
    /// The model's arm colliders (the list the rapier engine builds its colliders from)
    /// as parry shapes, and the obstacles.
    pub fn new(model: &TwinModel, obstacles: &[ObstacleShape]) -> Self {
        let arm = model
            .colliders()
            .iter()
            .map(|c| {
                let shape: Box<dyn Shape> = match c.shape {
                    ColliderShape::Disc {
                        radius_m,
                        thickness_m,
                    } => Box::new(Cylinder::new(0.5 * thickness_m as f32, radius_m as f32)),
                    ColliderShape::Capsule { radius_m, length_m } => Box::new(Capsule::new_z(
                        (0.5 * length_m - radius_m).max(0.0) as f32,
                        radius_m as f32,
                    )),
                };
                ArmCollider {
                    link: c.link,
                    local: c.local,
                    shape,
                }
            })
            .collect();
        let obstacles = obstacles
            .iter()
            .map(|o| {
                let h = o.half_extents_m;
                (
                    pose_f32(&o.pose),
                    Cuboid::new(Vector::new(h.x as f32, h.y as f32, h.z as f32)),
                )
            })
            .collect();
        Self { arm, obstacles }
    }

    /// Has the scene any obstacle?
    pub fn has_obstacles(&self) -> bool {
        !self.obstacles.is_empty()
    }

    /// The contact manifolds' points (up to a few per pair, as rapier's narrow phase
    /// finds them, so that a face resting on a face is held flat) of every arm collider
    /// and obstacle closer than `margin_m`, with the links at `poses`, into `out`
    /// (cleared first).
    pub fn contacts(&self, poses: &[Isometry3<f64>], margin_m: f64, out: &mut Vec<ContactPoint>) {
        use parry3d::query::{DefaultQueryDispatcher, PersistentQueryDispatcher};
        out.clear();
        let mut manifolds: Vec<parry3d::query::ContactManifold<(), ()>> = Vec::new();
        for c in &self.arm {
            let pose = pose_f32(&(poses[c.link] * c.local));
            for (o_pose, cuboid) in &self.obstacles {
                manifolds.clear();
                let pos12 = pose.inv_mul(o_pose);
                if DefaultQueryDispatcher
                    .contact_manifolds(
                        &pos12,
                        &*c.shape,
                        cuboid,
                        margin_m as f32,
                        &mut manifolds,
                        &mut None,
                    )
                    .is_err()
                {
                    continue;
                }
                for m in &manifolds {
                    let normal = v64(pose.transform_vector(m.local_n1)).normalize();
                    for p in &m.points {
                        if p.dist as f64 > margin_m {
                            continue;
                        }
                        out.push(ContactPoint {
                            link: c.link,
                            point_m: v64(pose.transform_point(p.local_p1)),
                            normal,
                            distance_m: p.dist as f64,
                        });
                    }
                }
            }
        }
    }
}
