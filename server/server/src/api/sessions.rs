//! Tunnel sessions (`/api/v1/sessions`): open one (operators), list them, one session, close
//! it (operators; closing twice is a 409), the crew's notes (anyone who may write), and the
//! report, as data and as one offline HTML page. The runs of a session are those queued while
//! it was open (docs/operations.md, "Tunnel sessions").

use super::id_of;
use super::views::note;
use crate::App;
use crate::auth::Caller;
use crate::clock::{now_ms, rfc3339};
use crate::error::{ApiError, ApiJson, ApiResult, Problem};
use crate::store::{Closed, NoteRefused, SessionRow};
use api::{
    NOTE_MAX, NewNote, NewSession, Note, NoteList, SESSION_FIELD_MAX, SESSION_LIST_MAX, Session, SessionList,
    SessionReport, SessionScenarioStats, Verdict,
};
use axum::Json;
use axum::extract::rejection::PathRejection;
use axum::extract::{Extension, Path, State};
use axum::http::StatusCode;
use model::vehicle::VehicleConfig;

/// Sessions a list shows, newest first.
const LIST_MAX: i64 = 1000;

fn invalid(code: &'static str, message: String) -> ApiError {
    ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, code, message)
}

/// `value` is text of 1 to `max` characters with no control character (but a line feed when
/// `lines`), as the schema's pattern says; the error names `field`.
fn text(field: &str, value: &str, max: usize, lines: bool, code: &'static str) -> ApiResult<()> {
    let chars = value.chars().count();
    if chars == 0 || chars > max {
        return Err(invalid(code, format!("{field} must be 1 to {max} characters, got {chars}")));
    }
    if let Some(c) = value.chars().find(|c| c.is_control() && !(lines && *c == '\n')) {
        let what = if lines { "text" } else { "one line of text" };
        return Err(invalid(code, format!("{field} must be {what}; it holds the control character {c:?}")));
    }
    Ok(())
}

/// A vehicle reference as the schema's pattern has it: a name, optionally `@N`.
fn vehicle_ref(v: &str) -> bool {
    let (name, version) = match v.split_once('@') {
        Some((n, ver)) => (n, Some(ver)),
        None => (v, None),
    };
    let name_ok = !name.is_empty()
        && name.len() <= 100
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'))
        && !name.starts_with('.');
    let version_ok = version.is_none_or(|n| {
        (1..=9).contains(&n.len()) && n.bytes().all(|b| b.is_ascii_digit()) && !n.starts_with('0')
    });
    name_ok && version_ok
}

/// Checks a session's fields against its schema, and that its vehicle is known.
async fn check(app: &App, req: &NewSession) -> ApiResult<()> {
    const CODE: &str = "invalid_session";
    text("tunnel", &req.tunnel, SESSION_FIELD_MAX, false, CODE)?;
    text("purpose", &req.purpose, SESSION_FIELD_MAX, false, CODE)?;
    for (field, list) in [("controllers", &req.controllers), ("crew", &req.crew)] {
        if list.len() > SESSION_LIST_MAX {
            return Err(invalid(
                CODE,
                format!("{field} holds {} entries; at most {SESSION_LIST_MAX}", list.len()),
            ));
        }
        for (i, item) in list.iter().enumerate() {
            text(&format!("{field}[{i}]"), item, SESSION_FIELD_MAX, false, CODE)?;
        }
    }
    if !vehicle_ref(&req.vehicle) {
        return Err(invalid(
            CODE,
            format!("vehicle '{}' must be a preset or stored vehicle's name, or name@N", req.vehicle),
        ));
    }
    if let Some(p) = &req.preconditions {
        let json = serde_json::to_string(p).map_err(|e| ApiError::internal(e.to_string()))?;
        let rig: rig::conditions::Preconditions =
            serde_json::from_str(&json).map_err(|e| invalid(CODE, format!("preconditions: {e}")))?;
        rig.validate().map_err(|e| invalid(CODE, e.to_string()))?;
    }
    let preset = VehicleConfig::preset_names().any(|n| n == req.vehicle);
    if !preset && app.store.vehicle(&req.vehicle).await?.is_none() {
        let known: Vec<_> = VehicleConfig::preset_names().collect();
        return Err(invalid(
            CODE,
            format!(
                "vehicle '{}' is neither a preset (known: {}) nor a stored vehicle",
                req.vehicle,
                known.join(", ")
            ),
        ));
    }
    Ok(())
}

/// A JSON list column as its strings (a malformed one is the server's fault, said so).
fn list(json: &str, what: &str) -> ApiResult<Vec<String>> {
    serde_json::from_str(json)
        .map_err(|e| ApiError::internal(format!("the stored {what} list is not JSON: {e}")))
}

/// A stored session as the API answers it, with its runs and how many notes it holds.
pub(crate) async fn view(app: &App, row: &SessionRow) -> ApiResult<Session> {
    Ok(Session {
        id: row.id,
        tunnel: row.tunnel.clone(),
        vehicle: row.vehicle.clone(),
        controllers: list(&row.controllers_json, "controllers")?,
        crew: list(&row.crew_json, "crew")?,
        purpose: row.purpose.clone(),
        preconditions: match &row.preconditions_json {
            Some(j) => Some(serde_json::from_str(j).map_err(|e| {
                ApiError::internal(format!("the stored preconditions are not their JSON: {e}"))
            })?),
            None => None,
        },
        open: row.is_open(),
        opened_by: row.opened_by.clone(),
        opened_at: rfc3339(row.opened_at),
        closed_by: row.closed_by.clone(),
        closed_at: row.closed_at.map(rfc3339),
        runs: app.store.session_run_ids(row).await?,
        notes: app.store.session_note_count(row.id).await?,
        url: format!("/api/v1/sessions/{}", row.id),
    })
}

async fn session_or_404(app: &App, id: i64) -> ApiResult<SessionRow> {
    app.store.session(id).await?.ok_or_else(|| ApiError::not_found(format!("no session {id}")))
}

/// Opens a session; while it is open every run queued belongs to it. One session is open at
/// a time: a second is a 409 naming the open one. Operators.
#[utoipa::path(post, path = "/api/v1/sessions", operation_id = "sessions_open", tag = "sessions", request_body = NewSession, responses((status = 201, description = "the open session", body = Session), (status = 400, description = "the body is not JSON", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 409, description = "a session is open already", body = Problem), (status = 422, description = "a field is wrong, or the vehicle is unknown", body = Problem)))]
pub(super) async fn open(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    ApiJson(req): ApiJson<NewSession>,
) -> ApiResult<(StatusCode, Json<Session>)> {
    check(&app, &req).await?;
    let json = |v: &Vec<String>| serde_json::to_string(v).map_err(|e| ApiError::internal(e.to_string()));
    let new = crate::store::NewSession {
        tunnel: req.tunnel.clone(),
        vehicle: req.vehicle.clone(),
        controllers_json: json(&req.controllers)?,
        crew_json: json(&req.crew)?,
        purpose: req.purpose.clone(),
        preconditions_json: match &req.preconditions {
            Some(p) => Some(serde_json::to_string(p).map_err(|e| ApiError::internal(e.to_string()))?),
            None => None,
        },
        opened_by: caller.name.clone(),
        opened_at: now_ms(),
    };
    match app.store.put_session(&new).await? {
        Some(row) => Ok((StatusCode::CREATED, Json(view(&app, &row).await?))),
        None => {
            let open = app.store.open_session().await?;
            let which = open.map_or_else(String::new, |o| {
                format!(
                    " (session {} at {}, opened by {} at {})",
                    o.id,
                    o.tunnel,
                    o.opened_by,
                    rfc3339(o.opened_at)
                )
            });
            Err(ApiError::conflict(
                "session_open",
                format!("a session is open already{which}: close it first"),
            ))
        }
    }
}

/// Sessions, newest first (the newest 1000).
#[utoipa::path(get, path = "/api/v1/sessions", operation_id = "sessions_list", tag = "sessions", responses((status = 200, description = "sessions, newest first", body = SessionList), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn list_all(State(app): State<App>) -> ApiResult<Json<SessionList>> {
    let mut sessions = Vec::new();
    for row in app.store.list_sessions(LIST_MAX).await? {
        sessions.push(view(&app, &row).await?);
    }
    Ok(Json(SessionList { sessions }))
}

/// One session: its facts and its runs.
#[utoipa::path(get, path = "/api/v1/sessions/{id}", operation_id = "sessions_get", tag = "sessions", params(("id" = i64, Path, description = "session id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), responses((status = 200, description = "the session", body = Session), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn get(
    State(app): State<App>,
    path: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<Session>> {
    let id = id_of(path, "session")?;
    let row = session_or_404(&app, id).await?;
    Ok(Json(view(&app, &row).await?))
}

/// Closes a session; runs queued afterwards belong to none. Closing it again is a 409 saying
/// who closed it and when. Operators.
#[utoipa::path(post, path = "/api/v1/sessions/{id}/close", operation_id = "sessions_close", tag = "sessions", params(("id" = i64, Path, description = "session id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), responses((status = 200, description = "the closed session", body = Session), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 404, description = "no such resource", body = Problem), (status = 409, description = "the session is closed already", body = Problem)))]
pub(super) async fn close(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    path: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<Session>> {
    let id = id_of(path, "session")?;
    match app.store.close_session(id, &caller.name, now_ms()).await? {
        Closed::Now(row) => Ok(Json(view(&app, &row).await?)),
        Closed::Already(row) => Err(closed_already(&row)),
        Closed::Missing => Err(ApiError::not_found(format!("no session {id}"))),
    }
}

fn closed_already(row: &SessionRow) -> ApiError {
    ApiError::conflict(
        "session_closed",
        format!(
            "session {} was closed by {} at {}",
            row.id,
            row.closed_by.as_deref().unwrap_or("?"),
            row.closed_at.map_or_else(|| "?".into(), rfc3339)
        ),
    )
}

/// A session's notes, oldest first.
#[utoipa::path(get, path = "/api/v1/sessions/{id}/notes", operation_id = "sessions_notes", tag = "sessions", params(("id" = i64, Path, description = "session id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), responses((status = 200, description = "the notes, oldest first", body = NoteList), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn notes(
    State(app): State<App>,
    path: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<NoteList>> {
    let id = id_of(path, "session")?;
    session_or_404(&app, id).await?;
    Ok(Json(NoteList { notes: app.store.session_notes(id).await?.iter().map(note).collect() }))
}

/// Adds a note to an open session, by the caller, now; written during a run it is attached
/// to that run and shown to its live viewers. A closed session takes no notes (409).
#[utoipa::path(post, path = "/api/v1/sessions/{id}/notes", operation_id = "sessions_note", tag = "sessions", params(("id" = i64, Path, description = "session id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), request_body = NewNote, responses((status = 201, description = "the note", body = Note), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 404, description = "no such resource", body = Problem), (status = 409, description = "the session is closed", body = Problem), (status = 422, description = "the text is wrong", body = Problem)))]
pub(super) async fn add_note(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    path: Result<Path<String>, PathRejection>,
    ApiJson(req): ApiJson<NewNote>,
) -> ApiResult<(StatusCode, Json<Note>)> {
    let id = id_of(path, "session")?;
    text("text", &req.text, NOTE_MAX, true, "invalid_note")?;
    match app.store.add_note(id, &caller.name, now_ms(), &req.text).await? {
        Ok(row) => {
            let n = note(&row);
            if let Some(run) = n.run_id
                && !app.hub.session_note(run, &n, row.at)
            {
                tracing::info!(
                    run,
                    note = n.id,
                    "the note is stored, not in the run's recording (flown elsewhere or ended)"
                );
            }
            Ok((StatusCode::CREATED, Json(n)))
        }
        Err(NoteRefused::Missing) => Err(ApiError::not_found(format!("no session {id}"))),
        Err(NoteRefused::Closed(row)) => Err(closed_already(&row)),
    }
}

/// The session's report as data: its facts, every run in order (the first `api::PAGE_MAX`),
/// its notes and the statistics per scenario.
#[utoipa::path(get, path = "/api/v1/sessions/{id}/report", operation_id = "sessions_report", tag = "sessions", params(("id" = i64, Path, description = "session id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), responses((status = 200, description = "the session's report", body = SessionReport), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn report(
    State(app): State<App>,
    path: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<SessionReport>> {
    let id = id_of(path, "session")?;
    Ok(Json(report_of(&app, id).await?))
}

/// The session's report as one offline HTML page (inline CSS, no scripts, no request outside
/// the page): the same facts, runs, notes and statistics as the JSON report.
#[utoipa::path(get, path = "/api/v1/sessions/{id}/report.html", operation_id = "sessions_report_html", tag = "sessions", params(("id" = i64, Path, description = "session id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), responses((status = 200, description = "the session's report as one HTML page", body = api::TextFile, content_type = "text/html"), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn report_html(
    State(app): State<App>,
    path: Result<Path<String>, PathRejection>,
) -> ApiResult<axum::response::Response> {
    use axum::response::IntoResponse;
    let id = id_of(path, "session")?;
    let page = crate::session_html::render(&report_of(&app, id).await?);
    Ok(([(axum::http::header::CONTENT_TYPE, "text/html; charset=utf-8")], page).into_response())
}

/// Session `id`'s report: its facts, every run in order, its notes and the counts per scenario.
async fn report_of(app: &App, id: i64) -> ApiResult<SessionReport> {
    let row = session_or_404(app, id).await?;
    let filter = crate::store::RunFilter {
        since: Some(row.opened_at),
        until: row.closed_at,
        ascending: true,
        ..Default::default()
    };
    let page = crate::store::Page { limit: api::PAGE_MAX, offset: 0 };
    let (rows, _) = app.store.list_runs(&filter, page).await?;
    let runs: Vec<api::RunSummary> = rows.iter().map(super::views::run).collect();
    let mut scenarios: Vec<SessionScenarioStats> = Vec::new();
    for r in &runs {
        let i = match scenarios.iter().position(|s| s.scenario == r.scenario.name) {
            Some(i) => i,
            None => {
                let name = r.scenario.name.clone();
                scenarios.push(SessionScenarioStats {
                    scenario: name,
                    runs: 0,
                    passed: 0,
                    failed: 0,
                    other: 0,
                });
                scenarios.len() - 1
            }
        };
        let s = &mut scenarios[i];
        s.runs += 1;
        match r.verdict {
            Some(Verdict::Pass) => s.passed += 1,
            Some(Verdict::Fail) => s.failed += 1,
            _ => s.other += 1,
        }
    }
    let notes = app.store.session_notes(id).await?.iter().map(note).collect();
    let conditions = app
        .store
        .session_conditions(id, api::SESSION_CONDITIONS_MAX)
        .await?
        .iter()
        .map(crate::views::reading)
        .collect();
    let mut run_conditions = Vec::new();
    for r in &rows {
        if let Some(c) = app.store.run_conditions(r.id).await? {
            let metrics = app.store.run_details(r.id).await?.map(|d| d.metrics).unwrap_or_default();
            let metric = |name: &str| metrics.iter().find(|(k, _)| k == name).and_then(|(_, v)| *v);
            run_conditions.push(api::SessionRunConditions {
                run_id: r.id,
                conditions: crate::views::run_conditions(&c),
                fit_theta_pct: metric("fit_theta_pct"),
                fit_q_pct: metric("fit_q_pct"),
            });
        }
    }
    let mut figures = Vec::new();
    for r in &rows {
        if figures.len() >= api::SESSION_FIGURES_MAX {
            break;
        }
        let details = app.store.run_details(r.id).await?;
        let Some(a) = details.and_then(|d| d.artifacts.into_iter().rev().find(|a| a.complete)) else {
            continue;
        };
        let (file, id) = (app.config.data.join(&a.path), r.id);
        let read = tokio::task::spawn_blocking(move || record::read(&file).map(|rec| figure(&rec, id)))
            .await
            .map_err(|e| ApiError::internal(format!("reading run {id}'s recording failed: {e}")))?;
        match read {
            Ok(f) => figures.push(f),
            // The report still tells the rest; the run's own page says what is wrong with it.
            Err(e) => {
                tracing::warn!(run = id, error = %e, "the session report leaves out an unreadable recording")
            }
        }
    }
    Ok(SessionReport {
        session: view(app, &row).await?,
        runs,
        notes,
        scenarios,
        conditions,
        run_conditions,
        figures,
    })
}

/// Samples a second a report's figures keep.
const FIGURE_RATE_HZ: f64 = 20.0;

/// Run `id`'s pitch against its prediction from its recording, decimated to [`FIGURE_RATE_HZ`]:
/// the prediction's sample `i` belongs to the run's sample `i` (docs/recording.md).
fn figure(rec: &record::Recording, id: i64) -> api::SessionRunFigure {
    let (samples, predicted) = (rec.topic("/sample"), rec.topic("/prediction"));
    let step = (samples.len() as f64
        / samples.last().map_or(1.0, |m| (m.log_time_ns as f64 / 1e9).max(1e-3)))
        / FIGURE_RATE_HZ;
    let step = (step.floor() as usize).max(1);
    let deg = |m: &record::Logged, key: &str| {
        m.value.get(key).and_then(serde_json::Value::as_f64).filter(|x| x.is_finite())
    };
    let kept: Vec<usize> = (0..samples.len()).step_by(step).collect();
    api::SessionRunFigure {
        run_id: id,
        t_s: kept.iter().map(|&i| samples[i].log_time_ns as f64 / 1e9).collect(),
        theta_ref_deg: kept.iter().map(|&i| deg(&samples[i], "theta_ref_deg")).collect(),
        theta_deg: kept.iter().map(|&i| deg(&samples[i], "theta_deg")).collect(),
        predicted_theta_deg: kept
            .iter()
            .filter_map(|&i| predicted.get(i))
            .map(|m| deg(m, "theta_deg"))
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::vehicle_ref;

    #[test]
    fn a_vehicle_reference_is_a_name_with_an_optional_version() {
        for ok in ["tunnel-scale-2015", "v.1", "a@1", "a@123456789"] {
            assert!(vehicle_ref(ok), "{ok}");
        }
        for bad in ["", ".a", "a@", "a@0", "a@01", "a@1234567890", "a b", "a@1@2", &"x".repeat(101)] {
            assert!(!vehicle_ref(bad), "{bad}");
        }
    }
}
