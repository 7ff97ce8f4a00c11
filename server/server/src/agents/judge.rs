//! What the server makes of an agent's report before it stores it: every number and time
//! bounded, every check of the plan present and judged again against the plan's own bound,
//! and the run's verdict recomputed from the checks with the loop's own fold
//! (`sim::verdict::run_verdict`). An agent can make a run fail; it cannot make it pass.

use super::protocol::{CheckReport, RunReport};
use api::{RunStatus, Verdict};
use plan::{Comparison, EnvelopeDefaults, EnvelopeSource, Plan, SignalBound};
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
    envelope_checks(plan, envelope, &mut checks);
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
        extra_check(c)?;
    }
    let from_checks =
        api_verdict(sim::verdict::run_verdict(checks.iter().map(|c| runner_verdict(c.verdict))));
    let verdict = [reported.unwrap_or(floor), floor, from_checks].into_iter().max().unwrap_or(Verdict::Error);
    let overruled = reported.filter(|v| *v < verdict).map(|v| {
        format!("the agent reported verdict {v}; the server judged {verdict} from the checks and the plan")
    });
    Ok(Judged { verdict, overruled, checks })
}

fn runner_verdict(v: Verdict) -> sim::verdict::Verdict {
    crate::suite::runner_verdict(v)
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
        c.limit = e.comparison.limit(unit).as_ref().map(crate::queue::check_limit);
        c.margin = c.measured.and_then(|v| e.comparison.margin(v));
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

/// The envelope checks an agent reported, judged again against the envelope the server derives
/// for the plan (docs/verdicts.md): each takes the server's bound, and a pass whose measured
/// value is beyond it, or that measured nothing, becomes a fail. A script change the derived
/// envelope refuses (a limit wider than the vehicle's without a reason) makes them errors.
fn envelope_checks(plan: &Plan, defaults: &EnvelopeDefaults, checks: &mut [CheckReport]) {
    let env = plan::Envelope::with_defaults(defaults, plan.timeline.envelope.as_ref());
    let changed = |name: &str| plan.timeline.envelope.as_ref().is_some_and(|c| c.limits.contains_key(name));
    for c in checks.iter_mut().filter(|c| c.kind == "envelope") {
        let env = match &env {
            Ok(e) => e,
            Err(e) => {
                if c.verdict < Verdict::Error {
                    c.verdict = Verdict::Error;
                    c.message = e.to_string();
                }
                continue;
            }
        };
        // A name the server does not know is left to `extra_check`.
        let Some(l) = sim::envelope::limit_of(&c.name) else { continue };
        let Some(bound) = env.get(l.name) else { continue };
        let from = if changed(l.name) {
            EnvelopeSource::Script
        } else {
            defaults.source(l.name).unwrap_or(EnvelopeSource::BuiltIn)
        };
        c.name = sim::envelope::check_name(l, bound);
        c.bound = sim::envelope::bound_text(l, bound);
        c.limit = Some(api::CheckLimit {
            op: "<=".into(),
            value: bound,
            unit: l.unit.into(),
            tolerance: None,
            tolerance_unit: None,
        });
        c.margin = c.measured.map(|m| bound - m).filter(|m| m.is_finite());
        if c.verdict == Verdict::Pass && !c.measured.is_some_and(|m| m <= bound) {
            c.verdict = Verdict::Fail;
            c.message = format!(
                "departed: {} beyond {} ({}, bound from {}), judged by the server against the plan's envelope",
                c.measured.map_or_else(|| "nothing measured".to_string(), |m| sim::envelope::with_unit(l, m)),
                c.bound,
                l.description,
                from.describe()
            );
        }
    }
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
