//! End-to-end: `hssv run` executes scenarios, judges them and records MCAP files
//! that read back with every channel.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).output().expect("the hssv binary runs")
}

fn root(rel: &str) -> String {
    format!("{}/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hssv-run-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn json(out: &Output) -> Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!("{e}: {}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
    })
}

fn write_scenario(dir: &Path, name: &str, src: &str) -> String {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, src).unwrap();
    p.display().to_string()
}

#[test]
fn the_paper_scenario_passes_and_its_recording_has_every_channel() {
    let out_dir = temp_dir("paper");
    let out = hssv(&[
        "run",
        &root("scenarios/paper/fig12_tracking_and_gust.rhai"),
        "--json",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let v = json(&out);
    assert_eq!(v["verdict"], "pass");
    let run = &v["runs"][0];
    for key in ["verdict", "metrics", "checks", "params", "artifact"] {
        assert!(run.get(key).is_some(), "run has no {key}: {run}");
    }
    let m = &run["metrics"];
    assert!(m["fit_theta_pct"].as_f64().unwrap() > 90.0, "{m}");
    assert!(m["fit_q_pct"].is_number());
    for c in run["checks"].as_array().unwrap() {
        assert_eq!(c["verdict"], "pass", "{c}");
        assert!(c["measured"].is_number(), "a check reports its measured value: {c}");
    }

    let rec = record::read(run["artifact"].as_str().unwrap()).expect("the MCAP reads back");
    assert!(rec.complete, "the file was finished");
    // One wide sample channel (state, references, commands, deflections, forces, gust, raw
    // transducer) and the prediction, each CDR with its ROS 2 message definition.
    for topic in ["/sample", "/prediction"] {
        let ch = rec.channels.get(topic).unwrap_or_else(|| panic!("no channel {topic}"));
        assert_eq!(ch.schema_encoding, "ros2msg");
        assert_eq!(ch.message_encoding, "cdr");
        // 62 s at 200 Hz, both ends included.
        assert_eq!(rec.topic(topic).len(), 12_401, "{topic}");
    }
    let fields: std::collections::BTreeMap<String, record::Prim> =
        rec.channels["/sample"].fields.iter().cloned().collect();
    for f in [
        "theta_deg",
        "theta_ref_deg",
        "cav_cmd_deg",
        "cav_deg",
        "fin_deg",
        "cav_n",
        "fin_n",
        "gust_angle_deg",
        "fz_counts",
        "ty_counts",
    ] {
        assert!(fields.contains_key(f), "/sample has no field {f}");
    }
    let events = rec.topic("/events");
    assert!(events.iter().any(|e| e.value["message"] == "gust on"), "gust on is an event");
    assert_eq!(rec.channels["/events"].schema_name, "foxglove.Log");
    let gust_on_ns = events.iter().find(|e| e.value["message"] == "gust on").unwrap().log_time_ns;
    assert_eq!(gust_on_ns, 42_000_000_000, "log time is ns from the run start");
    let meta = &rec.metadata["run"];
    for key in ["scenario_hash", "plan", "parameters", "seed", "software_version"] {
        assert!(meta.contains_key(key), "run metadata lacks {key}");
    }
    assert_eq!(rec.metadata["results"]["verdict"], "pass");
    let _ = std::fs::remove_dir_all(&out_dir);
}

#[test]
fn a_sweep_runs_every_point_with_its_values() {
    let out = hssv(&["run", &root("scenarios/sweeps/outer_gain.rhai"), "--json", "--backend", "nonlinear"]);
    let v = json(&out);
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4);
    let gains: Vec<f64> = runs.iter().map(|r| r["params"]["controller.outer_kp"].as_f64().unwrap()).collect();
    assert_eq!(gains, [1.5, 2.0, 2.5, 3.0]);
    let idx: Vec<u64> = runs.iter().map(|r| r["index"].as_u64().unwrap()).collect();
    assert_eq!(idx, [0, 1, 2, 3]);
    // A higher outer gain overshoots more: the swept value really reached the controller.
    let os: Vec<f64> = runs.iter().map(|r| r["metrics"]["overshoot_pct_max"].as_f64().unwrap()).collect();
    assert!(os.windows(2).all(|w| w[1] > w[0]), "{os:?}");
}

#[test]
fn a_failing_expectation_exits_1_with_the_measured_value_beside_the_bound() {
    let dir = temp_dir("fail");
    let path = write_scenario(
        &dir,
        "strict.rhai",
        "backend(\"nonlinear\");\nsettle(1.0);\npitch_to(deg(5.0));\nhold(3.0);\nexpect(\"overshoot_pct_max\", \"<\", 1.0);\n",
    );
    let out = hssv(&["run", &path, "--json"]);
    assert_eq!(out.status.code(), Some(1));
    let v = json(&out);
    assert_eq!(v["verdict"], "fail");
    let check = &v["runs"][0]["checks"][0];
    assert_eq!(check["verdict"], "fail");
    assert!(check["measured"].as_f64().unwrap() > 1.0);
    assert_eq!(check["bound"], "< 1");
    // The bound as numbers with a margin, and the place as `check --json` gives it.
    assert_eq!(check["limit"], serde_json::json!({"op": "<", "value": 1.0, "unit": "%"}));
    let margin = check["margin"].as_f64().unwrap();
    assert!((margin - (1.0 - check["measured"].as_f64().unwrap())).abs() < 1e-12, "{check}");
    assert_eq!(check["at"], serde_json::json!({"line": 5, "column": 1}));
    // A per-step failure names its step and when it started.
    assert_eq!(check["step"], serde_json::json!({"index": 0, "t_s": 1.0}));
    let text = hssv(&["run", &path]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("(line 5, column 1): measured") && text.contains("at step #0 at 1.000 s"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn settings_from_the_command_line_reach_the_run() {
    let dir = temp_dir("set");
    let path = write_scenario(&dir, "s.rhai", "settle(0.5);\npitch_to(deg(4.0));\nhold(3.0);\n");
    let run = |extra: &[&str]| {
        let mut args = vec!["run", path.as_str(), "--json", "--backend", "nonlinear"];
        args.extend_from_slice(extra);
        json(&hssv(&args))["runs"][0]["metrics"]["overshoot_pct_max"].as_f64().unwrap()
    };
    let base = run(&[]);
    let delayed = run(&["--set", "backend.delay_s=0.15"]);
    assert!(delayed > base + 1.0, "more delay, more overshoot: {base} → {delayed}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_exits_2_with_a_clear_message_and_writes_nothing() {
    let dir = temp_dir("bad");
    let cases: [(&str, &str, &[&str], &str); 7] = [
        ("syntax.rhai", "settle(1.0);\npitch_to(deg(5.0)\nhold(1.0);\n", &[], "line 3"),
        ("loop.rhai", "settle(1.0);\nloop { }\n", &[], "line 2"),
        ("metric.rhai", "settle(1.0);\nexpect(\"overshoot\", \"<\", 1.0);\n", &[], "overshoot"),
        ("range.rhai", "settle(1.0);\npitch_to(deg(80.0));\nhold(1.0);\n", &[], "line 2"),
        ("hold.rhai", "hold(-1.0);\n", &[], "line 1"),
        ("param.rhai", "settle(1.0);\n", &["--set", "vehicle.fin_lift=3.0"], "fin_lift"),
        ("backend.rhai", "settle(1.0);\n", &["--backend", "warp"], "warp"),
    ];
    for (name, src, extra, want) in cases {
        let path = write_scenario(&dir, name, src);
        let out_dir = dir.join(format!("{name}.out"));
        let mut args = vec!["run", path.as_str(), "--out", out_dir.to_str().unwrap()];
        args.extend_from_slice(extra);
        let out = hssv(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(want), "{name}: {err}");
        assert!(!out_dir.exists(), "{name}: nothing is written for a bad scenario");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn mcap_files(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .map_or(0, |d| d.filter(|e| e.as_ref().unwrap().path().extension().is_some()).count())
}

#[test]
fn record_policies_and_campaign_statistics_of_a_seed_sweep() {
    let dir = temp_dir("policy");
    // Four seeds that all pass a loose bound and all fail an impossible one.
    let src = "settle(0.3); pitch_to(deg(2.0)); hold(1.2); sweep(\"seed\", 1..=4);
               expect(\"overshoot_pct_max\", \"<\", 1000.0);";
    let passing = write_scenario(&dir, "seeds.rhai", src);
    let impossible = "expect(\"tracking_rms_deg\", \"<\", 0.000000001)";
    let failing = write_scenario(
        &dir,
        "fails.rhai",
        &src.replace("expect(\"overshoot_pct_max\", \"<\", 1000.0)", impossible),
    );
    let run = |file: &str, tag: &str, extra: &[&str]| {
        let out_dir = dir.join(tag);
        let mut args = vec!["run", file, "--json", "--out", out_dir.to_str().unwrap()];
        args.extend_from_slice(extra);
        let out = hssv(&args);
        (json(&out), mcap_files(&out_dir), out.status.code())
    };
    let (v, files, code) = run(&passing, "default", &[]);
    assert_eq!((files, code), (4, Some(0)), "a small sweep records every run by default");
    let (_, files, _) = run(&passing, "failures", &["--record", "failures"]);
    assert_eq!(files, 0, "--record failures keeps no passing run");
    let (vf, files, code) = run(&failing, "failures-fail", &["--record", "failures"]);
    assert_eq!((files, code), (4, Some(1)), "--record failures keeps every failing run");
    let (vn, files, _) = run(&failing, "none", &["--record", "none"]);
    assert_eq!(files, 0, "--record none keeps nothing");
    for r in vn["runs"].as_array().unwrap().iter().chain(vf["runs"].as_array().unwrap()) {
        assert_eq!(r["verdict"], "fail");
        assert!(
            r["metrics"]["overshoot_pct_max"].is_number() && r["checks"][0]["measured"].is_number(),
            "{r}"
        );
    }

    // The statistics agree with the runs they summarise.
    let st = &v["stats"];
    assert_eq!(st["runs"], 4);
    let os: Vec<f64> = v["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["metrics"]["overshoot_pct_max"].as_f64().unwrap())
        .collect();
    let m = &st["metrics"]["overshoot_pct_max"];
    let mean = os.iter().sum::<f64>() / 4.0;
    assert!((m["mean"].as_f64().unwrap() - mean).abs() < 1e-9, "{m}");
    let max = os.iter().copied().fold(f64::MIN, f64::max);
    assert_eq!(m["max"].as_f64().unwrap(), max);
    assert_eq!(
        m["histogram"]["counts"].as_array().unwrap().iter().map(|c| c.as_u64().unwrap()).sum::<u64>(),
        4
    );
    let c = &st["checks"][0];
    assert_eq!((c["passed"].as_u64(), c["runs"].as_u64()), (Some(4), Some(4)), "{c}");
    assert!(c["ci95_low"].as_f64().unwrap() > 0.39 && c["ci95_high"] == 1.0, "{c}");
    assert_eq!(vf["stats"]["checks"][0]["passed"], 0);

    let text = hssv(&["run", &passing]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("campaign statistics over 4 runs"), "{text}");
    assert!(text.contains("overshoot_pct_max") && text.contains("95% CI"), "{text}");

    let bad = hssv(&["run", &passing, "--record", "some"]);
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("--record") && err.contains("'some'"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
