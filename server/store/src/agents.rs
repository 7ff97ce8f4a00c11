//! Agents and their leases (design decision 7): registration, batched claims in one
//! transaction (`FOR UPDATE SKIP LOCKED` on PostgreSQL; SQLite's one writer and
//! `BEGIN IMMEDIATE` on SQLite), heartbeats that extend every lease an agent holds, reports
//! accepted only from the holder, and expiry: a simulated run goes back to the queue (at most
//! `max_attempts` attempts), a rig run ends `aborted`.

use super::runs::{add_artifact, status_event};
use super::{Backend, FinishedRun, Store, StoreResult};
use campaign::merged::Merged;
use campaign::stats::Observed;
use sqlx::any::AnyRow;
use sqlx::{Executor, FromRow, Row};
use std::collections::BTreeMap;

/// An agent as registered.
#[derive(Clone, Debug)]
pub struct NewAgent {
    pub name: String,
    /// The name of the token it registered with (`local` without auth).
    pub token_name: Option<String>,
    pub sim_slots: i64,
    /// The rig it flies, if any, and that rig's limits (JSON).
    pub rig: Option<String>,
    pub rig_json: Option<String>,
    pub now: i64,
}

/// A stored agent.
#[derive(Clone, Debug)]
pub struct AgentRow {
    pub id: i64,
    pub name: String,
    pub token_name: Option<String>,
    pub sim_slots: i64,
    pub rig: Option<String>,
    pub registered_at: i64,
    pub last_seen_at: i64,
    /// Runs it holds now.
    pub holding: i64,
}

impl FromRow<'_, AnyRow> for AgentRow {
    fn from_row(r: &AnyRow) -> sqlx::Result<Self> {
        Ok(Self {
            id: r.try_get("id")?,
            name: r.try_get("name")?,
            token_name: r.try_get("token_name")?,
            sim_slots: r.try_get("sim_slots")?,
            rig: r.try_get("rig")?,
            registered_at: r.try_get("registered_at")?,
            last_seen_at: r.try_get("last_seen_at")?,
            holding: r.try_get("holding")?,
        })
    }
}

/// A run an agent holds, as its report is judged: its plan and when its lease began, ms.
#[derive(Clone, Debug)]
pub struct HeldRun {
    pub id: i64,
    pub plan_json: String,
    pub started_at: Option<i64>,
    pub campaign_id: Option<i64>,
}

/// A run handed to an agent: what it needs to fly it.
#[derive(Clone, Debug)]
pub struct ClaimedRun {
    pub id: i64,
    pub priority: i64,
    pub backend: String,
    pub realtime: bool,
    pub plan_json: String,
    pub scenario_name: String,
    pub scenario_hash: String,
    pub campaign_id: Option<i64>,
    /// 1 for the first attempt.
    pub attempt: i64,
}

/// What one claim asks for.
#[derive(Clone, Debug)]
pub struct Claim<'a> {
    pub agent: i64,
    pub agent_name: &'a str,
    /// Simulated runs it may take now.
    pub sim: i64,
    /// The rig whose one slot is free (a rig run for it or for any rig), if any.
    pub rig: Option<&'a str>,
    pub now: i64,
    pub lease_until: i64,
    /// The `running` event's message (None: "running on agent NAME (attempt N)").
    pub running_event: Option<&'a str>,
}

/// A run whose lease expired, and what became of it.
#[derive(Clone, Debug)]
pub struct Expired {
    pub id: i64,
    pub priority: i64,
    pub backend: String,
    pub campaign_id: Option<i64>,
    /// Back in the queue (a simulated run with attempts left); else it ended.
    pub requeued: bool,
    /// How it ended when it did not go back: `aborted` (rig) or `done` (error, attempts spent).
    pub status: &'static str,
}

/// One attempt at a run.
#[derive(Clone, Debug, PartialEq)]
pub struct AttemptRow {
    pub attempt: i64,
    pub agent_id: i64,
    pub started_at: i64,
    pub ended_at: Option<i64>,
    pub outcome: Option<String>,
}

/// (id, priority, backend, campaign, attempts, agent) of a running run with a lease.
type LeaseRow = (i64, i64, String, Option<i64>, i64, Option<i64>);
/// (attempt, agent, started, ended, outcome).
type AttemptTuple = (i64, i64, i64, Option<i64>, Option<String>);

const CLAIM_COLUMNS: &str = "r.id, r.priority, r.backend, r.realtime, r.plan_json, r.campaign_id, r.attempts, \
     s.name AS scenario_name, v.content_hash AS scenario_hash";

/// One value of a multi-row insert.
enum Val {
    I(i64),
    F(Option<f64>),
    T(String),
    OT(Option<String>),
    OI(Option<i64>),
}

/// Inserts `rows` (all of one width) in statements of at most ~1,000 values each:
/// `head` `($1, …), (…)` `tail`.
async fn insert_rows(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    head: &str,
    rows: Vec<Vec<Val>>,
    tail: &str,
) -> StoreResult<()> {
    let Some(width) = rows.first().map(Vec::len) else { return Ok(()) };
    let per = (1000 / width).max(1);
    for chunk in rows.chunks(per) {
        let groups: Vec<String> = (0..chunk.len()).map(|i| placeholders(1 + i * width, width)).collect();
        let sql = format!("{head}{}{tail}", groups.join(", "));
        let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
        for row in chunk {
            for v in row {
                q = match v {
                    Val::I(x) => q.bind(*x),
                    Val::F(x) => q.bind(*x),
                    Val::T(x) => q.bind(x.clone()),
                    Val::OT(x) => q.bind(x.clone()),
                    Val::OI(x) => q.bind(*x),
                };
            }
        }
        q.execute(&mut **tx).await?;
    }
    Ok(())
}

/// `($k, $k+1, …)` for `n` values starting at placeholder `k`.
fn placeholders(k: usize, n: usize) -> String {
    let list: Vec<String> = (k..k + n).map(|i| format!("${i}")).collect();
    format!("({})", list.join(", "))
}

impl Store {
    /// Registers an agent; its id.
    pub async fn register_agent(&self, a: &NewAgent) -> StoreResult<i64> {
        Ok(sqlx::query_scalar(
            "INSERT INTO agents (name, token_name, sim_slots, rig, rig_json, registered_at, last_seen_at) \
             VALUES ($1, $2, $3, $4, $5, $6, $6) RETURNING id",
        )
        .bind(&a.name)
        .bind(&a.token_name)
        .bind(a.sim_slots)
        .bind(&a.rig)
        .bind(&a.rig_json)
        .bind(a.now)
        .fetch_one(&self.writer)
        .await?)
    }

    /// The agent row of the server's own workers, made on the first start and kept (with
    /// its slots brought up to date): the runs they fly are leased and reported as an
    /// agent's, and their leases never lapse (the server recovers its own runs at start).
    pub async fn embedded_agent(
        &self,
        name: &str,
        sim_slots: i64,
        rig: Option<&str>,
        now: i64,
    ) -> StoreResult<i64> {
        let found: Option<i64> =
            sqlx::query_scalar("SELECT id FROM agents WHERE embedded = 1 ORDER BY id LIMIT 1")
                .fetch_optional(&self.writer)
                .await?;
        if let Some(id) = found {
            sqlx::query(
                "UPDATE agents SET name = $1, sim_slots = $2, rig = $3, last_seen_at = $4 WHERE id = $5",
            )
            .bind(name)
            .bind(sim_slots)
            .bind(rig)
            .bind(now)
            .bind(id)
            .execute(&self.writer)
            .await?;
            return Ok(id);
        }
        Ok(sqlx::query_scalar(
            "INSERT INTO agents (name, token_name, sim_slots, rig, rig_json, registered_at, last_seen_at, embedded) \
             VALUES ($1, NULL, $2, $3, NULL, $4, $4, 1) RETURNING id",
        )
        .bind(name)
        .bind(sim_slots)
        .bind(rig)
        .bind(now)
        .fetch_one(&self.writer)
        .await?)
    }

    /// Every agent with the runs it holds, newest first (not the server's own workers).
    pub async fn agents(&self) -> StoreResult<Vec<AgentRow>> {
        Ok(sqlx::query_as(
            "SELECT a.id, a.name, a.token_name, a.sim_slots, a.rig, a.registered_at, a.last_seen_at, \
             (SELECT count(*) FROM runs r WHERE r.agent_id = a.id AND r.status = 'running') AS holding \
             FROM agents a WHERE a.embedded = 0 ORDER BY a.id DESC",
        )
        .fetch_all(&self.reader)
        .await?)
    }

    /// An agent by id (never the server's own workers: no request may act as them).
    pub async fn agent(&self, id: i64) -> StoreResult<Option<AgentRow>> {
        Ok(sqlx::query_as(
            "SELECT a.id, a.name, a.token_name, a.sim_slots, a.rig, a.registered_at, a.last_seen_at, \
             (SELECT count(*) FROM runs r WHERE r.agent_id = a.id AND r.status = 'running') AS holding \
             FROM agents a WHERE a.id = $1 AND a.embedded = 0",
        )
        .bind(id)
        .fetch_optional(&self.writer)
        .await?)
    }

    /// Hands queued runs to an agent in one transaction: up to `sim` simulated runs and, when
    /// its rig is free, one rig run, in queue order (priority, then FIFO). Each becomes
    /// `running`, held by the agent until `lease_until`, its attempt counted and recorded.
    pub async fn claim(&self, c: &Claim<'_>) -> StoreResult<Vec<ClaimedRun>> {
        let skip_locked = if self.backend == Backend::Postgres { " FOR UPDATE SKIP LOCKED" } else { "" };
        let begin = if self.backend == Backend::Sqlite { "BEGIN IMMEDIATE" } else { "BEGIN" };
        let mut tx = self.writer.begin_with(begin).await?;
        let mut ids: Vec<i64> = Vec::new();
        let update = "UPDATE runs SET status = 'running', agent_id = $1, lease_expires_at = $2, started_at = $3, \
                      attempts = attempts + 1 WHERE id IN ";
        if c.sim > 0 {
            let sql = format!(
                "{update}(SELECT id FROM runs WHERE status = 'queued' AND backend <> 'rig' \
                 ORDER BY priority DESC, id LIMIT $4{skip_locked}) RETURNING id"
            );
            let got: Vec<i64> = sqlx::query_scalar(sqlx::AssertSqlSafe(sql))
                .bind(c.agent)
                .bind(c.lease_until)
                .bind(c.now)
                .bind(c.sim)
                .fetch_all(&mut *tx)
                .await?;
            ids.extend(got);
        }
        if let Some(rig) = c.rig {
            // One run at a time per rig: none of this rig's runs may be flying already, by
            // an agent or by the server's own workers.
            let sql = format!(
                "{update}(SELECT id FROM runs WHERE status = 'queued' AND backend = 'rig' \
                 AND (rig IS NULL OR rig = $4) AND NOT EXISTS (SELECT 1 FROM runs b WHERE b.status = 'running' \
                 AND b.backend = 'rig' AND (b.rig IS NULL OR b.rig = $4)) \
                 ORDER BY priority DESC, id LIMIT 1{skip_locked}) RETURNING id"
            );
            let got: Vec<i64> = sqlx::query_scalar(sqlx::AssertSqlSafe(sql))
                .bind(c.agent)
                .bind(c.lease_until)
                .bind(c.now)
                .bind(rig)
                .fetch_all(&mut *tx)
                .await?;
            ids.extend(got);
        }
        if ids.is_empty() {
            tx.commit().await?;
            return Ok(Vec::new());
        }
        let list = placeholders(1, ids.len());
        let sql = format!(
            "SELECT {CLAIM_COLUMNS} FROM runs r JOIN scenario_versions v ON v.id = r.scenario_version_id \
             JOIN scenarios s ON s.id = v.scenario_id WHERE r.id IN {list} ORDER BY r.priority DESC, r.id"
        );
        let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
        for id in &ids {
            q = q.bind(*id);
        }
        let rows = q.fetch_all(&mut *tx).await?;
        let mut runs = Vec::with_capacity(rows.len());
        for r in &rows {
            runs.push(ClaimedRun {
                id: r.try_get("id")?,
                priority: r.try_get("priority")?,
                backend: r.try_get("backend")?,
                realtime: r.try_get::<i64, _>("realtime")? != 0,
                plan_json: r.try_get("plan_json")?,
                scenario_name: r.try_get("scenario_name")?,
                scenario_hash: r.try_get("scenario_hash")?,
                campaign_id: r.try_get("campaign_id")?,
                attempt: r.try_get("attempts")?,
            });
        }
        // The attempts and the `running` events, each in one statement.
        let mut sql =
            String::from("INSERT INTO run_attempts (run_id, attempt, agent_id, started_at) VALUES ");
        let mut ev = String::from("INSERT INTO events (run_id, at, kind, message, level) VALUES ");
        for (i, _) in runs.iter().enumerate() {
            let sep = if i > 0 { ", " } else { "" };
            sql.push_str(&format!("{sep}(${}, ${}, $1, $2)", 3 + 2 * i, 4 + 2 * i));
            ev.push_str(&format!("{sep}(${}, $1, 'status', ${}, 'info')", 2 + 2 * i, 3 + 2 * i));
        }
        let mut q = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(c.agent).bind(c.now);
        for r in &runs {
            q = q.bind(r.id).bind(r.attempt);
        }
        q.execute(&mut *tx).await?;
        let mut q = sqlx::query(sqlx::AssertSqlSafe(ev)).bind(c.now);
        for r in &runs {
            let m = match c.running_event {
                Some(m) => m.to_string(),
                None => format!("running on agent {} (attempt {})", c.agent_name, r.attempt),
            };
            q = q.bind(r.id).bind(m);
        }
        q.execute(&mut *tx).await?;
        sqlx::query("UPDATE agents SET last_seen_at = $1 WHERE id = $2")
            .bind(c.now)
            .bind(c.agent)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(runs)
    }

    /// Extends every lease `agent` holds to `lease_until`; the runs it holds.
    pub async fn heartbeat(&self, agent: i64, now: i64, lease_until: i64) -> StoreResult<Vec<i64>> {
        let mut tx = self.writer.begin().await?;
        let held: Vec<i64> = sqlx::query_scalar(
            "UPDATE runs SET lease_expires_at = $1 WHERE agent_id = $2 AND status = 'running' RETURNING id",
        )
        .bind(lease_until)
        .bind(agent)
        .fetch_all(&mut *tx)
        .await?;
        sqlx::query("UPDATE agents SET last_seen_at = $1 WHERE id = $2")
            .bind(now)
            .bind(agent)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        let mut held = held;
        held.sort_unstable();
        Ok(held)
    }

    /// The agent holding a running run (the embedded agent for the server's own workers; None: not running).
    pub async fn holder(&self, run: i64) -> StoreResult<Option<i64>> {
        Ok(sqlx::query_scalar::<_, Option<i64>>(
            "SELECT agent_id FROM runs WHERE id = $1 AND status = 'running'",
        )
        .bind(run)
        .fetch_optional(&self.writer)
        .await?
        .flatten())
    }

    /// The runs of `ids` that `agent` holds: each with its plan and when its lease began,
    /// what a report is judged against.
    pub async fn held_runs(&self, agent: i64, ids: &[i64]) -> StoreResult<Vec<HeldRun>> {
        let mut out = Vec::with_capacity(ids.len());
        for chunk in ids.chunks(500) {
            let sql = format!(
                "SELECT id, plan_json, started_at, campaign_id FROM runs WHERE agent_id = $1 AND status = 'running' \
                 AND id IN {}",
                placeholders(2, chunk.len())
            );
            let mut q =
                sqlx::query_as::<_, (i64, String, Option<i64>, Option<i64>)>(sqlx::AssertSqlSafe(sql))
                    .bind(agent);
            for id in chunk {
                q = q.bind(*id);
            }
            out.extend(q.fetch_all(&self.writer).await?.into_iter().map(
                |(id, plan_json, started_at, campaign_id)| HeldRun { id, plan_json, started_at, campaign_id },
            ));
        }
        Ok(out)
    }

    /// Stores the ends of runs `agent` reports, in one transaction; each only if the agent
    /// still holds it (the answer says which were taken). Metrics, checks and events of the
    /// whole batch go in a few multi-row statements, so a batch costs little more than a run.
    pub async fn finish_held(&self, agent: i64, reports: &[(i64, FinishedRun)]) -> StoreResult<Vec<bool>> {
        if reports.is_empty() {
            return Ok(Vec::new());
        }
        let mut tx = self.writer.begin().await?;
        // The runs it holds, each with its campaign.
        let mut held: Vec<(i64, Option<i64>)> = Vec::with_capacity(reports.len());
        for chunk in reports.chunks(500) {
            let sql = format!(
                "UPDATE runs SET lease_expires_at = NULL WHERE agent_id = $1 AND status = 'running' AND id IN {} \
                 RETURNING id, campaign_id",
                placeholders(2, chunk.len())
            );
            let mut q = sqlx::query_as::<_, (i64, Option<i64>)>(sqlx::AssertSqlSafe(sql)).bind(agent);
            for (id, _) in chunk {
                q = q.bind(*id);
            }
            held.extend(q.fetch_all(&mut *tx).await?);
        }
        held.sort_unstable();
        let campaign_of = |id: i64| held.binary_search_by_key(&id, |(h, _)| *h).ok().map(|i| held[i].1);
        let taken: Vec<bool> = reports.iter().map(|(id, _)| campaign_of(*id).is_some()).collect();
        let mine: Vec<&(i64, FinishedRun)> =
            reports.iter().zip(&taken).filter(|(_, t)| **t).map(|(r, _)| r).collect();
        let mut metrics = Vec::new();
        let mut checks = Vec::new();
        let mut events = Vec::new();
        // Every run's row in one statement per 100: UPDATE … FROM (VALUES …), both dialects.
        for chunk in mine.chunks(100) {
            let groups: Vec<String> = (0..chunk.len()).map(|i| placeholders(1 + i * 11, 11)).collect();
            let sql = format!(
                "UPDATE runs SET status = v.column2, verdict = v.column3, error = v.column4, \
                 vehicle = coalesce(v.column5, runs.vehicle), controller = coalesce(v.column6, runs.controller), \
                 controller_hash = v.column7, seed = v.column8, steps_json = v.column9, finished_at = v.column10, \
                 error_class = v.column11 \
                 FROM (VALUES {}) AS v WHERE runs.id = v.column1",
                groups.join(", ")
            );
            let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
            for (id, f) in chunk {
                q = q
                    .bind(*id)
                    .bind(f.status.as_str())
                    .bind(f.verdict.clone())
                    .bind(f.error.clone())
                    .bind(f.vehicle.clone())
                    .bind(f.controller.clone())
                    .bind(f.controller_hash.clone())
                    .bind(f.seed)
                    .bind(f.steps_json.clone())
                    .bind(f.finished_at)
                    .bind(f.error_class.map(|c| c.as_str()));
            }
            q.execute(&mut *tx).await?;
        }
        for (id, f) in &mine {
            let mut seen = std::collections::HashMap::new();
            for (name, value) in &f.metrics {
                seen.insert(name.as_str(), *value);
            }
            for (name, value) in seen {
                metrics.push(vec![
                    Val::I(*id),
                    Val::T(name.to_string()),
                    Val::F(value.is_finite().then_some(value)),
                ]);
            }
            for (i, c) in f.checks.iter().enumerate() {
                let ev = super::runs::evidence(c);
                checks.push(vec![
                    Val::I(*id),
                    Val::I(i as i64),
                    Val::T(c.name.clone()),
                    Val::T(c.kind.clone()),
                    Val::T(c.verdict.as_str().to_string()),
                    Val::F(c.measured.filter(|m| m.is_finite())),
                    Val::T(c.bound.clone()),
                    Val::F(c.first_failure_s.filter(|m| m.is_finite())),
                    Val::OT(c.at.clone()),
                    Val::T(c.message.clone()),
                    Val::OT(ev.op),
                    Val::F(ev.value),
                    Val::OT(ev.unit),
                    Val::F(ev.tolerance),
                    Val::OT(ev.tolerance_unit),
                    Val::F(ev.margin),
                    Val::OI(ev.step_index),
                    Val::F(ev.step_t_s),
                    Val::OT(ev.bound_from),
                ]);
            }
            for e in &f.events {
                events.push(vec![
                    Val::I(*id),
                    Val::I(e.at),
                    Val::F(e.t_s.filter(|t| t.is_finite())),
                    Val::T(e.kind.clone()),
                    Val::T(e.message.clone()),
                    Val::T(e.level.clone()),
                ]);
            }
            if let Some(a) = &f.artifact {
                add_artifact(&mut tx, *id, a).await?;
            }
            if let Some(c) = &f.conditions {
                super::sessions::add_run_conditions(&mut tx, *id, c).await?;
            }
        }
        insert_rows(
            &mut tx,
            "INSERT INTO metrics (run_id, name, value) VALUES ",
            metrics,
            " ON CONFLICT (run_id, name) DO UPDATE SET value = excluded.value",
        )
        .await?;
        insert_rows(
            &mut tx,
            &format!(
                "INSERT INTO checks (run_id, position, name, kind, verdict, measured, bound, first_failure_s, at, message, \
                 {}) VALUES ",
                super::runs::CHECK_EVIDENCE
            ),
            checks,
            "",
        )
        .await?;
        insert_rows(
            &mut tx,
            "INSERT INTO events (run_id, at, t_s, kind, message, level) VALUES ",
            events,
            "",
        )
        .await?;
        for chunk in mine.chunks(500) {
            let sql = format!(
                "UPDATE run_attempts SET ended_at = $1, outcome = 'reported' WHERE agent_id = $2 AND ended_at IS NULL \
                 AND run_id IN {}",
                placeholders(3, chunk.len())
            );
            let now = chunk.iter().map(|(_, f)| f.finished_at).max().unwrap_or_default();
            let mut q = sqlx::query(sqlx::AssertSqlSafe(sql)).bind(now).bind(agent);
            for (id, _) in chunk {
                q = q.bind(*id);
            }
            q.execute(&mut *tx).await?;
        }
        let mut by_campaign: BTreeMap<i64, Vec<Observed>> = BTreeMap::new();
        for (id, f) in &mine {
            if let Some(Some(c)) = campaign_of(*id) {
                by_campaign.entry(c).or_default().push(super::campaigns::observed(f));
            }
        }
        tx.commit().await?;
        // Each campaign's statistics merged with the batch's runs of it, each in a transaction
        // of its own that locks that one row: concurrent batches never wait on each other in
        // a cycle. One that fails leaves the campaign's count short, and its end then reads
        // every point: the results above are stored either way.
        for (campaign, runs) in by_campaign {
            let _ = self.merge_campaign_stats(campaign, &Merged::of(&runs)).await;
        }
        Ok(taken)
    }

    /// Merges `batch` into campaign `id`'s stored statistics, in one transaction.
    async fn merge_campaign_stats(&self, id: i64, batch: &Merged) -> StoreResult<()> {
        let mut tx = self.writer.begin().await?;
        super::campaigns::merge_stats(&mut tx, self.backend, id, batch).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Ends every lease that expired before `now`: a simulated run with fewer than
    /// `max_attempts` attempts goes back to the queue; one that used them all ends in error;
    /// a rig run ends `aborted` (never retried), keeping `partial` as its recording.
    pub async fn expire_leases(
        &self,
        now: i64,
        max_attempts: i64,
        partial: impl Fn(i64) -> Option<super::ArtifactRow>,
    ) -> StoreResult<Vec<Expired>> {
        let mut tx = self.writer.begin().await?;
        let rows: Vec<LeaseRow> = sqlx::query_as(
            "SELECT id, priority, backend, campaign_id, attempts, agent_id FROM runs \
             WHERE status = 'running' AND agent_id IS NOT NULL AND lease_expires_at < $1 \
             AND agent_id NOT IN (SELECT id FROM agents WHERE embedded = 1) ORDER BY id",
        )
        .bind(now)
        .fetch_all(&mut *tx)
        .await?;
        let mut out = Vec::with_capacity(rows.len());
        for (id, priority, backend, campaign_id, attempts, agent) in rows {
            let agent = agent.unwrap_or_default();
            let rig = backend == "rig";
            let (requeued, status) = if rig {
                let reason =
                    format!("agent {agent} lost its lease (no heartbeat): the rig run is not retried");
                sqlx::query(
                    "UPDATE runs SET status = 'aborted', verdict = 'aborted', error = $1, finished_at = $2, \
                     lease_expires_at = NULL WHERE id = $3",
                )
                .bind(&reason)
                .bind(now)
                .bind(id)
                .execute(&mut *tx)
                .await?;
                let mut e = status_event(now, format!("aborted: {reason}"));
                e.level = "error".into();
                super::runs::add_event(&mut tx, id, &e).await?;
                if let Some(a) = partial(id) {
                    add_artifact(&mut tx, id, &a).await?;
                }
                (false, "aborted")
            } else if attempts < max_attempts {
                sqlx::query(
                    "UPDATE runs SET status = 'queued', agent_id = NULL, lease_expires_at = NULL, started_at = NULL \
                     WHERE id = $1",
                )
                .bind(id)
                .execute(&mut *tx)
                .await?;
                let e = status_event(
                    now,
                    format!(
                        "queued again: agent {agent} lost its lease (attempt {attempts} of {max_attempts})"
                    ),
                );
                super::runs::add_event(&mut tx, id, &e).await?;
                (true, "queued")
            } else {
                let reason = format!("{attempts} attempts lost their agent's lease (at most {max_attempts})");
                sqlx::query(
                    "UPDATE runs SET status = 'done', verdict = 'error', error = $1, finished_at = $2, \
                     lease_expires_at = NULL WHERE id = $3",
                )
                .bind(&reason)
                .bind(now)
                .bind(id)
                .execute(&mut *tx)
                .await?;
                super::runs::add_event(&mut tx, id, &status_event(now, format!("error: {reason}"))).await?;
                (false, "done")
            };
            sqlx::query(
                "UPDATE run_attempts SET ended_at = $1, outcome = 'lease lost' WHERE run_id = $2 AND ended_at IS NULL",
            )
            .bind(now)
            .bind(id)
            .execute(&mut *tx)
            .await?;
            out.push(Expired { id, priority, backend, campaign_id, requeued, status });
        }
        tx.commit().await?;
        Ok(out)
    }

    /// A run's attempts by agents, oldest first.
    pub async fn attempts(&self, run: i64) -> StoreResult<Vec<AttemptRow>> {
        let rows: Vec<AttemptTuple> = sqlx::query_as(
            "SELECT attempt, agent_id, started_at, ended_at, outcome FROM run_attempts WHERE run_id = $1 ORDER BY id",
        )
        .bind(run)
        .fetch_all(&self.reader)
        .await?;
        Ok(rows
            .into_iter()
            .map(|(attempt, agent_id, started_at, ended_at, outcome)| AttemptRow {
                attempt,
                agent_id,
                started_at,
                ended_at,
                outcome,
            })
            .collect())
    }

    /// Runs still queued, for the coordinator's wake-ups (cheap: the status index).
    pub async fn queued_count(&self) -> StoreResult<i64> {
        Ok(sqlx::query_scalar("SELECT count(*) FROM runs WHERE status = 'queued'")
            .fetch_one(&self.reader)
            .await?)
    }

    /// Runs a trivial statement (the coordinator's check that the database answers).
    pub async fn ping(&self) -> StoreResult<()> {
        self.reader.execute("SELECT 1").await?;
        Ok(())
    }
}
