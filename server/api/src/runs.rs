//! Runs: what a submission sends and gets back, a run as listed and in full, cancelling,
//! the series of a recording, campaigns (sweeps).

use crate::{Backend, ErrorClass, Order, RunStatus, Verdict};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use utoipa::{IntoParams, ToSchema};

/// `POST /api/v1/runs`: a stored scenario or an inline source (exactly one), and how to run it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(untagged)]
pub enum RunRequest {
    Stored(StoredRunRequest),
    Inline(InlineRunRequest),
}

/// Run a stored scenario (its newest version unless `version` is given).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StoredRunRequest {
    #[schema(minimum = 1, maximum = 9_007_199_254_740_991_i64)]
    #[serde(deserialize_with = "crate::int::de")]
    pub scenario_id: i64,
    #[schema(minimum = 1, maximum = 9_007_199_254_740_991_i64)]
    #[serde(default, deserialize_with = "crate::int::de_opt", skip_serializing_if = "Option::is_none")]
    pub version: Option<i64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backend: Option<Backend>,
    /// Overrides by dotted name, plus `seed` and `tunnel_speed`.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub overrides: BTreeMap<String, Value>,
    /// Higher runs first; FIFO within a priority.
    #[schema(minimum = -1000, maximum = 1000)]
    #[serde(default, deserialize_with = "crate::int::de")]
    pub priority: i64,
    /// Publish live telemetry at wall-clock pace (a simulated run watched as if on the rig).
    #[serde(default)]
    pub realtime: bool,
    /// Which runs keep their MCAP recording: `all`, `failures` (verdict not pass) or `none`;
    /// default: the script's `record(...)`, else all, or for a sweep of more than 100 points
    /// its failures and its first point. Metrics, checks and verdicts are stored for every run.
    #[schema(pattern = "^(all|failures|none)$")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record: Option<String>,
    /// An operator's reason to fly a rig run whose controller is not approved; stored with
    /// the run and shown as a warning event.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_override_reason: Option<String>,
}

/// Run an inline source, stored as a version of scenario `name` (default `inline`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct InlineRunRequest {
    /// The Rhai script.
    pub source: String,
    #[schema(pattern = "^[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}$")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backend: Option<Backend>,
    /// Overrides by dotted name, plus `seed` and `tunnel_speed`.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub overrides: BTreeMap<String, Value>,
    #[schema(minimum = -1000, maximum = 1000)]
    #[serde(default, deserialize_with = "crate::int::de")]
    pub priority: i64,
    #[serde(default)]
    pub realtime: bool,
    /// An already compiled plan to run instead of compiling `source` (which is stored for
    /// provenance): how the suites submit each case exactly as they expanded it. The server
    /// compiles `source` too and refuses (422 `invalid_plan`) a plan that is not one of its runs.
    #[schema(value_type = Option<Object>)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan: Option<Value>,
    /// Which runs keep their MCAP recording: `all`, `failures` (verdict not pass) or `none`;
    /// default: the script's `record(...)`, else all, or for a sweep of more than 100 points
    /// its failures and its first point. Metrics, checks and verdicts are stored for every run.
    #[schema(pattern = "^(all|failures|none)$")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record: Option<String>,
    /// An operator's reason to fly a rig run whose controller is not approved; stored with
    /// the run and shown as a warning event.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_override_reason: Option<String>,
}

/// A short description of a checked plan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PlanBrief {
    pub name: String,
    pub description: Option<String>,
    /// Runs the plan makes (one per sweep point).
    #[schema(minimum = 1)]
    pub run_count: i64,
    pub duration_s: f64,
    pub backend: Backend,
    pub vehicle: String,
    pub controller: String,
    /// The script's `log` lines.
    pub log: Vec<String>,
}

/// A scenario version a run or submission belongs to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ScenarioVersionRef {
    #[schema(minimum = 1)]
    pub id: i64,
    pub name: String,
    #[schema(minimum = 1)]
    pub version: i64,
    /// Present on a submission's answer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub content_hash: Option<String>,
}

/// A link to a campaign.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CampaignRef {
    #[schema(minimum = 1)]
    pub id: i64,
    pub url: String,
}

/// A run a submission queued.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct QueuedRunRef {
    #[schema(minimum = 1)]
    pub id: i64,
    /// The sweep point's index (`null` without a sweep).
    pub index: Option<i64>,
    /// The sweep point's values.
    pub params: BTreeMap<String, Value>,
    pub status: RunStatus,
    pub url: String,
}

/// `201` of `POST /api/v1/runs`: the scenario version, the campaign of a sweep, the plan and the runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Submitted {
    pub scenario: ScenarioVersionRef,
    pub campaign: Option<CampaignRef>,
    pub plan: PlanBrief,
    pub runs: Vec<QueuedRunRef>,
}

/// The filters and page of `GET /api/v1/runs`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct RunListQuery {
    pub status: Option<RunStatus>,
    pub verdict: Option<Verdict>,
    /// Scenario id.
    #[param(minimum = 1, maximum = 9_007_199_254_740_991_i64)]
    pub scenario: Option<i64>,
    /// Campaign id.
    #[param(minimum = 1, maximum = 9_007_199_254_740_991_i64)]
    pub campaign: Option<i64>,
    pub backend: Option<Backend>,
    /// From this time on: RFC 3339 or ms since the epoch.
    #[param(
        pattern = "^(-?[0-9]{1,15}|[0-9]{4}-(0[1-9]|1[0-2])-(0[1-9]|[12][0-9]|3[01])([Tt ]([01][0-9]|2[0-3]):[0-5][0-9]:([0-5][0-9]|60)(\\.[0-9]{1,9})?([Zz]|[+-]([01][0-9]|2[0-3]):[0-5][0-9]))?)$"
    )]
    pub since: Option<String>,
    /// Up to this time: RFC 3339 or ms since the epoch.
    #[param(
        pattern = "^(-?[0-9]{1,15}|[0-9]{4}-(0[1-9]|1[0-2])-(0[1-9]|[12][0-9]|3[01])([Tt ]([01][0-9]|2[0-3]):[0-5][0-9]:([0-5][0-9]|60)(\\.[0-9]{1,9})?([Zz]|[+-]([01][0-9]|2[0-3]):[0-5][0-9]))?)$"
    )]
    pub until: Option<String>,
    /// `desc` (newest first, the default) or `asc`.
    pub order: Option<Order>,
    #[param(minimum = 1, maximum = 1000)]
    pub limit: Option<i64>,
    #[param(minimum = 0, maximum = 9_007_199_254_740_991_i64)]
    pub offset: Option<i64>,
}

/// A run as listed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RunSummary {
    #[schema(minimum = 1)]
    pub id: i64,
    pub scenario: ScenarioVersionRef,
    pub campaign_id: Option<i64>,
    pub sweep_index: Option<i64>,
    /// The sweep point's values.
    pub params: Value,
    /// The submission's overrides.
    pub overrides: Value,
    pub backend: Backend,
    pub priority: i64,
    pub realtime: bool,
    pub status: RunStatus,
    pub verdict: Option<Verdict>,
    pub error: Option<String>,
    /// Whose fault `error` is, when there is one.
    #[serde(default)]
    pub error_class: Option<ErrorClass>,
    /// Why an aborted run stopped.
    pub abort_reason: Option<String>,
    /// Who asked to cancel or abort it (a token's name), when someone did.
    #[serde(default)]
    pub cancelled_by: Option<String>,
    /// The reason they gave.
    #[serde(default)]
    pub cancel_reason: Option<String>,
    pub vehicle: String,
    pub controller: String,
    pub controller_hash: Option<String>,
    pub seed: Option<i64>,
    #[schema(format = DateTime)]
    pub submitted_at: String,
    #[schema(format = DateTime)]
    pub started_at: Option<String>,
    #[schema(format = DateTime)]
    pub finished_at: Option<String>,
    /// Who queued it (a token's name; `local` without auth).
    pub owner: Option<String>,
    pub url: String,
}

/// One evaluated check of a run: what the API serves, an agent reports and the store keeps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RunCheck {
    pub name: String,
    /// `metric`, `assertion`, `envelope` (built in, docs/verdicts.md), `report` (a value recorded
    /// with no bound: verdict `not_set`) or `run`.
    pub kind: String,
    pub verdict: Verdict,
    pub measured: Option<f64>,
    pub bound: String,
    pub first_failure_s: Option<f64>,
    /// Where the script wrote it: `line:column`, or `module:line:column` in a library module.
    pub at: Option<String>,
    pub message: String,
    /// The bound as numbers (absent for a report, or a check stored before bounds were kept).
    #[serde(default)]
    pub limit: Option<CheckLimit>,
    /// How far `measured` is inside the bound, in its unit (negative: outside).
    #[serde(default)]
    pub margin: Option<f64>,
    /// The pitch step a per-step check is about: the failing one, else the worst.
    #[serde(default)]
    pub step: Option<CheckStep>,
    /// Where the bound came from (absent for a report, a check with no bound of the script's or
    /// the envelope's, or one stored before this was kept).
    #[serde(default)]
    pub bound_from: Option<crate::BoundFrom>,
}

/// A check's bound as numbers: `{"op": "<", "value": 25, "unit": "%"}`; a `near` bound has
/// its tolerance too (in `tolerance_unit`: the value's unit, or `%` of the value).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CheckLimit {
    /// `<`, `<=`, `>`, `>=`, `abs<`, `abs<=` or `near`.
    pub op: String,
    pub value: f64,
    pub unit: String,
    #[serde(default)]
    pub tolerance: Option<f64>,
    #[serde(default)]
    pub tolerance_unit: Option<String>,
}

/// A pitch step by its 0-based index and the time of its jump, s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CheckStep {
    #[serde(deserialize_with = "crate::int::de_u32")]
    #[schema(minimum = 0, maximum = 4_294_967_295_i64)]
    pub index: u32,
    pub t_s: f64,
}

/// Something that happened to a run (`kind` `status` or `loop`; `t_s` is run time).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RunEvent {
    #[schema(format = DateTime)]
    pub at: String,
    pub t_s: Option<f64>,
    pub kind: String,
    /// `info`, `warning` (a fault the run survived) or `error` (a safety trip).
    pub level: String,
    pub message: String,
}

/// The recording a run left.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RunArtifact {
    pub kind: String,
    pub file: Option<String>,
    pub bytes: i64,
    /// `false` for the partial recording of an interrupted run.
    pub complete: bool,
    pub url: String,
    pub csv_url: String,
}

/// A run with its plan, metrics, per-step metrics, checks, events and recording.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RunDetails {
    #[serde(flatten)]
    pub run: RunSummary,
    /// Metric name → value (`null` when not computed).
    pub metrics: BTreeMap<String, Option<f64>>,
    /// Per-step metrics, as the runner stores them.
    pub steps: Value,
    pub checks: Vec<RunCheck>,
    pub events: Vec<RunEvent>,
    pub artifact: Option<RunArtifact>,
    /// The run's compiled plan.
    pub plan: Value,
    /// Every setting that made this run, each with where it came from (the sweep point,
    /// the submission's overrides, or the script itself), sorted by name.
    #[serde(default)]
    pub settings: Vec<RunSetting>,
    /// The crew's notes written while the run was running, oldest first (docs/operations.md,
    /// "Tunnel sessions").
    #[serde(default)]
    pub notes: Vec<crate::Note>,
    /// What the run's loop-timing metrics (`loop_*`) are read against: the loop's period and
    /// this server's rig limits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loop_limits: Option<crate::LoopLimits>,
    /// The tunnel conditions the run started on, which its predictions used (a rig run with
    /// a conditions source).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conditions: Option<crate::RunConditions>,
}

/// One setting of a run: a dotted override (`controller.outer_kp`), a script parameter,
/// `seed` or `tunnel_speed`, with its value and its origin; a value measured in the tunnel
/// (`vehicle.speed`, `vehicle.sigma`: docs/model.md §14) beside the vehicle file's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RunSetting {
    pub name: String,
    pub value: Value,
    pub source: SettingSource,
    /// The vehicle file's value the measured one replaced (source `measured` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file_value: Option<Value>,
}

/// Where a run's setting came from; a later source wins over an earlier one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SettingSource {
    /// The script: `set(...)`, `seed(...)`, `tunnel_speed(...)` or a `param(...)` default.
    Script,
    /// The submission's `overrides`.
    Override,
    /// The sweep point this run is.
    Sweep,
    /// The tunnel's conditions measured at the run's start, which its predictions used.
    Measured,
}

/// Longest reason a cancel request may give, characters.
pub const CANCEL_REASON_MAX: usize = 500;

/// `POST /api/v1/runs/{id}/cancel`'s optional body: why (stored with the run's events and
/// shown in the dashboard's banner). An empty body is the same as `{}`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CancelRequest {
    /// One line of text (no control characters), at most 500 characters.
    #[schema(max_length = 500, pattern = "^[^\\u0000-\\u001f\\u007f-\\u009f]*$")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// `POST /api/v1/runs/{id}/cancel`: `cancelled` (it was queued), or `running` and stopping.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CancelResult {
    #[schema(minimum = 1)]
    pub id: i64,
    pub status: RunStatus,
    /// The run was running and has been told to stop.
    #[serde(default)]
    pub stopping: bool,
}

/// `GET /api/v1/runs/{id}/csv`: which channels.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct CsvQuery {
    /// Topics or `topic.field`, comma-separated, e.g. `/state.theta_deg,/surfaces`.
    pub channels: Option<String>,
}

/// `GET /api/v1/runs/{id}/series`: the rate to decimate to.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct SeriesQuery {
    /// Hz, default 50.
    #[param(exclusive_minimum = 0, maximum = 1000)]
    pub rate_hz: Option<f64>,
}

/// An event of a recording, at run time `t_s`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SeriesEvent {
    pub t_s: f64,
    pub message: Value,
}

/// A run's samples and its nonlinear prediction as columns (`t_s` and every numeric field;
/// flags as 0/1; `null` where not finite), decimated to `rate_hz`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Series {
    #[schema(minimum = 1)]
    pub run: i64,
    pub rate_hz: f64,
    pub complete: bool,
    pub sample: BTreeMap<String, Vec<Option<f64>>>,
    pub prediction: BTreeMap<String, Vec<Option<f64>>>,
    pub events: Vec<SeriesEvent>,
}

/// A sweep: its runs counted by status and verdict.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Campaign {
    #[schema(minimum = 1)]
    pub id: i64,
    pub name: String,
    pub scenario: CampaignScenario,
    /// The sweep's axes (`[{name, values}]`).
    pub axes: Value,
    pub run_count: i64,
    /// Runs that have ended.
    pub finished: i64,
    pub by_status: BTreeMap<String, i64>,
    pub by_verdict: BTreeMap<String, i64>,
    /// Once every run has ended: the worst run's verdict or, when the script has campaign
    /// checks, theirs (a run that could not complete still counts).
    pub verdict: Option<Verdict>,
    /// Its statistics and campaign checks are stored (just after its last run ended): the
    /// verdict is final.
    #[serde(default)]
    pub judged: bool,
    #[schema(format = DateTime)]
    pub created_at: String,
    pub runs_url: String,
}

/// The scenario version a campaign sweeps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CampaignScenario {
    pub id: i64,
    pub version: i64,
}

/// `GET /api/v1/live`: what to subscribe to on connect (more by message later).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct LiveQuery {
    /// Subscribe to status changes.
    pub status: Option<bool>,
    /// Subscribe to this run's telemetry.
    #[param(minimum = 1, maximum = 9_007_199_254_740_991_i64)]
    pub run: Option<i64>,
    /// Telemetry rate, Hz (with `run`).
    #[param(exclusive_minimum = 0, maximum = 1000)]
    pub rate_hz: Option<f64>,
    /// The API token (browsers cannot send headers on a WebSocket).
    pub token: Option<String>,
}

/// The query of the Foxglove WebSocket upgrade: only the token.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct FoxgloveQuery {
    /// The API token (browsers and the Foxglove app cannot send headers on a WebSocket).
    pub token: Option<String>,
}

/// `GET /api/v1/trends`: a scenario by name, and the metric to follow.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct TrendsQuery {
    /// The scenario's name.
    pub scenario: String,
    /// A metric name (without it: only the list of metrics).
    pub metric: Option<String>,
}

/// One finished run's value of the metric.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TrendPoint {
    #[schema(format = DateTime)]
    pub t: String,
    pub run_id: i64,
    pub value: Option<f64>,
    pub verdict: Option<Verdict>,
    /// The run's own checks on this metric over the whole run (`expect(metric, op, value)`).
    #[serde(default)]
    pub bounds: Vec<TrendBound>,
}

/// A check's limit on a metric: `op` is `<`, `<=`, `>` or `>=`; `value` in the metric's unit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TrendBound {
    pub op: String,
    pub value: f64,
}

/// The nightly suite's baseline of a metric for a scenario (its first point), with the band
/// its tolerance allows: `low = value - allowed`, `high = value + allowed`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TrendBaseline {
    pub value: f64,
    pub allowed: f64,
    pub low: f64,
    pub high: f64,
    /// The tolerance as the suite's report writes it, e.g. `±max(3, 15%) = ±3`.
    pub tolerance: String,
}

/// One metric of a scenario across its finished runs, oldest first, and the metric names its runs recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Trends {
    pub scenario: String,
    pub metric: Option<String>,
    pub metrics: Vec<String>,
    pub points: Vec<TrendPoint>,
    /// The configured nightly suite's baseline of this metric for this scenario, when the
    /// server has a suite (`[schedule]`) whose baseline holds one.
    #[serde(default)]
    pub baseline: Option<TrendBaseline>,
}
