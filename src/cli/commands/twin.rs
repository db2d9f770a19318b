//! `dahm twin calibrate|transition|static`: the pneumatic prototype's digital twin.

use std::path::{Path, PathBuf};

use super::{finish_recorder, load_model, open_recorder, parse_code, write_atomic};
use crate::cli::Failure;
use crate::cli::args::{
    TwinAuditArgs, TwinCalibrateArgs, TwinModelArgs, TwinStaticArgs, TwinTraceArgs,
    TwinTransitionArgs,
};
use crate::kinematics::{Code, Pose as _};
use crate::model::Model;
use crate::telemetry::rerun_log::TwinRecorder;
use crate::twin::pneumatic::{CalibrationFile, FlowSettings, PneumaticsFile};
use crate::twin::replay::{NoSink, TransitionRun, calibrate as run_calibration, run_transition};
use crate::twin::world::{Twin, TwinSettings};

/// The twin's inputs, loaded and validated.
pub struct TwinInputs {
    pub model: Model,
    pub pneumatics: PneumaticsFile,
    pub flows: Vec<FlowSettings>,
    pub stroke_time_s: f64,
    pub calibration_path: PathBuf,
    pub calibrated: bool,
}

fn beside(model: &Path, suffix: &str) -> PathBuf {
    model.with_extension("").with_extension(suffix)
}

pub fn load_inputs(files: &TwinModelArgs) -> Result<TwinInputs, Failure> {
    let model = load_model(&files.model)?;
    if !matches!(model.arm, crate::model::Arm::Spatial(_)) {
        return Err(Failure::bad(format!(
            "{}: the twin needs a 3-RPS arm",
            files.model.display()
        )));
    }
    let cylinders = 3 * model.arm.module_count();
    if model.cylinders.len() != cylinders {
        return Err(Failure::bad(format!(
            "{}: expected a <dahm:cylinder> on each of the {cylinders} prismatic joints, found {}",
            files.model.display(),
            model.cylinders.len()
        )));
    }
    let pn_path = files
        .pneumatics
        .clone()
        .unwrap_or_else(|| beside(&files.model, "pneumatics.toml"));
    let pneumatics = PneumaticsFile::read(&pn_path).map_err(Failure::bad)?;
    for (joint, c) in &model.cylinders {
        let p = &pneumatics.cylinder;
        if (c.bore_m - p.bore_m).abs() > 1e-12
            || (c.rod_m - p.rod_m).abs() > 1e-12
            || (c.stroke_m - p.stroke_m).abs() > 1e-9
        {
            return Err(Failure::bad(format!(
                "{}: cylinder {joint} is bore {} rod {} stroke {} m in the URDF but {} {} {} m in the pneumatics file",
                pn_path.display(),
                c.bore_m,
                c.rod_m,
                c.stroke_m,
                p.bore_m,
                p.rod_m,
                p.stroke_m
            )));
        }
    }
    let calibration_path = files
        .calibration
        .clone()
        .unwrap_or_else(|| beside(&files.model, "calibration.toml"));
    let (flows, stroke_time_s, calibrated) = if calibration_path.exists() {
        let c = CalibrationFile::read(&calibration_path).map_err(Failure::bad)?;
        if c.flow.len() != cylinders
            || c.flow
                .iter()
                .any(|f| !(f.cap_out_m3_per_s_pa > 0.0 && f.rod_out_m3_per_s_pa > 0.0))
        {
            return Err(Failure::bad(format!(
                "{}: expected {cylinders} [[flow]] entries with positive conductances",
                calibration_path.display()
            )));
        }
        (c.flow, c.stroke_time_s, true)
    } else {
        (vec![pneumatics.default_flow; cylinders], 1.0, false)
    };
    Ok(TwinInputs {
        model,
        pneumatics,
        flows,
        stroke_time_s,
        calibration_path,
        calibrated,
    })
}

impl TwinInputs {
    pub fn twin(&self, code: &Code, flows: &[FlowSettings]) -> Result<Twin, Failure> {
        Twin::new(
            &self.model,
            self.pneumatics.cylinder,
            flows,
            code,
            TwinSettings::default(),
        )
        .map_err(Failure::run)
    }
}

fn print_run(run: &TransitionRun) {
    println!(
        "{} -> {} (stroke time {} s): final tip error {:.3} mm, {:.3} deg; max closure drift {:.3} mm",
        run.from,
        run.to,
        run.stroke_time_s,
        run.final_tip_error_m * 1e3,
        run.final_tip_error_rad.to_degrees(),
        run.max_closure_drift_m * 1e3
    );
    println!(
        "| module | cylinder | moves | max dev (stroke) | rms dev | start delay s | arrival s |"
    );
    println!("|---|---|---|---|---|---|---|");
    let opt = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("{x:.3}"));
    for c in &run.cylinders {
        println!(
            "| {} | {} | {} | {:.3} | {:.3} | {} | {} |",
            c.module,
            c.cylinder,
            if c.moves { "yes" } else { "no" },
            c.max_dev,
            c.rms_dev,
            opt(c.start_delay_s),
            opt(c.arrival_s)
        );
    }
}

pub fn calibrate(args: &TwinCalibrateArgs) -> Result<(), Failure> {
    if !(args.stroke_time_s.is_finite() && args.stroke_time_s > 0.05 && args.stroke_time_s < 30.0) {
        return Err(Failure::bad(format!(
            "--stroke-time-s: expected 0.05..30 s, found {}",
            args.stroke_time_s
        )));
    }
    let inputs = load_inputs(&args.files)?;
    let n = inputs.model.arm.module_count();
    let start = vec![inputs.pneumatics.default_flow; 3 * n];
    let build = |code: &Code, flows: &[FlowSettings]| {
        Twin::new(
            &inputs.model,
            inputs.pneumatics.cylinder,
            flows,
            code,
            TwinSettings::default(),
        )
    };
    let cal = run_calibration(&build, n, &start, args.stroke_time_s, args.iterations)
        .map_err(Failure::run)?;
    let file = CalibrationFile {
        stroke_time_s: cal.stroke_time_s,
        iterations: cal.iterations,
        flow: cal.flows.clone(),
    };
    let out = args
        .output
        .clone()
        .unwrap_or_else(|| inputs.calibration_path.clone());
    let text = format!(
        "# Meter-out settings of {} written by `dahm twin calibrate --stroke-time-s {}` ({} iterations).\n# One [[flow]] per cylinder, module-major, leg-minor; conductances in m^3/(s Pa).\n{}",
        args.files.model.display(),
        cal.stroke_time_s,
        cal.iterations,
        toml::to_string(&file).map_err(Failure::run)?
    );
    write_atomic(&out, text.as_bytes())?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "stroke_time_s": cal.stroke_time_s,
                "flows": cal.flows,
                "extension": cal.extension.cylinders,
                "retraction": cal.retraction.cylinders,
            }))
            .map_err(Failure::run)?
        );
    } else {
        print_run(&cal.extension);
        print_run(&cal.retraction);
    }
    eprintln!("calibration saved: {}", out.display());
    Ok(())
}

pub fn transition(args: &TwinTransitionArgs) -> Result<(), Failure> {
    let inputs = load_inputs(&args.files)?;
    let from = parse_code(&inputs.model.arm, "--from", &args.from)?;
    let to = parse_code(&inputs.model.arm, "--to", &args.to)?;
    let duration = args.duration_s.unwrap_or(2.5 * inputs.stroke_time_s);
    if !(duration.is_finite() && duration > 0.0 && duration <= 600.0) {
        return Err(Failure::bad(format!(
            "--duration-s: expected 0..600 s, found {duration}"
        )));
    }
    if !inputs.calibrated {
        eprintln!(
            "note: {} not found; using the uncalibrated default flow settings",
            inputs.calibration_path.display()
        );
    }
    let mut twin = inputs.twin(&from, &inputs.flows)?;
    let rec = open_recorder(
        &args.record,
        &format!("recordings/twin_{}_{}.rrd", from, to),
    )?;
    let run = {
        let mut sink = TwinRecorder::new(&rec, twin.settings.dt_s);
        if rec.is_enabled() {
            run_transition(
                &mut twin,
                &from,
                &to,
                inputs.stroke_time_s,
                duration,
                &mut sink,
            )
        } else {
            run_transition(
                &mut twin,
                &from,
                &to,
                inputs.stroke_time_s,
                duration,
                &mut NoSink,
            )
        }
    };
    if let Some(path) = &args.plot {
        crate::telemetry::plot::plot_cylinders(path, &run).map_err(Failure::run)?;
        eprintln!("plot: {}", path.display());
    }
    if args.json {
        let mut j = serde_json::json!({
            "from": run.from, "to": run.to, "stroke_time_s": run.stroke_time_s,
            "cylinders": run.cylinders,
            "max_closure_drift_m": run.max_closure_drift_m,
            "final_tip_error_m": run.final_tip_error_m,
        });
        if args.series {
            j["series"] = serde_json::json!({"times_s": run.times_s, "lengths_m": run.lengths_m, "ideal_m": run.ideal_m});
        }
        println!(
            "{}",
            serde_json::to_string_pretty(&j).map_err(Failure::run)?
        );
    } else {
        print_run(&run);
    }
    if let Some(path) = finish_recorder(rec)? {
        eprintln!("recording: {}", path.display());
    }
    Ok(())
}

pub fn static_fidelity(args: &TwinStaticArgs) -> Result<(), Failure> {
    let inputs = load_inputs(&args.files)?;
    let n = inputs.model.arm.module_count();
    let total = 8usize.pow(n as u32);
    let stride = if args.all { 1 } else { 16 };
    let (mut worst_m, mut worst_rad, mut worst_drift) = (0.0_f64, 0.0_f64, 0.0_f64);
    let mut worst_code = String::new();
    let mut count = 0;
    let t0 = std::time::Instant::now();
    for index in (0..total).step_by(stride) {
        let states: Vec<u8> = (0..n)
            .map(|k| ((index >> (3 * (n - 1 - k))) & 7) as u8)
            .collect();
        let Some(code) = Code::from_states(states) else {
            continue;
        };
        let mut twin = inputs.twin(&code, &inputs.flows)?;
        for _ in 0..(args.settle_s / twin.settings.dt_s).round() as usize {
            twin.step();
        }
        let (d, a) = twin.tip_error(&code);
        let frames = twin.module_frames();
        let fk = match &inputs.model.arm {
            crate::model::Arm::Spatial(c) => c.frames(&code),
            crate::model::Arm::Planar(_) => Vec::new(),
        };
        let (dm, am) = frames.iter().zip(&fk).fold((d, a), |(dm, am), (t, f)| {
            (dm.max(f.position_distance_m(t)), am.max(f.angle_to_rad(t)))
        });
        if dm > worst_m {
            worst_code = code.to_string();
        }
        worst_m = worst_m.max(dm);
        worst_rad = worst_rad.max(am);
        worst_drift = worst_drift.max(twin.closure_drift_m());
        count += 1;
    }
    println!(
        "{count} configurations settled for {} s each: worst module-frame error {:.3} mm (at {worst_code}), {:.3} deg; worst closure drift {:.3} mm; {:.1} s wall",
        args.settle_s,
        worst_m * 1e3,
        worst_rad.to_degrees(),
        worst_drift * 1e3,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

#[derive(Debug, serde::Serialize)]
struct TraceRow {
    precision_frames: usize,
    sequence: Vec<String>,
    constant_speed: crate::planner::PlanErrors,
    twin: crate::planner::PlanErrors,
    twin_duration_s: f64,
    max_closure_drift_m: f64,
}

pub fn trace(args: &TwinTraceArgs) -> Result<(), Failure> {
    use crate::collision::{CheckMode, ObstacleField};
    use crate::planner::bench::{Method, plan_with};
    use crate::planner::{GaOptions, PlannerOptions, Problem, TbtOptions, evaluate};
    let inputs = load_inputs(&args.files)?;
    let from = parse_code(&inputs.model.arm, "--from", &args.from)?;
    let to = parse_code(&inputs.model.arm, "--to", &args.to)?;
    if args.precision_frames.is_empty() || args.precision_frames.iter().any(|n| *n < 2 || *n > 50) {
        return Err(Failure::bad(
            "--precision-frames: expected numbers in 2..=50, e.g. 2,3,5",
        ));
    }
    if args.ramp == 0 || !(args.epsilon.is_finite() && args.epsilon >= 0.0) {
        return Err(Failure::bad(
            "--ramp must be >= 1 and --epsilon a finite number >= 0",
        ));
    }
    let crate::model::Arm::Spatial(chain) = &inputs.model.arm else {
        return Err(Failure::bad("the twin needs a 3-RPS arm"));
    };
    let checker = super::plan::grid_checker(chain, &ObstacleField::None, CheckMode::Paper)?;
    // The line joins end-frame origins: position-only tracking (w_rot = 0), the target
    // frame keeps the start's orientation.
    let start_tip = chain.tip(&from);
    let mut target = start_tip;
    target.translation = chain.tip(&to).translation;
    let rec = open_recorder(
        &args.record,
        &format!("recordings/twin_trace_{from}_{to}.rrd"),
    )?;
    let mut rows = Vec::new();
    let mut offset = 0.0;
    for &n in &args.precision_frames {
        let opts = PlannerOptions {
            precision_frames: n,
            ramp: args.ramp,
            allowable_error: args.epsilon,
            tbt: TbtOptions {
                w_rot_m_per_rad: 0.0,
                ..TbtOptions::default()
            },
            ..PlannerOptions::default()
        };
        let problem = Problem {
            start: from.clone(),
            target,
        };
        let mut plan = plan_with(
            chain,
            &checker,
            &problem,
            &opts,
            Method::Rfc,
            &GaOptions::default(),
            args.seed,
        );
        let ideal = evaluate(chain, &mut plan, &opts).map_err(Failure::run)?;
        let mut twin = inputs.twin(&from, &inputs.flows)?;
        let exec = {
            let mut sink = TwinRecorder::new(&rec, twin.settings.dt_s);
            sink.time_offset_s = offset;
            crate::twin::replay::execute(
                &mut twin,
                &plan.commanded,
                5.0 * inputs.stroke_time_s,
                &mut sink,
            )
        };
        offset += exec.duration_s + 1.0;
        let twin_errors = crate::planner::metrics::errors_of_paths(
            &plan.precision_frames,
            &exec.reached,
            &exec.traced,
            0.0,
            opts.sampling.per_segment,
        );
        rows.push(TraceRow {
            precision_frames: n,
            sequence: plan.sequence.iter().map(Code::to_string).collect(),
            constant_speed: ideal,
            twin: twin_errors,
            twin_duration_s: exec.duration_s,
            max_closure_drift_m: exec.max_closure_drift_m,
        });
    }
    if let Some(path) = &args.plot {
        let pts: Vec<(usize, [f64; 4])> = rows
            .iter()
            .map(|r| {
                (
                    r.precision_frames,
                    [
                        r.constant_speed.error1.distance,
                        r.twin.error1.distance,
                        r.constant_speed.error2.distance,
                        r.twin.error2.distance,
                    ],
                )
            })
            .collect();
        crate::telemetry::plot::plot_trace_errors(path, &pts).map_err(Failure::run)?;
        eprintln!("plot: {}", path.display());
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&rows).map_err(Failure::run)?
        );
    } else {
        println!(
            "Tracing the line from the end-frame origin of {from} to that of {to} (RFC, obstacle-free, ramp {}, epsilon {} m)",
            args.ramp, args.epsilon
        );
        println!(
            "| precision frames | commanded | error I const. speed [mm] | error I twin [mm] | error II const. speed [mm] | error II twin [mm] | twin time s |"
        );
        println!("|---|---|---|---|---|---|---|");
        for r in &rows {
            println!(
                "| {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
                r.precision_frames,
                r.sequence.len() - 1,
                r.constant_speed.error1.distance * 1e3,
                r.twin.error1.distance * 1e3,
                r.constant_speed.error2.distance * 1e3,
                r.twin.error2.distance * 1e3,
                r.twin_duration_s
            );
        }
    }
    if let Some(path) = finish_recorder(rec)? {
        eprintln!("recording: {}", path.display());
    }
    Ok(())
}

pub fn audit(args: &TwinAuditArgs) -> Result<(), Failure> {
    use crate::collision::{CheckMode, obstacles};
    let inputs = load_inputs(&args.files)?;
    let field = super::parse_obstacles(&args.obstacles)?;
    let text = std::fs::read_to_string(&args.plan)
        .map_err(|e| Failure::bad(format!("{}: cannot read: {e}", args.plan.display())))?;
    let json: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Failure::bad(format!("{}: not JSON: {e}", args.plan.display())))?;
    let Some(codes) = json.get("sequence").and_then(|s| s.as_array()) else {
        return Err(Failure::bad(format!(
            "{}: expected a \"sequence\" array of configuration codes",
            args.plan.display()
        )));
    };
    let mut sequence = Vec::new();
    for (i, c) in codes.iter().enumerate() {
        let text = c.as_str().ok_or_else(|| {
            Failure::bad(format!(
                "{}: sequence[{i}] is not a string",
                args.plan.display()
            ))
        })?;
        sequence.push(parse_code(
            &inputs.model.arm,
            &format!("{}: sequence[{i}]", args.plan.display()),
            text,
        )?);
    }
    if sequence.len() < 2 {
        return Err(Failure::bad(format!(
            "{}: the sequence needs at least two configurations",
            args.plan.display()
        )));
    }
    let crate::model::Arm::Spatial(chain) = &inputs.model.arm else {
        return Err(Failure::bad("the twin needs a 3-RPS arm"));
    };
    let checker = super::plan::grid_checker_with(chain, &field, CheckMode::Paper, args.cells)?;
    let grid_free: Vec<bool> = sequence
        .windows(2)
        .map(|w| !checker.check(&w[0], &w[1]).is_collision())
        .collect();
    let mut twin = inputs.twin(&sequence[0], &inputs.flows)?;
    twin.add_obstacles(&inputs.model, &obstacles::shapes(&field, &checker.grid));
    let rec = open_recorder(&args.record, "recordings/twin_audit.rrd")?;
    crate::telemetry::rerun_log::log_scene(
        &rec,
        &checker.grid,
        &checker.obstacles,
        &obstacles::shapes(&field, &checker.grid),
    )
    .map_err(Failure::run)?;
    let steps = {
        let mut sink = TwinRecorder::new(&rec, twin.settings.dt_s);
        crate::twin::replay::audit(
            &mut twin,
            &sequence,
            &grid_free,
            5.0 * inputs.stroke_time_s,
            &mut sink,
        )
    };
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&steps).map_err(Failure::run)?
        );
    } else {
        println!(
            "| change | grid (constant speed) | twin contact steps | max penetration mm | missed by the grid |"
        );
        println!("|---|---|---|---|---|");
        for s in &steps {
            println!(
                "| {} -> {} | {} | {} | {:.2} | {} |",
                s.from,
                s.to,
                if s.grid_collision_free {
                    "free"
                } else {
                    "collision"
                },
                s.contact_steps,
                s.max_penetration_m * 1e3,
                if s.missed_by_grid { "YES" } else { "no" }
            );
        }
        let missed = steps.iter().filter(|s| s.missed_by_grid).count();
        println!(
            "{missed} of {} changes touch an obstacle in the twin although the grid called them free",
            steps.len()
        );
    }
    if let Some(path) = finish_recorder(rec)? {
        eprintln!("recording: {}", path.display());
    }
    Ok(())
}
