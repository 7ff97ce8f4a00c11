//! What the server stores from agents is judged again, on SQLite and on PostgreSQL: a real
//! `hssv serve`, a real `hssv agent` for the honest reports, and reports forged by hand with
//! an agent token. A verdict or status outside the closed lists, a check that is not the
//! plan's or says better than its measured value, a pass without the plan's checks, a time
//! outside the lease, a duplicate metric and an upload that is not an MCAP recording are
//! refused or overruled; an agent can make a run fail, never pass.

use crate::controller_lifecycle::promotion_suite;
use crate::support::server as server_support;

use serde_json::{Value, json};
use server_support::{Server, assert_problem, fresh_dir, hssv_token, idle_agent, messages, run_ids};
use std::process::{Command, Stdio};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

const WAIT: Duration = Duration::from_secs(120);

/// A short maneuver with one expectation its honest run meets.
const SCRIPT: &str = r#"settle(0.5); pitch_to(deg(2.0)); hold(1.0); expect("overshoot_pct_max", "<", 50.0);"#;

/// The per-step metrics of an honest run of [`SCRIPT`]'s one step: no wrong-way move, 1% error.
const HONEST_STEPS: &str = r#"[{"index": 0, "t0": 0.5, "end_s": 1.5, "rise_time_s": 0.3, "overshoot_pct": 5.0,
    "wrong_way_pct": 0.0, "settling_time_s": 0.6, "steady_state_error_deg": 0.02, "steady_state_error_pct": 1.0,
    "settled": true, "band_deg": 0.1}]"#;

/// The metrics of an honest run, the envelope's among them.
fn honest_metrics() -> Value {
    json!([
        {"name": "overshoot_pct_max", "value": 5.0},
        {"name": "pitch_excursion_max_deg", "value": 2.1},
        {"name": "pitch_rate_max_deg_s", "value": 12.0},
        {"name": "saturation_fraction", "value": 0.0},
    ])
}

fn now_ms() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_millis() as i64
}

fn sweep(n: usize) -> String {
    let seeds: Vec<String> = (1..=n).map(|i| i.to_string()).collect();
    format!("sweep(\"seed\", [{}]); {SCRIPT}", seeds.join(", "))
}

/// Flies the runs `ids` with a real `hssv agent` (exiting once idle); their final states and
/// the agent's log.
async fn fly_by_agent(s: &Server, dir: &std::path::Path, token: &str, ids: &[i64]) -> (Vec<Value>, String) {
    let log = std::fs::File::create(dir.join("agent.log")).unwrap();
    let mut agent = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["agent", "--server", &s.url, "--name", "honest", "--exit-when-idle", "2", "--work-dir"])
        .arg(dir.join("work"))
        .env("HSSV_TOKEN", token)
        .stdout(Stdio::from(log.try_clone().unwrap()))
        .stderr(Stdio::from(log))
        .spawn()
        .unwrap();
    let mut flown = Vec::new();
    for id in ids {
        flown.push(s.wait_final(*id, WAIT).await);
    }
    let _ = server_support::wait_child(&mut agent, WAIT);
    let _ = agent.kill();
    let _ = agent.wait();
    (flown, std::fs::read_to_string(dir.join("agent.log")).unwrap_or_default())
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_campaign_flown_by_agents_has_its_statistics_and_campaign_checks_judged() {
    let dir = fresh_dir("verdicts_server_campaign");
    let config = ["[agents]", "embedded_sims = false", "lease_s = 30"];
    let (s, _) = Server::start_auth_in(&dir, &config);
    let token = hssv_token(&dir.join("data"), &["create", "--role", "agent", "--name", "flier"]);
    // Every run passes its own check; the campaign check (no overshoot at all) fails. The
    // checks that compare points see each stored run's point and swept value: a seed moves no
    // predicted figure.
    let source = format!(
        "{} expect_campaign(\"overshoot_pct_max\", \"max\", \"<\", 0.0001); \
         expect_vs_point(\"each\", \"predicted_sensitivity_peak\", \"<=\", 0); \
         expect_trend(\"predicted_inner_phase_margin_deg\", \"non_decreasing\", \"seed\");",
        sweep(3)
    );
    let sub = s.submit("campaign", &source, json!({})).await;
    let campaign = sub["campaign"]["id"].as_i64().unwrap();
    let (flown, log) = fly_by_agent(&s, &dir, &token, &run_ids(&sub)).await;
    assert!(flown.iter().all(|r| r["verdict"] == "pass"), "{flown:?}\n{log}");
    let stats = s.get(&format!("/api/v1/campaigns/{campaign}/stats")).await.json().unwrap();
    assert_eq!(stats["complete"], true, "{stats}");
    let judged = &stats["stats"]["judged"];
    assert_eq!(judged.as_array().map(Vec::len), Some(3), "the campaign checks were judged: {stats}");
    assert_eq!(judged[0]["verdict"], "fail", "{stats}");
    assert_eq!((judged[1]["verdict"].as_str(), judged[2]["verdict"].as_str()), (Some("pass"), Some("pass")), "{stats}");
    assert!(judged[2]["message"].as_str().is_some_and(|m| m.contains("at seed=3")), "{stats}");
    let c = s.get(&format!("/api/v1/campaigns/{campaign}")).await.json().unwrap();
    assert_eq!((c["finished"].as_i64(), c["verdict"].as_str()), (Some(3), Some("fail")), "the campaign check decides: {c}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forged_agent_reports_are_refused_or_overruled_and_an_honest_agent_still_passes() {
    let dir = fresh_dir("verdicts_server_forged");
    let config = ["[agents]", "embedded_sims = false", "lease_s = 30"];
    let (s, _) = Server::start_auth_in(&dir, &config);
    let data = dir.join("data");
    let token = hssv_token(&data, &["create", "--role", "agent", "--name", "forger"]);
    let a = s.client_with(&token);

    // The honest path: a real agent flies two points; the server's judgement agrees with it,
    // the recordings are complete, the checks keep their bound and margin as fields.
    let honest = run_ids(&s.submit("honest", &sweep(2), json!({})).await);
    let (flown, agent_log) = fly_by_agent(&s, &dir, &token, &honest).await;
    for r in &flown {
        assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("pass")), "{r}\n{agent_log}");
        assert_eq!(r["artifact"]["complete"], true, "{r}");
        let c = &r["checks"][0];
        assert_eq!(c["limit"], json!({"op": "<", "value": 50.0, "unit": "%", "tolerance": null, "tolerance_unit": null}), "{c}");
        let margin = c["margin"].as_f64().unwrap();
        assert!((margin - (50.0 - c["measured"].as_f64().unwrap())).abs() < 1e-9, "{c}");
        assert_eq!(c["step"]["index"], 0, "{c}");
    }
    let check = flown[0]["checks"][0].clone();
    let mcap = s.get(flown[0]["artifact"]["url"].as_str().unwrap()).await.body;
    assert!(mcap.len() > 1000, "{} bytes", mcap.len());

    // By hand, with the agent token: one registered agent holding every point of a sweep.
    let reg = a.post_json("/api/v1/agents", &json!({"name": "by-hand", "sim_slots": 1})).await.unwrap();
    let agent_id = reg.json().unwrap()["agent_id"].as_i64().unwrap();
    let runs = run_ids(&s.submit("forged", &sweep(9), json!({})).await);
    let claim = a
        .post_json(&format!("/api/v1/agents/{agent_id}/claim"), &json!({"sim": 9, "wait_ms": 0}))
        .await
        .unwrap()
        .json()
        .unwrap();
    assert_eq!(claim["runs"].as_array().unwrap().len(), 9, "{claim}");
    let honest_check = |measured: f64, verdict: &str| {
        let mut c = check.clone();
        c["measured"] = json!(measured);
        c["verdict"] = json!(verdict);
        c["margin"] = json!(50.0 - measured);
        c
    };
    let report = |id: i64, verdict: &str, checks: Value| {
        json!({
            "id": id, "status": "done", "verdict": verdict, "error": null, "vehicle": null, "controller": null,
            "controller_hash": null, "seed": 1, "steps_json": HONEST_STEPS,
            "metrics": honest_metrics(),
            "checks": checks, "events": [{"at": now_ms(), "t_s": 0.5, "kind": "loop", "message": "step", "level": "info"}],
            "recording": null, "finished_at": now_ms(),
        })
    };
    let send = |body: Value| {
        let a = a.clone();
        async move { a.post_json(&format!("/api/v1/agents/{agent_id}/report"), &json!({"reports": [body]})).await.unwrap() }
    };
    let refused = |r: &server::client::Reply| -> String {
        let v = r.json().unwrap();
        assert_eq!(v["accepted"], json!([]), "{v}");
        v["refused"][0]["reason"].as_str().unwrap().to_string()
    };

    // A verdict or a status outside the closed lists: the whole body is refused, naming it.
    let r = send(report(runs[0], "super", json!([honest_check(5.0, "pass")]))).await;
    assert!(assert_problem(&r, 422, "invalid_request")["message"].as_str().unwrap().contains("super"), "{}", r.text());
    let mut flying = report(runs[0], "pass", json!([honest_check(5.0, "pass")]));
    flying["status"] = json!("flying");
    assert!(assert_problem(&send(flying).await, 422, "invalid_request")["message"].as_str().unwrap().contains("flying"));

    // A pass whose own check failed (measured 55 against < 50) is stored as fail, with why.
    let r = send(report(runs[0], "pass", json!([honest_check(55.0, "fail")]))).await.json().unwrap();
    assert_eq!(r["accepted"], json!([runs[0]]), "{r}");
    let stored = s.get(&format!("/api/v1/runs/{}", runs[0])).await.json().unwrap();
    assert_eq!((stored["status"].as_str(), stored["verdict"].as_str()), (Some("done"), Some("fail")), "{stored}");
    assert!(messages(&stored).iter().any(|m| m.contains("reported verdict pass; the server judged fail")), "{stored}");

    // A check that says pass for a value outside the plan's bound.
    let why = refused(&send(report(runs[1], "pass", json!([honest_check(55.0, "pass")]))).await);
    assert!(why.contains("says pass but measured 55") && why.contains("is fail"), "{why}");
    // A pass with no checks and no metrics, for a plan with an expectation.
    let mut bare = report(runs[1], "pass", json!([]));
    bare["metrics"] = json!([]);
    let why = refused(&send(bare).await);
    assert!(why.contains("1 expectation(s)") && why.contains("0 check(s)"), "{why}");
    // A check that is not the plan's (another bound).
    let mut other = honest_check(5.0, "pass");
    other["bound"] = json!("< 1000");
    let why = refused(&send(report(runs[1], "pass", json!([other]))).await);
    assert!(why.contains("checks[0]") && why.contains("< 1000"), "{why}");
    // A check the plan does not hold, passing with nothing to show.
    let extra = json!({"name": "all good", "kind": "run", "verdict": "pass", "measured": null, "bound": "",
        "first_failure_s": null, "at": null, "message": "trust me"});
    let why = refused(&send(report(runs[1], "pass", json!([honest_check(5.0, "pass"), extra]))).await);
    assert!(why.contains("'all good'") && why.contains("no measured value inside a bound"), "{why}");
    // finished_at of 2^62 ms, and an event an hour before the lease.
    let mut late = report(runs[1], "pass", json!([honest_check(5.0, "pass")]));
    late["finished_at"] = json!(1i64 << 62);
    let why = refused(&send(late).await);
    assert!(why.contains("finished_at is 4611686018427387904") && why.contains("outside the run's lease"), "{why}");
    let mut early = report(runs[1], "pass", json!([honest_check(5.0, "pass")]));
    early["events"][0]["at"] = json!(now_ms() - 3_600_000);
    assert!(refused(&send(early).await).contains("events[0].at"));
    // Duplicate metric names, and a number past every bound.
    let mut dup = report(runs[1], "pass", json!([honest_check(5.0, "pass")]));
    dup["metrics"] = json!([{"name": "overshoot_pct_max", "value": 5.0}, {"name": "overshoot_pct_max", "value": 1.0}]);
    let why = refused(&send(dup).await);
    assert!(why.contains("metric 'overshoot_pct_max' is reported twice"), "{why}");
    let huge = refused(&send(report(runs[1], "pass", json!([honest_check(1e300, "fail")]))).await);
    assert!(huge.contains("checks[0].measured") && huge.contains("finite and within"), "{huge}");
    // Refused reports left the run as it was: still running, held by the agent.
    let still = s.get(&format!("/api/v1/runs/{}", runs[1])).await.json().unwrap();
    assert_eq!(still["status"], "running", "{still}");

    // An honest report by hand is accepted (the forgeries above were refused for what they
    // said, not for being typed by hand), but with no recording the server measured again
    // its pass is only inconclusive.
    let r = send(report(runs[1], "pass", json!([honest_check(5.0, "pass")]))).await.json().unwrap();
    assert_eq!(r["accepted"], json!([runs[1]]), "{r}");
    let stored = s.get(&format!("/api/v1/runs/{}", runs[1])).await.json().unwrap();
    assert_eq!(stored["verdict"], "inconclusive", "no recording to re-measure: {stored}");
    assert_eq!(stored["checks"][0]["limit"]["value"], 50.0, "the plan's bound is the evidence: {stored}");

    // An upload is a recording only if it is one: 3,100 bytes of text with the right
    // SHA-256 are discarded with a warning; a real MCAP file is kept complete.
    use sha2::Digest;
    let hex = |b: &[u8]| server::agents::hex(&sha2::Sha256::digest(b));
    let upload = |run: i64, body: Vec<u8>| {
        let a = a.clone();
        async move {
            let path = format!("/api/v1/agents/{agent_id}/runs/{run}/recording?file=upload.mcap&offset=0");
            let sha = hex(&body);
            let r = a.send_with("PUT", &path, &[("x-hssv-sha256", &sha)], Some(("application/octet-stream", body))).await.unwrap();
            assert_eq!(r.status, 200, "{}", r.text());
            sha
        }
    };
    let text = "not a recording, only text. ".repeat(111).into_bytes()[..3100].to_vec();
    let sha = upload(runs[2], text).await;
    let mut fake = report(runs[2], "pass", json!([honest_check(5.0, "pass")]));
    fake["recording"] = json!({"file": "upload.mcap", "bytes": 3100, "sha256": sha});
    assert_eq!(send(fake).await.json().unwrap()["accepted"], json!([runs[2]]));
    let stored = s.get(&format!("/api/v1/runs/{}", runs[2])).await.json().unwrap();
    assert!(stored["artifact"].is_null(), "{stored}");
    assert!(
        messages(&stored).iter().any(|m| m.contains("discarded") && m.contains("does not start with the MCAP magic")),
        "{stored}"
    );
    let recording = s.get(&format!("/api/v1/runs/{}/mcap", runs[2])).await;
    assert_eq!(recording.status, 404, "nothing is served as its recording: {}", recording.text());
    // Cut short by one byte: the magic at the end is missing.
    let cut = mcap[..mcap.len() - 1].to_vec();
    let sha = upload(runs[3], cut.clone()).await;
    let mut short = report(runs[3], "pass", json!([honest_check(5.0, "pass")]));
    short["recording"] = json!({"file": "upload.mcap", "bytes": cut.len(), "sha256": sha});
    assert_eq!(send(short).await.json().unwrap()["accepted"], json!([runs[3]]));
    let stored = s.get(&format!("/api/v1/runs/{}", runs[3])).await.json().unwrap();
    assert!(stored["artifact"].is_null() && messages(&stored).iter().any(|m| m.contains("end with the MCAP magic")), "{stored}");
    let sha = upload(runs[4], mcap.clone()).await;
    let mut real = report(runs[4], "pass", json!([honest_check(5.0, "pass")]));
    real["recording"] = json!({"file": "upload.mcap", "bytes": mcap.len(), "sha256": sha});
    assert_eq!(send(real).await.json().unwrap()["accepted"], json!([runs[4]]));
    let stored = s.get(&format!("/api/v1/runs/{}", runs[4])).await.json().unwrap();
    assert_eq!(stored["artifact"]["complete"], true, "{stored}");
    // It is a recording, but of another run: what it measures cannot vouch for this report.
    assert_eq!(stored["verdict"], "error", "{stored}");
    let c = stored["checks"].as_array().unwrap().iter().find(|c| c["name"] == "recording agrees with the report").unwrap();
    assert!(c["message"].as_str().unwrap().contains("not of this run"), "{c}");

    // An envelope bound looser than the plan's vehicle allows (1000° against the preset's
    // 30°): the check is judged again against the server's bound and the run fails.
    let loose = json!({"name": "envelope pitch_deg <= 1000 deg", "kind": "envelope", "verdict": "pass",
        "measured": 100.0, "bound": "<= 1000 deg", "first_failure_s": null, "at": null, "message": "100 deg",
        "limit": {"op": "<=", "value": 1000.0, "unit": "deg", "tolerance": null, "tolerance_unit": null},
        "margin": 900.0, "step": null});
    let r = send(report(runs[6], "pass", json!([honest_check(5.0, "pass"), loose]))).await.json().unwrap();
    assert_eq!(r["accepted"], json!([runs[6]]), "{r}");
    let stored = s.get(&format!("/api/v1/runs/{}", runs[6])).await.json().unwrap();
    assert_eq!(stored["verdict"], "fail", "{stored}");
    let env = stored["checks"].as_array().unwrap().iter().find(|c| c["kind"] == "envelope").unwrap();
    assert_eq!((env["name"].as_str(), env["verdict"].as_str()), (Some("envelope pitch_deg <= 30 deg"), Some("fail")), "{env}");
    assert_eq!((env["limit"]["value"].as_f64(), env["margin"].as_f64()), (Some(30.0), Some(-70.0)), "{env}");
    assert!(env["message"].as_str().unwrap().contains("bound from the vehicle file"), "{env}");

    // A run that did not fly to its end is at best aborted, whatever the agent says.
    let mut stopped = report(runs[5], "pass", json!([]));
    stopped["status"] = json!("aborted");
    assert_eq!(send(stopped).await.json().unwrap()["accepted"], json!([runs[5]]));
    let stored = s.get(&format!("/api/v1/runs/{}", runs[5])).await.json().unwrap();
    assert_eq!((stored["status"].as_str(), stored["verdict"].as_str()), (Some("aborted"), Some("aborted")), "{stored}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_retired_or_draft_controller_never_flies_on_the_rig_override_or_not() {
    let emu = crate::support::rig::emulator(&[]);
    let dir = fresh_dir("verdicts_server_retired");
    let lines = emu.server_config();
    let refs: Vec<&str> = lines.iter().map(String::as_str).collect();
    let s = Server::start_in(&dir, &refs);
    let mut file: Value = serde_json::from_str(
        &std::fs::read_to_string(server_support::root().join("runner/model/presets/controllers/reference.json")).unwrap(),
    )
    .unwrap();
    file["name"] = json!("retiree");
    file["outer_kp"] = json!(1.9);
    let up = s.post("/api/v1/controllers", &file).await;
    assert_eq!(up.status, 201, "{}", up.text());
    let script = r#"vehicle("tunnel-scale-2015"); controller("retiree@1"); backend("rig"); record_rate(100.0);
settle(0.5); pitch_to(deg(1.0)); hold(1.0);"#;
    let with_override = json!({"name": "override", "source": script, "controller_override_reason": "bench check"});

    // A draft: the override stands in for an approval only, not for a verification.
    let p = assert_problem(&s.post("/api/v1/runs", &with_override).await, 422, "controller_not_approved");
    let msg = p["message"].as_str().unwrap();
    assert!(msg.contains("is draft") && msg.contains("an override flies only a verified version"), "{p}");

    // Retired: never on the rig, override or not.
    let r = s.post("/api/v1/controllers/retiree@1/retire", &json!({})).await;
    assert_eq!(r.status, 200, "{}", r.text());
    let p = assert_problem(&s.post("/api/v1/runs", &with_override).await, 422, "controller_not_approved");
    let msg = p["message"].as_str().unwrap();
    assert!(msg.contains("is retired") && msg.contains("never flies on the rig, override or not"), "{p}");
    let p = assert_problem(&s.post("/api/v1/runs", &json!({"name": "plain", "source": script})).await, 422, "controller_not_approved");
    assert!(!p["message"].as_str().unwrap().contains("may override"), "no override is offered: {p}");
    let runs = s.get("/api/v1/runs").await.json().unwrap();
    assert_eq!(runs["total"], 0, "nothing was queued: {runs}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rig_run_queued_before_its_controller_was_retired_is_refused_when_it_starts() {
    let emu = crate::support::rig::emulator(&[]);
    let script = r#"vehicle("tunnel-scale-2015"); controller("reference"); backend("rig"); record_rate(100.0);
settle(0.5); pitch_to(deg(1.0)); hold(2.0);"#;

    // The server's own workers: a rig run waits behind another (one rig run at a time); the
    // controller is retired while it waits; when its turn comes the gate refuses it.
    let dir = fresh_dir("verdicts_server_retired_at_start");
    let lines = emu.server_config();
    let refs: Vec<&str> = lines.iter().map(String::as_str).collect();
    let s = Server::start_in(&dir, &refs);
    let first = server_support::run_id(&s.submit("first", script, json!({})).await);
    let waiting = server_support::run_id(&s.submit("waiting", script, json!({})).await);
    s.wait_run(first, WAIT, |v| v["status"] == "running").await;
    let r = s.post("/api/v1/controllers/reference/retire", &json!({})).await;
    assert_eq!(r.status, 200, "{}", r.text());
    let w = s.wait_final(waiting, WAIT).await;
    assert_eq!((w["status"].as_str(), w["verdict"].as_str()), (Some("done"), Some("error")), "{w}");
    assert!(w["error"].as_str().is_some_and(|e| e.contains("the rig gate refused") && e.contains("is retired")), "{w}");
    assert!(w["artifact"].is_null() && w["metrics"].as_object().is_none_or(|m| m.is_empty()), "never flown: {w}");
    drop(s);

    // A rig agent's claim: the run queued while the controller was approved is not handed to
    // the agent once it is retired; it ends `error` with the gate's reason.
    let dir = fresh_dir("verdicts_server_retired_at_claim");
    let mut config = emu.server_config();
    config.extend(["[agents]".to_string(), "remote_rig = true".into(), "embedded_sims = false".into()]);
    let refs: Vec<&str> = config.iter().map(String::as_str).collect();
    let (s, _) = Server::start_auth_in(&dir, &refs);
    let token = hssv_token(&dir.join("data"), &["create", "--role", "agent", "--name", "rig-agent"]);
    let a = s.client_with(&token);
    let limits = serde_json::to_value(emu.rig().limits).unwrap();
    let reg = a
        .post_json("/api/v1/agents", &json!({"name": "by-hand", "sim_slots": 0, "rig": {"name": "tunnel-1", "limits": limits}}))
        .await
        .unwrap();
    assert_eq!(reg.status, 201, "{}", reg.text());
    let agent_id = reg.json().unwrap()["agent_id"].as_i64().unwrap();
    let queued = server_support::run_id(&s.submit("queued", script, json!({})).await);
    let before = emu.lines().len();
    let r = s.post("/api/v1/controllers/reference/retire", &json!({})).await;
    assert_eq!(r.status, 200, "{}", r.text());
    let claim = a
        .post_json(&format!("/api/v1/agents/{agent_id}/claim"), &json!({"sim": 0, "rig": true, "wait_ms": 0}))
        .await
        .unwrap()
        .json()
        .unwrap();
    assert_eq!(claim["runs"], json!([]), "a retired controller's run is never handed out: {claim}");
    let q = s.wait_final(queued, WAIT).await;
    assert_eq!((q["status"].as_str(), q["verdict"].as_str()), (Some("done"), Some("error")), "{q}");
    assert!(q["error"].as_str().is_some_and(|e| e.contains("is retired")), "{q}");
    let after: Vec<String> = emu.lines().split_off(before);
    assert!(!after.iter().any(|l| l.starts_with("servo ")), "nothing was commanded on the rig: {after:?}");
}
}

/// `hssv submit --watch FILE` against `url` with `token`: its exit code, stdout and stderr.
fn submit_watch(
    dir: &std::path::Path,
    url: &str,
    token: &str,
    name: &str,
    source: &str,
) -> (Option<i32>, String, String) {
    let file = dir.join(format!("{name}.rhai"));
    std::fs::write(&file, source).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["submit", "--server", url, "--watch", "--record", "none"])
        .arg(&file)
        .env("HSSV_TOKEN", token)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submit_watch_follows_a_1000_point_sweep_as_one_campaign_and_exits_by_its_verdict() {
    let dir = fresh_dir("verdicts_server_watch");
    // The default configuration: 1,000 points at most, 50 requests/s per token.
    let (s, token) = Server::start_auth_in(&dir, &[]);
    // Long enough for the step to settle (the built-in envelope fails a step that never gets
    // there), and large enough that no seed's noise lifts its overshoot past the bound.
    let short = r#"settle(0.1); pitch_to(deg(3.0)); hold(2.0); expect("overshoot_pct_max", "<", 50.0);"#;
    let points: Vec<String> = (1..=1000).map(|i| i.to_string()).collect();
    let big = format!("sweep(\"seed\", [{}]); {short}", points.join(", "));
    let t = std::time::Instant::now();
    let url = s.url.clone();
    let (code, out, err) = tokio::task::spawn_blocking({
        let (dir, token) = (dir.clone(), token.clone());
        move || submit_watch(&dir, &url, &token, "big", &big)
    })
    .await
    .unwrap();
    eprintln!("1,000-point sweep watched in {:.1} s", t.elapsed().as_secs_f64());
    assert_eq!(code, Some(0), "stdout: {out}\nstderr: {}", err.lines().rev().take(20).collect::<Vec<_>>().join("\n"));
    assert!(out.contains("1000 runs: pass 1000; verdict pass"), "{out}");
    assert!(!err.contains("rate_limited"), "{err}");
    // A campaign check that fails makes the sweep fail (exit 1), however every run did.
    let failing = format!("sweep(\"seed\", [1, 2, 3]); {short} expect_campaign(\"overshoot_pct_max\", \"max\", \">\", 1000.0);");
    let url = s.url.clone();
    let (code, out, err) = tokio::task::spawn_blocking(move || submit_watch(&dir, &url, &token, "failing", &failing))
        .await
        .unwrap();
    assert_eq!(code, Some(1), "stdout: {out}\nstderr: {err}");
    assert!(out.contains("pass 3; verdict fail"), "{out}");
}
}

/// One 2° step and back: the case every prediction of is compared with the run.
const CASE: &str = r#"describe("one 2° step and back");
settle(0.5);
pitch_to(deg(2.0));  hold(2.0);
pitch_to(deg(0.0));  hold(1.0);
expect("overshoot_pct_max", "<", 200.0);
"#;

/// Wide tolerances, and a strict floor on the agreement of the run with its linear prediction.
const AGREEMENT_BASELINE: &str = r#"{
  "format": "hssv-regression-baseline", "version": 1,
  "defaults": {
    "tolerances": {"*": {"abs": 1000.0, "rel": 10.0}},
    "trace": {"abs_deg": 10.0, "rel": 1.0, "lag_s": 1.0, "rate_hz": 20.0},
    "agreement": {"fit_theta_pct": -1000.0, "fit_theta_linear_pct": FLOOR}
  },
  "scenarios": {}
}"#;

fn hssv(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(args)
        .env_remove("HSSV_TOKEN")
        .current_dir(server_support::root())
        .output()
        .unwrap()
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn regress_with_a_controller_predicts_every_case_with_that_controller() {
    let dir = fresh_dir("verdicts_server_predict");
    let suite = dir.join("suite");
    std::fs::create_dir_all(&suite).unwrap();
    std::fs::write(suite.join("step.rhai"), CASE).unwrap();
    std::fs::write(suite.join("baseline.json"), AGREEMENT_BASELINE.replace("FLOOR", "80.0")).unwrap();
    let d = suite.to_str().unwrap();
    let o = hssv(&["regress", d, "--update-baseline"]);
    assert!(o.status.code().is_some_and(|c| c <= 1), "{o:?}");
    let lines = promotion_suite(d);
    let s = Server::start_in(&dir, &lines.iter().map(String::as_str).collect::<Vec<_>>());
    let mut file: Value = serde_json::from_str(
        &std::fs::read_to_string(server_support::root().join("runner/model/presets/controllers/reference.json")).unwrap(),
    )
    .unwrap();
    file["name"] = json!("slower");
    file["outer_kp"] = json!(1.0);
    let up = s.post("/api/v1/controllers", &file).await;
    assert_eq!(up.status, 201, "{}", up.text());
    // The controller's run agrees with its own linear prediction (87.5% here; the reference's
    // with its own 90.2%), not with the reference's (28.7%).
    let o = hssv(&["regress", d, "--server", &s.url, "--controller", "slower@1"]);
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert_eq!(o.status.code(), Some(0), "{text}");
    let v = s.get("/api/v1/controllers/slower@1/state").await.json().unwrap();
    assert_eq!(v["state"], "verified", "{v}");
}
}

/// `hssv regress` and `hssv controller` against `url`: exit code and stdout with stderr.
fn cli(args: &[&str]) -> (Option<i32>, String) {
    let o = hssv(args);
    (o.status.code(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_a_configured_suite_with_its_pinned_content_moves_a_controllers_state() {
    let dir = fresh_dir("verdicts_server_promotion");
    // The verification suite: one case, wide tolerances, its baseline recorded here.
    let verify = dir.join("verify");
    std::fs::create_dir_all(&verify).unwrap();
    std::fs::write(verify.join("step.rhai"), CASE).unwrap();
    std::fs::write(verify.join("baseline.json"), AGREEMENT_BASELINE.replace("FLOOR", "-1000.0")).unwrap();
    let v = verify.to_str().unwrap();
    let (code, out) = cli(&["regress", v, "--update-baseline"]);
    assert!(code.is_some_and(|c| c <= 1), "{out}");
    // The same scenario under another name, and the suite's baseline edited to fail everything.
    let adhoc = dir.join("adhoc");
    std::fs::create_dir_all(&adhoc).unwrap();
    std::fs::copy(verify.join("step.rhai"), adhoc.join("step.rhai")).unwrap();
    std::fs::copy(verify.join("baseline.json"), adhoc.join("baseline.json")).unwrap();
    let a = adhoc.to_str().unwrap();
    let mut strict: Value = serde_json::from_str(&std::fs::read_to_string(verify.join("baseline.json")).unwrap()).unwrap();
    strict["defaults"]["agreement"]["fit_theta_linear_pct"] = json!(99.999);
    let edited = dir.join("edited-baseline.json");
    std::fs::write(&edited, serde_json::to_string_pretty(&strict).unwrap()).unwrap();
    let e = edited.to_str().unwrap();

    let lines = promotion_suite(v);
    let pinned = lines[2].trim_start_matches("hash = ").trim_matches('"').to_string();
    let s = Server::start_in(&dir, &lines.iter().map(String::as_str).collect::<Vec<_>>());
    let mut file: Value = serde_json::from_str(
        &std::fs::read_to_string(server_support::root().join("runner/model/presets/controllers/reference.json")).unwrap(),
    )
    .unwrap();
    file["name"] = json!("candidate");
    file["outer_kp"] = json!(1.9);
    let up = s.post("/api/v1/controllers", &file).await;
    assert_eq!(up.status, 201, "{}", up.text());
    let state = |id: &'static str| {
        let s = &s;
        async move { s.get(&format!("/api/v1/controllers/{id}/state")).await.json().unwrap() }
    };

    // Any other suite passing is evidence only: the draft stays a draft.
    let (code, out) = cli(&["regress", a, "--server", &s.url, "--controller", "candidate@1"]);
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("not a verification: suite 'adhoc' is not a verification suite"), "{out}");
    assert_eq!(state("candidate@1").await["state"], "draft");
    let (code, out) = cli(&["controller", "verify", "candidate@1", "--server", &s.url, "--suite", a]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("candidate@1 is not verified") && out.contains("'verify'"), "{out}");
    assert_eq!(state("candidate@1").await["state"], "draft");
    let suites = s.get("/api/v1/suites").await.json().unwrap();
    let newest = &suites["suites"][0];
    assert_eq!((newest["name"].as_str(), newest["promotes"].as_bool()), (Some("adhoc"), Some(false)), "{newest}");
    assert!(newest["promotion_note"].as_str().is_some_and(|n| n.contains("stored as evidence")), "{newest}");

    // The configured suite against an edited baseline fails, and revokes nothing: the rig's
    // reference controller stays approved.
    let (code, out) = cli(&["regress", v, "--baseline", e, "--server", &s.url, "--controller", "reference"]);
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("not the configured") && out.contains(&pinned), "{out}");
    let r = state("reference").await;
    assert_eq!((r["state"].as_str(), r["rig_ready"].as_bool()), (Some("approved"), Some(true)), "{r}");

    // The configured suite with its pinned content verifies, and the approver sees the hash.
    let (code, out) = cli(&["controller", "verify", "candidate@1", "--server", &s.url, "--suite", v]);
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains(&pinned), "{out}");
    let c = state("candidate@1").await;
    assert_eq!((c["state"].as_str(), c["verified_suite_hash"].as_str()), (Some("verified"), Some(pinned.as_str())), "{c}");

    // The server hashes the files itself: the pinned hash stated without them, or with files that
    // hash otherwise, or with a case flown from another scenario, moves nothing.
    let files = regress::ContentFiles::read(&verify, &verify.join("baseline.json")).unwrap();
    assert_eq!(files.hash(), pinned);
    let files = json!({"scenarios": files.scenarios, "baseline": files.baseline});
    let bare = s.post("/api/v1/suites", &json!({
        "trigger": "cli", "name": "verify", "status": "failed", "controller": "reference", "content_hash": pinned,
    })).await;
    assert_eq!(bare.status, 201, "{}", bare.text());
    let stored: Value = bare.json().unwrap();
    assert_eq!(stored["promotes"], false, "{stored}");
    assert!(stored["promotion_note"].as_str().unwrap_or_default().contains("without the files"), "{stored}");
    assert_eq!(state("reference").await["state"], "approved", "a stated hash alone revokes nothing");
    let mut other = files.clone();
    other["baseline"] = json!("{}");
    let wrong = s.post("/api/v1/suites", &json!({
        "trigger": "cli", "name": "verify", "status": "failed", "controller": "reference", "content_hash": pinned,
        "files": other,
    })).await;
    let p = assert_problem(&wrong, 422, "invalid_suite_files");
    assert!(p["message"].as_str().unwrap().contains("is not the hash of the files sent"), "{p}");
    let elsewhere = run_ids(&s.submit("elsewhere", SCRIPT, json!({})).await)[0];
    let case = json!({"name": "step", "scenario": "step", "kind": "run", "verdict": "fail", "time_s": 1.0, "run_ids": [elsewhere]});
    let moved = s.post("/api/v1/suites", &json!({
        "trigger": "cli", "name": "verify", "status": "failed", "controller": "reference", "content_hash": pinned,
        "files": files, "cases": [case],
    })).await;
    let p = assert_problem(&moved, 422, "invalid_suite_files");
    assert!(p["message"].as_str().unwrap().contains("was flown from a scenario hashing to"), "{p}");
    assert_eq!(state("reference").await["state"], "approved");

    // Once its files change, the configured suite verifies nothing until its hash is pinned again.
    std::fs::write(verify.join("step.rhai"), CASE.replace("hold(1.0)", "hold(1.5)")).unwrap();
    let (code, out) = cli(&["controller", "verify", "reference", "--server", &s.url, "--suite", v]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("not the configured"), "{out}");
    // The pinned files as they were, with a run flown from them: they hash to the pin, but the
    // configured files no longer do.
    let suites = s.get("/api/v1/suites").await.json().unwrap();
    let verified = suites["suites"].as_array().unwrap().iter().find(|x| x["promotes"] == true).unwrap()["id"].as_i64().unwrap();
    let verified = s.get(&format!("/api/v1/suites/{verified}")).await.json().unwrap();
    let case = json!({"name": "step", "scenario": "step", "kind": "run", "verdict": "fail", "time_s": 1.0,
        "run_ids": [verified["runs"][0]]});
    let judged = s.post("/api/v1/suites", &json!({
        "trigger": "cli", "name": "verify", "status": "failed", "controller": "reference", "content_hash": pinned,
        "files": files, "cases": [case],
    })).await;
    assert_eq!(judged.status, 201, "{}", judged.text());
    let stored: Value = judged.json().unwrap();
    assert_eq!(stored["promotes"], false, "{stored}");
    let note = stored["promotion_note"].as_str().unwrap_or_default();
    assert!(note.contains("suite 'verify'") && note.contains("no longer matches its configured hash"), "{stored}");
    assert_eq!(state("reference").await["state"], "approved");
    let bad = s.post("/api/v1/suites", &json!({"trigger": "cli", "name": "verify", "status": "passed", "content_hash": "sha256:xyz"})).await;
    assert_problem(&bad, 400, "invalid_request");

    // A server refuses to start with a suite whose files no longer match its pinned hash.
    let cfg = dir.join("changed.toml");
    std::fs::write(&cfg, lines.join("\n")).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["serve", "--bind", "127.0.0.1:0", "--no-auth", "--config"])
        .arg(&cfg)
        .arg("--data")
        .arg(dir.join("changed-data"))
        .env_remove("HSSV_TOKEN")
        .current_dir(server_support::root())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Bounded: a server that started anyway is killed and the test fails.
    let (tx, rx) = std::sync::mpsc::channel();
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = std::io::BufRead::read_line(&mut std::io::BufReader::new(stdout), &mut line);
        let _ = tx.send(line);
    });
    let first = rx.recv_timeout(WAIT).unwrap_or_default();
    if first.starts_with("listening on") {
        let _ = child.kill();
    }
    let o = child.wait_with_output().unwrap();
    assert!(!first.starts_with("listening on"), "the server started: {first}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("[promotion] suite 'verify'") && err.contains("no longer matches its configured hash"), "{err}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn verification_flies_a_stored_vehicle_against_that_vehicles_own_baseline() {
    let dir = fresh_dir("verdicts_server_vehicle");
    let suite = dir.join("onboard");
    std::fs::create_dir_all(&suite).unwrap();
    std::fs::write(suite.join("step.rhai"), CASE).unwrap();
    std::fs::write(suite.join("baseline.json"), AGREEMENT_BASELINE.replace("FLOOR", "80.0")).unwrap();
    let d = suite.to_str().unwrap();
    let (code, out) = cli(&["regress", d, "--update-baseline"]);
    assert!(code.is_some_and(|c| c <= 1), "{out}");
    let s = Server::start_in(&dir, &[]);
    // A stored vehicle (heavier water) and a candidate controller.
    let toml = std::fs::read_to_string(server_support::root().join("runner/model/presets/vehicles/tunnel-scale-2015.toml"))
        .unwrap()
        .replace("name = \"tunnel-scale-2015\"", "name = \"heavier\"")
        .replace("rho = 1000.0", "rho = 1010.0");
    let up = s.client.send("POST", "/api/v1/vehicles", Some(("application/toml", toml.into_bytes()))).await.unwrap();
    assert_eq!(up.status, 201, "{}", up.text());
    let mut file: Value = serde_json::from_str(
        &std::fs::read_to_string(server_support::root().join("runner/model/presets/controllers/reference.json")).unwrap(),
    )
    .unwrap();
    file["name"] = json!("onboard");
    file["outer_kp"] = json!(1.9);
    let up = s.post("/api/v1/controllers", &file).await;
    assert_eq!(up.status, 201, "{}", up.text());

    // No baseline for that vehicle: said so, not a failure (exit 2, nothing judged).
    let (code, out) = cli(&["regress", d, "--server", &s.url, "--vehicle", "heavier", "--controller", "onboard@1"]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("has no baseline for vehicle heavier@1"), "{out}");
    // Recorded on the stored vehicle: its own file, naming the vehicle, flown by the server on it.
    let (code, out) = cli(&["regress", d, "--server", &s.url, "--vehicle", "heavier", "--update-baseline"]);
    assert!(code.is_some_and(|c| c <= 1), "{out}");
    let own = suite.join("baselines").join("heavier@1.json");
    let recorded: Value = serde_json::from_str(&std::fs::read_to_string(&own).unwrap()).unwrap();
    assert_eq!(recorded["vehicle"], "heavier@1", "{recorded}");
    let runs = s.get("/api/v1/runs?limit=1").await.json().unwrap();
    assert_eq!(runs["runs"][0]["vehicle"], "heavier", "{runs}");
    // A baseline recorded on one vehicle never judges another.
    let (code, out) = cli(&["regress", d, "--baseline", own.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("was recorded on vehicle heavier@1, not each scenario's own vehicle"), "{out}");
    let (code, out) = cli(&["regress", d, "--server", &s.url, "--vehicle", "tunnel-scale-2015", "--baseline", own.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("not vehicle tunnel-scale-2015"), "{out}");
    drop(s);

    // Pinned for that vehicle, the suite verifies the candidate on it; on the scenarios' own
    // vehicle (a baseline that is not pinned) it verifies nothing.
    let (code, hash) = cli(&["regress", d, "--vehicle", "heavier@1", "--content-hash"]);
    assert_eq!(code, Some(0), "{hash}");
    let hash = hash.trim().to_string();
    let lines = [
        "[[promotion.suites]]".to_string(),
        format!("path = {d:?}"),
        format!("baseline = {:?}", own.to_str().unwrap()),
        format!("hash = {hash:?}"),
    ];
    let s = Server::start_in(&dir, &lines.iter().map(String::as_str).collect::<Vec<_>>());
    let (code, out) = cli(&["controller", "verify", "onboard@1", "--server", &s.url, "--suite", d]);
    assert_eq!(code, Some(2), "{out}");
    assert!(out.contains("not the configured"), "{out}");
    let (code, out) = cli(&["controller", "verify", "onboard@1", "--server", &s.url, "--suite", d, "--vehicle", "heavier@1"]);
    assert_eq!(code, Some(0), "{out}");
    let v = s.get("/api/v1/controllers/onboard@1/state").await.json().unwrap();
    assert_eq!((v["state"].as_str(), v["verified_suite_hash"].as_str()), (Some("verified"), Some(hash.as_str())), "{v}");
}
}

/// Reports each run done and `pass` with the plan's one check passing and no envelope check at
/// all, as a forging agent could: with a departure in its metrics (`departed`), with no metric
/// the envelope is measured by (`bare`), or with an honest run's (`honest`).
struct NoEnvelope(std::collections::HashMap<i64, &'static str>);

impl client::agent::Flyer for NoEnvelope {
    fn fly(
        &self,
        run: &api::agents::ClaimedRun,
        _dir: &std::path::Path,
        _stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
        _cancelled: &std::sync::atomic::AtomicBool,
        _telemetry: &client::agent::TelemetryTx,
    ) -> (api::agents::RunReport, Option<std::path::PathBuf>) {
        let check = json!({"name": "overshoot_pct_max < 50 %", "kind": "metric", "verdict": "pass", "measured": 5.0,
            "bound": "< 50", "first_failure_s": null, "at": "1:71", "message": "measured 5"});
        let (metrics, steps) = match self.0.get(&run.id).copied() {
            Some("departed") => (
                json!([{"name": "overshoot_pct_max", "value": 5.0}, {"name": "pitch_excursion_max_deg", "value": 124.0},
                    {"name": "pitch_rate_max_deg_s", "value": 30.0}, {"name": "saturation_fraction", "value": 0.9}]),
                Value::String(HONEST_STEPS.replace("\"wrong_way_pct\": 0.0", "\"wrong_way_pct\": 4000.0")),
            ),
            Some("honest") => (honest_metrics(), Value::String(HONEST_STEPS.into())),
            _ => (json!([{"name": "overshoot_pct_max", "value": 5.0}]), Value::Null),
        };
        let report = serde_json::from_value(json!({
            "id": run.id, "status": "done", "verdict": "pass", "error": null, "vehicle": null,
            "controller": null, "controller_hash": null, "seed": 1, "steps_json": steps,
            "metrics": metrics, "checks": [check], "events": [], "recording": null,
            "finished_at": server::clock::now_ms(),
        }))
        .unwrap();
        (report, None)
    }
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_that_omits_the_envelope_checks_gets_them_from_the_server_and_never_a_pass_without_them() {
    let dir = fresh_dir("verdicts_server_no_envelope");
    let (s, _) = Server::start_auth_in(&dir, &["[agents]", "embedded_sims = false", "lease_s = 30"]);
    let token = hssv_token(&dir.join("data"), &["create", "--role", "agent", "--name", "omitter"]);
    let ids = run_ids(&s.submit("no-envelope", &sweep(3), json!({})).await);
    let kinds: std::collections::HashMap<i64, &'static str> =
        ids.iter().copied().zip(["departed", "bare", "honest"]).collect();
    let opts = idle_agent("omitter", 1, &dir);
    let client = client::Client::with_token(&s.url, &token).unwrap();
    let served = client::agent::serve(client, &opts, std::sync::Arc::new(NoEnvelope(kinds)), std::future::pending());
    tokio::time::timeout(WAIT, served).await.expect("the agent returns once idle").expect("the agent ends cleanly");
    let envelope = |r: &Value| -> Vec<Value> {
        r["checks"].as_array().unwrap().iter().filter(|c| c["kind"] == "envelope").cloned().collect()
    };

    // A departure in the metrics: every limit it breaks fails, though the agent sent no envelope check.
    let r = s.wait_final(ids[0], WAIT).await;
    assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("fail")), "{r}");
    let env = envelope(&r);
    let names: Vec<&str> = env.iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        ["envelope pitch_deg <= 30 deg", "envelope pitch_rate_deg_s <= 120 deg/s", "envelope saturation_fraction <= 0.25",
         "envelope wrong_way_pct <= 100 %", "envelope step_error_pct <= 50 %"],
        "{r}"
    );
    let verdicts: Vec<&str> = env.iter().map(|c| c["verdict"].as_str().unwrap()).collect();
    assert_eq!(verdicts, ["fail", "pass", "fail", "fail", "pass"], "{r}");
    assert_eq!((env[0]["measured"].as_f64(), env[0]["margin"].as_f64()), (Some(124.0), Some(-94.0)), "{r}");
    assert_eq!((env[3]["step"]["index"].as_i64(), env[0]["bound_from"].as_str()), (Some(0), Some("vehicle")), "{r}");
    assert!(messages(&r).iter().any(|m| m.contains("reported verdict pass; the server judged fail")), "{r}");
    assert_eq!(r["checks"][0]["bound_from"], "script", "the plan's own check: {r}");

    // Nothing to measure the envelope by: inconclusive, each check saying what is missing.
    let r = s.wait_final(ids[1], WAIT).await;
    assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("inconclusive")), "{r}");
    let env = envelope(&r);
    assert_eq!(env.len(), 5, "{r}");
    assert!(env.iter().all(|c| c["verdict"] == "inconclusive" && c["measured"].is_null()), "{r}");
    assert!(env[0]["message"].as_str().unwrap().contains("not measured: the report has no metric 'pitch_excursion_max_deg'"), "{r}");
    assert!(env[3]["message"].as_str().unwrap().contains("no per-step metrics"), "{r}");

    // An honest run's metrics: the derived envelope passes; sent without its recording, the
    // run is no better than inconclusive.
    let r = s.wait_final(ids[2], WAIT).await;
    assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("inconclusive")), "{r}");
    assert!(r["checks"].as_array().unwrap().iter().any(|c| c["name"] == "recording measured again"), "{r}");
    let env = envelope(&r);
    assert!(env.iter().all(|c| c["verdict"] == "pass"), "{r}");
    let from: Vec<&str> = env.iter().map(|c| c["bound_from"].as_str().unwrap()).collect();
    assert_eq!(from, ["vehicle", "vehicle", "vehicle", "built_in", "built_in"], "{r}");
}
}

/// What a [`Forger`] changes in one run's honest report: `metric` (when `in_metrics`) and the
/// measured value of the plan's check `check` say `value`; with `claims_pass` that check and
/// the run say pass; without `upload` the recording is left out.
#[derive(Clone, Copy)]
struct Forgery {
    metric: &'static str,
    value: f64,
    check: usize,
    in_metrics: bool,
    claims_pass: bool,
    upload: bool,
}

impl Forgery {
    fn of(metric: &'static str, value: f64, check: usize) -> Self {
        Self { metric, value, check, in_metrics: true, claims_pass: false, upload: true }
    }
}

/// Flies each run honestly with the runner, as `hssv agent` does, and reports it with its real
/// recording; a run it holds a [`Forgery`] for is reported as that forgery says.
struct Forger(std::collections::HashMap<i64, Forgery>);

impl client::agent::Flyer for Forger {
    fn fly(
        &self,
        run: &api::agents::ClaimedRun,
        dir: &std::path::Path,
        stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
        _cancelled: &std::sync::atomic::AtomicBool,
        _telemetry: &client::agent::TelemetryTx,
    ) -> (api::agents::RunReport, Option<std::path::PathBuf>) {
        let plan = plan::Plan::from_json(&run.plan_json).unwrap();
        std::fs::create_dir_all(dir).unwrap();
        let opts = campaign::RunOptions {
            out_dir: Some(dir.to_path_buf()),
            scenario: run.scenario.clone(),
            scenario_hash: run.scenario_hash.clone(),
            threads: 1,
            stop: Some(stop),
            ..campaign::RunOptions::default()
        };
        let result = campaign::run_point(&plan, &opts, &mut campaign::run::Discard);
        let recording = result.artifact.clone();
        let at = server::clock::now_ms();
        let f = server::queue::finished(Ok(result), &[], at, false, false, dir);
        let mut report = json!({
            "id": run.id, "status": f.status, "verdict": f.verdict, "error": f.error, "vehicle": f.vehicle,
            "controller": f.controller, "controller_hash": f.controller_hash, "seed": f.seed,
            "steps_json": f.steps_json,
            "metrics": f.metrics.iter().map(|(n, v)| json!({"name": n, "value": v})).collect::<Vec<_>>(),
            "checks": f.checks.iter().map(|c| json!({"name": c.name, "kind": c.kind, "verdict": c.verdict,
                "measured": c.measured, "bound": c.bound, "first_failure_s": c.first_failure_s, "at": c.at,
                "message": c.message, "limit": c.limit, "margin": c.margin, "step": c.step})).collect::<Vec<_>>(),
            "events": [], "recording": null, "finished_at": at,
        });
        let Some(f) = self.0.get(&run.id) else {
            return (serde_json::from_value(report).unwrap(), recording);
        };
        if f.in_metrics {
            let metrics = report["metrics"].as_array_mut().unwrap();
            metrics.retain(|m| m["name"] != f.metric);
            metrics.push(json!({"name": f.metric, "value": f.value}));
        }
        if f.claims_pass {
            report["verdict"] = json!("pass");
            report["checks"][f.check]["verdict"] = json!("pass");
        }
        let c = &mut report["checks"][f.check];
        assert!(c["name"].as_str().unwrap().starts_with(f.metric), "{c}");
        let bound = c["limit"]["value"].as_f64().unwrap();
        c["measured"] = json!(f.value);
        c["margin"] = json!(if c["limit"]["op"] == ">" { f.value - bound } else { bound - f.value });
        (serde_json::from_value(report).unwrap(), recording.filter(|_| f.upload))
    }
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_forged_measured_value_beside_its_own_recording_is_an_error_naming_the_metric() {
    let dir = fresh_dir("verdicts_server_remeasure");
    let (s, _) = Server::start_auth_in(&dir, &["[agents]", "embedded_sims = false", "lease_s = 30"]);
    let token = hssv_token(&dir.join("data"), &["create", "--role", "agent", "--name", "forger"]);
    let ids = run_ids(&s.submit("remeasure", &sweep(2), json!({})).await);
    let opts = idle_agent("forger", 1, &dir);
    let client = client::Client::with_token(&s.url, &token).unwrap();
    let served = client::agent::serve(client, &opts, std::sync::Arc::new(Forger([(ids[1], Forgery::of("overshoot_pct_max", 0.5, 0))].into())), std::future::pending());
    tokio::time::timeout(WAIT, served).await.expect("the agent returns once idle").expect("the agent ends cleanly");

    // The honest report agrees with its recording: pass, and the server says it measured it.
    let r = s.wait_final(ids[0], WAIT).await;
    assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("pass")), "{r}");
    assert_eq!(r["artifact"]["complete"], true, "{r}");
    assert!(messages(&r).iter().any(|m| m.contains("measured") && m.contains("again from the recording: they agree")), "{r}");
    // The forged overshoot passes every check it names, but not the trace it came with.
    let r = s.wait_final(ids[1], WAIT).await;
    assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("error")), "{r}");
    let c = r["checks"].as_array().unwrap().iter().find(|c| c["name"] == "recording agrees with the report").unwrap();
    assert_eq!(c["verdict"], "error", "{c}");
    let why = c["message"].as_str().unwrap();
    assert!(why.contains("metric 'overshoot_pct_max' is reported as 0.5; the server measures"), "{why}");
    assert!(messages(&r).iter().any(|m| m.contains("the report disagrees with its recording")), "{r}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_cannot_pass_a_run_by_times_predicted_figures_or_a_missing_recording() {
    let dir = fresh_dir("verdicts_server_evidence");
    let (s, _) = Server::start_auth_in(&dir, &["[agents]", "embedded_sims = false", "lease_s = 30"]);
    let token = hssv_token(&dir.join("data"), &["create", "--role", "agent", "--name", "forger"]);
    // Checks on a time found at a sample and on a figure of the predicted loop, beside the overshoot.
    let source = format!(
        "{} expect(\"rise_time_s_max\", \"<\", 5.0); expect(\"predicted_inner_phase_margin_deg\", \">\", 1.0);",
        sweep(5)
    );
    let ids = run_ids(&s.submit("evidence", &source, json!({})).await);
    // A check on the loop's timing: a figure of the agent's own clock, in no recording.
    let timing = format!("{SCRIPT} expect(\"loop_jitter_p99_us\", \"<\", 1000000.0);");
    let own_figure = run_ids(&s.submit("agent-figure", &timing, json!({})).await)[0];
    let forged: std::collections::HashMap<i64, Forgery> = [
        (own_figure, Forgery { claims_pass: true, ..Forgery::of("loop_jitter_p99_us", 10.0, 1) }),
        // A rise time faster than flown, in the metrics and the check.
        (ids[1], Forgery::of("rise_time_s_max", 0.05, 1)),
        // Only the check's measured value, the metrics left honest.
        (ids[2], Forgery { in_metrics: false, ..Forgery::of("rise_time_s_max", 0.05, 1) }),
        // A predicted margin better than the plan's loop has.
        (ids[3], Forgery::of("predicted_inner_phase_margin_deg", 89.0, 2)),
        // Made-up numbers, and the recording that would show them false left out.
        (ids[4], Forgery { upload: false, ..Forgery::of("overshoot_pct_max", 0.5, 0) }),
    ]
    .into();
    let opts = idle_agent("forger", 1, &dir);
    let client = client::Client::with_token(&s.url, &token).unwrap();
    let served = client::agent::serve(client, &opts, std::sync::Arc::new(Forger(forged)), std::future::pending());
    tokio::time::timeout(WAIT, served).await.expect("the agent returns once idle").expect("the agent ends cleanly");

    // The honest run: its times and predicted figures agree with what the server measures.
    let r = s.wait_final(ids[0], WAIT).await;
    assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("pass")), "{r}");
    let disagrees = |id: i64| {
        let s = &s;
        async move {
            let r = s.wait_final(id, WAIT).await;
            assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("error")), "{r}");
            let c = r["checks"].as_array().unwrap().iter().find(|c| c["name"] == "recording agrees with the report");
            c.unwrap_or_else(|| panic!("{r}"))["message"].as_str().unwrap().to_string()
        }
    };
    let why = disagrees(ids[1]).await;
    assert!(why.contains("metric 'rise_time_s_max' is reported as 0.05; the server measures"), "{why}");
    let why = disagrees(ids[2]).await;
    assert!(why.contains("check 'rise_time_s_max") && why.contains("is reported as measured 0.05; the server measures"), "{why}");
    let why = disagrees(ids[3]).await;
    assert!(why.contains("metric 'predicted_inner_phase_margin_deg' is reported as 89; the server measures"), "{why}");
    // No recording: the pass is not stored, whatever the numbers say.
    let r = s.wait_final(ids[4], WAIT).await;
    assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("inconclusive")), "{r}");
    let c = r["checks"].as_array().unwrap().iter().find(|c| c["name"] == "recording measured again").unwrap();
    assert_eq!(c["verdict"], "inconclusive", "{c}");
    assert!(c["message"].as_str().unwrap().contains("no recording to re-measure"), "{c}");
    assert!(messages(&r).iter().any(|m| m.contains("the agent's pass is stored as inconclusive")), "{r}");
    // Measured again and agreeing, but its pass rests on a figure only the agent has.
    let r = s.wait_final(own_figure, WAIT).await;
    assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("inconclusive")), "{r}");
    assert!(messages(&r).iter().any(|m| m.contains("again from the recording: they agree")), "{r}");
    let c = &r["checks"][1];
    assert!(c["name"].as_str().unwrap().starts_with("loop_jitter_p99_us <") && c["verdict"] == "inconclusive", "{c}");
    assert!(c["message"].as_str().unwrap().contains("the agent's own figure"), "{c}");

    // A real `hssv agent` under the policy `failures` uploads the recording of a pass as its
    // evidence: the server measures it, stores the pass and keeps no recording, as the policy says.
    let ids = run_ids(&s.submit("failures-only", &format!("record(\"failures\"); {}", sweep(2)), json!({})).await);
    let (flown, log) = fly_by_agent(&s, &dir, &token, &ids).await;
    for r in &flown {
        assert_eq!((r["status"].as_str(), r["verdict"].as_str()), (Some("done"), Some("pass")), "{r}\n{log}");
        assert!(r["artifact"].is_null(), "{r}");
        let m = messages(r);
        assert!(m.iter().any(|m| m.contains("again from the recording: they agree")), "{r}");
        assert!(m.iter().any(|m| m.contains("measured again and not kept (recording policy 'failures')")), "{r}");
    }
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_suite_case_runs_only_a_plan_its_stored_source_makes() {
    let s = Server::start("verdicts_server_plan_source");
    let source = format!("{SCRIPT} sweep(\"seed\", [1, 2]);");
    let compiled = scenario::compile_str(&source, "case", &Default::default()).unwrap().plan;
    let points = compiled.points();
    let submit = |plan: &plan::Plan| {
        let body = json!({"name": "case", "source": source, "plan": serde_json::to_value(plan).unwrap()});
        let s = &s;
        async move { s.post("/api/v1/runs", &body).await }
    };
    // A point of the source, as a suite sends it (another controller and recording policy allowed).
    let mut honest = points[1].clone();
    honest.config.controller = "reference".into();
    honest.config.record = Some(plan::RecordPolicy::All);
    let r = submit(&honest).await;
    assert_eq!(r.status, 201, "{}", r.text());
    // The same source, its expectation dropped: refused, and nothing queued.
    let mut unjudged = points[0].clone();
    unjudged.expectations.clear();
    let p = assert_problem(&submit(&unjudged).await, 422, "invalid_plan");
    assert!(p["message"].as_str().unwrap().contains("not a run of its source: its expectations differ"), "{p}");
    // A longer hold than the source's, and an override the source does not make.
    let mut longer = points[0].clone();
    longer.timeline.duration_s += 1.0;
    let p = assert_problem(&submit(&longer).await, 422, "invalid_plan");
    assert!(p["message"].as_str().unwrap().contains("its timeline differ"), "{p}");
    let mut gain = points[0].clone();
    gain.config.overrides.insert("controller.inner_kp".into(), json!(0.1));
    let p = assert_problem(&submit(&gain).await, 422, "invalid_plan");
    assert!(p["message"].as_str().unwrap().contains("override controller.inner_kp = 0.1 is not the source's"), "{p}");
    // A source the server cannot compile cannot vouch for any plan.
    let body = json!({"name": "case", "source": "this is not rhai(", "plan": serde_json::to_value(&points[0]).unwrap()});
    let p = assert_problem(&s.post("/api/v1/runs", &body).await, 422, "invalid_plan");
    assert!(p["message"].as_str().unwrap().contains("its source does not compile here"), "{p}");
    let runs = s.get("/api/v1/runs").await.json().unwrap();
    assert_eq!(runs["total"], 1, "only the honest case was queued: {runs}");
}
}
