//! Defaults a new baseline is written with: per-metric tolerances and which way each
//! metric gets worse (for the robustness statistics).

use model::error::{Result, config_err};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A tolerance: `|measured − baseline| ≤ max(abs, rel · |baseline|)` (absolute in the metric's
/// unit); past it, only a change in the `worse` direction fails, the other is an improvement.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tolerance {
    #[serde(default)]
    pub abs: f64,
    #[serde(default)]
    pub rel: f64,
    /// Which way is worse; absent: the metric's default ([`default_worse`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worse: Option<Worse>,
}

/// Which direction of a change makes a metric worse.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Worse {
    /// Lower is better (errors, RMS, overshoot, times): a rise past the tolerance fails.
    Higher,
    /// Higher is better (fit, margins): a fall past the tolerance fails.
    Lower,
    /// Two-sided: any change past the tolerance fails.
    Either,
}

impl Worse {
    /// As written in the baseline file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Higher => "higher",
            Self::Lower => "lower",
            Self::Either => "either",
        }
    }
}

/// A measurement against its baseline and tolerance.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Change {
    Within,
    /// Past the tolerance, the better way.
    Improved,
    /// Past the tolerance the worse way, or not finite.
    Regressed,
}

/// Which way `metric` gets worse by default: higher for every stored metric of docs/model.md §12
/// (errors, RMS, overshoot, times, deflections), lower for fit percentages and margins, either
/// way for a name it does not know.
pub fn default_worse(metric: &str) -> Worse {
    if metric.starts_with("fit_") || metric.contains("margin") {
        Worse::Lower
    } else if plan::metric_info(metric).is_some() {
        Worse::Higher
    } else {
        Worse::Either
    }
}

impl Tolerance {
    /// How `measured` compares with `baseline` for `metric` (one-sided by its direction).
    pub fn change(&self, metric: &str, baseline: f64, measured: f64) -> Change {
        if !measured.is_finite() {
            return Change::Regressed;
        }
        if self.holds(baseline, measured) {
            return Change::Within;
        }
        match (self.worse.unwrap_or_else(|| default_worse(metric)), measured > baseline) {
            (Worse::Higher, false) | (Worse::Lower, true) => Change::Improved,
            _ => Change::Regressed,
        }
    }

    /// The allowed deviation from `baseline`.
    pub fn allowed(&self, baseline: f64) -> f64 {
        self.abs.max(self.rel * baseline.abs())
    }

    /// Whether `measured` is within the tolerance of `baseline` (with float round-off slack).
    pub fn holds(&self, baseline: f64, measured: f64) -> bool {
        let slack = 1e-9 * baseline.abs().max(1.0);
        measured.is_finite() && (measured - baseline).abs() <= self.allowed(baseline) + slack
    }

    /// As written in a report, e.g. `±max(3, 15%) = ±3`.
    pub fn describe(&self, baseline: f64, unit: &str) -> String {
        let n = chart::text::num;
        let a = self.allowed(baseline);
        let text = format!("±max({}, {}%) = ±{} {unit}", n(self.abs), n(self.rel * 100.0), n(a));
        match self.worse {
            Some(w) => format!("{} ({} is worse)", text.trim_end(), w.name()),
            None => text.trim_end().to_string(),
        }
    }

    pub(super) fn check(&self, at: &str) -> Result<()> {
        for (name, v) in [("abs", self.abs), ("rel", self.rel)] {
            if !v.is_finite() || v < 0.0 {
                return Err(config_err(format!("{at}.{name} must be a number >= 0, got {v}")));
            }
        }
        Ok(())
    }
}

/// Metrics that depend on the machine's timing, not on the controller, and are never
/// baselined: the loop's timing (`loop_…`) and the rig's transport figures (`rig_…`).
pub fn is_unstable(metric: &str) -> bool {
    metric.starts_with("loop_") || metric.starts_with("rig_")
}

/// The tolerance table a new baseline starts with; `"*"` is the fallback.
pub fn default_tolerances() -> BTreeMap<String, Tolerance> {
    let t = |abs, rel| Tolerance { abs, rel, worse: None };
    [
        ("tracking_rms_deg", t(0.05, 0.05)),
        ("overshoot_pct_max", t(3.0, 0.15)),
        ("rise_time_s_max", t(0.05, 0.1)),
        ("settling_time_s_max", t(0.25, 0.15)),
        // A step more or less that does not settle is noise, not a regression.
        ("unsettled_steps", t(1.0, 0.0)),
        ("steady_state_error_deg_max", t(0.02, 0.25)),
        ("gust_pitch_rms_deg", t(0.05, 0.1)),
        ("gust_pitch_p2p_deg", t(0.2, 0.1)),
        ("cav_deflection_max_deg", t(0.3, 0.1)),
        ("saturation_fraction", t(0.005, 0.0)),
        ("cav_rate_max_deg_s", t(5.0, 0.15)),
        ("fit_theta_pct", t(2.0, 0.0)),
        ("fit_q_pct", t(5.0, 0.0)),
        ("fit_theta_linear_pct", t(2.0, 0.0)),
        ("fit_q_linear_pct", t(5.0, 0.0)),
        ("*", t(0.0, 0.05)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// The tolerance for `metric` from a table: its own entry, else `"*"`, else 5% relative.
pub fn default_tolerance(table: &BTreeMap<String, Tolerance>, metric: &str) -> Tolerance {
    table.get(metric).or_else(|| table.get("*")).copied().unwrap_or(Tolerance {
        abs: 0.0,
        rel: 0.05,
        worse: None,
    })
}

/// True when a larger value is worse (every metric but the fit percentages).
pub fn higher_is_worse(metric: &str) -> bool {
    !metric.starts_with("fit_")
}
