//! Plan files: the JSON `dahm plan --json` writes, read back for replay (the twin's
//! audit: its `"sequence"` of configuration codes) and for execution (`dahm twin
//! execute`: the sequence per sub-problem, the precision frames and the frame metric,
//! so that errors I and II can be measured on the executed motion). Every code is
//! checked against the arm that will replay it.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::kinematics::{Code, CodeError};

/// A frame as plan files write it: origin (m) and unit quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FramePose {
    pub position_m: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

impl FramePose {
    pub fn of(frame: &Isometry3<f64>) -> Self {
        let t = frame.translation.vector;
        let q = frame.rotation.coords;
        Self {
            position_m: [t.x, t.y, t.z],
            rotation_xyzw: [q.x, q.y, q.z, q.w],
        }
    }

    /// The frame, or None when a value is not finite or the quaternion is far from unit.
    pub fn frame(&self) -> Option<Isometry3<f64>> {
        let [x, y, z] = self.position_m;
        let [qx, qy, qz, qw] = self.rotation_xyzw;
        let values = [x, y, z, qx, qy, qz, qw];
        let q = Quaternion::new(qw, qx, qy, qz);
        (values.iter().all(|v| v.is_finite()) && (q.norm() - 1.0).abs() < 1e-6).then(|| {
            Isometry3::from_parts(
                Translation3::new(x, y, z),
                UnitQuaternion::from_quaternion(q),
            )
        })
    }
}

/// What executing a plan needs (`dahm plan --json` writes it; [`read_plan`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanFile {
    /// Start first, then every commanded configuration.
    pub sequence: Vec<Code>,
    /// The configurations commanded in each sub-problem.
    pub commanded: Vec<Vec<Code>>,
    /// Every precision frame, the start's first (one more than the sub-problems).
    pub precision_frames: Vec<Isometry3<f64>>,
    pub w_rot_m_per_rad: f64,
    /// Error II's samples per commanded change and per trajectory segment.
    pub sampling: crate::planner::metrics::ErrorSampling,
    /// Valve schedules (`dahm twin schedule --plan`), aligned with `commanded`: each
    /// change's switching offset per cylinder after its command, s (the file holds ms).
    pub valve_offsets_s: Option<Vec<Vec<Vec<f64>>>>,
    /// Brake windows (`twin::brake`), aligned with `commanded`: each change's window per
    /// cylinder after its command, s (the file holds ms).
    pub valve_brakes_s: Option<Vec<Vec<Vec<ValveWindow>>>>,
    /// The file's JSON as read: what `dahm twin schedule` writes its schedules into, so
    /// that the plan it writes keeps every other field of the one it read.
    pub document: serde_json::Value,
}

/// The plan-file field that holds valve schedules: per sub-problem, per change, per
/// cylinder (module-major, leg-minor), the valve's switching offset after the change's
/// command, ms.
pub const VALVE_OFFSETS_FIELD: &str = "valve_offsets_ms";

/// The latest switching offset a plan file may hold, ms.
pub const MAX_VALVE_OFFSET_MS: f64 = 5000.0;

/// The plan-file field that holds brake windows (`dahm twin schedule --plan --brake`):
/// per sub-problem, per change, per cylinder, null or `[on, off]`, the window after the
/// change's command in which the valve is commanded back to the change's start, ms.
pub const VALVE_BRAKES_FIELD: &str = "valve_brakes_ms";

/// One valve's brake window in a change: `(on, off)` s after the change's command, or
/// None for a valve not braked.
pub type ValveWindow = Option<(f64, f64)>;

/// The latest brake window end a plan file may hold, ms.
pub const MAX_BRAKE_MS: f64 = 60_000.0;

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
    #[error("{field}: expected {expected} (older plan files lack it: plan again)")]
    Field {
        field: String,
        expected: &'static str,
    },
}

/// The most configurations a plan file may hold (a Table I plan has tens).
pub const MAX_PLAN_CONFIGURATIONS: usize = 10_000;
/// The largest plan file read, bytes.
pub const MAX_PLAN_BYTES: u64 = 16 << 20;

/// The configuration sequence of the plan file at `path`, for the `modules`-module arm
/// named `arm`.
pub fn read_sequence(path: &Path, modules: usize, arm: &str) -> Result<Vec<Code>, PlanFileError> {
    let json = read_json(path)?;
    sequence_of(path, &json, modules, arm)
}

/// Everything [`PlanFile`] holds, from the plan file at `path` for the `modules`-module
/// arm named `arm`: the sub-problems' commanded codes must make up the sequence, and
/// there must be one precision frame more than sub-problems.
pub fn read_plan(path: &Path, modules: usize, arm: &str) -> Result<PlanFile, PlanFileError> {
    let json = read_json(path)?;
    let sequence = sequence_of(path, &json, modules, arm)?;
    let fail = |field: String, expected: &'static str| PlanFileError {
        path: path.to_owned(),
        kind: PlanFileErrorKind::Field { field, expected },
    };
    let subs = json
        .get("sub_problems")
        .and_then(|s| s.as_array())
        .ok_or_else(|| fail("sub_problems".into(), "an array"))?;
    let mut commanded = Vec::with_capacity(subs.len());
    for (i, sub) in subs.iter().enumerate() {
        let field = format!("sub_problems[{i}].commanded");
        let codes = sub
            .get("commanded")
            .and_then(|c| c.as_array())
            .ok_or_else(|| fail(field.clone(), "an array of codes"))?;
        let mut these = Vec::with_capacity(codes.len());
        for (j, c) in codes.iter().enumerate() {
            let code = c
                .as_str()
                .and_then(|t| Code::parse_for(t, modules).ok())
                .ok_or_else(|| fail(format!("{field}[{j}]"), "a code of this arm"))?;
            these.push(code);
        }
        commanded.push(these);
    }
    let flat: Vec<&Code> = commanded.iter().flatten().collect();
    if flat.len() + 1 != sequence.len() || flat.iter().zip(&sequence[1..]).any(|(a, b)| *a != b) {
        return Err(fail(
            "sub_problems[].commanded".into(),
            "the sequence after its start, sub-problem by sub-problem",
        ));
    }
    let frames: Vec<FramePose> = json
        .get("precision_frames")
        .cloned()
        .and_then(|f| serde_json::from_value(f).ok())
        .ok_or_else(|| {
            fail(
                "precision_frames".into(),
                "a list of {position_m, rotation_xyzw}",
            )
        })?;
    if frames.len() != commanded.len() + 1 {
        return Err(fail(
            "precision_frames".into(),
            "one frame more than sub-problems (the start's first)",
        ));
    }
    let mut precision_frames = Vec::with_capacity(frames.len());
    for (i, f) in frames.iter().enumerate() {
        precision_frames.push(f.frame().ok_or_else(|| {
            fail(
                format!("precision_frames[{i}]"),
                "finite values and a unit quaternion",
            )
        })?);
    }
    let w_rot_m_per_rad = json
        .get("w_rot_m_per_rad")
        .and_then(|w| w.as_f64())
        .filter(|w| w.is_finite() && (0.0..=1000.0).contains(w))
        .ok_or_else(|| fail("w_rot_m_per_rad".into(), "a number from 0 to 1000"))?;
    let count = |field: &str| {
        json.get(field)
            .and_then(|w| w.as_u64())
            .filter(|n| (1..=10_000).contains(n))
            .map(|n| n as usize)
            .ok_or_else(|| fail(field.into(), "a count from 1 to 10000"))
    };
    let sampling = crate::planner::metrics::ErrorSampling {
        per_change: count("samples_per_change")?,
        per_segment: count("samples_per_segment")?,
    };
    let valve_offsets_s = match json.get(VALVE_OFFSETS_FIELD) {
        None | Some(serde_json::Value::Null) => None,
        Some(v) => Some(
            valve_offsets(v, &commanded, 3 * modules)
                .map_err(|(field, expected)| fail(field, expected))?,
        ),
    };
    let valve_brakes_s = match json.get(VALVE_BRAKES_FIELD) {
        None | Some(serde_json::Value::Null) => None,
        Some(v) => Some(
            valve_brakes(v, &commanded, 3 * modules)
                .map_err(|(field, expected)| fail(field, expected))?,
        ),
    };
    Ok(PlanFile {
        sequence,
        commanded,
        precision_frames,
        w_rot_m_per_rad,
        sampling,
        valve_offsets_s,
        valve_brakes_s,
        document: json,
    })
}

/// The valve offsets of a plan file (ms in the file, s returned), checked against the
/// sub-problems' changes and the arm's cylinders; or the entry at fault and what it
/// should be.
fn valve_offsets(
    v: &serde_json::Value,
    commanded: &[Vec<Code>],
    cylinders: usize,
) -> Result<Vec<Vec<Vec<f64>>>, (String, &'static str)> {
    per_cylinder(
        v,
        VALVE_OFFSETS_FIELD,
        commanded,
        cylinders,
        "one offset per cylinder of this arm, ms",
        "an offset from 0 to 5000 ms",
        |o| {
            o.as_f64()
                .filter(|x| x.is_finite() && (0.0..=MAX_VALVE_OFFSET_MS).contains(x))
                .map(|ms| ms * 1e-3)
        },
    )
}

/// The brake windows of a plan file (`[on, off]` ms in the file or null, s returned),
/// checked as [`valve_offsets`] checks the offsets.
fn valve_brakes(
    v: &serde_json::Value,
    commanded: &[Vec<Code>],
    cylinders: usize,
) -> Result<Vec<Vec<Vec<ValveWindow>>>, (String, &'static str)> {
    per_cylinder(
        v,
        VALVE_BRAKES_FIELD,
        commanded,
        cylinders,
        "one window (or null) per cylinder of this arm",
        "null, or [on, off] ms with 0 <= on < off <= 60000",
        |w| match w {
            serde_json::Value::Null => Some(None),
            serde_json::Value::Array(a) if a.len() == 2 => {
                let (on, off) = (a[0].as_f64()?, a[1].as_f64()?);
                (on.is_finite() && off.is_finite() && 0.0 <= on && on < off && off <= MAX_BRAKE_MS)
                    .then_some(Some((on * 1e-3, off * 1e-3)))
            }
            _ => None,
        },
    )
}

/// A per-sub-problem, per-change, per-cylinder field of a plan file read by `entry`
/// (None: not what the field holds); or the entry at fault and what it should be.
fn per_cylinder<T>(
    v: &serde_json::Value,
    name: &str,
    commanded: &[Vec<Code>],
    cylinders: usize,
    per_change: &'static str,
    expected: &'static str,
    entry: impl Fn(&serde_json::Value) -> Option<T>,
) -> Result<Vec<Vec<Vec<T>>>, (String, &'static str)> {
    let shape = "one list per sub-problem, one list per change in it, one entry per cylinder";
    let subs = v
        .as_array()
        .filter(|s| s.len() == commanded.len())
        .ok_or_else(|| (name.to_owned(), shape))?;
    let mut out = Vec::with_capacity(subs.len());
    for (i, (sub, codes)) in subs.iter().zip(commanded).enumerate() {
        let field = format!("{name}[{i}]");
        let changes = sub
            .as_array()
            .filter(|c| c.len() == codes.len())
            .ok_or_else(|| (field.clone(), shape))?;
        let mut these = Vec::with_capacity(changes.len());
        for (j, change) in changes.iter().enumerate() {
            let field = format!("{field}[{j}]");
            let values = change
                .as_array()
                .filter(|o| o.len() == cylinders)
                .ok_or_else(|| (field.clone(), per_change))?;
            let mut parsed = Vec::with_capacity(cylinders);
            for (k, o) in values.iter().enumerate() {
                parsed.push(entry(o).ok_or_else(|| (format!("{field}[{k}]"), expected))?);
            }
            these.push(parsed);
        }
        out.push(these);
    }
    Ok(out)
}

fn read_json(path: &Path) -> Result<serde_json::Value, PlanFileError> {
    let fail = |kind| PlanFileError {
        path: path.to_owned(),
        kind,
    };
    let size = std::fs::metadata(path).map_err(|e| fail(e.into()))?.len();
    if size > MAX_PLAN_BYTES {
        return Err(fail(PlanFileErrorKind::TooLarge { found: size }));
    }
    let text = std::fs::read_to_string(path).map_err(|e| fail(e.into()))?;
    serde_json::from_str(&text).map_err(|e| fail(e.into()))
}

fn sequence_of(
    path: &Path,
    json: &serde_json::Value,
    modules: usize,
    arm: &str,
) -> Result<Vec<Code>, PlanFileError> {
    let fail = |kind| PlanFileError {
        path: path.to_owned(),
        kind,
    };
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
