//! Obstacle contacts of the arm: the model's one list of arm colliders (barrels and rods
//! as capsules, plates as discs; the rapier engine builds its colliders from the same
//! list) against fixed cuboids, found by parry's contact manifolds at the links' poses.
//! Both engines report contacts from here, and the reduced engine's contact rows of its
//! impulse problem are built and swept here ([`impulse_rows`], [`sweep_contacts`]).
//!
//! Why: a plan audit with obstacles needs contacts, and the reduced engine has no collider
//! pipeline. Each contact becomes one row of the engine's impulse problem: its normal
//! speed through the link's point Jacobian, a non-negative impulse that keeps the gap from
//! closing past zero within the substep, and two friction rows bounded by the friction
//! coefficient times it (Coulomb's pyramid), as rapier's contact constraints are built.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3xX, Vector3};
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
    /// Each obstacle's bounding box (they never move).
    obstacle_boxes: Vec<parry3d::bounding_volume::Aabb>,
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
            .collect::<Vec<_>>();
        let obstacle_boxes = obstacles
            .iter()
            .map(|(pose, cuboid)| cuboid.compute_aabb(pose))
            .collect();
        Self {
            arm,
            obstacles,
            obstacle_boxes,
        }
    }

    /// The deepest overlap of an arm collider with an obstacle with the links at `poses`:
    /// its depth (m, above 0) and the link, or None when nothing overlaps. Exact (parry's
    /// contact query on the capsules, discs and cuboids), each pair first culled by its
    /// bounding boxes.
    pub fn deepest_penetration(&self, poses: &[Isometry3<f64>]) -> Option<(f64, usize)> {
        use parry3d::bounding_volume::BoundingVolume as _;
        let mut deepest: Option<(f64, usize)> = None;
        for c in &self.arm {
            let pose = pose_f32(&(poses[c.link] * c.local));
            let aabb = c.shape.compute_aabb(&pose);
            for ((o_pose, cuboid), o_aabb) in self.obstacles.iter().zip(&self.obstacle_boxes) {
                if !aabb.intersects(o_aabb) {
                    continue;
                }
                let Ok(Some(contact)) =
                    parry3d::query::contact(&pose, &*c.shape, o_pose, cuboid, 0.0)
                else {
                    continue;
                };
                let depth = -(contact.dist as f64);
                if depth > 0.0 && deepest.is_none_or(|(d, _)| depth > d) {
                    deepest = Some((depth, c.link));
                }
            }
        }
        deepest
    }

    /// The nearest arm collider to an obstacle, when it is closer than `margin_m`: its
    /// signed distance (m, negative: overlap depth) and link; None when every collider
    /// keeps `margin_m`. Exact (parry's contact query with `margin_m` as prediction),
    /// each pair first culled by its bounding boxes grown by the margin.
    pub fn nearest_within(&self, poses: &[Isometry3<f64>], margin_m: f64) -> Option<(f64, usize)> {
        use parry3d::bounding_volume::BoundingVolume as _;
        let mut nearest: Option<(f64, usize)> = None;
        for c in &self.arm {
            let pose = pose_f32(&(poses[c.link] * c.local));
            let aabb = c.shape.compute_aabb(&pose).loosened(margin_m as f32);
            for ((o_pose, cuboid), o_aabb) in self.obstacles.iter().zip(&self.obstacle_boxes) {
                if !aabb.intersects(o_aabb) {
                    continue;
                }
                let Ok(Some(contact)) =
                    parry3d::query::contact(&pose, &*c.shape, o_pose, cuboid, margin_m as f32)
                else {
                    continue;
                };
                let d = contact.dist as f64;
                if d < margin_m && nearest.is_none_or(|(n, _)| d < n) {
                    nearest = Some((d, c.link));
                }
            }
        }
        nearest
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

/// A penetrated contact is pushed out no faster than this, m/s (rapier caps its
/// corrective speed too): an obstacle around a link pushes it out over many steps
/// instead of flinging the arm.
const MAX_PUSH_OUT_M_PER_S: f64 = 0.1;
/// A penetration deeper than this (m) is not pushed out, only kept from deepening: the
/// arm meets obstacles within a substep's motion (2 mm is looked ahead), so a deeper one
/// was there from the start.
const DEEP_PENETRATION_M: f64 = 1e-3;
/// A contact whose effective inverse mass along its normal is below this fraction of
/// the largest coordinate's is not pushed out either (it would take the coordinates
/// racing to move it).
const HARD_TO_MOVE: f64 = 1e-3;
/// A contact row whose effective inverse mass is below this fraction of the largest
/// coordinate's is dropped: the coordinates cannot move that point along the normal (a
/// barrel's hinge inside an obstacle), and its impulse would be unbounded.
const IMMOVABLE_CONTACT: f64 = 1e-9;

/// One contact's rows in the impulse problem: the normal and two tangents, each as its
/// row of speeds g (dof), W g^T and g W g^T.
#[derive(Debug, Clone)]
pub(super) struct ContactRows {
    /// Normal, then the two tangents.
    g: [DVector<f64>; 3],
    wg: [DVector<f64>; 3],
    k: [f64; 3],
    /// Largest normal speed into the obstacle the substep allows, m/s.
    bound_m_per_s: f64,
}

/// The rows of every contact of `scene` within the prediction distance at the links'
/// `poses`, with each link's origin and angular Jacobians `jo`, `jw` (3 x dof) of this
/// substep and the coordinates' inverse mass matrix `w`, for a substep of `h`.
pub(super) fn impulse_rows(
    scene: &ContactScene,
    poses: &[Isometry3<f64>],
    jo: &[Matrix3xX<f64>],
    jw: &[Matrix3xX<f64>],
    w: &DMatrix<f64>,
    h: f64,
) -> Vec<ContactRows> {
    let mut points = Vec::new();
    scene.contacts(poses, PREDICTION_M, &mut points);
    let dof = w.nrows();
    let floor = IMMOVABLE_CONTACT * (0..dof).fold(0.0_f64, |m, i| m.max(w[(i, i)]));
    points
        .iter()
        .filter_map(|p| {
            // The contact point's velocity Jacobian, 3 x dof: v_o + w x r.
            let r = p.point_m - poses[p.link].translation.vector;
            let mut jp = jo[p.link].clone();
            sub_cross(jp.as_mut_slice(), &r, jw[p.link].as_slice());
            let n = p.normal;
            let t1 = n
                .cross(&if n.x.abs() < 0.9 {
                    Vector3::x()
                } else {
                    Vector3::y()
                })
                .normalize();
            let t2 = n.cross(&t1);
            let g = [n, t1, t2]
                .map(|d| DVector::from_iterator(dof, (0..dof).map(|c| d.dot(&jp.column(c)))));
            let wg = [0, 1, 2].map(|i| w * &g[i]);
            let k = [0, 1, 2].map(|i| g[i].dot(&wg[i]).max(floor));
            // A gap closes within the substep at most; a shallow penetration is pushed
            // out at a fraction of its depth per substep (at most MAX_PUSH_OUT); a deep
            // one (an obstacle placed over a link), or one at a point the coordinates
            // can hardly move along the normal, is only kept from deepening.
            let hard_to_move = k[0] < HARD_TO_MOVE * floor / IMMOVABLE_CONTACT;
            let bound_m_per_s = if p.distance_m > 0.0 {
                p.distance_m / h
            } else if p.distance_m > -DEEP_PENETRATION_M && !hard_to_move {
                (DEPTH_CORRECTION * p.distance_m / h).max(-MAX_PUSH_OUT_M_PER_S)
            } else {
                0.0
            };
            (k[0] > floor).then_some(ContactRows {
                g,
                wg,
                k,
                bound_m_per_s,
            })
        })
        .collect()
}

/// One Gauss-Seidel pass over the contact rows: each normal impulse (in `impulses`, three
/// per row: normal, then the two tangents) no faster into the obstacle than its bound and
/// pushing only, each friction impulse toward no sliding within Coulomb's pyramid; `v`
/// (the coordinates' speeds) takes every change. Returns the largest change, N s.
pub(super) fn sweep_contacts(rows: &[ContactRows], impulses: &mut [f64], v: &mut [f64]) -> f64 {
    let mut change = 0.0_f64;
    for (row, l) in rows.iter().zip(impulses.chunks_exact_mut(3)) {
        let (normal, friction) = l.split_at_mut(1);
        // The normal: no faster into the obstacle than the bound, pushing only.
        let u = dot(&row.g[0], v);
        let new = (normal[0] + (u - row.bound_m_per_s) / row.k[0]).max(0.0);
        change = change.max(push(v, &row.wg[0], &mut normal[0], new));
        // Friction: toward no sliding, within the pyramid of the friction cone.
        let cap = CONTACT_FRICTION * normal[0];
        for (t, lt) in friction.iter_mut().enumerate() {
            let u = dot(&row.g[t + 1], v);
            let new = (*lt + u / row.k[t + 1]).clamp(-cap, cap);
            change = change.max(push(v, &row.wg[t + 1], lt, new));
        }
    }
    change
}

/// g . v.
fn dot(g: &DVector<f64>, v: &[f64]) -> f64 {
    g.iter().zip(v).map(|(a, b)| a * b).sum()
}

/// Set a contact row's impulse from `*lambda` to `new`, which takes W g^T times the change
/// off the speeds; the change's size.
fn push(v: &mut [f64], wg: &DVector<f64>, lambda: &mut f64, new: f64) -> f64 {
    let d = new - *lambda;
    if d != 0.0 {
        *lambda = new;
        for (vj, a) in v.iter_mut().zip(wg.iter()) {
            *vj -= a * d;
        }
    }
    d.abs()
}

/// `out -= [r]x j`, column by column: the velocity a point at `r` from a frame's origin
/// gains from the frame's turning, `v = v_o + w x r = v_o - r x w`.
/// (Both as column-major 3 x N slices.)
pub(super) fn sub_cross(out: &mut [f64], r: &Vector3<f64>, j: &[f64]) {
    for (o, w) in out.chunks_exact_mut(3).zip(j.chunks_exact(3)) {
        let c = r.cross(&Vector3::new(w[0], w[1], w[2]));
        o[0] -= c[0];
        o[1] -= c[1];
        o[2] -= c[2];
    }
}
