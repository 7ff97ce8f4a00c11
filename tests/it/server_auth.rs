//! Access control of the real `hssv serve`: what each role may and may not do
//! over HTTP and the live WebSocket, tokens made and revoked by the CLI on the data folder
//! of a running server (taking effect at the next request), `/api/v1/me`, and `--no-auth`.

use crate::support::server as server_support;

use serde_json::{Value, json};
use server::client::Client;
use server_support::{SHORT, Server, assert_problem, fresh_dir, hssv_token, run_id};
use std::process::Command;
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(60);
/// Long enough to still be queued or running when cancelled.
const LONG: &str = "settle(0.5); pitch_to(deg(2.0)); hold(590.0);";

fn inline(name: &str, source: &str) -> Value {
    json!({"name": name, "source": source})
}

async fn submit_as(c: &Client, name: &str, source: &str) -> i64 {
    let r = c.post_json("/api/v1/runs", &inline(name, source)).await.unwrap();
    assert_eq!(r.status, 201, "{}", r.text());
    run_id(&r.json().unwrap())
}

async fn me(c: &Client) -> Value {
    let r = c.get("/api/v1/me").await.unwrap();
    assert_eq!(r.status, 200, "{}", r.text());
    r.json().unwrap()
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_role_may_do_its_own_and_is_refused_the_rest() {
    let dir = fresh_dir("auth_roles");
    let (s, _) = Server::start_auth_in(&dir, &["sim_slots = 1"]);
    let data = dir.join("data");
    let viewer = s.client_with(&hssv_token(&data, &["create", "--role", "viewer", "--name", "vic"]));
    let eng = s.client_with(&hssv_token(&data, &["create", "--role", "engineer", "--name", "eve"]));
    let eng2 = s.client_with(&hssv_token(&data, &["create", "--role", "engineer", "--name", "ed"]));
    let anon = s.client_with("");
    let op = &s.client;

    assert_eq!(me(op).await, json!({"name": "admin", "role": "operator", "auth": true, "permissions": api::Permission::ALL}));
    assert_eq!(me(&viewer).await["role"], "viewer");
    assert_eq!(me(&eng).await, json!({"name": "eve", "role": "engineer", "auth": true, "permissions": ["validate", "submit", "cancel_own", "upload_scenario", "upload_controller", "upload_vehicle", "write_note"]}));

    // Public pages answer anyone; everything else needs a token.
    for path in ["/", "/api/v1/health", "/api/v1/openapi.json", "/api/docs"] {
        assert_eq!(anon.get(path).await.unwrap().status, 200, "{path}");
    }
    for path in ["/api/v1/runs", "/api/v1/me", "/metrics", "/api/v1/queue", "/api/v1/no-such-route"] {
        assert_problem(&anon.get(path).await.unwrap(), 401, "unauthorized");
    }
    assert_problem(&anon.post_json("/api/v1/runs", &inline("x", SHORT)).await.unwrap(), 401, "unauthorized");
    let bad = s.client_with("hssv_0000");
    assert_problem(&bad.get("/api/v1/runs").await.unwrap(), 401, "unauthorized");
    let raw = anon.send("GET", "/api/v1/runs", None).await.unwrap();
    assert_problem(&raw, 401, "unauthorized");

    // Viewers read, and nothing more.
    assert_eq!(viewer.get("/api/v1/runs").await.unwrap().status, 200);
    assert_eq!(viewer.get("/metrics").await.unwrap().status, 200);
    let refused = viewer.post_json("/api/v1/runs", &inline("v", SHORT)).await.unwrap();
    let p = assert_problem(&refused, 403, "forbidden");
    assert!(p["message"].as_str().unwrap().contains("engineer"), "{p}");
    let ctl = json!({"name": "x"});
    assert_problem(&viewer.post_json("/api/v1/controllers", &ctl).await.unwrap(), 403, "forbidden");
    assert_problem(
        &viewer.post_json("/api/v1/validate", &inline("v", SHORT)).await.unwrap(),
        403,
        "forbidden",
    );
    assert_problem(&viewer.get("/api/v1/tokens").await.unwrap(), 403, "forbidden");

    // Engineers queue runs and cancel their own, not others'; the rig is for operators.
    let blocker = submit_as(&eng, "blocker", LONG).await;
    let mine = submit_as(&eng, "mine", SHORT).await;
    let theirs = submit_as(&eng2, "theirs", SHORT).await;
    let run = s.get(&format!("/api/v1/runs/{mine}")).await.json().unwrap();
    assert_eq!(run["owner"], "eve", "{run}");
    let r = eng.post_json(&format!("/api/v1/runs/{theirs}/cancel"), &json!({})).await.unwrap();
    let p = assert_problem(&r, 403, "forbidden");
    assert!(p["message"].as_str().unwrap().contains("'ed'"), "{p}");
    assert_problem(
        &viewer.post_json(&format!("/api/v1/runs/{mine}/cancel"), &json!({})).await.unwrap(),
        403,
        "forbidden",
    );
    let r = eng.post_json(&format!("/api/v1/runs/{mine}/cancel"), &json!({})).await.unwrap();
    assert_eq!(r.status, 200, "{}", r.text());
    let rig = json!({"name": "rigrun", "source": SHORT, "backend": "rig"});
    let r = eng.post_json("/api/v1/runs", &rig).await.unwrap();
    let p = assert_problem(&r, 403, "forbidden");
    assert!(p["message"].as_str().unwrap().contains("rig"), "{p}");
    assert_problem(&eng.get("/api/v1/tokens").await.unwrap(), 403, "forbidden");
    assert_problem(
        &eng.post_json("/api/v1/tokens", &json!({"role": "operator"})).await.unwrap(),
        403,
        "forbidden",
    );

    // Operators cancel anyone's run and manage tokens over the API.
    let r = op.post_json(&format!("/api/v1/runs/{theirs}/cancel"), &json!({})).await.unwrap();
    assert_eq!(r.status, 200, "{}", r.text());
    let r = op.post_json(&format!("/api/v1/runs/{blocker}/cancel"), &json!({})).await.unwrap();
    assert!(r.status == 200 || r.status == 202, "{}", r.text());
    let made = op.post_json("/api/v1/tokens", &json!({"role": "viewer", "name": "kiosk"})).await.unwrap();
    assert_eq!(made.status, 201, "{}", made.text());
    let made = made.json().unwrap();
    let kiosk = s.client_with(made["token"].as_str().unwrap());
    assert_eq!(me(&kiosk).await["name"], "kiosk");
    let dup = op.post_json("/api/v1/tokens", &json!({"role": "viewer", "name": "kiosk"})).await.unwrap();
    assert_problem(&dup, 409, "name_taken");
    let bad_role = op.post_json("/api/v1/tokens", &json!({"role": "admin"})).await.unwrap();
    assert_problem(&bad_role, 422, "invalid_request");
    let list = op.get("/api/v1/tokens").await.unwrap().json().unwrap();
    let names: Vec<&str> =
        list["tokens"].as_array().unwrap().iter().map(|t| t["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["admin", "vic", "eve", "ed", "kiosk"], "{list}");
    assert!(!list.to_string().contains(made["token"].as_str().unwrap()), "a listing never shows a token");
    let r = op.send("DELETE", "/api/v1/tokens/kiosk", None).await.unwrap();
    assert_eq!(r.status, 200, "{}", r.text());
    assert_problem(&kiosk.get("/api/v1/runs").await.unwrap(), 401, "unauthorized");
    assert_problem(&op.send("DELETE", "/api/v1/tokens/kiosk", None).await.unwrap(), 404, "not_found");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_live_websocket_checks_the_token_at_connect() {
    let dir = fresh_dir("auth_ws");
    let (s, _) = Server::start_auth_in(&dir, &[]);
    let viewer_token = hssv_token(&dir.join("data"), &["create", "--role", "viewer"]);

    let refused = s.client_with("").live("status=true").await.err().expect("no token, no socket").to_string();
    assert!(refused.contains("401") && refused.contains("unauthorized"), "{refused}");
    let refused = s.client_with("hssv_bad").live("status=true").await.err().unwrap().to_string();
    assert!(refused.contains("401"), "{refused}");

    // The header (CLI, tests) and `?token=` (browsers) both let a viewer watch.
    let deadline = tokio::time::Instant::now() + WAIT;
    let mut by_header = s.client_with(&viewer_token).live("status=true").await.unwrap();
    assert_eq!(by_header.next_before(deadline).await.unwrap().unwrap()["type"], "subscribed");
    let mut by_query = s.client_with("").live(&format!("status=true&token={viewer_token}")).await.unwrap();
    assert_eq!(by_query.next_before(deadline).await.unwrap().unwrap()["type"], "subscribed");
    let id = run_id(&s.submit("watched", SHORT, json!({})).await);
    let status = loop {
        let m = by_query.next_before(deadline).await.unwrap().expect("a status message");
        if m["type"] == "status" {
            break m;
        }
    };
    assert_eq!(status["run"], id, "{status}");
    by_header.close().await;
    by_query.close().await;
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_revoked_by_the_cli_is_refused_at_the_next_request() {
    let dir = fresh_dir("auth_revoke");
    let (s, _) = Server::start_auth_in(&dir, &[]);
    let data = dir.join("data");
    let eng = s.client_with(&hssv_token(&data, &["create", "--role", "engineer", "--name", "eng1"]));
    assert_eq!(eng.get("/api/v1/runs").await.unwrap().status, 200);
    let listed = hssv_token(&data, &["list", "--json"]);
    let listed: Value = serde_json::from_str(&listed).unwrap();
    let eng1 = listed.as_array().unwrap().iter().find(|t| t["name"] == "eng1").unwrap();
    assert!(eng1["last_used_at"].is_string(), "use is noted: {eng1}");
    assert!(eng1["revoked_at"].is_null());

    // Another process writes the revocation; no wait, no restart.
    let said = hssv_token(&data, &["revoke", "eng1"]);
    assert!(said.contains("revoked"), "{said}");
    assert_problem(&eng.get("/api/v1/runs").await.unwrap(), 401, "unauthorized");
    assert!(eng.live("status=true").await.is_err(), "nor may it open the live socket");
    // A new token may take the name again.
    let again = s.client_with(&hssv_token(&data, &["create", "--role", "engineer", "--name", "eng1"]));
    assert_eq!(me(&again).await["name"], "eng1");
    let text = hssv_token(&data, &["list"]);
    assert!(text.contains("3 tokens, 2 live"), "{text}");
    let out = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["token", "revoke", "nobody", "--data"])
        .arg(&data)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no live token"), "{out:?}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_auth_everyone_is_the_local_operator_on_loopback_only() {
    let s = Server::start("auth_none");
    assert_eq!(me(&s.client).await, json!({"name": "local", "role": "operator", "auth": false, "permissions": api::Permission::ALL}));
    let id = run_id(&s.submit("local", SHORT, json!({})).await);
    assert_eq!(s.get(&format!("/api/v1/runs/{id}")).await.json().unwrap()["owner"], "local");

    let dir = fresh_dir("auth_none_public");
    let out = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["serve", "--no-auth", "--bind", "0.0.0.0:0", "--data"])
        .arg(dir.join("data"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--no-auth is refused") && err.contains("loopback"), "{err}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_first_start_without_tokens_says_how_to_make_one() {
    let dir = fresh_dir("auth_first");
    std::fs::write(dir.join("admin.token"), "hssv_not_created").unwrap();
    let (s, _) = Server::start_auth_in(&dir, &[]);
    let deadline = std::time::Instant::now() + WAIT;
    while !s.stderr().contains("hssv token create --role operator") {
        assert!(std::time::Instant::now() < deadline, "no hint on stderr: {}", s.stderr());
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_problem(&s.get("/api/v1/runs").await, 401, "unauthorized");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_cli_clients_take_their_token_from_hssv_token() {
    let dir = fresh_dir("auth_cli_env");
    let (s, _) = Server::start_auth_in(&dir, &[]);
    let viewer = hssv_token(&dir.join("data"), &["create", "--role", "viewer", "--name", "cli"]);
    let runs = |token: Option<&str>| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_hssv"));
        c.args(["runs", "list", "--server", &s.url]).env_remove("HSSV_TOKEN");
        if let Some(t) = token {
            c.env("HSSV_TOKEN", t);
        }
        c.output().unwrap()
    };
    let out = runs(Some(&viewer));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("0 of 0 runs"));
    let out = runs(None);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unauthorized (401)"), "{out:?}");
    let file = dir.join("s.rhai");
    std::fs::write(&file, SHORT).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["submit", "--server", &s.url])
        .arg(&file)
        .env("HSSV_TOKEN", &viewer)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("forbidden (403)"), "{out:?}");
}
}
