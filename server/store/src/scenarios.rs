//! Scenarios and their versions: a new source under a known name becomes its next
//! version; the same source again is the version it already is.

use super::{Page, Store, StoreResult};
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

/// A scenario with its newest version.
#[derive(Clone, Debug)]
pub struct ScenarioRow {
    pub id: i64,
    pub name: String,
    pub created_at: i64,
    pub latest_version: i64,
    pub latest_hash: String,
    pub updated_at: i64,
    pub versions: i64,
}

impl FromRow<'_, AnyRow> for ScenarioRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            id: r.try_get("id")?,
            name: r.try_get("name")?,
            created_at: r.try_get("created_at")?,
            latest_version: r.try_get("latest_version")?,
            latest_hash: r.try_get("latest_hash")?,
            updated_at: r.try_get("updated_at")?,
            versions: r.try_get("versions")?,
        })
    }
}

/// One version of a scenario; `source` is empty in listings.
#[derive(Clone, Debug)]
pub struct VersionRow {
    pub id: i64,
    pub scenario_id: i64,
    pub name: String,
    pub version: i64,
    pub content_hash: String,
    pub created_at: i64,
    pub source: String,
}

impl FromRow<'_, AnyRow> for VersionRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            id: r.try_get("id")?,
            scenario_id: r.try_get("scenario_id")?,
            name: r.try_get("name")?,
            version: r.try_get("version")?,
            content_hash: r.try_get("content_hash")?,
            created_at: r.try_get("created_at")?,
            source: r.try_get("source")?,
        })
    }
}

const SCENARIO_COLUMNS: &str = "SELECT s.id, s.name, s.created_at, v.version AS latest_version, \
     v.content_hash AS latest_hash, v.created_at AS updated_at, \
     (SELECT count(*) FROM scenario_versions c WHERE c.scenario_id = s.id) AS versions \
     FROM scenarios s JOIN scenario_versions v ON v.scenario_id = s.id \
     AND v.version = (SELECT max(version) FROM scenario_versions m WHERE m.scenario_id = s.id)";

impl Store {
    /// Stores `source` under `name`: its existing version when the hash is known, else the
    /// next version. Returns the version and whether it was new.
    pub async fn add_scenario_version(
        &self,
        name: &str,
        source: &str,
        hash: &str,
        now: i64,
    ) -> StoreResult<(VersionRow, bool)> {
        let mut tx = self.writer.begin().await?;
        self.lock_versions(&mut tx, "scenario_versions").await?;
        sqlx::query("INSERT INTO scenarios (name, created_at) VALUES ($1, $2) ON CONFLICT (name) DO NOTHING")
            .bind(name)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        let scenario_id: i64 = sqlx::query_scalar("SELECT id FROM scenarios WHERE name = $1")
            .bind(name)
            .fetch_one(&mut *tx)
            .await?;
        let existing: Option<VersionRow> = sqlx::query_as(
            "SELECT v.id, v.scenario_id, s.name, v.version, v.content_hash, v.created_at, '' AS source \
             FROM scenario_versions v JOIN scenarios s ON s.id = v.scenario_id \
             WHERE v.scenario_id = $1 AND v.content_hash = $2",
        )
        .bind(scenario_id)
        .bind(hash)
        .fetch_optional(&mut *tx)
        .await?;
        if let Some(v) = existing {
            tx.commit().await?;
            return Ok((v, false));
        }
        let version: i64 = sqlx::query_scalar(
            "SELECT coalesce(max(version), 0) + 1 FROM scenario_versions WHERE scenario_id = $1",
        )
        .bind(scenario_id)
        .fetch_one(&mut *tx)
        .await?;
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO scenario_versions (scenario_id, version, source, content_hash, created_at) \
             VALUES ($1, $2, $3, $4, $5) RETURNING id",
        )
        .bind(scenario_id)
        .bind(version)
        .bind(source)
        .bind(hash)
        .bind(now)
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        let row = VersionRow {
            id,
            scenario_id,
            name: name.to_string(),
            version,
            content_hash: hash.to_string(),
            created_at: now,
            source: String::new(),
        };
        Ok((row, true))
    }

    /// One page of scenarios by name, and how many there are.
    pub async fn list_scenarios(&self, page: Page) -> StoreResult<(Vec<ScenarioRow>, i64)> {
        // Page and total from one snapshot (see `list_runs`).
        let mut tx = self.reader.begin().await?;
        let rows = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{SCENARIO_COLUMNS} ORDER BY s.name LIMIT $1 OFFSET $2"
        )))
        .bind(page.limit)
        .bind(page.offset)
        .fetch_all(&mut *tx)
        .await?;
        let total: i64 = sqlx::query_scalar("SELECT count(*) FROM scenarios").fetch_one(&mut *tx).await?;
        tx.commit().await?;
        Ok((rows, total))
    }

    /// A scenario by id.
    pub async fn scenario(&self, id: i64) -> StoreResult<Option<ScenarioRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{SCENARIO_COLUMNS} WHERE s.id = $1")))
            .bind(id)
            .fetch_optional(&self.reader)
            .await?)
    }

    /// Every version of a scenario, newest first (without their sources).
    pub async fn scenario_versions(&self, scenario_id: i64) -> StoreResult<Vec<VersionRow>> {
        Ok(sqlx::query_as(
            "SELECT v.id, v.scenario_id, s.name, v.version, v.content_hash, v.created_at, '' AS source \
             FROM scenario_versions v JOIN scenarios s ON s.id = v.scenario_id \
             WHERE v.scenario_id = $1 ORDER BY v.version DESC",
        )
        .bind(scenario_id)
        .fetch_all(&self.reader)
        .await?)
    }

    /// One version with its source: `version`, or the newest when `None`.
    pub async fn scenario_version(
        &self,
        scenario_id: i64,
        version: Option<i64>,
    ) -> StoreResult<Option<VersionRow>> {
        Ok(sqlx::query_as(
            "SELECT v.id, v.scenario_id, s.name, v.version, v.content_hash, v.created_at, v.source \
             FROM scenario_versions v JOIN scenarios s ON s.id = v.scenario_id \
             WHERE v.scenario_id = $1 AND v.version = coalesce($2, \
               (SELECT max(version) FROM scenario_versions m WHERE m.scenario_id = $1))",
        )
        .bind(scenario_id)
        .bind(version)
        .fetch_optional(&self.reader)
        .await?)
    }
}
