//! Guards around the iterative routines of nalgebra: each input is checked finite and
//! within what the routine can handle, each iteration count is bounded, and a failure is
//! an [`Error::Numeric`] naming the routine instead of a loop that never ends.

use crate::{Error, Result};
use nalgebra::Complex;
use nalgebra::{DMatrix, linalg::Schur};

/// Largest 1-norm of a matrix handed to the exponential. Scaling and squaring then needs
/// at most about 25 squarings; anything larger means a step or a model far outside the
/// validated ranges (an infinite norm would otherwise ask for 2^64 squarings).
pub const EXP_NORM_MAX: f64 = 1e6;

/// Most QR sweeps of the Schur decomposition before the eigenvalues count as not converged.
pub const SCHUR_MAX_ITER: usize = 10_000;

/// A number as a person reads it in an error: exponent form when very large or very small.
pub fn short(v: f64) -> String {
    if v.is_finite() && v != 0.0 && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// The 1-norm (largest column sum) of a column-major `rows`-row matrix.
fn norm1(entries: &[f64], rows: usize) -> f64 {
    entries.chunks(rows.max(1)).map(|c| c.iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, f64::max)
}

/// Checks that a column-major square matrix of `rows` rows may go to `exp`: finite and
/// with a 1-norm within [`EXP_NORM_MAX`]; `what` names it in the error.
pub fn check_exp_input(entries: &[f64], rows: usize, what: &str) -> Result<()> {
    if let Some(v) = entries.iter().find(|v| !v.is_finite()) {
        return Err(Error::Numeric(format!("{what}: the matrix holds a non-finite entry ({v})")));
    }
    let n = norm1(entries, rows);
    if n > EXP_NORM_MAX {
        return Err(Error::Numeric(format!(
            "{what}: the matrix's norm {n:.3e} is beyond {EXP_NORM_MAX:e}: the model or step is outside its valid range"
        )));
    }
    Ok(())
}

/// e^M of a square matrix, refused when the input or the result is not finite.
pub fn expm(m: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    check_exp_input(m.as_slice(), m.nrows(), what)?;
    let e = m.exp();
    if e.iter().any(|v| !v.is_finite()) {
        return Err(Error::Numeric(format!("{what}: the matrix exponential is not finite")));
    }
    Ok(e)
}

/// The eigenvalues of a square matrix, by a Schur decomposition of at most
/// [`SCHUR_MAX_ITER`] sweeps; a non-finite input or no convergence is an error naming `what`.
pub fn eigenvalues(m: DMatrix<f64>, what: &str) -> Result<Vec<Complex<f64>>> {
    if let Some(v) = m.iter().find(|v| !v.is_finite()) {
        return Err(Error::Numeric(format!("{what}: the matrix holds a non-finite entry ({v})")));
    }
    let schur = Schur::try_new(m, f64::EPSILON, SCHUR_MAX_ITER).ok_or_else(|| {
        Error::Numeric(format!("{what}: the eigenvalues did not converge in {SCHUR_MAX_ITER} iterations"))
    })?;
    let ev: Vec<Complex<f64>> = schur.complex_eigenvalues().iter().copied().collect();
    if ev.iter().any(|l| !(l.re.is_finite() && l.im.is_finite())) {
        return Err(Error::Numeric(format!("{what}: an eigenvalue is not finite")));
    }
    Ok(ev)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_or_non_finite_matrices_are_refused_at_once() {
        let huge = DMatrix::from_element(3, 3, 1e40);
        let e = expm(&huge, "test").unwrap_err().to_string();
        assert!(e.contains("norm") && e.contains("test"), "{e}");
        let nan = DMatrix::from_element(2, 2, f64::NAN);
        assert!(expm(&nan, "t").unwrap_err().to_string().contains("non-finite"));
        assert!(eigenvalues(nan, "t").unwrap_err().to_string().contains("non-finite"));
    }

    #[test]
    fn eigenvalues_of_a_rotation_generator() {
        let m = DMatrix::from_row_slice(2, 2, &[0.0, -2.0, 2.0, 0.0]);
        let mut ev = eigenvalues(m, "t").unwrap();
        ev.sort_by(|a, b| a.im.total_cmp(&b.im));
        assert!((ev[0].im + 2.0).abs() < 1e-12 && (ev[1].im - 2.0).abs() < 1e-12, "{ev:?}");
    }
}
