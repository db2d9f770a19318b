//! Plan files: the JSON `dahm plan --json` writes, read back for replay (the twin's
//! audit). Only its `"sequence"` of configuration codes matters; every code is checked
//! against the arm that will replay it.

use std::path::{Path, PathBuf};

use crate::kinematics::{Code, CodeError};

/// A plan file that cannot be replayed; one line naming the file and the entry.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", path.display())]
pub struct PlanFileError {
    pub path: PathBuf,
    pub kind: PlanFileErrorKind,
}

#[derive(Debug, thiserror::Error)]
pub enum PlanFileErrorKind {
    #[error("cannot read: {0}")]
    Io(#[from] std::io::Error),
    #[error("not JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("expected a \"sequence\" array of configuration codes")]
    NoSequence,
    #[error("sequence[{0}] is not a string")]
    NotAString(usize),
    #[error("sequence[{index}]: {source} ({arm})")]
    Code {
        index: usize,
        source: CodeError,
        arm: String,
    },
    #[error("the sequence needs at least two configurations")]
    TooShort,
}

/// The configuration sequence of the plan file at `path`, for the `modules`-module arm
/// named `arm`.
pub fn read_sequence(path: &Path, modules: usize, arm: &str) -> Result<Vec<Code>, PlanFileError> {
    let fail = |kind| PlanFileError {
        path: path.to_owned(),
        kind,
    };
    let text = std::fs::read_to_string(path).map_err(|e| fail(e.into()))?;
    let json: serde_json::Value = serde_json::from_str(&text).map_err(|e| fail(e.into()))?;
    let codes = json
        .get("sequence")
        .and_then(|s| s.as_array())
        .ok_or_else(|| fail(PlanFileErrorKind::NoSequence))?;
    let mut sequence = Vec::with_capacity(codes.len());
    for (index, c) in codes.iter().enumerate() {
        let text = c
            .as_str()
            .ok_or_else(|| fail(PlanFileErrorKind::NotAString(index)))?;
        let code = Code::parse_for(text, modules).map_err(|source| {
            fail(PlanFileErrorKind::Code {
                index,
                source,
                arm: arm.to_owned(),
            })
        })?;
        sequence.push(code);
    }
    if sequence.len() < 2 {
        return Err(fail(PlanFileErrorKind::TooShort));
    }
    Ok(sequence)
}
