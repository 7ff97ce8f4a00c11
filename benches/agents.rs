//! Agent benchmarks (not timed tests): `cargo bench --bench agents -- MODE`.
//!
//! - `sweep`: a 10,000-point seed sweep (`HSSV_BENCH_POINTS`) run by `hssv serve` alone (its
//!   own workers, one per core), then by `hssv serve` with `embedded_sims = false` and 2
//!   `hssv agent` processes of one slot each on the same machine: runs/s of both and the
//!   ratio (goal: the agents reach at least 90% of the local throughput).
//! - `dispatch`: the coordinator alone: `HSSV_BENCH_RUNS` (20,000) queued runs handed out to
//!   `HSSV_BENCH_AGENTS` (16) lightweight agents in this process that claim 200 at a time
//!   and report each at once with 20 metrics (no flight, no recording): runs/s through claim
//!   and report, on SQLite, and on PostgreSQL when `HSSV_BENCH_PG` (or `HSSV_TEST_PG`) names
//!   a cluster (goal ≥ 2,000 runs/s on PostgreSQL).
//! - `memory`: the same dispatch of a 100,000-run sweep (`HSSV_BENCH_RUNS`), sampling the
//!   server's resident memory every second: it stays flat (no per-run state beyond the queue).
//! - `load`: the coordinator's intake against its goal: `HSSV_BENCH_RUNS` (100,000) points
//!   handed to `HSSV_BENCH_AGENTS` (100) lightweight agents at once, each claiming
//!   `HSSV_BENCH_BATCH` (1,000, the claim's cap) and reporting the whole block in one
//!   request, on PostgreSQL when `HSSV_BENCH_PG` (or `HSSV_TEST_PG`) names a cluster, else
//!   SQLite; point results/s beside the goal (≥ 100,000/s) and the server's memory.
//!
//! The server is the real `hssv serve` process (release build; `HSSV_BENCH_HSSV` names
//! another revision's binary) with a fresh data folder.

#![allow(clippy::unwrap_used)]

mod support;
use serde_json::{Value, json};
use server::client::Client;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use support::{Proc, fresh, serve, status_kib};

/// 1.5 s of simulated time per run.
const SHORT: &str = "settle(0.5); pitch_to(deg(2.0)); hold(1.0);";

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn agent(dir: &Path, name: &str, url: &str) -> Proc {
    let log = std::fs::File::create(dir.join(format!("agent-{name}.log"))).unwrap();
    Proc(
        Command::new(support::hssv())
            .args(["agent", "--server", url, "--slots", "1", "--batch", "64", "--name", name, "--work-dir"])
            .arg(dir.join(format!("work-{name}")))
            .stdout(Stdio::from(log.try_clone().unwrap()))
            .stderr(Stdio::from(log))
            .spawn()
            .expect("start hssv agent"),
    )
}

/// Most points one script may sweep (the scenario sandbox's cap): larger totals are
/// submitted as several sweeps.
const SWEEP_MAX: usize = 10_000;

/// Submits `points` seed runs; the campaigns with their sizes.
async fn submit(c: &Client, points: usize) -> Vec<(i64, usize)> {
    let mut out = Vec::new();
    let mut first = 1;
    while first <= points {
        let last = (first + SWEEP_MAX - 1).min(points);
        let src = format!("sweep(\"seed\", {first}..={last}); {SHORT}");
        let r = c.post_json("/api/v1/runs", &json!({"name": "bench", "source": src})).await.unwrap();
        assert_eq!(r.status, 201, "{}", r.text());
        out.push((r.json().unwrap()["campaign"]["id"].as_i64().unwrap(), last - first + 1));
        first = last + 1;
    }
    out
}

async fn wait_campaign(c: &Client, campaigns: &[(i64, usize)]) {
    for (campaign, points) in campaigns {
        loop {
            let v = c.get(&format!("/api/v1/campaigns/{campaign}")).await.unwrap().json().unwrap();
            if v["finished"].as_u64() == Some(*points as u64) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
}

async fn sweep_bench() {
    let points = env_usize("HSSV_BENCH_POINTS", 10_000);
    let base = format!("body_limit_bytes = 4194304\n[limits]\nsweep_points = {}\n", points.min(SWEEP_MAX));
    // 1. hssv serve alone.
    let dir = fresh("agents", "local");
    let (_s, url) = serve(&dir, &base, None);
    let c = Client::with_token(&url, "").unwrap();
    // Timed from the moment the runs are queued (the sweep's compilation is the same on both).
    let camp = submit(&c, points).await;
    let t = Instant::now();
    wait_campaign(&c, &camp).await;
    let local = t.elapsed().as_secs_f64();
    drop(_s);
    // 2. The coordinator with two agents.
    let dir = fresh("agents", "agents");
    let (_s, url) = serve(&dir, &format!("{base}[agents]\nembedded_sims = false\n"), None);
    let c = Client::with_token(&url, "").unwrap();
    let _a = agent(&dir, "a", &url);
    let _b = agent(&dir, "b", &url);
    let camp = submit(&c, points).await;
    let t = Instant::now();
    wait_campaign(&c, &camp).await;
    let remote = t.elapsed().as_secs_f64();
    let (lr, rr) = (points as f64 / local, points as f64 / remote);
    println!(
        "sweep of {points} points: serve alone {local:.2} s ({lr:.0} runs/s); serve + 2 agents {remote:.2} s \
         ({rr:.0} runs/s); agents/local {:.1}%",
        100.0 * rr / lr
    );
}

/// One lightweight agent: claims `batch` at a time and reports each at once, until a claim
/// comes back empty twice.
async fn light_agent(url: String, name: String, batch: u32) -> usize {
    let c = Client::with_token(&url, "").unwrap();
    let reg = c
        .post_json("/api/v1/agents", &json!({"name": name, "sim_slots": batch}))
        .await
        .unwrap()
        .json()
        .unwrap();
    let id = reg["agent_id"].as_i64().unwrap();
    let metrics: Vec<Value> =
        (0..20).map(|i| json!({"name": format!("metric_{i:02}"), "value": i as f64 * 0.5})).collect();
    let mut done = 0;
    let mut empty = 0;
    loop {
        let got = c
            .post_json(&format!("/api/v1/agents/{id}/claim"), &json!({"sim": batch, "wait_ms": 200}))
            .await
            .unwrap()
            .json()
            .unwrap();
        let runs = got["runs"].as_array().cloned().unwrap_or_default();
        if runs.is_empty() {
            empty += 1;
            if empty >= 2 {
                return done;
            }
            continue;
        }
        let now = server::clock::now_ms();
        let reports: Vec<Value> = runs
            .iter()
            .map(|r| {
                json!({"id": r["id"], "status": "done", "verdict": "pass", "error": null, "vehicle": null,
                       "controller": null, "controller_hash": null, "seed": 1, "steps_json": null,
                       "metrics": metrics, "checks": [], "events": [], "recording": null, "finished_at": now})
            })
            .collect();
        let r =
            c.post_json(&format!("/api/v1/agents/{id}/report"), &json!({"reports": reports})).await.unwrap();
        let r = r.json().unwrap();
        done += r["accepted"].as_array().map_or(0, Vec::len);
    }
}

async fn dispatch(
    runs: usize,
    agents: usize,
    database: Option<&str>,
    label: &str,
    sample_memory: bool,
) -> f64 {
    dispatch_in_blocks(runs, agents, 200, database, label, sample_memory).await
}

/// [`dispatch`] with claims of `batch`: the results/s the coordinator took in.
async fn dispatch_in_blocks(
    runs: usize,
    agents: usize,
    batch: u32,
    database: Option<&str>,
    label: &str,
    sample_memory: bool,
) -> f64 {
    let dir = fresh("agents", label);
    // The lightweight agents send no heartbeat: a block must be reported within its lease (the
    // longest allowed), or it lapses and is handed out again, and the requeue is measured
    // instead. So claims × agents in flight must be reportable in a minute (HSSV_BENCH_BATCH).
    let config = format!(
        "body_limit_bytes = 8388608\n[limits]\nsweep_points = {}\n[agents]\nembedded_sims = false\nlease_s = 60\n",
        runs.min(SWEEP_MAX)
    );
    let (s, url) = serve(&dir, &config, database);
    let pid = s.0.id();
    let c = Client::with_token(&url, "").unwrap();
    let t = Instant::now();
    let camp = submit(&c, runs).await;
    let submitted = t.elapsed().as_secs_f64();
    let rss_start = status_kib(pid, "VmRSS");
    let samples = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let sampler = sample_memory.then(|| {
        let samples = samples.clone();
        tokio::spawn(async move {
            for _ in 0..3600 {
                samples.lock().unwrap().push(status_kib(pid, "VmRSS"));
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        })
    });
    let t = Instant::now();
    let tasks: Vec<_> =
        (0..agents).map(|i| tokio::spawn(light_agent(url.clone(), format!("light-{i}"), batch))).collect();
    let mut done = 0;
    for t in tasks {
        done += t.await.unwrap();
    }
    let took = t.elapsed().as_secs_f64();
    wait_campaign(&c, &camp).await;
    println!(
        "dispatch on {label}: {done} runs through {agents} lightweight agents (claims of {batch}, 20 metrics each) \
         in {took:.2} s = {:.0} runs/s (submission of the {runs}-point sweep took {submitted:.1} s)",
        done as f64 / took
    );
    if let Some(h) = sampler {
        h.abort();
        let s = samples.lock().unwrap().clone();
        let (min, max) = (s.iter().min().copied().unwrap_or(0), s.iter().max().copied().unwrap_or(0));
        let tenth = |i: usize| s.get(i * s.len().saturating_sub(1) / 10).copied().unwrap_or(0);
        let deciles: Vec<String> = (0..=10).map(|i| tenth(i).to_string()).collect();
        println!(
            "server memory (VmRSS, kB): {rss_start} after the submission; during the dispatch min {min}, max {max}; \
             at each tenth of it: {}",
            deciles.join(" ")
        );
    }
    done as f64 / took
}

/// A fresh database in the PostgreSQL cluster of HSSV_BENCH_PG / HSSV_TEST_PG, if any.
async fn pg_database(label: &str) -> Option<String> {
    let admin = std::env::var("HSSV_BENCH_PG").or_else(|_| std::env::var("HSSV_TEST_PG")).ok()?;
    let name = format!("hssv_bench_{label}_{}", std::process::id());
    Some(server::store::create_database(&admin, &name).await.expect("create the bench database"))
}

fn main() {
    let mode = std::env::args().skip(1).find(|a| !a.starts_with('-')).unwrap_or_else(|| "dispatch".into());
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    rt.block_on(async {
        match mode.as_str() {
            "sweep" => sweep_bench().await,
            "dispatch" => {
                let runs = env_usize("HSSV_BENCH_RUNS", 20_000);
                let agents = env_usize("HSSV_BENCH_AGENTS", 16);
                dispatch(runs, agents, None, "sqlite", false).await;
                match pg_database("dispatch").await {
                    Some(db) => {
                        dispatch(runs, agents, Some(&db), "postgres", false).await;
                    }
                    None => println!("dispatch on postgres: skipped (set HSSV_BENCH_PG or HSSV_TEST_PG)"),
                }
            }
            "memory" => {
                let runs = env_usize("HSSV_BENCH_RUNS", 100_000);
                let agents = env_usize("HSSV_BENCH_AGENTS", 16);
                match pg_database("memory").await {
                    Some(db) => dispatch(runs, agents, Some(&db), "postgres", true).await,
                    None => dispatch(runs, agents, None, "sqlite", true).await,
                };
            }
            "load" => {
                let runs = env_usize("HSSV_BENCH_RUNS", 100_000);
                let agents = env_usize("HSSV_BENCH_AGENTS", 100);
                let batch = env_usize("HSSV_BENCH_BATCH", 1000) as u32;
                let rate = match pg_database("load").await {
                    Some(db) => dispatch_in_blocks(runs, agents, batch, Some(&db), "postgres", true).await,
                    None => dispatch_in_blocks(runs, agents, batch, None, "sqlite", true).await,
                };
                println!(
                    "coordinator intake: {rate:.0} point results/s from {agents} agents; goal >= 100000/s: {}",
                    if rate >= 100_000.0 { "met" } else { "not met" }
                );
            }
            other => eprintln!("unknown mode '{other}': sweep, dispatch, memory or load"),
        }
    });
}
