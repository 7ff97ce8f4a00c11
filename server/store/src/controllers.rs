//! Uploaded controllers, keyed by the content hash of their dynamics.

use super::{Store, StoreResult};
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

/// A stored controller: its JSON text, the file a run loads, and its loop analysis.
#[derive(Clone, Debug)]
pub struct ControllerRow {
    pub hash: String,
    pub name: String,
    pub description: Option<String>,
    pub source: String,
    /// Path of the stored file, relative to the data folder.
    pub file: String,
    pub analysis_json: Option<String>,
    pub created_at: i64,
}

impl FromRow<'_, AnyRow> for ControllerRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            hash: r.try_get("hash")?,
            name: r.try_get("name")?,
            description: r.try_get("description")?,
            source: r.try_get("source")?,
            file: r.try_get("file")?,
            analysis_json: r.try_get("analysis_json")?,
            created_at: r.try_get("created_at")?,
        })
    }
}

const COLUMNS: &str =
    "SELECT hash, name, description, source, file, analysis_json, created_at FROM controllers";

impl Store {
    /// Stores a controller unless its hash is known; returns the stored row and whether it was new.
    pub async fn put_controller(&self, row: &ControllerRow) -> StoreResult<(ControllerRow, bool)> {
        let done = sqlx::query(
            "INSERT INTO controllers (hash, name, description, source, file, analysis_json, created_at) \
             VALUES ($1, $2, $3, $4, $5, $6, $7) ON CONFLICT (hash) DO NOTHING",
        )
        .bind(&row.hash)
        .bind(&row.name)
        .bind(&row.description)
        .bind(&row.source)
        .bind(&row.file)
        .bind(&row.analysis_json)
        .bind(row.created_at)
        .execute(&self.writer)
        .await?;
        let stored: ControllerRow = sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} WHERE hash = $1")))
            .bind(&row.hash)
            .fetch_one(&self.writer)
            .await?;
        Ok((stored, done.rows_affected() == 1))
    }

    /// Every uploaded controller, newest first.
    pub async fn list_controllers(&self) -> StoreResult<Vec<ControllerRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} ORDER BY created_at DESC, hash")))
            .fetch_all(&self.reader)
            .await?)
    }

    /// An uploaded controller by hash, or else the newest one uploaded under that name.
    pub async fn controller(&self, hash_or_name: &str) -> StoreResult<Option<ControllerRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{COLUMNS} WHERE hash = $1 OR name = $1 ORDER BY hash = $1 DESC, created_at DESC, {} DESC LIMIT 1",
            self.backend.insertion_order()
        )))
        .bind(hash_or_name)
        .fetch_optional(&self.reader)
        .await?)
    }
}
