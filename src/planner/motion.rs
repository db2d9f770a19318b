//! Motion planning (paper, appendix): precision frames P_1..P_Npf on the trajectory;
//! sub-problem i reaches P_i through sub-sub-problems that allow 2, 2 + ramp,
//! 2 + 2 ramp, ... changeable modules (the end modules) until the distance is within
//! the allowable error. A sub-sub-solver (RFC or GA) proposes each new configuration;
//! every accepted one is a collision-free change from the previous and is commanded.

use std::cell::Cell;

use rand::RngCore;

use super::metrics::{DistanceParts, PlanErrors, plan_errors};
use super::options::{PlannerOptions, ValidOptions};
use super::problem::Problem;
use crate::collision::{ValidityChecker, Verdict};
use crate::kinematics::{Chain, Code, KinematicsError, Module, Pose};

/// What happened, in OMPL's sense.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanStatus {
    /// Every precision frame reached within the allowable error.
    Exact,
    /// A collision-free plan whose best distance to some precision frame exceeds it.
    Approximate,
    /// The start configuration itself collides.
    InvalidStart,
    /// No collision-free change was found at all although the target is farther than
    /// the allowable error.
    Infeasible,
}

impl std::fmt::Display for PlanStatus {
    /// The name the JSON files use.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            PlanStatus::Exact => "exact",
            PlanStatus::Approximate => "approximate",
            PlanStatus::InvalidStart => "invalid_start",
            PlanStatus::Infeasible => "infeasible",
        })
    }
}

/// One sub-problem's outcome.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SubProblemReport {
    /// 1-based index of the precision frame reached for (2..=Npf).
    pub precision_frame: usize,
    pub error: DistanceParts,
    /// Changeable modules allowed in the last sub-sub-problem tried.
    pub changeable_modules: usize,
    pub collision_checks: usize,
    /// Configurations commanded in this sub-problem, in order.
    pub commanded: Vec<String>,
    pub within_allowable_error: bool,
}

/// A plan: the configurations to command, one after the other.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan<P> {
    pub status: PlanStatus,
    /// Start first, then every commanded configuration.
    pub sequence: Vec<Code>,
    pub precision_frames: Vec<P>,
    pub sub_problems: Vec<SubProblemReport>,
    pub collision_checks: usize,
    /// Errors I and II; filled by [`evaluate`] (kept out of `plan` so planning time
    /// measures planning).
    pub errors: PlanErrors,
    /// Configuration before each sub-problem, and the ones commanded in it.
    pub before: Vec<Code>,
    pub commanded: Vec<Vec<Code>>,
}

/// Errors I and II of a plan (section 4.2), stored in `plan.errors` and returned.
pub fn evaluate<M: Module>(
    chain: &Chain<M>,
    plan: &mut Plan<M::Pose>,
    opts: &PlannerOptions,
) -> Result<PlanErrors, KinematicsError> {
    plan.errors = plan_errors(
        chain,
        &plan.precision_frames,
        &plan.before,
        &plan.commanded,
        opts.tbt.w_rot_m_per_rad,
        &opts.sampling,
    )?;
    Ok(plan.errors)
}

/// Context a sub-sub-solver works in: the chain, the motion validator (counting its
/// checks) and the options.
pub struct PlanContext<'a, M: Module> {
    pub chain: &'a Chain<M>,
    pub checker: &'a dyn ValidityChecker,
    pub opts: &'a ValidOptions,
    /// `--dynamics-weight`: a change's cost and its weight, added to the scores of
    /// sub-sub-problems (None: the paper's scores).
    pub dynamics: Option<Dynamics<'a>>,
    checks: Cell<usize>,
    /// Judge changes by [`ValidityChecker::check_motion_escalated`] (set for the
    /// re-solves of a sub-problem that ended outside the allowable error).
    escalated: Cell<bool>,
}

impl<M: Module> std::fmt::Debug for PlanContext<'_, M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PlanContext({} checks)", self.checks.get())
    }
}

impl<'a, M: Module> PlanContext<'a, M> {
    pub fn new(
        chain: &'a Chain<M>,
        checker: &'a dyn ValidityChecker,
        opts: &'a ValidOptions,
    ) -> Self {
        Self {
            chain,
            checker,
            opts,
            dynamics: None,
            checks: Cell::new(0),
            escalated: Cell::new(false),
        }
    }

    /// `ColDet(from, to)`, counted.
    pub fn check(&self, from: &Code, to: &Code) -> Verdict {
        self.checks.set(self.checks.get() + 1);
        if self.escalated.get() {
            self.checker.check_motion_escalated(from, to)
        } else {
            self.checker.check_motion(from, to)
        }
    }

    pub fn checks(&self) -> usize {
        self.checks.get()
    }

    /// What the dynamics weight adds to the score of the change `from -> to`, m (0
    /// without one).
    pub fn dynamics_cost(&self, from: &Code, to: &Code) -> f64 {
        self.dynamics
            .map_or(0.0, |d| d.weight * d.cost.cost_m(from, to))
    }

    /// The IK's penalty on the size of a change from `from`, when the dynamics cost is
    /// one the IK can carry ([`ChangeCost::displacement_gain`]).
    pub fn displacement_penalty(&self, from: &Code) -> Option<super::tbt::Displacement> {
        let d = self.dynamics?;
        let gain = d.cost.displacement_gain()?;
        Some(super::tbt::Displacement::new(
            self.chain,
            from,
            d.weight * gain,
        ))
    }

    pub fn distance(&self, code: &Code, target: &M::Pose) -> f64 {
        self.chain
            .tip(code)
            .distance(target, self.opts.tbt.w_rot_m_per_rad)
    }
}

/// What a change costs besides its distance from the frame, m: the seam through which
/// `--dynamics-weight` adds a change's predicted executed deviation
/// (`twin::deviation::DeviationPredictor`) to the planner's scores.
pub trait ChangeCost: Sync {
    fn cost_m(&self, from: &Code, to: &Code) -> f64;
    fn name(&self) -> &'static str;
    /// `Some(g)` when the cost is `g` x [`super::tbt::frame_displacement_m`]: the IK
    /// itself can then weigh it on every combination it tries (RFC's searches become
    /// [`super::tbt::two_by_two_displacement`]), not only on the attempts' results.
    fn displacement_gain(&self) -> Option<f64> {
        None
    }
}

/// A change cost and its weight (dimensionless: metres of cost per metre of distance).
#[derive(Clone, Copy)]
pub struct Dynamics<'a> {
    pub cost: &'a dyn ChangeCost,
    pub weight: f64,
}

impl std::fmt::Debug for Dynamics<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Dynamics({} x {})", self.weight, self.cost.name())
    }
}

/// Proposes a collision-free configuration for one sub-sub-problem.
pub trait SubSubSolver<M: Module> {
    /// From `current`, changing only `changeable` (sorted, 0-based), approach `target`;
    /// `None` when no collision-free configuration was found.
    fn solve(
        &mut self,
        ctx: &PlanContext<'_, M>,
        current: &Code,
        target: &M::Pose,
        changeable: &[usize],
        rng: &mut dyn RngCore,
    ) -> Option<Code>;
}

/// Plan a problem with a sub-sub-solver (the decomposition every method shares;
/// [`super::plan`] picks the solver).
pub fn plan_with_solver<M: Module, S: SubSubSolver<M>>(
    chain: &Chain<M>,
    checker: &dyn ValidityChecker,
    problem: &Problem<M::Pose>,
    opts: &ValidOptions,
    solver: &mut S,
    rng: &mut dyn RngCore,
) -> Plan<M::Pose> {
    plan_with_dynamics(chain, checker, None, problem, opts, solver, rng)
}

/// [`plan_with_solver`] with a dynamics cost in the sub-sub-problems' scores.
pub fn plan_with_dynamics<M: Module, S: SubSubSolver<M>>(
    chain: &Chain<M>,
    checker: &dyn ValidityChecker,
    dynamics: Option<Dynamics<'_>>,
    problem: &Problem<M::Pose>,
    opts: &ValidOptions,
    solver: &mut S,
    rng: &mut dyn RngCore,
) -> Plan<M::Pose> {
    let mut ctx = PlanContext::new(chain, checker, opts);
    ctx.dynamics = dynamics;
    let opts: &PlannerOptions = opts;
    let start_frame = chain.tip(&problem.start);
    let precision = problem.precision_frames(&start_frame, opts.precision_frames);
    let w = opts.tbt.w_rot_m_per_rad;
    let mut sequence = vec![problem.start.clone()];
    if ctx.check(&problem.start, &problem.start).is_collision() {
        return Plan {
            status: PlanStatus::InvalidStart,
            sequence,
            precision_frames: precision,
            sub_problems: Vec::new(),
            collision_checks: ctx.checks(),
            errors: PlanErrors::default(),
            before: Vec::new(),
            commanded: Vec::new(),
        };
    }
    let mut current = problem.start.clone();
    let mut subs = Vec::new();
    let mut befores = Vec::new();
    let mut commanded_all = Vec::new();
    for (idx, target) in precision.iter().enumerate().skip(1) {
        let checks_before = ctx.checks();
        let before = current.clone();
        let mut end = solve_and_polish(&ctx, solver, &current, target, 2, rng);
        // A sub-problem that ends outside the allowable error (and farther than
        // `retry_error_m`) is solved again from its start, its ramp starting at more
        // changeable modules each time (a greedy early change can lead into a pocket
        // between obstacles); the closest attempt is kept.
        // The re-solves judge changes by the checker's escalated verdicts (the certified
        // grid's collisions confirmed by the exact checker, where there is one): a pocket
        // the inflated sweep closes is often the only way to the frame.
        for retry in 1..=opts.sub_problem_retries {
            if ctx.distance(&end.reached, target) <= opts.allowable_error.max(opts.retry_error_m) {
                break;
            }
            ctx.escalated.set(opts.escalate_resolves);
            let first = 2 + retry * chain.module_count() / (opts.sub_problem_retries + 1);
            let again = solve_and_polish(&ctx, solver, &current, target, first, rng);
            if ctx.distance(&again.reached, target) < ctx.distance(&end.reached, target) {
                end = again;
            }
        }
        ctx.escalated.set(false);
        let SubProblemEnd {
            reached,
            commanded,
            changeable_modules,
        } = end;
        let commanded = match opts.via_levels {
            0 => commanded,
            levels => {
                let mut from = before.clone();
                let mut out = Vec::with_capacity(commanded.len());
                for to in commanded {
                    out.extend(with_vias(&ctx, &from, &to, levels));
                    from = to;
                }
                out
            }
        };
        current = reached;
        let error = DistanceParts::between(&chain.tip(&current), target, w);
        subs.push(SubProblemReport {
            precision_frame: idx + 1,
            error,
            changeable_modules,
            collision_checks: ctx.checks() - checks_before,
            commanded: commanded.iter().map(Code::to_string).collect(),
            within_allowable_error: error.distance <= opts.allowable_error,
        });
        sequence.extend(commanded.iter().cloned());
        befores.push(before);
        commanded_all.push(commanded);
    }
    let status = if subs.iter().all(|s| s.within_allowable_error) {
        PlanStatus::Exact
    } else if sequence.len() == 1 {
        PlanStatus::Infeasible
    } else {
        PlanStatus::Approximate
    };
    Plan {
        status,
        sequence,
        precision_frames: precision,
        sub_problems: subs,
        collision_checks: ctx.checks(),
        errors: PlanErrors::default(),
        before: befores,
        commanded: commanded_all,
    }
}

/// A change that must shrink this much to be made through a via configuration: the
/// larger half's frame displacement at most this fraction of the whole's.
pub const VIA_SHRINK: f64 = 0.9;

/// `--via-levels`: the change `from -> to` as a sequence of changes ending at `to`,
/// each split at its [`super::tbt::displacement_midpoint`] while `levels` remain, the
/// larger half is at most [`VIA_SHRINK`] of the whole in frame displacement, and both
/// halves are free to the checker (the verdicts counted); a change the split cannot
/// shrink or the checker refuses stays whole. The frame displacement is what the
/// deviation from the constant-speed path grows with (`twin::deviation`): on the
/// counterbalanced 20-module arm a change made through its midpoint leaves its path by
/// 0.62 of the whole change's distance in the median (README, "Plans chosen for their
/// dynamics").
pub fn with_vias<M: Module>(
    ctx: &PlanContext<'_, M>,
    from: &Code,
    to: &Code,
    levels: usize,
) -> Vec<Code> {
    if levels == 0 || from == to {
        return vec![to.clone()];
    }
    let whole = super::tbt::frame_displacement_m(ctx.chain, from, to);
    let (via, larger) = super::tbt::displacement_midpoint(ctx.chain, from, to);
    if via == *from
        || via == *to
        || larger > VIA_SHRINK * whole
        || ctx.check(from, &via) != Verdict::Free
        || ctx.check(&via, to) != Verdict::Free
    {
        return vec![to.clone()];
    }
    let mut out = with_vias(ctx, from, &via, levels - 1);
    out.extend(with_vias(ctx, &via, to, levels - 1));
    out
}

/// Where one attempt at a sub-problem ended.
struct SubProblemEnd {
    /// The configuration reached.
    reached: Code,
    /// The configurations commanded on the way, in order (none when nothing closer was
    /// found; else the last is `reached`).
    commanded: Vec<Code>,
    /// The last changeable-module count tried.
    changeable_modules: usize,
}

/// [`solve_sub_problem`], then, when it ends outside the allowable error with the tables
/// IK, the polish: an exhaustive neighbourhood of its end and random kicks from there
/// ([`super::ik::table_polish`]), keeping only ends the change to is valid; the closest
/// such end is commanded. (Also accepting ends reached from earlier configurations of
/// the sub-problem's path, dropping what came after, turned no failure of seed 17's
/// Table I into a success: 2D crosses stayed at 96 %, 3D crosses went from 94 to 93 %.)
fn solve_and_polish<M: Module, S: SubSubSolver<M>>(
    ctx: &PlanContext<'_, M>,
    solver: &mut S,
    start: &Code,
    target: &M::Pose,
    first_changeable: usize,
    rng: &mut dyn RngCore,
) -> SubProblemEnd {
    let opts = ctx.opts;
    let mut end = solve_sub_problem(ctx, solver, start, target, first_changeable, rng);
    if !opts.polish
        || opts.tbt.ik != super::Ik::Tables
        || ctx.distance(&end.reached, target) <= opts.allowable_error
    {
        return end;
    }
    let reached = &end.reached;
    let polished = super::ik::table_polish(
        ctx.chain,
        reached,
        target,
        &opts.tbt,
        opts.allowable_error,
        &mut |c: &Code| ctx.check(reached, c) == Verdict::Free,
        &mut *rng,
    )
    .code;
    if polished != end.reached {
        end.commanded.push(polished.clone());
        end.reached = polished;
    }
    end
}

/// One sub-problem (the paper's inner loop over 2, 2 + ramp, ... changeable modules,
/// repeated for `passes`).
fn solve_sub_problem<M: Module, S: SubSubSolver<M>>(
    ctx: &PlanContext<'_, M>,
    solver: &mut S,
    start: &Code,
    target: &M::Pose,
    first_changeable: usize,
    rng: &mut dyn RngCore,
) -> SubProblemEnd {
    let opts = ctx.opts;
    let n = ctx.chain.module_count();
    let ramp = opts.ramp.max(1);
    let mut current = start.clone();
    let mut commanded = Vec::new();
    let mut last_tried = 2.min(n);
    // One pass is the paper's sub-problem: 2, 2 + ramp, ... changeable modules. Further
    // passes (option; default 3 with the tables IK, 1 with two-by-two) restart the ramp from the improved configuration
    // while the previous pass improved it.
    for _pass in 0..opts.passes.max(1) {
        let pass_start = ctx.distance(&current, target);
        let mut changeable_count = first_changeable.clamp(1, n);
        loop {
            if ctx.distance(&current, target) <= opts.allowable_error {
                break;
            }
            last_tried = changeable_count;
            let changeable: Vec<usize> = (n - changeable_count..n).collect();
            // A sub-sub-problem's answer "gets the end of the manipulator close to the
            // precision frame" (section 3.1): commanded only when it is closer.
            if let Some(next) = solver.solve(ctx, &current, target, &changeable, rng)
                && next != current
                && ctx.distance(&next, target) < ctx.distance(&current, target)
            {
                commanded.push(next.clone());
                current = next;
            }
            if changeable_count >= n || changeable_count + ramp > n {
                break;
            }
            changeable_count += ramp;
        }
        let now = ctx.distance(&current, target);
        if now <= opts.allowable_error || now >= pass_start {
            break;
        }
    }
    SubProblemEnd {
        reached: current,
        commanded,
        changeable_modules: last_tried,
    }
}

impl<P> Plan<P> {
    /// The commanded sequence, each sub-problem's error and errors I and II, one per line
    /// (as `dahm plan` prints them).
    pub fn markdown(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        for (k, c) in self.sequence.iter().enumerate() {
            let _ = writeln!(s, "  {k:>3}  {c}");
        }
        for p in &self.sub_problems {
            let _ = writeln!(
                s,
                "  P{}: error {:.5} (position {:.5} m, angle {:.5} rad), {} changeable modules, {} checks",
                p.precision_frame,
                p.error.distance,
                p.error.position_m,
                p.error.angle_rad,
                p.changeable_modules,
                p.collision_checks
            );
        }
        let e = &self.errors;
        let _ = write!(
            s,
            "  error I {:.5}  error II {:.5}  (deviation {:.5})",
            e.error1.distance, e.error2.distance, e.deviation.distance
        );
        s
    }
}
