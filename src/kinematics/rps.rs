//! The spatial 3-RPS module (spec "Spatial 3-RPS module"): revolute joints A_i on the
//! base triangle (axes tangent to its circle), prismatic legs, spherical joints B_i on a
//! moving triangle of circumradius b. The closure is solved by Newton on the three leg
//! angles to a distance residual below 1e-13 m (or 1e-14 of the triangle's side on a
//! large arm), and accepted below 1e-12 m (or 1e-11 of the side).

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::module::{Body, Capsule, KinematicsError, Module, Plate};

/// Closure tolerance on `| |B_i - B_j| - sqrt(3) b |`, metres.
pub const CLOSURE_TOLERANCE_M: f64 = 1e-13;

/// Dimensions of one 3-RPS module; all lengths in metres.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RpsModule {
    /// Circumradius of the base joint triangle A_1 A_2 A_3.
    pub base_radius_a_m: f64,
    /// Circumradius of the moving joint triangle B_1 B_2 B_3.
    pub top_radius_b_m: f64,
    /// `[retracted, extended]` joint-to-joint length of legs 1, 2, 3.
    pub leg_ends_m: [[f64; 2]; 3],
    /// Radius of the leg capsules.
    pub leg_radius_m: f64,
    /// Thickness of the moving plate.
    pub plate_thickness_m: f64,
}

/// Unit radial directions of the three legs, `alpha_i = 0, 2pi/3, 4pi/3` (computed once:
/// the closure solve calls this every Newton iteration, the twin's reduced engine every
/// step).
fn radial(i: usize) -> Vector3<f64> {
    static RADIAL: std::sync::LazyLock<[Vector3<f64>; 3]> = std::sync::LazyLock::new(|| {
        [0, 1, 2].map(|i| {
            let alpha = 2.0 * PI * i as f64 / 3.0;
            Vector3::new(alpha.cos(), alpha.sin(), 0.0)
        })
    });
    RADIAL[i]
}

/// The top frame of the moving triangle `B_1 B_2 B_3`: origin at its centroid, x towards
/// `B_1`, z its normal.
pub fn top_from_joints([b1, b2, b3]: [Vector3<f64>; 3]) -> Isometry3<f64> {
    let centroid = (b1 + b2 + b3) / 3.0;
    let z = (b2 - b1).cross(&(b3 - b1)).normalize();
    let x = (b1 - centroid).normalize();
    let y = z.cross(&x);
    let rot = Rotation3::from_basis_unchecked(&[x, y, z]);
    Isometry3::from_parts(
        Translation3::from(centroid),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

impl RpsModule {
    /// The paper's 3D case study module: a = b = 1/20, legs 1/20 and 1.5/20.
    pub fn case_study() -> Self {
        let l = 1.0 / 20.0;
        Self {
            base_radius_a_m: l,
            top_radius_b_m: l,
            leg_ends_m: [[l, 1.5 * l]; 3],
            leg_radius_m: l / 20.0,
            plate_thickness_m: l / 10.0,
        }
    }

    /// Base joints `A_i` in the module base frame.
    pub fn base_joints(&self) -> [Vector3<f64>; 3] {
        [0, 1, 2].map(|i| radial(i) * self.base_radius_a_m)
    }

    /// Moving joints `B_i` in the module base frame, from the closed-loop solution.
    pub fn top_joints(&self, lengths_m: [f64; 3]) -> Result<[Vector3<f64>; 3], KinematicsError> {
        let phi = self.solve_leg_angles(lengths_m)?;
        Ok(self.joints_at(lengths_m, phi))
    }

    /// Moving joints `B_i` in the module base frame at given leg angles.
    pub fn joints_at(&self, lengths_m: [f64; 3], phi: [f64; 3]) -> [Vector3<f64>; 3] {
        let a = self.base_joints();
        let z = Vector3::z();
        [0, 1, 2].map(|i| a[i] + lengths_m[i] * (phi[i].cos() * radial(i) + phi[i].sin() * z))
    }

    /// Newton on the leg angles `phi_i` from the vertical legs (`pi/2`), the branch with
    /// the platform above the base.
    pub fn solve_leg_angles(&self, lengths_m: [f64; 3]) -> Result<[f64; 3], KinematicsError> {
        self.solve_leg_angles_from(lengths_m, [FRAC_PI_2; 3])
    }

    /// Newton on the leg angles from `start` (a nearby solution converges in two or
    /// three iterations: the reduced-coordinate twin solves every step from the last).
    pub fn solve_leg_angles_from(
        &self,
        lengths_m: [f64; 3],
        start: [f64; 3],
    ) -> Result<[f64; 3], KinematicsError> {
        let side_sq = 3.0 * self.top_radius_b_m * self.top_radius_b_m;
        let side = side_sq.sqrt();
        let pairs = [(0usize, 1usize), (1, 2), (2, 0)];
        let z = Vector3::z();
        let mut phi = start;
        let mut residual_m = f64::INFINITY;
        if lengths_m.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
            return Err(KinematicsError::NoAssembly {
                kind: Self::KIND,
                lengths_m,
                reason: "leg lengths must be finite and positive",
            });
        }
        for _ in 0..60 {
            let b = self.joints_at(lengths_m, phi);
            let db: [Vector3<f64>; 3] =
                [0, 1, 2].map(|i| lengths_m[i] * (-phi[i].sin() * radial(i) + phi[i].cos() * z));
            let mut f = Vector3::zeros();
            let mut jac = Matrix3::zeros();
            residual_m = 0.0;
            for (row, &(i, j)) in pairs.iter().enumerate() {
                let d = b[i] - b[j];
                f[row] = d.norm_squared() - side_sq;
                residual_m = f64::max(residual_m, (d.norm() - side).abs());
                jac[(row, i)] = 2.0 * d.dot(&db[i]);
                jac[(row, j)] = -2.0 * d.dot(&db[j]);
            }
            if residual_m < CLOSURE_TOLERANCE_M.max(1e-14 * side) {
                break;
            }
            let Some(step) = jac.lu().solve(&f) else {
                break;
            };
            for i in 0..3 {
                // Damp large steps so the iterate stays on the upper branch.
                phi[i] -= step[i].clamp(-0.5, 0.5);
            }
        }
        // Accepted at 1e-12 m, or 1e-11 of the triangle's side on an arm of metres
        // (where 1e-12 m is a few last places of the joints' coordinates).
        if residual_m >= (1e-12_f64).max(1e-11 * side) || phi.iter().any(|p| !(*p > 0.0 && *p < PI))
        {
            return Err(KinematicsError::NotConverged {
                kind: Self::KIND,
                residual_m,
            });
        }
        Ok(phi)
    }
}

impl Module for RpsModule {
    type Pose = Isometry3<f64>;
    const KIND: &'static str = "rps";

    fn stroke_ends_m(&self) -> [[f64; 2]; 3] {
        self.leg_ends_m
    }

    fn top_from_base(&self, lengths_m: [f64; 3]) -> Result<Self::Pose, KinematicsError> {
        Ok(top_from_joints(self.top_joints(lengths_m)?))
    }

    fn body(&self, lengths_m: [f64; 3]) -> Result<Body, KinematicsError> {
        let a = self.base_joints();
        let b = self.top_joints(lengths_m)?;
        Ok(Body {
            capsules: (0..3)
                .map(|i| Capsule {
                    a: a[i],
                    b: b[i],
                    radius_m: self.leg_radius_m,
                })
                .collect(),
            plates: vec![Plate {
                vertices: b.to_vec(),
                thickness_m: self.plate_thickness_m,
            }],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Spec test vectors: origin and top z-axis per digit.
    const VECTORS: [([f64; 3], [f64; 3]); 8] = [
        (
            [-0.000000000, 0.000000000, 0.050000000],
            [0.000000000, 0.000000000, 1.000000000],
        ),
        (
            [0.000707815, 0.001225972, 0.058293221],
            [0.165864419, 0.287285601, 0.943374781],
        ),
        (
            [0.000707815, -0.001225972, 0.058293221],
            [0.165864419, -0.287285601, 0.943374781],
        ),
        (
            [-0.001452283, 0.000000000, 0.066603272],
            [0.335869108, -0.000000000, 0.941908670],
        ),
        (
            [-0.001415630, 0.000000000, 0.058293221],
            [-0.331728838, 0.000000000, 0.943374781],
        ),
        (
            [0.000726142, -0.001257714, 0.066603272],
            [-0.167934554, 0.290871180, 0.941908670],
        ),
        (
            [0.000726142, 0.001257714, 0.066603272],
            [-0.167934554, -0.290871180, 0.941908670],
        ),
        (
            [-0.000000000, 0.000000000, 0.075000000],
            [0.000000000, 0.000000000, 1.000000000],
        ),
    ];

    #[test]
    fn reproduces_spec_test_vectors() {
        let m = RpsModule::case_study();
        for (state, (o, zc)) in VECTORS.iter().enumerate() {
            let top = m.top_from_base(m.state_lengths_m(state as u8)).unwrap();
            let t = top.translation.vector;
            let z = top.rotation * Vector3::z();
            for k in 0..3 {
                assert!(
                    (t[k] - o[k]).abs() < 1e-9,
                    "digit {} origin {k}: {}",
                    state + 1,
                    t[k]
                );
                assert!(
                    (z[k] - zc[k]).abs() < 1e-9,
                    "digit {} z {k}: {}",
                    state + 1,
                    z[k]
                );
            }
        }
    }
}
