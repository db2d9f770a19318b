//! `dahm fk`: frames of every module top in the base frame (3D embedding).

use super::{load_model, parse_code, print_json};
use crate::cli::Failure;
use crate::cli::args::FkArgs;
use crate::cli::outln;
use crate::model::FkReport;

pub fn run(args: &FkArgs) -> Result<(), Failure> {
    let model = load_model(&args.model)?;
    let code = parse_code(&model.arm, "--config", &args.config)?;
    let r = FkReport::new(&model.arm, &code);
    if args.json {
        print_json(&r)?;
    } else {
        outln!("{}", r.table());
    }
    Ok(())
}
