//! The default demo (`cargo run --release`): forward kinematics of the prototype in 333
//! (fully bent) and 666 (its opposite), and an RFC plan of the 2D case study among the
//! paper's crosses (a random real problem), recorded for the rerun viewer and drawn as
//! the paper's Fig. 10, and the twin's 333 -> 666 beside the constant-speed ideal (Fig. 13).

use super::{finish_recorder, grid_checker, load_model, open_recorder, shipped_model};
use super::{twin_inputs, write_json};
use crate::cli::Failure;
use crate::cli::args::{DemoArgs, TwinModelArgs, TwinSolverArgs};
use crate::cli::outln;
use crate::collision::{CheckMode, ObstacleField, obstacles};
use crate::kinematics::Code;
use crate::model::{Arm, FkReport};
use crate::planner::{Method, ValidOptions, evaluate, plan, random_real_problem};
use crate::telemetry::{plot, rerun_log};
use crate::twin::replay::run_transition;

pub fn run(args: &DemoArgs) -> Result<(), Failure> {
    let model = load_model(&shipped_model("prototype.urdf"))?;
    let mut reports = Vec::new();
    for text in ["333", "666"] {
        let code = Code::parse_for(text, model.arm.module_count()).map_err(Failure::bad)?;
        let r = FkReport::new(&model.arm, &code);
        outln!("{}", r.table());
        reports.push(r);
    }
    let fk_path = args.out.join("prototype_fk.json");
    write_json(&fk_path, &reports)?;

    // A 2D plan among crosses.
    let vgt = load_model(&shipped_model("vgt20.urdf"))?;
    let Arm::Planar(chain) = &vgt.arm else {
        return Err(Failure::run("models/vgt20.urdf is not a planar arm"));
    };
    let field = ObstacleField::paper_crosses();
    let checker = grid_checker(chain, ("crosses", &field), CheckMode::default(), None)?;
    let (problem, goal) = random_real_problem(chain, &checker, 1)
        .ok_or_else(|| Failure::run("no real problem: 88...8 collides with the crosses"))?;
    let opts = ValidOptions::default();
    let mut plan = plan(chain, &checker, &problem, &opts, Method::Rfc, 1);
    evaluate(chain, &mut plan, &opts).map_err(Failure::run)?;
    outln!(
        "\n2D plan among crosses (random real problem 1, target = end-frame of {goal}): {:?}, {} commanded configurations, error I {:.5}, error II {:.5}",
        plan.status,
        plan.sequence.len() - 1,
        plan.errors.error1.distance,
        plan.errors.error2.distance
    );
    for (k, c) in plan.sequence.iter().enumerate() {
        outln!("  {k:>2}  {c}");
    }
    let svg = args.out.join("plan_2d_crosses.svg");
    let title = "RFC, 20-module VGT among crosses";
    plot::plot_planar_plan(&svg, chain, &checker.grid, &checker.obstacles, &plan, title)
        .map_err(Failure::run)?;
    let rec = open_recorder(&args.record, "recordings/demo.rrd")?;
    let shapes = obstacles::shapes(&field, &checker.grid);
    rerun_log::log_scene(&rec, &checker.grid, &checker.obstacles, &shapes).map_err(Failure::run)?;
    rerun_log::log_plan(&rec, chain, &checker, &plan, "demo").map_err(Failure::run)?;
    // The twin's 333 -> 666 with the calibrated valves (paper Fig. 13), under prototype/.
    let (inputs, settings) = twin_inputs(&TwinModelArgs {
        model: shipped_model("prototype.urdf"),
        pneumatics: None,
        calibration: None,
        solver: TwinSolverArgs::default(),
        no_budget: false,
    })?;
    let (from, to): (Code, Code) = (
        "333".parse().map_err(Failure::bad)?,
        "666".parse().map_err(Failure::bad)?,
    );
    let mut twin = inputs.twin(&from, &settings).map_err(Failure::run)?;
    let run = {
        let mut sink = rerun_log::TwinRecorder::new(&rec, twin.settings().dt_s);
        sink.prefix = "prototype/".into();
        let duration_s = 2.5 * inputs.stroke_time_s();
        run_transition(
            &mut twin,
            &from,
            &to,
            inputs.stroke_time_s(),
            duration_s,
            &mut sink,
        )
        .map_err(Failure::run)?
    };
    outln!(
        "\nTwin of the prototype, 333 -> 666 with the valves calibrated on 111 -> 888 (stroke time {} s):",
        inputs.stroke_time_s()
    );
    outln!("  module cylinder  max dev   start delay s");
    for c in &run.cylinders {
        let start = c.start_delay_s.unwrap_or(f64::NAN);
        outln!(
            "  {:>6} {:>8}  {:>6.1}%   {start:>6.3}",
            c.module,
            c.cylinder,
            100.0 * c.max_dev
        );
    }
    let fig13 = args.out.join("twin_333_666.svg");
    plot::plot_cylinders(&fig13, &run).map_err(Failure::run)?;
    let recording = finish_recorder(rec)?;
    outln!(
        "\noutputs:\n  {}\n  {}\n  {}",
        fk_path.display(),
        svg.display(),
        fig13.display()
    );
    match recording {
        Some(path) => outln!(
            "  {}  (open it with: rerun {})",
            path.display(),
            path.display()
        ),
        None => outln!("  (no recording file: --spawn/--connect/--no-record)"),
    }
    outln!("The rerun viewer ships in `pip install rerun-sdk==0.36.3`.");
    Ok(())
}
