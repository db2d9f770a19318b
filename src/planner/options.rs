//! Planner settings and their one validation: every front end (flags, scenario files, the
//! twin's trace) builds a [`PlannerOptions`] and turns it into [`ValidOptions`] with
//! [`PlannerOptions::validated`], the only type [`super::plan`] takes, so one set of
//! bounds holds everywhere, no plan runs on an unchecked value, and a bad value is a
//! typed error naming its field.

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
/// Largest number of sub-problem re-solves, GA population and GA generations: each
/// multiplies the planning work as the bounds above do.
pub const MAX_SUB_PROBLEM_RETRIES: usize = 100;
pub const MAX_GA_POPULATION: usize = 10_000;
pub const MAX_GA_GENERATIONS: usize = 100_000;

/// A sub-problem ending farther than this from its precision frame is lost (one nominal
/// module length): the GA baseline re-solves only those.
pub const LOST_SUB_PROBLEM_M: f64 = 0.05;
/// Re-solves of a lost sub-problem the GA baseline makes at most.
pub const BASELINE_SUB_PROBLEM_RETRIES: usize = 2;

/// Planner settings shared by RFC and GA.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerOptions {
    /// Number of precision frames including both ends (default: 2).
    pub precision_frames: usize,
    /// Increment of the changeable-module count per sub-sub-problem (default: 2).
    pub ramp: usize,
    /// Allowable error (the paper's epsilon) in the frame metric, m + w_rot rad (default:
    /// 0.005). One name everywhere: this field, the scenario key `planner.allowable_error`
    /// and the flag `--allowable-error`.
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
    /// Re-solves of a sub-problem that ends outside the allowable error and farther than
    /// `retry_error_m`, each from the sub-problem's start with the ramp starting at more
    /// changeable modules (default: 6). They cost time only on sub-problems that failed.
    pub sub_problem_retries: usize,
    /// Distance a sub-problem must end beyond (besides outside the allowable error) to be
    /// re-solved (default: 0, every sub-problem outside the allowable error;
    /// [`LOST_SUB_PROBLEM_M`] re-solves only lost ones, as the GA baseline does).
    pub retry_error_m: f64,
    /// The GA baseline's settings (paper, section 4.3).
    pub ga: GaOptions,
    /// With the tables IK, search the end of a sub-problem that ends outside the
    /// allowable error once more (every pair of modules above the table, then random
    /// kicks, [`super::ik::table_polish`]), keeping only ends the change to is valid
    /// (default: true; `--no-polish`). RFC only: [`super::plan`] runs the GA baseline
    /// without it, as the paper's GA.
    pub polish: bool,
    /// Judge the changes of a sub-problem's re-solves by the checker's escalated
    /// verdict ([`crate::collision::ValidityChecker::check_motion_escalated`]: the
    /// certified grid's collisions confirmed by the exact checker), where a pocket the
    /// inflated sweep closes is often the only way to the frame (default: true; the GA
    /// baseline runs without it, and checkers without an escalation ignore it).
    pub escalate_resolves: bool,
    /// Levels of via configurations in every commanded change, 0..=4 (default: 0, the
    /// changes as the sub-sub-problems propose them): each change is split at the
    /// configuration whose larger frame displacement from its ends is least, when that
    /// shrinks it to [`super::motion::VIA_SHRINK`] of the whole and the checker passes
    /// both halves, `via_levels` deep ([`super::motion::with_vias`]). Smaller changes
    /// leave the constant-speed path less under the arm's dynamics (README, "Plans
    /// chosen for their dynamics").
    pub via_levels: usize,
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
            sub_problem_retries: 6,
            retry_error_m: 0.0,
            ga: GaOptions::default(),
            polish: true,
            escalate_resolves: true,
            via_levels: 0,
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
    ViaLevels,
    SubProblemRetries,
    RetryError,
    GaPopulation,
    GaGenerations,
    GaElite,
    GaCrossoverFraction,
    GaMutationRate,
    GaStallGenerations,
}

impl PlannerField {
    /// The command-line flag (`--precision-frames`).
    pub fn flag(self) -> &'static str {
        match self {
            PlannerField::PrecisionFrames => "--precision-frames",
            PlannerField::Ramp => "--ramp",
            PlannerField::AllowableError => "--allowable-error",
            PlannerField::WRot => "--w-rot",
            PlannerField::CollisionWeight => "--collision-weight",
            PlannerField::TbtIterations => "--tbt-iterations",
            PlannerField::Pending => "--pending",
            PlannerField::Passes => "--passes",
            PlannerField::RfcRestarts => "--rfc-restarts",
            PlannerField::ViaLevels => "--via-levels",
            // Settings no flag sets: their field names.
            other => other.field_name(),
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
            PlannerField::ViaLevels => "planner.via_levels",
            other => other.field_name(),
        }
    }

    /// The field of [`PlannerOptions`] (`sub_problem_retries`, `ga.population`), for the
    /// settings only a library caller sets.
    pub fn field_name(self) -> &'static str {
        match self {
            PlannerField::PrecisionFrames => "precision_frames",
            PlannerField::Ramp => "ramp",
            PlannerField::AllowableError => "allowable_error",
            PlannerField::WRot => "tbt.w_rot_m_per_rad",
            PlannerField::CollisionWeight => "collision_weight",
            PlannerField::TbtIterations => "tbt.iterations_per_module",
            PlannerField::Pending => "tbt.pending",
            PlannerField::Passes => "passes",
            PlannerField::RfcRestarts => "rfc_restarts",
            PlannerField::ViaLevels => "via_levels",
            PlannerField::SubProblemRetries => "sub_problem_retries",
            PlannerField::RetryError => "retry_error_m",
            PlannerField::GaPopulation => "ga.population",
            PlannerField::GaGenerations => "ga.generations",
            PlannerField::GaElite => "ga.elite",
            PlannerField::GaCrossoverFraction => "ga.crossover_fraction",
            PlannerField::GaMutationRate => "ga.mutation_rate",
            PlannerField::GaStallGenerations => "ga.stall_generations",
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

/// Most via levels: up to 15 vias a change (a fourth level already adds little, README).
pub const MAX_VIA_LEVELS: usize = 4;

/// `v` in `0..=hi` (NaN and infinities are not).
fn number_in(field: PlannerField, v: f64, hi: f64) -> Result<(), OptionsError> {
    if (0.0..=hi).contains(&v) {
        Ok(())
    } else {
        Err(OptionsError {
            field,
            expected: format!("a number in 0..={hi}"),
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
        number_in(F::AllowableError, self.allowable_error, MAX_WEIGHT)?;
        number_in(F::WRot, self.tbt.w_rot_m_per_rad, MAX_WEIGHT)?;
        number_in(F::CollisionWeight, self.collision_weight, MAX_WEIGHT)?;
        count_in(
            F::TbtIterations,
            self.tbt.iterations_per_module,
            1,
            MAX_TBT_ITERATIONS_PER_MODULE,
        )?;
        count_in(F::Pending, self.tbt.pending, 2, super::tbt::MAX_PENDING)?;
        count_in(F::Passes, self.passes, 1, MAX_PASSES)?;
        count_in(F::RfcRestarts, self.rfc_restarts, 0, MAX_RFC_RESTARTS)?;
        count_in(F::ViaLevels, self.via_levels, 0, MAX_VIA_LEVELS)?;
        count_in(
            F::SubProblemRetries,
            self.sub_problem_retries,
            0,
            MAX_SUB_PROBLEM_RETRIES,
        )?;
        number_in(F::RetryError, self.retry_error_m, MAX_WEIGHT)?;
        let ga = &self.ga;
        count_in(F::GaPopulation, ga.population, 2, MAX_GA_POPULATION)?;
        count_in(F::GaGenerations, ga.generations, 1, MAX_GA_GENERATIONS)?;
        // The elite are copied from the population, so there must be room for them and
        // for at least one child.
        count_in(F::GaElite, ga.elite, 0, ga.population - 1)?;
        number_in(F::GaCrossoverFraction, ga.crossover_fraction, 1.0)?;
        number_in(F::GaMutationRate, ga.mutation_rate, 1.0)?;
        count_in(
            F::GaStallGenerations,
            ga.stall_generations,
            1,
            MAX_GA_GENERATIONS,
        )?;
        Ok(())
    }

    /// These options, validated: the only way to a [`ValidOptions`].
    pub fn validated(self) -> Result<ValidOptions, OptionsError> {
        self.validate().map(|()| ValidOptions(self))
    }
}

/// Planner options that passed [`PlannerOptions::validate`]. Built only by
/// [`PlannerOptions::validated`] (and [`Default`], the defaults being valid, a test
/// says so); read through `Deref`. A change goes back through `validated`:
/// `PlannerOptions { ramp: 4, ..*opts }.validated()`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ValidOptions(PlannerOptions);

impl ValidOptions {
    /// The options the GA baseline runs with, as the paper's GA: no tables polish, and
    /// only lost sub-problems (farther than [`LOST_SUB_PROBLEM_M`]) re-solved, at most
    /// [`BASELINE_SUB_PROBLEM_RETRIES`] times, by the plain verdict (all only narrow
    /// what passed validation).
    pub fn for_baseline(self) -> Self {
        ValidOptions(PlannerOptions {
            polish: false,
            escalate_resolves: false,
            retry_error_m: self.0.retry_error_m.max(LOST_SUB_PROBLEM_M),
            sub_problem_retries: self.0.sub_problem_retries.min(BASELINE_SUB_PROBLEM_RETRIES),
            ..self.0
        })
    }
}

impl std::ops::Deref for ValidOptions {
    type Target = PlannerOptions;
    fn deref(&self) -> &PlannerOptions {
        &self.0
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

    #[test]
    fn the_settings_no_flag_sets_are_checked_too() {
        let d = PlannerOptions::default();
        let retry = PlannerOptions {
            retry_error_m: -1.0,
            ..d
        };
        assert_eq!(
            retry.validate().unwrap_err().to_string(),
            "retry_error_m: expected a number in 0..=1000, found -1"
        );
        let retries = PlannerOptions {
            sub_problem_retries: MAX_SUB_PROBLEM_RETRIES + 1,
            ..d
        };
        assert_eq!(
            retries.validate().unwrap_err().field,
            PlannerField::SubProblemRetries
        );
        let ga = |ga: GaOptions| PlannerOptions { ga, ..d }.validate().unwrap_err();
        assert_eq!(
            ga(GaOptions {
                elite: d.ga.population,
                ..d.ga
            })
            .to_string(),
            "ga.elite: expected at most 9, found 10"
        );
        assert_eq!(
            ga(GaOptions {
                mutation_rate: f64::NAN,
                ..d.ga
            })
            .to_string(),
            "ga.mutation_rate: expected a number in 0..=1, found NaN"
        );
        assert_eq!(
            ga(GaOptions {
                population: 1,
                ..d.ga
            })
            .to_string(),
            "ga.population: expected at least 2, found 1"
        );
        assert_eq!(*ValidOptions::default(), PlannerOptions::default());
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
