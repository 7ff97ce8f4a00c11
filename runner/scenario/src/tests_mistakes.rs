//! The mistakes a test engineer makes, as a table: each script, what kind of message it
//! gets (a compile error, a validation error or a warning), its line and column, and the
//! words and figures the message must hold.

use super::tests_support::*;
use plan::PlanLimits;

#[derive(Clone, Copy, Debug)]
enum Kind {
    /// `hssv check` refuses the script.
    Error,
    /// The plan compiles but breaks the rig's limits (`hssv check` exits 2).
    Limit,
    /// The plan compiles and runs, with this warning.
    Warning,
}
use Kind::*;

const HEAD: &str = "settle(2); pitch_to(deg(5)); hold(4);\n";

/// Script (after [`HEAD`], so line 2 is the first of its own), kind, line, column, and
/// the parts of the message.
const MISTAKES: &[(&str, Kind, usize, usize, &[&str])] = &[
    // An event after the last hold would never act.
    ("pitch_to(0.0);", Error, 2, 1, &["pitch_to at 6.000 s comes after the last hold", "hold(2.0)"]),
    (
        "pitch_to(0.0);\nexpect_step(1, \"overshoot_pct_max\", \"<\", 20);",
        Error,
        2,
        1,
        &["pitch_to at 6.000 s comes after the last hold"],
    ),
    ("hold(1);\n  gust_on(0.5);", Error, 3, 3, &["gust_on at 7.000 s comes after the last hold"]),
    ("open_loop();", Error, 2, 1, &["open_loop() must come before any pitch reference"]),
    // Bounds no value can meet, and fractions for percentages.
    (
        "expect(\"overshoot_pct_max\", \"<\", -20);",
        Error,
        2,
        1,
        &["overshoot_pct_max < -20 % can never pass", "at least 0 %", "-20"],
    ),
    ("expect(\"saturation_fraction\", \"<\", 5);", Error, 2, 1, &["always passes", "between 0 1 and 1 1"]),
    ("expect(\"fit_theta_pct\", \">\", 120);", Error, 2, 1, &["can never pass", "at most 100 %"]),
    ("expect(\"rise_time_s_max\", \"<=\", -1);", Error, 2, 1, &["can never pass", "at least 0 s"]),
    (
        "settling_band(#{pct: 0.02});",
        Warning,
        2,
        1,
        &["pct is in percent: 0.02 is 0.02 % of the step", "write pct: 2"],
    ),
    ("expect(\"overshoot_pct_max\", \"<\", 0.2);", Warning, 2, 1, &["0.2 is 0.2 %", "if you meant 20 %"]),
    // Degrees given as radians, on every angle and rate.
    (
        "always(\"theta\", \"abs<\", 8.0);",
        Warning,
        2,
        1,
        &["8 rad on theta is 458.4°", "beyond the rig's ±15°", "deg(8)"],
    ),
    ("always(\"q\", \"abs<\", 40.0);", Warning, 2, 1, &["40 rad/s on q is 2291.8deg/s", "can never fail"]),
    ("between(1, 2, \"cav\", \"abs<\", 12);", Warning, 2, 1, &["12 rad on cav", "±10°"]),
    (
        "pitch_to(0.1); hold(1);",
        Warning,
        2,
        1,
        &["0.1 rad is 5.73°", "a third of the rig's ±15° limit", "deg(0.1)"],
    ),
    ("ramp_to(0.2, 1);", Warning, 2, 1, &["the ramp's end 0.2 rad is 11.46°"]),
    ("gust_on(0.5, 2.0); hold(1); gust_off();", Warning, 2, 1, &["the gust amplitude 2 rad is 114.59°"]),
    ("fin_offset(0.5); hold(1);", Warning, 2, 1, &["the fin deflection 0.5 rad is 28.65°", "±10°"]),
    ("settles_within(2.0, 0.5);", Warning, 2, 1, &["the tolerance 0.5 rad is 28.65°", "deg(0.5)"]),
    // Every message has its place and its figures.
    ("hold(4000);", Limit, 2, 1, &["the run lasts 4006 s, longer than the limit of 600 s"]),
    (
        "between(30, 31, \"theta\", \"abs<\", deg(8));",
        Limit,
        2,
        1,
        &["window (30–31 s) is empty: the run ends at 6 s"],
    ),
    // The mistakes of the last edition, kept.
    ("hold(-1.0);", Error, 2, 1, &["hold: the time (s) must be >= 0, got -1"]),
    (
        "expect(\"overshoot\", \"<\", 20);",
        Error,
        2,
        1,
        &["unknown metric 'overshoot'", "did you mean 'overshoot_pct_max'"],
    ),
    ("expect(\"overshoot_pct_max\", \"=<\", 20);", Error, 2, 1, &["unknown comparison '=<'"]),
    ("set(\"vehicle.masss\", 2.0);", Error, 2, 1, &["unknown field `masss`"]),
    ("set(\"backend.dealy_s\", 0.1);", Error, 2, 1, &["unknown backend setting 'backend.dealy_s'"]),
    ("backend(\"hil\");", Error, 2, 1, &["unknown backend 'hil' (use one of: sim, nonlinear, rig)"]),
    ("gust_off();", Error, 2, 1, &["the gust generator is not on"]),
    ("gust_on(0.0);", Error, 2, 1, &["the gust frequency (Hz) must be > 0, got 0"]),
    ("ramp_to(0.1, 0);", Error, 2, 1, &["the ramp duration (s) must be > 0, got 0"]),
    ("always(\"alpha\", \"<\", 1);", Error, 2, 1, &["unknown signal 'alpha'"]),
    ("always(\"theta\", \"<>\", 1);", Error, 2, 1, &["unknown operator '<>'"]),
    ("expect_in(\"gust\", \"gust_pitch_rms_deg\", \"<\", 1.5);", Error, 2, 1, &["unknown segment 'gust'"]),
    (
        "expect_step(3, \"overshoot_pct_max\", \"<\", 20);",
        Error,
        2,
        1,
        &["step index 3 is out of range", "1 pitch step (index 0)"],
    ),
    ("hodl(2);", Error, 2, 1, &["unknown function hodl(integer); did you mean hold?"]),
    ("hold(1.0, 2.0);", Error, 2, 1, &["hold is called as hold(seconds)"]),
    ("expect(\"steady_state_error_deg_max\", \"<\", deg(0.5));", Warning, 2, 1, &["in deg already"]),
    ("gust_on(0.5); hold(1);", Warning, 2, 1, &["the gust is still on at the end of the run"]),
    ("pitch_to(deg(20)); hold(1);", Limit, 2, 1, &["pitch reference 20.000° at 6.000 s is beyond ±15°"]),
    (
        "sweep(\"seed\", 1..=1000000000);",
        Error,
        2,
        1,
        &["the range 1..=1000000000 has 1000000000 values", "10000 points"],
    ),
];

/// The place and message of the one holding every part (else the first), as (line, column, message).
fn placed(list: &[plan::Violation], parts: &[&str]) -> Option<(usize, usize, String)> {
    let v = list.iter().find(|v| parts.iter().all(|w| v.message.contains(w))).or(list.first())?;
    let at = v.at.clone().unwrap_or(plan::Loc { line: 0, column: 0, module: None });
    Some((at.line, at.column, v.message.clone()))
}

#[test]
fn every_mistake_gets_its_message_at_its_line_with_its_figures() {
    let mut wrong = Vec::new();
    for (script, kind, line, column, parts) in MISTAKES {
        let src = format!("{HEAD}{script}");
        let got: Option<(usize, usize, String)> = match kind {
            Error => match compile(&src) {
                Err(crate::Error::Script { line, column, message }) => Some((line, column, message)),
                Err(e) => Some((0, 0, e.to_string())),
                Ok(_) => None,
            },
            Limit => compile(&src).ok().and_then(|p| placed(&p.violations(&PlanLimits::default()), parts)),
            Warning => compile(&src).ok().and_then(|p| placed(&p.warnings, parts)),
        };
        match got {
            Some((l, c, m)) if (l, c) == (*line, *column) && parts.iter().all(|p| m.contains(p)) => {}
            other => wrong.push(format!("{script:?} ({kind:?}): got {other:?}")),
        }
    }
    assert!(
        wrong.is_empty(),
        "{} of {} mistakes not caught as expected:\n{}",
        wrong.len(),
        MISTAKES.len(),
        wrong.join("\n")
    );
}

#[test]
fn a_card_for_the_rig_is_not_flown_elsewhere() {
    let p = plan("requires(\"rig\");\nsettle(1); pitch_to(deg(2)); hold(2);");
    let v = p.violations(&PlanLimits::default());
    let at = v[0].at.clone().expect("a place");
    assert_eq!((at.line, at.column), (1, 1), "{v:?}");
    assert!(v[0].message.contains("requires(\"rig\") but would fly on sim"), "{v:?}");
    // Given the rig, the requirement holds (the rig's own gate then applies when it flies).
    let mut rig = p.clone();
    rig.config.backend = plan::Backend::Rig;
    assert!(!rig.violations(&PlanLimits::default()).iter().any(|v| v.message.contains("requires")));
    let e = compile("requires(\"hil\"); hold(1);").unwrap_err().to_string();
    assert!(e.contains("line 1") && e.contains("unknown backend 'hil'"), "{e}");
}
