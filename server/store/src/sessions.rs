//! Tunnel sessions: the day at the tunnel as one record. A session is opened and closed by an
//! operator, at most one is open at a time (the `open_slot` column holds 1 while it is open),
//! and its runs are those queued while it was open, so a run row never names its session.
//! Notes are time-stamped and name the run that was running when they were written.

use super::{Store, StoreResult};
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

/// One session as stored; the lists are JSON text (`controllers_json`, `crew_json`).
#[derive(Clone, Debug, PartialEq)]
pub struct SessionRow {
    pub id: i64,
    pub tunnel: String,
    pub vehicle: String,
    pub controllers_json: String,
    pub crew_json: String,
    pub purpose: String,
    pub preconditions_json: Option<String>,
    pub opened_by: String,
    pub opened_at: i64,
    pub closed_by: Option<String>,
    pub closed_at: Option<i64>,
}

impl SessionRow {
    /// Whether the session is still open.
    pub fn is_open(&self) -> bool {
        self.closed_at.is_none()
    }
}

/// What opening a session stores (the store numbers it).
#[derive(Clone, Debug)]
pub struct NewSession {
    pub tunnel: String,
    pub vehicle: String,
    pub controllers_json: String,
    pub crew_json: String,
    pub purpose: String,
    pub preconditions_json: Option<String>,
    pub opened_by: String,
    pub opened_at: i64,
}

/// One note of a session.
#[derive(Clone, Debug, PartialEq)]
pub struct NoteRow {
    pub id: i64,
    pub session_id: i64,
    /// The run that was running when the note was written.
    pub run_id: Option<i64>,
    pub author: String,
    pub at: i64,
    pub text: String,
}

/// One reading of the tunnel's conditions as stored (docs/model.md §14).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConditionsRow {
    /// When it was read, ms since the Unix epoch.
    pub at: i64,
    pub speed_m_s: f64,
    pub static_pressure_pa: f64,
    pub water_temp_c: f64,
    pub cavity_pressure_pa: f64,
    pub sigma: f64,
    /// The cavity's state: established, and ventilation air flowing (`None`: a reading
    /// stored before the state was kept).
    pub cavity_established: Option<bool>,
    pub ventilated: Option<bool>,
}

/// A run's conditions: the reading at its start, which its predictions used, the vehicle
/// file's values it replaced, and its readings while it flew (at most one a second), which
/// go to the session's record of the day.
#[derive(Clone, Debug, PartialEq)]
pub struct RunConditionsRow {
    pub start: ConditionsRow,
    pub file_speed_m_s: f64,
    pub file_sigma: f64,
    pub samples: Vec<ConditionsRow>,
}

/// What closing a session found.
#[derive(Clone, Debug, PartialEq)]
pub enum Closed {
    /// Closed now.
    Now(SessionRow),
    /// It was closed already (by whom and when the row says).
    Already(SessionRow),
    /// No such session.
    Missing,
}

/// Why a note was not added.
#[derive(Clone, Debug, PartialEq)]
pub enum NoteRefused {
    /// No such session.
    Missing,
    /// The session is closed (its row says when).
    Closed(Box<SessionRow>),
}

impl FromRow<'_, AnyRow> for SessionRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            id: r.try_get("id")?,
            tunnel: r.try_get("tunnel")?,
            vehicle: r.try_get("vehicle")?,
            controllers_json: r.try_get("controllers_json")?,
            crew_json: r.try_get("crew_json")?,
            purpose: r.try_get("purpose")?,
            preconditions_json: r.try_get("preconditions_json")?,
            opened_by: r.try_get("opened_by")?,
            opened_at: r.try_get("opened_at")?,
            closed_by: r.try_get("closed_by")?,
            closed_at: r.try_get("closed_at")?,
        })
    }
}

impl FromRow<'_, AnyRow> for ConditionsRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            at: r.try_get("at")?,
            speed_m_s: r.try_get("speed_m_s")?,
            static_pressure_pa: r.try_get("static_pressure_pa")?,
            water_temp_c: r.try_get("water_temp_c")?,
            cavity_pressure_pa: r.try_get("cavity_pressure_pa")?,
            sigma: r.try_get("sigma")?,
            cavity_established: r.try_get::<Option<i64>, _>("cavity_established")?.map(|v| v != 0),
            ventilated: r.try_get::<Option<i64>, _>("ventilated")?.map(|v| v != 0),
        })
    }
}

impl FromRow<'_, AnyRow> for NoteRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            id: r.try_get("id")?,
            session_id: r.try_get("session_id")?,
            run_id: r.try_get("run_id")?,
            author: r.try_get("author")?,
            at: r.try_get("at")?,
            text: r.try_get("text")?,
        })
    }
}

const COLUMNS: &str = "SELECT id, tunnel, vehicle, controllers_json, crew_json, purpose, preconditions_json, \
                       opened_by, opened_at, closed_by, closed_at FROM sessions";
const CONDITION_COLUMNS: &str = "at, speed_m_s, static_pressure_pa, water_temp_c, cavity_pressure_pa, sigma, cavity_established, ventilated";
const NOTE_COLUMNS: &str = "SELECT id, session_id, run_id, author, at, text FROM session_notes";

impl Store {
    /// Opens a session; `None` when another one is open (its row is [`Store::open_session`]).
    pub async fn put_session(&self, s: &NewSession) -> StoreResult<Option<SessionRow>> {
        let mut tx = self.writer.begin().await?;
        self.lock_versions(&mut tx, "sessions").await?;
        let open: Option<i64> = sqlx::query_scalar("SELECT id FROM sessions WHERE open_slot = 1")
            .fetch_optional(&mut *tx)
            .await?;
        if open.is_some() {
            return Ok(None);
        }
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO sessions (tunnel, vehicle, controllers_json, crew_json, purpose, preconditions_json, \
             opened_by, opened_at, open_slot) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, 1) RETURNING id",
        )
        .bind(&s.tunnel)
        .bind(&s.vehicle)
        .bind(&s.controllers_json)
        .bind(&s.crew_json)
        .bind(&s.purpose)
        .bind(&s.preconditions_json)
        .bind(&s.opened_by)
        .bind(s.opened_at)
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Some(SessionRow {
            id,
            tunnel: s.tunnel.clone(),
            vehicle: s.vehicle.clone(),
            controllers_json: s.controllers_json.clone(),
            crew_json: s.crew_json.clone(),
            purpose: s.purpose.clone(),
            preconditions_json: s.preconditions_json.clone(),
            opened_by: s.opened_by.clone(),
            opened_at: s.opened_at,
            closed_by: None,
            closed_at: None,
        }))
    }

    /// One session by id.
    pub async fn session(&self, id: i64) -> StoreResult<Option<SessionRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} WHERE id = $1")))
            .bind(id)
            .fetch_optional(&self.reader)
            .await?)
    }

    /// The open session, if any.
    pub async fn open_session(&self) -> StoreResult<Option<SessionRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} WHERE open_slot = 1")))
            .fetch_optional(&self.reader)
            .await?)
    }

    /// The newest `limit` sessions, newest first.
    pub async fn list_sessions(&self, limit: i64) -> StoreResult<Vec<SessionRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} ORDER BY id DESC LIMIT $1")))
            .bind(limit)
            .fetch_all(&self.reader)
            .await?)
    }

    /// The ids of the runs queued while `s` was open, oldest first.
    pub async fn session_run_ids(&self, s: &SessionRow) -> StoreResult<Vec<i64>> {
        Ok(sqlx::query_scalar(
            "SELECT id FROM runs WHERE submitted_at >= $1 AND ($2 IS NULL OR submitted_at < $2) ORDER BY id",
        )
        .bind(s.opened_at)
        .bind(s.closed_at)
        .fetch_all(&self.reader)
        .await?)
    }

    /// How many notes session `id` holds.
    pub async fn session_note_count(&self, id: i64) -> StoreResult<i64> {
        Ok(sqlx::query_scalar("SELECT count(*) FROM session_notes WHERE session_id = $1")
            .bind(id)
            .fetch_one(&self.reader)
            .await?)
    }

    /// Closes session `id` at `at` by `by`, unless it is closed already.
    pub async fn close_session(&self, id: i64, by: &str, at: i64) -> StoreResult<Closed> {
        let mut tx = self.writer.begin().await?;
        let Some(row) = session_in(&mut tx, id).await? else {
            return Ok(Closed::Missing);
        };
        if !row.is_open() {
            return Ok(Closed::Already(row));
        }
        // A session closes no earlier than it opened, whatever the clock did meanwhile.
        let at = at.max(row.opened_at);
        sqlx::query(
            "UPDATE sessions SET closed_by = $1, closed_at = $2, open_slot = NULL WHERE id = $3 AND open_slot = 1",
        )
        .bind(by)
        .bind(at)
        .bind(id)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Closed::Now(SessionRow { closed_by: Some(by.to_string()), closed_at: Some(at), ..row }))
    }

    /// Adds a note to the open session `session_id`, attached to the session's run that is
    /// running now (the one started last when several are).
    pub async fn add_note(
        &self,
        session_id: i64,
        author: &str,
        at: i64,
        text: &str,
    ) -> StoreResult<Result<NoteRow, NoteRefused>> {
        let mut tx = self.writer.begin().await?;
        let Some(row) = session_in(&mut tx, session_id).await? else {
            return Ok(Err(NoteRefused::Missing));
        };
        if !row.is_open() {
            return Ok(Err(NoteRefused::Closed(Box::new(row))));
        }
        let run_id: Option<i64> = sqlx::query_scalar(
            "SELECT id FROM runs WHERE status = 'running' AND submitted_at >= $1 \
             ORDER BY started_at DESC, id DESC LIMIT 1",
        )
        .bind(row.opened_at)
        .fetch_optional(&mut *tx)
        .await?;
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO session_notes (session_id, run_id, author, at, text) VALUES ($1, $2, $3, $4, $5) \
             RETURNING id",
        )
        .bind(session_id)
        .bind(run_id)
        .bind(author)
        .bind(at)
        .bind(text)
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Ok(NoteRow { id, session_id, run_id, author: author.to_string(), at, text: text.to_string() }))
    }

    /// A session's notes, oldest first.
    pub async fn session_notes(&self, session_id: i64) -> StoreResult<Vec<NoteRow>> {
        self.notes_where("session_id", session_id).await
    }

    /// The notes written during run `run_id`, oldest first.
    pub async fn run_notes(&self, run_id: i64) -> StoreResult<Vec<NoteRow>> {
        self.notes_where("run_id", run_id).await
    }

    /// The session a run belongs to: the one open when it was queued.
    pub async fn session_of_run(&self, run_id: i64) -> StoreResult<Option<SessionRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{COLUMNS} WHERE id = (SELECT s.id FROM sessions s, runs r WHERE r.id = $1 AND r.submitted_at >= s.opened_at \
             AND (s.closed_at IS NULL OR r.submitted_at < s.closed_at) ORDER BY s.id DESC LIMIT 1)"
        )))
        .bind(run_id)
        .fetch_optional(&self.reader)
        .await?)
    }

    /// The preconditions of the session run `run_id` belongs to, if it states any; a stored
    /// text that no longer reads as them is a value that cannot be decoded, never "any".
    pub async fn run_preconditions(&self, run_id: i64) -> StoreResult<Option<api::Preconditions>> {
        let Some(s) = self.session_of_run(run_id).await? else { return Ok(None) };
        s.preconditions_json
            .map(|j| serde_json::from_str(&j).map_err(|e| sqlx::Error::Decode(Box::new(e)).into()))
            .transpose()
    }

    /// The conditions run `run_id` started on, with the vehicle file's speed and σ (no samples).
    pub async fn run_conditions(&self, run_id: i64) -> StoreResult<Option<RunConditionsRow>> {
        let row = sqlx::query(sqlx::AssertSqlSafe(format!(
            "SELECT {CONDITION_COLUMNS}, file_speed_m_s, file_sigma FROM run_conditions WHERE run_id = $1"
        )))
        .bind(run_id)
        .fetch_optional(&self.reader)
        .await?;
        row.map(|r| {
            Ok::<_, sqlx::Error>(RunConditionsRow {
                start: ConditionsRow::from_row(&r)?,
                file_speed_m_s: r.try_get("file_speed_m_s")?,
                file_sigma: r.try_get("file_sigma")?,
                samples: Vec::new(),
            })
        })
        .transpose()
        .map_err(Into::into)
    }

    /// The session's conditions over the day, oldest first (the first `limit`).
    pub async fn session_conditions(&self, session_id: i64, limit: i64) -> StoreResult<Vec<ConditionsRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "SELECT {CONDITION_COLUMNS} FROM session_conditions WHERE session_id = $1 ORDER BY at LIMIT $2"
        )))
        .bind(session_id)
        .bind(limit)
        .fetch_all(&self.reader)
        .await?)
    }

    /// The notes whose `column` (a column name of this file, never input) is `id`, oldest first.
    async fn notes_where(&self, column: &'static str, id: i64) -> StoreResult<Vec<NoteRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{NOTE_COLUMNS} WHERE {column} = $1 ORDER BY at, id")))
            .bind(id)
            .fetch_all(&self.reader)
            .await?)
    }
}

/// Session `id` as read inside the transaction `tx` (the writer's), if it exists.
async fn session_in(tx: &mut sqlx::Transaction<'_, sqlx::Any>, id: i64) -> StoreResult<Option<SessionRow>> {
    Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} WHERE id = $1")))
        .bind(id)
        .fetch_optional(&mut **tx)
        .await?)
}

/// Stores run `run_id`'s conditions inside `tx`: its start (once) and its readings into the
/// record of the session it belongs to, if any (one reading per ms, the first kept).
pub(super) async fn add_run_conditions(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    run_id: i64,
    c: &RunConditionsRow,
) -> StoreResult<()> {
    let q = sqlx::query(sqlx::AssertSqlSafe(format!(
        "INSERT INTO run_conditions (run_id, {CONDITION_COLUMNS}, file_speed_m_s, file_sigma) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11) ON CONFLICT (run_id) DO NOTHING"
    )));
    bind_reading(q.bind(run_id), &c.start)
        .bind(c.file_speed_m_s)
        .bind(c.file_sigma)
        .execute(&mut **tx)
        .await?;
    let session: Option<i64> = sqlx::query_scalar(
        "SELECT s.id FROM sessions s, runs r WHERE r.id = $1 AND r.submitted_at >= s.opened_at \
         AND (s.closed_at IS NULL OR r.submitted_at < s.closed_at) ORDER BY s.id DESC LIMIT 1",
    )
    .bind(run_id)
    .fetch_optional(&mut **tx)
    .await?;
    let Some(session) = session else { return Ok(()) };
    for r in std::iter::once(&c.start).chain(&c.samples) {
        let q = sqlx::query(sqlx::AssertSqlSafe(format!(
            "INSERT INTO session_conditions (session_id, {CONDITION_COLUMNS}) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9) \
             ON CONFLICT (session_id, at) DO NOTHING"
        )));
        bind_reading(q.bind(session), r).execute(&mut **tx).await?;
    }
    Ok(())
}

/// Binds one reading's values in the order of [`CONDITION_COLUMNS`].
fn bind_reading<'q>(
    q: sqlx::query::Query<'q, sqlx::Any, sqlx::any::AnyArguments>,
    r: &ConditionsRow,
) -> sqlx::query::Query<'q, sqlx::Any, sqlx::any::AnyArguments> {
    q.bind(r.at)
        .bind(r.speed_m_s)
        .bind(r.static_pressure_pa)
        .bind(r.water_temp_c)
        .bind(r.cavity_pressure_pa)
        .bind(r.sigma)
        .bind(r.cavity_established.map(i64::from))
        .bind(r.ventilated.map(i64::from))
}
