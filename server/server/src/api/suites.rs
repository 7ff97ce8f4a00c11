//! Suite runs: `GET /api/v1/suites` (paged, newest first, each with its
//! failures), `GET /api/v1/suites/{id}` (with its cases and runs), `POST /api/v1/suites`
//! (no body: run the configured suite now; `{"trigger":"cli", ...}`: store a suite that
//! `hssv regress --server` judged), and the test clock `GET`/`POST /api/v1/test/clock`
//! (refused unless the server runs with `test_clock = true`).

use super::{id_of, page, query, views};
use crate::App;
use crate::clock::{Reading, rfc3339};
use crate::error::{ApiError, ApiResult, Problem, body_error, parse_json};
use crate::store::{SuiteFailure, SuiteResult};
use api::{
    ClockChange, ClockView, JudgedSuite, PageQuery, SuiteCaseView, SuiteDetails, SuitePage, SuiteRequest,
    SuiteStarted, SuiteStatus, SuiteStored, TimeValue,
};
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde_json::Value;

#[utoipa::path(get, path = "/api/v1/suites", operation_id = "suites_list", tag = "runs", params(PageQuery), responses((status = 200, description = "a page of suite runs, newest first", body = SuitePage), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn list(
    State(app): State<App>,
    q: Result<Query<PageQuery>, QueryRejection>,
) -> ApiResult<Json<SuitePage>> {
    let q = query(q)?;
    let page = page(q.limit, q.offset)?;
    let (rows, total) = app.store.list_suites(page).await?;
    let mut items = Vec::with_capacity(rows.len());
    for s in &rows {
        items.push(views::suite(s, &app.store.suite_failures(s.id).await?));
    }
    Ok(Json(SuitePage::new(items, total, page.limit, page.offset)))
}

#[utoipa::path(get, path = "/api/v1/suites/{id}", operation_id = "suites_get", tag = "runs", params(("id" = i64, Path, description = "suite run id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), responses((status = 200, description = "the suite run with its cases", body = SuiteDetails), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn get(
    State(app): State<App>,
    path: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<SuiteDetails>> {
    let id = id_of(path, "suite")?;
    let s = app
        .store
        .suite(id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("suite run {id} does not exist")))?;
    let cases = app.store.suite_cases(id).await?;
    let failures: Vec<SuiteFailure> = cases.iter().flat_map(|c| c.failures.clone()).collect();
    Ok(Json(SuiteDetails {
        suite: views::suite(&s, &failures),
        cases: cases
            .iter()
            .map(|c| SuiteCaseView { case: views::suite_case(c), passed: c.verdict == "pass" })
            .collect(),
        runs: app.store.suite_run_ids(id).await?,
    }))
}

/// 202 with the started suite run, or 201 with a stored `cli` one.
#[utoipa::path(post, path = "/api/v1/suites", operation_id = "suites_create", tag = "runs", request_body(content = Option<SuiteRequest>, description = "`{}`, `{\"trigger\":\"manual\"}` or no body: run the configured suite; `{\"trigger\":\"cli\", ...}`: store a judged one"), responses((status = 201, description = "a judged suite, stored", body = SuiteStored), (status = 202, description = "the configured suite, started", body = SuiteStarted), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 404, description = "a case names a run that does not exist", body = Problem), (status = 409, description = "a suite is running, or none is configured", body = Problem), (status = 422, description = "the body is wrong, or its files (`invalid_suite_files`) are not what its hash and cases say", body = Problem)))]
pub(super) async fn create(
    State(app): State<App>,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult<Response> {
    let body = body.map_err(body_error)?;
    // No body, and `null` (the document's body is optional), run the configured suite.
    let value: Value =
        if body.iter().all(u8::is_ascii_whitespace) { Value::Null } else { parse_json(&body)? };
    let value = if value.is_null() { Value::Object(Default::default()) } else { value };
    let Some(o) = value.as_object() else {
        return Err(ApiError::invalid(format!("the body must be a JSON object, got {value}")));
    };
    let shape = |e: serde_json::Error| {
        ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_request", format!("request body: {e}"))
    };
    let req = match o.get("trigger").map(|t| (t, t.as_str())) {
        None | Some((Value::Null, _)) | Some((_, Some("manual"))) => {
            SuiteRequest::Manual(serde_json::from_value(value).map_err(|_| {
                ApiError::invalid(
                    "a manual trigger takes no fields but trigger; the suite is the configured one",
                )
            })?)
        }
        Some((_, Some("cli"))) => SuiteRequest::Cli(serde_json::from_value(value).map_err(shape)?),
        Some((other, _)) => {
            return Err(ApiError::invalid(format!(
                "trigger must be manual (run the configured suite) or cli (store a judged one), got {other}"
            )));
        }
    };
    match req {
        SuiteRequest::Manual(_) => {
            let id = crate::suite::start(&app, "manual", None).await?;
            let url = format!("/api/v1/suites/{id}");
            Ok((StatusCode::ACCEPTED, Json(SuiteStarted { id, status: SuiteStatus::Running, url }))
                .into_response())
        }
        SuiteRequest::Cli(j) => Ok((StatusCode::CREATED, Json(store_judged(&app, j).await?)).into_response()),
    }
}

async fn store_judged(app: &App, j: JudgedSuite) -> ApiResult<SuiteStored> {
    if j.name.trim().is_empty() {
        return Err(ApiError::invalid("name (the suite's) must not be empty"));
    }
    if let Some(h) = &j.content_hash {
        let hex = h.strip_prefix("sha256:").unwrap_or_default();
        if hex.len() != 64 || !hex.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')) {
            return Err(ApiError::invalid(format!(
                "content_hash must be sha256: and 64 lowercase hex digits, got '{}'",
                h.chars().take(80).collect::<String>()
            )));
        }
    }
    let computed = match &j.files {
        Some(f) => Some(content_hash(f, j.content_hash.as_deref())?),
        None => None,
    };
    let mut runs = Vec::new();
    for c in &j.cases {
        for r in &c.run_ids {
            if !(1..=api::ID_MAX).contains(&r.0) {
                return Err(ApiError::invalid(format!("case '{}': run id {} is not positive", c.name, r.0)));
            }
            let Some(run) = app.store.run(r.0).await? else {
                return Err(ApiError::not_found(format!("case '{}': run {} does not exist", c.name, r.0)));
            };
            if let Some(f) = &j.files {
                flown_from(f, c, r.0, &run.scenario_hash)?;
            }
            runs.push(r.0);
        }
    }
    if let Some(f) = &j.files
        && let Some(file) =
            f.scenarios.keys().find(|n| !j.cases.iter().any(|c| format!("{}.rhai", c.scenario) == **n))
    {
        return Err(files_error(format!(
            "files: the suite holds {file}, which no case judged; a suite is judged whole"
        )));
    }
    let now = app.clock.now_ms();
    let started = match &j.started_at {
        Some(t) => super::time("started_at", Some(t))?.unwrap_or(now),
        None => now,
    };
    let controller = match &j.controller {
        Some(c) => Some(crate::promotion::resolve(&app.store, c).await?),
        None => None,
    };
    let id = app.store.create_suite(&j.name, "cli", None, started).await?;
    app.store.link_suite_runs(id, &runs).await?;
    if let Some(c) = &controller {
        app.store.set_suite_controller(id, &c.hash).await?;
    }
    let status = j.status.as_str().to_string();
    let cases = j.cases.iter().map(views::stored_case).collect();
    let result = SuiteResult { status: status.clone(), cases, error: None, finished_at: now };
    app.store.finish_suite(id, &result).await?;
    // Reads the configured suite's files to see that they still hash to their pin. Only the hash
    // the server computed counts: one the client states alone moves nothing.
    let (config, name, hash) = (app.config.promotion.clone(), j.name.clone(), computed.clone());
    let standing =
        tokio::task::spawn_blocking(move || crate::verification::standing(&config, &name, hash.as_deref()))
            .await
            .map_err(|e| ApiError::internal(format!("judging the suite's standing failed: {e}")))?;
    crate::promotion::suite_finished(app, id, &j.name, &status, &standing).await?;
    Ok(SuiteStored {
        id,
        url: format!("/api/v1/suites/{id}"),
        promotes: standing.promotes,
        promotion_note: standing.note,
    })
}

/// The content hash of a judged suite's `files`, computed here (docs/verdicts.md); refused when
/// `claimed` differs from it or a file name is not a scenario's.
fn content_hash(f: &api::suites::SuiteFiles, claimed: Option<&str>) -> ApiResult<String> {
    if f.scenarios.is_empty() || f.scenarios.len() > regress::ContentFiles::MAX_SCENARIOS {
        return Err(files_error(format!(
            "files.scenarios: {} files; a suite has 1 to {}",
            f.scenarios.len(),
            regress::ContentFiles::MAX_SCENARIOS
        )));
    }
    if let Some(bad) = f.scenarios.keys().find(|n| {
        !(n.ends_with(".rhai")
            && n.len() > 5
            && n.len() <= 255
            && !n.contains(['/', '\\'])
            && !n.starts_with('.'))
    }) {
        return Err(files_error(format!(
            "files.scenarios: '{}' is not a scenario's file name (NAME.rhai, no folder)",
            bad.chars().take(80).collect::<String>()
        )));
    }
    let files = regress::ContentFiles { scenarios: f.scenarios.clone(), baseline: f.baseline.clone() };
    let hash = files.hash();
    match claimed {
        Some(c) if c != hash => Err(files_error(format!(
            "content_hash {c} is not the hash of the files sent, which hash to {hash}"
        ))),
        _ => Ok(hash),
    }
}

/// That run `run` of case `c` was flown from the scenario file the suite's `files` hold for it.
fn flown_from(
    f: &api::suites::SuiteFiles,
    c: &api::suites::SuiteCase,
    run: i64,
    flown: &str,
) -> ApiResult<()> {
    let file = format!("{}.rhai", c.scenario);
    let Some(source) = f.scenarios.get(&file) else {
        return Err(files_error(format!(
            "case '{}': its scenario {file} is not among the files sent",
            c.name
        )));
    };
    let want = model::hash::source_hash(source);
    if flown != want {
        return Err(files_error(format!(
            "case '{}': run {run} was flown from a scenario hashing to {flown}, not the {file} sent ({want})",
            c.name
        )));
    }
    Ok(())
}

/// A judged suite's files that do not hold up (422 `invalid_suite_files`).
fn files_error(message: String) -> ApiError {
    ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_suite_files", message)
}

/// The clock, and the last time the schedule looked at it (it has acted on every reading
/// up to `schedule_seen`: a suite it started is stored by then).
fn clock_view(app: &App, r: Reading) -> ClockView {
    let seen = app.clock.seen().filter(|s| s.jumps == r.jumps).map(|s| s.now_ms);
    ClockView { now: rfc3339(r.now_ms), now_ms: r.now_ms, schedule_seen_ms: seen }
}

fn test_clock(app: &App) -> ApiResult<()> {
    if app.clock.is_test() {
        Ok(())
    } else {
        Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "test_clock_off",
            "the test clock is off: it exists only on a server started with test_clock = true",
        ))
    }
}

#[utoipa::path(get, path = "/api/v1/test/clock", operation_id = "test_clock_get", tag = "server", responses((status = 200, description = "the test clock", body = ClockView), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the test clock is off", body = Problem)))]
pub(super) async fn clock_get(State(app): State<App>) -> ApiResult<Json<ClockView>> {
    test_clock(&app)?;
    Ok(Json(clock_view(&app, app.clock.read())))
}

/// `{"set": TIME}` (RFC 3339 or ms: a jump) or `{"advance_s": S}` (time passes).
#[utoipa::path(post, path = "/api/v1/test/clock", operation_id = "test_clock_set", tag = "server", request_body = ClockChange, responses((status = 200, description = "the test clock, moved", body = ClockView), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low, or the test clock is off", body = Problem), (status = 422, description = "the body is wrong", body = Problem)))]
pub(super) async fn clock_post(
    State(app): State<App>,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult<Json<ClockView>> {
    test_clock(&app)?;
    let c: ClockChange = parse_json(&body.map_err(body_error)?)?;
    let r = match c {
        ClockChange::Set(s) => {
            let ms = match s.set {
                TimeValue::Ms(ms) if ms.abs() <= 999_999_999_999_999 => ms,
                TimeValue::Ms(ms) => return Err(ApiError::invalid(format!("set: {ms} ms is out of range"))),
                TimeValue::Text(t) => super::time("set", Some(&t))?.unwrap_or_default(),
            };
            app.clock.set(ms)
        }
        ClockChange::Advance(a) if a.advance_s.is_finite() && (0.0..=1e9).contains(&a.advance_s) => {
            app.clock.advance((a.advance_s * 1000.0).round() as i64)
        }
        ClockChange::Advance(a) => {
            return Err(ApiError::invalid(format!(
                "advance_s must be 0 to 1e9 seconds, got {}",
                a.advance_s
            )));
        }
    };
    Ok(Json(clock_view(&app, r.map_err(|e| ApiError::invalid(e.to_string()))?)))
}
