//! The controller's way to the tunnel, end to end against the real `hssv serve` with a rig
//! and the real `hssv rig-emulator`: characterisation runs on the simulator → identify →
//! design on the identified vehicle (`POST /api/v1/controllers/design`) → a draft's rig run
//! refused (422) → the suite verifies it (`hssv controller verify`) → an operator approves
//! it (`hssv controller approve`) → a rig run flies it; an operator's override flies a
//! verified version before its approval with a warning event, never a draft; a failed suite
//! revokes the approval and the rig refuses again.

use crate::support::rig as rig_support;
use crate::support::server as server_support;

use rig_support::emulator;
use serde_json::{Value, json};
use server_support::{Server, assert_problem, fresh_dir, run_id};
use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(120);

/// One suite scenario; `EXPECT` is replaced by its check.
const CASE: &str = r#"describe("one 2° step and back");
settle(0.5);
pitch_to(deg(2.0));  hold(2.0);
pitch_to(deg(0.0));  hold(1.0);
EXPECT
"#;

/// Wide tolerances: the suite judges the scenario's checks, not closeness to the reference.
const BASELINE: &str = r#"{
  "format": "hssv-regression-baseline", "version": 1,
  "defaults": {
    "tolerances": {"*": {"abs": 1000.0, "rel": 10.0}},
    "trace": {"abs_deg": 10.0, "rel": 1.0, "lag_s": 1.0, "rate_hz": 20.0},
    "agreement": {"fit_theta_pct": -1000.0, "fit_theta_linear_pct": -1000.0}
  },
  "scenarios": {}
}"#;

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(args)
        .env_remove("HSSV_TOKEN")
        .current_dir(server_support::root())
        .output()
        .expect("hssv runs")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// A one-scenario suite with `expect` as its check, its baseline recorded here (reference controller).
fn suite(dir: &Path, expect: &str) -> String {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("step.rhai"), CASE.replace("EXPECT", expect)).unwrap();
    std::fs::write(dir.join("baseline.json"), BASELINE).unwrap();
    let d = dir.to_str().unwrap().to_string();
    let o = hssv(&["regress", &d, "--update-baseline"]);
    assert!(o.status.code().is_some_and(|c| c <= 1), "{}", text(&o));
    d
}

/// The `[[promotion.suites]]` entry naming the suite folder `dir`, pinned by the hash
/// `hssv regress DIR --content-hash` prints.
pub fn promotion_suite(dir: &str) -> Vec<String> {
    let o = hssv(&["regress", dir, "--content-hash"]);
    assert!(o.status.success(), "{}", text(&o));
    let hash = String::from_utf8_lossy(&o.stdout).trim().to_string();
    assert!(hash.starts_with("sha256:"), "{hash}");
    vec!["[[promotion.suites]]".into(), format!("path = {dir:?}"), format!("hash = {hash:?}")]
}

fn library(name: &str) -> String {
    std::fs::read_to_string(server_support::root().join(format!("scenarios/characterise/{name}.rhai")))
        .unwrap()
}

/// A short rig run flying `controller` on `vehicle`.
fn rig_script(vehicle: &str, controller: &str) -> String {
    format!(
        r#"vehicle("{vehicle}"); controller("{controller}"); backend("rig"); record_rate(100.0);
settle(0.5); pitch_to(deg(1.0)); hold(1.0);"#
    )
}

async fn state(s: &Server, id: &str) -> Value {
    s.get(&format!("/api/v1/controllers/{id}/state")).await.json().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rt_identify_design_verify_approve_fly_and_a_failed_suite_revokes() {
    let dir = fresh_dir("controller_lifecycle");
    // Two verification suites the server names, each pinned by its content hash (before the
    // emulator starts: it lives for a bounded time).
    let pass = suite(&dir.join("suite-pass"), r#"expect("overshoot_pct_max", "<", 200.0);"#);
    let fail = suite(&dir.join("suite-fail"), r#"expect("tracking_rms_deg", "<", 0.000000001);"#);
    let emu = emulator(&[]);
    let mut lines = emu.server_config();
    lines.extend(promotion_suite(&pass));
    lines.extend(promotion_suite(&fail));
    let refs: Vec<&str> = lines.iter().map(String::as_str).collect();
    let s = Server::start_in(&dir, &refs);

    // 1–2. Characterisation runs on the simulator, identified into a stored vehicle.
    let mut ids = Vec::new();
    for name in ["cavitator_sweep", "fin_sweep"] {
        ids.push(run_id(&s.submit(name, &library(name), json!({"backend": "sim"})).await));
    }
    for id in &ids {
        let run = s.wait_final(*id, WAIT).await;
        assert_eq!(run["status"], "done", "{run}");
    }
    let r = s.post("/api/v1/identify", &json!({"runs": ids, "name": "lifecycle-vehicle"})).await;
    assert_eq!(r.status, 201, "{}", r.text());

    // 3. The design on the identified vehicle is stored as draft version 1.
    let weights: toml::Value = toml::from_str(
        &std::fs::read_to_string(server_support::root().join("scenarios/design/reference-weights.toml"))
            .unwrap(),
    )
    .unwrap();
    let mut weights = serde_json::to_value(weights).unwrap();
    weights["name"] = json!("lifecycle-hinf");
    let r = s
        .post("/api/v1/controllers/design", &json!({"vehicle": "lifecycle-vehicle@1", "weights": weights}))
        .await;
    assert_eq!(r.status, 201, "{}", r.text());
    let d: Value = r.json().unwrap();
    assert_eq!(d["controller"]["id"], "lifecycle-hinf@1", "{}", d["controller"]);
    assert_eq!(d["controller"]["state"], "draft");
    assert!(d["summary"]["gamma"].as_f64().is_some_and(|g| g > 0.0 && g < 10.0), "{}", d["summary"]);
    assert!(d["summary"]["margins"]["inner_stable"] == true, "{}", d["summary"]);
    assert_eq!(
        d["curves"]["sensitivity"].as_array().map(Vec::len),
        d["curves"]["freq_rad_s"].as_array().map(Vec::len)
    );
    let stored = s.get(d["url"].as_str().unwrap()).await.json().unwrap();
    assert!(stored["source"]["provenance"]["vehicle"] == "lifecycle-vehicle@1", "{stored}");

    // A draft's rig run is refused at submit, naming the state and what is missing.
    let script = rig_script("lifecycle-vehicle@1", "lifecycle-hinf@1");
    let r = s.post("/api/v1/runs", &json!({"name": "rig-draft", "source": script})).await;
    let p = assert_problem(&r, 422, "controller_not_approved");
    let msg = p["message"].as_str().unwrap_or_default().to_string();
    assert!(msg.contains("is draft") && msg.contains("hssv controller approve"), "{p}");

    // 4. The suite verifies exactly this version.
    let o = hssv(&["controller", "verify", "lifecycle-hinf@1", "--server", &s.url, "--suite", &pass]);
    assert!(o.status.success(), "{}", text(&o));
    let v = state(&s, "lifecycle-hinf@1").await;
    assert_eq!(v["state"], "verified", "{v}");
    let suite_id = v["verified_suite_id"].as_i64().unwrap();
    let suite_row = s.get(&format!("/api/v1/suites/{suite_id}")).await.json().unwrap();
    assert_eq!(suite_row["status"], "passed", "{suite_row}");
    // The approver sees the content the version was verified with beside the verdict.
    assert_eq!(suite_row["promotes"], true, "{suite_row}");
    assert!(v["verified_suite_hash"].as_str().is_some_and(|h| h.starts_with("sha256:")), "{v}");
    assert_eq!(v["verified_suite_hash"], suite_row["content_hash"], "{v}\n{suite_row}");
    let shown = text(&hssv(&["controller", "show", "lifecycle-hinf@1", "--server", &s.url]));
    assert!(shown.contains(v["verified_suite_hash"].as_str().unwrap()), "{shown}");
    // Verified is not yet approved.
    let r = s.post("/api/v1/runs", &json!({"name": "rig-verified", "source": script})).await;
    let p = assert_problem(&r, 422, "controller_not_approved");
    assert!(p.to_string().contains("is verified"), "{p}");

    // An operator's override flies a verified version before its approval, with the reason
    // as a warning event.
    let reason = "bench check before the approval";
    let over =
        run_id(&s.submit("rig-override", &script, json!({"controller_override_reason": reason})).await);
    let run = s.wait_final(over, WAIT).await;
    assert_eq!(run["status"], "done", "{run}");
    let warned = run["events"].as_array().unwrap().iter().any(|e| {
        e["level"] == "warning"
            && e["message"].as_str().is_some_and(|m| m.contains(reason) && m.contains("verified"))
    });
    assert!(warned, "{}", run["events"]);
    emu.wait_safe();

    // 5. An operator approves it.
    let o = hssv(&["controller", "approve", "lifecycle-hinf@1", "--server", &s.url]);
    assert!(o.status.success(), "{}", text(&o));
    let v = state(&s, "lifecycle-hinf@1").await;
    assert_eq!((v["state"].as_str(), v["approved_by"].as_str()), (Some("approved"), Some("local")), "{v}");
    let listed = text(&hssv(&["controller", "list", "--server", &s.url]));
    assert!(listed.contains("lifecycle-hinf@1") && listed.contains("approved"), "{listed}");

    // 6. A rig run against the emulator flies it.
    let flown = run_id(&s.submit("rig-approved", &script, json!({})).await);
    let run = s.wait_final(flown, WAIT).await;
    assert_eq!(run["status"], "done", "{run}");
    assert_eq!(run["controller_hash"], v["hash"], "{run}");
    let events = run["events"].as_array().unwrap();
    assert!(
        events.iter().any(|e| e["message"].as_str().is_some_and(|m| m.starts_with("gate: "))),
        "{events:?}"
    );
    emu.wait_safe();

    // An override never flies a draft: it stands in for an approval, not a verification.
    let mut other: Value = serde_json::from_str(stored["source"].to_string().as_str()).unwrap();
    other["name"] = json!("lifecycle-draft");
    other["outer_kp"] = json!(1.9);
    let up = s.post("/api/v1/controllers", &other).await;
    assert_eq!(up.status, 201, "{}", up.text());
    let draft = rig_script("lifecycle-vehicle@1", "lifecycle-draft@1");
    let body =
        json!({"name": "rig-override-draft", "source": draft, "controller_override_reason": "bench check"});
    let p = assert_problem(&s.post("/api/v1/runs", &body).await, 422, "controller_not_approved");
    assert!(p.to_string().contains("an override flies only a verified version"), "{p}");

    // A failed suite with the approved version revokes it: refused again, counted in /metrics.
    let o = hssv(&["regress", &fail, "--server", &s.url, "--controller", "lifecycle-hinf@1"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let v = state(&s, "lifecycle-hinf@1").await;
    assert_eq!(v["state"], "failed_verification", "{v}");
    assert!(v["approved_by"].is_null() && v["failed_suite_id"].is_i64(), "{v}");
    let r = s.post("/api/v1/runs", &json!({"name": "rig-revoked", "source": script})).await;
    let p = assert_problem(&r, 422, "controller_not_approved");
    assert!(p.to_string().contains("failed_verification"), "{p}");
    let metrics = s.get("/metrics").await.text();
    assert!(metrics.contains("hssv_controller_versions{state=\"failed_verification\"} 1"), "{metrics}");
    // Approval needs a verified version.
    let r = s.post("/api/v1/controllers/lifecycle-hinf@1/approve", &json!({})).await;
    assert_problem(&r, 409, "not_verified");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn presets_fly_by_configuration_and_bad_ids_are_named() {
    let s = Server::start("controller_presets");
    let v = state(&s, "reference").await;
    assert_eq!(
        (v["state"].as_str(), v["origin"].as_str(), v["rig_ready"].as_bool()),
        (Some("approved"), Some("preset"), Some(true)),
        "{v}"
    );
    let r = s.get("/api/v1/controllers/nothing@3/state").await;
    assert_problem(&r, 404, "not_found");
    let r = s.get("/api/v1/controllers/nothing@x/state").await;
    assert_problem(&r, 400, "invalid_request");
    // Weights that violate an assumption are a 422 naming it.
    let r = s
        .post(
            "/api/v1/controllers/design",
            &json!({"vehicle": "tunnel-scale-2015", "weights": {"sample_time_s": 0.025, "outer_kp": 2.0, "pade_order": 2, "w1": {"m": 2.0, "omega_rad_s": 3.0, "a": 0.01}}}),
        )
        .await;
    let p = assert_problem(&r, 422, "design_failed");
    assert!(p.to_string().contains("D12 has full column rank"), "{p}");
    let r = s
        .post(
            "/api/v1/controllers/design",
            &json!({"vehicle": "tunnel-scale-2015", "weights": {"sample_time_s": 0.025}}),
        )
        .await;
    assert!(r.status == 400 || r.status == 422, "{}", r.text());
}
