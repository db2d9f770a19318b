//! The twin's experiments as library code: the static sweep (settle configurations and
//! compare with forward kinematics), the study behind `dahm bench twin` (`bench`: each
//! engine's cost, the engines compared, both against the converged model, the
//! sensitivity floor), the ensemble behind `dahm twin transition --ensemble`, and the
//! trace of a planned line executed in the twin (the paper's Figs. 14-15). Each returns
//! a serialisable result; the CLI prints and writes it.

mod bench;
mod dynamics;
mod hold;
mod robustness;
mod scaling;

pub use bench::*;
pub use dynamics::*;
pub use hold::*;
pub use robustness::*;
pub use scaling::*;

use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::inputs::TwinInputs;
use super::replay::{StaticFidelity, TransitionRun, TwinSink, execute, run_from_rest, settle};
use super::{Twin, TwinError, TwinModel, TwinSettings};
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
    #[error(
        "3d_scatter: {boxes} boxes clear of the upright arm not drawn from seed {seed} within 1000 draws per box"
    )]
    Scatter { boxes: usize, seed: u64 },
    #[error("a dynamics weight needs a timing model (dahm twin timing -o FILE.json)")]
    NoTimingModel,
}

/// The most codes a sweep settles: above it, codes are drawn at random instead of by
/// stride (the prototype's 512 are all settled; a 20-module arm has 8^20 = 1.2e18).
pub const MAX_SWEEP_CODES: usize = 4096;

/// Seed of the random draw when a sweep samples its codes.
pub const SWEEP_SEED: u64 = 1;

/// The codes a sweep settles: every `stride`-th of the 8^n in code order, or, when that
/// is more than [`MAX_SWEEP_CODES`], that many drawn at random with [`SWEEP_SEED`]
/// (sorted into code order). The count never overflows: 8^n is counted in u128 and
/// said as "8^n" beyond it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CodeSet {
    modules: usize,
    stride: usize,
    /// The most codes the set holds ([`MAX_SWEEP_CODES`] unless made smaller).
    limit: usize,
    /// The total 8^n, when it fits a u128.
    total: Option<u128>,
    sampled: bool,
}

impl CodeSet {
    pub fn new(modules: usize, stride: usize) -> Self {
        Self::with_limit(modules, stride, MAX_SWEEP_CODES)
    }

    /// At most `limit` codes (1..=[`MAX_SWEEP_CODES`]): drawn at random beyond it.
    pub fn with_limit(modules: usize, stride: usize, limit: usize) -> Self {
        let limit = limit.clamp(1, MAX_SWEEP_CODES);
        let stride = stride.max(1);
        let total = u32::try_from(modules)
            .ok()
            .and_then(|n| 8u128.checked_pow(n));
        let strided = total.map(|t| t.div_ceil(stride as u128));
        Self {
            modules,
            stride,
            limit,
            total,
            sampled: strided.is_none_or(|c| c > limit as u128),
        }
    }

    /// How many codes the set holds.
    pub fn len(&self) -> usize {
        match (self.sampled, self.total) {
            (false, Some(t)) => t.div_ceil(self.stride as u128) as usize,
            _ => self.limit,
        }
    }

    /// Never empty: every arm has at least one code.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Were the codes drawn at random?
    pub fn sampled(&self) -> bool {
        self.sampled
    }

    /// The codes, in code order.
    pub fn codes(&self) -> Vec<Code> {
        let n = self.modules;
        if !self.sampled {
            return (0..self.len())
                .filter_map(|i| {
                    let index = i * self.stride;
                    Code::from_states(
                        (0..n)
                            .map(|k| ((index >> (3 * (n - 1 - k))) & 7) as u8)
                            .collect(),
                    )
                })
                .collect();
        }
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(SWEEP_SEED);
        let mut codes: Vec<Code> = (0..self.limit)
            .filter_map(|_| Code::from_states((0..n).map(|_| rng.random_range(0..8u8)).collect()))
            .collect();
        codes.sort_by_key(|c| c.to_string());
        codes.dedup();
        codes
    }

    /// What the set is, in words (printed and written with the results).
    pub fn describe(&self) -> String {
        let total = match self.total {
            Some(t) if t < 1 << 24 => t.to_string(),
            Some(t) => format!("8^{} = {:.2e}", self.modules, t as f64),
            None => format!("8^{}", self.modules),
        };
        match (self.sampled, self.stride) {
            (true, _) => format!(
                "{} codes drawn at random (seed {SWEEP_SEED}) of the {total}, more than {} to sweep",
                self.limit, self.limit
            ),
            (false, 1) => format!("all {total} codes"),
            (false, k) => format!("every {k}th of the {total} codes"),
        }
    }
}

/// Every `stride`-th of the 8^n codes of an n-module arm, in code order, or a random
/// sample of them ([`CodeSet`]).
pub fn sampled_codes(n: usize, stride: usize) -> impl Iterator<Item = Code> {
    CodeSet::new(n, stride).codes().into_iter()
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
    /// Which codes were settled, in words (a stride, or a random sample of a large arm's).
    #[serde(default)]
    pub population: String,
    /// The engine and settings that settled them (`TwinSettings::json`), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settings: Option<serde_json::Value>,
    /// Every code settled, in code order.
    pub settled: Vec<SettledCode>,
}

impl StaticSweep {
    /// The sweep of `settled` codes: sorted into code order, the worst taken in that
    /// order (so a merge of shards equals the unsharded sweep).
    pub fn from_settled(mut settled: Vec<SettledCode>, population: String) -> Self {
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
            population,
            settings: None,
            settled,
        }
    }

    /// One sweep from the sweeps of every shard.
    pub fn merge(parts: Vec<StaticSweep>) -> Self {
        let population = parts
            .first()
            .map(|p| p.population.clone())
            .unwrap_or_default();
        let settings = parts.first().and_then(|p| p.settings.clone());
        let mut merged = Self::from_settled(
            parts.into_iter().flat_map(|p| p.settled).collect(),
            population,
        );
        merged.settings = settings;
        merged
    }
}

/// Settle the codes of `set` (those of `shard`, counted in that
/// sequence) for `settle_s` each, one twin state per code on the current rayon pool;
/// the worst is taken in code order afterwards, so the result is identical whatever the
/// thread count.
pub fn static_sweep(
    model: &Arc<TwinModel>,
    set: &CodeSet,
    settle_s: f64,
    shard: crate::shard::Shard,
    progress: &dyn crate::planner::experiments::Progress,
) -> Result<StaticSweep, TwinError> {
    let codes: Vec<Code> = set
        .codes()
        .into_iter()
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
    Ok(StaticSweep::from_settled(settled, set.describe()))
}

/// How a line is traced: the planner's ramp, allowable error (m, position only) and seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceSpec {
    pub ramp: usize,
    pub allowable_error_m: f64,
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
#[allow(clippy::too_many_arguments)]
pub fn trace(
    inputs: &TwinInputs,
    settings: &TwinSettings,
    from: &Code,
    to: &Code,
    precision_frames: &[usize],
    spec: &TraceSpec,
    sink: &mut dyn TwinSink,
    progress: &dyn crate::progress::Progress,
) -> Result<Vec<TraceRow>, ExperimentError> {
    let crate::model::Arm::Spatial(chain) = inputs.arm() else {
        return Err(ExperimentError::NotSpatial);
    };
    let checker = GridChecker::for_field(chain, &ObstacleField::None, CheckMode::Paper, None)?;
    // The line joins end-frame origins: position-only tracking (w_rot = 0), the target
    // frame keeps the start's orientation.
    let mut target = chain.tip(from);
    target.translation = chain.tip(to).translation;
    let model = inputs.model(settings)?;
    let mut rows = Vec::new();
    let mut offset_s = 0.0;
    for &n in precision_frames {
        let opts = PlannerOptions {
            precision_frames: n,
            ramp: spec.ramp,
            allowable_error: spec.allowable_error_m,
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
        let exec = execute(&mut twin, &p.commanded, 5.0 * inputs.stroke_time_s(), sink)?;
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
        "Tracing the line from the end-frame origin of {from} to that of {to} (RFC, obstacle-free, ramp {}, allowable error {} m)\n{}",
        spec.ramp,
        spec.allowable_error_m,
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

/// The ensemble of `nominal` (a run of `from -> to` at `settings`) and `runs - 1` more
/// with gravity raised by 1 ..= runs - 1 ppm, one twin per run on the current rayon pool
/// (the result does not depend on the thread count).
#[allow(clippy::too_many_arguments)]
pub fn transition_ensemble(
    inputs: &TwinInputs,
    settings: &TwinSettings,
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
            let model = inputs.model(&perturbed_gravity(*settings, ppm))?;
            let run = run_from_rest(model, from, to, inputs.stroke_time_s(), duration_s);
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

#[cfg(test)]
mod tests {
    use super::{CodeSet, MAX_SWEEP_CODES};

    #[test]
    fn code_sets_never_overflow_and_sample_large_arms() {
        // The prototype: every 16th of 512, in code order; all 512 with stride 1.
        let p = CodeSet::new(3, 16);
        assert!(!p.sampled());
        assert_eq!(p.len(), 32);
        let codes = p.codes();
        assert_eq!(
            (codes[0].to_string(), codes[1].to_string()),
            ("111".into(), "131".into())
        );
        assert_eq!(p.describe(), "every 16th of the 512 codes");
        assert_eq!(CodeSet::new(3, 1).codes().len(), 512);
        // 22, 32 and 200 modules: 8^n past u64 (and, at 200, past u128) is sampled, not
        // enumerated or wrapped to zero.
        for n in [22usize, 32, 200] {
            let s = CodeSet::new(n, 16);
            assert!(s.sampled(), "{n}");
            let codes = s.codes();
            assert!(codes.len() > MAX_SWEEP_CODES - 5 && codes.len() <= MAX_SWEEP_CODES);
            assert!(codes.iter().all(|c| c.to_string().len() == n));
            assert!(s.describe().contains("drawn at random"), "{}", s.describe());
        }
        assert!(CodeSet::new(200, 1).describe().contains("8^200"));
        assert!(CodeSet::new(22, 1).describe().contains("8^22 = 7.38e19"));
    }
}
