//! Scenarios: `GET/POST /api/v1/scenarios`, `GET /api/v1/scenarios/{id}` (with its
//! versions; `?version=N` for another version's source), and `POST /api/v1/validate`,
//! which checks a script exactly as a run would, without running or storing it.

use super::{id_of, page, query, views, within};
use crate::App;
use crate::compile::Adjust;
use crate::error::{ApiError, ApiJson, ApiResult, Problem};
use crate::submission::{check, plan_brief, store_version};
use api::{
    NewScenario, PageQuery, ScenarioDetails, ScenarioPage, ScenarioQuery, ScenarioStored, ScenarioVersion,
    ScriptRequest, Validated,
};
use axum::Json;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use serde_json::Value;

fn adjust(backend: Option<api::Backend>, overrides: &std::collections::BTreeMap<String, Value>) -> Adjust {
    Adjust { backend: backend.map(|b| b.as_str().to_string()), overrides: overrides.clone() }
}

/// Stored scenarios, newest first, paged.
#[utoipa::path(get, path = "/api/v1/scenarios", operation_id = "scenarios_list", tag = "scenarios", params(PageQuery), responses((status = 200, description = "a page of scenarios", body = ScenarioPage), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn list(
    State(app): State<App>,
    q: Result<Query<PageQuery>, QueryRejection>,
) -> ApiResult<Json<ScenarioPage>> {
    let q = query(q)?;
    let page = page(q.limit, q.offset)?;
    let (rows, total) = app.store.list_scenarios(page).await?;
    Ok(Json(ScenarioPage::new(rows.iter().map(views::scenario).collect(), total, page.limit, page.offset)))
}

/// Stores a script as a scenario (a new version when the name exists and the source is
/// new); it must check as a run would. 201 for a new version, 200 for a known one.
#[utoipa::path(post, path = "/api/v1/scenarios", operation_id = "scenarios_create", tag = "scenarios", request_body = NewScenario, responses((status = 201, description = "a new version", body = ScenarioStored), (status = 200, description = "a known version", body = ScenarioStored), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 413, description = "the body or script is too large", body = Problem), (status = 422, description = "the body or script is wrong", body = Problem), (status = 429, description = "a per-token limit was reached", body = Problem)))]
pub(super) async fn create(
    State(app): State<App>,
    ApiJson(req): ApiJson<NewScenario>,
) -> ApiResult<(StatusCode, Json<ScenarioStored>)> {
    let checked =
        check(&app, req.source.clone(), req.name.clone(), adjust(req.backend, &req.overrides)).await?;
    let (v, created) = store_version(&app, &req.name, &req.source).await?;
    let status = if created { StatusCode::CREATED } else { StatusCode::OK };
    Ok((
        status,
        Json(ScenarioStored {
            id: v.scenario_id,
            name: v.name,
            version: v.version,
            content_hash: v.content_hash,
            created,
            plan: plan_brief(&checked),
            url: format!("/api/v1/scenarios/{}", v.scenario_id),
        }),
    ))
}

/// A scenario with its versions and the source of one (the newest by default).
#[utoipa::path(get, path = "/api/v1/scenarios/{id}", operation_id = "scenarios_get", tag = "scenarios", params(("id" = i64, Path, description = "scenario id", minimum = 1, maximum = 9_007_199_254_740_991_i64), ScenarioQuery), responses((status = 200, description = "the scenario and its versions", body = ScenarioDetails), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn get(
    State(app): State<App>,
    path: Result<Path<String>, PathRejection>,
    q: Result<Query<ScenarioQuery>, QueryRejection>,
) -> ApiResult<Json<ScenarioDetails>> {
    let id = id_of(path, "scenario")?;
    let version = within("version", query(q)?.version, 1, api::ID_MAX)?;
    let s = app
        .store
        .scenario(id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("scenario {id} does not exist")))?;
    let v = app.store.scenario_version(id, version).await?.ok_or_else(|| {
        ApiError::not_found(format!("scenario {id} has no version {}", version.unwrap_or(0)))
    })?;
    let all_versions = app
        .store
        .scenario_versions(id)
        .await?
        .iter()
        .map(|x| ScenarioVersion {
            version: x.version,
            content_hash: x.content_hash.clone(),
            created_at: crate::clock::rfc3339(x.created_at),
        })
        .collect();
    Ok(Json(ScenarioDetails {
        scenario: views::scenario(&s),
        source: v.source,
        source_version: v.version,
        source_hash: v.content_hash,
        all_versions,
        runs_url: format!("/api/v1/runs?scenario={id}"),
    }))
}

/// Checks a script (compile, limits, names) as `hssv check` does; 200 with the plan, or
/// 422 `invalid_script` with every error's line and column.
#[utoipa::path(post, path = "/api/v1/validate", operation_id = "scenarios_validate", tag = "scenarios", request_body = ScriptRequest, responses((status = 200, description = "the script checks; its plan", body = Validated), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 413, description = "the body or script is too large", body = Problem), (status = 422, description = "the body or script is wrong", body = Problem), (status = 429, description = "a per-token limit was reached", body = Problem)))]
pub(super) async fn validate(
    State(app): State<App>,
    ApiJson(req): ApiJson<ScriptRequest>,
) -> ApiResult<Json<Validated>> {
    let name = req.name.clone().unwrap_or_else(|| "inline".into());
    let hash = model::hash::source_hash(&req.source);
    let checked = check(&app, req.source, name, adjust(req.backend, &req.overrides)).await?;
    Ok(Json(Validated {
        valid: true,
        plan: plan_brief(&checked),
        summary: checked.plan.summary(),
        content_hash: hash,
        plan_json: serde_json::to_value(&checked.plan).unwrap_or(Value::Null),
    }))
}
