//! End-to-end identification: the characterisation scenarios flown on the
//! simulated backend against a vehicle with known, non-default coefficients, then
//! `hssv identify` — the fitted file must carry the truth back, round-trip through
//! `hssv analyze` and `hssv run`, and bad data must be refused by name.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).output().expect("the hssv binary runs")
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "exit {:?}\n{}{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hssv-identify-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn truth() -> String {
    format!("{ROOT}/tests/fixtures/identify-truth.toml")
}

/// Writes `body` as a scenario flying `vehicle`, runs it into `out` and returns the recording.
fn record(dir: &Path, name: &str, vehicle: &str, body: &str, out: &Path) -> PathBuf {
    let file = dir.join(format!("{name}.rhai"));
    std::fs::write(&file, format!("vehicle(\"{vehicle}\");\n{body}")).unwrap();
    ok(&hssv(&["run", file.to_str().unwrap(), "--out", out.to_str().unwrap()]));
    out.join(format!("{name}.mcap"))
}

fn library(name: &str) -> String {
    std::fs::read_to_string(format!("{ROOT}/scenarios/characterise/{name}.rhai")).unwrap()
}

fn rel_err(got: f64, want: f64) -> f64 {
    (got - want).abs() / want.abs()
}

#[test]
fn the_characterisation_runs_recover_the_true_vehicle() {
    let dir = temp_dir("recover");
    let runs = dir.join("runs");
    for name in ["cavitator_sweep", "fin_sweep", "gust"] {
        record(&dir, name, &truth(), &library(name), &runs);
    }
    let fitted = dir.join("fitted.toml");
    let report = dir.join("report.html");
    // The base is the preset: its coefficients differ from the truth, only its geometry is used.
    let out = ok(&hssv(&[
        "identify",
        runs.to_str().unwrap(),
        "--vehicle",
        "tunnel-scale-2015",
        "--out",
        fitted.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
        "--json",
    ]));
    let id: Value = serde_json::from_str(&out).unwrap();
    let v = |p: &str| id.pointer(p).and_then(Value::as_f64).unwrap_or_else(|| panic!("{p} in {id}"));
    let mut figures = Vec::new();
    for (what, got, want) in [
        ("a0", v("/cavitator/a0/value"), 0.95),
        ("a1", v("/cavitator/a1/value"), 0.86),
        ("a2", v("/cavitator/a2/value"), -0.70),
        ("fin_cl_alpha", v("/fin/cl_alpha/value"), 3.45),
        ("fin_cd_alpha2", v("/fin/cd_alpha2/value"), 1.3),
        ("gust_amplitude_deg", v("/gust/amplitude_deg"), 1.3),
    ] {
        figures.push(format!("{what} {got:.5} ({:+.3}%)", 100.0 * (got - want) / want));
        assert!(rel_err(got, want) < 0.03, "{what}: got {got}, want {want} within 3%");
    }
    // The cubic is a small part of C_Z over ±9°: held to its own standard error.
    let (a3, a3_se) = (v("/cavitator/a3/value"), v("/cavitator/a3/std_err"));
    assert!((a3 + 0.5).abs() < 4.0 * a3_se && a3_se < 0.2, "a3 {a3} ± {a3_se}");
    for (what, got, want) in
        [("omega_rad_s", v("/servo/omega_rad_s"), 42.0), ("zeta", v("/servo/zeta"), 0.55)]
    {
        figures.push(format!("{what} {got:.4} ({:+.3}%)", 100.0 * (got - want) / want));
        assert!(rel_err(got, want) < 0.05, "{what}: got {got}, want {want} within 5%");
    }
    assert!(v("/servo/fit_pct") > 95.0, "held-out fit {}", v("/servo/fit_pct"));
    assert!((v("/servo/delay_s") - 0.1).abs() < 0.011, "the loop delay {}", v("/servo/delay_s"));
    eprintln!("recovered: {}", figures.join(", "));

    // The file says where each value came from and carries them.
    let text = std::fs::read_to_string(&fitted).unwrap();
    for want in [
        "# Identified by hssv identify",
        "# C_Z slope =",
        "ARX(na=2, nb=3",
        "[actuator]",
        "gust_amplitude_deg =",
    ] {
        assert!(text.contains(want), "the vehicle file lacks {want:?}:\n{text}");
    }
    let html = std::fs::read_to_string(&report).unwrap();
    assert!(
        html.contains("<svg") && html.contains("Cavitator normal coefficient") && !html.contains("<script")
    );
    // Provenance: when, where, which version and commit.
    let by = format!("by hssv {} (commit <code>", env!("CARGO_PKG_VERSION"));
    assert!(html.contains(&by) && html.contains(" UTC on "), "{html}");

    // Round trip: analyze reads it and analyses the loop with the identified servo.
    let a: Value = serde_json::from_str(&ok(&hssv(&[
        "analyze",
        "--vehicle",
        fitted.to_str().unwrap(),
        "--controller",
        "reference",
        "--json",
    ])))
    .unwrap();
    assert_eq!(a["vehicle"], "tunnel-scale-2015-identified");
    let omega = a["loop"]["actuator"]["omega_rad_s"].as_f64().unwrap();
    assert!((omega - v("/servo/omega_rad_s")).abs() < 1e-9, "{omega}");
    assert_eq!(a["loop"]["inner"]["stable"], true);
    // …and a run flies it (the paper's steps, closed loop).
    let steps = "settle(1.0); pitch_to(deg(5.0)); hold(3.0); expect(\"overshoot_pct_max\", \"<\", 40.0);";
    record(&dir, "fly_fitted", fitted.to_str().unwrap(), steps, &dir.join("fly"));
    let _ = std::fs::remove_dir_all(&dir);
}

fn identify_err(dir: &Path, body: &str) -> String {
    let mcap = record(
        dir,
        "bad",
        &truth(),
        &format!("open_loop(); record_rate(200.0); settle(0.5);\n{body}"),
        &dir.join("runs"),
    );
    let out = hssv(&["identify", mcap.to_str().unwrap(), "--vehicle", "tunnel-scale-2015"]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn bad_data_is_refused_naming_what_is_missing() {
    let dir = temp_dir("bad");
    let e = identify_err(&dir, "cav_sine(deg(8.0), 2.0, 1); hold(0.2);");
    assert!(e.contains("cavitator fit: too few points") && e.contains("cavitator_sweep.rhai"), "{e}");
    let e = identify_err(&dir, "cav_sine(deg(1.5), 0.5, 4);");
    assert!(e.contains("deflection range") && e.contains("too narrow") && e.contains("±3°"), "{e}");
    let e = identify_err(&dir, "cav_to(deg(10.0)); hold(2.0); cav_to(0.0); hold(1.0);");
    assert!(e.contains("saturated samples") && e.contains("cavitator at its ±10.00° limit"), "{e}");
    let e = identify_err(&dir, "fin_sine(deg(6.0), 1.0, 1);");
    assert!(e.contains("fin fit: too few points"), "{e}");
    let e = identify_err(&dir, "hold(3.0);");
    assert!(e.contains("nothing to identify"), "{e}");
    let out = hssv(&["identify", dir.join("nope.mcap").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let out = hssv(&["identify", dir.to_str().unwrap(), "--arx", "2"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("--arx 2: expected two whole numbers"));
    let _ = std::fs::remove_dir_all(&dir);
}
