//! `dahm twin calibrate|transition|static`: the pneumatic arm's twin (library code in
//! `twin`), printed, plotted and recorded. Plans in the twin: `twin_plan`.

use super::{
    Bar, announce_work, finish_recorder, note_uncalibrated, open_recorder, parse_code, pool,
};
use super::{count_in, print_json, twin_inputs, twin_inputs_with, write_atomic, write_json};
use crate::cli::Failure;
use crate::cli::args::seconds_in;
use crate::cli::args::{TwinCalibrateArgs, TwinStaticArgs, TwinTransitionArgs};
use crate::cli::outln;
use crate::telemetry::rerun_log::TwinRecorder;
use crate::twin::brake::{BrakeOptions, brake_search};
use crate::twin::experiments as ex;
use crate::twin::inputs::MissingCalibration;
use crate::twin::replay::{self, TransitionRun, run_braked_transition};

pub fn calibrate(args: &TwinCalibrateArgs) -> Result<(), Failure> {
    seconds_in("--stroke-time-s", args.stroke_time_s, 0.05, 30.0)?;
    count_in("--iterations", args.iterations, 1, 100)?;
    let (inputs, settings) = twin_inputs_with(&args.files, MissingCalibration::UseDefaults)?;
    let model = inputs.model(&settings).map_err(Failure::run)?;
    let start = vec![inputs.pneumatics().default_flow; model.cylinders().len()];
    let cal = {
        let bar = Bar::new(args.iterations + 1, "calibrate");
        replay::calibrate(&model, &start, args.stroke_time_s, args.iterations, &bar)
            .map_err(Failure::run)?
    };
    let out = args.output.as_deref().unwrap_or(inputs.calibration_path());
    let text = cal
        .file_text(&args.files.model, &settings)
        .map_err(Failure::run)?;
    write_atomic(out, text.as_bytes())?;
    if args.json {
        let mut j = cal.json();
        j["settings"] = settings.json();
        print_json(&j)?;
    } else {
        outln!(
            "{}\n{}",
            cal.extension.markdown(),
            cal.retraction.markdown()
        );
    }
    eprintln!("calibration saved: {}", out.display());
    Ok(())
}

pub fn transition(args: &TwinTransitionArgs) -> Result<(), Failure> {
    let (inputs, settings) = twin_inputs(&args.files)?;
    let from = parse_code(inputs.arm(), "--from", &args.from)?;
    let to = parse_code(inputs.arm(), "--to", &args.to)?;
    let duration = args.duration_s.unwrap_or(2.5 * inputs.stroke_time_s());
    // At least ten steps of the 1 ms world.
    seconds_in("--duration-s", duration, 0.01, 600.0)?;
    if let Some(k) = args.ensemble {
        count_in("--ensemble", k, 2, 64)?;
    }
    let brake = args
        .brake_s
        .as_deref()
        .map(|text| parse_brake(text, duration))
        .transpose()?;
    if brake.is_some() && args.ensemble.is_some() {
        return Err(Failure::bad(
            "--brake-s: not with --ensemble (the ensemble's runs are not braked)".to_owned(),
        ));
    }
    if brake.is_some() && args.brake_search {
        return Err(Failure::bad(
            "--brake-search: not with --brake-s (the search tries its own windows)".to_owned(),
        ));
    }
    let brake_options = BrakeOptions::full(duration);
    let modules = inputs.arm().module_count();
    let runs = (args.ensemble.unwrap_or(1)
        + if args.brake_search {
            brake_options.windows()
        } else {
            0
        }) as f64;
    announce_work(
        args.files.no_budget,
        runs * duration * settings.cpu_s_per_simulated_s(modules),
        &format!("{runs} run(s) of {duration} s, {}", settings.describe()),
    )?;
    note_uncalibrated(&inputs);
    let mut twin = inputs.twin(&from, &settings).map_err(Failure::run)?;
    let rec = open_recorder(&args.record, &format!("recordings/twin_{from}_{to}.rrd"))?;
    // A disabled recorder's sink records nothing.
    let run: TransitionRun = {
        let mut sink = TwinRecorder::new(&rec, twin.settings().dt_s);
        let windows = brake.map(|w| vec![Some(w); twin.model().cylinders().len()]);
        run_braked_transition(
            &mut twin,
            &from,
            &to,
            inputs.stroke_time_s(),
            duration,
            windows.as_deref(),
            None,
            &mut sink,
        )
        .map_err(Failure::run)?
    };
    let ensemble = match args.ensemble {
        Some(k) => {
            let bar = Bar::new(k - 1, "ensemble");
            Some(
                ex::transition_ensemble(&inputs, &settings, &run, &from, &to, duration, k, &bar)
                    .map_err(Failure::run)?,
            )
        }
        None => None,
    };
    let brake_search = if args.brake_search {
        let bar = Bar::new(brake_options.windows(), "brake search");
        Some(
            brake_search(twin.model(), &from, &to, &run, &brake_options, &bar)
                .map_err(Failure::run)?,
        )
    } else {
        None
    };
    if let Some(path) = &args.plot {
        crate::telemetry::plot::plot_cylinders(path, &run).map_err(Failure::run)?;
        eprintln!("plot: {}", path.display());
    }
    let mirror = crate::twin::replay::mirror_defect(twin.model(), &from, &to, &run);
    let (deviation_m, deviation_module) =
        crate::twin::deviation::series_deviation_m(twin.model(), &from, &to, &run.lengths_m)
            .map_err(Failure::run)?;
    if args.json {
        let mut j = run.json(args.series);
        j["settings"] = settings.json();
        j["brake_s"] = serde_json::json!(brake.map(|(on, off)| [on, off]));
        if let Some(b) = &brake_search {
            j["brake_search"] = serde_json::to_value(b).map_err(Failure::run)?;
        }
        j["max_deviation_from_path_m"] = serde_json::json!(deviation_m);
        j["max_deviation_from_path_module"] = serde_json::json!(deviation_module);
        j["mirror_defect"] = serde_json::to_value(mirror).map_err(Failure::run)?;
        if let Some(e) = &ensemble {
            j["ensemble"] = serde_json::to_value(e).map_err(Failure::run)?;
        }
        print_json(&j)?;
    } else {
        outln!("{}", run.markdown());
        if let Some((on, off)) = brake {
            outln!("braked: every valve back to {from} from {on} s to {off} s after the command");
        }
        outln!(
            "module frames leave their constant-speed paths by at most {:.1} mm (module {deviation_module}, sampled every {:.0} ms)",
            1e3 * deviation_m,
            1e3 * run.times_s.get(1).map_or(0.0, |t| t - run.times_s[0])
        );
        if let Some(m) = &mirror {
            outln!("{}", m.line());
        }
        if let Some(e) = &ensemble {
            outln!("\n{}", e.markdown());
        }
        if let Some(b) = &brake_search {
            outln!("\n{}", b.markdown());
        }
    }
    if let Some(path) = finish_recorder(rec)? {
        eprintln!("recording: {}", path.display());
    }
    Ok(())
}

/// `--brake-s ON,OFF`: two seconds after the command, `0 <= ON < OFF <= duration_s`.
fn parse_brake(text: &str, duration_s: f64) -> Result<(f64, f64), Failure> {
    let bad = || {
        Failure::bad(format!(
            "--brake-s: expected ON,OFF in seconds with 0 <= ON < OFF <= the duration ({duration_s} s), found {text:?}"
        ))
    };
    let (on, off) = text.split_once(',').ok_or_else(bad)?;
    let (on, off): (f64, f64) = (
        on.trim().parse().map_err(|_| bad())?,
        off.trim().parse().map_err(|_| bad())?,
    );
    if !(on.is_finite() && off.is_finite() && 0.0 <= on && on < off && off <= duration_s) {
        return Err(bad());
    }
    Ok((on, off))
}

pub fn static_fidelity(args: &TwinStaticArgs) -> Result<(), Failure> {
    let (inputs, settings) = twin_inputs(&args.files)?;
    seconds_in("--settle-s", args.settle_s, 0.0, 60.0)?;
    let model = inputs.model(&settings).map_err(Failure::run)?;
    let stride = if args.all { 1 } else { 16 };
    let shard = args.shard.unwrap_or(crate::shard::Shard::WHOLE);
    let set = ex::CodeSet::new(model.chain().module_count(), stride);
    let total = shard.indices(set.len()).count();
    let pool = pool(args.threads)?;
    announce_work(
        args.files.no_budget,
        total as f64 * args.settle_s * settings.cpu_s_per_simulated_s(model.chain().module_count()),
        &format!(
            "{total} codes settled for {} s, {}",
            args.settle_s,
            settings.describe()
        ),
    )?;
    let t0 = std::time::Instant::now();
    let mut sweep = {
        let bar = Bar::new(total, "twin static");
        pool.install(|| ex::static_sweep(&model, &set, args.settle_s, shard, &bar))
            .map_err(Failure::run)?
    };
    sweep.settings = Some(settings.json());
    if let (Some(shard), Some(path)) = (args.shard, &args.json) {
        // Everything the settled figures depend on: the files' contents and the settings.
        let settings = format!(
            "model {}, pneumatics {:?}, flows {:?}, settings {:?}, stride {stride}, settle {} s",
            args.files.model.display(),
            inputs.pneumatics(),
            inputs.flows(),
            settings,
            args.settle_s
        );
        let part = crate::shard::Part::new("twin-static", settings, shard, &sweep);
        write_json(path, &part)?;
        outln!(
            "shard {shard}: {} codes settled; part: {}",
            sweep.codes,
            path.display()
        );
        return Ok(());
    }
    outln!(
        "{} configurations settled ({}) for {} s each: worst module-frame error {:.3} mm (at {}), {:.3} deg; worst closure drift {:.3} mm; {:.1} s wall",
        sweep.codes,
        sweep.population,
        args.settle_s,
        sweep.worst.frame_error_m * 1e3,
        sweep.worst_code,
        sweep.worst.frame_error_rad.to_degrees(),
        sweep.worst.closure_drift_m * 1e3,
        t0.elapsed().as_secs_f64()
    );
    if let Some(path) = &args.json {
        write_json(path, &sweep)?;
        outln!("results: {}", path.display());
    }
    Ok(())
}
