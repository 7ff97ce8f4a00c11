//! Runs: submit (`POST /api/v1/runs`), list with filters and pages, get one with its
//! metrics, checks and events, cancel, download the MCAP recording, and export chosen
//! channels of it as CSV.

use super::{id_of, page, query, time, views, within};
use crate::App;
use crate::auth::Caller;
use crate::error::{ApiError, ApiJson, ApiResult, Problem};
use crate::queue::Cancelled;
use crate::store::{ArtifactRow, RunFilter, RunRow};
use crate::submission::submit_as;
use api::{
    CancelRequest, CancelResult, CsvQuery, Order, RunDetails, RunListQuery, RunPage, RunRequest, RunStatus,
    Submitted,
};
use axum::Json;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Extension, Path, Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::Value;
use std::collections::BTreeMap;
use std::fmt::Write;

async fn find_run(app: &App, id: i64) -> ApiResult<RunRow> {
    app.store.run(id).await?.ok_or_else(|| ApiError::not_found(format!("run {id} does not exist")))
}

/// Queues a scenario (stored or inline); 201 with the created runs (one per sweep point).
#[utoipa::path(post, path = "/api/v1/runs", operation_id = "runs_submit", tag = "runs", request_body = RunRequest, responses((status = 201, description = "queued: the runs (one per sweep point)", body = Submitted), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low (a rig run needs operator)", body = Problem), (status = 404, description = "no such resource", body = Problem), (status = 413, description = "the body or script is too large", body = Problem), (status = 422, description = "the body or script is wrong", body = Problem), (status = 429, description = "a per-token limit was reached", body = Problem), (status = 503, description = "the server is stopping", body = Problem)))]
pub(super) async fn submit(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    ApiJson(req): ApiJson<Value>,
) -> ApiResult<(StatusCode, Json<Submitted>)> {
    let req = crate::submission::run_request(req)?;
    Ok((StatusCode::CREATED, Json(submit_as(&app, req, &caller).await?)))
}

/// Filters: `status`, `verdict`, `scenario`, `campaign`, `backend`, `since`, `until` (RFC 3339 or ms),
/// `order` (`desc`, newest first, or `asc`); pages: `limit`, `offset`.
#[utoipa::path(get, path = "/api/v1/runs", operation_id = "runs_list", tag = "runs", params(RunListQuery), responses((status = 200, description = "a page of runs", body = RunPage), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn list(
    State(app): State<App>,
    q: Result<Query<RunListQuery>, QueryRejection>,
) -> ApiResult<Json<RunPage>> {
    let (filter, page) = list_query(q)?;
    let (rows, total) = app.store.list_runs(&filter, page).await?;
    Ok(Json(RunPage::new(rows.iter().map(views::run).collect(), total, page.limit, page.offset)))
}

/// The runs list's query string: filters and page, each checked (400 naming the parameter).
pub(super) fn list_query(
    q: Result<Query<RunListQuery>, QueryRejection>,
) -> ApiResult<(RunFilter, crate::store::Page)> {
    let q = query(q)?;
    let filter = RunFilter {
        status: q.status,
        verdict: q.verdict.map(|v| v.as_str().to_string()),
        scenario_id: within("scenario", q.scenario, 1, api::ID_MAX)?,
        campaign_id: within("campaign", q.campaign, 1, api::ID_MAX)?,
        backend: q.backend.map(|b| b.as_str().to_string()),
        since: time("since", q.since.as_deref())?,
        until: time("until", q.until.as_deref())?,
        ascending: q.order == Some(Order::Asc),
    };
    let page = page(q.limit, q.offset)?;
    Ok((filter, page))
}

/// One run with its plan, metrics, per-step metrics, checks, events and recording.
#[utoipa::path(get, path = "/api/v1/runs/{id}", operation_id = "runs_get", tag = "runs", params(("id" = i64, Path, description = "run id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), responses((status = 200, description = "the run with plan, metrics, checks, events", body = RunDetails), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn get(
    State(app): State<App>,
    path: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<RunDetails>> {
    let id = id_of(path, "run")?;
    Ok(Json(details(&app, id).await?))
}

async fn details(app: &App, id: i64) -> ApiResult<RunDetails> {
    let mut d = views::run_details(&app.store, id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("run {id} does not exist")))?;
    if d.metrics.keys().any(|k| api::LoopFigure::of_metric(k).is_some()) {
        d.loop_limits = serde_json::from_value::<plan::Plan>(d.plan.clone())
            .ok()
            .map(|p| crate::live::loop_limits(app.config.rig.as_ref(), &p));
    }
    Ok(d)
}

/// Cancels a queued run (200, `cancelled`) or stops a running one (202; it ends
/// `cancelled` with verdict `aborted`); 409 `not_cancellable` for a finished run. The
/// optional body's `reason` is stored with who asked, as one of the run's events, and sent
/// to its live viewers.
#[utoipa::path(post, path = "/api/v1/runs/{id}/cancel", operation_id = "runs_cancel", tag = "runs", params(("id" = i64, Path, description = "run id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), request_body(content = Option<CancelRequest>, description = "optional: why (an empty body is `{}`)", content_type = "application/json"), responses((status = 200, description = "cancelled (it was queued)", body = CancelResult), (status = 202, description = "stopping (it was running)", body = CancelResult), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "another's run needs operator", body = Problem), (status = 404, description = "no such resource", body = Problem), (status = 409, description = "the run has ended", body = Problem), (status = 422, description = "the body is wrong", body = Problem)))]
pub(super) async fn cancel(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    path: Result<Path<String>, PathRejection>,
    body: Result<axum::body::Bytes, axum::extract::rejection::BytesRejection>,
) -> ApiResult<(StatusCode, Json<CancelResult>)> {
    let id = id_of(path, "run")?;
    let reason = cancel_reason(&body.map_err(crate::error::body_error)?)?;
    let r = find_run(&app, id).await?;
    caller.may_cancel(r.owner.as_deref())?;
    if r.status().is_final() {
        return Err(not_cancellable(&r));
    }
    // Who asked and why, stored before the run is told to stop (its end then carries them).
    let running = r.status() == RunStatus::Running;
    let what = if running { "aborted" } else { "cancelled while queued" };
    let message = match &reason {
        Some(why) => format!("{what} by {}: {why}", caller.name),
        None => format!("{what} by {} (no reason given)", caller.name),
    };
    let t = app.hub.last_t(id);
    let event = crate::store::EventRow {
        at: crate::clock::now_ms(),
        t_s: t,
        kind: "cancel".into(),
        message: message.clone(),
        level: "warning".into(),
    };
    if app.store.record_cancel(id, &caller.name, reason.as_deref(), &event).await? {
        app.hub.cancel_note(id, t, &message, &caller.name, reason.as_deref());
    }
    // A run an agent flies: the abort goes to that agent's control long-poll.
    if app.agents.abort(id).await? {
        return Ok((
            StatusCode::ACCEPTED,
            Json(CancelResult { id, status: RunStatus::Running, stopping: true }),
        ));
    }
    match app.queue.cancel(id, r.campaign_id).await? {
        Cancelled::Queued => {
            Ok((StatusCode::OK, Json(CancelResult { id, status: RunStatus::Cancelled, stopping: false })))
        }
        Cancelled::Stopping => {
            Ok((StatusCode::ACCEPTED, Json(CancelResult { id, status: RunStatus::Running, stopping: true })))
        }
        Cancelled::NotActive => Err(not_cancellable(&find_run(&app, id).await?)),
    }
}

/// The cancel body's reason: trimmed, `None` when empty (or the body is empty or `null`); 400 naming `reason` when too long
/// or holding control characters.
fn cancel_reason(body: &[u8]) -> ApiResult<Option<String>> {
    if body.iter().all(u8::is_ascii_whitespace) {
        return Ok(None);
    }
    let req: Option<CancelRequest> = crate::error::parse_json(body)?;
    let Some(reason) = req.and_then(|r| r.reason).map(|r| r.trim().to_string()).filter(|r| !r.is_empty())
    else {
        return Ok(None);
    };
    let chars = reason.chars().count();
    if chars > api::CANCEL_REASON_MAX {
        return Err(ApiError::invalid(format!(
            "reason is {chars} characters long; at most {} are kept",
            api::CANCEL_REASON_MAX
        )));
    }
    if let Some(c) = reason.chars().find(|c| c.is_control()) {
        return Err(ApiError::invalid(format!(
            "reason must be one line of text; it holds the control character {:?}",
            c
        )));
    }
    Ok(Some(reason))
}

fn not_cancellable(r: &RunRow) -> ApiError {
    ApiError::conflict(
        "not_cancellable",
        format!(
            "run {} is {}{}; only queued or running runs can be cancelled",
            r.id,
            r.status,
            r.verdict.as_ref().map(|v| format!(" (verdict {v})")).unwrap_or_default()
        ),
    )
}

pub(super) async fn recording(app: &App, id: i64) -> ApiResult<(RunRow, ArtifactRow)> {
    let r = find_run(app, id).await?;
    let a = app.store.artifacts(id).await?.into_iter().rev().find(|a| a.kind == "mcap");
    match a {
        Some(a) => Ok((r, a)),
        None if !r.status().is_final() => Err(ApiError::conflict(
            "not_ready",
            format!("run {id} is {}; its recording can be downloaded when it ends", r.status),
        )),
        None => {
            Err(ApiError::not_found(format!("run {id} left no recording ({})", r.error.unwrap_or_default())))
        }
    }
}

/// The run's MCAP file (a partial `.mcap.part` for an interrupted run; header
/// `x-hssv-complete: false`).
#[utoipa::path(get, path = "/api/v1/runs/{id}/mcap", operation_id = "runs_mcap", tag = "runs", params(("id" = i64, Path, description = "run id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), responses((status = 200, description = "the MCAP recording", body = api::BinaryFile, content_type = "application/octet-stream"), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem), (status = 409, description = "the run has not ended", body = Problem)))]
pub(super) async fn mcap(
    State(app): State<App>,
    path: Result<Path<String>, PathRejection>,
) -> ApiResult<Response> {
    let id = id_of(path, "run")?;
    let (_, a) = recording(&app, id).await?;
    let file = app.config.data.join(&a.path);
    let bytes = tokio::fs::read(&file)
        .await
        .map_err(|e| ApiError::not_found(format!("run {id}'s recording {} cannot be read: {e}", a.path)))?;
    let name = std::path::Path::new(&a.path)
        .file_name()
        .map_or("run.mcap".into(), |f| f.to_string_lossy().into_owned());
    let disposition = format!("attachment; filename=\"run-{id}-{}\"", name.replace('"', ""));
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_string()),
            (header::CONTENT_DISPOSITION, disposition),
            (header::HeaderName::from_static("x-hssv-complete"), a.complete.to_string()),
        ],
        bytes,
    )
        .into_response())
}

/// Chosen channels as CSV: `channels=/sample.theta_deg,/prediction` (a topic alone means all
/// its fields; default: every sample field with its predicted value beside it), one row per
/// log time, first column `t_s`.
#[utoipa::path(get, path = "/api/v1/runs/{id}/csv", operation_id = "runs_csv", tag = "runs", params(("id" = i64, Path, description = "run id", minimum = 1, maximum = 9_007_199_254_740_991_i64), CsvQuery), responses((status = 200, description = "chosen channels as CSV", body = api::TextFile, content_type = "text/csv"), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem), (status = 409, description = "the run has not ended", body = Problem)))]
pub(super) async fn csv(
    State(app): State<App>,
    path: Result<Path<String>, PathRejection>,
    q: Result<Query<CsvQuery>, QueryRejection>,
) -> ApiResult<Response> {
    let id = id_of(path, "run")?;
    let channels = query(q)?.channels;
    let (_, a) = recording(&app, id).await?;
    let file = app.config.data.join(&a.path);
    let text = tokio::task::spawn_blocking(move || -> ApiResult<String> {
        let rec = record::read(&file)
            .map_err(|e| ApiError::internal(format!("reading run {id}'s recording: {e}")))?;
        let channels = channels.filter(|c| !c.trim().is_empty()).unwrap_or_else(|| default_channel(&rec));
        to_csv(&rec, &channels)
    })
    .await
    .map_err(|e| ApiError::internal(format!("the CSV export failed: {e}")))??;
    Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], text).into_response())
}

/// The samples with the prediction beside them (each predicted field right after the
/// measured one of the same name) when both are recorded; else `/state` when recorded, else
/// the first topic that is not the event log or the prediction.
fn default_channel(rec: &record::Recording) -> String {
    let (sample, prediction) = (&record::SAMPLE, &record::PREDICTION);
    if rec.channels.contains_key(sample.topic) && rec.channels.contains_key(prediction.topic) {
        // Only fields the recording has (an older recording may lack a newer field).
        let has =
            |topic: &str, name: &str| rec.topic(topic).first().is_none_or(|m| m.value.get(name).is_some());
        let predicted = |name: &str| name != "t_s" && prediction.fields.iter().any(|f| f.name == name);
        let mut spec = Vec::new();
        for f in sample.fields.iter().filter(|f| has(sample.topic, f.name)) {
            spec.push(format!("{}.{}", sample.topic, f.name));
            if predicted(f.name) && has(prediction.topic, f.name) {
                spec.push(format!("{}.{}", prediction.topic, f.name));
            }
        }
        return spec.join(",");
    }
    if rec.channels.contains_key("/state") {
        return "/state".into();
    }
    let skip = [record::EVENTS_TOPIC, "/prediction"];
    rec.channels.keys().find(|t| !skip.contains(&t.as_str())).cloned().unwrap_or_else(|| "/state".into())
}

fn csv_cell(out: &mut String, v: Option<&Value>) {
    match v {
        None | Some(Value::Null) => {}
        Some(Value::Number(n)) => out.push_str(&n.to_string()),
        Some(Value::Bool(b)) => out.push_str(if *b { "true" } else { "false" }),
        Some(Value::String(s)) => {
            let _ = write!(out, "\"{}\"", s.replace('"', "\"\""));
        }
        Some(other) => {
            let _ = write!(out, "\"{}\"", other.to_string().replace('"', "\"\""));
        }
    }
}

fn to_csv(rec: &record::Recording, spec: &str) -> ApiResult<String> {
    let topics: Vec<&String> = rec.channels.keys().collect();
    let known = || topics.iter().map(|t| t.as_str()).collect::<Vec<_>>().join(", ");
    let mut columns: Vec<(String, String)> = Vec::new();
    for part in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (topic, field) = match rec.channels.keys().find(|t| part == t.as_str()) {
            Some(t) => (t.clone(), None),
            None => match part.rsplit_once('.') {
                Some((t, f)) if rec.channels.contains_key(t) => (t.to_string(), Some(f.to_string())),
                _ => {
                    return Err(ApiError::not_found(format!(
                        "no channel '{part}' in the recording (topics: {})",
                        known()
                    )));
                }
            },
        };
        let fields: Vec<String> = rec.topic(&topic).first().and_then(|m| m.value.as_object()).map_or_else(
            || {
                rec.channels[&topic].schema["properties"]
                    .as_object()
                    .map(|o| o.keys().cloned().collect())
                    .unwrap_or_default()
            },
            |o| o.keys().cloned().collect(),
        );
        match field {
            None => columns.extend(fields.into_iter().map(|f| (topic.clone(), f))),
            Some(f) if fields.contains(&f) => columns.push((topic, f)),
            Some(f) => {
                return Err(ApiError::not_found(format!(
                    "channel {topic} has no field '{f}' (fields: {})",
                    fields.join(", ")
                )));
            }
        }
    }
    if columns.is_empty() {
        return Err(ApiError::not_found(format!("channels names no channel (topics: {})", known())));
    }
    // One row per (time, n-th message of a topic at that time): messages of one topic that
    // share a timestamp (events) each get their row; different topics at one time share it.
    let mut rows: BTreeMap<(u64, usize), Vec<Option<&Value>>> = BTreeMap::new();
    for (j, (topic, field)) in columns.iter().enumerate() {
        let mut seen: std::collections::HashMap<u64, usize> = std::collections::HashMap::new();
        for m in rec.topic(topic) {
            let n = seen.entry(m.log_time_ns).or_insert(0);
            let row = rows.entry((m.log_time_ns, *n)).or_insert_with(|| vec![None; columns.len()]);
            *n += 1;
            row[j] = m.value.get(field);
        }
    }
    let mut out = String::from("t_s");
    for (t, f) in &columns {
        let _ = write!(out, ",{t}.{f}");
    }
    out.push('\n');
    for ((ns, _), row) in rows {
        let _ = write!(out, "{}", ns as f64 / 1e9);
        for v in row {
            out.push(',');
            csv_cell(&mut out, v);
        }
        out.push('\n');
    }
    Ok(out)
}
