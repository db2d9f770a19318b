//! Frames and their metric (spec "Frames, distance, interpolation" and "Embedding the
//! plane in space"). Planar arms chain `Isometry2`, spatial arms `Isometry3`; both meet
//! the rest of the system through the 3D embedding planar (x, y) -> spatial (x, 0, y).

use nalgebra::{
    Isometry2, Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitComplex,
    UnitQuaternion, Vector2, Vector3,
};

/// Default weight of the angle part of the frame distance: one nominal module length
/// (1/20 m) per radian.
pub const DEFAULT_W_ROT_M_PER_RAD: f64 = 1.0 / 20.0;

/// A rigid frame of a planar or spatial arm.
pub trait Pose:
    Copy + std::fmt::Debug + PartialEq + Send + Sync + 'static + super::index::Embedding
{
    /// 2 for planar arms, 3 for spatial ones.
    const DIM: usize;
    fn identity() -> Self;
    /// `self * rhs`: `a_from_c = a_from_b.compose(&b_from_c)`.
    fn compose(&self, rhs: &Self) -> Self;
    fn inverse(&self) -> Self;
    /// Origin in the 3D embedding.
    fn origin_m(&self) -> Vector3<f64>;
    /// The 3D embedding of this frame.
    fn to_iso3(&self) -> Isometry3<f64>;
    /// Maps a point given in the 3D embedding (y ignored for planar frames).
    fn transform_point3(&self, p: &Vector3<f64>) -> Vector3<f64>;
    /// Rotation angle between the two orientations, in `[0, pi]`.
    fn angle_to_rad(&self, other: &Self) -> f64;
    /// Position linearly, orientation by slerp (planar: theta linearly).
    fn interpolate(&self, other: &Self, t: f64) -> Self;

    fn position_distance_m(&self, other: &Self) -> f64 {
        (self.origin_m() - other.origin_m()).norm()
    }

    /// `d(F1, F2) = |p1 - p2| + w_rot * angle(R1^T R2)`.
    fn distance(&self, other: &Self, w_rot_m_per_rad: f64) -> f64 {
        self.position_distance_m(other) + w_rot_m_per_rad * self.angle_to_rad(other)
    }

    /// The pair `(a, b)` minimising `distance(xs[a] * ys[b], target)` if it is below
    /// `incumbent`, with that distance: the inner loop of the two-by-two search. The
    /// kinds override it with kernels that skip the angle when the position part alone
    /// already loses.
    fn best_pair(
        xs: &[Self],
        ys: &[Self],
        target: &Self,
        w_rot_m_per_rad: f64,
        incumbent: f64,
    ) -> Option<(f64, usize, usize)> {
        let mut best = None;
        let mut bound = incumbent;
        for (a, x) in xs.iter().enumerate() {
            for (b, y) in ys.iter().enumerate() {
                let d = x.compose(y).distance(target, w_rot_m_per_rad);
                if d < bound {
                    bound = d;
                    best = Some((d, a, b));
                }
            }
        }
        best
    }
}

impl Pose for Isometry2<f64> {
    const DIM: usize = 2;

    fn identity() -> Self {
        Isometry2::identity()
    }

    #[inline]
    fn compose(&self, rhs: &Self) -> Self {
        self * rhs
    }

    fn inverse(&self) -> Self {
        Isometry2::inverse(self)
    }

    fn origin_m(&self) -> Vector3<f64> {
        let t = self.translation.vector;
        Vector3::new(t.x, 0.0, t.y)
    }

    fn to_iso3(&self) -> Isometry3<f64> {
        let (s, c) = self.rotation.angle().sin_cos();
        // Columns x = (cos, 0, sin), y = (0, 1, 0), z = (-sin, 0, cos).
        let m = Matrix3::new(c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c);
        Isometry3::from_parts(
            Translation3::from(self.origin_m()),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
        )
    }

    fn transform_point3(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let q = self.transform_point(&Point2::new(p.x, p.z));
        Vector3::new(q.x, 0.0, q.y)
    }

    #[inline]
    fn angle_to_rad(&self, other: &Self) -> f64 {
        self.rotation.angle_to(&other.rotation).abs()
    }

    fn best_pair(
        xs: &[Self],
        ys: &[Self],
        target: &Self,
        w: f64,
        incumbent: f64,
    ) -> Option<(f64, usize, usize)> {
        let t = target.translation.vector;
        let t_conj = target.rotation.conjugate();
        let mut best = None;
        let mut bound = incumbent;
        for (a, x) in xs.iter().enumerate() {
            let (c, s) = (x.rotation.re, x.rotation.im);
            let (px, py) = (x.translation.vector.x - t.x, x.translation.vector.y - t.y);
            // Relative rotation target^-1 * x as a complex number; the angle needs one
            // atan2 only for candidates whose position and |sin| bound do not already lose.
            let rel = (t_conj * x.rotation).into_inner();
            for (b, y) in ys.iter().enumerate() {
                let (qx, qy) = (y.translation.vector.x, y.translation.vector.y);
                let dx = px + c * qx - s * qy;
                let dy = py + s * qx + c * qy;
                let pos = (dx * dx + dy * dy).sqrt();
                if pos >= bound {
                    continue;
                }
                let z = rel * y.rotation.into_inner();
                // |angle| >= |sin angle|: most losers need no atan2.
                if pos + w * z.im.abs() >= bound {
                    continue;
                }
                let d = pos + w * z.im.atan2(z.re).abs();
                if d < bound {
                    bound = d;
                    best = Some((d, a, b));
                }
            }
        }
        best
    }

    fn interpolate(&self, other: &Self, t: f64) -> Self {
        let p = self.translation.vector.lerp(&other.translation.vector, t);
        let theta = self.rotation.angle() + t * self.rotation.angle_to(&other.rotation);
        Isometry2::new(Vector2::new(p.x, p.y), theta)
    }
}

impl Pose for Isometry3<f64> {
    const DIM: usize = 3;

    fn identity() -> Self {
        Isometry3::identity()
    }

    #[inline]
    fn compose(&self, rhs: &Self) -> Self {
        self * rhs
    }

    fn inverse(&self) -> Self {
        Isometry3::inverse(self)
    }

    fn origin_m(&self) -> Vector3<f64> {
        self.translation.vector
    }

    fn to_iso3(&self) -> Isometry3<f64> {
        *self
    }

    fn transform_point3(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.transform_point(&Point3::from(*p)).coords
    }

    #[inline]
    fn angle_to_rad(&self, other: &Self) -> f64 {
        self.rotation.angle_to(&other.rotation)
    }

    fn interpolate(&self, other: &Self, t: f64) -> Self {
        self.lerp_slerp(other, t)
    }

    fn best_pair(
        xs: &[Self],
        ys: &[Self],
        target: &Self,
        w: f64,
        incumbent: f64,
    ) -> Option<(f64, usize, usize)> {
        let t = target.translation.vector;
        let qt_inv = target.rotation.inverse();
        let mut best = None;
        let mut bound = incumbent;
        for (a, x) in xs.iter().enumerate() {
            let r = x.rotation.to_rotation_matrix();
            let r = r.matrix();
            let p = x.translation.vector - t;
            // Relative rotation target^-1 * x, composed with y below.
            let rel = (qt_inv * x.rotation).into_inner();
            for (b, y) in ys.iter().enumerate() {
                let dp = p + r * y.translation.vector;
                let pos = dp.norm();
                if pos >= bound {
                    continue;
                }
                let q = rel * y.rotation.into_inner();
                let angle = 2.0 * q.imag().norm().atan2(q.w.abs());
                let d = pos + w * angle;
                if d < bound {
                    bound = d;
                    best = Some((d, a, b));
                }
            }
        }
        best
    }
}

/// The 3x3 rotation matrix of a frame's 3D embedding, row-major as printed by the CLI.
pub fn rotation_rows(iso: &Isometry3<f64>) -> [[f64; 3]; 3] {
    let m = iso.rotation.to_rotation_matrix();
    let m = m.matrix();
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

/// A planar frame from spec numbers `(x, y, theta)`.
pub fn planar(x_m: f64, y_m: f64, theta_rad: f64) -> Isometry2<f64> {
    Isometry2::new(Vector2::new(x_m, y_m), theta_rad)
}

/// Signed planar angle of a planar frame.
pub fn planar_theta_rad(frame: &Isometry2<f64>) -> f64 {
    frame.rotation.angle()
}

/// Unit complex helper used by the VGT solver.
pub(crate) fn unit_complex_from_dir(dir: Vector2<f64>) -> UnitComplex<f64> {
    UnitComplex::new(dir.y.atan2(dir.x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planar_embedding_matches_spec_columns() {
        let theta: f64 = 0.3;
        let iso = planar(0.1, 0.2, theta).to_iso3();
        let r = rotation_rows(&iso);
        // Column x = (cos, 0, sin), column z = (-sin, 0, cos).
        assert!((r[0][0] - theta.cos()).abs() < 1e-15);
        assert!((r[2][0] - theta.sin()).abs() < 1e-15);
        assert!((r[0][2] + theta.sin()).abs() < 1e-15);
        assert!((iso.translation.vector - Vector3::new(0.1, 0.0, 0.2)).norm() < 1e-15);
        // Composition commutes with the embedding.
        let a = planar(0.1, -0.3, 0.7);
        let b = planar(-0.2, 0.05, -1.1);
        let lhs = a.compose(&b).to_iso3();
        let rhs = a.to_iso3() * b.to_iso3();
        assert!((lhs.translation.vector - rhs.translation.vector).norm() < 1e-14);
        assert!(lhs.rotation.angle_to(&rhs.rotation) < 1e-7);
    }

    #[test]
    fn distance_adds_weighted_angle() {
        let a = planar(0.0, 0.0, 0.0);
        let b = planar(0.3, 0.4, -0.5);
        assert!((a.distance(&b, 0.05) - (0.5 + 0.05 * 0.5)).abs() < 1e-15);
        let c = a.interpolate(&b, 0.5);
        assert!((c.translation.vector - Vector2::new(0.15, 0.2)).norm() < 1e-15);
        assert!((planar_theta_rad(&c) + 0.25).abs() < 1e-15);
    }
}
