//! The seam between planners and collision checkers, split as OMPL splits it: whether a
//! configuration is valid (`StateValidityChecker`) and whether a change is valid, with
//! the first colliding module when it is not (`MotionValidator`). Planners, the random
//! real problems and the plan audits take `&dyn ValidityChecker`, so the paper's grid,
//! the certified grid and the exact checker are interchangeable.

use super::checker::{CheckMode, GridChecker, Verdict};
use super::exact::ExactChecker;
use crate::kinematics::{Code, Module, Pose};

/// Validity of configurations and of constant-speed changes between them.
pub trait ValidityChecker: Sync {
    /// The change `from -> to` at constant actuator speed: free, or the lowest module
    /// (0-based, from the base) whose body first meets an obstacle.
    fn check_motion(&self, from: &Code, to: &Code) -> Verdict;

    /// Is the configuration itself collision-free? (A change to itself.)
    fn is_valid(&self, code: &Code) -> bool {
        !self.check_motion(code, code).is_collision()
    }

    /// Short name for reports (`paper`, `certified`, `exact`).
    fn name(&self) -> &'static str;

    /// The change judged by a checker that refuses no change the exact checker passes,
    /// where this one can say so (a certified grid with the exact checker beside it, see
    /// [`Confirmed`]); the planner asks it only where the plain verdicts left a
    /// sub-problem outside the allowable error. By default the plain verdict.
    fn check_motion_escalated(&self, from: &Code, to: &Code) -> Verdict {
        self.check_motion(from, to)
    }
}

impl<P: Pose> ValidityChecker for GridChecker<P> {
    fn check_motion(&self, from: &Code, to: &Code) -> Verdict {
        self.check(from, to)
    }

    fn name(&self) -> &'static str {
        self.mode.name()
    }
}

/// The planner's checker: a grid, its collisions confirmed by the exact checker when
/// there is one (the planner's `--collision exact`). The grid's free verdicts stand (the
/// certified grid never misses a collision), and every change it flags is decided by
/// `exact`. So no collision is missed and no change the exact audit passes is refused;
/// the exact checker runs only on the grid's positives, where the planner spends its
/// removals. Without `exact` it is the grid.
pub struct Confirmed<'a> {
    pub grid: &'a dyn ValidityChecker,
    /// Which of the grid's collisions the exact checker decides.
    pub confirmation: Confirmation<'a>,
}

/// Where [`Confirmed`] puts the grid's collisions to the exact checker.
#[derive(Clone, Copy)]
pub enum Confirmation<'a> {
    /// Nowhere: the grid alone.
    None,
    /// Every verdict ([`CheckMode::Exact`]).
    Always(&'a dyn ValidityChecker),
    /// Only [`ValidityChecker::check_motion_escalated`] (the certified mode's planner).
    Escalated(&'a dyn ValidityChecker),
}

impl<'a> Confirmed<'a> {
    /// The checker a planner in `mode` plans with: `grid` confirmed by `exact` when `mode`
    /// is [`CheckMode::Exact`] (which needs `exact`), else `grid` alone; in
    /// [`CheckMode::Certified`] `exact` confirms the grid's collisions where the planner
    /// escalates (the re-solves of a sub-problem that ended outside the allowable error).
    pub fn for_mode(
        mode: CheckMode,
        grid: &'a dyn ValidityChecker,
        exact: Option<&'a dyn ValidityChecker>,
    ) -> Self {
        let confirmation = match (mode, exact) {
            (CheckMode::Exact, Some(e)) => Confirmation::Always(e),
            (CheckMode::Certified, Some(e)) => Confirmation::Escalated(e),
            _ => Confirmation::None,
        };
        Self { grid, confirmation }
    }
}

impl std::fmt::Debug for Confirmation<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Confirmation::None => write!(f, "None"),
            Confirmation::Always(e) => write!(f, "Always({})", e.name()),
            Confirmation::Escalated(e) => write!(f, "Escalated({})", e.name()),
        }
    }
}

impl std::fmt::Debug for Confirmed<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Confirmed({}, {:?})",
            self.grid.name(),
            self.confirmation
        )
    }
}

/// `verdict` on `from -> to`, a collision in it decided by `by`.
fn confirmed_by(verdict: Verdict, by: &dyn ValidityChecker, from: &Code, to: &Code) -> Verdict {
    match verdict {
        Verdict::Collision { .. } => by.check_motion(from, to),
        verdict => verdict,
    }
}

impl ValidityChecker for Confirmed<'_> {
    fn check_motion(&self, from: &Code, to: &Code) -> Verdict {
        let verdict = self.grid.check_motion(from, to);
        match self.confirmation {
            Confirmation::Always(by) => confirmed_by(verdict, by, from, to),
            Confirmation::None | Confirmation::Escalated(_) => verdict,
        }
    }

    fn name(&self) -> &'static str {
        match self.confirmation {
            Confirmation::Always(_) => "exact",
            Confirmation::None | Confirmation::Escalated(_) => self.grid.name(),
        }
    }

    fn check_motion_escalated(&self, from: &Code, to: &Code) -> Verdict {
        match self.confirmation {
            Confirmation::Escalated(by) => {
                confirmed_by(self.grid.check_motion(from, to), by, from, to)
            }
            _ => self.check_motion(from, to),
        }
    }
}

/// The exact checker as a validity checker. A pose whose body cannot be computed (it
/// cannot happen between two valid codes of a checked chain) counts as a collision of
/// module 0: a motion that cannot be verified is not valid.
impl<M: Module + PartialEq + Sync> ValidityChecker for ExactChecker<M>
where
    M::Pose: Sync,
{
    fn check_motion(&self, from: &Code, to: &Code) -> Verdict {
        match self.check(from, to) {
            Ok(v) => v
                .first_module
                .map_or(Verdict::Free, |first_module| Verdict::Collision {
                    first_module,
                }),
            Err(_) => Verdict::Collision { first_module: 0 },
        }
    }

    fn name(&self) -> &'static str {
        "exact"
    }
}

/// A checker that refuses some changes outright and judges the rest as `inner` does: the
/// changes during which a plan executed in the twin first collided (`dahm bench dynamics
/// --repairs N` plans again without them, as RFC removes a first collision).
pub struct Refusing<'a> {
    pub inner: &'a dyn ValidityChecker,
    /// Refused changes `(from, to)` and the module (0-based) to blame for each.
    pub refused: &'a [(Code, Code, usize)],
}

impl std::fmt::Debug for Refusing<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Refusing({}, {} changes)",
            self.inner.name(),
            self.refused.len()
        )
    }
}

impl Refusing<'_> {
    fn refusal(&self, from: &Code, to: &Code) -> Option<Verdict> {
        self.refused
            .iter()
            .find(|(a, b, _)| a == from && b == to)
            .map(|&(_, _, first_module)| Verdict::Collision { first_module })
    }
}

impl ValidityChecker for Refusing<'_> {
    fn check_motion(&self, from: &Code, to: &Code) -> Verdict {
        self.refusal(from, to)
            .unwrap_or_else(|| self.inner.check_motion(from, to))
    }

    fn check_motion_escalated(&self, from: &Code, to: &Code) -> Verdict {
        self.refusal(from, to)
            .unwrap_or_else(|| self.inner.check_motion_escalated(from, to))
    }

    fn name(&self) -> &'static str {
        self.inner.name()
    }
}
