//! A gust switched on again while on restarts its sine at its phase (docs/model.md §8), and the
//! prediction, the hybrid loop on the simulated transducer and the hybrid loop on the rig
//! (the in-process emulator over loopback) agree on that phase after each restart.

use campaign::run::RunSpec;
use model::controller::Controller;
use model::trim::TrimMode;
use model::vehicle::Vehicle;
use plan::{Action, Backend, Event, Timeline};
use rig::RigConfig;
use rig::emulator::{Emulator, EmulatorConfig};
use sim::engine::Sample;
use sim::transducer::sim::SimConfig;
use std::f64::consts::TAU;

const AMPLITUDE_RAD: f64 = 0.02;
/// The three switch-ons: (time s, frequency Hz). The second changes the frequency, the third
/// repeats the second's setting: both restart the sine.
const GUSTS: [(f64, f64); 3] = [(0.5, 0.25), (2.0, 0.5), (3.5, 0.5)];
const END_S: f64 = 5.0;

fn timeline() -> Timeline {
    let events = GUSTS
        .iter()
        .map(|&(t_s, freq_hz)| Event {
            t_s,
            action: Action::GustOn { freq_hz, amplitude_rad: Some(AMPLITUDE_RAD), phase_rad: 0.0 },
            at: None,
        })
        .collect();
    let mut timeline = Timeline { duration_s: END_S, events, ..Timeline::default() };
    timeline.derive();
    timeline
}

fn spec(backend: Backend, rig: Option<RigConfig>) -> RunSpec {
    RunSpec {
        vehicle: Vehicle::load("tunnel-scale-2015").unwrap(),
        controller: Controller::preset("reference").unwrap(),
        sim: SimConfig { noise: false, ..SimConfig::default() },
        backend,
        trim_mode: TrimMode::Supported,
        seed: 1,
        record_rate_hz: 200.0,
        timeline: timeline(),
        stop: None,
        realtime: false,
        rig,
    }
}

/// The flow angle docs/model.md §8 gives at `t`: the latest switch-on's sine from its time (a
/// sample at a switch-on's own time was read before the loop acted on it).
fn model_angle(t: f64) -> f64 {
    match GUSTS.iter().rev().find(|(t_on, _)| *t_on < t - 1e-9) {
        Some(&(t_on, f)) => AMPLITUDE_RAD * (TAU * f * (t - t_on)).sin(),
        None => 0.0,
    }
}

/// The largest |gust angle − the model's| over the samples from `skip_s` after each switch-on.
fn worst(samples: &[Sample], skip_s: f64) -> (f64, f64) {
    samples
        .iter()
        .filter(|s| GUSTS.iter().all(|(t_on, _)| !(s.t >= *t_on && s.t < t_on + skip_s)))
        .map(|s| ((s.obs.gust_angle - model_angle(s.t)).abs(), s.t))
        .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a })
}

#[test]
fn a_restarted_gust_has_the_same_phase_in_the_prediction_and_the_simulated_loop() {
    let out = spec(Backend::Sim, None).run().unwrap();
    assert!(out.trace.iter().any(|s| s.t > GUSTS[2].0 + 1.0), "the run reached past the last restart");
    let (pred, at) = worst(&out.prediction, 0.0);
    assert!(pred < 1e-9, "the prediction's gust is off the model by {pred} rad at {at} s");
    let (loop_err, at) = worst(&out.trace, 0.0);
    assert!(loop_err < 1e-9, "the simulated loop's gust is off the model by {loop_err} rad at {at} s");
}

#[test]
fn a_restarted_gust_has_the_same_phase_in_the_prediction_and_the_rig_loop() {
    let cfg = EmulatorConfig { rdt_port: 0, link_port: 0, ..EmulatorConfig::default() };
    let emu = Emulator::bind(&cfg).unwrap().spawn().unwrap();
    let mut rig = RigConfig::at("127.0.0.1", emu.rdt_addr().port(), emu.link_addr().port());
    rig.transducer.http_port = emu.http_addr().port();
    // Deadlines a machine shared with other builds keeps: this test is about the gust's phase.
    rig.limits.watchdog_ms = 200;
    rig.limits.link_watchdog_ms = 200;
    rig.limits.max_late_ms = 200.0;
    rig.limits.max_overruns_in_row = 400;
    let s = spec(Backend::Rig, Some(rig));
    let out = s.run().unwrap();
    assert!(out.stats.tripped.is_none() && out.stats.stopped_at.is_none(), "{:?}", out.stats);
    let (pred, at) = worst(&out.prediction, 0.0);
    assert!(pred < 1e-9, "the prediction's gust is off the model by {pred} rad at {at} s");
    // The rig's flow angle comes back over the link a few steps late (more on a loaded
    // machine): 0.1 s after a switch-on, a lag of 30 ms is 0.1 A at 0.5 Hz; a sine left
    // running through a restart is off by more than A here.
    let (loop_err, at) = worst(&out.trace, 0.1);
    assert!(
        loop_err < 0.25 * AMPLITUDE_RAD,
        "the rig loop's gust is off the model by {loop_err} rad at {at} s (amplitude {AMPLITUDE_RAD})"
    );
}
