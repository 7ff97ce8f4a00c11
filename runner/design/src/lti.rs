//! Continuous-time multivariable state spaces (ẋ = A x + B u, y = C x + D u) with the few
//! operations synthesis needs: series connection, frequency response, poles.

use nalgebra::{Complex, DMatrix};

/// A continuous-time state-space system; any of its dimensions may be zero.
#[derive(Clone, Debug, PartialEq)]
pub struct Lti {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
}

impl Lti {
    /// A static gain `d` (no states).
    pub fn gain(d: DMatrix<f64>) -> Self {
        let (p, m) = d.shape();
        Self { a: DMatrix::zeros(0, 0), b: DMatrix::zeros(0, m), c: DMatrix::zeros(p, 0), d }
    }

    /// A single-input single-output first-order system (b1 s + b0)/(a1 s + a0), a1 ≠ 0.
    pub fn first_order(b1: f64, b0: f64, a1: f64, a0: f64) -> Self {
        // (b1 s + b0)/(a1 s + a0) = b1/a1 + (b0 − a0 b1/a1)/(a1 s + a0).
        let d = b1 / a1;
        let r = (b0 - a0 * d) / a1;
        Self {
            a: DMatrix::from_element(1, 1, -a0 / a1),
            b: DMatrix::from_element(1, 1, 1.0),
            c: DMatrix::from_element(1, 1, r),
            d: DMatrix::from_element(1, 1, d),
        }
    }

    /// Number of states.
    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    /// Number of inputs.
    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }

    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.c.nrows()
    }

    /// `next` after `self`: u → self → next → y. States [self's, next's].
    pub fn then(&self, next: &Lti) -> Lti {
        let (n1, n2) = (self.order(), next.order());
        let mut a = DMatrix::zeros(n1 + n2, n1 + n2);
        a.view_mut((0, 0), (n1, n1)).copy_from(&self.a);
        a.view_mut((n1, n1), (n2, n2)).copy_from(&next.a);
        a.view_mut((n1, 0), (n2, n1)).copy_from(&(&next.b * &self.c));
        let mut b = DMatrix::zeros(n1 + n2, self.inputs());
        b.view_mut((0, 0), (n1, self.inputs())).copy_from(&self.b);
        b.view_mut((n1, 0), (n2, self.inputs())).copy_from(&(&next.b * &self.d));
        let mut c = DMatrix::zeros(next.outputs(), n1 + n2);
        c.view_mut((0, 0), (next.outputs(), n1)).copy_from(&(&next.d * &self.c));
        c.view_mut((0, n1), (next.outputs(), n2)).copy_from(&next.c);
        Lti { a, b, c, d: &next.d * &self.d }
    }

    /// The transfer matrix C (sI − A)⁻¹ B + D at a complex point (allocates).
    pub fn at(&self, s: Complex<f64>) -> DMatrix<Complex<f64>> {
        let n = self.order();
        let cx = |m: &DMatrix<f64>| m.map(|v| Complex::new(v, 0.0));
        let d = cx(&self.d);
        if n == 0 {
            return d;
        }
        let m = DMatrix::<Complex<f64>>::identity(n, n) * s - cx(&self.a);
        let x = m
            .lu()
            .solve(&cx(&self.b))
            .unwrap_or_else(|| DMatrix::from_element(n, self.inputs(), Complex::new(f64::NAN, 0.0)));
        cx(&self.c) * x + d
    }

    /// The same system in states scaled by powers of two so that each state's row and
    /// column of [A B; C 0] have similar norms (as SLICOT's TB01ID): the Riccati
    /// equations of a plant mixing 1/τ and ω² scales then stay well conditioned.
    pub fn balanced(&self) -> Lti {
        let mut s = self.clone();
        let n = s.order();
        for _ in 0..50 {
            let mut changed = false;
            for i in 0..n {
                let row: f64 = (0..n).filter(|&j| j != i).map(|j| s.a[(i, j)].abs()).sum::<f64>()
                    + s.b.row(i).iter().map(|v| v.abs()).sum::<f64>();
                let col: f64 = (0..n).filter(|&j| j != i).map(|j| s.a[(j, i)].abs()).sum::<f64>()
                    + s.c.column(i).iter().map(|v| v.abs()).sum::<f64>();
                if row == 0.0 || col == 0.0 {
                    continue;
                }
                let f = (col / row).sqrt().log2().round().exp2();
                if (f - 1.0).abs() < 1e-12 || (row * f + col / f) >= 0.95 * (row + col) {
                    continue;
                }
                // x_i → x_i · f: row i times f, column i divided by f.
                for j in 0..n {
                    s.a[(i, j)] *= f;
                    s.a[(j, i)] /= f;
                }
                s.b.row_mut(i).scale_mut(f);
                s.c.column_mut(i).scale_mut(1.0 / f);
                changed = true;
            }
            if !changed {
                break;
            }
        }
        s
    }

    /// The eigenvalues of A.
    pub fn poles(&self) -> Vec<Complex<f64>> {
        if self.order() == 0 {
            return Vec::new();
        }
        self.a.complex_eigenvalues().iter().copied().collect()
    }

    /// Largest real part of the poles (−∞ for a static gain).
    pub fn spectral_abscissa(&self) -> f64 {
        self.poles().iter().map(|p| p.re).fold(f64::NEG_INFINITY, f64::max)
    }
}

/// The (n, n) Padé approximant of e^{−sτ} as a state space (controllable form in the
/// scaled variable sτ, so its coefficients stay moderate); n = 0 is the gain 1.
pub fn pade(tau: f64, n: usize) -> Lti {
    if n == 0 || tau == 0.0 {
        return Lti::gain(DMatrix::from_element(1, 1, 1.0));
    }
    // c_k = (2n − k)! n! / ((2n)! k! (n − k)!), by the recurrence c_k = c_{k−1} (n − k + 1)/(k (2n − k + 1)).
    let mut c = vec![1.0; n + 1];
    for k in 1..=n {
        c[k] = c[k - 1] * (n - k + 1) as f64 / (k as f64 * (2 * n - k + 1) as f64);
    }
    // In p = sτ: den(p) = Σ c_k p^k, num(p) = Σ c_k (−p)^k; monic by c_n.
    let den: Vec<f64> = c.iter().map(|ck| ck / c[n]).collect();
    let num: Vec<f64> =
        c.iter().enumerate().map(|(k, ck)| ck / c[n] * if k % 2 == 0 { 1.0 } else { -1.0 }).collect();
    let d = num[n];
    let mut a = DMatrix::zeros(n, n);
    for i in 0..n - 1 {
        a[(i, i + 1)] = 1.0;
    }
    for j in 0..n {
        a[(n - 1, j)] = -den[j];
    }
    let mut b = DMatrix::zeros(n, 1);
    b[(n - 1, 0)] = 1.0;
    let cm = DMatrix::from_fn(1, n, |_, j| num[j] - d * den[j]);
    // x' = a x + b u in p = sτ: dx/dt = (a x + b u)/τ.
    Lti { a: a / tau, b: b / tau, c: cm, d: DMatrix::from_element(1, 1, d) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pade_is_all_pass_and_matches_the_delay_at_low_frequency() {
        for n in 1..=8 {
            let p = pade(0.1, n);
            for w in [0.01, 1.0, 10.0, 100.0] {
                let g = p.at(Complex::new(0.0, w))[(0, 0)];
                assert!((g.norm() - 1.0).abs() < 1e-9, "n {n} ω {w}: |G| {}", g.norm());
            }
            let w = 0.1;
            let g = p.at(Complex::new(0.0, w))[(0, 0)];
            assert!((g.arg() + 0.1 * w).abs() < 1e-6, "n {n}: phase {}", g.arg());
            assert!(p.spectral_abscissa() < 0.0, "n {n}");
        }
    }

    #[test]
    fn series_multiplies_transfer_functions() {
        let g1 = Lti::first_order(0.0, 2.0, 1.0, 3.0);
        let g2 = Lti::first_order(1.0, 1.0, 0.5, 4.0);
        let s = Complex::new(0.3, 1.7);
        let want = g1.at(s)[(0, 0)] * g2.at(s)[(0, 0)];
        let got = g1.then(&g2).at(s)[(0, 0)];
        assert!((got - want).norm() < 1e-12, "{got} vs {want}");
    }
}
