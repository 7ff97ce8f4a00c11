//! Remote agents end to end, on SQLite and on PostgreSQL: real `hssv serve` and `hssv agent`
//! processes. A killed agent's runs go to another (each attempt recorded, none flown
//! twice); the protocol refuses what it must (roles, another agent's run, a corrupt or
//! misplaced chunk, a report for a run not held) and keeps a half-uploaded recording as
//! partial; a server restart with agents connected loses nothing; an agent in its own
//! network namespace cut off mid-run (link down) loses its lease; a rig agent flies a rig
//! run against `hssv rig-emulator` and an operator abort reaches it.

use crate::support::rig as rig_support;
use crate::support::server as server_support;

use serde_json::{Value, json};
use server_support::{Server, assert_problem, fresh_dir, hssv_token, messages, run_id, run_ids};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(60);

/// 1.5 s of simulated time, paced to the wall clock when submitted `realtime`.
const SHORT: &str = "settle(0.5); pitch_to(deg(2.0)); hold(1.0);";

/// A running `hssv agent`; killed when dropped.
struct Agent {
    child: Child,
    log: PathBuf,
}

impl Agent {
    /// Starts `hssv agent --server URL ARGS…` with `token` (none for ""), inside the network
    /// namespace `netns` when given.
    fn start(dir: &Path, name: &str, url: &str, token: &str, args: &[&str], netns: Option<&str>) -> Self {
        let log = dir.join(format!("agent-{name}.log"));
        let out = std::fs::File::create(&log).unwrap();
        let exe = env!("CARGO_BIN_EXE_hssv");
        let mut cmd = match netns {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns, exe]);
                c
            }
            None => Command::new(exe),
        };
        let work = dir.join(format!("work-{name}"));
        let child = cmd
            .args(["agent", "--server", url, "--name", name, "--work-dir"])
            .arg(&work)
            .args(args)
            .env("HSSV_TOKEN", token)
            .stdout(Stdio::from(out.try_clone().unwrap()))
            .stderr(Stdio::from(out))
            .spawn()
            .expect("start hssv agent");
        Self { child, log }
    }

    fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Waits for the agent to exit by itself, failing after `within`.
    fn wait_exit(&mut self, within: Duration) -> std::process::ExitStatus {
        server_support::wait_child(&mut self.child, within)
            .unwrap_or_else(|| panic!("the agent did not exit within {within:?}: {}", self.log()))
    }
}

impl Drop for Agent {
    fn drop(&mut self) {
        self.kill9();
    }
}

/// The final status events of a run: exactly one for a run flown once to its end.
fn ends(run: &Value) -> usize {
    messages(run).iter().filter(|m| m.starts_with("done:") || m.starts_with("aborted")).count()
}

async fn wait_all_final(s: &Server, ids: &[i64]) -> Vec<Value> {
    let mut out = Vec::new();
    for id in ids {
        out.push(s.wait_run(*id, WAIT, server_support::is_final).await);
    }
    out
}

/// The wall clock, ms since the epoch (a report's times must lie within the run's lease).
fn now_ms() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_millis() as i64
}

fn sweep(n: usize) -> String {
    let seeds: Vec<String> = (1..=n).map(|i| i.to_string()).collect();
    format!("sweep(\"seed\", [{}]); {SHORT}", seeds.join(", "))
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_a_killed_agents_runs_go_to_another_each_attempt_recorded_none_flown_twice() {
    let dir = fresh_dir("agents_kill9");
    let config = ["[agents]", "embedded_sims = false", "lease_s = 3", "max_attempts = 5"];
    let (s, _) = Server::start_auth_in(&dir, &config);
    let data = dir.join("data");
    let token_a = hssv_token(&data, &["create", "--role", "agent", "--name", "agent-a"]);
    let token_b = hssv_token(&data, &["create", "--role", "agent", "--name", "agent-b"]);
    let sub = s.submit("kill9", &sweep(6), json!({"realtime": true})).await;
    let ids = run_ids(&sub);
    let mut a = Agent::start(&dir, "a", &s.url, &token_a, &["--slots", "1", "--batch", "3"], None);
    // A flies the first point (paced: 1.5 s) and holds two more in its batch.
    s.wait_run(ids[0], WAIT, |v| v["status"] == "running").await;
    let agents = s.get("/api/v1/agents").await.json().unwrap();
    assert_eq!(agents["agents"][0]["holding"], 3, "{agents}");
    a.kill9();
    let _b = Agent::start(&dir, "b", &s.url, &token_b, &["--slots", "2", "--batch", "2"], None);
    let runs = wait_all_final(&s, &ids).await;
    let mut retried = 0;
    for r in &runs {
        assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("pass")), "{r}");
        assert_eq!(ends(r), 1, "flown to its end exactly once: {r}");
        let m = messages(r);
        if m.iter().any(|m| m.starts_with("queued again: agent")) {
            retried += 1;
            assert!(m.iter().any(|m| m.contains("running on agent a (attempt 1)")), "{m:?}");
            assert!(m.iter().any(|m| m.contains("running on agent b (attempt 2)")), "{m:?}");
        }
        assert_eq!(r["artifact"]["complete"], true, "{r}");
    }
    assert_eq!(retried, 3, "the three runs A held went back to the queue once each");
    // The recordings came over in chunks and read back whole.
    let mcap = s.get(&format!("/api/v1/runs/{}/mcap", ids[0])).await;
    assert_eq!(mcap.status, 200);
    assert!(mcap.body.len() > 10_000, "{} bytes", mcap.body.len());
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_protocol_refuses_other_roles_other_agents_and_bad_chunks_and_keeps_a_partial_recording() {
    let dir = fresh_dir("agents_protocol");
    let config = ["[agents]", "embedded_sims = false", "lease_s = 5"];
    let (s, _) = Server::start_auth_in(&dir, &config);
    let data = dir.join("data");
    let a = s.client_with(&hssv_token(&data, &["create", "--role", "agent", "--name", "pa"]));
    let b = s.client_with(&hssv_token(&data, &["create", "--role", "agent", "--name", "pb"]));
    let eng = s.client_with(&hssv_token(&data, &["create", "--role", "engineer", "--name", "pe"]));
    let reg = json!({"name": "by-hand", "sim_slots": 1});

    // Roles: an engineer cannot register or claim; an agent can do nothing else.
    assert_problem(&eng.post_json("/api/v1/agents", &reg).await.unwrap(), 403, "forbidden");
    assert_problem(&a.get("/api/v1/runs").await.unwrap(), 403, "forbidden");
    assert_problem(&a.post_json("/api/v1/runs", &json!({"source": SHORT})).await.unwrap(), 403, "forbidden");
    let r = a.post_json("/api/v1/agents", &json!({"name": "x", "sim_slots": 0})).await.unwrap();
    assert!(assert_problem(&r, 422, "invalid_request")["message"].as_str().unwrap().contains("sim_slots"));
    let ra = a.post_json("/api/v1/agents", &reg).await.unwrap();
    assert_eq!(ra.status, 201, "{}", ra.text());
    let ida = ra.json().unwrap()["agent_id"].as_i64().unwrap();
    let idb = b.post_json("/api/v1/agents", &reg).await.unwrap().json().unwrap()["agent_id"].as_i64().unwrap();
    let claim = json!({"sim": 4, "wait_ms": 0});
    assert_problem(&b.post_json(&format!("/api/v1/agents/{ida}/claim"), &claim).await.unwrap(), 403, "forbidden");
    assert_problem(&eng.post_json(&format!("/api/v1/agents/{ida}/claim"), &claim).await.unwrap(), 403, "forbidden");

    // A waiting claim is woken by the submission (a long poll, not a busy one).
    let waiting = {
        let a = a.clone();
        tokio::spawn(async move {
            let t = Instant::now();
            let r = a.post_json(&format!("/api/v1/agents/{ida}/claim"), &json!({"sim": 4, "wait_ms": 20000})).await;
            (r.unwrap(), t.elapsed())
        })
    };
    // Submitted only once the claim is waiting on the server (not before it arrived).
    s.wait_metric("hssv_agent_claims_waiting", WAIT, |n| n >= 1.0).await;
    let run = run_id(&s.submit("by-hand", SHORT, json!({})).await);
    let (got, took) = waiting.await.unwrap();
    let got = got.json().unwrap();
    assert_eq!(got["runs"][0]["id"], run, "{got}");
    let limit = crate::support::budget(Duration::from_secs(10));
    assert!(took < limit, "the claim answered when work came ({took:?}, budget {limit:?})");
    // Two agents never hold the same run.
    let none = b.post_json(&format!("/api/v1/agents/{idb}/claim"), &claim).await.unwrap().json().unwrap();
    assert_eq!(none["runs"], json!([]), "{none}");

    // Chunks: checksummed, at the offset the server has, only for the holder.
    use sha2::Digest;
    let hex = |b: &[u8]| server::agents::hex(&sha2::Sha256::digest(b));
    let chunk = vec![7u8; 1000];
    let up = format!("/api/v1/agents/{ida}/runs/{run}/recording?file=by-hand.mcap&offset=");
    let put = |c: &server::client::Client, path: String, body: Vec<u8>, sha: String| {
        let c = c.clone();
        async move {
            c.send_with("PUT", &path, &[("x-hssv-sha256", &sha)], Some(("application/octet-stream", body)))
                .await
                .unwrap()
        }
    };
    let bad = put(&a, format!("{up}0"), chunk.clone(), hex(b"something else")).await;
    assert!(assert_problem(&bad, 422, "corrupt_chunk")["message"].as_str().unwrap().contains("SHA-256"));
    let ok = put(&a, format!("{up}0"), chunk.clone(), hex(&chunk)).await;
    assert_eq!((ok.status, ok.json().unwrap()["bytes"].as_u64()), (200, Some(1000)), "{}", ok.text());
    let gap = put(&a, format!("{up}5000"), chunk.clone(), hex(&chunk)).await;
    assert!(assert_problem(&gap, 409, "upload_offset")["message"].as_str().unwrap().contains("resume from 1000"));
    let other = put(&b, format!("/api/v1/agents/{idb}/runs/{run}/recording?file=x.mcap&offset=0"), chunk.clone(), hex(&chunk)).await;
    assert_problem(&other, 409, "not_held");
    let state = a.get(&format!("/api/v1/agents/{ida}/runs/{run}/recording")).await.unwrap().json().unwrap();
    assert_eq!(state["bytes"], 1000, "{state}");

    // The report says 3000 bytes; 1000 arrived: stored, the recording kept as partial.
    let report = |id: i64, status: &str| {
        json!({"reports": [{
            "id": id, "status": status, "verdict": "pass", "error": null, "vehicle": null, "controller": null,
            "controller_hash": null, "seed": 1, "steps_json": null,
            "metrics": [{"name": "overshoot_pct", "value": 1.5}, {"name": "nan", "value": null}],
            "checks": [], "events": [{"at": now_ms(), "t_s": 0.5, "kind": "loop", "message": "gust on", "level": "info"}],
            "recording": {"file": "by-hand.mcap", "bytes": 3000, "sha256": "00"}, "finished_at": now_ms(),
        }]})
    };
    let bad_status = a.post_json(&format!("/api/v1/agents/{ida}/report"), &report(run, "running")).await.unwrap();
    assert_eq!(bad_status.json().unwrap()["refused"][0]["id"], run);
    let r = a.post_json(&format!("/api/v1/agents/{ida}/report"), &report(run, "done")).await.unwrap().json().unwrap();
    assert_eq!(r["accepted"], json!([run]), "{r}");
    let again = b.post_json(&format!("/api/v1/agents/{idb}/report"), &report(run, "done")).await.unwrap().json().unwrap();
    assert!(again["refused"][0]["reason"].as_str().unwrap().contains("not held"), "{again}");
    // Its "pass" with no checks judged nothing: the server stores it inconclusive.
    let stored = s.get(&format!("/api/v1/runs/{run}")).await.json().unwrap();
    assert_eq!((stored["status"].as_str(), stored["verdict"].as_str()), (Some("done"), Some("inconclusive")), "{stored}");
    assert_eq!(stored["artifact"]["complete"], false, "{stored}");
    assert!(messages(&stored).iter().any(|m| m.contains("partial: 1000 of 3000 bytes")), "{stored}");
    assert!(messages(&stored).iter().any(|m| m == "running on agent by-hand (attempt 1)"), "{stored}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_a_server_restart_with_agents_connected_loses_nothing_and_an_idle_agent_exits() {
    let dir = fresh_dir("agents_restart");
    let config = ["[agents]", "embedded_sims = false", "lease_s = 20"];
    let (mut s, _) = Server::start_bound(&dir, &config, "127.0.0.1:0", false);
    let bind = s.url.trim_start_matches("http://").to_string();
    let sub = s.submit("restart", &sweep(4), json!({"realtime": true})).await;
    let ids = run_ids(&sub);
    let mut a = Agent::start(&dir, "r", &s.url, "", &["--slots", "2", "--batch", "2", "--exit-when-idle", "2"], None);
    s.wait_run(ids[0], WAIT, |v| v["status"] == "running").await;
    let status = s.terminate(Duration::from_secs(30));
    assert!(status.success(), "{status:?}: {}", s.stderr());
    drop(s);
    let (s, _) = Server::start_bound(&dir, &config, &bind, false);
    let runs = wait_all_final(&s, &ids).await;
    for r in &runs {
        assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("pass")), "{r}");
        assert_eq!(ends(r), 1, "{r}");
        assert!(!messages(r).iter().any(|m| m.starts_with("queued again")), "nothing was flown twice: {r}");
    }
    // No more work: the agent exits by itself (a batch scheduler gets its node back).
    let status = a.wait_exit(Duration::from_secs(30));
    assert!(status.success(), "{status:?}: {}", a.log());
    assert!(a.log().contains("no work for 2.0 s: exiting"), "{}", a.log());
}
}

/// A network namespace with a veth pair to the host, made (and removed) by the test.
struct Netns {
    name: String,
    host_if: String,
    pub host_ip: String,
}

impl Netns {
    /// `None` when this machine cannot make one (not root, no `ip`): the test says so.
    fn make(tag: &str, subnet: u8) -> Option<Self> {
        let pid = std::process::id();
        let name = format!("lab{pid}{tag}");
        let host_if = format!("lab{}{tag}h", pid % 100_000);
        let ns_if = format!("lab{}{tag}n", pid % 100_000);
        let net = format!("10.213.{subnet}");
        let ip = |args: &[&str]| Command::new("ip").args(args).status().is_ok_and(|s| s.success());
        if !ip(&["netns", "add", &name]) {
            return None;
        }
        let me = Self { name: name.clone(), host_if: host_if.clone(), host_ip: format!("{net}.1") };
        let ok = ip(&["link", "add", &host_if, "type", "veth", "peer", "name", &ns_if])
            && ip(&["link", "set", &ns_if, "netns", &name])
            && ip(&["addr", "add", &format!("{net}.1/24"), "dev", &host_if])
            && ip(&["link", "set", &host_if, "up"])
            && ip(&["netns", "exec", &name, "ip", "addr", "add", &format!("{net}.2/24"), "dev", &ns_if])
            && ip(&["netns", "exec", &name, "ip", "link", "set", &ns_if, "up"])
            && ip(&["netns", "exec", &name, "ip", "link", "set", "lo", "up"]);
        assert!(ok, "could not set up the network namespace {name}");
        Some(me)
    }

    /// Cuts the link (as a pulled cable would).
    fn cut(&self) {
        let s = Command::new("ip").args(["link", "set", &self.host_if, "down"]).status().unwrap();
        assert!(s.success());
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        let _ = Command::new("ip").args(["link", "del", &self.host_if]).status();
        let _ = Command::new("ip").args(["netns", "del", &self.name]).status();
    }
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_an_agent_cut_off_in_its_network_namespace_loses_its_lease_and_the_run_is_flown_again() {
    let pg = matches!(server_support::db(), server_support::Db::Postgres(_));
    let Some(ns) = Netns::make(if pg { "p" } else { "s" }, if pg { 2 } else { 1 }) else {
        assert!(std::env::var("CI").map_or(true, |c| c != "true"), "CI runs as root with ip netns");
        crate::support::skipped("agents netns", "cannot make a network namespace here (needs root and iproute2)");
        return;
    };
    let dir = fresh_dir("agents_netns");
    // A 4 s lease: short enough for the test, long enough that a loaded machine's late
    // heartbeat does not lose the near agent's lease too.
    let config = ["[agents]", "embedded_sims = false", "lease_s = 4"];
    // Every address of this host, so the far agent reaches it over the veth and this side
    // over loopback even when the veth is down.
    let (s, _) = Server::start_bound(&dir, &config, "0.0.0.0:0", true);
    let far_url = s.url.replace("0.0.0.0", &ns.host_ip);
    let data = dir.join("data");
    let remote = hssv_token(&data, &["create", "--role", "agent", "--name", "remote"]);
    let local = hssv_token(&data, &["create", "--role", "agent", "--name", "local-agent"]);
    let run = run_id(&s.submit("netns", "settle(0.5); pitch_to(deg(2.0)); hold(5.0);", json!({"realtime": true})).await);
    let _far = Agent::start(&dir, "far", &far_url, &remote, &["--slots", "1", "--batch", "1"], Some(&ns.name));
    let v = s.wait_run(run, WAIT, |v| v["status"] == "running").await;
    assert!(messages(&v).iter().any(|m| m.contains("running on agent far")), "{v}");
    ns.cut();
    // The lease lapses; the run goes back and an agent on this side flies it.
    let near_url = s.url.replace("0.0.0.0", "127.0.0.1");
    let _near = Agent::start(&dir, "near", &near_url, &local, &["--slots", "1"], None);
    let r = s.wait_run(run, WAIT, |v| v["status"] == "done").await;
    assert_eq!(r["verdict"], "pass", "{r}");
    let m = messages(&r);
    assert!(m.iter().any(|m| m.starts_with("queued again: agent") && m.contains("attempt 1 of 3")), "{m:?}");
    assert!(m.iter().any(|m| m.contains("running on agent near (attempt 2)")), "{m:?}");
    assert_eq!(ends(&r), 1, "{r}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_a_rig_agent_flies_a_rig_run_and_an_operator_abort_reaches_it() {
    let emu = rig_support::emulator(&[]);
    let dir = fresh_dir("agents_rig");
    let mut config = emu.server_config();
    config.extend(["[agents]".to_string(), "remote_rig = true".into(), "embedded_sims = false".into()]);
    let refs: Vec<&str> = config.iter().map(String::as_str).collect();
    let (s, _) = Server::start_auth_in(&dir, &refs);
    let data = dir.join("data");
    let token = hssv_token(&data, &["create", "--role", "agent", "--name", "rig-agent"]);
    // The agent's rig file: the same rig, its `[rig]` sections at the top level.
    let rig_toml: Vec<String> = emu.server_config().iter().map(|l| l.replace("[rig.", "[")).collect();
    let rig_file = dir.join("tunnel-1.toml");
    std::fs::write(&rig_file, rig_toml.join("\n")).unwrap();
    // A rig whose limits disagree with the server's is refused, naming the field.
    let odd = dir.join("odd.toml");
    std::fs::write(&odd, rig_toml.join("\n").replace("watchdog_ms = ", "watchdog_ms = 1")).unwrap();
    let mut refused = Agent::start(&dir, "odd", &s.url, &token, &["--rig", odd.to_str().unwrap()], None);
    let st = refused.wait_exit(Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{}", refused.log());
    assert!(refused.log().contains("disagrees with the server's [rig] limits") && refused.log().contains("watchdog_ms"), "{}", refused.log());

    let _agent = Agent::start(&dir, "rig", &s.url, &token, &["--rig", rig_file.to_str().unwrap()], None);
    let long = r#"backend("rig"); record_rate(200.0); settle(0.5); gust_on(0.5, deg(1.0)); hold(0.5);
pitch_to(deg(2.0)); hold(7.0);"#;
    let run = run_id(&s.submit("rig-remote", long, json!({})).await);
    s.wait_run(run, WAIT, |v| v["status"] == "running").await;
    emu.wait_line(Duration::from_secs(20), |l| l.starts_with("servo ") && l.contains("neutral=0"));
    // The live view shows the agent's run like a local one.
    let mut live = s.client.live(&format!("run={run}&rate_hz=20")).await.unwrap();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    let (mut frames, mut timing) = (0, None);
    while frames < 3 || timing.is_none() {
        match live.next_before(deadline).await.unwrap() {
            Some(v) if v["type"] == "telemetry" => {
                assert_eq!(v["run"], run);
                assert!(v["theta_deg"].is_number(), "{v}");
                frames += 1;
            }
            Some(v) if v["type"] == "loop_timing" => timing = Some(v),
            Some(_) => {}
            None => panic!("no telemetry and loop timing of the agent's run on /api/v1/live ({frames} frames)"),
        }
    }
    // The agent's loop timing reaches viewers with the server's rig limits to read it by.
    let limits = &timing.unwrap()["limits"];
    assert_eq!(limits["source"], "rig", "{limits}");
    assert_eq!(limits["max_late_us"], rig_support::TEST_WATCHDOG_MS as f64 * 1e3, "{limits}");
    live.close().await;
    let before = emu.lines().len();
    let t = Instant::now();
    let r = s.post(&format!("/api/v1/runs/{run}/cancel"), &json!({})).await;
    assert_eq!(r.status, 202, "{}", r.text());
    emu.wait_line(Duration::from_secs(10), |l| l.starts_with("servo ") && l.contains("neutral=1"));
    let took = t.elapsed();
    eprintln!("operator abort → neutral on the rig via the agent: {took:?} ({} emulator lines before)", before);
    let a = s.wait_run(run, WAIT, |v| v["status"] == "aborted").await;
    assert_eq!(a["verdict"], "aborted", "{a}");
    assert!(a["abort_reason"].as_str().is_some_and(|r| r.starts_with("operator abort")), "{a}");
    assert!(messages(&a).iter().any(|m| m.contains("running on agent rig")), "{a}");
    emu.wait_safe();
    assert!(a["artifact"]["file"].as_str().is_some_and(|f| f.ends_with(".mcap")), "{a}");
}
}
