//! `dahm scenario schema|check` and `dahm run`.

use super::{print_json, write_json};
use crate::cli::outln;
use std::path::Path;

use super::{finish_recorder, open_recorder};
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
        let result = sc::run(l, &rec, Some(&args.out))
            .map_err(|e| Failure::run(format!("{}: {e}", l.path.display())))?;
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
