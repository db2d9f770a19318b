//! How far a change's module frames leave the constant-speed path: the cost
//! `--dynamics-weight` adds to a sub-sub-problem's score (`planner::motion::ChangeCost`),
//! so that among changes that reach a frame, those the arm executes closest to the
//! planned path are preferred. The deviation is the largest distance of any module-frame
//! origin from the constant-speed path of that origin (the straight-line lengths'
//! frames), regardless of time, as `PlanExecution::max_deviation_from_path_m` measures it
//! on an executed plan.
//!
//! Two costs: [`TwinDeviation`] measures it on the twin (the change run from rest until
//! it settles, cached per change: about half a second of CPU at 20 modules), and
//! [`DeviationPredictor`] predicts it from the timing model (`twin::timing`) in about a
//! millisecond: every commanded cylinder's start and arrival from its load, the length
//! linear between them, the others still. The prediction is only as good as the timing
//! model: on the counterbalanced 20-module arm that model is a whole stroke off in the
//! median held-out change (`dahm twin timing --model models/rps20_pneumatic.urdf
//! --gravity-m-per-s2 0`), because the held cylinders are pushed off their ends by the
//! arm's inertia and the commanded ones take many stroke times to settle, neither of which
//! it models; so `bench dynamics` weighs the twin's own deviation.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use nalgebra::Vector3;

use super::model::{TwinError, TwinModel};
use super::replay::{Settling, commanded_lengths_m};
use super::state::Twin;
use super::timing::TimingModel;
use crate::kinematics::Code;
use crate::planner::motion::ChangeCost;
use crate::planner::tbt::frame_displacement_m;

/// Every module-frame origin's constant-speed path over a change, as a polyline of
/// [`DEVIATION_SAMPLES`] points.
struct PathTube {
    per_module: Vec<Vec<Vector3<f64>>>,
}

impl PathTube {
    fn new(model: &TwinModel, from: &Code, to: &Code) -> Result<Self, TwinError> {
        let (a, b) = (
            commanded_lengths_m(model, from),
            commanded_lengths_m(model, to),
        );
        let k_max = (DEVIATION_SAMPLES - 1) as f64;
        let mut per_module =
            vec![Vec::with_capacity(DEVIATION_SAMPLES); model.chain().module_count()];
        for k in 0..DEVIATION_SAMPLES {
            let f = k as f64 / k_max;
            let lengths: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x + (y - x) * f).collect();
            for (m, o) in origins(model, &lengths)?.into_iter().enumerate() {
                per_module[m].push(o);
            }
        }
        Ok(Self { per_module })
    }

    /// Distance of module `m`'s origin at `p` from its path, m.
    fn distance(&self, m: usize, p: &Vector3<f64>) -> f64 {
        self.per_module[m]
            .windows(2)
            .map(|w| segment_distance(p, &w[0], &w[1]))
            .fold(f64::INFINITY, f64::min)
    }
}

/// Every module-frame origin at `lengths` (per cylinder, model order), base frame.
fn origins(model: &TwinModel, lengths_m: &[f64]) -> Result<Vec<Vector3<f64>>, TwinError> {
    let chain = model.chain();
    let mut per_module = vec![[0.0; 3]; chain.module_count()];
    for (c, &l) in model.cylinders().iter().zip(lengths_m) {
        per_module[c.module][c.leg] = l;
    }
    let frames = chain
        .frames_at_lengths(&per_module)
        .map_err(|e| TwinError::Joint("deviation".to_owned(), e.to_string()))?;
    Ok(frames.iter().map(|f| f.translation.vector).collect())
}

/// The largest distance of a module-frame origin from its constant-speed path over a
/// recorded run of `from -> to` (`lengths_m[cylinder][sample]`, model order), m, and the
/// module (1-based): what `dahm twin transition` reports beside the cylinders.
pub fn series_deviation_m(
    model: &TwinModel,
    from: &Code,
    to: &Code,
    lengths_m: &[Vec<f64>],
) -> Result<(f64, usize), TwinError> {
    let tube = PathTube::new(model, from, to)?;
    let samples = lengths_m.iter().map(Vec::len).min().unwrap_or(0);
    let mut worst = (0.0_f64, 1);
    for k in 0..samples {
        let at: Vec<f64> = lengths_m.iter().map(|l| l[k]).collect();
        for (m, o) in origins(model, &at)?.iter().enumerate() {
            let d = tube.distance(m, o);
            if d > worst.0 {
                worst = (d, m + 1);
            }
        }
    }
    Ok(worst)
}

/// A change's deviation measured on the twin (module docs), cached per change.
pub struct TwinDeviation {
    model: Arc<TwinModel>,
    settling: Settling,
    cache: Mutex<HashMap<(Code, Code), f64>>,
    runs: AtomicUsize,
}

impl std::fmt::Debug for TwinDeviation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "TwinDeviation({:?}, {} runs)",
            self.settling,
            self.runs()
        )
    }
}

impl TwinDeviation {
    /// Each change run from rest until `settling` says it ended.
    pub fn new(model: Arc<TwinModel>, settling: Settling) -> Self {
        Self {
            model,
            settling,
            cache: Mutex::new(HashMap::new()),
            runs: AtomicUsize::new(0),
        }
    }

    /// Changes run so far.
    pub fn runs(&self) -> usize {
        self.runs.load(Ordering::Relaxed)
    }

    /// The largest distance of a module-frame origin from its constant-speed path while
    /// the twin, at rest in `from`, is commanded to `to` until the change ends (the
    /// origins sampled every 10 ms and at the end), m.
    pub fn measure_m(&self, from: &Code, to: &Code) -> Result<f64, TwinError> {
        if from == to {
            return Ok(0.0);
        }
        let key = (from.clone(), to.clone());
        if let Some(d) = self.cache.lock().ok().and_then(|c| c.get(&key).copied()) {
            return Ok(d);
        }
        let tube = PathTube::new(&self.model, from, to)?;
        let mut twin = Twin::new(Arc::clone(&self.model), from)?;
        let dt = twin.settings().dt_s;
        let every = (0.01 / dt).round().max(1.0) as usize;
        let ends = commanded_lengths_m(&self.model, to);
        let mut settle = self.settling.tracker(dt);
        twin.command(to);
        let mut worst = 0.0_f64;
        let mut k = 0usize;
        loop {
            twin.step()?;
            k += 1;
            let ended = settle.step(&twin, &ends).ended();
            if ended || k.is_multiple_of(every) {
                for (m, f) in twin.module_frames().iter().enumerate() {
                    worst = worst.max(tube.distance(m, &f.translation.vector));
                }
            }
            if ended {
                break;
            }
        }
        self.runs.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut c) = self.cache.lock() {
            c.insert(key, worst);
        }
        Ok(worst)
    }
}

impl ChangeCost for TwinDeviation {
    /// A change the twin cannot run costs infinitely.
    fn cost_m(&self, from: &Code, to: &Code) -> f64 {
        self.measure_m(from, to).unwrap_or(f64::INFINITY)
    }

    fn name(&self) -> &'static str {
        "twin-measured deviation"
    }
}

/// A change's deviation predicted from its kinematic size: `gain` x the root sum of
/// squares of the module-frame origins' displacements ([`frame_displacement_m`]), the
/// gain fitted on twin runs ([`DisplacementCost::fit`]). What the counterbalanced
/// 20-module arm's deviation is made of: when a module's cylinders stop on their ends the
/// arm above it carries on and pushes held cylinders off theirs (a single cylinder of
/// module 1 commanded from `88...8` leaves the path by 641 mm, one of module 15 by 48 mm),
/// so the deviation grows with how far the change moves the arm's mass, and two adjacent
/// modules tilting against each other (the arm above only shifted) leave it by a tenth
/// of one module tilting alone. Microseconds a change against half a second measured, so
/// the IK weighs it on every combination it tries ([`ChangeCost::displacement_gain`]).
#[derive(Debug, Clone)]
pub struct DisplacementCost {
    model: Arc<TwinModel>,
    fit: DisplacementFit,
}

/// How a [`DisplacementCost`]'s gain was fitted and how well it predicts changes it was
/// not fitted on.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DisplacementFit {
    /// Metres of deviation per metre of root-sum-square frame displacement.
    pub gain: f64,
    pub seed: u64,
    pub fitted: usize,
    pub held_out: usize,
    /// On the held-out changes: the twin's median deviation, and the prediction's median
    /// and largest absolute error, m.
    pub median_deviation_m: f64,
    pub median_error_m: f64,
    pub max_error_m: f64,
}

impl DisplacementCost {
    /// Fit the gain by least squares through the origin on `fitted` random changes
    /// measured by `twin` and test it on `held_out` others, all drawn from `seed` as the
    /// planner makes them: a random configuration, and new random states for its last k
    /// modules, k uniform in 1..=n (drawn again until something changes). The changes
    /// run on the current rayon pool.
    pub fn fit(
        twin: &TwinDeviation,
        seed: u64,
        fitted: usize,
        held_out: usize,
    ) -> Result<Self, TwinError> {
        use rand::{Rng, SeedableRng};
        use rayon::prelude::*;
        let model = Arc::clone(&twin.model);
        let chain = model.chain();
        let n = chain.module_count();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let states = crate::kinematics::STATES_PER_MODULE as u8;
        let changes: Vec<(Code, Code)> = (0..fitted + held_out)
            .map(|_| {
                let mut from = Code::uniform(n, 0);
                for m in 0..n {
                    from.set_state(m, rng.random_range(0..states));
                }
                let mut to = from.clone();
                // A change that changes something.
                while to == from {
                    let k = rng.random_range(1..=n);
                    for m in n - k..n {
                        to.set_state(m, rng.random_range(0..states));
                    }
                }
                (from, to)
            })
            .collect();
        let measured: Vec<(f64, f64)> = changes
            .par_iter()
            .map(|(a, b)| Ok((frame_displacement_m(chain, a, b), twin.measure_m(a, b)?)))
            .collect::<Result<_, TwinError>>()?;
        let (train, test) = measured.split_at(fitted);
        let sxx: f64 = train.iter().map(|(x, _)| x * x).sum();
        let sxy: f64 = train.iter().map(|(x, y)| x * y).sum();
        let gain = if sxx > 0.0 { sxy / sxx } else { 0.0 };
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        let errors: Vec<f64> = test.iter().map(|(x, y)| (gain * x - y).abs()).collect();
        let fit = DisplacementFit {
            gain,
            seed,
            fitted,
            held_out,
            median_deviation_m: median(test.iter().map(|(_, y)| *y).collect()),
            median_error_m: median(errors.clone()),
            max_error_m: errors.iter().copied().fold(0.0, f64::max),
        };
        Ok(Self { model, fit })
    }

    pub fn fit_report(&self) -> DisplacementFit {
        self.fit
    }
}

impl ChangeCost for DisplacementCost {
    fn cost_m(&self, from: &Code, to: &Code) -> f64 {
        self.fit.gain * frame_displacement_m(self.model.chain(), from, to)
    }

    fn name(&self) -> &'static str {
        "displacement-predicted deviation"
    }

    fn displacement_gain(&self) -> Option<f64> {
        Some(self.fit.gain)
    }
}

/// Samples of a change's time (and of its constant-speed path), each end included.
pub const DEVIATION_SAMPLES: usize = 16;

/// The timing model's deviation prediction for one arm.
#[derive(Debug, Clone)]
pub struct DeviationPredictor {
    model: Arc<TwinModel>,
    timing: TimingModel,
}

impl DeviationPredictor {
    pub fn new(model: Arc<TwinModel>, timing: TimingModel) -> Self {
        Self { model, timing }
    }

    pub fn timing(&self) -> &TimingModel {
        &self.timing
    }

    /// The predicted largest distance of a module-frame origin from its constant-speed
    /// path over `from -> to`, m (0 for a change to itself).
    pub fn predict_m(&self, from: &Code, to: &Code) -> Result<f64, TwinError> {
        if from == to {
            return Ok(0.0);
        }
        let predicted = self.timing.predict(&self.model, from, to)?;
        let tube = PathTube::new(&self.model, from, to)?;
        let duration = predicted.duration_s();
        let k_max = (DEVIATION_SAMPLES - 1) as f64;
        let cylinders = self.model.cylinders().len();
        let mut worst = 0.0_f64;
        for k in 0..DEVIATION_SAMPLES {
            let t = duration * k as f64 / k_max;
            let at: Vec<f64> = (0..cylinders).map(|i| predicted.length_m(i, t)).collect();
            for (m, o) in origins(&self.model, &at)?.iter().enumerate() {
                worst = worst.max(tube.distance(m, o));
            }
        }
        Ok(worst)
    }
}

/// Distance of `p` from the segment `a`-`b`.
fn segment_distance(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

impl ChangeCost for DeviationPredictor {
    /// A change the model cannot predict (the arm does not assemble) costs infinitely.
    fn cost_m(&self, from: &Code, to: &Code) -> f64 {
        self.predict_m(from, to).unwrap_or(f64::INFINITY)
    }

    fn name(&self) -> &'static str {
        "timing-model deviation"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_distance_is_to_the_nearest_point_of_the_segment() {
        let (a, b) = (Vector3::new(0.0, 0.0, 0.0), Vector3::new(1.0, 0.0, 0.0));
        assert!((segment_distance(&Vector3::new(0.5, 2.0, 0.0), &a, &b) - 2.0).abs() < 1e-15);
        // Beyond an end: the distance to that end.
        let d = segment_distance(&Vector3::new(4.0, 4.0, 0.0), &a, &b);
        assert!((d - 5.0).abs() < 1e-15);
        // A degenerate segment is its point.
        assert!((segment_distance(&Vector3::new(0.0, 3.0, 4.0), &a, &a) - 5.0).abs() < 1e-15);
    }
}
