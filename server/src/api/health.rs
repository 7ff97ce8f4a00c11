//! `GET /api/v1/health`: the server is up, which version and schema it runs, and the queue's
//! size; `GET /api/v1/meta`: the API's closed lists (statuses, verdicts, roles …).

use crate::App;
use crate::error::{ApiResult, Problem};
use api::{Health, Meta};
use axum::Json;
use axum::extract::State;

/// The server is up: version, schema version, queue size.
#[utoipa::path(get, path = "/api/v1/health", operation_id = "health_get", tag = "server", responses((status = 200, description = "up: version, schema, queue size", body = Health)), security(()))]
pub(super) async fn get(State(app): State<App>) -> ApiResult<Json<Health>> {
    let schema = app.store.schema_version().await?;
    let q = app.queue.snapshot();
    Ok(Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        schema_version: schema,
        queued: q.queued.len() as i64,
        running: q.running.len() as i64,
        sim_slots: q.sim_slots as i64,
    }))
}

/// The API's closed lists: run statuses (and the final ones), verdicts, backends, roles,
/// orders, suite statuses, the largest page; what a client offers as choices.
#[utoipa::path(get, path = "/api/v1/meta", operation_id = "meta_get", tag = "server", responses((status = 200, description = "the API's closed lists", body = Meta), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn meta() -> Json<Meta> {
    Json(Meta::current(env!("CARGO_PKG_VERSION")))
}
