//! The loop analysis against the reference controller's documented figures (docs/model.md §10).

use super::*;
use crate::linearize::linearize;
use crate::trim::{TrimMode, trim};
use crate::vehicle::Vehicle;

fn tunnel() -> LinearModel {
    let v = Vehicle::load("tunnel-scale-2015").unwrap();
    linearize(&v, &trim(&v, TrimMode::Supported).unwrap())
}

/// The report's value for each figure name of the controller file's `expected` block.
fn figure(r: &LoopReport, key: &str) -> Option<f64> {
    let (i, o) = (&r.inner, &r.outer);
    match key {
        "inner_gain_margin" => i.margins.gain_margin,
        "inner_phase_margin_deg" => i.margins.phase_margin_deg,
        "inner_gain_crossover_rad_s" => i.margins.phase_margin_rad_s,
        "sensitivity_peak" => Some(i.sensitivity_peak),
        "sensitivity_at_0p01_rad_s" => Some(i.sensitivity_low),
        "sensitivity_0db_crossing_hz" => i.sensitivity_crossing_hz,
        "complementary_sensitivity_max_above_6hz" => i.complementary_max_above_6hz,
        "outer_gain_margin" => o.margins.gain_margin,
        "outer_phase_margin_deg" => o.margins.phase_margin_deg,
        "outer_gain_crossover_rad_s" => o.margins.phase_margin_rad_s,
        _ => panic!("expected figure '{key}' has no counterpart in the loop report"),
    }
}

#[test]
fn the_reference_controller_reproduces_its_expected_block() {
    let c = Controller::preset("reference").unwrap();
    let r = analyze_loop(&tunnel(), &c, &LoopSetup::default()).unwrap();
    eprintln!("{}", r.to_text());
    assert!(r.inner.stable && r.outer.stable, "{r:?}");
    let mut checked = 0;
    for (key, want) in c.expected.iter().filter_map(|(k, v)| v.as_f64().map(|v| (k, v))) {
        let got = figure(&r, key).unwrap_or(f64::NAN);
        eprintln!("{key:<42} {got:>10.5} expected {want:>8.4} ({:+.2}%)", 100.0 * (got / want - 1.0));
        assert!((got - want).abs() <= 0.02 * want.abs(), "{key}: {got} vs expected {want}");
        checked += 1;
    }
    assert_eq!(checked, 10, "every figure of the expected block is checked");
}

/// The reference controller with its inner gain scaled by `k` and its outer gain by `kp`.
fn scaled(k: f64, kp: f64) -> Controller {
    let mut c = Controller::preset("reference").unwrap();
    c.inner.c *= k;
    c.inner.d *= k;
    c.outer_kp *= kp;
    c
}

#[test]
fn the_gain_margins_agree_with_the_closed_loop_poles() {
    let (lin, setup) = (tunnel(), LoopSetup::default());
    let r = analyze_loop(&lin, &scaled(1.0, 1.0), &setup).unwrap();
    let (gi, go) = (r.inner.margins.gain_margin.unwrap(), r.outer.margins.gain_margin.unwrap());
    let inner = |k: f64| analyze_loop(&lin, &scaled(k, 1.0), &setup).unwrap();
    assert!(inner(0.98 * gi).inner.stable && !inner(1.02 * gi).inner.stable, "inner GM {gi}");
    // At the margin the largest pole sits on the unit circle.
    assert!((inner(gi).inner_pole_modulus_max - 1.0).abs() < 1e-6);
    let outer = |kp: f64| analyze_loop(&lin, &scaled(1.0, kp), &setup).unwrap();
    assert!(outer(0.98 * go).outer.stable && !outer(1.02 * go).outer.stable, "outer GM {go}");
    assert!(outer(1.02 * go).inner.stable, "the outer gain does not touch the inner loop");
}

#[test]
fn a_fractional_delay_costs_phase_continuously() {
    let (lin, c) = (tunnel(), Controller::preset("reference").unwrap());
    let at = |d: f64| analyze_loop(&lin, &c, &LoopSetup { delay_s: d, ..LoopSetup::default() }).unwrap();
    let (r4, r44, r5) = (at(0.1), at(0.11), at(0.125));
    assert_eq!((r4.delay_samples, r44.delay_samples, r5.delay_samples), (4, 5, 5));
    let pm = |r: &LoopReport| r.inner.margins.phase_margin_deg.unwrap();
    let wc = r4.inner.margins.phase_margin_rad_s.unwrap();
    // Below Nyquist an extra 10 ms of delay is nearly a pure phase lag ω_c · 10 ms.
    let lag = (wc * 0.01).to_degrees();
    assert!((pm(&r4) - pm(&r44) - lag).abs() < 0.05 * lag, "{} {} {lag}", pm(&r4), pm(&r44));
    assert!(pm(&r44) > pm(&r5));
    let just_short = at(0.1 - 1e-9);
    assert!((pm(&just_short) - pm(&r4)).abs() < 1e-4, "continuity at a whole delay");
}

#[test]
fn the_response_is_exposed_for_plots() {
    let c = Controller::preset("reference").unwrap();
    let r = analyze_loop(&tunnel(), &c, &LoopSetup::default()).unwrap();
    let f = &r.response;
    assert_eq!(f.freq_rad_s.len(), SWEEP_POINTS);
    assert_eq!(*f.freq_rad_s.last().unwrap(), std::f64::consts::PI / c.sample_time_s);
    for curves in [&f.inner, &f.outer] {
        for v in [&curves.magnitude, &curves.phase_deg, &curves.sensitivity, &curves.complementary] {
            assert_eq!(v.len(), SWEEP_POINTS);
            assert!(v.iter().all(|x| x.is_finite()));
        }
        // Unwrapped: no jump of half a turn between neighbours.
        assert!(curves.phase_deg.windows(2).all(|w| (w[1] - w[0]).abs() <= 180.0));
    }
    let json = serde_json::to_value(&r).unwrap();
    assert!(json.get("response").is_none() && json["inner"]["sensitivity_peak"].is_number());
}

#[test]
fn the_swept_plant_equals_the_augmented_state_space() {
    // The sweep uses the six-state plant times z^−ℓ; the poles use the augmented system.
    let (lin, c) = (tunnel(), Controller::preset("reference").unwrap());
    for delay in [0.0, 0.1, 0.11, 0.013] {
        let p = sample(&lin, &ActuatorConfig::default(), c.sample_time_s, delay).unwrap();
        let mut ev = LoopEval::new(&p, &c);
        let aug = |row: &nalgebra::RowDVector<f64>| crate::controller::StateSpace {
            a: p.a.clone(),
            b: p.b.clone(),
            c: row.clone(),
            d: 0.0,
        };
        let (gq, gt) = (aug(&p.c_q), aug(&p.c_theta));
        for w in [0.01, 1.0, 14.1, 60.0, 125.0] {
            let z = nalgebra::Complex::from_polar(1.0, w * c.sample_time_s);
            let pt = ev.at(w);
            let (want_q, want_t) = (gq.response(z), gt.response(z));
            assert!(
                (pt.g_q - want_q).norm() < 1e-10 * want_q.norm(),
                "delay {delay}, ω {w}: {} vs {want_q}",
                pt.g_q
            );
            assert!((pt.g_theta - want_t).norm() < 1e-10 * want_t.norm(), "delay {delay}, ω {w}");
            assert!((pt.k - c.inner.response(z)).norm() < 1e-10 * pt.k.norm());
        }
    }
}

#[test]
fn bad_setups_are_rejected() {
    let c = Controller::preset("reference").unwrap();
    let e =
        analyze_loop(&tunnel(), &c, &LoopSetup { delay_s: f64::NAN, ..LoopSetup::default() }).unwrap_err();
    assert!(matches!(e, crate::Error::Config(_)) && e.to_string().contains("loop delay"), "{e}");
    let s: std::result::Result<LoopSetup, _> = serde_json::from_str(r#"{"delay": 0.1}"#);
    assert!(s.is_err());
}

#[test]
fn the_reference_controller_meets_the_paper_anchors_docs_claim_and_misses_the_two_it_says() {
    // docs/model.md §10: the paper's figures for its own controller, against ours at 0.1 s.
    let c = Controller::preset("reference").unwrap();
    let r = analyze_loop(&tunnel(), &c, &LoopSetup::default()).unwrap();
    let (i, o) = (&r.inner, &r.outer);
    let gm_i = i.margins.gain_margin.unwrap();
    let pm_i = i.margins.phase_margin_deg.unwrap();
    assert!(gm_i >= 2.2 && pm_i >= 67.0, "inner GM {gm_i} ≥ 2.2, PM {pm_i}° ≥ 67°");
    assert!(i.sensitivity_low < 0.04 && i.sensitivity_peak <= 2.5, "{i:?}");
    let t6 = i.complementary_max_above_6hz.unwrap();
    assert!(t6 < 0.15, "|T| above 6 Hz {t6} < 0.15");
    let gm_o = o.margins.gain_margin.unwrap();
    assert!(gm_o >= 4.0, "outer GM {gm_o} ≥ 4");
    // Missed, as the doc says: with the paper's ≈11% overshoot and 0.6 s rise, this model's
    // outer loop has PM ≈ 58°, not 70.9°; the inner |S| reaches 1 at ≈ 0.65 Hz, not 0.73 Hz.
    let pm_o = o.margins.phase_margin_deg.unwrap();
    assert!((55.0..61.0).contains(&pm_o), "outer PM {pm_o}°");
    let s1 = i.sensitivity_crossing_hz.unwrap();
    assert!((0.62..0.69).contains(&s1), "|S| = 1 at {s1} Hz");
}
