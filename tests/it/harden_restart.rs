//! One rule for runs cut off under them, whoever dropped them: a simulated run the server
//! was running when it was killed (`kill -9`) is queued again, its attempt recorded and the
//! cut-off attempt's recording kept, until `[agents] max_attempts` attempts are spent; then
//! it stays `interrupted` with its partial recording (as for a remote agent's lapsed lease).

use crate::support::server as server_support;

use serde_json::json;
use server_support::{Server, fresh_dir, messages, run_id};
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(60);
/// About 590 s of simulated time: several seconds of wall-clock in a debug build.
const LONG: &str = "settle(0.5); pitch_to(deg(2.0)); hold(590.0);";

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_cut_off_by_kill_9_runs_again_until_its_attempts_are_spent() {
    let dir = fresh_dir("restart_requeue");
    let config = ["sim_slots = 1", "[agents]", "max_attempts = 2"];
    let mut s = Server::start_in(&dir, &config);
    let a = run_id(&s.submit("long_a", LONG, json!({})).await);
    s.wait_run(a, WAIT, |v| v["status"] == "running").await;
    s.wait_part(a, 64 * 1024, WAIT).await;
    s.kill9();

    // Attempt 1 was cut off: the run is queued again and runs again.
    let mut s = Server::start_in(&dir, &config);
    let ra = s.wait_run(a, WAIT, |v| v["status"] == "running").await;
    let ev = messages(&ra);
    let again = "queued again: the server stopped while it was running (attempt 1 of 2)";
    assert!(ev.iter().any(|m| m == again), "{ev:?}");
    assert_eq!(ev.iter().filter(|m| *m == "running").count(), 2, "{ev:?}");
    // The cut-off attempt's recording is kept, repaired and readable, beside the new one.
    let kept = s.data.join(format!("runs/{a}/attempt-1"));
    let partial = std::fs::read_dir(&kept)
        .unwrap_or_else(|e| panic!("{kept:?}: {e}"))
        .flatten()
        .find(|e| e.file_name().to_string_lossy().ends_with(".partial.mcap"))
        .expect("the first attempt's partial recording");
    let rec = record::read(partial.path()).unwrap();
    assert!(rec.topic("/sample").len() > 100, "{} samples", rec.topic("/sample").len());
    s.wait_part(a, 64 * 1024, WAIT).await;
    s.kill9();

    // Attempt 2 of 2 was cut off: not retried, interrupted with its partial recording.
    let s = Server::start_in(&dir, &config);
    let ra = s.get(&format!("/api/v1/runs/{a}")).await.json().unwrap();
    assert_eq!(ra["status"], "interrupted", "{ra}");
    let error = ra["error"].as_str().unwrap();
    assert!(error.contains("server stopped") && error.contains("attempt 2 of 2: not retried"), "{ra}");
    assert_eq!(ra["artifact"]["complete"], false, "{ra}");
    assert!(ra["artifact"]["file"].as_str().unwrap().ends_with(".partial.mcap"), "{ra}");
    let mcap = s.get(&format!("/api/v1/runs/{a}/mcap")).await;
    assert_eq!(mcap.status, 200);
    assert!(record::read_bytes(&mcap.body, "attempt 2").unwrap().topic("/sample").len() > 100);
}
}
