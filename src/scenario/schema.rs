//! What a scenario file says: this arm, these obstacles, this path, these planner and
//! twin settings, these outputs, and what the run is expected to show. TOML, unknown keys
//! rejected, a documented default per field, units in key names.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::collision::{CheckMode, ObstacleField};
use crate::planner::{Method, PlannerOptions, TbtOptions};

/// A scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name of the run (recordings/<name>.rrd, out/<name>.json).
    pub name: String,
    /// URDF model, relative to the scenario file's folder.
    pub model: String,
    /// Start configuration (default: all extended, 88...8).
    #[serde(default)]
    pub start: Option<String>,
    /// What to reach (default: no plan, e.g. a twin-only scenario).
    #[serde(default)]
    pub target: Option<Target>,
    #[serde(default)]
    pub obstacles: ObstacleField,
    #[serde(default)]
    pub planner: PlannerSection,
    #[serde(default)]
    pub twin: TwinSection,
    #[serde(default)]
    pub outputs: Outputs,
    #[serde(default)]
    pub expect: Expect,
}

/// The trajectory's end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum Target {
    /// The end-frame of a configuration.
    Config(String),
    /// A frame: position in metres, orientation as roll-pitch-yaw in radians (planar arms
    /// use position [x, 0, z] and pitch -theta).
    Frame {
        position_m: [f64; 3],
        rpy_rad: [f64; 3],
    },
    /// The paper's random real problem with this seed (section 4.4).
    RandomProblem(u64),
}

/// Which planner runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum PlannerChoice {
    #[default]
    Rfc,
    Ga,
    Both,
}

impl PlannerChoice {
    pub fn methods(&self) -> Vec<Method> {
        match self {
            PlannerChoice::Rfc => vec![Method::Rfc],
            PlannerChoice::Ga => vec![Method::Ga],
            PlannerChoice::Both => vec![Method::Rfc, Method::Ga],
        }
    }
}

impl PlannerSection {
    /// The planner options these settings give (validate them before planning).
    pub fn options(&self) -> PlannerOptions {
        PlannerOptions {
            precision_frames: self.precision_frames,
            ramp: self.ramp,
            allowable_error: self.allowable_error,
            collision_weight: self.collision_weight,
            tbt: TbtOptions {
                iterations_per_module: self.tbt_iterations_per_module,
                w_rot_m_per_rad: self.w_rot_m_per_rad,
                ik: self.ik,
                pending: self.pending,
            },
            passes: self.ik.default_passes(),
            rfc_restarts: self.rfc_restarts,
            via_levels: self.via_levels,
            ..PlannerOptions::default()
        }
    }
}

/// Planner settings (defaults: the paper's Table I settings and dahm's documented ones).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerSection {
    /// rfc | ga | both (default: rfc).
    pub method: PlannerChoice,
    /// Precision frames including both ends, 2..=1000 (default: 2).
    pub precision_frames: usize,
    /// Changeable-module increment, 1..=1000 (default: 2).
    pub ramp: usize,
    /// Allowable error (the paper's epsilon) in the frame metric, 0..=1000 (default: 0.005).
    pub allowable_error: f64,
    /// Angle weight of the frame distance, 0..=1000 m/rad (default: 0.05).
    pub w_rot_m_per_rad: f64,
    /// W of E = D + W C and F = D + W C, 0..=1000 (default: 10).
    pub collision_weight: f64,
    /// Two-by-two iterations per changeable module, 1..=1000 (default: 2).
    pub tbt_iterations_per_module: usize,
    /// Inverse kinematics: tables | two_by_two (the paper's) | multi (K modules a step,
    /// Motahari 2024) (default: tables). The ramp runs 3 passes with tables and 1 (the
    /// paper) with the others.
    pub ik: crate::planner::Ik,
    /// Modules searched together per step with `ik = "multi"`, 2..=4 (default: 3).
    pub pending: usize,
    /// Seed of the planner (default: 1).
    pub seed: u64,
    /// certified (the default: never misses a collision) | exact (the certified grid, its
    /// collisions confirmed by the exact checker) | paper (the paper's checker).
    pub collision_mode: CheckMode,
    /// Grid cells per axis, at most 256 in 3D and 1024 in 2D (default: 4 x modules,
    /// capped there).
    pub cells_per_axis: Option<usize>,
    /// Extra RFC attempts, 0..=100 (default: 2; 0 = the paper).
    pub rfc_restarts: usize,
    /// Audit the plan's changes with the exact checker (default: true).
    pub exact_audit: bool,
    /// Levels of via configurations in every commanded change, 0..=4 (default: 0; the
    /// flag `--via-levels`).
    pub via_levels: usize,
}

impl Default for PlannerSection {
    /// The planner's own defaults ([`PlannerOptions::default`], the flags' too).
    fn default() -> Self {
        let o = PlannerOptions::default();
        Self {
            method: PlannerChoice::Rfc,
            precision_frames: o.precision_frames,
            ramp: o.ramp,
            allowable_error: o.allowable_error,
            w_rot_m_per_rad: o.tbt.w_rot_m_per_rad,
            collision_weight: o.collision_weight,
            tbt_iterations_per_module: o.tbt.iterations_per_module,
            ik: o.tbt.ik,
            pending: o.tbt.pending,
            seed: 1,
            collision_mode: CheckMode::default(),
            cells_per_axis: None,
            rfc_restarts: o.rfc_restarts,
            exact_audit: true,
            via_levels: o.via_levels,
        }
    }
}

/// A twin change to simulate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TwinTransition {
    pub from: String,
    pub to: String,
    /// Simulated time, 0.01..=600 s (default: 2.5 x the calibrated stroke time).
    #[serde(default)]
    pub duration_s: Option<f64>,
}

/// Twin settings (default: no twin run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields, default)]
pub struct TwinSection {
    /// Simulate this change (twin.transition = { from = "333", to = "666" }).
    pub transition: Option<TwinTransition>,
    /// Execute the plan in the twin and audit it against the obstacles (default: false).
    pub execute_plan: bool,
    /// What integrates the arm: "reduced" (default; the converged model) or "rapier"
    /// (rapier3d at its default 32 x 1 solver iterations).
    pub engine: crate::twin::Engine,
}

/// Outputs (defaults: recording recordings/<name>.rrd, JSON out/<name>.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Outputs {
    /// Write the rerun recording (default: true).
    pub recording: bool,
    /// Write the JSON result (default: true).
    pub json: bool,
    /// Write the SVG plots (default: true).
    pub plots: bool,
}

impl Default for Outputs {
    fn default() -> Self {
        Self {
            recording: true,
            json: true,
            plots: true,
        }
    }
}

/// What the run must show; checked by `dahm run` (exit 1 when violated) and the
/// regression tests. Every field is optional.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Expect {
    /// exact | approximate | invalid_start | infeasible.
    pub status: Option<String>,
    pub error1_max: Option<f64>,
    pub error2_max: Option<f64>,
    /// Every commanded change collision-free by the exact checker.
    pub exact_collision_free: Option<bool>,
    /// Twin: every moving cylinder's max deviation (fraction of stroke) below this.
    pub twin_max_dev_max: Option<f64>,
    /// Twin: module 1 deviates most, cylinder 2 most in each module and starts last.
    pub twin_paper_orderings: Option<bool>,
    /// Twin audit: no change touches an obstacle.
    pub twin_contact_free: Option<bool>,
}
