//! Vehicles: the presets and the stored, versioned ones (`GET /api/v1/vehicles`), one
//! vehicle (`GET /api/v1/vehicles/{name}`, `name@N` for a version), upload
//! (`POST /api/v1/vehicles`, the TOML file as the body) and identification from stored
//! runs (`POST /api/v1/identify {"runs": [ids], "vehicle"?, "name"?}`).

use super::views;
use crate::App;
use crate::clock::now_ms;
use crate::error::{ApiError, ApiJson, ApiResult, Problem, body_error};
use crate::store::{NewVehicle, VehicleRow};
use api::{IdentifyRequest, Origin, VehicleDetails, VehicleItem, VehicleList, VehicleStored, VehicleUpload};
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use model::vehicle::VehicleConfig;
use serde_json::Value;

fn preset_item(name: &str, speed_m_s: Option<f64>) -> VehicleItem {
    VehicleItem {
        name: name.to_string(),
        origin: Origin::Preset,
        speed_m_s,
        version: None,
        reference: None,
        hash: None,
        created_at: None,
        url: format!("/api/v1/vehicles/{name}"),
    }
}

#[utoipa::path(get, path = "/api/v1/vehicles", operation_id = "vehicles_list", tag = "models", responses((status = 200, description = "presets and stored vehicles", body = VehicleList), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn list(State(app): State<App>) -> ApiResult<Json<VehicleList>> {
    let mut vehicles = Vec::new();
    for name in VehicleConfig::preset_names() {
        let v = VehicleConfig::preset(name).map_err(|e| ApiError::internal(e.to_string()))?;
        vehicles.push(preset_item(name, Some(v.speed)));
    }
    vehicles.extend(app.store.list_vehicles().await?.iter().map(views::stored_vehicle));
    Ok(Json(VehicleList { vehicles }))
}

#[utoipa::path(get, path = "/api/v1/vehicles/{name}", operation_id = "vehicles_get", tag = "models", params(("name" = String, Path, description = "preset name, stored name or name@version")), responses((status = 200, description = "the vehicle", body = VehicleDetails), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn get(State(app): State<App>, Path(name): Path<String>) -> ApiResult<Json<VehicleDetails>> {
    let config_json =
        |c: &VehicleConfig| serde_json::to_value(c).map_err(|e| ApiError::internal(e.to_string()));
    if VehicleConfig::preset_names().any(|n| n == name) {
        let v = VehicleConfig::preset(&name).map_err(|e| ApiError::internal(e.to_string()))?;
        let config = config_json(&v)?;
        return Ok(Json(VehicleDetails {
            item: preset_item(&name, None),
            config,
            source: None,
            provenance: None,
        }));
    }
    let row = app.store.vehicle(&name).await?.ok_or_else(|| {
        let known: Vec<_> = VehicleConfig::preset_names().collect();
        ApiError::not_found(format!(
            "no vehicle '{name}': neither a preset (known: {}) nor a stored vehicle (name or name@version)",
            known.join(", ")
        ))
    })?;
    let config =
        VehicleConfig::from_toml(&row.source, &row.name).map_err(|e| ApiError::internal(e.to_string()))?;
    Ok(Json(VehicleDetails {
        item: views::stored_vehicle(&row),
        config: config_json(&config)?,
        source: Some(row.source.clone()),
        provenance: row.provenance_json.as_deref().map(crate::api::json_text),
    }))
}

/// Validates a vehicle TOML text: it parses, builds and does not shadow a preset.
fn check(text: &str) -> ApiResult<VehicleConfig> {
    let invalid = |m: String| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_vehicle", m);
    let c = VehicleConfig::from_toml(text, "the uploaded vehicle")
        .and_then(|c| c.build().map(|_| c))
        .map_err(|e| invalid(format!("the vehicle is not valid: {e}")))?;
    let ok_chars = c.name.chars().all(|ch| ch.is_ascii_alphanumeric() || matches!(ch, '-' | '_' | '.'));
    if c.name.is_empty() || c.name.len() > 100 || !ok_chars || c.name.starts_with('.') {
        return Err(invalid(format!(
            "vehicle name '{}' must be 1 to 100 letters, digits, '-', '_' or '.' (not starting with '.')",
            c.name
        )));
    }
    if VehicleConfig::preset_names().any(|n| n == c.name) {
        return Err(invalid(format!(
            "'{}' is a preset's name: give the stored vehicle another name",
            c.name
        )));
    }
    Ok(c)
}

/// Writes the TOML under the data folder (content-addressed) and adds the next version.
async fn store(
    app: &App,
    c: &VehicleConfig,
    text: &str,
    origin: &str,
    provenance: Option<String>,
) -> ApiResult<(VehicleRow, bool)> {
    let hash = model::hash::source_hash(text);
    let file = format!("vehicles/{}.toml", hash.replace(':', "-"));
    let path = app.config.data.join(&file);
    let write = async {
        tokio::fs::create_dir_all(app.config.data.join("vehicles")).await?;
        let tmp = path.with_extension("toml.tmp");
        tokio::fs::write(&tmp, text).await?;
        tokio::fs::rename(&tmp, &path).await
    };
    write.await.map_err(|e| ApiError::internal(format!("storing the vehicle at {}: {e}", path.display())))?;
    let new = NewVehicle {
        name: c.name.clone(),
        hash,
        source: text.to_string(),
        file,
        origin: origin.into(),
        provenance_json: provenance,
        created_at: now_ms(),
    };
    Ok(app.store.put_vehicle(&new).await?)
}

/// Stores an uploaded vehicle file; 201 with a new version, 200 when it equals the newest.
#[utoipa::path(post, path = "/api/v1/vehicles", operation_id = "vehicles_upload", tag = "models", request_body(description = "the vehicle TOML file, as text or in JSON", content((String = "text/plain"), (VehicleUpload = "application/json"))), responses((status = 201, description = "stored as a new version", body = VehicleStored), (status = 200, description = "same as the newest version", body = VehicleStored), (status = 400, description = "a bad body", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 413, description = "the body is too large", body = Problem), (status = 422, description = "the vehicle is not valid", body = Problem)))]
pub(super) async fn upload(
    State(app): State<App>,
    headers: axum::http::HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult<(StatusCode, Json<VehicleStored>)> {
    let body = body.map_err(body_error)?;
    let json = headers.get(axum::http::header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).is_some_and(|v| {
        v.split(';').next().is_some_and(|m| m.trim().eq_ignore_ascii_case("application/json"))
    });
    let text = if json {
        let upload: VehicleUpload = serde_json::from_slice(&body).map_err(|e| {
            ApiError::invalid(format!("a JSON vehicle is {{\"source\": \"<the TOML file>\"}}: {e}"))
        })?;
        upload.source
    } else {
        String::from_utf8(body.to_vec()).map_err(|_| ApiError::invalid("the vehicle file is not UTF-8"))?
    };
    let c = check(&text)?;
    let (row, created) = store(&app, &c, &text, "uploaded", None).await?;
    let out =
        VehicleStored { item: views::stored_vehicle(&row), created, identification: None, source: None };
    Ok((if created { StatusCode::CREATED } else { StatusCode::OK }, Json(out)))
}

/// Identifies a vehicle from stored runs' recordings and stores it as the next version of
/// its name (default: the base's name + `-identified`).
#[utoipa::path(post, path = "/api/v1/identify", operation_id = "vehicles_identify", tag = "models", request_body = IdentifyRequest, responses((status = 201, description = "the identified vehicle, stored", body = VehicleStored), (status = 200, description = "same as the newest version", body = VehicleStored), (status = 400, description = "a bad body", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 404, description = "no such run or vehicle", body = Problem), (status = 409, description = "a run has no complete recording", body = Problem), (status = 413, description = "the body is too large", body = Problem), (status = 422, description = "the data cannot be identified", body = Problem)))]
pub(super) async fn identify(
    State(app): State<App>,
    ApiJson(req): ApiJson<IdentifyRequest>,
) -> ApiResult<(StatusCode, Json<VehicleStored>)> {
    let ids: Vec<i64> = req.runs.iter().map(|r| r.0).collect();
    let distinct: std::collections::BTreeSet<i64> = ids.iter().copied().collect();
    if ids.is_empty() || ids.len() > 100 || ids.iter().any(|id| !(1..=api::ID_MAX).contains(id)) {
        return Err(ApiError::invalid("`runs` must be 1 to 100 run ids (positive integers)"));
    }
    if distinct.len() != ids.len() {
        return Err(ApiError::invalid("`runs` names a run more than once"));
    }
    let mut files = Vec::with_capacity(ids.len());
    for id in &ids {
        app.store.run(*id).await?.ok_or_else(|| ApiError::not_found(format!("no run {id}")))?;
        let a = app.store.artifacts(*id).await?.into_iter().rev().find(|a| a.kind == "mcap" && a.complete);
        let a = a.ok_or_else(|| {
            ApiError::conflict("not_ready", format!("run {id} has no complete recording to identify from"))
        })?;
        files.push(app.config.data.join(a.path));
    }
    // The base: a preset or a stored vehicle (its file), else the vehicle the first run flew.
    let base = match req.vehicle.as_deref() {
        None => None,
        Some(v) if VehicleConfig::preset_names().any(|n| n == v) => Some(v.to_string()),
        Some(v) => match app.store.vehicle(v).await? {
            Some(row) => Some(app.config.data.join(&row.file).display().to_string()),
            None => {
                return Err(ApiError::not_found(format!(
                    "vehicle '{v}' is neither a preset nor a stored vehicle"
                )));
            }
        },
    };
    let name = req.name.clone();
    let outcome = tokio::task::spawn_blocking(move || {
        let id = identify::identify(&files, base.as_deref(), &identify::Options::default())?;
        let (_, text) = identify::fitted_vehicle(&id, name.as_deref())?;
        Ok::<_, identify::Error>((id, text))
    })
    .await
    .map_err(|e| ApiError::internal(format!("the identification failed unexpectedly: {e}")))?;
    let (id, text) = outcome.map_err(|e| {
        ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "identification_failed",
            format!("identification: {e}"),
        )
    })?;
    let c = check(&text)?;
    let mut provenance = serde_json::to_value(&id).map_err(|e| ApiError::internal(e.to_string()))?;
    if let Some(o) = provenance.as_object_mut() {
        o.insert("run_ids".into(), Value::from(ids));
    }
    let (row, created) = store(&app, &c, &text, "identified", Some(provenance.to_string())).await?;
    let out = VehicleStored {
        item: views::stored_vehicle(&row),
        created,
        identification: Some(provenance),
        source: Some(text),
    };
    Ok((if created { StatusCode::CREATED } else { StatusCode::OK }, Json(out)))
}
