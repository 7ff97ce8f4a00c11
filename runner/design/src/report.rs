//! The design report: γ, the loop's margins on the exact delay, |S|, |T| and |KS| against
//! the inverse weights (inline SVG, dB over log frequency), and the predicted maneuver.
//! One offline HTML file: no scripts, nothing fetched.

use crate::{Design, Weights};
use chart::svg::{Series, plot};
use chart::text::escape_text;
use std::fmt::Write;

fn db(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| 20.0 * x.max(1e-12).log10()).collect()
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{v:.digits$}"))
}

/// One plot of a closed-loop function against its inverse weight.
fn panel(title: &str, x: &[f64], f: &[f64], label: &str, inv: Option<&Vec<f64>>, inv_label: &str) -> String {
    let fy = db(f);
    let iy = inv.map(|v| db(v));
    let mut series = vec![Series { label, x, y: &fy, color: "#1f5fa8", dash: None, width: 2.0 }];
    if let Some(iy) = &iy {
        series.push(Series { label: inv_label, x, y: iy, color: "#c0392b", dash: Some("6 4"), width: 1.5 });
    }
    plot(title, "log10 ω (rad/s)", "dB", &series, None)
}

pub(crate) fn html(d: &Design, w: &Weights) -> String {
    let s = &d.summary;
    let c = &d.curves;
    let x: Vec<f64> = c.freq_rad_s.iter().map(|v| v.log10()).collect();
    let mut h = String::new();
    let _ = write!(
        h,
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>hssv design: {name}</title>\
         <style>body{{font-family:sans-serif;max-width:820px;margin:2em auto;color:#222}}\
         table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:left}}\
         .plot{{display:block;margin:1em 0}}</style></head><body>\
         <h1>H∞ design: {name}</h1>\
         <p>Controller hash <code>{hash}</code>; plant order {po}, controller order {co}; \
         sample time {t} s, outer gain {kp}, ({n},{n}) Padé approximant of the {delay} s delay in the design plant.</p>\
         <h2>γ</h2><p><strong>γ = {g:.5}</strong> (bisection bracket [{gl:.5}, {g:.5}], relative tolerance {tol:e}, \
         {it} feasibility tests).</p>",
        name = escape_text(&s.controller),
        hash = escape_text(&s.controller_hash),
        po = s.plant_order,
        co = s.controller_order,
        t = w.sample_time_s,
        kp = w.outer_kp,
        n = w.pade_order,
        delay = w.delay_s,
        g = s.gamma,
        gl = s.gamma_infeasible,
        tol = s.gamma_tolerance,
        it = s.iterations,
    );
    let m = &s.margins;
    let _ = write!(
        h,
        "<h2>Margins of the discrete loop (exact {delay} s delay)</h2><table>\
         <tr><th></th><th>stable</th><th>gain margin</th><th>phase margin, °</th><th>crossover, rad/s</th></tr>\
         <tr><td>inner (pitch rate)</td><td>{is}</td><td>{igm}</td><td>{ipm}</td><td>{iwc}</td></tr>\
         <tr><td>outer (pitch)</td><td>{os}</td><td>{ogm}</td><td>{opm}</td><td>{owc}</td></tr></table>\
         <p>max |S| = {sp:.3}</p>",
        delay = s.delay_s,
        is = m.inner_stable,
        igm = opt(m.inner_gain_margin, 2),
        ipm = opt(m.inner_phase_margin_deg, 1),
        iwc = opt(m.inner_gain_crossover_rad_s, 2),
        os = m.outer_stable,
        ogm = opt(m.outer_gain_margin, 2),
        opm = opt(m.outer_phase_margin_deg, 1),
        owc = opt(m.outer_gain_crossover_rad_s, 2),
        sp = m.sensitivity_peak,
    );
    h.push_str("<h2>Closed-loop functions against the inverse weights</h2>");
    h.push_str(&panel("|S| and 1/|W1|", &x, &c.sensitivity, "|S|", c.inv_w1.as_ref(), "1/|W1|"));
    h.push_str(&panel("|KS| and 1/|W2|", &x, &c.control_sensitivity, "|KS|", c.inv_w2.as_ref(), "1/|W2|"));
    h.push_str(&panel("|T| and 1/|W3|", &x, &c.complementary, "|T|", c.inv_w3.as_ref(), "1/|W3|"));
    h.push_str("<h2>Predicted paper maneuver (Fig. 12, nonlinear model)</h2>");
    match &s.maneuver {
        Some(p) => {
            let _ = write!(
                h,
                "<table><tr><th>overshoot, %</th><th>rise time, s</th><th>gust pitch RMS, °</th></tr>\
                 <tr><td>{}</td><td>{}</td><td>{}</td></tr></table>",
                opt(p.overshoot_pct, 1),
                opt(p.rise_time_s, 3),
                opt(p.gust_pitch_rms_deg, 3)
            );
        }
        None => h.push_str("<p>Not predicted.</p>"),
    }
    h.push_str("</body></html>\n");
    h
}
