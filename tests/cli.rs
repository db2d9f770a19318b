//! The CLI contract: JSON shapes, exit code 2 and one-line errors for bad input.

use std::process::{Command, Output};

pub fn dahm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dahm"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn fk_json_gives_the_spec_tip() {
    let out = dahm(&[
        "fk",
        "--model",
        "models/vgt20.urdf",
        "--config",
        "88888888888888888888",
        "--json",
    ]);
    assert!(out.status.success());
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
        let out = dahm(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(
            err.contains(needle),
            "{args:?}: {err} should contain {needle}"
        );
        assert!(!err.contains("panicked"));
    }
}
