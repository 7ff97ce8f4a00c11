//! Controller versions and their promotion state (draft → verified → approved → retired,
//! and failed_verification after a failed suite), the suite a suite run verified, and
//! operators' overrides of the approval check for one rig run.

use super::{Store, StoreResult};
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

/// A controller version's promotion record.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerStateRow {
    pub hash: String,
    pub name: String,
    pub version: i64,
    pub state: String,
    pub verified_suite_id: Option<i64>,
    pub verified_suite: Option<String>,
    /// The content hash of the suite that verified it.
    pub verified_suite_hash: Option<String>,
    pub verified_at: Option<i64>,
    pub approved_by: Option<String>,
    pub approved_at: Option<i64>,
    pub failed_suite_id: Option<i64>,
    pub failed_at: Option<i64>,
    pub retired_by: Option<String>,
    pub retired_at: Option<i64>,
    pub updated_at: i64,
}

impl FromRow<'_, AnyRow> for ControllerStateRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            hash: r.try_get("hash")?,
            name: r.try_get("name")?,
            version: r.try_get("version")?,
            state: r.try_get("state")?,
            verified_suite_id: r.try_get("verified_suite_id")?,
            verified_suite: r.try_get("verified_suite")?,
            verified_suite_hash: r.try_get("verified_suite_hash")?,
            verified_at: r.try_get("verified_at")?,
            approved_by: r.try_get("approved_by")?,
            approved_at: r.try_get("approved_at")?,
            failed_suite_id: r.try_get("failed_suite_id")?,
            failed_at: r.try_get("failed_at")?,
            retired_by: r.try_get("retired_by")?,
            retired_at: r.try_get("retired_at")?,
            updated_at: r.try_get("updated_at")?,
        })
    }
}

/// An operator's override of the approval check, stored with the run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunOverrideRow {
    pub run_id: i64,
    pub controller_hash: String,
    pub controller_state: String,
    pub operator: String,
    pub reason: String,
    pub created_at: i64,
}

const COLUMNS: &str = "SELECT hash, name, version, state, verified_suite_id, verified_suite, verified_suite_hash, verified_at, \
     approved_by, approved_at, failed_suite_id, failed_at, retired_by, retired_at, updated_at \
     FROM controller_states";

impl Store {
    /// The state row of a version, creating it as `state` (the next version of `name`) when absent.
    pub async fn ensure_controller_state(
        &self,
        hash: &str,
        name: &str,
        state: &str,
        now: i64,
    ) -> StoreResult<ControllerStateRow> {
        sqlx::query(
            "INSERT INTO controller_states (hash, name, version, state, updated_at) \
             SELECT $1, $2, COALESCE(MAX(version), 0) + 1, $3, $4 FROM controller_states WHERE name = $2 \
             ON CONFLICT (hash) DO NOTHING",
        )
        .bind(hash)
        .bind(name)
        .bind(state)
        .bind(now)
        .execute(&self.writer)
        .await?;
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} WHERE hash = $1")))
            .bind(hash)
            .fetch_one(&self.writer)
            .await?)
    }

    /// A version by hash.
    pub async fn controller_state(&self, hash: &str) -> StoreResult<Option<ControllerStateRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} WHERE hash = $1")))
            .bind(hash)
            .fetch_optional(&self.writer)
            .await?)
    }

    /// A version by name and number.
    pub async fn controller_state_at(
        &self,
        name: &str,
        version: i64,
    ) -> StoreResult<Option<ControllerStateRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} WHERE name = $1 AND version = $2")))
            .bind(name)
            .bind(version)
            .fetch_optional(&self.writer)
            .await?)
    }

    /// Every version, by name then newest version first.
    pub async fn list_controller_states(&self) -> StoreResult<Vec<ControllerStateRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} ORDER BY name, version DESC")))
            .fetch_all(&self.reader)
            .await?)
    }

    /// Number of versions in each state.
    pub async fn controller_state_counts(&self) -> StoreResult<Vec<(String, i64)>> {
        let rows =
            sqlx::query("SELECT state, COUNT(*) AS n FROM controller_states GROUP BY state ORDER BY state")
                .fetch_all(&self.reader)
                .await?;
        rows.iter().map(|r| Ok((r.try_get("state")?, r.try_get("n")?))).collect()
    }

    /// A suite passed with this version: it becomes `verified` (from any state but retired;
    /// an approved version stays approved, its verification renewed).
    pub async fn mark_verified(
        &self,
        hash: &str,
        suite_id: i64,
        suite: &str,
        suite_hash: &str,
        now: i64,
    ) -> StoreResult<bool> {
        let done = sqlx::query(
            "UPDATE controller_states SET state = CASE WHEN state = 'approved' THEN 'approved' ELSE 'verified' END, \
             verified_suite_id = $1, verified_suite = $2, verified_suite_hash = $3, verified_at = $4, updated_at = $5 \
             WHERE hash = $6 AND state <> 'retired'",
        )
        .bind(suite_id)
        .bind(suite)
        .bind(suite_hash)
        .bind(now)
        .bind(now)
        .bind(hash)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// A suite failed with this version: a verified or approved one moves to `failed_verification`.
    pub async fn mark_failed_verification(&self, hash: &str, suite_id: i64, now: i64) -> StoreResult<bool> {
        let done = sqlx::query(
            "UPDATE controller_states SET state = 'failed_verification', failed_suite_id = $1, failed_at = $2, \
             approved_by = NULL, approved_at = NULL, updated_at = $3 \
             WHERE hash = $4 AND state IN ('draft', 'verified', 'approved', 'failed_verification')",
        )
        .bind(suite_id)
        .bind(now)
        .bind(now)
        .bind(hash)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// An operator approved a verified version for the rig; false unless it was `verified`.
    pub async fn mark_approved(&self, hash: &str, operator: &str, now: i64) -> StoreResult<bool> {
        let done = sqlx::query(
            "UPDATE controller_states SET state = 'approved', approved_by = $1, approved_at = $2, updated_at = $3 \
             WHERE hash = $4 AND state = 'verified'",
        )
        .bind(operator)
        .bind(now)
        .bind(now)
        .bind(hash)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Retires a version (from any state).
    pub async fn mark_retired(&self, hash: &str, who: &str, now: i64) -> StoreResult<bool> {
        let done = sqlx::query(
            "UPDATE controller_states SET state = 'retired', retired_by = $1, retired_at = $2, updated_at = $3 \
             WHERE hash = $4 AND state <> 'retired'",
        )
        .bind(who)
        .bind(now)
        .bind(now)
        .bind(hash)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Records the controller version a suite run was made with.
    pub async fn set_suite_controller(&self, suite_id: i64, hash: &str) -> StoreResult<()> {
        sqlx::query(
            "INSERT INTO suite_controllers (suite_id, controller_hash) VALUES ($1, $2) \
             ON CONFLICT (suite_id) DO UPDATE SET controller_hash = excluded.controller_hash",
        )
        .bind(suite_id)
        .bind(hash)
        .execute(&self.writer)
        .await?;
        Ok(())
    }

    /// The controller version a suite run was made with, if it named one.
    pub async fn suite_controller(&self, suite_id: i64) -> StoreResult<Option<String>> {
        let row = sqlx::query("SELECT controller_hash FROM suite_controllers WHERE suite_id = $1")
            .bind(suite_id)
            .fetch_optional(&self.writer)
            .await?;
        Ok(row.map(|r| r.try_get("controller_hash")).transpose()?)
    }

    /// Stores an operator's override for a run.
    pub async fn put_run_override(&self, o: &RunOverrideRow) -> StoreResult<()> {
        sqlx::query(
            "INSERT INTO run_overrides (run_id, controller_hash, controller_state, operator, reason, created_at) \
             VALUES ($1, $2, $3, $4, $5, $6)",
        )
        .bind(o.run_id)
        .bind(&o.controller_hash)
        .bind(&o.controller_state)
        .bind(&o.operator)
        .bind(&o.reason)
        .bind(o.created_at)
        .execute(&self.writer)
        .await?;
        Ok(())
    }

    /// The override stored with a run, if any.
    pub async fn run_override(&self, run_id: i64) -> StoreResult<Option<RunOverrideRow>> {
        let row = sqlx::query(
            "SELECT run_id, controller_hash, controller_state, operator, reason, created_at \
             FROM run_overrides WHERE run_id = $1",
        )
        .bind(run_id)
        .fetch_optional(&self.writer)
        .await?;
        row.map(|r| {
            Ok(RunOverrideRow {
                run_id: r.try_get("run_id")?,
                controller_hash: r.try_get("controller_hash")?,
                controller_state: r.try_get("controller_state")?,
                operator: r.try_get("operator")?,
                reason: r.try_get("reason")?,
                created_at: r.try_get("created_at")?,
            })
        })
        .transpose()
    }
}
