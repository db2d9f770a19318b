//! `dahm bench table1|fig8|fig9|ik-gap|twin`: the paper's experiments and the twin's
//! solver benchmark (library code in `planner::experiments` and `twin::experiments`),
//! printed as tables, with JSON and SVG outputs.

use super::{Bar, count_in, pool, twin_inputs, write_json};
use crate::cli::Failure;
use crate::cli::args::{BenchTwinArgs, FigArgs, IkGapArgs, PlannerArgs, Table1Args};
use crate::planner::experiments::{self as ex, Figure, SetSpec};
use crate::twin::experiments as twin_ex;
use crate::twin::world::Fidelity;

fn set_spec(
    planner: &PlannerArgs,
    problems: usize,
    seed: u64,
    audit: bool,
    shard: Option<crate::shard::Shard>,
) -> Result<SetSpec, Failure> {
    count_in("--problems", problems, 1, 1_000_000)?;
    if let Some(cells) = planner.cells {
        // The case studies include the 3-RPS arm, whose grid is cubic.
        count_in(
            "--cells",
            cells,
            1,
            crate::collision::grid::max_cells_per_axis(3),
        )?;
    }
    Ok(SetSpec {
        opts: planner.options()?,
        collision: planner.collision,
        cells: planner.cells,
        problems,
        seed,
        audit,
        shard: shard.unwrap_or(crate::shard::Shard::WHOLE),
    })
}

pub fn table1(args: &Table1Args) -> Result<(), Failure> {
    let spec = set_spec(
        &args.planner,
        args.problems,
        args.seed,
        args.audit,
        args.shard,
    )?;
    let pool = pool(args.threads)?;
    let table = {
        let bar = Bar::new(8 * args.problems, "table1");
        pool.install(|| ex::table1(&spec, &bar))
            .map_err(Failure::run)?
    };
    if let (Some(shard), Some(path)) = (args.shard, &args.json) {
        let part = crate::shard::Part::new("table1", spec.settings_text(), shard, &table);
        write_json(path, &part)?;
        println!(
            "shard {shard}: {} problems per case; part: {}",
            shard.indices(args.problems).count(),
            path.display()
        );
        return Ok(());
    }
    println!("{}", table.markdown());
    if let Some(path) = &args.json {
        write_json(path, &table)?;
        println!("results: {}", path.display());
    }
    Ok(())
}

/// Fig. 8 (precision frames) or Fig. 9 (ramp) on both case studies among crosses.
pub fn figure(args: &FigArgs, fig: Figure) -> Result<(), Failure> {
    let problems = args.problems.unwrap_or(fig.default_problems());
    let spec = set_spec(&args.planner, problems, args.seed, false, args.shard)?;
    let pool = pool(args.threads)?;
    let sets = {
        let bar = Bar::new(2 * fig.xs().len() * problems, fig.stem());
        pool.install(|| ex::figure_sets(fig, &spec, &bar))
            .map_err(Failure::run)?
    };
    if let (Some(shard), Some(path)) = (args.shard, &args.json) {
        let part = crate::shard::Part::new(fig.stem(), spec.settings_text(), shard, &sets);
        write_json(path, &part)?;
        println!("shard {shard} of {}; part: {}", fig.stem(), path.display());
        return Ok(());
    }
    let points: Vec<ex::FigPoint> = sets.iter().map(ex::FigSet::point).collect();
    println!("{}", ex::figure_markdown(fig, problems, &points));
    let json = args.out.join(format!("{}.json", fig.stem()));
    write_json(&json, &points)?;
    let svg = args.out.join(format!("{}.svg", fig.stem()));
    let title = format!(
        "{}: RFC among crosses, {problems} problems per point",
        fig.title()
    );
    crate::telemetry::plot::plot_figure(&svg, &points, fig.x_name(), &title)
        .map_err(Failure::run)?;
    println!("outputs: {}, {}", json.display(), svg.display());
    Ok(())
}

pub fn ik_gap(args: &IkGapArgs) -> Result<(), Failure> {
    count_in("--targets", args.targets, 1, 100_000)?;
    let shard = args.shard.unwrap_or(crate::shard::Shard::WHOLE);
    let samples = {
        let bar = Bar::new(6, "ik-gap");
        ex::ik_gap_study_samples(args.targets, args.seed, args.ik, shard, &bar)
            .map_err(Failure::run)?
    };
    if let (Some(shard), Some(path)) = (args.shard, &args.json) {
        let settings = ex::ik_gap_settings_text(args.targets, args.seed, args.ik);
        let part = crate::shard::Part::new("ik-gap", settings, shard, &samples);
        write_json(path, &part)?;
        println!(
            "shard {shard}: {} targets per arm; part: {}",
            shard.indices(args.targets).count(),
            path.display()
        );
        return Ok(());
    }
    let rows: Vec<_> = samples.iter().map(|s| s.summary()).collect();
    println!("{}", ex::ik_gap_markdown(args.targets, args.seed, &rows));
    if let Some(path) = &args.json {
        write_json(path, &rows)?;
        println!("results: {}", path.display());
    }
    Ok(())
}

/// `dahm bench twin`: real-time factor and static fidelity of the flags' settings
/// beside the reference fidelity, and the two compared on transitions.
pub fn twin(args: &BenchTwinArgs) -> Result<(), Failure> {
    count_in("--repeats", args.repeats, 1, 100)?;
    count_in("--static-stride", args.static_stride, 1, 1 << 24)?;
    count_in("--compare", args.compare, 0, 1000)?;
    if let Some(n) = args.converged {
        count_in("--converged", n, 8, 256)?;
    }
    count_in("--converged-pgs", args.converged_pgs, 1, 16)?;
    if let Some(n) = args.sensitivity {
        count_in("--sensitivity", n, 1, 10_000)?;
    }
    let inputs = twin_inputs(&args.files)?;
    let base = inputs.settings;
    let reference = Fidelity::Reference.settings();
    let mut settings = if args.sweep {
        twin_ex::solver_grid(base)
    } else {
        vec![base]
    };
    if !settings.contains(&reference) {
        settings.push(reference);
    }
    let shard = args.shard.unwrap_or(crate::shard::Shard::WHOLE);
    let rows = {
        let bar = Bar::new(shard.indices(settings.len()).count(), "bench twin");
        twin_ex::solver_sweep(
            &inputs,
            &settings,
            args.repeats,
            args.static_stride,
            shard,
            &bar,
        )
        .map_err(Failure::run)?
    };
    // The three named transitions and the random ones, as compare_fidelity runs them.
    let compared = shard.indices(3 + args.compare).count();
    let comparison = if base != reference {
        let bar = Bar::new(compared, "compare");
        Some(
            twin_ex::compare_fidelity(&inputs, base, reference, args.compare, 1, shard, &bar)
                .map_err(Failure::run)?,
        )
    } else {
        None
    };
    let converged = match args.converged {
        Some(iterations) => {
            let fine = crate::twin::world::TwinSettings {
                solver_iterations: iterations,
                pgs_iterations: args.converged_pgs,
                ..reference
            };
            let bar = Bar::new(2 * compared, "converged");
            let against = |s| {
                twin_ex::compare_fidelity(&inputs, s, fine, args.compare, 1, shard, &bar)
                    .map_err(Failure::run)
            };
            Some(twin_ex::ConvergedCheck {
                solver_iterations: iterations,
                pgs_iterations: args.converged_pgs,
                precision: crate::twin::world::RAPIER_PRECISION.to_owned(),
                flags: against(base)?,
                reference: against(reference)?,
            })
        }
        None => None,
    };
    let sensitivity = match args.sensitivity {
        Some(ppm) => {
            let bar = Bar::new(compared, "sensitivity");
            let perturbed = twin_ex::perturbed_gravity(reference, ppm);
            Some(twin_ex::SensitivityCheck {
                gravity_ppm: ppm,
                comparison: twin_ex::compare_fidelity(
                    &inputs,
                    perturbed,
                    reference,
                    args.compare,
                    1,
                    shard,
                    &bar,
                )
                .map_err(Failure::run)?,
            })
        }
        None => None,
    };
    let result = twin_ex::BenchTwin {
        settings: rows,
        comparison,
        converged,
        sensitivity,
    };
    if let (Some(shard), Some(path)) = (args.shard, &args.json) {
        let settings_text = format!(
            "bench-twin {settings:?} repeats {} static stride {} compare {} converged {:?} sensitivity {:?}",
            args.repeats, args.static_stride, args.compare, args.converged, args.sensitivity
        );
        let part = crate::shard::Part::new("bench-twin", settings_text, shard, &result);
        write_json(path, &part)?;
        println!(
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
    let modules = inputs.model.arm.module_count();
    println!(
        "{}",
        twin_ex::solver_markdown(
            &result.settings,
            modules,
            base.dt_s,
            args.repeats,
            args.static_stride
        )
    );
    let speed = |s: &crate::twin::world::TwinSettings| {
        settings
            .iter()
            .position(|x| x == s)
            .and_then(|i| result.settings.get(i))
            .map(|r| r.real_time_factor)
    };
    if let (Some(fast), Some(slow)) = (speed(&base), speed(&reference))
        && base != reference
    {
        println!(
            "\nthe flags' settings run {:.2}x the reference fidelity's speed ({fast:.1}x vs {slow:.1}x real time)",
            fast / slow
        );
    }
    if let Some(c) = &result.comparison {
        println!(
            "\nthe flags' settings against the reference, {} transitions of 2.5 stroke times:\n{}",
            c.transitions.len(),
            c.markdown()
        );
    }
    if let Some(c) = &result.converged {
        let line = |name: &str, f: &twin_ex::FidelityComparison| {
            format!(
                "| {name} | {:.2} | {:.1} | {:.2} | {:.1} |",
                f.worst_max_dev_diff * 100.0,
                f.worst_start_delay_diff_s * 1e3,
                f.median_max_dev_diff * 100.0,
                f.median_start_delay_diff_s * 1e3
            )
        };
        println!(
            "\nagainst {} x {} solver iterations of rapier in {} (the same transitions):\n| settings | worst max dev difference (% of stroke) | worst start delay difference (ms) | median max dev difference | median start delay difference (ms) |\n|---|---|---|---|---|\n{}\n{}",
            c.solver_iterations,
            c.pgs_iterations,
            c.precision,
            line("the flags'", &c.flags),
            line("reference", &c.reference)
        );
    }
    if let Some(c) = &result.sensitivity {
        let f = &c.comparison;
        println!(
            "\nthe reference against itself with gravity {} ppm higher (the same transitions): worst {:.2} points of stroke and {:.1} ms, medians {:.2} points and {:.1} ms",
            c.gravity_ppm,
            f.worst_max_dev_diff * 100.0,
            f.worst_start_delay_diff_s * 1e3,
            f.median_max_dev_diff * 100.0,
            f.median_start_delay_diff_s * 1e3
        );
    }
    if let Some(path) = &args.json {
        write_json(path, &result)?;
        eprintln!("results: {}", path.display());
    }
    Ok(())
}
