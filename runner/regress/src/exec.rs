//! Executing a suite: every nominal run (each sweep point of each scenario) and every
//! robust run becomes a job; the jobs run on one worker per free core, longest first,
//! each through `campaign::run_point` with the suite's trace collector as live sink.

use super::agreement::{add_linear_fits, linear_prediction};
use super::baseline::Baseline;
use super::robust::robust_points;
use super::suite::Suite;
use super::trace::Trace;
use campaign::{RunOptions, RunResult, Shared, run_point};
use plan::Plan;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// Which run a job is: (scenario, point, robust run), as [`Job::key`] gives it.
pub type JobKey = (usize, usize, Option<usize>);

/// One run to make: which scenario and point, and which robust run (None: the nominal one).
#[derive(Clone, Debug)]
pub struct Job {
    pub scenario: usize,
    pub point: usize,
    pub robust: Option<usize>,
    pub plan: Plan,
}

impl Job {
    /// Which run this is: (scenario, point, robust run).
    pub fn key(&self) -> JobKey {
        (self.scenario, self.point, self.robust)
    }
}

/// The jobs of a suite, and the robust entries that could not be expanded (by scenario, point).
#[derive(Clone, Debug, Default)]
pub struct Jobs {
    pub jobs: Vec<Job>,
    pub robust_errors: BTreeMap<(usize, usize), String>,
}

/// What one job produced.
#[derive(Clone, Debug)]
pub struct Executed {
    pub job: Job,
    pub result: RunResult,
    pub trace: Trace,
    /// The trim pitch θ0, rad (0 when the run could not be resolved).
    pub theta0: f64,
    /// Why the linear prediction is missing, when it is.
    pub linear_error: Option<String>,
    /// Wall-clock time of the run and its predictions, s.
    pub time_s: f64,
}

/// Every job of `suite`: nominal runs, and the robust runs the baseline asks for.
pub fn jobs(suite: &Suite, baseline: &Baseline) -> Jobs {
    let mut out = Jobs::default();
    for (si, s) in suite.scenarios.iter().enumerate() {
        let robust = baseline.scenarios.get(&s.name).and_then(|b| b.robust.as_ref());
        for (pi, plan) in s.points().into_iter().enumerate() {
            if let Some(r) = robust {
                match robust_points(&plan, r) {
                    Ok(plans) => out.jobs.extend(plans.into_iter().enumerate().map(|(ri, plan)| Job {
                        scenario: si,
                        point: pi,
                        robust: Some(ri),
                        plan,
                    })),
                    Err(e) => {
                        out.robust_errors.insert((si, pi), e.to_string());
                    }
                }
            }
            out.jobs.push(Job { scenario: si, point: pi, robust: None, plan });
        }
    }
    out
}

/// Where a job's recording goes under the suite's output folder: one folder per scenario,
/// point and robust run, so no two runs share a file name.
fn job_dir(out: &Path, job: &Job, suite: &Suite) -> PathBuf {
    let name = &suite.scenarios[job.scenario].name;
    let robust = job.robust.map(|r| format!("-robust{r:03}")).unwrap_or_default();
    out.join(format!("{name}-point{:04}{robust}", job.point))
}

fn run_job(job: &Job, suite: &Suite, shared: &Arc<Shared>, out: Option<&Path>) -> Executed {
    let started = Instant::now();
    let s = &suite.scenarios[job.scenario];
    let out_dir = out.map(|o| job_dir(o, job, suite));
    let opts = RunOptions {
        scenario: s.path.display().to_string(),
        scenario_hash: s.hash.clone(),
        threads: 1,
        shared: Some(shared.clone()),
        out_dir: out_dir.filter(|d| std::fs::create_dir_all(d).is_ok()),
        ..RunOptions::default()
    };
    let rate = job.plan.config.record_rate_hz.clamp(1.0, 1000.0);
    let mut trace = Trace::with_capacity((job.plan.duration() * rate) as usize + 2);
    let result = run_point(&job.plan, &opts, &mut trace);
    let mut e = finish(job, result, trace);
    e.time_s = started.elapsed().as_secs_f64();
    e
}

/// Completes a job's run however it was obtained (here, or on a server and read back):
/// the trim pitch, and the linear prediction's fits added to the metrics (`time_s` is
/// left 0 for the caller).
pub fn finish(job: &Job, mut result: RunResult, trace: Trace) -> Executed {
    let (mut theta0, mut linear_error) = (trace.theta.first().copied().unwrap_or(0.0), None);
    if result.error.is_none() {
        match linear_prediction(&job.plan) {
            Ok((t0, prediction)) => {
                theta0 = t0;
                add_linear_fits(&mut result.metrics, &trace, &prediction);
            }
            Err(e) => linear_error = Some(e.to_string()),
        }
    }
    Executed { job: job.clone(), result, trace, theta0, linear_error, time_s: 0.0 }
}

/// Runs every job on `threads` workers (0: one per core), longest first; `progress(done,
/// total)` after each. Results come back in job order. Nothing is recorded.
pub fn execute(
    suite: &Suite,
    jobs: &[Job],
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Vec<Executed> {
    execute_into(suite, jobs, threads, None, progress)
}

/// As [`execute`], recording each job's run under `out` (one folder per job) as its plan's
/// recording policy says. Jobs that share a model and schedule share its prediction.
pub fn execute_into(
    suite: &Suite,
    jobs: &[Job],
    threads: usize,
    out: Option<&Path>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Vec<Executed> {
    let shared = Arc::new(Shared::for_plan(16));
    let total = jobs.len();
    let threads = match threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    }
    .clamp(1, total.max(1));
    let mut order: Vec<usize> = (0..total).collect();
    order.sort_by(|&a, &b| jobs[b].plan.duration().total_cmp(&jobs[a].plan.duration()));
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Executed>>> = Mutex::new(vec![None; total]);
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&i) = order.get(k) else { break };
                    let r = run_job(&jobs[i], suite, &shared, out);
                    if let Ok(mut all) = results.lock() {
                        all[i] = Some(r);
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                }
            });
        }
    });
    results.into_inner().unwrap_or_default().into_iter().flatten().collect()
}
