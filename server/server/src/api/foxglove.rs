//! `GET /api/v1/foxglove`: the Foxglove WebSocket protocol (see `crate::foxglove`).

use super::query;
use crate::App;
#[allow(unused_imports)]
use crate::error::Problem;
use crate::error::{ApiError, ApiResult};
use crate::foxglove::{SUBPROTOCOL, connection};
use api::FoxgloveQuery;
use axum::extract::rejection::QueryRejection;
use axum::extract::ws::WebSocketUpgrade;
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::{Query, State};
use axum::response::Response;

/// Largest message a client may send, bytes (subscribe and unsubscribe requests).
const CLIENT_MESSAGE_MAX: usize = 64 * 1024;

/// The Foxglove WebSocket (`foxglove.websocket.v1`): every running run's `/run/ID/sample`,
/// `/run/ID/prediction` and `/run/ID/events`, and the same of the current run under `/current/`.
#[utoipa::path(get, path = "/api/v1/foxglove", operation_id = "foxglove_upgrade", tag = "live", params(FoxgloveQuery), responses((status = 101, description = "switching to the WebSocket, subprotocol foxglove.websocket.v1"), (status = 400, description = "not a WebSocket request, or the client did not offer foxglove.websocket.v1", body = Problem), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn upgrade(
    State(app): State<App>,
    revoked: Option<axum::Extension<crate::revocation::Revoked>>,
    q: Result<Query<FoxgloveQuery>, QueryRejection>,
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> ApiResult<Response> {
    query(q)?; // only the access token, already checked by the auth middleware
    let ws = ws.map_err(|e| {
        ApiError::invalid(format!(
            "{e}: /api/v1/foxglove speaks the Foxglove WebSocket protocol (connect with ws://)"
        ))
    })?;
    let offered = ws.requested_protocols().any(|p| p.as_bytes() == SUBPROTOCOL.as_bytes());
    if !offered {
        return Err(ApiError::invalid(format!(
            "the client must offer the WebSocket subprotocol {SUBPROTOCOL} (Sec-WebSocket-Protocol)"
        )));
    }
    let fox = app.hub.fox.clone();
    let shutdown = app.hub.shutdown_signal();
    let rate_hz = app.hub.default_rate_hz;
    let max_subscriptions = app.config.limits.ws_subscriptions;
    let revoked = revoked.map(|r| Box::pin(r.0.wait()) as live::Revoked);
    Ok(ws
        .protocols([SUBPROTOCOL])
        .max_message_size(CLIENT_MESSAGE_MAX)
        .on_upgrade(move |socket| connection(socket, fox, shutdown, rate_hz, max_subscriptions, revoked)))
}
