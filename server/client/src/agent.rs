//! The agent's side of the lease protocol (design decision 7), for `hssv agent`: it registers
//! the agent's simulation slots (and, beside a rig, the rig with its limits), claims runs with
//! a lease by long poll (batched: up to `batch` runs per free slot at once), renews the leases
//! with heartbeats, hands each run to the caller's [`Flyer`] on a worker thread of its kind
//! (simulated slots, one rig worker), streams a real-time run's telemetry up, uploads each
//! recording in checksummed chunks (resuming where the server's copy ends) and reports the
//! ends in batches.
//!
//! Every request has a deadline; a server that does not answer (restart, a cut link) is
//! retried with backoff while the runs go on; reports are kept until the server takes or
//! refuses them (a lease that lapsed meanwhile: the run went to another agent).

use crate::Client;
use api::agents::{
    CHUNK_SHA256, ClaimRequest, ClaimResponse, ClaimedRun, ControlResponse, HeartbeatResponse,
    RecordingReport, RegisterRequest, Registered, ReportRequest, ReportResponse, RigCapability, RunReport,
    UploadState,
};
use serde::de::DeserializeOwned;
use sha2::{Digest, Sha256};
use std::collections::{HashMap, VecDeque};
use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant};

/// What the agent is and how much it takes on.
#[derive(Clone, Debug)]
pub struct AgentOptions {
    /// A name for people.
    pub name: String,
    /// Simulated runs at once (0 with a rig: rig runs only).
    pub slots: usize,
    /// The rig beside this computer, with its limits; its runs go to one rig worker.
    pub rig: Option<RigCapability>,
    /// Runs leased per free slot in one claim.
    pub batch: u32,
    /// Return once no work has come for this long (and nothing is held).
    pub exit_when_idle: Option<Duration>,
    /// Where recordings are written before they are uploaded (one folder per attempt).
    pub work: PathBuf,
}

/// Flies one leased run for the agent, on the agent's worker thread, and shapes its report.
/// The protocol (claims, leases, uploads, reports) is this module's; what a run is and how
/// it is judged are the caller's.
pub trait Flyer: Send + Sync + 'static {
    /// Flies `run` with its recording in `dir`; `stop` is raised when the operator aborts
    /// it (then `cancelled` too), its lease is lost or the agent stops. Returns the report
    /// (its `recording` left `None`: the upload fills it) and the recording to upload.
    fn fly(
        &self,
        run: &ClaimedRun,
        dir: &Path,
        stop: Arc<AtomicBool>,
        cancelled: &AtomicBool,
        telemetry: &TelemetryTx,
    ) -> (RunReport, Option<PathBuf>);
}

/// Where a real-time run's live frames (JSON lines) go up; never waits: a full queue drops.
#[derive(Clone, Debug)]
pub struct TelemetryTx(tokio::sync::mpsc::Sender<(i64, String)>);

impl TelemetryTx {
    /// Queues one frame of `run` for the next telemetry request (dropped when full).
    pub fn send(&self, run: i64, frame: String) {
        let _ = self.0.try_send((run, frame));
    }
}

/// A problem that ends the agent.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// The server answered the registration with a refusal (a bad token, a bad request).
    #[error("the server refused this agent: {0}")]
    Refused(CallError),
    /// A worker thread could not be started.
    #[error("cannot start a worker: {0}")]
    Thread(#[source] std::io::Error),
}

/// Why a request of the protocol failed: no answer (`status` 0: unreachable, timed out)
/// or the server's status and problem.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{message}")]
pub struct CallError {
    pub status: u16,
    pub message: String,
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
/// Live telemetry of a real-time run is sent this often.
const TELEMETRY_EVERY: Duration = Duration::from_millis(100);

/// One leased run on this agent.
struct Held {
    stop: Arc<AtomicBool>,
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
    flyer: Arc<dyn Flyer>,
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
) -> Result<T, CallError> {
    let fail = |status, message| CallError { status, message };
    let sent = tokio::time::timeout(timeout, client.send_with(method, path, headers, body)).await;
    let reply = match sent {
        Err(_) => return Err(fail(0, format!("{method} {path}: no answer within {timeout:?}"))),
        Ok(Err(e)) => return Err(fail(0, e.to_string())),
        Ok(Ok(r)) => r,
    };
    if !(200..300).contains(&reply.status) {
        return Err(fail(reply.status, reply.problem()));
    }
    serde_json::from_slice(&reply.body)
        .map_err(|e| fail(reply.status, format!("{method} {path}: bad answer: {e}")))
}

fn json_body<T: serde::Serialize>(v: &T) -> Option<(&'static str, Vec<u8>)> {
    Some(("application/json", serde_json::to_vec(v).unwrap_or_default()))
}

/// Registers with the server behind `client` and flies what it leases with `flyer` until
/// `stop` completes (a signal) or, with `exit_when_idle`, no work came for that long.
/// A server that does not answer is retried; one that refuses the registration ends it.
pub async fn serve(
    client: Client,
    opts: &AgentOptions,
    flyer: Arc<dyn Flyer>,
    stop: impl Future<Output = ()>,
) -> Result<(), AgentError> {
    let AgentOptions { name, slots, rig, batch, exit_when_idle, work } = opts.clone();
    let req = RegisterRequest { name: name.clone(), sim_slots: slots as u32, rig: rig.clone() };
    let reg: Registered = loop {
        match call(&client, "POST", "/api/v1/agents", json_body(&req), &[], REQUEST_TIMEOUT).await {
            Ok(r) => break r,
            Err(e) if e.status == 0 => {
                eprintln!("hssv agent: {e}; retrying");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
            Err(e) => return Err(AgentError::Refused(e)),
        }
    };
    let base = format!("/api/v1/agents/{}", reg.agent_id);
    println!(
        "agent {} registered as '{name}' ({slots} sim slots{})",
        reg.agent_id,
        match &rig {
            Some(r) => format!(", rig {}", r.name),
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
        flyer,
    });

    let (done_tx, done_rx) = tokio::sync::mpsc::unbounded_channel::<Finished>();
    let (tele_tx, tele_rx) = tokio::sync::mpsc::channel::<(i64, String)>(4096);
    let tele_tx = TelemetryTx(tele_tx);
    let handle = tokio::runtime::Handle::current();
    let mut threads = Vec::new();
    for i in 0..slots {
        let (s, d, w, t) = (shared.clone(), done_tx.clone(), work.clone(), tele_tx.clone());
        threads.push(
            std::thread::Builder::new()
                .name(format!("agent-sim-{i}"))
                .spawn(move || worker(&s, false, &w, &d, &t))
                .map_err(AgentError::Thread)?,
        );
    }
    if rig.is_some() {
        let (s, d, w, t) = (shared.clone(), done_tx.clone(), work.clone(), tele_tx.clone());
        threads.push(
            std::thread::Builder::new()
                .name("agent-rig".into())
                .spawn(move || worker(&s, true, &w, &d, &t))
                .map_err(AgentError::Thread)?,
        );
    }
    drop(done_tx);
    drop(tele_tx);
    let heartbeat =
        tokio::spawn(heartbeats(shared.clone(), Duration::from_millis(reg.heartbeat_ms.max(20) as u64)));
    let control = tokio::spawn(control(shared.clone()));
    let reporter = tokio::spawn(reporter(shared.clone(), done_rx));
    let telemetry = tokio::spawn(telemetry(shared.clone(), tele_rx));

    let capacity = slots * batch as usize;
    let claimed = claims(&shared, capacity, rig.is_some(), exit_when_idle);
    tokio::select! {
        _ = claimed => {}
        _ = stop => eprintln!("hssv agent: stopping; the runs it holds go back when their leases lapse"),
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
        // With an idle limit no poll outlasts it: one sent while runs are held must not keep the
        // agent waiting the whole long poll after the last of them ends.
        let wait_ms = match idle_limit {
            Some(l) if held == 0 => {
                (l.saturating_sub(last_work.elapsed()).as_millis() as u64).min(CLAIM_WAIT_MS)
            }
            Some(l) => (l.as_millis() as u64).min(CLAIM_WAIT_MS),
            None => CLAIM_WAIT_MS,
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
            Err(e) => {
                if matches!(e.status, 401 | 403 | 404) {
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
            Err(e) => eprintln!("hssv agent: heartbeat: {e}"),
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
            Err(e) => {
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

/// One worker thread: takes leased runs of its kind and flies them, one at a time.
fn worker(
    shared: &Shared,
    rig_worker: bool,
    work: &Path,
    done: &tokio::sync::mpsc::UnboundedSender<Finished>,
    tele: &TelemetryTx,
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
        let (report, recording) = shared.flyer.fly(&run, &dir, stop, &cancelled, tele);
        if done.send(Finished { report, recording, lost, dir }).is_err() {
            return;
        }
        shared.freed.notify_one();
    }
}

/// How much of a run's recording the server has.
async fn upload_state(shared: &Shared, run: i64) -> Result<UploadState, String> {
    let path = format!("{}/runs/{run}/recording", shared.base);
    call(&shared.client, "GET", &path, None, &[], REQUEST_TIMEOUT).await.map_err(|e| e.message)
}

/// Uploads a recording in checksummed chunks, resuming where the server's copy ends.
async fn upload(shared: &Shared, run: i64, path: &Path) -> Result<RecordingReport, String> {
    let file = path.file_name().map(|f| f.to_string_lossy().into_owned()).ok_or("no file name")?;
    let bytes = tokio::fs::read(path).await.map_err(|e| format!("{}: {e}", path.display()))?;
    let whole = hex(&Sha256::digest(&bytes));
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
        let sha = hex(&Sha256::digest(chunk));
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
            Err(e) if e.status == 409 && e.message.contains("resume from") => {
                // The server has another length: ask where to go on.
                let s = upload_state(shared, run).await?;
                offset = if s.bytes <= bytes.len() as u64 { s.bytes } else { 0 };
            }
            Err(e) if e.status == 0 || e.status >= 500 => {
                tries += 1;
                if tries > 20 {
                    return Err(e.message);
                }
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            Err(e) => return Err(e.message),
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
            Err(e) => {
                eprintln!("hssv agent: report: {e}; retrying");
                let status = e.status;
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

/// Lower-case hex of `bytes` (the protocol's SHA-256 form).
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
