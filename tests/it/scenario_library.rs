//! The scenario library passes with the reference controller: every scenario under
//! `scenarios/paper`, `scenarios/sweeps` and `scenarios/regression` runs to `pass`.

use std::process::Command;

#[test]
fn every_library_scenario_passes_with_the_reference_controller() {
    let root = env!("CARGO_MANIFEST_DIR");
    let mut files = Vec::new();
    for dir in ["paper", "sweeps", "regression"] {
        for e in std::fs::read_dir(format!("{root}/scenarios/{dir}")).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "rhai") {
                files.push(p);
            }
        }
    }
    files.sort();
    assert!(files.len() >= 10, "{files:?}");
    let mut failures = Vec::new();
    for f in &files {
        let out = Command::new(env!("CARGO_BIN_EXE_hssv")).arg("run").arg(f).output().unwrap();
        if !out.status.success() {
            failures.push(format!(
                "{}:\n{}{}",
                f.display(),
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
