//! Verdicts and checks: each expectation and assertion of a plan
//! becomes a `Check` with the measured value beside the bound; a run's verdict is
//! the highest severity of its checks.

use crate::engine::Sample;
use crate::metrics::{MetricSettings, Metrics, compute};
use plan::{Assertion, Expectation, Plan, Scope, Signal, Window, metric_info};
use serde::{Deserialize, Serialize};

/// Severities, lowest to highest: a check can only raise a run's verdict.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    #[default]
    NotSet,
    Pass,
    Inconclusive,
    Fail,
    Aborted,
    Error,
}

impl Verdict {
    /// The stored name (`pass`, `fail`, …).
    pub fn name(self) -> &'static str {
        match self {
            Self::NotSet => "not_set",
            Self::Pass => "pass",
            Self::Inconclusive => "inconclusive",
            Self::Fail => "fail",
            Self::Aborted => "aborted",
            Self::Error => "error",
        }
    }
}

/// One evaluated expectation or assertion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// What was asked, as the engineer would read it.
    pub name: String,
    /// `metric` or `assertion`.
    pub kind: String,
    pub verdict: Verdict,
    /// The measured value (metric unit; assertion signals in degrees or deg/s); absent when not measured.
    pub measured: Option<f64>,
    /// The bound, in the same unit as `measured`.
    pub bound: String,
    /// When an assertion first failed, s from run start.
    pub first_failure_s: Option<f64>,
    /// Where in the script it was written (`line:column`), when known.
    pub at: Option<String>,
    pub message: String,
}

/// The metrics restricted to one segment: the trace inside it and the steps that start in it.
fn segment_metrics(
    plan: &Plan,
    label: &str,
    trace: &[Sample],
    prediction: &[Sample],
    set: &MetricSettings,
) -> Option<Metrics> {
    let seg = plan.timeline.segment(label)?;
    let inside = |s: &&Sample| s.t >= seg.start_s && s.t < seg.end_s;
    let tr: Vec<Sample> = trace.iter().filter(inside).copied().collect();
    let pr: Vec<Sample> = prediction.iter().filter(inside).copied().collect();
    let steps: Vec<_> =
        plan.timeline.steps.iter().filter(|s| s.segment.as_deref() == Some(label)).cloned().collect();
    Some(compute(&tr, &pr, &steps, set))
}

/// Where a check was written, as `line:column`, or `module:line:column` inside a library module.
fn at_text(l: &plan::Loc) -> String {
    match &l.module {
        Some(m) => format!("{m}:{}:{}", l.line, l.column),
        None => format!("{}:{}", l.line, l.column),
    }
}

fn expectation(e: &Expectation, value: Option<f64>) -> Check {
    let unit = metric_info(&e.metric).map_or("", |m| m.unit);
    let (verdict, message) = match value {
        None => (Verdict::Inconclusive, format!("{} was not measured in this run", e.metric)),
        Some(v) if e.comparison.holds(v) => (Verdict::Pass, format!("{v:.4} {unit}")),
        Some(v) => (Verdict::Fail, format!("measured {v:.4} {unit}, bound {} {unit}", e.comparison)),
    };
    Check {
        name: e.to_string(),
        kind: "metric".into(),
        verdict,
        measured: value,
        bound: e.comparison.to_string(),
        first_failure_s: None,
        at: e.at.as_ref().map(at_text),
        message,
    }
}

fn signal(s: &Sample, sig: Signal, theta0: f64) -> f64 {
    match sig {
        Signal::Theta => s.obs.state.theta - theta0,
        Signal::ThetaErr => s.theta_ref - s.obs.state.theta,
        Signal::Q => s.obs.state.q,
        Signal::Cav => s.obs.surfaces.cav,
        Signal::CavCmd => s.cmd.cav,
        Signal::Fin => s.obs.surfaces.fin,
    }
}

/// A window as an engineer would say it.
fn window_text(w: &Window) -> String {
    match w {
        Window::Run => "over the whole run".into(),
        Window::Between { from_s, to_s } => format!("from {from_s} s to {to_s} s"),
        Window::Segment { label, after_s } => {
            format!("in segment '{label}' from {after_s} s after its start")
        }
        Window::EachStep { after_s, for_s: None } => format!("from {after_s} s after each step to its end"),
        Window::EachStep { after_s, for_s: Some(d) } => format!("from {after_s} s after each step for {d} s"),
    }
}

fn assertion(plan: &Plan, a: &Assertion, trace: &[Sample], theta0: f64) -> Check {
    let unit = if a.signal == Signal::Q { "deg/s" } else { "deg" };
    let (mut worst, mut first_fail, mut seen) = (None::<f64>, None::<f64>, 0usize);
    for iv in a.window.intervals(&plan.timeline) {
        for s in trace.iter().filter(|s| s.t >= iv.start_s && s.t < iv.end_s) {
            let x = signal(s, a.signal, theta0);
            let m = a.bound.measure(x);
            seen += 1;
            worst = Some(match worst {
                None => m,
                Some(w) if a.bound.is_upper() => w.max(m),
                Some(w) => w.min(m),
            });
            if !a.bound.holds(x) && first_fail.is_none_or(|f| s.t < f) {
                first_fail = Some(s.t);
            }
        }
    }
    let deg = |v: f64| v.to_degrees();
    let bound = format!("{} {} {unit}", a.bound.op.name(), plan::bound_text(deg(a.bound.value)));
    let name = format!("{} {bound} {}", a.signal.name(), window_text(&a.window));
    let (verdict, message) = match (seen, first_fail) {
        (0, _) => (Verdict::Inconclusive, "the window holds no samples".to_string()),
        (_, None) => (Verdict::Pass, format!("worst {:.4} {unit}", deg(worst.unwrap_or(0.0)))),
        (_, Some(t)) => (
            Verdict::Fail,
            format!(
                "worst {:.4} {unit} against {bound}; first failed at {t:.3} s",
                deg(worst.unwrap_or(0.0))
            ),
        ),
    };
    Check {
        name,
        kind: "assertion".into(),
        verdict,
        measured: worst.map(deg),
        bound,
        first_failure_s: first_fail,
        at: a.at.as_ref().map(at_text),
        message,
    }
}

/// The first sample of `samples` with a non-finite value anyone plots or judges: `which` and its time.
fn first_non_finite<'a>(samples: &[Sample], which: &'a str) -> Option<(&'a str, f64)> {
    samples
        .iter()
        .find(|s| {
            let st = &s.obs.state;
            ![st.u, st.w, st.q, st.theta, s.obs.surfaces.cav, s.obs.surfaces.fin, s.theta_ref, s.cmd.cav, s.t]
                .iter()
                .all(|v| v.is_finite())
        })
        .map(|s| (which, s.t))
}

/// Evaluates every expectation and assertion of `plan` on a finished run; returns
/// the checks and the run's verdict (pass for a plan with no checks at all).
pub fn evaluate(
    plan: &Plan,
    metrics: &Metrics,
    trace: &[Sample],
    prediction: &[Sample],
    set: &MetricSettings,
) -> (Vec<Check>, Verdict) {
    let mut checks = Vec::new();
    // No check passes on non-finite data: a trace that holds NaN or ±inf makes every
    // check (and the run) an error naming the first such sample.
    if let Some((which, t)) =
        first_non_finite(trace, "run").or_else(|| first_non_finite(prediction, "prediction"))
    {
        let message = format!("the {which} holds non-finite values from t = {t:.3} s: nothing can be judged");
        let error = |name: String, kind: &str| Check {
            name,
            kind: kind.into(),
            verdict: Verdict::Error,
            measured: None,
            bound: String::new(),
            first_failure_s: Some(t),
            at: None,
            message: message.clone(),
        };
        checks.extend(plan.expectations.iter().map(|e| error(e.to_string(), "metric")));
        checks.extend(
            plan.assertions.iter().map(|a| error(format!("{} assertion", a.signal.name()), "assertion")),
        );
        if checks.is_empty() {
            checks.push(error("finite data".into(), "run"));
        }
        return (checks, Verdict::Error);
    }
    for e in &plan.expectations {
        let value = match &e.scope {
            Scope::Run => metrics.values.get(&e.metric).copied(),
            Scope::Segment(label) => segment_metrics(plan, label, trace, prediction, set)
                .and_then(|m| m.values.get(&e.metric).copied()),
        };
        checks.push(expectation(e, value));
    }
    for a in &plan.assertions {
        checks.push(assertion(plan, a, trace, set.theta0));
    }
    let verdict = checks.iter().map(|c| c.verdict).max().unwrap_or(Verdict::Pass).max(Verdict::Pass);
    (checks, verdict)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn severities_are_ordered_as_the_conventions_say() {
        use Verdict::*;
        let order = [NotSet, Pass, Inconclusive, Fail, Aborted, Error];
        assert!(order.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(Fail.name(), "fail");
        assert_eq!(serde_json::to_string(&Inconclusive).unwrap(), "\"inconclusive\"");
    }
}
