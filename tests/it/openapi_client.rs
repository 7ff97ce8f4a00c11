//! A client generated from the real server's OpenAPI document covers every route: the test
//! fetches `/api/v1/openapi.json`, generates a typed Python client from it with
//! openapi-python-client (`tests/openapi-client/config.yaml`), and
//! `tests/openapi-client/call_every_route.py` calls every operation the document lists with it,
//! each answering with its documented status and a body parsed into the documented type (the
//! named component for JSON, bytes for the MCAP file, text for CSV, HTML and `/metrics`).
//!
//! The generator is installed by `scripts/test-all`; without it the test says so and passes,
//! except under CI (`CI` set), where it fails.

use crate::support::server as server_support;

use serde_json::json;
use server_support::{Server, fresh_dir, run_ids};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// The generator's PyPI package, as `scripts/test-all` pins it.
const GENERATOR: &str = "openapi-python-client";

/// Runs `cmd` with its output in `out` (a pipe could fill and stall it), killed after `limit`;
/// whether it succeeded, and its output.
fn run_until(mut cmd: Command, limit: Duration, out: &Path) -> (bool, String) {
    let file = std::fs::File::create(out).unwrap();
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(file.try_clone().unwrap())
        .stderr(file)
        .spawn()
        .unwrap_or_else(|e| panic!("{cmd:?} does not start: {e}"));
    let status = server_support::wait_child(&mut child, limit)
        .unwrap_or_else(|| panic!("{cmd:?} did not finish within {limit:?}"));
    (status.success(), std::fs::read_to_string(out).unwrap_or_default())
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_generated_from_the_document_calls_every_route() {
    let has_generator = Command::new("python3")
        .args(["-c", "import openapi_python_client"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !has_generator {
        crate::support::tool_missing("openapi_client", &format!("python3 with {GENERATOR} is missing"));
        return;
    }
    let dir = fresh_dir("openapi_client");
    let wait = crate::support::budget(Duration::from_secs(120));

    // Two finished runs of one campaign, flown by the server's own workers; then the same
    // store served without them, so a run the script submits waits for its hand-made agent.
    let (mut s, token) = Server::start_auth_in(&dir, &["test_clock = true"]);
    let scenario = "client-sweep";
    let sweep = format!("sweep(\"seed\", [1, 2]); {}", server_support::SHORT);
    let submitted = s.submit(scenario, &sweep, json!({})).await;
    let runs = run_ids(&submitted);
    for id in &runs {
        let run = s.wait_final(*id, wait).await;
        assert_eq!(run["status"], "done", "{run}");
    }
    s.terminate(wait);
    let (s, _) =
        Server::start_auth_in(&dir, &["test_clock = true", "[agents]", "embedded_sims = false"]);

    let r = s.client_with("").get("/api/v1/openapi.json").await.unwrap();
    assert_eq!(r.status, 200, "{}", r.text());
    let doc = r.json().unwrap();
    let operations: usize =
        doc["paths"].as_object().unwrap().values().map(|p| p.as_object().unwrap().len()).sum();
    let document = dir.join("openapi.json");
    std::fs::write(&document, &r.body).unwrap();

    let root = server_support::root();
    let generated = dir.join("client");
    std::fs::create_dir_all(&generated).unwrap();
    let mut generate = Command::new("python3");
    generate
        .args(["-m", "openapi_python_client", "generate", "--meta", "none", "--path"])
        .arg(&document)
        .arg("--output-path")
        .arg(generated.join("hssv_client"))
        .arg("--config")
        .arg(root.join("tests/openapi-client/config.yaml"))
        .current_dir(&generated);
    let (ok, log) = run_until(generate, wait, &dir.join("generate.txt"));
    assert!(ok, "{GENERATOR} failed:\n{log}");
    // The generator says which endpoints it leaves out; none may be.
    assert!(!log.contains("Endpoint will not be generated"), "{GENERATOR} left out an endpoint:\n{log}");

    let context = dir.join("context.json");
    let ctx = json!({
        "url": s.url, "token": token, "runs": runs, "campaign": submitted["campaign"]["id"],
        "scenario": scenario, "root": root,
    });
    std::fs::write(&context, ctx.to_string()).unwrap();
    let mut script = Command::new("python3");
    script
        .arg(root.join("tests/openapi-client/call_every_route.py"))
        .arg(&document)
        .arg(&generated)
        .arg(&context)
        .current_dir(&dir);
    let (ok, report) = run_until(script, crate::support::budget(Duration::from_secs(300)), &dir.join("calls.txt"));
    let err = s.stderr();
    assert!(ok, "the generated client's calls failed:\n{report}\n{}", &err[err.len().saturating_sub(4000)..]);
    assert!(
        report.contains(&format!("{operations} of {operations} operations called")),
        "{operations} operations in the document:\n{report}"
    );
    assert!(!err.contains("panicked"), "the server panicked:\n{err}");
    // The run the script flew as an agent was stored with the recording it uploaded.
    let list = s.get("/api/v1/runs?limit=20").await.json().unwrap();
    let stored = list["runs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["scenario"]["name"] == "client-agent-run")
        .unwrap_or_else(|| panic!("no run of the script's agent: {list}"));
    assert_eq!(stored["status"], "done", "{stored}");
    let id = stored["id"].as_i64().unwrap();
    let mcap = s.get(&format!("/api/v1/runs/{id}/mcap")).await;
    assert_eq!(mcap.status, 200, "{}", mcap.text());
    assert!(mcap.body.starts_with(b"\x89MCAP0\r\n"), "the uploaded recording is served back");
}
}
