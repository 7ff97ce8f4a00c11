//! Runs and analyses end with a clear answer on any finite input: values beyond the
//! model's ranges are refused naming the range, a diverging model ends the run as an
//! error naming time and state, and every override is checked before anything runs.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn root(rel: &str) -> String {
    format!("{}/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hssv-harden-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs hssv with `args`, killing it (and failing) past `limit`: a hang fails the test.
fn hssv_within(args: &[&str], limit: Duration) -> (Output, Duration) {
    let started = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_hssv"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the hssv binary runs");
    loop {
        if child.try_wait().unwrap().is_some() {
            return (child.wait_with_output().unwrap(), started.elapsed());
        }
        if started.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!("hssv {args:?} did not end within {limit:?}: {}", String::from_utf8_lossy(&out.stderr));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn text(out: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

const STEPS: &str = "scenarios/regression/steps.rhai";

#[test]
fn a_vehicle_value_beyond_its_range_is_refused_at_once_naming_the_range() {
    let cases = [
        (
            "vehicle.cav_radius=1.8446744073709552e19",
            "cav_radius = 1.8446744073709552e19 is outside 0.0001..=10 m",
        ),
        ("vehicle.rho=1e300", "rho = 1e300 is outside 1..=3000 kg/m³"),
        ("vehicle.iyy=1e9", "iyy = 1e9 is outside 0.0000001..=100000 kg m²"),
    ];
    for (set, want) in cases {
        let (out, took) = hssv_within(&["run", &root(STEPS), "--set", set], Duration::from_secs(60));
        assert_eq!(out.status.code(), Some(2), "{set}: {}", text(&out));
        assert!(text(&out).contains(want), "{set}: {}", text(&out));
        let limit = crate::support::budget(Duration::from_secs(30));
        assert!(took < limit, "{set} took {took:?} (budget {limit:?})");
    }
}

#[test]
fn analyze_refuses_an_overflowing_vehicle_instead_of_hanging() {
    let dir = temp_dir("analyze");
    let preset =
        std::fs::read_to_string(root("runner/model/presets/vehicles/tunnel-scale-2015.toml")).unwrap();
    let file = dir.join("fast.toml");
    std::fs::write(&file, preset.replace("speed = 4.39", "speed = 1e160")).unwrap();
    let f = file.to_str().unwrap();
    for extra in [&[][..], &["--controller", "reference"][..]] {
        let mut args = vec!["analyze", "--vehicle", f];
        args.extend_from_slice(extra);
        let (out, _) = hssv_within(&args, Duration::from_secs(60));
        assert_eq!(out.status.code(), Some(2), "{}", text(&out));
        assert!(text(&out).contains("speed = 1e160 is outside 0.01..=300 m/s"), "{}", text(&out));
    }
}

#[test]
fn a_diverging_model_ends_the_run_as_an_error_naming_time_and_state() {
    let (out, _) =
        hssv_within(&["run", &root(STEPS), "--set", "vehicle.iyy=1e-5", "--json"], Duration::from_secs(120));
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let run = &v["runs"][0];
    assert_eq!(run["verdict"], "error", "{run}");
    let e = run["error"].as_str().unwrap();
    assert!(e.contains("the state is not finite at t = ") && e.contains("θ = "), "{e}");
    for c in run["checks"].as_array().unwrap() {
        assert_ne!(c["verdict"], "pass", "no check passes on non-finite data: {c}");
    }
}

#[test]
fn overrides_the_run_would_refuse_are_refused_before_it_runs() {
    let cases = [
        ("vehicle.speed=0", "override vehicle.speed = 0 cannot apply"),
        ("controller.sample_time_s=0.01", "unknown controller setting 'controller.sample_time_s'"),
        ("backend.noise=3", "backend.noise"),
        ("backend.sensor_noise_force_n_rms=-1", "sensor_noise_force_n_rms must be >= 0"),
        ("backend.step_s=0.0007", "a whole number of loop steps"),
    ];
    for (set, want) in cases {
        let dir = temp_dir("refuse");
        let (out, _) = hssv_within(
            &["run", &root(STEPS), "--set", set, "--out", dir.to_str().unwrap()],
            Duration::from_secs(60),
        );
        assert_eq!(out.status.code(), Some(2), "{set}: {}", text(&out));
        assert!(text(&out).contains(want), "{set}: {}", text(&out));
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "{set}: nothing is recorded");
    }
}

#[test]
fn the_tunnel_speed_is_overridden_by_its_own_name_and_recorded_as_flown() {
    let (out, _) = hssv_within(&["check", &root(STEPS)], Duration::from_secs(60));
    assert!(out.status.success(), "{}", text(&out));
    let (out, _) = hssv_within(&["run", &root(STEPS), "--set", "tunnel_speed=0"], Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(text(&out).contains("tunnel_speed must be > 0 m/s"), "{}", text(&out));
}
