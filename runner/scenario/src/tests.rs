//! Tests of the scenario language: functions, defaults, sweeps, the sandbox, errors.

use super::*;
use plan::{Action, Backend, BoundOp, Comparison, PlanLimits, Scope, Signal, Tolerance, Window};
use std::time::{Duration, Instant};

pub(crate) fn compile(src: &str) -> Result<Plan> {
    compile_str(src, "test", &ScenarioOptions::default()).map(|c| c.plan)
}

pub(crate) fn plan(src: &str) -> Plan {
    compile(src).unwrap_or_else(|e| panic!("{e}\n--- script:\n{src}"))
}

pub(crate) fn err(src: &str) -> String {
    match compile(src) {
        Ok(p) => panic!("expected an error, got a plan of {} s\n--- script:\n{src}", p.duration()),
        Err(e) => e.to_string(),
    }
}

/// The error's place, from the `Scenario` variant.
pub(crate) fn err_at(src: &str) -> (usize, usize, String) {
    match compile(src) {
        Err(Error::Script { line, column, message }) => (line, column, message),
        Err(e) => panic!("expected a script error with a place, got: {e}"),
        Ok(_) => panic!("expected an error\n--- script:\n{src}"),
    }
}

fn lib_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/lib")
}

const DEG: f64 = std::f64::consts::PI / 180.0;

#[test]
fn a_script_that_only_holds_gets_the_defaults() {
    let p = plan("hold(1.0);");
    assert_eq!(p.name, "test");
    assert_eq!(p.config, plan::RunConfig::default());
    assert_eq!(p.config.vehicle, "tunnel-scale-2015");
    assert_eq!(p.config.controller, "reference");
    assert_eq!(p.config.backend, Backend::Sim);
    assert_eq!((p.config.seed, p.config.record_rate_hz), (1, 200.0));
    assert_eq!(p.config.trim, model::trim::TrimMode::Supported);
    assert_eq!(p.duration(), 1.0);
    assert!(p.timeline.events.is_empty() && p.expectations.is_empty() && p.sweep.is_none());
}

#[test]
fn a_script_without_duration_is_an_error() {
    assert!(err("").contains("lasts 0 s"), "{}", err(""));
    assert!(err("pitch_to(deg(5.0));").contains("hold(seconds)"));
}

#[test]
fn configuration_functions_fill_the_config() {
    let p = plan(
        r#"vehicle("tunnel-scale-2015"); controller("my.json"); backend("nonlinear"); trim_mode("free");
           tunnel_speed(5); seed(42); record_rate(500.0); describe("d");
           set("vehicle.fin_cl_alpha", 3.6); set("backend.delay_s", 0.15); set("controller.outer_kp", 3);
           hold(1);"#,
    );
    let c = &p.config;
    assert_eq!(
        (c.controller.as_str(), c.backend, c.trim),
        ("my.json", Backend::Nonlinear, model::trim::TrimMode::Free)
    );
    assert_eq!((c.tunnel_speed_m_s, c.seed, c.record_rate_hz), (Some(5.0), 42, 500.0));
    assert_eq!(p.description.as_deref(), Some("d"));
    assert_eq!(c.overrides["vehicle.fin_cl_alpha"], serde_json::json!(3.6));
    assert_eq!(c.overrides["controller.outer_kp"], serde_json::json!(3));
    let v = c.vehicle_config().unwrap();
    assert_eq!((v.fin_cl_alpha, v.speed), (3.6, 5.0));
    assert_eq!(c.overrides_for("backend.")["delay_s"], serde_json::json!(0.15));
}

#[test]
fn the_timeline_follows_the_clock() {
    let p = plan(
        r#"settle(2.0);
           segment("a"); pitch_to(deg(5.0)); hold(4); step_to(0.0); hold(1.5);
           ramp_to(deg(2), 1.0); hold(0.5); fin_offset(deg(1.0));
           gust_on(0.5); hold(1); gust_on(1.0, deg(0.5)); hold(1); gust_off(); hold(1);"#,
    );
    let t: Vec<(f64, &Action)> = p.timeline.events.iter().map(|e| (e.t_s, &e.action)).collect();
    assert_eq!(t[0], (2.0, &Action::Segment { label: "a".into() }));
    assert_eq!(t[1], (2.0, &Action::PitchRef { theta_ref_rad: 5.0 * DEG }));
    assert_eq!(t[2], (6.0, &Action::PitchRef { theta_ref_rad: 0.0 }));
    assert_eq!(t[3], (7.5, &Action::PitchRamp { from_rad: 0.0, to_rad: 2.0 * DEG, duration_s: 1.0 }));
    assert_eq!(t[4], (9.0, &Action::FinOffset { offset_rad: DEG }));
    assert_eq!(t[5], (9.0, &Action::GustOn { freq_hz: 0.5, amplitude_rad: None, phase_rad: 0.0 }));
    assert_eq!(
        t[6],
        (10.0, &Action::GustOn { freq_hz: 1.0, amplitude_rad: Some(0.5 * DEG), phase_rad: 0.0 })
    );
    assert_eq!(t[7], (11.0, &Action::GustOff));
    assert_eq!(p.duration(), 12.0);
    assert_eq!(p.timeline.steps.len(), 2);
    assert_eq!((p.timeline.steps[1].t_s, p.timeline.steps[1].end_s), (6.0, 7.5));
    let at = p.timeline.events[1].at.clone().unwrap();
    assert_eq!((at.line, at.module), (2, None));
}

#[test]
fn now_and_theta_ref_read_the_builder() {
    let p = plan("hold(1.5); pitch_to(0.1); let t = now(); hold(t); pitch_to(theta_ref() * 2.0); hold(1);");
    assert_eq!(p.duration(), 4.0);
    assert_eq!(p.timeline.events[1].action, Action::PitchRef { theta_ref_rad: 0.2 });
    assert!((plan("print(to_deg(deg(30))); hold(1);").duration() - 1.0).abs() < 1e-12);
}

#[test]
fn expectations_and_assertions_are_recorded() {
    let p = plan(
        r#"segment("gust"); hold(1); pitch_to(0.01); hold(2);
           expect("overshoot_pct_max", "<", 20.0);
           expect_in("gust", "gust_pitch_rms_deg", "<=", 1.5);
           expect_near("fit_theta_pct", 95, 5);
           expect_near_in("gust", "tracking_rms_deg", 1.0, 10, "%");
           settles_within(2.0, deg(0.5));
           always("cav", "abs<", deg(9));
           always_in("gust", 0.5, "theta", ">=", -0.1);
           between(0, 1, "q", "<", 1);
           after_each_step(0.5, 1.0, "theta_err", "abs<=", 0.02);"#,
    );
    let x = &p.expectations;
    assert_eq!(x.len(), 4);
    assert_eq!(
        (x[0].metric.as_str(), x[0].comparison, &x[0].scope),
        ("overshoot_pct_max", Comparison::Lt { bound: 20.0 }, &Scope::Run)
    );
    assert_eq!(x[1].scope, Scope::Segment("gust".into()));
    assert_eq!(x[2].comparison, Comparison::Near { value: 95.0, tolerance: Tolerance::Abs(5.0) });
    assert_eq!(x[3].comparison, Comparison::Near { value: 1.0, tolerance: Tolerance::Pct(10.0) });
    let a = &p.assertions;
    assert_eq!(a.len(), 5);
    assert_eq!((a[0].signal, a[0].bound.op), (Signal::ThetaErr, BoundOp::AbsLt));
    assert!((a[0].bound.value - 0.5 * DEG).abs() < 1e-15);
    assert_eq!(a[0].window, Window::EachStep { after_s: 2.0, for_s: None });
    assert_eq!(a[2].window, Window::Segment { label: "gust".into(), after_s: 0.5 });
    assert_eq!(a[3].window, Window::Between { from_s: 0.0, to_s: 1.0 });
    assert_eq!(a[4].window, Window::EachStep { after_s: 0.5, for_s: Some(1.0) });
}

#[test]
fn a_sweep_grid_expands_to_numbered_points() {
    let p = plan(
        r#"hold(1);
           sweep_grid(#{ "controller.outer_kp": [1.5, 2.0, 3.0], "backend.delay_s": [0.1, 0.15] });"#,
    );
    let s = p.sweep.as_ref().unwrap();
    assert_eq!(s.points.len(), 6);
    assert_eq!(p.run_count(), 6);
    // The names go in the order the map was written: controller.outer_kp is the slow axis.
    assert_eq!(s.axes[0].name, "controller.outer_kp");
    assert_eq!(s.names(), ["controller.outer_kp", "backend.delay_s"]);
    let points = p.points();
    assert_eq!(points.len(), 6);
    for (i, pt) in points.iter().enumerate() {
        let point = pt.point.as_ref().unwrap();
        assert_eq!(point.index, i);
        assert!(pt.sweep.is_none());
        assert_eq!(pt.config.overrides["controller.outer_kp"], point.values["controller.outer_kp"]);
    }
    assert_eq!(points[3].config.overrides["controller.outer_kp"], serde_json::json!(2.0));
    assert_eq!(points[3].config.overrides["backend.delay_s"], serde_json::json!(0.15));
    assert!(p.warnings.is_empty(), "{:?}", p.warnings);
}

#[test]
fn sweeps_multiply_and_may_vary_the_seed() {
    let p = plan(r#"hold(1); sweep("seed", [1, 2, 3, 4]); sweep("vehicle.fin_cl_alpha", [2.4, 3.6]);"#);
    let points = p.points();
    assert_eq!(points.len(), 8);
    assert_eq!(points[7].config.seed, 4);
    assert_eq!(points[7].config.overrides["vehicle.fin_cl_alpha"], serde_json::json!(3.6));
    assert!(err(r#"hold(1); sweep("controller.outer_kp", []);"#).contains("no values"));
    assert!(err(r#"hold(1); sweep("seed", [1.5]);"#).contains("whole number"));
    assert!(
        err(r#"hold(1); set("controller.outer_kp", 2); sweep("controller.outer_kp", [1, 2]);"#)
            .contains("both set")
    );
    assert!(err(r#"hold(1); sweep("controller.gain", [1, 2]);"#).contains("outer_kp"));
}

#[test]
fn the_plan_round_trips_through_json() {
    let p = plan(
        r#"segment("s"); pitch_to(deg(5)); hold(2); gust_on(0.5); hold(1); expect("tracking_rms_deg", "<", 1);
           settles_within(1, 0.01); sweep("controller.outer_kp", [1, 2]);"#,
    );
    let back = Plan::from_json(&p.to_json()).unwrap();
    assert_eq!(back, p);
}

// ---- bad input, each with its line and column --------------------------------------

#[test]
fn bad_values_are_reported_at_their_call() {
    let cases: &[(&str, usize, usize, &str)] = &[
        ("hold(1);\nhold(-1.0);", 2, 1, "hold: the time (s) must be >= 0, got -1"),
        ("hold(1);\n  settle(0.0/0.0);", 2, 3, "must be a finite number"),
        (
            "hold(1);\npitch_to(\"five\");",
            2,
            1,
            "pitch_to: the pitch reference must be a number, got a string",
        ),
        (
            "hold(1);\nexpect(\"overshoot\", \"<\", 20);",
            2,
            1,
            "unknown metric 'overshoot' (did you mean 'overshoot_pct_max'? known: tracking_rms_deg",
        ),
        ("hold(1);\nexpect(\"overshoot_pct_max\", \"=<\", 20);", 2, 1, "unknown comparison '=<'"),
        ("hold(1);\nset(\"vehicle.masss\", 2.0);", 2, 1, "unknown field `masss`"),
        ("hold(1);\nset(\"vehicle.mass\", \"heavy\");", 2, 1, "invalid type: string"),
        ("hold(1);\nset(\"backend.dealy_s\", 0.1);", 2, 1, "unknown backend setting 'backend.dealy_s'"),
        ("hold(1);\nbackend(\"hil\");", 2, 1, "unknown backend 'hil' (use one of: sim, nonlinear, rig)"),
        ("hold(1);\ngust_off();", 2, 1, "the gust generator is not on"),
        ("hold(1);\ngust_on(0.0);", 2, 1, "the gust frequency (Hz) must be > 0"),
        ("hold(1);\nramp_to(0.1, 0);", 2, 1, "the ramp duration (s) must be > 0"),
        ("hold(1);\nalways(\"theta\", \"<>\", 1);", 2, 1, "unknown operator '<>'"),
        ("hold(1);\nalways(\"alpha\", \"<\", 1);", 2, 1, "unknown signal 'alpha'"),
        ("hold(1);\nseed(-3);", 2, 1, "whole number >= 0"),
        ("segment(\"a\"); hold(1);\nsegment(\"a\"); hold(1);", 2, 1, "already started at line 1, column 1"),
        ("hold(1);\nexpect_near(\"fit_q_pct\", 90, 5, \"ppm\");", 2, 1, "\"%\" or \"abs\""),
    ];
    for (src, line, column, want) in cases {
        let (l, c, m) = err_at(src);
        assert_eq!((l, c), (*line, *column), "{src}: {m}");
        assert!(m.contains(want), "{src}: {m}");
    }
}

#[test]
fn unknown_segments_are_reported_where_they_are_named() {
    let (l, c, m) =
        err_at("segment(\"step\"); hold(1);\n\nexpect_in(\"gust\", \"gust_pitch_rms_deg\", \"<\", 1.5);");
    assert_eq!((l, c), (3, 1));
    assert!(m.contains("unknown segment 'gust' (the scenario has: 'step')"), "{m}");
    let (l, _, m) = err_at("hold(1);\n always_in(\"x\", \"theta\", \"<\", 1);");
    assert_eq!(l, 2);
    assert!(m.contains("(the scenario has: 'none')"), "{m}");
    // Expectations may come before the segment they name.
    plan("expect_in(\"g\", \"tracking_rms_deg\", \"<\", 1); segment(\"g\"); hold(1);");
}

#[test]
fn wrong_arity_explains_how_the_function_is_called() {
    let (l, c, m) = err_at("hold(1);\nhold(1.0, 2.0);");
    assert_eq!((l, c), (2, 1));
    assert!(m.contains("hold(float, float) does not match; hold is called as hold(seconds)"), "{m}");
    let (_, _, m) = err_at("hold(1);\ngust_on();");
    assert!(m.contains("gust_on(freq_hz) or gust_on(freq_hz, amplitude_radians)"), "{m}");
    let (_, _, m) = err_at("hold(1);\nhodl(2);");
    assert!(m.contains("unknown function hodl(integer); did you mean hold?"), "{m}");
}

#[test]
fn syntax_errors_have_a_place() {
    let (l, c, m) = err_at("hold(1);\nhold(2)\nhold(3);");
    assert_eq!(l, 3, "{m} at {c}");
    assert!(m.starts_with("syntax error"), "{m}");
    let (l, _, m) = err_at("hold(1);\nlet x = y + 1;");
    assert_eq!(l, 2);
    assert!(m.contains("unknown variable 'y'"), "{m}");
}

#[test]
fn throw_in_a_script_is_reported_with_its_place() {
    let (l, c, m) = err_at("hold(1);\n  throw \"not ready\";");
    assert_eq!((l, c), (2, 3));
    assert!(m.contains("not ready"), "{m}");
}

#[test]
fn errors_inside_script_functions_point_at_the_bad_call() {
    let (l, c, m) = err_at("fn maneuver(t) {\n  hold(t);\n}\nhold(1);\nmaneuver(-1);");
    assert_eq!((l, c), (2, 3), "{m}");
    assert!(m.contains("in function 'maneuver'"), "{m}");
}

// ---- the sandbox ------------------------------------------------------------------

/// A fixed timing budget times `HSSV_TEST_SLACK` (≥ 1, default 1), as the integration
/// tests' `support::budget`: a loaded machine is not a failure.
fn budget(d: Duration) -> Duration {
    let slack = std::env::var("HSSV_TEST_SLACK").map_or(1.0, |v| {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|f| f.is_finite() && *f >= 1.0)
            .expect("HSSV_TEST_SLACK: a number >= 1")
    });
    d.mul_f64(slack)
}

#[test]
fn an_endless_loop_stops_within_a_second() {
    for src in ["loop { }", "let x = 0; while true { x += 1; }", "fn f() { loop { hold(0.0); } } f();"] {
        let t = Instant::now();
        let m = err(src);
        assert!(t.elapsed() < budget(Duration::from_secs(1)), "{src}: took {:?}", t.elapsed());
        assert!(m.contains("endless loop"), "{src}: {m}");
        assert!(m.starts_with("line 1, column"), "{src}: {m}");
    }
}

#[test]
fn the_wall_clock_limit_stops_slow_scripts() {
    let limits = ScriptLimits {
        max_operations: u64::MAX / 2,
        max_time: Duration::from_millis(100),
        ..Default::default()
    };
    let opts = ScenarioOptions { limits, ..Default::default() };
    let t = Instant::now();
    let e = compile_str("loop { }", "t", &opts).unwrap_err().to_string();
    assert!(t.elapsed() < budget(Duration::from_secs(1)), "{:?}", t.elapsed());
    assert!(e.contains("longer than 100 ms"), "{e}");
}

#[test]
fn huge_strings_arrays_and_maps_are_refused() {
    let s = err("let s = \"xxxxxxxxxxxxxxxx\"; loop { s += s; }");
    assert!(s.contains("beyond the scenario sandbox's limit"), "{s}");
    let a = err("let a = []; loop { a.push(1); }");
    assert!(a.contains("beyond the scenario sandbox's limit"), "{a}");
    let a = err("let a = []; a.pad(10000000, 0);");
    assert!(a.contains("beyond the scenario sandbox's limit"), "{a}");
    let m = err("let m = #{}; for i in 0..2000 { m[`k${i}`] = i; } print(m.len());");
    assert!(m.contains("beyond the scenario sandbox's limit"), "{m}");
    // Indexed assignment is only measured when the map is next used: the time and
    // operation limits still stop an endless one.
    let m = err("let m = #{}; let i = 0; loop { m[`k${i}`] = i; i += 1; }");
    assert!(m.contains("beyond the scenario sandbox's limit") || m.contains("endless loop"), "{m}");
}

#[test]
fn deep_recursion_is_refused() {
    let m = err("fn f(x) { f(x + 1) }\nf(0);");
    assert!(m.contains("endless recursion"), "{m}");
    let deep = format!("let x = {}1{};", "(".repeat(500), ")".repeat(500));
    assert!(err(&deep).contains("syntax error"), "{}", err(&deep));
}

#[test]
fn too_many_events_are_refused() {
    // The event cap, not the sandbox's clock, must stop this script, however loaded the machine.
    let mut opts = ScenarioOptions::default();
    opts.limits.max_time = std::time::Duration::from_secs(60);
    let m = compile_str("for i in 0..20000 { pitch_to(0.0); } hold(1);", "t", &opts).unwrap_err().to_string();
    assert!(m.contains("more than 10000 events"), "{m}");
}

#[test]
fn eval_is_disabled() {
    let m = err("eval(\"hold(1)\");");
    assert!(m.contains("eval is not allowed"), "{m}");
    assert!(m.starts_with("line 1"), "{m}");
}

#[test]
fn imports_come_only_from_the_library() {
    let opts = ScenarioOptions { lib_dir: Some(lib_dir()), ..Default::default() };
    let ok = compile_str("import \"paper\" as paper;\npaper::fig12();", "t", &opts).unwrap().plan;
    assert_eq!(ok.duration(), 62.0);
    for bad in ["/etc/passwd", "../paper/fig12_tracking_and_gust", "lib/../paper", "paper.txt", "./paper"] {
        let e =
            compile_str(&format!("hold(1);\nimport \"{bad}\" as m;"), "t", &opts).unwrap_err().to_string();
        assert!(e.starts_with("line 2, column") && e.contains("is not allowed"), "{bad}: {e}");
    }
    let e = compile_str("import \"nothere\" as m; hold(1);", "t", &opts).unwrap_err().to_string();
    assert!(e.contains("no module 'nothere'"), "{e}");
    let e = compile("import \"paper\" as paper; hold(1);").unwrap_err().to_string();
    assert!(e.contains("imports are not available"), "{e}");
}

#[test]
fn errors_inside_a_library_function_point_at_the_call_in_the_script() {
    let opts = ScenarioOptions { lib_dir: Some(lib_dir()), ..Default::default() };
    let e = compile_str(
        "import \"paper\" as paper;\nhold(1);\n  paper::step_train(3, deg(5.0), -4.0);",
        "t",
        &opts,
    )
    .unwrap_err();
    let Error::Script { line, column, message } = e else { panic!("{e}") };
    // The column of a namespaced call is that of the function's name.
    assert_eq!((line, column), (3, 10), "{message}");
    assert!(
        message.contains("hold: the time (s) must be >= 0") && message.contains("module 'paper'"),
        "{message}"
    );
}

#[test]
fn print_goes_to_the_log() {
    let c = compile_str("print(\"hello\"); debug(1); hold(1);", "t", &ScenarioOptions::default()).unwrap();
    assert_eq!(c.log[0], "hello");
    assert_eq!(c.log.len(), 2);
}

#[test]
fn every_function_is_documented_in_the_readme() {
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/README.md"))
            .unwrap();
    for (name, ..) in FUNCTIONS {
        assert!(readme.contains(&format!("`{name}(")), "scenarios/README.md does not document {name}");
    }
}

// ---- validation against limits -------------------------------------------------------

#[test]
fn validation_names_the_event_and_its_line() {
    let p = plan(
        "hold(1);\npitch_to(deg(20.0)); hold(1);\ngust_on(20.0, deg(8)); hold(1);\nfin_offset(deg(12)); hold(1);",
    );
    let v: Vec<String> = p.violations(&PlanLimits::default()).iter().map(ToString::to_string).collect();
    assert_eq!(v.len(), 4, "{v:#?}");
    assert!(
        v[0].starts_with("line 2, column 1: pitch reference 20.000° at 1.000 s is beyond ±15°"),
        "{}",
        v[0]
    );
    assert!(v[1].starts_with("line 3, column 1: gust frequency 20 Hz"), "{}", v[1]);
    assert!(v[2].contains("gust amplitude 8.000°"), "{}", v[2]);
    assert!(v[3].starts_with("line 4, column 1: fin offset 12.000°") && v[3].contains("±10°"), "{}", v[3]);
    assert!(p.validate(&PlanLimits::default()).is_err());
}

#[test]
fn validation_checks_duration_rate_sweeps_and_the_vehicle() {
    let p = plan("record_rate(5000); hold(700);");
    let v: Vec<String> = p.violations(&PlanLimits::default()).iter().map(ToString::to_string).collect();
    assert!(v.iter().any(|m| m.contains("longer than the limit of 600 s")), "{v:?}");
    assert!(v.iter().any(|m| m.contains("record rate 5000 Hz")), "{v:?}");
    let p = plan("hold(1); sweep(\"seed\", range(0, 1001));");
    assert!(p.violations(&PlanLimits::default()).iter().any(|m| m.message.contains("1001 points")));
    let p = plan("hold(1); sweep(\"vehicle.mass\", [2.0, -1.0]);");
    let v = p.violations(&PlanLimits::default());
    assert!(
        v.iter().any(|m| m.message.contains("sweep point 1") && m.message.contains("mass must be > 0")),
        "{v:?}"
    );
    let p = plan("vehicle(\"tunnel-scale-2099\"); controller(\"nope\"); hold(1);");
    let v = p.violations(&PlanLimits::default());
    assert!(v.iter().any(|m| m.message.starts_with("controller: ")), "{v:?}");
    assert!(v.iter().any(|m| m.message.contains("unknown vehicle preset")), "{v:?}");
}

#[test]
fn validation_catches_empty_windows_and_metrics_without_their_event() {
    let p = plan(
        "pitch_to(0.05); hold(4); pitch_to(0.0); hold(1);\nsettles_within(2.0, 0.01);\nexpect(\"gust_pitch_rms_deg\", \"<\", 1);",
    );
    let v: Vec<String> = p.violations(&PlanLimits::default()).iter().map(ToString::to_string).collect();
    assert_eq!(v.len(), 2, "{v:?}");
    assert!(v.iter().any(|m| m.starts_with("line 2") && m.contains("empty for step(s) 1")), "{v:?}");
    assert!(v.iter().any(|m| m.starts_with("line 3") && m.contains("needs the gust generator on")), "{v:?}");
    let p = plan("hold(1); expect(\"overshoot_pct_max\", \"<\", 20);");
    assert!(p.violations(&PlanLimits::default())[0].message.contains("needs a pitch step"));
}

#[test]
fn no_function_is_shadowed_by_the_standard_library() {
    // A std function of the same name and argument types would win over ours (as
    // `trim(string)` once did): call each form on a bare engine with uniform arguments.
    let engine = rhai::Engine::new();
    for (name, form, _) in FUNCTIONS {
        let arity = form.matches(',').count() + usize::from(!form.ends_with("()"));
        for arg in ["\"x\"", "1", "1.0", "[1]", "#{a: 1}"] {
            let call = format!("{name}({})", vec![arg; arity].join(", "));
            match engine.run(&call) {
                Err(e) if matches!(*e, rhai::EvalAltResult::ErrorFunctionNotFound(..)) => {}
                other => panic!("{call} means something in Rhai's standard library: {other:?}"),
            }
        }
    }
}

// ---- the scenario library ---------------------------------------------------------

fn scenarios_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios")
}

fn rhai_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() && path.file_name().is_some_and(|n| n != "lib") {
            rhai_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rhai") {
            out.push(path);
        }
    }
}

#[test]
fn the_paper_scenario_is_the_fig12_maneuver() {
    let path = scenarios_dir().join("paper/fig12_tracking_and_gust.rhai");
    let p = compile_file(&path, &ScenarioOptions::default()).unwrap().plan;
    assert_eq!(p.name, "fig12_tracking_and_gust");
    assert_eq!(p.duration(), 62.0);
    assert_eq!(p.config.tunnel_speed_m_s, Some(4.39));
    let steps = &p.timeline.steps;
    assert_eq!(steps.len(), 10);
    for (i, s) in steps.iter().enumerate() {
        let up = i % 2 == 0;
        assert_eq!(s.t_s, 2.0 + 4.0 * i as f64, "step {i}");
        assert_eq!(s.end_s, s.t_s + 4.0, "step {i}");
        assert!((s.to_rad - if up { 5.0 * DEG } else { 0.0 }).abs() < 1e-15);
        assert_eq!(s.segment.as_deref(), Some(format!("step {}", i / 2 + 1).as_str()));
    }
    let gust = p.timeline.segment("gust").unwrap();
    assert_eq!((gust.start_s, gust.end_s), (42.0, 62.0));
    let on = p.timeline.state_at(50.0).gust.unwrap();
    assert_eq!((on.freq_hz, on.since_s), (0.5, 42.0));
    assert!((on.amplitude_rad.unwrap() - DEG).abs() < 1e-15);
    assert_eq!(p.timeline.state_at(61.0).theta_ref_rad, 0.0);
    let metrics: Vec<(&str, Comparison)> =
        p.expectations.iter().map(|x| (x.metric.as_str(), x.comparison)).collect();
    assert!(metrics.contains(&("overshoot_pct_max", Comparison::Lt { bound: 20.0 })));
    assert!(metrics.contains(&("gust_pitch_rms_deg", Comparison::Lt { bound: 1.5 })));
    assert!(metrics.contains(&("fit_theta_pct", Comparison::Gt { bound: 90.0 })));
    assert_eq!(p.assertions[0].window, Window::EachStep { after_s: 2.0, for_s: None });
    p.validate(&PlanLimits::default()).unwrap();
    // The library's version is the same maneuver.
    let opts = ScenarioOptions { lib_dir: Some(lib_dir()), ..Default::default() };
    let lib = compile_str("import \"paper\" as paper;\npaper::fig12();", "t", &opts).unwrap().plan;
    assert_eq!(lib.timeline.steps, p.timeline.steps);
    assert_eq!(lib.timeline.segments, p.timeline.segments);
}

#[test]
fn every_scenario_compiles_and_validates() {
    let mut files = Vec::new();
    rhai_files(&scenarios_dir(), &mut files);
    assert!(files.len() >= 11, "{files:?}");
    // A card kept to show what is refused (`*_refused.rhai`) compiles but breaks its limits.
    for f in files {
        let c =
            compile_file(&f, &ScenarioOptions::default()).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        if f.to_string_lossy().ends_with("_refused.rhai") {
            assert!(c.plan.validate(&PlanLimits::default()).is_err(), "{} is not refused", f.display());
            continue;
        }
        c.plan.validate(&PlanLimits::default()).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert!(c.plan.description.is_some(), "{} has no describe(...)", f.display());
    }
}

#[test]
fn open_loop_functions_build_surface_commands_on_the_clock() {
    let p = plan(
        "open_loop(); settle(1.0); cav_sine(deg(5.0), 0.5, 2); cav_staircase(deg(-4.0), deg(4.0), 3, 1.5);
         fin_to(deg(2.0)); fin_sine(deg(3.0), 2.0, 4); fin_staircase(0.0, deg(6.0), 2, 1.0);",
    );
    assert!(p.timeline.open_loop);
    // 1 + 4 (two cycles at 0.5 Hz) + 3 × 1.5 + 2 (four at 2 Hz) + 2 × 1.0.
    assert!((p.duration() - 13.5).abs() < 1e-9, "{}", p.duration());
    let kinds: Vec<&Action> = p.timeline.events.iter().map(|e| &e.action).collect();
    assert!(
        matches!(kinds[0], Action::SurfaceSine { surface: plan::SurfaceName::Cav, cycles, .. } if *cycles == 2.0)
    );
    assert!(matches!(kinds[1], Action::CavTo { rad } if (rad + 4.0 * DEG).abs() < 1e-12));
    assert!(matches!(kinds[3], Action::CavTo { rad } if (rad - 4.0 * DEG).abs() < 1e-12));
    assert!(matches!(kinds[4], Action::FinOffset { offset_rad } if (offset_rad - 2.0 * DEG).abs() < 1e-12));
    // At 6.5 s the staircase is on its middle level (0°); at 9.6 s the fin sine is on top of 2°.
    assert!(p.timeline.state_at(6.5).cav_rad.abs() < 1e-12);
    let s = p.timeline.state_at(9.625);
    assert!((s.fin_offset_rad - 5.0 * DEG).abs() < 1e-9, "{}", s.fin_offset_rad / DEG);
    p.validate(&PlanLimits::default()).unwrap();
}

#[test]
fn open_loop_mistakes_are_named() {
    assert!(err("cav_to(deg(2.0)); hold(1.0);").contains("call open_loop() first"));
    assert!(err("open_loop(); pitch_to(deg(2.0)); hold(1.0);").contains("no controller follows"));
    assert!(err("pitch_to(deg(2.0)); open_loop(); hold(1.0);").contains("before any pitch reference"));
    assert!(err("open_loop(); cav_sine(deg(2.0), 1.0, 1.5);").contains("cycles must be whole"));
    assert!(err("open_loop(); cav_staircase(0.0, deg(2.0), 1, 1.0);").contains("levels >= 2"));
    let p = plan("open_loop(); cav_to(deg(6.0)); cav_sine(deg(5.0), 1.0, 2); fin_to(deg(12.0)); hold(1.0);");
    let e = p.validate(&PlanLimits::default()).unwrap_err().to_string();
    assert!(e.contains("cav sine at 0.000 s reaches 11.000°, beyond the limit ±10°"), "{e}");
    assert!(e.contains("fin offset 12.000°"), "{e}");
}
