//! A timing model fitted from the twin: every cylinder's start delay and arrival for a
//! change, as functions of its direction and its load, and the lengths over time they
//! imply, predicted in microseconds instead of a run of the twin.
//!
//! Why: the planner evaluates thousands of candidate changes per plan; a twin run costs
//! milliseconds (the prototype) to a quarter of a second (20 modules). What a pneumatic
//! change does is set mostly by each cylinder's load: a cylinder leaves its cap once the
//! exhausting chamber's pressure no longer holds the load, and the meter-out orifice sets
//! its speed. So per cylinder the model takes the load ratio `r`: the force the cylinder
//! must exert to hold the arm at rest in the change's start (inverse statics through the
//! reduced engine's recursion), against the motion, over what the gauge supply gives it on
//! the side it moves to (`r` < 0: the arm helps it; `r` near 1: it barely moves), and the
//! same at the change's end. Start delay and arrival are each a quadratic in the two
//! ratios per direction (extending, retracting), fitted by least squares on twin runs of
//! random changes; between the two the length runs linearly from 2 % to 98 % of the
//! stroke. Cylinders the change does not command are predicted to stay.
//!
//! What the model leaves out (how the other cylinders' motion changes a load during the
//! change, a back-driven cylinder's slip) is its error: the largest difference of
//! predicted and twin length over the change (stroke fractions, commanded cylinders and
//! the others), and of start delay and arrival. The bound is set on a calibration set of
//! random changes neither fitted on nor tested on (its largest errors times
//! 1 + [`BOUND_MARGIN`], the lengths capped at the whole stroke), and checked on a third,
//! held-out set: how many held-out changes it holds on is part of the result.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use std::sync::Arc;

use super::model::{TwinError, TwinModel};
use super::reduced::ReducedArm;
use super::replay::{MOTION_THRESHOLD, run_from_rest};
use super::schedule::ends_m;
use crate::kinematics::Code;

/// The features of a start delay or arrival: 1, r0, r0^2, r1, r1^2, r0 r1, tau, tau^2
/// (tau: the inertial time, s).
const FEATURES: usize = 8;

fn features(r_from: f64, r_to: f64, tau: f64) -> [f64; FEATURES] {
    [
        1.0,
        r_from,
        r_from * r_from,
        r_to,
        r_to * r_to,
        r_from * r_to,
        tau,
        tau * tau,
    ]
}

/// One direction's fit: start delay and arrival (s after the command) as quadratics in
/// the load ratios at the change's start and end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DirectionFit {
    pub start_s: [f64; FEATURES],
    pub arrival_s: [f64; FEATURES],
    /// Cylinder-changes the fit was made on.
    pub samples: usize,
    /// The ratios and inertial times seen in the fit (predictions outside are clamped
    /// to them).
    pub ratio_range: [f64; 2],
    pub tau_range_s: [f64; 2],
}

impl DirectionFit {
    fn eval(c: &[f64; FEATURES], r_from: f64, r_to: f64, tau: f64) -> f64 {
        features(r_from, r_to, tau)
            .iter()
            .zip(c)
            .map(|(f, c)| f * c)
            .sum()
    }

    /// Start and arrival for the ratios and the inertial time (each clamped to the
    /// fitted range), s.
    pub fn predict(&self, r_from: f64, r_to: f64, tau: f64) -> (f64, f64) {
        let [lo, hi] = self.ratio_range;
        let (a, b) = (r_from.clamp(lo, hi), r_to.clamp(lo, hi));
        let t = tau.clamp(self.tau_range_s[0], self.tau_range_s[1]);
        let start = Self::eval(&self.start_s, a, b, t).max(0.0);
        let arrival = Self::eval(&self.arrival_s, a, b, t).max(start + 1e-3);
        (start, arrival)
    }
}

/// The fitted model, and its error on held-out changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingModel {
    pub extend: DirectionFit,
    pub retract: DirectionFit,
    /// The stroke time the twin's flows were calibrated to, s (runs last 2.5 of them).
    pub stroke_time_s: f64,
    /// Push (cap side) and pull (annulus) at the gauge supply, N: the ratios' scales.
    pub push_n: f64,
    pub pull_n: f64,
    pub seed: u64,
}

/// What a timing model predicts for one change: each cylinder's start and arrival after
/// the command (None: not commanded), and its ends.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictedChange {
    pub ends_m: Vec<(f64, f64)>,
    pub start_s: Vec<Option<f64>>,
    pub arrival_s: Vec<Option<f64>>,
}

impl PredictedChange {
    /// Cylinder `i`'s predicted length `t_s` after the command, m.
    pub fn length_m(&self, i: usize, t_s: f64) -> f64 {
        let (l0, l1) = self.ends_m[i];
        match (self.start_s[i], self.arrival_s[i]) {
            (Some(a), Some(b)) => {
                let lo = MOTION_THRESHOLD;
                let f = lo + (1.0 - 2.0 * lo) * (t_s - a) / (b - a);
                l0 + (l1 - l0) * f.clamp(0.0, 1.0)
            }
            _ => l0,
        }
    }

    /// When every commanded cylinder is predicted to have arrived, s.
    pub fn duration_s(&self) -> f64 {
        self.arrival_s.iter().flatten().fold(0.0, |a, &b| a.max(b))
    }
}

/// One commanded cylinder of a change: direction, load ratios, and (from the twin) when
/// it started and arrived.
#[derive(Debug, Clone, Copy)]
struct Sample {
    extend: bool,
    r_from: f64,
    r_to: f64,
    tau_s: f64,
    start_s: Option<f64>,
    arrival_s: Option<f64>,
}

/// Per cylinder, a figure for extending and one for retracting.
type PerDirection = Vec<[f64; 2]>;

/// Each cylinder's load ratios at rest in `code`, `[extending, retracting]`: the force
/// against the motion over what the supply gives (module docs); and with `inertia`, its
/// inertial times `[extending, retracting]`, s: how long the supply's force alone takes
/// to move the cylinder's effective mass (1 / (M^-1)_ii) through the stroke from rest,
/// sqrt(2 stroke m / F).
fn ratios(
    model: &Arc<TwinModel>,
    code: &Code,
    push_n: f64,
    pull_n: f64,
    inertia: bool,
) -> Result<(PerDirection, PerDirection), TwinError> {
    let mut arm = ReducedArm::new(model, code)?;
    let forces = arm.holding_forces_n(model);
    let r = forces.iter().map(|&f| [f / push_n, -f / pull_n]).collect();
    let tau = if inertia {
        let stroke = model.params().stroke_m;
        arm.effective_masses_kg(model)?
            .iter()
            .map(|&m| {
                [
                    (2.0 * stroke * m / push_n).sqrt(),
                    (2.0 * stroke * m / pull_n).sqrt(),
                ]
            })
            .collect()
    } else {
        Vec::new()
    };
    Ok((r, tau))
}

impl TimingModel {
    /// The supply's push and pull on `model`'s cylinders, N.
    fn scales(model: &TwinModel) -> (f64, f64) {
        let p = model.params();
        let gauge = p.supply_pa() - p.atmosphere_pa;
        (gauge * p.cap_area_m2(), gauge * p.annulus_area_m2())
    }

    /// What the model predicts for `from -> to` on `model`.
    pub fn predict(
        &self,
        model: &Arc<TwinModel>,
        from: &Code,
        to: &Code,
    ) -> Result<PredictedChange, TwinError> {
        let (at_from, tau) = ratios(model, from, self.push_n, self.pull_n, true)?;
        let (at_to, _) = ratios(model, to, self.push_n, self.pull_n, false)?;
        let ends = ends_m(model, from, to);
        let (mut start, mut arrival) = (Vec::new(), Vec::new());
        for (i, &(l0, l1)) in ends.iter().enumerate() {
            if l0 == l1 {
                start.push(None);
                arrival.push(None);
                continue;
            }
            let extend = l1 > l0;
            let (fit, k) = if extend {
                (&self.extend, 0)
            } else {
                (&self.retract, 1)
            };
            let (a, b) = fit.predict(at_from[i][k], at_to[i][k], tau[i][k]);
            start.push(Some(a));
            arrival.push(Some(b));
        }
        Ok(PredictedChange {
            ends_m: ends,
            start_s: start,
            arrival_s: arrival,
        })
    }
}

/// `count` random changes of an `n`-module arm (seed `seed`), each between two different
/// random codes.
pub fn random_changes(n: usize, count: usize, seed: u64) -> Vec<(Code, Code)> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut draw = || Code::from_states((0..n).map(|_| rng.random_range(0..8u8)).collect());
    let mut out = Vec::with_capacity(count);
    while out.len() < count {
        if let (Some(a), Some(b)) = (draw(), draw())
            && a != b
        {
            out.push((a, b));
        }
    }
    out
}

/// A twin run of one change and its samples.
struct Observed {
    samples: Vec<Sample>,
    run: super::replay::TransitionRun,
}

fn observe(
    model: &Arc<TwinModel>,
    from: &Code,
    to: &Code,
    stroke_time_s: f64,
) -> Result<Observed, TwinError> {
    let (push, pull) = TimingModel::scales(model);
    let (at_from, tau) = ratios(model, from, push, pull, true)?;
    let (at_to, _) = ratios(model, to, push, pull, false)?;
    let run = run_from_rest(
        Arc::clone(model),
        from,
        to,
        stroke_time_s,
        2.5 * stroke_time_s,
    )?;
    let ends = ends_m(model, from, to);
    let samples = ends
        .iter()
        .enumerate()
        .filter(|(_, (l0, l1))| l0 != l1)
        .map(|(i, &(l0, l1))| {
            let extend = l1 > l0;
            let k = usize::from(!extend);
            Sample {
                extend,
                r_from: at_from[i][k],
                r_to: at_to[i][k],
                tau_s: tau[i][k],
                start_s: run.cylinders[i].start_delay_s,
                arrival_s: run.cylinders[i].arrival_s,
            }
        })
        .collect();
    Ok(Observed { samples, run })
}

/// Least squares of `y` on the features of `x` (ridge 1e-9 for a rank-poor set).
fn fit_quadratic(x: &[(f64, f64, f64)], y: &[f64]) -> [f64; FEATURES] {
    let rows = x.len();
    let mut a = DMatrix::<f64>::zeros(rows, FEATURES);
    for (r, &(p, q, t)) in x.iter().enumerate() {
        for (c, f) in features(p, q, t).iter().enumerate() {
            a[(r, c)] = *f;
        }
    }
    let ata = a.transpose() * &a + DMatrix::<f64>::identity(FEATURES, FEATURES) * 1e-9;
    let aty = a.transpose() * DVector::from_column_slice(y);
    let c = ata
        .cholesky()
        .map(|ch| ch.solve(&aty))
        .unwrap_or_else(|| DVector::zeros(FEATURES));
    let mut out = [0.0; FEATURES];
    out.copy_from_slice(c.as_slice());
    out
}

fn fit_direction(samples: &[Sample], extend: bool, stroke_time_s: f64) -> DirectionFit {
    // A cylinder that did not start (or arrive) in the run counts as doing so at its end:
    // the fit then predicts it late, which is where it is.
    let limit = 2.5 * stroke_time_s;
    let these: Vec<&Sample> = samples.iter().filter(|s| s.extend == extend).collect();
    let x: Vec<(f64, f64, f64)> = these.iter().map(|s| (s.r_from, s.r_to, s.tau_s)).collect();
    let start: Vec<f64> = these.iter().map(|s| s.start_s.unwrap_or(limit)).collect();
    let arrival: Vec<f64> = these.iter().map(|s| s.arrival_s.unwrap_or(limit)).collect();
    let (lo, hi) = x.iter().fold(
        (f64::INFINITY, f64::NEG_INFINITY),
        |(lo, hi), &(p, q, _)| (lo.min(p).min(q), hi.max(p).max(q)),
    );
    let (tlo, thi) = x.iter().fold(
        (f64::INFINITY, f64::NEG_INFINITY),
        |(lo, hi), &(_, _, t)| (lo.min(t), hi.max(t)),
    );
    DirectionFit {
        start_s: fit_quadratic(&x, &start),
        arrival_s: fit_quadratic(&x, &arrival),
        samples: these.len(),
        ratio_range: if lo.is_finite() { [lo, hi] } else { [0.0, 0.0] },
        tau_range_s: if tlo.is_finite() {
            [tlo, thi]
        } else {
            [0.0, 0.0]
        },
    }
}

/// How far a prediction is from the twin's run of the same change.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PredictionError {
    /// The largest |predicted - twin| length over the change, fraction of stroke: on the
    /// commanded cylinders, and on the others (which the model predicts still).
    pub commanded: f64,
    pub others: f64,
    /// The largest |predicted - twin| start delay and arrival of a commanded cylinder, s
    /// (a cylinder the twin did not start or bring home counts at the run's end).
    pub start_s: f64,
    pub arrival_s: f64,
}

fn error_of(
    p: &PredictedChange,
    run: &super::replay::TransitionRun,
    stroke_m: f64,
) -> PredictionError {
    let limit = run.times_s.last().copied().unwrap_or(0.0);
    let mut e = PredictionError {
        commanded: 0.0,
        others: 0.0,
        start_s: 0.0,
        arrival_s: 0.0,
    };
    for (i, c) in run.cylinders.iter().enumerate() {
        let worst = run
            .times_s
            .iter()
            .zip(&run.lengths_m[i])
            .map(|(&t, &l)| (p.length_m(i, t) - l).abs() / stroke_m)
            .fold(0.0, f64::max);
        if c.moves {
            e.commanded = e.commanded.max(worst);
            let gap =
                |a: Option<f64>, b: Option<f64>| (a.unwrap_or(limit) - b.unwrap_or(limit)).abs();
            e.start_s = e.start_s.max(gap(p.start_s[i], c.start_delay_s));
            e.arrival_s = e.arrival_s.max(gap(p.arrival_s[i], c.arrival_s));
        } else {
            e.others = e.others.max(worst);
        }
    }
    e
}

/// The bound's margin over the calibration set's largest errors, fixed before any set
/// was drawn (as the speed bounds' [`crate::collision::motion::SPEED_MARGIN`]): the
/// largest of a finite set underestimates the largest of the population.
pub const BOUND_MARGIN: f64 = 0.25;

/// A fitted timing model and its held-out error (`dahm twin timing`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingFit {
    pub model: TimingModel,
    pub fit_changes: usize,
    pub calibration_changes: usize,
    pub test_changes: usize,
    /// Per held-out change: the change and the prediction's error.
    pub held_out: Vec<(String, String, PredictionError)>,
    /// The bound: the calibration set's largest errors times 1 + [`BOUND_MARGIN`]
    /// (lengths capped at 1, the whole stroke).
    pub bound: PredictionError,
    /// The calibration set's largest errors, and the held-out set's.
    pub calibration_max: PredictionError,
    pub held_out_max: PredictionError,
    /// Held-out changes on which every error is within the bound.
    pub held_out_within_bound: usize,
    /// The medians of each over the held-out changes.
    pub median: PredictionError,
    /// The same on the fitted changes (how well the form fits at all).
    pub bound_on_fit: PredictionError,
    /// The constant-speed assumption's error on the held-out changes (every commanded
    /// cylinder leaving on the command and arriving one stroke time later): the largest
    /// and the medians.
    pub constant_speed_bound: PredictionError,
    pub constant_speed_median: PredictionError,
    /// CPU time of one prediction (the median over the held-out changes), s.
    pub predict_cpu_s: f64,
}

/// How many random changes each set of [`fit`] draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimingSets {
    /// Fitted on (seed `seed`).
    pub fit: usize,
    /// The bound set on (seed `seed + 2`).
    pub calibrate: usize,
    /// The bound checked on (seed `seed + 1`).
    pub test: usize,
}

/// Fit a timing model on `sets.fit` random changes of `model` (seed `seed`), set its
/// bound on `sets.calibrate` others (seed `seed + 2`) and check it on `sets.test` more
/// (seed `seed + 1`), each a twin run from rest of 2.5 `stroke_time_s`; runs in
/// parallel, the result the same on any number of threads.
pub fn fit(
    model: &Arc<TwinModel>,
    stroke_time_s: f64,
    sets: TimingSets,
    seed: u64,
    done: &(dyn Fn() + Sync),
) -> Result<TimingFit, TwinError> {
    let n = model.chain().module_count();
    let fit_set = random_changes(n, sets.fit, seed);
    let test_set = random_changes(n, sets.test, seed.wrapping_add(1));
    let calibration_set = random_changes(n, sets.calibrate, seed.wrapping_add(2));
    let observe_all = |set: &[(Code, Code)]| -> Result<Vec<Observed>, TwinError> {
        set.par_iter()
            .map(|(a, b)| {
                let o = observe(model, a, b, stroke_time_s);
                done();
                o
            })
            .collect()
    };
    let fitted = observe_all(&fit_set)?;
    let samples: Vec<Sample> = fitted
        .iter()
        .flat_map(|o| o.samples.iter().copied())
        .collect();
    let (push_n, pull_n) = TimingModel::scales(model);
    let timing = TimingModel {
        extend: fit_direction(&samples, true, stroke_time_s),
        retract: fit_direction(&samples, false, stroke_time_s),
        stroke_time_s,
        push_n,
        pull_n,
        seed,
    };
    let stroke_m = model.params().stroke_m;
    let errors = |set: &[(Code, Code)],
                  obs: &[Observed]|
     -> Result<Vec<(PredictionError, f64)>, TwinError> {
        set.iter()
            .zip(obs)
            .map(|((a, b), o)| {
                let t0 = cpu_time::ThreadTime::now();
                let p = timing.predict(model, a, b)?;
                let cpu = t0.elapsed().as_secs_f64();
                Ok((error_of(&p, &o.run, stroke_m), cpu))
            })
            .collect()
    };
    let on_fit = errors(&fit_set, &fitted)?;
    let calibrated = observe_all(&calibration_set)?;
    let on_calibration = errors(&calibration_set, &calibrated)?;
    let tested = observe_all(&test_set)?;
    let held = errors(&test_set, &tested)?;
    // The constant-speed line as a prediction: 2 % of the stroke at 2 % of the stroke
    // time, 98 % at 98 %.
    let constant: Vec<(PredictionError, f64)> = test_set
        .iter()
        .zip(&tested)
        .map(|((a, b), o)| {
            let ends = ends_m(model, a, b);
            let moving = |i: usize, f: f64| (ends[i].0 != ends[i].1).then_some(f * stroke_time_s);
            let p = PredictedChange {
                start_s: (0..ends.len())
                    .map(|i| moving(i, MOTION_THRESHOLD))
                    .collect(),
                arrival_s: (0..ends.len())
                    .map(|i| moving(i, 1.0 - MOTION_THRESHOLD))
                    .collect(),
                ends_m: ends,
            };
            (error_of(&p, &o.run, stroke_m), 0.0)
        })
        .collect();
    let worst = |v: &[(PredictionError, f64)]| PredictionError {
        commanded: v.iter().map(|e| e.0.commanded).fold(0.0, f64::max),
        others: v.iter().map(|e| e.0.others).fold(0.0, f64::max),
        start_s: v.iter().map(|e| e.0.start_s).fold(0.0, f64::max),
        arrival_s: v.iter().map(|e| e.0.arrival_s).fold(0.0, f64::max),
    };
    let medians = |v: &[(PredictionError, f64)]| {
        let med = |f: fn(&PredictionError) -> f64| {
            super::schedule::median(&v.iter().map(|e| f(&e.0)).collect::<Vec<_>>())
        };
        PredictionError {
            commanded: med(|e| e.commanded),
            others: med(|e| e.others),
            start_s: med(|e| e.start_s),
            arrival_s: med(|e| e.arrival_s),
        }
    };
    let calibration_max = worst(&on_calibration);
    let grown = |e: f64, cap: f64| (e * (1.0 + BOUND_MARGIN)).min(cap);
    let bound = PredictionError {
        commanded: grown(calibration_max.commanded, 1.0),
        others: grown(calibration_max.others, 1.0),
        start_s: grown(calibration_max.start_s, f64::INFINITY),
        arrival_s: grown(calibration_max.arrival_s, f64::INFINITY),
    };
    let within = |e: &PredictionError| {
        e.commanded <= bound.commanded
            && e.others <= bound.others
            && e.start_s <= bound.start_s
            && e.arrival_s <= bound.arrival_s
    };
    Ok(TimingFit {
        fit_changes: fit_set.len(),
        calibration_changes: calibration_set.len(),
        test_changes: test_set.len(),
        bound,
        calibration_max,
        held_out_max: worst(&held),
        held_out_within_bound: held.iter().filter(|e| within(&e.0)).count(),
        median: medians(&held),
        bound_on_fit: worst(&on_fit),
        constant_speed_bound: worst(&constant),
        constant_speed_median: medians(&constant),
        predict_cpu_s: super::schedule::median(&held.iter().map(|e| e.1).collect::<Vec<_>>()),
        held_out: test_set
            .iter()
            .zip(&held)
            .map(|((a, b), e)| (a.to_string(), b.to_string(), e.0))
            .collect(),
        model: timing,
    })
}

impl TimingFit {
    /// The report `dahm twin timing` prints.
    pub fn markdown(&self) -> String {
        let line = |name: &str, e: &PredictionError| {
            format!(
                "| {name} | {:.1} | {:.1} | {:.0} | {:.0} |",
                e.commanded * 100.0,
                e.others * 100.0,
                e.start_s * 1e3,
                e.arrival_s * 1e3
            )
        };
        let fit = |name: &str, f: &DirectionFit| {
            format!(
                "| {name} | {} | {:.2} .. {:.2} | {:.3} .. {:.3} | {} | {} |",
                f.samples,
                f.ratio_range[0],
                f.ratio_range[1],
                f.tau_range_s[0],
                f.tau_range_s[1],
                f.start_s.map(|c| format!("{c:.4}")).join(", "),
                f.arrival_s.map(|c| format!("{c:.4}")).join(", "),
            )
        };
        format!(
            "timing model fitted on {} random changes (seed {}), its bound set on {} others (seed {}: their largest errors x {}) and checked on {} more (seed {}): it holds on {} of {}; one prediction {:.1} us of CPU\n\
             | direction | cylinder-changes | load ratios seen | inertial times seen, s | start s: 1, r0, r0^2, r1, r1^2, r0 r1, tau, tau^2 | arrival s: the same |\n|---|---|---|---|---|---|\n{}\n{}\n\n\
             | prediction against the twin | commanded cylinders, points of stroke | the others | start delay ms | arrival ms |\n|---|---|---|---|---|\n{}\n{}\n{}\n{}\n{}\n{}\n{}\n",
            self.fit_changes,
            self.model.seed,
            self.calibration_changes,
            self.model.seed.wrapping_add(2),
            1.0 + BOUND_MARGIN,
            self.test_changes,
            self.model.seed.wrapping_add(1),
            self.held_out_within_bound,
            self.test_changes,
            self.predict_cpu_s * 1e6,
            fit("extend", &self.model.extend),
            fit("retract", &self.model.retract),
            line(
                &format!("bound (calibration set's largest x {})", 1.0 + BOUND_MARGIN),
                &self.bound
            ),
            line(
                "largest over the calibration changes",
                &self.calibration_max
            ),
            line("largest over the held-out changes", &self.held_out_max),
            line("median over the held-out changes", &self.median),
            line("largest over the fitted changes", &self.bound_on_fit),
            line(
                "the constant-speed line: largest over the held-out changes",
                &self.constant_speed_bound
            ),
            line(
                "the constant-speed line: median",
                &self.constant_speed_median
            ),
        )
    }
}
