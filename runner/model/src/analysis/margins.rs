//! Gain and phase margins from a dense sweep (docs/model.md §10): every crossing of the
//! negative real axis and of the unit circle is found, refined on the exact response,
//! and the worst one is kept.

use super::search::bisect;
use nalgebra::Complex;
use serde::Serialize;

type C64 = Complex<f64>;

/// Stability margins of one loop; `None` when the loop never crosses (an infinite margin).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Margins {
    /// 1/|L| where L crosses the negative real axis (a ratio, not dB); the crossing with
    /// the smallest |ln GM|, i.e. the one nearest instability for an increase or decrease.
    pub gain_margin: Option<f64>,
    /// Frequency of that crossing (phase crossover), rad/s.
    pub gain_margin_rad_s: Option<f64>,
    /// 180° + ∠L where |L| = 1, in (−180°, 180°]; the crossing with the smallest |PM|.
    pub phase_margin_deg: Option<f64>,
    /// Frequency of that crossing (gain crossover), rad/s.
    pub phase_margin_rad_s: Option<f64>,
}

/// Margins of the loop `l` sampled as `ls` at the increasing frequencies `ws`, the last
/// of which is the Nyquist frequency (where L is real).
pub fn margins(ws: &[f64], ls: &[C64], l: &mut dyn FnMut(f64) -> C64) -> Margins {
    let n = ws.len().min(ls.len());
    let mut gains: Vec<(f64, f64)> = Vec::new();
    // Im L changes sign between samples: a crossing of the real axis, kept when negative.
    // The last interval ends at Nyquist, where Im L is zero by symmetry: handled below.
    for i in 0..n.saturating_sub(2) {
        let (a, b) = (ls[i].im, ls[i + 1].im);
        if a * b < 0.0 || (b == 0.0 && a != 0.0) {
            let w = bisect(&mut |w| l(w).im, ws[i], ws[i + 1]);
            let lw = l(w);
            if lw.re < 0.0 {
                gains.push((w, 1.0 / lw.norm()));
            }
        }
    }
    if let Some(last) = ls[..n].last().filter(|z| z.re < 0.0) {
        gains.push((ws[n - 1], 1.0 / last.norm()));
    }
    let mut phases: Vec<(f64, f64)> = Vec::new();
    for i in 0..n.saturating_sub(1) {
        let (a, b) = (ls[i].norm().ln(), ls[i + 1].norm().ln());
        if a * b < 0.0 || (b == 0.0 && a != 0.0) {
            let w = bisect(&mut |w| l(w).norm().ln(), ws[i], ws[i + 1]);
            phases.push((w, (-l(w)).arg().to_degrees()));
        }
    }
    let gm = gains.into_iter().min_by(|x, y| x.1.ln().abs().total_cmp(&y.1.ln().abs()));
    let pm = phases.into_iter().min_by(|x, y| x.1.abs().total_cmp(&y.1.abs()));
    Margins {
        gain_margin: gm.map(|g| g.1),
        gain_margin_rad_s: gm.map(|g| g.0),
        phase_margin_deg: pm.map(|p| p.1),
        phase_margin_rad_s: pm.map(|p| p.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// L(z) = k z⁻ᵈ / (z − p), T = 1: closed forms for the crossings.
    fn lag(k: f64, p: f64, d: i32) -> impl Fn(f64) -> C64 {
        move |w| {
            let z = C64::new(0.0, w).exp();
            k * z.powi(-d) / (z - p)
        }
    }

    fn sweep(l: &dyn Fn(f64) -> C64) -> (Vec<f64>, Vec<C64>) {
        let ws: Vec<f64> =
            (0..3000).map(|i| 1e-3 * (std::f64::consts::PI / 1e-3).powf(i as f64 / 2999.0)).collect();
        let ls = ws.iter().map(|&w| l(w)).collect();
        (ws, ls)
    }

    #[test]
    fn margins_of_a_delayed_lag_match_the_closed_form() {
        let l = lag(1.0, 0.5, 2);
        let (ws, ls) = sweep(&l);
        let m = margins(&ws, &ls, &mut |w| l(w));
        // |L| = 1: 1 = |e^{jω} − 0.5|² = 1.25 − cos ω.
        let wc = 0.25f64.acos();
        assert!((m.phase_margin_rad_s.unwrap() - wc).abs() < 1e-9, "{m:?}");
        let pm = (-l(wc)).arg().to_degrees();
        assert!((m.phase_margin_deg.unwrap() - pm).abs() < 1e-7, "{m:?} vs {pm}");
        let wg = m.gain_margin_rad_s.unwrap();
        assert!(l(wg).im.abs() < 1e-9 && l(wg).re < 0.0, "{m:?}");
        assert!((m.gain_margin.unwrap() - 1.0 / l(wg).norm()).abs() < 1e-9);
    }

    #[test]
    fn a_crossing_at_nyquist_counts_and_none_means_infinite() {
        // L = 0.4/(z + 0.2) is real and −0.5 at z = −1: GM 2 at the Nyquist frequency.
        let l = |w: f64| 0.4 / (C64::new(0.0, w).exp() + 0.2);
        let (ws, ls) = sweep(&l);
        let m = margins(&ws, &ls, &mut |w| l(w));
        assert!((m.gain_margin.unwrap() - 2.0).abs() < 1e-12, "{m:?}");
        assert_eq!(m.gain_margin_rad_s, Some(std::f64::consts::PI));
        assert_eq!(m.phase_margin_deg, None);
        // L = 0.1/(1 − 0.2 z⁻¹) stays in the right half plane and inside |L| < 1.
        let small = |w: f64| 0.1 / (1.0 - 0.2 * C64::new(0.0, -w).exp());
        let (ws, ls) = sweep(&small);
        assert_eq!(margins(&ws, &ls, &mut |w| small(w)), Margins::default());
    }
}
