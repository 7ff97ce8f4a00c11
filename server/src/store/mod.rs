//! The SQLite store (design decision 4 (ARCHITECTURE.md)): scenarios and their versions, runs, metrics,
//! checks, events, artifacts, campaigns and uploaded controllers. All SQL of the server
//! lives in this module; callers get typed rows.
//!
//! One writer connection (SQLite allows one writer at a time; queueing writes in the pool
//! avoids busy errors) and a few read-only connections, in WAL mode so reads never wait
//! for a write.

mod campaigns;
mod controllers;
mod promotion;
mod runs;
mod scenarios;
mod suites;
mod tokens;
mod trends;
mod vehicles;

pub use campaigns::{CampaignRow, NewCampaign};
pub use controllers::ControllerRow;
pub use promotion::{ControllerStateRow, RunOverrideRow};
pub use runs::{
    ArtifactRow, CheckRow, EventRow, FinishedRun, NewRun, Recovered, RunDetails, RunFilter, RunRow,
    RunStatus, Submission, Submitted, status_event,
};
pub use scenarios::{ScenarioRow, VersionRow};
pub use suites::{SuiteCase, SuiteFailure, SuiteResult, SuiteRow};
pub use tokens::TokenRow;
pub use trends::TrendPoint;
pub use vehicles::{NewVehicle, VehicleRow};

use sqlx::SqlSafeStr;
use sqlx::migrate::{Migration, MigrationType, Migrator};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use std::path::Path;
use std::time::Duration;

/// The migrations compiled into this binary, oldest first: (version, description, SQL).
const MIGRATIONS: &[(i64, &str, &str)] = &[
    (1, "initial", include_str!("../../../migrations/0001_initial.sql")),
    (2, "tokens", include_str!("../../../migrations/0002_tokens.sql")),
    (3, "suites", include_str!("../../../migrations/0003_suites.sql")),
    (4, "vehicles", include_str!("../../../migrations/0004_vehicles.sql")),
    (5, "rig", include_str!("../../../migrations/0005_rig.sql")),
    (8, "campaign_stats", include_str!("../../../migrations/0008_campaign_stats.sql")),
    (10, "controller states", include_str!("../../../migrations/0010_controller_states.sql")),
];

/// Read-only connections for queries (writes go through the one writer).
const READERS: u32 = 4;

/// What can go wrong in the store; the database's own error is kept as the source.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The database was written by a newer hssv: this binary refuses to touch it.
    #[error(
        "the database {path} has schema version {found}, newer than this hssv knows ({known}); \
         run a newer hssv on it (this binary never downgrades a database)"
    )]
    SchemaTooNew { found: i64, known: i64, path: String },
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
}

impl StoreError {
    /// The constraint this error broke, if it is one.
    pub fn violation(&self) -> Option<Violation> {
        let Self::Db(sqlx::Error::Database(e)) = self else { return None };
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

/// The handle to the database; cheap to clone (pools are reference-counted).
#[derive(Clone, Debug)]
pub struct Store {
    writer: SqlitePool,
    reader: SqlitePool,
}

/// The newest schema version this binary knows.
pub fn schema_version_known() -> i64 {
    MIGRATIONS.iter().map(|m| m.0).max().unwrap_or(0)
}

fn migrator() -> Migrator {
    let migrations = MIGRATIONS
        .iter()
        .map(|(v, d, sql)| Migration::new(*v, (*d).into(), MigrationType::Simple, sql.into_sql_str(), false))
        .collect();
    Migrator::with_migrations(migrations)
}

impl Store {
    /// Opens (creating if missing) the database at `path`, refuses a schema newer than this
    /// binary's, and applies the embedded migrations it lacks.
    pub async fn open(path: &Path) -> StoreResult<Self> {
        let base = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .acquire_timeout(Duration::from_secs(60))
            .connect_with(base.clone())
            .await?;
        let found = applied_version(&writer).await?;
        let known = schema_version_known();
        if found > known {
            writer.close().await;
            return Err(StoreError::SchemaTooNew { found, known, path: path.display().to_string() });
        }
        migrator().run(&writer).await?;
        let reader = SqlitePoolOptions::new()
            .max_connections(READERS)
            .acquire_timeout(Duration::from_secs(60))
            .connect_with(base.read_only(true))
            .await?;
        Ok(Self { writer, reader })
    }

    /// The schema version the database is at.
    pub async fn schema_version(&self) -> StoreResult<i64> {
        applied_version(&self.reader).await
    }

    /// Closes both pools (waits for running statements).
    pub async fn close(&self) {
        self.writer.close().await;
        self.reader.close().await;
    }
}

/// The highest applied migration (0 for a new database).
async fn applied_version(pool: &SqlitePool) -> StoreResult<i64> {
    let exists: i64 = sqlx::query_scalar(
        "SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = '_sqlx_migrations'",
    )
    .fetch_one(pool)
    .await?;
    if exists == 0 {
        return Ok(0);
    }
    let v: Option<i64> = sqlx::query_scalar("SELECT max(version) FROM _sqlx_migrations WHERE success = 1")
        .fetch_one(pool)
        .await?;
    Ok(v.unwrap_or(0))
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
