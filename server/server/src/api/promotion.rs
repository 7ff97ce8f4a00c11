//! Controller versions and their promotion: `GET /api/v1/controller-versions`,
//! `GET /api/v1/controllers/{id}/state`, `POST …/{id}/approve` and `…/{id}/retire`
//! (operators), and `POST /api/v1/controllers/design` (engineers): an H∞ design stored as a
//! new draft version.

use crate::App;
use crate::auth::Caller;
use crate::clock::now_ms;
#[allow(unused_imports)]
use crate::error::Problem;
use crate::error::{ApiError, ApiJson, ApiResult};
use crate::promotion::{ControllerVersion, ControllerVersionList, resolve, version_of_hash};
use crate::store::ControllerRow;
use axum::Json;
use axum::extract::{Extension, Path, State};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};

/// Every stored controller version and the presets, with their states.
#[utoipa::path(get, path = "/api/v1/controller-versions", operation_id = "controller_versions_list", tag = "models", responses((status = 200, description = "every version with its state", body = ControllerVersionList), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn list(State(app): State<App>) -> ApiResult<Json<ControllerVersionList>> {
    let mut out = Vec::new();
    for name in model::controller::Controller::preset_names() {
        out.push(resolve(&app.store, name).await?);
    }
    for row in app.store.list_controller_states().await? {
        if out.iter().any(|v| v.hash == row.hash) {
            continue;
        }
        if let Some(v) = version_of_hash(&app.store, &row.hash).await? {
            out.push(v);
        }
    }
    Ok(Json(ControllerVersionList { controllers: out }))
}

/// One version's state: NAME@VERSION, a preset's name, a content hash or a stored name (newest).
#[utoipa::path(get, path = "/api/v1/controllers/{id}/state", operation_id = "controller_state_get", tag = "models", params(("id" = String, Path, description = "NAME@VERSION, preset name, content hash or stored name")), responses((status = 200, description = "the version and its state", body = ControllerVersion), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn state(
    State(app): State<App>,
    Path(id): Path<String>,
) -> ApiResult<Json<ControllerVersion>> {
    Ok(Json(resolve(&app.store, &id).await?))
}

/// An operator approves a verified version for the rig (409 unless it is verified).
#[utoipa::path(post, path = "/api/v1/controllers/{id}/approve", operation_id = "controller_approve", tag = "models", params(("id" = String, Path, description = "NAME@VERSION, preset name, content hash or stored name")), responses((status = 200, description = "approved", body = ControllerVersion), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 404, description = "no such resource", body = Problem), (status = 409, description = "the version is not verified", body = Problem)))]
pub(super) async fn approve(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    Path(id): Path<String>,
) -> ApiResult<Json<ControllerVersion>> {
    let v = resolve(&app.store, &id).await?;
    if v.state == "approved" {
        return Ok(Json(v));
    }
    if !app.store.mark_approved(&v.hash, &caller.name, app.clock.now_ms()).await? {
        return Err(ApiError::conflict(
            "not_verified",
            format!(
                "controller {} is {}, not verified: only a verified version can be approved; missing: {}",
                v.id,
                v.state,
                v.missing.unwrap_or_default()
            ),
        ));
    }
    tracing::info!(controller = %v.id, by = %caller.name, "controller approved for the rig");
    Ok(Json(resolve(&app.store, &v.hash).await?))
}

/// Retires a version for good: it never flies again.
#[utoipa::path(post, path = "/api/v1/controllers/{id}/retire", operation_id = "controller_retire", tag = "models", params(("id" = String, Path, description = "NAME@VERSION, preset name, content hash or stored name")), responses((status = 200, description = "retired", body = ControllerVersion), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn retire(
    State(app): State<App>,
    Extension(caller): Extension<Caller>,
    Path(id): Path<String>,
) -> ApiResult<Json<ControllerVersion>> {
    let v = resolve(&app.store, &id).await?;
    let now = app.clock.now_ms();
    if v.origin == "preset" && app.store.controller_state(&v.hash).await?.is_none() {
        app.store.ensure_controller_state(&v.hash, &v.name, "approved", now).await?;
    }
    app.store.mark_retired(&v.hash, &caller.name, now).await?;
    // By the name it was asked by: a preset has no stored file to find by its hash.
    Ok(Json(resolve(&app.store, &id).await?))
}

/// `POST /api/v1/controllers/design`: the vehicle (preset, stored name or name@version) and the weights.
#[derive(Clone, Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DesignRequest {
    pub vehicle: String,
    pub weights: design::Weights,
}

/// The stored design: its new version, its figures and the curves of its report.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct DesignResponse {
    pub controller: ControllerVersion,
    pub summary: design::DesignSummary,
    pub curves: design::DesignCurves,
    /// Whether this version was new (false: the same dynamics were already stored).
    pub created: bool,
    /// The controller and its loop analysis.
    pub url: String,
}

/// Designs an H∞ controller and stores it as a new draft version (201; 200 when its dynamics were stored).
#[utoipa::path(post, path = "/api/v1/controllers/design", operation_id = "controllers_design", tag = "models", request_body = DesignRequest, responses((status = 201, description = "designed and stored as a draft version", body = DesignResponse), (status = 200, description = "designed; the same dynamics were already stored", body = DesignResponse), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 404, description = "no such vehicle", body = Problem), (status = 422, description = "the weights or the vehicle do not admit a design", body = Problem)))]
pub(super) async fn design(
    State(app): State<App>,
    ApiJson(req): ApiJson<DesignRequest>,
) -> ApiResult<(StatusCode, Json<DesignResponse>)> {
    let path = if model::vehicle::VehicleConfig::preset_names().any(|n| n == req.vehicle) {
        req.vehicle.clone()
    } else {
        let row = app.store.vehicle(&req.vehicle).await?.ok_or_else(|| {
            ApiError::not_found(format!("vehicle '{}' is neither a preset nor a stored vehicle", req.vehicle))
        })?;
        crate::compile::controller_file(&app.config.data, &row.file).display().to_string()
    };
    let label = req.vehicle.clone();
    let weights = req.weights.clone();
    let done = tokio::task::spawn_blocking(move || -> Result<design::Design, String> {
        let vehicle = model::vehicle::Vehicle::load(&path).map_err(|e| e.to_string())?;
        design::design(&design::DesignInput {
            vehicle: &vehicle,
            vehicle_label: label,
            weights: &weights,
            weights_label: "request".into(),
            predict_maneuver: true,
        })
        .map_err(|e| e.to_string())
    })
    .await
    .map_err(|e| ApiError::internal(format!("the design failed unexpectedly: {e}")))?
    .map_err(|e| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "design_failed", e))?;
    let hash = done.summary.controller_hash.clone();
    let file = format!("controllers/{}.json", hash.replace(':', "-"));
    let dir = app.config.data.join("controllers");
    let target = app.config.data.join(&file);
    let write = async {
        tokio::fs::create_dir_all(&dir).await?;
        let tmp = target.with_extension("json.tmp");
        tokio::fs::write(&tmp, &done.json).await?;
        tokio::fs::rename(&tmp, &target).await
    };
    write
        .await
        .map_err(|e| ApiError::internal(format!("storing the controller at {}: {e}", target.display())))?;
    let row = ControllerRow {
        hash: hash.clone(),
        name: done.controller.name.clone(),
        description: done.controller.description.clone(),
        source: done.json.clone(),
        file,
        analysis_json: None,
        created_at: now_ms(),
    };
    let (stored, created) = app.store.put_controller(&row).await?;
    app.store.ensure_controller_state(&stored.hash, &stored.name, "draft", now_ms()).await?;
    let controller = resolve(&app.store, &stored.hash).await?;
    let status = if created { StatusCode::CREATED } else { StatusCode::OK };
    Ok((
        status,
        Json(DesignResponse {
            url: format!("/api/v1/controllers/{}", stored.hash),
            controller,
            summary: done.summary,
            curves: done.curves,
            created,
        }),
    ))
}
