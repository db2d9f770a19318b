//! Planners: two-by-two IK, RFC and the GA baseline inside the paper's precision-frame
//! decomposition, error measures, random problems and the benchmark harness.

pub mod bench;
pub mod ga;
pub mod metrics;
pub mod motion;
pub mod problem;
pub mod rfc;
pub mod tbt;

pub use ga::{Ga, GaOptions};
pub use metrics::{DistanceParts, ErrorSampling, PlanErrors};
pub use motion::{
    Plan, PlanContext, PlanStatus, PlannerOptions, SubProblemReport, SubSubSolver, evaluate, plan,
};
pub use problem::{Problem, random_real_problem};
pub use rfc::{Rfc, rfc_reach};
pub use tbt::{TbtOptions, TbtResult, two_by_two};
