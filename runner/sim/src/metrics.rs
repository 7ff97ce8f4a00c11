//! The metrics of docs/model.md §12, computed from a run's telemetry and its nonlinear
//! prediction: per pitch step, per run, and the model agreement fit%.

use crate::engine::Sample;
use plan::{SettlingBand, Step};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Per-step results, units in the names as stored.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepMetrics {
    pub index: usize,
    pub t0: f64,
    /// When the step ended (the next change of the reference or disturbance), s.
    #[serde(default)]
    pub end_s: f64,
    pub rise_time_s: f64,
    /// Largest excursion past the new level, % of the step; for a response that moved away
    /// from the reference, its largest distance from the new level (docs/model.md §12).
    pub overshoot_pct: f64,
    /// Largest move of θ beyond the old level, away from the new one, % of the step.
    #[serde(default)]
    pub wrong_way_pct: f64,
    /// Time from the jump until θ stayed inside the band; None (JSON null) when it never did.
    pub settling_time_s: Option<f64>,
    pub steady_state_error_deg: f64,
    /// The steady-state error in % of the step.
    #[serde(default)]
    pub steady_state_error_pct: f64,
    /// False when θ did not stay inside the band before the step ended.
    pub settled: bool,
    /// The settling band's half-width for this step, deg.
    #[serde(default)]
    pub band_deg: f64,
}

/// All metrics of a run: the flat stored values and the per-step list.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Metrics {
    pub values: BTreeMap<String, f64>,
    pub steps: Vec<StepMetrics>,
}

/// Settings of the metric definitions (docs/model.md §12).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricSettings {
    /// The settling band (default 2% of the step, at least 0.1°).
    pub band: SettlingBand,
    /// Share of the hold at its end over which the steady-state error is averaged (20%).
    pub steady_fraction: f64,
    /// Trim pitch θ0, rad: step levels are relative to it.
    pub theta0: f64,
}

impl MetricSettings {
    /// docs/model.md §12 definitions about the trim pitch `theta0` (rad).
    pub fn spec(theta0: f64) -> Self {
        Self { band: SettlingBand::default(), steady_fraction: 0.2, theta0 }
    }

    /// With the plan's settling band, when it names one.
    pub fn with_band(self, band: Option<SettlingBand>) -> Self {
        Self { band: band.unwrap_or(self.band), ..self }
    }
}

fn rms(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x * x;
        n += 1;
    }
    (n > 0).then(|| (s / n as f64).sqrt())
}

fn step_metrics(step: &Step, trace: &[Sample], set: &MetricSettings) -> Option<StepMetrics> {
    let (t0, t1) = (step.t_s, step.end_s);
    let (from, to) = (set.theta0 + step.from_rad, set.theta0 + step.to_rad);
    let w: Vec<&Sample> = trace.iter().filter(|s| s.t >= t0 && s.t < t1).collect();
    if w.len() < 2 {
        return None;
    }
    let span = to - from;
    // Progress towards the new level: 0 at the old level, 1 at the new one.
    let p = |s: &Sample| (s.obs.state.theta - from) / span;
    let first = |f: f64| w.iter().find(|s| p(s) >= f).map(|s| s.t);
    let rise_time_s = match (first(0.1), first(0.9)) {
        (Some(a), Some(b)) => b - a,
        _ => t1 - t0,
    };
    let lowest = w.iter().map(|s| p(s)).fold(f64::INFINITY, f64::min);
    let tail_start = t1 - set.steady_fraction * (t1 - t0);
    let tail: Vec<f64> = w.iter().filter(|s| s.t >= tail_start).map(|s| p(s)).collect();
    let tail_progress = if tail.is_empty() { 1.0 } else { tail.iter().sum::<f64>() / tail.len() as f64 };
    // A response that ends beyond the old level, away from the new one, moved the wrong way:
    // its overshoot is its farthest distance from the new level, never the 0 of "no overshoot".
    let overshoot_pct = if tail_progress < 0.0 {
        (1.0 - lowest) * 100.0
    } else {
        w.iter().map(|s| (p(s) - 1.0) * 100.0).fold(0.0f64, f64::max)
    };
    let wrong_way_pct = (-lowest * 100.0).max(0.0);
    let band = set.band.half_width(span);
    let last_out = w.iter().rposition(|s| (s.obs.state.theta - to).abs() > band);
    let settling_time_s = match last_out {
        None => Some(0.0),
        Some(i) if i + 1 < w.len() => Some(w[i + 1].t - t0),
        Some(_) => None,
    };
    let tail: Vec<f64> = w.iter().filter(|s| s.t >= tail_start).map(|s| to - s.obs.state.theta).collect();
    let sse = if tail.is_empty() { 0.0 } else { tail.iter().sum::<f64>() / tail.len() as f64 };
    Some(StepMetrics {
        index: step.index,
        t0,
        end_s: t1,
        rise_time_s,
        overshoot_pct,
        wrong_way_pct,
        settling_time_s,
        steady_state_error_deg: sse.abs().to_degrees(),
        steady_state_error_pct: 100.0 * (sse / span).abs(),
        settled: settling_time_s.is_some(),
        band_deg: band.to_degrees(),
    })
}

/// fit% = 100 (1 − ‖y − ŷ‖ / ‖y − mean(y)‖) of `y` against the prediction `yhat` (docs/model.md §12).
pub fn fit_pct(y: &[f64], yhat: &[f64]) -> f64 {
    let n = y.len().min(yhat.len());
    if n == 0 {
        return 0.0;
    }
    let mean = y[..n].iter().sum::<f64>() / n as f64;
    let err: f64 = y[..n].iter().zip(&yhat[..n]).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
    let var: f64 = y[..n].iter().map(|a| (a - mean) * (a - mean)).sum::<f64>().sqrt();
    // A constant signal has no variation to explain: a perfect match is 100, anything else 0.
    if var == 0.0 {
        return if err == 0.0 { 100.0 } else { 0.0 };
    }
    100.0 * (1.0 - err / var)
}

/// The amplitude of θ at the gust's frequency while the gust is on (docs/model.md §12): one
/// DFT bin over the whole cycles from the gust's first sample, θ's mean removed; None for
/// less than one cycle.
fn gust_response_amplitude(gust: &[&Sample]) -> Option<f64> {
    let first = gust.first()?;
    let f = first.gust.frequency_hz;
    let cycles = ((gust.last()?.t - first.t) * f).floor();
    if !(f > 0.0 && cycles >= 1.0) {
        return None;
    }
    let window: Vec<&Sample> = gust
        .iter()
        .copied()
        .take_while(|s| (s.t - first.t) * f < cycles && s.gust.frequency_hz == f)
        .collect();
    let n = window.len() as f64;
    let mean = window.iter().map(|s| s.obs.state.theta).sum::<f64>() / n;
    let (re, im) = window.iter().fold((0.0, 0.0), |(re, im), s| {
        let phase = std::f64::consts::TAU * f * (s.t - first.t);
        let x = s.obs.state.theta - mean;
        (re + x * phase.cos(), im - x * phase.sin())
    });
    Some(2.0 * re.hypot(im) / n)
}

/// Computes every metric of docs/model.md §12 that the trace allows. `prediction` is the nonlinear
/// run of the same schedule at the same sample times (empty: no fit metrics).
pub fn compute(trace: &[Sample], prediction: &[Sample], steps: &[Step], set: &MetricSettings) -> Metrics {
    let mut m = Metrics::default();
    let mut put = |k: &str, v: f64| {
        if v.is_finite() {
            m.values.insert(k.to_string(), v);
        }
    };
    if let Some(v) = rms(trace.iter().map(|s| s.theta_ref - s.obs.state.theta)) {
        put("tracking_rms_deg", v.to_degrees());
    }
    let per_step: Vec<StepMetrics> = steps.iter().filter_map(|s| step_metrics(s, trace, set)).collect();
    if !per_step.is_empty() {
        let max = |f: fn(&StepMetrics) -> f64| per_step.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        put("overshoot_pct_max", max(|s| s.overshoot_pct));
        put("rise_time_s_max", max(|s| s.rise_time_s));
        // An unsettled step has no settling time: the maximum exists only when all settled.
        let unsettled = per_step.iter().filter(|s| !s.settled).count();
        if unsettled == 0 {
            put("settling_time_s_max", max(|s| s.settling_time_s.unwrap_or(0.0)));
        }
        put("unsettled_steps", unsettled as f64);
        put("steady_state_error_deg_max", max(|s| s.steady_state_error_deg));
    }
    let gust: Vec<&Sample> = trace.iter().filter(|s| s.gust.on).collect();
    if let Some(v) = rms(gust.iter().map(|s| s.obs.state.theta - s.theta_ref)) {
        put("gust_pitch_rms_deg", v.to_degrees());
        let (lo, hi) = gust
            .iter()
            .map(|s| s.obs.state.theta)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
        put("gust_pitch_p2p_deg", (hi - lo).to_degrees());
    }
    if !trace.is_empty() {
        put(
            "cav_deflection_max_deg",
            trace.iter().map(|s| s.obs.surfaces.cav.abs()).fold(0.0, f64::max).to_degrees(),
        );
        put("saturation_fraction", trace.iter().filter(|s| s.saturated).count() as f64 / trace.len() as f64);
        let rate = trace
            .windows(2)
            .map(|p| ((p[1].obs.surfaces.cav - p[0].obs.surfaces.cav) / (p[1].t - p[0].t)).abs())
            .fold(0.0, f64::max);
        put("cav_rate_max_deg_s", rate.to_degrees());
    }
    if let Some(a) = gust_response_amplitude(&gust) {
        put("gust_response_amp_deg", a.to_degrees());
    }
    if !trace.is_empty() {
        put(
            "pitch_excursion_max_deg",
            trace.iter().map(|s| (s.obs.state.theta - set.theta0).abs()).fold(0.0, f64::max).to_degrees(),
        );
        put(
            "pitch_rate_max_deg_s",
            trace.iter().map(|s| s.obs.state.q.abs()).fold(0.0, f64::max).to_degrees(),
        );
        let rate = trace
            .windows(2)
            .map(|p| ((p[1].obs.surfaces.fin - p[0].obs.surfaces.fin) / (p[1].t - p[0].t)).abs())
            .fold(0.0, f64::max);
        put("fin_rate_max_deg_s", rate.to_degrees());
    }
    if !prediction.is_empty() {
        let th: Vec<f64> = trace.iter().map(|s| s.obs.state.theta).collect();
        let th_p: Vec<f64> = prediction.iter().map(|s| s.obs.state.theta).collect();
        let q: Vec<f64> = trace.iter().map(|s| s.obs.state.q).collect();
        let q_p: Vec<f64> = prediction.iter().map(|s| s.obs.state.q).collect();
        put("fit_theta_pct", fit_pct(&th, &th_p));
        put("fit_q_pct", fit_pct(&q, &q_p));
    }
    m.steps = per_step;
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::Observation;
    use model::vehicle::State;

    fn step(t_s: f64, end_s: f64, to_rad: f64) -> Step {
        Step { index: 0, t_s, end_s, from_rad: 0.0, to_rad, segment: None }
    }

    fn trace_of(f: impl Fn(f64) -> f64, dt: f64, t_end: f64) -> Vec<Sample> {
        (0..=((t_end / dt).round() as usize))
            .map(|k| {
                let t = k as f64 * dt;
                let theta_ref = if t >= 1.0 { 1.0 } else { 0.0 };
                Sample {
                    t,
                    theta_ref,
                    obs: Observation {
                        state: State { theta: f(t), ..State::default() },
                        ..Observation::default()
                    },
                    ..Sample::default()
                }
            })
            .collect()
    }

    #[test]
    fn a_gust_response_has_its_amplitude_at_the_gust_frequency_and_its_peak_rates() {
        // θ = 0.3 + A sin(2π f t) + a 3f harmonic while a 0.5 Hz gust is on from 1 s to 9 s.
        let (a, f) = (0.02, 0.5);
        let trace: Vec<Sample> = (0..=1000)
            .map(|k| {
                let t = k as f64 * 0.01;
                let on = (1.0..9.0).contains(&t);
                let w = std::f64::consts::TAU * f * (t - 1.0);
                let theta = if on { 0.3 + a * w.sin() + 0.005 * (3.0 * w).sin() } else { 0.3 };
                Sample {
                    t,
                    obs: Observation {
                        state: State {
                            theta,
                            q: if on { a * std::f64::consts::TAU * f * w.cos() } else { 0.0 },
                            ..State::default()
                        },
                        surfaces: model::vehicle::Surfaces { cav: 0.0, fin: 0.01 * t },
                        ..Observation::default()
                    },
                    gust: model::mount::Gust { on, amplitude: 0.01, frequency_hz: f, phase_rad: 0.0 },
                    ..Sample::default()
                }
            })
            .collect();
        let m = compute(&trace, &[], &[], &MetricSettings::spec(0.0)).values;
        let amp = m["gust_response_amp_deg"];
        assert!((amp - a.to_degrees()).abs() < 0.01 * a.to_degrees(), "{amp}");
        let q = m["pitch_rate_max_deg_s"];
        assert!((q - (a * std::f64::consts::TAU * f).to_degrees()).abs() < 1e-6, "{q}");
        assert!((m["fin_rate_max_deg_s"] - 0.01f64.to_degrees()).abs() < 1e-9);
        // Less than a cycle of gust: no amplitude.
        let short: Vec<Sample> = trace.iter().filter(|s| s.t < 2.5).cloned().collect();
        assert!(
            !compute(&short, &[], &[], &MetricSettings::spec(0.0))
                .values
                .contains_key("gust_response_amp_deg")
        );
    }

    #[test]
    fn a_first_order_step_has_its_textbook_figures() {
        // θ = 1 − e^{−(t−1)/τ}: rise 10–90% = τ ln 9, no overshoot, 2% settling at τ ln 50.
        let tau = 0.2;
        let tr = trace_of(|t| if t < 1.0 { 0.0 } else { 1.0 - (-(t - 1.0) / tau).exp() }, 1e-4, 5.0);
        let steps = [step(1.0, 5.0, 1.0)];
        let m = compute(&tr, &[], &steps, &MetricSettings::spec(0.0));
        let v = &m.values;
        assert!((v["rise_time_s_max"] - tau * 9f64.ln()).abs() < 1e-3, "{v:?}");
        assert!((v["settling_time_s_max"] - tau * 50f64.ln()).abs() < 1e-3, "{v:?}");
        assert_eq!(v["overshoot_pct_max"], 0.0);
        assert!(v["steady_state_error_deg_max"] < 1e-4, "e^-16 rad of a 1 rad step");
        assert!(m.steps[0].settled);
    }

    #[test]
    fn overshoot_and_unsettled_steps_are_reported() {
        // Sustained oscillation about the target: 30% overshoot, never settles.
        let tr = trace_of(|t| if t < 1.0 { 0.0 } else { 1.0 + 0.3 * (6.0 * (t - 1.0)).sin() }, 1e-3, 3.0);
        let steps = [step(1.0, 3.0, 1.0)];
        let m = compute(&tr, &[], &steps, &MetricSettings::spec(0.0));
        assert!((m.values["overshoot_pct_max"] - 30.0).abs() < 0.1, "{:?}", m.values);
        assert!(!m.steps[0].settled);
        assert_eq!(m.steps[0].settling_time_s, None, "never the step's length");
        assert!(!m.values.contains_key("settling_time_s_max"));
        assert_eq!(m.values["unsettled_steps"], 1.0);
    }

    #[test]
    fn a_step_that_goes_the_wrong_way_never_measures_as_a_perfect_one() {
        // A 1 rad step answered by θ = −2 (t − 1): away from the new level, 8 rad at the end.
        let tr = trace_of(|t| if t < 1.0 { 0.0 } else { -2.0 * (t - 1.0) }, 1e-3, 5.0);
        let steps = [step(1.0, 5.0, 1.0)];
        let m = compute(&tr, &[], &steps, &MetricSettings::spec(0.0));
        let s = &m.steps[0];
        assert!((s.overshoot_pct - 900.0).abs() < 1.0, "farthest from the new level: 9 steps, {s:?}");
        assert!((s.wrong_way_pct - 800.0).abs() < 1.0, "{s:?}");
        assert!(s.steady_state_error_pct > 700.0 && !s.settled, "{s:?}");
        assert_eq!(s.rise_time_s, 4.0, "never rose: the step's length");
        // The right way with no overshoot keeps 0, and no wrong-way move.
        let tr = trace_of(|t| if t < 1.0 { 0.0 } else { 1.0 - (-(t - 1.0) / 0.2).exp() }, 1e-3, 5.0);
        let m = compute(&tr, &[], &steps, &MetricSettings::spec(0.0));
        assert_eq!((m.steps[0].overshoot_pct, m.steps[0].wrong_way_pct), (0.0, 0.0));
    }

    #[test]
    fn the_settling_band_is_the_larger_of_its_parts() {
        // θ = 1 + 0.04 e^{−(t−1)}: outside a 2% band until t = 1 + ln 2, inside a 5% one at once.
        let tr = trace_of(|t| if t < 1.0 { 0.0 } else { 1.0 + 0.04 * (-(t - 1.0)).exp() }, 1e-3, 4.0);
        let steps = [step(1.0, 4.0, 1.0)];
        let at = |band: SettlingBand| {
            let m = compute(&tr, &[], &steps, &MetricSettings::spec(0.0).with_band(Some(band)));
            (m.steps[0].settling_time_s, m.steps[0].band_deg)
        };
        let two = at(SettlingBand { pct: 2.0, abs_rad: 0.0 });
        assert!((two.0.unwrap() - 2f64.ln()).abs() < 2e-3, "{two:?}");
        assert!((two.1 - 0.02f64.to_degrees()).abs() < 1e-9);
        assert_eq!(at(SettlingBand { pct: 5.0, abs_rad: 0.0 }).0, Some(0.0));
        // An absolute band of 0.03 rad wins over 2% (0.02 rad): inside from 1 + ln(4/3).
        let abs = at(SettlingBand { pct: 2.0, abs_rad: 0.03 });
        assert!((abs.0.unwrap() - (4.0f64 / 3.0).ln()).abs() < 2e-3, "{abs:?}");
        // Too tight to be met before the step ends: not settled.
        assert_eq!(at(SettlingBand { pct: 0.0, abs_rad: 1e-4 }).0, None);
    }

    #[test]
    fn fit_is_100_for_a_perfect_prediction_and_0_for_the_mean() {
        let y = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(fit_pct(&y, &y), 100.0);
        assert!((fit_pct(&y, &[2.5; 4])).abs() < 1e-12);
    }
}
