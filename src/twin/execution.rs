//! Plans executed in the twin: a plan's configurations commanded one after another, and
//! what the executed motion did against what the planner assumed it would do.
//!
//! Why: the planner, its grid checker and its exact audit all assume that every change
//! runs at constant speed, every cylinder starting on the command and arriving one
//! stroke time later. Pneumatic cylinders do not (the prototype's start up to 367 ms late
//! and leave that line by 35 % of their stroke), and a heavy arm may not even hold its
//! configurations. This measures, for one plan: errors I and II on the executed
//! end-frame path beside the constant-speed ones; how far any module frame gets from
//! where the constant-speed motion (with the same command times) puts it at the same
//! time, and from the constant-speed path whenever; the executed duration; and whether
//! the executed motion collides, by the exact checker on the arm's link poses at every
//! step (the obstacles are not colliders: the motion is the free one, as planned).

use nalgebra::Isometry3;
use serde::Serialize;

use super::contacts::ContactScene;
use super::replay::{STOPPED_HOLD_S, Settling, TwinSink, Valves, commanded_lengths_m};
use super::tracking::{Tracker, Tracking};
use super::{Twin, TwinError};
use crate::kinematics::Code;
use crate::planner::PlanErrors;
use crate::planner::metrics::{DistanceParts, ErrorSampling, errors_of_paths, plan_errors};

/// When the next configuration is commanded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Commanding {
    /// Every `stroke_time_s + settle_s`: the constant-speed assumption's stroke time and
    /// a settle time, as an open-loop controller would.
    Period { stroke_time_s: f64, settle_s: f64 },
    /// Once every cylinder is within `tolerance` (a fraction of its stroke; 2 % by
    /// default) of its commanded end and has stayed there 0.25 s (a rig that waits for
    /// the motion to end), at most `timeout_s` a change.
    Arrival {
        stroke_time_s: f64,
        timeout_s: f64,
        tolerance: f64,
    },
}

impl Commanding {
    /// The constant-speed assumption's stroke time.
    pub fn stroke_time_s(&self) -> f64 {
        match *self {
            Commanding::Period { stroke_time_s, .. }
            | Commanding::Arrival { stroke_time_s, .. } => stroke_time_s,
        }
    }

    /// The longest a change may take, s.
    pub fn longest_change_s(&self) -> f64 {
        match *self {
            Commanding::Period {
                stroke_time_s,
                settle_s,
            } => stroke_time_s + settle_s,
            Commanding::Arrival { timeout_s, .. } => timeout_s,
        }
    }

    /// When a change counts as ended: on arrival, the tolerance and timeout; with a
    /// period, the 2 % of stroke that counts as arrived and the period.
    pub fn settling(&self) -> Settling {
        match *self {
            Commanding::Period { .. } => Settling {
                timeout_s: self.longest_change_s(),
                tolerance: super::replay::MOTION_THRESHOLD,
            },
            Commanding::Arrival {
                timeout_s,
                tolerance,
                ..
            } => Settling {
                timeout_s,
                tolerance,
            },
        }
    }

    /// In words, for results.
    pub fn describe(&self) -> String {
        match *self {
            Commanding::Period {
                stroke_time_s,
                settle_s,
            } => format!(
                "every {} s (stroke time {stroke_time_s} s + settle {settle_s} s)",
                stroke_time_s + settle_s
            ),
            Commanding::Arrival {
                stroke_time_s,
                timeout_s,
                tolerance,
            } => format!(
                "on arrival (every cylinder within {} % of stroke of its end for {STOPPED_HOLD_S} s; at most {timeout_s} s a change; constant-speed stroke time {stroke_time_s} s)",
                tolerance * 100.0
            ),
        }
    }
}

/// A plan as the twin executes it (a plan file's content: `planner::plan_file`).
#[derive(Debug, Clone, Copy)]
pub struct PlannedMotion<'a> {
    /// The start, first, and the configurations commanded in each sub-problem.
    pub start: &'a Code,
    pub commanded: &'a [Vec<Code>],
    /// Every precision frame, the start's first.
    pub precision_frames: &'a [Isometry3<f64>],
    pub w_rot_m_per_rad: f64,
    pub sampling: ErrorSampling,
    /// Valve schedules (`twin::schedule`), aligned with `commanded`: each change's
    /// switching offset per cylinder after its command, s (None: every valve switches at
    /// the command).
    pub valve_offsets_s: Option<&'a [Vec<Vec<f64>>]>,
    /// Brake windows (`twin::brake`), aligned with `commanded`: each change's window per
    /// cylinder after its command, s (None: that valve is not braked).
    pub valve_brakes_s: Option<&'a [Vec<crate::twin::brake::BrakeWindows>]>,
    /// Valves that track the constant-speed path (`twin::tracking`), closed loop, in
    /// every change (with or without offsets and brake windows, which then act first).
    pub valve_tracking: Option<Tracking>,
}

/// The executed motion's first overlap with an obstacle.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FirstCollision {
    /// From the first command, s.
    pub time_s: f64,
    pub depth_m: f64,
    pub link: String,
    /// The change it happened in (0-based over the plan's changes) and the link's module
    /// (0-based from the base; 0 for the base's links).
    pub change: usize,
    pub module: usize,
}

/// What one plan did in the twin.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanExecution {
    pub commanding: String,
    /// With tracking valves: the law (`twin::tracking`), and how many times its valves
    /// switched over the plan (both ways).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub valve_tracking: Option<String>,
    pub valve_switches: usize,
    pub changes: usize,
    /// From the first command to the end of the last change, s.
    pub duration_s: f64,
    /// What the constant-speed assumption says the plan takes: one stroke time per
    /// change, back to back.
    pub constant_speed_duration_s: f64,
    pub errors_constant_speed: PlanErrors,
    pub errors_twin: PlanErrors,
    /// The largest distance of a module frame's origin from where the constant-speed
    /// motion puts it at the same time, m, when and which module (1-based).
    pub max_deviation_at_time_m: f64,
    pub max_deviation_at_time_s: f64,
    pub max_deviation_module: usize,
    /// The largest distance of a module frame's origin from that module's constant-speed
    /// path at any time, m, and which module.
    pub max_deviation_from_path_m: f64,
    pub max_deviation_from_path_module: usize,
    /// Whether the executed motion overlaps an obstacle (exact check at every step).
    pub collides_under_dynamics: bool,
    pub first_collision: Option<FirstCollision>,
    pub max_penetration_m: f64,
    pub max_closure_drift_m: f64,
    /// The farthest any cylinder got from the motion a change allows it, in fractions of
    /// the stroke: a cylinder the change commands may be anywhere in its stroke, every
    /// other one at its end. What an envelope checker certifying any timing would have to
    /// assume small (`twin::checker` says why `--collision dynamic` runs the twin instead):
    /// a held cylinder pulled off its end stop by the arm, one still moving from the
    /// change before (a fixed period shorter than the motion), or any cylinder past an
    /// end stop.
    pub max_envelope_excursion: f64,
    /// The largest distance (position + w_rot x angle) of the end-frame the twin reached
    /// at the end of a sub-problem from its precision frame: success on the executed
    /// motion is every one within the allowable error.
    pub max_precision_error_twin: f64,
}

/// Execute `plan` from the twin's current state (it should stand in the plan's start),
/// commanding as `commanding` says, checking the links against `obstacles` at every
/// step. `sink` sees every step.
pub fn execute_plan(
    twin: &mut Twin,
    plan: &PlannedMotion<'_>,
    commanding: Commanding,
    obstacles: Option<&ContactScene>,
    sink: &mut dyn TwinSink,
) -> Result<PlanExecution, TwinError> {
    let model = std::sync::Arc::clone(twin.model());
    let chain = model.chain();
    let n = chain.module_count();
    let dt = twin.settings().dt_s;
    let t0 = twin.time_s();
    let stroke_s = commanding.stroke_time_s();
    let sample_every = (0.01 / dt).round().max(1.0) as usize;
    // Every step's module-frame origins, the twin's and the constant-speed motion's.
    let mut executed: Vec<Vec<[f64; 3]>> = vec![Vec::new(); n];
    let mut planned: Vec<Vec<[f64; 3]>> = vec![Vec::new(); n];
    let (mut reached, mut traced) = (Vec::new(), Vec::new());
    let mut at_time = (0.0_f64, 0.0_f64, 0usize);
    let mut drift = 0.0_f64;
    let mut first_collision = None;
    let mut max_penetration = 0.0_f64;
    let mut excursion = 0.0_f64;
    let stroke_m = model.params().stroke_m;
    let mut previous = plan.start.clone();
    let cylinders = model.cylinders().len();
    let mut change_index = 0usize;
    let mut valve_switches = 0usize;
    for (si, cmds) in plan.commanded.iter().enumerate() {
        let mut path = vec![twin.tip()];
        for (ci, code) in cmds.iter().enumerate() {
            let offsets = plan
                .valve_offsets_s
                .and_then(|o| o.get(si))
                .and_then(|o| o.get(ci))
                .map(Vec::as_slice);
            let brakes = plan
                .valve_brakes_s
                .and_then(|b| b.get(si))
                .and_then(|b| b.get(ci))
                .map(Vec::as_slice);
            let mut valves = Valves::new(offsets, cylinders, dt).with_brakes(brakes, &previous);
            valves.switch(twin, code, 0.0);
            let commanded_at = twin.time_s();
            let ends = commanded_lengths_m(twin.model(), code);
            let moving: Vec<bool> = commanded_lengths_m(twin.model(), &previous)
                .iter()
                .zip(&ends)
                .map(|(a, b)| a != b)
                .collect();
            let mut settle = commanding.settling().tracker(dt);
            let mut k = 0usize;
            // The constant-speed arm's lengths and frames, computed each step until its
            // change is over and held after.
            let mut ideal_lengths: Vec<f64> = Vec::new();
            let mut ideal: Vec<Isometry3<f64>> = Vec::new();
            let mut held = false;
            let mut tracker = plan
                .valve_tracking
                .map(|law| Tracker::new(law, twin, &previous, code));
            loop {
                if k > 0 {
                    valves.switch(twin, code, k as f64 * dt);
                }
                if let Some(tracker) = &mut tracker {
                    tracker.drive(twin, &previous, code, k as f64 * dt);
                }
                twin.step()?;
                k += 1;
                let t = twin.time_s();
                if !held {
                    let fraction = ((t - commanded_at) / stroke_s).min(1.0);
                    let lengths = chain.lengths_between(&previous, code, fraction);
                    ideal = chain.frames_between(&previous, code, &lengths)?;
                    ideal_lengths = lengths.iter().flatten().copied().collect();
                    held = fraction >= 1.0;
                }
                sink.step(twin, &ideal_lengths);
                for (i, spec) in model.cylinders().iter().enumerate() {
                    let length = twin.cylinder_length(i).length_m;
                    let outside = if moving[i] {
                        (spec.retracted_m - length).max(length - spec.retracted_m - stroke_m)
                    } else {
                        (length - ends[i]).abs()
                    };
                    excursion = excursion.max(outside / stroke_m);
                }
                for (m, (twin_frame, ideal_frame)) in
                    twin.module_frames().iter().zip(&ideal).enumerate()
                {
                    let (a, b) = (
                        twin_frame.translation.vector,
                        ideal_frame.translation.vector,
                    );
                    let d = (a - b).norm();
                    if d > at_time.0 {
                        at_time = (d, t - t0, m + 1);
                    }
                    executed[m].push([a.x, a.y, a.z]);
                    planned[m].push([b.x, b.y, b.z]);
                }
                if let Some(scene) = obstacles
                    && let Some((depth, link)) = scene.deepest_penetration(twin.link_poses())
                {
                    max_penetration = max_penetration.max(depth);
                    if first_collision.is_none() {
                        first_collision = Some(FirstCollision {
                            time_s: t - t0,
                            depth_m: depth,
                            link: model.link_name(link).to_owned(),
                            change: change_index,
                            module: model.tree().link_module[link].unwrap_or(0),
                        });
                    }
                }
                if k.is_multiple_of(sample_every) {
                    path.push(twin.tip());
                    drift = drift.max(twin.closure_drift_m());
                }
                let elapsed = k as f64 * dt;
                let done = match commanding {
                    Commanding::Period {
                        stroke_time_s,
                        settle_s,
                    } => elapsed >= stroke_time_s + settle_s - 0.5 * dt,
                    Commanding::Arrival { .. } => settle.step(twin, &ends).ended(),
                };
                if done {
                    break;
                }
            }
            // A valve the change ended before switching switches now.
            valves.switch(twin, code, f64::INFINITY);
            if let Some(tracker) = &mut tracker {
                tracker.drive(twin, &previous, code, f64::INFINITY);
                valve_switches += tracker.switches();
            }
            previous = code.clone();
            change_index += 1;
        }
        path.push(twin.tip());
        reached.push(twin.tip());
        traced.push(path);
    }
    let errors_twin = errors_of_paths(
        plan.precision_frames,
        &reached,
        &traced,
        plan.w_rot_m_per_rad,
        plan.sampling.per_segment,
    );
    let mut before = Vec::with_capacity(plan.commanded.len());
    let mut last = plan.start.clone();
    for cmds in plan.commanded {
        before.push(last.clone());
        if let Some(c) = cmds.last() {
            last = c.clone();
        }
    }
    let errors_constant_speed = plan_errors(
        chain,
        plan.precision_frames,
        &before,
        plan.commanded,
        plan.w_rot_m_per_rad,
        &plan.sampling,
    )?;
    let (from_path, from_path_module) = deviation_from_paths(&executed, &planned);
    let max_precision_error_twin = reached
        .iter()
        .zip(plan.precision_frames.iter().skip(1))
        .map(|(r, p)| DistanceParts::between(r, p, plan.w_rot_m_per_rad).distance)
        .fold(0.0_f64, f64::max);
    let changes: usize = plan.commanded.iter().map(Vec::len).sum();
    Ok(PlanExecution {
        commanding: commanding.describe(),
        valve_tracking: plan.valve_tracking.map(|t| t.describe()),
        valve_switches,
        changes,
        duration_s: twin.time_s() - t0,
        constant_speed_duration_s: changes as f64 * stroke_s,
        errors_constant_speed,
        errors_twin,
        max_deviation_at_time_m: at_time.0,
        max_deviation_at_time_s: at_time.1,
        max_deviation_module: at_time.2,
        max_deviation_from_path_m: from_path,
        max_deviation_from_path_module: from_path_module,
        collides_under_dynamics: first_collision.is_some(),
        first_collision,
        max_penetration_m: max_penetration,
        max_closure_drift_m: drift,
        max_envelope_excursion: excursion,
        max_precision_error_twin,
    })
}

/// The largest distance of an executed origin from its module's planned path (every
/// step's origins), m, and the module (1-based).
///
/// Exact (the nearest planned point of every executed one), but most points are not
/// searched: a point's distance is at most its distance from the planned point of the
/// same step, and at most the last searched point's distance plus how far the origin has
/// moved since (distance to a set is 1-Lipschitz), so a point whose bound is below the
/// worst so far cannot change it. A search scans the planned points in chunks of
/// consecutive ones, each skipped when its bounding ball is farther than the best so far:
/// the arm's paths are curves, so a folded arm's points metres away (where a k-d tree's
/// axis-aligned bounds prune nothing) cost a scan of the balls and a few chunks.
fn deviation_from_paths(executed: &[Vec<[f64; 3]>], planned: &[Vec<[f64; 3]>]) -> (f64, usize) {
    let mut worst = (0.0_f64, 0usize);
    for (m, (points, planned)) in executed.iter().zip(planned).enumerate() {
        // The path holds still between changes: one point per place.
        let mut path = planned.clone();
        path.dedup();
        let Some(chunks) = PointChunks::new(path) else {
            continue;
        };
        // The last searched point and its distance, and how far the origin moved since.
        let mut last: Option<([f64; 3], f64)> = None;
        let mut moved = 0.0_f64;
        let mut hint = 0usize;
        for (k, p) in points.iter().enumerate() {
            if let Some((q, _)) = last {
                moved += distance(p, &q);
            }
            let same_step = planned.get(k).map_or(f64::INFINITY, |b| distance(p, b));
            let bound = last
                .map_or(f64::INFINITY, |(_, d)| d + moved)
                .min(same_step);
            // A margin far above rounding keeps the skip exact.
            if bound + 1e-9 <= worst.0 {
                if let Some((q, _)) = &mut last {
                    *q = *p;
                }
                continue;
            }
            let (d2, nearest_chunk) = chunks.nearest_squared(p, hint);
            hint = nearest_chunk;
            let d = d2.sqrt();
            last = Some((*p, d));
            moved = 0.0;
            if d > worst.0 {
                worst = (d, m + 1);
            }
        }
    }
    worst
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    squared(a, b).sqrt()
}

fn squared(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let (x, y, z) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    x * x + y * y + z * z
}

/// A module's planned points in chunks of [`CHUNK`] consecutive ones, each with a
/// bounding ball (centre, radius), for exact nearest-point searches.
struct PointChunks {
    points: Vec<[f64; 3]>,
    balls: Vec<([f64; 3], f64)>,
}

/// Points per chunk: about the square root of a plan's points per module (10^4).
const CHUNK: usize = 64;

impl PointChunks {
    fn new(points: Vec<[f64; 3]>) -> Option<Self> {
        if points.is_empty() {
            return None;
        }
        let balls = points
            .chunks(CHUNK)
            .map(|c| {
                let n = c.len() as f64;
                let mut centre = [0.0; 3];
                for p in c {
                    for (s, v) in centre.iter_mut().zip(p) {
                        *s += v / n;
                    }
                }
                let radius = c.iter().map(|p| distance(p, &centre)).fold(0.0, f64::max);
                (centre, radius)
            })
            .collect();
        Some(Self { points, balls })
    }

    /// The squared distance of `p` from its nearest point, and that point's chunk;
    /// `hint` (a chunk likely near, e.g. the previous answer's) is searched first.
    fn nearest_squared(&self, p: &[f64; 3], hint: usize) -> (f64, usize) {
        let hint = hint.min(self.balls.len() - 1);
        let mut best = (self.scan(hint, p), hint);
        for (i, (centre, radius)) in self.balls.iter().enumerate() {
            if i == hint {
                continue;
            }
            // Every point of the chunk is at least |p - centre| - radius away; the ball
            // is skipped only when that is beyond the best by more than rounding.
            let reach = best.0.sqrt() + radius + 1e-9;
            if squared(p, centre) > reach * reach {
                continue;
            }
            let d2 = self.scan(i, p);
            if d2 < best.0 {
                best = (d2, i);
            }
        }
        best
    }

    fn scan(&self, chunk: usize, p: &[f64; 3]) -> f64 {
        let start = chunk * CHUNK;
        let end = (start + CHUNK).min(self.points.len());
        self.points[start..end]
            .iter()
            .map(|q| squared(p, q))
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The bounded search gives the brute-force answer: a helix of planned points per
    /// module (far more than a chunk), executed points near it and, for one module,
    /// tenths of a metre from it.
    #[test]
    fn deviation_from_paths_is_the_nearest_planned_point_of_the_worst_executed_one() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut executed, mut planned) = (Vec::new(), Vec::new());
        for m in 0..3 {
            let (scale, off_m) = ([0.01, 2.0, 0.3][m], [0.0, 3.0, 0.0][m]);
            let (mut e, mut p) = (Vec::new(), Vec::new());
            for k in 0..1500 {
                let a = k as f64 * 0.004;
                let q = [a.cos(), a.sin(), 0.1 * a];
                p.push(q);
                // Points wander off the path as a random walk (coherent in time).
                let last: [f64; 3] = e.last().copied().unwrap_or(q);
                let step: [f64; 3] =
                    std::array::from_fn(|_| rng.random_range(-1.0..1.0) * scale * 0.01);
                let lift = if k > 700 { off_m } else { 0.0 };
                e.push(std::array::from_fn(|i| {
                    0.9 * last[i] + 0.1 * q[i] + step[i] + if i == 2 { lift * 0.01 } else { 0.0 }
                }));
            }
            executed.push(e);
            planned.push(p);
        }
        let brute = executed
            .iter()
            .zip(&planned)
            .enumerate()
            .flat_map(|(m, (e, p))| {
                e.iter().map(move |x| {
                    let d = p
                        .iter()
                        .map(|q| squared(x, q))
                        .fold(f64::INFINITY, f64::min);
                    (d.sqrt(), m + 1)
                })
            })
            .fold((0.0_f64, 0usize), |w, c| if c.0 > w.0 { c } else { w });
        let got = deviation_from_paths(&executed, &planned);
        assert_eq!(got, brute);
        assert!(
            got.0 > 0.2 && got.1 == 2,
            "the test must leave the path: {got:?}"
        );
    }
}
