//! Tests of the warnings a plan carries: what compiles but looks like a mistake.

use super::tests_support::*;

fn warnings(src: &str) -> Vec<String> {
    plan(src).warnings.iter().map(|w| w.to_string()).collect()
}

#[test]
fn a_radian_value_that_reads_like_degrees_is_warned_and_deg_is_not() {
    let w = warnings("pitch_to(0.2); hold(1.0);");
    assert!(w.len() == 1 && w[0].contains("11.46°") && w[0].contains("deg(0.2)"), "{w:?}");
    assert!(w[0].starts_with("line 1, column 1"), "{w:?}");
    assert!(warnings("pitch_to(deg(10.0)); hold(1.0); pitch_to(deg(12.5)); hold(1.0);").is_empty());
    let w = warnings("pitch_to(0.1); hold(1.0);");
    assert!(w.len() == 1 && w[0].contains("5.73°, more than a third of the rig's ±15° limit"), "{w:?}");
    assert!(warnings("pitch_to(0.05); hold(1.0);").is_empty(), "2.9° is a plausible radian value");
}

#[test]
fn tolerances_that_read_like_degrees_or_exceed_the_step_are_warned() {
    let w = warnings("pitch_to(deg(5.0)); hold(3.0); settles_within(2.0, 0.5);");
    assert!(w.len() == 1 && w[0].contains("28.65°") && w[0].contains("deg(0.5)"), "{w:?}");
    let w = warnings("pitch_to(deg(0.3)); hold(3.0); settles_within(2.0, deg(0.5));");
    assert!(w.len() == 1 && w[0].contains("not smaller than the 0.300° step"), "{w:?}");
    assert!(warnings("pitch_to(deg(5.0)); hold(3.0); settles_within(2.0, deg(0.5));").is_empty());
}

#[test]
fn deg_in_a_metric_bound_is_warned() {
    let w = warnings(r#"hold(1.0); expect("steady_state_error_deg_max", "<", deg(0.5));"#);
    assert!(w.len() == 1 && w[0].contains("in deg already"), "{w:?}");
    assert!(warnings(r#"hold(1.0); expect("steady_state_error_deg_max", "<", 0.5);"#).is_empty());
    assert!(warnings(r#"hold(1.0); expect("overshoot_pct_max", "<", 20.0);"#).is_empty());
}

#[test]
fn a_gust_left_on_is_warned() {
    let w = warnings("gust_on(0.5, deg(1.0)); hold(4.0);");
    assert!(w.len() == 1 && w[0].contains("still on at the end"), "{w:?}");
    assert!(warnings("gust_on(0.5, deg(1.0)); hold(4.0); gust_off(); hold(1.0);").is_empty());
}

#[test]
fn unknown_names_suggest_the_closest_known_one() {
    let m = err(r#"hold(1.0); expect("overshot_pct_max", "<", 20.0);"#);
    assert!(m.contains("did you mean 'overshoot_pct_max'"), "{m}");
    let m = err(r#"segment("gust"); hold(1.0); expect_in("gusts", "gust_pitch_rms_deg", "<", 1.0);"#);
    assert!(m.contains("did you mean 'gust'"), "{m}");
}

#[test]
fn a_gust_amplitude_in_degrees_gets_the_deg_hint() {
    let p = plan("gust_on(0.5, 1.0); hold(2.0); gust_off(); hold(1.0);");
    let v = p.violations(&plan::PlanLimits::default());
    assert!(v.iter().any(|v| v.message.contains("write deg(1.0) for 1°")), "{v:?}");
}
