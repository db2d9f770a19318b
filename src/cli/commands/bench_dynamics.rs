//! `dahm bench dynamics`: Table I's 3D problems planned on the twin's arm and executed in
//! its twin (library code in `twin::experiments::dynamics`), printed, as JSON and plotted.

use super::bench::set_spec;
use super::{Bar, announce_work, pool, twin_inputs, write_json};
use crate::cli::Failure;
use crate::cli::args::{BenchDynamicsArgs, PlannerCollision, TwinModelArgs};
use crate::cli::outln;
use crate::twin::experiments as twin_ex;

pub fn dynamics(args: &BenchDynamicsArgs) -> Result<(), Failure> {
    if let Some(path) = &args.replot {
        return replot(path, args.versus.as_deref(), args.plot.as_deref());
    }
    let files = TwinModelArgs {
        model: args.model.clone(),
        pneumatics: args.pneumatics.clone(),
        calibration: args.calibration.clone(),
        solver: args.solver.clone(),
        no_budget: args.no_budget,
    };
    let (inputs, settings) = twin_inputs(&files)?;
    super::count_in("--problems", args.problems, 1, 100_000)?;
    let set = set_spec(
        &args.planner,
        args.problems,
        args.seed,
        true,
        args.shard,
        true,
    )?;
    let dynamic = (args.planner.collision == PlannerCollision::Dynamic)
        .then(|| -> Result<_, Failure> {
            let margin_m = args.dynamic_margin_m;
            if !(margin_m.is_finite() && (0.0..=0.1).contains(&margin_m)) {
                return Err(Failure::bad(format!(
                    "--dynamic-margin-m: expected a clearance from 0 to 0.1 m, found {margin_m}"
                )));
            }
            Ok(twin_ex::DynamicCheckSpec {
                margin_m,
                rounds: super::count_in("--dynamic-rounds", args.dynamic_rounds, 0, 1000)?,
            })
        })
        .transpose()?;
    let mut commanding_args = args.commanding;
    if dynamic.is_some() {
        // The twin's verdicts are on changes commanded from rest and settled: the
        // executions wait for each change to end, as the verdicts did, and as long.
        commanding_args.on_arrival = true;
        commanding_args
            .arrival_timeout_s
            .get_or_insert(crate::twin::checker::DYNAMIC_TIMEOUT_STROKES * inputs.stroke_time_s());
        commanding_args
            .arrival_tolerance
            .get_or_insert(crate::twin::checker::DYNAMIC_TOLERANCE);
    }
    let (commanding, tracking) = super::commanding_and_tracking(
        &args.schedule,
        args.track_s,
        commanding_args,
        inputs.stroke_time_s(),
    )?;
    if dynamic.is_some() && !args.commanding.on_arrival {
        eprintln!("--collision dynamic: every plan is commanded on arrival (--on-arrival)");
    }
    let schedule = match args.schedule.as_str() {
        "twin" => Some(twin_ex::ValveScheduling::Offsets(
            crate::twin::schedule::ScheduleOptions {
                max_evaluations: super::count_in(
                    "--schedule-evaluations",
                    args.schedule_evaluations,
                    2,
                    100_000,
                )?,
                ..Default::default()
            },
        )),
        "brake" => Some(twin_ex::ValveScheduling::Brakes(
            crate::twin::brake::BrakeOptions::plans(),
        )),
        _ => None,
    };
    let cache = super::schedule_cache(&args.cache, &files, &inputs, &settings)?;
    let via_levels = match (args.dynamics_via, args.dynamics_weight) {
        (None, _) => 0,
        (Some(_), None) => {
            return Err(Failure::bad(
                "--dynamics-via: only with --dynamics-weight".to_owned(),
            ));
        }
        (Some(levels), Some(_)) => super::count_in(
            "--dynamics-via",
            levels,
            0,
            crate::planner::options::MAX_VIA_LEVELS,
        )?,
    };
    let dynamics_weight = args
        .dynamics_weight
        .map(|weight| -> Result<_, Failure> {
            if !(weight.is_finite() && weight > 0.0 && weight <= 1000.0) {
                return Err(Failure::bad(format!(
                    "--dynamics-weight: expected a weight above 0 and at most 1000, found {weight}"
                )));
            }
            Ok(twin_ex::DynamicsWeight {
                weight,
                cost: match args.dynamics_cost.as_str() {
                    "timing" => twin_ex::DeviationCost::Timing,
                    "displacement" => twin_ex::DeviationCost::Displacement,
                    _ => twin_ex::DeviationCost::Twin,
                },
                via_levels,
            })
        })
        .transpose()?;
    let timing = match (&args.timing, dynamics_weight.map(|w| w.cost)) {
        (Some(path), Some(twin_ex::DeviationCost::Timing)) => {
            Some(read_timing(path, inputs.stroke_time_s())?)
        }
        (None, Some(twin_ex::DeviationCost::Timing)) => {
            return Err(Failure::bad(
                "--dynamics-cost timing: expected --timing FILE.json (written by dahm twin timing -o)"
                    .to_owned(),
            ));
        }
        (Some(_), _) => {
            return Err(Failure::bad(
                "--timing: only with --dynamics-weight and --dynamics-cost timing".to_owned(),
            ));
        }
        (None, _) => None,
    };
    let spec = twin_ex::DynamicsSpec {
        set,
        settings,
        commanding,
        repairs: super::count_in("--repairs", args.repairs, 0, 100)?,
        dynamic,
        schedule,
        dynamics_weight,
        tracking,
    };
    // A 3D Table I plan commands about 15 changes; the executed motion is checked against
    // the constant-speed one and the obstacles at every step (about twice the engine's
    // own cost).
    let plans = twin_ex::dynamics_work(&spec) as f64;
    let n = inputs.arm().module_count();
    let pool = pool(args.threads)?;
    // The dynamic checker's plans (half the plans then) verify about 15 changes more a
    // plan, as long as the execution's; a schedule search runs each change up to its
    // evaluations, each run about a third of a change's longest; a brake search runs
    // the change once unbraked and its braked runs, each ended once settled (about a
    // third of the longest too).
    let searches = match &spec.schedule {
        None => 0.0,
        Some(twin_ex::ValveScheduling::Offsets(o)) => o.max_evaluations as f64 / 3.0,
        Some(twin_ex::ValveScheduling::Brakes(o)) => 1.0 + o.windows() as f64 / 3.0,
    };
    // A weighted RFC plan (one per problem and case) runs in the twin each of the
    // 1 + restarts candidates of its ~30 sub-sub-problems, about half a change long.
    let weighing = match dynamics_weight.map(|w| w.cost) {
        Some(twin_ex::DeviationCost::Twin) => {
            (spec.set.shard.indices(spec.set.problems).count() * twin_ex::DYNAMICS_CASES.len())
                as f64
                * (1 + spec.set.opts.rfc_restarts) as f64
                * 30.0
                * 0.5
        }
        // The gain's fit: its random changes, each about half a change long.
        Some(twin_ex::DeviationCost::Displacement) => {
            twin_ex::DISPLACEMENT_FIT_CHANGES.iter().sum::<usize>() as f64 * 0.5
        }
        _ => 0.0,
    };
    announce_work(
        args.no_budget,
        (plans
            * ((1 + spec.repairs + usize::from(dynamic.is_some())) as f64 + searches)
            * 15.0
            * 2.0
            + weighing)
            * commanding.longest_change_s()
            * settings.cpu_s_per_simulated_s(n),
        &format!("bench dynamics, {plans} plans, {}", settings.describe()),
    )?;
    let study = {
        let bar = Bar::new(twin_ex::dynamics_work(&spec), "bench dynamics");
        pool.install(|| twin_ex::dynamics_study(&inputs, &spec, &cache, timing.as_ref(), &bar))
            .map_err(Failure::run)?
    };
    if let Some(path) = &args.write_scatter {
        let header = format!(
            "The 3d_scatter case of `dahm bench dynamics --seed {}` on {}: {:?}.\n{}",
            spec.set.seed,
            args.model.display(),
            study.scatter,
            crate::provenance::Provenance::current().describe()
        );
        let text = crate::collision::obstacles::box_file_text(&study.scattered, &header);
        super::write_atomic(path, text.as_bytes())?;
        outln!("3d_scatter boxes: {}", path.display());
    }
    if let (Some(shard), Some(path)) = (args.shard, &args.json) {
        let settings_text = format!(
            "bench-dynamics {}, {:?}, repairs {}, dynamic {:?}, schedule {:?}, dynamics weight {:?}, timing {:?}, {}, model {}",
            set.settings_text(),
            commanding,
            spec.repairs,
            spec.dynamic,
            spec.schedule,
            spec.dynamics_weight,
            timing,
            settings.describe(),
            args.model.display()
        );
        let part = crate::shard::Part::new("bench-dynamics", settings_text, shard, &study);
        write_json(path, &part)?;
        outln!(
            "shard {shard}: {} plans; part: {}",
            study.records.len(),
            path.display()
        );
        return Ok(());
    }
    outln!("{}", study.markdown());
    let o = &spec.set.opts;
    outln!(
        "arm {}; planner: {:?} checker, {} precision frames, ramp {}, allowable error {} m, {:?} IK, {} via levels; the exact checker draws the problems and audits the plans; {}",
        args.model.display(),
        args.planner.collision,
        o.precision_frames,
        o.ramp,
        o.allowable_error,
        o.tbt.ik,
        o.via_levels,
        settings.describe()
    );
    if let Some(path) = &args.json {
        write_json(path, &study)?;
        outln!("results: {}", path.display());
    }
    if let Some(path) = &args.plot {
        crate::telemetry::plot::plot_dynamics(path, &study).map_err(Failure::run)?;
        outln!("plot: {}", path.display());
    }
    Ok(())
}

/// The timing model of a `dahm twin timing -o` file, refused unless it was fitted with
/// the arm's stroke time.
fn read_timing(
    path: &std::path::Path,
    stroke_time_s: f64,
) -> Result<crate::twin::timing::TimingModel, Failure> {
    let bad = |what: String| Failure::bad(format!("{}: {what}", path.display()));
    let text = std::fs::read_to_string(path).map_err(|e| bad(format!("cannot read: {e}")))?;
    let fit: crate::twin::timing::TimingFit = serde_json::from_str(&text).map_err(|e| {
        bad(format!(
            "expected a timing model (dahm twin timing -o): {e}"
        ))
    })?;
    if (fit.model.stroke_time_s - stroke_time_s).abs() > 1e-9 {
        return Err(bad(format!(
            "model.stroke_time_s: fitted for a stroke time of {} s, but the arm's is {stroke_time_s} s",
            fit.model.stroke_time_s
        )));
    }
    Ok(fit.model)
}

/// `--replot STUDY.json [--versus OTHER.json]`: the table and plot of a written study,
/// or of two studies of the same plans side by side.
fn replot(
    path: &std::path::Path,
    versus: Option<&std::path::Path>,
    plot: Option<&std::path::Path>,
) -> Result<(), Failure> {
    let study = read_study(path)?;
    outln!("{}", study.markdown());
    if let Some(other_path) = versus {
        let other = read_study(other_path)?;
        outln!("{}", other.markdown());
        let key = |r: &twin_ex::DynamicsRecord| {
            (
                r.case.clone(),
                r.method,
                r.checker.clone(),
                r.dynamics_weight.to_bits(),
                r.index,
            )
        };
        let same = study.records.len() == other.records.len()
            && study
                .records
                .iter()
                .zip(&other.records)
                .all(|(a, b)| key(a) == key(b));
        if !same || study.seed != other.seed {
            return Err(Failure::bad(format!(
                "{}: records: expected the plans of {} (the same problems, seed, cases, methods and checkers)",
                other_path.display(),
                path.display()
            )));
        }
        if let Some(plot) = plot {
            let name = |p: &std::path::Path| {
                p.file_stem().map_or_else(
                    || p.display().to_string(),
                    |s| s.to_string_lossy().into_owned(),
                )
            };
            crate::telemetry::plot::plot_dynamics_versus(
                plot,
                (&name(path), &study),
                (&name(other_path), &other),
            )
            .map_err(Failure::run)?;
            outln!("plot: {}", plot.display());
        }
        return Ok(());
    }
    if let Some(plot) = plot {
        crate::telemetry::plot::plot_dynamics(plot, &study).map_err(Failure::run)?;
        outln!("plot: {}", plot.display());
    }
    Ok(())
}

/// A study written by `bench dynamics --json` (or merged), or a one-line error naming
/// the file.
fn read_study(path: &std::path::Path) -> Result<twin_ex::DynamicsStudy, Failure> {
    let bad = |what: String| Failure::bad(format!("{}: {what}", path.display()));
    let size = std::fs::metadata(path)
        .map_err(|e| bad(format!("cannot read: {e}")))?
        .len();
    if size > super::merge::MAX_PART_BYTES {
        return Err(bad(format!(
            "{size} bytes; a study is at most {} (256 MiB)",
            super::merge::MAX_PART_BYTES
        )));
    }
    let text = std::fs::read_to_string(path).map_err(|e| bad(format!("cannot read: {e}")))?;
    serde_json::from_str(&text)
        .map_err(|e| bad(format!("expected a bench dynamics study (--json): {e}")))
}
