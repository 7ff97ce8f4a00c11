//! What the real `hssv serve` tells its operators: `/metrics` in the Prometheus
//! text format, parsed here (queue depth, runs by status and verdict, the run-duration
//! histogram, loop overruns, WebSocket clients, dropped frames), and structured logs with
//! the request id on a request's lines and the run id on every line of a run, including
//! those of the run's own thread.

use crate::support::server as server_support;

use serde_json::json;
use server_support::{SHORT, Server, run_id};
use std::collections::BTreeMap;
use std::time::Duration;
use tokio::time::Instant;

const WAIT: Duration = Duration::from_secs(60);

/// A parsed exposition: samples by `name{labels}`, and each family's type.
struct Exposition {
    samples: BTreeMap<String, f64>,
    types: BTreeMap<String, String>,
}

/// Parses the text format strictly: `# HELP`/`# TYPE` before a family's samples, each
/// sample `name{label="value",...} number`, names of the family (histogram suffixes too).
fn parse(text: &str) -> Exposition {
    let mut samples = BTreeMap::new();
    let mut types = BTreeMap::new();
    let mut helped = std::collections::BTreeSet::new();
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# HELP ") {
            helped.insert(rest.split(' ').next().unwrap().to_string());
            continue;
        }
        if let Some(rest) = line.strip_prefix("# TYPE ") {
            let (name, kind) = rest.split_once(' ').unwrap();
            assert!(["counter", "gauge", "histogram"].contains(&kind), "{line}");
            assert!(helped.contains(name), "TYPE before HELP: {line}");
            types.insert(name.to_string(), kind.to_string());
            continue;
        }
        assert!(!line.starts_with('#') && !line.is_empty(), "stray line {line:?}");
        let (key, value) = line.rsplit_once(' ').unwrap();
        let name = key.split('{').next().unwrap();
        assert!(name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'), "{line}");
        let family = ["_bucket", "_sum", "_count"]
            .iter()
            .find_map(|s| name.strip_suffix(s).filter(|f| types.get(*f).is_some_and(|t| t == "histogram")))
            .unwrap_or(name);
        assert!(types.contains_key(family), "sample before its TYPE: {line}");
        let labels = &key[name.len()..];
        if !labels.is_empty() {
            let inner = labels.strip_prefix('{').and_then(|l| l.strip_suffix('}')).unwrap();
            for pair in inner.split("\",").filter(|p| !p.is_empty()) {
                let (k, _) = pair.split_once("=\"").unwrap_or_else(|| panic!("label {pair:?} in {line}"));
                assert!(k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'), "{line}");
            }
        }
        let v: f64 = value.parse().unwrap_or_else(|_| panic!("value of {line}"));
        samples.insert(key.to_string(), v);
    }
    Exposition { samples, types }
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_count_queue_runs_durations_and_live_clients() {
    let (s, _) = Server::start_auth("observe_metrics");
    let before = parse(&s.get("/metrics").await.text());
    for (family, kind) in [
        ("hssv_queue_depth", "gauge"),
        ("hssv_runs", "gauge"),
        ("hssv_run_duration_seconds", "histogram"),
        ("hssv_loop_overruns_total", "counter"),
        ("hssv_ws_clients", "gauge"),
        ("hssv_telemetry_dropped_frames_total", "counter"),
    ] {
        assert_eq!(before.types.get(family).map(String::as_str), Some(kind), "{family}");
    }
    for b in ["sim", "nonlinear", "rig"] {
        assert_eq!(
            before.samples[&format!("hssv_run_duration_seconds_count{{backend=\"{b}\"}}")],
            0.0,
            "{b}"
        );
    }

    let a = run_id(&s.submit("pass_a", SHORT, json!({})).await);
    let b = run_id(&s.submit("pass_b", SHORT, json!({})).await);
    s.wait_final(a, WAIT).await;
    s.wait_final(b, WAIT).await;
    let mut live = s.client.live("status=true").await.unwrap();
    let deadline = Instant::now() + WAIT;
    assert_eq!(live.next_before(deadline).await.unwrap().unwrap()["type"], "subscribed");

    let r = s.get("/metrics").await;
    assert_eq!(r.status, 200);
    assert!(r.header("content-type").unwrap().starts_with("text/plain; version=0.0.4"));
    let m = parse(&r.text());
    assert_eq!(m.samples["hssv_runs{status=\"done\",verdict=\"pass\"}"], 2.0, "{:?}", m.samples);
    assert_eq!(m.samples["hssv_queue_depth"], 0.0);
    assert_eq!(m.samples["hssv_ws_clients"], 1.0);
    assert_eq!(m.samples["hssv_run_duration_seconds_count{backend=\"sim\"}"], 2.0);
    assert!(m.samples["hssv_run_duration_seconds_sum{backend=\"sim\"}"] > 0.0);
    let buckets: Vec<f64> = m
        .samples
        .iter()
        .filter(|(k, _)| k.starts_with("hssv_run_duration_seconds_bucket"))
        .map(|(_, v)| *v)
        .collect();
    assert!(buckets.len() >= 5, "{buckets:?}");
    assert_eq!(m.samples["hssv_run_duration_seconds_bucket{backend=\"sim\",le=\"+Inf\"}"], 2.0);
    let le = |b: &str| m.samples[&format!("hssv_run_duration_seconds_bucket{{backend=\"sim\",le=\"{b}\"}}")];
    assert!(le("0.1") <= le("1") && le("1") <= le("10") && le("10") <= le("+Inf"), "cumulative");
    assert!(m.samples["hssv_loop_overruns_total"] >= 0.0);
    // Provenance and the process: which build, and what it costs.
    let build = format!("hssv_build_info{{version=\"{}\",commit=\"", env!("CARGO_PKG_VERSION"));
    assert!(m.samples.iter().any(|(k, v)| k.starts_with(&build) && *v == 1.0), "{:?}", m.samples.keys());
    assert!(m.samples["process_cpu_seconds_total"] > 0.0);
    assert!(m.samples["process_resident_memory_bytes"] > 1e6);
    assert!(m.samples["process_open_fds"] >= 3.0);
    let start = m.samples["process_start_time_seconds"];
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
    assert!(start > now - 600.0 && start <= now + 1.0, "started {start}, now {now}");
    promtool_check(&r.text());

    live.close().await;
    loop {
        let m = parse(&s.get("/metrics").await.text());
        if m.samples["hssv_ws_clients"] == 0.0 {
            break;
        }
        assert!(Instant::now() < deadline, "the closed client is still counted");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn log_lines_carry_the_request_id_and_the_run_id() {
    let s = Server::start("observe_logs");
    let r =
        s.client.send_with("GET", "/api/v1/runs", &[("x-request-id", "test-req-42")], None).await.unwrap();
    assert_eq!(r.header("x-request-id"), Some("test-req-42"), "echoed");
    let r = s.get("/api/v1/no-such-route").await;
    let generated = r.header("x-request-id").expect("an id for every request").to_string();
    let id = run_id(&s.submit("logged", SHORT, json!({})).await);
    s.wait_final(id, WAIT).await;

    let deadline = Instant::now() + WAIT;
    let run_span = format!("run{{id={id}}}");
    let log = loop {
        let log = s.stderr();
        if log.lines().any(|l| l.contains(&run_span) && l.contains("finished")) {
            break log;
        }
        assert!(Instant::now() < deadline, "no finished line for run {id}:\n{log}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let line = |needle: &str| log.lines().find(|l| l.contains(needle)).map(String::from);
    let answered = line("request{id=test-req-42").expect("the request's line");
    assert!(answered.contains("answered") && answered.contains("status=200"), "{answered}");
    let missing = line(&format!("request{{id={generated}")).expect("the generated id's line");
    assert!(missing.contains("status=404"), "{missing}");
    // The run's lines: its task, and its loop's own thread.
    for what in ["running", "loop starting on its thread", "loop ended", "finished"] {
        let l = log
            .lines()
            .find(|l| l.contains(what) && l.contains(&run_span))
            .unwrap_or_else(|| panic!("no '{what}' line with {run_span}:\n{log}"));
        assert!(!l.contains("request{"), "a run's lines are the run's, not the request's: {l}");
    }
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn json_logs_are_one_object_per_event_with_the_request_and_run_spans_as_fields() {
    let dir = server_support::fresh_dir("observe_json_logs");
    let s = Server::start_in(&dir, &["[log]", "format = \"json\""]);
    let r =
        s.client.send_with("GET", "/api/v1/runs", &[("x-request-id", "json-req-7")], None).await.unwrap();
    assert_eq!(r.status, 200);
    let id = run_id(&s.submit("logged-json", SHORT, json!({})).await);
    s.wait_final(id, WAIT).await;

    let deadline = Instant::now() + WAIT;
    let events = loop {
        let log = s.stderr();
        let events: Vec<serde_json::Value> = log
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not one JSON object per line ({e}): {l}")))
            .collect();
        let finished = |e: &serde_json::Value| e["message"] == "finished" && e["span"]["id"] == id;
        if events.iter().any(finished) {
            break events;
        }
        assert!(Instant::now() < deadline, "no finished event for run {id}:\n{log}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    for e in &events {
        assert!(e["timestamp"].is_string() && e["level"].is_string(), "{e}");
    }
    let answered = events
        .iter()
        .find(|e| e["message"] == "answered" && e["span"]["id"] == "json-req-7")
        .unwrap_or_else(|| panic!("no answered event of the request: {events:#?}"));
    assert_eq!(answered["span"]["name"], "request", "{answered}");
    assert_eq!(answered["span"]["path"], "/api/v1/runs", "{answered}");
    assert_eq!(answered["status"], 200, "the event's fields are top-level: {answered}");
    let run_lines: Vec<_> = events.iter().filter(|e| e["span"]["name"] == "run" && e["span"]["id"] == id).collect();
    assert!(run_lines.len() >= 2, "{events:#?}");
    for e in run_lines {
        let names: Vec<_> = e["spans"].as_array().unwrap().iter().map(|s| s["name"].clone()).collect();
        assert!(!names.contains(&json!("request")), "a run's events are the run's: {e}");
    }
}
}

#[test]
fn an_invalid_hssv_log_is_an_error_naming_it_and_an_unknown_log_format_is_refused() {
    let dir = server_support::fresh_dir("observe_bad_filter");
    let data = dir.join("data");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["serve", "--bind", "127.0.0.1:0", "--no-auth", "--log-format", "json", "--data"])
        .arg(&data)
        .env("HSSV_LOG", "server=loud")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "bad input");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("HSSV_LOG=\"server=loud\"") && err.contains("not a log filter"), "{err}");
    assert!(out.stdout.is_empty(), "it never listened");
    assert!(!data.exists(), "nothing is written before the log is set up");
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["serve", "--log-format", "xml"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("text, json"));
}

/// `promtool check metrics` (Debian's prometheus package) on an exposition: no errors and no
/// lint problems. A missing promtool skips outside CI and fails in CI.
fn promtool_check(text: &str) {
    use std::io::Write;
    let child = std::process::Command::new("promtool")
        .args(["check", "metrics"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn();
    let mut child = match child {
        Ok(c) => c,
        Err(e) => {
            crate::support::tool_missing(
                "server_observability promtool",
                &format!("promtool is missing ({e}; Debian's prometheus)"),
            );
            return;
        }
    };
    child.stdin.take().unwrap().write_all(text.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    let said = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success() && said.trim().is_empty(), "promtool check metrics: {said}\n{text}");
}
