//! The stabilising solution X = Ric(H) of a Hamiltonian H = [H11 H12; H21 H22]:
//! H21 + H22 X − X H11 − X H12 X = 0 with H11 + H12 X stable. Solved from the stable
//! invariant subspace of H, found with the scaled Newton iteration of the matrix sign
//! function; the imaginary axis is checked first and the residual after.

use nalgebra::DMatrix;

/// Newton steps of the sign iteration at most (quadratic convergence needs far fewer).
const MAX_SIGN_STEPS: usize = 100;
/// The sign iteration has converged when a step changes Z by less than this (relative, 1-norm).
const SIGN_TOL: f64 = 1e-13;
/// An eigenvalue λ of H with |Re λ| below this fraction of 1 + |λ| counts as on the imaginary axis.
const AXIS_TOL: f64 = 1e-8;
/// Newton refinement steps at most after the sign function.
const NEWTON_STEPS: usize = 3;
/// Largest scaled Riccati residual accepted.
const RESIDUAL_TOL: f64 = 1e-8;

/// Why a Hamiltonian has no stabilising Riccati solution.
#[derive(Clone, Debug, PartialEq)]
pub enum RicFailure {
    /// H has an eigenvalue (this one) on the imaginary axis.
    ImaginaryAxis(f64, f64),
    /// The stable subspace is not a graph [I; X] (its top block is singular).
    NotAGraph,
    /// The computed X leaves a residual this large (scaled).
    Residual(f64),
}

impl std::fmt::Display for RicFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RicFailure::ImaginaryAxis(re, im) => {
                write!(f, "the Hamiltonian has an eigenvalue on the imaginary axis ({re:.3e} {im:+.6}j)")
            }
            RicFailure::NotAGraph => {
                write!(f, "the Hamiltonian's stable subspace is not the graph of a matrix")
            }
            RicFailure::Residual(r) => write!(f, "the Riccati residual {r:.2e} exceeds {RESIDUAL_TOL:.0e}"),
        }
    }
}

/// One-norm of a matrix (largest absolute column sum).
fn norm1(m: &DMatrix<f64>) -> f64 {
    m.column_iter().map(|c| c.iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, f64::max)
}

/// sign(H) by Newton's iteration Z ← (Z/c + c Z⁻¹)/2 with determinant scaling c = |det Z|^{1/n}.
fn sign(h: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = h.nrows();
    let mut z = h.clone();
    let mut scaled = true;
    for _ in 0..MAX_SIGN_STEPS {
        let lu = z.clone().lu();
        let inv = lu.try_inverse()?;
        let c = if scaled {
            // |det Z|^{1/n} from the LU diagonal's logarithms (no overflow).
            let lu = z.clone().lu();
            let u = lu.u();
            let logdet: f64 = (0..n).map(|i| u[(i, i)].abs().ln()).sum();
            let c = (logdet / n as f64).exp();
            if c.is_finite() && c > 0.0 { c } else { 1.0 }
        } else {
            1.0
        };
        let next = (&z / c + &inv * c) * 0.5;
        let change = norm1(&(&next - &z)) / norm1(&next).max(f64::MIN_POSITIVE);
        z = next;
        if !z.iter().all(|v| v.is_finite()) {
            return None;
        }
        if change < 1e-2 {
            scaled = false;
        }
        if change < SIGN_TOL {
            return Some(z);
        }
    }
    // Not converged to the tight tolerance: accept it when the residual check passes later.
    Some(z)
}

/// X = Ric(H) for a 2n × 2n Hamiltonian H.
pub fn ric(h: &DMatrix<f64>) -> Result<DMatrix<f64>, RicFailure> {
    let n2 = h.nrows();
    let n = n2 / 2;
    if n == 0 {
        return Ok(DMatrix::zeros(0, 0));
    }
    for l in h.complex_eigenvalues().iter() {
        if l.re.abs() <= AXIS_TOL * (1.0 + l.norm()) {
            return Err(RicFailure::ImaginaryAxis(l.re, l.im));
        }
    }
    let w = sign(h).ok_or(RicFailure::NotAGraph)?;
    // The stable subspace is the null space of W + I: (W + I) [I; X] = 0, solved as
    // [W12; W22 + I] X = −[W11 + I; W21] in the least-squares sense.
    let mut lhs = DMatrix::zeros(n2, n);
    let mut rhs = DMatrix::zeros(n2, n);
    lhs.view_mut((0, 0), (n, n)).copy_from(&w.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n)).copy_from(&(w.view((n, n), (n, n)) + DMatrix::identity(n, n)));
    rhs.view_mut((0, 0), (n, n)).copy_from(&(-(w.view((0, 0), (n, n)) + DMatrix::identity(n, n))));
    rhs.view_mut((n, 0), (n, n)).copy_from(&(-w.view((n, 0), (n, n))));
    let svd = lhs.svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if smin.is_nan() || smin <= 1e-12 * smax {
        return Err(RicFailure::NotAGraph);
    }
    let x = svd.solve(&rhs, 1e-14 * smax).map_err(|_| RicFailure::NotAGraph)?;
    let mut x = (&x + x.transpose()) * 0.5;
    let mut r = residual(h, &x);

    // Newton steps on the Riccati equation polish the sign function's solution.
    for _ in 0..NEWTON_STEPS {
        if r <= 1e-14 {
            break;
        }
        let Some(next) = newton_step(h, &x) else { break };
        let rn = residual(h, &next);

        if rn.is_nan() || rn >= r {
            break;
        }
        x = next;
        r = rn;
    }
    if r.is_nan() || r > RESIDUAL_TOL {
        return Err(RicFailure::Residual(r));
    }
    Ok(x)
}

/// R(X) = H21 + H22 X − X H11 − X H12 X.
fn ric_residual(h: &DMatrix<f64>, x: &DMatrix<f64>) -> DMatrix<f64> {
    let n = x.nrows();
    let (h11, h12) = (h.view((0, 0), (n, n)), h.view((0, n), (n, n)));
    let (h21, h22) = (h.view((n, 0), (n, n)), h.view((n, n), (n, n)));
    h21 + h22 * x - x * h11 - x * h12 * x
}

/// ‖R(X)‖₁ scaled by the size of its terms.
fn residual(h: &DMatrix<f64>, x: &DMatrix<f64>) -> f64 {
    let n = x.nrows();
    let part = |i: usize, j: usize| norm1(&h.view((i * n, j * n), (n, n)).into_owned());
    let xn = norm1(x);
    let denom = part(1, 0) + (part(0, 0) + part(1, 1)) * xn + part(0, 1) * xn * xn;
    // Floored at rounding of H itself: a solution X ≈ 0 of H21 ≈ 0 is exact to rounding.
    norm1(&ric_residual(h, x)) / denom.max(f64::EPSILON * norm1(h)).max(f64::MIN_POSITIVE)
}

/// One Newton step: solve (H22 − X H12) Δ − Δ (H11 + H12 X) = −R(X) (a Sylvester
/// equation, by its Kronecker form) and return X + Δ, symmetrised.
fn newton_step(h: &DMatrix<f64>, x: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = x.nrows();
    let (h11, h12) = (h.view((0, 0), (n, n)), h.view((0, n), (n, n)));
    let h22 = h.view((n, n), (n, n));
    let p = h22 - x * h12;
    let q = h11 + h12 * x;
    let eye = DMatrix::<f64>::identity(n, n);
    let m = eye.kronecker(&p) - q.transpose().kronecker(&eye);
    let r = ric_residual(h, x);
    let rhs = DMatrix::from_column_slice(n * n, 1, (-r).as_slice());
    let d = m.lu().solve(&rhs)?;
    let d = DMatrix::from_column_slice(n, n, d.as_slice());
    let next = x + d;
    Some((&next + next.transpose()) * 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_scalar_riccati_equation_in_closed_form() {
        // A = 1, R = B B' = 1, Q = 1: X² − 2X − 1 = 0, stabilising X = 1 + √2.
        let h = DMatrix::from_row_slice(2, 2, &[1.0, -1.0, -1.0, -1.0]);
        let x = ric(&h).unwrap();
        assert!((x[(0, 0)] - (1.0 + 2f64.sqrt())).abs() < 1e-12, "{x}");
    }

    #[test]
    fn solves_a_lqr_riccati_equation_and_stabilises() {
        // A'X + XA − X B B' X + I = 0 for a double integrator: H = [A, −BB'; −Q, −A'].
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let bb = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 1.0]);
        let mut h = DMatrix::zeros(4, 4);
        h.view_mut((0, 0), (2, 2)).copy_from(&a);
        h.view_mut((0, 2), (2, 2)).copy_from(&(-&bb));
        h.view_mut((2, 0), (2, 2)).copy_from(&(-DMatrix::<f64>::identity(2, 2)));
        h.view_mut((2, 2), (2, 2)).copy_from(&(-a.transpose()));
        let x = ric(&h).unwrap();
        // Known solution: X = [√3, 1; 1, √3].
        let s3 = 3f64.sqrt();
        let want = DMatrix::from_row_slice(2, 2, &[s3, 1.0, 1.0, s3]);
        assert!((&x - want).amax() < 1e-10, "{x}");
        let closed = &a - &bb * &x;
        assert!(closed.complex_eigenvalues().iter().all(|l| l.re < 0.0));
    }

    #[test]
    fn refuses_an_imaginary_axis_eigenvalue() {
        // A = 0 undamped oscillator with Q = 0 and R = 0: H has ±j.
        let h = DMatrix::from_row_slice(
            4,
            4,
            &[
                0.0, 1.0, 0.0, 0.0, //
                -1.0, 0.0, 0.0, 0.0, //
                0.0, 0.0, 0.0, 1.0, //
                0.0, 0.0, -1.0, 0.0,
            ],
        );
        assert!(matches!(ric(&h), Err(RicFailure::ImaginaryAxis(..))));
    }
}
