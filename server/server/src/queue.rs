//! The persistent run queue and its scheduler (design decision 5 (ARCHITECTURE.md)).
//!
//! The queue *is* the `runs` table: a run is stored `queued` before it is acknowledged,
//! so a restart never loses one. In memory the scheduler keeps the queued ids ordered by
//! priority (high first), then submission (FIFO), and two kinds of slot: `sim_slots`
//! simulated runs at once (`sim` and `nonlinear` backends) and one rig slot (`rig`: the
//! tunnel is one exclusive resource). A run that cannot start because its kind of slot
//! is busy does not hold back the runs of the other kind behind it.
//!
//! A run executes on a blocking thread (never on the async workers); its result is stored
//! in one transaction. At start-up, runs left `running` by a server that died are marked
//! `interrupted`, keeping the partial recording (`NAME.mcap.part`) they left.

use crate::clock::now_ms;
use crate::live::{Hub, StatusEvent};
use crate::store::{
    ArtifactRow, CheckRow, EventRow, FinishedRun, RunStatus, Store, StoreResult, Submission, Submitted,
    status_event,
};
use campaign::{RunOptions, RunResult, run_point};
use plan::Plan;
use serde::Serialize;
use sim::engine::StopFlag;
use sim::verdict::Verdict;
use std::cmp::Reverse;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;
use tracing::Instrument;

/// How a run uses the machine: the exclusive rig, or a core for simulation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Slot {
    Sim,
    Rig,
}

impl Slot {
    /// The slot a backend needs (`rig` is the rig; everything else simulates).
    pub fn of_backend(backend: &str) -> Self {
        if backend == "rig" { Self::Rig } else { Self::Sim }
    }
}

#[derive(Clone, Debug)]
struct Waiting {
    id: i64,
    priority: i64,
    slot: Slot,
}

struct Active {
    slot: Slot,
    stop: StopFlag,
    cancel: bool,
    started_ms: i64,
}

#[derive(Default)]
struct State {
    /// (−priority, id) → run: iteration order is the order runs are taken.
    queued: BTreeMap<(Reverse<i64>, i64), Waiting>,
    priority_of: HashMap<i64, i64>,
    running: HashMap<i64, Active>,
    sim_busy: usize,
    rig_busy: Option<i64>,
    shutting_down: bool,
}

/// Prepared runs (trim, model, prediction; a few MB each) the queue keeps for later runs.
const SHARED_PREPARED: usize = 16;

struct Inner {
    /// Woken on every submission and requeue: claims of remote agents wait on it.
    work: Arc<tokio::sync::Notify>,
    /// The server's own workers fly simulated runs (the embedded agent).
    embedded_sims: bool,
    /// Rig runs are left to a rig agent.
    remote_rig: bool,
    store: Store,
    hub: Arc<Hub>,
    data: PathBuf,
    sim_slots: usize,
    /// The server's `[rig]`, handed to every rig run.
    rig: Option<rig::RigConfig>,
    /// Predictions and models shared by runs with the same content (a seed sweep flies one).
    shared: Arc<campaign::Shared>,
    state: Mutex<State>,
    idle: tokio::sync::Notify,
}

/// The queue and scheduler; cheap to clone.
#[derive(Clone)]
pub struct Queue {
    inner: Arc<Inner>,
}

/// What a cancel did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cancelled {
    /// It was queued and is now cancelled.
    Queued,
    /// It is running and has been told to stop; it ends `cancelled` with verdict `aborted`.
    Stopping,
    /// It is not queued or running (finished, or unknown to the queue).
    NotActive,
}

/// A run in the queue's snapshot.
#[derive(Clone, Debug, Serialize)]
pub struct QueuedRun {
    pub id: i64,
    pub priority: i64,
    pub slot: Slot,
    /// 0 is the next to start (of its kind of slot).
    pub position: usize,
}

/// A running run in the queue's snapshot.
#[derive(Clone, Debug, Serialize)]
pub struct RunningRun {
    pub id: i64,
    pub slot: Slot,
    pub started_ms: i64,
    pub stopping: bool,
}

/// The queue as it stands.
#[derive(Clone, Debug, Serialize)]
pub struct Snapshot {
    pub queued: Vec<QueuedRun>,
    pub running: Vec<RunningRun>,
    pub sim_slots: usize,
    pub sim_busy: usize,
    pub rig_busy: Option<i64>,
}

/// The abort reason of a rig run found `running` by the next start of the server.
pub const RIG_STOPPED: &str =
    "hssv stopped; rig neutralised by its own watchdog (time unknown; docs/rig-protocol.md §2)";

impl Queue {
    /// See [`Inner::campaign_run_ended`]: for runs the queue did not fly (agents, lost leases).
    pub async fn campaign_run_ended(&self, campaign: i64, run: i64) -> StoreResult<()> {
        self.inner.campaign_run_ended(campaign, run).await
    }

    /// Recovers the stored queue and starts scheduling: a simulated run the last server left
    /// running is queued again while it has attempts left (`[agents] max_attempts`, as for
    /// a lapsed agent lease), else marked interrupted; a rig run is never retried; queued
    /// runs are taken up again. Must be called inside the Tokio runtime.
    pub async fn start(
        store: Store,
        hub: Arc<Hub>,
        data: PathBuf,
        sim_slots: usize,
        rig: Option<rig::RigConfig>,
        agents: &crate::config::AgentsConfig,
    ) -> StoreResult<Self> {
        let now = now_ms();
        let mut ended = Vec::new();
        for (id, backend) in store.running_backends().await? {
            ended.push(id);
            if backend == "rig" {
                // Nothing commanded neutral: only the flight computer's own watchdog did.
                let artifact = crate::recovery::find_recording(&data, id);
                store.mark_rig_stopped(id, now, RIG_STOPPED, artifact.as_ref()).await?;
                continue;
            }
            let dir = data.clone();
            let recovery = tokio::task::spawn_blocking(move || crate::recovery::recover(&dir, id))
                .await
                .unwrap_or(crate::recovery::Recovery::Interrupted { artifact: None, stopped_at: None });
            match recovery {
                crate::recovery::Recovery::Results(f) => store.finish_run(id, &f).await?,
                crate::recovery::Recovery::Interrupted { artifact, stopped_at } => {
                    // One rule with a lapsed agent lease: attempts left, it runs again.
                    let at = stopped_at.unwrap_or(now);
                    let why = "the server stopped while it was running";
                    match store.requeue_interrupted(id, at, why, agents.max_attempts).await? {
                        Some((attempt, true)) => {
                            let (data, n) = (data.clone(), attempt);
                            let kept = tokio::task::spawn_blocking(move || {
                                crate::recovery::keep_attempt(&data, id, n)
                            })
                            .await;
                            if let Ok(Err(e)) = kept {
                                tracing::warn!(run = id, "keeping attempt {attempt}'s files: {e}");
                            }
                        }
                        Some((attempt, false)) => {
                            let m =
                                format!("{why} (attempt {attempt} of {}: not retried)", agents.max_attempts);
                            store.mark_interrupted(id, at, &m, artifact.as_ref()).await?
                        }
                        None => {}
                    }
                }
            }
        }
        let mut state = State::default();
        for r in store.queued_runs().await? {
            let w = Waiting { id: r.id, priority: r.priority, slot: Slot::of_backend(&r.backend) };
            state.priority_of.insert(r.id, r.priority);
            state.queued.insert((Reverse(r.priority), r.id), w);
        }
        let inner = Arc::new(Inner {
            work: Arc::default(),
            embedded_sims: agents.embedded_sims,
            remote_rig: agents.remote_rig,
            store,
            hub,
            data,
            sim_slots: sim_slots.max(1),
            rig,
            shared: Arc::new(campaign::Shared::long_lived(SHARED_PREPARED)),
            state: Mutex::new(state),
            idle: tokio::sync::Notify::new(),
        });
        let q = Self { inner };
        // A campaign whose last runs ended with the server gets its statistics now.
        for id in ended {
            if let Some(c) = q.inner.store.run(id).await?.and_then(|r| r.campaign_id) {
                q.inner.campaign_run_ended(c, id).await?;
            }
        }
        q.inner.schedule();
        Ok(q)
    }

    /// Stores a submission (all its runs queued) and schedules it.
    pub async fn submit(&self, s: &Submission) -> StoreResult<Submitted> {
        let done = self.inner.store.submit(s).await?;
        {
            let mut st = self.inner.lock();
            for (id, r) in done.run_ids.iter().zip(&s.runs) {
                let w = Waiting { id: *id, priority: r.priority, slot: Slot::of_backend(&r.backend) };
                st.priority_of.insert(*id, r.priority);
                st.queued.insert((Reverse(r.priority), *id), w);
            }
        }
        for id in &done.run_ids {
            self.inner.hub.publish_status(&StatusEvent {
                run: *id,
                campaign: done.campaign_id,
                status: RunStatus::Queued.as_str(),
                verdict: None,
                at_ms: s.now,
            });
        }
        self.inner.schedule();
        self.inner.work.notify_waiters();
        Ok(done)
    }

    /// The wake-up of waiting agent claims (new work is queued).
    pub fn work(&self) -> Arc<tokio::sync::Notify> {
        self.inner.work.clone()
    }

    /// Forgets runs an agent claimed (the store has them `running`).
    pub fn forget(&self, ids: &[i64]) {
        let mut st = self.inner.lock();
        for id in ids {
            if let Some(p) = st.priority_of.remove(id) {
                st.queued.remove(&(Reverse(p), *id));
            }
        }
    }

    /// Takes a run whose agent lost its lease back into the queue, in its place.
    pub fn requeue(&self, id: i64, priority: i64, backend: &str) {
        {
            let mut st = self.inner.lock();
            let w = Waiting { id, priority, slot: Slot::of_backend(backend) };
            st.priority_of.insert(id, priority);
            st.queued.insert((Reverse(priority), id), w);
        }
        self.inner.schedule();
        self.inner.work.notify_waiters();
    }

    /// Cancels a queued run, or tells a running one to stop.
    pub async fn cancel(&self, id: i64, campaign: Option<i64>) -> StoreResult<Cancelled> {
        {
            let mut st = self.inner.lock();
            if let Some(a) = st.running.get_mut(&id) {
                a.cancel = true;
                a.stop.store(true, Ordering::Relaxed);
                return Ok(Cancelled::Stopping);
            }
            if let Some(p) = st.priority_of.remove(&id) {
                st.queued.remove(&(Reverse(p), id));
            }
        }
        // The store decides: a run stored as queued is cancelled even if the scheduler has
        // not seen it yet (a job never starts a run that is no longer queued).
        let now = now_ms();
        if !self.inner.store.cancel_queued(id, now).await? {
            return Ok(Cancelled::NotActive);
        }
        if let Some(c) = campaign {
            self.inner.campaign_run_ended(c, id).await?;
        }
        self.inner.hub.publish_status(&StatusEvent {
            run: id,
            campaign,
            status: RunStatus::Cancelled.as_str(),
            verdict: None,
            at_ms: now,
        });
        self.inner.hub.close_run(id);
        Ok(Cancelled::Queued)
    }

    /// The queue as it stands: queued runs in the order they will start, and running ones.
    pub fn snapshot(&self) -> Snapshot {
        let st = self.inner.lock();
        let (mut sim_pos, mut rig_pos) = (0, 0);
        let queued = st
            .queued
            .values()
            .map(|w| {
                let pos = if w.slot == Slot::Rig { &mut rig_pos } else { &mut sim_pos };
                *pos += 1;
                QueuedRun { id: w.id, priority: w.priority, slot: w.slot, position: *pos - 1 }
            })
            .collect();
        let mut running: Vec<RunningRun> = st
            .running
            .iter()
            .map(|(id, a)| RunningRun { id: *id, slot: a.slot, started_ms: a.started_ms, stopping: a.cancel })
            .collect();
        running.sort_by_key(|r| r.id);
        Snapshot {
            queued,
            running,
            sim_slots: self.inner.sim_slots,
            sim_busy: st.sim_busy,
            rig_busy: st.rig_busy,
        }
    }

    /// Whether a stop has begun (new submissions are refused then).
    pub fn is_shutting_down(&self) -> bool {
        self.inner.lock().shutting_down
    }

    /// Stops taking runs; stops rig runs at once (through their stop flag: the rig's safety
    /// brings the tunnel to rest); lets simulated runs finish for up to `grace`, then stops
    /// them too (they end `interrupted`); then waits up to `store_within` for them to store
    /// what they have. Queued runs stay queued for the next start.
    pub async fn shut_down(&self, grace: Duration, store_within: Duration) {
        {
            let mut st = self.inner.lock();
            st.shutting_down = true;
            for a in st.running.values().filter(|a| a.slot == Slot::Rig) {
                a.stop.store(true, Ordering::Relaxed);
            }
        }
        if self.wait_idle(grace).await {
            return;
        }
        {
            let st = self.inner.lock();
            for (id, a) in &st.running {
                tracing::warn!(run = id, "still running after the grace period: stopping it");
                a.stop.store(true, Ordering::Relaxed);
            }
        }
        if !self.wait_idle(store_within).await {
            tracing::error!(
                "runs did not store their results in time; the next start marks them interrupted"
            );
        }
    }

    /// Waits until no run is running, up to `within`; whether none is.
    async fn wait_idle(&self, within: Duration) -> bool {
        let deadline = tokio::time::Instant::now() + within;
        loop {
            let idle = self.inner.idle.notified();
            if self.inner.lock().running.is_empty() {
                return true;
            }
            if tokio::time::timeout_at(deadline, idle).await.is_err() {
                return self.inner.lock().running.is_empty();
            }
        }
    }
}

impl Inner {
    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Starts every queued run whose kind of slot is free, in queue order.
    fn schedule(self: &Arc<Self>) {
        let mut st = self.lock();
        if st.shutting_down {
            return;
        }
        let sim_slots = if self.embedded_sims { self.sim_slots } else { 0 };
        let mut take = pick(&st, sim_slots);
        if self.remote_rig {
            take.retain(|k| st.queued.get(k).is_some_and(|w| w.slot == Slot::Sim));
        }
        for key in take {
            let Some(w) = st.queued.remove(&key) else { continue };
            st.priority_of.remove(&w.id);
            let stop: StopFlag = Arc::new(AtomicBool::new(false));
            match w.slot {
                Slot::Sim => st.sim_busy += 1,
                Slot::Rig => st.rig_busy = Some(w.id),
            }
            st.running.insert(
                w.id,
                Active { slot: w.slot, stop: stop.clone(), cancel: false, started_ms: now_ms() },
            );
            tokio::spawn(self.clone().job(w.id, stop));
        }
    }

    /// Frees a finished run's slot and starts what can start.
    fn release(self: &Arc<Self>, id: i64) {
        {
            let mut st = self.lock();
            match st.running.remove(&id).map(|a| a.slot) {
                Some(Slot::Sim) => st.sim_busy = st.sim_busy.saturating_sub(1),
                Some(Slot::Rig) => st.rig_busy = None,
                None => {}
            }
        }
        self.idle.notify_waiters();
        self.schedule();
    }

    /// Whether the run was cancelled, and whether the server is shutting down.
    fn was_cancelled(&self, id: i64) -> (bool, bool) {
        let st = self.lock();
        (st.running.get(&id).is_some_and(|a| a.cancel), st.shutting_down)
    }

    async fn job(self: Arc<Self>, id: i64, stop: StopFlag) {
        let span = tracing::info_span!("run", id);
        if let Err(e) = self.clone().execute(id, stop).instrument(span.clone()).await {
            span.in_scope(|| tracing::error!("the run could not be stored: {e}"));
        }
        self.release(id);
    }

    async fn execute(self: Arc<Self>, id: i64, stop: StopFlag) -> StoreResult<()> {
        let started = now_ms();
        if !self.store.mark_running(id, started).await? {
            return Ok(());
        }
        let Some(row) = self.store.run(id).await? else { return Ok(()) };
        let publish = |status: RunStatus, verdict: Option<String>, at_ms: i64| {
            self.hub.publish_status(&StatusEvent {
                run: id,
                campaign: row.campaign_id,
                status: status.as_str(),
                verdict,
                at_ms,
            });
        };
        publish(RunStatus::Running, None, started);
        tracing::info!(scenario = %row.scenario_name, backend = %row.backend, "running");

        let plan_json = self.store.run_plan(id).await?.unwrap_or_default();
        let out_dir = self.data.join(crate::recovery::run_dir(id));
        let prepared = Plan::from_json(&plan_json)
            .map_err(|e| format!("the stored plan cannot be read: {e}"))
            .and_then(|p| {
                std::fs::create_dir_all(&out_dir)
                    .map(|()| p)
                    .map_err(|e| format!("{}: {e}", out_dir.display()))
            });
        let mut events = Vec::new();
        // The rig's gate checks the controller's approval again: it may have changed in the queue.
        let prepared = match prepared {
            Ok(plan) if plan.config.backend == plan::Backend::Rig => {
                match crate::promotion::rig_gate(&self.store, &plan, id).await {
                    Ok(None) => Ok(plan),
                    Ok(Some(warning)) => {
                        tracing::warn!("{warning}");
                        events.push((f64::NAN, sim::engine::Level::Warning, warning));
                        Ok(plan)
                    }
                    Err(refused) => Err(refused),
                }
            }
            other => other,
        };
        let outcome = match prepared {
            Err(message) => Err(message),
            Ok(plan) => {
                let opts = RunOptions {
                    out_dir: Some(out_dir),
                    csv_dir: None,
                    scenario: row.scenario_name.clone(),
                    scenario_hash: row.scenario_hash.clone(),
                    threads: 1,
                    stop: Some(stop.clone()),
                    // The loop keeps wall-clock time itself and reports jitter and overruns.
                    realtime: row.realtime,
                    rig: self.rig.clone(),
                    shared: Some(self.shared.clone()),
                };
                let expected = (plan.duration() * plan.config.record_rate_hz).ceil().max(0.0) as usize + 2;
                let gate_events = std::mem::take(&mut events);
                let (sink, forwarder) = self.hub.start_run(id, row.realtime, expected, stop.clone());
                let span = tracing::Span::current();
                let ran = tokio::task::spawn_blocking(move || {
                    // The run's thread logs in the run's span too.
                    let _in_run = span.enter();
                    tracing::info!(duration_s = plan.duration(), "loop starting on its thread");
                    let mut sink = sink;
                    let r = run_point(&plan, &opts, &mut sink);
                    tracing::info!(verdict = r.verdict.name(), "loop ended");
                    let mut events = sink.events;
                    events.splice(0..0, gate_events);
                    if sink.dropped > 0 {
                        crate::metrics::LOOP_DROPPED_FRAMES.fetch_add(sink.dropped, Ordering::Relaxed);
                        tracing::warn!(dropped = sink.dropped, "live telemetry samples dropped");
                        let m = format!(
                            "{} telemetry samples dropped for live viewers (channel full)",
                            sink.dropped
                        );
                        events.push((f64::NAN, sim::engine::Level::Warning, m));
                    }
                    (r, events)
                })
                .await;
                // A real-time run is over when its last frame has been published.
                let _ = forwarder.await;
                match ran {
                    Ok((r, ev)) => {
                        events = ev;
                        Ok(r)
                    }
                    Err(e) => Err(format!("the run failed unexpectedly (this is a bug): {e}")),
                }
            }
        };
        let finished_at = now_ms();
        let (cancelled, shutting_down) = self.was_cancelled(id);
        let mut f = finished(outcome, &events, finished_at, cancelled, shutting_down, &self.data);
        if f.artifact.is_none() {
            f.artifact = crate::recovery::find_recording(&self.data, id);
        }
        self.store.finish_run(id, &f).await?;
        let overruns = f.metrics.iter().find(|(k, _)| k == "loop_overruns").map(|(_, v)| *v);
        crate::metrics::run_finished(&row.backend, (finished_at - started) as f64 / 1e3, overruns);
        tracing::info!(
            status = f.status.as_str(),
            verdict = f.verdict.as_deref().unwrap_or("none"),
            ms = finished_at - started,
            "finished"
        );
        // The campaign's statistics before the status event, so a client that sees its last
        // run end reads the campaign's verdict with its campaign checks judged.
        if let Some(campaign) = row.campaign_id {
            self.campaign_run_ended(campaign, id).await?;
        }
        publish(f.status, f.verdict.clone(), finished_at);
        self.hub.close_run(id);
        Ok(())
    }

    /// After a run of `campaign` ended, however it was flown (here, by an agent, or lost
    /// with its lease): once none is left queued or running, its statistics and campaign
    /// checks are computed and stored.
    pub async fn campaign_run_ended(&self, campaign: i64, run: i64) -> StoreResult<()> {
        if self.store.campaign_pending(campaign).await? {
            return Ok(());
        }
        self.store_campaign_stats(campaign, run).await
    }

    /// Computes and stores the statistics of a campaign whose last run (`run`) has ended,
    /// with the script's campaign checks judged on them (every run's plan holds them).
    async fn store_campaign_stats(&self, campaign: i64, run: i64) -> StoreResult<()> {
        let (runs, _) = self.store.campaign_observed(campaign).await?;
        let mut stats = campaign::stats::stats_of(&runs);
        let plan = self.store.run_plan(run).await?.and_then(|j| Plan::from_json(&j).ok());
        campaign::judge::add_judged(&mut stats, &plan.map(|p| p.campaign).unwrap_or_default());
        let text = serde_json::to_string(&stats).unwrap_or_else(|_| "null".into());
        self.store.set_campaign_stats(campaign, &text).await?;
        tracing::info!(
            campaign,
            runs = stats.runs,
            passed = stats.passed.passed,
            "campaign statistics stored"
        );
        Ok(())
    }
}

/// The queued runs to start now, in queue order: each takes a free slot of its kind (one
/// rig slot, `sim_slots` simulation slots); a run whose kind is busy is passed over, so a
/// waiting rig run never holds back simulations behind it, nor the other way round.
fn pick(st: &State, sim_slots: usize) -> Vec<(Reverse<i64>, i64)> {
    let mut sim_free = sim_slots.saturating_sub(st.sim_busy);
    let mut rig_free = st.rig_busy.is_none();
    let mut take = Vec::new();
    for (key, w) in &st.queued {
        if sim_free == 0 && !rig_free {
            break;
        }
        match w.slot {
            Slot::Sim if sim_free > 0 => sim_free -= 1,
            Slot::Rig if rig_free => rig_free = false,
            _ => continue,
        }
        take.push(*key);
    }
    take
}

/// How a run ended, as stored: status from how it stopped, the result's verdict, metrics,
/// checks and artifact, the loop's markers and a final status event.
pub fn finished(
    outcome: Result<RunResult, String>,
    loop_events: &[(f64, sim::engine::Level, String)],
    at: i64,
    cancelled: bool,
    shutting_down: bool,
    data: &Path,
) -> FinishedRun {
    let mut events: Vec<EventRow> = loop_events
        .iter()
        .map(|(t, level, m)| EventRow {
            at,
            t_s: t.is_finite().then_some(*t),
            kind: if t.is_finite() { "loop" } else { "live" }.into(),
            message: m.clone(),
            level: level.name().into(),
        })
        .collect();
    let r = match outcome {
        Ok(r) => r,
        Err(message) => {
            events.push(status_event(at, format!("error: {message}")));
            return FinishedRun {
                status: if shutting_down { RunStatus::Interrupted } else { RunStatus::Done },
                verdict: Some(Verdict::Error.name().into()),
                error: Some(message),
                vehicle: None,
                controller: None,
                controller_hash: None,
                seed: None,
                steps_json: None,
                metrics: Vec::new(),
                checks: Vec::new(),
                events,
                artifact: None,
                finished_at: at,
            };
        }
    };
    let (status, verdict, error) = if let Some(reason) = &r.abort_reason {
        // A rig run stopped by a trip, the operator (cancel) or the server's shutdown: the
        // surfaces went to neutral either way; the run is `aborted` with its reason.
        let reason = match reason.strip_prefix("operator abort") {
            Some(rest) if shutting_down && !cancelled => format!("the server shut down: stopped{rest}"),
            _ => reason.clone(),
        };
        (RunStatus::Aborted, Verdict::Aborted, Some(reason))
    } else if cancelled {
        let note = r.error.clone().unwrap_or_else(|| "cancelled during the real-time replay".into());
        (RunStatus::Cancelled, Verdict::Aborted, Some(format!("cancelled: {note}")))
    } else if shutting_down && r.verdict == Verdict::Aborted {
        (
            RunStatus::Interrupted,
            r.verdict,
            Some(format!("the server shut down: {}", r.error.clone().unwrap_or_default())),
        )
    } else {
        (RunStatus::Done, r.verdict, r.error.clone())
    };
    events.push(status_event(at, format!("{}: verdict {}", status.as_str(), verdict.name())));
    let artifact = r.artifact.as_ref().map(|p| {
        let rel = p.strip_prefix(data).map_or(p.clone(), Path::to_path_buf);
        ArtifactRow {
            kind: "mcap".into(),
            path: rel.to_string_lossy().into_owned(),
            bytes: std::fs::metadata(p).map_or(0, |m| m.len() as i64),
            // Complete: the file is finished and the run flew to its end (not stopped or tripped).
            complete: !p.to_string_lossy().ends_with(".part")
                && r.error.is_none()
                && r.abort_reason.is_none(),
            created_at: at,
        }
    });
    FinishedRun {
        status,
        verdict: Some(verdict.name().into()),
        error,
        vehicle: Some(r.vehicle.clone()),
        controller: Some(r.controller.clone()),
        controller_hash: (!r.controller_hash.is_empty()).then(|| r.controller_hash.clone()),
        seed: i64::try_from(r.seed).ok(),
        steps_json: serde_json::to_string(&r.steps).ok(),
        metrics: r.metrics.iter().map(|(k, v)| (k.clone(), *v)).collect(),
        checks: r.checks.iter().map(check_row).collect(),
        events,
        artifact,
        finished_at: at,
    }
}

/// A run's check as stored, its evidence (bound, margin, step) as fields.
pub fn check_row(c: &sim::verdict::Check) -> CheckRow {
    CheckRow {
        name: c.name.clone(),
        kind: c.kind.clone(),
        verdict: c.verdict.name().into(),
        measured: c.measured,
        bound: c.bound.clone(),
        first_failure_s: c.first_failure_s,
        at: c.at.as_ref().map(plan::Loc::short),
        message: c.message.clone(),
        limit: c.limit.as_ref().map(check_limit),
        margin: c.margin,
        step: c.step.and_then(|s| Some(api::CheckStep { index: u32::try_from(s.index).ok()?, t_s: s.t_s })),
    }
}

/// A plan's bound as the API's numbers.
pub fn check_limit(l: &plan::Limit) -> api::CheckLimit {
    api::CheckLimit {
        op: l.op.clone(),
        value: l.value,
        unit: l.unit.clone(),
        tolerance: l.tolerance,
        tolerance_unit: l.tolerance_unit.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(queued: &[(i64, i64, Slot)], sim_busy: usize, rig_busy: Option<i64>) -> State {
        let mut st = State { sim_busy, rig_busy, ..State::default() };
        for &(id, priority, slot) in queued {
            st.queued.insert((Reverse(priority), id), Waiting { id, priority, slot });
        }
        st
    }

    fn ids(keys: Vec<(Reverse<i64>, i64)>) -> Vec<i64> {
        keys.into_iter().map(|k| k.1).collect()
    }

    #[test]
    fn runs_start_by_priority_then_fifo_up_to_the_free_slots() {
        let st =
            state(&[(1, 0, Slot::Sim), (2, 0, Slot::Sim), (3, 5, Slot::Sim), (4, 0, Slot::Sim)], 0, None);
        assert_eq!(ids(pick(&st, 2)), [3, 1]);
        let st = state(&[(1, 0, Slot::Sim), (2, 0, Slot::Sim)], 2, None);
        assert!(pick(&st, 2).is_empty(), "no free simulation slot");
    }

    #[test]
    fn the_rig_runs_one_at_a_time_and_never_blocks_simulation() {
        let st = state(&[(1, 0, Slot::Rig), (2, 0, Slot::Rig), (3, 0, Slot::Sim)], 0, None);
        assert_eq!(ids(pick(&st, 4)), [1, 3], "one rig run; the second waits");
        let st = state(&[(2, 0, Slot::Rig), (3, 0, Slot::Sim)], 0, Some(1));
        assert_eq!(ids(pick(&st, 1)), [3], "a busy rig passes over its queue");
        let st = state(&[(2, 0, Slot::Sim), (3, 0, Slot::Rig)], 1, None);
        assert_eq!(ids(pick(&st, 1)), [3], "busy simulation slots pass over to the rig");
    }
}
