//! A check and its verdict: what every judge of a run (the script's expectations and
//! assertions, the built-in envelope, a campaign, a server re-judging an agent) produces.

use crate::metrics::StepMetrics;
use plan::{Limit, Loc};
use serde::{Deserialize, Serialize};

/// Severities, lowest to highest: a check can only raise a run's verdict.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    #[default]
    NotSet,
    Pass,
    Inconclusive,
    Fail,
    Aborted,
    Error,
}

impl Verdict {
    /// The stored name (`pass`, `fail`, …).
    pub fn name(self) -> &'static str {
        match self {
            Self::NotSet => "not_set",
            Self::Pass => "pass",
            Self::Inconclusive => "inconclusive",
            Self::Fail => "fail",
            Self::Aborted => "aborted",
            Self::Error => "error",
        }
    }
}

/// One evaluated expectation or assertion.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// What was asked, as the engineer would read it.
    pub name: String,
    /// `metric`, `assertion`, `envelope` (built in, docs/verdicts.md), `report` (a value recorded
    /// with no bound), `campaign` or `run`.
    pub kind: String,
    pub verdict: Verdict,
    /// The measured value (metric unit; assertion signals in degrees or deg/s); absent when not measured.
    pub measured: Option<f64>,
    /// The bound as text, in the same unit as `measured`.
    pub bound: String,
    /// The bound as numbers (absent for a report).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limit: Option<Limit>,
    /// How far `measured` is inside the bound (negative: outside), in its unit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub margin: Option<f64>,
    /// When an assertion first failed, s from run start.
    pub first_failure_s: Option<f64>,
    /// The pitch step a per-step check is about: the failing one, else the worst.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<StepRef>,
    /// A settling check: whether every step in its scope settled (false: "not settled").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settled: Option<bool>,
    /// Where in the script it was written, when known (read also from its `line:column` text).
    #[serde(default, deserialize_with = "plan::deserialize_loc_opt")]
    pub at: Option<Loc>,
    /// Where the bound came from: the script, or an envelope default's vehicle file, rig
    /// limits or built-in value (docs/verdicts.md); absent for a check with no bound of either.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bound_from: Option<plan::EnvelopeSource>,
    pub message: String,
}

/// A pitch step by its 0-based index and the time of its jump.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRef {
    pub index: usize,
    pub t_s: f64,
}

impl StepRef {
    pub(crate) fn of(s: &StepMetrics) -> Self {
        Self { index: s.index, t_s: s.t0 }
    }
}

impl std::fmt::Display for StepRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "step #{} at {:.3} s", self.index, self.t_s)
    }
}
