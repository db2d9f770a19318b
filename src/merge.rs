//! `dahm merge`'s library half: the parts of a sharded study (`crate::shard`) verified
//! item by item and joined into the result the unsharded run writes. A part is a file
//! someone may have edited, truncated or produced with another build, so nothing in it
//! is trusted: the headers must make one complete set of shards (`shard::check_parts`),
//! and every study's items must be exactly its shard's share (unique indices, each in
//! the shard, none missing), with valid configuration codes and known case names. Every
//! refusal is one short line naming the part, the item and the field.
//!
//! The CLI reads the files (bounded in size before reading) and writes the result; this
//! module only sees texts, so the fuzz target drives exactly what `dahm merge` runs.

use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::kinematics::Code;
use crate::planner::bench::{IkGapSamples, ProblemRecord};
use crate::planner::experiments::{Case, FigSet, Figure, Table1};
use crate::shard::{MergeError, Part, PartHeader, Shard, check_parts};
use crate::twin::experiments::{BenchTwin, DynamicsStudy, StaticSweep};
use crate::twin::experiments::{DYNAMICS_CASES, TransitionDelta};

/// The studies `dahm merge` joins.
pub const KINDS: &str = "table1, fig8, fig9, ik-gap, bench-twin, bench-dynamics or twin-static";

/// Most parts [`split_parts`] makes of one input.
pub const MAX_SPLIT_PARTS: usize = 4;

/// The parts in one byte string (the fuzz target's and the corpus test's input): pieces
/// separated by ASCII record separators (0x1E), at most [`MAX_SPLIT_PARTS`], named
/// `part0.json`, `part1.json`, ….
pub fn split_parts(data: &[u8]) -> Vec<(String, String)> {
    data.split(|b| *b == 0x1E)
        .take(MAX_SPLIT_PARTS)
        .enumerate()
        .map(|(k, piece)| {
            (
                format!("part{k}.json"),
                String::from_utf8_lossy(piece).into_owned(),
            )
        })
        .collect()
}

/// A merged study: its kind, how many shards it had, and the result as the unsharded
/// run writes it.
#[derive(Debug, Clone)]
pub struct Merged {
    pub kind: String,
    pub shards: usize,
    pub result: Value,
}

/// Verify and join `parts` (file name, file text).
pub fn merge_texts(parts: &[(String, String)]) -> Result<Merged, MergeError> {
    let mut read: Vec<(String, PartHeader, Value)> = Vec::new();
    let mut provenances = Vec::new();
    for (file, text) in parts {
        let value: Value = serde_json::from_str(text)
            .map_err(|e| file_error(file, format!("not JSON ({})", clip(&e.to_string(), 100))))?;
        if value.get("dahm_part").is_none() {
            return Err(file_error(
                file,
                "not a part: no dahm_part header (an unsharded result? parts are written by --shard K/N --json)".to_owned(),
            ));
        }
        // What the part says of its build and settings (parts of older builds have none).
        if let Some(p) = value
            .get("provenance")
            .cloned()
            .and_then(|p| serde_json::from_value::<crate::provenance::Provenance>(p).ok())
        {
            provenances.push((file.clone(), p));
        }
        let part: Part<Value> = serde_json::from_value(value).map_err(|e| {
            file_error(
                file,
                format!(
                    "not a part written by --shard K/N --json ({})",
                    clip(&e.to_string(), 100)
                ),
            )
        })?;
        read.push((file.clone(), part.dahm_part, part.result));
    }
    let headers: Vec<(String, PartHeader)> = read
        .iter()
        .map(|(f, h, _)| (f.clone(), h.clone()))
        .collect();
    // The field that differs, when the parts say; then the headers.
    crate::shard::check_provenances(&provenances)?;
    check_parts(&headers)?;
    let kind = headers[0].1.kind.clone();
    let shards = headers[0].1.shard.count;
    let result = match kind.as_str() {
        "table1" => to_value(merge_table1(typed(read, "a Table I part")?)?),
        "twin-static" => to_value(merge_static(typed(read, "a twin static part")?)?),
        "bench-twin" => to_value(merge_bench_twin(typed(read, "a bench twin part")?)?),
        "bench-dynamics" => to_value(merge_dynamics(typed(read, "a bench dynamics part")?)?),
        "ik-gap" => {
            let arms = merge_ik_gap(typed(read, "an ik-gap part")?)?;
            to_value(arms.iter().map(IkGapSamples::summary).collect::<Vec<_>>())
        }
        "fig8" | "fig9" => {
            let fig = if kind == "fig8" {
                Figure::PrecisionFrames
            } else {
                Figure::Ramp
            };
            let sets = merge_figure(fig, &kind, typed(read, "a figure part")?)?;
            to_value(sets.iter().map(FigSet::point).collect::<Vec<_>>())
        }
        other => {
            return Err(file_error(
                &headers[0].0,
                format!(
                    "dahm_part.kind: unknown study {:?} (expected {KINDS})",
                    clip(other, 40)
                ),
            ));
        }
    };
    Ok(Merged {
        kind,
        shards,
        result,
    })
}

/// A part, its shard and its result.
struct Typed<T> {
    file: String,
    shard: Shard,
    result: T,
}

fn typed<T: DeserializeOwned>(
    parts: Vec<(String, PartHeader, Value)>,
    what: &str,
) -> Result<Vec<Typed<T>>, MergeError> {
    parts
        .into_iter()
        .map(|(file, header, v)| match serde_json::from_value::<T>(v) {
            Ok(result) => Ok(Typed {
                file,
                shard: header.shard,
                result,
            }),
            Err(e) => Err(file_error(
                &file,
                format!("result: not {what} ({})", clip(&e.to_string(), 100)),
            )),
        })
        .collect()
}

fn to_value(v: impl serde::Serialize) -> Value {
    // Serialising our own result types cannot fail (string keys, finite numbers from
    // JSON); a failure would show as null rather than a panic.
    serde_json::to_value(v).unwrap_or(Value::Null)
}

fn file_error(file: &str, message: String) -> MergeError {
    MergeError::File {
        file: clip(file, 80),
        message,
    }
}

/// `text`, cut to `n` characters (with an ellipsis) so that every message stays short.
fn clip(text: &str, n: usize) -> String {
    if text.chars().count() <= n {
        text.to_owned()
    } else {
        format!("{}…", text.chars().take(n).collect::<String>())
    }
}

/// How many of `0..total` shard `shard` holds.
fn share_len(shard: Shard, total: usize) -> usize {
    if total > shard.index {
        (total - shard.index - 1) / shard.count + 1
    } else {
        0
    }
}

/// One list of items across the parts: (file, shard, the items' indices).
type Lists<'a> = Vec<(&'a str, Shard, Vec<usize>)>;

/// Check that every part's indices of `what` are exactly its shard's share of
/// `0..total`: `total` when the study states it, else one more than the largest index
/// any part holds (a missing last item is then undetectable, every other one is found).
fn check_shares(what: &str, lists: &Lists, total: Option<usize>) -> Result<(), MergeError> {
    let total = total.unwrap_or_else(|| {
        lists
            .iter()
            .flat_map(|l| l.2.iter())
            .max()
            .map_or(0, |m| m.saturating_add(1))
    });
    for (file, shard, indices) in lists {
        let bad = |message: String| file_error(file, format!("{what}: {message}"));
        let mut sorted = indices.clone();
        sorted.sort_unstable();
        if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
            return Err(bad(format!("index {} twice", w[0])));
        }
        if let Some(&i) = sorted.iter().find(|&&i| i >= total) {
            return Err(bad(format!("index {i} is not below the {total} items")));
        }
        if let Some(&i) = sorted.iter().find(|&&i| !shard.includes(i)) {
            return Err(bad(format!("index {i} is not in shard {shard}")));
        }
        let share = share_len(*shard, total);
        if sorted.len() != share {
            let missing = shard
                .indices(total)
                .find(|i| sorted.binary_search(i).is_err())
                .unwrap_or(total);
            return Err(bad(format!(
                "index {missing} is missing ({} of shard {shard}'s {share} items)",
                sorted.len()
            )));
        }
    }
    Ok(())
}

/// A configuration code of `modules` modules, or why not (for item `what`).
fn check_code(file: &str, what: &str, text: &str, modules: usize) -> Result<(), MergeError> {
    Code::parse_for(text, modules)
        .map(|_| ())
        .map_err(|e| file_error(file, format!("{what}: {}", clip(&e.to_string(), 120))))
}

/// The module count every code of a study without a fixed arm must share: the one already
/// fixed in `n`, or else that of `text`, the study's first code, which must itself parse.
fn module_count(
    n: &mut Option<usize>,
    file: &str,
    what: &str,
    text: &str,
) -> Result<usize, MergeError> {
    if let Some(m) = *n {
        return Ok(m);
    }
    let m = text
        .parse::<Code>()
        .map(|c| c.len())
        .map_err(|e| file_error(file, format!("{what}: {}", clip(&e.to_string(), 120))))?;
    Ok(*n.insert(m))
}

/// A plan's codes (start, target configuration, sequence): each of `n` modules, and a
/// non-empty sequence from the start.
fn check_plan(
    file: &str,
    what: &str,
    (start, target, sequence): (&str, &str, &[String]),
    n: usize,
) -> Result<(), MergeError> {
    check_code(file, &format!("{what}.start"), start, n)?;
    check_code(file, &format!("{what}.target_config"), target, n)?;
    if sequence.is_empty() {
        return Err(file_error(
            file,
            format!("{what}.sequence: empty (a plan starts at its start)"),
        ));
    }
    for (k, c) in sequence.iter().enumerate() {
        check_code(file, &format!("{what}.sequence[{k}]"), c, n)?;
    }
    Ok(())
}

/// A planned problem's codes, as [`check_plan`].
fn check_problem(file: &str, what: &str, p: &ProblemRecord, n: usize) -> Result<(), MergeError> {
    check_plan(file, what, (&p.start, &p.target_config, &p.sequence), n)
}

fn case_named(name: &str) -> Option<Case> {
    Case::ALL.into_iter().find(|c| c.name() == name)
}

fn case_modules(case: Case) -> Result<usize, MergeError> {
    case.model()
        .map(|m| m.arm.module_count())
        .map_err(|e| file_error("the built-in case model", e.to_string()))
}

/// A part's problem count and seed are the first part's.
fn same_problems(
    file: &str,
    (problems, seed): (usize, u64),
    (first_problems, first_seed): (usize, u64),
    first: &str,
) -> Result<(), MergeError> {
    if (problems, seed) == (first_problems, first_seed) {
        return Ok(());
    }
    Err(file_error(
        file,
        format!(
            "problems/seed: {problems} of seed {seed}, but {first_problems} of seed {first_seed} in {}",
            clip(first, 80)
        ),
    ))
}

fn merge_table1(parts: Vec<Typed<Table1>>) -> Result<Table1, MergeError> {
    let (problems, seed) = (parts[0].result.problems, parts[0].result.seed);
    for p in &parts {
        same_problems(
            &p.file,
            (p.result.problems, p.result.seed),
            (problems, seed),
            &parts[0].file,
        )?;
        for name in p.result.cells.keys() {
            if case_named(name).is_none() {
                return Err(file_error(
                    &p.file,
                    format!(
                        "cells.{}: not a case (expected 2d_crosses, 2d_free, 3d_crosses, 3d_free)",
                        clip(name, 40)
                    ),
                ));
            }
        }
    }
    for case in Case::ALL {
        let n = case_modules(case)?;
        for method in ["rfc", "ga"] {
            let what = format!("cells.{}.{method}.problems", case.name());
            let mut lists: Lists = Vec::new();
            for p in &parts {
                let cell = p
                    .result
                    .cells
                    .get(case.name())
                    .ok_or_else(|| file_error(&p.file, format!("cells: no {}", case.name())))?;
                let records = if method == "rfc" {
                    &cell.rfc.problems
                } else {
                    &cell.ga.problems
                };
                for r in records {
                    check_problem(&p.file, &format!("{what}[index {}]", r.index), r, n)?;
                }
                lists.push((&p.file, p.shard, records.iter().map(|r| r.index).collect()));
            }
            check_shares(&what, &lists, Some(problems))?;
        }
    }
    Table1::merge(parts.into_iter().map(|p| p.result).collect()).ok_or(MergeError::Empty)
}

fn merge_static(parts: Vec<Typed<StaticSweep>>) -> Result<StaticSweep, MergeError> {
    let mut n = None;
    let mut seen = std::collections::BTreeMap::new();
    let held: usize = parts.iter().map(|p| p.result.settled.len()).sum();
    for p in &parts {
        let s = &p.result;
        if s.codes != s.settled.len() {
            return Err(file_error(
                &p.file,
                format!("codes: {} but {} settled", s.codes, s.settled.len()),
            ));
        }
        // The sweep is split by position in the code set: each part holds its shard's
        // share of all the codes the parts hold together.
        let share = share_len(p.shard, held);
        if s.settled.len() != share {
            return Err(file_error(
                &p.file,
                format!(
                    "settled: {} codes, but shard {}'s share of the {held} the parts hold is {share}",
                    s.settled.len(),
                    p.shard
                ),
            ));
        }
        for (k, c) in s.settled.iter().enumerate() {
            let what = format!("settled[{k}].code");
            let modules = module_count(&mut n, &p.file, &what, &c.code)?;
            check_code(&p.file, &what, &c.code, modules)?;
            if let Some(other) = seen.insert(c.code.clone(), p.file.clone()) {
                return Err(file_error(
                    &p.file,
                    format!("{what}: {} is also in {}", c.code, clip(&other, 80)),
                ));
            }
        }
    }
    Ok(StaticSweep::merge(
        parts.into_iter().map(|p| p.result).collect(),
    ))
}

/// The transitions' codes of a bench twin part: all of one module count.
fn check_transitions(
    file: &str,
    what: &str,
    transitions: &[TransitionDelta],
    n: &mut Option<usize>,
) -> Result<Vec<usize>, MergeError> {
    for t in transitions {
        let item = format!("{what}[index {}]", t.index);
        let modules = module_count(n, file, &format!("{item}.from"), &t.from)?;
        check_code(file, &format!("{item}.from"), &t.from, modules)?;
        check_code(file, &format!("{item}.to"), &t.to, modules)?;
    }
    Ok(transitions.iter().map(|t| t.index).collect())
}

fn merge_bench_twin(parts: Vec<Typed<BenchTwin>>) -> Result<BenchTwin, MergeError> {
    let first = &parts[0];
    let shape = |b: &BenchTwin| {
        (
            b.comparison.is_some(),
            b.converged
                .as_ref()
                .map(|c| (c.solver_iterations, c.pgs_iterations, c.precision.clone())),
            b.sensitivity.as_ref().map(|s| s.gravity_ppm),
        )
    };
    let mut n = None;
    let mut rows: Lists = Vec::new();
    let mut lists: [Lists; 4] = Default::default();
    for p in &parts {
        let b = &p.result;
        if shape(b) != shape(&first.result) {
            return Err(file_error(
                &p.file,
                format!(
                    "comparison/converged/sensitivity: not the studies of {}",
                    clip(&first.file, 80)
                ),
            ));
        }
        rows.push((
            &p.file,
            p.shard,
            b.settings.iter().map(|r| r.index).collect(),
        ));
        let studies = [
            b.comparison
                .as_ref()
                .map(|c| ("comparison", &c.transitions)),
            b.converged
                .as_ref()
                .map(|c| ("converged.flags", &c.flags.transitions)),
            b.converged
                .as_ref()
                .map(|c| ("converged.other", &c.other.transitions)),
            b.sensitivity
                .as_ref()
                .map(|s| ("sensitivity", &s.comparison.transitions)),
        ];
        for (list, study) in lists.iter_mut().zip(studies) {
            if let Some((what, t)) = study {
                let indices =
                    check_transitions(&p.file, &format!("{what}.transitions"), t, &mut n)?;
                list.push((&p.file, p.shard, indices));
            }
        }
    }
    check_shares("settings", &rows, None)?;
    for (what, list) in [
        "comparison",
        "converged.flags",
        "converged.other",
        "sensitivity",
    ]
    .iter()
    .zip(&lists)
    {
        check_shares(&format!("{what}.transitions"), list, None)?;
    }
    Ok(BenchTwin::merge(
        parts.into_iter().map(|p| p.result).collect(),
    ))
}

fn merge_dynamics(parts: Vec<Typed<DynamicsStudy>>) -> Result<DynamicsStudy, MergeError> {
    let (problems, seed) = (parts[0].result.problems, parts[0].result.seed);
    let mut n = None;
    for p in &parts {
        same_problems(
            &p.file,
            (p.result.problems, p.result.seed),
            (problems, seed),
            &parts[0].file,
        )?;
        for r in &p.result.records {
            if !DYNAMICS_CASES.iter().any(|c| c.name() == r.case) {
                return Err(file_error(
                    &p.file,
                    format!(
                        "records[{}].case: {:?} is not a case of the study (3d_crosses, 3d_free, 3d_scatter)",
                        r.index,
                        clip(&r.case, 20)
                    ),
                ));
            }
            let what = format!("records[{} {:?} {}]", clip(&r.case, 20), r.method, r.index);
            let modules = module_count(&mut n, &p.file, &format!("{what}.start"), &r.start)?;
            check_plan(
                &p.file,
                &what,
                (&r.start, &r.target_config, &r.sequence),
                modules,
            )?;
        }
    }
    // Each part holds exactly its shard's share of every case and method.
    let files: Vec<String> = parts.iter().map(|p| p.file.clone()).collect();
    for case in DYNAMICS_CASES {
        for method in [crate::planner::Method::Rfc, crate::planner::Method::Ga] {
            let lists: Lists = parts
                .iter()
                .map(|p| {
                    (
                        p.file.as_str(),
                        p.shard,
                        p.result
                            .records
                            .iter()
                            .filter(|r| r.case == case.name() && r.method == method)
                            .map(|r| r.index)
                            .collect(),
                    )
                })
                .collect();
            let what = format!("records of {} {method:?}", case.name());
            check_shares(&what, &lists, Some(problems))?;
        }
    }
    DynamicsStudy::merge(parts.into_iter().map(|p| p.result).collect())
        .map_err(|message| file_error(&files.join(", "), message))
}

fn merge_ik_gap(parts: Vec<Typed<Vec<IkGapSamples>>>) -> Result<Vec<IkGapSamples>, MergeError> {
    let known =
        |a: &IkGapSamples| (a.kind == "vgt" || a.kind == "rps") && (1..=64).contains(&a.modules);
    let arms = |p: &Typed<Vec<IkGapSamples>>| -> Vec<(String, usize)> {
        p.result
            .iter()
            .map(|a| (a.kind.clone(), a.modules))
            .collect()
    };
    let first_arms = arms(&parts[0]);
    for p in &parts {
        for a in &p.result {
            if !known(a) {
                return Err(file_error(
                    &p.file,
                    format!(
                        "{}{}: not an arm of the study (vgt or rps, 1..=64 modules)",
                        clip(&a.kind, 20),
                        a.modules
                    ),
                ));
            }
        }
        let mine = arms(p);
        let mut unique = mine.clone();
        unique.sort();
        unique.dedup();
        if unique.len() != mine.len() || mine != first_arms {
            return Err(file_error(
                &p.file,
                format!("arms: not those of {}, once each", clip(&parts[0].file, 80)),
            ));
        }
    }
    for (kind, modules) in &first_arms {
        let lists: Lists = parts
            .iter()
            .map(|p| {
                let arm = p
                    .result
                    .iter()
                    .find(|a| &a.kind == kind && a.modules == *modules);
                (
                    p.file.as_str(),
                    p.shard,
                    arm.map(|a| a.samples.iter().map(|s| s.index).collect())
                        .unwrap_or_default(),
                )
            })
            .collect();
        check_shares(&format!("{kind}{modules}.samples"), &lists, None)?;
    }
    Ok(IkGapSamples::merge(
        parts.into_iter().map(|p| p.result).collect(),
    ))
}

fn merge_figure(
    fig: Figure,
    kind: &str,
    parts: Vec<Typed<Vec<FigSet>>>,
) -> Result<Vec<FigSet>, MergeError> {
    let cases = [Case::PlanarCrosses, Case::SpatialCrosses];
    let expected: Vec<(&str, usize)> = cases
        .iter()
        .flat_map(|c| fig.xs().into_iter().map(move |x| (c.name(), x)))
        .collect();
    for p in &parts {
        let points: Vec<(&str, usize)> = p.result.iter().map(|s| (s.case.as_str(), s.x)).collect();
        for (case, x) in &points {
            if !expected.contains(&(case, *x)) {
                return Err(file_error(
                    &p.file,
                    format!(
                        "point ({}, x = {x}): not a point of {kind} (crosses cases, x in {:?})",
                        clip(case, 20),
                        fig.xs()
                    ),
                ));
            }
        }
        let mut sorted = points.clone();
        sorted.sort();
        sorted.dedup();
        if sorted.len() != points.len() || sorted.len() != expected.len() {
            return Err(file_error(
                &p.file,
                format!(
                    "points: {} distinct of {}, but {kind} has {} (each once)",
                    sorted.len(),
                    points.len(),
                    expected.len()
                ),
            ));
        }
    }
    for (case, x) in &expected {
        let n = case_modules(case_named(case).unwrap_or(Case::PlanarCrosses))?;
        let what = format!("point ({case}, x = {x}).problems");
        let mut lists: Lists = Vec::new();
        for p in &parts {
            let set = p.result.iter().find(|s| s.case == *case && s.x == *x);
            let records = set.map(|s| s.problems.as_slice()).unwrap_or_default();
            for r in records {
                check_problem(&p.file, &format!("{what}[index {}]", r.index), r, n)?;
            }
            lists.push((&p.file, p.shard, records.iter().map(|r| r.index).collect()));
        }
        check_shares(&what, &lists, None)?;
    }
    Ok(FigSet::merge(parts.into_iter().map(|p| p.result).collect()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lists(parts: &[(u32, Vec<usize>)], count: usize) -> Lists<'static> {
        parts
            .iter()
            .map(|(k, v)| {
                (
                    "p.json",
                    Shard {
                        index: *k as usize,
                        count,
                    },
                    v.clone(),
                )
            })
            .collect()
    }

    #[test]
    fn shares_are_exactly_each_shards_items() {
        let ok = lists(&[(0, vec![0, 2, 4]), (1, vec![3, 1])], 2);
        assert_eq!(check_shares("x", &ok, Some(5)), Ok(()));
        assert_eq!(check_shares("x", &ok, None), Ok(()));
        let err = |l: &Lists, total| check_shares("x", l, total).unwrap_err().to_string();
        // Emptied, duplicated, out of range, in the wrong shard.
        let emptied = lists(&[(0, vec![0, 2, 4]), (1, vec![])], 2);
        assert_eq!(
            err(&emptied, Some(5)),
            "p.json: x: index 1 is missing (0 of shard 1/2's 2 items)"
        );
        assert_eq!(
            err(&emptied, None),
            "p.json: x: index 1 is missing (0 of shard 1/2's 2 items)"
        );
        let twice = lists(&[(0, vec![0, 2, 2, 4]), (1, vec![1, 3])], 2);
        assert_eq!(err(&twice, Some(5)), "p.json: x: index 2 twice");
        let beyond = lists(&[(0, vec![0, 2, 4, 6]), (1, vec![1, 3])], 2);
        assert_eq!(
            err(&beyond, Some(5)),
            "p.json: x: index 6 is not below the 5 items"
        );
        let wrong = lists(&[(0, vec![0, 1, 4]), (1, vec![1, 3])], 2);
        assert_eq!(
            err(&wrong, Some(5)),
            "p.json: x: index 1 is not in shard 0/2"
        );
        assert_eq!(share_len(Shard { index: 3, count: 4 }, 3), 0);
        assert_eq!(share_len(Shard { index: 1, count: 4 }, 10), 3);
        // An index near the largest usize neither overflows nor allocates.
        let huge = lists(&[(0, vec![usize::MAX - 1])], 1);
        assert!(err(&huge, None).contains("index 0 is missing"));
    }
}
