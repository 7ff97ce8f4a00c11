//! Robustness entries: a scenario point repeated as a Monte Carlo — the language's
//! `monte_carlo` primitive, samples with their own seeds and settings drawn from their
//! distributions — and the statistics over the runs: worst, median and the 95th percentile
//! towards worse.

use super::baseline::{Judge, RobustSpec};
use campaign::run::RunSpec;
use model::error::{Result, config_err};
use model::vehicle::VehicleConfig;
use plan::{CONTROLLER_KEYS, Plan, check_override};
use serde_json::{Value, json};
use sim::transducer::sim::SimConfig;

/// Checks that `name` is a number the suite can perturb.
pub fn check_perturb_name(name: &str) -> Result<()> {
    if name == "tunnel_speed" || name == "controller.outer_kp" {
        return Ok(());
    }
    if name.starts_with("controller.") {
        let known = CONTROLLER_KEYS.join(", ");
        return Err(config_err(format!(
            "'{name}' cannot be perturbed (of {known}, only controller.outer_kp can)"
        )));
    }
    check_override(name, &json!(1.0)).map_err(|e| config_err(e.to_string()))?;
    let base = if let Some(k) = name.strip_prefix("vehicle.") {
        let v = VehicleConfig::preset(plan::DEFAULT_VEHICLE)?;
        serde_json::to_value(v).ok().and_then(|v| lookup(&v, k).cloned())
    } else if let Some(k) = name.strip_prefix("backend.") {
        serde_json::to_value(SimConfig::default()).ok().and_then(|v| lookup(&v, k).cloned())
    } else {
        None
    };
    match base {
        Some(Value::Number(_)) => Ok(()),
        Some(other) => {
            Err(config_err(format!("'{name}' cannot be perturbed: it is not a number (default {other})")))
        }
        None => Err(config_err(format!("'{name}' names no setting"))),
    }
}

fn lookup<'a>(v: &'a Value, dotted: &str) -> Option<&'a Value> {
    dotted.split('.').try_fold(v, |v, k| v.get(k))
}

/// The value `name` has in a resolved run.
fn base_value(spec: &RunSpec, name: &str) -> Result<f64> {
    let found = match name {
        "tunnel_speed" | "vehicle.speed" => Some(spec.vehicle.config.speed),
        "controller.outer_kp" => Some(spec.controller.outer_kp),
        _ => {
            let (group, key) = name.split_once('.').unwrap_or((name, ""));
            let v = match group {
                "vehicle" => serde_json::to_value(&spec.vehicle.config).ok(),
                "backend" => serde_json::to_value(&spec.sim).ok(),
                _ => None,
            };
            v.as_ref().and_then(|v| lookup(v, key)).and_then(Value::as_f64)
        }
    };
    found
        .filter(|x| x.is_finite())
        .ok_or_else(|| config_err(format!("robust: '{name}' is not a number to perturb")))
}

/// The robust runs of one concrete plan: a Monte Carlo of `spec.seeds` samples drawn by the
/// language's own `monte_carlo` ([`scenario::monte_carlo_points`]), each recorded with its
/// seed and drawn values in the run's `point`.
pub fn robust_points(point: &Plan, spec: &RobustSpec) -> Result<Vec<Plan>> {
    let mut dists = Vec::with_capacity(spec.perturb.len());
    for (name, p) in &spec.perturb {
        check_perturb_name(name)?;
        let d = p.dist().map_err(|e| config_err(format!("robust: {name}: {e}")))?;
        dists.push((name.clone(), d));
    }
    // Every name resolves in this point's run before anything is drawn.
    let run = RunSpec::from_plan(point)?;
    for (name, _) in &dists {
        base_value(&run, name)?;
    }
    scenario::monte_carlo_points(point, spec.seeds, &dists).map_err(|e| config_err(format!("robust: {e}")))
}

/// Worst, median and 95th percentile towards worse of one metric over the robust runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stat {
    pub worst: f64,
    pub p50: f64,
    pub p95: f64,
}

impl Stat {
    /// The statistic `judge` names.
    pub fn judged(&self, judge: Judge) -> f64 {
        match judge {
            Judge::Worst => self.worst,
            Judge::P95 => self.p95,
            Judge::P50 => self.p50,
        }
    }
}

/// Quantile `q` of sorted values, interpolated linearly between order statistics.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The statistics of `values` (non-finite ones ignored); `None` without any.
pub fn stat(values: &[f64], higher_is_worse: bool) -> Option<Stat> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(if higher_is_worse {
        Stat { worst: v[v.len() - 1], p50: quantile(&v, 0.5), p95: quantile(&v, 0.95) }
    } else {
        Stat { worst: v[0], p50: quantile(&v, 0.5), p95: quantile(&v, 0.05) }
    })
}
