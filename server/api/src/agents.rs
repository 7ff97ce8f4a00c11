//! The agent protocol's messages (JSON over HTTP, under `/api/v1/agents`), shared by the
//! coordinator and `hssv agent`. Integer fields take integral floats too (see [`crate::int`]).

use crate::{ErrorClass, RunStatus, Verdict};
use serde::{Deserialize, Serialize};

/// `POST /api/v1/agents`: who the agent is and what it can fly.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RegisterRequest {
    /// A name for people (host name by default).
    #[schema(min_length = 1, max_length = 128, pattern = "\\S")]
    pub name: String,
    /// Simulated runs it flies at once.
    #[serde(deserialize_with = "crate::int::de_u32")]
    #[schema(minimum = 0, maximum = 1024)]
    pub sim_slots: u32,
    /// The rig it flies, if it sits beside one.
    #[serde(default)]
    pub rig: Option<RigCapability>,
}

/// A rig an agent flies: its name and its limits (the `[limits]` of its rig config).
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RigCapability {
    pub name: String,
    /// `RigLimits` as JSON (deflections, rates, loads).
    #[schema(value_type = Object)]
    pub limits: serde_json::Value,
}

/// The answer to a registration: the agent's id and the lease rules.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Registered {
    pub agent_id: i64,
    /// A lease not renewed for this long is lost, ms.
    pub lease_ms: i64,
    /// How often to send a heartbeat, ms (a third of the lease).
    pub heartbeat_ms: i64,
    /// Attempts a simulated run gets.
    pub max_attempts: i64,
}

/// `POST /api/v1/agents/{id}/claim`: how many runs the agent can take now.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ClaimRequest {
    /// Simulated runs it takes (free slots times its batch).
    #[serde(deserialize_with = "crate::int::de_u32")]
    #[schema(maximum = 1000)]
    pub sim: u32,
    /// Its rig is free for one rig run.
    #[serde(default)]
    pub rig: bool,
    /// Wait up to this long for work before answering with none, ms (the long poll).
    #[serde(default, deserialize_with = "crate::int::de_u64")]
    #[schema(maximum = 300_000)]
    pub wait_ms: u64,
}

/// The longest wait a claim may ask for, ms (the server waits at most `[agents]
/// claim_wait_max_s`, which is at most this).
pub const CLAIM_WAIT_MAX_MS: u64 = 300_000;

/// A run handed to an agent.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ClaimedRun {
    pub id: i64,
    pub backend: String,
    pub realtime: bool,
    /// The compiled plan (its JSON text, as stored).
    pub plan_json: String,
    pub scenario: String,
    pub scenario_hash: String,
    pub campaign_id: Option<i64>,
    /// 1 for the first attempt.
    pub attempt: i64,
    /// The tunnel conditions a rig run of a session needs before it flies (the session's
    /// preconditions, docs/sessions.md); absent: any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preconditions: Option<crate::Preconditions>,
}

/// The runs a claim got (none when the wait ran out) and until when they are leased.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ClaimResponse {
    pub runs: Vec<ClaimedRun>,
    /// Leases end then unless a heartbeat renews them, ms since the epoch.
    pub lease_expires_ms: i64,
}

/// The answer to a heartbeat: the runs the agent still holds (their leases renewed) and the
/// ones an operator asked to stop.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct HeartbeatResponse {
    pub held: Vec<i64>,
    pub aborts: Vec<i64>,
    pub lease_expires_ms: i64,
}

/// `GET /api/v1/agents/{id}/control`: runs to stop now (answers as soon as there is one).
#[derive(Clone, Debug, Default, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ControlResponse {
    pub aborts: Vec<i64>,
}

/// One metric of a run.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MetricReport {
    pub name: String,
    /// None for a value that is not finite.
    pub value: Option<f64>,
}

/// One evaluated check of a run as an agent reports it: the API's own check (the server takes
/// a plan's bound and its source from the plan and its own envelope).
pub type CheckReport = crate::RunCheck;

/// Something that happened during a run.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct EventReport {
    /// Wall clock, ms since the epoch.
    #[serde(deserialize_with = "crate::int::de")]
    pub at: i64,
    /// Run time, s (loop markers).
    pub t_s: Option<f64>,
    pub kind: String,
    pub message: String,
    pub level: String,
}

/// The recording the agent uploaded (in chunks) before reporting.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RecordingReport {
    /// File name (`NAME.mcap`).
    pub file: String,
    #[serde(deserialize_with = "crate::int::de_u64")]
    pub bytes: u64,
    /// SHA-256 of the whole file, hex.
    pub sha256: String,
}

/// How one run ended.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RunReport {
    #[serde(deserialize_with = "crate::int::de")]
    pub id: i64,
    /// `done`, `cancelled`, `aborted` or `interrupted`.
    pub status: RunStatus,
    /// The run's verdict as the agent judged it; the server judges it again from the checks
    /// and the plan and stores the worse of the two.
    pub verdict: Option<Verdict>,
    pub error: Option<String>,
    /// Whose fault `error` is (a rig the agent cannot reach is the environment's).
    #[serde(default)]
    pub error_class: Option<ErrorClass>,
    pub vehicle: Option<String>,
    pub controller: Option<String>,
    pub controller_hash: Option<String>,
    #[serde(default, deserialize_with = "crate::int::de_opt")]
    pub seed: Option<i64>,
    pub steps_json: Option<String>,
    pub metrics: Vec<MetricReport>,
    pub checks: Vec<crate::RunCheck>,
    pub events: Vec<EventReport>,
    pub recording: Option<RecordingReport>,
    /// The tunnel's conditions the run was flown and predicted at (a rig run with a
    /// conditions source).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conditions: Option<crate::MeasuredConditions>,
    /// When it ended, ms since the epoch.
    #[serde(deserialize_with = "crate::int::de")]
    pub finished_at: i64,
}

/// `POST /api/v1/agents/{id}/report`: runs that ended (a batch).
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ReportRequest {
    pub reports: Vec<RunReport>,
}

/// A report the coordinator did not take, and why (the agent drops the run).
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Refused {
    pub id: i64,
    pub reason: String,
}

/// Which reports were stored.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ReportResponse {
    pub accepted: Vec<i64>,
    pub refused: Vec<Refused>,
}

/// How much of a run's recording the server has (an upload resumes there).
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct UploadState {
    pub file: Option<String>,
    pub bytes: u64,
}

/// An agent as listed (`GET /api/v1/agents`).
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct AgentInfo {
    pub id: i64,
    pub name: String,
    pub token: Option<String>,
    pub sim_slots: i64,
    pub rig: Option<String>,
    pub registered_at: String,
    pub last_seen_at: String,
    /// Runs it holds now.
    pub holding: i64,
}

/// Every registered agent.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct AgentList {
    pub agents: Vec<AgentInfo>,
}

/// The header carrying a recording chunk's SHA-256 (hex).
pub const CHUNK_SHA256: &str = "x-hssv-sha256";
