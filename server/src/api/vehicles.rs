//! `GET /api/v1/vehicles` and `GET /api/v1/vehicles/{name}`: the vehicle presets a scenario may name.

#[allow(unused_imports)]
use crate::error::Problem;
use crate::error::{ApiError, ApiResult};
use axum::Json;
use axum::extract::Path;
use runner::vehicle::VehicleConfig;
use serde_json::{Value, json};

/// The vehicle presets a scenario may name.
#[utoipa::path(get, path = "/api/v1/vehicles", operation_id = "vehicles_list", tag = "models", responses((status = 200, description = "the vehicle presets", body = Object), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn list() -> ApiResult<Json<Value>> {
    let mut out = Vec::new();
    for name in VehicleConfig::preset_names() {
        let v = VehicleConfig::preset(name).map_err(|e| ApiError::internal(e.to_string()))?;
        out.push(json!({"name": name, "speed_m_s": v.speed, "url": format!("/api/v1/vehicles/{name}")}));
    }
    Ok(Json(json!({"vehicles": out})))
}

/// One vehicle preset in full.
#[utoipa::path(get, path = "/api/v1/vehicles/{name}", operation_id = "vehicles_get", tag = "models", params(("name" = String, Path, description = "preset name")), responses((status = 200, description = "the preset", body = Object), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn get(Path(name): Path<String>) -> ApiResult<Json<Value>> {
    if !VehicleConfig::preset_names().any(|n| n == name) {
        let known: Vec<_> = VehicleConfig::preset_names().collect();
        return Err(ApiError::not_found(format!("no vehicle preset '{name}' (known: {})", known.join(", "))));
    }
    let v = VehicleConfig::preset(&name).map_err(|e| ApiError::internal(e.to_string()))?;
    Ok(Json(json!({"name": name, "config": v})))
}
