//! Guards in front of every route: a request body is read as JSON only when it says so
//! (`Content-Type: application/json`, else 415), and a server without tokens (`--no-auth`)
//! answers only requests addressed to a loopback or configured host name and coming from
//! its own origin, so no other web page (cross-site form, DNS rebinding) can drive it.

use crate::App;
use crate::error::ApiError;
use axum::extract::{Request, State};
use axum::http::{Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// Routes whose body is not JSON, and the media types each takes (`*` matches one path
/// segment): a vehicle file in TOML (or in JSON, `{"source": …}`), an agent's recording chunk and its telemetry frames.
const OTHER_BODIES: &[(&str, &[&str])] = &[
    ("/api/v1/vehicles", &["text/plain", "application/toml", "application/json"]),
    ("/api/v1/agents/*/runs/*/recording", &["application/octet-stream"]),
    ("/api/v1/agents/*/runs/*/telemetry", &["application/x-ndjson"]),
];

/// Whether `path` matches a route `pattern` of [`OTHER_BODIES`].
fn route_matches(pattern: &str, path: &str) -> bool {
    let (mut p, mut q) = (pattern.split('/'), path.split('/'));
    loop {
        match (p.next(), q.next()) {
            (None, None) => return true,
            (Some("*"), Some(seg)) if !seg.is_empty() => {}
            (Some(a), Some(b)) if a == b => {}
            _ => return false,
        }
    }
}

/// The media type of a `Content-Type` value, lowercase, without its parameters.
fn media_type(value: &str) -> String {
    value.split(';').next().unwrap_or("").trim().to_ascii_lowercase()
}

/// Whether a request carries a body (a length above zero, or a chunked one).
fn has_body(req: &Request) -> bool {
    let h = req.headers();
    let length =
        h.get(header::CONTENT_LENGTH).and_then(|v| v.to_str().ok()).and_then(|v| v.parse::<u64>().ok());
    length.is_some_and(|n| n > 0) || h.contains_key(header::TRANSFER_ENCODING)
}

/// 415 unless a request's body is of a type its route reads.
fn check_content_type(req: &Request) -> Result<(), ApiError> {
    if !matches!(*req.method(), Method::POST | Method::PUT | Method::PATCH) || !has_body(req) {
        return Ok(());
    }
    let path = req.uri().path();
    let accepted: &[&str] = OTHER_BODIES
        .iter()
        .find(|(p, _)| route_matches(p, path))
        .map_or(&["application/json"], |(_, types)| types);
    let given = req.headers().get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).map(media_type);
    match given {
        Some(t) if accepted.contains(&t.as_str()) => Ok(()),
        other => Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported_media_type",
            format!(
                "{} {path} reads a body of type {}; this one is {}",
                req.method(),
                accepted.join(" or "),
                other.map_or("not given (no Content-Type)".to_string(), |t| format!("'{t}'"))
            ),
        )),
    }
}

/// The host part of a `Host` value or of an origin's authority (`[::1]:8080` → `::1`).
fn host_of(authority: &str) -> String {
    let a = authority.trim().to_ascii_lowercase();
    if let Some(rest) = a.strip_prefix('[') {
        return rest.split(']').next().unwrap_or("").to_string();
    }
    a.rsplit_once(':')
        .filter(|(_, port)| port.bytes().all(|c| c.is_ascii_digit()))
        .map_or(a.clone(), |(h, _)| h.to_string())
}

/// Whether a host name is this machine: `localhost` or a loopback address.
fn is_loopback(host: &str) -> bool {
    host == "localhost"
        || host.ends_with(".localhost")
        || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Without tokens: 403 unless the request names a loopback or configured host and comes
/// from no other origin than that host.
fn check_local(app: &App, req: &Request) -> Result<(), ApiError> {
    let forbidden = |m: String| ApiError::new(StatusCode::FORBIDDEN, "forbidden_origin", m);
    let host_header = req.headers().get(header::HOST).and_then(|v| v.to_str().ok()).unwrap_or("");
    let host = host_of(host_header);
    let named = app.config.allowed_hosts.iter().any(|h| h.eq_ignore_ascii_case(&host));
    if !(is_loopback(&host) || named) {
        return Err(forbidden(format!(
            "this server runs without tokens and answers only requests to a loopback host (or one of \
             allowed_hosts); Host '{host_header}' is neither"
        )));
    }
    if let Some(origin) = req.headers().get(header::ORIGIN) {
        let text = origin.to_str().unwrap_or("");
        let authority = text.split_once("://").map_or("", |(_, rest)| rest);
        if authority.is_empty() || !authority.eq_ignore_ascii_case(host_header.trim()) {
            return Err(forbidden(format!(
                "this server runs without tokens and answers no cross-origin request: Origin '{text}' \
                 is not this server ({host_header})"
            )));
        }
    }
    Ok(())
}

/// The middleware: the `--no-auth` host and origin rule, then the body's media type.
pub async fn guard(State(app): State<App>, req: Request, next: Next) -> Response {
    if app.config.no_auth
        && let Err(e) = check_local(&app, &req)
    {
        return e.into_response();
    }
    if let Err(e) = check_content_type(&req) {
        return e.into_response();
    }
    next.run(req).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hosts_are_read_without_their_port() {
        assert_eq!(host_of("127.0.0.1:8080"), "127.0.0.1");
        assert_eq!(host_of("[::1]:8080"), "::1");
        assert_eq!(host_of("LocalHost"), "localhost");
        assert_eq!(host_of("evil.example:80"), "evil.example");
        assert!(is_loopback("127.0.0.2") && is_loopback("::1") && is_loopback("localhost"));
        assert!(!is_loopback("evil.example") && !is_loopback("10.0.0.1") && !is_loopback(""));
    }

    #[test]
    fn media_types_ignore_parameters_and_case() {
        assert_eq!(media_type("Application/JSON; charset=utf-8"), "application/json");
        assert_eq!(media_type("text/plain"), "text/plain");
    }

    #[test]
    fn other_body_routes_match_one_segment_per_star() {
        let p = "/api/v1/agents/*/runs/*/recording";
        assert!(route_matches(p, "/api/v1/agents/3/runs/17/recording"));
        assert!(!route_matches(p, "/api/v1/agents/3/runs/17/recording/x"));
        assert!(!route_matches(p, "/api/v1/agents//runs/17/recording"));
        assert!(!route_matches(p, "/api/v1/agents/3/runs/17"));
        assert!(route_matches("/api/v1/vehicles", "/api/v1/vehicles"));
        assert!(!route_matches("/api/v1/vehicles", "/api/v1/vehicles/x"));
    }
}
