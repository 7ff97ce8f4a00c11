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
        if path.ends_with("05_speed_gain_grid.rhai") {
            grid_in_written_order(&text(&run), &mut wrong);
        }
        // A bound that differs per point: the column's legend names no point's bound.
        let legend = "C1  gust_pitch_rms_deg (bound per point) in segment 'gust' (line 9, column 1)";
        if path.ends_with("03_gust_log_sweep.rhai") && !text(&run).contains(legend) {
            wrong.push(format!("{path}: the per-point bound's legend is not {legend:?}:\n{}", text(&run)));
        }
        // The delay card asserts its reduced margins against the nominal delay's point.
        let reduced =
            "campaign check [pass] predicted_inner_phase_margin_deg decreasing as delay_scale increases";
        if path.ends_with("10_delay_margins.rhai") && !text(&run).contains(reduced) {
            wrong.push(format!("{path}: no passing margin trend:\n{}", text(&run)));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n\n"));
}

/// The grid card's points and table columns go in the order its `sweep_grid` map was written
/// (speed, then gain scale; speed slowest), not alphabetically.
fn grid_in_written_order(run: &str, wrong: &mut Vec<String>) {
    let header = run.lines().find(|l| l.trim_start().starts_with("point ")).unwrap_or_default();
    let (speed, gain) = (header.find("tunnel_speed"), header.find("gain_scale"));
    if !matches!((speed, gain), (Some(s), Some(g)) if s < g) {
        wrong.push(format!("the grid's columns are not speed then gain scale: {header:?}\n{run}"));
    }
    let first: Vec<&str> = run.lines().filter(|l| l.starts_with("run ")).take(3).collect();
    let speeds_first = first.iter().all(|l| l.contains("tunnel_speed=4.0 gain_scale="));
    if first.len() < 3 || !speeds_first {
        wrong.push(format!("the grid's first three points are not at 4.0 m/s, speed first: {first:?}"));
    }
}
