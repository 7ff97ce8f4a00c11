//! The tunnel's measured conditions around a rig run (docs/model.md §14): the gate waits for
//! the preconditions, the run's predictions use the speed and σ measured at its start, and a
//! sampler thread reads the conditions while it flies into the `/conditions` channel and the
//! run's events (a fault or leaving the preconditions is an event, never a silent hold).

use model::vehicle::{Vehicle, VehicleConfig};
use model::{Error, Result};
use record::{ConditionsMsg, Recorder};
use rig::conditions::{
    ConditionsConfig, Preconditions, Reading, Sampled, Sampler, Unmet, await_preconditions,
};
use serde::{Deserialize, Serialize};
use sim::engine::{Level, Sample, StopFlag, Telemetry};
use std::sync::atomic::Ordering;

/// What a run measured of the tunnel: the reading it started on (its predictions used it),
/// the vehicle file's values it replaced, and the readings while it flew.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunConditions {
    pub start: Reading,
    pub file_speed_m_s: f64,
    pub file_sigma: f64,
    /// Readings from the start to the end of the run, at most one a second.
    pub samples: Vec<Reading>,
    /// Faults of the source and departures from the preconditions during the run.
    pub faults: u32,
    /// Reports the sampler could not hand over (its channel was full).
    pub dropped: u64,
}

/// Connects to the acquisition and waits for `pre` (or takes one reading without any): the
/// first part of the gate that reads the tunnel. A refusal names the figures.
pub fn measured_start(
    cfg: &ConditionsConfig,
    pre: Option<&Preconditions>,
    rho_kg_m3: f64,
    stop: Option<&StopFlag>,
) -> Result<(rig::conditions::ConditionsClient, Reading)> {
    let refused = |e: Unmet| Error::Config(e.to_string());
    let mut client = cfg.connect().map_err(|e| refused(e.into()))?;
    let stopped = || stop.is_some_and(|s| s.load(Ordering::Relaxed));
    let reading = match pre {
        Some(p) => await_preconditions(&mut client, p, rho_kg_m3, cfg.period(), &stopped).map_err(refused)?,
        None => client.reading(rho_kg_m3).map_err(|e| refused(e.into()))?,
    };
    Ok((client, reading))
}

/// The run's vehicle at the measured speed and σ (docs/model.md §14), refused with the
/// reading when the file's ranges do not hold them.
pub fn vehicle_at(file: &VehicleConfig, r: &Reading) -> Result<Vehicle> {
    let c = VehicleConfig { speed: r.conditions.speed_m_s, sigma: r.sigma, ..file.clone() };
    c.build().map_err(|e| {
        Error::Config(format!("pre-run gate refused the rig run: the measured conditions ({r}) are outside the vehicle's ranges: {e}"))
    })
}

/// A run's telemetry with the sampler's reports folded in as they come: each reading into the
/// recording's `/conditions` channel, each fault and band change an event of the run. Taken on
/// the thread that drains the loop's telemetry, never the loop's.
pub(crate) struct Conditioned<'a, A: Telemetry + ?Sized> {
    pub sink: &'a mut A,
    pub rec: Option<&'a mut Recorder>,
    sampler: Option<Sampler>,
    start_ns: u64,
    kept: Vec<Reading>,
    faults: u32,
    dropped: u64,
    stop: Option<StopFlag>,
    abort_outside: bool,
    /// Why the conditions ended the run, and when (s from the start).
    pub aborted: Option<(f64, String)>,
}

/// Longest list of kept readings (one a second: a run of over 18 hours).
const KEPT_MAX: usize = 1 << 16;

impl<'a, A: Telemetry + ?Sized> Conditioned<'a, A> {
    pub fn new(
        sink: &'a mut A,
        rec: Option<&'a mut Recorder>,
        sampler: Option<Sampler>,
        start_ns: u64,
        duration_s: f64,
        pre: Option<&Preconditions>,
        stop: Option<StopFlag>,
    ) -> Self {
        let kept = if sampler.is_some() {
            Vec::with_capacity(((duration_s.max(0.0) as usize).saturating_add(120)).min(KEPT_MAX))
        } else {
            Vec::new()
        };
        Self {
            sink,
            rec,
            sampler,
            start_ns,
            kept,
            faults: 0,
            dropped: 0,
            stop,
            abort_outside: pre.is_some_and(|p| p.abort_outside),
            aborted: None,
        }
    }

    fn t_of(&self, at_unix_ms: i64) -> f64 {
        (at_unix_ms as f64 * 1e6 - self.start_ns as f64) * 1e-9
    }

    fn say(&mut self, t: f64, level: Level, text: &str) {
        if let Some(r) = self.rec.as_deref_mut() {
            Telemetry::log(r, t, level, text);
        }
        self.sink.log(t, level, text);
    }

    fn fault(&mut self, t: f64, text: String) {
        self.faults = self.faults.saturating_add(1);
        self.say(t, Level::Warning, &text);
        if self.abort_outside && self.aborted.is_none() {
            if let Some(s) = &self.stop {
                s.store(true, Ordering::Relaxed);
            }
            self.aborted = Some((t, format!("{text}; the preconditions abort the run")));
        }
    }

    fn take(&mut self, m: Sampled) {
        match m {
            Sampled::Reading(r) => {
                let ns = u64::try_from(r.at_unix_ms).unwrap_or(0).saturating_mul(1_000_000);
                let t = self.t_of(r.at_unix_ms);
                let c = &r.conditions;
                let msg = ConditionsMsg {
                    t_s: t,
                    speed_m_s: c.speed_m_s,
                    static_pressure_pa: c.static_pressure_pa,
                    water_temp_c: c.water_temp_c,
                    cavity_pressure_pa: c.cavity_pressure_pa,
                    sigma: r.sigma,
                    cavity_established: c.cavity_established,
                    ventilated: c.ventilated,
                };
                if let Some(rec) = self.rec.as_deref_mut() {
                    rec.conditions(ns, &msg);
                }
                let due = self.kept.last().is_none_or(|k| r.at_unix_ms - k.at_unix_ms >= 1000);
                if due && self.kept.len() < self.kept.capacity() {
                    self.kept.push(r);
                }
            }
            Sampled::Fault { at_unix_ms, message } => {
                let t = self.t_of(at_unix_ms);
                self.fault(t, format!("tunnel conditions fault: {message}; no reading is held in its place"));
            }
            Sampled::Restored { at_unix_ms } => {
                let t = self.t_of(at_unix_ms);
                self.say(t, Level::Info, "tunnel conditions: the source answers again");
            }
            Sampled::Band { at_unix_ms, outside: Some(why) } => {
                let t = self.t_of(at_unix_ms);
                self.fault(t, format!("tunnel conditions left the preconditions: {why}"));
            }
            Sampled::Band { at_unix_ms, outside: None } => {
                let t = self.t_of(at_unix_ms);
                self.say(t, Level::Info, "tunnel conditions are within the preconditions again");
            }
        }
    }

    fn drain(&mut self) {
        while let Some(m) = self.sampler.as_ref().and_then(Sampler::try_next) {
            self.take(m);
        }
    }

    /// Stops the sampler, folds in its last reports, and returns what the run measured.
    pub fn close(&mut self, start: Reading, file: (f64, f64)) -> RunConditions {
        if let Some(s) = self.sampler.take() {
            let (rest, dropped) = s.finish();
            self.dropped = dropped;
            for m in rest {
                self.take(m);
            }
        }
        RunConditions {
            start,
            file_speed_m_s: file.0,
            file_sigma: file.1,
            samples: std::mem::take(&mut self.kept),
            faults: self.faults,
            dropped: self.dropped,
        }
    }
}

impl<A: Telemetry + ?Sized> Telemetry for Conditioned<'_, A> {
    fn sample(&mut self, s: &Sample) {
        if let Some(r) = self.rec.as_deref_mut() {
            r.sample(s);
        }
        self.sink.sample(s);
        self.drain();
    }
    fn event(&mut self, t: f64, text: &str) {
        self.log(t, Level::Info, text);
    }
    fn log(&mut self, t: f64, level: Level, text: &str) {
        self.say(t, level, text);
    }
    fn abort(&mut self, t: f64, reason: &str) {
        if let Some(r) = self.rec.as_deref_mut() {
            r.abort(t, reason);
        }
        self.sink.abort(t, reason);
    }
    fn timing(&mut self, t: f64, timing: &sim::pacer::LoopTiming) {
        if let Some(r) = self.rec.as_deref_mut() {
            r.timing(t, timing);
        }
        self.sink.timing(t, timing);
    }
    fn start(&mut self, start_unix_ns: u64) {
        if let Some(r) = self.rec.as_deref_mut() {
            r.start(start_unix_ns);
        }
        self.sink.start(start_unix_ns);
    }
    fn prediction(&mut self, prediction: &[Sample]) {
        if let Some(r) = self.rec.as_deref_mut() {
            r.prediction(prediction);
        }
        self.sink.prediction(prediction);
    }
}
