//! Campaign statistics: for every metric of a set of runs its mean, standard deviation,
//! extremes, 5/50/95th percentiles and a histogram; for every check as the script wrote it
//! (a bound that differs per point is still one check) the fraction of the runs that have it
//! that pass it, with a 95% Wilson score interval. Pure functions of the runs' results,
//! used by `hssv run`, the server's campaigns and anything else that judges a sweep.

use super::RunResult;
use serde::{Deserialize, Serialize};
use sim::verdict::Verdict;
use std::collections::BTreeMap;

/// z of a two-sided 95% normal interval.
pub const Z95: f64 = 1.959_963_984_540_054;
/// Most bins a histogram gets (fewer for few values: ⌈√n⌉).
pub const MAX_BINS: usize = 20;

/// The distribution of one metric over the runs that measured it (finite values only).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "utoipa", derive(utoipa::ToSchema))]
pub struct MetricStats {
    /// Runs with a finite value.
    pub count: usize,
    /// Runs whose value was not finite (left out of every figure).
    pub non_finite: usize,
    pub mean: f64,
    /// Sample standard deviation (n − 1; 0 for one value).
    pub std: f64,
    pub min: f64,
    pub max: f64,
    /// Percentiles by linear interpolation between order statistics (numpy's default).
    pub p5: f64,
    pub p50: f64,
    pub p95: f64,
    pub histogram: Histogram,
}

/// Equal-width bins from `min` to `max`; the last bin includes `max`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "utoipa", derive(utoipa::ToSchema))]
pub struct Histogram {
    /// Bin edges, one more than `counts`.
    pub edges: Vec<f64>,
    pub counts: Vec<usize>,
}

/// How many runs pass one check, with its 95% Wilson score interval.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "utoipa", derive(utoipa::ToSchema))]
pub struct CheckStats {
    /// The check's name; where its bound differs per point, the differing words read `(per point)`.
    pub name: String,
    /// Where the script wrote it (`line:column`), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<String>,
    /// Runs whose check passed.
    pub passed: usize,
    /// The runs that have the check (a run that errored before it was judged is counted in
    /// the verdict's row, not here).
    pub runs: usize,
    /// passed / runs.
    pub fraction: f64,
    /// The 95% Wilson score interval of the pass fraction.
    pub ci95_low: f64,
    pub ci95_high: f64,
}

/// The statistics of a campaign: every metric and every check over its runs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "utoipa", derive(utoipa::ToSchema))]
pub struct CampaignStats {
    pub runs: usize,
    /// Runs whose verdict is pass (or not set: nothing to judge), with its interval.
    pub passed: CheckStats,
    /// Metric name → its distribution.
    pub metrics: BTreeMap<String, MetricStats>,
    /// One entry per check name, in first-seen order.
    pub checks: Vec<CheckStats>,
    /// The script's campaign checks (`expect_campaign`, `expect_pass_fraction`), judged.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub judged: Vec<JudgedCheck>,
    /// The campaign checks' verdict (pass, fail, inconclusive), when the script has any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub verdict: Option<String>,
    /// Each run's place and metrics, for the checks that compare points (not stored: the
    /// runs hold them).
    #[serde(skip)]
    #[cfg_attr(feature = "utoipa", schema(ignore))]
    pub points: Vec<PointValues>,
}

/// One run of a campaign as the point-comparing checks see it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointValues {
    /// The sweep point, when known.
    pub index: Option<usize>,
    /// Its swept values.
    pub params: BTreeMap<String, serde_json::Value>,
    pub metrics: BTreeMap<String, f64>,
}

/// One campaign check as stored with the statistics.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "utoipa", derive(utoipa::ToSchema))]
pub struct JudgedCheck {
    pub name: String,
    /// pass, fail or inconclusive.
    pub verdict: String,
    pub measured: Option<f64>,
    pub bound: String,
    /// How far inside the bound (negative: outside).
    pub margin: Option<f64>,
    /// Where the script wrote it (`line:column`).
    pub at: Option<String>,
    pub message: String,
}

/// The 95% Wilson score interval of `passed` successes in `n` trials ((0, 1) for none).
pub fn wilson(passed: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (passed.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// The `q`-quantile (0 ≤ q ≤ 1) of sorted values, interpolated linearly between neighbours.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        n => {
            let h = (n - 1) as f64 * q.clamp(0.0, 1.0);
            let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
            sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
        }
    }
}

/// The distribution of `values` (non-finite ones counted apart); None when none is finite.
pub fn describe(values: &[f64]) -> Option<MetricStats> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    let non_finite = values.len() - v.len();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let mean = v.iter().sum::<f64>() / n as f64;
    let var = if n > 1 { v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64 } else { 0.0 };
    let (min, max) = (v[0], v[n - 1]);
    Some(MetricStats {
        count: n,
        non_finite,
        mean,
        std: var.sqrt(),
        min,
        max,
        p5: quantile(&v, 0.05),
        p50: quantile(&v, 0.50),
        p95: quantile(&v, 0.95),
        histogram: histogram(&v, min, max),
    })
}

fn histogram(v: &[f64], min: f64, max: f64) -> Histogram {
    let bins = if max > min { ((v.len() as f64).sqrt().ceil() as usize).clamp(1, MAX_BINS) } else { 1 };
    let width = (max - min) / bins as f64;
    let edges = (0..=bins).map(|i| if i == bins { max } else { min + width * i as f64 }).collect();
    let mut counts = vec![0; bins];
    for &x in v {
        let i = if width > 0.0 { ((x - min) / width) as usize } else { 0 };
        counts[i.min(bins - 1)] += 1;
    }
    Histogram { edges, counts }
}

pub(crate) fn pass_stats(name: &str, passed: usize, runs: usize) -> CheckStats {
    let (ci95_low, ci95_high) = wilson(passed, runs);
    let fraction = if runs == 0 { 0.0 } else { passed as f64 / runs as f64 };
    CheckStats { name: name.to_string(), at: None, passed, runs, fraction, ci95_low, ci95_high }
}

/// One check of one run, as the statistics count it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObservedCheck {
    pub name: String,
    /// `metric`, `assertion`, `envelope`, …
    pub kind: String,
    /// Where the script wrote it (`line:column`), when known: what makes two points' checks one.
    pub at: Option<String>,
    pub passed: bool,
}

impl ObservedCheck {
    /// A check as the statistics count it; `None` for a report, which records a value and
    /// judges nothing.
    pub fn counted(name: String, kind: String, at: Option<String>, passed: bool) -> Option<Self> {
        (kind != "report").then_some(Self { name, kind, at, passed })
    }

    /// What identifies the check across points: its kind and place in the script, else its name.
    fn key(&self) -> (String, String) {
        match &self.at {
            Some(at) => (self.kind.clone(), at.clone()),
            None => (self.kind.clone(), format!("#{}", self.name)),
        }
    }
}

/// The name of a check written once whose text differs per point: the words all share, with
/// the differing ones as `(per point)`.
fn common_name(first: &str, other: &str) -> String {
    if first == other {
        return first.to_string();
    }
    let (a, b): (Vec<&str>, Vec<&str>) = (first.split(' ').collect(), other.split(' ').collect());
    let pre = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let max_suf = a.len().min(b.len()) - pre;
    let suf = a.iter().rev().zip(b.iter().rev()).take(max_suf).take_while(|(x, y)| x == y).count();
    let mut words: Vec<&str> = a[..pre].to_vec();
    words.push("(per point)");
    words.extend_from_slice(&a[a.len() - suf..]);
    words.join(" ")
}

/// What the statistics need of one run, however it was obtained (here, or from a store).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observed {
    /// Its verdict is pass (or not set: nothing to judge).
    pub passed: bool,
    pub metrics: BTreeMap<String, f64>,
    /// Each check and whether it passed.
    pub checks: Vec<ObservedCheck>,
    /// The sweep point it flew, when known, and its swept values (for the checks that
    /// compare points).
    pub index: Option<usize>,
    pub params: BTreeMap<String, serde_json::Value>,
}

impl From<&RunResult> for Observed {
    fn from(r: &RunResult) -> Self {
        Self {
            index: Some(r.index),
            params: r.params.clone(),
            passed: verdict_passes(r.verdict.name()),
            metrics: r.metrics.clone(),
            checks: r
                .checks
                .iter()
                .filter_map(|c| {
                    let at = c.at.as_ref().map(plan::Loc::short);
                    ObservedCheck::counted(c.name.clone(), c.kind.clone(), at, c.verdict == Verdict::Pass)
                })
                .collect(),
        }
    }
}

/// Whether a run with this verdict (its stored name) counts as passed: `pass`, or `not_set`
/// (a run that judged nothing failed nothing).
pub fn verdict_passes(verdict: &str) -> bool {
    matches!(verdict, "pass" | "not_set")
}

/// The statistics of `runs` (e.g. every point of a sweep).
pub fn campaign_stats(runs: &[RunResult]) -> CampaignStats {
    stats_of(&runs.iter().map(Observed::from).collect::<Vec<_>>())
}

/// One check as written, while the statistics count it: its identity, name, place, and how
/// many of the runs that have it pass it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckRow {
    /// Its kind and place in the script (else its name): what makes two points' checks one.
    pub key: (String, String),
    pub name: String,
    pub at: Option<String>,
    pub passed: usize,
    pub runs: usize,
}

impl CheckRow {
    /// Adds the counts of the same check counted elsewhere (another batch of runs).
    pub fn merge(&mut self, other: &CheckRow) {
        self.name = common_name(&self.name, &other.name);
        self.passed += other.passed;
        self.runs += other.runs;
    }
}

/// Counts the checks of run `r` into `checks`, one row per check as written. A check written
/// once (in a loop, say) may appear more than once in a run: the run passes it when every
/// appearance passed, and counts once.
pub fn count_checks(checks: &mut Vec<CheckRow>, r: &Observed) {
    let mut this_run: Vec<(usize, bool)> = Vec::new();
    for c in &r.checks {
        let key = c.key();
        let i = match checks.iter().position(|row| row.key == key) {
            Some(i) => {
                checks[i].name = common_name(&checks[i].name, &c.name);
                i
            }
            None => {
                checks.push(CheckRow { key, name: c.name.clone(), at: c.at.clone(), passed: 0, runs: 0 });
                checks.len() - 1
            }
        };
        match this_run.iter_mut().find(|(j, _)| *j == i) {
            Some((_, ok)) => *ok &= c.passed,
            None => this_run.push((i, c.passed)),
        }
    }
    for (i, ok) in this_run {
        checks[i].passed += usize::from(ok);
        checks[i].runs += 1;
    }
}

/// A counted check's pass fraction and interval.
pub(crate) fn check_stats(r: &CheckRow) -> CheckStats {
    CheckStats { at: r.at.clone(), ..pass_stats(&r.name, r.passed, r.runs) }
}

/// The statistics of observed runs (see [`campaign_stats`]).
pub fn stats_of(runs: &[Observed]) -> CampaignStats {
    let mut values: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    // One row per check as written.
    let mut checks: Vec<CheckRow> = Vec::new();
    for r in runs {
        for (k, v) in &r.metrics {
            values.entry(k).or_default().push(*v);
        }
        count_checks(&mut checks, r);
    }
    let passed = runs.iter().filter(|r| r.passed).count();
    CampaignStats {
        runs: runs.len(),
        passed: pass_stats("verdict pass", passed, runs.len()),
        metrics: values.into_iter().filter_map(|(k, v)| Some((k.to_string(), describe(&v)?))).collect(),
        checks: checks.iter().map(check_stats).collect(),
        judged: Vec::new(),
        verdict: None,
        points: runs
            .iter()
            .map(|r| PointValues { index: r.index, params: r.params.clone(), metrics: r.metrics.clone() })
            .collect(),
    }
}

/// The statistics as text: one line per metric, one per check (for `hssv run`).
pub fn to_text(s: &CampaignStats) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(out, "campaign statistics over {} runs", s.runs);
    let _ = writeln!(
        out,
        "  {:<28} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}  histogram",
        "metric", "mean", "std", "min", "p5", "p50", "p95", "max"
    );
    for (name, m) in &s.metrics {
        let unit = plan::metric_info(name).map_or("", |i| i.unit);
        let _ = writeln!(
            out,
            "  {name:<28} {:>10.4} {:>10.4} {:>10.4} {:>10.4} {:>10.4} {:>10.4} {:>10.4}  {} {unit}",
            m.mean,
            m.std,
            m.min,
            m.p5,
            m.p50,
            m.p95,
            m.max,
            sparkline(&m.histogram.counts)
        );
    }
    for c in &s.judged {
        let _ = writeln!(out, "  campaign check [{}] {}: {}", c.verdict, c.name, c.message);
    }
    for c in std::iter::once(&s.passed).chain(&s.checks) {
        let _ = writeln!(
            out,
            "  passes {:<40} {:>5}/{:<5} {:>7.2}%  95% CI [{:.2}%, {:.2}%]",
            c.name,
            c.passed,
            c.runs,
            100.0 * c.fraction,
            100.0 * c.ci95_low,
            100.0 * c.ci95_high
        );
    }
    out
}

/// One block character per bin, height by count.
fn sparkline(counts: &[usize]) -> String {
    const BARS: [char; 8] = ['▁', '▂', '▃', '▄', '▅', '▆', '▇', '█'];
    let top = counts.iter().copied().max().unwrap_or(0).max(1);
    counts.iter().map(|&c| if c == 0 { ' ' } else { BARS[(c * 7).div_ceil(top).min(7)] }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim::verdict::Check;

    fn run(metric: f64, pass: bool) -> RunResult {
        let verdict = if pass { Verdict::Pass } else { Verdict::Fail };
        let check = Check { name: "settles".into(), kind: "settle".into(), verdict, ..Check::default() };
        RunResult {
            index: 0,
            params: BTreeMap::new(),
            verdict,
            metrics: BTreeMap::from([("x".to_string(), metric)]),
            steps: Vec::new(),
            checks: vec![check],
            artifact: None,
            csv: None,
            error: None,
            error_class: None,
            abort_reason: None,
            seed: 0,
            backend: "sim".into(),
            vehicle: String::new(),
            controller: String::new(),
            controller_hash: String::new(),
            conditions: None,
        }
    }

    #[test]
    fn a_uniform_grid_gives_its_known_figures() {
        // 0, 1, …, N with N = 100: mean N/2, sample variance (N+1)(N+2)/12 = 858.5.
        let runs: Vec<RunResult> = (0..=100).map(|i| run(i as f64, i % 20 != 7)).collect();
        let s = campaign_stats(&runs);
        let m = &s.metrics["x"];
        assert_eq!((m.count, m.non_finite), (101, 0));
        assert!((m.mean - 50.0).abs() < 1e-12);
        assert!((m.std - 858.5f64.sqrt()).abs() < 1e-9, "{}", m.std);
        assert_eq!((m.min, m.max), (0.0, 100.0));
        assert!((m.p5 - 5.0).abs() < 1e-12 && (m.p50 - 50.0).abs() < 1e-12 && (m.p95 - 95.0).abs() < 1e-12);
        // ⌈√101⌉ = 11 bins of width 100/11; every value in one, the last includes the max.
        assert_eq!(m.histogram.counts.len(), 11);
        assert_eq!(m.histogram.edges.len(), 12);
        assert_eq!(m.histogram.counts.iter().sum::<usize>(), 101);
        assert_eq!(m.histogram.counts[0], 10, "0..9.09 holds 0–9");
        assert_eq!(*m.histogram.edges.last().unwrap(), 100.0);
        // 7, 27, 47, 67, 87 fail: 96 of 101 pass.
        let c = &s.checks[0];
        assert_eq!((c.name.as_str(), c.passed, c.runs), ("settles", 96, 101));
        assert_eq!((s.passed.passed, s.passed.runs), (96, 101));
    }

    #[test]
    fn a_bound_written_once_is_one_row_over_the_points_that_have_it() {
        // gust_frequency_bounds: one expect_in line, bound 3 / 1.5 / 3 / 3 per point, all pass;
        // a fifth run errored before it was judged and has no checks.
        let check = |bound: &str, passed| ObservedCheck {
            name: format!("gust_pitch_rms_deg < {bound} deg in segment 'gust'"),
            kind: "metric".into(),
            at: Some("23:1".into()),
            passed,
        };
        let mut runs: Vec<Observed> = ["3", "1.5", "3", "3"]
            .iter()
            .map(|b| Observed { passed: true, checks: vec![check(b, true)], ..Observed::default() })
            .collect();
        runs.push(Observed::default());
        let s = stats_of(&runs);
        assert_eq!(s.checks.len(), 1, "{:?}", s.checks);
        let c = &s.checks[0];
        assert_eq!(c.name, "gust_pitch_rms_deg < (per point) deg in segment 'gust'");
        assert_eq!((c.passed, c.runs, c.fraction, c.at.as_deref()), (4, 4, 1.0, Some("23:1")));
        assert_eq!((s.passed.passed, s.passed.runs), (4, 5), "the errored run counts in the verdict row");
        // Written in a loop: twice in one run, passing once, counts as one failing appearance.
        let twice = Observed { checks: vec![check("1", true), check("2", false)], ..Observed::default() };
        let c = &stats_of(&[twice]).checks[0];
        assert_eq!((c.passed, c.runs), (0, 1));
    }

    #[test]
    fn percentiles_interpolate_like_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&v, 0.5), 2.5);
        assert!((quantile(&v, 0.05) - 1.15).abs() < 1e-12);
        assert!((quantile(&v, 0.95) - 3.85).abs() < 1e-12);
        let one = describe(&[3.0, f64::NAN]).unwrap();
        assert_eq!((one.count, one.non_finite, one.std, one.p5, one.p95), (1, 1, 0.0, 3.0, 3.0));
        assert_eq!(one.histogram.counts, vec![1]);
        assert!(describe(&[f64::INFINITY]).is_none());
    }

    #[test]
    fn wilson_intervals_match_worked_values() {
        // 995 of 1,000 seeds pass (5 fail): [0.98835, 0.99786].
        let (lo, hi) = wilson(995, 1000);
        assert!((lo - 0.988_35).abs() < 5e-6 && (hi - 0.997_86).abs() < 5e-6, "{lo} {hi}");
        // 8 of 10: [0.4902, 0.9433], the usual worked example.
        let (lo, hi) = wilson(8, 10);
        assert!((lo - 0.4902).abs() < 5e-5 && (hi - 0.9433).abs() < 5e-5, "{lo} {hi}");
        let (lo, hi) = wilson(0, 10);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.2775).abs() < 5e-5, "{hi}");
        assert!((wilson(10, 10).1 - 1.0).abs() < 1e-12);
        assert_eq!(wilson(0, 0), (0.0, 1.0));
    }

    #[test]
    fn a_normal_sample_recovers_its_parameters() {
        // 20,000 draws of N(3, 0.5²) from the project's seeded generator.
        let mut rng = model::noise::Rng::new(7);
        let v: Vec<f64> = (0..20_000).map(|_| 3.0 + 0.5 * rng.normal()).collect();
        let m = describe(&v).unwrap();
        assert!((m.mean - 3.0).abs() < 0.02 && (m.std - 0.5).abs() < 0.02, "{} {}", m.mean, m.std);
        // Normal quantiles: ±1.6449 σ.
        assert!((m.p5 - (3.0 - 1.6449 * 0.5)).abs() < 0.03, "{}", m.p5);
        assert!((m.p95 - (3.0 + 1.6449 * 0.5)).abs() < 0.03, "{}", m.p95);
        assert!((m.p50 - 3.0).abs() < 0.02);
        assert_eq!(m.histogram.counts.len(), MAX_BINS);
        let text = to_text(&CampaignStats {
            runs: 1,
            passed: pass_stats("verdict pass", 1, 1),
            metrics: BTreeMap::from([("x".into(), m)]),
            ..CampaignStats::default()
        });
        assert!(
            text.contains("campaign statistics over 1 runs") && text.contains("passes verdict pass"),
            "{text}"
        );
    }
}
