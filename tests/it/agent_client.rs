//! The agent's side of the lease protocol (`client::agent`) against a real `hssv serve`,
//! with a flyer that flies nothing and answers a canned report: the claim, the upload of a
//! recording larger than one chunk, the batched report and the exit once idle, each seen
//! from the server's side (the runs done with the report's verdict and metric, the
//! recording read back byte for byte).

use crate::support::server as server_support;

use api::agents::{ClaimedRun, RunReport};
use client::agent::{AgentOptions, Flyer, TelemetryTx};
use serde_json::json;
use server_support::{Server, fresh_dir, hssv_token, run_id};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(60);
const SHORT: &str = "settle(0.5); pitch_to(deg(2.0)); hold(1.0);";
/// More than two of the protocol's 512 KiB chunks.
const RECORDING_BYTES: usize = 1_300_000;

fn recording(run: i64) -> Vec<u8> {
    (0..RECORDING_BYTES).map(|i| ((i as i64 * 7 + run) % 251) as u8).collect()
}

/// Writes a recording of its own and reports the run done with verdict pass.
struct Canned;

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
        std::fs::write(&path, recording(run.id)).unwrap();
        let report = serde_json::from_value(json!({
            "id": run.id, "status": "done", "verdict": "pass", "error": null, "vehicle": null,
            "controller": null, "controller_hash": null, "seed": 1, "steps_json": null,
            "metrics": [{"name": "overshoot_pct_max", "value": 1.5}], "checks": [], "events": [],
            "recording": null, "finished_at": server::clock::now_ms(),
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
    let opts = AgentOptions {
        name: "lib".into(),
        slots: 2,
        rig: None,
        batch: 4,
        exit_when_idle: Some(Duration::from_secs(1)),
        work: dir.join("work"),
    };
    std::fs::create_dir_all(&opts.work).unwrap();
    let client = client::Client::with_token(&s.url, &token).unwrap();
    let served = tokio::time::timeout(WAIT, client::agent::serve(client, &opts, Arc::new(Canned), std::future::pending()));
    served.await.expect("the agent returns once idle").expect("the agent ends without an error");

    for id in ids {
        let r = s.wait_final(id, WAIT).await;
        assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("pass")), "{r}");
        assert_eq!(r["metrics"]["overshoot_pct_max"], 1.5, "{r}");
        assert!(
            r["events"].as_array().unwrap().iter().any(|e| e["message"].as_str().is_some_and(|m| m.contains("running on agent lib"))),
            "{r}"
        );
        let mcap = s.get(&format!("/api/v1/runs/{id}/mcap")).await;
        assert_eq!(mcap.status, 200, "{}", mcap.text());
        assert!(mcap.body == recording(id), "run {id}: the recording came back whole ({} bytes)", mcap.body.len());
    }
    let agents = s.get("/api/v1/agents").await.json().unwrap();
    assert_eq!(agents["agents"][0]["holding"], 0, "nothing held after the reports: {agents}");
}
}
