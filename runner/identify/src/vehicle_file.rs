//! The identified vehicle as a TOML file: the base vehicle with the fitted values in
//! place, each with a comment saying where it came from (fit, standard error, runs).

use super::Identification;
use model::actuator::ActuatorConfig;
use model::error::{Error, Result};
use model::vehicle::{CavitatorFit, VehicleConfig};

/// A value's provenance: the TOML table it sits in (`None`: top level), its key, the note.
type Note = (Option<&'static str>, &'static str, String);

/// The fitted vehicle, named `name` (default: the base's name + `-identified`), and its
/// TOML text with provenance comments; it builds (is valid).
pub fn fitted_vehicle(id: &Identification, name: Option<&str>) -> Result<(VehicleConfig, String)> {
    let mut v = id.base.clone();
    v.name = name.map_or_else(|| format!("{}-identified", id.base.name), str::to_string);
    let mut notes: Vec<Note> = Vec::new();
    let runs = |what: &str| -> String {
        let names: Vec<&str> = id.runs.iter().map(|r| r.scenario.as_str()).collect();
        format!("{what} ({})", dedup(&names).join(", "))
    };
    let pm = |e: &super::Estimate| format!("{:.6} ± {:.6} (1σ)", e.value, e.std_err);
    if let Some(c) = &id.cavitator {
        let base_a0 = id.base.cav_fit.map_or(id.base.cx0 * (1.0 + id.base.sigma), |f| f.a0);
        let a0 = c.a0.map_or(base_a0, |e| e.value);
        v.cav_fit =
            Some(CavitatorFit { a0, a1: c.a1.value, a2: c.a2.value, a3: c.a3.map_or(0.0, |e| e.value) });
        let src = runs(&format!(
            "least squares on {} samples over {:.1}°..{:.1}°",
            c.samples, c.range_deg.0, c.range_deg.1
        ));
        notes.push((
            Some("cav_fit"),
            "a0",
            match &c.a0 {
                Some(e) => format!("C_X(0) = {}; {src}", pm(e)),
                None => format!("kept from the base vehicle: the runs carry no no-flow zero; {src}"),
            },
        ));
        notes.push((Some("cav_fit"), "a1", format!("C_Z slope = {}; {src}", pm(&c.a1))));
        notes.push((Some("cav_fit"), "a2", format!("C_X curvature = {}; {src}", pm(&c.a2))));
        notes.push((
            Some("cav_fit"),
            "a3",
            match &c.a3 {
                Some(e) => format!("C_Z cubic = {}; {src}", pm(e)),
                None => "not fitted (--no-cubic)".into(),
            },
        ));
    }
    if let Some(f) = &id.fin {
        v.fin_cl_alpha = f.cl_alpha.value;
        v.fin_cd_alpha2 = f.cd_alpha2.value;
        let src = runs(&format!(
            "least squares on {} samples, α = δf over {:.1}°..{:.1}°",
            f.samples, f.range_deg.0, f.range_deg.1
        ));
        notes.push((None, "fin_cl_alpha", format!("identified: {} /rad; {src}", pm(&f.cl_alpha))));
        notes.push((None, "fin_cd_alpha2", format!("identified: {} /rad²; {src}", pm(&f.cd_alpha2))));
    }
    if let Some(s) = &id.servo {
        v.actuator = Some(ActuatorConfig { omega_rad_s: s.omega_rad_s, zeta: s.zeta });
        let src = format!(
            "ARX(na={}, nb={}, nk={}) at {:.4} s on the {} command, delay {:.3} s, static gain {:.4}, fit {:.2}% on held-out data",
            s.na, s.nb, s.nk, s.sample_time_s, s.surface, s.delay_s, s.dc_gain, s.fit_pct
        );
        notes.push((Some("actuator"), "omega_rad_s", format!("identified: {src}")));
        notes.push((Some("actuator"), "zeta", "identified: the same ARX model's dominant pole pair".into()));
    }
    if let Some(g) = &id.gust {
        v.gust_amplitude_deg = Some(g.amplitude_deg);
        let parts: Vec<String> =
            g.parts.iter().map(|p| format!("{} Hz: {:.4}°", p.freq_hz, p.amplitude_deg)).collect();
        notes.push((
            None,
            "gust_amplitude_deg",
            format!(
                "identified: fin-force sine amplitude / (½ρV² A_f C_Lα), C_Lα from {}; {}",
                g.cl_alpha_source,
                parts.join(", ")
            ),
        ));
    }
    v.build().map_err(|e| Error::Numeric(format!("the identified vehicle is not valid: {e}")))?;
    let body = toml::to_string(&v).map_err(|e| Error::Numeric(format!("vehicle TOML: {e}")))?;
    let mut out = String::new();
    out.push_str(&format!("# Identified by hssv identify {} from:\n", env!("CARGO_PKG_VERSION")));
    for r in &id.runs {
        out.push_str(&format!(
            "#   {} (scenario {}, backend {}, {} samples, {} m/s{})\n",
            r.path,
            r.scenario,
            r.backend,
            r.samples,
            r.speed_m_s,
            if r.absolute { ", absolute forces" } else { "" }
        ));
    }
    out.push_str(&format!("# Geometry, mount and every value without a comment: {}.\n", id.base_source));
    for n in &id.notes {
        out.push_str(&format!("# Note: {n}\n"));
    }
    if v.cav_fit.is_some() {
        out.push_str("# cav_fit replaces the cos/sin cavitator model (cx0, sigma) in the forces.\n");
    }
    out.push('\n');
    let mut table: Option<String> = None;
    for line in body.lines() {
        let l = line.trim();
        if l.starts_with('[') && !l.contains('=') {
            table = Some(l.trim_matches(|c| c == '[' || c == ']').to_string());
        } else if let Some((key, _)) = l.split_once('=') {
            let key = key.trim();
            for (t, k, note) in &notes {
                if *k == key && t.map(str::to_string) == table {
                    out.push_str(&format!("# {note}\n"));
                }
            }
        }
        out.push_str(line);
        out.push('\n');
    }
    // The text must read back as the same vehicle.
    let back = VehicleConfig::from_toml(&out, "the identified vehicle")?;
    if back != v {
        return Err(Error::Numeric("the identified vehicle does not read back as written".into()));
    }
    Ok((v, out))
}

fn dedup<'a>(v: &[&'a str]) -> Vec<&'a str> {
    let mut out: Vec<&str> = Vec::new();
    for s in v {
        if !out.contains(s) {
            out.push(s);
        }
    }
    out
}
