//! What the server makes of an agent's report before it stores it: every number and time
//! bounded, every check of the plan present and judged again against the plan's own bound,
//! and the run's verdict recomputed from the checks with the loop's own fold
//! (`sim::verdict::run_verdict`). An agent can make a run fail; it cannot make it pass.

use api::agents::{CheckReport, RunReport};
use api::{RunStatus, Verdict};
use plan::{Comparison, EnvelopeDefaults, Plan, SignalBound};
use sim::envelope::Measure;
use std::collections::HashSet;

/// Largest magnitude of a reported number (a metric, a measured value, a margin, a bound).
pub const NUMBER_MAX: f64 = 1e12;
/// Most metrics, checks and events one report may carry.
pub const METRICS_MAX: usize = 1024;
pub const CHECKS_MAX: usize = 1024;
pub const EVENTS_MAX: usize = 65_536;
/// Longest name and message, bytes.
pub const NAME_MAX: usize = 512;
pub const TEXT_MAX: usize = 8192;

/// When a report's times may lie: from the lease's start to now, each widened by one lease
/// for the skew between the agent's clock and the server's, ms since the epoch.
#[derive(Clone, Copy, Debug)]
pub struct Window {
    pub from_ms: i64,
    pub to_ms: i64,
}

/// A report that may be stored: the verdict to store and, when it differs from the agent's,
/// why (for a warning event), and the checks with the plan's bounds as their evidence.
#[derive(Debug)]
pub struct Judged {
    pub verdict: Verdict,
    pub overruled: Option<String>,
    pub checks: Vec<CheckReport>,
}

/// Judges one report against the run's plan; the reason it is refused, naming the field and
/// the value.
///
/// `envelope` is the run's envelope before the script's change, derived by the server from the
/// plan's vehicle file and, for a rig run, its own rig limits ([`campaign::envelope_defaults`]):
/// the reported envelope checks are judged against it, never against the agent's bounds.
pub fn judge(
    r: &RunReport,
    plan: &Plan,
    envelope: &EnvelopeDefaults,
    window: Window,
) -> Result<Judged, String> {
    bounded(r, plan, window)?;
    let mut checks = r.checks.clone();
    let reported = r.verdict;
    let floor = match r.status {
        RunStatus::Done => match reported {
            None => return Err("a done run needs its verdict (verdict is null)".into()),
            // A run that could not be judged carries no checks of its own.
            Some(v @ (Verdict::Error | Verdict::Aborted)) => v,
            Some(_) => {
                plan_checks(plan, &mut checks)?;
                Verdict::Pass
            }
        },
        // A run that did not fly to its end is at best aborted.
        _ => Verdict::Aborted,
    };
    for c in &checks[plan_check_count(plan, &checks)..] {
        if c.kind != "envelope" || sim::envelope::limit_of(&c.name).is_none() {
            extra_check(c)?;
        }
    }
    let checks = envelope_checks(r, plan, envelope, checks);
    let from_checks =
        api_verdict(sim::verdict::run_verdict(checks.iter().map(|c| runner_verdict(c.verdict))));
    let verdict = [reported.unwrap_or(floor), floor, from_checks].into_iter().max().unwrap_or(Verdict::Error);
    let overruled = reported.filter(|v| *v < verdict).map(|v| {
        format!("the agent reported verdict {v}; the server judged {verdict} from the checks and the plan")
    });
    Ok(Judged { verdict, overruled, checks })
}

fn runner_verdict(v: Verdict) -> sim::verdict::Verdict {
    crate::ends::runner_verdict(v)
}

fn api_verdict(v: sim::verdict::Verdict) -> Verdict {
    Verdict::parse(v.name()).unwrap_or(Verdict::Error)
}

/// How many of the leading checks are the plan's (all of them, once [`plan_checks`] passed;
/// fewer for a run that could not be judged).
fn plan_check_count(plan: &Plan, checks: &[CheckReport]) -> usize {
    let n = plan.expectations.len() + plan.assertions.len();
    checks.iter().take(n).take_while(|c| matches!(c.kind.as_str(), "metric" | "report" | "assertion")).count()
}

/// Every number finite and within [`NUMBER_MAX`], every time inside the lease, no duplicate
/// metric, lists and texts within their limits.
fn bounded(r: &RunReport, plan: &Plan, w: Window) -> Result<(), String> {
    let count = |what: &str, n: usize, max: usize| {
        if n > max { Err(format!("{what}: {n} entries, at most {max}")) } else { Ok(()) }
    };
    count("metrics", r.metrics.len(), METRICS_MAX)?;
    count("checks", r.checks.len(), CHECKS_MAX)?;
    count("events", r.events.len(), EVENTS_MAX)?;
    let time = |what: String, at: i64| {
        if (w.from_ms..=w.to_ms).contains(&at) {
            Ok(())
        } else {
            Err(format!(
                "{what} is {at} ms since the epoch, outside the run's lease ({} to {} ms)",
                w.from_ms, w.to_ms
            ))
        }
    };
    time("finished_at".into(), r.finished_at)?;
    let number = |what: &dyn Fn() -> String, x: Option<f64>| match x {
        Some(v) if !v.is_finite() || v.abs() > NUMBER_MAX => {
            Err(format!("{} is {v}: a reported number must be finite and within ±{NUMBER_MAX:e}", what()))
        }
        _ => Ok(()),
    };
    // Run time: a little before the start (pre-run markers) to a little after the end.
    let run_s = plan.duration();
    let run_time = |what: &dyn Fn() -> String, t: Option<f64>| match t {
        Some(t) if !(t.is_finite() && (-60.0..=run_s + 60.0).contains(&t)) => {
            Err(format!("{} is {t} s: outside the run's {run_s} s (±60 s)", what()))
        }
        _ => Ok(()),
    };
    let text = |what: &dyn Fn() -> String, s: &str, max: usize| {
        if s.len() > max {
            Err(format!("{} is {} bytes long, at most {max}", what(), s.len()))
        } else {
            Ok(())
        }
    };
    if let Some(e) = &r.error {
        text(&|| "error".into(), e, TEXT_MAX)?;
    }
    if let Some(seed) = r.seed
        && seed < 0
    {
        return Err(format!("seed is {seed}: a seed is not negative"));
    }
    let mut names = HashSet::with_capacity(r.metrics.len());
    for (i, m) in r.metrics.iter().enumerate() {
        text(&|| format!("metrics[{i}].name"), &m.name, NAME_MAX)?;
        if !names.insert(m.name.as_str()) {
            return Err(format!("metrics[{i}]: metric '{}' is reported twice", m.name));
        }
        number(&|| format!("metric '{}'", m.name), m.value)?;
    }
    for (i, c) in r.checks.iter().enumerate() {
        text(&|| format!("checks[{i}].name"), &c.name, NAME_MAX)?;
        text(&|| format!("checks[{i}].message"), &c.message, TEXT_MAX)?;
        number(&|| format!("checks[{i}].measured ('{}')", c.name), c.measured)?;
        number(&|| format!("checks[{i}].margin ('{}')", c.name), c.margin)?;
        number(&|| format!("checks[{i}].limit.value ('{}')", c.name), c.limit.as_ref().map(|l| l.value))?;
        number(
            &|| format!("checks[{i}].limit.tolerance ('{}')", c.name),
            c.limit.as_ref().and_then(|l| l.tolerance),
        )?;
        run_time(&|| format!("checks[{i}].first_failure_s ('{}')", c.name), c.first_failure_s)?;
        run_time(&|| format!("checks[{i}].step.t_s ('{}')", c.name), c.step.map(|s| s.t_s))?;
        if let Some(s) = c.step
            && s.index as usize >= plan.timeline.steps.len()
        {
            return Err(format!(
                "checks[{i}].step.index is {}: the plan has {} step(s)",
                s.index,
                plan.timeline.steps.len()
            ));
        }
    }
    for (i, e) in r.events.iter().enumerate() {
        time(format!("events[{i}].at"), e.at)?;
        run_time(&|| format!("events[{i}].t_s"), e.t_s)?;
        text(&|| format!("events[{i}].message"), &e.message, TEXT_MAX)?;
    }
    Ok(())
}

/// The plan's expectations, then its assertions, each present in order with the plan's
/// name, kind and bound, and a verdict no better than its measured value earns against the
/// plan's bound. The plan's bounds replace the reported ones as the stored evidence.
fn plan_checks(plan: &Plan, checks: &mut [CheckReport]) -> Result<(), String> {
    let want = plan.expectations.len() + plan.assertions.len();
    if checks.len() < want {
        return Err(format!(
            "the plan has {} expectation(s) and {} assertion(s); the report has {} check(s)",
            plan.expectations.len(),
            plan.assertions.len(),
            checks.len()
        ));
    }
    for (i, (e, c)) in plan.expectations.iter().zip(checks.iter_mut()).enumerate() {
        let report = e.comparison == Comparison::Report;
        let (name, kind) = (e.to_string(), if report { "report" } else { "metric" });
        let bound = if report { String::new() } else { e.comparison.to_string() };
        if c.name != name || c.kind != kind || c.bound != bound {
            return Err(format!(
                "checks[{i}] is {} '{}' (bound '{}'); the plan's expectation {i} is {kind} '{name}' (bound '{bound}')",
                c.kind, c.name, c.bound
            ));
        }
        let earned = if report {
            Verdict::NotSet
        } else {
            match c.measured {
                Some(v) => pass_or_fail(e.comparison.holds(v)),
                // A step that never settled has an unbounded settling time.
                None if e.metric == "settling_time_s_max" => pass_or_fail(e.comparison.holds(f64::INFINITY)),
                None => Verdict::Inconclusive,
            }
        };
        not_better(i, c, earned)?;
        let unit = plan::metric_info(&e.metric).map_or("", |m| m.unit);
        c.limit = e.comparison.limit(unit).as_ref().map(crate::ends::check_limit);
        c.margin = c.measured.and_then(|v| e.comparison.margin(v));
        c.bound_from = (!report).then_some(api::BoundFrom::Script);
    }
    let n = plan.expectations.len();
    for (j, (a, c)) in plan.assertions.iter().zip(checks[n..].iter_mut()).enumerate() {
        let i = n + j;
        let unit = if a.signal == plan::Signal::Q { "deg/s" } else { "deg" };
        let limit_deg = a.bound.value.to_degrees();
        let bound = format!("{} {} {unit}", a.bound.op.name(), plan::bound_text(limit_deg));
        let name = format!("{} {bound}", a.signal.name());
        if c.kind != "assertion" || c.bound != bound || !c.name.starts_with(&name) {
            return Err(format!(
                "checks[{i}] is {} '{}' (bound '{}'); the plan's assertion {j} is '{name} …' (bound '{bound}')",
                c.kind, c.name, c.bound
            ));
        }
        let deg = SignalBound { op: a.bound.op, value: limit_deg };
        let earned = match c.measured {
            Some(worst) => pass_or_fail(deg.holds(worst)),
            None => Verdict::Inconclusive,
        };
        not_better(i, c, earned)?;
        c.limit = Some(api::CheckLimit {
            op: a.bound.op.name().into(),
            value: limit_deg,
            unit: unit.into(),
            tolerance: None,
            tolerance_unit: None,
        });
        c.margin = c.measured.map(|w| if a.bound.is_upper() { limit_deg - w } else { w - limit_deg });
        c.bound_from = Some(api::BoundFrom::Script);
    }
    Ok(())
}

fn pass_or_fail(holds: bool) -> Verdict {
    if holds { Verdict::Pass } else { Verdict::Fail }
}

/// A check may say worse than it earned (a step that did not settle), never better.
fn not_better(i: usize, c: &CheckReport, earned: Verdict) -> Result<(), String> {
    if c.verdict < earned {
        return Err(format!(
            "checks[{i}] '{}' says {} but measured {} against {} is {earned}",
            c.name,
            c.verdict,
            c.measured.map_or_else(|| "nothing".to_string(), |v| v.to_string()),
            if c.bound.is_empty() { "no bound" } else { &c.bound },
        ));
    }
    Ok(())
}

/// The envelope checks of the run, derived by the server for every report whatever the agent
/// sent (docs/verdicts.md): each limit that applies to the plan, bounded by the envelope the
/// server derives ([`campaign::envelope_defaults`] with the script's change), measured from the
/// report's metrics and per-step metrics and, where the agent sent that check, its measured value
/// too (the worse of the two). A limit with nothing measured is inconclusive, saying what is
/// missing; a verdict the agent judged worse stands. The agent's own envelope checks of those
/// limits are replaced; the result follows the plan's checks, before the agent's others.
fn envelope_checks(
    r: &RunReport,
    plan: &Plan,
    defaults: &EnvelopeDefaults,
    checks: Vec<CheckReport>,
) -> Vec<CheckReport> {
    if r.verdict == Some(Verdict::Error) {
        // A run that could not be made or judged: nothing to measure, and no verdict is worse.
        return checks;
    }
    let known = |c: &CheckReport| {
        c.kind == "envelope" && (c.name == "envelope" || sim::envelope::limit_of(&c.name).is_some())
    };
    let reported = |l: &plan::EnvelopeLimit| {
        checks.iter().find(|c| c.kind == "envelope" && sim::envelope::limit_of(&c.name) == Some(l))
    };
    let values: std::collections::BTreeMap<String, f64> =
        r.metrics.iter().filter_map(|m| Some((m.name.clone(), m.value?))).collect();
    let steps = reported_steps(r, plan);
    let derived = sim::envelope::judge(plan, defaults, |l, _| {
        let from_metrics = match (&steps, l.per_step()) {
            (Err(why), true) => Err(why.clone()),
            (steps, _) => {
                sim::envelope::measure_reported(l, &values, steps.as_ref().ok().and_then(|s| s.as_deref()))
                    .map_err(|e| e.to_string())
            }
        };
        let from_check = reported(l).and_then(|c| {
            Some(sim::envelope::Measure {
                value: c.measured.filter(|v| v.is_finite())?,
                step: c.step.map(|s| sim::check::StepRef { index: s.index as usize, t_s: s.t_s }),
                first_failure_s: c.first_failure_s,
            })
        });
        match (from_metrics, from_check) {
            (Ok(a), Some(b)) => {
                Ok(if b.value > a.value { b } else { Measure { first_failure_s: b.first_failure_s, ..a } })
            }
            (Ok(a), None) => Ok(a),
            (Err(_), Some(b)) => Ok(b),
            (Err(why), None) => Err(why),
        }
    });
    let mut out: Vec<CheckReport> = Vec::with_capacity(checks.len() + derived.len());
    let n = plan_check_count(plan, &checks);
    out.extend(checks[..n].iter().cloned());
    for d in derived {
        let mut c = check_report(&d);
        if let Some(a) = sim::envelope::limit_of(&d.name).and_then(reported)
            && a.verdict > c.verdict
        {
            c.message = format!("{} (judged {} by the agent: {})", c.message, a.verdict, a.message);
            c.verdict = a.verdict;
        }
        out.push(c);
    }
    out.extend(checks[n..].iter().filter(|c| !known(c)).cloned());
    out
}

/// The report's per-step metrics (None: it has none), or why they cannot be read.
fn reported_steps(r: &RunReport, plan: &Plan) -> Result<Option<Vec<sim::metrics::StepMetrics>>, String> {
    let Some(text) = r.steps_json.as_deref() else { return Ok(None) };
    let steps: Vec<sim::metrics::StepMetrics> = serde_json::from_str(text)
        .map_err(|e| format!("the report's per-step metrics (steps_json) do not read: {e}"))?;
    let n = plan.timeline.steps.len();
    if steps.len() > n {
        return Err(format!("the report has {} per-step metrics; the plan has {n} step(s)", steps.len()));
    }
    if let Some(s) = steps.iter().find(|s| s.index >= n) {
        return Err(format!("the report's per-step metrics name step {}; the plan has {n} step(s)", s.index));
    }
    Ok(Some(steps))
}

/// A check the server judged, as a report's check.
fn check_report(c: &sim::check::Check) -> CheckReport {
    crate::ends::check_row(c)
}

/// A check the plan did not write (the loop's own, e.g. an envelope): a pass needs a
/// measured value inside a bound it states as numbers.
fn extra_check(c: &CheckReport) -> Result<(), String> {
    if c.verdict != Verdict::Pass {
        return Ok(());
    }
    let holds = match (c.measured, &c.limit) {
        (Some(v), Some(l)) => limit_holds(l, v),
        _ => None,
    };
    match holds {
        Some(true) => Ok(()),
        Some(false) => Err(format!(
            "check '{}' says pass but measured {} is outside its bound {} {}",
            c.name,
            c.measured.unwrap_or(f64::NAN),
            c.limit.as_ref().map_or("", |l| l.op.as_str()),
            c.limit.as_ref().map_or(0.0, |l| l.value)
        )),
        None => Err(format!(
            "check '{}' (kind {}) says pass with no measured value inside a bound it states (limit); \
             the plan does not hold it",
            c.name, c.kind
        )),
    }
}

/// Whether `v` is inside `l` (None for an operator the server does not know).
fn limit_holds(l: &api::CheckLimit, v: f64) -> Option<bool> {
    let b = l.value;
    Some(match l.op.as_str() {
        "<" => v < b,
        "<=" => v <= b,
        ">" => v > b,
        ">=" => v >= b,
        "abs<" => v.abs() < b,
        "abs<=" => v.abs() <= b,
        "near" => {
            let t = l.tolerance?;
            let t = if l.tolerance_unit.as_deref() == Some("%") { t / 100.0 * b.abs() } else { t };
            (v - b).abs() <= t
        }
        _ => return None,
    })
}

/// The metrics the server measures again from a complete recording: every one the loop's own
/// `sim::metrics::compute` takes from the trace (docs/model.md §12), each within its
/// [`Agreement`]. The `predicted_*` figures are computed again from the plan; the loop's
/// timing and the rig's link and transducer figures (`loop_*`, `rig_*`) come from the agent's
/// clock and sockets and are in no recording.
const REMEASURED: [&str; 17] = [
    "tracking_rms_deg",
    "overshoot_pct_max",
    "rise_time_s_max",
    "settling_time_s_max",
    "unsettled_steps",
    "steady_state_error_deg_max",
    "gust_pitch_rms_deg",
    "gust_pitch_p2p_deg",
    "cav_deflection_max_deg",
    "saturation_fraction",
    "cav_rate_max_deg_s",
    "gust_response_amp_deg",
    "pitch_excursion_max_deg",
    "pitch_rate_max_deg_s",
    "fin_rate_max_deg_s",
    "fit_theta_pct",
    "fit_q_pct",
];

/// Whether the server can measure `metric` again: from a recording, or from the plan.
pub fn remeasurable(metric: &str) -> bool {
    REMEASURED.contains(&metric) || plan::is_predicted(metric)
}

/// The plan's judged expectations on a metric the server cannot measure again
/// ([`remeasurable`]): an agent's pass of one of them rests on its word alone.
pub fn unmeasurable(plan: &Plan) -> Vec<usize> {
    (0..plan.expectations.len())
        .filter(|&i| {
            let e = &plan.expectations[i];
            e.comparison != Comparison::Report && !remeasurable(&e.metric)
        })
        .collect()
}

/// A pass stands on what the server measured itself (docs/verdicts.md): an agent's pass with
/// no complete recording measured again ([`remeasure`]) is `inconclusive`, with the check
/// `recording measured again` saying "no recording to re-measure"; a passing check on a metric
/// the server cannot measure ([`unmeasurable`]) is inconclusive, saying whose figure it is.
/// When the verdict changes, why (for a warning event).
pub fn require_evidence(plan: &Plan, remeasured: bool, j: &mut Judged) -> Option<String> {
    if j.verdict != Verdict::Pass {
        return None;
    }
    if !remeasured {
        j.checks.push(CheckReport {
            name: "recording measured again".into(),
            kind: "run".into(),
            verdict: Verdict::Inconclusive,
            measured: None,
            bound: String::new(),
            first_failure_s: None,
            at: None,
            message: "no recording to re-measure: the server stores an agent's pass only with its complete \
                      recording, measured again"
                .into(),
            limit: None,
            margin: None,
            step: None,
            bound_from: None,
        });
    }
    for i in unmeasurable(plan) {
        if let Some(c) = j.checks.get_mut(i).filter(|c| c.verdict == Verdict::Pass) {
            c.verdict = Verdict::Inconclusive;
            c.message = format!(
                "{} (the agent's own figure: the server cannot measure '{}' again from a recording)",
                c.message, plan.expectations[i].metric
            );
        }
    }
    let v = api_verdict(sim::verdict::run_verdict(j.checks.iter().map(|c| runner_verdict(c.verdict))));
    (v > j.verdict).then(|| {
        j.verdict = v;
        format!("the agent's pass is stored as {v}: it is not backed by what the server measured itself")
    })
}

/// How close an honest report is to the value measured again from its recording (which
/// keeps angles as f32 degrees), by the kind of metric (docs/verdicts.md).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Agreement {
    /// A value that varies continuously with the data: within 0.1% of the larger, or 0.001.
    Smooth,
    /// A time found at a sample (a crossing, a settling): within one record period.
    Time,
    /// A rate from the difference of two rounded angles: within 1%, or 0.01 in its unit.
    Rate,
    /// A count: exactly.
    Count,
}

impl Agreement {
    fn of(metric: &str) -> Self {
        match metric {
            "rise_time_s_max" | "settling_time_s_max" | "rise_time_s" | "settling_time_s" => Self::Time,
            "cav_rate_max_deg_s" | "fin_rate_max_deg_s" => Self::Rate,
            "unsettled_steps" => Self::Count,
            _ => Self::Smooth,
        }
    }

    /// Whether `reported` agrees with `measured`; `period_s` is the recording's sample period.
    fn holds(self, reported: f64, measured: f64, period_s: f64) -> bool {
        let d = (reported - measured).abs();
        match self {
            Self::Smooth => agrees(reported, measured),
            Self::Time => d <= period_s * (1.0 + 1e-6) + 1e-9,
            Self::Rate => d <= 1e-2 * (1.0 + reported.abs().max(measured.abs())),
            Self::Count => d < 0.5,
        }
    }
}

/// Whether a reported value agrees with one measured again: within 0.1% of the larger,
/// or 0.001 in the metric's unit.
fn agrees(reported: f64, measured: f64) -> bool {
    (reported - measured).abs() <= 1e-3 * (1.0 + reported.abs().max(measured.abs()))
}

/// Measures the report again from its complete recording `rec` and compares: the recording
/// must be of this run's plan; every reported metric the server can measure ([`remeasurable`],
/// the `predicted_*` from the plan), each step's figures, and the measured value of each of the
/// plan's checks (judged again on the trace with the loop's own `sim::verdict::evaluate`) must
/// agree with it, each within its [`Agreement`]. Ok: how many values agreed; Err: the first
/// disagreement, naming the metric and both values (the run is then `error`).
pub fn remeasure(r: &RunReport, plan: &Plan, rec: &record::Recording) -> Result<usize, String> {
    let recorded_plan = rec.metadata.get("run").and_then(|m| m.get("plan"));
    let same = recorded_plan.and_then(|p| Plan::from_json(p).ok()).is_some_and(|p| &p == plan);
    if !same {
        return Err("the uploaded recording is not of this run: its plan is not the run's".into());
    }
    let samples = rec.topic(record::SAMPLE.topic);
    let limits = plan::PlanLimits::default();
    let most = (limits.duration_max_s * limits.record_rate_max_hz).ceil();
    if samples.len() as f64 > most {
        return Err(format!(
            "the uploaded recording has {} samples, more than any plan records ({most})",
            samples.len()
        ));
    }
    let trace = samples.iter().map(|m| sample_of(&m.value)).collect::<Result<Vec<_>, _>>()?;
    let prediction: Vec<sim::engine::Sample> = rec
        .topic(record::PREDICTION.topic)
        .iter()
        .map(|m| sample_of(&m.value))
        .collect::<Result<Vec<_>, _>>()?;
    // The fit metrics are measured only against a prediction at every sample's time.
    let prediction = if prediction.len() == trace.len() { prediction } else { Vec::new() };
    // θ0: the absolute reference the trace records less the plan's reference at that time.
    let theta0 = trace.first().map_or(0.0, |s| s.theta_ref - plan.timeline.state_at(s.t).theta_ref_rad);
    let set = sim::metrics::MetricSettings::spec(theta0).with_band(plan.timeline.settling);
    let mut m = sim::metrics::compute(&trace, &prediction, &plan.timeline.steps, &set);
    let predicted = |name: &str| plan::is_predicted(name);
    let wants_predicted = r.metrics.iter().any(|x| predicted(&x.name))
        || plan.expectations.iter().any(|e| predicted(&e.metric));
    // A rig run flown at the tunnel's measured conditions was predicted at them, not at the
    // plan's vehicle file: its predicted figures are the agent's.
    if wants_predicted && r.conditions.is_none() {
        let figures = predicted_of(plan)
            .map_err(|e| format!("the predicted loop cannot be computed again from the plan: {e}"))?;
        m.values.extend(figures.into_iter().map(|(k, v)| (k.to_string(), v)));
    }
    let own_value = |name: &str| {
        if predicted(name) && r.conditions.is_some() { None } else { Some(m.values.get(name).copied()) }
    };
    let period_s = 1.0 / plan.config.record_rate_hz;
    let mut agreed = 0;
    for reported in &r.metrics {
        let Some(v) = reported.value else { continue };
        if !remeasurable(&reported.name) {
            continue;
        }
        match own_value(&reported.name) {
            None => {}
            Some(Some(own)) if Agreement::of(&reported.name).holds(v, own, period_s) => agreed += 1,
            Some(Some(own)) => {
                return Err(format!(
                    "metric '{}' is reported as {v}; the server measures {own} from the uploaded recording",
                    reported.name
                ));
            }
            Some(None) => {
                return Err(format!(
                    "metric '{}' is reported as {v}; the uploaded recording does not measure it",
                    reported.name
                ));
            }
        }
    }
    if let Ok(Some(steps)) = reported_steps(r, plan) {
        for s in &steps {
            let Some(own) = m.steps.iter().find(|o| o.index == s.index) else { continue };
            if s.settled != own.settled {
                return Err(format!(
                    "step {} is reported as {}settled; the server measures it {}settled from the uploaded recording",
                    s.index,
                    if s.settled { "" } else { "not " },
                    if own.settled { "" } else { "not " }
                ));
            }
            let settling = s.settling_time_s.zip(own.settling_time_s);
            for (name, v, o) in [
                ("overshoot_pct", s.overshoot_pct, own.overshoot_pct),
                ("wrong_way_pct", s.wrong_way_pct, own.wrong_way_pct),
                ("steady_state_error_pct", s.steady_state_error_pct, own.steady_state_error_pct),
                ("rise_time_s", s.rise_time_s, own.rise_time_s),
            ]
            .into_iter()
            .chain(settling.map(|(v, o)| ("settling_time_s", v, o)))
            {
                if !Agreement::of(name).holds(v, o, period_s) {
                    return Err(format!(
                        "step {}'s {name} is reported as {v}; the server measures {o} from the uploaded recording",
                        s.index
                    ));
                }
                agreed += 1;
            }
        }
    }
    // The plan's checks judged again on the recorded trace: each reported measured value
    // (whatever metrics were reported beside it) against the server's.
    let (own_checks, _) =
        sim::verdict::evaluate(plan, &EnvelopeDefaults::default(), &m, &trace, &prediction, &set);
    let n = plan.expectations.len() + plan.assertions.len();
    for (i, (c, own)) in r.checks.iter().zip(&own_checks).take(n).enumerate() {
        let Some(v) = c.measured else { continue };
        let metric = plan.expectations.get(i).map(|e| e.metric.as_str());
        let agreement = metric.map_or(Agreement::Smooth, Agreement::of);
        match (metric, own.measured) {
            // The agent's own figures: see [`unmeasurable`].
            (Some(name), _) if own_value(name).is_none() || !remeasurable(name) => {}
            (_, Some(o)) if agreement.holds(v, o, period_s) => agreed += 1,
            (_, Some(o)) => {
                return Err(format!(
                    "check '{}' is reported as measured {v}; the server measures {o} from the uploaded recording",
                    c.name
                ));
            }
            (_, None) => {
                return Err(format!(
                    "check '{}' is reported as measured {v}; the uploaded recording does not measure it",
                    c.name
                ));
            }
        }
    }
    Ok(agreed)
}

/// The `predicted_*` figures of one configuration, by metric name.
type Figures = Vec<(&'static str, f64)>;

/// Predicted figures of the configurations measured lately, by their
/// [`campaign::run::RunSpec::prepared_key`]: a sweep's points share a configuration, so its loop
/// is analysed once, not once per point; at most [`PREDICTED_CACHED`] are kept.
static PREDICTED: std::sync::Mutex<std::collections::VecDeque<(String, Figures)>> =
    std::sync::Mutex::new(std::collections::VecDeque::new());
const PREDICTED_CACHED: usize = 32;

/// The `predicted_*` figures of `plan`'s configuration (docs/model.md §10).
fn predicted_of(plan: &Plan) -> model::Result<Figures> {
    let spec = campaign::run::RunSpec::from_plan(plan)?;
    let key = spec.prepared_key();
    let cache = || PREDICTED.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some((_, hit)) = cache().iter().find(|(k, _)| *k == key) {
        return Ok(hit.clone());
    }
    let figures = spec.predicted_figures()?;
    let mut c = cache();
    if c.len() >= PREDICTED_CACHED {
        c.pop_front();
    }
    c.push_back((key, figures.clone()));
    Ok(figures)
}

/// One recorded `/sample` or `/prediction` message as the loop's sample (the fields the
/// metrics read; angles back to radians).
fn sample_of(v: &serde_json::Value) -> Result<sim::engine::Sample, String> {
    let num = |k: &str| v.get(k).and_then(serde_json::Value::as_f64).filter(|x| x.is_finite());
    let rad = |k: &str| num(k).map(f64::to_radians);
    let flag = |k: &str| v.get(k).and_then(|f| f.as_bool().or_else(|| f.as_u64().map(|n| n != 0)));
    let t = num("t_s").ok_or("a recorded sample has no finite t_s")?;
    let mut s = sim::engine::Sample { t, ..Default::default() };
    s.obs.state.theta = rad("theta_deg").ok_or_else(|| format!("the sample at {t} s has no theta_deg"))?;
    s.obs.state.q = rad("q_deg_s").ok_or_else(|| format!("the sample at {t} s has no q_deg_s"))?;
    s.obs.surfaces.cav = rad("cav_deg").unwrap_or(0.0);
    s.obs.surfaces.fin = rad("fin_deg").unwrap_or(0.0);
    s.theta_ref = rad("theta_ref_deg").unwrap_or(0.0);
    s.saturated = flag("saturated").unwrap_or(false);
    s.gust.on = flag("gust_on").unwrap_or(false);
    s.gust.frequency_hz = num("gust_frequency_hz").unwrap_or(0.0);
    s.gust.amplitude = rad("gust_amplitude_deg").unwrap_or(0.0);
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::Agreement;

    #[test]
    fn each_kind_of_metric_agrees_within_its_stated_tolerance() {
        let period = 0.01;
        // A time found at a sample: one record period, not two.
        assert!(Agreement::of("rise_time_s_max").holds(0.53, 0.54, period));
        assert!(!Agreement::of("settling_time_s").holds(0.52, 0.54, period));
        // A count exactly; a rate within 1%; anything else within 0.1%.
        assert!(!Agreement::of("unsettled_steps").holds(0.0, 1.0, period));
        assert!(Agreement::of("cav_rate_max_deg_s").holds(100.0, 100.9, period));
        assert!(!Agreement::of("cav_rate_max_deg_s").holds(100.0, 102.5, period));
        assert!(Agreement::of("tracking_rms_deg").holds(1.0, 1.0015, period));
        assert!(!Agreement::of("overshoot_pct_max").holds(10.0, 10.2, period));
    }
}
