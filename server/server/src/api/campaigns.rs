//! `GET /api/v1/campaigns` and `GET /api/v1/campaigns/{id}`: the runs of a sweep, counted
//! by status and verdict (the runs themselves: `GET /api/v1/runs?campaign=ID`).

use super::{id_of, page, query, views};
use crate::App;
use crate::error::{ApiError, ApiResult, Problem};
use api::{Campaign, CampaignPage, PageQuery};
use axum::Json;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};

/// Sweeps, newest first, with their runs counted by status and verdict.
#[utoipa::path(get, path = "/api/v1/campaigns", operation_id = "campaigns_list", tag = "runs", params(PageQuery), responses((status = 200, description = "a page of campaigns", body = CampaignPage), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn list(
    State(app): State<App>,
    q: Result<Query<PageQuery>, QueryRejection>,
) -> ApiResult<Json<CampaignPage>> {
    let q = query(q)?;
    let page = page(q.limit, q.offset)?;
    let (rows, total) = app.store.list_campaigns(page).await?;
    Ok(Json(CampaignPage::new(rows.iter().map(views::campaign).collect(), total, page.limit, page.offset)))
}

/// One sweep with its runs counted by status and verdict.
#[utoipa::path(get, path = "/api/v1/campaigns/{id}", operation_id = "campaigns_get", tag = "runs", params(("id" = i64, Path, description = "campaign id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), responses((status = 200, description = "the campaign with its runs counted", body = Campaign), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn get(
    State(app): State<App>,
    path: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<Campaign>> {
    let id = id_of(path, "campaign")?;
    let c = app
        .store
        .campaign(id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("campaign {id} does not exist")))?;
    Ok(Json(views::campaign(&c)))
}
