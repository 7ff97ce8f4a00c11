//! The exit codes every command shares (0 pass, 1 fail or inconclusive, 2 bad input,
//! 3 environment), as `hssv --help` states them: a server or database that cannot be
//! reached is the environment's fault (3), a malformed URL or file the input's (2).

use crate::support::server::{fresh_dir, root};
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
    for part in ["Exit codes: 0 pass", "1 fail or inconclusive", "2 bad input", "3 environment"] {
        assert!(help.contains(part), "--help lacks {part:?}:\n{help}");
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
