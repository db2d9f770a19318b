//! Valve schedules: when each valve of a change switches, chosen with the twin so that the
//! moving cylinders keep together.
//!
//! Why: in the twin a change's cylinders do not move together (on the prototype's
//! 333 -> 666 they start 37 to 367 ms after the command), so the arm leaves the path the
//! constant-speed assumption plans. When every moving cylinder has covered the same
//! fraction of its stroke at every instant, the lengths lie on the constant-speed path in
//! length space (only the timing along it differs), so the **spread** (the largest
//! difference of stroke fraction between two moving cylinders at one instant, over the
//! change) measures how far from the planned path the arm runs, whatever the clock. A
//! schedule that switches the early valves later shrinks it.
//!
//! A schedule is one switching offset per valve after the change's command (the
//! simplest case of a valve schedule; every offset at 0 is the unscheduled change). It is
//! found by a deterministic search on the twin itself: the offsets that line up every
//! cylinder's half-stroke crossing, then a pattern search (every single-offset move of
//! +-step evaluated, the best kept, the step shrunk when none improves), each candidate a
//! whole run of the change, the candidates of a round run side by side on rayon.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use std::sync::Arc;

use super::model::{TwinError, TwinModel};
use super::replay::{MOTION_THRESHOLD, Valves, commanded_lengths_m};
use super::state::Twin;
use crate::kinematics::Code;

/// How the schedule search runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduleOptions {
    /// No valve switches later than this after the change's command, s.
    pub max_offset_s: f64,
    /// The pattern search's steps, s, largest first (each used until no move improves).
    pub steps_s: Vec<f64>,
    /// At most this many candidate runs in all (the search stops there and keeps the best).
    pub max_evaluations: usize,
    /// A run lasts until every moving cylinder has arrived, or this many stroke times
    /// after its last valve switched.
    pub stroke_times: f64,
}

impl Default for ScheduleOptions {
    fn default() -> Self {
        Self {
            max_offset_s: 0.4,
            steps_s: vec![0.032, 0.008, 0.002],
            max_evaluations: 2000,
            stroke_times: 2.5,
        }
    }
}

/// One run of a change under a schedule: its spread and timing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduledChange {
    /// Per cylinder (model order): the valve's switching offset after the change's
    /// command, s (0 for cylinders that do not move).
    pub offsets_s: Vec<f64>,
    /// The largest difference of stroke fraction between two moving cylinders at one
    /// instant (0..1), and when it happened after the command, s.
    pub spread: f64,
    pub spread_at_s: f64,
    /// Per cylinder: from the change's command until 2 % of the stroke is covered, and
    /// until within 2 % of the commanded end, s (None: not in the run; also for
    /// cylinders that do not move).
    pub start_s: Vec<Option<f64>>,
    pub arrival_s: Vec<Option<f64>>,
    /// From the command until every moving cylinder had arrived, s (None: one did not).
    pub duration_s: Option<f64>,
}

/// The schedule the search found for a change, beside the unscheduled change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValveSchedule {
    pub from: String,
    pub to: String,
    /// The cylinders the change moves (model order).
    pub moving: Vec<usize>,
    /// Every valve switched at the command (the change as the planner assumes it).
    pub without: ScheduledChange,
    /// The best schedule found.
    pub with: ScheduledChange,
    /// Candidate runs the search made.
    pub evaluations: usize,
    pub options: ScheduleOptions,
}

/// Every cylinder's commanded length in `from` and in `to`, m (model order).
pub(super) fn ends_m(model: &TwinModel, from: &Code, to: &Code) -> Vec<(f64, f64)> {
    commanded_lengths_m(model, from)
        .into_iter()
        .zip(commanded_lengths_m(model, to))
        .collect()
}

/// Which cylinders a change moves, and their lengths at the two ends, m.
struct Change {
    from: Code,
    to: Code,
    ends_m: Vec<(f64, f64)>,
    moving: Vec<usize>,
}

impl Change {
    fn new(model: &TwinModel, from: &Code, to: &Code) -> Self {
        let ends_m = ends_m(model, from, to);
        let moving = (0..ends_m.len())
            .filter(|&i| ends_m[i].0 != ends_m[i].1)
            .collect();
        Self {
            from: from.clone(),
            to: to.clone(),
            ends_m,
            moving,
        }
    }
}

/// Run `change` from rest with each moving cylinder's valve switched `offsets_s[i]` after
/// the command (rounded to the twin's step), until every moving cylinder has arrived or
/// `limit_s` after the command.
fn run(
    model: &Arc<TwinModel>,
    change: &Change,
    offsets_s: &[f64],
    limit_s: f64,
) -> Result<ScheduledChange, TwinError> {
    let mut twin = Twin::new(Arc::clone(model), &change.from)?;
    let dt = twin.settings().dt_s;
    let stroke_m = model.params().stroke_m;
    let n = change.ends_m.len();
    // A held cylinder's valve already stands where the change commands it.
    let mut valves = Valves::new(Some(offsets_s), n, dt);
    let (mut start, mut arrival) = (vec![None; n], vec![None; n]);
    let (mut spread, mut spread_at) = (0.0_f64, 0.0);
    let mut duration = None;
    let steps = (limit_s / dt).ceil() as usize;
    for k in 0..steps {
        valves.switch(&mut twin, &change.to, k as f64 * dt);
        twin.step()?;
        let t = (k + 1) as f64 * dt;
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &i in &change.moving {
            let (l0, l1) = change.ends_m[i];
            let len = twin.cylinder_length(i).length_m;
            let fraction = (len - l0) / (l1 - l0);
            lo = lo.min(fraction);
            hi = hi.max(fraction);
            if start[i].is_none() && (len - l0).abs() >= MOTION_THRESHOLD * stroke_m {
                start[i] = Some(t);
            }
            if arrival[i].is_none() && (len - l1).abs() <= MOTION_THRESHOLD * stroke_m {
                arrival[i] = Some(t);
            }
        }
        if hi - lo > spread {
            spread = hi - lo;
            spread_at = t;
        }
        if change.moving.iter().all(|&i| arrival[i].is_some()) {
            duration = Some(t);
            break;
        }
    }
    Ok(ScheduledChange {
        offsets_s: offsets_s.to_vec(),
        spread,
        spread_at_s: spread_at,
        start_s: start,
        arrival_s: arrival,
        duration_s: duration,
    })
}

/// Offsets shifted so that the earliest moving valve switches at the command, each
/// within `[0, max]` and on the twin's step.
fn normalised(offsets_s: &[f64], moving: &[usize], max_s: f64, dt_s: f64) -> Vec<f64> {
    let least = moving
        .iter()
        .map(|&i| offsets_s[i])
        .fold(f64::INFINITY, f64::min);
    let least = if least.is_finite() { least } else { 0.0 };
    offsets_s
        .iter()
        .enumerate()
        .map(|(i, o)| {
            if moving.contains(&i) {
                ((o - least).clamp(0.0, max_s) / dt_s).round() * dt_s
            } else {
                0.0
            }
        })
        .collect()
}

/// The schedule of `from -> to` on `model` that the search finds (module docs), beside
/// the unscheduled change; runs last `options.stroke_times` of `stroke_time_s` after the
/// last switch at most. Deterministic: the same on any number of threads.
pub fn schedule(
    model: &Arc<TwinModel>,
    from: &Code,
    to: &Code,
    stroke_time_s: f64,
    options: &ScheduleOptions,
) -> Result<ValveSchedule, TwinError> {
    let change = Change::new(model, from, to);
    let dt = model.settings().dt_s;
    let stroke_time = stroke_time_s;
    let limit = |offsets: &[f64]| {
        offsets.iter().fold(0.0_f64, |a, &b| a.max(b)) + options.stroke_times * stroke_time
    };
    let n = change.ends_m.len();
    let zero = vec![0.0; n];
    let without = run(model, &change, &zero, limit(&zero))?;
    let mut evaluations = 1;
    // Start from the offsets that line up each cylinder's half-stroke crossing, estimated
    // from its start and arrival in the unscheduled run.
    let half: Vec<Option<f64>> = (0..n)
        .map(|i| match (without.start_s[i], without.arrival_s[i]) {
            (Some(a), Some(b)) => Some(0.5 * (a + b)),
            _ => None,
        })
        .collect();
    let latest = change
        .moving
        .iter()
        .filter_map(|&i| half[i])
        .fold(0.0_f64, f64::max);
    let lined: Vec<f64> = (0..n)
        .map(|i| half[i].map_or(0.0, |h| latest - h))
        .collect();
    let lined = normalised(&lined, &change.moving, options.max_offset_s, dt);
    let mut best = without.clone();
    if change.moving.len() > 1 {
        let candidate = run(model, &change, &lined, limit(&lined))?;
        evaluations += 1;
        if candidate.spread < best.spread {
            best = candidate;
        }
    }
    // Pattern search: every single-offset move of +-step, the best kept.
    for &step in &options.steps_s {
        loop {
            if change.moving.len() < 2 || evaluations >= options.max_evaluations {
                break;
            }
            let mut moves: Vec<Vec<f64>> = Vec::new();
            for &i in &change.moving {
                for sign in [-1.0, 1.0] {
                    let mut o = best.offsets_s.clone();
                    o[i] += sign * step;
                    let o = normalised(&o, &change.moving, options.max_offset_s, dt);
                    if o != best.offsets_s && !moves.contains(&o) {
                        moves.push(o);
                    }
                }
            }
            moves.truncate(options.max_evaluations - evaluations);
            let runs: Vec<ScheduledChange> = moves
                .par_iter()
                .map(|o| run(model, &change, o, limit(o)))
                .collect::<Result<_, _>>()?;
            evaluations += runs.len();
            // The first of the least spreads (candidates in a fixed order).
            let winner = runs
                .into_iter()
                .fold(None::<ScheduledChange>, |acc, r| match acc {
                    Some(a) if a.spread <= r.spread => Some(a),
                    _ => Some(r),
                });
            match winner {
                Some(w) if w.spread < best.spread - SPREAD_TOLERANCE => best = w,
                _ => break,
            }
        }
    }
    Ok(ValveSchedule {
        from: from.to_string(),
        to: to.to_string(),
        moving: change.moving,
        without,
        with: best,
        evaluations,
        options: options.clone(),
    })
}

/// A move must cut the spread by more than this (fraction of stroke) to be kept.
const SPREAD_TOLERANCE: f64 = 1e-4;

impl ValveSchedule {
    /// The per-valve table `dahm twin schedule` prints.
    pub fn markdown(&self, model: &TwinModel) -> String {
        let ms = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("{:.0}", x * 1e3));
        let rows = model
            .cylinders()
            .iter()
            .enumerate()
            .filter(|(i, _)| self.moving.contains(i))
            .map(|(i, c)| {
                vec![
                    (c.module + 1).to_string(),
                    (c.leg + 1).to_string(),
                    format!("{:.0}", self.with.offsets_s[i] * 1e3),
                    ms(self.without.start_s[i]),
                    ms(self.with.start_s[i]),
                    ms(self.without.arrival_s[i]),
                    ms(self.with.arrival_s[i]),
                ]
            });
        format!(
            "{} -> {}: spread {:.1} points of stroke at {:.0} ms without a schedule, {:.1} points at {:.0} ms with it ({:.2}x smaller); every cylinder arrived after {} ms without, {} ms with ({} runs of the change searched)\n{}",
            self.from,
            self.to,
            self.without.spread * 100.0,
            self.without.spread_at_s * 1e3,
            self.with.spread * 100.0,
            self.with.spread_at_s * 1e3,
            self.without.spread / self.with.spread.max(1e-12),
            ms(self.without.duration_s),
            ms(self.with.duration_s),
            self.evaluations,
            crate::table::markdown_table(
                &[
                    "module",
                    "cylinder",
                    "valve offset ms",
                    "start ms without",
                    "start ms with",
                    "arrival ms without",
                    "arrival ms with",
                ],
                rows
            )
        )
    }
}

/// Schedules for several changes (`dahm twin schedule --compare N`) and their medians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduleStudy {
    pub schedules: Vec<ValveSchedule>,
    /// Medians over the changes of the spread without and with the schedule (0..1).
    pub median_spread_without: f64,
    pub median_spread_with: f64,
}

/// The middle value of `values` (the mean of the two middle ones for an even count).
pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// [`schedule`] for each of `changes` in turn (each search parallel inside), `done`
/// called after each.
pub fn study(
    model: &Arc<TwinModel>,
    changes: &[(Code, Code)],
    stroke_time_s: f64,
    options: &ScheduleOptions,
    done: &dyn Fn(),
) -> Result<ScheduleStudy, TwinError> {
    let mut schedules = Vec::with_capacity(changes.len());
    for (from, to) in changes {
        schedules.push(schedule(model, from, to, stroke_time_s, options)?);
        done();
    }
    let spreads = |f: fn(&ValveSchedule) -> f64| schedules.iter().map(f).collect::<Vec<_>>();
    Ok(ScheduleStudy {
        median_spread_without: median(&spreads(|s| s.without.spread)),
        median_spread_with: median(&spreads(|s| s.with.spread)),
        schedules,
    })
}

impl ScheduleStudy {
    /// The table `dahm twin schedule --compare N` prints.
    pub fn markdown(&self) -> String {
        let ms = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("{:.0}", x * 1e3));
        let rows = self.schedules.iter().map(|s| {
            vec![
                format!("{} -> {}", s.from, s.to),
                s.moving.len().to_string(),
                format!("{:.1}", s.without.spread * 100.0),
                format!("{:.1}", s.with.spread * 100.0),
                format!("{:.2}", s.without.spread / s.with.spread.max(1e-12)),
                ms(s.without.duration_s),
                ms(s.with.duration_s),
                s.evaluations.to_string(),
            ]
        });
        format!(
            "{}\nmedian spread over the {} changes: {:.1} points of stroke without a schedule, {:.1} with it ({:.2}x smaller)\n",
            crate::table::markdown_table(
                &[
                    "change",
                    "moving cylinders",
                    "spread without (points)",
                    "spread with",
                    "ratio",
                    "all arrived ms, without",
                    "with",
                    "runs searched",
                ],
                rows
            ),
            self.schedules.len(),
            self.median_spread_without * 100.0,
            self.median_spread_with * 100.0,
            self.median_spread_without / self.median_spread_with.max(1e-12),
        )
    }
}

/// Schedules found before, kept on disk: one JSON file per arm, calibration, settings,
/// search options and change (a search costs hundreds of runs of the change; a plan
/// repeats changes, and so do studies).
#[derive(Debug, Clone)]
pub struct ScheduleCache {
    /// Where the files go (None: no cache).
    dir: Option<std::path::PathBuf>,
    /// What the schedules depend on besides the change and the search (the model's
    /// files, flows and settings, the dahm version), as JSON.
    identity: serde_json::Value,
}

impl ScheduleCache {
    /// A cache in `dir` for schedules of the inputs `identity` describes.
    pub fn new(dir: Option<std::path::PathBuf>, identity: serde_json::Value) -> Self {
        Self { dir, identity }
    }

    /// No cache: every schedule is searched.
    pub fn none() -> Self {
        Self::new(None, serde_json::Value::Null)
    }

    /// The file of one search: `kind` and a hash of the identity, the search's options,
    /// the stroke time and the change.
    fn path(
        &self,
        kind: &str,
        from: &Code,
        to: &Code,
        stroke_time_s: f64,
        options: &impl Serialize,
    ) -> Option<std::path::PathBuf> {
        let dir = self.dir.as_ref()?;
        let key = serde_json::json!({
            "identity": self.identity,
            "options": options,
            "stroke_time_s": stroke_time_s,
            "from": from.to_string(),
            "to": to.to_string(),
        });
        let hash = crate::provenance::settings_hash(&key);
        Some(dir.join(format!("{kind}-{hash}.json")))
    }

    /// A search's result read from its file when the file holds one that `fits`, else
    /// `search`ed and stored; and whether it was read. A file that cannot be read or does
    /// not fit is searched again and replaced; one that cannot be written is skipped (the
    /// result is the same either way).
    fn cached<T: Serialize + serde::de::DeserializeOwned>(
        path: Option<std::path::PathBuf>,
        fits: impl Fn(&T) -> bool,
        search: impl FnOnce() -> Result<T, TwinError>,
    ) -> Result<(T, bool), TwinError> {
        if let Some(p) = &path
            && let Ok(text) = std::fs::read_to_string(p)
            && let Ok(s) = serde_json::from_str::<T>(&text)
            && fits(&s)
        {
            return Ok((s, true));
        }
        let s = search()?;
        if let (Some(p), Ok(text)) = (&path, serde_json::to_string(&s)) {
            let _ = store(p, &text);
        }
        Ok((s, false))
    }

    /// The schedule of `from -> to` ([`schedule`]), read from the cache when it holds
    /// it, searched and stored otherwise; and whether it was read.
    pub fn schedule(
        &self,
        model: &Arc<TwinModel>,
        from: &Code,
        to: &Code,
        stroke_time_s: f64,
        options: &ScheduleOptions,
    ) -> Result<(ValveSchedule, bool), TwinError> {
        let path = self.path("schedule", from, to, stroke_time_s, options);
        Self::cached(
            path,
            |s: &ValveSchedule| {
                s.from == from.to_string()
                    && s.to == to.to_string()
                    && s.with.offsets_s.len() == model.cylinders().len()
                    && s.options == *options
            },
            || schedule(model, from, to, stroke_time_s, options),
        )
    }

    /// The brake windows of `from -> to` ([`crate::twin::brake::search_brakes`]), read
    /// from the cache when it holds them, searched and stored otherwise; and whether they
    /// were read.
    pub fn brakes(
        &self,
        model: &Arc<TwinModel>,
        from: &Code,
        to: &Code,
        stroke_time_s: f64,
        options: &crate::twin::brake::BrakeOptions,
    ) -> Result<(crate::twin::brake::BrakeSearch, bool), TwinError> {
        use crate::twin::brake::{BrakeSearch, search_brakes};
        let path = self.path("brakes", from, to, stroke_time_s, options);
        let n = model.cylinders().len();
        Self::cached(
            path,
            |s: &BrakeSearch| {
                s.from == from.to_string()
                    && s.to == to.to_string()
                    && s.options == *options
                    && s.best < s.trials.len()
                    && s.windows_s().is_none_or(|w| w.len() == n)
            },
            || {
                search_brakes(
                    model,
                    from,
                    to,
                    stroke_time_s,
                    options,
                    &crate::progress::Silent,
                )
            },
        )
    }
}

/// Write `text` to `path` through a temporary sibling (a reader never sees half a file).
fn store(path: &std::path::Path, text: &str) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)
}
