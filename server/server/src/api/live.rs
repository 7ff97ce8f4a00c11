//! `GET /api/v1/live`: the WebSocket of status events and run telemetry (see `crate::live`).

use super::{query, within};
use crate::App;
use crate::error::{ApiError, ApiResult, Problem};
use crate::live::{RunLookup, Want, connection};
use api::LiveQuery;
use axum::extract::rejection::QueryRejection;
use axum::extract::ws::WebSocketUpgrade;
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::{Query, State};
use axum::response::Response;
use std::sync::Arc;

/// Largest message a client may send, bytes (they are small subscription requests).
const CLIENT_MESSAGE_MAX: usize = 64 * 1024;

/// The live WebSocket: status changes and run telemetry (subscribe on connect or by
/// message). A WebSocket upgrade (RFC 6455): connect with `ws://HOST/api/v1/live`; plain HTTP gets 400.
#[utoipa::path(get, path = "/api/v1/live", operation_id = "live_upgrade", tag = "live", params(LiveQuery, ("Upgrade" = String, Header, description = "`websocket`"), ("Connection" = String, Header, description = "`Upgrade`"), ("Sec-WebSocket-Version" = String, Header, description = "`13`"), ("Sec-WebSocket-Key" = String, Header, description = "a random 16-byte value, base64")), responses((status = 101, description = "switching to the WebSocket: JSON messages `subscribed`, `status`, `telemetry`, `end`, `error`"), (status = 400, description = "not a WebSocket request, or a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn upgrade(
    State(app): State<App>,
    revoked: Option<axum::Extension<crate::revocation::Revoked>>,
    q: Result<Query<LiveQuery>, QueryRejection>,
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> ApiResult<Response> {
    let q = query(q)?;
    let mut initial = Vec::new();
    if q.status == Some(true) {
        initial.push(Want::Status);
    }
    let rate_hz = within("rate_hz", q.rate_hz, f64::MIN_POSITIVE, app.hub.max_rate_hz)?;
    if let Some(run) = within("run", q.run, 1, api::ID_MAX)? {
        initial.push(Want::Telemetry { run, rate_hz });
    } else if rate_hz.is_some() {
        return Err(ApiError::invalid("rate_hz goes with run=ID"));
    }
    let max_subscriptions = app.config.limits.ws_subscriptions;
    if initial.len() > max_subscriptions {
        return Err(ApiError::new(
            axum::http::StatusCode::BAD_REQUEST,
            "too_many_subscriptions",
            format!("at most {max_subscriptions} subscriptions per connection (limits.ws_subscriptions)"),
        ));
    }
    let ws = ws
        .map_err(|e| ApiError::invalid(format!("{e}: /api/v1/live speaks WebSocket (connect with ws://)")))?;
    let store = app.store.clone();
    let lookup: RunLookup = Arc::new(move |id| {
        let store = store.clone();
        Box::pin(async move { store.run(id).await.ok().flatten().map(|r| r.status()) })
    });
    let hub = app.hub.clone();
    let revoked = revoked.map(|r| Box::pin(r.0.wait()) as live::Revoked);
    Ok(ws
        .max_message_size(CLIENT_MESSAGE_MAX)
        .on_upgrade(move |socket| connection(socket, hub, lookup, initial, max_subscriptions, revoked)))
}
