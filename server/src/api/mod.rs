//! The REST API, versioned under `/api/v1`, one file per resource. Handlers are thin:
//! they parse and check the request, call the store, the queue or the runner, and shape
//! the JSON. Every problem is an [`ApiError`]; unknown routes and methods too.

mod campaigns;
mod controllers;
mod health;
mod live;
mod queue;
mod runs;
mod scenarios;
mod suites;
mod vehicles;

use crate::App;
use crate::error::{ApiError, ApiResult};
use crate::store::Page;
use axum::Router;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{DefaultBodyLimit, Path, Query};
use axum::http::StatusCode;
use axum::response::{Html, IntoResponse};
use axum::routing::{get, post};
use std::collections::HashMap;

pub(crate) use runs::details as run_details;

/// The landing page: how to submit a first scenario.
const INDEX_HTML: &str = include_str!("../../../web-ui/index.html");

/// Default and largest page sizes of lists.
const PAGE_DEFAULT: i64 = 50;
const PAGE_MAX: i64 = 1000;

/// Every route of the server.
pub fn router(app: App) -> Router {
    let limit = app.config.body_limit_bytes;
    Router::new()
        .route("/", get(index))
        .route("/api/v1/health", get(health::get))
        .route("/api/v1/scenarios", get(scenarios::list).post(scenarios::create))
        .route("/api/v1/scenarios/{id}", get(scenarios::get))
        .route("/api/v1/validate", post(scenarios::validate))
        .route("/api/v1/runs", get(runs::list).post(runs::submit))
        .route("/api/v1/runs/{id}", get(runs::get))
        .route("/api/v1/runs/{id}/cancel", post(runs::cancel))
        .route("/api/v1/runs/{id}/mcap", get(runs::mcap))
        .route("/api/v1/runs/{id}/csv", get(runs::csv))
        .route("/api/v1/campaigns", get(campaigns::list))
        .route("/api/v1/campaigns/{id}", get(campaigns::get))
        .route("/api/v1/vehicles", get(vehicles::list))
        .route("/api/v1/vehicles/{name}", get(vehicles::get))
        .route("/api/v1/controllers", get(controllers::list).post(controllers::upload))
        .route("/api/v1/controllers/{id}", get(controllers::get))
        .route("/api/v1/queue", get(queue::get))
        .route("/api/v1/live", get(live::upgrade))
        .route("/api/v1/suites", get(suites::list).post(suites::create))
        .route("/api/v1/suites/{id}", get(suites::get))
        .route("/api/v1/test/clock", get(suites::clock_get).post(suites::clock_post))
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(limit))
        .with_state(app)
}

async fn index() -> Html<&'static str> {
    Html(INDEX_HTML)
}

async fn not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::not_found(format!("no route {}; the API is under /api/v1 (see / for a start)", uri.path()))
}

async fn method_not_allowed(method: axum::http::Method, uri: axum::http::Uri) -> impl IntoResponse {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        format!("{method} is not allowed on {}", uri.path()),
    )
}

/// A path segment that must be a run, scenario or campaign id.
pub(crate) fn id_of(path: Result<Path<String>, PathRejection>, what: &str) -> ApiResult<i64> {
    let Path(raw) = path.map_err(|e| ApiError::invalid(format!("{what} id: {e}")))?;
    raw.parse::<i64>()
        .ok()
        .filter(|id| *id > 0)
        .ok_or_else(|| ApiError::invalid(format!("{what} id must be a positive integer, got '{raw}'")))
}

/// The query string's parameters; each is taken by name, and any left over is an error
/// (so a misspelt filter never silently matches everything).
pub(crate) struct Params(HashMap<String, String>);

impl Params {
    pub(crate) fn from(q: Result<Query<HashMap<String, String>>, QueryRejection>) -> ApiResult<Self> {
        let Query(map) = q.map_err(|e| ApiError::invalid(format!("query string: {e}")))?;
        Ok(Self(map))
    }

    pub(crate) fn text(&mut self, name: &str) -> Option<String> {
        self.0.remove(name).filter(|v| !v.is_empty())
    }

    pub(crate) fn int(&mut self, name: &str) -> ApiResult<Option<i64>> {
        match self.text(name) {
            None => Ok(None),
            Some(v) => v.parse::<i64>().map(Some).map_err(|_| {
                ApiError::invalid(format!("query parameter {name} must be an integer, got '{v}'"))
            }),
        }
    }

    pub(crate) fn time(&mut self, name: &str) -> ApiResult<Option<i64>> {
        match self.text(name) {
            None => Ok(None),
            Some(v) => crate::clock::parse_time(&v)
                .map(Some)
                .map_err(|e| ApiError::invalid(format!("query parameter {name}: {e}"))),
        }
    }

    /// `limit` (1..=1000, default 50) and `offset` (>= 0).
    pub(crate) fn page(&mut self) -> ApiResult<Page> {
        let limit = self.int("limit")?.unwrap_or(PAGE_DEFAULT);
        let offset = self.int("offset")?.unwrap_or(0);
        if !(1..=PAGE_MAX).contains(&limit) {
            return Err(ApiError::invalid(format!("limit must be 1 to {PAGE_MAX}, got {limit}")));
        }
        if offset < 0 {
            return Err(ApiError::invalid(format!("offset must be >= 0, got {offset}")));
        }
        Ok(Page { limit, offset })
    }

    /// A query string of `limit` and `offset` only.
    pub(crate) fn page_only(q: Result<Query<HashMap<String, String>>, QueryRejection>) -> ApiResult<Page> {
        let mut p = Self::from(q)?;
        let page = p.page()?;
        p.done(&["limit", "offset"])?;
        Ok(page)
    }

    /// Rejects parameters nobody took.
    pub(crate) fn done(self, known: &[&str]) -> ApiResult<()> {
        let mut left: Vec<&String> = self.0.keys().collect();
        if left.is_empty() {
            return Ok(());
        }
        left.sort();
        let left: Vec<&str> = left.iter().map(|s| s.as_str()).collect();
        Err(ApiError::invalid(format!(
            "unknown query parameter {} (known: {})",
            left.join(", "),
            if known.is_empty() { "none".to_string() } else { known.join(", ") }
        )))
    }
}

/// A page of a list as JSON: the items, the total and where the next page starts.
pub(crate) fn paged(key: &str, items: Vec<serde_json::Value>, total: i64, page: Page) -> serde_json::Value {
    let next = page.offset + items.len() as i64;
    serde_json::json!({
        key: items,
        "total": total,
        "limit": page.limit,
        "offset": page.offset,
        "next_offset": (next < total).then_some(next),
    })
}

/// A stored JSON text as a value (`null` when it does not parse).
pub(crate) fn json_text(s: &str) -> serde_json::Value {
    serde_json::from_str(s).unwrap_or(serde_json::Value::Null)
}
