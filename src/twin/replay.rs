//! Running the twin: a commanded change with per-cylinder length series beside the
//! constant-speed ideal, the flow-valve calibration on 111 -> 888 / 888 -> 111, and
//! plan execution (the next configuration is commanded once the arm has stopped).

use nalgebra::Isometry3;
use serde::Serialize;

use std::sync::Arc;

use super::model::{TwinError, TwinModel};
use super::pneumatic::FlowSettings;
use super::state::Twin;
use crate::kinematics::{Code, Pose as _, actuator_bits};
use crate::table::markdown_table;

/// Fraction of the stroke that counts as "started" and "arrived".
pub const MOTION_THRESHOLD: f64 = 0.02;

/// What a twin run reports to a recorder, every rigid-body step.
pub trait TwinSink {
    fn step(&mut self, _twin: &Twin, _ideal_lengths_m: &[f64]) {}
    /// Runs that follow one another on the sink's clock start at this offset, s.
    fn set_time_offset(&mut self, _offset_s: f64) {}
}

/// A sink that records nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoSink;
impl TwinSink for NoSink {}

/// One cylinder's comparison with the constant-speed line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CylinderReport {
    /// 1-based, as the paper numbers them.
    pub module: usize,
    pub cylinder: usize,
    /// Largest |twin - ideal| over the run, fraction of stroke.
    pub max_dev: f64,
    pub rms_dev: f64,
    /// From the valve command until 2 % of the stroke is covered (None: did not move).
    pub start_delay_s: Option<f64>,
    /// From the valve command until within 2 % of the target end.
    pub arrival_s: Option<f64>,
    pub moves: bool,
}

/// A change's time series and its report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransitionRun {
    pub from: String,
    pub to: String,
    pub stroke_time_s: f64,
    pub cylinders: Vec<CylinderReport>,
    /// Sample times, s (every `sample_every` steps).
    pub times_s: Vec<f64>,
    /// Per cylinder: twin lengths and constant-speed ideal, m.
    pub lengths_m: Vec<Vec<f64>>,
    pub ideal_m: Vec<Vec<f64>>,
    /// Largest loop-closure drift seen, m.
    pub max_closure_drift_m: f64,
    /// End frame distance and angle from FK of the target after the run.
    pub final_tip_error_m: f64,
    pub final_tip_error_rad: f64,
}

/// How far a run's figures for mirror-image cylinders differ, on a change whose arm and
/// commands are symmetric under the reflection that swaps legs 1 and 3 of every module
/// ([`mirror_defect`]). The model gives mirror images equal figures, so whatever differs
/// is the engine's error: at least half of it lies on one of the two cylinders, with no
/// reference run needed. This is how an unconverged rapier world shows itself (its
/// Gauss-Seidel sweeps the joints in an order the reflection does not keep).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MirrorDefect {
    /// Mirror-image cylinder pairs compared (one per module).
    pub pairs: usize,
    /// Largest difference of max deviation within a pair, fraction of stroke.
    pub max_dev: f64,
    /// Largest difference of start delay within a pair where both start, s.
    pub start_delay_s: f64,
    /// Pairs of which one cylinder starts and the other does not.
    pub starts_in_one_only: usize,
}

/// The mirror-image pairs of `model` (the cylinders of legs 1 and 3 of each module) if
/// the arm, assembled in each of `codes`, is symmetric under the reflection through the
/// base's z axis and the first module's second leg, and legs 1 and 3 of every module have
/// the same state in every code and the same flow settings; None otherwise. Positions of
/// every barrel and rod are compared to 1e-9 m (not the links' inertias: every arm `dahm
/// model generate` writes has them mirrored, a hand-edited URDF may not).
pub fn mirror_pairs(model: &TwinModel, codes: &[&Code]) -> Option<Vec<(usize, usize)>> {
    let cylinders = model.cylinders();
    let mut pairs = Vec::new();
    for (i, c) in cylinders.iter().enumerate().filter(|(_, c)| c.leg == 0) {
        let j = cylinders
            .iter()
            .position(|d| d.module == c.module && d.leg == 2)?;
        if cylinders[j].flow != c.flow {
            return None;
        }
        pairs.push((i, j));
    }
    let leg2 = cylinders.iter().find(|c| c.module == 0 && c.leg == 1)?;
    for code in codes {
        if code.states().iter().any(|&s| {
            let b = actuator_bits(s);
            b[0] != b[2]
        }) {
            return None;
        }
        let poses = model.link_poses(code).ok()?;
        let base = poses.first()?.translation.vector;
        let anchor = poses[leg2.barrel].translation.vector - base;
        let normal = nalgebra::Vector3::z().cross(&anchor);
        let normal = normal.try_normalize(1e-12)?;
        let reflect = |p: nalgebra::Vector3<f64>| p - 2.0 * (p - base).dot(&normal) * normal;
        let at = |link: usize| poses[link].translation.vector;
        for &(i, j) in &pairs {
            let (a, b) = (&cylinders[i], &cylinders[j]);
            if (reflect(at(a.barrel)) - at(b.barrel)).norm() > 1e-9
                || (reflect(at(a.rod)) - at(b.rod)).norm() > 1e-9
            {
                return None;
            }
        }
    }
    Some(pairs)
}

/// The mirror defect of `run`, a change `from -> to` of `model` ([`MirrorDefect`]), or
/// None when the change or the arm is not mirror-symmetric ([`mirror_pairs`]).
pub fn mirror_defect(
    model: &TwinModel,
    from: &Code,
    to: &Code,
    run: &TransitionRun,
) -> Option<MirrorDefect> {
    let pairs = mirror_pairs(model, &[from, to])?;
    let mut d = MirrorDefect {
        pairs: pairs.len(),
        max_dev: 0.0,
        start_delay_s: 0.0,
        starts_in_one_only: 0,
    };
    for (i, j) in pairs {
        let (a, b) = (run.cylinders.get(i)?, run.cylinders.get(j)?);
        d.max_dev = d.max_dev.max((a.max_dev - b.max_dev).abs());
        match (a.start_delay_s, b.start_delay_s) {
            (Some(x), Some(y)) => d.start_delay_s = d.start_delay_s.max((x - y).abs()),
            (None, None) => {}
            _ => d.starts_in_one_only += 1,
        }
    }
    Some(d)
}

impl MirrorDefect {
    /// One line for the transition report.
    pub fn line(&self) -> String {
        format!(
            "mirror check: legs 1 and 3 of each of the {} modules are mirror images in this arm and change; their figures differ by at most {:.2} points of stroke and {:.1} ms{} (the model gives them equal figures: the engine's own error is at least half that)",
            self.pairs,
            self.max_dev * 100.0,
            self.start_delay_s * 1e3,
            if self.starts_in_one_only > 0 {
                format!(
                    ", and in {} pair(s) one cylinder starts and the other does not",
                    self.starts_in_one_only
                )
            } else {
                String::new()
            }
        )
    }
}

/// Constant-speed ideal of a cylinder: `l0 -> l1` in `stroke_time_s` from the command.
fn ideal(l0: f64, l1: f64, t: f64, stroke_time_s: f64) -> f64 {
    l0 + (l1 - l0) * (t / stroke_time_s).clamp(0.0, 1.0)
}

/// Node-to-node length of every cylinder of `model` at the stroke end `code` commands, m.
pub(super) fn commanded_lengths_m(model: &TwinModel, code: &Code) -> Vec<f64> {
    let stroke = model.params().stroke_m;
    model
        .cylinders()
        .iter()
        .map(|c| {
            c.retracted_m
                + if actuator_bits(code.state(c.module))[c.leg] {
                    stroke
                } else {
                    0.0
                }
        })
        .collect()
}

/// The cylinders farther than `fraction` of their stroke from their ends in `ends_m`
/// (model order).
pub(super) fn unsettled<'t>(
    twin: &'t Twin,
    ends_m: &'t [f64],
    fraction: f64,
) -> impl Iterator<Item = usize> + 't {
    let tolerance_m = fraction * twin.model().params().stroke_m;
    ends_m
        .iter()
        .enumerate()
        .filter(move |(i, end)| (twin.cylinder_length(*i).length_m - *end).abs() > tolerance_m)
        .map(|(i, _)| i)
}

pub use crate::planner::plan_file::ValveWindow;

/// One brake window per cylinder (model order): `(on, off)` s after the change's command,
/// or None for a valve not braked (`twin::brake`).
pub type BrakeWindows = Vec<ValveWindow>;

/// How one change's valves are timed: a switching offset per cylinder (`twin::schedule`),
/// a brake window per cylinder (`twin::brake`), either, both or neither (every valve at
/// the command).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ValveTimes {
    pub offsets_s: Option<Vec<f64>>,
    pub brakes_s: Option<BrakeWindows>,
}

impl ValveTimes {
    /// The valves of this change, `from` its start, on a twin with `cylinders` cylinders.
    pub fn valves(&self, from: &Code, cylinders: usize, dt_s: f64) -> Valves<'_> {
        Valves::new(self.offsets_s.as_deref(), cylinders, dt_s)
            .with_brakes(self.brakes_s.as_deref(), from)
    }
}

/// A change's valves, switched on a schedule: valve `i` at `offsets_s[i]` after the
/// change's command (rounded to the twin's step), or every valve at the command; and, with
/// brake windows, valve `i` back to the change's start over `brakes_s[i] = (on, off)` s
/// after the command (the cylinder's own air slows it before its end stop), then to the
/// target again.
#[derive(Debug, Clone)]
pub struct Valves<'a> {
    offsets_s: Option<&'a [f64]>,
    switched: Vec<bool>,
    brakes: Option<(&'a [ValveWindow], Code)>,
    braking: Vec<bool>,
    dt_s: f64,
}

impl<'a> Valves<'a> {
    /// The valves of a twin with `cylinders` cylinders stepping `dt_s`; `offsets_s` one
    /// per cylinder (None, or another length: every valve at the command).
    pub fn new(offsets_s: Option<&'a [f64]>, cylinders: usize, dt_s: f64) -> Self {
        Self {
            offsets_s: offsets_s.filter(|o| o.len() == cylinders),
            switched: vec![false; cylinders],
            brakes: None,
            braking: vec![false; cylinders],
            dt_s,
        }
    }

    /// These valves with brake windows, one per cylinder (None: not braked; another
    /// length: none braked), `from` the change's start configuration.
    pub fn with_brakes(mut self, brakes_s: Option<&'a [ValveWindow]>, from: &Code) -> Self {
        self.brakes = brakes_s
            .filter(|b| b.len() == self.switched.len())
            .map(|b| (b, from.clone()));
        self
    }

    /// Switch toward `code` every valve due `elapsed_s` after the command (each once),
    /// and every brake window's valve that opens or closes by then.
    pub fn switch(&mut self, twin: &mut Twin, code: &Code, elapsed_s: f64) {
        let due = elapsed_s + 0.5 * self.dt_s;
        match self.offsets_s {
            None => {
                if !self.switched.iter().all(|&s| s) {
                    twin.command(code);
                    self.switched.fill(true);
                }
            }
            Some(o) => {
                for (i, &offset) in o.iter().enumerate() {
                    if !self.switched[i] && offset <= due {
                        twin.command_cylinder(i, code);
                        self.switched[i] = true;
                    }
                }
            }
        }
        if let Some((brakes, from)) = &self.brakes {
            for (i, window) in brakes.iter().enumerate() {
                let Some((on, off)) = *window else { continue };
                if !self.switched[i] {
                    continue;
                }
                if !self.braking[i] && due >= on && due < off {
                    twin.command_cylinder(i, from);
                    self.braking[i] = true;
                } else if self.braking[i] && due >= off {
                    twin.command_cylinder(i, code);
                    self.braking[i] = false;
                }
            }
        }
    }
}

/// When a commanded change has ended: every cylinder within `tolerance` (a fraction of
/// its stroke) of its commanded end for [`STOPPED_HOLD_S`], at most `timeout_s` after the
/// command. The rig's rule for "the arm has stopped", as `--on-arrival` commanding, plan
/// execution, the audit and the dynamic checker apply it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settling {
    pub timeout_s: f64,
    pub tolerance: f64,
}

impl Settling {
    /// A tracker for one change on a twin stepping `dt_s`, made at its command.
    pub fn tracker(&self, dt_s: f64) -> Settle {
        Settle {
            hold_steps: (STOPPED_HOLD_S / dt_s).round().max(1.0) as usize,
            // The step at which `timeout_s` has passed, to half a step.
            timeout_steps: ((self.timeout_s / dt_s) - 0.5).ceil().max(1.0) as usize,
            tolerance: self.tolerance,
            still: 0,
            steps: 0,
        }
    }
}

/// Where a change stands after a step ([`Settle::step`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChangeEnd {
    /// Still moving, within its time.
    Moving,
    /// Every cylinder has stayed within the tolerance of its end for the hold time.
    Settled,
    /// Its time is up and it has not settled.
    TimedOut,
}

impl ChangeEnd {
    pub fn ended(self) -> bool {
        self != ChangeEnd::Moving
    }
}

/// Counts the steps since the command and those every cylinder has stayed within the
/// tolerance of its end ([`Settling::tracker`]). Held for 0.25 s, a change cannot count
/// as settled sooner than 0.25 s after its command.
#[derive(Debug, Clone)]
pub struct Settle {
    hold_steps: usize,
    timeout_steps: usize,
    tolerance: f64,
    still: usize,
    steps: usize,
}

impl Settle {
    /// After a step of `twin` commanded to `ends_m`: has the change settled, or timed out?
    pub fn step(&mut self, twin: &Twin, ends_m: &[f64]) -> ChangeEnd {
        self.steps += 1;
        self.still = if unsettled(twin, ends_m, self.tolerance).next().is_none() {
            self.still + 1
        } else {
            0
        };
        if self.still >= self.hold_steps {
            ChangeEnd::Settled
        } else if self.steps >= self.timeout_steps {
            ChangeEnd::TimedOut
        } else {
            ChangeEnd::Moving
        }
    }
}

/// A new state of `model` assembled in `from`, then [`run_transition`] to `to` with
/// nothing recorded: one independent run, as comparisons, ensembles and calibration
/// make them.
pub fn run_from_rest(
    model: Arc<TwinModel>,
    from: &Code,
    to: &Code,
    stroke_time_s: f64,
    duration_s: f64,
) -> Result<TransitionRun, TwinError> {
    let mut twin = Twin::new(model, from)?;
    run_transition(&mut twin, from, to, stroke_time_s, duration_s, &mut NoSink)
}

/// Command `to` and simulate for `duration_s`.
pub fn run_transition(
    twin: &mut Twin,
    from: &Code,
    to: &Code,
    stroke_time_s: f64,
    duration_s: f64,
    sink: &mut dyn TwinSink,
) -> Result<TransitionRun, TwinError> {
    run_braked_transition(twin, from, to, stroke_time_s, duration_s, None, None, sink)
}

/// [`run_transition`] with valve `i` commanded back to `from` over its window
/// `brakes_s[i] = (on, off)` (seconds after the command) and to `to` again after it: a
/// brake before the cylinder reaches its end, whose air then cushions it (`dahm twin
/// transition --brake-s ON,OFF` gives every valve one window). With `until_settled`, the
/// run ends early once every cylinder has stayed within that fraction of its stroke of its
/// end for [`STOPPED_HOLD_S`].
#[allow(clippy::too_many_arguments)]
pub fn run_braked_transition(
    twin: &mut Twin,
    from: &Code,
    to: &Code,
    stroke_time_s: f64,
    duration_s: f64,
    brakes_s: Option<&[Option<(f64, f64)>]>,
    until_settled: Option<f64>,
    sink: &mut dyn TwinSink,
) -> Result<TransitionRun, TwinError> {
    let stroke = twin.model().params().stroke_m;
    let ends: Vec<(f64, f64)> = commanded_lengths_m(twin.model(), from)
        .into_iter()
        .zip(commanded_lengths_m(twin.model(), to))
        .collect();
    let t0 = twin.time_s();
    let n = twin.model().cylinders().len();
    let dt = twin.settings().dt_s;
    let mut valves = Valves::new(None, n, dt).with_brakes(brakes_s, from);
    valves.switch(twin, to, 0.0);
    let steps = (duration_s / dt).round() as usize;
    let target = commanded_lengths_m(twin.model(), to);
    // No early end before the last window has closed.
    let last_window_s = brakes_s
        .into_iter()
        .flatten()
        .flatten()
        .map(|w| w.1)
        .fold(0.0_f64, f64::max);
    let mut settle = until_settled.map(|tolerance| {
        Settling {
            timeout_s: duration_s,
            tolerance,
        }
        .tracker(dt)
    });
    let mut lengths = vec![Vec::with_capacity(steps); n];
    let mut ideals = vec![Vec::with_capacity(steps); n];
    let mut times = Vec::with_capacity(steps);
    let mut drift = 0.0_f64;
    let mut sq = vec![0.0; n];
    let mut max_dev = vec![0.0_f64; n];
    let mut start = vec![None; n];
    let mut arrival = vec![None; n];
    for _ in 0..steps {
        valves.switch(twin, to, twin.time_s() - t0);
        twin.step()?;
        let t = twin.time_s() - t0;
        let ideal_now: Vec<f64> = ends
            .iter()
            .map(|(a, b)| ideal(*a, *b, t, stroke_time_s))
            .collect();
        sink.step(twin, &ideal_now);
        times.push(t);
        for i in 0..n {
            let len = twin.cylinder_length(i).length_m;
            let (l0, l1) = ends[i];
            let dev = (len - ideal_now[i]).abs() / stroke;
            max_dev[i] = max_dev[i].max(dev);
            sq[i] += dev * dev;
            if start[i].is_none() && (len - l0).abs() >= MOTION_THRESHOLD * stroke && l0 != l1 {
                start[i] = Some(t);
            }
            if arrival[i].is_none() && (len - l1).abs() <= MOTION_THRESHOLD * stroke && l0 != l1 {
                arrival[i] = Some(t);
            }
            lengths[i].push(len);
            ideals[i].push(ideal_now[i]);
        }
        drift = drift.max(twin.closure_drift_m());
        if let Some(tracker) = &mut settle
            && tracker.step(twin, &target) == ChangeEnd::Settled
            && t + 0.5 * dt >= last_window_s
        {
            break;
        }
    }
    let tip = twin.tip_error(to);
    Ok(TransitionRun {
        from: from.to_string(),
        to: to.to_string(),
        stroke_time_s,
        cylinders: twin
            .model()
            .cylinders()
            .iter()
            .enumerate()
            .map(|(i, c)| CylinderReport {
                module: c.module + 1,
                cylinder: c.leg + 1,
                max_dev: max_dev[i],
                rms_dev: (sq[i] / times.len().max(1) as f64).sqrt(),
                start_delay_s: start[i],
                arrival_s: arrival[i],
                moves: ends[i].0 != ends[i].1,
            })
            .collect(),
        times_s: times,
        lengths_m: lengths,
        ideal_m: ideals,
        max_closure_drift_m: drift,
        final_tip_error_m: tip.distance_m,
        final_tip_error_rad: tip.angle_rad,
    })
}

/// How far a settled twin sits from forward kinematics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct StaticFidelity {
    /// Largest position distance of any module's top frame from FK, m.
    pub frame_error_m: f64,
    /// Largest rotation angle of any module's top frame from FK, rad.
    pub frame_error_rad: f64,
    pub closure_drift_m: f64,
}

/// Hold the valves in `code` (the twin is assembled there) for `settle_s` and compare
/// every module frame with forward kinematics.
pub fn settle(twin: &mut Twin, code: &Code, settle_s: f64) -> Result<StaticFidelity, TwinError> {
    for _ in 0..(settle_s / twin.settings().dt_s).round() as usize {
        twin.step()?;
    }
    let fk = twin.model().chain().frames(code);
    let frames = twin.module_frames();
    let (mut frame_error_m, mut frame_error_rad) = if frames.len() == fk.len() {
        (0.0_f64, 0.0_f64)
    } else {
        (f64::INFINITY, f64::INFINITY)
    };
    for (t, f) in frames.iter().zip(&fk) {
        frame_error_m = frame_error_m.max(f.position_distance_m(t));
        frame_error_rad = frame_error_rad.max(f.angle_to_rad(t));
    }
    Ok(StaticFidelity {
        frame_error_m,
        frame_error_rad,
        closure_drift_m: twin.closure_drift_m(),
    })
}

/// Calibration result: the settings and the last runs of both directions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    pub stroke_time_s: f64,
    pub flows: Vec<FlowSettings>,
    pub iterations: usize,
    pub extension: TransitionRun,
    pub retraction: TransitionRun,
}

/// Adjust each port's meter-out orifice, like the rig's hand-set valves, until on
/// 111...1 -> 888...8 (rod-side orifices) and back (cap-side orifices) every cylinder
/// arrives at `stroke_time_s`. While the exhaust is choked the piston speed is
/// proportional to the orifice's conductance, so each iteration scales it by the ratio
/// of measured to wanted arrival time.
pub fn calibrate(
    model: &TwinModel,
    start: &[FlowSettings],
    stroke_time_s: f64,
    iterations: usize,
    progress: &dyn crate::progress::Progress,
) -> Result<Calibration, TwinError> {
    let modules = model.chain().module_count();
    let retracted = Code::uniform(modules, 0);
    let extended = Code::uniform(modules, 7);
    let mut flows = start.to_vec();
    let duration = 2.5 * stroke_time_s;
    // Both calibration changes with given settings.
    let run = |from: &Code, to: &Code, flows: &[FlowSettings]| -> Result<_, TwinError> {
        run_from_rest(
            Arc::new(model.with_flows(flows)?),
            from,
            to,
            stroke_time_s,
            duration,
        )
    };
    // Both directions at once, one twin state each (identical to running them in turn).
    let runs = |flows: &[FlowSettings]| -> Result<(TransitionRun, TransitionRun), TwinError> {
        let (e, r) = rayon::join(
            || run(&retracted, &extended, flows),
            || run(&extended, &retracted, flows),
        );
        Ok((e?, r?))
    };
    for _ in 0..iterations.max(1) {
        let (e, r) = runs(&flows)?;
        progress.tick();
        let scale =
            |arrival: Option<f64>| arrival.map_or(2.0, |a| (a / stroke_time_s).clamp(0.25, 4.0));
        for ((f, ce), cr) in flows.iter_mut().zip(&e.cylinders).zip(&r.cylinders) {
            f.rod_out_m3_per_s_pa *= scale(ce.arrival_s);
            f.cap_out_m3_per_s_pa *= scale(cr.arrival_s);
        }
    }
    // Report runs with the final settings.
    let (e, r) = runs(&flows)?;
    progress.tick();
    Ok(Calibration {
        stroke_time_s,
        flows,
        iterations,
        extension: e,
        retraction: r,
    })
}

/// The arm counts as stopped once every cylinder has stayed within 2 % of the stroke of
/// its commanded end for this long (the rig waits for the motion to end).
pub const STOPPED_HOLD_S: f64 = 0.25;

/// The end-frames a plan traces in the twin, per sub-problem, and where it ended.
#[derive(Debug, Clone)]
pub struct Execution {
    pub reached: Vec<Isometry3<f64>>,
    /// End frames every 10 ms, per sub-problem.
    pub traced: Vec<Vec<Isometry3<f64>>>,
    pub duration_s: f64,
    pub max_closure_drift_m: f64,
}

/// Execute a plan's commanded configurations, commanding the next only once the arm
/// has stopped (or after `timeout_s` per change).
pub fn execute(
    twin: &mut Twin,
    commanded: &[Vec<Code>],
    timeout_s: f64,
    sink: &mut dyn TwinSink,
) -> Result<Execution, TwinError> {
    let t0 = twin.time_s();
    let dt = twin.settings().dt_s;
    let sample_every = (0.01 / dt).round().max(1.0) as usize;
    let settling = Settling {
        timeout_s,
        tolerance: MOTION_THRESHOLD,
    };
    let mut reached = Vec::new();
    let mut traced = Vec::new();
    let mut drift = 0.0_f64;
    let tip = |t: &Twin| t.tip();
    for cmds in commanded {
        let mut path = vec![tip(twin)];
        for code in cmds {
            twin.command(code);
            let ends = commanded_lengths_m(twin.model(), code);
            let mut settle = settling.tracker(dt);
            let mut k = 0usize;
            loop {
                twin.step()?;
                k += 1;
                sink.step(twin, &[]);
                if k.is_multiple_of(sample_every) {
                    path.push(tip(twin));
                    drift = drift.max(twin.closure_drift_m());
                }
                if settle.step(twin, &ends).ended() {
                    break;
                }
            }
        }
        reached.push(tip(twin));
        traced.push(path);
    }
    Ok(Execution {
        reached,
        traced,
        duration_s: twin.time_s() - t0,
        max_closure_drift_m: drift,
    })
}

/// One commanded change of an audited plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AuditStep {
    pub from: String,
    pub to: String,
    /// The constant-speed grid check's verdict (paper mode) for this change.
    pub grid_collision_free: bool,
    /// Steps with at least one arm-obstacle contact point in the twin.
    pub contact_steps: usize,
    pub max_penetration_m: f64,
    /// The twin touched an obstacle on a change the grid called free.
    pub missed_by_grid: bool,
}

/// Replay a plan's changes in a twin that has obstacles, commanding each once the arm has
/// stopped; `grid_free[i]` is the grid verdict for change `i`.
pub fn audit(
    twin: &mut Twin,
    sequence: &[Code],
    grid_free: &[bool],
    timeout_s: f64,
    sink: &mut dyn TwinSink,
    progress: &dyn crate::progress::Progress,
) -> Result<Vec<AuditStep>, TwinError> {
    let dt = twin.settings().dt_s;
    let settling = Settling {
        timeout_s,
        tolerance: MOTION_THRESHOLD,
    };
    let mut out = Vec::new();
    for (i, w) in sequence.windows(2).enumerate() {
        twin.command(&w[1]);
        let ends = commanded_lengths_m(twin.model(), &w[1]);
        let mut settle = settling.tracker(dt);
        let (mut contact_steps, mut depth) = (0, 0.0_f64);
        loop {
            twin.step()?;
            sink.step(twin, &ends);
            let contacts = twin.obstacle_contacts();
            if contacts.points > 0 {
                contact_steps += 1;
                depth = depth.max(contacts.max_penetration_m);
            }
            if settle.step(twin, &ends).ended() {
                break;
            }
        }
        let free = grid_free.get(i).copied().unwrap_or(true);
        out.push(AuditStep {
            from: w[0].to_string(),
            to: w[1].to_string(),
            grid_collision_free: free,
            contact_steps,
            max_penetration_m: depth,
            missed_by_grid: free && contact_steps > 0,
        });
        progress.tick();
    }
    Ok(out)
}

impl TransitionRun {
    /// The per-cylinder table as `dahm twin transition` prints it.
    pub fn markdown(&self) -> String {
        let opt = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("{x:.3}"));
        let rows = self.cylinders.iter().map(|c| {
            vec![
                c.module.to_string(),
                c.cylinder.to_string(),
                if c.moves { "yes" } else { "no" }.to_owned(),
                format!("{:.1} %", c.max_dev * 100.0),
                format!("{:.1} %", c.rms_dev * 100.0),
                opt(c.start_delay_s),
                opt(c.arrival_s),
            ]
        });
        format!(
            "{} -> {} (stroke time {} s): final tip error {:.3} mm, {:.3} deg; max closure drift {:.3} mm\n{}",
            self.from,
            self.to,
            self.stroke_time_s,
            self.final_tip_error_m * 1e3,
            self.final_tip_error_rad.to_degrees(),
            self.max_closure_drift_m * 1e3,
            markdown_table(
                &[
                    "module",
                    "cylinder",
                    "moves",
                    "max dev (of stroke)",
                    "rms dev (of stroke)",
                    "start delay s",
                    "arrival s",
                ],
                rows
            )
        )
    }

    /// The JSON `dahm twin transition --json` prints (with the time series if asked).
    pub fn json(&self, series: bool) -> serde_json::Value {
        let mut j = serde_json::json!({
            "from": self.from, "to": self.to, "stroke_time_s": self.stroke_time_s,
            "cylinders": self.cylinders,
            "max_closure_drift_m": self.max_closure_drift_m,
            "final_tip_error_m": self.final_tip_error_m,
        });
        if series {
            j["series"] = serde_json::json!({
                "times_s": self.times_s, "lengths_m": self.lengths_m, "ideal_m": self.ideal_m,
            });
        }
        j
    }
}

impl Calibration {
    /// The JSON `dahm twin calibrate --json` prints.
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "stroke_time_s": self.stroke_time_s,
            "flows": self.flows,
            "extension": self.extension.cylinders,
            "retraction": self.retraction.cylinders,
        })
    }

    /// The calibration file's text for the model at `model_path`, run with `settings`.
    pub fn file_text(
        &self,
        model_path: &std::path::Path,
        settings: &super::TwinSettings,
    ) -> Result<String, toml::ser::Error> {
        let file = super::pneumatic::CalibrationFile {
            stroke_time_s: self.stroke_time_s,
            iterations: self.iterations,
            flow: self.flows.clone(),
        };
        Ok(format!(
            "# Meter-out settings of {} written by `dahm twin calibrate --stroke-time-s {}` ({} iterations, {}).\n# One [[flow]] per cylinder, module-major, leg-minor; conductances in m^3/(s Pa).\n{}",
            model_path.display(),
            self.stroke_time_s,
            self.iterations,
            settings.describe(),
            toml::to_string(&file)?
        ))
    }
}

/// The audit table as `dahm twin audit` prints it.
pub fn audit_markdown(steps: &[AuditStep]) -> String {
    let rows = steps.iter().map(|a| {
        vec![
            format!("{} -> {}", a.from, a.to),
            if a.grid_collision_free {
                "free"
            } else {
                "collision"
            }
            .to_owned(),
            a.contact_steps.to_string(),
            format!("{:.2}", a.max_penetration_m * 1e3),
            if a.missed_by_grid { "YES" } else { "no" }.to_owned(),
        ]
    });
    let missed = steps.iter().filter(|a| a.missed_by_grid).count();
    format!(
        "{}\n{missed} of {} changes touch an obstacle in the twin although the grid called them free",
        markdown_table(
            &[
                "change",
                "grid (constant speed)",
                "twin contact steps",
                "max penetration mm",
                "missed by the grid",
            ],
            rows
        ),
        steps.len()
    )
}
