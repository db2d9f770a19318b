//! `dahm twin execute`: a plan file executed in the twin (library code in
//! `twin::execution`), printed, as JSON, and recorded.

use super::twin_inputs;
use super::{announce_work, finish_recorder, grid_checker, open_recorder, parse_obstacles};
use super::{brake_plan, brakes_ms, windows_or_none};
use super::{by_sub_problem, count_in, offsets_ms, print_json, schedule_cache, schedule_plan};
use crate::cli::Failure;
use crate::cli::args::TwinExecuteArgs;
use crate::cli::outln;
use crate::collision::{CheckMode, obstacles};
use crate::telemetry::rerun_log::{TwinRecorder, log_scene};
use crate::twin::Twin;
use crate::twin::brake::BrakeOptions;
use crate::twin::contacts::ContactScene;
use crate::twin::execution::{PlanExecution, PlannedMotion, execute_plan};

pub fn execute(args: &TwinExecuteArgs) -> Result<(), Failure> {
    let (inputs, settings) = twin_inputs(&args.files)?;
    let field = parse_obstacles(&args.obstacles)?;
    let arm = inputs.arm();
    let plan = crate::planner::plan_file::read_plan(&args.plan, arm.module_count(), arm.name())
        .map_err(Failure::bad)?;
    let crate::model::Arm::Spatial(chain) = arm else {
        return Err(Failure::bad("the twin needs a 3-RPS arm"));
    };
    let (commanding, tracking) = super::commanding_and_tracking(
        &args.schedule,
        args.track_s,
        args.commanding,
        inputs.stroke_time_s(),
    )?;
    let changes = plan.sequence.len() - 1;
    // A brake search per change the plan file has no windows for: one unbraked run and
    // its braked ones, each at most the search's duration.
    let brake_search_s = if args.schedule == "brake" && plan.valve_brakes_s.is_none() {
        let o = BrakeOptions::plans();
        (1 + o.windows()) as f64 * o.duration_s
    } else {
        0.0
    };
    announce_work(
        args.files.no_budget,
        changes as f64
            * (commanding.longest_change_s() + brake_search_s)
            * settings.cpu_s_per_simulated_s(arm.module_count()),
        &format!(
            "{changes} changes of at most {} s, {}",
            commanding.longest_change_s(),
            settings.describe()
        ),
    )?;
    let checker = grid_checker(
        chain,
        (&args.obstacles, &field),
        CheckMode::default(),
        args.cells,
    )?;
    let shapes = obstacles::shapes(&field, &checker.grid);
    let model = inputs.model(&settings).map_err(Failure::run)?;
    let scene = (!shapes.is_empty()).then(|| ContactScene::new(&model, &shapes));
    // Valve timing the plan file lacks is searched change by change (and cached).
    let searching = |what: &str| -> Result<_, Failure> {
        let cache = schedule_cache(&args.cache, &args.files, &inputs, &settings)?;
        Ok((cache, super::Bar::new(changes, what)))
    };
    // Valve schedules: the plan file's, else searched.
    let offsets = match args.schedule.as_str() {
        "twin" => {
            count_in(
                "--schedule-evaluations",
                args.schedule_evaluations,
                10,
                100_000,
            )?;
            match &plan.valve_offsets_s {
                Some(o) => Some(o.clone()),
                None => {
                    let options = crate::twin::schedule::ScheduleOptions {
                        max_evaluations: args.schedule_evaluations,
                        ..Default::default()
                    };
                    let (cache, bar) = searching("valve schedules")?;
                    let (found, _) = schedule_plan(
                        &cache,
                        &model,
                        &plan,
                        inputs.stroke_time_s(),
                        &options,
                        &bar,
                    )?;
                    Some(by_sub_problem(
                        &plan,
                        found.into_iter().map(|s| s.with.offsets_s),
                    ))
                }
            }
        }
        _ => None,
    };
    let brakes = match (args.schedule.as_str(), &plan.valve_brakes_s) {
        ("brake", Some(b)) => Some(b.clone()),
        ("brake", None) => {
            let options = BrakeOptions::plans();
            let (cache, bar) = searching("brake windows")?;
            let (found, _) = brake_plan(
                &cache,
                &model,
                &plan,
                inputs.stroke_time_s(),
                &options,
                &bar,
            )?;
            Some(by_sub_problem(
                &plan,
                found
                    .iter()
                    .map(|s| windows_or_none(s, model.cylinders().len())),
            ))
        }
        _ => None,
    };
    let mut twin = Twin::new(model, &plan.sequence[0]).map_err(Failure::run)?;
    let rec = open_recorder(&args.record, "recordings/twin_execute.rrd")?;
    log_scene(&rec, &checker.grid, &checker.obstacles, &shapes).map_err(Failure::run)?;
    let motion = PlannedMotion {
        start: &plan.sequence[0],
        commanded: &plan.commanded,
        precision_frames: &plan.precision_frames,
        w_rot_m_per_rad: plan.w_rot_m_per_rad,
        sampling: plan.sampling,
        valve_offsets_s: offsets.as_deref(),
        valve_brakes_s: brakes.as_deref(),
        valve_tracking: tracking,
    };
    let report = {
        let mut sink = TwinRecorder::new(&rec, twin.settings().dt_s);
        execute_plan(&mut twin, &motion, commanding, scene.as_ref(), &mut sink)
            .map_err(Failure::run)?
    };
    if args.json {
        print_json(&serde_json::json!({
            "settings": settings.json(),
            "plan": args.plan.display().to_string(),
            "obstacles": args.obstacles,
            "schedule": args.schedule,
            "valve_offsets_ms": offsets.as_deref().map(offsets_ms),
            "valve_brakes_ms": brakes.as_deref().map(brakes_ms),
            "execution": report,
        }))?;
    } else {
        let timing = tracking.map_or_else(|| args.schedule.clone(), |t| t.describe());
        let described = format!("{}; valve timing: {timing}", settings.describe());
        outln!("{}", markdown(&report, shapes.len(), &described));
    }
    if let Some(path) = finish_recorder(rec)? {
        eprintln!("recording: {}", path.display());
    }
    Ok(())
}

/// The report `dahm twin execute` prints.
fn markdown(r: &PlanExecution, obstacles: usize, settings: &str) -> String {
    let mm = |m: f64| format!("{:.2}", m * 1e3);
    let collisions = match (&r.first_collision, obstacles) {
        (_, 0) => "no obstacles given".to_owned(),
        (None, k) => format!("no (exact check at every step against {k} obstacle boxes)"),
        (Some(c), k) => format!(
            "YES: first at {:.3} s ({} mm deep, link {}); deepest {} mm (exact check at every step against {k} obstacle boxes)",
            c.time_s,
            mm(c.depth_m),
            c.link,
            mm(r.max_penetration_m)
        ),
    };
    let switches = match r.valve_tracking {
        Some(_) => format!(
            "\nvalves switched {} times by the tracking",
            r.valve_switches
        ),
        None => String::new(),
    };
    format!(
        "{} changes commanded {}; executed in {:.3} s (constant speed: {:.3} s); {settings}\n\
         | | constant speed | twin |\n|---|---|---|\n\
         | error I [mm] | {} | {} |\n| error II [mm] | {} | {} |\n\n\
         module frames: up to {} mm from where the constant-speed motion has them at the same time (module {} at {:.3} s), up to {} mm from the constant-speed path at any time (module {}); closures within {} mm\n\
         collides under dynamics: {collisions}{switches}",
        r.changes,
        r.commanding,
        r.duration_s,
        r.constant_speed_duration_s,
        mm(r.errors_constant_speed.error1.distance),
        mm(r.errors_twin.error1.distance),
        mm(r.errors_constant_speed.error2.distance),
        mm(r.errors_twin.error2.distance),
        mm(r.max_deviation_at_time_m),
        r.max_deviation_module,
        r.max_deviation_at_time_s,
        mm(r.max_deviation_from_path_m),
        r.max_deviation_from_path_module,
        mm(r.max_closure_drift_m),
    )
}
