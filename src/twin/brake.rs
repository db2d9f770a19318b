//! Braking a change with its own valves: the windows in which a change's valves are
//! commanded back to its start, searched with the twin (`dahm twin transition
//! --brake-search`, and change by change for `--schedule brake` in `dahm twin execute` and
//! `dahm bench dynamics`).
//!
//! Why: on the counterbalanced 20-module arm what leaves the constant-speed path is the arm
//! above a moving module carried on when that module's cylinders stop on their ends, which
//! pushes held cylinders off theirs (one cylinder of module 1 commanded from the upright
//! arm: the tip 641 mm off its path, and still off its end 8 s later). Commanding a valve
//! back to the start configuration for a while before its cylinder's end lets the
//! cylinder's own air slow it, so it arrives without the blow.
//!
//! The search tries two placements on a grid of onsets and lengths: one window common to
//! all the change's valves, its onset a fraction of the unbraked run's latest arrival; and
//! one window per moving cylinder, its onset that fraction of the cylinder's own unbraked
//! arrival (a change whose cylinders arrive far apart needs them braked at different
//! times). Each candidate is a whole run of the change from rest, ended once the arm has
//! settled; the kept one leaves the path least among the runs that settle. Deterministic:
//! the candidates run side by side on rayon, each on its own twin.

use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::kinematics::Code;
use crate::table::markdown_table;
use crate::twin::deviation::series_deviation_m;
pub use crate::twin::replay::BrakeWindows;
use crate::twin::replay::{
    MOTION_THRESHOLD, NoSink, TransitionRun, commanded_lengths_m, run_braked_transition,
};
use crate::twin::{Twin, TwinError, TwinModel};

/// The brake onsets tried, as fractions of the unbraked run's arrivals.
pub const BRAKE_ONSETS: [f64; 10] = [0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95];
/// The brake lengths tried, s.
pub const BRAKE_LENGTHS_S: [f64; 4] = [0.25, 0.5, 1.0, 1.5];

/// How the search places a trial's windows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "placement")]
pub enum BrakePlacement {
    /// One window for every valve, `on_s` to `off_s` after the command.
    Common { on_s: f64, off_s: f64 },
    /// Each moving cylinder's valve from `onset` x its own unbraked arrival, for
    /// `length_s`.
    Aligned { onset: f64, length_s: f64 },
}

impl std::fmt::Display for BrakePlacement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Common { on_s, off_s } => write!(f, "every valve {on_s:.3} - {off_s:.3} s"),
            Self::Aligned { onset, length_s } => write!(
                f,
                "each valve from {onset} x its cylinder's arrival, for {length_s} s"
            ),
        }
    }
}

/// What the search tries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BrakeOptions {
    /// Onsets, fractions of the unbraked arrivals.
    pub onsets: Vec<f64>,
    /// Window lengths, s.
    pub lengths_s: Vec<f64>,
    /// Which placements: the common window, the per-cylinder one.
    pub common: bool,
    pub aligned: bool,
    /// Each run lasts at most this long after the command, s.
    pub duration_s: f64,
}

impl BrakeOptions {
    /// The full grid, both placements, runs of `duration_s`.
    pub fn full(duration_s: f64) -> Self {
        Self {
            onsets: BRAKE_ONSETS.to_vec(),
            lengths_s: BRAKE_LENGTHS_S.to_vec(),
            common: true,
            aligned: true,
            duration_s,
        }
    }

    /// The grid a plan's changes are searched on (`--schedule brake`): both placements,
    /// onsets 0.6-0.9, lengths 0.25-1 s, runs of at most 8 s (24 braked runs a change).
    pub fn plans() -> Self {
        Self {
            onsets: vec![0.6, 0.7, 0.8, 0.9],
            lengths_s: vec![0.25, 0.5, 1.0],
            common: true,
            aligned: true,
            duration_s: 8.0,
        }
    }

    /// How many braked runs a search makes.
    pub fn windows(&self) -> usize {
        self.onsets.len() * self.lengths_s.len() * (self.common as usize + self.aligned as usize)
    }
}

/// One run of the change, braked or not.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BrakeTrial {
    /// How its windows were placed (None: unbraked).
    pub placement: Option<BrakePlacement>,
    /// Its windows, one per cylinder (empty: unbraked).
    pub windows_s: BrakeWindows,
    /// The largest distance of a module-frame origin from its constant-speed path, m,
    /// and the module (1-based).
    pub deviation_m: f64,
    pub deviation_module: usize,
    /// When every cylinder was last more than 2 % of stroke from its commanded end (None:
    /// still so at the end of the run), s after the command.
    pub settled_after_s: Option<f64>,
    /// End-frame distance from the commanded configuration's at the end of the run, m.
    pub final_tip_error_m: f64,
}

/// A change run unbraked and with every window of the grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BrakeSearch {
    pub from: String,
    pub to: String,
    pub options: BrakeOptions,
    /// The unbraked run first, then the grid's trials.
    pub trials: Vec<BrakeTrial>,
    /// Index of the kept trial: the least deviation among the runs that settle (among all
    /// when none does); the unbraked run when no window does better.
    pub best: usize,
}

/// When every cylinder of `run` has stayed within 2 % of stroke of its end in `to`, s
/// after the command (0 when it never left it), or None when one is off at the end.
pub fn settled_after_s(model: &TwinModel, run: &TransitionRun, to: &Code) -> Option<f64> {
    let tolerance = MOTION_THRESHOLD * model.params().stroke_m;
    let ends = commanded_lengths_m(model, to);
    let mut last_off: Option<usize> = None;
    for (series, end) in run.lengths_m.iter().zip(&ends) {
        if let Some(k) = series.iter().rposition(|l| (l - end).abs() > tolerance) {
            last_off = Some(last_off.map_or(k, |m| m.max(k)));
        }
    }
    match last_off {
        None => Some(0.0),
        Some(k) if k + 1 < run.times_s.len() => Some(run.times_s[k + 1]),
        Some(_) => None,
    }
}

/// Run `from -> to` for at most `duration_s` braked over `windows_s` (or not) and measure
/// it; with `until_settled`, the run ends once the arm has settled (every cylinder within
/// 2 % of stroke of its end for 0.25 s, after the last window).
pub fn brake_trial(
    model: &Arc<TwinModel>,
    from: &Code,
    to: &Code,
    stroke_time_s: f64,
    duration_s: f64,
    windows_s: Option<&[Option<(f64, f64)>]>,
    until_settled: bool,
) -> Result<(BrakeTrial, TransitionRun), TwinError> {
    let mut twin = Twin::new(Arc::clone(model), from)?;
    let run = run_braked_transition(
        &mut twin,
        from,
        to,
        stroke_time_s,
        duration_s,
        windows_s,
        until_settled.then_some(MOTION_THRESHOLD),
        &mut NoSink,
    )?;
    let mut trial = measure(model, from, to, &run)?;
    trial.windows_s = windows_s.map(<[_]>::to_vec).unwrap_or_default();
    Ok((trial, run))
}

/// The figures of a run of `from -> to` (unbraked until the caller says otherwise).
fn measure(
    model: &TwinModel,
    from: &Code,
    to: &Code,
    run: &TransitionRun,
) -> Result<BrakeTrial, TwinError> {
    let (deviation_m, deviation_module) = series_deviation_m(model, from, to, &run.lengths_m)?;
    Ok(BrakeTrial {
        placement: None,
        windows_s: Vec::new(),
        deviation_m,
        deviation_module,
        settled_after_s: settled_after_s(model, run, to),
        final_tip_error_m: run.final_tip_error_m,
    })
}

/// The windows of `placement` for a change whose unbraked run is `run`, within
/// `duration_s`.
fn windows_of(placement: BrakePlacement, run: &TransitionRun, duration_s: f64) -> BrakeWindows {
    let arrival = |c: &crate::twin::replay::CylinderReport| c.arrival_s.unwrap_or(duration_s);
    run.cylinders
        .iter()
        .map(|c| {
            if !c.moves {
                return None;
            }
            let (on, off) = match placement {
                BrakePlacement::Common { on_s, off_s } => (on_s, off_s),
                BrakePlacement::Aligned { onset, length_s } => {
                    let on = onset * arrival(c);
                    (on, on + length_s)
                }
            };
            let off = off.min(duration_s);
            (on < off).then_some((on, off))
        })
        .collect()
}

/// The search (module docs) around `unbraked`, the change's unbraked run (`twin
/// transition` has already made it; [`search_brakes`] makes it); the trials run on the
/// current rayon pool, `progress` ticking once per trial.
pub fn brake_search(
    model: &Arc<TwinModel>,
    from: &Code,
    to: &Code,
    unbraked: &TransitionRun,
    options: &BrakeOptions,
    progress: &dyn crate::progress::Progress,
) -> Result<BrakeSearch, TwinError> {
    let run = unbraked;
    let duration_s = options.duration_s;
    let stroke_time_s = run.stroke_time_s;
    let unbraked = measure(model, from, to, run)?;
    // The latest arrival of a commanded cylinder (the run's end when one never arrives).
    let latest = run
        .cylinders
        .iter()
        .filter(|c| c.moves)
        .map(|c| c.arrival_s.unwrap_or(duration_s))
        .fold(0.0_f64, f64::max);
    let mut placements = Vec::new();
    for &f in &options.onsets {
        for &l in &options.lengths_s {
            if options.common {
                let on_s = f * latest;
                placements.push(BrakePlacement::Common {
                    on_s,
                    off_s: (on_s + l).min(duration_s),
                });
            }
            if options.aligned {
                placements.push(BrakePlacement::Aligned {
                    onset: f,
                    length_s: l,
                });
            }
        }
    }
    let braked: Vec<BrakeTrial> = placements
        .par_iter()
        .map(|&placement| {
            let windows = windows_of(placement, run, duration_s);
            let t = brake_trial(
                model,
                from,
                to,
                stroke_time_s,
                duration_s,
                Some(&windows),
                true,
            );
            progress.tick();
            t.map(|(mut trial, _)| {
                trial.placement = Some(placement);
                trial
            })
        })
        .collect::<Result<_, TwinError>>()?;
    let trials: Vec<BrakeTrial> = std::iter::once(unbraked).chain(braked).collect();
    let any_settles = trials.iter().any(|t| t.settled_after_s.is_some());
    let best = trials
        .iter()
        .enumerate()
        .filter(|(_, t)| !any_settles || t.settled_after_s.is_some())
        .min_by(|(_, a), (_, b)| a.deviation_m.total_cmp(&b.deviation_m))
        .map_or(0, |(i, _)| i);
    Ok(BrakeSearch {
        from: from.to_string(),
        to: to.to_string(),
        options: options.clone(),
        trials,
        best,
    })
}

/// The change run unbraked from rest for `options.duration_s`, then [`brake_search`].
pub fn search_brakes(
    model: &Arc<TwinModel>,
    from: &Code,
    to: &Code,
    stroke_time_s: f64,
    options: &BrakeOptions,
    progress: &dyn crate::progress::Progress,
) -> Result<BrakeSearch, TwinError> {
    let (_, unbraked) = brake_trial(
        model,
        from,
        to,
        stroke_time_s,
        options.duration_s,
        None,
        false,
    )?;
    brake_search(model, from, to, &unbraked, options, progress)
}

impl BrakeSearch {
    /// The kept trial's windows, one per cylinder (None: the unbraked run was kept).
    pub fn windows_s(&self) -> Option<&[Option<(f64, f64)>]> {
        (self.best != 0).then(|| self.trials[self.best].windows_s.as_slice())
    }

    /// The unbraked run and the kept trial, as a table.
    pub fn markdown(&self) -> String {
        let row = |label: &str, t: &BrakeTrial| {
            vec![
                label.to_owned(),
                t.placement.map_or("none".to_owned(), |p| p.to_string()),
                format!("{:.1} (module {})", 1e3 * t.deviation_m, t.deviation_module),
                t.settled_after_s
                    .map_or(format!("not within {} s", self.options.duration_s), |s| {
                        format!("{s:.3}")
                    }),
                format!("{:.1}", 1e3 * t.final_tip_error_m),
            ]
        };
        let mut rows = vec![row("unbraked", &self.trials[0])];
        if self.best != 0 {
            rows.push(row("best braked", &self.trials[self.best]));
        }
        let o = &self.options;
        let placements = match (o.common, o.aligned) {
            (true, true) => {
                "one window for every valve at the latest arrival's fraction, and one per valve at its cylinder's"
            }
            (true, false) => "one window for every valve at the latest arrival's fraction",
            (false, _) => "one window per valve at its cylinder's arrival's fraction",
        };
        format!(
            "brake search {} -> {}: {} braked runs ({placements}; onsets {:?}, lengths {:?} s), each at most {} s, ended once settled\n{}",
            self.from,
            self.to,
            self.trials.len() - 1,
            o.onsets,
            o.lengths_s,
            o.duration_s,
            markdown_table(
                &[
                    "run",
                    "valves back to the start",
                    "largest distance from the path [mm]",
                    "settled after [s]",
                    "end-frame error at the end [mm]",
                ],
                rows,
            )
        )
    }
}
