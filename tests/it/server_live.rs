//! The live WebSocket against the real `hssv serve`: status events of all runs, a run's
//! telemetry decimated to the rate the client asks for (paced to wall-clock for a
//! real-time run), protocol errors as error frames, and a client that never reads
//! holding back neither the run nor the other clients.

use crate::support::server as server_support;

use serde_json::{Value, json};
use server::client::Live;
use server_support::{SHORT, Server, run_id};
use std::time::Duration;
use tokio::time::Instant;

const WAIT: Duration = Duration::from_secs(60);

async fn expect_type(live: &mut Live, ty: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let m =
            live.next_before(deadline).await.unwrap().unwrap_or_else(|| panic!("no '{ty}' message in time"));
        if m["type"] == ty {
            return m;
        }
    }
}

/// Reads until run `id` reports a final status; returns (telemetry frames, final status message, wall times).
async fn follow(live: &mut Live, id: i64) -> (Vec<Value>, Value, Vec<Instant>) {
    let deadline = Instant::now() + WAIT;
    let (mut frames, mut when) = (Vec::new(), Vec::new());
    loop {
        let m = live.next_before(deadline).await.unwrap().expect("the run ended in time");
        match m["type"].as_str() {
            Some("telemetry") if m["run"] == id => {
                frames.push(m);
                when.push(Instant::now());
            }
            Some("status")
                if m["run"] == id
                    && matches!(m["status"].as_str(), Some("done" | "cancelled" | "interrupted")) =>
            {
                return (frames, m, when);
            }
            _ => {}
        }
    }
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_a_client_gets_status_events_and_paced_telemetry_at_its_rate() {
    let s = Server::start("live_realtime");
    let mut live = s.client.live("status=true").await.unwrap();
    expect_type(&mut live, "subscribed").await;
    let src = "settle(0.5); pitch_to(deg(2.0)); hold(2.5);";
    let id = run_id(&s.submit("paced", src, json!({"realtime": true})).await);
    live.send(&json!({"op": "subscribe", "channel": "telemetry", "run": id, "rate_hz": 20})).await.unwrap();
    let ack = expect_type(&mut live, "subscribed").await;
    assert_eq!(ack["run"], id);
    assert_eq!(ack["rate_hz"], 20.0);
    let (frames, done, when) = follow(&mut live, id).await;
    assert_eq!(done["verdict"], "pass", "{done}");
    // 3 s at 20 Hz is 61 frames; a few may be gone before the subscription took hold.
    assert!((45..=62).contains(&frames.len()), "{} frames", frames.len());
    let t: Vec<f64> = frames.iter().map(|f| f["t"].as_f64().unwrap()).collect();
    for w in t.windows(2) {
        assert!(w[1] - w[0] >= 0.05 - 1e-9, "decimated to 20 Hz: {w:?}");
    }
    assert!(frames.iter().all(|f| f["theta_deg"].is_number() && f["cav_cmd_deg"].is_number()));
    // Real time: the frames span about as much wall-clock as run time.
    let wall = when.last().unwrap().duration_since(when[0]).as_secs_f64();
    let run = t.last().unwrap() - t[0];
    assert!((wall - run).abs() < 0.3 * run, "wall {wall:.2} s for {run:.2} s of run");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_subscription_before_the_start_gets_a_fast_runs_telemetry_and_its_end() {
    let dir = server_support::fresh_dir("live_fast");
    let s = Server::start_in(&dir, &["sim_slots = 1"]);
    let blocker = run_id(&s.submit("blocker", "settle(0.5); hold(590.0);", json!({})).await);
    s.wait_run(blocker, WAIT, |v| v["status"] == "running").await;
    let id = run_id(&s.submit("fast", SHORT, json!({})).await);
    let mut live = s.client.live(&format!("status=true&run={id}&rate_hz=50")).await.unwrap();
    let a = expect_type(&mut live, "subscribed").await;
    let b = expect_type(&mut live, "subscribed").await;
    assert!(a["channel"] == "telemetry" || b["channel"] == "telemetry", "{a} {b}");
    s.post(&format!("/api/v1/runs/{blocker}/cancel"), &json!({})).await;
    let deadline = Instant::now() + WAIT;
    let (mut frames, mut ended, mut done) = (0, false, false);
    while !(ended && done) {
        let m = live.next_before(deadline).await.unwrap().expect("telemetry and the end in time");
        match m["type"].as_str() {
            Some("telemetry") => frames += 1,
            Some("end") => ended = true,
            Some("status") if m["run"] == id && m["status"] == "done" => done = true,
            _ => {}
        }
    }
    // 1.5 s of run at 50 Hz of run time is 76 frames.
    assert!((70..=76).contains(&frames), "{frames} frames");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn protocol_mistakes_come_back_as_error_frames() {
    let s = Server::start("live_errors");
    let mut live = s.client.live("").await.unwrap();
    let cases = [
        (json!("hello"), "invalid_request"),
        (json!({"op": "subscribe", "channel": "telemetry"}), "invalid_request"),
        (json!({"op": "subscribe", "channel": "weather"}), "invalid_request"),
        (json!({"op": "listen", "channel": "status"}), "invalid_request"),
        (json!({"op": "subscribe", "channel": "telemetry", "run": 999}), "not_found"),
        (json!({"op": "subscribe", "channel": "telemetry", "run": 1, "rate_hz": 0}), "invalid_request"),
    ];
    for (msg, code) in cases {
        live.send(&msg).await.unwrap();
        let e = expect_type(&mut live, "error").await;
        assert_eq!(e["code"], code, "{msg} → {e}");
    }
    let mut raw = s.client.live("").await.unwrap();
    raw.send_text("not json {").await.unwrap();
    let e = expect_type(&mut raw, "error").await;
    assert_eq!(e["code"], "invalid_json", "{e}");
    live.send(&json!({"op": "subscribe", "channel": "status"})).await.unwrap();
    expect_type(&mut live, "subscribed").await;
    live.send(&json!({"op": "unsubscribe", "channel": "status"})).await.unwrap();
    expect_type(&mut live, "unsubscribed").await;
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_a_client_that_never_reads_holds_back_neither_the_run_nor_other_clients() {
    let s = Server::start("live_slow");
    let src = "settle(0.5); pitch_to(deg(2.0)); hold(2.5);";
    let mut watcher = s.client.live("status=true").await.unwrap();
    expect_type(&mut watcher, "subscribed").await;
    let id = run_id(&s.submit("paced", src, json!({"realtime": true})).await);
    // The sluggard asks for every sample and then never reads again.
    let mut slow = Vec::new();
    for _ in 0..3 {
        let mut l = s.client.live(&format!("status=true&run={id}&rate_hz=1000")).await.unwrap();
        expect_type(&mut l, "subscribed").await;
        slow.push(l);
    }
    watcher
        .send(&json!({"op": "subscribe", "channel": "telemetry", "run": id, "rate_hz": 50}))
        .await
        .unwrap();
    let started = Instant::now();
    let (frames, done, _) = follow(&mut watcher, id).await;
    assert_eq!(done["status"], "done");
    assert!(frames.len() >= 120, "{} frames at 50 Hz over ~3 s", frames.len());
    assert!(started.elapsed() < Duration::from_secs(8), "the run took {:?}", started.elapsed());
    drop(slow);
}
}
