//! One function per command; each validates its inputs into library types first.

mod bench;
mod bench_dynamics;
mod bench_twin;
mod budget;
mod check;
mod demo;
mod fk;
mod merge;
mod model;
mod plan;
mod scenario;
mod shared;
mod twin;
mod twin_execute;
mod twin_plan;
mod twin_schedule;

pub(crate) use budget::{announce_work, check_work};
pub(crate) use shared::*;

use super::Failure;
use super::args::{
    BenchCommand, CheckCommand, Cli, Command, ModelCommand, ScenarioCommand, TwinCommand,
};
use crate::planner::experiments::Figure;

pub fn dispatch(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        None => demo::run(&super::args::DemoArgs::default()),
        Some(Command::Demo(args)) => demo::run(&args),
        Some(Command::Fk(args)) => fk::run(&args),
        Some(Command::Model(ModelCommand::Generate(args))) => model::generate(&args),
        Some(Command::Model(ModelCommand::Check { file })) => model::check(&file),
        Some(Command::Check(CheckCommand::Collision(args))) => check::collision(&args),
        Some(Command::Plan(args)) => plan::run(&args),
        Some(Command::Bench(BenchCommand::Table1(args))) => bench::table1(&args),
        Some(Command::Bench(BenchCommand::Fig8(args))) => {
            bench::figure(&args, Figure::PrecisionFrames)
        }
        Some(Command::Bench(BenchCommand::Fig9(args))) => bench::figure(&args, Figure::Ramp),
        Some(Command::Bench(BenchCommand::IkGap(args))) => bench::ik_gap(&args),
        Some(Command::Bench(BenchCommand::IkCompare(args))) => bench::ik_compare(&args),
        Some(Command::Bench(BenchCommand::Twin(args))) => bench_twin::twin(&args),
        Some(Command::Bench(BenchCommand::TwinScaling(args))) => bench_twin::twin_scaling(&args),
        Some(Command::Bench(BenchCommand::Dynamics(args))) => bench_dynamics::dynamics(&args),
        Some(Command::Twin(TwinCommand::Calibrate(args))) => twin::calibrate(&args),
        Some(Command::Twin(TwinCommand::Transition(args))) => twin::transition(&args),
        Some(Command::Twin(TwinCommand::Static(args))) => twin::static_fidelity(&args),
        Some(Command::Twin(TwinCommand::Trace(args))) => twin_plan::trace(&args),
        Some(Command::Twin(TwinCommand::Audit(args))) => twin_plan::audit(&args),
        Some(Command::Twin(TwinCommand::Hold(args))) => twin_plan::hold(&args),
        Some(Command::Twin(TwinCommand::Schedule(args))) => twin_schedule::schedule(&args),
        Some(Command::Twin(TwinCommand::Timing(args))) => twin_schedule::timing(&args),
        Some(Command::Twin(TwinCommand::Execute(args))) => twin_execute::execute(&args),
        Some(Command::Scenario(ScenarioCommand::Schema)) => scenario::schema(),
        Some(Command::Scenario(ScenarioCommand::Check { file })) => scenario::check(&file),
        Some(Command::Run(args)) => scenario::run(&args),
        Some(Command::Merge(args)) => merge::run(&args),
    }
}
