//! Planner settings and their one validation: every front end (flags, scenario files, the
//! twin's trace) builds a [`PlannerOptions`] and calls [`PlannerOptions::validate`], so
//! one set of bounds holds everywhere and a bad value is a typed error naming its field.

use super::metrics::ErrorSampling;
use super::tbt::TbtOptions;

/// Default extra RFC attempts from random configurations (0 = the paper).
pub const DEFAULT_RFC_RESTARTS: usize = 2;

/// Largest number of precision frames, ramp, two-by-two iterations per module, passes
/// and RFC restarts accepted: each multiplies the planning work, and beyond these a
/// plan takes minutes (precision frames) or gains nothing measurable.
pub const MAX_PRECISION_FRAMES: usize = 1000;
pub const MAX_RAMP: usize = 1000;
pub const MAX_TBT_ITERATIONS_PER_MODULE: usize = 1000;
pub const MAX_PASSES: usize = 100;
pub const MAX_RFC_RESTARTS: usize = 100;

/// Planner settings shared by RFC and GA.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerOptions {
    /// Number of precision frames including both ends (default: 2).
    pub precision_frames: usize,
    /// Increment of the changeable-module count per sub-sub-problem (default: 2).
    pub ramp: usize,
    /// Allowable error epsilon in the frame metric (default: 0.005).
    pub allowable_error: f64,
    /// Weight W of a collision in the costs E = D + W C and F = D + W C (default: 10).
    pub collision_weight: f64,
    pub tbt: TbtOptions,
    pub sampling: ErrorSampling,
    /// Passes of the ramp per sub-problem (default: the IK's, [`super::Ik::default_passes`]:
    /// 1 with two-by-two, the paper's algorithm, 3 with tables); a further pass runs
    /// only while the previous one got closer.
    pub passes: usize,
    /// Extra RFC attempts from random configurations when an attempt finds no closer
    /// collision-free change (default: 2; 0 = the paper).
    pub rfc_restarts: usize,
    /// Re-solves of a sub-problem that ends farther than `retry_error_m` (default: 2).
    pub sub_problem_retries: usize,
    /// Distance beyond which a sub-problem counts as lost and is re-solved (default:
    /// 0.05, one nominal module length).
    pub retry_error_m: f64,
    /// The GA baseline's settings (paper, section 4.3).
    pub ga: GaOptions,
}

impl Default for PlannerOptions {
    fn default() -> Self {
        Self {
            precision_frames: 2,
            ramp: 2,
            allowable_error: 0.005,
            collision_weight: 10.0,
            tbt: TbtOptions::default(),
            sampling: ErrorSampling::default(),
            passes: super::Ik::default().default_passes(),
            rfc_restarts: DEFAULT_RFC_RESTARTS,
            sub_problem_retries: 2,
            retry_error_m: 0.05,
            ga: GaOptions::default(),
        }
    }
}

/// A planner setting, by the names the command line and scenario files give it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerField {
    PrecisionFrames,
    Ramp,
    AllowableError,
    WRot,
    CollisionWeight,
    TbtIterations,
    Pending,
    Passes,
    RfcRestarts,
}

impl PlannerField {
    /// The command-line flag (`--precision-frames`).
    pub fn flag(self) -> &'static str {
        match self {
            PlannerField::PrecisionFrames => "--precision-frames",
            PlannerField::Ramp => "--ramp",
            PlannerField::AllowableError => "--epsilon",
            PlannerField::WRot => "--w-rot",
            PlannerField::CollisionWeight => "--collision-weight",
            PlannerField::TbtIterations => "--tbt-iterations",
            PlannerField::Pending => "--pending",
            PlannerField::Passes => "--passes",
            PlannerField::RfcRestarts => "--rfc-restarts",
        }
    }

    /// The scenario key (`planner.precision_frames`).
    pub fn key(self) -> &'static str {
        match self {
            PlannerField::PrecisionFrames => "planner.precision_frames",
            PlannerField::Ramp => "planner.ramp",
            PlannerField::AllowableError => "planner.allowable_error",
            PlannerField::WRot => "planner.w_rot_m_per_rad",
            PlannerField::CollisionWeight => "planner.collision_weight",
            PlannerField::TbtIterations => "planner.tbt_iterations_per_module",
            PlannerField::Pending => "planner.pending",
            PlannerField::Passes => "planner.passes",
            PlannerField::RfcRestarts => "planner.rfc_restarts",
        }
    }
}

/// A planner setting out of its bounds. Displays with the scenario key; front ends that
/// speak flags use [`OptionsError::with_name`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", self.with_name(self.field.key()))]
pub struct OptionsError {
    pub field: PlannerField,
    /// What was expected, e.g. `at least 2` or `a number in 0..=1000`.
    pub expected: String,
    pub found: String,
}

impl OptionsError {
    /// The one-line message under another name for the field.
    pub fn with_name(&self, name: &str) -> String {
        format!("{name}: expected {}, found {}", self.expected, self.found)
    }
}

fn count_in(field: PlannerField, v: usize, lo: usize, hi: usize) -> Result<(), OptionsError> {
    if (lo..=hi).contains(&v) {
        return Ok(());
    }
    let expected = if v < lo {
        format!("at least {lo}")
    } else {
        format!("at most {hi}")
    };
    Err(OptionsError {
        field,
        expected,
        found: v.to_string(),
    })
}

/// Largest allowable error, rotation weight and collision weight: far beyond any arm's
/// case space (metres) and any useful weighting, short of values that make every plan
/// trivially done.
pub const MAX_WEIGHT: f64 = 1e3;

fn finite_nonneg(field: PlannerField, v: f64) -> Result<(), OptionsError> {
    if v.is_finite() && (0.0..=MAX_WEIGHT).contains(&v) {
        Ok(())
    } else {
        Err(OptionsError {
            field,
            expected: "a number in 0..=1000".into(),
            found: crate::diagnostics::Number(v).to_string(),
        })
    }
}

impl PlannerOptions {
    /// Check every user-settable field against the one set of bounds.
    pub fn validate(&self) -> Result<(), OptionsError> {
        use PlannerField as F;
        count_in(
            F::PrecisionFrames,
            self.precision_frames,
            2,
            MAX_PRECISION_FRAMES,
        )?;
        count_in(F::Ramp, self.ramp, 1, MAX_RAMP)?;
        finite_nonneg(F::AllowableError, self.allowable_error)?;
        finite_nonneg(F::WRot, self.tbt.w_rot_m_per_rad)?;
        finite_nonneg(F::CollisionWeight, self.collision_weight)?;
        count_in(
            F::TbtIterations,
            self.tbt.iterations_per_module,
            1,
            MAX_TBT_ITERATIONS_PER_MODULE,
        )?;
        count_in(F::Pending, self.tbt.pending, 2, super::tbt::MAX_PENDING)?;
        count_in(F::Passes, self.passes, 1, MAX_PASSES)?;
        count_in(F::RfcRestarts, self.rfc_restarts, 0, MAX_RFC_RESTARTS)?;
        Ok(())
    }

    /// These options, validated.
    pub fn validated(self) -> Result<Self, OptionsError> {
        self.validate().map(|()| self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_each_bound_names_its_field() {
        assert_eq!(PlannerOptions::default().validate(), Ok(()));
        let e = PlannerOptions {
            precision_frames: 1,
            ..PlannerOptions::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "planner.precision_frames: expected at least 2, found 1"
        );
        assert_eq!(
            e.with_name(e.field.flag()),
            "--precision-frames: expected at least 2, found 1"
        );
        let e = PlannerOptions {
            ramp: MAX_RAMP + 1,
            ..PlannerOptions::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "planner.ramp: expected at most 1000, found 1001"
        );
        let mut nan = PlannerOptions::default();
        nan.tbt.w_rot_m_per_rad = f64::NAN;
        assert_eq!(
            nan.validate().unwrap_err().to_string(),
            "planner.w_rot_m_per_rad: expected a number in 0..=1000, found NaN"
        );
        let passes = PlannerOptions {
            passes: 0,
            ..PlannerOptions::default()
        };
        assert_eq!(passes.validate().unwrap_err().field, PlannerField::Passes);
    }
}

/// GA settings (paper, section 4.3; MATLAB defaults where the paper is silent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaOptions {
    /// Population size (paper: 10).
    pub population: usize,
    /// Generations (paper: 100).
    pub generations: usize,
    /// Elite children per generation (paper: 2).
    pub elite: usize,
    /// Fraction of non-elite children made by crossover (paper: 0.8).
    pub crossover_fraction: f64,
    /// Per-bit mutation probability (MATLAB mutationuniform default: 0.01).
    pub mutation_rate: f64,
    /// Generations without improvement that end the run (MATLAB default: 50).
    pub stall_generations: usize,
}

impl Default for GaOptions {
    fn default() -> Self {
        Self {
            population: 10,
            generations: 100,
            elite: 2,
            crossover_fraction: 0.8,
            mutation_rate: 0.01,
            stall_generations: 50,
        }
    }
}
