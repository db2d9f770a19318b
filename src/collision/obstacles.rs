//! Obstacle fields and their obstacle matrix: the paper's cross field (section 4.1),
//! a list of (possibly rotated) boxes in metres, or none. Every field also gives its
//! exact shapes (cuboids) for the exact checker, so both checkers see one geometry.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use super::grid::{CellSet, Grid};

/// Cells between cross centres along each axis (paper: 17).
pub const CROSS_SPACING_CELLS: usize = 17;
/// Default cross offset `[x, z]` in cells: centre cells sit at `offset + 17 k`. Chosen so
/// that `88...8` is collision-free in both 20-module case studies (tested): a scan of all
/// 17 x 17 offsets finds only x in 9..=11 (the 3D arm stands in cells 38..41) with a few
/// z offsets; [10, 12] keeps the widest column gap around the upright arm.
pub const DEFAULT_CROSS_OFFSET_CELLS: [usize; 2] = [10, 12];

/// An obstacle box: centre, half extents and roll-pitch-yaw, in the base frame (3D).
#[derive(
    Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields)]
pub struct ObstacleBox {
    /// Centre in the base frame, each coordinate within ±1000 m.
    pub centre_m: [f64; 3],
    /// Half extents, each in (0, 1000] m.
    pub half_extents_m: [f64; 3],
    /// Rotation as roll, pitch, yaw, each within ±1000 rad (default: none).
    #[serde(default)]
    pub rpy_rad: [f64; 3],
}

impl ObstacleBox {
    /// Every value within its documented range (centres ±1000 m, half extents in
    /// (0, 1000] m, angles ±1000 rad); a box past them is refused before any geometry
    /// (a 1e19 m half extent made parry's EPA panic).
    pub fn check_ranges(&self, index: usize) -> Result<(), ObstacleError> {
        let fields = [
            (
                "centre_m",
                self.centre_m,
                -MAX_BOX_M..=MAX_BOX_M,
                "within ±1000 m",
            ),
            (
                "half_extents_m",
                self.half_extents_m,
                1e-9..=MAX_BOX_M,
                "in (0, 1000] m",
            ),
            (
                "rpy_rad",
                self.rpy_rad,
                -1e3..=1e3,
                "finite angles within ±1000 rad",
            ),
        ];
        for (field, v, range, expected) in fields {
            if let Some(x) = v.iter().find(|x| !range.contains(*x)) {
                return Err(ObstacleError::Range {
                    index,
                    field,
                    expected,
                    found: *x,
                });
            }
        }
        Ok(())
    }

    pub fn pose(&self) -> Isometry3<f64> {
        let [x, y, z] = self.centre_m;
        let [r, p, yaw] = self.rpy_rad;
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(r, p, yaw),
        )
    }
}

/// The obstacles of a case space (also the `[obstacles]` table of scenario files;
/// default: none).
#[derive(
    Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ObstacleField {
    /// No obstacles.
    #[default]
    None,
    /// 5-cell crosses, centres `spacing_cells` apart from `offset_cells` (x, z); in 3D
    /// extruded along y through the whole cube.
    Crosses {
        /// Cells between cross centres (default: 17).
        #[serde(default = "default_spacing")]
        spacing_cells: usize,
        /// Offset [x, z] of the first centre, cells (default: [10, 12]).
        #[serde(default = "default_offset")]
        offset_cells: [usize; 2],
    },
    /// Boxes in metres.
    Boxes { boxes: Vec<ObstacleBox> },
}

fn default_spacing() -> usize {
    CROSS_SPACING_CELLS
}

fn default_offset() -> [usize; 2] {
    DEFAULT_CROSS_OFFSET_CELLS
}

impl ObstacleField {
    pub fn paper_crosses() -> Self {
        ObstacleField::Crosses {
            spacing_cells: CROSS_SPACING_CELLS,
            offset_cells: DEFAULT_CROSS_OFFSET_CELLS,
        }
    }
}

/// An exact obstacle shape: a cuboid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleShape {
    pub pose: Isometry3<f64>,
    pub half_extents_m: Vector3<f64>,
}

/// Why an obstacle field is unusable with a grid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObstacleError {
    #[error(
        "box {index} lies outside the case space [-{half_side_m:.3}, {half_side_m:.3}] m per axis"
    )]
    Outside { index: usize, half_side_m: f64 },
    #[error("crosses: spacing_cells must be at least 3 (crosses would overlap), found {0}")]
    Spacing(usize),
    #[error("crosses: offset_cells {offset:?} must be below the grid's {cells} cells per axis")]
    Offset { offset: [usize; 2], cells: usize },
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error("box[{index}].{field}: expected {expected}, found {}", crate::diagnostics::Number(*.found))]
    Range {
        index: usize,
        field: &'static str,
        expected: &'static str,
        found: f64,
    },
    #[error("{0} boxes: at most {MAX_BOXES}")]
    TooMany(usize),
}

/// The cross centres `[x cell, z cell]` inside the grid.
fn cross_centres(grid: &Grid, spacing: usize, offset: [usize; 2]) -> Vec<[usize; 2]> {
    let n = grid.cells_per_axis;
    let mut out = Vec::new();
    let first = |o: usize| o % spacing;
    let mut z = first(offset[1]);
    while z < n {
        let mut x = first(offset[0]);
        while x < n {
            out.push([x, z]);
            x += spacing;
        }
        z += spacing;
    }
    out
}

/// Check a field against a grid.
pub fn validate(field: &ObstacleField, grid: &Grid) -> Result<(), ObstacleError> {
    match field {
        ObstacleField::None => Ok(()),
        ObstacleField::Crosses {
            spacing_cells,
            offset_cells,
        } => {
            if *spacing_cells < 3 {
                return Err(ObstacleError::Spacing(*spacing_cells));
            }
            if offset_cells.iter().any(|o| *o >= grid.cells_per_axis) {
                return Err(ObstacleError::Offset {
                    offset: *offset_cells,
                    cells: grid.cells_per_axis,
                });
            }
            Ok(())
        }
        ObstacleField::Boxes { boxes } => {
            if boxes.len() > MAX_BOXES {
                return Err(ObstacleError::TooMany(boxes.len()));
            }
            for (index, b) in boxes.iter().enumerate() {
                b.check_ranges(index)?;
                let (lo, hi) = box_aabb(&b.pose(), &Vector3::from(b.half_extents_m));
                let l = grid.half_side_m;
                let axes = if grid.dim == 2 {
                    vec![0, 2]
                } else {
                    vec![0, 1, 2]
                };
                let outside = axes.iter().any(|&ax| hi[ax] <= -l || lo[ax] >= l)
                    || (grid.dim == 2 && (hi[1] < 0.0 || lo[1] > 0.0));
                if outside {
                    return Err(ObstacleError::Outside {
                        index,
                        half_side_m: l,
                    });
                }
            }
            Ok(())
        }
    }
}

fn box_aabb(pose: &Isometry3<f64>, half: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let r = pose.rotation.to_rotation_matrix();
    let abs: Matrix3<f64> = r.matrix().abs();
    let ext = abs * half;
    let c = pose.translation.vector;
    (c - ext, c + ext)
}

/// Interior overlap of an oriented box and an axis-aligned box (separating axis test;
/// touching faces do not count).
fn obb_overlaps_aabb(
    pose: &Isometry3<f64>,
    half: &Vector3<f64>,
    aabb_c: &Vector3<f64>,
    aabb_h: &Vector3<f64>,
) -> bool {
    let r = *pose.rotation.to_rotation_matrix().matrix();
    let t = pose.translation.vector - aabb_c;
    let eps = 1e-12;
    let a_axes = [Vector3::x(), Vector3::y(), Vector3::z()];
    let b_axes = [
        r.column(0).into_owned(),
        r.column(1).into_owned(),
        r.column(2).into_owned(),
    ];
    let mut axes: Vec<Vector3<f64>> = a_axes.to_vec();
    axes.extend_from_slice(&b_axes);
    for a in &a_axes {
        for b in &b_axes {
            let c = a.cross(b);
            if c.norm() > 1e-9 {
                axes.push(c.normalize());
            }
        }
    }
    for l in &axes {
        let ra = aabb_h.x * l.x.abs() + aabb_h.y * l.y.abs() + aabb_h.z * l.z.abs();
        let rb: f64 = (0..3).map(|i| half[i] * b_axes[i].dot(l).abs()).sum();
        if t.dot(l).abs() >= ra + rb - eps {
            return false;
        }
    }
    true
}

/// The obstacle matrix: cells any part of which is inside an obstacle.
pub fn rasterise(field: &ObstacleField, grid: &Grid) -> Result<CellSet, ObstacleError> {
    validate(field, grid)?;
    let mut cells = grid.empty_set();
    let n = grid.cells_per_axis;
    match field {
        ObstacleField::None => {}
        ObstacleField::Crosses {
            spacing_cells,
            offset_cells,
        } => {
            for [cx, cz] in cross_centres(grid, *spacing_cells, *offset_cells) {
                let arms: [(isize, isize); 5] = [(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)];
                for (dx, dz) in arms {
                    let (x, z) = (cx as isize + dx, cz as isize + dz);
                    if x < 0 || z < 0 || x >= n as isize || z >= n as isize {
                        continue;
                    }
                    let (x, z) = (x as usize, z as usize);
                    if grid.dim == 2 {
                        cells.insert(grid.index([x, z, 0]));
                    } else {
                        for y in 0..n {
                            cells.insert(grid.index([x, y, z]));
                        }
                    }
                }
            }
        }
        ObstacleField::Boxes { boxes } => {
            let h = grid.cell_m;
            for b in boxes {
                let pose = b.pose();
                let half = Vector3::from(b.half_extents_m);
                let (lo, hi) = box_aabb(&pose, &half);
                let axes = if grid.dim == 2 { [0, 2, 1] } else { [0, 1, 2] };
                let mut ranges = [(0usize, 0usize); 3];
                for (slot, &ax) in axes.iter().enumerate().take(grid.dim) {
                    let Some(r) = grid.cell_range(lo[ax], hi[ax]) else {
                        continue;
                    };
                    ranges[slot] = r;
                }
                let cell_half = if grid.dim == 2 {
                    Vector3::new(0.5 * h, 0.0, 0.5 * h)
                } else {
                    Vector3::repeat(0.5 * h)
                };
                for k in ranges[2].0..=ranges[2].1 {
                    for j in ranges[1].0..=ranges[1].1 {
                        for i in ranges[0].0..=ranges[0].1 {
                            let idx = grid.index([i, j, k]);
                            let c = grid.cell_centre_m(idx);
                            let c_half = if grid.dim == 2 {
                                cell_half + Vector3::new(0.0, 1e-9, 0.0)
                            } else {
                                cell_half
                            };
                            if obb_overlaps_aabb(&pose, &half, &c, &c_half) {
                                cells.insert(idx);
                            }
                        }
                    }
                }
            }
        }
    }
    Ok(cells)
}

/// The field's exact shapes (cuboids). Crosses become two bars each (3 x 1 and 1 x 3
/// cells), extruded along y through the case space in 3D and over `+-L_max` around the
/// plane in 2D.
pub fn shapes(field: &ObstacleField, grid: &Grid) -> Vec<ObstacleShape> {
    let h = grid.cell_m;
    let n = grid.cells_per_axis;
    match field {
        ObstacleField::None => Vec::new(),
        ObstacleField::Boxes { boxes } => boxes
            .iter()
            .map(|b| ObstacleShape {
                pose: b.pose(),
                half_extents_m: Vector3::from(b.half_extents_m),
            })
            .collect(),
        ObstacleField::Crosses {
            spacing_cells,
            offset_cells,
        } => {
            let mut out = Vec::new();
            let clip = |lo: isize, hi: isize| -> Option<(f64, f64)> {
                let lo = lo.max(0);
                let hi = hi.min(n as isize - 1);
                (lo <= hi).then(|| (grid.cell_lo_m(lo as usize), grid.cell_lo_m(hi as usize) + h))
            };
            for [cx, cz] in cross_centres(grid, *spacing_cells, *offset_cells) {
                let (cx, cz) = (cx as isize, cz as isize);
                for (xr, zr) in [((cx - 1, cx + 1), (cz, cz)), ((cx, cx), (cz - 1, cz + 1))] {
                    let (Some((x0, x1)), Some((z0, z1))) = (clip(xr.0, xr.1), clip(zr.0, zr.1))
                    else {
                        continue;
                    };
                    out.push(ObstacleShape {
                        pose: Isometry3::translation(0.5 * (x0 + x1), 0.0, 0.5 * (z0 + z1)),
                        half_extents_m: Vector3::new(
                            0.5 * (x1 - x0),
                            grid.half_side_m,
                            0.5 * (z1 - z0),
                        ),
                    });
                }
            }
            out
        }
    }
}

/// How a scattered field is drawn ([`scattered_boxes`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Scatter {
    pub seed: u64,
    /// Boxes kept.
    pub boxes: usize,
    /// Each half extent drawn uniformly in this range, in grid cells.
    pub half_extent_cells: [f64; 2],
    /// Every box keeps at least this clearance from the arm in its reference
    /// configuration (the problems' start), in grid cells.
    pub clearance_cells: f64,
}

impl Scatter {
    /// The field `dahm bench dynamics` scatters for `seed`: 100 boxes of half extents 1
    /// to 3 cells, at least 2 cells from the upright arm.
    pub fn dynamics(seed: u64) -> Self {
        Self {
            seed,
            boxes: 100,
            half_extent_cells: [1.0, 3.0],
            clearance_cells: 2.0,
        }
    }
}

/// A field of `scatter.boxes` boxes drawn from `scatter.seed` above the base of a 3D case
/// space: centres uniform over `x, y` in `[-L_max, L_max]` and `z` in `[0, L_max]`,
/// half extents uniform in the scatter's range, rotations uniform in yaw and within
/// `+-0.5` rad in roll and pitch. A box is kept only when `clearance_m(box)` (the
/// arm's distance to it in the start configuration) is at least the scatter's clearance;
/// None when that many boxes are not kept within 1000 draws per box.
pub fn scattered_boxes(
    scatter: &Scatter,
    grid: &Grid,
    mut clearance_m: impl FnMut(&ObstacleShape) -> f64,
) -> Option<ObstacleField> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(scatter.seed);
    let (l, h) = (grid.half_side_m, grid.cell_m);
    let [lo, hi] = scatter.half_extent_cells;
    let mut boxes = Vec::with_capacity(scatter.boxes);
    for _ in 0..scatter.boxes * 1000 {
        if boxes.len() == scatter.boxes {
            break;
        }
        let b = ObstacleBox {
            centre_m: [
                rng.random_range(-l..=l),
                rng.random_range(-l..=l),
                rng.random_range(0.0..=l),
            ],
            half_extents_m: [0, 1, 2].map(|_| rng.random_range(lo..=hi) * h),
            rpy_rad: [
                rng.random_range(-0.5..=0.5),
                rng.random_range(-0.5..=0.5),
                rng.random_range(-std::f64::consts::PI..=std::f64::consts::PI),
            ],
        };
        let shape = ObstacleShape {
            pose: b.pose(),
            half_extents_m: Vector3::from(b.half_extents_m),
        };
        if clearance_m(&shape) >= scatter.clearance_cells * h {
            boxes.push(b);
        }
    }
    (boxes.len() == scatter.boxes).then_some(ObstacleField::Boxes { boxes })
}

/// A box list as [`read_box_file`] reads it.
pub fn box_file_text(boxes: &[ObstacleBox], header: &str) -> String {
    let mut out = String::new();
    for line in header.lines() {
        out.push_str(&format!("# {line}\n"));
    }
    for b in boxes {
        // Display writes the shortest text that reads back as the same f64.
        let f = |v: [f64; 3]| format!("[{}, {}, {}]", v[0], v[1], v[2]);
        out.push_str(&format!(
            "\n[[box]]\ncentre_m = {}\nhalf_extents_m = {}\nrpy_rad = {}\n",
            f(b.centre_m),
            f(b.half_extents_m),
            f(b.rpy_rad)
        ));
    }
    out
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct BoxFile {
    #[serde(rename = "box", default)]
    boxes: Vec<ObstacleBox>,
}

/// Read a box list: TOML with `[[box]]` tables (`centre_m`, `half_extents_m`, optional
/// `rpy_rad`).
pub fn read_box_file(path: &Path) -> Result<ObstacleField, ObstacleError> {
    let err = |message: String| ObstacleError::File {
        path: path.display().to_string(),
        message,
    };
    let size = std::fs::metadata(path)
        .map_err(|e| err(format!("cannot read: {e}")))?
        .len();
    if size > 16 << 20 {
        return Err(err(format!(
            "{size} bytes: a box list holds at most 16 MiB"
        )));
    }
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let file: BoxFile = toml::from_str(&text).map_err(|e: toml::de::Error| {
        err(format!(
            "not a box list: {}",
            crate::diagnostics::toml_error(&text, &e)
        ))
    })?;
    if file.boxes.is_empty() {
        return Err(err(
            "not a box list: expected at least one [[box]] table with centre_m and half_extents_m"
                .into(),
        ));
    }
    if file.boxes.len() > MAX_BOXES {
        return Err(err(format!(
            "{} boxes: a box list holds at most {MAX_BOXES}",
            file.boxes.len()
        )));
    }
    for (i, b) in file.boxes.iter().enumerate() {
        b.check_ranges(i).map_err(|e| err(e.to_string()))?;
    }
    Ok(ObstacleField::Boxes { boxes: file.boxes })
}

/// Most boxes a box list may hold.
pub const MAX_BOXES: usize = 100_000;
/// Largest box coordinate and half extent, m (the arms reach a few metres; the exact
/// checker's GJK/EPA loses precision far beyond that).
pub const MAX_BOX_M: f64 = 1000.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scattered_boxes_are_drawn_from_their_seed_clear_of_the_arm() {
        let g = Grid::new(3, 80, 2.0).unwrap();
        let scatter = Scatter::dynamics(7);
        // A stand-in for the arm: a unit sphere about the base.
        let clearance = |s: &ObstacleShape| s.pose.translation.vector.norm() - 1.0;
        let Some(ObstacleField::Boxes { boxes }) = scattered_boxes(&scatter, &g, clearance) else {
            panic!("100 boxes fit outside a unit sphere in a 4 m cube")
        };
        assert_eq!(boxes.len(), 100);
        for b in &boxes {
            let c = Vector3::from(b.centre_m);
            assert!(c.norm() >= 1.0 + 2.0 * g.cell_m, "{b:?}");
            assert!(c.z >= 0.0 && c.x.abs() <= 2.0 && c.y.abs() <= 2.0, "{b:?}");
            for e in b.half_extents_m {
                assert!((g.cell_m..=3.0 * g.cell_m).contains(&e), "{b:?}");
            }
            assert!(b.check_ranges(0).is_ok());
        }
        // The same seed draws the same boxes, another seed others.
        let again = scattered_boxes(&scatter, &g, clearance).unwrap();
        assert_eq!(
            again,
            ObstacleField::Boxes {
                boxes: boxes.clone()
            }
        );
        let other = scattered_boxes(&Scatter::dynamics(8), &g, clearance).unwrap();
        assert_ne!(other, again);
        // No box can keep a clearance larger than the case space: none drawn.
        assert_eq!(scattered_boxes(&scatter, &g, |_| 0.0), None);
        // Written as a box list, the boxes read back exactly.
        let path = std::env::temp_dir().join(format!("dahm-scatter-{}.toml", std::process::id()));
        std::fs::write(&path, box_file_text(&boxes, "seed 7\ntwo lines")).unwrap();
        let read = read_box_file(&path);
        let _ = std::fs::remove_file(&path);
        assert_eq!(read.unwrap(), ObstacleField::Boxes { boxes });
    }

    #[test]
    fn crosses_have_five_cells_each_and_spacing_17() {
        let g = Grid::new(2, 80, 1.5).unwrap();
        let cells = rasterise(&ObstacleField::paper_crosses(), &g).unwrap();
        let centres = cross_centres(&g, 17, DEFAULT_CROSS_OFFSET_CELLS);
        assert_eq!(centres.len(), 5 * 4); // x: 10, 27, 44, 61, 78; z: 12, 29, 46, 63
        assert_eq!(cells.count(), 5 * 20); // every cross lies inside the grid
        let [x, z] = centres[6];
        assert!(cells.contains(g.index([x, z, 0])) && cells.contains(g.index([x + 1, z, 0])));
        assert!(!cells.contains(g.index([x + 1, z + 1, 0])));
        let g3 = Grid::new(3, 80, 1.5).unwrap();
        let cells3 = rasterise(&ObstacleField::paper_crosses(), &g3).unwrap();
        assert_eq!(cells3.count(), 80 * cells.count());
    }

    #[test]
    fn box_rasterisation_counts_partial_cells() {
        let g = Grid::new(3, 10, 1.0).unwrap(); // 0.2 m cells, cell 5 = [0, 0.2)
        let b = ObstacleBox {
            centre_m: [0.1, 0.1, 0.1],
            half_extents_m: [0.15, 0.05, 0.05],
            rpy_rad: [0.0; 3],
        };
        let cells = rasterise(&ObstacleField::Boxes { boxes: vec![b] }, &g).unwrap();
        // x in [-0.05, 0.25] touches cells 4, 5, 6; y, z in [0.05, 0.15] only cell 5.
        assert_eq!(cells.count(), 3);
        let rotated = ObstacleBox {
            rpy_rad: [0.0, 0.0, std::f64::consts::FRAC_PI_4],
            ..b
        };
        let cells_r = rasterise(
            &ObstacleField::Boxes {
                boxes: vec![rotated],
            },
            &g,
        )
        .unwrap();
        assert!(cells_r.count() >= 3);
        let outside = ObstacleBox {
            centre_m: [5.0, 0.0, 0.0],
            ..b
        };
        assert!(matches!(
            rasterise(
                &ObstacleField::Boxes {
                    boxes: vec![outside]
                },
                &g
            ),
            Err(ObstacleError::Outside { index: 0, .. })
        ));
    }
}
