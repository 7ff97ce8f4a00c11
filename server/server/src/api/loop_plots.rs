//! `GET /api/v1/controllers/{name or hash}/analysis?vehicle=PRESET&points=N`: the loop
//! analysis of docs/model.md §10 as plot data (the paper's Fig. 11): |S| and |T| of the pitch-rate
//! loop and of the pitch loop against frequency, the spec's bounds as lines, and the margins.
//! The numbers come from `model::analysis`; this file only picks and shapes them.

use super::{query, within};
use crate::App;
use crate::error::{ApiError, ApiResult, Problem};
use api::{AnalysisQuery, LoopCurves, LoopPlot, SpecLine};
use axum::Json;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use model::analysis::{COMPLEMENTARY_ABOVE_HZ, Curves, SENSITIVITY_LOW_RAD_S};
use model::controller::Controller;
use serde_json::Value;
use std::f64::consts::TAU;

/// The spec's bounds on the loop shapes (docs/model.md §10, the paper's figures for its own
/// controller): |S| at low frequency, peak |S|, and |T| above `COMPLEMENTARY_ABOVE_HZ`.
const SPEC_SENSITIVITY_LOW_MAX: f64 = 0.04;
const SPEC_SENSITIVITY_PEAK_MAX: f64 = 2.5;
const SPEC_COMPLEMENTARY_HIGH_MAX: f64 = 0.15;
/// Points of the plotted curves when none is asked for, and the most (the sweep has 4000).
const DEFAULT_POINTS: i64 = api::POINTS_DEFAULT;
const MAX_POINTS: i64 = api::POINTS_MAX;
const _: () =
    assert!(MAX_POINTS as usize == model::analysis::SWEEP_POINTS, "the document's bound is the sweep");

fn pick(v: &[f64], idx: &[usize]) -> Vec<f64> {
    idx.iter().map(|&i| v[i]).collect()
}

fn curves(c: &Curves, idx: &[usize]) -> LoopCurves {
    LoopCurves {
        magnitude: pick(&c.magnitude, idx),
        phase_deg: pick(&c.phase_deg, idx),
        sensitivity: pick(&c.sensitivity, idx),
        complementary: pick(&c.complementary, idx),
    }
}

/// Why a loop analysis gave no plot.
#[derive(Debug, thiserror::Error)]
enum PlotError {
    #[error(transparent)]
    Runner(#[from] model::Error),
    #[error("the loop analysis gave no report")]
    NoReport,
}

async fn controller(app: &App, id: &str) -> ApiResult<Controller> {
    if Controller::preset_names().any(|n| n == id) {
        return Controller::preset(id).map_err(|e| ApiError::internal(e.to_string()));
    }
    let row = app.store.controller(id).await?.ok_or_else(|| {
        ApiError::not_found(format!(
            "no controller '{id}': neither a preset nor an uploaded controller's name or hash"
        ))
    })?;
    Controller::from_json(&row.source, &row.hash).map_err(|e| ApiError::internal(e.to_string()))
}

fn plot_data(c: &Controller, vehicle: &str, points: usize) -> Result<LoopPlot, PlotError> {
    let v = model::vehicle::Vehicle::load(vehicle)?;
    let a = model::report::Analysis::new(v, model::trim::TrimMode::Supported)
        .and_then(|a| a.with_controller(c, &super::controllers::loop_setup(c)))?;
    let Some(r) = &a.loop_report else { return Err(PlotError::NoReport) };
    let f = &r.response;
    let n = f.freq_rad_s.len();
    let step = n.div_ceil(points.max(2)).max(1);
    let mut idx: Vec<usize> = (0..n).step_by(step).collect();
    if n > 0 && idx.last() != Some(&(n - 1)) {
        idx.push(n - 1);
    }
    let freq_hz: Vec<f64> = idx.iter().map(|&i| f.freq_rad_s[i] / TAU).collect();
    let nyquist_hz = freq_hz.last().copied().unwrap_or(0.0);
    let low_hz = SENSITIVITY_LOW_RAD_S / TAU;
    let first = freq_hz.first().copied();
    let spec = vec![
        SpecLine {
            name: "|S| at low frequency".into(),
            curve: "sensitivity".into(),
            max: SPEC_SENSITIVITY_LOW_MAX,
            from_hz: first,
            to_hz: low_hz,
        },
        SpecLine {
            name: "peak |S|".into(),
            curve: "sensitivity".into(),
            max: SPEC_SENSITIVITY_PEAK_MAX,
            from_hz: first,
            to_hz: nyquist_hz,
        },
        SpecLine {
            name: format!("|T| above {COMPLEMENTARY_ABOVE_HZ} Hz"),
            curve: "complementary".into(),
            max: SPEC_COMPLEMENTARY_HIGH_MAX,
            from_hz: Some(COMPLEMENTARY_ABOVE_HZ),
            to_hz: nyquist_hz,
        },
    ];
    Ok(LoopPlot {
        controller: r.controller.clone(),
        controller_hash: r.controller_hash.clone(),
        vehicle: vehicle.to_string(),
        freq_hz,
        inner: curves(&f.inner, &idx),
        outer: curves(&f.outer, &idx),
        spec,
        report: serde_json::to_value(r).unwrap_or(Value::Null),
    })
}

#[utoipa::path(get, path = "/api/v1/controllers/{id}/analysis", operation_id = "controllers_analysis", tag = "models", params(("id" = String, Path, description = "name or content hash"), AnalysisQuery), responses((status = 200, description = "|S|, |T|, the spec lines and the margins", body = LoopPlot), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem), (status = 422, description = "the analysis failed", body = Problem)))]
pub(super) async fn get(
    State(app): State<App>,
    Path(id): Path<String>,
    q: Result<Query<AnalysisQuery>, QueryRejection>,
) -> ApiResult<Json<LoopPlot>> {
    let q = query(q)?;
    let vehicle = q.vehicle.unwrap_or_else(|| plan::DEFAULT_VEHICLE.to_string());
    let points = within("points", q.points, api::POINTS_MIN, MAX_POINTS)?.unwrap_or(DEFAULT_POINTS);
    super::controllers::check_vehicle(&vehicle)?;
    let c = controller(&app, &id).await?;
    tokio::task::spawn_blocking(move || plot_data(&c, &vehicle, points as usize))
        .await
        .map_err(|e| ApiError::internal(format!("the analysis failed unexpectedly: {e}")))?
        .map(Json)
        .map_err(|e| {
            ApiError::new(axum::http::StatusCode::UNPROCESSABLE_ENTITY, "analysis_failed", e.to_string())
        })
}
