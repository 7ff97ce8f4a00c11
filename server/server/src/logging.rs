//! Structured logs: `tracing` to stderr, filtered by `HSSV_LOG` (else `RUST_LOG`,
//! else `info`; a filter that does not parse is an error naming the variable), as text lines
//! or one JSON object per event (`--log-format json`, `[log] format`). Every request runs in
//! a span carrying its request id (the client's `x-request-id` when sane, else a new one,
//! echoed in the response), so each line it logs names it; each run's work runs in a span
//! carrying the run id (`queue`). In JSON the innermost span is the `span` field and the
//! whole stack the `spans` field.

use axum::extract::Request;
use axum::http::HeaderValue;
use axum::middleware::Next;
use axum::response::Response;
use std::sync::atomic::{AtomicU64, Ordering};
use tracing::Instrument;

/// The header carrying a request's id, both ways.
pub const REQUEST_ID: &str = "x-request-id";

pub use api::enums::LogFormat;

/// The environment variables a log filter is read from, first set wins.
const FILTER_VARS: [&str; 2] = ["HSSV_LOG", "RUST_LOG"];

/// A log filter that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error(
        "{var}={value:?} is not a log filter: {reason} (write a level such as info or debug, \
         or targets such as server=debug,tower_http=warn)"
    )]
    Filter { var: &'static str, value: String, reason: String },
}

/// The filter `HSSV_LOG` (else `RUST_LOG`) asks for, else `info`.
pub fn filter_from_env() -> Result<tracing_subscriber::EnvFilter, LogError> {
    for var in FILTER_VARS {
        if let Ok(value) = std::env::var(var) {
            return tracing_subscriber::EnvFilter::try_new(&value).map_err(|e| LogError::Filter {
                var,
                value: value.clone(),
                reason: e.to_string(),
            });
        }
    }
    Ok(tracing_subscriber::EnvFilter::new("info"))
}

/// Installs the stderr subscriber once (later calls do nothing), in the given format.
pub fn init(format: LogFormat) -> Result<(), LogError> {
    let filter = filter_from_env()?;
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => {
            builder.json().flatten_event(true).with_current_span(true).with_span_list(true).try_init()
        }
    };
    Ok(())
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
