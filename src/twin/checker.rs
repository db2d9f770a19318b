//! `--collision dynamic`: a change judged by the motion the pneumatic arm makes, not by
//! the constant-speed motion the planner's other checkers assume.
//!
//! Why the twin itself and not a cheaper prediction: on the counterbalanced 20-module arm
//! the cylinders a change does not command are pushed off their end stops by the arm's
//! inertia, by up to 100 % of their stroke (median 10 %) over the 134 changes of the first
//! two Table I problems' plans, each run from rest (`PlanExecution::max_envelope_excursion`
//! reports it for executions), and the fitted timing model
//! (`twin::timing`) is 100 points of stroke off there. An envelope of "every commanded
//! cylinder anywhere in its stroke, the others at their ends" does not hold, and one that
//! holds is the whole configuration space. So a change is valid when the twin, assembled
//! at rest in `from` and commanded to `to`, settles there (every cylinder within a
//! tolerance of its end for 0.25 s, as `--on-arrival` commanding waits for) without any arm
//! collider coming within `margin_m` of an obstacle at any step (the exact contact query
//! on the twin's own colliders). The verdict is the twin's motion for a change commanded
//! from rest, which is how an arrival-commanded execution starts each change; a fixed
//! period that cuts the motion short starts changes from a moving arm, which no
//! per-change verdict covers. The margin is for the difference between that and an
//! execution whose cylinders sit within the tolerance of their ends when the next change
//! starts.
//!
//! A change the constant-speed checker (`inner`) refuses is refused first (the verdict
//! is conservative there: the twin might clear it). Runs are cached per change: a
//! verdict depends only on the model, the settings, the obstacles and the margin, all
//! fixed per checker.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use serde::Serialize;

use super::contacts::ContactScene;
pub use super::replay::Settling;
use super::replay::{ChangeEnd, ValveTimes, commanded_lengths_m, unsettled};
use super::state::Twin;
use super::{TwinError, TwinModel};
use crate::collision::{ValidityChecker, Verdict};
use crate::kinematics::Code;

/// Default clearance the twin's colliders must keep from every obstacle, m.
pub const DEFAULT_MARGIN_M: f64 = 0.005;
/// Default longest a change may take to settle, in constant-speed stroke times (the
/// `--on-arrival` commanding's timeout).
pub const DEFAULT_TIMEOUT_STROKES: f64 = 5.0;
/// The same with `--collision dynamic`: every cylinder of the counterbalanced 20-module
/// arm is within [`DYNAMIC_TOLERANCE`] of its end 1.0 to 18.7 s after a change (median
/// 7 s; 3 of the 134 changes of the first two Table I problems' plans not within 20 s),
/// so 5 stroke times would refuse most of its changes for settling alone.
pub const DYNAMIC_TIMEOUT_STROKES: f64 = 15.0;
/// How close to its end every cylinder must be for a change to have settled with
/// `--collision dynamic`, a fraction of the stroke: 2 % (the `--on-arrival` default)
/// leaves the 20-module arm's end-frame 15 mm from where the configuration puts it
/// (mean error I of the first plans), three times the allowable error.
pub const DYNAMIC_TOLERANCE: f64 = 0.002;

/// How a change's valves are timed (switching offsets, `twin::schedule`; brake windows,
/// `twin::brake`); the checker runs every change so.
pub type ValveTiming<'a> = &'a (dyn Fn(&Code, &Code) -> Result<ValveTimes, TwinError> + Sync);

/// Why a change was refused, or that it was not.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Judgement {
    /// The twin settled in `to` keeping the margin.
    Free,
    /// The constant-speed checker refused it (the twin was not run).
    ConstantSpeed,
    /// A collider came within the margin.
    Contact,
    /// Some cylinder was not settled at the timeout.
    NotSettled,
    /// The twin could not run the change (it diverged or could not assemble `from`).
    Failed,
}

/// The twin's verdict on one change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChangeCheck {
    pub verdict: Verdict,
    pub judgement: Judgement,
    /// From the command: when the contact happened or the arm settled, s.
    pub time_s: f64,
    /// The nearest approach within the margin (m, negative: overlap), or the margin
    /// when none came within it.
    pub clearance_m: f64,
}

/// Counts of a checker's work.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct TwinCheckStats {
    /// Changes simulated, and the cache's answers.
    pub runs: usize,
    pub cache_hits: usize,
    /// Simulated seconds over all runs.
    pub simulated_s: f64,
}

/// The dynamic validity checker (see the module's documentation).
pub struct TwinChecker<'a> {
    inner: &'a dyn ValidityChecker,
    model: Arc<TwinModel>,
    scene: Option<Arc<ContactScene>>,
    margin_m: f64,
    settling: Settling,
    valve_timing: Option<ValveTiming<'a>>,
    tracking: Option<crate::twin::tracking::Tracking>,
    cache: Mutex<HashMap<(Code, Code), ChangeCheck>>,
    runs: AtomicUsize,
    hits: AtomicUsize,
    simulated_us: AtomicU64,
}

impl std::fmt::Debug for TwinChecker<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "TwinChecker(inner {}, margin {} m, {:?}, valves {})",
            self.inner.name(),
            self.margin_m,
            self.settling,
            match (self.tracking.is_some(), self.valve_timing.is_some()) {
                (true, _) => "tracking",
                (false, true) => "scheduled",
                (false, false) => "at the command",
            }
        )
    }
}

impl<'a> TwinChecker<'a> {
    /// A checker of `model`'s changes among `scene`'s obstacles (None: no obstacles, only
    /// settling counts), each change first judged by `inner`.
    pub fn new(
        inner: &'a dyn ValidityChecker,
        model: Arc<TwinModel>,
        scene: Option<Arc<ContactScene>>,
        margin_m: f64,
        settling: Settling,
    ) -> Self {
        Self {
            inner,
            model,
            scene,
            margin_m,
            settling,
            valve_timing: None,
            tracking: None,
            cache: Mutex::new(HashMap::new()),
            runs: AtomicUsize::new(0),
            hits: AtomicUsize::new(0),
            simulated_us: AtomicU64::new(0),
        }
    }

    /// Every change run with its valves switched as `timing` says (a valve schedule)
    /// instead of all at the command; a change whose timing cannot be found is refused
    /// (`Judgement::Failed`).
    pub fn with_valve_timing(mut self, timing: ValveTiming<'a>) -> Self {
        self.valve_timing = Some(timing);
        self
    }

    /// Every change run with its valves tracking the constant-speed path
    /// (`twin::tracking`, after any valve timing), as executions with `--schedule track`
    /// run them.
    pub fn with_tracking(mut self, tracking: Option<crate::twin::tracking::Tracking>) -> Self {
        self.tracking = tracking;
        self
    }

    pub fn margin_m(&self) -> f64 {
        self.margin_m
    }

    pub fn settling(&self) -> Settling {
        self.settling
    }

    /// The work done so far.
    pub fn stats(&self) -> TwinCheckStats {
        TwinCheckStats {
            runs: self.runs.load(Ordering::Relaxed),
            cache_hits: self.hits.load(Ordering::Relaxed),
            simulated_s: self.simulated_us.load(Ordering::Relaxed) as f64 * 1e-6,
        }
    }

    /// Judge the change `from -> to` (cached).
    pub fn check_change(&self, from: &Code, to: &Code) -> ChangeCheck {
        let inner = self.inner.check_motion(from, to);
        if inner.is_collision() || from == to {
            return ChangeCheck {
                verdict: inner,
                judgement: if inner.is_collision() {
                    Judgement::ConstantSpeed
                } else {
                    Judgement::Free
                },
                time_s: 0.0,
                clearance_m: self.margin_m,
            };
        }
        let key = (from.clone(), to.clone());
        if let Some(c) = self.cache.lock().ok().and_then(|c| c.get(&key).copied()) {
            self.hits.fetch_add(1, Ordering::Relaxed);
            return c;
        }
        let check = self.run(from, to);
        self.runs.fetch_add(1, Ordering::Relaxed);
        self.simulated_us
            .fetch_add((check.time_s * 1e6) as u64, Ordering::Relaxed);
        if let Ok(mut c) = self.cache.lock() {
            c.insert(key, check);
        }
        check
    }

    /// One run of the twin from rest in `from`, commanded to `to`.
    fn run(&self, from: &Code, to: &Code) -> ChangeCheck {
        let failed = ChangeCheck {
            verdict: Verdict::Collision { first_module: 0 },
            judgement: Judgement::Failed,
            time_s: 0.0,
            clearance_m: self.margin_m,
        };
        let times = match self.valve_timing.map(|timing| timing(from, to)).transpose() {
            Ok(t) => t.unwrap_or_default(),
            Err(_) => return failed,
        };
        let Ok(mut twin) = Twin::new(Arc::clone(&self.model), from) else {
            return failed;
        };
        let dt = twin.settings().dt_s;
        let ends = commanded_lengths_m(&self.model, to);
        let mut valves = times.valves(from, ends.len(), dt);
        let mut settle = self.settling.tracker(dt);
        let mut tracker = self
            .tracking
            .map(|law| crate::twin::tracking::Tracker::new(law, &twin, from, to));
        let mut k = 0usize;
        loop {
            valves.switch(&mut twin, to, k as f64 * dt);
            if let Some(tracker) = &mut tracker {
                tracker.drive(&mut twin, from, to, k as f64 * dt);
            }
            if twin.step().is_err() {
                return ChangeCheck {
                    time_s: k as f64 * dt,
                    ..failed
                };
            }
            k += 1;
            let elapsed = k as f64 * dt;
            if let Some(scene) = &self.scene
                && let Some((distance_m, link)) =
                    scene.nearest_within(twin.link_poses(), self.margin_m)
            {
                let module = self.model.tree().link_module[link].unwrap_or(0);
                return ChangeCheck {
                    verdict: Verdict::Collision {
                        first_module: module,
                    },
                    judgement: Judgement::Contact,
                    time_s: elapsed,
                    clearance_m: distance_m,
                };
            }
            let end = settle.step(&twin, &ends);
            if end == ChangeEnd::Settled {
                return ChangeCheck {
                    verdict: Verdict::Free,
                    judgement: Judgement::Free,
                    time_s: elapsed,
                    clearance_m: self.margin_m,
                };
            }
            if end == ChangeEnd::TimedOut {
                // The lowest module with a cylinder away from its end is to blame.
                let module = unsettled(&twin, &ends, self.settling.tolerance)
                    .map(|i| self.model.cylinders()[i].module)
                    .min()
                    .unwrap_or(0);
                return ChangeCheck {
                    verdict: Verdict::Collision {
                        first_module: module,
                    },
                    judgement: Judgement::NotSettled,
                    time_s: elapsed,
                    clearance_m: self.margin_m,
                };
            }
        }
    }
}

impl ValidityChecker for TwinChecker<'_> {
    fn check_motion(&self, from: &Code, to: &Code) -> Verdict {
        self.check_change(from, to).verdict
    }

    fn name(&self) -> &'static str {
        "dynamic"
    }
}
