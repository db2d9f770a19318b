//! The default demo (`cargo run --release`): forward kinematics of the prototype in
//! 333 (fully bent) and 666 (its opposite), written as JSON.

use super::{fk, load_model, shipped_model, write_atomic};
use crate::cli::Failure;
use crate::cli::args::DemoArgs;
use crate::kinematics::Code;

pub fn run(args: &DemoArgs) -> Result<(), Failure> {
    let model = load_model(&shipped_model("prototype.urdf"))?;
    let mut reports = Vec::new();
    for text in ["333", "666"] {
        let code = Code::parse_for(text, model.arm.module_count()).map_err(Failure::bad)?;
        let r = fk::report(&model.arm, &code);
        fk::print_table(&r);
        reports.push(r);
    }
    let path = args.out.join("prototype_fk.json");
    write_atomic(
        &path,
        serde_json::to_string_pretty(&reports)
            .map_err(Failure::run)?
            .as_bytes(),
    )?;
    println!("\noutputs: {}", path.display());
    Ok(())
}
