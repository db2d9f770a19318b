//! Braking a change with its own valves: the search behind `dahm twin transition
//! --brake-search`.
//!
//! Why: on the counterbalanced 20-module arm what leaves the constant-speed path is the arm
//! above a moving module carried on when that module's cylinders stop on their ends, which
//! pushes held cylinders off theirs (one cylinder of module 1 commanded from the upright
//! arm: the tip 641 mm off its path, and still off its end 8 s later). Commanding every
//! valve back to the start configuration for a while before the ends lets the cylinders'
//! own air slow them, so they arrive without the blow. The search tries one window
//! `(on, off)` per change, common to all its valves, on a grid placed on the unbraked
//! run's arrivals, and keeps the one that leaves the path least among those that settle.

use std::sync::Arc;

use rayon::prelude::*;
use serde::Serialize;

use crate::kinematics::Code;
use crate::table::markdown_table;
use crate::twin::deviation::series_deviation_m;
use crate::twin::replay::{
    MOTION_THRESHOLD, NoSink, TransitionRun, commanded_lengths_m, run_braked_transition,
};
use crate::twin::{Twin, TwinError, TwinModel};

/// The brake onsets tried, as fractions of the unbraked run's latest arrival.
pub const BRAKE_ONSETS: [f64; 10] = [0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95];
/// The brake lengths tried, s.
pub const BRAKE_LENGTHS_S: [f64; 4] = [0.25, 0.5, 1.0, 1.5];

/// One run of the change, braked over `brake_s` or not.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BrakeTrial {
    pub brake_s: Option<(f64, f64)>,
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
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BrakeSearch {
    pub from: String,
    pub to: String,
    pub duration_s: f64,
    /// The unbraked run first, then the grid's windows.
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

/// Run `from -> to` for `duration_s` braked over `brake_s` (or not) and measure it.
pub fn brake_trial(
    model: &Arc<TwinModel>,
    from: &Code,
    to: &Code,
    stroke_time_s: f64,
    duration_s: f64,
    brake_s: Option<(f64, f64)>,
) -> Result<(BrakeTrial, TransitionRun), TwinError> {
    let mut twin = Twin::new(Arc::clone(model), from)?;
    let run = run_braked_transition(
        &mut twin,
        from,
        to,
        stroke_time_s,
        duration_s,
        brake_s,
        &mut NoSink,
    )?;
    Ok((measure(model, from, to, brake_s, &run)?, run))
}

/// The figures of a run of `from -> to` braked over `brake_s` (or not).
fn measure(
    model: &TwinModel,
    from: &Code,
    to: &Code,
    brake_s: Option<(f64, f64)>,
    run: &TransitionRun,
) -> Result<BrakeTrial, TwinError> {
    let (deviation_m, deviation_module) = series_deviation_m(model, from, to, &run.lengths_m)?;
    Ok(BrakeTrial {
        brake_s,
        deviation_m,
        deviation_module,
        settled_after_s: settled_after_s(model, run, to),
        final_tip_error_m: run.final_tip_error_m,
    })
}

/// The search (module docs) around `unbraked`, the change's unbraked run of `duration_s`
/// (the one `twin transition` has already made); the windows run on the current rayon
/// pool, `progress` ticking once per window.
pub fn brake_search(
    model: &Arc<TwinModel>,
    from: &Code,
    to: &Code,
    unbraked: &TransitionRun,
    duration_s: f64,
    progress: &dyn crate::progress::Progress,
) -> Result<BrakeSearch, TwinError> {
    let run = unbraked;
    let stroke_time_s = run.stroke_time_s;
    let unbraked = measure(model, from, to, None, run)?;
    // The latest arrival of a commanded cylinder (the run's end when one never arrives).
    let arrival = run
        .cylinders
        .iter()
        .filter(|c| c.moves)
        .map(|c| c.arrival_s.unwrap_or(duration_s))
        .fold(0.0_f64, f64::max);
    let windows: Vec<(f64, f64)> = BRAKE_ONSETS
        .iter()
        .flat_map(|f| BRAKE_LENGTHS_S.iter().map(move |l| (f * arrival, l)))
        .map(|(on, l)| (on, (on + l).min(duration_s)))
        .filter(|(on, off)| on < off)
        .collect();
    let braked: Vec<BrakeTrial> = windows
        .par_iter()
        .map(|&w| {
            let t = brake_trial(model, from, to, stroke_time_s, duration_s, Some(w));
            progress.tick();
            t.map(|(trial, _)| trial)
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
        duration_s,
        trials,
        best,
    })
}

impl BrakeSearch {
    /// The unbraked run and the kept window, as a table.
    pub fn markdown(&self) -> String {
        let row = |label: &str, t: &BrakeTrial| {
            vec![
                label.to_owned(),
                t.brake_s.map_or("none".to_owned(), |(on, off)| {
                    format!("{on:.3} - {off:.3} s")
                }),
                format!("{:.1} (module {})", 1e3 * t.deviation_m, t.deviation_module),
                t.settled_after_s
                    .map_or(format!("not within {} s", self.duration_s), |s| {
                        format!("{s:.3}")
                    }),
                format!("{:.1}", 1e3 * t.final_tip_error_m),
            ]
        };
        let mut rows = vec![row("unbraked", &self.trials[0])];
        if self.best != 0 {
            rows.push(row("best window", &self.trials[self.best]));
        }
        format!(
            "brake search {} -> {}: {} windows (onsets {:?} x the latest arrival, lengths {:?} s), {} s each\n{}",
            self.from,
            self.to,
            self.trials.len() - 1,
            BRAKE_ONSETS,
            BRAKE_LENGTHS_S,
            self.duration_s,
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
