//! Planner tests: two-by-two, RFC, GA, errors I/II, determinism and hard problems.

use dahm::collision::obstacles::rasterise;
use dahm::collision::{CheckMode, Grid, GridChecker, ObstacleBox, ObstacleField, Verdict};
use dahm::kinematics::pose::planar;
use dahm::kinematics::{Chain, Code, Module, Pose, RpsModule, VgtModule};
use dahm::planner::bench::{ProblemSet, SetCheckers, run_problem_set};
use dahm::planner::{
    Ga, GaOptions, Method, PlanContext, PlanStatus, PlannerOptions, Problem, Rfc, SubSubSolver,
    TbtOptions, ValidOptions, evaluate, plan, plan_with_solver, random_real_problem, two_by_two,
};
#[cfg(feature = "dev-tools")]
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn vgt(n: usize) -> Chain<VgtModule> {
    Chain::new("vgt", vec![VgtModule::case_study(); n]).unwrap()
}

fn checker<M: Module + PartialEq>(chain: &Chain<M>, field: &ObstacleField) -> GridChecker<M::Pose> {
    let grid = Grid::new(
        <M::Pose as Pose>::DIM,
        4 * chain.module_count(),
        chain.length_max_m,
    )
    .unwrap();
    GridChecker::new(
        chain,
        grid,
        rasterise(field, &grid).unwrap(),
        CheckMode::Paper,
        2,
    )
    .unwrap()
}

fn chains() -> &'static (Chain<VgtModule>, Chain<RpsModule>) {
    static C: std::sync::OnceLock<(Chain<VgtModule>, Chain<RpsModule>)> =
        std::sync::OnceLock::new();
    C.get_or_init(|| {
        (
            vgt(20),
            Chain::new("rps", vec![RpsModule::case_study(); 20]).unwrap(),
        )
    })
}

#[cfg(feature = "dev-tools")]
proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn tbt_never_worsens_and_only_touches_changeable(
        start in prop::collection::vec(0u8..8, 20),
        goal in prop::collection::vec(0u8..8, 20),
        first in 0usize..19,
        seed in 0u64..1000,
    ) {
        let (v, r) = chains();
        let start = Code::from_states(start).unwrap();
        let goal = Code::from_states(goal).unwrap();
        let changeable: Vec<usize> = (first..20).collect();
        let opts = TbtOptions::default();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let tv = v.tip(&goal);
        let res = two_by_two(v, &start, &tv, &changeable, &opts, &mut rng);
        prop_assert!(res.distance <= v.tip(&start).distance(&tv, opts.w_rot_m_per_rad) + 1e-15);
        prop_assert!((res.distance - v.tip(&res.code).distance(&tv, opts.w_rot_m_per_rad)).abs() < 1e-12);
        for k in 0..first {
            prop_assert_eq!(res.code.state(k), start.state(k));
        }
        let tr = r.tip(&goal);
        let res = two_by_two(r, &start, &tr, &changeable, &opts, &mut rng);
        prop_assert!(res.distance <= r.tip(&start).distance(&tr, opts.w_rot_m_per_rad) + 1e-15);
        for k in 0..first {
            prop_assert_eq!(res.code.state(k), start.state(k));
        }
    }
}

#[test]
fn rfc_plans_are_collision_free_by_their_checker() {
    let (v, r) = chains();
    let field = ObstacleField::paper_crosses();
    let (cv, cr) = (checker(v, &field), checker(r, &field));
    let opts = ValidOptions::default();
    for seed in 0..15u64 {
        for method in [Method::Rfc, Method::Ga] {
            let (p, _) = random_real_problem(v, &cv, seed).unwrap();
            let planned = plan(v, &cv, &p, &opts, method, seed);
            for w in planned.sequence.windows(2) {
                assert_eq!(
                    cv.check(&w[0], &w[1]),
                    Verdict::Free,
                    "2D {method:?} seed {seed}: {} -> {}",
                    w[0],
                    w[1]
                );
            }
            let (p, _) = random_real_problem(r, &cr, seed).unwrap();
            let planned = plan(r, &cr, &p, &opts, method, seed);
            for w in planned.sequence.windows(2) {
                assert_eq!(
                    cr.check(&w[0], &w[1]),
                    Verdict::Free,
                    "3D {method:?} seed {seed}"
                );
            }
            assert_ne!(planned.status, PlanStatus::InvalidStart);
        }
    }
}

#[test]
fn rfc_removes_a_known_first_collision() {
    let v = vgt(20);
    let start = Code::uniform(20, 7);
    // The goal bends the last four modules to one side; a box sits on its end-frame, so
    // the direct change collides at the end modules.
    let goal: Code = "88888888888888882222".parse().unwrap();
    let mid = v.frames(&goal)[19].origin_m();
    let field = ObstacleField::Boxes {
        boxes: vec![ObstacleBox {
            centre_m: [mid.x, mid.y, mid.z],
            half_extents_m: [0.004; 3],
            rpy_rad: [0.0; 3],
        }],
    };
    let c = checker(&v, &field);
    let Verdict::Collision { first_module } = c.check(&start, &goal) else {
        panic!("the direct change must collide");
    };
    assert!(
        (18..=19).contains(&first_module),
        "first collision at {first_module}"
    );
    let opts = ValidOptions::default();
    let ctx = PlanContext::new(&v, &c, &opts);
    // Step 3 alone: a posterior state removes the collision at or below m_f.
    let mut best_free = None;
    let removed = Rfc::remove_first_collision(
        &ctx,
        &start,
        &goal,
        &v.tip(&goal),
        first_module,
        12,
        &mut best_free,
    )
    .expect("a posterior module removes the first collision");
    match c.check(&start, &removed) {
        Verdict::Free => {}
        Verdict::Collision {
            first_module: later,
        } => assert!(later > first_module),
    }
    // The whole sub-sub-problem ends collision-free and close to the goal.
    let changeable: Vec<usize> = (12..20).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let sol = Rfc::default()
        .solve(&ctx, &start, &v.tip(&goal), &changeable, &mut rng)
        .expect("RFC finds a change");
    assert_eq!(c.check(&start, &sol), Verdict::Free);
    assert!(ctx.distance(&sol, &v.tip(&goal)) < ctx.distance(&start, &v.tip(&goal)));
}

#[test]
fn ga_respects_population_and_elite_count() {
    let v = vgt(20);
    let c = checker(&v, &ObstacleField::None);
    let opts = ValidOptions::default();
    let ctx = PlanContext::new(&v, &c, &opts);
    let mut ga = Ga {
        opts: GaOptions {
            stall_generations: usize::MAX,
            ..GaOptions::default()
        },
        ..Ga::default()
    };
    let target = v.tip(&"88888888888888884321".parse().unwrap());
    let changeable: Vec<usize> = (14..20).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let best = ga
        .solve(&ctx, &Code::uniform(20, 7), &target, &changeable, &mut rng)
        .expect("free space");
    assert_eq!(ga.last_generation_sizes.len(), 100);
    assert!(ga.last_generation_sizes.iter().all(|s| *s == 10));
    assert!(ga.last_elite_counts.iter().all(|e| *e == 2));
    // Elitism: the best fitness never gets worse from one generation to the next.
    assert!(ga.last_best_fitness.windows(2).all(|w| w[1] <= w[0]));
    assert!(
        best.states()[..14].iter().all(|s| *s == 7),
        "only changeable modules change"
    );
}

#[test]
fn errors_of_hand_made_plans() {
    let v = vgt(1);
    let c = checker(&v, &ObstacleField::None);
    let mut o = PlannerOptions::default();
    o.sampling.per_segment = 20_000;
    let opts = o.validated().unwrap();
    // Staying at "8" while the target is the tip of "1": error I is the height
    // difference sqrt(0.075^2 - 0.025^2) - sqrt(0.05^2 - 0.025^2), the deviation 0.
    let start: Code = "8".parse().unwrap();
    let target = planar(-0.025, (0.05f64.powi(2) - 0.025f64.powi(2)).sqrt(), 0.0);
    let e1 =
        (0.075f64.powi(2) - 0.025f64.powi(2)).sqrt() - (0.05f64.powi(2) - 0.025f64.powi(2)).sqrt();
    let mut p = plan_with_solver(
        &v,
        &c,
        &Problem {
            start: start.clone(),
            target,
        },
        &opts,
        &mut NoMove,
        &mut ChaCha8Rng::seed_from_u64(1),
    );
    let e = evaluate(&v, &mut p, &opts).unwrap();
    assert!(
        (e.error1.distance - e1).abs() < 1e-12,
        "{}",
        e.error1.distance
    );
    assert!((e1 - 0.027409).abs() < 1e-6);
    assert!(e.deviation.distance.abs() < 1e-12);
    assert!((e.error2.distance - e1 / 2.0).abs() < 1e-12);
    // Commanding "1": equal lengths keep the module a parallelogram, the end-frame
    // slides straight down x = -w/2 with theta = 0: on the desired trajectory.
    let mut p = plan_with_solver(
        &v,
        &c,
        &Problem { start, target },
        &opts,
        &mut Rfc::default(),
        &mut ChaCha8Rng::seed_from_u64(1),
    );
    assert_eq!(
        p.sequence.iter().map(Code::to_string).collect::<Vec<_>>(),
        ["8", "1"]
    );
    let e = evaluate(&v, &mut p, &opts).unwrap();
    assert!(e.error1.distance < 1e-12);
    assert!(
        e.deviation.distance < 2e-6,
        "deviation {}",
        e.deviation.distance
    );
}

/// A solver that never moves.
struct NoMove;
impl<M: Module> SubSubSolver<M> for NoMove {
    fn solve(
        &mut self,
        _: &PlanContext<'_, M>,
        _: &Code,
        _: &M::Pose,
        _: &[usize],
        _: &mut dyn rand::RngCore,
    ) -> Option<Code> {
        None
    }
}

#[test]
fn same_seed_same_plans_on_one_and_two_threads() {
    let (v, _) = chains();
    let c = checker(v, &ObstacleField::paper_crosses());
    let opts = ValidOptions::default();
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut out = Vec::new();
            for method in [Method::Rfc, Method::Ga] {
                let checkers = SetCheckers {
                    planner: &c,
                    problems: &c,
                    audit: None,
                };
                let recs =
                    run_problem_set(v, checkers, &opts, method, ProblemSet::whole(8, 11), &|| {})
                        .unwrap();
                out.extend(
                    recs.into_iter()
                        .map(|r| (r.sequence, r.error1.to_bits(), r.error2.to_bits())),
                );
            }
            out
        })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn hard_problems_end_with_a_status() {
    let v = vgt(20);
    let field = ObstacleField::paper_crosses();
    let c = checker(&v, &field);
    let opts = ValidOptions::default();
    // Out of reach: a frame 5 m away ends approximate with its best, not a hang.
    let far = Problem {
        start: Code::uniform(20, 7),
        target: planar(5.0, 5.0, 1.0),
    };
    let p = plan_with_solver(
        &v,
        &c,
        &far,
        &opts,
        &mut Rfc::default(),
        &mut ChaCha8Rng::seed_from_u64(2),
    );
    assert!(matches!(
        p.status,
        PlanStatus::Approximate | PlanStatus::Infeasible
    ));
    assert!(p.sub_problems[0].error.distance > 3.0);
    // A start inside an obstacle is reported as such.
    let inside = ObstacleField::Boxes {
        boxes: vec![ObstacleBox {
            centre_m: [0.0, 0.0, 0.3],
            half_extents_m: [0.2, 0.2, 0.05],
            rpy_rad: [0.0; 3],
        }],
    };
    let ci = checker(&v, &inside);
    let p = plan_with_solver(
        &v,
        &ci,
        &far,
        &opts,
        &mut Rfc::default(),
        &mut ChaCha8Rng::seed_from_u64(2),
    );
    assert_eq!(p.status, PlanStatus::InvalidStart);
    assert_eq!(p.sequence.len(), 1);
}

#[test]
fn plans_with_the_exact_checker_through_the_validity_trait() {
    use dahm::collision::{ExactChecker, ValidityChecker, obstacles::shapes};
    let (v, _) = chains();
    let field = ObstacleField::paper_crosses();
    let grid = checker(v, &field);
    let exact = ExactChecker::new(v, &shapes(&field, &grid.grid)).unwrap();
    let as_trait: &dyn ValidityChecker = &exact;
    assert_eq!(as_trait.name(), "exact");
    assert_eq!((&grid as &dyn ValidityChecker).name(), "paper");
    // 88...8 -> 11...1 folds the arm into the crosses: the trait reports the first
    // module the checker reports.
    let (start, folded) = (Code::uniform(20, 7), Code::uniform(20, 0));
    let first = exact.check(&start, &folded).unwrap().first_module;
    assert!(first.is_some());
    assert_eq!(
        as_trait.check_motion(&start, &folded),
        Verdict::Collision {
            first_module: first.unwrap()
        }
    );
    let opts = ValidOptions::default();
    for seed in 0..3u64 {
        // Problems drawn and planned with the exact checker alone.
        let (p, goal) = random_real_problem(v, as_trait, seed).unwrap();
        assert!(!exact.check(&p.start, &goal).unwrap().is_collision());
        let planned = plan(v, as_trait, &p, &opts, Method::Rfc, seed);
        assert_ne!(planned.status, PlanStatus::InvalidStart);
        assert!(planned.collision_checks > 0);
        for w in planned.sequence.windows(2) {
            let verdict = exact.check(&w[0], &w[1]).unwrap();
            assert!(!verdict.is_collision(), "seed {seed}: {} -> {}", w[0], w[1]);
            // The trait reports what the checker reports.
            assert_eq!(as_trait.check_motion(&w[0], &w[1]), Verdict::Free);
        }
    }
}

#[test]
fn the_table_ik_finds_the_exhaustive_optimum_on_four_modules() {
    use dahm::planner::bench::exhaustive_best;
    use dahm::planner::ik::{Ik, solve};
    let v = vgt(4);
    let r = Chain::new("rps4", vec![RpsModule::case_study(); 4]).unwrap();
    let all: Vec<usize> = (0..4).collect();
    let tables = TbtOptions {
        ik: Ik::Tables,
        ..TbtOptions::default()
    };
    let paper = TbtOptions {
        ik: Ik::TwoByTwo,
        ..TbtOptions::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut tbt_worse, mut targets) = (0, 0);
    for code in [
        "1234", "8765", "3636", "5151", "2827", "4444", "7162", "6318",
    ] {
        let code: Code = code.parse().unwrap();
        // Targets between configurations: the optimum is rarely an exact hit.
        let other: Code = "4725".parse().unwrap();
        let planar_target = v.tip(&code).interpolate(&v.tip(&other), 0.37);
        let spatial_target = r.tip(&code).interpolate(&r.tip(&other), 0.37);
        let start = Code::uniform(4, 7);
        let opt_v = exhaustive_best(&v, &planar_target, tables.w_rot_m_per_rad);
        let got_v = solve(&v, &start, &planar_target, &all, &tables, &mut rng);
        // Equal up to the rounding of a different composition order.
        assert!(
            (got_v.distance - opt_v).abs() < 1e-12,
            "vgt4 towards {code}"
        );
        let d = v.tip(&got_v.code).distance(&planar_target, 0.05);
        assert!((d - opt_v).abs() < 1e-12);
        let opt_r = exhaustive_best(&r, &spatial_target, tables.w_rot_m_per_rad);
        let got_r = solve(&r, &start, &spatial_target, &all, &tables, &mut rng);
        assert!(
            (got_r.distance - opt_r).abs() < 1e-12,
            "rps4 towards {code}"
        );
        for (chain_opt, tbt) in [
            (
                opt_v,
                solve(&v, &start, &planar_target, &all, &paper, &mut rng).distance,
            ),
            (
                opt_r,
                solve(&r, &start, &spatial_target, &all, &paper, &mut rng).distance,
            ),
        ] {
            targets += 1;
            tbt_worse += usize::from(tbt > chain_opt + 1e-12);
        }
    }
    // Two-by-two misses the optimum on most of these targets (the gap the tables close).
    assert!(tbt_worse * 2 > targets, "{tbt_worse} of {targets}");
}

#[test]
fn the_table_ik_is_within_its_slack_of_the_exhaustive_optimum_on_five_and_six_modules() {
    // Five- and six-module arms search 32 768- and 262 144-frame tables to within 2 % of
    // the best entry (not exactly), and not at all beyond 0.1 from the leaf neighbour:
    // on targets within about 0.015 of a configuration neither shortcut may lose the
    // optimum by more than the slack.
    use dahm::planner::experiments::ik_gap_study_samples;
    let arms = ik_gap_study_samples(
        60,
        3,
        dahm::planner::Ik::Tables,
        3,
        dahm::shard::Shard::WHOLE,
        &dahm::progress::Silent,
    )
    .unwrap();
    let mut checked = 0;
    for arm in arms.iter().filter(|a| a.modules >= 5) {
        for s in &arm.samples {
            assert!(
                s.tbt <= s.optimum * 1.02 + 1e-12,
                "{}{} target {}: {} against the optimum {}",
                arm.kind,
                arm.modules,
                s.index,
                s.tbt,
                s.optimum
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 4 * 60);
}

#[test]
fn the_multi_module_search_plans_and_its_pending_count_is_bounded() {
    // --ik multi --pending 3 plans Table I's first 2D problem among the crosses within
    // the allowable error; --pending 2 is two-by-two itself (the same plan); --pending
    // outside 2..=4 is refused naming the flag.
    let plan = |ik: &[&str]| -> serde_json::Value {
        let args = [
            &[
                "plan",
                "--model",
                "models/vgt20.urdf",
                "--target",
                "41721487451321232556",
                "--json",
            ][..],
            ik,
        ]
        .concat();
        let out = crate::cli::dahm_ok(&args);
        serde_json::Deserializer::from_slice(&out.stdout)
            .into_iter::<serde_json::Value>()
            .next()
            .unwrap()
            .unwrap()
    };
    let multi = plan(&["--ik", "multi", "--pending", "3"]);
    assert_eq!(multi["status"], "exact", "{multi}");
    assert!(multi["errors"]["error1"]["distance"].as_f64().unwrap() < 0.005);
    let pair = plan(&["--ik", "multi", "--pending", "2"]);
    let tbt = plan(&["--ik", "tbt"]);
    assert_eq!(pair["sequence"], tbt["sequence"]);
    assert_ne!(multi["sequence"], tbt["sequence"]);
    let out = crate::cli::dahm(&[
        "plan",
        "--model",
        "models/vgt20.urdf",
        "--target",
        "44444444444444444444",
        "--ik",
        "multi",
        "--pending",
        "5",
    ]);
    crate::cli::assert_bad_input(&out, "--pending 5", &["--pending", "at most 4"]);
}

#[test]
fn ik_compare_puts_every_search_on_the_same_targets_in_one_run() {
    let dir = std::env::temp_dir().join(format!("dahm-ikc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("ikc.json");
    crate::cli::dahm_ok(&[
        "bench",
        "ik-compare",
        "--targets",
        "8",
        "--threads",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    let rows: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // Per arm: tables, two-by-two, multi 3, and multi 3 again at the tables' time when
    // that buys it more steps than the default.
    for arm in ["vgt20", "rps20"] {
        let of: Vec<&serde_json::Value> = rows.iter().filter(|r| r["arm"] == arm).collect();
        assert!(of.len() == 3 || of.len() == 4, "{arm}: {of:?}");
        assert_eq!(of[0]["ik"], "tables");
        assert_eq!(of[1]["ik"], "tbt");
        assert_eq!(of[2]["ik"], "multi");
        assert_eq!(of[2]["pending"], 3);
        assert!(of.iter().all(|r| r["targets"] == 8));
        // The tables are exact on the last six modules and search the rest: on these
        // targets they reach closer than two-by-two on average.
        assert!(of[0]["mean_distance"].as_f64() < of[1]["mean_distance"].as_f64());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The planner's default checker on 200 random real problems among the crosses, 2D and
/// 3D (issue 26): no plan it returns has a change the exact checker finds colliding.
#[test]
fn default_plans_among_the_crosses_never_collide_by_the_exact_checker() {
    use dahm::collision::{ExactChecker, obstacles::shapes};
    fn run<M: Module + PartialEq + Sync>(chain: &Chain<M>) -> usize
    where
        M::Pose: Sync,
    {
        let field = ObstacleField::paper_crosses();
        let grid = GridChecker::for_field(chain, &field, CheckMode::default(), None).unwrap();
        let exact = ExactChecker::new(chain, &shapes(&field, &grid.grid)).unwrap();
        let checkers = SetCheckers {
            planner: &grid,
            problems: &exact,
            audit: Some(&exact),
        };
        let opts = ValidOptions::default();
        let recs = run_problem_set(
            chain,
            checkers,
            &opts,
            Method::Rfc,
            ProblemSet::whole(200, 26),
            &|| {},
        )
        .unwrap();
        assert_eq!(recs.len(), 200);
        for r in &recs {
            assert_eq!(r.exact_collision_free, Some(true), "problem {}", r.index);
        }
        recs.iter().filter(|r| r.succeeded()).count()
    }
    let (v, r) = chains();
    assert_eq!(CheckMode::default(), CheckMode::Certified);
    // Not a success bar: that most plans also reach their frames shows the check ran on
    // real plans, not on empty ones.
    assert!(run(v) > 150);
    assert!(run(r) > 100);
}

/// Refuses every change but one.
struct OnlyChange(Code, Code);

impl dahm::collision::ValidityChecker for OnlyChange {
    fn check_motion(&self, from: &Code, to: &Code) -> Verdict {
        if (from, to) == (&self.0, &self.1) {
            Verdict::Free
        } else {
            Verdict::Collision { first_module: 0 }
        }
    }
    fn name(&self) -> &'static str {
        "only one change"
    }
}

#[test]
fn a_change_made_through_vias_takes_smaller_steps_to_the_same_end() {
    use dahm::collision::ValidityChecker as _;
    use dahm::planner::motion::{PlanContext, VIA_SHRINK, with_vias};
    use dahm::planner::tbt::{displacement_midpoint, frame_displacement_m};
    let chain = Chain::new("r", vec![RpsModule::case_study(); 20]).unwrap();
    let code = |s: &str| -> Code { s.parse().unwrap() };
    // Two modules shortened: a via shortens one of them. Each module shortens by 25 mm
    // and carries the frames above it, so the change moves frame 1 by 25 mm and frames
    // 2-20 by 50 mm; a via with one module short is at most 25 mm from either end on 20
    // frames (0.025 sqrt(20) m), and the search may lower that by moving the top frame
    // alone, never below half the whole.
    let (from, to) = (code("88888888888888888888"), code("11888888888888888888"));
    let whole = frame_displacement_m(&chain, &from, &to);
    assert!((whole - (0.025f64.powi(2) + 19.0 * 0.05f64.powi(2)).sqrt()).abs() < 1e-12);
    let (via, larger) = displacement_midpoint(&chain, &from, &to);
    let short = (0..2).filter(|&m| via.state(m) == 0).count();
    assert_eq!(short, 1, "{via}");
    assert!((2..19).all(|m| via.state(m) == 7), "{via}");
    assert!(
        larger <= 0.025 * 20f64.sqrt() + 1e-12 && larger >= 0.5 * whole,
        "{larger} of {whole}"
    );
    // Between half the whole (a norm) and the whole (the start is a candidate), on
    // changes of many modules.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..20 {
        let mut random =
            || Code::from_states((0..20).map(|_| rng.random_range(0..8u8)).collect()).unwrap();
        let (a, b) = (random(), random());
        let whole = frame_displacement_m(&chain, &a, &b);
        let (via, larger) = displacement_midpoint(&chain, &a, &b);
        let halves =
            frame_displacement_m(&chain, &a, &via).max(frame_displacement_m(&chain, &via, &b));
        assert!((halves - larger).abs() < 1e-12);
        assert!(
            larger >= 0.5 * whole - 1e-12 && larger <= whole + 1e-12,
            "{larger} of {whole}"
        );
    }

    // Two levels on a 9-module change of an RFC plan: at most 3 vias, the same end, every
    // step free to the checker and at most 0.9 of the change it halves.
    let free =
        GridChecker::for_field(&chain, &ObstacleField::None, CheckMode::Certified, None).unwrap();
    let opts = ValidOptions::default();
    let ctx = PlanContext::new(&chain, &free, &opts);
    let (from, to) = (code("88888888883373747888"), code("88888888377377754888"));
    let whole = frame_displacement_m(&chain, &from, &to);
    let steps = with_vias(&ctx, &from, &to, 2);
    assert!((2..=4).contains(&steps.len()), "{steps:?}");
    assert_eq!(steps.last(), Some(&to));
    let mut at = from.clone();
    let mut largest: f64 = 0.0;
    for s in &steps {
        assert_eq!(free.check_motion(&at, s), Verdict::Free);
        largest = largest.max(frame_displacement_m(&chain, &at, s));
        at = s.clone();
    }
    assert!(largest <= VIA_SHRINK * whole, "{largest} of {whole}");
    assert_eq!(ctx.checks(), 2 * (steps.len() - 1));
    assert_eq!(with_vias(&ctx, &from, &to, 0), vec![to.clone()]);

    // A checker that refuses the halves leaves the change whole, after one verdict.
    let only = OnlyChange(from.clone(), to.clone());
    let ctx = PlanContext::new(&chain, &only, &opts);
    assert_eq!(with_vias(&ctx, &from, &to, 3), vec![to.clone()]);
    assert_eq!(ctx.checks(), 1);
}

#[test]
fn vias_add_configurations_between_the_planned_ones_and_change_none_of_them() {
    use dahm::planner::motion::VIA_SHRINK;
    use dahm::planner::tbt::frame_displacement_m;
    let chain = Chain::new("r", vec![RpsModule::case_study(); 20]).unwrap();
    let free =
        GridChecker::for_field(&chain, &ObstacleField::None, CheckMode::Certified, None).unwrap();
    let (problem, _) = random_real_problem(&chain, &free, 3).unwrap();
    let with = |levels: usize| {
        let opts = PlannerOptions {
            via_levels: levels,
            ..PlannerOptions::default()
        }
        .validated()
        .unwrap();
        let p = plan(&chain, &free, &problem, &opts, Method::Rfc, 1);
        assert_eq!(p.status, PlanStatus::Exact, "{levels} levels");
        p
    };
    let (plain, via) = (with(0), with(2));
    // The same sub-problem ends (the vias take no random draws), every planned change
    // made as 1 to 4 changes, the largest step smaller.
    assert_eq!(plain.before, via.before);
    let largest = |seq: &[Code]| {
        seq.windows(2)
            .map(|w| frame_displacement_m(&chain, &w[0], &w[1]))
            .fold(0.0, f64::max)
    };
    let mut at = 0;
    for w in plain.sequence.windows(2) {
        let next = at
            + 1
            + via.sequence[at + 1..]
                .iter()
                .position(|c| *c == w[1])
                .unwrap();
        assert!((1..=4).contains(&(next - at)), "{} steps", next - at);
        assert!(
            largest(&via.sequence[at..=next]) <= frame_displacement_m(&chain, &w[0], &w[1]) + 1e-12
        );
        at = next;
    }
    assert_eq!(at + 1, via.sequence.len());
    assert!(via.sequence.len() > plain.sequence.len());
    assert!(
        largest(&via.sequence) <= VIA_SHRINK * largest(&plain.sequence),
        "{} vs {}",
        largest(&via.sequence),
        largest(&plain.sequence)
    );
}
