//! `dahm plan`: one motion plan, printed as a table or JSON, and recorded.

use crate::cli::outln;
use serde::Serialize;

use super::{grid_checker, load_model, parse_code, parse_obstacles, print_json};
use crate::cli::Failure;
use crate::cli::args::PlanArgs;
use crate::collision::obstacles;
use crate::kinematics::{Code, Pose};
use crate::planner::{Method, Plan, PlanErrors, Problem, SubProblemReport, evaluate, plan};
use crate::telemetry::rerun_log;
use crate::with_chain;

#[derive(Debug, Serialize)]
struct PlanJson<'a> {
    model: &'a str,
    method: Method,
    status: crate::planner::PlanStatus,
    sequence: Vec<String>,
    sub_problems: &'a [SubProblemReport],
    errors: PlanErrors,
    collision_checks: usize,
    seconds: f64,
    /// What executing the plan needs to measure it again (`dahm twin execute`): the
    /// target configuration, every precision frame (the start's first), the frame
    /// metric's weight and error II's samples per commanded change and per trajectory
    /// segment.
    target: String,
    precision_frames: Vec<crate::planner::plan_file::FramePose>,
    w_rot_m_per_rad: f64,
    samples_per_change: usize,
    samples_per_segment: usize,
}

pub fn run(args: &PlanArgs) -> Result<(), Failure> {
    let model = load_model(&args.model)?;
    let opts = args.planner.options()?;
    let field = parse_obstacles(&args.obstacles)?;
    let n = model.arm.module_count();
    let start = match &args.start {
        Some(s) => parse_code(&model.arm, "--start", s)?,
        None => Code::uniform(n, 7),
    };
    let goal = parse_code(&model.arm, "--target", &args.target)?;
    let name = model.arm.name();
    let mode = args.planner.collision.grid_mode()?;
    with_chain!(&model.arm, c => {
        let checker = grid_checker(c, (&args.obstacles, &field), mode, args.planner.cells)?;
        let problem = Problem { start: start.clone(), target: c.tip(&goal) };
        if opts.tbt.ik == crate::planner::Ik::Tables
            && crate::collision::ValidityChecker::is_valid(&checker, &problem.start)
        {
            // Built once per arm (cached on the chain); not part of the planning time (and
            // not built for a start the plan refuses at once).
            let tables = c.suffix_tables(opts.tbt.w_rot_m_per_rad);
            eprintln!("IK tables: {} frames built in {:.3} s", tables.frames(), tables.build_seconds);
        }
        // --collision exact: the grid's collisions confirmed by the exact checker.
        let exact = (mode == crate::collision::CheckMode::Exact)
            .then(|| crate::collision::ExactChecker::new(c, &obstacles::shapes(&field, &checker.grid)))
            .transpose()
            .map_err(Failure::run)?;
        let planner_checker = crate::collision::Confirmed::for_mode(
            mode,
            &checker,
            exact.as_ref().map(|e| e as &dyn crate::collision::ValidityChecker),
        );
        let t0 = std::time::Instant::now();
        let mut plan = plan(c, &planner_checker, &problem, &opts, args.method, args.seed);
        let seconds = t0.elapsed().as_secs_f64();
        evaluate(c, &mut plan, &opts).map_err(Failure::run)?;
        let rec = super::open_recorder(&args.record, &format!("recordings/plan_{name}_{}.rrd", args.method))?;
        let shapes = obstacles::shapes(&field, &checker.grid);
        rerun_log::log_scene(&rec, &checker.grid, &checker.obstacles, &shapes).map_err(Failure::run)?;
        rerun_log::log_plan(&rec, c, &checker, &plan, name).map_err(Failure::run)?;
        report(name, args, &plan, seconds, &opts)?;
        if let Some(path) = super::finish_recorder(rec)? {
            eprintln!("recording: {}", path.display());
        }
        Ok(())
    })
}

fn report<P: Pose>(
    name: &str,
    args: &PlanArgs,
    plan: &Plan<P>,
    seconds: f64,
    opts: &crate::planner::PlannerOptions,
) -> Result<(), Failure> {
    if args.json {
        return print_json(&PlanJson {
            model: name,
            method: args.method,
            status: plan.status,
            sequence: plan.sequence.iter().map(Code::to_string).collect(),
            sub_problems: &plan.sub_problems,
            errors: plan.errors,
            collision_checks: plan.collision_checks,
            seconds,
            target: args.target.clone(),
            precision_frames: plan
                .precision_frames
                .iter()
                .map(|p| crate::planner::plan_file::FramePose::of(&p.to_iso3()))
                .collect(),
            w_rot_m_per_rad: opts.tbt.w_rot_m_per_rad,
            samples_per_change: opts.sampling.per_change,
            samples_per_segment: opts.sampling.per_segment,
        });
    }
    outln!(
        "{name}: {:?} plan, status {:?}, {} commanded configurations, {} collision checks, {:.3} ms",
        args.method,
        plan.status,
        plan.sequence.len() - 1,
        plan.collision_checks,
        seconds * 1e3
    );
    outln!("{}", plan.markdown());
    Ok(())
}
