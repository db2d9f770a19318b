//! Forward kinematics of a 20-module arm and one pair re-evaluation from the
//! prefix/suffix cache, for both module kinds (issue 2's benchmark).

#![allow(clippy::expect_used, reason = "a benchmark aborts on a broken fixture")]

use criterion::{Criterion, criterion_group, criterion_main};
use dahm::kinematics::{Chain, ChainCache, Code, Module, Pose, RpsModule, VgtModule};
use std::hint::black_box;

fn bench_kind<M: Module>(c: &mut Criterion, name: &str, module: M) {
    let chain = Chain::new(name, vec![module; 20]).expect("case-study chain");
    let code: Code = "48361527483615274836".parse().expect("code");
    let cache = ChainCache::new(&chain, &code);
    c.bench_function(&format!("{name}/full_fk_tip_20"), |b| {
        b.iter(|| chain.tip(black_box(&code)))
    });
    c.bench_function(&format!("{name}/full_fk_frames_20"), |b| {
        b.iter(|| chain.frames(black_box(&code)))
    });
    c.bench_function(&format!("{name}/cache_build_20"), |b| {
        b.iter(|| ChainCache::new(&chain, black_box(&code)))
    });
    let mut k = 0usize;
    c.bench_function(&format!("{name}/pair_reevaluation"), |b| {
        b.iter(|| {
            k = (k + 7) % 64;
            let (i, j) = (3 + k % 5, 12 + k % 7);
            cache.tip_with_pair(&chain, (i, (k % 8) as u8), (j, (k / 8) as u8))
        })
    });
    let target = chain.tip(&Code::uniform(20, 7));
    c.bench_function(&format!("{name}/pair_trial_with_distance"), |b| {
        b.iter(|| {
            k = (k + 7) % 64;
            let tip = cache.tip_with_pair(&chain, (4, (k % 8) as u8), (15, (k / 8) as u8));
            tip.distance(black_box(&target), 0.05)
        })
    });
    c.bench_function(&format!("{name}/module_fk_any_lengths"), |b| {
        b.iter(|| chain.modules[0].top_from_base(black_box([0.055, 0.07, 0.061])))
    });
}

fn benches(c: &mut Criterion) {
    bench_kind(c, "vgt", VgtModule::case_study());
    bench_kind(c, "rps", RpsModule::case_study());
}

criterion_group!(kinematics, benches);
criterion_main!(kinematics);
