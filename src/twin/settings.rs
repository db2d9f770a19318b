//! The twin's simulation settings and the choice of engine, validated in one place.
//!
//! Two engines integrate the same arm (`twin::model`): the **reduced** engine (the nine,
//! or 3 n, cylinder lengths as coordinates, closures exact, every impulse problem solved
//! to convergence; `twin::reduced`) is the default, because it is the model solved to
//! convergence: the rapier world in double precision at 256 x 16 solver passes is within
//! 0.43 points of stroke and 2 ms of it on 23 transitions (`docs/twin-fidelity.md`).
//! The **rapier** engine (every link a rapier3d rigid body, every joint and closure an
//! impulse joint; `twin::rapier`) is the user's second engine and the cross-check; its
//! projected Gauss-Seidel solver converges with its substeps, so its default substeps are
//! chosen for a stated accuracy against the converged model ([`RAPIER_DEFAULT_ACCURACY`]).
//! Measured 2026-12-16 (`dahm bench twin --compare 20 --converged 256 --converged-pgs 16`
//! in an `f64-physics` build): the reduced engine within 0.43 points and 2 ms of rapier at
//! 256 x 16 in f64 on all 23 transitions (medians 0.06 points, 1 ms); rapier at 32 x 1
//! within 2.78 points and 34 ms of it (f64), 2.94 points and 24 ms of the reduced engine
//! (f32).

/// What integrates the arm's bodies.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum Engine {
    /// The cylinder lengths as coordinates (`twin::reduced`): the same bodies, joints,
    /// cylinders and friction, closures exact, impulses solved to 1e-12 N s.
    #[default]
    Reduced,
    /// Every link a rapier3d rigid body, every joint and closure an impulse joint
    /// (`twin::rapier`), solved by rapier's projected Gauss-Seidel.
    Rapier,
}

crate::named_choices!(Engine, "reduced or rapier", {
    Engine::Reduced => "reduced",
    Engine::Rapier => "rapier",
});

/// The floating-point type of the rapier world: `f32` (rapier3d), or `f64` in a build
/// with the `f64-physics` feature (rapier3d-f64). Beyond about 64 substeps per 1 ms
/// an f32 world stops converging: a substep's motion of a slowly starting piston falls
/// below the last place of its position (docs/twin-fidelity.md).
#[cfg(not(feature = "f64-physics"))]
pub const RAPIER_PRECISION: &str = "f32";
#[cfg(feature = "f64-physics")]
pub const RAPIER_PRECISION: &str = "f64";

/// Substeps per 1 ms step of the reduced engine by default.
pub const REDUCED_DEFAULT_SUBSTEPS: usize = 1;

/// Solver iterations (substeps) per 1 ms step of the rapier engine by default: the
/// fewest of the measured 8, 16, 32, 64, 128 and 256 whose f32 world comes within 3
/// points of stroke of the converged model on all 23 compared transitions (8, the
/// settings of every result before the reduced engine became the default, is 14 points
/// and 178 ms away).
pub const RAPIER_DEFAULT_SOLVER_ITERATIONS: usize = 32;

/// What the rapier engine's default settings give against the converged model, as
/// `dahm bench twin` measured it (docs/twin-fidelity.md): worst and median, over the
/// 23 compared transitions, of the largest per-cylinder difference of max deviation and
/// of start delay.
pub const RAPIER_DEFAULT_ACCURACY: &str = "within 3 points of stroke and 35 ms of the converged model on the 23 compared transitions (medians 0.6 points, 7 ms)";

/// Simulation settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwinSettings {
    /// Rigid-body step (default: 1 ms, 1 kHz).
    pub dt_s: f64,
    /// Pneumatic sub-steps per rigid-body step (default: 20).
    pub pneumatic_substeps: usize,
    /// Substeps per step: rapier's solver iterations (default 32), or the reduced
    /// engine's substeps (default 1).
    pub solver_iterations: usize,
    /// Rapier only: PGS iterations inside each solver iteration (default: 1).
    pub pgs_iterations: usize,
    /// Rapier only: warm-start the impulse joints from the previous step (default: false).
    pub warmstart_joints: bool,
    /// Rapier only: stabilization (unbiased relax) iterations inside each solver
    /// iteration (rapier's default: 1; 0 skips the relax pass).
    pub stabilization_iterations: usize,
    /// Gravity along -z, m/s^2 (default: 9.81).
    pub gravity_m_per_s2: f64,
    /// What integrates the arm (default: the reduced engine).
    pub engine: Engine,
}

impl TwinSettings {
    /// The default settings of `engine`.
    pub fn of(engine: Engine) -> Self {
        Self {
            dt_s: 1e-3,
            pneumatic_substeps: 20,
            solver_iterations: match engine {
                Engine::Reduced => REDUCED_DEFAULT_SUBSTEPS,
                Engine::Rapier => RAPIER_DEFAULT_SOLVER_ITERATIONS,
            },
            pgs_iterations: 1,
            warmstart_joints: false,
            stabilization_iterations: 1,
            gravity_m_per_s2: 9.81,
            engine,
        }
    }

    /// The rapier engine at `solver_iterations` x `pgs_iterations`, otherwise its defaults.
    pub fn rapier(solver_iterations: usize, pgs_iterations: usize) -> Self {
        Self {
            solver_iterations,
            pgs_iterations,
            ..Self::of(Engine::Rapier)
        }
    }

    /// The settings as structured JSON (what results record as their provenance).
    pub fn json(&self) -> serde_json::Value {
        let mut j = serde_json::json!({
            "engine": self.engine.name(),
            "dt_s": self.dt_s,
            "pneumatic_substeps": self.pneumatic_substeps,
            "gravity_m_per_s2": self.gravity_m_per_s2,
        });
        match self.engine {
            Engine::Reduced => j["substeps"] = self.solver_iterations.into(),
            Engine::Rapier => {
                j["solver_iterations"] = self.solver_iterations.into();
                j["pgs_iterations"] = self.pgs_iterations.into();
                j["warmstart_joints"] = self.warmstart_joints.into();
                j["stabilization_iterations"] = self.stabilization_iterations.into();
                j["precision"] = RAPIER_PRECISION.into();
            }
        }
        j
    }

    /// A rough CPU cost of one simulated second of an `modules`-module arm on one core, s:
    /// measured on the development machine by `dahm bench twin-scaling` (the reduced
    /// engine 6 µs plus 3.1 µs per module per 1 ms substep: 18 µs at 3 modules, 61 at
    /// 20, 160 at 50; rapier 14 µs per solver iteration of one pass of the 3-module arm,
    /// each further pass half that, growing with the modules). For saying the work before
    /// it starts, not for results.
    pub fn cpu_s_per_simulated_s(&self, modules: usize) -> f64 {
        let scale = modules.max(1) as f64 / 3.0;
        let per_step_s = match self.engine {
            Engine::Reduced => {
                (6e-6 + 3.1e-6 * modules.max(1) as f64) * self.solver_iterations as f64
            }
            Engine::Rapier => {
                14e-6
                    * self.solver_iterations as f64
                    * (1.0 + 0.5 * (self.pgs_iterations as f64 - 1.0))
                    * scale
            }
        };
        per_step_s / self.dt_s
    }

    /// One line: the engine and the settings that matter for it.
    pub fn describe(&self) -> String {
        let engine = match self.engine {
            Engine::Reduced => format!(
                "reduced engine, {} substep(s) per {} ms",
                self.solver_iterations,
                self.dt_s * 1e3
            ),
            Engine::Rapier => format!(
                "rapier engine ({RAPIER_PRECISION}), {} x {} solver iterations per {} ms, relax {}, warm-start {}",
                self.solver_iterations,
                self.pgs_iterations,
                self.dt_s * 1e3,
                self.stabilization_iterations,
                self.warmstart_joints
            ),
        };
        if self.gravity_m_per_s2 == Self::default().gravity_m_per_s2 {
            engine
        } else {
            format!("{engine}, gravity {} m/s^2", self.gravity_m_per_s2)
        }
    }
}

impl Default for TwinSettings {
    /// The reduced engine's defaults.
    fn default() -> Self {
        Self::of(Engine::Reduced)
    }
}

/// A twin setting, by its command-line flag (or its field name where it has none).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SettingsField {
    Dt,
    PneumaticSubsteps,
    SolverIterations,
    PgsIterations,
    StabilizationIterations,
    Gravity,
}

impl SettingsField {
    pub fn flag(self) -> &'static str {
        match self {
            SettingsField::Dt => "dt_s",
            SettingsField::PneumaticSubsteps => "pneumatic_substeps",
            SettingsField::SolverIterations => "--solver-iterations",
            SettingsField::PgsIterations => "--pgs-iterations",
            SettingsField::StabilizationIterations => "--stabilization-iterations",
            SettingsField::Gravity => "gravity_m_per_s2",
        }
    }
}

/// A twin setting out of its bounds.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: expected {expected}, found {found}", field.flag())]
pub struct SettingsError {
    pub field: SettingsField,
    pub expected: &'static str,
    pub found: String,
}

impl TwinSettings {
    /// Check every field against its bounds: solver iterations 1..1024, PGS iterations
    /// 1..64 (the large ones for convergence studies of long arms), stabilization iterations 0..16, a step of 10 us..10 ms, 1..1000 pneumatic sub-steps, finite gravity.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let bad = |field, expected, found: String| {
            Err(SettingsError {
                field,
                expected,
                found,
            })
        };
        if !(1..=1024).contains(&self.solver_iterations) {
            return bad(
                SettingsField::SolverIterations,
                "1..1024",
                self.solver_iterations.to_string(),
            );
        }
        if !(1..=64).contains(&self.pgs_iterations) {
            return bad(
                SettingsField::PgsIterations,
                "1..64",
                self.pgs_iterations.to_string(),
            );
        }
        if self.stabilization_iterations > 16 {
            return bad(
                SettingsField::StabilizationIterations,
                "0..16",
                self.stabilization_iterations.to_string(),
            );
        }
        if !(self.dt_s.is_finite() && (1e-5..=1e-2).contains(&self.dt_s)) {
            return bad(SettingsField::Dt, "1e-5..1e-2 s", self.dt_s.to_string());
        }
        if !(1..=1000).contains(&self.pneumatic_substeps) {
            return bad(
                SettingsField::PneumaticSubsteps,
                "1..1000",
                self.pneumatic_substeps.to_string(),
            );
        }
        if !self.gravity_m_per_s2.is_finite() {
            return bad(
                SettingsField::Gravity,
                "a finite number",
                self.gravity_m_per_s2.to_string(),
            );
        }
        Ok(())
    }
}
