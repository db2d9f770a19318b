//! dahm as a library, without the CLI: load the 20-module VGT from its URDF, plan one of
//! Table I's random real problems among the paper's crosses with RFC, check the plan
//! with the exact checker, and run the pneumatic prototype's twin through 333 -> 666.
//!
//! Run it with `cargo run --release --example library` from the repository root; the
//! test suite runs it too (`tests/example.rs`), so it cannot rot.

use std::path::Path;

use dahm::collision::{CheckMode, ExactChecker, GridChecker, ObstacleField, obstacles};
use dahm::model::Arm;
use dahm::planner::bench::sequence_is_free;
use dahm::planner::{Method, PlannerOptions, evaluate, plan, random_real_problem};
use dahm::twin::inputs::{MissingCalibration, TwinInputs};
use dahm::twin::replay::{NoSink, run_transition};
use dahm::twin::{Twin, TwinSettings};

/// What the example measured, for the test that runs it.
#[derive(Debug)]
pub struct Summary {
    pub error1: f64,
    pub exact_collision_free: bool,
    pub m1c2_max_dev: f64,
}

pub fn run(root: &Path) -> Result<Summary, Box<dyn std::error::Error>> {
    // 1. The model: a URDF is the single source of truth for geometry.
    let model = dahm::model::load(&root.join("models/vgt20.urdf"))?;
    let Arm::Planar(chain) = &model.arm else {
        return Err("vgt20.urdf is not planar".into());
    };
    // 2. A validity checker: the paper's grid among the crosses (any ValidityChecker,
    //    e.g. the exact one, plans the same way).
    let field = ObstacleField::paper_crosses();
    let grid = GridChecker::for_field(chain, &field, CheckMode::Paper, None)?;
    // 3. A Table I problem and its plan.
    let (problem, goal) = random_real_problem(chain, &grid, 1).ok_or("no real problem")?;
    let opts = PlannerOptions::default().validated()?;
    let mut p = plan(chain, &grid, &problem, &opts, Method::Rfc, 1);
    let errors = evaluate(chain, &mut p, &opts)?;
    let exact = ExactChecker::new(chain, &obstacles::shapes(&field, &grid.grid))?;
    let exact_collision_free = sequence_is_free(&exact, &p.sequence);
    println!(
        "RFC to the end-frame of {goal}: {:?}, {} changes, error I {:.5}, error II {:.5}, exact collision-free {exact_collision_free}",
        p.status,
        p.sequence.len() - 1,
        errors.error1.distance,
        errors.error2.distance
    );
    // 4. The twin: inputs loaded once, an immutable model, a state per run.
    let urdf = root.join("models/prototype.urdf");
    let inputs = TwinInputs::load(
        dahm::model::load(&urdf)?,
        &urdf,
        None,
        None,
        MissingCalibration::Fail,
    )?;
    let twin_model = inputs.model(&TwinSettings::default())?;
    let (from, to) = ("333".parse()?, "666".parse()?);
    let mut twin = Twin::new(twin_model, &from)?;
    let run = run_transition(
        &mut twin,
        &from,
        &to,
        inputs.stroke_time_s(),
        2.5,
        &mut NoSink,
    )?;
    for c in &run.cylinders {
        println!(
            "twin 333 -> 666: module {} cylinder {} deviates {:.1} % of its stroke, starts after {:.3} s",
            c.module,
            c.cylinder,
            100.0 * c.max_dev,
            c.start_delay_s.unwrap_or(f64::NAN)
        );
    }
    let m1c2_max_dev = run
        .cylinders
        .iter()
        .find(|c| c.module == 1 && c.cylinder == 2)
        .map_or(f64::NAN, |c| c.max_dev);
    Ok(Summary {
        error1: errors.error1.distance,
        exact_collision_free,
        m1c2_max_dev,
    })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    run(Path::new(env!("CARGO_MANIFEST_DIR")))?;
    Ok(())
}
