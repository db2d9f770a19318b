//! The benchmark harness (OMPL: benchmarking belongs to the library): a set of random
//! real problems planned with one method and audited, their aggregates, and the
//! two-by-two optimality gap against exhaustive search. Problems run in parallel with
//! one seeded generator each, so results do not depend on the thread count. The
//! paper's experiments built on it are in [`super::experiments`].

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::ik::solve;
use super::motion::{PlanStatus, evaluate};
use super::options::ValidOptions;
use super::problem::random_real_problem;
use super::tbt::TbtOptions;
use super::{Method, plan};
use crate::collision::ValidityChecker;
use crate::kinematics::{Chain, Code, KinematicsError, Module, Pose, STATES_PER_MODULE};

/// CPU seconds of one plan, for saying the work before it starts (not for results):
/// 100 ms a plan at 20 modules (Table I's 800 plans, RFC and GA, took 58-121 s of CPU on
/// seeds 1, 9, 17 and 25; the certified checker's escalated re-solves dominate), growing as
/// the obstacle-free plan does, about n^1.7 (docs/scaling.md: 0.10 s at 20 VGT modules,
/// 3.6 s at 200), and linearly in the sub-problems (precision frames after the first).
pub fn estimated_plan_cpu_s(modules: usize, precision_frames: usize) -> f64 {
    let n = (modules.max(1) as f64 / 20.0).max(1.0);
    0.1 * n.powf(1.7) * precision_frames.saturating_sub(1).max(1) as f64
}

/// One planned problem, with what anyone needs to re-check it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProblemRecord {
    pub index: usize,
    pub start: String,
    /// The configuration whose end-frame is the target.
    pub target_config: String,
    pub status: PlanStatus,
    pub sequence: Vec<String>,
    pub error1: f64,
    pub error2: f64,
    pub seconds: f64,
    pub collision_checks: usize,
    /// Every commanded change collision-free by the exact checker (when audited).
    pub exact_collision_free: Option<bool>,
}

impl ProblemRecord {
    /// Every precision frame reached within the allowable error, and no change the exact
    /// checker (when it audited the plan) finds colliding.
    pub fn succeeded(&self) -> bool {
        self.status == PlanStatus::Exact && self.exact_collision_free != Some(false)
    }
}

/// Aggregates of one method on one problem set.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MethodSummary {
    pub error1: f64,
    pub error2: f64,
    pub median_seconds: f64,
    pub mean_seconds: f64,
    /// Plans whose status is exact (every precision frame within the allowable error)
    /// and, when audited, whose every change the exact checker finds collision-free.
    pub success_rate: f64,
    /// Plans whose every change the exact checker finds collision-free (if audited).
    pub collision_free_rate: Option<f64>,
    pub mean_collision_checks: f64,
    pub mean_commanded: f64,
}

pub fn summarise(records: &[ProblemRecord]) -> MethodSummary {
    let n = records.len().max(1) as f64;
    let mut secs: Vec<f64> = records.iter().map(|r| r.seconds).collect();
    secs.sort_by(f64::total_cmp);
    let median = if secs.is_empty() {
        0.0
    } else if secs.len() % 2 == 1 {
        secs[secs.len() / 2]
    } else {
        0.5 * (secs[secs.len() / 2 - 1] + secs[secs.len() / 2])
    };
    let audited: Vec<bool> = records
        .iter()
        .filter_map(|r| r.exact_collision_free)
        .collect();
    MethodSummary {
        error1: records.iter().map(|r| r.error1).sum::<f64>() / n,
        error2: records.iter().map(|r| r.error2).sum::<f64>() / n,
        median_seconds: median,
        mean_seconds: secs.iter().sum::<f64>() / n,
        success_rate: records.iter().filter(|r| r.succeeded()).count() as f64 / n,
        collision_free_rate: (!audited.is_empty())
            .then(|| audited.iter().filter(|b| **b).count() as f64 / audited.len() as f64),
        mean_collision_checks: records
            .iter()
            .map(|r| r.collision_checks as f64)
            .sum::<f64>()
            / n,
        mean_commanded: records
            .iter()
            .map(|r| (r.sequence.len() - 1) as f64)
            .sum::<f64>()
            / n,
    }
}

/// Seed of problem `i` of a set (shared by both methods), and of a method's planner.
pub(crate) fn problem_seed(seed: u64, i: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(i as u64)
}

pub(crate) fn planner_seed(seed: u64, i: usize, method: Method) -> u64 {
    problem_seed(seed, i)
        ^ match method {
            Method::Rfc => 0x5F3A_0001,
            Method::Ga => 0x6A09_0002,
        }
}

/// Who checks what in a problem set.
#[derive(Clone, Copy)]
pub struct SetCheckers<'a> {
    /// The checker the planner plans with.
    pub planner: &'a dyn ValidityChecker,
    /// The checker that draws the random real problems (the exact one, so every mode
    /// and method of a seed plans the same problems).
    pub problems: &'a dyn ValidityChecker,
    /// The checker that audits every commanded change, if any.
    pub audit: Option<&'a dyn ValidityChecker>,
}

impl std::fmt::Debug for SetCheckers<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "SetCheckers(planner {}, problems {}, audit {:?})",
            self.planner.name(),
            self.problems.name(),
            self.audit.map(|a| a.name())
        )
    }
}

/// Which random real problems a set holds: `count` of `seed`, of which a run plans
/// those of `shard` (each problem depends only on its index).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProblemSet {
    pub count: usize,
    pub seed: u64,
    pub shard: crate::shard::Shard,
}

impl ProblemSet {
    /// All `count` problems of `seed`.
    pub fn whole(count: usize, seed: u64) -> Self {
        ProblemSet {
            count,
            seed,
            shard: crate::shard::Shard::WHOLE,
        }
    }
}

/// Plan `count` random real problems of `seed` with `method` (those of `shard`: each
/// problem depends only on its index). Tables the IK needs are built before the first
/// problem, so no problem's time includes them.
pub fn run_problem_set<M: Module>(
    chain: &Chain<M>,
    checkers: SetCheckers<'_>,
    opts: &ValidOptions,
    method: Method,
    set: ProblemSet,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<ProblemRecord>, KinematicsError> {
    let ProblemSet { count, seed, shard } = set;
    if opts.tbt.ik == super::Ik::Tables && method == Method::Rfc {
        chain.suffix_tables(opts.tbt.w_rot_m_per_rad);
    }
    let checker = checkers.planner;
    let indices: Vec<usize> = shard.indices(count).collect();
    indices
        .into_par_iter()
        .map(|i| {
            let drawn = random_real_problem(chain, checkers.problems, problem_seed(seed, i));
            let Some((problem, goal)) = drawn else {
                // No real problem exists: every change from the start collides.
                progress();
                let start = Code::uniform(chain.module_count(), 7).to_string();
                return Ok(ProblemRecord {
                    index: i,
                    start: start.clone(),
                    target_config: String::new(),
                    status: PlanStatus::InvalidStart,
                    sequence: vec![start],
                    error1: f64::NAN,
                    error2: f64::NAN,
                    seconds: 0.0,
                    collision_checks: 0,
                    exact_collision_free: None,
                });
            };
            // Thread CPU time: what planning costs, whatever else the machine does.
            let t0 = cpu_time::ThreadTime::now();
            let mut p = plan(
                chain,
                checker,
                &problem,
                opts,
                method,
                planner_seed(seed, i, method),
            );
            let seconds = t0.elapsed().as_secs_f64();
            evaluate(chain, &mut p, opts)?;
            let exact_collision_free = checkers.audit.map(|e| sequence_is_free(e, &p.sequence));
            progress();
            Ok(ProblemRecord {
                index: i,
                start: problem.start.to_string(),
                target_config: goal.to_string(),
                status: p.status,
                sequence: p.sequence.iter().map(Code::to_string).collect(),
                error1: p.errors.error1.distance,
                error2: p.errors.error2.distance,
                seconds,
                collision_checks: p.collision_checks,
                exact_collision_free,
            })
        })
        .collect()
}

/// Is every change of `sequence` free by `checker`?
pub fn sequence_is_free(checker: &dyn ValidityChecker, sequence: &[Code]) -> bool {
    sequence
        .windows(2)
        .all(|w| !checker.check_motion(&w[0], &w[1]).is_collision())
}

/// Optimality gap of two-by-two on one arm: mean and 95th percentile of
/// `d_tbt - d_opt` over `targets` random frames (the end-frame of a random configuration
/// moved by up to 1 cm and 0.1 rad, so the optimum is rarely exact).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IkGap {
    pub modules: usize,
    pub kind: String,
    pub targets: usize,
    pub mean_gap: f64,
    pub p95_gap: f64,
    pub mean_optimum: f64,
    pub mean_tbt: f64,
    pub optimal_fraction: f64,
}

/// One target of the optimality-gap study: the two-by-two distance and the exhaustive
/// optimum.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IkGapSample {
    /// The target's index in the seeded set.
    pub index: usize,
    pub tbt: f64,
    pub optimum: f64,
}

/// The samples of one arm (a shard's part keeps these, so a merge can recompute the
/// summary exactly).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IkGapSamples {
    pub kind: String,
    pub modules: usize,
    pub samples: Vec<IkGapSample>,
}

impl IkGapSamples {
    /// The summary of these samples, in index order.
    pub fn summary(&self) -> IkGap {
        let mut rows = self.samples.clone();
        rows.sort_by_key(|r| r.index);
        let mut gaps: Vec<f64> = rows.iter().map(|r| (r.tbt - r.optimum).max(0.0)).collect();
        gaps.sort_by(f64::total_cmp);
        let m = rows.len().max(1) as f64;
        IkGap {
            modules: self.modules,
            kind: self.kind.clone(),
            targets: rows.len(),
            mean_gap: gaps.iter().sum::<f64>() / m,
            p95_gap: gaps
                .get(((gaps.len() as f64 * 0.95).ceil() as usize).saturating_sub(1))
                .copied()
                .unwrap_or(0.0),
            mean_optimum: rows.iter().map(|r| r.optimum).sum::<f64>() / m,
            mean_tbt: rows.iter().map(|r| r.tbt).sum::<f64>() / m,
            optimal_fraction: gaps.iter().filter(|g| **g <= 1e-12).count() as f64 / m,
        }
    }

    /// The samples of every shard joined per arm, in the order the arms first appear.
    pub fn merge(parts: Vec<Vec<IkGapSamples>>) -> Vec<IkGapSamples> {
        let mut merged: Vec<IkGapSamples> = Vec::new();
        for arm in parts.into_iter().flatten() {
            match merged
                .iter_mut()
                .find(|m| m.kind == arm.kind && m.modules == arm.modules)
            {
                Some(m) => m.samples.extend(arm.samples),
                None => merged.push(arm),
            }
        }
        for m in &mut merged {
            m.samples.sort_by_key(|r| r.index);
        }
        merged
    }
}

/// A planar target near `f`: moved by up to 1 cm along each axis and 0.1 rad.
pub fn perturb_planar(
    f: &nalgebra::Isometry2<f64>,
    rng: &mut ChaCha8Rng,
) -> nalgebra::Isometry2<f64> {
    crate::kinematics::pose::planar(
        f.translation.vector.x + rng.random_range(-0.01..0.01),
        f.translation.vector.y + rng.random_range(-0.01..0.01),
        f.rotation.angle() + rng.random_range(-0.1..0.1),
    )
}

/// A spatial target near `f`: moved by up to 1 cm along each axis and turned by up to
/// 0.1 rad about a random axis.
pub fn perturb_spatial(
    f: &nalgebra::Isometry3<f64>,
    rng: &mut ChaCha8Rng,
) -> nalgebra::Isometry3<f64> {
    let dp = nalgebra::Vector3::new(
        rng.random_range(-0.01..0.01),
        rng.random_range(-0.01..0.01),
        rng.random_range(-0.01..0.01),
    );
    let axis = nalgebra::Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    let rot =
        nalgebra::UnitQuaternion::from_scaled_axis(axis.normalize() * rng.random_range(0.0..0.1));
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::from(f.translation.vector + dp),
        rot * f.rotation,
    )
}

/// Target `i` of a seeded set: the end-frame of a random configuration, perturbed; and
/// the generator, to draw the search's own randomness from after it.
pub fn seeded_target<M: Module>(
    chain: &Chain<M>,
    seed: u64,
    i: usize,
    perturb: impl Fn(&M::Pose, &mut ChaCha8Rng) -> M::Pose,
) -> (M::Pose, ChaCha8Rng) {
    let n = chain.module_count();
    let mut rng = ChaCha8Rng::seed_from_u64(problem_seed(seed, i));
    let states: Vec<u8> = (0..n)
        .map(|_| rng.random_range(0..STATES_PER_MODULE as u8))
        .collect();
    let goal = Code::from_states(states).unwrap_or_else(|| Code::uniform(n, 7));
    (perturb(&chain.tip(&goal), &mut rng), rng)
}

/// The gap samples of the targets of `shard` among `targets` seeded ones.
pub fn ik_gap_samples<M: Module>(
    chain: &Chain<M>,
    targets: usize,
    seed: u64,
    shard: crate::shard::Shard,
    tbt: &TbtOptions,
    perturb: impl Fn(&M::Pose, &mut ChaCha8Rng) -> M::Pose + Sync,
) -> IkGapSamples {
    let n = chain.module_count();
    let w = tbt.w_rot_m_per_rad;
    let indices: Vec<usize> = shard.indices(targets).collect();
    let samples = indices
        .into_par_iter()
        .map(|i| {
            let (target, mut rng) = seeded_target(chain, seed, i, &perturb);
            let all: Vec<usize> = (0..n).collect();
            let start = Code::uniform(n, 7);
            IkGapSample {
                index: i,
                tbt: solve(chain, &start, &target, &all, tbt, &mut rng).distance,
                optimum: exhaustive_best(chain, &target, w),
            }
        })
        .collect();
    IkGapSamples {
        kind: M::KIND.to_owned(),
        modules: n,
        samples,
    }
}

/// The gap of two-by-two on `targets` seeded targets.
pub fn ik_gap<M: Module>(
    chain: &Chain<M>,
    targets: usize,
    seed: u64,
    tbt: &TbtOptions,
    perturb: impl Fn(&M::Pose, &mut ChaCha8Rng) -> M::Pose + Sync,
) -> IkGap {
    ik_gap_samples(
        chain,
        targets,
        seed,
        crate::shard::Shard::WHOLE,
        tbt,
        perturb,
    )
    .summary()
}

/// The true nearest configuration's distance, by exhaustive search over 8^n codes with
/// prefix products (depth-first).
pub fn exhaustive_best<M: Module>(chain: &Chain<M>, target: &M::Pose, w_rot: f64) -> f64 {
    fn recurse<M: Module>(
        chain: &Chain<M>,
        k: usize,
        base: &M::Pose,
        target: &M::Pose,
        w: f64,
        best: &mut f64,
    ) {
        let n = chain.module_count();
        for s in 0..STATES_PER_MODULE as u8 {
            let next = base.compose(chain.top_from_base(k, s));
            if k + 1 == n {
                let d = next.distance(target, w);
                if d < *best {
                    *best = d;
                }
            } else {
                recurse(chain, k + 1, &next, target, w, best);
            }
        }
    }
    let mut best = f64::INFINITY;
    if chain.module_count() > 0 {
        recurse(chain, 0, &M::Pose::identity(), target, w_rot, &mut best);
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(status: PlanStatus, exact: Option<bool>) -> ProblemRecord {
        ProblemRecord {
            index: 0,
            start: "8".into(),
            target_config: "1".into(),
            status,
            sequence: vec!["8".into(), "1".into()],
            error1: 0.001,
            error2: 0.002,
            seconds: 0.001,
            collision_checks: 3,
            exact_collision_free: exact,
        }
    }

    #[test]
    fn a_plan_the_exact_checker_refuses_is_not_a_success() {
        let records = [
            record(PlanStatus::Exact, Some(true)),
            record(PlanStatus::Exact, Some(false)),
            record(PlanStatus::Exact, None),
            record(PlanStatus::Approximate, Some(true)),
        ];
        let s = summarise(&records);
        assert_eq!(s.success_rate, 0.5);
        assert_eq!(s.collision_free_rate, Some(2.0 / 3.0));
    }
}
