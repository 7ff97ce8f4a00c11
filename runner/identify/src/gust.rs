//! The gust generator's flow-angle amplitude at the fins (docs/model.md §8, paper §III-F): with the
//! surfaces fixed, the fin z-force oscillates as −½ρV²A_f C_Lα α_gust; a sine fitted at
//! the generator's frequency gives the force amplitude, the lift slope turns it into an angle.

use super::Options;
use super::data::RunData;
use super::lsq::fit_in_time as fit;
use model::error::{Error, Result};
use serde::Serialize;

/// The amplitude at one gust frequency.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GustPart {
    pub freq_hz: f64,
    /// Fin z-force amplitude, N, and its standard error.
    pub force_n: f64,
    pub force_std_err: f64,
    /// Flow angle amplitude, degrees.
    pub amplitude_deg: f64,
    pub samples: usize,
}

/// The gust's flow-angle amplitude over every gust run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GustId {
    /// Sample-weighted mean over the frequencies, degrees.
    pub amplitude_deg: f64,
    pub parts: Vec<GustPart>,
    /// The lift slope used, 1/rad, and where it came from.
    pub cl_alpha: f64,
    pub cl_alpha_source: String,
}

/// Skip this long after the gust comes on or changes: the generator's wake reaches the fins.
const SETTLE_S: f64 = 0.25;

/// Fits the gust amplitude from the gust-on stretches with both surfaces at rest.
pub fn gust(runs: &[RunData], area: f64, cl_alpha: f64, source: &str, opts: &Options) -> Result<GustId> {
    let rest = 0.02f64.to_radians();
    let mut parts = Vec::new();
    for r in runs {
        // Contiguous stretches of one frequency.
        let mut i = 0;
        let pts = &r.points;
        while i < pts.len() {
            if !pts[i].gust_on || pts[i].gust_freq_hz <= 0.0 {
                i += 1;
                continue;
            }
            let f = pts[i].gust_freq_hz;
            let t0 = pts[i].t;
            let mut j = i;
            while j < pts.len() && pts[j].gust_on && pts[j].gust_freq_hz == f {
                j += 1;
            }
            let stretch: Vec<_> = pts[i..j]
                .iter()
                .filter(|p| {
                    p.t >= t0 + SETTLE_S
                        && (p.cav - r.rest_cav).abs() < rest
                        && (p.fin - r.rest_fin).abs() < rest
                })
                .collect();
            i = j;
            if stretch.len() < opts.min_points {
                continue;
            }
            let w = std::f64::consts::TAU * f;
            let rows: Vec<Vec<f64>> =
                stretch.iter().map(|p| vec![1.0, (w * (p.t - t0)).sin(), (w * (p.t - t0)).cos()]).collect();
            let y: Vec<f64> = stretch.iter().map(|p| p.z_fin).collect();
            let fit = fit(&rows, &y, &format!("gust at {f} Hz"))?;
            let (a, b) = (fit.params[1], fit.params[2]);
            let amp = a.hypot(b);
            let se = fit.std_err[1].hypot(fit.std_err[2]) / std::f64::consts::SQRT_2;
            parts.push(GustPart {
                freq_hz: f,
                force_n: amp,
                force_std_err: se,
                amplitude_deg: (amp / (r.qbar * area * cl_alpha)).to_degrees(),
                samples: stretch.len(),
            });
        }
    }
    if parts.is_empty() {
        return Err(Error::Config(format!(
            "gust fit: too few points: no stretch of at least {} samples with the gust on and both surfaces at \
             rest; record scenarios/characterise/gust.rhai",
            opts.min_points
        )));
    }
    let n: usize = parts.iter().map(|p| p.samples).sum();
    let amplitude_deg = parts.iter().map(|p| p.amplitude_deg * p.samples as f64).sum::<f64>() / n as f64;
    Ok(GustId { amplitude_deg, parts, cl_alpha, cl_alpha_source: source.to_string() })
}

/// Whether any run switches the gust on.
pub fn gust_present(runs: &[RunData]) -> bool {
    runs.iter().any(|r| r.points.iter().any(|p| p.gust_on))
}
