//! The OpenAPI document of the real `hssv serve`: it validates as OpenAPI 3
//! (`openapi-spec-validator`), every documented operation is routed, the API page is ours
//! and self-contained, a property-based run driven by the document (schemathesis, every
//! check) finds nothing, and a client generated from it is typed: every JSON body is a
//! named component with properties. (`server::api` tests that every route is
//! documented and that the document's public operations are the policy's.)
//!
//! The Python tools are installed by `scripts/test-all`; without them these checks say so
//! and pass, except under CI (`CI` set), where a missing tool fails.

use crate::support::last_lines;
use crate::support::server as server_support;

use serde_json::Value;
use server_support::{Server, fresh_dir};
use std::process::{Command, Stdio};
use std::time::Duration;

/// A tool the test needs is missing: fail under CI, else say so and skip that check.
fn missing(what: &str) {
    crate::support::tool_missing("server_openapi", &format!("{what} is missing"));
}

fn python_has(module: &str) -> bool {
    Command::new("python3")
        .args(["-c", &format!("import {module}")])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// A stand-in value for a path parameter of the given schema type.
fn stand_in(schema: &Value) -> &'static str {
    if schema["type"] == "integer" { "999999" } else { "no-such-thing" }
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_document_validates_and_every_operation_in_it_is_routed() {
    let dir = fresh_dir("openapi_doc");
    let (s, _) = Server::start_auth_in(&dir, &[]);
    let anon = s.client_with("");
    let r = anon.get("/api/v1/openapi.json").await.unwrap();
    assert_eq!(r.status, 200);
    let doc = r.json().unwrap();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."), "{}", doc["openapi"]);

    let file = dir.join("openapi.json");
    std::fs::write(&file, &r.body).unwrap();
    if python_has("openapi_spec_validator") {
        let out = Command::new("python3")
            .args([
                "-c",
                "import json, sys\nfrom openapi_spec_validator import validate\nvalidate(json.load(open(sys.argv[1])))\nprint('valid')",
            ])
            .arg(&file)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "the document does not validate:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    } else {
        missing("python3 with openapi-spec-validator");
    }

    let mut operations = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            let mut url = path.clone();
            for p in op["parameters"].as_array().into_iter().flatten().filter(|p| p["in"] == "path") {
                url = url.replace(&format!("{{{}}}", p["name"].as_str().unwrap()), stand_in(&p["schema"]));
            }
            let body = op["requestBody"].is_object().then(|| ("application/json", b"{}".to_vec()));
            let reply = s.client.send(&method.to_uppercase(), &url, body).await.unwrap();
            let problem = reply.json().ok();
            let unrouted = reply.status == 405
                || (reply.status == 404
                    && problem
                        .as_ref()
                        .and_then(|p| p["message"].as_str())
                        .is_some_and(|m| m.starts_with("no route")));
            assert!(!unrouted, "{method} {url} is documented but not routed: {}", reply.text());
            assert!(reply.status < 500, "{method} {url}: {}", reply.text());
            operations += 1;
        }
    }
    assert!(operations >= 25, "{operations} operations");

    // The interactive page is ours: it reads the document and loads nothing from elsewhere.
    let page = anon.get("/api/docs").await.unwrap();
    assert_eq!(page.status, 200);
    let html = page.text();
    assert!(html.contains("/api/v1/openapi.json") && html.contains("Authorization"), "{html}");
    assert!(
        !html.contains("<script src") && !html.contains("https://") && !html.contains("<link"),
        "self-contained"
    );
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_property_based_run_driven_by_the_document_finds_no_server_error() {
    if !python_has("schemathesis") {
        missing("python3 with schemathesis");
        return;
    }
    let dir = fresh_dir("openapi_fuzz");
    // Fuzzing is many quick requests: the rate limit is not what is tested here.
    let (s, token) =
        Server::start_auth_in(&dir, &["[limits]", "rate_per_s = 100000.0", "rate_burst = 100000.0", "[agents]", "claim_wait_max_s = 0.5"]);
    // Something to find: a stored scenario, a finished run with its recording, a campaign.
    let done =
        server_support::run_id(&s.submit("seeded", server_support::SHORT, serde_json::json!({})).await);
    s.wait_final(done, Duration::from_secs(60)).await;
    let sweep = format!("sweep(\"seed\", 1..=2); {}", server_support::SHORT);
    s.submit("seeded_sweep", &sweep, serde_json::json!({})).await;
    let mut cmd = Command::new("python3");
    let config = server_support::root().join("tests/fixtures/schemathesis.toml");
    cmd.args(["-m", "schemathesis.cli", "--config-file"])
        .arg(&config)
        .arg("run")
        .arg(format!("{}/api/v1/openapi.json", s.url))
        .args(["-H", &format!("Authorization: Bearer {token}")])
        // Every check, positive and negative data: a schema-valid request is never rejected,
        // a schema-invalid one never accepted, no 5xx, every answer matches its schema.
        .args(["--checks", "all", "--mode", "all", "--max-examples", "15", "--seed", "7", "--no-color"])
        .args(["--phases", "examples,coverage,fuzzing", "--generation-database", "none", "--workers", "2"])
        .arg("--continue-on-failure")
        // Revoking the token the run uses would only turn the rest into 401s; the live and
        // Foxglove endpoints are WebSocket upgrades (server_live.rs and foxglove.rs drive them).
        .args(["--exclude-operation-id", "tokens_revoke", "--exclude-operation-id", "live_upgrade"])
        .args(["--exclude-operation-id", "foxglove_upgrade"])
        // Telemetry frames are NDJSON, which schemathesis cannot serialise (tests/it/agents.rs
        // relays them to viewers).
        .args(["--exclude-operation-id", "agents_telemetry"])
        .current_dir(&dir);
    let (status, report) = run_until(cmd, Duration::from_secs(600), &dir.join("schemathesis.txt"));
    assert!(status.success(), "schemathesis found problems ({status}):\n{report}\n{}", last_lines(&s.stderr(), 40));
    assert!(report.contains("passed"), "{report}");
    let err = s.stderr();
    assert!(!err.contains("panicked"), "the server panicked:\n{}", last_lines(&err, 40));
    assert_eq!(s.get("/api/v1/health").await.status, 200, "the server still answers");
}
}

/// Runs a command with its output in `out` (a pipe could fill and stall it), killing it
/// after `limit`; its status and output.
fn run_until(mut cmd: Command, limit: Duration, out: &std::path::Path) -> (std::process::ExitStatus, String) {
    let file = std::fs::File::create(out).unwrap();
    let mut child =
        cmd.stdin(Stdio::null()).stdout(file).stderr(Stdio::inherit()).spawn().expect("the tool starts");
    let status = server_support::wait_child(&mut child, limit)
        .unwrap_or_else(|| panic!("{cmd:?} did not finish within {limit:?}"));
    (status, std::fs::read_to_string(out).unwrap_or_default())
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_api_page_lists_the_documents_operations_in_a_browser() {
    let Some(chromium) = ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .into_iter()
        .find(|p| std::path::Path::new(p).exists())
    else {
        missing("chromium");
        return;
    };
    let dir = fresh_dir("openapi_page");
    let (s, _) = Server::start_auth_in(&dir, &[]);
    let doc = s.client_with("").get("/api/v1/openapi.json").await.unwrap().json().unwrap();
    let operations: usize =
        doc["paths"].as_object().unwrap().values().map(|p| p.as_object().unwrap().len()).sum();
    let mut cmd = Command::new(chromium);
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--no-first-run",
        "--virtual-time-budget=10000",
    ])
    .arg(format!("--user-data-dir={}", dir.join("profile").display()))
    .arg("--dump-dom")
    .arg(format!("{}/api/docs", s.url));
    let (status, dom) = run_until(cmd, Duration::from_secs(120), &dir.join("dom.html"));
    assert!(status.success(), "chromium: {status}");
    assert_eq!(dom.matches("<details>").count(), operations, "one entry per operation:\n{dom}");
    assert!(dom.contains("<code>/api/v1/runs/{id}/cancel</code>"), "{dom}");
    // No token typed yet: the page says what the server answered.
    assert!(dom.contains("unauthorized: this server needs an API token"), "{dom}");
}
}

/// Follows a `$ref` to its component.
fn resolve<'a>(doc: &'a Value, schema: &'a Value) -> &'a Value {
    match schema["$ref"].as_str() {
        Some(r) => {
            let name = r.strip_prefix("#/components/schemas/").expect("a component reference");
            &doc["components"]["schemas"][name]
        }
        None => schema,
    }
}

/// A schema a generator makes a type of: properties of its own, every branch of a
/// `oneOf`/`allOf` one too, never a bare `{"type": "object"}`.
fn assert_typed(doc: &Value, schema: &Value, at: &str) {
    let s = resolve(doc, schema);
    let branches = s["oneOf"].as_array().or_else(|| s["allOf"].as_array());
    match branches {
        Some(b) => {
            assert!(!b.is_empty(), "{at}: an empty composition");
            for (i, x) in b.iter().enumerate() {
                if resolve(doc, x)["type"] != "null" {
                    assert_typed(doc, x, &format!("{at}[{i}]"));
                }
            }
        }
        None => {
            let props = s["properties"].as_object();
            assert!(props.is_some_and(|p| !p.is_empty()), "{at} is not a typed object: {s}");
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_generated_from_the_document_is_typed() {
    let dir = fresh_dir("openapi_typed");
    let (s, _) = Server::start_auth_in(&dir, &[]);
    let doc = s.client_with("").get("/api/v1/openapi.json").await.unwrap().json().unwrap();
    let mut bodies = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            let at = format!("{method} {path}");
            for (status, resp) in op["responses"].as_object().unwrap() {
                let Some(schema) = resp["content"].get("application/json").map(|c| &c["schema"]) else {
                    continue;
                };
                assert!(
                    schema["$ref"].is_string(),
                    "{at} {status}: the answer is not a named component: {schema}"
                );
                assert_typed(&doc, schema, &format!("{at} {status}"));
                bodies += 1;
            }
            if let Some(schema) = op["requestBody"]["content"].get("application/json").map(|c| &c["schema"]) {
                // An optional body is `oneOf [null, $ref]`.
                let named = schema["$ref"].is_string()
                    || schema["oneOf"].as_array().is_some_and(|b| b.iter().any(|x| x["$ref"].is_string()));
                assert!(named, "{at}: the request body is not a named component: {schema}");
                assert_typed(&doc, schema, &format!("{at} request"));
                bodies += 1;
            }
        }
    }
    assert!(bodies >= 60, "{bodies} JSON bodies");
    let schemas = &doc["components"]["schemas"];
    // The closed lists are enums, the bounds are in the document.
    assert_eq!(schemas["RunStatus"]["enum"].as_array().map(Vec::len), Some(6), "{}", schemas["RunStatus"]);
    assert!(schemas["Verdict"]["enum"].as_array().is_some_and(|v| v.iter().any(|x| x == "not_set")));
    assert!(schemas["Role"]["enum"].is_array() && schemas["Order"]["enum"].is_array());
    assert_eq!(schemas["RunRequest"]["oneOf"].as_array().map(Vec::len), Some(2), "scenario_id or source");
    assert_eq!(schemas["StoredRunRequest"]["properties"]["scenario_id"]["minimum"], 1);
    assert_eq!(schemas["StoredRunRequest"]["properties"]["priority"]["maximum"], 1000);
    let runs = &doc["paths"]["/api/v1/runs"]["get"]["parameters"];
    let param =
        |name: &str| runs.as_array().unwrap().iter().find(|p| p["name"] == name).unwrap()["schema"].clone();
    assert_eq!(param("limit")["maximum"], 1000);
    assert_eq!(param("offset")["minimum"], 0);
    let points = &doc["paths"]["/api/v1/controllers/{id}/analysis"]["get"]["parameters"];
    let points = points.as_array().unwrap().iter().find(|p| p["name"] == "points").unwrap();
    assert_eq!(
        (points["schema"]["minimum"].clone(), points["schema"]["maximum"].clone()),
        (2.into(), 4000.into())
    );
    let live = &doc["paths"]["/api/v1/live"]["get"];
    assert!(live["responses"]["101"].is_object(), "the live endpoint is a WebSocket upgrade: {live}");
    assert!(
        live["parameters"].as_array().unwrap().iter().any(|p| p["name"] == "Upgrade" && p["in"] == "header")
    );

    // The files a run offers and the metrics are described as what they are, so a generated
    // client returns their bytes or text instead of nothing.
    let content = |path: &str, method: &str, status: &str, ty: &str| {
        let c = &doc["paths"][path][method]["responses"][status]["content"][ty]["schema"];
        assert!(c.is_object(), "{method} {path} {status}: no {ty} schema in {}", doc["paths"][path][method]);
        resolve(&doc, c).clone()
    };
    let mcap = content("/api/v1/runs/{id}/mcap", "get", "200", "application/octet-stream");
    assert_eq!((&mcap["type"], &mcap["format"]), (&"string".into(), &"binary".into()), "{mcap}");
    assert_eq!(content("/api/v1/runs/{id}/csv", "get", "200", "text/csv")["type"], "string");
    assert_eq!(content("/metrics", "get", "200", "text/plain; version=0.0.4")["type"], "string");
    // A vehicle goes as its TOML text or in JSON: generators that skip text/plain get the JSON form.
    let upload = &doc["paths"]["/api/v1/vehicles"]["post"]["requestBody"]["content"];
    assert_eq!(upload["text/plain"]["schema"]["type"], "string", "{upload}");
    let json_form = resolve(&doc, &upload["application/json"]["schema"]);
    assert_eq!(json_form["required"], serde_json::json!(["source"]), "{upload}");

    // A client reading the answers into the shared types: they parse.
    let health: api::Health = s.get("/api/v1/health").await.parse().unwrap();
    assert_eq!(health.status, "ok");
    let meta: api::Meta = s.get("/api/v1/meta").await.parse().unwrap();
    assert!(meta.final_run_statuses.contains(&api::RunStatus::Aborted));
    assert!(!meta.final_run_statuses.contains(&api::RunStatus::Running));
}
