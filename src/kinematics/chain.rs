//! A manipulator as a stack of modules, with each module's eight discrete states
//! precomputed (top frame, enclosing ball), forward kinematics of a code, and the
//! prefix/suffix products that let a search re-evaluate one or two changed modules in a
//! few compositions instead of recomputing the chain.

use std::sync::{Arc, Mutex};

use nalgebra::{Isometry3, Vector3};

use super::code::{Code, STATES_PER_MODULE};
use super::index::FrameIndex;
use super::module::{EnclosingBall, KinematicsError, Module, enclosing_ball};
use super::pose::Pose;

/// One discrete state of one module, precomputed.
#[derive(Debug, Clone, Copy)]
pub struct StateInfo<P> {
    pub top_from_base: P,
    /// Module centre and circum radius in the module base frame.
    pub ball: EnclosingBall,
    pub lengths_m: [f64; 3],
}

/// An immutable stack of modules, base first.
#[derive(Debug, Clone)]
pub struct Chain<M: Module> {
    pub name: String,
    pub modules: Vec<M>,
    states: Vec<[StateInfo<M::Pose>; STATES_PER_MODULE]>,
    /// Paper's L_max: sum over modules of the largest base-to-top displacement.
    pub length_max_m: f64,
    /// Suffix tables built so far, per rotation weight (shared by clones).
    suffix_tables: SuffixCache<M::Pose>,
}

type SuffixCache<P> = Arc<Mutex<Vec<(u64, Arc<SuffixTables<P>>)>>>;

/// Largest suffix a table covers: 8^6 = 262 144 frames.
pub const MAX_SUFFIX_MODULES: usize = 6;

/// Every relative frame of the last `k` modules of a chain (tip in the base frame of
/// module `n - k`), for `k = 1 ..= K`, each indexed for nearest-frame queries. Entry
/// `i` of table `k` is the suffix whose states are the base-8 digits of `i`, module
/// `n - k` most significant.
#[derive(Debug)]
pub struct SuffixTables<P: Pose> {
    /// `tables[k - 1]` covers the last `k` modules.
    pub tables: Vec<FrameIndex<P>>,
    /// Wall time the build took, s.
    pub build_seconds: f64,
}

impl<P: Pose> SuffixTables<P> {
    /// The table of the last `k` modules (`1 ..= tables.len()`).
    pub fn table(&self, k: usize) -> Option<&FrameIndex<P>> {
        self.tables.get(k.checked_sub(1)?)
    }

    /// Frames stored over all tables.
    pub fn frames(&self) -> usize {
        self.tables.iter().map(|t| t.frames.len()).sum()
    }
}

/// The states of entry `index` of a `k`-module suffix table, base-most module first.
pub fn suffix_states(k: usize, index: usize) -> impl Iterator<Item = u8> {
    (0..k).map(move |t| ((index >> (3 * (k - 1 - t))) & 7) as u8)
}

impl<M: Module> Chain<M> {
    pub fn new(name: impl Into<String>, modules: Vec<M>) -> Result<Self, KinematicsError> {
        let mut states = Vec::with_capacity(modules.len());
        let mut length_max_m = 0.0;
        for module in &modules {
            let mut table = Vec::with_capacity(STATES_PER_MODULE);
            let mut reach = 0.0_f64;
            for s in 0..STATES_PER_MODULE as u8 {
                let lengths_m = module.state_lengths_m(s);
                let top_from_base = module.top_from_base(lengths_m)?;
                let ball = enclosing_ball(&module.body(lengths_m)?.balls());
                reach = reach.max(top_from_base.origin_m().norm());
                table.push(StateInfo {
                    top_from_base,
                    ball,
                    lengths_m,
                });
            }
            length_max_m += reach;
            let Ok(table) = <[StateInfo<M::Pose>; STATES_PER_MODULE]>::try_from(table) else {
                unreachable!("exactly eight states were pushed")
            };
            states.push(table);
        }
        Ok(Self {
            name: name.into(),
            modules,
            states,
            length_max_m,
            suffix_tables: SuffixCache::default(),
        })
    }

    /// The suffix tables of the last `1 ..= min(K, n)` modules for rotation weight
    /// `w_rot_m_per_rad`, built on first use (about 0.1-0.3 s for K = 6) and shared by
    /// every clone of this chain and every thread.
    pub fn suffix_tables(&self, w_rot_m_per_rad: f64) -> Arc<SuffixTables<M::Pose>> {
        let key = w_rot_m_per_rad.to_bits();
        let mut cache = match self.suffix_tables.lock() {
            Ok(c) => c,
            Err(poisoned) => poisoned.into_inner(),
        };
        if let Some((_, t)) = cache.iter().find(|(k, _)| *k == key) {
            return Arc::clone(t);
        }
        let t0 = std::time::Instant::now();
        let n = self.module_count();
        let mut tables: Vec<FrameIndex<M::Pose>> = Vec::new();
        let mut previous: Vec<M::Pose> = vec![M::Pose::identity()];
        for k in 1..=MAX_SUFFIX_MODULES.min(n) {
            let module = n - k;
            let mut frames = Vec::with_capacity(previous.len() * STATES_PER_MODULE);
            for s in 0..STATES_PER_MODULE as u8 {
                let m = self.top_from_base(module, s);
                frames.extend(previous.iter().map(|rest| m.compose(rest)));
            }
            previous = frames.clone();
            tables.push(FrameIndex::new(frames, w_rot_m_per_rad));
        }
        let built = Arc::new(SuffixTables {
            tables,
            build_seconds: t0.elapsed().as_secs_f64(),
        });
        cache.push((key, Arc::clone(&built)));
        built
    }

    pub fn module_count(&self) -> usize {
        self.modules.len()
    }

    /// Precomputed state `s` of module `k` (0-based).
    #[inline]
    pub fn state(&self, k: usize, s: u8) -> &StateInfo<M::Pose> {
        &self.states[k][s as usize]
    }

    #[inline]
    pub fn top_from_base(&self, k: usize, s: u8) -> &M::Pose {
        &self.states[k][s as usize].top_from_base
    }

    /// Top frame of every module in the manipulator base frame, base module first.
    pub fn frames(&self, code: &Code) -> Vec<M::Pose> {
        let mut acc = M::Pose::identity();
        code.states()
            .iter()
            .enumerate()
            .map(|(k, &s)| {
                acc = acc.compose(self.top_from_base(k, s));
                acc
            })
            .collect()
    }

    /// End-frame (top of the last module) in the base frame.
    pub fn tip(&self, code: &Code) -> M::Pose {
        code.states()
            .iter()
            .enumerate()
            .fold(M::Pose::identity(), |acc, (k, &s)| {
                acc.compose(self.top_from_base(k, s))
            })
    }

    /// Frames at arbitrary actuator lengths (one `[f64; 3]` per module).
    pub fn frames_at_lengths(
        &self,
        lengths_m: &[[f64; 3]],
    ) -> Result<Vec<M::Pose>, KinematicsError> {
        self.compose_frames(lengths_m, |_| None)
    }

    /// Frames at `lengths_m` (as [`Self::frames_at_lengths`]) for lengths on the
    /// constant-speed change `from -> to`: a module the change holds takes its state's
    /// pose from the table (the same function of the same lengths, not solved again).
    pub fn frames_between(
        &self,
        from: &Code,
        to: &Code,
        lengths_m: &[[f64; 3]],
    ) -> Result<Vec<M::Pose>, KinematicsError> {
        self.compose_frames(lengths_m, |k| {
            let s = from.state(k);
            (s == to.state(k)).then(|| self.top_from_base(k, s))
        })
    }

    /// Every module's top frame, module k's pose from `table(k)` when it has one, else
    /// solved at its lengths.
    fn compose_frames<'a>(
        &'a self,
        lengths_m: &[[f64; 3]],
        table: impl Fn(usize) -> Option<&'a M::Pose>,
    ) -> Result<Vec<M::Pose>, KinematicsError> {
        let mut acc = M::Pose::identity();
        self.modules
            .iter()
            .zip(lengths_m)
            .enumerate()
            .map(|(k, (m, l))| {
                acc = match table(k) {
                    Some(pose) => acc.compose(pose),
                    None => acc.compose(&m.top_from_base(*l)?),
                };
                Ok(acc)
            })
            .collect()
    }

    /// Actuator lengths of every module at fraction `t` of the constant-speed motion
    /// `from -> to` (spec "Constant-speed assumption").
    pub fn lengths_between(&self, from: &Code, to: &Code, t: f64) -> Vec<[f64; 3]> {
        (0..self.module_count())
            .map(|k| {
                let a = self.state(k, from.state(k)).lengths_m;
                let b = self.state(k, to.state(k)).lengths_m;
                [0, 1, 2].map(|i| a[i] + (b[i] - a[i]) * t)
            })
            .collect()
    }

    /// 3D embedding of every module's top frame.
    pub fn frames_iso3(&self, code: &Code) -> Vec<Isometry3<f64>> {
        self.frames(code).iter().map(Pose::to_iso3).collect()
    }

    /// Module centres in the manipulator base frame for a code (3D embedding).
    pub fn centres_m(&self, code: &Code) -> Vec<Vector3<f64>> {
        let mut base = M::Pose::identity();
        code.states()
            .iter()
            .enumerate()
            .map(|(k, &s)| {
                let st = self.state(k, s);
                let c = base.transform_point3(&st.ball.centre_m);
                base = base.compose(&st.top_from_base);
                c
            })
            .collect()
    }
}

/// Prefix and suffix products of one code: `prefix[k] = M_0 ... M_{k-1}` (base frame of
/// module k), `suffix[k] = M_k ... M_{n-1}` (tip in the base frame of module k).
#[derive(Debug, Clone)]
pub struct ChainCache<P> {
    pub prefix: Vec<P>,
    pub suffix: Vec<P>,
}

impl<P: Pose> ChainCache<P> {
    pub fn new<M: Module<Pose = P>>(chain: &Chain<M>, code: &Code) -> Self {
        let n = chain.module_count();
        let mut prefix = Vec::with_capacity(n + 1);
        prefix.push(P::identity());
        for k in 0..n {
            let next = prefix[k].compose(chain.top_from_base(k, code.state(k)));
            prefix.push(next);
        }
        let mut suffix = vec![P::identity(); n + 1];
        for k in (0..n).rev() {
            suffix[k] = chain
                .top_from_base(k, code.state(k))
                .compose(&suffix[k + 1]);
        }
        Self { prefix, suffix }
    }

    pub fn tip(&self) -> P {
        self.prefix[self.prefix.len() - 1]
    }

    /// Tip when module `i` takes state `si` (others as cached).
    #[inline]
    pub fn tip_with_one<M: Module<Pose = P>>(&self, chain: &Chain<M>, i: usize, si: u8) -> P {
        self.prefix[i]
            .compose(chain.top_from_base(i, si))
            .compose(&self.suffix[i + 1])
    }

    /// Tip when modules `i < j` take states `si`, `sj`: the middle product
    /// `M_{i+1} ... M_{j-1}` is `prefix[i+1]^-1 prefix[j]`.
    #[inline]
    pub fn tip_with_pair<M: Module<Pose = P>>(
        &self,
        chain: &Chain<M>,
        (i, si): (usize, u8),
        (j, sj): (usize, u8),
    ) -> P {
        debug_assert!(i < j);
        self.prefix[i]
            .compose(chain.top_from_base(i, si))
            .compose(&self.middle(i, j))
            .compose(chain.top_from_base(j, sj))
            .compose(&self.suffix[j + 1])
    }

    /// `M_{i+1} ... M_{j-1}` for `i < j`.
    #[inline]
    pub fn middle(&self, i: usize, j: usize) -> P {
        self.prefix[i + 1].inverse().compose(&self.prefix[j])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::pose::planar_theta_rad;
    use crate::kinematics::{RpsModule, VgtModule};

    #[test]
    fn vgt_stack_4836_matches_spec() {
        let chain = Chain::new("vgt4", vec![VgtModule::case_study(); 4]).unwrap();
        let tip = chain.tip(&"4836".parse().unwrap());
        let t = tip.translation.vector;
        assert!((t.x - -0.083188577).abs() < 1e-9);
        assert!((t.y - 0.238571542).abs() < 1e-9);
        assert!((planar_theta_rad(&tip) - -0.140701437).abs() < 1e-9);
    }

    #[test]
    fn rps_stack_333_matches_spec() {
        let chain = Chain::new("rps3", vec![RpsModule::case_study(); 3]).unwrap();
        let tip = chain.tip(&"333".parse().unwrap());
        let o = tip.translation.vector;
        let z = tip.rotation * Vector3::z();
        let (eo, ez) = (
            [0.029838905, -0.051682499, 0.157393522],
            [0.424583706, -0.735400551, 0.528123760],
        );
        for k in 0..3 {
            assert!((o[k] - eo[k]).abs() < 1e-9);
            assert!((z[k] - ez[k]).abs() < 1e-9);
        }
    }

    #[test]
    fn case_study_length_max_is_one_and_a_half() {
        let vgt = Chain::new("v", vec![VgtModule::case_study(); 20]).unwrap();
        let rps = Chain::new("r", vec![RpsModule::case_study(); 20]).unwrap();
        assert!((vgt.length_max_m - 1.5).abs() < 1e-12);
        assert!((rps.length_max_m - 1.5).abs() < 1e-12);
    }

    #[test]
    fn frames_between_are_the_frames_at_those_lengths() {
        // The plan executor's shortcut must give the very numbers of the full solve:
        // execution results are compared bit for bit across versions.
        let chain = Chain::new("rps6", vec![RpsModule::case_study(); 6]).unwrap();
        let (from, to): (Code, Code) = ("183746".parse().unwrap(), "183261".parse().unwrap());
        for t in [0.0, 0.37, 1.0] {
            let lengths = chain.lengths_between(&from, &to, t);
            let full = chain.frames_at_lengths(&lengths).unwrap();
            let short = chain.frames_between(&from, &to, &lengths).unwrap();
            assert_eq!(full, short, "t = {t}");
        }
        // Held modules 1-3 are the table's; moved ones are not (at t = 0.37).
        let lengths = chain.lengths_between(&from, &to, 0.37);
        let frames = chain.frames_between(&from, &to, &lengths).unwrap();
        assert_eq!(frames[2], chain.frames(&from)[2]);
        assert_ne!(frames[5], chain.frames(&from)[5]);
    }
}
