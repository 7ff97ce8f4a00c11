//! Tests of the compile's memory: every collection a script can build is bounded before
//! it is allocated, and a compilation holds no more than its ceiling.

use super::*;
use std::time::{Duration, Instant};

const HEAD: &str = "vehicle(\"tunnel-scale-2015\"); controller(\"reference\"); settle(0.5); hold(1.0);\n";

/// Compiles `src` under `limits`: the error, the peak bytes held, the time taken.
fn refused(src: &str, limits: ScriptLimits) -> (String, usize, Duration) {
    let t = Instant::now();
    let r = compile_str(src, "bomb", &ScenarioOptions { lib_dir: None, limits });
    let took = t.elapsed();
    let peak = memory::last_peak().expect("the test binary counts allocations");
    match r {
        Ok(_) => panic!("expected an error\n--- script:\n{src}"),
        Err(e) => (e.to_string(), peak, took),
    }
}

/// The worst script of each kind, and a word its error must hold.
const BOMBS: &[(&str, &str)] = &[
    ("sweep(\"seed\", 1..=1000000000);", "the range 1..=1000000000 has 1000000000 values"),
    ("sweep(\"seed\", 0..9223372036854775807);", "more than the limit of 10000 points"),
    ("sweep(\"seed\", -9223372036854775808..=9223372036854775807);", "more than the limit"),
    ("sweep_grid(#{ seed: 1..=1000000000 });", "the range 1..=1000000000"),
    ("sweep_zip(#{ seed: 1..=1000000000 });", "the range 1..=1000000000"),
    ("monte_carlo(1e9, #{ \"vehicle.iyy\": normal_rel(0.05) });", "points, more than 10000"),
    ("let a = []; for i in 0..1000000000 { a.push(i); }", "Size of array"),
    ("let s = \"x\"; loop { s += s; }", "Length of string"),
    ("let m = #{}; loop { m = #{ a: m, b: m }; }", "Size of object map"),
    ("let a = [0]; loop { a = [a, a]; }", "Size of array"),
    (
        "let s = \"x\"; while s.len() < 30000 { s += s; } for i in 0..100000 { param(\"p\" + i, s); }",
        "more than 256 MB of memory",
    ),
];

#[test]
fn the_worst_scripts_of_each_kind_are_refused_quickly_within_the_memory_ceiling() {
    // A debug build is slow to fill 256 MB: the time limit must not stop it first.
    let limits = ScriptLimits { max_time: Duration::from_secs(30), ..ScriptLimits::default() };
    let ceiling = limits.max_memory_bytes;
    for (bomb, says) in BOMBS {
        let src = format!("{HEAD}{bomb}");
        let (e, peak, took) = refused(&src, limits.clone());
        assert!(e.contains(says) && e.contains("line 2"), "{bomb}\n→ {e}");
        // Within one operation's worth of the ceiling (a string or array at its size limit).
        assert!(peak < ceiling + 8 * 1024 * 1024, "{bomb}: held {} MB", peak >> 20);
        assert!(took < Duration::from_secs(30), "{bomb}: took {took:?}");
    }
}

#[test]
fn the_memory_ceiling_is_a_limit_of_its_own_and_names_itself() {
    let limits = ScriptLimits { max_memory_bytes: 16 * 1024 * 1024, ..ScriptLimits::default() };
    let src = format!(
        "{HEAD}let s = \"x\"; while s.len() < 30000 {{ s += s; }}\nfor i in 0..10000 {{ param(\"p\" + i, s); }}"
    );
    let (e, peak, _) = refused(&src, limits);
    assert!(e.contains("more than 16 MB of memory") && e.contains("line 3"), "{e}");
    assert!(peak < 24 * 1024 * 1024, "held {} MB", peak >> 20);
    // The same script's first 100 parameters fit: the ceiling, not a parameter, refused it.
    let small = format!(
        "{HEAD}let s = \"x\"; while s.len() < 30000 {{ s += s; }}\nfor i in 0..100 {{ param(\"p\" + i, s); }}"
    );
    compile_str(&small, "ok", &ScenarioOptions::default()).expect("100 parameters fit");
    assert!(memory::last_peak().is_some_and(|p| p > 3_000_000), "the parameters are counted");
}

#[test]
fn names_are_names_not_data() {
    let long = "x".repeat(101);
    let e = compile_str(&format!("segment(\"{long}\"); hold(1.0);"), "x", &ScenarioOptions::default());
    assert!(e.unwrap_err().to_string().contains("at most 100 characters, got 101"));
    let e = compile_str(&format!("param(\"{long}\", 1); hold(1.0);"), "x", &ScenarioOptions::default());
    assert!(e.unwrap_err().to_string().contains("at most 100 characters, got 101"));
}

#[test]
fn a_range_within_the_point_limit_still_sweeps() {
    let p = compile_str(&format!("{HEAD}sweep(\"seed\", 1..=10000);"), "ok", &ScenarioOptions::default())
        .expect("10000 points is the limit, not beyond it")
        .plan;
    assert_eq!(p.run_count(), 10000);
    let e = compile_str(&format!("{HEAD}sweep(\"seed\", 1..=10001);"), "x", &ScenarioOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("has 10001 values, more than the limit of 10000 points"), "{e}");
    let empty = compile_str(&format!("{HEAD}sweep(\"seed\", 5..1);"), "x", &ScenarioOptions::default());
    assert!(empty.unwrap_err().to_string().contains("seed"), "a backwards range is empty, not huge");
}
