//! A tunnel session's report as one offline HTML page: the session's facts, every run in
//! order with its verdict, the day's statistics per scenario and the crew's notes, styled by
//! `chart::STYLE` inline like the regression suite's report — no scripts, no fonts, no
//! request outside the page, printable to PDF by the browser (docs/operations.md, "Tunnel
//! sessions").

use api::{Note, RunSummary, SessionReport, Verdict};
use chart::STYLE;
use chart::text::{escape, escape_text};
use std::fmt::Write;

/// The verdict as a coloured badge (`chart::STYLE`'s `.v` classes), or a dash for a run that
/// has none yet.
fn badge(v: Option<Verdict>) -> String {
    let Some(v) = v else { return "—".into() };
    let class = match v {
        Verdict::Pass | Verdict::NotSet => "pass",
        Verdict::Fail | Verdict::Inconclusive => "fail",
        Verdict::Aborted | Verdict::Error => "error",
    };
    format!("<span class=\"v {class}\">{}</span>", v.as_str().to_uppercase())
}

fn or_dash(v: Option<&str>) -> String {
    v.map_or_else(|| "—".into(), escape)
}

fn list(v: &[String]) -> String {
    if v.is_empty() { "—".into() } else { escape(&v.join(", ")) }
}

/// The report as one HTML document.
pub fn render(r: &SessionReport) -> String {
    let s = &r.session;
    let mut out = String::new();
    let state = match (&s.closed_by, &s.closed_at) {
        (Some(by), Some(at)) => format!("closed by {} at {}", escape(by), escape(at)),
        _ => "open".into(),
    };
    let title = format!("hssv tunnel session {} at {}", s.id, s.tunnel);
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}td.note{{white-space:pre-wrap}}</style></head><body>\n",
        escape(&title)
    );
    let _ = writeln!(out, "<h1>Tunnel session {} — {}</h1>", s.id, escape(&s.tunnel));
    let _ = writeln!(
        out,
        "<table class=\"facts\"><tr><th>purpose</th><td>{}</td></tr><tr><th>vehicle</th><td>{}</td></tr>\
         <tr><th>controllers</th><td>{}</td></tr><tr><th>crew</th><td>{}</td></tr>\
         <tr><th>opened</th><td>by {} at {}</td></tr><tr><th>state</th><td>{state}</td></tr>\
         <tr><th>runs</th><td class=\"n\">{}</td></tr><tr><th>notes</th><td class=\"n\">{}</td></tr></table>",
        escape(&s.purpose),
        escape(&s.vehicle),
        list(&s.controllers),
        list(&s.crew),
        escape(&s.opened_by),
        escape(&s.opened_at),
        r.runs.len(),
        r.notes.len(),
    );
    runs(&mut out, &r.runs);
    figures(&mut out, r);
    conditions(&mut out, r);
    scenarios(&mut out, r);
    notes(&mut out, &r.notes);
    let _ = writeln!(
        out,
        "<p class=\"prov\">hssv {} (commit <code>{}</code>).</p>",
        env!("CARGO_PKG_VERSION"),
        escape(chart::GIT_COMMIT)
    );
    out.push_str("</body></html>\n");
    out
}

fn runs(out: &mut String, runs: &[RunSummary]) {
    out.push_str("<section><h2>Runs, in order</h2>\n");
    if runs.is_empty() {
        out.push_str("<p>No run was queued during the session.</p></section>\n");
        return;
    }
    out.push_str(
        "<table><tr><th>run</th><th>scenario</th><th>backend</th><th>controller</th><th>status</th>\
         <th>verdict</th><th>started</th><th>finished</th><th>why it ended</th></tr>\n",
    );
    for r in runs {
        let why = r.error.as_deref().or(r.abort_reason.as_deref()).or(r.cancel_reason.as_deref());
        let _ = writeln!(
            out,
            "<tr id=\"run-{id}\"><td class=\"n\">{id}</td><td>{} (version {})</td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            escape(&r.scenario.name),
            r.scenario.version,
            r.backend.as_str(),
            escape(&r.controller),
            r.status.as_str(),
            badge(r.verdict),
            or_dash(r.started_at.as_deref()),
            or_dash(r.finished_at.as_deref()),
            or_dash(why),
            id = r.id,
        );
    }
    out.push_str("</table></section>\n");
}

/// Each recorded run's pitch as flown against its prediction (docs/model.md §11), one plot
/// a run; a gap where a value was not finite.
fn figures(out: &mut String, r: &SessionReport) {
    out.push_str("<section><h2>Measured against predicted</h2>\n");
    if r.figures.is_empty() {
        out.push_str("<p>No run left a recording.</p></section>\n");
        return;
    }
    let nan = |v: &[Option<f64>]| v.iter().map(|x| x.unwrap_or(f64::NAN)).collect::<Vec<_>>();
    for f in &r.figures {
        let (reference, flown, predicted) =
            (nan(&f.theta_ref_deg), nan(&f.theta_deg), nan(&f.predicted_theta_deg));
        let n = predicted.len().min(f.t_s.len());
        let series = [
            chart::svg::Series {
                label: "θ_ref",
                x: &f.t_s,
                y: &reference,
                color: "#7f7f7f",
                dash: Some("4 3"),
                width: 1.0,
            },
            chart::svg::Series {
                label: "predicted",
                x: &f.t_s[..n],
                y: &predicted[..n],
                color: "#ff7f0e",
                dash: Some("6 4"),
                width: 1.5,
            },
            chart::svg::Series {
                label: "flown",
                x: &f.t_s,
                y: &flown,
                color: "#1f77b4",
                dash: None,
                width: 2.0,
            },
        ];
        let _ = write!(out, "<div id=\"figure-{}\">", f.run_id);
        out.push_str(&chart::svg::plot(
            &format!("Run {}: pitch angle", f.run_id),
            "t, s",
            "θ, °",
            &series,
            None,
        ));
        out.push_str("</div>\n");
    }
    out.push_str("</section>\n");
}

/// The tunnel's conditions over the day (speed and σ against minutes since the first reading)
/// and each run's measured conditions against the vehicle file's, with its model agreement.
fn conditions(out: &mut String, r: &SessionReport) {
    out.push_str("<section><h2>Tunnel conditions</h2>\n");
    if r.conditions.is_empty() && r.run_conditions.is_empty() {
        out.push_str(
            "<p>No conditions were measured (no run read the tunnel's acquisition).</p></section>\n",
        );
        return;
    }
    let t0 = r.conditions.first().and_then(|c| chrono_ms(&c.at)).unwrap_or(0);
    let x: Vec<f64> =
        r.conditions.iter().map(|c| chrono_ms(&c.at).map_or(f64::NAN, |t| (t - t0) as f64 / 60e3)).collect();
    for (title, label, y) in [
        ("Tunnel speed", "V, m/s", r.conditions.iter().map(|c| c.speed_m_s).collect::<Vec<_>>()),
        ("Cavitation number", "σ", r.conditions.iter().map(|c| c.sigma).collect()),
    ] {
        if x.len() >= 2 {
            let series =
                [chart::svg::Series { label, x: &x, y: &y, color: "#1f77b4", dash: None, width: 1.5 }];
            out.push_str(&chart::svg::plot(title, "minutes since the first reading", label, &series, None));
        }
    }
    if !r.run_conditions.is_empty() {
        out.push_str(
            "<table><tr><th>run</th><th>started at</th><th>V measured, m/s</th><th>V file, m/s</th><th>σ measured</th>\
             <th>σ file</th><th>cavity</th><th>fit θ, %</th><th>fit q, %</th></tr>\n",
        );
        let pct = |v: Option<f64>| v.map_or_else(|| "—".into(), |v| format!("{v:.1}"));
        for c in &r.run_conditions {
            let m = &c.conditions;
            let _ = writeln!(
                out,
                "<tr id=\"conditions-{id}\"><td class=\"n\"><a href=\"#run-{id}\">{id}</a></td><td>{}</td><td class=\"n\">{:.3}</td>\
                 <td class=\"n\">{}</td><td class=\"n\">{:.4}</td><td class=\"n\">{}</td><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td></tr>",
                escape(&m.start.at),
                m.start.speed_m_s,
                m.file_speed_m_s,
                m.start.sigma,
                m.file_sigma,
                cavity(m.start.cavity_established, m.start.ventilated),
                pct(c.fit_theta_pct),
                pct(c.fit_q_pct),
                id = c.run_id,
            );
        }
        out.push_str("</table>\n");
    }
    out.push_str("</section>\n");
}

/// The cavity's state in words, or a dash when it was not kept.
fn cavity(established: Option<bool>, ventilated: Option<bool>) -> &'static str {
    match (established, ventilated) {
        (Some(true), Some(true)) => "established, ventilated",
        (Some(true), _) => "established",
        (Some(false), Some(true)) => "not established, ventilated",
        (Some(false), _) => "not established",
        (None, _) => "—",
    }
}

/// Milliseconds since the epoch of a time the server wrote.
fn chrono_ms(at: &str) -> Option<i64> {
    crate::clock::parse_time(at).ok()
}

fn scenarios(out: &mut String, r: &SessionReport) {
    out.push_str("<section><h2>Per scenario</h2>\n");
    if r.scenarios.is_empty() {
        out.push_str("<p>No runs.</p></section>\n");
        return;
    }
    out.push_str(
        "<table><tr><th>scenario</th><th>runs</th><th>passed</th><th>failed</th><th>other</th></tr>\n",
    );
    for s in &r.scenarios {
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td></tr>",
            escape(&s.scenario),
            s.runs,
            s.passed,
            s.failed,
            s.other
        );
    }
    out.push_str("</table></section>\n");
}

fn notes(out: &mut String, notes: &[Note]) {
    out.push_str("<section><h2>Notes</h2>\n");
    if notes.is_empty() {
        out.push_str("<p>No notes.</p></section>\n");
        return;
    }
    out.push_str("<table><tr><th>at</th><th>by</th><th>run</th><th>note</th></tr>\n");
    for n in notes {
        let run = n.run_id.map_or_else(|| "—".into(), |id| format!("<a href=\"#run-{id}\">{id}</a>"));
        let _ = writeln!(
            out,
            "<tr><td>{}</td><td>{}</td><td class=\"n\">{run}</td><td class=\"note\">{}</td></tr>",
            escape(&n.at),
            escape(&n.author),
            escape_text(&n.text),
        );
    }
    out.push_str("</table></section>\n");
}

#[cfg(test)]
mod tests {
    use super::render;
    use api::{Note, Session, SessionReport};

    fn report(notes: Vec<Note>) -> SessionReport {
        SessionReport {
            session: Session {
                id: 7,
                tunnel: "T-1 <water> tunnel".into(),
                vehicle: "tunnel-scale-2015".into(),
                controllers: vec!["reference".into()],
                crew: vec!["ana".into()],
                purpose: "steps & gusts".into(),
                open: true,
                opened_by: "admin".into(),
                opened_at: "2026-12-22T04:00:00Z".into(),
                closed_by: None,
                closed_at: None,
                preconditions: None,
                runs: vec![],
                notes: notes.len() as i64,
                url: "/api/v1/sessions/7".into(),
            },
            runs: vec![],
            notes,
            scenarios: vec![],
            conditions: vec![],
            run_conditions: vec![],
            figures: vec![],
        }
    }

    #[test]
    fn the_page_escapes_what_the_crew_wrote_and_keeps_a_notes_lines() {
        let n = Note {
            id: 1,
            session_id: 7,
            run_id: Some(3),
            author: "eng".into(),
            at: "2026-12-22T04:01:00Z".into(),
            text: "<script>alert(1)</script>\nsecond line".into(),
        };
        let page = render(&report(vec![n]));
        assert!(!page.contains("<script"), "{page}");
        assert!(page.contains("&lt;script&gt;alert(1)&lt;/script&gt;\nsecond line"), "{page}");
        assert!(page.contains("T-1 &lt;water&gt; tunnel") && page.contains("steps &amp; gusts"), "{page}");
        assert!(page.contains("href=\"#run-3\""), "{page}");
        assert!(page.contains("No run was queued"), "{page}");
    }
}
