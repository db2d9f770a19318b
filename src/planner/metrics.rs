//! Error I and error II (paper, section 4.2). Error I: mean over sub-problems of the
//! distance between the reached end-frame and its precision frame. Error II: mean of
//! error I and the deviation, where a sub-problem's deviation is the mean, over the
//! end-frames traced under the constant-speed assumption during that sub-problem, of the
//! shortest distance to the desired trajectory's frames between its two precision frames
//! (both sampled finely). Position and angle parts are reported beside the distance.

use crate::kinematics::{Chain, Code, KinematicsError, Module, Pose};

/// Sampling of the error-II computation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorSampling {
    /// Samples per commanded change of the traced end-frame (default: 20).
    pub per_change: usize,
    /// Samples of the desired trajectory per sub-problem (default: 50).
    pub per_segment: usize,
}

impl Default for ErrorSampling {
    fn default() -> Self {
        Self {
            per_change: 20,
            per_segment: 50,
        }
    }
}

/// A distance with its parts.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct DistanceParts {
    pub distance: f64,
    pub position_m: f64,
    pub angle_rad: f64,
}

impl DistanceParts {
    pub fn between<P: Pose>(a: &P, b: &P, w_rot: f64) -> Self {
        let position_m = a.position_distance_m(b);
        let angle_rad = a.angle_to_rad(b);
        Self {
            distance: position_m + w_rot * angle_rad,
            position_m,
            angle_rad,
        }
    }

    fn mean(items: &[DistanceParts]) -> Self {
        let n = items.len().max(1) as f64;
        Self {
            distance: items.iter().map(|d| d.distance).sum::<f64>() / n,
            position_m: items.iter().map(|d| d.position_m).sum::<f64>() / n,
            angle_rad: items.iter().map(|d| d.angle_rad).sum::<f64>() / n,
        }
    }

    fn half_sum(a: &Self, b: &Self) -> Self {
        Self {
            distance: 0.5 * (a.distance + b.distance),
            position_m: 0.5 * (a.position_m + b.position_m),
            angle_rad: 0.5 * (a.angle_rad + b.angle_rad),
        }
    }
}

/// Errors of a plan.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct PlanErrors {
    pub error1: DistanceParts,
    pub deviation: DistanceParts,
    pub error2: DistanceParts,
}

/// End-frames traced under the constant-speed assumption along `from -> to`, including
/// both ends, `samples + 1` frames.
pub fn traced_frames<M: Module>(
    chain: &Chain<M>,
    from: &Code,
    to: &Code,
    samples: usize,
) -> Result<Vec<M::Pose>, KinematicsError> {
    let samples = samples.max(1);
    (0..=samples)
        .map(|i| {
            let t = i as f64 / samples as f64;
            let frames = chain.frames_at_lengths(&chain.lengths_between(from, to, t))?;
            Ok(frames.last().copied().unwrap_or_else(M::Pose::identity))
        })
        .collect()
}

/// Errors I and II of a plan given per sub-problem `i` (reaching `precision[i + 1]`) the
/// configurations commanded during it (`commanded[i]`, each a change from the previous
/// configuration; may be empty) and the configuration before it (`before[i]`), with the
/// end-frames traced under the constant-speed assumption.
pub fn plan_errors<M: Module>(
    chain: &Chain<M>,
    precision: &[M::Pose],
    before: &[Code],
    commanded: &[Vec<Code>],
    w_rot: f64,
    sampling: &ErrorSampling,
) -> Result<PlanErrors, KinematicsError> {
    let mut reached = Vec::new();
    let mut traced_all = Vec::new();
    for (start, cmds) in before.iter().zip(commanded) {
        reached.push(chain.tip(cmds.last().unwrap_or(start)));
        let mut traced = Vec::new();
        let mut prev = start.clone();
        for c in cmds {
            traced.extend(traced_frames(chain, &prev, c, sampling.per_change)?);
            prev = c.clone();
        }
        if traced.is_empty() {
            traced.push(chain.tip(start));
        }
        traced_all.push(traced);
    }
    Ok(errors_of_paths(
        precision,
        &reached,
        &traced_all,
        w_rot,
        sampling.per_segment,
    ))
}

/// Errors I and II from, per sub-problem `i`, the end-frame reached (`reached[i]`) and
/// the end-frames traced on the way (`traced[i]`), against the trajectory between
/// `precision[i]` and `precision[i + 1]` sampled at `per_segment + 1` frames. Works for
/// paths from the constant-speed assumption and from the twin alike.
pub fn errors_of_paths<P: Pose>(
    precision: &[P],
    reached: &[P],
    traced: &[Vec<P>],
    w_rot: f64,
    per_segment: usize,
) -> PlanErrors {
    let mut e1 = Vec::new();
    let mut dev = Vec::new();
    for (i, (end, path)) in reached.iter().zip(traced).enumerate() {
        let (Some(p0), Some(p1)) = (precision.get(i), precision.get(i + 1)) else {
            break;
        };
        e1.push(DistanceParts::between(end, p1, w_rot));
        let trajectory: Vec<P> = (0..=per_segment.max(1))
            .map(|k| p0.interpolate(p1, k as f64 / per_segment.max(1) as f64))
            .collect();
        let nearest: Vec<DistanceParts> = path
            .iter()
            .map(|f| {
                trajectory
                    .iter()
                    .map(|t| DistanceParts::between(f, t, w_rot))
                    .min_by(|a, b| a.distance.total_cmp(&b.distance))
                    .unwrap_or_default()
            })
            .collect();
        dev.push(DistanceParts::mean(&nearest));
    }
    let error1 = DistanceParts::mean(&e1);
    let deviation = DistanceParts::mean(&dev);
    PlanErrors {
        error1,
        deviation,
        error2: DistanceParts::half_sum(&error1, &deviation),
    }
}
