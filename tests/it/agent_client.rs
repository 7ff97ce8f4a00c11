//! The agent's side of the lease protocol (`client::agent`) against a real `hssv serve`,
//! with a flyer that flies nothing and answers a canned report: the claim, the upload of a
//! recording larger than one chunk, the batched report and the exit once idle, each seen
//! from the server's side (the runs done with the report's metric and the server's own verdict:
//! a "pass" with no checks judged nothing, so inconclusive; the recording read back byte for byte).

use crate::support::server as server_support;

use api::agents::{ClaimedRun, RunReport};
use client::agent::{Flyer, TelemetryTx};
use serde_json::json;
use server_support::{Server, fresh_dir, hssv_token, idle_agent, run_id};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(60);
const SHORT: &str = "settle(0.5); pitch_to(deg(2.0)); hold(1.0);";
/// More than two of the protocol's 512 KiB chunks.
const RECORDING_BYTES: usize = 1_300_000;

/// A genuine recording of run `run` (the server keeps only a complete MCAP with a run's
/// channels), made larger than two chunks with samples whose digits barely compress.
fn write_recording(path: &Path, run: &ClaimedRun) -> Vec<u8> {
    use model::vehicle::{State, Surfaces};
    use sim::engine::{Sample, Telemetry};
    use sim::plant::Observation;
    use sim::transducer::{Gust, SurfaceForces};
    let mut seed = 0x9e37_79b9_7f4a_7c15_u64 ^ run.id as u64;
    let mut noise = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let info = record::RunInfo {
        scenario: format!("canned-{}", run.id),
        plan_json: run.plan_json.clone(),
        backend: "sim".into(),
        ..Default::default()
    };
    let mut rec = record::Recorder::new(path, &info).unwrap().with_compression(record::Compression::Lz4);
    let mut i = 0usize;
    while rec.samples() < 100
        || std::fs::metadata(rec.part_path()).map_or(0, |m| m.len()) < RECORDING_BYTES as u64
    {
        let t = i as f64 * 0.005;
        rec.sample(&Sample {
            t,
            obs: Observation {
                state: State {
                    u: 4.39 + 0.01 * noise(),
                    w: 0.02 * noise(),
                    q: 0.3 * noise(),
                    theta: 0.08 * noise(),
                },
                surfaces: Surfaces { cav: 0.05 * noise(), fin: 0.02 * noise() },
                forces: SurfaceForces { cav: noise(), fin: noise() },
                counts: [(noise() * 1e6) as i32; 6],
                gust_angle: 0.01 * noise(),
                status: 0,
            },
            theta_ref: 0.0,
            q_ref: 0.1 * noise(),
            cmd: Surfaces { cav: 0.05 * noise(), fin: 0.0 },
            saturated: false,
            gust: Gust { on: false, amplitude: 0.0, frequency_hz: 0.5, phase_rad: 0.0 },
        });
        rec.flush();
        i += 1;
    }
    let done = rec.finish(None).unwrap();
    std::fs::read(done).unwrap()
}

/// Writes a genuine recording and reports the run done with verdict pass and no checks: the
/// server judges the report again, and a run that judged nothing is inconclusive.
struct Canned(std::sync::Mutex<std::collections::BTreeMap<i64, Vec<u8>>>);

impl Flyer for Canned {
    fn fly(
        &self,
        run: &ClaimedRun,
        dir: &Path,
        _stop: Arc<AtomicBool>,
        _cancelled: &AtomicBool,
        _telemetry: &TelemetryTx,
    ) -> (RunReport, Option<PathBuf>) {
        std::fs::create_dir_all(dir).unwrap();
        let path = dir.join("canned.mcap");
        let bytes = write_recording(&path, run);
        self.0.lock().unwrap().insert(run.id, bytes);
        let report = serde_json::from_value(json!({
            "id": run.id, "status": "done", "verdict": "pass", "error": null, "vehicle": null,
            "controller": null, "controller_hash": null, "seed": 1, "steps_json": null,
            // A figure no recording holds (the server measures a rise time again from the
            // recording, and this one's noise has none of 1.5 s): stored as reported.
            "metrics": [{"name": "loop_jitter_p99_us", "value": 1.5}],
            "checks": [],
            "events": [], "recording": null, "finished_at": server::clock::now_ms(),
        }))
        .unwrap();
        (report, Some(path))
    }
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_protocol_client_claims_uploads_in_chunks_reports_and_exits_when_idle() {
    let dir = fresh_dir("agent_client");
    let (s, _) = Server::start_auth_in(&dir, &["[agents]", "embedded_sims = false"]);
    let token = hssv_token(&dir.join("data"), &["create", "--role", "agent", "--name", "lib-agent"]);
    let ids = [
        run_id(&s.submit("canned-1", SHORT, json!({})).await),
        run_id(&s.submit("canned-2", SHORT, json!({})).await),
    ];
    let opts = idle_agent("lib", 2, &dir);
    let client = client::Client::with_token(&s.url, &token).unwrap();
    let canned = Arc::new(Canned(Default::default()));
    let started = std::time::Instant::now();
    let served = tokio::time::timeout(WAIT, client::agent::serve(client, &opts, canned.clone(), std::future::pending()));
    served.await.expect("the agent returns once idle").expect("the agent ends without an error");
    // Idle means idle for its limit (1 s) after the last run, not a whole long poll (20 s) later:
    // two canned runs, their uploads, then the limit.
    let took = started.elapsed();
    let limit = crate::support::budget(Duration::from_secs(8));
    assert!(took < limit, "the agent exited {took:?} after it started (budget {limit:?}, HSSV_TEST_SLACK scales it)");

    for id in ids {
        let r = s.wait_final(id, WAIT).await;
        assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("inconclusive")), "{r}");
        assert_eq!(r["metrics"]["loop_jitter_p99_us"], 1.5, "{r}");
        assert!(
            r["events"].as_array().unwrap().iter().any(|e| e["message"].as_str().is_some_and(|m| m.contains("running on agent lib"))),
            "{r}"
        );
        let mcap = s.get(&format!("/api/v1/runs/{id}/mcap")).await;
        assert_eq!(mcap.status, 200, "{}", mcap.text());
        let sent = canned.0.lock().unwrap()[&id].clone();
        assert!(sent.len() > RECORDING_BYTES, "run {id}: the recording spans more than two chunks");
        assert!(mcap.body == sent, "run {id}: the recording came back whole ({} bytes)", mcap.body.len());
    }
    let agents = s.get("/api/v1/agents").await.json().unwrap();
    assert_eq!(agents["agents"][0]["holding"], 0, "nothing held after the reports: {agents}");
}
}
