//! `dahm model generate` and `dahm model check`.

use crate::cli::{out, outln};
use std::path::Path;

use super::{load_model, write_atomic};
use crate::cli::Failure;
use crate::cli::args::{GenerateArgs, ModuleKindArg};
use crate::kinematics::{RpsModule, VgtModule};
use crate::model::{CylinderSpec, ModelSpec, urdf_text};

/// A length of a generated model: 0.1 mm to 100 m (a module of a binary manipulator,
/// not a typo in another unit).
fn positive(flag: &str, v: f64) -> Result<f64, Failure> {
    if v.is_finite() && (1e-4..=100.0).contains(&v) {
        Ok(v)
    } else {
        Err(Failure::bad(format!(
            "{flag}: expected a length in 0.0001..=100 m, found {}",
            crate::diagnostics::Number(v)
        )))
    }
}

pub fn spec_from_args(a: &GenerateArgs) -> Result<ModelSpec, Failure> {
    if a.modules == 0 || a.modules > 1000 {
        return Err(Failure::bad(format!(
            "--modules: expected 1..=1000, found {}",
            a.modules
        )));
    }
    let ret = positive("--retracted-m", a.retracted_m)?;
    let ext = positive("--extended-m", a.extended_m)?;
    if ext <= ret {
        return Err(Failure::bad(format!(
            "--extended-m ({ext}) must exceed --retracted-m ({ret})"
        )));
    }
    let radius = positive("--actuator-radius-m", a.actuator_radius_m)?;
    let thickness = positive("--plate-thickness-m", a.plate_thickness_m)?;
    Ok(match a.kind {
        ModuleKindArg::Vgt => ModelSpec::Vgt {
            name: a
                .name
                .clone()
                .unwrap_or_else(|| format!("vgt{}", a.modules)),
            modules: a.modules,
            module: VgtModule {
                link_w_m: positive("--width-m", a.width_m)?,
                actuator_ends_m: [[ret, ext]; 3],
                actuator_radius_m: radius,
                link_thickness_m: thickness,
            },
        },
        ModuleKindArg::Rps => {
            let cylinder = match a.bore_m {
                Some(bore) => {
                    let bore = positive("--bore-m", bore)?;
                    let rod = positive("--rod-m", a.rod_m)?;
                    if rod >= bore || 0.5 * bore >= radius {
                        return Err(Failure::bad(
                            "--rod-m must be below --bore-m, and --bore-m/2 below --actuator-radius-m (the barrel's outer radius)",
                        ));
                    }
                    Some(CylinderSpec {
                        bore_m: bore,
                        rod_m: rod,
                        stroke_m: ext - ret,
                    })
                }
                None => None,
            };
            if !(0.0..=100.0).contains(&a.plate_margin_m) {
                return Err(Failure::bad(format!(
                    "--plate-margin-m: expected a length in 0..=100 m, found {}",
                    crate::diagnostics::Number(a.plate_margin_m)
                )));
            }
            ModelSpec::Rps {
                name: a
                    .name
                    .clone()
                    .unwrap_or_else(|| format!("rps{}", a.modules)),
                modules: a.modules,
                module: RpsModule {
                    base_radius_a_m: positive("--base-radius-m", a.base_radius_m)?,
                    top_radius_b_m: positive("--top-radius-m", a.top_radius_m)?,
                    leg_ends_m: [[ret, ext]; 3],
                    leg_radius_m: radius,
                    plate_thickness_m: thickness,
                },
                plate_margin_m: a.plate_margin_m,
                cylinder,
            }
        }
    })
}

pub fn generate(a: &GenerateArgs) -> Result<(), Failure> {
    let spec = spec_from_args(a)?;
    let text = urdf_text(&spec);
    // Refuse to write a model the loader would reject (e.g. lengths that never close).
    crate::model::urdf::parse(&text, Path::new("<generated>"))
        .map_err(|e| Failure::bad(format!("generated model is invalid: {e}")))?;
    match &a.output {
        Some(path) => {
            write_atomic(path, text.as_bytes())?;
            eprintln!("wrote {}", path.display());
        }
        None => out!("{text}"),
    }
    Ok(())
}

pub fn check(file: &Path) -> Result<(), Failure> {
    outln!("{}", load_model(file)?.summary());
    Ok(())
}
