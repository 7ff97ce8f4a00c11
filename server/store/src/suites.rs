//! Suite runs: each run of the regression suite with its trigger, times,
//! status and totals, its test cases with the metrics they measured, what failed (the
//! metric that moved, measured beside baseline and bound), and links to its ordinary runs.

use super::{Page, Store, StoreResult};
use serde::{Deserialize, Serialize};
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};
use std::collections::BTreeMap;

/// A suite run as listed.
#[derive(Clone, Debug)]
pub struct SuiteRow {
    pub id: i64,
    /// The suite folder's name.
    pub name: String,
    /// `schedule`, `manual` or `cli`.
    pub trigger: String,
    /// `running`, `passed`, `failed` or `error`.
    pub status: String,
    pub scheduled_at: Option<i64>,
    pub started_at: i64,
    pub finished_at: Option<i64>,
    pub total: i64,
    pub failed: i64,
    pub errors: i64,
    /// Why the suite could not run at all.
    pub error: Option<String>,
    /// The content hash of the scenarios and baseline it was judged with, when known.
    pub content_hash: Option<String>,
    /// Whether it may move controller states (a configured verification suite, unchanged).
    pub promotes: bool,
    /// Why it does not, when it does not.
    pub promotion_note: Option<String>,
}

impl FromRow<'_, AnyRow> for SuiteRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            id: r.try_get("id")?,
            name: r.try_get("name")?,
            trigger: r.try_get("trigger")?,
            status: r.try_get("status")?,
            scheduled_at: r.try_get("scheduled_at")?,
            started_at: r.try_get("started_at")?,
            finished_at: r.try_get("finished_at")?,
            total: r.try_get("total")?,
            failed: r.try_get("failed")?,
            errors: r.try_get("errors")?,
            error: r.try_get("error")?,
            content_hash: r.try_get("content_hash")?,
            promotes: r.try_get::<i64, _>("promotes")? != 0,
            promotion_note: r.try_get("promotion_note")?,
        })
    }
}

/// One failure of a case.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SuiteFailure {
    pub scenario: String,
    /// `regression`, `missing metric`, `check`, `trace`, `agreement`, `robustness`, `baseline`, `error`.
    pub kind: String,
    pub metric: Option<String>,
    pub measured: Option<f64>,
    pub baseline: Option<f64>,
    /// The tolerance or bound it broke, as written in the report.
    pub bound: Option<String>,
    pub message: String,
}

impl FromRow<'_, AnyRow> for SuiteFailure {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            scenario: r.try_get("scenario")?,
            kind: r.try_get("kind")?,
            metric: r.try_get("metric")?,
            measured: r.try_get("measured")?,
            baseline: r.try_get("baseline")?,
            bound: r.try_get("bound")?,
            message: r.try_get("message")?,
        })
    }
}

/// One test case of a suite run (its JSON is the API's and what `hssv regress --server` posts).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SuiteCase {
    pub name: String,
    pub scenario: String,
    /// `run`, `robust` or `scenario`.
    pub kind: String,
    /// The case's verdict (`pass`, `fail`, `error`).
    pub verdict: String,
    pub time_s: f64,
    /// What it measured: metric → value (the judged statistic for a robustness entry).
    pub metrics: BTreeMap<String, f64>,
    pub run_ids: Vec<i64>,
    pub failures: Vec<SuiteFailure>,
}

/// How a suite run ended.
#[derive(Clone, Debug)]
pub struct SuiteResult {
    /// `passed`, `failed` or `error`.
    pub status: String,
    pub cases: Vec<SuiteCase>,
    pub error: Option<String>,
    pub finished_at: i64,
}

const SUITE_COLUMNS: &str = "SELECT id, name, trigger, status, scheduled_at, started_at, finished_at, \
     total, failed, errors, error, content_hash, promotes, promotion_note FROM suites";

impl Store {
    /// Stores a suite run that starts now (`running`); returns its id.
    pub async fn create_suite(
        &self,
        name: &str,
        trigger: &str,
        scheduled_at: Option<i64>,
        started_at: i64,
    ) -> StoreResult<i64> {
        Ok(sqlx::query_scalar(
            "INSERT INTO suites (name, trigger, status, scheduled_at, started_at) VALUES ($1, $2, 'running', $3, $4) \
             RETURNING id",
        )
        .bind(name)
        .bind(trigger)
        .bind(scheduled_at)
        .bind(started_at)
        .fetch_one(&self.writer)
        .await?)
    }

    /// Links runs to a suite run.
    pub async fn link_suite_runs(&self, suite: i64, runs: &[i64]) -> StoreResult<()> {
        let mut tx = self.writer.begin().await?;
        for r in runs {
            sqlx::query("INSERT INTO suite_runs (suite_id, run_id) VALUES ($1, $2) ON CONFLICT DO NOTHING")
                .bind(suite)
                .bind(r)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Stores how a suite run ended: status, totals, cases and failures, in one transaction.
    pub async fn finish_suite(&self, id: i64, r: &SuiteResult) -> StoreResult<()> {
        let failed = r.cases.iter().filter(|c| c.verdict == "fail").count() as i64;
        let errors =
            r.cases.iter().filter(|c| matches!(c.verdict.as_str(), "error" | "aborted")).count() as i64;
        let mut tx = self.writer.begin().await?;
        sqlx::query(
            "UPDATE suites SET status = $1, finished_at = $2, total = $3, failed = $4, errors = $5, error = $6 WHERE id = $7",
        )
        .bind(&r.status)
        .bind(r.finished_at)
        .bind(r.cases.len() as i64)
        .bind(failed)
        .bind(errors)
        .bind(&r.error)
        .bind(id)
        .execute(&mut *tx)
        .await?;
        for (i, c) in r.cases.iter().enumerate() {
            sqlx::query(
                "INSERT INTO suite_cases (suite_id, position, name, scenario, kind, verdict, time_s, metrics_json, run_ids_json) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)",
            )
            .bind(id)
            .bind(i as i64)
            .bind(&c.name)
            .bind(&c.scenario)
            .bind(&c.kind)
            .bind(&c.verdict)
            .bind(if c.time_s.is_finite() { c.time_s } else { 0.0 })
            .bind(serde_json::to_string(&c.metrics).unwrap_or_else(|_| "{}".into()))
            .bind(serde_json::to_string(&c.run_ids).unwrap_or_else(|_| "[]".into()))
            .execute(&mut *tx)
            .await?;
            for f in &c.failures {
                sqlx::query(
                    "INSERT INTO suite_failures (suite_id, case_position, scenario, kind, metric, measured, baseline, bound, message) \
                     VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)",
                )
                .bind(id)
                .bind(i as i64)
                .bind(&f.scenario)
                .bind(&f.kind)
                .bind(&f.metric)
                .bind(f.measured.filter(|v| v.is_finite()))
                .bind(f.baseline.filter(|v| v.is_finite()))
                .bind(&f.bound)
                .bind(&f.message)
                .execute(&mut *tx)
                .await?;
            }
        }
        tx.commit().await?;
        Ok(())
    }

    /// Records what a suite run was judged with and whether it may move controller states.
    pub async fn set_suite_standing(
        &self,
        id: i64,
        content_hash: Option<&str>,
        promotes: bool,
        note: Option<&str>,
    ) -> StoreResult<()> {
        sqlx::query("UPDATE suites SET content_hash = $1, promotes = $2, promotion_note = $3 WHERE id = $4")
            .bind(content_hash)
            .bind(i64::from(promotes))
            .bind(note)
            .bind(id)
            .execute(&self.writer)
            .await?;
        Ok(())
    }

    /// Suite runs left `running` by a server that stopped: marked `error` with `message`.
    pub async fn interrupt_suites(&self, now: i64, message: &str) -> StoreResult<u64> {
        let done = sqlx::query(
            "UPDATE suites SET status = 'error', finished_at = $1, error = $2 WHERE status = 'running'",
        )
        .bind(now)
        .bind(message)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected())
    }

    /// One page of suite runs, newest first, and how many there are.
    pub async fn list_suites(&self, page: Page) -> StoreResult<(Vec<SuiteRow>, i64)> {
        let mut tx = self.reader.begin().await?;
        let rows = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "{SUITE_COLUMNS} ORDER BY id DESC LIMIT $1 OFFSET $2"
        )))
        .bind(page.limit)
        .bind(page.offset)
        .fetch_all(&mut *tx)
        .await?;
        let total: i64 = sqlx::query_scalar("SELECT count(*) FROM suites").fetch_one(&mut *tx).await?;
        tx.commit().await?;
        Ok((rows, total))
    }

    /// A suite run by id.
    pub async fn suite(&self, id: i64) -> StoreResult<Option<SuiteRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{SUITE_COLUMNS} WHERE id = $1")))
            .bind(id)
            .fetch_optional(&self.reader)
            .await?)
    }

    /// The failures of a suite run, in case order.
    pub async fn suite_failures(&self, id: i64) -> StoreResult<Vec<SuiteFailure>> {
        Ok(sqlx::query_as(
            "SELECT scenario, kind, metric, measured, baseline, bound, message FROM suite_failures \
             WHERE suite_id = $1 ORDER BY case_position, id",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?)
    }

    /// The test cases of a suite run, each with its failures.
    pub async fn suite_cases(&self, id: i64) -> StoreResult<Vec<SuiteCase>> {
        let rows = sqlx::query(
            "SELECT position, name, scenario, kind, verdict, time_s, metrics_json, run_ids_json FROM suite_cases \
             WHERE suite_id = $1 ORDER BY position",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?;
        let failures: Vec<(i64, SuiteFailure)> = sqlx::query(
            "SELECT case_position, scenario, kind, metric, measured, baseline, bound, message FROM suite_failures \
             WHERE suite_id = $1 ORDER BY case_position, id",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?
        .iter()
        .map(|r| Ok((r.try_get("case_position")?, SuiteFailure::from_row(r)?)))
        .collect::<sqlx::Result<_>>()?;
        let case = |r: &AnyRow| -> sqlx::Result<SuiteCase> {
            let pos: i64 = r.try_get("position")?;
            let (metrics, runs): (String, String) = (r.try_get("metrics_json")?, r.try_get("run_ids_json")?);
            Ok(SuiteCase {
                name: r.try_get("name")?,
                scenario: r.try_get("scenario")?,
                kind: r.try_get("kind")?,
                verdict: r.try_get("verdict")?,
                time_s: r.try_get("time_s")?,
                metrics: serde_json::from_str(&metrics).unwrap_or_default(),
                run_ids: serde_json::from_str(&runs).unwrap_or_default(),
                failures: failures.iter().filter(|(p, _)| *p == pos).map(|(_, f)| f.clone()).collect(),
            })
        };
        Ok(rows.iter().map(case).collect::<sqlx::Result<_>>()?)
    }

    /// The runs a suite run submitted, by id.
    pub async fn suite_run_ids(&self, id: i64) -> StoreResult<Vec<i64>> {
        Ok(sqlx::query_scalar("SELECT run_id FROM suite_runs WHERE suite_id = $1 ORDER BY run_id")
            .bind(id)
            .fetch_all(&self.reader)
            .await?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_suite_run_is_stored_with_its_cases_failures_and_runs_and_an_interrupted_one_errs() {
        let dir = std::env::temp_dir().join(format!("hssv-store-suites-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let store = Store::open(&dir.join("hssv.db")).await.unwrap();
        let id = store.create_suite("regression", "schedule", Some(100), 130).await.unwrap();
        let (rows, total) = store.list_suites(Page { limit: 10, offset: 0 }).await.unwrap();
        assert_eq!((total, rows[0].status.as_str(), rows[0].scheduled_at), (1, "running", Some(100)));
        let failure = SuiteFailure {
            scenario: "steps".into(),
            kind: "regression".into(),
            metric: Some("overshoot_pct_max".into()),
            measured: Some(41.0),
            baseline: Some(12.5),
            bound: Some("±max(3, 15%) = ±3 %".into()),
            message: "overshoot_pct_max moved".into(),
        };
        let case = |name: &str, verdict: &str, failures: Vec<SuiteFailure>| SuiteCase {
            name: name.into(),
            scenario: name.into(),
            kind: "run".into(),
            verdict: verdict.into(),
            time_s: 0.1,
            metrics: BTreeMap::from([("overshoot_pct_max".to_string(), 41.0)]),
            run_ids: Vec::new(),
            failures,
        };
        let result = SuiteResult {
            status: "failed".into(),
            cases: vec![case("gust", "pass", vec![]), case("steps", "fail", vec![failure.clone()])],
            error: None,
            finished_at: 200,
        };
        store.finish_suite(id, &result).await.unwrap();
        let row = store.suite(id).await.unwrap().unwrap();
        assert_eq!((row.status.as_str(), row.total, row.failed, row.errors), ("failed", 2, 1, 0));
        assert_eq!(store.suite_failures(id).await.unwrap(), vec![failure]);
        assert_eq!(store.suite_cases(id).await.unwrap(), result.cases);
        assert!(
            store.link_suite_runs(id, &[42]).await.is_err(),
            "a run that does not exist cannot be linked"
        );

        let other = store.create_suite("regression", "manual", None, 300).await.unwrap();
        assert_eq!(store.interrupt_suites(400, "stopped").await.unwrap(), 1);
        let row = store.suite(other).await.unwrap().unwrap();
        assert_eq!(
            (row.status.as_str(), row.error.as_deref(), row.finished_at),
            ("error", Some("stopped"), Some(400))
        );
        store.close().await;
        let _ = std::fs::remove_dir_all(&dir);
    }
}
