//! The robustness campaign: the reduced engine must survive whatever the rapier engine
//! survives. Random transitions of the prototype, with and without a random box field
//! (boxes around the base plate among them), and of generated arms scaled from the
//! prototype (1, 6 and 20 modules, retracted legs from 0.05 to 2 m), each run in both
//! engines at their default settings.
//!
//! A run succeeds when it ends without an error, every reading is finite, every piston
//! stays within its stroke (1 % of the stroke slack: rapier's limits are soft) and every
//! closure within 1 mm. The campaign counts, per family, the runs each engine fails and
//! the runs the reduced engine fails while rapier succeeds: that count must be zero.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;

use crate::collision::ObstacleShape;
use crate::kinematics::{Code, RpsModule};
use crate::model::{CylinderSpec, Model, ModelSpec};
use crate::twin::pneumatic::{CylinderParams, FlowSettings};
use crate::twin::{Engine, Twin, TwinError, TwinModel, TwinSettings};

/// The prototype's retracted leg, m (`models/prototype.urdf`): generated arms are the
/// prototype scaled by `retracted / PROTOTYPE_RETRACTED_M`.
pub const PROTOTYPE_RETRACTED_M: f64 = 0.30;

/// The prototype's module scaled by `s` (lengths), with its cylinder: the URDF's model
/// and the pneumatic parameters scaled to match (bore, rod, stroke and cushion by `s`,
/// dead volumes and conductances by `s^3` so that the stroke time stays the same,
/// friction forces by `s^2` with the piston areas), and the uncalibrated meter-out
/// setting scaled likewise.
pub fn scaled_prototype(
    modules: usize,
    s: f64,
    params: &CylinderParams,
    default_flow: &FlowSettings,
) -> Result<(Model, CylinderParams, FlowSettings), String> {
    let spec = ModelSpec::Rps {
        name: format!("prototype_x{s:.3}_{modules}"),
        modules,
        module: RpsModule {
            base_radius_a_m: 0.10 * s,
            top_radius_b_m: 0.10 * s,
            leg_ends_m: [[0.30 * s, 0.38 * s]; 3],
            leg_radius_m: 0.012 * s,
            plate_thickness_m: 0.008 * s,
        },
        plate_margin_m: 0.025 * s,
        cylinder: Some(CylinderSpec {
            bore_m: 0.02 * s,
            rod_m: 0.008 * s,
            stroke_m: 0.08 * s,
        }),
    };
    let text = crate::model::urdf_text(&spec);
    let model = crate::model::urdf::parse(&text, std::path::Path::new("<scaled prototype>"))
        .map_err(|e| e.to_string())?;
    let (s2, s3) = (s * s, s * s * s);
    let p = CylinderParams {
        bore_m: 0.02 * s,
        rod_m: 0.008 * s,
        stroke_m: 0.08 * s,
        dead_volume_cap_m3: params.dead_volume_cap_m3 * s3,
        dead_volume_rod_m3: params.dead_volume_rod_m3 * s3,
        valve_conductance_m3_per_s_pa: params.valve_conductance_m3_per_s_pa * s3,
        coulomb_friction_n: params.coulomb_friction_n * s2,
        static_friction_n: params.static_friction_n * s2,
        coulomb_friction_n_per_pa: params.coulomb_friction_n_per_pa * s2,
        static_friction_n_per_pa: params.static_friction_n_per_pa * s2,
        viscous_friction_n_s_per_m: params.viscous_friction_n_s_per_m * s,
        stiction_speed_m_per_s: params.stiction_speed_m_per_s * s,
        cushion_length_m: params.cushion_length_m * s,
        cushion_conductance_m3_per_s_pa: params.cushion_conductance_m3_per_s_pa * s3,
        ..*params
    };
    let flow = FlowSettings {
        cap_out_m3_per_s_pa: default_flow.cap_out_m3_per_s_pa * s3,
        rod_out_m3_per_s_pa: default_flow.rod_out_m3_per_s_pa * s3,
    };
    Ok((model, p, flow))
}

/// One family of the campaign and how each engine fared on it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FamilyOutcome {
    pub family: String,
    pub runs: usize,
    pub reduced_failed: usize,
    pub rapier_failed: usize,
    /// Runs the reduced engine failed while rapier succeeded (must be 0).
    pub reduced_only_failed: usize,
    /// The first few failures of either engine: the run and why.
    pub examples: Vec<String>,
}

/// One run's verdict: `None` on success, else why it failed.
fn verdict(result: Result<Twin, TwinError>) -> Option<String> {
    let twin = match result {
        Ok(t) => t,
        Err(e) => return Some(e.to_string()),
    };
    let stroke = twin.model().params().stroke_m;
    for (i, c) in twin.model().cylinders().iter().enumerate() {
        let r = twin.cylinder_length(i);
        let x = r.length_m - c.retracted_m;
        if !(r.length_m.is_finite() && r.rate_m_per_s.is_finite()) {
            return Some(format!(
                "m{}c{}: reading not finite",
                c.module + 1,
                c.leg + 1
            ));
        }
        if x < -0.01 * stroke || x > 1.01 * stroke {
            return Some(format!(
                "m{}c{}: piston {:.1} % of the stroke outside its ends",
                c.module + 1,
                c.leg + 1,
                100.0 * (x.min(stroke - x).abs() / stroke)
            ));
        }
    }
    let drift = twin.closure_drift_m();
    (drift.is_nan() || drift > 1e-3).then(|| format!("closure drift {drift:.3e} m"))
}

/// Run `from -> to` for `duration_s` on `model` with `obstacles`: the final state.
fn run(
    model: &Arc<TwinModel>,
    from: &Code,
    to: &Code,
    obstacles: &[ObstacleShape],
    duration_s: f64,
) -> Result<Twin, TwinError> {
    let mut twin = Twin::new(Arc::clone(model), from)?;
    if !obstacles.is_empty() {
        twin.add_obstacles(obstacles);
    }
    twin.command(to);
    let steps = (duration_s / model.settings().dt_s).round() as usize;
    for _ in 0..steps {
        twin.step()?;
    }
    Ok(twin)
}

/// A random field of 1 to 4 boxes around the prototype's workspace; in a third of the
/// fields the first box is a slab around the base plate.
fn random_boxes(rng: &mut impl Rng, scale: f64) -> Vec<ObstacleShape> {
    let n = rng.random_range(1..=4);
    (0..n)
        .map(|k| {
            let (centre, half) = if k == 0 && rng.random_bool(1.0 / 3.0) {
                (
                    nalgebra::Vector3::new(0.0, 0.0, rng.random_range(-0.03..0.03)),
                    nalgebra::Vector3::new(0.3, 0.3, rng.random_range(0.005..0.04)),
                )
            } else {
                (
                    nalgebra::Vector3::new(
                        rng.random_range(-0.4..0.4),
                        rng.random_range(-0.4..0.4),
                        rng.random_range(0.0..1.3),
                    ),
                    nalgebra::Vector3::from_fn(|_, _| rng.random_range(0.02..0.2)),
                )
            };
            ObstacleShape {
                pose: nalgebra::Isometry3::translation(
                    centre.x * scale,
                    centre.y * scale,
                    centre.z * scale,
                ),
                half_extents_m: half * scale,
            }
        })
        .collect()
}

/// The arms and fields of the campaign: (family, model, obstacles per run) for `runs`
/// runs per family drawn with `seed`.
struct Family {
    name: String,
    models: Vec<(Model, CylinderParams, FlowSettings)>,
    boxes: bool,
}

/// Run the campaign: `runs` random transitions per family (the prototype, the prototype
/// among random boxes, and generated arms of `modules`), `duration_s` each for the
/// generated arms and 2.5 s for the prototype, both engines, on the current rayon pool
/// (the outcome does not depend on the thread count).
pub fn robustness_campaign(
    prototype: (&Model, &CylinderParams, &[FlowSettings]),
    default_flow: &FlowSettings,
    modules: &[usize],
    runs: usize,
    duration_s: f64,
    seed: u64,
    progress: &dyn crate::progress::Progress,
) -> Result<Vec<FamilyOutcome>, String> {
    let (proto, proto_params, proto_flows) = prototype;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut families = vec![
        Family {
            name: "prototype".into(),
            models: vec![],
            boxes: false,
        },
        Family {
            name: "prototype among random boxes".into(),
            models: vec![],
            boxes: true,
        },
    ];
    for &n in modules {
        let mut models = Vec::new();
        for _ in 0..runs {
            let retracted = rng.random_range(0.05_f64.ln()..2.0_f64.ln()).exp();
            models.push(scaled_prototype(
                n,
                retracted / PROTOTYPE_RETRACTED_M,
                proto_params,
                default_flow,
            )?);
        }
        families.push(Family {
            name: format!("generated, {n} module(s), legs 0.05..2 m"),
            models,
            boxes: false,
        });
    }
    let mut out = Vec::new();
    for family in &families {
        // Each run's arm, flows, start, target and obstacles, drawn in order.
        let mut cases = Vec::with_capacity(runs);
        for r in 0..runs {
            let (model, params, flows, scale, duration) = match family.models.get(r) {
                Some((m, p, f)) => {
                    let cylinders = 3 * m.arm.module_count();
                    let scale = p.stroke_m / 0.08;
                    (m.clone(), *p, vec![*f; cylinders], scale, duration_s)
                }
                None => (proto.clone(), *proto_params, proto_flows.to_vec(), 1.0, 2.5),
            };
            let n = model.arm.module_count();
            let mut draw = || Code::from_states((0..n).map(|_| rng.random_range(0..8u8)).collect());
            let (from, to) = loop {
                if let (Some(a), Some(b)) = (draw(), draw())
                    && a != b
                {
                    break (a, b);
                }
            };
            let obstacles = if family.boxes {
                random_boxes(&mut rng, scale)
            } else {
                Vec::new()
            };
            cases.push((model, params, flows, from, to, obstacles, duration));
        }
        let verdicts: Vec<(String, Option<String>, Option<String>)> = cases
            .par_iter()
            .map(|(model, params, flows, from, to, obstacles, duration)| {
                let on = |engine| {
                    let m = TwinModel::new(model, *params, flows, TwinSettings::of(engine))
                        .map(Arc::new);
                    verdict(m.and_then(|m| run(&m, from, to, obstacles, *duration)))
                };
                let label = format!("{} {from} -> {to}", model.robot.name);
                let v = (label, on(Engine::Reduced), on(Engine::Rapier));
                progress.tick();
                v
            })
            .collect();
        let mut o = FamilyOutcome {
            family: family.name.clone(),
            runs,
            reduced_failed: 0,
            rapier_failed: 0,
            reduced_only_failed: 0,
            examples: Vec::new(),
        };
        for (label, reduced, rapier) in verdicts {
            o.reduced_failed += usize::from(reduced.is_some());
            o.rapier_failed += usize::from(rapier.is_some());
            o.reduced_only_failed += usize::from(reduced.is_some() && rapier.is_none());
            for (engine, why) in [("reduced", reduced), ("rapier", rapier)] {
                if let Some(why) = why
                    && o.examples.len() < 6
                {
                    o.examples.push(format!("{label}: {engine}: {why}"));
                }
            }
        }
        out.push(o);
    }
    Ok(out)
}

/// The campaign as a Markdown table.
pub fn robustness_markdown(rows: &[FamilyOutcome]) -> String {
    crate::table::markdown_table(
        &[
            "family",
            "runs",
            "reduced failed",
            "rapier failed",
            "reduced failed where rapier succeeded",
        ],
        rows.iter().map(|r| {
            vec![
                r.family.clone(),
                r.runs.to_string(),
                r.reduced_failed.to_string(),
                r.rapier_failed.to_string(),
                r.reduced_only_failed.to_string(),
            ]
        }),
    )
}
