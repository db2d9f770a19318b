//! `dahm twin schedule`: a valve schedule for one change, the changes `dahm bench twin`
//! compares, or a plan (library code in `twin::schedule`); and `dahm twin timing`, the
//! timing model fitted from the twin (`twin::timing`). Printed as tables, with JSON.

use super::{Bar, announce_work, by_sub_problem, count_in, note_uncalibrated, offsets_ms};
use super::{brake_plan, brakes_ms, windows_or_none};
use super::{parse_code, print_json, schedule_cache, schedule_plan, twin_inputs};
use crate::cli::Failure;
use crate::cli::args::{TwinScheduleArgs, TwinTimingArgs};
use crate::cli::outln;
use crate::planner::experiments::Progress as _;
use crate::twin::brake::BrakeOptions;
use crate::twin::experiments::compared_transitions;
use crate::twin::schedule::{self, ScheduleOptions};

/// `dahm twin schedule`.
pub fn schedule(args: &TwinScheduleArgs) -> Result<(), Failure> {
    let (inputs, settings) = twin_inputs(&args.files)?;
    if !(args.max_offset_ms.is_finite() && (1.0..=5000.0).contains(&args.max_offset_ms)) {
        return Err(Failure::bad(format!(
            "--max-offset-ms: expected 1..=5000 ms, found {}",
            crate::diagnostics::Number(args.max_offset_ms)
        )));
    }
    let max_offset_s = args.max_offset_ms * 1e-3;
    count_in("--max-evaluations", args.max_evaluations, 10, 100_000)?;
    let options = ScheduleOptions {
        max_offset_s,
        max_evaluations: args.max_evaluations,
        ..ScheduleOptions::default()
    };
    let n = inputs.arm().module_count();
    let plan = match &args.plan {
        Some(path) => Some(
            crate::planner::plan_file::read_plan(path, n, inputs.arm().name())
                .map_err(Failure::bad)?,
        ),
        None => None,
    };
    let changes = match (&args.from, &args.to, args.compare, &plan) {
        (Some(from), Some(to), None, None) => vec![(
            parse_code(inputs.arm(), "--from", from)?,
            parse_code(inputs.arm(), "--to", to)?,
        )],
        (None, None, Some(k), None) => {
            compared_transitions(n, count_in("--compare", k, 0, 1000)?, 1)
        }
        (None, None, None, Some(p)) => p
            .sequence
            .windows(2)
            .map(|w| (w[0].clone(), w[1].clone()))
            .collect(),
        _ => {
            return Err(Failure::bad(
                "expected --from A --to B, --compare N (the changes dahm bench twin compares) or --plan PLAN.json --output FILE",
            ));
        }
    };
    let stroke_time = inputs.stroke_time_s();
    if args.brake
        && let (Some(plan), Some(output)) = (&plan, &args.output)
    {
        return brake_plan_file(args, &inputs, &settings, plan, output, changes.len());
    }
    // Each candidate run lasts at most the longest offset plus 2.5 stroke times.
    let run_s = max_offset_s + options.stroke_times * stroke_time;
    announce_work(
        args.files.no_budget,
        changes.len() as f64
            * options.max_evaluations as f64
            * run_s
            * settings.cpu_s_per_simulated_s(n),
        &format!(
            "at most {} runs of {run_s:.2} s per change, {} change(s), {}",
            options.max_evaluations,
            changes.len(),
            settings.describe()
        ),
    )?;
    note_uncalibrated(&inputs);
    let model = inputs.model(&settings).map_err(Failure::run)?;
    let cache = schedule_cache(&args.cache, &args.files, &inputs, &settings)?;
    if let (Some(plan), Some(output)) = (&plan, &args.output) {
        let (found, cached) = {
            let bar = Bar::new(changes.len(), "twin schedule");
            schedule_plan(&cache, &model, plan, stroke_time, &options, &bar)?
        };
        write_scheduled_plan(output, plan, &found, &settings, stroke_time, &options)?;
        let without: Vec<f64> = found.iter().map(|s| s.without.spread).collect();
        let with: Vec<f64> = found.iter().map(|s| s.with.spread).collect();
        outln!(
            "{} changes scheduled ({cached} from the cache): median spread {:.1} points of stroke without, {:.1} with; largest {:.1} without, {:.1} with",
            found.len(),
            schedule::median(&without) * 100.0,
            schedule::median(&with) * 100.0,
            without.iter().fold(0.0_f64, |a, &b| a.max(b)) * 100.0,
            with.iter().fold(0.0_f64, |a, &b| a.max(b)) * 100.0,
        );
        eprintln!("scheduled plan: {}", output.display());
        return Ok(());
    }
    if args.compare.is_none() {
        let (from, to) = &changes[0];
        let (s, _) = cache
            .schedule(&model, from, to, stroke_time, &options)
            .map_err(Failure::run)?;
        if args.json {
            let mut j = serde_json::to_value(&s).map_err(Failure::run)?;
            j["settings"] = settings.json();
            j["stroke_time_s"] = stroke_time.into();
            print_json(&j)?;
        } else {
            outln!("{}", s.markdown(&model));
        }
        return Ok(());
    }
    let study = {
        let bar = Bar::new(changes.len(), "twin schedule");
        schedule::study(&model, &changes, stroke_time, &options, &|| bar.tick())
            .map_err(Failure::run)?
    };
    if args.json {
        let mut j = serde_json::to_value(&study).map_err(Failure::run)?;
        j["settings"] = settings.json();
        j["stroke_time_s"] = stroke_time.into();
        print_json(&j)?;
    } else {
        outln!("{}", study.markdown());
    }
    Ok(())
}

/// The plan file read as `plan` with every change's valve offsets (ms) added as
/// `valve_offsets_ms`, and how they were found as `valve_schedules`, written to `output`.
fn write_scheduled_plan(
    output: &std::path::Path,
    plan: &crate::planner::plan_file::PlanFile,
    found: &[schedule::ValveSchedule],
    settings: &crate::twin::TwinSettings,
    stroke_time_s: f64,
    options: &ScheduleOptions,
) -> Result<(), Failure> {
    use crate::planner::plan_file::VALVE_OFFSETS_FIELD;
    let mut json = plan.document.clone();
    let offsets = by_sub_problem(plan, found.iter().map(|s| s.with.offsets_s.clone()));
    json[VALVE_OFFSETS_FIELD] = serde_json::to_value(offsets_ms(&offsets)).map_err(Failure::run)?;
    json["valve_schedules"] = serde_json::json!({
        "what": "per sub-problem, per change, per cylinder (module-major, leg-minor): the valve's switching offset after the change's command, ms (dahm twin schedule)",
        "settings": settings.json(),
        "stroke_time_s": stroke_time_s,
        "options": options,
        "spread_without": found.iter().map(|s| s.without.spread).collect::<Vec<_>>(),
        "spread_with": found.iter().map(|s| s.with.spread).collect::<Vec<_>>(),
        "provenance": crate::provenance::Provenance::current(),
    });
    // The plan keeps its own provenance; the schedules' is theirs.
    let json = crate::provenance::with_provenance(json);
    super::write_json(output, &json)
}

/// `twin schedule --plan P --output OUT --brake`: every change's brake windows searched
/// (cached), written into the plan as `valve_brakes_ms` with how they were found as
/// `valve_brakes`.
fn brake_plan_file(
    args: &TwinScheduleArgs,
    inputs: &crate::twin::inputs::TwinInputs,
    settings: &crate::twin::TwinSettings,
    plan: &crate::planner::plan_file::PlanFile,
    output: &std::path::Path,
    changes: usize,
) -> Result<(), Failure> {
    use crate::planner::plan_file::VALVE_BRAKES_FIELD;
    let options = BrakeOptions::plans();
    let n = inputs.arm().module_count();
    announce_work(
        args.files.no_budget,
        changes as f64
            * (1 + options.windows()) as f64
            * options.duration_s
            * settings.cpu_s_per_simulated_s(n),
        &format!(
            "{} braked runs and one unbraked of at most {} s per change, {changes} change(s), {}",
            options.windows(),
            options.duration_s,
            settings.describe()
        ),
    )?;
    note_uncalibrated(inputs);
    let model = inputs.model(settings).map_err(Failure::run)?;
    let cache = schedule_cache(&args.cache, &args.files, inputs, settings)?;
    let stroke_time_s = inputs.stroke_time_s();
    let (found, cached) = {
        let bar = Bar::new(changes, "brake windows");
        brake_plan(&cache, &model, plan, stroke_time_s, &options, &bar)?
    };
    let mut json = plan.document.clone();
    let cylinders = model.cylinders().len();
    let windows = by_sub_problem(plan, found.iter().map(|s| windows_or_none(s, cylinders)));
    json[VALVE_BRAKES_FIELD] = serde_json::to_value(brakes_ms(&windows)).map_err(Failure::run)?;
    let without: Vec<f64> = found.iter().map(|s| s.trials[0].deviation_m).collect();
    let with: Vec<f64> = found.iter().map(|s| s.trials[s.best].deviation_m).collect();
    json["valve_brakes"] = serde_json::json!({
        "what": "per sub-problem, per change, per cylinder (module-major, leg-minor): null, or the window [on, off] after the change's command in which the valve is commanded back to the change's start, ms (dahm twin schedule --brake)",
        "settings": settings.json(),
        "stroke_time_s": stroke_time_s,
        "options": options,
        "deviation_without_m": without,
        "deviation_with_m": with,
        "provenance": crate::provenance::Provenance::current(),
    });
    let json = crate::provenance::with_provenance(json);
    super::write_json(output, &json)?;
    let braked = found.iter().filter(|s| s.best != 0).count();
    outln!(
        "{} changes searched ({cached} from the cache), {braked} braked: median largest distance from the constant-speed path {:.1} mm unbraked, {:.1} mm with the windows (each change from rest, until settled); largest {:.1} and {:.1} mm",
        found.len(),
        schedule::median(&without) * 1e3,
        schedule::median(&with) * 1e3,
        without.iter().fold(0.0_f64, |a, &b| a.max(b)) * 1e3,
        with.iter().fold(0.0_f64, |a, &b| a.max(b)) * 1e3,
    );
    eprintln!("braked plan: {}", output.display());
    Ok(())
}

/// `dahm twin timing`: fit the timing model and measure it on held-out changes.
pub fn timing(args: &TwinTimingArgs) -> Result<(), Failure> {
    let (inputs, settings) = twin_inputs(&args.files)?;
    count_in("--fit", args.fit, 10, 100_000)?;
    count_in("--calibrate", args.calibrate, 1, 100_000)?;
    count_in("--test", args.test, 1, 100_000)?;
    let n = inputs.arm().module_count();
    let stroke_time = inputs.stroke_time_s();
    let runs = args.fit + args.calibrate + args.test;
    announce_work(
        args.files.no_budget,
        runs as f64 * 2.5 * stroke_time * settings.cpu_s_per_simulated_s(n),
        &format!(
            "{} runs of {} s, {}",
            runs,
            2.5 * stroke_time,
            settings.describe()
        ),
    )?;
    note_uncalibrated(&inputs);
    let model = inputs.model(&settings).map_err(Failure::run)?;
    let fitted = {
        let bar = Bar::new(runs, "twin timing");
        let sets = crate::twin::timing::TimingSets {
            fit: args.fit,
            calibrate: args.calibrate,
            test: args.test,
        };
        crate::twin::timing::fit(&model, stroke_time, sets, args.seed, &|| bar.tick())
            .map_err(Failure::run)?
    };
    let mut j = serde_json::to_value(&fitted).map_err(Failure::run)?;
    j["settings"] = settings.json();
    if let Some(path) = &args.output {
        super::write_json(path, &crate::provenance::with_provenance(j.clone()))?;
        eprintln!("timing model: {}", path.display());
    }
    if args.json {
        print_json(&j)?;
    } else {
        outln!("{}", fitted.markdown());
    }
    Ok(())
}
