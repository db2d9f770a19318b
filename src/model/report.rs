//! Reports on a model: every module's top frame in one configuration, in the base frame
//! and the spec's 3D embedding (`dahm fk`), and the summary `dahm model check` prints.

use std::fmt::Write as _;

use serde::Serialize;

use super::{Arm, Model};
use crate::kinematics::Code;
use crate::kinematics::pose::rotation_rows;

/// One module's top frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FkFrame {
    /// 1-based, base module first.
    pub module: usize,
    pub position: [f64; 3],
    /// Rotation matrix rows.
    pub rotation: [[f64; 3]; 3],
}

/// Every module's top frame in one configuration.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FkReport {
    pub model: String,
    pub config: String,
    pub frames: Vec<FkFrame>,
}

impl FkReport {
    pub fn new(arm: &Arm, code: &Code) -> Self {
        FkReport {
            model: arm.name().to_owned(),
            config: code.to_string(),
            frames: arm
                .frames_iso3(code)
                .iter()
                .enumerate()
                .map(|(k, f)| {
                    let t = f.translation.vector;
                    FkFrame {
                        module: k + 1,
                        position: [t.x, t.y, t.z],
                        rotation: rotation_rows(f),
                    }
                })
                .collect(),
        }
    }

    /// Positions and z axes, one module per line.
    pub fn table(&self) -> String {
        let mut s = format!(
            "model {}  config {}\n{:>6} {:>12} {:>12} {:>12}   {:>9} {:>9} {:>9}",
            self.model,
            self.config,
            "module",
            "x [m]",
            "y [m]",
            "z [m]",
            "z-axis x",
            "z-axis y",
            "z-axis z"
        );
        for f in &self.frames {
            let z = [f.rotation[0][2], f.rotation[1][2], f.rotation[2][2]];
            let _ = write!(
                s,
                "\n{:>6} {:>12.9} {:>12.9} {:>12.9}   {:>9.6} {:>9.6} {:>9.6}",
                f.module, f.position[0], f.position[1], f.position[2], z[0], z[1], z[2]
            );
        }
        s
    }
}

impl Model {
    /// Lengths, tilt, closures and cylinders, as `dahm model check` prints them.
    pub fn summary(&self) -> String {
        let arm = &self.arm;
        let n = arm.module_count();
        let tip = |state: u8| {
            let frames = arm.frames_iso3(&Code::uniform(n, state));
            frames.last().map_or(0.0, |f| f.translation.vector.norm())
        };
        let mut s = format!(
            "{}: {} ({} {} modules)\n  tip distance from base: all retracted {:.6} m, all extended {:.6} m\n  case space half-side L_max = {:.6} m\n",
            self.path.display(),
            arm.name(),
            n,
            arm.kind(),
            tip(0),
            tip(7),
            arm.length_max_m()
        );
        match arm {
            Arm::Planar(c) => {
                let m = &c.modules[0];
                let _ = writeln!(
                    s,
                    "  module 1: w = {} m, actuators {:?} m",
                    m.link_w_m, m.actuator_ends_m
                );
            }
            Arm::Spatial(c) => {
                let m = &c.modules[0];
                let bent = Code::uniform(n, 2);
                let tilt_deg = c.top_from_base(0, 2).rotation.angle().to_degrees();
                let tip_z = c.tip(&bent).rotation * nalgebra::Vector3::z();
                let _ = writeln!(
                    s,
                    "  module 1: a = {} m, b = {} m, legs {:?} m\n  at {bent}: each platform tilts {tilt_deg:.1} deg, the arm's end axis bends {:.1} deg from vertical",
                    m.base_radius_a_m,
                    m.top_radius_b_m,
                    m.leg_ends_m,
                    tip_z.z.clamp(-1.0, 1.0).acos().to_degrees()
                );
            }
        }
        let _ = write!(
            s,
            "  {} loop closures, {} pneumatic cylinders declared",
            self.ball_constraints.len(),
            self.cylinders.len()
        );
        s
    }
}
