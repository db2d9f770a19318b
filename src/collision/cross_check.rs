//! Measures when the grid approximation lies: random changes judged by the grid checker
//! in paper and certified mode against the exact continuous checker (ground truth).

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::checker::{CheckMode, GridChecker};
use super::exact::ExactChecker;
use super::grid::Grid;
use super::obstacles::{self, ObstacleError, ObstacleField};
use crate::kinematics::{Chain, Code, KinematicsError, Module, STATES_PER_MODULE};

/// Settings of a cross-check run.
#[derive(Debug, Clone)]
pub struct CrossCheckOptions {
    /// Changes to judge (default: 10 000).
    pub transitions: usize,
    /// Seed of the change generator (default: 1).
    pub seed: u64,
    /// Grid cells per axis (default: 4 x modules).
    pub cells_per_axis: usize,
    /// Segments of the paper mode (default: 2).
    pub paper_steps: usize,
    /// Samples for the penetration depth of a miss (default: 64).
    pub penetration_samples: usize,
}

/// Confusion counts of one grid mode against the exact checker.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ModeStats {
    pub tp: usize,
    pub fp: usize,
    pub tn: usize,
    #[serde(rename = "fn")]
    pub fn_: usize,
    pub seconds_per_check: f64,
    /// Misses over exact collisions.
    pub miss_rate: f64,
    /// False alarms over exact free changes.
    pub false_positive_rate: f64,
    /// Deepest penetration (m) among this mode's misses, by the exact checker.
    pub worst_missed_penetration_m: f64,
}

#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Modes {
    pub paper: ModeStats,
    pub certified: ModeStats,
}

#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ExactStats {
    pub seconds_per_check: f64,
    pub collisions: usize,
    pub mean_queries: f64,
}

/// The report of `dahm check collision`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CrossCheckReport {
    pub model: String,
    pub transitions: usize,
    pub seed: u64,
    pub cells_per_axis: usize,
    pub obstacle_cells: usize,
    pub modes: Modes,
    pub exact: ExactStats,
    /// Mean segments the certified mode chose per change.
    pub certified_mean_segments: f64,
    /// Up to ten of the paper mode's misses as `[from, to]` for re-checking.
    pub paper_misses: Vec<[String; 2]>,
}

impl CrossCheckReport {
    /// The confusion table as `dahm check collision` prints it.
    pub fn markdown(&self) -> String {
        let row = |name: &str, s: &ModeStats| {
            format!(
                "| {name:<9} | {:>6} | {:>6} | {:>6} | {:>6} | {:>8.4} | {:>8.4} | {:>10.2e} | {:>9.2} |",
                s.tp,
                s.fp,
                s.tn,
                s.fn_,
                s.miss_rate,
                s.false_positive_rate,
                s.worst_missed_penetration_m,
                s.seconds_per_check * 1e6
            )
        };
        format!(
            "{}: {} changes (seed {}), {} cells per axis, {} obstacle cells; exact collisions {}\n\
             | mode      |     tp |     fp |     tn |     fn | miss rate | fp rate | worst miss [m] | µs/check |\n\
             |-----------|--------|--------|--------|--------|----------|----------|------------|-----------|\n\
             {}\n{}\n\
             exact: {:.1} µs/check, {:.1} distance queries per change; certified mode used {:.1} segments per change on average",
            self.model,
            self.transitions,
            self.seed,
            self.cells_per_axis,
            self.obstacle_cells,
            self.exact.collisions,
            row("paper", &self.modes.paper),
            row("certified", &self.modes.certified),
            self.exact.seconds_per_check * 1e6,
            self.exact.mean_queries,
            self.certified_mean_segments
        )
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CrossCheckError {
    #[error(transparent)]
    Obstacles(#[from] ObstacleError),
    #[error(transparent)]
    Grid(#[from] super::grid::GridError),
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
}

/// Random changes: even indices change every module at random, odd ones change 1..=3
/// random modules of a random code, as the planner's searches do.
pub fn random_changes(modules: usize, count: usize, seed: u64) -> Vec<(Code, Code)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let random_code = |rng: &mut ChaCha8Rng| {
        Code::from_states(
            (0..modules)
                .map(|_| rng.random_range(0..STATES_PER_MODULE as u8))
                .collect(),
        )
        .unwrap_or_else(|| Code::uniform(modules, 7))
    };
    (0..count)
        .map(|i| {
            let from = random_code(&mut rng);
            let to = if i % 2 == 0 {
                random_code(&mut rng)
            } else {
                let mut to = from.clone();
                for _ in 0..rng.random_range(1..=3.min(modules)) {
                    let k = rng.random_range(0..modules);
                    let s = (to.state(k) + rng.random_range(1..STATES_PER_MODULE as u8))
                        % STATES_PER_MODULE as u8;
                    to.set_state(k, s);
                }
                to
            };
            (from, to)
        })
        .collect()
}

struct Judged {
    paper: bool,
    certified: bool,
    exact: bool,
    times: [f64; 3],
    segments: usize,
    queries: usize,
    penetration_m: f64,
}

/// Run the cross-check on one chain (one tick of `progress` per judged change).
/// A rough CPU cost of [`cross_check`], s. Per change the three checkers cost about
/// 0.2 ms per module up to 200 modules (3-RPS, one thread, 2026-12-17, random changes
/// among the paper's crosses: 3.7 ms at 20 modules, 10 ms at 50, 42 ms at 200), then
/// steeper as the grid's cells stop shrinking with the arm (at most 256 per axis) and the
/// swept motions lengthen: 0.36 s at 500 and 8 s at 1000. VGT arms cost about 0.12 ms
/// per module (2.4 ms at 20, 21 ms at 200). The estimate follows these figures, rounding
/// up: `c n max(1, (n / 200)^2.3)` with c = 0.2 ms (3D) or 0.12 ms (2D), plus a second
/// of set-up.
pub fn estimated_cpu_s(dim: usize, modules: usize, transitions: usize) -> f64 {
    let per_module_s = if dim == 2 { 1.2e-4 } else { 2.0e-4 };
    let n = modules as f64;
    1.0 + transitions as f64 * per_module_s * n * (n / 200.0).powf(2.3).max(1.0)
}

pub fn cross_check<M: Module + PartialEq>(
    chain: &Chain<M>,
    field: &ObstacleField,
    opts: &CrossCheckOptions,
    progress: &dyn crate::progress::Progress,
) -> Result<CrossCheckReport, CrossCheckError> {
    let grid = Grid::new(
        <M::Pose as crate::kinematics::Pose>::DIM,
        opts.cells_per_axis,
        chain.length_max_m,
    )?;
    let cells = obstacles::rasterise(field, &grid)?;
    let paper = GridChecker::new(
        chain,
        grid,
        cells.clone(),
        CheckMode::Paper,
        opts.paper_steps,
    )?;
    let certified = GridChecker::new(
        chain,
        grid,
        cells.clone(),
        CheckMode::Certified,
        opts.paper_steps,
    )?;
    let exact = ExactChecker::new(chain, &obstacles::shapes(field, &grid))?;
    let changes = random_changes(chain.module_count(), opts.transitions, opts.seed);
    let judged: Vec<Judged> = changes
        .par_iter()
        .map(|(from, to)| -> Result<Judged, KinematicsError> {
            let t0 = Instant::now();
            let p = paper.check(from, to).is_collision();
            let t1 = Instant::now();
            let c = certified.check(from, to).is_collision();
            let t2 = Instant::now();
            let e = exact.check(from, to)?;
            let t3 = Instant::now();
            let penetration_m = if e.is_collision() && !(p && c) {
                exact.max_penetration_m(from, to, opts.penetration_samples)?
            } else {
                0.0
            };
            progress.tick();
            Ok(Judged {
                paper: p,
                certified: c,
                exact: e.is_collision(),
                times: [
                    (t1 - t0).as_secs_f64(),
                    (t2 - t1).as_secs_f64(),
                    (t3 - t2).as_secs_f64(),
                ],
                segments: certified.segment_plan(from, to).segments,
                queries: e.queries,
                penetration_m,
            })
        })
        .collect::<Result<_, _>>()?;
    let n = judged.len().max(1) as f64;
    let stats = |pick: fn(&Judged) -> bool, time: usize| {
        let mut s = ModeStats::default();
        for j in &judged {
            match (pick(j), j.exact) {
                (true, true) => s.tp += 1,
                (true, false) => s.fp += 1,
                (false, false) => s.tn += 1,
                (false, true) => {
                    s.fn_ += 1;
                    s.worst_missed_penetration_m =
                        s.worst_missed_penetration_m.max(j.penetration_m);
                }
            }
        }
        s.seconds_per_check = judged.iter().map(|j| j.times[time]).sum::<f64>() / n;
        s.miss_rate = s.fn_ as f64 / ((s.tp + s.fn_).max(1)) as f64;
        s.false_positive_rate = s.fp as f64 / ((s.fp + s.tn).max(1)) as f64;
        s
    };
    Ok(CrossCheckReport {
        model: chain.name.clone(),
        transitions: judged.len(),
        seed: opts.seed,
        cells_per_axis: opts.cells_per_axis,
        obstacle_cells: cells.count(),
        modes: Modes {
            paper: stats(|j| j.paper, 0),
            certified: stats(|j| j.certified, 1),
        },
        exact: ExactStats {
            seconds_per_check: judged.iter().map(|j| j.times[2]).sum::<f64>() / n,
            collisions: judged.iter().filter(|j| j.exact).count(),
            mean_queries: judged.iter().map(|j| j.queries as f64).sum::<f64>() / n,
        },
        certified_mean_segments: judged.iter().map(|j| j.segments as f64).sum::<f64>() / n,
        paper_misses: changes
            .iter()
            .zip(&judged)
            .filter(|(_, j)| j.exact && !j.paper)
            .take(10)
            .map(|((f, t), _)| [f.to_string(), t.to_string()])
            .collect(),
    })
}
