//! The agent protocol (`hssv agent`, the `agent` role): register, claim runs with a lease
//! (long poll), heartbeat, the control long-poll that carries operator aborts, chunked
//! recording uploads, live telemetry relayed to viewers, and batched reports. Lists the
//! agents for viewers.

use super::id_of;
use crate::App;
use crate::agents::AgentError;
use crate::agents::protocol::{
    AgentInfo, AgentList, CHUNK_SHA256, ClaimRequest, ClaimResponse, ControlResponse, HeartbeatResponse,
    RegisterRequest, Registered, ReportRequest, ReportResponse, UploadState,
};
use crate::auth::Caller;
use crate::clock::{now_ms, rfc3339};
#[allow(unused_imports)]
use crate::error::Problem;
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::store::NewAgent;
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Extension, Path, Query, State};
use axum::http::{HeaderMap, StatusCode};
use serde::Deserialize;
use std::time::Duration;

/// `?wait_ms=`: the control long-poll's longest wait (default 25 s, at most 30 s).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ControlQuery {
    wait_ms: Option<i64>,
}

/// `?file=NAME.mcap&offset=N` of a recording chunk.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct UploadQuery {
    file: String,
    offset: i64,
}

impl From<AgentError> for ApiError {
    fn from(e: AgentError) -> Self {
        match e {
            AgentError::UnknownAgent(_) => ApiError::not_found(e.to_string()),
            AgentError::NotYours { .. } => ApiError::new(StatusCode::FORBIDDEN, "forbidden", e.to_string()),
            AgentError::NotHeld(_) => ApiError::conflict("not_held", e.to_string()),
            AgentError::Invalid(m) => ApiError::invalid(m),
            AgentError::Offset { .. } => ApiError::conflict("upload_offset", e.to_string()),
            AgentError::Corrupt { .. } => {
                ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "corrupt_chunk", e.to_string())
            }
            AgentError::Store(s) => s.into(),
            AgentError::Io { .. } => ApiError::internal(e.to_string()),
        }
    }
}

/// The two path ids (agent, run).
fn ids(path: Result<Path<(String, String)>, PathRejection>) -> ApiResult<(i64, i64)> {
    let Path((a, r)) = path.map_err(|e| ApiError::invalid(format!("path: {e}")))?;
    let parse = |raw: &str, what: &str| {
        raw.parse::<i64>()
            .ok()
            .filter(|id| *id > 0)
            .ok_or_else(|| ApiError::invalid(format!("{what} id must be a positive integer, got '{raw}'")))
    };
    Ok((parse(&a, "agent")?, parse(&r, "run")?))
}

/// Registers an agent: its simulation slots and, beside a rig, the rig's name and limits
/// (which must agree with the server's `[rig]` when it has one).
#[utoipa::path(post, path = "/api/v1/agents", operation_id = "agents_register", tag = "agents", request_body = RegisterRequest, responses((status = 201, description = "registered", body = Registered), (status = 400, description = "a bad field", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "not an agent or operator token", body = Problem), (status = 409, description = "the rig disagrees with the server's", body = Problem), (status = 422, description = "a body of the right type with wrong values", body = Problem)))]
pub(super) async fn register(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    ApiJson(req): ApiJson<RegisterRequest>,
) -> ApiResult<(StatusCode, Json<Registered>)> {
    let name = req.name.trim();
    if name.is_empty() || req.name.chars().count() > 128 {
        return Err(ApiError::invalid(format!("name must be 1 to 128 characters, got '{}'", req.name)));
    }
    if req.sim_slots > 1024 {
        return Err(ApiError::invalid(format!("sim_slots must be 0 to 1024, got {}", req.sim_slots)));
    }
    if req.sim_slots == 0 && req.rig.is_none() {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
            "an agent needs sim_slots >= 1 or a rig",
        ));
    }
    let c = &app.agents;
    let mut rig_json = None;
    if let Some(rig) = &req.rig {
        if !c.cfg.remote_rig {
            return Err(ApiError::conflict(
                "rig_not_remote",
                format!(
                    "agent '{name}' brings rig '{}', but this server flies rig runs itself; set \
                     [agents] remote_rig = true in the server's config for a rig agent",
                    rig.name
                ),
            ));
        }
        let limits: rig::config::RigLimits = serde_json::from_value(rig.limits.clone())
            .map_err(|e| ApiError::invalid(format!("rig.limits: {e}")))?;
        if let Some(server) = &c.rig {
            let mine = serde_json::to_value(&server.limits).unwrap_or_default();
            let theirs = serde_json::to_value(&limits).unwrap_or_default();
            if mine != theirs {
                let differ: Vec<String> = mine
                    .as_object()
                    .into_iter()
                    .flatten()
                    .filter(|(k, v)| theirs.get(k.as_str()) != Some(*v))
                    .map(|(k, v)| {
                        format!(
                            "{k}: server {v}, agent {}",
                            theirs.get(k.as_str()).unwrap_or(&serde_json::Value::Null)
                        )
                    })
                    .collect();
                return Err(ApiError::conflict(
                    "rig_mismatch",
                    format!(
                        "rig '{}' of agent '{name}' disagrees with the server's [rig] limits: {}",
                        rig.name,
                        differ.join("; ")
                    ),
                ));
            }
        }
        rig_json = Some(theirs_text(&limits));
    }
    let id = app
        .store
        .register_agent(&NewAgent {
            name: name.to_string(),
            token_name: Some(caller.name.clone()),
            sim_slots: i64::from(req.sim_slots),
            rig: req.rig.as_ref().map(|r| r.name.clone()),
            rig_json,
            now: now_ms(),
        })
        .await?;
    let lease_ms = (c.cfg.lease_s * 1e3).round() as i64;
    tracing::info!(agent = id, name, slots = req.sim_slots, rig = ?req.rig.as_ref().map(|r| &r.name), "agent registered");
    Ok((
        StatusCode::CREATED,
        Json(Registered {
            agent_id: id,
            lease_ms,
            heartbeat_ms: (lease_ms / 3).max(50),
            max_attempts: c.cfg.max_attempts,
        }),
    ))
}

fn theirs_text(limits: &rig::config::RigLimits) -> String {
    serde_json::to_string(limits).unwrap_or_default()
}

/// Every registered agent, with the runs each holds.
#[utoipa::path(get, path = "/api/v1/agents", operation_id = "agents_list", tag = "agents", responses((status = 400, description = "a bad parameter", body = Problem), (status = 200, description = "the agents", body = AgentList), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn list(State(app): State<App>) -> ApiResult<Json<AgentList>> {
    let agents = app
        .store
        .agents()
        .await?
        .into_iter()
        .map(|a| AgentInfo {
            id: a.id,
            name: a.name,
            token: a.token_name,
            sim_slots: a.sim_slots,
            rig: a.rig,
            registered_at: rfc3339(a.registered_at),
            last_seen_at: rfc3339(a.last_seen_at),
            holding: a.holding,
        })
        .collect();
    Ok(Json(AgentList { agents }))
}

/// Claims runs with a lease: up to `sim` simulated runs and, with `rig`, one rig run for the
/// agent's rig; waits up to `wait_ms` (capped by the server) for work.
#[utoipa::path(post, path = "/api/v1/agents/{id}/claim", operation_id = "agents_claim", tag = "agents", params(("id" = i64, Path, description = "agent id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), request_body = ClaimRequest, responses((status = 200, description = "the runs (none when the wait ran out)", body = ClaimResponse), (status = 400, description = "a bad field", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "not this token's agent", body = Problem), (status = 404, description = "no such agent", body = Problem), (status = 409, description = "a rig run asked of an agent without a rig", body = Problem), (status = 422, description = "a body of the right type with wrong values", body = Problem)))]
pub(super) async fn claim(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    path: Result<Path<String>, PathRejection>,
    ApiJson(req): ApiJson<ClaimRequest>,
) -> ApiResult<Json<ClaimResponse>> {
    let id = id_of(path, "agent")?;
    let agent = app.agents.own(id, &caller.name).await?;
    if req.sim > crate::agents::CLAIM_MAX {
        return Err(ApiError::invalid(format!(
            "sim must be 0 to {}, got {}",
            crate::agents::CLAIM_MAX,
            req.sim
        )));
    }
    if req.wait_ms > api::agents::CLAIM_WAIT_MAX_MS {
        return Err(ApiError::invalid(format!(
            "wait_ms must be 0 to {}, got {}",
            api::agents::CLAIM_WAIT_MAX_MS,
            req.wait_ms
        )));
    }
    if req.rig && agent.rig.is_none() {
        return Err(ApiError::conflict(
            "no_rig",
            format!("agent {id} registered no rig; it cannot claim a rig run"),
        ));
    }
    let wait =
        Duration::from_millis(req.wait_ms).min(Duration::from_secs_f64(app.agents.cfg.claim_wait_max_s));
    let rig = if req.rig { agent.rig.clone() } else { None };
    Ok(Json(app.agents.claim(&agent, req.sim, rig.as_deref(), wait).await?))
}

/// Renews every lease the agent holds; answers with the runs it holds and aborts for it.
#[utoipa::path(post, path = "/api/v1/agents/{id}/heartbeat", operation_id = "agents_heartbeat", tag = "agents", params(("id" = i64, Path, description = "agent id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), responses((status = 400, description = "a bad parameter", body = Problem), (status = 200, description = "leases renewed", body = HeartbeatResponse), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "not this token's agent", body = Problem), (status = 404, description = "no such agent", body = Problem)))]
pub(super) async fn heartbeat(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    path: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<HeartbeatResponse>> {
    let id = id_of(path, "agent")?;
    app.agents.own(id, &caller.name).await?;
    Ok(Json(app.agents.heartbeat(id).await?))
}

/// The control long-poll: answers as soon as an operator aborts a run the agent holds (or
/// with none after `wait_ms`, at most 30 s).
#[utoipa::path(get, path = "/api/v1/agents/{id}/control", operation_id = "agents_control", tag = "agents", params(("id" = i64, Path, description = "agent id", minimum = 1, maximum = 9_007_199_254_740_991_i64), ("wait_ms" = Option<u64>, Query, description = "longest wait, ms", minimum = 0, maximum = 30000)), responses((status = 400, description = "a bad parameter", body = Problem), (status = 200, description = "runs to stop", body = ControlResponse), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "not this token's agent", body = Problem), (status = 404, description = "no such agent", body = Problem)))]
pub(super) async fn control(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    path: Result<Path<String>, PathRejection>,
    q: Result<Query<ControlQuery>, QueryRejection>,
) -> ApiResult<Json<ControlResponse>> {
    let id = id_of(path, "agent")?;
    let q = super::query(q)?;
    let wait = super::within("wait_ms", q.wait_ms, 0, 30_000)?.unwrap_or(25_000) as u64;
    let wait = Duration::from_millis(wait).min(Duration::from_secs_f64(app.agents.cfg.claim_wait_max_s));
    app.agents.own(id, &caller.name).await?;
    Ok(Json(app.agents.control(id, wait).await))
}

/// Stores a batch of reports; each run must be held by this agent (the others are listed
/// as refused, and the agent drops them).
#[utoipa::path(post, path = "/api/v1/agents/{id}/report", operation_id = "agents_report", tag = "agents", params(("id" = i64, Path, description = "agent id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), request_body = ReportRequest, responses((status = 200, description = "which reports were stored", body = ReportResponse), (status = 400, description = "a bad field", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "not this token's agent", body = Problem), (status = 404, description = "no such agent", body = Problem), (status = 422, description = "a body of the right type with wrong values", body = Problem)))]
pub(super) async fn report(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    path: Result<Path<String>, PathRejection>,
    ApiJson(req): ApiJson<ReportRequest>,
) -> ApiResult<Json<ReportResponse>> {
    let id = id_of(path, "agent")?;
    app.agents.own(id, &caller.name).await?;
    // The body's own bounds first, whichever runs it names.
    for (i, r) in req.reports.iter().enumerate() {
        if let Some(c) = &r.conditions
            && c.samples.len() > api::CONDITIONS_SAMPLES_MAX
        {
            return Err(ApiError::invalid(format!(
                "reports[{i}].conditions.samples holds {} readings; at most {}",
                c.samples.len(),
                api::CONDITIONS_SAMPLES_MAX
            )));
        }
    }
    Ok(Json(app.agents.report(id, req.reports).await?))
}

/// How much of the run's recording the server has (an upload resumes there).
#[utoipa::path(get, path = "/api/v1/agents/{id}/runs/{run}/recording", operation_id = "agents_upload_state", tag = "agents", params(("id" = i64, Path, description = "agent id", minimum = 1, maximum = 9_007_199_254_740_991_i64), ("run" = i64, Path, description = "run id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), responses((status = 400, description = "a bad parameter", body = Problem), (status = 200, description = "bytes received", body = UploadState), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "not this token's agent", body = Problem), (status = 404, description = "no such agent", body = Problem), (status = 409, description = "the run is not held by this agent", body = Problem)))]
pub(super) async fn upload_state(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    path: Result<Path<(String, String)>, PathRejection>,
) -> ApiResult<Json<UploadState>> {
    let (id, run) = ids(path)?;
    app.agents.own(id, &caller.name).await?;
    Ok(Json(app.agents.upload_state(id, run).await?))
}

/// Appends one chunk of the run's recording at `offset` (`file` names it); the header
/// `x-hssv-sha256` carries the chunk's SHA-256 and a chunk that does not match is refused.
#[utoipa::path(put, path = "/api/v1/agents/{id}/runs/{run}/recording", operation_id = "agents_upload_chunk", tag = "agents", params(("id" = i64, Path, description = "agent id", minimum = 1, maximum = 9_007_199_254_740_991_i64), ("run" = i64, Path, description = "run id", minimum = 1, maximum = 9_007_199_254_740_991_i64), ("file" = String, Query, description = "NAME.mcap", max_length = 200, pattern = "^[A-Za-z0-9_+=-][A-Za-z0-9_.+=-]*\\.mcap$"), ("offset" = u64, Query, description = "where the chunk starts", maximum = 9_007_199_254_740_991_i64), ("x-hssv-sha256" = String, Header, description = "the chunk's SHA-256, hex", pattern = "^[0-9a-fA-F]{64}$")), request_body(description = "the chunk's bytes", content = api::BinaryFile, content_type = "application/octet-stream"), responses((status = 200, description = "bytes received", body = UploadState), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "not this token's agent", body = Problem), (status = 404, description = "no such agent", body = Problem), (status = 409, description = "not held, or the wrong offset", body = Problem), (status = 422, description = "the chunk's checksum differs", body = Problem)))]
pub(super) async fn upload_chunk(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    path: Result<Path<(String, String)>, PathRejection>,
    q: Result<Query<UploadQuery>, QueryRejection>,
    headers: HeaderMap,
    body: Bytes,
) -> ApiResult<Json<UploadState>> {
    let (id, run) = ids(path)?;
    let UploadQuery { file, offset } = super::query(q)?;
    if offset < 0 {
        return Err(ApiError::invalid(format!("offset must be >= 0, got {offset}")));
    }
    let sha = headers
        .get(CHUNK_SHA256)
        .and_then(|v| v.to_str().ok())
        .ok_or_else(|| {
            ApiError::invalid(format!("header {CHUNK_SHA256} (the chunk's SHA-256, hex) is required"))
        })?
        .to_string();
    app.agents.own(id, &caller.name).await?;
    Ok(Json(app.agents.upload_chunk(id, run, &file, offset as u64, &sha, &body).await?))
}

/// Live telemetry of a run the agent holds, as JSON lines of frames; relayed to the run's
/// viewers on `/api/v1/live` like a local run's.
#[utoipa::path(post, path = "/api/v1/agents/{id}/runs/{run}/telemetry", operation_id = "agents_telemetry", tag = "agents", params(("id" = i64, Path, description = "agent id", minimum = 1, maximum = 9_007_199_254_740_991_i64), ("run" = i64, Path, description = "run id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), request_body(description = "frames of the run, one JSON object a line", content = api::BinaryFile, content_type = "application/x-ndjson"), responses((status = 204, description = "relayed"), (status = 400, description = "a bad frame", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "not this token's agent", body = Problem), (status = 404, description = "no such agent", body = Problem), (status = 409, description = "the run is not held by this agent", body = Problem), (status = 422, description = "a body of the right type with wrong values", body = Problem)))]
pub(super) async fn telemetry(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    path: Result<Path<(String, String)>, PathRejection>,
    body: Bytes,
) -> ApiResult<StatusCode> {
    let (id, run) = ids(path)?;
    app.agents.own(id, &caller.name).await?;
    app.agents.relay(id, run, &body).await?;
    Ok(StatusCode::NO_CONTENT)
}
