//! `dahm bench twin|twin-scaling`: the twin's solver benchmark and its cost against the
//! number of modules (library code in `twin::experiments`), printed as tables, with JSON.

use super::{Bar, count_in, twin_inputs, write_json};
use crate::cli::Failure;
use crate::cli::args::{BenchTwinArgs, BenchTwinScalingArgs};
use crate::cli::{out, outln};
use crate::twin::experiments as twin_ex;

/// `dahm bench twin`: each engine's cost and static fidelity, the flags' settings
/// against the other engine and (optionally) both against the converged rapier model,
/// and the sensitivity floor (`twin::experiments::bench_twin`).
pub fn twin(args: &BenchTwinArgs) -> Result<(), Failure> {
    count_in("--repeats", args.repeats, 1, 100)?;
    count_in("--static-stride", args.static_stride, 1, 1 << 24)?;
    if let Some(k) = args.static_codes {
        count_in("--static-codes", k, 1, twin_ex::MAX_SWEEP_CODES)?;
    }
    count_in("--compare", args.compare, 0, 1000)?;
    if let Some(n) = args.converged {
        count_in("--converged", n, 8, 1024)?;
    }
    count_in("--converged-pgs", args.converged_pgs, 1, 64)?;
    if args.converged_engine == crate::twin::Engine::Reduced
        && (args.converged_pgs != 1 || args.converged_warmstart)
    {
        return Err(Failure::bad(
            "--converged-pgs and --converged-warmstart: rapier's settings; the reduced engine's converged run takes only --converged SUBSTEPS",
        ));
    }
    if let Some(n) = args.sensitivity {
        count_in("--sensitivity", n, 1, 10_000)?;
    }
    let (inputs, settings) = twin_inputs(&args.files)?;
    let spec = twin_ex::BenchTwinSpec {
        settings,
        sweep: args.sweep,
        repeats: args.repeats,
        static_stride: args.static_stride,
        static_codes: args.static_codes,
        compare: args.compare,
        converged: args.converged.map(|n| (n, args.converged_pgs)),
        converged_engine: args.converged_engine,
        converged_warmstart: args.converged_warmstart,
        sensitivity_ppm: args.sensitivity,
        shard: args.shard.unwrap_or(crate::shard::Shard::WHOLE),
    };
    super::announce_work(
        args.files.no_budget,
        twin_ex::bench_twin_cpu_s(&inputs, &spec),
        &format!("bench twin, {}", settings.describe()),
    )?;
    let result = {
        let bar = Bar::new(twin_ex::bench_twin_work(&spec), "bench twin");
        twin_ex::bench_twin(&inputs, &spec, &bar).map_err(Failure::run)?
    };
    if let (Some(shard), Some(path)) = (args.shard, &args.json) {
        // Everything the parts must share: the spec but for the shard.
        let whole = twin_ex::BenchTwinSpec {
            shard: crate::shard::Shard::WHOLE,
            ..spec
        };
        let settings_text = format!("bench-twin {whole:?}");
        let part = crate::shard::Part::new("bench-twin", settings_text, shard, &result);
        write_json(path, &part)?;
        outln!(
            "shard {shard}: {} settings, {} transitions; part: {}",
            result.settings.len(),
            result
                .comparison
                .as_ref()
                .map_or(0, |c| c.transitions.len()),
            path.display()
        );
        return Ok(());
    }
    let modules = inputs.arm().module_count();
    out!(
        "{}",
        result.markdown(
            modules,
            settings.dt_s,
            args.repeats,
            &twin_ex::bench_code_set(modules, args.static_stride, args.static_codes)
        )
    );
    if let Some(path) = &args.json {
        write_json(path, &result)?;
        eprintln!("results: {}", path.display());
    }
    Ok(())
}

/// `dahm bench twin-scaling`: both engines' cost per step on stacks of the prototype's
/// module.
pub fn twin_scaling(args: &BenchTwinScalingArgs) -> Result<(), Failure> {
    count_in("--repeats", args.repeats, 1, 100)?;
    if args.modules.is_empty() {
        return Err(Failure::bad(
            "--modules: expected module counts, e.g. 3,6,10,20,50",
        ));
    }
    for &n in &args.modules {
        count_in("--modules", n, 1, 200)?;
    }
    if let Some(s) = args.simulated_s {
        crate::cli::args::seconds_in("--simulated-s", s, 0.0, 60.0)?;
    }
    let (inputs, settings) = twin_inputs(&args.files)?;
    let simulated = |n: usize| args.simulated_s.unwrap_or(if n <= 10 { 2.5 } else { 0.5 });
    let other = twin_ex::other_engine(&settings);
    let cpu_s: f64 = args
        .modules
        .iter()
        .map(|&n| {
            simulated(n)
                * args.repeats as f64
                * (settings.cpu_s_per_simulated_s(n) + other.cpu_s_per_simulated_s(n))
        })
        .sum();
    super::announce_work(
        args.files.no_budget,
        cpu_s,
        &format!(
            "bench twin-scaling, {} and {}",
            settings.describe(),
            other.describe()
        ),
    )?;
    let p = inputs.pneumatics();
    let result = {
        let bar = Bar::new(args.modules.len(), "bench twin-scaling");
        twin_ex::twin_scaling(
            &p.cylinder,
            &p.default_flow,
            settings,
            &args.modules,
            &simulated,
            args.repeats,
            &bar,
        )
        .map_err(Failure::run)?
    };
    out!(
        "{}",
        result.markdown(settings.engine.name(), other.engine.name())
    );
    outln!(
        "CPU time on one thread, the fastest of {} run(s) each; {}; the other engine: {}",
        args.repeats,
        settings.describe(),
        other.describe()
    );
    if let Some(path) = &args.json {
        write_json(path, &result)?;
        outln!("results: {}", path.display());
    }
    Ok(())
}
