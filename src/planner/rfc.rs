//! RFC, removing the first collision (paper, section 3.1, Figs. 3-4 and appendix), as a
//! sub-sub-problem solver: (1) two-by-two IK without obstacles; (2) find the
//! first-collision module m_f of the change; (3) remove it by searching the states of the
//! posterior module m_f - 1 with cost E = distance + W collision, going further back
//! when no state removes it; (4) reconfigure the anterior modules (above m_f) by
//! two-by-two IK; repeat (2)-(4) until the change is collision-free.
//!
//! "Removed" means the change's first collision now lies above m_f (section 3.1: "there
//! will be probably a collision in the anterior modules; therefore, the collision
//! detection ... should be performed again"). Step 4 only moves modules above m_f, so
//! the first-collision index strictly increases each round: RFC ends within one round
//! per module. When the first-collision module is itself the lowest changeable module,
//! its own states are searched (the paper's posterior would not be changeable).

use rand::{Rng, RngCore};

use super::ik::solve;
use super::motion::{PlanContext, SubSubSolver};
use super::tbt::two_by_two_displacement;
use crate::collision::Verdict;
use crate::kinematics::{Code, Module, STATES_PER_MODULE};

/// The RFC sub-sub-solver.
#[derive(Debug, Clone, Default)]
pub struct Rfc {
    /// Extra attempts when an attempt finds no closer collision-free configuration: step 1
    /// then starts two-by-two from a random configuration of the changeable modules (as
    /// the two-by-two method itself does, section 3.2). 0 = the paper's single attempt.
    pub restarts: usize,
    /// Rounds of steps 2-4 in the last attempt (for reports and tests).
    pub last_rounds: usize,
}

/// Keep the closest fully collision-free configuration seen.
fn remember(best: &mut Option<(f64, Code)>, d: f64, code: &Code) {
    if best.as_ref().is_none_or(|(bd, _)| d < *bd) {
        *best = Some((d, code.clone()));
    }
}

/// Does `verdict` still collide at or below module `m_f`?
fn collides_up_to(verdict: Verdict, m_f: usize) -> bool {
    matches!(verdict, Verdict::Collision { first_module } if first_module <= m_f)
}

impl Rfc {
    /// Step 3: the state of a posterior module minimising E = D + W C, or `None` when no
    /// module from `m_f - 1` down to the lowest changeable one removes the collision.
    pub fn remove_first_collision<M: Module>(
        ctx: &PlanContext<'_, M>,
        current: &Code,
        candidate: &Code,
        target: &M::Pose,
        m_f: usize,
        lowest_changeable: usize,
        best_free: &mut Option<(f64, Code)>,
    ) -> Option<Code> {
        let posteriors: Vec<usize> = if m_f > lowest_changeable {
            (lowest_changeable..m_f).rev().collect()
        } else {
            vec![m_f]
        };
        let w = ctx.opts.collision_weight;
        for m_p in posteriors {
            let mut best: Option<(f64, bool, Code)> = None;
            for r in 0..STATES_PER_MODULE as u8 {
                let mut test = candidate.clone();
                test.set_state(m_p, r);
                let verdict = ctx.check(current, &test);
                let col = collides_up_to(verdict, m_f);
                let d = ctx.distance(&test, target);
                if verdict == Verdict::Free {
                    remember(best_free, d, &test);
                }
                let e = d + if col { w } else { 0.0 };
                if best.as_ref().is_none_or(|(be, _, _)| e < *be) {
                    best = Some((e, col, test));
                }
            }
            if let Some((_, false, test)) = best {
                return Some(test);
            }
        }
        None
    }
}

impl Rfc {
    /// One attempt of steps 1-4 from `seed` (the configuration step 1 starts from).
    fn attempt<M: Module>(
        &mut self,
        ctx: &PlanContext<'_, M>,
        current: &Code,
        seed: &Code,
        target: &M::Pose,
        changeable: &[usize],
        rng: &mut dyn RngCore,
    ) -> Option<Code> {
        let &lowest = changeable.first()?;
        let tbt = &ctx.opts.tbt;
        // With a displacement cost the IK weighs every combination's change from `current`.
        let penalty = ctx.displacement_penalty(current);
        let ik = |from: &Code, modules: &[usize], rng: &mut dyn RngCore| match &penalty {
            Some(p) => two_by_two_displacement(ctx.chain, from, target, modules, tbt, p, rng).code,
            None => solve(ctx.chain, from, target, modules, tbt, rng).code,
        };
        let mut candidate = ik(seed, changeable, rng);
        self.last_rounds = 0;
        // The closest collision-free change seen on the way: returned when the removal
        // fails (the paper would report no solution for this sub-sub-problem).
        let mut best_free: Option<(f64, Code)> = None;
        for _ in 0..=ctx.chain.module_count() {
            self.last_rounds += 1;
            let m_f = match ctx.check(current, &candidate) {
                Verdict::Free => return Some(candidate),
                Verdict::Collision { first_module } => first_module,
            };
            if m_f < lowest {
                // Only unchangeable modules below collide: their motion is fixed.
                break;
            }
            let Some(removed) = Self::remove_first_collision(
                ctx,
                current,
                &candidate,
                target,
                m_f,
                lowest,
                &mut best_free,
            ) else {
                break;
            };
            candidate = removed;
            let anterior: Vec<usize> = changeable.iter().copied().filter(|&k| k > m_f).collect();
            if !anterior.is_empty() {
                candidate = ik(&candidate, &anterior, rng);
            }
        }
        best_free.map(|(_, c)| c)
    }
}

impl<M: Module> SubSubSolver<M> for Rfc {
    fn solve(
        &mut self,
        ctx: &PlanContext<'_, M>,
        current: &Code,
        target: &M::Pose,
        changeable: &[usize],
        rng: &mut dyn RngCore,
    ) -> Option<Code> {
        let here = ctx.distance(current, target);
        let mut best: Option<(f64, Code)> = None;
        // With a dynamics cost every attempt is made and the closer results scored by
        // distance + weighted cost (`--dynamics-weight`).
        let mut scored: Option<(f64, Code)> = None;
        for attempt in 0..=self.restarts {
            let seed = if attempt == 0 {
                current.clone()
            } else {
                let mut s = current.clone();
                for &k in changeable {
                    s.set_state(k, rng.random_range(0..STATES_PER_MODULE as u8));
                }
                s
            };
            if let Some(c) = self.attempt(ctx, current, &seed, target, changeable, rng) {
                let d = ctx.distance(&c, target);
                if d < here {
                    if ctx.dynamics.is_none() {
                        return Some(c);
                    }
                    let e = d + ctx.dynamics_cost(current, &c);
                    if scored.as_ref().is_none_or(|(be, _)| e < *be) {
                        scored = Some((e, c));
                    }
                    continue;
                }
                if best.as_ref().is_none_or(|(bd, _)| d < *bd) {
                    best = Some((d, c));
                }
            }
        }
        scored.or(best).map(|(_, c)| c)
    }
}

/// RFC for the obstacle-avoidance problem itself: reach one frame from a start with all
/// modules changeable, the result being a collision-free change from the start.
pub fn rfc_reach<M: Module>(
    ctx: &PlanContext<'_, M>,
    start: &Code,
    target: &M::Pose,
    rng: &mut dyn RngCore,
) -> Option<Code> {
    let all: Vec<usize> = (0..ctx.chain.module_count()).collect();
    Rfc::default().solve(ctx, start, target, &all, rng)
}
