//! The twin's real-time factor at 1 kHz on one core (a full 2.5 s run of 333 -> 666 per
//! iteration, RTF = 2.5 s / time), and the cost of recording the run (issues 5 and 6).

#![allow(clippy::expect_used, reason = "a benchmark aborts on a broken fixture")]

use criterion::{Criterion, criterion_group, criterion_main};
use dahm::kinematics::Code;
use dahm::telemetry::rerun_log::TwinRecorder;
use dahm::telemetry::{RecordOptions, Recorder};
use dahm::twin::inputs::{MissingCalibration, TwinInputs};
use dahm::twin::replay::{NoSink, run_transition};

fn benches(c: &mut Criterion) {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let path = root.join("models/prototype.urdf");
    let model = dahm::model::load(&path).expect("model");
    let inputs =
        TwinInputs::load(model, &path, None, None, MissingCalibration::Fail).expect("twin inputs");
    let (from, to): (Code, Code) = ("333".parse().expect("code"), "666".parse().expect("code"));
    // The model is built once; every iteration runs a fresh state of it.
    let model = inputs
        .model(&dahm::twin::TwinSettings::default())
        .expect("twin model");
    let build = || dahm::twin::Twin::new(model.clone(), &from).expect("twin");
    let mut group = c.benchmark_group("twin");
    group.sample_size(10);
    group.bench_function("full_run_2_5_s_333_666_no_record", |b| {
        b.iter(|| {
            let mut t = build();
            run_transition(&mut t, &from, &to, 1.0, 2.5, &mut NoSink)
        })
    });
    let dir = std::env::temp_dir().join("dahm-bench-twin");
    group.bench_function("full_run_2_5_s_333_666_recorded", |b| {
        b.iter(|| {
            let rec = Recorder::open(
                "dahm",
                &RecordOptions {
                    save: Some(dir.join("twin.rrd")),
                    ..RecordOptions::default()
                },
            )
            .expect("recorder");
            let mut t = build();
            let run = {
                let mut sink = TwinRecorder::new(&rec, t.settings().dt_s);
                run_transition(&mut t, &from, &to, 1.0, 2.5, &mut sink)
            };
            rec.finish().expect("finish");
            run
        })
    });
    group.finish();
}

criterion_group!(twin, benches);
criterion_main!(twin);
