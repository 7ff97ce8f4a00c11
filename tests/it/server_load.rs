//! 200 submissions at once against the real `hssv serve`: every one is acknowledged with
//! its own run, every run completes with a recording, and none is lost or duplicated.

use crate::support::server as server_support;

use serde_json::json;
use server_support::{SHORT, Server};
use std::collections::BTreeSet;
use std::time::Duration;
use tokio::time::Instant;

const SUBMISSIONS: usize = 200;

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_hundred_concurrent_submissions_all_complete_once() {
    let s = Server::start("load_200");
    let client = s.client.clone();
    let mut tasks = Vec::new();
    for i in 0..SUBMISSIONS {
        let c = client.clone();
        tasks.push(tokio::spawn(async move {
            let body = json!({"name": format!("load-{i}"), "source": SHORT});
            let r = c.post_json("/api/v1/runs", &body).await.unwrap();
            assert_eq!(r.status, 201, "{}", r.text());
            r.json().unwrap()["runs"][0]["id"].as_i64().unwrap()
        }));
    }
    let mut ids = BTreeSet::new();
    for t in tasks {
        assert!(ids.insert(t.await.unwrap()), "a run id was handed out twice");
    }
    assert_eq!(ids.len(), SUBMISSIONS);

    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let list = s.get("/api/v1/runs?status=done&limit=1000").await.json().unwrap();
        // The page and its total are two queries: wait until both show every run.
        if list["total"] == SUBMISSIONS && list["runs"].as_array().map(Vec::len) == Some(SUBMISSIONS) {
            let done: BTreeSet<i64> =
                list["runs"].as_array().unwrap().iter().map(|r| r["id"].as_i64().unwrap()).collect();
            assert_eq!(done, ids, "exactly the submitted runs, each once");
            assert!(list["runs"].as_array().unwrap().iter().all(|r| r["verdict"] == "pass"), "{list}");
            break;
        }
        assert!(Instant::now() < deadline, "only {} of {SUBMISSIONS} runs done", list["total"]);
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let all = s.get("/api/v1/runs?limit=1000").await.json().unwrap();
    assert_eq!(all["total"], SUBMISSIONS, "no extra runs");
    let scenarios = s.get("/api/v1/scenarios?limit=1000").await.json().unwrap();
    assert_eq!(scenarios["total"], SUBMISSIONS);
    let recordings = std::fs::read_dir(s.data.join("runs")).unwrap().count();
    assert_eq!(recordings, SUBMISSIONS, "one recording folder per run");
    for id in ids.iter().step_by(40) {
        let r = s.get(&format!("/api/v1/runs/{id}")).await.json().unwrap();
        assert_eq!(r["artifact"]["complete"], true, "{r}");
    }
    let q = s.get("/api/v1/queue").await.json().unwrap();
    assert_eq!(q["queued"].as_array().unwrap().len(), 0);
    assert_eq!(q["running"].as_array().unwrap().len(), 0);
}
}
