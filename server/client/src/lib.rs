//! A small client of the server's API for `hssv submit`, `hssv runs` and the tests: plain
//! HTTP/1.1 on hyper (one connection per request, no TLS) and the live WebSocket on
//! tungstenite; [`agent`] is the agent's side of the lease protocol on it. Needs a Tokio
//! runtime.

pub mod agent;
mod sessions;

use futures_util::{SinkExt, StreamExt};
use http_body_util::{BodyExt, Full};
use hyper::Request;
use hyper::body::Bytes;
use hyper_util::rt::TokioIo;
use serde_json::Value;
use tokio::net::TcpStream;
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

/// What can go wrong talking to the server; each keeps the error it came from.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("server URL '{url}' {why}")]
    BadUrl { url: String, why: &'static str },
    #[error("cannot reach the server at {url}: {source} (is `hssv serve` running?)")]
    Connect { url: String, source: std::io::Error },
    #[error("{what}: {source}")]
    Http { what: String, source: hyper::Error },
    #[error("bad request {what}: {source}")]
    Request { what: String, source: hyper::http::Error },
    #[error("HTTP {status}: the answer is not JSON ({source}): {start}")]
    NotJson { status: u16, start: String, source: serde_json::Error },
    #[error("HTTP {status}: the answer is not the expected {expected} ({source}): {problem}")]
    Unexpected { status: u16, expected: &'static str, problem: String, source: serde_json::Error },
    #[error("{what}: the body: {source}")]
    Body { what: String, source: serde_json::Error },
    #[error("WebSocket {url}: HTTP {status}: {body}")]
    Refused { url: String, status: u16, body: String },
    #[error("WebSocket {url}: {source}")]
    WebSocket { url: String, source: Box<tokio_tungstenite::tungstenite::Error> },
    #[error("the API token cannot be sent: {0}")]
    Token(#[from] hyper::header::InvalidHeaderValue),
    #[error("live: {0}")]
    Live(Box<tokio_tungstenite::tungstenite::Error>),
    #[error("live: not JSON: {0}")]
    LiveNotJson(serde_json::Error),
}

/// The command line reports a client error as its message.
impl From<ClientError> for String {
    fn from(e: ClientError) -> Self {
        e.to_string()
    }
}

/// Where the server is: `http://HOST:PORT` (an optional path prefix is kept).
#[derive(Clone, Debug)]
pub struct Client {
    host: String,
    port: u16,
    prefix: String,
    /// Sent as `Authorization: Bearer` on every request and the WebSocket handshake.
    token: Option<String>,
}

/// A response: status, headers (lower-case names) and the whole body.
#[derive(Clone, Debug)]
pub struct Reply {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Reply {
    /// The body as JSON (an error names the status and shows the start of the body).
    pub fn json(&self) -> Result<Value, ClientError> {
        serde_json::from_slice(&self.body).map_err(|source| {
            let text = String::from_utf8_lossy(&self.body);
            let start: String = text.chars().take(200).collect();
            ClientError::NotJson { status: self.status, start, source }
        })
    }

    /// The body as a typed answer of the API (an error names the status and the problem).
    pub fn parse<T: serde::de::DeserializeOwned>(&self) -> Result<T, ClientError> {
        serde_json::from_slice(&self.body).map_err(|source| ClientError::Unexpected {
            status: self.status,
            expected: std::any::type_name::<T>(),
            problem: self.problem(),
            source,
        })
    }

    /// The body as text.
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }

    /// A header's value by (lower-case) name.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str())
    }

    /// "code: message" of an error response, with a script's located errors one a line.
    pub fn problem(&self) -> String {
        match self.json() {
            Ok(v) => {
                let mut s = format!(
                    "{} ({}): {}",
                    v["code"].as_str().unwrap_or("error"),
                    self.status,
                    v["message"].as_str().unwrap_or("")
                );
                for e in v["errors"].as_array().into_iter().flatten() {
                    match (e["line"].as_u64(), e["column"].as_u64()) {
                        (Some(l), Some(c)) => s.push_str(&format!(
                            "\n  line {l}, column {c}: {}",
                            e["message"].as_str().unwrap_or("")
                        )),
                        _ => s.push_str(&format!("\n  {}", e["message"].as_str().unwrap_or(""))),
                    }
                }
                s
            }
            Err(_) => format!("HTTP {}: {}", self.status, self.text()),
        }
    }
}

impl Client {
    /// A client of the server at `url` (`http://127.0.0.1:8080`) with the API token in
    /// `HSSV_TOKEN` when set; `https` is not supported.
    pub fn new(url: &str) -> Result<Self, ClientError> {
        let token = std::env::var("HSSV_TOKEN").ok().filter(|t| !t.trim().is_empty());
        Ok(Self { token: token.map(|t| t.trim().to_string()), ..Self::parse(url)? })
    }

    /// A client of the server at `url` sending `token` (and no token for `""`).
    pub fn with_token(url: &str, token: &str) -> Result<Self, ClientError> {
        Ok(Self { token: Some(token.to_string()).filter(|t| !t.is_empty()), ..Self::parse(url)? })
    }

    /// The same server with another token (`None`: none).
    pub fn token(&self, token: Option<&str>) -> Self {
        Self { token: token.map(String::from), ..self.clone() }
    }

    fn parse(url: &str) -> Result<Self, ClientError> {
        let bad = |why| ClientError::BadUrl { url: url.to_string(), why };
        let rest = url
            .strip_prefix("http://")
            .ok_or_else(|| bad("must start with http:// (e.g. http://127.0.0.1:8080)"))?;
        let (authority, prefix) = match rest.find('/') {
            Some(i) => (&rest[..i], rest[i..].trim_end_matches('/')),
            None => (rest, ""),
        };
        let (host, port) = match authority.rsplit_once(':') {
            Some((h, p)) if !h.is_empty() => {
                (h.to_string(), p.parse::<u16>().map_err(|_| bad("has a bad port"))?)
            }
            _ if !authority.is_empty() => (authority.to_string(), 80),
            _ => return Err(bad("has no host")),
        };
        let host = host.trim_start_matches('[').trim_end_matches(']').to_string();
        Ok(Self { host, port, prefix: prefix.to_string(), token: None })
    }

    /// The base URL.
    pub fn url(&self) -> String {
        let host = if self.host.contains(':') { format!("[{}]", self.host) } else { self.host.clone() };
        format!("http://{host}:{}{}", self.port, self.prefix)
    }

    async fn connect(&self) -> Result<TcpStream, ClientError> {
        let s = TcpStream::connect((self.host.as_str(), self.port))
            .await
            .map_err(|source| ClientError::Connect { url: self.url(), source })?;
        let _ = s.set_nodelay(true);
        Ok(s)
    }

    /// Sends one request; `body` is (content type, bytes).
    pub async fn send(
        &self,
        method: &str,
        path: &str,
        body: Option<(&str, Vec<u8>)>,
    ) -> Result<Reply, ClientError> {
        self.send_with(method, path, &[], body).await
    }

    /// Sends one request with extra headers (e.g. `x-request-id`).
    pub async fn send_with(
        &self,
        method: &str,
        path: &str,
        headers: &[(&str, &str)],
        body: Option<(&str, Vec<u8>)>,
    ) -> Result<Reply, ClientError> {
        let stream = self.connect().await?;
        let (mut sender, conn) =
            hyper::client::conn::http1::handshake(TokioIo::new(stream)).await.map_err(|source| {
                ClientError::Http { what: format!("HTTP handshake with {}", self.url()), source }
            })?;
        let conn = tokio::spawn(conn);
        let mut req = Request::builder()
            .method(method)
            .uri(format!("{}{path}", self.prefix))
            .header(hyper::header::HOST, format!("{}:{}", self.host, self.port));
        if let Some(t) = &self.token {
            req = req.header(hyper::header::AUTHORIZATION, format!("Bearer {t}"));
        }
        for (k, v) in headers {
            req = req.header(*k, *v);
        }
        let bytes = match body {
            Some((ct, b)) => {
                req = req.header(hyper::header::CONTENT_TYPE, ct);
                Bytes::from(b)
            }
            None => Bytes::new(),
        };
        let req = req
            .body(Full::new(bytes))
            .map_err(|source| ClientError::Request { what: format!("{method} {path}"), source })?;
        let resp = sender
            .send_request(req)
            .await
            .map_err(|source| ClientError::Http { what: format!("{method} {path}"), source })?;
        let status = resp.status().as_u16();
        let headers = resp
            .headers()
            .iter()
            .map(|(k, v)| (k.as_str().to_string(), v.to_str().unwrap_or("").to_string()))
            .collect();
        let body = resp.into_body().collect().await.map_err(|source| ClientError::Http {
            what: format!("{method} {path}: reading the answer"),
            source,
        })?;
        conn.abort();
        Ok(Reply { status, headers, body: body.to_bytes().to_vec() })
    }

    /// `GET path`.
    pub async fn get(&self, path: &str) -> Result<Reply, ClientError> {
        self.send("GET", path, None).await
    }

    /// `POST path` with a JSON body.
    pub async fn post_json(&self, path: &str, body: &Value) -> Result<Reply, ClientError> {
        self.send("POST", path, Some(("application/json", body.to_string().into_bytes()))).await
    }

    /// `POST path` with a typed request body (one of `api`'s request types).
    pub async fn post<T: serde::Serialize>(&self, path: &str, body: &T) -> Result<Reply, ClientError> {
        let bytes = serde_json::to_vec(body)
            .map_err(|source| ClientError::Body { what: format!("POST {path}"), source })?;
        self.send("POST", path, Some(("application/json", bytes))).await
    }

    /// Opens the live WebSocket; `query` is e.g. `status=true&run=3&rate_hz=10` (or empty).
    pub async fn live(&self, query: &str) -> Result<Live, ClientError> {
        let stream = self.connect().await?;
        let host = if self.host.contains(':') { format!("[{}]", self.host) } else { self.host.clone() };
        let q = if query.is_empty() { String::new() } else { format!("?{query}") };
        let url = format!("ws://{host}:{}{}/api/v1/live{q}", self.port, self.prefix);
        let mut req = url.as_str().into_client_request().map_err(|e| live_error(&url, e))?;
        if let Some(t) = &self.token {
            req.headers_mut().insert(hyper::header::AUTHORIZATION, format!("Bearer {t}").parse()?);
        }
        let (ws, _) = tokio_tungstenite::client_async(req, stream).await.map_err(|e| live_error(&url, e))?;
        Ok(Live { ws })
    }
}

/// A refused handshake names the server's problem (e.g. 401 `unauthorized`).
fn live_error(url: &str, e: tokio_tungstenite::tungstenite::Error) -> ClientError {
    if let tokio_tungstenite::tungstenite::Error::Http(resp) = &e {
        let body = resp.body().as_deref().map(String::from_utf8_lossy).unwrap_or_default().into_owned();
        return ClientError::Refused { url: url.to_string(), status: resp.status().as_u16(), body };
    }
    ClientError::WebSocket { url: url.to_string(), source: Box::new(e) }
}

/// A live connection: send subscription messages, read JSON messages.
pub struct Live {
    ws: WebSocketStream<TcpStream>,
}

impl Live {
    /// Sends one JSON message.
    pub async fn send(&mut self, v: &Value) -> Result<(), ClientError> {
        self.ws.send(Message::text(v.to_string())).await.map_err(|e| ClientError::Live(Box::new(e)))
    }

    /// Sends one text frame as it is (e.g. something that is not JSON).
    pub async fn send_text(&mut self, text: &str) -> Result<(), ClientError> {
        self.ws.send(Message::text(text.to_string())).await.map_err(|e| ClientError::Live(Box::new(e)))
    }

    /// The next JSON message; `None` when the server closed the connection.
    pub async fn next(&mut self) -> Result<Option<Value>, ClientError> {
        loop {
            match self.ws.next().await {
                None | Some(Ok(Message::Close(_))) => return Ok(None),
                Some(Ok(Message::Text(t))) => {
                    return serde_json::from_str(t.as_str()).map(Some).map_err(ClientError::LiveNotJson);
                }
                Some(Ok(_)) => {}
                Some(Err(e)) => return Err(ClientError::Live(Box::new(e))),
            }
        }
    }

    /// The next JSON message, or `Ok(None)` when `deadline` passes or the server closed.
    pub async fn next_before(
        &mut self,
        deadline: tokio::time::Instant,
    ) -> Result<Option<Value>, ClientError> {
        match tokio::time::timeout_at(deadline, self.next()).await {
            Ok(r) => r,
            Err(_) => Ok(None),
        }
    }

    /// Closes the connection politely.
    pub async fn close(mut self) {
        let _ = self.ws.close(None).await;
    }
}
