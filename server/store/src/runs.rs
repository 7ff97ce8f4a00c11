//! Runs and what belongs to one: metrics, checks, events and artifacts; submissions
//! (with their campaign) and the state changes the queue makes.

use super::{NewCampaign, Page, Store, StoreResult, flag};
use api::{ErrorClass, Verdict};
use sqlx::any::AnyRow;
use sqlx::{Any, FromRow, Row, Transaction};

pub use api::RunStatus;

/// One run of a submission, before it is stored.
#[derive(Clone, Debug)]
pub struct NewRun {
    pub sweep_index: Option<i64>,
    pub params_json: String,
    pub overrides_json: String,
    pub plan_json: String,
    pub backend: String,
    pub priority: i64,
    pub realtime: bool,
    pub vehicle: String,
    pub controller: String,
}

/// A submission: the scenario version, the campaign of a sweep, and its runs.
#[derive(Clone, Debug)]
pub struct Submission {
    pub scenario_version_id: i64,
    pub campaign: Option<NewCampaign>,
    pub runs: Vec<NewRun>,
    pub now: i64,
    /// Who queued it: the token's name (`local` without auth).
    pub owner: Option<String>,
}

/// What a submission created.
#[derive(Clone, Debug)]
pub struct Submitted {
    pub campaign_id: Option<i64>,
    pub run_ids: Vec<i64>,
}

/// A run as listed (no plan, metrics or checks).
#[derive(Clone, Debug)]
pub struct RunRow {
    pub id: i64,
    pub scenario_id: i64,
    pub scenario_name: String,
    pub scenario_version: i64,
    pub scenario_hash: String,
    pub campaign_id: Option<i64>,
    pub sweep_index: Option<i64>,
    pub params_json: String,
    pub overrides_json: String,
    pub backend: String,
    pub priority: i64,
    pub realtime: bool,
    pub status: RunStatus,
    pub verdict: Option<Verdict>,
    pub error: Option<String>,
    /// Whose fault `error` is.
    pub error_class: Option<ErrorClass>,
    pub vehicle: String,
    pub controller: String,
    pub controller_hash: Option<String>,
    pub seed: Option<i64>,
    pub submitted_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
    /// Who queued it (a token's name; `local` without auth).
    pub owner: Option<String>,
    /// Who asked to cancel or abort it, and why.
    pub cancelled_by: Option<String>,
    pub cancel_reason: Option<String>,
}

impl RunRow {
    /// The run's status.
    pub fn status(&self) -> RunStatus {
        self.status
    }
}

/// A closed list's stored name read into its enum: NULL is `None`, a name outside the list a
/// decode error naming the column and the value (never a panic, never a silent default).
fn closed<T>(r: &AnyRow, column: &str, parse: fn(&str) -> Option<T>) -> sqlx::Result<Option<T>> {
    let Some(text) = r.try_get::<Option<String>, _>(column)? else { return Ok(None) };
    match parse(&text) {
        Some(v) => Ok(Some(v)),
        None => Err(sqlx::Error::ColumnDecode {
            index: column.to_string(),
            source: match r.try_get::<i64, _>("id") {
                Ok(id) => format!("row {id}: '{text}' is not a known {column}").into(),
                Err(_) => format!("'{text}' is not a known {column}").into(),
            },
        }),
    }
}

impl FromRow<'_, AnyRow> for RunRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            id: r.try_get("id")?,
            scenario_id: r.try_get("scenario_id")?,
            scenario_name: r.try_get("scenario_name")?,
            scenario_version: r.try_get("scenario_version")?,
            scenario_hash: r.try_get("scenario_hash")?,
            campaign_id: r.try_get("campaign_id")?,
            sweep_index: r.try_get("sweep_index")?,
            params_json: r.try_get("params_json")?,
            overrides_json: r.try_get("overrides_json")?,
            backend: r.try_get("backend")?,
            priority: r.try_get("priority")?,
            realtime: r.try_get::<i64, _>("realtime")? != 0,
            status: closed(r, "status", RunStatus::parse)?.ok_or_else(|| sqlx::Error::ColumnDecode {
                index: "status".into(),
                source: "a run without a status".into(),
            })?,
            verdict: closed(r, "verdict", Verdict::parse)?,
            error: r.try_get("error")?,
            error_class: closed(r, "error_class", ErrorClass::parse)?,
            vehicle: r.try_get("vehicle")?,
            controller: r.try_get("controller")?,
            controller_hash: r.try_get("controller_hash")?,
            seed: r.try_get("seed")?,
            submitted_at: r.try_get("submitted_at")?,
            started_at: r.try_get("started_at")?,
            finished_at: r.try_get("finished_at")?,
            owner: r.try_get("owner")?,
            cancelled_by: r.try_get("cancelled_by")?,
            cancel_reason: r.try_get("cancel_reason")?,
        })
    }
}

const RUN_COLUMNS: &str = "SELECT r.id, v.scenario_id, s.name AS scenario_name, v.version AS scenario_version, v.content_hash AS scenario_hash, \
     r.campaign_id, r.sweep_index, r.params_json, r.overrides_json, r.backend, r.priority, r.realtime, \
     r.status, r.verdict, r.error, r.error_class, r.vehicle, r.controller, r.controller_hash, r.seed, \
     r.submitted_at, r.started_at, r.finished_at, r.owner, r.cancelled_by, r.cancel_reason \
     FROM runs r JOIN scenario_versions v ON v.id = r.scenario_version_id JOIN scenarios s ON s.id = v.scenario_id";

/// Which runs to list; every field that is set must match.
#[derive(Clone, Debug, Default)]
pub struct RunFilter {
    pub status: Option<RunStatus>,
    pub scenario_id: Option<i64>,
    pub verdict: Option<String>,
    pub campaign_id: Option<i64>,
    /// `sim`, `nonlinear` or `rig`.
    pub backend: Option<String>,
    /// Submitted at or after, ms.
    pub since: Option<i64>,
    /// Submitted before, ms.
    pub until: Option<i64>,
    /// Oldest first instead of newest first.
    pub ascending: bool,
}

/// One evaluated check of a run: the API's own check, stored as it is served.
pub type CheckRow = api::RunCheck;

/// The columns after `message` that hold a check's evidence, in [`evidence`]'s order.
pub(super) const CHECK_EVIDENCE: &str = "limit_op, limit_value, limit_unit, limit_tolerance, limit_tolerance_unit, margin, step_index, step_t_s, bound_from";

/// A check's evidence as column values (see [`CHECK_EVIDENCE`]).
pub(super) struct Evidence {
    pub op: Option<String>,
    pub value: Option<f64>,
    pub unit: Option<String>,
    pub tolerance: Option<f64>,
    pub tolerance_unit: Option<String>,
    pub margin: Option<f64>,
    pub step_index: Option<i64>,
    pub step_t_s: Option<f64>,
    pub bound_from: Option<String>,
}

/// The evidence columns of check `c` (non-finite numbers as NULL).
pub(super) fn evidence(c: &CheckRow) -> Evidence {
    let fin = |x: Option<f64>| x.filter(|v| v.is_finite());
    let l = c.limit.as_ref().filter(|l| l.value.is_finite());
    Evidence {
        op: l.map(|l| l.op.clone()),
        value: l.map(|l| l.value),
        unit: l.map(|l| l.unit.clone()),
        tolerance: fin(l.and_then(|l| l.tolerance)),
        tolerance_unit: l.and_then(|l| l.tolerance_unit.clone()),
        margin: fin(c.margin),
        step_index: c.step.map(|s| i64::from(s.index)),
        step_t_s: c.step.and_then(|s| fin(Some(s.t_s))),
        bound_from: c.bound_from.map(|b| b.as_str().to_string()),
    }
}

/// A stored check as the API's: its verdict and bound source read into their enums (a name
/// outside the list is a decode error naming it).
fn check_of_row(r: AnyRow) -> sqlx::Result<CheckRow> {
    let r = &r;
    {
        let op: Option<String> = r.try_get("limit_op")?;
        let value: Option<f64> = r.try_get("limit_value")?;
        let limit = match (op, value) {
            (Some(op), Some(value)) => Some(api::CheckLimit {
                op,
                value,
                unit: r.try_get::<Option<String>, _>("limit_unit")?.unwrap_or_default(),
                tolerance: r.try_get("limit_tolerance")?,
                tolerance_unit: r.try_get("limit_tolerance_unit")?,
            }),
            _ => None,
        };
        let index: Option<i64> = r.try_get("step_index")?;
        let t_s: Option<f64> = r.try_get("step_t_s")?;
        Ok(CheckRow {
            name: r.try_get("name")?,
            kind: r.try_get("kind")?,
            verdict: closed(r, "verdict", Verdict::parse)?.ok_or_else(|| sqlx::Error::ColumnDecode {
                index: "verdict".into(),
                source: "a check without a verdict".into(),
            })?,
            measured: r.try_get("measured")?,
            bound: r.try_get("bound")?,
            first_failure_s: r.try_get("first_failure_s")?,
            at: r.try_get("at")?,
            message: r.try_get("message")?,
            limit,
            margin: r.try_get("margin")?,
            step: index
                .and_then(|i| u32::try_from(i).ok())
                .zip(t_s)
                .map(|(index, t_s)| api::CheckStep { index, t_s }),
            bound_from: closed(r, "bound_from", api::BoundFrom::parse)?,
        })
    }
}

/// Something that happened to a run: `kind` is `status` or `loop` (then `t_s` is run time).
#[derive(Clone, Debug)]
pub struct EventRow {
    pub at: i64,
    pub t_s: Option<f64>,
    pub kind: String,
    pub message: String,
    /// `info`, `warning` (a fault the run survived) or `error` (a safety trip).
    pub level: String,
}

impl FromRow<'_, AnyRow> for EventRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            at: r.try_get("at")?,
            t_s: r.try_get("t_s")?,
            kind: r.try_get("kind")?,
            message: r.try_get("message")?,
            level: r.try_get("level")?,
        })
    }
}

/// A file a run produced; `path` is relative to the data folder.
#[derive(Clone, Debug)]
pub struct ArtifactRow {
    pub kind: String,
    pub path: String,
    pub bytes: i64,
    pub complete: bool,
    pub created_at: i64,
}

impl FromRow<'_, AnyRow> for ArtifactRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            kind: r.try_get("kind")?,
            path: r.try_get("path")?,
            bytes: r.try_get("bytes")?,
            complete: r.try_get::<i64, _>("complete")? != 0,
            created_at: r.try_get("created_at")?,
        })
    }
}

/// Everything stored about one run beyond its row.
#[derive(Clone, Debug)]
pub struct RunDetails {
    pub plan_json: String,
    pub steps_json: Option<String>,
    pub metrics: Vec<(String, Option<f64>)>,
    pub checks: Vec<CheckRow>,
    pub events: Vec<EventRow>,
    pub artifacts: Vec<ArtifactRow>,
}

/// How a run ended, to store in one transaction.
#[derive(Clone, Debug)]
pub struct FinishedRun {
    pub status: RunStatus,
    pub verdict: Option<String>,
    pub error: Option<String>,
    /// Whose fault `error` is.
    pub error_class: Option<ErrorClass>,
    pub vehicle: Option<String>,
    pub controller: Option<String>,
    pub controller_hash: Option<String>,
    pub seed: Option<i64>,
    pub steps_json: Option<String>,
    pub metrics: Vec<(String, f64)>,
    pub checks: Vec<CheckRow>,
    pub events: Vec<EventRow>,
    pub artifact: Option<ArtifactRow>,
    pub finished_at: i64,
    /// The tunnel's conditions the run was flown and predicted at (a rig run with a source).
    pub conditions: Option<super::sessions::RunConditionsRow>,
}

/// A queued run as the scheduler needs it.
#[derive(Clone, Debug)]
pub struct Recovered {
    pub id: i64,
    pub priority: i64,
    pub backend: String,
}

pub(super) async fn add_event(tx: &mut Transaction<'_, Any>, run_id: i64, e: &EventRow) -> StoreResult<()> {
    sqlx::query("INSERT INTO events (run_id, at, t_s, kind, message, level) VALUES ($1, $2, $3, $4, $5, $6)")
        .bind(run_id)
        .bind(e.at)
        .bind(e.t_s)
        .bind(&e.kind)
        .bind(&e.message)
        .bind(&e.level)
        .execute(&mut **tx)
        .await?;
    Ok(())
}

pub(super) async fn add_artifact(
    tx: &mut Transaction<'_, Any>,
    run_id: i64,
    a: &ArtifactRow,
) -> StoreResult<()> {
    sqlx::query(
        "INSERT INTO artifacts (run_id, kind, path, bytes, complete, created_at) VALUES ($1, $2, $3, $4, $5, $6)",
    )
    .bind(run_id)
    .bind(&a.kind)
    .bind(&a.path)
    .bind(a.bytes)
    .bind(flag(a.complete))
    .bind(a.created_at)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

/// [`Store::finish_run`] inside a transaction (the agents' batched reports use it too).
/// The run's own row of [`Store::finish_run`]: status, verdict and what actually ran.
async fn finish_row(tx: &mut Transaction<'_, Any>, id: i64, f: &FinishedRun) -> StoreResult<()> {
    sqlx::query(
            "UPDATE runs SET status = $1, verdict = $2, error = $3, vehicle = coalesce($4, vehicle), \
             controller = coalesce($5, controller), controller_hash = $6, seed = $7, steps_json = $8, finished_at = $9, \
             error_class = $11 WHERE id = $10",
        )
        .bind(f.status.as_str())
        .bind(&f.verdict)
        .bind(&f.error)
        .bind(&f.vehicle)
        .bind(&f.controller)
        .bind(&f.controller_hash)
        .bind(f.seed)
        .bind(&f.steps_json)
        .bind(f.finished_at)
        .bind(id)
        .bind(f.error_class.map(|c| c.as_str()))
        .execute(&mut **tx)
        .await?;
    Ok(())
}

pub(super) async fn finish_tx(tx: &mut Transaction<'_, Any>, id: i64, f: &FinishedRun) -> StoreResult<()> {
    finish_row(tx, id, f).await?;
    if !f.metrics.is_empty() {
        // One statement for all metrics (a run has tens; an agent reports many runs at once).
        let rows: Vec<String> =
            (0..f.metrics.len()).map(|i| format!("($1, ${}, ${})", 2 + 2 * i, 3 + 2 * i)).collect();
        let sql = format!(
            "INSERT INTO metrics (run_id, name, value) VALUES {} \
                 ON CONFLICT (run_id, name) DO UPDATE SET value = excluded.value",
            rows.join(", ")
        );
        let mut q = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(id);
        let mut seen = std::collections::HashSet::new();
        for (name, value) in &f.metrics {
            // A name twice in one statement is an error on PostgreSQL: the last one counts.
            let _ = seen.insert(name);
            q = q.bind(name).bind(value.is_finite().then_some(*value));
        }
        if seen.len() == f.metrics.len() {
            q.execute(&mut **tx).await?;
        } else {
            for (name, value) in &f.metrics {
                sqlx::query(
                    "INSERT INTO metrics (run_id, name, value) VALUES ($1, $2, $3) \
                         ON CONFLICT (run_id, name) DO UPDATE SET value = excluded.value",
                )
                .bind(id)
                .bind(name)
                .bind(value.is_finite().then_some(*value))
                .execute(&mut **tx)
                .await?;
            }
        }
    }
    for (i, c) in f.checks.iter().enumerate() {
        let ev = evidence(c);
        sqlx::query(sqlx::AssertSqlSafe(format!(
                "INSERT INTO checks (run_id, position, name, kind, verdict, measured, bound, first_failure_s, at, message, \
                 {CHECK_EVIDENCE}) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19)",
            )))
            .bind(id)
            .bind(i as i64)
            .bind(&c.name)
            .bind(&c.kind)
            .bind(c.verdict.as_str())
            .bind(c.measured.filter(|m| m.is_finite()))
            .bind(&c.bound)
            .bind(c.first_failure_s.filter(|m| m.is_finite()))
            .bind(&c.at)
            .bind(&c.message)
            .bind(ev.op)
            .bind(ev.value)
            .bind(ev.unit)
            .bind(ev.tolerance)
            .bind(ev.tolerance_unit)
            .bind(ev.margin)
            .bind(ev.step_index)
            .bind(ev.step_t_s)
            .bind(ev.bound_from)
            .execute(&mut **tx)
            .await?;
    }
    for e in &f.events {
        add_event(tx, id, e).await?;
    }
    if let Some(a) = &f.artifact {
        add_artifact(tx, id, a).await?;
    }
    Ok(())
}

/// A status event at `at`.
pub fn status_event(at: i64, message: impl Into<String>) -> EventRow {
    EventRow { at, t_s: None, kind: "status".into(), message: message.into(), level: "info".into() }
}

impl Store {
    /// Stores a submission in one transaction: the campaign (for a sweep), then one queued
    /// run per point, each with a `queued` event.
    pub async fn submit(&self, s: &Submission) -> StoreResult<Submitted> {
        let mut tx = self.writer.begin().await?;
        let campaign_id = match &s.campaign {
            None => None,
            Some(c) => Some(
                sqlx::query_scalar(
                    "INSERT INTO campaigns (name, scenario_version_id, axes_json, run_count, created_at) \
                     VALUES ($1, $2, $3, $4, $5) RETURNING id",
                )
                .bind(&c.name)
                .bind(s.scenario_version_id)
                .bind(&c.axes_json)
                .bind(s.runs.len() as i64)
                .bind(s.now)
                .fetch_one(&mut *tx)
                .await?,
            ),
        };
        let mut run_ids = Vec::with_capacity(s.runs.len());
        let queued = status_event(s.now, "queued");
        for r in &s.runs {
            let id: i64 = sqlx::query_scalar(
                "INSERT INTO runs (scenario_version_id, campaign_id, sweep_index, params_json, overrides_json, \
                 plan_json, backend, priority, realtime, status, vehicle, controller, submitted_at, owner) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, 'queued', $10, $11, $12, $13) RETURNING id",
            )
            .bind(s.scenario_version_id)
            .bind(campaign_id)
            .bind(r.sweep_index)
            .bind(&r.params_json)
            .bind(&r.overrides_json)
            .bind(&r.plan_json)
            .bind(&r.backend)
            .bind(r.priority)
            .bind(flag(r.realtime))
            .bind(&r.vehicle)
            .bind(&r.controller)
            .bind(s.now)
            .bind(&s.owner)
            .fetch_one(&mut *tx)
            .await?;
            add_event(&mut tx, id, &queued).await?;
            run_ids.push(id);
        }
        tx.commit().await?;
        Ok(Submitted { campaign_id, run_ids })
    }

    /// One page of runs matching `f`, and how many match in all.
    pub async fn list_runs(&self, f: &RunFilter, page: Page) -> StoreResult<(Vec<RunRow>, i64)> {
        // Every condition is a fixed fragment with a bound value: the SQL text depends only
        // on which filters are set, never on their values.
        let mut conds: Vec<&str> = Vec::new();
        if f.status.is_some() {
            conds.push("r.status =");
        }
        if f.scenario_id.is_some() {
            conds.push("v.scenario_id =");
        }
        if f.verdict.is_some() {
            conds.push("r.verdict =");
        }
        if f.campaign_id.is_some() {
            conds.push("r.campaign_id =");
        }
        if f.backend.is_some() {
            conds.push("r.backend =");
        }
        if f.since.is_some() {
            conds.push("r.submitted_at >=");
        }
        if f.until.is_some() {
            conds.push("r.submitted_at <");
        }
        // Placeholders are numbered in the order the values are bound ($1, $2, …).
        let numbered: Vec<String> =
            conds.iter().enumerate().map(|(i, c)| format!("{c} ${}", i + 1)).collect();
        let wher =
            if conds.is_empty() { String::new() } else { format!(" WHERE {}", numbered.join(" AND ")) };
        let order = if f.ascending { "ASC" } else { "DESC" };
        let (lim, off) = (conds.len() + 1, conds.len() + 2);
        let list_sql = format!("{RUN_COLUMNS}{wher} ORDER BY r.id {order} LIMIT ${lim} OFFSET ${off}");
        let count_sql = format!(
            "SELECT count(*) FROM runs r JOIN scenario_versions v ON v.id = r.scenario_version_id{wher}"
        );
        macro_rules! bind_filters {
            ($q:expr) => {{
                let mut q = $q;
                if let Some(s) = f.status {
                    q = q.bind(s.as_str());
                }
                if let Some(s) = f.scenario_id {
                    q = q.bind(s);
                }
                if let Some(v) = &f.verdict {
                    q = q.bind(v.clone());
                }
                if let Some(c) = f.campaign_id {
                    q = q.bind(c);
                }
                if let Some(b) = &f.backend {
                    q = q.bind(b.clone());
                }
                if let Some(t) = f.since {
                    q = q.bind(t);
                }
                if let Some(t) = f.until {
                    q = q.bind(t);
                }
                q
            }};
        }
        // One read transaction: the page and the total come from the same snapshot, so a
        // run finishing between the two queries cannot make them disagree.
        let mut tx = self.reader.begin().await?;
        let rows = bind_filters!(sqlx::query_as::<_, RunRow>(sqlx::AssertSqlSafe(list_sql)))
            .bind(page.limit)
            .bind(page.offset)
            .fetch_all(&mut *tx)
            .await?;
        let total: i64 =
            bind_filters!(sqlx::query_scalar(sqlx::AssertSqlSafe(count_sql))).fetch_one(&mut *tx).await?;
        tx.commit().await?;
        Ok((rows, total))
    }

    /// A run by id.
    pub async fn run(&self, id: i64) -> StoreResult<Option<RunRow>> {
        Ok(sqlx::query_as(sqlx::AssertSqlSafe(format!("{RUN_COLUMNS} WHERE r.id = $1")))
            .bind(id)
            .fetch_optional(&self.reader)
            .await?)
    }

    /// A run's plan, metrics, checks, events and artifacts.
    pub async fn run_details(&self, id: i64) -> StoreResult<Option<RunDetails>> {
        let head: Option<(String, Option<String>)> =
            sqlx::query_as("SELECT plan_json, steps_json FROM runs WHERE id = $1")
                .bind(id)
                .fetch_optional(&self.reader)
                .await?;
        let Some((plan_json, steps_json)) = head else { return Ok(None) };
        let metrics = sqlx::query_as("SELECT name, value FROM metrics WHERE run_id = $1 ORDER BY name")
            .bind(id)
            .fetch_all(&self.reader)
            .await?;
        let checks = sqlx::query(sqlx::AssertSqlSafe(format!(
            "SELECT name, kind, verdict, measured, bound, first_failure_s, at, message, {CHECK_EVIDENCE} \
                 FROM checks WHERE run_id = $1 ORDER BY position"
        )))
        .bind(id)
        .try_map(check_of_row)
        .fetch_all(&self.reader)
        .await?;
        let events =
            sqlx::query_as("SELECT at, t_s, kind, message, level FROM events WHERE run_id = $1 ORDER BY id")
                .bind(id)
                .fetch_all(&self.reader)
                .await?;
        let artifacts = self.artifacts(id).await?;
        Ok(Some(RunDetails { plan_json, steps_json, metrics, checks, events, artifacts }))
    }

    /// The files of a run, oldest first.
    pub async fn artifacts(&self, id: i64) -> StoreResult<Vec<ArtifactRow>> {
        Ok(sqlx::query_as(
            "SELECT kind, path, bytes, complete, created_at FROM artifacts WHERE run_id = $1 ORDER BY id",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?)
    }

    /// The plan of a run as stored (JSON).
    pub async fn run_plan(&self, id: i64) -> StoreResult<Option<String>> {
        Ok(sqlx::query_scalar("SELECT plan_json FROM runs WHERE id = $1")
            .bind(id)
            .fetch_optional(&self.writer)
            .await?)
    }

    /// Moves a queued run to running (its attempt counted); false when it was not queued any more.
    pub async fn mark_running(&self, id: i64, now: i64) -> StoreResult<bool> {
        let mut tx = self.writer.begin().await?;
        let done = sqlx::query(
            "UPDATE runs SET status = 'running', started_at = $1, attempts = attempts + 1 \
             WHERE id = $2 AND status = 'queued'",
        )
        .bind(now)
        .bind(id)
        .execute(&mut *tx)
        .await?;
        if done.rows_affected() == 1 {
            add_event(&mut tx, id, &status_event(now, "running")).await?;
        }
        tx.commit().await?;
        Ok(done.rows_affected() == 1)
    }

    /// Stores how a run ended: its row, metrics, checks, events and artifact, in one transaction.
    pub async fn finish_run(&self, id: i64, f: &FinishedRun) -> StoreResult<()> {
        let mut tx = self.writer.begin().await?;
        finish_tx(&mut tx, id, f).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Cancels a run that is still queued; false when it was not queued.
    pub async fn cancel_queued(&self, id: i64, now: i64) -> StoreResult<bool> {
        let mut tx = self.writer.begin().await?;
        let done = sqlx::query(
            "UPDATE runs SET status = 'cancelled', finished_at = $1, error = 'cancelled before it started' \
             WHERE id = $2 AND status = 'queued'",
        )
        .bind(now)
        .bind(id)
        .execute(&mut *tx)
        .await?;
        if done.rows_affected() == 1 {
            add_event(&mut tx, id, &status_event(now, "cancelled while queued")).await?;
        }
        tx.commit().await?;
        Ok(done.rows_affected() == 1)
    }

    /// Records who asked to cancel or abort a run that is still queued or running, and why,
    /// with the same words as one of its events (`kind` `cancel`); false when it had ended.
    pub async fn record_cancel(
        &self,
        id: i64,
        by: &str,
        reason: Option<&str>,
        event: &EventRow,
    ) -> StoreResult<bool> {
        let mut tx = self.writer.begin().await?;
        let done = sqlx::query(
            "UPDATE runs SET cancelled_by = $1, cancel_reason = $2 \
             WHERE id = $3 AND status IN ('queued', 'running')",
        )
        .bind(by)
        .bind(reason)
        .bind(id)
        .execute(&mut *tx)
        .await?;
        if done.rows_affected() == 1 {
            add_event(&mut tx, id, event).await?;
        }
        tx.commit().await?;
        Ok(done.rows_affected() == 1)
    }

    /// Adds one event to a run.
    pub async fn add_event(&self, id: i64, e: &EventRow) -> StoreResult<()> {
        let mut tx = self.writer.begin().await?;
        add_event(&mut tx, id, e).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Runs left `running` by a server that stopped without finishing them, by its own
    /// workers (runs held by agents keep flying: their leases say whether they still are).
    pub async fn running_ids(&self) -> StoreResult<Vec<i64>> {
        Ok(sqlx::query_scalar(
            "SELECT id FROM runs WHERE status = 'running' AND (agent_id IS NULL OR agent_id IN \
             (SELECT id FROM agents WHERE embedded = 1)) ORDER BY id",
        )
        .fetch_all(&self.writer)
        .await?)
    }

    /// The backend of each run left `running` by a server that stopped without finishing it,
    /// by its own workers (runs held by agents keep flying: their leases say whether they still are).
    pub async fn running_backends(&self) -> StoreResult<Vec<(i64, String)>> {
        Ok(sqlx::query_as(
            "SELECT id, backend FROM runs WHERE status = 'running' AND (agent_id IS NULL OR agent_id IN \
             (SELECT id FROM agents WHERE embedded = 1)) ORDER BY id",
        )
        .fetch_all(&self.writer)
        .await?)
    }

    /// Marks a run that was running when the server stopped as interrupted, keeping the
    /// partial recording it left (if any) as its artifact.
    pub async fn mark_interrupted(
        &self,
        id: i64,
        now: i64,
        message: &str,
        artifact: Option<&ArtifactRow>,
    ) -> StoreResult<()> {
        self.mark_stopped(id, now, message, artifact, false).await
    }

    /// Marks a rig run left `running` by a stopped server as interrupted (never queued again:
    /// a rig run is not retried), verdict `aborted` (no result was judged), with `reason` and
    /// an error event: its surfaces were left to the rig's own watchdog.
    pub async fn mark_rig_stopped(
        &self,
        id: i64,
        now: i64,
        reason: &str,
        artifact: Option<&ArtifactRow>,
    ) -> StoreResult<()> {
        self.mark_stopped(id, now, reason, artifact, true).await
    }

    async fn mark_stopped(
        &self,
        id: i64,
        now: i64,
        message: &str,
        artifact: Option<&ArtifactRow>,
        rig: bool,
    ) -> StoreResult<()> {
        let (status, verdict) = ("interrupted", rig.then_some("aborted"));
        let mut tx = self.writer.begin().await?;
        sqlx::query(
            "UPDATE runs SET status = $1, verdict = coalesce($2, verdict), finished_at = $3, error = $4 \
             WHERE id = $5 AND status = 'running'",
        )
        .bind(status)
        .bind(verdict)
        .bind(now)
        .bind(message)
        .bind(id)
        .execute(&mut *tx)
        .await?;
        let mut ev = status_event(now, format!("{status}: {message}"));
        if rig {
            ev.level = "error".into();
        }
        add_event(&mut tx, id, &ev).await?;
        if let Some(a) = artifact {
            add_artifact(&mut tx, id, a).await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// A simulated run a stopped server left `running` goes back to `queued` if it has had
    /// fewer than `max_attempts` attempts (the attempt's end in its events, as for a lapsed
    /// agent lease); the attempt that ended and whether the run was queued again.
    pub async fn requeue_interrupted(
        &self,
        id: i64,
        now: i64,
        message: &str,
        max_attempts: i64,
    ) -> StoreResult<Option<(i64, bool)>> {
        let mut tx = self.writer.begin().await?;
        let attempts: Option<i64> =
            sqlx::query_scalar("SELECT attempts FROM runs WHERE id = $1 AND status = 'running'")
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
        // A run started by a server that did not count attempts had its first.
        let Some(attempt) = attempts.map(|a| a.max(1)) else { return Ok(None) };
        if attempt >= max_attempts {
            return Ok(Some((attempt, false)));
        }
        sqlx::query(
            "UPDATE runs SET status = 'queued', started_at = NULL, attempts = $1, agent_id = NULL, \
             lease_expires_at = NULL WHERE id = $2 AND status = 'running'",
        )
        .bind(attempt)
        .bind(id)
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "UPDATE run_attempts SET ended_at = $1, outcome = 'server stopped' WHERE run_id = $2 AND ended_at IS NULL",
        )
        .bind(now)
        .bind(id)
        .execute(&mut *tx)
        .await?;
        let e = status_event(now, format!("queued again: {message} (attempt {attempt} of {max_attempts})"));
        add_event(&mut tx, id, &e).await?;
        tx.commit().await?;
        Ok(Some((attempt, true)))
    }

    /// The queued runs in the order they will be taken: priority (high first), then id.
    pub async fn queued_runs(&self) -> StoreResult<Vec<Recovered>> {
        let rows: Vec<(i64, i64, String)> = sqlx::query_as(
            "SELECT id, priority, backend FROM runs WHERE status = 'queued' ORDER BY priority DESC, id",
        )
        .fetch_all(&self.writer)
        .await?;
        Ok(rows.into_iter().map(|(id, priority, backend)| Recovered { id, priority, backend }).collect())
    }
}
