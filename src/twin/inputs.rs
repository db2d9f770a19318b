//! The twin's inputs — a 3-RPS URDF with `<dahm:cylinder>` declarations, the pneumatics
//! file beside it and the calibration beside that — loaded and cross-checked in one
//! place, so the CLI commands and the scenario runner build identical twins and report
//! the same one-line errors.

use std::path::{Path, PathBuf};

use std::sync::Arc;

use super::model::{TwinError, TwinModel};
use super::pneumatic::{CalibrationFile, FlowSettings, ParamsFileError, PneumaticsFile};
use super::settings::TwinSettings;
use super::state::Twin;
use crate::kinematics::Code;
use crate::model::{Arm, Model};

/// Twin inputs that do not fit together; one line naming the file at fault.
#[derive(Debug, thiserror::Error)]
pub enum InputsError {
    #[error("{}: the twin needs a 3-RPS arm, found {arm}", path.display())]
    NotSpatial { path: PathBuf, arm: String },
    #[error("{}: expected a <dahm:cylinder> on each of the {expected} prismatic joints, found {found}", path.display())]
    Cylinders {
        path: PathBuf,
        expected: usize,
        found: usize,
    },
    #[error(transparent)]
    File(#[from] ParamsFileError),
    #[error("{}: cylinder {joint} is bore {} rod {} stroke {} m in the URDF but {} {} {} m in the pneumatics file", path.display(), urdf[0], urdf[1], urdf[2], file[0], file[1], file[2])]
    Dimensions {
        path: PathBuf,
        joint: String,
        urdf: [f64; 3],
        file: [f64; 3],
    },
    #[error("{}: flow: expected {expected} [[flow]] entries with conductances in 1e-15..=1e-3 m^3/(s Pa)", path.display())]
    Flows { path: PathBuf, expected: usize },
    #[error("{}: stroke_time_s: expected above 0 and at most 30 s, found {}", path.display(), crate::diagnostics::Number(*found))]
    StrokeTime { path: PathBuf, found: f64 },
    #[error("{}: cannot read: no such file (run `dahm twin calibrate` first)", path.display())]
    NoCalibration { path: PathBuf },
    /// The model cannot be simulated (a link or joint the twin needs is missing).
    #[error("{}: {source}", path.display())]
    Model { path: PathBuf, source: TwinError },
}

/// What to do when the calibration file does not exist.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissingCalibration {
    /// Run with the pneumatics file's uncalibrated `[default_flow]` and a 1 s stroke time
    /// (`dahm twin calibrate` and exploratory runs).
    UseDefaults,
    /// Fail: the caller's expectations assume the calibrated rig (scenarios).
    Fail,
}

/// The twin's inputs, loaded and validated (fields private: [`TwinInputs::load`] checks
/// them against each other once).
#[derive(Debug, Clone)]
pub struct TwinInputs {
    model: Model,
    pneumatics: PneumaticsFile,
    /// Meter-out settings per cylinder, module-major, leg-minor.
    flows: Vec<FlowSettings>,
    /// The common stroke time of the calibration (1 s when uncalibrated).
    stroke_time_s: f64,
    calibration_path: PathBuf,
    /// Iterations the calibration ran; `None` when no calibration file was found.
    calibration_iterations: Option<usize>,
}

/// Read a calibration file for an arm of `cylinders` cylinders and check it: one positive,
/// finite pair of conductances per cylinder and a stroke time in (0, 30] s.
pub fn read_calibration(path: &Path, cylinders: usize) -> Result<CalibrationFile, InputsError> {
    let c = CalibrationFile::read(path)?;
    if c.flow.len() != cylinders
        || c.flow.iter().any(|f| {
            let (lo, hi) = crate::twin::pneumatic::CONDUCTANCE_RANGE;
            ![f.cap_out_m3_per_s_pa, f.rod_out_m3_per_s_pa]
                .iter()
                .all(|g| (lo..=hi).contains(g))
        })
    {
        return Err(InputsError::Flows {
            path: path.to_owned(),
            expected: cylinders,
        });
    }
    if !(c.stroke_time_s.is_finite() && c.stroke_time_s > 0.0 && c.stroke_time_s <= 30.0) {
        return Err(InputsError::StrokeTime {
            path: path.to_owned(),
            found: c.stroke_time_s,
        });
    }
    Ok(c)
}

/// `models/x.urdf` -> `models/x.<suffix>`.
pub fn beside(model_path: &Path, suffix: &str) -> PathBuf {
    model_path.with_extension("").with_extension(suffix)
}

impl TwinInputs {
    /// Check `model` (read from `model_path`) and read its pneumatics and calibration
    /// files (`None`: the files beside the model).
    pub fn load(
        model: Model,
        model_path: &Path,
        pneumatics: Option<&Path>,
        calibration: Option<&Path>,
        missing: MissingCalibration,
    ) -> Result<Self, InputsError> {
        if !matches!(model.arm, Arm::Spatial(_)) {
            return Err(InputsError::NotSpatial {
                path: model_path.to_owned(),
                arm: model.arm.name().to_owned(),
            });
        }
        let cylinders = 3 * model.arm.module_count();
        if model.cylinders.len() != cylinders {
            return Err(InputsError::Cylinders {
                path: model_path.to_owned(),
                expected: cylinders,
                found: model.cylinders.len(),
            });
        }
        let pn_path =
            pneumatics.map_or_else(|| beside(model_path, "pneumatics.toml"), Path::to_path_buf);
        let pneumatics = PneumaticsFile::read(&pn_path)?;
        let p = &pneumatics.cylinder;
        let mut joints: Vec<_> = model.cylinders.iter().collect();
        joints.sort_by(|a, b| a.0.cmp(b.0));
        for (joint, c) in joints {
            if (c.bore_m - p.bore_m).abs() > 1e-12
                || (c.rod_m - p.rod_m).abs() > 1e-12
                || (c.stroke_m - p.stroke_m).abs() > 1e-9
            {
                return Err(InputsError::Dimensions {
                    path: pn_path,
                    joint: joint.clone(),
                    urdf: [c.bore_m, c.rod_m, c.stroke_m],
                    file: [p.bore_m, p.rod_m, p.stroke_m],
                });
            }
        }
        let calibration_path =
            calibration.map_or_else(|| beside(model_path, "calibration.toml"), Path::to_path_buf);
        let (flows, stroke_time_s, iterations) = if calibration_path.exists() {
            let c = read_calibration(&calibration_path, cylinders)?;
            (c.flow, c.stroke_time_s, Some(c.iterations))
        } else if missing == MissingCalibration::UseDefaults {
            (vec![pneumatics.default_flow; cylinders], 1.0, None)
        } else {
            return Err(InputsError::NoCalibration {
                path: calibration_path,
            });
        };
        let inputs = Self {
            model,
            pneumatics,
            flows,
            stroke_time_s,
            calibration_path,
            calibration_iterations: iterations,
        };
        // Everything the simulation needs is checked now, not at the first step.
        inputs
            .model(&TwinSettings::default())
            .map_err(|source| InputsError::Model {
                path: model_path.to_owned(),
                source,
            })?;
        Ok(inputs)
    }

    /// Were the flow settings read from a calibration file?
    pub fn calibrated(&self) -> bool {
        self.calibration_iterations.is_some()
    }

    /// The arm's model (URDF, chain, cylinders).
    pub fn urdf(&self) -> &Model {
        &self.model
    }

    /// The arm's chain kind and modules.
    pub fn arm(&self) -> &Arm {
        &self.model.arm
    }

    /// The pneumatics file's contents.
    pub fn pneumatics(&self) -> &PneumaticsFile {
        &self.pneumatics
    }

    /// Meter-out settings per cylinder, module-major, leg-minor.
    pub fn flows(&self) -> &[FlowSettings] {
        &self.flows
    }

    /// The calibration's common stroke time (1 s when uncalibrated).
    pub fn stroke_time_s(&self) -> f64 {
        self.stroke_time_s
    }

    /// Where the calibration is read from (and `dahm twin calibrate` writes it).
    pub fn calibration_path(&self) -> &Path {
        &self.calibration_path
    }

    /// The immutable twin model (bodies, joints, cylinders) stepping with `settings`:
    /// build it once and create as many running states from it as needed
    /// ([`Twin::new`]).
    pub fn model(&self, settings: &TwinSettings) -> Result<Arc<TwinModel>, TwinError> {
        self.model_with(&self.flows, settings)
    }

    /// The model with other flow settings (calibration runs).
    pub fn model_with(
        &self,
        flows: &[FlowSettings],
        settings: &TwinSettings,
    ) -> Result<Arc<TwinModel>, TwinError> {
        Ok(Arc::new(TwinModel::new(
            &self.model,
            self.pneumatics.cylinder,
            flows,
            *settings,
        )?))
    }

    /// One twin assembled in `code` (builds the model; loops should build it once with
    /// [`TwinInputs::model`] and call [`Twin::new`]).
    pub fn twin(&self, code: &Code, settings: &TwinSettings) -> Result<Twin, TwinError> {
        Twin::new(self.model(settings)?, code)
    }
}
