//! Scenarios: a user's unit of work (arm, obstacles, path, planner and twin settings,
//! outputs, expectations) as a TOML file; `dahm run` executes them, the regression tests
//! run every file in `scenarios/`.

pub mod load;
pub mod run;
pub mod schema;

pub use load::{Loaded, ScenarioError, load};
pub use run::{ScenarioResult, run};
pub use schema::Scenario;

/// The JSON schema of scenario files.
pub fn json_schema() -> serde_json::Value {
    serde_json::to_value(schemars::schema_for!(Scenario)).unwrap_or_default()
}
