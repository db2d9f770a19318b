//! What was asked: a start configuration, a desired straight trajectory of frames to a
//! target, and its precision frames (paper, sections 3.1 and 4.4; spec "Frames,
//! distance, interpolation"). Also the paper's random "real problems".

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::collision::ValidityChecker;
use crate::kinematics::{Chain, Code, Module, Pose, STATES_PER_MODULE};

/// A motion-planning problem.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem<P> {
    pub start: Code,
    /// Last frame of the desired trajectory.
    pub target: P,
}

impl<P: Pose> Problem<P> {
    /// The desired trajectory's frame at fraction `t` (straight line, slerp).
    pub fn trajectory_frame(&self, start_frame: &P, t: f64) -> P {
        start_frame.interpolate(&self.target, t)
    }

    /// `n >= 2` precision frames dividing the trajectory equally, `P_1` = the start's
    /// end-frame, `P_n` = the target.
    pub fn precision_frames(&self, start_frame: &P, n: usize) -> Vec<P> {
        let n = n.max(2);
        (0..n)
            .map(|k| self.trajectory_frame(start_frame, k as f64 / (n - 1) as f64))
            .collect()
    }
}

/// A random real problem (section 4.4): start `88...8`; the target is the end-frame of
/// a random configuration whose direct change from the start the checker calls free.
/// Returns the problem and the configuration that defined its target, or `None` when
/// [`REAL_PROBLEM_DRAWS`] random configurations all collide (e.g. a start inside an
/// obstacle).
pub fn random_real_problem<M: Module>(
    chain: &Chain<M>,
    checker: &dyn ValidityChecker,
    seed: u64,
) -> Option<(Problem<M::Pose>, Code)> {
    let n = chain.module_count();
    let start = Code::uniform(n, 7);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..REAL_PROBLEM_DRAWS {
        let states: Vec<u8> = (0..n)
            .map(|_| rng.random_range(0..STATES_PER_MODULE as u8))
            .collect();
        let Some(goal) = Code::from_states(states) else {
            continue;
        };
        if !checker.check_motion(&start, &goal).is_collision() {
            return Some((
                Problem {
                    start,
                    target: chain.tip(&goal),
                },
                goal,
            ));
        }
    }
    None
}

/// Random configurations drawn before a real problem is declared impossible.
pub const REAL_PROBLEM_DRAWS: usize = 10_000;
