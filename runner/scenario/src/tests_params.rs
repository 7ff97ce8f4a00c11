//! Tests of parameters, paired sweeps and Monte Carlo: the script evaluated once per
//! parameter set, each point with its own timeline and bounds.

use super::tests_support::*;
use plan::{Action, Comparison, PlanLimits, TableKind, scale_of};
use serde_json::json;

const GUST_SWEEP: &str = r#"
    let f = param("gust_hz", 0.5);
    let bound = param("rms_bound", 1.5);
    settle(1.0);
    segment("gust");
    gust_on(f, deg(1.0)); hold(4.0 / f); gust_off();
    hold(1.0);
    expect_in("gust", "gust_pitch_rms_deg", "<", bound);
    sweep_zip(#{ gust_hz: [0.25, 0.5, 1.0, 2.0], rms_bound: [2.0, 1.5, 1.2, 1.0] });
"#;

#[test]
fn a_parameter_sweep_gives_each_point_its_own_timeline_and_bound() {
    let p = plan(GUST_SWEEP);
    assert_eq!(p.params["gust_hz"], json!(0.5), "the plan shows the defaults");
    let s = p.sweep.as_ref().unwrap();
    assert_eq!(s.tables[0].kind, TableKind::Zip);
    assert_eq!(s.variants.len(), 4);
    let points = p.points();
    assert_eq!(points.len(), 4);
    for (pt, (f, bound)) in points.iter().zip([(0.25, 2.0), (0.5, 1.5), (1.0, 1.2), (2.0, 1.0)]) {
        let gust = pt.timeline.events.iter().find_map(|e| match e.action {
            Action::GustOn { freq_hz, .. } => Some(freq_hz),
            _ => None,
        });
        assert_eq!(gust, Some(f));
        // Four periods of gust, a settle before and a second after.
        assert!((pt.duration() - (2.0 + 4.0 / f)).abs() < 1e-9, "{f}: {}", pt.duration());
        assert!(matches!(pt.expectations[0].comparison, Comparison::Lt { bound: b } if b == bound));
        assert_eq!(pt.params["gust_hz"], json!(f));
        assert!(pt.config.overrides.is_empty(), "parameters are not overrides");
    }
    // The variants are validated too: every point is within the default limits.
    assert!(p.violations(&PlanLimits::default()).is_empty());
}

#[test]
fn each_point_is_validated_with_its_own_parameters() {
    let src = r#"
        let f = param("gust_hz", 0.5);
        gust_on(f); hold(2.0); gust_off();
        sweep("gust_hz", [0.5, 500.0]);
    "#;
    let v = plan(src).violations(&PlanLimits::default());
    assert_eq!(v.len(), 1, "{v:?}");
    assert!(v[0].message.contains("500") && v[0].message.contains("with gust_hz=500"), "{}", v[0].message);
}

#[test]
fn a_point_whose_script_fails_names_its_parameters() {
    let src = r#"
        let s = param("step_s", 1.0);
        hold(s);
        sweep("step_s", [1.0, -1.0]);
    "#;
    let (_, _, m) = err_at(src);
    assert!(m.contains("must be >= 0") && m.contains("with step_s=-1"), "{m}");
}

#[test]
fn parameters_may_drive_set_but_not_the_sweep_or_the_presets() {
    // A gain scale: set() takes a value computed from a parameter, per point.
    let p = plan(
        r#"
        let scale = param("scale", 1.0);
        set("controller.outer_kp", 2.0 * scale);
        if scale > 1.0 { set("vehicle.iyy", 0.008); }
        hold(1.0);
        sweep("scale", [0.8, 1.0, 1.2]);
    "#,
    );
    let kp: Vec<_> = p.points().iter().map(|q| q.config.overrides["controller.outer_kp"].clone()).collect();
    assert_eq!(kp, [json!(1.6), json!(2.0), json!(2.4)]);
    let inner: Vec<_> = p.points().iter().map(|q| q.config.overrides.get("vehicle.iyy").cloned()).collect();
    assert_eq!(inner, [None, None, Some(json!(0.008))]);
    let src = r#"
        let k = param("k", 1.0);
        if k > 1.0 { backend("nonlinear"); }
        hold(1.0);
        sweep("k", [1.0, 2.0]);
    "#;
    let (line, _, message) = err_at(src);
    assert_eq!(line, 3, "{message}");
    assert!(
        message.contains("backend: a parameter changed this setting (nonlinear here, sim with"),
        "{message}"
    );
    let src = r#"
        let k = param("k", 1.0);
        if k < 2.0 { set("controller.outer_kp", 3.0); }
        hold(1.0);
        sweep("k", [1.0, 2.0]);
    "#;
    assert!(err(src).contains("(with k=2.0)"), "a set() a point drops is refused: {}", err(src));
}

#[test]
fn an_undeclared_sweep_name_says_what_it_may_be_with_a_suggestion() {
    let m = err(r#"let f = param("gust_hz", 0.5); hold(1.0); sweep("gust_hx", [1.0]);"#);
    assert!(m.contains("did you mean 'gust_hz'") && m.contains("param(\"gust_hx\""), "{m}");
    let m = err(r#"hold(1.0); sweep("gust.freq_hz", [1.0]);"#);
    assert!(m.contains("unknown override"), "{m}");
}

#[test]
fn parameter_names_and_defaults_are_checked() {
    assert!(err(r#"param("Gust Hz", 1.0); hold(1.0);"#).contains("plain lower-case name"));
    assert!(err(r#"param("seed", 1.0); hold(1.0);"#).contains("plain lower-case name"));
    assert!(err(r#"param("a", 1.0); param("a", 2.0); hold(1.0);"#).contains("already declared"));
    // Without a sweep a parameter is just its default.
    let p = plan(r#"let s = param("step_deg", 4.0); pitch_to(deg(s)); hold(1.0);"#);
    assert_eq!(p.params["step_deg"], json!(4.0));
}

#[test]
fn paired_lists_must_be_as_long_as_each_other() {
    let m = err(r#"hold(1.0); sweep_zip(#{ "vehicle.iyy": [0.007, 0.008], "vehicle.mass": [2.0] });"#);
    assert!(m.contains("as long as each other"), "{m}");
    // A paired sweep of settings multiplies with an axis.
    let p = plan(
        r#"hold(1.0); sweep("seed", [1, 2, 3]); sweep_zip(#{ "vehicle.iyy": [0.007, 0.008], "vehicle.mass": [2.0, 2.2] });"#,
    );
    let pts = p.points();
    assert_eq!(pts.len(), 6);
    assert_eq!(pts[5].config.seed, 3);
    assert_eq!(pts[5].config.overrides["vehicle.mass"], json!(2.2));
    assert_eq!(pts[5].config.overrides["vehicle.iyy"], json!(0.008));
}

const MC: &str = r#"
    seed(11);
    hold(1.0);
    monte_carlo(50, #{ "vehicle.fin_cl_alpha": uniform_rel(0.10), "vehicle.iyy": normal_rel(0.05),
                       "backend.delay_s": uniform(0.09, 0.11) });
"#;

#[test]
fn monte_carlo_draws_reproducible_samples_each_with_its_own_seed() {
    let a = plan(MC);
    let b = plan(MC);
    assert_eq!(a, b, "the same script and seed draw the same samples");
    let pts = a.points();
    assert_eq!(pts.len(), 50);
    let mut seeds: Vec<u64> = pts.iter().map(|p| p.config.seed).collect();
    seeds.dedup();
    assert_eq!(seeds.len(), 50, "a seed per sample");
    for p in &pts {
        let cl = scale_of(&p.config.overrides["vehicle.fin_cl_alpha"]).unwrap();
        assert!((0.9..=1.1).contains(&cl), "{cl}");
        let iyy = scale_of(&p.config.overrides["vehicle.iyy"]).unwrap();
        assert!((0.85..=1.15).contains(&iyy), "{iyy}");
        let d = p.config.overrides["backend.delay_s"].as_f64().unwrap();
        assert!((0.09..=0.11).contains(&d), "{d}");
        // The sampled values travel with the point, for the stored run.
        assert!(p.point.as_ref().unwrap().values.contains_key("vehicle.iyy"));
    }
    let other = plan(&MC.replace("seed(11)", "seed(12)"));
    assert_ne!(other.points()[0].config.overrides, pts[0].config.overrides);
    // Every sample resolves to a vehicle scaled from its nominal value.
    let v = pts[0].config.vehicle_config().unwrap();
    let cl = scale_of(&pts[0].config.overrides["vehicle.fin_cl_alpha"]).unwrap();
    assert!((v.fin_cl_alpha - 3.0 * cl).abs() < 1e-12);
}

#[test]
fn monte_carlo_refuses_what_it_cannot_draw() {
    assert!(
        err(r#"hold(1.0); monte_carlo(10, #{ "vehicle.iyy": uniform_rel(1.5) });"#).contains("0 < r < 1")
    );
    assert!(err(r#"hold(1.0); monte_carlo(10, #{ seed: uniform(1, 2) });"#).contains("draws a seed"));
    assert!(
        err(r#"hold(1.0); sweep("seed", [1, 2]); monte_carlo(10, #{ "vehicle.iyy": normal_rel(0.05) });"#)
            .contains("already swept")
    );
    assert!(err(r#"hold(1.0); monte_carlo(10, #{ "vehicle.iyy": 0.5 });"#).contains("must be made by"));
    assert!(err(r#"hold(1.0); monte_carlo(0, #{ "vehicle.iyy": normal_rel(0.05) });"#).contains(">= 1"));
    assert!(
        err(r#"hold(1.0); monte_carlo(20000, #{ "vehicle.iyy": normal_rel(0.05) });"#).contains("more than")
    );
}

#[test]
fn monte_carlo_on_a_parameter_scales_its_default() {
    let p = plan(
        r#"let s = param("step_deg", 5.0); pitch_to(deg(s)); hold(1.0); monte_carlo(8, #{ step_deg: uniform_rel(0.2) });"#,
    );
    let s = p.sweep.as_ref().unwrap();
    assert_eq!(s.variants.len(), 8);
    for pt in p.points() {
        let step = pt.params["step_deg"].as_f64().unwrap();
        assert!((4.0..=6.0).contains(&step));
        let first = pt.timeline.events.iter().find_map(|e| match e.action {
            Action::PitchRef { theta_ref_rad } => Some(theta_ref_rad),
            _ => None,
        });
        assert!((first.unwrap() - step.to_radians()).abs() < 1e-12);
    }
}

#[test]
fn settling_bands_step_checks_reports_and_campaign_checks_are_plan_data() {
    let src = r#"
        settling_band(#{ pct: 5.0, abs: deg(0.2) });
        let band = param("band", 1.0);
        settle(1.0); pitch_to(deg(4.0)); hold(3.0); pitch_to(deg(0.0)); hold(3.0);
        expect_step(1, "overshoot_pct_max", "<", 20.0 * band);
        report_in("s", "tracking_rms_deg");
        segment("s"); hold(1.0);
        expect_campaign("overshoot_pct_max", "p95", "<", 25.0);
        expect_pass_fraction(0.9, 0.95);
        sweep("band", [1.0, 2.0]);
    "#;
    let p = plan(src);
    let band = p.timeline.settling.unwrap();
    assert_eq!(band.pct, 5.0);
    assert!((band.abs_rad - 0.2f64.to_radians()).abs() < 1e-15);
    assert_eq!(band.text(), "±5% of the step, at least ±0.2°");
    assert_eq!(p.expectations[0].scope, plan::Scope::Step(1));
    assert_eq!(p.expectations[1].comparison, Comparison::Report);
    assert_eq!(p.campaign.len(), 2);
    // Each point keeps the band and its own step bound; the campaign checks are the plan's.
    let points = p.points();
    assert_eq!(points[1].expectations[0].comparison, Comparison::Lt { bound: 40.0 });
    assert_eq!(points[1].timeline.settling, Some(band));
    assert_eq!(points[1].campaign, p.campaign);
    let back = plan::Plan::from_json(&p.to_json()).unwrap();
    assert_eq!(back, p, "round-trips through JSON");
    assert!(p.violations(&PlanLimits::default()).is_empty());
    // Called twice, or with neither part: errors at the call.
    assert!(
        err("settling_band(#{ pct: 5.0 }); settling_band(#{ pct: 2.0 }); hold(1);").contains("already set")
    );
    assert!(err("settling_band(#{}); hold(1);").contains("needs pct, abs or both"));
    assert!(err("expect_campaign(\"overshoot_pct_max\", \"p99\", \"<\", 1.0); hold(1);").contains("p95"));
    assert!(err("expect_pass_fraction(0.9, 1.5); hold(1);").contains("confidence must be"));
}

#[test]
fn a_speed_by_gain_scale_grid_scales_the_nominal_gain_per_point() {
    let p = plan(
        r#"
        let k = param("gain_scale", 1.0);
        scale("controller.outer_kp", k);
        settle(1.0); pitch_to(deg(2.0)); hold(2.0);
        sweep("tunnel_speed", [60.0, 75.0]);
        sweep("gain_scale", [0.8, 1.2]);
    "#,
    );
    let pts = p.points();
    assert_eq!(pts.len(), 4);
    let got: Vec<(Option<f64>, Option<f64>)> = pts
        .iter()
        .map(|q| (q.config.tunnel_speed_m_s, scale_of(&q.config.overrides["controller.outer_kp"])))
        .collect();
    assert_eq!(
        got,
        [(Some(60.0), Some(0.8)), (Some(60.0), Some(1.2)), (Some(75.0), Some(0.8)), (Some(75.0), Some(1.2))]
    );
    let e = err("hold(1);\nscale(\"controller.outer_kp\", 0);");
    assert!(e.contains("line 2") && e.contains("must be > 0 (1.0 is the nominal value), got 0"), "{e}");
    let e = err("hold(1);\nscale(\"controller.inner_kp\", 1.2);");
    assert!(e.contains("unknown controller setting 'controller.inner_kp'"), "{e}");
}

#[test]
fn a_monte_carlo_draws_the_gust_phase_like_any_parameter() {
    let p = plan(
        r#"
        let phase = param("gust_phase", 0.0);
        settle(1.0);  gust_on(0.5, deg(1.0), phase);  hold(4.0);  gust_off();  hold(1.0);
        monte_carlo(16, #{ gust_phase: uniform(0.0, 6.0) });
    "#,
    );
    let phases: Vec<f64> = p
        .points()
        .iter()
        .map(|pt| {
            let drawn = pt.params["gust_phase"].as_f64().unwrap();
            let flown = pt.timeline.events.iter().find_map(|e| match e.action {
                Action::GustOn { phase_rad, .. } => Some(phase_rad),
                _ => None,
            });
            assert_eq!(flown, Some(drawn), "the point flies the phase it drew");
            assert!((0.0..=6.0).contains(&drawn), "{drawn}");
            drawn
        })
        .collect();
    let mut distinct = phases.clone();
    distinct.sort_by(f64::total_cmp);
    distinct.dedup();
    assert_eq!(distinct.len(), 16, "{phases:?}");
    assert!(p.violations(&PlanLimits::default()).is_empty());
    assert!(p.summary().contains("phase"), "the plan shows the phase: {}", p.summary());
}

#[test]
fn a_gust_phase_beyond_a_cycle_or_on_the_rig_is_refused_with_its_place() {
    let (line, _, m) = err_at("settle(1.0);\ngust_on(0.5, deg(1.0), 90.0);  hold(1.0);  gust_off();");
    assert_eq!(line, 2, "{m}");
    assert!(m.contains("beyond one cycle") && m.contains("deg(90)"), "{m}");
    let p = plan(r#"backend("rig"); gust_on(0.5, deg(1.0), deg(90.0)); hold(2.0); gust_off();"#);
    let v = p.violations(&PlanLimits::default());
    let phase = v.iter().find(|v| v.message.contains("phase")).unwrap_or_else(|| panic!("{v:?}"));
    assert!(
        phase.message.contains("90.000°") && phase.message.contains("carries no phase"),
        "{}",
        phase.message
    );
    assert_eq!(phase.at.as_ref().map(|l| l.line), Some(1));
}

#[test]
fn point_comparing_campaign_checks_are_refused_with_their_place_when_they_cannot_compare() {
    let sweep = "settle(1.0); sweep(\"backend.delay_s\", [0.1, 0.15]);";
    let (line, _, m) = err_at(&format!(
        "{sweep}\nexpect_trend(\"predicted_inner_phase_margin_deg\", \"decreasing\", \"vehicle.iyy\");"
    ));
    assert_eq!(line, 2, "{m}");
    assert!(m.contains("does not vary") && m.contains("backend.delay_s"), "{m}");
    let (line, _, m) =
        err_at(&format!("{sweep}\nexpect_vs_point(2, \"predicted_sensitivity_peak\", \">\", 0);"));
    assert_eq!(line, 2, "{m}");
    assert!(m.contains("point #2 is out of range: the campaign has 2 points (0 to 1)"), "{m}");
    let m = err(&format!(
        "{sweep} expect_trend(\"predicted_inner_phase_margin_deg\", \"down\", \"backend.delay_s\");"
    ));
    assert!(m.contains("unknown trend 'down'") && m.contains("non_increasing"), "{m}");
    let m = err(&format!("{sweep} expect_vs_point(0, \"predicted_sensitivity_peak\", \"abs<\", 1);"));
    assert!(m.contains("two points compare with one of"), "{m}");
    let m = err(&format!("{sweep} expect_vs_point(1, \"predicted_sensitivity_peak\", \">\", 1);"));
    assert!(m.contains("compared with itself"), "{m}");
    let m = err(&format!("{sweep} expect_vs_point(\"all\", \"predicted_sensitivity_peak\", \">\", 1);"));
    assert!(m.contains("an index or \"each\""), "{m}");
    let m = err("hold(1.0); expect_trend(\"predicted_sensitivity_peak\", \"increasing\", \"seed\");");
    assert!(m.contains("needs a campaign"), "{m}");
    // A predicted figure is one per run: not in a segment or a step.
    let p = plan("segment(\"s\"); hold(1.0); expect_in(\"s\", \"predicted_sensitivity_peak\", \"<\", 2.0);");
    let v = p.violations(&PlanLimits::default());
    assert!(v.iter().any(|v| v.message.contains("one per run")), "{v:?}");
}

/// The grid of the speed × gain-scale card: the names vary in the order the map was written,
/// the first slowest, whether the map is written in the call or held in a variable first.
#[test]
fn a_grid_keeps_the_order_the_script_wrote() {
    for grid in [
        r#"sweep_grid(#{ tunnel_speed: [4.0, 4.39], gain_scale: [0.8, 1.0, 1.2] });"#,
        r#"let grid = #{ tunnel_speed: [4.0, 4.39], gain_scale: [0.8, 1.0, 1.2] }; sweep_grid(grid);"#,
    ] {
        let p = plan(&format!(
            r#"scale("controller.outer_kp", param("gain_scale", 1.0)); settle(1.0); pitch_to(deg(3.0)); hold(2.0);
               {grid}"#
        ));
        let s = p.sweep.as_ref().unwrap();
        assert_eq!(s.names(), ["tunnel_speed", "gain_scale"], "{grid}");
        let order: Vec<(f64, f64)> = s
            .points
            .iter()
            .map(|pt| {
                (pt.values["tunnel_speed"].as_f64().unwrap(), pt.values["gain_scale"].as_f64().unwrap())
            })
            .collect();
        assert_eq!(
            order,
            [(4.0, 0.8), (4.0, 1.0), (4.0, 1.2), (4.39, 0.8), (4.39, 1.0), (4.39, 1.2)],
            "{grid}"
        );
        let names = s.names();
        let shown: Vec<&str> = s.points[0].in_order(&names).map(|(k, _)| k.as_str()).collect();
        assert_eq!(shown, ["tunnel_speed", "gain_scale"]);
        assert!(p.summary().contains("#0    tunnel_speed = 4.0, gain_scale = 0.8"), "{}", p.summary());
        assert!(p.warnings.is_empty(), "{:?}", p.warnings);
    }
}

#[test]
fn a_paired_sweep_keeps_its_columns_in_the_order_written() {
    let p =
        plan(r#"hold(1.0); sweep_zip(#{ "vehicle.speed": [4.0, 4.39], "backend.delay_s": [0.1, 0.12] });"#);
    assert_eq!(p.sweep.as_ref().unwrap().tables[0].names, ["vehicle.speed", "backend.delay_s"]);
}

#[test]
fn a_grid_whose_order_the_script_does_not_show_is_alphabetical_and_says_so() {
    // The same keys written in two orders: which one the grid got cannot be told.
    let p = plan(
        r#"let a = #{ x: [1.0, 2.0], b: [3.0, 4.0] }; let c = #{ b: [3.0], x: [1.0] };
           let x = param("x", 1.0); let b = param("b", 1.0); hold(1.0); sweep_grid(a);"#,
    );
    assert_eq!(p.sweep.as_ref().unwrap().names(), ["b", "x"]);
    let w = &p.warnings[0];
    assert!(w.message.contains("alphabetical order"), "{w:?}");
    assert_eq!(w.at.as_ref().map(|a| a.line), Some(2), "{w:?}");
    // Written in the call, the map's own order wins over another literal of the same keys.
    let p = plan(
        r#"let c = #{ b: [3.0], x: [1.0] }; let x = param("x", 1.0); let b = param("b", 1.0); hold(1.0);
           sweep_grid(#{ x: [1.0, 2.0], b: [3.0, 4.0] });"#,
    );
    assert_eq!(p.sweep.as_ref().unwrap().names(), ["x", "b"]);
    assert!(p.warnings.is_empty(), "{:?}", p.warnings);
}

#[test]
fn a_setting_a_parameter_changes_is_refused_at_its_call_with_both_values() {
    let (line, column, message) = err_at(
        "let v = param(\"speed\", 4.0);\nsettle(1.0);\n  tunnel_speed(v);\nhold(1.0);\nsweep(\"speed\", [4.0, 4.39]);",
    );
    assert_eq!((line, column), (3, 3), "{message}");
    for part in [
        "tunnel_speed: a parameter changed this setting",
        "Some(4.39) here",
        "Some(4.0) with",
        "(with speed=4.39)",
    ] {
        assert!(message.contains(part), "{part:?} in {message}");
    }
}
