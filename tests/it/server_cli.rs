//! `hssv submit` and `hssv runs` against the real `hssv serve`: exit code by verdict when
//! watching (0 pass, 1 fail, 2 error), progress and the verdict printed, a sweep watched
//! to its end, and the stored runs listed and shown.

use crate::support::server as server_support;

use server_support::{Server, fresh_dir};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).current_dir(server_support::root()).output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn script(dir: &Path, name: &str, body: &str) -> PathBuf {
    let p = dir.join(format!("{name}.rhai"));
    std::fs::write(&p, body).unwrap();
    p
}

server_support::both! {
#[test]
fn submit_watch_exits_by_verdict_and_runs_lists_and_shows() {
    let dir = fresh_dir("cli");
    let s = Server::start_in(&dir, &[]);
    let url = s.url.clone();
    let pass = script(
        &dir,
        "passes",
        "settle(0.5); pitch_to(deg(2.0)); hold(1.0);\nexpect(\"overshoot_pct_max\", \"<\", 50.0);",
    );
    let fail = script(
        &dir,
        "fails",
        "settle(0.5); pitch_to(deg(2.0)); hold(1.0);\nexpect(\"tracking_rms_deg\", \"<\", 0.000000001);",
    );
    let bad = script(&dir, "broken", "settle(0.5);\n  hold(-1.0);");

    let out = hssv(&["submit", pass.to_str().unwrap(), "--server", &url, "--watch"]);
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert_eq!(out.status.code(), Some(0), "{stdout}\n{stderr}");
    assert!(stdout.contains("run 1 of passes v1 queued"), "{stdout}");
    assert!(stdout.contains("verdict pass"), "{stdout}");
    assert!(stdout.contains("overshoot_pct_max"), "{stdout}");

    let out = hssv(&["submit", fail.to_str().unwrap(), "--server", &url, "--watch", "--set", "seed=3"]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}\n{}", text(&out.stderr));
    assert!(stdout.contains("verdict fail") && stdout.contains("seed 3"), "{stdout}");

    let out = hssv(&["submit", bad.to_str().unwrap(), "--server", &url]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("invalid_script") && stderr.contains("line 2, column 3"), "{stderr}");

    let out =
        hssv(&["submit", pass.to_str().unwrap(), "--server", &url, "--set", "vehicle.nonsense=1", "--watch"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("vehicle.nonsense"), "{}", text(&out.stderr));

    let sweep = script(
        &dir,
        "sweep",
        "settle(0.5); pitch_to(deg(2.0)); hold(1.0);\nsweep(\"controller.outer_kp\", [1.5, 2.0, 2.5]);",
    );
    let out = hssv(&["submit", sweep.to_str().unwrap(), "--server", &url, "--watch"]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}\n{}", text(&out.stderr));
    assert!(stdout.contains("campaign 1: 3 runs") && stdout.contains("3 runs: pass 3"), "{stdout}");

    let out = hssv(&["submit", pass.to_str().unwrap(), "--server", &url]);
    assert_eq!(out.status.code(), Some(0), "queued without watching");

    let out = hssv(&["runs", "list", "--server", &url]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(stdout.contains("fails v1") && stdout.contains("sweep v1") && stdout.contains("1#2"), "{stdout}");
    assert!(stdout.contains("6 of 6 runs"), "{stdout}");
    let out = hssv(&["runs", "list", "--server", &url, "--verdict", "fail", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["total"], 1);
    let out = hssv(&["runs", "show", "2", "--server", &url]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(stdout.contains("run 2  fails v1  done  verdict fail") && stdout.contains("checks"), "{stdout}");
    let out = hssv(&["runs", "show", "99", "--server", &url]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("not_found"), "{}", text(&out.stderr));

    drop(s);
    let out = hssv(&["runs", "list", "--server", &url]);
    assert_eq!(out.status.code(), Some(3), "an unreachable server is the environment's");
    assert!(text(&out.stderr).contains("cannot reach the server"), "{}", text(&out.stderr));
}
}

#[test]
fn serve_on_a_port_in_use_says_so_and_leaves_the_disk_alone() {
    let dir = fresh_dir("cli_port_in_use");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let data = dir.join("never-made");
    let out = hssv(&["serve", "--no-auth", "--bind", &addr, "--data", data.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains(&format!("cannot listen on {addr}")), "{}", text(&out.stderr));
    assert!(!data.exists(), "the data folder was created although the server could not listen");
}

#[test]
fn serve_refuses_a_bad_configuration_with_a_message() {
    let dir = fresh_dir("cli_bad_config");
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "sim_slots = 2\ncolour = \"red\"\n").unwrap();
    let out = hssv(&["serve", "--config", cfg.to_str().unwrap(), "--bind", "127.0.0.1:0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("colour"), "{}", text(&out.stderr));
    let out = hssv(&["serve", "--bind", "not-an-address"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("not-an-address"), "{}", text(&out.stderr));
}
