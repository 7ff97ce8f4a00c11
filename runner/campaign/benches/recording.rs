//! What a run of a sweep costs beyond its loop, and what recording adds: the paper's 62 s
//! maneuver over 100 seeds (scenarios/bench/fig12_sweep_100.rhai; `HSSV_BENCH_SEEDS` for
//! another count) flown with every run recorded and with none, alternately, in one process, on
//! all cores, and the hybrid loop alone on that maneuver (one thread, its configuration prepared
//! once as a sweep does, no prediction, metrics or
//! checks). Prints the CPU time a run (user + system of the process) of each and the ratios
//! (goals, docs/performance.md: unrecorded ≤ 1.3× the loop; recorded ≤ 1.5× unrecorded) and
//! the recordings' size. `cargo bench -p campaign --bench recording [-- ROUNDS]`.
#![allow(clippy::unwrap_used)]

use campaign::run::{Discard, RunSpec};
use campaign::{RunOptions, run_plan};
use plan::RecordPolicy;
use scenario::{ScenarioOptions, compile_file, compile_str, find_lib_dir};
use std::path::Path;

/// CPU time of this process so far (user + system), s, from `/proc/self/stat` (clock ticks).
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap();
    // The fields after the command name (which is in parentheses and may hold spaces).
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
    ticks / 100.0
}

fn main() {
    let rounds: usize = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(3);
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/bench/fig12_sweep_100.rhai");
    let seeds: usize = std::env::var("HSSV_BENCH_SEEDS").ok().and_then(|v| v.parse().ok()).unwrap_or(100);
    let base = if seeds == 100 {
        compile_file(&path, &ScenarioOptions::default()).expect("the sweep compiles").plan
    } else {
        let src = std::fs::read_to_string(&path).unwrap().replace("1..=100", &format!("1..={seeds}"));
        let opts = ScenarioOptions { lib_dir: find_lib_dir(&path), ..ScenarioOptions::default() };
        compile_str(&src, "fig12_seeds", &opts).expect("the sweep compiles").plan
    };
    let n = base.run_count();
    assert_eq!(n, seeds);
    // The loop alone: the paper maneuver as the hybrid_loop bench flies it, 20 times on this thread.
    let paper =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/paper/fig12_tracking_and_gust.rhai");
    let spec = RunSpec::from_plan(&compile_file(&paper, &ScenarioOptions::default()).unwrap().plan).unwrap();
    // Prepared once, as every seed of a sweep shares its configuration's preparation.
    let mut prepared = spec.prepare().unwrap();
    prepared.prediction = Default::default();
    let mut best_loop = f64::INFINITY;
    for _ in 0..rounds {
        let c0 = cpu_s();
        for _ in 0..20 {
            std::hint::black_box(spec.execute_prepared(&prepared, &mut Discard).unwrap().stats.steps);
        }
        best_loop = best_loop.min((cpu_s() - c0) / 20.0);
    }
    let dir = std::env::temp_dir().join(format!("hssv-bench-recording-{}", std::process::id()));
    let mut best = [f64::INFINITY; 2];
    let mut bytes = 0u64;
    for round in 0..rounds {
        for (k, policy) in [RecordPolicy::None, RecordPolicy::All].into_iter().enumerate() {
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            let mut plan = base.clone();
            plan.config.record = Some(policy);
            let out_dir = (policy == RecordPolicy::All).then(|| dir.clone());
            let opts = RunOptions { out_dir, scenario: "bench".into(), ..RunOptions::default() };
            let c0 = cpu_s();
            let r = run_plan(&plan, &opts, &|_, _| {});
            let cpu = (cpu_s() - c0) / n as f64;
            assert_eq!(r.runs.len(), n);
            let files: Vec<_> = r.runs.iter().filter_map(|r| r.artifact.clone()).collect();
            assert_eq!(files.len(), if k == 1 { n } else { 0 }, "recorded runs");
            if k == 1 {
                bytes = files.iter().map(|f| std::fs::metadata(f).unwrap().len()).sum();
            }
            best[k] = best[k].min(cpu);
            println!("round {round}: {policy:?}: {:.2} ms CPU a run", cpu * 1e3);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "{n} runs, best of {rounds}: the hybrid loop alone {:.2} ms CPU; unrecorded {:.2} ms CPU a run ({:.2}× the \
         loop), recorded {:.2} ms ({:.2}× unrecorded), {:.2} MB a recording",
        best_loop * 1e3,
        best[0] * 1e3,
        best[0] / best_loop,
        best[1] * 1e3,
        best[1] / best[0],
        bytes as f64 / n as f64 / 1e6
    );
}
