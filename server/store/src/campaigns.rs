//! Campaigns: the runs of one sweep submission, with their verdicts counted.

use super::{Backend, FinishedRun, Page, Store, StoreResult};
use campaign::merged::Merged;
use campaign::stats::{Observed, ObservedCheck, verdict_passes};
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};
use std::collections::BTreeMap;

/// A campaign to create with its runs (see [`super::Submission`]).
#[derive(Clone, Debug)]
pub struct NewCampaign {
    pub name: String,
    /// The sweep's axes as JSON (`[{name, values}]`).
    pub axes_json: String,
}

/// A stored campaign and how its runs stand.
#[derive(Clone, Debug)]
pub struct CampaignRow {
    pub id: i64,
    pub name: String,
    pub scenario_version_id: i64,
    pub scenario_id: i64,
    pub scenario_version: i64,
    pub axes_json: String,
    pub run_count: i64,
    pub created_at: i64,
    /// Runs by status (`queued`, `running`, `done` …).
    pub by_status: BTreeMap<String, i64>,
    /// Finished runs by verdict.
    pub by_verdict: BTreeMap<String, i64>,
    /// The statistics stored once its last run ended (`campaign::stats::CampaignStats`).
    pub stats_json: Option<String>,
}

/// A campaign's run as its statistics read it: id, verdict, status, sweep point, swept values.
type CampaignRunRow = (i64, Option<String>, String, Option<i64>, String);

impl FromRow<'_, AnyRow> for CampaignRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            id: r.try_get("id")?,
            name: r.try_get("name")?,
            scenario_version_id: r.try_get("scenario_version_id")?,
            scenario_id: r.try_get("scenario_id")?,
            scenario_version: r.try_get("scenario_version")?,
            axes_json: r.try_get("axes_json")?,
            run_count: r.try_get("run_count")?,
            created_at: r.try_get("created_at")?,
            by_status: BTreeMap::new(),
            by_verdict: BTreeMap::new(),
            stats_json: r.try_get("stats_json")?,
        })
    }
}

const CAMPAIGN_COLUMNS: &str = "SELECT c.id, c.name, c.scenario_version_id, v.scenario_id, \
     v.version AS scenario_version, c.axes_json, c.run_count, c.created_at, c.stats_json \
     FROM campaigns c JOIN scenario_versions v ON v.id = c.scenario_version_id";

/// What the statistics count of a run's end: its verdict, metrics and judged checks.
pub(super) fn observed(f: &FinishedRun) -> Observed {
    Observed {
        passed: f.verdict.as_deref().is_some_and(verdict_passes),
        // As stored: a repeated name keeps its last value.
        metrics: f.metrics.iter().cloned().collect(),
        checks: f
            .checks
            .iter()
            .filter_map(|c| {
                ObservedCheck::counted(
                    c.name.clone(),
                    c.kind.clone(),
                    c.at.clone(),
                    c.verdict == api::Verdict::Pass,
                )
            })
            .collect(),
        ..Observed::default()
    }
}

/// Merges `batch` into campaign `id`'s stored statistics inside `tx` (the row locked on
/// PostgreSQL, `FOR NO KEY UPDATE`: runs referencing it do not conflict; SQLite has one writer). A stored value that does not read starts afresh: its
/// count then falls short of the campaign's ended runs, and its end reads every point.
pub(super) async fn merge_stats(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    backend: Backend,
    id: i64,
    batch: &Merged,
) -> StoreResult<()> {
    let sql = match backend {
        Backend::Sqlite => "SELECT merged_json FROM campaigns WHERE id = $1",
        Backend::Postgres => "SELECT merged_json FROM campaigns WHERE id = $1 FOR NO KEY UPDATE",
    };
    let stored: Option<Option<String>> = sqlx::query_scalar(sql).bind(id).fetch_optional(&mut **tx).await?;
    let mut merged: Merged = stored.flatten().and_then(|j| serde_json::from_str(&j).ok()).unwrap_or_default();
    merged.merge(batch);
    // Cannot fail for these types; were it to, NULL leaves the campaign's end to every point.
    let text = serde_json::to_string(&merged).ok();
    sqlx::query("UPDATE campaigns SET merged_json = $1 WHERE id = $2")
        .bind(text)
        .bind(id)
        .execute(&mut **tx)
        .await?;
    Ok(())
}

impl Store {
    /// Campaign `id`'s statistics merged batch by batch, when they count every run of it
    /// that has ended (None: no such campaign, or some run ended another way — a lost
    /// lease, a cancel, an interruption — and only every point's rows tell).
    pub async fn campaign_merged(&self, id: i64) -> StoreResult<Option<Merged>> {
        let stored: Option<Option<String>> =
            sqlx::query_scalar("SELECT merged_json FROM campaigns WHERE id = $1")
                .bind(id)
                .fetch_optional(&self.reader)
                .await?;
        let Some(merged) = stored.flatten().and_then(|j| serde_json::from_str::<Merged>(&j).ok()) else {
            return Ok(None);
        };
        let ended: i64 = sqlx::query_scalar(
            "SELECT count(*) FROM runs WHERE campaign_id = $1 AND status NOT IN ('queued', 'running')",
        )
        .bind(id)
        .fetch_one(&self.reader)
        .await?;
        Ok((i64::try_from(merged.runs).ok() == Some(ended)).then_some(merged))
    }

    /// What the statistics need of each run of campaign `id` that has ended (its verdict,
    /// metrics and checks), and whether every run of the campaign has ended.
    pub async fn campaign_observed(&self, id: i64) -> StoreResult<(Vec<Observed>, bool)> {
        let runs: Vec<CampaignRunRow> = sqlx::query_as(
            "SELECT id, verdict, status, sweep_index, params_json FROM runs WHERE campaign_id = $1 \
             ORDER BY sweep_index, id",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?;
        let complete = runs.iter().all(|(_, _, st, _, _)| st != "queued" && st != "running");
        let metrics: Vec<(i64, String, Option<f64>)> = sqlx::query_as(
            "SELECT m.run_id, m.name, m.value FROM metrics m JOIN runs r ON r.id = m.run_id \
             WHERE r.campaign_id = $1",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?;
        let checks: Vec<(i64, String, String, String, Option<String>)> = sqlx::query_as(
            // A report records a value and judges nothing: not a check to count.
            "SELECT c.run_id, c.name, c.verdict, c.kind, c.at FROM checks c JOIN runs r ON r.id = c.run_id \
             WHERE r.campaign_id = $1 AND c.kind <> 'report' ORDER BY c.run_id, c.position",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?;
        let mut by_run: BTreeMap<i64, Observed> = runs
            .iter()
            .filter(|(_, _, st, _, _)| st != "queued" && st != "running")
            .map(|(rid, verdict, _, index, params)| {
                let passed = verdict.as_deref().is_some_and(verdict_passes);
                // The point and its swept values, for the campaign checks that compare points.
                let index = index.and_then(|i| usize::try_from(i).ok());
                let params = serde_json::from_str(params).unwrap_or_default();
                (*rid, Observed { passed, index, params, ..Observed::default() })
            })
            .collect();
        for (rid, name, value) in metrics {
            if let Some(o) = by_run.get_mut(&rid) {
                // A stored NULL is a value that was not finite.
                o.metrics.insert(name, value.unwrap_or(f64::NAN));
            }
        }
        for (rid, name, verdict, kind, at) in checks {
            if let Some(o) = by_run.get_mut(&rid) {
                o.checks.extend(ObservedCheck::counted(name, kind, at, verdict == "pass"));
            }
        }
        Ok((by_run.into_values().collect(), complete))
    }

    /// Whether campaign `id` still has runs queued or running.
    pub async fn campaign_pending(&self, id: i64) -> StoreResult<bool> {
        let n: i64 = sqlx::query_scalar(
            "SELECT count(*) FROM runs WHERE campaign_id = $1 AND status IN ('queued', 'running')",
        )
        .bind(id)
        .fetch_one(&self.reader)
        .await?;
        Ok(n > 0)
    }

    /// The lowest run id of campaign `id` (every run's plan holds the campaign's checks).
    pub async fn campaign_first_run(&self, id: i64) -> StoreResult<Option<i64>> {
        let v: Option<i64> = sqlx::query_scalar("SELECT min(id) FROM runs WHERE campaign_id = $1")
            .bind(id)
            .fetch_one(&self.reader)
            .await?;
        Ok(v)
    }

    /// Stores the statistics of campaign `id` (JSON of `campaign::stats::CampaignStats`).
    pub async fn set_campaign_stats(&self, id: i64, stats_json: &str) -> StoreResult<()> {
        sqlx::query("UPDATE campaigns SET stats_json = $1 WHERE id = $2")
            .bind(stats_json)
            .bind(id)
            .execute(&self.writer)
            .await?;
        Ok(())
    }

    /// The stored statistics of campaign `id`, if its last run has ended (None: not yet, or
    /// no such campaign).
    pub async fn campaign_stats_json(&self, id: i64) -> StoreResult<Option<String>> {
        let v: Option<Option<String>> = sqlx::query_scalar("SELECT stats_json FROM campaigns WHERE id = $1")
            .bind(id)
            .fetch_optional(&self.reader)
            .await?;
        Ok(v.flatten())
    }

    /// One page of campaigns, newest first, and how many there are.
    pub async fn list_campaigns(&self, page: Page) -> StoreResult<(Vec<CampaignRow>, i64)> {
        let mut rows: Vec<CampaignRow> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{CAMPAIGN_COLUMNS} ORDER BY c.id DESC LIMIT $1 OFFSET $2"
        )))
        .bind(page.limit)
        .bind(page.offset)
        .fetch_all(&self.reader)
        .await?;
        for c in &mut rows {
            self.count_campaign(c).await?;
        }
        let total: i64 = sqlx::query_scalar("SELECT count(*) FROM campaigns").fetch_one(&self.reader).await?;
        Ok((rows, total))
    }

    /// A campaign by id, with its counts.
    pub async fn campaign(&self, id: i64) -> StoreResult<Option<CampaignRow>> {
        let row: Option<CampaignRow> =
            sqlx::query_as(sqlx::AssertSqlSafe(format!("{CAMPAIGN_COLUMNS} WHERE c.id = $1")))
                .bind(id)
                .fetch_optional(&self.reader)
                .await?;
        let Some(mut c) = row else { return Ok(None) };
        self.count_campaign(&mut c).await?;
        Ok(Some(c))
    }

    async fn count_campaign(&self, c: &mut CampaignRow) -> StoreResult<()> {
        let rows: Vec<(String, Option<String>, i64)> = sqlx::query_as(
            "SELECT status, verdict, count(*) FROM runs WHERE campaign_id = $1 GROUP BY status, verdict",
        )
        .bind(c.id)
        .fetch_all(&self.reader)
        .await?;
        for (status, verdict, n) in rows {
            *c.by_status.entry(status).or_default() += n;
            if let Some(v) = verdict {
                *c.by_verdict.entry(v).or_default() += n;
            }
        }
        Ok(())
    }
}
