//! A 100-point sweep of the paper's 62 s maneuver (scenarios/bench/fig12_sweep_100.rhai),
//! every run simulated with its nonlinear prediction, judged and recorded to MCAP, on all
//! cores (goal: under 5 s on the 2-core machine).
#![allow(clippy::unwrap_used)]

use campaign::{RunOptions, run_plan};
use criterion::{Criterion, criterion_group, criterion_main};
use scenario::{ScenarioOptions, compile_file};
use sim::verdict::Verdict;
use std::path::Path;

fn bench(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/bench/fig12_sweep_100.rhai");
    let plan = compile_file(&path, &ScenarioOptions::default()).expect("the sweep compiles").plan;
    assert_eq!(plan.run_count(), 100);
    let dir = std::env::temp_dir().join(format!("hssv-bench-sweep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let opts = RunOptions { out_dir: Some(dir.clone()), scenario: "bench".into(), ..RunOptions::default() };
    let mut g = c.benchmark_group("sweep");
    g.sample_size(10);
    g.bench_function("fig12_100_points_recorded", |b| {
        b.iter(|| {
            let r = run_plan(&plan, &opts, &|_, _| {});
            assert_eq!(r.runs.len(), 100);
            assert!(r.runs.iter().all(|r| r.verdict == Verdict::Pass && r.artifact.is_some()));
        })
    });
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
