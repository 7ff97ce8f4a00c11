//! The nightly suite in the server, end to end against the real `hssv serve`: the
//! `[schedule]` firing on the test clock (not before its time, exactly once), stored suite
//! runs with the metric that moved when the controller is degraded, a bad cron expression
//! refused at start-up, and `hssv regress --server` giving the local run's verdicts.

use crate::support::server as server_support;

use serde_json::{Value, json};
use server_support::{Server, assert_problem, fresh_dir};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;
use tokio::time::Instant;

const WAIT: Duration = Duration::from_secs(60);

const STEP: &str = r#"describe("one 5° step and back");
settle(1.0);
pitch_to(deg(5.0));  hold(2.0);
pitch_to(deg(0.0));  hold(1.0);
expect("overshoot_pct_max", "<", 200.0);
"#;

const GUST: &str = r#"describe("a 1° gust at 1 Hz for 2 s");
settle(0.5);
gust_on(1.0, deg(1.0));  hold(2.0);  gust_off();  hold(0.5);
"#;

/// A robustness entry on `step`, so robust cases go through the server too.
const CONFIG: &str = r#"{
  "format": "hssv-regression-baseline", "version": 1,
  "scenarios": { "step": { "robust": { "seeds": 3, "perturb": { "vehicle.fin_cl_alpha": [-0.1, 0.1] } } } }
}"#;

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).env_remove("HSSV_TOKEN").output().expect("hssv runs")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A two-scenario suite in `dir/suite` with a baseline written by the local run.
fn suite(dir: &Path) -> PathBuf {
    let d = dir.join("suite");
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("step.rhai"), STEP).unwrap();
    std::fs::write(d.join("gust.rhai"), GUST).unwrap();
    std::fs::write(d.join("baseline.json"), CONFIG).unwrap();
    let out = hssv(&["regress", s(&d), "--update-baseline"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    d
}

/// Outer gain ×3 (2.0 → 6.0) in `step`.
fn degrade(suite: &Path) {
    let src = STEP.replace("settle(1.0);", "set(\"controller.outer_kp\", 6.0);\nsettle(1.0);");
    std::fs::write(suite.join("step.rhai"), src).unwrap();
}

async fn clock(s: &Server, body: Value) -> Value {
    let r = s.post("/api/v1/test/clock", &body).await;
    assert_eq!(r.status, 200, "{}", r.text());
    r.json().unwrap()
}

/// Waits until the schedule has acted on the clock's current reading.
async fn schedule_has_looked(s: &Server) {
    let deadline = Instant::now() + WAIT;
    loop {
        let c = s.get("/api/v1/test/clock").await.json().unwrap();
        if c["schedule_seen_ms"] == c["now_ms"] {
            return;
        }
        assert!(Instant::now() < deadline, "the schedule did not look at the clock: {c}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

async fn suites(s: &Server) -> Value {
    let r = s.get("/api/v1/suites").await;
    assert_eq!(r.status, 200, "{}", r.text());
    r.json().unwrap()
}

/// Polls a suite run until it has ended.
async fn wait_suite(s: &Server, id: i64) -> Value {
    let deadline = Instant::now() + WAIT;
    loop {
        let v = s.get(&format!("/api/v1/suites/{id}")).await.json().unwrap();
        if v["status"] != "running" {
            return v;
        }
        assert!(Instant::now() < deadline, "suite run {id} did not end: {v}");
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_schedule_fires_once_at_its_time_and_a_degraded_controller_fails_naming_the_metric() {
    let dir = fresh_dir("suites_schedule");
    let suite = suite(&dir);
    let reports = dir.join("reports");
    let cfg = [
        "test_clock = true".to_string(),
        "[schedule]".into(),
        "cron = \"0 2 * * *\"".into(),
        format!("suite = {:?}", s(&suite)),
        format!("report = {:?}", s(&reports)),
    ];
    let s = Server::start_in(&dir, &cfg.iter().map(String::as_str).collect::<Vec<_>>());

    // Just before 02:00, and half a minute on: nothing yet.
    let c = clock(&s, json!({"set": "2030-01-01T01:59:00Z"})).await;
    assert_eq!(c["now"], "2030-01-01T01:59:00.000Z");
    schedule_has_looked(&s).await;
    clock(&s, json!({"advance_s": 30})).await;
    schedule_has_looked(&s).await;
    assert_eq!(suites(&s).await["total"], 0, "not before its time");

    // Past 02:00: the suite runs, once, as ordinary runs, and passes unchanged.
    clock(&s, json!({"advance_s": 60})).await;
    schedule_has_looked(&s).await;
    let list = suites(&s).await;
    assert_eq!(list["total"], 1, "{list}");
    let id = list["suites"][0]["id"].as_i64().unwrap();
    assert_eq!(list["suites"][0]["trigger"], "schedule");
    assert_eq!(list["suites"][0]["scheduled_at"], "2030-01-01T02:00:00.000Z");
    assert_eq!(list["suites"][0]["started_at"], "2030-01-01T02:00:30.000Z", "the test clock's time");
    let done = wait_suite(&s, id).await;
    assert_eq!(done["status"], "passed", "{done}");
    assert_eq!(done["total"], 3, "step, step robust, gust: {done}");
    assert_eq!(done["failed"], 0);
    assert!(done["failures"].as_array().unwrap().is_empty(), "{done}");
    let cases = done["cases"].as_array().unwrap();
    assert!(cases.iter().all(|c| c["passed"] == true), "{done}");
    let step = cases.iter().find(|c| c["name"] == "step").unwrap();
    assert!(step["metrics"]["overshoot_pct_max"].is_number(), "{step}");
    assert_eq!(done["runs"].as_array().unwrap().len(), 1 + 3 + 1, "nominal step, 3 robust, gust");
    let run = done["runs"][0].as_i64().unwrap();
    let r = s.get(&format!("/api/v1/runs/{run}")).await.json().unwrap();
    assert_eq!(r["status"], "done", "a suite case is an ordinary run: {r}");
    assert_eq!(r["artifact"]["complete"], true, "with its recording: {r}");
    assert!(
        reports.join(format!("suite-{id}.junit.xml")).is_file()
            && reports.join(format!("suite-{id}.html")).is_file()
    );

    // Ten more minutes, and a jump past the next night: still the one suite run.
    clock(&s, json!({"advance_s": 600})).await;
    schedule_has_looked(&s).await;
    clock(&s, json!({"set": "2030-01-02T03:00:00Z"})).await;
    schedule_has_looked(&s).await;
    assert_eq!(suites(&s).await["total"], 1, "exactly once; a jump skips");

    // Outer gain ×3, triggered now: failed, with the metric that moved and its numbers.
    degrade(&suite);
    let r = s.post("/api/v1/suites", &json!({})).await;
    assert_eq!(r.status, 202, "{}", r.text());
    let id = r.json().unwrap()["id"].as_i64().unwrap();
    let done = wait_suite(&s, id).await;
    assert_eq!(done["status"], "failed", "{done}");
    assert_eq!(done["trigger"], "manual");
    let f = done["failures"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["metric"] == "overshoot_pct_max" && f["kind"] == "regression")
        .unwrap_or_else(|| panic!("overshoot_pct_max named: {done}"));
    assert_eq!(f["scenario"], "step");
    let (m, b) = (f["measured"].as_f64().unwrap(), f["baseline"].as_f64().unwrap());
    assert!(m > b, "the overshoot grew: {f}");
    assert!(f["bound"].as_str().unwrap().starts_with("±max(3, 15%)"), "{f}");
    let gust = done["cases"].as_array().unwrap().iter().find(|c| c["name"] == "gust").unwrap();
    assert_eq!(gust["passed"], true, "the other scenario still passes: {gust}");
    let list = suites(&s).await;
    assert_eq!(list["suites"][0]["status"], "failed", "the list shows the failing night first: {list}");
    assert!(
        list["suites"][0]["failures"].as_array().unwrap().iter().any(|f| f["metric"] == "overshoot_pct_max")
    );
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_a_schedule_or_test_clock_the_endpoints_refuse_clearly() {
    let s = Server::start("suites_refuse");
    assert_problem(&s.post("/api/v1/test/clock", &json!({"advance_s": 1})).await, 403, "test_clock_off");
    assert_problem(&s.get("/api/v1/test/clock").await, 403, "test_clock_off");
    assert_problem(&s.post("/api/v1/suites", &json!({})).await, 409, "no_suite");
    assert_problem(&s.post("/api/v1/suites", &json!({"trigger": "weekly"})).await, 400, "invalid_request");
    assert_problem(&s.post("/api/v1/suites", &json!([1])).await, 400, "invalid_request");
    assert_problem(
        &s.post("/api/v1/suites", &json!({"trigger": "manual", "dir": "/etc"})).await,
        400,
        "invalid_request",
    );
    let bad = json!({"trigger": "cli", "name": "x", "status": "great", "cases": []});
    assert_problem(&s.post("/api/v1/suites", &bad).await, 422, "invalid_request");
    let bad = json!({"trigger": "cli", "name": "x", "status": "passed", "cases": [{"name": "a", "scenario": "a",
        "kind": "run", "verdict": "pass", "time_s": 0.1, "metrics": {}, "run_ids": [99], "failures": []}]});
    assert_problem(&s.post("/api/v1/suites", &bad).await, 404, "not_found");
    assert_problem(&s.get("/api/v1/suites/7").await, 404, "not_found");
    assert_problem(&s.get("/api/v1/suites/x").await, 400, "invalid_request");
    assert_problem(&s.get("/api/v1/suites?limit=0").await, 400, "invalid_request");
    assert_eq!(suites(&s).await["total"], 0);
}
}

#[test]
fn a_bad_cron_expression_is_a_clear_startup_error() {
    let dir = fresh_dir("suites_bad_cron");
    for (cfg, says) in [
        ("[schedule]\ncron = \"61 2 * * *\"\n", "cron '61 2 * * *': minute 61 is outside 0-59"),
        ("[schedule]\ncron = \"0 2 * *\"\n", "has 4 fields, not 5"),
        ("[schedule]\ncron = \"0 2 * * *\"\nsuite = \"/nowhere/at/all\"\n", "is not a folder of scenarios"),
    ] {
        std::fs::write(dir.join("bad.toml"), cfg).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_hssv"))
            .args([
                "serve",
                "--bind",
                "127.0.0.1:0",
                "--config",
                s(&dir.join("bad.toml")),
                "--data",
                s(&dir.join("data")),
            ])
            .current_dir(server_support::root())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{}", text(&out));
        assert!(text(&out).contains(says), "want '{says}' in: {}", text(&out));
        assert!(out.stdout.is_empty(), "it never listened: {}", text(&out));
    }
}

/// (name, failure messages' first words) of each JUnit test case, in order.
fn junit_cases(xml: &str) -> Vec<(String, Vec<String>)> {
    assert!(xml.starts_with("<?xml") && xml.contains("<testsuites") && xml.contains("<testsuite "), "{xml}");
    xml.split("<testcase ")
        .skip(1)
        .map(|c| {
            let name = c.split("name=\"").nth(1).and_then(|n| n.split('"').next()).unwrap().to_string();
            let body = c.split("</testcase>").next().unwrap();
            let fails = body
                .split("<failure message=\"")
                .skip(1)
                .map(|f| f.split([' ', '"']).next().unwrap().to_string())
                .collect();
            (name, fails)
        })
        .collect()
}

/// Each case's line of the summary: its verdict and name (times differ).
fn verdict_lines(out: &Output) -> Vec<String> {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.starts_with("PASS") || l.starts_with("FAIL") || l.starts_with("ERROR"))
        .map(|l| match l.split_once(": ") {
            // The summary: verdict and counts, without the time.
            Some((v, rest)) if !v.contains(' ') => {
                format!("{v}: {}", rest.split(" in ").next().unwrap_or(rest))
            }
            _ => l.rsplit_once(" (").map_or(l, |(a, _)| a).to_string(),
        })
        .collect()
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn regress_through_a_server_gives_the_local_verdicts_and_junit() {
    let dir = fresh_dir("suites_cli");
    let suite = suite(&dir);
    let srv = Server::start_in(&dir, &[]);
    for degraded in [false, true] {
        if degraded {
            degrade(&suite);
        }
        let (lx, rx) = (dir.join("local.xml"), dir.join("server.xml"));
        let local = hssv(&["regress", s(&suite), "--junit", s(&lx)]);
        let remote = hssv(&["regress", s(&suite), "--server", &srv.url, "--junit", s(&rx)]);
        let want = if degraded { 1 } else { 0 };
        assert_eq!(local.status.code(), Some(want), "{}", text(&local));
        assert_eq!(remote.status.code(), Some(want), "{}", text(&remote));
        assert_eq!(verdict_lines(&remote), verdict_lines(&local), "{}\n---\n{}", text(&remote), text(&local));
        let (lj, rj) = (std::fs::read_to_string(&lx).unwrap(), std::fs::read_to_string(&rx).unwrap());
        assert_eq!(junit_cases(&rj), junit_cases(&lj));
        assert_eq!(junit_cases(&rj).len(), 3);
        if degraded {
            let step = junit_cases(&rj).into_iter().find(|c| c.0 == "step").unwrap();
            assert!(step.1.contains(&"overshoot_pct_max".to_string()), "{step:?}");
        }
        assert!(text(&remote).contains("stored as suite run"), "{}", text(&remote));
    }
    let list = suites(&srv).await;
    assert_eq!(list["total"], 2, "{list}");
    let (failed, passed) = (&list["suites"][0], &list["suites"][1]);
    assert_eq!((&passed["trigger"], &passed["status"]), (&json!("cli"), &json!("passed")), "{list}");
    assert_eq!(failed["status"], "failed", "{list}");
    assert!(
        failed["failures"].as_array().unwrap().iter().any(|f| f["metric"] == "overshoot_pct_max"),
        "{list}"
    );
    let detail = srv.get(&format!("/api/v1/suites/{}", failed["id"])).await.json().unwrap();
    assert_eq!(detail["runs"].as_array().unwrap().len(), 5, "the cases' runs are linked: {detail}");
}
}
