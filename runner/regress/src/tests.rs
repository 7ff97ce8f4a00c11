use super::baseline::{Baseline, Judge, MetricBaseline, Tolerance, TraceBaseline, TraceSettings};
use super::compare::compare_metrics;
use super::json_fmt;
use super::robust::stat;
use super::signal::compare_trace;
use super::tolerances::Worse;
use super::trace::{decimate, interpolate};
use chart::svg::ticks;
use chart::text::escape;
use std::collections::BTreeMap;

/// A smooth step response sampled at 200 Hz, delayed by `lag` s, in degrees.
fn response(lag: f64, gain: f64) -> (Vec<f64>, Vec<f64>) {
    let t: Vec<f64> = (0..=2000).map(|k| k as f64 * 0.005).collect();
    let y = t
        .iter()
        .map(|&t| {
            let s = t - 1.0 - lag;
            if s < 0.0 { 0.0 } else { gain * 5.0 * (1.0 - (-s / 0.3).exp()) }
        })
        .collect();
    (t, y)
}

fn settings(abs_deg: f64, rel: f64, lag_s: f64) -> TraceSettings {
    TraceSettings { abs_deg, rel, lag_s, rate_hz: 20.0 }
}

#[test]
fn a_tolerance_is_the_larger_of_absolute_and_relative() {
    let t = Tolerance { abs: 3.0, rel: 0.15, worse: None };
    assert_eq!(t.allowed(10.0), 3.0);
    assert_eq!(t.allowed(-40.0), 6.0);
    assert!(t.holds(40.0, 46.0) && !t.holds(40.0, 46.1) && !t.holds(40.0, f64::NAN));
    assert_eq!(t.describe(40.0, "%"), "±max(3, 15%) = ±6 %");
}

#[test]
fn interpolation_and_decimation_align_by_straight_lines() {
    let (t, y) = ([0.0, 1.0, 2.0], [0.0, 10.0, 0.0]);
    assert_eq!(interpolate(&t, &y, 0.25), Some(2.5));
    assert_eq!(interpolate(&t, &y, 2.0), Some(0.0));
    assert_eq!(interpolate(&t, &y, 2.5), None);
    let d = decimate(&t, &y, 4.0);
    assert_eq!(d.theta_deg.len(), 9);
    assert_eq!(d.theta_deg[1], 2.5);
}

#[test]
fn an_unchanged_trace_passes_at_zero_shift() {
    let (t, y) = response(0.0, 1.0);
    let base = decimate(&t, &y, 20.0);
    let c = compare_trace(&t, &y, &base, &settings(0.0, 0.0, 0.1));
    assert!(c.ok, "{}", c.message());
    assert_eq!(c.best_shift_s, 0.0);
}

#[test]
fn a_lag_within_the_allowance_passes_and_beyond_it_fails() {
    let (t, y) = response(0.0, 1.0);
    let base = decimate(&t, &y, 20.0);
    let (t2, late) = response(0.05, 1.0);
    let c = compare_trace(&t2, &late, &base, &settings(0.05, 0.0, 0.1));
    assert!(c.ok, "{}", c.message());
    assert!((c.best_shift_s - 0.05).abs() < 1e-9, "{}", c.best_shift_s);
    let c = compare_trace(&t2, &late, &base, &settings(0.05, 0.0, 0.0));
    assert!(!c.ok);
    assert!(c.message().contains("left the band"), "{}", c.message());
    assert!(c.at_s >= 1.0 && c.at_s < 1.5, "first part of the step: {}", c.at_s);
}

#[test]
fn an_amplitude_change_fails_outside_the_band_whatever_the_shift() {
    let (t, y) = response(0.0, 1.0);
    let base = decimate(&t, &y, 20.0);
    let (_, big) = response(0.0, 1.3);
    let c = compare_trace(&t, &big, &base, &settings(0.5, 0.1, 0.1));
    assert!(!c.ok);
    assert!(c.measured_deg > c.baseline_deg + c.allowed_deg, "{c:?}");
    // 30% more is 1.5° off on the 5° plateau against max(0.5°, 10%); 5% more stays inside.
    let (_, ok) = response(0.0, 1.05);
    assert!(compare_trace(&t, &ok, &base, &settings(0.5, 0.1, 0.1)).ok);
}

#[test]
fn a_run_of_another_length_fails_the_trace() {
    let (t, y) = response(0.0, 1.0);
    let base = decimate(&t[..1000], &y[..1000], 20.0);
    let c = compare_trace(&t, &y, &base, &settings(0.5, 0.1, 0.1));
    assert!(!c.ok);
    assert!(c.message().contains("length changed"), "{}", c.message());
}

#[test]
fn statistics_are_taken_towards_worse() {
    let v: Vec<f64> = (1..=21).map(f64::from).collect();
    let hi = stat(&v, true).unwrap();
    assert_eq!((hi.worst, hi.p50, hi.p95), (21.0, 11.0, 20.0));
    let lo = stat(&v, false).unwrap();
    assert_eq!((lo.worst, lo.p50, lo.p95), (1.0, 11.0, 2.0));
    assert_eq!(hi.judged(Judge::P95), 20.0);
    assert!(stat(&[f64::NAN], true).is_none());
    assert_eq!(Judge::P95.allowed_failures(8), 0);
    assert_eq!(Judge::P95.allowed_failures(40), 2);
    assert_eq!(Judge::Worst.allowed_failures(40), 0);
}

#[test]
fn a_metric_missing_from_the_run_fails_and_a_new_one_is_listed() {
    let base = BTreeMap::from([
        ("overshoot_pct_max".to_string(), MetricBaseline { value: 16.0, abs: 3.0, rel: 0.15, worse: None }),
        ("gust_pitch_rms_deg".to_string(), MetricBaseline { value: 0.9, abs: 0.05, rel: 0.1, worse: None }),
    ]);
    let run =
        BTreeMap::from([("overshoot_pct_max".to_string(), 17.0), ("tracking_rms_deg".to_string(), 1.5)]);
    let c = compare_metrics(&base, &run);
    let get = |m: &str| c.iter().find(|x| x.metric == m).unwrap();
    assert!(get("overshoot_pct_max").ok);
    let missing = get("gust_pitch_rms_deg");
    assert!(!missing.ok && missing.message().contains("did not measure"), "{}", missing.message());
    assert!(get("tracking_rms_deg").ok && get("tracking_rms_deg").baseline.is_none());
}

#[test]
fn only_a_change_the_worse_way_fails_and_an_improvement_is_reported() {
    let entry = |value, worse| MetricBaseline { value, abs: 0.05, rel: 0.05, worse };
    let base = BTreeMap::from([
        ("tracking_rms_deg".to_string(), entry(0.8431, None)),
        ("fit_theta_pct".to_string(), entry(96.0, None)),
        ("gust_pitch_rms_deg".to_string(), entry(0.9, Some(Worse::Either))),
        ("cav_deflection_max_deg".to_string(), entry(4.0, Some(Worse::Lower))),
    ]);
    let run = BTreeMap::from([
        ("tracking_rms_deg".to_string(), 0.7636),
        ("fit_theta_pct".to_string(), 90.0),
        ("gust_pitch_rms_deg".to_string(), 0.7),
        ("cav_deflection_max_deg".to_string(), 5.0),
    ]);
    let c = compare_metrics(&base, &run);
    let get = |m: &str| c.iter().find(|x| x.metric == m).unwrap();
    let rms = get("tracking_rms_deg");
    assert!(rms.ok && rms.improved, "RMS fell: better");
    assert!(rms.message().starts_with("tracking_rms_deg improved: baseline 0.8431"), "{}", rms.message());
    let fit = get("fit_theta_pct");
    assert!(!fit.ok && !fit.improved && fit.message().contains("lower is worse"), "{}", fit.message());
    assert!(!get("gust_pitch_rms_deg").ok, "two-sided when the entry says either");
    assert!(get("cav_deflection_max_deg").improved, "the entry overrides the default direction");
    assert_eq!(super::tolerances::default_worse("overshoot_pct_max"), Worse::Higher);
    assert_eq!(super::tolerances::default_worse("phase_margin_deg"), Worse::Lower);
    assert_eq!(super::tolerances::default_worse("something_else"), Worse::Either);
}

#[test]
fn a_baseline_survives_its_own_file_format() {
    let mut b = Baseline::default();
    let mut s = super::baseline::ScenarioBaseline::default();
    s.points.insert(
        0,
        super::baseline::PointBaseline {
            params: BTreeMap::new(),
            seed: 1,
            metrics: BTreeMap::from([(
                "overshoot_pct_max".into(),
                MetricBaseline { value: 16.5, abs: 3.0, rel: 0.15, worse: Some(Worse::Lower) },
            )]),
            robust: BTreeMap::new(),
            theta: Some(TraceBaseline { rate_hz: 20.0, theta_deg: vec![0.0, 0.5, -1.25] }),
        },
    );
    s.agreement.insert("fit_q_pct".into(), Some(40.0));
    b.scenarios.insert("steps \"quoted\"".into(), s);
    let text = json_fmt::to_string(&b).unwrap();
    assert!(text.contains("\"theta_deg\": [0.0, 0.5, -1.25]"), "{text}");
    assert!(text.contains("{\"value\": 16.5, \"abs\": 3.0, \"rel\": 0.15, \"worse\": \"lower\"}"), "{text}");
    assert!(text.starts_with("{\n  \"format\""), "{text}");
    assert_eq!(Baseline::parse(&text).unwrap(), b);
}

#[test]
fn bad_baselines_are_refused_with_the_field_named() {
    let err = |text: &str| Baseline::parse(text).unwrap_err().to_string();
    let head = r#""format": "hssv-regression-baseline", "version": 1"#;
    assert!(err("{").contains("not a valid baseline"));
    assert!(err(r#"{"format": "x", "version": 1}"#).contains("format must be"));
    assert!(err(&format!("{{{head}, \"colour\": 1}}")).contains("colour"));
    let bad_tol = format!("{{{head}, \"defaults\": {{\"tolerances\": {{\"x\": {{\"abs\": -1}}}}}}}}");
    assert!(err(&bad_tol).contains("defaults.tolerances.x.abs"), "{}", err(&bad_tol));
    let robust = |r: &str| format!("{{{head}, \"scenarios\": {{\"s\": {{\"robust\": {r}}}}}}}");
    assert!(err(&robust(r#"{"seeds": 0}"#)).contains("scenarios.s.robust.seeds"));
    assert!(err(&robust(r#"{"seeds": 2, "perturb": {"vehicle.nope": [-0.1, 0.1]}}"#)).contains("nope"));
    assert!(
        err(&robust(r#"{"seeds": 2, "perturb": {"backend.noise": [-0.1, 0.1]}}"#)).contains("not a number")
    );
    assert!(
        err(&robust(r#"{"seeds": 2, "perturb": {"vehicle.sigma": [0.1, -0.1]}}"#))
            .contains("not a symmetric")
    );
    let e = err(&robust(r#"{"seeds": 2, "perturb": {"vehicle.sigma": "gauss(0.1)"}}"#));
    assert!(e.contains("scenarios.s.robust.perturb.vehicle.sigma") && e.contains("uniform_rel(r)"), "{e}");
    assert!(
        Baseline::parse(&robust(r#"{"seeds": 2, "perturb": {"vehicle.sigma": "normal_rel(0.05)"}}"#)).is_ok()
    );
    assert!(err(&robust(r#"{"seeds": 2, "judge": "p99"}"#)).contains("p99"));
    let floor = format!("{{{head}, \"defaults\": {{\"agreement\": {{\"fit_x\": 50}}}}}}");
    assert!(err(&floor).contains("unknown agreement metric 'fit_x'"));
    assert!(Baseline::parse(&format!("{{{head}}}")).is_ok());
}

#[test]
fn xml_escaping_covers_markup_quotes_and_control_characters() {
    assert_eq!(escape("a<b & \"c\" 'd'>"), "a&lt;b &amp; &quot;c&quot; &apos;d&apos;&gt;");
    assert_eq!(escape("x\u{1}y\nz"), "x\u{FFFD}y&#10;z");
    assert_eq!(chart::text::escape_text("x\ny"), "x\ny");
}

#[test]
fn ticks_are_round_numbers_inside_the_range() {
    assert_eq!(ticks(0.0, 26.0, 8), vec![0.0, 5.0, 10.0, 15.0, 20.0, 25.0]);
    let t = ticks(-5.6, 6.1, 6);
    assert_eq!(t.first(), Some(&-4.0));
    assert_eq!(t.last(), Some(&6.0));
}
