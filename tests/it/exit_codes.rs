//! The exit codes every command shares (0 pass, 1 fail or inconclusive, 2 bad input,
//! 3 environment), as docs/commands.md tabulates them: a server, database or rig socket that
//! cannot be reached or bound is the environment's fault (3), a malformed URL or file the input's (2).

use crate::support::server::{Server, fresh_dir, hssv_token, root};
use std::path::PathBuf;
use std::process::{Command, Output};

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(args)
        .current_dir(root())
        .env_remove("HSSV_TOKEN")
        .env_remove("HSSV_SERVER")
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// A loopback port nothing listens on (bound, then released).
fn closed_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

#[test]
fn help_states_the_exit_codes() {
    let out = hssv(&["--help"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let help = text(&out);
    for part in
        ["Exit codes: 0 pass", "1 fail or inconclusive", "2 bad input", "3 environment", "docs/commands.md"]
    {
        assert!(help.contains(part), "--help lacks {part:?}:\n{help}");
    }
    // The one table of them, a row per code.
    let doc = std::fs::read_to_string(root().join("docs/commands.md")).unwrap();
    for row in ["| 0 | pass", "| 1 | fail or inconclusive", "| 2 | bad input", "| 3 | environment"] {
        assert!(doc.contains(row), "docs/commands.md's exit-code table lacks {row:?}");
    }
}

#[test]
fn an_unreachable_server_is_exit_3_and_a_bad_url_exit_2() {
    let url = format!("http://127.0.0.1:{}", closed_port());
    let scenario = "scenarios/regression/delay_150ms.rhai";
    assert!(root().join(scenario).is_file(), "the scenario the test submits exists");
    for args in [
        vec!["runs", "list", "--server", url.as_str()],
        vec!["runs", "show", "1", "--server", url.as_str()],
        vec!["submit", scenario, "--server", url.as_str()],
        vec!["controller", "list", "--server", url.as_str()],
        vec!["session", "report", "1", "--server", url.as_str()],
        vec!["regress", "scenarios/regression", "--server", url.as_str()],
    ] {
        let out = hssv(&args);
        assert_eq!(out.status.code(), Some(3), "{args:?}: {}", text(&out));
        assert!(text(&out).contains("cannot reach the server"), "{args:?}: {}", text(&out));
    }
    for args in [vec!["runs", "list", "--server", "ftp://127.0.0.1"], vec!["submit", "no/such/file.rhai"]] {
        let out = hssv(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", text(&out));
    }
}

#[test]
fn an_unreachable_database_is_exit_3_and_a_bad_database_url_exit_2() {
    let dir = fresh_dir("exit_codes_database");
    let data = dir.join("data");
    let data = data.to_str().unwrap();
    let down = format!("postgres://nobody@127.0.0.1:{}/hssv", closed_port());
    for args in [
        vec!["serve", "--bind", "127.0.0.1:0", "--data", data, "--database", down.as_str()],
        vec!["token", "list", "--data", data, "--database", down.as_str()],
    ] {
        let out = hssv(&args);
        assert_eq!(out.status.code(), Some(3), "{args:?}: {}", text(&out));
        assert!(text(&out).contains("cannot open the database"), "{args:?}: {}", text(&out));
    }
    let out = hssv(&["token", "list", "--data", data, "--database", "mysql://x"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(text(&out).contains("mysql://x"), "{}", text(&out));
}

/// A scenario written for the test (a short nonlinear flight, judged by `expect`).
fn scenario(dir: &std::path::Path, name: &str, expect: &str) -> String {
    let path = dir.join(name);
    std::fs::write(
        &path,
        format!("backend(\"nonlinear\");\nsettle(0.5);\npitch_to(deg(5.0));\nhold(1.0);\n{expect}\n"),
    )
    .unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn a_pass_is_exit_0_a_fail_exit_1_and_a_broken_scenario_exit_2() {
    let dir = fresh_dir("exit_codes_verdicts");
    let pass = scenario(&dir, "pass.rhai", "expect(\"overshoot_pct_max\", \"<\", 1000.0);");
    let fail = scenario(&dir, "fail.rhai", "expect(\"overshoot_pct_max\", \"<\", 0.0001);");
    let broken = dir.join("broken.rhai");
    std::fs::write(&broken, "pitch_to(deg(5.0);\n").unwrap();
    let broken = broken.to_str().unwrap();
    for (args, code) in [
        (vec!["run", pass.as_str()], 0),
        (vec!["check", pass.as_str()], 0),
        (vec!["run", fail.as_str()], 1),
        (vec!["check", broken], 2),
        (vec!["run", broken], 2),
        (vec!["run", pass.as_str(), "--set", "no_such.name=1"], 2),
        (vec!["run", "--no-such-flag", pass.as_str()], 2),
    ] {
        let out = hssv(&args);
        assert_eq!(out.status.code(), Some(code), "{args:?}: {}", text(&out));
    }
}

#[test]
fn an_sqlite_file_that_cannot_be_opened_is_exit_3() {
    let dir = fresh_dir("exit_codes_sqlite");
    // A file where the database's folder should be: neither it nor the data folder can be made.
    let file = dir.join("a-file");
    std::fs::write(&file, "").unwrap();
    let data = dir.join("data");
    let url = format!("sqlite://{}", file.join("hssv.db").display());
    let out = hssv(&["token", "list", "--data", data.to_str().unwrap(), "--database", &url]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(text(&out).contains("cannot open the database"), "{}", text(&out));
    let out = hssv(&["token", "list", "--data", file.join("data").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(text(&out).contains("data folder"), "{}", text(&out));
}

#[test]
fn a_rig_socket_that_cannot_be_bound_is_exit_3() {
    // The emulated rig's RDT port, held by another socket.
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let out = hssv(&[
        "rig-emulator",
        "--host",
        "127.0.0.1",
        "--rdt-port",
        &port,
        "--link-port",
        "0",
        "--http-port",
        "0",
        "--exit-after-s",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(text(&out).contains("RDT port"), "{}", text(&out));
    drop(taken);
}

/// A fresh folder `name` holding a short rig plan, `rig.rhai`.
fn rig_plan(name: &str) -> (PathBuf, PathBuf) {
    let dir = fresh_dir(name);
    let rig = dir.join("rig.rhai");
    std::fs::write(&rig, "backend(\"rig\");\nsettle(0.5);\nhold(1.0);\n").unwrap();
    (dir, rig)
}

/// A `[rig]` section whose transducer and flight computer are loopback ports nothing listens
/// on (bound, then released), each given up after 300 ms.
fn unreachable_rig() -> Vec<String> {
    let udp = || std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let (rdt, link) = (udp(), udp());
    [
        "[rig.transducer]".to_string(),
        "host = \"127.0.0.1\"".into(),
        format!("port = {rdt}"),
        "bind = \"127.0.0.1:0\"".into(),
        "connect_timeout_ms = 300".into(),
        "[rig.link]".into(),
        "host = \"127.0.0.1\"".into(),
        format!("port = {link}"),
        "bind = \"127.0.0.1:0\"".into(),
        "connect_timeout_ms = 300".into(),
    ]
    .into()
}

crate::support::server::both! {
#[test]
fn a_rig_run_that_cannot_reach_its_rig_is_exit_3_and_one_with_no_rig_exit_2() {
    let (dir, rig) = rig_plan("exit_codes_rig_unreachable");
    let rig = rig.to_str().unwrap();
    // Flown by the server's own worker: the run ends `error`, its class the environment's.
    let lines = unreachable_rig();
    let s = Server::start_in(&dir, &lines.iter().map(String::as_str).collect::<Vec<_>>());
    let out = hssv(&["submit", rig, "--server", &s.url, "--watch"]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    let listed = hssv(&["runs", "list", "--server", &s.url, "--json"]);
    let runs: serde_json::Value = serde_json::from_slice(&listed.stdout).unwrap_or_default();
    let run = &runs["runs"][0];
    assert_eq!(run["verdict"], "error", "{run}");
    assert_eq!(run["error_class"], "environment", "{run}");
    assert!(run["error"].as_str().is_some_and(|e| e.contains("within 300 ms")), "{run}");
    // A server with no rig configured refuses to fly it: the input's fault, exit 2.
    let bare = Server::start("exit_codes_rig_none");
    let out = hssv(&["submit", rig, "--server", &bare.url, "--watch"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
}
}

crate::support::server::both! {
#[test]
fn a_rig_run_an_agent_cannot_fly_for_want_of_its_rig_is_exit_3_through_the_server() {
    let (dir, rig) = rig_plan("exit_codes_rig_agent");
    let lines = unreachable_rig();
    let mut config = lines.clone();
    config.extend(["[agents]".to_string(), "remote_rig = true".into(), "embedded_sims = false".into()]);
    let (s, operator) = Server::start_auth_in(&dir, &config.iter().map(String::as_str).collect::<Vec<_>>());
    let agent_token = hssv_token(&dir.join("data"), &["create", "--role", "agent", "--name", "rig-agent"]);
    // The agent's rig file: the same rig, its `[rig]` sections at the top level.
    let rig_file = dir.join("tunnel.toml");
    std::fs::write(&rig_file, lines.iter().map(|l| l.replace("[rig.", "[")).collect::<Vec<_>>().join("\n")).unwrap();
    let log = std::fs::File::create(dir.join("agent.log")).unwrap();
    let mut agent = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["agent", "--server", &s.url, "--name", "rig-agent", "--slots", "0", "--rig"])
        .arg(&rig_file)
        .arg("--work-dir")
        .arg(dir.join("work"))
        .env("HSSV_TOKEN", &agent_token)
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(["submit", rig.to_str().unwrap(), "--server", &s.url, "--watch"])
        .current_dir(root())
        .env("HSSV_TOKEN", &operator)
        .output()
        .unwrap();
    let _ = agent.kill();
    let _ = agent.wait();
    let agent_log = std::fs::read_to_string(dir.join("agent.log")).unwrap_or_default();
    assert_eq!(out.status.code(), Some(3), "{}\nagent:\n{agent_log}", text(&out));
    assert!(text(&out).contains("error"), "{}", text(&out));
}
}
