//! The study behind `dahm bench twin`: each engine's cost (real-time factor on one
//! thread, CPU time) and static fidelity, the flags' settings against the other engine on
//! the compared transitions, both against the rapier model solved to convergence, and
//! the flags' settings against themselves under a tiny change of gravity (the floor
//! under every comparison). The CLI only parses the flags into a [`BenchTwinSpec`],
//! calls [`bench_twin`] and prints [`BenchTwin::markdown`].

use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::static_sweep;
use crate::kinematics::Code;
use crate::table::markdown_table;
use crate::twin::inputs::TwinInputs;
use crate::twin::replay::{NoSink, TransitionRun, run_from_rest, run_transition};
use crate::twin::{Engine, RAPIER_PRECISION, Twin, TwinError, TwinModel, TwinSettings};

fn legacy_engine() -> Engine {
    Engine::Rapier
}

/// One solver setting's measured cost and accuracy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolverRow {
    /// The setting's position in the measured list.
    pub index: usize,
    /// What integrated the arm (rows written before the reduced engine are rapier's).
    #[serde(default = "legacy_engine")]
    pub engine: Engine,
    pub solver_iterations: usize,
    pub pgs_iterations: usize,
    pub warmstart_joints: bool,
    pub stabilization_iterations: usize,
    /// Least thread CPU time of a 2.5 s 333 -> 666 run, ms (the field keeps its name).
    pub cpu_ms: f64,
    pub real_time_factor: f64,
    pub us_per_step: f64,
    pub static_codes: usize,
    pub worst_frame_error_m: f64,
    pub worst_frame_error_rad: f64,
    pub worst_closure_drift_m: f64,
    /// 333 -> 666, module 1 cylinder 2 (the paper's worst cylinder).
    pub m1c2_max_dev: f64,
    pub m1c2_start_delay_s: Option<f64>,
}

/// The rapier settings `dahm bench twin --sweep` measures: (solver iterations, PGS
/// iterations, warm-started joints, relax iterations), from 1 x 1 to 16 x 1.
pub fn solver_grid(base: TwinSettings) -> Vec<TwinSettings> {
    [
        (1, 1, false, 1),
        (2, 1, false, 1),
        (4, 1, false, 1),
        (8, 1, false, 1),
        (16, 1, false, 1),
        (2, 4, false, 1),
        (4, 2, true, 0),
        (4, 3, true, 0),
        (5, 2, true, 0),
        (6, 1, true, 0),
        (8, 1, true, 1),
    ]
    .into_iter()
    .map(|(it, pgs, ws, relax)| TwinSettings {
        solver_iterations: it,
        pgs_iterations: pgs,
        warmstart_joints: ws,
        stabilization_iterations: relax,
        engine: Engine::Rapier,
        ..base
    })
    .collect()
}

/// What `dahm bench twin` writes: the measured settings (the flags', and the other
/// engine's defaults beside them), the flags' settings against the other engine on the
/// compared transitions, both against the converged rapier model, and the flags'
/// settings against themselves under a tiny change of gravity. A shard's part holds its
/// settings rows and transitions; `merge` joins the parts into the unsharded result
/// (timings are each shard's machine's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchTwin {
    pub settings: Vec<SolverRow>,
    /// The rows (by `index`) of the flags' settings and of the other engine's defaults.
    #[serde(default)]
    pub flags_row: Option<usize>,
    #[serde(default)]
    pub other_row: Option<usize>,
    /// The other engine's defaults as they ran.
    #[serde(default)]
    pub other: Option<serde_json::Value>,
    /// The flags' settings against the other engine's defaults.
    pub comparison: Option<FidelityComparison>,
    /// Both the flags' settings and the other engine against the rapier model run with
    /// many more solver iterations (`--converged N`): how far each is from the solution
    /// both approximate.
    #[serde(default)]
    pub converged: Option<ConvergedCheck>,
    /// The flags' settings against themselves under gravity changed by a few parts per
    /// million (`--sensitivity PPM`): how far a negligible change of the model moves its
    /// results.
    #[serde(default)]
    pub sensitivity: Option<SensitivityCheck>,
}

/// The flags' settings against themselves with gravity scaled by 1 + `gravity_ppm` / 10^6.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensitivityCheck {
    pub gravity_ppm: usize,
    pub comparison: FidelityComparison,
}

/// `settings` with gravity scaled by 1 + `ppm` / 10^6.
pub fn perturbed_gravity(settings: TwinSettings, ppm: usize) -> TwinSettings {
    TwinSettings {
        gravity_m_per_s2: settings.gravity_m_per_s2 * (1.0 + ppm as f64 * 1e-6),
        ..settings
    }
}

fn one() -> usize {
    1
}

fn f32_name() -> String {
    "f32".to_owned()
}

/// The flags' settings and the other engine's defaults, each against a converged run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvergedCheck {
    /// What solved the converged run (results written before the choice: rapier).
    #[serde(default = "legacy_engine")]
    pub engine: Engine,
    /// Solver iterations (the reduced engine's substeps) and PGS passes of the converged
    /// run (otherwise that engine's defaults).
    pub solver_iterations: usize,
    #[serde(default = "one")]
    pub pgs_iterations: usize,
    /// The rapier world's floating-point type in the build that ran it: f32 or f64.
    #[serde(default = "f32_name")]
    pub precision: String,
    /// Whether the converged run warm-started its joint impulses from the previous
    /// substep (rapier's `warmstart_joints`; off in results written before the flag).
    #[serde(default)]
    pub warmstart_joints: bool,
    pub flags: FidelityComparison,
    /// The other engine's defaults (results written before the reduced engine was the
    /// default call it the reference).
    #[serde(alias = "reference")]
    pub other: FidelityComparison,
}

impl BenchTwin {
    /// The parts of every shard joined in index order.
    pub fn merge(parts: Vec<BenchTwin>) -> Self {
        let mut settings = Vec::new();
        let mut transitions = Vec::new();
        let mut compared = false;
        // The first part's converged check (its settings) with every part's transitions.
        type Converged = (ConvergedCheck, Vec<TransitionDelta>, Vec<TransitionDelta>);
        let mut converged: Option<Converged> = None;
        let mut sensitivity: Option<(usize, Vec<TransitionDelta>)> = None;
        let (mut flags_row, mut other_row, mut other) = (None, None, None);
        for p in parts {
            flags_row = flags_row.or(p.flags_row);
            other_row = other_row.or(p.other_row);
            other = other.or(p.other);
            settings.extend(p.settings);
            if let Some(c) = p.comparison {
                compared = true;
                transitions.extend(c.transitions);
            }
            if let Some(c) = p.sensitivity {
                sensitivity
                    .get_or_insert_with(|| (c.gravity_ppm, vec![]))
                    .1
                    .extend(c.comparison.transitions);
            }
            if let Some(c) = p.converged {
                let entry = converged.get_or_insert_with(|| (c.clone(), vec![], vec![]));
                entry.1.extend(c.flags.transitions);
                entry.2.extend(c.other.transitions);
            }
        }
        settings.sort_by_key(|r| r.index);
        BenchTwin {
            settings,
            flags_row,
            other_row,
            other,
            comparison: compared.then(|| FidelityComparison::from_transitions(transitions)),
            converged: converged.map(|(c, flags, other)| ConvergedCheck {
                flags: FidelityComparison::from_transitions(flags),
                other: FidelityComparison::from_transitions(other),
                ..c
            }),
            sensitivity: sensitivity.map(|(gravity_ppm, t)| SensitivityCheck {
                gravity_ppm,
                comparison: FidelityComparison::from_transitions(t),
            }),
        }
    }
}

/// Simulated seconds of 33...3 -> 66...6 each timed run covers.
pub const BENCH_DURATION_S: f64 = 2.5;

/// Real-time factor (fastest of `repeats` runs of [`BENCH_DURATION_S`] of 333 -> 666)
/// and static fidelity over the codes of `codes`, for each of `settings` that `shard`
/// includes (timings are of the machine that runs the shard).
pub fn solver_sweep(
    inputs: &TwinInputs,
    settings: &[TwinSettings],
    repeats: usize,
    codes: &super::CodeSet,
    shard: crate::shard::Shard,
    progress: &dyn crate::planner::experiments::Progress,
) -> Result<Vec<SolverRow>, TwinError> {
    let n = inputs.arm().module_count();
    let (from, to) = (Code::uniform(n, 2), Code::uniform(n, 5));
    let mut rows = Vec::new();
    for index in shard.indices(settings.len()) {
        let s = settings[index];
        let model = inputs.model(&s)?;
        let mut cpu = f64::INFINITY;
        let mut run = None;
        for _ in 0..repeats.max(1) {
            let mut twin = Twin::new(Arc::clone(&model), &from)?;
            let t0 = cpu_time::ThreadTime::now();
            let r = run_transition(
                &mut twin,
                &from,
                &to,
                inputs.stroke_time_s(),
                BENCH_DURATION_S,
                &mut NoSink,
            )?;
            cpu = cpu.min(t0.elapsed().as_secs_f64());
            run = Some(r);
        }
        let Some(run) = run else { continue };
        let m1c2 = run
            .cylinders
            .iter()
            .find(|c| c.module == 1 && c.cylinder == 2)
            .copied();
        let sweep = static_sweep(
            &model,
            codes,
            0.5,
            crate::shard::Shard::WHOLE,
            &crate::planner::experiments::Silent,
        )?;
        rows.push(SolverRow {
            index,
            engine: s.engine,
            solver_iterations: s.solver_iterations,
            pgs_iterations: s.pgs_iterations,
            warmstart_joints: s.warmstart_joints,
            stabilization_iterations: s.stabilization_iterations,
            cpu_ms: cpu * 1e3,
            real_time_factor: BENCH_DURATION_S / cpu,
            us_per_step: cpu / (BENCH_DURATION_S / s.dt_s) * 1e6,
            static_codes: sweep.codes,
            worst_frame_error_m: sweep.worst.frame_error_m,
            worst_frame_error_rad: sweep.worst.frame_error_rad,
            worst_closure_drift_m: sweep.worst.closure_drift_m,
            m1c2_max_dev: m1c2.map_or(f64::NAN, |c| c.max_dev),
            m1c2_start_delay_s: m1c2.and_then(|c| c.start_delay_s),
        });
        progress.tick();
    }
    Ok(rows)
}

/// The solver table as printed by `dahm bench twin`.
pub fn solver_markdown(
    rows: &[SolverRow],
    modules: usize,
    dt_s: f64,
    repeats: usize,
    codes: &super::CodeSet,
) -> String {
    let (from, to) = (Code::uniform(modules, 2), Code::uniform(modules, 5));
    let rows = rows.iter().map(|r| {
        let rapier = r.engine == Engine::Rapier;
        let solver = |text: String| if rapier { text } else { "-".to_owned() };
        vec![
            r.engine.name().to_owned(),
            r.solver_iterations.to_string(),
            solver(r.pgs_iterations.to_string()),
            solver(if r.warmstart_joints { "yes" } else { "no" }.to_owned()),
            solver(r.stabilization_iterations.to_string()),
            format!("{:.1}", r.cpu_ms),
            format!("{:.1}", r.real_time_factor),
            format!("{:.1}", r.us_per_step),
            format!("{:.3}", r.worst_frame_error_m * 1e3),
            format!("{:.3}", r.worst_frame_error_rad.to_degrees()),
            format!("{:.3}", r.worst_closure_drift_m * 1e3),
            format!("{:.1} %", r.m1c2_max_dev * 100.0),
            r.m1c2_start_delay_s
                .map_or("-".to_owned(), |s| format!("{s:.3}")),
        ]
    });
    format!(
        "Twin at {} Hz on one thread: {BENCH_DURATION_S} s of {from} -> {to} (least CPU time of {repeats}), static fidelity over {} after 0.5 s\n{}",
        (1.0 / dt_s).round(),
        codes.describe(),
        markdown_table(
            &[
                "engine",
                "substeps",
                "PGS",
                "warm-start joints",
                "relax",
                "CPU ms per 2.5 s",
                "RTF",
                "µs/step",
                "worst frame error mm",
                "deg",
                "closure drift mm",
                "m1c2 max dev",
                "m1c2 start s",
            ],
            rows
        )
    )
}

/// One transition run at two settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionDelta {
    /// The transition's position in the compared list (the three named ones first).
    pub index: usize,
    pub from: String,
    pub to: String,
    /// Largest |candidate - reference| over the cylinders: max deviation from the
    /// constant-speed line (fraction of stroke) and start delay (s; a cylinder that
    /// moves in one and not the other counts as infinitely far).
    pub max_dev_diff: f64,
    pub start_delay_diff_s: f64,
    /// Which run diverged and when (the differences are then zero and left out of the
    /// worst and the medians): an engine whose step is unstable on this transition is
    /// a finding of the comparison, not the end of the bench.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diverged: Option<String>,
}

/// Candidate settings against reference settings (any two: engines, solver passes,
/// precisions) on the paper's three transitions and `random` random ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FidelityComparison {
    pub transitions: Vec<TransitionDelta>,
    pub worst_max_dev_diff: f64,
    pub worst_start_delay_diff_s: f64,
    /// Medians over the transitions (a transition that starts near a stuck balance can
    /// bifurcate; the median says how close the rest are).
    pub median_max_dev_diff: f64,
    pub median_start_delay_diff_s: f64,
    /// Transitions on which a run diverged (not in the worst or the medians).
    #[serde(default)]
    pub diverged: usize,
}

/// Run 111 -> 888, 888 -> 111, 333 -> 666 (as uniform codes of the arm's length) and
/// `random` transitions between codes drawn with `seed`, each for 2.5 calibrated stroke
/// times at `candidate` and at `reference`, one twin per run on the current rayon pool
/// (the result does not depend on the thread count); only the transitions `shard`
/// includes.
pub fn compare_fidelity(
    inputs: &TwinInputs,
    candidate: TwinSettings,
    reference: TwinSettings,
    random: usize,
    seed: u64,
    shard: crate::shard::Shard,
    progress: &dyn crate::planner::experiments::Progress,
) -> Result<FidelityComparison, TwinError> {
    let mut c = compare_several(
        inputs,
        &[candidate],
        reference,
        random,
        seed,
        shard,
        progress,
    )?;
    Ok(c.remove(0))
}

/// The compared transitions of an n-module arm: the three named ones, then `random`
/// drawn with `seed`.
pub fn compared_transitions(n: usize, random: usize, seed: u64) -> Vec<(Code, Code)> {
    use rand::{Rng, SeedableRng};
    let mut pairs = vec![
        (Code::uniform(n, 0), Code::uniform(n, 7)),
        (Code::uniform(n, 7), Code::uniform(n, 0)),
        (Code::uniform(n, 2), Code::uniform(n, 5)),
    ];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut draw = || Code::from_states((0..n).map(|_| rng.random_range(0..8u8)).collect());
    while pairs.len() < 3 + random {
        if let (Some(a), Some(b)) = (draw(), draw())
            && a != b
        {
            pairs.push((a, b));
        }
    }
    pairs
}

/// [`compare_fidelity`] for several candidates against one reference, which runs once
/// per transition (a converged reference costs hundreds of times a candidate).
pub fn compare_several(
    inputs: &TwinInputs,
    candidates: &[TwinSettings],
    reference: TwinSettings,
    random: usize,
    seed: u64,
    shard: crate::shard::Shard,
    progress: &dyn crate::planner::experiments::Progress,
) -> Result<Vec<FidelityComparison>, TwinError> {
    let pairs = compared_transitions(inputs.arm().module_count(), random, seed);
    let reference_model = inputs.model(&reference)?;
    let models = candidates
        .iter()
        .map(|c| inputs.model(c))
        .collect::<Result<Vec<_>, _>>()?;
    let duration = 2.5 * inputs.stroke_time_s();
    let pairs: Vec<(usize, (Code, Code))> = pairs
        .into_iter()
        .enumerate()
        .filter(|(i, _)| shard.includes(*i))
        .collect();
    // A run that diverges is kept as its one-line cause; any other error ends the bench.
    type Outcome = Result<TransitionRun, String>;
    type Runs = (usize, (String, String), Outcome, Vec<Outcome>);
    let diverged = |who: &str, e: TwinError| match e {
        TwinError::Diverged { engine, time_s, .. } => {
            Ok(format!("the {who} ({engine}) diverged at {time_s:.3} s"))
        }
        other => Err(other),
    };
    let runs: Vec<Runs> = pairs
        .par_iter()
        .map(|(index, (from, to))| {
            let run = |m: &Arc<TwinModel>, who: &str| -> Result<Outcome, TwinError> {
                match run_from_rest(Arc::clone(m), from, to, inputs.stroke_time_s(), duration) {
                    Ok(r) => Ok(Ok(r)),
                    Err(e) => diverged(who, e).map(Err),
                }
            };
            let r = run(&reference_model, "reference")?;
            let c = models
                .iter()
                .map(|m| run(m, "candidate"))
                .collect::<Result<Vec<_>, _>>()?;
            for _ in 0..candidates.len() {
                progress.tick();
            }
            Ok((*index, (from.to_string(), to.to_string()), r, c))
        })
        .collect::<Result<_, TwinError>>()?;
    Ok((0..candidates.len())
        .map(|k| {
            FidelityComparison::from_transitions(
                runs.iter()
                    .map(|(index, (from, to), r, c)| match (&c[k], r) {
                        (Ok(c), Ok(r)) => delta(*index, c, r),
                        (Err(why), _) | (_, Err(why)) => TransitionDelta {
                            index: *index,
                            from: from.clone(),
                            to: to.clone(),
                            max_dev_diff: 0.0,
                            start_delay_diff_s: 0.0,
                            diverged: Some(why.clone()),
                        },
                    })
                    .collect(),
            )
        })
        .collect())
}

/// The largest per-cylinder differences of candidate run `c` from reference run `r`.
fn delta(index: usize, c: &TransitionRun, r: &TransitionRun) -> TransitionDelta {
    let mut d = TransitionDelta {
        index,
        from: c.from.clone(),
        to: c.to.clone(),
        max_dev_diff: 0.0,
        start_delay_diff_s: 0.0,
        diverged: None,
    };
    for (a, b) in c.cylinders.iter().zip(&r.cylinders) {
        d.max_dev_diff = d.max_dev_diff.max((a.max_dev - b.max_dev).abs());
        let start = match (a.start_delay_s, b.start_delay_s) {
            (Some(x), Some(y)) => (x - y).abs(),
            (None, None) => 0.0,
            _ => f64::INFINITY,
        };
        d.start_delay_diff_s = d.start_delay_diff_s.max(start);
    }
    d
}

impl FidelityComparison {
    /// The comparison these transitions make (in index order), with the worst of each.
    pub fn from_transitions(mut transitions: Vec<TransitionDelta>) -> Self {
        transitions.sort_by_key(|t| t.index);
        let compared = || transitions.iter().filter(|t| t.diverged.is_none());
        let median = |pick: fn(&TransitionDelta) -> f64| {
            let mut v: Vec<f64> = compared().map(pick).collect();
            v.sort_by(f64::total_cmp);
            match v.len() {
                0 => 0.0,
                n if n % 2 == 1 => v[n / 2],
                n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
            }
        };
        FidelityComparison {
            median_max_dev_diff: median(|t| t.max_dev_diff),
            median_start_delay_diff_s: median(|t| t.start_delay_diff_s),
            worst_max_dev_diff: compared().map(|t| t.max_dev_diff).fold(0.0, f64::max),
            worst_start_delay_diff_s: compared().map(|t| t.start_delay_diff_s).fold(0.0, f64::max),
            diverged: transitions.len() - compared().count(),
            transitions,
        }
    }

    /// One row per transition, then the worst.
    pub fn markdown(&self) -> String {
        let mut rows: Vec<Vec<String>> = self
            .transitions
            .iter()
            .map(|t| match &t.diverged {
                Some(why) => vec![format!("{} -> {}", t.from, t.to), why.clone(), "-".into()],
                None => vec![
                    format!("{} -> {}", t.from, t.to),
                    format!("{:.2}", t.max_dev_diff * 100.0),
                    format!("{:.1}", t.start_delay_diff_s * 1e3),
                ],
            })
            .collect();
        let of = if self.diverged > 0 {
            format!(
                " (of {} that did not diverge)",
                self.transitions.len() - self.diverged
            )
        } else {
            String::new()
        };
        rows.push(vec![
            format!("worst{of}"),
            format!("{:.2}", self.worst_max_dev_diff * 100.0),
            format!("{:.1}", self.worst_start_delay_diff_s * 1e3),
        ]);
        rows.push(vec![
            format!("median{of}"),
            format!("{:.2}", self.median_max_dev_diff * 100.0),
            format!("{:.1}", self.median_start_delay_diff_s * 1e3),
        ]);
        markdown_table(
            &[
                "transition",
                "max dev difference (% of stroke)",
                "start delay difference (ms)",
            ],
            rows,
        )
    }
}

/// What `dahm bench twin` is asked to measure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchTwinSpec {
    /// The settings under test (the flags'; by default the reduced engine's).
    pub settings: TwinSettings,
    /// Measure the rapier solver grid ([`solver_grid`]) instead of the flags' settings.
    pub sweep: bool,
    /// Timed runs per setting (the least CPU time counts).
    pub repeats: usize,
    /// Static fidelity over every k-th code.
    pub static_stride: usize,
    /// At most this many codes settled per setting (default: [`bench_code_set`]'s bound).
    pub static_codes: Option<usize>,
    /// Random transitions compared beside the three named ones.
    pub compare: usize,
    /// The converged run: solver iterations (substeps) and PGS passes.
    pub converged: Option<(usize, usize)>,
    /// What solves the converged run (`--converged-engine`).
    pub converged_engine: Engine,
    /// The converged run warm-starts its joint impulses (`--converged-warmstart`).
    pub converged_warmstart: bool,
    /// Gravity raised by this many parts per million for the sensitivity check.
    pub sensitivity_ppm: Option<usize>,
    pub shard: crate::shard::Shard,
}

/// The other engine's default settings: rapier's beside the reduced engine, and the
/// reduced engine's beside rapier.
/// The static sweep of each timed setting settles at most this many module-codes
/// (codes x modules): every 16th of the prototype's 512, 76 codes of a 20-module arm,
/// drawn at random beyond that (said with the results), so that the bench of a large
/// arm stays minutes, not hours, in the slower engine.
pub const BENCH_STATIC_MODULE_CODES: usize = 1536;

/// The codes the bench settles for each setting of an `n`-module arm: every
/// `stride`-th, at most `limit` (by default [`BENCH_STATIC_MODULE_CODES`] module-codes,
/// and at least 16 codes), drawn at random beyond that.
pub fn bench_code_set(n: usize, stride: usize, limit: Option<usize>) -> super::CodeSet {
    let limit = limit.unwrap_or((BENCH_STATIC_MODULE_CODES / n.max(1)).max(16));
    super::CodeSet::with_limit(n, stride, limit)
}

/// Thread CPU time (s) of the fastest of `repeats` runs of `duration_s` of `from -> to`
/// on `model`, from rest.
pub fn run_timed(
    model: &Arc<TwinModel>,
    from: &Code,
    to: &Code,
    duration_s: f64,
    repeats: usize,
) -> Result<f64, TwinError> {
    let mut cpu = f64::INFINITY;
    for _ in 0..repeats.max(1) {
        let mut twin = Twin::new(Arc::clone(model), from)?;
        let t0 = cpu_time::ThreadTime::now();
        run_transition(&mut twin, from, to, 1.0, duration_s, &mut NoSink)?;
        cpu = cpu.min(t0.elapsed().as_secs_f64());
    }
    Ok(cpu)
}

/// The other engine at its default solver settings, with the flags' physics (step,
/// pneumatic sub-steps, gravity).
pub fn other_engine(settings: &TwinSettings) -> TwinSettings {
    let other = match settings.engine {
        Engine::Reduced => TwinSettings::of(Engine::Rapier),
        Engine::Rapier => TwinSettings::of(Engine::Reduced),
    };
    TwinSettings {
        dt_s: settings.dt_s,
        pneumatic_substeps: settings.pneumatic_substeps,
        gravity_m_per_s2: settings.gravity_m_per_s2,
        ..other
    }
}

/// The settings [`bench_twin`] times: the flags' (or the rapier grid with `--sweep`),
/// and the other engine's defaults beside them.
fn measured_settings(spec: &BenchTwinSpec) -> Vec<TwinSettings> {
    let base = spec.settings;
    let other = other_engine(&base);
    let mut settings = if spec.sweep {
        solver_grid(base)
    } else {
        vec![base]
    };
    if !settings.contains(&other) {
        settings.push(other);
    }
    settings
}

/// Units of work [`bench_twin`] reports to its progress: settings measured, then each
/// comparison's transitions.
pub fn bench_twin_work(spec: &BenchTwinSpec) -> usize {
    let compared = spec.shard.indices(3 + spec.compare).count();
    spec.shard.indices(measured_settings(spec).len()).count()
        + compared
            * (1 + 2 * usize::from(spec.converged.is_some())
                + usize::from(spec.sensitivity_ppm.is_some()))
}

/// A rough CPU cost of the study, s ([`TwinSettings::cpu_s_per_simulated_s`]), for
/// saying the work before it starts.
pub fn bench_twin_cpu_s(inputs: &TwinInputs, spec: &BenchTwinSpec) -> f64 {
    let n = inputs.arm().module_count();
    let base = spec.settings;
    let other = other_engine(&base);
    let settings = measured_settings(spec);
    let codes = bench_code_set(n, spec.static_stride, spec.static_codes).len() as f64;
    let rows: f64 = spec
        .shard
        .indices(settings.len())
        .map(|i| {
            settings[i].cpu_s_per_simulated_s(n)
                * (spec.repeats as f64 * BENCH_DURATION_S + codes * 0.5)
        })
        .sum();
    let compared = spec.shard.indices(3 + spec.compare).count() as f64;
    let run = 2.5 * inputs.stroke_time_s();
    let mut per_transition = base.cpu_s_per_simulated_s(n) + other.cpu_s_per_simulated_s(n);
    if let Some(fine) = converged_settings(spec) {
        per_transition += fine.cpu_s_per_simulated_s(n)
            + base.cpu_s_per_simulated_s(n)
            + other.cpu_s_per_simulated_s(n);
    }
    if spec.sensitivity_ppm.is_some() {
        per_transition += 2.0 * base.cpu_s_per_simulated_s(n);
    }
    rows + compared * run * per_transition
}

/// The converged run's settings (`--converged`), with the flags' gravity.
fn converged_settings(spec: &BenchTwinSpec) -> Option<TwinSettings> {
    let (iterations, pgs) = spec.converged?;
    let fine = match spec.converged_engine {
        Engine::Rapier => TwinSettings {
            warmstart_joints: spec.converged_warmstart,
            ..TwinSettings::rapier(iterations, pgs)
        },
        Engine::Reduced => TwinSettings {
            solver_iterations: iterations,
            ..TwinSettings::of(Engine::Reduced)
        },
    };
    Some(TwinSettings {
        gravity_m_per_s2: spec.settings.gravity_m_per_s2,
        ..fine
    })
}

/// Run the study `spec` names on `inputs` (one twin per run; timings on one thread).
pub fn bench_twin(
    inputs: &TwinInputs,
    spec: &BenchTwinSpec,
    progress: &dyn crate::progress::Progress,
) -> Result<BenchTwin, TwinError> {
    let base = spec.settings;
    let other = other_engine(&base);
    let settings = measured_settings(spec);
    let flags_row = settings.iter().position(|s| *s == base);
    let other_row = settings.iter().position(|s| *s == other);
    let shard = spec.shard;
    progress.stage("settings");
    let codes = bench_code_set(
        inputs.arm().module_count(),
        spec.static_stride,
        spec.static_codes,
    );
    let rows = solver_sweep(inputs, &settings, spec.repeats, &codes, shard, progress)?;
    progress.stage("engines");
    let comparison = compare_fidelity(inputs, base, other, spec.compare, 1, shard, progress)?;
    let converged = match converged_settings(spec) {
        Some(fine) => {
            progress.stage("converged");
            // The converged run, hundreds of times a candidate's cost, runs once per
            // transition for both candidates.
            let mut both = compare_several(
                inputs,
                &[base, other],
                fine,
                spec.compare,
                1,
                shard,
                progress,
            )?
            .into_iter();
            let (Some(flags), Some(other)) = (both.next(), both.next()) else {
                unreachable!("compare_several returns one comparison per candidate")
            };
            Some(ConvergedCheck {
                engine: fine.engine,
                solver_iterations: fine.solver_iterations,
                pgs_iterations: fine.pgs_iterations,
                precision: match fine.engine {
                    Engine::Rapier => RAPIER_PRECISION,
                    Engine::Reduced => "f64",
                }
                .to_owned(),
                warmstart_joints: fine.warmstart_joints,
                flags,
                other,
            })
        }
        None => None,
    };
    let sensitivity = match spec.sensitivity_ppm {
        Some(ppm) => {
            progress.stage("sensitivity");
            let perturbed = perturbed_gravity(base, ppm);
            Some(SensitivityCheck {
                gravity_ppm: ppm,
                comparison: compare_fidelity(
                    inputs,
                    perturbed,
                    base,
                    spec.compare,
                    1,
                    shard,
                    progress,
                )?,
            })
        }
        None => None,
    };
    Ok(BenchTwin {
        settings: rows,
        flags_row,
        other_row,
        other: Some(other.json()),
        comparison: Some(comparison),
        converged,
        sensitivity,
    })
}

impl BenchTwin {
    /// The report `dahm bench twin` prints: the settings table, the speed ratio of the
    /// flags' settings to the other engine, and each comparison.
    pub fn markdown(
        &self,
        modules: usize,
        dt_s: f64,
        repeats: usize,
        codes: &super::CodeSet,
    ) -> String {
        let mut out = solver_markdown(&self.settings, modules, dt_s, repeats, codes);
        let row = |i: Option<usize>| i.and_then(|i| self.settings.iter().find(|r| r.index == i));
        if let (Some(a), Some(b)) = (row(self.flags_row), row(self.other_row)) {
            out += &format!(
                "\nthe flags' settings ({} engine) run {:.2}x the speed of the {} engine's defaults ({:.1}x vs {:.1}x real time, CPU time on one thread)\n",
                a.engine,
                a.real_time_factor / b.real_time_factor,
                b.engine,
                a.real_time_factor,
                b.real_time_factor
            );
        }
        if let Some(c) = &self.comparison {
            out += &format!(
                "\nthe flags' settings against the other engine's defaults, {} transitions of 2.5 stroke times:\n{}\n",
                c.transitions.len(),
                c.markdown()
            );
        }
        if let Some(c) = &self.converged {
            let line = |name: &str, f: &FidelityComparison| {
                format!(
                    "| {name} | {:.2} | {:.1} | {:.2} | {:.1} | {} |",
                    f.worst_max_dev_diff * 100.0,
                    f.worst_start_delay_diff_s * 1e3,
                    f.median_max_dev_diff * 100.0,
                    f.median_start_delay_diff_s * 1e3,
                    f.diverged
                )
            };
            let what = match c.engine {
                Engine::Rapier => format!(
                    "{} x {} solver iterations of rapier in {}{}",
                    c.solver_iterations,
                    c.pgs_iterations,
                    c.precision,
                    if c.warmstart_joints {
                        ", joints warm-started"
                    } else {
                        ""
                    }
                ),
                Engine::Reduced => format!(
                    "the reduced engine at {} substeps per step (its own discretisation refined)",
                    c.solver_iterations
                ),
            };
            out += &format!(
                "\nagainst {what} (the converged model; the same transitions):\n| settings | worst max dev difference (% of stroke) | worst start delay difference (ms) | median max dev difference | median start delay difference (ms) | transitions diverged |\n|---|---|---|---|---|---|\n{}\n{}\n",
                line("the flags'", &c.flags),
                line("the other engine's defaults", &c.other)
            );
        }
        if let Some(c) = &self.sensitivity {
            let f = &c.comparison;
            out += &format!(
                "\nthe flags' settings against themselves with gravity {} ppm higher (the same transitions): worst {:.2} points of stroke and {:.1} ms, medians {:.2} points and {:.1} ms, {} diverged\n",
                c.gravity_ppm,
                f.worst_max_dev_diff * 100.0,
                f.worst_start_delay_diff_s * 1e3,
                f.median_max_dev_diff * 100.0,
                f.median_start_delay_diff_s * 1e3,
                f.diverged
            );
        }
        out
    }
}
