//! Judging a suite's runs: the scenario's own checks, the baseline comparison of metrics
//! and of the θ trace, the model-agreement floors, and the robustness entries.

use super::baseline::{Baseline, PointBaseline, RobustSpec, ScenarioBaseline, Tolerance, TraceSettings};
use super::compare::{compare_metrics, metric_unit};
use super::exec::{Executed, Jobs};
use super::outcome::{
    CaseKind, CaseReport, Finding, FindingKind, FloorCheck, PlotData, RobustRow, SuiteReport,
};
use super::robust::stat;
use super::signal::compare_trace;
use super::suite::Suite;
use super::tolerances::{Change, higher_is_worse, is_unstable};
use chart::text::num;
use serde_json::Value;
use sim::verdict::Verdict;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;

/// Most points a plotted θ line keeps.
const PLOT_POINTS: usize = 1000;

/// `k=v` pairs for a case name or a message.
pub fn params_text(params: &BTreeMap<String, Value>) -> String {
    let v = |x: &Value| x.as_f64().map_or_else(|| x.to_string(), num);
    params.iter().map(|(k, x)| format!("{k}={}", v(x))).collect::<Vec<_>>().join(" ")
}

/// Everything one scenario's cases are judged with.
struct Ctx<'a> {
    suite: &'a str,
    scenario: &'a str,
    sb: Option<&'a ScenarioBaseline>,
    trace: TraceSettings,
    floors: BTreeMap<String, f64>,
}

/// Judges every run of `suite` against `baseline` (stored at `path`); the cases come in
/// scenario order, each sweep point's nominal case followed by its robustness case.
pub fn judge(suite: &Suite, baseline: &Baseline, path: &Path, jobs: &Jobs, runs: &[Executed]) -> SuiteReport {
    let by_key: HashMap<(usize, usize, Option<usize>), &Executed> =
        runs.iter().map(|e| ((e.job.scenario, e.job.point, e.job.robust), e)).collect();
    let mut cases = Vec::new();
    for (si, s) in suite.scenarios.iter().enumerate() {
        let plan = match &s.plan {
            Ok(p) => p,
            Err(e) => {
                let mut c = CaseReport::new(s.name.clone(), &s.name, &suite.name, CaseKind::Scenario);
                c.push(Finding::error(e.clone()));
                cases.push(c);
                continue;
            }
        };
        let sb = baseline.scenarios.get(&s.name);
        let cx = Ctx {
            suite: &suite.name,
            scenario: &s.name,
            sb,
            trace: baseline.defaults.trace.with(sb.and_then(|b| b.trace.as_ref())),
            floors: sb.map_or_else(|| baseline.defaults.agreement.clone(), |b| b.floors(&baseline.defaults)),
        };
        for (pi, point) in plan.points().iter().enumerate() {
            let name = match &point.point {
                Some(p) => format!("{}[{pi}] {}", s.name, params_text(&p.values)),
                None => s.name.clone(),
            };
            let pb = sb.and_then(|b| b.points.get(&pi));
            let mut c = nominal(&cx, name.clone(), pi, by_key.get(&(si, pi, None)).copied(), pb);
            c.jobs = vec![(si, pi, None)];
            cases.push(c);
            if let Some(spec) = sb.and_then(|b| b.robust.as_ref()) {
                let mine: Vec<&Executed> =
                    (0..spec.seeds).filter_map(|ri| by_key.get(&(si, pi, Some(ri))).copied()).collect();
                let err = jobs.robust_errors.get(&(si, pi));
                let mut c = robust(&cx, &name, spec, &mine, pb, err);
                c.jobs = (0..spec.seeds).map(|ri| (si, pi, Some(ri))).collect();
                cases.push(c);
            }
        }
    }
    let mut notes = Vec::new();
    for name in baseline.scenarios.keys() {
        if !suite.scenarios.iter().any(|s| &s.name == name) {
            let mut c = CaseReport::new(name.clone(), name, &suite.name, CaseKind::Scenario);
            c.push(Finding::fail(
                FindingKind::Baseline,
                format!(
                    "the baseline has scenario '{name}' but {} has no {name}.rhai (run with --update-baseline to drop it)",
                    suite.dir.display()
                ),
            ));
            cases.push(c);
        }
    }
    if let Some(n) = Some(runs.len()).filter(|&n| n < jobs.jobs.len()) {
        notes.push(format!("only {n} of {} runs finished", jobs.jobs.len()));
    }
    SuiteReport {
        name: suite.name.clone(),
        dir: suite.dir.clone(),
        baseline: path.to_path_buf(),
        cases,
        time_s: 0.0,
        updated: false,
        notes,
        provenance: model::provenance::Provenance::here(
            chart::GIT_COMMIT,
            model::provenance::Provenance::baseline_hash_of(path),
        ),
    }
}

fn check_findings(c: &mut CaseReport, e: &Executed) {
    for ch in e.result.checks.iter().filter(|ch| ch.verdict > Verdict::Pass) {
        let at = ch.at.as_ref().map(|a| format!(" ({a})")).unwrap_or_default();
        c.push(Finding {
            kind: FindingKind::Check,
            verdict: if ch.verdict >= Verdict::Aborted { Verdict::Error } else { Verdict::Fail },
            message: match ch.verdict {
                Verdict::Fail => format!("{}{at}: {}", ch.name, ch.message),
                v => format!("{}: {}{at}: {}", v.name(), ch.name, ch.message),
            },
            metric: None,
            baseline: None,
            measured: ch.measured,
            tolerance: Some(ch.bound.clone()),
            bound_from: ch.bound_from,
        });
    }
}

fn nominal(
    cx: &Ctx,
    name: String,
    pi: usize,
    e: Option<&Executed>,
    pb: Option<&PointBaseline>,
) -> CaseReport {
    let mut c = CaseReport::new(name, cx.scenario, cx.suite, CaseKind::Run);
    let Some(e) = e else {
        c.push(Finding::error("the run did not finish"));
        return c;
    };
    let r = &e.result;
    (c.time_s, c.params, c.seed, c.checks) = (e.time_s, r.params.clone(), Some(r.seed), r.checks.clone());
    check_findings(&mut c, e);
    if r.verdict == Verdict::Error || r.metrics.is_empty() {
        c.push(Finding::error(r.error.clone().unwrap_or_else(|| "the run measured nothing".into())));
        return c;
    }
    let theta = e.trace.theta_deg(e.theta0);
    match pb {
        None if cx.sb.is_none() => c.push(Finding::fail(
            FindingKind::Baseline,
            format!("no baseline for scenario '{}': run hssv regress --update-baseline", cx.scenario),
        )),
        None => c.push(Finding::fail(FindingKind::Baseline, format!("no baseline for sweep point {pi}"))),
        Some(pb) => compare_point(cx, &mut c, e, pb, &theta),
    }
    agreement(&mut c, &cx.floors, &r.metrics, e.linear_error.as_deref());
    let stride = e.trace.len().div_ceil(PLOT_POINTS).max(1);
    let pick = |v: &[f64]| v.iter().step_by(stride).copied().collect::<Vec<f64>>();
    c.plot = Some(PlotData {
        t: pick(&e.trace.t),
        theta_deg: pick(&theta),
        theta_ref_deg: pick(&e.trace.theta_ref_deg(e.theta0)),
        baseline: pb.and_then(|p| p.theta.clone()),
        settings: cx.trace,
        shift_s: c.trace.as_ref().map_or(0.0, |t| t.best_shift_s),
    });
    c
}

fn compare_point(cx: &Ctx, c: &mut CaseReport, e: &Executed, pb: &PointBaseline, theta: &[f64]) {
    let r = &e.result;
    if pb.params != r.params {
        let (was, now) = (params_text(&pb.params), params_text(&r.params));
        c.push(Finding::fail(
            FindingKind::Baseline,
            format!("the sweep point changed: baseline {was}, now {now}"),
        ));
    }
    if pb.seed != r.seed {
        c.push(Finding::fail(
            FindingKind::Baseline,
            format!("the seed changed: baseline {}, now {}", pb.seed, r.seed),
        ));
    }
    c.metrics = compare_metrics(&pb.metrics, &r.metrics);
    for m in c.metrics.iter().filter(|m| !m.ok) {
        let kind = if m.measured.is_none() { FindingKind::MissingMetric } else { FindingKind::Regression };
        let f = Finding {
            kind,
            verdict: Verdict::Fail,
            message: m.message(),
            metric: Some(m.metric.clone()),
            baseline: m.baseline,
            measured: m.measured,
            tolerance: m.tolerance.zip(m.baseline).map(|(t, b)| t.describe(b, m.unit())),
            bound_from: None,
        };
        c.findings.push(f);
        c.verdict = c.verdict.max(Verdict::Fail);
    }
    match &pb.theta {
        Some(tb) => {
            let tc = compare_trace(&e.trace.t, theta, tb, &cx.trace);
            if !tc.ok {
                c.push(Finding::fail(FindingKind::Trace, tc.message()));
            }
            c.trace = Some(tc);
        }
        None => c.push(Finding::fail(FindingKind::Baseline, "the baseline has no θ trace for this run")),
    }
}

fn agreement(
    c: &mut CaseReport,
    floors: &BTreeMap<String, f64>,
    m: &BTreeMap<String, f64>,
    lin: Option<&str>,
) {
    for (metric, floor) in floors {
        let measured = m.get(metric).copied();
        let ok = measured.is_some_and(|v| v >= *floor);
        c.agreement.push(FloorCheck { metric: metric.clone(), floor: *floor, measured, ok });
        if ok {
            continue;
        }
        let against =
            if metric.contains("linear") { "the linear prediction" } else { "the nonlinear prediction" };
        let msg = match measured {
            Some(v) => {
                format!("{metric} = {} % against {against}, below the floor {} %", num(v), num(*floor))
            }
            None => format!(
                "{metric} (against {against}) was not measured{}",
                lin.map(|e| format!(": {e}")).unwrap_or_default()
            ),
        };
        c.push(Finding {
            metric: Some(metric.clone()),
            measured,
            ..Finding::fail(FindingKind::Agreement, msg)
        });
    }
}

fn robust(
    cx: &Ctx,
    base: &str,
    spec: &RobustSpec,
    runs: &[&Executed],
    pb: Option<&PointBaseline>,
    err: Option<&String>,
) -> CaseReport {
    let n = runs.len();
    let name = format!("{base} robust ({} runs, judge {})", spec.seeds, spec.judge.name());
    let mut c = CaseReport::new(name, cx.scenario, cx.suite, CaseKind::Robust);
    (c.robust_runs, c.judge) = (n, Some(spec.judge));
    c.time_s = runs.iter().map(|e| e.time_s).sum();
    if let Some(e) = err {
        c.push(Finding::error(e.clone()));
        return c;
    }
    if n < spec.seeds {
        c.push(Finding::error(format!("only {n} of {} robust runs finished", spec.seeds)));
    }
    for e in runs.iter().filter(|e| e.result.error.is_some()) {
        let what = params_text(&e.result.params);
        c.push(Finding::error(format!("robust run {what}: {}", e.result.error.clone().unwrap_or_default())));
    }
    robust_checks(&mut c, spec, runs);
    let names: BTreeSet<&String> = runs
        .iter()
        .flat_map(|e| e.result.metrics.keys())
        .chain(pb.iter().flat_map(|p| p.robust.keys()))
        .filter(|k| !is_unstable(k))
        .collect();
    let base_stats = pb.map(|p| &p.robust).filter(|r| !r.is_empty());
    if base_stats.is_none() {
        c.push(Finding::fail(
            FindingKind::Baseline,
            "no robustness statistics in the baseline: run hssv regress --update-baseline",
        ));
    }
    for metric in names {
        let values: Vec<f64> = runs.iter().filter_map(|e| e.result.metrics.get(metric).copied()).collect();
        let b = base_stats.and_then(|s| s.get(metric)).copied();
        let Some(st) = stat(&values, higher_is_worse(metric)) else {
            if b.is_some() {
                let msg = format!("{metric} is in the robustness baseline but no robust run measured it");
                c.push(Finding {
                    metric: Some(metric.clone()),
                    ..Finding::fail(FindingKind::MissingMetric, msg)
                });
            }
            continue;
        };
        let judged = st.judged(spec.judge);
        let ok = match b {
            Some(b) => {
                let t = Tolerance { abs: b.abs, rel: b.rel, worse: None };
                t.change(metric, b_judged(&b, spec), judged) != Change::Regressed
            }
            None => true,
        };
        if let (false, Some(b)) = (ok, b) {
            let (bv, u, t) =
                (b_judged(&b, spec), metric_unit(metric), Tolerance { abs: b.abs, rel: b.rel, worse: None });
            let msg = format!(
                "{metric} {} over {n} robust runs moved: baseline {} {u}, measured {} {u}, tolerance {}",
                spec.judge.name(),
                num(bv),
                num(judged),
                t.describe(bv, u)
            );
            c.push(Finding {
                metric: Some(metric.clone()),
                baseline: Some(bv),
                measured: Some(judged),
                tolerance: Some(t.describe(bv, u)),
                ..Finding::fail(FindingKind::Regression, msg)
            });
        }
        if let Some(floor) = cx.floors.get(metric.as_str()).filter(|f| judged < **f) {
            let msg = format!(
                "{metric} {} over {n} robust runs = {} %, below the agreement floor {} %",
                spec.judge.name(),
                num(judged),
                num(*floor)
            );
            c.push(Finding {
                metric: Some(metric.clone()),
                measured: Some(judged),
                ..Finding::fail(FindingKind::Agreement, msg)
            });
        }
        c.robust.push(RobustRow { metric: metric.clone(), stat: st, baseline: b, judged, ok });
    }
    c
}

fn b_judged(b: &super::baseline::StatBaseline, spec: &RobustSpec) -> f64 {
    b.judged(spec.judge)
}

/// A check may fail in at most `judge.allowed_failures(n)` of the robust runs.
fn robust_checks(c: &mut CaseReport, spec: &RobustSpec, runs: &[&Executed]) {
    let mut failed: BTreeMap<&str, Vec<(&Executed, &sim::verdict::Check)>> = BTreeMap::new();
    for e in runs {
        for ch in
            e.result.checks.iter().filter(|ch| ch.verdict > Verdict::Pass && ch.verdict < Verdict::Aborted)
        {
            failed.entry(ch.name.as_str()).or_default().push((e, ch));
        }
    }
    let allowed = spec.judge.allowed_failures(runs.len());
    for (name, list) in failed.into_iter().filter(|(_, l)| l.len() > allowed) {
        let (e, ch) = list[0];
        let msg = format!(
            "check {name} failed in {} of {} robust runs (judge {} allows {allowed}); first: {}: {}",
            list.len(),
            runs.len(),
            spec.judge.name(),
            params_text(&e.result.params),
            ch.message
        );
        c.push(Finding {
            measured: ch.measured,
            tolerance: Some(ch.bound.clone()),
            ..Finding::fail(FindingKind::Robust, msg)
        });
    }
}
