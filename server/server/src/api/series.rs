//! `GET /api/v1/runs/{id}/series?rate_hz=R`: a run's recorded samples and its nonlinear
//! prediction, decimated to R Hz (default 50), as columns of numbers for the dashboard's
//! plots (paper Figs. 13–15). Read from the run's MCAP with `record::read`.

use super::runs::recording;
use super::{id_of, query};
use crate::App;
use crate::error::{ApiError, ApiResult, Problem};
use api::{Series, SeriesEvent, SeriesQuery};
use axum::Json;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use record::{CHANNELS, ChannelDef, Kind, Logged, Recording};
use serde_json::Value;
use std::collections::BTreeMap;

/// Rate a series is decimated to when none is asked for, Hz.
const DEFAULT_RATE_HZ: f64 = 50.0;
/// Highest rate a series may ask for, Hz (the recorder's rate is the real ceiling).
const MAX_RATE_HZ: f64 = 1000.0;

/// The messages kept at `rate_hz`: the first, then each at least a period after the last kept.
fn decimate(msgs: &[Logged], rate_hz: f64) -> Vec<&Logged> {
    let period_ns = 1e9 / rate_hz;
    let mut next = f64::NEG_INFINITY;
    let mut out = Vec::new();
    for m in msgs {
        let t = m.log_time_ns as f64;
        if t + 1.0 >= next {
            out.push(m);
            next = t + period_ns;
        }
    }
    out
}

/// Columns `t_s` and every float and flag (as 0/1) field, `null` where not finite.
fn columns(msgs: &[&Logged], fields: &[record::Field]) -> BTreeMap<String, Vec<Option<f64>>> {
    let mut out = BTreeMap::new();
    out.insert("t_s".into(), msgs.iter().map(|m| Some(m.log_time_ns as f64 / 1e9)).collect());
    for f in fields.iter().filter(|f| f.kind != Kind::Integer) {
        let col: Vec<Option<f64>> = msgs
            .iter()
            .map(|m| match (f.kind, m.value.get(f.name)) {
                (Kind::Boolean, Some(Value::Bool(b))) => Some(f64::from(u8::from(*b))),
                (_, Some(Value::Number(n))) => n.as_f64().filter(|x| x.is_finite()),
                _ => None,
            })
            .collect();
        out.insert(f.name.into(), col);
    }
    out
}

fn series(rec: &Recording, rate_hz: f64, run: i64) -> Series {
    // CHANNELS is [sample, prediction] in channel-id order.
    let [sample_def, prediction_def]: &[ChannelDef; 2] = &CHANNELS;
    let sample = decimate(rec.topic(sample_def.topic), rate_hz);
    let prediction = decimate(rec.topic(prediction_def.topic), rate_hz);
    let events = rec
        .topic(record::EVENTS_TOPIC)
        .iter()
        .map(|m| SeriesEvent {
            t_s: m.log_time_ns as f64 / 1e9,
            message: m.value.get("message").cloned().unwrap_or(Value::Null),
        })
        .collect();
    Series {
        run,
        rate_hz,
        complete: rec.complete,
        sample: columns(&sample, sample_def.fields),
        prediction: columns(&prediction, prediction_def.fields),
        events,
    }
}

#[utoipa::path(get, path = "/api/v1/runs/{id}/series", operation_id = "runs_series", tag = "runs", params(("id" = i64, Path, description = "run id", minimum = 1, maximum = 9_007_199_254_740_991_i64), SeriesQuery), responses((status = 200, description = "the samples and the prediction as columns", body = Series), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem), (status = 409, description = "the run has not ended", body = Problem)))]
pub(super) async fn get(
    State(app): State<App>,
    path: Result<Path<String>, PathRejection>,
    q: Result<Query<SeriesQuery>, QueryRejection>,
) -> ApiResult<Json<Series>> {
    let id = id_of(path, "run")?;
    let rate_hz = match query(q)?.rate_hz {
        None => DEFAULT_RATE_HZ,
        Some(r) if r.is_finite() && r > 0.0 && r <= MAX_RATE_HZ => r,
        Some(r) => {
            return Err(ApiError::invalid(format!(
                "rate_hz must be a number in (0, {MAX_RATE_HZ}], got {r}"
            )));
        }
    };
    let (_, a) = recording(&app, id).await?;
    let file = app.config.data.join(&a.path);
    let out = tokio::task::spawn_blocking(move || -> ApiResult<Series> {
        let rec = record::read(&file)
            .map_err(|e| ApiError::internal(format!("reading run {id}'s recording: {e}")))?;
        Ok(series(&rec, rate_hz, id))
    })
    .await
    .map_err(|e| ApiError::internal(format!("reading the series failed: {e}")))??;
    Ok(Json(out))
}
