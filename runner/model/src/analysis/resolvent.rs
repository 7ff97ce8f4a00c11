//! Frequency responses C (zI − A)⁻¹ B(z) + D of a discrete system at many points without
//! allocating per point (docs/model.md §10): A is reduced once to Hessenberg form, and each
//! point solves a Hessenberg system in O(n²) in preallocated complex storage.

use nalgebra::{Complex, DMatrix, DVector, linalg::Hessenberg};

type C64 = Complex<f64>;

/// One input, several outputs, B(z) = Σ_p B_p z^p; reusable across evaluation points.
#[derive(Clone, Debug)]
pub struct Resolvent {
    n: usize,
    /// Upper Hessenberg H = Qᵀ A Q, row-major.
    h: Vec<f64>,
    /// Qᵀ B_p, row-major n × (number of powers): row i holds B_0[i], B_1[i], ….
    b: Vec<f64>,
    powers: usize,
    /// C Q, row-major, one row per output.
    c: Vec<f64>,
    d: Vec<f64>,
    /// Row-major work matrix zI − H and right-hand side / solution.
    m: Vec<C64>,
    x: Vec<C64>,
}

impl Resolvent {
    /// Prepares the evaluation of `c (zI − a)⁻¹ Σ_p b[p] z^p + d` (`c`: one row per output).
    pub fn new(a: &DMatrix<f64>, b: &[DVector<f64>], c: &DMatrix<f64>, d: &[f64]) -> Self {
        let n = a.nrows();
        let (h, b, c) = if n > 2 {
            let (q, h) = Hessenberg::new(a.clone()).unpack();
            (h, b.iter().map(|b| q.transpose() * b).collect(), c * q)
        } else {
            (a.clone(), b.to_vec(), c.clone())
        };
        let powers = b.len();
        Self {
            n,
            h: (0..n * n).map(|k| h[(k / n, k % n)]).collect(),
            b: (0..n * powers).map(|k| b[k % powers][k / powers]).collect(),
            powers,
            c: (0..c.nrows() * n).map(|k| c[(k / n, k % n)]).collect(),
            d: d.to_vec(),
            m: vec![C64::default(); n * n],
            x: vec![C64::default(); n],
        }
    }

    /// Writes the response of every output at `z` into `out` (length = number of outputs).
    /// At an eigenvalue of A the result is not finite.
    pub fn eval(&mut self, z: C64, out: &mut [C64]) {
        let (n, p) = (self.n, self.powers);
        for i in 0..n {
            // Only the Hessenberg band j ≥ i − 1 is ever read.
            let from = i.saturating_sub(1);
            let (hrow, mrow) = (&self.h[i * n..(i + 1) * n], &mut self.m[i * n..(i + 1) * n]);
            for (m, h) in mrow[from..].iter_mut().zip(&hrow[from..]) {
                *m = C64::new(-h, 0.0);
            }
            mrow[i] += z;
            // Horner in z over the powers of B(z).
            self.x[i] = self.b[i * p..(i + 1) * p].iter().rev().fold(C64::default(), |acc, &bp| acc * z + bp);
        }
        solve_hessenberg(n, &mut self.m, &mut self.x);
        for (r, o) in out.iter_mut().enumerate() {
            let row = &self.c[r * n..(r + 1) * n];
            *o = row.iter().zip(&self.x).map(|(c, x)| x * *c).sum::<C64>() + self.d[r];
        }
    }
}

/// Solves M x = rhs in place for an upper Hessenberg row-major M, with partial
/// pivoting between adjacent rows (the only rows with a nonzero in a column).
fn solve_hessenberg(n: usize, m: &mut [C64], x: &mut [C64]) {
    for k in 0..n.saturating_sub(1) {
        let (r0, r1) = (k * n, (k + 1) * n);
        if m[r1 + k].norm_sqr() > m[r0 + k].norm_sqr() {
            for j in k..n {
                m.swap(r0 + j, r1 + j);
            }
            x.swap(k, k + 1);
        }
        let sub = m[r1 + k];
        if sub != C64::default() {
            let l = sub / m[r0 + k];
            for j in k + 1..n {
                let v = m[r0 + j];
                m[r1 + j] -= l * v;
            }
            m[r1 + k] = C64::default();
            let xk = x[k];
            x[k + 1] -= l * xk;
        }
    }
    for i in (0..n).rev() {
        let s = (i + 1..n).fold(x[i], |s, j| s - m[i * n + j] * x[j]);
        x[i] = s / m[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_dense_solve() {
        let a = DMatrix::from_fn(7, 7, |i, j| ((i * 7 + j) as f64 * 0.37).sin() * 0.4);
        let b = DVector::from_fn(7, |i, _| (i as f64 * 1.3).cos());
        let c = DMatrix::from_fn(2, 7, |r, j| ((r + 2 * j) as f64).sin());
        let b1 = b.map(|v| 0.3 * v - 0.1);
        let mut res = Resolvent::new(&a, &[b.clone(), b1.clone()], &c, &[0.5, -0.25]);
        let mut out = [C64::default(); 2];
        for w in [0.01, 0.7, 2.0, 3.1] {
            let z = C64::new(0.0, w).exp();
            res.eval(z, &mut out);
            let m = DMatrix::from_fn(7, 7, |i, j| if i == j { z } else { C64::default() } - a[(i, j)]);
            let rhs = DVector::from_fn(7, |i, _| b[i] + z * b1[i]);
            let x = m.lu().solve(&rhs).unwrap();
            for r in 0..2 {
                let want: C64 = (0..7).map(|j| x[j] * c[(r, j)]).sum::<C64>() + [0.5, -0.25][r];
                assert!((out[r] - want).norm() < 1e-12 * want.norm().max(1.0), "{w}: {} vs {want}", out[r]);
            }
        }
    }
}
