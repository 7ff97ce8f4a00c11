//! The real `hssv serve` closes its doors: every route asks for a token before it looks at
//! the body; a stalled head or body is timed out and one address holds only so many
//! connections; a revoked token's Foxglove socket, long poll and upload end at once (and on a
//! revocation by another process soon after); a run that outpaces the wall clock reaches a
//! fast Foxglove client whole, and a slow one is told of every message it lost; what a
//! Foxglove client sees of a real-time run is its recording, message for message.

use crate::support::budget;
use crate::support::server as server_support;

use serde_json::{Value, json};
use server_support::{Server, fresh_dir, hssv_token, run_id};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

fn addr(url: &str) -> String {
    url.trim_start_matches("http://").trim_end_matches('/').to_string()
}

/// Reads what the server sends until it closes or `within` passes; the bytes and whether it closed.
fn read_until_closed(s: &mut TcpStream, within: Duration) -> (String, bool) {
    let deadline = Instant::now() + within;
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return (String::from_utf8_lossy(&out).into(), false);
        }
        s.set_read_timeout(Some(left)).unwrap();
        match s.read(&mut buf) {
            Ok(0) => return (String::from_utf8_lossy(&out).into(), true),
            Ok(n) => out.extend_from_slice(&buf[..n]),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(_) => return (String::from_utf8_lossy(&out).into(), true),
        }
    }
}

fn status_of(text: &str) -> u16 {
    text.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0)
}

/// A path of the document with its parameters filled in (`1` for ids, `x` for names).
fn concrete(path: &str) -> String {
    path.split('/')
        .map(|seg| match seg {
            s if s.starts_with('{') && (s.contains("id") || s == "{run}") => "1",
            s if s.starts_with('{') => "x",
            s => s,
        })
        .collect::<Vec<_>>()
        .join("/")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_documented_route_asks_for_a_token_before_it_reads_the_body() {
    let (s, _) = Server::start_auth("doors_auth_first");
    let doc = s.get("/api/v1/openapi.json").await.json().unwrap();
    let mut checked = 0;
    for (path, ops) in doc["paths"].as_object().unwrap() {
        for (method, op) in ops.as_object().unwrap() {
            // Public operations declare an empty security requirement.
            let public = op["security"].as_array().is_some_and(|s| s.iter().any(|r| r == &json!({})));
            if public {
                continue;
            }
            let method = method.to_ascii_uppercase();
            let target = concrete(path);
            let mut c = TcpStream::connect(addr(&s.url)).unwrap();
            let body = "not what any route reads";
            let req = format!(
                "{method} {target} HTTP/1.1\r\nHost: {}\r\nConnection: close\r\nContent-Type: \
                 application/x-nonsense\r\nContent-Length: {}\r\n\r\n{body}",
                addr(&s.url),
                body.len()
            );
            c.write_all(req.as_bytes()).unwrap();
            let (reply, _) = read_until_closed(&mut c, budget(Duration::from_secs(30)));
            assert_eq!(status_of(&reply), 401, "{method} {target} without a token: {reply}");
            assert!(reply.contains("\"unauthorized\""), "{method} {target}: {reply}");
            checked += 1;
        }
    }
    assert!(checked > 30, "every operation of the document: {checked}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_body_is_answered_408_and_a_stalled_head_is_closed_within_the_timeouts() {
    let dir = fresh_dir("doors_timeouts");
    let (s, token) =
        Server::start_auth_in(&dir, &["[limits]", "header_timeout_s = 1.0", "body_timeout_s = 1.0"]);
    // Slowloris: a body of 100 bytes announced, 4 sent.
    let mut c = TcpStream::connect(addr(&s.url)).unwrap();
    let head = format!(
        "POST /api/v1/validate HTTP/1.1\r\nHost: {}\r\nAuthorization: Bearer {token}\r\nContent-Type: \
         application/json\r\nContent-Length: 100\r\n\r\n{{\"so",
        addr(&s.url)
    );
    let at = Instant::now();
    c.write_all(head.as_bytes()).unwrap();
    let (reply, closed) = read_until_closed(&mut c, budget(Duration::from_secs(20)));
    let took = at.elapsed();
    assert_eq!(status_of(&reply), 408, "{reply}");
    assert!(reply.contains("request_timeout") && reply.contains("body_timeout_s"), "{reply}");
    assert!(closed, "the connection is closed after the 408");
    assert!(took >= Duration::from_millis(900), "not before the timeout: {took:?}");
    assert!(took < budget(Duration::from_secs(5)), "within the timeout and a margin: {took:?}");

    // A head that never ends, and a connection that never sends one.
    for partial in ["GET /api/v1/health HTTP/1.1\r\nHost: x\r\n", ""] {
        let mut c = TcpStream::connect(addr(&s.url)).unwrap();
        let at = Instant::now();
        c.write_all(partial.as_bytes()).unwrap();
        let (_, closed) = read_until_closed(&mut c, budget(Duration::from_secs(20)));
        assert!(closed && at.elapsed() < budget(Duration::from_secs(5)), "{partial:?}: {:?}", at.elapsed());
    }
    // A moving request is not affected.
    assert_eq!(s.get("/api/v1/health").await.status, 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_address_holds_at_most_its_connections_and_gets_them_back_when_they_close() {
    let dir = fresh_dir("doors_per_ip");
    let s = Server::start_in(&dir, &["[limits]", "connections_per_ip = 3", "header_timeout_s = 60"]);
    let held: Vec<TcpStream> = (0..3).map(|_| TcpStream::connect(addr(&s.url)).unwrap()).collect();
    let mut fourth = TcpStream::connect(addr(&s.url)).unwrap();
    let (reply, closed) = read_until_closed(&mut fourth, budget(Duration::from_secs(20)));
    assert_eq!(status_of(&reply), 503, "{reply}");
    assert!(reply.contains("connections_per_ip") && closed, "{reply}");
    let metrics_line = |text: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix("hssv_connections_refused_total "))
            .and_then(|v| v.parse::<f64>().ok())
    };
    drop(held);
    // The server sees the closes and gives the places back.
    let deadline = Instant::now() + budget(Duration::from_secs(20));
    let metrics = loop {
        match s.client.get("/metrics").await {
            Ok(r) if r.status == 200 => break r.text(),
            _ => assert!(Instant::now() < deadline, "the places were never given back"),
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(metrics_line(&metrics).is_some_and(|n| n >= 1.0), "{metrics}");
}

/// A minimal Foxglove WebSocket client on a raw socket (RFC 6455 framing): enough to
/// subscribe and to read, or not read, what the server sends.
struct Fox {
    s: BufReader<TcpStream>,
}

/// One message from the server.
#[derive(Debug)]
enum FoxMsg {
    Text(Value),
    /// messageData: its subscription id, log time (ns since the Unix epoch) and body.
    Data(u32, u64, Vec<u8>),
    Close(u16),
}

impl Fox {
    fn connect(url: &str, token: &str) -> Self {
        let mut s = TcpStream::connect(addr(url)).unwrap();
        let req = format!(
            "GET /api/v1/foxglove?token={token} HTTP/1.1\r\nHost: {}\r\nUpgrade: websocket\r\n\
             Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\
             Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n",
            addr(url)
        );
        s.write_all(req.as_bytes()).unwrap();
        s.set_read_timeout(Some(budget(Duration::from_secs(30)))).unwrap();
        let mut r = BufReader::new(s);
        let mut line = String::new();
        r.read_line(&mut line).unwrap();
        assert!(line.contains(" 101 "), "the upgrade: {line}");
        while line != "\r\n" {
            line.clear();
            r.read_line(&mut line).unwrap();
        }
        Self { s: r }
    }

    fn subscribe(&mut self, channels: &[(u32, u32)]) {
        let subs: Vec<Value> = channels.iter().map(|(id, ch)| json!({"id": id, "channelId": ch})).collect();
        let payload = json!({"op": "subscribe", "subscriptions": subs}).to_string().into_bytes();
        let mask = [7u8, 1, 8, 3];
        let mut f = vec![0x81u8];
        match u16::try_from(payload.len()) {
            Ok(n) if n < 126 => f.push(0x80 | n as u8),
            Ok(n) => {
                f.push(0x80 | 126);
                f.extend_from_slice(&n.to_be_bytes());
            }
            Err(_) => panic!("a subscription message of {} bytes", payload.len()),
        }
        f.extend_from_slice(&mask);
        f.extend(payload.iter().enumerate().map(|(i, b)| b ^ mask[i % 4]));
        self.s.get_mut().write_all(&f).unwrap();
    }

    /// Subscribes and returns once the server has taken the subscriptions: one more, to a
    /// channel nobody advertised, goes last in the same message, and the server answers it
    /// (a warning) after the ones before it are in place.
    fn subscribe_acked(&mut self, channels: &[(u32, u32)]) {
        const ACK: (u32, u32) = (99, 9999);
        let mut with = channels.to_vec();
        with.push(ACK);
        self.subscribe(&with);
        let answer = format!("subscription {}: channel {} is not advertised", ACK.0, ACK.1);
        loop {
            match self.next(budget(Duration::from_secs(30))) {
                Some(FoxMsg::Text(v)) if v["message"].as_str().is_some_and(|m| m == answer) => return,
                Some(_) => {}
                None => panic!("the server never answered the subscription"),
            }
        }
    }

    /// The next message; `None` when the socket ended or nothing came within `within`.
    fn next(&mut self, within: Duration) -> Option<FoxMsg> {
        self.s.get_mut().set_read_timeout(Some(within)).unwrap();
        let mut h = [0u8; 2];
        self.s.read_exact(&mut h).ok()?;
        let len = match h[1] & 0x7f {
            126 => {
                let mut b = [0u8; 2];
                self.s.read_exact(&mut b).ok()?;
                u16::from_be_bytes(b) as usize
            }
            127 => {
                let mut b = [0u8; 8];
                self.s.read_exact(&mut b).ok()?;
                u64::from_be_bytes(b) as usize
            }
            n => n as usize,
        };
        let mut p = vec![0u8; len];
        self.s.read_exact(&mut p).ok()?;
        Some(match h[0] & 0x0f {
            0x1 => FoxMsg::Text(serde_json::from_slice(&p).unwrap()),
            0x2 => {
                assert_eq!(p[0], 1, "messageData");
                let id = u32::from_le_bytes(p[1..5].try_into().unwrap());
                let log_ns = u64::from_le_bytes(p[5..13].try_into().unwrap());
                FoxMsg::Data(id, log_ns, p[13..].to_vec())
            }
            0x8 => FoxMsg::Close(p.get(..2).map_or(0, |c| u16::from_be_bytes([c[0], c[1]]))),
            op => panic!("opcode {op}"),
        })
    }
}

/// The `/current/` channels: sample, prediction, events.
const CURRENT: [(u32, u32); 3] = [(0, 1), (1, 2), (2, 3)];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_revoked_tokens_foxglove_socket_and_long_poll_end_at_once_whoever_revokes() {
    let dir = fresh_dir("doors_revoke");
    let (s, _) = Server::start_auth_in(&dir, &[]);
    let data = dir.join("data");
    let kiosk = hssv_token(&data, &["create", "--role", "viewer", "--name", "kiosk"]);
    let mut fox = Fox::connect(&s.url, &kiosk);
    fox.subscribe(&CURRENT);
    // A long real-time run keeps the socket busy.
    let id = run_id(&s.submit("doors-revoke", "settle(0.5); hold(60.0);", json!({"realtime": true})).await);
    let streaming = loop {
        match fox.next(budget(Duration::from_secs(30))) {
            Some(FoxMsg::Data(..)) => break true,
            Some(_) => {}
            None => break false,
        }
    };
    assert!(streaming, "the run streams");
    let r = s.client.send("DELETE", "/api/v1/tokens/kiosk", None).await.unwrap();
    assert_eq!(r.status, 200, "{}", r.text());
    let at = Instant::now();
    let mut after = 0;
    let close = loop {
        match fox.next(budget(Duration::from_secs(5))) {
            Some(FoxMsg::Close(code)) => break Some(code),
            Some(_) => after += 1,
            None => break None,
        }
    };
    assert_eq!(close, Some(1008), "closed with policy violation after {after} messages");
    assert!(at.elapsed() < budget(Duration::from_secs(1)), "closed {:?} after the revocation", at.elapsed());
    assert!(fox.next(Duration::from_millis(500)).is_none(), "nothing after the close");

    // Another process revokes (`hssv token revoke` on the data folder): the sweep finds it.
    let wall = hssv_token(&data, &["create", "--role", "viewer", "--name", "wall"]);
    let mut fox = Fox::connect(&s.url, &wall);
    fox.subscribe(&CURRENT);
    assert!(fox.next(budget(Duration::from_secs(30))).is_some());
    let _ = hssv_token(&data, &["revoke", "wall"]);
    let at = Instant::now();
    let close = loop {
        match fox.next(budget(Duration::from_secs(5))) {
            Some(FoxMsg::Close(code)) => break Some(code),
            Some(_) => {}
            None => break None,
        }
    };
    assert_eq!(close, Some(1008));
    assert!(at.elapsed() < budget(Duration::from_secs(2)), "closed {:?} after the CLI revoked", at.elapsed());

    // An agent's control long poll ends with 401 when its token is revoked.
    let agent_token = hssv_token(&data, &["create", "--role", "agent", "--name", "bench-7"]);
    let agent = s.client_with(&agent_token);
    let reg = agent.post_json("/api/v1/agents", &json!({"name": "bench-7", "sim_slots": 1})).await.unwrap();
    assert_eq!(reg.status, 201, "{}", reg.text());
    let agent_id = reg.json().unwrap()["agent_id"].as_i64().unwrap();
    let poll = tokio::spawn(async move {
        let at = Instant::now();
        let r = agent.get(&format!("/api/v1/agents/{agent_id}/control?wait_ms=30000")).await.unwrap();
        (r, at)
    });
    // The poll is past authentication and waiting: then the token is revoked.
    s.wait_metric("hssv_agent_controls_waiting", budget(Duration::from_secs(30)), |n| n >= 1.0).await;
    let r = s.client.send("DELETE", "/api/v1/tokens/bench-7", None).await.unwrap();
    assert_eq!(r.status, 200, "{}", r.text());
    let revoked_at = Instant::now();
    let (r, _) = poll.await.unwrap();
    assert_eq!(r.status, 401, "{}", r.text());
    assert!(r.text().contains("revoked"), "{}", r.text());
    assert!(revoked_at.elapsed() < budget(Duration::from_secs(1)), "{:?}", revoked_at.elapsed());
    let _ = s.client.post_json(&format!("/api/v1/runs/{id}/cancel"), &json!({})).await;
}

/// What a connection got of one run, read until the server said the run's telemetry ended
/// (which it says after the run's last message and the connection's report of its losses).
#[derive(Debug)]
struct Tally {
    run: i64,
    /// Data messages per subscription (sample, prediction, events).
    got: [u64; 3],
    /// Losses the status messages told, by topic.
    lost: std::collections::BTreeMap<String, u64>,
    /// What the server published of the run: samples, predictions, events.
    published: [u64; 3],
}

/// Reads until a run's telemetry ended (within `within` in all); see [`Tally`].
fn until_ended(fox: &mut Fox, within: Duration) -> Tally {
    let deadline = Instant::now() + within;
    let mut got = [0u64; 3];
    let mut lost = std::collections::BTreeMap::new();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let m = fox.next(left.max(Duration::from_millis(1)));
        match m {
            Some(FoxMsg::Data(id, ..)) => got[id as usize] += 1,
            Some(FoxMsg::Text(v)) if v["op"] == "status" => {
                let text = v["message"].as_str().unwrap_or("");
                if let Some((_, each)) = text.split_once(" messages dropped (") {
                    for part in each.trim_end_matches(')').split(", ") {
                        let (topic, n) = part.rsplit_once(": ").unwrap();
                        *lost.entry(topic.to_string()).or_insert(0) += n.parse::<u64>().unwrap();
                    }
                }
                if let Some((run, counts)) =
                    text.strip_prefix("run ").and_then(|r| r.split_once(" telemetry ended: "))
                {
                    let n: Vec<u64> =
                        counts.split(", ").map(|c| c.split(' ').next().unwrap().parse().unwrap()).collect();
                    let published = [n[0], n[1], n[2]];
                    return Tally { run: run.parse().unwrap(), got, lost, published };
                }
            }
            Some(FoxMsg::Text(_)) => {}
            Some(FoxMsg::Close(code)) => panic!("closed ({code}) before the run ended: {got:?} {lost:?}"),
            None => panic!("no end of the run's telemetry within {within:?}: {got:?} {lost:?}"),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fast_run_reaches_a_fast_foxglove_client_whole_and_a_slow_one_is_told_each_loss() {
    // Live at the recording's 500 Hz: enough data that a client which does not read
    // overflows its queue and its socket's buffers.
    let dir = fresh_dir("doors_fox_drops");
    let (s, _) = Server::start_auth_in(&dir, &["live_default_rate_hz = 500.0"]);
    let viewer = hssv_token(&s.data, &["create", "--role", "viewer", "--name", "screens"]);
    let metric = |text: &str, key: &str| {
        text.lines().find_map(|l| l.strip_prefix(key)?.strip_prefix(' ')).and_then(|v| v.parse::<f64>().ok())
    };
    let dropped_key = |channel: &str| {
        format!("hssv_telemetry_dropped_frames_total{{stream=\"foxglove\",channel=\"{channel}\"}}")
    };
    let before = s.get("/metrics").await.text();
    assert_eq!(
        metric(&before, &dropped_key("sample")),
        Some(0.0),
        "the labelled counter exists from the start"
    );

    // A fast client, subscribed before a 5 s run that is not paced to the wall clock.
    let mut fast = Fox::connect(&s.url, &viewer);
    fast.subscribe_acked(&CURRENT);
    let reader = std::thread::spawn(move || until_ended(&mut fast, budget(Duration::from_secs(120))));
    let run = |id: i64| {
        let s = &s;
        async move {
            let run = s.wait_final(id, budget(Duration::from_secs(120))).await;
            assert_eq!(run["status"], "done", "{run}");
            let mcap = s.get(&format!("/api/v1/runs/{id}/mcap")).await;
            assert_eq!(mcap.status, 200);
            let rec = record::read_bytes(&mcap.body, "run").unwrap();
            let recorded = [rec.topic("/sample"), rec.topic("/prediction"), rec.topic("/events")]
                .map(|t| t.len() as u64);
            (run, recorded)
        }
    };
    let fast_run = "record_rate(50); settle(0.5); pitch_to(deg(2.0)); hold(4.5);";
    let id = run_id(&s.submit("doors-fast", fast_run, json!({})).await);
    let (_, recorded) = run(id).await;
    let fast = reader.join().unwrap();
    assert_eq!(fast.run, id, "{fast:?}");
    // The loop's channel to the forwarder holds 4096 messages: this run's 505 all reach it.
    assert_eq!(fast.published, recorded, "the server published every message of the run");
    assert!(fast.lost.is_empty(), "the fast client lost nothing: {fast:?}");
    assert_eq!(fast.got, recorded, "the fast client got every sample, prediction and event of the run");

    // The fast client is gone before the slow one comes (the counters are the slow one's).
    let deadline = Instant::now() + budget(Duration::from_secs(30));
    let before = loop {
        let m = s.get("/metrics").await.text();
        if metric(&m, "hssv_ws_clients") == Some(0.0) {
            break m;
        }
        assert!(Instant::now() < deadline, "the fast client's connection never closed");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };

    // A slow client reads nothing until a longer run is over: its queue and socket overflow.
    let mut slow = Fox::connect(&s.url, &viewer);
    slow.subscribe_acked(&CURRENT);
    let long_run = "record_rate(500); settle(0.5); pitch_to(deg(2.0)); hold(20.0);";
    let id = run_id(&s.submit("doors-slow", long_run, json!({})).await);
    let (details, recorded) = run(id).await;
    let slow = until_ended(&mut slow, budget(Duration::from_secs(120)));
    assert_eq!(slow.run, id, "{slow:?}");
    // Losses are told by topic; what the connection lost before it saw whose it was (it fell
    // behind the run's broadcast) is told as such.
    let unknown = "unknown (the connection fell behind)";
    let topics = ["/current/sample", "/current/prediction", "/current/events", unknown];
    let dropped: Vec<u64> = topics.iter().map(|t| slow.lost.get(*t).copied().unwrap_or(0)).collect();
    assert!(slow.lost.keys().all(|t| topics.contains(&t.as_str())), "{slow:?}");
    assert!(dropped[0] > 0, "the slow client lost samples: {slow:?}");
    let received: u64 = slow.got.iter().sum();
    let published: u64 = slow.published.iter().sum();
    assert_eq!(
        received + dropped.iter().sum::<u64>(),
        published,
        "received + told lost = published: {slow:?}"
    );
    for i in 0..3 {
        assert!(slow.got[i] + dropped[i] <= slow.published[i], "{}: {slow:?}", topics[i]);
        assert!(slow.published[i] <= recorded[i], "{}: {slow:?} of {recorded:?} recorded", topics[i]);
    }
    // A loaded machine may let the loop outrun its forwarder: the samples that never reached
    // it are the ones the run's events say were dropped.
    let loop_dropped: u64 = details["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|e| e["message"].as_str()?.split_once(" telemetry samples dropped for live viewers"))
        .map(|(n, _)| n.parse::<u64>().unwrap())
        .sum();
    assert_eq!(slow.published[0] + loop_dropped, recorded[0], "{slow:?} of {recorded:?} recorded");
    let after = s.get("/metrics").await.text();
    for (i, channel) in ["sample", "prediction", "events", "unknown"].iter().enumerate() {
        let counted =
            metric(&after, &dropped_key(channel)).unwrap() - metric(&before, &dropped_key(channel)).unwrap();
        assert_eq!(counted, dropped[i] as f64, "{channel} drops counted");
    }
}

/// The messages of a recording per topic, as stored: (log time, body bytes), in file order.
fn stored(mcap: &[u8]) -> std::collections::BTreeMap<String, Vec<(u64, Vec<u8>)>> {
    let mut out = std::collections::BTreeMap::<String, Vec<(u64, Vec<u8>)>>::new();
    let opts = mcap::read::Options::ValidateChunkCrcs.into();
    for m in mcap::MessageStream::new_with_options(mcap, opts).unwrap() {
        let m = m.unwrap();
        out.entry(m.channel.topic.clone()).or_default().push((m.log_time, m.data.into_owned()));
    }
    out
}

server_support::both! {
    /// One clock and one encoding: every sample, prediction and event a Foxglove client gets
    /// of a real-time run (paced by the forwarder, which once stamped its own clock) has the
    /// log time and the bytes of the same message in the run's MCAP, and none is missing.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_real_time_runs_live_foxglove_messages_are_its_recording_message_for_message() {
        let dir = fresh_dir("doors_fox_same");
        let (s, _) = Server::start_auth_in(&dir, &["live_default_rate_hz = 500.0"]);
        let viewer = hssv_token(&s.data, &["create", "--role", "viewer", "--name", "screens"]);
        let mut fox = Fox::connect(&s.url, &viewer);
        // The subscription is in place before the run.
        fox.subscribe_acked(&CURRENT);
        let reader = std::thread::spawn(move || {
            let mut got: [Vec<(u64, Vec<u8>)>; 3] = Default::default();
            while let Some(m) = fox.next(budget(Duration::from_secs(5))) {
                match m {
                    FoxMsg::Data(id, log_ns, body) => got[id as usize].push((log_ns, body)),
                    FoxMsg::Close(_) => break,
                    FoxMsg::Text(_) => {}
                }
            }
            got
        });
        let script = "record_rate(50); settle(0.5); pitch_to(deg(2.0)); hold(0.5); gust_on(2.0, deg(1.0)); \
                      hold(0.5); gust_off(); hold(0.5);";
        let id = run_id(&s.submit("doors-same", script, json!({"realtime": true})).await);
        let run = s.wait_final(id, budget(Duration::from_secs(120))).await;
        assert_eq!(run["status"], "done", "{run}");
        let mcap = s.get(&format!("/api/v1/runs/{id}/mcap")).await;
        assert_eq!(mcap.status, 200);
        let want = stored(&mcap.body);
        let live = reader.join().unwrap();
        for (i, topic) in ["/sample", "/prediction", "/events"].iter().enumerate() {
            let rec = &want[*topic];
            assert!(!rec.is_empty(), "{topic} recorded");
            assert_eq!(live[i].len(), rec.len(), "{topic}: every recorded message arrived live, no more");
            for (k, (a, b)) in live[i].iter().zip(rec).enumerate() {
                assert_eq!(a.0, b.0, "{topic} #{k}: live log time vs recorded");
                assert!(a.1 == b.1, "{topic} #{k}: live body {:?} vs recorded {:?}", a.1, b.1);
            }
        }
        // An event's own timestamp is its log time: the same instant in both.
        let events: Vec<(u64, Value)> =
            want["/events"].iter().map(|(t, b)| (*t, serde_json::from_slice(b).unwrap())).collect();
        let gust = events.iter().find(|e| e.1["message"] == "gust on").expect("gust on logged");
        let ts = &gust.1["timestamp"];
        assert_eq!(ts["sec"].as_u64().unwrap() * 1_000_000_000 + ts["nsec"].as_u64().unwrap(), gust.0, "{gust:?}");
    }
}

/// Resident memory of a process, bytes (from `/proc`).
fn rss_bytes(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kib| kib * 1024)
}

/// Stalled connections (heads and bodies), bodies at the size limit and memory bombs
/// compiling, all at once: health keeps answering within a generous budget (a debug build on
/// a shared machine; the 100 ms goal is `cargo bench --bench resources`'s) and the server's
/// memory stays bounded.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn under_stalled_connections_full_bodies_and_bombs_health_answers_and_memory_stays_bounded() {
    /// The stated bound on the server's resident memory under this load.
    const RSS_MAX: u64 = 300 * 1024 * 1024;
    let dir = fresh_dir("doors_resources");
    let (s, token) = Server::start_auth_in(
        &dir,
        &[
            "[limits]",
            "connections_per_ip = 200",
            "header_timeout_s = 30",
            "body_timeout_s = 30",
            "compile_memory_mb = 64",
            "compiles = 2",
        ],
    );
    let idle = rss_bytes(s.pid());
    let host = addr(&s.url);
    let mut held = Vec::new();
    // 80 heads that never end, 80 bodies that stall after 4 bytes of 1 MB announced.
    for i in 0..160 {
        let mut c = TcpStream::connect(&host).unwrap();
        let req = if i % 2 == 0 {
            format!("GET /api/v1/runs HTTP/1.1\r\nHost: {host}\r\n")
        } else {
            format!(
                "POST /api/v1/validate HTTP/1.1\r\nHost: {host}\r\nAuthorization: Bearer {token}\r\n\
                 Content-Type: application/json\r\nContent-Length: 1048576\r\n\r\n{{\"so"
            )
        };
        c.write_all(req.as_bytes()).unwrap();
        held.push(c);
    }
    // 20 bodies at the limit (1 MiB of JSON string), sent whole, at once.
    let big = format!("{{\"source\": \"{}\"}}", "x".repeat(1024 * 1024 - 20));
    let senders: Vec<_> = (0..20)
        .map(|_| {
            let (host, token, big) = (host.clone(), token.clone(), big.clone());
            std::thread::spawn(move || {
                let mut c = TcpStream::connect(&host).unwrap();
                let head = format!(
                    "POST /api/v1/validate HTTP/1.1\r\nHost: {host}\r\nAuthorization: Bearer {token}\r\n\
                     Content-Type: application/json\r\nConnection: close\r\nContent-Length: {}\r\n\r\n",
                    big.len()
                );
                let _ = c.write_all(head.as_bytes());
                let _ = c.write_all(big.as_bytes());
                let (reply, _) = read_until_closed(&mut c, budget(Duration::from_secs(60)));
                status_of(&reply)
            })
        })
        .collect();
    // 8 clients sending scripts that run to the sandbox's limits, one after another: were they
    // compiled on the runtime's threads, health would wait behind them.
    let bombing = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let bombs: Vec<_> = (0..8)
        .map(|k| {
            let (c, bombing) = (s.client.clone(), bombing.clone());
            tokio::spawn(async move {
                let head =
                    "vehicle(\"tunnel-scale-2015\"); controller(\"reference\"); settle(0.5); hold(1.0);\n";
                let kinds = [
                    "sweep(\"seed\", 1..=1000000000);",
                    "let a = []; for i in 0..1000000000 { a.push(i); }",
                    "let s = \"x\"; loop { s += s; }",
                    "let m = #{}; loop { m = #{ a: m, b: m }; }",
                ];
                let mut sent = 0;
                while bombing.load(std::sync::atomic::Ordering::Relaxed) {
                    let source = format!("{head}{}", kinds[(k + sent) % kinds.len()]);
                    let r = c.post_json("/api/v1/validate", &json!({"name": "bomb", "source": source})).await;
                    assert_eq!(r.map(|r| r.status).ok(), Some(422), "a bomb is refused");
                    sent += 1;
                }
                sent
            })
        })
        .collect();
    let (mut worst, mut peak, mut answered) = (Duration::ZERO, 0, 0);
    for _ in 0..20 {
        let at = Instant::now();
        // 180 of the address's 200 places are held: health has the rest.
        let r = s.client.get("/api/v1/health").await;
        let took = at.elapsed();
        peak = peak.max(rss_bytes(s.pid()));
        if let Ok(r) = r
            && r.status == 200
        {
            worst = worst.max(took);
            answered += 1;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    bombing.store(false, std::sync::atomic::Ordering::Relaxed);
    let mut refused = 0;
    for b in bombs {
        refused += b.await.unwrap();
    }
    assert!(refused >= 8, "the bombs were compiling meanwhile: {refused}");
    for t in senders {
        let code = t.join().unwrap();
        // 413: the script is past `limits.script_bytes` (the body is within `body_limit_bytes`).
        assert!([200, 413, 422, 503].contains(&code), "a full body is answered: {code}");
    }
    drop(held);
    eprintln!(
        "resources: rss idle {} MiB, peak {} MiB; slowest health {worst:?}; {refused} bombs refused",
        idle >> 20,
        peak >> 20
    );
    assert_eq!(answered, 20, "every health request answered 200");
    // Measured: 2.6 s at worst (a debug build, the 2-core machine at a load average of 17).
    assert!(worst < budget(Duration::from_secs(5)), "health answered within {worst:?}");
    assert!(peak < RSS_MAX, "peak resident memory {} MiB", peak >> 20);
}

/// The peak resident memory of a process so far, bytes (`VmHWM`).
fn peak_rss_bytes(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kib| kib * 1024)
}

/// Scripts that hoard memory up to the compile ceiling, many at once: they take turns
/// (`limits.compiles`), so the server holds one ceiling at a time, not one per request.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn memory_bombs_sent_at_once_compile_in_turns_and_hold_one_ceiling_at_a_time() {
    const CEILING_MB: u64 = 64;
    const AT_ONCE: usize = 6;
    let dir = fresh_dir("doors_compiles");
    let s = Server::start_in(&dir, &["[limits]", "compile_memory_mb = 64", "compiles = 1"]);
    assert_eq!(s.get("/api/v1/health").await.status, 200);
    let idle = peak_rss_bytes(s.pid());
    let hoard = "vehicle(\"tunnel-scale-2015\"); controller(\"reference\"); settle(0.5); hold(1.0);\n\
                 let s = \"x\"; while s.len() < 30000 { s += s; } s += s.sub_string(0, 30000);\n\
                 for i in 0..3000 { param(\"p\" + i, s); }";
    let bombs: Vec<_> = (0..AT_ONCE)
        .map(|_| {
            let c = s.client.clone();
            tokio::spawn(async move {
                c.post_json("/api/v1/validate", &json!({"name": "hoard", "source": hoard})).await.unwrap()
            })
        })
        .collect();
    for b in bombs {
        let r = b.await.unwrap();
        assert_eq!(r.status, 422, "{}", r.text());
        let text = r.text();
        assert!(text.contains("more than 64 MB of memory") || text.contains("ran longer than"), "{text}");
    }
    let grew = peak_rss_bytes(s.pid()).saturating_sub(idle);
    eprintln!("{AT_ONCE} hoarding scripts at once: the server's peak grew by {} MiB", grew >> 20);
    // One ceiling and the allocator's slack; all at once would be six.
    assert!(grew < 2 * CEILING_MB * 1024 * 1024, "the server's peak grew by {} MiB", grew >> 20);
    assert_eq!(s.get("/api/v1/health").await.status, 200);
}

/// An agent's recording upload in progress (its body stalled part way) ends with 401 when
/// the agent's token is revoked, not when the body timeout comes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_revoked_agents_upload_in_progress_ends_at_once() {
    let dir = fresh_dir("doors_revoke_upload");
    let (s, _) = Server::start_auth_in(&dir, &["[agents]", "embedded_sims = false"]);
    let token = hssv_token(&s.data, &["create", "--role", "agent", "--name", "up-1"]);
    let agent = s.client_with(&token);
    let reg = agent.post_json("/api/v1/agents", &json!({"name": "up-1", "sim_slots": 1})).await.unwrap();
    assert_eq!(reg.status, 201, "{}", reg.text());
    let agent_id = reg.json().unwrap()["agent_id"].as_i64().unwrap();
    let run = run_id(&s.submit("doors-upload", "settle(0.5); hold(1.0);", json!({})).await);
    let claim = json!({"sim": 1, "wait_ms": 20000});
    let got = agent.post_json(&format!("/api/v1/agents/{agent_id}/claim"), &claim).await.unwrap();
    assert_eq!(got.json().unwrap()["runs"][0]["id"], run, "{}", got.text());

    let mut c = TcpStream::connect(addr(&s.url)).unwrap();
    let head = format!(
        "PUT /api/v1/agents/{agent_id}/runs/{run}/recording?file=x.mcap&offset=0 HTTP/1.1\r\nHost: {}\r\n\
         Authorization: Bearer {token}\r\nContent-Type: application/octet-stream\r\nx-hssv-sha256: {}\r\n\
         Content-Length: 1000000\r\n\r\n",
        addr(&s.url),
        "0".repeat(64)
    );
    c.write_all(head.as_bytes()).unwrap();
    c.write_all(&[7u8; 1000]).unwrap();
    let r = s.client.send("DELETE", "/api/v1/tokens/up-1", None).await.unwrap();
    assert_eq!(r.status, 200, "{}", r.text());
    let at = Instant::now();
    let (reply, closed) = read_until_closed(&mut c, budget(Duration::from_secs(8)));
    assert_eq!(status_of(&reply), 401, "{reply}");
    assert!(reply.contains("revoked") && closed, "{reply}");
    assert!(at.elapsed() < budget(Duration::from_secs(1)), "ended {:?} after the revocation", at.elapsed());
}
