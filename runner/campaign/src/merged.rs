//! Mergeable campaign statistics: what [`stats_of`](super::stats::stats_of) yields, kept per
//! batch of results and merged, so a campaign's end reads one row instead of every point.
//! Counts are exact; the moments merge by Chan's parallel update (exact up to rounding);
//! quantiles are exact while a metric has at most [`EXACT_MAX`] values, then come from a
//! relative-error sketch ([`Sketch`], error at most [`ALPHA`] of the value's magnitude).

use super::stats::{
    CampaignStats, CheckRow, Histogram, MAX_BINS, MetricStats, Observed, count_checks, describe,
};
use super::stats::{check_stats, pass_stats};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The sketch's relative error: a quantile it estimates is within `ALPHA · |x|` of the
/// order statistic `x` it stands for.
pub const ALPHA: f64 = 0.01;
/// Most values of a metric kept exactly; past it the metric's quantiles and histogram
/// come from its sketch. Small: the stored summary is read and written once a reported batch.
pub const EXACT_MAX: usize = 100;
/// Most buckets of either sign a sketch keeps; past it the buckets nearest zero merge
/// (only quantiles among the smallest magnitudes lose their bound).
pub const MAX_BUCKETS: usize = 2_048;
/// Magnitudes below this count as zero.
const TINY: f64 = 1e-300;

/// A relative-error quantile sketch (DDSketch: logarithmic buckets of ratio γ = (1+α)/(1−α)),
/// mergeable by adding bucket counts.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Sketch {
    /// Bucket index → count, for positive values (bucket i holds (γ^(i−1), γ^i]).
    pub pos: BTreeMap<i32, u64>,
    /// The same for the magnitudes of negative values.
    pub neg: BTreeMap<i32, u64>,
    pub zero: u64,
}

fn gamma() -> f64 {
    (1.0 + ALPHA) / (1.0 - ALPHA)
}

impl Sketch {
    /// Adds one finite value.
    pub fn add(&mut self, x: f64) {
        let m = x.abs();
        if m < TINY {
            self.zero += 1;
            return;
        }
        // Bounded: |ln m| ≤ 710 for a finite double, so |i| < 36,000.
        let i = (m.ln() / gamma().ln()).ceil() as i32;
        let store = if x > 0.0 { &mut self.pos } else { &mut self.neg };
        *store.entry(i).or_default() += 1;
        collapse(store);
    }

    /// Adds every count of `other`.
    pub fn merge(&mut self, other: &Sketch) {
        self.zero += other.zero;
        for (mine, theirs) in [(&mut self.pos, &other.pos), (&mut self.neg, &other.neg)] {
            for (i, n) in theirs {
                *mine.entry(*i).or_default() += n;
            }
            collapse(mine);
        }
    }

    /// Values counted.
    pub fn count(&self) -> u64 {
        self.zero + self.pos.values().sum::<u64>() + self.neg.values().sum::<u64>()
    }

    /// Each bucket's representative value and count, in increasing order of value.
    fn buckets(&self) -> impl Iterator<Item = (f64, u64)> + '_ {
        let g = gamma();
        // The middle of (γ^(i−1), γ^i] in relative terms; at most the largest double.
        let value = move |i: i32| (2.0 * g.powi(i - 1) * (g / (g + 1.0))).min(f64::MAX);
        let neg = self.neg.iter().rev().map(move |(i, n)| (-value(*i), *n));
        let zero = (self.zero > 0).then_some((0.0, self.zero));
        let pos = self.pos.iter().map(move |(i, n)| (value(*i), *n));
        neg.chain(zero).chain(pos)
    }

    /// The estimate of the order statistic of 0-based `rank`, NaN when empty.
    fn at_rank(&self, rank: u64) -> f64 {
        let mut seen = 0;
        for (v, n) in self.buckets() {
            seen += n;
            if seen > rank {
                return v;
            }
        }
        f64::NAN
    }

    /// The `q`-quantile interpolated between the neighbouring order statistics, as
    /// [`quantile`](super::stats::quantile) does on sorted values: within `ALPHA` times the
    /// larger magnitude of the two of the exact figure.
    pub fn quantile(&self, q: f64) -> f64 {
        let n = self.count();
        if n == 0 {
            return f64::NAN;
        }
        let h = (n - 1) as f64 * q.clamp(0.0, 1.0);
        let (lo, hi) = (h.floor() as u64, h.ceil() as u64);
        let (a, b) = (self.at_rank(lo), self.at_rank(hi));
        a + (h - lo as f64) * (b - a)
    }
}

/// Merges the buckets nearest zero until at most [`MAX_BUCKETS`] are left.
fn collapse(store: &mut BTreeMap<i32, u64>) {
    while store.len() > MAX_BUCKETS {
        let Some((_, n)) = store.pop_first() else { return };
        if let Some(mut next) = store.first_entry() {
            *next.get_mut() += n;
        }
    }
}

/// One metric's mergeable summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Moments {
    pub count: u64,
    pub non_finite: u64,
    pub mean: f64,
    /// Sum of squared deviations from the mean.
    pub m2: f64,
    pub min: f64,
    pub max: f64,
    /// Every finite value while there are at most [`EXACT_MAX`]; empty after.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub values: Vec<f64>,
    pub sketch: Sketch,
}

impl Moments {
    fn add(&mut self, x: f64) {
        if !x.is_finite() {
            self.non_finite += 1;
            return;
        }
        let one = Moments {
            count: 1,
            mean: x,
            min: x,
            max: x,
            values: vec![x],
            sketch: {
                let mut s = Sketch::default();
                s.add(x);
                s
            },
            ..Moments::default()
        };
        self.merge(&one);
    }

    /// Chan's parallel update of count, mean and squared deviations; extremes, values, sketch.
    fn merge(&mut self, o: &Moments) {
        self.non_finite += o.non_finite;
        if o.count == 0 {
            return;
        }
        if self.count == 0 {
            let non_finite = self.non_finite;
            *self = o.clone();
            self.non_finite = non_finite;
            return;
        }
        let (na, nb) = (self.count as f64, o.count as f64);
        let n = na + nb;
        let delta = o.mean - self.mean;
        self.mean += delta * nb / n;
        self.m2 += o.m2 + delta * delta * na * nb / n;
        self.count += o.count;
        self.min = self.min.min(o.min);
        self.max = self.max.max(o.max);
        if self.count as usize <= EXACT_MAX && self.values.len() + o.values.len() == self.count as usize {
            self.values.extend_from_slice(&o.values);
        } else {
            self.values = Vec::new();
        }
        self.sketch.merge(&o.sketch);
    }

    fn stats(&self) -> Option<MetricStats> {
        if self.count == 0 {
            return None;
        }
        let non_finite = self.non_finite as usize;
        if self.values.len() == self.count as usize {
            return describe(&self.values).map(|m| MetricStats { non_finite, ..m });
        }
        let n = self.count as usize;
        let std = if n > 1 { (self.m2 / (n - 1) as f64).max(0.0).sqrt() } else { 0.0 };
        let clamp = |v: f64| v.clamp(self.min, self.max);
        Some(MetricStats {
            count: n,
            non_finite,
            mean: self.mean,
            std,
            min: self.min,
            max: self.max,
            p5: clamp(self.sketch.quantile(0.05)),
            p50: clamp(self.sketch.quantile(0.50)),
            p95: clamp(self.sketch.quantile(0.95)),
            histogram: self.histogram(),
        })
    }

    /// The histogram of [`describe`] with each sketch bucket counted in the bin of its
    /// representative value (a value within `ALPHA` of a bin edge may land beside it).
    fn histogram(&self) -> Histogram {
        let (min, max) = (self.min, self.max);
        let n = self.count as f64;
        let bins = if max > min { (n.sqrt().ceil() as usize).clamp(1, MAX_BINS) } else { 1 };
        let width = (max - min) / bins as f64;
        let edges = (0..=bins).map(|i| if i == bins { max } else { min + width * i as f64 }).collect();
        let mut counts = vec![0; bins];
        for (v, c) in self.sketch.buckets() {
            let v = v.clamp(min, max);
            let i = if width > 0.0 { ((v - min) / width) as usize } else { 0 };
            counts[i.min(bins - 1)] += c as usize;
        }
        Histogram { edges, counts }
    }
}

/// A campaign's statistics so far, mergeable batch by batch.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Merged {
    pub runs: u64,
    pub passed: u64,
    pub metrics: BTreeMap<String, Moments>,
    /// One row per check as written, in first-seen order.
    pub checks: Vec<CheckRow>,
}

impl Merged {
    /// The statistics of `runs` alone.
    pub fn of(runs: &[Observed]) -> Self {
        let mut m = Merged::default();
        for r in runs {
            m.runs += 1;
            m.passed += u64::from(r.passed);
            for (k, v) in &r.metrics {
                m.metrics.entry(k.clone()).or_default().add(*v);
            }
            count_checks(&mut m.checks, r);
        }
        m
    }

    /// Adds every run of `other`.
    pub fn merge(&mut self, other: &Merged) {
        self.runs += other.runs;
        self.passed += other.passed;
        for (k, m) in &other.metrics {
            self.metrics.entry(k.clone()).or_default().merge(m);
        }
        for row in &other.checks {
            match self.checks.iter_mut().find(|r| r.key == row.key) {
                Some(r) => r.merge(row),
                None => self.checks.push(row.clone()),
            }
        }
    }

    /// The campaign's statistics (without the points: the checks that compare points need
    /// them read from the runs).
    pub fn stats(&self) -> CampaignStats {
        let runs = self.runs as usize;
        CampaignStats {
            runs,
            passed: pass_stats("verdict pass", self.passed as usize, runs),
            metrics: self.metrics.iter().filter_map(|(k, m)| Some((k.clone(), m.stats()?))).collect(),
            checks: self.checks.iter().map(check_stats).collect(),
            ..CampaignStats::default()
        }
    }
}

/// Whether any of a script's campaign checks compares points (a trend, a point against
/// another): those need every point's values, which [`Merged`] does not keep.
pub fn needs_points(checks: &[plan::CampaignExpectation]) -> bool {
    checks
        .iter()
        .any(|c| matches!(c.judge, plan::CampaignJudge::Trend { .. } | plan::CampaignJudge::VsPoint { .. }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::{ObservedCheck, quantile, stats_of};

    /// A campaign of `n` runs with two metrics (one with a non-finite value now and then)
    /// and a check written once whose bound differs per point.
    fn campaign(n: usize, seed: u64) -> Vec<Observed> {
        let mut rng = model::noise::Rng::new(seed);
        (0..n)
            .map(|i| {
                let x = 3.0 + 0.5 * rng.normal();
                let y = if i % 97 == 5 { f64::NAN } else { -20.0 + 4.0 * rng.normal() };
                let pass = x < 3.8;
                Observed {
                    passed: pass,
                    metrics: BTreeMap::from([("x".into(), x), ("y".into(), y)]),
                    checks: vec![ObservedCheck {
                        name: format!("x < {} deg", 3 + i % 2),
                        kind: "metric".into(),
                        at: Some("4:1".into()),
                        passed: pass,
                    }],
                    index: Some(i),
                    ..Observed::default()
                }
            })
            .collect()
    }

    /// Merges `runs` in batches of `batch`, as the store does per report.
    fn merged(runs: &[Observed], batch: usize) -> Merged {
        let mut m = Merged::default();
        for b in runs.chunks(batch) {
            m.merge(&Merged::of(b));
        }
        m
    }

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-300)
    }

    #[test]
    fn a_small_campaign_merged_in_batches_is_what_all_its_points_give() {
        let runs = campaign(EXACT_MAX, 3);
        let all = stats_of(&runs);
        let m = merged(&runs, 16).stats();
        assert_eq!((m.runs, m.passed.passed), (all.runs, all.passed.passed));
        assert_eq!(m.checks, all.checks, "counts and the per-point name");
        for (k, a) in &all.metrics {
            let b = &m.metrics[k];
            assert_eq!((b.count, b.non_finite, b.min, b.max), (a.count, a.non_finite, a.min, a.max));
            // Kept exactly below EXACT_MAX: the same figures, quantiles and histogram included.
            assert_eq!((b.p5, b.p50, b.p95, &b.histogram), (a.p5, a.p50, a.p95, &a.histogram), "{k}");
            assert!(close(a.mean, b.mean, 1e-12) && close(a.std, b.std, 1e-12), "{k}");
        }
    }

    #[test]
    fn a_large_campaign_merged_in_batches_keeps_exact_counts_and_moments_and_bounded_quantiles() {
        let runs = campaign(30_000, 11);
        let all = stats_of(&runs);
        let m = merged(&runs, 1_000).stats();
        assert_eq!((m.runs, m.passed.passed, m.passed.runs), (all.runs, all.passed.passed, all.passed.runs));
        assert_eq!(m.checks, all.checks);
        for (k, a) in &all.metrics {
            let b = &m.metrics[k];
            assert_eq!((b.count, b.non_finite, b.min, b.max), (a.count, a.non_finite, a.min, a.max), "{k}");
            // Chan's update against the two-pass figures: equal up to rounding.
            assert!(close(a.mean, b.mean, 1e-12), "{k} mean {} vs {}", a.mean, b.mean);
            assert!(close(a.std, b.std, 1e-10), "{k} std {} vs {}", a.std, b.std);
            let mut v: Vec<f64> =
                runs.iter().map(|r| r.metrics[k]).filter(|x| x.is_finite()).collect::<Vec<_>>();
            v.sort_by(f64::total_cmp);
            for (q, est, exact) in [(0.05, b.p5, a.p5), (0.5, b.p50, a.p50), (0.95, b.p95, a.p95)] {
                assert_eq!(exact, quantile(&v, q));
                // The bound: ALPHA of the larger of the two neighbouring order statistics.
                let h = (v.len() - 1) as f64 * q;
                let scale = v[h.floor() as usize].abs().max(v[h.ceil() as usize].abs());
                assert!((est - exact).abs() <= ALPHA * scale + 1e-12, "{k} p{q}: {est} vs {exact}");
            }
            assert_eq!(b.histogram.edges, a.histogram.edges);
            assert_eq!(b.histogram.counts.iter().sum::<usize>(), a.count);
        }
        // Merging is order-free for counts: the other way round gives the same counts.
        let mut rev = Merged::default();
        for b in runs.chunks(1_000).rev() {
            rev.merge(&Merged::of(b));
        }
        assert_eq!(rev.stats().metrics["x"].count, m.metrics["x"].count);
        assert_eq!(rev.metrics["x"].sketch, merged(&runs, 1_000).metrics["x"].sketch);
    }

    #[test]
    fn a_sketch_is_bounded_and_handles_zero_and_both_signs() {
        let mut s = Sketch::default();
        for x in [-5.0, 0.0, 1e-320, 5.0, f64::MAX, -f64::MAX] {
            s.add(x);
        }
        assert_eq!((s.count(), s.zero), (6, 2));
        assert!(close(s.quantile(0.0), -f64::MAX, ALPHA));
        assert!(close(s.quantile(1.0), f64::MAX, ALPHA));
        assert_eq!(s.quantile(0.5), 0.0);
        // Values over 300 decades: the store stays within its bound of buckets.
        let mut wide = Sketch::default();
        for i in -150..150 {
            for j in 0..20 {
                wide.add(10f64.powi(i) * (1.0 + j as f64 / 20.0));
            }
        }
        assert!(wide.pos.len() <= MAX_BUCKETS && wide.count() == 6_000, "{}", wide.pos.len());
        // The largest magnitudes keep their bound.
        assert!(close(wide.quantile(1.0), 1.95e149, ALPHA));
        assert!(Sketch::default().quantile(0.5).is_nan());
    }
}
