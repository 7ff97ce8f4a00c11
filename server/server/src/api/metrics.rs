//! `GET /metrics`: the Prometheus text exposition (see `crate::metrics`).

use crate::App;
use crate::error::ApiResult;
#[allow(unused_imports)]
use crate::error::Problem;
use axum::extract::State;
use axum::http::header;
use axum::response::IntoResponse;

/// Prometheus metrics: queue depth, runs by status and verdict, run durations, loop overruns, live clients, dropped frames.
#[utoipa::path(get, path = "/metrics", operation_id = "metrics_get", tag = "server", responses((status = 200, description = "Prometheus text format", body = api::TextFile, content_type = "text/plain; version=0.0.4"), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn get(State(app): State<App>) -> ApiResult<impl IntoResponse> {
    let q = app.queue.snapshot();
    let runs = app.store.run_counts().await?;
    let text = crate::metrics::render(&crate::metrics::Gauges {
        queued: q.queued.len(),
        running: q.running.len(),
        sim_slots: q.sim_slots,
        runs,
        controllers: app.store.controller_state_counts().await?,
        live: app.hub.counters.read(),
        agents: app.agents.polls(),
    });
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")], text))
}
