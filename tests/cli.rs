//! The CLI contract: JSON shapes, exit code 2 and one-line errors for bad input.

use std::process::{Command, Output};

pub fn dahm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dahm"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .unwrap()
}

/// Run dahm and require success (stderr in the failure message).
pub fn dahm_ok(args: &[&str]) -> Output {
    let out = dahm(args);
    assert!(
        out.status.success(),
        "dahm {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Bad input: exit code 2, one line on stderr naming every needle, no panic.
pub fn assert_bad_input(out: &Output, what: &str, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{what}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{what}: {err}");
    for needle in needles {
        assert!(
            err.contains(needle),
            "{what}: {err} should contain {needle}"
        );
    }
    assert!(!err.contains("panicked"), "{what}: {err}");
}

#[test]
fn fk_json_gives_the_spec_tip() {
    let out = dahm_ok(&[
        "fk",
        "--model",
        "models/vgt20.urdf",
        "--config",
        "88888888888888888888",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["model"], "vgt20");
    assert_eq!(v["config"], "88888888888888888888");
    let frames = v["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 20);
    assert_eq!(frames[19]["module"], 20);
    let p: Vec<f64> = frames[19]["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!((p[0] + 0.5).abs() < 1e-9 && p[1].abs() < 1e-12 && (p[2] - 2f64.sqrt()).abs() < 1e-9);
    assert_eq!(frames[0]["rotation"].as_array().unwrap().len(), 3);
}

#[test]
fn bad_input_exits_2_with_one_line() {
    let cases: &[(&[&str], &str)] = &[
        (
            &["fk", "--model", "models/prototype.urdf", "--config", "339"],
            "'9'",
        ),
        (
            &["fk", "--model", "models/prototype.urdf", "--config", "3333"],
            "4 digits",
        ),
        (
            &["fk", "--model", "models/missing.urdf", "--config", "333"],
            "missing.urdf",
        ),
        (
            &["fk", "--model", "Cargo.toml", "--config", "333"],
            "Cargo.toml",
        ),
        (&["model", "generate", "vgt", "--modules", "0"], "--modules"),
        (
            &["model", "generate", "rps", "--retracted-m", "NaN"],
            "--retracted-m",
        ),
        (
            &["model", "generate", "rps", "--extended-m", "0.01"],
            "--extended-m",
        ),
    ];
    for (args, needle) in cases {
        assert_bad_input(&dahm(args), &format!("{args:?}"), &[needle]);
    }
    // A brake window: ON < OFF, finite, within the duration (2.5 stroke times by
    // default), and not beside the search of its own windows.
    let transition = [
        "twin",
        "transition",
        "--from",
        "333",
        "--to",
        "666",
        "--brake-s",
    ];
    for (window, extra, needle) in [
        ("2,1", None, "--brake-s"),
        ("1,NaN", None, "--brake-s"),
        ("1,9", None, "2.5 s"),
        ("1,2", Some("--brake-search"), "--brake-search"),
    ] {
        let mut args = transition.to_vec();
        args.push(window);
        args.extend(extra);
        assert_bad_input(&dahm(&args), &format!("{args:?}"), &[needle]);
    }
}

#[test]
fn check_collision_bad_input_exits_2() {
    let dir = std::env::temp_dir().join(format!("dahm-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let outside = dir.join("outside.toml");
    std::fs::write(
        &outside,
        "[[box]]\ncentre_m = [5.0, 0.0, 0.0]\nhalf_extents_m = [0.1, 0.1, 0.1]\n",
    )
    .unwrap();
    let not_boxes = dir.join("not_boxes.toml");
    std::fs::write(&not_boxes, "title = \"hello\"\n").unwrap();
    let (o, n) = (
        outside.to_string_lossy().into_owned(),
        not_boxes.to_string_lossy().into_owned(),
    );
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![
                "check",
                "collision",
                "--model",
                "models/vgt20.urdf",
                "--obstacles",
                &o,
                "--transitions",
                "5",
            ],
            "outside the case space",
        ),
        (
            vec![
                "check",
                "collision",
                "--model",
                "models/vgt20.urdf",
                "--obstacles",
                &n,
                "--transitions",
                "5",
            ],
            "not a box list",
        ),
        (
            vec![
                "check",
                "collision",
                "--model",
                "models/vgt20.urdf",
                "--cells",
                "0",
                "--transitions",
                "5",
            ],
            "at least 1",
        ),
        (
            vec![
                "check",
                "collision",
                "--model",
                "models/vgt20.urdf",
                "--transitions",
                "0",
            ],
            "--transitions",
        ),
    ];
    for (args, needle) in cases {
        assert_bad_input(&dahm(&args), &format!("{args:?}"), &[needle]);
    }
}

#[test]
fn check_collision_json_has_the_documented_keys() {
    let out = dahm_ok(&[
        "check",
        "collision",
        "--model",
        "models/vgt20.urdf",
        "--transitions",
        "40",
        "--seed",
        "3",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for mode in ["paper", "certified"] {
        for key in ["tp", "fp", "tn", "fn", "seconds_per_check"] {
            assert!(v["modes"][mode][key].is_number(), "modes.{mode}.{key}");
        }
    }
    assert!(v["exact"]["seconds_per_check"].as_f64().unwrap() > 0.0);
    let total: u64 = ["tp", "fp", "tn", "fn"]
        .iter()
        .map(|k| v["modes"]["paper"][k].as_u64().unwrap())
        .sum();
    assert_eq!(total, 40);
    assert_eq!(v["modes"]["certified"]["fn"], 0);
}

#[test]
fn bench_twin_measures_the_default_solver_and_rejects_bad_settings() {
    let json = std::env::temp_dir().join(format!("dahm-bench-twin-{}.json", std::process::id()));
    dahm_ok(&[
        "bench",
        "twin",
        "--repeats",
        "1",
        "--static-stride",
        "200",
        "--compare",
        "0",
        "--sensitivity",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let _ = std::fs::remove_file(&json);
    // The reference against itself with gravity 1 ppm higher on the three named
    // transitions: a change no one could measure, yet not zero (the check that the
    // perturbed run is a different run).
    let s = &rows["sensitivity"];
    assert_eq!(s["gravity_ppm"], 1, "{s}");
    assert_eq!(s["comparison"]["transitions"].as_array().unwrap().len(), 3);
    assert!(
        s["comparison"]["worst_max_dev_diff"].as_f64().unwrap() > 0.0,
        "{s}"
    );
    // The default is the reduced engine, measured beside the rapier engine's defaults and
    // compared with them on the three named transitions.
    let rows_of = rows["settings"].as_array().unwrap();
    assert_eq!(rows_of.len(), 2);
    let row = &rows_of[0];
    assert_eq!(row["engine"], "reduced");
    assert_eq!(row["solver_iterations"], 1);
    assert_eq!(rows_of[1]["engine"], "rapier");
    assert_eq!(rows_of[1]["solver_iterations"], 32);
    assert_eq!(rows["other"]["engine"], "rapier");
    assert_eq!(
        rows["comparison"]["transitions"].as_array().unwrap().len(),
        3
    );
    // Codes 0, 200 and 400 of 512: 111, 421 and 731.
    assert_eq!(row["static_codes"], 3);
    assert!(row["worst_frame_error_m"].as_f64().unwrap() < 1e-3, "{row}");
    assert!(row["real_time_factor"].as_f64().unwrap() > 0.0);
    let m1c2 = row["m1c2_max_dev"].as_f64().unwrap();
    assert!(m1c2 > 0.2 && m1c2 < 0.45, "{row}");
    for (flag, value) in [("--solver-iterations", "0"), ("--pgs-iterations", "65")] {
        assert_bad_input(
            &dahm(&["bench", "twin", "--engine", "rapier", flag, value]),
            flag,
            &[flag],
        );
    }
    // A rapier solver setting without the rapier engine is refused, naming the flag.
    assert_bad_input(
        &dahm(&["bench", "twin", "--pgs-iterations", "2"]),
        "--pgs-iterations",
        &["--engine rapier"],
    );
}

#[test]
fn bad_twin_parameter_files_exit_2_naming_file_and_field() {
    let dir = std::env::temp_dir().join(format!("dahm-bad-twin-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let pn = std::fs::read_to_string(root.join("models/prototype.pneumatics.toml")).unwrap();
    let cal = std::fs::read_to_string(root.join("models/prototype.calibration.toml")).unwrap();
    let pn_cases: &[(&str, String, &str)] = &[
        (
            "cushion.toml",
            pn.replace("cushion_length_m = 0.010", "cushion_length_m = 0.05"),
            "cushion_length_m",
        ),
        (
            "bore.toml",
            pn.replace("bore_m = 0.020", "bore_m = -0.020"),
            "bore_m",
        ),
        (
            "unknown.toml",
            pn.replace("[cylinder]", "[cylinder]\nbore_mm = 20"),
            "bore_mm",
        ),
    ];
    for (name, text, field) in pn_cases {
        assert_ne!(text, &pn, "{name}: the replacement did not apply");
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let out = dahm(&[
            "twin",
            "transition",
            "--pneumatics",
            path.to_str().unwrap(),
            "--from",
            "111",
            "--to",
            "888",
            "--no-record",
        ]);
        assert_bad_input(&out, name, &[name, field]);
    }
    // A calibration for another arm (one [[flow]] short).
    let short = cal.rsplit_once("[[flow]]").unwrap().0.to_owned();
    let path = dir.join("short_calibration.toml");
    std::fs::write(&path, short).unwrap();
    let out = dahm(&["twin", "static", "--calibration", path.to_str().unwrap()]);
    assert_bad_input(
        &out,
        "short calibration",
        &["short_calibration.toml", "9 [[flow]]"],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn output_paths_and_a_named_calibration_are_checked_before_the_work() {
    let t = std::time::Instant::now();
    let out = dahm(&[
        "bench",
        "table1",
        "--problems",
        "1000",
        "--json",
        "/proc/dahm/x.json",
    ]);
    assert_bad_input(&out, "--json into /proc", &["--json", "/proc/dahm"]);
    let out = dahm(&[
        "twin",
        "transition",
        "--from",
        "111",
        "--to",
        "888",
        "--plot",
        "/proc/x.svg",
    ]);
    assert_bad_input(&out, "--plot into /proc", &["--plot", "/proc/x.svg"]);
    let out = dahm(&["twin", "static", "--calibration", "/nonexistent/cal.toml"]);
    assert_bad_input(&out, "missing --calibration", &["/nonexistent/cal.toml"]);
    // Refused at once, not after the run (the table alone takes seconds).
    assert!(t.elapsed().as_secs_f64() < 10.0);
}

/// Start `dahm args`, wait until `ready` holds (or 20 s), then send `signal`; returns the
/// exit status.
fn interrupt(args: &[&str], signal: &str, ready: impl Fn() -> bool) -> std::process::ExitStatus {
    let mut child = Command::new(env!("CARGO_BIN_EXE_dahm"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t = std::time::Instant::now();
    while !ready() && t.elapsed().as_secs() < 20 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(ready(), "dahm {args:?} never got under way");
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args([signal, &pid])
            .status()
            .unwrap()
            .success()
    );
    child.wait().unwrap()
}

fn temporaries_in(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

#[test]
fn an_interrupted_run_leaves_earlier_outputs_intact_and_no_temporaries() {
    let dir = std::env::temp_dir().join(format!("dahm-interrupt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("twin.rrd");
    let json = dir.join("table1.json");
    std::fs::write(&rrd, b"an earlier recording").unwrap();
    std::fs::write(&json, b"{\"earlier\": true}").unwrap();
    let started = |d: &std::path::Path| {
        let d = d.to_owned();
        move || !temporaries_in(&d).is_empty()
    };
    // A twin run recording a minute of simulated time, and a long Table I, each stopped
    // while its temporary file exists: SIGTERM removes it, SIGKILL cannot but leaves the
    // earlier file as it was.
    let twin = [
        "twin",
        "transition",
        "--from",
        "333",
        "--to",
        "666",
        "--duration-s",
        "60",
        "--save",
        rrd.to_str().unwrap(),
    ];
    // Every signal that ends a run: INT, TERM and HUP exit 130, QUIT, USR1 and USR2 with
    // 128 + the signal.
    for (signal, code) in [
        ("-TERM", 130),
        ("-INT", 130),
        ("-HUP", 130),
        ("-QUIT", 131),
        ("-USR1", 138),
        ("-USR2", 140),
    ] {
        let status = interrupt(&twin, signal, started(&dir));
        assert_eq!(status.code(), Some(code), "{signal}");
        assert_eq!(std::fs::read(&rrd).unwrap(), b"an earlier recording");
        assert!(
            temporaries_in(&dir).is_empty(),
            "{signal}: {:?}",
            temporaries_in(&dir)
        );
    }
    let status = interrupt(&twin, "-KILL", started(&dir));
    assert_eq!(status.code(), None);
    assert_eq!(std::fs::read(&rrd).unwrap(), b"an earlier recording");
    for t in temporaries_in(&dir) {
        std::fs::remove_file(dir.join(t)).unwrap();
    }
    // Table I writes its JSON only at the end: interrupted during the work, nothing is
    // touched.
    let table = [
        "bench",
        "table1",
        "--problems",
        "5000",
        "--json",
        json.to_str().unwrap(),
    ];
    let t0 = std::time::Instant::now();
    let status = interrupt(&table, "-INT", move || t0.elapsed().as_millis() > 500);
    assert_eq!(status.code(), Some(130));
    assert_eq!(std::fs::read(&json).unwrap(), b"{\"earlier\": true}");
    assert!(temporaries_in(&dir).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A JSON value without the fields that measure time (or the threads it ran on).
fn without_timing(v: serde_json::Value) -> serde_json::Value {
    use serde_json::Value;
    // (and the provenance: a merge's is the merge command's)
    const TIMING: [&str; 8] = [
        "provenance",
        "threads",
        "wall_seconds",
        "planning_cpu_seconds",
        "seconds",
        "median_seconds",
        "mean_seconds",
        "build_seconds",
    ];
    match v {
        Value::Object(m) => Value::Object(
            m.into_iter()
                .filter(|(k, _)| !TIMING.contains(&k.as_str()))
                .map(|(k, v)| (k, without_timing(v)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.into_iter().map(without_timing).collect()),
        v => v,
    }
}

#[test]
fn sharded_runs_merge_into_the_unsharded_result_and_bad_sets_are_refused() {
    let dir = std::env::temp_dir().join(format!("dahm-shards-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let read = |name: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join(name)).unwrap()).unwrap()
    };
    // Table I in 4 shards, each its own process, then merged.
    let shards: Vec<_> = (0..4)
        .map(|k| {
            Command::new(env!("CARGO_BIN_EXE_dahm"))
                .current_dir(env!("CARGO_MANIFEST_DIR"))
                .args(["bench", "table1", "--problems", "40", "--threads", "1"])
                .args([
                    "--shard",
                    &format!("{k}/4"),
                    "--json",
                    &p(&format!("t{k}.json")),
                ])
                .output()
                .unwrap()
        })
        .collect();
    assert!(shards.iter().all(|o| o.status.success()));
    let parts: Vec<String> = (0..4).rev().map(|k| p(&format!("t{k}.json"))).collect();
    let merged = p("merged.json");
    let mut merge = vec!["merge"];
    merge.extend(parts.iter().map(String::as_str));
    merge.extend(["--json", merged.as_str()]);
    dahm_ok(&merge);
    dahm_ok(&[
        "bench",
        "table1",
        "--problems",
        "40",
        "--json",
        &p("whole.json"),
    ]);
    assert_eq!(
        without_timing(read("merged.json")),
        without_timing(read("whole.json"))
    );
    // A shard missing, one given twice, one with other settings: refused, named.
    let out = dahm(&[
        "merge",
        &parts[0],
        &parts[1],
        &parts[2],
        "--json",
        &p("m.json"),
    ]);
    assert_bad_input(&out, "missing shard", &["shard 0/4", "missing"]);
    let out = dahm(&[
        "merge",
        &parts[0],
        &parts[1],
        &parts[2],
        &parts[2],
        "--json",
        &p("m.json"),
    ]);
    assert_bad_input(&out, "duplicate shard", &["shard 1/4", "also in"]);
    dahm_ok(&[
        "bench",
        "table1",
        "--problems",
        "40",
        "--seed",
        "2",
        "--threads",
        "1",
        "--shard",
        "0/4",
        "--json",
        &p("seed2.json"),
    ]);
    let out = dahm(&[
        "merge",
        &p("seed2.json"),
        &parts[0],
        &parts[1],
        &parts[2],
        "--json",
        &p("m.json"),
    ]);
    // The part names the setting that differs, with both values.
    assert_bad_input(
        &out,
        "other settings",
        &["setting --seed", "\"2\"", "absent"],
    );
    assert!(!dir.join("m.json").exists());
    // Fig. 8 in 2 shards: the points equal the unsharded figure's but for their times.
    for k in 0..2 {
        dahm_ok(&[
            "bench",
            "fig8",
            "--problems",
            "4",
            "--threads",
            "1",
            "--shard",
            &format!("{k}/2"),
            "--json",
            &p(&format!("f{k}.json")),
        ]);
    }
    dahm_ok(&[
        "merge",
        &p("f1.json"),
        &p("f0.json"),
        "--json",
        &p("fig8_merged.json"),
    ]);
    dahm_ok(&[
        "bench",
        "fig8",
        "--problems",
        "4",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let points = |v: serde_json::Value| -> serde_json::Value {
        let mut v = v;
        for point in v.as_array_mut().unwrap() {
            let m = point.as_object_mut().unwrap();
            m.remove("mean_ms");
            m.remove("median_ms");
        }
        v
    };
    // (The unsharded run writes <out>/fig8.json.)
    assert_eq!(points(read("fig8_merged.json")), points(read("fig8.json")));
    assert_eq!(read("fig8.json").as_array().unwrap().len(), 2 * 7);
    // The twin's static sweep in 3 shards.
    for k in 0..3 {
        dahm_ok(&[
            "twin",
            "static",
            "--shard",
            &format!("{k}/3"),
            "--json",
            &p(&format!("s{k}.json")),
        ]);
    }
    dahm_ok(&[
        "merge",
        &p("s0.json"),
        &p("s1.json"),
        &p("s2.json"),
        "--json",
        &p("static.json"),
    ]);
    dahm_ok(&["twin", "static", "--json", &p("static_whole.json")]);
    assert_eq!(
        without_timing(read("static.json")),
        without_timing(read("static_whole.json"))
    );
    assert_eq!(read("static.json")["codes"], 32);
    // The ik-gap in 3 shards: byte-identical to the unsharded JSON.
    for k in 0..3 {
        dahm_ok(&[
            "bench",
            "ik-gap",
            "--targets",
            "10",
            "--shard",
            &format!("{k}/3"),
            "--json",
            &p(&format!("g{k}.json")),
        ]);
    }
    dahm_ok(&[
        "merge",
        &p("g2.json"),
        &p("g0.json"),
        &p("g1.json"),
        "--json",
        &p("gap.json"),
    ]);
    dahm_ok(&[
        "bench",
        "ik-gap",
        "--targets",
        "10",
        "--json",
        &p("gap_whole.json"),
    ]);
    assert_eq!(
        std::fs::read(dir.join("gap.json")).unwrap(),
        std::fs::read(dir.join("gap_whole.json")).unwrap()
    );
    assert_eq!(read("gap.json").as_array().unwrap().len(), 6);
    assert_eq!(read("gap.json")[0]["targets"], 10);
    // The twin's solver benchmark and fidelity comparison in 2 shards: equal but for
    // the timings.
    let bench = [
        "bench",
        "twin",
        "--compare",
        "1",
        "--sensitivity",
        "1",
        "--repeats",
        "1",
    ];
    let bench = [&bench[..], &["--static-stride", "128"]].concat();
    for k in 0..2 {
        let shard = format!("{k}/2");
        let part = p(&format!("b{k}.json"));
        dahm_ok(&[&bench[..], &["--shard", &shard, "--json", &part]].concat());
    }
    dahm_ok(&[
        "merge",
        &p("b1.json"),
        &p("b0.json"),
        "--json",
        &p("bench.json"),
    ]);
    dahm_ok(&[&bench[..], &["--json", &p("bench_whole.json")]].concat());
    let untimed = |name: &str| {
        let mut v = read(name);
        v.as_object_mut().unwrap().remove("provenance");
        for row in v["settings"].as_array_mut().unwrap() {
            let m = row.as_object_mut().unwrap();
            for k in ["cpu_ms", "real_time_factor", "us_per_step"] {
                assert!(m.remove(k).is_some(), "{name}: {k}");
            }
        }
        v
    };
    assert_eq!(untimed("bench.json"), untimed("bench_whole.json"));
    assert_eq!(read("bench.json")["settings"].as_array().unwrap().len(), 2);
    assert_eq!(
        read("bench.json")["comparison"]["transitions"]
            .as_array()
            .unwrap()
            .len(),
        4
    );
    assert_eq!(
        read("bench.json")["sensitivity"]["comparison"]["transitions"]
            .as_array()
            .unwrap()
            .len(),
        4
    );
    // Parts whose items were edited: each refused in one short line naming the part,
    // the item and the field, and nothing written.
    type Edit = dyn Fn(&mut serde_json::Value);
    let tampered = |source: &str, name: &str, edit: &Edit| {
        let mut v = read(source);
        edit(&mut v);
        std::fs::write(dir.join(name), serde_json::to_string(&v).unwrap()).unwrap();
        p(name)
    };
    let refused = |given: &[String], needles: &[&str]| {
        let mut args = vec!["merge".to_owned()];
        args.extend(given.iter().cloned());
        args.extend(["--json".to_owned(), p("tampered.json")]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = dahm(&args);
        assert_bad_input(&out, needles[0], needles);
        assert!(
            out.stderr.len() < 300,
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(!dir.join("tampered.json").exists());
    };
    let cell = "/result/cells/3d_crosses/rfc/problems";
    let with_table = |bad: String| vec![p("t0.json"), bad, p("t2.json"), p("t3.json")];
    let t1 = "t1.json";
    refused(
        &with_table(tampered(t1, "t_empty.json", &|v| {
            *v.pointer_mut(cell).unwrap() = serde_json::json!([])
        })),
        &[
            "t_empty.json",
            "cells.3d_crosses.rfc.problems",
            "index 1 is missing",
        ],
    );
    refused(
        &with_table(tampered(t1, "t_twice.json", &|v| {
            let first = v.pointer(cell).unwrap()[0].clone();
            v.pointer_mut(cell)
                .unwrap()
                .as_array_mut()
                .unwrap()
                .push(first);
        })),
        &[
            "t_twice.json",
            "cells.3d_crosses.rfc.problems",
            "index 1 twice",
        ],
    );
    refused(
        &with_table(tampered(t1, "t_digit.json", &|v| {
            v.pointer_mut(cell).unwrap()[0]["sequence"][0] = "9".repeat(20).into()
        })),
        &["t_digit.json", "[index 1].sequence[0]", "'9'"],
    );
    refused(
        &with_table(tampered(t1, "t_seq.json", &|v| {
            v.pointer_mut(cell).unwrap()[0]["sequence"] = serde_json::json!([])
        })),
        &["t_seq.json", "[index 1].sequence: empty"],
    );
    refused(
        &with_table(tampered(t1, "t_case.json", &|v| {
            let cells = v
                .pointer_mut("/result/cells")
                .unwrap()
                .as_object_mut()
                .unwrap();
            let c = cells.remove("2d_free").unwrap();
            cells.insert("bogus".into(), c);
        })),
        &["t_case.json", "cells.bogus: not a case"],
    );
    // Fig. 8's parts relabelled as Fig. 9's.
    let relabel = |v: &mut serde_json::Value| v["dahm_part"]["kind"] = "fig9".into();
    refused(
        &[
            tampered("f0.json", "f0_as_9.json", &relabel),
            tampered("f1.json", "f1_as_9.json", &relabel),
        ],
        &["f0_as_9.json", "but fig9 has 20"],
    );
    // An ik-gap arm emptied in one part, a sample duplicated in another.
    refused(
        &[
            p("g0.json"),
            tampered("g1.json", "g_empty.json", &|v| {
                v["result"][0]["samples"] = serde_json::json!([])
            }),
            p("g2.json"),
        ],
        &["g_empty.json", "vgt4.samples", "index 1 is missing"],
    );
    refused(
        &[
            p("g0.json"),
            p("g1.json"),
            tampered("g2.json", "g_twice.json", &|v| {
                let s = v["result"][1]["samples"][0].clone();
                v["result"][1]["samples"].as_array_mut().unwrap().push(s);
            }),
        ],
        &["g_twice.json", "rps4.samples", "index 2 twice"],
    );
    // A static sweep's part with a code of another arm, and one emptied.
    refused(
        &[
            p("s0.json"),
            tampered("s1.json", "s_code.json", &|v| {
                v["result"]["settled"][0]["code"] = "1234".into()
            }),
            p("s2.json"),
        ],
        &["s_code.json", "settled[0].code"],
    );
    refused(
        &[
            p("s0.json"),
            tampered("s1.json", "s_empty.json", &|v| {
                v["result"]["settled"] = serde_json::json!([]);
                v["result"]["codes"] = 0.into();
            }),
            p("s2.json"),
        ],
        &["s0.json", "settled:", "share"],
    );
    // A bench twin transition given twice.
    refused(
        &[
            p("b0.json"),
            tampered("b1.json", "b_twice.json", &|v| {
                let t = v["result"]["comparison"]["transitions"][0].clone();
                v["result"]["comparison"]["transitions"]
                    .as_array_mut()
                    .unwrap()
                    .push(t);
            }),
        ],
        &["b_twice.json", "comparison.transitions", "twice"],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn run_rows_speak_the_file_names_and_blame_the_right_method() {
    let dir = std::env::temp_dir().join(format!("dahm-rows-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/vgt20.urdf");
    let scenario = dir.join("ga_too_far.toml");
    // RFC reaches 0.0016 on this problem, GA 0.0086: only GA breaks 0.005.
    std::fs::write(
        &scenario,
        format!(
            "name = \"ga_too_far\"\nmodel = {:?}\ntarget = {{ random_problem = 1 }}\n[obstacles]\nkind = \"crosses\"\n[planner]\nmethod = \"both\"\n[expect]\nerror1_max = 0.005\n",
            models.display().to_string()
        ),
    )
    .unwrap();
    let out_dir = dir.join("out");
    let out = dahm(&[
        "run",
        scenario.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let row = |m: &str| {
        stdout
            .lines()
            .find(|l| l.starts_with(&format!("| ga_too_far | {m} |")))
            .unwrap_or_else(|| panic!("no {m} row in {stdout}"))
            .to_owned()
    };
    assert!(
        row("rfc").contains("| rfc | exact |") && row("rfc").ends_with("| ok |"),
        "{stdout}"
    );
    assert!(row("ga").contains("VIOLATED: ga: error I"), "{stdout}");
    // The recording goes beside the JSON, under --out.
    assert!(out_dir.join("ga_too_far.rrd").exists());
    // The twin's column in percent, as every other report of a deviation.
    let out = dahm(&[
        "run",
        "scenarios/prototype_111_888.toml",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("max dev 4.9 %"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn obstacle_errors_say_what_was_expected_and_where() {
    // `dahm plan` on the 2D case study with `--obstacles OBSTACLES`.
    let plan = |obstacles: &str| {
        dahm(&[
            "plan",
            "--model",
            "models/vgt20.urdf",
            "--target",
            "44444444444444444444",
            "--obstacles",
            obstacles,
        ])
    };
    assert_bad_input(
        &plan("crossess"),
        "a misspelt field",
        &[
            "--obstacles",
            "expected crosses, none or a TOML box list",
            "crossess",
        ],
    );
    let bad = std::env::temp_dir().join(format!("dahm-box-{}.toml", std::process::id()));
    let box_file = |text: &str| {
        std::fs::write(&bad, text).unwrap();
        bad.to_str().unwrap().to_owned()
    };
    let path = box_file("[[box]]\ncentre_m = [0.5, 0.0, 1.0]\nhalf_extents_m = \"x\"\n");
    assert_bad_input(&plan(&path), "a bad box", &[&path, "line 3, column 18"]);
    let path = box_file("[[box]]\ncentre_m = [0.5, 0.0, 1.0]\nhalf_extents_m = [1e19, 0.1, 0.1]\n");
    let out = dahm(&[
        "check",
        "collision",
        "--model",
        "models/rps20.urdf",
        "--obstacles",
        &path,
        "--transitions",
        "10",
    ]);
    assert_bad_input(
        &out,
        "a huge box",
        &["box[0].half_extents_m", "(0, 1000] m"],
    );
    // Outside the case space: the bounds as a person writes them.
    let path = box_file("[[box]]\ncentre_m = [5.0, 0.0, 1.0]\nhalf_extents_m = [0.1, 0.1, 0.1]\n");
    assert_bad_input(
        &plan(&path),
        "a box outside",
        &["outside the case space [-1.500, 1.500] m"],
    );
    let _ = std::fs::remove_file(&bad);
    // A model nested past any URDF is refused before the XML parsers recurse into it.
    let deep = std::env::temp_dir().join(format!("dahm-deep-{}.urdf", std::process::id()));
    std::fs::write(
        &deep,
        format!(
            "<robot name=\"x\">{}{}</robot>",
            "<a>".repeat(20_000),
            "</a>".repeat(20_000)
        ),
    )
    .unwrap();
    let out = dahm(&["model", "check", deep.to_str().unwrap()]);
    assert_bad_input(&out, "deep XML", &["nested 65 elements deep"]);
    let _ = std::fs::remove_file(&deep);
}

#[test]
fn the_transition_table_gives_deviations_in_percent_as_every_other_report() {
    let out = dahm_ok(&[
        "twin",
        "transition",
        "--from",
        "333",
        "--to",
        "666",
        "--no-record",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("| max dev (of stroke) |"), "{text}");
    // Module 1, cylinder 2: the paper's worst, a third of the stroke.
    let row = text
        .lines()
        .find(|l| l.starts_with("| 1 | 2 |"))
        .unwrap_or_else(|| panic!("{text}"));
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    let pct: f64 = cells[4].trim_end_matches(" %").parse().unwrap();
    assert!(
        cells[4].ends_with(" %") && (25.0..45.0).contains(&pct),
        "{row}"
    );
}

#[test]
fn an_ensemble_shows_how_far_each_figure_moves_under_ppm_changes_of_gravity() {
    let args = [
        "twin",
        "transition",
        "--from",
        "548",
        "--to",
        "125",
        "--no-record",
    ];
    let plain = dahm_ok(&[&args[..], &["--json"]].concat());
    let with = dahm_ok(&[&args[..], &["--json", "--ensemble", "4"]].concat());
    let plain: serde_json::Value = serde_json::from_slice(&plain.stdout).unwrap();
    let with: serde_json::Value = serde_json::from_slice(&with.stdout).unwrap();
    // The ensemble leaves the nominal run as it is.
    assert_eq!(plain["cylinders"], with["cylinders"]);
    let e = &with["ensemble"];
    assert_eq!(e["runs"], 4);
    assert_eq!(e["gravity_ppm"], serde_json::json!([0, 1, 2, 3]));
    let cylinders = e["cylinders"].as_array().unwrap();
    assert_eq!(cylinders.len(), 9);
    // 548 -> 125 moves m1c1, m2c2, m3c2 and m3c3 (digits 5 -> 1, 4 -> 2, 8 -> 5); the
    // others stay in every run.
    let started: Vec<u64> = cylinders
        .iter()
        .map(|c| c["started_in"].as_u64().unwrap())
        .collect();
    assert_eq!(started, [4, 0, 0, 0, 4, 0, 0, 4, 4], "{e}");
    // The default engine is the converged model: a few ppm of gravity move its figures
    // by parts per million (the perturbed runs are runs), its start delays not at all.
    let spread = |e: &serde_json::Value, lo: &str, hi: &str| {
        e["cylinders"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|c| Some(c[hi].as_f64()? - c[lo].as_f64()?))
            .fold(0.0, f64::max)
    };
    let dev = spread(e, "max_dev_min", "max_dev_max");
    assert!(dev > 0.0 && dev < 1e-5, "{e}");
    assert_eq!(
        spread(e, "start_delay_min_s", "start_delay_max_s"),
        0.0,
        "{e}"
    );
    // The rapier engine at its defaults is not converged: this transition starts near a
    // stuck balance (docs/twin-fidelity.md), and its start delays move by milliseconds.
    let rapier = dahm_ok(
        &[
            &args[..],
            &["--json", "--ensemble", "4", "--engine", "rapier"],
        ]
        .concat(),
    );
    let rapier: serde_json::Value = serde_json::from_slice(&rapier.stdout).unwrap();
    let spread_ms = spread(
        &rapier["ensemble"],
        "start_delay_min_s",
        "start_delay_max_s",
    ) * 1e3;
    assert!(spread_ms >= 1.0, "{rapier}");
}

#[test]
fn outputs_never_destroy_what_they_point_at() {
    use std::os::unix::fs::FileTypeExt as _;
    let dir = std::env::temp_dir().join(format!("dahm-outputs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let static_json =
        |path: &std::path::Path| dahm(&["twin", "static", "--json", path.to_str().unwrap()]);
    // /dev/null stays the device.
    let out = static_json(std::path::Path::new("/dev/null"));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let null = std::fs::metadata("/dev/null").unwrap();
    assert!(null.file_type().is_char_device(), "/dev/null was replaced");
    // A FIFO gets the bytes and stays a FIFO.
    let fifo = dir.join("results.fifo");
    let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success());
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(&fifo).unwrap())
    };
    let out = static_json(&fifo);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = reader.join().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
    assert_eq!(v["codes"], 32, "every 16th of 512");
    assert!(
        std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo()
    );
    // A symlink still points at its target, which holds the new results.
    let target = dir.join("target.json");
    std::fs::write(&target, "{}").unwrap();
    let link = dir.join("link.json");
    std::os::unix::fs::symlink("target.json", &link).unwrap();
    let out = static_json(&link);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink()
    );
    assert_eq!(
        std::fs::read_link(&link).unwrap(),
        std::path::Path::new("target.json")
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&target).unwrap()).unwrap();
    assert_eq!(v["codes"], 32);
    // A directory is refused before any work, naming the flag.
    let folder = dir.join("folder.json");
    std::fs::create_dir_all(&folder).unwrap();
    assert_bad_input(
        &static_json(&folder),
        "a folder as --json",
        &["--json", "is a directory"],
    );
    // No temporary left behind anywhere.
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_closed_stdout_ends_the_command_quietly() {
    use std::io::Read as _;
    // `dahm fk … | head -c 10`: the reader goes away after 10 bytes.
    let mut child = Command::new(env!("CARGO_BIN_EXE_dahm"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "twin",
            "transition",
            "--from",
            "333",
            "--to",
            "666",
            "--json",
            "--series",
            "--no-record",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut head = [0u8; 10];
    child.stdout.take().unwrap().read_exact(&mut head).unwrap();
    // (The pipe's read end is dropped here.)
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(err.is_empty(), "{err}");
    // A full device is a one-line error.
    let full = Command::new(env!("CARGO_BIN_EXE_dahm"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "fk",
            "--model",
            "models/rps20.urdf",
            "--config",
            "88888888888888888888",
        ])
        .stdout(std::fs::File::create("/dev/full").unwrap())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&full.stderr);
    assert_eq!(full.status.code(), Some(1), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("stdout") && !err.contains("panicked"), "{err}");
}

#[test]
fn names_written_into_xml_are_escaped() {
    let path = std::env::temp_dir().join(format!("dahm-escaped-{}.urdf", std::process::id()));
    let name = "<a&\"b'>";
    dahm_ok(&[
        "model",
        "generate",
        "rps",
        "--modules",
        "2",
        "--name",
        name,
        "-o",
        path.to_str().unwrap(),
    ]);
    let out = dahm_ok(&["model", "check", path.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stdout).contains(&format!("{name} (2 rps modules)")));
    let _ = std::fs::remove_file(&path);
}

#[test]
fn merge_refuses_parts_it_cannot_trust_in_one_short_line() {
    let dir = std::env::temp_dir().join(format!("dahm-merge-bounds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = |n: &str| dir.join(n).to_str().unwrap().to_owned();
    dahm_ok(&["twin", "static", "--shard", "0/2", "--json", &p("p0.json")]);
    let part: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("p0.json")).unwrap()).unwrap();
    let variant = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = part.clone();
        edit(&mut v);
        std::fs::write(p(name), serde_json::to_string(&v).unwrap()).unwrap();
        p(name)
    };
    let cases: Vec<(String, &str)> = vec![
        (
            variant("huge.json", &|v| {
                v["dahm_part"]["shard"]["count"] = (1u64 << 62).into()
            }),
            "dahm_part.shard",
        ),
        (
            variant("many.json", &|v| {
                v["dahm_part"]["shard"]["count"] = 10_000_000.into()
            }),
            "dahm_part.shard",
        ),
        (
            variant("old.json", &|v| v["dahm_part"]["version"] = "0.0.9".into()),
            "written by dahm 0.0.9",
        ),
        (
            variant("unsharded.json", &|v| *v = v["result"].clone()),
            "no dahm_part header",
        ),
    ];
    for (file, needle) in &cases {
        let out = dahm(&["merge", file, "--json", &p("out.json")]);
        assert_bad_input(&out, file, &[file.as_str(), needle]);
        assert!(
            out.stderr.len() < 300,
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // One part of a hundred thousand: the missing ones are counted, not listed.
    let lone = variant("lone.json", &|v| {
        v["dahm_part"]["shard"]["count"] = 100_000.into()
    });
    let out = dahm(&["merge", &lone, "--json", &p("out.json")]);
    assert_bad_input(&out, "99 999 missing", &["is missing", "and 99994 more"]);
    assert!(out.stderr.len() < 300);
    assert!(!dir.join("out.json").exists(), "nothing written");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn work_beyond_the_budget_is_refused_before_it_starts() {
    // Every flag in range, 325 h of one core together.
    let out = dahm(&[
        "twin",
        "transition",
        "--from",
        "333",
        "--to",
        "666",
        "--engine",
        "rapier",
        "--solver-iterations",
        "256",
        "--pgs-iterations",
        "16",
        "--duration-s",
        "600",
        "--ensemble",
        "64",
        "--no-record",
    ]);
    assert_bad_input(
        &out,
        "a 325 h transition",
        &["estimated", "budget of 24 h", "--no-budget"],
    );
    // A plan of more configurations than a plan file holds.
    let dir = std::env::temp_dir().join(format!("dahm-budget-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plan = dir.join("long.json");
    let sequence: Vec<&str> = (0..10_001)
        .map(|i| if i % 2 == 0 { "333" } else { "666" })
        .collect();
    std::fs::write(
        &plan,
        serde_json::json!({ "sequence": sequence }).to_string(),
    )
    .unwrap();
    let out = dahm(&[
        "twin",
        "audit",
        "--plan",
        plan.to_str().unwrap(),
        "--no-record",
    ]);
    assert_bad_input(
        &out,
        "a plan of 10 001",
        &["long.json", "10001 configurations", "at most 10000"],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_json_result_says_where_it_came_from() {
    let run = |config: &str| -> serde_json::Value {
        let out = dahm_ok(&[
            "fk",
            "--model",
            "models/prototype.urdf",
            "--config",
            config,
            "--json",
        ]);
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let (a, b) = (run("444"), run("445"));
    let p = &a["provenance"];
    assert_eq!(p["command"], "fk");
    assert_eq!(p["dahm_version"], env!("CARGO_PKG_VERSION"));
    let commit = p["git_commit"].as_str().unwrap();
    assert!(
        commit == "unknown"
            || (commit.len() == 40 && commit.chars().all(|c| c.is_ascii_hexdigit()))
    );
    assert!(["true", "false", "unknown"].contains(&p["git_dirty"].as_str().unwrap()));
    assert_eq!(p["settings"]["--config"], "444");
    assert_eq!(p["settings"]["--model"], "models/prototype.urdf");
    // Outputs are not settings; another setting is another hash.
    assert!(p["settings"].get("--json").is_none());
    assert_eq!(p["settings_hash"].as_str().unwrap().len(), 16);
    assert_ne!(p["settings_hash"], b["provenance"]["settings_hash"]);
    assert_eq!(
        run("444")["provenance"]["settings_hash"],
        p["settings_hash"]
    );
}

#[test]
fn twin_schedule_prints_the_schedule_and_refuses_bad_requests() {
    let out = dahm_ok(&[
        "twin",
        "schedule",
        "--from",
        "548",
        "--to",
        "125",
        "--max-evaluations",
        "30",
        "--json",
    ]);
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["provenance"]["command"], "twin schedule");
    assert_eq!(
        (j["from"].as_str(), j["to"].as_str()),
        (Some("548"), Some("125"))
    );
    // 548 -> 125 moves 4 of the 9 cylinders; the others keep offset 0.
    let moving: Vec<u64> = j["moving"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(moving.len(), 4);
    let offsets = j["with"]["offsets_s"].as_array().unwrap();
    assert_eq!(offsets.len(), 9);
    for (i, o) in offsets.iter().enumerate() {
        if !moving.contains(&(i as u64)) {
            assert_eq!(o.as_f64(), Some(0.0), "cylinder {i}");
        }
    }
    let (without, with) = (
        j["without"]["spread"].as_f64().unwrap(),
        j["with"]["spread"].as_f64().unwrap(),
    );
    assert!(with < without, "{with} vs {without}");
    assert!(j["evaluations"].as_u64().unwrap() <= 30);
    assert_eq!(j["settings"]["engine"], "reduced");
    for (args, needles) in [
        (vec!["--from", "548"], vec!["--to"]),
        (vec!["--from", "548", "--to", "1259"], vec!["--to"]),
        (vec![], vec!["--from A --to B", "--compare N"]),
        (
            vec!["--from", "548", "--to", "125", "--max-offset-ms", "0"],
            vec!["--max-offset-ms"],
        ),
        (
            vec!["--from", "548", "--to", "125", "--max-evaluations", "5"],
            vec!["--max-evaluations", "10"],
        ),
        (
            vec!["--compare", "2", "--from", "548", "--to", "125"],
            vec!["--compare"],
        ),
    ] {
        let mut a = vec!["twin", "schedule"];
        a.extend(args.iter());
        assert_bad_input(&dahm(&a), &format!("{args:?}"), &needles);
    }
}
