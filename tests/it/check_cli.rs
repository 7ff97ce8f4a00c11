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
