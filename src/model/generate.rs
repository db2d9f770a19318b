//! Writes module stacks as URDF: each module is a tree (actuator chains hanging from the
//! module base, the top link on a floating joint) with its loop closures declared as
//! Drake `<drake:ball_constraint>` elements. The committed `models/*.urdf` are this
//! file's output (`dahm model generate ...`), so every number has one origin.

use std::f64::consts::PI;
use std::fmt::Write as _;

use crate::kinematics::{Module, RpsModule, VgtModule};

/// Density of aluminium (plates, barrels), kg/m^3.
pub const ALUMINIUM_KG_PER_M3: f64 = 2700.0;
/// Density of steel (piston rods), kg/m^3.
pub const STEEL_KG_PER_M3: f64 = 7850.0;

/// Pneumatic cylinder data declared in the URDF as `<dahm:cylinder>`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CylinderSpec {
    pub bore_m: f64,
    pub rod_m: f64,
    pub stroke_m: f64,
}

/// Everything needed to write one model.
#[derive(Debug, Clone)]
pub enum ModelSpec {
    Vgt {
        name: String,
        modules: usize,
        module: VgtModule,
    },
    Rps {
        name: String,
        modules: usize,
        module: RpsModule,
        /// Extra plate radius beyond the joint circle, m (the plate carries the joints).
        plate_margin_m: f64,
        cylinder: Option<CylinderSpec>,
    },
}

struct Inertial {
    mass_kg: f64,
    com_z_m: f64,
    ixx: f64,
    iyy: f64,
    izz: f64,
}

/// Solid or hollow cylinder along z from `z0` to `z0 + len`.
fn tube_inertial(density: f64, r_out: f64, r_in: f64, len: f64, z0: f64) -> Inertial {
    let mass_kg = density * PI * (r_out * r_out - r_in * r_in) * len;
    let r2 = r_out * r_out + r_in * r_in;
    let ixx = mass_kg * (3.0 * r2 + len * len) / 12.0;
    Inertial {
        mass_kg,
        com_z_m: z0 + 0.5 * len,
        ixx,
        iyy: ixx,
        izz: 0.5 * mass_kg * r2,
    }
}

/// Thin plate of mass `m`, in-plane extent radius `r` (disc approximation), thickness `t`.
fn plate_inertial(mass_kg: f64, r: f64, t: f64) -> Inertial {
    let ixx = mass_kg * (3.0 * r * r + t * t) / 12.0;
    Inertial {
        mass_kg,
        com_z_m: 0.0,
        ixx,
        iyy: ixx,
        izz: 0.5 * mass_kg * r * r,
    }
}

fn f(x: f64) -> String {
    // Shortest round-trip representation keeps generated files exact and readable.
    let s = format!("{x}");
    if s == "-0" { "0".into() } else { s }
}

fn v3(v: [f64; 3]) -> String {
    format!("{} {} {}", f(v[0]), f(v[1]), f(v[2]))
}

fn write_inertial(out: &mut String, i: &Inertial) {
    let _ = writeln!(
        out,
        "    <inertial>\n      <origin xyz=\"0 0 {}\" rpy=\"0 0 0\"/>\n      <mass value=\"{}\"/>\n      <inertia ixx=\"{}\" ixy=\"0\" ixz=\"0\" iyy=\"{}\" iyz=\"0\" izz=\"{}\"/>\n    </inertial>",
        f(i.com_z_m),
        f(i.mass_kg),
        f(i.ixx),
        f(i.iyy),
        f(i.izz)
    );
}

/// `<visual>` and `<collision>` with the same geometry at `origin_z`.
fn write_shape(out: &mut String, geometry: &str, origin_z: f64) {
    for tag in ["visual", "collision"] {
        let _ = writeln!(
            out,
            "    <{tag}>\n      <origin xyz=\"0 0 {}\" rpy=\"0 0 0\"/>\n      <geometry>{geometry}</geometry>\n    </{tag}>",
            f(origin_z)
        );
    }
}

/// One actuator: revolute at its base node, barrel, prismatic (limits = the two binary
/// lengths, joint value = node-to-node length), rod ending at the top node.
#[allow(clippy::too_many_arguments)]
fn write_actuator(
    out: &mut String,
    joints: &mut String,
    base_link: &str,
    prefix: &str,
    origin: [f64; 3],
    yaw_rad: f64,
    ends_m: [f64; 2],
    radius_m: f64,
    cylinder: Option<&CylinderSpec>,
) {
    let [retracted, extended] = ends_m;
    let barrel_len = retracted * 2.0 / 3.0;
    let rod_len = extended - barrel_len;
    let (rod_r, wall) = match cylinder {
        Some(c) => (0.5 * c.rod_m, radius_m - 0.5 * c.bore_m),
        None => (0.4 * radius_m, 0.25 * radius_m),
    };
    let barrel = tube_inertial(
        ALUMINIUM_KG_PER_M3,
        radius_m,
        radius_m - wall.max(1e-4),
        barrel_len,
        0.0,
    );
    let rod = tube_inertial(STEEL_KG_PER_M3, rod_r, 0.0, rod_len, -rod_len);
    let _ = writeln!(out, "  <link name=\"{prefix}_barrel\">");
    write_inertial(out, &barrel);
    write_shape(
        out,
        &format!(
            "<cylinder radius=\"{}\" length=\"{}\"/>",
            f(radius_m),
            f(barrel_len)
        ),
        0.5 * barrel_len,
    );
    let _ = writeln!(out, "  </link>\n  <link name=\"{prefix}_rod\">");
    write_inertial(out, &rod);
    write_shape(
        out,
        &format!(
            "<cylinder radius=\"{}\" length=\"{}\"/>",
            f(rod_r),
            f(rod_len)
        ),
        -0.5 * rod_len,
    );
    let _ = writeln!(out, "  </link>");
    let force_n = cylinder.map_or(100.0, |c| 6e5 * PI * 0.25 * c.bore_m * c.bore_m);
    let _ = writeln!(
        joints,
        "  <joint name=\"{prefix}_base\" type=\"revolute\">\n    <parent link=\"{base_link}\"/>\n    <child link=\"{prefix}_barrel\"/>\n    <origin xyz=\"{}\" rpy=\"0 0 {}\"/>\n    <axis xyz=\"0 1 0\"/>\n    <limit lower=\"{}\" upper=\"{}\" effort=\"0\" velocity=\"10\"/>\n  </joint>",
        v3(origin),
        f(yaw_rad),
        f(-PI / 2.0),
        f(PI / 2.0)
    );
    let _ = writeln!(
        joints,
        "  <joint name=\"{prefix}\" type=\"prismatic\">\n    <parent link=\"{prefix}_barrel\"/>\n    <child link=\"{prefix}_rod\"/>\n    <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n    <axis xyz=\"0 0 1\"/>\n    <limit lower=\"{}\" upper=\"{}\" effort=\"{}\" velocity=\"1\"/>\n  </joint>",
        f(retracted),
        f(extended),
        f(force_n)
    );
}

fn write_ball(out: &mut String, body_a: &str, body_b: &str, p_bq: [f64; 3]) {
    let _ = writeln!(
        out,
        "  <drake:ball_constraint>\n    <drake:ball_constraint_body_A name=\"{body_a}\"/>\n    <drake:ball_constraint_body_B name=\"{body_b}\"/>\n    <drake:ball_constraint_p_AP value=\"0 0 0\"/>\n    <drake:ball_constraint_p_BQ value=\"{}\"/>\n  </drake:ball_constraint>",
        v3(p_bq)
    );
}

fn write_float(joints: &mut String, base_link: &str, top: &str, origin: [f64; 3], rpy: [f64; 3]) {
    let _ = writeln!(
        joints,
        "  <joint name=\"{top}_float\" type=\"floating\">\n    <parent link=\"{base_link}\"/>\n    <child link=\"{top}\"/>\n    <origin xyz=\"{}\" rpy=\"{}\"/>\n  </joint>",
        v3(origin),
        v3(rpy)
    );
}

/// The URDF text of a model.
/// `text` as an XML attribute value: `&`, `<`, `>`, `"` and `'` as entities.
fn xml_escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

pub fn urdf_text(spec: &ModelSpec) -> String {
    let mut out = String::new();
    let mut joints = String::new();
    let mut closures = String::new();
    let (name, modules) = match spec {
        ModelSpec::Vgt { name, modules, .. } | ModelSpec::Rps { name, modules, .. } => {
            (xml_escape(name), *modules)
        }
    };
    let _ = writeln!(
        out,
        "<?xml version=\"1.0\"?>\n<!-- Generated by `dahm model generate`; see models/README.md. Loop closures are\n     Drake ball constraints; prismatic limits are the two binary actuator lengths. -->\n<robot name=\"{name}\" xmlns:drake=\"http://drake.mit.edu\" xmlns:dahm=\"https://dahm.invalid/urdf\">"
    );
    let _ = writeln!(out, "  <link name=\"base\"/>");
    for k in 1..=modules {
        let base_link = if k == 1 {
            "base".to_string()
        } else {
            format!("m{}_top", k - 1)
        };
        let top = format!("m{k}_top");
        match spec {
            ModelSpec::Vgt { module, .. } => {
                let w = module.link_w_m;
                let t = module.link_thickness_m;
                let depth = 2.0 * module.actuator_radius_m;
                let mass = ALUMINIUM_KG_PER_M3 * w * t * depth;
                let _ = writeln!(out, "  <link name=\"{top}\">");
                write_inertial(&mut out, &plate_inertial(mass, 0.5 * w, t));
                write_shape(
                    &mut out,
                    &format!("<box size=\"{} {} {}\"/>", f(w), f(depth), f(t)),
                    0.0,
                );
                let _ = writeln!(out, "  </link>");
                let ends = module.actuator_ends_m;
                let a = [-0.5 * w, 0.0, 0.0];
                let b = [0.5 * w, 0.0, 0.0];
                for (act, node, idx, top_node) in
                    [("ac", a, 0, b), ("ad", a, 1, a), ("bc", b, 2, b)]
                {
                    let prefix = format!("m{k}_{act}");
                    write_actuator(
                        &mut out,
                        &mut joints,
                        &base_link,
                        &prefix,
                        node,
                        0.0,
                        ends[idx],
                        module.actuator_radius_m,
                        None,
                    );
                    write_ball(&mut closures, &format!("{prefix}_rod"), &top, top_node);
                }
                // Initial guess for the floating top: the all-retracted pose (planar -> xz).
                let rest = module.top_from_base(module.state_lengths_m(0)).ok();
                let (o, th) = rest.map_or(([0.0, 0.0, ends[0][0]], 0.0), |p| {
                    let v = p.translation.vector;
                    ([v.x, 0.0, v.y], p.rotation.angle())
                });
                write_float(&mut joints, &base_link, &top, o, [0.0, -th, 0.0]);
            }
            ModelSpec::Rps {
                module,
                plate_margin_m,
                cylinder,
                ..
            } => {
                let r_plate = module.top_radius_b_m + plate_margin_m;
                let t = module.plate_thickness_m;
                let area = 3.0 * 3f64.sqrt() / 4.0 * r_plate * r_plate;
                let mass = ALUMINIUM_KG_PER_M3 * area * t;
                let _ = writeln!(out, "  <link name=\"{top}\">");
                write_inertial(&mut out, &plate_inertial(mass, r_plate, t));
                write_shape(
                    &mut out,
                    &format!("<cylinder radius=\"{}\" length=\"{}\"/>", f(r_plate), f(t)),
                    0.0,
                );
                let _ = writeln!(out, "  </link>");
                for i in 0..3 {
                    let alpha = 2.0 * PI * i as f64 / 3.0;
                    let (s, c) = alpha.sin_cos();
                    let prefix = format!("m{k}_leg{}", i + 1);
                    let a = module.base_radius_a_m;
                    let b = module.top_radius_b_m;
                    write_actuator(
                        &mut out,
                        &mut joints,
                        &base_link,
                        &prefix,
                        [a * c, a * s, 0.0],
                        alpha,
                        module.leg_ends_m[i],
                        module.leg_radius_m,
                        cylinder.as_ref(),
                    );
                    write_ball(
                        &mut closures,
                        &format!("{prefix}_rod"),
                        &top,
                        [b * c, b * s, 0.0],
                    );
                    if let Some(cyl) = cylinder {
                        let _ = writeln!(
                            closures,
                            "  <dahm:cylinder joint=\"{prefix}\" bore_m=\"{}\" rod_m=\"{}\" stroke_m=\"{}\"/>",
                            f(cyl.bore_m),
                            f(cyl.rod_m),
                            f(cyl.stroke_m)
                        );
                    }
                }
                let rest_z = module.leg_ends_m[0][0];
                write_float(
                    &mut joints,
                    &base_link,
                    &top,
                    [0.0, 0.0, rest_z],
                    [0.0, 0.0, 0.0],
                );
            }
        }
    }
    out.push_str(&joints);
    out.push_str(&closures);
    out.push_str("</robot>\n");
    out
}
