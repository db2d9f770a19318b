//! `ColDet` in paper and certified mode and the exact checker, 20-module case studies
//! among the paper's crosses (issue 3's benchmark). Each iteration checks one change of
//! a fixed seeded set: half fully random, half changing 1-3 modules.

#![allow(clippy::expect_used, reason = "a benchmark aborts on a broken fixture")]

use criterion::{Criterion, criterion_group, criterion_main};
use dahm::collision::cross_check::random_changes;
use dahm::collision::obstacles::{rasterise, shapes};
use dahm::collision::{CheckMode, ExactChecker, Grid, GridChecker, ObstacleField};
use dahm::kinematics::{Chain, Code, Module, Pose, RpsModule, VgtModule};

fn bench_kind<M: Module + PartialEq>(c: &mut Criterion, name: &str, module: M) {
    let chain = Chain::new(name, vec![module; 20]).expect("chain");
    let grid = Grid::new(<M::Pose as Pose>::DIM, 80, chain.length_max_m).expect("grid");
    let field = ObstacleField::paper_crosses();
    let cells = rasterise(&field, &grid).expect("crosses");
    let changes = random_changes(20, 1000, 42);
    // Planner-like changes only: the end modules move from a collision-free start.
    let all8 = Code::uniform(20, 7);
    let planner_like: Vec<(Code, Code)> = random_changes(20, 2000, 43)
        .into_iter()
        .map(|(_, to)| {
            let mut t = all8.clone();
            for k in 16..20 {
                t.set_state(k, to.state(k));
            }
            (all8.clone(), t)
        })
        .collect();
    for mode in [CheckMode::Paper, CheckMode::Certified] {
        let checker = GridChecker::new(&chain, grid, cells.clone(), mode, 2).expect("checker");
        let mut i = 0;
        c.bench_function(
            &format!("{name}/coldet_{mode:?}_random").to_lowercase(),
            |b| {
                b.iter(|| {
                    i = (i + 1) % changes.len();
                    checker.check(&changes[i].0, &changes[i].1)
                })
            },
        );
        c.bench_function(
            &format!("{name}/coldet_{mode:?}_end_modules").to_lowercase(),
            |b| {
                b.iter(|| {
                    i = (i + 1) % planner_like.len();
                    checker.check(&planner_like[i].0, &planner_like[i].1)
                })
            },
        );
    }
    let exact = ExactChecker::new(&chain, &shapes(&field, &grid)).expect("exact");
    let mut i = 0;
    let mut group = c.benchmark_group(name);
    group.sample_size(20);
    group.bench_function("exact_random", |b| {
        b.iter(|| {
            i = (i + 1) % changes.len();
            exact.check(&changes[i].0, &changes[i].1)
        })
    });
    group.finish();
}

fn benches(c: &mut Criterion) {
    bench_kind(c, "vgt", VgtModule::case_study());
    bench_kind(c, "rps", RpsModule::case_study());
}

criterion_group!(collision, benches);
criterion_main!(collision);
