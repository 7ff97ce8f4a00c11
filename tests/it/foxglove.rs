//! The Foxglove WebSocket protocol of `hssv serve` with the official client,
//! `@foxglove/ws-protocol` in Node (`tests/foxglove/client.mjs`): a bad token and a client
//! without the `foxglove.websocket.v1` subprotocol are refused; a viewer connects, lists the
//! channels, subscribes to the current-run set and the run's own channel, and receives at
//! least 95% of the samples of a 50 Hz real-time run, on the wall clock, with the run's
//! start and end as status messages; Foxglove's own ROS 2 parser and CDR reader decode every
//! sample and prediction by the advertised schema.

use crate::support::server as server_support;

use serde_json::{Value, json};
use server_support::{Server, hssv_token, root, run_id};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

/// A real-time run of 3.5 s recorded at 50 Hz.
const RUN: &str = "record_rate(50); settle(0.5); pitch_to(deg(2.0)); hold(3.0);";

/// Node and `npm ci` in tests/foxglove; a missing one skips outside CI and fails in CI.
fn client_script() -> Option<std::path::PathBuf> {
    let dir = root().join("tests/foxglove");
    let node = Command::new("node").arg("--version").output().is_ok_and(|o| o.status.success());
    if node && !dir.join("node_modules/@foxglove/ws-protocol").exists() {
        let ok = Command::new("npm").args(["ci", "--no-audit", "--no-fund"]).current_dir(&dir).status();
        assert!(
            ok.is_ok_and(|s| s.success()) || std::env::var_os("CI").is_none(),
            "npm ci in tests/foxglove failed"
        );
    }
    if !(node && dir.join("node_modules/@foxglove/ws-protocol").exists()) {
        crate::support::tool_missing(
            "foxglove",
            "needs node and `npm ci` in tests/foxglove (@foxglove/ws-protocol)",
        );
        return None;
    }
    Some(dir.join("client.mjs"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_the_official_foxglove_client_watches_a_real_time_run() {
    let Some(script) = client_script() else { return };
    let (s, _operator) = Server::start_auth("foxglove_client");
    let viewer = hssv_token(&s.data, &["create", "--role", "viewer", "--name", "watcher"]);
    let ws_url = format!("{}/api/v1/foxglove", s.url.replacen("http://", "ws://", 1));
    let mut child = Command::new("node")
        .arg(&script)
        .env("FOXGLOVE_URL", &ws_url)
        .env("FOXGLOVE_TOKEN", &viewer)
        .env("DEADLINE_MS", "90000")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("node starts");
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    // The client is subscribed to the current set before the run starts.
    let first = rx.recv_timeout(Duration::from_secs(60)).expect("the client connects");
    assert_eq!(first, "ready", "{first}");
    let id = run_id(&s.submit("foxglove-live", RUN, json!({"realtime": true})).await);
    let run = s.wait_final(id, Duration::from_secs(60)).await;
    assert_eq!(run["status"], "done", "{run}");
    let last = rx.recv_timeout(Duration::from_secs(60)).expect("the client reports");
    let _ = server_support::wait_child(&mut child, Duration::from_secs(10));
    let v: Value = serde_json::from_str(&last).unwrap_or_else(|e| panic!("{e}: {last}"));
    eprintln!("{}", serde_json::to_string_pretty(&v["counts"]).unwrap());

    assert_eq!(v["bad_token"], 401, "a bad token is refused: {v}");
    assert_eq!(v["no_subprotocol"], 400, "a client without the subprotocol is refused: {v}");
    assert_eq!(v["subprotocol"], "foxglove.websocket.v1", "{v}");
    assert!(v["server_info"]["name"].as_str().unwrap().starts_with("hssv "), "{v}");
    assert!(v["server_info"]["capabilities"].is_array(), "{v}");
    assert_eq!(v["timed_out"], false, "the run's end arrived: {v}");
    let topics: Vec<&str> = v["topics"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    for t in ["/current/sample", "/current/prediction", "/current/events"] {
        assert!(topics.contains(&t), "{t} listed: {topics:?}");
    }
    let own = format!("/run/{id}/sample");
    for t in [own.clone(), format!("/run/{id}/prediction"), format!("/run/{id}/events")] {
        assert!(topics.contains(&t.as_str()), "{t} advertised: {topics:?}");
        assert!(
            v["unadvertised"].as_array().unwrap().iter().any(|u| u == t.as_str()),
            "{t} unadvertised: {v}"
        );
    }
    // 3.5 s at 50 Hz: 176 samples (t = 0 … 3.5 s).
    let expected = 3.5 * 50.0 + 1.0;
    for t in ["/current/sample", "/current/prediction", own.as_str()] {
        let got = v["counts"][t].as_f64().unwrap_or(0.0);
        assert!(got >= 0.95 * expected && got <= expected, "{t}: {got} of {expected} messages: {v}");
    }
    assert!(v["log_time_ok"] == true, "log times on the wall clock: {v}");
    assert_eq!(v["decode_errors"], json!([]), "Foxglove's own CDR reader decodes every message: {v}");
    assert_eq!(v["encodings"]["/current/sample"], "cdr/ros2msg", "{v}");
    assert_eq!(v["encodings"]["/current/prediction"], "cdr/ros2msg", "{v}");
    assert_eq!(v["encodings"]["/current/events"], "json/jsonschema", "{v}");
    let sample = &v["first_sample"];
    for field in record::SAMPLE.fields {
        let got = &sample[field.name];
        let typed = match field.kind {
            record::Kind::Boolean => got.is_boolean(),
            record::Kind::Integer | record::Kind::Number => got.is_number(),
        };
        assert!(
            typed,
            "{} ({:?}) in the recorder's body, as Foxglove decodes it: {sample}",
            field.name, field.kind
        );
    }
    let statuses: Vec<&str> =
        v["statuses"].as_array().unwrap().iter().filter_map(|s| s["message"].as_str()).collect();
    assert!(statuses.iter().any(|m| *m == format!("run {id} started")), "{statuses:?}");
    assert!(statuses.iter().any(|m| m.starts_with(&format!("run {id} ended: done"))), "{statuses:?}");
    assert!(statuses.iter().any(|m| m.contains(&format!("current run is now run {id}"))), "{statuses:?}");
}
