//! The real `hssv serve` answers every input clearly: overrides a run would refuse are
//! refused at submit, times are parsed strictly, plans are capped, JSON only as JSON, a
//! server without tokens only for its own origin, tokens in URLs only on the WebSocket, a
//! revoked token's WebSocket closed, and a cancel or a stop ends any run promptly.

use crate::support::server as server_support;

use serde_json::{Value, json};
use server_support::{SHORT, Server, assert_problem, fresh_dir, hssv_token, run_id};
use std::io::{Read, Write};
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(60);
/// About 590 s of simulated time: many seconds of wall-clock in a debug build.
const LONG: &str = "settle(0.5); pitch_to(deg(2.0)); hold(590.0);";

/// One raw HTTP/1.1 request (headers as given, nothing added but Content-Length and
/// Connection); the status code and the body.
fn raw(url: &str, method: &str, path: &str, headers: &[(&str, &str)], body: &[u8]) -> (u16, String) {
    let addr = url.trim_start_matches("http://").trim_end_matches('/');
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(WAIT)).unwrap();
    let mut req =
        format!("{method} {path} HTTP/1.1\r\nConnection: close\r\nContent-Length: {}\r\n", body.len());
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).unwrap();
    s.write_all(body).unwrap();
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out);
    let text = String::from_utf8_lossy(&out).to_string();
    let status = text.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default();
    (status, body)
}

fn host_of(url: &str) -> String {
    url.trim_start_matches("http://").trim_end_matches('/').to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn overrides_a_run_would_refuse_are_refused_at_submit_naming_them() {
    let s = Server::start("harden_overrides");
    let steps = "tunnel_speed(4.39); settle(0.5); pitch_to(deg(2.0)); hold(1.0);";
    for (overrides, says) in [
        (
            json!({"vehicle.cav_radius": 1.8446744073709552e19}),
            "cav_radius = 1.8446744073709552e19 is outside",
        ),
        (json!({"vehicle.speed": 0}), "override vehicle.speed = 0 cannot apply"),
        (json!({"vehicle.speed": 1e160}), "vehicle.speed"),
        (json!({"controller.sample_time_s": 0.01}), "controller.sample_time_s"),
        (json!({"backend.noise": 3}), "backend.noise"),
        (json!({"backend.hydro_noise_n_rms": -1.0}), "hydro_noise_n_rms must be >= 0"),
        (json!({"vehicle.iyy": 1e9}), "iyy = 1e9 is outside"),
    ] {
        let body = json!({"name": "bad", "source": steps, "overrides": overrides});
        let r = s.post("/api/v1/runs", &body).await;
        let v = r.json().unwrap();
        assert!(r.status == 422 || r.status == 400, "{overrides}: {} {v}", r.status);
        assert!(v.to_string().contains(says), "{overrides}: {v}");
    }
    let runs = s.get("/api/v1/runs").await.json().unwrap();
    assert_eq!(runs["runs"].as_array().map_or(0, Vec::len), 0, "nothing was queued: {runs}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancel_ends_a_long_run_within_a_second() {
    let s = Server::start("harden_cancel");
    let id = run_id(&s.submit("long", LONG, json!({})).await);
    s.wait_run(id, WAIT, |v| v["status"] == "running").await;
    let asked = Instant::now();
    let r = s.post(&format!("/api/v1/runs/{id}/cancel"), &json!({})).await;
    assert_eq!(r.status, 202, "{}", r.text());
    let v = s.wait_final(id, Duration::from_secs(5)).await;
    let took = asked.elapsed();
    assert_eq!(v["status"], "cancelled", "{v}");
    let limit = crate::support::budget(Duration::from_secs(1));
    assert!(took < limit, "the cancel took {took:?} (budget {limit:?}, HSSV_TEST_SLACK scales it)");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_ends_the_process_within_the_grace_plus_one_second_and_health_says_so() {
    let dir = fresh_dir("harden_sigterm");
    let mut s = Server::start_in(&dir, &["sim_slots = 1", "shutdown_grace_s = 2"]);
    let id = run_id(&s.submit("long", LONG, json!({})).await);
    s.wait_run(id, WAIT, |v| v["status"] == "running").await;
    assert_eq!(s.get("/api/v1/health").await.json().unwrap()["status"], "ok");
    let sent = Instant::now();
    let _ = std::process::Command::new("kill").arg("-TERM").arg(s.pid().to_string()).status();
    // During the grace the server still answers, but not `ok`.
    let mut saw = None;
    while sent.elapsed() < Duration::from_millis(1500) {
        if let Ok(r) = s.client.get("/api/v1/health").await {
            saw = Some((r.status, r.json().unwrap_or_default()));
            if r.status == 503 {
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let (code, body) = saw.expect("health answered during the grace");
    assert_eq!(code, 503, "{body}");
    assert_eq!(body["status"], "shutting_down", "{body}");
    s.wait_exit(Duration::from_secs(10));
    let took = sent.elapsed();
    // The grace is the server's own (2 s, exact); the second after it is the test's budget.
    let limit = Duration::from_secs(2) + crate::support::budget(Duration::from_millis(1300));
    assert!(took < limit, "exited {took:?} after SIGTERM (grace 2 s, budget {limit:?})");

    // Stopped at a few seconds of its 590: the recording says it is not the whole run.
    let s = Server::start_in(&dir, &["sim_slots = 1"]);
    let run = s.get(&format!("/api/v1/runs/{id}")).await.json().unwrap();
    assert_eq!(run["status"], "interrupted", "{run}");
    assert_eq!(run["artifact"]["complete"], false, "{run}");
    let mcap = s.get(&format!("/api/v1/runs/{id}/mcap")).await;
    assert_eq!(mcap.header("x-hssv-complete"), Some("false"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn times_are_parsed_strictly_and_a_bad_one_is_a_400() {
    let s = Server::start("harden_times");
    for q in ["2026-01-01T00:00:00%2B0%C3%A900", "2026-02-31", "2026-01-01T00:00:60Z", "2026-01-01T25:00:00Z"]
    {
        let (code, body) =
            raw(&s.url, "GET", &format!("/api/v1/runs?since={q}"), &[("Host", &host_of(&s.url))], b"");
        assert_eq!(code, 400, "since={q}: {body}");
        assert!(body.contains("is not a time"), "since={q}: {body}");
    }
    let ok = s.get("/api/v1/runs?since=2026-01-01T00:00:00%2B01:00&until=2026-03-01").await;
    assert_eq!(ok.status, 200, "{}", ok.text());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plan_beyond_its_caps_is_a_422_naming_the_cap() {
    let dir = fresh_dir("harden_caps");
    let s = Server::start_in(&dir, &["[limits]", "expectations = 5", "events = 20"]);
    let many = format!("{SHORT}\n{}", "expect(\"overshoot_pct_max\", \"<\", 50.0);\n".repeat(6));
    let r = s.post("/api/v1/runs", &json!({"name": "many", "source": many})).await;
    let v = assert_problem(&r, 422, "plan_too_large");
    assert!(
        v["message"]
            .as_str()
            .unwrap()
            .contains("6 expectations; the most one plan may have is 5 (limits.expectations)"),
        "{v}"
    );
    let events = format!("settle(0.5); {}", "pitch_to(deg(1.0)); hold(0.1); ".repeat(30));
    let r = s.post("/api/v1/validate", &json!({"source": events})).await;
    let v = assert_problem(&r, 422, "plan_too_large");
    assert!(v["message"].as_str().unwrap().contains("(limits.events)"), "{v}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn json_bodies_only_as_json_and_no_auth_only_for_its_own_origin() {
    let s = Server::start("harden_origin");
    let host = host_of(&s.url);
    let body = json!({"name": "x", "source": SHORT}).to_string();
    for ct in [Some("text/plain"), Some("application/x-www-form-urlencoded"), None] {
        let mut h = vec![("Host", host.as_str())];
        if let Some(ct) = ct {
            h.push(("Content-Type", ct));
        }
        let (code, text) = raw(&s.url, "POST", "/api/v1/runs", &h, body.as_bytes());
        assert_eq!(code, 415, "{ct:?}: {text}");
        assert!(text.contains("unsupported_media_type"), "{text}");
    }
    let json_ct = [("Host", host.as_str()), ("Content-Type", "application/json; charset=utf-8")];
    let (code, text) = raw(&s.url, "POST", "/api/v1/validate", &json_ct, body.as_bytes());
    assert_eq!(code, 200, "{text}");

    // DNS rebinding: the page's name, not loopback.
    let (code, text) = raw(&s.url, "GET", "/api/v1/runs", &[("Host", "evil.example:8080")], b"");
    assert_eq!(code, 403, "{text}");
    assert!(text.contains("forbidden_origin"), "{text}");
    // A cross-site request from another page, even to the right host.
    let cross =
        [("Host", host.as_str()), ("Origin", "http://evil.example"), ("Content-Type", "application/json")];
    let (code, text) = raw(&s.url, "POST", "/api/v1/runs", &cross, body.as_bytes());
    assert_eq!(code, 403, "{text}");
    // The dashboard itself (same origin) and localhost by name are served.
    let origin = format!("http://{host}");
    let same = [("Host", host.as_str()), ("Origin", origin.as_str())];
    assert_eq!(raw(&s.url, "GET", "/api/v1/runs", &same, b"").0, 200);
    let port = host.rsplit(':').next().unwrap();
    let local = format!("localhost:{port}");
    assert_eq!(raw(&s.url, "GET", "/api/v1/runs", &[("Host", local.as_str())], b"").0, 200);
    let runs = s.get("/api/v1/runs").await.json().unwrap();
    assert_eq!(
        runs["runs"].as_array().map_or(0, Vec::len),
        0,
        "no run was queued by the refused requests: {runs}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_in_urls_only_on_the_websocket_and_a_revoked_ones_socket_closes_within_a_second() {
    let dir = fresh_dir("harden_tokens");
    let (s, _) = Server::start_auth_in(&dir, &[]);
    let viewer = hssv_token(&dir.join("data"), &["create", "--role", "viewer", "--name", "kiosk"]);
    let r = s.client_with("").get(&format!("/api/v1/runs?token={viewer}")).await.unwrap();
    let v = assert_problem(&r, 401, "unauthorized");
    assert!(v["message"].as_str().unwrap().contains("only on the WebSocket"), "{v}");
    assert_eq!(s.client_with(&viewer).get("/api/v1/runs").await.unwrap().status, 200);

    let deadline = tokio::time::Instant::now() + WAIT;
    let mut live = s.client_with("").live(&format!("status=true&token={viewer}")).await.unwrap();
    assert_eq!(live.next_before(deadline).await.unwrap().unwrap()["type"], "subscribed");
    let revoked = s.client.send("DELETE", "/api/v1/tokens/kiosk", None).await.unwrap();
    assert_eq!(revoked.status, 200, "{}", revoked.text());
    let at = Instant::now();
    let (limit, streaming) =
        (crate::support::budget(Duration::from_secs(1)), crate::support::budget(Duration::from_secs(2)));
    let closed = loop {
        match live.next_before(tokio::time::Instant::now() + streaming).await {
            Ok(None) | Err(_) => break at.elapsed(),
            Ok(Some(_)) => assert!(at.elapsed() < streaming, "still streaming"),
        }
    };
    assert!(
        closed < limit,
        "closed {closed:?} after the revocation (budget {limit:?}, HSSV_TEST_SLACK scales it)"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cli_and_api_agree_bit_for_bit_and_controller_names_are_checked() {
    let s = Server::start("harden_floats");
    let id = run_id(&s.submit("floats", SHORT, json!({})).await);
    let api = s.wait_final(id, WAIT).await;
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["runs", "show", &id.to_string(), "--json", "--server", &s.url])
        .env_remove("HSSV_TOKEN")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let cli: Value = serde_json::from_slice(&out.stdout).unwrap();
    let metrics = |v: &Value| -> Vec<(String, u64)> {
        let m = v["metrics"].as_object().cloned().unwrap_or_default();
        m.iter().filter_map(|(k, x)| x.as_f64().map(|f| (k.clone(), f.to_bits()))).collect()
    };
    assert!(!metrics(&api).is_empty(), "{api}");
    assert_eq!(metrics(&cli), metrics(&api));

    let mut c: Value = serde_json::from_str(
        &std::fs::read_to_string(format!(
            "{}/runner/model/presets/controllers/reference.json",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap(),
    )
    .unwrap();
    c["name"] = json!("../../etc/passwd");
    let r = s.post("/api/v1/controllers", &c).await;
    assert!(r.status == 400 || r.status == 422, "{}", r.text());
    assert!(r.text().contains("controller name '../../etc/passwd' must be"), "{}", r.text());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_csv_keeps_same_time_events_and_the_first_sample_is_a_real_reading() {
    let dir = fresh_dir("harden_csv");
    let s = Server::start_in(&dir, &[]);
    // Segment, gust and step events fall on the same instants.
    let src = "settle(0.5); segment(\"a\"); gust_on(1.0); pitch_to(deg(2.0)); hold(0.5); \
               segment(\"b\"); gust_off(); pitch_to(deg(0.0)); hold(0.5);";
    let id = run_id(&s.submit("same_time", src, json!({})).await);
    let run = s.wait_final(id, WAIT).await;
    assert_eq!(run["status"], "done", "{run}");
    let mcap = s.get(&format!("/api/v1/runs/{id}/mcap")).await;
    let path = dir.join("same_time.mcap");
    std::fs::write(&path, &mcap.body).unwrap();
    let rec = record::read(&path).unwrap();
    let events = rec.topic(record::EVENTS_TOPIC);
    let times: Vec<u64> = events.iter().map(|e| e.log_time_ns).collect();
    assert!(times.windows(2).any(|w| w[0] == w[1]), "some events share a time: {times:?}");
    let csv = s.get(&format!("/api/v1/runs/{id}/csv?channels=/events")).await;
    assert_eq!(csv.status, 200, "{}", csv.text());
    assert_eq!(csv.text().lines().count() - 1, events.len(), "one row per event:\n{}", csv.text());

    let first = &rec.topic("/sample")[0].value;
    let counts: Vec<f64> = ["fx_counts", "fy_counts", "fz_counts", "tx_counts", "ty_counts", "tz_counts"]
        .iter()
        .map(|k| first[*k].as_f64().unwrap_or(0.0))
        .collect();
    assert!(counts.iter().any(|c| *c != 0.0), "the t = 0 sample is a real reading: {first}");
    // The channel's schema says how a quantity is written: an IEEE float (a non-finite value
    // stays non-finite; the reader gives it as null).
    let sample = &rec.channels["/sample"];
    assert_eq!(sample.schema_encoding, "ros2msg", "{}", sample.schema_text);
    assert!(sample.schema_text.lines().any(|l| l.trim() == "float32 theta_deg"), "{}", sample.schema_text);
}
