//! `dahm twin schedule`: a valve schedule for one change, or for the changes `dahm bench
//! twin` compares (library code in `twin::schedule`), printed as tables, with JSON.

use super::{Bar, announce_work, count_in, parse_code, print_json, twin_inputs};
use crate::cli::Failure;
use crate::cli::args::TwinScheduleArgs;
use crate::cli::outln;
use crate::planner::experiments::Progress as _;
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
    let changes = match (&args.from, &args.to, args.compare) {
        (Some(from), Some(to), None) => vec![(
            parse_code(inputs.arm(), "--from", from)?,
            parse_code(inputs.arm(), "--to", to)?,
        )],
        (None, None, Some(k)) => compared_transitions(n, count_in("--compare", k, 0, 1000)?, 1),
        _ => {
            return Err(Failure::bad(
                "expected --from A --to B, or --compare N (the changes dahm bench twin compares)",
            ));
        }
    };
    let stroke_time = inputs.stroke_time_s();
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
    if !inputs.calibrated() {
        eprintln!(
            "note: {} not found; using the uncalibrated default flow settings",
            inputs.calibration_path().display()
        );
    }
    let model = inputs.model(&settings).map_err(Failure::run)?;
    if args.compare.is_none() {
        let (from, to) = &changes[0];
        let s =
            schedule::schedule(&model, from, to, stroke_time, &options).map_err(Failure::run)?;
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
