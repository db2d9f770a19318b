//! Property tests of the module formulas and the chain (spec "Done when" of issue 2).

use dahm::kinematics::{Chain, ChainCache, Code, Module, Pose, RpsModule, VgtModule};
use nalgebra::Vector3;
#[cfg(feature = "dev-tools")]
use proptest::prelude::*;

fn lengths(ends: [[f64; 2]; 3], u: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| ends[i][0] + u[i] * (ends[i][1] - ends[i][0]))
}

#[cfg(feature = "dev-tools")]
proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn vgt_links_keep_their_lengths(u in prop::array::uniform3(0.0f64..=1.0)) {
        let m = VgtModule::case_study();
        let l = lengths(m.actuator_ends_m, u);
        let [a, b, c, d] = m.nodes(l).unwrap();
        prop_assert!(((c - a).norm() - l[0]).abs() < 1e-12);
        prop_assert!(((d - a).norm() - l[1]).abs() < 1e-12);
        prop_assert!(((c - b).norm() - l[2]).abs() < 1e-12);
        prop_assert!(((c - d).norm() - m.link_w_m).abs() < 1e-12);
        prop_assert!(((b - a).norm() - m.link_w_m).abs() < 1e-12);
    }

    #[test]
    fn rps_closure_residual_below_1e12(u in prop::array::uniform3(0.0f64..=1.0)) {
        for m in [RpsModule::case_study(), prototype_module()] {
            let l = lengths(m.leg_ends_m, u);
            let b = m.top_joints(l).unwrap();
            let a = m.base_joints();
            let side = 3f64.sqrt() * m.top_radius_b_m;
            for (i, j) in [(0, 1), (1, 2), (2, 0)] {
                prop_assert!(((b[i] - b[j]).norm() - side).abs() < 1e-12);
            }
            for i in 0..3 {
                prop_assert!(((b[i] - a[i]).norm() - l[i]).abs() < 1e-12);
                // Leg i stays in the plane of u_i and z: no tangential component.
                let alpha = 2.0 * std::f64::consts::PI * i as f64 / 3.0;
                let tangent = Vector3::new(-alpha.sin(), alpha.cos(), 0.0);
                prop_assert!((b[i] - a[i]).dot(&tangent).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn circum_ball_contains_the_body(u in prop::array::uniform3(0.0f64..=1.0), dir in prop::array::uniform3(-1.0f64..1.0)) {
        let dir = Vector3::from(dir);
        prop_assume!(dir.norm() > 1e-3);
        let dir = dir.normalize();
        check_ball::<VgtModule>(&VgtModule::case_study(), u, &dir);
        check_ball::<RpsModule>(&RpsModule::case_study(), u, &dir);
        check_ball::<RpsModule>(&prototype_module(), u, &dir);
    }

    #[test]
    fn prefix_suffix_equals_full_fk(states in prop::collection::vec(0u8..8, 20), i in 0usize..19, gap in 1usize..20, si in 0u8..8, sj in 0u8..8) {
        let j = (i + gap).min(19);
        let (vgt, rps) = chains();
        let code = Code::from_states(states).unwrap();
        let mut changed = code.clone();
        changed.set_state(i, si);
        changed.set_state(j, sj);
        let cv = ChainCache::new(vgt, &code);
        let cr = ChainCache::new(rps, &code);
        let (fv, fr) = (vgt.tip(&changed), rps.tip(&changed));
        let (pv, pr) = (cv.tip_with_pair(vgt, (i, si), (j, sj)), cr.tip_with_pair(rps, (i, si), (j, sj)));
        prop_assert!(fv.position_distance_m(&pv) < 1e-12 && fv.angle_to_rad(&pv) < 1e-12);
        prop_assert!(fr.position_distance_m(&pr) < 1e-12 && fr.angle_to_rad(&pr) < 1e-12);
        let mut one = code.clone();
        one.set_state(i, si);
        let ov = cv.tip_with_one(vgt, i, si);
        prop_assert!(vgt.tip(&one).position_distance_m(&ov) < 1e-12);
        // The cache of the code itself is the full FK bit for bit.
        prop_assert_eq!(cv.tip(), vgt.tip(&code));
    }
}

fn chains() -> &'static (Chain<VgtModule>, Chain<RpsModule>) {
    static CHAINS: std::sync::OnceLock<(Chain<VgtModule>, Chain<RpsModule>)> =
        std::sync::OnceLock::new();
    CHAINS.get_or_init(|| {
        (
            Chain::new("v", vec![VgtModule::case_study(); 20]).unwrap(),
            Chain::new("r", vec![RpsModule::case_study(); 20]).unwrap(),
        )
    })
}

/// The prototype module as written in models/prototype.urdf.
fn prototype_module() -> RpsModule {
    static MODULE: std::sync::OnceLock<RpsModule> = std::sync::OnceLock::new();
    MODULE.get_or_init(load_prototype_module).clone()
}

fn load_prototype_module() -> RpsModule {
    match dahm::model::load(&crate::repo("models/prototype.urdf"))
        .unwrap()
        .arm
    {
        dahm::model::Arm::Spatial(c) => c.modules[0].clone(),
        dahm::model::Arm::Planar(_) => unreachable!("prototype is a 3-RPS arm"),
    }
}

/// Every surface point of every part lies in the module's circum ball, at the eight
/// states and at the given intermediate lengths (with the ball recomputed there).
fn check_ball<M: Module>(m: &M, u: [f64; 3], dir: &Vector3<f64>) {
    let ends = m.stroke_ends_m();
    let mut cases: Vec<[f64; 3]> = (0..8).map(|s| m.state_lengths_m(s)).collect();
    cases.push(lengths(ends, u));
    for l in cases {
        let body = m.body(l).unwrap();
        let ball = dahm::kinematics::enclosing_ball(&body.balls());
        let inside = |p: Vector3<f64>| (p - ball.centre_m).norm() <= ball.radius_m + 1e-12;
        for c in &body.capsules {
            for s in [0.0, 0.3, 1.0] {
                let p = c.a + (c.b - c.a) * s + dir * c.radius_m;
                assert!(
                    inside(p),
                    "{} capsule point outside its circum ball",
                    M::KIND
                );
            }
        }
        for p in &body.plates {
            let n = if p.vertices.len() >= 3 {
                (p.vertices[1] - p.vertices[0])
                    .cross(&(p.vertices[2] - p.vertices[0]))
                    .normalize()
            } else {
                Vector3::y()
            };
            for v in &p.vertices {
                for sgn in [-1.0, 1.0] {
                    assert!(
                        inside(v + n * (0.5 * sgn * p.thickness_m)),
                        "{} plate corner outside",
                        M::KIND
                    );
                }
            }
        }
    }
}

#[test]
fn the_paper_samples_from_urdf() {
    let vgt = dahm::model::load(&crate::repo("models/vgt20.urdf")).unwrap();
    let rps = dahm::model::load(&crate::repo("models/rps20.urdf")).unwrap();
    let all8 = Code::uniform(20, 7);
    let tip_v = vgt.arm.frames_iso3(&all8)[19].translation.vector;
    assert!((tip_v - Vector3::new(-0.5, 0.0, 2f64.sqrt())).norm() < 1e-9);
    let tip_r = rps.arm.frames_iso3(&all8)[19].translation.vector;
    assert!((tip_r - Vector3::new(0.0, 0.0, 1.5)).norm() < 1e-9);
}
