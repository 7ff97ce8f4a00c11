//! Checks of a whole campaign (a sweep or a Monte Carlo), written in the script and judged on
//! the campaign's statistics: a statistic of a metric over the runs against a bound, the
//! fraction of runs that pass with a confidence, or the points compared with each other (a
//! metric's trend along a swept value, a point against a reference point).

use crate::{BoundOp, Comparison, Loc, metric_info};
use serde::{Deserialize, Serialize};
use std::fmt;

/// One campaign check and where the script wrote it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignExpectation {
    pub judge: CampaignJudge,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<Loc>,
}

/// What a campaign check compares.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum CampaignJudge {
    /// `stat` of `metric` over the runs that measured it, against the comparison
    /// (`expect_campaign(metric, stat, op, bound)`).
    Metric { metric: String, stat: CampaignStat, comparison: Comparison },
    /// With `confidence`, at least `fraction` of the runs pass: the one-sided lower Wilson
    /// score bound of the pass fraction is at least `fraction` (`expect_pass_fraction`).
    PassFraction { fraction: f64, confidence: f64 },
    /// `metric` moves in `direction` as the swept value `along` increases, point to point
    /// (`expect_trend(metric, direction, along)`); points with the same value compare as one.
    Trend { metric: String, direction: TrendDirection, along: String },
    /// The metric of `point` (of every point but the reference when `None`) compares by `op`
    /// with the metric of point `reference` (`expect_vs_point(point, metric, op, reference)`).
    VsPoint {
        metric: String,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        point: Option<usize>,
        op: BoundOp,
        reference: usize,
    },
}

/// How a metric moves along a swept value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrendDirection {
    Increasing,
    Decreasing,
    NonIncreasing,
    NonDecreasing,
}

impl TrendDirection {
    /// The names a script may write.
    pub const NAMES: &'static [&'static str] =
        &["increasing", "decreasing", "non_increasing", "non_decreasing"];

    /// From a script's name.
    pub fn parse(name: &str) -> Result<Self, crate::UnknownName> {
        Ok(match name {
            "increasing" => Self::Increasing,
            "decreasing" => Self::Decreasing,
            "non_increasing" => Self::NonIncreasing,
            "non_decreasing" => Self::NonDecreasing,
            _ => {
                return Err(crate::UnknownName { what: "trend", name: name.into(), known: Self::NAMES });
            }
        })
    }

    /// The script's name.
    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// Whether a step from `a` to `b` (the next point along) goes this way.
    pub fn holds(self, a: f64, b: f64) -> bool {
        match self {
            Self::Increasing => b > a,
            Self::Decreasing => b < a,
            Self::NonIncreasing => b <= a,
            Self::NonDecreasing => b >= a,
        }
    }
}

/// A statistic of a metric over the runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CampaignStat {
    /// The worst run: the largest value for an upper bound, the smallest for a lower one.
    Worst,
    Max,
    Min,
    Mean,
    Std,
    P5,
    P50,
    P95,
}

impl CampaignStat {
    /// The names a script may write.
    pub const NAMES: &'static [&'static str] = &["worst", "max", "min", "mean", "std", "p5", "p50", "p95"];

    /// From a script's name.
    pub fn parse(name: &str) -> Result<Self, crate::UnknownName> {
        Ok(match name {
            "worst" => Self::Worst,
            "max" => Self::Max,
            "min" => Self::Min,
            "mean" => Self::Mean,
            "std" => Self::Std,
            "p5" => Self::P5,
            "p50" | "median" => Self::P50,
            "p95" => Self::P95,
            _ => {
                return Err(crate::UnknownName {
                    what: "campaign statistic",
                    name: name.into(),
                    known: Self::NAMES,
                });
            }
        })
    }

    /// The script's name.
    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }
}

impl fmt::Display for CampaignExpectation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.judge {
            CampaignJudge::Metric { metric, stat, comparison } => {
                let unit = metric_info(metric).map_or("", |m| m.unit);
                write!(f, "{} of {metric} {comparison} {unit}", stat.name())
            }
            CampaignJudge::PassFraction { fraction, confidence } => write!(
                f,
                "pass fraction >= {}% with {}% confidence",
                crate::bound_text(100.0 * fraction),
                crate::bound_text(100.0 * confidence)
            ),
            CampaignJudge::Trend { metric, direction, along } => {
                write!(f, "{metric} {} as {along} increases", direction.name().replace('_', "-"))
            }
            CampaignJudge::VsPoint { metric, point, op, reference } => match point {
                Some(p) => write!(f, "{metric} of point #{p} {} that of point #{reference}", op.name()),
                None => write!(f, "{metric} of every point {} that of point #{reference}", op.name()),
            },
        }
    }
}
