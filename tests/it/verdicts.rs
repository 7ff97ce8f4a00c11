//! The verdict audit, run side: one case per way a run, a campaign's statistics or a suite
//! once gave the wrong verdict (docs/verdicts.md), and a loop analysed at another delay than the
//! one its controller was designed for. Each runs the `hssv` binary as a user would.

use crate::support::server as server_support;
use serde_json::{Value, json};
use server_support::Server;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).output().expect("the hssv binary runs")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn json(o: &Output) -> Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", text(o)))
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hssv-verdicts-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(dir: &Path, name: &str, src: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, src).unwrap();
    p.display().to_string()
}

/// The outside test's reproduction: the reference controller with its outer gain's sign flipped
/// flies a 3° step the wrong way (θ to about −120°, the cavitator saturated most of the time).
const WRONG_WAY: &str = r#"vehicle("tunnel-scale-2015");
controller("reference");
set("controller.outer_kp", -50.0);
settle(1.0);
pitch_to(deg(3.0));
hold(5.0);
"#;

fn checks(run: &Value) -> &Vec<Value> {
    run["checks"].as_array().unwrap()
}

fn check<'a>(run: &'a Value, prefix: &str) -> &'a Value {
    checks(run)
        .iter()
        .find(|c| c["name"].as_str().unwrap().starts_with(prefix))
        .unwrap_or_else(|| panic!("no check '{prefix}…' in {:#}", run["checks"]))
}

#[test]
fn a_run_that_departs_but_stays_finite_fails_its_envelope_and_its_overshoot() {
    let d = temp_dir("departs");
    let file =
        write(&d, "wrong_way.rhai", &format!("{WRONG_WAY}expect(\"overshoot_pct_max\", \"<\", 50.0);\n"));
    let out = hssv(&["run", &file, "--json"]);
    assert_eq!(out.status.code(), Some(1), "a departure is a failure: {}", text(&out));
    let v = json(&out);
    assert_eq!(v["verdict"], "fail");
    let run = &v["runs"][0];
    // The script's own check: a wrong-way step measures its distance from the new level.
    let os = check(run, "overshoot_pct_max < 50");
    assert_eq!(os["verdict"], "fail", "{os:#}");
    assert!(os["measured"].as_f64().unwrap() > 1000.0, "{os:#}");
    // The envelope, stored and shown like any other check, with the bound as numbers.
    for limit in ["pitch_deg", "saturation_fraction", "wrong_way_pct", "step_error_pct"] {
        let c = check(run, &format!("envelope {limit} "));
        assert_eq!((c["kind"].as_str(), c["verdict"].as_str()), (Some("envelope"), Some("fail")), "{c:#}");
        assert!(c["margin"].as_f64().unwrap() < 0.0 && c["limit"]["op"] == "<=", "{c:#}");
    }
    let pitch = check(run, "envelope pitch_deg ");
    assert!(pitch["measured"].as_f64().unwrap() > 90.0 && pitch["first_failure_s"].is_number(), "{pitch:#}");
    // The text says the same.
    let out = hssv(&["run", &file]);
    let t = text(&out);
    assert!(t.contains("[fail        ] envelope pitch_deg <= 30 deg: departed: "), "{t}");
    assert!(t.ends_with("verdict: FAIL\n") || t.trim_end().ends_with("verdict: FAIL"), "{t}");
}

#[test]
fn a_run_whose_script_judges_nothing_is_still_judged_and_a_relaxed_limit_needs_its_reason() {
    let d = temp_dir("unjudged");
    // Only a report: nothing the script asks can fail, yet the departure does.
    let file = write(&d, "report_only.rhai", &format!("{WRONG_WAY}report(\"tracking_rms_deg\");\n"));
    let out = hssv(&["run", &file, "--json"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let run = &json(&out)["runs"][0];
    assert_eq!(run["verdict"], "fail");
    assert_eq!(check(run, "report tracking_rms_deg")["verdict"], "not_set");
    // A good response with only a report passes on the envelope's evidence, not by default.
    let good = write(
        &d,
        "good.rhai",
        "settle(1.0);\npitch_to(deg(3.0));\nhold(4.0);\nreport(\"tracking_rms_deg\");\n",
    );
    let out = hssv(&["run", &good, "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let run = &json(&out)["runs"][0];
    let judged: Vec<&Value> = checks(run).iter().filter(|c| c["kind"] == "envelope").collect();
    assert_eq!(judged.len(), 5, "{:#}", run["checks"]);
    assert!(judged.iter().all(|c| c["verdict"] == "pass"), "{:#}", run["checks"]);
    // Widening a limit without a reason is refused at compile, naming the limit and its default.
    let wide = write(&d, "wide.rhai", "envelope(#{ saturation_fraction: 0.9 });\nsettle(1.0);\n");
    let out = hssv(&["run", &wide]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        text(&out).contains("saturation_fraction of 0.9 is wider than its default of 0.25"),
        "{}",
        text(&out)
    );
    // Relaxing is judged against the vehicle's envelope, not the built-in one: 20° is wider than a
    // file's 10° (refused), 40° inside a file's 45° needs no reason.
    let preset = std::fs::read_to_string(
        crate::support::server::root().join("runner/model/presets/vehicles/tunnel-scale-2015.toml"),
    )
    .unwrap();
    for (name, max, limit, refused) in [("tight", "10.0", "20.0", true), ("wide", "45.0", "40.0", false)] {
        let file = d.join(format!("{name}.toml"));
        std::fs::write(&file, preset.replace("max_pitch_deg = 30.0", &format!("max_pitch_deg = {max}")))
            .unwrap();
        let script = write(
            &d,
            &format!("{name}-envelope.rhai"),
            &format!(
                "vehicle({:?});\nenvelope(#{{ pitch_deg: {limit} }});\nsettle(1.0);\n",
                file.display().to_string()
            ),
        );
        let out = hssv(&["check", &script]);
        if refused {
            assert_eq!(out.status.code(), Some(2), "{}", text(&out));
            assert!(
                text(&out).contains("pitch_deg of 20 is wider than its default of 10 (the vehicle file)"),
                "{}",
                text(&out)
            );
        } else {
            assert_eq!(out.status.code(), Some(0), "{}", text(&out));
        }
    }
    // With a reason it flies, and the check says why it was relaxed.
    let ok = write(
        &d,
        "relaxed.rhai",
        &format!("envelope(#{{ pitch_deg: 180.0, reason: \"a departure study\" }});\n{WRONG_WAY}"),
    );
    let run = &json(&hssv(&["run", &ok, "--json"]))["runs"][0];
    let pitch = check(run, "envelope pitch_deg <= 180 deg");
    assert_eq!(pitch["verdict"], "pass", "{pitch:#}");
    assert!(
        pitch["message"]
            .as_str()
            .unwrap()
            .ends_with("relaxed from 30 deg (the vehicle file): a departure study"),
        "{pitch:#}"
    );
    assert_eq!(run["verdict"], "fail", "the other limits still hold it");
}

#[test]
fn a_run_whose_only_script_check_measures_nothing_is_inconclusive_and_exits_1() {
    let d = temp_dir("inconclusive");
    // A rig metric on a simulated run: the expectation is never measured, the envelope passes.
    let file = write(
        &d,
        "unmeasured.rhai",
        "settle(0.5);\npitch_to(deg(2.0));\nhold(2.0);\nexpect(\"rig_tare_drift_n\", \"<\", 1.0);\n",
    );
    let out = hssv(&["run", &file, "--json"]);
    assert_eq!(out.status.code(), Some(1), "inconclusive is no pass: {}", text(&out));
    let v = json(&out);
    assert_eq!(v["verdict"], "inconclusive", "{v:#}");
    let c = check(&v["runs"][0], "rig_tare_drift_n < 1");
    assert_eq!(c["verdict"], "inconclusive", "{c:#}");
    assert!(c["message"].as_str().unwrap().contains("was not measured in this run"), "{c:#}");
}

#[test]
fn a_vehicle_file_with_a_tighter_envelope_fails_a_run_the_preset_passes() {
    let d = temp_dir("vehicle_envelope");
    let preset = std::fs::read_to_string(format!(
        "{}/runner/model/presets/vehicles/tunnel-scale-2015.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    // The same vehicle, allowed 2° of pitch: a 3° step is beyond it.
    let tight = preset.replace("max_pitch_deg = 30.0", "max_pitch_deg = 2.0");
    assert_ne!(tight, preset, "the preset states its envelope");
    let vehicle = write(&d, "tight.toml", &tight);
    let body = "settle(1.0);\npitch_to(deg(3.0));\nhold(4.0);\nexpect(\"overshoot_pct_max\", \"<\", 50.0);\n";
    let preset_run = write(&d, "preset.rhai", &format!("vehicle(\"tunnel-scale-2015\");\n{body}"));
    let out = hssv(&["run", &preset_run, "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let pitch = check(&json(&out)["runs"][0], "envelope pitch_deg ").clone();
    assert_eq!(
        (pitch["name"].as_str(), pitch["verdict"].as_str()),
        (Some("envelope pitch_deg <= 30 deg"), Some("pass"))
    );
    assert!(pitch["message"].as_str().unwrap().ends_with("bound from the vehicle file"), "{pitch:#}");
    let tight_run = write(&d, "tight.rhai", &format!("vehicle({vehicle:?});\n{body}"));
    let out = hssv(&["run", &tight_run, "--json"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let run = &json(&out)["runs"][0];
    assert_eq!(run["verdict"], "fail");
    let pitch = check(run, "envelope pitch_deg ");
    assert_eq!(
        (pitch["name"].as_str(), pitch["verdict"].as_str()),
        (Some("envelope pitch_deg <= 2 deg"), Some("fail")),
        "{pitch:#}"
    );
    assert_eq!(pitch["limit"]["value"], 2.0, "{pitch:#}");
    assert!(pitch["message"].as_str().unwrap().ends_with("bound from the vehicle file"), "{pitch:#}");
    // The script cannot loosen it through the vehicle: an envelope override is refused.
    let sneak = write(&d, "sneak.rhai", &format!("set(\"vehicle.envelope.max_pitch_deg\", 90.0);\n{body}"));
    let out = hssv(&["run", &sneak]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(text(&out).contains("envelope(#{"), "{}", text(&out));
}

#[test]
fn a_bound_that_differs_per_point_is_one_statistic_over_the_points_that_have_it() {
    let file = format!("{}/scenarios/sweeps/gust_frequency_bounds.rhai", env!("CARGO_MANIFEST_DIR"));
    let out = hssv(&["run", &file, "--json", "--backend", "nonlinear"]);
    assert_eq!(out.status.code(), Some(0), "every point passes: {}", text(&out));
    let v = json(&out);
    let rows: Vec<&Value> = v["result"]["stats"]["checks"]
        .as_array()
        .or_else(|| v["stats"]["checks"].as_array())
        .unwrap_or_else(|| panic!("no stats.checks: {v:#}"))
        .iter()
        .filter(|c| c["name"].as_str().unwrap().starts_with("gust_pitch_rms_deg"))
        .collect();
    assert_eq!(rows.len(), 1, "one row for the one expect_in line: {rows:#?}");
    let r = rows[0];
    assert_eq!(
        (r["passed"].as_u64(), r["runs"].as_u64(), r["fraction"].as_f64()),
        (Some(4), Some(4), Some(1.0))
    );
    assert_eq!(r["name"], "gust_pitch_rms_deg < (per point) deg in segment 'gust'");
    let t = text(&hssv(&["run", &file, "--backend", "nonlinear"]));
    let line = t.lines().find(|l| l.contains("passes gust_pitch_rms_deg")).unwrap_or_else(|| panic!("{t}"));
    assert!(line.contains("4/4") && line.contains("100.00%"), "{line}");
}

const STEP: &str = r#"describe("one 3° step");
settle(1.0);
pitch_to(deg(3.0));  hold(3.0);
"#;

/// A one-scenario suite whose baseline's `tracking_rms_deg` is `factor` × the measured value
/// (tolerance 5%), run by `hssv regress` with a JUnit file.
fn regress_with_rms_baseline(tag: &str, factor: f64) -> (Output, String) {
    let d = temp_dir(tag);
    write(&d, "step.rhai", STEP);
    let out = hssv(&["regress", d.to_str().unwrap(), "--update-baseline"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let path = d.join("baseline.json");
    let mut b: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let m = &mut b["scenarios"]["step"]["points"]["0"]["metrics"]["tracking_rms_deg"];
    let measured = m["value"].as_f64().unwrap();
    m["value"] = Value::from(measured * factor);
    m["abs"] = Value::from(0.0);
    m["rel"] = Value::from(0.05);
    std::fs::write(&path, serde_json::to_string_pretty(&b).unwrap()).unwrap();
    let junit = d.join("junit.xml");
    let out = hssv(&["regress", d.to_str().unwrap(), "--junit", junit.to_str().unwrap()]);
    (out, std::fs::read_to_string(&junit).unwrap_or_default())
}

#[test]
fn a_tolerance_fails_only_the_worse_way_and_reports_an_improvement() {
    // The baseline says 20% more RMS than flown: the run is better, and says so.
    let (out, junit) = regress_with_rms_baseline("better", 1.2);
    let t = text(&out);
    assert_eq!(out.status.code(), Some(0), "an improvement is no failure: {t}");
    assert!(t.contains("improvement: tracking_rms_deg improved: baseline"), "{t}");
    assert!(
        junit.contains("improvement: tracking_rms_deg improved") && !junit.contains("<failure"),
        "{junit}"
    );
    // 20% less RMS in the baseline than flown: worse, past 5%, fails naming the direction.
    let (out, junit) = regress_with_rms_baseline("worse", 1.0 / 1.2);
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(t.contains("tracking_rms_deg moved: baseline") && t.contains("higher is worse"), "{t}");
    assert!(junit.contains("<failure"), "{junit}");
}

server_support::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_server_stores_the_envelope_beside_the_script_and_counts_a_per_point_bound_once() {
    let s = Server::start("verdicts_server");
    let wait = Duration::from_secs(120);
    // A departure flown by the server's worker: failed, with the envelope's checks stored.
    let sub = s.submit("departs", WRONG_WAY, json!({})).await;
    let run = s.wait_final(sub["runs"][0]["id"].as_i64().unwrap(), wait).await;
    assert_eq!((run["status"].as_str(), run["verdict"].as_str()), (Some("done"), Some("fail")), "{run}");
    let pitch = check(&run, "envelope pitch_deg ");
    assert_eq!((pitch["kind"].as_str(), pitch["verdict"].as_str()), (Some("envelope"), Some("fail")), "{pitch}");
    // A bound written once and swept per point is one row of the stored statistics.
    let src = format!(
        "{}\nlet b = param(\"bound\", 50.0);\nexpect(\"overshoot_pct_max\", \"<\", b);\nsweep(\"bound\", [40.0, 50.0]);\n",
        server_support::SHORT
    );
    let sub = s.submit("per-point", &src, json!({})).await;
    let campaign = sub["campaign"]["id"].as_i64().expect("a campaign");
    for r in sub["runs"].as_array().unwrap() {
        let run = s.wait_final(r["id"].as_i64().unwrap(), wait).await;
        assert_eq!(run["verdict"], "pass", "{run}");
    }
    let st = s.get(&format!("/api/v1/campaigns/{campaign}/stats")).await.json().unwrap();
    let rows: Vec<&Value> = st["stats"]["checks"]
        .as_array()
        .unwrap_or_else(|| panic!("{st}"))
        .iter()
        .filter(|c| c["name"].as_str().unwrap().starts_with("overshoot_pct_max"))
        .collect();
    assert_eq!(rows.len(), 1, "{st}");
    assert_eq!(rows[0]["name"], "overshoot_pct_max < (per point) %", "{st}");
    assert_eq!((rows[0]["passed"].as_u64(), rows[0]["runs"].as_u64()), (Some(2), Some(2)), "{st}");
}
}

#[test]
fn rt_a_script_limit_past_a_tighter_rig_limit_is_refused_before_the_rig_moves() {
    let emu = crate::support::rig::emulator(&[]);
    let mut rig = emu.rig();
    // Inside the vehicle file's 30°, so it compiles without a reason; past the rig's 10°.
    rig.limits.max_pitch_deg = Some(10.0);
    let source = format!("envelope(#{{ pitch_deg: 25.0 }});\n{}", crate::support::rig::PLAN);
    let r = crate::rig_safety::fly("wider_than_rig", rig.clone(), &source);
    assert_eq!(r.verdict, sim::verdict::Verdict::Error, "{r:#?}");
    let e = r.error.clone().unwrap_or_default();
    assert!(
        e.contains("pre-run gate refused the rig run")
            && e.contains("pitch_deg of 25 is wider than its default of 10 (the rig limits)"),
        "{e}"
    );
    assert!(r.artifact.is_none() && r.checks.is_empty(), "refused before the timeline: {r:#?}");
    assert!(emu.lines().is_empty(), "nothing reached the rig: {:#?}", emu.lines());
    // With its reason it flies, and the envelope says where the wider limit came from.
    let source =
        format!("envelope(#{{ pitch_deg: 25.0, reason: \"a rig check\" }});\n{}", crate::support::rig::PLAN);
    let r = crate::rig_safety::fly("wider_than_rig_reason", rig, &source);
    assert!(r.error.is_none(), "{:?}", r.error);
    let pitch = r.checks.iter().find(|c| c.name.starts_with("envelope pitch_deg ")).unwrap();
    assert_eq!(pitch.bound, "<= 25 deg", "{pitch:?}");
}

/// The reference controller's file as `hssv design` writes a 0.125 s design: `expected.delay_s`.
fn designed_at(dir: &std::path::Path, delay: Value) -> String {
    let preset = concat!(env!("CARGO_MANIFEST_DIR"), "/runner/model/presets/controllers/reference.json");
    let mut c: Value = serde_json::from_str(&std::fs::read_to_string(preset).unwrap()).unwrap();
    c["expected"] = serde_json::json!({ "delay_s": delay });
    std::fs::create_dir_all(dir).unwrap();
    let file = dir.join("designed.json");
    std::fs::write(&file, c.to_string()).unwrap();
    file.to_str().unwrap().to_string()
}

#[test]
fn the_delay_is_an_option_in_ms_and_a_rigs_gate_delay_that_differs_is_a_warning_naming_both() {
    let dir = std::env::temp_dir().join(format!("hssv-analyze-rig-delay-{}", std::process::id()));
    let file = designed_at(&dir, serde_json::json!(0.125));
    let analyze = |extra: &[&str]| {
        let mut a = vec!["analyze", "--vehicle", "tunnel-scale-2015", "--controller", &file];
        a.extend_from_slice(extra);
        hssv(&a)
    };
    // --delay-ms is the analysed delay; the same figures as the design's own default.
    let design = json(&analyze(&["--json"]));
    let at_ms = json(&analyze(&["--json", "--delay-ms", "125"]));
    assert_eq!(
        (design["loop"]["delay_s"].as_f64(), at_ms["loop"]["delay_s"].as_f64()),
        (Some(0.125), Some(0.125))
    );
    assert_eq!(design["loop"]["inner"], at_ms["loop"]["inner"]);
    let at_100 = json(&analyze(&["--json", "--delay-ms", "100"]));
    assert_eq!(at_100["loop"]["delay_s"], 0.1);

    // A rig whose gate analyses the loop at 0.12 s: a rig TOML, and a server's `[rig]` section.
    let rig = dir.join("tunnel-1.toml");
    std::fs::write(
        &rig,
        "[transducer]\nhost = \"127.0.0.1\"\n[link]\nhost = \"127.0.0.1\"\n[gate.loop]\ndelay_s = 0.12\n",
    )
    .unwrap();
    let server = dir.join("hssv.toml");
    std::fs::write(
        &server,
        "[server]\nbind = \"127.0.0.1:0\"\n[rig.transducer]\nhost = \"127.0.0.1\"\n[rig.link]\nhost = \"127.0.0.1\"\n[rig.gate.loop]\ndelay_s = 0.12\n",
    )
    .unwrap();
    for config in [&rig, &server] {
        let v = json(&analyze(&["--json", "--rig", config.to_str().unwrap()]));
        let w: Vec<&str> = v["warnings"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
        let rig_warning = w.iter().find(|w| w.contains("rig's gate")).unwrap_or_else(|| panic!("{w:?}"));
        assert!(
            rig_warning.contains("analysed at 0.125 s")
                && rig_warning.contains("at 0.12 s ([gate.loop] delay_s)"),
            "{rig_warning}"
        );
        assert_eq!(
            v["delays"],
            serde_json::json!({"analysed_s": 0.125, "design_s": 0.125, "simulated_s": 0.1, "rig_s": 0.12}),
            "{v}"
        );
    }
    // In text too, before the report; a rig at the analysed delay warns about nothing of its own.
    let out = analyze(&["--rig", rig.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.lines().any(|l| l.starts_with("warning: ") && l.contains("rig's gate") && l.contains("0.12 s")),
        "{text}"
    );
    let same = json(&analyze(&["--json", "--delay-ms", "120", "--rig", rig.to_str().unwrap()]));
    assert!(
        !same["warnings"].as_array().unwrap().iter().any(|w| w.as_str().unwrap().contains("rig's gate")),
        "{same}"
    );

    // Every bad input is refused naming it: the option, the rig file, the file's design delay.
    let out = analyze(&["--delay-ms=5000"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--delay-ms must be between 0 and 2000 ms, got 5000")
    );
    let bad_rig = dir.join("bad.toml");
    std::fs::write(&bad_rig, "[gate.loop]\ndelay_s = -1\n").unwrap();
    let out = analyze(&["--rig", bad_rig.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("bad.toml"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let huge = designed_at(&dir.join("huge"), serde_json::json!(1e9));
    let out = hssv(&["analyze", "--vehicle", "tunnel-scale-2015", "--controller", &huge]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("expected.delay_s"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

crate::support::server::both! {
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_servers_loop_analysis_of_a_controller_is_at_its_design_delay() {
    let dir = crate::support::server::fresh_dir("analyze_delay_server");
    let s = crate::support::server::Server::start_in(&dir, &[]);
    let path = designed_at(&dir.join("files"), serde_json::json!(0.125));
    let mut file: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    file["name"] = serde_json::json!("designed-125");
    let up = s.post("/api/v1/controllers", &file).await;
    assert_eq!(up.status, 201, "{}", up.text());
    let plot = s.get("/api/v1/controllers/designed-125/analysis").await.json().unwrap();
    assert_eq!(plot["report"]["delay_s"], 0.125, "{}", plot["report"]);
    let details = s.get("/api/v1/controllers/designed-125").await.json().unwrap();
    assert_eq!(details["analysis"]["delay_s"], 0.125, "{details}");
    // The CLI's figures at that delay are the server's.
    let cli = json(&hssv(&["analyze", "--vehicle", "tunnel-scale-2015", "--controller", &path, "--json"]));
    assert_eq!(plot["report"]["inner"]["gain_margin"], cli["loop"]["inner"]["gain_margin"], "{}", plot["report"]);
}
}
