//! `hssv agent`: flies runs for a server (design decision 7). It registers its simulation
//! slots (and, beside a rig, the rig with its limits), claims runs with a lease by long
//! poll (batched: up to `--batch` runs per free slot at once), renews the leases with
//! heartbeats, flies each run with the runner on its own thread (a rig run on the runner's
//! real-time thread, exactly as the server would), streams a real-time run's telemetry up,
//! uploads each recording in checksummed chunks (resuming where the server's copy ends)
//! and reports the ends in batches. It holds no HTTP server, database or WebSocket fan-out.
//!
//! Every request has a deadline; a server that does not answer (restart, a cut link) is
//! retried with backoff while the runs go on; reports are kept until the server takes or
//! refuses them (a lease that lapsed meanwhile: the run went to another agent).

use campaign::{RunOptions, run_point};
use plan::Plan;
use serde::de::DeserializeOwned;
use server::agents::protocol::{
    CHUNK_SHA256, CheckReport, ClaimRequest, ClaimResponse, ClaimedRun, ControlResponse, EventReport,
    HeartbeatResponse, MetricReport, RecordingReport, RegisterRequest, Registered, ReportRequest,
    ReportResponse, RigCapability, RunReport, UploadState,
};
use server::client::Client;
use sha2::{Digest, Sha256};
use sim::engine::{Level, Sample, StopFlag, Telemetry};
use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant};

/// `hssv agent` options.
#[derive(clap::Args, Debug)]
pub struct AgentArgs {
    /// The server (`http://HOST:PORT`); the token comes from HSSV_TOKEN (role agent).
    #[arg(long)]
    server: String,
    /// Simulated runs at once (default: one per core; 0 with --rig: rig runs only).
    #[arg(long)]
    slots: Option<usize>,
    /// The rig beside this computer: its TOML config (docs/rig-protocol.md §5); the agent
    /// flies the rig's runs on the real-time thread.
    #[arg(long)]
    rig: Option<PathBuf>,
    /// The rig's name, when a lab has several (default: the config file's stem).
    #[arg(long)]
    rig_name: Option<String>,
    /// A name for people (default: the host name).
    #[arg(long)]
    name: Option<String>,
    /// Exit (code 0) once no work has come for this long, s: a batch scheduler gets its node back.
    #[arg(long)]
    exit_when_idle: Option<f64>,
    /// Runs leased per free slot in one claim (a sweep's points go in batches).
    #[arg(long, default_value_t = 8)]
    batch: u32,
    /// Where recordings are written before they are uploaded (default: a temporary folder).
    #[arg(long)]
    work_dir: Option<PathBuf>,
}

/// How long one request may take before it is given up and retried.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(5);
/// The long polls: the claim's wait, and the control channel's.
const CLAIM_WAIT_MS: u64 = 20_000;
const CONTROL_WAIT_MS: u64 = 20_000;
/// Recording chunk size, bytes (below the server's body limit).
const CHUNK: usize = 512 * 1024;
/// A report batch is sent when it holds this many, or after this long.
const REPORT_BATCH: usize = 200;
const REPORT_EVERY: Duration = Duration::from_millis(20);
/// Longest report request body, bytes (below the server's body limit).
const REPORT_BYTES: usize = 512 * 1024;
/// Live telemetry of a real-time run: at most this rate, sent this often.
const TELEMETRY_HZ: f64 = 50.0;
const TELEMETRY_EVERY: Duration = Duration::from_millis(100);

/// A problem that ends the agent (exit code 2).
#[derive(Debug, thiserror::Error)]
pub enum AgentFailure {
    #[error("{0}")]
    Setup(String),
    #[error("the server refused this agent: {0}")]
    Refused(String),
}

/// One leased run on this agent.
struct Held {
    stop: StopFlag,
    /// The operator asked to stop it.
    cancelled: Arc<AtomicBool>,
    /// The lease is gone (the server gave the run to another agent): its report is dropped.
    lost: Arc<AtomicBool>,
    /// A rig run (the rig's one slot) rather than a simulated one.
    rig: bool,
}

/// What the threads share.
struct Shared {
    client: Client,
    base: String,
    held: Mutex<HashMap<i64, Held>>,
    /// Leased runs waiting for a slot (simulated; rig runs have their own).
    sim_queue: (Mutex<VecDeque<ClaimedRun>>, Condvar),
    rig_queue: (Mutex<VecDeque<ClaimedRun>>, Condvar),
    /// A slot freed or a run ended: the claim loop may ask for more.
    freed: tokio::sync::Notify,
    stopping: AtomicBool,
    /// The seed-free work of runs (predictions, models, files) shared by content key, as the
    /// server's own workers share it: a seed sweep flies one prediction per agent.
    prepared: Arc<campaign::Shared>,
}

impl Shared {
    fn held(&self) -> std::sync::MutexGuard<'_, HashMap<i64, Held>> {
        self.held.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// Sends one request with the deadline; the JSON answer, or why not (status and message).
async fn call<T: DeserializeOwned>(
    client: &Client,
    method: &str,
    path: &str,
    body: Option<(&str, Vec<u8>)>,
    headers: &[(&str, &str)],
    timeout: Duration,
) -> Result<T, (u16, String)> {
    let sent = tokio::time::timeout(timeout, client.send_with(method, path, headers, body)).await;
    let reply = match sent {
        Err(_) => return Err((0, format!("{method} {path}: no answer within {timeout:?}"))),
        Ok(Err(e)) => return Err((0, e.to_string())),
        Ok(Ok(r)) => r,
    };
    if !(200..300).contains(&reply.status) {
        return Err((reply.status, reply.problem()));
    }
    serde_json::from_slice(&reply.body)
        .map_err(|e| (reply.status, format!("{method} {path}: bad answer: {e}")))
}

fn json_body<T: serde::Serialize>(v: &T) -> Option<(&'static str, Vec<u8>)> {
    Some(("application/json", serde_json::to_vec(v).unwrap_or_default()))
}

/// Runs `hssv agent` until it is told to stop (Ctrl-C, SIGTERM) or, with
/// `--exit-when-idle`, no work came for that long.
pub fn run(args: &AgentArgs) -> Result<(), AgentFailure> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| AgentFailure::Setup(format!("cannot start: {e}")))?;
    rt.block_on(agent(args))
}

async fn agent(args: &AgentArgs) -> Result<(), AgentFailure> {
    let client = Client::new(&args.server).map_err(|e| AgentFailure::Setup(e.to_string()))?;
    let rig = match &args.rig {
        None => None,
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| AgentFailure::Setup(format!("{}: {e}", p.display())))?;
            let cfg: rig::RigConfig = toml::from_str(&text)
                .map_err(|e| AgentFailure::Setup(format!("{}: {}", p.display(), e.message())))?;
            cfg.validate().map_err(|e| AgentFailure::Setup(format!("{}: {e}", p.display())))?;
            let name = args
                .rig_name
                .clone()
                .or_else(|| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
                .unwrap_or_else(|| "rig".into());
            Some((name, cfg))
        }
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let slots = args.slots.unwrap_or(if rig.is_some() { 0 } else { cores });
    if slots == 0 && rig.is_none() {
        return Err(AgentFailure::Setup("--slots 0 needs --rig: this agent would fly nothing".into()));
    }
    if args.batch == 0 || args.batch > 1000 {
        return Err(AgentFailure::Setup(format!("--batch must be 1 to 1000, got {}", args.batch)));
    }
    if let Some(s) = args.exit_when_idle
        && !(s.is_finite() && s >= 0.0)
    {
        return Err(AgentFailure::Setup(format!(
            "--exit-when-idle must be a number of seconds >= 0, got {s}"
        )));
    }
    let name = args.name.clone().unwrap_or_else(host_name);
    let work = match &args.work_dir {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("hssv-agent-{}", std::process::id())),
    };
    std::fs::create_dir_all(&work).map_err(|e| AgentFailure::Setup(format!("{}: {e}", work.display())))?;

    let req = RegisterRequest {
        name: name.clone(),
        sim_slots: slots as u32,
        rig: rig.as_ref().map(|(n, c)| RigCapability {
            name: n.clone(),
            limits: serde_json::to_value(&c.limits).unwrap_or_default(),
        }),
    };
    let reg: Registered = loop {
        match call(&client, "POST", "/api/v1/agents", json_body(&req), &[], REQUEST_TIMEOUT).await {
            Ok(r) => break r,
            Err((0, e)) => {
                eprintln!("hssv agent: {e}; retrying");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
            Err((_, e)) => return Err(AgentFailure::Refused(e)),
        }
    };
    let base = format!("/api/v1/agents/{}", reg.agent_id);
    println!(
        "agent {} registered as '{name}' ({slots} sim slots{})",
        reg.agent_id,
        match &rig {
            Some((n, _)) => format!(", rig {n}"),
            None => String::new(),
        }
    );
    let shared = Arc::new(Shared {
        client,
        base,
        held: Mutex::default(),
        sim_queue: (Mutex::default(), Condvar::new()),
        rig_queue: (Mutex::default(), Condvar::new()),
        freed: tokio::sync::Notify::new(),
        stopping: AtomicBool::new(false),
        prepared: Arc::new(campaign::Shared::long_lived(SHARED_PREPARED)),
    });

    let (done_tx, done_rx) = tokio::sync::mpsc::unbounded_channel::<Finished>();
    let (tele_tx, tele_rx) = tokio::sync::mpsc::channel::<(i64, String)>(4096);
    let handle = tokio::runtime::Handle::current();
    let mut threads = Vec::new();
    for i in 0..slots {
        let (s, d, w, t) = (shared.clone(), done_tx.clone(), work.clone(), tele_tx.clone());
        threads.push(
            std::thread::Builder::new()
                .name(format!("agent-sim-{i}"))
                .spawn(move || worker(&s, false, None, &w, &d, &t))
                .map_err(|e| AgentFailure::Setup(format!("cannot start a worker: {e}")))?,
        );
    }
    if let Some((_, cfg)) = rig.clone() {
        let (s, d, w, t) = (shared.clone(), done_tx.clone(), work.clone(), tele_tx.clone());
        threads.push(
            std::thread::Builder::new()
                .name("agent-rig".into())
                .spawn(move || worker(&s, true, Some(cfg), &w, &d, &t))
                .map_err(|e| AgentFailure::Setup(format!("cannot start the rig worker: {e}")))?,
        );
    }
    drop(done_tx);
    drop(tele_tx);
    let heartbeat =
        tokio::spawn(heartbeats(shared.clone(), Duration::from_millis(reg.heartbeat_ms.max(20) as u64)));
    let control = tokio::spawn(control(shared.clone()));
    let reporter = tokio::spawn(reporter(shared.clone(), done_rx));
    let telemetry = tokio::spawn(telemetry(shared.clone(), tele_rx));

    let capacity = slots * args.batch as usize;
    let idle_limit = args.exit_when_idle.map(Duration::from_secs_f64);
    let claimed = claims(&shared, capacity, rig.is_some(), idle_limit);
    tokio::select! {
        _ = claimed => {}
        _ = server::shutdown_signal() => eprintln!("hssv agent: stopping; the runs it holds go back when their leases lapse"),
    }
    shared.stopping.store(true, Ordering::Relaxed);
    shared.sim_queue.1.notify_all();
    shared.rig_queue.1.notify_all();
    // Leased runs not started are left to their leases; running ones stop.
    for h in shared.held().values() {
        h.stop.store(true, Ordering::Relaxed);
    }
    let _ = handle.spawn_blocking(move || threads.into_iter().for_each(|t| drop(t.join()))).await;
    let _ = tokio::time::timeout(Duration::from_secs(10), reporter).await;
    heartbeat.abort();
    control.abort();
    telemetry.abort();
    let _ = std::fs::remove_dir_all(&work);
    Ok(())
}

/// The claim loop: asks for as many runs as there is room for (long poll), hands them to
/// the workers; ends when no work came for `idle_limit` (and nothing is held).
async fn claims(shared: &Arc<Shared>, capacity: usize, has_rig: bool, idle_limit: Option<Duration>) {
    let mut last_work = Instant::now();
    let mut backoff = Duration::from_millis(100);
    loop {
        let held = shared.held().len();
        let (rig_held, sim_held) = {
            let h = shared.held();
            let rig = h.values().filter(|r| r.rig).count();
            (rig, h.len() - rig)
        };
        let rig_free = has_rig && rig_held == 0;
        let sim = capacity.saturating_sub(sim_held);
        if let Some(limit) = idle_limit
            && held == 0
            && last_work.elapsed() >= limit
        {
            println!("no work for {:.1} s: exiting", limit.as_secs_f64());
            return;
        }
        // Ask again once half the batch room is free (or the rig is).
        if sim * 2 < capacity.max(1) && !rig_free {
            let _ = tokio::time::timeout(Duration::from_millis(500), shared.freed.notified()).await;
            continue;
        }
        let wait_ms = match idle_limit {
            Some(l) if held == 0 => {
                (l.saturating_sub(last_work.elapsed()).as_millis() as u64).min(CLAIM_WAIT_MS)
            }
            _ => CLAIM_WAIT_MS,
        };
        let req = ClaimRequest { sim: sim as u32, rig: rig_free, wait_ms };
        let path = format!("{}/claim", shared.base);
        let got: Result<ClaimResponse, _> = call(
            &shared.client,
            "POST",
            &path,
            json_body(&req),
            &[],
            Duration::from_millis(wait_ms) + REQUEST_TIMEOUT,
        )
        .await;
        match got {
            Ok(c) => {
                backoff = Duration::from_millis(100);
                if !c.runs.is_empty() {
                    last_work = Instant::now();
                }
                for run in c.runs {
                    let held = Held {
                        stop: Arc::new(AtomicBool::new(false)),
                        cancelled: Arc::new(AtomicBool::new(false)),
                        lost: Arc::new(AtomicBool::new(false)),
                        rig: run.backend == "rig",
                    };
                    shared.held().insert(run.id, held);
                    let q = if run.backend == "rig" { &shared.rig_queue } else { &shared.sim_queue };
                    q.0.lock().unwrap_or_else(PoisonError::into_inner).push_back(run);
                    q.1.notify_one();
                }
            }
            Err((status, e)) => {
                if status == 401 || status == 403 || status == 404 {
                    eprintln!("hssv agent: the server refused a claim: {e}");
                    return;
                }
                eprintln!("hssv agent: claim: {e}; retrying in {backoff:?}");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(2));
            }
        }
    }
}

/// Renews the leases; stops runs whose lease the server no longer holds for this agent, and
/// runs an operator aborted.
async fn heartbeats(shared: Arc<Shared>, every: Duration) {
    let path = format!("{}/heartbeat", shared.base);
    loop {
        tokio::time::sleep(every).await;
        let got: Result<HeartbeatResponse, _> =
            call(&shared.client, "POST", &path, None, &[], every.max(Duration::from_millis(500))).await;
        match got {
            Ok(h) => {
                let held = shared.held();
                for (id, run) in held.iter() {
                    if h.held.binary_search(id).is_err() && !run.lost.swap(true, Ordering::Relaxed) {
                        eprintln!("hssv agent: run {id}: the lease is gone; stopping it");
                        run.stop.store(true, Ordering::Relaxed);
                    }
                }
                drop(held);
                abort_runs(&shared, &h.aborts);
            }
            Err((_, e)) => eprintln!("hssv agent: heartbeat: {e}"),
        }
    }
}

fn abort_runs(shared: &Shared, ids: &[i64]) {
    let held = shared.held();
    for id in ids {
        if let Some(h) = held.get(id) {
            h.cancelled.store(true, Ordering::Relaxed);
            h.stop.store(true, Ordering::Relaxed);
        }
    }
}

/// The control long-poll: operator aborts arrive here at once.
async fn control(shared: Arc<Shared>) {
    let path = format!("{}/control?wait_ms={CONTROL_WAIT_MS}", shared.base);
    loop {
        let got: Result<ControlResponse, _> = call(
            &shared.client,
            "GET",
            &path,
            None,
            &[],
            Duration::from_millis(CONTROL_WAIT_MS) + REQUEST_TIMEOUT,
        )
        .await;
        match got {
            Ok(c) => abort_runs(&shared, &c.aborts),
            Err((_, e)) => {
                eprintln!("hssv agent: control: {e}");
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
        }
    }
}

/// A run that ended here, waiting to be uploaded and reported.
struct Finished {
    report: RunReport,
    recording: Option<PathBuf>,
    lost: Arc<AtomicBool>,
    dir: PathBuf,
}

/// The telemetry of one run: the loop's markers for the report, and for a real-time run
/// its samples (at most [`TELEMETRY_HZ`]) streamed up. Never waits: a full channel drops.
struct Sink {
    run: i64,
    stream: bool,
    next_t: f64,
    events: Vec<(f64, Level, String)>,
    tx: tokio::sync::mpsc::Sender<(i64, String)>,
}

impl Telemetry for Sink {
    fn sample(&mut self, s: &Sample) {
        if !self.stream || s.t < self.next_t {
            return;
        }
        self.next_t = s.t + 1.0 / TELEMETRY_HZ;
        let _ = self
            .tx
            .try_send((self.run, server::live::Hub::sample_frame(self.run, s, server::clock::now_us())));
    }

    fn event(&mut self, t: f64, text: &str) {
        self.log(t, Level::Info, text);
    }

    fn log(&mut self, t: f64, level: Level, text: &str) {
        self.events.push((t, level, text.to_string()));
        if self.stream {
            let f = serde_json::json!({"type": "event", "run": self.run, "t": t, "message": text});
            let _ = self.tx.try_send((self.run, f.to_string()));
        }
    }

    fn abort(&mut self, t: f64, reason: &str) {
        self.events.push((t, Level::Error, reason.to_string()));
        let f = serde_json::json!({"type": "abort", "run": self.run, "reason": reason, "t": t});
        let _ = self.tx.try_send((self.run, f.to_string()));
    }
}

/// One worker thread: takes leased runs of its kind and flies them, one at a time.
fn worker(
    shared: &Shared,
    rig_worker: bool,
    rig: Option<rig::RigConfig>,
    work: &Path,
    done: &tokio::sync::mpsc::UnboundedSender<Finished>,
    tele: &tokio::sync::mpsc::Sender<(i64, String)>,
) {
    let (queue, cv) = if rig_worker { &shared.rig_queue } else { &shared.sim_queue };
    loop {
        let run = {
            let mut q = queue.lock().unwrap_or_else(PoisonError::into_inner);
            loop {
                if shared.stopping.load(Ordering::Relaxed) {
                    return;
                }
                if let Some(r) = q.pop_front() {
                    break r;
                }
                q = cv.wait_timeout(q, Duration::from_millis(500)).unwrap_or_else(PoisonError::into_inner).0;
            }
        };
        let (stop, cancelled, lost) = match shared.held().get(&run.id) {
            Some(h) => (h.stop.clone(), h.cancelled.clone(), h.lost.clone()),
            None => continue,
        };
        let dir = work.join(format!("run-{}-{}", run.id, run.attempt));
        let f = fly(&run, &dir, stop, &cancelled, rig.clone(), tele, &shared.prepared);
        let (report, recording) = f;
        if done.send(Finished { report, recording, lost, dir }).is_err() {
            return;
        }
        shared.freed.notify_one();
    }
}

/// Distinct seed-free preparations an agent keeps (as the server's queue does).
const SHARED_PREPARED: usize = 16;

/// Flies one run as the server's own workers do and shapes its report.
fn fly(
    run: &ClaimedRun,
    dir: &Path,
    stop: StopFlag,
    cancelled: &AtomicBool,
    rig: Option<rig::RigConfig>,
    tele: &tokio::sync::mpsc::Sender<(i64, String)>,
    prepared: &Arc<campaign::Shared>,
) -> (RunReport, Option<PathBuf>) {
    let stream = run.realtime || run.backend == "rig";
    let mut sink = Sink { run: run.id, stream, next_t: 0.0, events: Vec::new(), tx: tele.clone() };
    let outcome = Plan::from_json(&run.plan_json)
        .map_err(|e| format!("the plan cannot be read: {e}"))
        .and_then(|p| std::fs::create_dir_all(dir).map(|()| p).map_err(|e| format!("{}: {e}", dir.display())))
        .map(|plan| {
            let opts = RunOptions {
                out_dir: Some(dir.to_path_buf()),
                csv_dir: None,
                scenario: run.scenario.clone(),
                scenario_hash: run.scenario_hash.clone(),
                threads: 1,
                stop: Some(stop),
                realtime: run.realtime,
                rig,
                shared: Some(prepared.clone()),
            };
            run_point(&plan, &opts, &mut sink)
        });
    let recording = outcome.as_ref().ok().and_then(|r| r.artifact.clone());
    let at = server::clock::now_ms();
    let f = server::queue::finished(outcome, &sink.events, at, cancelled.load(Ordering::Relaxed), false, dir);
    let report = RunReport {
        id: run.id,
        status: f.status,
        verdict: f.verdict.as_deref().map(|v| api::Verdict::parse(v).unwrap_or(api::Verdict::Error)),
        error: f.error,
        vehicle: f.vehicle,
        controller: f.controller,
        controller_hash: f.controller_hash,
        seed: f.seed,
        steps_json: f.steps_json,
        metrics: f
            .metrics
            .into_iter()
            .map(|(name, v)| MetricReport { name, value: v.is_finite().then_some(v) })
            .collect(),
        checks: f
            .checks
            .into_iter()
            .map(|c| CheckReport {
                name: c.name,
                kind: c.kind,
                verdict: api::Verdict::parse(&c.verdict).unwrap_or(api::Verdict::Error),
                measured: c.measured.filter(|m| m.is_finite()),
                bound: c.bound,
                first_failure_s: c.first_failure_s.filter(|m| m.is_finite()),
                at: c.at,
                message: c.message,
                limit: c.limit,
                margin: c.margin,
                step: c.step,
            })
            .collect(),
        events: f
            .events
            .into_iter()
            .map(|e| EventReport { at: e.at, t_s: e.t_s, kind: e.kind, message: e.message, level: e.level })
            .collect(),
        recording: None,
        finished_at: at,
    };
    (report, recording)
}

/// How much of a run's recording the server has.
async fn upload_state(shared: &Shared, run: i64) -> Result<UploadState, String> {
    let path = format!("{}/runs/{run}/recording", shared.base);
    call(&shared.client, "GET", &path, None, &[], REQUEST_TIMEOUT).await.map_err(|(_, e)| e)
}

/// Uploads a recording in checksummed chunks, resuming where the server's copy ends.
async fn upload(shared: &Shared, run: i64, path: &Path) -> Result<RecordingReport, String> {
    let file = path.file_name().map(|f| f.to_string_lossy().into_owned()).ok_or("no file name")?;
    let bytes = tokio::fs::read(path).await.map_err(|e| format!("{}: {e}", path.display()))?;
    let whole = server::agents::hex(&Sha256::digest(&bytes));
    let state = upload_state(shared, run).await?;
    let mut offset = if state.file.as_deref() == Some(file.as_str()) && state.bytes <= bytes.len() as u64 {
        state.bytes
    } else {
        0
    };
    let mut tries = 0;
    while offset < bytes.len() as u64 || bytes.is_empty() {
        let end = (offset as usize + CHUNK).min(bytes.len());
        let chunk = &bytes[offset as usize..end];
        let sha = server::agents::hex(&Sha256::digest(chunk));
        let path = format!("{}/runs/{run}/recording?file={file}&offset={offset}", shared.base);
        let sent: Result<UploadState, _> = call(
            &shared.client,
            "PUT",
            &path,
            Some(("application/octet-stream", chunk.to_vec())),
            &[(CHUNK_SHA256, &sha)],
            REQUEST_TIMEOUT,
        )
        .await;
        match sent {
            Ok(s) => offset = s.bytes,
            Err((409, e)) if e.contains("resume from") => {
                // The server has another length: ask where to go on.
                let s = upload_state(shared, run).await?;
                offset = if s.bytes <= bytes.len() as u64 { s.bytes } else { 0 };
            }
            Err((status, e)) if status == 0 || status >= 500 => {
                tries += 1;
                if tries > 20 {
                    return Err(e);
                }
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            Err((_, e)) => return Err(e),
        }
        if bytes.is_empty() {
            break;
        }
    }
    Ok(RecordingReport { file, bytes: bytes.len() as u64, sha256: whole })
}

/// Uploads recordings and sends reports in batches until every worker is done.
async fn reporter(shared: Arc<Shared>, mut rx: tokio::sync::mpsc::UnboundedReceiver<Finished>) {
    let mut pending: Vec<Finished> = Vec::new();
    let (up_tx, mut up_rx) = tokio::sync::mpsc::unbounded_channel::<Finished>();
    let uploads = Arc::new(tokio::sync::Semaphore::new(4));
    let mut open = true;
    let mut in_flight = 0usize;
    loop {
        tokio::select! {
            got = rx.recv(), if open => match got {
                Some(mut f) => {
                    if f.lost.load(Ordering::Relaxed) {
                        shared.held().remove(&f.report.id);
                        let _ = std::fs::remove_dir_all(&f.dir);
                        continue;
                    }
                    match f.recording.take() {
                        None => pending.push(f),
                        Some(path) => {
                            in_flight += 1;
                            let (s, tx, permits) = (shared.clone(), up_tx.clone(), uploads.clone());
                            tokio::spawn(async move {
                                let _permit = permits.acquire().await;
                                match upload(&s, f.report.id, &path).await {
                                    Ok(r) => f.report.recording = Some(r),
                                    Err(e) => eprintln!("hssv agent: run {}: upload: {e}", f.report.id),
                                }
                                let _ = tx.send(f);
                            });
                        }
                    }
                }
                None => open = false,
            },
            Some(f) = up_rx.recv(), if in_flight > 0 => {
                in_flight -= 1;
                pending.push(f);
            }
            _ = tokio::time::sleep(REPORT_EVERY), if !pending.is_empty() => {}
        }
        if !pending.is_empty() && (pending.len() >= REPORT_BATCH || !open || rx.is_empty()) {
            send_reports(&shared, &mut pending).await;
        }
        if !open && in_flight == 0 && pending.is_empty() {
            return;
        }
    }
}

/// Sends the pending reports (in bodies below the server's limit); keeps those the server
/// could not be reached for, drops those it took or refused.
async fn send_reports(shared: &Shared, pending: &mut Vec<Finished>) {
    let path = format!("{}/report", shared.base);
    while !pending.is_empty() {
        let mut n = 0;
        let mut size = 0;
        for f in pending.iter() {
            size += serde_json::to_vec(&f.report).map_or(0, |v| v.len());
            if n > 0 && (size > REPORT_BYTES || n >= REPORT_BATCH) {
                break;
            }
            n += 1;
        }
        let batch: Vec<RunReport> = pending[..n].iter().map(|f| f.report.clone()).collect();
        let got: Result<ReportResponse, _> = call(
            &shared.client,
            "POST",
            &path,
            json_body(&ReportRequest { reports: batch }),
            &[],
            REQUEST_TIMEOUT,
        )
        .await;
        match got {
            Ok(r) => {
                for x in &r.refused {
                    eprintln!("hssv agent: run {}: report refused: {}", x.id, x.reason);
                }
                let mut held = shared.held();
                for f in pending.drain(..n) {
                    held.remove(&f.report.id);
                    let _ = std::fs::remove_dir_all(&f.dir);
                }
                drop(held);
                shared.freed.notify_one();
            }
            Err((status, e)) => {
                eprintln!("hssv agent: report: {e}; retrying");
                if status == 401
                    || status == 403
                    || status == 404
                    || shared.stopping.load(Ordering::Relaxed) && status == 0
                {
                    // Nobody will take them (or we are stopping with the server away): the
                    // leases lapse and the server decides.
                    pending.clear();
                    return;
                }
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
        }
    }
}

/// Streams the telemetry of real-time runs up, one request per run every 100 ms.
async fn telemetry(shared: Arc<Shared>, mut rx: tokio::sync::mpsc::Receiver<(i64, String)>) {
    let mut lines: HashMap<i64, String> = HashMap::new();
    let mut tick = tokio::time::interval(TELEMETRY_EVERY);
    loop {
        tokio::select! {
            got = rx.recv() => match got {
                Some((run, frame)) => {
                    let l = lines.entry(run).or_default();
                    l.push_str(&frame);
                    l.push('\n');
                }
                None => return,
            },
            _ = tick.tick() => {
                for (run, body) in lines.drain() {
                    let path = format!("{}/runs/{run}/telemetry", shared.base);
                    let sent = tokio::time::timeout(
                        REQUEST_TIMEOUT,
                        shared.client.send("POST", &path, Some(("application/x-ndjson", body.into_bytes()))),
                    )
                    .await;
                    if let Ok(Ok(r)) = sent
                        && r.status >= 400
                        && r.status != 409
                    {
                        eprintln!("hssv agent: telemetry of run {run}: {}", r.problem());
                    }
                }
            }
        }
    }
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "agent".into())
}
