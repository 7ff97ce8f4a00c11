//! `hssv bench realtime --runs N`: short rig runs against the emulator process at the rig's
//! default limits, the trip rate and what went with it (docs/rig-protocol.md §4). The test
//! checks the report, not the rate: whether this machine holds the defaults is the figure.

use serde_json::Value;
use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn rt_the_trip_rate_bench_flies_its_runs_at_the_default_limits_and_its_counts_add_up() {
    let dir = std::env::temp_dir().join(format!("hssv-bench-trips-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let start = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["bench", "realtime", "--runs", "2", "--run-s", "3", "--json", "--dir"])
        .arg(&dir)
        .output()
        .expect("hssv runs");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // Each run's wait is bounded by the bench itself (its timeline + 60 s).
    assert!(
        start.elapsed() < crate::support::budget(Duration::from_secs(2 * 63 + 60)),
        "{:?}",
        start.elapsed()
    );
    let r: Value = serde_json::from_slice(&out.stdout).expect("the report is JSON");
    let n = |k: &str| r[k].as_u64().unwrap_or_else(|| panic!("{k} missing: {r:#}"));

    // The limits it flew at are the rig's defaults: the server's [rig] names none.
    let d = rig::config::RigLimits::default();
    let l = &r["limits"];
    assert_eq!(l["max_late_ms"].as_f64(), Some(d.max_late_ms), "{r:#}");
    assert_eq!(l["watchdog_ms"].as_u64(), Some(d.watchdog_ms), "{r:#}");
    assert_eq!(l["link_watchdog_ms"].as_u64(), Some(d.link_watchdog_ms), "{r:#}");
    assert_eq!(l["stale_ms"].as_u64(), Some(d.stale_ms), "{r:#}");
    assert_eq!(l["max_overruns_in_row"].as_u64(), Some(d.max_overruns_in_row), "{r:#}");

    // Every run is counted once, every trip and refusal under one kind.
    assert_eq!(n("runs"), 2);
    let (flown, tripped, refused, other) = (n("flown"), n("tripped"), n("refused"), n("other"));
    assert_eq!(flown + tripped + refused + other, 2, "{r:#}");
    let sum = |k: &str| r[k].as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum::<u64>();
    assert_eq!(sum("trips_by_kind"), tripped, "{r:#}");
    assert_eq!(sum("refusals_by_kind"), refused, "{r:#}");
    for kind in r["trips_by_kind"].as_object().unwrap().keys() {
        assert!(!kind.chars().any(|c| c.is_ascii_digit()), "a kind without its figures: {kind}");
    }
    let rate = r["trip_rate"].as_f64().unwrap();
    assert!((rate - tripped as f64 / (flown + tripped).max(1) as f64).abs() < 1e-12, "{r:#}");

    let runs = r["per_run"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    for run in runs {
        let outcome = run["outcome"].as_str().unwrap();
        assert!(["flown", "tripped", "refused", "other"].contains(&outcome), "{run}");
        // A trip or a refusal says why; a flown run has nothing to say.
        assert_eq!(run["reason"].is_string(), outcome != "flown", "{run}");
    }

    // Lateness from every run whose loop ran, ordered; the load of the machine beside it.
    if flown + tripped > 0 {
        let x = &r["lateness"];
        let (p50, p99, max) =
            (x["p50_us"].as_f64().unwrap(), x["p99_us"].as_f64().unwrap(), x["max_us"].as_f64().unwrap());
        assert!(x["runs"].as_u64().unwrap() >= flown, "{r:#}");
        assert!(0.0 <= p50 && p50 <= p99 && p99 <= max, "{r:#}");
    }
    let load = &r["load"];
    assert!(load["cpus"].as_u64().unwrap() >= 1, "{r:#}");
    let (lo, mean, hi) =
        (load["min"].as_f64().unwrap(), load["mean"].as_f64().unwrap(), load["max"].as_f64().unwrap());
    assert!(0.0 <= lo && lo <= mean && mean <= hi, "{r:#}");
}

#[test]
fn the_trip_rate_bench_refuses_a_run_count_or_length_out_of_range_with_the_bounds() {
    for (args, want) in [
        (["--runs", "1001", "--run-s", "3"], "--runs must be at most 1000, got 1001"),
        (["--runs", "2", "--run-s", "0.5"], "--run-s must be between 2 and 600 s, got 0.5"),
        (["--runs", "2", "--run-s", "NaN"], "--run-s must be between 2 and 600 s, got NaN"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_hssv"))
            .args(["bench", "realtime"])
            .args(args)
            .output()
            .expect("hssv runs");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(want), "{args:?}: {err}");
    }
}
