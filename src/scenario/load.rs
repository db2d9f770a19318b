//! Reading and validating scenario files: TOML syntax and types with file, line, column
//! and key; then values (NaN, negative lengths, codes against the model, grid cells,
//! ramp, obstacles inside the case space) so that a run never starts on bad input.

use std::path::{Path, PathBuf};

use super::schema::{Scenario, Target};
use crate::collision::{Grid, obstacles};
use crate::kinematics::Code;
use crate::model::{Arm, Model};
use crate::planner::ValidOptions;

/// A scenario that failed to load; one line naming file, place and problem.
#[derive(Debug, thiserror::Error)]
#[error("{file}{at}: {message}")]
pub struct ScenarioError {
    pub file: String,
    /// `:line:column` when known.
    pub at: String,
    pub message: String,
}

/// A validated scenario with its resolved model.
#[derive(Debug)]
pub struct Loaded {
    pub path: PathBuf,
    pub scenario: Scenario,
    pub model_path: PathBuf,
    pub model: Model,
    pub start: Code,
    /// The `[planner]` table as validated planner options.
    pub opts: ValidOptions,
}

fn err(path: &Path, at: String, message: impl Into<String>) -> ScenarioError {
    ScenarioError {
        file: path.display().to_string(),
        at,
        message: message.into(),
    }
}

/// Parse and validate a scenario file.
pub fn load(path: &Path) -> Result<Loaded, ScenarioError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| err(path, String::new(), format!("cannot read: {e}")))?;
    let scenario: Scenario = toml::from_str(&text).map_err(|e| {
        let at = e.span().map(|s| {
            let (l, c) = crate::diagnostics::line_column(&text, s.start);
            format!(":{l}:{c}")
        });
        err(
            path,
            at.unwrap_or_default(),
            crate::diagnostics::one_line(e.message()),
        )
    })?;
    validate(path, scenario)
}

fn validate(path: &Path, scenario: Scenario) -> Result<Loaded, ScenarioError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let model_path = dir.join(&scenario.model);
    if !model_path.exists() {
        return Err(err(
            path,
            String::new(),
            format!(
                "model: {:?} resolved against the scenario file's folder is {}, which does not exist",
                scenario.model,
                model_path.display()
            ),
        ));
    }
    let model = crate::model::load(&model_path)
        .map_err(|e| err(path, String::new(), format!("model: {e}")))?;
    let n = model.arm.module_count();
    let code = |key: &str, text: &str| {
        Code::parse_for(text, n).map_err(|e| err(path, String::new(), format!("{key}: {e}")))
    };
    let start = match &scenario.start {
        Some(s) => code("start", s)?,
        None => Code::uniform(n, 7),
    };
    match &scenario.target {
        Some(Target::Config(c)) => {
            code("target.config", c)?;
        }
        Some(Target::Frame {
            position_m,
            rpy_rad,
        }) => {
            if position_m.iter().chain(rpy_rad).any(|v| !v.is_finite()) {
                return Err(err(
                    path,
                    String::new(),
                    "target.frame: position_m and rpy_rad must be finite",
                ));
            }
        }
        Some(Target::RandomProblem(_)) | None => {}
    }
    let p = &scenario.planner;
    let opts = p
        .options()
        .validated()
        .map_err(|e| err(path, String::new(), e.to_string()))?;
    if let Some(0) = p.cells_per_axis {
        return Err(err(
            path,
            String::new(),
            "planner.cells_per_axis: expected at least 1 cell per axis, found 0",
        ));
    }
    let dim = match &model.arm {
        Arm::Planar(_) => 2,
        Arm::Spatial(_) => 3,
    };
    let cells = p
        .cells_per_axis
        .unwrap_or(crate::collision::grid::default_cells_per_axis(dim, n));
    let grid = Grid::new(dim, cells, model.arm.length_max_m())
        .map_err(|e| err(path, String::new(), format!("planner.cells_per_axis: {e}")))?;
    obstacles::validate(&scenario.obstacles, &grid)
        .map_err(|e| err(path, String::new(), format!("obstacles: {e}")))?;
    if let Some(t) = &scenario.twin.transition {
        if !matches!(model.arm, Arm::Spatial(_)) {
            return Err(err(
                path,
                String::new(),
                "twin.transition: the twin needs a 3-RPS model",
            ));
        }
        code("twin.transition.from", &t.from)?;
        code("twin.transition.to", &t.to)?;
        if let Some(d) = t.duration_s
            && !(d.is_finite() && (0.01..=600.0).contains(&d))
        {
            return Err(err(
                path,
                String::new(),
                format!(
                    "twin.transition.duration_s: expected 0.01..=600 s, found {}",
                    crate::diagnostics::Number(d)
                ),
            ));
        }
    }
    if scenario.twin.transition.is_none()
        && (scenario.expect.twin_max_dev_max.is_some()
            || scenario.expect.twin_paper_orderings.is_some())
    {
        return Err(err(
            path,
            String::new(),
            "expect.twin_max_dev_max / expect.twin_paper_orderings: need a twin.transition to check",
        ));
    }
    if scenario.expect.twin_contact_free.is_some() && !scenario.twin.execute_plan {
        return Err(err(
            path,
            String::new(),
            "expect.twin_contact_free: needs twin.execute_plan = true",
        ));
    }
    if let Some(m) = scenario
        .expect
        .error1_max
        .into_iter()
        .chain(scenario.expect.error2_max)
        .find(|v| !v.is_finite())
    {
        return Err(err(
            path,
            String::new(),
            format!(
                "expect: bounds must be finite, found {}",
                crate::diagnostics::Number(m)
            ),
        ));
    }
    if let Some(s) = &scenario.expect.status
        && !["exact", "approximate", "invalid_start", "infeasible"].contains(&s.as_str())
    {
        return Err(err(
            path,
            String::new(),
            format!(
                "expect.status: expected exact, approximate, invalid_start or infeasible, found {s:?}"
            ),
        ));
    }
    if scenario.name.is_empty()
        || !scenario
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(err(
            path,
            String::new(),
            format!(
                "name: expected letters, digits, '_' or '-', found {:?}",
                scenario.name
            ),
        ));
    }
    // The target frame must be a frame of this arm's kind.
    if let Some(Target::Frame { position_m, .. }) = &scenario.target
        && dim == 2
        && position_m[1].abs() > 1e-12
    {
        return Err(err(
            path,
            String::new(),
            "target.frame.position_m: a planar arm's frames have y = 0",
        ));
    }
    Ok(Loaded {
        path: path.to_owned(),
        scenario,
        model_path,
        model,
        start,
        opts,
    })
}
