//! The planar VGT module (spec "Planar VGT module"): base nodes A, B, top nodes C, D,
//! actuators AC (diagonal), AD (left leg), BC (right leg), fixed links AB and CD.

use nalgebra::{Isometry2, Vector2, Vector3};

use super::module::{Body, Capsule, KinematicsError, Module, Plate};
use super::pose::unit_complex_from_dir;

/// Dimensions of one VGT module; all lengths in metres.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct VgtModule {
    /// Length of the fixed links AB and CD.
    pub link_w_m: f64,
    /// `[retracted, extended]` of AC, AD and BC (actuator order of the code digit).
    pub actuator_ends_m: [[f64; 2]; 3],
    /// Radius of the actuator capsules (thickness of the links).
    pub actuator_radius_m: f64,
    /// Thickness of the top link CD (a thin bar in the plane).
    pub link_thickness_m: f64,
}

impl VgtModule {
    /// The paper's 2D case study module: w = 1/20, actuators 1/20 and 1.5/20.
    pub fn case_study() -> Self {
        let l = 1.0 / 20.0;
        Self {
            link_w_m: l,
            actuator_ends_m: [[l, 1.5 * l]; 3],
            actuator_radius_m: l / 20.0,
            link_thickness_m: l / 10.0,
        }
    }

    /// Nodes `[A, B, C, D]` in the module base plane at given lengths `(AC, AD, BC)`.
    pub fn nodes(&self, lengths_m: [f64; 3]) -> Result<[Vector2<f64>; 4], KinematicsError> {
        let [ac, ad, bc] = lengths_m;
        let w = self.link_w_m;
        let a = Vector2::new(-0.5 * w, 0.0);
        let b = Vector2::new(0.5 * w, 0.0);
        let fail = |reason| KinematicsError::NoAssembly {
            kind: Self::KIND,
            lengths_m,
            reason,
        };
        // C: circles (A, AC) and (B, BC), the intersection with larger y.
        let (c1, c2) =
            circle_intersections(a, ac, b, bc).ok_or_else(|| fail("AC, BC, AB do not close"))?;
        let c = if c1.y >= c2.y { c1 } else { c2 };
        // D: circles (A, AD) and (C, w), left of the directed line A->C.
        let (d1, d2) =
            circle_intersections(a, ad, c, w).ok_or_else(|| fail("AD, CD, AC do not close"))?;
        let left = |d: Vector2<f64>| cross(c - a, d - a);
        let d = if left(d1) >= left(d2) { d1 } else { d2 };
        Ok([a, b, c, d])
    }
}

fn cross(u: Vector2<f64>, v: Vector2<f64>) -> f64 {
    u.x * v.y - u.y * v.x
}

/// Both intersections of circles `(p0, r0)` and `(p1, r1)`; `None` when they do not meet.
fn circle_intersections(
    p0: Vector2<f64>,
    r0: f64,
    p1: Vector2<f64>,
    r1: f64,
) -> Option<(Vector2<f64>, Vector2<f64>)> {
    let d_vec = p1 - p0;
    let d = d_vec.norm();
    if d.is_nan() || d <= 0.0 || d > r0 + r1 || d < (r0 - r1).abs() {
        return None;
    }
    let along = (r0 * r0 - r1 * r1 + d * d) / (2.0 * d);
    let h = (r0 * r0 - along * along).max(0.0).sqrt();
    let e = d_vec / d;
    let m = p0 + e * along;
    let n = Vector2::new(-e.y, e.x);
    Some((m + n * h, m - n * h))
}

fn embed(p: Vector2<f64>) -> Vector3<f64> {
    Vector3::new(p.x, 0.0, p.y)
}

impl Module for VgtModule {
    type Pose = Isometry2<f64>;
    const KIND: &'static str = "vgt";

    fn stroke_ends_m(&self) -> [[f64; 2]; 3] {
        self.actuator_ends_m
    }

    fn top_from_base(&self, lengths_m: [f64; 3]) -> Result<Self::Pose, KinematicsError> {
        let [_, _, c, d] = self.nodes(lengths_m)?;
        let origin = 0.5 * (c + d);
        Ok(Isometry2::from_parts(
            origin.into(),
            unit_complex_from_dir(c - d),
        ))
    }

    fn body(&self, lengths_m: [f64; 3]) -> Result<Body, KinematicsError> {
        let [a, b, c, d] = self.nodes(lengths_m)?;
        let r = self.actuator_radius_m;
        let capsule = |p: Vector2<f64>, q: Vector2<f64>| Capsule {
            a: embed(p),
            b: embed(q),
            radius_m: r,
        };
        Ok(Body {
            capsules: vec![capsule(a, c), capsule(a, d), capsule(b, c)],
            plates: vec![Plate {
                vertices: vec![embed(d), embed(c)],
                thickness_m: self.link_thickness_m,
            }],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::pose::planar_theta_rad;

    /// Spec test vectors, one VGT module in its base frame.
    const VECTORS: [(f64, f64, f64); 8] = [
        (-0.025000000, 0.043301270, 0.000000000),
        (-0.051168324, 0.034499548, 0.648926607),
        (-0.019918324, 0.058409559, -0.648926607),
        (-0.056250000, 0.049607837, -0.000000000),
        (0.006250000, 0.049607837, 0.000000000),
        (-0.021840239, 0.058544990, 0.508225170),
        (0.009409761, 0.061773525, -0.508225170),
        (-0.025000000, 0.070710678, 0.000000000),
    ];

    #[test]
    fn reproduces_spec_test_vectors() {
        let m = VgtModule::case_study();
        for (state, (x, y, th)) in VECTORS.iter().enumerate() {
            let top = m.top_from_base(m.state_lengths_m(state as u8)).unwrap();
            let t = top.translation.vector;
            assert!((t.x - x).abs() < 1e-9, "digit {}: x {}", state + 1, t.x);
            assert!((t.y - y).abs() < 1e-9, "digit {}: y {}", state + 1, t.y);
            assert!(
                (planar_theta_rad(&top) - th).abs() < 1e-9,
                "digit {}",
                state + 1
            );
        }
    }

    #[test]
    fn infeasible_lengths_are_an_error() {
        let m = VgtModule::case_study();
        assert!(m.top_from_base([0.2, 0.05, 0.05]).is_err());
    }
}
