//! API tokens: rows by SHA-256 hash, and the owner of each run. The token itself
//! is never stored. Look-ups read the database on every request through the indexed hash,
//! so a revocation written by another process (`hssv token revoke`) holds at once.

use super::{Store, StoreResult};
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

/// How long a token's `last_used_at` may lag, ms: one write per token per minute at most.
const LAST_USED_EVERY_MS: i64 = 60_000;

/// A stored token (without the token).
#[derive(Clone, Debug)]
pub struct TokenRow {
    pub id: i64,
    pub name: String,
    pub role: String,
    pub created_at: i64,
    pub revoked_at: Option<i64>,
    pub last_used_at: Option<i64>,
}

impl FromRow<'_, AnyRow> for TokenRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            id: r.try_get("id")?,
            name: r.try_get("name")?,
            role: r.try_get("role")?,
            created_at: r.try_get("created_at")?,
            revoked_at: r.try_get("revoked_at")?,
            last_used_at: r.try_get("last_used_at")?,
        })
    }
}

const COLUMNS: &str = "SELECT id, name, role, created_at, revoked_at, last_used_at FROM tokens";

impl Store {
    /// Stores a new token's hash; `None` when a live token already has this name.
    pub async fn create_token(
        &self,
        name: &str,
        role: &str,
        hash: &str,
        now: i64,
    ) -> StoreResult<Option<TokenRow>> {
        let taken: i64 =
            sqlx::query_scalar("SELECT count(*) FROM tokens WHERE name = $1 AND revoked_at IS NULL")
                .bind(name)
                .fetch_one(&self.writer)
                .await?;
        if taken > 0 {
            return Ok(None);
        }
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO tokens (name, role, hash, created_at) VALUES ($1, $2, $3, $4) RETURNING id",
        )
        .bind(name)
        .bind(role)
        .bind(hash)
        .bind(now)
        .fetch_one(&self.writer)
        .await?;
        Ok(Some(TokenRow {
            id,
            name: name.into(),
            role: role.into(),
            created_at: now,
            revoked_at: None,
            last_used_at: None,
        }))
    }

    /// Every token, oldest first (revoked ones too).
    pub async fn tokens(&self) -> StoreResult<Vec<TokenRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} ORDER BY id")))
            .fetch_all(&self.reader)
            .await?)
    }

    /// How many tokens are live (not revoked).
    pub async fn live_tokens(&self) -> StoreResult<i64> {
        Ok(sqlx::query_scalar("SELECT count(*) FROM tokens WHERE revoked_at IS NULL")
            .fetch_one(&self.reader)
            .await?)
    }

    /// The live token with this hash, noting its use (at most once a minute).
    pub async fn token_by_hash(&self, hash: &str, now: i64) -> StoreResult<Option<TokenRow>> {
        let row: Option<TokenRow> =
            sqlx::query_as(sqlx::AssertSqlSafe(format!("{COLUMNS} WHERE hash = $1 AND revoked_at IS NULL")))
                .bind(hash)
                .fetch_optional(&self.reader)
                .await?;
        if let Some(t) = &row
            && t.last_used_at.is_none_or(|at| now - at >= LAST_USED_EVERY_MS)
        {
            sqlx::query("UPDATE tokens SET last_used_at = $1 WHERE id = $2")
                .bind(now)
                .bind(t.id)
                .execute(&self.writer)
                .await?;
        }
        Ok(row)
    }

    /// Revokes the live token named `name` (or with id `name`); the revoked row, if one was live.
    pub async fn revoke_token(&self, name: &str, now: i64) -> StoreResult<Option<TokenRow>> {
        let id = name.parse::<i64>().unwrap_or(-1);
        let row: Option<TokenRow> = sqlx::query_as(
            "UPDATE tokens SET revoked_at = $1 WHERE revoked_at IS NULL AND (name = $2 OR id = $3) \
             RETURNING id, name, role, created_at, revoked_at, last_used_at",
        )
        .bind(now)
        .bind(name)
        .bind(id)
        .fetch_optional(&self.writer)
        .await?;
        Ok(row)
    }

    /// How many runs `owner` has queued that have not started.
    pub async fn queued_by(&self, owner: &str) -> StoreResult<i64> {
        Ok(sqlx::query_scalar("SELECT count(*) FROM runs WHERE owner = $1 AND status = 'queued'")
            .bind(owner)
            .fetch_one(&self.reader)
            .await?)
    }

    /// Runs counted by (status, verdict) for `/metrics`.
    pub async fn run_counts(&self) -> StoreResult<Vec<(String, Option<String>, i64)>> {
        Ok(sqlx::query_as(
            "SELECT status, verdict, count(*) FROM runs GROUP BY status, verdict ORDER BY 1, 2",
        )
        .fetch_all(&self.reader)
        .await?)
    }
}
