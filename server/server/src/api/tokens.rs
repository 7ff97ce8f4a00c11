//! `GET /api/v1/me` (who the token is) and the operators' `/api/v1/tokens`: list, create
//! (the token is in the answer, once) and revoke. `hssv token` does the same on the data folder.

use super::views;
use crate::App;
use crate::auth::{Caller, create_token};
use crate::clock::now_ms;
use crate::error::{ApiError, ApiJson, ApiResult, Problem};
use api::{Me, NewToken, TokenCreated, TokenInfo, TokenList};
use axum::Json;
use axum::extract::{Extension, Path, State};
use axum::http::StatusCode;

/// Who the token is: name, role, and whether the server checks tokens.
#[utoipa::path(get, path = "/api/v1/me", operation_id = "tokens_me", tag = "access", responses((status = 200, description = "the caller's name and role", body = Me), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn me(Extension(caller): Extension<Caller>) -> Json<Me> {
    Json(caller.me())
}

/// Every token, revoked ones too (never the token itself). Operators.
#[utoipa::path(get, path = "/api/v1/tokens", operation_id = "tokens_list", tag = "access", responses((status = 200, description = "every token (never the token itself)", body = TokenList), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem)))]
pub(super) async fn list(State(app): State<App>) -> ApiResult<Json<TokenList>> {
    Ok(Json(TokenList { tokens: app.store.tokens().await?.iter().map(views::token).collect() }))
}

/// A new token for a role; the answer holds the token, shown this once. Operators.
#[utoipa::path(post, path = "/api/v1/tokens", operation_id = "tokens_create", tag = "access", request_body = NewToken, responses((status = 201, description = "the new token, shown this once", body = TokenCreated), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 409, description = "a live token has the name", body = Problem), (status = 422, description = "the body or script is wrong", body = Problem)))]
pub(super) async fn create(
    State(app): State<App>,
    ApiJson(req): ApiJson<NewToken>,
) -> ApiResult<(StatusCode, Json<TokenCreated>)> {
    let (row, token) = create_token(&app.store, req.role, req.name.as_deref()).await?;
    Ok((StatusCode::CREATED, Json(TokenCreated { info: views::token(&row), token })))
}

/// Revokes a live token by name or id: refused from the next request on, and its open
/// requests and connections end at once. Operators.
#[utoipa::path(delete, path = "/api/v1/tokens/{name}", operation_id = "tokens_revoke", tag = "access", params(("name" = String, Path, description = "token name or id")), responses((status = 200, description = "the revoked token", body = TokenInfo), (status = 401, description = "no valid token", body = Problem), (status = 403, description = "the role is too low", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn revoke(State(app): State<App>, Path(name): Path<String>) -> ApiResult<Json<TokenInfo>> {
    let row = app.store.revoke_token(&name, now_ms()).await?;
    let row = row.ok_or_else(|| ApiError::not_found(format!("no live token named (or with id) '{name}'")))?;
    app.revocations.revoke(row.id);
    Ok(Json(views::token(&row)))
}
