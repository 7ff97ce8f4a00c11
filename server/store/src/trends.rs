//! One metric of a scenario across its runs over time, for the dashboard's Trends page.

use super::{Store, StoreResult};
use sqlx::Row;
use sqlx::any::AnyRow;

/// One run's value of a metric: when the run finished (ms), its id, value and verdict.
#[derive(Clone, Debug)]
pub struct TrendPoint {
    pub finished_at: i64,
    pub run_id: i64,
    pub value: Option<f64>,
    pub verdict: Option<String>,
}

impl sqlx::FromRow<'_, AnyRow> for TrendPoint {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            finished_at: r.try_get("finished_at")?,
            run_id: r.try_get("run_id")?,
            value: r.try_get("value")?,
            verdict: r.try_get("verdict")?,
        })
    }
}

impl Store {
    /// The finished runs of scenario `name` that recorded `metric`, oldest first.
    pub async fn trend(&self, scenario: &str, metric: &str) -> StoreResult<Vec<TrendPoint>> {
        Ok(sqlx::query_as(
            "SELECT r.finished_at AS finished_at, r.id AS run_id, m.value AS value, r.verdict AS verdict \
             FROM runs r JOIN scenario_versions v ON v.id = r.scenario_version_id \
             JOIN scenarios s ON s.id = v.scenario_id \
             JOIN metrics m ON m.run_id = r.id AND m.name = $1 \
             WHERE s.name = $2 AND r.finished_at IS NOT NULL ORDER BY r.finished_at, r.id",
        )
        .bind(metric)
        .bind(scenario)
        .fetch_all(&self.reader)
        .await?)
    }

    /// The whole-run checks on `metric` of the finished runs of scenario `name`: (run id,
    /// bound text such as `< 20`). A check's name starts with its metric and a space, and a
    /// check scoped to a segment says ` in segment ` (its bound is not the run's).
    pub async fn trend_bounds(&self, scenario: &str, metric: &str) -> StoreResult<Vec<(i64, String)>> {
        let rows = sqlx::query(
            "SELECT c.run_id AS run_id, c.bound AS bound FROM checks c JOIN runs r ON r.id = c.run_id \
             JOIN scenario_versions v ON v.id = r.scenario_version_id \
             JOIN scenarios s ON s.id = v.scenario_id \
             WHERE s.name = $1 AND r.finished_at IS NOT NULL AND c.kind = 'metric' \
             AND substr(c.name, 1, length($2) + 1) = $3 AND c.name NOT LIKE '% in segment %' \
             ORDER BY c.run_id, c.position",
        )
        .bind(scenario)
        .bind(metric)
        .bind(format!("{metric} "))
        .fetch_all(&self.reader)
        .await?;
        rows.iter().map(|r| Ok((r.try_get("run_id")?, r.try_get("bound")?))).collect()
    }

    /// The metric names recorded by any run of scenario `name`, sorted.
    pub async fn trend_metrics(&self, scenario: &str) -> StoreResult<Vec<String>> {
        Ok(sqlx::query_scalar(
            "SELECT DISTINCT m.name FROM metrics m JOIN runs r ON r.id = m.run_id \
             JOIN scenario_versions v ON v.id = r.scenario_version_id \
             JOIN scenarios s ON s.id = v.scenario_id WHERE s.name = $1 ORDER BY m.name",
        )
        .bind(scenario)
        .fetch_all(&self.reader)
        .await?)
    }
}
