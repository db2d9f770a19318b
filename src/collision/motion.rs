//! Module motions under the constant-speed assumption, precomputed per distinct module:
//! the frame and enclosing ball at each sample of every state change (8 x 8 pairs), and
//! bounds on how fast any body point can move, which make the certified grid mode and
//! the exact checker continuous rather than sampled.

use nalgebra::Vector3;

use crate::kinematics::{
    Chain, EnclosingBall, KinematicsError, Module, Pose, STATES_PER_MODULE, enclosing_ball,
};

/// Sub-samples per state change used to measure the speed bounds.
pub const SPEED_SAMPLES: usize = 256;
/// Safety factor on the sampled speed maxima. The module motions are analytic in t,
/// so the sampled maximum of a difference quotient converges quadratically; 10 % covers
/// the residual by orders of magnitude at 256 samples.
pub const SPEED_MARGIN: f64 = 1.1;

/// Speed bounds of one module's own motion in one state change, per unit of the
/// normalised time t in [0, 1] (metres or radians per full change).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SpeedBound {
    /// Top-frame origin speed relative to the module base.
    pub top_origin_m: f64,
    /// Top-frame angular speed relative to the module base, rad.
    pub top_angle_rad: f64,
    /// Speed of any body point (part vertices) relative to the module base.
    pub body_m: f64,
}

/// Top frame and body balls at one sample, for difference quotients.
type BodySample<P> = (P, Vec<(Vector3<f64>, f64)>);

/// One sample of a module motion.
#[derive(Debug, Clone, Copy)]
pub struct MotionSample<P> {
    pub top_from_base: P,
    pub ball: EnclosingBall,
}

/// Precomputed motions of one distinct module.
#[derive(Debug, Clone)]
struct ModuleMotion<P> {
    /// `samples[from * 8 + to][i]`, `i = 0..=steps`.
    samples: Vec<Vec<MotionSample<P>>>,
    speed: Vec<SpeedBound>,
    /// Largest distance of any body point or the top origin from the module base origin,
    /// over all lengths of all changes.
    reach_m: f64,
}

/// Motion tables of a whole chain for a given number of steps per change.
#[derive(Debug, Clone)]
pub struct MotionTable<P> {
    pub steps: usize,
    kinds: Vec<ModuleMotion<P>>,
    kind_of: Vec<usize>,
}

fn lerp3(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [0, 1, 2].map(|i| a[i] + (b[i] - a[i]) * t)
}

impl<P: Pose> MotionTable<P> {
    /// Build the tables; `steps` straight segments per change (paper: 2).
    pub fn new<M: Module<Pose = P> + PartialEq>(
        chain: &Chain<M>,
        steps: usize,
    ) -> Result<Self, KinematicsError> {
        let steps = steps.max(1);
        let mut distinct: Vec<&M> = Vec::new();
        let mut kind_of = Vec::with_capacity(chain.module_count());
        for m in &chain.modules {
            let k = match distinct.iter().position(|d| *d == m) {
                Some(k) => k,
                None => {
                    distinct.push(m);
                    distinct.len() - 1
                }
            };
            kind_of.push(k);
        }
        let kinds = distinct
            .iter()
            .map(|m| Self::module_motion(*m, steps))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            steps,
            kinds,
            kind_of,
        })
    }

    fn module_motion<M: Module<Pose = P>>(
        m: &M,
        steps: usize,
    ) -> Result<ModuleMotion<P>, KinematicsError> {
        let n = STATES_PER_MODULE;
        let mut samples = Vec::with_capacity(n * n);
        let mut speed = Vec::with_capacity(n * n);
        let mut reach_m = 0.0_f64;
        for from in 0..n as u8 {
            for to in 0..n as u8 {
                let (la, lb) = (m.state_lengths_m(from), m.state_lengths_m(to));
                let mut row = Vec::with_capacity(steps + 1);
                for i in 0..=steps {
                    let l = lerp3(la, lb, i as f64 / steps as f64);
                    row.push(MotionSample {
                        top_from_base: m.top_from_base(l)?,
                        ball: enclosing_ball(&m.body(l)?.balls()),
                    });
                }
                samples.push(row);
                // Speed bounds from fine difference quotients.
                let mut bound = SpeedBound::default();
                let mut prev: Option<BodySample<P>> = None;
                let count = if from == to { 1 } else { SPEED_SAMPLES };
                for i in 0..=count {
                    let t = i as f64 / count as f64;
                    let l = lerp3(la, lb, t);
                    let top = m.top_from_base(l)?;
                    let balls = m.body(l)?.balls();
                    reach_m = balls
                        .iter()
                        .map(|(p, r)| p.norm() + r)
                        .fold(reach_m.max(top.origin_m().norm()), f64::max);
                    if let Some((p_top, p_balls)) = &prev {
                        let dt = 1.0 / count as f64;
                        bound.top_origin_m =
                            bound.top_origin_m.max(top.position_distance_m(p_top) / dt);
                        bound.top_angle_rad = bound.top_angle_rad.max(top.angle_to_rad(p_top) / dt);
                        let body = balls
                            .iter()
                            .zip(p_balls)
                            .map(|((a, _), (b, _))| (a - b).norm() / dt)
                            .fold(0.0, f64::max);
                        bound.body_m = bound.body_m.max(body);
                    }
                    prev = Some((top, balls));
                }
                if from == to {
                    bound = SpeedBound::default();
                }
                speed.push(SpeedBound {
                    top_origin_m: bound.top_origin_m * SPEED_MARGIN,
                    top_angle_rad: bound.top_angle_rad * SPEED_MARGIN,
                    body_m: bound.body_m * SPEED_MARGIN,
                });
            }
        }
        Ok(ModuleMotion {
            samples,
            speed,
            reach_m: reach_m * 1.01,
        })
    }

    /// Sample `i` (`0..=steps`) of module `k`'s change `from -> to`.
    #[inline]
    pub fn sample(&self, k: usize, from: u8, to: u8, i: usize) -> &MotionSample<P> {
        &self.kinds[self.kind_of[k]].samples[from as usize * STATES_PER_MODULE + to as usize][i]
    }

    #[inline]
    pub fn speed(&self, k: usize, from: u8, to: u8) -> &SpeedBound {
        &self.kinds[self.kind_of[k]].speed[from as usize * STATES_PER_MODULE + to as usize]
    }

    pub fn reach_m(&self, k: usize) -> f64 {
        self.kinds[self.kind_of[k]].reach_m
    }

    /// Upper bound, per unit t, on the speed of any body point of each module in the base
    /// frame during the change `from -> to`: the module's own body speed plus, for every
    /// changing module j below it, the translation and rotation of j's top frame acting
    /// over the lever arm up to module k's farthest body point.
    pub fn body_speed_bounds(&self, from: &[u8], to: &[u8]) -> Vec<f64> {
        let n = from.len();
        let mut out = vec![0.0; n];
        // lever[j] accumulates reach from module j's top to module k's body.
        for k in 0..n {
            let mut v = self.speed(k, from[k], to[k]).body_m;
            let mut lever = self.reach_m(k);
            for j in (0..k).rev() {
                let s = self.speed(j, from[j], to[j]);
                v += s.top_origin_m + s.top_angle_rad * lever;
                lever += self.reach_m(j);
            }
            out[k] = v;
        }
        out
    }
}
