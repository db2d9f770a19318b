//! What the commands share: loading and parsing inputs into library types (one-line
//! errors naming the flag), outputs, recorders, worker pools and progress bars.

use crate::cli::outln;
use std::path::{Path, PathBuf};

use super::super::Failure;
use crate::collision::{CheckMode, GridChecker, ObstacleField, SetupError};
use crate::kinematics::{Chain, Code, Module};
use crate::model::{Arm, Model};
use crate::planner::experiments::Progress;
use crate::twin::TwinSettings;
use crate::twin::inputs::{MissingCalibration, TwinInputs};

/// Load a model; a bad file is bad input.
pub(crate) fn load_model(path: &Path) -> Result<Model, Failure> {
    crate::model::load(path).map_err(Failure::bad)
}

/// Parse a code for an arm; a bad code is bad input naming the flag.
pub(crate) fn parse_code(
    arm: &Arm,
    flag: &str,
    text: &str,
) -> Result<crate::kinematics::Code, Failure> {
    crate::kinematics::Code::parse_for(text, arm.module_count())
        .map_err(|e| Failure::bad(format!("{flag}: {e} ({})", arm.name())))
}

/// Write a file through a temporary sibling; failing is a failure of the run.
pub(crate) fn write_atomic(path: &Path, contents: &[u8]) -> Result<(), Failure> {
    crate::telemetry::files::write_atomic(path, contents).map_err(Failure::run)
}

/// Print `value` as pretty JSON on stdout.
pub(crate) fn print_json(value: &impl serde::Serialize) -> Result<(), Failure> {
    let value =
        crate::provenance::with_provenance(serde_json::to_value(value).map_err(Failure::run)?);
    outln!(
        "{}",
        serde_json::to_string_pretty(&value).map_err(Failure::run)?
    );
    Ok(())
}

/// Write `value` as pretty JSON to `path` through a temporary sibling.
pub(crate) fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), Failure> {
    crate::telemetry::files::write_json(path, value).map_err(Failure::run)
}

/// A model file shipped with dahm: relative to the working directory when present,
/// else to the source tree (so the demo also runs from elsewhere).
pub(crate) fn shipped_model(name: &str) -> PathBuf {
    let local = Path::new("models").join(name);
    if local.exists() {
        local
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("models")
            .join(name)
    }
}

/// `crosses`, `none` or a box-list file.
pub(crate) fn parse_obstacles(text: &str) -> Result<crate::collision::ObstacleField, Failure> {
    match text {
        "crosses" => Ok(crate::collision::ObstacleField::paper_crosses()),
        "none" => Ok(crate::collision::ObstacleField::None),
        path if !Path::new(path).exists() => Err(Failure::bad(format!(
            "--obstacles: expected crosses, none or a TOML box list file, found {path:?} (no such file)"
        ))),
        path => crate::collision::obstacles::read_box_file(Path::new(path))
            .map_err(|e| Failure::bad(format!("--obstacles: {e}"))),
    }
}

/// Open the run's recorder; failing to open one is a failure of the run.
pub(crate) fn open_recorder(
    args: &crate::cli::args::RecordArgs,
    default_file: &str,
) -> Result<crate::telemetry::Recorder, Failure> {
    crate::telemetry::Recorder::open("dahm", &args.options(default_file)).map_err(Failure::run)
}

/// Flush the recorder and say where the recording went.
pub(crate) fn finish_recorder(rec: crate::telemetry::Recorder) -> Result<Option<PathBuf>, Failure> {
    rec.finish().map_err(Failure::run)
}

/// A grid checker on the chain's case space with `cells` per axis (default: 4 x modules);
/// a bad cell count or obstacle field is bad input naming its flag (and the box file,
/// `obstacles` being what `--obstacles` said).
pub(crate) fn grid_checker<M: Module + PartialEq>(
    chain: &Chain<M>,
    (obstacles, field): (&str, &ObstacleField),
    mode: CheckMode,
    cells: Option<usize>,
) -> Result<GridChecker<M::Pose>, Failure> {
    GridChecker::for_field(chain, field, mode, cells).map_err(|e| match e {
        SetupError::Grid(e) => Failure::bad(format!("--cells: {e}")),
        SetupError::Obstacles(e) => obstacles_failure(obstacles, e),
        SetupError::Kinematics(e) => Failure::run(e),
    })
}

/// An obstacle field that does not fit the arm, as bad input naming `--obstacles` and,
/// for a box list, its file.
pub(crate) fn obstacles_failure(
    obstacles: &str,
    e: crate::collision::obstacles::ObstacleError,
) -> Failure {
    match obstacles {
        "crosses" | "none" => Failure::bad(format!("--obstacles: {e}")),
        file => Failure::bad(format!("--obstacles: {file}: {e}")),
    }
}

/// A worker pool of `threads` (default: all cores; at most 256).
pub(crate) fn pool(threads: Option<usize>) -> Result<rayon::ThreadPool, Failure> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        b = b.num_threads(count_in("--threads", t, 1, 256)?);
    }
    b.build().map_err(Failure::run)
}

/// `value` within `lo..=hi`, or bad input naming `flag` and the bounds.
pub(crate) fn count_in(flag: &str, value: usize, lo: usize, hi: usize) -> Result<usize, Failure> {
    if (lo..=hi).contains(&value) {
        Ok(value)
    } else {
        Err(Failure::bad(format!(
            "{flag}: expected {lo}..={hi}, found {value}"
        )))
    }
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
#[derive(Debug)]
pub(crate) struct Bar(indicatif::ProgressBar);

impl Bar {
    pub(crate) fn new(total: usize, label: &str) -> Self {
        let bar = indicatif::ProgressBar::new(total as u64);
        if let Ok(style) =
            indicatif::ProgressStyle::with_template("{msg:>14} [{bar:30}] {pos}/{len} {elapsed}")
        {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_message(label.to_owned());
        Self(bar)
    }
}

impl Progress for Bar {
    fn stage(&self, label: &str) {
        self.0.set_message(label.to_owned());
    }
    fn tick(&self) {
        self.0.inc(1);
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        self.0.finish_and_clear();
    }
}

/// The twin's inputs named on the command line (uncalibrated defaults when the
/// calibration file does not exist) and the engine and solver settings of the flags.
/// A `--calibration` named on the command line must exist; only the default path may
/// be missing (the uncalibrated defaults are then used).
pub(crate) fn twin_inputs(
    files: &crate::cli::args::TwinModelArgs,
) -> Result<(TwinInputs, TwinSettings), Failure> {
    let missing = if files.calibration.is_some() {
        MissingCalibration::Fail
    } else {
        MissingCalibration::UseDefaults
    };
    twin_inputs_with(files, missing)
}

/// The inputs with `missing` deciding what a missing calibration file means (`dahm twin
/// calibrate` writes the file it names, so it may not exist yet).
pub(crate) fn twin_inputs_with(
    files: &crate::cli::args::TwinModelArgs,
    missing: MissingCalibration,
) -> Result<(TwinInputs, TwinSettings), Failure> {
    let settings = files.solver.settings()?;
    let model = load_model(&files.model)?;
    let inputs = TwinInputs::load(
        model,
        &files.model,
        files.pneumatics.as_deref(),
        files.calibration.as_deref(),
        missing,
    )
    .map_err(Failure::bad)?;
    Ok((inputs, settings))
}

/// Say on stderr when the twin runs on the uncalibrated default flows (no calibration
/// file beside the model).
pub(crate) fn note_uncalibrated(inputs: &TwinInputs) {
    if !inputs.calibrated() {
        eprintln!(
            "note: {} not found; using the uncalibrated default flow settings",
            inputs.calibration_path().display()
        );
    }
}

/// `search` (a cached search of one change: its result and whether the cache held it)
/// on every change of `plan`, in the order of its sequence, `bar` ticked after each; and
/// how many came from the cache.
fn each_change<T>(
    plan: &crate::planner::plan_file::PlanFile,
    bar: &Bar,
    search: impl Fn(&Code, &Code) -> Result<(T, bool), crate::twin::TwinError>,
) -> Result<(Vec<T>, usize), Failure> {
    let mut found = Vec::with_capacity(plan.sequence.len().saturating_sub(1));
    let mut cached = 0;
    for w in plan.sequence.windows(2) {
        let (s, hit) = search(&w[0], &w[1]).map_err(Failure::run)?;
        cached += usize::from(hit);
        found.push(s);
        bar.tick();
    }
    Ok((found, cached))
}

/// The valve schedule of every change of `plan` ([`each_change`]).
pub(crate) fn schedule_plan(
    cache: &crate::twin::schedule::ScheduleCache,
    model: &std::sync::Arc<crate::twin::TwinModel>,
    plan: &crate::planner::plan_file::PlanFile,
    stroke_time_s: f64,
    options: &crate::twin::schedule::ScheduleOptions,
    bar: &Bar,
) -> Result<(Vec<crate::twin::schedule::ValveSchedule>, usize), Failure> {
    each_change(plan, bar, |from, to| {
        cache.schedule(model, from, to, stroke_time_s, options)
    })
}

/// The brake search of every change of `plan` ([`each_change`]).
pub(crate) fn brake_plan(
    cache: &crate::twin::schedule::ScheduleCache,
    model: &std::sync::Arc<crate::twin::TwinModel>,
    plan: &crate::planner::plan_file::PlanFile,
    stroke_time_s: f64,
    options: &crate::twin::brake::BrakeOptions,
    bar: &Bar,
) -> Result<(Vec<crate::twin::brake::BrakeSearch>, usize), Failure> {
    each_change(plan, bar, |from, to| {
        cache.brakes(model, from, to, stroke_time_s, options)
    })
}

/// A search's kept windows, or no window on any of the `cylinders` valves when the
/// unbraked run was kept.
pub(crate) fn windows_or_none(
    search: &crate::twin::brake::BrakeSearch,
    cylinders: usize,
) -> crate::twin::brake::BrakeWindows {
    search
        .windows_s()
        .map_or_else(|| vec![None; cylinders], <[_]>::to_vec)
}

/// Brake windows in s as plan files and results write them: whole ms, `[on, off]` or null.
pub(crate) fn brakes_ms(
    brakes_s: &[Vec<crate::twin::brake::BrakeWindows>],
) -> Vec<Vec<Vec<Option<[f64; 2]>>>> {
    brakes_s
        .iter()
        .map(|sub| {
            sub.iter()
                .map(|change| {
                    change
                        .iter()
                        .map(|w| w.map(|(on, off)| [(on * 1e3).round(), (off * 1e3).round()]))
                        .collect()
                })
                .collect()
        })
        .collect()
}

/// Per-change values (in the plan's sequence order) grouped as the plan's sub-problems
/// command them: one list per sub-problem, one entry per change in it.
pub(crate) fn by_sub_problem<T>(
    plan: &crate::planner::plan_file::PlanFile,
    per_change: impl IntoIterator<Item = T>,
) -> Vec<Vec<T>> {
    let mut changes = per_change.into_iter();
    plan.commanded
        .iter()
        .map(|codes| codes.iter().filter_map(|_| changes.next()).collect())
        .collect()
}

/// Valve offsets in s as plan files and results write them: whole ms.
pub(crate) fn offsets_ms(offsets_s: &[Vec<Vec<f64>>]) -> Vec<Vec<Vec<f64>>> {
    offsets_s
        .iter()
        .map(|sub| {
            sub.iter()
                .map(|change| change.iter().map(|o| (o * 1e3).round()).collect())
                .collect()
        })
        .collect()
}

/// Where valve schedules are cached: $DAHM_CACHE_DIR, else $XDG_CACHE_HOME/dahm, else
/// ~/.cache/dahm (None with --no-cache or without any of them).
pub(crate) fn schedule_cache(
    args: &crate::cli::args::ScheduleCacheArgs,
    files: &crate::cli::args::TwinModelArgs,
    inputs: &TwinInputs,
    settings: &TwinSettings,
) -> Result<crate::twin::schedule::ScheduleCache, Failure> {
    use crate::twin::schedule::ScheduleCache;
    if args.no_cache {
        return Ok(ScheduleCache::none());
    }
    let var = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    let dir = var("DAHM_CACHE_DIR")
        .or_else(|| var("XDG_CACHE_HOME").map(|d| d.join("dahm")))
        .or_else(|| var("HOME").map(|d| d.join(".cache").join("dahm")));
    // What a schedule depends on besides its change and search: the arm's URDF (its
    // bytes), the pneumatics and flows as loaded, the settings and the engine's version.
    let urdf = std::fs::read(&files.model)
        .map_err(|e| Failure::bad(format!("{}: cannot read: {e}", files.model.display())))?;
    let identity = serde_json::json!({
        "urdf_sha256": crate::provenance::settings_hash(&serde_json::Value::String(
            String::from_utf8_lossy(&urdf).into_owned()
        )),
        "pneumatics": inputs.pneumatics(),
        "flows": inputs.flows(),
        "settings": settings.json(),
        "dahm_version": env!("CARGO_PKG_VERSION"),
    });
    Ok(ScheduleCache::new(
        dir.map(|d| d.join("schedules")),
        identity,
    ))
}

/// The commanding of `commanding` and `--schedule track`'s law (`twin::tracking`; None
/// with another schedule): a tracked change lasts its reference, so it is commanded on
/// arrival, its timeout (default: the reference and the usual 5 stroke times) longer than
/// the reference. One-line errors name the flag.
pub(crate) fn commanding_and_tracking(
    schedule: &str,
    track_s: Option<f64>,
    mut commanding: crate::cli::args::CommandingArgs,
    stroke_time_s: f64,
) -> Result<
    (
        crate::twin::execution::Commanding,
        Option<crate::twin::tracking::Tracking>,
    ),
    Failure,
> {
    use crate::twin::tracking::Tracking;
    if schedule != "track" {
        if track_s.is_some() {
            return Err(Failure::bad(
                "--track-s: only with --schedule track".to_owned(),
            ));
        }
        return Ok((commanding.commanding(stroke_time_s)?, None));
    }
    let duration_s = match track_s {
        Some(t) => crate::cli::args::seconds_in("--track-s", t, 0.0, 60.0)?,
        None => Tracking::DEFAULT.duration_s,
    };
    if !commanding.on_arrival {
        return Err(Failure::bad(format!(
            "--schedule track: expected --on-arrival (a tracked change follows its {duration_s} s reference and ends when the arm has stopped)"
        )));
    }
    let timeout_s = *commanding
        .arrival_timeout_s
        .get_or_insert(duration_s + crate::twin::checker::DEFAULT_TIMEOUT_STROKES * stroke_time_s);
    if timeout_s.is_finite() && timeout_s <= duration_s {
        return Err(Failure::bad(format!(
            "--arrival-timeout-s: expected more than --track-s ({duration_s} s) with --schedule track, found {}",
            crate::diagnostics::Number(timeout_s)
        )));
    }
    let tracking = Tracking {
        duration_s,
        ..Tracking::DEFAULT
    };
    Ok((commanding.commanding(stroke_time_s)?, Some(tracking)))
}
