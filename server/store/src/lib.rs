//! The store (design decision 4), on SQLite (the embedded default) or PostgreSQL (a lab's
//! shared database, design decision 7): scenarios and their versions, runs, metrics,
//! checks, events, artifacts, campaigns and uploaded controllers. All SQL of the server
//! lives in this module; callers get typed rows.
//!
//! Every query is written once for both, through sqlx's `Any` driver with `$N` placeholders
//! (SQLite reads them too); [`Backend`] holds the few places where the dialects differ.
//! On SQLite: one writer connection (SQLite allows one writer at a time; queueing writes in
//! the pool avoids busy errors) and a few read-only connections, in WAL mode so reads never
//! wait for a write. On PostgreSQL: one pool of connections.

mod agents;
mod campaigns;
mod controllers;
mod promotion;
mod runs;
mod scenarios;
mod sessions;
mod suites;
mod tokens;
mod trends;
mod vehicles;

pub use agents::{AgentRow, AttemptRow, Claim, ClaimedRun, Expired, HeldRun, NewAgent};
pub use campaigns::{CampaignRow, NewCampaign};
pub use controllers::ControllerRow;
pub use promotion::{ControllerStateRow, RunOverrideRow};
pub use runs::{
    ArtifactRow, CheckRow, EventRow, FinishedRun, NewRun, Recovered, RunDetails, RunFilter, RunRow,
    RunStatus, Submission, Submitted, status_event,
};
pub use scenarios::{ScenarioRow, VersionRow};
pub use sessions::{Closed, ConditionsRow, NewSession, NoteRefused, NoteRow, RunConditionsRow, SessionRow};
pub use suites::{SuiteCase, SuiteFailure, SuiteResult, SuiteRow};
pub use tokens::TokenRow;
pub use trends::TrendPoint;
pub use vehicles::{NewVehicle, VehicleRow};

use sqlx::any::AnyPoolOptions;
use sqlx::migrate::{Migration, MigrationType, Migrator};
use sqlx::sqlite::SqliteConnectOptions;
use sqlx::{AnyConnection, AnyPool};
use sqlx::{ConnectOptions, Executor, SqlSafeStr};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// One migration compiled into this binary: (version, description, SQL).
type Embedded = (i64, &'static str, &'static str);

/// The SQLite migrations, oldest first.
const SQLITE_MIGRATIONS: &[Embedded] = &[
    (1, "initial", include_str!("../../../migrations/sqlite/0001_initial.sql")),
    (2, "tokens", include_str!("../../../migrations/sqlite/0002_tokens.sql")),
    (3, "suites", include_str!("../../../migrations/sqlite/0003_suites.sql")),
    (4, "vehicles", include_str!("../../../migrations/sqlite/0004_vehicles.sql")),
    (5, "rig", include_str!("../../../migrations/sqlite/0005_rig.sql")),
    (6, "agents", include_str!("../../../migrations/sqlite/0006_agents.sql")),
    (8, "campaign_stats", include_str!("../../../migrations/sqlite/0008_campaign_stats.sql")),
    (9, "cancel reason", include_str!("../../../migrations/sqlite/0009_cancel_reason.sql")),
    (10, "controller states", include_str!("../../../migrations/sqlite/0010_controller_states.sql")),
    (11, "check fields", include_str!("../../../migrations/sqlite/0011_check_fields.sql")),
    (12, "promotion suites", include_str!("../../../migrations/sqlite/0012_promotion_suites.sql")),
    (13, "embedded agent", include_str!("../../../migrations/sqlite/0013_embedded_agent.sql")),
    (14, "sessions", include_str!("../../../migrations/sqlite/0014_sessions.sql")),
    (15, "cavity state", include_str!("../../../migrations/sqlite/0015_cavity_state.sql")),
    (16, "check bound_from", include_str!("../../../migrations/sqlite/0016_check_bound_from.sql")),
    (17, "campaign merged statistics", include_str!("../../../migrations/sqlite/0017_campaign_merged.sql")),
    (18, "error class", include_str!("../../../migrations/sqlite/0018_error_class.sql")),
];

/// The PostgreSQL twins of [`SQLITE_MIGRATIONS`], numbered the same.
const POSTGRES_MIGRATIONS: &[Embedded] = &[
    (1, "initial", include_str!("../../../migrations/postgres/0001_initial.sql")),
    (2, "tokens", include_str!("../../../migrations/postgres/0002_tokens.sql")),
    (3, "suites", include_str!("../../../migrations/postgres/0003_suites.sql")),
    (4, "vehicles", include_str!("../../../migrations/postgres/0004_vehicles.sql")),
    (5, "rig", include_str!("../../../migrations/postgres/0005_rig.sql")),
    (6, "agents", include_str!("../../../migrations/postgres/0006_agents.sql")),
    (8, "campaign_stats", include_str!("../../../migrations/postgres/0008_campaign_stats.sql")),
    (9, "cancel reason", include_str!("../../../migrations/postgres/0009_cancel_reason.sql")),
    (10, "controller states", include_str!("../../../migrations/postgres/0010_controller_states.sql")),
    (11, "check fields", include_str!("../../../migrations/postgres/0011_check_fields.sql")),
    (12, "promotion suites", include_str!("../../../migrations/postgres/0012_promotion_suites.sql")),
    (13, "embedded agent", include_str!("../../../migrations/postgres/0013_embedded_agent.sql")),
    (14, "sessions", include_str!("../../../migrations/postgres/0014_sessions.sql")),
    (15, "cavity state", include_str!("../../../migrations/postgres/0015_cavity_state.sql")),
    (16, "check bound_from", include_str!("../../../migrations/postgres/0016_check_bound_from.sql")),
    (17, "campaign merged statistics", include_str!("../../../migrations/postgres/0017_campaign_merged.sql")),
    (18, "error class", include_str!("../../../migrations/postgres/0018_error_class.sql")),
];

/// Read-only connections for queries on SQLite (writes go through the one writer).
const READERS: u32 = 4;
/// Connections to PostgreSQL (it takes concurrent writers; claims lock rows, not tables).
const PG_CONNECTIONS: u32 = 8;
/// How long opening a database may take before it is reported unreachable.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

/// Where the store lives: an SQLite file (the embedded default) or a PostgreSQL database.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Location {
    /// The SQLite file, created when missing.
    Sqlite(PathBuf),
    /// A `postgres://USER[:PASSWORD]@HOST:PORT/DB` URL; the database must exist.
    Postgres(String),
}

impl Location {
    /// Reads a database URL: `postgres://…` / `postgresql://…`, or `sqlite:PATH`; anything
    /// else is refused with the URL in the message (a password in it is hidden).
    pub fn parse(url: &str) -> Result<Self, StoreError> {
        if url.starts_with("postgres://") || url.starts_with("postgresql://") {
            url.parse::<sqlx::postgres::PgConnectOptions>()
                .map_err(|e| StoreError::BadUrl { url: redact(url), reason: e.to_string() })?;
            Ok(Self::Postgres(url.to_string()))
        } else if let Some(path) = url.strip_prefix("sqlite://").or_else(|| url.strip_prefix("sqlite:")) {
            if path.is_empty() {
                return Err(StoreError::BadUrl {
                    url: url.into(),
                    reason: "no file path after sqlite:".into(),
                });
            }
            Ok(Self::Sqlite(PathBuf::from(path)))
        } else {
            Err(StoreError::BadUrl {
                url: redact(url),
                reason: "expected postgres://USER@HOST:PORT/DB or sqlite:PATH".into(),
            })
        }
    }

    /// The location for messages (a password is hidden).
    pub fn display(&self) -> String {
        match self {
            Self::Sqlite(p) => p.display().to_string(),
            Self::Postgres(u) => redact(u),
        }
    }
}

/// `url` with the password (if any) replaced by `***`.
pub fn redact(url: &str) -> String {
    match (url.find("://"), url.find('@')) {
        (Some(s), Some(at)) if at > s => {
            let creds = &url[s + 3..at];
            match creds.split_once(':') {
                Some((user, _)) => format!("{}{user}:***{}", &url[..s + 3], &url[at..]),
                None => url.to_string(),
            }
        }
        _ => url.to_string(),
    }
}

/// Which SQL dialect a store speaks; queries differ only where the dialects do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

impl Backend {
    /// The name in messages and `/api/v1/health`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Sqlite => "sqlite",
            Self::Postgres => "postgres",
        }
    }

    /// A hidden column that grows with insertion, to break ties between equal rows.
    fn insertion_order(self) -> &'static str {
        match self {
            Self::Sqlite => "rowid",
            Self::Postgres => "ctid",
        }
    }

    fn migrations(self) -> &'static [Embedded] {
        match self {
            Self::Sqlite => SQLITE_MIGRATIONS,
            Self::Postgres => POSTGRES_MIGRATIONS,
        }
    }
}

/// What can go wrong in the store; the database's own error is kept as the source.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The database was written by a newer hssv: this binary refuses to touch it.
    #[error(
        "the database {path} has schema version {found}, newer than this hssv knows ({known}); \
         run a newer hssv on it (this binary never downgrades a database)"
    )]
    SchemaTooNew { found: i64, known: i64, path: String },
    /// The database URL cannot be used (its scheme or its syntax).
    #[error("database url '{url}': {reason}")]
    BadUrl { url: String, reason: String },
    /// The database could not be reached or opened.
    #[error("cannot open the database {location}: {source}")]
    Unreachable { location: String, source: sqlx::Error },
    /// A statement or the connection failed.
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    /// Applying the embedded migrations failed.
    #[error("database migration: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
}

/// A constraint a write broke, told apart by the backend-neutral `DatabaseError::kind()`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Violation {
    /// A unique key already holds the value (the request conflicts with what is stored).
    Unique,
    /// A referenced row does not exist.
    ForeignKey,
    /// A NOT NULL or CHECK constraint.
    Other,
    /// A text value with a NUL byte, which PostgreSQL's text cannot hold (SQLSTATE 22021).
    NulByte,
}

impl StoreError {
    /// The constraint this error broke, if it is one.
    pub fn violation(&self) -> Option<Violation> {
        let Self::Db(sqlx::Error::Database(e)) = self else { return None };
        if e.code().as_deref() == Some("22021") {
            return Some(Violation::NulByte);
        }
        Some(match e.kind() {
            sqlx::error::ErrorKind::UniqueViolation => Violation::Unique,
            sqlx::error::ErrorKind::ForeignKeyViolation => Violation::ForeignKey,
            sqlx::error::ErrorKind::NotNullViolation | sqlx::error::ErrorKind::CheckViolation => {
                Violation::Other
            }
            _ => return None,
        })
    }
}

/// Results of the store.
pub type StoreResult<T> = Result<T, StoreError>;

/// The handle to the database; cheap to clone (pools are reference-counted). On SQLite
/// the writer is one connection and the readers are read-only; on PostgreSQL both are
/// the same pool.
#[derive(Clone, Debug)]
pub struct Store {
    writer: AnyPool,
    reader: AnyPool,
    backend: Backend,
}

/// The newest schema version this binary knows (the same on both backends).
pub fn schema_version_known() -> i64 {
    SQLITE_MIGRATIONS.iter().map(|m| m.0).max().unwrap_or(0)
}

fn migrator(backend: Backend) -> Migrator {
    let migrations = backend
        .migrations()
        .iter()
        .map(|(v, d, sql)| Migration::new(*v, (*d).into(), MigrationType::Simple, sql.into_sql_str(), false))
        .collect();
    Migrator::with_migrations(migrations)
}

/// The per-connection settings of an SQLite file: WAL so reads never wait for the write,
/// foreign keys on, and a wait instead of an error while another connection writes.
const SQLITE_PRAGMAS: &str =
    "PRAGMA foreign_keys = ON; PRAGMA busy_timeout = 10000; PRAGMA synchronous = NORMAL;";

impl Store {
    /// Opens (creating if missing) the SQLite database at `path`, refuses a schema newer
    /// than this binary's, and applies the embedded migrations it lacks.
    pub async fn open(path: &Path) -> StoreResult<Self> {
        Self::open_at(&Location::Sqlite(path.to_path_buf())).await
    }

    /// Opens the store at `location` (see [`Store::open`]); a PostgreSQL database must exist.
    pub async fn open_at(location: &Location) -> StoreResult<Self> {
        sqlx::any::install_default_drivers();
        let unreachable = |source| StoreError::Unreachable { location: location.display(), source };
        let (writer, reader, backend) = match location {
            Location::Sqlite(path) => {
                let base = SqliteConnectOptions::new().filename(path);
                let rw = base.clone().create_if_missing(true).to_url_lossy();
                let writer = AnyPoolOptions::new()
                    .max_connections(1)
                    .acquire_timeout(Duration::from_secs(60))
                    .after_connect(|c, _| Box::pin(sqlite_settings(c, true)))
                    .connect(rw.as_str())
                    .await
                    .map_err(unreachable)?;
                let ro = base.read_only(true).to_url_lossy();
                let reader = AnyPoolOptions::new()
                    .max_connections(READERS)
                    .acquire_timeout(Duration::from_secs(60))
                    .after_connect(|c, _| Box::pin(sqlite_settings(c, false)))
                    .connect_lazy(ro.as_str())
                    .map_err(unreachable)?;
                (writer, reader, Backend::Sqlite)
            }
            Location::Postgres(url) => {
                // One connection first: its error (refused, unknown database, bad password)
                // says more than a pool's timeout would.
                use sqlx::Connection;
                match tokio::time::timeout(CONNECT_TIMEOUT, AnyConnection::connect(url)).await {
                    Err(_) => {
                        return Err(unreachable(sqlx::Error::Io(std::io::Error::new(
                            std::io::ErrorKind::TimedOut,
                            format!("no answer within {CONNECT_TIMEOUT:?}"),
                        ))));
                    }
                    Ok(Err(e)) => return Err(unreachable(e)),
                    Ok(Ok(c)) => c.close().await.map_err(unreachable)?,
                }
                let pool = AnyPoolOptions::new()
                    .max_connections(PG_CONNECTIONS)
                    .acquire_timeout(CONNECT_TIMEOUT)
                    .connect(url)
                    .await
                    .map_err(unreachable)?;
                (pool.clone(), pool, Backend::Postgres)
            }
        };
        let found = applied_version(&writer, backend).await?;
        let known = schema_version_known();
        if found > known {
            writer.close().await;
            reader.close().await;
            return Err(StoreError::SchemaTooNew { found, known, path: location.display() });
        }
        migrator(backend).run(&writer).await?;
        Ok(Self { writer, reader, backend })
    }

    /// The SQL dialect of this store.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The schema version the database is at.
    pub async fn schema_version(&self) -> StoreResult<i64> {
        applied_version(&self.reader, self.backend).await
    }

    /// Closes both pools (waits for running statements).
    pub async fn close(&self) {
        self.writer.close().await;
        self.reader.close().await;
    }

    /// On PostgreSQL, serializes writers of a versioned table inside `tx` (a new version is
    /// the newest plus one); SQLite's one writer already does.
    async fn lock_versions(&self, tx: &mut sqlx::Transaction<'_, sqlx::Any>, table: &str) -> StoreResult<()> {
        if self.backend == Backend::Postgres {
            tx.execute(sqlx::AssertSqlSafe(format!("LOCK TABLE {table} IN SHARE ROW EXCLUSIVE MODE")))
                .await?;
        }
        Ok(())
    }
}

/// Sets [`SQLITE_PRAGMAS`] on a new connection (and WAL mode on the writer).
async fn sqlite_settings(c: &mut AnyConnection, writer: bool) -> Result<(), sqlx::Error> {
    c.execute(SQLITE_PRAGMAS).await?;
    if writer {
        c.execute("PRAGMA journal_mode = WAL;").await?;
    }
    Ok(())
}

/// The highest applied migration (0 for a new database).
async fn applied_version(pool: &AnyPool, backend: Backend) -> StoreResult<i64> {
    let exists: i64 = sqlx::query_scalar(match backend {
        Backend::Sqlite => {
            "SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = '_sqlx_migrations'"
        }
        Backend::Postgres => {
            "SELECT count(*) FROM information_schema.tables \
             WHERE table_schema = current_schema() AND table_name = '_sqlx_migrations'"
        }
    })
    .fetch_one(pool)
    .await?;
    if exists == 0 {
        return Ok(0);
    }
    let v: Option<i64> = sqlx::query_scalar("SELECT max(version) FROM _sqlx_migrations WHERE success = true")
        .fetch_one(pool)
        .await?;
    Ok(v.unwrap_or(0))
}

/// Creates the database `name` on the PostgreSQL server of `admin_url` (a URL to a database
/// that exists there, e.g. `postgres`) and returns the new database's URL. `name` must be a
/// plain identifier (letters, digits, `_`).
pub async fn create_database(admin_url: &str, name: &str) -> StoreResult<String> {
    use sqlx::Connection;
    if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return Err(StoreError::BadUrl {
            url: name.into(),
            reason: "a database name is letters, digits and _".into(),
        });
    }
    sqlx::any::install_default_drivers();
    let mut c = AnyConnection::connect(admin_url)
        .await
        .map_err(|source| StoreError::Unreachable { location: redact(admin_url), source })?;
    c.execute(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}"))).await?;
    c.close().await?;
    let base = admin_url.split('?').next().unwrap_or(admin_url);
    let cut = base.rfind('/').filter(|&i| i > base.find("://").map_or(0, |s| s + 2)).unwrap_or(base.len());
    Ok(format!("{}/{name}", &base[..cut]))
}

/// A page of a list: how many to skip and how many to return.
#[derive(Clone, Copy, Debug)]
pub struct Page {
    pub limit: i64,
    pub offset: i64,
}

/// A bool stored as an integer.
fn flag(b: bool) -> i64 {
    i64::from(b)
}

#[cfg(test)]
mod tests;
