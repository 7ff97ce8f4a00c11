//! The identification report: one self-contained HTML page (inline SVG from the
//! regression report's plotter) with every fit against its data — the per-deflection
//! mean ± std of the paper's Figs. 5–6, the servo model on held-out data, the gust.

use super::Identification;
use super::coeffs::{Binned, Estimate};
use chart::STYLE;
use chart::svg::{Band, Series, plot};
use chart::text::escape;
use std::fmt::Write;

fn pm(e: &Estimate) -> String {
    format!("{:.5} ± {:.5}", e.value, e.std_err)
}

/// The binned data as a line with a ±std band, and the fitted curve `model` (deflection in deg).
fn fit_plot(title: &str, y_label: &str, b: &Binned, model: &dyn Fn(f64) -> f64) -> String {
    let lo: Vec<f64> = b.mean.iter().zip(&b.std).map(|(m, s)| m - s).collect();
    let hi: Vec<f64> = b.mean.iter().zip(&b.std).map(|(m, s)| m + s).collect();
    let (x0, x1) =
        (b.deflection_deg.first().copied().unwrap_or(-1.0), b.deflection_deg.last().copied().unwrap_or(1.0));
    let xs: Vec<f64> = (0..=100).map(|i| x0 + (x1 - x0) * i as f64 / 100.0).collect();
    let ys: Vec<f64> = xs.iter().map(|x| model(*x)).collect();
    let band =
        Band { label: "mean ± std per bin", x: &b.deflection_deg, lo: &lo, hi: &hi, color: "#90caf9" };
    plot(
        title,
        "deflection (deg)",
        y_label,
        &[
            Series {
                label: "measured mean",
                x: &b.deflection_deg,
                y: &b.mean,
                color: "#1565c0",
                dash: Some("2 3"),
                width: 1.5,
            },
            Series { label: "least-squares fit", x: &xs, y: &ys, color: "#c62828", dash: None, width: 2.0 },
        ],
        Some(&band),
    )
}

/// The report as one HTML document; `vehicle_toml` is the file written, shown at the end.
pub fn render(id: &Identification, vehicle_toml: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>hssv identify</title><style>{STYLE}</style></head><body>"
    );
    let _ = writeln!(s, "<h1>Model identification</h1>");
    let _ = writeln!(
        s,
        "<p class=\"prov\">Made {} UTC on {} by hssv {} (commit <code>{}</code>).</p>",
        model::provenance::utc_seconds(model::provenance::now_ms()).replace('T', " "),
        escape(&model::provenance::hostname()),
        model::provenance::VERSION,
        escape(chart::GIT_COMMIT),
    );
    let _ = writeln!(s, "<p>Base vehicle (geometry, mount, values kept): {}</p>", escape(&id.base_source));
    let _ = writeln!(
        s,
        "<table><tr><th>run</th><th>scenario</th><th>backend</th><th>samples</th><th>V (m/s)</th><th>forces</th></tr>"
    );
    for r in &id.runs {
        let _ = writeln!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td></tr>",
            escape(&r.path),
            escape(&r.scenario),
            escape(&r.backend),
            r.samples,
            r.speed_m_s,
            if r.absolute { "absolute (no-flow zero)" } else { "tared (up to a constant)" }
        );
    }
    let _ = writeln!(s, "</table>");
    for n in &id.notes {
        let _ = writeln!(s, "<p>Note: {}</p>", escape(n));
    }
    if let Some(c) = &id.cavitator {
        let _ = writeln!(s, "<section><h2>Cavitator (paper Fig. 5)</h2>");
        let _ = writeln!(
            s,
            "<p>C_X(δc) = a0 + a2 δc², C_Z(δc) = a1 δc + a3 δc³ (δc in rad, force / ½ρV²A_c); {} samples over {:.2}°..{:.2}°.</p>",
            c.samples, c.range_deg.0, c.range_deg.1
        );
        let _ = writeln!(s, "<table><tr><th>coefficient</th><th>value ± 1σ</th></tr>");
        let a0 = c.a0.map_or("— (no no-flow zero: kept from the base)".to_string(), |e| pm(&e));
        let _ = writeln!(
            s,
            "<tr><td>a0</td><td>{a0}</td></tr><tr><td>a1</td><td>{}</td></tr><tr><td>a2</td><td>{}</td></tr>",
            pm(&c.a1),
            pm(&c.a2)
        );
        if let Some(a3) = &c.a3 {
            let _ = writeln!(s, "<tr><td>a3</td><td>{}</td></tr>", pm(a3));
        }
        let _ = writeln!(
            s,
            "<tr><td>C_Z offset</td><td>{}</td></tr><tr><td>residual std C_X, C_Z</td><td>{:.5}, {:.5}</td></tr></table>",
            pm(&c.cz_offset),
            c.cx_residual_std,
            c.cz_residual_std
        );
        let a0 = c.a0.map_or(0.0, |e| e.value);
        let (a2, a1, a3) = (c.a2.value, c.a1.value, c.a3.map_or(0.0, |e| e.value));
        let ylab = if c.a0.is_some() { "C_X" } else { "C_X − C_X(0)" };
        s.push_str(&fit_plot("Cavitator axial coefficient", ylab, &c.cx_points, &|d: f64| {
            let r = d.to_radians();
            a0 + a2 * r * r
        }));
        s.push_str(&fit_plot("Cavitator normal coefficient", "C_Z", &c.cz_points, &|d: f64| {
            let r = d.to_radians();
            a1 * r + a3 * r * r * r
        }));
        let _ = writeln!(s, "</section>");
    }
    if let Some(f) = &id.fin {
        let _ = writeln!(s, "<section><h2>Fins (paper Fig. 6)</h2>");
        let _ = writeln!(
            s,
            "<p>C_L = C_Lα α, C_D = C_Dα2 α² (both fins on A_f; α = δf on the strut); {} samples over {:.2}°..{:.2}°.</p>",
            f.samples, f.range_deg.0, f.range_deg.1
        );
        let _ = writeln!(
            s,
            "<table><tr><th>coefficient</th><th>value ± 1σ</th></tr><tr><td>fin_cl_alpha (1/rad)</td><td>{}</td></tr><tr><td>fin_cd_alpha2 (1/rad²)</td><td>{}</td></tr><tr><td>residual std C_L, C_D</td><td>{:.5}, {:.5}</td></tr></table>",
            pm(&f.cl_alpha),
            pm(&f.cd_alpha2),
            f.cl_residual_std,
            f.cd_residual_std
        );
        let (cl, cd) = (f.cl_alpha.value, f.cd_alpha2.value);
        s.push_str(&fit_plot("Fin lift coefficient", "C_L", &f.cl_points, &|d: f64| cl * d.to_radians()));
        s.push_str(&fit_plot("Fin drag coefficient", "C_D", &f.cd_points, &|d: f64| {
            cd * d.to_radians().powi(2)
        }));
        let _ = writeln!(s, "</section>");
    }
    if let Some(v) = &id.servo {
        let _ = writeln!(s, "<section><h2>Servo (paper §V-A)</h2>");
        let _ = writeln!(
            s,
            "<p>ARX(na = {}, nb = {}, nk = {}) at T = {:.4} s on the {} command vs its measured deflection; {} samples estimated, {} held out.</p>",
            v.na, v.nb, v.nk, v.sample_time_s, v.surface, v.estimation_samples, v.validation_samples
        );
        let _ = writeln!(
            s,
            "<table><tr><th>natural frequency ω</th><td>{:.3} rad/s ({:.3} Hz)</td></tr><tr><th>damping ζ</th><td>{:.4}</td></tr><tr><th>static gain</th><td>{:.4}</td></tr><tr><th>input delay</th><td>{:.3} s</td></tr><tr><th>fit on held-out data</th><td>{:.2} %</td></tr><tr><th>A(q)</th><td>1 {}</td></tr><tr><th>B(q)</th><td>{}</td></tr></table>",
            v.omega_rad_s,
            v.omega_rad_s / std::f64::consts::TAU,
            v.zeta,
            v.dc_gain,
            v.delay_s,
            v.fit_pct,
            v.a.iter()
                .enumerate()
                .map(|(i, a)| format!("{a:+.6} q^-{}", i + 1))
                .collect::<Vec<_>>()
                .join(" "),
            v.b.iter()
                .enumerate()
                .map(|(i, b)| format!("{b:+.6} q^-{}", v.nk + i))
                .collect::<Vec<_>>()
                .join(" ")
        );
        let (t, y, yh) = &v.validation_trace;
        s.push_str(&plot(
            "Servo on held-out data",
            "time (s)",
            "deflection (deg)",
            &[
                Series { label: "measured", x: t, y, color: "#1565c0", dash: None, width: 1.5 },
                Series {
                    label: "ARX model (simulated)",
                    x: t,
                    y: yh,
                    color: "#c62828",
                    dash: Some("6 4"),
                    width: 1.5,
                },
            ],
            None,
        ));
        let _ = writeln!(s, "</section>");
    }
    if let Some(g) = &id.gust {
        let _ = writeln!(s, "<section><h2>Gust at the fins (paper §III-F)</h2>");
        let _ = writeln!(
            s,
            "<p>Flow-angle amplitude {:.4}° (C_Lα = {:.4} /rad from {}).</p>",
            g.amplitude_deg,
            g.cl_alpha,
            escape(&g.cl_alpha_source)
        );
        let _ = writeln!(
            s,
            "<table><tr><th>frequency (Hz)</th><th>fin force amplitude (N)</th><th>flow angle (deg)</th><th>samples</th></tr>"
        );
        for p in &g.parts {
            let _ = writeln!(
                s,
                "<tr><td class=\"n\">{}</td><td class=\"n\">{:.4} ± {:.4}</td><td class=\"n\">{:.4}</td><td class=\"n\">{}</td></tr>",
                p.freq_hz, p.force_n, p.force_std_err, p.amplitude_deg, p.samples
            );
        }
        let _ = writeln!(s, "</table></section>");
    }
    let _ =
        writeln!(s, "<section><h2>Vehicle file written</h2><pre>{}</pre></section>", escape(vehicle_toml));
    let _ = writeln!(s, "</body></html>");
    s
}
