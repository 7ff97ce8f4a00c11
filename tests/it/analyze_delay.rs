//! End-to-end: `hssv analyze --controller` analyses the loop at the delay asked for, or at the
//! one the controller file records it was designed for, and warns when the delays differ.

use serde_json::Value;
use std::process::{Command, Output};

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).output().expect("the hssv binary runs")
}

fn json(o: &Output) -> Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!("{e}: {}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
    })
}

#[test]
fn a_controller_designed_for_another_delay_is_analysed_at_it_with_a_warning() {
    // The reference controller, as `hssv design` would record a 0.125 s design delay.
    let preset = concat!(env!("CARGO_MANIFEST_DIR"), "/runner/model/presets/controllers/reference.json");
    let mut c: Value = serde_json::from_str(&std::fs::read_to_string(preset).unwrap()).unwrap();
    c["provenance"] = serde_json::json!({ "tool": "hssv design", "weights": { "delay_s": 0.125 } });
    let dir = std::env::temp_dir().join(format!("hssv-analyze-delay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("designed-125.json");
    std::fs::write(&file, c.to_string()).unwrap();
    let file = file.to_str().unwrap();
    let args = |extra: &[&str]| {
        let mut a = vec!["analyze", "--vehicle", "tunnel-scale-2015", "--controller", file, "--json"];
        a.extend_from_slice(extra);
        json(&hssv(&a))
    };
    let design = args(&[]);
    assert_eq!(design["loop"]["delay_s"], 0.125, "the recorded design delay by default");
    let warnings = design["warnings"].as_array().unwrap();
    assert!(
        warnings
            .iter()
            .any(|w| w.as_str().unwrap().contains("0.125 s") && w.as_str().unwrap().contains("0.1 s")),
        "{warnings:?}"
    );
    let at_01 = args(&["--delay", "0.1"]);
    assert_eq!(at_01["loop"]["delay_s"], 0.1);
    let w = at_01["warnings"][0].as_str().unwrap();
    assert!(w.contains("analysed at 0.1 s") && w.contains("designed for a loop delay of 0.125 s"), "{w}");
    // More delay, less margin: the two analyses differ as they must.
    let gm = |v: &Value| v["loop"]["inner"]["gain_margin"].as_f64().unwrap();
    assert!(gm(&design) < gm(&at_01) - 0.2, "{} vs {}", gm(&design), gm(&at_01));
    // The preset records no design delay: 0.1 s, no warning.
    let preset =
        json(&hssv(&["analyze", "--vehicle", "tunnel-scale-2015", "--controller", "reference", "--json"]));
    assert_eq!(
        (preset["loop"]["delay_s"].as_f64(), preset["warnings"].as_array().map(Vec::len)),
        (Some(0.1), Some(0))
    );
    // A delay out of range is refused naming the option.
    let out = hssv(&["analyze", "--vehicle", "tunnel-scale-2015", "--controller", "reference", "--delay=5"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--delay must be between 0 and 2 s, got 5"));
}
