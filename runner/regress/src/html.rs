//! The HTML report: one self-contained page (inline CSS and SVG, no scripts, no fonts,
//! no external references) that opens offline — a summary table with verdicts, every
//! regression with measured vs baseline, the robustness statistics, and per run a plot
//! of θ against the baseline trace and its tolerance band.

use super::outcome::{CaseKind, CaseReport, PlotData, SuiteReport};
use chart::STYLE;
use chart::svg::{Band, Series, plot};
use chart::text::{escape, num, signed};
use sim::verdict::Verdict;
use std::fmt::Write;

fn badge(v: Verdict) -> String {
    let class = match v {
        Verdict::Pass | Verdict::NotSet => "pass",
        Verdict::Inconclusive | Verdict::Fail => "fail",
        Verdict::Aborted | Verdict::Error => "error",
    };
    format!("<span class=\"v {class}\">{}</span>", v.name().to_uppercase())
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "—".into(), num)
}

/// The report as one HTML document.
pub fn render(r: &SuiteReport) -> String {
    let mut s = String::new();
    let title = format!("hssv regression suite {}: {}", r.name, r.verdict().name().to_uppercase());
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}</style></head><body>\n",
        escape(&title)
    );
    let _ = writeln!(s, "<h1>Regression suite “{}” {}</h1>", escape(&r.name), badge(r.verdict()));
    let _ = writeln!(
        s,
        "<p>{} test cases: {} passed, {} failed, {} errors, in {:.1} s. Scenarios: <code>{}</code>; baseline: <code>{}</code>{}.</p>",
        r.cases.len(),
        r.cases.iter().filter(|c| c.verdict == Verdict::Pass).count(),
        r.failures(),
        r.errors(),
        r.time_s,
        escape(&r.dir.display().to_string()),
        escape(&r.baseline.display().to_string()),
        if r.updated { " (written by this run)" } else { "" }
    );
    let p = &r.provenance;
    let _ = writeln!(
        s,
        "<p class=\"prov\">Run {} UTC on {} by hssv {} (commit <code>{}</code>); baseline hash <code>{}</code>.</p>",
        model::provenance::utc_seconds(r.started_ms()).replace('T', " "),
        escape(&p.hostname),
        escape(&p.version),
        escape(&p.commit),
        escape(&p.baseline_hash),
    );
    summary(&mut s, r);
    regressions(&mut s, r);
    robustness(&mut s, r);
    s.push_str("<h2>Runs</h2>\n");
    for (i, c) in r.cases.iter().enumerate() {
        case(&mut s, i, c);
    }
    for n in &r.notes {
        let _ = writeln!(s, "<p>Note: {}</p>", escape(n));
    }
    s.push_str("</body></html>\n");
    s
}

fn summary(s: &mut String, r: &SuiteReport) {
    s.push_str("<h2>Summary</h2>\n<table><tr><th>#</th><th>test case</th><th>verdict</th><th>time (s)</th><th>findings</th></tr>\n");
    for (i, c) in r.cases.iter().enumerate() {
        let first = c.findings.first().map(|f| escape(&f.message)).unwrap_or_default();
        let more =
            if c.findings.len() > 1 { format!(" (+{} more)", c.findings.len() - 1) } else { String::new() };
        let _ = writeln!(
            s,
            "<tr><td class=\"n\">{}</td><td><a href=\"#case-{i}\">{}</a></td><td>{}</td><td class=\"n\">{:.3}</td><td>{first}{more}</td></tr>",
            i + 1,
            escape(&c.name),
            badge(c.verdict),
            c.time_s
        );
    }
    s.push_str("</table>\n");
}

fn regressions(s: &mut String, r: &SuiteReport) {
    s.push_str("<h2>Regressions</h2>\n");
    let rows: Vec<(&CaseReport, &super::outcome::Finding)> =
        r.cases.iter().flat_map(|c| c.regressions().map(move |f| (c, f))).collect();
    let others: Vec<(&CaseReport, &super::outcome::Finding)> = r
        .cases
        .iter()
        .flat_map(|c| {
            c.findings.iter().filter(|f| !rows.iter().any(|(_, g)| std::ptr::eq(*g, *f))).map(move |f| (c, f))
        })
        .collect();
    if rows.is_empty() {
        s.push_str("<p>No metric moved beyond its tolerance.</p>\n");
    } else {
        s.push_str("<table><tr><th>test case</th><th>metric</th><th>baseline</th><th>measured</th><th>Δ</th><th>tolerance</th></tr>\n");
        for (c, f) in &rows {
            let delta = f.measured.zip(f.baseline).map(|(m, b)| signed(m - b));
            let _ = writeln!(
                s,
                "<tr><td>{}</td><td class=\"bad\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td></tr>",
                escape(&c.name),
                escape(f.metric.as_deref().unwrap_or("")),
                opt(f.baseline),
                opt(f.measured),
                delta.unwrap_or_else(|| "—".into()),
                escape(f.tolerance.as_deref().unwrap_or("—"))
            );
        }
        s.push_str("</table>\n");
    }
    if !others.is_empty() {
        s.push_str("<p>Other failures:</p><ul>\n");
        for (c, f) in others {
            let _ = writeln!(
                s,
                "<li><b>{}</b> — {}: {}</li>",
                escape(&c.name),
                f.kind.label(),
                escape(&f.message)
            );
        }
        s.push_str("</ul>\n");
    }
}

fn robustness(s: &mut String, r: &SuiteReport) {
    let robust: Vec<&CaseReport> = r.cases.iter().filter(|c| c.kind == CaseKind::Robust).collect();
    if robust.is_empty() {
        return;
    }
    s.push_str("<h2>Robustness</h2>\n");
    for c in robust {
        let judge = c.judge.map_or("worst", |j| j.name());
        let _ = writeln!(
            s,
            "<h3>{} {}</h3><p>{} runs; the {judge} statistic is judged against the baseline's (worst and p95 are taken towards worse: the highest value, or the lowest for a fit %).</p>",
            escape(&c.name),
            badge(c.verdict),
            c.robust_runs
        );
        s.push_str("<table><tr><th>metric</th><th>worst</th><th>p50</th><th>p95</th><th>baseline (judged)</th><th>status</th></tr>\n");
        for row in &c.robust {
            let b = row.baseline.map(|b| b.judged(c.judge.unwrap_or_default()));
            let _ = writeln!(
                s,
                "<tr><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td></tr>",
                escape(&row.metric),
                num(row.stat.worst),
                num(row.stat.p50),
                num(row.stat.p95),
                opt(b),
                if row.ok { "ok" } else { "<span class=\"bad\">moved</span>" }
            );
        }
        s.push_str("</table>\n");
    }
}

fn theta_plot(name: &str, p: &PlotData) -> String {
    let run = Series { label: "θ run", x: &p.t, y: &p.theta_deg, color: "#1f5fbf", dash: None, width: 1.4 };
    let reference = Series {
        label: "θ_ref",
        x: &p.t,
        y: &p.theta_ref_deg,
        color: "#2a9d3a",
        dash: Some("2 3"),
        width: 1.0,
    };
    let title = format!("θ of {name}: run vs baseline");
    let (x_label, y_label) = ("time t (s)", "pitch θ − θ0 (deg)");
    let Some(b) = &p.baseline else {
        return plot(&title, x_label, y_label, &[run, reference], None);
    };
    let bt: Vec<f64> = (0..b.theta_deg.len()).map(|i| b.t(i)).collect();
    let band = |sign: f64| -> Vec<f64> {
        b.theta_deg.iter().map(|v| v + sign * p.settings.abs_deg.max(p.settings.rel * v.abs())).collect()
    };
    let (lo, hi) = (band(-1.0), band(1.0));
    let base =
        Series {
            label: "θ baseline", x: &bt, y: &b.theta_deg, color: "#333", dash: Some("6 4"), width: 1.2
        };
    let tol = Band { label: "tolerance band", x: &bt, lo: &lo, hi: &hi, color: "#e08a00" };
    plot(&title, x_label, y_label, &[base, run, reference], Some(&tol))
}

fn case(s: &mut String, i: usize, c: &CaseReport) {
    let _ = writeln!(s, "<section id=\"case-{i}\"><h3>{} {}</h3>", escape(&c.name), badge(c.verdict));
    let seed = c.seed.map(|x| format!("seed {x}")).unwrap_or_default();
    let _ = writeln!(s, "<p>{} · {:.3} s {}</p>", escape(&c.classname), c.time_s, seed);
    if !c.findings.is_empty() {
        s.push_str("<ul>\n");
        for f in &c.findings {
            let _ = writeln!(s, "<li class=\"bad\">{}: {}</li>", f.kind.label(), escape(&f.message));
        }
        s.push_str("</ul>\n");
    }
    if let Some(p) = &c.plot {
        s.push_str(&theta_plot(&c.name, p));
        if let Some(t) = &c.trace {
            let _ = writeln!(s, "<p>{}</p>", escape(&t.message()));
        }
    }
    if !c.metrics.is_empty() {
        s.push_str("<details><summary>metrics against the baseline</summary><table><tr><th>metric</th><th>baseline</th><th>measured</th><th>Δ</th><th>tolerance</th><th>status</th></tr>\n");
        for m in &c.metrics {
            let tol = m.tolerance.zip(m.baseline).map(|(t, b)| t.describe(b, m.unit()));
            let status = match (m.ok, m.baseline) {
                (true, Some(_)) if m.improved => "<span style=\"color:#2e7d32\">improved</span>",
                (true, Some(_)) => "ok",
                (true, None) => "new",
                (false, _) => "<span class=\"bad\">moved</span>",
            };
            let _ = writeln!(
                s,
                "<tr><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td><td>{status}</td></tr>",
                escape(&m.metric),
                opt(m.baseline),
                opt(m.measured),
                m.delta().map_or_else(|| "—".into(), signed),
                escape(tol.as_deref().unwrap_or("—"))
            );
        }
        s.push_str("</table></details>\n");
    }
    if !c.checks.is_empty() || !c.agreement.is_empty() {
        s.push_str("<details><summary>checks and model agreement</summary><table><tr><th>check</th><th>verdict</th><th>measured</th><th>bound</th></tr>\n");
        for ch in &c.checks {
            let _ = writeln!(
                s,
                "<tr><td>{}</td><td>{}</td><td class=\"n\">{}</td><td>{}</td></tr>",
                escape(&ch.name),
                badge(ch.verdict),
                opt(ch.measured),
                escape(&ch.bound)
            );
        }
        for a in &c.agreement {
            let v = if a.ok { Verdict::Pass } else { Verdict::Fail };
            let _ = writeln!(
                s,
                "<tr><td>model agreement {}</td><td>{}</td><td class=\"n\">{}</td><td>&gt;= {} %</td></tr>",
                escape(&a.metric),
                badge(v),
                opt(a.measured),
                num(a.floor)
            );
        }
        s.push_str("</table></details>\n");
    }
    s.push_str("</section>\n");
}
