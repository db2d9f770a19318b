//! Running a scenario: plan (RFC, GA or both), audit the plan with the exact checker,
//! simulate a twin change or execute the plan in the twin, write the recording, plots and
//! JSON, and check the `[expect]` table.

use nalgebra::{Isometry2, Isometry3, Translation3, UnitQuaternion, Vector2};
use serde::Serialize;

use super::load::Loaded;
use super::schema::Target;
use crate::collision::{ExactChecker, GridChecker, SetupError, obstacles};
use crate::kinematics::{Chain, Code, CodeError, KinematicsError, Module};
use crate::model::Arm;
use crate::planner::bench::sequence_is_free;
use crate::planner::{Method, PlanStatus, Problem, evaluate, plan, random_real_problem};
use crate::telemetry::plot::PlotError;
use crate::telemetry::rerun_log::{self, TwinRecorder};
use crate::telemetry::{Recorder, TelemetryError};
use crate::twin::inputs::{InputsError, MissingCalibration, TwinInputs};
use crate::twin::replay::{AuditStep, CylinderReport, run_transition};
use crate::twin::{Twin, TwinError, TwinSettings};

/// Why a validated scenario failed while running.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Setup(#[from] SetupError),
    #[error("{0}")]
    Code(#[from] CodeError),
    #[error(
        "target.random_problem: every one of {draws} random configurations collides on the way from the start"
    )]
    NoRealProblem { draws: usize },
    #[error("{0}")]
    Kinematics(#[from] KinematicsError),
    #[error("{0}")]
    Telemetry(#[from] TelemetryError),
    #[error("{0}")]
    Plot(#[from] PlotError),
    #[error("{0}")]
    Inputs(#[from] InputsError),
    #[error("{0}")]
    Twin(#[from] TwinError),
    #[error("twin: the twin needs a 3-RPS model")]
    PlanarTwin,
    /// The work hook refused a stage (its message says why).
    #[error("{0}")]
    Refused(String),
}

/// Asked before a stage whose work is known only once the plans exist (the twin's
/// execution of the plan): its estimated CPU seconds and what they are; an `Err` stops
/// the run with [`RunError::Refused`].
pub type WorkHook<'a> = dyn FnMut(f64, &str) -> Result<(), String> + 'a;

/// The work a scenario's run is known to do before it starts, for saying it (not for
/// results): its plans and its twin change. Executing the plan in the twin is estimated
/// once the plan exists, through the [`WorkHook`] of [`run_with`].
pub fn estimated_cpu_s(l: &Loaded) -> (f64, String) {
    let s = &l.scenario;
    let n = l.model.arm.module_count();
    let plans = if s.target.is_some() {
        s.planner.method.methods().len()
    } else {
        0
    };
    let mut cpu_s =
        plans as f64 * crate::planner::bench::estimated_plan_cpu_s(n, l.opts.precision_frames);
    let mut what = format!("{plans} plan(s) of {n} modules");
    if let Some(t) = &s.twin.transition
        && let Ok(inputs) = twin_inputs(l)
    {
        let duration = t.duration_s.unwrap_or(2.5 * inputs.stroke_time_s());
        let settings = TwinSettings::of(s.twin.engine);
        cpu_s += duration * settings.cpu_s_per_simulated_s(n);
        what.push_str(&format!(", a twin change of {duration} s"));
    }
    (cpu_s, what)
}

/// The checker and the first plan's sequence, for executing it in the twin.
type Executed<P> = (GridChecker<P>, Vec<Code>);

/// The plans of a scenario and what the twin may execute.
type Planned<P> = (Vec<PlanOutcome>, Option<Executed<P>>);

/// Called with every finished plan (the planar branch draws it).
type PlanHook<'a, P> =
    dyn FnMut(&GridChecker<P>, &crate::planner::Plan<P>, Method) -> Result<(), PlotError> + 'a;

/// One planner's outcome.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanOutcome {
    pub method: Method,
    pub status: PlanStatus,
    pub sequence: Vec<String>,
    pub error1: f64,
    pub error2: f64,
    pub collision_checks: usize,
    pub exact_collision_free: Option<bool>,
    pub seconds: f64,
}

/// The twin's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct TwinOutcome {
    pub transition: Option<Vec<CylinderReport>>,
    pub audit: Option<Vec<AuditStep>>,
}

/// Everything a run produced.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenarioResult {
    pub name: String,
    pub plans: Vec<PlanOutcome>,
    pub twin: TwinOutcome,
    /// `[expect]` entries the run violated (empty: as expected).
    pub violations: Vec<String>,
}

/// Frames from a scenario's position and roll-pitch-yaw.
pub trait FromSpec: Sized {
    fn from_spec(position_m: [f64; 3], rpy_rad: [f64; 3]) -> Self;
}

impl FromSpec for Isometry2<f64> {
    fn from_spec(p: [f64; 3], rpy: [f64; 3]) -> Self {
        // Planar (x, y) is 3D (x, 0, y); a planar angle theta is a pitch of -theta.
        Isometry2::new(Vector2::new(p[0], p[2]), -rpy[1])
    }
}

impl FromSpec for Isometry3<f64> {
    fn from_spec(p: [f64; 3], rpy: [f64; 3]) -> Self {
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
        )
    }
}

fn twin_inputs(l: &Loaded) -> Result<TwinInputs, InputsError> {
    TwinInputs::load(
        l.model.clone(),
        &l.model_path,
        None,
        None,
        MissingCalibration::Fail,
    )
}

fn plan_all<M: Module + PartialEq>(
    l: &Loaded,
    chain: &Chain<M>,
    rec: &Recorder,
    on_plan: &mut PlanHook<'_, M::Pose>,
) -> Result<Planned<M::Pose>, RunError>
where
    M::Pose: FromSpec,
{
    let s = &l.scenario;
    let p = &s.planner;
    let checker = GridChecker::for_field(
        chain,
        &l.scenario.obstacles,
        p.collision_mode,
        p.cells_per_axis,
    )?;
    let grid = checker.grid;
    let shapes = obstacles::shapes(&l.scenario.obstacles, &grid);
    rerun_log::log_scene(rec, &grid, &checker.obstacles, &shapes)?;
    let Some(target) = &s.target else {
        return Ok((Vec::new(), None));
    };
    let (start, target) = match target {
        Target::Config(c) => (
            l.start.clone(),
            chain.tip(&Code::parse_for(c, chain.module_count())?),
        ),
        Target::Frame {
            position_m,
            rpy_rad,
        } => (l.start.clone(), M::Pose::from_spec(*position_m, *rpy_rad)),
        Target::RandomProblem(seed) => {
            let (prob, _) =
                random_real_problem(chain, &checker, *seed).ok_or(RunError::NoRealProblem {
                    draws: crate::planner::problem::REAL_PROBLEM_DRAWS,
                })?;
            (prob.start, prob.target)
        }
    };
    let opts = l.opts;
    let plans_exact = p.collision_mode == crate::collision::CheckMode::Exact;
    let exact = if p.exact_audit || plans_exact {
        Some(ExactChecker::new(chain, &shapes)?)
    } else {
        None
    };
    let planner_checker = crate::collision::Confirmed::for_mode(
        p.collision_mode,
        &checker,
        exact
            .as_ref()
            .map(|e| e as &dyn crate::collision::ValidityChecker),
    );
    let problem = Problem { start, target };
    let mut outcomes = Vec::new();
    let mut first_sequence = None;
    for method in p.method.methods() {
        let t0 = std::time::Instant::now();
        let mut plan = plan(chain, &planner_checker, &problem, &opts, method, p.seed);
        let seconds = t0.elapsed().as_secs_f64();
        evaluate(chain, &mut plan, &opts)?;
        let exact_free = exact
            .as_ref()
            .filter(|_| p.exact_audit)
            .map(|e| sequence_is_free(e, &plan.sequence));
        on_plan(&checker, &plan, method)?;
        if first_sequence.is_none() {
            rerun_log::log_plan(rec, chain, &checker, &plan, &s.name)?;
            first_sequence = Some(plan.sequence.clone());
        }
        outcomes.push(PlanOutcome {
            method,
            status: plan.status,
            sequence: plan.sequence.iter().map(Code::to_string).collect(),
            error1: plan.errors.error1.distance,
            error2: plan.errors.error2.distance,
            collision_checks: plan.collision_checks,
            exact_collision_free: exact_free,
            seconds,
        });
    }
    Ok((outcomes, first_sequence.map(|s| (checker, s))))
}

/// Run a loaded scenario; plots go to `plots_dir` when given and `outputs.plots` is set.
pub fn run(
    l: &Loaded,
    rec: &Recorder,
    plots_dir: Option<&std::path::Path>,
) -> Result<ScenarioResult, RunError> {
    run_with(l, rec, plots_dir, &mut |_, _| Ok(()))
}

/// [`run`], asking `approve` before executing the plan in the twin.
pub fn run_with(
    l: &Loaded,
    rec: &Recorder,
    plots_dir: Option<&std::path::Path>,
    approve: &mut WorkHook<'_>,
) -> Result<ScenarioResult, RunError> {
    let plots_dir = plots_dir.filter(|_| l.scenario.outputs.plots);
    let s = &l.scenario;
    let mut twin_out = TwinOutcome::default();
    let plans = match &l.model.arm {
        Arm::Planar(c) => {
            if s.twin.execute_plan || s.twin.transition.is_some() {
                return Err(RunError::PlanarTwin);
            }
            let name = s.name.clone();
            let mut plot = |checker: &GridChecker<Isometry2<f64>>,
                            plan: &crate::planner::Plan<Isometry2<f64>>,
                            method: Method|
             -> Result<(), PlotError> {
                match plots_dir {
                    Some(dir) => crate::telemetry::plot::plot_planar_plan(
                        &dir.join(format!(
                            "{name}_{}.svg",
                            format!("{method:?}").to_lowercase()
                        )),
                        c,
                        &checker.grid,
                        &checker.obstacles,
                        plan,
                        &format!("{name}: {method:?}"),
                    ),
                    None => Ok(()),
                }
            };
            plan_all(l, c, rec, &mut plot)?.0
        }
        Arm::Spatial(c) => {
            let (plans, executed) = plan_all(l, c, rec, &mut |_, _, _| Ok(()))?;
            if s.twin.transition.is_some() || s.twin.execute_plan {
                let inputs = twin_inputs(l)?;
                let model = inputs.model(&TwinSettings::of(s.twin.engine))?;
                if let Some(t) = &s.twin.transition {
                    let n = c.module_count();
                    let from = Code::parse_for(&t.from, n)?;
                    let to = Code::parse_for(&t.to, n)?;
                    let mut twin = Twin::new(model.clone(), &from)?;
                    let mut sink = TwinRecorder::new(rec, twin.settings().dt_s);
                    let run = run_transition(
                        &mut twin,
                        &from,
                        &to,
                        inputs.stroke_time_s(),
                        t.duration_s.unwrap_or(2.5 * inputs.stroke_time_s()),
                        &mut sink,
                    )?;
                    if let Some(dir) = plots_dir {
                        crate::telemetry::plot::plot_cylinders(
                            &dir.join(format!("{}_twin.svg", s.name)),
                            &run,
                        )?;
                    }
                    twin_out.transition = Some(run.cylinders);
                }
                if s.twin.execute_plan
                    && let Some((checker, sequence)) = executed
                {
                    let settle_s = 5.0 * inputs.stroke_time_s();
                    let changes = sequence.len().saturating_sub(1);
                    approve(
                        changes as f64
                            * settle_s
                            * TwinSettings::of(s.twin.engine)
                                .cpu_s_per_simulated_s(c.module_count()),
                        &format!(
                            "the plan's {changes} changes in the twin, at most {settle_s} s each"
                        ),
                    )
                    .map_err(RunError::Refused)?;
                    let grid_free: Vec<bool> = sequence
                        .windows(2)
                        .map(|w| !checker.check(&w[0], &w[1]).is_collision())
                        .collect();
                    let mut twin = Twin::new(model.clone(), &sequence[0])?;
                    twin.add_obstacles(&obstacles::shapes(&l.scenario.obstacles, &checker.grid));
                    let mut sink = TwinRecorder::new(rec, twin.settings().dt_s);
                    sink.time_offset_s = 1000.0;
                    twin_out.audit = Some(crate::twin::replay::audit(
                        &mut twin,
                        &sequence,
                        &grid_free,
                        settle_s,
                        &mut sink,
                        &crate::progress::Silent,
                    )?);
                }
            }
            plans
        }
    };
    let mut result = ScenarioResult {
        name: s.name.clone(),
        plans,
        twin: twin_out,
        violations: Vec::new(),
    };
    result.violations = check_expectations(l, &result);
    Ok(result)
}

fn status_name(s: PlanStatus) -> &'static str {
    match s {
        PlanStatus::Exact => "exact",
        PlanStatus::Approximate => "approximate",
        PlanStatus::InvalidStart => "invalid_start",
        PlanStatus::Infeasible => "infeasible",
    }
}

fn check_expectations(l: &Loaded, r: &ScenarioResult) -> Vec<String> {
    let e = &l.scenario.expect;
    let mut v = Vec::new();
    for p in &r.plans {
        let m = p.method.to_string();
        if let Some(s) = &e.status
            && status_name(p.status) != s
        {
            v.push(format!(
                "{m}: status {} (expected {s})",
                status_name(p.status)
            ));
        }
        if let Some(b) = e.error1_max
            && (p.error1.is_nan() || p.error1 > b)
        {
            v.push(format!("{m}: error I {:.6} above {b}", p.error1));
        }
        if let Some(b) = e.error2_max
            && (p.error2.is_nan() || p.error2 > b)
        {
            v.push(format!("{m}: error II {:.6} above {b}", p.error2));
        }
        if let Some(want) = e.exact_collision_free
            && p.exact_collision_free != Some(want)
        {
            v.push(format!(
                "{m}: exact collision-free {:?} (expected {want})",
                p.exact_collision_free
            ));
        }
    }
    if let Some(cyl) = &r.twin.transition {
        if let Some(b) = e.twin_max_dev_max {
            for c in cyl.iter().filter(|c| c.moves && c.max_dev > b) {
                v.push(format!(
                    "twin: module {} cylinder {} deviates {:.3} of stroke, above {b}",
                    c.module, c.cylinder, c.max_dev
                ));
            }
        }
        if e.twin_paper_orderings == Some(true) {
            let worst = cyl.iter().max_by(|a, b| a.max_dev.total_cmp(&b.max_dev));
            if worst.map(|w| (w.module, w.cylinder)) != Some((1, 2)) {
                v.push("twin: module 1 cylinder 2 does not deviate most".into());
            }
            for m in 1..=cyl.len() / 3 {
                let get = |c: usize| &cyl[3 * (m - 1) + c - 1];
                let (c1, c2, c3) = (get(1), get(2), get(3));
                if !(c2.max_dev > c1.max_dev && c2.max_dev > c3.max_dev) {
                    v.push(format!(
                        "twin: cylinder 2 of module {m} does not deviate most"
                    ));
                }
                if !(c2.start_delay_s > c1.start_delay_s && c2.start_delay_s > c3.start_delay_s) {
                    v.push(format!(
                        "twin: cylinder 2 of module {m} does not start last"
                    ));
                }
            }
        }
    } else if e.twin_max_dev_max.is_some() || e.twin_paper_orderings.is_some() {
        v.push("twin: expectations given but no twin.transition".into());
    }
    if let Some(want) = e.twin_contact_free {
        let free = r
            .twin
            .audit
            .as_ref()
            .map(|a| a.iter().all(|s| s.contact_steps == 0));
        if free != Some(want) {
            v.push(format!(
                "twin audit: contact-free {free:?} (expected {want})"
            ));
        }
    }
    v
}

/// The header of the table `dahm run` prints, one [`ScenarioResult::rows`] per scenario.
pub const RESULT_TABLE_HEADER: &str = "| scenario | method | status | commanded | error I | error II | exact collision-free | twin | expectations |\n|---|---|---|---|---|---|---|---|---|";

impl ScenarioResult {
    /// This result's rows of the `dahm run` table: one per plan (or one without plans).
    pub fn rows(&self) -> String {
        let twin = match (&self.twin.transition, &self.twin.audit) {
            (Some(c), _) => format!(
                "max dev {:.1} %",
                100.0 * c.iter().map(|c| c.max_dev).fold(0.0, f64::max)
            ),
            (None, Some(a)) => format!(
                "{} contact changes",
                a.iter().filter(|s| s.contact_steps > 0).count()
            ),
            _ => "-".into(),
        };
        // Each plan row shows the violations of its method; the others (the twin's) go
        // on the last row.
        let verdict = |violations: Vec<&String>| {
            if violations.is_empty() {
                "ok".to_owned()
            } else {
                let v: Vec<&str> = violations.iter().map(|s| s.as_str()).collect();
                format!("VIOLATED: {}", v.join("; "))
            }
        };
        let methods: Vec<String> = self
            .plans
            .iter()
            .map(|p| format!("{}: ", p.method))
            .collect();
        let of_method = |m: &str| {
            self.violations
                .iter()
                .filter(|v| v.starts_with(m))
                .collect()
        };
        let others: Vec<&String> = self
            .violations
            .iter()
            .filter(|v| !methods.iter().any(|m| v.starts_with(m.as_str())))
            .collect();
        if self.plans.is_empty() {
            let verdict = verdict(others);
            return format!(
                "| {} | - | - | - | - | - | - | {twin} | {verdict} |",
                self.name
            );
        }
        let last = self.plans.len() - 1;
        let rows: Vec<String> = self
            .plans
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let mut mine: Vec<&String> = of_method(&methods[i]);
                if i == last {
                    mine.extend(others.iter().copied());
                }
                let verdict = verdict(mine);
                format!(
                    "| {} | {} | {} | {} | {:.5} | {:.5} | {} | {twin} | {verdict} |",
                    self.name,
                    p.method,
                    p.status,
                    p.sequence.len() - 1,
                    p.error1,
                    p.error2,
                    p.exact_collision_free.map_or("-".into(), |b| b.to_string())
                )
            })
            .collect();
        rows.join("\n")
    }
}
