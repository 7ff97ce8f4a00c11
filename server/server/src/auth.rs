//! Access control: API tokens with a role, one policy deciding the role a request
//! needs from its method and path, and the middleware applying it to every route (routes
//! added later are covered without their authors doing anything).
//!
//! Roles: viewer < engineer < operator, and `agent` beside them: an `hssv agent` may claim
//! and report runs (`/api/v1/agents/…`) and nothing else; those routes also admit operators.
//! Roles: viewer < engineer < operator. `GET`/`HEAD` need viewer, other methods engineer,
//! `/api/v1/tokens*` operator; a few pages are public (the landing page, static assets, the
//! API page and document, health). Handlers check what needs the request's content: a rig
//! run and cancelling someone else's run need operator. Tokens travel as
//! `Authorization: Bearer <token>` (or `?token=` on the live WebSocket, which browsers
//! cannot give headers); only their SHA-256 is stored, looked up on every request, so a
//! revocation holds at once, whichever process wrote it; what is open with the token ends
//! (`crate::revocation`).

use crate::App;
use crate::clock::now_ms;
use crate::error::ApiError;
use axum::extract::{Request, State};
use axum::http::{Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};

pub use api::{Permission, Role};

/// The role a run on the rig needs, whatever the route allows.
pub const RIG_RUN_ROLE: Role = Role::Operator;
/// The role cancelling someone else's run needs (one's own needs only the route's role).
pub const CANCEL_OTHERS_ROLE: Role = Role::Operator;

/// Who is asking: the token's name and role (`local`, operator, when auth is off).
#[derive(Clone, Debug)]
pub struct Caller {
    pub name: String,
    pub role: Role,
    /// Whether the server checks tokens at all.
    pub auth: bool,
    /// The token's id (per-token limits); `None` without auth.
    pub token_id: Option<i64>,
}

impl Caller {
    /// Who the caller is, as `GET /api/v1/me` answers, with what the role may do.
    pub fn me(&self) -> api::Me {
        api::Me { name: self.name.clone(), role: self.role, auth: self.auth, permissions: self.permissions() }
    }

    /// Whether the caller has `role`: at least it in viewer < engineer < operator, and the
    /// agent role only for agents and operators.
    pub fn has(&self, role: Role) -> bool {
        match role {
            Role::Agent => matches!(self.role, Role::Agent | Role::Operator),
            _ => self.role >= role,
        }
    }

    /// The actions the caller may take, by asking the same policy the requests meet: the
    /// route's role ([`required_role`]) and the handlers' own rules (rig runs, others' runs).
    pub fn permissions(&self) -> Vec<Permission> {
        Permission::ALL.iter().copied().filter(|p| self.permits(*p)).collect()
    }

    fn permits(&self, p: Permission) -> bool {
        let route = |method: Method, path: &str| required_role(&method, path).is_none_or(|r| self.has(r));
        let cancel = || route(Method::POST, "/api/v1/runs/1/cancel");
        match p {
            Permission::Validate => route(Method::POST, "/api/v1/validate"),
            Permission::Submit => route(Method::POST, "/api/v1/runs"),
            Permission::SubmitRig => route(Method::POST, "/api/v1/runs") && self.has(RIG_RUN_ROLE),
            Permission::CancelOwn => cancel() && self.may_cancel(Some(&self.name)).is_ok(),
            Permission::CancelAny => cancel() && self.may_cancel(None).is_ok(),
            Permission::UploadScenario => route(Method::POST, "/api/v1/scenarios"),
            Permission::UploadController => {
                route(Method::POST, "/api/v1/controllers")
                    && route(Method::POST, "/api/v1/controllers/design")
            }
            Permission::ApproveController => {
                route(Method::POST, "/api/v1/controllers/x@1/approve")
                    && route(Method::POST, "/api/v1/controllers/x@1/retire")
            }
            Permission::UploadVehicle => route(Method::POST, "/api/v1/vehicles"),
            Permission::ManageTokens => route(Method::POST, "/api/v1/tokens"),
            Permission::RunSession => {
                route(Method::POST, "/api/v1/sessions") && route(Method::POST, "/api/v1/sessions/1/close")
            }
            Permission::WriteNote => route(Method::POST, "/api/v1/sessions/1/notes"),
        }
    }

    /// 403 unless the caller may cancel a run queued by `owner` (its own, or anyone's with
    /// [`CANCEL_OTHERS_ROLE`]).
    pub fn may_cancel(&self, owner: Option<&str>) -> Result<(), ApiError> {
        if owner == Some(self.name.as_str()) {
            return Ok(());
        }
        let whose = owner.map_or("a run without owner".to_string(), |o| format!("a run of '{o}'"));
        self.require(CANCEL_OTHERS_ROLE, &format!("cancelling {whose}"))
    }

    /// The caller of a server without auth (and of the server's own work).
    pub fn local() -> Self {
        Self { name: "local".into(), role: Role::Operator, auth: false, token_id: None }
    }

    /// 403 unless the caller has at least `role`; `what` says what was refused.
    pub fn require(&self, role: Role, what: &str) -> Result<(), ApiError> {
        if self.has(role) {
            return Ok(());
        }
        Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "forbidden",
            format!(
                "{what} needs the {} role; token '{}' is {}",
                role.as_str(),
                self.name,
                self.role.as_str()
            ),
        ))
    }
}

/// The role a request needs, from its method and path alone; `None` for a public page.
/// This is the one policy of the server (server/README.md, "Auth").
pub fn required_role(method: &Method, path: &str) -> Option<Role> {
    let read = method == Method::GET || method == Method::HEAD;
    let public_api = ["/api/v1/health", "/api/v1/openapi.json", "/api/docs"];
    if read && (public_api.contains(&path) || !(path.starts_with("/api/") || path == "/metrics")) {
        return None;
    }
    if path == "/api/v1/tokens" || path.starts_with("/api/v1/tokens/") {
        return Some(Role::Operator);
    }
    // Approving a controller for the rig, or retiring one, is an operator's decision.
    let promotes =
        path.starts_with("/api/v1/controllers/") && (path.ends_with("/approve") || path.ends_with("/retire"));
    if !read && promotes {
        return Some(Role::Operator);
    }
    // Opening and closing a tunnel session is the operator's; notes are anyone's who writes.
    let session_door =
        path == "/api/v1/sessions" || (path.starts_with("/api/v1/sessions/") && path.ends_with("/close"));
    if !read && session_door {
        return Some(Role::Operator);
    }
    if path == "/api/v1/agents" && read {
        return Some(Role::Viewer);
    }
    if path == "/api/v1/agents" || path.starts_with("/api/v1/agents/") {
        return Some(Role::Agent);
    }
    Some(if read { Role::Viewer } else { Role::Engineer })
}

/// A new token: `hssv_` and 64 hex digits from the operating system's random source.
pub fn new_token() -> Result<String, getrandom::Error> {
    let mut bytes = [0u8; 32];
    getrandom::fill(&mut bytes)?;
    Ok(format!("hssv_{}", hex(&bytes)))
}

/// The stored form of a token: its SHA-256, hex.
pub fn token_hash(token: &str) -> String {
    hex(&Sha256::digest(token.as_bytes()))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The WebSocket routes (live telemetry, Foxglove's protocol): the only ones that take their
/// token in the query.
const WS_PATHS: &[&str] = &["/api/v1/live", "/api/v1/foxglove"];

/// The token a request carries: the bearer header, else (for the WebSocket) `?token=`.
fn presented(req: &Request) -> Result<Option<String>, ApiError> {
    if let Some(h) = req.headers().get(header::AUTHORIZATION) {
        let text = h.to_str().unwrap_or("");
        let token = text
            .strip_prefix("Bearer ")
            .or_else(|| text.strip_prefix("bearer "))
            .map(str::trim)
            .filter(|t| !t.is_empty())
            .ok_or_else(|| unauthorized("the Authorization header must be 'Bearer <token>'"))?;
        return Ok(Some(token.to_string()));
    }
    let query = req.uri().query().unwrap_or("");
    let in_query = query.split('&').find_map(|kv| kv.strip_prefix("token=")).filter(|t| !t.is_empty());
    // Only the WebSocket upgrade takes `?token=` (browsers cannot send it a header); on other
    // routes a token in the URL would land in logs and histories.
    let upgrade = WS_PATHS.contains(&req.uri().path()) && req.headers().contains_key(header::UPGRADE);
    match in_query {
        Some(_) if !upgrade => Err(unauthorized(format!(
            "?token= is accepted only on the WebSocket upgrades ({}); send 'Authorization: Bearer <token>'",
            WS_PATHS.join(", ")
        ))),
        t => Ok(t.map(String::from)),
    }
}

fn unauthorized(message: impl Into<String>) -> ApiError {
    ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", message)
}

/// Finds the caller of a request from its token (401 when missing, unknown or revoked).
async fn identify(app: &App, token: Result<Option<String>, ApiError>) -> Result<Caller, ApiError> {
    let Some(token) = token? else {
        return Err(unauthorized(
            "this server needs an API token: send 'Authorization: Bearer <token>' \
             (an operator creates one with `hssv token create --role viewer|engineer|operator`)",
        ));
    };
    let row = app.store.token_by_hash(&token_hash(&token), now_ms()).await?;
    let row = row.ok_or_else(|| unauthorized("the API token is unknown or revoked"))?;
    let role = Role::parse(&row.role).ok_or_else(|| {
        ApiError::internal(format!("token '{}' has the unknown role '{}'", row.name, row.role))
    })?;
    Ok(Caller { name: row.name, role, auth: true, token_id: Some(row.id) })
}

/// The middleware: identifies the caller, applies [`required_role`] and the per-token rate
/// limit, and leaves the [`Caller`] in the request's extensions for the handlers.
pub async fn authorize(State(app): State<App>, mut req: Request, next: Next) -> Response {
    let caller = if app.config.no_auth {
        Caller::local()
    } else {
        match required_role(req.method(), req.uri().path()) {
            None => Caller { name: "anonymous".into(), role: Role::Viewer, auth: true, token_id: None },
            Some(role) => {
                let token = presented(&req);
                let caller = match identify(&app, token).await {
                    Ok(c) => c,
                    Err(e) => return e.into_response(),
                };
                let what = format!("{} {}", req.method(), req.uri().path());
                if let Err(e) = caller.require(role, &what) {
                    return e.into_response();
                }
                if let Some(id) = caller.token_id
                    && let Err(wait) = app.rate.take(id)
                {
                    crate::metrics::RATE_LIMITED.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let secs = wait.as_secs_f64().ceil().max(1.0) as u64;
                    let e = ApiError::new(
                        StatusCode::TOO_MANY_REQUESTS,
                        "rate_limited",
                        format!(
                            "token '{}' sent more than {} requests a second; retry in {secs} s",
                            caller.name, app.config.limits.rate_per_s
                        ),
                    );
                    return ([(header::RETRY_AFTER, secs.to_string())], e).into_response();
                }
                caller
            }
        }
    };
    let revoked = caller.token_id.map(|id| app.revocations.watch(id));
    req.extensions_mut().insert(caller);
    let Some(revoked) = revoked else { return next.run(req).await };
    // The request (a long poll, an upload) ends when its token is revoked; a WebSocket
    // takes the same event along from its extensions.
    req.extensions_mut().insert(revoked.clone());
    tokio::select! {
        r = next.run(req) => r,
        () = revoked.wait() => unauthorized("the API token was revoked during this request").into_response(),
    }
}

/// Longest token name.
const NAME_MAX: usize = 64;

/// Creates a token for `role` named `name` (default `ROLE-XXXX`); the row and the token,
/// which is shown this once. Used by `hssv token create` and `POST /api/v1/tokens`.
pub async fn create_token(
    store: &crate::store::Store,
    role: Role,
    name: Option<&str>,
) -> Result<(crate::store::TokenRow, String), ApiError> {
    let token = new_token().map_err(|e| ApiError::internal(format!("no random source for a token: {e}")))?;
    let name = match name {
        Some(n) => n.to_string(),
        None => format!("{}-{}", role.as_str(), &token_hash(&token)[..6]),
    };
    let ok = name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.@".contains(c));
    let not_a_number = name.chars().any(|c| c.is_ascii_alphabetic() || "_.@".contains(c));
    if name.is_empty() || name.len() > NAME_MAX || !ok || !not_a_number {
        return Err(ApiError::invalid(format!(
            "token name '{name}' must be 1 to {NAME_MAX} letters, digits, '-', '_', '.' or '@', \
             with a letter, '_', '.' or '@' (so it never reads as an id)"
        )));
    }
    let row = store.create_token(&name, role.as_str(), &token_hash(&token), now_ms()).await?;
    let row = row.ok_or_else(|| {
        ApiError::conflict(
            "name_taken",
            format!("a live token is already named '{name}'; revoke it first or pick another name"),
        )
    })?;
    Ok((row, token))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_policy_covers_every_route_by_method_and_path() {
        let get = Method::GET;
        let post = Method::POST;
        for public in
            ["/", "/index.html", "/assets/app.js", "/api/v1/health", "/api/v1/openapi.json", "/api/docs"]
        {
            assert_eq!(required_role(&get, public), None, "{public}");
        }
        assert_eq!(required_role(&get, "/api/v1/runs"), Some(Role::Viewer));
        assert_eq!(
            required_role(&Method::HEAD, "/api/v1/suites/3"),
            Some(Role::Viewer),
            "routes added later"
        );
        assert_eq!(required_role(&get, "/metrics"), Some(Role::Viewer));
        assert_eq!(required_role(&post, "/api/v1/runs"), Some(Role::Engineer));
        assert_eq!(required_role(&Method::DELETE, "/api/v1/vehicles/x"), Some(Role::Engineer));
        assert_eq!(required_role(&post, "/"), Some(Role::Engineer), "only reads are public");
        assert_eq!(required_role(&post, "/api/v1/health"), Some(Role::Engineer));
        assert_eq!(required_role(&get, "/api/v1/tokens"), Some(Role::Operator));
        assert_eq!(required_role(&post, "/api/v1/tokens/3/revoke"), Some(Role::Operator));
        assert_eq!(required_role(&get, "/api/v1/tokensx"), Some(Role::Viewer));
        assert_eq!(required_role(&get, "/api/v1/agents"), Some(Role::Viewer), "viewers list the agents");
        assert_eq!(required_role(&post, "/api/v1/agents"), Some(Role::Agent));
        assert_eq!(required_role(&post, "/api/v1/agents/3/claim"), Some(Role::Agent));
        assert_eq!(required_role(&get, "/api/v1/agents/3/control"), Some(Role::Agent));
    }

    #[test]
    fn the_agent_role_may_use_the_agent_protocol_and_nothing_else() {
        let who = |role| Caller { name: "x".into(), role, auth: true, token_id: None };
        let agent = who(Role::Agent);
        assert!(agent.require(Role::Agent, "claim").is_ok());
        for other in [Role::Viewer, Role::Engineer, Role::Operator] {
            assert!(agent.require(other, "anything else").is_err(), "{other:?}");
        }
        assert!(who(Role::Operator).require(Role::Agent, "claim").is_ok(), "operators may act as agents");
        for role in [Role::Viewer, Role::Engineer] {
            let e = who(role).require(Role::Agent, "POST /api/v1/agents/1/claim").unwrap_err();
            assert!(e.message.contains("needs the agent role"), "{}", e.message);
        }
        assert_eq!(Role::parse("agent"), Some(Role::Agent));
    }

    #[test]
    fn tokens_are_random_and_stored_as_their_sha256() {
        let a = new_token().unwrap();
        let b = new_token().unwrap();
        assert_ne!(a, b);
        assert!(a.starts_with("hssv_") && a.len() == 69, "{a}");
        // SHA-256("abc"), the published test vector.
        assert_eq!(token_hash("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        assert!(Role::Viewer < Role::Engineer && Role::Engineer < Role::Operator);
        assert_eq!(Role::parse("admin"), None);
        assert_eq!(Role::names(), "agent, viewer, engineer, operator");
    }
}
