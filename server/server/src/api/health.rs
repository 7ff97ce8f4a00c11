//! `GET /api/v1/health`: the server is up, which version and schema it runs, and the queue's
//! size; `GET /api/v1/meta`: the API's closed lists (statuses, verdicts, roles …) and
//! the metric catalogue.

use crate::App;
use crate::error::{ApiResult, Problem};
use api::{Health, Meta};
use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;

/// The server is up: version, schema version, queue size; 503 with status `shutting_down`
/// once a stop has begun (it takes no new runs then).
#[utoipa::path(get, path = "/api/v1/health", operation_id = "health_get", tag = "server", responses((status = 200, description = "up: version, schema, queue size", body = Health), (status = 503, description = "shutting down: the same body with status `shutting_down`", body = Health)), security(()))]
pub(super) async fn get(State(app): State<App>) -> ApiResult<(StatusCode, Json<Health>)> {
    let schema = app.store.schema_version().await?;
    let q = app.queue.snapshot();
    let stopping = app.queue.is_shutting_down();
    let code = if stopping { StatusCode::SERVICE_UNAVAILABLE } else { StatusCode::OK };
    Ok((
        code,
        Json(Health {
            status: if stopping { "shutting_down" } else { "ok" }.into(),
            version: env!("CARGO_PKG_VERSION").into(),
            schema_version: schema,
            queued: q.queued.len() as i64,
            running: q.running.len() as i64,
            sim_slots: q.sim_slots as i64,
        }),
    ))
}

/// The API's closed lists: run statuses (and the final ones), verdicts, backends, roles,
/// orders, suite statuses, the largest page and the metric catalogue; what a client offers
/// as choices and how it names a metric.
#[utoipa::path(get, path = "/api/v1/meta", operation_id = "meta_get", tag = "server", responses((status = 200, description = "the API's closed lists", body = Meta), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn meta() -> Json<Meta> {
    let metrics = plan::METRIC_NAMES
        .iter()
        .map(|m| api::MetricDescription {
            name: m.name.into(),
            label: m.label.into(),
            unit: m.unit.into(),
            symbol: m.symbol().into(),
            count: m.is_count(),
            description: m.description.into(),
        })
        .collect();
    Json(Meta { metrics, ..Meta::current(env!("CARGO_PKG_VERSION")) })
}
