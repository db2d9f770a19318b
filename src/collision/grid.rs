//! The gridded case space of the paper (section 3.3; spec "Case space and grid"): a
//! square (2D) or cube (3D) of side 2 L_max centred at the base, n cells per axis, and
//! bitset cell sets for the obstacle and swept matrices. Planar arms use the (x, z)
//! axes of the 3D embedding.

use nalgebra::Vector3;

/// Why a grid could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    #[error("grid cells per axis must be at least 1, found {0}")]
    ZeroCells(usize),
    #[error(
        "grid cells per axis must be at most {max} in {dim}D (the obstacle tables grow with cells^{dim}), found {found}"
    )]
    TooManyCells {
        dim: usize,
        max: usize,
        found: usize,
    },
    #[error("case-space half side must be positive and finite, found {0} m")]
    BadHalfSide(f64),
}

/// Most cells per axis: 1024 in 2D (a 4 MB obstacle table), 256 in 3D (68 MB; 1024 would
/// need 4.3 GB).
pub fn max_cells_per_axis(dim: usize) -> usize {
    if dim == 3 { 256 } else { 1024 }
}

/// The default cells per axis for an arm of `modules` modules: the paper's 4 per module,
/// capped at what the machine can hold ([`max_cells_per_axis`]; a 3D arm above 64
/// modules gets 256).
pub fn default_cells_per_axis(dim: usize, modules: usize) -> usize {
    (4 * modules).clamp(1, max_cells_per_axis(dim))
}

/// Geometry of the gridded case space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// 2 (planar arm, axes x and z) or 3.
    pub dim: usize,
    /// Cells per axis (default: 4 x modules).
    pub cells_per_axis: usize,
    /// L_max: the case space is `[-L_max, L_max]` per axis.
    pub half_side_m: f64,
    /// Cell side `h = 2 L_max / n`.
    pub cell_m: f64,
}

impl Grid {
    /// The case space of `chain` (side 2 L_max about its base) in `cells` per axis
    /// (default: [`default_cells_per_axis`]).
    pub fn for_chain<M: crate::kinematics::Module>(
        chain: &crate::kinematics::Chain<M>,
        cells: Option<usize>,
    ) -> Result<Self, GridError> {
        use crate::kinematics::Pose as _;
        let dim = M::Pose::DIM;
        let n = cells.unwrap_or(default_cells_per_axis(dim, chain.module_count()));
        Self::new(dim, n, chain.length_max_m)
    }

    pub fn new(dim: usize, cells_per_axis: usize, half_side_m: f64) -> Result<Self, GridError> {
        if cells_per_axis == 0 {
            return Err(GridError::ZeroCells(cells_per_axis));
        }
        let max = max_cells_per_axis(dim);
        if cells_per_axis > max {
            return Err(GridError::TooManyCells {
                dim,
                max,
                found: cells_per_axis,
            });
        }
        if !(half_side_m.is_finite() && half_side_m > 0.0) {
            return Err(GridError::BadHalfSide(half_side_m));
        }
        Ok(Self {
            dim,
            cells_per_axis,
            half_side_m,
            cell_m: 2.0 * half_side_m / cells_per_axis as f64,
        })
    }

    pub fn cell_count(&self) -> usize {
        self.cells_per_axis.pow(self.dim as u32)
    }

    /// Grid coordinates `[x, (y,) z]` of a 3D-embedded point.
    #[inline]
    pub fn axes(&self, p: &Vector3<f64>) -> [f64; 3] {
        if self.dim == 2 {
            [p.x, p.z, 0.0]
        } else {
            [p.x, p.y, p.z]
        }
    }

    /// Lower corner of cell index `i` along any axis.
    #[inline]
    pub fn cell_lo_m(&self, i: usize) -> f64 {
        -self.half_side_m + i as f64 * self.cell_m
    }

    /// Cell index range `[lo, hi]` (inclusive) of the cells touching `[a, b]`,
    /// clipped to the grid; `None` when the interval misses the case space.
    #[inline]
    pub fn cell_range(&self, a: f64, b: f64) -> Option<(usize, usize)> {
        let n = self.cells_per_axis;
        let lo = (a + self.half_side_m) / self.cell_m;
        let hi = (b + self.half_side_m) / self.cell_m;
        // floor(hi) < 0 <=> hi < 0 and floor(lo) >= n <=> lo >= n; NaN fails both. On the
        // clipped values truncation is floor (no libm call in the collision hot path).
        if !(hi >= 0.0 && lo < n as f64) {
            return None;
        }
        let lo = if lo > 0.0 { lo as usize } else { 0 };
        let hi = if hi < n as f64 { hi as usize } else { n - 1 };
        Some((lo, hi))
    }

    #[inline]
    pub fn index(&self, ijk: [usize; 3]) -> usize {
        let n = self.cells_per_axis;
        if self.dim == 2 {
            ijk[0] + n * ijk[1]
        } else {
            ijk[0] + n * (ijk[1] + n * ijk[2])
        }
    }

    /// Cell indices `[i, j, (k)]` of a linear index.
    pub fn unindex(&self, index: usize) -> [usize; 3] {
        let n = self.cells_per_axis;
        if self.dim == 2 {
            [index % n, index / n, 0]
        } else {
            [index % n, (index / n) % n, index / (n * n)]
        }
    }

    /// Centre of a cell in the 3D embedding (y = 0 for planar grids).
    pub fn cell_centre_m(&self, index: usize) -> Vector3<f64> {
        let [i, j, k] = self.unindex(index);
        let c = |i: usize| self.cell_lo_m(i) + 0.5 * self.cell_m;
        if self.dim == 2 {
            Vector3::new(c(i), 0.0, c(j))
        } else {
            Vector3::new(c(i), c(j), c(k))
        }
    }

    pub fn empty_set(&self) -> CellSet {
        CellSet::new(self.cell_count())
    }

    /// Inclusive cell ranges per axis touched by a square of half side `r` swept along
    /// `a -> b` (grid coordinates); `None` when it misses the case space.
    #[inline]
    pub fn sweep_range(&self, a: [f64; 3], b: [f64; 3], r: f64) -> Option<[(usize, usize); 3]> {
        let mut range = [(0usize, 0usize); 3];
        for ax in 0..self.dim {
            range[ax] = self.cell_range(a[ax].min(b[ax]) - r, a[ax].max(b[ax]) + r)?;
        }
        Some(range)
    }
}

/// Summed-area (summed-volume) table of a cell set: the number of set cells in any
/// axis-aligned block in O(1), so a sweep far from every obstacle costs a few lookups.
#[derive(Debug, Clone)]
pub struct CellCounts {
    dim: usize,
    side: usize,
    sums: Vec<u32>,
}

impl CellCounts {
    /// Set cells in the whole grid.
    pub fn total(&self) -> u32 {
        self.sums.last().copied().unwrap_or(0)
    }

    pub fn new(grid: &Grid, cells: &CellSet) -> Self {
        let n = grid.cells_per_axis;
        let side = n + 1;
        let dim = grid.dim;
        let len = if dim == 2 {
            side * side
        } else {
            side * side * side
        };
        let mut sums = vec![0u32; len];
        let at = |i: usize, j: usize, k: usize| i + side * (j + side * k);
        let kmax = if dim == 3 { n } else { 1 };
        for k in 0..kmax {
            for j in 0..n {
                for i in 0..n {
                    let v = u32::from(cells.contains(grid.index([i, j, k])));
                    if dim == 2 {
                        sums[at(i + 1, j + 1, 0)] =
                            v + sums[at(i, j + 1, 0)] + sums[at(i + 1, j, 0)] - sums[at(i, j, 0)];
                    } else {
                        let (i1, j1, k1) = (i + 1, j + 1, k + 1);
                        sums[at(i1, j1, k1)] =
                            v + sums[at(i, j1, k1)] + sums[at(i1, j, k1)] + sums[at(i1, j1, k)]
                                - sums[at(i, j, k1)]
                                - sums[at(i, j1, k)]
                                - sums[at(i1, j, k)]
                                + sums[at(i, j, k)];
                    }
                }
            }
        }
        Self { dim, side, sums }
    }

    /// Set cells in the inclusive block `range`.
    #[inline]
    pub fn count(&self, range: &[(usize, usize); 3]) -> u32 {
        let side = self.side;
        let at = |i: usize, j: usize, k: usize| self.sums[i + side * (j + side * k)] as i64;
        let [(i0, i1), (j0, j1), (k0, k1)] = *range;
        let (i1, j1) = (i1 + 1, j1 + 1);
        let total = if self.dim == 2 {
            at(i1, j1, 0) - at(i0, j1, 0) - at(i1, j0, 0) + at(i0, j0, 0)
        } else {
            let k1 = k1 + 1;
            at(i1, j1, k1) - at(i0, j1, k1) - at(i1, j0, k1) - at(i1, j1, k0)
                + at(i0, j0, k1)
                + at(i0, j1, k0)
                + at(i1, j0, k0)
                - at(i0, j0, k0)
        };
        total as u32
    }
}

/// A set of grid cells as a bitset (80^3 = 512 000 cells are 8 000 words).
#[derive(Clone, PartialEq, Eq)]
pub struct CellSet {
    words: Vec<u64>,
    len: usize,
}

impl std::fmt::Debug for CellSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "CellSet({} of {} cells)", self.count(), self.len)
    }
}

impl CellSet {
    pub fn new(len: usize) -> Self {
        Self {
            words: vec![0; len.div_ceil(64)],
            len,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.words.iter().all(|w| *w == 0)
    }

    #[inline]
    pub fn contains(&self, i: usize) -> bool {
        self.words[i >> 6] & (1 << (i & 63)) != 0
    }

    #[inline]
    pub fn insert(&mut self, i: usize) {
        self.words[i >> 6] |= 1 << (i & 63);
    }

    pub fn clear(&mut self) {
        self.words.iter_mut().for_each(|w| *w = 0);
    }

    pub fn count(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    pub fn union_with(&mut self, other: &CellSet) {
        self.words
            .iter_mut()
            .zip(&other.words)
            .for_each(|(a, b)| *a |= b);
    }

    pub fn intersect_with(&mut self, other: &CellSet) {
        self.words
            .iter_mut()
            .zip(&other.words)
            .for_each(|(a, b)| *a &= b);
    }

    pub fn intersects(&self, other: &CellSet) -> bool {
        self.words.iter().zip(&other.words).any(|(a, b)| a & b != 0)
    }

    pub fn is_subset_of(&self, other: &CellSet) -> bool {
        self.words
            .iter()
            .zip(&other.words)
            .all(|(a, b)| a & !b == 0)
    }

    pub fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        self.words.iter().enumerate().flat_map(|(wi, &w)| {
            let mut bits = w;
            std::iter::from_fn(move || {
                if bits == 0 {
                    return None;
                }
                let b = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                Some(wi * 64 + b)
            })
        })
    }
}

/// Does the segment `a -> b` (grid coordinates) meet the box `[lo, hi]`? Slab test,
/// closed intervals: touching counts.
#[inline]
pub fn segment_meets_box(a: [f64; 3], b: [f64; 3], lo: [f64; 3], hi: [f64; 3], dim: usize) -> bool {
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for ax in 0..dim {
        let d = b[ax] - a[ax];
        if d.abs() < 1e-300 {
            if a[ax] < lo[ax] || a[ax] > hi[ax] {
                return false;
            }
        } else {
            let inv = 1.0 / d;
            let (mut u0, mut u1) = ((lo[ax] - a[ax]) * inv, (hi[ax] - a[ax]) * inv);
            if u0 > u1 {
                std::mem::swap(&mut u0, &mut u1);
            }
            t0 = t0.max(u0);
            t1 = t1.min(u1);
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// Visit the cells touched by the square/cube of half side `r` swept along `a -> b`
/// (grid coordinates). `visit` returns `true` to stop early; the function returns
/// whether it was stopped. `filter` skips cells before the exact slab test (the
/// collision check passes "is an obstacle cell", so free cells cost one bit test).
#[inline]
pub fn sweep_square_cells(
    grid: &Grid,
    a: [f64; 3],
    b: [f64; 3],
    r: f64,
    filter: impl Fn(usize) -> bool,
    mut visit: impl FnMut(usize) -> bool,
) -> bool {
    let dim = grid.dim;
    let Some(range) = grid.sweep_range(a, b, r) else {
        return false;
    };
    let h = grid.cell_m;
    let (k0, k1) = if dim == 3 { range[2] } else { (0, 0) };
    for k in k0..=k1 {
        for j in range[1].0..=range[1].1 {
            for i in range[0].0..=range[0].1 {
                let idx = grid.index([i, j, k]);
                if !filter(idx) {
                    continue;
                }
                let ijk = [i, j, k];
                let mut lo = [0.0; 3];
                let mut hi = [0.0; 3];
                for ax in 0..dim {
                    lo[ax] = grid.cell_lo_m(ijk[ax]) - r;
                    hi[ax] = lo[ax] + h + 2.0 * r;
                }
                if segment_meets_box(a, b, lo, hi, dim) && visit(idx) {
                    return true;
                }
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_ranges_follow_half_open_convention() {
        let g = Grid::new(2, 80, 1.5).unwrap();
        assert!((g.cell_m - 0.0375).abs() < 1e-15);
        // Cell 40 covers [0, 0.0375).
        assert_eq!(g.cell_range(0.0, 0.01), Some((40, 40)));
        assert_eq!(g.cell_range(-0.01, 0.0375), Some((39, 41)));
        assert_eq!(g.cell_range(-9.0, -2.0), None);
        assert_eq!(g.cell_range(1.4, 9.0), Some((77, 79)));
        assert!(Grid::new(3, 0, 1.5).is_err());
    }

    #[test]
    fn cell_counts_match_brute_force() {
        for dim in [2, 3] {
            let g = Grid::new(dim, 9, 1.0).unwrap();
            let mut cells = g.empty_set();
            for i in (0..g.cell_count()).step_by(7) {
                cells.insert(i);
            }
            let counts = CellCounts::new(&g, &cells);
            let kmax = if dim == 3 { 9 } else { 1 };
            for range in [
                [(0, 8), (0, 8), (0, kmax - 1)],
                [(2, 5), (1, 1), (0, kmax / 2)],
                [(3, 3), (4, 8), (kmax - 1, kmax - 1)],
            ] {
                let mut brute = 0;
                for k in range[2].0..=range[2].1 {
                    for j in range[1].0..=range[1].1 {
                        for i in range[0].0..=range[0].1 {
                            brute += u32::from(cells.contains(g.index([i, j, k])));
                        }
                    }
                }
                assert_eq!(counts.count(&range), brute, "dim {dim} range {range:?}");
            }
        }
    }

    #[test]
    fn bitset_ops() {
        let mut a = CellSet::new(512_000);
        let mut b = CellSet::new(512_000);
        a.insert(3);
        a.insert(511_999);
        b.insert(511_999);
        b.insert(64);
        assert!(a.intersects(&b));
        let mut u = a.clone();
        u.union_with(&b);
        assert_eq!(u.iter().collect::<Vec<_>>(), vec![3, 64, 511_999]);
        a.intersect_with(&b);
        assert_eq!(a.count(), 1);
        assert!(a.is_subset_of(&b));
        a.clear();
        assert!(a.is_empty());
    }

    #[test]
    fn swept_square_marks_touched_cells() {
        let g = Grid::new(2, 10, 1.0).unwrap(); // cells of 0.2 m
        let mut hit = Vec::new();
        // A point square (r = 0.05) at (0.1, 0.1) sweeping to (0.5, 0.1): cells x 5..7, z 5.
        sweep_square_cells(
            &g,
            [0.1, 0.1, 0.0],
            [0.5, 0.1, 0.0],
            0.05,
            |_| true,
            |i| {
                hit.push(g.unindex(i));
                false
            },
        );
        assert_eq!(hit, vec![[5, 5, 0], [6, 5, 0], [7, 5, 0]]);
        // A diagonal sweep marks the cells its band crosses, not the bounding box:
        // (0.02, 0.02) -> (0.38, 0.18) with r = 0.01 stays below z = 0.19.
        let mut diag = Vec::new();
        sweep_square_cells(
            &g,
            [0.02, 0.02, 0.0],
            [0.38, 0.18, 0.0],
            0.01,
            |_| true,
            |i| {
                diag.push(g.unindex(i));
                false
            },
        );
        assert_eq!(diag, vec![[5, 5, 0], [6, 5, 0]]);
        let mut steep = Vec::new();
        // (0.02, 0.02) -> (0.38, 0.38): the band at the corner (0.2, 0.2) touches all four.
        sweep_square_cells(
            &g,
            [0.02, 0.02, 0.0],
            [0.38, 0.30, 0.0],
            0.001,
            |_| true,
            |i| {
                steep.push(g.unindex(i));
                false
            },
        );
        // Line z = 0.02 + (x - 0.02) * 0.777..: at x = 0.2, z = 0.16 (< 0.2), so it enters
        // cell [6, 5] before [6, 6] and never touches [5, 6].
        assert_eq!(steep, vec![[5, 5, 0], [6, 5, 0], [6, 6, 0]]);
    }
}
