//! Planners: two-by-two IK, RFC and the GA baseline inside the paper's precision-frame
//! decomposition, error measures, random problems, the paper's experiments and their
//! benchmark harness.
//!
//! The front door is [`plan`]: a chain, any [`ValidityChecker`], a [`Problem`],
//! [`ValidOptions`] (planner options that passed their validation), a [`Method`] and a
//! seed give a [`Plan`]. Errors I and II are
//! filled by [`evaluate`] afterwards, so planning time measures planning.

pub mod bench;
pub mod experiments;
pub mod ga;
pub mod ik;
pub mod ik_compare;
pub mod metrics;
pub mod motion;
pub mod options;
pub mod plan_file;
pub mod problem;
pub mod rfc;
pub mod tbt;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub use ga::{Ga, GaOptions};
pub use ik::Ik;
pub use metrics::{DistanceParts, ErrorSampling, PlanErrors};
pub use motion::{
    Plan, PlanContext, PlanStatus, SubProblemReport, SubSubSolver, evaluate, plan_with_solver,
};
pub use options::{OptionsError, PlannerField, PlannerOptions, ValidOptions};
pub use problem::{Problem, random_real_problem};
pub use rfc::{Rfc, rfc_reach};
pub use tbt::{TbtOptions, TbtResult, two_by_two};

use crate::collision::ValidityChecker;
use crate::kinematics::{Chain, Module};

/// Which planner solves the sub-sub-problems.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Removing the first collision (the paper's method).
    Rfc,
    /// The genetic-algorithm baseline.
    Ga,
}

crate::named_choices!(Method, "rfc or ga", {
    Method::Rfc => "rfc",
    Method::Ga => "ga",
});

/// Plan `problem` with `method`; the planner's random choices come from `seed` alone, so
/// a plan is reproducible whatever thread runs it. `opts` are validated by their type
/// ([`PlannerOptions::validated`]).
pub fn plan<M: Module>(
    chain: &Chain<M>,
    checker: &dyn ValidityChecker,
    problem: &Problem<M::Pose>,
    opts: &ValidOptions,
    method: Method,
    seed: u64,
) -> Plan<M::Pose> {
    plan_weighted(chain, checker, None, problem, opts, method, seed)
}

/// [`plan`] with a dynamics cost (`--dynamics-weight`) in the sub-sub-problems' scores:
/// RFC scores every attempt's result by distance + weight x cost and keeps the least
/// among those that get closer (so it makes all `1 + rfc_restarts` attempts); GA adds it
/// to every chromosome's fitness.
pub fn plan_weighted<M: Module>(
    chain: &Chain<M>,
    checker: &dyn ValidityChecker,
    dynamics: Option<motion::Dynamics<'_>>,
    problem: &Problem<M::Pose>,
    opts: &ValidOptions,
    method: Method,
    seed: u64,
) -> Plan<M::Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    match method {
        Method::Rfc => motion::plan_with_dynamics(
            chain,
            checker,
            dynamics,
            problem,
            opts,
            &mut Rfc {
                restarts: opts.rfc_restarts,
                ..Rfc::default()
            },
            &mut rng,
        ),
        Method::Ga => motion::plan_with_dynamics(
            chain,
            checker,
            dynamics,
            problem,
            &opts.for_baseline(),
            &mut Ga {
                opts: opts.ga,
                ..Ga::default()
            },
            &mut rng,
        ),
    }
}
