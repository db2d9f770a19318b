//! `ColDet(from, to)` of the paper (section 3.3 and appendix): for each module, base
//! first, its circum square/cube is swept along straight segments between the module
//! centre's positions at the samples of the constant-speed change, and the first module
//! whose swept cells meet an obstacle cell is reported. Paper mode uses 2 segments
//! (from, middle, to). Certified mode picks the segment count per change from the body
//! speed bound and inflates the square by the distance a body point can travel within
//! half a segment, so the swept cells provably cover the real swept body.

use super::grid::{CellCounts, CellSet, Grid, sweep_square_cells};
use super::motion::MotionTable;
use crate::kinematics::{Chain, Code, KinematicsError, Module, Pose};

/// Samples per change in the certified table; certified mode uses 1, 2, 4, ... 64
/// segments of it.
pub const CERTIFIED_TABLE_STEPS: usize = 64;

/// How a checker approximates the swept body.
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum CheckMode {
    /// The paper's approximation: `steps` straight segments (default 2), no inflation. It
    /// can miss a collision between its samples (seed 9 of Table I: three 2D plans it
    /// called free collide by the exact checker); `--collision paper` reproduces it.
    Paper,
    /// Segments and inflation from a body speed bound: never misses a collision. The
    /// default of every command that plans.
    #[default]
    Certified,
    /// The certified grid's free verdicts, and the exact checker's on every change the
    /// grid flags ([`super::Confirmed`]): never misses a collision, and refuses no change
    /// the exact checker (the audit) passes. As a grid it is the certified one.
    Exact,
}

crate::named_choices!(CheckMode, "certified, exact or paper", {
    CheckMode::Paper => "paper",
    CheckMode::Certified => "certified",
    CheckMode::Exact => "exact",
});

/// Result of one check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Free,
    /// Module index (0-based, from the base) whose swept cells first meet an obstacle.
    Collision {
        first_module: usize,
    },
}

impl Verdict {
    pub fn is_collision(&self) -> bool {
        matches!(self, Verdict::Collision { .. })
    }
}

/// A motion validator on the gridded case space.
#[derive(Debug, Clone)]
pub struct GridChecker<P> {
    pub grid: Grid,
    pub obstacles: CellSet,
    pub mode: CheckMode,
    table: MotionTable<P>,
    /// Obstacle counts per block: sweeps far from obstacles skip the cell loop.
    counts: CellCounts,
}

/// Why a checker could not be set up for an obstacle field.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error(transparent)]
    Grid(#[from] super::grid::GridError),
    #[error(transparent)]
    Obstacles(#[from] super::obstacles::ObstacleError),
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
}

/// Segment counts and inflations chosen for one change (certified mode).
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentPlan {
    pub segments: usize,
    /// Extra half side per module, metres.
    pub inflation_m: Vec<f64>,
}

impl<P: Pose> GridChecker<P> {
    /// `steps` is used in paper mode (the paper: 2); certified mode chooses its own.
    pub fn new<M: Module<Pose = P> + PartialEq>(
        chain: &Chain<M>,
        grid: Grid,
        obstacles: CellSet,
        mode: CheckMode,
        steps: usize,
    ) -> Result<Self, KinematicsError> {
        let table_steps = match mode {
            CheckMode::Paper => steps.max(1),
            CheckMode::Certified | CheckMode::Exact => CERTIFIED_TABLE_STEPS,
        };
        Ok(Self {
            counts: CellCounts::new(&grid, &obstacles),
            grid,
            obstacles,
            mode,
            table: MotionTable::new(chain, table_steps)?,
        })
    }

    /// A checker on `chain`'s case space with `cells` per axis (default: 4 x modules,
    /// the paper's, capped by `grid::default_cells_per_axis`) and `field` rasterised into it; paper mode uses 2 segments.
    pub fn for_field<M: Module<Pose = P> + PartialEq>(
        chain: &Chain<M>,
        field: &super::obstacles::ObstacleField,
        mode: CheckMode,
        cells: Option<usize>,
    ) -> Result<Self, SetupError> {
        let grid = Grid::for_chain(chain, cells)?;
        let obstacles = super::obstacles::rasterise(field, &grid)?;
        Ok(Self::new(chain, grid, obstacles, mode, 2)?)
    }

    pub fn table(&self) -> &MotionTable<P> {
        &self.table
    }

    /// Segments (a divisor of the table's steps) and per-module inflation for a change.
    pub fn segment_plan(&self, from: &Code, to: &Code) -> SegmentPlan {
        let n = from.len();
        match self.mode {
            CheckMode::Paper => SegmentPlan {
                segments: self.table.steps,
                inflation_m: vec![0.0; n],
            },
            CheckMode::Certified | CheckMode::Exact => {
                let v = self.table.body_speed_bounds(from.states(), to.states());
                let v_max = v.iter().copied().fold(0.0, f64::max);
                // Within a segment of length 1/N every body point stays within
                // v/(2N) of the nearer segment end's body. Aim for a quarter cell.
                let target = 0.25 * self.grid.cell_m;
                let mut segments = 1;
                while segments < CERTIFIED_TABLE_STEPS && v_max / (2.0 * segments as f64) > target {
                    segments *= 2;
                }
                SegmentPlan {
                    segments,
                    inflation_m: v.iter().map(|vk| vk / (2.0 * segments as f64)).collect(),
                }
            }
        }
    }

    /// `ColDet(from, to)`: collision, and the first-collision module. Early exit.
    pub fn check(&self, from: &Code, to: &Code) -> Verdict {
        self.sweep(from, to, None)
    }

    /// Every swept cell of the change (the paper's swept matrix).
    pub fn swept_cells(&self, from: &Code, to: &Code) -> CellSet {
        let mut cells = self.grid.empty_set();
        self.sweep(from, to, Some(&mut cells));
        cells
    }

    /// Core sweep. Without `swept`, only obstacle cells are slab-tested and the first hit
    /// stops; with it, every swept cell is recorded and no early exit is taken.
    fn sweep(&self, from: &Code, to: &Code, mut swept: Option<&mut CellSet>) -> Verdict {
        // Without obstacle cells nothing can collide, whatever the mode's sampling.
        if swept.is_none() && self.counts.total() == 0 {
            return Verdict::Free;
        }
        let plan = self.segment_plan(from, to);
        let stride = self.table.steps / plan.segments;
        let samples = plan.segments + 1;
        let mut prefix = [P::identity(); CERTIFIED_TABLE_STEPS + 1];
        let mut centres = [[0.0_f64; 3]; CERTIFIED_TABLE_STEPS + 1];
        let mut radii = [0.0_f64; CERTIFIED_TABLE_STEPS + 1];
        let obstacles = &self.obstacles;
        let mut first = None;
        for k in 0..from.len() {
            let (a, b) = (from.state(k), to.state(k));
            let moving = a != b;
            for i in 0..samples {
                // Unchanged modules have one sample; reuse it.
                let s = self
                    .table
                    .sample(k, a, b, if moving { i * stride } else { 0 });
                centres[i] = self
                    .grid
                    .axes(&prefix[i].transform_point3(&s.ball.centre_m));
                radii[i] = s.ball.radius_m;
                prefix[i] = prefix[i].compose(&s.top_from_base);
            }
            let grow = plan.inflation_m[k];
            let mut hit = false;
            for i in 0..plan.segments {
                let r = radii[i].max(radii[i + 1]) + grow;
                match swept.as_deref_mut() {
                    None => {
                        let near_obstacle = self
                            .grid
                            .sweep_range(centres[i], centres[i + 1], r)
                            .is_some_and(|range| self.counts.count(&range) > 0);
                        if near_obstacle
                            && sweep_square_cells(
                                &self.grid,
                                centres[i],
                                centres[i + 1],
                                r,
                                |c| obstacles.contains(c),
                                |_| true,
                            )
                        {
                            return Verdict::Collision { first_module: k };
                        }
                    }
                    Some(cells) => {
                        sweep_square_cells(
                            &self.grid,
                            centres[i],
                            centres[i + 1],
                            r,
                            |_| true,
                            |c| {
                                hit |= obstacles.contains(c);
                                cells.insert(c);
                                false
                            },
                        );
                    }
                }
            }
            if hit && first.is_none() {
                first = Some(k);
            }
        }
        first.map_or(Verdict::Free, |first_module| Verdict::Collision {
            first_module,
        })
    }

    /// Cells occupied by the modules' circum squares/cubes in one configuration.
    pub fn occupied_cells(&self, code: &Code) -> CellSet {
        let mut cells = self.grid.empty_set();
        let mut base = P::identity();
        for k in 0..code.len() {
            let s = self.table.sample(k, code.state(k), code.state(k), 0);
            let c = self.grid.axes(&base.transform_point3(&s.ball.centre_m));
            sweep_square_cells(
                &self.grid,
                c,
                c,
                s.ball.radius_m,
                |_| true,
                |idx| {
                    cells.insert(idx);
                    false
                },
            );
            base = base.compose(&s.top_from_base);
        }
        cells
    }
}
