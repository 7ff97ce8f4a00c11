//! End-to-end: `hssv analyze --controller` adds the loop analysis of docs/model.md §10, and bad
//! controllers fail with exit code 2 and a message naming the problem.

use serde_json::Value;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;
use std::process::{Command, Output};

const REFERENCE: &str = include_str!("../../runner/model/presets/controllers/reference.json");

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).output().expect("the hssv binary runs")
}

fn analyze_json(controller: Option<&str>) -> Value {
    let mut args = vec!["analyze", "--vehicle", "tunnel-scale-2015", "--json"];
    if let Some(c) = controller {
        args.extend(["--controller", c]);
    }
    let out = hssv(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}

/// Where each figure of the controller file's `expected` block sits in the `loop` object.
fn path_of(key: &str) -> (&'static str, &'static str) {
    match key {
        "inner_gain_margin" => ("inner", "gain_margin"),
        "inner_phase_margin_deg" => ("inner", "phase_margin_deg"),
        "inner_gain_crossover_rad_s" => ("inner", "phase_margin_rad_s"),
        "sensitivity_peak" => ("inner", "sensitivity_peak"),
        "sensitivity_at_0p01_rad_s" => ("inner", "sensitivity_low"),
        "sensitivity_0db_crossing_hz" => ("inner", "sensitivity_crossing_hz"),
        "complementary_sensitivity_max_above_6hz" => ("inner", "complementary_max_above_6hz"),
        "outer_gain_margin" => ("outer", "gain_margin"),
        "outer_phase_margin_deg" => ("outer", "phase_margin_deg"),
        "outer_gain_crossover_rad_s" => ("outer", "phase_margin_rad_s"),
        _ => panic!("expected figure '{key}' has no counterpart in the loop report"),
    }
}

#[test]
fn the_loop_key_reproduces_the_reference_figures() {
    let v = analyze_json(Some("reference"));
    let lp = &v["loop"];
    let keys = |o: &Value| -> Vec<String> {
        let mut k: Vec<String> = o.as_object().expect("an object").keys().cloned().collect();
        k.sort();
        k
    };
    let mut inner = vec![
        "stable",
        "gain_margin",
        "gain_margin_rad_s",
        "phase_margin_deg",
        "phase_margin_rad_s",
        "sensitivity_peak",
        "sensitivity_low",
        "sensitivity_crossing_hz",
        "complementary_max_above_6hz",
    ];
    inner.sort();
    let mut outer =
        vec!["stable", "gain_margin", "gain_margin_rad_s", "phase_margin_deg", "phase_margin_rad_s"];
    outer.sort();
    assert_eq!(keys(&lp["inner"]), inner);
    assert_eq!(keys(&lp["outer"]), outer);
    assert_eq!(lp["inner"]["stable"], true);
    assert_eq!(lp["outer"]["stable"], true);
    assert_eq!(lp["controller"], "reference-hinf-2026");
    assert!(lp["controller_hash"].as_str().unwrap_or("").starts_with("fnv1a64:"));
    let file: Value = serde_json::from_str(REFERENCE).unwrap();
    let expected = file["expected"].as_object().unwrap();
    let mut checked = 0;
    for (key, want) in expected.iter().filter_map(|(k, v)| v.as_f64().map(|v| (k, v))) {
        let (part, name) = path_of(key);
        let got = lp[part][name].as_f64().unwrap_or_else(|| panic!("loop.{part}.{name} is not a number"));
        assert!(
            (got - want).abs() <= 0.02 * want.abs(),
            "{key} (loop.{part}.{name}): {got} vs expected {want}"
        );
        checked += 1;
    }
    assert_eq!(checked, 10);
    // The rest of the report is unchanged.
    assert_eq!(v["vehicle"], "tunnel-scale-2015");
    assert!(v["linear"]["A"].is_array());
}

#[test]
fn without_a_controller_there_is_no_loop_key() {
    let v = analyze_json(None);
    assert!(v.get("loop").is_none(), "{v}");
    assert!(v.get("linear").is_some());
}

#[test]
fn text_mode_prints_a_margins_table() {
    let out = hssv(&["analyze", "--vehicle", "tunnel-scale-2015", "--controller", "reference"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("GM") && text.contains("PM") && text.contains("inner") && text.contains("outer"),
        "{text}"
    );
    assert!(text.contains("3.85") && text.contains("71.9"), "{text}");
}

/// A controller file in the temp directory, removed when dropped.
struct TempFile(PathBuf);

impl TempFile {
    fn new(tag: &str, text: &str) -> Self {
        let p = std::env::temp_dir().join(format!("hssv-analyze-loop-{}-{tag}.json", std::process::id()));
        std::fs::write(&p, text).unwrap();
        Self(p)
    }
    fn path(&self) -> &str {
        self.0.to_str().unwrap()
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn fails_with(controller: &str, wants: &[&str]) {
    let out = hssv(&["analyze", "--vehicle", "tunnel-scale-2015", "--controller", controller, "--json"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(out.stdout.is_empty(), "nothing on stdout on failure");
    for w in wants {
        assert!(err.contains(w), "stderr lacks '{w}': {err}");
    }
}

#[test]
fn bad_controllers_exit_with_code_2_and_say_why() {
    let mut v: Value = serde_json::from_str(REFERENCE).unwrap();
    v["inner"]["B"].as_array_mut().unwrap().pop();
    let short_b = TempFile::new("short-b", &v.to_string());
    fails_with(short_b.path(), &[short_b.path(), "inner.B must be 10×1", "found 9 rows"]);

    // A design tool's NaN literal, as Python's json module writes it.
    let nan = TempFile::new("nan", &REFERENCE.replacen("0.9988506608713302", "NaN", 1));
    fails_with(nan.path(), &["inner.A[0][0] is NaN", "finite"]);

    let mut v: Value = serde_json::from_str(REFERENCE).unwrap();
    v["sample_time"] = v["sample_time_s"].clone();
    let unknown = TempFile::new("unknown-key", &v.to_string());
    fails_with(unknown.path(), &["unknown field `sample_time`"]);

    fails_with("no-such-controller", &["unknown controller preset 'no-such-controller'", "reference"]);
}

// Cascade::step must not allocate (docs/model.md §9: it runs in the 40 Hz loop). A counting
// allocator sees this thread's allocations only, so the other tests of this binary,
// on their own threads, do not disturb the count.
struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: every call is forwarded unchanged to the system allocator; the counter is a
// const-initialised thread-local Cell, which neither allocates nor needs a destructor.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_cascade_step_never_allocates() {
    let c = model::controller::Controller::preset("reference").unwrap();
    let mut k = c.cascade();
    let before = ALLOCATIONS.with(Cell::get);
    let mut u = 0.0;
    for i in 0..1000 {
        let t = i as f64 * c.sample_time_s;
        u += model::controller::limit(k.step(0.05, 0.01 * t.sin(), 0.02 * t.cos()), 0.17);
    }
    k.reset();
    assert_eq!(ALLOCATIONS.with(Cell::get), before, "Cascade::step allocated");
    assert!(u.is_finite());
    let probe = std::hint::black_box(vec![0u8; 16]);
    assert!(ALLOCATIONS.with(Cell::get) > before && probe.len() == 16, "the counter counts");
}
