//! Recordings read back through rerun's chunk store: entity paths, sample counts on the
//! timelines and values (the plan's last module frame equals forward kinematics).

use std::collections::BTreeMap;

use dahm::kinematics::Code;

/// Per entity path: Transform3D translations as `(time on the timeline, value)`.
type Translations = BTreeMap<String, Vec<(i64, [f32; 3])>>;

/// Entity paths of a recording and its Transform3D translations on `timeline`.
fn read_translations(
    path: &std::path::Path,
    timeline: &'static str,
) -> (Vec<String>, Translations) {
    let file = std::fs::File::open(path).unwrap();
    let stores = rerun::ChunkStore::from_rrd_reader(
        &rerun::ChunkStoreConfig::default(),
        &mut std::io::BufReader::new(file),
    )
    .unwrap();
    let mut entities = Vec::new();
    let mut out: Translations = BTreeMap::new();
    let translation = rerun::Transform3D::descriptor_translation().component;
    for store in stores.values() {
        for e in store.all_entities() {
            entities.push(e.to_string());
        }
        for chunk in store.iter_physical_chunks() {
            let entity = chunk.entity_path().to_string();
            let Some(times) = chunk.timelines().get(&timeline.into()) else {
                continue;
            };
            let times: Vec<i64> = times.times_raw().to_vec();
            for (t, batch) in times
                .iter()
                .zip(chunk.iter_component::<rerun::components::Translation3D>(translation))
            {
                if let Some(v) = batch.first() {
                    out.entry(entity.clone()).or_default().push((*t, v.0.0));
                }
            }
        }
    }
    entities.sort();
    (entities, out)
}

#[test]
fn plan_recording_has_the_documented_entities_and_fk_values() {
    let dir = std::env::temp_dir().join(format!("dahm-rrd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("plan.rrd");
    let target = "88888888888888884444";
    let out = crate::cli::dahm_ok(&[
        "plan",
        "--model",
        "models/vgt20.urdf",
        "--target",
        target,
        "--json",
        "--save",
        rrd.to_str().unwrap(),
    ]);
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "the temporary file was renamed: {left:?}");
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let sequence: Vec<String> = plan["sequence"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap().to_owned())
        .collect();
    let (entities, sim) = read_translations(&rrd, "sim_time");
    for e in [
        "/world/obstacles",
        "/world/case_space",
        "/world/grid/occupied",
        "/world/arm/body",
        "/world/arm/frames/m20",
        "/world/plan/trajectory",
        "/world/plan/traced",
        "/world/plan/swept",
        "/plan/config",
        "/plan/summary",
    ] {
        assert!(
            entities.iter().any(|x| x == e),
            "missing {e} in {entities:?}"
        );
    }
    // Replay at 100 Hz: one second per change, 100 samples each plus the final pose.
    let changes = sequence.len() - 1;
    let rows = &sim["/world/arm/frames/m20"];
    assert_eq!(rows.len(), 100 * changes + 1);
    let duration_s = rows.iter().map(|r| r.0).max().unwrap() as f64 * 1e-9;
    assert!((duration_s - changes as f64).abs() < 1e-9);
    // The last logged end frame is FK of the last commanded configuration.
    let model = dahm::model::load(&crate::repo("models/vgt20.urdf")).unwrap();
    let last: Code = sequence.last().unwrap().parse().unwrap();
    let fk = model.arm.frames_iso3(&last)[19].translation.vector;
    let (_, logged) = rows.iter().max_by_key(|r| r.0).unwrap();
    for k in 0..3 {
        assert!(
            (logged[k] as f64 - fk[k]).abs() < 1e-6,
            "axis {k}: {} vs {}",
            logged[k],
            fk[k]
        );
    }
    // The step timeline holds one pose per commanded configuration.
    let (_, steps) = read_translations(&rrd, "step");
    assert_eq!(steps["/world/arm/frames/m20"].len(), sequence.len());
}

#[test]
fn no_record_writes_nothing() {
    let dir = std::env::temp_dir().join(format!("dahm-norec-{}", std::process::id()));
    let out = crate::cli::dahm_ok(&[
        "plan",
        "--model",
        "models/vgt20.urdf",
        "--target",
        "88888888888888884444",
        "--no-record",
        "--obstacles",
        "none",
    ]);
    assert!(!String::from_utf8_lossy(&out.stderr).contains("recording:"));
    assert!(!dir.exists());
}

#[test]
fn twin_recording_has_100_hz_frames_and_the_final_lengths() {
    let dir = std::env::temp_dir().join(format!("dahm-twin-rrd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("twin.rrd");
    let out = crate::cli::dahm_ok(&[
        "twin",
        "transition",
        "--from",
        "333",
        "--to",
        "666",
        "--duration-s",
        "1.5",
        "--json",
        "--series",
        "--save",
        rrd.to_str().unwrap(),
    ]);
    let run: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let (entities, frames) = read_translations(&rrd, "twin_time");
    for e in [
        "/world/arm/frames/m3",
        "/world/arm/body",
        "/cylinders/m1/c2/length",
        "/cylinders/m1/c2/ideal",
        "/cylinders/m1/c2/p_cap_bar",
        "/cylinders/m3/c1/valve",
    ] {
        assert!(entities.iter().any(|x| x == e), "missing {e}");
    }
    // Module frames at >= 100 Hz over the run's 1.5 s.
    let rows = &frames["/world/arm/frames/m3"];
    assert!(rows.len() as f64 >= 100.0 * 1.5, "{} frames", rows.len());
    // The last logged length of cylinder m1/c2 is the twin's final length.
    let file = std::fs::File::open(&rrd).unwrap();
    let stores = rerun::ChunkStore::from_rrd_reader(
        &rerun::ChunkStoreConfig::default(),
        &mut std::io::BufReader::new(file),
    )
    .unwrap();
    let scalar = rerun::Scalars::descriptor_scalars().component;
    let mut samples: Vec<(i64, f64)> = Vec::new();
    for store in stores.values() {
        for chunk in store.iter_physical_chunks() {
            if chunk.entity_path().to_string() != "/cylinders/m1/c2/length" {
                continue;
            }
            let Some(times) = chunk.timelines().get(&"twin_time".into()) else {
                continue;
            };
            for (t, batch) in times
                .times_raw()
                .iter()
                .zip(chunk.iter_component::<rerun::components::Scalar>(scalar))
            {
                if let Some(v) = batch.first() {
                    samples.push((*t, v.0.0));
                }
            }
        }
    }
    let last_logged = samples.iter().max_by_key(|s| s.0).unwrap().1;
    let series = run["series"]["lengths_m"][1].as_array().unwrap();
    let final_len = series.last().unwrap().as_f64().unwrap();
    assert_eq!(
        last_logged.to_bits(),
        final_len.to_bits(),
        "{last_logged} vs {final_len}"
    );
    // The recording opens on its own layout: a blueprint with the 3D view, one plot per
    // cylinder (9) and the pressures.
    let views: std::collections::BTreeSet<String> = stores
        .iter()
        .filter(|(id, _)| id.is_blueprint())
        .flat_map(|(_, store)| {
            store
                .iter_physical_chunks()
                .map(|c| c.entity_path().to_string())
                .filter(|p| p.starts_with("/view/") && p.matches('/').count() == 2)
                .collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(views.len(), 11, "{views:?}");
}

#[test]
fn every_svg_the_project_writes_has_a_title_and_a_legend() {
    let dir = std::env::temp_dir().join(format!("dahm-svg-{}", std::process::id()));
    let demo = dir.join("demo");
    let out = crate::cli::dahm_ok(&["demo", "--out", demo.to_str().unwrap(), "--no-record"]);
    assert!(out.status.success());
    let fig = dir.join("fig");
    crate::cli::dahm_ok(&[
        "bench",
        "fig9",
        "--problems",
        "1",
        "--out",
        fig.to_str().unwrap(),
    ]);
    let trace = dir.join("trace.svg");
    crate::cli::dahm_ok(&[
        "twin",
        "trace",
        "--no-record",
        "--plot",
        trace.to_str().unwrap(),
    ]);
    let cases: [(std::path::PathBuf, &str, &[&str]); 4] = [
        (
            demo.join("plan_2d_crosses.svg"),
            "RFC, 20-module VGT among crosses",
            &[
                "obstacle cells (grid)",
                "desired straight trajectory",
                "end-frame path at constant speed",
                "target end-frame",
            ],
        ),
        (
            demo.join("twin_333_666.svg"),
            "Twin 333 -&gt; 666",
            &["constant speed", "twin"],
        ),
        (
            fig.join("fig9.svg"),
            "Fig. 9: error and time vs ramp",
            &["error I", "error II", "RFC"],
        ),
        (
            trace,
            "Traced line: errors I and II",
            &["constant speed", "twin"],
        ),
    ];
    for (path, title, legend) in cases {
        let svg = std::fs::read_to_string(&path).unwrap();
        // The text of every <text> element.
        let texts: Vec<&str> = svg
            .split("</text>")
            .filter_map(|chunk| chunk.rsplit_once('>').map(|(_, t)| t.trim()))
            .collect();
        assert!(
            texts.iter().any(|t| t.starts_with(title)),
            "{}: no title {title:?}",
            path.display()
        );
        for entry in legend {
            assert!(
                texts.contains(entry),
                "{}: no legend entry {entry:?}",
                path.display()
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn two_runs_writing_one_path_leave_a_complete_file() {
    let dir = std::env::temp_dir().join(format!("dahm-two-writers-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("gap.json");
    let spawn = || {
        std::process::Command::new(env!("CARGO_BIN_EXE_dahm"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args([
                "bench",
                "ik-gap",
                "--targets",
                "40",
                "--json",
                json.to_str().unwrap(),
            ])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap()
    };
    let (mut a, mut b) = (spawn(), spawn());
    assert!(a.wait().unwrap().success() && b.wait().unwrap().success());
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(rows.as_array().unwrap().len(), 6);
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .collect();
    assert_eq!(names, ["gap.json"], "no temporary file left");
    let _ = std::fs::remove_dir_all(&dir);
}
