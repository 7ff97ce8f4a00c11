//! Shared work across the points of a plan, and the recording policies.

use super::*;
use scenario::{ScenarioOptions, compile_str};
use std::sync::atomic::AtomicU32;

fn plan(src: &str) -> Plan {
    compile_str(src, "mc", &ScenarioOptions::default()).unwrap_or_else(|e| panic!("{e}\n{src}")).plan
}

/// A short closed-loop maneuver: settle, a 2° step, hold, the gust on and off (events).
const STEP: &str = "settle(0.3); pitch_to(deg(2.0)); hold(1.2); gust_on(0.5); hold(0.3); gust_off();";

fn temp_dir(name: &str) -> PathBuf {
    static N: AtomicU32 = AtomicU32::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    let d = std::env::temp_dir().join(format!("hssv-mc-{name}-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn recordings(dir: &std::path::Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn run_shared(p: &Plan, out_dir: Option<PathBuf>) -> (PlanResult, Arc<Shared>) {
    let shared = Arc::new(Shared::for_plan(8));
    let opts = RunOptions { out_dir, threads: 2, shared: Some(shared.clone()), ..RunOptions::default() };
    (run_plan(p, &opts, &|_, _| {}), shared)
}

#[test]
fn a_seed_sweep_computes_one_prediction_and_the_same_results_as_alone() {
    let p = plan(&format!("{STEP} sweep(\"seed\", 1..=6);"));
    let (r, shared) = run_shared(&p, None);
    assert_eq!(r.runs.len(), 6);
    assert_eq!(shared.predictions_computed(), 1, "one prediction for six seeds");
    // Different seeds fly different noise, and a point run alone gives the same figures.
    assert_ne!(r.runs[0].metrics, r.runs[1].metrics);
    let points = p.points();
    let alone = run_point(&points[3], &RunOptions::default(), &mut Discard);
    assert_eq!(alone.metrics, r.runs[3].metrics);
    assert_eq!(alone.verdict, r.runs[3].verdict);
}

#[test]
fn points_that_change_the_model_each_get_their_own_prediction() {
    let p =
        plan(&format!("{STEP} sweep_grid(#{{\"controller.outer_kp\": [1.5, 2.5], \"seed\": [1, 2, 3]}});"));
    let (r, shared) = run_shared(&p, None);
    assert_eq!(r.runs.len(), 6);
    assert_eq!(shared.predictions_computed(), 2, "one prediction per gain, whatever the seeds");
}

#[test]
fn each_recording_policy_keeps_what_it_says() {
    // Two gains with different overshoots; a bound between them fails exactly one.
    let probe = plan(&format!("{STEP} sweep(\"controller.outer_kp\", [1.5, 3.0]);"));
    let (r, _) = run_shared(&probe, None);
    let os: Vec<f64> = r.runs.iter().map(|x| x.metrics["overshoot_pct_max"]).collect();
    assert!((os[0] - os[1]).abs() > 0.2, "the gains overshoot differently: {os:?}");
    let bound = (os[0] + os[1]) / 2.0;
    let failing = if os[0] > os[1] { 0 } else { 1 };
    for (policy, want) in [("all", vec![0, 1]), ("failures", vec![failing]), ("none", vec![])] {
        let src = format!(
            "{STEP} record(\"{policy}\"); expect(\"overshoot_pct_max\", \"<\", {bound});
             sweep(\"controller.outer_kp\", [1.5, 3.0]);"
        );
        let dir = temp_dir(policy);
        let (r, _) = run_shared(&plan(&src), Some(dir.clone()));
        // Named by the swept gain (see `file_stem`).
        let names: Vec<String> =
            want.iter().map(|i| format!("mc-outer_kp={}.mcap", ["1.5", "3.0"][*i])).collect();
        assert_eq!(recordings(&dir), names, "record(\"{policy}\")");
        for run in &r.runs {
            // Metrics, checks and the verdict whatever the policy.
            assert!(run.metrics.contains_key("overshoot_pct_max"), "{policy}");
            assert_eq!(run.checks.iter().filter(|c| c.kind != "envelope").count(), 1, "{policy}");
            let passed = run.verdict == Verdict::Pass;
            assert_eq!(passed, run.index != failing, "{policy}: run {}", run.index);
            assert_eq!(run.artifact.is_some(), want.contains(&run.index), "{policy}: run {}", run.index);
        }
        // A failure recorded after the run holds the same samples and events as one recorded live.
        if policy == "failures" {
            let rec = record::read(dir.join(&names[0])).unwrap();
            let all = temp_dir("all-again");
            let src_all = src.replace("record(\"failures\")", "record(\"all\")");
            run_shared(&plan(&src_all), Some(all.clone()));
            let live = record::read(all.join(&names[0])).unwrap();
            for topic in ["/sample", "/prediction", "/events"] {
                let a: Vec<_> = rec.topic(topic).iter().map(|m| (m.log_time_ns, &m.value["t_s"])).collect();
                let b: Vec<_> = live.topic(topic).iter().map(|m| (m.log_time_ns, &m.value["t_s"])).collect();
                assert_eq!(a.len(), b.len(), "{topic}");
                assert!(!a.is_empty(), "{topic} has messages");
                assert_eq!(a, b, "{topic}");
            }
            let body = |r: &record::Recording, topic: &str| -> Vec<serde_json::Value> {
                r.topic(topic).iter().map(|m| m.value.clone()).collect()
            };
            for topic in ["/sample", "/prediction"] {
                assert_eq!(body(&rec, topic), body(&live, topic), "{topic}");
            }
            let texts = |r: &record::Recording| -> Vec<serde_json::Value> {
                r.topic("/events").iter().map(|m| m.value["message"].clone()).collect()
            };
            assert_eq!(texts(&rec), texts(&live));
            assert_eq!(rec.metadata["results"]["verdict"], "fail");
            std::fs::remove_dir_all(all).unwrap();
        }
        std::fs::remove_dir_all(dir).unwrap();
    }
}

#[test]
fn a_large_sweep_records_its_failures_and_first_point_unless_told() {
    let big = plan(&format!("{STEP} sweep(\"seed\", 1..=101);"));
    let points = big.points();
    assert_eq!(points[0].config.record_policy(), RecordPolicy::All);
    assert!(points[1..].iter().all(|p| p.config.record_policy() == RecordPolicy::Failures));
    let told = plan(&format!("{STEP} record(\"all\"); sweep(\"seed\", 1..=101);"));
    assert!(told.points().iter().all(|p| p.config.record_policy() == RecordPolicy::All));
    let small = plan(&format!("{STEP} sweep(\"seed\", 1..=100);"));
    assert!(small.points().iter().all(|p| p.config.record_policy() == RecordPolicy::All));
    let e = compile_str("record(\"some\");", "x", &ScenarioOptions::default()).unwrap_err().to_string();
    assert!(e.contains("unknown recording policy 'some'") && e.contains("all, failures, none"), "{e}");
}

#[test]
fn the_predicted_margins_are_metrics_a_script_checks_and_a_longer_delay_erodes_them() {
    let p = plan(&format!(
        "{STEP} expect(\"predicted_inner_phase_margin_deg\", \">\", 30.0); sweep(\"backend.delay_s\", [0.1, 0.15]);"
    ));
    let (r, _) = run_shared(&p, None);
    let m = |i: usize, name: &str| r.runs[i].metrics.get(name).copied().unwrap_or_else(|| panic!("{name}"));
    // The reference controller at the paper's 0.1 s: docs/model.md §10's table.
    let pm = m(0, "predicted_inner_phase_margin_deg");
    assert!((pm - 71.9).abs() < 0.3, "{pm}");
    let gm = m(0, "predicted_inner_gain_margin_db");
    assert!((gm - 20.0 * 3.85f64.log10()).abs() < 0.1, "{gm}");
    assert!((m(0, "predicted_sensitivity_peak") - 1.39).abs() < 0.02);
    assert!((m(0, "predicted_outer_gain_margin_db") - 20.0 * 4.35f64.log10()).abs() < 0.1);
    // A delay moves no gain: the same crossover loses 50 ms of its delay margin.
    assert!(m(1, "predicted_inner_phase_margin_deg") < pm);
    let lost = m(0, "predicted_delay_margin_ms") - m(1, "predicted_delay_margin_ms");
    assert!((lost - 50.0).abs() < 1.0, "{lost}");
    for run in &r.runs {
        let c = run.checks.iter().find(|c| c.name.contains("predicted_inner_phase_margin_deg")).unwrap();
        assert_eq!(c.verdict, Verdict::Pass, "{c:?}");
        assert_eq!(c.measured, run.metrics.get("predicted_inner_phase_margin_deg").copied());
    }
}

#[test]
fn an_inner_gain_scale_is_the_whole_controllers_gain_and_spends_its_gain_margin() {
    let p = plan(&format!("{STEP} sweep(\"controller.inner_gain\", [1.0, 2.0]);"));
    let (r, shared) = run_shared(&p, None);
    assert_eq!(shared.predictions_computed(), 2, "a gain is part of the model");
    let gm: Vec<f64> = r.runs.iter().map(|x| x.metrics["predicted_inner_gain_margin_db"]).collect();
    assert!((gm[0] - gm[1] - 20.0 * 2f64.log10()).abs() < 1e-3, "{gm:?}");
    let scaled = plan(&format!("{STEP} scale(\"controller.inner_gain\", 2.0);"));
    let one = run_point(&scaled.points()[0], &RunOptions::default(), &mut Discard);
    assert_eq!(one.metrics["predicted_inner_gain_margin_db"], gm[1], "scale() and set() agree at nominal 1");
    let zero = plan(&format!("{STEP} set(\"controller.inner_gain\", 0.0);"));
    let e = run_point(&zero.points()[0], &RunOptions::default(), &mut Discard);
    assert!(e.error.as_deref().is_some_and(|e| e.contains("inner_gain must be > 0")), "{:?}", e.error);
}

#[test]
fn campaign_checks_compare_points_a_trend_along_a_swept_value_and_a_reference_point() {
    let p = plan(&format!(
        "{STEP}
        expect_trend(\"predicted_inner_phase_margin_deg\", \"decreasing\", \"backend.delay_s\");
        expect_trend(\"predicted_inner_phase_margin_deg\", \"increasing\", \"backend.delay_s\");
        expect_vs_point(\"each\", \"predicted_inner_gain_margin_db\", \">\", 0);
        expect_vs_point(1, \"predicted_inner_gain_margin_db\", \"<\", 2);
        sweep(\"backend.delay_s\", [0.15, 0.1, 0.125]);"
    ));
    let (r, _) = run_shared(&p, None);
    let c = &r.campaign_checks;
    assert_eq!(c.len(), 4);
    // Written in any order, the points are taken in the order of the swept value.
    assert_eq!(c[0].verdict, Verdict::Pass, "{}", c[0].message);
    assert!(
        c[0].message.contains("at backend.delay_s=0.1 →") && c[0].margin.unwrap() > 0.0,
        "{}",
        c[0].message
    );
    assert_eq!(c[1].verdict, Verdict::Fail, "{}", c[1].message);
    assert!(c[1].message.contains("not increasing") && c[1].margin.unwrap() < 0.0, "{}", c[1].message);
    // Point 0 flies the longest delay: every other point keeps more gain margin.
    assert_eq!(c[2].verdict, Verdict::Pass, "{}", c[2].message);
    let gm = |i: usize| r.runs[i].metrics["predicted_inner_gain_margin_db"];
    assert_eq!(c[3].verdict, Verdict::Fail, "{}", c[3].message);
    assert_eq!(c[3].measured, Some(gm(1)));
    assert!((c[3].margin.unwrap() - (gm(2) - gm(1))).abs() < 1e-9, "{:?}", c[3].margin);
    assert!(c[3].bound.contains("(point #2)") && c[3].bound.contains("dB"), "{}", c[3].bound);
    assert_eq!(r.verdict, Verdict::Fail, "a failing campaign check fails the plan");
}

#[test]
fn preflight_names_every_refused_point_of_a_grid_and_passes_the_rest() {
    // backend.step_s 0.0007 is not a whole number of steps per controller sample; every seed
    // of it is refused, named by its point, and the seeds of the good step are not.
    let p =
        plan(&format!("{STEP} sweep_grid(#{{\"backend.step_s\": [0.001, 0.0007], \"seed\": [1, 2, 3]}});"));
    let points = p.points();
    let errors = preflight_errors(&p);
    let bad: Vec<usize> = points
        .iter()
        .filter(|q| q.point.as_ref().unwrap().values["backend.step_s"] == serde_json::json!(0.0007))
        .map(|q| q.point.as_ref().unwrap().index)
        .collect();
    assert_eq!(bad.len(), 3);
    assert_eq!(errors.len(), 3, "{errors:?}");
    for (e, i) in errors.iter().zip(&bad) {
        assert!(
            e.starts_with(&format!("sweep point {i}: ")) && e.contains("a whole number of loop steps"),
            "{e}"
        );
    }
    // One point alone gives the same answer as in the sweep.
    let alone = RunSpec::from_plan(&points[bad[1]]).and_then(|s| s.preflight()).unwrap_err().to_string();
    assert!(errors[1].ends_with(&alone), "{alone} vs {}", errors[1]);
    assert!(preflight_errors(&plan(&format!("{STEP} sweep(\"seed\", 1..=50);"))).is_empty());
}
