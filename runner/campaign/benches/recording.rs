//! What recording costs a sweep: the paper's 62 s maneuver over 100 seeds
//! (scenarios/bench/fig12_sweep_100.rhai) flown with every run recorded and with none,
//! alternately, in one process, on all cores. Prints the CPU time a run (user + system of the
//! process) of each, their ratio (goal: recorded ≤ 1.5× unrecorded, docs/performance.md) and
//! the recordings' size. `cargo bench -p campaign --bench recording [-- ROUNDS]`.
#![allow(clippy::unwrap_used)]

use campaign::{RunOptions, run_plan};
use plan::RecordPolicy;
use scenario::{ScenarioOptions, compile_file};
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
    let base = compile_file(&path, &ScenarioOptions::default()).expect("the sweep compiles").plan;
    let n = base.run_count();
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
        "{n} runs, best of {rounds}: unrecorded {:.2} ms CPU a run, recorded {:.2} ms ({:.2}×), {:.2} MB a recording",
        best[0] * 1e3,
        best[1] * 1e3,
        best[1] / best[0],
        bytes as f64 / n as f64 / 1e6
    );
}
