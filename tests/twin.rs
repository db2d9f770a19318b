//! The twin against analytic limits, forward kinematics and the paper's observations.

use dahm::kinematics::Code;
use dahm::twin::inputs::{MissingCalibration, TwinInputs};
use dahm::twin::replay::{NoSink, TransitionRun, run_transition, settle};
use dahm::twin::{Engine, Twin, TwinSettings};

use dahm::twin::pneumatic::{
    CylinderParams, FlowSettings, PointMassRig, ValveState, series_conductance, simulate_point_mass,
};

fn params() -> CylinderParams {
    #[derive(serde::Deserialize)]
    struct File {
        cylinder: CylinderParams,
    }
    let text = std::fs::read_to_string(crate::repo("models/prototype.pneumatics.toml")).unwrap();
    toml::from_str::<File>(&text).unwrap().cylinder
}

/// Mean piston speed of a point-mass run while `lo < x < hi`.
fn mean_speed(series: &[[f64; 5]], lo: f64, hi: f64) -> f64 {
    let v: Vec<f64> = series
        .iter()
        .filter(|s| s[1] > lo && s[1] < hi)
        .map(|s| s[2])
        .collect();
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn no_load_speed_is_set_by_the_exhaust_orifice() {
    let p = params();
    let flow = FlowSettings {
        cap_out_m3_per_s_pa: 1e-9,
        rod_out_m3_per_s_pa: 0.5e-9,
    };
    let rig = PointMassRig {
        mass_kg: 0.2,
        load_n: 0.0,
    };
    let series = simulate_point_mass(&p, &flow, &rig, ValveState::Extend, 1.0, 1e-5);
    // Mean speed over the middle of the stroke against the choked-flow speed.
    let mid: Vec<&[f64; 5]> = series
        .iter()
        .filter(|s| s[1] > 0.3 * p.stroke_m && s[1] < 0.7 * p.stroke_m)
        .collect();
    let v_mean = mean_speed(&series, 0.3 * p.stroke_m, 0.7 * p.stroke_m);
    let v_choked = p.choked_speed_m_per_s(
        series_conductance(p.valve_conductance_m3_per_s_pa, flow.rod_out_m3_per_s_pa),
        p.annulus_area_m2(),
    );
    assert!((0.1..0.4).contains(&v_choked), "choked speed {v_choked}");
    assert!(
        (v_mean / v_choked - 1.0).abs() < 0.03,
        "mean {v_mean} vs choked {v_choked}"
    );
    // The exhaust stays choked: p_atm / p_rod below the critical ratio.
    assert!(
        mid.iter()
            .all(|s| p.atmosphere_pa / s[4] < p.critical_pressure_ratio)
    );
    // Halving the orifice halves the speed.
    let slow = FlowSettings {
        rod_out_m3_per_s_pa: 0.25e-9,
        ..flow
    };
    let series = simulate_point_mass(&p, &slow, &rig, ValveState::Extend, 1.5, 1e-5);
    let v_slow = mean_speed(&series, 0.3 * p.stroke_m, 0.7 * p.stroke_m);
    let ratio = p.choked_speed_m_per_s(
        series_conductance(p.valve_conductance_m3_per_s_pa, 0.25e-9),
        p.annulus_area_m2(),
    ) / v_choked;
    assert!(
        (v_slow / v_mean - ratio).abs() < 0.03,
        "{v_slow} / {v_mean} vs {ratio}"
    );
}

#[test]
fn the_cushion_needle_sets_the_speed_near_the_stroke_end() {
    let p = CylinderParams {
        cushion_length_m: 0.010,
        cushion_conductance_m3_per_s_pa: 0.2e-9,
        ..params()
    };
    let flow = FlowSettings {
        cap_out_m3_per_s_pa: 1e-9,
        rod_out_m3_per_s_pa: 0.4e-9,
    };
    let rig = PointMassRig {
        mass_kg: 0.2,
        load_n: 0.0,
    };
    let series = simulate_point_mass(&p, &flow, &rig, ValveState::Extend, 1.5, 1e-5);
    let valve = p.valve_conductance_m3_per_s_pa;
    let free = p.choked_speed_m_per_s(
        series_conductance(valve, flow.rod_out_m3_per_s_pa),
        p.annulus_area_m2(),
    );
    let cushioned = p.choked_speed_m_per_s(
        series_conductance(
            series_conductance(valve, flow.rod_out_m3_per_s_pa),
            p.cushion_conductance_m3_per_s_pa,
        ),
        p.annulus_area_m2(),
    );
    // Before the cushion zone the meter-out orifice sets the speed, inside it the needle
    // in series (about 45 % of it here).
    let before = mean_speed(&series, 0.3 * p.stroke_m, 0.6 * p.stroke_m);
    let inside = mean_speed(&series, p.stroke_m - 0.006, p.stroke_m - 0.002);
    assert!((before / free - 1.0).abs() < 0.03, "{before} vs {free}");
    assert!(
        (inside / cushioned - 1.0).abs() < 0.05,
        "{inside} vs {cushioned} (free {free})"
    );
    assert!(cushioned < 0.5 * free);
    // It still arrives.
    assert!((series.last().unwrap()[1] - p.stroke_m).abs() < 1e-9);
}

#[test]
fn stall_force_balances_the_load() {
    let p = params();
    let flow = FlowSettings {
        cap_out_m3_per_s_pa: 1e-9,
        rod_out_m3_per_s_pa: 1e-9,
    };
    let stall = p.stall_force_extend_n();
    assert!((stall - 6e5 * std::f64::consts::PI * 0.01 * 0.01).abs() < 1e-9);
    // A load above the stall force (plus static friction at the stall pressures) never
    // moves the piston.
    let (_, static_n) = p.seal_friction_n(p.supply_pa(), p.atmosphere_pa);
    assert!(
        static_n > p.static_friction_n,
        "seal friction grows with pressure"
    );
    let heavy = PointMassRig {
        mass_kg: 5.0,
        load_n: stall + 1.5 * static_n,
    };
    let s = simulate_point_mass(&p, &flow, &heavy, ValveState::Extend, 1.0, 1e-5);
    let last = s.last().unwrap();
    assert!(
        s.iter().all(|r| r[1] < 1e-9),
        "moved under a load above stall"
    );
    let force = last[3] * p.cap_area_m2()
        - last[4] * p.annulus_area_m2()
        - p.atmosphere_pa * p.rod_area_m2();
    assert!(
        (force / stall - 1.0).abs() < 0.005,
        "pressure force {force} vs stall {stall}"
    );
    // Just below stall (minus friction) it extends all the way.
    let light = PointMassRig {
        mass_kg: 5.0,
        load_n: 0.9 * stall - 2.0 * static_n,
    };
    let s = simulate_point_mass(&p, &flow, &light, ValveState::Extend, 3.0, 1e-5);
    assert!((s.last().unwrap()[1] - p.stroke_m).abs() < 1e-9);
}

fn inputs() -> &'static TwinInputs {
    static I: std::sync::OnceLock<TwinInputs> = std::sync::OnceLock::new();
    I.get_or_init(|| {
        let path = crate::repo("models/prototype.urdf");
        let model = dahm::model::load(&path).unwrap();
        TwinInputs::load(model, &path, None, None, MissingCalibration::Fail).unwrap()
    })
}

/// A state of the prototype in the default (reduced) engine.
fn twin(code: &str) -> Twin {
    twin_on(&TwinSettings::default(), code)
}

/// A state of the prototype with `settings`.
fn twin_on(settings: &TwinSettings, code: &str) -> Twin {
    inputs().twin(&code.parse().unwrap(), settings).unwrap()
}

/// The rapier engine at its defaults.
fn rapier() -> TwinSettings {
    TwinSettings::of(Engine::Rapier)
}

fn transition(from: &str, to: &str, duration_s: f64) -> TransitionRun {
    transition_on(&TwinSettings::default(), from, to, duration_s)
}

fn transition_on(settings: &TwinSettings, from: &str, to: &str, duration_s: f64) -> TransitionRun {
    let mut t = twin_on(settings, from);
    run_transition(
        &mut t,
        &from.parse().unwrap(),
        &to.parse().unwrap(),
        inputs().stroke_time_s(),
        duration_s,
        &mut NoSink,
    )
    .unwrap()
}

#[test]
fn the_rapier_engine_settles_where_forward_kinematics_puts_it() {
    for index in (0..512usize).step_by(16) {
        let code: String = (0..3)
            .map(|k| char::from(b'1' + ((index >> (3 * (2 - k))) & 7) as u8))
            .collect();
        let mut t = twin_on(&rapier(), &code);
        let f = settle(&mut t, &code.parse().unwrap(), 0.5).unwrap();
        assert!(
            f.frame_error_m < 1e-3 && f.frame_error_rad < 0.5f64.to_radians(),
            "{code}: {f:?}"
        );
        assert!(f.closure_drift_m < 1e-3, "{code}: {f:?}");
    }
}

#[test]
fn calibrated_extension_arrives_together() {
    let run = transition("111", "888", 2.5);
    let st = inputs().stroke_time_s();
    for c in &run.cylinders {
        let arrival = c.arrival_s.expect("every cylinder arrives");
        assert!(
            (arrival / st - 1.0).abs() < 0.02,
            "m{} c{} arrives at {arrival}",
            c.module,
            c.cylinder
        );
        // Regression bound on the measured deviation (3.5-5.3 %: module 3's meter-out
        // start lunge keeps it just above the 5 % target; see the issue notes).
        assert!(
            c.max_dev < 0.06,
            "m{} c{}: {}",
            c.module,
            c.cylinder,
            c.max_dev
        );
    }
    assert!(run.final_tip_error_m < 1e-3);
}

#[test]
fn the_paper_observations_on_333_to_666_emerge() {
    assert_paper_observations(&transition("333", "666", 2.5));
}

/// On a change the reflection that swaps legs 1 and 3 keeps, the reduced engine gives
/// mirror-image cylinders equal figures; the check refuses a change or an arm that is not
/// symmetric (a state with legs 1 and 3 apart, or one cylinder's flows changed).
#[test]
fn the_mirror_check_finds_no_defect_in_the_reduced_engine_and_refuses_asymmetric_arms() {
    use dahm::twin::replay::{mirror_defect, mirror_pairs};
    let (from, to): (Code, Code) = ("333".parse().unwrap(), "666".parse().unwrap());
    let run = transition("333", "666", 2.5);
    let model = inputs().model(&TwinSettings::default()).unwrap();
    let d = mirror_defect(&model, &from, &to, &run).expect("333 -> 666 is mirror-symmetric");
    assert_eq!(d.pairs, 3);
    assert!(d.max_dev < 1e-9, "{} of stroke", d.max_dev);
    assert!(d.start_delay_s < 1e-9 && d.starts_in_one_only == 0, "{d:?}");
    // 548 -> 125 moves legs 1 and 3 of a module differently.
    let other: Code = "548".parse().unwrap();
    assert!(mirror_pairs(&model, &[&other]).is_none());
    // One cylinder's exhaust throttled: the arm is no longer symmetric.
    let mut flows = inputs().flows().to_vec();
    flows[0].rod_out_m3_per_s_pa *= 0.5;
    let throttled = inputs()
        .model_with(&flows, &TwinSettings::default())
        .unwrap();
    assert!(mirror_pairs(&throttled, &[&from, &to]).is_none());
    assert!(mirror_pairs(&model, &[&from, &to]).is_some());
}

/// The spread of a change from its series: the largest difference of stroke fraction
/// between two moving cylinders at one step (computed here independently of
/// `twin::schedule`).
fn spread_of(run: &TransitionRun) -> f64 {
    let moving: Vec<usize> = (0..run.cylinders.len())
        .filter(|&i| run.cylinders[i].moves)
        .collect();
    (0..run.times_s.len())
        .map(|k| {
            let f: Vec<f64> = moving
                .iter()
                .map(|&i| {
                    // The first sample is one step into the constant-speed line.
                    let (first, l1) = (run.ideal_m[i][0], *run.ideal_m[i].last().unwrap());
                    let a = run.times_s[0] / run.stroke_time_s;
                    let l0 = (first - a * l1) / (1.0 - a);
                    (run.lengths_m[i][k] - l0) / (l1 - l0)
                })
                .collect();
            f.iter().fold(f64::MIN, |a, &b| a.max(b)) - f.iter().fold(f64::MAX, |a, &b| a.min(b))
        })
        .fold(0.0, f64::max)
}

#[test]
fn a_valve_schedule_keeps_the_cylinders_of_333_to_666_closer_together() {
    use dahm::twin::schedule::{ScheduleOptions, schedule};
    let model = inputs().model(&TwinSettings::default()).unwrap();
    let (from, to): (Code, Code) = ("333".parse().unwrap(), "666".parse().unwrap());
    let options = ScheduleOptions {
        max_evaluations: 120,
        ..ScheduleOptions::default()
    };
    let s = schedule(&model, &from, &to, inputs().stroke_time_s(), &options).unwrap();
    // 333 -> 666 moves every cylinder; unscheduled, module 1's cylinder 2 starts last.
    assert_eq!(s.moving, (0..9).collect::<Vec<_>>());
    assert!(s.without.offsets_s.iter().all(|&o| o == 0.0));
    // The unscheduled spread is the one the plain transition's series gives (to the
    // series' step: both sample every 1 ms step).
    let run = transition("333", "666", 2.5);
    let plain = spread_of(&run);
    assert!(
        (s.without.spread - plain).abs() < 1e-9,
        "{} vs {plain}",
        s.without.spread
    );
    assert!(s.without.spread > 0.3, "{}", s.without.spread);
    // The schedule cuts it, within its bounds: the earliest valve at the command, none
    // later than 400 ms, every offset on the 1 ms step, and within the budget of runs.
    assert!(
        s.with.spread < 0.8 * s.without.spread,
        "{} vs {}",
        s.with.spread,
        s.without.spread
    );
    let least = s.with.offsets_s.iter().fold(f64::MAX, |a, &b| a.min(b));
    assert_eq!(least, 0.0);
    for &o in &s.with.offsets_s {
        assert!((0.0..=0.4 + 1e-12).contains(&o), "{o}");
        assert!(((o * 1e3).round() - o * 1e3).abs() < 1e-9, "{o}");
    }
    assert!(s.evaluations <= 120, "{}", s.evaluations);
    // Module 1's cylinder 2 (the last to start) is not delayed behind the others.
    assert!(s.with.offsets_s[1] <= s.with.offsets_s[0]);
    // Mirror-image legs get mirror-image offsets (the model is symmetric).
    for m in 0..3 {
        assert_eq!(
            s.with.offsets_s[3 * m],
            s.with.offsets_s[3 * m + 2],
            "module {}",
            m + 1
        );
    }
    // A change of one cylinder has nothing to keep together.
    let one = schedule(
        &model,
        &"333".parse().unwrap(),
        &"334".parse().unwrap(),
        1.0,
        &options,
    );
    let one = one.unwrap();
    assert_eq!(
        (one.moving.len(), one.with.spread, one.evaluations),
        (1, 0.0, 1)
    );
}

#[test]
fn the_timing_model_predicts_the_prototype_closer_than_the_constant_speed_line() {
    use dahm::twin::timing::{BOUND_MARGIN, TimingSets, fit};
    let model = inputs().model(&TwinSettings::default()).unwrap();
    let stroke_time = inputs().stroke_time_s();
    let sets = TimingSets {
        fit: 60,
        calibrate: 20,
        test: 20,
    };
    let f = fit(&model, stroke_time, sets, 1, &|| {}).unwrap();
    assert_eq!(
        (
            f.fit_changes,
            f.calibration_changes,
            f.test_changes,
            f.held_out.len()
        ),
        (60, 20, 20, 20)
    );
    // Both directions were seen, with loads on both sides of zero under gravity.
    for d in [&f.model.extend, &f.model.retract] {
        assert!(d.samples > 50, "{d:?}");
        assert!(d.ratio_range[0] < 0.0 && d.ratio_range[1] > 0.0, "{d:?}");
    }
    // On changes it was not fitted on, the model is closer to the twin than the
    // constant-speed line, in the largest and the median length error and start delay.
    assert!(
        f.held_out_max.commanded < f.constant_speed_bound.commanded,
        "{f:?}"
    );
    assert!(
        f.median.commanded < 0.7 * f.constant_speed_median.commanded,
        "{f:?}"
    );
    assert!(
        f.median.start_s < 0.5 * f.constant_speed_median.start_s,
        "{f:?}"
    );
    // The bound is the calibration set's largest error grown by the margin (lengths
    // capped at the stroke), and the count of held-out changes within it is counted.
    assert!(
        (f.bound.start_s - f.calibration_max.start_s * (1.0 + BOUND_MARGIN)).abs() < 1e-12,
        "{f:?}"
    );
    assert_eq!(
        f.bound.commanded,
        (f.calibration_max.commanded * (1.0 + BOUND_MARGIN)).min(1.0)
    );
    let within = f
        .held_out
        .iter()
        .filter(|(_, _, e)| {
            e.commanded <= f.bound.commanded
                && e.others <= f.bound.others
                && e.start_s <= f.bound.start_s
                && e.arrival_s <= f.bound.arrival_s
        })
        .count();
    assert_eq!(f.held_out_within_bound, within);
    // A prediction: cylinders the change does not command stay; the others leave their
    // start after the predicted delay and arrive at their ends.
    let (from, to): (Code, Code) = ("333".parse().unwrap(), "334".parse().unwrap());
    let p = f.model.predict(&model, &from, &to).unwrap();
    let moving: Vec<usize> = (0..9).filter(|&i| p.start_s[i].is_some()).collect();
    // The last digit is module 3; its state 3 -> 4 extends leg 3.
    assert_eq!(moving, vec![8]);
    let (l0, l1) = p.ends_m[8];
    assert!(l1 > l0);
    let (a, b) = (p.start_s[8].unwrap(), p.arrival_s[8].unwrap());
    assert!(0.0 <= a && a < b, "{a} {b}");
    assert_eq!(p.length_m(8, 0.0), l0);
    assert!((p.length_m(8, b + 0.1) - l1).abs() < 1e-12);
    assert_eq!(p.length_m(0, 0.5), p.ends_m[0].0);
    assert!((p.duration_s() - b).abs() < 1e-12);
}

/// The paper's three observations on 333 -> 666.
fn assert_paper_observations(run: &TransitionRun) {
    let dev = |m: usize, c: usize| run.cylinders[3 * (m - 1) + (c - 1)].max_dev;
    let start = |m: usize, c: usize| run.cylinders[3 * (m - 1) + (c - 1)].start_delay_s.unwrap();
    // Module 1 (it carries the other two) deviates most.
    let worst = run
        .cylinders
        .iter()
        .max_by(|a, b| a.max_dev.total_cmp(&b.max_dev))
        .unwrap();
    assert_eq!((worst.module, worst.cylinder), (1, 2));
    for m in 1..=3 {
        // Cylinder 2 (moving alone against 1 and 3) deviates most and starts last.
        assert!(dev(m, 2) > dev(m, 1) && dev(m, 2) > dev(m, 3), "module {m}");
        assert!(
            start(m, 2) > start(m, 1) && start(m, 2) > start(m, 3),
            "module {m}"
        );
    }
    // The heavier the load, the longer cylinder 2's delay.
    assert!(start(1, 2) > start(2, 2) && start(2, 2) > start(3, 2));
}

#[test]
fn same_inputs_give_bit_identical_series() {
    let a = transition("333", "666", 0.5);
    let b = transition("333", "666", 0.5);
    for (x, y) in a
        .lengths_m
        .iter()
        .flatten()
        .zip(b.lengths_m.iter().flatten())
    {
        assert_eq!(x.to_bits(), y.to_bits());
    }
}

#[test]
fn the_rapier_engine_stays_finite_and_closed_under_random_commands() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut t = twin_on(&rapier(), "111");
    let mut worst = 0.0_f64;
    for _ in 0..200 {
        let code = Code::from_states((0..3).map(|_| rng.random_range(0..8u8)).collect()).unwrap();
        t.command(&code);
        for _ in 0..100 {
            t.step().unwrap();
        }
        worst = worst.max(t.closure_drift_m());
        for (i, c) in t.cylinder_states().iter().enumerate() {
            let r = t.cylinder_length(i);
            assert!(
                r.length_m.is_finite()
                    && r.rate_m_per_s.is_finite()
                    && c.p_cap_pa.is_finite()
                    && c.p_rod_pa.is_finite()
            );
        }
    }
    assert!(worst < 1e-3, "closure drift {worst} m");
}

#[test]
fn audit_reports_contacts_with_an_obstacle_on_the_path() {
    let seq: Vec<Code> = ["383", "686"].iter().map(|c| c.parse().unwrap()).collect();
    // The end frame's position half-way through the twin's own motion.
    let mut probe = twin("383");
    probe.command(&seq[1]);
    for _ in 0..500 {
        probe.step().unwrap();
    }
    let mid = probe.module_frames()[2].translation.vector;
    let obstacle = dahm::collision::ObstacleShape {
        pose: nalgebra::Isometry3::translation(mid.x, mid.y, mid.z),
        half_extents_m: nalgebra::Vector3::repeat(0.02),
    };
    let audit = |obstacles: &[dahm::collision::ObstacleShape]| {
        let mut t = twin("383");
        t.add_obstacles(obstacles);
        dahm::twin::replay::audit(
            &mut t,
            &seq,
            &[true],
            3.0,
            &mut NoSink,
            &dahm::progress::Silent,
        )
        .unwrap()
    };
    let steps = audit(&[obstacle]);
    assert_eq!(steps.len(), 1);
    assert!(
        steps[0].contact_steps > 0 && steps[0].max_penetration_m > 0.0,
        "{:?}",
        steps[0]
    );
    assert!(
        steps[0].missed_by_grid,
        "the grid verdict passed in was 'free'"
    );
    // Without obstacles nothing touches.
    assert_eq!(audit(&[])[0].contact_steps, 0);
}

#[test]
fn the_committed_calibration_is_what_calibrate_computes() {
    let i = inputs();
    let start = vec![i.pneumatics().default_flow; 9];
    let iterations = dahm::twin::pneumatic::CalibrationFile::read(i.calibration_path())
        .unwrap()
        .iterations;
    let cal = dahm::twin::replay::calibrate(
        &i.model(&TwinSettings::default()).unwrap(),
        &start,
        i.stroke_time_s(),
        iterations,
        &dahm::progress::Silent,
    )
    .unwrap();
    assert_eq!(
        cal.flows,
        i.flows(),
        "re-run `dahm twin calibrate` after changing the twin"
    );
    for c in &cal.extension.cylinders {
        assert!((c.arrival_s.unwrap() - i.stroke_time_s()).abs() < 0.02);
    }
}

#[test]
fn states_of_one_model_clone_exactly_and_run_in_parallel() {
    for settings in [TwinSettings::default(), rapier()] {
        states_clone_exactly_and_run_in_parallel(&settings);
    }
}

fn states_clone_exactly_and_run_in_parallel(settings: &TwinSettings) {
    use rayon::prelude::*;
    let model = inputs().model(settings).unwrap();
    let lengths = |t: &Twin| -> Vec<u64> {
        (0..t.cylinder_states().len())
            .map(|i| t.cylinder_length(i).length_m.to_bits())
            .collect()
    };
    // A clone taken mid-motion steps on exactly as the original.
    let mut a = Twin::new(model.clone(), &"333".parse().unwrap()).unwrap();
    a.command(&"666".parse().unwrap());
    for _ in 0..200 {
        a.step().unwrap();
    }
    let mut b = a.clone();
    for _ in 0..300 {
        a.step().unwrap();
        b.step().unwrap();
    }
    assert_eq!(lengths(&a), lengths(&b));
    assert_eq!(a.time_s().to_bits(), b.time_s().to_bits());
    // Independent states of one model on 2 threads give what they give one by one.
    let codes = ["111", "383", "686", "888"];
    let run = |code: &&str| {
        let mut t = Twin::new(model.clone(), &code.parse().unwrap()).unwrap();
        t.command(&"555".parse().unwrap());
        for _ in 0..300 {
            t.step().unwrap();
        }
        lengths(&t)
    };
    let serial: Vec<_> = codes.iter().map(run).collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let parallel: Vec<_> = pool.install(|| codes.par_iter().map(run).collect());
    assert_eq!(serial, parallel);
    assert_ne!(
        serial[0], serial[3],
        "different starts end apart after 0.3 s"
    );
}

/// A rig with balanced chambers (2 bar gauge on the cap side, the rod side where the
/// pressure force is zero) and the rod at mid-stroke, under `load_n`; returns the
/// positions and speeds of `steps` 1 ms steps and the static and Coulomb friction.
fn friction_rig(load_n: f64, steps: usize) -> (Vec<(f64, f64)>, f64, f64) {
    use dahm::twin::CylinderRig;
    use dahm::twin::pneumatic::CylinderState;
    let p = params();
    let mut chambers = CylinderState::at_rest(&p, ValveState::Extend);
    chambers.p_cap_pa = p.atmosphere_pa + 2e5;
    chambers.p_rod_pa = (chambers.p_cap_pa * p.cap_area_m2() - p.atmosphere_pa * p.rod_area_m2())
        / p.annulus_area_m2();
    assert!(chambers.pressure_force_n(&p).abs() < 1e-9);
    let (coulomb_n, static_n) = p.seal_friction_n(chambers.p_cap_pa, chambers.p_rod_pa);
    let mut rig = CylinderRig::new(p, chambers, 0.2, 0.5 * p.stroke_m, &rapier());
    rig.load_n = load_n;
    let series = (0..steps)
        .map(|_| {
            rig.step();
            rig.state()
        })
        .collect();
    (series, static_n, coulomb_n)
}

#[test]
fn a_load_below_breakaway_holds_both_ways_without_chatter() {
    let (_, static_n, _) = friction_rig(0.0, 1);
    for load in [0.9 * static_n, -0.9 * static_n] {
        let (series, _, _) = friction_rig(load, 1000);
        let x0 = 0.5 * params().stroke_m;
        let creep = series
            .iter()
            .map(|(x, _)| (x - x0).abs())
            .fold(0.0, f64::max);
        assert!(creep < 1e-6, "load {load} N: crept {creep} m");
        // No chatter: the speed never swings from one side to the other.
        let signs: Vec<f64> = series
            .iter()
            .filter(|(_, v)| v.abs() > 1e-6)
            .map(|(_, v)| v.signum())
            .collect();
        let flips = signs.windows(2).filter(|w| w[0] != w[1]).count();
        assert_eq!(flips, 0, "load {load} N");
    }
}

#[test]
fn a_load_just_above_breakaway_slips_at_the_viscous_speed() {
    let p = params();
    let (_, static_n, coulomb_n) = friction_rig(0.0, 1);
    for sign in [1.0, -1.0] {
        let load = sign * 1.1 * static_n;
        let (series, _, _) = friction_rig(load, 200);
        // Steady sliding: load = Coulomb + viscous.
        let expected = sign * (1.1 * static_n - coulomb_n) / p.viscous_friction_n_s_per_m;
        let (_, v) = series[150];
        assert!(
            (v - expected).abs() < 0.02 * expected.abs(),
            "load {load} N: {v} m/s, expected {expected} m/s"
        );
    }
}

#[test]
fn a_diverged_run_is_reported_and_left_out_of_the_worst_and_the_medians() {
    use dahm::twin::experiments::{FidelityComparison, TransitionDelta};
    let row = |index, max_dev_diff, start_delay_diff_s, diverged: Option<&str>| TransitionDelta {
        index,
        from: "111".into(),
        to: "888".into(),
        max_dev_diff,
        start_delay_diff_s,
        diverged: diverged.map(str::to_owned),
    };
    let c = FidelityComparison::from_transitions(vec![
        row(2, 0.03, 0.004, None),
        row(
            0,
            0.0,
            0.0,
            Some("the reference (rapier) diverged at 0.970 s"),
        ),
        row(1, 0.01, 0.002, None),
        row(3, 0.02, 0.001, None),
    ]);
    assert_eq!(c.diverged, 1);
    assert_eq!(c.worst_max_dev_diff, 0.03);
    // The median of the three that did not diverge, not of four with a zero among them.
    assert_eq!(c.median_max_dev_diff, 0.02);
    assert_eq!(c.median_start_delay_diff_s, 0.002);
    let table = c.markdown();
    assert!(table.contains("| 111 -> 888 | the reference (rapier) diverged at 0.970 s | - |"));
    assert!(
        table.contains("worst (of 3 that did not diverge) | 3.00 | 4.0"),
        "{table}"
    );
    // An old part without the field reads as none diverged.
    let old: FidelityComparison = serde_json::from_str(
        r#"{"transitions": [{"index": 0, "from": "111", "to": "888", "max_dev_diff": 0.5, "start_delay_diff_s": 0.0}], "worst_max_dev_diff": 0.5, "worst_start_delay_diff_s": 0.0, "median_max_dev_diff": 0.5, "median_start_delay_diff_s": 0.0}"#,
    )
    .unwrap();
    assert_eq!(
        (old.diverged, old.transitions[0].diverged.clone()),
        (0, None)
    );
}

#[test]
fn the_fidelity_comparison_finds_no_difference_between_equal_settings() {
    use dahm::twin::experiments::compare_fidelity;
    let r = TwinSettings::default();
    let c = compare_fidelity(
        inputs(),
        r,
        r,
        2,
        1,
        dahm::shard::Shard::WHOLE,
        &dahm::planner::experiments::Silent,
    )
    .unwrap();
    assert_eq!(c.transitions.len(), 5);
    assert_eq!(c.worst_max_dev_diff, 0.0);
    assert_eq!(c.worst_start_delay_diff_s, 0.0);
    // And finds the difference of rapier at 8 x 1 (the settings of every result before
    // the reduced engine was the default) on 888 -> 111, the friction-bound start.
    let f = compare_fidelity(
        inputs(),
        TwinSettings::rapier(8, 1),
        r,
        0,
        1,
        dahm::shard::Shard::WHOLE,
        &dahm::planner::experiments::Silent,
    )
    .unwrap();
    assert!(
        f.transitions[1].start_delay_diff_s > 0.005,
        "{}",
        f.markdown()
    );
}

#[test]
fn the_batched_chamber_step_gives_the_bits_of_the_single_steps() {
    use dahm::twin::pneumatic::CylinderState;
    use rand::{Rng, SeedableRng};
    let p = params();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for case in 0..2000 {
        let flow = FlowSettings {
            cap_out_m3_per_s_pa: rng.random_range(1e-10..3e-9),
            rod_out_m3_per_s_pa: rng.random_range(1e-10..3e-9),
        };
        let valve = if rng.random_bool(0.5) {
            ValveState::Extend
        } else {
            ValveState::Retract
        };
        let mut a = CylinderState::at_rest(&p, valve);
        a.p_cap_pa = rng.random_range(0.5e5..7.5e5);
        a.p_rod_pa = rng.random_range(0.5e5..7.5e5);
        // Some cases switch the valve within the step.
        let t0 = rng.random_range(0.0..1.0);
        if case % 3 == 0 {
            a.pending = Some((
                if valve == ValveState::Extend {
                    ValveState::Retract
                } else {
                    ValveState::Extend
                },
                t0 + rng.random_range(0.0..0.001),
            ));
        }
        let mut b = a;
        // Inside, at and beyond both stroke ends and both cushion zones.
        let x = rng.random_range(-0.005..p.stroke_m + 0.005);
        let v = rng.random_range(-0.3..0.3);
        let (dt, n) = (1e-3, 20);
        for s in 1..=n {
            a.step(
                &p,
                &flow,
                x,
                v,
                dt / n as f64,
                t0 + dt * s as f64 / n as f64,
            );
        }
        b.step_substeps(&p, &flow, x, v, dt, n, t0);
        assert_eq!(
            (
                a.p_cap_pa.to_bits(),
                a.p_rod_pa.to_bits(),
                a.valve,
                a.pending
            ),
            (
                b.p_cap_pa.to_bits(),
                b.p_rod_pa.to_bits(),
                b.valve,
                b.pending
            ),
            "case {case}: x {x} v {v}"
        );
    }
}

/// A rod resting on its retracted end cap with the rod chamber at supply (the pressure
/// pressing it onto the cap) and a load pulling it out along +x.
fn end_cap_rig(load_factor: f64, steps: usize) -> (Vec<(f64, f64)>, f64) {
    use dahm::twin::CylinderRig;
    use dahm::twin::pneumatic::CylinderState;
    let p = params();
    let chambers = CylinderState::at_rest(&p, ValveState::Retract);
    let press_n = -chambers.pressure_force_n(&p);
    let (_, static_n) = p.seal_friction_n(chambers.p_cap_pa, chambers.p_rod_pa);
    let mut rig = CylinderRig::new(p, chambers, 0.071, 0.0, &rapier());
    let hold_n = press_n + static_n;
    rig.load_n = load_factor * hold_n;
    let series = (0..steps)
        .map(|_| {
            rig.step();
            rig.state()
        })
        .collect();
    (series, hold_n)
}

#[test]
fn a_piston_on_its_end_cap_stays_there_until_the_load_beats_pressure_and_friction() {
    // 6 bar on the annulus less the atmosphere on the cap and rod, 158 N onto the cap,
    // plus the seal's breakaway at those pressures, 10.4 N.
    let (_, hold_n) = end_cap_rig(0.0, 1);
    assert!((168.0..169.5).contains(&hold_n), "{hold_n} N");
    // Pressed, unloaded, and pulled at 0.9 x the hold: the rod stays on the cap, within
    // a micrometre (applying the pressure as a force made it dig F h^2 / m = 35 µm into
    // the cap every solver substep).
    for factor in [0.0, 0.9] {
        let (series, _) = end_cap_rig(factor, 500);
        let worst = series.iter().map(|(x, _)| x.abs()).fold(0.0, f64::max);
        assert!(worst < 1e-6, "load {factor} x hold: {worst} m from the cap");
    }
    // Pulled at 1.1 x the hold it leaves the cap within 20 ms.
    let (series, _) = end_cap_rig(1.1, 20);
    let (x, v) = series[series.len() - 1];
    assert!(x > 1e-5 && v > 0.0, "at 1.1 x hold: x {x} m, v {v} m/s");
}

#[test]
fn pistons_pressed_on_their_caps_leave_the_settled_rapier_arm_where_kinematics_puts_it() {
    // 551, the worst of every 16th code before: at rest every piston is pressed on one of
    // its caps by its chamber pressures. With the pressure applied as a force for the stroke limit to cancel, the solver's
    // single Gauss-Seidel pass per substep left the cap reaction's residual in the
    // neighbouring joints: 0.41 mm here (0.21 mm on average over every 16th code). With
    // the caps carrying the force: 0.10 mm.
    let mut t = twin_on(&rapier(), "551");
    let f = settle(&mut t, &"551".parse().unwrap(), 0.5).unwrap();
    assert!(f.frame_error_m < 0.15e-3, "{f:?}");
}

#[test]
fn the_reduced_engine_settles_where_kinematics_puts_it_with_exact_closures() {
    let model = inputs().model(&TwinSettings::default()).unwrap();
    for index in (0..512usize).step_by(16) {
        let code: Code = (0..3)
            .map(|k| char::from(b'1' + ((index >> (3 * (2 - k))) & 7) as u8))
            .collect::<String>()
            .parse()
            .unwrap();
        let mut t = Twin::new(model.clone(), &code).unwrap();
        let f = settle(&mut t, &code, 0.5).unwrap();
        // The rapier engine at 8 x 1 sat up to 0.19 mm off here; lengths as coordinates and
        // pistons held on their caps leave nothing to sag.
        assert!(f.frame_error_m < 1e-6, "{code}: {f:?}");
        assert!(f.closure_drift_m < 1e-9, "{code}: {f:?}");
    }
}

#[test]
fn the_rapier_engine_keeps_the_paper_observations_on_333_to_666() {
    let run = transition_on(&rapier(), "333", "666", 2.5);
    assert_paper_observations(&run);
    // Within a few points and milliseconds of the default engine, the converged model.
    let reference = transition("333", "666", 2.5);
    for (a, b) in run.cylinders.iter().zip(&reference.cylinders) {
        assert!((a.max_dev - b.max_dev).abs() < 0.02, "{a:?} vs {b:?}");
        let (sa, sb) = (a.start_delay_s.unwrap(), b.start_delay_s.unwrap());
        assert!((sa - sb).abs() < 0.02, "{a:?} vs {b:?}");
    }
}

#[test]
fn a_wall_above_the_arm_stops_the_reduced_engine_where_the_rapier_engine_meets_it() {
    // 111 -> 888 extends every leg; a wall 30 mm above the top plate's frame at 111 stops
    // the arm on the way (unhindered it rises about 0.15 m). The reduced engine must hold
    // the plate at the wall, not inside it, and meet the wall when the reference does;
    // both report the contact from then on. (What follows is not compared: pressed
    // against the wall by the nine pistons, the straight arm is an unstable equilibrium;
    // the reference's soft contacts let it creep and buckle sideways, while the exact
    // and symmetric reduced run stays straight.)
    let top_z = |t: &Twin| t.module_frames()[2].translation.z;
    let start = top_z(&twin("111"));
    let wall_z = start + 0.03;
    let wall = dahm::collision::ObstacleShape {
        pose: nalgebra::Isometry3::translation(0.0, 0.0, wall_z + 0.05),
        half_extents_m: nalgebra::Vector3::new(0.5, 0.5, 0.05),
    };
    let run = |settings: &TwinSettings, obstacles: &[dahm::collision::ObstacleShape]| {
        let mut t = twin_on(settings, "111");
        t.add_obstacles(obstacles);
        assert_eq!(t.has_obstacles(), !obstacles.is_empty());
        t.command(&"888".parse().unwrap());
        let (mut deepest, mut first) = (0.0_f64, None);
        for k in 1..=1500_usize {
            t.step().unwrap();
            let c = t.obstacle_contacts();
            deepest = deepest.max(c.max_penetration_m);
            if c.points > 0 && first.is_none() {
                first = Some(k);
            }
        }
        (top_z(&t), deepest, first)
    };
    let reduced = TwinSettings::default();
    let (fast_z, fast_depth, fast_first) = run(&reduced, std::slice::from_ref(&wall));
    let (_, _, ref_first) = run(&rapier(), std::slice::from_ref(&wall));
    let (free_z, _, free_first) = run(&reduced, &[]);
    assert!(
        free_z > wall_z + 0.1 && free_first.is_none(),
        "unhindered: {free_z} m"
    );
    assert!(fast_depth < 1e-4, "{fast_depth} m inside the wall");
    assert!(
        fast_z < wall_z && fast_z > wall_z - 0.01,
        "plate frame at {fast_z} m, wall at {wall_z} m"
    );
    let (f, r) = (fast_first.unwrap(), ref_first.unwrap());
    eprintln!(
        "first contact: reduced {f} ms, rapier {r} ms; reduced plate at {fast_z} m, {fast_depth} m deep"
    );
    assert!(f.abs_diff(r) <= 5, "first contact at {f} ms, rapier {r} ms");
}

#[test]
fn the_reduced_engine_stays_within_its_strokes_under_a_thousand_random_commands() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut t = twin("111");
    let stroke = t.model().params().stroke_m;
    let (mut drift, mut past_end) = (0.0_f64, 0.0_f64);
    for _ in 0..1000 {
        let code = Code::from_states((0..3).map(|_| rng.random_range(0..8u8)).collect()).unwrap();
        t.command(&code);
        for _ in 0..100 {
            t.step().unwrap();
        }
        drift = drift.max(t.closure_drift_m());
        for (i, spec) in t.model().cylinders().iter().enumerate() {
            let r = t.cylinder_length(i);
            assert!(r.length_m.is_finite() && r.rate_m_per_s.is_finite());
            let x = r.length_m - spec.retracted_m;
            past_end = past_end.max(-x).max(x - stroke);
        }
    }
    assert!(drift < 1e-9, "closure drift {drift} m");
    // The stroke ends are impulses that never let a piston pass, to the impulse solve's
    // tolerance (0.16 nm seen).
    assert!(past_end < 1e-9, "{past_end} m past an end");
}

/// The reduced engine integrates the reference's model without the solver's error: on
/// 111 -> 888, 888 -> 111 and 333 -> 666 it gives what the rapier world gives once it is
/// converged, in double precision (128 substeps per 1 ms of 16 Gauss-Seidel passes each;
/// rapier3d's f32 world stops converging near 64 substeps, where a substep's motion of a
/// starting piston falls below the last place of its position). The reference's own
/// 8 x 1 is not converged, and the check tells: 888 -> 111 starts there tens of
/// milliseconds early. Runs only in a build with `--features f64-physics` (`.ci/run`
/// runs it).
#[cfg(feature = "f64-physics")]
#[test]
fn the_reduced_engine_is_what_the_double_precision_rapier_model_converges_to() {
    use dahm::twin::experiments::compare_fidelity;
    let converged = TwinSettings::rapier(128, 16);
    let named = |candidate| {
        compare_fidelity(
            inputs(),
            candidate,
            converged,
            0,
            1,
            dahm::shard::Shard::WHOLE,
            &dahm::progress::Silent,
        )
        .unwrap()
    };
    let fast = named(TwinSettings::default());
    assert_eq!(fast.transitions.len(), 3);
    for t in &fast.transitions {
        assert!(
            t.max_dev_diff < 0.005 && t.start_delay_diff_s < 0.0025,
            "{} -> {}: {:.2} points, {:.1} ms from the converged rapier run",
            t.from,
            t.to,
            t.max_dev_diff * 100.0,
            t.start_delay_diff_s * 1e3
        );
    }
    let reference = named(TwinSettings::rapier(8, 1));
    assert!(
        reference.transitions[1].start_delay_diff_s > 0.01,
        "888 -> 111 at 8 substeps: {:.1} ms",
        reference.transitions[1].start_delay_diff_s * 1e3
    );
}

/// The campaign's families with `runs` transitions each (generated arms of 1, 6 and 20
/// modules for `duration_s`), drawn with `seed`.
fn campaign(
    runs: usize,
    duration_s: f64,
    seed: u64,
) -> Vec<dahm::twin::experiments::FamilyOutcome> {
    let i = inputs();
    dahm::twin::experiments::robustness_campaign(
        (i.urdf(), &i.pneumatics().cylinder, i.flows()),
        &i.pneumatics().default_flow,
        &[1, 6, 20],
        runs,
        duration_s,
        seed,
        &dahm::progress::Silent,
    )
    .unwrap()
}

#[test]
fn the_reduced_engine_fails_on_no_run_where_the_rapier_engine_succeeds() {
    // A sample of the campaign (docs/twin-fidelity.md has the full one): the prototype
    // with and without random boxes (slabs around the base among them) and arms scaled
    // from the prototype with legs from 0.05 to 2 m.
    let rows = campaign(3, 0.3, 7);
    assert_eq!(rows.len(), 5);
    for r in &rows {
        assert_eq!(r.runs, 3);
        assert_eq!(r.reduced_only_failed, 0, "{r:?}");
    }
}

/// The whole campaign (`DAHM_CAMPAIGN_RUNS` transitions per family, default 200):
/// `cargo test --release --test integration -- --ignored robustness_campaign --nocapture`.
#[test]
#[ignore = "minutes: run by hand for docs/twin-fidelity.md"]
fn robustness_campaign() {
    let runs = std::env::var("DAHM_CAMPAIGN_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(200);
    let rows = campaign(runs, 1.0, 1);
    println!("{}", dahm::twin::experiments::robustness_markdown(&rows));
    for r in &rows {
        for e in &r.examples {
            println!("  {}: {e}", r.family);
        }
    }
    for r in &rows {
        assert_eq!(r.reduced_only_failed, 0, "{r:?}");
    }
}

/// A plan of the prototype (888 -> 444 through 3 precision frames, obstacle-free) written
/// by `dahm plan --json` into `dir`.
fn prototype_plan(dir: &std::path::Path) -> std::path::PathBuf {
    let out = crate::cli::dahm_ok(&[
        "plan",
        "--model",
        "models/prototype.urdf",
        "--start",
        "888",
        "--target",
        "444",
        "--obstacles",
        "none",
        "--precision-frames",
        "3",
        "--json",
        "--no-record",
    ]);
    let path = dir.join("plan.json");
    std::fs::write(&path, &out.stdout).unwrap();
    path
}

#[test]
fn a_plan_executed_in_the_twin_is_measured_against_the_constant_speed_motion() {
    let dir = std::env::temp_dir().join(format!("dahm_execute_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plan = prototype_plan(&dir);
    let plan_text = plan.to_str().unwrap();
    let out = crate::cli::dahm_ok(&[
        "twin",
        "execute",
        "--plan",
        plan_text,
        "--json",
        "--no-record",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let e = &v["execution"];
    let changes = e["changes"].as_u64().unwrap() as f64;
    assert!(changes >= 2.0, "{e}");
    // Commanded every 1.5 s (stroke time 1 s + settle 0.5 s); the constant-speed
    // assumption takes one stroke time per change.
    assert!(
        (e["duration_s"].as_f64().unwrap() - 1.5 * changes).abs() < 1e-6,
        "{e}"
    );
    assert!((e["constant_speed_duration_s"].as_f64().unwrap() - changes).abs() < 1e-9);
    // The prototype holds itself and arrives within the settle time: error I is the
    // plan's; on the way the cylinders' late starts put the frames centimetres off the
    // constant-speed motion at the same time, and less off its path.
    let cs = e["errors_constant_speed"]["error1"]["distance"]
        .as_f64()
        .unwrap();
    let twin = e["errors_twin"]["error1"]["distance"].as_f64().unwrap();
    assert!((cs - twin).abs() < 5e-4, "error I {twin} against {cs}");
    let at_time = e["max_deviation_at_time_m"].as_f64().unwrap();
    let from_path = e["max_deviation_from_path_m"].as_f64().unwrap();
    assert!((0.01..0.2).contains(&at_time), "{at_time} m");
    assert!(
        from_path > 1e-3 && from_path <= at_time,
        "{from_path} m against {at_time} m"
    );
    assert_eq!(e["collides_under_dynamics"], false);
    assert_eq!(v["settings"]["engine"], "reduced");

    // A box on the tip's last configuration: the executed motion runs into it.
    let boxes = dir.join("box.toml");
    std::fs::write(
        &boxes,
        "[[box]]\ncentre_m = [0.49, 0.0, 0.81]\nhalf_extents_m = [0.03, 0.03, 0.03]\n",
    )
    .unwrap();
    let out = crate::cli::dahm_ok(&[
        "twin",
        "execute",
        "--plan",
        plan_text,
        "--obstacles",
        boxes.to_str().unwrap(),
        "--json",
        "--no-record",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let e = &v["execution"];
    assert_eq!(e["collides_under_dynamics"], true, "{e}");
    let first = e["first_collision"]["time_s"].as_f64().unwrap();
    assert!(
        first > 0.1 && first < e["duration_s"].as_f64().unwrap(),
        "{e}"
    );
    assert!(e["max_penetration_m"].as_f64().unwrap() > 0.01, "{e}");

    // A plan file without its precision frames is refused, naming the field.
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&plan).unwrap()).unwrap();
    json.as_object_mut().unwrap().remove("precision_frames");
    let old = dir.join("old.json");
    std::fs::write(&old, json.to_string()).unwrap();
    let out = crate::cli::dahm(&[
        "twin",
        "execute",
        "--plan",
        old.to_str().unwrap(),
        "--no-record",
    ]);
    crate::cli::assert_bad_input(
        &out,
        "no precision frames",
        &["old.json", "precision_frames"],
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_plan_scheduled_by_the_twin_carries_its_valve_offsets_and_executes_with_them() {
    let dir = std::env::temp_dir().join(format!("dahm_schedule_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plan = prototype_plan(&dir);
    let scheduled = dir.join("scheduled.json");
    let cache = dir.join("cache");
    let schedule = |extra: &[&str]| {
        let mut args = vec![
            "twin",
            "schedule",
            "--plan",
            plan.to_str().unwrap(),
            "-o",
            scheduled.to_str().unwrap(),
            "--max-evaluations",
            "40",
        ];
        args.extend(extra);
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_dahm"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env("DAHM_CACHE_DIR", &cache)
            .args(&args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let first = schedule(&[]);
    let original: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&plan).unwrap()).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&scheduled).unwrap()).unwrap();
    // The plan as it was, its own provenance kept, and one offset per cylinder for every
    // change of every sub-problem, in whole ms within the search's bounds.
    assert_eq!(v["sequence"], original["sequence"]);
    for (field, was) in original.as_object().unwrap() {
        assert_eq!(&v[field], was, "{field}");
    }
    assert_eq!(v["provenance"], original["provenance"]);
    assert_eq!(
        v["valve_schedules"]["provenance"]["command"],
        "twin schedule"
    );
    let subs = original["sub_problems"].as_array().unwrap();
    let offsets = v["valve_offsets_ms"].as_array().unwrap();
    assert_eq!(offsets.len(), subs.len());
    let mut changes = 0;
    for (o, sub) in offsets.iter().zip(subs) {
        let o = o.as_array().unwrap();
        assert_eq!(o.len(), sub["commanded"].as_array().unwrap().len());
        for change in o {
            let c: Vec<f64> = change
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            assert_eq!(c.len(), 9);
            assert!(
                c.iter()
                    .all(|&x| (0.0..=400.0).contains(&x) && x.fract() == 0.0),
                "{c:?}"
            );
            assert!(c.contains(&0.0));
            changes += 1;
        }
    }
    assert!(changes >= 2);
    assert!(
        first.contains(&format!("{changes} changes scheduled (0 from the cache)")),
        "{first}"
    );
    // The second time every schedule comes from the cache, and the file is the same.
    let again = schedule(&[]);
    assert!(
        again.contains(&format!("({changes} from the cache)")),
        "{again}"
    );
    let v2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&scheduled).unwrap()).unwrap();
    assert_eq!(v2["valve_offsets_ms"], v["valve_offsets_ms"]);
    assert!(schedule(&["--no-cache"]).contains("(0 from the cache)"));

    // Executed with its schedules, the plan runs its valves at the offsets it carries.
    let run = |schedule: &str| -> serde_json::Value {
        let out = crate::cli::dahm_ok(&[
            "twin",
            "execute",
            "--plan",
            scheduled.to_str().unwrap(),
            "--schedule",
            schedule,
            "--json",
            "--no-record",
        ]);
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let (none, twin) = (run("none"), run("twin"));
    assert_eq!(none["valve_offsets_ms"], serde_json::Value::Null);
    assert_eq!(twin["valve_offsets_ms"], v["valve_offsets_ms"]);
    assert_eq!(twin["schedule"], "twin");
    // The valves switch later, so the executed motion differs, but the plan still ends
    // where it did (the prototype arrives within the settle time either way).
    let e1 = |v: &serde_json::Value| {
        v["execution"]["errors_twin"]["error1"]["distance"]
            .as_f64()
            .unwrap()
    };
    assert!(
        (e1(&none) - e1(&twin)).abs() < 5e-4,
        "{} vs {}",
        e1(&none),
        e1(&twin)
    );
    assert_ne!(
        none["execution"]["max_deviation_at_time_s"],
        twin["execution"]["max_deviation_at_time_s"]
    );

    // A schedule of the wrong shape, or a negative offset, is refused naming the entry.
    for (bad, needle) in [
        (serde_json::json!([]), "valve_offsets_ms"),
        (serde_json::json!([[[0.0]]]), "valve_offsets_ms"),
    ] {
        let mut w = v.clone();
        w["valve_offsets_ms"] = bad;
        let f = dir.join("bad.json");
        std::fs::write(&f, w.to_string()).unwrap();
        let out = crate::cli::dahm(&[
            "twin",
            "execute",
            "--plan",
            f.to_str().unwrap(),
            "--no-record",
        ]);
        crate::cli::assert_bad_input(&out, "bad schedule", &["bad.json", needle]);
    }
    let mut w = v.clone();
    w["valve_offsets_ms"][0][0][4] = serde_json::json!(-3.0);
    let f = dir.join("negative.json");
    std::fs::write(&f, w.to_string()).unwrap();
    let out = crate::cli::dahm(&[
        "twin",
        "execute",
        "--plan",
        f.to_str().unwrap(),
        "--no-record",
    ]);
    crate::cli::assert_bad_input(
        &out,
        "negative offset",
        &["negative.json", "valve_offsets_ms[0][0][4]", "0 to 5000 ms"],
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_plan_braked_by_the_twin_carries_its_brake_windows_and_executes_with_them() {
    let dir = std::env::temp_dir().join(format!("dahm_brake_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plan = prototype_plan(&dir);
    let braked = dir.join("braked.json");
    let cache = dir.join("cache");
    let search = || {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_dahm"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env("DAHM_CACHE_DIR", &cache)
            .args([
                "twin",
                "schedule",
                "--plan",
                plan.to_str().unwrap(),
                "-o",
                braked.to_str().unwrap(),
                "--brake",
            ])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let first = search();
    let original: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&plan).unwrap()).unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&braked).unwrap()).unwrap();
    assert_eq!(v["sequence"], original["sequence"]);
    for (field, was) in original.as_object().unwrap() {
        assert_eq!(&v[field], was, "{field}");
    }
    assert_eq!(v["valve_brakes"]["provenance"]["command"], "twin schedule");
    // One entry per cylinder for every change of every sub-problem: null, or a window of
    // whole ms that closes after it opens and within the 8 s of a search's runs.
    let subs = original["sub_problems"].as_array().unwrap();
    let brakes = v["valve_brakes_ms"].as_array().unwrap();
    assert_eq!(brakes.len(), subs.len());
    let mut changes = 0;
    for (b, sub) in brakes.iter().zip(subs) {
        let b = b.as_array().unwrap();
        assert_eq!(b.len(), sub["commanded"].as_array().unwrap().len());
        for change in b {
            let c = change.as_array().unwrap();
            assert_eq!(c.len(), 9);
            for w in c {
                if let Some(w) = w.as_array() {
                    let (on, off) = (w[0].as_f64().unwrap(), w[1].as_f64().unwrap());
                    assert!(0.0 <= on && on < off && off <= 8000.0, "{w:?}");
                    assert_eq!((on.fract(), off.fract()), (0.0, 0.0));
                } else {
                    assert!(w.is_null(), "{w}");
                }
            }
            changes += 1;
        }
    }
    assert!(changes >= 2);
    assert!(
        first.contains(&format!("{changes} changes searched (0 from the cache)")),
        "{first}"
    );
    let again = search();
    assert!(
        again.contains(&format!("({changes} from the cache)")),
        "{again}"
    );
    let v2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&braked).unwrap()).unwrap();
    assert_eq!(v2["valve_brakes_ms"], v["valve_brakes_ms"]);

    // Executed with --schedule brake, the plan runs the windows it carries.
    let out = crate::cli::dahm_ok(&[
        "twin",
        "execute",
        "--plan",
        braked.to_str().unwrap(),
        "--schedule",
        "brake",
        "--on-arrival",
        "--json",
        "--no-record",
    ]);
    let run: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(run["schedule"], "brake");
    assert_eq!(run["valve_brakes_ms"], v["valve_brakes_ms"]);
    assert_eq!(run["valve_offsets_ms"], serde_json::Value::Null);

    // A window that closes before it opens, or of the wrong shape, is refused naming the
    // entry.
    for (bad, needle) in [
        (serde_json::json!([[[5.0, 3.0]]]), "valve_brakes_ms"),
        (serde_json::json!("soon"), "valve_brakes_ms"),
    ] {
        let mut w = v.clone();
        w["valve_brakes_ms"] = bad;
        let f = dir.join("bad.json");
        std::fs::write(&f, w.to_string()).unwrap();
        let out = crate::cli::dahm(&[
            "twin",
            "execute",
            "--plan",
            f.to_str().unwrap(),
            "--no-record",
        ]);
        crate::cli::assert_bad_input(&out, "bad brakes", &["bad.json", needle]);
    }
    let mut w = v.clone();
    w["valve_brakes_ms"][0][0][2] = serde_json::json!([400.0, 100.0]);
    let f = dir.join("backwards.json");
    std::fs::write(&f, w.to_string()).unwrap();
    let out = crate::cli::dahm(&[
        "twin",
        "execute",
        "--plan",
        f.to_str().unwrap(),
        "--no-record",
    ]);
    crate::cli::assert_bad_input(
        &out,
        "backwards window",
        &["backwards.json", "valve_brakes_ms[0][0][2]", "on < off"],
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// No change a bench dynamics record refused is in the plan it kept.
fn assert_no_refused_change_kept(r: &serde_json::Value) {
    let seq: Vec<&str> = r["sequence"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    for c in r["refused_changes"].as_array().unwrap() {
        let (a, b) = (c[0].as_str().unwrap(), c[1].as_str().unwrap());
        assert!(
            !seq.windows(2).any(|w| w[0] == a && w[1] == b),
            "{a} -> {b} in {seq:?}"
        );
    }
}

#[test]
fn repairs_refuse_the_change_that_collided_and_plan_again() {
    let dir = std::env::temp_dir().join(format!("dahm_repairs_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("repairs.json");
    crate::cli::dahm_ok(&[
        "bench",
        "dynamics",
        "--problems",
        "2",
        "--gravity-m-per-s2",
        "0",
        "--repairs",
        "2",
        "--json",
        json.to_str().unwrap(),
    ]);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let records = v["records"].as_array().unwrap();
    assert_eq!(records.len(), 12);
    let mut repaired = 0;
    for r in records {
        let repairs = r["repairs"].as_u64().unwrap() as usize;
        let refused = r["refused_changes"].as_array().unwrap();
        assert_eq!(refused.len(), repairs, "{r}");
        assert!(repairs <= 2);
        // Under the budget the loop stops only when the executed plan is free.
        if repairs < 2 {
            assert_eq!(r["collides_under_dynamics"], false, "{r}");
        }
        assert_no_refused_change_kept(r);
        // Obstacle-free problems have nothing to collide with.
        if r["case"] == "3d_free" {
            assert_eq!(repairs, 0);
        }
        repaired += usize::from(repairs > 0);
    }
    // The crosses' first RFC problems collide when executed as first planned (seed 1).
    assert!(repaired >= 1, "{v}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn valve_schedules_change_how_a_study_executes_its_plans_not_what_it_plans() {
    let dir = std::env::temp_dir().join(format!("dahm_scheduled_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |schedule: &str| -> serde_json::Value {
        let json = dir.join(format!("{schedule}.json"));
        crate::cli::dahm_ok(&[
            "bench",
            "dynamics",
            "--problems",
            "1",
            "--gravity-m-per-s2",
            "0",
            "--schedule",
            schedule,
            "--no-cache",
            "--json",
            json.to_str().unwrap(),
        ]);
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
    };
    let (none, twin) = (run("none"), run("twin"));
    assert_eq!(none["valve_timing"], "none");
    assert!(
        twin["valve_timing"]
            .as_str()
            .unwrap()
            .starts_with("twin (each change's valve schedule, at most 2 runs"),
        "{}",
        twin["valve_timing"]
    );
    let (a, b) = (
        none["records"].as_array().unwrap(),
        twin["records"].as_array().unwrap(),
    );
    assert_eq!(a.len(), 6);
    assert_eq!(a.len(), b.len());
    let mut differ = 0;
    for (x, y) in a.iter().zip(b) {
        // The same plans (the constant-speed checker does not see valves)...
        assert_eq!(
            x["sequence"], y["sequence"],
            "{} {}",
            x["case"], x["method"]
        );
        assert_eq!(x["error1_constant_speed"], y["error1_constant_speed"]);
        // ...executed with the valves switched apart.
        differ += usize::from(x["error1_twin"] != y["error1_twin"]);
    }
    assert_eq!(differ, a.len(), "every scheduled execution ends elsewhere");
    // The scattered boxes are the study's, drawn from its seed: the same in both runs.
    assert_eq!(none["scattered"].as_array().unwrap().len(), 100);
    assert_eq!(none["scattered"], twin["scattered"]);
    assert_eq!(none["scatter"]["seed"], 1);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn table1_under_dynamics_executes_every_plan_the_same_on_one_thread_and_in_shards() {
    let dir = std::env::temp_dir().join(format!("dahm_dynamics_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let read = |name: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join(name)).unwrap()).unwrap()
    };
    let bench = ["bench", "dynamics", "--problems", "2"];
    crate::cli::dahm_ok(
        &[
            &bench[..],
            &[
                "--threads",
                "1",
                "--json",
                &path("whole.json"),
                "--plot",
                &path("d.svg"),
            ],
        ]
        .concat(),
    );
    assert!(
        std::fs::read_to_string(dir.join("d.svg"))
            .unwrap()
            .starts_with("<svg")
    );
    let whole = read("whole.json");
    let records = whole["records"].as_array().unwrap();
    // Two problems per case (crosses, free, scattered boxes), planned by RFC and GA,
    // each executed.
    assert_eq!(records.len(), 12);
    for r in records {
        for field in [
            "collides_under_dynamics",
            "error1_twin",
            "error2_twin",
            "max_deviation_at_time_m",
        ] {
            assert!(!r[field].is_null(), "{field} in {r}");
        }
        // Under gravity the pneumatic arm cannot hold its configurations (models/README.md):
        // the executed end frames miss by far more than the plans' own errors.
        let (cs, twin) = (
            r["error1_constant_speed"].as_f64().unwrap(),
            r["error1_twin"].as_f64().unwrap(),
        );
        assert!(twin > cs + 0.1, "error I {twin} m against {cs} m");
    }
    assert_eq!(whole["settings"]["engine"], "reduced");
    // In two shards on two threads, merged: the same but for the planning times.
    for k in 0..2 {
        crate::cli::dahm_ok(
            &[
                &bench[..],
                &[
                    "--shard",
                    &format!("{k}/2"),
                    "--json",
                    &path(&format!("p{k}.json")),
                ],
            ]
            .concat(),
        );
    }
    crate::cli::dahm_ok(&[
        "merge",
        &path("p1.json"),
        &path("p0.json"),
        "--json",
        &path("merged.json"),
    ]);
    let strip = |mut v: serde_json::Value| {
        v.as_object_mut().unwrap().remove("provenance");
        for r in v["records"].as_array_mut().unwrap() {
            r.as_object_mut().unwrap().remove("planning_seconds");
        }
        v
    };
    assert_eq!(strip(read("merged.json")), strip(whole));
    // A part given twice is refused, naming it.
    let out = crate::cli::dahm(&[
        "merge",
        &path("p0.json"),
        &path("p0.json"),
        "--json",
        &path("m.json"),
    ]);
    crate::cli::assert_bad_input(&out, "duplicate part", &["p0.json"]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sweeps_of_a_twenty_module_arm_stay_within_bounded_memory() {
    // 8^20 codes are never enumerated: twin static (with and without --all) samples 4096
    // of them (and says so), bench twin samples its static codes, calibrate runs its two
    // transitions; all stay far below 2 GB. Peak resident memory from /usr/bin/time
    // (skipped where it is missing).
    if !std::path::Path::new("/usr/bin/time").exists() {
        eprintln!("skipped: no /usr/bin/time");
        return;
    }
    let dir = std::env::temp_dir().join(format!("dahm_bounded_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let calibration = dir.join("cal.toml");
    let runs: [&[&str]; 4] = [
        &[
            "twin",
            "static",
            "--model",
            "models/rps20_pneumatic.urdf",
            "--settle-s",
            "0.01",
        ],
        &[
            "twin",
            "static",
            "--all",
            "--model",
            "models/rps20_pneumatic.urdf",
            "--settle-s",
            "0.01",
        ],
        &[
            "bench",
            "twin",
            "--model",
            "models/rps20_pneumatic.urdf",
            "--compare",
            "0",
            "--repeats",
            "1",
            "--static-codes",
            "2",
        ],
        &[
            "twin",
            "calibrate",
            "--model",
            "models/rps20_pneumatic.urdf",
            "--iterations",
            "1",
            "--output",
            calibration.to_str().unwrap(),
        ],
    ];
    for args in runs {
        let out = std::process::Command::new("/usr/bin/time")
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args(["-f", "peak %M KB"])
            .arg(env!("CARGO_BIN_EXE_dahm"))
            .args(args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{args:?}: {stderr}");
        let kb: u64 = stderr
            .lines()
            .find_map(|l| l.strip_prefix("peak ")?.strip_suffix(" KB")?.parse().ok())
            .unwrap();
        assert!(kb < 2 << 20, "{args:?}: peak {kb} KB");
        let stdout = String::from_utf8_lossy(&out.stdout);
        if args[1] == "static" {
            assert!(stdout.contains("4096 codes drawn at random"), "{stdout}");
        }
        if args[0] == "bench" {
            assert!(stdout.contains("2 codes drawn at random"), "{stdout}");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn long_pneumatic_arms_are_sampled_and_say_so_never_zero_codes() {
    // 8^22, 8^32 and 8^200 codes overflow a u64 (the last even a u128): twin static and
    // bench twin sample them, say so, and report figures over the codes they settled.
    let dir = std::env::temp_dir().join(format!("dahm_long_arms_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let pneumatics = crate::repo("models/rps20_pneumatic.pneumatics.toml");
    for n in [22usize, 32, 200] {
        let urdf = dir.join(format!("rps{n}_pneumatic.urdf"));
        let n_text = n.to_string();
        let mut args = vec!["model", "generate", "rps", "--modules", &n_text];
        args.extend(crate::models::PNEUMATIC_MODULE);
        args.extend(["-o", urdf.to_str().unwrap()]);
        crate::cli::dahm_ok(&args);
        let json = dir.join(format!("static{n}.json"));
        let out = crate::cli::dahm_ok(&[
            "twin",
            "static",
            "--model",
            urdf.to_str().unwrap(),
            "--pneumatics",
            pneumatics.to_str().unwrap(),
            "--settle-s",
            "0.002",
            "--json",
            json.to_str().unwrap(),
        ]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            stdout.contains("4096 codes drawn at random"),
            "{n}: {stdout}"
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(v["codes"], 4096, "{n}");
        assert_eq!(v["settled"].as_array().unwrap().len(), 4096, "{n}");
        // Every settled code is one of this arm's.
        assert!(
            v["settled"]
                .as_array()
                .unwrap()
                .iter()
                .all(|s| s["code"].as_str().unwrap().len() == n),
            "{n}"
        );
        if n == 22 {
            let out = crate::cli::dahm_ok(&[
                "bench",
                "twin",
                "--model",
                urdf.to_str().unwrap(),
                "--pneumatics",
                pneumatics.to_str().unwrap(),
                "--compare",
                "0",
                "--repeats",
                "1",
                "--static-codes",
                "1",
            ]);
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert!(
                stdout.contains("1 codes drawn at random (seed 1) of the 8^22"),
                "{stdout}"
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_dynamic_checker_judges_a_change_by_the_twins_own_motion() {
    use dahm::collision::{
        CheckMode, ExactChecker, GridChecker, ObstacleBox, ObstacleField, ValidityChecker, Verdict,
        obstacles,
    };
    use dahm::twin::checker::{Judgement, Settling, TwinChecker};
    use dahm::twin::contacts::ContactScene;
    use std::sync::Arc;
    let model = inputs().model(&TwinSettings::default()).unwrap();
    let dahm::model::Arm::Spatial(chain) = inputs().arm() else {
        panic!("the prototype is spatial")
    };
    let stroke_time = inputs().stroke_time_s();
    let code = |s: &str| -> Code { s.parse().unwrap() };
    let (a, b) = (code("333"), code("666"));

    // No obstacles: the change is judged by its settling alone.
    let none =
        GridChecker::for_field(chain, &ObstacleField::None, CheckMode::Certified, None).unwrap();
    let settling = Settling {
        timeout_s: 5.0 * stroke_time,
        tolerance: 0.02,
    };
    let checker = TwinChecker::new(&none, Arc::clone(&model), None, 0.005, settling);
    let c = checker.check_change(&a, &b);
    assert_eq!((c.verdict, c.judgement), (Verdict::Free, Judgement::Free));
    // It settled after its 0.25 s hold, before the timeout.
    assert!(c.time_s > 0.35 && c.time_s < 5.0 * stroke_time, "{c:?}");
    // Cached: the same verdict, no second run; a change to itself is never run.
    assert_eq!(checker.check_change(&a, &b), c);
    assert_eq!(checker.check_motion(&a, &a), Verdict::Free);
    let stats = checker.stats();
    assert_eq!((stats.runs, stats.cache_hits), (1, 1));
    assert!((stats.simulated_s - c.time_s).abs() < 1e-6);
    assert_eq!(checker.name(), "dynamic");

    // With a valve timing the change is run as scheduled: every valve switched 0.3 s
    // after the command (the arm standing at rest until then) settles it 0.3 s later; a
    // change whose timing cannot be found is refused as failed.
    use dahm::twin::replay::ValveTimes;
    let late = |_: &Code, _: &Code| -> Result<ValveTimes, dahm::twin::TwinError> {
        Ok(ValveTimes {
            offsets_s: Some(vec![0.3; model.cylinders().len()]),
            brakes_s: None,
        })
    };
    let scheduled =
        TwinChecker::new(&none, Arc::clone(&model), None, 0.005, settling).with_valve_timing(&late);
    let s = scheduled.check_change(&a, &b);
    assert_eq!(s.judgement, Judgement::Free);
    assert!(
        (s.time_s - c.time_s - 0.3).abs() < 0.01,
        "settled {} s with every valve 0.3 s late, {} s without",
        s.time_s,
        c.time_s
    );
    let unknown = |_: &Code, _: &Code| -> Result<ValveTimes, dahm::twin::TwinError> {
        Err(dahm::twin::TwinError::NoCylinders)
    };
    let failing = TwinChecker::new(&none, Arc::clone(&model), None, 0.005, settling)
        .with_valve_timing(&unknown);
    let f = failing.check_change(&a, &b);
    assert_eq!(
        (f.verdict, f.judgement),
        (Verdict::Collision { first_module: 0 }, Judgement::Failed)
    );

    // A timeout shorter than the motion refuses it, blaming the lowest module with a
    // commanded cylinder still away from its end: module 0 for 333 -> 666, module 2 when
    // only the last module changes.
    let hurried = TwinChecker::new(
        &none,
        Arc::clone(&model),
        None,
        0.005,
        Settling {
            timeout_s: 0.05,
            ..settling
        },
    );
    let h = hurried.check_change(&a, &b);
    assert_eq!(
        (h.verdict, h.judgement),
        (
            Verdict::Collision { first_module: 0 },
            Judgement::NotSettled
        )
    );
    assert!((h.time_s - 0.05).abs() < 1.5e-3, "{h:?}");
    let top = hurried.check_change(&a, &code("336"));
    assert_eq!(top.verdict, Verdict::Collision { first_module: 2 });

    // A box on the tip of 666: the constant-speed checker refuses the change first and
    // the twin is not run.
    let tip = chain.tip(&b).translation.vector;
    let on_tip = ObstacleField::Boxes {
        boxes: vec![ObstacleBox {
            centre_m: [tip.x, tip.y, tip.z],
            half_extents_m: [0.01; 3],
            rpy_rad: [0.0; 3],
        }],
    };
    let grid = GridChecker::for_field(chain, &on_tip, CheckMode::Certified, None).unwrap();
    let scene = Arc::new(ContactScene::new(
        &model,
        &obstacles::shapes(&on_tip, &grid.grid),
    ));
    let refusing = TwinChecker::new(&grid, Arc::clone(&model), Some(scene), 0.005, settling);
    let r = refusing.check_change(&a, &b);
    assert_eq!(r.judgement, Judgement::ConstantSpeed);
    assert!(r.verdict.is_collision());
    assert_eq!(refusing.stats().runs, 0);

    // A box beside the arm that the constant-speed motion clears: with a margin wider
    // than the arm's distance to it at the start the twin refuses the change at its first
    // step, naming a contact within the margin; with a 1 mm margin it passes.
    // 333 -> 666 swings the arm from -y to +y (the tips at (0.24, -0.42) and (-0.25,
    // 0.43) m); boxes beside the start tip, across the swing, 0.15 to 0.31 m from it.
    let start_tip = chain.tip(&a).translation.vector;
    let across = nalgebra::Vector3::new(0.866, 0.5, 0.0);
    let beside = (0..=8)
        .map(|k| {
            let c = start_tip + (0.15 + 0.02 * k as f64) * across;
            ObstacleField::Boxes {
                boxes: vec![ObstacleBox {
                    centre_m: [c.x, c.y, c.z],
                    half_extents_m: [0.01, 0.01, 0.01],
                    rpy_rad: [0.0; 3],
                }],
            }
        })
        .find_map(|field| {
            let grid = GridChecker::for_field(chain, &field, CheckMode::Certified, None).ok()?;
            let shapes = obstacles::shapes(&field, &grid.grid);
            let exact = ExactChecker::new(chain, &shapes).ok()?;
            let (d, _) = exact.distances_at(&a, &b, 0.0, false).ok()?;
            let start = d.iter().copied().fold(f64::INFINITY, f64::min);
            (exact.check_motion(&a, &b) == Verdict::Free && start < 0.1)
                .then_some((grid, shapes, exact, start))
        })
        .expect("a box beside the arm within 0.1 m of it");
    let (_, shapes, exact, start) = beside;
    let scene = Arc::new(ContactScene::new(&model, &shapes));
    let wide = TwinChecker::new(
        &exact,
        Arc::clone(&model),
        Some(Arc::clone(&scene)),
        start + 0.02,
        settling,
    );
    let w = wide.check_change(&a, &b);
    assert_eq!(w.judgement, Judgement::Contact, "{w:?} (start {start} m)");
    assert!(w.verdict.is_collision());
    assert!(w.clearance_m < start + 0.02 && w.time_s < 0.01, "{w:?}");
    let narrow = TwinChecker::new(&exact, Arc::clone(&model), Some(scene), 0.001, settling);
    assert_eq!(narrow.check_change(&a, &b).judgement, Judgement::Free);

    // Planning through the seam: an RFC plan with the dynamic checker on the prototype
    // has only changes the twin passed.
    let opts = dahm::planner::ValidOptions::default();
    let problem = dahm::planner::Problem {
        start: code("333"),
        target: chain.tip(&code("656")),
    };
    let p = dahm::planner::plan(
        chain,
        &narrow,
        &problem,
        &opts,
        dahm::planner::Method::Rfc,
        1,
    );
    assert!(p.sequence.len() >= 2, "{:?}", p.sequence);
    for w in p.sequence.windows(2) {
        assert!(!narrow.check_motion(&w[0], &w[1]).is_collision(), "{w:?}");
    }
}

#[test]
fn the_dynamic_checker_refuses_what_it_cannot_judge() {
    let bad = |args: &[&str], what: &str, needles: &[&str]| {
        crate::cli::assert_bad_input(&crate::cli::dahm(args), what, needles);
    };
    // Only bench dynamics has a twin to judge changes with.
    bad(
        &[
            "plan",
            "--model",
            "models/rps20.urdf",
            "--target",
            "44444444444444444444",
            "--collision",
            "dynamic",
        ],
        "plan --collision dynamic",
        &["--collision dynamic", "bench dynamics"],
    );
    let dynamics = [
        "bench",
        "dynamics",
        "--problems",
        "1",
        "--collision",
        "dynamic",
    ];
    bad(
        &[&dynamics[..], &["--dynamic-margin-m", "0.5"]].concat(),
        "margin",
        &["--dynamic-margin-m", "0 to 0.1 m", "0.5"],
    );
    bad(
        &[&dynamics[..], &["--dynamic-rounds", "5000"]].concat(),
        "rounds",
        &["--dynamic-rounds", "5000"],
    );
    bad(
        &[&dynamics[..], &["--arrival-tolerance", "0"]].concat(),
        "tolerance",
        &["--arrival-tolerance", "above 0 and at most 0.5"],
    );
    bad(
        &[&dynamics[..], &["--arrival-timeout-s", "NaN"]].concat(),
        "timeout",
        &["--arrival-timeout-s"],
    );
    // The valve schedules and the dynamics weight refuse what they cannot use.
    let study = ["bench", "dynamics", "--problems", "1"];
    bad(
        &[
            &study[..],
            &["--schedule", "twin", "--schedule-evaluations", "1"],
        ]
        .concat(),
        "one schedule run",
        &["--schedule-evaluations", "1"],
    );
    for w in ["0", "-1", "NaN", "2000"] {
        bad(
            &[&study[..], &["--dynamics-weight", w]].concat(),
            "weight",
            &["--dynamics-weight", "above 0 and at most 1000"],
        );
    }
    bad(
        &[
            &study[..],
            &["--dynamics-weight", "1", "--dynamics-cost", "timing"],
        ]
        .concat(),
        "timing cost without a model",
        &["--dynamics-cost timing", "--timing"],
    );
    bad(
        &[&study[..], &["--dynamics-via", "2"]].concat(),
        "vias without a weight",
        &["--dynamics-via", "only with --dynamics-weight"],
    );
    bad(
        &[
            &study[..],
            &["--dynamics-weight", "1", "--dynamics-via", "5"],
        ]
        .concat(),
        "five via levels",
        &["--dynamics-via", "0..=4", "5"],
    );
    bad(
        &[&study[..], &["--timing", "models/prototype.urdf"]].concat(),
        "timing model without a weight",
        &["--timing", "--dynamics-weight"],
    );
    bad(
        &[
            &study[..],
            &[
                "--dynamics-weight",
                "1",
                "--dynamics-cost",
                "timing",
                "--timing",
                "models/prototype.urdf",
            ],
        ]
        .concat(),
        "a URDF for a timing model",
        &["models/prototype.urdf", "expected a timing model"],
    );
    bad(
        &["bench", "dynamics", "--replot", "no/such/study.json"],
        "replot",
        &["no/such/study.json", "cannot read"],
    );
    bad(
        &["bench", "dynamics", "--replot", "models/prototype.urdf"],
        "replot of a URDF",
        &["models/prototype.urdf", "expected a bench dynamics study"],
    );
    bad(
        &[&dynamics[..], &["--schedule", "track", "--track-s", "20"]].concat(),
        "a reference longer than the dynamic checker's timeout",
        &["--arrival-timeout-s", "--track-s (20 s)", "15"],
    );
    bad(
        &[
            "bench",
            "dynamics",
            "--problems",
            "1",
            "--schedule",
            "track",
        ],
        "track at a period",
        &["--schedule track", "--on-arrival"],
    );
}

#[test]
fn plans_the_dynamic_checker_calls_collision_free_do_not_collide_when_executed() {
    let dir = std::env::temp_dir().join(format!("dahm_dynamic_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("dynamic.json");
    let out = crate::cli::dahm_ok(&[
        "bench",
        "dynamics",
        "--problems",
        "1",
        "--gravity-m-per-s2",
        "0",
        "--collision",
        "dynamic",
        "--dynamic-rounds",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(
        v["commanding"]
            .as_str()
            .unwrap()
            .starts_with("on arrival (every cylinder within 0.2 % of stroke"),
        "{}",
        v["commanding"]
    );
    let records = v["records"].as_array().unwrap();
    // One problem per case (crosses, free, scattered boxes), RFC and GA, each with both
    // checkers.
    assert_eq!(records.len(), 12);
    let of = |case: &str, checker: &str| -> Vec<&serde_json::Value> {
        records
            .iter()
            .filter(|r| r["case"] == case && r["checker"] == checker)
            .collect()
    };
    for case in ["3d_crosses", "3d_free", "3d_scatter"] {
        assert_eq!(of(case, "constant_speed").len(), 2);
        assert_eq!(of(case, "dynamic").len(), 2);
    }
    for r in records {
        let called = r["called_collision_free"].as_bool().unwrap();
        let rounds = r["dynamic_rounds"].as_u64().unwrap();
        if r["checker"] == "dynamic" {
            // What the dynamic checker calls collision-free holds when executed.
            if called {
                assert_eq!(r["collides_under_dynamics"], false, "{r}");
            }
            assert!(rounds <= 1, "{r}");
            assert!(r["verification_seconds"].as_f64().unwrap() > 0.0, "{r}");
            assert_no_refused_change_kept(r);
        } else {
            assert_eq!(rounds, 0);
            assert_eq!(r["verification_seconds"], 0.0);
            assert_eq!(
                r["called_collision_free"],
                r["collision_free_constant_speed"]
            );
        }
    }
    // Problem 0's RFC plan among the crosses, called collision-free under constant speed,
    // collides when the cylinders execute it (seed 1): the case the checker is for.
    let rfc = of("3d_crosses", "constant_speed")
        .into_iter()
        .find(|r| r["method"] == "rfc")
        .unwrap();
    assert_eq!(
        (
            rfc["called_collision_free"].as_bool(),
            rfc["collides_under_dynamics"].as_bool()
        ),
        (Some(true), Some(true)),
        "{rfc}"
    );
    // --replot prints the run's table again.
    let replot = crate::cli::dahm_ok(&["bench", "dynamics", "--replot", json.to_str().unwrap()]);
    let table = |o: &std::process::Output| -> Vec<String> {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter(|l| l.starts_with('|'))
            .map(str::to_owned)
            .collect()
    };
    assert_eq!(table(&replot), table(&out));
    assert!(table(&out).iter().any(|l| l.contains("| dynamic |")));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_changes_deviation_from_its_constant_speed_path_is_measured_on_the_twin_and_predicted() {
    use dahm::planner::motion::ChangeCost;
    use dahm::twin::deviation::{DeviationPredictor, TwinDeviation};
    use dahm::twin::replay::Settling;
    use std::sync::Arc;
    let model = inputs().model(&TwinSettings::default()).unwrap();
    let stroke_time = inputs().stroke_time_s();
    let code = |s: &str| -> Code { s.parse().unwrap() };
    let settling = Settling {
        timeout_s: 5.0 * stroke_time,
        tolerance: 0.02,
    };
    let measured = TwinDeviation::new(Arc::clone(&model), settling);
    // One cylinder moving: its module's frame runs along the constant-speed path whatever
    // the timing; only the held cylinders' give moves it off. Three cylinders of each
    // module moving at their own pace (333 -> 666) leave the path far more.
    let one = measured.measure_m(&code("888"), &code("887")).unwrap();
    let many = measured.measure_m(&code("333"), &code("666")).unwrap();
    // (Measured: 12 um and 34 mm.)
    assert!(one < 1e-4, "one cylinder {one} m");
    assert!(many > 0.02, "333 -> 666 {many} m");
    // A change to itself is never run; a change is run once.
    assert_eq!(measured.cost_m(&code("333"), &code("333")), 0.0);
    assert_eq!(measured.cost_m(&code("333"), &code("666")), many);
    assert_eq!(measured.runs(), 2);

    // The timing model's prediction: on the path exactly for one cylinder (only the
    // polyline's chords part them), off it for 333 -> 666.
    let fit = dahm::twin::timing::fit(
        &model,
        stroke_time,
        dahm::twin::timing::TimingSets {
            fit: 40,
            calibrate: 10,
            test: 10,
        },
        1,
        &|| {},
    )
    .unwrap();
    let predicted = DeviationPredictor::new(Arc::clone(&model), fit.model);
    let p_one = predicted.predict_m(&code("888"), &code("887")).unwrap();
    let p_many = predicted.predict_m(&code("333"), &code("666")).unwrap();
    // On the prototype the model is close to the twin (measured: 30 mm against 34 mm).
    assert!(p_one < 1e-4, "{p_one} m");
    assert!(
        (p_many - many).abs() < 0.3 * many,
        "predicted {p_many} m, the twin {many} m"
    );
}

/// What leaves the constant-speed path on the counterbalanced 20-module arm is the arm
/// above a moving module carried past it when that module's cylinder stops on its end:
/// one cylinder of module 1 commanded from the upright arm moves the tip 641 mm off its
/// path, the same cylinder of module 15 48 mm, and module 5 tilting against module 6
/// (the arm above them only shifted) 52 mm; an axial stroke of module 1 (no tilt) leaves
/// it by under a millimetre.
#[test]
fn a_base_cylinder_alone_whips_the_long_arm_off_its_path() {
    let deviation = |to: &str| {
        let out = crate::cli::dahm_ok(&[
            "twin",
            "transition",
            "--model",
            "models/rps20_pneumatic.urdf",
            "--gravity-m-per-s2",
            "0",
            "--from",
            "88888888888888888888",
            "--to",
            to,
            "--duration-s",
            "5",
            "--no-record",
            "--json",
        ]);
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        (
            v["max_deviation_from_path_m"].as_f64().unwrap(),
            v["max_deviation_from_path_module"].as_u64().unwrap(),
        )
    };
    let (base, module) = deviation("78888888888888888888");
    assert!((0.60..0.68).contains(&base), "{base}");
    assert_eq!(module, 20, "the tip swings farthest");
    let (upper, _) = deviation("88888888888888788888");
    assert!((0.03..0.07).contains(&upper), "{upper}");
    let (against, _) = deviation("88884588888888888888");
    assert!(against < 0.1 * base, "{against} vs {base}");
    let (axial, _) = deviation("18888888888888888888");
    assert!(axial < 1e-3, "{axial}");
}

/// The displacement cost's gain is a least-squares fit through the origin: fitted on one
/// set of twin-measured changes, tested on another, and its cost is that gain times the
/// change's frame displacement, which the IK can carry.
#[test]
fn the_displacement_cost_is_its_fitted_gain_times_the_frame_displacement() {
    use dahm::planner::motion::ChangeCost;
    use dahm::planner::tbt::frame_displacement_m;
    use dahm::twin::deviation::{DisplacementCost, TwinDeviation};
    use dahm::twin::replay::{MOTION_THRESHOLD, Settling};
    let model = inputs().model(&TwinSettings::default()).unwrap();
    let twin = TwinDeviation::new(
        std::sync::Arc::clone(&model),
        Settling {
            timeout_s: 3.0,
            tolerance: MOTION_THRESHOLD,
        },
    );
    let cost = DisplacementCost::fit(&twin, 7, 12, 12).unwrap();
    let fit = cost.fit_report();
    assert_eq!((fit.fitted, fit.held_out, fit.seed), (12, 12, 7));
    assert_eq!(twin.runs(), 24, "every change measured once");
    assert!(fit.gain > 0.0 && fit.gain.is_finite(), "{fit:?}");
    assert!(fit.median_error_m <= fit.max_error_m, "{fit:?}");
    let (a, b): (Code, Code) = ("333".parse().unwrap(), "666".parse().unwrap());
    let expected = fit.gain * frame_displacement_m(model.chain(), &a, &b);
    assert_eq!(cost.cost_m(&a, &b), expected);
    assert!(expected > 0.0);
    assert_eq!(cost.displacement_gain(), Some(fit.gain));
    // Refitting from the same seed measures the same changes: the same gain.
    let again = DisplacementCost::fit(&twin, 7, 12, 12).unwrap();
    assert_eq!(again.fit_report(), fit);
}

/// The committed pneumatic 20-module arm, counterbalanced (gravity 0), at the default
/// settings.
fn counterbalanced_rps20() -> (TwinInputs, std::sync::Arc<dahm::twin::TwinModel>) {
    let path = crate::repo("models/rps20_pneumatic.urdf");
    let inputs = TwinInputs::load(
        dahm::model::load(&path).unwrap(),
        &path,
        None,
        None,
        MissingCalibration::Fail,
    )
    .unwrap();
    let settings = TwinSettings {
        gravity_m_per_s2: 0.0,
        ..TwinSettings::default()
    };
    let model = inputs.model(&settings).unwrap();
    (inputs, model)
}

/// The valves commanded back for a while before the cylinders' ends brake the change
/// with the cylinders' own air: one cylinder of module 1 from the upright arm leaves its
/// path by 641 mm unbraked and is still off its end 8 s later; braked from 2.4 s to 3.9 s
/// it leaves it by 34 mm and settles before 5 s. The search finds a window for module 10's
/// cylinder that cuts its 399 mm by more than 5 and settles.
#[test]
fn braking_a_change_with_its_own_valves_keeps_the_long_arm_on_its_path() {
    use dahm::twin::brake::{BrakeOptions, brake_search, brake_trial};
    let (inputs, model) = counterbalanced_rps20();
    let stroke_time = inputs.stroke_time_s();
    let upright: Code = "88888888888888888888".parse().unwrap();
    let base: Code = "78888888888888888888".parse().unwrap();
    let (unbraked, _) =
        brake_trial(&model, &upright, &base, stroke_time, 8.0, None, false).unwrap();
    assert!((0.60..0.68).contains(&unbraked.deviation_m), "{unbraked:?}");
    assert_eq!(unbraked.settled_after_s, None, "{unbraked:?}");
    let window = vec![Some((2.4, 3.9)); model.cylinders().len()];
    let (braked, _) = brake_trial(
        &model,
        &upright,
        &base,
        stroke_time,
        8.0,
        Some(&window),
        false,
    )
    .unwrap();
    assert!(braked.deviation_m < 0.05, "{braked:?}");
    let settled = braked.settled_after_s.expect("the braked change settles");
    assert!((3.9..5.5).contains(&settled), "{braked:?}");
    assert!(braked.final_tip_error_m < 0.005, "{braked:?}");

    let middle: Code = "88888888878888888888".parse().unwrap();
    let (_, unbraked_middle) =
        brake_trial(&model, &upright, &middle, stroke_time, 5.0, None, false).unwrap();
    let search = brake_search(
        &model,
        &upright,
        &middle,
        &unbraked_middle,
        &BrakeOptions::full(5.0),
        &dahm::progress::Silent,
    )
    .unwrap();
    let (none, best) = (&search.trials[0], &search.trials[search.best]);
    assert_eq!(none.placement, None);
    assert_eq!(search.trials.len(), 81);
    assert!(best.deviation_m < 0.2 * none.deviation_m, "{search:?}");
    assert!(best.settled_after_s.is_some(), "{search:?}");
}

/// A plan's brake windows act in its execution: the one-change plan that takes module 1's
/// cylinder in from the upright arm leaves the path by over 600 mm with its valves
/// switched once, and by under 100 mm braked as the search braked it (every valve back
/// from 2.29 s to 3.79 s); braked and commanded on arrival within 0.2 % of stroke, it
/// also ends within the allowable error of its frame.
/// The search's per-valve placement puts each window on its own cylinder's arrival.
#[test]
fn a_plan_executed_with_brake_windows_stays_near_its_path() {
    use dahm::planner::metrics::ErrorSampling;
    use dahm::twin::execution::{Commanding, PlannedMotion, execute_plan};
    let (inputs, model) = counterbalanced_rps20();
    let upright: Code = "88888888888888888888".parse().unwrap();
    let base: Code = "78888888888888888888".parse().unwrap();
    let chain = model.chain();
    let frames = [chain.tip(&upright), chain.tip(&base)];
    let commanded = vec![vec![base.clone()]];
    let n = model.cylinders().len();
    let windows = vec![vec![vec![Some((2.29, 3.79)); n]]];
    // On arrival within 0.2 % of stroke (2 % leaves the 20-module tip some 20 mm off).
    let commanding = Commanding::Arrival {
        stroke_time_s: inputs.stroke_time_s(),
        timeout_s: 15.0,
        tolerance: 0.002,
    };
    let run = |brakes: Option<&[Vec<dahm::twin::brake::BrakeWindows>]>| {
        let mut twin = Twin::new(std::sync::Arc::clone(&model), &upright).unwrap();
        let plan = PlannedMotion {
            start: &upright,
            commanded: &commanded,
            precision_frames: &frames,
            w_rot_m_per_rad: 0.1,
            sampling: ErrorSampling::default(),
            valve_offsets_s: None,
            valve_brakes_s: brakes,
            valve_tracking: None,
        };
        execute_plan(&mut twin, &plan, commanding, None, &mut NoSink).unwrap()
    };
    let (plain, braked) = (run(None), run(Some(&windows)));
    assert!(plain.max_deviation_from_path_m > 0.6, "{plain:?}");
    assert!(braked.max_deviation_from_path_m < 0.1, "{braked:?}");
    assert!(braked.max_precision_error_twin < 0.005, "{braked:?}");
    // Braked, the change ends later than the stroke time but within the timeout.
    assert!((3.8..15.0).contains(&braked.duration_s), "{braked:?}");

    // Aligned windows: each moving cylinder's from its own arrival's fraction; a held
    // cylinder is never braked.
    use dahm::twin::brake::{BrakeOptions, brake_search, brake_trial};
    let both: Code = "78888888888888888887".parse().unwrap();
    let (_, unbraked) = brake_trial(
        &model,
        &upright,
        &both,
        inputs.stroke_time_s(),
        6.0,
        None,
        false,
    )
    .unwrap();
    let options = BrakeOptions {
        onsets: vec![0.8],
        lengths_s: vec![0.5],
        common: false,
        aligned: true,
        duration_s: 6.0,
    };
    let search = brake_search(
        &model,
        &upright,
        &both,
        &unbraked,
        &options,
        &dahm::progress::Silent,
    )
    .unwrap();
    assert_eq!(search.trials.len(), 2);
    let w = &search.trials[1].windows_s;
    assert_eq!(w.len(), n);
    let arrivals: Vec<(usize, f64)> = unbraked
        .cylinders
        .iter()
        .enumerate()
        .filter(|(_, c)| c.moves)
        .map(|(i, c)| (i, c.arrival_s.unwrap()))
        .collect();
    assert_eq!(arrivals.len(), 2);
    for (i, window) in w.iter().enumerate() {
        match arrivals.iter().find(|(k, _)| *k == i) {
            Some(&(_, arrival)) => {
                let (on, off) = window.expect("a moving cylinder's window");
                assert!((on - 0.8 * arrival).abs() < 1e-9, "{on} vs {arrival}");
                assert!((off - on - 0.5).abs() < 1e-9);
            }
            None => assert_eq!(*window, None, "cylinder {i}"),
        }
    }
}

/// Valves that track the path keep a many-module change on it: the 13-module change of a
/// crosses plan leaves its constant-speed path by over 500 mm with its valves switched
/// once, and by under 200 mm with every moving cylinder's valve tracking the 5 s
/// smoothstep (commanded on arrival within 0.2 % of stroke, it still ends within the
/// allowable error of its frame, after the reference and before the timeout).
#[test]
fn a_plan_executed_with_tracking_valves_stays_near_its_path() {
    use dahm::planner::metrics::ErrorSampling;
    use dahm::twin::execution::{Commanding, PlannedMotion, execute_plan};
    use dahm::twin::tracking::Tracking;
    let (inputs, model) = counterbalanced_rps20();
    let from: Code = "88888883337777384844".parse().unwrap();
    let to: Code = "88887373777888488488".parse().unwrap();
    let chain = model.chain();
    let frames = [chain.tip(&from), chain.tip(&to)];
    let commanded = vec![vec![to.clone()]];
    let commanding = Commanding::Arrival {
        stroke_time_s: inputs.stroke_time_s(),
        timeout_s: 15.0,
        tolerance: 0.002,
    };
    let run = |tracking: Option<Tracking>| {
        let mut twin = Twin::new(std::sync::Arc::clone(&model), &from).unwrap();
        let plan = PlannedMotion {
            start: &from,
            commanded: &commanded,
            precision_frames: &frames,
            w_rot_m_per_rad: 0.1,
            sampling: ErrorSampling::default(),
            valve_offsets_s: None,
            valve_brakes_s: None,
            valve_tracking: tracking,
        };
        execute_plan(&mut twin, &plan, commanding, None, &mut NoSink).unwrap()
    };
    let (plain, tracked) = (run(None), run(Some(Tracking::DEFAULT)));
    assert!(plain.max_deviation_from_path_m > 0.5, "{plain:?}");
    assert_eq!(plain.valve_switches, 0);
    assert!(tracked.max_deviation_from_path_m < 0.2, "{tracked:?}");
    assert!(tracked.max_precision_error_twin < 0.005, "{tracked:?}");
    assert!((5.0..15.0).contains(&tracked.duration_s), "{tracked:?}");
    // Dozens of cylinders, each switched back and forth along the way.
    assert!(tracked.valve_switches > 100, "{tracked:?}");
    assert!(tracked.valve_tracking.as_deref().unwrap().contains("5 s"));
}

/// `--schedule track` on the CLI: the law in the report and JSON, and its refusals.
#[test]
fn twin_execute_tracks_with_its_valves_on_arrival_only() {
    let dir = std::env::temp_dir().join(format!("dahm_track_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plan = prototype_plan(&dir);
    let plan = plan.to_str().unwrap();
    let base = ["twin", "execute", "--plan", plan, "--no-record"];
    fn with<'a>(base: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
        [base, extra].concat()
    }
    let out = crate::cli::dahm_ok(&with(
        &base,
        &[
            "--schedule",
            "track",
            "--on-arrival",
            "--track-s",
            "2",
            "--json",
        ],
    ));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let e = &v["execution"];
    assert!(
        e["valve_tracking"].as_str().unwrap().contains("over 2 s"),
        "{e}"
    );
    assert!(e["valve_switches"].as_u64().unwrap() > 0, "{e}");
    // Each of the 2 changes lasts its reference at least.
    assert!(e["duration_s"].as_f64().unwrap() > 4.0, "{e}");
    assert!(
        e["commanding"].as_str().unwrap().contains("at most 7 s"),
        "{e}"
    );
    for (extra, needles) in [
        (
            &["--schedule", "track"][..],
            &["--schedule track", "--on-arrival"][..],
        ),
        (
            &[
                "--schedule",
                "track",
                "--on-arrival",
                "--arrival-timeout-s",
                "4",
            ],
            &["--arrival-timeout-s", "--track-s", "4"],
        ),
        (&["--track-s", "3"], &["--track-s", "--schedule track"]),
        (
            &["--schedule", "track", "--on-arrival", "--track-s", "nan"],
            &["--track-s", "NaN"],
        ),
    ] {
        crate::cli::assert_bad_input(
            &crate::cli::dahm(&with(&base, extra)),
            &extra.join(" "),
            needles,
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
