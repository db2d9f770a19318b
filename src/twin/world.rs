//! The rapier3d world of a 3-RPS arm built from its URDF, split as MuJoCo splits
//! `mjModel` from `mjData`: a [`TwinModel`] holds what never changes during a run (the
//! chain, cylinder parameters and valve settings, solver settings, every body, joint and
//! closure read from the URDF, validated once), and a [`Twin`] is one running state of
//! it (the rapier world, the clock, the chamber states). States are created from a
//! shared model as often as needed, cloned, and stepped independently, so twins run in
//! parallel.
//!
//! Every link is a rigid body with the URDF inertial, every tree joint an impulse joint
//! (rapier's advice for closed loops; no multibodies), every `<drake:ball_constraint>` a
//! spherical impulse joint, floating joints free. No colliders on the arm, so no
//! contacts inside a module; no sleeping; gravity along -z. Planning kinematics stay f64
//! nalgebra; this is the edge where poses become rapier's f32 glam types.
//!
//! Each pneumatic cylinder drives its prismatic joint with the force its chamber
//! pressures deliver (`pneumatic`), applied as an equal and opposite pair on barrel and
//! rod along the joint axis; the stroke ends are the prismatic joint's limits.

use std::collections::HashMap;
use std::sync::Arc;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
#[cfg(not(feature = "f64-physics"))]
use rapier3d::{math::Real, prelude::*};
#[cfg(feature = "f64-physics")]
use rapier3d_f64::{math::Real, prelude::*};

/// The floating-point type of the rapier world: `f32` (rapier3d), or `f64` in a build
/// with the `f64-physics` feature (rapier3d-f64). Beyond about 64 substeps per 1 ms
/// an f32 world stops converging: a substep's motion of a slowly starting piston falls
/// below the last place of its position (docs/twin-fidelity.md).
#[cfg(not(feature = "f64-physics"))]
pub const RAPIER_PRECISION: &str = "f32";
#[cfg(feature = "f64-physics")]
pub const RAPIER_PRECISION: &str = "f64";

use super::contacts::{ContactScene, TOUCH_M};
use super::pneumatic::{CylinderParams, CylinderState, FlowSettings, ValveState};
use super::reduced::{LinkTree, ReducedArm, assemble};
use crate::kinematics::{
    Chain, Code, KinematicsError, Module, Pose as _, RpsModule, actuator_bits,
};
use crate::model::{Arm, Model};

/// Why a twin could not be built or read.
#[derive(Debug, thiserror::Error)]
pub enum TwinError {
    #[error("the twin simulates 3-RPS arms; {0} is planar")]
    NotSpatial(String),
    #[error("joint {0:?}: {1}")]
    Joint(String, String),
    #[error("link {0:?} is missing")]
    MissingLink(String),
    #[error("{joint}: cylinder stroke {stroke_m} m differs from the URDF limits' {limits_m} m")]
    Stroke {
        joint: String,
        stroke_m: f64,
        limits_m: f64,
    },
    #[error("expected flow settings for {expected} cylinders, found {found}")]
    Flows { expected: usize, found: usize },
    #[error("the rigid body of link {0:?} is not in the world")]
    MissingBody(String),
    #[error("the reduced-coordinate arm's mass matrix is not positive definite (lengths {0:?} m)")]
    MassMatrix(Vec<f64>),
    #[error(transparent)]
    Settings(#[from] SettingsError),
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
}

/// Simulation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwinSettings {
    /// Rigid-body step (default: 1 ms, 1 kHz).
    pub dt_s: f64,
    /// Pneumatic sub-steps per rigid-body step (default: 20).
    pub pneumatic_substeps: usize,
    /// Solver iterations (rapier substeps) per rigid-body step (default: 8).
    pub solver_iterations: usize,
    /// PGS iterations inside each solver iteration (default: 1).
    pub pgs_iterations: usize,
    /// Warm-start the impulse joints from the previous step (default: false).
    pub warmstart_joints: bool,
    /// Stabilization (unbiased relax) iterations inside each solver iteration (rapier's
    /// default: 1; 0 skips the relax pass).
    pub stabilization_iterations: usize,
    /// Gravity along -z, m/s^2 (default: 9.81).
    pub gravity_m_per_s2: f64,
    /// What integrates the arm (default: rapier's maximal-coordinate world). With the
    /// reduced-coordinate engine, `solver_iterations` is its number of substeps per step
    /// and the PGS, warm-start and stabilization settings do not apply.
    pub engine: Engine,
}

/// What integrates the arm's bodies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Engine {
    /// Every link a rapier rigid body, every joint and closure an impulse joint.
    #[default]
    Rapier,
    /// The nine cylinder lengths as coordinates (`reduced`): same bodies, joints,
    /// cylinders and friction, closures exact.
    Reduced,
}

/// A named set of twin solver settings: the reference (rapier, 8 x 1, f32) is what every
/// earlier result was measured with and the default; the fast one is the same model in
/// reduced coordinates, which the rapier world converges to in double precision (within
/// 0.46 points of stroke and 2 ms on 23 transitions) but from which the reference's own
/// settings differ by up to 14 points and 180 ms, so it does not meet a bar measured
/// against the reference (`dahm bench twin` measures both side by side;
/// `docs/twin-fidelity.md` has the comparisons).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fidelity {
    Reference,
    Fast,
}

impl std::fmt::Display for Fidelity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Fidelity::Reference => "reference",
            Fidelity::Fast => "fast",
        })
    }
}

impl std::str::FromStr for Fidelity {
    type Err = crate::collision::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "reference" => Ok(Fidelity::Reference),
            "fast" => Ok(Fidelity::Fast),
            _ => Err(crate::collision::UnknownName {
                expected: "reference or fast",
                found: s.to_owned(),
            }),
        }
    }
}

impl Fidelity {
    /// The settings this fidelity names.
    pub fn settings(self) -> TwinSettings {
        let reference = TwinSettings {
            dt_s: 1e-3,
            pneumatic_substeps: 20,
            solver_iterations: 8,
            pgs_iterations: 1,
            warmstart_joints: false,
            stabilization_iterations: 1,
            gravity_m_per_s2: 9.81,
            engine: Engine::Rapier,
        };
        match self {
            Fidelity::Reference => reference,
            Fidelity::Fast => TwinSettings {
                solver_iterations: FAST_SUBSTEPS,
                engine: Engine::Reduced,
                ..reference
            },
        }
    }
}

/// Substeps per 1 ms step of the reduced-coordinate engine.
const FAST_SUBSTEPS: usize = 1;

impl Default for TwinSettings {
    /// The reference fidelity (see [`Fidelity`] for why it is not the fast one).
    fn default() -> Self {
        Fidelity::Reference.settings()
    }
}

/// A twin setting, by its command-line flag (or its field name where it has none).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SettingsField {
    Dt,
    PneumaticSubsteps,
    SolverIterations,
    PgsIterations,
    StabilizationIterations,
    Gravity,
}

impl SettingsField {
    pub fn flag(self) -> &'static str {
        match self {
            SettingsField::Dt => "dt_s",
            SettingsField::PneumaticSubsteps => "pneumatic_substeps",
            SettingsField::SolverIterations => "--solver-iterations",
            SettingsField::PgsIterations => "--pgs-iterations",
            SettingsField::StabilizationIterations => "--stabilization-iterations",
            SettingsField::Gravity => "gravity_m_per_s2",
        }
    }
}

/// A twin setting out of its bounds.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: expected {expected}, found {found}", field.flag())]
pub struct SettingsError {
    pub field: SettingsField,
    pub expected: &'static str,
    pub found: String,
}

impl TwinSettings {
    /// Check every field against its bounds: solver iterations 1..256, PGS iterations
    /// 1..16, stabilization iterations 0..16, a step of 10 us..10 ms, 1..1000 pneumatic sub-steps, finite gravity.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let bad = |field, expected, found: String| {
            Err(SettingsError {
                field,
                expected,
                found,
            })
        };
        if !(1..=256).contains(&self.solver_iterations) {
            return bad(
                SettingsField::SolverIterations,
                "1..256",
                self.solver_iterations.to_string(),
            );
        }
        if !(1..=16).contains(&self.pgs_iterations) {
            return bad(
                SettingsField::PgsIterations,
                "1..16",
                self.pgs_iterations.to_string(),
            );
        }
        if self.stabilization_iterations > 16 {
            return bad(
                SettingsField::StabilizationIterations,
                "0..16",
                self.stabilization_iterations.to_string(),
            );
        }
        if !(self.dt_s.is_finite() && (1e-5..=1e-2).contains(&self.dt_s)) {
            return bad(SettingsField::Dt, "1e-5..1e-2 s", self.dt_s.to_string());
        }
        if !(1..=1000).contains(&self.pneumatic_substeps) {
            return bad(
                SettingsField::PneumaticSubsteps,
                "1..1000",
                self.pneumatic_substeps.to_string(),
            );
        }
        if !self.gravity_m_per_s2.is_finite() {
            return bad(
                SettingsField::Gravity,
                "a finite number",
                self.gravity_m_per_s2.to_string(),
            );
        }
        Ok(())
    }
}

/// One cylinder of the model.
#[derive(Debug, Clone, PartialEq)]
pub struct TwinCylinder {
    /// 0-based module and leg.
    pub module: usize,
    pub leg: usize,
    pub joint: String,
    /// Links (indices into the model's links) of the barrel and the rod.
    pub(super) barrel: usize,
    pub(super) rod: usize,
    /// The prismatic joint's frame on the barrel and its axis there.
    pub(super) origin_on_barrel: Isometry3<f64>,
    pub(super) axis_on_barrel: Vector3<f64>,
    /// Node-to-node length when retracted (the prismatic lower limit).
    pub retracted_m: f64,
    pub flow: FlowSettings,
}

/// A rigid body of the model.
#[derive(Debug, Clone)]
pub(super) struct LinkSpec {
    pub(super) name: String,
    pub(super) fixed: bool,
    /// The URDF inertial in f64: mass (kg), centre of mass in the link (m), principal
    /// moments about it along the link axes (kg m^2); None for the fixed base.
    pub(super) inertial: Option<(f64, Vector3<f64>, Vector3<f64>)>,
    /// URDF collision cylinders: (origin in the link, radius, length), for audits.
    pub(super) collision: Vec<(Vector3<f64>, f64, f64)>,
}

/// A tree joint of the model.
#[derive(Debug, Clone)]
pub(super) struct JointSpec {
    pub(super) name: String,
    pub(super) parent: usize,
    pub(super) child: usize,
    pub(super) kind: urdf_rs::JointType,
    pub(super) origin: Isometry3<f64>,
    pub(super) axis: Vector3<f64>,
    limits: [f64; 2],
}

/// A ball constraint: (body A, anchor in A, body B, anchor in B).
pub(super) type Closure = (usize, Vector3<f64>, usize, Vector3<f64>);

/// What never changes while a twin runs.
#[derive(Debug, Clone)]
pub struct TwinModel {
    pub chain: Chain<RpsModule>,
    pub params: CylinderParams,
    pub settings: TwinSettings,
    /// Module-major, leg-minor.
    pub cylinders: Vec<TwinCylinder>,
    pub(super) links: Vec<LinkSpec>,
    /// Tree joints in URDF order (the order they enter the world).
    pub(super) joints: Vec<JointSpec>,
    /// Joint indices in an order where every parent is placed before its child.
    pub(super) placement: Vec<usize>,
    pub(super) closures: Vec<Closure>,
    /// Link index of each module's top plate.
    pub(super) tops: Vec<usize>,
    /// How each link's pose follows from the modules' assemblies.
    pub(super) tree: LinkTree,
}

fn urdf_origin(o: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = o.xyz.0;
    let [r, p, yaw] = o.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, yaw),
    )
}

impl TwinModel {
    /// Read and check everything the twin needs from `model`, with one meter-out setting
    /// per cylinder (module-major, leg-minor).
    pub fn new(
        model: &Model,
        params: CylinderParams,
        flows: &[FlowSettings],
        settings: TwinSettings,
    ) -> Result<Self, TwinError> {
        settings.validate()?;
        let Arm::Spatial(chain) = &model.arm else {
            return Err(TwinError::NotSpatial(model.arm.name().to_owned()));
        };
        let index: HashMap<&str, usize> = model
            .robot
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.as_str(), i))
            .collect();
        let link = |name: &str| {
            index
                .get(name)
                .copied()
                .ok_or_else(|| TwinError::MissingLink(name.to_owned()))
        };
        let links: Vec<LinkSpec> = model
            .robot
            .links
            .iter()
            .map(|l| {
                let i = &l.inertial;
                let fixed = l.name == "base";
                LinkSpec {
                    name: l.name.clone(),
                    fixed,
                    inertial: (!fixed).then(|| {
                        (
                            i.mass.value,
                            Vector3::from(i.origin.xyz.0),
                            Vector3::new(i.inertia.ixx, i.inertia.iyy, i.inertia.izz),
                        )
                    }),
                    collision: l
                        .collision
                        .iter()
                        .filter_map(|c| match c.geometry {
                            urdf_rs::Geometry::Cylinder { radius, length } => {
                                Some((urdf_origin(&c.origin).translation.vector, radius, length))
                            }
                            _ => None,
                        })
                        .collect(),
                }
            })
            .collect();
        let mut joints = Vec::new();
        for j in &model.robot.joints {
            let kind = j.joint_type.clone();
            if !matches!(
                kind,
                urdf_rs::JointType::Revolute
                    | urdf_rs::JointType::Continuous
                    | urdf_rs::JointType::Prismatic
                    | urdf_rs::JointType::Fixed
                    | urdf_rs::JointType::Floating
            ) {
                return Err(TwinError::Joint(
                    j.name.clone(),
                    "unsupported joint type".into(),
                ));
            }
            joints.push(JointSpec {
                name: j.name.clone(),
                parent: link(&j.parent.link)?,
                child: link(&j.child.link)?,
                kind,
                origin: urdf_origin(&j.origin),
                axis: Vector3::from(j.axis.xyz.0),
                limits: [j.limit.lower, j.limit.upper],
            });
        }
        // Placement order: a joint is placed once its parent link is.
        let mut placed = vec![false; model.robot.links.len()];
        placed[link("base")?] = true;
        let mut placement = Vec::with_capacity(joints.len());
        let mut pending: Vec<usize> = (0..joints.len()).collect();
        while !pending.is_empty() {
            let before = pending.len();
            pending.retain(|&j| {
                if !placed[joints[j].parent] {
                    return true;
                }
                placed[joints[j].child] = true;
                placement.push(j);
                false
            });
            if pending.len() == before {
                return Err(TwinError::Joint(
                    joints[pending[0]].name.clone(),
                    "its parent link is not connected to the base".into(),
                ));
            }
        }
        if let Some(i) = placed.iter().position(|p| !p) {
            return Err(TwinError::MissingLink(model.robot.links[i].name.clone()));
        }
        let closures = model
            .ball_constraints
            .iter()
            .map(|c| Ok((link(&c.body_a)?, c.p_ap_m, link(&c.body_b)?, c.p_bq_m)))
            .collect::<Result<Vec<_>, TwinError>>()?;
        let n = chain.module_count();
        if flows.len() != 3 * n {
            return Err(TwinError::Flows {
                expected: 3 * n,
                found: flows.len(),
            });
        }
        let mut cylinders = Vec::with_capacity(3 * n);
        for k in 0..n {
            for leg in 0..3 {
                let joint = format!("m{}_leg{}", k + 1, leg + 1);
                let j = joints
                    .iter()
                    .find(|x| x.name == joint)
                    .ok_or_else(|| TwinError::Joint(joint.clone(), "missing".into()))?;
                let limits_m = j.limits[1] - j.limits[0];
                if (limits_m - params.stroke_m).abs() > 1e-9 {
                    return Err(TwinError::Stroke {
                        joint,
                        stroke_m: params.stroke_m,
                        limits_m,
                    });
                }
                cylinders.push(TwinCylinder {
                    module: k,
                    leg,
                    barrel: j.parent,
                    rod: j.child,
                    origin_on_barrel: j.origin,
                    axis_on_barrel: j.axis.normalize(),
                    retracted_m: j.limits[0],
                    flow: flows[cylinders.len()],
                    joint,
                });
            }
        }
        let tops = (1..=n)
            .map(|k| link(&format!("m{k}_top")))
            .collect::<Result<Vec<_>, _>>()?;
        let mut model = Self {
            chain: chain.clone(),
            params,
            settings,
            cylinders,
            links,
            joints,
            placement,
            closures,
            tops,
            tree: LinkTree::default(),
        };
        model.tree = LinkTree::new(&model);
        Ok(model)
    }

    /// The same model with other meter-out settings (calibration runs).
    pub fn with_flows(&self, flows: &[FlowSettings]) -> Result<Self, TwinError> {
        if flows.len() != self.cylinders.len() {
            return Err(TwinError::Flows {
                expected: self.cylinders.len(),
                found: flows.len(),
            });
        }
        let mut m = self.clone();
        for (c, f) in m.cylinders.iter_mut().zip(flows) {
            c.flow = *f;
        }
        Ok(m)
    }

    /// Each cylinder's barrel and rod as the URDF's collision cylinders give them:
    /// (radius, length) of each, m (None where the URDF has none).
    pub fn leg_shapes(&self) -> Vec<LegShape> {
        self.cylinders
            .iter()
            .map(|c| LegShape {
                barrel_m: self.collision_cylinder(c.barrel),
                rod_m: self.collision_cylinder(c.rod),
            })
            .collect()
    }

    /// A link's first URDF collision cylinder: (radius, length), m.
    fn collision_cylinder(&self, link: usize) -> Option<(f64, f64)> {
        self.links[link]
            .collision
            .first()
            .map(|&(_, radius, length)| (radius, length))
    }

    /// Each module's top plate as its URDF collision cylinder: (radius, thickness), m.
    pub fn plate_shapes(&self) -> Vec<Option<(f64, f64)>> {
        self.tops
            .iter()
            .map(|&t| self.collision_cylinder(t))
            .collect()
    }

    /// World poses of every link with the arm assembled in `code`.
    fn link_poses(&self, code: &Code) -> Result<Vec<Isometry3<f64>>, TwinError> {
        let assemblies = (0..self.chain.module_count())
            .map(|k| {
                let lengths_m = self.chain.modules[k].state_lengths_m(code.state(k));
                assemble(self, k, lengths_m, [std::f64::consts::FRAC_PI_2; 3])
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        self.pose_links(&assemblies, 0, &mut poses);
        Ok(poses)
    }
}

/// One cylinder's node-to-node length and rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CylinderReading {
    pub length_m: f64,
    pub rate_m_per_s: f64,
}

/// A running twin: one state of a [`TwinModel`].
pub struct Twin {
    model: Arc<TwinModel>,
    pub world: PhysicsWorld,
    /// Rigid body of each model link.
    bodies: Vec<RigidBodyHandle>,
    /// The joint along each cylinder's axis, whose velocity motor is the seal's dry
    /// friction.
    axial_joints: Vec<ImpulseJointHandle>,
    /// Chamber and valve state of each model cylinder.
    pub cylinders: Vec<CylinderState>,
    pub time_s: f64,
    /// The arm in reduced coordinates, when the settings choose that engine (the rapier
    /// world then holds no bodies).
    reduced: Option<ReducedArm>,
    /// The obstacles and the arm's colliders as parry shapes, once the twin has
    /// obstacles: what both engines report contacts from.
    scene: Option<Arc<ContactScene>>,
}

impl std::fmt::Debug for Twin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Twin({} bodies, {} cylinders, t = {} s)",
            self.bodies.len(),
            self.cylinders.len(),
            self.time_s
        )
    }
}

/// A copy of the state that steps on independently (the solver's workspaces start
/// afresh; the joints keep their warm-start impulses).
impl Clone for Twin {
    fn clone(&self) -> Self {
        let w = &self.world;
        Self {
            model: Arc::clone(&self.model),
            world: PhysicsWorld {
                gravity: w.gravity,
                integration_parameters: w.integration_parameters,
                islands: w.islands.clone(),
                broad_phase: w.broad_phase.clone(),
                narrow_phase: w.narrow_phase.clone(),
                bodies: w.bodies.clone(),
                colliders: w.colliders.clone(),
                impulse_joints: w.impulse_joints.clone(),
                multibody_joints: w.multibody_joints.clone(),
                soft_bodies: w.soft_bodies.clone(),
                ..PhysicsWorld::default()
            },
            bodies: self.bodies.clone(),
            axial_joints: self.axial_joints.clone(),
            cylinders: self.cylinders.clone(),
            time_s: self.time_s,
            reduced: self.reduced.clone(),
            scene: self.scene.clone(),
        }
    }
}

fn v32(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as Real, v.y as Real, v.z as Real)
}

fn v64(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

fn pose32(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        v32(&iso.translation.vector),
        Rotation::from_xyzw(q.i as Real, q.j as Real, q.k as Real, q.w as Real).normalize(),
    )
}

fn pose64(p: &Pose) -> Isometry3<f64> {
    let q = p.rotation;
    Isometry3::from_parts(
        Translation3::from(v64(p.translation)),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q.w as f64, q.x as f64, q.y as f64, q.z as f64,
        )),
    )
}

/// The rotation taking the x axis to `axis` (joint frames in rapier are x-aligned).
fn align_x(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::x(), &axis.normalize())
        .unwrap_or_else(|| UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::PI))
}

/// An empty world stepping with `settings` under `gravity`.
fn physics_world(settings: &TwinSettings, gravity: Vector) -> PhysicsWorld {
    let mut world = PhysicsWorld {
        gravity,
        ..PhysicsWorld::default()
    };
    let ip = &mut world.integration_parameters;
    ip.dt = settings.dt_s as Real;
    ip.num_solver_iterations = settings.solver_iterations;
    ip.num_internal_pgs_iterations = settings.pgs_iterations;
    ip.num_internal_stabilization_iterations = settings.stabilization_iterations;
    ip.warmstart_joints = settings.warmstart_joints;
    world
}

/// Take a step of zero length, which applies the bodies' mass properties (rapier defers
/// them to the first step), so the first forces act about the true centres of mass.
fn apply_mass_properties(world: &mut PhysicsWorld) {
    let dt = world.integration_parameters.dt;
    world.integration_parameters.dt = 0.0;
    world.step();
    world.integration_parameters.dt = dt;
}

/// Damping of the friction motor: large enough that the motor is a hard velocity
/// constraint (rapier's constraint softness 1 / (dt D) is below 1e-2 at the finest
/// substep the settings allow) whose only limit is its force bound.
const FRICTION_MOTOR_DAMPING: Real = 1e9;

/// The seal's dry friction as the solver sees it: a velocity motor on the joint's axis
/// with target speed 0 whose force bound each step sets to the static or Coulomb
/// friction at the chamber pressures, as MuJoCo's `frictionloss` does. Stick and slip
/// then follow from the net force, gravity and joint reactions included, in both
/// directions.
fn friction_motor(g: GenericJointBuilder) -> GenericJointBuilder {
    g.motor_velocity(JointAxis::LinX, 0.0, FRICTION_MOTOR_DAMPING)
        .motor_max_force(JointAxis::LinX, 0.0)
}

/// How close to a stroke end (m) a piston counts as resting on its end cap.
pub const AT_STOP_M: f64 = 1e-5;

/// The axial force and the motor's force bound of a cylinder at `x_m` from its retracted
/// end: `force_n` (pressure and viscous, + extends) applied as a force, the dry friction
/// as the bound, except for a piston resting on an end cap that the force presses it
/// against. There the cap carries the force: in the real cylinder it never reaches the
/// arm, and the piston leaves the cap only under a load above the force plus the
/// friction. That is a velocity motor whose bound is their sum, which is what the
/// solver gets. (Applying the force and letting the stroke limit cancel it gives the
/// same physics, but the solver must then find a reaction of F h every substep, and with
/// one Gauss-Seidel pass per substep its residual passes into the joints the rod and
/// barrel share with the plates: that set most of the settled arm's error, 0.21 mm on
/// average over every 16th code against 0.09 mm now.)
pub fn axial_load(x_m: f64, stroke_m: f64, force_n: f64, dry_limit_n: f64) -> (f64, f64) {
    let pressed =
        (x_m <= AT_STOP_M && force_n < 0.0) || (x_m >= stroke_m - AT_STOP_M && force_n > 0.0);
    if pressed {
        (0.0, dry_limit_n + force_n.abs())
    } else {
        (force_n, dry_limit_n)
    }
}

impl CylinderState {
    /// Step the chambers over the coming step at piston position `x_m` (from the
    /// retracted end) and rate, and return what the arm gets for that step: the axial
    /// force (pressure and viscous, + extends) and the dry friction's bound, as
    /// [`axial_load`] splits them. Both engines load their cylinders with this.
    #[allow(clippy::too_many_arguments)]
    pub fn load_for_step(
        &mut self,
        p: &CylinderParams,
        flow: &FlowSettings,
        x_m: f64,
        rate_m_per_s: f64,
        dt_s: f64,
        substeps: usize,
        now_s: f64,
    ) -> (f64, f64) {
        self.step_substeps(p, flow, x_m, rate_m_per_s, dt_s, substeps, now_s);
        let friction = self.seal_friction(p, rate_m_per_s);
        axial_load(
            x_m,
            p.stroke_m,
            self.pressure_force_n(p) + friction.viscous_n,
            friction.dry_limit_n,
        )
    }
}

/// Load one cylinder for the coming step: `axial_force_n` (pressure and viscous) as an
/// equal and opposite pair on the barrel at its joint origin and on the rod end, and
/// the dry friction as the force bound of the axial joint's motor.
fn drive_cylinder(
    world: &mut PhysicsWorld,
    axial_joint: ImpulseJointHandle,
    [barrel, end]: [RigidBodyHandle; 2],
    ends: &CylinderEnds,
    axial_force_n: f64,
    dry_limit_n: f64,
) {
    if let Some(j) = world.impulse_joints.get_mut(axial_joint, false) {
        j.data
            .set_motor_max_force(JointAxis::LinX, dry_limit_n as Real);
    }
    let f = ends.axis * axial_force_n as Real;
    if let Some(r) = world.bodies.get_mut(end) {
        r.add_force_at_point(f, ends.end, false);
    }
    if let Some(b) = world.bodies.get_mut(barrel) {
        b.add_force_at_point(-f, ends.base, false);
    }
}

/// A single cylinder on a test bench, built and driven as the twin builds and drives
/// each of its cylinders: a fixed barrel, a rod of `rod_mass_kg` on a prismatic joint
/// with the stroke limits and the friction motor, chamber pressures held where they are
/// set, and a constant external load along the axis. Gravity off; the axis is x.
pub struct CylinderRig {
    world: PhysicsWorld,
    barrel: RigidBodyHandle,
    rod: RigidBodyHandle,
    joint: ImpulseJointHandle,
    params: CylinderParams,
    /// The chambers (pressures held: the rig does not step them).
    pub chambers: CylinderState,
    /// External load on the rod along +x (extension), N.
    pub load_n: f64,
}

impl std::fmt::Debug for CylinderRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "CylinderRig(load {} N, at {:?})",
            self.load_n,
            self.state()
        )
    }
}

impl CylinderRig {
    /// The rig with the rod at `x_m` from the retracted end (0..stroke).
    pub fn new(
        params: CylinderParams,
        chambers: CylinderState,
        rod_mass_kg: f64,
        x_m: f64,
        settings: &TwinSettings,
    ) -> Self {
        let mut world = physics_world(settings, Vector::ZERO);
        let barrel = world.bodies.insert(RigidBodyBuilder::fixed().build());
        let rod = world.bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(x_m as Real, 0.0, 0.0))
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    rod_mass_kg as Real,
                    Vector::splat(1e-4),
                ))
                .can_sleep(false)
                .build(),
        );
        let g = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
            .limits(JointAxis::LinX, [0.0, params.stroke_m as Real]);
        let joint = world
            .impulse_joints
            .insert(barrel, rod, friction_motor(g).build(), true);
        apply_mass_properties(&mut world);
        Self {
            world,
            barrel,
            rod,
            joint,
            params,
            chambers,
            load_n: 0.0,
        }
    }

    /// The rod's position from the retracted end and its speed, m and m/s.
    pub fn state(&self) -> (f64, f64) {
        self.world
            .bodies
            .get(self.rod)
            .map_or((f64::NAN, f64::NAN), |r| {
                (r.translation().x as f64, r.linvel().x as f64)
            })
    }

    /// Advance one step.
    pub fn step(&mut self) {
        let (x, v) = self.state();
        let friction = self.chambers.seal_friction(&self.params, v);
        if let Some(r) = self.world.bodies.get_mut(self.rod) {
            r.reset_forces(false);
        }
        let ends = CylinderEnds {
            base: Vector::ZERO,
            end: Vector::new(x as Real, 0.0, 0.0),
            axis: Vector::X,
            rate: v as Real,
        };
        let (force_n, bound_n) = axial_load(
            x,
            self.params.stroke_m,
            self.chambers.pressure_force_n(&self.params) + friction.viscous_n + self.load_n,
            friction.dry_limit_n,
        );
        drive_cylinder(
            &mut self.world,
            self.joint,
            [self.barrel, self.rod],
            &ends,
            force_n,
            bound_n,
        );
        self.world.step();
    }
}

/// Contacts between the arm and the obstacles at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleContacts {
    /// Contact points with negative distance.
    pub points: usize,
    /// Deepest penetration, m (0 without contact).
    pub max_penetration_m: f64,
}

/// A cylinder's ends in the world (rapier types).
#[derive(Debug, Clone, Copy)]
struct CylinderEnds {
    base: Vector,
    end: Vector,
    axis: Vector,
    rate: Real,
}

impl CylinderEnds {
    /// Node-to-node length along the axis, m.
    fn length_m(&self) -> f64 {
        (self.end - self.base).dot(self.axis) as f64
    }
}

/// A leg's barrel and rod: (radius, length) of each, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegShape {
    pub barrel_m: Option<(f64, f64)>,
    pub rod_m: Option<(f64, f64)>,
}

/// One leg in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegSegment {
    /// The barrel's origin: the leg's base joint.
    pub base_m: Vector3<f64>,
    /// The rod's origin: the leg's top joint.
    pub top_m: Vector3<f64>,
}

/// Distance and angle of a frame from where forward kinematics puts it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameError {
    pub distance_m: f64,
    pub angle_rad: f64,
}

impl Twin {
    /// A new state of `model`: the world with the arm assembled in `code`, valves
    /// holding it there, at time 0.
    pub fn new(model: Arc<TwinModel>, code: &Code) -> Result<Self, TwinError> {
        let settings = model.settings;
        let mut world = physics_world(
            &settings,
            Vector::new(0.0, 0.0, -settings.gravity_m_per_s2 as Real),
        );
        let cylinders = model
            .cylinders
            .iter()
            .map(|c| {
                let valve = if actuator_bits(code.state(c.module))[c.leg] {
                    ValveState::Extend
                } else {
                    ValveState::Retract
                };
                CylinderState::at_rest(&model.params, valve)
            })
            .collect();
        if settings.engine == Engine::Reduced {
            return Ok(Self {
                reduced: Some(ReducedArm::new(&model, code)?),
                scene: None,
                model,
                world,
                bodies: Vec::new(),
                axial_joints: Vec::new(),
                cylinders,
                time_s: 0.0,
            });
        }
        let poses = model.link_poses(code)?;
        let bodies: Vec<RigidBodyHandle> = model
            .links
            .iter()
            .zip(&poses)
            .map(|(l, pose)| {
                let builder = if l.fixed {
                    RigidBodyBuilder::fixed()
                } else {
                    RigidBodyBuilder::dynamic()
                };
                let mut b = builder.pose(pose32(pose)).can_sleep(false);
                if let Some((mass, com, principal)) = l.inertial {
                    b = b.additional_mass_properties(MassProperties::new(
                        v32(&com),
                        mass as Real,
                        v32(&principal),
                    ));
                }
                world.bodies.insert(b.build())
            })
            .collect();
        let mut axial = vec![None; model.cylinders.len()];
        for j in &model.joints {
            let locked = match j.kind {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    JointAxesMask::LOCKED_REVOLUTE_AXES
                }
                urdf_rs::JointType::Prismatic => JointAxesMask::LOCKED_PRISMATIC_AXES,
                urdf_rs::JointType::Fixed => JointAxesMask::LOCKED_FIXED_AXES,
                _ => continue,
            };
            let cylinder = model.cylinders.iter().position(|c| c.joint == j.name);
            let align = align_x(&j.axis);
            let frame1 = j.origin * Isometry3::from_parts(Translation3::identity(), align);
            let frame2 = Isometry3::from_parts(Translation3::identity(), align);
            let mut g = GenericJointBuilder::new(locked)
                .local_frame1(pose32(&frame1))
                .local_frame2(pose32(&frame2))
                .contacts_enabled(false);
            if matches!(j.kind, urdf_rs::JointType::Prismatic) {
                g = g.limits(JointAxis::LinX, [j.limits[0] as Real, j.limits[1] as Real]);
            }
            if cylinder.is_some() {
                g = friction_motor(g);
            }
            let h = world
                .impulse_joints
                .insert(bodies[j.parent], bodies[j.child], g.build(), true);
            if let Some(i) = cylinder {
                axial[i] = Some(h);
            }
        }
        for (a, pa, b, pb) in &model.closures {
            let joint = SphericalJointBuilder::new()
                .local_anchor1(v32(pa))
                .local_anchor2(v32(pb))
                .contacts_enabled(false);
            world
                .impulse_joints
                .insert(bodies[*a], bodies[*b], joint.build(), true);
        }
        let axial_joints = (0..model.cylinders.len())
            .map(|i| {
                axial[i].ok_or_else(|| {
                    TwinError::Joint(model.cylinders[i].joint.clone(), "missing".into())
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        apply_mass_properties(&mut world);
        Ok(Self {
            model,
            world,
            bodies,
            axial_joints,
            cylinders,
            time_s: 0.0,
            reduced: None,
            scene: None,
        })
    }

    /// The model this state runs.
    pub fn model(&self) -> &Arc<TwinModel> {
        &self.model
    }

    /// The settings the world steps with.
    pub fn settings(&self) -> &TwinSettings {
        &self.model.settings
    }

    /// World pose of link `link`, from whichever engine runs the arm.
    fn pose_of(&self, link: usize) -> Result<Isometry3<f64>, TwinError> {
        match &self.reduced {
            Some(arm) => Ok(arm.poses()[link]),
            None => Ok(pose64(self.body(link)?.position())),
        }
    }

    fn body(&self, link: usize) -> Result<&RigidBody, TwinError> {
        self.bodies
            .get(link)
            .and_then(|h| self.world.bodies.get(*h))
            .ok_or_else(|| TwinError::MissingBody(self.model.links[link].name.clone()))
    }

    /// Cylinder `i`'s two ends in the world: the barrel's joint frame origin and the rod
    /// origin, the axis, and the rod's velocity along it relative to the barrel.
    fn ends(&self, i: usize) -> Result<CylinderEnds, TwinError> {
        let c = &self.model.cylinders[i];
        let b = self.body(c.barrel)?;
        let barrel_pose = b.position();
        let origin = barrel_pose * pose32(&c.origin_on_barrel);
        let axis = origin.rotation * v32(&c.axis_on_barrel);
        let r = self.body(c.rod)?;
        let end = r.position().translation;
        let rate = (r.velocity_at_point(end) - b.velocity_at_point(origin.translation)).dot(axis);
        Ok(CylinderEnds {
            base: origin.translation,
            end,
            axis,
            rate,
        })
    }

    /// Node-to-node length and rate of cylinder `i` (model order).
    pub fn cylinder_length(&self, i: usize) -> Result<CylinderReading, TwinError> {
        if let Some(arm) = &self.reduced {
            return Ok(CylinderReading {
                length_m: arm.q_m[i],
                rate_m_per_s: arm.v_m_per_s[i],
            });
        }
        let e = self.ends(i)?;
        Ok(CylinderReading {
            length_m: e.length_m(),
            rate_m_per_s: e.rate as f64,
        })
    }

    /// Command every valve towards `code` now.
    pub fn command(&mut self, code: &Code) {
        let now = self.time_s;
        let p = self.model.params;
        for (spec, c) in self.model.cylinders.iter().zip(&mut self.cylinders) {
            let bits = actuator_bits(code.state(spec.module));
            c.command(
                &p,
                if bits[spec.leg] {
                    ValveState::Extend
                } else {
                    ValveState::Retract
                },
                now,
            );
        }
    }

    /// Advance one rigid-body step: the chambers over the step at the current piston
    /// positions, then the bodies under the pressure and viscous forces with each
    /// cylinder's dry friction bounding its axial motor.
    pub fn step(&mut self) -> Result<(), TwinError> {
        let model = Arc::clone(&self.model);
        let dt = model.settings.dt_s;
        let sub = model.settings.pneumatic_substeps;
        let p = model.params;
        if let Some(arm) = &mut self.reduced {
            let (cylinders, time_s) = (&mut self.cylinders, self.time_s);
            arm.step(
                &model,
                dt,
                model.settings.solver_iterations,
                |i, x, rate| {
                    let flow = &model.cylinders[i].flow;
                    cylinders[i].load_for_step(&p, flow, x, rate, dt, sub, time_s)
                },
            )?;
            self.time_s += dt;
            return Ok(());
        }
        for h in &self.bodies {
            if let Some(b) = self.world.bodies.get_mut(*h) {
                b.reset_forces(false);
            }
        }
        for (i, spec) in model.cylinders.iter().enumerate() {
            let e = self.ends(i)?;
            let rate = e.rate as f64;
            let x = e.length_m() - spec.retracted_m;
            let (axial_force_n, bound_n) =
                self.cylinders[i].load_for_step(&p, &spec.flow, x, rate, dt, sub, self.time_s);
            drive_cylinder(
                &mut self.world,
                self.axial_joints[i],
                [self.bodies[spec.barrel], self.bodies[spec.rod]],
                &e,
                axial_force_n,
                bound_n,
            );
        }
        self.world.step();
        self.time_s += dt;
        Ok(())
    }

    /// Give the arm colliders (barrels and rods as capsules from their URDF collision
    /// cylinders, plates as discs) that touch only the obstacles, and add the obstacles as
    /// fixed cuboids. Arm colliders carry no mass (the URDF inertials stay the masses).
    pub fn add_obstacles(
        &mut self,
        obstacles: &[crate::collision::ObstacleShape],
    ) -> Result<(), TwinError> {
        let scene = Arc::new(ContactScene::new(&self.model, obstacles));
        self.scene = Some(Arc::clone(&scene));
        if let Some(arm) = &mut self.reduced {
            arm.set_obstacles(scene);
            return Ok(());
        }
        let arm = InteractionGroups::new(Group::GROUP_1, Group::GROUP_2, InteractionTestMode::And);
        let walls =
            InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And);
        for (link, handle) in self.model.links.iter().zip(&self.bodies) {
            if link.fixed {
                continue;
            }
            for (origin, radius, length) in &link.collision {
                let shape = if link.name.ends_with("_top") {
                    ColliderBuilder::cylinder(0.5 * *length as Real, *radius as Real)
                        .rotation(Vector::new(std::f64::consts::FRAC_PI_2 as Real, 0.0, 0.0))
                } else {
                    ColliderBuilder::capsule_z(
                        (0.5 * length - radius).max(0.0) as Real,
                        *radius as Real,
                    )
                };
                let collider = shape
                    .translation(v32(origin))
                    .density(0.0)
                    .collision_groups(arm)
                    .build();
                self.world
                    .colliders
                    .insert_with_parent(collider, *handle, &mut self.world.bodies);
            }
        }
        for o in obstacles {
            let collider = ColliderBuilder::cuboid(
                o.half_extents_m.x as Real,
                o.half_extents_m.y as Real,
                o.half_extents_m.z as Real,
            )
            .position(pose32(&o.pose))
            .collision_groups(walls)
            .build();
            self.world.colliders.insert(collider);
        }
        Ok(())
    }

    /// Has the world any obstacles?
    pub fn has_obstacles(&self) -> bool {
        self.scene.as_ref().is_some_and(|s| s.has_obstacles())
    }

    /// Contact points between the arm and obstacles now, and the deepest penetration:
    /// parry's contact manifolds of the arm's colliders at the links' current poses,
    /// the same for both engines, each point closer than [`TOUCH_M`] counted. (Rapier's
    /// own manifolds are not read: with its contact recycling their distances are those
    /// of when the contact was made, and an arm resting on a wall reported none.)
    pub fn obstacle_contacts(&self) -> ObstacleContacts {
        let mut out = ObstacleContacts {
            points: 0,
            max_penetration_m: 0.0,
        };
        let Some(scene) = &self.scene else {
            return out;
        };
        let poses: Vec<Isometry3<f64>> = match &self.reduced {
            Some(arm) => arm.poses().to_vec(),
            None => (0..self.model.links.len())
                .map(|l| self.pose_of(l).unwrap_or_else(|_| Isometry3::identity()))
                .collect(),
        };
        let mut points = Vec::new();
        scene.contacts(&poses, TOUCH_M, &mut points);
        for c in points.iter().filter(|c| c.distance_m < TOUCH_M) {
            out.points += 1;
            out.max_penetration_m = out.max_penetration_m.max(-c.distance_m);
        }
        out
    }

    /// The rigid body of a link.
    pub fn body_handle(&self, name: &str) -> Option<RigidBodyHandle> {
        let i = self.model.links.iter().position(|l| l.name == name)?;
        self.bodies.get(i).copied()
    }

    /// World pose of a link.
    pub fn link_pose(&self, name: &str) -> Option<Isometry3<f64>> {
        if let Some(arm) = &self.reduced {
            let i = self.model.links.iter().position(|l| l.name == name)?;
            return Some(arm.poses()[i]);
        }
        self.body_handle(name)
            .and_then(|h| self.world.bodies.get(h))
            .map(|b| pose64(b.position()))
    }

    /// Top frames of every module in the base frame.
    pub fn module_frames(&self) -> Result<Vec<Isometry3<f64>>, TwinError> {
        self.model.tops.iter().map(|&t| self.pose_of(t)).collect()
    }

    /// Every leg's base and top joint in the world frame: barrel origin and rod end.
    pub fn leg_segments(&self) -> Result<Vec<LegSegment>, TwinError> {
        if let Some(arm) = &self.reduced {
            let p = arm.poses();
            return Ok(self
                .model
                .cylinders
                .iter()
                .map(|c| LegSegment {
                    base_m: (p[c.barrel] * c.origin_on_barrel).translation.vector,
                    top_m: p[c.rod].translation.vector,
                })
                .collect());
        }
        (0..self.model.cylinders.len())
            .map(|i| {
                let e = self.ends(i)?;
                Ok(LegSegment {
                    base_m: v64(e.base),
                    top_m: v64(e.end),
                })
            })
            .collect()
    }

    /// Largest distance between the two anchors of any loop closure, m.
    pub fn closure_drift_m(&self) -> Result<f64, TwinError> {
        let mut worst = 0.0_f64;
        for (a, pa, b, pb) in &self.model.closures {
            let wa = self.pose_of(*a)? * nalgebra::Point3::from(*pa);
            let wb = self.pose_of(*b)? * nalgebra::Point3::from(*pb);
            worst = worst.max((wa - wb).norm());
        }
        Ok(worst)
    }

    /// The end frame's distance and angle from forward kinematics of `code`.
    pub fn tip_error(&self, code: &Code) -> Result<FrameError, TwinError> {
        let fk = self.model.chain.tip(code);
        let &top = self
            .model
            .tops
            .last()
            .ok_or_else(|| TwinError::MissingLink("m1_top".into()))?;
        let t = self.pose_of(top)?;
        Ok(FrameError {
            distance_m: fk.position_distance_m(&t),
            angle_rad: fk.angle_to_rad(&t),
        })
    }
}
