//! `dahm bench table1|fig8|fig9|ik-gap`: the paper's experiments (library code in
//! `planner::experiments`), printed as tables, with JSON and SVG outputs.

use super::{Bar, count_in, pool, write_json};
use crate::cli::Failure;
use crate::cli::args::{FigArgs, IkGapArgs, PlannerArgs, Table1Args};
use crate::cli::outln;
use crate::planner::experiments::{self as ex, Figure, SetSpec};

pub(super) fn set_spec(
    planner: &PlannerArgs,
    problems: usize,
    seed: u64,
    audit: bool,
    shard: Option<crate::shard::Shard>,
    dynamic_allowed: bool,
) -> Result<SetSpec, Failure> {
    let collision = if dynamic_allowed {
        planner.collision.search_mode()
    } else {
        planner.collision.grid_mode()?
    };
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
        collision,
        cells: planner.cells,
        problems,
        seed,
        audit,
        shard: shard.unwrap_or(crate::shard::Shard::WHOLE),
    })
}

/// A rough CPU cost of `plans` plans of the case studies (20 modules, start and target),
/// s: Table I's 800 plans with their exact audits took 16.7 s on one thread (21 ms a plan,
/// the README's measurement); 25 ms a plan leaves room for the figures' longer settings.
fn plans_cpu_s(plans: usize) -> f64 {
    plans as f64 * crate::planner::bench::estimated_plan_cpu_s(20, 2)
}

pub fn table1(args: &Table1Args) -> Result<(), Failure> {
    let spec = set_spec(
        &args.planner,
        args.problems,
        args.seed,
        args.audit,
        args.shard,
        false,
    )?;
    // Every argument is checked before the work is announced.
    let pool = pool(args.threads)?;
    super::announce_work(
        args.no_budget,
        plans_cpu_s(8 * spec.shard.indices(args.problems).count()),
        &format!("bench table1, 8 x {} plans", args.problems),
    )?;
    let table = {
        let bar = Bar::new(8 * args.problems, "table1");
        pool.install(|| ex::table1(&spec, &bar))
            .map_err(Failure::run)?
    };
    if let (Some(shard), Some(path)) = (args.shard, &args.json) {
        let part = crate::shard::Part::new("table1", spec.settings_text(), shard, &table);
        write_json(path, &part)?;
        outln!(
            "shard {shard}: {} problems per case; part: {}",
            shard.indices(args.problems).count(),
            path.display()
        );
        return Ok(());
    }
    outln!("{}", table.markdown());
    if let Some(path) = &args.json {
        write_json(path, &table)?;
        outln!("results: {}", path.display());
    }
    Ok(())
}

/// Fig. 8 (precision frames) or Fig. 9 (ramp) on both case studies among crosses.
pub fn figure(args: &FigArgs, fig: Figure) -> Result<(), Failure> {
    let problems = args.problems.unwrap_or(fig.default_problems());
    let spec = set_spec(&args.planner, problems, args.seed, false, args.shard, false)?;
    let plans = 2 * fig.xs().len() * spec.shard.indices(problems).count();
    let pool = pool(args.threads)?;
    super::announce_work(
        args.no_budget,
        plans_cpu_s(plans),
        &format!("bench {}, {plans} plans", fig.stem()),
    )?;
    let sets = {
        let bar = Bar::new(2 * fig.xs().len() * problems, fig.stem());
        pool.install(|| ex::figure_sets(fig, &spec, &bar))
            .map_err(Failure::run)?
    };
    if let (Some(shard), Some(path)) = (args.shard, &args.json) {
        let part = crate::shard::Part::new(fig.stem(), spec.settings_text(), shard, &sets);
        write_json(path, &part)?;
        outln!("shard {shard} of {}; part: {}", fig.stem(), path.display());
        return Ok(());
    }
    let points: Vec<ex::FigPoint> = sets.iter().map(ex::FigSet::point).collect();
    outln!("{}", ex::figure_markdown(fig, problems, &points));
    let json = args.out.join(format!("{}.json", fig.stem()));
    write_json(&json, &points)?;
    let svg = args.out.join(format!("{}.svg", fig.stem()));
    let title = format!(
        "{}: RFC among crosses, {problems} problems per point",
        fig.title()
    );
    crate::telemetry::plot::plot_figure(&svg, &points, fig.x_name(), &title)
        .map_err(Failure::run)?;
    outln!("outputs: {}, {}", json.display(), svg.display());
    Ok(())
}

pub fn ik_gap(args: &IkGapArgs) -> Result<(), Failure> {
    count_in("--targets", args.targets, 1, 100_000)?;
    count_in(
        "--pending",
        args.pending,
        2,
        crate::planner::tbt::MAX_PENDING,
    )?;
    let shard = args.shard.unwrap_or(crate::shard::Shard::WHOLE);
    // 200 targets of the six arms took 4 s on one thread (the exhaustive optima dominate).
    super::announce_work(
        false,
        0.02 * shard.indices(args.targets).count() as f64,
        &format!("bench ik-gap, {} targets per arm", args.targets),
    )?;
    let samples = {
        let bar = Bar::new(6, "ik-gap");
        ex::ik_gap_study_samples(args.targets, args.seed, args.ik, args.pending, shard, &bar)
            .map_err(Failure::run)?
    };
    if let (Some(shard), Some(path)) = (args.shard, &args.json) {
        let settings = ex::ik_gap_settings_text(args.targets, args.seed, args.ik, args.pending);
        let part = crate::shard::Part::new("ik-gap", settings, shard, &samples);
        write_json(path, &part)?;
        outln!(
            "shard {shard}: {} targets per arm; part: {}",
            shard.indices(args.targets).count(),
            path.display()
        );
        return Ok(());
    }
    let rows: Vec<_> = samples.iter().map(|s| s.summary()).collect();
    let ik = match args.ik {
        crate::planner::Ik::Multi => format!("multi, {} modules a step", args.pending),
        ik => ik.to_string(),
    };
    outln!(
        "{}",
        ex::ik_gap_markdown(args.targets, args.seed, &ik, &rows)
    );
    if let Some(path) = &args.json {
        write_json(path, &rows)?;
        outln!("results: {}", path.display());
    }
    Ok(())
}

/// `dahm bench ik-compare`: tables, two-by-two and the multi-module search on the same
/// targets of the 20-module arms, in one run.
pub fn ik_compare(args: &crate::cli::args::IkCompareArgs) -> Result<(), Failure> {
    use crate::planner::ik_compare as ikc;
    count_in("--targets", args.targets, 1, 100_000)?;
    if args.pending.is_empty() {
        return Err(Failure::bad("--pending: expected modules a step, e.g. 3,4"));
    }
    for &k in &args.pending {
        count_in("--pending", k, 2, crate::planner::tbt::MAX_PENDING)?;
    }
    let pool = super::pool(args.threads)?;
    // About 5 ms a target with --pending 3,4 on one thread (the README's run), 1 ms a
    // search and arm.
    super::announce_work(
        false,
        1e-3 * (args.targets * 2 * (2 + 2 * args.pending.len())) as f64,
        &format!("bench ik-compare, {} targets per arm", args.targets),
    )?;
    let mut searches = ikc::default_searches();
    searches.retain(|(ik, _)| *ik != crate::planner::Ik::Multi);
    searches.extend(args.pending.iter().map(|&k| (crate::planner::Ik::Multi, k)));
    let rows = {
        let bar = Bar::new(2 * searches.len(), "ik-compare");
        pool.install(|| ikc::ik_compare(args.targets, args.seed, &searches, &bar))
            .map_err(Failure::run)?
    };
    outln!(
        "{}",
        ikc::ik_compare_markdown(args.targets, args.seed, &rows)
    );
    if let Some(path) = &args.json {
        write_json(path, &rows)?;
        outln!("results: {}", path.display());
    }
    Ok(())
}
