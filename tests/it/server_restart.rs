//! Restarts of the real `hssv serve` on the same data folder: after `kill -9` during a
//! run, queued runs are still queued and then run, and the run that was running is
//! `interrupted` with its partial recording kept and readable; a clean stop (SIGTERM)
//! does the same without losing anything.

use crate::support::server as server_support;

use serde_json::json;
use server_support::{SHORT, Server, fresh_dir, run_id};
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(60);
/// About 590 s of simulated time: several seconds of wall-clock in a debug build.
const LONG: &str = "settle(0.5); pitch_to(deg(2.0)); hold(590.0);";

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_kill_9_queued_runs_stay_queued_and_the_running_one_is_interrupted_with_its_partial_recording()
{
    let dir = fresh_dir("restart_kill9");
    // One attempt: the cut-off run is not retried (harden_restart.rs covers the retries).
    let config = ["sim_slots = 1", "[agents]", "max_attempts = 1"];
    let mut s = Server::start_in(&dir, &config);
    let a = run_id(&s.submit("long_a", LONG, json!({})).await);
    let b = run_id(&s.submit("long_b", LONG, json!({})).await);
    let c = run_id(&s.submit("short_c", SHORT, json!({})).await);
    s.wait_run(a, WAIT, |v| v["status"] == "running").await;
    s.wait_part(a, 64 * 1024, WAIT).await;
    s.kill9();
    let killed_at = server::clock::now_ms();
    // Not a wait for anything: the restart must come well after the kill, so that a run
    // ended at the restart would be told from one ended when its recording stopped.
    std::thread::sleep(Duration::from_millis(300));

    let s = Server::start_in(&dir, &config);
    let ra = s.get(&format!("/api/v1/runs/{a}")).await.json().unwrap();
    assert_eq!(ra["status"], "interrupted", "{ra}");
    assert!(ra["verdict"].is_null(), "{ra}");
    assert!(ra["error"].as_str().unwrap().contains("server stopped"), "{ra}");
    assert_eq!(ra["artifact"]["complete"], false, "{ra}");
    // Repaired on recovery: a complete, indexed file of the readable chunks, marked partial.
    assert!(ra["artifact"]["file"].as_str().unwrap().ends_with(".partial.mcap"), "{ra}");
    // It ended when its recording stopped growing, not at the restart.
    let finished = server::clock::parse_time(ra["finished_at"].as_str().unwrap()).unwrap();
    assert!(finished <= killed_at + 50, "finished_at {} is after the kill at {killed_at}", ra["finished_at"]);
    // The queue came back in order: b runs again from the start, c waits behind it.
    s.wait_run(b, WAIT, |v| v["status"] == "running").await;
    let q = s.get("/api/v1/queue").await.json().unwrap();
    assert_eq!(q["queued"][0]["id"], c, "{q}");
    assert_eq!(s.get(&format!("/api/v1/runs/{c}")).await.json().unwrap()["status"], "queued");

    // The partial recording downloads and reads up to its last flushed chunk.
    let mcap = s.get(&format!("/api/v1/runs/{a}/mcap")).await;
    assert_eq!(mcap.status, 200);
    assert_eq!(mcap.header("x-hssv-complete"), Some("false"));
    let path = dir.join("partial.mcap");
    std::fs::write(&path, &mcap.body).unwrap();
    let summary = mcap::Summary::read(&mcap.body).unwrap().expect("an indexed reader finds the summary");
    assert!(!summary.chunk_indexes.is_empty());
    let rec = record::read(&path).unwrap();
    assert!(rec.complete, "it has its footer and summary");
    assert_eq!(rec.metadata["partial"]["reason"], "the server stopped while the run was recording");
    assert_eq!(rec.metadata["run"]["scenario"], "long_a");
    let samples: usize =
        rec.messages.iter().filter(|(t, _)| t.as_str() != "/events").map(|(_, m)| m.len()).max().unwrap();
    assert!(samples > 100, "{samples} samples in the partial recording");
    let csv = s.get(&format!("/api/v1/runs/{a}/csv")).await;
    assert_eq!(csv.status, 200, "{}", csv.text());
    assert!(csv.text().lines().count() > 100);

    s.post(&format!("/api/v1/runs/{b}/cancel"), &json!({})).await;
    let rc = s.wait_final(c, WAIT).await;
    assert_eq!(rc["status"], "done", "{rc}");
    assert_eq!(rc["verdict"], "pass");
    let events: Vec<&str> =
        rc["events"].as_array().unwrap().iter().filter_map(|e| e["message"].as_str()).collect();
    assert_eq!(events.iter().filter(|m| **m == "running").count(), 1, "{events:?}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_clean_stop_interrupts_the_running_run_and_keeps_the_queue() {
    let dir = fresh_dir("restart_term");
    // No grace: the long run is stopped at once rather than allowed to finish.
    let mut s = Server::start_in(&dir, &["sim_slots = 1", "shutdown_grace_s = 0"]);
    let a = run_id(&s.submit("long_a", LONG, json!({})).await);
    let b = run_id(&s.submit("short_b", SHORT, json!({})).await);
    s.wait_run(a, WAIT, |v| v["status"] == "running").await;
    let status = s.terminate(Duration::from_secs(30));
    assert!(status.success(), "{status:?}: {}", s.stderr());

    let s = Server::start_in(&dir, &["sim_slots = 1"]);
    let ra = s.get(&format!("/api/v1/runs/{a}")).await.json().unwrap();
    assert_eq!(ra["status"], "interrupted", "{ra}");
    assert_eq!(ra["verdict"], "aborted", "stopped by the shutdown: {ra}");
    assert!(ra["artifact"]["bytes"].as_i64().unwrap() > 0, "{ra}");
    let rb = s.wait_final(b, WAIT).await;
    assert_eq!(rb["status"], "done", "{rb}");
}
}
