//! The grid checker against hand-built cases and against the exact checker.

use dahm::collision::cross_check::random_changes;
use dahm::collision::obstacles::{rasterise, shapes};
use dahm::collision::{
    CheckMode, ExactChecker, Grid, GridChecker, ObstacleBox, ObstacleField, ObstacleShape, Verdict,
};
use dahm::kinematics::{Chain, Code, Module, Pose, RpsModule, VgtModule};
use nalgebra::Vector3;
#[cfg(feature = "dev-tools")]
use proptest::prelude::*;

fn vgt(n: usize) -> Chain<VgtModule> {
    Chain::new("vgt", vec![VgtModule::case_study(); n]).unwrap()
}

fn rps(n: usize) -> Chain<RpsModule> {
    Chain::new("rps", vec![RpsModule::case_study(); n]).unwrap()
}

fn checker<M: Module + PartialEq>(
    chain: &Chain<M>,
    field: &ObstacleField,
    mode: CheckMode,
    steps: usize,
) -> GridChecker<M::Pose> {
    let grid = Grid::new(
        <M::Pose as Pose>::DIM,
        4 * chain.module_count(),
        chain.length_max_m,
    )
    .unwrap();
    GridChecker::new(chain, grid, rasterise(field, &grid).unwrap(), mode, steps).unwrap()
}

fn small_box(at: Vector3<f64>, half_m: f64) -> ObstacleField {
    ObstacleField::Boxes {
        boxes: vec![ObstacleBox {
            centre_m: [at.x, at.y, at.z],
            half_extents_m: [half_m; 3],
            rpy_rad: [0.0; 3],
        }],
    }
}

#[test]
fn default_crosses_leave_all_eight_free_in_both_case_studies() {
    let all8 = Code::uniform(20, 7);
    let (v, r) = (vgt(20), rps(20));
    for mode in [CheckMode::Paper, CheckMode::Certified] {
        assert_eq!(
            checker(&v, &ObstacleField::paper_crosses(), mode, 2).check(&all8, &all8),
            Verdict::Free
        );
        assert_eq!(
            checker(&r, &ObstacleField::paper_crosses(), mode, 2).check(&all8, &all8),
            Verdict::Free
        );
    }
    let grid = Grid::new(2, 80, 1.5).unwrap();
    let exact = ExactChecker::new(&v, &shapes(&ObstacleField::paper_crosses(), &grid)).unwrap();
    assert!(!exact.check(&all8, &all8).unwrap().is_collision());
}

#[test]
fn obstacle_cell_on_the_end_modules_path_is_found_at_that_module() {
    let v = vgt(20);
    let from = Code::uniform(20, 7);
    let mut to = from.clone();
    to.set_state(0, 1);
    // The base module swings the whole arm (digit 8 -> 2); a tiny box where module 10's
    // top link arrives. Fine cells (320 per axis, 9.4 mm) keep module 9's square (radius
    // ~0.045 m about its centre, ~0.1 m away) off it.
    let top = v.frames(&to)[9].origin_m();
    let field = small_box(top, 0.002);
    let grid = Grid::new(2, 320, v.length_max_m).unwrap();
    let c = GridChecker::new(
        &v,
        grid,
        rasterise(&field, &grid).unwrap(),
        CheckMode::Paper,
        2,
    )
    .unwrap();
    assert_eq!(c.check(&from, &to), Verdict::Collision { first_module: 9 });
    assert_eq!(c.check(&from, &from), Verdict::Free, "the start is clear");
    let exact = ExactChecker::new(&v, &shapes(&field, &grid)).unwrap();
    assert_eq!(exact.check(&from, &to).unwrap().first_module, Some(9));
    // On the paper's 80-cell grid the cell may also lie inside module 9's square: the
    // grid then reports the lower module, as the paper's method would.
    let coarse = checker(&v, &field, CheckMode::Paper, 2);
    assert!(matches!(
        coarse.check(&from, &to),
        Verdict::Collision {
            first_module: 8 | 9
        }
    ));
}

#[test]
fn obstacle_touched_only_mid_motion() {
    // One module swinging from digit 2 (leaning left) to digit 3 (leaning right): a box
    // at node D of the half-stroke pose is touched mid-motion only.
    let v = vgt(1);
    let from: Code = "2".parse().unwrap();
    let to: Code = "3".parse().unwrap();
    let mid = v.lengths_between(&from, &to, 0.5)[0];
    let d = v.modules[0].nodes(mid).unwrap()[3];
    let field = small_box(Vector3::new(d.x, 0.0, d.y), 0.001);
    let grid = Grid::new(2, 4, v.length_max_m).unwrap();
    let exact = ExactChecker::new(&v, &shapes(&field, &grid)).unwrap();
    let e = exact.check(&from, &to).unwrap();
    assert!(e.is_collision());
    let t = e.contact_t.unwrap();
    assert!(t > 0.1 && t < 0.5, "first contact at t = {t}");
    assert!(!exact.check(&from, &from).unwrap().is_collision());
    assert!(!exact.check(&to, &to).unwrap().is_collision());
    let paper = GridChecker::new(
        &v,
        grid,
        rasterise(&field, &grid).unwrap(),
        CheckMode::Paper,
        2,
    )
    .unwrap();
    assert_eq!(
        paper.check(&from, &to),
        Verdict::Collision { first_module: 0 }
    );
}

#[test]
fn a_paper_miss_is_caught_by_certified_and_exact() {
    // Search seeded random changes of the 20-module VGT among crosses for changes the
    // exact checker finds colliding and the 2-segment paper mode calls free.
    let v = vgt(20);
    let field = ObstacleField::paper_crosses();
    let paper = checker(&v, &field, CheckMode::Paper, 2);
    let certified = checker(&v, &field, CheckMode::Certified, 2);
    let exact = ExactChecker::new(&v, &shapes(&field, &paper.grid)).unwrap();
    let mut misses = 0;
    for (from, to) in random_changes(20, 3000, 7) {
        if paper.check(&from, &to).is_collision() {
            continue;
        }
        if exact.check(&from, &to).unwrap().is_collision() {
            misses += 1;
            assert!(
                certified.check(&from, &to).is_collision(),
                "certified missed {from} -> {to}"
            );
        }
    }
    assert!(
        misses > 0,
        "expected the paper's 2-segment approximation to miss some change"
    );
}

#[test]
fn first_collision_module_is_the_lowest_one() {
    let r = rps(20);
    let all8 = Code::uniform(20, 7);
    let centres = r.centres_m(&all8);
    // Boxes to the side of modules 5 and 15 (1-based), each touching only the square of
    // its module or the one below (centres 0.075 m apart, squares ~0.05 m + a cell).
    let side = Vector3::new(0.06, 0.0, 0.0);
    let at = |k: usize| ObstacleBox {
        centre_m: (centres[k] + side).into(),
        half_extents_m: [0.005; 3],
        rpy_rad: [0.0; 3],
    };
    let both = ObstacleField::Boxes {
        boxes: vec![at(4), at(14)],
    };
    let upper = ObstacleField::Boxes {
        boxes: vec![at(14)],
    };
    let first = |f: &ObstacleField| match checker(&r, f, CheckMode::Paper, 2).check(&all8, &all8) {
        Verdict::Collision { first_module } => first_module,
        Verdict::Free => usize::MAX,
    };
    assert!((3..=4).contains(&first(&both)), "both: {}", first(&both));
    assert!(
        (13..=14).contains(&first(&upper)),
        "upper: {}",
        first(&upper)
    );
}

type FreeCheckers = (
    Vec<GridChecker<nalgebra::Isometry2<f64>>>,
    Vec<GridChecker<nalgebra::Isometry3<f64>>>,
);

/// Paper and certified checkers of both 20-module case studies without obstacles.
fn free_checkers() -> &'static FreeCheckers {
    static CHECKERS: std::sync::OnceLock<FreeCheckers> = std::sync::OnceLock::new();
    CHECKERS.get_or_init(|| {
        let modes = [CheckMode::Paper, CheckMode::Certified];
        (
            modes
                .iter()
                .map(|m| checker(&vgt(20), &ObstacleField::None, *m, 2))
                .collect(),
            modes
                .iter()
                .map(|m| checker(&rps(20), &ObstacleField::None, *m, 2))
                .collect(),
        )
    })
}

#[cfg(feature = "dev-tools")]
proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn occupied_cells_are_inside_swept_cells(seed in 0u64..10_000) {
        let (vgt_checkers, rps_checkers) = free_checkers();
        for (from, to) in random_changes(20, 2, seed) {
            for (cv, cr) in vgt_checkers.iter().zip(rps_checkers) {
                let swept = cv.swept_cells(&from, &to);
                prop_assert!(cv.occupied_cells(&from).is_subset_of(&swept));
                prop_assert!(cv.occupied_cells(&to).is_subset_of(&swept));
                let swept = cr.swept_cells(&from, &to);
                prop_assert!(cr.occupied_cells(&from).is_subset_of(&swept));
                prop_assert!(cr.occupied_cells(&to).is_subset_of(&swept));
            }
        }
    }
}

#[test]
fn the_clearance_of_a_box_is_the_exact_checkers_distance_to_it_as_an_obstacle() {
    // A box that is not one of the checker's obstacles (how `bench dynamics` keeps its
    // scattered boxes clear of the upright arm) is as far as the checker measures it
    // when it is one; past the cap, the cap.
    let r = rps(4);
    let upright = Code::uniform(4, 7);
    let arm = ExactChecker::new(&r, &[]).unwrap();
    let top = r.tip(&upright).translation.vector;
    let mut last = f64::NEG_INFINITY;
    for gap_m in [0.0, 0.01, 0.03, 0.06] {
        let shape = ObstacleShape {
            pose: nalgebra::Isometry3::translation(top.x + 0.02, top.y, top.z + gap_m + 0.01),
            half_extents_m: Vector3::new(0.01, 0.01, 0.01),
        };
        let with_box = ExactChecker::new(&r, std::slice::from_ref(&shape)).unwrap();
        let (d, _) = with_box
            .distances_at(&upright, &upright, 0.0, true)
            .unwrap();
        let expected = d.into_iter().fold(f64::INFINITY, f64::min);
        let clearance = arm.clearance_m(&upright, &shape, 0.15).unwrap();
        assert_eq!(clearance, expected, "gap {gap_m} m");
        assert!(
            clearance > last,
            "a box farther up is clearer: {clearance} after {last}"
        );
        last = clearance;
    }
    let far = ObstacleShape {
        pose: nalgebra::Isometry3::translation(top.x, top.y, top.z + 1.0),
        half_extents_m: Vector3::new(0.01, 0.01, 0.01),
    };
    assert_eq!(arm.clearance_m(&upright, &far, 0.05).unwrap(), 0.05);
}
