//! `dahm scenario schema|check` and `dahm run`.

use super::{print_json, write_json};
use crate::cli::outln;
use std::path::Path;

use super::{announce_work, check_work, finish_recorder, open_recorder};
use crate::cli::Failure;
use crate::cli::args::RunArgs;
use crate::scenario::{self as sc};

pub fn schema() -> Result<(), Failure> {
    print_json(&sc::json_schema())?;
    Ok(())
}

pub fn check(file: &Path) -> Result<(), Failure> {
    let l = sc::load(file).map_err(Failure::bad)?;
    outln!(
        "{}: ok ({}, {} modules)",
        file.display(),
        l.model.arm.name(),
        l.model.arm.module_count()
    );
    Ok(())
}

pub fn run(args: &RunArgs) -> Result<(), Failure> {
    // Validate every scenario before running any.
    let loaded: Vec<sc::Loaded> = args
        .scenarios
        .iter()
        .map(|p| sc::load(p).map_err(Failure::bad))
        .collect::<Result<_, _>>()?;
    // The work known before any starts: every scenario's plans and twin change.
    let (cpu_s, what) = loaded.iter().map(sc::run::estimated_cpu_s).fold(
        (0.0, Vec::new()),
        |(total, mut whats), (cpu_s, what)| {
            whats.push(what);
            (total + cpu_s, whats)
        },
    );
    announce_work(args.no_budget, cpu_s, &what.join("; "))?;
    let mut failures = Vec::new();
    outln!("{}", sc::run::RESULT_TABLE_HEADER);
    for l in &loaded {
        let s = &l.scenario;
        eprintln!("running {} ...", s.name);
        let mut record = args.record.clone();
        if !s.outputs.recording {
            record.no_record = true;
            record.save = None;
        }
        // Beside the scenario's JSON and plots.
        let default_recording = args.out.join(format!("{}.rrd", s.name));
        let rec = open_recorder(&record, &default_recording.to_string_lossy())?;
        let mut approve = |cpu_s: f64, what: &str| check_work(args.no_budget, cpu_s, what);
        let result = sc::run::run_with(l, &rec, Some(&args.out), &mut approve).map_err(|e| {
            let line = format!("{}: {e}", l.path.display());
            match e {
                sc::run::RunError::Refused(_) => Failure::bad(line),
                _ => Failure::run(line),
            }
        })?;
        let recording = finish_recorder(rec)?;
        if s.outputs.json {
            write_json(&args.out.join(format!("{}.json", s.name)), &result)?;
        }
        outln!("{}", result.rows());
        if let Some(path) = recording {
            eprintln!("  recording: {}", path.display());
        }
        if !result.violations.is_empty() {
            failures.push(format!("{}: {}", s.name, result.violations.join("; ")));
        }
    }
    if failures.is_empty() {
        Ok(())
    } else {
        Err(Failure::run(format!(
            "expectations violated: {}",
            failures.join(" | ")
        )))
    }
}
