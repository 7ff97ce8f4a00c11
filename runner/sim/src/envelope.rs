//! The built-in envelope checks every run gets besides the script's (docs/model.md §12):
//! pitch and pitch rate, cavitator saturation, steps that move the wrong way and steps that
//! never get to their level. A departure that stays finite fails here, whatever the script asks.

use crate::check::{Check, StepRef, Verdict};
use crate::engine::Sample;
use crate::metrics::{Metrics, StepMetrics};
use plan::{ENVELOPE_LIMITS, Envelope, EnvelopeDefaults, EnvelopeLimit, EnvelopeSource, Limit, Plan};

/// A measured value and, for a per-step limit, the step it is worst at.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Measure {
    pub value: f64,
    pub step: Option<StepRef>,
    /// When the value was first past the limit, s from run start.
    pub first_failure_s: Option<f64>,
}

/// The worst step of `steps` by `f`, as a measure of a per-step limit.
pub fn worst_step(steps: &[StepMetrics], f: impl Fn(&StepMetrics) -> f64) -> Option<Measure> {
    steps.iter().map(|s| (s, f(s))).max_by(|a, b| a.1.total_cmp(&b.1)).map(|(s, value)| Measure {
        value,
        step: Some(StepRef { index: s.index, t_s: s.t0 }),
        first_failure_s: None,
    })
}

/// The largest |x| of a signal over the trace and when it first exceeded `limit`.
fn peak(trace: &[Sample], limit: f64, x: impl Fn(&Sample) -> f64) -> Option<Measure> {
    let mut out: Option<Measure> = None;
    for s in trace {
        let v = x(s).abs();
        let m = out.get_or_insert(Measure { value: v, step: None, first_failure_s: None });
        m.value = m.value.max(v);
        if v > limit && m.first_failure_s.is_none() {
            m.first_failure_s = Some(s.t);
        }
    }
    out
}

/// The limit `l` at `limit` measured on a finished run's trace and metrics, or why it could not be.
fn measure(
    l: &EnvelopeLimit,
    limit: f64,
    metrics: &Metrics,
    trace: &[Sample],
    theta0: f64,
) -> Result<Measure, String> {
    let m = match l.name {
        "pitch_deg" => peak(trace, limit, |s| (s.obs.state.theta - theta0).to_degrees()),
        "pitch_rate_deg_s" => peak(trace, limit, |s| s.obs.state.q.to_degrees()),
        "saturation_fraction" => metrics.values.get("saturation_fraction").map(|&value| Measure {
            value,
            step: None,
            first_failure_s: None,
        }),
        "wrong_way_pct" => worst_step(&metrics.steps, |s| s.wrong_way_pct),
        "step_error_pct" => worst_step(&metrics.steps, |s| s.steady_state_error_pct),
        _ => None,
    };
    m.ok_or_else(|| {
        if l.per_step() {
            "no pitch step of the run had the data to measure it".to_string()
        } else {
            "the run has no samples to measure it on".to_string()
        }
    })
}

/// The metric a report carries for limit `l` (per-step limits come from its steps).
pub fn metric_of(l: &EnvelopeLimit) -> Option<&'static str> {
    match l.name {
        "pitch_deg" => Some("pitch_excursion_max_deg"),
        "pitch_rate_deg_s" => Some("pitch_rate_max_deg_s"),
        "saturation_fraction" => Some("saturation_fraction"),
        _ => None,
    }
}

/// Why a limit could not be measured from a run's report.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Unmeasured {
    /// The report lacks the metric the limit is read from.
    NoMetric(&'static str),
    /// The limit is per step and the report has no per-step metrics.
    NoSteps,
    /// The report's steps hold no finite value of the limit.
    NotInSteps(&'static str),
}

impl std::fmt::Display for Unmeasured {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NoMetric(m) => write!(f, "the report has no metric '{m}'"),
            Self::NoSteps => f.write_str("the report has no per-step metrics (steps_json)"),
            Self::NotInSteps(name) => write!(f, "the report's steps do not measure {name}"),
        }
    }
}

impl std::error::Error for Unmeasured {}

/// The limit `l` measured from what a run's report carries: its metrics (see [`metric_of`]) and
/// its per-step metrics (`steps`: None when the report has none); why not, naming what is missing.
pub fn measure_reported(
    l: &EnvelopeLimit,
    values: &std::collections::BTreeMap<String, f64>,
    steps: Option<&[StepMetrics]>,
) -> Result<Measure, Unmeasured> {
    if let Some(metric) = metric_of(l) {
        return values
            .get(metric)
            .filter(|v| v.is_finite())
            .map(|&value| Measure { value, step: None, first_failure_s: None })
            .ok_or(Unmeasured::NoMetric(metric));
    }
    let steps = steps.filter(|s| !s.is_empty()).ok_or(Unmeasured::NoSteps)?;
    let m = match l.name {
        "wrong_way_pct" => worst_step(steps, |s| s.wrong_way_pct),
        "step_error_pct" => worst_step(steps, |s| s.steady_state_error_pct),
        _ => None,
    };
    m.filter(|m| m.value.is_finite()).ok_or(Unmeasured::NotInSteps(l.name))
}

/// A value of limit `l` with its unit as text (a fraction has none).
pub fn with_unit(l: &EnvelopeLimit, v: f64) -> String {
    let n = plan::bound_text((v * 1e4).round() / 1e4);
    if l.unit == "1" { n } else { format!("{n} {}", l.unit) }
}

/// The bound of limit `l` at `limit`, as a check shows it: `<= 30 deg`.
pub fn bound_text(l: &EnvelopeLimit, limit: f64) -> String {
    format!("<= {}", with_unit(l, limit))
}

/// The name of the check of limit `l` at `limit`: `envelope pitch_deg <= 30 deg`.
pub fn check_name(l: &EnvelopeLimit, limit: f64) -> String {
    format!("envelope {} {}", l.name, bound_text(l, limit))
}

/// The limit an envelope check's name is about (`envelope pitch_deg …` → `pitch_deg`).
pub fn limit_of(check_name: &str) -> Option<&'static EnvelopeLimit> {
    let name = check_name.strip_prefix("envelope ")?.split_whitespace().next()?;
    ENVELOPE_LIMITS.iter().find(|l| l.name == name)
}

/// The envelope checks of a finished run: one per limit that applies to the plan (an open-loop
/// plan holds the vehicle: only pitch and pitch rate; the per-step limits need a pitch step),
/// bounded by `defaults` (the vehicle file's and the rig's, [`EnvelopeDefaults::derive`]) as the
/// script changed them. A limit that could not be measured is inconclusive, never a pass. Each
/// says where its bound came from (`bound_from`, and its message); a limit the script changed
/// carries the script's place and, when wider than its default, the reason.
pub fn envelope_checks(
    plan: &Plan,
    defaults: &EnvelopeDefaults,
    metrics: &Metrics,
    trace: &[Sample],
    theta0: f64,
) -> Vec<Check> {
    judge(plan, defaults, |l, limit| measure(l, limit, metrics, trace, theta0))
}

/// Whether limit `l` applies to `plan`: closed-loop limits need a closed loop, per-step ones a step.
pub fn applies(l: &EnvelopeLimit, plan: &Plan) -> bool {
    (l.open_loop || !plan.timeline.open_loop) && (!l.per_step() || !plan.timeline.steps.is_empty())
}

/// The envelope checks of `plan` with each limit measured by `measure` (the value, or why it
/// could not be measured): what a local run and a server judging an agent's report share.
pub fn judge(
    plan: &Plan,
    defaults: &EnvelopeDefaults,
    measure: impl Fn(&EnvelopeLimit, f64) -> Result<Measure, String>,
) -> Vec<Check> {
    let change = plan.timeline.envelope.as_ref();
    let env = match Envelope::with_defaults(defaults, change) {
        Ok(e) => e,
        Err(e) => {
            return vec![Check {
                name: "envelope".into(),
                kind: "envelope".into(),
                verdict: Verdict::Error,
                at: change.and_then(|c| c.at.clone()),
                message: e.to_string(),
                ..Check::default()
            }];
        }
    };
    let mut out = Vec::new();
    for l in ENVELOPE_LIMITS.iter().filter(|l| applies(l, plan)) {
        let (Some(limit), Some(default)) = (env.get(l.name), defaults.envelope.get(l.name)) else { continue };
        let changed = change.is_some_and(|c| c.limits.contains_key(l.name));
        let with_unit = |v: f64| with_unit(l, v);
        let bound = bound_text(l, limit);
        let from = defaults.source(l.name).unwrap_or(EnvelopeSource::BuiltIn);
        let bound_from = if changed { EnvelopeSource::Script } else { from };
        let (m, verdict, mut message) = match measure(l, limit) {
            Ok(m) if m.value <= limit => {
                (Some(m), Verdict::Pass, format!("{}: {}", with_unit(m.value), l.description))
            }
            Ok(m) => {
                let at = m.step.map(|s| format!(" at {s}")).unwrap_or_default();
                let when = m.first_failure_s.map(|t| format!(", first at {t:.3} s")).unwrap_or_default();
                let text =
                    format!("departed: {}{at}{when}, beyond {bound} ({})", with_unit(m.value), l.description);
                (Some(m), Verdict::Fail, text)
            }
            Err(why) => (None, Verdict::Inconclusive, format!("not measured: {why} ({})", l.description)),
        };
        if limit > default {
            let why = change.and_then(|c| c.reason.as_deref()).unwrap_or_default();
            message.push_str(&format!("; relaxed from {} ({}): {why}", with_unit(default), from.describe()));
        } else if changed && limit < default {
            message.push_str(&format!(
                "; bound from the script, tighter than {} ({})",
                with_unit(default),
                from.describe()
            ));
        } else {
            message.push_str(&format!("; bound from {}", from.describe()));
        }
        out.push(Check {
            name: check_name(l, limit),
            kind: "envelope".into(),
            verdict,
            measured: m.map(|m| m.value),
            bound: bound.clone(),
            limit: Some(Limit {
                op: "<=".into(),
                value: limit,
                unit: l.unit.into(),
                tolerance: None,
                tolerance_unit: None,
            }),
            margin: m.map(|m| limit - m.value).filter(|v| v.is_finite()),
            first_failure_s: if verdict == Verdict::Fail { m.and_then(|m| m.first_failure_s) } else { None },
            step: m.and_then(|m| m.step),
            settled: None,
            at: if changed { change.and_then(|c| c.at.clone()) } else { None },
            bound_from: Some(bound_from),
            message,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{MetricSettings, compute};
    use crate::plant::Observation;
    use model::vehicle::State;
    use plan::{EnvelopeChange, Step, Timeline};

    /// A 3° step at 1 s answered by θ(t) and q = dθ/dt, with the cavitator saturated when `sat`.
    fn flown(theta: impl Fn(f64) -> f64, sat: impl Fn(f64) -> bool) -> (Plan, Metrics, Vec<Sample>) {
        let step =
            Step { index: 0, t_s: 1.0, end_s: 6.0, from_rad: 0.0, to_rad: 3f64.to_radians(), segment: None };
        let plan = Plan {
            timeline: Timeline { duration_s: 6.0, steps: vec![step.clone()], ..Timeline::default() },
            ..Plan::default()
        };
        let dt = 1e-3;
        let trace: Vec<Sample> = (0..6000)
            .map(|k| {
                let t = k as f64 * dt;
                let q = (theta(t + dt) - theta(t)) / dt;
                Sample {
                    t,
                    theta_ref: if t >= 1.0 { step.to_rad } else { 0.0 },
                    saturated: sat(t),
                    obs: Observation {
                        state: State { theta: theta(t), q, ..State::default() },
                        ..Observation::default()
                    },
                    ..Sample::default()
                }
            })
            .collect();
        let metrics = compute(&trace, &[], &plan.timeline.steps, &MetricSettings::spec(0.0));
        (plan, metrics, trace)
    }

    fn by_name<'a>(checks: &'a [Check], limit: &str) -> &'a Check {
        checks.iter().find(|c| c.name.starts_with(&format!("envelope {limit} "))).unwrap()
    }

    #[test]
    fn a_departure_that_stays_finite_fails_every_limit_it_breaks() {
        // θ runs away to −124° (the wrong way) at 30°/s, saturated from 1.5 s.
        let (plan, m, trace) =
            flown(|t| if t < 1.0 { 0.0 } else { (-30.0 * (t - 1.0)).max(-124.0).to_radians() }, |t| t > 1.5);
        let checks = envelope_checks(&plan, &EnvelopeDefaults::default(), &m, &trace, 0.0);
        let names: Vec<&str> = checks.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(checks.len(), 5, "{names:?}");
        for limit in ["pitch_deg", "saturation_fraction", "wrong_way_pct", "step_error_pct"] {
            let c = by_name(&checks, limit);
            assert_eq!((c.verdict, c.kind.as_str()), (Verdict::Fail, "envelope"), "{c:?}");
            assert!(c.margin.unwrap() < 0.0 && c.message.starts_with("departed: "), "{c:?}");
        }
        let pitch = by_name(&checks, "pitch_deg");
        assert!(
            (pitch.measured.unwrap() - 124.0).abs() < 0.1 && pitch.first_failure_s.is_some(),
            "{pitch:?}"
        );
        assert_eq!(by_name(&checks, "wrong_way_pct").step.map(|s| s.index), Some(0));
        assert_eq!(by_name(&checks, "pitch_rate_deg_s").verdict, Verdict::Pass, "30°/s is inside 120");
    }

    #[test]
    fn a_good_step_passes_and_a_relaxed_limit_says_why() {
        let good = |t: f64| if t < 1.0 { 0.0 } else { 3f64.to_radians() * (1.0 - (-(t - 1.0) / 0.3).exp()) };
        let (mut plan, m, trace) = flown(good, |t| (1.0..1.5).contains(&t));
        let checks = envelope_checks(&plan, &EnvelopeDefaults::default(), &m, &trace, 0.0);
        assert!(checks.iter().all(|c| c.verdict == Verdict::Pass), "{checks:?}");
        // Tightened below the run's 10% saturation: fails, at the script's place.
        let at = plan::Loc { line: 4, column: 1, module: None };
        plan.timeline.envelope = Some(EnvelopeChange {
            limits: [("saturation_fraction".to_string(), 0.05), ("pitch_deg".to_string(), 45.0)].into(),
            reason: Some("a fast-manoeuvre test".into()),
            at: Some(at.clone()),
        });
        let checks = envelope_checks(&plan, &EnvelopeDefaults::default(), &m, &trace, 0.0);
        let sat = by_name(&checks, "saturation_fraction");
        assert_eq!((sat.verdict, sat.at.as_ref()), (Verdict::Fail, Some(&at)));
        let pitch = by_name(&checks, "pitch_deg");
        assert!(
            pitch.message.ends_with("relaxed from 30 deg (the built-in default): a fast-manoeuvre test"),
            "{}",
            pitch.message
        );
        // Open loop: the vehicle is held, only pitch and pitch rate are judged.
        plan.timeline.open_loop = true;
        let names: Vec<String> = envelope_checks(&plan, &EnvelopeDefaults::default(), &m, &trace, 0.0)
            .into_iter()
            .map(|c| c.name)
            .collect();
        assert_eq!(names, ["envelope pitch_deg <= 45 deg", "envelope pitch_rate_deg_s <= 120 deg/s"]);
    }

    #[test]
    fn a_vehicle_file_with_a_tighter_envelope_fails_a_run_the_default_passes() {
        // A good 3° step with the cavitator saturated 10% of the run.
        let good = |t: f64| if t < 1.0 { 0.0 } else { 3f64.to_radians() * (1.0 - (-(t - 1.0) / 0.3).exp()) };
        let (plan, m, trace) = flown(good, |t| (1.0..1.6).contains(&t));
        let builtin = envelope_checks(&plan, &EnvelopeDefaults::default(), &m, &trace, 0.0);
        assert!(builtin.iter().all(|c| c.verdict == Verdict::Pass), "{builtin:?}");
        assert!(by_name(&builtin, "pitch_deg").message.ends_with("; bound from the built-in default"));
        let vehicle = model::vehicle::EnvelopeConfig {
            max_pitch_deg: Some(2.0),
            max_pitch_rate_dps: None,
            max_saturation_fraction: Some(0.05),
        };
        let d = EnvelopeDefaults::derive(Some(&vehicle), None);
        let checks = envelope_checks(&plan, &d, &m, &trace, 0.0);
        for (limit, bound) in [("pitch_deg", "<= 2 deg"), ("saturation_fraction", "<= 0.05")] {
            let c = by_name(&checks, limit);
            assert_eq!((c.verdict, c.bound.as_str()), (Verdict::Fail, bound), "{c:?}");
            assert!(c.message.ends_with("; bound from the vehicle file"), "{}", c.message);
        }
        let rate = by_name(&checks, "pitch_rate_deg_s");
        assert_eq!(rate.verdict, Verdict::Pass);
        assert!(rate.message.ends_with("; bound from the built-in default"), "{}", rate.message);
        // On a rig run a tighter rig limit wins, and says so.
        let rig = plan::RigEnvelope { pitch_deg: None, pitch_rate_deg_s: Some(1.0) };
        let checks =
            envelope_checks(&plan, &EnvelopeDefaults::derive(Some(&vehicle), Some(&rig)), &m, &trace, 0.0);
        let rate = by_name(&checks, "pitch_rate_deg_s");
        assert_eq!((rate.verdict, rate.bound.as_str()), (Verdict::Fail, "<= 1 deg/s"), "{rate:?}");
        assert!(rate.message.ends_with("; bound from the rig limits"), "{}", rate.message);
    }
}
