//! Problems as JSON: every error response is `{"code", "message"}` (plus `errors` for a
//! script's located errors), with a stable code a client can branch on and a message a
//! person can act on. The client's mistakes are 4xx; only the server's own are 5xx.

use crate::store::{StoreError, Violation};
use axum::extract::rejection::BytesRejection;
use axum::extract::{FromRequest, Request};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::de::DeserializeOwned;

pub use api::{Problem, ScriptError};

/// An error response: status, stable code, message, and the script's errors when any.
#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
    pub errors: Vec<ScriptError>,
}

impl ApiError {
    /// An error with no located script errors.
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        Self { status, code, message: message.into(), errors: Vec::new() }
    }

    /// 404 `not_found`.
    pub fn not_found(message: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not_found", message)
    }

    /// 400 `invalid_request`: a parameter or field is wrong.
    pub fn invalid(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "invalid_request", message)
    }

    /// 409 `conflict`-style codes: the request is fine but the resource is not in a state for it.
    pub fn conflict(code: &'static str, message: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, code, message)
    }

    /// 422 `invalid_script`, with the located errors.
    pub fn script(message: impl Into<String>, errors: Vec<ScriptError>) -> Self {
        Self { errors, ..Self::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_script", message) }
    }

    /// 500 `internal`: the server's own failure (logged to stderr).
    pub fn internal(message: impl Into<String>) -> Self {
        let message = message.into();
        tracing::error!("internal error: {message}");
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", message)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = Problem { code: self.code.to_string(), message: self.message, errors: self.errors };
        (self.status, axum::Json(body)).into_response()
    }
}

/// A unique violation is the request's conflict with what is stored (409), a foreign-key
/// violation a reference to nothing (422); anything else is the server's (500, logged with
/// its source chain).
impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e.violation() {
            Some(Violation::Unique) => Self::conflict("conflict", format!("that already exists: {e}")),
            Some(Violation::ForeignKey) => Self::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "unknown_reference",
                format!("the request refers to something that does not exist: {e}"),
            ),
            Some(Violation::NulByte) => {
                Self::invalid("a text value holds a NUL byte (\\0), which the store cannot keep")
            }
            Some(Violation::Other) | None => {
                let mut chain = String::new();
                let mut source = std::error::Error::source(&e);
                while let Some(s) = source {
                    chain.push_str(&format!(": {s}"));
                    source = s.source();
                }
                tracing::error!(error = %e, source = %chain, "store error");
                Self::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string())
            }
        }
    }
}

/// Results of handlers.
pub type ApiResult<T> = Result<T, ApiError>;

/// A JSON body whose problems become JSON errors: `payload_too_large` (413) past the body
/// limit, `invalid_json` (400) when it is not JSON, `invalid_request` (422) when it is JSON
/// of the wrong shape. Its media type is checked before (`crate::guard`: application/json).
pub struct ApiJson<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let bytes = axum::body::Bytes::from_request(req, state).await.map_err(body_error)?;
        parse_json(&bytes).map(ApiJson)
    }
}

/// Maps a failure to read the body (too large, stalled, broken connection) to an API error.
pub fn body_error(e: BytesRejection) -> ApiError {
    if is_stalled(&e) {
        ApiError::new(StatusCode::REQUEST_TIMEOUT, "request_timeout", format!("{e}"))
    } else if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "payload_too_large",
            format!("the request body is too large: {e}"),
        )
    } else {
        ApiError::invalid(format!("cannot read the request body: {e}"))
    }
}

/// Parses a JSON body, telling malformed JSON (400) from JSON of the wrong shape (422).
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> ApiResult<T> {
    let value: serde_json::Value = serde_json::from_slice(bytes).map_err(|e| {
        if bytes.iter().all(u8::is_ascii_whitespace) {
            ApiError::new(
                StatusCode::BAD_REQUEST,
                "invalid_json",
                "the request body is empty; send a JSON object",
            )
        } else {
            ApiError::new(
                StatusCode::BAD_REQUEST,
                "invalid_json",
                format!("the request body is not valid JSON: {e}"),
            )
        }
    })?;
    serde_json::from_value(value).map_err(|e| {
        ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_request", format!("request body: {e}"))
    })
}

/// The request body ran dry: no bytes for the body timeout.
#[derive(Debug, thiserror::Error)]
#[error("the request body sent nothing for {0:?} (limits.body_timeout_s)")]
pub struct BodyStalled(pub std::time::Duration);

/// Whether a body error is [`BodyStalled`] (a 408 rather than a 400).
pub fn is_stalled(e: &(dyn std::error::Error + 'static)) -> bool {
    let mut cause = Some(e);
    while let Some(c) = cause {
        if c.is::<BodyStalled>() {
            return true;
        }
        cause = c.source();
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::{EventRow, Store};

    /// The real SQLite's constraint errors, through the store's error, become 409 and 422;
    /// anything else is a 500 (the message keeps the database's own words).
    #[tokio::test]
    async fn unique_and_foreign_key_violations_are_409_and_422() {
        let dir = std::env::temp_dir().join(format!("hssv-error-violations-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let store = Store::open(&dir.join("hssv.db")).await.unwrap();

        // Two tokens with one hash: the hash column is unique.
        store.create_token("a", "viewer", "same-hash", 0).await.unwrap().unwrap();
        let unique = store.create_token("b", "viewer", "same-hash", 0).await.unwrap_err();
        assert_eq!(unique.violation(), Some(Violation::Unique));
        let e = ApiError::from(unique);
        assert_eq!((e.status, e.code), (StatusCode::CONFLICT, "conflict"));
        assert!(e.message.contains("UNIQUE"), "{}", e.message);

        // An event of a run that does not exist.
        let event =
            EventRow { at: 0, t_s: None, kind: "status".into(), message: "x".into(), level: "info".into() };
        let fk = store.add_event(99, &event).await.unwrap_err();
        assert_eq!(fk.violation(), Some(Violation::ForeignKey));
        let e = ApiError::from(fk);
        assert_eq!((e.status, e.code), (StatusCode::UNPROCESSABLE_ENTITY, "unknown_reference"));

        store.close().await;
        let other = store.tokens().await.unwrap_err();
        assert_eq!(other.violation(), None);
        assert!(std::error::Error::source(&other).is_some(), "the sqlx error is kept as the source");
        assert_eq!(ApiError::from(other).status, StatusCode::INTERNAL_SERVER_ERROR);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
