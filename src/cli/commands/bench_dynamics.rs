//! `dahm bench dynamics`: Table I's 3D problems planned on the twin's arm and executed in
//! its twin (library code in `twin::experiments::dynamics`), printed, as JSON and plotted.

use super::bench::set_spec;
use super::{Bar, announce_work, pool, twin_inputs, write_json};
use crate::cli::Failure;
use crate::cli::args::{BenchDynamicsArgs, TwinModelArgs};
use crate::cli::outln;
use crate::twin::experiments as twin_ex;

pub fn dynamics(args: &BenchDynamicsArgs) -> Result<(), Failure> {
    let files = TwinModelArgs {
        model: args.model.clone(),
        pneumatics: args.pneumatics.clone(),
        calibration: args.calibration.clone(),
        solver: args.solver.clone(),
        no_budget: args.no_budget,
    };
    let (inputs, settings) = twin_inputs(&files)?;
    super::count_in("--problems", args.problems, 1, 100_000)?;
    let set = set_spec(&args.planner, args.problems, args.seed, true, args.shard)?;
    let commanding = args.commanding.commanding(inputs.stroke_time_s())?;
    let spec = twin_ex::DynamicsSpec {
        set,
        settings,
        commanding,
        repairs: super::count_in("--repairs", args.repairs, 0, 100)?,
    };
    // A 3D Table I plan commands about 15 changes; the executed motion is checked against
    // the constant-speed one and the obstacles at every step (about twice the engine's
    // own cost).
    let plans = twin_ex::dynamics_work(&spec) as f64;
    let n = inputs.arm().module_count();
    let pool = pool(args.threads)?;
    announce_work(
        args.no_budget,
        plans
            * (1 + spec.repairs) as f64
            * 15.0
            * commanding.longest_change_s()
            * 2.0
            * settings.cpu_s_per_simulated_s(n),
        &format!("bench dynamics, {plans} plans, {}", settings.describe()),
    )?;
    let study = {
        let bar = Bar::new(twin_ex::dynamics_work(&spec), "bench dynamics");
        pool.install(|| twin_ex::dynamics_study(&inputs, &spec, &bar))
            .map_err(Failure::run)?
    };
    if let (Some(shard), Some(path)) = (args.shard, &args.json) {
        let settings_text = format!(
            "bench-dynamics {}, {:?}, repairs {}, {}, model {}",
            set.settings_text(),
            commanding,
            spec.repairs,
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
        "arm {}; planner: {:?} checker, {} precision frames, ramp {}, allowable error {} m, {:?} IK; the exact checker draws the problems and audits the plans; {}",
        args.model.display(),
        args.planner.collision,
        o.precision_frames,
        o.ramp,
        o.allowable_error,
        o.tbt.ik,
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
