//! Suite runs: as listed, in full with their cases, and what starts or stores one.

use crate::{SuiteOutcome, SuiteStatus, SuiteTrigger, Verdict};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use utoipa::ToSchema;

/// One failure of a case.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SuiteFailure {
    pub scenario: String,
    /// `regression`, `missing metric`, `check`, `trace`, `agreement`, `robustness`, `baseline`, `error`.
    pub kind: String,
    #[serde(default)]
    pub metric: Option<String>,
    #[serde(default)]
    pub measured: Option<f64>,
    #[serde(default)]
    pub baseline: Option<f64>,
    /// The tolerance or bound it broke, as written in the report.
    #[serde(default)]
    pub bound: Option<String>,
    pub message: String,
}

/// One test case of a suite run (open to fields a newer `hssv regress` adds: the answer's
/// view of a case extends it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SuiteCase {
    pub name: String,
    pub scenario: String,
    /// `run`, `robust` or `scenario`.
    pub kind: String,
    pub verdict: Verdict,
    pub time_s: f64,
    /// What it measured: metric → value (the judged statistic for a robustness entry).
    #[serde(default)]
    pub metrics: BTreeMap<String, f64>,
    /// The runs it judged (ids of existing runs).
    #[serde(default)]
    pub run_ids: Vec<crate::RunId>,
    #[serde(default)]
    pub failures: Vec<SuiteFailure>,
}

/// A case as the API shows it (`passed`: its verdict is `pass`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SuiteCaseView {
    #[serde(flatten)]
    pub case: SuiteCase,
    pub passed: bool,
}

/// A suite run as listed, with its failures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SuiteSummary {
    #[schema(minimum = 1)]
    pub id: i64,
    /// The suite folder's name.
    pub name: String,
    pub trigger: SuiteTrigger,
    pub status: SuiteStatus,
    #[schema(format = DateTime)]
    pub scheduled_at: Option<String>,
    #[schema(format = DateTime)]
    pub started_at: String,
    #[schema(format = DateTime)]
    pub finished_at: Option<String>,
    pub total: i64,
    pub failed: i64,
    pub errors: i64,
    /// Why the suite could not run at all.
    pub error: Option<String>,
    pub failures: Vec<SuiteFailure>,
    pub url: String,
    /// `sha256:…` of the scenarios and baseline it was judged with (absent when unknown).
    #[serde(default)]
    pub content_hash: Option<String>,
    /// Whether this run may move controller states: a configured verification suite
    /// (`[promotion] suites`) judged with exactly the content its hash pins. Otherwise it is
    /// evidence only.
    #[serde(default)]
    pub promotes: bool,
    /// Why it does not move controller states, when it does not.
    #[serde(default)]
    pub promotion_note: Option<String>,
}

/// A suite run with its cases and the runs they judged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SuiteDetails {
    #[serde(flatten)]
    pub suite: SuiteSummary,
    pub cases: Vec<SuiteCaseView>,
    pub runs: Vec<i64>,
}

/// `POST /api/v1/suites`: run the configured suite now (`manual`, `{}`, or no body), or
/// store one `hssv regress --server` judged (`cli`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(untagged)]
pub enum SuiteRequest {
    Manual(ManualSuite),
    Cli(JudgedSuite),
}

/// The one trigger of [`ManualSuite`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ManualTrigger {
    Manual,
}

/// The one trigger of [`JudgedSuite`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum CliTrigger {
    Cli,
}

/// Run the configured suite now (no fields but the trigger).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ManualSuite {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trigger: Option<ManualTrigger>,
}

/// A suite judged by `hssv regress --server`, to store.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JudgedSuite {
    pub trigger: CliTrigger,
    /// The suite's name (not blank).
    #[schema(pattern = "\\S")]
    pub name: String,
    /// When it started: RFC 3339 or ms since the epoch (default: now).
    #[schema(
        pattern = "^(-?[0-9]{1,15}|[0-9]{4}-(0[1-9]|1[0-2])-(0[1-9]|[12][0-9]|3[01])([Tt ]([01][0-9]|2[0-3]):[0-5][0-9]:([0-5][0-9]|60)(\\.[0-9]{1,9})?([Zz]|[+-]([01][0-9]|2[0-3]):[0-5][0-9]))?)$"
    )]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub started_at: Option<String>,
    pub status: SuiteOutcome,
    #[serde(default)]
    pub cases: Vec<SuiteCase>,
    /// The controller version the suite flew and verifies (NAME@VERSION, a preset or a hash).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<String>,
    /// `sha256:…` of the scenarios and baseline the suite was judged with
    /// (`regress::content_hash`); only one equal to a configured suite's pinned hash may move
    /// a controller's state.
    #[schema(pattern = "^sha256:[0-9a-f]{64}$")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub content_hash: Option<String>,
    /// The files it was judged with. The server computes the content hash from them itself, and
    /// refuses a `content_hash` that differs or a case whose runs were not flown from its file;
    /// a suite sent without them never moves a controller's state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub files: Option<SuiteFiles>,
}

/// A suite's files as its content hash covers them (`regress::ContentFiles`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SuiteFiles {
    /// Each scenario by its file name (`NAME.rhai`) with its source.
    pub scenarios: BTreeMap<String, String>,
    /// The baseline file's text.
    pub baseline: String,
}

/// `202`: the configured suite started.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SuiteStarted {
    #[schema(minimum = 1)]
    pub id: i64,
    pub status: SuiteStatus,
    pub url: String,
}

/// `201`: a judged suite stored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SuiteStored {
    #[schema(minimum = 1)]
    pub id: i64,
    pub url: String,
    /// Whether it moved controller states (see [`SuiteSummary::promotes`]).
    #[serde(default)]
    pub promotes: bool,
    /// Why it did not, when it did not: it is stored as evidence only.
    #[serde(default)]
    pub promotion_note: Option<String>,
}
