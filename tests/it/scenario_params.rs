//! End-to-end: parameter sweeps, warnings and command-line settings through `hssv run`.

use std::process::{Command, Output};

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).output().expect("the hssv binary runs")
}

fn scenario(tag: &str, src: &str) -> String {
    let dir = std::env::temp_dir().join(format!("hssv-params-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("{tag}.rhai"));
    std::fs::write(&p, src).unwrap();
    p.display().to_string()
}

const SWEEP: &str = r#"
    let f = param("gust_hz", 0.5);
    gust_on(f, deg(1.0)); hold(2.0); gust_off(); hold(0.5);
    expect("cav_deflection_max_deg", "<", 10.0);
    sweep_zip(#{ gust_hz: [0.5, 1.0], "vehicle.fin_cl_alpha": [3.0, 3.3] });
"#;

#[test]
fn a_parameter_sweep_runs_each_point_with_its_own_timeline_and_names_its_files() {
    let file = scenario("zip", SWEEP);
    let out_dir = std::env::temp_dir().join(format!("hssv-params-out-{}", std::process::id()));
    let out = hssv(&["run", &file, "--json", "--out", out_dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    assert_eq!(runs[1]["params"]["gust_hz"], 1.0);
    assert_eq!(runs[1]["params"]["vehicle.fin_cl_alpha"], 3.3);
    assert!(
        out_dir.join("zip-gust_hz=1.0-fin_cl_alpha=3.3.mcap").is_file(),
        "{:?}",
        std::fs::read_dir(&out_dir)
    );
}

#[test]
fn a_command_line_setting_on_a_swept_name_is_an_error() {
    let file = scenario("swept", SWEEP);
    let out = hssv(&["run", &file, "--set", "vehicle.fin_cl_alpha=3.6"]);
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("sweeps 'vehicle.fin_cl_alpha'"), "{e}");
    let file = scenario("seeds", "hold(0.5); sweep(\"seed\", [1, 2]);");
    let out = hssv(&["run", &file, "--seed", "5"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("sweeps 'seed'"));
}

#[test]
fn warnings_are_shown_by_check_and_run() {
    let file = scenario("warn", "pitch_to(0.2); hold(1.0); set(\"vehicle.mass\", 2.0);");
    let out = hssv(&["check", &file]);
    assert_eq!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stdout).contains("warning: line 1, column 1"));
    let out = hssv(&["run", &file, "--set", "vehicle.mass=2.2"]);
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("11.46°") && e.contains("replaces the script's set(\"vehicle.mass\""), "{e}");
}
