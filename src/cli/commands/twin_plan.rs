//! `dahm twin trace|audit|hold`: plans executed in the pneumatic arm's twin (library code in
//! `twin::experiments::trace` and `twin::replay::audit`), printed, plotted and recorded.

use super::{Bar, finish_recorder, grid_checker, open_recorder, parse_code, parse_obstacles};
use super::{announce_work, count_in, print_json, twin_inputs};
use crate::cli::Failure;
use crate::cli::args::{TwinAuditArgs, TwinHoldArgs, TwinTraceArgs};
use crate::cli::outln;
use crate::collision::{CheckMode, obstacles};
use crate::telemetry::rerun_log::{TwinRecorder, log_scene};
use crate::twin::Twin;
use crate::twin::experiments::{self as ex, TraceSpec};
use crate::twin::replay::{self, audit_markdown};

pub fn trace(args: &TwinTraceArgs) -> Result<(), Failure> {
    let (inputs, settings) = twin_inputs(&args.files)?;
    let from = parse_code(inputs.arm(), "--from", &args.from)?;
    let to = parse_code(inputs.arm(), "--to", &args.to)?;
    if args.precision_frames.is_empty() {
        return Err(Failure::bad(
            "--precision-frames: expected numbers, e.g. 2,3,5",
        ));
    }
    let spec = TraceSpec {
        ramp: args.ramp,
        allowable_error_m: args.allowable_error,
        seed: args.seed,
    };
    let rec = open_recorder(
        &args.record,
        &format!("recordings/twin_trace_{from}_{to}.rrd"),
    )?;
    let rows = {
        let mut sink = TwinRecorder::new(&rec, settings.dt_s);
        let bar = Bar::new(args.precision_frames.len(), "twin trace");
        ex::trace(
            &inputs,
            &settings,
            &from,
            &to,
            &args.precision_frames,
            &spec,
            &mut sink,
            &bar,
        )
        .map_err(|e| match e {
            ex::ExperimentError::Options(o) => Failure::bad(o.with_name(o.field.flag())),
            ex::ExperimentError::NotSpatial => Failure::bad(e),
            e => Failure::run(e),
        })?
    };
    if let Some(path) = &args.plot {
        crate::telemetry::plot::plot_trace_errors(path, &rows).map_err(Failure::run)?;
        eprintln!("plot: {}", path.display());
    }
    if args.json {
        print_json(&serde_json::json!({ "settings": settings.json(), "rows": rows }))?;
    } else {
        outln!("{}", ex::trace_markdown(&from, &to, &spec, &rows));
    }
    if let Some(path) = finish_recorder(rec)? {
        eprintln!("recording: {}", path.display());
    }
    Ok(())
}

pub fn audit(args: &TwinAuditArgs) -> Result<(), Failure> {
    let (inputs, settings) = twin_inputs(&args.files)?;
    let field = parse_obstacles(&args.obstacles)?;
    let arm = inputs.arm();
    let sequence =
        crate::planner::plan_file::read_sequence(&args.plan, arm.module_count(), arm.name())
            .map_err(Failure::bad)?;
    let crate::model::Arm::Spatial(chain) = arm else {
        return Err(Failure::bad("the twin needs a 3-RPS arm"));
    };
    // Each change runs until the arm stops, at most 5 stroke times.
    let changes = sequence.len().saturating_sub(1) as f64;
    announce_work(
        args.files.no_budget,
        changes * 5.0 * inputs.stroke_time_s() * settings.cpu_s_per_simulated_s(arm.module_count()),
        &format!(
            "{changes} changes of at most {} s, {}",
            5.0 * inputs.stroke_time_s(),
            settings.describe()
        ),
    )?;
    let checker = grid_checker(
        chain,
        (&args.obstacles, &field),
        CheckMode::default(),
        args.cells,
    )?;
    let grid_free: Vec<bool> = sequence
        .windows(2)
        .map(|w| !checker.check(&w[0], &w[1]).is_collision())
        .collect();
    let shapes = obstacles::shapes(&field, &checker.grid);
    let mut twin = Twin::new(inputs.model(&settings).map_err(Failure::run)?, &sequence[0])
        .map_err(Failure::run)?;
    twin.add_obstacles(&shapes);
    let rec = open_recorder(&args.record, "recordings/twin_audit.rrd")?;
    log_scene(&rec, &checker.grid, &checker.obstacles, &shapes).map_err(Failure::run)?;
    let steps = {
        let mut sink = TwinRecorder::new(&rec, twin.settings().dt_s);
        let timeout_s = 5.0 * inputs.stroke_time_s();
        let bar = Bar::new(sequence.len().saturating_sub(1), "twin audit");
        replay::audit(&mut twin, &sequence, &grid_free, timeout_s, &mut sink, &bar)
            .map_err(Failure::run)?
    };
    if args.json {
        print_json(&serde_json::json!({ "settings": settings.json(), "changes": steps }))?;
    } else {
        outln!("{}", audit_markdown(&steps));
    }
    if let Some(path) = finish_recorder(rec)? {
        eprintln!("recording: {}", path.display());
    }
    Ok(())
}

/// `dahm twin hold`: the holding margins over random configurations.
pub fn hold(args: &TwinHoldArgs) -> Result<(), Failure> {
    let (inputs, settings) = twin_inputs(&args.files)?;
    let configurations = count_in("--configurations", args.configurations, 1, 100_000)?;
    let model = inputs.model(&settings).map_err(Failure::run)?;
    let report = ex::holding_margins(&model, configurations).map_err(Failure::run)?;
    if args.json {
        return print_json(&report);
    }
    let w = &report.worst;
    outln!(
        "{} random configurations (seed {}) of {}: worst holding margin {:.1} % (m{}c{} {} in {}: needs {:.1} N, the supply gives {:.1} N); median of each configuration's worst {:.1} %; {} configurations overpower a cylinder; largest holding force {:.1} N (supply push {:.1} N, pull {:.1} N)",
        report.configurations,
        report.seed,
        args.files.model.display(),
        100.0 * w.margin,
        w.module,
        w.cylinder,
        if w.extended { "extended" } else { "retracted" },
        w.code,
        w.demand_n,
        w.capacity_n,
        100.0 * report.median_margin,
        report.failing,
        report.largest_demand_n,
        report.push_n,
        report.pull_n
    );
    Ok(())
}
