//! The coordinator of remote agents (design decision 7). The queue stays the `runs` table:
//! an agent claims runs with a lease in one transaction (the store), renews its leases with
//! heartbeats, uploads each recording in checksummed chunks and reports the ends in
//! batches. Leases that lapse are reaped here: simulated runs go back to the queue (each
//! attempt recorded), rig runs end `aborted`. An operator abort of a run an agent holds is
//! handed to that agent's control long-poll at once.
//!
//! What lives in memory is only what is in flight: the wake-up of waiting claims, and per
//! agent the aborts not yet collected. Everything else is in the store, so a server restart
//! loses nothing: agents renew their leases and report again when it is back.

use crate::config::AgentsConfig;
use crate::judge;
use crate::queue::Queue;
use crate::recovery::{find_recording, run_dir};
use api::agents as protocol;
use live::time::now_ms;
use live::{Hub, StatusEvent};
use protocol::{CheckReport, ClaimResponse, ClaimedRun, Refused, ReportResponse, RunReport, UploadState};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::io::{Read, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;
use store::{ArtifactRow, Claim, EventRow, FinishedRun, RunStatus, Store, StoreResult, status_event};
use tokio::sync::Notify;

/// Largest batch one claim may take.
pub const CLAIM_MAX: u32 = 1000;
/// Largest recording chunk, bytes.
pub const CHUNK_MAX: usize = 8 << 20;

/// Aborts waiting for one agent's control long-poll.
#[derive(Default)]
struct Control {
    aborts: Vec<i64>,
    notify: Arc<Notify>,
}

/// The coordinator; one per server.
pub struct Coordinator {
    store: Store,
    hub: Arc<Hub>,
    queue: Arc<dyn Queue>,
    data: PathBuf,
    pub cfg: AgentsConfig,
    /// The server's own `[rig]` (an agent's rig must agree with it).
    pub rig: Option<rig::RigConfig>,
    control: Mutex<HashMap<i64, Control>>,
    /// Long polls waiting now, for `/metrics`.
    polls: PollGauges,
}

/// Long polls waiting now: claims with nothing to hand out, and control polls.
#[derive(Debug, Default)]
struct PollGauges {
    claims: AtomicU64,
    controls: AtomicU64,
}

/// A reading of the long polls waiting now (`hssv_agent_claims_waiting`,
/// `hssv_agent_controls_waiting`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Polls {
    pub claims: u64,
    pub controls: u64,
}

/// One long poll counted in its gauge while it waits (also when its request is dropped
/// mid-wait).
struct Waiting<'a>(&'a AtomicU64);

impl<'a> Waiting<'a> {
    fn on(gauge: &'a AtomicU64) -> Self {
        gauge.fetch_add(1, Ordering::Relaxed);
        Self(gauge)
    }
}

impl Drop for Waiting<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::Relaxed);
    }
}

/// A problem with a request of the protocol, for the handler to answer.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("no agent {0} is registered")]
    UnknownAgent(i64),
    #[error("agent {agent} was registered by token '{owner}', not '{caller}'")]
    NotYours { agent: i64, owner: String, caller: String },
    #[error("run {0} is not held by this agent (its lease expired, or another agent has it)")]
    NotHeld(i64),
    #[error("{0}")]
    Invalid(String),
    #[error("the upload of run {run} is at byte {have}, not {offset}: resume from {have}")]
    Offset { run: i64, have: u64, offset: u64 },
    #[error(
        "chunk of run {run} at byte {offset}: its SHA-256 is {got}, the header says {want} (corrupt or truncated)"
    )]
    Corrupt { run: i64, offset: u64, got: String, want: String },
    #[error(transparent)]
    Store(#[from] store::StoreError),
    #[error("recording of run {run}: {source}")]
    Io { run: i64, source: std::io::Error },
}

impl Coordinator {
    pub fn new(
        store: Store,
        hub: Arc<Hub>,
        queue: Arc<dyn Queue>,
        data: PathBuf,
        cfg: AgentsConfig,
        rig: Option<rig::RigConfig>,
    ) -> Arc<Self> {
        Arc::new(Self {
            store,
            hub,
            queue,
            data,
            cfg,
            rig,
            control: Mutex::default(),
            polls: PollGauges::default(),
        })
    }

    /// The envelope defaults of a run of `plan`, from the server's own files: the plan's vehicle
    /// (a preset, or the stored file the server resolved it to) and, for a rig run, the
    /// server's `[rig.limits]`.
    fn envelope_of(&self, plan: &plan::Plan) -> Result<plan::EnvelopeDefaults, String> {
        let vehicle = model::vehicle::VehicleConfig::load(&plan.config.vehicle).map_err(|e| {
            format!("the run's vehicle '{}' cannot be read to judge its envelope: {e}", plan.config.vehicle)
        })?;
        let rig = (plan.config.backend == plan::Backend::Rig).then_some(self.rig.as_ref()).flatten();
        Ok(campaign::envelope_defaults(&vehicle, rig))
    }

    /// The long polls waiting now.
    pub fn polls(&self) -> Polls {
        Polls {
            claims: self.polls.claims.load(Ordering::Relaxed),
            controls: self.polls.controls.load(Ordering::Relaxed),
        }
    }

    fn lease_ms(&self) -> i64 {
        (self.cfg.lease_s * 1e3).round() as i64
    }

    fn controls(&self) -> std::sync::MutexGuard<'_, HashMap<i64, Control>> {
        self.control.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The agent, if `caller` registered it.
    pub async fn own(&self, agent: i64, caller: &str) -> Result<store::AgentRow, AgentError> {
        let row = self.store.agent(agent).await?.ok_or(AgentError::UnknownAgent(agent))?;
        match &row.token_name {
            Some(owner) if owner != caller => {
                Err(AgentError::NotYours { agent, owner: owner.clone(), caller: caller.into() })
            }
            _ => Ok(row),
        }
    }

    /// Claims up to `sim` simulated runs (and a rig run when `rig` names the agent's free
    /// rig), waiting up to `wait` for work: never a busy poll, a wake-up on every submission.
    pub async fn claim(
        &self,
        agent: &store::AgentRow,
        sim: u32,
        rig: Option<&str>,
        wait: Duration,
    ) -> StoreResult<ClaimResponse> {
        let deadline = tokio::time::Instant::now() + wait;
        loop {
            let work = self.queue.work();
            let woken = work.notified();
            tokio::pin!(woken);
            woken.as_mut().enable();
            let now = now_ms();
            let lease_until = now + self.lease_ms();
            let claim = Claim {
                agent: agent.id,
                agent_name: &agent.name,
                sim: i64::from(sim.min(CLAIM_MAX)),
                rig,
                now,
                lease_until,
                running_event: None,
            };
            let runs = self.refuse_unapproved(agent.id, self.store.claim(&claim).await?, now).await?;
            if !runs.is_empty() {
                self.queue.forget(&runs.iter().map(|r| r.id).collect::<Vec<_>>());
                for r in &runs {
                    self.publish(r.id, r.campaign_id, RunStatus::Running, None, now);
                }
                let mut claimed = Vec::with_capacity(runs.len());
                for r in runs {
                    // A rig run of a session waits for the session's preconditions, wherever it flies.
                    let preconditions =
                        if r.backend == "rig" { self.store.run_preconditions(r.id).await? } else { None };
                    claimed.push(ClaimedRun {
                        id: r.id,
                        backend: r.backend,
                        realtime: r.realtime,
                        plan_json: r.plan_json,
                        scenario: r.scenario_name,
                        scenario_hash: r.scenario_hash,
                        campaign_id: r.campaign_id,
                        attempt: r.attempt,
                        preconditions,
                    });
                }
                return Ok(ClaimResponse { runs: claimed, lease_expires_ms: lease_until });
            }
            // Nothing now: wait for a submission (or a lease that lapsed), re-checking each
            // second in case a wake-up came from another process writing the same database.
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            if left.is_zero() || self.queue.is_shutting_down() {
                return Ok(ClaimResponse { runs: Vec::new(), lease_expires_ms: lease_until });
            }
            let waiting = Waiting::on(&self.polls.claims);
            let _ = tokio::time::timeout(left.min(Duration::from_secs(1)), woken).await;
            drop(waiting);
        }
    }

    /// The rig gate's approval check when a claimed rig run starts (the controller may have
    /// been retired or revoked while it was queued, design decision 8): a refused run ends
    /// `error` with the gate's reason and is never handed to the agent; the others are returned.
    async fn refuse_unapproved(
        &self,
        agent: i64,
        runs: Vec<store::ClaimedRun>,
        now: i64,
    ) -> StoreResult<Vec<store::ClaimedRun>> {
        let mut keep = Vec::with_capacity(runs.len());
        let mut refused = Vec::new();
        for r in runs {
            if r.backend != "rig" {
                keep.push(r);
                continue;
            }
            let gate = match plan::Plan::from_json(&r.plan_json) {
                Ok(plan) => self.queue.rig_gate(&plan, r.id).await.map_err(|e| e.0),
                Err(e) => Err(format!("the stored plan cannot be read: {e}")),
            };
            match gate {
                Ok(()) => keep.push(r),
                Err(why) => {
                    tracing::warn!(run = r.id, agent, %why, "a claimed rig run refused at its start");
                    let f = crate::ends::finished(Err(why), &[], now, false, false, &self.data);
                    refused.push((r.id, r.campaign_id, f));
                }
            }
        }
        if refused.is_empty() {
            return Ok(keep);
        }
        let rows: Vec<(i64, FinishedRun)> = refused.iter().map(|(id, _, f)| (*id, f.clone())).collect();
        let taken = self.store.finish_held(agent, &rows).await?;
        self.queue.forget(&rows.iter().map(|(id, _)| *id).collect::<Vec<_>>());
        for ((id, campaign, f), ok) in refused.iter().zip(taken) {
            if !ok {
                continue;
            }
            if let Some(c) = campaign {
                crate::ends::campaign_run_ended(&self.store, *c, *id).await?;
            }
            self.publish(*id, *campaign, f.status, f.verdict.clone(), f.finished_at);
            self.hub.close_run(*id);
        }
        Ok(keep)
    }

    fn publish(
        &self,
        run: i64,
        campaign: Option<i64>,
        status: RunStatus,
        verdict: Option<String>,
        at_ms: i64,
    ) {
        self.hub.publish_status(&StatusEvent { run, campaign, status: status.as_str(), verdict, at_ms });
    }

    /// Renews every lease the agent holds; the held runs and the aborts waiting for it.
    pub async fn heartbeat(&self, agent: i64) -> StoreResult<protocol::HeartbeatResponse> {
        let now = now_ms();
        let until = now + self.lease_ms();
        let held = self.store.heartbeat(agent, now, until).await?;
        let aborts =
            self.controls().get_mut(&agent).map(|c| std::mem::take(&mut c.aborts)).unwrap_or_default();
        Ok(protocol::HeartbeatResponse { held, aborts, lease_expires_ms: until })
    }

    /// Asks the agent holding `run` to stop it; whether an agent holds it.
    pub async fn abort(&self, run: i64) -> StoreResult<bool> {
        let Some(agent) = self.store.holder(run).await? else { return Ok(false) };
        if agent == self.queue.embedded_agent() {
            // The server's own workers: the queue stops it.
            return Ok(false);
        }
        let mut controls = self.controls();
        let c = controls.entry(agent).or_default();
        if !c.aborts.contains(&run) {
            c.aborts.push(run);
        }
        c.notify.notify_waiters();
        c.notify.notify_one();
        tracing::info!(run, agent, "operator abort handed to the agent");
        Ok(true)
    }

    /// The control long-poll: the aborts for `agent`, as soon as there is one (or none
    /// after `wait`).
    pub async fn control(&self, agent: i64, wait: Duration) -> protocol::ControlResponse {
        let notify = {
            let mut controls = self.controls();
            let c = controls.entry(agent).or_default();
            if !c.aborts.is_empty() {
                return protocol::ControlResponse { aborts: std::mem::take(&mut c.aborts) };
            }
            c.notify.clone()
        };
        // In slices, so a stopping server does not wait for a long poll to run out.
        let deadline = tokio::time::Instant::now() + wait;
        let _waiting = Waiting::on(&self.polls.controls);
        let woken = notify.notified();
        tokio::pin!(woken);
        while !self.queue.is_shutting_down() {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            if left.is_zero()
                || tokio::time::timeout(left.min(Duration::from_millis(500)), woken.as_mut()).await.is_ok()
            {
                break;
            }
        }
        let aborts =
            self.controls().get_mut(&agent).map(|c| std::mem::take(&mut c.aborts)).unwrap_or_default();
        protocol::ControlResponse { aborts }
    }

    /// Where a run's uploaded recording goes, and how far it got.
    fn upload_path(&self, run: i64, file: &str) -> Result<PathBuf, AgentError> {
        let ok = !file.is_empty()
            && file.len() <= 200
            && file.ends_with(".mcap")
            && file.chars().all(|c| c.is_ascii_alphanumeric() || "-_.+=".contains(c))
            && !file.starts_with('.');
        if !ok {
            return Err(AgentError::Invalid(format!(
                "recording file name '{file}' must be letters, digits, '-', '_', '.', '+', '=' and end in .mcap"
            )));
        }
        Ok(self.data.join(run_dir(run)).join(format!("{file}.part")))
    }

    /// How much of run's recording is here.
    pub async fn upload_state(&self, agent: i64, run: i64) -> Result<UploadState, AgentError> {
        self.held(agent, run).await?;
        let found = find_recording(&self.data, run);
        Ok(match found {
            Some(a) if !a.complete => UploadState {
                file: std::path::Path::new(&a.path)
                    .file_name()
                    .map(|f| f.to_string_lossy().trim_end_matches(".part").to_string()),
                bytes: a.bytes as u64,
            },
            _ => UploadState { file: None, bytes: 0 },
        })
    }

    async fn held(&self, agent: i64, run: i64) -> Result<(), AgentError> {
        match self.store.holder(run).await? {
            Some(a) if a == agent => Ok(()),
            _ => Err(AgentError::NotHeld(run)),
        }
    }

    /// Appends one chunk at `offset` of run's recording, after checking its SHA-256; the
    /// bytes the server has. A chunk at the wrong offset is refused with where to resume.
    pub async fn upload_chunk(
        &self,
        agent: i64,
        run: i64,
        file: &str,
        offset: u64,
        sha256: &str,
        body: &[u8],
    ) -> Result<UploadState, AgentError> {
        self.held(agent, run).await?;
        let path = self.upload_path(run, file)?;
        let got = hex(&Sha256::digest(body));
        if !got.eq_ignore_ascii_case(sha256.trim()) {
            return Err(AgentError::Corrupt { run, offset, got, want: sha256.trim().into() });
        }
        let io = |source| AgentError::Io { run, source };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let have = std::fs::metadata(&path).map_or(0, |m| m.len());
        if offset == 0 && have > 0 {
            // A new attempt starts the file again.
            std::fs::remove_file(&path).map_err(io)?;
        } else if offset != have {
            return Err(AgentError::Offset { run, have, offset });
        }
        let mut f = std::fs::OpenOptions::new().create(true).append(true).open(&path).map_err(io)?;
        f.write_all(body).map_err(io)?;
        f.sync_data().map_err(io)?;
        Ok(UploadState { file: Some(file.into()), bytes: offset + body.len() as u64 })
    }

    /// Checks a finished upload against the report: complete when every byte arrived and the
    /// whole file's SHA-256 matches (then `.part` becomes the `.mcap`); otherwise it is kept
    /// as a partial recording, with a warning saying what is missing.
    fn commit_recording(&self, r: &RunReport, events: &mut Vec<EventRow>, at: i64) -> Option<ArtifactRow> {
        let rec = r.recording.as_ref()?;
        let part = self.upload_path(r.id, &rec.file).ok()?;
        let have = std::fs::metadata(&part).map_or(0, |m| m.len());
        let warn = |events: &mut Vec<EventRow>, m: String| {
            let mut e = status_event(at, m);
            e.level = "warning".into();
            events.push(e);
        };
        let rel =
            |p: &std::path::Path| p.strip_prefix(&self.data).unwrap_or(p).to_string_lossy().into_owned();
        if have == rec.bytes && file_sha256(&part).is_some_and(|s| s.eq_ignore_ascii_case(&rec.sha256)) {
            if let Err(why) = is_recording(&part) {
                // Every byte arrived, and they are not a recording: nothing is kept or served.
                let _ = std::fs::remove_file(&part);
                warn(events, format!("the uploaded recording was discarded: {why}"));
                return None;
            }
            let done = part.with_extension("");
            if std::fs::rename(&part, &done).is_ok() {
                return Some(ArtifactRow {
                    kind: "mcap".into(),
                    path: rel(&done),
                    bytes: have as i64,
                    complete: true,
                    created_at: at,
                });
            }
        }
        if have == 0 {
            warn(events, format!("the recording never arrived ({} bytes were expected)", rec.bytes));
            return None;
        }
        warn(
            events,
            format!(
                "the recording is partial: {have} of {} bytes arrived or its checksum differs",
                rec.bytes
            ),
        );
        Some(ArtifactRow {
            kind: "mcap".into(),
            path: rel(&part),
            bytes: have as i64,
            complete: false,
            created_at: at,
        })
    }

    /// The recording of an agent's run as the plan's recording policy keeps it: one uploaded
    /// only as the evidence of a pass ([`judge::require_evidence`]) is deleted once measured.
    fn kept(
        &self,
        plan: &plan::Plan,
        artifact: Option<ArtifactRow>,
        verdict: api::Verdict,
        events: &mut Vec<EventRow>,
        at: i64,
    ) -> Option<ArtifactRow> {
        let a = artifact?;
        let policy = plan.config.record_policy();
        if !a.complete || policy.keeps(verdict == api::Verdict::Pass) {
            return Some(a);
        }
        let _ = std::fs::remove_file(self.data.join(&a.path));
        events.push(status_event(
            at,
            format!("the recording was measured again and not kept (recording policy '{}')", policy.name()),
        ));
        None
    }

    /// Judges a report again against its complete recording ([`judge::remeasure`]): metrics
    /// that disagree with the trace make the run `error`, with a check and a warning naming the
    /// metric; agreement is noted as an event. Whether the recording was measured and agreed.
    async fn remeasured(
        &self,
        r: &RunReport,
        plan: plan::Plan,
        artifact: &ArtifactRow,
        judged: &mut judge::Judged,
        events: &mut Vec<EventRow>,
    ) -> bool {
        if !matches!(judged.verdict, api::Verdict::Pass | api::Verdict::Fail | api::Verdict::Inconclusive) {
            return false;
        }
        let path = self.data.join(&artifact.path);
        let report = r.clone();
        let outcome = tokio::task::spawn_blocking(move || {
            let rec =
                record::read(&path).map_err(|e| format!("the uploaded recording does not read: {e}"))?;
            judge::remeasure(&report, &plan, &rec)
        })
        .await
        .unwrap_or_else(|e| Err(format!("measuring the recording again failed: {e}")));
        match outcome {
            Ok(0) => true,
            Ok(n) => {
                events.push(status_event(
                    r.finished_at,
                    format!("the server measured {n} reported value(s) again from the recording: they agree"),
                ));
                true
            }
            Err(why) => {
                let mut e =
                    status_event(r.finished_at, format!("the report disagrees with its recording: {why}"));
                e.level = "warning".into();
                events.push(e);
                judged.checks.push(CheckReport {
                    name: "recording agrees with the report".into(),
                    kind: "run".into(),
                    verdict: api::Verdict::Error,
                    measured: None,
                    bound: String::new(),
                    first_failure_s: None,
                    at: None,
                    message: why,
                    limit: None,
                    margin: None,
                    step: None,
                    bound_from: None,
                });
                judged.verdict = api::Verdict::Error;
                false
            }
        }
    }

    /// Stores a batch of reports in one transaction; each only if the agent holds the run and
    /// the report holds up against the run's plan (see [`judge`]): the stored verdict is the
    /// server's, never better than the checks and the plan say.
    pub async fn report(&self, agent: i64, reports: Vec<RunReport>) -> StoreResult<ReportResponse> {
        let mut refused = Vec::new();
        let mut batch = Vec::with_capacity(reports.len());
        let ids: Vec<i64> = reports.iter().map(|r| r.id).collect();
        let held: HashMap<i64, store::HeldRun> =
            self.store.held_runs(agent, &ids).await?.into_iter().map(|h| (h.id, h)).collect();
        let now = now_ms();
        let lease = self.lease_ms();
        // A batch's points mostly share a vehicle: its file is read once a batch, not per point.
        let mut envelopes: HashMap<(String, bool), plan::EnvelopeDefaults> = HashMap::new();
        for r in reports {
            let Some(run) = held.get(&r.id) else {
                refused.push(Refused { id: r.id, reason: AgentError::NotHeld(r.id).to_string() });
                continue;
            };
            if !r.status.is_final() {
                refused.push(Refused {
                    id: r.id,
                    reason: format!(
                        "status '{}' is not how a run ends ({})",
                        r.status,
                        RunStatus::FINAL.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", ")
                    ),
                });
                continue;
            }
            let window = judge::Window { from_ms: run.started_at.unwrap_or(now) - lease, to_ms: now + lease };
            // The tunnel's conditions it measured (a rig run of a session): bounded like the rest.
            let conditions = r
                .conditions
                .as_ref()
                .map(|c| crate::ends::measured_row(c, window.from_ms, window.to_ms))
                .transpose();
            let judged = plan::Plan::from_json(&run.plan_json)
                .map_err(|e| format!("the run's stored plan cannot be read: {e}"))
                .and_then(|plan| {
                    let key = (plan.config.vehicle.clone(), plan.config.backend == plan::Backend::Rig);
                    let envelope = match envelopes.get(&key) {
                        Some(e) => *e,
                        None => *envelopes.entry(key).or_insert(self.envelope_of(&plan)?),
                    };
                    judge::judge(&r, &plan, &envelope, window).map(|j| (j, plan))
                });
            let ((mut judged, plan), conditions) = match (judged, conditions) {
                (Ok(j), Ok(c)) => (j, c),
                (Err(reason), _) | (_, Err(reason)) => {
                    tracing::warn!(run = r.id, agent, %reason, "an agent's report refused");
                    refused.push(Refused { id: r.id, reason });
                    continue;
                }
            };
            let mut events: Vec<EventRow> = r
                .events
                .iter()
                .map(|e| EventRow {
                    at: e.at,
                    t_s: e.t_s.filter(|t| t.is_finite()),
                    kind: e.kind.clone(),
                    message: e.message.clone(),
                    level: e.level.clone(),
                })
                .collect();
            if let Some(why) = judged.overruled.take() {
                let mut e = status_event(r.finished_at, why);
                e.level = "warning".into();
                events.push(e);
            }
            let artifact = self.commit_recording(&r, &mut events, r.finished_at);
            let measured = match artifact.as_ref().filter(|a| a.complete) {
                Some(a) => self.remeasured(&r, plan.clone(), a, &mut judged, &mut events).await,
                None => false,
            };
            if let Some(why) = judge::require_evidence(&plan, measured, &mut judged) {
                let mut e = status_event(r.finished_at, why);
                e.level = "warning".into();
                events.push(e);
            }
            let artifact = self.kept(&plan, artifact, judged.verdict, &mut events, r.finished_at);
            batch.push((
                r.id,
                FinishedRun {
                    status: r.status,
                    verdict: Some(judged.verdict.as_str().into()),
                    error: r.error.clone(),
                    error_class: r.error_class.filter(|_| judged.verdict == api::Verdict::Error),
                    vehicle: r.vehicle.clone(),
                    controller: r.controller.clone(),
                    controller_hash: r.controller_hash.clone(),
                    seed: r.seed,
                    steps_json: r.steps_json.clone(),
                    metrics: r
                        .metrics
                        .iter()
                        .map(|m| (m.name.clone(), m.value.unwrap_or(f64::NAN)))
                        .collect(),
                    checks: judged.checks,
                    events,
                    artifact,
                    finished_at: r.finished_at,
                    conditions,
                },
            ));
        }
        let taken = self.store.finish_held(agent, &batch).await?;
        let campaign_of = |id: &i64| held.get(id).and_then(|h| h.campaign_id);
        // The campaigns' statistics before the status events (as the queue does).
        let mut campaigns: HashMap<i64, i64> = HashMap::new();
        for ((id, _), ok) in batch.iter().zip(&taken) {
            if let (true, Some(c)) = (*ok, campaign_of(id)) {
                campaigns.insert(c, *id);
            }
        }
        for (campaign, run) in campaigns {
            crate::ends::campaign_run_ended(&self.store, campaign, run).await?;
        }
        let mut accepted = Vec::new();
        for ((id, f), ok) in batch.iter().zip(taken) {
            if ok {
                accepted.push(*id);
                self.publish(*id, campaign_of(id), f.status, f.verdict.clone(), f.finished_at);
                self.hub.close_run(*id);
            } else {
                refused.push(Refused { id: *id, reason: AgentError::NotHeld(*id).to_string() });
            }
        }
        Ok(ReportResponse { accepted, refused })
    }

    /// Reaps lapsed leases once: simulated runs back to the queue, rig runs aborted.
    pub async fn reap(&self) -> StoreResult<usize> {
        let data = self.data.clone();
        let expired = self
            .store
            .expire_leases(now_ms(), self.cfg.max_attempts, |id| {
                find_recording(&data, id).filter(|a| !a.complete).or_else(|| find_recording(&data, id))
            })
            .await?;
        let now = now_ms();
        for e in &expired {
            if e.requeued {
                // The next attempt uploads its own recording.
                let _ = std::fs::remove_dir_all(self.data.join(run_dir(e.id)));
                self.queue.requeue(e.id, e.priority, &e.backend);
                self.publish(e.id, e.campaign_id, RunStatus::Queued, None, now);
                tracing::warn!(run = e.id, "lease lost: the run is queued again");
            } else {
                let status = RunStatus::parse(e.status).unwrap_or(RunStatus::Aborted);
                let verdict = if status == RunStatus::Aborted { "aborted" } else { "error" };
                if let Some(c) = e.campaign_id {
                    crate::ends::campaign_run_ended(&self.store, c, e.id).await?;
                }
                self.publish(e.id, e.campaign_id, status, Some(verdict.into()), now);
                self.hub.close_run(e.id);
                tracing::warn!(run = e.id, status = e.status, "lease lost: the run ended");
            }
        }
        Ok(expired.len())
    }

    /// Reaps lapsed leases for the server's whole life (a tenth of the lease apart, at most
    /// a second), so a dead agent's runs come back within the lease plus that.
    pub fn spawn_reaper(self: &Arc<Self>) -> tokio::task::JoinHandle<()> {
        let me = self.clone();
        let every = Duration::from_secs_f64((self.cfg.lease_s / 10.0).clamp(0.02, 1.0));
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(every);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tick.tick().await;
                if let Err(e) = me.reap().await {
                    tracing::error!("reaping leases: {e}");
                }
            }
        })
    }

    /// Relays telemetry frames an agent streamed for a run it holds to the run's viewers.
    pub async fn relay(&self, agent: i64, run: i64, body: &[u8]) -> Result<usize, AgentError> {
        self.held(agent, run).await?;
        let frames = telemetry_frames(run, body)?;
        for (t, kind, line) in &frames {
            let text = match kind {
                live::FrameKind::Timing => self.with_loop_limits(run, line).await,
                _ => None,
            };
            self.hub.relay(run, *t, *kind, text.unwrap_or_else(|| line.to_string()));
        }
        Ok(frames.len())
    }

    /// An agent's `loop_timing` frame with the limits viewers read it against (the run's
    /// period and this server's `[rig.limits]`, as for the server's own runs), when it has
    /// none; None to relay the line as it came.
    async fn with_loop_limits(&self, run: i64, line: &str) -> Option<String> {
        let mut msg: api::LoopTimingMessage = serde_json::from_str(line).ok()?;
        if msg.limits.is_some() {
            return None;
        }
        let plan_json = self.store.run_plan(run).await.ok()??;
        let plan = plan::Plan::from_json(&plan_json).ok()?;
        msg.limits = Some(live::loop_limits(self.rig.as_ref(), &plan));
        serde_json::to_string(&msg).ok()
    }
}

/// Whether a fully uploaded file is a complete recording of a run: the MCAP magic at both
/// ends, a summary that reads (`record::summary`, every length bounded) and every channel a
/// run records, with its schema.
fn is_recording(path: &std::path::Path) -> Result<(), String> {
    let s = record::summary(path).map_err(|e| e.to_string())?;
    let want = record::CHANNELS
        .iter()
        .map(|c| (c.topic, c.schema))
        .chain([(record::EVENTS_TOPIC, record::LOG_SCHEMA)]);
    for (topic, schema) in want {
        match s.channels.get(topic) {
            Some(got) if got == schema => {}
            Some(got) => return Err(format!("channel {topic} has schema '{got}', not '{schema}'")),
            None => {
                return Err(format!("it has no channel {topic} (a run's recording has {})", channel_list()));
            }
        }
    }
    Ok(())
}

fn channel_list() -> String {
    let mut t: Vec<&str> = record::CHANNELS.iter().map(|c| c.topic).collect();
    t.push(record::EVENTS_TOPIC);
    t.join(", ")
}

/// The frames of an agent's telemetry upload for `run` (JSON lines, each a frame of that run
/// with a type): their time, kind and line; the first bad line is the error.
pub fn telemetry_frames(run: i64, body: &[u8]) -> Result<Vec<(f64, live::FrameKind, &str)>, AgentError> {
    let text = std::str::from_utf8(body)
        .map_err(|_| AgentError::Invalid("telemetry must be UTF-8 JSON lines".into()))?;
    let mut out = Vec::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let n = out.len() + 1;
        let v: serde_json::Value = serde_json::from_str(line)
            .map_err(|e| AgentError::Invalid(format!("telemetry line {n}: {e}")))?;
        if v["run"].as_i64() != Some(run) || !v["type"].is_string() {
            return Err(AgentError::Invalid(format!(
                "telemetry line {n} must be a frame of run {run} with a type"
            )));
        }
        let t = v["t"].as_f64().unwrap_or(0.0);
        out.push((t, live::FrameKind::of_type(v["type"].as_str().unwrap_or_default()), line));
    }
    Ok(out)
}

/// SHA-256 of a file, hex.
fn file_sha256(path: &std::path::Path) -> Option<String> {
    let mut f = std::fs::File::open(path).ok()?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).ok()?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Some(hex(&h.finalize()))
}

/// Lower-case hex: the agent protocol's one form of a SHA-256, shared with its client.
pub use client::agent::hex;
