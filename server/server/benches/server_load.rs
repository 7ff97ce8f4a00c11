//! Server benchmark (not a timed test): `cargo bench -p server --bench server_load`.
//!
//! 1. A 200-point sweep (the paper's 62 s maneuver, seeds 1..=200) submitted over REST:
//!    wall time until every run is done, stored and recorded (target < 15 s on 2 cores).
//! 2. 50 WebSocket clients watching one real-time simulated run at 50 Hz: the latency from
//!    the moment each sample is due on the wall clock to its arrival at a client (target
//!    p99 < 100 ms), frames per client, and samples the loop's live sink had to drop.
//!
//! The server runs in this process on an ephemeral port with a fresh data folder; the
//! clients share the machine with it. `HSSV_BENCH_POINTS` and `HSSV_BENCH_CLIENTS` change
//! the sizes.
#![allow(clippy::unwrap_used)]

use serde_json::{Value, json};
use server::client::Client;
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

async fn sweep(client: &Client, data: &std::path::Path, points: usize) {
    let src = format!(
        "import \"paper\" as paper;\nvehicle(\"tunnel-scale-2015\");\ncontroller(\"reference\");\n\
         paper::fig12();\nsweep(\"seed\", 1..={points});\nexpect(\"overshoot_pct_max\", \"<\", 35.0);\n"
    );
    let t0 = Instant::now();
    let r = client.post_json("/api/v1/runs", &json!({"name": "bench_sweep", "source": src})).await.unwrap();
    assert_eq!(r.status, 201, "{}", r.text());
    let submitted = t0.elapsed();
    let v = r.json().unwrap();
    let campaign = v["campaign"]["id"].as_i64().unwrap();
    loop {
        let c = client.get(&format!("/api/v1/campaigns/{campaign}")).await.unwrap().json().unwrap();
        if c["finished"].as_u64() == Some(points as u64) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let total = t0.elapsed();
    let list =
        client.get(&format!("/api/v1/runs?campaign={campaign}&limit=1000")).await.unwrap().json().unwrap();
    let runs = list["runs"].as_array().unwrap();
    let done = runs.iter().filter(|r| r["status"] == "done").count();
    let pass = runs.iter().filter(|r| r["verdict"] == "pass").count();
    let mut bytes = 0u64;
    let mut files = 0usize;
    for e in std::fs::read_dir(data.join("runs")).unwrap().flatten() {
        for f in std::fs::read_dir(e.path()).unwrap().flatten() {
            if f.file_name().to_string_lossy().ends_with(".mcap") {
                files += 1;
                bytes += f.metadata().map_or(0, |m| m.len());
            }
        }
    }
    println!(
        "sweep: {points} points of 62 s: submitted (compiled, checked, stored) in {:.3} s, \
         all done in {:.2} s ({:.1} ms per run per core); {done} done, {pass} pass; \
         {files} MCAP files, {:.1} MB",
        submitted.as_secs_f64(),
        total.as_secs_f64(),
        total.as_secs_f64() * 1000.0 * 2.0 / points as f64,
        bytes as f64 / 1e6
    );
}

async fn watchers(client: &Client, clients: usize, slots: usize) {
    // 20 s: settle, two steps, 8 s of gust.
    let src = "tunnel_speed(4.39);\nsettle(2.0);\npitch_to(deg(5.0)); hold(4.0);\npitch_to(deg(0.0)); hold(4.0);\n\
               segment(\"gust\"); gust_on(0.5, deg(1.0)); hold(10.0); gust_off();\n";
    // Blockers fill every simulation slot so the run stays queued while the clients subscribe.
    let mut blockers = Vec::new();
    for _ in 0..slots {
        let b = json!({"name": "blocker", "source": "settle(0.5); hold(590.0);", "priority": 10});
        let r = client.post_json("/api/v1/runs", &b).await.unwrap().json().unwrap();
        blockers.push(r["runs"][0]["id"].as_i64().unwrap());
    }
    let r = client
        .post_json("/api/v1/runs", &json!({"name": "watched", "source": src, "realtime": true}))
        .await
        .unwrap();
    assert_eq!(r.status, 201, "{}", r.text());
    let id = r.json().unwrap()["runs"][0]["id"].as_i64().unwrap();
    let mut tasks = Vec::new();
    let (ready_tx, mut ready_rx) = tokio::sync::mpsc::channel::<()>(clients);
    for _ in 0..clients {
        let c = client.clone();
        let ready = ready_tx.clone();
        tasks.push(tokio::spawn(async move {
            let mut live = c.live(&format!("status=true&run={id}&rate_hz=50")).await.unwrap();
            let mut acks = 0;
            while acks < 2 {
                let m = live.next().await.unwrap().unwrap();
                if m["type"] == "subscribed" {
                    acks += 1;
                }
            }
            ready.send(()).await.unwrap();
            let mut lat = Vec::new();
            loop {
                let Some(m) = live.next().await.unwrap() else { break };
                let now = server::clock::now_us();
                match m["type"].as_str() {
                    Some("telemetry") => {
                        if let Some(due) = m["due_us"].as_i64() {
                            lat.push((now - due) as f64 / 1000.0);
                        }
                    }
                    Some("status")
                        if m["run"] == id && m["status"] != "running" && m["status"] != "queued" =>
                    {
                        break;
                    }
                    _ => {}
                }
            }
            lat
        }));
    }
    for _ in 0..clients {
        ready_rx.recv().await.unwrap();
    }
    for b in blockers {
        // Stops a running blocker (202), or finds it done (409).
        let _ = client.post_json(&format!("/api/v1/runs/{b}/cancel"), &json!({})).await.unwrap();
    }
    let t0 = Instant::now();
    let mut all = Vec::new();
    let mut per_client = Vec::new();
    for t in tasks {
        let lat = t.await.unwrap();
        per_client.push(lat.len());
        all.extend(lat);
    }
    let wall = t0.elapsed();
    all.sort_by(f64::total_cmp);
    per_client.sort_unstable();
    let run: Value = client.get(&format!("/api/v1/runs/{id}")).await.unwrap().json().unwrap();
    let dropped: Vec<&str> = run["events"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|e| e["kind"] == "live")
        .filter_map(|e| e["message"].as_str())
        .collect();
    println!(
        "live: {clients} clients × 50 Hz on a 20 s real-time run (wall {:.2} s, verdict {}): \
         {} frames, per client min {} / max {}; latency from due time p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; \
         live-sink drops: {}",
        wall.as_secs_f64(),
        run["verdict"],
        all.len(),
        per_client.first().copied().unwrap_or(0),
        per_client.last().copied().unwrap_or(0),
        percentile(&all, 50.0),
        percentile(&all, 99.0),
        all.last().copied().unwrap_or(f64::NAN),
        if dropped.is_empty() { "0".to_string() } else { dropped.join("; ") }
    );
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing: run small then.
    let full = std::env::args().any(|a| a == "--bench");
    let points = env_usize("HSSV_BENCH_POINTS", if full { 200 } else { 4 });
    let clients = env_usize("HSSV_BENCH_CLIENTS", if full { 50 } else { 2 });
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dir = std::env::temp_dir().join(format!("hssv-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let slots = std::thread::available_parallelism().map_or(1, |n| n.get());
        let config = server::Config {
            bind: "127.0.0.1:0".into(),
            sim_slots: slots,
            data: dir.join("data"),
            scenario_lib: Some(root.join("scenarios/lib")),
            no_auth: true,
            ..server::Config::default()
        };
        let running = server::start(config).await.unwrap();
        let client = Client::new(&format!("http://{}", running.addr)).unwrap();
        println!("server on {} with {slots} cores", running.addr);
        sweep(&client, &dir.join("data"), points).await;
        if full || clients > 0 {
            watchers(&client, clients, slots).await;
        }
        running.stop().await.unwrap();
    });
    let _ = std::fs::remove_dir_all(&dir);
}
