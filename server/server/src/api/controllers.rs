//! Controllers: the presets and the uploaded ones (`GET /api/v1/controllers`), upload
//! (`POST`, the controller JSON file as the body: validated, stored by the content hash of
//! its dynamics, answered with its loop analysis, docs/model.md §10), and one controller with its
//! analysis (`GET /api/v1/controllers/{name or hash}`, `?vehicle=PRESET`).

use super::{query, views};
use crate::App;
use crate::clock::now_ms;
use crate::error::{ApiError, ApiResult, Problem, body_error};
use crate::store::ControllerRow;
use api::{AnalysisVehicleQuery, ControllerDetails, ControllerItem, ControllerList, Origin};
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use model::controller::Controller;
use serde_json::Value;

/// The loop `c` is analysed with: at the delay its file records it was designed for, else the
/// default 0.1 s, as `hssv analyze --controller` does (docs/model.md §9).
pub(super) fn loop_setup(c: &Controller) -> model::analysis::LoopSetup {
    let default = model::analysis::LoopSetup::default();
    model::analysis::LoopSetup { delay_s: c.design_delay_s().unwrap_or(default.delay_s), ..default }
}

/// The loop analysis of `c` on `vehicle` at its supported trim, as `hssv analyze --controller` gives it.
fn analysis(c: &Controller, vehicle: &str) -> Result<Value, model::Error> {
    let v = model::vehicle::Vehicle::load(vehicle)?;
    let a = model::report::Analysis::new(v, model::trim::TrimMode::Supported)
        .and_then(|a| a.with_controller(c, &loop_setup(c)))?;
    Ok(a.to_json().get("loop").cloned().unwrap_or(Value::Null))
}

pub(super) fn check_vehicle(name: &str) -> ApiResult<()> {
    if model::vehicle::VehicleConfig::preset_names().any(|n| n == name) {
        return Ok(());
    }
    let known: Vec<_> = model::vehicle::VehicleConfig::preset_names().collect();
    Err(ApiError::not_found(format!("vehicle '{name}' is not a preset (known: {})", known.join(", "))))
}

async fn analyse(c: Controller, vehicle: String) -> ApiResult<Result<Value, model::Error>> {
    tokio::task::spawn_blocking(move || analysis(&c, &vehicle))
        .await
        .map_err(|e| ApiError::internal(format!("the analysis failed unexpectedly: {e}")))
}

/// A controller's answer with its analysis on `vehicle`, or why it has none.
fn with_analysis(item: ControllerItem, a: Result<Value, model::Error>, vehicle: &str) -> ControllerDetails {
    let (analysis, analysis_error) = match a {
        Ok(a) => (Some(a), None),
        Err(e) => (None, Some(e.to_string())),
    };
    ControllerDetails {
        item,
        sample_time_s: None,
        outer_kp: None,
        source: None,
        analysis_vehicle: vehicle.to_string(),
        analysis,
        analysis_error,
        created: None,
        note: None,
    }
}

fn preset_item(name: &str, c: &Controller) -> ControllerItem {
    ControllerItem {
        name: name.to_string(),
        display_name: c.name.clone(),
        hash: c.content_hash(),
        description: c.description.clone(),
        origin: Origin::Preset,
        created_at: None,
        url: format!("/api/v1/controllers/{name}"),
    }
}

/// Preset and uploaded controllers.
#[utoipa::path(get, path = "/api/v1/controllers", operation_id = "controllers_list", tag = "models", responses((status = 200, description = "presets and uploads", body = ControllerList), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn list(State(app): State<App>) -> ApiResult<Json<ControllerList>> {
    let mut controllers = Vec::new();
    for name in Controller::preset_names() {
        let c = Controller::preset(name).map_err(|e| ApiError::internal(e.to_string()))?;
        controllers.push(preset_item(name, &c));
    }
    controllers.extend(app.store.list_controllers().await?.iter().map(views::uploaded_controller));
    Ok(Json(ControllerList { controllers }))
}

/// Stores an uploaded controller file; 201 when new, 200 when its hash is already stored.
#[utoipa::path(post, path = "/api/v1/controllers", operation_id = "controllers_upload", tag = "models", request_body = api::ControllerFile, responses((status = 201, description = "stored", body = ControllerDetails), (status = 200, description = "already stored", body = ControllerDetails), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 413, description = "the body or script is too large", body = Problem), (status = 422, description = "the body or script is wrong", body = Problem), (status = 429, description = "a per-token limit was reached", body = Problem)))]
pub(super) async fn upload(
    State(app): State<App>,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult<(StatusCode, Json<ControllerDetails>)> {
    let body = body.map_err(body_error)?;
    let _: Value = crate::error::parse_json(&body)?;
    let text = String::from_utf8(body.to_vec())
        .map_err(|_| ApiError::invalid("the controller file is not UTF-8"))?;
    let c = Controller::from_json(&text, "the uploaded controller").map_err(|e| {
        ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_controller",
            format!("the controller is not valid: {e}"),
        )
    })?;
    crate::compile::check_named("controller", &c.name)?;
    let hash = c.content_hash();
    let vehicle = plan::DEFAULT_VEHICLE.to_string();
    let a = analyse(c.clone(), vehicle.clone()).await?;
    let file = format!("controllers/{}.json", hash.replace(':', "-"));
    let dir = app.config.data.join("controllers");
    let path = app.config.data.join(&file);
    let write = async {
        tokio::fs::create_dir_all(&dir).await?;
        let tmp = path.with_extension("json.tmp");
        tokio::fs::write(&tmp, &text).await?;
        tokio::fs::rename(&tmp, &path).await
    };
    write
        .await
        .map_err(|e| ApiError::internal(format!("storing the controller at {}: {e}", path.display())))?;
    let row = ControllerRow {
        hash: hash.clone(),
        name: c.name.clone(),
        description: c.description.clone(),
        source: text,
        file,
        analysis_json: a.as_ref().ok().map(Value::to_string),
        created_at: now_ms(),
    };
    let (stored, created) = app.store.put_controller(&row).await?;
    // Every stored version starts as a draft (its state: GET /api/v1/controllers/{hash}/state).
    app.store.ensure_controller_state(&stored.hash, &stored.name, "draft", now_ms()).await?;
    let mut out = with_analysis(views::uploaded_controller(&stored), a, &vehicle);
    out.created = Some(created);
    if model::controller::Controller::preset_names().any(|n| n == stored.name) {
        out.note = Some(format!(
            "'{}' is also a preset's name: scenarios naming it get the preset; name this one by its hash",
            stored.name
        ));
    }
    Ok((if created { StatusCode::CREATED } else { StatusCode::OK }, Json(out)))
}

/// A controller by name or content hash, with its loop analysis.
#[utoipa::path(get, path = "/api/v1/controllers/{id}", operation_id = "controllers_get", tag = "models", params(("id" = String, Path, description = "name or content hash"), AnalysisVehicleQuery), responses((status = 200, description = "the controller and its loop analysis", body = ControllerDetails), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn get(
    State(app): State<App>,
    Path(id): Path<String>,
    q: Result<Query<AnalysisVehicleQuery>, QueryRejection>,
) -> ApiResult<Json<ControllerDetails>> {
    let vehicle = query(q)?.vehicle;
    if let Some(v) = &vehicle {
        check_vehicle(v)?;
    }
    let default_vehicle = plan::DEFAULT_VEHICLE.to_string();
    if Controller::preset_names().any(|n| n == id) {
        let c = Controller::preset(&id).map_err(|e| ApiError::internal(e.to_string()))?;
        let item = preset_item(&id, &c);
        let (sample_time_s, outer_kp) = (c.sample_time_s, c.outer_kp);
        let vehicle = vehicle.unwrap_or(default_vehicle);
        let a = analyse(c, vehicle.clone()).await?;
        let mut out = with_analysis(item, a, &vehicle);
        out.sample_time_s = Some(sample_time_s);
        out.outer_kp = Some(outer_kp);
        return Ok(Json(out));
    }
    let row = app.store.controller(&id).await?.ok_or_else(|| {
        ApiError::not_found(format!(
            "no controller '{id}': neither a preset nor an uploaded controller's name or hash"
        ))
    })?;
    let item = views::uploaded_controller(&row);
    let mut out = match (vehicle, &row.analysis_json) {
        (None, Some(stored)) => with_analysis(item, Ok(crate::api::json_text(stored)), &default_vehicle),
        (vehicle, _) => {
            let vehicle = vehicle.unwrap_or(default_vehicle);
            let c = Controller::from_json(&row.source, &row.hash)
                .map_err(|e| ApiError::internal(e.to_string()))?;
            let a = analyse(c, vehicle.clone()).await?;
            with_analysis(item, a, &vehicle)
        }
    };
    out.source = Some(crate::api::json_text(&row.source));
    Ok(Json(out))
}
