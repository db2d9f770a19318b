//! The default demo (`cargo run --release`): forward kinematics of the prototype in 333
//! (fully bent) and 666 (its opposite), and an RFC plan of the 2D case study among the
//! paper's crosses (a random real problem), recorded for the rerun viewer and drawn as
//! the paper's Fig. 10.

use super::plan::grid_checker;
use super::{finish_recorder, fk, load_model, open_recorder, shipped_model, write_atomic};
use crate::cli::Failure;
use crate::cli::args::DemoArgs;
use crate::collision::{CheckMode, ObstacleField, obstacles};
use crate::kinematics::Code;
use crate::model::Arm;
use crate::planner::bench::{Method, plan_with};
use crate::planner::{GaOptions, PlannerOptions, evaluate, random_real_problem};
use crate::telemetry::{plot, rerun_log};

pub fn run(args: &DemoArgs) -> Result<(), Failure> {
    let model = load_model(&shipped_model("prototype.urdf"))?;
    let mut reports = Vec::new();
    for text in ["333", "666"] {
        let code = Code::parse_for(text, model.arm.module_count()).map_err(Failure::bad)?;
        let r = fk::report(&model.arm, &code);
        fk::print_table(&r);
        reports.push(r);
    }
    let fk_path = args.out.join("prototype_fk.json");
    write_atomic(
        &fk_path,
        serde_json::to_string_pretty(&reports)
            .map_err(Failure::run)?
            .as_bytes(),
    )?;

    // A 2D plan among crosses.
    let vgt = load_model(&shipped_model("vgt20.urdf"))?;
    let Arm::Planar(chain) = &vgt.arm else {
        return Err(Failure::run("models/vgt20.urdf is not a planar arm"));
    };
    let field = ObstacleField::paper_crosses();
    let checker = grid_checker(chain, &field, CheckMode::Paper)?;
    let (problem, goal) = random_real_problem(chain, &checker, 1);
    let opts = PlannerOptions::default();
    let mut plan = plan_with(
        chain,
        &checker,
        &problem,
        &opts,
        Method::Rfc,
        &GaOptions::default(),
        1,
    );
    evaluate(chain, &mut plan, &opts).map_err(Failure::run)?;
    println!(
        "\n2D plan among crosses (random real problem 1, target = end-frame of {goal}): {:?}, {} commanded configurations, error I {:.5}, error II {:.5}",
        plan.status,
        plan.sequence.len() - 1,
        plan.errors.error1.distance,
        plan.errors.error2.distance
    );
    for (k, c) in plan.sequence.iter().enumerate() {
        println!("  {k:>2}  {c}");
    }
    let svg = args.out.join("plan_2d_crosses.svg");
    plot::plot_planar_plan(
        &svg,
        chain,
        &checker.grid,
        &checker.obstacles,
        &plan,
        "RFC, 20-module VGT among crosses",
    )
    .map_err(Failure::run)?;
    let rec = open_recorder(&args.record, "recordings/demo.rrd")?;
    rerun_log::log_scene(
        &rec,
        &checker.grid,
        &checker.obstacles,
        &obstacles::shapes(&field, &checker.grid),
    )
    .map_err(Failure::run)?;
    rerun_log::log_plan(&rec, chain, &checker, &plan, "demo").map_err(Failure::run)?;
    let recording = finish_recorder(rec)?;
    println!("\noutputs:\n  {}\n  {}", fk_path.display(), svg.display());
    match recording {
        Some(path) => println!(
            "  {}  (open it with: rerun {})",
            path.display(),
            path.display()
        ),
        None => println!("  (no recording file: --spawn/--connect/--no-record)"),
    }
    println!("The rerun viewer ships in `pip install rerun-sdk==0.36.3`.");
    Ok(())
}
