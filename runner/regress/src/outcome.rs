//! What a suite run found: one test case per scenario run (and one per robustness
//! entry), each with its verdict and findings; the text summary and the exit code.

use super::baseline::{Judge, StatBaseline, TraceBaseline, TraceSettings};
use super::compare::MetricComparison;
use super::robust::Stat;
use super::signal::TraceComparison;
use chart::text::num;
use serde_json::Value;
use sim::verdict::{Check, Verdict};
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::PathBuf;

/// What a test case stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CaseKind {
    /// One nominal run: a scenario, or one point of its sweep.
    Run,
    /// A robustness entry: N runs judged by a statistic.
    Robust,
    /// A scenario that could not run at all, or a baseline entry without a scenario.
    Scenario,
}

/// What kind of thing failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FindingKind {
    /// One of the scenario's own expectations or assertions.
    Check,
    /// A metric moved beyond its tolerance (a regression).
    Regression,
    /// A metric of the baseline the run did not measure.
    MissingMetric,
    /// The θ trace left its band.
    Trace,
    /// A model-agreement floor.
    Agreement,
    /// A robustness statistic or check count.
    Robust,
    /// The baseline has nothing (or something else) for this run.
    Baseline,
    /// The run could not be made.
    Error,
}

impl FindingKind {
    /// A short label for reports.
    pub fn label(self) -> &'static str {
        match self {
            Self::Check => "check",
            Self::Regression => "regression",
            Self::MissingMetric => "missing metric",
            Self::Trace => "trace",
            Self::Agreement => "agreement",
            Self::Robust => "robustness",
            Self::Baseline => "baseline",
            Self::Error => "error",
        }
    }
}

/// One failure (or error) of a test case.
#[derive(Clone, Debug, PartialEq)]
pub struct Finding {
    pub kind: FindingKind,
    /// `fail` or `error`.
    pub verdict: Verdict,
    pub message: String,
    /// For a metric: its name, baseline, measured value and the tolerance as written.
    pub metric: Option<String>,
    pub baseline: Option<f64>,
    pub measured: Option<f64>,
    pub tolerance: Option<String>,
    /// For a run's check: where its bound came from (the script, or an envelope default's source).
    pub bound_from: Option<plan::EnvelopeSource>,
}

impl Finding {
    /// A failure with only a message.
    pub fn fail(kind: FindingKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            verdict: Verdict::Fail,
            message: message.into(),
            metric: None,
            baseline: None,
            measured: None,
            tolerance: None,
            bound_from: None,
        }
    }

    /// An error with only a message.
    pub fn error(message: impl Into<String>) -> Self {
        Self { verdict: Verdict::Error, ..Self::fail(FindingKind::Error, message) }
    }
}

/// A model-agreement floor and what the run measured.
#[derive(Clone, Debug, PartialEq)]
pub struct FloorCheck {
    pub metric: String,
    pub floor: f64,
    pub measured: Option<f64>,
    pub ok: bool,
}

/// One metric of a robustness entry: the statistics now and in the baseline.
#[derive(Clone, Debug, PartialEq)]
pub struct RobustRow {
    pub metric: String,
    pub stat: Stat,
    pub baseline: Option<StatBaseline>,
    /// The judged statistic's value.
    pub judged: f64,
    pub ok: bool,
}

/// θ of a nominal run beside its baseline, for the plots (degrees from trim).
#[derive(Clone, Debug, PartialEq)]
pub struct PlotData {
    pub t: Vec<f64>,
    pub theta_deg: Vec<f64>,
    pub theta_ref_deg: Vec<f64>,
    pub baseline: Option<TraceBaseline>,
    pub settings: TraceSettings,
    pub shift_s: f64,
}

/// One test case.
#[derive(Clone, Debug, PartialEq)]
pub struct CaseReport {
    pub name: String,
    pub scenario: String,
    /// `suite.scenario`, as JUnit wants it.
    pub classname: String,
    pub kind: CaseKind,
    pub verdict: Verdict,
    pub time_s: f64,
    /// Swept values of the point (empty without a sweep).
    pub params: BTreeMap<String, Value>,
    pub seed: Option<u64>,
    pub checks: Vec<Check>,
    pub metrics: Vec<MetricComparison>,
    pub trace: Option<TraceComparison>,
    pub agreement: Vec<FloorCheck>,
    /// For a robustness entry: how many runs, which statistic, and each metric's statistics.
    pub robust_runs: usize,
    pub judge: Option<Judge>,
    pub robust: Vec<RobustRow>,
    pub findings: Vec<Finding>,
    pub plot: Option<PlotData>,
    /// The jobs (scenario, point, robust run) whose runs this case judged.
    pub jobs: Vec<super::exec::JobKey>,
}

impl CaseReport {
    /// An empty case that findings are added to.
    pub fn new(name: String, scenario: &str, suite: &str, kind: CaseKind) -> Self {
        Self {
            name,
            scenario: scenario.to_string(),
            classname: format!("{suite}.{scenario}"),
            kind,
            verdict: Verdict::Pass,
            time_s: 0.0,
            params: BTreeMap::new(),
            seed: None,
            checks: Vec::new(),
            metrics: Vec::new(),
            trace: None,
            agreement: Vec::new(),
            robust_runs: 0,
            judge: None,
            robust: Vec::new(),
            findings: Vec::new(),
            plot: None,
            jobs: Vec::new(),
        }
    }

    /// Adds a finding; the verdict is the highest of them.
    pub fn push(&mut self, f: Finding) {
        self.verdict = self.verdict.max(f.verdict);
        self.findings.push(f);
    }

    /// The findings that are regressions (a metric moved or went missing).
    pub fn regressions(&self) -> impl Iterator<Item = &Finding> {
        self.findings
            .iter()
            .filter(|f| matches!(f.kind, FindingKind::Regression | FindingKind::MissingMetric))
    }
}

/// The whole suite run.
#[derive(Clone, Debug, PartialEq)]
pub struct SuiteReport {
    pub name: String,
    pub dir: PathBuf,
    pub baseline: PathBuf,
    pub cases: Vec<CaseReport>,
    /// Wall-clock time of the whole suite, s.
    pub time_s: f64,
    /// Set when this run wrote the baseline.
    pub updated: bool,
    pub notes: Vec<String>,
    /// Version, commit, host and times: what the reports say they came from.
    pub provenance: model::provenance::Provenance,
}

impl SuiteReport {
    /// When the suite started, ms since the epoch (judged at `provenance.judged_ms`, `time_s` before).
    pub fn started_ms(&self) -> i64 {
        let took = if self.time_s.is_finite() { (self.time_s * 1000.0).round() as i64 } else { 0 };
        self.provenance.judged_ms - took.max(0)
    }
}

impl SuiteReport {
    /// Cases that failed (and did not error).
    pub fn failures(&self) -> usize {
        self.cases.iter().filter(|c| c.verdict == Verdict::Fail).count()
    }

    /// Cases that could not be made.
    pub fn errors(&self) -> usize {
        self.cases.iter().filter(|c| c.verdict >= Verdict::Aborted).count()
    }

    /// The suite's verdict: the highest of its cases.
    pub fn verdict(&self) -> Verdict {
        self.cases.iter().map(|c| c.verdict).max().unwrap_or(Verdict::Pass)
    }

    /// 0 when every case passed, 1 when any failed, 2 when any could not be made.
    pub fn exit_code(&self) -> u8 {
        match self.verdict() {
            Verdict::NotSet | Verdict::Pass => 0,
            Verdict::Inconclusive | Verdict::Fail => 1,
            Verdict::Aborted | Verdict::Error => 2,
        }
    }

    /// The summary printed on the terminal: one line per case, its findings below it.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        for c in &self.cases {
            let _ = writeln!(s, "{:<5} {} ({:.2} s)", c.verdict.name().to_uppercase(), c.name, c.time_s);
            for f in &c.findings {
                let _ = writeln!(s, "      {}: {}", f.kind.label(), f.message);
            }
            for m in c.metrics.iter().filter(|m| m.improved) {
                let _ = writeln!(s, "      improvement: {}", m.message());
            }
            if c.kind == CaseKind::Robust {
                for r in &c.robust {
                    let _ = writeln!(
                        s,
                        "      {:<28} worst {:>10}  p50 {:>10}  p95 {:>10}{}",
                        r.metric,
                        num(r.stat.worst),
                        num(r.stat.p50),
                        num(r.stat.p95),
                        if r.ok { "" } else { "  <- moved" }
                    );
                }
            }
        }
        for n in &self.notes {
            let _ = writeln!(s, "note: {n}");
        }
        let _ = write!(
            s,
            "{}: {} test cases, {} failed, {} errors in {:.1} s{}",
            self.verdict().name().to_uppercase(),
            self.cases.len(),
            self.failures(),
            self.errors(),
            self.time_s,
            if self.updated {
                format!(" (baseline written: {})", self.baseline.display())
            } else {
                String::new()
            }
        );
        s
    }
}
