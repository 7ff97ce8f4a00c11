//! The servo model from commanded vs measured deflection (paper §V-A, eq. 28): a discrete
//! ARX model A(q) y = B(q) u(k − nk) of chosen orders, its dominant pole pair mapped to
//! the continuous ω²/(s² + 2ζωs + ω²), and fit% on data held out of the estimate.

use super::Options;
use super::data::{Point, RunData};
use super::lsq::{fit, fit_percent};
use model::error::{Error, Result};
use nalgebra::{Complex, DMatrix};
use serde::Serialize;

/// The identified servo.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ServoId {
    /// Which surface's data it came from (`cav` or `fin`).
    pub surface: &'static str,
    /// ARX orders and the input delay in samples.
    pub na: usize,
    pub nb: usize,
    pub nk: usize,
    /// Sample time of the data, s.
    pub sample_time_s: f64,
    /// A(q) = 1 + a1 q⁻¹ + …, B(q) = b1 + b2 q⁻¹ + ….
    pub a: Vec<f64>,
    pub b: Vec<f64>,
    /// Continuous natural frequency, rad/s, and damping ratio of the dominant pole pair.
    pub omega_rad_s: f64,
    pub zeta: f64,
    /// Static gain B(1)/A(1).
    pub dc_gain: f64,
    /// Input delay nk · T, s (the loop's transport delay plus the servo's dead time).
    pub delay_s: f64,
    /// Simulated output against the measured deflection on the held-out data, %.
    pub fit_pct: f64,
    /// Samples for the estimate and for the validation.
    pub estimation_samples: usize,
    pub validation_samples: usize,
    /// One held-out stretch for the report: time (s), measured and simulated deflection (deg).
    #[serde(skip)]
    pub validation_trace: (Vec<f64>, Vec<f64>, Vec<f64>),
}

/// One run's command and response relative to rest, rad.
struct Signal {
    u: Vec<f64>,
    y: Vec<f64>,
    t: Vec<f64>,
}

fn signals(runs: &[RunData], cav: bool) -> Vec<Signal> {
    let get = |p: &Point, r: &RunData| {
        if cav {
            (p.cav_cmd - r.rest_cav, p.cav - r.rest_cav)
        } else {
            (p.fin_cmd - r.rest_fin, p.fin - r.rest_fin)
        }
    };
    runs.iter()
        .filter_map(|r| {
            let (u, y): (Vec<f64>, Vec<f64>) = r.points.iter().map(|p| get(p, r)).unzip();
            let span = u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            (span > 1f64.to_radians()).then(|| Signal { u, y, t: r.points.iter().map(|p| p.t).collect() })
        })
        .collect()
}

/// The regressor rows [−y(k−1) … −y(k−na), u(k−nk) … u(k−nk−nb+1)] for k in `range`.
fn rows(
    s: &Signal,
    na: usize,
    nb: usize,
    nk: usize,
    range: std::ops::Range<usize>,
) -> (Vec<Vec<f64>>, Vec<f64>) {
    let start = range.start.max(na).max(nk + nb - 1);
    let mut x = Vec::new();
    let mut y = Vec::new();
    for k in start..range.end {
        let mut row = Vec::with_capacity(na + nb);
        row.extend((1..=na).map(|i| -s.y[k - i]));
        row.extend((0..nb).map(|j| s.u[k - nk - j]));
        x.push(row);
        y.push(s.y[k]);
    }
    (x, y)
}

/// Simulates the ARX model over `range` of `s`, seeded with the measured output before it.
fn simulate(s: &Signal, a: &[f64], b: &[f64], nk: usize, range: std::ops::Range<usize>) -> Vec<f64> {
    let (na, nb) = (a.len(), b.len());
    let start = range.start.max(na).max(nk + nb - 1);
    let mut yh: Vec<f64> = s.y[..start].to_vec();
    for k in start..range.end {
        let ar: f64 = (1..=na).map(|i| a[i - 1] * yh[k - i]).sum();
        let br: f64 = (0..nb).map(|j| b[j] * s.u[k - nk - j]).sum();
        yh.push(br - ar);
    }
    yh[range.start.max(start)..].to_vec()
}

/// Fits the servo of the cavitator (or of the fin when `cav` is false) from every run
/// whose command moves.
pub fn servo(runs: &[RunData], cav: bool, opts: &Options) -> Result<ServoId> {
    let surface = if cav { "cav" } else { "fin" };
    let sig = signals(runs, cav);
    let (na, nb) = (opts.arx_na, opts.arx_nb);
    if na < 2 || nb < 1 {
        return Err(Error::Config(format!(
            "servo ARX orders na = {na}, nb = {nb}: a second-order servo needs na >= 2 and nb >= 1"
        )));
    }
    if sig.is_empty() {
        return Err(Error::Config(format!(
            "servo fit: too few points: no run commands the {surface} over more than ±1°"
        )));
    }
    let dt: Vec<f64> = sig.iter().flat_map(|s| s.t.windows(2).map(|w| w[1] - w[0])).collect();
    let ts = median(&dt);
    if ts.is_nan() || ts <= 0.0 || dt.iter().any(|d| (d - ts).abs() > 0.01 * ts) {
        return Err(Error::Config("servo fit: the samples are not evenly spaced in time".into()));
    }
    let max_nk = (opts.max_delay_s / ts).round() as usize;
    let split = |s: &Signal| ((s.y.len() as f64) * (1.0 - opts.holdout)).round() as usize;
    let need = 10 * (na + nb) + max_nk + nb;
    let estimation: usize = sig.iter().map(split).sum();
    if estimation < need.max(opts.min_points) {
        return Err(Error::Config(format!(
            "servo fit: too few points: {estimation} samples to estimate from (needs at least {})",
            need.max(opts.min_points)
        )));
    }
    // The input delay: the nk whose fit leaves the smallest one-step residual.
    let mut best: Option<(f64, usize, Vec<f64>)> = None;
    for nk in 0..=max_nk {
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for s in &sig {
            let (xr, yr) = rows(s, na, nb, nk, 0..split(s));
            x.extend(xr);
            y.extend(yr);
        }
        let Ok(f) = fit(&x, &y, "servo ARX") else { continue };
        if best.as_ref().is_none_or(|b| f.residual_std < b.0) {
            best = Some((f.residual_std, nk, f.params));
        }
    }
    let (_, nk, params) =
        best.ok_or_else(|| Error::Config(format!("servo fit: the {surface} data do not fit any ARX delay")))?;
    let (a, b) = (params[..na].to_vec(), params[na..].to_vec());
    let (omega, zeta) = continuous_pair(&a, ts)?;
    let dc_gain = b.iter().sum::<f64>() / (1.0 + a.iter().sum::<f64>());
    let (mut ys, mut yh) = (Vec::new(), Vec::new());
    let mut trace = (Vec::new(), Vec::new(), Vec::new());
    for (i, s) in sig.iter().enumerate() {
        let range = split(s)..s.y.len();
        let sim = simulate(s, &a, &b, nk, range.clone());
        let measured = &s.y[s.y.len() - sim.len()..];
        if i == 0 {
            let t0 = s.t.len() - sim.len();
            trace = (
                s.t[t0..].to_vec(),
                measured.iter().map(|v| v.to_degrees()).collect(),
                sim.iter().map(|v| v.to_degrees()).collect(),
            );
        }
        ys.extend_from_slice(measured);
        yh.extend(sim);
    }
    if ys.len() < 10 {
        return Err(Error::Config("servo fit: too few points held out for validation".into()));
    }
    Ok(ServoId {
        surface,
        na,
        nb,
        nk,
        sample_time_s: ts,
        a,
        b,
        omega_rad_s: omega,
        zeta,
        dc_gain,
        delay_s: nk as f64 * ts,
        fit_pct: fit_percent(&ys, &yh),
        estimation_samples: estimation,
        validation_samples: ys.len(),
        validation_trace: trace,
    })
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s.get(s.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The dominant (slowest) pole pair of A(z) as continuous ω (rad/s) and ζ: z = e^{sT}.
fn continuous_pair(a: &[f64], ts: f64) -> Result<(f64, f64)> {
    let n = a.len();
    // Companion matrix of z^n + a1 z^{n−1} + … + an.
    let c = DMatrix::from_fn(n, n, |i, j| {
        if i == 0 {
            -a[j]
        } else if i == j + 1 {
            1.0
        } else {
            0.0
        }
    });
    let z = model::numeric::eigenvalues(c, "the servo model's poles")?;
    // Poles on the negative real axis have no continuous counterpart (sampling artefacts).
    let s: Vec<Complex<f64>> = z
        .iter()
        .filter(|z| !(z.im.abs() < 1e-12 && z.re <= 0.0) && z.norm() > 0.0)
        .map(|z| z.ln() / ts)
        .collect();
    let pair = s
        .iter()
        .filter(|p| p.im > 1e-9)
        .min_by(|x, y| x.norm().total_cmp(&y.norm()))
        .map(|p| (p.norm(), -p.re / p.norm()));
    let pair = pair.or_else(|| {
        let mut real: Vec<f64> = s.iter().filter(|p| p.im.abs() <= 1e-9).map(|p| p.re).collect();
        real.sort_by(|x, y| y.total_cmp(x));
        (real.len() >= 2).then(|| {
            let w = (real[0] * real[1]).sqrt();
            (w, -(real[0] + real[1]) / (2.0 * w))
        })
    });
    match pair {
        Some((w, z)) if w.is_finite() && z.is_finite() && w > 0.0 && z > 0.0 => Ok((w, z)),
        _ => Err(Error::Config(format!(
            "servo fit: the ARX model has no stable second-order pole pair (poles {:?})",
            z.iter().map(|p| format!("{:.4}{:+.4}i", p.re, p.im)).collect::<Vec<_>>()
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sampled_second_order_maps_back_to_its_omega_and_zeta() {
        let (w, z, ts) = (40.0f64, 0.55f64, 0.005);
        let s = Complex::new(-z * w, w * (1.0 - z * z).sqrt());
        let p = (s * ts).exp();
        // (z − p)(z − p̄) = z² − 2 Re p z + |p|².
        let a = [-2.0 * p.re, p.norm_sqr()];
        let (w2, z2) = continuous_pair(&a, ts).unwrap();
        assert!((w2 - w).abs() < 1e-9 && (z2 - z).abs() < 1e-9, "{w2} {z2}");
        let e = continuous_pair(&[0.5, -1.5], ts).unwrap_err().to_string();
        assert!(e.contains("no stable second-order pole pair"), "{e}");
    }
}
