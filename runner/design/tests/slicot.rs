//! γ of the Rust synthesis held to SLICOT: python-control's `mixsyn` (SB10AD through
//! slycot), run by tests/fixtures/mixsyn_gamma.py on the same plant and weights, for the
//! preset vehicle and three others with different weight sets. Without python-control and
//! slycot the test fails under CI=true and is skipped elsewhere.
#![allow(clippy::unwrap_used)]

use design::Weights;
use design::weights::EffortWeight;
use model::vehicle::{Vehicle, VehicleConfig};
use serde_json::{Value, json};
use std::io::Write;
use std::process::{Command, Stdio};

fn script() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/mixsyn_gamma.py")
}

fn matrix(m: &nalgebra::DMatrix<f64>) -> Value {
    json!((0..m.nrows()).map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>())
}

/// The plant and weights as the script reads them.
fn spec(v: &Vehicle, w: &Weights) -> Value {
    let (g, _) = design::generalized_plant(v, w).unwrap();
    let tf = |num: Vec<f64>, den: Vec<f64>| json!({"num": num, "den": den});
    json!({
        "g": {"A": matrix(&g.a), "B": matrix(&g.b), "C": matrix(&g.c), "D": matrix(&g.d)},
        "w1": w.w1.map(|x| tf(vec![1.0 / x.m, x.omega_rad_s], vec![1.0, x.omega_rad_s * x.a])),
        "w2": w.w2.map(|x| match x {
            EffortWeight::Constant(c) => tf(vec![c.gain], vec![1.0]),
            EffortWeight::Shaped(x) => tf(vec![1.0 / x.m, x.omega_rad_s], vec![1.0, x.omega_rad_s * x.a]),
        }),
        "w3": w.w3.map(|x| tf(vec![1.0, x.omega_rad_s / x.m], vec![x.a, x.omega_rad_s])),
    })
}

/// γ from SLICOT for each plant (one Python process), or None when the tools are missing (outside CI).
fn slicot_gammas(specs: &Value) -> Option<Vec<f64>> {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    let child = Command::new("python3")
        .arg(script())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn();
    let mut child = match child {
        Ok(c) => c,
        Err(e) if !ci => {
            eprintln!("SKIPPED: design slicot: python3 not runnable ({e})");
            return None;
        }
        Err(e) => panic!("python3 is required under CI: {e}"),
    };
    child.stdin.take().unwrap().write_all(specs.to_string().as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    if out.status.code() == Some(3) {
        assert!(!ci, "python-control/slycot missing under CI (scripts/test-all installs them): {text}");
        eprintln!("SKIPPED: design slicot: {}", text.trim());
        return None;
    }
    assert!(out.status.success(), "mixsyn_gamma.py failed: {text}\n{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));
    Some(v["gamma"].as_array().unwrap().iter().map(|g| g.as_f64().unwrap()).collect())
}

fn weights(text: &str) -> Weights {
    Weights::from_toml(text, "test").unwrap()
}

/// The four cases: (label, vehicle, weights).
fn cases() -> Vec<(&'static str, Vehicle, Weights)> {
    let preset = VehicleConfig::preset("tunnel-scale-2015").unwrap();
    let reference = weights(include_str!("../../../scenarios/design/reference-weights.toml"));

    let mut fast = preset.clone();
    fast.speed = 6.1;
    fast.fin_cl_alpha = 3.7;
    fast.actuator = Some(model::actuator::ActuatorConfig { omega_rad_s: 25.0, zeta: 0.6 });
    let shaped_effort = weights(
        r#"
        sample_time_s = 0.02
        outer_kp = 2.5
        pade_order = 2
        [w1]
        m = 2.0
        omega_rad_s = 3.0
        a = 0.005
        [w2]
        m = 0.1
        omega_rad_s = 1.0
        a = 100.0
        "#,
    );

    let mut pitched = preset.clone();
    pitched.theta0_deg = 8.0;
    pitched.trim_cav_deg = 3.0;
    pitched.trim_fin_deg = -2.0;
    pitched.cav_fit = Some(model::vehicle::CavitatorFit { a0: 0.88, a1: 0.85, a2: -0.4, a3: -0.2 });
    let no_delay = weights(
        r#"
        sample_time_s = 0.025
        outer_kp = 2.0
        pade_order = 0
        [w1]
        m = 1.6
        omega_rad_s = 6.0
        a = 0.01
        [w2]
        gain = 0.05
        [w3]
        m = 1.5
        omega_rad_s = 12.0
        a = 0.05
        "#,
    );

    let identified = Vehicle::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/fixtures/identify-truth.toml")
            .to_str()
            .unwrap(),
    )
    .unwrap();
    let pade3 = weights(
        r#"
        sample_time_s = 0.025
        outer_kp = 1.8
        pade_order = 3
        delay_s = 0.12
        [w1]
        m = 1.8
        omega_rad_s = 2.0
        a = 0.02
        [w2]
        gain = 0.03
        [w3]
        m = 1.5
        omega_rad_s = 8.0
        a = 0.05
        "#,
    );
    vec![
        ("preset, reference weights", Vehicle::load("tunnel-scale-2015").unwrap(), reference),
        ("fast vehicle, shaped W2, Padé 2", fast.build().unwrap(), shaped_effort),
        ("pitched vehicle with cavitator fit, no delay", pitched.build().unwrap(), no_delay),
        ("identified vehicle, Padé 3, 0.12 s", identified, pade3),
    ]
}

#[test]
fn gamma_lies_within_one_percent_of_slicot() {
    let cases = cases();
    let specs = Value::Array(cases.iter().map(|(_, v, w)| spec(v, w)).collect());
    let Some(theirs) = slicot_gammas(&specs) else { return };
    assert_eq!(theirs.len(), cases.len());
    for ((label, v, w), theirs) in cases.iter().zip(theirs) {
        let ours = design::synthesize(v, w).unwrap_or_else(|e| panic!("{label}: {e}")).gamma;
        let rel = (ours - theirs).abs() / theirs;
        eprintln!("{label}: γ = {ours:.6} (SLICOT {theirs:.6}, {:+.4}%)", 100.0 * (ours - theirs) / theirs);
        assert!(rel < 0.01, "{label}: γ = {ours} vs SLICOT {theirs} ({:.3}% apart)", 100.0 * rel);
    }
}
