//! Scenario regression tests: every file in `scenarios/` runs, meets its `[expect]`
//! table and matches its committed golden result (`scenarios/golden/<name>.json`; after a
//! deliberate change, regenerate with `DAHM_UPDATE_GOLDEN=1 cargo test --release`).
//! Every malformed scenario in `tests/scenarios_bad/` is refused with exit code 2 and its
//! one-line message.

use serde_json::{Value, json};

fn round(x: f64, digits: i32) -> Value {
    let s = 10f64.powi(digits);
    json!((x * s).round() / s)
}

/// The parts of a result that must not change silently (no timings).
fn golden_of(r: &dahm::scenario::ScenarioResult) -> Value {
    json!({
        "plans": r.plans.iter().map(|p| json!({
            "method": p.method,
            "status": p.status,
            "sequence": p.sequence,
            "error1": round(p.error1, 6),
            "error2": round(p.error2, 6),
            "exact_collision_free": p.exact_collision_free,
        })).collect::<Vec<_>>(),
        "twin_transition": r.twin.transition.as_ref().map(|c| c.iter().map(|c| json!({
            "module": c.module, "cylinder": c.cylinder,
            "max_dev": round(c.max_dev, 4),
            "start_delay_s": c.start_delay_s.map(|v| round(v, 3)),
            "arrival_s": c.arrival_s.map(|v| round(v, 3)),
        })).collect::<Vec<_>>()),
        "twin_audit": r.twin.audit.as_ref().map(|a| a.iter().map(|s| json!({
            "from": s.from, "to": s.to, "contact_steps": s.contact_steps, "grid_free": s.grid_collision_free,
        })).collect::<Vec<_>>()),
    })
}

/// The `.toml` files of a repository folder, sorted.
fn toml_files(dir: &str) -> Vec<std::path::PathBuf> {
    let mut files: Vec<_> = std::fs::read_dir(crate::repo(dir))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    files
}

#[test]
fn every_scenario_meets_its_expectations_and_golden() {
    let files = toml_files("scenarios");
    assert!(files.len() >= 12, "scenario set: {files:?}");
    let update = std::env::var("DAHM_UPDATE_GOLDEN").is_ok();
    let mut failures = Vec::new();
    for f in &files {
        let loaded = dahm::scenario::load(f).unwrap_or_else(|e| panic!("{e}"));
        let result = dahm::scenario::run(&loaded, &dahm::telemetry::Recorder::disabled(), None)
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        if !result.violations.is_empty() {
            failures.push(format!("{}: {:?}", result.name, result.violations));
        }
        let golden = golden_of(&result);
        let path = crate::repo("scenarios/golden").join(format!("{}.json", result.name));
        if update {
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(&path, serde_json::to_string_pretty(&golden).unwrap() + "\n").unwrap();
            continue;
        }
        let committed: Value = serde_json::from_str(
            &std::fs::read_to_string(&path)
                .unwrap_or_else(|_| panic!("missing golden {}", path.display())),
        )
        .unwrap();
        if committed != golden {
            failures.push(format!(
                "{}: result differs from {}:\n{}",
                result.name,
                path.display(),
                serde_json::to_string_pretty(&golden).unwrap()
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn malformed_scenarios_exit_2_with_their_message() {
    let files = toml_files("tests/scenarios_bad");
    assert!(files.len() >= 25, "{} malformed scenarios", files.len());
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let expect = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .unwrap_or_else(|| panic!("{}: first line must be '# expect: ...'", f.display()));
        let out = crate::cli::dahm(&["scenario", "check", f.to_str().unwrap()]);
        let name = f.file_name().unwrap().to_str().unwrap();
        crate::cli::assert_bad_input(&out, &f.display().to_string(), &[expect, name]);
    }
}

#[test]
fn the_schema_names_every_section() {
    let out = crate::cli::dahm_ok(&["scenario", "schema"]);
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let props = &v["properties"];
    for key in [
        "name",
        "model",
        "start",
        "target",
        "obstacles",
        "planner",
        "twin",
        "outputs",
        "expect",
    ] {
        assert!(props.get(key).is_some(), "schema lacks {key}");
    }
}

#[test]
fn scenario_keys_and_flags_default_to_the_planners_options_and_the_certified_checker() {
    use dahm::collision::CheckMode;
    use dahm::planner::PlannerOptions;
    let section = dahm::scenario::schema::PlannerSection::default();
    assert_eq!(section.options(), PlannerOptions::default());
    assert_eq!(section.collision_mode, CheckMode::Certified);
    assert_eq!(CheckMode::default(), CheckMode::Certified);
    // The flags print the same defaults (clap reads them from PlannerOptions::default()).
    let help = crate::cli::dahm_ok(&["plan", "--help"]);
    let help = String::from_utf8_lossy(&help.stdout);
    let o = PlannerOptions::default();
    for (flag, default) in [
        ("--allowable-error", o.allowable_error.to_string()),
        ("--ramp", o.ramp.to_string()),
        ("--pending", o.tbt.pending.to_string()),
        ("--collision", "certified".to_owned()),
    ] {
        let line = help
            .split("\n      --")
            .find(|l| l.starts_with(&format!("{} <", &flag[2..])))
            .unwrap_or_else(|| panic!("{flag} not in plan --help"));
        assert!(
            line.contains(&format!("[default: {default}]")),
            "{flag}: {line}"
        );
    }
}
