//! Tunnel sessions through the API: open, close, note, and read a session and its notes.
//! Each call answers the server's [`Reply`]; its status says whether the typed body is there
//! (`Reply::parse` into `api::Session`, `api::Note`, `api::NoteList`).

use crate::{Client, ClientError, Reply};
use api::{NewNote, NewSession};

impl Client {
    /// `POST /api/v1/sessions`: opens a session (201 with the `api::Session`).
    pub async fn open_session(&self, session: &NewSession) -> Result<Reply, ClientError> {
        self.post("/api/v1/sessions", session).await
    }

    /// `POST /api/v1/sessions/{id}/close` (200 with the closed `api::Session`, 409 when closed).
    pub async fn close_session(&self, id: i64) -> Result<Reply, ClientError> {
        self.post_json(&format!("/api/v1/sessions/{id}/close"), &serde_json::json!({})).await
    }

    /// `POST /api/v1/sessions/{id}/notes` (201 with the `api::Note`).
    pub async fn note(&self, id: i64, text: &str) -> Result<Reply, ClientError> {
        self.post(&format!("/api/v1/sessions/{id}/notes"), &NewNote { text: text.to_string() }).await
    }

    /// `GET /api/v1/sessions/{id}` (the `api::Session`).
    pub async fn session(&self, id: i64) -> Result<Reply, ClientError> {
        self.get(&format!("/api/v1/sessions/{id}")).await
    }

    /// `GET /api/v1/sessions/{id}/report` (the `api::SessionReport`).
    pub async fn session_report(&self, id: i64) -> Result<Reply, ClientError> {
        self.get(&format!("/api/v1/sessions/{id}/report")).await
    }

    /// `GET /api/v1/sessions/{id}/report.html`: the report as one offline HTML page.
    pub async fn session_report_html(&self, id: i64) -> Result<Reply, ClientError> {
        self.get(&format!("/api/v1/sessions/{id}/report.html")).await
    }

    /// `GET /api/v1/sessions/{id}/notes` (the `api::NoteList`).
    pub async fn session_notes(&self, id: i64) -> Result<Reply, ClientError> {
        self.get(&format!("/api/v1/sessions/{id}/notes")).await
    }
}
