//! `hssv check`: compiles a scenario and prints its plan (exit 0), or its errors with
//! line and column (exit 2). Runs the real binary on the real scenario library.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn check(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).arg("check").args(args).current_dir(root()).output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A scenario file under the test's temporary directory.
fn script(name: &str, body: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("check_cli_{name}.rhai"));
    std::fs::write(&path, body).unwrap();
    path
}

#[test]
fn the_paper_scenario_checks_and_prints_its_plan() {
    let out = check(&["scenarios/paper/fig12_tracking_and_gust.rhai"]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}\n{}", text(&out.stderr));
    assert!(stdout.contains("duration 62.000 s (1 run)"), "{stdout}");
    assert!(stdout.contains("2.000 s  pitch_to 5.000°"), "{stdout}");
    assert!(stdout.contains("42.000 s  gust_on 0.5 Hz, 1.000°"), "{stdout}");
    assert!(stdout.contains("overshoot_pct_max < 20 %"), "{stdout}");
    assert!(stdout.contains("from 2 s after each step"), "{stdout}");
}

#[test]
fn json_prints_the_plan_as_data() {
    let out = check(&["--json", "scenarios/sweeps/outer_gain.rhai"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(plan["timeline"]["duration_s"], 62.0);
    assert_eq!(plan["sweep"]["points"].as_array().unwrap().len(), 4);
    assert_eq!(plan["sweep"]["points"][3]["values"]["controller.outer_kp"], 3.0);
}

#[test]
fn a_script_error_exits_2_with_its_line_and_column() {
    let path = script("bad", "settle(2.0);\npitch_to(deg(5.0));\n    hold(-4.0);\n");
    let out = check(&[path.to_str().unwrap()]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("line 3, column 5: hold: the time (s) must be >= 0, got -4"), "{stderr}");
    assert!(out.stdout.is_empty());
}

#[test]
fn a_plan_beyond_the_limits_exits_2_naming_the_line() {
    let path = script("limits", "settle(1.0);\npitch_to(20.0);\nhold(1.0);\n");
    let out = check(&[path.to_str().unwrap()]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("line 2, column 1: pitch reference 1145.916°"), "{stderr}");
    assert!(stderr.contains("deg("), "the message should hint at deg(): {stderr}");
}

#[test]
fn a_missing_file_exits_2() {
    let out = check(&["scenarios/no_such.rhai"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("no_such.rhai"));
}

#[test]
fn every_scenario_in_the_library_checks() {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() && p.file_name().is_some_and(|n| n != "lib") {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "rhai") {
                out.push(p);
            }
        }
    }
    let mut files = Vec::new();
    walk(&root().join("scenarios"), &mut files);
    assert!(files.len() >= 11, "{files:?}");
    for f in files {
        let out = check(&[f.to_str().unwrap()]);
        // A card kept to show what is refused (`*_refused.rhai`) exits 2.
        let want = if f.to_string_lossy().ends_with("_refused.rhai") { 2 } else { 0 };
        assert_eq!(out.status.code(), Some(want), "{}: {}", f.display(), text(&out.stderr));
    }
}

crate::support::server::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_script_naming_a_stored_vehicle_and_controller_checks_against_the_server() {
    use crate::support::server::{Server, fresh_dir};
    let dir = fresh_dir("check_cli_server");
    let s = Server::start_in(&dir, &[]);
    // A stored vehicle allowed 10° of pitch, and a stored controller version.
    let toml = std::fs::read_to_string(root().join("runner/model/presets/vehicles/tunnel-scale-2015.toml"))
        .unwrap()
        .replace("name = \"tunnel-scale-2015\"", "name = \"narrow\"")
        .replace("max_pitch_deg = 30.0", "max_pitch_deg = 10.0");
    let up = s.client.send("POST", "/api/v1/vehicles", Some(("application/toml", toml.into_bytes()))).await.unwrap();
    assert_eq!(up.status, 201, "{}", up.text());
    let mut c: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("runner/model/presets/controllers/reference.json")).unwrap(),
    )
    .unwrap();
    c["name"] = serde_json::json!("stored");
    c["outer_kp"] = serde_json::json!(1.9);
    let up = s.post("/api/v1/controllers", &c).await;
    assert_eq!(up.status, 201, "{}", up.text());
    let body = "settle(0.5); pitch_to(deg(2.0)); hold(2.0);";
    let file = script("stored_vehicle", &format!("vehicle(\"narrow@1\"); controller(\"stored@1\"); {body}"));
    let file = file.to_str().unwrap();
    let url = s.url.clone();
    let check = move |args: Vec<String>| {
        let o = Command::new(env!("CARGO_BIN_EXE_hssv"))
            .arg("check")
            .args(args)
            .env_remove("HSSV_TOKEN")
            .current_dir(root())
            .output()
            .unwrap();
        (o.status.code(), text(&o.stdout), text(&o.stderr))
    };
    let run = move |args: Vec<String>| tokio::task::spawn_blocking(move || check(args));

    // Here the names are unknown, and the error says where they are known.
    let (code, _, err) = run(vec![file.into()]).await.unwrap();
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("unknown vehicle preset 'narrow@1'"), "{err}");
    assert!(
        err.contains("vehicle 'narrow@1' and controller 'stored@1' are neither a preset nor a file here")
            && err.contains(&format!("hssv check {file} --server URL")),
        "{err}"
    );
    // Against the server: both fetched, the plan valid, printed with the names as written.
    let (code, out, err) = run(vec![file.into(), "--json".into(), "--server".into(), url.clone()]).await.unwrap();
    assert_eq!(code, Some(0), "{out}\n{err}");
    let plan: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!((plan["config"]["vehicle"].as_str(), plan["config"]["controller"].as_str()), (Some("narrow@1"), Some("stored@1")), "{plan}");
    // Judged against the stored vehicle's own file: a limit past its 10° needs a reason.
    let wide = script("stored_vehicle_wide", &format!("vehicle(\"narrow@1\"); envelope(#{{ pitch_deg: 20.0 }}); {body}"));
    let (code, _, err) = run(vec![wide.to_str().unwrap().into(), "--server".into(), url.clone()]).await.unwrap();
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("pitch_deg of 20 is wider than its default of 10 (the vehicle file)"), "{err}");
    // A vehicle the server does not hold either: refused, naming it.
    let none = script("stored_vehicle_none", &format!("vehicle(\"nowhere@3\"); {body}"));
    let (code, _, err) = run(vec![none.to_str().unwrap().into(), "--server".into(), url]).await.unwrap();
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("vehicle nowhere@3"), "{err}");
}
}
