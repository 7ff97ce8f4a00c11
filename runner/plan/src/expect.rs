//! Expectations on stored metrics (numeric limit checks) and temporal assertions on
//! signals (bounds over windows tied to steps or segments, trigger–response style).

use crate::timeline::{TIME_EPS_S, Timeline};
use crate::{Loc, metric_info};
use serde::{Deserialize, Serialize};
use std::fmt;

/// A check of one metric of the run (or of a segment) against a limit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Expectation {
    /// A name from [`crate::METRIC_NAMES`]; the limit is in its unit.
    pub metric: String,
    pub comparison: Comparison,
    #[serde(default)]
    pub scope: Scope,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<Loc>,
}

/// How the measured value must compare with the limit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op")]
pub enum Comparison {
    #[serde(rename = "<")]
    Lt { bound: f64 },
    #[serde(rename = "<=")]
    Le { bound: f64 },
    #[serde(rename = ">")]
    Gt { bound: f64 },
    #[serde(rename = ">=")]
    Ge { bound: f64 },
    /// |measured − value| within the tolerance (EQ with a tolerance).
    #[serde(rename = "near")]
    Near { value: f64, tolerance: Tolerance },
    /// No bound: the value is recorded and shown (`report(metric)`), never judged.
    #[serde(rename = "report")]
    Report,
}

/// A bound as numbers, for JSON: `{"op": "<", "value": 25, "unit": "%"}`; a `near` bound
/// also has its tolerance (in `tolerance_unit`: the metric's unit or `%` of the value).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Limit {
    pub op: String,
    pub value: f64,
    pub unit: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance_unit: Option<String>,
}

/// A tolerance in the metric's unit, or in percent of the expected value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Tolerance {
    Abs(f64),
    Pct(f64),
}

/// What a metric is computed over.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scope {
    /// The whole run.
    #[default]
    Run,
    /// The named segment only (per-step metrics: the steps that start in it).
    Segment(String),
    /// One pitch step, by its 0-based index (`expect_step(i, …)`; per-step metrics only).
    Step(usize),
}

/// The comparison operators a script may write.
pub const COMPARISON_OPS: &[&str] = &["<", "<=", ">", ">="];

impl Comparison {
    /// From a script's operator and limit.
    pub fn parse(op: &str, bound: f64) -> Result<Self, crate::PlanError> {
        Ok(match op {
            "<" => Self::Lt { bound },
            "<=" => Self::Le { bound },
            ">" => Self::Gt { bound },
            ">=" => Self::Ge { bound },
            _ => return Err(crate::PlanError::UnknownComparison(op.to_string())),
        })
    }

    /// Whether a measured value passes (NaN never does).
    pub fn holds(&self, measured: f64) -> bool {
        match *self {
            Self::Lt { bound } => measured < bound,
            Self::Le { bound } => measured <= bound,
            Self::Gt { bound } => measured > bound,
            Self::Ge { bound } => measured >= bound,
            Self::Near { value, tolerance } => (measured - value).abs() <= tolerance.absolute(value),
            Self::Report => true,
        }
    }

    /// How far a measured value is inside the bound, in the metric's unit: positive passes
    /// with room, negative fails by that much (None for a report or a non-finite value).
    pub fn margin(&self, measured: f64) -> Option<f64> {
        let m = match *self {
            Self::Lt { bound } | Self::Le { bound } => bound - measured,
            Self::Gt { bound } | Self::Ge { bound } => measured - bound,
            Self::Near { value, tolerance } => tolerance.absolute(value) - (measured - value).abs(),
            Self::Report => return None,
        };
        m.is_finite().then_some(m)
    }

    /// The bound as numbers in `unit` (None for a report).
    pub fn limit(&self, unit: &str) -> Option<Limit> {
        let l = |op: &str, value: f64| Limit {
            op: op.into(),
            value,
            unit: unit.into(),
            tolerance: None,
            tolerance_unit: None,
        };
        Some(match *self {
            Self::Lt { bound } => l("<", bound),
            Self::Le { bound } => l("<=", bound),
            Self::Gt { bound } => l(">", bound),
            Self::Ge { bound } => l(">=", bound),
            Self::Near { value, tolerance } => {
                let (t, u) = match tolerance {
                    Tolerance::Abs(t) => (t, unit),
                    Tolerance::Pct(p) => (p, "%"),
                };
                Limit { tolerance: Some(t), tolerance_unit: Some(u.into()), ..l("near", value) }
            }
            Self::Report => return None,
        })
    }
}

impl Tolerance {
    /// The tolerance in the metric's unit around `value`.
    pub fn absolute(self, value: f64) -> f64 {
        match self {
            Self::Abs(t) => t,
            Self::Pct(p) => value.abs() * p / 100.0,
        }
    }
}

/// A bound as a person reads it: at most 10 significant digits, no trailing zeros, so a
/// degree bound converted from radians reads `6`, not `6.000000000000001`.
pub fn bound_text(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let magnitude = x.abs().log10().floor() as i32;
    let decimals = (9 - magnitude).clamp(0, 15) as usize;
    let s = format!("{x:.decimals$}");
    let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.') } else { &s };
    if s == "-0" { "0".into() } else { s.to_string() }
}

/// A bound with its unit, the one way `check`, `run` and the reports show it: `< 10 %`,
/// `near 5 ± 1 deg`, `near 5 ± 10 %`.
impl fmt::Display for Limit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let unit = |u: &str| if u.is_empty() || u == "1" { String::new() } else { format!(" {u}") };
        match (self.tolerance, &self.tolerance_unit) {
            (Some(t), Some(tu)) => write!(
                f,
                "= {}{} ± {}{}",
                bound_text(self.value),
                if tu == "%" { unit(&self.unit) } else { String::new() },
                bound_text(t),
                unit(tu)
            ),
            _ => write!(f, "{} {}{}", self.op, bound_text(self.value), unit(&self.unit)),
        }
    }
}

impl fmt::Display for Comparison {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = |x: &f64| bound_text(*x);
        match self {
            Self::Lt { bound } => write!(f, "< {}", n(bound)),
            Self::Le { bound } => write!(f, "<= {}", n(bound)),
            Self::Gt { bound } => write!(f, "> {}", n(bound)),
            Self::Ge { bound } => write!(f, ">= {}", n(bound)),
            Self::Near { value, tolerance: Tolerance::Abs(t) } => write!(f, "= {} ± {}", n(value), n(t)),
            Self::Near { value, tolerance: Tolerance::Pct(p) } => write!(f, "= {} ± {}%", n(value), n(p)),
            Self::Report => write!(f, "(reported)"),
        }
    }
}

impl fmt::Display for Expectation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let unit = metric_info(&self.metric).map_or("", |m| m.unit);
        match self.comparison {
            Comparison::Report => write!(f, "report {}", self.metric)?,
            c => write!(f, "{} {c} {unit}", self.metric)?,
        }
        match &self.scope {
            Scope::Run => {}
            Scope::Segment(s) => write!(f, " in segment '{s}'")?,
            Scope::Step(i) => write!(f, " at step #{i}")?,
        }
        Ok(())
    }
}

/// A bound on a signal that must hold at every sample inside a window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Assertion {
    pub signal: Signal,
    pub bound: SignalBound,
    pub window: Window,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<Loc>,
}

/// A recorded signal an assertion may watch; all in radians (q in rad/s).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Signal {
    /// Pitch angle relative to trim.
    Theta,
    /// Tracking error θ_ref − θ.
    ThetaErr,
    /// Pitch rate.
    Q,
    /// Actual cavitator deflection.
    Cav,
    /// Commanded cavitator deflection.
    CavCmd,
    /// Actual fin deflection.
    Fin,
}

impl Signal {
    /// The names a script may use.
    pub const NAMES: &'static [&'static str] = &["theta", "theta_err", "q", "cav", "cav_cmd", "fin"];

    /// From a script's name.
    pub fn parse(name: &str) -> Result<Self, crate::PlanError> {
        Ok(match name {
            "theta" => Self::Theta,
            "theta_err" => Self::ThetaErr,
            "q" => Self::Q,
            "cav" => Self::Cav,
            "cav_cmd" => Self::CavCmd,
            "fin" => Self::Fin,
            _ => return Err(crate::PlanError::UnknownSignal(name.to_string())),
        })
    }

    /// The script's name.
    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// The SI unit of the signal.
    pub fn unit(self) -> &'static str {
        if self == Self::Q { "rad/s" } else { "rad" }
    }
}

/// `signal op value`, or `|signal| op value` for the `abs` operators.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SignalBound {
    pub op: BoundOp,
    /// In the signal's unit (radians).
    pub value: f64,
}

/// The operators of a signal bound.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum BoundOp {
    #[serde(rename = "<")]
    Lt,
    #[serde(rename = "<=")]
    Le,
    #[serde(rename = ">")]
    Gt,
    #[serde(rename = ">=")]
    Ge,
    #[serde(rename = "abs<")]
    AbsLt,
    #[serde(rename = "abs<=")]
    AbsLe,
}

impl BoundOp {
    /// The operators a script may write.
    pub const NAMES: &'static [&'static str] = &["<", "<=", ">", ">=", "abs<", "abs<="];

    /// From a script's operator.
    pub fn parse(op: &str) -> Result<Self, crate::PlanError> {
        Ok(match op {
            "<" => Self::Lt,
            "<=" => Self::Le,
            ">" => Self::Gt,
            ">=" => Self::Ge,
            "abs<" => Self::AbsLt,
            "abs<=" => Self::AbsLe,
            _ => return Err(crate::PlanError::UnknownOperator(op.to_string())),
        })
    }

    /// The script's operator.
    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }
}

impl SignalBound {
    /// The quantity compared: the sample, or its magnitude for the `abs` operators.
    pub fn measure(&self, x: f64) -> f64 {
        match self.op {
            BoundOp::AbsLt | BoundOp::AbsLe => x.abs(),
            _ => x,
        }
    }

    /// Whether one sample passes (NaN never does).
    pub fn holds(&self, x: f64) -> bool {
        let m = self.measure(x);
        match self.op {
            BoundOp::Lt | BoundOp::AbsLt => m < self.value,
            BoundOp::Le | BoundOp::AbsLe => m <= self.value,
            BoundOp::Gt => m > self.value,
            BoundOp::Ge => m >= self.value,
        }
    }

    /// Whether the worst sample is the largest (upper bounds) or the smallest.
    pub fn is_upper(&self) -> bool {
        !matches!(self.op, BoundOp::Gt | BoundOp::Ge)
    }
}

/// When an assertion applies.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "window", rename_all = "snake_case")]
pub enum Window {
    /// The whole run.
    Run,
    /// From `from_s` to `to_s` after the start of the run.
    Between { from_s: f64, to_s: f64 },
    /// Inside the named segment, from `after_s` after its start.
    Segment { label: String, after_s: f64 },
    /// After each pitch step (the trigger): from `after_s` after the jump for `for_s`
    /// (or until the step ends, when absent).
    EachStep {
        after_s: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        for_s: Option<f64>,
    },
}

/// One absolute time interval of a window; `step` names the step that triggered it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    pub start_s: f64,
    pub end_s: f64,
    pub step: Option<usize>,
}

impl Window {
    /// The absolute intervals the window covers in this timeline (empty ones left out).
    pub fn intervals(&self, tl: &Timeline) -> Vec<Interval> {
        let clip = |start: f64, end: f64, step| {
            let end = end.min(tl.duration_s);
            (end - start > TIME_EPS_S).then_some(Interval { start_s: start, end_s: end, step })
        };
        match self {
            Self::Run => clip(0.0, tl.duration_s, None).into_iter().collect(),
            Self::Between { from_s, to_s } => clip(*from_s, *to_s, None).into_iter().collect(),
            Self::Segment { label, after_s } => {
                tl.segment(label).and_then(|s| clip(s.start_s + after_s, s.end_s, None)).into_iter().collect()
            }
            Self::EachStep { after_s, for_s } => tl
                .steps
                .iter()
                .filter_map(|s| {
                    let start = s.t_s + after_s;
                    let end = for_s.map_or(s.end_s, |d| (start + d).min(s.end_s));
                    clip(start, end, Some(s.index))
                })
                .collect(),
        }
    }
}

impl Window {
    /// The window as an engineer would say it, as `check` and `run` both show it.
    pub fn text(&self) -> String {
        match self {
            Window::Run => "over the whole run".into(),
            Window::Between { from_s, to_s } => format!("from {from_s} s to {to_s} s"),
            Window::Segment { label, after_s } => {
                format!("in segment '{label}' from {after_s} s after its start")
            }
            Window::EachStep { after_s, for_s: None } => {
                format!("from {after_s} s after each step to its end")
            }
            Window::EachStep { after_s, for_s: Some(d) } => {
                format!("from {after_s} s after each step for {d} s")
            }
        }
    }
}

impl Assertion {
    /// The bound in degrees (deg/s for q), the unit at the surface: the one formatting of a
    /// bound that `check`, `run` and the JSON share.
    pub fn limit(&self) -> Limit {
        let unit = if self.signal == Signal::Q { "deg/s" } else { "deg" };
        Limit {
            op: self.bound.op.name().into(),
            value: self.bound.value.to_degrees(),
            unit: unit.into(),
            tolerance: None,
            tolerance_unit: None,
        }
    }
}

/// `q abs< 40 deg/s over the whole run`: the signal, its bound in degrees and the window,
/// the name the run's check carries too.
impl fmt::Display for Assertion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {} {}", self.signal.name(), self.limit(), self.window.text())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::timeline::{Step, Timeline};

    #[test]
    fn comparisons_hold_as_written() {
        assert!(Comparison::parse("<", 20.0).unwrap().holds(11.0));
        assert!(!Comparison::parse("<", 20.0).unwrap().holds(20.0));
        assert!(Comparison::parse("<=", 20.0).unwrap().holds(20.0));
        assert!(Comparison::parse(">", 90.0).unwrap().holds(95.0));
        assert!(!Comparison::parse(">=", 90.0).unwrap().holds(f64::NAN));
        let near = Comparison::Near { value: 0.9, tolerance: Tolerance::Pct(10.0) };
        assert!(near.holds(0.95) && !near.holds(1.0));
        assert!(Comparison::parse("==", 1.0).unwrap_err().to_string().contains("expect_near"));
    }

    #[test]
    fn margins_are_positive_inside_the_bound_and_negative_outside() {
        assert_eq!(Comparison::Lt { bound: 25.0 }.margin(20.0), Some(5.0));
        assert_eq!(Comparison::Ge { bound: 90.0 }.margin(85.0), Some(-5.0));
        let near = Comparison::Near { value: 10.0, tolerance: Tolerance::Pct(10.0) };
        assert_eq!(near.margin(10.5), Some(0.5));
        assert_eq!(Comparison::Report.margin(3.0), None);
        assert_eq!(Comparison::Lt { bound: 1.0 }.margin(f64::NAN), None);
        let l = Comparison::Lt { bound: 25.0 }.limit("%").unwrap();
        let j = serde_json::to_value(&l).unwrap();
        assert_eq!(j, serde_json::json!({"op": "<", "value": 25.0, "unit": "%"}));
        let l = near.limit("deg").unwrap();
        assert_eq!((l.tolerance, l.tolerance_unit.as_deref()), (Some(10.0), Some("%")));
    }

    #[test]
    fn abs_bounds_measure_magnitudes() {
        let b = SignalBound { op: BoundOp::AbsLt, value: 0.01 };
        assert!(b.holds(-0.005) && !b.holds(-0.02) && b.is_upper());
        let g = SignalBound { op: BoundOp::Ge, value: 0.0 };
        assert!(g.holds(0.0) && !g.is_upper());
    }

    #[test]
    fn step_windows_start_after_the_trigger_and_stop_at_the_step_end() {
        let step = |index, t_s, end_s| Step { index, t_s, end_s, from_rad: 0.0, to_rad: 0.1, segment: None };
        let tl = Timeline {
            duration_s: 10.0,
            steps: vec![step(0, 1.0, 5.0), step(1, 5.0, 6.0)],
            ..Default::default()
        };
        let w = Window::EachStep { after_s: 2.0, for_s: None };
        assert_eq!(w.intervals(&tl), vec![Interval { start_s: 3.0, end_s: 5.0, step: Some(0) }]);
        let w = Window::EachStep { after_s: 0.5, for_s: Some(1.0) };
        let iv = w.intervals(&tl);
        assert_eq!(iv.len(), 2);
        assert_eq!((iv[0].start_s, iv[0].end_s), (1.5, 2.5));
        assert_eq!((iv[1].start_s, iv[1].end_s), (5.5, 6.0));
    }
}

#[cfg(test)]
mod bound_text_tests {
    use super::bound_text;

    #[test]
    fn bounds_read_rounded() {
        assert_eq!(bound_text(6.000000000000001), "6");
        assert_eq!(bound_text(1.5000000000000002), "1.5");
        assert_eq!(bound_text(0.1), "0.1");
        assert_eq!(bound_text(-20.0), "-20");
        assert_eq!(bound_text(1.23456789012e-5), "0.0000123456789");
        assert_eq!(bound_text(123456.5), "123456.5");
    }

    #[test]
    fn a_bound_reads_with_its_unit_and_a_rate_in_degrees_per_second() {
        use super::{Assertion, BoundOp, Comparison, Signal, SignalBound, Tolerance, Window};
        let lt = Comparison::Lt { bound: 10.0 }.limit("%").unwrap();
        assert_eq!(lt.to_string(), "< 10 %");
        let near = Comparison::Near { value: 5.0, tolerance: Tolerance::Abs(1.0) }.limit("deg").unwrap();
        assert_eq!(near.to_string(), "= 5 ± 1 deg");
        let pct = Comparison::Near { value: 5.0, tolerance: Tolerance::Pct(10.0) }.limit("deg").unwrap();
        assert_eq!(pct.to_string(), "= 5 deg ± 10 %");
        assert_eq!(Comparison::Lt { bound: 0.5 }.limit("1").unwrap().to_string(), "< 0.5");
        let q = Assertion {
            signal: Signal::Q,
            bound: SignalBound { op: BoundOp::AbsLt, value: 40f64.to_radians() },
            window: Window::Run,
            at: None,
        };
        assert_eq!(q.to_string(), "q abs< 40 deg/s over the whole run");
    }
}
