//! `GET /api/v1/trends?scenario=NAME&metric=NAME`: one metric of a scenario across its
//! finished runs, oldest first, with each run's own bounds on it and the nightly suite's
//! baseline and tolerance band; plus the metric names the scenario's runs recorded (the
//! page's choice list).

use super::query;
use crate::App;
use crate::clock::rfc3339;
use crate::error::{ApiResult, Problem};
use api::{TrendBaseline, TrendBound, TrendPoint, Trends, TrendsQuery, Verdict};
use axum::Json;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use std::collections::BTreeMap;

#[utoipa::path(get, path = "/api/v1/trends", operation_id = "trends_get", tag = "runs", params(TrendsQuery), responses((status = 200, description = "the metric across the scenario's runs", body = Trends), (status = 400, description = "a bad parameter", body = Problem), (status = 401, description = "no valid token", body = Problem)))]
pub(super) async fn get(
    State(app): State<App>,
    q: Result<Query<TrendsQuery>, QueryRejection>,
) -> ApiResult<Json<Trends>> {
    let TrendsQuery { scenario, metric } = query(q)?;
    // No stored name holds a NUL byte (PostgreSQL's text cannot): nothing matches.
    if scenario.contains('\0') || metric.as_deref().is_some_and(|m| m.contains('\0')) {
        return Ok(Json(Trends {
            scenario,
            metric,
            metrics: Vec::new(),
            points: Vec::new(),
            baseline: None,
        }));
    }
    let metrics = app.store.trend_metrics(&scenario).await?;
    let (points, baseline) = match &metric {
        None => (Vec::new(), None),
        Some(m) => {
            let mut bounds: BTreeMap<i64, Vec<TrendBound>> = BTreeMap::new();
            for (run, text) in app.store.trend_bounds(&scenario, m).await? {
                if let Some(b) = bound(&text) {
                    bounds.entry(run).or_default().push(b);
                }
            }
            let points = app
                .store
                .trend(&scenario, m)
                .await?
                .iter()
                .map(|p| TrendPoint {
                    t: rfc3339(p.finished_at),
                    run_id: p.run_id,
                    value: p.value,
                    verdict: p.verdict.as_deref().and_then(Verdict::parse),
                    bounds: bounds.remove(&p.run_id).unwrap_or_default(),
                })
                .collect();
            (points, baseline(&app, &scenario, m).await)
        }
    };
    Ok(Json(Trends { scenario, metric, metrics, points, baseline }))
}

/// A check's bound text (`< 20`, `>= 0.5`) as an operator and a number; `None` for any other
/// form (a tolerance around a value is not a line to draw).
fn bound(text: &str) -> Option<TrendBound> {
    let (op, value) = text.trim().split_once(' ')?;
    let value: f64 = value.trim().parse().ok().filter(|v: &f64| v.is_finite())?;
    plan::COMPARISON_OPS.contains(&op).then(|| TrendBound { op: op.to_string(), value })
}

/// The configured suite's baseline of `metric` for `scenario` (its first point), read from
/// the baseline file; `None` without a suite, or when the file or the entry is missing (the
/// suite's own run reports a broken baseline).
async fn baseline(app: &App, scenario: &str, metric: &str) -> Option<TrendBaseline> {
    let path = app.config.schedule.as_ref()?.baseline_path();
    let base = tokio::task::spawn_blocking(move || regress::Baseline::load(&path)).await.ok()?.ok()?;
    let m = base.scenarios.get(scenario)?.points.get(&0)?.metrics.get(metric)?;
    let tol = m.tolerance();
    let allowed = tol.allowed(m.value);
    let unit = plan::metric_info(metric).map_or("", |i| i.unit);
    Some(TrendBaseline {
        value: m.value,
        allowed,
        low: m.value - allowed,
        high: m.value + allowed,
        tolerance: tol.describe(m.value, unit),
    })
}

#[cfg(test)]
mod tests {
    use super::bound;

    #[test]
    fn bounds_parse_the_four_comparisons_and_nothing_else() {
        assert_eq!(bound("< 20").map(|b| (b.op, b.value)), Some(("<".into(), 20.0)));
        assert_eq!(bound(">= -0.5").map(|b| (b.op, b.value)), Some((">=".into(), -0.5)));
        assert!(bound("= 3 ± 10%").is_none());
        assert!(bound("< NaN").is_none());
        assert!(bound("<20").is_none());
    }
}
