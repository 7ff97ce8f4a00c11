//! Verdicts and checks: each expectation and assertion of a plan
//! becomes a `Check` with the measured value beside the bound; a run's verdict is
//! the highest severity of its checks.

use crate::engine::Sample;
use crate::metrics::{MetricSettings, Metrics, StepMetrics, compute};
use plan::{Assertion, Expectation, Plan, Scope, Signal, metric_info};

pub use crate::check::{Check, StepRef, Verdict};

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

/// One step's value of a per-step metric (None for a step that did not settle).
fn step_value(metric: &str, s: &StepMetrics) -> Option<Option<f64>> {
    Some(match metric {
        "overshoot_pct_max" => Some(s.overshoot_pct),
        "rise_time_s_max" => Some(s.rise_time_s),
        "settling_time_s_max" => s.settling_time_s,
        "steady_state_error_deg_max" => Some(s.steady_state_error_deg),
        _ => return None,
    })
}

/// A metric check against the steps in its scope (per-step metrics) or the stored value.
struct Measured<'a> {
    value: Option<f64>,
    /// The per-step values in scope: (step, value; None when it did not settle).
    steps: Vec<(&'a StepMetrics, Option<f64>)>,
}

fn expectation(e: &Expectation, m: &Measured) -> Check {
    let unit = metric_info(&e.metric).map_or("", |m| m.unit);
    let u = |v: f64| format!("{} {unit}", plan::bound_text(round4(v)));
    let unsettled: Vec<&StepMetrics> = m.steps.iter().filter(|(_, v)| v.is_none()).map(|(s, _)| *s).collect();
    // A step that never settled has an unbounded settling time: it fails an upper bound.
    let judged = |v: Option<f64>| e.comparison.holds(v.unwrap_or(f64::INFINITY));
    let failing: Vec<&StepMetrics> = m.steps.iter().filter(|(_, v)| !judged(*v)).map(|(s, _)| *s).collect();
    // The worst step is the one with the least margin (an unsettled one has none at all).
    let margin_of = |v: Option<f64>| match v {
        Some(v) => e.comparison.margin(v).unwrap_or(f64::NEG_INFINITY),
        None => f64::NEG_INFINITY,
    };
    let worst = m.steps.iter().min_by(|a, b| margin_of(a.1).total_cmp(&margin_of(b.1))).copied();
    let step = worst.map(|(s, _)| StepRef::of(s));
    let list = |v: &[&StepMetrics]| {
        let mut names: Vec<String> = v.iter().take(5).map(|s| format!("#{}", s.index)).collect();
        if v.len() > 5 {
            names.push(format!("… ({} in all)", v.len()));
        }
        names.join(", ")
    };
    let report = e.comparison == plan::Comparison::Report;
    // The bound with its unit, as `check` and the JSON's `limit` show it.
    let bound_shown = e.comparison.limit(unit).map_or_else(|| e.comparison.to_string(), |l| l.to_string());
    let (verdict, message) = match (m.value, unsettled.first()) {
        (_, Some(s)) if !m.steps.is_empty() && e.metric == "settling_time_s_max" => {
            let why = format!(
                "not settled: step #{} at {:.3} s never stayed within ±{}° before it ended at {:.3} s{}",
                s.index,
                s.t0,
                plan::bound_text(round4(s.band_deg)),
                s.end_s,
                if unsettled.len() > 1 {
                    format!(" (unsettled: {})", list(&unsettled))
                } else {
                    String::new()
                }
            );
            match (report, failing.is_empty()) {
                (true, _) => (Verdict::NotSet, why),
                (false, true) => (Verdict::Pass, why),
                (false, false) => (Verdict::Fail, format!("{why}; bound {bound_shown}")),
            }
        }
        (None, _) => {
            let v = if report { Verdict::NotSet } else { Verdict::Inconclusive };
            (v, format!("{} was not measured in this run", e.metric))
        }
        (Some(v), _) if report => (Verdict::NotSet, u(v)),
        (Some(v), _) if e.comparison.holds(v) => (Verdict::Pass, u(v)),
        (Some(v), _) => {
            // The step's own value, when it is not the value judged (a lower bound on a maximum).
            let at = match (step, worst.and_then(|(_, own)| own)) {
                (Some(s), Some(own)) if own != v => format!(" ({s}: {})", u(own)),
                (Some(s), _) => format!(" at {s}"),
                (None, _) => String::new(),
            };
            let more =
                if failing.len() > 1 { format!("; failing steps {}", list(&failing)) } else { String::new() };
            (Verdict::Fail, format!("measured {}{at}, bound {bound_shown}{more}", u(v)))
        }
    };
    let per_step = !m.steps.is_empty();
    Check {
        name: e.to_string(),
        kind: if report { "report" } else { "metric" }.into(),
        verdict,
        measured: m.value,
        bound: if report { String::new() } else { e.comparison.to_string() },
        limit: e.comparison.limit(unit),
        margin: m.value.and_then(|v| e.comparison.margin(v)),
        first_failure_s: None,
        step: if per_step && (!report || matches!(e.scope, Scope::Step(_))) { step } else { None },
        settled: (per_step && e.metric == "settling_time_s_max").then_some(unsettled.is_empty()),
        at: e.at.clone(),
        bound_from: (!report).then_some(plan::EnvelopeSource::Script),
        message,
    }
}

/// Four decimals, as the text shows measured values.
fn round4(v: f64) -> f64 {
    (v * 1e4).round() / 1e4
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

fn assertion(plan: &Plan, a: &Assertion, trace: &[Sample], theta0: f64) -> Check {
    let unit = if a.signal == Signal::Q { "deg/s" } else { "deg" };
    let (mut worst, mut first_fail, mut seen) = (None::<f64>, None::<f64>, 0usize);
    let mut fail_step: Option<usize> = None;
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
                fail_step = iv.step;
            }
        }
    }
    let deg = |v: f64| v.to_degrees();
    // The bound in degrees at the surface, written by the one formatting of a bound (`Limit`).
    let limit = a.limit();
    let bound = limit.to_string();
    let name = a.to_string();
    let step = fail_step
        .and_then(|i| plan.timeline.steps.iter().find(|s| s.index == i))
        .map(|s| StepRef { index: s.index, t_s: s.t_s });
    let (verdict, message) = match (seen, first_fail) {
        (0, _) => (Verdict::Inconclusive, "the window holds no samples".to_string()),
        (_, None) => (Verdict::Pass, format!("worst {:.4} {unit}", deg(worst.unwrap_or(0.0)))),
        (_, Some(t)) => (
            Verdict::Fail,
            format!(
                "worst {:.4} {unit} against {bound}; first failed at {t:.3} s{}",
                deg(worst.unwrap_or(0.0)),
                step.map(|s| format!(" ({s})")).unwrap_or_default()
            ),
        ),
    };
    let limit_deg = deg(a.bound.value);
    let margin = worst.map(deg).map(|w| if a.bound.is_upper() { limit_deg - w } else { w - limit_deg });
    Check {
        name,
        kind: "assertion".into(),
        verdict,
        measured: worst.map(deg),
        bound: bound.clone(),
        limit: Some(limit),
        margin: margin.filter(|m| m.is_finite()),
        first_failure_s: first_fail,
        step,
        settled: None,
        at: a.at.clone(),
        bound_from: Some(plan::EnvelopeSource::Script),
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
/// the checks (the script's, then the built-in envelope's, bounded by `envelope`: the vehicle
/// file's and the rig's, docs/model.md §12) and the run's verdict ([`verdict_of`]: inconclusive
/// when nothing was judged).
pub fn evaluate(
    plan: &Plan,
    envelope: &plan::EnvelopeDefaults,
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
            first_failure_s: Some(t),
            message: message.clone(),
            ..Check::default()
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
        let seg;
        let (values, steps): (Option<&Metrics>, Vec<&StepMetrics>) = match &e.scope {
            Scope::Run => (Some(metrics), metrics.steps.iter().collect()),
            Scope::Segment(label) => {
                seg = segment_metrics(plan, label, trace, prediction, set);
                (seg.as_ref(), seg.iter().flat_map(|m| &m.steps).collect())
            }
            Scope::Step(i) => (None, metrics.steps.iter().filter(|s| s.index == *i).collect()),
        };
        let steps: Vec<(&StepMetrics, Option<f64>)> =
            steps.into_iter().filter_map(|s| step_value(&e.metric, s).map(|v| (s, v))).collect();
        let value = match (&e.scope, values) {
            (Scope::Step(_), _) => steps.first().and_then(|(_, v)| *v),
            (_, Some(m)) => m.values.get(&e.metric).copied(),
            (_, None) => None,
        };
        checks.push(expectation(e, &Measured { value, steps }));
    }
    for a in &plan.assertions {
        checks.push(assertion(plan, a, trace, set.theta0));
    }
    checks.extend(crate::envelope::envelope_checks(plan, envelope, metrics, trace, set.theta0));
    let verdict = verdict_of(&checks);
    (checks, verdict)
}

/// A run's verdict from its checks: see [`run_verdict`].
pub fn verdict_of(checks: &[Check]) -> Verdict {
    run_verdict(checks.iter().map(|c| c.verdict))
}

/// A run's verdict from its checks' verdicts: the highest severity; with no check that judges
/// anything (none at all, or reports only) nothing was shown, so the run is inconclusive, never
/// a pass. What [`evaluate`] returns, and what a server recomputes from the checks an agent reports.
pub fn run_verdict(checks: impl IntoIterator<Item = Verdict>) -> Verdict {
    match checks.into_iter().max() {
        None | Some(Verdict::NotSet) => Verdict::Inconclusive,
        Some(v) => v,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(index: usize, t0: f64, overshoot_pct: f64, settling: Option<f64>) -> StepMetrics {
        StepMetrics {
            index,
            t0,
            end_s: t0 + 4.0,
            rise_time_s: 0.5,
            overshoot_pct,
            settling_time_s: settling,
            steady_state_error_deg: 0.01,
            steady_state_error_pct: 1.0,
            wrong_way_pct: 0.0,
            settled: settling.is_some(),
            band_deg: 0.1,
        }
    }

    fn check(metric: &str, comparison: plan::Comparison, steps: &[StepMetrics], value: Option<f64>) -> Check {
        let e = Expectation { metric: metric.into(), comparison, scope: Scope::Run, at: None };
        let steps = steps.iter().filter_map(|s| step_value(metric, s).map(|v| (s, v))).collect();
        expectation(&e, &Measured { value, steps })
    }

    #[test]
    fn a_per_step_failure_names_the_worst_step_and_its_time() {
        let steps =
            [step(0, 1.0, 12.0, Some(1.0)), step(1, 5.0, 30.0, Some(1.2)), step(2, 9.0, 26.0, Some(1.1))];
        let c = check("overshoot_pct_max", plan::Comparison::Lt { bound: 25.0 }, &steps, Some(30.0));
        assert_eq!(c.verdict, Verdict::Fail);
        assert_eq!(c.step, Some(StepRef { index: 1, t_s: 5.0 }));
        assert!(
            c.message.contains("at step #1 at 5.000 s") && c.message.contains("failing steps #1, #2"),
            "{}",
            c.message
        );
        assert_eq!(c.margin, Some(-5.0));
        // A lower bound on a maximum: the worst step is the smallest, with its own value.
        let c = check("overshoot_pct_max", plan::Comparison::Gt { bound: 20.0 }, &steps, Some(30.0));
        assert_eq!(c.verdict, Verdict::Pass, "the maximum is what is judged");
        assert_eq!(c.step.map(|s| s.index), Some(0));
    }

    #[test]
    fn an_unsettled_step_fails_a_settling_bound_as_not_settled() {
        let steps = [step(0, 1.0, 5.0, Some(1.0)), step(1, 5.0, 5.0, None)];
        let c = check("settling_time_s_max", plan::Comparison::Lt { bound: 3.0 }, &steps, None);
        assert_eq!((c.verdict, c.settled, c.measured), (Verdict::Fail, Some(false), None));
        assert_eq!(c.step, Some(StepRef { index: 1, t_s: 5.0 }));
        assert!(
            c.message.starts_with("not settled: step #1 at 5.000 s never stayed within ±0.1°"),
            "{}",
            c.message
        );
        let r = check("settling_time_s_max", plan::Comparison::Report, &steps, None);
        assert_eq!((r.verdict, r.kind.as_str(), r.step), (Verdict::NotSet, "report", None));
        let ok = check("settling_time_s_max", plan::Comparison::Lt { bound: 3.0 }, &steps[..1], Some(1.0));
        assert_eq!((ok.verdict, ok.settled), (Verdict::Pass, Some(true)));
    }

    #[test]
    fn nothing_judged_is_inconclusive_never_a_pass() {
        assert_eq!(verdict_of(&[]), Verdict::Inconclusive);
        let report = Check { kind: "report".into(), verdict: Verdict::NotSet, ..Check::default() };
        assert_eq!(verdict_of(std::slice::from_ref(&report)), Verdict::Inconclusive);
        let pass = Check { verdict: Verdict::Pass, ..Check::default() };
        assert_eq!(verdict_of(&[report, pass]), Verdict::Pass);
        // A plan with reports only, flown with no samples: nothing measured, nothing judged.
        let plan = Plan {
            expectations: vec![Expectation {
                metric: "tracking_rms_deg".into(),
                comparison: plan::Comparison::Report,
                scope: Scope::Run,
                at: None,
            }],
            ..Plan::default()
        };
        let (checks, v) = evaluate(
            &plan,
            &plan::EnvelopeDefaults::default(),
            &Metrics::default(),
            &[],
            &[],
            &MetricSettings::spec(0.0),
        );
        assert_eq!((v, checks[0].verdict), (Verdict::Inconclusive, Verdict::NotSet), "{checks:?}");
        // The envelope has no sample to be measured on: each limit says so, none passes.
        assert!(
            checks[1..].iter().all(|c| c.kind == "envelope"
                && c.verdict == Verdict::Inconclusive
                && c.message.starts_with("not measured: ")),
            "{checks:?}"
        );
    }

    #[test]
    fn severities_are_ordered_as_the_conventions_say() {
        use Verdict::*;
        let order = [NotSet, Pass, Inconclusive, Fail, Aborted, Error];
        assert!(order.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(Fail.name(), "fail");
        assert_eq!(serde_json::to_string(&Inconclusive).unwrap(), "\"inconclusive\"");
    }
}
