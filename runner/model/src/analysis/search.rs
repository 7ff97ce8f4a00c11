//! One-dimensional refinement on a logarithmic frequency axis (docs/model.md §10): bisection
//! for a crossing bracketed by the sweep, golden-section search for a peak.

/// Iterations bound; the loops stop earlier once the bracket is below tolerance in ln ω.
const MAX_ITER: usize = 200;
/// Root bracket tolerance in ln ω.
const ROOT_TOL: f64 = 1e-13;
/// Peak bracket tolerance in ln ω (the value is flat there: its error is quadratic).
const PEAK_TOL: f64 = 1e-9;

/// A root of `g` in [lo, hi] (rad/s) where g(lo) and g(hi) differ in sign, by the
/// Illinois variant of false position on ln ω (bracketing, superlinear).
pub fn bisect(g: &mut dyn FnMut(f64) -> f64, lo: f64, hi: f64) -> f64 {
    let (mut a, mut b) = (lo.ln(), hi.ln());
    let (mut ga, mut gb) = (g(lo), g(hi));
    if ga == 0.0 {
        return lo;
    }
    if gb == 0.0 || !(ga.is_finite() && gb.is_finite()) || (ga < 0.0) == (gb < 0.0) {
        return hi;
    }
    let mut side = 0i8;
    for _ in 0..MAX_ITER {
        if b - a < ROOT_TOL {
            break;
        }
        let mut m = (a * gb - b * ga) / (gb - ga);
        if !(m > a && m < b) {
            m = 0.5 * (a + b);
        }
        let gm = g(m.exp());
        if gm == 0.0 {
            return m.exp();
        }
        if (gm < 0.0) == (ga < 0.0) {
            (a, ga) = (m, gm);
            if side == -1 {
                gb *= 0.5;
            }
            side = -1;
        } else {
            (b, gb) = (m, gm);
            if side == 1 {
                ga *= 0.5;
            }
            side = 1;
        }
    }
    (0.5 * (a + b)).exp()
}

/// The maximiser of a unimodal `g` on [lo, hi] (rad/s) and its value.
pub fn golden_max(g: &mut dyn FnMut(f64) -> f64, lo: f64, hi: f64) -> (f64, f64) {
    let r = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = (lo.ln(), hi.ln());
    let (mut x1, mut x2) = (b - r * (b - a), a + r * (b - a));
    let (mut g1, mut g2) = (g(x1.exp()), g(x2.exp()));
    for _ in 0..MAX_ITER {
        if b - a < PEAK_TOL {
            break;
        }
        if g1 > g2 {
            (b, x2, g2) = (x2, x1, g1);
            x1 = b - r * (b - a);
            g1 = g(x1.exp());
        } else {
            (a, x1, g1) = (x1, x2, g2);
            x2 = a + r * (b - a);
            g2 = g(x2.exp());
        }
    }
    // The ends count too: a peak may sit on the edge of the interval.
    let (ge_lo, ge_hi) = (g(lo), g(hi));
    let mid = if g1 > g2 { (x1.exp(), g1) } else { (x2.exp(), g2) };
    [(lo, ge_lo), (hi, ge_hi)].into_iter().fold(mid, |best, c| if c.1 > best.1 { c } else { best })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_a_root_and_a_peak() {
        let r = bisect(&mut |w| w * w - 2.0, 0.1, 10.0);
        assert!((r - 2f64.sqrt()).abs() < 1e-12, "{r}");
        let (w, v) = golden_max(&mut |w| -(w.ln() - 1.0).powi(2), 0.5, 20.0);
        assert!((w - 1f64.exp()).abs() < 1e-6 && v.abs() < 1e-12, "{w} {v}");
        let (w, _) = golden_max(&mut |w| w, 1.0, 3.0);
        assert_eq!(w, 3.0);
    }
}
