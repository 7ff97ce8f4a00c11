//! What a suite run keeps of a case, and how a case's run made by a server becomes what
//! the suite judges: the run's details (`api::RunDetails`) and its recording give the
//! same `regress::Executed` a local run gives, so judging is the runner's one code.

use crate::store::{SuiteCase, SuiteFailure};
use api::RunDetails;
use campaign::RunResult;
use record::Recording;
use regress::{CaseKind, Executed, Job, JobKey, SuiteReport, Trace, finish};
use serde_json::Value;
use sim::verdict::Verdict;
use std::collections::{BTreeMap, HashMap};

/// The runner's verdict of an API verdict (one conversion, the coordinator's crate's).
pub use agents::ends::runner_verdict;

/// A stored part of a run as the runner's type; what does not read back is noted in `unreadable`.
fn read<T: serde::de::DeserializeOwned>(unreadable: &mut Vec<String>, what: &str, v: Value) -> Option<T> {
    match serde_json::from_value(v) {
        Ok(x) => Some(x),
        Err(e) => {
            unreadable.push(format!("{what}: {e}"));
            None
        }
    }
}

/// A run's result from its details; a run that did not end `done`, or whose stored
/// parts do not read back, is an error naming why.
pub fn run_result(job: &Job, run: &RunDetails) -> RunResult {
    let r = &run.run;
    let mut verdict = r.verdict.map_or(Verdict::Error, runner_verdict);
    let mut error = r.error.clone();
    if r.status != api::RunStatus::Done {
        verdict = verdict.max(Verdict::Error);
        let why = error.take().map(|e| format!(": {e}")).unwrap_or_default();
        error = Some(format!("run {} ended {}{why}", r.id, r.status));
    }
    let metrics = run.metrics.iter().filter_map(|(k, v)| v.map(|v| (k.clone(), v))).collect();
    let mut unreadable = Vec::new();
    let params = if r.params.is_null() {
        Some(Default::default())
    } else {
        read(&mut unreadable, "params", r.params.clone())
    };
    let steps = if run.steps.is_null() {
        Some(Vec::new())
    } else {
        read(&mut unreadable, "steps", run.steps.clone())
    };
    let checks = serde_json::to_value(&run.checks).ok().and_then(|v| read(&mut unreadable, "checks", v));
    if !unreadable.is_empty() && error.is_none() {
        verdict = Verdict::Error;
        error =
            Some(format!("run {}: its stored result does not read back ({})", r.id, unreadable.join("; ")));
    }
    let point = job.plan.point.as_ref();
    RunResult {
        index: point.map_or(0, |p| p.index),
        params: params.unwrap_or_default(),
        verdict,
        metrics,
        steps: steps.unwrap_or_default(),
        checks: checks.unwrap_or_default(),
        artifact: None,
        csv: None,
        abort_reason: r.abort_reason.clone(),
        error,
        error_class: r.error_class.map(agents::ends::model_error_class),
        seed: r.seed.and_then(|s| u64::try_from(s).ok()).unwrap_or(job.plan.config.seed),
        backend: r.backend.as_str().to_string(),
        vehicle: r.vehicle.clone(),
        controller: r.controller.clone(),
        controller_hash: r.controller_hash.clone().unwrap_or_default(),
        conditions: None,
    }
}

/// A case's run made by a server, ready to judge: its result from the run's details, its θ
/// trace from the recording (`Err`: why there is none), the linear prediction added here.
pub fn executed(job: &Job, run: &RunDetails, recording: Result<Recording, String>) -> Executed {
    let mut result = run_result(job, run);
    let id = run.run.id;
    let trace = match recording.and_then(|r| Trace::from_recording(&r).map_err(|e| e.to_string())) {
        Ok(t) => t,
        Err(e) => {
            if result.error.is_none() {
                result.verdict = Verdict::Error;
                result.error = Some(format!("run {id}: its recording cannot be read: {e}"));
            }
            Trace::default()
        }
    };
    let mut e = finish(job, result, trace);
    let ms = |t: Option<&String>| t.and_then(|t| crate::clock::parse_time(t).ok());
    e.time_s = match (ms(run.run.started_at.as_ref()), ms(run.run.finished_at.as_ref())) {
        (Some(a), Some(b)) => (b - a).max(0) as f64 / 1000.0,
        _ => 0.0,
    };
    e
}

fn kind_name(k: CaseKind) -> &'static str {
    match k {
        CaseKind::Run => "run",
        CaseKind::Robust => "robust",
        CaseKind::Scenario => "scenario",
    }
}

/// The cases of a judged suite as stored: verdicts, measured metrics, failing metrics with
/// measured, baseline and bound, and the runs (`run_of` maps a job to its run id).
pub fn cases(report: &SuiteReport, run_of: &HashMap<JobKey, i64>) -> Vec<SuiteCase> {
    report
        .cases
        .iter()
        .map(|c| {
            let metrics: BTreeMap<String, f64> = match c.kind {
                CaseKind::Robust => c.robust.iter().map(|r| (r.metric.clone(), r.judged)).collect(),
                _ => c.metrics.iter().filter_map(|m| Some((m.metric.clone(), m.measured?))).collect(),
            };
            let failures = c
                .findings
                .iter()
                .map(|f| SuiteFailure {
                    scenario: c.scenario.clone(),
                    kind: f.kind.label().to_string(),
                    metric: f.metric.clone(),
                    measured: f.measured,
                    baseline: f.baseline,
                    bound: f.tolerance.clone(),
                    message: f.message.clone(),
                })
                .collect();
            SuiteCase {
                name: c.name.clone(),
                scenario: c.scenario.clone(),
                kind: kind_name(c.kind).to_string(),
                verdict: c.verdict.name().to_string(),
                time_s: c.time_s,
                metrics,
                run_ids: c.jobs.iter().filter_map(|k| run_of.get(k).copied()).collect(),
                failures,
            }
        })
        .collect()
}

/// A suite's status from its verdict: `passed`, `failed` or `error`.
pub fn status(report: &SuiteReport) -> api::SuiteOutcome {
    match report.exit_code() {
        0 => api::SuiteOutcome::Passed,
        1 => api::SuiteOutcome::Failed,
        _ => api::SuiteOutcome::Error,
    }
}
