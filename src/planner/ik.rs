//! The inverse kinematics inside the paper's decomposition: which configuration of the
//! changeable modules brings the end-frame closest to a frame. Three searches:
//!
//! - `two-by-two` (the paper, section 3.2): random pairs of changeable modules, all 64
//!   state combinations each;
//! - `multi` (Motahari 2024): K random changeable modules a step, all 8^K combinations
//!   (K = 2 is two-by-two);
//! - `tables` (dahm): meet in the middle. The changeable modules are always the last m
//!   (the ramp and RFC's anterior modules are suffixes), so the last k = min(m, 6)
//!   modules are looked up in the chain's suffix table (every one of their 8^k relative
//!   frames in a k-d tree, see [`crate::kinematics::SuffixTables`]): for a frame F at
//!   the base of module n - k the best suffix is the table's nearest frame to
//!   F^-1 target, because the metric is invariant under rigid motions. With m <= 6 the
//!   answer is the optimum (exactly for tables of up to 4 096 frames, within 2 % of the
//!   best distance beyond, unless the leaf neighbour is farther than 0.1); with more, the m - k modules above the table are searched
//!   two-by-two, each of the 64 combinations scored with its best suffix.
//!
//! [`table_polish`] is the tables search's exhaustive neighbourhood (every pair of
//! modules above the table in turn) followed by random kicks (an iterated local search),
//! which the planner runs once on an RFC sub-problem that ends outside the allowable
//! error.

use rand::Rng;

pub use super::tbt::Ik;
use super::tbt::{TbtOptions, TbtResult, multi_module, pick_pair, two_by_two};
use crate::kinematics::chain::suffix_states;
use crate::kinematics::{
    Chain, ChainCache, Code, FrameIndex, Module, Nearest, Pose, STATES_PER_MODULE,
};

/// Search from `start`, changing only `changeable` (sorted, 0-based), with the IK
/// `opts.ik` selects.
pub fn solve<M: Module, R: Rng + ?Sized>(
    chain: &Chain<M>,
    start: &Code,
    target: &M::Pose,
    changeable: &[usize],
    opts: &TbtOptions,
    rng: &mut R,
) -> TbtResult {
    match opts.ik {
        Ik::TwoByTwo => two_by_two(chain, start, target, changeable, opts, rng),
        Ik::Tables => table_search(chain, start, target, changeable, opts, rng),
        Ik::Multi => multi_module(chain, start, target, changeable, opts, rng),
    }
}

/// Write entry `index` of the `k`-module suffix table into `code`'s last `k` modules.
fn set_suffix(code: &mut Code, k: usize, index: usize) {
    let n = code.len();
    for (t, s) in suffix_states(k, index).enumerate() {
        code.set_state(n - k + t, s);
    }
}

/// Tables up to this size are searched exactly; larger ones to within
/// [`RELATIVE_SLACK`] of their best distance (an exact search far from every entry would
/// visit most of a 262 144-frame table and gain nothing a later step keeps).
const EXACT_TABLE_FRAMES: usize = 4096;
const RELATIVE_SLACK: f64 = 0.02;
/// Feature neighbours re-ranked at most in a large table.
const MAX_CANDIDATES: usize = 128;
/// Beyond this distance (frame metric, m + w rad) from the approximate neighbour a large
/// table is not searched further: the query lies outside the table's frames, where the
/// k-d tree can prune little (measured on Table I's 262 144-frame tables: 1.6 ms a
/// query beyond 0.1 against 35 us below 0.005, the far queries taking three quarters of
/// the planner's CPU time) and the closer entry would not reach the frame anyway (twenty
/// times the default allowable error): the planner then moves more modules. The leaf
/// neighbour can be several times farther than the nearest entry: at 0.05 some ik-gap
/// targets within 0.015 of a table frame lost their optimum, at 0.1 none did.
const FAR_QUERY: f64 = 0.1;

/// The best suffix for a frame `f` at the base of the table's first module: exact (up
/// to the slack above, and not beyond [`FAR_QUERY`]) when `exact`, else the
/// approximate neighbour.
fn best_suffix<P: Pose>(table: &FrameIndex<P>, f: &P, target: &P, exact: bool) -> Option<Nearest> {
    let relative = f.inverse().compose(target);
    if !exact {
        return table.nearest_approx(&relative);
    }
    if table.frames.len() <= EXACT_TABLE_FRAMES {
        return table.nearest_exact(&relative);
    }
    let rough = table.nearest_approx(&relative)?;
    if rough.distance > FAR_QUERY {
        return Some(rough);
    }
    table.nearest_within(&relative, RELATIVE_SLACK * rough.distance, MAX_CANDIDATES)
}

/// The `tables` search (see the module docs). Changeable sets that are not a suffix of
/// the chain fall back to two-by-two.
pub fn table_search<M: Module, R: Rng + ?Sized>(
    chain: &Chain<M>,
    start: &Code,
    target: &M::Pose,
    changeable: &[usize],
    opts: &TbtOptions,
    rng: &mut R,
) -> TbtResult {
    let n = chain.module_count();
    let m = changeable.len();
    let is_suffix = m > 0 && changeable.iter().enumerate().all(|(t, &k)| k == n - m + t);
    if !is_suffix {
        return two_by_two(chain, start, target, changeable, opts, rng);
    }
    let w = opts.w_rot_m_per_rad;
    let tables = chain.suffix_tables(w);
    let k = m.min(tables.tables.len());
    let Some(table) = tables.table(k) else {
        return two_by_two(chain, start, target, changeable, opts, rng);
    };
    let table_base = n - k;
    let upper = &changeable[..m - k];
    let mut code = start.clone();
    let mut cache = ChainCache::new(chain, &code);
    let mut distance = cache.tip().distance(target, w);
    let mut evaluations = 0;
    // The current prefix with its best suffix.
    if let Some(r) = best_suffix(table, &cache.prefix[table_base], target, upper.is_empty()) {
        evaluations += 1;
        if r.distance < distance - 1e-12 {
            set_suffix(&mut code, k, r.index);
            cache = ChainCache::new(chain, &code);
            distance = cache.tip().distance(target, w);
        }
    }
    if upper.is_empty() {
        return TbtResult {
            code,
            distance,
            evaluations,
        };
    }
    // Up to `iterations_per_module x m` steps, as two-by-two; a run of as many steps
    // without improvement as there are modules above the table ends the search early
    // (each step costs 64 table queries, so a converged search should not go on).
    let mut stalled = 0;
    for _ in 0..opts.iterations_per_module * m {
        if stalled >= upper.len() {
            break;
        }
        // Above the table: one module (8 states) or a pair (64 combinations), the rest
        // of the prefix as it is.
        let (i, j) = if upper.len() == 1 {
            (upper[0], upper[0])
        } else {
            pick_pair(upper, rng)
        };
        let (best, step_evaluations) =
            pair_step(chain, table, &cache, target, (i, j), table_base, distance);
        evaluations += step_evaluations;
        stalled += 1;
        if let Some(step) = best {
            stalled = 0;
            (cache, distance) = take_step(chain, &mut code, k, (i, j), step, target, w);
        }
    }
    with_exact_suffix(
        chain,
        table,
        k,
        code,
        &cache,
        target,
        w,
        distance,
        evaluations,
    )
}

/// Modules `i` and `j` to the step's states and the table's modules to its suffix; the
/// prefix products and the distance to `target` of the result.
fn take_step<M: Module>(
    chain: &Chain<M>,
    code: &mut Code,
    k: usize,
    (i, j): (usize, usize),
    (_, si, sj, index): (f64, u8, u8, usize),
    target: &M::Pose,
    w_rot_m_per_rad: f64,
) -> (ChainCache<M::Pose>, f64) {
    code.set_state(i, si);
    code.set_state(j, sj);
    set_suffix(code, k, index);
    let cache = ChainCache::new(chain, code);
    let distance = cache.tip().distance(target, w_rot_m_per_rad);
    (cache, distance)
}

/// The end of a tables search: the exact best suffix of `code`'s prefix (`cache` its
/// products, `distance` its distance), taken when it is closer, counted as one more
/// evaluation.
#[allow(clippy::too_many_arguments)]
fn with_exact_suffix<M: Module>(
    chain: &Chain<M>,
    table: &FrameIndex<M::Pose>,
    k: usize,
    mut code: Code,
    cache: &ChainCache<M::Pose>,
    target: &M::Pose,
    w_rot_m_per_rad: f64,
    mut distance: f64,
    mut evaluations: usize,
) -> TbtResult {
    let table_base = chain.module_count() - k;
    if let Some(r) = best_suffix(table, &cache.prefix[table_base], target, true) {
        evaluations += 1;
        if r.distance < distance - 1e-12 {
            set_suffix(&mut code, k, r.index);
            distance = ChainCache::new(chain, &code)
                .tip()
                .distance(target, w_rot_m_per_rad);
        }
    }
    TbtResult {
        code,
        distance,
        evaluations,
    }
}

/// One step above the table: every state of module `i` (when `i == j`) or every state
/// pair of modules `i < j`, the rest of the prefix as it is, each scored with its best
/// suffix (approximate); the best that beats `distance`, as (distance, s_i, s_j, suffix
/// index), and the evaluations made (8 or 64).
fn pair_step<M: Module>(
    chain: &Chain<M>,
    table: &FrameIndex<M::Pose>,
    cache: &ChainCache<M::Pose>,
    target: &M::Pose,
    (i, j): (usize, usize),
    table_base: usize,
    distance: f64,
) -> (Option<(f64, u8, u8, usize)>, usize) {
    let n_states = STATES_PER_MODULE as u8;
    let to_table = |after: usize| {
        cache.prefix[after + 1]
            .inverse()
            .compose(&cache.prefix[table_base])
    };
    let mut best: Option<(f64, u8, u8, usize)> = None;
    let consider = |f: M::Pose, si: u8, sj: u8, best: &mut Option<(f64, u8, u8, usize)>| {
        if let Some(r) = best_suffix(table, &f, target, false) {
            let bound = best.map_or(distance - 1e-12, |b| b.0);
            if r.distance < bound {
                *best = Some((r.distance, si, sj, r.index));
            }
        }
    };
    if i == j {
        let right = to_table(i);
        for si in 0..n_states {
            let f = cache.prefix[i]
                .compose(chain.top_from_base(i, si))
                .compose(&right);
            consider(f, si, si, &mut best);
        }
        (best, STATES_PER_MODULE)
    } else {
        let middle = cache.middle(i, j);
        let right = to_table(j);
        let ys: [M::Pose; STATES_PER_MODULE] =
            std::array::from_fn(|sj| chain.top_from_base(j, sj as u8).compose(&right));
        for si in 0..n_states {
            let left = cache.prefix[i]
                .compose(chain.top_from_base(i, si))
                .compose(&middle);
            for (sj, y) in ys.iter().enumerate() {
                consider(left.compose(y), si, sj as u8, &mut best);
            }
        }
        (best, STATES_PER_MODULE * STATES_PER_MODULE)
    }
}

/// Most sweeps of [`table_polish`]: each costs 64 table queries per pair of modules
/// above the table (91 pairs on a 20-module arm), and a sweep that improves nothing ends
/// it.
pub const POLISH_SWEEPS: usize = 3;
/// Kicks of [`table_polish`] after its sweeps: each sets [`POLISH_KICK_MODULES`] random
/// modules above the table to random states and runs the `tables` search from there.
pub const POLISH_KICKS: usize = 32;
pub const POLISH_KICK_MODULES: usize = 3;

/// A deterministic, exhaustive neighbourhood of the `tables` search, for a configuration
/// the random pairs left just outside the allowable error: every pair of modules above
/// the table in turn (adjacent ones too), all 64 state combinations each scored with its
/// best suffix, the first improvement taken, for up to [`POLISH_SWEEPS`] sweeps; then
/// the exact best suffix. A configuration that is a local optimum of every pair move is
/// then kicked (an iterated local search): up to [`POLISH_KICKS`] times, a few random
/// modules above the table take random states and the `tables` search runs from there;
/// the kicks stop once the distance is at most `stop_at_m`.
///
/// Only configurations `valid` accepts are kept (the planner passes "the change from
/// `start` there is collision-free"; `|_| true` polishes without obstacles): a closer
/// end `valid` refuses is not taken, and the kicks start from the best end kept. It is
/// asked only about ends closer than the best kept, so it runs at most once per sweep
/// result and kick. The result is never farther than `start`. All modules are
/// changeable; without tables (an arm of at most six modules is searched exactly by the
/// tables already) it returns `start`.
pub fn table_polish<M: Module, R: Rng + ?Sized>(
    chain: &Chain<M>,
    start: &Code,
    target: &M::Pose,
    opts: &TbtOptions,
    stop_at_m: f64,
    valid: &mut dyn FnMut(&Code) -> bool,
    rng: &mut R,
) -> TbtResult {
    let w = opts.w_rot_m_per_rad;
    let n = chain.module_count();
    let unchanged = |evaluations| TbtResult {
        code: start.clone(),
        distance: chain.tip(start).distance(target, w),
        evaluations,
    };
    let tables = chain.suffix_tables(w);
    let k = n.min(tables.tables.len());
    let Some(table) = tables.table(k).filter(|_| k < n) else {
        return unchanged(0);
    };
    let swept = pair_sweeps(chain, table, k, start, target, w);
    let mut best = if swept.code != *start && valid(&swept.code) {
        swept
    } else {
        unchanged(swept.evaluations)
    };
    let all: Vec<usize> = (0..n).collect();
    let tables_opts = TbtOptions {
        ik: Ik::Tables,
        ..*opts
    };
    for _ in 0..POLISH_KICKS {
        if best.distance <= stop_at_m {
            break;
        }
        let mut kicked = best.code.clone();
        for _ in 0..POLISH_KICK_MODULES {
            let m = rng.random_range(0..n - k);
            kicked.set_state(m, rng.random_range(0..STATES_PER_MODULE as u8));
        }
        let r = table_search(chain, &kicked, target, &all, &tables_opts, rng);
        best.evaluations += r.evaluations;
        if r.distance < best.distance && valid(&r.code) {
            best = TbtResult {
                evaluations: best.evaluations,
                ..r
            };
        }
    }
    best
}

/// The pair sweeps and exact suffix of [`table_polish`] with the `k`-module `table`.
fn pair_sweeps<M: Module>(
    chain: &Chain<M>,
    table: &FrameIndex<M::Pose>,
    k: usize,
    start: &Code,
    target: &M::Pose,
    w_rot_m_per_rad: f64,
) -> TbtResult {
    let table_base = chain.module_count() - k;
    let mut code = start.clone();
    let mut cache = ChainCache::new(chain, &code);
    let mut distance = cache.tip().distance(target, w_rot_m_per_rad);
    let mut evaluations = 0;
    for _ in 0..POLISH_SWEEPS {
        let mut improved = false;
        for i in 0..table_base {
            for j in i..table_base {
                let (step, step_evaluations) =
                    pair_step(chain, table, &cache, target, (i, j), table_base, distance);
                evaluations += step_evaluations;
                if let Some(step) = step {
                    (cache, distance) =
                        take_step(chain, &mut code, k, (i, j), step, target, w_rot_m_per_rad);
                    improved = true;
                }
            }
        }
        if !improved {
            break;
        }
    }
    with_exact_suffix(
        chain,
        table,
        k,
        code,
        &cache,
        target,
        w_rot_m_per_rad,
        distance,
        evaluations,
    )
}
