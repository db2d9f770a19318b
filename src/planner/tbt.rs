//! Two-by-two searching inverse kinematics (paper, section 3.2; Motahari et al. 2013):
//! repeatedly pick a random non-adjacent pair of changeable modules, try all 8 x 8
//! state combinations with the prefix/suffix products (a few compositions each), keep
//! the best by frame distance. The current states are among the combinations, so an
//! iteration never worsens the distance. [`multi_module`] is the generalisation to K
//! modules a step (Motahari, Robotica 2024, "multi-module searching"): all 8^K
//! combinations of K random changeable modules.

use rand::Rng;

use crate::kinematics::{Chain, ChainCache, Code, Module, Pose, STATES_PER_MODULE};

/// Settings of the two-by-two search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TbtOptions {
    /// Iterations per changeable module (paper: 2, i.e. 2 x changeable modules).
    pub iterations_per_module: usize,
    /// Weight of the angle in the frame distance, m/rad (default: 1/20).
    pub w_rot_m_per_rad: f64,
    /// Which search (default: the suffix tables, [`Ik`]).
    pub ik: Ik,
    /// Modules searched together per step by the multi-module search (`Ik::Multi`),
    /// 2..=4: 2 is two-by-two, more is Motahari's 2024 generalisation (8^K combinations a
    /// step). The other searches ignore it.
    pub pending: usize,
}

impl Default for TbtOptions {
    fn default() -> Self {
        Self {
            iterations_per_module: 2,
            w_rot_m_per_rad: crate::kinematics::DEFAULT_W_ROT_M_PER_RAD,
            ik: Ik::default(),
            pending: DEFAULT_PENDING,
        }
    }
}

/// The multi-module search's modules per step by default.
pub const DEFAULT_PENDING: usize = 3;
/// The most modules the multi-module search takes per step (8^4 = 4 096 combinations).
pub const MAX_PENDING: usize = 4;

/// Result of a search: the configuration and its end-frame distance to the target.
#[derive(Debug, Clone, PartialEq)]
pub struct TbtResult {
    pub code: Code,
    pub distance: f64,
    /// Pair evaluations made (64 per iteration).
    pub evaluations: usize,
}

/// Two-by-two search from `start`, changing only modules in `changeable` (sorted,
/// 0-based indices).
pub fn two_by_two<M: Module, R: Rng + ?Sized>(
    chain: &Chain<M>,
    start: &Code,
    target: &M::Pose,
    changeable: &[usize],
    opts: &TbtOptions,
    rng: &mut R,
) -> TbtResult {
    let w = opts.w_rot_m_per_rad;
    let mut code = start.clone();
    let mut cache = ChainCache::new(chain, &code);
    let mut distance = cache.tip().distance(target, w);
    let mut evaluations = 0;
    let iterations = opts.iterations_per_module * changeable.len();
    let n_states = STATES_PER_MODULE as u8;
    for _ in 0..iterations {
        if changeable.is_empty() {
            break;
        }
        if changeable.len() == 1 {
            let i = changeable[0];
            let mut best = (distance, code.state(i));
            for s in 0..n_states {
                let d = cache.tip_with_one(chain, i, s).distance(target, w);
                evaluations += 1;
                if d < best.0 {
                    best = (d, s);
                }
            }
            if best.1 != code.state(i) {
                code.set_state(i, best.1);
                cache = ChainCache::new(chain, &code);
                distance = best.0;
            }
            continue;
        }
        let (i, j) = pick_pair(changeable, rng);
        // tip = prefix[i] * M_i(si) * middle * M_j(sj) * suffix[j+1]
        let left = cache.prefix[i];
        let middle = if j == i + 1 {
            M::Pose::identity()
        } else {
            cache.middle(i, j)
        };
        let right = cache.suffix[j + 1];
        let ys: [M::Pose; STATES_PER_MODULE] =
            std::array::from_fn(|sj| chain.top_from_base(j, sj as u8).compose(&right));
        let xs: [M::Pose; STATES_PER_MODULE] = std::array::from_fn(|si| {
            left.compose(chain.top_from_base(i, si as u8))
                .compose(&middle)
        });
        evaluations += STATES_PER_MODULE * STATES_PER_MODULE;
        // Strictly better than the current states (which are among the 64) by a margin
        // above rounding, so an iteration never worsens the distance.
        if let Some((_, si, sj)) = M::Pose::best_pair(&xs, &ys, target, w, distance - 1e-12) {
            let (si, sj) = (si as u8, sj as u8);
            if (si, sj) != (code.state(i), code.state(j)) {
                code.set_state(i, si);
                code.set_state(j, sj);
                cache = ChainCache::new(chain, &code);
                distance = cache.tip().distance(target, w);
            }
        }
    }
    TbtResult {
        code,
        distance,
        evaluations,
    }
}

/// The root sum of squares of every module-frame origin's displacement between two
/// configurations, m: a change's kinematic size. The twin's deviation of a change from
/// its constant-speed path grows with it (fitted by `twin::deviation::DisplacementCost`),
/// because what leaves the path is the arm above a moving module carried past it when
/// that module's cylinders stop on their ends.
pub fn frame_displacement_m<M: Module>(chain: &Chain<M>, from: &Code, to: &Code) -> f64 {
    Displacement::new(chain, from, 1.0).penalty(chain.frames(to).into_iter())
}

/// A penalty on the size of the change the search proposes: `weight_per_m` x
/// [`frame_displacement_m`]`(from, candidate)` is added to the frame distance.
#[derive(Debug, Clone)]
pub struct Displacement {
    /// Every module-frame origin in the configuration the change starts from.
    pub from_origins_m: Vec<nalgebra::Vector3<f64>>,
    pub weight_per_m: f64,
}

impl Displacement {
    pub fn new<M: Module>(chain: &Chain<M>, from: &Code, weight_per_m: f64) -> Self {
        Self {
            from_origins_m: chain.frames(from).iter().map(|f| f.origin_m()).collect(),
            weight_per_m,
        }
    }

    /// The penalty of frames `frames` (module order, top frames), m.
    fn penalty<P: Pose>(&self, frames: impl Iterator<Item = P>) -> f64 {
        let sq: f64 = frames
            .zip(&self.from_origins_m)
            .map(|(f, o)| (f.origin_m() - o).norm_squared())
            .sum();
        self.weight_per_m * sq.sqrt()
    }
}

/// The configuration between `from` and `to` whose larger displacement from the two
/// ([`frame_displacement_m`]) is least, and that displacement, m: a via configuration
/// that makes one change two smaller ones (`--via-levels`). Coordinate descent (every
/// state of every module, until no single state lowers it) from `from`, `to` and every
/// mix of them that takes the first or the last k changed modules to `to`; the least
/// end kept (ties to the earlier start). It is at most the change's own displacement
/// (`from` itself is a start) and at least half of it (the frame origins' distance is a
/// norm).
pub fn displacement_midpoint<M: Module>(chain: &Chain<M>, from: &Code, to: &Code) -> (Code, f64) {
    let n = chain.module_count();
    let (off_from, off_to) = (
        Displacement::new(chain, from, 1.0),
        Displacement::new(chain, to, 1.0),
    );
    let larger = |c: &Code| {
        let frames = chain.frames(c);
        off_from
            .penalty(frames.iter().copied())
            .max(off_to.penalty(frames.iter().copied()))
    };
    let changed: Vec<usize> = (0..n).filter(|&m| from.state(m) != to.state(m)).collect();
    let mut starts = vec![from.clone(), to.clone()];
    for k in 1..changed.len() {
        for part in [&changed[..k], &changed[changed.len() - k..]] {
            let mut c = from.clone();
            for &m in part {
                c.set_state(m, to.state(m));
            }
            starts.push(c);
        }
    }
    // `from` itself: the larger of 0 and the whole.
    let mut best = (larger(from), from.clone());
    for mut c in starts {
        let mut e = larger(&c);
        loop {
            let mut improved = false;
            for m in 0..n {
                for s in 0..STATES_PER_MODULE as u8 {
                    if s == c.state(m) {
                        continue;
                    }
                    let mut t = c.clone();
                    t.set_state(m, s);
                    let et = larger(&t);
                    if et < e - 1e-12 {
                        (c, e) = (t, et);
                        improved = true;
                    }
                }
            }
            if !improved {
                break;
            }
        }
        if e < best.0 {
            best = (e, c);
        }
    }
    (best.1, best.0)
}

/// Every module frame of a configuration with the states of modules `i <= j` replaced,
/// from the prefix products of the configuration and the frames above `i` and `j`
/// relative to their tops (`i == j`: one module).
struct PairFrames<P> {
    i: usize,
    j: usize,
    /// Frames of modules `i..j` relative to the top of `i`.
    between: Vec<P>,
    /// Frames of modules `j..n` relative to the top of `j`.
    above: Vec<P>,
    /// The base of `j` relative to the top of `i`.
    middle_to_j: P,
}

impl<P: Pose> PairFrames<P> {
    fn new<M: Module<Pose = P>>(
        chain: &Chain<M>,
        cache: &ChainCache<P>,
        i: usize,
        j: usize,
    ) -> Self {
        let n = chain.module_count();
        let top_i_inv = cache.prefix[i + 1].inverse();
        let top_j_inv = cache.prefix[j + 1].inverse();
        Self {
            i,
            j,
            between: (i..j)
                .map(|m| top_i_inv.compose(&cache.prefix[m + 1]))
                .collect(),
            above: (j..n)
                .map(|m| top_j_inv.compose(&cache.prefix[m + 1]))
                .collect(),
            middle_to_j: if j > i {
                top_i_inv.compose(&cache.prefix[j])
            } else {
                P::identity()
            },
        }
    }

    /// The module frames (base frame, module order) with states `si` and `sj`, and the tip.
    fn frames<'a, M: Module<Pose = P>>(
        &'a self,
        chain: &Chain<M>,
        cache: &'a ChainCache<P>,
        si: u8,
        sj: u8,
    ) -> (impl Iterator<Item = P> + 'a, P) {
        let (i, j) = (self.i, self.j);
        let top_i = cache.prefix[i].compose(chain.top_from_base(i, si));
        let top_j = if j > i {
            top_i
                .compose(&self.middle_to_j)
                .compose(chain.top_from_base(j, sj))
        } else {
            top_i
        };
        let tip = top_j.compose(&self.above[self.above.len() - 1]);
        let frames = cache.prefix[1..=i]
            .iter()
            .copied()
            .chain(self.between.iter().map(move |f| top_i.compose(f)))
            .chain(self.above.iter().map(move |f| top_j.compose(f)));
        (frames, tip)
    }
}

/// [`two_by_two`] scoring every combination by distance + the change's
/// [`Displacement`] penalty from the configuration the change starts from (the
/// suffix tables cannot carry a penalty on the frames below them). Every module frame is
/// composed for each of the 64 combinations: O(n) a combination.
pub fn two_by_two_displacement<M: Module, R: Rng + ?Sized>(
    chain: &Chain<M>,
    start: &Code,
    target: &M::Pose,
    changeable: &[usize],
    opts: &TbtOptions,
    penalty: &Displacement,
    rng: &mut R,
) -> TbtResult {
    let w = opts.w_rot_m_per_rad;
    let mut code = start.clone();
    let mut cache = ChainCache::new(chain, &code);
    let score = |cache: &ChainCache<M::Pose>| {
        cache.tip().distance(target, w) + penalty.penalty(cache.prefix[1..].iter().copied())
    };
    let mut best_score = score(&cache);
    let mut evaluations = 0;
    let n_states = STATES_PER_MODULE as u8;
    for _ in 0..opts.iterations_per_module * changeable.len() {
        if changeable.is_empty() {
            break;
        }
        let (i, j) = if changeable.len() == 1 {
            (changeable[0], changeable[0])
        } else {
            pick_pair(changeable, rng)
        };
        let pair = PairFrames::new(chain, &cache, i, j);
        let mut best: Option<(f64, u8, u8)> = None;
        let sj_states = if j > i { n_states } else { 1 };
        for si in 0..n_states {
            for sj in 0..sj_states {
                let (frames, tip) = pair.frames(chain, &cache, si, sj);
                let e = tip.distance(target, w) + penalty.penalty(frames);
                evaluations += 1;
                if best.is_none_or(|b| e < b.0) {
                    best = Some((e, si, sj));
                }
            }
        }
        if let Some((e, si, sj)) = best
            && e < best_score - 1e-12
        {
            code.set_state(i, si);
            if j > i {
                code.set_state(j, sj);
            }
            cache = ChainCache::new(chain, &code);
            best_score = score(&cache);
        }
    }
    TbtResult {
        distance: cache.tip().distance(target, w),
        code,
        evaluations,
    }
}

/// The multi-module search from `start` (`opts.pending` = K modules a step), changing
/// only `changeable` (sorted, 0-based): `iterations_per_module x changeable` steps as
/// two-by-two, each over all 8^K state combinations of K distinct random changeable
/// modules (the first K - 2 enumerated, the last two by [`Pose::best_pair`] over the
/// 64), keeping the best. K = 2 is [`two_by_two`] itself; fewer changeable modules than
/// K search them all at once.
pub fn multi_module<M: Module, R: Rng + ?Sized>(
    chain: &Chain<M>,
    start: &Code,
    target: &M::Pose,
    changeable: &[usize],
    opts: &TbtOptions,
    rng: &mut R,
) -> TbtResult {
    let k = opts.pending.clamp(2, MAX_PENDING).min(changeable.len());
    if k <= 2 {
        return two_by_two(chain, start, target, changeable, opts, rng);
    }
    let w = opts.w_rot_m_per_rad;
    let mut code = start.clone();
    let mut cache = ChainCache::new(chain, &code);
    let mut distance = cache.tip().distance(target, w);
    let mut evaluations = 0;
    let between = |cache: &ChainCache<M::Pose>, i: usize, j: usize| {
        if j == i + 1 {
            M::Pose::identity()
        } else {
            cache.middle(i, j)
        }
    };
    for _ in 0..opts.iterations_per_module * changeable.len() {
        let picked = pick_distinct(changeable, k, rng);
        let (last2, last) = (picked[k - 2], picked[k - 1]);
        let right = cache.suffix[last + 1];
        let ys: [M::Pose; STATES_PER_MODULE] =
            std::array::from_fn(|s| chain.top_from_base(last, s as u8).compose(&right));
        let tail = between(&cache, last2, last);
        let mut best: Option<(f64, usize, usize, usize)> = None;
        // Every state combination of the first k - 2 picked modules, as a base-2^3 number.
        for head in 0..STATES_PER_MODULE.pow((k - 2) as u32) {
            let mut left = cache.prefix[picked[0]];
            for (t, &m) in picked[..k - 2].iter().enumerate() {
                let s = (head >> (3 * t)) & 7;
                left = left
                    .compose(chain.top_from_base(m, s as u8))
                    .compose(&between(&cache, m, picked[t + 1]));
            }
            let xs: [M::Pose; STATES_PER_MODULE] = std::array::from_fn(|s| {
                left.compose(chain.top_from_base(last2, s as u8))
                    .compose(&tail)
            });
            let bound = best.map_or(distance - 1e-12, |b| b.0);
            if let Some((d, si, sj)) = M::Pose::best_pair(&xs, &ys, target, w, bound) {
                best = Some((d, head, si, sj));
            }
        }
        evaluations += STATES_PER_MODULE.pow(k as u32);
        if let Some((_, head, si, sj)) = best {
            for (t, &m) in picked[..k - 2].iter().enumerate() {
                code.set_state(m, ((head >> (3 * t)) & 7) as u8);
            }
            code.set_state(last2, si as u8);
            code.set_state(last, sj as u8);
            cache = ChainCache::new(chain, &code);
            distance = cache.tip().distance(target, w);
        }
    }
    TbtResult {
        code,
        distance,
        evaluations,
    }
}

/// `k` distinct changeable modules drawn at random, sorted (`k <= changeable.len()`).
fn pick_distinct<R: Rng + ?Sized>(changeable: &[usize], k: usize, rng: &mut R) -> Vec<usize> {
    let mut picked = rand::seq::index::sample(rng, changeable.len(), k)
        .into_iter()
        .map(|t| changeable[t])
        .collect::<Vec<_>>();
    picked.sort_unstable();
    picked
}

/// A random pair `i < j` of changeable modules, non-adjacent whenever the set allows.
pub(crate) fn pick_pair<R: Rng + ?Sized>(changeable: &[usize], rng: &mut R) -> (usize, usize) {
    let n = changeable.len();
    let has_non_adjacent = changeable.windows(2).any(|w| w[1] > w[0] + 1) || n >= 3;
    loop {
        let a = changeable[rng.random_range(0..n)];
        let b = changeable[rng.random_range(0..n)];
        if a == b {
            continue;
        }
        let (i, j) = (a.min(b), a.max(b));
        if j == i + 1 && has_non_adjacent {
            continue;
        }
        return (i, j);
    }
}

/// Which search solves the reaching step.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Default,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Ik {
    /// The paper's two-by-two searching method.
    TwoByTwo,
    /// Two-by-two above a suffix table, exact on suffixes of up to 6 modules (default).
    #[default]
    Tables,
    /// The multi-module search: K modules a step (`TbtOptions::pending`, `--pending K`;
    /// Motahari 2024), the baseline the tables are measured against.
    Multi,
}

impl Ik {
    /// Passes of the ramp per sub-problem by default: 1 with two-by-two (the paper's
    /// algorithm), 3 with tables (a pass restarting the ramp from the improved
    /// configuration lets the exact small-suffix stages polish what the large ones
    /// moved; measured in the README's Table I).
    pub fn default_passes(self) -> usize {
        match self {
            Ik::TwoByTwo | Ik::Multi => 1,
            Ik::Tables => 3,
        }
    }
}

crate::named_choices!(Ik, "tbt, tables or multi", {
    Ik::TwoByTwo => "tbt",
    Ik::Tables => "tables",
    Ik::Multi => "multi",
});

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::VgtModule;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn rps20() -> Chain<crate::kinematics::RpsModule> {
        Chain::new("r", vec![crate::kinematics::RpsModule::case_study(); 20]).unwrap()
    }

    #[test]
    fn an_axial_stroke_of_module_1_displaces_every_frame_by_the_stroke() {
        let chain = rps20();
        let long: Code = "88888888888888888888".parse().unwrap();
        let short: Code = "18888888888888888888".parse().unwrap();
        // Equal radii and equal legs: module 1 shortens by 1/20 x (1.5 - 1) = 25 mm and
        // carries the 19 frames above it along, unrotated.
        let expected = 0.025 * 20f64.sqrt();
        let d = frame_displacement_m(&chain, &long, &short);
        assert!((d - expected).abs() < 1e-12, "{d} vs {expected}");
        assert_eq!(frame_displacement_m(&chain, &long, &long), 0.0);
    }

    #[test]
    fn pair_frames_are_the_chains_frames_for_every_combination() {
        let chain = rps20();
        let code: Code = "53771734736813156843".parse().unwrap();
        let cache = ChainCache::new(&chain, &code);
        for (i, j) in [(3, 7), (5, 6), (4, 4), (0, 19), (19, 19)] {
            let pair = PairFrames::new(&chain, &cache, i, j);
            // One module (i == j): its 8 states, sj unused.
            let sj_states = if j > i { 8u8 } else { 1 };
            for si in 0..8u8 {
                for sj in 0..sj_states {
                    let mut c = code.clone();
                    c.set_state(j, sj);
                    c.set_state(i, si);
                    let (frames, tip) = pair.frames(&chain, &cache, si, sj);
                    let frames: Vec<_> = frames.collect();
                    let want = chain.frames(&c);
                    assert_eq!(frames.len(), want.len());
                    for (f, g) in frames.iter().zip(&want) {
                        assert!(
                            f.distance(g, 1.0) < 1e-12,
                            "pair ({i}, {j}) states ({si}, {sj})"
                        );
                    }
                    assert!(tip.distance(&chain.tip(&c), 1.0) < 1e-12);
                }
            }
        }
    }

    #[test]
    fn the_displacement_penalty_trades_distance_for_a_smaller_change() {
        let chain = rps20();
        let start: Code = "88888888888888888888".parse().unwrap();
        // A frame a change of the top three modules reaches: the plain search, free to
        // move all 20, lands on other configurations that reach it too.
        let goal: Code = "88888888888888888537".parse().unwrap();
        let target = chain.tip(&goal);
        let changeable: Vec<usize> = (0..20).collect();
        let opts = TbtOptions {
            ik: Ik::TwoByTwo,
            ..TbtOptions::default()
        };
        let run = |weight: f64, seed: u64| {
            let penalty = Displacement::new(&chain, &start, weight);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            two_by_two_displacement(
                &chain,
                &start,
                &target,
                &changeable,
                &opts,
                &penalty,
                &mut rng,
            )
        };
        let (mut plain_size, mut penalised_size) = (0.0, 0.0);
        for seed in 0..10 {
            // Without a weight it is the two-by-two search, pair for pair.
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let plain = two_by_two(&chain, &start, &target, &changeable, &opts, &mut rng);
            let zero = run(0.0, seed);
            assert!((zero.distance - plain.distance).abs() < 1e-9, "seed {seed}");
            assert!(plain.distance < 0.05, "seed {seed}: {}", plain.distance);
            // A weight no distance gain can pay keeps the start.
            assert_eq!(run(1e6, seed).code, start);
            let some = run(0.2, seed);
            plain_size += frame_displacement_m(&chain, &start, &plain.code);
            penalised_size += frame_displacement_m(&chain, &start, &some.code);
        }
        // Measured: 0.89 m against 1.28 m over the ten seeds.
        assert!(
            penalised_size < 0.8 * plain_size,
            "{penalised_size} vs {plain_size}"
        );
    }

    #[test]
    fn pairs_are_non_adjacent_when_possible() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..1000 {
            let (i, j) = pick_pair(&[16, 17, 18, 19], &mut rng);
            assert!(j > i + 1);
        }
        assert_eq!(pick_pair(&[18, 19], &mut rng), (18, 19));
    }

    #[test]
    fn reaches_a_reachable_target_closely() {
        let chain = Chain::new("v", vec![VgtModule::case_study(); 20]).unwrap();
        let goal: Code = "48361527483615274836".parse().unwrap();
        let target = chain.tip(&goal);
        let all: Vec<usize> = (0..20).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let r = two_by_two(
            &chain,
            &Code::uniform(20, 7),
            &target,
            &all,
            &TbtOptions::default(),
            &mut rng,
        );
        // 40 iterations of two-by-two get within a few millimetres of a reachable frame.
        assert!(r.distance < 0.02, "distance {}", r.distance);
        assert_eq!(r.evaluations, 40 * 64);
    }

    #[test]
    fn three_modules_a_step_never_worsen_and_find_a_three_module_change() {
        let chain = Chain::new("v", vec![VgtModule::case_study(); 6]).unwrap();
        let start = Code::uniform(6, 7);
        // The goal differs from the start in three modules only: one step over those
        // three is exact, so the search ends there (distance 0) whenever it picks them.
        let mut goal = start.clone();
        for (m, s) in [(1, 2), (3, 5), (4, 0)] {
            goal.set_state(m, s);
        }
        let target = chain.tip(&goal);
        let opts = TbtOptions {
            ik: Ik::Multi,
            pending: 3,
            iterations_per_module: 10,
            ..TbtOptions::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let r = multi_module(
            &chain,
            &start,
            &target,
            &[0, 1, 2, 3, 4, 5],
            &opts,
            &mut rng,
        );
        assert!(r.distance < 1e-9, "distance {}", r.distance);
        assert_eq!(r.evaluations, 60 * 512);
        // Never worse than the start, whatever the target.
        let far = chain.tip(&Code::uniform(6, 0));
        let d0 = chain.tip(&start).distance(&far, opts.w_rot_m_per_rad);
        let r = multi_module(&chain, &start, &far, &[2, 3, 4, 5], &opts, &mut rng);
        assert!(r.distance <= d0);
        assert!(
            (0..2).all(|m| r.code.state(m) == 7),
            "only changeable modules move"
        );
    }
}
