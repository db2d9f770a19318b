//! The paper's planning experiments as library code: the case studies (20-module VGT and
//! 3-RPS arms among the paper's crosses or in free space), Table I beside the paper's
//! numbers, Fig. 8 (precision frames), Fig. 9 (ramp) and the two-by-two optimality gap.
//! Each returns a serialisable result with a Markdown rendering; the CLI only parses
//! arguments, runs them in its thread pool, prints and writes.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::OnceLock;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::Method;
use super::bench::{
    IkGap, IkGapSamples, MethodSummary, ProblemRecord, SetCheckers, ik_gap_samples,
    run_problem_set, summarise,
};
use super::options::{PlannerOptions, ValidOptions};
use super::tbt::TbtOptions;
use crate::collision::{
    CheckMode, ExactChecker, GridChecker, ObstacleField, SetupError, obstacles,
};
use crate::kinematics::{Chain, KinematicsError, Module, RpsModule, VgtModule};
use crate::model::{Model, ModelErrorKind};
use crate::shard::Shard;
use crate::table::markdown_table;
use crate::with_chain;

/// Why an experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("{0}")]
    Setup(#[from] SetupError),
    #[error("{0}")]
    Kinematics(#[from] KinematicsError),
    #[error("{0}")]
    Options(#[from] super::OptionsError),
    #[error("case-study model {file}: {source}")]
    Model {
        file: &'static str,
        source: ModelErrorKind,
    },
}

/// The paper's four case-study cells (section 4.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub enum Case {
    PlanarCrosses,
    PlanarFree,
    SpatialCrosses,
    SpatialFree,
}

const VGT20_URDF: &str = include_str!("../../models/vgt20.urdf");
const RPS20_URDF: &str = include_str!("../../models/rps20.urdf");

impl Case {
    pub const ALL: [Case; 4] = [
        Case::PlanarCrosses,
        Case::PlanarFree,
        Case::SpatialCrosses,
        Case::SpatialFree,
    ];

    /// `2d_crosses`, `2d_free`, `3d_crosses`, `3d_free`.
    pub fn name(self) -> &'static str {
        match self {
            Case::PlanarCrosses => "2d_crosses",
            Case::PlanarFree => "2d_free",
            Case::SpatialCrosses => "3d_crosses",
            Case::SpatialFree => "3d_free",
        }
    }

    /// The case study's arm: the committed `models/vgt20.urdf` or `models/rps20.urdf`
    /// (built into the library, so experiments run from any folder), parsed once per
    /// process so every experiment shares its chain and the chain's IK tables.
    pub fn model(self) -> Result<&'static Model, ExperimentError> {
        static PLANAR: OnceLock<Model> = OnceLock::new();
        static SPATIAL: OnceLock<Model> = OnceLock::new();
        let (file, text, cell) = match self {
            Case::PlanarCrosses | Case::PlanarFree => ("models/vgt20.urdf", VGT20_URDF, &PLANAR),
            Case::SpatialCrosses | Case::SpatialFree => ("models/rps20.urdf", RPS20_URDF, &SPATIAL),
        };
        if let Some(m) = cell.get() {
            return Ok(m);
        }
        let parsed = crate::model::parse(text, Path::new(file))
            .map_err(|source| ExperimentError::Model { file, source })?;
        Ok(cell.get_or_init(|| parsed))
    }

    /// The paper's crosses, or no obstacles.
    pub fn field(self) -> ObstacleField {
        match self {
            Case::PlanarCrosses | Case::SpatialCrosses => ObstacleField::paper_crosses(),
            Case::PlanarFree | Case::SpatialFree => ObstacleField::None,
        }
    }

    /// The paper's Table I for this case: (Error I x 1e-2, CPU seconds) of RFC and GA.
    pub fn paper_table1(self) -> [(f64, f64); 2] {
        match self {
            Case::PlanarCrosses => [(0.751, 1.016), (2.449, 11.823)],
            Case::PlanarFree => [(0.417, 0.722), (1.539, 12.019)],
            Case::SpatialCrosses => [(2.101, 2.751), (4.427, 15.289)],
            Case::SpatialFree => [(1.199, 2.406), (4.222, 15.488)],
        }
    }
}

pub use crate::progress::{Progress, Silent};

/// How problem sets are planned: the planner options, the grid the planner checks
/// with, the problem seed and whether every change is audited by the exact checker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetSpec {
    pub opts: ValidOptions,
    pub collision: CheckMode,
    /// Grid cells per axis (default: 4 x modules, the paper's).
    pub cells: Option<usize>,
    pub problems: usize,
    pub seed: u64,
    pub audit: bool,
    /// The problems this run plans (every problem depends only on its index).
    pub shard: Shard,
}

impl SetSpec {
    /// Every setting a problem set's results depend on, as a part header names them.
    pub fn settings_text(&self) -> String {
        format!(
            "{:?}",
            SetSpec {
                shard: Shard::WHOLE,
                ..*self
            }
        )
    }
}

/// Plan `spec.problems` random real problems of `case` with `method`.
pub fn run_case(
    case: Case,
    method: Method,
    spec: &SetSpec,
    progress: &dyn Progress,
) -> Result<Vec<ProblemRecord>, ExperimentError> {
    let model = case.model()?;
    let field = case.field();
    with_chain!(&model.arm, c => run_chain(c, &field, method, spec, progress))
}

/// The IK tables of one case-study arm: how many frames and how long they took to build.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TablesInfo {
    pub arm: String,
    pub frames: usize,
    pub build_seconds: f64,
}

/// The suffix tables `opts` plans with on the case-study arms (built if not yet).
pub fn tables_info(opts: &PlannerOptions) -> Result<Vec<TablesInfo>, ExperimentError> {
    if opts.tbt.ik != super::Ik::Tables {
        return Ok(Vec::new());
    }
    let w = opts.tbt.w_rot_m_per_rad;
    [Case::PlanarCrosses, Case::SpatialCrosses]
        .into_iter()
        .map(|case| {
            let model = case.model()?;
            let (frames, build_seconds) = with_chain!(&model.arm, c => {
                let t = c.suffix_tables(w);
                (t.frames(), t.build_seconds)
            });
            Ok(TablesInfo {
                arm: model.arm.name().to_owned(),
                frames,
                build_seconds,
            })
        })
        .collect()
}

fn run_chain<M: Module + PartialEq + Sync>(
    chain: &Chain<M>,
    field: &ObstacleField,
    method: Method,
    spec: &SetSpec,
    progress: &dyn Progress,
) -> Result<Vec<ProblemRecord>, ExperimentError>
where
    M::Pose: Sync,
{
    let checker = GridChecker::for_field(chain, field, spec.collision, spec.cells)?;
    let exact = ExactChecker::new(chain, &obstacles::shapes(field, &checker.grid))?;
    let planner = crate::collision::Confirmed::for_mode(spec.collision, &checker, Some(&exact));
    let tick = || progress.tick();
    let checkers = SetCheckers {
        planner: &planner,
        problems: &exact,
        audit: spec
            .audit
            .then_some(&exact as &dyn crate::collision::ValidityChecker),
    };
    Ok(run_problem_set(
        chain,
        checkers,
        &spec.opts,
        method,
        super::bench::ProblemSet {
            count: spec.problems,
            seed: spec.seed,
            shard: spec.shard,
        },
        &tick,
    )?)
}

/// One method's aggregates and problems in one case.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MethodCell {
    #[serde(flatten)]
    pub summary: MethodSummary,
    pub problems: Vec<ProblemRecord>,
}

/// RFC and GA on the same problems.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Table1Cell {
    pub rfc: MethodCell,
    pub ga: MethodCell,
}

/// Table I: 2D/3D x crosses/free x RFC/GA.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Table1 {
    pub problems: usize,
    pub seed: u64,
    pub threads: usize,
    pub allowable_error: f64,
    pub wall_seconds: f64,
    pub planning_cpu_seconds: f64,
    pub cells: BTreeMap<String, Table1Cell>,
    /// The IK's suffix tables, built once per arm before the problems.
    pub ik_tables: Vec<TablesInfo>,
    /// The planner's collision checker (certified unless `--collision paper`).
    #[serde(default)]
    pub collision: CheckMode,
    #[serde(skip)]
    opts: ValidOptions,
}

/// Run Table I in the current rayon pool.
pub fn table1(spec: &SetSpec, progress: &dyn Progress) -> Result<Table1, ExperimentError> {
    let t0 = Instant::now();
    let mut cells = BTreeMap::new();
    for case in Case::ALL {
        let run = |method: Method| -> Result<MethodCell, ExperimentError> {
            progress.stage(&format!("{} {method:?}", case.name()));
            let problems = run_case(case, method, spec, progress)?;
            Ok(MethodCell {
                summary: summarise(&problems),
                problems,
            })
        };
        let rfc = run(Method::Rfc)?;
        let ga = run(Method::Ga)?;
        cells.insert(case.name().to_owned(), Table1Cell { rfc, ga });
    }
    let planning_cpu_seconds = cells
        .values()
        .flat_map(|c| c.rfc.problems.iter().chain(&c.ga.problems))
        .map(|p| p.seconds)
        .sum();
    Ok(Table1 {
        ik_tables: tables_info(&spec.opts)?,
        problems: spec.problems,
        seed: spec.seed,
        threads: rayon::current_num_threads(),
        allowable_error: spec.opts.allowable_error,
        wall_seconds: t0.elapsed().as_secs_f64(),
        planning_cpu_seconds,
        cells,
        collision: spec.collision,
        opts: spec.opts,
    })
}

impl Table1 {
    /// One Table I from the results of every shard (checked by `shard::check_parts`):
    /// each cell's problems in index order and its aggregates recomputed from them. The
    /// timing fields (wall time, threads) are the slowest part's and the first part's.
    pub fn merge(parts: Vec<Table1>) -> Option<Table1> {
        let mut parts = parts.into_iter();
        let mut merged = parts.next()?;
        for p in parts {
            merged.wall_seconds = merged.wall_seconds.max(p.wall_seconds);
            merged.planning_cpu_seconds += p.planning_cpu_seconds;
            for (case, cell) in p.cells {
                let m = merged.cells.entry(case).or_insert_with(|| Table1Cell {
                    rfc: MethodCell {
                        summary: MethodSummary::default(),
                        problems: Vec::new(),
                    },
                    ga: MethodCell {
                        summary: MethodSummary::default(),
                        problems: Vec::new(),
                    },
                });
                m.rfc.problems.extend(cell.rfc.problems);
                m.ga.problems.extend(cell.ga.problems);
            }
        }
        for cell in merged.cells.values_mut() {
            for m in [&mut cell.rfc, &mut cell.ga] {
                m.problems.sort_by_key(|p| p.index);
                m.summary = summarise(&m.problems);
            }
        }
        Some(merged)
    }
}

impl Table1 {
    /// The tables as printed by `dahm bench table1`.
    pub fn markdown(&self) -> String {
        let o = &self.opts;
        let cells = || {
            Case::ALL
                .into_iter()
                .filter_map(|case| Some((case, self.cells.get(case.name())?)))
        };
        let methods = cells().flat_map(|(case, cell)| {
            let paper = case.paper_table1();
            [
                ("RFC", &cell.rfc.summary, paper[0]),
                ("GA", &cell.ga.summary, paper[1]),
            ]
            .map(|(label, m, p)| {
                vec![
                    case.name().to_owned(),
                    label.to_owned(),
                    format!("{:.3}", m.error1 * 100.0),
                    format!("{:.3}", m.error2 * 100.0),
                    format!("{:.3}", m.median_seconds * 1e3),
                    format!("{:.3}", m.mean_seconds * 1e3),
                    format!("{:.0}%", m.success_rate * 100.0),
                    m.collision_free_rate
                        .map_or("-".to_owned(), |r| format!("{:.0}%", r * 100.0)),
                    format!("{:.3}", p.0),
                    format!("{:.3}", p.1),
                ]
            })
        });
        let ratios = cells().map(|(case, cell)| {
            let paper = case.paper_table1();
            let (r, g) = (&cell.rfc.summary, &cell.ga.summary);
            vec![
                case.name().to_owned(),
                format!("{:.2}", g.error1 / r.error1.max(1e-300)),
                format!("{:.2}", paper[1].0 / paper[0].0),
                format!("{:.1}", g.mean_seconds / r.mean_seconds.max(1e-300)),
                format!("{:.1}", paper[1].1 / paper[0].1),
                format!("{:.0}x", paper[0].1 / r.mean_seconds.max(1e-300)),
            ]
        });
        format!(
            "Table I: {} random real problems per case (seed {}, drawn with the exact checker), {} precision frames, ramp {}, allowable error {}, IK {}, {} pass(es), the {} checker{}; times are thread CPU time\n\n{}\n\n{}\n\nwall {:.2} s for {} plans on {} threads; planning CPU time summed over plans {:.2} s{}",
            self.problems,
            self.seed,
            o.precision_frames,
            o.ramp,
            o.allowable_error,
            o.tbt.ik,
            o.passes,
            self.collision.name(),
            match self.collision {
                CheckMode::Certified =>
                    " (never misses a collision; --collision paper for the paper's)",
                CheckMode::Exact =>
                    " (the certified grid, its collisions confirmed by the exact checker)",
                CheckMode::Paper => " (the paper's; it can miss a collision between its samples)",
            },
            markdown_table(
                &[
                    "case",
                    "method",
                    "Error I (x1e-2)",
                    "Error II (x1e-2)",
                    "median ms",
                    "mean ms",
                    "success",
                    "collision-free (exact)",
                    "paper Error I (x1e-2)",
                    "paper CPU s",
                ],
                methods
            ),
            markdown_table(
                &[
                    "case",
                    "GA/RFC Error I",
                    "paper",
                    "GA/RFC mean time",
                    "paper",
                    "RFC speed-up over the paper",
                ],
                ratios
            ),
            self.wall_seconds,
            8 * self.problems,
            self.threads,
            self.planning_cpu_seconds,
            self.ik_tables
                .iter()
                .map(|t| format!(
                    "\nIK tables of {}: {} frames, built once in {:.2} s",
                    t.arm, t.frames, t.build_seconds
                ))
                .collect::<String>()
        )
    }
}

/// Which of the paper's two sensitivity figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Figure {
    /// Fig. 8: error and time against the number of precision frames.
    PrecisionFrames,
    /// Fig. 9: error and time against the ramp.
    Ramp,
}

impl Figure {
    /// `fig8` or `fig9`.
    pub fn stem(self) -> &'static str {
        match self {
            Figure::PrecisionFrames => "fig8",
            Figure::Ramp => "fig9",
        }
    }

    /// The figure's title.
    pub fn title(self) -> &'static str {
        match self {
            Figure::Ramp => "Fig. 9: error and time vs ramp",
            Figure::PrecisionFrames => "Fig. 8: error II and time vs precision frames",
        }
    }

    /// The swept setting's name, for axes and table headers.
    pub fn x_name(self) -> &'static str {
        match self {
            Figure::PrecisionFrames => "precision frames",
            Figure::Ramp => "ramp",
        }
    }

    /// The paper's problems per point (10 for Fig. 8, 100 for Fig. 9).
    pub fn default_problems(self) -> usize {
        match self {
            Figure::PrecisionFrames => 10,
            Figure::Ramp => 100,
        }
    }

    /// The swept values.
    pub fn xs(self) -> Vec<usize> {
        match self {
            Figure::PrecisionFrames => vec![2, 3, 4, 5, 6, 8, 10],
            Figure::Ramp => (1..=10).collect(),
        }
    }
}

/// One point of Fig. 8 or 9.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FigPoint {
    pub case: String,
    pub x: usize,
    pub error1: f64,
    pub error2: f64,
    pub mean_ms: f64,
    pub median_ms: f64,
    pub success_rate: f64,
}

/// The problems planned for one point of Fig. 8 or 9 (a shard's part keeps these, so a
/// merge can recompute the point).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FigSet {
    pub case: String,
    pub x: usize,
    pub problems: Vec<ProblemRecord>,
}

impl FigSet {
    /// The point these problems make.
    pub fn point(&self) -> FigPoint {
        let s = summarise(&self.problems);
        FigPoint {
            case: self.case.clone(),
            x: self.x,
            error1: s.error1,
            error2: s.error2,
            mean_ms: s.mean_seconds * 1e3,
            median_ms: s.median_seconds * 1e3,
            success_rate: s.success_rate,
        }
    }

    /// The sets of every shard, joined per point in the figure's order, problems in index
    /// order.
    pub fn merge(parts: Vec<Vec<FigSet>>) -> Vec<FigSet> {
        let mut merged: Vec<FigSet> = Vec::new();
        for set in parts.into_iter().flatten() {
            match merged
                .iter_mut()
                .find(|m| m.case == set.case && m.x == set.x)
            {
                Some(m) => m.problems.extend(set.problems),
                None => merged.push(set),
            }
        }
        for m in &mut merged {
            m.problems.sort_by_key(|p| p.index);
        }
        merged
    }
}

/// Fig. 8 or 9 on both case studies among crosses, RFC, `spec.problems` per point (those
/// of `spec.shard`).
pub fn figure_sets(
    fig: Figure,
    spec: &SetSpec,
    progress: &dyn Progress,
) -> Result<Vec<FigSet>, ExperimentError> {
    let mut sets = Vec::new();
    for case in [Case::PlanarCrosses, Case::SpatialCrosses] {
        for x in fig.xs() {
            let mut set = *spec;
            set.audit = false;
            let mut opts = *set.opts;
            match fig {
                Figure::Ramp => opts.ramp = x,
                Figure::PrecisionFrames => opts.precision_frames = x,
            }
            set.opts = opts.validated()?;
            sets.push(FigSet {
                case: case.name().to_owned(),
                x,
                problems: run_case(case, Method::Rfc, &set, progress)?,
            });
        }
    }
    Ok(sets)
}

/// Fig. 8 or 9 on both case studies among crosses, RFC, `spec.problems` per point.
pub fn figure(
    fig: Figure,
    spec: &SetSpec,
    progress: &dyn Progress,
) -> Result<Vec<FigPoint>, ExperimentError> {
    Ok(figure_sets(fig, spec, progress)?
        .iter()
        .map(FigSet::point)
        .collect())
}

/// The figure's table as printed by `dahm bench fig8|fig9`.
pub fn figure_markdown(fig: Figure, problems: usize, points: &[FigPoint]) -> String {
    let title = fig.title();
    let rows = points.iter().map(|p| {
        vec![
            p.case.clone(),
            p.x.to_string(),
            format!("{:.5}", p.error1),
            format!("{:.5}", p.error2),
            format!("{:.3}", p.mean_ms),
            format!("{:.3}", p.median_ms),
            format!("{:.0}%", p.success_rate * 100.0),
        ]
    });
    format!(
        "{title} ({problems} random real problems per point, RFC, crosses)\n{}",
        markdown_table(
            &[
                "case",
                fig.x_name(),
                "Error I",
                "Error II",
                "mean ms",
                "median ms",
                "success",
            ],
            rows
        )
    )
}

/// Two-by-two against exhaustive search on 4-, 5- and 6-module VGT and 3-RPS arms of the
/// case-study modules; targets are random end-frames moved by up to 1 cm and 0.1 rad.
pub fn ik_gap_study(
    targets: usize,
    seed: u64,
    ik: super::Ik,
    pending: usize,
    progress: &dyn Progress,
) -> Result<Vec<IkGap>, ExperimentError> {
    Ok(
        ik_gap_study_samples(targets, seed, ik, pending, Shard::WHOLE, progress)?
            .iter()
            .map(IkGapSamples::summary)
            .collect(),
    )
}

/// What `dahm bench ik-gap` was run with, as a part records it.
pub fn ik_gap_settings_text(targets: usize, seed: u64, ik: super::Ik, pending: usize) -> String {
    match ik {
        super::Ik::Multi => {
            format!("ik-gap targets {targets} seed {seed} ik {ik} pending {pending}")
        }
        _ => format!("ik-gap targets {targets} seed {seed} ik {ik}"),
    }
}

/// The samples of the ik-gap study for the targets of `shard` (every arm).
pub fn ik_gap_study_samples(
    targets: usize,
    seed: u64,
    ik: super::Ik,
    pending: usize,
    shard: Shard,
    progress: &dyn Progress,
) -> Result<Vec<IkGapSamples>, ExperimentError> {
    let tbt = TbtOptions {
        ik,
        pending,
        ..TbtOptions::default()
    };
    let mut rows = Vec::new();
    for n in [4usize, 5, 6] {
        let vgt = Chain::new(format!("vgt{n}"), vec![VgtModule::case_study(); n])?;
        rows.push(ik_gap_samples(
            &vgt,
            targets,
            seed,
            shard,
            &tbt,
            super::bench::perturb_planar,
        ));
        progress.tick();
        let rps = Chain::new(format!("rps{n}"), vec![RpsModule::case_study(); n])?;
        rows.push(ik_gap_samples(
            &rps,
            targets,
            seed,
            shard,
            &tbt,
            super::bench::perturb_spatial,
        ));
        progress.tick();
    }
    Ok(rows)
}

/// The ik-gap table as printed by `dahm bench ik-gap`.
pub fn ik_gap_markdown(targets: usize, seed: u64, ik: &str, rows: &[IkGap]) -> String {
    let rows = rows.iter().map(|r| {
        vec![
            format!("{}{}", r.kind, r.modules),
            format!("{:.5}", r.mean_optimum),
            format!("{:.5}", r.mean_tbt),
            format!("{:.5}", r.mean_gap),
            format!("{:.5}", r.p95_gap),
            format!("{:.0}%", r.optimal_fraction * 100.0),
        ]
    });
    format!(
        "The IK ({ik}; 2 x modules iterations from 88...8) against exhaustive search, {targets} targets per arm (seed {seed}); targets are random end-frames moved by up to 1 cm and 0.1 rad\n{}",
        markdown_table(
            &[
                "arm",
                "mean optimum",
                "mean IK",
                "mean gap",
                "p95 gap",
                "IK optimal",
            ],
            rows
        )
    )
}
