//! The script's campaign checks (`expect_campaign`, `expect_pass_fraction`) judged on a
//! campaign's statistics: a statistic of a metric against a bound, or a pass fraction with
//! its one-sided Wilson lower bound at the asked confidence.

use crate::stats::{CampaignStats, JudgedCheck, MetricStats, PointValues};
use plan::{
    BoundOp, CampaignExpectation, CampaignJudge, CampaignStat, Comparison, TrendDirection, metric_info,
};
use sim::verdict::{Check, Verdict};

/// The standard normal quantile Φ⁻¹(p) for 0 < p < 1 (Acklam's rational approximation,
/// relative error below 1.2e-9).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] =
        [7.784_695_709_041_462e-3, 3.224_671_290_700_398e-1, 2.445_134_137_142_996, 3.754_408_661_907_416];
    const LOW: f64 = 0.02425;
    if !(p > 0.0 && p < 1.0) {
        return f64::NAN;
    }
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - LOW {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// The one-sided Wilson score lower bound of `passed` of `n` at `confidence` (0 for none).
pub fn wilson_lower(passed: usize, n: usize, confidence: f64) -> f64 {
    if n == 0 {
        return 0.0;
    }
    let z = normal_quantile(confidence);
    let (k, n) = (passed.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let centre = p + z2 / (2.0 * n);
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half) / (1.0 + z2 / n)).clamp(0.0, 1.0)
}

/// The value of `stat` in `m`; `Worst` is the end the comparison is against.
fn stat_value(m: &MetricStats, stat: CampaignStat, c: &Comparison) -> f64 {
    match stat {
        CampaignStat::Worst => match *c {
            Comparison::Gt { .. } | Comparison::Ge { .. } => m.min,
            Comparison::Near { value, .. } => {
                if (m.max - value).abs() >= (m.min - value).abs() {
                    m.max
                } else {
                    m.min
                }
            }
            _ => m.max,
        },
        CampaignStat::Max => m.max,
        CampaignStat::Min => m.min,
        CampaignStat::Mean => m.mean,
        CampaignStat::Std => m.std,
        CampaignStat::P5 => m.p5,
        CampaignStat::P50 => m.p50,
        CampaignStat::P95 => m.p95,
    }
}

/// Each campaign check judged on `stats`.
pub fn judge(stats: &CampaignStats, checks: &[CampaignExpectation]) -> Vec<Check> {
    checks.iter().map(|c| judge_one(stats, c)).collect()
}

fn judge_one(stats: &CampaignStats, c: &CampaignExpectation) -> Check {
    let name = c.to_string();
    let base = Check {
        name,
        kind: "campaign".into(),
        at: c.at.clone(),
        bound_from: Some(plan::EnvelopeSource::Script),
        ..Check::default()
    };
    match &c.judge {
        CampaignJudge::Metric { metric, stat, comparison } => {
            let unit = metric_info(metric).map_or("", |m| m.unit);
            let bound = comparison.limit(unit).map_or_else(|| comparison.to_string(), |l| l.to_string());
            let Some(m) = stats.metrics.get(metric) else {
                return Check {
                    verdict: Verdict::Inconclusive,
                    bound,
                    limit: comparison.limit(unit),
                    message: format!("no run of the campaign measured {metric}"),
                    ..base
                };
            };
            let v = stat_value(m, *stat, comparison);
            let ok = comparison.holds(v);
            let shown = plan::bound_text((v * 1e4).round() / 1e4);
            let message = format!(
                "{} {metric} over {} run{} = {shown} {unit}{}",
                stat.name(),
                m.count,
                if m.count == 1 { "" } else { "s" },
                if ok { String::new() } else { format!(", bound {bound}") }
            );
            Check {
                verdict: if ok { Verdict::Pass } else { Verdict::Fail },
                measured: Some(v),
                bound,
                limit: comparison.limit(unit),
                margin: comparison.margin(v),
                message,
                ..base
            }
        }
        CampaignJudge::PassFraction { fraction, confidence } => {
            let (k, n) = (stats.passed.passed, stats.passed.runs);
            let lower = wilson_lower(k, n, *confidence);
            let ok = n > 0 && lower >= *fraction;
            let pct = |x: f64| format!("{:.1}%", 100.0 * x);
            let message = format!(
                "{k}/{n} runs pass ({}); the {} lower bound {} is {} {}",
                pct(if n == 0 { 0.0 } else { k as f64 / n as f64 }),
                pct(*confidence),
                pct(lower),
                if ok { "at least" } else { "below" },
                pct(*fraction)
            );
            Check {
                verdict: if ok { Verdict::Pass } else { Verdict::Fail },
                measured: Some(lower),
                bound: format!(">= {} (lower {} bound)", plan::bound_text(*fraction), pct(*confidence)),
                limit: Some(plan::Limit {
                    op: ">=".into(),
                    value: *fraction,
                    unit: "1".into(),
                    tolerance: None,
                    tolerance_unit: None,
                }),
                margin: Some(lower - fraction),
                message,
                ..base
            }
        }
        CampaignJudge::Trend { metric, direction, along } => {
            trend(&stats.points, metric, *direction, along, base)
        }
        CampaignJudge::VsPoint { metric, point, op, reference } => {
            vs_point(&stats.points, metric, *point, *op, *reference, base)
        }
    }
}

/// Four decimals with the unit, as the other campaign checks show a value.
fn shown(v: f64, unit: &str) -> String {
    let unit = if unit.is_empty() || unit == "1" { String::new() } else { format!(" {unit}") };
    format!("{}{unit}", plan::bound_text((v * 1e4).round() / 1e4))
}

/// A metric's trend along a swept value: the points' mean at each distinct value, in
/// increasing order of it, each step checked against the direction.
fn trend(points: &[PointValues], metric: &str, direction: TrendDirection, along: &str, base: Check) -> Check {
    let unit = metric_info(metric).map_or("", |m| m.unit);
    let bound = format!("{} along {along}", direction.name());
    let mut at: Vec<(f64, f64, usize)> = Vec::new();
    for p in points {
        let (Some(x), Some(y)) =
            (p.params.get(along).and_then(serde_json::Value::as_f64), p.metrics.get(metric))
        else {
            continue;
        };
        if !(x.is_finite() && y.is_finite()) {
            continue;
        }
        match at.iter_mut().find(|(ax, _, _)| *ax == x) {
            Some((_, sum, n)) => {
                *sum += y;
                *n += 1;
            }
            None => at.push((x, *y, 1)),
        }
    }
    at.sort_by(|a, b| a.0.total_cmp(&b.0));
    let series: Vec<(f64, f64)> = at.iter().map(|(x, sum, n)| (*x, sum / *n as f64)).collect();
    if series.len() < 2 {
        return Check {
            verdict: Verdict::Inconclusive,
            bound,
            message: format!(
                "a trend needs {metric} at two values of {along} or more; the campaign has it at {}",
                series.len()
            ),
            ..base
        };
    }
    // The step that goes the wrong way the most (or the right way the least): the margin.
    let sign = match direction {
        TrendDirection::Increasing | TrendDirection::NonDecreasing => 1.0,
        TrendDirection::Decreasing | TrendDirection::NonIncreasing => -1.0,
    };
    let pairs = series.windows(2).map(|w| (w[0], w[1]));
    let worst = pairs.clone().min_by(|a, b| (sign * (a.1.1 - a.0.1)).total_cmp(&(sign * (b.1.1 - b.0.1))));
    let failing = pairs.clone().find(|(a, b)| !direction.holds(a.1, b.1));
    let path: Vec<String> =
        series.iter().take(8).map(|(x, y)| format!("{} at {along}={x}", shown(*y, unit))).collect();
    let more = if series.len() > 8 { format!(" … ({} values)", series.len()) } else { String::new() };
    let (verdict, message) = match failing {
        None => (Verdict::Pass, format!("{metric}: {}{more}", path.join(" → "))),
        Some((a, b)) => (
            Verdict::Fail,
            format!(
                "{metric} is {} at {along}={} after {} at {along}={}: not {}; {}{more}",
                shown(b.1, unit),
                b.0,
                shown(a.1, unit),
                a.0,
                direction.name().replace('_', "-"),
                path.join(" → ")
            ),
        ),
    };
    Check { verdict, bound, margin: worst.map(|(a, b)| sign * (b.1 - a.1)), message, ..base }
}

/// One point's metric (or every other point's) against the reference point's.
fn vs_point(
    points: &[PointValues],
    metric: &str,
    point: Option<usize>,
    op: BoundOp,
    reference: usize,
    base: Check,
) -> Check {
    let unit = metric_info(metric).map_or("", |m| m.unit);
    let value_at = |i: usize| {
        let v: Vec<f64> = points
            .iter()
            .filter(|p| p.index == Some(i))
            .filter_map(|p| p.metrics.get(metric).copied())
            .filter(|v| v.is_finite())
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let inconclusive = |message: String| Check { verdict: Verdict::Inconclusive, message, ..base.clone() };
    let Some(r) = value_at(reference) else {
        return inconclusive(format!("point #{reference} of the campaign did not measure {metric}"));
    };
    let Ok(comparison) = Comparison::parse(op.name(), r) else {
        return inconclusive(format!("'{}' cannot compare two points", op.name()));
    };
    let bound = format!("{} {} (point #{reference})", op.name(), shown(r, unit));
    let mut targets: Vec<usize> = match point {
        Some(p) => vec![p],
        None => points.iter().filter_map(|p| p.index).filter(|i| *i != reference).collect(),
    };
    targets.sort_unstable();
    targets.dedup();
    let measured: Vec<(usize, f64)> = targets.iter().filter_map(|&i| value_at(i).map(|v| (i, v))).collect();
    if measured.is_empty() {
        return inconclusive(format!("no point to compare with point #{reference} measured {metric}"));
    }
    let margin_of = |v: f64| comparison.margin(v).unwrap_or(f64::NEG_INFINITY);
    let Some(&(wi, wv)) = measured.iter().min_by(|a, b| margin_of(a.1).total_cmp(&margin_of(b.1))) else {
        return inconclusive(format!("no point to compare with point #{reference} measured {metric}"));
    };
    let failing: Vec<String> = measured
        .iter()
        .filter(|(_, v)| !comparison.holds(*v))
        .take(5)
        .map(|(i, _)| format!("#{i}"))
        .collect();
    let (verdict, message) = if failing.is_empty() {
        let which =
            if measured.len() == 1 { format!("point #{wi}") } else { format!("{} points", measured.len()) };
        (Verdict::Pass, format!("{metric} of {which}: worst {} at #{wi}, {bound}", shown(wv, unit)))
    } else {
        (
            Verdict::Fail,
            format!(
                "{metric} of point #{wi} is {}, not {bound}; failing points {}",
                shown(wv, unit),
                failing.join(", ")
            ),
        )
    };
    Check {
        verdict,
        measured: Some(wv),
        limit: comparison.limit(unit),
        margin: comparison.margin(wv),
        bound,
        message,
        ..base
    }
}

/// Adds the judged checks and their verdict to `stats` (nothing without checks).
pub fn add_judged(stats: &mut CampaignStats, checks: &[CampaignExpectation]) -> Vec<Check> {
    let judged = judge(stats, checks);
    stats.judged = judged
        .iter()
        .map(|c| JudgedCheck {
            name: c.name.clone(),
            verdict: c.verdict.name().into(),
            measured: c.measured,
            bound: c.bound.clone(),
            margin: c.margin,
            at: c.at.as_ref().map(plan::Loc::short),
            message: c.message.clone(),
        })
        .collect();
    stats.verdict = judged.iter().map(|c| c.verdict).max().map(|v| v.name().to_string());
    judged
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::{Observed, describe, stats_of};

    #[test]
    fn the_normal_quantile_has_its_table_values() {
        assert!((normal_quantile(0.95) - 1.644_853_627).abs() < 1e-8);
        assert!((normal_quantile(0.975) - 1.959_963_985).abs() < 1e-8);
        assert!((normal_quantile(0.01) + 2.326_347_874).abs() < 1e-8);
        assert_eq!(normal_quantile(0.5), 0.0);
        assert!(normal_quantile(1.0).is_nan());
    }

    #[test]
    fn a_pass_fraction_is_judged_on_its_lower_bound() {
        // 48 of 50 pass: one-sided 95% Wilson lower bound 0.8861 (z = 1.6449).
        let lower = wilson_lower(48, 50, 0.95);
        assert!((lower - 0.8861).abs() < 5e-5, "{lower}");
        let runs: Vec<Observed> =
            (0..50).map(|i| Observed { passed: i >= 2, ..Observed::default() }).collect();
        let stats = stats_of(&runs);
        let pf = |fraction| CampaignExpectation {
            judge: CampaignJudge::PassFraction { fraction, confidence: 0.95 },
            at: None,
        };
        let checks = judge(&stats, &[pf(0.85), pf(0.9)]);
        assert_eq!(checks[0].verdict, Verdict::Pass, "{}", checks[0].message);
        assert_eq!(checks[1].verdict, Verdict::Fail, "{}", checks[1].message);
        assert!(checks[1].margin.unwrap() < 0.0 && checks[1].message.contains("48/50"));
    }

    #[test]
    fn a_metric_statistic_is_compared_with_its_bound() {
        let mut stats = CampaignStats::default();
        let values: Vec<f64> = (0..=100).map(f64::from).collect();
        stats.metrics.insert("overshoot_pct_max".into(), describe(&values).unwrap());
        let c = |stat, comparison| CampaignExpectation {
            judge: CampaignJudge::Metric { metric: "overshoot_pct_max".into(), stat, comparison },
            at: None,
        };
        let judged = add_judged(
            &mut stats,
            &[
                c(CampaignStat::P95, Comparison::Lt { bound: 96.0 }),
                c(CampaignStat::Worst, Comparison::Lt { bound: 96.0 }),
                c(CampaignStat::Worst, Comparison::Gt { bound: -1.0 }),
            ],
        );
        assert_eq!(judged[0].verdict, Verdict::Pass);
        assert_eq!((judged[1].verdict, judged[1].measured), (Verdict::Fail, Some(100.0)));
        assert_eq!((judged[2].verdict, judged[2].measured), (Verdict::Pass, Some(0.0)));
        assert_eq!(stats.verdict.as_deref(), Some("fail"));
        assert_eq!(stats.judged.len(), 3);
    }
}
