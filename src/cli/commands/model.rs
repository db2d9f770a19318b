//! `dahm model generate` and `dahm model check`.

use std::path::Path;

use super::{load_model, write_atomic};
use crate::cli::Failure;
use crate::cli::args::{GenerateArgs, ModuleKindArg};
use crate::kinematics::{Code, RpsModule, VgtModule};
use crate::model::{Arm, CylinderSpec, ModelSpec, urdf_text};

fn positive(flag: &str, v: f64) -> Result<f64, Failure> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Failure::bad(format!(
            "{flag}: expected a positive length in metres, found {v}"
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
            if !(a.plate_margin_m.is_finite() && a.plate_margin_m >= 0.0) {
                return Err(Failure::bad(
                    "--plate-margin-m: expected a length >= 0 in metres",
                ));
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
        None => print!("{text}"),
    }
    Ok(())
}

pub fn check(file: &Path) -> Result<(), Failure> {
    let model = load_model(file)?;
    let arm = &model.arm;
    let n = arm.module_count();
    println!(
        "{}: {} ({} {} modules)",
        file.display(),
        arm.name(),
        n,
        arm.kind()
    );
    let describe = |states: u8| {
        let code = Code::uniform(n, states);
        let tip = arm.frames_iso3(&code);
        tip.last().map_or(0.0, |f| f.translation.vector.norm())
    };
    println!(
        "  tip distance from base: all retracted {:.6} m, all extended {:.6} m",
        describe(0),
        describe(7)
    );
    println!("  case space half-side L_max = {:.6} m", arm.length_max_m());
    match arm {
        Arm::Planar(c) => {
            let m = &c.modules[0];
            println!(
                "  module 1: w = {} m, actuators {:?} m",
                m.link_w_m, m.actuator_ends_m
            );
        }
        Arm::Spatial(c) => {
            let m = &c.modules[0];
            println!(
                "  module 1: a = {} m, b = {} m, legs {:?} m",
                m.base_radius_a_m, m.top_radius_b_m, m.leg_ends_m
            );
            let bent = Code::uniform(n, 2);
            let tilt_deg = c.top_from_base(0, 2).rotation.angle().to_degrees();
            let tip_z = c.tip(&bent).rotation * nalgebra::Vector3::z();
            println!(
                "  at {bent}: each platform tilts {tilt_deg:.1} deg, the arm's end axis bends {:.1} deg from vertical",
                tip_z.z.clamp(-1.0, 1.0).acos().to_degrees()
            );
        }
    }
    println!(
        "  {} loop closures, {} pneumatic cylinders declared",
        model.ball_constraints.len(),
        model.cylinders.len()
    );
    Ok(())
}
