//! The inverse kinematics side by side at the case studies' scale (`dahm bench
//! ik-compare`): every search on the same seeded targets of the 20-module arms, one
//! run, so that error and CPU time compare as ratios. The exhaustive optimum is out of
//! reach at 8^20 codes (`bench ik-gap` measures the gap to it on 4- to 6-module arms),
//! so here the searches are ranked against each other: mean, median and 95th percentile
//! of the frame distance reached, and thread CPU time per solve.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::bench::{perturb_planar, perturb_spatial, problem_seed, seeded_target};
use super::ik::{Ik, solve};
use super::tbt::TbtOptions;
use crate::kinematics::{Chain, Code, Module, Pose, RpsModule, VgtModule};
use crate::table::markdown_table;

/// One search on one arm: what it reached and what it cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IkCompareRow {
    /// `vgt20` or `rps20`.
    pub arm: String,
    /// `tables`, `tbt` or `multi`.
    pub ik: String,
    /// Modules a step (the multi-module search; 2 for two-by-two, 0 for the tables).
    pub pending: usize,
    /// Steps per changeable module (2 by default; more for the equal-time rows).
    pub iterations_per_module: usize,
    pub targets: usize,
    pub mean_distance: f64,
    pub median_distance: f64,
    pub p95_distance: f64,
    /// Thread CPU time per solve, microseconds (mean and median).
    pub mean_us: f64,
    pub median_us: f64,
}

/// The searches [`ik_compare`] measures: (IK, modules a step).
pub fn default_searches() -> Vec<(Ik, usize)> {
    vec![(Ik::Tables, 0), (Ik::TwoByTwo, 2), (Ik::Multi, 3)]
}

/// Every search of `searches` on `targets` seeded targets of each case-study arm (the
/// end-frame of a random configuration moved by up to 1 cm and 0.1 rad), each from
/// 88...8 with every module changeable, on the current rayon pool (each solve timed on
/// its own thread; the figures do not depend on the thread count but for the times).
pub fn ik_compare(
    targets: usize,
    seed: u64,
    searches: &[(Ik, usize)],
    progress: &dyn crate::progress::Progress,
) -> Result<Vec<IkCompareRow>, crate::kinematics::KinematicsError> {
    let vgt = Chain::new("vgt20", vec![VgtModule::case_study(); 20])?;
    let rps = Chain::new("rps20", vec![RpsModule::case_study(); 20])?;
    let run = |search: (Ik, usize, usize), arm: usize| {
        if arm == 0 {
            arm_rows(&vgt, targets, seed, search, &perturb_planar)
        } else {
            arm_rows(&rps, targets, seed, search, &perturb_spatial)
        }
    };
    let mut rows = Vec::new();
    for arm in 0..2 {
        let mut arm_rows_: Vec<IkCompareRow> = Vec::new();
        for &(ik, pending) in searches {
            arm_rows_.push(run((ik, pending, 2), arm));
            progress.tick();
        }
        // Each multi-module search again with as many steps as the tables' median time
        // buys it: the comparison at equal CPU time.
        let tables_us = arm_rows_
            .iter()
            .find(|r| r.ik == "tables")
            .map(|r| r.median_us);
        let extra: Vec<(Ik, usize, usize)> = arm_rows_
            .iter()
            .filter(|r| r.ik == "multi" && r.median_us > 0.0)
            .filter_map(|r| {
                let budget = tables_us? / r.median_us;
                let iterations = (2.0 * budget).round().clamp(2.0, 1000.0) as usize;
                (iterations > 2).then_some((Ik::Multi, r.pending, iterations))
            })
            .collect();
        for search in extra {
            arm_rows_.push(run(search, arm));
        }
        rows.extend(arm_rows_);
    }
    Ok(rows)
}

fn arm_rows<M: Module>(
    chain: &Chain<M>,
    targets: usize,
    seed: u64,
    (ik, pending, iterations): (Ik, usize, usize),
    perturb: &(impl Fn(&M::Pose, &mut ChaCha8Rng) -> M::Pose + Sync),
) -> IkCompareRow {
    let n = chain.module_count();
    let opts = TbtOptions {
        ik,
        pending: pending.max(2),
        iterations_per_module: iterations,
        ..TbtOptions::default()
    };
    let w = opts.w_rot_m_per_rad;
    // The tables are built once per chain, before any solve is timed.
    if ik == Ik::Tables {
        chain.suffix_tables(w);
    }
    let runs: Vec<(f64, f64)> = (0..targets)
        .into_par_iter()
        .map(|i| {
            // The target from its own seed, the search's random draws from another: every
            // search meets the same targets.
            let (target, _) = seeded_target(chain, seed, i, perturb);
            let all: Vec<usize> = (0..n).collect();
            let start = Code::uniform(n, 7);
            let mut search_rng = ChaCha8Rng::seed_from_u64(problem_seed(seed ^ 0x5eed, i));
            let t0 = cpu_time::ThreadTime::now();
            let r = solve(chain, &start, &target, &all, &opts, &mut search_rng);
            let us = t0.elapsed().as_secs_f64() * 1e6;
            debug_assert!((chain.tip(&r.code).distance(&target, w) - r.distance).abs() < 1e-9);
            (r.distance, us)
        })
        .collect();
    let sorted = |pick: fn(&(f64, f64)) -> f64| {
        let mut v: Vec<f64> = runs.iter().map(pick).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let (d, t) = (sorted(|r| r.0), sorted(|r| r.1));
    let m = runs.len().max(1) as f64;
    let quantile = |v: &[f64], q: f64| {
        v.get(((v.len() as f64 * q).ceil() as usize).saturating_sub(1))
            .copied()
            .unwrap_or(0.0)
    };
    IkCompareRow {
        arm: chain.name.clone(),
        ik: ik.name().to_owned(),
        pending: match ik {
            Ik::Tables => 0,
            Ik::TwoByTwo => 2,
            Ik::Multi => opts.pending,
        },
        iterations_per_module: iterations,
        targets: runs.len(),
        mean_distance: d.iter().sum::<f64>() / m,
        median_distance: quantile(&d, 0.5),
        p95_distance: quantile(&d, 0.95),
        mean_us: t.iter().sum::<f64>() / m,
        median_us: quantile(&t, 0.5),
    }
}

/// The table `dahm bench ik-compare` prints: per arm, each search with its error and time
/// as ratios to the tables'.
pub fn ik_compare_markdown(targets: usize, seed: u64, rows: &[IkCompareRow]) -> String {
    let base = |arm: &str| rows.iter().find(|r| r.arm == arm && r.ik == "tables");
    let lines = rows.iter().map(|r| {
        let ratio = |x: f64, y: Option<f64>| {
            y.filter(|y| *y > 0.0)
                .map_or("-".to_owned(), |y| format!("{:.2}", x / y))
        };
        let b = base(&r.arm);
        vec![
            r.arm.clone(),
            match (r.ik.as_str(), r.iterations_per_module) {
                ("multi", 2) => format!("multi, {} a step", r.pending),
                ("multi", it) => format!("multi, {} a step, {it} x 20 steps", r.pending),
                (other, _) => other.to_owned(),
            },
            format!("{:.5}", r.mean_distance),
            format!("{:.5}", r.median_distance),
            format!("{:.5}", r.p95_distance),
            format!("{:.0}", r.mean_us),
            format!("{:.0}", r.median_us),
            ratio(r.mean_distance, b.map(|b| b.mean_distance)),
            ratio(r.mean_us, b.map(|b| b.mean_us)),
        ]
    });
    format!(
        "The inverse kinematics side by side on the case studies' 20-module arms, {targets} targets each (seed {seed}; random end-frames moved by up to 1 cm and 0.1 rad, from 88...8 with every module changeable, 2 x 20 steps unless said; a multi-module search is run again with the steps the tables' median time buys it; thread CPU time per solve)\n{}",
        markdown_table(
            &[
                "arm",
                "IK",
                "mean distance",
                "median",
                "p95",
                "mean us",
                "median us",
                "distance / tables",
                "time / tables",
            ],
            lines,
        )
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_search_meets_the_same_targets_and_two_by_two_is_multi_two() {
        let rows = ik_compare(
            6,
            3,
            &[(Ik::TwoByTwo, 2), (Ik::Multi, 2)],
            &crate::progress::Silent,
        )
        .unwrap();
        // No tables row, so no equal-time rows: two per arm.
        assert_eq!(rows.len(), 4);
        // The same targets and the same search draws: identical distances.
        assert_eq!(rows[0].mean_distance, rows[1].mean_distance);
        assert_eq!(rows[2].p95_distance, rows[3].p95_distance);
        assert_eq!(rows[1].pending, 2);
        assert!(rows.iter().all(|r| r.targets == 6 && r.mean_distance > 0.0));
    }
}
