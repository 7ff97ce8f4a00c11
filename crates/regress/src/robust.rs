//! Robustness entries: a scenario point repeated over N seeds with relative parameter
//! perturbations spread over their ranges (a Latin hypercube: each parameter takes N
//! evenly spaced levels from low to high, both ends included, in a seeded order), and
//! the statistics over the runs — worst, median and the 95th percentile towards worse.

use super::baseline::{Judge, RobustSpec};
use campaign::run::RunSpec;
use model::error::{Result, config_err};
use model::noise::Rng;
use model::vehicle::VehicleConfig;
use plan::{CONTROLLER_KEYS, Plan, SweepPoint, check_override};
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
    check_override(name, &json!(1.0))?;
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

/// N evenly spaced levels from `lo` to `hi` (the middle for N = 1), in an order drawn from `rng`.
pub fn levels(n: usize, lo: f64, hi: f64, rng: &mut Rng) -> Vec<f64> {
    let mut v: Vec<f64> = match n {
        0 => Vec::new(),
        1 => vec![0.5 * (lo + hi)],
        _ => (0..n).map(|k| lo + (hi - lo) * k as f64 / (n - 1) as f64).collect(),
    };
    for i in (1..v.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        v.swap(i, j);
    }
    v
}

/// The robust runs of one concrete plan: seeds `seed`, `seed + 1`, …, each with its
/// perturbed values as overrides, recorded (with the seed) in the run's `point`.
pub fn robust_points(point: &Plan, spec: &RobustSpec) -> Result<Vec<Plan>> {
    let run = RunSpec::from_plan(point)?;
    let n = spec.seeds;
    let mut columns = Vec::new();
    for (k, (name, [lo, hi])) in spec.perturb.iter().enumerate() {
        let base = base_value(&run, name)?;
        let mut rng = Rng::new(0x5eed_0000 + k as u64);
        columns.push((name, base, levels(n, *lo, *hi, &mut rng)));
    }
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let mut p = point.clone();
        p.config.seed = point.config.seed.wrapping_add(i as u64);
        let mut values = point.point.as_ref().map(|sp| sp.values.clone()).unwrap_or_default();
        values.insert("seed".into(), json!(p.config.seed));
        for (name, base, lv) in &columns {
            let x = base * (1.0 + lv[i]);
            match name.as_str() {
                "tunnel_speed" | "vehicle.speed" => p.config.tunnel_speed_m_s = Some(x),
                _ => {
                    p.config.overrides.insert((*name).clone(), json!(x));
                }
            }
            values.insert((*name).clone(), json!(x));
        }
        p.point = Some(SweepPoint { index: i, values, variant: None });
        out.push(p);
    }
    Ok(out)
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
