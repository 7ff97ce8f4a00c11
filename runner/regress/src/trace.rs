//! The part of a run's telemetry the suite keeps: time, θ, q and θ_ref, collected from
//! the live telemetry sink of `run_point` (no recording needed).

use super::baseline::TraceBaseline;
use record::Recording;
use sim::engine::{Sample, Telemetry};

/// The recording's channel of loop samples.
const SAMPLE_TOPIC: &str = record::SAMPLE.topic;

/// A run's signals at its recording rate; angles relative to the trim pitch θ0, degrees.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// Time from run start, s.
    pub t: Vec<f64>,
    /// Absolute pitch θ, rad (θ0 subtracted by [`Trace::theta_deg`]).
    pub theta: Vec<f64>,
    /// Pitch rate q, rad/s.
    pub q: Vec<f64>,
    /// Pitch reference, rad (absolute).
    pub theta_ref: Vec<f64>,
}

impl Trace {
    /// An empty trace with room for `n` samples (no allocation in the loop until then).
    pub fn with_capacity(n: usize) -> Self {
        Self {
            t: Vec::with_capacity(n),
            theta: Vec::with_capacity(n),
            q: Vec::with_capacity(n),
            theta_ref: Vec::with_capacity(n),
        }
    }

    /// The number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True without samples.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The last sample's time, s (0 when empty).
    pub fn end_s(&self) -> f64 {
        self.t.last().copied().unwrap_or(0.0)
    }

    /// θ − θ0 in degrees.
    pub fn theta_deg(&self, theta0: f64) -> Vec<f64> {
        self.theta.iter().map(|x| (x - theta0).to_degrees()).collect()
    }

    /// θ_ref − θ0 in degrees.
    pub fn theta_ref_deg(&self, theta0: f64) -> Vec<f64> {
        self.theta_ref.iter().map(|x| (x - theta0).to_degrees()).collect()
    }
}

impl Trace {
    /// The trace of a recorded run (its `/sample` channel, angles in degrees rounded to
    /// 1e-4°): how the suite reads a run made elsewhere, e.g. on a server.
    pub fn from_recording(rec: &Recording) -> record::Result<Self> {
        let samples = rec.topic(SAMPLE_TOPIC);
        if samples.is_empty() {
            return Err(record::Error::Format(format!("the recording has no {SAMPLE_TOPIC} messages")));
        }
        let mut tr = Self::with_capacity(samples.len());
        for m in samples {
            let rad = |field: &str| m.value[field].as_f64().map(f64::to_radians);
            let (Some(theta), Some(q), Some(theta_ref)) =
                (rad("theta_deg"), rad("q_deg_s"), rad("theta_ref_deg"))
            else {
                return Err(record::Error::Format(format!(
                    "a {SAMPLE_TOPIC} message at {} ns lacks theta_deg, q_deg_s or theta_ref_deg",
                    m.log_time_ns
                )));
            };
            tr.t.push(m.log_time_ns as f64 * 1e-9);
            tr.theta.push(theta);
            tr.q.push(q);
            tr.theta_ref.push(theta_ref);
        }
        Ok(tr)
    }
}

impl Telemetry for Trace {
    fn sample(&mut self, s: &Sample) {
        self.t.push(s.t);
        self.theta.push(s.obs.state.theta);
        self.q.push(s.obs.state.q);
        self.theta_ref.push(s.theta_ref);
    }
}

/// `y` at time `at` by linear interpolation of the samples (`t` increasing); `None`
/// outside `[t[0], t[last]]`.
pub fn interpolate(t: &[f64], y: &[f64], at: f64) -> Option<f64> {
    let n = t.len().min(y.len());
    if n == 0 || !at.is_finite() || at < t[0] - 1e-9 || at > t[n - 1] + 1e-9 {
        return None;
    }
    let k = t[..n].partition_point(|&x| x < at);
    if k == 0 {
        return Some(y[0]);
    }
    if k >= n {
        return Some(y[n - 1]);
    }
    let (t0, t1) = (t[k - 1], t[k]);
    let w = if t1 > t0 { (at - t0) / (t1 - t0) } else { 1.0 };
    Some(y[k - 1] + w * (y[k] - y[k - 1]))
}

/// Resolution θ is stored with in a baseline, degrees.
pub const STORED_RESOLUTION_DEG: f64 = 1e-4;

/// The run's θ − θ0 resampled at `rate_hz` from t = 0, rounded to 0.0001°: what a baseline stores.
pub fn decimate(t: &[f64], theta_deg: &[f64], rate_hz: f64) -> TraceBaseline {
    let end = t.last().copied().unwrap_or(0.0);
    let n = (end * rate_hz + 1e-6).floor() as usize + 1;
    let theta_deg = (0..n)
        .filter_map(|i| interpolate(t, theta_deg, i as f64 / rate_hz))
        .map(|v| (v * 1e4).round() / 1e4)
        .map(|v| if v == 0.0 { 0.0 } else { v })
        .collect();
    TraceBaseline { rate_hz, theta_deg }
}
