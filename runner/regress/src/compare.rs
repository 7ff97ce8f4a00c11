//! Baseline comparison of a run's metrics: each stored metric with its tolerance; one
//! missing from the run fails, naming it; one new in the run is listed, not judged.

use super::baseline::{MetricBaseline, Tolerance};
use super::tolerances::{Change, default_worse, is_unstable};
use plan::metric_info;
use std::collections::BTreeMap;

/// One metric: the baseline, the measurement and whether they agree.
#[derive(Clone, Debug, PartialEq)]
pub struct MetricComparison {
    pub metric: String,
    /// Absent for a metric the baseline does not know.
    pub baseline: Option<f64>,
    /// Absent for a metric the run did not produce.
    pub measured: Option<f64>,
    pub tolerance: Option<Tolerance>,
    /// Within its tolerance, moved the better way, or new.
    pub ok: bool,
    /// Moved past its tolerance the better way: reported, never a failure.
    pub improved: bool,
}

impl MetricComparison {
    /// The metric's unit (empty when unknown).
    pub fn unit(&self) -> &'static str {
        metric_unit(&self.metric)
    }

    /// measured − baseline, when both exist.
    pub fn delta(&self) -> Option<f64> {
        Some(self.measured? - self.baseline?)
    }

    /// One line naming the metric, the baseline, the measured value and the tolerance.
    pub fn message(&self) -> String {
        let u = self.unit();
        let n = chart::text::num;
        match (self.baseline, self.measured, self.tolerance) {
            (Some(b), Some(m), Some(t)) => format!(
                "{} {}: baseline {} {u}, measured {} {u} (Δ {} {u}), tolerance {}, {} is worse",
                self.metric,
                if self.improved { "improved" } else { "moved" },
                n(b),
                n(m),
                chart::text::signed(m - b),
                t.describe(b, u),
                t.worse.unwrap_or_else(|| default_worse(&self.metric)).name()
            ),
            (Some(b), None, _) => {
                format!("{} is in the baseline ({} {u}) but the run did not measure it", self.metric, n(b))
            }
            (None, Some(m), _) => format!("{} = {} {u} is new: not in the baseline", self.metric, n(m)),
            _ => self.metric.clone(),
        }
    }
}

/// The unit of a metric by name, including the suite's own agreement metrics.
pub fn metric_unit(metric: &str) -> &'static str {
    if metric.starts_with("fit_") {
        return "%";
    }
    metric_info(metric).map_or("", |m| m.unit)
}

/// Compares every metric of the baseline and of the run, sorted by name.
pub fn compare_metrics(
    baseline: &BTreeMap<String, MetricBaseline>,
    measured: &BTreeMap<String, f64>,
) -> Vec<MetricComparison> {
    let mut out: Vec<MetricComparison> = baseline
        .iter()
        .map(|(k, b)| {
            let m = measured.get(k).copied();
            let t = b.tolerance();
            let change = m.map(|m| t.change(k, b.value, m));
            MetricComparison {
                metric: k.clone(),
                baseline: Some(b.value),
                measured: m,
                tolerance: Some(t),
                ok: matches!(change, Some(Change::Within | Change::Improved)),
                improved: change == Some(Change::Improved),
            }
        })
        .collect();
    for (k, m) in measured {
        if !baseline.contains_key(k) && !is_unstable(k) {
            out.push(MetricComparison {
                metric: k.clone(),
                baseline: None,
                measured: Some(*m),
                tolerance: None,
                ok: true,
                improved: false,
            });
        }
    }
    out.sort_by(|a, b| a.metric.cmp(&b.metric));
    out
}
