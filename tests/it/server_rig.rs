//! Rig runs end to end through `hssv serve` with a `[rig]` configuration against the real
//! `hssv rig-emulator`: the queue runs one rig run at a time, an operator abort
//! (`POST /runs/{id}/cancel`) ends the run `aborted` with the surfaces commanded to neutral,
//! a safety trip is announced live (`{"type":"abort"}`) and stored with its reason; the
//! database row, its events (with levels) and the MCAP agree.

use crate::support::rig as rig_support;
use crate::support::server as server_support;

use rig_support::emulator;
use serde_json::{Value, json};
use server_support::{Server, fresh_dir, run_id};
use std::time::Duration;

/// 8 s on the rig: gust on at 0.5 s, a step at 1 s.
const LONG: &str = r#"backend("rig"); record_rate(200.0); settle(0.5); gust_on(0.5, deg(1.0)); hold(0.5);
pitch_to(deg(2.0)); hold(7.0);"#;

/// 40 s on the rig: a first run still flying while a second server, on a loaded machine,
/// spends its ~20 s of pre-run analysis before it reaches the rig.
const LONGER: &str = r#"backend("rig"); record_rate(200.0); settle(0.5); gust_on(0.5, deg(1.0)); hold(0.5);
pitch_to(deg(2.0)); hold(39.0);"#;

fn server(name: &str, emu: &rig_support::Emulator) -> Server {
    server_in(&fresh_dir(name), emu)
}

fn server_in(dir: &std::path::Path, emu: &rig_support::Emulator) -> Server {
    let lines = emu.server_config();
    let refs: Vec<&str> = lines.iter().map(String::as_str).collect();
    Server::start_in(dir, &refs)
}

fn is_final(v: &Value) -> bool {
    matches!(v["status"].as_str(), Some("done" | "cancelled" | "interrupted" | "aborted"))
}

/// The MCAP the run left, read back.
fn recording(s: &Server, run: &Value) -> record::Recording {
    let id = run["id"].as_i64().unwrap();
    let dir = s.data.join("runs").join(id.to_string());
    let file = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"));
    record::read(file.unwrap_or_else(|| panic!("no MCAP in {}", dir.display()))).unwrap()
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_an_operator_abort_over_the_api_ends_the_rig_run_aborted_with_the_surfaces_neutral() {
    let emu = emulator(&[]);
    let s = server("rig_operator_abort", &emu);
    let first = run_id(&s.submit("rig-a", LONG, json!({})).await);
    let second = run_id(&s.submit("rig-b", LONG, json!({})).await);
    s.wait_run(first, Duration::from_secs(20), |v| v["status"] == "running").await;
    // One rig run at a time: the second waits while the first flies.
    let b = s.get(&format!("/api/v1/runs/{second}")).await.json().unwrap();
    assert_eq!(b["status"], "queued", "{b}");
    // Abort once the timeline flies (its gust came on).
    emu.wait_line(Duration::from_secs(20), timeline_started);
    let r = s.post(&format!("/api/v1/runs/{first}/cancel"), &json!({})).await;
    assert_eq!(r.status, 202, "{}", r.text());
    let a = s.wait_run(first, Duration::from_secs(10), is_final).await;
    assert_eq!(a["status"], "aborted", "{a}");
    assert_eq!(a["verdict"], "aborted", "{a}");
    assert!(a["abort_reason"].as_str().is_some_and(|r| r.starts_with("operator abort")), "{a}");
    emu.wait_safe();
    // The row, its metrics, events and the recording are consistent.
    assert!(a["metrics"]["loop_jitter_p99_us"].is_number(), "{}", a["metrics"]);
    // The recording is finished but holds only part of the run: it says incomplete.
    assert!(a["artifact"]["complete"] == false, "{a}");
    let events = a["events"].as_array().unwrap();
    assert!(events.iter().all(|e| e["level"].is_string()), "{events:?}");
    assert!(
        events.iter().any(|e| e["message"].as_str().is_some_and(|m| m.starts_with("gate: "))),
        "{events:?}"
    );
    let rec = recording(&s, &a);
    assert!(rec.complete);
    assert_eq!(rec.metadata["results"]["verdict"], "aborted");
    // The second run then takes the rig; cancel it while queued or stop it.
    let r = s.post(&format!("/api/v1/runs/{second}/cancel"), &json!({})).await;
    assert!(r.status == 200 || r.status == 202, "{}", r.text());
    let b = s.wait_run(second, Duration::from_secs(20), is_final).await;
    assert!(matches!(b["status"].as_str(), Some("cancelled" | "aborted")), "{b}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_a_safety_trip_is_announced_live_and_stored_with_its_reason() {
    let emu = emulator(&["--stall-after-s", "2.5"]);
    let s = server("rig_trip", &emu);
    let mut live = s.client.live("status=true").await.unwrap();
    let id = run_id(&s.submit("rig-trip", LONG, json!({})).await);
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    let abort = loop {
        let m = live.next_before(deadline).await.unwrap().expect("an abort message in time");
        if m["type"] == "abort" {
            break m;
        }
    };
    assert_eq!(abort["run"], id, "{abort}");
    assert!(abort["reason"].as_str().is_some_and(|r| r.contains("transducer watchdog")), "{abort}");
    assert!(abort["t"].as_f64().is_some_and(|t| t > 0.5 && t < 3.0), "{abort}");
    let a = s.wait_run(id, Duration::from_secs(10), is_final).await;
    assert_eq!(a["status"], "aborted", "{a}");
    assert!(a["abort_reason"].as_str().is_some_and(|r| r.contains("transducer watchdog")), "{a}");
    let events = a["events"].as_array().unwrap();
    let err = events.iter().find(|e| e["level"] == "error").unwrap_or_else(|| panic!("{events:?}"));
    assert!(err["message"].as_str().unwrap().contains("transducer watchdog"), "{err}");
    assert!(events.iter().any(|e| e["level"] == "warning"), "the stale stream is a warning: {events:?}");
    emu.wait_safe();
    let rec = recording(&s, &a);
    assert!(rec.complete && rec.metadata["results"]["verdict"] == "aborted");
}
}

/// The emulator line that shows a run's timeline under way: its gust came on (at 0.5 s of the
/// plan; the pre-run delay probe moves the cavitator but never the gust).
fn timeline_started(l: &str) -> bool {
    l.starts_with("gust ") && l.contains("on=1")
}

/// Server `a` flies [`LONGER`]; once its timeline runs, `b` submits a rig run, which must end
/// `error`. Returns `a`'s run and `b`'s error.
async fn second_refused_while_first_flies(
    a: &Server,
    b: &Server,
    emu: &rig_support::Emulator,
) -> (i64, String) {
    let first = run_id(&a.submit("rig-a", LONGER, json!({})).await);
    a.wait_run(first, Duration::from_secs(20), |v| v["status"] == "running").await;
    emu.wait_line(Duration::from_secs(20), timeline_started);
    let second = run_id(&b.submit("rig-b", LONG, json!({})).await);
    let refused = b.wait_run(second, Duration::from_secs(40), is_final).await;
    assert_eq!(refused["verdict"], "error", "{refused}");
    (first, refused["error"].as_str().unwrap_or_default().to_string())
}

/// The run ends `done`, not aborted.
async fn flies_its_whole_run(a: &Server, run: i64) {
    let done = a.wait_run(run, Duration::from_secs(90), is_final).await;
    assert_eq!(done["status"], "done", "{done}");
    assert_ne!(done["verdict"], "aborted", "{done}");
}

/// µs since the Unix epoch (the emulator's `wall_us` clock).
fn wall_us() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_micros() as i64
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_two_servers_on_one_rig_the_second_is_refused_naming_the_first_which_flies_on() {
    let emu = emulator(&[]);
    let a = server("rig_two_a", &emu);
    let b = server("rig_two_b", &emu);
    let (first, e) = second_refused_while_first_flies(&a, &b, &emu).await;
    assert!(e.contains("held by another process") && e.contains(&format!("pid {} on host", a.pid())), "{e}");
    assert!(e.contains("process hssv serve"), "the holder is named: {e}");
    // The first flies its whole run undisturbed (before the lock, B's tare interleaved with it).
    flies_its_whole_run(&a, first).await;
    // B never sent a packet: the emulator saw one runner's link sequence only (no second
    // "servo … neutral=1" tare after the first run's commands began).
    let lines = emu.lines();
    // From the timeline's start (the delay probe before it returns to neutral by design).
    let moving = lines.iter().position(|l| timeline_started(l)).unwrap();
    let last_move = lines.iter().rposition(|l| l.starts_with("servo ") && l.contains("neutral=0")).unwrap();
    assert!(
        !lines[moving..last_move].iter().any(|l| l.starts_with("servo ") && l.contains("neutral=1")),
        "no neutral command interleaved with the flying run: {lines:#?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_kill_9_of_the_server_flying_the_rig_neutralises_it_by_its_own_watchdog_and_the_restart_stores_interrupted()
 {
    let emu = emulator(&[]);
    let dir = fresh_dir("rig_kill9");
    let mut s = server_in(&dir, &emu);
    let id = run_id(&s.submit("rig-kill", LONG, json!({})).await);
    emu.wait_line(Duration::from_secs(20), timeline_started);
    let killed_at = wall_us();
    s.kill9();
    let line = emu.wait_line(Duration::from_secs(5), |l| l.starts_with("watchdog neutral=1"));
    let neutral_at: i64 =
        line.split_whitespace().find_map(|w| w.strip_prefix("wall_us=")).unwrap().parse().unwrap();
    let ms = (neutral_at - killed_at) as f64 * 1e-3;
    eprintln!("kill -9 → the rig's watchdog neutralised it after {ms:.1} ms (watchdog 100 ms)");
    // 100 ms watchdog; this VM freezes for up to ~60 ms at times.
    assert!(ms <= 100.0 + 80.0, "{ms} ms: {line}");
    let s = server_in(&dir, &emu);
    let r = s.wait_run(id, Duration::from_secs(10), is_final).await;
    // Cut off by the crash, not stopped by a trip: interrupted, and never queued again.
    assert_eq!(r["status"], "interrupted", "{r}");
    assert_eq!(r["verdict"], "aborted", "{r}");
    let reason = r["error"].as_str().unwrap_or_default();
    assert!(reason.starts_with("hssv stopped; rig neutralised by its own watchdog (time unknown"), "{r}");
}

/// The same rig under two names: the lock is on each of its addresses too, so the second
/// server is refused before a packet and the first flies its whole run.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_a_second_server_naming_the_same_rig_otherwise_is_refused_by_the_address_lock() {
    let emu = emulator(&[]);
    let named = |name: &str, dir: &str| {
        let mut lines = vec!["[rig]".to_string(), format!("name = \"{name}\"")];
        lines.extend(emu.server_config());
        let refs: Vec<&str> = lines.iter().map(String::as_str).collect();
        Server::start_in(&fresh_dir(dir), &refs)
    };
    let a = named("tunnel-A", "rig_named_a");
    let b = named("tunnel-B", "rig_named_b");
    let (first, e) = second_refused_while_first_flies(&a, &b, &emu).await;
    assert!(e.contains("'udp-127.0.0.1:") && e.contains("held by another process"), "{e}");
    flies_its_whole_run(&a, first).await;
}
