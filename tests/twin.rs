//! The twin against analytic limits.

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
    let v_mean = mid.iter().map(|s| s[2]).sum::<f64>() / mid.len() as f64;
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
    let mid: Vec<&[f64; 5]> = series
        .iter()
        .filter(|s| s[1] > 0.3 * p.stroke_m && s[1] < 0.7 * p.stroke_m)
        .collect();
    let v_slow = mid.iter().map(|s| s[2]).sum::<f64>() / mid.len() as f64;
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
fn stall_force_balances_the_load() {
    let p = params();
    let flow = FlowSettings {
        cap_out_m3_per_s_pa: 1e-9,
        rod_out_m3_per_s_pa: 1e-9,
    };
    let stall = p.stall_force_extend_n();
    assert!((stall - 6e5 * std::f64::consts::PI * 0.01 * 0.01).abs() < 1e-9);
    // A load above the stall force (plus static friction) never moves the piston.
    let heavy = PointMassRig {
        mass_kg: 5.0,
        load_n: stall + 1.5 * p.static_friction_n,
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
        load_n: 0.9 * stall - 2.0 * p.static_friction_n,
    };
    let s = simulate_point_mass(&p, &flow, &light, ValveState::Extend, 3.0, 1e-5);
    assert!((s.last().unwrap()[1] - p.stroke_m).abs() < 1e-9);
}
