//! The catalogue of every failure the black-box campaign of issue 12 found (panics,
//! aborts, hangs, runaway work, errors blaming the wrong thing, accepted nonsense), each
//! run against the binary: exit code 2, one line on stderr naming its source (flag, or
//! file and field), nothing written. Each case runs under a watchdog that kills it after
//! 60 s and fails as a hang; the wall time of every case is printed (`--nocapture`) so
//! the notes can report the slowest refusal, not asserted.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::cli::assert_bad_input;

/// Run dahm in `dir` (the repository when None), killed as hung after 60 s.
fn dahm_in(dir: Option<&Path>, args: &[&str]) -> (Output, Duration) {
    let t = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_dahm"))
        .current_dir(dir.unwrap_or(Path::new(env!("CARGO_MANIFEST_DIR"))))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if t.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("dahm {args:?} hung (killed after 60 s)");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let out = child.wait_with_output().unwrap();
    (out, t.elapsed())
}

struct Catalogue {
    dir: PathBuf,
    slowest: (Duration, String),
    cases: usize,
}

impl Catalogue {
    fn new() -> Self {
        let dir = std::env::temp_dir().join(format!("dahm-robustness-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self {
            dir,
            slowest: (Duration::ZERO, String::new()),
            cases: 0,
        }
    }

    /// A file in the scratch folder with `text`; its path.
    fn file(&self, name: &str, text: &str) -> String {
        let p = self.dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_owned()
    }

    /// `args` is refused: exit 2, one line naming every needle.
    fn refuses(&mut self, what: &str, args: &[&str], needles: &[&str]) {
        let (out, took) = dahm_in(None, args);
        println!("{:>7.3} s  {what}", took.as_secs_f64());
        assert_bad_input(&out, what, needles);
        self.cases += 1;
        if took > self.slowest.0 {
            self.slowest = (took, what.to_owned());
        }
    }
}

impl Drop for Catalogue {
    fn drop(&mut self) {
        println!(
            "{} refusals; slowest {:.3} s ({})",
            self.cases,
            self.slowest.0.as_secs_f64(),
            self.slowest.1
        );
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

const HUGE: &str = "18446744073709551615";

#[test]
fn every_failure_of_the_campaign_is_a_clean_refusal() {
    let mut c = Catalogue::new();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let read = |p: &str| std::fs::read_to_string(root.join(p)).unwrap();
    let pneumatics = read("models/prototype.pneumatics.toml");
    let calibration = read("models/prototype.calibration.toml");
    let prototype = read("models/prototype.urdf");
    let never = c.dir.join("never");
    let never_json = format!("{}.json", never.display());
    let never_svg = format!("{}.svg", never.display());
    let never_toml = format!("{}.toml", never.display());

    // --- Panics and aborts.
    let huge_box = c.file(
        "huge_box.toml",
        "[[box]]\ncentre_m = [0.5, 0.0, 0.3]\nhalf_extents_m = [1e19, 0.1, 0.1]\n",
    );
    c.refuses(
        "a 1e19 half extent (was a panic in parry's EPA)",
        &[
            "check",
            "collision",
            "--model",
            "models/rps20.urdf",
            "--obstacles",
            &huge_box,
        ],
        &[
            "--obstacles",
            "huge_box.toml",
            "box[0].half_extents_m",
            "1e19",
        ],
    );
    for (what, args, flag) in [
        (
            "u64::MAX --transitions",
            vec![
                "check",
                "collision",
                "--model",
                "models/rps20.urdf",
                "--transitions",
                HUGE,
            ],
            "--transitions",
        ),
        (
            "u64::MAX --precision-frames",
            vec![
                "plan",
                "--model",
                "models/rps20.urdf",
                "--target",
                "44444444444444444444",
                "--precision-frames",
                HUGE,
            ],
            "--precision-frames",
        ),
        (
            "u64::MAX --targets",
            vec!["bench", "ik-gap", "--targets", HUGE],
            "--targets",
        ),
        (
            "--transitions 999999999 (was a 48 GB allocation)",
            vec![
                "check",
                "collision",
                "--model",
                "models/rps20.urdf",
                "--transitions",
                "999999999",
            ],
            "1..=1000000",
        ),
    ] {
        c.refuses(what, &args, &[flag]);
    }
    let frames = c.file(
        "frames.toml",
        &format!(
            "name = \"x\"\nmodel = \"{}\"\n[planner]\nprecision_frames = 9223372036854775807\n",
            root.join("models/vgt20.urdf").display()
        ),
    );
    c.refuses(
        "precision_frames = i64::MAX in a scenario",
        &["scenario", "check", &frames],
        &["frames.toml", "precision_frames", "at most 1000"],
    );

    c.refuses(
        "an ensemble of 10^9 runs",
        &[
            "twin",
            "transition",
            "--from",
            "111",
            "--to",
            "888",
            "--ensemble",
            "1000000000",
            "--plot",
            &never_svg,
        ],
        &["--ensemble", "found 1000000000"],
    );

    // --- Hangs and runaway work.
    c.refuses(
        "a 0.4 ms transition with a plot (was an endless plot range)",
        &[
            "twin",
            "transition",
            "--from",
            "111",
            "--to",
            "888",
            "--duration-s",
            "0.0004",
            "--plot",
            &never_svg,
        ],
        &["--duration-s", "0.0004"],
    );
    let subnormal = c.file(
        "subnormal.toml",
        &format!(
            "name = \"x\"\nmodel = \"{}\"\n[twin]\ntransition = {{ from = \"111\", to = \"888\", duration_s = 1e-320 }}\n",
            root.join("models/prototype.urdf").display()
        ),
    );
    let out_dir = c.dir.join("out");
    c.refuses(
        "a scenario transition of 1e-320 s",
        &["run", &subnormal, "--out", out_dir.to_str().unwrap()],
        &["subnormal.toml", "twin.transition.duration_s", "1e-320"],
    );
    for value in ["1e308", "nan", "-1", "0"] {
        c.refuses(
            &format!("twin static --settle-s {value}"),
            &["twin", "static", "--settle-s", value],
            &["--settle-s", "at most 60"],
        );
    }
    for (flag, cmd) in [
        ("--tbt-iterations", vec!["bench", "table1"]),
        ("--precision-frames", vec!["bench", "table1"]),
        ("--ramp", vec!["bench", "table1"]),
        ("--passes", vec!["bench", "table1"]),
        ("--rfc-restarts", vec!["bench", "table1"]),
        ("--via-levels", vec!["bench", "table1"]),
        (
            "--via-levels",
            vec![
                "plan",
                "--model",
                "models/rps20.urdf",
                "--target",
                "44444444444444444444",
            ],
        ),
        ("--problems", vec!["bench", "table1"]),
        ("--problems", vec!["bench", "fig8"]),
        ("--repeats", vec!["bench", "twin"]),
        ("--static-stride", vec!["bench", "twin"]),
        ("--compare", vec!["bench", "twin"]),
        ("--converged", vec!["bench", "twin"]),
        ("--converged-pgs", vec!["bench", "twin"]),
        ("--sensitivity", vec!["bench", "twin"]),
        ("--iterations", vec!["twin", "calibrate", "-o", &never_toml]),
        ("--threads", vec!["bench", "table1"]),
        ("--threads", vec!["twin", "static"]),
        (
            "--modules",
            vec!["model", "generate", "rps", "-o", &never_toml],
        ),
    ] {
        let mut args = cmd.clone();
        args.extend([flag, "1000000000"]);
        c.refuses(
            &format!("{} {flag} 1e9", cmd[..2].join(" ")),
            &args,
            &[flag, "found 1000000000"],
        );
    }
    c.refuses(
        "--threads 100000 (was thousands of threads)",
        &["bench", "table1", "--threads", "100000"],
        &["--threads", "1..=256"],
    );
    let deep = c.file(
        "deep.urdf",
        &format!(
            "<robot name=\"x\">{}{}</robot>",
            "<a>".repeat(200_000),
            "</a>".repeat(200_000)
        ),
    );
    c.refuses(
        "URDF nested 200 000 deep (was 80 s, then a stack overflow)",
        &["model", "check", &deep],
        &["deep.urdf", "nested 65 elements deep"],
    );
    c.refuses(
        "--cells 1024 on the 3D arm (was 8.5 GB)",
        &[
            "plan",
            "--model",
            "models/rps20.urdf",
            "--target",
            "44444444444444444444",
            "--cells",
            "1024",
        ],
        &["--cells", "at most 256 in 3D"],
    );

    // --- Errors that blamed the wrong thing.
    let outside = c.file(
        "outside.toml",
        "[[box]]\ncentre_m = [5.0, 0.0, 1.0]\nhalf_extents_m = [0.1, 0.1, 0.1]\n",
    );
    c.refuses(
        "a box outside the case space names the obstacle file",
        &[
            "plan",
            "--model",
            "models/vgt20.urdf",
            "--target",
            "44444444444444444444",
            "--obstacles",
            &outside,
        ],
        &[
            "--obstacles",
            "outside.toml",
            "box 0",
            "outside the case space",
        ],
    );
    c.refuses(
        "the same box in check collision",
        &[
            "check",
            "collision",
            "--model",
            "models/vgt20.urdf",
            "--obstacles",
            &outside,
            "--transitions",
            "10",
        ],
        &["--obstacles", "outside.toml", "box 0"],
    );
    for cmd in [
        vec!["check", "collision", "--model", "models/rps20.urdf"],
        vec![
            "plan",
            "--model",
            "models/rps20.urdf",
            "--target",
            "44444444444444444444",
        ],
        vec!["bench", "table1"],
    ] {
        let mut args = cmd.clone();
        args.extend(["--cells", "0"]);
        c.refuses(
            &format!("{} --cells 0 names the flag", cmd[0]),
            &args,
            &["--cells"],
        );
    }
    let no_rod = {
        let i = prototype.find("<link name=\"m1_leg2_rod\"").unwrap();
        let j = i + prototype[i..].find("</link>").unwrap() + "</link>".len();
        c.file(
            "no_rod.urdf",
            &format!("{}{}", &prototype[..i], &prototype[j..]),
        )
    };
    c.file("no_rod.pneumatics.toml", &pneumatics);
    c.refuses(
        "a twin URDF without a rod link (was exit 1 naming no file)",
        &[
            "twin",
            "transition",
            "--model",
            &no_rod,
            "--from",
            "111",
            "--to",
            "888",
            "--no-record",
        ],
        &["no_rod.urdf", "m1_leg2_rod"],
    );
    c.refuses(
        "model check refuses the same file",
        &["model", "check", &no_rod],
        &["no_rod.urdf", "m1_leg2", "m1_leg2_rod", "not a <link>"],
    );
    let slow = c.file(
        "slow_calibration.toml",
        &calibration.replacen(
            &calibration
                .lines()
                .find(|l| l.starts_with("stroke_time_s"))
                .unwrap()
                .to_owned(),
            "stroke_time_s = 100000",
            1,
        ),
    );
    c.refuses(
        "a calibration stroke time of 1e5 s names the file and field",
        &[
            "twin",
            "transition",
            "--calibration",
            &slow,
            "--from",
            "111",
            "--to",
            "888",
            "--no-record",
        ],
        &["slow_calibration.toml", "stroke_time_s", "100000"],
    );
    c.refuses(
        "an explicit --calibration that does not exist",
        &[
            "twin",
            "transition",
            "--calibration",
            "/nonexistent/cal.toml",
            "--from",
            "111",
            "--to",
            "888",
        ],
        &["/nonexistent/cal.toml"],
    );
    c.refuses(
        "--json into /proc, before the work",
        &[
            "bench",
            "table1",
            "--problems",
            "1000",
            "--json",
            "/proc/x.json",
        ],
        &["--json", "/proc/x.json"],
    );
    c.refuses(
        "--plot into /proc names the path",
        &[
            "twin",
            "transition",
            "--from",
            "111",
            "--to",
            "888",
            "--plot",
            "/proc/x.svg",
        ],
        &["--plot", "/proc/x.svg"],
    );
    let long_line = c.file(
        "long_line.toml",
        &pneumatics.replace(
            "valve_delay_s = 0.015",
            &format!("valve_delay_s = \"{}\" x", "x".repeat(100_000)),
        ),
    );
    let (out, _) = dahm_in(
        None,
        &[
            "twin",
            "transition",
            "--pneumatics",
            &long_line,
            "--from",
            "111",
            "--to",
            "888",
        ],
    );
    assert_bad_input(
        &out,
        "a 100 KB pneumatics line",
        &["long_line.toml", "line 17, column"],
    );
    assert!(
        out.stderr.len() < 400,
        "{} bytes of error",
        out.stderr.len()
    );
    c.refuses(
        "[expect] twin_paper_orderings without a transition fails scenario check",
        &[
            "scenario",
            "check",
            "tests/scenarios_bad/orderings_without_transition.toml",
        ],
        &[
            "orderings_without_transition.toml",
            "need a twin.transition",
        ],
    );

    // --- Accepted nonsense.
    for (key, from, to) in [
        (
            "valve_delay_s",
            "valve_delay_s = 0.015",
            "valve_delay_s = nan",
        ),
        (
            "valve_delay_s",
            "valve_delay_s = 0.015",
            "valve_delay_s = inf",
        ),
        (
            "valve_delay_s",
            "valve_delay_s = 0.015",
            "valve_delay_s = -1.0",
        ),
        (
            "stiction_speed_m_per_s",
            "stiction_speed_m_per_s = 0.002",
            "stiction_speed_m_per_s = nan",
        ),
        (
            "stiction_speed_m_per_s",
            "stiction_speed_m_per_s = 0.002",
            "stiction_speed_m_per_s = -1.0",
        ),
        ("bore_m", "bore_m = 0.020", "bore_m = 1e308"),
        (
            "supply_gauge_pa",
            "supply_gauge_pa = 6.0e5",
            "supply_gauge_pa = 1e-320",
        ),
        (
            "valve_conductance_m3_per_s_pa",
            "valve_conductance_m3_per_s_pa = 3.0e-9",
            "valve_conductance_m3_per_s_pa = 1e308",
        ),
        (
            "dead_volume_cap_m3",
            "dead_volume_cap_m3 = 5.0e-6",
            "dead_volume_cap_m3 = 1e-320",
        ),
    ] {
        assert!(pneumatics.contains(from), "{from}");
        let name = format!(
            "{}.toml",
            to.split_whitespace()
                .collect::<String>()
                .replace(['=', '.'], "_")
        );
        let path = c.file(&name, &pneumatics.replacen(from, to, 1));
        c.refuses(
            &format!("pneumatics {to}"),
            &[
                "twin",
                "transition",
                "--pneumatics",
                &path,
                "--from",
                "111",
                "--to",
                "888",
                "--no-record",
            ],
            &[&name, &format!("cylinder.{key}: expected")],
        );
    }
    c.refuses(
        "twin calibrate --iterations 0 writes nothing",
        &["twin", "calibrate", "--iterations", "0", "-o", &never_toml],
        &["--iterations", "1..=100"],
    );
    c.refuses(
        "--passes 0 is refused, not changed",
        &["bench", "table1", "--passes", "0"],
        &["--passes"],
    );
    c.refuses(
        "a negative --allowable-error",
        &[
            "plan",
            "--model",
            "models/vgt20.urdf",
            "--target",
            "44444444444444444444",
            "--allowable-error",
            "-0.1",
        ],
        &["--allowable-error", "0..=1000"],
    );
    c.refuses(
        "a negative --epsilon, the old name, is refused under the one name",
        &[
            "plan",
            "--model",
            "models/vgt20.urdf",
            "--target",
            "44444444444444444444",
            "--epsilon",
            "-0.1",
        ],
        &["--allowable-error", "0..=1000"],
    );
    // Issue 24's campaign: outputs, counts, merges and work.
    let folder = c.dir.to_str().unwrap().to_owned();
    c.refuses(
        "a folder as --json output, before any work",
        &["twin", "static", "--json", &folder],
        &["--json", "is a directory"],
    );
    c.refuses(
        "--static-codes 0",
        &["bench", "twin", "--static-codes", "0"],
        &["--static-codes", "1..=4096"],
    );
    let long_arm = {
        // (7 MB on stdout: read while it runs, not through the watchdog's pipe.)
        let out = Command::new(env!("CARGO_BIN_EXE_dahm"))
            .args(["model", "generate", "rps", "--modules", "1000"])
            .output()
            .unwrap();
        assert!(out.status.success());
        c.file("rps1000.urdf", &String::from_utf8_lossy(&out.stdout))
    };
    c.refuses(
        "check collision of a long arm beyond the budget",
        &[
            "check",
            "collision",
            "--model",
            &long_arm,
            "--transitions",
            "1000000",
        ],
        &["estimated", "beyond the budget of 24 h", "--no-budget"],
    );
    let long_scenario = c.file(
        "long.toml",
        &format!(
            "name = \"long\"\nmodel = {long_arm:?}\ntarget = {{ random_problem = 1 }}\n\n[planner]\nmethod = \"both\"\nprecision_frames = 1000\n"
        ),
    );
    let never_out = c.dir.join("never_out").to_str().unwrap().to_owned();
    c.refuses(
        "three 1000-frame scenarios of a 1000-module arm beyond the budget",
        &[
            "run",
            &long_scenario,
            &long_scenario,
            &long_scenario,
            "--out",
            &never_out,
            "--no-record",
        ],
        &["estimated", "2 plan(s) of 1000 modules", "--no-budget"],
    );
    // (The --out folder is created when outputs are checked, before the work; nothing in it.)
    let written = std::fs::read_dir(&never_out).map_or(0, |d| d.count());
    assert_eq!(written, 0, "a refused run wrote into its --out folder");
    c.refuses(
        "a million Table I problems per case",
        &["bench", "table1", "--problems", "1000000"],
        &[
            "estimated",
            "bench table1",
            "beyond the budget of 24 h",
            "--no-budget",
        ],
    );
    c.refuses(
        "a million Fig. 9 problems per point",
        &["bench", "fig9", "--problems", "1000000"],
        &["estimated", "bench fig9", "--no-budget"],
    );
    let unsharded = c.file("unsharded.json", "{\"worst\": 0}");
    c.refuses(
        "merging an unsharded result",
        &["merge", &unsharded, "--json", &never_json],
        &["unsharded.json", "no dahm_part header"],
    );
    let bogus = c.file(
        "bogus_kind.json",
        &format!(
            "{{\"dahm_part\": {{\"kind\": \"bogus\", \"version\": \"{}\", \"settings\": \"\", \"shard\": {{\"index\": 0, \"count\": 1}}}}, \"result\": {{}}}}",
            env!("CARGO_PKG_VERSION")
        ),
    );
    c.refuses(
        "merging an unknown study",
        &["merge", &bogus, "--json", &never_json],
        &["bogus_kind.json", "dahm_part.kind", "unknown study"],
    );
    c.refuses(
        "a clap usage error is one line too",
        &["twin", "transition", "--from", "111"],
        &["--to"],
    );

    // Nothing was written by any refused run.
    for p in [&never_json, &never_svg, &never_toml] {
        assert!(!Path::new(p).exists(), "{p} was written");
    }
    let written = std::fs::read_dir(&out_dir).map_or(0, |d| d.count());
    assert_eq!(
        written,
        0,
        "the refused scenario wrote into {}",
        out_dir.display()
    );
}
