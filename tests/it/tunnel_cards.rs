//! The ten cards of a tunnel campaign (`scenarios/tunnel/`), each written directly in the
//! scenario language: every one checks, and flies to `pass` on the simulated rig; the rig
//! card beyond the rig's limit is refused by `hssv check` at its line.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn cards() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/tunnel");
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "rhai"))
        .collect();
    files.sort();
    files
}

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).output().unwrap()
}

fn text(out: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

#[test]
fn every_card_of_the_tunnel_campaign_checks_and_flies_to_pass() {
    let files = cards();
    assert_eq!(files.len(), 11, "ten cards, one of them two scripts sharing a library: {files:?}");
    let mut wrong = Vec::new();
    for f in &files {
        let path = f.to_str().unwrap();
        let checked = hssv(&["check", path]);
        if path.ends_with("09_rig_beyond_limit_refused.rhai") {
            let t = text(&checked);
            if checked.status.code() != Some(2) || !t.contains("line 8") || !t.contains("beyond ±15°") {
                wrong.push(format!("{path}: the rig card must be refused at its line:\n{t}"));
            }
            // Flown on the simulator instead, it is refused for what it requires.
            let sim = hssv(&["run", "--backend", "sim", path]);
            if sim.status.code() != Some(2) || !text(&sim).contains("requires(\"rig\") but would fly on sim")
            {
                wrong.push(format!("{path} on sim:\n{}", text(&sim)));
            }
            continue;
        }
        let t = text(&checked);
        if checked.status.code() != Some(0) || t.contains("warning") {
            wrong.push(format!("{path}: check exit {:?}\n{t}", checked.status.code()));
            continue;
        }
        let run = hssv(&["run", path]);
        if run.status.code() != Some(0) {
            wrong.push(format!("{path}: run exit {:?}\n{}", run.status.code(), text(&run)));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n\n"));
}
