//! `--update-baseline`: the measured values, traces and robustness statistics replace the
//! stored ones; tolerances, trace settings, agreement floors and robustness entries are
//! the engineer's and are kept. A run that could not be made keeps its old entry.

use super::baseline::{Baseline, MetricBaseline, PointBaseline, ScenarioBaseline, StatBaseline, Tolerance};
use super::exec::Executed;
use super::robust::stat;
use super::suite::Suite;
use super::tolerances::{default_tolerance, higher_is_worse, is_unstable};
use super::trace::decimate;
use std::collections::{BTreeMap, HashMap};

type Key = (usize, usize, Option<usize>);

/// `v` to 9 significant digits: a stored value that reads well and differs from the
/// measured one by less than the comparison's round-off slack (1e-9 relative).
fn stored(v: f64) -> f64 {
    format!("{v:.8e}").parse().unwrap_or(v)
}

impl Baseline {
    /// This baseline with every scenario of `suite` measured anew from `runs`; returns
    /// it and notes on what was kept or dropped.
    pub fn updated(&self, suite: &Suite, runs: &[Executed]) -> (Baseline, Vec<String>) {
        let by_key: HashMap<Key, &Executed> =
            runs.iter().map(|e| ((e.job.scenario, e.job.point, e.job.robust), e)).collect();
        let mut notes = Vec::new();
        let mut scenarios = BTreeMap::new();
        for (si, s) in suite.scenarios.iter().enumerate() {
            let old = self.scenarios.get(&s.name);
            if s.plan.is_err() {
                if let Some(o) = old {
                    scenarios.insert(s.name.clone(), o.clone());
                    notes.push(format!("kept the old baseline of '{}': it does not compile", s.name));
                }
                continue;
            }
            let mut new = ScenarioBaseline { points: BTreeMap::new(), ..old.cloned().unwrap_or_default() };
            for pi in 0..s.points().len() {
                let old_point = old.and_then(|o| o.points.get(&pi));
                match by_key
                    .get(&(si, pi, None))
                    .filter(|e| e.result.error.is_none() && !e.result.metrics.is_empty())
                {
                    Some(e) => {
                        let robust: Vec<&Executed> = new.robust.as_ref().map_or_else(Vec::new, |r| {
                            (0..r.seeds).filter_map(|ri| by_key.get(&(si, pi, Some(ri))).copied()).collect()
                        });
                        if new.robust.as_ref().is_some_and(|r| {
                            robust.len() < r.seeds || robust.iter().any(|e| e.result.error.is_some())
                        }) {
                            notes.push(format!(
                                "'{}' point {pi}: some robust runs failed; statistics from the rest",
                                s.name
                            ));
                        }
                        new.points.insert(pi, self.point(e, old_point, &robust));
                    }
                    None => {
                        if let Some(o) = old_point {
                            new.points.insert(pi, o.clone());
                        }
                        notes.push(format!(
                            "kept the old baseline of '{}' point {pi}: the run failed",
                            s.name
                        ));
                    }
                }
            }
            scenarios.insert(s.name.clone(), new);
        }
        for name in self.scenarios.keys().filter(|n| !scenarios.contains_key(*n)) {
            if !suite.scenarios.iter().any(|s| &s.name == name) {
                notes.push(format!("dropped '{name}' from the baseline: no such scenario any more"));
            }
        }
        (Baseline { scenarios, ..self.clone() }, notes)
    }

    fn tolerance(&self, metric: &str, old: Option<Tolerance>) -> Tolerance {
        old.unwrap_or_else(|| default_tolerance(&self.defaults.tolerances, metric))
    }

    fn point(&self, e: &Executed, old: Option<&PointBaseline>, robust: &[&Executed]) -> PointBaseline {
        let keep = |k: &String| !is_unstable(k);
        let metrics = e
            .result
            .metrics
            .iter()
            .filter(|(k, _)| keep(k))
            .map(|(k, v)| {
                let t = self.tolerance(k, old.and_then(|o| o.metrics.get(k)).map(MetricBaseline::tolerance));
                (k.clone(), MetricBaseline { value: stored(*v), abs: t.abs, rel: t.rel, worse: t.worse })
            })
            .collect();
        let theta = decimate(&e.trace.t, &e.trace.theta_deg(e.theta0), self.defaults.trace.rate_hz);
        let ok: Vec<&&Executed> = robust.iter().filter(|r| r.result.error.is_none()).collect();
        let mut stats = BTreeMap::new();
        let names: std::collections::BTreeSet<&String> =
            ok.iter().flat_map(|r| r.result.metrics.keys()).filter(|k| keep(k)).collect();
        for k in names {
            let values: Vec<f64> = ok.iter().filter_map(|r| r.result.metrics.get(k).copied()).collect();
            let Some(st) = stat(&values, higher_is_worse(k)) else { continue };
            let old_t =
                old.and_then(|o| o.robust.get(k)).map(|b| Tolerance { abs: b.abs, rel: b.rel, worse: None });
            let t = self.tolerance(k, old_t);
            stats.insert(
                k.clone(),
                StatBaseline {
                    worst: stored(st.worst),
                    p50: stored(st.p50),
                    p95: stored(st.p95),
                    abs: t.abs,
                    rel: t.rel,
                },
            );
        }
        PointBaseline {
            params: e.result.params.clone(),
            seed: e.result.seed,
            metrics,
            // A diverged run has no trace worth keeping (and JSON has no NaN).
            theta: Some(theta).filter(|t| t.theta_deg.iter().all(|v| v.is_finite())),
            robust: stats,
        }
    }
}
