//! The server under the worst input of each class at once (not a timed test):
//! `cargo bench --bench resources` (release; the real `hssv serve --no-auth` with the
//! default `[limits]`, a fresh data folder).
//!
//! For `HSSV_BENCH_SECONDS` (20) it keeps firing, all from 127.0.0.1 (one address, so within
//! its `connections_per_ip`): the memory-bomb scripts (a billion-point sweep and Monte Carlo,
//! an endless push, string doubling, nested maps, a plan hoarding memory) at `/validate` and
//! `/runs` from 8 clients, bodies at `body_limit_bytes` from 4, 50 heads that never end, 50
//! bodies that stall after 4 of 1 MiB announced (slowloris), 50 connections that send
//! nothing (each reopened when the server closes it), and 20 Foxglove and 20 `/api/v1/live`
//! WebSockets that subscribe to a real-time run at 500 Hz and never read. Meanwhile
//! `GET /api/v1/health` is asked every 10 ms on a new connection: its latency (p50, p99,
//! max, against the goal of 100 ms) and failures, and the server's resident memory (peak
//! `VmHWM`, against its stated bound), quiet and under the load, are printed.
//! `HSSV_BENCH_CLASSES` (a comma list of `bombs`, `bodies`, `slow`, `ws`; all by default)
//! fires only some, to tell which one costs what.

#![allow(clippy::unwrap_used)]

mod support;
use serde_json::{Value, json};
use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};
use support::{fresh, serve, status_kib};

/// The goal: health answers within this under the worst input.
const HEALTH_GOAL: Duration = Duration::from_millis(100);
/// The stated bound on the server's resident memory under the worst input, MiB.
const RSS_BOUND_MIB: u64 = 1024;

const HEAD: &str = "vehicle(\"tunnel-scale-2015\"); controller(\"reference\"); settle(0.5); hold(1.0);\n";

/// The worst script of each kind (as `tests/it/script_memory.rs` drives them one by one).
const BOMBS: &[&str] = &[
    "sweep(\"seed\", 1..=1000000000);",
    "sweep(\"seed\", -9223372036854775808..=9223372036854775807);",
    "sweep_grid(#{ seed: 0..1000000000 });",
    "monte_carlo(1e9, #{ \"vehicle.iyy\": normal_rel(0.05) });",
    "let a = []; for i in 0..1000000000 { a.push(i); }",
    "let s = \"x\"; loop { s += s; }",
    "let m = #{}; loop { m = #{ a: m, b: m }; }",
    "let s = \"x\"; while s.len() < 30000 { s += s; } for i in 0..100000 { param(\"p\" + i, s); }",
];

fn request(addr: &str, method: &str, path: &str, body: &[u8], within: Duration) -> (u16, String) {
    let Ok(mut s) = TcpStream::connect(addr) else { return (0, String::new()) };
    let _ = s.set_read_timeout(Some(within));
    let head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\n\r\n",
        body.len()
    );
    if s.write_all(head.as_bytes()).and_then(|()| s.write_all(body)).is_err() {
        return (0, String::new());
    }
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out);
    let text = String::from_utf8_lossy(&out).to_string();
    let status = text.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    (status, text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default())
}

fn post(addr: &str, path: &str, body: &Value) -> (u16, Value) {
    let (code, text) = request(addr, "POST", path, body.to_string().as_bytes(), Duration::from_secs(120));
    (code, serde_json::from_str(&text).unwrap_or(Value::Null))
}

/// Health every 10 ms until `stop`: each answer's latency (a failure as `None`).
fn probe(addr: String, stop: Arc<AtomicBool>) -> Vec<Option<Duration>> {
    let mut out = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        let at = Instant::now();
        let (code, _) = request(&addr, "GET", "/api/v1/health", b"", Duration::from_secs(30));
        out.push((code == 200).then(|| at.elapsed()));
        std::thread::sleep(Duration::from_millis(10).saturating_sub(at.elapsed()));
    }
    out
}

fn summary(name: &str, lat: &[Option<Duration>]) -> Duration {
    let mut ok: Vec<Duration> = lat.iter().flatten().copied().collect();
    ok.sort();
    let q = |p: f64| ok.get(((ok.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or_default();
    let max = ok.last().copied().unwrap_or_default();
    println!(
        "health {name}: {} asked, {} failed; p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        lat.len(),
        lat.len() - ok.len(),
        q(0.5).as_secs_f64() * 1e3,
        q(0.99).as_secs_f64() * 1e3,
        max.as_secs_f64() * 1e3
    );
    max
}

/// Keeps one connection of a kind open, reopened when the server closes it; counts the reopenings.
fn holder(addr: String, first: String, stop: Arc<AtomicBool>, reopened: Arc<AtomicU64>) {
    while !stop.load(Ordering::Relaxed) {
        let Ok(mut s) = TcpStream::connect(&addr) else {
            std::thread::sleep(Duration::from_millis(100));
            continue;
        };
        let _ = s.write_all(first.as_bytes());
        let _ = s.set_read_timeout(Some(Duration::from_millis(200)));
        let mut buf = [0u8; 512];
        while !stop.load(Ordering::Relaxed) {
            match s.read(&mut buf) {
                Ok(0) => break,
                Ok(_) => {}
                Err(e)
                    if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
                Err(_) => break,
            }
        }
        reopened.fetch_add(1, Ordering::Relaxed);
    }
}

/// A WebSocket upgrade that subscribes (`sub`, a text frame) and then never reads.
fn stalled_ws(addr: &str, path: &str, protocol: Option<&str>, sub: Option<&str>) -> Option<TcpStream> {
    let mut s = TcpStream::connect(addr).ok()?;
    let proto = protocol.map(|p| format!("Sec-WebSocket-Protocol: {p}\r\n")).unwrap_or_default();
    let req = format!(
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n{proto}\r\n"
    );
    s.write_all(req.as_bytes()).ok()?;
    if let Some(text) = sub {
        let payload = text.as_bytes();
        let mask = [3u8, 1, 4, 1];
        let mut f = vec![0x81u8, 0x80 | 126];
        f.extend_from_slice(&u16::try_from(payload.len()).ok()?.to_be_bytes());
        f.extend_from_slice(&mask);
        f.extend(payload.iter().enumerate().map(|(i, b)| b ^ mask[i % 4]));
        s.write_all(&f).ok()?;
    }
    Some(s)
}

fn main() {
    let seconds = std::env::var("HSSV_BENCH_SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(20u64);
    let classes = std::env::var("HSSV_BENCH_CLASSES").unwrap_or_else(|_| "bombs,bodies,slow,ws".into());
    let fires = |class: &str| classes.split(',').any(|c| c.trim() == class);
    let dir = fresh("resources", "worst");
    let (server, url) = serve(&dir, "live_default_rate_hz = 500.0\n", None);
    let addr = url.trim_start_matches("http://").trim_end_matches('/').to_string();
    let pid = server.0.id();
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "hssv serve {addr} (pid {pid}); load average {}",
        load.split(' ').take(3).collect::<Vec<_>>().join(" ")
    );

    // Quiet.
    let stop = Arc::new(AtomicBool::new(false));
    let quiet = {
        let (a, s) = (addr.clone(), stop.clone());
        std::thread::spawn(move || probe(a, s))
    };
    std::thread::sleep(Duration::from_secs(3));
    stop.store(true, Ordering::Relaxed);
    let quiet_max = summary("quiet", &quiet.join().unwrap());
    let quiet_rss = status_kib(pid, "VmRSS") / 1024;

    // A real-time run streaming at 500 Hz for the stalled WebSockets, then the load.
    let hold = seconds + 10;
    let (code, run) = post(
        &addr,
        "/api/v1/runs",
        &json!({"name": "stream", "realtime": true,
                "source": format!("record_rate(500); settle(0.5); hold({hold}.0);")}),
    );
    assert_eq!(code, 201, "{run}");
    let run_id = run["runs"][0]["id"].as_i64().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let reopened = Arc::new(AtomicU64::new(0));
    let mut threads = Vec::new();
    let mut sockets = Vec::new();
    let fox_sub = json!({"op": "subscribe", "subscriptions": [
        {"id": 0, "channelId": 1}, {"id": 1, "channelId": 2}, {"id": 2, "channelId": 3}]})
    .to_string();
    for _ in 0..if fires("ws") { 20 } else { 0 } {
        sockets.extend(stalled_ws(&addr, "/api/v1/foxglove", Some("foxglove.websocket.v1"), Some(&fox_sub)));
        let live = format!("/api/v1/live?status=true&run={run_id}&rate_hz=500");
        sockets.extend(stalled_ws(&addr, &live, None, None));
    }
    let stalled_ws_open = sockets.len();
    for i in 0..if fires("slow") { 150 } else { 0 } {
        let first = match i % 3 {
            0 => format!("GET /api/v1/runs HTTP/1.1\r\nHost: {addr}\r\n"),
            1 => format!(
                "POST /api/v1/validate HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
                 Content-Length: 1048576\r\n\r\n{{\"so"
            ),
            _ => String::new(),
        };
        let (a, s, r) = (addr.clone(), stop.clone(), reopened.clone());
        threads.push(std::thread::spawn(move || holder(a, first, s, r)));
    }
    let answers = Arc::new(std::sync::Mutex::new(std::collections::BTreeMap::<String, u64>::new()));
    for k in 0..if fires("bombs") { 8 } else { 0 } {
        let (a, s, answers) = (addr.clone(), stop.clone(), answers.clone());
        threads.push(std::thread::spawn(move || {
            let mut i = k;
            while !s.load(Ordering::Relaxed) {
                let path = if i % 2 == 0 { "/api/v1/validate" } else { "/api/v1/runs" };
                let source = format!("{HEAD}{}", BOMBS[i % BOMBS.len()]);
                let (code, _) = post(&a, path, &json!({"name": "bomb", "source": source}));
                *answers.lock().unwrap().entry(format!("bomb {path} {code}")).or_insert(0) += 1;
                i += 1;
            }
        }));
    }
    let big = format!("{{\"source\": \"{}\"}}", "x".repeat(1024 * 1024 - 20));
    for _ in 0..if fires("bodies") { 4 } else { 0 } {
        let (a, s, answers, big) = (addr.clone(), stop.clone(), answers.clone(), big.clone());
        threads.push(std::thread::spawn(move || {
            while !s.load(Ordering::Relaxed) {
                let (code, _) =
                    request(&a, "POST", "/api/v1/validate", big.as_bytes(), Duration::from_secs(60));
                *answers.lock().unwrap().entry(format!("full body {code}")).or_insert(0) += 1;
            }
        }));
    }
    let loaded = {
        let (a, s) = (addr.clone(), stop.clone());
        std::thread::spawn(move || probe(a, s))
    };
    let mut rss_max = 0;
    let until = Instant::now() + Duration::from_secs(seconds);
    while Instant::now() < until {
        rss_max = rss_max.max(status_kib(pid, "VmRSS") / 1024);
        std::thread::sleep(Duration::from_millis(100));
    }
    stop.store(true, Ordering::Relaxed);
    let loaded_max = summary("under the worst input", &loaded.join().unwrap());
    let hwm = status_kib(pid, "VmHWM") / 1024;
    for t in threads {
        let _ = t.join();
    }
    drop(sockets);
    println!(
        "resident memory: quiet {quiet_rss} MiB; under the load {rss_max} MiB (sampled), peak {hwm} MiB (VmHWM)"
    );
    println!(
        "fired {classes} for {seconds} s: {stalled_ws_open} stalled WebSockets, held connections reopened {} \
         times after the server closed them, answers {:?}",
        reopened.load(Ordering::Relaxed),
        answers.lock().unwrap()
    );
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average after: {}", load.split(' ').take(3).collect::<Vec<_>>().join(" "));
    let met = |ok: bool| if ok { "met" } else { "MISSED" };
    println!(
        "goal health < {} ms: {} (quiet max {:.1} ms); goal peak RSS < {RSS_BOUND_MIB} MiB: {}",
        HEALTH_GOAL.as_millis(),
        met(loaded_max < HEALTH_GOAL),
        quiet_max.as_secs_f64() * 1e3,
        met(hwm < RSS_BOUND_MIB)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
