//! Argument definitions (clap derive). `--help` on every command documents every flag.

use std::path::{Path, PathBuf};

use clap::{Args, Parser, Subcommand, ValueEnum};

/// dahm: motion planner and digital twin for discretely actuated hyper-redundant
/// (binary) manipulators. Without a command, runs the default demo.
#[derive(Debug, Parser)]
#[command(name = "dahm", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Forward kinematics: every module's top frame in the base frame.
    Fk(FkArgs),
    /// Generate or check URDF models.
    #[command(subcommand)]
    Model(ModelCommand),
    /// Run the default demo (also what `dahm` alone does).
    Demo(DemoArgs),
    /// Cross-checks of the approximations against exact geometry.
    #[command(subcommand)]
    Check(CheckCommand),
    /// Plan one motion: from a start configuration along the straight trajectory to a
    /// target (the end-frame of a target configuration).
    Plan(PlanArgs),
    /// The paper's experiments: Table I, Fig. 8, Fig. 9, and the two-by-two optimality gap.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// The rapier3d digital twin of the pneumatic prototype.
    #[command(subcommand)]
    Twin(TwinCommand),
    /// Scenario files: print the schema, validate a file.
    #[command(subcommand)]
    Scenario(ScenarioCommand),
    /// Run scenarios: plan, simulate, audit, write recording/plots/JSON, check [expect].
    Run(RunArgs),
    /// Merge the parts of a study run with --shard K/N (every shard exactly once, one
    /// dahm version, one set of settings) into the result an unsharded run writes.
    Merge(MergeArgs),
}

#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Part files written by `--shard K/N --json PART` (any order).
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    /// Where to write the merged result.
    #[arg(long)]
    pub json: PathBuf,
}

#[derive(Debug, Subcommand)]
pub enum ScenarioCommand {
    /// Print the JSON schema of scenario files.
    Schema,
    /// Validate a scenario without running it.
    Check {
        /// Scenario file (TOML).
        file: PathBuf,
    },
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario files (TOML).
    #[arg(required = true)]
    pub scenarios: Vec<PathBuf>,
    /// Folder for JSON results and plots.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    #[command(flatten)]
    pub record: RecordArgs,
    /// Run work estimated beyond 24 h of one core instead of refusing it.
    #[arg(long)]
    pub no_budget: bool,
}

/// The twin's model and parameter files.
#[derive(Debug, Clone, Args)]
pub struct TwinModelArgs {
    /// URDF of a 3-RPS arm with <dahm:cylinder> declarations.
    #[arg(long, default_value = "models/prototype.urdf")]
    pub model: PathBuf,
    /// Pneumatic parameters (default: <model>.pneumatics.toml beside the URDF).
    #[arg(long)]
    pub pneumatics: Option<PathBuf>,
    /// Calibrated flow settings (default: <model>.calibration.toml beside the URDF;
    /// the uncalibrated defaults are used when it does not exist).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    #[command(flatten)]
    pub solver: TwinSolverArgs,
    /// Run even when the estimated work exceeds the budget of 24 h of one core (the
    /// estimate is printed whenever it exceeds a minute).
    #[arg(long)]
    pub no_budget: bool,
}

/// `value` seconds within [`at_least`, `at_most`] (0 excluded), or bad input naming `flag`.
pub fn seconds_in(
    flag: &str,
    value: f64,
    above: f64,
    at_most: f64,
) -> Result<f64, crate::cli::Failure> {
    if value.is_finite() && value > above && value <= at_most {
        Ok(value)
    } else {
        Err(crate::cli::Failure::bad(format!(
            "{flag}: expected above {above} and at most {at_most} s, found {}",
            crate::diagnostics::Number(value)
        )))
    }
}

/// The twin's engine and its solver settings (`dahm bench twin` measures both engines).
/// The flags override the engine's own defaults.
#[derive(Debug, Clone, Default, Args)]
pub struct TwinSolverArgs {
    /// What integrates the arm: reduced (the default: the cylinder lengths as coordinates,
    /// closures exact, every impulse problem solved to convergence; the rapier model solved
    /// to convergence in f64 is within 0.43 points of stroke and 2 ms of it) or rapier
    /// (rapier3d's impulse-joint world, the cross-check; at its default 32 x 1 solver
    /// iterations within 3 points of stroke and 35 ms of the converged model, medians 0.6
    /// points and 7 ms); see docs/twin-fidelity.md [default: reduced]
    #[arg(long)]
    pub engine: Option<crate::twin::Engine>,
    /// Substeps per 1 ms step, 1..1024: rapier's solver iterations, or the reduced
    /// engine's substeps [default: 32 for rapier, 1 for reduced]
    #[arg(long)]
    pub solver_iterations: Option<usize>,
    /// Rapier: PGS iterations inside each solver iteration, 1..64 [default: 1]
    #[arg(long)]
    pub pgs_iterations: Option<usize>,
    /// Rapier: stabilization iterations inside each solver iteration, 0..16 [default: 1]
    #[arg(long)]
    pub stabilization_iterations: Option<usize>,
    /// Rapier: warm-start the joint impulses from the previous step: true or false
    /// [default: false]
    #[arg(long)]
    pub warmstart_joints: Option<bool>,
    /// Gravity along -z, 0..=100 m/s^2 (0: a counterbalanced arm, the cylinders' timing
    /// alone) [default: 9.81]
    #[arg(long)]
    pub gravity_m_per_s2: Option<f64>,
}

impl TwinSolverArgs {
    /// The validated settings, or a one-line error naming the flag.
    pub fn settings(&self) -> Result<crate::twin::TwinSettings, crate::cli::Failure> {
        let engine = self.engine.unwrap_or_default();
        let mut s = crate::twin::TwinSettings::of(engine);
        if engine == crate::twin::Engine::Reduced {
            let rapier_only = [
                ("--pgs-iterations", self.pgs_iterations.is_some()),
                (
                    "--stabilization-iterations",
                    self.stabilization_iterations.is_some(),
                ),
                ("--warmstart-joints", self.warmstart_joints.is_some()),
            ];
            if let Some((flag, _)) = rapier_only.iter().find(|(_, given)| *given) {
                return Err(crate::cli::Failure::bad(format!(
                    "{flag}: a rapier solver setting; expected --engine rapier with it"
                )));
            }
        }
        s.solver_iterations = self.solver_iterations.unwrap_or(s.solver_iterations);
        s.pgs_iterations = self.pgs_iterations.unwrap_or(s.pgs_iterations);
        s.stabilization_iterations = self
            .stabilization_iterations
            .unwrap_or(s.stabilization_iterations);
        s.warmstart_joints = self.warmstart_joints.unwrap_or(s.warmstart_joints);
        if let Some(g) = self.gravity_m_per_s2 {
            if !(g.is_finite() && (0.0..=100.0).contains(&g)) {
                return Err(crate::cli::Failure::bad(format!(
                    "--gravity-m-per-s2: expected 0 to 100 m/s^2, found {}",
                    crate::diagnostics::Number(g)
                )));
            }
            s.gravity_m_per_s2 = g;
        }
        s.validate().map_err(crate::cli::Failure::bad)?;
        Ok(s)
    }
}

#[derive(Debug, Subcommand)]
pub enum TwinCommand {
    /// Adjust every port's meter-out valve once on 111 -> 888 and 888 -> 111 for one
    /// common stroke time, and save the settings.
    Calibrate(TwinCalibrateArgs),
    /// Simulate one configuration change: cylinder lengths beside the constant-speed ideal.
    Transition(TwinTransitionArgs),
    /// Settle every configuration (or a sample) and compare the pose with forward kinematics.
    Static(TwinStaticArgs),
    /// Plan the straight end-frame line between two configurations' end-frame origins
    /// (obstacle-free, RFC) and execute it in the twin: errors I and II under the
    /// constant-speed assumption beside the twin's (Figs. 14-15).
    Trace(TwinTraceArgs),
    /// Replay a plan with the obstacles as colliders: contacts, maximum penetration, and
    /// the changes where the twin touches an obstacle that the grid check called free.
    Audit(TwinAuditArgs),
    /// Execute a plan (`dahm plan --json`) in the twin: errors I and II on the executed
    /// path beside the constant-speed ones, how far the module frames leave the
    /// constant-speed motion, the executed duration, and whether the motion collides.
    Execute(TwinExecuteArgs),
    /// A valve schedule for a change: when each valve switches (one offset per valve after
    /// the command), found with the twin so that the moving cylinders keep together; the
    /// spread (largest difference of stroke fraction between two moving cylinders at one
    /// instant) with and without it. With --compare N instead of --from/--to: the 3 named
    /// and N random changes `dahm bench twin` compares, and their median spreads.
    Schedule(TwinScheduleArgs),
    /// Fit a timing model from the twin (each commanded cylinder's start delay and
    /// arrival as quadratics in its load ratios, per direction) on random changes, and
    /// measure it on others: how far its predicted lengths are from the twin's.
    Timing(TwinTimingArgs),
    /// Can the cylinders hold the arm? The axial force each cylinder needs to hold the
    /// arm at rest in random configurations, against what the supply pressure gives it.
    Hold(TwinHoldArgs),
}

#[derive(Debug, Args)]
pub struct TwinExecuteArgs {
    #[command(flatten)]
    pub files: TwinModelArgs,
    /// A plan as written by `dahm plan --json` for the same model.
    #[arg(long)]
    pub plan: PathBuf,
    /// Obstacles the executed motion is checked against (exactly, at every step; they
    /// are not colliders): `none`, `crosses` or a TOML box list.
    #[arg(long, default_value = "none")]
    pub obstacles: String,
    /// Grid cells per axis that place the crosses (default: 4 x modules, as `dahm plan`).
    #[arg(long)]
    pub cells: Option<usize>,
    #[command(flatten)]
    pub commanding: CommandingArgs,
    /// Valve timing: none (every valve of a change switches at its command, as the
    /// planner assumes), twin (each change's valve schedule: the plan file's
    /// `valve_offsets_ms` when it has them, else searched with the twin as `dahm twin
    /// schedule` does, and cached) or brake (each change's brake windows, the valves
    /// commanded back to the change's start before their cylinders' ends: the plan file's
    /// `valve_brakes_ms` when it has them, else searched change by change as `dahm twin
    /// transition --brake-search` does, on the plan grid, and cached) or track (every
    /// moving cylinder's valve switched at each step to follow a slow smoothstep of its
    /// stroke: closed loop, on a rig it needs the cylinders' positions; with
    /// --on-arrival).
    #[arg(long, default_value = "none", value_parser = ["none", "twin", "brake", "track"])]
    pub schedule: String,
    /// With --schedule track: the reference's duration, above 0 and at most 60 s
    /// [default: 5].
    #[arg(long)]
    pub track_s: Option<f64>,
    /// With --schedule twin: at most this many runs of a change per search, 10..=100000.
    #[arg(long, default_value_t = 2000)]
    pub schedule_evaluations: usize,
    #[command(flatten)]
    pub cache: ScheduleCacheArgs,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub record: RecordArgs,
}

/// When a plan's next configuration is commanded (`twin::execution::Commanding`).
#[derive(Debug, Clone, Copy, Args)]
pub struct CommandingArgs {
    /// Command the next configuration once every cylinder has arrived and held for
    /// 0.25 s (at most --arrival-timeout-s a change) instead of at a fixed period.
    #[arg(long)]
    pub on_arrival: bool,
    /// With --on-arrival: the longest a change may take before the next is commanded
    /// anyway, above 0 and at most 600 s [default: 5 stroke times; 15 with `bench
    /// dynamics --collision dynamic`, whose twin verdicts wait as long for a change to
    /// settle].
    #[arg(long)]
    pub arrival_timeout_s: Option<f64>,
    /// With --on-arrival: how close to its end every cylinder must be, a fraction of the
    /// stroke, above 0 and at most 0.5 [default: 0.02; 0.002 with `bench dynamics
    /// --collision dynamic`].
    #[arg(long)]
    pub arrival_tolerance: Option<f64>,
    /// Settle time added to the stroke time to make the fixed period, 0..=60 s.
    #[arg(long, default_value_t = 0.5)]
    pub settle_s: f64,
}

impl CommandingArgs {
    /// The commanding for the calibration's `stroke_time_s`, or a one-line error naming
    /// `--settle-s`.
    pub fn commanding(
        &self,
        stroke_time_s: f64,
    ) -> Result<crate::twin::execution::Commanding, crate::cli::Failure> {
        use crate::twin::execution::Commanding;
        if self.settle_s != 0.0 {
            seconds_in("--settle-s", self.settle_s, 0.0, 60.0)?;
        }
        let timeout_s = match self.arrival_timeout_s {
            Some(t) => seconds_in("--arrival-timeout-s", t, 0.0, 600.0)?,
            None => crate::twin::checker::DEFAULT_TIMEOUT_STROKES * stroke_time_s,
        };
        Ok(if self.on_arrival {
            Commanding::Arrival {
                stroke_time_s,
                timeout_s,
                tolerance: match self.arrival_tolerance {
                    Some(t) if t.is_finite() && t > 0.0 && t <= 0.5 => t,
                    Some(t) => {
                        return Err(crate::cli::Failure::bad(format!(
                            "--arrival-tolerance: expected a fraction of the stroke above 0 and at most 0.5, found {}",
                            crate::diagnostics::Number(t)
                        )));
                    }
                    None => crate::twin::replay::MOTION_THRESHOLD,
                },
            }
        } else {
            Commanding::Period {
                stroke_time_s,
                settle_s: self.settle_s,
            }
        })
    }
}

/// Where valve schedules are kept between runs.
#[derive(Debug, Clone, Args)]
pub struct ScheduleCacheArgs {
    /// Search every schedule again instead of reading those found before (kept in
    /// $DAHM_CACHE_DIR, else $XDG_CACHE_HOME/dahm, else ~/.cache/dahm; one file per arm,
    /// calibration, settings, search and change).
    #[arg(long)]
    pub no_cache: bool,
}

#[derive(Debug, Args)]
pub struct TwinScheduleArgs {
    #[command(flatten)]
    pub files: TwinModelArgs,
    /// Start configuration (with --to).
    #[arg(long, requires = "to", conflicts_with_all = ["compare", "plan"])]
    pub from: Option<String>,
    /// Commanded configuration (with --from).
    #[arg(long, requires = "from")]
    pub to: Option<String>,
    /// Instead of one change: 111 -> 888, 888 -> 111, 333 -> 666 (on the arm's module
    /// count) and this many random changes of seed 1, as `dahm bench twin --compare`
    /// draws them, 0..=1000.
    #[arg(long, conflicts_with = "plan")]
    pub compare: Option<usize>,
    /// Instead of one change: every change of a plan file (`dahm plan --json`), written
    /// with its schedules (field `valve_offsets_ms`) to --output, for `dahm twin execute
    /// --schedule twin` or a rig's valves.
    #[arg(long, requires = "output")]
    pub plan: Option<PathBuf>,
    /// Where --plan's scheduled plan goes.
    #[arg(long, short = 'o', requires = "plan")]
    pub output: Option<PathBuf>,
    /// With --plan: brake windows instead of switching offsets (field `valve_brakes_ms`,
    /// for `dahm twin execute --schedule brake`): every change searched as `dahm twin
    /// transition --brake-search` does, on the plan grid (24 braked runs of at most 8 s).
    #[arg(long, requires = "plan")]
    pub brake: bool,
    #[command(flatten)]
    pub cache: ScheduleCacheArgs,
    /// No valve switches later than this after the change's command, 1..=5000 ms.
    #[arg(long, default_value_t = 400.0)]
    pub max_offset_ms: f64,
    /// At most this many runs of the change per search, 10..=100000.
    #[arg(long, default_value_t = 2000)]
    pub max_evaluations: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct TwinTimingArgs {
    #[command(flatten)]
    pub files: TwinModelArgs,
    /// Random changes the model is fitted on (seed --seed), 10..=100000.
    #[arg(long, default_value_t = 200)]
    pub fit: usize,
    /// Other random changes its error bound is set on (seed --seed + 2), 1..=100000.
    #[arg(long, default_value_t = 100)]
    pub calibrate: usize,
    /// Other random changes the bound is checked on (seed --seed + 1), 1..=100000.
    #[arg(long, default_value_t = 100)]
    pub test: usize,
    /// Seed of the fitted changes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write the fitted model and its errors as JSON to this file.
    #[arg(long, short = 'o')]
    pub output: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct TwinHoldArgs {
    #[command(flatten)]
    pub files: TwinModelArgs,
    /// Random configurations (seed 1), 1..=100000.
    #[arg(long, default_value_t = 1000)]
    pub configurations: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct TwinAuditArgs {
    #[command(flatten)]
    pub files: TwinModelArgs,
    /// A plan as written by `dahm plan --json` (its "sequence" of codes is replayed).
    #[arg(long)]
    pub plan: PathBuf,
    /// Obstacles: `none` or a TOML box list (crosses need the 20-module grid).
    #[arg(long, default_value = "none")]
    pub obstacles: String,
    /// Grid cells per axis of the constant-speed check (default: 4 x modules, at most 256 in 3D and 1024 in 2D).
    #[arg(long)]
    pub cells: Option<usize>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub record: RecordArgs,
}

#[derive(Debug, Args)]
pub struct TwinTraceArgs {
    #[command(flatten)]
    pub files: TwinModelArgs,
    /// Start configuration (its end-frame origin starts the line).
    #[arg(long, default_value = "383")]
    pub from: String,
    /// Configuration whose end-frame origin ends the line.
    #[arg(long, default_value = "686")]
    pub to: String,
    /// Numbers of precision frames to solve for, comma-separated (each 2..=1000).
    #[arg(long, value_delimiter = ',', default_value = "2,3,5")]
    pub precision_frames: Vec<usize>,
    /// Ramp, 1..=1000 (1 lets a 3-module arm reach 3 changeable modules; the paper's
    /// loop with 2 would stop at 2).
    #[arg(long, default_value_t = 1)]
    pub ramp: usize,
    /// Allowable error (the paper's epsilon), 0..=1000 m (position only: the line is of
    /// origins). `--epsilon` is kept as an alias.
    #[arg(long, alias = "epsilon", default_value_t = 0.002)]
    pub allowable_error: f64,
    /// Seed of the planner.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Write the Fig. 15 plot (errors I and II vs precision frames) as SVG.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    #[command(flatten)]
    pub record: RecordArgs,
}

#[derive(Debug, Args)]
pub struct TwinCalibrateArgs {
    #[command(flatten)]
    pub files: TwinModelArgs,
    /// The common stroke time, s (above 0.05, at most 30).
    #[arg(long, default_value_t = 1.0)]
    pub stroke_time_s: f64,
    /// Calibration iterations, 1..=100.
    #[arg(long, default_value_t = 5)]
    pub iterations: usize,
    /// Where to save the settings (default: the calibration path).
    #[arg(long, short)]
    pub output: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct TwinTransitionArgs {
    #[command(flatten)]
    pub files: TwinModelArgs,
    /// Start configuration.
    #[arg(long)]
    pub from: String,
    /// Commanded configuration.
    #[arg(long)]
    pub to: String,
    /// Simulated time, s: above 0.01, at most 600 (default: 2.5 x the calibrated stroke
    /// time).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Print JSON: cylinders[{module, cylinder, max_dev, rms_dev, start_delay_s, arrival_s}].
    #[arg(long)]
    pub json: bool,
    /// Include the time series in the JSON.
    #[arg(long)]
    pub series: bool,
    /// Write the Fig. 13 plot (9 panels) as SVG.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Also run the change K - 1 more times with gravity raised by 1, 2, ... parts per
    /// million (2..=64 runs in all, on every core) and print each cylinder's spread of max
    /// deviation and start delay: how much of each figure survives changes no measurement
    /// could see (the plot and the recording show the nominal run).
    #[arg(long, value_name = "K")]
    pub ensemble: Option<usize>,
    /// Brake: every valve commanded back to --from from ON to OFF seconds after the
    /// command (0 <= ON < OFF <= the duration), then to --to again, so that the
    /// cylinders' own air slows them before their ends.
    #[arg(long, value_name = "ON,OFF")]
    pub brake_s: Option<String>,
    /// Also search brake windows for the change (onsets 0.5-0.95 x the unbraked run's
    /// arrivals, lengths 0.25-1.5 s; one window for every valve at the latest arrival's
    /// fraction, and one per valve at its own cylinder's: 80 runs of at most the duration,
    /// each ended once settled, on every core) and print the unbraked run beside the one
    /// that leaves the path least among those that settle. Give a --duration-s long
    /// enough to settle in.
    #[arg(long)]
    pub brake_search: bool,
    #[command(flatten)]
    pub record: RecordArgs,
}

#[derive(Debug, Args)]
pub struct TwinStaticArgs {
    #[command(flatten)]
    pub files: TwinModelArgs,
    /// Every one of the 8^n codes (default: every 16th).
    #[arg(long)]
    pub all: bool,
    /// Settling time per code, s (above 0, at most 60).
    #[arg(long, default_value_t = 0.5)]
    pub settle_s: f64,
    /// Worker threads, one twin state per code, 1..=256 (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write the result (per code: frame error, angle, closure drift) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Settle only shard K of N (every N-th code from the K-th) and write a part for
    /// `dahm merge` to --json (required with it).
    #[arg(long, value_name = "K/N", requires = "json")]
    pub shard: Option<crate::shard::Shard>,
}

/// Where a run's recording goes (one sink per run).
#[derive(Debug, Clone, Default, Args)]
pub struct RecordArgs {
    /// Save the rerun recording to this .rrd file (default: recordings/<run>.rrd).
    #[arg(long, value_name = "FILE.rrd")]
    pub save: Option<PathBuf>,
    /// Stream to a rerun viewer spawned from PATH instead of saving.
    #[arg(long, conflicts_with_all = ["save", "connect", "no_record"])]
    pub spawn: bool,
    /// Stream to a running rerun viewer over gRPC (default URL if none given).
    #[arg(long, value_name = "URL", num_args = 0..=1, conflicts_with_all = ["save", "no_record"])]
    pub connect: Option<Option<String>>,
    /// Record nothing.
    #[arg(long, conflicts_with = "save")]
    pub no_record: bool,
}

impl RecordArgs {
    /// Options with `default_file` when no sink was chosen.
    pub fn options(&self, default_file: &str) -> crate::telemetry::RecordOptions {
        crate::telemetry::RecordOptions {
            save: Some(
                self.save
                    .clone()
                    .unwrap_or_else(|| PathBuf::from(default_file)),
            ),
            spawn: self.spawn,
            connect: self.connect.clone(),
            no_record: self.no_record,
        }
    }
}

/// The one source of every planner flag's default (and of the scenario keys'):
/// [`crate::planner::PlannerOptions::default`].
fn planner_default() -> crate::planner::PlannerOptions {
    crate::planner::PlannerOptions::default()
}

/// Planner settings shared by `plan` and the benchmarks.
#[derive(Debug, Clone, Args)]
pub struct PlannerArgs {
    /// Number of precision frames, both ends included, 2..=1000.
    #[arg(long, default_value_t = planner_default().precision_frames)]
    pub precision_frames: usize,
    /// Increment of the changeable-module count per sub-sub-problem, 1..=1000.
    #[arg(long, default_value_t = planner_default().ramp)]
    pub ramp: usize,
    /// Allowable error (the paper's epsilon) in the frame metric (m + w_rot rad),
    /// 0..=1000. `--epsilon` is kept as an alias.
    #[arg(long, alias = "epsilon", default_value_t = planner_default().allowable_error)]
    pub allowable_error: f64,
    /// Weight of the angle in the frame distance, 0..=1000 m/rad.
    #[arg(long, default_value_t = planner_default().tbt.w_rot_m_per_rad)]
    pub w_rot: f64,
    /// Collision weight W of the costs E = D + W C and F = D + W C, 0..=1000.
    #[arg(long, default_value_t = planner_default().collision_weight)]
    pub collision_weight: f64,
    /// Two-by-two iterations per changeable module, 1..=1000.
    #[arg(long, default_value_t = planner_default().tbt.iterations_per_module)]
    pub tbt_iterations: usize,
    /// Inverse kinematics: tables (suffix tables, the default) | tbt (the paper's
    /// two-by-two) | multi (K modules a step, Motahari 2024; K from --pending).
    #[arg(long, default_value_t = planner_default().tbt.ik)]
    pub ik: crate::planner::Ik,
    /// Modules searched together per step by --ik multi, 2..=4 (2 is two-by-two).
    #[arg(long, default_value_t = planner_default().tbt.pending)]
    pub pending: usize,
    /// Passes of the ramp per sub-problem, 1..=100 (1 = the paper; more restart the ramp from the
    /// improved configuration while a pass gets closer). Default: 1 with --ik tbt, 3 with
    /// --ik tables.
    #[arg(long)]
    pub passes: Option<usize>,
    /// Extra RFC attempts (two-by-two from a random configuration) when an attempt finds
    /// no closer collision-free change, 0..=100; 0 = the paper's single attempt.
    #[arg(long, default_value_t = planner_default().rfc_restarts)]
    pub rfc_restarts: usize,
    /// Make every commanded change through via configurations, 0..=4 levels (0, the
    /// default: none): each change split at the configuration whose larger frame
    /// displacement from its two ends is least, when that shrinks it to 0.9 of the whole
    /// or less and both halves are collision-free (2 levels: up to 3 vias a change). The
    /// configurations the sub-problems reach stay as planned; the arm's executed motion
    /// leaves its planned path less (README, "Plans chosen for their dynamics").
    #[arg(long, default_value_t = planner_default().via_levels)]
    pub via_levels: usize,
    /// Do not search every pair of modules above the IK tables once more when a
    /// sub-problem ends outside the allowable error (the polish is on by default for RFC
    /// with --ik tables; the other IKs and the GA baseline never polish).
    #[arg(long)]
    pub no_polish: bool,
    /// Collision checker used by the planner: certified (the default: never misses a
    /// collision) | exact (the certified grid, its collisions confirmed by the exact
    /// checker: never misses one and refuses none the exact audit passes) | paper (the
    /// paper's grid sweep, which can miss one between its samples) | dynamic (`bench
    /// dynamics` only: every change of the plan also judged by the twin's own motion).
    #[arg(long, default_value_t = PlannerCollision::default())]
    pub collision: PlannerCollision,
    /// Grid cells per axis (default: 4 x modules, the paper's choice, at most 256 in 3D and 1024 in 2D).
    #[arg(long)]
    pub cells: Option<usize>,
}

/// `--collision`: one of the grid checkers' modes, or `dynamic`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlannerCollision {
    Paper,
    #[default]
    Certified,
    Exact,
    /// Changes judged by the twin (`twin::checker`), the search by `exact`.
    Dynamic,
}

crate::named_choices!(PlannerCollision, "certified, exact, paper or dynamic", {
    PlannerCollision::Paper => "paper",
    PlannerCollision::Certified => "certified",
    PlannerCollision::Exact => "exact",
    PlannerCollision::Dynamic => "dynamic",
});

impl PlannerCollision {
    /// The grid checker's mode the planner searches with (`dynamic` searches with
    /// `exact`).
    pub fn search_mode(self) -> crate::collision::CheckMode {
        use crate::collision::CheckMode;
        match self {
            PlannerCollision::Paper => CheckMode::Paper,
            PlannerCollision::Certified => CheckMode::Certified,
            PlannerCollision::Exact | PlannerCollision::Dynamic => CheckMode::Exact,
        }
    }

    /// The mode, or a one-line error where the twin cannot judge changes.
    pub fn grid_mode(self) -> Result<crate::collision::CheckMode, crate::cli::Failure> {
        if self == PlannerCollision::Dynamic {
            return Err(crate::cli::Failure::bad(
                "--collision dynamic: only `dahm bench dynamics` judges changes by the twin; expected certified, exact or paper here",
            ));
        }
        Ok(self.search_mode())
    }
}

impl PlannerArgs {
    /// The validated planner options, or a one-line error naming the flag.
    pub fn options(&self) -> Result<crate::planner::ValidOptions, crate::cli::Failure> {
        crate::planner::PlannerOptions {
            precision_frames: self.precision_frames,
            ramp: self.ramp,
            allowable_error: self.allowable_error,
            collision_weight: self.collision_weight,
            tbt: crate::planner::TbtOptions {
                iterations_per_module: self.tbt_iterations,
                w_rot_m_per_rad: self.w_rot,
                ik: self.ik,
                pending: self.pending,
            },
            passes: self.passes.unwrap_or(self.ik.default_passes()),
            rfc_restarts: self.rfc_restarts,
            polish: !self.no_polish,
            via_levels: self.via_levels,
            ..crate::planner::PlannerOptions::default()
        }
        .validated()
        .map_err(|e| crate::cli::Failure::bad(e.with_name(e.field.flag())))
    }
}

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// URDF model file.
    #[arg(long)]
    pub model: PathBuf,
    /// Obstacles: `crosses`, `none` or a TOML box list.
    #[arg(long, default_value = "crosses")]
    pub obstacles: String,
    /// Start configuration (default: all extended, 88...8).
    #[arg(long)]
    pub start: Option<String>,
    /// Target configuration: the trajectory ends at its end-frame.
    #[arg(long)]
    pub target: String,
    /// Planner: rfc | ga.
    #[arg(long, default_value = "rfc")]
    pub method: crate::planner::Method,
    /// Seed of the planner's random choices.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub planner: PlannerArgs,
    #[command(flatten)]
    pub record: RecordArgs,
    /// Print the plan as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Table I: 2D/3D x crosses/free x RFC/GA on the same random real problems.
    Table1(Table1Args),
    /// Fig. 8: error II and time against the number of precision frames (crosses).
    Fig8(FigArgs),
    /// Fig. 9: error and time against the ramp (crosses).
    Fig9(FigArgs),
    /// Two-by-two's error over the exhaustive optimum for 4-, 5- and 6-module arms.
    IkGap(IkGapArgs),
    /// The inverse kinematics side by side on the 20-module case-study arms (tables,
    /// two-by-two, the multi-module search): error and CPU time per solve in one run.
    IkCompare(IkCompareArgs),
    /// The twin's real-time factor at 1 kHz on one core (a 2.5 s 333 -> 666 run) and its
    /// static fidelity, for the solver settings of the flags or a sweep of them.
    Twin(BenchTwinArgs),
    /// The twin's cost per 1 ms step against the number of modules, both engines in one
    /// run: the prototype's module (its pneumatics, uncalibrated) stacked n high.
    TwinScaling(BenchTwinScalingArgs),
    /// Table I under dynamics: the 3D problems (crosses, obstacle-free and boxes scattered
    /// from the seed) planned by RFC and GA on the twin's arm and each plan executed in
    /// its twin.
    Dynamics(Box<BenchDynamicsArgs>),
}

#[derive(Debug, Args)]
pub struct BenchDynamicsArgs {
    /// URDF of the 3-RPS arm the problems are planned on and executed by (20 modules).
    #[arg(long, default_value = "models/rps20_pneumatic.urdf")]
    pub model: PathBuf,
    /// Pneumatic parameters (default: <model>.pneumatics.toml beside the URDF).
    #[arg(long)]
    pub pneumatics: Option<PathBuf>,
    /// Calibrated flow settings (default: <model>.calibration.toml beside the URDF).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    #[command(flatten)]
    pub solver: TwinSolverArgs,
    /// Run even when the estimated work exceeds the budget of 24 h of one core.
    #[arg(long)]
    pub no_budget: bool,
    /// Random real problems per case, 1..=100000.
    #[arg(long, default_value_t = 100)]
    pub problems: usize,
    /// Seed of the problem sets (shared by RFC and GA, as in `bench table1`).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub commanding: CommandingArgs,
    /// When an executed plan collides, refuse the change in which it first collided and
    /// plan the problem again, up to this many times, 0..=100 (0: every plan executed as
    /// first planned). A plan is then called collision-free only as its execution is.
    #[arg(long, default_value_t = 0)]
    pub repairs: usize,
    /// With --collision dynamic: the clearance the twin's colliders must keep from every
    /// obstacle during a change, 0..=0.1 m.
    #[arg(long, default_value_t = crate::twin::checker::DEFAULT_MARGIN_M)]
    pub dynamic_margin_m: f64,
    /// With --collision dynamic: re-plans after the twin refused some of a plan's
    /// changes, 0..=1000, before the plan is reported as not collision-free.
    #[arg(long, default_value_t = 20)]
    pub dynamic_rounds: usize,
    /// Valve timing: none (every valve of a change switches at its command, as the
    /// planner assumes), twin (each change's valve schedule, searched with the twin as
    /// `dahm twin schedule` does and cached) or brake (each change's brake windows, as
    /// `dahm twin transition --brake-search` finds them on the plan grid, and cached), in
    /// the executions and in the dynamic checker's runs alike, or track (every moving
    /// cylinder's valve switched at each step to follow a slow smoothstep of its stroke:
    /// closed loop; with --on-arrival, in the executions and the dynamic checker's runs).
    #[arg(long, default_value = "none", value_parser = ["none", "twin", "brake", "track"])]
    pub schedule: String,
    /// With --schedule track: the reference's duration, above 0 and at most 60 s
    /// [default: 5].
    #[arg(long)]
    pub track_s: Option<f64>,
    /// With --schedule twin: at most this many runs of a change per search, 2..=100000.
    /// The default 2 is the unscheduled run and the offsets that line up its cylinders'
    /// half-stroke crossings (a 20-module run costs about 0.3 s of CPU, and a plan has
    /// about 60 changes); more runs continue with the pattern search.
    #[arg(long, default_value_t = 2)]
    pub schedule_evaluations: usize,
    #[command(flatten)]
    pub cache: ScheduleCacheArgs,
    /// Also plan every problem by RFC with this weight (above 0, at most 1000) on each
    /// candidate change's deviation from its constant-speed path, added to the
    /// sub-sub-problem's score (distance + weight x deviation), beside the unweighted
    /// plans. RFC then makes all 1 + --rfc-restarts attempts of every sub-sub-problem and
    /// keeps the best scored of those that get closer.
    #[arg(long)]
    pub dynamics_weight: Option<f64>,
    /// How the deviation is found: twin (each change run in the twin from rest, cached),
    /// timing (predicted by the timing model of --timing) or displacement (the frames'
    /// root-sum-square displacement times a gain fitted on 32 random changes run in the
    /// twin and tested on 32 others; weighed by the IK on every combination it tries,
    /// which is then two-by-two with the penalty instead of the suffix tables).
    #[arg(long, default_value = "twin", value_parser = ["twin", "timing", "displacement"])]
    pub dynamics_cost: String,
    /// With --dynamics-weight: the weighted plans' --via-levels, 0..=4 (the other plans
    /// keep --via-levels): every change made through via configurations, each level
    /// splitting a change at the configuration whose larger frame displacement from its
    /// two ends is least, when that shrinks it to 0.9 of the whole or less and both
    /// halves are collision-free.
    #[arg(long, value_name = "LEVELS")]
    pub dynamics_via: Option<usize>,
    /// A timing model written by `dahm twin timing -o FILE.json` for this arm and
    /// settings (with --dynamics-cost timing).
    #[arg(long, value_name = "FILE.json")]
    pub timing: Option<PathBuf>,
    /// Worker threads, 1..=256 (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write the per-plan results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Plot every plan's largest module-frame deviation (SVG).
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Write the 3d_scatter case's boxes (drawn from --seed) as a box list, for `dahm
    /// plan --obstacles` / `dahm twin execute --obstacles`.
    #[arg(long, value_name = "FILE.toml")]
    pub write_scatter: Option<PathBuf>,
    /// Plan and execute only shard K of N of every case's problems and write a part for
    /// `dahm merge` to --json (required with it).
    #[arg(long, value_name = "K/N", requires = "json")]
    pub shard: Option<crate::shard::Shard>,
    /// Plan nothing: print the table of a study written by --json (or merged by `dahm
    /// merge`) and write its --plot.
    #[arg(long, value_name = "STUDY.json", conflicts_with_all = ["json", "shard"])]
    pub replot: Option<PathBuf>,
    /// With --replot and --plot: a second study of the same plans (say, with another
    /// --schedule); the plot is then each plan's largest distance from the constant-speed
    /// path in both, plan by plan, and the table is printed for both.
    #[arg(long, value_name = "STUDY.json", requires_all = ["replot", "plot"])]
    pub versus: Option<PathBuf>,
    #[command(flatten)]
    pub planner: PlannerArgs,
}

#[derive(Debug, Args)]
pub struct BenchTwinScalingArgs {
    #[command(flatten)]
    pub files: TwinModelArgs,
    /// Module counts, comma-separated, each 1..=200.
    #[arg(long, value_delimiter = ',', default_value = "3,6,10,20,50")]
    pub modules: Vec<usize>,
    /// Simulated seconds of the all-2 -> all-5 transition per arm and engine (default:
    /// 2.5 s up to 10 modules, 0.5 s above), above 0 and at most 60.
    #[arg(long)]
    pub simulated_s: Option<f64>,
    /// Timed runs per arm and engine, 1..=100 (the fastest counts).
    #[arg(long, default_value_t = 1)]
    pub repeats: usize,
    /// Write the results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct BenchTwinArgs {
    #[command(flatten)]
    pub files: TwinModelArgs,
    /// Measure a fixed grid of rapier solver settings (1 x 1 to 16 x 1) instead of the
    /// flags' settings, beside the other engine's defaults.
    #[arg(long)]
    pub sweep: bool,
    /// Random transitions on which the flags' settings are compared with the other
    /// engine's defaults, beside 111 -> 888, 888 -> 111 and 333 -> 666, 0..=1000
    /// [default: 20]
    #[arg(long, default_value_t = 20)]
    pub compare: usize,
    /// Also compare the flags' settings and the other engine's defaults each with the
    /// converged model: the `--converged-engine` at this many solver iterations (rapier)
    /// or substeps (reduced), 8..=1024, on the same transitions. Past 64, rapier needs a
    /// build with `--features f64-physics`: rapier3d's f32 world stops converging there.
    #[arg(long, value_name = "ITERATIONS")]
    pub converged: Option<usize>,
    /// What solves the `--converged` run: rapier (its impulse world, the default;
    /// converged on the prototype at 256 x 16 in f64) or reduced (the reduced engine's own
    /// discretisation refined, for arms where rapier's Gauss-Seidel does not converge in
    /// reach, e.g. 20 modules; docs/twin-fidelity.md).
    #[arg(long, value_name = "ENGINE", default_value_t = crate::twin::Engine::Rapier)]
    pub converged_engine: crate::twin::Engine,
    /// PGS passes per solver iteration of the `--converged` run, 1..=64 (rapier in f64
    /// converges on every compared transition of the prototype at 256 x 16; longer arms
    /// need more, docs/twin-fidelity.md).
    #[arg(long, value_name = "PASSES", default_value_t = 1)]
    pub converged_pgs: usize,
    /// Warm-start the `--converged` run's joint impulses from the previous substep
    /// (rapier's `warmstart_joints`): Gauss-Seidel over a long chain then carries its
    /// impulses across substeps instead of restarting them (docs/twin-fidelity.md).
    #[arg(long)]
    pub converged_warmstart: bool,
    /// Also compare the flags' settings with themselves under gravity changed by this
    /// many parts per million, 1..=10000, on the same transitions: the model's own
    /// response to a change no measurement could see (1 ppm of g is 3 m of height), the
    /// floor under every comparison.
    #[arg(long, value_name = "PPM")]
    pub sensitivity: Option<usize>,
    /// Timed runs per setting, 1..=100 (the fastest counts).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Static fidelity over every k-th of the 8^n codes, 1..=16777216.
    #[arg(long, default_value_t = 16)]
    pub static_stride: usize,
    /// Settle at most K codes per setting, 1..=4096, drawn at random beyond that (said
    /// with the results; default: 1536 module-codes, e.g. 76 codes of a 20-module arm).
    #[arg(long, value_name = "K")]
    pub static_codes: Option<usize>,
    /// Write the results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Measure only shard K of N of the settings and of the compared transitions (every
    /// N-th from the K-th) and write a part for `dahm merge` to --json (required with
    /// it; each part's timings are of the machine that ran it).
    #[arg(long, value_name = "K/N", requires = "json")]
    pub shard: Option<crate::shard::Shard>,
}

#[derive(Debug, Args)]
pub struct Table1Args {
    /// Random real problems per case, 1..=1000000.
    #[arg(long, default_value_t = 100)]
    pub problems: usize,
    /// Run even when the estimated work exceeds the budget of 24 h of one core (the
    /// estimate is printed whenever it exceeds a minute).
    #[arg(long)]
    pub no_budget: bool,
    /// Seed of the problem sets (shared by RFC and GA).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Worker threads, 1..=256 (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write the full results (per problem: start, target, commanded codes) as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Plan only shard K of N (every N-th problem from the K-th, 0-based) and write a
    /// part for `dahm merge` to --json (required with it).
    #[arg(long, value_name = "K/N", requires = "json")]
    pub shard: Option<crate::shard::Shard>,
    /// Audit every commanded change with the exact checker.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub audit: bool,
    #[command(flatten)]
    pub planner: PlannerArgs,
}

#[derive(Debug, Args)]
pub struct FigArgs {
    /// Random real problems per point, 1..=1000000 (default: 10 for fig8, 100 for fig9).
    #[arg(long)]
    pub problems: Option<usize>,
    /// Run even when the estimated work exceeds the budget of 24 h of one core (the
    /// estimate is printed whenever it exceeds a minute).
    #[arg(long)]
    pub no_budget: bool,
    /// Seed of the problem set.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder for the table (JSON) and the SVG plot.
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// Plan only shard K of N of every point's problems and write a part for `dahm
    /// merge` to --json (required with it; nothing goes to --out then).
    #[arg(long, value_name = "K/N", requires = "json")]
    pub shard: Option<crate::shard::Shard>,
    /// Where a shard's part goes.
    #[arg(long, requires = "shard")]
    pub json: Option<PathBuf>,
    /// Worker threads, 1..=256 (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    #[command(flatten)]
    pub planner: PlannerArgs,
}

#[derive(Debug, Args)]
pub struct IkCompareArgs {
    /// Random targets per arm, 1..=100000.
    #[arg(long, default_value_t = 200)]
    pub targets: usize,
    /// Seed of the targets.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Modules a step of the multi-module searches compared, each 2..=4 (e.g. 3,4).
    #[arg(long, value_delimiter = ',', default_value = "3")]
    pub pending: Vec<usize>,
    /// Worker threads (default: all cores; times are per solve on its own thread).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write the results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct IkGapArgs {
    /// Inverse kinematics measured: tables | tbt | multi (with --pending K).
    #[arg(long, default_value_t = planner_default().tbt.ik)]
    pub ik: crate::planner::Ik,
    /// Modules searched together per step by --ik multi, 2..=4.
    #[arg(long, default_value_t = planner_default().tbt.pending)]
    pub pending: usize,
    /// Random targets per arm, 1..=100000.
    #[arg(long, default_value_t = 200)]
    pub targets: usize,
    /// Seed of the targets.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write the results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Solve only shard K of N of every arm's targets (every N-th from the K-th) and write
    /// a part for `dahm merge` to --json (required with it).
    #[arg(long, value_name = "K/N", requires = "json")]
    pub shard: Option<crate::shard::Shard>,
}

#[derive(Debug, Subcommand)]
pub enum CheckCommand {
    /// Judge random changes by the grid checker (paper and certified mode) and the
    /// exact continuous checker; print true/false positives/negatives per mode.
    Collision(CheckCollisionArgs),
}

#[derive(Debug, Args)]
pub struct CheckCollisionArgs {
    /// URDF model file.
    #[arg(long)]
    pub model: PathBuf,
    /// Obstacles: `crosses` (the paper's field), `none`, or a TOML box list
    /// (`[[box]]` tables with centre_m, half_extents_m and optional rpy_rad).
    #[arg(long, default_value = "crosses")]
    pub obstacles: String,
    /// Number of random changes, 1..=1000000 (half fully random, half changing 1-3
    /// modules).
    #[arg(long, default_value_t = 10_000)]
    pub transitions: usize,
    /// Seed of the change generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Grid cells per axis (default: 4 x modules, at most 256 in 3D and 1024 in 2D).
    #[arg(long)]
    pub cells: Option<usize>,
    /// Straight segments per change in paper mode, 1..=64 (the paper: 2).
    #[arg(long, default_value_t = 2)]
    pub steps: usize,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Run even when the estimated work exceeds the budget of 24 h of one core (the
    /// estimate is printed whenever it exceeds a minute).
    #[arg(long)]
    pub no_budget: bool,
}

#[derive(Debug, Args)]
pub struct FkArgs {
    /// URDF model file (e.g. models/vgt20.urdf).
    #[arg(long)]
    pub model: PathBuf,
    /// Configuration code, one digit 1..8 per module, base module first (e.g. 333).
    #[arg(long)]
    pub config: String,
    /// Print JSON: {"model", "config", "frames": [{"module", "position", "rotation"}]}.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Folder for the demo's outputs.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    #[command(flatten)]
    pub record: RecordArgs,
}

/// What `dahm` without a command runs.
impl Default for DemoArgs {
    fn default() -> Self {
        Self {
            out: PathBuf::from("out/demo"),
            record: RecordArgs::default(),
        }
    }
}

#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Write a URDF model of a module stack (the committed models are this output).
    Generate(GenerateArgs),
    /// Load a model, validate it against the spec's conventions and summarise it.
    Check {
        /// URDF model file.
        file: PathBuf,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ModuleKindArg {
    /// Planar VGT modules (2D case study).
    Vgt,
    /// Spatial 3-RPS modules (3D case study, prototype).
    Rps,
}

#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Module kind.
    pub kind: ModuleKindArg,
    /// Number of stacked modules, 1..=1000.
    #[arg(long, default_value_t = 20)]
    pub modules: usize,
    /// Robot name (default: vgt<N> or rps<N>).
    #[arg(long)]
    pub name: Option<String>,
    /// Retracted actuator length, 0.0001..=100 m (node to node).
    #[arg(long, default_value_t = 0.05)]
    pub retracted_m: f64,
    /// Extended actuator length, 0.0001..=100 m (node to node).
    #[arg(long, default_value_t = 0.075)]
    pub extended_m: f64,
    /// VGT: length of the fixed links AB and CD, 0.0001..=100 m.
    #[arg(long, default_value_t = 0.05)]
    pub width_m: f64,
    /// 3-RPS: circumradius a of the base joint triangle, 0.0001..=100 m.
    #[arg(long, default_value_t = 0.05)]
    pub base_radius_m: f64,
    /// 3-RPS: circumradius b of the moving joint triangle, 0.0001..=100 m.
    #[arg(long, default_value_t = 0.05)]
    pub top_radius_m: f64,
    /// Actuator (capsule) radius, 0.0001..=100 m.
    #[arg(long, default_value_t = 0.0025)]
    pub actuator_radius_m: f64,
    /// Thickness of the top link / plate, 0.0001..=100 m.
    #[arg(long, default_value_t = 0.005)]
    pub plate_thickness_m: f64,
    /// 3-RPS: plate radius beyond the joint circle, 0..=100 m.
    #[arg(long, default_value_t = 0.0)]
    pub plate_margin_m: f64,
    /// 3-RPS: pneumatic cylinder bore, 0.0001..=100 m (declares `<dahm:cylinder>` on every leg).
    #[arg(long)]
    pub bore_m: Option<f64>,
    /// Pneumatic cylinder piston-rod diameter, 0.0001..=100 m (with --bore-m).
    #[arg(long, default_value_t = 0.008)]
    pub rod_m: f64,
    /// Output file (default: stdout).
    #[arg(long, short)]
    pub output: Option<PathBuf>,
}

/// An output the command was asked to write: a file, or a folder it writes files into.
#[derive(Debug, Clone, PartialEq)]
pub enum Output<'a> {
    File(&'static str, &'a Path),
    Folder(&'static str, &'a Path),
}

impl Cli {
    /// Every output path named on the command line, with its flag, so that each can be
    /// checked before the work starts.
    pub fn outputs(&self) -> Vec<Output<'_>> {
        use Output::{File, Folder};
        fn file<'a>(out: &mut Vec<Output<'a>>, flag: &'static str, p: &'a Option<PathBuf>) {
            if let Some(p) = p {
                out.push(File(flag, p.as_path()));
            }
        }
        fn record(r: &RecordArgs) -> Option<Output<'_>> {
            r.save.as_ref().map(|p| File("--save", p.as_path()))
        }
        let mut out = Vec::new();
        let mut extra = Vec::new();
        match &self.command {
            None | Some(Command::Fk(_)) | Some(Command::Scenario(_)) => {}
            Some(Command::Check(_)) => {}
            Some(Command::Merge(a)) => out.push(File("--json", a.json.as_path())),
            Some(Command::Demo(a)) => {
                extra.push(Folder("--out", a.out.as_path()));
                extra.extend(record(&a.record));
            }
            Some(Command::Plan(a)) => extra.extend(record(&a.record)),
            Some(Command::Run(a)) => {
                extra.push(Folder("--out", a.out.as_path()));
                extra.extend(record(&a.record));
            }
            Some(Command::Model(ModelCommand::Generate(a))) => {
                file(&mut out, "--output", &a.output)
            }
            Some(Command::Model(_)) => {}
            Some(Command::Twin(t)) => match t {
                TwinCommand::Calibrate(a) => file(&mut out, "--output", &a.output),
                TwinCommand::Transition(a) => {
                    file(&mut out, "--plot", &a.plot);
                    extra.extend(record(&a.record));
                }
                TwinCommand::Trace(a) => {
                    file(&mut out, "--plot", &a.plot);
                    extra.extend(record(&a.record));
                }
                TwinCommand::Audit(a) => extra.extend(record(&a.record)),
                TwinCommand::Static(a) => file(&mut out, "--json", &a.json),
                TwinCommand::Hold(_) => {}
                TwinCommand::Timing(a) => file(&mut out, "--output", &a.output),
                TwinCommand::Schedule(a) => file(&mut out, "--output", &a.output),
                TwinCommand::Execute(a) => extra.extend(record(&a.record)),
            },
            Some(Command::Bench(b)) => match b {
                BenchCommand::Table1(a) => file(&mut out, "--json", &a.json),
                BenchCommand::Fig8(a) | BenchCommand::Fig9(a) => match &a.json {
                    Some(part) => extra.push(File("--json", part.as_path())),
                    None => extra.push(Folder("--out", a.out.as_path())),
                },
                BenchCommand::IkGap(a) => file(&mut out, "--json", &a.json),
                BenchCommand::IkCompare(a) => file(&mut out, "--json", &a.json),
                BenchCommand::Twin(a) => file(&mut out, "--json", &a.json),
                BenchCommand::TwinScaling(a) => file(&mut out, "--json", &a.json),
                BenchCommand::Dynamics(a) => {
                    file(&mut out, "--json", &a.json);
                    file(&mut out, "--plot", &a.plot);
                    file(&mut out, "--write-scatter", &a.write_scatter);
                }
            },
        }
        out.extend(extra);
        out
    }
}
