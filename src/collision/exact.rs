//! Exact continuous collision checking with parry3d: the module bodies from the URDF
//! (legs/links as capsules, plates as thin prisms) at the poses of the constant-speed
//! motion, against the obstacles as exact cuboids.
//!
//! Continuity comes from conservative advancement: at time t every body part's exact
//! distance d_k to the obstacles is measured, and no body point of module k moves
//! faster than the bound V_k (see `motion::MotionTable::body_speed_bounds`), so
//! nothing can touch before t + min_k d_k / V_k. Guarantee (given the speed bound):
//! a change is reported colliding iff some body point comes within `tolerance_m` of an
//! obstacle at some time of the motion; parry runs in f32, so distances carry about
//! 1e-7 m of rounding, far below the default tolerance of 1e-5 m.

use nalgebra::{Isometry3, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::shape::{Capsule, ConvexPolyhedron, Cuboid, Shape};

use super::motion::MotionTable;
use super::obstacles::ObstacleShape;
use crate::kinematics::{Chain, Code, KinematicsError, Module, Pose as _};

/// Default contact tolerance, metres.
pub const DEFAULT_TOLERANCE_M: f64 = 1e-5;
/// Distances are only resolved up to this lookahead; farther counts as "this far".
const LOOKAHEAD_M: f64 = 0.15;

/// A pose as parry's f32 type (the twin's contacts use it too).
pub(crate) fn pose_f32(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        parry3d::math::Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32)
            .normalize(),
    )
}

fn v32(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// A body part at one time: pose, shape, world AABB (lo, hi).
type Part<'a> = (Pose, &'a dyn Shape, Vector3<f64>, Vector3<f64>);

struct Obstacle {
    pose: Pose,
    shape: Cuboid,
    lo: Vector3<f64>,
    hi: Vector3<f64>,
}

impl Obstacle {
    fn of(o: &ObstacleShape) -> Self {
        let r = o.pose.rotation.to_rotation_matrix();
        let ext = r.matrix().abs() * o.half_extents_m;
        let c = o.pose.translation.vector;
        Obstacle {
            pose: pose_f32(&o.pose),
            shape: Cuboid::new(v32(&o.half_extents_m)),
            lo: c - ext,
            hi: c + ext,
        }
    }
}

/// The rigid plate of a module, in its top frame.
enum PlateShape {
    Prism(ConvexPolyhedron),
    Bar(Cuboid, Pose),
}

/// Outcome of an exact check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExactVerdict {
    /// Lowest module (0-based) in contact at the first contact time.
    pub first_module: Option<usize>,
    /// Normalised time of first contact.
    pub contact_t: Option<f64>,
    /// Distance queries made.
    pub queries: usize,
}

impl ExactVerdict {
    pub fn is_collision(&self) -> bool {
        self.first_module.is_some()
    }
}

/// An exact motion validator.
pub struct ExactChecker<M: Module> {
    chain: Chain<M>,
    table: MotionTable<M::Pose>,
    obstacles: Vec<Obstacle>,
    plates: Vec<Vec<PlateShape>>,
    pub tolerance_m: f64,
}

impl<M: Module> std::fmt::Debug for ExactChecker<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "ExactChecker({} modules, {} obstacles)",
            self.chain.module_count(),
            self.obstacles.len()
        )
    }
}

impl<M: Module + PartialEq> ExactChecker<M> {
    pub fn new(chain: &Chain<M>, obstacles: &[ObstacleShape]) -> Result<Self, KinematicsError> {
        let table = MotionTable::new(chain, 1)?;
        let mut plates = Vec::with_capacity(chain.module_count());
        for m in &chain.modules {
            let lengths = m.state_lengths_m(0);
            let top_from_base = m.top_from_base(lengths)?.to_iso3();
            let base_to_top = top_from_base.inverse();
            let body = m.body(lengths)?;
            let mut shapes = Vec::new();
            for p in &body.plates {
                let local: Vec<Vector3<f64>> = p
                    .vertices
                    .iter()
                    .map(|v| base_to_top.transform_point(&(*v).into()).coords)
                    .collect();
                let half_t = 0.5 * p.thickness_m;
                if local.len() >= 3 {
                    let n = (local[1] - local[0])
                        .cross(&(local[2] - local[0]))
                        .normalize();
                    let pts: Vec<Vector> = local
                        .iter()
                        .flat_map(|v| [v32(&(v + n * half_t)), v32(&(v - n * half_t))])
                        .collect();
                    if let Some(hull) = ConvexPolyhedron::from_convex_hull(&pts) {
                        shapes.push(PlateShape::Prism(hull));
                    }
                } else if let [a, b] = local.as_slice() {
                    // A bar in the plane: length |ab|, thickness t in-plane and across.
                    let mid = 0.5 * (a + b);
                    let len = (b - a).norm();
                    let dir = (b - a) / len;
                    let angle = (-dir.z).atan2(dir.x); // rotation about y taking x to dir
                    let pose = Pose::from_parts(
                        v32(&mid),
                        parry3d::math::Rotation::from_rotation_y(angle as f32),
                    );
                    shapes.push(PlateShape::Bar(
                        Cuboid::new(Vector::new(0.5 * len as f32, half_t as f32, half_t as f32)),
                        pose,
                    ));
                }
            }
            plates.push(shapes);
        }
        let obstacles = obstacles.iter().map(Obstacle::of).collect();
        Ok(Self {
            chain: chain.clone(),
            table,
            obstacles,
            plates,
            tolerance_m: DEFAULT_TOLERANCE_M,
        })
    }

    /// Signed distance (negative: penetration depth) of each module's body to the
    /// nearest obstacle at normalised time `t` of `from -> to`, capped at the lookahead.
    /// Returns `(per-module distance, queries)`.
    pub fn distances_at(
        &self,
        from: &Code,
        to: &Code,
        t: f64,
        signed: bool,
    ) -> Result<(Vec<f64>, usize), KinematicsError> {
        self.distances_to(&self.obstacles, from, to, t, signed, LOOKAHEAD_M)
    }

    /// The signed distance (negative: penetration depth) of the arm's body in `code`
    /// from `shape`, which need not be one of the checker's obstacles, capped at
    /// `cap_m`, m.
    pub fn clearance_m(
        &self,
        code: &Code,
        shape: &ObstacleShape,
        cap_m: f64,
    ) -> Result<f64, KinematicsError> {
        let (d, _) = self.distances_to(&[Obstacle::of(shape)], code, code, 0.0, true, cap_m)?;
        Ok(d.into_iter().fold(cap_m, f64::min))
    }

    /// [`Self::distances_at`] to `obstacles`, capped at `lookahead_m`.
    fn distances_to(
        &self,
        obstacles: &[Obstacle],
        from: &Code,
        to: &Code,
        t: f64,
        signed: bool,
        lookahead_m: f64,
    ) -> Result<(Vec<f64>, usize), KinematicsError> {
        let lengths = self.chain.lengths_between(from, to, t);
        let mut base = M::Pose::identity();
        let mut out = Vec::with_capacity(lengths.len());
        let mut queries = 0;
        for (k, m) in self.chain.modules.iter().enumerate() {
            let body = m.body(lengths[k])?;
            let top_from_base = m.top_from_base(lengths[k])?;
            let top = base.compose(&top_from_base);
            let world = |v: &Vector3<f64>| base.transform_point3(v);
            let capsules: Vec<(Capsule, Vector3<f64>, Vector3<f64>)> = body
                .capsules
                .iter()
                .map(|c| {
                    let (a, b) = (world(&c.a), world(&c.b));
                    let r = Vector3::repeat(c.radius_m);
                    (
                        Capsule::new(v32(&a), v32(&b), c.radius_m as f32),
                        a.inf(&b) - r,
                        a.sup(&b) + r,
                    )
                })
                .collect();
            let mut parts: Vec<Part<'_>> = capsules
                .iter()
                .map(|(c, lo, hi)| (Pose::IDENTITY, c as &dyn Shape, *lo, *hi))
                .collect();
            let top_pose = pose_f32(&top.to_iso3());
            for p in &self.plates[k] {
                let (pose, shape): (Pose, &dyn Shape) = match p {
                    PlateShape::Prism(h) => (top_pose, h),
                    PlateShape::Bar(c, local) => (top_pose * *local, c),
                };
                let aabb = shape.compute_aabb(&pose);
                let lo = Vector3::new(aabb.mins.x as f64, aabb.mins.y as f64, aabb.mins.z as f64);
                let hi = Vector3::new(aabb.maxs.x as f64, aabb.maxs.y as f64, aabb.maxs.z as f64);
                parts.push((pose, shape, lo, hi));
            }
            let mut d_min = lookahead_m;
            for (pose, shape, lo, hi) in &parts {
                for o in obstacles {
                    let gap = (o.lo - hi).sup(&(lo - o.hi)).max();
                    if gap > d_min {
                        continue;
                    }
                    queries += 1;
                    let d = if signed {
                        match parry3d::query::contact(pose, *shape, &o.pose, &o.shape, d_min as f32)
                        {
                            Ok(Some(c)) => c.dist as f64,
                            _ => d_min,
                        }
                    } else {
                        parry3d::query::distance(pose, *shape, &o.pose, &o.shape)
                            .map_or(0.0, |s| s.distance as f64)
                    };
                    d_min = d_min.min(d);
                }
            }
            out.push(d_min);
            base = top;
        }
        Ok((out, queries))
    }

    /// Continuous check of the change `from -> to` by conservative advancement.
    pub fn check(&self, from: &Code, to: &Code) -> Result<ExactVerdict, KinematicsError> {
        let v = self.table.body_speed_bounds(from.states(), to.states());
        let mut t = 0.0_f64;
        let mut queries = 0;
        loop {
            let (d, q) = self.distances_at(from, to, t, false)?;
            queries += q;
            if let Some(k) = d.iter().position(|dk| *dk < self.tolerance_m) {
                return Ok(ExactVerdict {
                    first_module: Some(k),
                    contact_t: Some(t),
                    queries,
                });
            }
            if t >= 1.0 {
                break;
            }
            let step = d
                .iter()
                .zip(&v)
                .map(|(dk, vk)| {
                    if *vk > 0.0 {
                        (dk - 0.5 * self.tolerance_m) / vk
                    } else {
                        f64::INFINITY
                    }
                })
                .fold(f64::INFINITY, f64::min);
            t = (t + step).min(1.0);
        }
        Ok(ExactVerdict {
            first_module: None,
            contact_t: None,
            queries,
        })
    }

    /// Deepest penetration (metres, >= 0) over `samples + 1` evenly spaced times.
    pub fn max_penetration_m(
        &self,
        from: &Code,
        to: &Code,
        samples: usize,
    ) -> Result<f64, KinematicsError> {
        let mut worst = 0.0_f64;
        for i in 0..=samples.max(1) {
            let t = i as f64 / samples.max(1) as f64;
            let (d, _) = self.distances_at(from, to, t, true)?;
            worst = d.iter().fold(worst, |w, dk| w.max(-dk));
        }
        Ok(worst)
    }
}
