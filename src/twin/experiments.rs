//! The twin's experiments as library code: the static sweep (settle configurations and
//! compare with forward kinematics), the solver-settings sweep and the fidelity
//! comparisons behind `dahm bench twin`, the ensemble behind `dahm twin transition
//! --ensemble`, and the trace of a planned line executed in the twin (the paper's Figs.
//! 14-15). Each returns a serialisable result; the CLI prints and writes it.

use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::inputs::TwinInputs;
use super::replay::{
    NoSink, StaticFidelity, TransitionRun, TwinSink, execute, run_from_rest, run_transition, settle,
};
use super::world::{Twin, TwinError, TwinModel, TwinSettings};
use crate::collision::{CheckMode, GridChecker, ObstacleField, SetupError};
use crate::kinematics::Code;
use crate::planner::{
    Method, OptionsError, PlanErrors, PlannerOptions, Problem, TbtOptions, evaluate, plan,
};
use crate::table::markdown_table;

/// Why a twin experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error(transparent)]
    Twin(#[from] TwinError),
    #[error(transparent)]
    Options(#[from] OptionsError),
    #[error(transparent)]
    Setup(#[from] SetupError),
    #[error(transparent)]
    Kinematics(#[from] crate::kinematics::KinematicsError),
    #[error("the twin needs a 3-RPS arm")]
    NotSpatial,
}

/// Every `stride`-th of the 8^n codes of an n-module arm, in code order.
pub fn sampled_codes(n: usize, stride: usize) -> impl Iterator<Item = Code> {
    (0..8usize.pow(n as u32))
        .step_by(stride.max(1))
        .filter_map(move |index| {
            Code::from_states(
                (0..n)
                    .map(|k| ((index >> (3 * (n - 1 - k))) & 7) as u8)
                    .collect(),
            )
        })
}

/// One code settled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SettledCode {
    pub code: String,
    #[serde(flatten)]
    pub fidelity: StaticFidelity,
}

/// The worst of every `stride`-th code settled for `settle_s`, and every code's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StaticSweep {
    /// Worst frame distance, frame angle and closure drift (each over all codes).
    pub worst: StaticFidelity,
    /// The code with the worst frame distance (the first in code order).
    pub worst_code: String,
    pub codes: usize,
    /// Every code settled, in code order.
    pub settled: Vec<SettledCode>,
}

impl StaticSweep {
    /// The sweep of `settled` codes: sorted into code order, the worst taken in that
    /// order (so a merge of shards equals the unsharded sweep).
    pub fn from_settled(mut settled: Vec<SettledCode>) -> Self {
        settled.sort_by(|a, b| (a.code.len(), &a.code).cmp(&(b.code.len(), &b.code)));
        let mut worst = StaticFidelity {
            frame_error_m: 0.0,
            frame_error_rad: 0.0,
            closure_drift_m: 0.0,
        };
        let mut worst_code = String::new();
        for s in &settled {
            let f = &s.fidelity;
            if f.frame_error_m > worst.frame_error_m {
                worst_code = s.code.clone();
            }
            worst.frame_error_m = worst.frame_error_m.max(f.frame_error_m);
            worst.frame_error_rad = worst.frame_error_rad.max(f.frame_error_rad);
            worst.closure_drift_m = worst.closure_drift_m.max(f.closure_drift_m);
        }
        StaticSweep {
            worst,
            worst_code,
            codes: settled.len(),
            settled,
        }
    }

    /// One sweep from the sweeps of every shard.
    pub fn merge(parts: Vec<StaticSweep>) -> Self {
        Self::from_settled(parts.into_iter().flat_map(|p| p.settled).collect())
    }
}

/// Settle every `stride`-th code of `model` (those of `shard`, counted in that
/// sequence) for `settle_s` each, one twin state per code on the current rayon pool;
/// the worst is taken in code order afterwards, so the result is identical whatever the
/// thread count.
pub fn static_sweep(
    model: &Arc<TwinModel>,
    stride: usize,
    settle_s: f64,
    shard: crate::shard::Shard,
    progress: &dyn crate::planner::experiments::Progress,
) -> Result<StaticSweep, TwinError> {
    let codes: Vec<Code> = sampled_codes(model.chain.module_count(), stride)
        .enumerate()
        .filter(|(i, _)| shard.includes(*i))
        .map(|(_, c)| c)
        .collect();
    let settled: Vec<SettledCode> = codes
        .par_iter()
        .map(|code| {
            let mut twin = Twin::new(Arc::clone(model), code)?;
            let f = settle(&mut twin, code, settle_s);
            progress.tick();
            Ok(SettledCode {
                code: code.to_string(),
                fidelity: f?,
            })
        })
        .collect::<Result<_, TwinError>>()?;
    Ok(StaticSweep::from_settled(settled))
}

/// One solver setting's measured cost and accuracy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolverRow {
    /// The setting's position in the measured list.
    pub index: usize,
    /// What integrated the arm (rows written before the reduced engine are rapier's).
    #[serde(default)]
    pub engine: crate::twin::world::Engine,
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

/// The solver settings `dahm bench twin --sweep` measures: (solver iterations, PGS
/// iterations, warm-started joints, relax iterations) around the two fidelities.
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
        ..base
    })
    .collect()
}

/// What `dahm bench twin` writes: the measured settings and the comparison of the flags'
/// settings with the reference (none when they are the reference). A shard's part holds
/// its settings rows and transitions; `merge` joins the parts into the unsharded result
/// (timings are each shard's machine's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchTwin {
    pub settings: Vec<SolverRow>,
    pub comparison: Option<FidelityComparison>,
    /// Both the flags' settings and the reference against a run with many more solver
    /// iterations (`--converged N`): how far each is from the solution both approximate.
    #[serde(default)]
    pub converged: Option<ConvergedCheck>,
    /// The reference against itself under gravity changed by a few parts per million
    /// (`--sensitivity PPM`): how far a negligible change of the model moves its results.
    #[serde(default)]
    pub sensitivity: Option<SensitivityCheck>,
}

/// The reference against itself with gravity scaled by 1 + `gravity_ppm` / 10^6.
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

/// The flags' settings and the reference, each against a converged run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvergedCheck {
    /// Solver iterations and PGS passes of the converged run (otherwise the reference's
    /// settings).
    pub solver_iterations: usize,
    #[serde(default = "one")]
    pub pgs_iterations: usize,
    /// The rapier world's floating-point type in the build that ran it: f32 or f64.
    #[serde(default = "f32_name")]
    pub precision: String,
    pub flags: FidelityComparison,
    pub reference: FidelityComparison,
}

impl BenchTwin {
    /// The parts of every shard joined in index order.
    pub fn merge(parts: Vec<BenchTwin>) -> Self {
        let mut settings = Vec::new();
        let mut transitions = Vec::new();
        let mut compared = false;
        type Converged = (
            usize,
            usize,
            String,
            Vec<TransitionDelta>,
            Vec<TransitionDelta>,
        );
        let mut converged: Option<Converged> = None;
        let mut sensitivity: Option<(usize, Vec<TransitionDelta>)> = None;
        for p in parts {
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
                let entry = converged.get_or_insert_with(|| {
                    (
                        c.solver_iterations,
                        c.pgs_iterations,
                        c.precision,
                        vec![],
                        vec![],
                    )
                });
                entry.3.extend(c.flags.transitions);
                entry.4.extend(c.reference.transitions);
            }
        }
        settings.sort_by_key(|r| r.index);
        BenchTwin {
            settings,
            comparison: compared.then(|| FidelityComparison::from_transitions(transitions)),
            converged: converged.map(
                |(solver_iterations, pgs_iterations, precision, flags, reference)| ConvergedCheck {
                    solver_iterations,
                    pgs_iterations,
                    precision,
                    flags: FidelityComparison::from_transitions(flags),
                    reference: FidelityComparison::from_transitions(reference),
                },
            ),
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
/// and static fidelity over every `static_stride`-th code, for each of `settings` that
/// `shard` includes (timings are of the machine that runs the shard).
pub fn solver_sweep(
    inputs: &TwinInputs,
    settings: &[TwinSettings],
    repeats: usize,
    static_stride: usize,
    shard: crate::shard::Shard,
    progress: &dyn crate::planner::experiments::Progress,
) -> Result<Vec<SolverRow>, TwinError> {
    let mut inputs = inputs.clone();
    let n = inputs.model.arm.module_count();
    let (from, to) = (Code::uniform(n, 2), Code::uniform(n, 5));
    let mut rows = Vec::new();
    for index in shard.indices(settings.len()) {
        let s = settings[index];
        inputs.settings = s;
        let model = inputs.model()?;
        let mut cpu = f64::INFINITY;
        let mut run = None;
        for _ in 0..repeats.max(1) {
            let mut twin = Twin::new(Arc::clone(&model), &from)?;
            let t0 = cpu_time::ThreadTime::now();
            let r = run_transition(
                &mut twin,
                &from,
                &to,
                inputs.stroke_time_s,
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
            static_stride,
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
    stride: usize,
) -> String {
    let (from, to) = (Code::uniform(modules, 2), Code::uniform(modules, 5));
    let rows = rows.iter().map(|r| {
        let rapier = r.engine == crate::twin::world::Engine::Rapier;
        let solver = |text: String| if rapier { text } else { "-".to_owned() };
        vec![
            match r.engine {
                crate::twin::world::Engine::Rapier => "rapier",
                crate::twin::world::Engine::Reduced => "reduced",
            }
            .to_owned(),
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
        "Twin at {} Hz on one thread: {BENCH_DURATION_S} s of {from} -> {to} (least CPU time of {repeats}), static fidelity over every {stride}th code after 0.5 s\n{}",
        (1.0 / dt_s).round(),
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

/// How a line is traced: the planner's ramp, allowable error (m, position only) and seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceSpec {
    pub ramp: usize,
    pub epsilon_m: f64,
    pub seed: u64,
}

/// One number of precision frames: the plan, its errors under the constant-speed
/// assumption and in the twin.
#[derive(Debug, Clone, Serialize)]
pub struct TraceRow {
    pub precision_frames: usize,
    pub sequence: Vec<String>,
    pub constant_speed: PlanErrors,
    pub twin: PlanErrors,
    pub twin_duration_s: f64,
    pub max_closure_drift_m: f64,
}

/// Plan the straight line from the end-frame origin of `from` to that of `to` (RFC,
/// obstacle-free, position only) for each number of precision frames, and execute each
/// plan in a fresh twin; `sink` sees every step, the runs one after another on its
/// clock with 1 s between them.
pub fn trace(
    inputs: &TwinInputs,
    from: &Code,
    to: &Code,
    precision_frames: &[usize],
    spec: &TraceSpec,
    sink: &mut dyn TwinSink,
    progress: &dyn crate::progress::Progress,
) -> Result<Vec<TraceRow>, ExperimentError> {
    let crate::model::Arm::Spatial(chain) = &inputs.model.arm else {
        return Err(ExperimentError::NotSpatial);
    };
    let checker = GridChecker::for_field(chain, &ObstacleField::None, CheckMode::Paper, None)?;
    // The line joins end-frame origins: position-only tracking (w_rot = 0), the target
    // frame keeps the start's orientation.
    let mut target = chain.tip(from);
    target.translation = chain.tip(to).translation;
    let model = inputs.model()?;
    let mut rows = Vec::new();
    let mut offset_s = 0.0;
    for &n in precision_frames {
        let opts = PlannerOptions {
            precision_frames: n,
            ramp: spec.ramp,
            allowable_error: spec.epsilon_m,
            tbt: TbtOptions {
                w_rot_m_per_rad: 0.0,
                ..TbtOptions::default()
            },
            ..PlannerOptions::default()
        }
        .validated()?;
        let problem = Problem {
            start: from.clone(),
            target,
        };
        let mut p = plan(chain, &checker, &problem, &opts, Method::Rfc, spec.seed);
        let ideal = evaluate(chain, &mut p, &opts)?;
        let mut twin = Twin::new(Arc::clone(&model), from)?;
        sink.set_time_offset(offset_s);
        let exec = execute(&mut twin, &p.commanded, 5.0 * inputs.stroke_time_s, sink)?;
        offset_s += exec.duration_s + 1.0;
        let twin_errors = crate::planner::metrics::errors_of_paths(
            &p.precision_frames,
            &exec.reached,
            &exec.traced,
            0.0,
            opts.sampling.per_segment,
        );
        rows.push(TraceRow {
            precision_frames: n,
            sequence: p.sequence.iter().map(Code::to_string).collect(),
            constant_speed: ideal,
            twin: twin_errors,
            twin_duration_s: exec.duration_s,
            max_closure_drift_m: exec.max_closure_drift_m,
        });
        progress.tick();
    }
    Ok(rows)
}

/// The trace table as printed by `dahm twin trace`.
pub fn trace_markdown(from: &Code, to: &Code, spec: &TraceSpec, rows: &[TraceRow]) -> String {
    let rows = rows.iter().map(|r| {
        vec![
            r.precision_frames.to_string(),
            (r.sequence.len() - 1).to_string(),
            format!("{:.2}", r.constant_speed.error1.distance * 1e3),
            format!("{:.2}", r.twin.error1.distance * 1e3),
            format!("{:.2}", r.constant_speed.error2.distance * 1e3),
            format!("{:.2}", r.twin.error2.distance * 1e3),
            format!("{:.2}", r.twin_duration_s),
        ]
    });
    format!(
        "Tracing the line from the end-frame origin of {from} to that of {to} (RFC, obstacle-free, ramp {}, epsilon {} m)\n{}",
        spec.ramp,
        spec.epsilon_m,
        markdown_table(
            &[
                "precision frames",
                "commanded",
                "error I const. speed [mm]",
                "error I twin [mm]",
                "error II const. speed [mm]",
                "error II twin [mm]",
                "twin time s",
            ],
            rows
        )
    )
}

/// One transition run at two fidelities.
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
}

/// A candidate fidelity against the reference on the paper's three transitions and
/// `random` random ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FidelityComparison {
    pub transitions: Vec<TransitionDelta>,
    pub worst_max_dev_diff: f64,
    pub worst_start_delay_diff_s: f64,
    /// Medians over the transitions (a transition that starts near a stuck balance can
    /// bifurcate; the median says how close the rest are).
    pub median_max_dev_diff: f64,
    pub median_start_delay_diff_s: f64,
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
    use rand::{Rng, SeedableRng};
    let n = inputs.model.arm.module_count();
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
    let models = {
        let mut i = inputs.clone();
        i.settings = candidate;
        let c = i.model()?;
        i.settings = reference;
        [c, i.model()?]
    };
    let duration = 2.5 * inputs.stroke_time_s;
    let pairs: Vec<(usize, (Code, Code))> = pairs
        .into_iter()
        .enumerate()
        .filter(|(i, _)| shard.includes(*i))
        .collect();
    let runs: Vec<(usize, [TransitionRun; 2])> = pairs
        .par_iter()
        .map(|(index, (from, to))| {
            let run = |m: &Arc<TwinModel>| {
                run_from_rest(Arc::clone(m), from, to, inputs.stroke_time_s, duration)
            };
            let both = [run(&models[0])?, run(&models[1])?];
            progress.tick();
            Ok((*index, both))
        })
        .collect::<Result<_, TwinError>>()?;
    let transitions: Vec<TransitionDelta> = runs
        .iter()
        .map(|(index, [c, r])| {
            let mut d = TransitionDelta {
                index: *index,
                from: c.from.clone(),
                to: c.to.clone(),
                max_dev_diff: 0.0,
                start_delay_diff_s: 0.0,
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
        })
        .collect();
    Ok(FidelityComparison::from_transitions(transitions))
}

impl FidelityComparison {
    /// The comparison these transitions make (in index order), with the worst of each.
    pub fn from_transitions(mut transitions: Vec<TransitionDelta>) -> Self {
        transitions.sort_by_key(|t| t.index);
        let median = |pick: fn(&TransitionDelta) -> f64| {
            let mut v: Vec<f64> = transitions.iter().map(pick).collect();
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
            worst_max_dev_diff: transitions
                .iter()
                .map(|t| t.max_dev_diff)
                .fold(0.0, f64::max),
            worst_start_delay_diff_s: transitions
                .iter()
                .map(|t| t.start_delay_diff_s)
                .fold(0.0, f64::max),
            transitions,
        }
    }

    /// One row per transition, then the worst.
    pub fn markdown(&self) -> String {
        let mut rows: Vec<Vec<String>> = self
            .transitions
            .iter()
            .map(|t| {
                vec![
                    format!("{} -> {}", t.from, t.to),
                    format!("{:.2}", t.max_dev_diff * 100.0),
                    format!("{:.1}", t.start_delay_diff_s * 1e3),
                ]
            })
            .collect();
        rows.push(vec![
            "worst".into(),
            format!("{:.2}", self.worst_max_dev_diff * 100.0),
            format!("{:.1}", self.worst_start_delay_diff_s * 1e3),
        ]);
        rows.push(vec![
            "median".into(),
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

/// One cylinder's figures over an ensemble of runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CylinderSpread {
    pub module: usize,
    pub cylinder: usize,
    /// Least and largest max deviation from the constant-speed line, fraction of stroke.
    pub max_dev_min: f64,
    pub max_dev_max: f64,
    /// Least and largest start delay, s, over the runs in which the cylinder started.
    pub start_delay_min_s: Option<f64>,
    pub start_delay_max_s: Option<f64>,
    /// Runs in which it started.
    pub started_in: usize,
}

/// A transition run again with gravity raised by 1, 2, ... parts per million: how far
/// each figure moves under changes no measurement of the arm could see (a few of the
/// prototype's transitions sit near a stuck balance and amplify any difference; see
/// `docs/twin-fidelity.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionEnsemble {
    /// Runs in the ensemble, the nominal one included.
    pub runs: usize,
    /// Gravity of each run above the nominal, parts per million (0 is the nominal run).
    pub gravity_ppm: Vec<usize>,
    pub cylinders: Vec<CylinderSpread>,
}

/// The ensemble of `nominal` (a run of `from -> to` at `inputs`' settings) and `runs - 1`
/// more with gravity raised by 1 ..= runs - 1 ppm, one twin per run on the current rayon
/// pool (the result does not depend on the thread count).
pub fn transition_ensemble(
    inputs: &TwinInputs,
    nominal: &TransitionRun,
    from: &Code,
    to: &Code,
    duration_s: f64,
    runs: usize,
    progress: &dyn crate::planner::experiments::Progress,
) -> Result<TransitionEnsemble, TwinError> {
    let gravity_ppm: Vec<usize> = (0..runs.max(1)).collect();
    let perturbed: Vec<TransitionRun> = gravity_ppm[1..]
        .par_iter()
        .map(|&ppm| {
            let mut i = inputs.clone();
            i.settings = perturbed_gravity(inputs.settings, ppm);
            let run = run_from_rest(i.model()?, from, to, inputs.stroke_time_s, duration_s);
            progress.tick();
            run
        })
        .collect::<Result<_, TwinError>>()?;
    let all: Vec<&TransitionRun> = std::iter::once(nominal).chain(&perturbed).collect();
    let cylinders = nominal
        .cylinders
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let dev = all.iter().map(|r| r.cylinders[i].max_dev);
            let starts: Vec<f64> = all
                .iter()
                .filter_map(|r| r.cylinders[i].start_delay_s)
                .collect();
            CylinderSpread {
                module: c.module,
                cylinder: c.cylinder,
                max_dev_min: dev.clone().fold(f64::INFINITY, f64::min),
                max_dev_max: dev.fold(f64::NEG_INFINITY, f64::max),
                start_delay_min_s: starts.iter().copied().reduce(f64::min),
                start_delay_max_s: starts.iter().copied().reduce(f64::max),
                started_in: starts.len(),
            }
        })
        .collect();
    Ok(TransitionEnsemble {
        runs: all.len(),
        gravity_ppm,
        cylinders,
    })
}

impl TransitionEnsemble {
    /// The spread table `dahm twin transition --ensemble K` prints.
    pub fn markdown(&self) -> String {
        // "a–b", or one figure when both print alike.
        let range = |a: String, b: String| if a == b { a } else { format!("{a}–{b}") };
        let ms = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("{:.0}", x * 1e3));
        let rows = self.cylinders.iter().map(|c| {
            vec![
                c.module.to_string(),
                c.cylinder.to_string(),
                format!(
                    "{} %",
                    range(
                        format!("{:.1}", c.max_dev_min * 100.0),
                        format!("{:.1}", c.max_dev_max * 100.0)
                    )
                ),
                range(ms(c.start_delay_min_s), ms(c.start_delay_max_s)),
                format!("{} of {}", c.started_in, self.runs),
            ]
        });
        format!(
            "ensemble of {} runs, gravity raised by 0 to {} ppm (changes no measurement could see):\n{}",
            self.runs,
            self.runs.saturating_sub(1),
            markdown_table(
                &[
                    "module",
                    "cylinder",
                    "max dev (of stroke)",
                    "start delay ms",
                    "started in",
                ],
                rows
            )
        )
    }
}
