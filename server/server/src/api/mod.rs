//! The REST API, versioned under `/api/v1`, one file per resource. Handlers are thin:
//! they parse and check the request, call the store, the queue or the runner, and shape
//! the JSON. Every problem is an [`ApiError`]; unknown routes and methods too.

mod agents;
mod campaign_stats;
mod campaigns;
mod controllers;
mod foxglove;
mod health;
mod live;
mod loop_plots;
mod metrics;
mod promotion;
mod queue;
mod runs;
mod scenarios;
mod series;
mod sessions;
mod suites;
mod tokens;
mod trends;
mod vehicles;
mod web;

use crate::views;
pub(crate) use crate::views::json_text;

use crate::App;
use crate::error::{ApiError, ApiResult, Problem};
use crate::store::Page;
use axum::Router;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{DefaultBodyLimit, Path, Query};
use axum::http::StatusCode;
use axum::response::{Html, IntoResponse};
use axum::routing::get;
use serde::de::DeserializeOwned;
use std::sync::Arc;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// The dashboard page (its scripts are under `/ui/`, see `web.rs`), with how to submit a first scenario.
const INDEX_HTML: &str = include_str!("../../../../web-ui/index.html");
/// The interactive API page (self-contained: no CDN).
const API_HTML: &str = include_str!("../../../../web-ui/api.html");

/// The OpenAPI document's frame; the operations come from the handlers' `#[utoipa::path]`.
#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "hssv",
        description = "Hybrid simulation test system: scenarios, runs on the simulator or the rig, \
                       recordings, live telemetry. Roles: viewer reads; engineer also queues and \
                       cancels its own runs; operator also runs the rig, cancels any run, manages tokens."
    ),
    modifiers(&BearerAuth),
    components(schemas(Problem, crate::auth::Role)),
    tags(
        (name = "runs", description = "Queue, follow and fetch runs"),
        (name = "scenarios", description = "Scenario scripts and their versions"),
        (name = "models", description = "Vehicle presets and controllers"),
        (name = "live", description = "The live WebSocket"),
        (name = "access", description = "Who you are; tokens (operators)"),
        (name = "server", description = "Health and metrics"),
        (name = "sessions", description = "Tunnel sessions: the day's runs, conditions and notes"),
        (name = "agents", description = "The agent protocol: claims with leases, heartbeats, reports (agent role)"),
    )
)]
struct ApiDoc;

/// Declares the bearer token and requires it everywhere (public operations say `security(())`).
struct BearerAuth;

impl utoipa::Modify for BearerAuth {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityRequirement, SecurityScheme};
        let scheme = HttpBuilder::new()
            .scheme(HttpAuthScheme::Bearer)
            .description(Some("A token from `hssv token create` or POST /api/v1/tokens"));
        doc.components
            .get_or_insert_with(Default::default)
            .add_security_scheme("bearer", SecurityScheme::Http(scheme.build()));
        doc.security = Some(vec![SecurityRequirement::new("bearer", Vec::<String>::new())]);
    }
}

/// An agent flies something: `sim_slots >= 1`, or a rig (the rule `register` applies), in
/// the document too, so a request the schema accepts is one the server accepts. Applied
/// once the routes have put their schemas in the document.
struct AgentRule;

impl utoipa::Modify for AgentRule {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::schema::{AllOfBuilder, ObjectBuilder, OneOfBuilder, Schema, Type};
        use utoipa::openapi::{Ref, RefOr};
        let Some(schemas) = doc.components.as_mut().map(|c| &mut c.schemas) else { return };
        let Some(register) = schemas.remove("RegisterRequest") else { return };
        // Exactly one: slots and no rig, or a rig (with or without slots).
        let slots = ObjectBuilder::new()
            .schema_type(Type::Object)
            .property("sim_slots", ObjectBuilder::new().schema_type(Type::Integer).minimum(Some(1)))
            .property("rig", ObjectBuilder::new().schema_type(Type::Null))
            .required("sim_slots");
        let rig = ObjectBuilder::new()
            .schema_type(Type::Object)
            .property("rig", Ref::from_schema_name("RigCapability"))
            .required("rig");
        let either = OneOfBuilder::new()
            .item(slots)
            .item(rig)
            .description(Some("an agent needs sim_slots >= 1 or a rig"));
        let rule = AllOfBuilder::new().item(register).item(either).build();
        schemas.insert("RegisterRequest".to_string(), RefOr::T(Schema::AllOf(rule)));
    }
}

/// The documented routes: the router and the OpenAPI document come from this one
/// registration, so every documented operation is routed and every route here documented.
/// A new API route: `#[utoipa::path(...)]` on its handler and a `.routes(routes!(handler))`
/// line here (a plain `route` call makes `every_route_of_the_server_is_in_the_document` fail).
/// Access control needs nothing: `auth::required_role` covers every path.
pub fn documented() -> OpenApiRouter<App> {
    let mut router = OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(health::get))
        .routes(routes!(health::meta))
        .routes(routes!(scenarios::list, scenarios::create))
        .routes(routes!(scenarios::get))
        .routes(routes!(scenarios::validate))
        .routes(routes!(runs::list, runs::submit))
        .routes(routes!(runs::get))
        .routes(routes!(runs::cancel))
        .routes(routes!(runs::mcap))
        .routes(routes!(runs::csv))
        .routes(routes!(series::get))
        .routes(routes!(campaigns::list))
        .routes(routes!(campaigns::get))
        .routes(routes!(campaign_stats::get))
        .routes(routes!(vehicles::list, vehicles::upload))
        .routes(routes!(vehicles::identify))
        .routes(routes!(vehicles::get))
        .routes(routes!(controllers::list, controllers::upload))
        .routes(routes!(controllers::get))
        .routes(routes!(promotion::design))
        .routes(routes!(promotion::list))
        .routes(routes!(promotion::state))
        .routes(routes!(promotion::approve))
        .routes(routes!(promotion::retire))
        .routes(routes!(loop_plots::get))
        .routes(routes!(trends::get))
        .routes(routes!(queue::get))
        .routes(routes!(live::upgrade))
        .routes(routes!(foxglove::upgrade))
        .routes(routes!(tokens::me))
        .routes(routes!(tokens::list, tokens::create))
        .routes(routes!(tokens::revoke))
        .routes(routes!(metrics::get))
        .routes(routes!(sessions::list_all, sessions::open))
        .routes(routes!(sessions::get))
        .routes(routes!(sessions::close))
        .routes(routes!(sessions::notes, sessions::add_note))
        .routes(routes!(sessions::report))
        .routes(routes!(sessions::report_html))
        .routes(routes!(suites::list, suites::create))
        .routes(routes!(suites::get))
        .routes(routes!(suites::clock_get, suites::clock_post))
        .routes(routes!(agents::list, agents::register))
        .routes(routes!(agents::claim))
        .routes(routes!(agents::heartbeat))
        .routes(routes!(agents::control))
        .routes(routes!(agents::report))
        .routes(routes!(agents::upload_state, agents::upload_chunk))
        .routes(routes!(agents::telemetry));
    utoipa::Modify::modify(&AgentRule, router.get_openapi_mut());
    router
}

/// Parses `query` (the part after `?`) as `GET /api/v1/runs` does: decoding, filters, times
/// and paging; the error is the 400's message. For the fuzz targets and their seed tests.
pub fn check_runs_query(query: &str) -> Result<(), ApiError> {
    let uri: axum::http::Uri =
        format!("/api/v1/runs?{query}").parse().map_err(|e| ApiError::invalid(format!("not a URI: {e}")))?;
    runs::list_query(Query::try_from_uri(&uri)).map(|_| ())
}

/// The OpenAPI document as JSON.
pub fn openapi_json() -> String {
    documented().into_openapi().to_pretty_json().unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
}

/// Every route of the server: the documented API, the document and its page, the landing
/// page; access control and the request span around all of them.
pub fn router(app: App) -> Router {
    let limit = app.config.body_limit_bytes;
    let body_timeout = app.config.limits.connections().body_timeout;
    let (api, doc) = documented().split_for_parts();
    let doc: Arc<str> = doc.to_pretty_json().unwrap_or_default().into();
    Router::new()
        .route("/", get(index))
        .route("/api/v1/openapi.json", get(move || openapi(doc.clone())))
        .route("/api/docs", get(api_page))
        .route("/ui/{*path}", get(web::asset))
        .merge(api)
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(limit))
        // Outermost last: the request span, the body's read timeout, access control, then
        // the guards (so a request without a token is a 401 whatever its body), then the route.
        .layer(axum::middleware::from_fn_with_state(app.clone(), crate::guard::guard))
        .layer(axum::middleware::from_fn_with_state(app.clone(), crate::auth::authorize))
        .layer(axum::middleware::from_fn_with_state(body_timeout, crate::listen::body_timeout))
        .layer(axum::middleware::from_fn(crate::logging::request_span))
        .with_state(app)
}

async fn openapi(doc: Arc<str>) -> impl IntoResponse {
    ([(axum::http::header::CONTENT_TYPE, "application/json")], doc.to_string())
}

/// The interactive API page: lists the document's operations and tries one with a token.
async fn api_page() -> Html<&'static str> {
    Html(API_HTML)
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

/// A path segment that must be a run, scenario or campaign id (1 to `api::ID_MAX`).
pub(crate) fn id_of(path: Result<Path<String>, PathRejection>, what: &str) -> ApiResult<i64> {
    let Path(raw) = path.map_err(|e| ApiError::invalid(format!("{what} id: {e}")))?;
    raw.parse::<i64>()
        .ok()
        .filter(|id| (1..=api::ID_MAX).contains(id))
        .ok_or_else(|| ApiError::invalid(format!("{what} id must be a positive integer, got '{raw}'")))
}

/// The query string as its typed parameters (an unknown or malformed one is a 400).
pub(crate) fn query<T: DeserializeOwned>(q: Result<Query<T>, QueryRejection>) -> ApiResult<T> {
    q.map(|Query(t)| t).map_err(|e| ApiError::invalid(format!("query string: {}", e.body_text())))
}

/// A number within the bounds the document gives it.
pub(crate) fn within<T: PartialOrd + std::fmt::Display + Copy>(
    name: &str,
    value: Option<T>,
    lo: T,
    hi: T,
) -> ApiResult<Option<T>> {
    match value {
        Some(v) if !(lo <= v && v <= hi) => {
            Err(ApiError::invalid(format!("{name} must be {lo} to {hi}, got {v}")))
        }
        v => Ok(v),
    }
}

/// `limit` (1 to `api::PAGE_MAX`, default 50) and `offset` (0 to `api::OFFSET_MAX`).
pub(crate) fn page(limit: Option<i64>, offset: Option<i64>) -> ApiResult<Page> {
    let limit = within("limit", limit, 1, api::PAGE_MAX)?.unwrap_or(api::PAGE_DEFAULT);
    let offset = within("offset", offset, 0, api::OFFSET_MAX)?.unwrap_or(0);
    Ok(Page { limit, offset })
}

/// A time parameter as the document's `TIME_PATTERN` has it: ms, a date, or RFC 3339.
pub(crate) fn time(name: &str, value: Option<&str>) -> ApiResult<Option<i64>> {
    let Some(v) = value else { return Ok(None) };
    let ms_digits = v.strip_prefix('-').unwrap_or(v);
    let plain_ms = !ms_digits.is_empty() && ms_digits.bytes().all(|b| b.is_ascii_digit());
    if v.trim() != v || (plain_ms && ms_digits.len() > 15) || (!plain_ms && v.starts_with(['+', '-'])) {
        return Err(ApiError::invalid(format!(
            "{name}: '{v}' is not a time: use RFC 3339 (2026-01-02T03:04:05Z) or ms since the epoch"
        )));
    }
    crate::clock::parse_time(v).map(Some).map_err(|e| ApiError::invalid(format!("{name}: {e}")))
}

#[cfg(test)]
mod tests {
    use crate::auth::required_role;
    use axum::http::Method;

    /// Routes served outside the document: the document itself, its page, the landing page
    /// (the dashboard) and its static files.
    const UNDOCUMENTED: [&str; 4] = ["/", "/api/v1/openapi.json", "/api/docs", "/ui/{*path}"];

    fn doc() -> serde_json::Value {
        serde_json::from_str(&super::openapi_json()).unwrap()
    }

    #[test]
    fn the_document_says_an_agent_needs_slots_or_a_rig() {
        let d = doc();
        let register = &d["components"]["schemas"]["RegisterRequest"];
        let either = &register["allOf"][1]["oneOf"];
        assert_eq!(either[0]["properties"]["sim_slots"]["minimum"], 1, "{register}");
        assert_eq!(either[1]["required"][0], "rig", "{register}");
    }

    #[test]
    fn every_route_of_the_server_is_in_the_document() {
        // A route added with a plain axum `route` call anywhere in the server is not documented:
        // register them with `routes!` in `documented()` (or list them above with a reason).
        let doc = doc();
        let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let mut files = Vec::new();
        for dir in [src.clone(), src.join("api")] {
            for e in std::fs::read_dir(dir).unwrap().flatten() {
                if e.path().extension().is_some_and(|x| x == "rs") {
                    files.push(e.path());
                }
            }
        }
        let mut seen = 0;
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            for part in text.split(".route(\"").skip(1) {
                let path = &part[..part.find('"').unwrap()];
                seen += 1;
                assert!(
                    UNDOCUMENTED.contains(&path) || doc["paths"].get(path).is_some(),
                    "{} routes {path} outside the OpenAPI document",
                    f.display()
                );
            }
        }
        assert!(seen >= UNDOCUMENTED.len(), "the scan found the plain routes");
    }

    #[test]
    fn the_document_marks_public_exactly_what_the_policy_leaves_public() {
        let doc = doc();
        assert_eq!(doc["components"]["securitySchemes"]["bearer"]["scheme"], "bearer");
        let mut operations = 0;
        for (path, item) in doc["paths"].as_object().unwrap() {
            for (method, op) in item.as_object().unwrap() {
                let m: Method = method.to_uppercase().parse().unwrap();
                let public = op["security"]
                    .as_array()
                    .is_some_and(|s| s.iter().all(|r| r.as_object().is_some_and(|o| o.is_empty())));
                assert_eq!(public, required_role(&m, path).is_none(), "{method} {path}: {op}");
                assert!(op["operationId"].is_string() && op["responses"].is_object(), "{method} {path}");
                operations += 1;
            }
        }
        assert!(operations >= 25, "{operations} operations");
    }
}
