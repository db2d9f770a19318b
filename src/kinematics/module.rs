//! What every module kind offers the rest of dahm: forward kinematics at any actuator
//! lengths, its body as capsules and thin plates for exact collision, and an enclosing
//! circle/sphere ("circum circle" of the paper, section 3.3) for the grid checker.

use nalgebra::Vector3;

use super::pose::Pose;

/// Errors of module kinematics.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    #[error("{kind} module: actuator lengths {lengths_m:?} m admit no assembly ({reason})")]
    NoAssembly {
        kind: &'static str,
        lengths_m: [f64; 3],
        reason: &'static str,
    },
    #[error("{kind} module: closure did not converge (residual {residual_m:e} m)")]
    NotConverged { kind: &'static str, residual_m: f64 },
}

/// A capsule: segment `a`-`b` inflated by `radius_m` (3D embedding, module base frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    pub a: Vector3<f64>,
    pub b: Vector3<f64>,
    pub radius_m: f64,
}

/// A thin plate: the convex polygon `vertices` thickened by `thickness_m` along its
/// normal (centred on the polygon's plane). Planar arms' links use two vertices
/// (a bar) and are thickened in the plane.
#[derive(Debug, Clone, PartialEq)]
pub struct Plate {
    pub vertices: Vec<Vector3<f64>>,
    pub thickness_m: f64,
}

/// The body of one module at given actuator lengths, in its base frame (3D embedding).
/// It covers the module's actuators and its top link/plate; the base link/plate belongs
/// to the module below (or to the fixed base).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Body {
    pub capsules: Vec<Capsule>,
    pub plates: Vec<Plate>,
}

impl Body {
    /// Balls `(centre, radius)` whose convex hulls (per part) make up the body: every body
    /// point lies in the hull of one part's balls.
    pub fn balls(&self) -> Vec<(Vector3<f64>, f64)> {
        let mut out = Vec::new();
        for c in &self.capsules {
            out.push((c.a, c.radius_m));
            out.push((c.b, c.radius_m));
        }
        for p in &self.plates {
            for v in &p.vertices {
                out.push((*v, 0.5 * p.thickness_m));
            }
        }
        out
    }

    /// Body in another frame: `p_other = other_from_this * p`.
    pub fn transformed<P: Pose>(&self, other_from_this: &P) -> Body {
        let t = |v: &Vector3<f64>| other_from_this.transform_point3(v);
        Body {
            capsules: self
                .capsules
                .iter()
                .map(|c| Capsule {
                    a: t(&c.a),
                    b: t(&c.b),
                    radius_m: c.radius_m,
                })
                .collect(),
            plates: self
                .plates
                .iter()
                .map(|p| Plate {
                    vertices: p.vertices.iter().map(t).collect(),
                    thickness_m: p.thickness_m,
                })
                .collect(),
        }
    }
}

/// A ball (sphere, or circle in the xz-plane for planar arms) enclosing a whole body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnclosingBall {
    pub centre_m: Vector3<f64>,
    pub radius_m: f64,
}

/// Near-minimal enclosing ball of a set of balls (Badoiu-Clarkson iterations, then the
/// exact radius about the final centre, so containment holds whatever the convergence).
/// A ball containing every part's balls contains their hulls, hence the whole body.
pub fn enclosing_ball(balls: &[(Vector3<f64>, f64)]) -> EnclosingBall {
    let Some(first) = balls.first() else {
        return EnclosingBall {
            centre_m: Vector3::zeros(),
            radius_m: 0.0,
        };
    };
    let reach = |c: &Vector3<f64>, (p, r): &(Vector3<f64>, f64)| (p - c).norm() + r;
    let mut centre = first.0;
    for k in 1..500 {
        let far = balls
            .iter()
            .max_by(|x, y| reach(&centre, x).total_cmp(&reach(&centre, y)))
            .unwrap_or(first);
        // Move towards the far ball's far side.
        let dir = far.0 - centre;
        let n = dir.norm();
        let target = if n > 0.0 {
            far.0 + dir / n * far.1
        } else {
            far.0
        };
        centre += (target - centre) / (k as f64 + 1.0);
    }
    let radius_m = balls
        .iter()
        .map(|b| reach(&centre, b))
        .fold(0.0_f64, f64::max);
    EnclosingBall {
        centre_m: centre,
        radius_m,
    }
}

/// A kind of module: the kinematics of one stage of the stack.
pub trait Module: Clone + std::fmt::Debug + Send + Sync + 'static {
    type Pose: Pose;
    /// `"vgt"` or `"rps"`.
    const KIND: &'static str;

    /// Retracted and extended length of each actuator, metres.
    fn stroke_ends_m(&self) -> [[f64; 2]; 3];

    /// Actuator lengths of a discrete state `0..8`.
    fn state_lengths_m(&self, state: u8) -> [f64; 3] {
        let ends = self.stroke_ends_m();
        let bits = super::code::actuator_bits(state);
        [0, 1, 2].map(|i| ends[i][usize::from(bits[i])])
    }

    /// Frame of the module top in the module base frame at any actuator lengths.
    fn top_from_base(&self, lengths_m: [f64; 3]) -> Result<Self::Pose, KinematicsError>;

    /// The body at given lengths, in the module base frame.
    fn body(&self, lengths_m: [f64; 3]) -> Result<Body, KinematicsError>;
}
