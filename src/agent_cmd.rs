//! `hssv agent`: flies runs for a server (design decision 7). The lease protocol (claims,
//! heartbeats, resumable uploads, batched reports) is `client::agent`'s; this command reads
//! the arguments and the rig's config and flies each leased run with the runner on the
//! worker thread it is given (a rig run on the runner's real-time thread, exactly as the
//! server would). It holds no HTTP server, database or WebSocket fan-out.

use api::agents::{CheckReport, ClaimedRun, EventReport, MetricReport, RigCapability, RunReport};
use campaign::{RunOptions, run_point};
use client::Client;
use client::agent::{AgentError, AgentOptions, Flyer, TelemetryTx};
use plan::Plan;
use sim::engine::{Level, Sample, StopFlag, Telemetry};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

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
    /// Read the token from this file instead of HSSV_TOKEN (e.g. systemd's LoadCredential=,
    /// `%d/token`), so it is in no process environment.
    #[arg(long, value_name = "FILE")]
    token_file: Option<PathBuf>,
}

/// The longest token file the agent reads, bytes (a token is 40-odd characters).
const TOKEN_FILE_MAX: u64 = 4096;

/// The client of `--server`, with the token of `--token-file` or else of HSSV_TOKEN.
fn client_of(args: &AgentArgs) -> Result<Client, AgentFailure> {
    let setup = |m: String| AgentFailure::Setup(m);
    let Some(path) = &args.token_file else {
        return Client::new(&args.server).map_err(|e| setup(e.to_string()));
    };
    let shown = path.display();
    let len = std::fs::metadata(path).map_err(|e| setup(format!("--token-file {shown}: {e}")))?.len();
    if len > TOKEN_FILE_MAX {
        return Err(setup(format!(
            "--token-file {shown}: {len} bytes is no token (at most {TOKEN_FILE_MAX})"
        )));
    }
    let text = std::fs::read_to_string(path).map_err(|e| setup(format!("--token-file {shown}: {e}")))?;
    let token = text.trim();
    if token.is_empty() || token.contains(char::is_whitespace) {
        return Err(setup(format!("--token-file {shown}: write the token alone on one line")));
    }
    Client::with_token(&args.server, token).map_err(|e| setup(e.to_string()))
}

/// Live telemetry of a real-time run: at most this rate.
const TELEMETRY_HZ: f64 = 50.0;
/// Distinct seed-free preparations an agent keeps (as the server's queue does).
const SHARED_PREPARED: usize = 16;

/// A problem that ends the agent.
#[derive(Debug, thiserror::Error)]
pub enum AgentFailure {
    /// The arguments or the rig's config cannot be used.
    #[error("{0}")]
    Setup(String),
    /// The protocol ended it (the server refused the agent, a thread did not start).
    #[error(transparent)]
    Agent(#[from] AgentError),
}

/// Bad arguments or a refusal are the input's (exit 2); a thread that does not start is the
/// environment's (exit 3).
impl From<AgentFailure> for crate::exit::CommandError {
    fn from(e: AgentFailure) -> Self {
        match e {
            AgentFailure::Setup(m) => Self::Input(m),
            AgentFailure::Agent(AgentError::Refused(c)) => {
                Self::answer(c.status, format!("the server refused this agent: {c}"))
            }
            AgentFailure::Agent(e @ AgentError::Thread(_)) => Self::Environment(e.to_string()),
        }
    }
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
    let client = client_of(args)?;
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
    let work = match &args.work_dir {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("hssv-agent-{}", std::process::id())),
    };
    std::fs::create_dir_all(&work).map_err(|e| AgentFailure::Setup(format!("{}: {e}", work.display())))?;
    let opts = AgentOptions {
        name: args.name.clone().unwrap_or_else(host_name),
        slots,
        rig: rig.as_ref().map(|(n, c)| RigCapability {
            name: n.clone(),
            limits: serde_json::to_value(&c.limits).unwrap_or_default(),
        }),
        batch: args.batch,
        exit_when_idle: args.exit_when_idle.map(Duration::from_secs_f64),
        work: work.clone(),
    };
    let flyer = Runner {
        rig: rig.map(|(_, c)| c),
        prepared: Arc::new(campaign::Shared::long_lived(SHARED_PREPARED)),
    };
    let served = client::agent::serve(client, &opts, Arc::new(flyer), server::shutdown_signal()).await;
    let _ = std::fs::remove_dir_all(&work);
    Ok(served?)
}

/// Flies leased runs with the runner, as the server's own workers do.
struct Runner {
    /// The rig beside this computer (for the rig's runs).
    rig: Option<rig::RigConfig>,
    /// The seed-free work of runs (predictions, models, files) shared by content key, as the
    /// server's own workers share it: a seed sweep flies one prediction per agent.
    prepared: Arc<campaign::Shared>,
}

impl Flyer for Runner {
    fn fly(
        &self,
        run: &ClaimedRun,
        dir: &Path,
        stop: StopFlag,
        cancelled: &AtomicBool,
        telemetry: &TelemetryTx,
    ) -> (RunReport, Option<PathBuf>) {
        let rig = if run.backend == "rig" { self.rig.clone() } else { None };
        fly(run, dir, stop, cancelled, rig, telemetry, &self.prepared)
    }
}

/// The telemetry of one run: the loop's markers for the report, and for a real-time run
/// its samples (at most [`TELEMETRY_HZ`]) streamed up. Never waits: a full channel drops.
struct Sink {
    run: i64,
    stream: bool,
    next_t: f64,
    events: Vec<(f64, Level, String)>,
    tx: TelemetryTx,
}

impl Telemetry for Sink {
    fn sample(&mut self, s: &Sample) {
        if !self.stream || s.t < self.next_t {
            return;
        }
        self.next_t = s.t + 1.0 / TELEMETRY_HZ;
        self.tx.send(self.run, server::live::Hub::sample_frame(self.run, s, server::clock::now_us()));
    }

    fn event(&mut self, t: f64, text: &str) {
        self.log(t, Level::Info, text);
    }

    fn log(&mut self, t: f64, level: Level, text: &str) {
        self.events.push((t, level, text.to_string()));
        if self.stream {
            let f = serde_json::json!({"type": "event", "run": self.run, "t": t, "message": text});
            self.tx.send(self.run, f.to_string());
        }
    }

    fn abort(&mut self, t: f64, reason: &str) {
        self.events.push((t, Level::Error, reason.to_string()));
        let f = serde_json::json!({"type": "abort", "run": self.run, "reason": reason, "t": t});
        self.tx.send(self.run, f.to_string());
    }

    /// A real-time loop's timing (about once a second), for viewers; the server adds the
    /// limits it is read against.
    fn timing(&mut self, t: f64, timing: &sim::pacer::LoopTiming) {
        if !self.stream {
            return;
        }
        let msg = server::live::loop_timing_message(self.run, t, timing, None);
        if let Ok(text) = serde_json::to_string(&msg) {
            self.tx.send(self.run, text);
        }
    }
}

/// The session's preconditions the server sent with a run, as the gate reads them
/// (docs/sessions.md); a set the gate refuses ends the run in error naming it.
fn preconditions(run: &ClaimedRun) -> Result<Option<rig::conditions::Preconditions>, String> {
    let Some(p) = &run.preconditions else { return Ok(None) };
    let text = serde_json::to_string(p).map_err(|e| format!("the run's preconditions: {e}"))?;
    let pre: rig::conditions::Preconditions =
        serde_json::from_str(&text).map_err(|e| format!("the run's preconditions: {e}"))?;
    pre.validate().map_err(|e| format!("the run's preconditions: {e}"))?;
    Ok(Some(pre))
}

/// Flies one run as the server's own workers do and shapes its report.
fn fly(
    run: &ClaimedRun,
    dir: &Path,
    stop: StopFlag,
    cancelled: &AtomicBool,
    rig: Option<rig::RigConfig>,
    tele: &TelemetryTx,
    prepared: &Arc<campaign::Shared>,
) -> (RunReport, Option<PathBuf>) {
    let stream = run.realtime || run.backend == "rig";
    let mut sink = Sink { run: run.id, stream, next_t: 0.0, events: Vec::new(), tx: tele.clone() };
    let outcome = Plan::from_json(&run.plan_json)
        .map_err(|e| format!("the plan cannot be read: {e}"))
        .and_then(|p| std::fs::create_dir_all(dir).map(|()| p).map_err(|e| format!("{}: {e}", dir.display())))
        .and_then(|p| preconditions(run).map(|pre| (p, pre)))
        .map(|(plan, preconditions)| {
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
                preconditions,
                notes: None,
                // The server stores a pass only with the recording it measured again.
                evidence: true,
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
        error_class: f.error_class,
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
                measured: c.measured.filter(|m| m.is_finite()),
                first_failure_s: c.first_failure_s.filter(|m| m.is_finite()),
                ..c
            })
            .collect(),
        events: f
            .events
            .into_iter()
            .map(|e| EventReport { at: e.at, t_s: e.t_s, kind: e.kind, message: e.message, level: e.level })
            .collect(),
        recording: None,
        conditions: f.conditions.as_ref().map(server::views::measured),
        finished_at: at,
    };
    (report, recording)
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "agent".into())
}
