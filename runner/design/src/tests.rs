//! Synthesis checks that do not need an outside tool: the central controller stabilises
//! the augmented plant and meets its γ, and each violated assumption is named.

use super::*;
use crate::hinf::{close, controller_at, hinf_norm};

pub(crate) const REFERENCE_WEIGHTS: &str = r#"
    sample_time_s = 0.025
    outer_kp = 2.0
    pade_order = 4
    [w1]
    m = 2.5
    omega_rad_s = 4.6
    a = 0.01
    [w2]
    gain = 0.02
    [w3]
    m = 2.0
    omega_rad_s = 4.0
    a = 0.02
"#;

fn preset() -> Vehicle {
    Vehicle::load("tunnel-scale-2015").unwrap()
}

#[test]
fn the_central_controller_stabilises_and_meets_gamma() {
    let w = Weights::from_toml(REFERENCE_WEIGHTS, "reference").unwrap();
    let (_, p) = generalized_plant(&preset(), &w).unwrap();
    let syn =
        hinf::synthesize(&p, &GammaSearch { controller_factor: 1.1, ..GammaSearch::default() }).unwrap();
    assert!((syn.controller_gamma - 1.1 * syn.gamma).abs() < 1e-12);
    assert!(syn.gamma.is_finite() && syn.gamma > 0.0, "{}", syn.gamma);
    assert!(syn.gamma - syn.gamma_infeasible <= 1e-4 * syn.gamma * 1.0001);
    let cl = close(&p, &syn.controller);
    assert!(cl.spectral_abscissa() < 0.0, "closed loop unstable: {}", cl.spectral_abscissa());
    let norm = hinf_norm(&cl, 1e-5);
    assert!(norm <= syn.controller_gamma * 1.001, "‖Tzw‖∞ = {norm} > γ = {}", syn.controller_gamma);
    // At a larger γ the central controller is a suboptimal one, still within its bound.
    let k = controller_at(&p, 2.0 * syn.gamma).unwrap();
    let cl = close(&p, &k);
    assert!(cl.spectral_abscissa() < 0.0);
    assert!(hinf_norm(&cl, 1e-5) < 2.0 * syn.gamma);
    // Below the bracket nothing is feasible.
    assert!(hinf::feasible(&p, 0.99 * syn.gamma_infeasible).unwrap().is_err());
}

#[test]
fn without_w2_the_d12_rank_assumption_is_named() {
    let text = REFERENCE_WEIGHTS.replace("[w2]\n    gain = 0.02\n", "");
    let w = Weights::from_toml(&text, "no-w2").unwrap();
    let e = synthesize(&preset(), &w).unwrap_err().to_string();
    assert!(e.contains("D12 has full column rank") && e.contains("W2"), "{e}");
}

#[test]
fn an_integrator_in_w1_is_named_as_not_detectable() {
    let text = REFERENCE_WEIGHTS.replace("a = 0.01", "a = 0.0");
    let w = Weights::from_toml(&text, "integral").unwrap();
    let e = synthesize(&preset(), &w).unwrap_err().to_string();
    assert!(e.contains("(C2, A) is detectable") && e.contains("W1 with A1 = 0"), "{e}");
}

#[test]
fn the_design_flies_and_writes_a_loadable_controller() {
    let w = Weights::from_toml(REFERENCE_WEIGHTS, "reference").unwrap();
    let v = preset();
    let d = design(&DesignInput {
        vehicle: &v,
        vehicle_label: "tunnel-scale-2015".into(),
        weights: &w,
        weights_label: "reference".into(),
        predict_maneuver: true,
    })
    .unwrap();
    let s = &d.summary;
    assert!(s.margins.inner_stable && s.margins.outer_stable, "{s:?}");
    let back = Controller::from_json(&d.json, "designed").unwrap();
    assert_eq!(back.content_hash(), s.controller_hash);
    assert_eq!(back.provenance["gamma"], serde_json::json!(s.gamma));
    assert_eq!(back.provenance["vehicle"], "tunnel-scale-2015");
    // The file records the delay it was designed for, where `analyze` reads it.
    assert_eq!(
        (back.expected["delay_s"].as_f64(), back.design_delay_s()),
        (Some(w.delay_s), Some(w.delay_s))
    );
    let m = s.maneuver.unwrap();
    assert!(m.overshoot_pct.is_some() && m.gust_pitch_rms_deg.is_some(), "{m:?}");
    let html = d.html(&w);
    assert!(html.contains("<svg") && html.contains("1/|W1|") && !html.contains("<script"));
    eprintln!("{}", serde_json::to_string_pretty(s).unwrap());
}

#[test]
fn a_vanishing_filter_riccati_solution_is_accepted_at_every_gamma() {
    // For mixed sensitivity with a stable plant Y∞ = 0: the residual test must not reject it.
    let w = Weights::from_toml(REFERENCE_WEIGHTS, "reference").unwrap();
    let mut c = model::vehicle::VehicleConfig::preset("tunnel-scale-2015").unwrap();
    c.cav_fit = Some(model::vehicle::CavitatorFit { a0: 0.902, a1: 0.9016, a2: -0.895, a3: -0.578 });
    let (_, p) = generalized_plant(&c.build().unwrap(), &w).unwrap();
    let syn = hinf::synthesize(&p, &GammaSearch::default()).unwrap();
    for k in 0..40 {
        let g = syn.gamma * (1.0 + 0.05 * k as f64);
        assert!(hinf::feasible(&p, g).unwrap().is_ok(), "γ = {g}: {:?}", hinf::feasible(&p, g).unwrap());
    }
}
