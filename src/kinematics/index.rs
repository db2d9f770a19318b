//! Nearest frames under the spec's metric: a k-d tree over an embedding of frames whose
//! Euclidean distance never exceeds the frame distance `|p1 - p2| + w angle(R1^T R2)`,
//! so a feature-space search gives candidates and a lower bound, and re-ranking them by
//! the true metric is exact (see [`FrameIndex::nearest_exact`]).
//!
//! Embeddings: planar frames as `(x, y, w cos theta, w sin theta)` (the chord
//! `2 |sin(dtheta / 2)|` is at most `|dtheta|`); spatial frames as `(p, 2 w q)` with both
//! signs of the unit quaternion `q` stored (the chord of the nearer sign is
//! `2 sin(theta / 4)`, so `2 |dq| <= theta`). The true distance is at most 2.3 (planar)
//! and 1.6 (spatial) times the feature distance, so few candidates need re-ranking.

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry2, Isometry3};

use super::pose::Pose;

/// A frame kind's feature embedding and the k-d tree over it.
pub trait Embedding: Sized {
    /// The tree over feature points; each point's item is its frame's index.
    type Tree: Send + Sync;
    /// The tree over `frames` embedded with rotation weight `w` (m/rad).
    fn build_tree(frames: &[Self], w: f64) -> Self::Tree;
    /// The feature point whose neighbours are searched (planar points use 4 entries).
    fn query_point(&self, w: f64) -> [f64; 7];
    /// A good, not always nearest, entry for `q` (one leaf of the tree).
    fn approx(tree: &Self::Tree, q: &[f64; 7]) -> usize;
    /// The `n` entries nearest to `q` in feature space with their feature distances,
    /// nearest first, appended to `out`.
    fn nearest_n(tree: &Self::Tree, q: &[f64; 7], n: usize, out: &mut Vec<(usize, f64)>);
}

fn planar_features(f: &Isometry2<f64>, w: f64) -> [f64; 4] {
    let a = f.rotation.angle();
    [f.translation.x, f.translation.y, w * a.cos(), w * a.sin()]
}

fn spatial_features(f: &Isometry3<f64>, w: f64, sign: f64) -> [f64; 7] {
    let (t, q) = (f.translation.vector, f.rotation.quaternion());
    let s = 2.0 * w * sign;
    [t.x, t.y, t.z, s * q.w, s * q.i, s * q.j, s * q.k]
}

fn head4(q: &[f64; 7]) -> [f64; 4] {
    [q[0], q[1], q[2], q[3]]
}

fn nz(n: usize) -> NonZero<usize> {
    NonZero::new(n.max(1)).unwrap_or(NonZero::<usize>::MIN)
}

impl Embedding for Isometry2<f64> {
    type Tree = ImmutableKdTree<f64, 4>;

    fn build_tree(frames: &[Self], w: f64) -> Self::Tree {
        let points: Vec<[f64; 4]> = frames.iter().map(|f| planar_features(f, w)).collect();
        ImmutableKdTree::new_from_slice(&points).unwrap_or_default()
    }

    fn query_point(&self, w: f64) -> [f64; 7] {
        let f = planar_features(self, w);
        [f[0], f[1], f[2], f[3], 0.0, 0.0, 0.0]
    }

    fn approx(tree: &Self::Tree, q: &[f64; 7]) -> usize {
        let q = head4(q);
        tree.query(&q)
            .nearest_one::<SquaredEuclidean<f64>>()
            .approx()
            .execute()
            .item as usize
    }

    fn nearest_n(tree: &Self::Tree, q: &[f64; 7], n: usize, out: &mut Vec<(usize, f64)>) {
        let q = head4(q);
        let found = tree
            .query(&q)
            .nearest_n::<SquaredEuclidean<f64>>(nz(n))
            .execute();
        out.extend(found.iter().map(|r| (r.item as usize, r.distance.sqrt())));
    }
}

impl Embedding for Isometry3<f64> {
    type Tree = ImmutableKdTree<f64, 7>;

    fn build_tree(frames: &[Self], w: f64) -> Self::Tree {
        // Both signs of each quaternion: entry i is stored as points 2i and 2i + 1.
        let points: Vec<[f64; 7]> = frames
            .iter()
            .flat_map(|f| [spatial_features(f, w, 1.0), spatial_features(f, w, -1.0)])
            .collect();
        ImmutableKdTree::new_from_slice(&points).unwrap_or_default()
    }

    fn query_point(&self, w: f64) -> [f64; 7] {
        spatial_features(self, w, 1.0)
    }

    fn approx(tree: &Self::Tree, q: &[f64; 7]) -> usize {
        tree.query(q)
            .nearest_one::<SquaredEuclidean<f64>>()
            .approx()
            .execute()
            .item as usize
            / 2
    }

    fn nearest_n(tree: &Self::Tree, q: &[f64; 7], n: usize, out: &mut Vec<(usize, f64)>) {
        let found = tree
            .query(q)
            .nearest_n::<SquaredEuclidean<f64>>(nz(n))
            .execute();
        out.extend(
            found
                .iter()
                .map(|r| (r.item as usize / 2, r.distance.sqrt())),
        );
    }
}

/// Frames and the k-d tree over their embedding.
pub struct FrameIndex<P: Pose> {
    pub frames: Vec<P>,
    /// Rotation weight of the metric the index answers for, m/rad.
    pub w_rot_m_per_rad: f64,
    tree: P::Tree,
}

impl<P: Pose> std::fmt::Debug for FrameIndex<P> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "FrameIndex({} frames, w_rot {})",
            self.frames.len(),
            self.w_rot_m_per_rad
        )
    }
}

/// An entry and its true distance to the query frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nearest {
    pub index: usize,
    pub distance: f64,
}

impl<P: Pose> FrameIndex<P> {
    pub fn new(frames: Vec<P>, w_rot_m_per_rad: f64) -> Self {
        let tree = P::build_tree(&frames, w_rot_m_per_rad);
        Self {
            frames,
            w_rot_m_per_rad,
            tree,
        }
    }

    fn true_distance(&self, target: &P, index: usize) -> Nearest {
        Nearest {
            index,
            distance: self.frames[index].distance(target, self.w_rot_m_per_rad),
        }
    }

    /// A close entry, cheaply: one leaf of the tree, scored by the true metric.
    pub fn nearest_approx(&self, target: &P) -> Option<Nearest> {
        if self.frames.is_empty() {
            return None;
        }
        let q = target.query_point(self.w_rot_m_per_rad);
        Some(self.true_distance(target, P::approx(&self.tree, &q)))
    }

    /// The entry nearest to `target` under the true metric (see [`Self::nearest_within`]).
    pub fn nearest_exact(&self, target: &P) -> Option<Nearest> {
        self.nearest_within(target, 0.0, usize::MAX)
    }

    /// An entry at most `slack` farther from `target` than the nearest one under the true
    /// metric. The feature distance is a lower bound of the true one, so once the `n`
    /// feature neighbours reach farther in feature space than the best true distance
    /// among them less `slack`, no other entry can be closer by more than `slack`;
    /// until then `n` grows fourfold, up to `max_candidates` (beyond which the best
    /// found is returned without the guarantee).
    pub fn nearest_within(&self, target: &P, slack: f64, max_candidates: usize) -> Option<Nearest> {
        let q = target.query_point(self.w_rot_m_per_rad);
        let mut n = 8;
        let mut found = Vec::with_capacity(n);
        loop {
            found.clear();
            P::nearest_n(&self.tree, &q, n, &mut found);
            let best = found
                .iter()
                .map(|&(index, _)| self.true_distance(target, index))
                .min_by(|a, b| {
                    a.distance
                        .total_cmp(&b.distance)
                        .then(a.index.cmp(&b.index))
                })?;
            let reach = found.last().map_or(0.0, |f| f.1);
            if found.len() < n
                || reach >= best.distance - slack
                || n >= self.frames.len() * 2
                || n >= max_candidates
            {
                return Some(best);
            }
            n *= 4;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn brute<P: Pose>(frames: &[P], q: &P, w: f64) -> f64 {
        frames
            .iter()
            .map(|f| f.distance(q, w))
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn the_exact_search_is_the_brute_force_minimum() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let w = 0.05;
        let spatial = |rng: &mut ChaCha8Rng| {
            let axis = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            Isometry3::from_parts(
                Translation3::new(
                    rng.random_range(-0.3..0.3),
                    rng.random_range(-0.3..0.3),
                    rng.random_range(0.0..0.4),
                ),
                UnitQuaternion::from_scaled_axis(axis.normalize() * rng.random_range(0.0..3.1)),
            )
        };
        let frames: Vec<Isometry3<f64>> = (0..5000).map(|_| spatial(&mut rng)).collect();
        let index = FrameIndex::new(frames.clone(), w);
        for _ in 0..200 {
            let q = spatial(&mut rng);
            let got = index.nearest_exact(&q).unwrap();
            assert_eq!(got.distance, brute(&frames, &q, w));
            let rough = index.nearest_approx(&q).unwrap();
            assert!(rough.distance >= got.distance);
        }
        let planar = |rng: &mut ChaCha8Rng| {
            Isometry2::new(
                nalgebra::Vector2::new(rng.random_range(-0.5..0.5), rng.random_range(0.0..0.5)),
                rng.random_range(-3.1..3.1),
            )
        };
        let frames: Vec<Isometry2<f64>> = (0..5000).map(|_| planar(&mut rng)).collect();
        let index = FrameIndex::new(frames.clone(), w);
        for _ in 0..200 {
            let q = planar(&mut rng);
            assert_eq!(
                index.nearest_exact(&q).unwrap().distance,
                brute(&frames, &q, w)
            );
        }
    }
}
