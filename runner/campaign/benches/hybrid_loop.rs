//! The paper's 62 s Fig. 12 maneuver (docs/model.md §11) at 1 kHz: the hybrid loop on the
//! simulated transducer (goal < 10 ms, over 6,000× real time) and the nonlinear
//! prediction with RK4 (goal < 40 ms), each on one core; and a run from scratch, which adds
//! the configuration's seed-free preparation (its loop analysis above all).
#![allow(clippy::unwrap_used)]

use campaign::run::{Discard, RunSpec};
use criterion::{Criterion, criterion_group, criterion_main};
use plan::Backend;
use scenario::{ScenarioOptions, compile_file};
use std::hint::black_box;
use std::path::Path;
use std::sync::Arc;

fn paper_spec(backend: Backend) -> RunSpec {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/paper/fig12_tracking_and_gust.rhai");
    let plan = compile_file(&path, &ScenarioOptions::default()).expect("the paper scenario compiles").plan;
    let mut spec = RunSpec::from_plan(&plan).expect("the paper scenario resolves");
    spec.backend = backend;
    spec
}

fn bench(c: &mut Criterion) {
    let sim = paper_spec(Backend::Sim);
    assert!((sim.timeline.duration_s - 62.0).abs() < 1e-9);
    // The seed-free part (trim, linear model, ZOH, the loop analysis, the prediction) is
    // computed once per configuration and shared by every seed: the loop is measured without it.
    let prepared = sim.prepare().unwrap();
    let mut loop_only = prepared.clone();
    loop_only.prediction = Arc::default();
    let mut g = c.benchmark_group("fig12_62s_1khz");
    g.sample_size(30);
    g.bench_function("hybrid_sim_transducer", |b| {
        b.iter(|| black_box(sim.execute_prepared(&loop_only, &mut Discard).unwrap().stats.steps))
    });
    g.bench_function("nonlinear_prediction_rk4", |b| b.iter(|| black_box(sim.predict().unwrap().len())));
    g.bench_function("run_with_prediction_and_metrics", |b| {
        b.iter(|| black_box(sim.execute_prepared(&prepared, &mut Discard).unwrap().metrics.values.len()))
    });
    // What a configuration's first seed pays besides the prediction: trim, linear model, ZOH
    // and the loop analysis's margins (docs/model.md §10).
    g.bench_function("run_from_scratch_without_prediction", |b| {
        b.iter(|| black_box(sim.execute(Vec::new(), &mut Discard).unwrap().stats.steps))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
