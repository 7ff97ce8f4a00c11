//! Structured logs: `tracing` to stderr, filtered by `HSSV_LOG` (else `RUST_LOG`,
//! else `info`). Every request runs in a span carrying its request id (the client's
//! `x-request-id` when sane, else a new one, echoed in the response), so each line it logs
//! names it; each run's work runs in a span carrying the run id (`queue`).

use axum::extract::Request;
use axum::http::HeaderValue;
use axum::middleware::Next;
use axum::response::Response;
use std::sync::atomic::{AtomicU64, Ordering};
use tracing::Instrument;

/// The header carrying a request's id, both ways.
pub const REQUEST_ID: &str = "x-request-id";

/// Installs the stderr subscriber once (later calls do nothing).
pub fn init() {
    let filter =
        std::env::var("HSSV_LOG").or_else(|_| std::env::var("RUST_LOG")).unwrap_or_else(|_| "info".into());
    let filter = tracing_subscriber::EnvFilter::try_new(&filter)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).try_init();
}

fn new_id() -> String {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    let mut salt = [0u8; 4];
    let _ = getrandom::fill(&mut salt);
    format!("{:08x}-{}", u32::from_le_bytes(salt), NEXT.fetch_add(1, Ordering::Relaxed))
}

/// The middleware: a span `request{id, method, path}` around the request and one line when
/// it is answered (status and milliseconds).
pub async fn request_span(mut req: Request, next: Next) -> Response {
    let id = req
        .headers()
        .get(REQUEST_ID)
        .and_then(|v| v.to_str().ok())
        .filter(|v| {
            !v.is_empty()
                && v.len() <= 64
                && v.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        })
        .map_or_else(new_id, String::from);
    if let Ok(v) = HeaderValue::from_str(&id) {
        req.headers_mut().insert(REQUEST_ID, v);
    }
    let span = tracing::info_span!("request", id = %id, method = %req.method(), path = %req.uri().path());
    let started = std::time::Instant::now();
    async move {
        let mut resp = next.run(req).await;
        let status = resp.status().as_u16();
        let ms = started.elapsed().as_secs_f64() * 1e3;
        if status >= 500 {
            tracing::error!(status, ms = %format!("{ms:.2}"), "answered");
        } else {
            tracing::info!(status, ms = %format!("{ms:.2}"), "answered");
        }
        if let Ok(v) = HeaderValue::from_str(&id) {
            resp.headers_mut().insert(REQUEST_ID, v);
        }
        resp
    }
    .instrument(span)
    .await
}
