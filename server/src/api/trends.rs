//! `GET /api/v1/trends?scenario=NAME&metric=NAME`: one metric of a scenario across its
//! finished runs, oldest first, plus the metric names the scenario's runs recorded (the
//! page's choice list).

use super::query;
use crate::App;
use crate::clock::rfc3339;
use crate::error::{ApiResult, Problem};
use api::{TrendPoint, Trends, TrendsQuery, Verdict};
use axum::Json;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};

#[utoipa::path(get, path = "/api/v1/trends", operation_id = "trends_get", tag = "runs", params(TrendsQuery), responses((status = 200, description = "the metric across the scenario's runs", body = Trends), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn get(
    State(app): State<App>,
    q: Result<Query<TrendsQuery>, QueryRejection>,
) -> ApiResult<Json<Trends>> {
    let TrendsQuery { scenario, metric } = query(q)?;
    // No stored name holds a NUL byte (PostgreSQL's text cannot): nothing matches.
    if scenario.contains('\0') || metric.as_deref().is_some_and(|m| m.contains('\0')) {
        return Ok(Json(Trends { scenario, metric, metrics: Vec::new(), points: Vec::new() }));
    }
    let metrics = app.store.trend_metrics(&scenario).await?;
    let points = match &metric {
        None => Vec::new(),
        Some(m) => app
            .store
            .trend(&scenario, m)
            .await?
            .iter()
            .map(|p| TrendPoint {
                t: rfc3339(p.finished_at),
                run_id: p.run_id,
                value: p.value,
                verdict: p.verdict.as_deref().and_then(Verdict::parse),
            })
            .collect(),
    };
    Ok(Json(Trends { scenario, metric, metrics, points }))
}
