//! Sensitivity figures of the inner loop (docs/model.md §10): peak |S|, |S| at a low frequency,
//! the first frequency where |S| reaches 1, and the largest |T| above a frequency.

use super::search::{bisect, golden_max};
use nalgebra::Complex;
use std::f64::consts::TAU;

type C64 = Complex<f64>;

/// The figures, each refined on the exact response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Figures {
    pub peak: f64,
    pub low: f64,
    /// Hz; `None` when |S| is already ≥ 1 at the bottom of the sweep or never reaches 1.
    pub crossing_hz: Option<f64>,
    /// `None` when the band lies above the Nyquist frequency.
    pub complementary_max: Option<f64>,
}

/// Figures of the loop `l` sampled as `ls` at `ws` (the last is Nyquist); |S| at
/// `low_rad_s` and max |T| over (`band_hz`, Nyquist].
pub fn figures(
    ws: &[f64],
    ls: &[C64],
    l: &mut dyn FnMut(f64) -> C64,
    low_rad_s: f64,
    band_hz: f64,
) -> Figures {
    let s = |l: C64| 1.0 / (1.0 + l).norm();
    let t = |l: C64| l.norm() / (1.0 + l).norm();
    let sv: Vec<f64> = ls.iter().map(|&x| s(x)).collect();
    let (_, peak) = refine_peak(ws, &sv, &mut |w| s(l(w)));
    let low = s(l(low_rad_s));
    let crossing_hz = match sv.first() {
        Some(&s0) if s0 < 1.0 => {
            sv.iter().position(|&v| v >= 1.0).map(|i| bisect(&mut |w| s(l(w)) - 1.0, ws[i - 1], ws[i]) / TAU)
        }
        _ => None,
    };
    let band = TAU * band_hz;
    let nyquist = ws.last().copied().unwrap_or(0.0);
    let complementary_max = (band < nyquist).then(|| {
        let (mut bw, mut bv) = (vec![band], vec![t(l(band))]);
        for (&w, &x) in ws.iter().zip(ls).filter(|(w, _)| **w > band) {
            bw.push(w);
            bv.push(t(x));
        }
        refine_peak(&bw, &bv, &mut |w| t(l(w))).1
    });
    Figures { peak, low, crossing_hz, complementary_max }
}

/// The largest sample refined by golden section between its neighbours.
fn refine_peak(ws: &[f64], vs: &[f64], g: &mut dyn FnMut(f64) -> f64) -> (f64, f64) {
    let Some(i) = (0..vs.len()).max_by(|&a, &b| vs[a].total_cmp(&vs[b])) else {
        return (f64::NAN, f64::NAN);
    };
    let (lo, hi) = (ws[i.saturating_sub(1)], ws[(i + 1).min(ws.len() - 1)]);
    if lo == hi {
        return (ws[i], vs[i]);
    }
    let best = golden_max(g, lo, hi);
    if best.1 >= vs[i] { best } else { (ws[i], vs[i]) }
}
