//! RFC and GA on random real problems of the 20-module case studies among crosses, one
//! problem per iteration (issue 4's per-problem timing on one core).

#![allow(clippy::expect_used, reason = "a benchmark aborts on a broken fixture")]

use criterion::{Criterion, criterion_group, criterion_main};
use dahm::collision::obstacles::rasterise;
use dahm::collision::{CheckMode, Grid, GridChecker, ObstacleField};
use dahm::kinematics::{Chain, Module, Pose, RpsModule, VgtModule};
use dahm::planner::{Method, ValidOptions, plan, random_real_problem};

fn bench_kind<M: Module + PartialEq>(c: &mut Criterion, name: &str, module: M) {
    let chain = Chain::new(name, vec![module; 20]).expect("chain");
    let grid = Grid::new(<M::Pose as Pose>::DIM, 80, chain.length_max_m).expect("grid");
    let cells = rasterise(&ObstacleField::paper_crosses(), &grid).expect("crosses");
    let checker = GridChecker::new(&chain, grid, cells, CheckMode::Paper, 2).expect("checker");
    let problems: Vec<_> = (0..50)
        .filter_map(|s| random_real_problem(&chain, &checker, s).map(|p| p.0))
        .collect();
    let opts = ValidOptions::default();
    let mut group = c.benchmark_group(name);
    group.sample_size(30);
    for method in [Method::Rfc, Method::Ga] {
        let mut i = 0usize;
        group.bench_function(
            format!("{method:?}_crosses_per_problem").to_lowercase(),
            |b| {
                b.iter(|| {
                    i = (i + 1) % problems.len();
                    plan(&chain, &checker, &problems[i], &opts, method, i as u64)
                })
            },
        );
    }
    group.finish();
}

fn benches(c: &mut Criterion) {
    bench_kind(c, "vgt", VgtModule::case_study());
    bench_kind(c, "rps", RpsModule::case_study());
}

criterion_group!(planner, benches);
criterion_main!(planner);
