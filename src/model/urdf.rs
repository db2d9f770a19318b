//! Loads a manipulator from URDF, the single source of truth for geometry. urdf-rs
//! reads the tree; the loop closures (`<drake:ball_constraint>`) and the pneumatic data
//! (`<dahm:cylinder>`) are read with roxmltree because urdf-rs drops unknown elements.
//! The loader derives the spec's kinematic parameters (w, a, b, actuator lengths) from
//! joint origins, closure points and prismatic limits, and checks them against the
//! spec's conventions, so editing the URDF changes the planner's robot.

use std::collections::HashMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::generate::CylinderSpec;
use crate::kinematics::{Chain, KinematicsError, RpsModule, VgtModule};

/// Geometric tolerance for convention checks, metres.
const GEOMETRY_TOLERANCE_M: f64 = 1e-9;

/// A model file that could not be used; displays as one line naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", path.display())]
pub struct ModelError {
    pub path: PathBuf,
    pub kind: ModelErrorKind,
}

#[derive(Debug, thiserror::Error)]
pub enum ModelErrorKind {
    #[error("cannot read: {0}")]
    Io(#[from] std::io::Error),
    #[error("not valid URDF: {0}")]
    Urdf(String),
    #[error("not valid XML: {0}")]
    Xml(String),
    #[error("{size} bytes: a model file may hold at most {MAX_MODEL_BYTES} bytes")]
    TooLarge { size: usize },
    #[error("XML nested {depth} elements deep at byte {at}: a model nests at most {MAX_XML_DEPTH}")]
    TooDeep { depth: usize, at: usize },
    #[error(
        "no modules found: expected joints named m1_ac/m1_ad/m1_bc (VGT) or m1_leg1..3 (3-RPS)"
    )]
    NoModules,
    #[error("joint {joint:?}: {problem}")]
    Joint { joint: String, problem: String },
    #[error("link {link:?}: {problem}")]
    Link { link: String, problem: String },
    #[error("ball constraint of {body:?}: {problem}")]
    Constraint { body: String, problem: String },
    #[error("module {module}: {problem}")]
    Module { module: usize, problem: String },
    #[error("kinematics: {0}")]
    Kinematics(#[from] KinematicsError),
}

/// A manipulator of one of the two module kinds.
#[derive(Debug, Clone)]
pub enum Arm {
    Planar(Chain<VgtModule>),
    Spatial(Chain<RpsModule>),
}

impl Arm {
    pub fn name(&self) -> &str {
        match self {
            Arm::Planar(c) => &c.name,
            Arm::Spatial(c) => &c.name,
        }
    }

    pub fn module_count(&self) -> usize {
        match self {
            Arm::Planar(c) => c.module_count(),
            Arm::Spatial(c) => c.module_count(),
        }
    }

    pub fn kind(&self) -> &'static str {
        match self {
            Arm::Planar(_) => "vgt",
            Arm::Spatial(_) => "rps",
        }
    }

    pub fn length_max_m(&self) -> f64 {
        match self {
            Arm::Planar(c) => c.length_max_m,
            Arm::Spatial(c) => c.length_max_m,
        }
    }

    /// 3D embedding of every module top frame.
    pub fn frames_iso3(&self, code: &crate::kinematics::Code) -> Vec<nalgebra::Isometry3<f64>> {
        match self {
            Arm::Planar(c) => c.frames_iso3(code),
            Arm::Spatial(c) => c.frames_iso3(code),
        }
    }
}

/// A loaded model: the arm plus what the twin needs beyond kinematics.
#[derive(Debug, Clone)]
pub struct Model {
    pub path: PathBuf,
    pub arm: Arm,
    pub robot: urdf_rs::Robot,
    pub ball_constraints: Vec<BallConstraint>,
    /// Pneumatic data per prismatic joint name, when declared.
    pub cylinders: HashMap<String, CylinderSpec>,
}

/// A Drake ball constraint: point `p_ap` of body A coincides with `p_bq` of body B.
#[derive(Debug, Clone, PartialEq)]
pub struct BallConstraint {
    pub body_a: String,
    pub body_b: String,
    pub p_ap_m: Vector3<f64>,
    pub p_bq_m: Vector3<f64>,
}

/// Read and validate a model file.
pub fn load(path: &Path) -> Result<Model, ModelError> {
    let err = |kind| ModelError {
        path: path.to_owned(),
        kind,
    };
    let size = std::fs::metadata(path)
        .map_err(|e| err(ModelErrorKind::Io(e)))?
        .len();
    if size > MAX_MODEL_BYTES as u64 {
        return Err(err(ModelErrorKind::TooLarge {
            size: size as usize,
        }));
    }
    let text = std::fs::read_to_string(path).map_err(|e| err(ModelErrorKind::Io(e)))?;
    parse(&text, path).map_err(err)
}

/// Largest model file read, bytes (the 200-module arms are about 1 MB).
pub const MAX_MODEL_BYTES: usize = 64 << 20;
/// Deepest XML element nesting accepted (a URDF nests 4 deep; the XML parsers recurse).
pub const MAX_XML_DEPTH: usize = 64;

/// The deepest element nesting of `text` if it stays within `max`; otherwise where it
/// went past. A byte scan that skips comments, CDATA, processing instructions and quoted
/// attribute values, run before any parser that recurses sees the text.
pub fn check_xml_depth(text: &str, max: usize) -> Result<usize, ModelErrorKind> {
    let b = text.as_bytes();
    let (mut depth, mut deepest, mut i) = (0usize, 0usize, 0usize);
    let find = |from: usize, pat: &[u8]| {
        b[from.min(b.len())..]
            .windows(pat.len())
            .position(|w| w == pat)
            .map_or(b.len(), |k| from + k + pat.len())
    };
    while i < b.len() {
        if b[i] != b'<' {
            i += 1;
            continue;
        }
        let rest = &b[i..];
        if rest.starts_with(b"<!--") {
            i = find(i + 4, b"-->");
        } else if rest.starts_with(b"<![CDATA[") {
            i = find(i + 9, b"]]>");
        } else if rest.starts_with(b"<?") {
            i = find(i + 2, b"?>");
        } else if rest.starts_with(b"<!") {
            i = find(i + 2, b">");
        } else if rest.starts_with(b"</") {
            depth = depth.saturating_sub(1);
            i = find(i + 2, b">");
        } else {
            // An opening tag: find its end outside quotes.
            let mut j = i + 1;
            let mut quote = None;
            while j < b.len() {
                match (quote, b[j]) {
                    (None, b'"' | b'\'') => quote = Some(b[j]),
                    (Some(q), c) if c == q => quote = None,
                    (None, b'>') => break,
                    _ => {}
                }
                j += 1;
            }
            if j >= b.len() || b[j - 1] != b'/' {
                depth += 1;
                deepest = deepest.max(depth);
                if depth > max {
                    return Err(ModelErrorKind::TooDeep { depth, at: i });
                }
            }
            i = j + 1;
        }
    }
    Ok(deepest)
}

/// Parse model text; `path` only names the model.
pub fn parse(text: &str, path: &Path) -> Result<Model, ModelErrorKind> {
    if text.len() > MAX_MODEL_BYTES {
        return Err(ModelErrorKind::TooLarge { size: text.len() });
    }
    check_xml_depth(text, MAX_XML_DEPTH)?;
    let robot = urdf_rs::read_from_string(text)
        .map_err(|e| ModelErrorKind::Urdf(crate::diagnostics::flatten(&e.to_string())))?;
    let (ball_constraints, cylinders) = read_extensions(text)?;
    let joints: HashMap<&str, &urdf_rs::Joint> =
        robot.joints.iter().map(|j| (j.name.as_str(), j)).collect();
    let links: HashMap<&str, &urdf_rs::Link> =
        robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    // A joint between links the file does not define is not a URDF tree (check_urdf
    // refuses it too); name the first one.
    for j in &robot.joints {
        for (end, link) in [("parent", &j.parent.link), ("child", &j.child.link)] {
            if !links.contains_key(link.as_str()) {
                return Err(ModelErrorKind::Joint {
                    joint: j.name.clone(),
                    problem: format!("{end} link {link:?} is not a <link> of the file"),
                });
            }
        }
    }
    let ctx = Ctx {
        joints: &joints,
        links: &links,
        balls: &ball_constraints,
    };
    let is_vgt = joints.contains_key("m1_ac");
    let is_rps = joints.contains_key("m1_leg1");
    let arm = match (is_vgt, is_rps) {
        (true, false) => {
            let mut modules = Vec::new();
            while joints.contains_key(format!("m{}_ac", modules.len() + 1).as_str()) {
                modules.push(ctx.vgt_module(modules.len() + 1)?);
            }
            Arm::Planar(Chain::new(robot.name.clone(), modules)?)
        }
        (false, true) => {
            let mut modules = Vec::new();
            while joints.contains_key(format!("m{}_leg1", modules.len() + 1).as_str()) {
                modules.push(ctx.rps_module(modules.len() + 1)?);
            }
            Arm::Spatial(Chain::new(robot.name.clone(), modules)?)
        }
        (true, true) => {
            return Err(ModelErrorKind::Module {
                module: 1,
                problem:
                    "has both VGT (m1_ac) and 3-RPS (m1_leg1) joints; mixed arms are not supported"
                        .into(),
            });
        }
        (false, false) => return Err(ModelErrorKind::NoModules),
    };
    Ok(Model {
        path: path.to_owned(),
        arm,
        robot,
        ball_constraints,
        cylinders,
    })
}

/// A vector attribute that is not three finite numbers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
enum Vec3Error {
    #[error("{what} {text:?} is not three numbers")]
    NotNumbers { what: &'static str, text: String },
    #[error("{what} {text:?} must be three finite numbers")]
    NotThreeFinite { what: &'static str, text: String },
}

fn parse_vec3(text: &str, what: &'static str) -> Result<Vector3<f64>, Vec3Error> {
    let v: Vec<f64> = text
        .split_whitespace()
        .map(str::parse::<f64>)
        .collect::<Result<_, _>>()
        .map_err(|_| Vec3Error::NotNumbers {
            what,
            text: text.to_owned(),
        })?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok(Vector3::new(*x, *y, *z)),
        _ => Err(Vec3Error::NotThreeFinite {
            what,
            text: text.to_owned(),
        }),
    }
}

type Extensions = (Vec<BallConstraint>, HashMap<String, CylinderSpec>);

fn read_extensions(text: &str) -> Result<Extensions, ModelErrorKind> {
    let doc = roxmltree::Document::parse(text).map_err(|e| ModelErrorKind::Xml(e.to_string()))?;
    let mut balls = Vec::new();
    let mut cylinders = HashMap::new();
    for node in doc.root_element().children().filter(|n| n.is_element()) {
        let tag = node.tag_name().name();
        if tag == "ball_constraint" {
            let child = |name: &str, attr: &str| {
                node.children()
                    .find(|c| c.tag_name().name() == name)
                    .and_then(|c| c.attribute(attr))
                    .map(str::to_owned)
            };
            let body_a = child("ball_constraint_body_A", "name").unwrap_or_default();
            let problem = |p: String| ModelErrorKind::Constraint {
                body: body_a.clone(),
                problem: p,
            };
            let body_b = child("ball_constraint_body_B", "name")
                .ok_or_else(|| problem("missing ball_constraint_body_B name".into()))?;
            if body_a.is_empty() {
                return Err(problem("missing ball_constraint_body_A name".into()));
            }
            let p_ap = child("ball_constraint_p_AP", "value")
                .ok_or_else(|| problem("missing ball_constraint_p_AP value".into()))?;
            let p_bq = child("ball_constraint_p_BQ", "value")
                .ok_or_else(|| problem("missing ball_constraint_p_BQ value".into()))?;
            balls.push(BallConstraint {
                p_ap_m: parse_vec3(&p_ap, "p_AP").map_err(|e| problem(e.to_string()))?,
                p_bq_m: parse_vec3(&p_bq, "p_BQ").map_err(|e| problem(e.to_string()))?,
                body_a,
                body_b,
            });
        } else if tag == "cylinder" {
            let joint = node.attribute("joint").unwrap_or_default().to_owned();
            let num = |attr: &str| -> Result<f64, ModelErrorKind> {
                node.attribute(attr)
                    .and_then(|v| v.parse::<f64>().ok())
                    .filter(|v| v.is_finite() && *v > 0.0)
                    .ok_or_else(|| ModelErrorKind::Joint {
                        joint: joint.clone(),
                        problem: format!(
                            "dahm:cylinder attribute {attr} must be a positive number (metres)"
                        ),
                    })
            };
            let spec = CylinderSpec {
                bore_m: num("bore_m")?,
                rod_m: num("rod_m")?,
                stroke_m: num("stroke_m")?,
            };
            if spec.rod_m >= spec.bore_m {
                return Err(ModelErrorKind::Joint {
                    joint,
                    problem: "dahm:cylinder rod_m must be smaller than bore_m".into(),
                });
            }
            cylinders.insert(joint, spec);
        }
    }
    Ok((balls, cylinders))
}

struct Ctx<'a> {
    joints: &'a HashMap<&'a str, &'a urdf_rs::Joint>,
    links: &'a HashMap<&'a str, &'a urdf_rs::Link>,
    balls: &'a [BallConstraint],
}

impl Ctx<'_> {
    fn joint(&self, name: &str) -> Result<&urdf_rs::Joint, ModelErrorKind> {
        self.joints
            .get(name)
            .copied()
            .ok_or_else(|| ModelErrorKind::Joint {
                joint: name.to_owned(),
                problem: "missing".into(),
            })
    }

    fn base_link(k: usize) -> String {
        if k == 1 {
            "base".into()
        } else {
            format!("m{}_top", k - 1)
        }
    }

    /// Base attachment point of actuator `prefix` (its revolute joint origin) and the
    /// prismatic limits `[lower, upper]`.
    fn actuator(
        &self,
        k: usize,
        prefix: &str,
    ) -> Result<(Vector3<f64>, [f64; 2], f64), ModelErrorKind> {
        let revolute = self.joint(&format!("{prefix}_base"))?;
        let jerr = |joint: &urdf_rs::Joint, problem: String| ModelErrorKind::Joint {
            joint: joint.name.clone(),
            problem,
        };
        if !matches!(
            revolute.joint_type,
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous
        ) {
            return Err(jerr(revolute, "must be revolute".into()));
        }
        if revolute.parent.link != Self::base_link(k) {
            return Err(jerr(
                revolute,
                format!(
                    "parent must be {:?}, found {:?}",
                    Self::base_link(k),
                    revolute.parent.link
                ),
            ));
        }
        let prismatic = self.joint(prefix)?;
        if !matches!(prismatic.joint_type, urdf_rs::JointType::Prismatic) {
            return Err(jerr(prismatic, "must be prismatic".into()));
        }
        if prismatic.parent.link != revolute.child.link {
            return Err(jerr(
                prismatic,
                format!(
                    "parent must be {:?} (child of {})",
                    revolute.child.link, revolute.name
                ),
            ));
        }
        let (lo, hi) = (prismatic.limit.lower, prismatic.limit.upper);
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
            return Err(jerr(
                prismatic,
                format!(
                    "<limit lower upper> must be the retracted and extended lengths, 0 < lower < upper (metres); found lower={lo} upper={hi}"
                ),
            ));
        }
        let o = revolute.origin.xyz.0;
        if o.iter().any(|c| !c.is_finite()) {
            return Err(jerr(revolute, "origin xyz must be finite".into()));
        }
        let barrel = &revolute.child.link;
        let radius = self.cylinder_radius(barrel)?;
        Ok((Vector3::new(o[0], o[1], o[2]), [lo, hi], radius))
    }

    fn cylinder_radius(&self, link: &str) -> Result<f64, ModelErrorKind> {
        let l = self.links.get(link).ok_or_else(|| ModelErrorKind::Link {
            link: link.to_owned(),
            problem: "missing".into(),
        })?;
        l.collision
            .iter()
            .find_map(|c| match c.geometry {
                urdf_rs::Geometry::Cylinder { radius, .. }
                    if radius.is_finite() && radius > 0.0 =>
                {
                    Some(radius)
                }
                _ => None,
            })
            .ok_or_else(|| ModelErrorKind::Link {
                link: link.to_owned(),
                problem:
                    "needs a <collision> cylinder with positive radius (the actuator's thickness)"
                        .into(),
            })
    }

    /// The top-link point where the rod of `prefix` is closed by a ball constraint.
    fn closure_point(&self, k: usize, prefix: &str) -> Result<Vector3<f64>, ModelErrorKind> {
        let rod = format!("{prefix}_rod");
        let top = format!("m{k}_top");
        let c = self
            .balls
            .iter()
            .find(|b| b.body_a == rod && b.body_b == top)
            .ok_or_else(|| ModelErrorKind::Constraint {
                body: rod.clone(),
                problem: format!("missing <drake:ball_constraint> closing {rod} on {top}"),
            })?;
        if c.p_ap_m.norm() > GEOMETRY_TOLERANCE_M {
            return Err(ModelErrorKind::Constraint {
                body: rod,
                problem: "p_AP must be the rod frame origin (0 0 0): the prismatic value is the node-to-node length".into(),
            });
        }
        Ok(c.p_bq_m)
    }

    fn top_thickness(&self, k: usize) -> Result<f64, ModelErrorKind> {
        let top = format!("m{k}_top");
        let l = self
            .links
            .get(top.as_str())
            .ok_or_else(|| ModelErrorKind::Link {
                link: top.clone(),
                problem: "missing".into(),
            })?;
        l.collision
            .iter()
            .find_map(|c| match &c.geometry {
                urdf_rs::Geometry::Box { size } => Some(size.0[2]),
                urdf_rs::Geometry::Cylinder { length, .. } => Some(*length),
                _ => None,
            })
            .filter(|t| t.is_finite() && *t > 0.0)
            .ok_or_else(|| ModelErrorKind::Link {
                link: top,
                problem:
                    "needs a <collision> box or cylinder whose z size is the plate thickness (> 0)"
                        .into(),
            })
    }

    fn vgt_module(&self, k: usize) -> Result<VgtModule, ModelErrorKind> {
        let merr = |problem: String| ModelErrorKind::Module { module: k, problem };
        let (a_ac, ac, r_ac) = self.actuator(k, &format!("m{k}_ac"))?;
        let (a_ad, ad, r_ad) = self.actuator(k, &format!("m{k}_ad"))?;
        let (b_bc, bc, r_bc) = self.actuator(k, &format!("m{k}_bc"))?;
        let w = (b_bc - a_ac).norm();
        let close = |p: Vector3<f64>, q: Vector3<f64>| (p - q).norm() <= GEOMETRY_TOLERANCE_M;
        let a_spec = Vector3::new(-0.5 * w, 0.0, 0.0);
        if !(w > 0.0 && close(a_ac, a_spec) && close(a_ad, a_spec) && close(b_bc, -a_spec)) {
            return Err(merr(format!(
                "base nodes must be A = (-w/2, 0, 0) for m{k}_ac_base and m{k}_ad_base and B = (w/2, 0, 0) for m{k}_bc_base; found A {:?}, {:?}, B {:?}",
                a_ac.as_slice(),
                a_ad.as_slice(),
                b_bc.as_slice()
            )));
        }
        let c_ac = self.closure_point(k, &format!("m{k}_ac"))?;
        let d_ad = self.closure_point(k, &format!("m{k}_ad"))?;
        let c_bc = self.closure_point(k, &format!("m{k}_bc"))?;
        if !(close(c_ac, -a_spec) && close(c_bc, -a_spec) && close(d_ad, a_spec)) {
            return Err(merr(format!(
                "top nodes must be C = (w/2, 0, 0) (AC, BC closures) and D = (-w/2, 0, 0) (AD closure) with w = |AB| = {w}"
            )));
        }
        Ok(VgtModule {
            link_w_m: w,
            actuator_ends_m: [ac, ad, bc],
            actuator_radius_m: r_ac.max(r_ad).max(r_bc),
            link_thickness_m: self.top_thickness(k)?,
        })
    }

    fn rps_module(&self, k: usize) -> Result<RpsModule, ModelErrorKind> {
        let merr = |problem: String| ModelErrorKind::Module { module: k, problem };
        let mut base = [Vector3::zeros(); 3];
        let mut top = [Vector3::zeros(); 3];
        let mut ends = [[0.0; 2]; 3];
        let mut radius = 0.0_f64;
        for i in 0..3 {
            let prefix = format!("m{k}_leg{}", i + 1);
            let (a, e, r) = self.actuator(k, &prefix)?;
            base[i] = a;
            ends[i] = e;
            radius = radius.max(r);
            top[i] = self.closure_point(k, &prefix)?;
        }
        let a = base[0].norm();
        let b = top[0].norm();
        for i in 0..3 {
            let alpha = 2.0 * PI * i as f64 / 3.0;
            let u = Vector3::new(alpha.cos(), alpha.sin(), 0.0);
            if (base[i] - a * u).norm() > 1e-9 || (top[i] - b * u).norm() > 1e-9 {
                return Err(merr(format!(
                    "leg {} must attach at a(cos a_i, sin a_i, 0) on the base and b(cos a_i, sin a_i, 0) on the top, a_i = {:.6} rad",
                    i + 1,
                    alpha
                )));
            }
        }
        if !(a > 0.0 && b > 0.0) {
            return Err(merr("base and top joint radii must be positive".into()));
        }
        Ok(RpsModule {
            base_radius_a_m: a,
            top_radius_b_m: b,
            leg_ends_m: ends,
            leg_radius_m: radius,
            plate_thickness_m: self.top_thickness(k)?,
        })
    }
}

/// Run generic code on an arm's chain: `with_chain!(arm, c => expr)` expands to a match
/// over the two module kinds with `c` bound to the `Chain`.
#[macro_export]
macro_rules! with_chain {
    ($arm:expr, $c:ident => $body:expr) => {
        match $arm {
            $crate::model::Arm::Planar($c) => $body,
            $crate::model::Arm::Spatial($c) => $body,
        }
    };
}
