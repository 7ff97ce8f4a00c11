//! Executing a plan: every sweep point becomes a run (in parallel on the free cores),
//! each recorded to its own MCAP file and judged by the plan's checks. This is what
//! `hssv run` and the server's queue call; it knows nothing of HTTP or SQL.

pub mod conditions;
pub mod csv;
mod error;
pub mod judge;
pub mod merged;
pub mod run;
mod shared;
pub mod stats;

pub use error::{Error, Result};
pub use shared::Shared;

use crate::run::{Discard, RunSpec, Tee};
use plan::{Plan, RecordPolicy};
use record::{Recorder, Results, RunInfo};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sim::engine::Telemetry;
use sim::engine::{Level, Sample};
use sim::metrics::{MetricSettings, StepMetrics};
use sim::verdict::{Check, Verdict, evaluate};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// How to execute a plan.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Folder for the MCAP files; `None` records nothing.
    pub out_dir: Option<PathBuf>,
    /// Folder for one CSV per run (samples and prediction, [`csv`]); `None` writes none.
    pub csv_dir: Option<PathBuf>,
    /// Scenario name and source hash, stored with every run.
    pub scenario: String,
    pub scenario_hash: String,
    /// Worker threads for sweep points (0: one per core).
    pub threads: usize,
    /// Raised to stop the runs early (cancel, abort); they end with verdict `aborted`.
    pub stop: Option<sim::engine::StopFlag>,
    /// Pace simulated runs to wall-clock time (a live demo; rig runs always are).
    pub realtime: bool,
    /// The rig a `rig` run flies (the server's `[rig]`); None: rig runs end in error.
    pub rig: Option<rig::RigConfig>,
    /// Work shared with other runs (resolved files, predictions); None: a cache of this
    /// call alone ([`run_plan`] makes one for its points).
    pub shared: Option<Arc<Shared>>,
    /// What a rig run needs of the tunnel's measured conditions (a session's), when the rig
    /// has a conditions source; None: any conditions.
    pub preconditions: Option<rig::conditions::Preconditions>,
    /// Where the crew's notes come in while the run flies, for its recording's `/notes`
    /// (a session's run flown by the server); None: no notes.
    pub notes: Option<record::NoteInbox>,
    /// Record every run, pass or not, whatever the plan's policy: a remote agent's evidence,
    /// which the server measures again before it stores a pass (docs/verdicts.md).
    pub evidence: bool,
}

/// The result of one run: what was run, what it measured and how it was judged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// Sweep iteration index (0 without a sweep).
    pub index: usize,
    /// Swept values of this point (empty without a sweep).
    pub params: BTreeMap<String, Value>,
    pub verdict: Verdict,
    pub metrics: BTreeMap<String, f64>,
    pub steps: Vec<StepMetrics>,
    pub checks: Vec<Check>,
    /// The MCAP file, when recorded.
    pub artifact: Option<PathBuf>,
    /// The CSV of samples and prediction, when asked for (`csv_dir`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub csv: Option<PathBuf>,
    /// Why the run could not be completed (verdict `error`).
    pub error: Option<String>,
    /// Whose fault `error` is: a rig or folder that cannot be reached is the environment's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_class: Option<model::error::ErrorClass>,
    /// A rig run aborted by the safety layer or the operator (verdict `aborted`): why, and when.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub abort_reason: Option<String>,
    pub seed: u64,
    pub backend: String,
    pub vehicle: String,
    pub controller: String,
    pub controller_hash: String,
    /// The tunnel's conditions the run was flown and predicted at (a rig run with a
    /// conditions source).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conditions: Option<conditions::RunConditions>,
}

/// A whole plan's results: the highest verdict of its runs, and each run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanResult {
    pub verdict: Verdict,
    pub runs: Vec<RunResult>,
    /// Every metric's distribution and every check's pass fraction over the runs (a sweep only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stats: Option<stats::CampaignStats>,
    /// The script's campaign checks judged on `stats`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub campaign_checks: Vec<Check>,
    /// The swept names in the order the script wrote them (`plan::Sweep::names`): how a
    /// table of the runs orders its columns.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub swept: Vec<String>,
}

/// A plan's verdict: the highest of its runs'; with campaign checks those judge instead of
/// the runs' own checks (a Monte Carlo may allow some failing runs), and a run that could
/// not complete (aborted, error) still counts.
pub fn plan_verdict(runs: &[RunResult], campaign_checks: &[Check]) -> Verdict {
    let worst_run = runs.iter().map(|r| r.verdict).max().unwrap_or(Verdict::Error);
    if campaign_checks.is_empty() {
        return worst_run;
    }
    let judged = campaign_checks.iter().map(|c| c.verdict).max().unwrap_or(Verdict::Pass);
    let broken = runs.iter().map(|r| r.verdict).filter(|v| *v >= Verdict::Aborted).max();
    judged.max(broken.unwrap_or(Verdict::Pass))
}

fn params_of(point: &Plan) -> (usize, BTreeMap<String, Value>) {
    point.point.as_ref().map_or((0, BTreeMap::new()), |p| (p.index, p.values.clone()))
}

fn failed(point: &Plan, e: &Error) -> RunResult {
    let (index, params) = params_of(point);
    RunResult {
        index,
        params,
        verdict: Verdict::Error,
        metrics: BTreeMap::new(),
        steps: Vec::new(),
        checks: Vec::new(),
        artifact: None,
        csv: None,
        error: Some(e.to_string()),
        error_class: Some(e.class()),
        abort_reason: None,
        seed: point.config.seed,
        backend: point.config.backend.name().into(),
        vehicle: point.config.vehicle.clone(),
        controller: point.config.controller.clone(),
        controller_hash: String::new(),
        conditions: None,
    }
}

/// The envelope defaults of a run on `vehicle` (its file's `[envelope]`) and, for a rig run,
/// the rig `rig` (its `[rig.limits]` where tighter): docs/model.md §12. What a server judging
/// an agent's report recomputes from the plan.
pub fn envelope_defaults(
    vehicle: &model::vehicle::VehicleConfig,
    rig: Option<&rig::RigConfig>,
) -> plan::EnvelopeDefaults {
    let rig = rig.map(|r| r.limits.envelope());
    plan::EnvelopeDefaults::derive(vehicle.envelope.as_ref(), rig.as_ref())
}

/// Runs one concrete plan (a single point), recording to `opts.out_dir` and publishing
/// live to `live`; a failure becomes a result with verdict `error`, never a panic.
pub fn run_point<T: Telemetry>(point: &Plan, opts: &RunOptions, live: &mut T) -> RunResult {
    match try_run_point(point, opts, live) {
        Ok(r) => r,
        Err(e) => failed(point, &e),
    }
}

fn try_run_point<T: Telemetry>(point: &Plan, opts: &RunOptions, live: &mut T) -> Result<RunResult> {
    let own;
    let shared = match &opts.shared {
        Some(s) => s.as_ref(),
        None => {
            own = Shared::for_plan(1);
            &own
        }
    };
    let mut spec = shared.resolve(point)?;
    spec.stop = opts.stop.clone();
    spec.realtime = opts.realtime;
    spec.rig = opts.rig.clone();
    let on_rig = point.config.backend == plan::Backend::Rig;
    if on_rig && let Some(rig) = &spec.rig {
        // The first part of the pre-run gate: before a recording exists or anything connects.
        rig::gate::check_plan(point, &rig.gate)?;
        rig::gate::check_envelope(point, &envelope_defaults(&spec.vehicle.config, Some(rig)))?;
    }
    // The tunnel as measured: the gate waits for the preconditions, and the predictions are
    // made at the speed and σ of the reading it let the run start on (docs/model.md §14).
    let source = match spec.rig.as_ref().and_then(|r| r.conditions.clone()) {
        Some(cc) if on_rig => {
            let file = (spec.vehicle.config.speed, spec.vehicle.config.sigma);
            let rho = spec.vehicle.config.rho;
            let (client, start) =
                conditions::measured_start(&cc, opts.preconditions.as_ref(), rho, spec.stop.as_ref())?;
            spec.vehicle = conditions::vehicle_at(&spec.vehicle.config, &start)?;
            if spec.stop.is_none() {
                spec.stop = Some(sim::engine::StopFlag::default());
            }
            Some((client, cc, start, file, rho))
        }
        _ => None,
    };
    let (index, params) = params_of(point);
    let prepared = shared.prepared(&spec)?;
    live.prediction(&prepared.prediction);
    let controller_hash = spec.controller.content_hash();
    let policy = match (&opts.out_dir, point.config.record_policy()) {
        (None, _) => RecordPolicy::None,
        // Evidence of a pass: recorded as a kept-only-when-failing run is, and always kept.
        (Some(_), RecordPolicy::None) if opts.evidence => RecordPolicy::Failures,
        (Some(_), p) => p,
    };
    // A rig run is recorded as it flies (a crash keeps the file); a simulated run kept only
    // when it fails is recorded afterwards from its trace, so a passing one costs nothing.
    let live_recording = policy == RecordPolicy::All || (policy == RecordPolicy::Failures && on_rig);
    let started = now_unix_ns();
    // One clock for the live view and the recording: both stamp t with this start.
    live.start(started);
    let mut recorder = match (&opts.out_dir, live_recording) {
        (Some(dir), true) => Some(
            new_recorder(dir, point, opts, &spec, &controller_hash, started)?
                .with_prediction(prepared.prediction.clone()),
        ),
        _ => None,
    };
    let mut events = Events::default();
    let mut measured = None;
    let mut conditions_abort = None;
    let outcome = match source {
        Some((client, cc, start, file, rho)) => {
            let stated = format!(
                "tunnel conditions at the start: {start}; predicted at V = {:.3} m/s, σ = {:.4} (vehicle file: {} m/s, σ = {})",
                start.conditions.speed_m_s, start.sigma, file.0, file.1
            );
            let capacity =
                ((point.timeline.duration_s + 120.0) * 1e3 / cc.period_ms as f64).min(1e6) as usize;
            let sampler =
                rig::conditions::Sampler::start(Some(client), cc, rho, opts.preconditions.clone(), capacity)?;
            let pre = opts.preconditions.as_ref();
            let mut tee;
            let (sink, rec): (&mut dyn Telemetry, _) = match recorder.as_mut() {
                Some(rec) => (live as &mut dyn Telemetry, Some(rec)),
                None if policy == RecordPolicy::Failures => {
                    tee = Tee(&mut events, live);
                    (&mut tee as &mut dyn Telemetry, None)
                }
                None => (live as &mut dyn Telemetry, None),
            };
            let mut c = conditions::Conditioned::new(
                sink,
                rec,
                Some(sampler),
                started,
                point.timeline.duration_s,
                pre,
                spec.stop.clone(),
            );
            c.log(0.0, Level::Info, &stated);
            let o = spec.execute_prepared(&prepared, &mut c);
            measured = Some(c.close(start, file));
            conditions_abort = c.aborted.take();
            o
        }
        None => match recorder.as_mut() {
            Some(rec) => spec.execute_prepared(&prepared, &mut Tee(rec, live)),
            None if policy == RecordPolicy::Failures => {
                spec.execute_prepared(&prepared, &mut Tee(&mut events, live))
            }
            None => spec.execute_prepared(&prepared, live),
        },
    };
    // A run that could not complete leaves no half-written file behind.
    let outcome = match outcome {
        Ok(o) => o,
        Err(e) => {
            if let Some(rec) = recorder {
                discard(rec);
            }
            return Err(e.into());
        }
    };
    let csv = match &opts.csv_dir {
        Some(dir) => Some(csv::write(
            dir,
            &file_stem(point),
            &outcome.trace,
            &outcome.prediction,
            point.config.record_rate_hz,
        )?),
        None => None,
    };
    let set = MetricSettings::spec(spec.vehicle.theta0).with_band(point.timeline.settling);
    let envelope = envelope_defaults(&spec.vehicle.config, on_rig.then_some(spec.rig.as_ref()).flatten());
    let (mut checks, mut verdict) =
        evaluate(point, &envelope, &outcome.metrics, &outcome.trace, &outcome.prediction, &set);
    // The transducer's zero moved during the run: every force the loop used was biased.
    if let Some(d) = outcome.stats.tare_drift.filter(sim::pacer::TareDrift::beyond) {
        if matches!(verdict, Verdict::Pass | Verdict::NotSet | Verdict::Inconclusive) {
            verdict = Verdict::Fail;
        }
        checks.push(Check {
            name: "tare drift".into(),
            kind: "run".into(),
            verdict: Verdict::Fail,
            measured: Some(d.drift_n),
            bound: format!("<= {} N", d.limit_n),
            margin: Some(d.limit_n - d.drift_n),
            message: d.to_string(),
            ..Check::default()
        });
    }
    let error = outcome.stats.stopped_at.map(|t| format!("stopped at {t:.3} s before the end of the run"));
    let abort_reason = match (outcome.stats.tripped, outcome.stats.stopped_at) {
        (Some((t, trip)), _) => {
            Some(format!("{trip} (at {t:.3} s; surfaces commanded to neutral, gust off)"))
        }
        (None, Some(t)) if on_rig => Some(match &conditions_abort {
            Some((_, why)) => format!("{why} (at {t:.3} s; surfaces commanded to neutral, gust off)"),
            None => format!("operator abort at {t:.3} s (surfaces commanded to neutral, gust off)"),
        }),
        _ => None,
    };
    let error = error.or_else(|| abort_reason.clone());
    let ended_at = outcome.stats.stopped_at.or(outcome.stats.tripped.map(|(t, _)| t));
    if let Some(msg) = &error {
        verdict = Verdict::Aborted;
        checks.push(Check {
            name: "run completed".into(),
            kind: "run".into(),
            verdict,
            measured: ended_at,
            bound: format!(">= {} s", point.timeline.duration_s),
            first_failure_s: ended_at,
            message: msg.clone(),
            ..Check::default()
        });
    }
    let keep = opts.evidence || policy.keeps(matches!(verdict, Verdict::Pass | Verdict::NotSet));
    let results = Results::from_values(verdict.name(), &outcome.metrics.values);
    let artifact = match (recorder, &opts.out_dir) {
        (Some(rec), _) if keep => Some(rec.finish(Some(&results))?),
        (Some(rec), _) => {
            discard(rec);
            None
        }
        (None, Some(dir)) if keep => {
            let mut rec = new_recorder(dir, point, opts, &spec, &controller_hash, started)?
                .with_prediction(prepared.prediction.clone());
            rec.replay(&outcome.trace, &events.0);
            Some(rec.finish(Some(&results))?)
        }
        (None, _) => None,
    };
    Ok(RunResult {
        index,
        params,
        verdict,
        metrics: outcome.metrics.values,
        steps: outcome.metrics.steps,
        checks,
        artifact,
        csv,
        error,
        error_class: None,
        abort_reason,
        seed: spec.seed,
        backend: point.config.backend.name().into(),
        vehicle: spec.vehicle.config.name.clone(),
        controller: spec.controller.name.clone(),
        controller_hash,
        conditions: measured,
    })
}

/// The events of a run flown without a recorder (time from the start, level, text), kept
/// in case its recording is made afterwards.
#[derive(Default)]
struct Events(Vec<(f64, Level, String)>);

impl Telemetry for Events {
    fn sample(&mut self, _: &Sample) {}
    fn log(&mut self, t: f64, level: Level, text: &str) {
        self.0.push((t, level, text.to_string()));
    }
    fn event(&mut self, t: f64, text: &str) {
        self.log(t, Level::Info, text);
    }
}

/// Wall-clock time now, ns since the Unix epoch (0 if the clock is before it).
fn now_unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// Opens the recording of `point` in `dir` (`NAME.mcap`, or `NAME-INDEX.mcap` for a sweep point).
fn new_recorder(
    dir: &std::path::Path,
    point: &Plan,
    opts: &RunOptions,
    spec: &RunSpec,
    controller_hash: &str,
    started: u64,
) -> Result<Recorder> {
    let (index, _) = params_of(point);
    let stem = file_stem(point);
    let info = RunInfo {
        scenario: opts.scenario.clone(),
        scenario_hash: opts.scenario_hash.clone(),
        plan_json: serde_json::to_string(point).unwrap_or_default(),
        parameters_json: serde_json::to_string(&point.config.overrides).unwrap_or_default(),
        seed: spec.seed,
        backend: point.config.backend.name().into(),
        controller_id: spec.controller.name.clone(),
        controller_hash: controller_hash.to_string(),
        vehicle: spec.vehicle.config.name.clone(),
        start_unix_ns: started,
        extra: identification_facts(spec, index)?,
    };
    let rec = Recorder::new(dir.join(format!("{stem}.mcap")), &info)?;
    Ok(match &opts.notes {
        Some(inbox) => rec.with_notes(inbox.clone()),
        None => rec,
    })
}

/// Drops a recording that is not kept, its `.part` file with it.
fn discard(rec: Recorder) {
    let part = rec.part_path().to_path_buf();
    drop(rec);
    let _ = std::fs::remove_file(part);
}

/// The `run` metadata beyond the standard keys: the sweep index, the vehicle as flown
/// (TOML, its geometry is what an identification normalises with) and, when the backend
/// knows it, the no-flow zero of the transducer (JSON array of six counts).
fn identification_facts(spec: &RunSpec, index: usize) -> Result<BTreeMap<String, String>> {
    let mut extra = BTreeMap::from([("sweep_index".to_string(), index.to_string())]);
    if let Ok(text) = toml::to_string(&spec.vehicle.config) {
        extra.insert("vehicle_toml".into(), text);
    }
    if let Some(zero) = spec.no_flow_zero()? {
        extra.insert("no_flow_zero_counts".into(), serde_json::to_string(&zero).unwrap_or_default());
    }
    Ok(extra)
}

/// Longest file stem named by a point's swept values; longer ones are named by index.
const MAX_NAMED_STEM: usize = 96;

/// A recording's file stem: the plan's name, and for a sweep point its swept values
/// (`grid-outer_kp=3.0-fin_cl_alpha=3.6`) when they are short and plain, else its index
/// (`grid-0007`).
pub fn file_stem(point: &Plan) -> String {
    let Some(p) = &point.point else { return point.name.clone() };
    let plain = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "._-+".contains(c));
    let parts: Option<Vec<String>> = p
        .values
        .iter()
        .map(|(k, v)| {
            let key = k.rsplit('.').next().unwrap_or(k);
            let value = match v {
                Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            (plain(key) && plain(&value)).then(|| format!("{key}={value}"))
        })
        .collect();
    match parts {
        Some(parts) if !parts.is_empty() => {
            let named = format!("{}-{}", point.name, parts.join("-"));
            if named.len() <= MAX_NAMED_STEM { named } else { format!("{}-{:04}", point.name, p.index) }
        }
        _ => format!("{}-{:04}", point.name, p.index),
    }
}

/// What each point's run would refuse before flying (the point resolved as it flies, with
/// the plan's vehicle and controller files read once, and [`RunSpec::preflight`]: overrides
/// applied, trim, model, discretisation, timing), one message a point, naming the sweep
/// point. The checks depend on the point's content alone, never its seed: points with one
/// [`RunSpec::preflight_key`] (a seed sweep) are checked once.
pub fn preflight_errors(plan: &Plan) -> Vec<String> {
    let shared = Shared::for_plan(0);
    let mut checked: std::collections::HashMap<String, Option<String>> = std::collections::HashMap::new();
    plan.points()
        .iter()
        .filter_map(|p| {
            let e = match shared.resolve(p) {
                Err(e) => e.to_string(),
                Ok(s) => checked
                    .entry(s.preflight_key())
                    .or_insert_with(|| s.preflight().err().map(|e| e.to_string()))
                    .clone()?,
            };
            let which = p.point.as_ref().map(|pt| format!("sweep point {}: ", pt.index)).unwrap_or_default();
            Some(format!("{which}{e}"))
        })
        .collect()
}

/// [`preflight_errors`] as one error listing them, one a line.
pub fn preflight(plan: &Plan) -> Result<()> {
    let errors = preflight_errors(plan);
    if errors.is_empty() {
        return Ok(());
    }
    Err(model::Error::Config(format!("plan '{}' cannot run:\n  {}", plan.name, errors.join("\n  "))).into())
}

/// Applies command-line style settings to a plan before it runs: the backend, the seed,
/// and `name=value` overrides (`value` as JSON, else as a string), each checked by name.
pub fn apply_settings(
    plan: &mut Plan,
    backend: Option<&str>,
    seed: Option<u64>,
    sets: &[String],
) -> Result<()> {
    if let Some(b) = backend {
        plan.config.backend = plan::Backend::parse(b)?;
    }
    let swept = |name: &str| {
        plan.sweep.as_ref().is_some_and(|s| {
            s.axes.iter().any(|a| a.name == name)
                || s.tables.iter().any(|t| t.names.iter().any(|n| n == name))
        })
    };
    if let Some(s) = seed {
        if swept("seed") {
            return Err(model::Error::Config(
                "--seed: the scenario sweeps 'seed' (every point has its own): drop --seed or the sweep"
                    .into(),
            )
            .into());
        }
        plan.config.seed = s;
    }
    for set in sets {
        let (name, text) = set.split_once('=').ok_or_else(|| {
            model::Error::Config(format!("--set {set}: expected name=value, e.g. vehicle.fin_cl_alpha=3.6"))
        })?;
        let (name, text) = (name.trim(), text.trim());
        if swept(name) {
            return Err(model::Error::Config(format!(
                "--set {set}: the scenario sweeps '{name}' (every point has its own value): drop --set or the sweep"
            ))
            .into());
        }
        let value = serde_json::from_str::<Value>(text).unwrap_or_else(|_| Value::String(text.to_string()));
        // `tunnel_speed` as the API takes it: it replaces the plan's tunnel speed.
        if name == "tunnel_speed" {
            let v = value.as_f64().filter(|v| v.is_finite() && *v > 0.0);
            plan.config.tunnel_speed_m_s = Some(v.ok_or_else(|| {
                model::Error::Config(format!("--set {set}: tunnel_speed must be > 0 m/s, got {value}"))
            })?);
            continue;
        }
        plan::check_override(name, &value).map_err(|e| model::Error::Config(format!("--set {set}: {e}")))?;
        if let Some(old) = plan.config.overrides.insert(name.to_string(), value)
            && old != plan.config.overrides[name]
        {
            plan.warnings.push(plan::Violation {
                at: None,
                message: format!("--set {set} replaces the script's set(\"{name}\", {old}): settings given to the command win"),
            });
        }
    }
    Ok(())
}

/// Runs every point of `plan` on `opts.threads` workers; `progress(done, total)` is
/// called after each run. Results come back in sweep order.
pub fn run_plan(plan: &Plan, opts: &RunOptions, progress: &(dyn Fn(usize, usize) + Sync)) -> PlanResult {
    let points = plan.points();
    let total = points.len();
    let threads = match opts.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    }
    .min(total.max(1));
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<RunResult>>> = Mutex::new(vec![None; total]);
    let opts = &RunOptions { shared: Some(opts.shared.clone().unwrap_or_default()), ..opts.clone() };
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                while !stop.load(Ordering::Relaxed) {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(point) = points.get(i) else { break };
                    let r = run_point(point, opts, &mut Discard);
                    if let Ok(mut all) = results.lock() {
                        all[i] = Some(r);
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                }
            });
        }
    });
    let runs: Vec<RunResult> = results.into_inner().unwrap_or_default().into_iter().flatten().collect();
    let mut stats = plan.sweep.is_some().then(|| stats::campaign_stats(&runs));
    let campaign_checks = match &mut stats {
        Some(s) => judge::add_judged(s, &plan.campaign),
        None => Vec::new(),
    };
    let swept = plan.sweep.as_ref().map(plan::Sweep::names).unwrap_or_default();
    PlanResult { verdict: plan_verdict(&runs, &campaign_checks), runs, stats, campaign_checks, swept }
}

#[cfg(test)]
mod file_stem_tests {
    use super::file_stem;
    use plan::{Plan, SweepPoint};
    use serde_json::json;

    fn point(values: &[(&str, serde_json::Value)]) -> Plan {
        let values = values.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
        Plan {
            name: "grid".into(),
            point: Some(SweepPoint { index: 7, values, variant: None }),
            ..Plan::default()
        }
    }

    #[test]
    fn recordings_are_named_by_short_sweep_values_else_by_index() {
        let p = point(&[("controller.outer_kp", json!(3.0)), ("vehicle.fin_cl_alpha", json!(3.6))]);
        assert_eq!(file_stem(&p), "grid-outer_kp=3.0-fin_cl_alpha=3.6");
        assert_eq!(file_stem(&point(&[("gust_hz", json!(0.25))])), "grid-gust_hz=0.25");
        assert_eq!(file_stem(&point(&[("vehicle.iyy", json!({"scale": 1.02}))])), "grid-0007");
        assert_eq!(
            file_stem(&point(&[("seed", json!(u64::MAX >> 1)), ("x", json!("a".repeat(100)))])),
            "grid-0007"
        );
        assert_eq!(file_stem(&Plan { name: "one".into(), ..Plan::default() }), "one");
    }
}
#[cfg(test)]
mod tests;
