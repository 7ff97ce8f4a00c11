//! Model agreement (docs/model.md §7): every run's fit to the nonlinear prediction is measured by
//! the run itself (`fit_theta_pct`, `fit_q_pct`); here the same schedule is also flown
//! on the linear model with modelled forces ([`LinearPlant`]) and the run's fit to that
//! is added (`fit_theta_linear_pct`, `fit_q_linear_pct`). Floors come from the baseline.

use super::trace::Trace;
use campaign::run::RunSpec;
use model::linearize::linearize;
use model::trim::trim;
use model::{Error, Result};
use plan::Plan;
use sim::engine::{LoopConfig, Sample, fly, sample_count};
use sim::metrics::fit_pct;
use sim::plant::LinearPlant;
use std::collections::BTreeMap;

/// The metrics an agreement floor may name.
pub const AGREEMENT_METRICS: &[&str] =
    &["fit_theta_pct", "fit_q_pct", "fit_theta_linear_pct", "fit_q_linear_pct"];

/// Flies the linear prediction of one concrete plan; returns the trim pitch θ0 (rad)
/// and the samples at the run's recording times.
pub fn linear_prediction(point: &Plan) -> Result<(f64, Vec<Sample>)> {
    let spec = RunSpec::from_plan(point)?;
    let t = trim(&spec.vehicle, spec.trim_mode)?;
    let lin = linearize(&spec.vehicle, &t);
    let cfg = LoopConfig {
        step_s: spec.sim.step_s,
        record_rate_hz: spec.record_rate_hz,
        gust_amplitude: spec.sim.gust_amplitude_deg.to_radians(),
        stop: None,
        realtime: false,
        deadline: None,
        inject_stall: None,
    };
    let mut out = Vec::with_capacity(sample_count(&spec.timeline, &cfg)?);
    let mut plant = LinearPlant::new(&spec.vehicle, &t, &lin, &spec.sim)?;
    let mut cascade = spec.controller.cascade();
    fly(&mut plant, &mut cascade, &spec.vehicle, &t, &spec.timeline, &cfg, &mut out)?;
    if out.iter().any(|s| !s.obs.state.theta.is_finite()) {
        return Err(Error::Numeric(format!("the linear prediction of '{}' diverged", point.name)));
    }
    Ok((t.state.theta, out))
}

/// Adds the fits of `trace` to the linear prediction to `metrics`.
pub fn add_linear_fits(metrics: &mut BTreeMap<String, f64>, trace: &Trace, prediction: &[Sample]) {
    if trace.is_empty() || prediction.is_empty() {
        return;
    }
    let th: Vec<f64> = prediction.iter().map(|s| s.obs.state.theta).collect();
    let q: Vec<f64> = prediction.iter().map(|s| s.obs.state.q).collect();
    for (k, v) in
        [("fit_theta_linear_pct", fit_pct(&trace.theta, &th)), ("fit_q_linear_pct", fit_pct(&trace.q, &q))]
    {
        if v.is_finite() {
            metrics.insert(k.to_string(), v);
        }
    }
}
