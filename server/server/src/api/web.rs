//! The dashboard's static files, compiled into the binary: `/` is the page and
//! `/ui/...` its scripts, styles and the vendored uPlot. Public (the auth policy leaves them open): the page
//! loads, then asks for a token. No file comes from anywhere else (the tunnel network is closed).

use crate::error::ApiError;
use axum::extract::Path;
use axum::http::header;
use axum::response::{IntoResponse, Response};

macro_rules! asset {
    ($path:literal, $mime:literal) => {
        ($path, $mime, include_bytes!(concat!("../../../../web-ui/", $path)) as &[u8])
    };
}

/// Every file under `/ui/`: path relative to `web-ui/`, content type, bytes.
pub(crate) const ASSETS: &[(&str, &str, &[u8])] = &[
    asset!("app.js", "text/javascript; charset=utf-8"),
    asset!("style.css", "text/css; charset=utf-8"),
    asset!("lib/api.js", "text/javascript; charset=utf-8"),
    asset!("lib/dom.js", "text/javascript; charset=utf-8"),
    asset!("lib/plot.js", "text/javascript; charset=utf-8"),
    asset!("pages/live.js", "text/javascript; charset=utf-8"),
    asset!("pages/runs.js", "text/javascript; charset=utf-8"),
    asset!("pages/run.js", "text/javascript; charset=utf-8"),
    asset!("pages/scenarios.js", "text/javascript; charset=utf-8"),
    asset!("pages/controllers.js", "text/javascript; charset=utf-8"),
    asset!("pages/trends.js", "text/javascript; charset=utf-8"),
    asset!("pages/campaign.js", "text/javascript; charset=utf-8"),
    asset!("vendor/uplot/uPlot.iife.min.js", "text/javascript; charset=utf-8"),
    asset!("vendor/uplot/uPlot.min.css", "text/css; charset=utf-8"),
    asset!("vendor/uplot/LICENSE", "text/plain; charset=utf-8"),
    asset!("vendor/uplot/VERSION", "text/plain; charset=utf-8"),
];

/// `GET /ui/{*path}`: one of [`ASSETS`], or a 404 problem.
pub(super) async fn asset(Path(path): Path<String>) -> Response {
    match ASSETS.iter().find(|(p, _, _)| *p == path) {
        Some((_, mime, bytes)) => {
            ([(header::CONTENT_TYPE, *mime), (header::CACHE_CONTROL, "no-cache")], *bytes).into_response()
        }
        None => ApiError::not_found(format!("no dashboard file /ui/{path}")).into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::ASSETS;

    /// A file added to web-ui/ but not to ASSETS would be a page that 404s in production.
    #[test]
    fn every_dashboard_file_is_served() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../web-ui");
        let mut missing = Vec::new();
        for dir in ["", "lib", "pages", "vendor/uplot"] {
            for e in std::fs::read_dir(root.join(dir)).unwrap() {
                let name = e.unwrap().file_name().to_string_lossy().into_owned();
                let rel = if dir.is_empty() { name.clone() } else { format!("{dir}/{name}") };
                let skip = ["index.html", "api.html", "README.md"].contains(&name.as_str())
                    || root.join(&rel).is_dir();
                if !skip && !ASSETS.iter().any(|(p, _, _)| *p == rel) {
                    missing.push(rel);
                }
            }
        }
        assert!(missing.is_empty(), "web-ui files not in ASSETS: {missing:?}");
    }
}
