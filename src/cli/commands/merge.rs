//! `dahm merge PARTS… --json OUT`: the parts of a sharded study (see `crate::shard`)
//! back into the result the unsharded run writes.

use serde_json::Value;

use super::write_json;
use crate::cli::Failure;
use crate::cli::args::MergeArgs;
use crate::planner::experiments::{FigSet, Table1};
use crate::shard::{MergeError, Part, PartHeader, check_parts};
use crate::twin::experiments::StaticSweep;

pub fn run(args: &MergeArgs) -> Result<(), Failure> {
    let bad = |file: &std::path::Path, message: String| {
        Failure::bad(MergeError::File {
            file: file.display().to_string(),
            message,
        })
    };
    let mut parts: Vec<(String, PartHeader, Value)> = Vec::new();
    for path in &args.parts {
        let text =
            std::fs::read_to_string(path).map_err(|e| bad(path, format!("cannot read: {e}")))?;
        let part: Part<Value> = serde_json::from_str(&text).map_err(|e| {
            bad(
                path,
                format!("not a part written by --shard K/N --json ({e})"),
            )
        })?;
        parts.push((path.display().to_string(), part.dahm_part, part.result));
    }
    let headers: Vec<(String, PartHeader)> = parts
        .iter()
        .map(|(f, h, _)| (f.clone(), h.clone()))
        .collect();
    check_parts(&headers).map_err(Failure::bad)?;
    let kind = headers[0].1.kind.clone();
    let results =
        |parts: Vec<(String, PartHeader, Value)>| parts.into_iter().map(|(file, _, v)| (file, v));
    match kind.as_str() {
        "table1" => {
            let tables = results(parts)
                .map(|(file, v)| {
                    serde_json::from_value::<Table1>(v)
                        .map_err(|e| Failure::bad(format!("{file}: not a Table I part ({e})")))
                })
                .collect::<Result<Vec<_>, _>>()?;
            let merged = Table1::merge(tables).ok_or_else(|| Failure::bad(MergeError::Empty))?;
            write_json(&args.json, &merged)?;
        }
        "twin-static" => {
            let sweeps = results(parts)
                .map(|(file, v)| {
                    serde_json::from_value::<StaticSweep>(v)
                        .map_err(|e| Failure::bad(format!("{file}: not a twin static part ({e})")))
                })
                .collect::<Result<Vec<_>, _>>()?;
            write_json(&args.json, &StaticSweep::merge(sweeps))?;
        }
        "fig8" | "fig9" => {
            let sets = results(parts)
                .map(|(file, v)| {
                    serde_json::from_value::<Vec<FigSet>>(v)
                        .map_err(|e| Failure::bad(format!("{file}: not a figure part ({e})")))
                })
                .collect::<Result<Vec<_>, _>>()?;
            let points: Vec<_> = FigSet::merge(sets).iter().map(FigSet::point).collect();
            write_json(&args.json, &points)?;
        }
        other => {
            return Err(Failure::bad(format!(
                "{}: unknown study {other:?} (expected table1, fig8, fig9 or twin-static)",
                headers[0].0
            )));
        }
    }
    println!(
        "merged {} parts of {kind} ({} shards): {}",
        headers.len(),
        headers[0].1.shard.count,
        args.json.display()
    );
    Ok(())
}
