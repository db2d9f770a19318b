//! `dahm check collision`: the grid checker's confusion table against exact geometry.

use super::print_json;
use super::{load_model, parse_obstacles};
use crate::cli::Failure;
use crate::cli::args::CheckCollisionArgs;
use crate::cli::outln;
use crate::collision::cross_check::{CrossCheckError, CrossCheckOptions, cross_check};
use crate::model::Arm;

pub fn collision(args: &CheckCollisionArgs) -> Result<(), Failure> {
    let model = load_model(&args.model)?;
    let field = parse_obstacles(&args.obstacles)?;
    super::count_in("--transitions", args.transitions, 1, 1_000_000)?;
    if args.steps == 0 || args.steps > 64 {
        return Err(Failure::bad(format!(
            "--steps: expected 1..=64, found {}",
            args.steps
        )));
    }
    let opts = CrossCheckOptions {
        transitions: args.transitions,
        seed: args.seed,
        cells_per_axis: args
            .cells
            .unwrap_or(crate::collision::grid::default_cells_per_axis(
                match model.arm {
                    Arm::Planar(_) => 2,
                    Arm::Spatial(_) => 3,
                },
                model.arm.module_count(),
            )),
        paper_steps: args.steps,
        penetration_samples: 64,
    };
    let dim = match model.arm {
        Arm::Planar(_) => 2,
        Arm::Spatial(_) => 3,
    };
    super::announce_work(
        args.no_budget,
        crate::collision::cross_check::estimated_cpu_s(
            dim,
            model.arm.module_count(),
            opts.transitions,
        ),
        &format!(
            "check collision, {} changes of {} modules",
            opts.transitions,
            model.arm.module_count()
        ),
    )?;
    let result = {
        let bar = super::Bar::new(opts.transitions, "check collision");
        match &model.arm {
            Arm::Planar(c) => cross_check(c, &field, &opts, &bar),
            Arm::Spatial(c) => cross_check(c, &field, &opts, &bar),
        }
    };
    let report = result.map_err(|e| match e {
        CrossCheckError::Kinematics(k) => Failure::run(k),
        CrossCheckError::Grid(g) => Failure::bad(format!("--cells: {g}")),
        CrossCheckError::Obstacles(o) => super::obstacles_failure(&args.obstacles, o),
    })?;
    if args.json {
        print_json(&report)?;
    } else {
        outln!("{}", report.markdown());
    }
    Ok(())
}
