//! The live WebSocket against the real `hssv serve`: status events of all runs, a run's
//! telemetry decimated to the rate the client asks for (paced to wall-clock for a
//! real-time run), protocol errors as error frames, and a client that never reads
//! holding back neither the run nor the other clients.

use crate::support::server as server_support;

use serde_json::{Value, json};
use server::client::Live;
use server_support::{SHORT, Server, assert_problem, run_id};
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
            Some("status") if m["run"] == id && server_support::is_final(&m) => {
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
    let limit = crate::support::budget(Duration::from_secs(8));
    assert!(started.elapsed() < limit, "the run took {:?} (budget {limit:?})", started.elapsed());
    drop(slow);
}
}

/// Reads `history` messages until the one marked done; returns their frames, oldest first.
async fn read_history(live: &mut Live, id: i64) -> Vec<Value> {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut frames = Vec::new();
    loop {
        let m = live.next_before(deadline).await.unwrap().expect("the history in time");
        assert_ne!(m["type"], "telemetry", "live frames before the history ended: {m}");
        if m["type"] == "history" && m["run"] == id {
            frames.extend(m["frames"].as_array().unwrap().iter().cloned());
            if m["done"] == true {
                return frames;
            }
        }
    }
}

server_support::both! {
/// A client that joins a real-time run late gets the run from t = 0 (samples at its rate and
/// the events so far) as history, then the live frames, with no gap and no repeat between.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_a_late_joiner_gets_the_runs_history_then_the_live_frames() {
    let s = Server::start("live_history");
    let src = "settle(0.5); segment(\"step\"); pitch_to(deg(2.0)); hold(1.0); pitch_to(deg(0.0)); hold(2.0);";
    let id = run_id(&s.submit("history", src, json!({"realtime": true})).await);
    // An early watcher tells when the run is 2 s in.
    let mut early = s.client.live(&format!("run={id}&rate_hz=10")).await.unwrap();
    let deadline = Instant::now() + WAIT;
    loop {
        let m = early.next_before(deadline).await.unwrap().expect("the run gets 2 s in");
        if m["type"] == "telemetry" && m["t"].as_f64().unwrap() >= 2.0 {
            break;
        }
    }
    let mut late = s.client.live(&format!("status=true&run={id}&rate_hz=20")).await.unwrap();
    let mut ack = expect_type(&mut late, "subscribed").await;
    if ack["channel"] == "status" {
        ack = expect_type(&mut late, "subscribed").await;
    }
    assert_eq!((ack["channel"].as_str(), ack["status"].as_str()), (Some("telemetry"), Some("running")), "{ack}");
    let history = read_history(&mut late, id).await;
    let samples: Vec<f64> =
        history.iter().filter(|f| f["type"] == "telemetry").map(|f| f["t"].as_f64().unwrap()).collect();
    assert!(samples[0] < 0.05, "the history starts at t ≈ 0, not {}", samples[0]);
    let last = *samples.last().unwrap();
    assert!(last > 1.9, "the history reaches the join (2 s in), not {last}");
    // At the subscription's 20 Hz, from the hub's 50 Hz: spaced at least 0.05 s, none missing.
    for w in samples.windows(2) {
        assert!((0.05 - 1e-9..0.075).contains(&(w[1] - w[0])), "{w:?}");
    }
    let events: Vec<&Value> = history.iter().filter(|f| f["type"] == "event").collect();
    assert!(
        events.iter().any(|e| e["message"] == "step" && (e["t"].as_f64().unwrap() - 0.5).abs() < 0.01),
        "the segment at 0.5 s is among the events so far: {events:?}; history: {:?}",
        history.iter().filter(|f| f["type"] != "telemetry").collect::<Vec<_>>()
    );
    assert!(events.iter().all(|e| e["t"].as_f64().unwrap() <= last + 0.05), "{events:?}");
    // Then live: the next sample follows the history's last at the subscription's rate.
    let next = expect_type(&mut late, "telemetry").await;
    let gap = next["t"].as_f64().unwrap() - last;
    assert!((0.05 - 1e-9..0.1).contains(&gap), "live resumes {gap} s after the history");
    let (frames, done, _) = follow(&mut late, id).await;
    assert_eq!(done["status"], "done", "{done}");
    assert!(frames.last().unwrap()["t"].as_f64().unwrap() > 3.3, "live to the end of the 3.5 s run");
}
}

server_support::both! {
/// The cancel body's reason is kept with who asked (the run's fields and events) and sent to
/// its viewers; engineers may abort their own runs only, viewers none; a bad reason is a 400.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_an_abort_keeps_who_asked_and_why_and_viewers_see_it() {
    let (s, _operator) = Server::start_auth("live_abort_reason");
    let engineer = s.client_with(&server_support::hssv_token(
        &s.data,
        &["create", "--role", "engineer", "--name", "eng-ann"],
    ));
    let viewer =
        s.client_with(&server_support::hssv_token(&s.data, &["create", "--role", "viewer", "--name", "wall"]));

    // What each role may do, as the policy decides it.
    let perms = |v: Value| -> Vec<String> {
        v["permissions"].as_array().unwrap().iter().map(|p| p.as_str().unwrap().to_string()).collect()
    };
    let me = viewer.get("/api/v1/me").await.unwrap().json().unwrap();
    assert_eq!((me["role"].as_str(), perms(me.clone())), (Some("viewer"), vec![]), "{me}");
    let me = perms(engineer.get("/api/v1/me").await.unwrap().json().unwrap());
    for p in ["validate", "submit", "cancel_own", "upload_controller"] {
        assert!(me.contains(&p.to_string()), "engineer may {p}: {me:?}");
    }
    for p in ["cancel_any", "submit_rig", "approve_controller", "manage_tokens"] {
        assert!(!me.contains(&p.to_string()), "engineer may not {p}: {me:?}");
    }
    let me = perms(s.get("/api/v1/me").await.json().unwrap());
    assert!(me.contains(&"cancel_any".to_string()) && me.contains(&"manage_tokens".to_string()), "{me:?}");

    let src = "settle(0.5); pitch_to(deg(2.0)); hold(60.0);";
    let body = json!({"name": "abort-me", "source": src, "realtime": true});
    let r = engineer.post_json("/api/v1/runs", &body).await.unwrap();
    assert_eq!(r.status, 201, "{}", r.text());
    let id = run_id(&r.json().unwrap());
    let mut live = s.client.live(&format!("run={id}&rate_hz=10")).await.unwrap();
    expect_type(&mut live, "telemetry").await;

    let cancel = format!("/api/v1/runs/{id}/cancel");
    assert_problem(&viewer.post_json(&cancel, &json!({})).await.unwrap(), 403, "forbidden");
    let long = "x".repeat(501);
    let r = engineer.post_json(&cancel, &json!({"reason": long})).await.unwrap();
    assert!(assert_problem(&r, 400, "invalid_request")["message"].as_str().unwrap().contains("reason"));
    let r = engineer.post_json(&cancel, &json!({"reason": "two\nlines"})).await.unwrap();
    assert!(assert_problem(&r, 400, "invalid_request")["message"].as_str().unwrap().contains("reason"));
    assert_problem(&engineer.post_json(&cancel, &json!({"why": "x"})).await.unwrap(), 422, "invalid_request");
    assert_eq!(s.get(&format!("/api/v1/runs/{id}")).await.json().unwrap()["status"], "running");

    // The engineer aborts its own run, with a reason.
    let r = engineer.post_json(&cancel, &json!({"reason": "  cavity collapsed at the fins "})).await.unwrap();
    assert_eq!(r.status, 202, "{}", r.text());
    let note = loop {
        let m = expect_type(&mut live, "event").await;
        if m["kind"] == "cancel" {
            break m;
        }
    };
    assert_eq!((note["by"].as_str(), note["reason"].as_str()), (Some("eng-ann"), Some("cavity collapsed at the fins")));
    assert!(note["t"].as_f64().unwrap() > 0.0, "{note}");
    let run = s.wait_final(id, WAIT).await;
    assert_eq!((run["status"].as_str(), run["verdict"].as_str()), (Some("cancelled"), Some("aborted")), "{run}");
    assert_eq!(run["cancelled_by"], "eng-ann", "{run}");
    assert_eq!(run["cancel_reason"], "cavity collapsed at the fins", "{run}");
    let ev: Vec<&Value> = run["events"].as_array().unwrap().iter().filter(|e| e["kind"] == "cancel").collect();
    assert_eq!(ev.len(), 1, "{run}");
    assert_eq!(ev[0]["message"], "aborted by eng-ann: cavity collapsed at the fins", "{run}");
    assert!(ev[0]["t_s"].as_f64().is_some_and(|t| t > 0.0), "{run}");

    // Another's run needs an operator; a queued run without a body is cancelled without reason.
    let blocker = json!({"name": "other", "source": src, "realtime": true});
    let theirs = run_id(&s.post("/api/v1/runs", &blocker).await.json().unwrap());
    let queued = run_id(&s.post("/api/v1/runs", &blocker).await.json().unwrap());
    let r = engineer.post_json(&format!("/api/v1/runs/{theirs}/cancel"), &json!({})).await.unwrap();
    assert!(assert_problem(&r, 403, "forbidden")["message"].as_str().unwrap().contains("admin"));
    let r = s.client.send("POST", &format!("/api/v1/runs/{queued}/cancel"), None).await.unwrap();
    assert!(matches!(r.status, 200 | 202), "{}", r.text());
    let r = s.post(&format!("/api/v1/runs/{theirs}/cancel"), &json!({"reason": "end of shift"})).await;
    assert_eq!(r.status, 202, "{}", r.text());
    let q = s.wait_final(queued, WAIT).await;
    assert_eq!((q["cancelled_by"].as_str(), q["cancel_reason"].as_str()), (Some("admin"), None), "{q}");
    let t = s.wait_final(theirs, WAIT).await;
    assert_eq!(t["cancel_reason"], "end of shift", "{t}");
    assert_problem(&s.post(&cancel, &json!({"reason": "again"})).await, 409, "not_cancellable");
}
}
