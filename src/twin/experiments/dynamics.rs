//! Table I under dynamics (`dahm bench dynamics`): the 3D case study's random real
//! problems (among the paper's crosses and obstacle-free) planned by RFC and GA on the
//! twin's arm, each plan executed in its own twin (`twin::execution`), and what the
//! constant-speed assumption got wrong: errors I and II on the executed path, how far
//! the module frames left the planned motion, how many plans called collision-free
//! collide when the cylinders execute them, and how much longer the execution took.
//!
//! Problems are drawn and planned exactly as `dahm bench table1` does (the same seeds
//! per index, the exact checker drawing them and auditing every plan); the arm is the
//! twin's (`models/rps20_pneumatic.urdf`: rps20 scaled by 2.4, and the crosses with the
//! case space). One twin per plan on the rayon pool: every figure but the times is the
//! same on any number of threads.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::ExperimentError;
use crate::collision::obstacles::Scatter;
use crate::collision::{
    ExactChecker, GridChecker, ObstacleBox, ObstacleField, Refusing, obstacles,
};
use crate::kinematics::Code;
use crate::planner::bench::{planner_seed, problem_seed, sequence_is_free};
use crate::planner::experiments::{Case, SetSpec};
use crate::planner::problem::random_real_problem;
use crate::planner::{Method, PlanStatus, evaluate, plan_weighted};
use crate::table::markdown_table;
use crate::twin::TwinError;
use crate::twin::brake::BrakeOptions;
use crate::twin::checker::TwinChecker;
use crate::twin::contacts::ContactScene;
use crate::twin::deviation::{
    DeviationPredictor, DisplacementCost, DisplacementFit, TwinDeviation,
};
use crate::twin::execution::{Commanding, PlannedMotion, execute_plan};
use crate::twin::inputs::TwinInputs;
use crate::twin::replay::NoSink;
use crate::twin::replay::ValveTimes;
use crate::twin::schedule::{ScheduleCache, ScheduleOptions};
use crate::twin::{Twin, TwinSettings};

/// What a study runs.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicsSpec {
    /// The problems, the planner's options and checker (its `audit` is always on).
    pub set: SetSpec,
    pub settings: TwinSettings,
    pub commanding: Commanding,
    /// Plan again up to this many times when the executed plan collides, the change in
    /// which it first collided refused (0: every plan executed as first planned).
    pub repairs: usize,
    /// Also plan every problem with the dynamic checker (`--collision dynamic`), beside
    /// the constant-speed one in the same run.
    pub dynamic: Option<DynamicCheckSpec>,
    /// `--schedule twin|brake`: every change's valves timed by its valve schedule
    /// (`twin::schedule`) or its brake windows (`twin::brake`), searched with these
    /// options and cached, in the executions and in the dynamic checker's runs alike;
    /// None: every valve at its change's command.
    pub schedule: Option<ValveScheduling>,
    /// `--dynamics-weight`: also plan every problem by RFC with the constant-speed
    /// checker and this weight on each candidate change's deviation from its
    /// constant-speed path (`twin::deviation`), beside the unweighted plans in the same
    /// run. GA is not weighted: its fitness is evaluated on about a thousand chromosomes
    /// per sub-sub-problem, each a change the cost would run in the twin.
    pub dynamics_weight: Option<DynamicsWeight>,
    /// `--schedule track`: every change's valves track the constant-speed path
    /// (`twin::tracking`), in the executions and in the dynamic checker's runs alike.
    pub tracking: Option<crate::twin::tracking::Tracking>,
}

/// How a study times each change's valves, and the search that finds the times.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ValveScheduling {
    /// One switching offset per valve (`--schedule twin`).
    Offsets(ScheduleOptions),
    /// Brake windows (`--schedule brake`).
    Brakes(BrakeOptions),
}

/// The weight on a change's deviation and how the deviation is found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DynamicsWeight {
    pub weight: f64,
    pub cost: DeviationCost,
    /// `--dynamics-via`: the weighted plans' via levels (`PlannerOptions::via_levels`;
    /// the other plans keep the study's).
    pub via_levels: usize,
}

/// How `--dynamics-weight` finds a change's deviation from its constant-speed path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviationCost {
    /// Measured on the twin (`twin::deviation::TwinDeviation`), each change run from rest
    /// until every cylinder is within 2 % of stroke of its end (at most the commanding's
    /// longest change).
    Twin,
    /// Predicted by a fitted timing model (`twin::deviation::DeviationPredictor`).
    Timing,
    /// Predicted from the change's frame displacement with a gain fitted on twin runs
    /// (`twin::deviation::DisplacementCost`), weighed inside the IK.
    Displacement,
}

/// Random changes the displacement cost's gain is fitted on, and tested on.
pub const DISPLACEMENT_FIT_CHANGES: [usize; 2] = [32, 32];

/// One way a study plans its problems: the checker, and the dynamics weight (0: none).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Variant {
    dynamic: bool,
    weight: f64,
}

impl Variant {
    /// RFC and GA, or RFC alone with a dynamics weight (`DynamicsSpec::dynamics_weight`).
    fn methods(self) -> &'static [Method] {
        if self.weight > 0.0 {
            &[Method::Rfc]
        } else {
            &[Method::Rfc, Method::Ga]
        }
    }
}

/// The valve schedules of a study's changes: read from (or searched into) a
/// [`ScheduleCache`], and kept in memory for the run (plans and checkers repeat changes).
struct Schedules<'a> {
    cache: &'a ScheduleCache,
    scheduling: &'a ValveScheduling,
    model: &'a Arc<crate::twin::TwinModel>,
    stroke_time_s: f64,
    memo: Mutex<HashMap<(Code, Code), ValveTimes>>,
}

impl Schedules<'_> {
    /// How the valves of `from -> to` are timed (the schedule or brake windows found).
    fn times(&self, from: &Code, to: &Code) -> Result<ValveTimes, TwinError> {
        let key = (from.clone(), to.clone());
        if let Some(o) = self.memo.lock().ok().and_then(|m| m.get(&key).cloned()) {
            return Ok(o);
        }
        let (model, stroke_s) = (self.model, self.stroke_time_s);
        let times = match self.scheduling {
            ValveScheduling::Offsets(options) => ValveTimes {
                offsets_s: Some(
                    self.cache
                        .schedule(model, from, to, stroke_s, options)?
                        .0
                        .with
                        .offsets_s,
                ),
                brakes_s: None,
            },
            ValveScheduling::Brakes(options) => ValveTimes {
                offsets_s: None,
                brakes_s: self
                    .cache
                    .brakes(model, from, to, stroke_s, options)?
                    .0
                    .windows_s()
                    .map(<[_]>::to_vec),
            },
        };
        if let Ok(mut m) = self.memo.lock() {
            m.insert(key, times.clone());
        }
        Ok(times)
    }

    /// Per sub-problem and change, the valve times of `commanded` from `start`.
    fn of_plan(
        &self,
        start: &Code,
        commanded: &[Vec<Code>],
    ) -> Result<Vec<Vec<ValveTimes>>, TwinError> {
        let mut previous = start;
        commanded
            .iter()
            .map(|codes| {
                codes
                    .iter()
                    .map(|code| {
                        let o = self.times(previous, code);
                        previous = code;
                        o
                    })
                    .collect()
            })
            .collect()
    }
}

/// How `--collision dynamic` plans: lazily, as lazy PRM checks edges. The planner
/// searches with the constant-speed checker (one RFC plan asks it about 30 000 changes;
/// a twin run of a 20-module change, settling in about 7 s, costs about 0.5 s of CPU),
/// then every change of the plan is
/// judged by the twin (`twin::checker::TwinChecker`, cached per change); the changes it
/// refuses are refused to the planner and the problem planned again, until every change
/// passes or `rounds` re-plans are spent. A plan is called collision-free only when every
/// change passed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DynamicCheckSpec {
    pub margin_m: f64,
    pub rounds: usize,
}

/// One plan, planned and executed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DynamicsRecord {
    pub case: String,
    pub method: Method,
    /// `constant_speed` (the planner's checker as `--collision` names it, the default)
    /// or `dynamic` (judged by the twin, `DynamicCheckSpec`).
    #[serde(default = "constant_speed")]
    pub checker: String,
    /// The weight on each candidate change's deviation from its constant-speed path the
    /// plan was made with (0: none; how the deviation was found: the study's
    /// `dynamics_cost`).
    #[serde(default)]
    pub dynamics_weight: f64,
    pub index: usize,
    pub start: String,
    pub target_config: String,
    pub status: PlanStatus,
    pub sequence: Vec<String>,
    pub planning_seconds: f64,
    /// Every change collision-free by the exact checker under constant speed.
    pub collision_free_constant_speed: bool,
    pub error1_constant_speed: f64,
    pub error2_constant_speed: f64,
    pub error1_twin: f64,
    pub error2_twin: f64,
    pub max_deviation_at_time_m: f64,
    pub max_deviation_from_path_m: f64,
    /// The executed motion overlaps an obstacle (exact check at every step).
    pub collides_under_dynamics: bool,
    pub first_collision_s: Option<f64>,
    pub max_penetration_m: f64,
    /// `PlanExecution::max_envelope_excursion`: how far the execution left a change's
    /// envelope (its commanded cylinders anywhere in their stroke, the others at their
    /// ends), fractions of stroke; 0 when the held cylinders stayed at their ends.
    #[serde(default)]
    pub max_envelope_excursion: f64,
    pub duration_s: f64,
    pub constant_speed_duration_s: f64,
    /// Plans made after the first because the executed one collided (`--repairs`), the
    /// changes refused for it, and the CPU time of executing the plans that were
    /// replaced, s (planning them is in `planning_seconds`).
    #[serde(default)]
    pub repairs: usize,
    #[serde(default)]
    pub refused_changes: Vec<(String, String)>,
    #[serde(default)]
    pub repair_execution_seconds: f64,
    /// What the planner calls the plan: collision-free by the exact checker under
    /// constant speed, and with the dynamic checker every change also passed by the twin.
    #[serde(default)]
    pub called_collision_free: bool,
    /// Dynamic checker: re-plans made and the CPU time of the twin's verdicts, s.
    #[serde(default)]
    pub dynamic_rounds: usize,
    #[serde(default)]
    pub verification_seconds: f64,
    /// Planned within the allowable error, and every precision frame reached within it
    /// by the executed motion (`max_precision_error_twin`).
    #[serde(default)]
    pub success_twin: bool,
    #[serde(default)]
    pub max_precision_error_twin: f64,
}

fn valves_at_command() -> String {
    "none".to_owned()
}

/// `valve_timing` of a study run with `schedule`.
pub fn describe_valve_timing(schedule: Option<&ValveScheduling>) -> String {
    match schedule {
        None => valves_at_command(),
        Some(ValveScheduling::Offsets(o)) => format!(
            "twin (each change's valve schedule, at most {} runs of the change searched, offsets within {} s)",
            o.max_evaluations, o.max_offset_s
        ),
        Some(ValveScheduling::Brakes(o)) => format!(
            "brake (each change's brake windows, {} braked runs of at most {} s searched: onsets {:?} of the unbraked arrivals, lengths {:?} s{}{})",
            o.windows(),
            o.duration_s,
            o.onsets,
            o.lengths_s,
            if o.common {
                ", one window for every valve"
            } else {
                ""
            },
            if o.aligned { ", one per valve" } else { "" },
        ),
    }
}

fn constant_speed() -> String {
    "constant_speed".to_owned()
}

/// The study's records, in (case, method, index) order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DynamicsStudy {
    pub settings: serde_json::Value,
    pub commanding: String,
    /// When each change's valves switch: `none` (all at the command) or the valve
    /// schedules' search (`--schedule twin`).
    #[serde(default = "valves_at_command")]
    pub valve_timing: String,
    /// How the `3d_scatter` case's boxes were drawn, and the boxes.
    #[serde(default)]
    pub scatter: Option<Scatter>,
    #[serde(default)]
    pub scattered: Vec<ObstacleBox>,
    /// With a dynamics weight: how the deviations were found.
    #[serde(default)]
    pub dynamics_cost: Option<DeviationCost>,
    /// With `--dynamics-cost displacement`: the gain's fit.
    #[serde(default)]
    pub displacement_fit: Option<DisplacementFit>,
    /// With a dynamics weight: `--dynamics-via`, the levels of via configurations in the
    /// weighted plans' changes (`planner::motion::with_vias`; 0: none).
    #[serde(default)]
    pub dynamics_via: usize,
    pub problems: usize,
    pub seed: u64,
    pub records: Vec<DynamicsRecord>,
}

/// A case of the study: among the paper's crosses, without obstacles, or among boxes
/// scattered from the study's seed where the arm's dynamics decide collisions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DynamicsCase {
    Crosses,
    Free,
    Scatter,
}

/// The cases of the study, in its records' order.
pub const DYNAMICS_CASES: [DynamicsCase; 3] = [
    DynamicsCase::Crosses,
    DynamicsCase::Free,
    DynamicsCase::Scatter,
];

impl DynamicsCase {
    /// `3d_crosses`, `3d_free` (as in Table I) and `3d_scatter`.
    pub fn name(self) -> &'static str {
        match self {
            DynamicsCase::Crosses => Case::SpatialCrosses.name(),
            DynamicsCase::Free => Case::SpatialFree.name(),
            DynamicsCase::Scatter => "3d_scatter",
        }
    }

    /// The case's obstacles in `grid`'s case space: the paper's crosses, none, or
    /// `scatter`'s boxes, each at least its clearance from the arm in the problems'
    /// start (`88...8`, upright) by the exact distance.
    fn field(
        self,
        chain: &crate::kinematics::Chain<crate::kinematics::RpsModule>,
        grid: &crate::collision::Grid,
        scatter: &Scatter,
    ) -> Result<ObstacleField, ExperimentError> {
        Ok(match self {
            DynamicsCase::Crosses => ObstacleField::paper_crosses(),
            DynamicsCase::Free => ObstacleField::None,
            DynamicsCase::Scatter => {
                let start = Code::uniform(chain.module_count(), 7);
                let arm = ExactChecker::new(chain, &[])?;
                let needed_m = scatter.clearance_cells * grid.cell_m;
                let clearance = |shape: &crate::collision::ObstacleShape| {
                    arm.clearance_m(&start, shape, 2.0 * needed_m)
                        .unwrap_or(f64::NEG_INFINITY)
                };
                obstacles::scattered_boxes(scatter, grid, clearance).ok_or(
                    ExperimentError::Scatter {
                        boxes: scatter.boxes,
                        seed: scatter.seed,
                    },
                )?
            }
        })
    }
}

/// Everything one case's plans share.
struct CaseRun<'a> {
    chain: &'a crate::kinematics::Chain<crate::kinematics::RpsModule>,
    spec: &'a DynamicsSpec,
    exact: &'a ExactChecker<crate::kinematics::RpsModule>,
    planner_checker: &'a dyn crate::collision::ValidityChecker,
    twin_checker: Option<&'a TwinChecker<'a>>,
    model: &'a Arc<crate::twin::TwinModel>,
    scene: Option<&'a ContactScene>,
    schedules: Option<&'a Schedules<'a>>,
    predictor: Option<&'a dyn crate::planner::motion::ChangeCost>,
}

impl CaseRun<'_> {
    /// Plan problem `i` by `method` with the constant-speed checker (`dynamic` false) or
    /// the dynamic one, execute it, and record it; None when no problem is drawn.
    fn record(
        &self,
        case: DynamicsCase,
        method: Method,
        i: usize,
        variant: Variant,
    ) -> Option<Result<DynamicsRecord, ExperimentError>> {
        let Variant { dynamic, weight } = variant;
        let dynamics = self
            .predictor
            .filter(|_| weight > 0.0)
            .map(|cost| crate::planner::motion::Dynamics { cost, weight });
        let spec = self.spec;
        // The weighted plans take `--dynamics-via` as their via levels.
        let opts = match spec.dynamics_weight {
            Some(w) if weight > 0.0 => match (crate::planner::PlannerOptions {
                via_levels: w.via_levels,
                ..*spec.set.opts
            })
            .validated()
            {
                Ok(o) => o,
                Err(e) => return Some(Err(e.into())),
            },
            _ => spec.set.opts,
        };
        let (problem, goal) =
            random_real_problem(self.chain, self.exact, problem_seed(spec.set.seed, i))?;
        let run = || -> Result<DynamicsRecord, ExperimentError> {
            let mut refused: Vec<(Code, Code, usize)> = Vec::new();
            let (mut planning_seconds, mut repair_execution_seconds) = (0.0, 0.0);
            let mut verification_seconds = 0.0;
            let (mut dynamic_rounds, mut verified) = (0usize, false);
            let (p, run) = loop {
                let checker = Refusing {
                    inner: self.planner_checker,
                    refused: &refused,
                };
                let t0 = cpu_time::ThreadTime::now();
                let mut p = plan_weighted(
                    self.chain,
                    &checker,
                    dynamics,
                    &problem,
                    &opts,
                    method,
                    planner_seed(spec.set.seed, i, method),
                );
                planning_seconds += t0.elapsed().as_secs_f64();
                evaluate(self.chain, &mut p, &opts)?;
                if dynamic && let Some(twin_checker) = self.twin_checker {
                    // Lazy: the twin judges the plan's changes; the refused ones are
                    // refused to the planner and the problem planned again.
                    let t = cpu_time::ThreadTime::now();
                    let failing: Vec<(Code, Code, usize)> = p
                        .sequence
                        .windows(2)
                        .filter(|w| w[0] != w[1])
                        .filter_map(|w| match twin_checker.check_change(&w[0], &w[1]).verdict {
                            crate::collision::Verdict::Collision { first_module } => {
                                Some((w[0].clone(), w[1].clone(), first_module))
                            }
                            crate::collision::Verdict::Free => None,
                        })
                        .collect();
                    verification_seconds += t.elapsed().as_secs_f64();
                    verified = failing.is_empty();
                    let rounds = spec.dynamic.map_or(0, |d| d.rounds);
                    if !verified && dynamic_rounds < rounds {
                        dynamic_rounds += 1;
                        refused.extend(failing);
                        continue;
                    }
                }
                let t1 = cpu_time::ThreadTime::now();
                let times = self
                    .schedules
                    .map(|s| s.of_plan(&problem.start, &p.commanded))
                    .transpose()?;
                let split = |f: fn(&ValveTimes) -> Option<Vec<_>>| {
                    times.as_ref().and_then(|t| {
                        t.iter()
                            .map(|sub| sub.iter().map(f).collect::<Option<Vec<_>>>())
                            .collect::<Option<Vec<_>>>()
                    })
                };
                let offsets = split(|t| t.offsets_s.clone());
                let n = self.model.cylinders().len();
                let brakes: Option<Vec<Vec<crate::twin::brake::BrakeWindows>>> = times
                    .as_ref()
                    .filter(|_| matches!(spec.schedule, Some(ValveScheduling::Brakes(_))))
                    .map(|t| {
                        t.iter()
                            .map(|sub| {
                                sub.iter()
                                    .map(|c| c.brakes_s.clone().unwrap_or_else(|| vec![None; n]))
                                    .collect()
                            })
                            .collect()
                    });
                let mut twin = Twin::new(Arc::clone(self.model), &problem.start)?;
                let motion = PlannedMotion {
                    start: &problem.start,
                    commanded: &p.commanded,
                    precision_frames: &p.precision_frames,
                    w_rot_m_per_rad: opts.tbt.w_rot_m_per_rad,
                    sampling: opts.sampling,
                    valve_offsets_s: offsets.as_deref(),
                    valve_brakes_s: brakes.as_deref(),
                    valve_tracking: spec.tracking,
                };
                let run =
                    execute_plan(&mut twin, &motion, spec.commanding, self.scene, &mut NoSink)?;
                if dynamic {
                    break (p, run);
                }
                // The change in which the executed motion first collided is refused and
                // the problem planned again, within the budget.
                let culprit = run.first_collision.as_ref().and_then(|c| {
                    let (a, b) = (p.sequence.get(c.change)?, p.sequence.get(c.change + 1)?);
                    Some((a.clone(), b.clone(), c.module))
                });
                match culprit {
                    Some(c) if refused.len() < spec.repairs && !refused.contains(&c) => {
                        refused.push(c);
                        repair_execution_seconds += t1.elapsed().as_secs_f64();
                    }
                    _ => break (p, run),
                }
            };
            let free_constant_speed = sequence_is_free(self.exact, &p.sequence);
            let success_twin = p.status == PlanStatus::Exact
                && run.max_precision_error_twin <= opts.allowable_error;
            Ok(DynamicsRecord {
                case: case.name().to_owned(),
                method,
                checker: if dynamic { "dynamic" } else { "constant_speed" }.to_owned(),
                dynamics_weight: weight,
                index: i,
                start: problem.start.to_string(),
                target_config: goal.to_string(),
                status: p.status,
                sequence: p.sequence.iter().map(Code::to_string).collect(),
                planning_seconds,
                collision_free_constant_speed: free_constant_speed,
                error1_constant_speed: run.errors_constant_speed.error1.distance,
                error2_constant_speed: run.errors_constant_speed.error2.distance,
                error1_twin: run.errors_twin.error1.distance,
                error2_twin: run.errors_twin.error2.distance,
                max_deviation_at_time_m: run.max_deviation_at_time_m,
                max_deviation_from_path_m: run.max_deviation_from_path_m,
                collides_under_dynamics: run.collides_under_dynamics,
                first_collision_s: run.first_collision.map(|c| c.time_s),
                max_penetration_m: run.max_penetration_m,
                max_envelope_excursion: run.max_envelope_excursion,
                duration_s: run.duration_s,
                constant_speed_duration_s: run.constant_speed_duration_s,
                repairs: if dynamic { 0 } else { refused.len() },
                refused_changes: refused
                    .iter()
                    .map(|(a, b, _)| (a.to_string(), b.to_string()))
                    .collect(),
                repair_execution_seconds,
                called_collision_free: free_constant_speed && (!dynamic || verified),
                dynamic_rounds,
                verification_seconds,
                success_twin,
                max_precision_error_twin: run.max_precision_error_twin,
            })
        };
        Some(run())
    }
}

/// The ways a study plans, in its records' order: the constant-speed checker, the
/// dynamic checker, the constant-speed checker with the dynamics weight.
fn variants(spec: &DynamicsSpec) -> Vec<Variant> {
    let mut out = vec![Variant {
        dynamic: false,
        weight: 0.0,
    }];
    if spec.dynamic.is_some() {
        out.push(Variant {
            dynamic: true,
            weight: 0.0,
        });
    }
    if let Some(w) = spec.dynamics_weight {
        out.push(Variant {
            dynamic: false,
            weight: w.weight,
        });
    }
    out
}

/// Plan and execute every problem of `spec` (those of its shard) on `inputs`' arm.
/// Valve schedules (with `spec.schedule`) are read from and stored in `cache`; the
/// dynamics weight's deviations are predicted by `timing` (required with it).
pub fn dynamics_study(
    inputs: &TwinInputs,
    spec: &DynamicsSpec,
    cache: &ScheduleCache,
    timing: Option<&crate::twin::timing::TimingModel>,
    progress: &dyn crate::progress::Progress,
) -> Result<DynamicsStudy, ExperimentError> {
    let crate::model::Arm::Spatial(chain) = inputs.arm() else {
        return Err(ExperimentError::NotSpatial);
    };
    let model = inputs.model(&spec.settings)?;
    let measured = || {
        TwinDeviation::new(
            Arc::clone(&model),
            crate::twin::replay::Settling {
                timeout_s: spec.commanding.longest_change_s(),
                tolerance: crate::twin::replay::MOTION_THRESHOLD,
            },
        )
    };
    let mut displacement_fit = None;
    let predictor: Option<Box<dyn crate::planner::motion::ChangeCost>> =
        match spec.dynamics_weight.map(|w| w.cost) {
            None => None,
            Some(DeviationCost::Twin) => Some(Box::new(measured())),
            Some(DeviationCost::Displacement) => {
                let [fitted, held_out] = DISPLACEMENT_FIT_CHANGES;
                let cost = DisplacementCost::fit(&measured(), spec.set.seed, fitted, held_out)?;
                displacement_fit = Some(cost.fit_report());
                Some(Box::new(cost))
            }
            Some(DeviationCost::Timing) => {
                let t = timing.ok_or(ExperimentError::NoTimingModel)?;
                Some(Box::new(DeviationPredictor::new(
                    Arc::clone(&model),
                    t.clone(),
                )))
            }
        };
    let opts = spec.set.opts;
    if opts.tbt.ik == crate::planner::Ik::Tables {
        chain.suffix_tables(opts.tbt.w_rot_m_per_rad);
    }
    let schedules = spec.schedule.as_ref().map(|scheduling| Schedules {
        cache,
        scheduling,
        model: &model,
        stroke_time_s: spec.commanding.stroke_time_s(),
        memo: Mutex::new(HashMap::new()),
    });
    // The dynamic checker's valve timing: the schedules' offsets (the valves switched at
    // the command without them).
    let valve_timing = schedules
        .as_ref()
        .map(|s| move |from: &Code, to: &Code| s.times(from, to));
    let mut records = Vec::new();
    let scatter = Scatter::dynamics(spec.set.seed);
    let mut scattered = Vec::new();
    for case in DYNAMICS_CASES {
        // The case space alone (the checker below is built for the field drawn in it).
        let grid = crate::collision::Grid::for_chain(chain, spec.set.cells)
            .map_err(crate::collision::SetupError::from)?;
        let field = case.field(chain, &grid, &scatter)?;
        if let ObstacleField::Boxes { boxes } = &field {
            scattered.clone_from(boxes);
        }
        let checker = GridChecker::for_field(chain, &field, spec.set.collision, spec.set.cells)?;
        let shapes = obstacles::shapes(&field, &checker.grid);
        let exact = ExactChecker::new(chain, &shapes)?;
        let planner_checker =
            crate::collision::Confirmed::for_mode(spec.set.collision, &checker, Some(&exact));
        let scene = (!shapes.is_empty()).then(|| Arc::new(ContactScene::new(&model, &shapes)));
        let twin_checker = spec.dynamic.map(|d| {
            let checker = TwinChecker::new(
                &planner_checker,
                Arc::clone(&model),
                scene.clone(),
                d.margin_m,
                spec.commanding.settling(),
            );
            let checker = checker.with_tracking(spec.tracking);
            match &valve_timing {
                Some(timing) => checker.with_valve_timing(timing),
                None => checker,
            }
        });
        let run = CaseRun {
            chain,
            spec,
            exact: &exact,
            planner_checker: &planner_checker,
            twin_checker: twin_checker.as_ref(),
            model: &model,
            scene: scene.as_deref(),
            schedules: schedules.as_ref(),
            predictor: predictor.as_deref(),
        };
        for &variant in &variants(spec) {
            for &method in variant.methods() {
                let indices: Vec<usize> = spec.set.shard.indices(spec.set.problems).collect();
                let mut these: Vec<DynamicsRecord> = indices
                    .into_par_iter()
                    .filter_map(|i| {
                        let record = run.record(case, method, i, variant);
                        progress.tick();
                        record
                    })
                    .collect::<Result<_, _>>()?;
                these.sort_by_key(|r| r.index);
                records.extend(these);
            }
        }
    }
    Ok(DynamicsStudy {
        settings: spec.settings.json(),
        commanding: spec.commanding.describe(),
        valve_timing: match spec.tracking {
            Some(t) => t.describe(),
            None => describe_valve_timing(spec.schedule.as_ref()),
        },
        scatter: Some(scatter),
        scattered,
        dynamics_cost: spec.dynamics_weight.map(|w| w.cost),
        displacement_fit,
        dynamics_via: spec.dynamics_weight.map_or(0, |w| w.via_levels),
        problems: spec.set.problems,
        seed: spec.set.seed,
        records,
    })
}

/// Work units of a study for its progress: one per problem, case and method.
pub fn dynamics_work(spec: &DynamicsSpec) -> usize {
    spec.set.shard.indices(spec.set.problems).count()
        * DYNAMICS_CASES.len()
        * variants(spec)
            .iter()
            .map(|v| v.methods().len())
            .sum::<usize>()
}

/// `Ok` when part `k`'s `field` equals part 0's, else the one-line refusal naming both.
fn same_field<T: PartialEq + std::fmt::Debug>(
    k: usize,
    field: &str,
    part: &T,
    first: &T,
) -> Result<(), String> {
    if part == first {
        Ok(())
    } else {
        Err(format!(
            "part {k}: {field} {part:?}, but {first:?} in part 0"
        ))
    }
}

impl DynamicsStudy {
    /// The parts of a sharded study (`--shard K/N`) as the unsharded run writes it: the
    /// records of every part in (case, method, index) order. Refused, naming the record,
    /// when a (case, method, index) comes twice, a case is unknown, an index is not below
    /// the problem count or the parts disagree on it.
    pub fn merge(parts: Vec<DynamicsStudy>) -> Result<Self, String> {
        let Some(first) = parts.first() else {
            return Err("no parts given".to_owned());
        };
        let (problems, seed) = (first.problems, first.seed);
        let (settings, commanding) = (first.settings.clone(), first.commanding.clone());
        let valve_timing = first.valve_timing.clone();
        let (scatter, scattered) = (first.scatter, first.scattered.clone());
        let (dynamics_cost, displacement_fit) = (first.dynamics_cost, first.displacement_fit);
        let dynamics_via = first.dynamics_via;
        let order = |case: &str| DYNAMICS_CASES.iter().position(|c| c.name() == case);
        let mut records = Vec::new();
        for (k, part) in parts.into_iter().enumerate() {
            same_field(k, "valve_timing", &part.valve_timing, &valve_timing)?;
            same_field(k, "scatter", &part.scatter, &scatter)?;
            if part.scattered != scattered {
                return Err(format!(
                    "part {k}: scattered boxes differ from part 0's ({} and {} boxes)",
                    part.scattered.len(),
                    scattered.len()
                ));
            }
            same_field(k, "dynamics_cost", &part.dynamics_cost, &dynamics_cost)?;
            same_field(
                k,
                "displacement_fit",
                &part.displacement_fit,
                &displacement_fit,
            )?;
            same_field(k, "dynamics_via", &part.dynamics_via, &dynamics_via)?;
            same_field(k, "problems", &part.problems, &problems)?;
            same_field(k, "seed", &part.seed, &seed)?;
            for r in part.records {
                if order(&r.case).is_none() {
                    return Err(format!(
                        "part {k}: record case {:?} is not a 3D case",
                        r.case
                    ));
                }
                if r.index >= problems {
                    return Err(format!(
                        "part {k}: record index {} is not below the {problems} problems",
                        r.index
                    ));
                }
                records.push(r);
            }
        }
        let key = |r: &DynamicsRecord| {
            (
                order(&r.case),
                r.checker == "dynamic",
                r.dynamics_weight > 0.0,
                r.method == Method::Ga,
                r.index,
            )
        };
        records.sort_by_key(key);
        if let Some(w) = records.windows(2).find(|w| key(&w[0]) == key(&w[1])) {
            return Err(format!(
                "{} {:?} ({} checker) problem {} is in two parts",
                w[0].case, w[0].method, w[0].checker, w[0].index
            ));
        }
        Ok(DynamicsStudy {
            settings,
            commanding,
            valve_timing,
            scatter,
            scattered,
            dynamics_cost,
            displacement_fit,
            dynamics_via,
            problems,
            seed,
            records,
        })
    }

    /// The table `dahm bench dynamics` prints: per case and method, beside Table I's
    /// figures under constant speed, the same under dynamics.
    pub fn markdown(&self) -> String {
        let mut rows = Vec::new();
        // The ways the study planned: (checker, dynamics weight), in records' order.
        let mut ways: Vec<(&str, f64)> = Vec::new();
        for r in &self.records {
            let way = (r.checker.as_str(), r.dynamics_weight);
            if !ways.contains(&way) {
                ways.push(way);
            }
        }
        ways.sort_by(|a, b| {
            (a.0 == "dynamic", a.1)
                .partial_cmp(&(b.0 == "dynamic", b.1))
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        for (case, (checker, weight), method) in DYNAMICS_CASES.iter().flat_map(|case| {
            ways.iter().flat_map(move |&way| {
                [Method::Rfc, Method::Ga].map(move |method| (case, way, method))
            })
        }) {
            {
                let r: Vec<&DynamicsRecord> = self
                    .records
                    .iter()
                    .filter(|r| {
                        r.case == case.name()
                            && r.method == method
                            && r.checker == checker
                            && r.dynamics_weight == weight
                    })
                    .collect();
                if r.is_empty() {
                    continue;
                }
                let n = r.len() as f64;
                let mean =
                    |f: &dyn Fn(&DynamicsRecord) -> f64| r.iter().map(|x| f(x)).sum::<f64>() / n;
                let mut at_time: Vec<f64> = r.iter().map(|x| x.max_deviation_at_time_m).collect();
                at_time.sort_by(f64::total_cmp);
                let from_path = crate::twin::schedule::median(
                    &r.iter()
                        .map(|x| x.max_deviation_from_path_m)
                        .collect::<Vec<_>>(),
                );
                let free: Vec<&&DynamicsRecord> =
                    r.iter().filter(|x| x.called_collision_free).collect();
                let collide = free.iter().filter(|x| x.collides_under_dynamics).count();
                rows.push(vec![
                    case.name().to_owned(),
                    format!("{method:?}"),
                    if weight > 0.0 {
                        format!("{}, dynamics weight {weight}", checker.replace('_', " "))
                    } else {
                        checker.replace('_', " ")
                    },
                    r.len().to_string(),
                    format!(
                        "{} / {}",
                        r.iter().filter(|x| x.status == PlanStatus::Exact).count(),
                        r.iter().filter(|x| x.success_twin).count()
                    ),
                    format!(
                        "{:.2} + {:.2}",
                        mean(&|x| x.planning_seconds),
                        mean(&|x| x.verification_seconds)
                    ),
                    format!("{:.2}", mean(&|x| x.error1_constant_speed) * 1e2),
                    format!("{:.2}", mean(&|x| x.error1_twin) * 1e2),
                    format!("{:.2}", mean(&|x| x.error2_constant_speed) * 1e2),
                    format!("{:.2}", mean(&|x| x.error2_twin) * 1e2),
                    format!("{:.0}", at_time[at_time.len() / 2] * 1e3),
                    format!("{:.0}", at_time[at_time.len() - 1] * 1e3),
                    format!("{:.0}", mean(&|x| x.max_deviation_from_path_m) * 1e3),
                    format!("{:.0}", from_path * 1e3),
                    format!("{} / {}", collide, free.len()),
                    format!(
                        "{} ({} plans)",
                        r.iter()
                            .map(|x| x.repairs + x.dynamic_rounds)
                            .sum::<usize>(),
                        r.iter()
                            .filter(|x| x.repairs + x.dynamic_rounds > 0)
                            .count()
                    ),
                    format!(
                        "{:.2}",
                        mean(&|x| x.duration_s / x.constant_speed_duration_s.max(1e-9))
                    ),
                ]);
            }
        }
        format!(
            "Table I under dynamics: {} problems per case (seed {}), each plan executed in its twin, commanded {}; valve timing: {}{}{}\n{}",
            self.problems,
            self.seed,
            self.commanding,
            self.valve_timing,
            match self.dynamics_cost {
                Some(DeviationCost::Twin) =>
                    "; dynamics weight on each candidate change's deviation from its constant-speed path, measured on the twin".to_owned(),
                Some(DeviationCost::Timing) =>
                    "; dynamics weight on each candidate change's deviation from its constant-speed path, predicted by the timing model".to_owned(),
                Some(DeviationCost::Displacement) => match self.displacement_fit {
                    Some(f) => format!(
                        "; dynamics weight on each combination the IK tries: its deviation from the constant-speed path predicted as {:.3} x the frames' root-sum-square displacement (fitted on {} random changes of seed {}; on {} others the twin's median deviation {:.0} mm, the prediction's median error {:.0} mm, largest {:.0} mm)",
                        f.gain, f.fitted, f.seed, f.held_out, 1e3 * f.median_deviation_m, 1e3 * f.median_error_m, 1e3 * f.max_error_m
                    ),
                    None => "; dynamics weight predicted from the frames' displacement".to_owned(),
                },
                None => String::new(),
            },
            match self.dynamics_via {
                0 => String::new(),
                l => format!(
                    "; the weighted plans' changes made through up to {} via configurations each ({l} levels of the least larger frame displacement)",
                    (1usize << l) - 1
                ),
            },
            markdown_table(
                &[
                    "case",
                    "method",
                    "checker",
                    "plans",
                    "success planned / executed",
                    "CPU s/plan: planning + twin verdicts",
                    "error I const. [1e-2 m]",
                    "error I twin",
                    "error II const.",
                    "error II twin",
                    "median max dev. at time [mm]",
                    "largest [mm]",
                    "mean max dev. from path [mm]",
                    "median max dev. from path [mm]",
                    "collide under dynamics / called collision-free",
                    "re-plans (plans re-planned)",
                    "execution time ratio",
                ],
                rows
            )
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn part(valve_timing: &str, seed: u64) -> DynamicsStudy {
        DynamicsStudy {
            settings: serde_json::json!({"substeps": 1}),
            commanding: "period".to_owned(),
            valve_timing: valve_timing.to_owned(),
            scatter: Some(Scatter::dynamics(seed)),
            scattered: Vec::new(),
            dynamics_cost: None,
            displacement_fit: None,
            dynamics_via: 0,
            problems: 4,
            seed,
            records: Vec::new(),
        }
    }

    #[test]
    fn merge_refuses_parts_that_differ_and_names_the_field() {
        let e = DynamicsStudy::merge(vec![part("none", 1), part("twin", 1)]).unwrap_err();
        assert_eq!(e, r#"part 1: valve_timing "twin", but "none" in part 0"#);
        // The scatter is drawn from the seed, so it is the first field to differ.
        let e = DynamicsStudy::merge(vec![part("none", 1), part("none", 2)]).unwrap_err();
        assert!(e.starts_with("part 1: scatter "), "{e}");
        let mut other = part("none", 1);
        other.problems = 5;
        let e = DynamicsStudy::merge(vec![part("none", 1), other]).unwrap_err();
        assert_eq!(e, "part 1: problems 5, but 4 in part 0");
        assert!(DynamicsStudy::merge(vec![part("none", 1), part("none", 1)]).is_ok());
    }
}
