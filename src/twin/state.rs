//! A running twin: one state of a [`TwinModel`] (MuJoCo's `mjData` beside its
//! `mjModel`). It holds the clock, the chamber and valve state of every cylinder, the
//! obstacles' contact scene and the arm's state in the engine the model's settings name,
//! chosen once in [`Twin::new`]; everything it reports (module frames, cylinder lengths,
//! legs, closure drift, contacts) is read from the engine's link poses and cylinder
//! readings through the one seam (`twin::engine`), so both engines report alike.
//!
//! States are created from a shared model as often as needed, cloned, and stepped
//! independently, so twins run in parallel.

use std::sync::Arc;

use nalgebra::{Isometry3, Vector3};

use super::contacts::{ContactScene, TOUCH_M};
use super::engine::{ArmEngine, CylinderReading};
use super::model::{TwinError, TwinModel};
use super::pneumatic::{CylinderState, ValveState, loads_for_step};
use super::rapier::RapierArm;
use super::reduced::ReducedArm;
use super::settings::Engine;
use crate::kinematics::{Code, Pose as _, actuator_bits};

/// A chamber pressure above this multiple of the supply (absolute) means the
/// pneumatic step has diverged: the supply and the cushions' compression stay far below.
pub const PRESSURE_LIMIT: f64 = 20.0;

/// A running twin: one state of a [`TwinModel`].
pub struct Twin {
    model: Arc<TwinModel>,
    engine: Box<dyn ArmEngine>,
    /// Chamber and valve state of each model cylinder.
    cylinders: Vec<CylinderState>,
    time_s: f64,
    /// The obstacles and the arm's colliders as parry shapes, once the twin has
    /// obstacles: what both engines report contacts from.
    scene: Option<Arc<ContactScene>>,
}

impl std::fmt::Debug for Twin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Twin({} engine, {} cylinders, t = {} s)",
            self.engine.name(),
            self.cylinders.len(),
            self.time_s
        )
    }
}

impl Clone for Twin {
    fn clone(&self) -> Self {
        Self {
            model: Arc::clone(&self.model),
            engine: self.engine.boxed_clone(),
            cylinders: self.cylinders.clone(),
            time_s: self.time_s,
            scene: self.scene.clone(),
        }
    }
}

/// Contacts between the arm and the obstacles at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleContacts {
    /// Contact points closer than [`TOUCH_M`].
    pub points: usize,
    /// Deepest penetration, m (0 without contact).
    pub max_penetration_m: f64,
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

/// The valve position that holds or drives cylinder `leg` of `module` to `code`.
fn valve_for(code: &Code, module: usize, leg: usize) -> ValveState {
    if actuator_bits(code.state(module))[leg] {
        ValveState::Extend
    } else {
        ValveState::Retract
    }
}

impl Twin {
    /// A new state of `model`: the arm assembled in `code` in the engine its settings
    /// name, valves holding it there, at time 0.
    pub fn new(model: Arc<TwinModel>, code: &Code) -> Result<Self, TwinError> {
        let cylinders = model
            .cylinders()
            .iter()
            .map(|c| CylinderState::at_rest(model.params(), valve_for(code, c.module, c.leg)))
            .collect();
        let engine: Box<dyn ArmEngine> = match model.settings().engine {
            Engine::Reduced => Box::new(ReducedArm::new(&model, code)?),
            Engine::Rapier => Box::new(RapierArm::new(&model, code)?),
        };
        Ok(Self {
            model,
            engine,
            cylinders,
            time_s: 0.0,
            scene: None,
        })
    }

    /// The model this state runs.
    pub fn model(&self) -> &Arc<TwinModel> {
        &self.model
    }

    /// The settings the state steps with.
    pub fn settings(&self) -> &super::settings::TwinSettings {
        self.model.settings()
    }

    /// Simulated time since the state was created, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The chamber and valve state of every cylinder (model order).
    pub fn cylinder_states(&self) -> &[CylinderState] {
        &self.cylinders
    }

    /// Node-to-node length and rate of cylinder `i` (model order).
    pub fn cylinder_length(&self, i: usize) -> CylinderReading {
        self.engine.reading(&self.model, i)
    }

    /// Command every valve towards `code` now.
    pub fn command(&mut self, code: &Code) {
        let now = self.time_s;
        let p = *self.model.params();
        for (spec, c) in self.model.cylinders().iter().zip(&mut self.cylinders) {
            c.command(&p, valve_for(code, spec.module, spec.leg), now);
        }
    }

    /// Command cylinder `i`'s valve (model order) towards its state in `code` now, the
    /// others as they are (a valve schedule switches them one by one).
    pub fn command_cylinder(&mut self, i: usize, code: &Code) {
        let now = self.time_s;
        let p = *self.model.params();
        let spec = &self.model.cylinders()[i];
        self.cylinders[i].command(&p, valve_for(code, spec.module, spec.leg), now);
    }

    /// Advance one rigid-body step: the chambers over the step at the current piston
    /// positions, then the arm under the pressure and viscous forces with each
    /// cylinder's dry friction bounding its motion. A step whose result is not finite, or
    /// leaves a chamber beyond [`PRESSURE_LIMIT`] times the supply, ends the run with
    /// [`TwinError::Diverged`] naming the cause (the state is then not to be stepped on).
    pub fn step(&mut self) -> Result<(), TwinError> {
        let model = Arc::clone(&self.model);
        let settings = *model.settings();
        // The loads are held over each engine step: a light, stiff arm (a small one)
        // takes the millisecond in parts (1 for the prototype).
        let parts = model.coupling_substeps();
        let (dt, sub) = (
            settings.dt_s / parts as f64,
            settings.pneumatic_substeps.div_ceil(parts),
        );
        let p = *model.params();
        let flows: Vec<_> = model.cylinders().iter().map(|c| &c.flow).collect();
        let (mut x_m, mut rates, mut loads) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..parts {
            // Every cylinder's load from the engine's readings (what it would pass to a
            // load closure), computed together (`loads_for_step`).
            x_m.clear();
            rates.clear();
            for (i, spec) in model.cylinders().iter().enumerate() {
                let r = self.engine.reading(&model, i);
                x_m.push(r.length_m - spec.retracted_m);
                rates.push(r.rate_m_per_s);
            }
            loads_for_step(
                &mut self.cylinders,
                &p,
                &flows,
                &x_m,
                &rates,
                dt,
                sub,
                self.time_s,
                &mut loads,
            );
            let stepped = self.engine.step(&model, dt, &mut |i, _x, _rate| loads[i]);
            // An engine does not know the clock: its divergence is dated here.
            if let Err(TwinError::Diverged { cause, .. }) = stepped {
                return Err(self.diverged(dt, cause));
            }
            stepped?;
            self.check(dt)?;
            self.time_s += dt;
        }
        Ok(())
    }

    /// The divergence of this state's engine over the coming `dt_s`, for `cause`.
    fn diverged(&self, dt_s: f64, cause: String) -> TwinError {
        TwinError::Diverged {
            engine: self.engine.name(),
            time_s: self.time_s + dt_s,
            cause,
        }
    }

    /// Refuse a state that has diverged over the last `dt_s`.
    fn check(&self, dt_s: f64) -> Result<(), TwinError> {
        let model = &self.model;
        let p = model.params();
        let diverged = |cause: String| self.diverged(dt_s, cause);
        // A chamber beyond any pressure the supply and the cushions can make: the
        // pneumatic step is unstable for these parameters (a dead volume far too small
        // for the bore, say), and nothing after it would mean anything.
        let limit_pa = PRESSURE_LIMIT * p.supply_pa();
        for (spec, c) in model.cylinders().iter().zip(&self.cylinders) {
            for (chamber, pa) in [("cap", c.p_cap_pa), ("rod", c.p_rod_pa)] {
                if !(pa.is_finite() && pa > 0.0 && pa <= limit_pa) {
                    return Err(diverged(format!(
                        "cylinder m{}c{}'s {chamber} chamber at {pa:.3e} Pa, beyond {PRESSURE_LIMIT} x the supply: the pneumatic step is unstable with these cylinder parameters (raise the dead volumes or pneumatic_substeps)",
                        spec.module + 1,
                        spec.leg + 1
                    )));
                }
            }
        }
        if let Some(link) = self
            .engine
            .poses()
            .iter()
            .position(|pose| !pose.translation.vector.iter().all(|v| v.is_finite()))
        {
            return Err(diverged(format!("link {link}'s position is not finite")));
        }
        Ok(())
    }

    /// Give the arm colliders (the model's list: barrels and rods as capsules, plates as
    /// discs) that touch only the obstacles, and the obstacles as fixed cuboids. The arm's
    /// colliders carry no mass (the URDF inertials stay the masses).
    pub fn add_obstacles(&mut self, obstacles: &[crate::collision::ObstacleShape]) {
        let scene = Arc::new(ContactScene::new(&self.model, obstacles));
        self.engine.add_obstacles(&self.model, &scene, obstacles);
        self.scene = Some(scene);
    }

    /// Has the twin any obstacles?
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
        let mut points = Vec::new();
        scene.contacts(self.engine.poses(), TOUCH_M, &mut points);
        for c in points.iter().filter(|c| c.distance_m < TOUCH_M) {
            out.points += 1;
            out.max_penetration_m = out.max_penetration_m.max(-c.distance_m);
        }
        out
    }

    /// World poses of every link, in the model's link order.
    pub fn link_poses(&self) -> &[Isometry3<f64>] {
        self.engine.poses()
    }

    /// World pose of a link.
    pub fn link_pose(&self, name: &str) -> Option<Isometry3<f64>> {
        self.model.link_index(name).map(|i| self.engine.poses()[i])
    }

    /// Top frames of every module in the base frame.
    pub fn module_frames(&self) -> Vec<Isometry3<f64>> {
        let poses = self.engine.poses();
        self.model.tops().iter().map(|&t| poses[t]).collect()
    }

    /// The end frame (the last module's top frame) in the base frame.
    pub fn tip(&self) -> Isometry3<f64> {
        self.model
            .tops()
            .last()
            .map_or_else(Isometry3::identity, |&t| self.engine.poses()[t])
    }

    /// Every leg's base and top joint in the world frame: barrel origin and rod end.
    pub fn leg_segments(&self) -> Vec<LegSegment> {
        let p = self.engine.poses();
        self.model
            .cylinders()
            .iter()
            .map(|c| LegSegment {
                base_m: (p[c.barrel] * c.origin_on_barrel).translation.vector,
                top_m: p[c.rod].translation.vector,
            })
            .collect()
    }

    /// Largest distance between the two anchors of any loop closure, m.
    pub fn closure_drift_m(&self) -> f64 {
        let p = self.engine.poses();
        let mut worst = 0.0_f64;
        for (a, pa, b, pb) in self.model.closures() {
            let wa = p[*a] * nalgebra::Point3::from(*pa);
            let wb = p[*b] * nalgebra::Point3::from(*pb);
            worst = worst.max((wa - wb).norm());
        }
        worst
    }

    /// The end frame's distance and angle from forward kinematics of `code`.
    pub fn tip_error(&self, code: &Code) -> FrameError {
        let fk = self.model.chain().tip(code);
        let t = self.tip();
        FrameError {
            distance_m: fk.position_distance_m(&t),
            angle_rad: fk.angle_to_rad(&t),
        }
    }
}
