//! The reduced engine's dynamics in O(n): an articulated-body recursion over the chain of
//! closed-loop modules, with each module's closure embedded, and the seal friction and
//! stroke ends solved exactly by an active set on the same recursion.
//!
//! Why: the dense formulation (`twin::reduced`, still the engine with obstacle contacts
//! and the check of this one) builds the 3 n x 3 n mass matrix from every link's full
//! Jacobian, factors and inverts it and sweeps the impulses over its inverse: about
//! n^2.2 in practice, 1.3 ms per 1 ms step at 20 modules. A serial chain needs none of it.
//!
//! The formulation. Spatial vectors are in world coordinates about the world origin
//! (twist = angular velocity, velocity of the point at the origin), so a rigid
//! attachment is the identity and a module's bodies move as
//! `V_b = V_base + B_b q'_k`, with `V_base` the twist of the plate below and `B_b` (6 x 3)
//! the body's twist per length rate of its own module: the closure's implicit
//! derivative (`ModuleRates`) carried through the module's joints. A module is then a
//! three-coordinate "joint" between the plate below and everything above, and the
//! articulated-body algorithm applies unchanged (Featherstone, *Rigid Body Dynamics
//! Algorithms*, ch. 7, with multi-body joint subtrees as in constraint embedding, Jain
//! 2011): from the tip down, each module's bodies and the articulated inertia above its
//! top plate give `U = sum I_b B_b`, `D = sum B_b^T I_b B_b`, the bias `w` and the
//! articulated inertia and bias passed to the plate below; from the base up, the
//! module's accelerations `D^-1 (u - U^T a_base)` and its plate's acceleration. Gravity
//! is the base's upward acceleration. The velocity products are `v x* I v` per body and
//! `B_b' q'_k`, the change of `B_b` over the last substep (the dense engine differences
//! its Jacobians the same way).
//!
//! The impulses. Over a substep each coordinate is slipping (its friction impulse known:
//! `-+ h F` against its motion), sticking (its rate known: zero) or on a stroke end (its
//! rate known: the one that reaches the end). With every coordinate's mode fixed, the
//! step is a hybrid-dynamics problem (known forces on some coordinates, known
//! accelerations on the others), solved by the same two passes with the prescribed
//! coordinates eliminated from each module's `D`. The solution's rates and impulses show
//! which modes are wrong (a sticking impulse beyond the friction bound, a slipping
//! coordinate whose rate changed sign, a rate past an end); they are switched and the
//! step solved again, warm-started from the last substep's modes. A consistent set of
//! modes is the exact solution of the box-constrained impulse problem the dense engine
//! solves by Gauss-Seidel (the impulse problem is strictly convex: one solution).

use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3, Vector6};

use super::model::{Rule, TwinModel};
use super::reduced::ModuleRates;

pub(super) type Matrix6x3 = SMatrix<f64, 6, 3>;

/// Solves per substep, beyond 8 per coordinate, before the dense solve takes over
/// (counted in `Recursion::fallbacks`).
const MAX_MODE_ROUNDS: usize = 40;

/// A free rate within this of its side's breakpoint is on it, m/s.
const RATE_TOLERANCE_M_PER_S: f64 = 1e-12;

/// A held coordinate is released when its impulse passes what it can take by more than
/// this (or 1e-12 of the friction bound), N s.
const IMPULSE_TOLERANCE_N_S: f64 = 1e-14;

/// How one coordinate enters a substep's impulse problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Mode {
    /// Moving out: the friction impulse is `-h F`.
    SlipUp,
    /// Moving in: `+h F`.
    SlipDown,
    /// Held by friction: rate zero.
    Stick,
    /// On the retracted end: the rate that reaches it.
    AtLo,
    /// On the extended end.
    AtHi,
}

/// One module's bodies (inertial links: link, mass, centre of mass in the link,
/// principal moments) and its top plate.
#[derive(Debug, Clone)]
struct ModuleBodies {
    bodies: Vec<(usize, f64, Vector3<f64>, Vector3<f64>)>,
    top: usize,
}

/// One module's terms of the recursion.
#[derive(Debug, Clone, Copy, Default)]
struct Terms {
    /// Sums over the module's own bodies: inertia, `I B`, `B^T I B`, `B^T beta`, `beta`
    /// (beta = each body's bias force `I c + v x* I v`).
    m0: Matrix6<f64>,
    u0: Matrix6x3,
    d0: Matrix3<f64>,
    w0: Vector3<f64>,
    beta0: Vector6<f64>,
    /// The top plate's twist per length rate and its bias acceleration.
    s: Matrix6x3,
    c_top: Vector6<f64>,
    /// With the articulated body above: `U`, `D`, `w`.
    u: Matrix6x3,
    d: Matrix3<f64>,
    w: Vector3<f64>,
    /// The free coordinates' `U` (prescribed columns zero), `D^-1` (prescribed rows and
    /// columns the identity), `u`, and the prescribed accelerations.
    u_free: Matrix6x3,
    d_inv: Matrix3<f64>,
    u_vec: Vector3<f64>,
    accel_p: Vector3<f64>,
}

/// The recursion's state and buffers.
#[derive(Debug, Clone)]
pub(super) struct Recursion {
    modules: Vec<ModuleBodies>,
    /// Per link: twist per own-module length rate, its value at the last substep, and
    /// the link's twist.
    b: Vec<Matrix6x3>,
    b_prev: Vec<Matrix6x3>,
    twist: Vec<Vector6<f64>>,
    has_prev: bool,
    terms: Vec<Terms>,
    /// Each coordinate's mode in the last substep (the next starts from it).
    modes: Vec<Mode>,
    /// The active-set iterate, m/s.
    iterate: Vec<f64>,
    /// The solved rates, m/s, and each coordinate's impulse, N s.
    pub(super) v_next: Vec<f64>,
    impulse_n_s: Vec<f64>,
    /// Substeps whose modes did not settle within `MAX_MODE_ROUNDS` (solved densely).
    pub(super) fallbacks: usize,
    /// Solves over all substeps (one per round of modes).
    pub(super) rounds: usize,
}

impl Recursion {
    pub(super) fn new(model: &TwinModel) -> Self {
        let n = model.chain().module_count();
        let tree = model.tree();
        let modules = (0..n)
            .map(|k| ModuleBodies {
                bodies: tree
                    .inertials
                    .iter()
                    .filter(|(l, ..)| tree.link_module[*l] == Some(k))
                    .copied()
                    .collect(),
                top: model.tops()[k],
            })
            .collect();
        let links = model.link_count();
        Self {
            modules,
            b: vec![Matrix6x3::zeros(); links],
            b_prev: vec![Matrix6x3::zeros(); links],
            twist: vec![Vector6::zeros(); links],
            has_prev: false,
            terms: vec![Terms::default(); n],
            modes: vec![Mode::Stick; 3 * n],
            iterate: Vec::with_capacity(3 * n),
            v_next: vec![0.0; 3 * n],
            impulse_n_s: vec![0.0; 3 * n],
            fallbacks: 0,
            rounds: 0,
        }
    }

    /// The axial force each cylinder must exert (N, + extends) to hold the arm at rest
    /// in its current state (`poses`, `rates`) under `gravity_m_per_s2`: inverse
    /// statics by the same two passes, every coordinate held at zero rate.
    pub(super) fn holding_forces_n(
        &mut self,
        model: &TwinModel,
        poses: &[nalgebra::Isometry3<f64>],
        rates: &[ModuleRates],
        gravity_m_per_s2: f64,
    ) -> Vec<f64> {
        let dof = self.modes.len();
        let zero = vec![0.0; dof];
        // No velocity products at rest, and none carried into the next substep.
        self.restart();
        self.kinematics(model, poses, rates, &zero, 1.0);
        self.restart();
        self.modes.fill(Mode::Stick);
        let ends = vec![[f64::NEG_INFINITY, f64::INFINITY]; dof];
        self.pass(gravity_m_per_s2, &zero, &zero, &zero, &ends, 1.0);
        self.impulse_n_s.clone()
    }

    /// Forget the last substep's twists (their change is the velocity products): the
    /// next substep follows a jump of the state.
    pub(super) fn restart(&mut self) {
        self.has_prev = false;
    }

    /// Every link's twist per length rate and twist, and each module's sums over its
    /// bodies, at the state (`poses`, rates `v`), with the velocity products of a
    /// substep of `h_s`.
    pub(super) fn kinematics(
        &mut self,
        model: &TwinModel,
        poses: &[nalgebra::Isometry3<f64>],
        rates: &[ModuleRates],
        v: &[f64],
        h_s: f64,
    ) {
        let tree = model.tree();
        for &(ji, rule) in &tree.rules {
            let joint = &model.joints()[ji];
            let (p, c) = (joint.parent, joint.child);
            let module = tree.link_module[c];
            let same = module.is_some() && tree.link_module[p] == module;
            let mut rel = Matrix6x3::zeros();
            match rule {
                Rule::Top(k) => {
                    let r = poses[p].rotation.to_rotation_matrix();
                    let w = r.matrix() * rates[k].omega;
                    let vel = r.matrix() * rates[k].velocity;
                    let origin = poses[c].translation.vector;
                    let o = vel + origin.cross_matrix() * w;
                    rel.fixed_view_mut::<3, 3>(0, 0).copy_from(&w);
                    rel.fixed_view_mut::<3, 3>(3, 0).copy_from(&o);
                }
                Rule::Angle(k, i) => {
                    let frame = poses[p] * joint.origin;
                    let axis = frame.rotation * joint.axis.normalize();
                    let moment = frame.translation.vector.cross(&axis);
                    for col in 0..3 {
                        let rate = -rates[k].phi[(i, col)];
                        for row in 0..3 {
                            rel[(row, col)] = axis[row] * rate;
                            rel[(row + 3, col)] = moment[row] * rate;
                        }
                    }
                }
                Rule::Length(_, i) => {
                    let axis = (poses[p] * joint.origin).rotation * joint.axis;
                    for row in 0..3 {
                        rel[(row + 3, i)] = axis[row];
                    }
                }
                Rule::Zero => {}
            }
            let qd = module.map_or_else(Vector3::zeros, |k| {
                Vector3::new(v[3 * k], v[3 * k + 1], v[3 * k + 2])
            });
            let base = if same { self.b[p] } else { Matrix6x3::zeros() };
            self.b[c] = base + rel;
            self.twist[c] = self.twist[p] + rel * qd;
        }
        let bias = self.has_prev;
        for (k, module) in self.modules.iter().enumerate() {
            let qd = Vector3::new(v[3 * k], v[3 * k + 1], v[3 * k + 2]);
            let mut t = Terms::default();
            // The module's inertia about the origin, summed as mass, first moment and
            // rotational inertia about the origin, and built once.
            let (mut mass, mut first, mut j_origin) = (0.0, Vector3::zeros(), Matrix3::zeros());
            for &(link, m, com, principal) in &module.bodies {
                let pose = poses[link];
                let rot = pose.rotation.to_rotation_matrix();
                let r = rot.matrix();
                let body = Body {
                    m,
                    c: (pose * nalgebra::Point3::from(com)).coords,
                    ic: r * Matrix3::from_diagonal(&principal) * r.transpose(),
                };
                let b = &self.b[link];
                let vb = self.twist[link];
                let mut beta = cross_force(&vb, &body.momentum(&vb));
                if bias {
                    beta += body.momentum(&((b - self.b_prev[link]) * qd / h_s));
                }
                let ib = body.momentum3(b);
                mass += m;
                first += m * body.c;
                j_origin += body.ic
                    + m * (Matrix3::identity() * body.c.norm_squared()
                        - body.c * body.c.transpose());
                t.u0 += ib;
                t.d0 += b.transpose() * ib;
                t.w0 += b.transpose() * beta;
                t.beta0 += beta;
            }
            t.m0 = origin_inertia(mass, &first, &j_origin);
            t.s = self.b[module.top];
            t.c_top = if bias {
                (t.s - self.b_prev[module.top]) * qd / h_s
            } else {
                Vector6::zeros()
            };
            self.terms[k] = t;
        }
        std::mem::swap(&mut self.b, &mut self.b_prev);
        // (b_prev now holds this substep's; b is rewritten whole by the next call.)
        self.has_prev = true;
    }

    /// The substep's rates into `v_next`: axial forces `force_n` (N), friction bounds
    /// `friction_n` (N), each coordinate's rates that reach its two ends `ends`
    /// (m/s). False when the modes did not settle (the caller then solves densely).
    pub(super) fn solve(
        &mut self,
        gravity_m_per_s2: f64,
        v: &[f64],
        ends: &[[f64; 2]],
        force_n: &[f64],
        friction_n: &[f64],
        h_s: f64,
    ) -> bool {
        // A primal active-set method on the substep's impulse problem written in the
        // rates, min 1/2 |v - v_free|_M^2 + sum h F_i |v_i| over the stroke box: every
        // coordinate is either held at a breakpoint (an end or zero: the "prescribed"
        // modes) or free on one side of zero (a slip mode). The iterate stays feasible;
        // a solve with the modes fixed gives the minimiser of the current piece, and the
        // iterate moves towards it until a free coordinate meets a breakpoint (which then
        // holds it) or reaches it, when held coordinates whose impulses ask to leave are
        // released. The objective falls at every move, so no set of modes repeats.
        let dof = v.len();
        let mut x = std::mem::take(&mut self.iterate);
        x.clear();
        for i in 0..dof {
            let [lo, hi] = ends[i];
            let mode = feasible_mode(self.modes[i], lo, hi);
            self.modes[i] = mode;
            x.push(match target_rate(mode, ends[i]) {
                Some(rate) => rate,
                None => {
                    let [a, b] = side_interval(mode, lo, hi);
                    v[i].clamp(a, b)
                }
            });
        }
        let mut single = false;
        let limit = MAX_MODE_ROUNDS + 8 * dof;
        let mut settled = false;
        for _ in 0..limit {
            self.rounds += 1;
            self.pass(gravity_m_per_s2, v, force_n, friction_n, ends, h_s);
            // The longest move towards the piece's minimiser that keeps every free
            // coordinate on its side.
            let mut t = 1.0_f64;
            for i in 0..dof {
                if target_rate(self.modes[i], ends[i]).is_some() {
                    continue;
                }
                let [a, b] = side_interval(self.modes[i], ends[i][0], ends[i][1]);
                let (xi, yi) = (x[i], self.v_next[i]);
                if yi > b + RATE_TOLERANCE_M_PER_S {
                    t = t.min((b - xi) / (yi - xi));
                } else if yi < a - RATE_TOLERANCE_M_PER_S {
                    t = t.min((a - xi) / (yi - xi));
                }
            }
            let t = t.max(0.0);
            if t < 1.0 {
                for i in 0..dof {
                    if target_rate(self.modes[i], ends[i]).is_some() {
                        continue;
                    }
                    let [lo, hi] = ends[i];
                    let [a, b] = side_interval(self.modes[i], lo, hi);
                    let moved = x[i] + t * (self.v_next[i] - x[i]);
                    let yi = self.v_next[i];
                    if yi > b + RATE_TOLERANCE_M_PER_S && moved >= b - RATE_TOLERANCE_M_PER_S {
                        self.modes[i] = breakpoint_mode(b, lo, hi);
                        x[i] = b;
                    } else if yi < a - RATE_TOLERANCE_M_PER_S && moved <= a + RATE_TOLERANCE_M_PER_S
                    {
                        self.modes[i] = breakpoint_mode(a, lo, hi);
                        x[i] = a;
                    } else {
                        x[i] = moved.clamp(a, b);
                    }
                }
                if t == 0.0 {
                    single = true;
                }
                continue;
            }
            x.copy_from_slice(&self.v_next);
            // At the piece's minimiser: release the held coordinates whose impulses ask
            // to leave their breakpoint (all at once, or the worst one after a move of
            // zero length).
            let mut worst: Option<(usize, f64, Mode)> = None;
            let mut released = false;
            for i in 0..dof {
                let bound = h_s * friction_n[i];
                let Some((excess, into)) =
                    release(self.modes[i], self.impulse_n_s[i], bound, ends[i])
                else {
                    continue;
                };
                if single {
                    if worst.is_none_or(|(_, e, _)| excess > e) {
                        worst = Some((i, excess, into));
                    }
                } else {
                    self.modes[i] = into;
                    released = true;
                }
            }
            if let Some((i, _, into)) = worst {
                self.modes[i] = into;
                released = true;
            }
            if !released {
                settled = true;
                break;
            }
        }
        self.v_next.copy_from_slice(&x);
        self.iterate = x;
        if !settled {
            self.fallbacks += 1;
        }
        settled
    }

    /// One solve with the modes as they are: the rates into `v_next` and each
    /// coordinate's impulse (friction and stroke end, N s) into `impulse_n_s`.
    fn pass(
        &mut self,
        gravity_m_per_s2: f64,
        v: &[f64],
        force_n: &[f64],
        friction_n: &[f64],
        ends: &[[f64; 2]],
        h_s: f64,
    ) {
        let n = self.terms.len();
        // From the tip down: the articulated inertia and bias above each module.
        let mut ia = Matrix6::<f64>::zeros();
        let mut pa = Vector6::<f64>::zeros();
        for k in (0..n).rev() {
            let t = &mut self.terms[k];
            let ias = ia * t.s;
            let m = t.m0 + ia;
            t.u = t.u0 + ias;
            t.d = t.d0 + t.s.transpose() * ias;
            let p_top = pa + ia * t.c_top;
            t.w = t.w0 + t.s.transpose() * p_top;
            let mut accel_p = Vector3::zeros();
            let mut tau = Vector3::zeros();
            let mut prescribed = [false; 3];
            for j in 0..3 {
                let i = 3 * k + j;
                match target_rate(self.modes[i], ends[i]) {
                    Some(rate) => {
                        accel_p[j] = (rate - v[i]) / h_s;
                        prescribed[j] = true;
                    }
                    None => tau[j] = force_n[i] + friction_sign(self.modes[i]) * friction_n[i],
                }
            }
            let beta = t.beta0 + p_top + t.u * accel_p;
            let w = t.w + t.d * accel_p;
            let mut d_free = t.d;
            let mut u_free = t.u;
            let mut u_vec = Vector3::zeros();
            for j in 0..3 {
                if prescribed[j] {
                    d_free.row_mut(j).fill(0.0);
                    d_free.column_mut(j).fill(0.0);
                    d_free[(j, j)] = 1.0;
                    u_free.column_mut(j).fill(0.0);
                } else {
                    u_vec[j] = tau[j] - w[j];
                }
            }
            t.d_inv = d_free.try_inverse().unwrap_or_else(Matrix3::zeros);
            t.u_free = u_free;
            t.u_vec = u_vec;
            t.accel_p = accel_p;
            let gain = u_free * t.d_inv;
            ia = m - gain * u_free.transpose();
            pa = beta + gain * u_vec;
        }
        // From the base up: each module's accelerations and its plate's.
        let mut a = Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, gravity_m_per_s2);
        for (k, t) in self.terms.iter().enumerate() {
            let accel = t.d_inv * (t.u_vec - t.u_free.transpose() * a) + t.accel_p;
            let tau = t.u.transpose() * a + t.d * accel + t.w;
            for j in 0..3 {
                let i = 3 * k + j;
                self.v_next[i] = v[i] + h_s * accel[j];
                self.impulse_n_s[i] = h_s * (tau[j] - force_n[i]);
            }
            a += t.s * accel + t.c_top;
        }
    }
}

/// A rigid body's mass `m`, centre `c` and rotational inertia `ic` about its centre
/// (world axes): its spatial momentum about the world origin for a twist (angular, linear
/// velocity at the origin) without forming the 6 x 6 inertia (a third of the work: the
/// recursion's hottest loop).
struct Body {
    m: f64,
    c: Vector3<f64>,
    ic: Matrix3<f64>,
}

impl Body {
    /// `I V`: linear momentum `h = m (v + w x c)`, angular `Ic w + c x h`.
    fn momentum(&self, twist: &Vector6<f64>) -> Vector6<f64> {
        let w = Vector3::new(twist[0], twist[1], twist[2]);
        let v = Vector3::new(twist[3], twist[4], twist[5]);
        let h = self.m * (v + w.cross(&self.c));
        let l = self.ic * w + self.c.cross(&h);
        Vector6::new(l.x, l.y, l.z, h.x, h.y, h.z)
    }

    /// `I B`, column by column.
    fn momentum3(&self, b: &Matrix6x3) -> Matrix6x3 {
        let mut out = Matrix6x3::zeros();
        for col in 0..3 {
            out.set_column(col, &self.momentum(&b.column(col).into_owned()));
        }
        out
    }
}

/// Spatial inertia about the world origin of bodies of total mass `m`, first moment
/// `first` (sum of m c) and rotational inertia `j` about the origin (world axes).
fn origin_inertia(m: f64, first: &Vector3<f64>, j: &Matrix3<f64>) -> Matrix6<f64> {
    let mcx = first.cross_matrix();
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(j);
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&mcx);
    out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-mcx));
    out.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(Matrix3::identity() * m));
    out
}

/// Spatial inertia about the world origin of a body of mass `m`, centre `c` and
/// rotational inertia `ic` about its centre: the textbook form [`Body`] and
/// [`origin_inertia`] are checked against.
#[cfg(test)]
fn spatial_inertia(m: f64, c: &Vector3<f64>, ic: &Matrix3<f64>) -> Matrix6<f64> {
    let cx = c.cross_matrix();
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(ic - m * cx * cx));
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(m * cx));
    out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-m * cx));
    out.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(Matrix3::identity() * m));
    out
}

/// The spatial cross product of a twist with a force, `v x* f`.
fn cross_force(v: &Vector6<f64>, f: &Vector6<f64>) -> Vector6<f64> {
    let w = v.fixed_rows::<3>(0);
    let u = v.fixed_rows::<3>(3);
    let n = f.fixed_rows::<3>(0);
    let lin = f.fixed_rows::<3>(3);
    let top = w.cross(&n) + u.cross(&lin);
    let bottom = w.cross(&lin);
    Vector6::new(top.x, top.y, top.z, bottom.x, bottom.y, bottom.z)
}

/// A mode the rates `[lo, hi]` that reach the ends allow: a slip on a side with room,
/// zero only between the ends.
fn feasible_mode(mode: Mode, lo: f64, hi: f64) -> Mode {
    match mode {
        Mode::Stick if lo > 0.0 => Mode::AtLo,
        Mode::Stick if hi < 0.0 => Mode::AtHi,
        Mode::SlipUp if hi < 0.0 => Mode::SlipDown,
        Mode::SlipDown if lo > 0.0 => Mode::SlipUp,
        other => other,
    }
}

/// The rates a slip mode's side spans: `[max(lo, 0), hi]` moving out, `[lo, min(hi, 0)]`
/// moving in.
fn side_interval(mode: Mode, lo: f64, hi: f64) -> [f64; 2] {
    match mode {
        Mode::SlipUp => [lo.max(0.0), hi],
        _ => [lo, hi.min(0.0)],
    }
}

/// The prescribed mode of a breakpoint `rate` (an end, or zero between them).
fn breakpoint_mode(rate: f64, lo: f64, hi: f64) -> Mode {
    if rate == lo {
        Mode::AtLo
    } else if rate == hi {
        Mode::AtHi
    } else {
        Mode::Stick
    }
}

/// Whether a held coordinate's impulse `lambda` (N s) asks it to leave its breakpoint,
/// by how much beyond what the breakpoint can give, and into which slip. The
/// optimality of the impulse problem per coordinate: `lambda` in `-bound d|v| - N(v)`,
/// N the normal cone of `[lo, hi]`.
fn release(mode: Mode, lambda: f64, bound: f64, [lo, hi]: [f64; 2]) -> Option<(f64, Mode)> {
    let tolerance = IMPULSE_TOLERANCE_N_S.max(1e-12 * bound);
    match mode {
        Mode::Stick => {
            if lambda > bound + tolerance {
                Some((lambda - bound, Mode::SlipDown))
            } else if lambda < -bound - tolerance {
                Some((-bound - lambda, Mode::SlipUp))
            } else {
                None
            }
        }
        Mode::AtLo => {
            // Moving in onto the end, friction gives +bound; moving out (a piston past
            // the end pushed back), -bound; the cap any push beyond.
            let (least, into) = if lo < 0.0 {
                (bound, Mode::SlipDown)
            } else {
                (-bound, Mode::SlipUp)
            };
            (lambda < least - tolerance && (into == Mode::SlipUp || lo < hi.min(0.0)))
                .then_some((least - lambda, into))
        }
        Mode::AtHi => {
            let (most, into) = if hi > 0.0 {
                (-bound, Mode::SlipUp)
            } else {
                (bound, Mode::SlipDown)
            };
            (lambda > most + tolerance).then_some((lambda - most, into))
        }
        Mode::SlipUp | Mode::SlipDown => None,
    }
}

/// The rate a prescribed mode holds, m/s.
fn target_rate(mode: Mode, [to_lo, to_hi]: [f64; 2]) -> Option<f64> {
    match mode {
        Mode::Stick => Some(0.0),
        Mode::AtLo => Some(to_lo),
        Mode::AtHi => Some(to_hi),
        Mode::SlipUp | Mode::SlipDown => None,
    }
}

/// The friction force of a slipping mode per unit of the bound.
fn friction_sign(mode: Mode) -> f64 {
    match mode {
        Mode::SlipUp => -1.0,
        Mode::SlipDown => 1.0,
        _ => 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two bodies off the origin, tilted and spinning: the momentum without the 6 x 6
    /// and the summed origin inertia are the textbook spatial inertia's, to rounding.
    #[test]
    fn momentum_and_summed_inertia_are_the_spatial_inertias() {
        let rot = nalgebra::Rotation3::from_euler_angles(0.3, -0.7, 1.1);
        let bodies = [
            Body {
                m: 0.37,
                c: Vector3::new(0.12, -0.4, 0.9),
                ic: rot.matrix()
                    * Matrix3::from_diagonal(&Vector3::new(2e-3, 5e-4, 3e-3))
                    * rot.matrix().transpose(),
            },
            Body {
                m: 1.9,
                c: Vector3::new(-0.5, 0.25, 1.4),
                ic: Matrix3::from_diagonal(&Vector3::new(1e-2, 2e-2, 4e-3)),
            },
        ];
        let twist = Vector6::new(0.4, -1.3, 2.2, 0.05, 0.7, -0.9);
        let (mut m, mut first, mut j) = (0.0, Vector3::zeros(), Matrix3::zeros());
        let mut textbook = Matrix6::zeros();
        for b in &bodies {
            let i_s = spatial_inertia(b.m, &b.c, &b.ic);
            let diff = (b.momentum(&twist) - i_s * twist).norm();
            assert!(diff < 1e-14, "momentum off by {diff}");
            let cols = Matrix6x3::from_columns(&[twist, 2.0 * twist, -twist]);
            assert!((b.momentum3(&cols) - i_s * cols).norm() < 1e-13);
            textbook += i_s;
            m += b.m;
            first += b.m * b.c;
            j += b.ic + b.m * (Matrix3::identity() * b.c.norm_squared() - b.c * b.c.transpose());
        }
        let summed = origin_inertia(m, &first, &j);
        assert!((summed - textbook).norm() < 1e-14, "{summed} vs {textbook}");
        // Not a vacuous check: the two bodies' inertia is far from either body's.
        assert!((summed - spatial_inertia(bodies[0].m, &bodies[0].c, &bodies[0].ic)).norm() > 1.0);
    }
}
