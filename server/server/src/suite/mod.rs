//! The regression suite in the server: the configured suite (`[schedule]`)
//! runs when the schedule fires or `POST /api/v1/suites` asks. Each case is submitted to
//! the queue as an ordinary run of its compiled plan (so it is in the history and the
//! trends and has a recording), linked to the suite run; when all have ended, their
//! results and recordings are judged by `regress` against the baseline — the
//! same code as `hssv regress` — and the suite run is stored with its cases and failures.
//! One suite runs at a time.

mod cases;
pub mod remote;

pub use cases::{cases, executed, run_result, runner_verdict, status};

use crate::App;
use crate::config::ScheduleConfig;
use crate::error::{ApiError, ApiResult};
use crate::store::SuiteResult;
use crate::submission::submit;
use api::{InlineRunRequest, RunRequest};
use regress::{Baseline, Executed, Job, JobKey, Suite, html, jobs, judge, junit};
use std::collections::HashMap;
use std::path::Path;
use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant};

/// How often a suite looks at its runs while they run.
const POLL: Duration = Duration::from_millis(50);

/// What stops a suite run (or a run of one through a server); each keeps its source.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    /// The suite folder or its baseline does not load.
    #[error(transparent)]
    Load(#[from] model::Error),
    #[error("{path}: {source}")]
    Source { path: String, source: std::io::Error },
    #[error("{scenario}: the plan: {source}")]
    Plan { scenario: String, source: serde_json::Error },
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    #[error(transparent)]
    Client(#[from] crate::client::ClientError),
    /// The server answered a request with a problem.
    #[error("{what}: {problem}")]
    Refused { what: String, problem: String },
    #[error("{what}: {source}")]
    Io { what: String, source: std::io::Error },
    #[error("{what} failed: {source}")]
    Task { what: String, source: tokio::task::JoinError },
    #[error("run {0} disappeared")]
    Gone(i64),
}

/// The command line reports a suite error as its message.
impl From<SuiteError> for String {
    fn from(e: SuiteError) -> Self {
        e.to_string()
    }
}

/// The suite run in progress, if any.
#[derive(Debug, Default)]
pub struct Suites {
    running: Mutex<Option<i64>>,
}

impl Suites {
    /// The id of the suite run in progress.
    pub fn running(&self) -> Option<i64> {
        *self.running.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn set(&self, id: Option<i64>) {
        *self.running.lock().unwrap_or_else(PoisonError::into_inner) = id;
    }
}

/// Starts the configured suite in the background (`trigger`: `schedule` or `manual`);
/// returns the new suite run's id. 409 when none is configured or one is running.
pub async fn start(app: &App, trigger: &str, scheduled_at: Option<i64>) -> ApiResult<i64> {
    let sched = app.config.schedule.clone().ok_or_else(|| {
        ApiError::conflict(
            "no_suite",
            "no suite is configured: add a [schedule] section to the server's config file",
        )
    })?;
    let name = sched.suite.file_name().map_or_else(|| "suite".into(), |n| n.to_string_lossy().into_owned());
    {
        let mut running = app.suites.running.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(other) = *running {
            let which = if other > 0 { format!("suite run {other} is") } else { "a suite run is".into() };
            return Err(ApiError::conflict(
                "suite_running",
                format!("{which} still running; one runs at a time"),
            ));
        }
        // Claimed before the await so two triggers cannot both start; the id follows.
        *running = Some(0);
    }
    let id = match app.store.create_suite(&name, trigger, scheduled_at, app.clock.now_ms()).await {
        Ok(id) => id,
        Err(e) => {
            app.suites.set(None);
            return Err(e.into());
        }
    };
    app.suites.set(Some(id));
    let app = app.clone();
    tokio::spawn(async move {
        let (result, hash) = run(&app, id, &sched).await;
        let config = app.config.promotion.clone();
        let standing = {
            let name = name.clone();
            tokio::task::spawn_blocking(move || {
                crate::verification::standing(&config, &name, hash.as_deref())
            })
            .await
            .unwrap_or_else(|e| crate::verification::Standing {
                content_hash: None,
                promotes: false,
                note: Some(format!("judging the suite's standing failed: {e}")),
            })
        };
        if let Err(e) = app.store.finish_suite(id, &result).await {
            eprintln!("hssv serve: suite run {id}: {e}");
        } else if let Err(e) =
            crate::promotion::suite_finished(&app, id, &name, &result.status, &standing).await
        {
            eprintln!("hssv serve: suite run {id}: controller states: {e}");
        }
        app.suites.set(None);
    });
    Ok(id)
}

/// A suite run that could not run at all.
fn failed(app: &App, message: String) -> SuiteResult {
    SuiteResult {
        status: "error".into(),
        cases: Vec::new(),
        error: Some(message),
        finished_at: app.clock.now_ms(),
    }
}

/// Flies and judges the configured suite; its result, and the content hash of the scenarios
/// and baseline it loaded (None when they did not load).
async fn run(app: &App, id: i64, sched: &ScheduleConfig) -> (SuiteResult, Option<String>) {
    let started = Instant::now();
    let (dir, path) = (sched.suite.clone(), sched.baseline_path());
    let loaded = tokio::task::spawn_blocking(move || -> Result<_, SuiteError> {
        let hash = regress::content_hash(&dir, &path)?;
        let suite = Suite::load(&dir)?;
        let baseline = Baseline::load(&path)?;
        let jobs = jobs(&suite, &baseline);
        Ok((suite, baseline, path, jobs, hash))
    })
    .await;
    let (suite, baseline, path, jobs, hash) = match loaded {
        Ok(Ok(x)) => x,
        Ok(Err(e)) => return (failed(app, e.to_string()), None),
        Err(e) => return (failed(app, format!("loading the suite failed: {e}")), None),
    };
    let hash = Some(hash);
    let (runs, run_of) = match obtain(app, id, &suite, &jobs.jobs).await {
        Ok(x) => x,
        Err(e) => return (failed(app, e.to_string()), hash),
    };
    let report_dir = sched.report.clone();
    let judged = tokio::task::spawn_blocking(move || {
        let mut report = judge(&suite, &baseline, &path, &jobs, &runs);
        report.time_s = started.elapsed().as_secs_f64();
        if let Some(dir) = report_dir {
            write_reports(&dir, id, &report);
        }
        report
    })
    .await;
    let result = match judged {
        Ok(report) => SuiteResult {
            status: status(&report).as_str().into(),
            cases: cases(&report, &run_of),
            error: None,
            finished_at: app.clock.now_ms(),
        },
        Err(e) => failed(app, format!("judging the suite failed: {e}")),
    };
    (result, hash)
}

fn write_reports(dir: &Path, id: i64, report: &regress::SuiteReport) {
    for (file, text) in [
        (format!("suite-{id}.junit.xml"), junit::render(report)),
        (format!("suite-{id}.html"), html::render(report)),
    ] {
        if let Err(e) = std::fs::write(dir.join(&file), text) {
            eprintln!("hssv serve: suite run {id}: writing {}: {e}", dir.join(file).display());
        }
    }
}

/// The run a job becomes: its compiled plan, stored with the scenario's source (read again
/// from the suite folder) as provenance, under the scenario's name — `NAME.robust` for a
/// robust run, so the perturbed runs do not mix into the scenario's trend.
pub fn case_request(suite: &Suite, job: &Job) -> Result<InlineRunRequest, SuiteError> {
    let s = &suite.scenarios[job.scenario];
    let source = std::fs::read_to_string(&s.path)
        .map_err(|source| SuiteError::Source { path: s.path.display().to_string(), source })?;
    let plan = serde_json::to_value(&job.plan)
        .map_err(|source| SuiteError::Plan { scenario: s.name.clone(), source })?;
    let name = if job.robust.is_some() { format!("{}.robust", s.name) } else { s.name.clone() };
    Ok(InlineRunRequest { source, name: Some(name), plan: Some(plan), ..InlineRunRequest::default() })
}

/// Submits every job to the queue, waits for all, and reads each back for judging.
async fn obtain(
    app: &App,
    id: i64,
    suite: &Suite,
    jobs: &[Job],
) -> Result<(Vec<Executed>, HashMap<JobKey, i64>), SuiteError> {
    let mut run_of = HashMap::new();
    let mut out = Vec::new();
    for job in jobs {
        let submitted = match case_request(suite, job) {
            Ok(req) => submit(app, RunRequest::Inline(req)).await.map_err(|e| e.message),
            Err(e) => Err(e.to_string()),
        };
        match submitted.map(|v| v.runs.first().map(|r| r.id)) {
            Ok(Some(run)) => {
                run_of.insert(job.key(), run);
            }
            Ok(None) => out.push(remote::refused(job, "the server created no run".into())),
            Err(e) => out.push(remote::refused(job, e)),
        }
    }
    let ids: Vec<i64> = run_of.values().copied().collect();
    app.store.link_suite_runs(id, &ids).await?;
    // Each run is read back as soon as it has ended, on a blocking thread, while the
    // later ones still run (the recordings' JSON is most of the cost).
    let mut reading = Vec::new();
    for job in jobs {
        let Some(&run) = run_of.get(&job.key()) else { continue };
        while !app.store.run(run).await?.is_none_or(|r| r.status().is_final()) {
            tokio::time::sleep(POLL).await;
        }
        let v = crate::views::run_details(&app.store, run).await?.ok_or(SuiteError::Gone(run))?;
        let artifacts = app.store.artifacts(run).await?;
        let file =
            artifacts.into_iter().rev().find(|a| a.kind == "mcap").map(|a| app.config.data.join(a.path));
        let job = job.clone();
        reading.push((
            run,
            tokio::task::spawn_blocking(move || {
                let rec = match file {
                    Some(path) => record::read(path).map_err(|e| e.to_string()),
                    None => Err("the run left no recording".into()),
                };
                executed(&job, &v, rec)
            }),
        ));
    }
    for (run, task) in reading {
        out.push(
            task.await.map_err(|source| SuiteError::Task { what: format!("reading run {run}"), source })?,
        );
    }
    Ok((out, run_of))
}
