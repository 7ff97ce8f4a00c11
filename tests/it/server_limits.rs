//! The limits of the real `hssv serve`, each set low in `[limits]` and each
//! answered by its own 4xx: request body, script size, sweep size, queued runs per token,
//! live subscriptions per connection, and the request rate per token (429 + Retry-After);
//! and bad limit values refused at start with a message naming the key.

use crate::support::server as server_support;

use serde_json::json;
use server_support::{SHORT, Server, assert_problem, fresh_dir, hssv_token, run_id};
use std::process::Command;
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(60);
const LONG: &str = "settle(0.5); pitch_to(deg(2.0)); hold(590.0);";

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn body_script_sweep_and_queue_limits_each_have_their_answer() {
    let dir = fresh_dir("limits_sizes");
    let config = [
        "sim_slots = 1",
        "body_limit_bytes = 4096",
        "[limits]",
        "script_bytes = 400",
        "sweep_points = 3",
        "queued_runs_per_token = 2",
    ];
    let (s, _) = Server::start_auth_in(&dir, &config);

    let huge = "x".repeat(5000);
    let r = s.post("/api/v1/validate", &json!({"name": "big", "source": huge})).await;
    assert_problem(&r, 413, "payload_too_large");

    let long_script = format!("{SHORT}\n// {}", "padding ".repeat(60));
    assert!(long_script.len() > 400 && long_script.len() < 4096);
    let r = s.post("/api/v1/validate", &json!({"name": "long", "source": long_script})).await;
    let p = assert_problem(&r, 413, "script_too_large");
    assert!(p["message"].as_str().unwrap().contains("limits.script_bytes"), "{p}");
    let r = s.post("/api/v1/runs", &json!({"name": "long", "source": long_script})).await;
    assert_problem(&r, 413, "script_too_large");

    let sweep = format!("sweep(\"seed\", 1..=5); {SHORT}");
    let r = s.post("/api/v1/runs", &json!({"name": "sweep5", "source": sweep})).await;
    let p = assert_problem(&r, 422, "sweep_too_large");
    assert!(p["message"].as_str().unwrap().contains("5 runs"), "{p}");
    let r = s.post("/api/v1/validate", &json!({"name": "sweep5", "source": sweep})).await;
    assert_problem(&r, 422, "sweep_too_large");

    // One run holds the slot; two more may wait for this token; the next is refused,
    // while another token still queues.
    let running = run_id(&s.submit("holder", LONG, json!({})).await);
    s.wait_run(running, WAIT, |v| v["status"] == "running").await;
    s.submit("q1", SHORT, json!({})).await;
    let sweep2 = format!("sweep(\"seed\", 1..=2); {SHORT}");
    let r = s.post("/api/v1/runs", &json!({"name": "q2", "source": sweep2})).await;
    let p = assert_problem(&r, 429, "queue_limit");
    assert!(p["message"].as_str().unwrap().contains("1 runs queued"), "a sweep counts its points: {p}");
    s.submit("q2", SHORT, json!({})).await;
    let r = s.post("/api/v1/runs", &json!({"name": "q3", "source": SHORT})).await;
    assert_problem(&r, 429, "queue_limit");
    assert!(r.header("retry-after").is_none(), "waiting alone does not free the queue");
    let other =
        s.client_with(&hssv_token(&dir.join("data"), &["create", "--role", "engineer", "--name", "other"]));
    let r = other.post_json("/api/v1/runs", &json!({"name": "theirs", "source": SHORT})).await.unwrap();
    assert_eq!(r.status, 201, "{}", r.text());
    s.post(&format!("/api/v1/runs/{running}/cancel"), &json!({})).await;
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_connection_holds_at_most_its_subscriptions() {
    let dir = fresh_dir("limits_ws");
    let (s, _) = Server::start_auth_in(&dir, &["[limits]", "ws_subscriptions = 1"]);
    let id = run_id(&s.submit("watched", LONG, json!({})).await);

    let e = s.client.live(&format!("status=true&run={id}")).await.err().expect("two at connect").to_string();
    assert!(e.contains("400") && e.contains("too_many_subscriptions"), "{e}");

    let deadline = tokio::time::Instant::now() + WAIT;
    let mut live = s.client.live("status=true").await.unwrap();
    assert_eq!(live.next_before(deadline).await.unwrap().unwrap()["type"], "subscribed");
    live.send(&json!({"op": "subscribe", "channel": "telemetry", "run": id})).await.unwrap();
    let m = loop {
        let m = live.next_before(deadline).await.unwrap().expect("an answer");
        if m["type"] != "status" {
            break m;
        }
    };
    assert_eq!(m["type"], "error", "{m}");
    assert_eq!(m["code"], "too_many_subscriptions", "{m}");
    // Subscribing again to what it holds is no new subscription.
    live.send(&json!({"op": "subscribe", "channel": "status"})).await.unwrap();
    live.send(&json!({"op": "unsubscribe", "channel": "status"})).await.unwrap();
    live.send(&json!({"op": "subscribe", "channel": "telemetry", "run": id})).await.unwrap();
    let mut got = Vec::new();
    while got.len() < 3 {
        let m = live.next_before(deadline).await.unwrap().expect("an answer");
        if m["type"] != "status" && m["type"] != "telemetry" {
            got.push(m);
        }
    }
    assert_eq!(got[0]["type"], "subscribed", "{got:?}");
    assert_eq!(got[1]["type"], "unsubscribed", "{got:?}");
    assert_eq!((got[2]["type"].as_str(), got[2]["run"].as_i64()), (Some("subscribed"), Some(id)), "{got:?}");
    live.close().await;
    s.post(&format!("/api/v1/runs/{id}/cancel"), &json!({})).await;
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_past_its_rate_is_told_when_to_retry() {
    let dir = fresh_dir("limits_rate");
    let (s, _) = Server::start_auth_in(&dir, &["[limits]", "rate_per_s = 0.2", "rate_burst = 3"]);
    for _ in 0..3 {
        assert_eq!(s.get("/api/v1/runs").await.status, 200);
    }
    let r = s.get("/api/v1/runs").await;
    let p = assert_problem(&r, 429, "rate_limited");
    let wait: u64 = r.header("retry-after").expect("Retry-After").parse().unwrap();
    assert!((1..=5).contains(&wait), "one request refills in 5 s: {wait} ({p})");
    // Per token: another token, and the public pages, are not held back.
    let other = s.client_with(&hssv_token(&dir.join("data"), &["create", "--role", "viewer"]));
    assert_eq!(other.get("/api/v1/runs").await.unwrap().status, 200);
    assert_eq!(s.get("/api/v1/health").await.status, 200);
    let metrics = other.get("/metrics").await.unwrap().text();
    assert!(metrics.lines().any(|l| l == "hssv_rate_limited_requests_total 1"), "{metrics}");
}
}

#[test]
fn bad_limits_are_refused_at_start_naming_the_key() {
    let dir = fresh_dir("limits_bad");
    for (config, expect) in [
        ("[limits]\nrate_per_s = 0", "limits.rate_per_s must be > 0"),
        ("[limits]\nws_subscriptions = 0", "limits.ws_subscriptions must be at least 1"),
        ("[limits]\nscript_kb = 3", "unknown field `script_kb`"),
        ("shutdown_grace_s = -1", "shutdown_grace_s must be >= 0"),
    ] {
        let file = dir.join("bad.toml");
        std::fs::write(&file, config).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_hssv"))
            .args(["serve", "--bind", "127.0.0.1:0", "--config"])
            .arg(&file)
            .arg("--data")
            .arg(dir.join("data"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{config}: {out:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(expect), "{config}: {err}");
    }
}
