//! A stop of the real `hssv serve` by signal: SIGTERM during a run leaves a
//! consistent database (the run finished or `interrupted`, never `running`, as a restart
//! shows) and a readable MCAP; a run that can finish within `shutdown_grace_s` does, while
//! new submissions are refused (503); Ctrl-C (SIGINT) stops the same way.

use crate::support::server as server_support;

use serde_json::{Value, json};
use server_support::{Server, assert_problem, fresh_dir, run_id};
use std::path::Path;
use std::process::Command;
use std::time::Duration;
use tokio::time::Instant;

const WAIT: Duration = Duration::from_secs(60);
/// About 590 s of simulated time: several seconds of wall-clock in a debug build.
const LONG: &str = "settle(0.5); pitch_to(deg(2.0)); hold(590.0);";
/// 4.5 s of simulated time, paced to the wall clock with `realtime`.
const PACED: &str = "settle(0.5); pitch_to(deg(2.0)); hold(4.0);";

fn signal(s: &Server, name: &str, pid: u32) {
    let ok = Command::new("kill").arg(format!("-{name}")).arg(pid.to_string()).status().unwrap();
    assert!(ok.success(), "kill -{name}: {}", s.stderr());
}

/// Downloads a run's recording and reads it with the runner's reader.
async fn read_recording(s: &Server, dir: &Path, id: i64) -> record::Recording {
    let r = s.get(&format!("/api/v1/runs/{id}/mcap")).await;
    assert_eq!(r.status, 200, "{}", r.text());
    let path = dir.join(format!("run-{id}.mcap"));
    std::fs::write(&path, &r.body).unwrap();
    record::read(&path).unwrap_or_else(|e| panic!("run {id}'s recording does not read: {e}"))
}

fn samples(rec: &record::Recording) -> usize {
    rec.messages.iter().filter(|(t, _)| t.as_str() != "/events").map(|(_, m)| m.len()).max().unwrap_or(0)
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_sigterm_during_a_run_leaves_it_interrupted_in_the_database_with_a_readable_recording() {
    let dir = fresh_dir("shutdown_term");
    let config = ["sim_slots = 1", "shutdown_grace_s = 0"];
    let (mut s, _) = Server::start_auth_in(&dir, &config);
    let a = run_id(&s.submit("long_a", LONG, json!({})).await);
    let queued = run_id(&s.submit("long_b", LONG, json!({})).await);
    s.wait_run(a, WAIT, |v| v["status"] == "running").await;
    s.wait_part(a, 64 * 1024, WAIT).await;
    let status = s.terminate(Duration::from_secs(30));
    assert!(status.success(), "{status:?}: {}", s.stderr());
    let log = s.stderr();
    assert!(log.contains("stopping: no new runs"), "{log}");
    assert!(log.contains("the database is closed"), "{log}");

    // The database is whole before any restart repairs it: nothing is left `running`.
    let db = dir.join("data").join("hssv.db");
    let out = Command::new("python3")
        .args(["-c", "import sqlite3, sys\nc = sqlite3.connect(sys.argv[1])\nprint(c.execute('PRAGMA integrity_check').fetchone()[0])\nfor r in c.execute('SELECT id, status FROM runs ORDER BY id'): print(*r)"])
        .arg(&db)
        .output();
    if let Some(out) = out.ok().filter(|o| o.status.success()) {
        let text = String::from_utf8_lossy(&out.stdout);
        assert_eq!(text.lines().next(), Some("ok"), "{text}");
        assert!(text.contains(&format!("{a} interrupted")), "{text}");
        assert!(text.contains(&format!("{queued} queued")), "{text}");
        assert!(!text.contains("running"), "{text}");
    }

    let (s, _) = Server::start_auth_in(&dir, &config);
    let ra = s.get(&format!("/api/v1/runs/{a}")).await.json().unwrap();
    assert_eq!(ra["status"], "interrupted", "{ra}");
    assert_eq!(ra["verdict"], "aborted", "stopped by the shutdown: {ra}");
    assert!(ra["finished_at"].is_string(), "{ra}");
    let rec = read_recording(&s, &dir, a).await;
    assert_eq!(rec.metadata["run"]["scenario"], "long_a");
    assert!(samples(&rec) > 10, "{} samples", samples(&rec));
    s.post(&format!("/api/v1/runs/{queued}/cancel"), &json!({})).await;
}
}

async fn wait_status(s: &Server, id: i64, want: &str) -> Value {
    s.wait_run(id, WAIT, |v| v["status"] == want).await
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_a_run_that_finishes_within_the_grace_is_stored_done_while_new_work_is_refused() {
    for sig in ["TERM", "INT"] {
        let dir = fresh_dir(&format!("shutdown_grace_{sig}"));
        let config = ["sim_slots = 1", "shutdown_grace_s = 60"];
        let (mut s, _) = Server::start_auth_in(&dir, &config);
        let id = run_id(&s.submit("paced", PACED, json!({"realtime": true})).await);
        wait_status(&s, id, "running").await;
        let pid = s.pid();
        signal(&s, sig, pid);
        // The API still answers during the grace, but takes no new runs.
        let deadline = Instant::now() + WAIT;
        loop {
            let r = s.post("/api/v1/runs", &json!({"name": "late", "source": PACED})).await;
            if r.status == 503 {
                assert_problem(&r, 503, "shutting_down");
                break;
            }
            assert_eq!(r.status, 201, "{}", r.text());
            assert!(Instant::now() < deadline, "submissions were never refused");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let status = s.wait_exit(Duration::from_secs(60));
        assert!(status.success(), "{sig}: {status:?}: {}", s.stderr());

        let (s, _) = Server::start_auth_in(&dir, &config);
        let r = s.get(&format!("/api/v1/runs/{id}")).await.json().unwrap();
        assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("pass")), "{sig}: {r}");
        let rec = read_recording(&s, &dir, id).await;
        assert!(rec.complete, "{sig}: a finished run's recording is complete");
        let late = s.get("/api/v1/runs?status=queued").await.json().unwrap();
        for run in late["runs"].as_array().unwrap() {
            s.post(&format!("/api/v1/runs/{}/cancel", run["id"]), &json!({})).await;
        }
    }
}
}
