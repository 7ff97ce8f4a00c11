//! `GET /api/v1/campaigns/{id}/stats`: a sweep's statistics — every metric's mean, standard
//! deviation, extremes, 5/50/95th percentiles and histogram, every check's pass fraction
//! with its 95% Wilson interval. Stored with the campaign when its last run ends; while runs
//! are still pending, computed from those that have ended (`complete: false`).

use super::id_of;
use crate::App;
#[allow(unused_imports)]
use crate::error::Problem;
use crate::error::{ApiError, ApiResult};
use axum::Json;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use campaign::stats::{CampaignStats, stats_of};
use serde::{Deserialize, Serialize};

/// The statistics of one campaign.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CampaignStatsResponse {
    /// The campaign's id.
    #[schema(minimum = 1)]
    pub campaign: i64,
    /// Every run has ended and these are the stored statistics; false: the runs ended so far.
    pub complete: bool,
    pub stats: CampaignStats,
}

/// A sweep's statistics over its runs.
#[utoipa::path(get, path = "/api/v1/campaigns/{id}/stats", operation_id = "campaigns_stats", tag = "runs", params(("id" = i64, Path, description = "campaign id", minimum = 1, maximum = 9_007_199_254_740_991_i64)), responses((status = 200, description = "the campaign's statistics", body = CampaignStatsResponse), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem), (status = 404, description = "no such resource", body = Problem)))]
pub(super) async fn get(
    State(app): State<App>,
    path: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<CampaignStatsResponse>> {
    let id = id_of(path, "campaign")?;
    if app.store.campaign(id).await?.is_none() {
        return Err(ApiError::not_found(format!("campaign {id} does not exist")));
    }
    // Complete only with the campaign checks judged: a campaign whose last run ended a moment
    // ago has its statistics stored here if its run's end has not stored them yet.
    if let Some(text) = app.queue.settled_campaign_stats(id).await? {
        let stats = serde_json::from_str::<CampaignStats>(&text)
            .map_err(|e| ApiError::internal(format!("campaign {id}'s stored statistics do not read: {e}")))?;
        return Ok(Json(CampaignStatsResponse { campaign: id, complete: true, stats }));
    }
    let (runs, _) = app.store.campaign_observed(id).await?;
    let stats = tokio::task::spawn_blocking(move || stats_of(&runs))
        .await
        .map_err(|e| ApiError::internal(format!("the statistics failed: {e}")))?;
    Ok(Json(CampaignStatsResponse { campaign: id, complete: false, stats }))
}
