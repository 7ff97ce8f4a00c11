//! End-to-end: what `hssv run` and the server say about a run's result — settling into a
//! tuned band or "not settled", the failing step, checks of one step, reported values, the
//! points-against-checks table of a sweep, CSV, notes on command settings, and campaign
//! checks judged on the statistics.

use crate::support::server as server_support;
use serde_json::{Value, json};
use server_support::Server;
use std::path::PathBuf;
use std::process::{Command, Output};
use std::time::Duration;

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).output().expect("the hssv binary runs")
}

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hssv-results-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn scenario(tag: &str, src: &str) -> String {
    let p = dir(tag).join(format!("{tag}.rhai"));
    std::fs::write(&p, src).unwrap();
    p.display().to_string()
}

fn json_of(out: &Output) -> Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!("{e}: {}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
    })
}

fn text_of(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Two 5° steps of the nonlinear model: both settle into 5% within about 2 s.
const STEPS: &str =
    "backend(\"nonlinear\");\nsettle(1.0);\npitch_to(deg(5.0)); hold(3.0);\npitch_to(deg(0.0)); hold(3.0);\n";

#[test]
fn an_unsettled_step_is_reported_as_not_settled_and_a_tuned_band_settles() {
    let tight = scenario(
        "tight",
        &format!(
            "settling_band(#{{ abs: deg(0.005) }});\n{STEPS}expect(\"settling_time_s_max\", \"<\", 2.5);\n"
        ),
    );
    let out = hssv(&["run", &tight, "--json"]);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json_of(&out);
    let run = &v["runs"][0];
    assert!(run["metrics"].get("settling_time_s_max").is_none(), "never the step's length: {run}");
    assert!(run["metrics"]["unsettled_steps"].as_f64().unwrap() >= 1.0, "{run}");
    let step = &run["steps"][0];
    assert_eq!((step["settled"].as_bool(), step["settling_time_s"].is_null()), (Some(false), true), "{step}");
    assert!((step["band_deg"].as_f64().unwrap() - 0.005).abs() < 1e-12, "{step}");
    let check = &run["checks"][0];
    assert_eq!(
        (check["verdict"].as_str(), check["settled"].as_bool()),
        (Some("fail"), Some(false)),
        "{check}"
    );
    assert!(check["measured"].is_null() && check["step"]["index"] == 0, "{check}");
    assert!(check["message"].as_str().unwrap().starts_with("not settled: step #0 at 1.000 s"), "{check}");
    let text = text_of(&hssv(&["run", &tight]));
    assert!(text.contains("not settled (step #0 at 1.000 s"), "{text}");
    assert!(!text.contains("settling_time_s_max             3.0000"), "{text}");

    // A 5% band: every step settles, in well under the hold.
    let tuned = scenario(
        "tuned",
        &format!("settling_band(#{{ pct: 5.0 }});\n{STEPS}expect(\"settling_time_s_max\", \"<\", 2.5);\n"),
    );
    let v = json_of(&hssv(&["run", &tuned, "--json"]));
    let run = &v["runs"][0];
    assert_eq!(v["verdict"], "pass", "{v}");
    let t = run["metrics"]["settling_time_s_max"].as_f64().unwrap();
    assert!(t > 0.5 && t < 2.5, "{t}");
    assert_eq!(run["metrics"]["unsettled_steps"], 0.0);
    assert!((run["steps"][0]["band_deg"].as_f64().unwrap() - 0.25).abs() < 1e-9, "5% of 5°");
    assert_eq!(run["checks"][0]["settled"], true);
}

#[test]
fn a_check_of_one_step_and_a_report_are_judged_shown_and_kept_apart() {
    let src = format!(
        "{STEPS}expect_step(1, \"overshoot_pct_max\", \"<\", 1.0);\nexpect_step(0, \"rise_time_s_max\", \"<\", 5.0);\nreport(\"tracking_rms_deg\");\nreport_step(1, \"rise_time_s_max\");\n"
    );
    let file = scenario("onestep", &src);
    let out = hssv(&["run", &file, "--json"]);
    assert_eq!(out.status.code(), Some(1));
    let v = json_of(&out);
    let run = &v["runs"][0];
    let checks = run["checks"].as_array().unwrap();
    let by = |name: &str| checks.iter().find(|c| c["name"].as_str().unwrap().starts_with(name)).unwrap();
    let step1 = by("overshoot_pct_max < 1 % at step #1");
    assert_eq!(step1["verdict"], "fail");
    assert_eq!(step1["step"], json!({"index": 1, "t_s": 4.0}));
    let own = run["steps"][1]["overshoot_pct"].as_f64().unwrap();
    assert_eq!(step1["measured"].as_f64(), Some(own), "the step's own value, not the worst of all");
    assert_eq!(by("rise_time_s_max < 5 s at step #0")["verdict"], "pass");
    let report = by("report tracking_rms_deg");
    assert_eq!((report["kind"].as_str(), report["verdict"].as_str()), (Some("report"), Some("not_set")));
    assert_eq!(report["measured"], run["metrics"]["tracking_rms_deg"]);
    assert!(report.get("limit").is_none() && report.get("margin").is_none(), "{report}");
    assert_eq!(by("report rise_time_s_max at step #1")["measured"], run["steps"][1]["rise_time_s"]);
    let text = text_of(&hssv(&["run", &file]));
    assert!(text.contains("[report      ] report tracking_rms_deg (line 7, column 1):"), "{text}");

    // Out of range, or a metric that is not per step: refused before anything runs.
    for (src, want) in [
        (
            format!("{STEPS}expect_step(2, \"overshoot_pct_max\", \"<\", 1.0);"),
            "step index 2 is out of range: the run has 2 pitch steps (0 to 1)",
        ),
        (format!("{STEPS}expect_step(0, \"tracking_rms_deg\", \"<\", 1.0);"), "not a per-step metric"),
        (format!("{STEPS}expect_step(-1, \"overshoot_pct_max\", \"<\", 1.0);"), "whole number >= 0"),
        (format!("settling_band(#{{ pc: 5.0 }});\n{STEPS}"), "did you mean 'pct'"),
        (format!("settling_band(#{{ pct: 150.0 }});\n{STEPS}"), "pct must be > 0 and < 100"),
        (format!("{STEPS}expect_pass_fraction(0.9, 0.95);"), "a campaign check needs a campaign"),
    ] {
        let out = hssv(&["run", &scenario("refused", &src)]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{src}: {err}");
        assert!(err.contains(want) && err.contains("line"), "{src}: {err}");
    }
}

#[test]
fn a_sweep_ends_in_a_table_of_points_against_checks_and_its_runs_write_csv() {
    let src = "let a = param(\"amp\", 5.0);\nbackend(\"nonlinear\");\nsettle(1.0);\npitch_to(deg(a)); hold(3.0);\n\
               sweep(\"amp\", [3.0, 8.0]);\nexpect(\"overshoot_pct_max\", \"<\", 12.0);\n";
    let file = scenario("table", src);
    let csv = dir("table-csv");
    let out = hssv(&["run", &file, "--csv", csv.to_str().unwrap(), "--set", "controller.outer_kp=2.0"]);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let text = text_of(&out);
    assert!(text.starts_with("note: --set controller.outer_kp=2.0 applies to every run: settings given to the command win over the script's set()"), "{text}");
    let table = text.split("points against checks").nth(1).expect("a table");
    assert!(table.contains("C1  overshoot_pct_max < 12 % (line 6, column 1)"), "{table}");
    let rows: Vec<&str> = table.lines().filter(|l| l.trim_start().starts_with('#')).collect();
    assert_eq!(rows.len(), 2, "{table}");
    assert!(
        rows[0].contains("3.0") && rows[0].contains("< 12 % (+") && !rows[0].contains('✗'),
        "{}",
        rows[0]
    );
    assert!(
        rows[1].contains("8.0") && rows[1].contains("✗ ") && rows[1].contains("< 12 % (-"),
        "{}",
        rows[1]
    );
    assert!(text.find("points against checks") < text.find("campaign statistics over 2 runs"), "{text}");

    // One CSV per run, named by its sweep values: samples at the recording rate, prediction beside.
    let path = csv.join("table-amp=8.0.csv");
    let body = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = body.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header[..4], ["t_s", "theta_ref_deg", "theta_deg", "theta_pred_deg"]);
    let rows: Vec<Vec<f64>> =
        lines.map(|l| l.split(',').map(|c| c.parse().unwrap_or(f64::NAN)).collect()).collect();
    assert_eq!(rows.len(), 4 * 200 + 1, "0 to 4 s at the default 200 Hz");
    let last = rows.last().unwrap();
    assert!((last[1] - 8.0).abs() < 1e-9 && (last[2] - 8.0).abs() < 0.5, "{last:?}");
    // The nonlinear backend is its own prediction.
    assert!(rows.iter().all(|r| (r[2] - r[3]).abs() < 1e-9));
    assert!(csv.join("table-amp=3.0.csv").is_file());

    // JSON: the same notes.
    let v = json_of(&hssv(&["run", &file, "--json", "--seed", "4"]));
    assert!(v["notes"][0].as_str().unwrap().starts_with("--seed 4 applies to every run"), "{v}");
}

/// A seed sweep of the simulated transducer: overshoot varies a little from seed to seed.
fn monte_carlo(judge: &str) -> String {
    format!(
        "settle(0.3); pitch_to(deg(2.0)); hold(1.2);\n\
         monte_carlo(6, #{{ \"vehicle.iyy\": normal_rel(0.05) }});\n\
         expect(\"tracking_rms_deg\", \"<\", 0.000000001);\n{judge}\n"
    )
}

#[test]
fn campaign_checks_judge_the_statistics_not_each_run() {
    // Every run fails its own check, yet the campaign's judge is the script's.
    let pass = scenario(
        "mc-pass",
        &monte_carlo("expect_campaign(\"overshoot_pct_max\", \"worst\", \"<\", 1000.0);"),
    );
    let out = hssv(&["run", &pass, "--json"]);
    let v = json_of(&out);
    assert_eq!(
        (out.status.code(), v["verdict"].as_str()),
        (Some(0), Some("pass")),
        "{}",
        v["campaign_checks"]
    );
    assert!(v["runs"].as_array().unwrap().iter().all(|r| r["verdict"] == "fail"));
    let c = &v["campaign_checks"][0];
    let max = v["stats"]["metrics"]["overshoot_pct_max"]["max"].as_f64().unwrap();
    assert_eq!((c["kind"].as_str(), c["measured"].as_f64()), (Some("campaign"), Some(max)), "{c}");
    assert_eq!(c["limit"], json!({"op": "<", "value": 1000.0, "unit": "%"}));
    assert_eq!(v["stats"]["verdict"], "pass");

    let fail = scenario("mc-fail", &monte_carlo("expect_pass_fraction(0.5, 0.9);"));
    let out = hssv(&["run", &fail]);
    assert_eq!(out.status.code(), Some(1));
    let text = text_of(&out);
    assert!(
        text.contains("campaign check [fail] pass fraction >= 50% with 90% confidence: 0/6 runs pass"),
        "{text}"
    );
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_server_stores_reports_and_judges_its_campaigns() {
    let s = Server::start("results_report");
    let src = format!(
        "{}\nsweep(\"seed\", [1, 2]);\nreport(\"tracking_rms_deg\");\nexpect(\"tracking_rms_deg\", \"<\", 0.000000001);\n\
         expect_pass_fraction(0.5, 0.9);",
        server_support::SHORT
    );
    let sub = s.submit("reported", &src, json!({})).await;
    let campaign = sub["campaign"]["id"].as_i64().expect("a campaign");
    for r in sub["runs"].as_array().unwrap() {
        let run = s.wait_final(r["id"].as_i64().unwrap(), Duration::from_secs(60)).await;
        let checks = run["checks"].as_array().unwrap();
        let report = checks.iter().find(|c| c["kind"] == "report").unwrap_or_else(|| panic!("{run}"));
        assert_eq!(report["name"], "report tracking_rms_deg");
        assert_eq!(report["measured"], run["metrics"]["tracking_rms_deg"], "{run}");
        assert_eq!(report["verdict"], "not_set");
        assert_eq!(report["at"], "3:1");
    }
    let st = s.get(&format!("/api/v1/campaigns/{campaign}/stats")).await.json().unwrap();
    let stats = &st["stats"];
    assert_eq!(stats["verdict"], "fail", "{st}");
    let judged = &stats["judged"][0];
    assert!(judged["message"].as_str().unwrap().contains("0/2 runs pass"), "{judged}");
    // A report is not a check: the pass fractions count only the bound.
    let names: Vec<&str> = stats["checks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .filter(|n| !n.starts_with("envelope "))
        .collect();
    assert_eq!(names, ["tracking_rms_deg < 0.000000001 deg"], "{st}");
}
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_server_keeps_a_grids_order_as_written_in_its_campaign() {
    let s = Server::start("results_grid_order");
    let src = format!(
        "{}\nsweep_grid(#{{ \"controller.outer_kp\": [1.5, 2.0], \"backend.delay_s\": [0.1, 0.12] }});",
        server_support::SHORT
    );
    let sub = s.submit("grid_order", &src, json!({})).await;
    let campaign = sub["campaign"]["id"].as_i64().expect("a campaign");
    // The first name written varies slowest.
    let points: Vec<(f64, f64)> = sub["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            let p = &r["params"];
            (p["controller.outer_kp"].as_f64().unwrap(), p["backend.delay_s"].as_f64().unwrap())
        })
        .collect();
    assert_eq!(points, [(1.5, 0.1), (1.5, 0.12), (2.0, 0.1), (2.0, 0.12)], "{sub}");
    for r in sub["runs"].as_array().unwrap() {
        s.wait_final(r["id"].as_i64().unwrap(), Duration::from_secs(60)).await;
    }
    let c = s.get(&format!("/api/v1/campaigns/{campaign}")).await.json().unwrap();
    let names: Vec<&str> = c["axes"].as_array().unwrap().iter().map(|a| a["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["controller.outer_kp", "backend.delay_s"], "{c}");
}
}

/// A signal's bound reads the same in `check`, `run` and the JSON: in degrees (deg/s for a
/// rate) with its unit, its window in words.
#[test]
fn check_run_and_json_write_a_signal_bound_alike() {
    let src = "backend(\"nonlinear\");\nsettle(1); pitch_to(deg(3)); hold(2);\nalways(\"q\", \"abs<\", deg(40));\n\
               settles_within(1.0, deg(0.5));\n";
    let file = scenario("bound_text", src);
    let (rate, settle) =
        ("q abs< 40 deg/s over the whole run", "theta_err abs< 0.5 deg from 1 s after each step to its end");
    let checked = text_of(&hssv(&["check", &file]));
    let run = text_of(&hssv(&["run", &file]));
    for want in [rate, settle] {
        assert!(checked.contains(&format!("  {want}  (line")), "check: {want}\n{checked}");
        assert!(run.contains(&format!("] {want} (line")), "run: {want}\n{run}");
    }
    assert!(!checked.contains("rad/s"), "check shows no radians for a bound:\n{checked}");
    let v = json_of(&hssv(&["run", &file, "--json"]));
    let names: Vec<&str> =
        v["runs"][0]["checks"].as_array().unwrap().iter().filter_map(|c| c["name"].as_str()).collect();
    assert!(names.contains(&rate) && names.contains(&settle), "{names:?}");
}
