//! Loading, validation and stepping of controllers (docs/model.md §9).

use super::*;
use serde_json::json;

/// A two-state controller file with one field replaced by `patch` (a JSON object merged on top).
fn text(patch: Value) -> String {
    let mut v = json!({
        "name": "t",
        "sample_time_s": 0.025,
        "outer_kp": 2.0,
        "inner": {"A": [[0.5, 0.1], [0.0, 0.9]], "B": [[1.0], [0.5]], "C": [[0.2, -0.3]], "D": [[-0.1]]},
    });
    merge(&mut v, patch);
    v.to_string()
}

fn merge(v: &mut Value, patch: Value) {
    match (v, patch) {
        (Value::Object(a), Value::Object(b)) => {
            for (k, p) in b {
                merge(a.entry(k).or_insert(Value::Null), p);
            }
        }
        (slot, p) => *slot = p,
    }
}

fn err(text: &str) -> String {
    match Controller::from_json(text, "test.json") {
        Ok(_) => panic!("accepted {text}"),
        Err(e) => {
            assert!(matches!(e, crate::Error::Config(_)), "{e:?}");
            e.to_string()
        }
    }
}

#[test]
fn the_reference_preset_loads_with_its_expected_block() {
    let c = Controller::preset("reference").unwrap();
    assert_eq!(c.name, "reference-hinf-2026");
    assert_eq!((c.inner.order(), c.sample_time_s, c.outer_kp), (10, 0.025, 2.0));
    assert_eq!(c.expected_figure("inner_gain_margin"), Some(3.85));
    assert!(c.description.as_deref().unwrap_or("").contains("H-infinity"));
    assert_eq!(Controller::load("reference").unwrap(), c);
}

#[test]
fn first_steps_of_the_reference_controller_match_the_hand_computation() {
    let c = Controller::preset("reference").unwrap();
    // Read the matrices independently of the loader.
    let raw: Value = serde_json::from_str(include_str!("../../presets/controllers/reference.json")).unwrap();
    let col = |m: &str| -> Vec<f64> {
        raw["inner"][m].as_array().unwrap().iter().map(|r| r[0].as_f64().unwrap()).collect()
    };
    let (b, d) = (col("B"), raw["inner"]["D"][0][0].as_f64().unwrap());
    let cr: Vec<f64> = raw["inner"]["C"][0].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    let mut k = c.cascade();
    // e0 = 2·(0.1 − 0.02) − 0.05 = 0.11; x0 = 0, so u0 = D e0.
    let u0 = k.step(0.1, 0.02, 0.05);
    assert!((u0 - d * 0.11).abs() < 1e-15, "{u0}");
    assert!((u0 - (-0.013300286875426385)).abs() < 1e-15, "{u0}");
    // x1 = B e0, e1 = 2·(0.1 − 0.03) − 0.04 = 0.10: u1 = C B e0 + D e1.
    let u1 = k.step(0.1, 0.03, 0.04);
    let cb: f64 = cr.iter().zip(&b).map(|(c, b)| c * b).sum();
    assert!((u1 - (cb * 0.11 + d * 0.10)).abs() < 1e-14, "{u1}");
    k.reset();
    assert!(k.state().iter().all(|x| *x == 0.0));
    assert_eq!(k.step(0.1, 0.02, 0.05), u0);
}

#[test]
fn a_continuous_inner_system_is_discretised_with_tustin() {
    // K(s) = 2/(s + 3) as one state: A = −3, B = 2, C = 1, D = 0.
    let t =
        text(json!({"continuous": true, "inner": {"A": [[-3.0]], "B": [[2.0]], "C": [[1.0]], "D": [[0.0]]}}));
    let c = Controller::from_json(&t, "t").unwrap();
    let (a, b, ts) = (3.0, 2.0, 0.025);
    assert!((c.inner.a[(0, 0)] - (2.0 - a * ts) / (2.0 + a * ts)).abs() < 1e-15);
    assert!((c.inner.d - b * ts / (2.0 + a * ts)).abs() < 1e-15);
    let discrete = Controller::from_json(
        &text(json!({"inner": {"A": [[-3.0]], "B": [[2.0]], "C": [[1.0]], "D": [[0.0]]}})),
        "t",
    );
    assert_ne!(discrete.unwrap().inner, c.inner);
}

#[test]
fn a_pure_gain_controller_has_no_states() {
    let t = text(json!({"inner": {"A": [], "B": [], "C": [[]], "D": [[-0.2]]}}));
    let mut k = Controller::from_json(&t, "t").unwrap().cascade();
    assert!((k.step(0.0, 0.0, 1.0) - 0.2).abs() < 1e-15);
}

#[test]
fn wrong_dimensions_name_the_matrix_and_the_expected_shape() {
    let e = err(&text(json!({"inner": {"A": [[0.5, 0.1], [0.0]]}})));
    assert!(
        e.contains("test.json") && e.contains("inner.A must be 2×2") && e.contains("row 1 has 1 entries"),
        "{e}"
    );
    let e = err(&text(json!({"inner": {"B": [[1.0]]}})));
    assert!(e.contains("inner.B must be 2×1") && e.contains("found 1 rows"), "{e}");
    let e = err(&text(json!({"inner": {"B": [[1.0, 2.0], [0.5, 1.0]]}})));
    assert!(e.contains("inner.B must be 2×1") && e.contains("row 0 has 2 entries"), "{e}");
    let e = err(&text(json!({"inner": {"C": [[0.2, -0.3], [1.0, 1.0]]}})));
    assert!(e.contains("inner.C must be 1×2") && e.contains("found 2 rows"), "{e}");
    let e = err(&text(json!({"inner": {"C": [[0.2, -0.3, 1.0]]}})));
    assert!(e.contains("inner.C must be 1×2") && e.contains("row 0 has 3 entries"), "{e}");
    let e = err(&text(json!({"inner": {"D": [[1.0, 2.0]]}})));
    assert!(e.contains("inner.D must be 1×1"), "{e}");
}

#[test]
fn non_finite_entries_are_named_by_position() {
    let base = text(json!({}));
    let e = err(&base.replace("[0.0,0.9]", "[0.0,NaN]"));
    assert!(e.contains("inner.A[1][1] is NaN") && e.contains("finite"), "{e}");
    let e = err(&base.replace("[0.5]", "[-Infinity]"));
    assert!(e.contains("inner.B[1][0] is -inf"), "{e}");
    let e = err(&text(json!({"inner": {"C": [[0.2, "Infinity"]]}})));
    assert!(e.contains("inner.C[0][1] is inf"), "{e}");
    let e = err(&text(json!({"inner": {"D": [["NaN"]]}})));
    assert!(e.contains("inner.D[0][0] is NaN"), "{e}");
    let e = err(&text(json!({"inner": {"D": [["big"]]}})));
    assert!(e.contains("invalid type") && e.contains("a number"), "{e}");
}

#[test]
fn bad_scalars_are_rejected() {
    for (patch, want) in [
        (json!({"sample_time_s": 0.0}), "sample_time_s must be a positive finite number of seconds, got 0"),
        (json!({"sample_time_s": -0.025}), "got -0.025"),
        (
            json!({"sample_time_s": "Infinity"}),
            "sample_time_s must be a positive finite number of seconds, got inf",
        ),
        (json!({"outer_kp": "NaN"}), "outer_kp must be finite, got NaN"),
        (json!({"name": " "}), "name is empty"),
    ] {
        let e = err(&text(patch));
        assert!(e.contains(want), "{e} (wanted {want})");
    }
}

#[test]
fn unknown_keys_and_presets_are_rejected() {
    let e = err(&text(json!({"outer_gain": 2.0})));
    assert!(e.contains("unknown field `outer_gain`"), "{e}");
    let e = err(&text(json!({"inner": {"E": [[1.0]]}})));
    assert!(e.contains("unknown field `E`"), "{e}");
    let e = err(r#"{"name": "t"}"#);
    assert!(e.contains("missing field"), "{e}");
    let e = Controller::load("no-such-controller").unwrap_err().to_string();
    assert!(e.contains("unknown controller preset 'no-such-controller' (known: reference"), "{e}");
    let e = Controller::load("/nonexistent/k.json").unwrap_err();
    assert!(matches!(e, crate::Error::Io { .. }), "{e:?}");
}

#[test]
fn the_content_hash_follows_the_dynamics_only() {
    let c = Controller::from_json(&text(json!({})), "t").unwrap();
    let h = c.content_hash();
    assert!(h.starts_with("fnv1a64:") && h.len() == 8 + 16, "{h}");
    let renamed = Controller::from_json(&text(json!({"name": "other", "description": "x"})), "t").unwrap();
    assert_eq!(renamed.content_hash(), h);
    let changed = Controller::from_json(&text(json!({"outer_kp": 2.5})), "t").unwrap();
    assert_ne!(changed.content_hash(), h);
    let pretty =
        serde_json::to_string_pretty(&serde_json::from_str::<Value>(&text(json!({}))).unwrap()).unwrap();
    assert_eq!(Controller::from_json(&pretty, "t").unwrap().content_hash(), h);
}

#[test]
fn limit_clamps_and_holds_trim_on_nan() {
    assert_eq!(limit(0.3, 0.17), 0.17);
    assert_eq!(limit(-0.3, 0.17), -0.17);
    assert_eq!(limit(0.1, 0.17), 0.1);
    assert_eq!(limit(f64::NAN, 0.17), 0.0);
}

#[test]
fn to_json_reads_back_to_the_same_dynamics_and_provenance() {
    let mut c = Controller::preset("reference").unwrap();
    c.provenance.insert("tool".into(), serde_json::json!("hssv design"));
    let back = Controller::from_json(&c.to_json().to_string(), "round trip").unwrap();
    assert_eq!(back.content_hash(), c.content_hash());
    assert_eq!(back.provenance, c.provenance);
    assert_eq!(back.expected, c.expected);
    assert_eq!(back.inner, c.inner);
}
