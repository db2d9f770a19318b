//! The default engine (`ArmEngine` for the twin): the arm in reduced coordinates, the same
//! bodies, inertials, joints, cylinders, chambers and seal friction as the rapier engine
//! (`twin::rapier`) reads from the one `TwinModel`, but with the 3 n cylinder lengths as the
//! only coordinates. Each 3-RPS module is exactly constrained (its three
//! lengths fix its pose), so every link's pose is a function of the lengths, found by
//! the module's closed-loop Newton solve; the closures then hold exactly, with no
//! constraint drift and no joint compliance for a solver to converge.
//!
//! Why: the maximal-coordinate rapier model solves 7 n bodies and about 43 n constraint
//! rows by projected Gauss-Seidel 32 times per millisecond (550 us per 1 ms step of the
//! prototype, 3 ms at 20 modules); here a step costs 6 us plus 3 us per module.
//!
//! Two formulations of the same dynamics. Every substep without obstacle contacts runs
//! the O(n) recursion of `twin::recursive` (an articulated-body algorithm over the
//! chain of modules, the impulses by an exact active-set method). With contacts, and as
//! its check, the dense formulation here: Lagrange's equations in the lengths q,
//! M(q) q'' = Q, with
//! M = sum over links of m J_v^T J_v + J_w^T I_w J_w, J_v and J_w the Jacobians of each
//! link's centre of mass and rotation (propagated down the tree from each module's
//! implicit derivative of its closure; a test holds them to central differences of the
//! assembly), and Q the cylinders' axial forces (an axial pair on barrel and rod does work
//! F dq on its own length), gravity, and the velocity-product terms J^T (m a_b, I a_b +
//! w x I w), where a_b = J' q' is each link's acceleration at q'' = 0 (J' the change of
//! the Jacobians over the last substep). The step is
//! semi-implicit Euler; the seal's dry friction and the stroke ends are impulses on each
//! coordinate, bounded as rapier's friction motor and stroke limits are (static or
//! Coulomb friction from the chamber pressures; a stop never passed), found by projected
//! Gauss-Seidel on the 3 n x 3 n inverse mass matrix until they change by less than
//! 1e-12 N s (or 1e-13 of the largest impulse). A test holds the two formulations to
//! within half of what the 1 ms step itself costs.
//!
//! Obstacle contacts (`twin::contacts`) are rows of the same impulse problem. What no
//! motion can resolve is not forced: a contact row the coordinates cannot move is
//! dropped, a deep penetration (an obstacle placed over a link) is only kept from
//! deepening, and the stroke ends win over contacts, so the lengths never leave their
//! strokes and every module always assembles.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Matrix3xX, Vector3};

use std::sync::Arc;

use super::contacts::{ContactScene, impulse_rows, sub_cross, sweep_contacts};
use super::engine::{ArmEngine, CylinderReading, Loads};
use super::model::{Assembly, Rule, TwinError, TwinModel, assemble};
use super::recursive::Recursion;
use crate::collision::ObstacleShape;
use crate::kinematics::{Code, Module};

/// Central-difference step of the Jacobians, m.
#[cfg(test)]
const JACOBIAN_STEP_M: f64 = 1e-6;
/// The impulse solve stops when no impulse changed by more than this, N s.
const IMPULSE_TOLERANCE_N_S: f64 = 1e-12;
/// Or when no impulse changed by more than this fraction of the largest one.
const RELATIVE_TOLERANCE: f64 = 1e-13;
/// And after this many sweeps in any case.
const MAX_SWEEPS: usize = 200;

/// The reduced-coordinate state of the arm: lengths and rates, and the last assemblies.
#[derive(Debug, Clone)]
pub(super) struct ReducedArm {
    /// Node-to-node lengths (m) and rates (m/s), module-major, leg-minor.
    q_m: Vec<f64>,
    v_m_per_s: Vec<f64>,
    /// Each coordinate's stroke `[retracted, extended]`, m: the model's (a test opens it
    /// to let a piston pass its ends).
    stroke_m: Vec<[f64; 2]>,
    assemblies: Vec<Assembly>,
    /// World poses of every link at `q_m`.
    poses: Vec<Isometry3<f64>>,
    /// Each module's rates at the current state (the recursion's and the dense
    /// Jacobians' first factor, and the Newton solves' predictor).
    rates: Vec<ModuleRates>,
    /// The O(n) dynamics (every substep without obstacle contacts).
    recursion: Recursion,
    /// The dense dynamics' buffers, allocated on first use (contacts, a fallback, the
    /// tests): 3 n x 3 n and 3 x 3 n per link.
    work: Workspace,
    /// Whether the last substep was solved densely (its Jacobians then give the next
    /// dense substep's velocity products).
    last_dense: bool,
    /// Tests: solve every substep densely.
    #[cfg(test)]
    force_dense: bool,
    /// The last substep's impulse on each coordinate, N s (the next one starts from it).
    impulses_n_s: Vec<f64>,
    /// Obstacles and the arm's colliders, when the twin has obstacles.
    scene: Option<Arc<ContactScene>>,
    /// This step's axial forces and friction bounds per coordinate, N.
    axial_n: Vec<f64>,
    friction_n: Vec<f64>,
}

/// The dense dynamics' buffers.
#[derive(Debug, Clone, Default)]
struct Workspace {
    allocated: bool,
    /// Per link: linear (centre of mass) and angular Jacobian, 3 x N each.
    jv: Vec<Matrix3xX<f64>>,
    jw: Vec<Matrix3xX<f64>>,
    /// Per link: Jacobian of the link frame's origin, 3 x N.
    jo: Vec<Matrix3xX<f64>>,
    /// Each module's rates at the current state (the Jacobians' first factor, and the
    /// Newton solves' predictor).
    rates: Vec<ModuleRates>,
    /// The last substep's centre-of-mass and angular Jacobians, and whether there was one.
    previous_jv: Vec<Matrix3xX<f64>>,
    previous_jw: Vec<Matrix3xX<f64>>,
    has_previous: bool,
    /// Scratch Jacobians, 3 x N.
    tmp_w: Matrix3xX<f64>,
    tmp_o: Matrix3xX<f64>,
    /// Scratch: I J_w column by column.
    tmp_iw: Vec<Vector3<f64>>,
    mass: DMatrix<f64>,
    force: DVector<f64>,
}

impl ReducedArm {
    /// The arm assembled at `code`, at rest.
    pub(super) fn new(model: &TwinModel, code: &Code) -> Result<Self, TwinError> {
        let n = model.chain().module_count();
        let mut q = Vec::with_capacity(3 * n);
        for (k, m) in model.chain().modules.iter().enumerate() {
            q.extend(m.state_lengths_m(code.state(k)));
        }
        let links = model.link_count();
        let dof = 3 * n;
        let mut arm = Self {
            rates: Vec::with_capacity(n),
            recursion: Recursion::new(model),
            last_dense: false,
            #[cfg(test)]
            force_dense: false,
            stroke_m: model
                .cylinders()
                .iter()
                .map(|c| [c.retracted_m, c.retracted_m + model.params().stroke_m])
                .collect(),
            v_m_per_s: vec![0.0; dof],
            assemblies: Vec::with_capacity(n),
            poses: vec![Isometry3::identity(); links],
            work: Workspace::default(),
            q_m: q,
            impulses_n_s: Vec::new(),
            scene: None,
            axial_n: Vec::with_capacity(dof),
            friction_n: Vec::with_capacity(dof),
        };
        for k in 0..n {
            let a = assemble(model, k, arm.lengths(k), [std::f64::consts::FRAC_PI_2; 3])?;
            arm.assemblies.push(a);
        }
        let mut poses = std::mem::take(&mut arm.poses);
        model.pose_links(&arm.assemblies, 0, &mut poses);
        arm.poses = poses;
        Ok(arm)
    }

    /// Allocate the dense dynamics' buffers if they are not yet.
    fn ensure_dense(&mut self, model: &TwinModel) {
        if self.work.allocated {
            return;
        }
        let dof = self.q_m.len();
        let links = model.link_count();
        self.work = Workspace {
            allocated: true,
            jv: vec![Matrix3xX::zeros(dof); links],
            jw: vec![Matrix3xX::zeros(dof); links],
            jo: vec![Matrix3xX::zeros(dof); links],
            rates: Vec::new(),
            previous_jv: vec![Matrix3xX::zeros(dof); links],
            previous_jw: vec![Matrix3xX::zeros(dof); links],
            has_previous: false,
            tmp_w: Matrix3xX::zeros(dof),
            tmp_o: Matrix3xX::zeros(dof),
            tmp_iw: Vec::with_capacity(dof),
            mass: DMatrix::zeros(dof, dof),
            force: DVector::zeros(dof),
        };
    }

    /// The axial force each cylinder must exert to hold the arm at rest as it stands
    /// (N, + extends, model order).
    pub(super) fn holding_forces_n(&mut self, model: &TwinModel) -> Vec<f64> {
        self.refresh_rates(model);
        let g = model.settings().gravity_m_per_s2;
        self.recursion
            .holding_forces_n(model, &self.poses, &self.rates, g)
    }

    /// Each coordinate's effective mass at rest as the arm stands, kg: 1 / (M^-1)_ii, the
    /// mass a force on that cylinder alone accelerates (the others free).
    pub(super) fn effective_masses_kg(&mut self, model: &TwinModel) -> Result<Vec<f64>, TwinError> {
        self.ensure_dense(model);
        self.refresh_rates(model);
        self.dynamics(model, None)?;
        let Some(chol) = self.work.mass.clone().cholesky() else {
            return Err(TwinError::MassMatrix(self.q_m.clone()));
        };
        let w = chol.inverse();
        Ok((0..self.q_m.len()).map(|i| 1.0 / w[(i, i)]).collect())
    }

    /// Each module's rates at the current assemblies, into `rates`.
    fn refresh_rates(&mut self, model: &TwinModel) {
        self.rates.clear();
        self.rates.extend(
            self.assemblies
                .iter()
                .enumerate()
                .map(|(k, a)| module_rates(model, k, a)),
        );
    }

    fn lengths(&self, k: usize) -> [f64; 3] {
        [self.q_m[3 * k], self.q_m[3 * k + 1], self.q_m[3 * k + 2]]
    }

    /// Advance by `dt_s` in `substeps` equal substeps. `load(i, x_m, rate_m_per_s)` gives
    /// cylinder i's axial force (N, + extends) and its dry friction's bound (N) for the
    /// step at piston position `x_m` from retracted and the rate; both stay constant over
    /// the step, and every piston stays within its stroke.
    fn advance(
        &mut self,
        model: &TwinModel,
        dt_s: f64,
        substeps: usize,
        load: &mut Loads<'_>,
    ) -> Result<(), TwinError> {
        let mut force_n = std::mem::take(&mut self.axial_n);
        let mut friction_n = std::mem::take(&mut self.friction_n);
        force_n.clear();
        friction_n.clear();
        for (i, spec) in model.cylinders().iter().enumerate() {
            let (f, b) = load(i, self.q_m[i] - spec.retracted_m, self.v_m_per_s[i]);
            force_n.push(f);
            friction_n.push(b);
        }
        let h = dt_s / substeps as f64;
        let mut result = Ok(());
        for _ in 0..substeps {
            result = self.substep(model, h, &force_n, &friction_n);
            if result.is_err() {
                break;
            }
        }
        self.axial_n = force_n;
        self.friction_n = friction_n;
        result
    }

    fn substep(
        &mut self,
        model: &TwinModel,
        h: f64,
        force_n: &[f64],
        friction_n: &[f64],
    ) -> Result<(), TwinError> {
        #[cfg(test)]
        let dense = self.scene.is_some() || self.force_dense;
        #[cfg(not(test))]
        let dense = self.scene.is_some();
        let v = if dense {
            self.dense_rates(model, h, force_n, friction_n)?
        } else {
            self.refresh_rates(model);
            if self.last_dense {
                self.recursion.restart();
            }
            self.recursion
                .kinematics(model, &self.poses, &self.rates, &self.v_m_per_s, h);
            let ends: Vec<[f64; 2]> = (0..self.q_m.len())
                .map(|i| {
                    let [lo, hi] = self.stroke_m[i];
                    [(lo - self.q_m[i]) / h, (hi - self.q_m[i]) / h]
                })
                .collect();
            let settled = self.recursion.solve(
                model.settings().gravity_m_per_s2,
                &self.v_m_per_s,
                &ends,
                force_n,
                friction_n,
                h,
            );
            if settled {
                self.last_dense = false;
                self.recursion.v_next.clone()
            } else {
                self.dense_rates(model, h, force_n, friction_n)?
            }
        };
        self.integrate(model, h, v)
    }

    /// The substep's rates by the dense formulation: the mass matrix, its inverse and the
    /// impulses by projected Gauss-Seidel over it (with obstacle contacts as rows).
    fn dense_rates(
        &mut self,
        model: &TwinModel,
        h: f64,
        force_n: &[f64],
        friction_n: &[f64],
    ) -> Result<Vec<f64>, TwinError> {
        self.ensure_dense(model);
        if !self.last_dense {
            self.work.has_previous = false;
        }
        self.last_dense = true;
        let dof = self.q_m.len();
        self.dynamics(model, Some(h))?;
        self.rates.clone_from(&self.work.rates);
        let Workspace { mass, force, .. } = &mut self.work;
        for i in 0..dof {
            force[i] += force_n[i];
        }
        let Some(chol) = mass.clone().cholesky() else {
            return Err(TwinError::MassMatrix(self.q_m.clone()));
        };
        let w = chol.inverse();
        let accel = chol.solve(force);
        let mut v: Vec<f64> = (0..dof).map(|i| self.v_m_per_s[i] + h * accel[i]).collect();
        // One impulse per coordinate: the seal's friction and the stroke ends together.
        // Warm start from the last substep's impulses.
        let mut lambda = std::mem::take(&mut self.impulses_n_s);
        lambda.resize(dof, 0.0);
        // W is symmetric and column-major: column i is a contiguous slice.
        let columns: Vec<&[f64]> = w.as_slice().chunks_exact(dof).collect();
        for i in 0..dof {
            for (vj, wji) in v.iter_mut().zip(columns[i]) {
                *vj += wji * lambda[i];
            }
        }
        let rows = match &self.scene {
            Some(scene) => impulse_rows(scene, &self.poses, &self.work.jo, &self.work.jw, &w, h),
            None => Vec::new(),
        };
        let mut contact_n_s = vec![0.0; 3 * rows.len()];
        for _ in 0..MAX_SWEEPS {
            let mut change = 0.0_f64;
            for i in 0..dof {
                let wii = columns[i][i];
                let others = v[i] - wii * lambda[i];
                let [lo, hi] = self.stroke_m[i];
                let new = coordinate_impulse(
                    others,
                    wii,
                    h * friction_n[i],
                    [(lo - self.q_m[i]) / h, (hi - self.q_m[i]) / h],
                );
                let d = new - lambda[i];
                if d != 0.0 {
                    lambda[i] = new;
                    for (vj, wji) in v.iter_mut().zip(columns[i]) {
                        *vj += wji * d;
                    }
                    change = change.max(d.abs());
                }
            }
            change = change.max(sweep_contacts(&rows, &mut contact_n_s, &mut v));
            // Converged to the tolerance, or to the last places of the impulses (an arm
            // of tonnes carries impulses of kN s, whose 1e-12 is below their precision).
            let largest = lambda.iter().fold(0.0_f64, |m, l| m.max(l.abs()));
            if change <= IMPULSE_TOLERANCE_N_S.max(RELATIVE_TOLERANCE * largest) {
                break;
            }
        }
        // The stroke ends hold whatever the contacts ask: where an obstacle presses a
        // piston past an end cap (an obstacle around a link that cannot move, say), the
        // cap wins and the penetration stays, reported as a contact. Without contacts the
        // sweeps already meet the ends to their tolerance.
        if !rows.is_empty() {
            for (i, vi) in v.iter_mut().enumerate() {
                let [lo, hi] = self.stroke_m[i];
                *vi = vi.clamp((lo - self.q_m[i]) / h, (hi - self.q_m[i]) / h);
            }
        }
        self.impulses_n_s = lambda;
        Ok(v)
    }

    /// Move the lengths by a substep of `h` at the rates `v` and re-assemble every module.
    fn integrate(&mut self, model: &TwinModel, h: f64, v: Vec<f64>) -> Result<(), TwinError> {
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(TwinError::Diverged {
                engine: "reduced",
                time_s: f64::NAN,
                cause: format!("coordinate {i}'s rate is not finite"),
            });
        }
        for (q, v) in self.q_m.iter_mut().zip(&v) {
            *q += h * v;
        }
        self.v_m_per_s = v;
        let n = self.assemblies.len();
        for k in 0..n {
            let l = self.lengths(k);
            let start = predict(&self.assemblies[k], self.rates.get(k), l);
            // Newton from the prediction, else from the last angles, else from the
            // vertical legs every configuration is assembled from.
            let last = self.assemblies[k].phi;
            self.assemblies[k] = assemble(model, k, l, start)
                .or_else(|_| assemble(model, k, l, last))
                .or_else(|_| assemble(model, k, l, [std::f64::consts::FRAC_PI_2; 3]))?;
        }
        let mut poses = std::mem::take(&mut self.poses);
        model.pose_links(&self.assemblies, 0, &mut poses);
        self.poses = poses;
        Ok(())
    }

    /// Kinetic and potential energy of the arm now, J (the potential from z = 0 under
    /// the model's gravity).
    #[cfg(test)]
    fn energy_j(&mut self, model: &TwinModel) -> Result<(f64, f64), TwinError> {
        self.ensure_dense(model);
        self.dynamics(model, None)?;
        let v = DVector::from_column_slice(&self.v_m_per_s);
        let kinetic = 0.5 * v.dot(&(&self.work.mass * &v));
        let potential = model
            .tree()
            .inertials
            .iter()
            .map(|&(link, m, com, _)| {
                m * model.settings().gravity_m_per_s2
                    * (self.poses[link] * nalgebra::Point3::from(com)).z
            })
            .sum();
        Ok((kinetic, potential))
    }

    /// The same Jacobians by central differences of the assembly, one module
    /// re-assembled at a time (the check of [`Self::jacobians`]).
    #[cfg(test)]
    fn jacobians_fd(&self, model: &TwinModel, work: &mut Workspace) -> Result<(), TwinError> {
        let dof = self.q_m.len();
        let mut trial = self.assemblies.clone();
        let (mut plus, mut minus) = (self.poses.clone(), self.poses.clone());
        for c in 0..dof {
            let k = c / 3;
            plus.copy_from_slice(&self.poses);
            minus.copy_from_slice(&self.poses);
            let mut l = self.lengths(k);
            l[c % 3] += JACOBIAN_STEP_M;
            trial[k] = assemble(model, k, l, self.assemblies[k].phi)?;
            model.pose_links(&trial, k, &mut plus);
            l[c % 3] -= 2.0 * JACOBIAN_STEP_M;
            trial[k] = assemble(model, k, l, self.assemblies[k].phi)?;
            model.pose_links(&trial, k, &mut minus);
            trial[k] = self.assemblies[k];
            for &(link, _, com, _) in &model.tree().inertials {
                if model.tree().link_module[link].is_none_or(|m| m < k) {
                    continue;
                }
                let dp = (plus[link] * nalgebra::Point3::from(com))
                    - (minus[link] * nalgebra::Point3::from(com));
                let dr = (plus[link].rotation * minus[link].rotation.inverse()).scaled_axis();
                for r in 0..3 {
                    work.jv[link][(r, c)] = dp[r] / (2.0 * JACOBIAN_STEP_M);
                    work.jw[link][(r, c)] = dr[r] / (2.0 * JACOBIAN_STEP_M);
                }
            }
        }
        Ok(())
    }

    /// Each link's angular and centre-of-mass Jacobians at the current state, by
    /// velocity propagation down the tree: a module's leg-angle rates follow from its
    /// length rates through the closure's implicit derivative, its plate's twist from
    /// the three joint velocities, each barrel turns about its hinge and each rod slides
    /// along its barrel.
    fn jacobians(&self, model: &TwinModel, work: &mut Workspace) {
        work.rates.clear();
        work.rates.extend(
            self.assemblies
                .iter()
                .enumerate()
                .map(|(k, a)| module_rates(model, k, a)),
        );
        let rates = &work.rates;
        // (No clearing: each link's used columns are written whole below, the others
        // are zero from the start.)
        let tree = model.tree();
        // A link of module k moves with the first 3 (k + 1) coordinates only: the other
        // columns of its Jacobians stay zero and are never touched.
        let used = |link: usize| tree.link_module[link].map_or(0, |k| 9 * (k + 1));
        for &(ji, rule) in &tree.rules {
            let joint = &model.joints()[ji];
            let (p, c) = (joint.parent, joint.child);
            let parent = self.poses[p];
            let arm = self.poses[c].translation.vector - parent.translation.vector;
            let n = used(c);
            let (jw, jo) = (&mut work.tmp_w, &mut work.tmp_o);
            jw.as_mut_slice()[..n].copy_from_slice(&work.jw[p].as_slice()[..n]);
            jo.as_mut_slice()[..n].copy_from_slice(&work.jo[p].as_slice()[..n]);
            sub_cross(
                &mut jo.as_mut_slice()[..n],
                &arm,
                &work.jw[p].as_slice()[..n],
            );
            match rule {
                Rule::Top(k) => {
                    let r = parent.rotation.to_rotation_matrix();
                    let w = r.matrix() * rates[k].omega;
                    let v = r.matrix() * rates[k].velocity;
                    for col in 0..3 {
                        for row in 0..3 {
                            jw[(row, 3 * k + col)] += w[(row, col)];
                            jo[(row, 3 * k + col)] += v[(row, col)];
                        }
                    }
                }
                Rule::Angle(k, i) => {
                    let axis = (parent * joint.origin).rotation * joint.axis.normalize();
                    for col in 0..3 {
                        let rate = -rates[k].phi[(i, col)];
                        for row in 0..3 {
                            jw[(row, 3 * k + col)] += axis[row] * rate;
                        }
                    }
                }
                Rule::Length(k, i) => {
                    let axis = (parent * joint.origin).rotation * joint.axis;
                    for row in 0..3 {
                        jo[(row, 3 * k + i)] += axis[row];
                    }
                }
                Rule::Zero => {}
            }
            work.jw[c].as_mut_slice()[..n].copy_from_slice(&jw.as_slice()[..n]);
            work.jo[c].as_mut_slice()[..n].copy_from_slice(&jo.as_slice()[..n]);
        }
        for &(link, _, com, _) in &tree.inertials {
            let pose = self.poses[link];
            let arm = pose.rotation * com;
            let n = used(link);
            let (jv, jo, jw) = (&mut work.jv[link], &work.jo[link], &work.jw[link]);
            jv.as_mut_slice()[..n].copy_from_slice(&jo.as_slice()[..n]);
            sub_cross(&mut jv.as_mut_slice()[..n], &arm, &jw.as_slice()[..n]);
        }
    }

    /// The mass matrix and the generalized forces of gravity and, when stepping by
    /// `step_s`, the velocity products at the current state, into the workspace.
    fn dynamics(&mut self, model: &TwinModel, step_s: Option<f64>) -> Result<(), TwinError> {
        let mut work = std::mem::take(&mut self.work);
        self.jacobians(model, &mut work);
        // The velocity-product terms: each link's acceleration at q'' = 0 is J' q', and J'
        // is the change of the Jacobians since the last substep over its length (the
        // coordinates moved by exactly h q' then).
        let bias = step_s.filter(|_| work.has_previous);
        let g = Vector3::new(0.0, 0.0, -model.settings().gravity_m_per_s2);
        let dof = self.q_m.len();
        work.mass.as_mut_slice().fill(0.0);
        work.force.as_mut_slice().fill(0.0);
        // Column c of a 3 x N column-major Jacobian.
        let col = |s: &[f64], c: usize| Vector3::new(s[3 * c], s[3 * c + 1], s[3 * c + 2]);
        let v = &self.v_m_per_s;
        let mut iw = std::mem::take(&mut work.tmp_iw);
        for &(link, m, _, principal) in &model.tree().inertials {
            let cols = 3 * (model.tree().link_module[link].unwrap_or(0) + 1);
            let pose = self.poses[link];
            let rot = pose.rotation.to_rotation_matrix();
            let inertia =
                rot.matrix() * Matrix3::from_diagonal(&principal) * rot.matrix().transpose();
            let jv = &work.jv[link].as_slice()[..3 * cols];
            let jw = &work.jw[link].as_slice()[..3 * cols];
            iw.clear();
            iw.extend((0..cols).map(|c| inertia * col(jw, c)));
            // The lower triangle of m Jv^T Jv + Jw^T I Jw (mirrored below).
            let mass = work.mass.as_mut_slice();
            for b in 0..cols {
                let (vb, ib) = (col(jv, b), iw[b]);
                for a in b..cols {
                    mass[b * dof + a] += m * col(jv, a).dot(&vb) + col(jw, a).dot(&ib);
                }
            }
            let mut lin = g * m;
            let mut ang = Vector3::zeros();
            if let Some(h) = bias {
                let (pjv, pjw) = (
                    work.previous_jv[link].as_slice(),
                    work.previous_jw[link].as_slice(),
                );
                let (mut a_b, mut omega, mut alpha_b) =
                    (Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
                for (c, &vc) in v.iter().enumerate().take(cols) {
                    a_b += (col(jv, c) - col(pjv, c)) * vc;
                    omega += col(jw, c) * vc;
                    alpha_b += (col(jw, c) - col(pjw, c)) * vc;
                }
                lin -= a_b * (m / h);
                ang -= inertia * (alpha_b / h) + omega.cross(&(inertia * omega));
            }
            let force = work.force.as_mut_slice();
            for (c, f) in force.iter_mut().enumerate().take(cols) {
                *f += col(jv, c).dot(&lin) + col(jw, c).dot(&ang);
            }
        }
        work.tmp_iw = iw;
        let mass = work.mass.as_mut_slice();
        for b in 0..dof {
            for a in b + 1..dof {
                mass[a * dof + b] = mass[b * dof + a];
            }
        }
        if step_s.is_some() {
            for &(link, ..) in &model.tree().inertials {
                work.previous_jv[link]
                    .as_mut_slice()
                    .copy_from_slice(work.jv[link].as_slice());
                work.previous_jw[link]
                    .as_mut_slice()
                    .copy_from_slice(work.jw[link].as_slice());
            }
            work.has_previous = true;
        }
        self.work = work;
        Ok(())
    }
}

/// The impulse on one coordinate (N s) given its speed without it (`others`, m/s), its
/// inverse mass `w`, the dry friction's impulse bound `friction` and the speeds that
/// reach its two stroke ends within the step: stick if the friction can hold it, else
/// slip against the bound, and never past an end.
fn coordinate_impulse(others: f64, w: f64, friction: f64, [to_lo, to_hi]: [f64; 2]) -> f64 {
    let stick = -others / w;
    let mut lambda = stick.clamp(-friction, friction);
    // A piston at an end is held there by the cap whatever the load.
    if (to_lo >= 0.0 && stick > friction) || (to_hi <= 0.0 && stick < -friction) {
        lambda = stick;
    }
    let v = others + w * lambda;
    if v < to_lo {
        lambda = (to_lo - others) / w;
    } else if v > to_hi {
        lambda = (to_hi - others) / w;
    }
    lambda
}

/// How a module moves with its three length rates, in its base frame.
#[derive(Debug, Clone, Copy)]
pub(super) struct ModuleRates {
    /// Leg-angle rates per length rate: -F_phi^-1 F_l of the closure F(phi, l) = 0.
    pub(super) phi: Matrix3<f64>,
    /// The plate's angular velocity and its origin's velocity per length rate, in the
    /// module's base frame.
    pub(super) omega: Matrix3<f64>,
    pub(super) velocity: Matrix3<f64>,
}

fn module_rates(model: &TwinModel, k: usize, a: &Assembly) -> ModuleRates {
    let m = &model.chain().modules[k];
    let base = m.base_joints();
    let b = m.joints_at(a.lengths_m, a.phi);
    let z = Vector3::z();
    let u: [Vector3<f64>; 3] = [0, 1, 2].map(|i| (b[i] - base[i]) / a.lengths_m[i]);
    let du: [Vector3<f64>; 3] = [0, 1, 2].map(|i| {
        let radial = Vector3::new(base[i].x, base[i].y, 0.0).normalize();
        -a.phi[i].sin() * radial + a.phi[i].cos() * z
    });
    let mut f_phi = Matrix3::zeros();
    let mut f_l = Matrix3::zeros();
    for (row, (i, j)) in [(0usize, 1usize), (1, 2), (2, 0)].into_iter().enumerate() {
        let d = b[i] - b[j];
        f_phi[(row, i)] = 2.0 * d.dot(&(a.lengths_m[i] * du[i]));
        f_phi[(row, j)] = -2.0 * d.dot(&(a.lengths_m[j] * du[j]));
        f_l[(row, i)] = 2.0 * d.dot(&u[i]);
        f_l[(row, j)] = -2.0 * d.dot(&u[j]);
    }
    let phi = -(f_phi.try_inverse().unwrap_or_else(Matrix3::zeros) * f_l);
    // Joint velocities per length rate: dB_i = u_i dl_i + l_i u_i' dphi_i.
    let d: [Matrix3<f64>; 3] = [0, 1, 2].map(|i| {
        let mut di = du[i] * (phi.row(i) * a.lengths_m[i]);
        for r in 0..3 {
            di[(r, i)] += u[i][r];
        }
        di
    });
    let velocity = (d[0] + d[1] + d[2]) / 3.0;
    let centroid = (b[0] + b[1] + b[2]) / 3.0;
    let mut inertia = Matrix3::zeros();
    let mut moment = Matrix3::zeros();
    for i in 0..3 {
        let r = b[i] - centroid;
        inertia += Matrix3::identity() * r.norm_squared() - r * r.transpose();
        moment += r.cross_matrix() * (d[i] - velocity);
    }
    let omega = inertia.try_inverse().unwrap_or_else(Matrix3::zeros) * moment;
    ModuleRates {
        phi,
        omega,
        velocity,
    }
}

/// The leg angles to start Newton from at `lengths_m`: the last ones moved along their
/// rates (one iteration then usually meets the tolerance), or the last ones as they are
/// when no rates are known yet.
fn predict(a: &Assembly, rates: Option<&ModuleRates>, lengths_m: [f64; 3]) -> [f64; 3] {
    let Some(r) = rates else {
        return a.phi;
    };
    let dl = Vector3::from(lengths_m) - Vector3::from(a.lengths_m);
    let dphi = r.phi * dl;
    [0, 1, 2].map(|i| a.phi[i] + dphi[i])
}

impl ArmEngine for ReducedArm {
    fn name(&self) -> &'static str {
        "reduced"
    }

    fn poses(&self) -> &[Isometry3<f64>] {
        &self.poses
    }

    fn reading(&self, _model: &TwinModel, i: usize) -> CylinderReading {
        CylinderReading {
            length_m: self.q_m[i],
            rate_m_per_s: self.v_m_per_s[i],
        }
    }

    fn step(
        &mut self,
        model: &TwinModel,
        dt_s: f64,
        load: &mut Loads<'_>,
    ) -> Result<(), TwinError> {
        self.advance(model, dt_s, model.settings().solver_iterations, load)
    }

    fn add_obstacles(
        &mut self,
        _model: &TwinModel,
        scene: &Arc<ContactScene>,
        _obstacles: &[ObstacleShape],
    ) {
        self.scene = Some(Arc::clone(scene));
    }

    fn boxed_clone(&self) -> Box<dyn ArmEngine> {
        Box::new(self.clone())
    }
}

#[cfg(test)]
#[path = "reduced_tests.rs"]
mod tests;
