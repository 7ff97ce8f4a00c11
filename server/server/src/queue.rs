//! The run queue and the server's own workers (design decisions 5 and 7 (ARCHITECTURE.md)).
//!
//! The queue *is* the `runs` table: a run is stored `queued` before it is acknowledged, so a
//! restart never loses one. In memory the queue keeps a view of the queued ids in the order
//! they are taken (priority, high first, then submission) for `GET /api/v1/queue`, and the
//! runs its own workers fly.
//!
//! The server's own workers are an agent in this process (the embedded agent): they lease
//! runs with the store's claim that `hssv agent` uses (`sim_slots` simulated runs at once,
//! and the rig's one slot unless a rig agent flies it; the store refuses a second run on a
//! rig however it is flown) and store their ends with the agents' batched report: one way a
//! run is leased, flown, reported and stored. What the remote protocol adds is not needed in
//! the process: the embedded agent's leases never lapse (a restart recovers its runs), its
//! recordings are written in place, and its verdicts are the runner's own. A run flies on a
//! blocking thread (never on the async workers) beside a live hub for its viewers; the ends
//! that are ready are stored in one transaction, and each campaign of a batch checked once.
//!
//! At start-up, runs the last server left `running` are recovered from their files, queued
//! again while they have attempts left, or marked `interrupted`, keeping the partial
//! recording (`NAME.mcap.part`) they left.

use crate::clock::now_ms;
use crate::live::{Hub, StatusEvent};
use crate::store::{Claim, ClaimedRun, FinishedRun, RunStatus, Store, StoreResult, Submission, Submitted};
use campaign::{RunOptions, run_point};
use plan::Plan;
use serde::Serialize;
use sim::engine::StopFlag;
use std::cmp::Reverse;
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;
use tokio::sync::{Notify, mpsc};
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

/// A run the embedded agent holds: flying, then (its slot free) until its end is stored.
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

/// The embedded agent's name, in its `agents` row.
const EMBEDDED_NAME: &str = "server";

/// How long an embedded agent's lease is written for; it is never reaped (the store leaves
/// the embedded agent's runs to the server's start-up recovery), this only keeps the field
/// a time.
const EMBEDDED_LEASE_MS: i64 = 24 * 3600 * 1000;

/// Most ends stored in one report transaction.
const REPORT_MAX: usize = 500;

/// A run the embedded agent flew, waiting for its batch to be stored.
struct Ended {
    id: i64,
    campaign: Option<i64>,
    backend: String,
    started_ms: i64,
    run: FinishedRun,
}

struct Inner {
    /// Woken on every submission and requeue: claims of remote agents wait on it.
    work: Arc<Notify>,
    /// Wakes the embedded agent's claims (a submission, a requeue, a slot freed, a batch stored).
    wake: Notify,
    /// The server's own workers fly simulated runs (the embedded agent).
    embedded_sims: bool,
    /// Rig runs are left to a rig agent.
    remote_rig: bool,
    /// The embedded agent's id in the store.
    agent: i64,
    store: Store,
    hub: Arc<Hub>,
    data: PathBuf,
    sim_slots: usize,
    /// The server's `[rig]`, handed to every rig run.
    rig: Option<rig::RigConfig>,
    /// Predictions and models shared by runs with the same content (a seed sweep flies one).
    shared: Arc<campaign::Shared>,
    state: Mutex<State>,
    idle: Notify,
    ended: mpsc::UnboundedSender<Ended>,
}

/// The queue and the embedded agent; cheap to clone.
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

/// The coordinator's view of this queue: its claims' wake-up, what agents take and lose.
impl agents::Queue for Queue {
    fn work(&self) -> Arc<Notify> {
        Queue::work(self)
    }

    fn forget(&self, ids: &[i64]) {
        Queue::forget(self, ids);
    }

    fn requeue(&self, id: i64, priority: i64, backend: &str) {
        Queue::requeue(self, id, priority, backend);
    }

    fn is_shutting_down(&self) -> bool {
        Queue::is_shutting_down(self)
    }

    fn embedded_agent(&self) -> i64 {
        Queue::embedded_agent(self)
    }

    fn rig_gate<'a>(&'a self, plan: &'a Plan, run: i64) -> agents::Gate<'a> {
        Box::pin(async move {
            crate::promotion::rig_gate(&self.inner.store, plan, run)
                .await
                .map(|_| ())
                .map_err(agents::GateRefused)
        })
    }
}

impl Queue {
    /// See [`Inner::campaign_run_ended`]: for runs the embedded agent did not fly (agents, lost leases).
    pub async fn campaign_run_ended(&self, campaign: i64, run: i64) -> StoreResult<()> {
        self.inner.campaign_run_ended(campaign, run).await
    }

    /// The statistics of a campaign whose runs have all ended, with its campaign checks judged:
    /// stored now if its last run's end has not stored them yet (so nobody reads a finished
    /// campaign without its checks). None while runs are pending.
    pub async fn settled_campaign_stats(&self, campaign: i64) -> StoreResult<Option<String>> {
        if let Some(text) = self.inner.store.campaign_stats_json(campaign).await? {
            return Ok(Some(text));
        }
        if self.inner.store.campaign_pending(campaign).await? {
            return Ok(None);
        }
        let Some(run) = self.inner.store.campaign_first_run(campaign).await? else { return Ok(None) };
        self.inner.store_campaign_stats(campaign, run).await?;
        self.inner.store.campaign_stats_json(campaign).await
    }

    /// Recovers the stored queue and starts the embedded agent: a simulated run the last
    /// server left running is queued again while it has attempts left (`[agents]
    /// max_attempts`, as for a lapsed agent lease), else marked interrupted; a rig run is
    /// never retried; queued runs are taken up again. Must be called inside the Tokio runtime.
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
        let rig_name = rig.as_ref().and_then(|r| r.name.clone());
        let slots = if agents.embedded_sims { sim_slots.max(1) as i64 } else { 0 };
        let agent = store.embedded_agent(EMBEDDED_NAME, slots, rig_name.as_deref(), now).await?;
        let (ended_tx, ended_rx) = mpsc::unbounded_channel();
        let inner = Arc::new(Inner {
            work: Arc::default(),
            wake: Notify::new(),
            embedded_sims: agents.embedded_sims,
            remote_rig: agents.remote_rig,
            agent,
            store,
            hub,
            data,
            sim_slots: sim_slots.max(1),
            rig,
            shared: Arc::new(campaign::Shared::long_lived(SHARED_PREPARED)),
            state: Mutex::new(state),
            idle: Notify::new(),
            ended: ended_tx,
        });
        let q = Self { inner };
        // A campaign whose last runs ended with the server gets its statistics now.
        for id in ended {
            if let Some(c) = q.inner.store.run(id).await?.and_then(|r| r.campaign_id) {
                q.inner.campaign_run_ended(c, id).await?;
            }
        }
        tokio::spawn(q.inner.clone().reporter(ended_rx));
        tokio::spawn(q.inner.clone().claims());
        Ok(q)
    }

    /// The store's id of the embedded agent (the server's own workers).
    pub fn embedded_agent(&self) -> i64 {
        self.inner.agent
    }

    /// Stores a submission (all its runs queued) and wakes the claims.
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
        self.inner.wake.notify_one();
        self.inner.work.notify_waiters();
        Ok(done)
    }

    /// The wake-up of waiting agent claims (new work is queued).
    pub fn work(&self) -> Arc<Notify> {
        self.inner.work.clone()
    }

    /// Forgets runs an agent claimed (the store has them `running`).
    pub fn forget(&self, ids: &[i64]) {
        self.inner.forget(ids);
    }

    /// Takes a run whose agent lost its lease back into the queue, in its place.
    pub fn requeue(&self, id: i64, priority: i64, backend: &str) {
        {
            let mut st = self.inner.lock();
            let w = Waiting { id, priority, slot: Slot::of_backend(backend) };
            st.priority_of.insert(id, priority);
            st.queued.insert((Reverse(priority), id), w);
        }
        self.inner.wake.notify_one();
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
        // The store decides: a run stored as queued is cancelled even if this view has not
        // seen it yet (a claim never takes a run that is no longer queued).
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
        self.inner.wake.notify_one();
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

    /// Waits until no run is running or waiting to be stored, up to `within`; whether none is.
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

    fn forget(&self, ids: &[i64]) {
        let mut st = self.lock();
        for id in ids {
            if let Some(p) = st.priority_of.remove(id) {
                st.queued.remove(&(Reverse(p), *id));
            }
        }
    }

    /// What the embedded agent may claim now: simulated runs (its free slots, when one is
    /// queued) and whether the rig's slot is free with a rig run queued.
    fn room(&self) -> (usize, bool) {
        let st = self.lock();
        if st.shutting_down {
            return (0, false);
        }
        let queued = |slot| st.queued.values().any(|w| w.slot == slot);
        let sim = if self.embedded_sims && queued(Slot::Sim) {
            self.sim_slots.saturating_sub(st.sim_busy)
        } else {
            0
        };
        let rig = !self.remote_rig && st.rig_busy.is_none() && queued(Slot::Rig);
        (sim, rig)
    }

    /// The embedded agent's claim loop: whenever it has room and the queue has work of that
    /// kind, it leases as much as fits in one store claim and starts each run; otherwise it
    /// waits for a wake-up (a submission, a requeue, a slot freed, a batch stored), checking
    /// again each second for runs another process queued in the same database.
    async fn claims(self: Arc<Self>) {
        let rig_name = self.rig.as_ref().and_then(|r| r.name.clone()).unwrap_or_default();
        loop {
            let (sim, rig) = self.room();
            if sim == 0 && !rig {
                let _ = tokio::time::timeout(Duration::from_secs(1), self.wake.notified()).await;
                continue;
            }
            let now = now_ms();
            let claim = Claim {
                agent: self.agent,
                agent_name: EMBEDDED_NAME,
                sim: sim as i64,
                rig: rig.then_some(rig_name.as_str()),
                now,
                lease_until: now + EMBEDDED_LEASE_MS,
                running_event: Some("running"),
            };
            let runs = match self.store.claim(&claim).await {
                Ok(runs) => runs,
                Err(e) => {
                    tracing::error!("the server's workers could not claim runs: {e}");
                    Vec::new()
                }
            };
            if runs.is_empty() {
                // What the view holds is taken or not free in the store (a rig run elsewhere).
                let _ = tokio::time::timeout(Duration::from_secs(1), self.wake.notified()).await;
                continue;
            }
            let mut started = Vec::with_capacity(runs.len());
            {
                let mut st = self.lock();
                for r in &runs {
                    if let Some(p) = st.priority_of.remove(&r.id) {
                        st.queued.remove(&(Reverse(p), r.id));
                    }
                    let slot = Slot::of_backend(&r.backend);
                    match slot {
                        Slot::Sim => st.sim_busy += 1,
                        Slot::Rig => st.rig_busy = Some(r.id),
                    }
                    let stop: StopFlag = Arc::new(AtomicBool::new(false));
                    let active = Active { slot, stop: stop.clone(), cancel: false, started_ms: now };
                    st.running.insert(r.id, active);
                    started.push(stop);
                }
            }
            for (r, stop) in runs.into_iter().zip(started) {
                self.hub.publish_status(&StatusEvent {
                    run: r.id,
                    campaign: r.campaign_id,
                    status: RunStatus::Running.as_str(),
                    verdict: None,
                    at_ms: now,
                });
                tokio::spawn(self.clone().job(r, stop, now));
            }
        }
    }

    /// Flies one claimed run, frees its slot and hands its end to the reporter.
    async fn job(self: Arc<Self>, run: ClaimedRun, stop: StopFlag, started_ms: i64) {
        let span = tracing::info_span!("run", id = run.id);
        let (id, campaign, backend) = (run.id, run.campaign_id, run.backend.clone());
        let finished = self.clone().fly(run, stop).instrument(span).await;
        {
            let mut st = self.lock();
            if let Some(slot) = st.running.get(&id).map(|a| a.slot) {
                match slot {
                    Slot::Sim => st.sim_busy = st.sim_busy.saturating_sub(1),
                    Slot::Rig => st.rig_busy = None,
                }
            }
        }
        let _ = self.ended.send(Ended { id, campaign, backend, started_ms, run: finished });
        self.wake.notify_one();
    }

    /// Whether the run was cancelled, and whether the server is shutting down.
    fn was_cancelled(&self, id: i64) -> (bool, bool) {
        let st = self.lock();
        (st.running.get(&id).is_some_and(|a| a.cancel), st.shutting_down)
    }

    /// The preconditions of the session run `id` belongs to, if it states any.
    async fn preconditions_of(&self, id: i64) -> Result<Option<rig::conditions::Preconditions>, String> {
        let session = self.store.session_of_run(id).await.map_err(|e| format!("the run's session: {e}"))?;
        match session.and_then(|s| s.preconditions_json.map(|j| (s.id, j))) {
            None => Ok(None),
            Some((sid, json)) => serde_json::from_str(&json)
                .map(Some)
                .map_err(|e| format!("session {sid}'s stored preconditions cannot be read: {e}")),
        }
    }

    /// Flies `run` (its plan came with the claim) on a blocking thread, with a live hub for
    /// its viewers; how it ended, as stored.
    async fn fly(self: Arc<Self>, run: ClaimedRun, stop: StopFlag) -> FinishedRun {
        let id = run.id;
        tracing::info!(scenario = %run.scenario_name, backend = %run.backend, "running");
        let out_dir = self.data.join(crate::recovery::run_dir(id));
        let prepared = Plan::from_json(&run.plan_json)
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
        // A rig run of a session waits for the session's preconditions (docs/model.md §14).
        let prepared = match prepared {
            Ok(plan) if plan.config.backend == plan::Backend::Rig => {
                self.preconditions_of(id).await.map(|pre| (plan, pre))
            }
            other => other.map(|plan| (plan, None)),
        };
        let outcome = match prepared {
            Err(message) => Err(message),
            Ok((plan, preconditions)) => {
                let opts = RunOptions {
                    out_dir: Some(out_dir),
                    csv_dir: None,
                    scenario: run.scenario_name.clone(),
                    scenario_hash: run.scenario_hash.clone(),
                    threads: 1,
                    stop: Some(stop.clone()),
                    // The loop keeps wall-clock time itself and reports jitter and overruns.
                    realtime: run.realtime,
                    rig: self.rig.clone(),
                    shared: Some(self.shared.clone()),
                    preconditions,
                    notes: Some(self.hub.note_inbox(id)),
                    evidence: false,
                };
                let expected = (plan.duration() * plan.config.record_rate_hz).ceil().max(0.0) as usize + 2;
                let gate_events = std::mem::take(&mut events);
                let loop_watch = crate::live::LoopWatch {
                    limits: crate::live::loop_limits(self.rig.as_ref(), &plan),
                    events: plan.config.backend == plan::Backend::Rig,
                };
                let (sink, forwarder) =
                    self.hub.start_run(id, run.realtime, expected, stop.clone(), loop_watch);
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
        f
    }

    /// The embedded agent's reports: the ends that are ready (up to [`REPORT_MAX`]) stored in
    /// one transaction, as an agent's batch is; each campaign of the batch checked once, then
    /// the status events and the live hubs closed.
    async fn reporter(self: Arc<Self>, mut rx: mpsc::UnboundedReceiver<Ended>) {
        let mut batch = Vec::new();
        while let Some(e) = rx.recv().await {
            batch.push(e);
            while batch.len() < REPORT_MAX {
                match rx.try_recv() {
                    Ok(e) => batch.push(e),
                    Err(_) => break,
                }
            }
            let ids: Vec<i64> = batch.iter().map(|e| e.id).collect();
            if let Err(e) = self.store_batch(std::mem::take(&mut batch)).await {
                tracing::error!(runs = ids.len(), "the runs could not be stored: {e}");
            }
            {
                let mut st = self.lock();
                for id in &ids {
                    st.running.remove(id);
                }
            }
            self.idle.notify_waiters();
            self.wake.notify_one();
        }
    }

    async fn store_batch(&self, batch: Vec<Ended>) -> StoreResult<()> {
        let (meta, rows): (Vec<_>, Vec<_>) =
            batch.into_iter().map(|e| ((e.campaign, e.backend, e.started_ms), (e.id, e.run))).unzip();
        let taken = self.store.finish_held(self.agent, &rows).await?;
        // The campaigns' statistics before the status events, so a client that sees its last
        // run end reads the campaign's verdict with its campaign checks judged.
        let mut campaigns: HashMap<i64, i64> = HashMap::new();
        for (((campaign, _, _), (id, _)), ok) in meta.iter().zip(&rows).zip(&taken) {
            if let (true, Some(c)) = (*ok, campaign) {
                campaigns.insert(*c, *id);
            }
        }
        for (campaign, run) in campaigns {
            self.campaign_run_ended(campaign, run).await?;
        }
        for (((campaign, backend, started_ms), (id, f)), ok) in meta.iter().zip(&rows).zip(taken) {
            if !ok {
                tracing::error!(
                    run = id,
                    "the run's end was not stored: the server's workers no longer hold it"
                );
                continue;
            }
            let overruns = f.metrics.iter().find(|(k, _)| k == "loop_overruns").map(|(_, v)| *v);
            crate::metrics::run_finished(backend, (f.finished_at - started_ms) as f64 / 1e3, overruns);
            tracing::info_span!("run", id).in_scope(|| {
                tracing::info!(
                    status = f.status.as_str(),
                    verdict = f.verdict.as_deref().unwrap_or("none"),
                    ms = f.finished_at - started_ms,
                    "finished"
                );
            });
            self.hub.publish_status(&StatusEvent {
                run: *id,
                campaign: *campaign,
                status: f.status.as_str(),
                verdict: f.verdict.clone(),
                at_ms: f.finished_at,
            });
            self.hub.close_run(*id);
        }
        Ok(())
    }

    /// After a run of `campaign` ended, however it was flown (here, by an agent, or lost
    /// with its lease): once none is left queued or running, its statistics and campaign
    /// checks are computed and stored.
    pub async fn campaign_run_ended(&self, campaign: i64, run: i64) -> StoreResult<()> {
        agents::ends::campaign_run_ended(&self.store, campaign, run).await
    }

    /// Stores a campaign's statistics now (its last run, `run`, has ended).
    async fn store_campaign_stats(&self, campaign: i64, run: i64) -> StoreResult<()> {
        agents::ends::store_campaign_stats(&self.store, campaign, run).await
    }
}

/// How a run's end is stored (the same for agents): the coordinator's crate holds it.
pub use agents::ends::{bound_from, check_limit, check_row, finished};
