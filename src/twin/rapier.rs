//! The rapier3d engine: the arm as a rapier world built from the [`TwinModel`]. Every
//! link is a rigid body with the URDF inertial, every tree joint an impulse joint
//! (rapier's advice for closed loops; no multibodies), every `<drake:ball_constraint>` a
//! spherical impulse joint, floating joints free. The arm's colliders (the model's one
//! list) are added only with obstacles and touch nothing else, so there are no contacts
//! inside a module; no sleeping; gravity along -z. This is the edge where poses become
//! rapier's f32 glam types (f64 with the `f64-physics` feature).
//!
//! Each pneumatic cylinder drives its prismatic joint with the force its chamber
//! pressures deliver (`pneumatic`), applied as an equal and opposite pair on barrel and
//! rod along the joint axis; its dry friction is the force bound of a velocity motor on
//! that joint, and the stroke ends are the joint's limits.
//!
//! Why a second engine: rapier is the user's choice of physics engine and the
//! cross-check of the reduced engine; it converges to the same model as its substeps
//! grow (`docs/twin-fidelity.md`).

use std::sync::Arc;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
#[cfg(not(feature = "f64-physics"))]
use rapier3d::{math::Real, prelude::*};
#[cfg(feature = "f64-physics")]
use rapier3d_f64::{math::Real, prelude::*};

use super::contacts::ContactScene;
use super::engine::{ArmEngine, CylinderReading, Loads};
use super::model::{ColliderShape, TwinError, TwinModel};
use super::pneumatic::{CylinderParams, CylinderState, axial_load};
use super::settings::TwinSettings;
use crate::collision::ObstacleShape;
use crate::kinematics::Code;

/// The arm in a rapier world.
pub(super) struct RapierArm {
    world: PhysicsWorld,
    /// Rigid body of each model link.
    bodies: Vec<RigidBodyHandle>,
    /// The joint along each cylinder's axis, whose velocity motor is the seal's dry
    /// friction.
    axial_joints: Vec<ImpulseJointHandle>,
    /// World pose of every body after the last step, in f64.
    poses: Vec<Isometry3<f64>>,
}

impl std::fmt::Debug for RapierArm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RapierArm({} bodies)", self.bodies.len())
    }
}

/// A copy of the state that steps on independently (the solver's workspaces start
/// afresh; the joints keep their warm-start impulses).
impl Clone for RapierArm {
    fn clone(&self) -> Self {
        let w = &self.world;
        Self {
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
            poses: self.poses.clone(),
        }
    }
}

impl RapierArm {
    /// The world with the arm assembled in `code`, at rest.
    pub(super) fn new(model: &TwinModel, code: &Code) -> Result<Self, TwinError> {
        let settings = model.settings();
        let mut world = physics_world(
            settings,
            Vector::new(0.0, 0.0, -settings.gravity_m_per_s2 as Real),
        );
        let poses = model.link_poses(code)?;
        let bodies: Vec<RigidBodyHandle> = model
            .links()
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
        let mut axial = vec![None; model.cylinders().len()];
        for j in model.joints() {
            let locked = match j.kind {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    JointAxesMask::LOCKED_REVOLUTE_AXES
                }
                urdf_rs::JointType::Prismatic => JointAxesMask::LOCKED_PRISMATIC_AXES,
                urdf_rs::JointType::Fixed => JointAxesMask::LOCKED_FIXED_AXES,
                _ => continue,
            };
            let cylinder = model.cylinders().iter().position(|c| c.joint == j.name);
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
        for (a, pa, b, pb) in model.closures() {
            let joint = SphericalJointBuilder::new()
                .local_anchor1(v32(pa))
                .local_anchor2(v32(pb))
                .contacts_enabled(false);
            world
                .impulse_joints
                .insert(bodies[*a], bodies[*b], joint.build(), true);
        }
        let axial_joints = (0..model.cylinders().len())
            .map(|i| {
                axial[i].ok_or_else(|| {
                    TwinError::Joint(model.cylinders()[i].joint.clone(), "missing".into())
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        apply_mass_properties(&mut world);
        let mut arm = Self {
            world,
            bodies,
            axial_joints,
            poses,
        };
        arm.read_poses();
        Ok(arm)
    }

    /// Refresh the f64 poses from the bodies.
    fn read_poses(&mut self) {
        for (pose, h) in self.poses.iter_mut().zip(&self.bodies) {
            if let Some(b) = self.world.bodies.get(*h) {
                *pose = pose64(b.position());
            }
        }
    }

    /// A body, which the arm always has (its handles are its own).
    fn body(&self, link: usize) -> &RigidBody {
        &self.world.bodies[self.bodies[link]]
    }

    /// Cylinder `i`'s two ends in the world: the barrel's joint frame origin and the rod
    /// origin, the axis, and the rod's velocity along it relative to the barrel.
    fn ends(&self, model: &TwinModel, i: usize) -> CylinderEnds {
        let c = &model.cylinders()[i];
        let b = self.body(c.barrel);
        let barrel_pose = b.position();
        let origin = barrel_pose * pose32(&c.origin_on_barrel);
        let axis = origin.rotation * v32(&c.axis_on_barrel);
        let r = self.body(c.rod);
        let end = r.position().translation;
        let rate = (r.velocity_at_point(end) - b.velocity_at_point(origin.translation)).dot(axis);
        CylinderEnds {
            base: origin.translation,
            end,
            axis,
            rate,
        }
    }
}

impl ArmEngine for RapierArm {
    fn name(&self) -> &'static str {
        "rapier"
    }

    fn poses(&self) -> &[Isometry3<f64>] {
        &self.poses
    }

    fn reading(&self, model: &TwinModel, i: usize) -> CylinderReading {
        let e = self.ends(model, i);
        CylinderReading {
            length_m: e.length_m(),
            rate_m_per_s: e.rate as f64,
        }
    }

    /// The loads at the current poses, then one world step under the pressure and
    /// viscous forces with each cylinder's dry friction bounding its axial motor.
    fn step(
        &mut self,
        model: &TwinModel,
        dt_s: f64,
        load: &mut Loads<'_>,
    ) -> Result<(), TwinError> {
        let arm = self;
        arm.world.integration_parameters.dt = dt_s as Real;
        for h in &arm.bodies {
            if let Some(b) = arm.world.bodies.get_mut(*h) {
                b.reset_forces(false);
            }
        }
        for (i, spec) in model.cylinders().iter().enumerate() {
            let e = arm.ends(model, i);
            let rate = e.rate as f64;
            let x = e.length_m() - spec.retracted_m;
            let (axial_force_n, bound_n) = load(i, x, rate);
            drive_cylinder(
                &mut arm.world,
                arm.axial_joints[i],
                [arm.bodies[spec.barrel], arm.bodies[spec.rod]],
                &e,
                axial_force_n,
                bound_n,
            );
        }
        arm.world.step();
        arm.read_poses();
        Ok(())
    }

    /// The arm's colliders (massless, touching only the obstacles) and the obstacles as
    /// fixed cuboids.
    fn add_obstacles(
        &mut self,
        model: &TwinModel,
        _scene: &Arc<ContactScene>,
        obstacles: &[ObstacleShape],
    ) {
        let arm = self;
        let groups =
            InteractionGroups::new(Group::GROUP_1, Group::GROUP_2, InteractionTestMode::And);
        let walls =
            InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And);
        for c in model.colliders() {
            let shape = match c.shape {
                ColliderShape::Disc {
                    radius_m,
                    thickness_m,
                } => ColliderBuilder::cylinder(0.5 * thickness_m as Real, radius_m as Real),
                ColliderShape::Capsule { radius_m, length_m } => ColliderBuilder::capsule_z(
                    (0.5 * length_m - radius_m).max(0.0) as Real,
                    radius_m as Real,
                ),
            };
            let collider = shape
                .position(pose32(&c.local))
                .density(0.0)
                .collision_groups(groups)
                .build();
            arm.world.colliders.insert_with_parent(
                collider,
                arm.bodies[c.link],
                &mut arm.world.bodies,
            );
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
            arm.world.colliders.insert(collider);
        }
    }

    fn boxed_clone(&self) -> Box<dyn ArmEngine> {
        Box::new(self.clone())
    }
}

fn v32(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as Real, v.y as Real, v.z as Real)
}

fn v64(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

/// A pose in rapier's types: the crate's one f64 -> f32 pose conversion
/// (`collision::exact::pose_f32`, which parry's queries use too), or a plain copy in an
/// `f64-physics` build.
#[cfg(not(feature = "f64-physics"))]
fn pose32(iso: &Isometry3<f64>) -> Pose {
    crate::collision::exact::pose_f32(iso)
}

#[cfg(feature = "f64-physics")]
fn pose32(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        v32(&iso.translation.vector),
        Rotation::from_xyzw(q.i, q.j, q.k, q.w).normalize(),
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

#[cfg(test)]
mod tests {
    use super::super::engine::ArmEngine;
    use super::super::settings::{Engine, TwinSettings};

    #[test]
    fn a_released_platform_falls_freely() {
        let model = super::super::model::prototype(TwinSettings::of(Engine::Rapier));
        let mut arm = super::RapierArm::new(&model, &"888".parse().unwrap()).unwrap();
        let top = model.link_index("m3_top").unwrap();
        let handle = arm.bodies[top];
        arm.world
            .impulse_joints
            .remove_joints_attached_to_rigid_body(handle);
        let z0 = arm.poses()[top].translation.vector.z;
        for _ in 0..300 {
            arm.step(&model, 1e-3, &mut |_, _, _| (0.0, 0.0)).unwrap();
        }
        let (dt, g) = (0.3, 9.81);
        let drop = z0 - arm.poses()[top].translation.vector.z;
        assert!(
            (drop / (0.5 * g * dt * dt) - 1.0).abs() < 0.01,
            "dropped {drop} m"
        );
        // Kinetic energy gained equals potential energy lost (per unit mass).
        let v = arm.world.bodies[handle].linvel().length() as f64;
        assert!((0.5 * v * v / (g * drop) - 1.0).abs() < 0.01, "v {v}");
    }
}
