//! JUnit XML: `<testsuites>` with one `<testsuite>` for the suite and
//! one `<testcase>` per scenario run (and per robustness entry), each failing finding a
//! `<failure message type>` child and each error an `<error>` (a run's failing check names its
//! measured value, bound and `bound_from` in the body); the metric table and every
//! improvement in `<system-out>`.
//! The suite carries `timestamp` (UTC) and `hostname`, and `<properties>`: the hssv version, the
//! git commit, the suite and the baseline with its hash (valid against Jenkins' junit-10.xsd).

use super::outcome::{CaseReport, SuiteReport};
use chart::text::num;
pub use chart::text::{escape, escape_text};
use sim::verdict::Verdict;
use std::fmt::Write;

fn case_xml(s: &mut String, c: &CaseReport) {
    let _ = write!(
        s,
        "    <testcase name=\"{}\" classname=\"{}\" time=\"{:.3}\"",
        escape(&c.name),
        escape(&c.classname),
        c.time_s
    );
    let body = system_out(c);
    if c.findings.is_empty() && body.is_empty() {
        s.push_str("/>\n");
        return;
    }
    s.push_str(">\n");
    for f in &c.findings {
        let tag = if f.verdict >= Verdict::Aborted { "error" } else { "failure" };
        let mut detail = f.message.clone();
        if let (Some(m), Some(b), Some(v)) = (&f.metric, f.baseline, f.measured) {
            let tol = f.tolerance.as_deref().unwrap_or("");
            let _ =
                write!(detail, "\nmetric: {m}\nbaseline: {}\nmeasured: {}\ntolerance: {tol}", num(b), num(v));
        }
        if let Some(from) = f.bound_from {
            let bound = f.tolerance.as_deref().unwrap_or("");
            let measured = f.measured.map_or_else(|| "-".to_string(), num);
            let _ = write!(detail, "\nmeasured: {measured}\nbound: {bound}\nbound_from: {}", from.name());
        }
        let _ = writeln!(
            s,
            "      <{tag} message=\"{}\" type=\"{}\">{}</{tag}>",
            escape(&f.message),
            escape(f.kind.label()),
            escape_text(&detail)
        );
    }
    if !body.is_empty() {
        let _ = writeln!(s, "      <system-out>{}</system-out>", escape_text(&body));
    }
    s.push_str("    </testcase>\n");
}

fn system_out(c: &CaseReport) -> String {
    let mut s = String::new();
    for m in &c.metrics {
        let b = m.baseline.map_or("-".into(), num);
        let v = m.measured.map_or("-".into(), num);
        let _ = writeln!(s, "{:<28} baseline {b:>12} measured {v:>12} {}", m.metric, m.unit());
    }
    for m in c.metrics.iter().filter(|m| m.improved) {
        let _ = writeln!(s, "improvement: {}", m.message());
    }
    if let Some(t) = &c.trace {
        let _ = writeln!(s, "{}", t.message());
    }
    for r in &c.robust {
        let _ = writeln!(
            s,
            "{:<28} worst {:>10} p50 {:>10} p95 {:>10}",
            r.metric,
            num(r.stat.worst),
            num(r.stat.p50),
            num(r.stat.p95)
        );
    }
    s
}

/// The report as a JUnit XML document.
pub fn render(r: &SuiteReport) -> String {
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let (n, f, e) = (r.cases.len(), r.failures(), r.errors());
    let name = escape(&r.name);
    let _ = writeln!(
        s,
        "<testsuites name=\"{name}\" tests=\"{n}\" failures=\"{f}\" errors=\"{e}\" time=\"{:.3}\">",
        r.time_s
    );
    let p = &r.provenance;
    let _ = writeln!(
        s,
        "  <testsuite name=\"{name}\" tests=\"{n}\" failures=\"{f}\" errors=\"{e}\" skipped=\"0\" time=\"{:.3}\" \
         timestamp=\"{}\" hostname=\"{}\">",
        r.time_s,
        model::provenance::utc_seconds(r.started_ms()),
        escape(&p.hostname),
    );
    s.push_str("    <properties>\n");
    for (k, v) in [
        ("hssv.version", p.version.as_str()),
        ("hssv.commit", p.commit.as_str()),
        ("suite", r.name.as_str()),
        ("suite.dir", &r.dir.display().to_string()),
        ("baseline", &r.baseline.display().to_string()),
        ("baseline.hash", p.baseline_hash.as_str()),
        ("timezone", "UTC"),
    ] {
        let _ = writeln!(s, "      <property name=\"{}\" value=\"{}\"/>", escape(k), escape(v));
    }
    s.push_str("    </properties>\n");
    for c in &r.cases {
        case_xml(&mut s, c);
    }
    s.push_str("  </testsuite>\n</testsuites>\n");
    s
}
