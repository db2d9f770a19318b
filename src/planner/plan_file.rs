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
    #[error(
        "sequence: {found} configurations; a plan file holds at most {MAX_PLAN_CONFIGURATIONS}"
    )]
    TooLong { found: usize },
    #[error("{found} bytes; a plan file is at most {MAX_PLAN_BYTES} bytes (16 MiB)")]
    TooLarge { found: u64 },
}

/// The most configurations a plan file may hold (a Table I plan has tens).
pub const MAX_PLAN_CONFIGURATIONS: usize = 10_000;
/// The largest plan file read, bytes.
pub const MAX_PLAN_BYTES: u64 = 16 << 20;

/// The configuration sequence of the plan file at `path`, for the `modules`-module arm
/// named `arm`.
pub fn read_sequence(path: &Path, modules: usize, arm: &str) -> Result<Vec<Code>, PlanFileError> {
    let fail = |kind| PlanFileError {
        path: path.to_owned(),
        kind,
    };
    let size = std::fs::metadata(path).map_err(|e| fail(e.into()))?.len();
    if size > MAX_PLAN_BYTES {
        return Err(fail(PlanFileErrorKind::TooLarge { found: size }));
    }
    let text = std::fs::read_to_string(path).map_err(|e| fail(e.into()))?;
    let json: serde_json::Value = serde_json::from_str(&text).map_err(|e| fail(e.into()))?;
    let codes = json
        .get("sequence")
        .and_then(|s| s.as_array())
        .ok_or_else(|| fail(PlanFileErrorKind::NoSequence))?;
    if codes.len() > MAX_PLAN_CONFIGURATIONS {
        return Err(fail(PlanFileErrorKind::TooLong { found: codes.len() }));
    }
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
