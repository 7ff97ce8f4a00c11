//! The REST API end to end against the real `hssv serve`: submit → run → verdict →
//! MCAP download and CSV; scenarios and their versions; sweeps as campaigns; uploaded
//! controllers; cancel; the queue; and every endpoint's bad input as a JSON 4xx.

use crate::support::server as server_support;

use serde_json::{Value, json};
use server_support::{SHORT, Server, assert_problem, run_id};
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(60);

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_submitted_run_gets_a_verdict_metrics_checks_and_a_readable_recording() {
    let s = Server::start("api_submit");
    let page = s.get("/").await;
    assert_eq!(page.status, 200);
    assert!(page.text().contains("hssv submit") && page.text().contains("curl"), "{}", page.text());
    let health = s.get("/api/v1/health").await.json().unwrap();
    assert_eq!(health["status"], "ok");
    assert_eq!(health["schema_version"], server::store::schema_version_known());

    let src = format!("{SHORT}\nexpect(\"overshoot_pct_max\", \"<\", 50.0);");
    let sub = s.submit("first", &src, json!({})).await;
    assert_eq!(sub["scenario"]["name"], "first");
    assert_eq!(sub["scenario"]["version"], 1);
    assert!(sub["campaign"].is_null());
    let id = run_id(&sub);
    let run = s.wait_final(id, WAIT).await;
    assert_eq!(run["status"], "done", "{run}");
    assert_eq!(run["verdict"], "pass", "{run}");
    assert_eq!(run["vehicle"], "tunnel-scale-2015");
    assert!(run["controller_hash"].as_str().is_some_and(|h| h.starts_with("fnv1a64:")), "{run}");
    assert!(run["metrics"]["overshoot_pct_max"].is_number(), "{run}");
    let all = run["checks"].as_array().unwrap();
    // The built-in envelope's checks are stored beside the script's, and passed.
    let envelope: Vec<&serde_json::Value> = all.iter().filter(|c| c["kind"] == "envelope").collect();
    assert!(!envelope.is_empty() && envelope.iter().all(|c| c["verdict"] == "pass"), "{run}");
    let checks: Vec<&serde_json::Value> = all.iter().filter(|c| c["kind"] != "envelope").collect();
    assert_eq!(checks.len(), 1, "{run}");
    assert_eq!(checks[0]["verdict"], "pass");
    assert!(
        checks[0]["measured"].is_number() && checks[0]["bound"].as_str().unwrap().contains("50"),
        "{run}"
    );
    assert_eq!(checks[0]["at"], "2:1", "{run}");
    let events: Vec<&str> =
        run["events"].as_array().unwrap().iter().filter_map(|e| e["message"].as_str()).collect();
    assert!(events.contains(&"queued") && events.contains(&"running"), "{events:?}");
    assert_eq!(run["artifact"]["complete"], true, "{run}");

    let mcap = s.get(&format!("/api/v1/runs/{id}/mcap")).await;
    assert_eq!(mcap.status, 200);
    assert_eq!(mcap.header("x-hssv-complete"), Some("true"));
    assert_eq!(mcap.body.len() as i64, run["artifact"]["bytes"].as_i64().unwrap());
    let path = std::env::temp_dir().join(format!("hssv-api-{}.mcap", std::process::id()));
    std::fs::write(&path, &mcap.body).unwrap();
    let rec = record::read(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert!(rec.complete);
    assert_eq!(rec.metadata["run"]["scenario"], "first");
    assert_eq!(rec.metadata["results"]["verdict"], "pass");

    let csv = s.get(&format!("/api/v1/runs/{id}/csv")).await;
    assert_eq!(csv.status, 200, "{}", csv.text());
    let text = csv.text();
    let header = text.lines().next().unwrap();
    assert!(header.starts_with("t_s,") && header.contains("theta_deg"), "{header}");
    assert_eq!(text.lines().count(), 1 + 301, "1.5 s at 200 Hz plus the header");
    let topic = header.split(',').nth(1).unwrap().rsplit_once('.').unwrap().0.to_string();
    let one = s.get(&format!("/api/v1/runs/{id}/csv?channels={topic}.theta_deg")).await;
    assert_eq!(one.text().lines().next().unwrap(), format!("t_s,{topic}.theta_deg"));

    // Listing and filters.
    let list = s.get("/api/v1/runs?status=done&verdict=pass").await.json().unwrap();
    assert_eq!(list["total"], 1);
    assert_eq!(list["runs"][0]["id"], id);
    assert_eq!(s.get("/api/v1/runs?verdict=fail").await.json().unwrap()["total"], 0);
    assert_eq!(s.get("/api/v1/runs?since=2000-01-01&until=2999-01-01").await.json().unwrap()["total"], 1);
    assert_eq!(s.get("/api/v1/runs?until=2000-01-01T00:00:00Z").await.json().unwrap()["total"], 0);
    let sc = sub["scenario"]["id"].as_i64().unwrap();
    assert_eq!(s.get(&format!("/api/v1/runs?scenario={sc}")).await.json().unwrap()["total"], 1);
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scenarios_keep_versions_by_content_and_run_by_id() {
    let s = Server::start("api_scenarios");
    let a = s.post("/api/v1/scenarios", &json!({"name": "steps", "source": SHORT})).await;
    assert_eq!(a.status, 201, "{}", a.text());
    let a = a.json().unwrap();
    assert_eq!(a["version"], 1);
    let again = s.post("/api/v1/scenarios", &json!({"name": "steps", "source": SHORT})).await;
    assert_eq!(again.status, 200);
    assert_eq!(again.json().unwrap()["version"], 1);
    let v2_src = "settle(0.5); pitch_to(deg(3.0)); hold(1.0);";
    let b = s.post("/api/v1/scenarios", &json!({"name": "steps", "source": v2_src})).await.json().unwrap();
    assert_eq!(b["version"], 2);
    assert_eq!(b["id"], a["id"]);
    assert_ne!(b["content_hash"], a["content_hash"]);

    let id = a["id"].as_i64().unwrap();
    let got = s.get(&format!("/api/v1/scenarios/{id}")).await.json().unwrap();
    assert_eq!(got["version"], 2);
    assert_eq!(got["source"], v2_src);
    assert_eq!(got["all_versions"].as_array().unwrap().len(), 2);
    let v1 = s.get(&format!("/api/v1/scenarios/{id}?version=1")).await.json().unwrap();
    assert_eq!(v1["source"], SHORT);
    let list = s.get("/api/v1/scenarios").await.json().unwrap();
    assert_eq!(list["total"], 1);

    // Run version 1 by id; the run records the version it ran.
    let r = s.post("/api/v1/runs", &json!({"scenario_id": id, "version": 1})).await;
    assert_eq!(r.status, 201, "{}", r.text());
    let run = s.wait_final(run_id(&r.json().unwrap()), WAIT).await;
    assert_eq!(run["scenario"]["version"], 1);
    assert_eq!(run["verdict"], "pass");
    // An inline source under the same name is the next version (or a known one).
    let inline = s.submit("steps", v2_src, json!({})).await;
    assert_eq!(inline["scenario"]["version"], 2);

    let ok = s.post("/api/v1/validate", &json!({"source": SHORT})).await;
    assert_eq!(ok.status, 200, "{}", ok.text());
    let ok = ok.json().unwrap();
    assert_eq!(ok["valid"], true);
    assert_eq!(ok["plan"]["duration_s"], 1.5);
    assert!(ok["summary"].as_str().unwrap().contains("pitch_to"), "{ok}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sweep_is_a_campaign_with_one_run_per_point() {
    let s = Server::start("api_sweep");
    let src = format!("{SHORT}\nsweep(\"controller.outer_kp\", [1.5, 2.0, 2.5]);");
    let sub = s.submit("kp_sweep", &src, json!({"overrides": {"seed": 7}})).await;
    let campaign = sub["campaign"]["id"].as_i64().expect("a campaign");
    let runs = sub["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3);
    for (i, r) in runs.iter().enumerate() {
        assert_eq!(r["index"], i);
        assert_eq!(r["params"]["controller.outer_kp"], [1.5, 2.0, 2.5][i]);
    }
    for r in runs {
        let run = s.wait_final(r["id"].as_i64().unwrap(), WAIT).await;
        assert_eq!(run["status"], "done");
        assert_eq!(run["seed"], 7);
        assert_eq!(run["campaign_id"], campaign);
    }
    let listed = s.get(&format!("/api/v1/runs?campaign={campaign}&order=asc")).await.json().unwrap();
    assert_eq!(listed["total"], 3);
    let idx: Vec<i64> =
        listed["runs"].as_array().unwrap().iter().map(|r| r["sweep_index"].as_i64().unwrap()).collect();
    assert_eq!(idx, [0, 1, 2]);
    assert_eq!(listed["runs"][2]["params"]["controller.outer_kp"], 2.5);
    let c = s.get(&format!("/api/v1/campaigns/{campaign}")).await.json().unwrap();
    assert_eq!(c["run_count"], 3);
    assert_eq!(c["finished"], 3);
    assert_eq!(c["axes"][0]["name"], "controller.outer_kp");
    assert!(c["verdict"].is_string(), "{c}");
    assert_eq!(s.get("/api/v1/campaigns").await.json().unwrap()["total"], 1);
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_uploaded_controller_is_stored_by_hash_analysed_and_run_by_name() {
    let s = Server::start("api_controllers");
    let text = std::fs::read_to_string(
        server_support::root().join("runner/model/presets/controllers/reference.json"),
    )
    .unwrap();
    let mut c: Value = serde_json::from_str(&text).unwrap();
    c["name"] = json!("stiffer");
    c["outer_kp"] = json!(2.4);
    let body = serde_json::to_vec(&c).unwrap();
    let up =
        s.client.send("POST", "/api/v1/controllers", Some(("application/json", body.clone()))).await.unwrap();
    assert_eq!(up.status, 201, "{}", up.text());
    let up = up.json().unwrap();
    let hash = up["hash"].as_str().unwrap().to_string();
    assert!(up["analysis"].is_object(), "{up}");
    let again = s.client.send("POST", "/api/v1/controllers", Some(("application/json", body))).await.unwrap();
    assert_eq!(again.status, 200);
    assert_eq!(again.json().unwrap()["hash"], hash.as_str());

    let list = s.get("/api/v1/controllers").await.json().unwrap();
    let names: Vec<&str> =
        list["controllers"].as_array().unwrap().iter().filter_map(|c| c["name"].as_str()).collect();
    assert!(names.contains(&"reference") && names.contains(&"stiffer"), "{names:?}");
    let one = s.get(&format!("/api/v1/controllers/{hash}")).await.json().unwrap();
    assert_eq!(one["name"], "stiffer");
    assert!(one["analysis"].is_object());
    let preset = s.get("/api/v1/controllers/reference").await.json().unwrap();
    assert_eq!(preset["origin"], "preset");
    assert!(preset["analysis"].is_object(), "{preset}");

    let sub = s.submit("with_stiffer", &format!("controller(\"stiffer\");\n{SHORT}"), json!({})).await;
    let run = s.wait_final(run_id(&sub), WAIT).await;
    assert_eq!(run["status"], "done", "{run}");
    assert_eq!(run["controller_hash"], hash.as_str(), "the run records exactly which controller ran");
    assert_eq!(run["controller"], "stiffer");

    let v = s.get("/api/v1/vehicles").await.json().unwrap();
    assert_eq!(v["vehicles"][0]["name"], "tunnel-scale-2015");
    let one = s.get("/api/v1/vehicles/tunnel-scale-2015").await.json().unwrap();
    assert!(one["config"].is_object());
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_stops_a_running_run_and_removes_a_queued_one() {
    let dir = server_support::fresh_dir("api_cancel");
    let s = Server::start_in(&dir, &["sim_slots = 1"]);
    let long = "settle(0.5); pitch_to(deg(2.0)); hold(590.0);";
    let a = run_id(&s.submit("long", long, json!({})).await);
    let b = run_id(&s.submit("short", SHORT, json!({})).await);
    s.wait_run(a, WAIT, |v| v["status"] == "running").await;
    let q = s.get("/api/v1/queue").await.json().unwrap();
    assert_eq!(q["running"][0]["id"], a, "{q}");
    assert_eq!(q["queued"][0]["id"], b, "{q}");
    assert_eq!(q["slots"]["sim"]["limit"], 1);

    let cb = s.post(&format!("/api/v1/runs/{b}/cancel"), &json!({})).await;
    assert_eq!(cb.status, 200, "{}", cb.text());
    let rb = s.get(&format!("/api/v1/runs/{b}")).await.json().unwrap();
    assert_eq!(rb["status"], "cancelled");
    assert!(rb["started_at"].is_null());

    let ca = s.post(&format!("/api/v1/runs/{a}/cancel"), &json!({})).await;
    assert_eq!(ca.status, 202, "{}", ca.text());
    let ra = s.wait_final(a, WAIT).await;
    assert_eq!(ra["status"], "cancelled", "{ra}");
    assert_eq!(ra["verdict"], "aborted", "{ra}");
    assert!(ra["artifact"]["bytes"].as_i64().unwrap() > 0, "the stopped run keeps its recording");
    let again = s.post(&format!("/api/v1/runs/{a}/cancel"), &json!({})).await;
    assert_problem(&again, 409, "not_cancellable");
    // A priority run jumps the queue of its kind.
    let low = run_id(&s.submit("low", long, json!({})).await);
    let _blocker = s.wait_run(low, WAIT, |v| v["status"] == "running").await;
    let p0 = run_id(&s.submit("p0", SHORT, json!({})).await);
    let p5 = run_id(&s.submit("p5", SHORT, json!({"priority": 5})).await);
    let q = s.get("/api/v1/queue").await.json().unwrap();
    let order: Vec<i64> = q["queued"].as_array().unwrap().iter().map(|r| r["id"].as_i64().unwrap()).collect();
    assert_eq!(order, [p5, p0], "{q}");
    s.post(&format!("/api/v1/runs/{low}/cancel"), &json!({})).await;
    let f5 = s.wait_final(p5, WAIT).await;
    let f0 = s.wait_final(p0, WAIT).await;
    assert!(f5["started_at"].as_str() <= f0["started_at"].as_str(), "{f5} {f0}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_endpoint_answers_bad_input_with_a_json_4xx() {
    let s = Server::start("api_bad_input");
    let c = &s.client;
    let raw = |body: &str| Some(("application/json", body.as_bytes().to_vec()));

    // Submissions.
    assert_problem(&c.send("POST", "/api/v1/runs", raw("{not json")).await.unwrap(), 400, "invalid_json");
    assert_problem(&c.send("POST", "/api/v1/runs", raw("")).await.unwrap(), 400, "invalid_json");
    assert_problem(&s.post("/api/v1/runs", &json!({})).await, 400, "invalid_request");
    assert_problem(&s.post("/api/v1/runs", &json!({"source": 5})).await, 422, "invalid_request");
    assert_problem(
        &s.post("/api/v1/runs", &json!({"source": SHORT, "colour": "red"})).await,
        422,
        "invalid_request",
    );
    assert_problem(
        &s.post("/api/v1/runs", &json!({"source": SHORT, "scenario_id": 1})).await,
        400,
        "invalid_request",
    );
    assert_problem(&s.post("/api/v1/runs", &json!({"scenario_id": 999})).await, 404, "not_found");
    assert_problem(
        &s.post("/api/v1/runs", &json!({"source": SHORT, "backend": "warp"})).await,
        422,
        "invalid_request",
    );
    let bad_set = json!({"source": SHORT, "overrides": {"vehicle.no_such_field": 1.0}});
    assert_problem(&s.post("/api/v1/runs", &bad_set).await, 422, "invalid_override");
    assert_problem(
        &s.post("/api/v1/runs", &json!({"source": SHORT, "priority": 5000})).await,
        400,
        "invalid_request",
    );
    assert_problem(
        &s.post("/api/v1/runs", &json!({"source": SHORT, "name": "../escape"})).await,
        400,
        "invalid_request",
    );
    let path_vehicle = json!({"source": format!("vehicle(\"/etc/passwd.toml\");\n{SHORT}")});
    assert_problem(&s.post("/api/v1/runs", &path_vehicle).await, 400, "invalid_request");
    let path_ctrl = json!({"source": format!("controller(\"/etc/x.json\");\n{SHORT}")});
    assert_problem(&s.post("/api/v1/runs", &path_ctrl).await, 400, "invalid_request");
    let syntax = s
        .post("/api/v1/runs", &json!({"source": "settle(2.0);\npitch_to(deg(5.0));\n    hold(-4.0);\n"}))
        .await;
    let v = assert_problem(&syntax, 422, "invalid_script");
    assert_eq!(v["errors"][0]["line"], 3, "{v}");
    assert_eq!(v["errors"][0]["column"], 5, "{v}");
    let limits =
        s.post("/api/v1/runs", &json!({"source": "settle(1.0);\npitch_to(20.0);\nhold(1.0);\n"})).await;
    let v = assert_problem(&limits, 422, "invalid_script");
    assert_eq!(v["errors"][0]["line"], 2, "{v}");
    let big = format!("{{\"source\": \"{}\"}}", "x".repeat(1_200_000));
    assert_problem(&c.send("POST", "/api/v1/runs", raw(&big)).await.unwrap(), 413, "payload_too_large");
    assert_eq!(s.get("/api/v1/runs").await.json().unwrap()["total"], 0, "no bad submission was stored");

    // Validation.
    assert_problem(&c.send("POST", "/api/v1/validate", raw("[1,")).await.unwrap(), 400, "invalid_json");
    let v = assert_problem(
        &s.post("/api/v1/validate", &json!({"source": "settle(1.0);\nhold(\"x\");"})).await,
        422,
        "invalid_script",
    );
    assert_eq!(v["errors"][0]["line"], 2, "{v}");
    assert_problem(&c.send("POST", "/api/v1/validate", raw(&big)).await.unwrap(), 413, "payload_too_large");

    // Scenarios.
    assert_problem(&s.post("/api/v1/scenarios", &json!({"source": SHORT})).await, 422, "invalid_request");
    assert_problem(
        &s.post("/api/v1/scenarios", &json!({"name": "a b", "source": SHORT})).await,
        400,
        "invalid_request",
    );
    assert_problem(
        &s.post("/api/v1/scenarios", &json!({"name": "x", "source": "hold("})).await,
        422,
        "invalid_script",
    );
    assert_problem(&s.get("/api/v1/scenarios/abc").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/scenarios/999").await, 404, "not_found");
    assert_problem(&s.get("/api/v1/scenarios?limit=0").await, 400, "invalid_request");

    // Runs.
    assert_problem(&s.get("/api/v1/runs?status=bogus").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/runs?verdict=great").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/runs?since=yesterday").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/runs?limit=100000").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/runs?offset=-1").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/runs?campaign=x").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/runs?stauts=done").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/runs/999").await, 404, "not_found");
    assert_problem(&s.get("/api/v1/runs/abc").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/runs/-3").await, 400, "invalid_request");
    assert_problem(&s.post("/api/v1/runs/999/cancel", &json!({})).await, 404, "not_found");
    assert_problem(&s.get("/api/v1/runs/999/mcap").await, 404, "not_found");
    assert_problem(&s.get("/api/v1/runs/999/csv").await, 404, "not_found");
    let id = run_id(&s.submit("ok", SHORT, json!({})).await);
    s.wait_final(id, WAIT).await;
    // A channel the recording does not have is not found (the name is well formed).
    assert_problem(&s.get(&format!("/api/v1/runs/{id}/csv?channels=/nope")).await, 404, "not_found");
    assert_problem(&s.get(&format!("/api/v1/runs/{id}/csv?channels=/events.nope")).await, 404, "not_found");
    assert_problem(&s.get(&format!("/api/v1/runs/{id}/csv?fields=x")).await, 400, "invalid_request");

    // Campaigns, vehicles, controllers, queue, live, routes.
    assert_problem(&s.get("/api/v1/campaigns/999").await, 404, "not_found");
    assert_problem(&s.get("/api/v1/campaigns/zero").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/vehicles/submarine").await, 404, "not_found");
    assert_problem(
        &c.send("POST", "/api/v1/controllers", raw("{\"name\":")).await.unwrap(),
        400,
        "invalid_json",
    );
    assert_problem(&s.post("/api/v1/controllers", &json!({"name": "x"})).await, 422, "invalid_controller");
    assert_problem(
        &c.send("POST", "/api/v1/controllers", raw(&big)).await.unwrap(),
        413,
        "payload_too_large",
    );
    assert_problem(&s.get("/api/v1/controllers/nobody").await, 404, "not_found");
    assert_problem(&s.get("/api/v1/controllers/reference?vehicle=boat").await, 404, "not_found");
    assert_problem(&s.get("/api/v1/live").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/live?run=abc").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/nothing").await, 404, "not_found");
    assert_problem(&c.send("DELETE", "/api/v1/runs", None).await.unwrap(), 405, "method_not_allowed");
    assert_problem(&c.send("PUT", "/api/v1/queue", None).await.unwrap(), 405, "method_not_allowed");
    assert!(!s.stderr().contains("internal error"), "{}", s.stderr());
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn recording_policies_store_what_they_say_and_campaigns_keep_their_statistics() {
    let s = Server::start("api_policy");
    let sweep = "sweep(\"seed\", [1, 2, 3]);";
    let passing = format!("{SHORT}\n{sweep}\nexpect(\"overshoot_pct_max\", \"<\", 1000.0);");
    // An impossible bound a metric can take: no step settles its error to 1e-9 deg RMS.
    let failing = passing.replace("expect(\"overshoot_pct_max\", \"<\", 1000.0)", "expect(\"tracking_rms_deg\", \"<\", 0.000000001)");
    // (script, policy in the body or the script, which runs keep a recording)
    let cases = [
        (passing.clone(), json!({"record": "failures"}), false),
        (failing.clone(), json!({"record": "failures"}), true),
        (format!("record(\"none\");\n{failing}"), json!({}), false),
        (failing.clone(), json!({"record": "all"}), true),
        (passing.clone(), json!({}), true),
    ];
    for (i, (src, extra, recorded)) in cases.iter().enumerate() {
        let sub = s.submit(&format!("policy{i}"), src, extra.clone()).await;
        let campaign = sub["campaign"]["id"].as_i64().expect("a campaign");
        for r in sub["runs"].as_array().unwrap() {
            let id = r["id"].as_i64().unwrap();
            let run = s.wait_final(id, WAIT).await;
            assert_eq!(run["status"], "done", "{run}");
            // Metrics, checks and the verdict whatever the policy.
            assert!(run["metrics"]["overshoot_pct_max"].is_number(), "case {i}: {run}");
            let script = run["checks"].as_array().unwrap().iter().filter(|c| c["kind"] != "envelope").count();
            assert_eq!(script, 1, "case {i}: {run}");
            assert!(run["verdict"] == "pass" || run["verdict"] == "fail", "case {i}: {run}");
            assert_eq!(!run["artifact"].is_null(), *recorded, "case {i} ({extra}): {run}");
            let mcap = s.get(&format!("/api/v1/runs/{id}/mcap")).await;
            assert_eq!(mcap.status == 200, *recorded, "case {i}: {}", mcap.status);
        }
        // The last run's end stores the campaign's statistics.
        let st = s.get(&format!("/api/v1/campaigns/{campaign}/stats")).await;
        assert_eq!(st.status, 200);
        let st = st.json().unwrap();
        assert_eq!((st["campaign"].as_i64(), st["complete"].as_bool()), (Some(campaign), Some(true)), "{st}");
        assert_eq!(st["stats"]["runs"], 3);
        let check = &st["stats"]["checks"][0];
        let passed = if src.contains("0.000000001") { 0 } else { 3 };
        assert_eq!((check["passed"].as_u64(), check["runs"].as_u64()), (Some(passed), Some(3)), "{st}");
        let m = &st["stats"]["metrics"]["overshoot_pct_max"];
        assert_eq!(m["count"], 3, "{m}");
        assert!(m["min"].as_f64().unwrap() <= m["p50"].as_f64().unwrap(), "{m}");
        assert!(m["p50"].as_f64().unwrap() <= m["max"].as_f64().unwrap(), "{m}");
    }
    let bad = s.post("/api/v1/runs", &json!({"source": SHORT, "record": "sometimes"})).await;
    let p = assert_problem(&bad, 400, "invalid_request");
    assert!(p["message"].as_str().unwrap_or_default().contains("record: unknown recording policy"), "{p}");
    assert_problem(&s.get("/api/v1/campaigns/999/stats").await, 404, "not_found");
}
}
