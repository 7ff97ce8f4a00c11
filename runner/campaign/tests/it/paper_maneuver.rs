//! The paper's Fig. 12 maneuver (docs/model.md §11) through the runner API: the nonlinear
//! prediction shows the paper's figures, and the hybrid loop on the simulated
//! transducer agrees with it.

use campaign::run::RunSpec;
use model::controller::Controller;
use model::trim::TrimMode;
use model::vehicle::Vehicle;
use plan::{Action, Backend, Event, Timeline};
use sim::transducer::sim::SimConfig;

/// Settle 2 s; five steps to `step_deg` for 4 s and back for 4 s; then the 1° gust at 0.5 Hz for 20 s.
fn paper_timeline(step_deg: f64) -> Timeline {
    let ev = |t_s: f64, action: Action| Event { t_s, action, at: None };
    let mut events = Vec::new();
    let mut t = 2.0;
    for _ in 0..5 {
        events.push(ev(t, Action::PitchRef { theta_ref_rad: step_deg.to_radians() }));
        events.push(ev(t + 4.0, Action::PitchRef { theta_ref_rad: 0.0 }));
        t += 8.0;
    }
    events
        .push(ev(t, Action::GustOn { freq_hz: 0.5, amplitude_rad: Some(1f64.to_radians()), phase_rad: 0.0 }));
    let mut timeline = Timeline { duration_s: t + 20.0, events, ..Timeline::default() };
    timeline.derive();
    timeline
}

fn spec(backend: Backend, noise: bool, seed: u64, step_deg: f64) -> RunSpec {
    RunSpec {
        vehicle: Vehicle::load("tunnel-scale-2015").unwrap(),
        controller: Controller::preset("reference").unwrap(),
        sim: SimConfig { noise, ..SimConfig::default() },
        backend,
        trim_mode: TrimMode::Supported,
        seed,
        record_rate_hz: 200.0,
        timeline: paper_timeline(step_deg),
        stop: None,
        realtime: false,
        rig: None,
    }
}

#[test]
fn nonlinear_prediction_shows_the_paper_figures() {
    let out = spec(Backend::Nonlinear, false, 1, 5.0).run().unwrap();
    let m = &out.metrics.values;
    eprintln!("{m:#?}");
    assert_eq!(out.metrics.steps.len(), 10, "five steps up and five down");
    let near = |k: &str, want: f64, tol: f64| {
        assert!((m[k] - want).abs() <= tol, "{k} = {} (paper ≈ {want} ± {tol})", m[k]);
    };
    near("overshoot_pct_max", 11.0, 3.0);
    near("rise_time_s_max", 0.6, 0.15);
    near("cav_deflection_max_deg", 2.6, 0.4);
    near("gust_pitch_rms_deg", 0.9, 0.2);
    assert_eq!(m["saturation_fraction"], 0.0);
}

#[test]
fn nine_degree_steps_do_not_saturate_the_cavitator() {
    let out = spec(Backend::Nonlinear, false, 1, 9.0).run().unwrap();
    let m = &out.metrics.values;
    assert!((m["cav_deflection_max_deg"] - 5.2).abs() < 0.8, "{m:?}");
    assert_eq!(m["saturation_fraction"], 0.0);
}

#[test]
fn hybrid_loop_on_the_simulated_transducer_agrees_with_the_prediction() {
    let out = spec(Backend::Sim, false, 1, 5.0).run().unwrap();
    let m = &out.metrics.values;
    eprintln!("{m:#?}");
    assert!(m["fit_theta_pct"] > 90.0, "fit θ = {}", m["fit_theta_pct"]);
    assert!(m["fit_q_pct"] > 80.0, "fit q = {}", m["fit_q_pct"]);
    assert_eq!(out.trace.len(), out.prediction.len());
}

#[test]
fn same_seed_same_run_bit_for_bit_and_different_seeds_differ() {
    let a = spec(Backend::Sim, true, 7, 5.0).run().unwrap();
    let b = spec(Backend::Sim, true, 7, 5.0).run().unwrap();
    let c = spec(Backend::Sim, true, 8, 5.0).run().unwrap();
    assert!(a.trace == b.trace, "same seed must repeat exactly");
    let bits = |o: &campaign::run::RunOutcome| -> Vec<u64> {
        o.trace.iter().map(|s| s.obs.state.theta.to_bits()).collect()
    };
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
    // With noise on, the hybrid still follows the prediction.
    assert!(a.metrics.values["fit_theta_pct"] > 85.0, "{:?}", a.metrics.values);
}
